//! The two-stage path-following controller the paper adapts.
//!
//! # Stage 1: pure pursuit (Autoware's formulation)
//! From the *estimated* pose, the look-ahead point is where a circle of radius L around the vehicle meets the
//! path ahead of the estimate's projection, interpolated between polyline samples. In the vehicle frame the
//! point is (x, y), the curvature is `κ = 2y / (x² + y²)` and the twist is `(v, κ·v)` with `v` the target
//! speed. If the estimate is farther than L from the path, the next sample ahead is the target (steer back
//! to the path); if the path's end lies within L, the end is the target; if that end is behind the vehicle
//! there is no target and the twist is zero (stop).
//!
//! The search keeps a cursor, so a control tick costs amortized O(1) instead of walking L/spacing samples.
//!
//! # Stage 2: twist → actuators
//! Steering `δ = atan(wheelbase·ω / |v|)` (held when `|v|` is nearly zero), limited by the vehicle; a PID loop
//! on speed error gives throttle (positive) or brake (negative) in `[−1, 1]`, with a clamped integral.

use pulp::Simd;
use serde::{Deserialize, Serialize};

use crate::error::{Result, non_negative, positive};
use crate::lanemath::atan;
use crate::path::{Path, distance_sq};
use crate::vector::{F64s, Flagged, chunks, chunks_of, flag, on_lanes};
use crate::vehicle::{Actuations, VehicleParams};

/// Parameters of both controller stages.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerParams {
    /// Speed pure pursuit commands, m/s (default 1.0).
    pub target_speed_m_s: f64,
    /// Proportional gain of the speed loop, throttle per m/s (default 1.0).
    pub speed_kp: f64,
    /// Integral gain, throttle per m (default 0.2).
    pub speed_ki: f64,
    /// Derivative gain, throttle per m/s² (default 0).
    pub speed_kd: f64,
    /// Bound on the integral term's contribution to throttle (anti-windup, default 0.5).
    pub integral_limit: f64,
}

impl Default for ControllerParams {
    fn default() -> Self {
        Self { target_speed_m_s: 1.0, speed_kp: 1.0, speed_ki: 0.2, speed_kd: 0.0, integral_limit: 0.5 }
    }
}

impl ControllerParams {
    /// Checks every parameter.
    pub fn validate(&self) -> Result<()> {
        positive("controller.target_speed_m_s", self.target_speed_m_s)?;
        non_negative("controller.speed_kp", self.speed_kp)?;
        non_negative("controller.speed_ki", self.speed_ki)?;
        non_negative("controller.speed_kd", self.speed_kd)?;
        non_negative("controller.integral_limit", self.integral_limit)
    }
}

/// Stage 1: pure pursuit with an incremental look-ahead search.
#[derive(Debug, Clone)]
pub struct PurePursuit {
    lanes: PurePursuits<1>,
}

impl Default for PurePursuit {
    fn default() -> Self {
        Self::new()
    }
}

impl PurePursuit {
    /// A controller at the start of the path.
    pub fn new() -> Self {
        Self { lanes: PurePursuits::new() }
    }

    /// The look-ahead point the last [`PurePursuit::twist`] steered towards.
    pub fn target(&self) -> [f64; 2] {
        self.lanes.target(0)
    }

    /// The twist `(v, ω)` towards the look-ahead point at distance `lookahead` from the estimated pose.
    ///
    /// `segment` is the polyline segment of the estimate's projection; `heading` is the estimated heading as
    /// a unit vector.
    pub fn twist(
        &mut self,
        path: &Path,
        segment: usize,
        position: [f64; 2],
        heading: [f64; 2],
        lookahead: f64,
        speed: f64,
    ) -> (f64, f64) {
        let pose = PursuedPoses {
            segment: &[segment as f64],
            x: &[position[0]],
            y: &[position[1]],
            heading_cos: &[heading[0]],
            heading_sin: &[heading[1]],
        };
        let ([v], [omega]) = self.lanes.twist(pulp::Scalar::new(), &[path], pose, &[lookahead], &[speed], &[1.0]);
        (v, omega)
    }
}

/// What pure pursuit reads of `W` lanes' estimated poses: the segment of each one's projection, its
/// position and its heading as a unit vector.
#[derive(Clone, Copy)]
pub(crate) struct PursuedPoses<'p, const W: usize> {
    /// The segment index as a double ([`crate::path::Projections::segment`]).
    pub segment: &'p [f64; W],
    pub x: &'p [f64; W],
    pub y: &'p [f64; W],
    pub heading_cos: &'p [f64; W],
    pub heading_sin: &'p [f64; W],
}

/// Pure pursuit for `W` lanes, as a structure of arrays: each lane's cursor, and the two samples around
/// it (the last inside the look-ahead circle and the first at or beyond it), kept beside it so that the
/// usual tick — the cursor stays — loads every lane's samples with one vector load per coordinate.
#[derive(Debug, Clone)]
pub(crate) struct PurePursuits<const W: usize> {
    /// Index of the first sample at or beyond the look-ahead circle, from the previous tick (a double,
    /// exact, for the kernels that compare it), and 1.0 where it is the path's sample count (no sample
    /// beyond the circle).
    cursor: [f64; W],
    at_end: [f64; W],
    /// Samples `cursor − 1` and `min(cursor, n − 1)`.
    inside_x: [f64; W],
    inside_y: [f64; W],
    beyond_x: [f64; W],
    beyond_y: [f64; W],
    /// The look-ahead point of the last tick (for traces).
    target_x: [f64; W],
    target_y: [f64; W],
}

impl<const W: usize> PurePursuits<W> {
    /// Controllers at the start of their paths (cursor 0, before any sample a tick can ask for, so the
    /// first tick searches).
    pub(crate) fn new() -> Self {
        Self {
            cursor: [0.0; W],
            at_end: [0.0; W],
            inside_x: [0.0; W],
            inside_y: [0.0; W],
            beyond_x: [0.0; W],
            beyond_y: [0.0; W],
            target_x: [0.0; W],
            target_y: [0.0; W],
        }
    }

    /// Lane `l`'s look-ahead point of the last tick.
    pub(crate) fn target(&self, l: usize) -> [f64; 2] {
        [self.target_x[l], self.target_y[l]]
    }

    /// Each lane's twist `(v, ω)` towards its look-ahead point at distance `lookahead[l]` from its
    /// estimated pose, for the lanes where `live` is 1.0 (the others get `(0, 0)`).
    ///
    /// From the estimate's projection, the look-ahead point is where the circle of radius L around the
    /// vehicle meets the path ahead, interpolated between samples; if the estimate is farther than L from
    /// the path, the next sample ahead is the target; if the path's end lies within L, the end is the
    /// target, and if that end is behind the vehicle there is no target and the twist is zero. The usual
    /// case of the search (the cursor stays) is tested for all lanes at once; a lane where it fails walks
    /// its cursor; then every lane's target and twist are computed in `S`'s vectors.
    #[inline(always)]
    pub(crate) fn twist<S: Simd>(
        &mut self,
        simd: S,
        paths: &[&Path; W],
        pose: PursuedPoses<'_, W>,
        lookahead: &[f64; W],
        speed: &[f64; W],
        live: &[f64; W],
    ) -> ([f64; W], [f64; W]) {
        let search = on_lanes!(S, simd, |s| self.cursor_stays(s, pose, lookahead, live));
        for l in search.lanes() {
            self.search(l, paths[l], pose.segment[l] as usize + 1, [pose.x[l], pose.y[l]], lookahead[l]);
        }
        on_lanes!(S, simd, |s| self.steer(s, pose, lookahead, speed, live))
    }

    /// Flags the live lanes whose cursor moves this tick: it is behind the sample after the projection
    /// (the search's `first`), the sample before it is not inside the circle, or the sample at it is.
    #[inline(always)]
    fn cursor_stays<S: Simd>(
        &self,
        simd: S,
        pose: PursuedPoses<'_, W>,
        lookahead: &[f64; W],
        live: &[f64; W],
    ) -> Flagged<W> {
        let mut search = Flagged::none();
        let zero = F64s::splat(simd, 0.0);
        for chunk in 0..chunks::<S, W>() {
            let load = |array: &[f64; W]| F64s::load(simd, array, chunk);
            let (x, y) = (load(pose.x), load(pose.y));
            let radius_sq = load(lookahead) * load(lookahead);
            let (cursor, first) = (load(&self.cursor), load(pose.segment) + 1.0);
            // `distance_sq(sample, position)`, as the search computes it.
            let (dx, dy) = (x - load(&self.inside_x), y - load(&self.inside_y));
            let inside = (dx * dx + dy * dy).lt(radius_sq);
            let (dx, dy) = (x - load(&self.beyond_x), y - load(&self.beyond_y));
            let beyond = (dx * dx + dy * dy).ge(radius_sq);
            let at_end = load(&self.at_end).gt(zero);
            let stays = first.le(cursor) & (cursor.le(first) | inside) & (at_end | beyond);
            search.mark(load(live).gt(zero) & !stays, chunk);
        }
        search
    }

    /// Moves lane `l`'s cursor to the first sample at or beyond the circle, from sample `first` on.
    #[inline(never)]
    fn search(&mut self, l: usize, path: &Path, first: usize, position: [f64; 2], lookahead: f64) {
        let points = path.points();
        let n = points.len();
        let radius_sq = lookahead * lookahead;
        let mut k = (self.cursor[l] as usize).max(first);
        while k > first && distance_sq(points[k - 1], position) >= radius_sq {
            k -= 1;
        }
        while k < n && distance_sq(points[k], position) < radius_sq {
            k += 1;
        }
        self.cursor[l] = k as f64;
        self.at_end[l] = flag(k == n);
        [self.inside_x[l], self.inside_y[l]] = points[k - 1];
        [self.beyond_x[l], self.beyond_y[l]] = points[k.min(n - 1)];
    }

    /// The target and twist of every lane from its cursor's samples.
    #[inline(always)]
    fn steer<S: Simd>(
        &mut self,
        simd: S,
        pose: PursuedPoses<'_, W>,
        lookahead: &[f64; W],
        speed: &[f64; W],
        live: &[f64; W],
    ) -> ([f64; W], [f64; W]) {
        let (mut v, mut omega) = ([0.0; W], [0.0; W]);
        let zero = F64s::splat(simd, 0.0);
        for chunk in 0..chunks::<S, W>() {
            let load = |array: &[f64; W]| F64s::load(simd, array, chunk);
            let (px, py) = (load(pose.x), load(pose.y));
            let radius_sq = load(lookahead) * load(lookahead);
            let (ax, ay, bx, by) =
                (load(&self.inside_x), load(&self.inside_y), load(&self.beyond_x), load(&self.beyond_y));
            let at_end = load(&self.at_end).gt(zero);
            // Where the circle leaves the segment from the sample inside it to the one beyond: `a + τ·d`.
            let (fx, fy) = (ax - px, ay - py);
            let ff = fx * fx + fy * fy;
            let (dx, dy) = (bx - ax, by - ay);
            let dd = dx * dx + dy * dy;
            let fd = fx * dx + fy * dy;
            let tau = (-fd + (fd * fd - dd * (ff - radius_sq)).sqrt()) / dd;
            // At the end the sample beyond is the end; when even the inside sample is outside the circle
            // (the estimate is far from the path) it is the next sample ahead.
            let on_sample = at_end | ff.ge(radius_sq);
            let target_x = on_sample.select(bx, ax + tau * dx);
            let target_y = on_sample.select(by, ay + tau * dy);
            target_x.store(&mut self.target_x, chunk);
            target_y.store(&mut self.target_y, chunk);
            let (heading_cos, heading_sin) = (load(pose.heading_cos), load(pose.heading_sin));
            let (dx, dy) = (target_x - px, target_y - py);
            let x = heading_cos * dx + heading_sin * dy;
            let y = -heading_sin * dx + heading_cos * dy;
            let r2 = x * x + y * y;
            let stop = (at_end & x.le(zero)) | r2.le(F64s::splat(simd, 1e-12)) | !load(live).gt(zero);
            let curvature = 2.0 * y / r2;
            let speed = load(speed);
            stop.select(zero, speed).store(&mut v, chunk);
            stop.select(zero, curvature * speed).store(&mut omega, chunk);
        }
        (v, omega)
    }
}

/// Stage 2: twist to steering and throttle/brake, for `W` lanes as a structure of arrays (see
/// [`crate::vehicle::Vehicles`]); `W = 1` is one controller.
#[derive(Debug, Clone)]
pub struct TwistControllers<const W: usize> {
    integral: [f64; W],
    last_error: [f64; W],
    steering: [f64; W],
    tan_steering: [f64; W],
    wheelbase: [f64; W],
    max_steering: [f64; W],
    /// `tan(+max_steering)` and `tan(−max_steering)` per lane: the tangent of a limited steering angle,
    /// computed once instead of on every tick that hits the limit (the same libm call, so the same bits).
    tan_limit: [[f64; W]; 2],
    kp: [f64; W],
    ki: [f64; W],
    kd: [f64; W],
    /// `integral_limit / ki`, the bound of the integral state; unused when `ki` is 0.
    integral_bound: [f64; W],
}

impl<const W: usize> TwistControllers<W> {
    /// Controllers with zeroed PID state and straight wheels, lane `l` with `params[l]` and `vehicle[l]`.
    pub fn new(params: [&ControllerParams; W], vehicle: [&VehicleParams; W]) -> Self {
        Self {
            integral: [0.0; W],
            last_error: [0.0; W],
            steering: [0.0; W],
            tan_steering: [0.0; W],
            wheelbase: vehicle.map(|v| v.wheelbase_m),
            max_steering: vehicle.map(|v| v.max_steering_rad),
            tan_limit: [
                vehicle.map(|v| libm::tan(v.max_steering_rad)),
                vehicle.map(|v| libm::tan(-v.max_steering_rad)),
            ],
            kp: params.map(|p| p.speed_kp),
            ki: params.map(|p| p.speed_ki),
            kd: params.map(|p| p.speed_kd),
            integral_bound: params.map(|p| p.integral_limit / p.speed_ki),
        }
    }

    /// Actuator commands for twists `(v, ω)` given the measured speeds; `dt` is the control period.
    ///
    /// Computed in `S`'s vectors, without branches: what a lane would skip (the steering when it stands,
    /// the integral without an integral gain) is computed and not selected; `atan` is
    /// fdlibm's, branch-free, with libm's bits.
    #[inline(always)]
    pub fn actuate<S: Simd>(
        &mut self,
        simd: S,
        v: &[f64; W],
        omega: &[f64; W],
        measured_speed: &[f64; W],
        dt: f64,
    ) -> Actuations<W> {
        on_lanes!(S, simd, |simd| {
            let mut out = Actuations::default();
            let c = |value: f64| F64s::splat(simd, value);
            for chunk in 0..chunks_of::<_, W>(simd) {
                let load = |array: &[f64; W]| F64s::load(simd, array, chunk);
                let (v, omega) = (load(v), load(omega));
                // Below 1 mm/s the steering is held: the ratio ω/|v| means nothing there.
                let moving = v.abs().gt(c(1e-3));
                let tan = load(&self.wheelbase) * omega / v.abs();
                let angle = atan(tan);
                let max_steering = load(&self.max_steering);
                let within = angle.abs().le(max_steering);
                let limited = max_steering.copysign(angle);
                let limited_tan = angle.is_sign_negative().select(load(&self.tan_limit[1]), load(&self.tan_limit[0]));
                let steering = moving.select(within.select(angle, limited), load(&self.steering));
                let tan_steering = moving.select(within.select(tan, limited_tan), load(&self.tan_steering));
                steering.store(&mut self.steering, chunk);
                tan_steering.store(&mut self.tan_steering, chunk);
                let error = v - load(measured_speed);
                let bound = load(&self.integral_bound);
                let ki = load(&self.ki);
                let integral = load(&self.integral);
                let integral = ki.gt(c(0.0)).select((integral + error * dt).clamp(-bound, bound), integral);
                integral.store(&mut self.integral, chunk);
                let derivative = (error - load(&self.last_error)) / dt;
                error.store(&mut self.last_error, chunk);
                let throttle = load(&self.kp) * error + ki * integral + load(&self.kd) * derivative;
                steering.store(&mut out.steering_rad, chunk);
                tan_steering.store(&mut out.tan_steering, chunk);
                throttle.clamp(c(-1.0), c(1.0)).store(&mut out.throttle, chunk);
            }
            out
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::path::Tracker;

    #[test]
    fn pure_pursuit_on_a_straight_line() {
        let path = Path::from_waypoints(&[[0.0, 0.0], [50.0, 0.0]], 0.25).expect("valid");
        let mut pp = PurePursuit::new();
        let mut tracker = Tracker::new();
        // On the path, facing along it: straight ahead, κ = 0.
        let p = [10.0, 0.0];
        let seg = tracker.project(&path, p).segment;
        let (v, w) = pp.twist(&path, seg, p, [1.0, 0.0], 2.0, 1.0);
        assert_eq!((v, w), (1.0, 0.0));
        // 0.5 m right of the path: target at (x, 0.5) with x² + 0.25 = 4, κ = 2·0.5/4 = 0.25.
        let p = [10.0, -0.5];
        let seg = tracker.project(&path, p).segment;
        let (_, w) = pp.twist(&path, seg, p, [1.0, 0.0], 2.0, 1.0);
        assert!((w - 0.25).abs() < 1e-12, "ω = {w}");
    }

    #[test]
    fn no_target_past_the_end_stops() {
        let path = Path::from_waypoints(&[[0.0, 0.0], [5.0, 0.0]], 0.25).expect("valid");
        let mut pp = PurePursuit::new();
        let mut tracker = Tracker::new();
        let p = [5.5, 0.0];
        let seg = tracker.project(&path, p).segment;
        assert_eq!(pp.twist(&path, seg, p, [1.0, 0.0], 2.0, 1.0), (0.0, 0.0));
        // Before the end with the end inside the circle: the end is the target.
        let p = [4.0, 0.0];
        let seg = tracker.project(&path, p).segment;
        assert_eq!(pp.twist(&path, seg, p, [1.0, 0.0], 2.0, 1.0), (1.0, 0.0));
    }

    #[test]
    fn far_from_the_path_steers_to_the_next_sample() {
        let path = Path::from_waypoints(&[[0.0, 0.0], [50.0, 0.0]], 0.25).expect("valid");
        let mut pp = PurePursuit::new();
        let mut tracker = Tracker::new();
        let p = [10.0, 3.0];
        let seg = tracker.project(&path, p).segment;
        let (_, w) = pp.twist(&path, seg, p, [1.0, 0.0], 2.0, 1.0);
        assert!(w < 0.0, "turns right, towards the path");
    }

    #[test]
    fn speed_loop_accelerates_brakes_and_steers() {
        let params = ControllerParams::default();
        let vehicle = VehicleParams::default();
        let mut c = TwistControllers::new([&params], [&vehicle]);
        let a = c.actuate(pulp::Scalar::new(), &[1.0], &[0.0], &[0.0], 0.02);
        assert!(a.throttle[0] > 0.99);
        let a = c.actuate(pulp::Scalar::new(), &[0.0], &[0.0], &[2.0], 0.02);
        assert!(a.throttle[0] < 0.0);
        let a = c.actuate(pulp::Scalar::new(), &[1.0], &[0.5], &[1.0], 0.02);
        assert!((a.steering_rad[0] - libm::atan(0.57 * 0.5)).abs() < 1e-12);
        let a = c.actuate(pulp::Scalar::new(), &[1.0], &[50.0], &[1.0], 0.02);
        assert_eq!(a.steering_rad[0], vehicle.max_steering_rad);
        assert_eq!(a.tan_steering[0], libm::tan(vehicle.max_steering_rad));
        let a = c.actuate(pulp::Scalar::new(), &[1.0], &[-50.0], &[1.0], 0.02);
        assert_eq!(
            (a.steering_rad[0], a.tan_steering[0]),
            (-vehicle.max_steering_rad, libm::tan(-vehicle.max_steering_rad))
        );
    }
}
