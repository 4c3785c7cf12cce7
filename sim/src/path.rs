//! Paths: the paper's seeded generator, explicit waypoints, and an arc-length polyline with an incremental
//! projection query. (Over 500 lines because the projection's property tests live beside it.)
//!
//! # Generated paths (paper §III-C)
//! A path is `segments` pieces of equal length `segment_length_m`, each a straight or a 90° arc of radius
//! `2·ℓ/π` (so the arc is as long as a straight). Starting at the origin heading +X, a segment may turn left
//! only when the previous one heads +X or −Y, and right only when it heads +X or +Y; headings therefore stay in
//! {+X, +Y, −Y} and the path never turns back on itself. Each segment picks uniformly among the moves allowed
//! after the previous one, from a stream derived from the path seed.
//!
//! # Representation
//! Every path is sampled into a polyline with at most `spacing_m` between samples (arcs deviate from their
//! chords by `spacing²/(8R)`, about a millimetre for the defaults). [`Tracker`] projects a point onto it:
//! it starts from the segment of its previous answer and moves to a neighbouring segment only while that
//! one is strictly closer, so a query along a trajectory is amortized O(1), is correct across segment joins
//! (outside a corner the joint vertex is closest; inside one, the nearer of the two segments), and can never
//! jump ahead to a later part of the path that happens to pass nearby.

use pulp::Simd;
use serde::{Deserialize, Serialize};

use crate::error::{Result, SimError};
use crate::rng::{SimRng, derive_seed};
use crate::vector::{F64s, Flagged, chunks, flag, on_lanes};

/// One generated segment.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Move {
    /// Keep the heading.
    Straight,
    /// A 90° arc to the left (counter-clockwise).
    Left,
    /// A 90° arc to the right (clockwise).
    Right,
}

/// The headings a generated path can have.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Heading {
    /// +X.
    PosX,
    /// +Y.
    PosY,
    /// −Y.
    NegY,
}

impl Heading {
    /// The moves the paper allows after a segment with this heading.
    pub fn allowed_moves(self) -> &'static [Move] {
        match self {
            Heading::PosX => &[Move::Straight, Move::Left, Move::Right],
            Heading::PosY => &[Move::Straight, Move::Right],
            Heading::NegY => &[Move::Straight, Move::Left],
        }
    }

    /// The heading after `mv`, or `None` if the paper forbids that move.
    pub fn after(self, mv: Move) -> Option<Heading> {
        match (self, mv) {
            (h, Move::Straight) => Some(h),
            (Heading::PosX, Move::Left) => Some(Heading::PosY),
            (Heading::PosX, Move::Right) => Some(Heading::NegY),
            (Heading::PosY, Move::Right) | (Heading::NegY, Move::Left) => Some(Heading::PosX),
            (Heading::PosY, Move::Left) | (Heading::NegY, Move::Right) => None,
        }
    }

    fn unit(self) -> [f64; 2] {
        match self {
            Heading::PosX => [1.0, 0.0],
            Heading::PosY => [0.0, 1.0],
            Heading::NegY => [0.0, -1.0],
        }
    }
}

/// Parameters of the paper's path generator.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GeneratorParams {
    /// Seed of the path; the moves come from the stream `derive_seed(seed, "path")`.
    pub seed: u64,
    /// Number of segments.
    pub segments: u32,
    /// Length of every segment, in metres.
    pub segment_length_m: f64,
}

/// The shape of a path.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PathShape {
    /// The paper's seeded generator.
    Generated(GeneratorParams),
    /// An explicit polyline through these points (x, y in metres), already parsed by the caller.
    Waypoints(Vec<[f64; 2]>),
}

/// A path shape and the resolution at which it is sampled.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PathSpec {
    /// The geometry.
    pub shape: PathShape,
    /// The largest distance between two samples of the polyline, in metres.
    pub spacing_m: f64,
}

impl PathSpec {
    /// A generated path with the default resolution (0.25 m).
    pub fn generated(seed: u64, segments: u32, segment_length_m: f64) -> Self {
        Self { shape: PathShape::Generated(GeneratorParams { seed, segments, segment_length_m }), spacing_m: 0.25 }
    }

    /// Builds the polyline.
    pub fn build(&self) -> Result<Path> {
        if !(self.spacing_m.is_finite() && self.spacing_m > 0.0) {
            return Err(SimError::InvalidPath(format!(
                "spacing_m must be a finite number > 0, got {}",
                self.spacing_m
            )));
        }

        match &self.shape {
            PathShape::Generated(params) => {
                if params.segments == 0 {
                    return Err(SimError::InvalidPath("a generated path needs at least one segment".into()));
                }
                if !(params.segment_length_m.is_finite() && params.segment_length_m > 0.0) {
                    return Err(SimError::InvalidPath(format!(
                        "segment_length_m must be a finite number > 0, got {}",
                        params.segment_length_m
                    )));
                }
                let per_segment = (params.segment_length_m / self.spacing_m).ceil().max(1.0);
                check_sample_count(f64::from(params.segments) * per_segment, self.spacing_m)?;
                let moves = generate_moves(params.seed, params.segments);
                Ok(Path::from_moves(&moves, params.segment_length_m, self.spacing_m))
            }
            PathShape::Waypoints(points) => Path::from_waypoints(points, self.spacing_m),
        }
    }
}

/// Most samples a path's polyline may have: about 60 MB, a path of 250 km at the default 0.25 m.
pub const MAX_PATH_SAMPLES: usize = 1_000_000;

/// Refuses a polyline of more than [`MAX_PATH_SAMPLES`] samples; counted before anything is allocated, so
/// that no path can ask for unbounded memory.
fn check_sample_count(samples: f64, spacing: f64) -> Result<()> {
    if samples <= MAX_PATH_SAMPLES as f64 {
        Ok(())
    } else {
        Err(SimError::InvalidPath(format!(
            "the path would have {samples:.3e} samples at spacing_m = {spacing} (at most {MAX_PATH_SAMPLES}): raise \
             spacing_m or shorten the path"
        )))
    }
}

/// The moves of a generated path: each picked uniformly among those allowed after the previous heading.
pub fn generate_moves(seed: u64, segments: u32) -> Vec<Move> {
    let mut rng = SimRng::new(derive_seed(seed, "path"));
    let mut heading = Heading::PosX;
    (0..segments)
        .map(|_| {
            let allowed = heading.allowed_moves();
            let mv = allowed[rng.index(allowed.len())];
            heading = heading.after(mv).expect("allowed_moves only lists allowed moves");
            mv
        })
        .collect()
}

/// A path sampled as a polyline with cumulative arc length.
#[derive(Debug, Clone, PartialEq)]
pub struct Path {
    points: Vec<[f64; 2]>,
    /// Arc length at each point.
    arc: Vec<f64>,
    /// The polyline segment from `points[i]` to `points[i + 1]`, with what a projection reads of it in one
    /// place (one cache line, one bounds check).
    segments: Vec<Segment>,
    /// Indices of the points where each generated segment (or each given waypoint) lies.
    corners: Vec<usize>,
    /// For waypoint paths, the straight legs between consecutive waypoints (empty for generated paths,
    /// which bend smoothly), and the leg of each polyline segment.
    legs: Vec<Leg>,
    leg_of: Vec<u32>,
}

/// One polyline segment.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct Segment {
    /// The sample it starts at.
    start: [f64; 2],
    /// Its unit direction.
    dir: [f64; 2],
    /// Its length.
    len: f64,
    /// The path's arc length at `start`.
    arc: f64,
    /// `|dir − previous dir|²` at `start` and `|next dir − dir|²` at its end (0 at the path's ends): how
    /// sharply the polyline bends there, which bounds how close a neighbouring segment can be (see
    /// [`Tracker::project`]).
    kink_start: f64,
    kink_end: f64,
}

/// A straight leg of a waypoint path: polyline segments `first .. first + count`, all of length `piece`,
/// from `start` along the unit direction `dir` for `length` metres.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Leg {
    first: usize,
    count: usize,
    piece: f64,
    start: [f64; 2],
    dir: [f64; 2],
    length: f64,
}

impl Leg {
    /// The distance along the leg of the point closest to `p`, and the squared distance to it.
    #[inline(always)]
    fn closest(&self, p: [f64; 2]) -> (f64, f64) {
        let rx = p[0] - self.start[0];
        let ry = p[1] - self.start[1];
        let along = (rx * self.dir[0] + ry * self.dir[1]).max(0.0).min(self.length);
        let ex = rx - along * self.dir[0];
        let ey = ry - along * self.dir[1];
        (along, ex * ex + ey * ey)
    }

    /// The polyline segment of the leg that holds the point `along` metres from its start.
    fn segment_at(&self, along: f64) -> usize {
        self.first + ((along / self.piece) as usize).min(self.count - 1)
    }
}

impl Path {
    /// Samples the moves of a generated path.
    pub fn from_moves(moves: &[Move], segment_length: f64, spacing: f64) -> Path {
        let radius = 2.0 * segment_length / std::f64::consts::PI;
        let samples = (segment_length / spacing).ceil().max(1.0) as usize;
        let mut points = vec![[0.0, 0.0]];
        let mut corners = vec![0];
        let mut heading = Heading::PosX;
        for &mv in moves {
            let start = *points.last().expect("points starts non-empty");
            let d = heading.unit();
            let turn = match mv {
                Move::Straight => 0.0,
                Move::Left => 1.0,
                Move::Right => -1.0,
            };
            // The left normal of the heading; a right turn bends towards its negative.
            let n = [-d[1] * turn, d[0] * turn];
            for k in 1..=samples {
                let p = if k == samples {
                    // The exact end keeps corners on the grid, free of accumulated rounding.
                    match mv {
                        Move::Straight => [start[0] + segment_length * d[0], start[1] + segment_length * d[1]],
                        _ => [start[0] + radius * (d[0] + n[0]), start[1] + radius * (d[1] + n[1])],
                    }
                } else {
                    let f = k as f64 / samples as f64;
                    match mv {
                        Move::Straight => [start[0] + f * segment_length * d[0], start[1] + f * segment_length * d[1]],
                        _ => {
                            let phi = f * std::f64::consts::FRAC_PI_2;
                            let along = radius * libm::sin(phi);
                            let side = radius * (1.0 - libm::cos(phi));
                            [start[0] + along * d[0] + side * n[0], start[1] + along * d[1] + side * n[1]]
                        }
                    }
                };
                points.push(p);
            }
            corners.push(points.len() - 1);
            heading = heading.after(mv).unwrap_or(heading);
        }
        Path::from_points(points, corners)
    }

    /// A polyline through explicit waypoints, densified so no two samples are more than `spacing` apart.
    /// Consecutive duplicate points are dropped; fewer than two distinct points is an error.
    pub fn from_waypoints(waypoints: &[[f64; 2]], spacing: f64) -> Result<Path> {
        if let Some(bad) = waypoints.iter().position(|p| !(p[0].is_finite() && p[1].is_finite())) {
            return Err(SimError::InvalidPath(format!("waypoint {bad} is not a finite point")));
        }
        let mut distinct: Vec<[f64; 2]> = Vec::with_capacity(waypoints.len());
        for &p in waypoints {
            if distinct.last().is_none_or(|q| distance(*q, p) > 1e-9) {
                distinct.push(p);
            }
        }
        if distinct.len() < 2 {
            return Err(SimError::InvalidPath(format!(
                "a waypoint path needs at least two distinct points, got {}",
                distinct.len()
            )));
        }
        let samples = distinct.windows(2).map(|w| (distance(w[0], w[1]) / spacing).ceil().max(1.0)).sum::<f64>();
        check_sample_count(samples + 1.0, spacing)?;
        let mut points = vec![distinct[0]];
        let mut corners = vec![0];
        let mut legs = Vec::with_capacity(distinct.len() - 1);
        for pair in distinct.windows(2) {
            let (a, b) = (pair[0], pair[1]);
            let length = distance(a, b);
            let pieces = (length / spacing).ceil().max(1.0) as usize;
            legs.push(Leg {
                first: points.len() - 1,
                count: pieces,
                piece: length / pieces as f64,
                start: a,
                dir: [(b[0] - a[0]) / length, (b[1] - a[1]) / length],
                length,
            });
            for k in 1..pieces {
                let f = k as f64 / pieces as f64;
                points.push([a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])]);
            }
            points.push(b);
            corners.push(points.len() - 1);
        }
        let mut path = Path::from_points(points, corners);
        path.leg_of = legs.iter().enumerate().flat_map(|(k, leg)| std::iter::repeat_n(k as u32, leg.count)).collect();
        path.legs = legs;
        Ok(path)
    }

    fn from_points(points: Vec<[f64; 2]>, corners: Vec<usize>) -> Path {
        let mut arc = Vec::with_capacity(points.len());
        let mut segments: Vec<Segment> = Vec::with_capacity(points.len() - 1);
        arc.push(0.0);
        for pair in points.windows(2) {
            let len = distance(pair[0], pair[1]);
            let dir = [(pair[1][0] - pair[0][0]) / len, (pair[1][1] - pair[0][1]) / len];
            let start_arc = arc.last().copied().unwrap_or(0.0);
            let kink_start = segments.last().map_or(0.0, |previous| distance_sq(previous.dir, dir));
            if let Some(previous) = segments.last_mut() {
                previous.kink_end = kink_start;
            }
            segments.push(Segment { start: pair[0], dir, len, arc: start_arc, kink_start, kink_end: 0.0 });
            arc.push(start_arc + len);
        }
        Path { points, arc, segments, corners, legs: Vec::new(), leg_of: Vec::new() }
    }

    /// The polyline's samples.
    pub fn points(&self) -> &[[f64; 2]] {
        &self.points
    }

    /// Arc length at each sample.
    pub fn arc_lengths(&self) -> &[f64] {
        &self.arc
    }

    /// Indices of the samples at segment (or waypoint) boundaries, starting with 0.
    pub fn corners(&self) -> &[usize] {
        &self.corners
    }

    /// Total arc length in metres.
    pub fn length(&self) -> f64 {
        self.arc.last().copied().unwrap_or(0.0)
    }

    /// The first sample and the unit direction of the path there: where a vehicle starts.
    pub fn start(&self) -> ([f64; 2], [f64; 2]) {
        (self.points[0], self.segments[0].dir)
    }

    /// The last sample.
    pub fn end(&self) -> [f64; 2] {
        self.points[self.points.len() - 1]
    }

    /// Number of polyline segments (samples minus one).
    pub fn segment_count(&self) -> usize {
        self.segments.len()
    }
}

/// The answer of a projection query.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Projection {
    /// Index of the polyline segment the closest point lies on.
    pub segment: usize,
    /// The closest point.
    pub point: [f64; 2],
    /// Arc length of the closest point.
    pub s: f64,
    /// Signed distance to the closest point: positive left of the path's direction, negative right.
    pub cross_track: f64,
}

/// The projections of the lanes of a lockstep evaluation (see [`Trackers::project`]).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Projections<const W: usize> {
    /// Index of the polyline segment the closest point lies on, as a double (exact) for the vector
    /// kernels that compare it.
    pub segment: [f64; W],
    /// Arc length of the closest point.
    pub s: [f64; W],
    /// Signed distance to the closest point: positive left of the path's direction, negative right.
    pub cross_track: [f64; W],
}

impl<const W: usize> Default for Projections<W> {
    fn default() -> Self {
        Self { segment: [0.0; W], s: [0.0; W], cross_track: [0.0; W] }
    }
}

/// The segment records `W` lanes are on, as a structure of arrays (one array per field, one entry per
/// lane), so that the usual case of their projections loads each field of every lane with one vector
/// load. Flags are 1.0 where true.
#[derive(Debug, Clone)]
struct SegmentLanes<const W: usize> {
    start_x: [f64; W],
    start_y: [f64; W],
    dir_x: [f64; W],
    dir_y: [f64; W],
    len: [f64; W],
    arc: [f64; W],
    kink_start: [f64; W],
    kink_end: [f64; W],
    /// The segment is its path's first, its last; its path has no legs.
    first: [f64; W],
    last: [f64; W],
    no_legs: [f64; W],
}

impl<const W: usize> SegmentLanes<W> {
    /// Lane `l` on each path's segment `segment[l]`.
    fn new(paths: &[&Path; W], segment: [usize; W]) -> Self {
        let mut lanes = SegmentLanes {
            start_x: [0.0; W],
            start_y: [0.0; W],
            dir_x: [0.0; W],
            dir_y: [0.0; W],
            len: [0.0; W],
            arc: [0.0; W],
            kink_start: [0.0; W],
            kink_end: [0.0; W],
            first: [0.0; W],
            last: [0.0; W],
            no_legs: [0.0; W],
        };
        for l in 0..W {
            lanes.set(l, paths[l], segment[l]);
        }
        lanes
    }

    /// Puts lane `l` on `path`'s segment `i`.
    #[inline(always)]
    fn set(&mut self, l: usize, path: &Path, i: usize) {
        let seg = &path.segments[i];
        (self.start_x[l], self.start_y[l], self.dir_x[l], self.dir_y[l]) =
            (seg.start[0], seg.start[1], seg.dir[0], seg.dir[1]);
        (self.len[l], self.arc[l], self.kink_start[l], self.kink_end[l]) =
            (seg.len, seg.arc, seg.kink_start, seg.kink_end);
        (self.first[l], self.last[l]) = (flag(i == 0), flag(i + 1 == path.segments.len()));
        self.no_legs[l] = flag(path.legs.is_empty());
    }

    /// The usual case of the projections of the points `(x[l], y[l])` onto the lanes' segments, in `S`'s
    /// vectors ([`crate::vector`]): the point projects inside the segment, the bounds rule out both
    /// neighbours, and the path has no legs to measure. Where it holds and `live` is set, the arc length
    /// and signed cross-track error are written to `s` and `cross_track` — exactly the walk's numbers
    /// there (the same operations on the same segment); the lanes flagged are the live ones where the
    /// usual case does not hold, so that the general case must answer.
    #[inline(always)]
    fn project_usual<S: Simd>(
        &self,
        simd: S,
        (x, y): (&[f64; W], &[f64; W]),
        live: &[f64; W],
        (s, cross_track): (&mut [f64; W], &mut [f64; W]),
    ) -> Flagged<W> {
        let mut general = Flagged::none();
        let zero = F64s::splat(simd, 0.0);
        for chunk in 0..chunks::<S, W>() {
            let load = |array: &[f64; W]| F64s::load(simd, array, chunk);
            let is_set = |array: &[f64; W]| F64s::load(simd, array, chunk).gt(zero);
            let (len, dir_x, dir_y) = (load(&self.len), load(&self.dir_x), load(&self.dir_y));
            let rx = load(x) - load(&self.start_x);
            let ry = load(y) - load(&self.start_y);
            let along = rx * dir_x + ry * dir_y;
            let inside = along.ge(zero) & along.le(len) & is_set(&self.no_legs);
            let ahead = len - along;
            let wx = rx - len * dir_x;
            let wy = ry - len * dir_y;
            let next_ruled_out =
                is_set(&self.last) | (4.0 * ahead * ahead).gt((wx * wx + wy * wy) * load(&self.kink_end));
            let previous_ruled_out =
                is_set(&self.first) | (4.0 * along * along).gt((rx * rx + ry * ry) * load(&self.kink_start));
            // The signed distance: `side.abs().copysign(side)` is `side`, bit for bit.
            let side = dir_x * ry - dir_y * rx;
            let live = is_set(live);
            let answered = live & inside & next_ruled_out & previous_ruled_out;
            answered.select(load(&self.arc) + along, load(s)).store(s, chunk);
            answered.select(side, load(cross_track)).store(cross_track, chunk);
            general.mark(live & !answered, chunk);
        }
        general
    }
}

/// The usual case of one projection from segment `i`, with its closest point.
#[inline(always)]
fn usual_projection(path: &Path, i: usize, p: [f64; 2]) -> Option<Projection> {
    let i = i.min(path.segments.len() - 1);
    let (mut s, mut cross_track) = ([0.0], [0.0]);
    let general = SegmentLanes::<1>::new(&[path], [i]).project_usual(
        pulp::Scalar::new(),
        (&[p[0]], &[p[1]]),
        &[1.0],
        (&mut s, &mut cross_track),
    );
    (!general.is(0)).then(|| {
        let seg = &path.segments[i];
        // The distance along the segment as `project_usual` computed it.
        let along = (p[0] - seg.start[0]) * seg.dir[0] + (p[1] - seg.start[1]) * seg.dir[1];
        let point = [seg.start[0] + along * seg.dir[0], seg.start[1] + along * seg.dir[1]];
        Projection { segment: i, point, s: s[0], cross_track: cross_track[0] }
    })
}

/// `W` trackers, one per lane of a lockstep evaluation, with the segment each one is on.
#[derive(Debug, Clone)]
pub(crate) struct Trackers<const W: usize> {
    trackers: [Tracker; W],
    /// The segment record of each tracker's segment.
    current: SegmentLanes<W>,
}

impl<const W: usize> Trackers<W> {
    /// Trackers at the start of `paths`.
    pub(crate) fn new(paths: &[&Path; W]) -> Self {
        Self { trackers: std::array::from_fn(|_| Tracker::new()), current: SegmentLanes::new(paths, [0; W]) }
    }

    /// Projects the points `(x[l], y[l])` onto `paths[l]` (the paths the trackers were made on), for the
    /// lanes whose `live` is 1.0, and writes the segment, arc length and cross-track error of each to
    /// `out`: [`Tracker::project`] for the lanes of a lockstep evaluation. The usual case is computed for
    /// all lanes at once in `S`'s vectors; the lanes where it does not hold take the general case one by
    /// one. Lanes that are not live keep what they had.
    #[inline(always)]
    pub(crate) fn project<S: Simd>(
        &mut self,
        simd: S,
        paths: &[&Path; W],
        (x, y): (&[f64; W], &[f64; W]),
        live: &[f64; W],
        out: &mut Projections<W>,
    ) {
        let outputs = (&mut out.s, &mut out.cross_track);
        let general = on_lanes!(S, simd, |s| self.current.project_usual(s, (x, y), live, outputs));
        for l in general.lanes() {
            let projection = self.trackers[l].beyond_usual(paths[l], [x[l], y[l]]);
            (out.segment[l], out.s[l], out.cross_track[l]) =
                (projection.segment as f64, projection.s, projection.cross_track);
            self.current.set(l, paths[l], projection.segment);
        }
    }
}

/// Incremental projection onto a [`Path`]; keep one per trajectory.
#[derive(Debug, Clone, Default)]
pub struct Tracker {
    segment: usize,
}

impl Tracker {
    /// A tracker starting at the beginning of the path.
    pub fn new() -> Self {
        Self::default()
    }

    /// The polyline segment of the last answer.
    pub fn segment(&self) -> usize {
        self.segment
    }

    /// Projects `p` onto the path, walking from the previous answer's segment.
    ///
    /// The walk descends on distance to neighbouring segments: it moves only to a strictly closer adjacent
    /// segment, so it ends, and cannot jump along the path. Most calls look at one segment only: with
    /// `a` the projection's distance along segment `i` (within `[0, len]`) and `r = p − points[i]`, the
    /// previous segment can only be strictly closer if `2a ≤ |r|·|dᵢ − dᵢ₋₁|` (the two segments lie on
    /// rays from their shared vertex, and the nearer ray is the one at the smaller angle to `r`); the same
    /// bound at the far vertex decides whether the next segment needs a look.
    ///
    /// On a waypoint path that descent alone can stop at a corner: inside a sharp corner the leg being
    /// left can be nearer than the next leg's first sample segment while a point further along the next
    /// leg is nearer still. So where the walk ends, the two neighbouring legs are also measured whole (one
    /// point-to-segment distance each, since a leg is straight); the walk moves to one that is strictly
    /// closer and goes on from there. Distance to a straight leg is convex, so every local minimum of the
    /// walk lies at a corner, and this descent over legs finds the nearest point across any corner
    /// angle up to 180° — still never leaving the current leg but for a neighbouring one, so it does not
    /// jump to a later part of the path that merely passes close.
    #[inline]
    pub fn project(&mut self, path: &Path, p: [f64; 2]) -> Projection {
        if let Some(usual) = usual_projection(path, self.segment, p) {
            self.segment = usual.segment;
            return usual;
        }
        self.beyond_usual(path, p)
    }

    /// [`Tracker::project`] when its usual case does not hold. A trajectory crosses into the next segment
    /// every few steps, so that case comes first: `p` lies beyond the end of the previous answer's
    /// segment, the next segment is strictly closer (which is the walk's first move), and the usual case
    /// holds there (which is where the walk would stop). Anything else takes the walk.
    #[inline(never)]
    fn beyond_usual(&mut self, path: &Path, p: [f64; 2]) -> Projection {
        let i = self.segment.min(path.segments.len() - 1);
        if i + 1 < path.segments.len() && path.legs.is_empty() {
            let (along, here) = closest_on_segment(path, i, p);
            if along >= path.segments[i].len
                && closest_on_segment(path, i + 1, p).1 < here
                && let Some(usual) = usual_projection(path, i + 1, p)
            {
                self.segment = i + 1;
                return usual;
            }
        }
        self.walk(path, p)
    }

    /// The general case of [`Tracker::project`]: the descent over segments and legs.
    #[inline(never)]
    fn walk(&mut self, path: &Path, p: [f64; 2]) -> Projection {
        let last = path.segments.len() - 1;
        let mut i = self.segment.min(last);
        // What the descent already knows: the squared distance to segment `i`, and the neighbour it came
        // from, which is farther (it moved because `i` is strictly closer), so that looking back at it
        // would not move — the same walk without measuring twice what it measured once.
        let mut here: Option<f64> = None;
        let mut came_from: Option<usize> = None;
        let (along, inside, side) = loop {
            let seg = &path.segments[i];
            let (a, d, len) = (seg.start, seg.dir, seg.len);
            let rx = p[0] - a[0];
            let ry = p[1] - a[1];
            let along = rx * d[0] + ry * d[1];
            let inside = along >= 0.0 && along <= len;
            if i < last && came_from != Some(i + 1) {
                let wx = rx - len * d[0];
                let wy = ry - len * d[1];
                let ahead = len - along;
                if !inside || 4.0 * ahead * ahead <= (wx * wx + wy * wy) * seg.kink_end {
                    let distance = *here.get_or_insert_with(|| closest_on_segment(path, i, p).1);
                    let next = closest_on_segment(path, i + 1, p).1;
                    if next < distance {
                        (came_from, here) = (Some(i), Some(next));
                        i += 1;
                        continue;
                    }
                }
            }
            if i > 0
                && came_from != Some(i - 1)
                && (!inside || 4.0 * along * along <= (rx * rx + ry * ry) * seg.kink_start)
            {
                let distance = *here.get_or_insert_with(|| closest_on_segment(path, i, p).1);
                let previous = closest_on_segment(path, i - 1, p).1;
                if previous < distance {
                    (came_from, here) = (Some(i), Some(previous));
                    i -= 1;
                    continue;
                }
            }
            if let Some(closer) = closer_leg(path, i, p) {
                (came_from, here) = (None, None);
                i = closer;
                continue;
            }
            break (along, inside, d[0] * ry - d[1] * rx);
        };
        self.segment = i;
        let seg = &path.segments[i];
        let (a, d) = (seg.start, seg.dir);
        // Inside the segment the perpendicular (cross-product) distance is exact and needs no square root;
        // only beyond an end is the distance to the end point computed.
        let (along, magnitude) = if inside {
            (along, side.abs())
        } else {
            let (clamped, distance_sq) = closest_on_segment(path, i, p);
            (clamped, distance_sq.sqrt())
        };
        let point = [a[0] + along * d[0], a[1] + along * d[1]];
        Projection { segment: i, point, s: seg.arc + along, cross_track: magnitude.copysign(side) }
    }
}

/// On a waypoint path, the segment holding the nearest point of a leg next to segment `i`'s, if that
/// point is strictly closer to `p` than segment `i` is. When the nearest point of segment `i` is the
/// vertex it shares with the next leg and that leg's nearest point is the same vertex (the legs meet at
/// an angle of at most 90° as seen from `p`, e.g. straight on), the leg after it is measured too.
/// "Strictly" has a relative margin far above rounding, so the walk only ever moves to a nearer point and
/// cannot go round in circles between a corner's two sides.
fn closer_leg(path: &Path, i: usize, p: [f64; 2]) -> Option<usize> {
    let leg = *path.leg_of.get(i)? as usize;
    let (along, here) = closest_on_segment(path, i, p);
    let measured = |k: usize| {
        path.legs.get(k).map(|l| {
            let (along, distance_sq) = l.closest(p);
            (along, l.segment_at(along), distance_sq)
        })
    };
    let next = measured(leg + 1);
    let at_end_vertex = i + 1 == path.legs[leg].first + path.legs[leg].count && along >= path.segments[i].len;
    let beyond = match next {
        Some((0.0, ..)) if at_end_vertex => measured(leg + 2),
        _ => None,
    };
    let previous = leg.checked_sub(1).and_then(measured);
    let candidates = [previous, next, beyond];
    let (_, segment, distance_sq) = candidates.into_iter().flatten().min_by(|a, b| a.2.total_cmp(&b.2))?;
    (distance_sq < here * (1.0 - 1e-9)).then_some(segment)
}

/// The distance along polyline segment `i` of the point closest to `p`, and the squared distance to it.
#[inline(always)]
fn closest_on_segment(path: &Path, i: usize, p: [f64; 2]) -> (f64, f64) {
    let seg = &path.segments[i];
    let (a, d) = (seg.start, seg.dir);
    let rx = p[0] - a[0];
    let ry = p[1] - a[1];
    let along = (rx * d[0] + ry * d[1]).max(0.0).min(seg.len);
    let ex = rx - along * d[0];
    let ey = ry - along * d[1];
    (along, ex * ex + ey * ey)
}

/// Euclidean distance.
#[inline]
pub(crate) fn distance(a: [f64; 2], b: [f64; 2]) -> f64 {
    distance_sq(a, b).sqrt()
}

/// Squared Euclidean distance.
#[inline]
pub(crate) fn distance_sq(a: [f64; 2], b: [f64; 2]) -> f64 {
    let dx = b[0] - a[0];
    let dy = b[1] - a[1];
    dx * dx + dy * dy
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn straight_path_projection() {
        let path = Path::from_waypoints(&[[0.0, 0.0], [10.0, 0.0]], 0.25).expect("valid");
        assert_eq!(path.length(), 10.0);
        let mut tracker = Tracker::new();
        let pr = tracker.project(&path, [3.3, 0.5]);
        assert!((pr.s - 3.3).abs() < 1e-12);
        assert!((pr.cross_track - 0.5).abs() < 1e-12);
        let pr = tracker.project(&path, [7.0, -1.25]);
        assert!((pr.cross_track + 1.25).abs() < 1e-12);
    }

    #[test]
    fn corner_vertex_is_closest_outside_a_convex_corner() {
        // An L-shaped path: along +X, then up +Y. A point beyond the corner, down-right, projects to it.
        let path = Path::from_waypoints(&[[0.0, 0.0], [5.0, 0.0], [5.0, 5.0]], 1.0).expect("valid");
        let mut tracker = Tracker::new();
        let pr = tracker.project(&path, [6.0, -1.0]);
        assert_eq!(pr.point, [5.0, 0.0]);
        assert!((pr.cross_track.abs() - 2f64.sqrt()).abs() < 1e-12);
        assert!(pr.cross_track < 0.0, "right of the path");
    }

    #[test]
    fn inside_a_sharp_corner_the_next_leg_is_found() {
        // An L corner at (10, 0): a vehicle cutting it at (9.5, 0.7) is 0.5 m from the next leg, although
        // the last samples of the leg it is leaving are nearer than the next leg's first sample.
        let path = Path::from_waypoints(&[[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]], 0.25).expect("valid");
        let mut tracker = Tracker::new();
        tracker.project(&path, [9.0, 0.1]);
        let pr = tracker.project(&path, [9.5, 0.7]);
        assert!((pr.cross_track.abs() - 0.5).abs() < 1e-12, "{}", pr.cross_track);
        assert_eq!(pr.point, [10.0, 0.7]);
        // A hairpin (180°): the return leg, 0.6 m away, is the nearer one once the vehicle is past it.
        let hairpin = Path::from_waypoints(&[[0.0, 0.0], [10.0, 0.0], [10.0, 1.0], [0.0, 1.0]], 0.25).expect("valid");
        let mut tracker = Tracker::new();
        for x in [8.0, 9.0, 9.9] {
            tracker.project(&hairpin, [x, 0.1]);
        }
        let pr = tracker.project(&hairpin, [10.2, 0.5]);
        assert!((pr.cross_track.abs() - 0.2).abs() < 1e-12, "{}", pr.cross_track);
    }

    #[test]
    fn tracker_does_not_jump_to_a_later_nearby_part() {
        // A U-turn shaped waypoint path whose return leg passes 1 m from the start.
        let path = Path::from_waypoints(&[[0.0, 0.0], [20.0, 0.0], [20.0, 1.0], [0.0, 1.0]], 0.25).expect("valid");
        let mut tracker = Tracker::new();
        let pr = tracker.project(&path, [2.0, 0.9]);
        assert!(pr.s < 3.0, "stayed on the first leg, s = {}", pr.s);
    }

    #[test]
    fn waypoint_errors_are_precise() {
        assert!(matches!(Path::from_waypoints(&[[0.0, 0.0]], 0.25), Err(SimError::InvalidPath(_))));
        assert!(matches!(
            Path::from_waypoints(&[[0.0, 0.0], [f64::NAN, 1.0]], 0.25),
            Err(SimError::InvalidPath(m)) if m.contains("waypoint 1")
        ));
        assert!(Path::from_waypoints(&[[0.0, 0.0], [0.0, 0.0], [1.0, 0.0]], 0.25).is_ok());
    }

    #[test]
    fn paths_that_would_take_unbounded_memory_are_refused_before_allocating() {
        let too_many = |r: Result<Path>| matches!(r, Err(SimError::InvalidPath(m)) if m.contains("at most 1000000"));
        assert!(too_many(Path::from_waypoints(&[[0.0, 0.0], [1e12, 0.0]], 0.25)), "1e12 m segments");
        assert!(too_many(Path::from_waypoints(&[[0.0, 0.0], [f64::MAX, 0.0], [-f64::MAX, 0.0]], 0.25)));
        assert!(too_many(PathSpec { spacing_m: 1e-7, ..PathSpec::generated(2, 20, 10.0) }.build()));
        assert!(too_many(PathSpec::generated(2, u32::MAX, 10.0).build()), "segment count");
        assert!(PathSpec::generated(2, 20, 10.0).build().is_ok(), "the paper's path is far inside the bound");
    }

    #[test]
    fn generated_arcs_end_on_the_grid() {
        let path = Path::from_moves(&[Move::Left, Move::Right, Move::Right, Move::Left], 10.0, 0.25);
        let r = 20.0 / std::f64::consts::PI;
        assert_eq!(path.points()[path.corners()[1]], [r, r]);
        assert_eq!(path.corners().len(), 5);
    }

    proptest! {
        #[test]
        fn generated_paths_make_no_forbidden_turn(seed in any::<u64>(), segments in 1u32..40) {
            let moves = generate_moves(seed, segments);
            prop_assert_eq!(moves.len(), segments as usize);
            let mut h = Heading::PosX;
            for m in moves {
                prop_assert!(h.allowed_moves().contains(&m));
                h = h.after(m).expect("allowed");
            }
        }

        #[test]
        fn generated_segments_have_equal_length(seed in any::<u64>(), segments in 1u32..30, len in 2.0f64..20.0) {
            let moves = generate_moves(seed, segments);
            let path = Path::from_moves(&moves, len, 0.25);
            let r = 2.0 * len / std::f64::consts::PI;
            // A sampled arc is shorter than the true arc by at most its chord-vs-arc error.
            let tolerance = len * 0.25 * 0.25 / (24.0 * r * r) + 1e-9;
            for (k, pair) in path.corners().windows(2).enumerate() {
                let sampled = path.arc_lengths()[pair[1]] - path.arc_lengths()[pair[0]];
                prop_assert!((sampled - len).abs() <= tolerance, "segment {} has length {} ({:?})", k, sampled, moves[k]);
            }
            // Headings never include -X, so x never decreases along the path.
            for pair in path.points().windows(2) {
                prop_assert!(pair[1][0] >= pair[0][0] - 1e-12);
            }
        }

        #[test]
        fn projection_finds_the_nearest_segment_near_the_path(seed in any::<u64>(), offsets in proptest::collection::vec((-2.0f64..2.0, 0.0f64..1.0), 30)) {
            // Against brute force: a point within 2 m of the path, approached from its nearest segment's
            // neighbourhood, projects to the globally nearest distance.
            let path = Path::from_moves(&generate_moves(seed, 6), 10.0, 0.25);
            let mut tracker = Tracker::new();
            for (offset, f) in offsets {
                let s = f * path.length();
                let i = path.arc_lengths().partition_point(|&a| a <= s).clamp(1, path.points().len() - 1) - 1;
                let a = path.points()[i];
                let d = path.segments[i].dir;
                let t = (s - path.arc_lengths()[i]).min(path.segments[i].len);
                let p = [a[0] + t * d[0] - offset * d[1], a[1] + t * d[1] + offset * d[0]];
                tracker.segment = i;
                let pr = tracker.project(&path, p);
                let best = (0..path.segment_count()).map(|k| closest_on_segment(&path, k, p).1).fold(f64::INFINITY, f64::min);
                prop_assert!((pr.cross_track * pr.cross_track - best).abs() < 1e-9, "{} vs {}", pr.cross_track.abs(), best.sqrt());
            }
        }

        #[test]
        fn projection_finds_the_nearest_point_across_waypoint_corners_of_any_angle(
            legs in proptest::collection::vec((0.5f64..6.0, -std::f64::consts::PI..std::f64::consts::PI), 2..9),
            offsets in proptest::collection::vec(-1.0f64..1.0, 1..6),
            spacing in prop_oneof![Just(0.25), 0.05f64..1.0],
        ) {
            // Random legs with turns of up to 180° either way: sharp corners, zig-zags, hairpins and
            // paths that come back close to themselves.
            let mut heading = 0.0f64;
            let mut waypoints = vec![[0.0, 0.0]];
            for (length, turn) in &legs {
                heading += turn;
                let [x, y] = *waypoints.last().expect("non-empty");
                waypoints.push([x + length * heading.cos(), y + length * heading.sin()]);
            }
            let path = Path::from_waypoints(&waypoints, spacing).expect("valid");
            let mut tracker = Tracker::new();
            // A vehicle driving along the path at 5 cm steps, its offset drifting smoothly through
            // `offsets` (as fractions of 0.4 × the shortest leg: a vehicle stays nearer its own leg than
            // half a leg away).
            let reach = 0.4 * legs.iter().map(|l| l.0).fold(f64::INFINITY, f64::min);
            let steps = (path.length() / 0.05) as usize;
            for k in 0..=steps {
                let s = k as f64 * 0.05;
                let x = k as f64 / (steps + 1) as f64 * (offsets.len() - 1) as f64;
                let (j, f) = (x.floor() as usize, x.fract());
                let offset = reach * (offsets[j] + f * (offsets[(j + 1).min(offsets.len() - 1)] - offsets[j]));
                let i = path.arc_lengths().partition_point(|&a| a <= s).clamp(1, path.points().len() - 1) - 1;
                let (a, d) = (path.points()[i], path.segments[i].dir);
                let t = (s - path.arc_lengths()[i]).min(path.segments[i].len);
                let p = [a[0] + t * d[0] - offset * d[1], a[1] + t * d[1] + offset * d[0]];
                let pr = tracker.project(&path, p);
                // The answer is the nearest point of its own leg and of both legs next to it (what the old
                // walk missed inside sharp corners), checked by brute force over those legs' segments.
                // Legs further away are not looked at: a path may pass close to itself (a hairpin's
                // return leg), and the tracker must not jump there.
                let leg = path.leg_of[pr.segment] as i64;
                let best = (0..path.segment_count())
                    .filter(|&j| (path.leg_of[j] as i64 - leg).abs() <= 1)
                    .map(|j| closest_on_segment(&path, j, p).1)
                    .fold(f64::INFINITY, f64::min);
                prop_assert!(
                    (pr.cross_track * pr.cross_track - best).abs() <= 1e-9 * (1.0 + best),
                    "at s = {}: tracker {} on leg {} vs brute force {}", s, pr.cross_track.abs(), leg, best.sqrt()
                );
            }
        }

        #[test]
        fn projection_is_monotone_along_the_path(seed in any::<u64>(), offsets in proptest::collection::vec(-1.5f64..1.5, 50)) {
            let path = Path::from_moves(&generate_moves(seed, 8), 10.0, 0.25);
            let mut tracker = Tracker::new();
            let mut last_s = 0.0;
            let step = path.length() / 400.0;
            for k in 0..=400 {
                // Walk along the path with a slowly varying lateral offset.
                let s = k as f64 * step;
                let offset = offsets[k % offsets.len()] * 0.5;
                let i = path.arc_lengths().partition_point(|&a| a <= s).clamp(1, path.points().len() - 1) - 1;
                let a = path.points()[i];
                let d = path.segments[i].dir;
                let f = (s - path.arc_lengths()[i]).min(path.segments[i].len);
                let p = [a[0] + f * d[0] - offset * d[1], a[1] + f * d[1] + offset * d[0]];
                let pr = tracker.project(&path, p);
                prop_assert!(pr.s >= last_s - 1e-9, "s went back from {} to {}", last_s, pr.s);
                prop_assert!(pr.cross_track.abs() <= offset.abs() + 1e-9, "k {} s {} pr {:?} p {:?}", k, s, pr, p);
                last_s = pr.s;
            }
        }
    }
}
