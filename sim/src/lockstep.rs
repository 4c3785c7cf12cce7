//! The simulation loop, over `W` lanes at once: up to `W` evaluations (genome, scenario), advancing
//! together.
//!
//! # Why lanes
//! One evaluation is a long chain of dependent floating-point operations: each physics step needs the
//! previous one, so a single evaluation leaves most of a core's execution units idle. Evaluations — a
//! genome's scenarios, or several genomes' — are independent of each other. Here every quantity of the
//! state is an array with one entry per lane (a structure of arrays), and every stage of a step —
//! vehicle integration, projection, pure pursuit, adapter, controller, statistics — is a kernel over the
//! lanes written on [`crate::vector`]'s registers, so that one vector instruction serves four lanes on
//! AVX2. What a kernel reads of each lane's
//! path is kept beside it as arrays (the segment its tracker is on, the samples around its pursuit's
//! cursor) and refreshed when it changes, so the usual step loads it with vector loads rather than lane
//! by lane. The localization update draws every lane's deviates at once from a counter-based stream
//! ([`crate::noise`]: no state, no rejection loop) and updates the drifts with selects. The rare cases (a
//! projection that must walk to another segment, pure pursuit's cursor moving, a slew-limited steering
//! `tan`, a late covariance, receiver jumps) are flagged by the kernels and taken lane by lane.
//!
//! # Where the true pose is measured
//! The true pose is projected onto the path (cross-track error, progress, the abort and finish tests)
//! after the physics steps whose pose the next control tick reads — at the control rate, 50 Hz by
//! default — and at a lane's horizon, not after every physics step: the projections were the loop's
//! largest part. The mean cross-track error is the mean over those measurements. Which steps a lane
//! measures depends on its own horizon only, never on the other lanes'.
//!
//! # Why the results cannot differ by a bit
//! Each lane performs exactly the operations of a one-lane evaluation, in the same order, on its own
//! data: the loops only place the same operation of different lanes next to each other, and no operation
//! ever combines two lanes. `W = 1` is the scalar evaluator ([`crate::PreparedScenario::evaluate`]), so
//! the one-lane and many-lane evaluators are one piece of code. Rust never fuses a multiply and an add
//! on its own, and vector and scalar IEEE-754 arithmetic round alike, so the target's vector width
//! does not change a result either. Where a lane-by-lane loop branched, a kernel computes both sides and
//! selects one, so a lane's value is still the one its branch computed. (The kernels replaced loops that
//! ran lane by lane in version 5's first release; the same 600 metrics of `examples/metrics`, bit for
//! bit, and the golden values show that they compute what those did.)
//!
//! Lanes must share the loop's rates (their localization and control ticks then fall on the same
//! steps); everything else — noise, path, vehicle, controller, horizon — may differ. A lane that stops
//! (abort, path end, horizon) is recorded and then left out of the lane-by-lane work; the vector loops
//! keep computing it, because skipping one entry of a vector costs more than computing it.

// A loop over the lanes indexes several arrays with one lane index: that is the structure of arrays,
// not an iterator written out by hand.
#![allow(clippy::needless_range_loop)]

use crate::adapt::{Genome, GenomeLanes};
use crate::control::{PurePursuits, PursuedPoses, TwistControllers};
use crate::delay::DelayLine;
use crate::lanemath::cos_sin_quarter;
use crate::localization::{Condition, ErrorLanes};
use crate::metrics::{Metrics, STOPPED_BELOW_M_S, StopReason, TraceRow, fitness};
use crate::path::{Path, Projections, Trackers};
use crate::scenario::{Rates, Scenario};
use crate::vector::{F64s, Flagged, chunks, flag, on_lanes};
use crate::vehicle::{Actuations, SteeringDelays, StepConstants, Vehicles, rotate};

/// Lanes per group of the lockstep evaluator: 8 f64 lanes fill two 256-bit or one 512-bit vector
/// register per quantity, and a worker's lease holds several genomes' scenarios.
const MAX_LANES: usize = 8;

/// The instructions the simulation loop runs on. Every choice gives the same bits; the choice exists so
/// that tests can show that and benchmarks can measure what the wider instructions gain.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum InstructionSet {
    /// The widest vector instructions this processor has that pay for the group, detected at run time:
    /// on x86-64, AVX-512 for groups of eight lanes (one 512-bit register per quantity) and AVX2 for
    /// smaller groups, which would leave most of a 512-bit register padding (measured: 8 to 20 % slower
    /// than AVX2 for groups of one to four lanes, docs/PERFORMANCE.md); AVX2 where AVX-512 is absent.
    #[default]
    Detected,
    /// On x86-64, AVX2 where present even when AVX-512 is (elsewhere, as `Detected`): what the loop ran
    /// on before it used AVX-512, for tests and benchmarks on processors that have both.
    Avx2,
    /// The target's baseline instructions only (on x86-64, SSE2).
    Baseline,
}

impl InstructionSet {
    /// Every choice, to compare their results.
    pub const ALL: [InstructionSet; 3] = [InstructionSet::Detected, InstructionSet::Avx2, InstructionSet::Baseline];

    /// Runs `op` on the instructions chosen for a group of `W` lanes.
    #[inline(always)]
    fn dispatch<const W: usize, Op: pulp::WithSimd>(self, op: Op) -> Op::Output {
        #[cfg(target_arch = "x86_64")]
        {
            use pulp::Simd;
            if self == InstructionSet::Detected
                && W >= MAX_LANES
                && let Some(avx512) = pulp::x86::V4::try_new()
            {
                return Simd::vectorize(avx512, op);
            }
            if self != InstructionSet::Baseline
                && let Some(avx2) = pulp::x86::V3::try_new()
            {
                return Simd::vectorize(avx2, op);
            }
            Simd::vectorize(pulp::Scalar::new(), op)
        }
        #[cfg(not(target_arch = "x86_64"))]
        match self {
            InstructionSet::Baseline => pulp::Simd::vectorize(pulp::Scalar::new(), op),
            InstructionSet::Detected | InstructionSet::Avx2 => pulp::Arch::new().dispatch(op),
        }
    }
}

/// Evaluates each (genome, scenario, its built path), genomes and scenarios validated, and returns their
/// metrics in order: those with the same rates in groups of up to [`MAX_LANES`] lanes.
pub(crate) fn evaluate_in_groups(
    instructions: InstructionSet,
    evaluations: &[(&Genome, &Scenario, &Path)],
) -> Vec<Metrics> {
    let mut results: Vec<Option<Metrics>> = vec![None; evaluations.len()];
    let mut pending: Vec<usize> = (0..evaluations.len()).collect();
    while let Some(&first) = pending.first() {
        let rates = &evaluations[first].1.rates;
        let (group, rest): (Vec<usize>, Vec<usize>) = pending.iter().partition(|&&i| evaluations[i].1.rates == *rates);
        for chunk in group.chunks(MAX_LANES) {
            let lanes: Vec<(&Genome, &Scenario, &Path)> = chunk.iter().map(|&i| evaluations[i]).collect();
            let metrics = match chunk.len() {
                1 => Lanes::<1>::new(&lanes).run::<false>(instructions, &mut |_| {}),
                2 => Lanes::<2>::new(&lanes).run::<false>(instructions, &mut |_| {}),
                3 | 4 => Lanes::<4>::new(&lanes).run::<false>(instructions, &mut |_| {}),
                _ => Lanes::<MAX_LANES>::new(&lanes).run::<false>(instructions, &mut |_| {}),
            };
            for (&i, m) in chunk.iter().zip(metrics) {
                results[i] = Some(m);
            }
        }
        pending = rest;
    }
    results.into_iter().flatten().collect()
}

/// The state `W` evaluations carry from one physics step to the next.
pub(crate) struct Lanes<'a, const W: usize> {
    genomes: GenomeLanes<W>,
    paths: [&'a Path; W],
    /// Lanes `0..lanes` hold scenarios; the rest, if any, repeat lane 0 and are never live.
    lanes: usize,
    /// 1.0 in the lanes still running (flags are 1.0 where true, for the vector kernels).
    live: [f64; W],
    // Shared by the lanes: the rates.
    dt: f64,
    control_dt: f64,
    control_every: u32,
    localize_every: u32,
    // Countdowns to the next localization and control ticks (cheaper than a modulo per step).
    until_localize: u32,
    until_control: u32,
    steps: u64,
    /// Per lane, how many times the true pose was measured so far (projected onto the path); counts are
    /// doubles, exact far beyond any horizon, for the vector kernels.
    measurements: [f64; W],
    // Per lane: what ends the run, and the controller's speed.
    total_steps: [u64; W],
    /// The fewest `total_steps` of a live lane.
    next_horizon: u64,
    finish_s: [f64; W],
    abort_cross_track: [f64; W],
    target_speed: [f64; W],
    step_constants: StepConstants<W>,
    vehicles: Vehicles<W>,
    /// The steering actuators' dead time and lag, when a lane has them.
    steering_delays: Option<SteeringDelays<W>>,
    /// The pose estimates of past control ticks, when a lane's controller acts on an old one.
    latency: Option<PoseLatency<W>>,
    errors: ErrorLanes<W>,
    condition: [Condition; W],
    /// Per axis (x, y) and lane.
    position_error: [[f64; W]; 2],
    /// cos and sin of the heading error, per lane.
    heading_error: [[f64; W]; 2],
    uncertainty: [f64; W],
    /// The reported Σ's diagonal, per axis and lane (for traces).
    reported_variance: [[f64; W]; 3],
    true_trackers: Trackers<W>,
    true_projections: Projections<W>,
    estimate_trackers: Trackers<W>,
    estimate_projections: Projections<W>,
    pursuits: PurePursuits<W>,
    twist_controllers: TwistControllers<W>,
    actuations: Actuations<W>,
    sum_abs: [f64; W],
    max_abs: [f64; W],
    /// Physics steps after which the vehicle stood still (a double, as `measurements`).
    still_steps: [f64; W],
    metrics: [Option<Metrics>; W],
}

impl<'a, const W: usize> Lanes<'a, W> {
    /// Vehicles at rest at the start of their paths, with the localization's first estimate: lane `l`
    /// evaluates `evaluations[l]`'s genome (validated) on its scenario (validated), whose path is given
    /// built.
    pub(crate) fn new(evaluations: &[(&Genome, &'a Scenario, &'a Path)]) -> Self {
        assert!(!evaluations.is_empty() && evaluations.len() <= W, "1 to {W} scenarios per group of lanes");
        let lane = |l: usize| evaluations[l.min(evaluations.len() - 1)];
        let s: [&'a Scenario; W] = std::array::from_fn(|l| lane(l).1);
        let paths: [&'a Path; W] = std::array::from_fn(|l| lane(l).2);
        let rates: &Rates = &s[0].rates;
        debug_assert!(s.iter().all(|x| x.rates == *rates), "lanes share their rates");
        let dt = 1.0 / rates.physics_hz as f64;
        let localize_period = 1.0 / rates.localization_hz as f64;
        let mut errors = ErrorLanes::new(
            s.map(|s| &s.localization),
            localize_period,
            s.map(|s| s.noise_seed),
            s.map(|s| s.horizon_s),
        );
        let first = errors.advance(pulp::Scalar::new(), 0.0);
        let step_constants = StepConstants::new(s.map(|s| &s.vehicle), dt);
        let control_dt = 1.0 / rates.control_hz as f64;
        let total_steps = s.map(|s| (s.horizon_s * rates.physics_hz as f64).round().max(1.0) as u64);
        let live = std::array::from_fn(|l| flag(l < evaluations.len()));
        Lanes {
            genomes: GenomeLanes::new(std::array::from_fn(|l| lane(l).0)),
            paths,
            lanes: evaluations.len(),
            live,
            dt,
            control_dt,
            control_every: rates.physics_hz / rates.control_hz,
            localize_every: rates.physics_hz / rates.localization_hz,
            until_localize: rates.physics_hz / rates.localization_hz,
            until_control: 0,
            steps: 0,
            measurements: [0.0; W],
            total_steps,
            next_horizon: next_horizon(&total_steps, &live),
            finish_s: std::array::from_fn(|l| paths[l].length() - s[l].end_tolerance_m),
            abort_cross_track: s.map(|s| s.abort_cross_track_m),
            target_speed: s.map(|s| s.controller.target_speed_m_s),
            vehicles: Vehicles::at_rest(&step_constants, paths.map(Path::start)),
            step_constants,
            steering_delays: SteeringDelays::new(s.map(|s| &s.vehicle), dt),
            latency: PoseLatency::new(s.map(|s| (s.localization.pose_latency_s / control_dt).round() as usize)),
            errors,
            condition: first.condition,
            position_error: first.position_error,
            heading_error: cos_sin(&first.heading_error),
            uncertainty: std::array::from_fn(|l| first.uncertainty(l)),
            reported_variance: first.covariance_diagonal,
            true_trackers: Trackers::new(&paths),
            true_projections: Projections::default(),
            estimate_trackers: Trackers::new(&paths),
            estimate_projections: Projections::default(),
            pursuits: PurePursuits::new(),
            twist_controllers: TwistControllers::new(s.map(|s| &s.controller), s.map(|s| &s.vehicle)),
            actuations: Actuations::default(),
            sum_abs: [0.0; W],
            max_abs: [0.0; W],
            still_steps: [0.0; W],
            metrics: [None; W],
        }
    }

    /// Steps until every lane has stopped and returns the lanes' metrics in order. With `TRACE`, `record`
    /// receives every control tick of lane 0 (used with one lane).
    pub(crate) fn run<const TRACE: bool>(
        mut self,
        instructions: InstructionSet,
        record: &mut impl FnMut(TraceRow),
    ) -> Vec<Metrics> {
        instructions.dispatch::<W, _>(ToTheEnd::<W, TRACE, _> { lanes: &mut self, record });
        self.metrics[..self.lanes].iter().flatten().copied().collect()
    }

    /// Advances one physics step (with the localization update and control tick due before it) and
    /// records the metrics of the lanes that stop.
    #[inline(always)]
    fn step<S: pulp::Simd, const TRACE: bool>(&mut self, simd: S, record: &mut impl FnMut(TraceRow)) {
        let t = self.steps as f64 * self.dt;
        if self.until_localize == 0 {
            self.until_localize = self.localize_every;
            self.localize(simd, t);
        }
        self.until_localize -= 1;
        if self.until_control == 0 {
            self.until_control = self.control_every;
            self.control::<S, TRACE>(simd, t, record);
        }
        self.until_control -= 1;
        match &mut self.steering_delays {
            None => self.vehicles.step_on(simd, &self.step_constants, &self.actuations, &self.live),
            Some(delays) => {
                let seen = delays.apply(&self.actuations);
                self.vehicles.step_on(simd, &self.step_constants, &seen, &self.live);
            }
        }
        self.steps += 1;
        // Each lane's true pose is measured where the next control tick will read it, and at the lane's
        // horizon: never because of another lane, so that a lane's results do not depend on its company.
        let control_tick = self.until_control == 0;
        let horizon = self.steps >= self.next_horizon;
        let at_horizon: [f64; W] =
            if horizon { std::array::from_fn(|l| flag(self.steps >= self.total_steps[l])) } else { [0.0; W] };
        let measured: [f64; W] =
            if control_tick { self.live } else { std::array::from_fn(|l| self.live[l] * at_horizon[l]) };
        if control_tick | horizon {
            self.true_trackers.project(
                simd,
                &self.paths,
                (&self.vehicles.x, &self.vehicles.y),
                &measured,
                &mut self.true_projections,
            );
        }
        let stops = on_lanes!(S, simd, |s| self.measure(s, control_tick | horizon, &measured, &at_horizon));
        if stops.any() {
            for l in stops.lanes() {
                self.stop(l);
            }
            self.next_horizon = next_horizon(&self.total_steps, &self.live);
        }
    }

    /// Counts the steps after which each vehicle stands still and, when the true poses were just
    /// `measured` (1.0 in the lanes whose were), adds their cross-track errors to the lanes' statistics.
    /// Flags the lanes that stop: measured and aborted, at the path's end or `at_horizon`.
    #[inline(always)]
    fn measure<S: pulp::Simd>(
        &mut self,
        simd: S,
        any_measured: bool,
        measured: &[f64; W],
        at_horizon: &[f64; W],
    ) -> Flagged<W> {
        let mut stops = Flagged::none();
        let (zero, one) = (F64s::splat(simd, 0.0), F64s::splat(simd, 1.0));
        for chunk in 0..chunks::<S, W>() {
            let load = |array: &[f64; W]| F64s::load(simd, array, chunk);
            let still = load(&self.vehicles.speed).lt(F64s::splat(simd, STOPPED_BELOW_M_S));
            (load(&self.still_steps) + still.select(one, zero)).store(&mut self.still_steps, chunk);
            if !any_measured {
                continue;
            }
            let measured = load(measured).gt(zero);
            let abs = measured.select(load(&self.true_projections.cross_track).abs(), zero);
            (load(&self.measurements) + measured.select(one, zero)).store(&mut self.measurements, chunk);
            (load(&self.sum_abs) + abs).store(&mut self.sum_abs, chunk);
            load(&self.max_abs).max(abs).store(&mut self.max_abs, chunk);
            let stop = measured
                & (abs.gt(load(&self.abort_cross_track))
                    | load(&self.true_projections.s).ge(load(&self.finish_s))
                    | load(at_horizon).gt(zero));
            stops.mark(stop, chunk);
        }
        stops
    }

    /// A localization update of every lane (a lane that stopped is computed and not read).
    #[inline(always)]
    fn localize<S: pulp::Simd>(&mut self, simd: S, t: f64) {
        let samples = self.errors.advance(simd, t);
        self.condition = samples.condition;
        self.position_error = samples.position_error;
        self.heading_error = cos_sin(&samples.heading_error);
        self.uncertainty = std::array::from_fn(|l| samples.uncertainty(l));
        self.reported_variance = samples.covariance_diagonal;
    }

    /// A control tick: each lane's controller reads its estimated pose (true pose + current error), adapts
    /// the look-ahead and twist with the genome, and sets the actuators, which then hold until the next
    /// control tick.
    #[inline(always)]
    fn control<S: pulp::Simd, const TRACE: bool>(&mut self, simd: S, t: f64, record: &mut impl FnMut(TraceRow)) {
        let vehicles = &mut self.vehicles;
        vehicles.renormalize();
        let mut x = [0.0; W];
        let mut y = [0.0; W];
        let mut heading_cos = [0.0; W];
        let mut heading_sin = [0.0; W];
        for l in 0..W {
            x[l] = vehicles.x[l] + self.position_error[0][l];
            y[l] = vehicles.y[l] + self.position_error[1][l];
            let [c, s] = self.heading_error.map(|h| h[l]);
            [heading_cos[l], heading_sin[l]] = rotate([vehicles.heading_cos[l], vehicles.heading_sin[l]], c, s);
        }
        let mut uncertainty = self.uncertainty;
        if let Some(latency) = &mut self.latency {
            latency.exchange(&mut x, &mut y, (&mut heading_cos, &mut heading_sin), &mut uncertainty);
        }
        self.estimate_trackers.project(simd, &self.paths, (&x, &y), &self.live, &mut self.estimate_projections);
        let lookahead = self.genomes.lookahead(simd, &uncertainty);
        let pose = PursuedPoses {
            segment: &self.estimate_projections.segment,
            x: &x,
            y: &y,
            heading_cos: &heading_cos,
            heading_sin: &heading_sin,
        };
        let (v_command, omega_command) =
            self.pursuits.twist(simd, &self.paths, pose, &lookahead, &self.target_speed, &self.live);
        let (v_adapted, omega_adapted) = self.genomes.twist(simd, &v_command, &omega_command, &uncertainty);
        self.actuations =
            self.twist_controllers.actuate(simd, &v_adapted, &omega_adapted, &vehicles.speed, self.control_dt);
        if TRACE {
            record(TraceRow {
                t,
                true_pose: [vehicles.x[0], vehicles.y[0], vehicles.heading_angle(0)],
                estimated_pose: [x[0], y[0], libm::atan2(heading_sin[0], heading_cos[0])],
                uncertainty: uncertainty[0],
                reported_variance: self.reported_variance.map(|axis| axis[0]),
                lookahead_point: self.pursuits.target(0),
                lookahead_nominal_m: self.genomes.l_b[0],
                lookahead_m: lookahead[0],
                v_command: v_command[0],
                omega_command: omega_command[0],
                v_adapted: v_adapted[0],
                omega_adapted: omega_adapted[0],
                steering_command_rad: self.actuations.steering_rad[0],
                speed: vehicles.speed[0],
                cross_track_m: self.true_projections.cross_track[0],
                condition: self.condition[0],
            });
        }
    }

    /// Records the metrics of lane `l`, which stopped after this step, and takes it out of the lane-by-lane
    /// work.
    #[cold]
    fn stop(&mut self, l: usize) {
        let abs = self.true_projections.cross_track[l].abs();
        let progress = self.true_projections.s[l];
        let stop = if abs > self.abort_cross_track[l] {
            StopReason::Aborted
        } else if progress >= self.finish_s[l] {
            StopReason::PathEnd
        } else {
            StopReason::Horizon
        };
        let mean = self.sum_abs[l] / self.measurements[l];
        self.metrics[l] = Some(Metrics {
            fitness: fitness(progress, mean),
            distance_m: progress,
            mean_cross_track_m: mean,
            max_cross_track_m: self.max_abs[l],
            sim_time_s: self.steps as f64 * self.dt,
            still_s: self.still_steps[l] * self.dt,
            stop,
        });
        self.live[l] = 0.0;
    }
}

/// The fewest physics steps to the horizon of a live lane (`u64::MAX` when none is live).
fn next_horizon<const W: usize>(total_steps: &[u64; W], live: &[f64; W]) -> u64 {
    (0..W).filter(|&l| live[l] != 0.0).map(|l| total_steps[l]).min().unwrap_or(u64::MAX)
}

/// Pose estimates of past control ticks, per lane: a controller with latency acts on the estimate (and
/// its uncertainty) of `ticks` control ticks ago; before there was one, on the first.
struct PoseLatency<const W: usize> {
    ticks: [usize; W],
    /// Per lane, the last `ticks` estimates (x, y, heading, uncertainty).
    past: [DelayLine<Estimate>; W],
}

/// A control tick's pose estimate: position, heading (unit vector) and uncertainty u.
type Estimate = ([f64; 2], [f64; 2], f64);

impl<const W: usize> PoseLatency<W> {
    /// `None` when no lane has latency.
    fn new(ticks: [usize; W]) -> Option<Self> {
        ticks.iter().any(|&t| t > 0).then(|| Self { ticks, past: ticks.map(DelayLine::holding_first) })
    }

    /// Stores this tick's estimates and puts the ones the controllers act on in their place.
    fn exchange(
        &mut self,
        x: &mut [f64; W],
        y: &mut [f64; W],
        (heading_cos, heading_sin): (&mut [f64; W], &mut [f64; W]),
        uncertainty: &mut [f64; W],
    ) {
        for l in 0..W {
            if self.ticks[l] == 0 {
                continue;
            }
            let now = ([x[l], y[l]], [heading_cos[l], heading_sin[l]], uncertainty[l]);
            let ([px, py], [hc, hs], u) = self.past[l].exchange(now);
            (x[l], y[l], heading_cos[l], heading_sin[l], uncertainty[l]) = (px, py, hc, hs, u);
        }
    }
}

/// The stepping loop, as an operation that `pulp` compiles once per instruction set (with the loop and
/// everything it inlines inside a function enabled for that set) and runs on the one detected. The
/// `unsafe` of enabling instructions at run time is pulp's, behind its safe interface.
struct ToTheEnd<'l, 'a, 'r, const W: usize, const TRACE: bool, R> {
    lanes: &'l mut Lanes<'a, W>,
    record: &'r mut R,
}

impl<const W: usize, const TRACE: bool, R: FnMut(TraceRow)> pulp::WithSimd for ToTheEnd<'_, '_, '_, W, TRACE, R> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, simd: S) {
        while self.lanes.live.iter().any(|&l| l != 0.0) {
            self.lanes.step::<S, TRACE>(simd, self.record);
        }
    }
}

/// cos and sin of every lane's heading error. Errors are small (σθ is a few hundredths of a radian per
/// metre of position σ), so fdlibm's kernels, exact to an ulp for |a| ≤ π/4, serve every lane without a
/// branch; a lane beyond that (five standard deviations at the largest σ of the presets) is redone with
/// `libm`.
#[inline(always)]
fn cos_sin<const W: usize>(a: &[f64; W]) -> [[f64; W]; 2] {
    let mut out = [[0.0; W]; 2];
    let mut any_large = false;
    for l in 0..W {
        (out[0][l], out[1][l]) = cos_sin_quarter(a[l]);
        any_large |= a[l].abs() > std::f64::consts::FRAC_PI_4;
    }
    if any_large {
        for l in 0..W {
            if a[l].abs() > std::f64::consts::FRAC_PI_4 {
                (out[0][l], out[1][l]) = (libm::cos(a[l]), libm::sin(a[l]));
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn heading_error_cos_sin_is_libms_to_an_ulp_at_every_size() {
        let angles: [f64; 8] = [0.0, 1e-9, -0.01, 0.3, -0.7, 0.785, 1.2, -3.0];
        let [c, s] = cos_sin(&angles);
        for l in 0..8 {
            let close = |x: f64, y: f64| x.to_bits().abs_diff(y.to_bits()) <= 1;
            assert!(close(c[l], libm::cos(angles[l])) && close(s[l], libm::sin(angles[l])), "{}", angles[l]);
        }
    }
}
