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

use serde::{Deserialize, Serialize};

use crate::error::{Result, non_negative, positive};
use crate::path::{Path, distance_sq};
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
#[derive(Debug, Clone, Default)]
pub struct PurePursuit {
    /// Index of the first sample at or beyond the look-ahead circle, from the previous tick.
    cursor: usize,
    /// The look-ahead point of the last tick (for traces).
    target: [f64; 2],
}

impl PurePursuit {
    /// A controller at the start of the path.
    pub fn new() -> Self {
        Self::default()
    }

    /// The look-ahead point the last [`PurePursuit::twist`] steered towards.
    pub fn target(&self) -> [f64; 2] {
        self.target
    }

    /// The twist `(v, ω)` towards the look-ahead point at distance `lookahead` from the estimated pose.
    ///
    /// `segment` is the polyline segment of the estimate's projection; `heading` is the estimated heading as
    /// a unit vector.
    #[inline(always)]
    pub fn twist(
        &mut self,
        path: &Path,
        segment: usize,
        position: [f64; 2],
        heading: [f64; 2],
        lookahead: f64,
        speed: f64,
    ) -> (f64, f64) {
        let points = path.points();
        let n = points.len();
        let first = segment + 1;
        let radius_sq = lookahead * lookahead;
        let mut k = self.cursor.max(first);
        while k > first && distance_sq(points[k - 1], position) >= radius_sq {
            k -= 1;
        }
        while k < n && distance_sq(points[k], position) < radius_sq {
            k += 1;
        }
        self.cursor = k;
        let (target, at_end) = if k == n {
            (points[n - 1], true)
        } else {
            let a = points[k - 1];
            let b = points[k];
            let f = [a[0] - position[0], a[1] - position[1]];
            if f[0] * f[0] + f[1] * f[1] >= radius_sq {
                (b, false)
            } else {
                let d = [b[0] - a[0], b[1] - a[1]];
                let dd = d[0] * d[0] + d[1] * d[1];
                let fd = f[0] * d[0] + f[1] * d[1];
                let ff = f[0] * f[0] + f[1] * f[1];
                let tau = (-fd + (fd * fd - dd * (ff - radius_sq)).sqrt()) / dd;
                ([a[0] + tau * d[0], a[1] + tau * d[1]], false)
            }
        };
        self.target = target;
        let dx = target[0] - position[0];
        let dy = target[1] - position[1];
        let x = heading[0] * dx + heading[1] * dy;
        let y = -heading[1] * dx + heading[0] * dy;
        let r2 = x * x + y * y;
        if (at_end && x <= 0.0) || r2 <= 1e-12 {
            return (0.0, 0.0);
        }
        let curvature = 2.0 * y / r2;
        (speed, curvature * speed)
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
    /// `tan(+max_steering)` and `tan(−max_steering)`: the tangent of a limited steering angle, computed
    /// once instead of on every tick that hits the limit (the same libm call, so the same bits).
    tan_limit: [[f64; 2]; W],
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
            tan_limit: vehicle.map(|v| [libm::tan(v.max_steering_rad), libm::tan(-v.max_steering_rad)]),
            kp: params.map(|p| p.speed_kp),
            ki: params.map(|p| p.speed_ki),
            kd: params.map(|p| p.speed_kd),
            integral_bound: params.map(|p| p.integral_limit / p.speed_ki),
        }
    }

    /// Actuator commands for twists `(v, ω)` given the measured speeds; `dt` is the control period.
    #[inline(always)]
    pub fn actuate(&mut self, v: &[f64; W], omega: &[f64; W], measured_speed: &[f64; W], dt: f64) -> Actuations<W> {
        let mut out = Actuations::default();
        // Below 1 mm/s the steering is held: the ratio ω/|v| means nothing there.
        let moving: [bool; W] = std::array::from_fn(|l| v[l].abs() > 1e-3);
        let tan: [f64; W] = std::array::from_fn(|l| self.wheelbase[l] * omega[l] / v[l].abs());
        let angle: [f64; W] = std::array::from_fn(|l| if moving[l] { libm::atan(tan[l]) } else { 0.0 });
        for l in 0..W {
            let within = angle[l].abs() <= self.max_steering[l];
            let limited = self.max_steering[l].copysign(angle[l]);
            let limited_tan = self.tan_limit[l][usize::from(angle[l].is_sign_negative())];
            if moving[l] {
                self.steering[l] = if within { angle[l] } else { limited };
                self.tan_steering[l] = if within { tan[l] } else { limited_tan };
            }
            let error = v[l] - measured_speed[l];
            if self.ki[l] > 0.0 {
                let bound = self.integral_bound[l];
                self.integral[l] = (self.integral[l] + error * dt).clamp(-bound, bound);
            }
            let derivative = (error - self.last_error[l]) / dt;
            self.last_error[l] = error;
            let throttle = self.kp[l] * error + self.ki[l] * self.integral[l] + self.kd[l] * derivative;
            out.steering_rad[l] = self.steering[l];
            out.tan_steering[l] = self.tan_steering[l];
            out.throttle[l] = throttle.clamp(-1.0, 1.0);
        }
        out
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
        let a = c.actuate(&[1.0], &[0.0], &[0.0], 0.02);
        assert!(a.throttle[0] > 0.99);
        let a = c.actuate(&[0.0], &[0.0], &[2.0], 0.02);
        assert!(a.throttle[0] < 0.0);
        let a = c.actuate(&[1.0], &[0.5], &[1.0], 0.02);
        assert!((a.steering_rad[0] - libm::atan(0.57 * 0.5)).abs() < 1e-12);
        let a = c.actuate(&[1.0], &[50.0], &[1.0], 0.02);
        assert_eq!(a.steering_rad[0], vehicle.max_steering_rad);
        assert_eq!(a.tan_steering[0], libm::tan(vehicle.max_steering_rad));
        let a = c.actuate(&[1.0], &[-50.0], &[1.0], 0.02);
        assert_eq!(
            (a.steering_rad[0], a.tan_steering[0]),
            (-vehicle.max_steering_rad, libm::tan(-vehicle.max_steering_rad))
        );
    }
}
