//! The vehicle: a kinematic bicycle about the rear axle with AutoRally's geometry and actuator limits.
//!
//! State: rear-axle position (x, y), heading θ, speed v ≥ 0 and front steering angle δ. Per fixed step `dt`:
//!
//! ```text
//! δ ← δ + clamp(δ_cmd − δ, ±steering_rate·dt),  |δ| ≤ max_steering
//! a = throttle·max_accel (throttle > 0)  or  throttle·max_brake (throttle < 0)
//! ω = v·tan δ / wheelbase,  θ_mid = θ + ω·dt/2
//! (x, y) ← (x, y) + v·dt·(cos θ_mid, sin θ_mid),  θ ← θ + ω·dt
//! v ← clamp(v + a·dt, 0, top_speed)
//! ```
//!
//! The heading is kept as a unit vector and rotated by small angles from a fifth-order Taylor series of
//! `ω·dt/2` (error below 1e-13 for any reachable step), and renormalised once per control tick: no sine or
//! cosine per step, and no dependence on the platform's libm.

use serde::{Deserialize, Serialize};

use crate::error::{Result, non_negative, positive};

/// Geometry and actuator limits of the vehicle. Defaults are AutoRally's (EvoRally's base platform).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleParams {
    /// Distance between axles, metres (AutoRally: 0.570).
    pub wheelbase_m: f64,
    /// Largest front steering angle, radians (AutoRally: 21° = 0.3665).
    pub max_steering_rad: f64,
    /// Steering servo slew rate, radians per second (AutoRally: about 8).
    pub steering_rate_rad_s: f64,
    /// Acceleration at full throttle, m/s² (default 2.0).
    pub max_accel_m_s2: f64,
    /// Deceleration at full brake, m/s² (default 4.0).
    pub max_brake_m_s2: f64,
    /// Top speed, m/s (default 10.0; the controller commands far less).
    pub top_speed_m_s: f64,
}

impl Default for VehicleParams {
    fn default() -> Self {
        Self {
            wheelbase_m: 0.570,
            max_steering_rad: 21.0_f64.to_radians(),
            steering_rate_rad_s: 8.0,
            max_accel_m_s2: 2.0,
            max_brake_m_s2: 4.0,
            top_speed_m_s: 10.0,
        }
    }
}

impl VehicleParams {
    /// Checks every parameter is finite and in range.
    pub fn validate(&self) -> Result<()> {
        positive("vehicle.wheelbase_m", self.wheelbase_m)?;
        positive("vehicle.max_steering_rad", self.max_steering_rad)?;
        if self.max_steering_rad >= std::f64::consts::FRAC_PI_2 {
            return Err(crate::error::invalid("vehicle.max_steering_rad", "must be below π/2"));
        }
        positive("vehicle.steering_rate_rad_s", self.steering_rate_rad_s)?;
        non_negative("vehicle.max_accel_m_s2", self.max_accel_m_s2)?;
        non_negative("vehicle.max_brake_m_s2", self.max_brake_m_s2)?;
        positive("vehicle.top_speed_m_s", self.top_speed_m_s)
    }
}

/// Actuator commands held over a physics step, one per lane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Actuations<const W: usize> {
    /// Wanted steering angle, radians (clamped to the limit by the vehicle).
    pub steering_rad: [f64; W],
    /// `tan(steering_rad)`, which the controller knows without a libm call (it is `wheelbase·ω/|v|`); the
    /// vehicle uses it when the steering reaches the wanted angle within the step.
    pub tan_steering: [f64; W],
    /// Throttle in `[0, 1]` when positive, brake in `[-1, 0]` when negative.
    pub throttle: [f64; W],
}

impl<const W: usize> Default for Actuations<W> {
    fn default() -> Self {
        Self { steering_rad: [0.0; W], tan_steering: [0.0; W], throttle: [0.0; W] }
    }
}

impl Actuations<1> {
    /// Commands for one vehicle: a steering angle and a throttle (positive) or brake (negative).
    pub fn new(steering_rad: f64, throttle: f64) -> Self {
        Self { steering_rad: [steering_rad], tan_steering: [libm::tan(steering_rad)], throttle: [throttle] }
    }
}

/// The true state of `W` vehicles, one per lane of a lockstep evaluation, as a structure of arrays: the
/// same quantity of every lane lies side by side, so each line of [`Vehicles::step`] is one loop over the
/// lanes that the compiler turns into vector instructions. `W = 1` is a single vehicle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Vehicles<const W: usize> {
    /// Rear-axle position x, metres.
    pub x: [f64; W],
    /// Rear-axle position y, metres.
    pub y: [f64; W],
    /// Heading as a unit vector: cos θ.
    pub heading_cos: [f64; W],
    /// Heading as a unit vector: sin θ.
    pub heading_sin: [f64; W],
    /// Forward speed, m/s.
    pub speed: [f64; W],
    /// Front steering angle, radians.
    pub steering: [f64; W],
    /// `tan(steering)`, recomputed only when the steering angle changes.
    tan_steering: [f64; W],
}

impl<const W: usize> Vehicles<W> {
    /// Vehicles at rest, lane `l` at `starts[l].0` facing along the unit vector `starts[l].1`.
    pub fn at_rest(starts: [([f64; 2], [f64; 2]); W]) -> Self {
        Self {
            x: starts.map(|s| s.0[0]),
            y: starts.map(|s| s.0[1]),
            heading_cos: starts.map(|s| s.1[0]),
            heading_sin: starts.map(|s| s.1[1]),
            speed: [0.0; W],
            steering: [0.0; W],
            tan_steering: [0.0; W],
        }
    }

    /// Rescales the headings to unit length. Each step's rotation preserves length to about 1e-16, so the
    /// simulation loop calls this once per control tick rather than every step; one Newton step
    /// (1/|h| ≈ (3 − |h|²)/2 near 1) avoids a square root and a division.
    #[inline(always)]
    pub fn renormalize(&mut self) {
        for l in 0..W {
            let (c, s) = (self.heading_cos[l], self.heading_sin[l]);
            let correction = 1.5 - 0.5 * (c * c + s * s);
            self.heading_cos[l] = c * correction;
            self.heading_sin[l] = s * correction;
        }
    }

    /// The heading angle θ of lane `l` in radians.
    pub fn heading_angle(&self, l: usize) -> f64 {
        libm::atan2(self.heading_sin[l], self.heading_cos[l])
    }

    /// Advances every lane by one fixed step: the steering lane by lane (it branches, and the slew-limited
    /// case needs a `tan`), then the integration as one loop over the lanes without branches.
    #[inline(always)]
    pub fn step(&mut self, k: &StepConstants<W>, command: &Actuations<W>) {
        for l in 0..W {
            let wanted = command.steering_rad[l].max(-k.max_steering[l]).min(k.max_steering[l]);
            // In lockstep the lanes' steering changes on the same steps (those after a control tick), so
            // this branch is as predictable as in a single evaluation.
            if wanted != self.steering[l] {
                let change = wanted - self.steering[l];
                let limit = k.max_steering_change[l];
                if change.abs() <= limit && wanted == command.steering_rad[l] {
                    self.steering[l] = wanted;
                    self.tan_steering[l] = command.tan_steering[l];
                } else {
                    self.steering[l] += change.max(-limit).min(limit);
                    self.tan_steering[l] = libm::tan(self.steering[l]);
                }
            }
        }
        for l in 0..W {
            let throttle = command.throttle[l].clamp(-1.0, 1.0);
            let accel = if throttle >= 0.0 { throttle * k.max_accel[l] } else { throttle * k.max_brake[l] };
            let speed = self.speed[l];
            let half_turn = speed * self.tan_steering[l] * k.half_dt_per_wheelbase[l];
            let (c, s) = small_angle_cos_sin(half_turn);
            // The midpoint heading moves the position; the full turn (double angle, computed beside it
            // rather than as a second rotation after it) moves the heading.
            let heading = [self.heading_cos[l], self.heading_sin[l]];
            let mid = rotate(heading, c, s);
            let travel = speed * k.dt;
            self.x[l] += travel * mid[0];
            self.y[l] += travel * mid[1];
            let turned = rotate(heading, c * c - s * s, 2.0 * c * s);
            self.heading_cos[l] = turned[0];
            self.heading_sin[l] = turned[1];
            self.speed[l] = (speed + accel * k.dt).max(0.0).min(k.top_speed[l]);
        }
    }
}

/// Per-step constants of every lane, derived once from [`VehicleParams`] and the step length (shared by
/// the lanes), so the step itself divides nothing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepConstants<const W: usize> {
    dt: f64,
    half_dt_per_wheelbase: [f64; W],
    max_steering: [f64; W],
    max_steering_change: [f64; W],
    max_accel: [f64; W],
    max_brake: [f64; W],
    top_speed: [f64; W],
}

impl<const W: usize> StepConstants<W> {
    /// Constants for steps of `dt` seconds, lane `l` with vehicle `params[l]`.
    pub fn new(params: [&VehicleParams; W], dt: f64) -> Self {
        Self {
            dt,
            half_dt_per_wheelbase: params.map(|p| 0.5 * dt / p.wheelbase_m),
            max_steering: params.map(|p| p.max_steering_rad),
            max_steering_change: params.map(|p| p.steering_rate_rad_s * dt),
            max_accel: params.map(|p| p.max_accel_m_s2),
            max_brake: params.map(|p| p.max_brake_m_s2),
            top_speed: params.map(|p| p.top_speed_m_s),
        }
    }
}

/// cos and sin of a small angle by their Taylor series to fifth order.
#[inline(always)]
fn small_angle_cos_sin(a: f64) -> (f64, f64) {
    let a2 = a * a;
    let cos = 1.0 - a2 * (0.5 - a2 * (1.0 / 24.0));
    let sin = a * (1.0 - a2 * (1.0 / 6.0 - a2 * (1.0 / 120.0)));
    (cos, sin)
}

/// Rotates a vector by the angle whose cosine and sine are given.
#[inline(always)]
pub(crate) fn rotate(v: [f64; 2], cos: f64, sin: f64) -> [f64; 2] {
    [v[0] * cos - v[1] * sin, v[0] * sin + v[1] * cos]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_autorally_and_valid() {
        let p = VehicleParams::default();
        assert_eq!(p.wheelbase_m, 0.570);
        assert!((p.max_steering_rad - 0.366_519).abs() < 1e-6);
        p.validate().expect("defaults are valid");
    }

    #[test]
    fn constant_steering_drives_the_bicycle_circle() {
        let params = VehicleParams::default();
        let k = StepConstants::new([&params], 0.01);
        let mut v = Vehicles::at_rest([([0.0, 0.0], [1.0, 0.0])]);
        v.speed = [1.0];
        let delta = 0.2;
        // Let the steering settle, then drive a full circle of radius L / tan δ.
        v.step(&k, &Actuations::new(delta, 0.0));
        let start = [v.x[0], v.y[0]];
        let radius = params.wheelbase_m / libm::tan(delta);
        let steps = (2.0 * std::f64::consts::PI * radius / 0.01).round() as usize;
        for _ in 0..steps {
            v.step(&k, &Actuations::new(delta, 0.0));
        }
        let dx = v.x[0] - start[0];
        let dy = v.y[0] - start[1];
        assert!((dx * dx + dy * dy).sqrt() < 0.01, "closed the circle within 1 cm");
        assert!(((v.heading_cos[0].powi(2) + v.heading_sin[0].powi(2)) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn limits_are_enforced() {
        let params = VehicleParams::default();
        let k = StepConstants::new([&params], 0.01);
        let mut v = Vehicles::at_rest([([0.0, 0.0], [1.0, 0.0])]);
        v.step(&k, &Actuations::new(1.0, 5.0));
        assert!((v.steering[0] - 0.08).abs() < 1e-12, "slew-rate limited");
        assert_eq!(v.tan_steering[0], libm::tan(0.08), "tan of the slewed angle");
        for _ in 0..100 {
            v.step(&k, &Actuations::new(1.0, 1.0));
        }
        assert_eq!(v.steering[0], params.max_steering_rad);
        assert!((v.speed[0] - 2.02).abs() < 1e-9, "full throttle accelerates at max_accel");
        for _ in 0..200 {
            v.step(&k, &Actuations::new(0.0, -1.0));
        }
        assert_eq!(v.speed[0], 0.0, "brakes to a stop, never reverses");
    }
}
