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
//!
//! With `model = { kind = "single_track" }` a lane is CommonRoad's dynamic single-track vehicle instead
//! ([`crate::single_track`]): the servo asks for the steering velocity that reaches the wanted angle
//! within the step (bounded by the steering rate), the drive for the throttle's acceleration, and a
//! Runge–Kutta step integrates the seven states; positions and heading handed to the rest of the loop are
//! the rear axle's, as the kinematic model's are.
//!
//! Either model may have a steering actuator with dead time and a first-order lag
//! ([`SteeringDelays`]): the angle the servo aims for is the commanded one of `steering_dead_time_s` ago,
//! passed through a lag of time constant `steering_time_constant_s`.

use pulp::Simd;
use serde::{Deserialize, Serialize};

use crate::delay::DelayLine;
use crate::error::{Result, invalid, non_negative, positive};
use crate::lanemath::sin_cos_lanes;
use crate::localization::is_zero;
use crate::single_track::{self, SingleTrackParams};
use crate::vector::{F64s, Flagged, chunks_of, fills, on_lanes};

/// Longest steering dead time or lag time constant, seconds.
pub const MAX_STEERING_DELAY_S: f64 = 1.0;

/// How a vehicle moves.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum VehicleModel {
    /// The kinematic bicycle about the rear axle (the default, and the paper's).
    #[default]
    Kinematic,
    /// CommonRoad's dynamic single-track model ([`crate::single_track`]), with these parameters.
    SingleTrack(SingleTrackParams),
}

impl VehicleModel {
    /// Whether it is the kinematic model (which stored scenarios leave out, so that theirs keep their
    /// hashes).
    pub fn is_kinematic(&self) -> bool {
        matches!(self, VehicleModel::Kinematic)
    }
}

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
    /// How the vehicle moves (default the kinematic bicycle). Left out of the JSON when kinematic.
    #[serde(default, skip_serializing_if = "VehicleModel::is_kinematic")]
    pub model: VehicleModel,
    /// Steering dead time, seconds: the servo acts on the command of this long ago (default 0, at most
    /// 1; whole physics steps). Left out of the JSON when 0.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub steering_dead_time_s: f64,
    /// Time constant of the steering actuator's first-order lag, seconds (default 0: none, at most 1).
    /// Left out of the JSON when 0.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub steering_time_constant_s: f64,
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
            model: VehicleModel::Kinematic,
            steering_dead_time_s: 0.0,
            steering_time_constant_s: 0.0,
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
        positive("vehicle.top_speed_m_s", self.top_speed_m_s)?;
        for (field, seconds) in [
            ("vehicle.steering_dead_time_s", self.steering_dead_time_s),
            ("vehicle.steering_time_constant_s", self.steering_time_constant_s),
        ] {
            non_negative(field, seconds)?;
            if seconds > MAX_STEERING_DELAY_S {
                return Err(invalid(field, format!("must be at most {MAX_STEERING_DELAY_S} s")));
            }
        }
        match &self.model {
            VehicleModel::Kinematic => Ok(()),
            VehicleModel::SingleTrack(p) => p.validate(self.wheelbase_m),
        }
    }

    /// Whether its steering actuator has a dead time or a lag.
    pub fn has_steering_delays(&self) -> bool {
        self.steering_dead_time_s > 0.0 || self.steering_time_constant_s > 0.0
    }

    /// The single-track model's constants, for a single-track vehicle.
    pub fn single_track(&self) -> Option<single_track::Model> {
        let VehicleModel::SingleTrack(p) = &self.model else { return None };
        Some(single_track::Model {
            mu: p.friction,
            c_sf: p.cornering_stiffness_front,
            c_sr: p.cornering_stiffness_rear,
            lf: p.cog_to_front_m,
            lr: self.wheelbase_m - p.cog_to_front_m,
            h: p.cog_height_m,
            m: p.mass_kg,
            i_z: p.yaw_inertia_kg_m2,
            steering_min: -self.max_steering_rad,
            steering_max: self.max_steering_rad,
            steering_v_min: -self.steering_rate_rad_s,
            steering_v_max: self.steering_rate_rad_s,
            v_min: 0.0,
            v_max: self.top_speed_m_s,
            v_switch: p.v_switch_m_s,
            a_max: self.max_accel_m_s2.max(self.max_brake_m_s2),
        })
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
    /// Single-track lanes' state ([`single_track::State`]: centre of mass, steering, speed, yaw, yaw rate,
    /// slip); unused in kinematic lanes.
    dynamic: [single_track::State; W],
}

impl<const W: usize> Vehicles<W> {
    /// Vehicles at rest, lane `l`'s rear axle at `starts[l].0` facing along the unit vector `starts[l].1`.
    pub fn at_rest(k: &StepConstants<W>, starts: [([f64; 2], [f64; 2]); W]) -> Self {
        Self {
            x: starts.map(|s| s.0[0]),
            y: starts.map(|s| s.0[1]),
            heading_cos: starts.map(|s| s.1[0]),
            heading_sin: starts.map(|s| s.1[1]),
            speed: [0.0; W],
            steering: [0.0; W],
            tan_steering: [0.0; W],
            dynamic: std::array::from_fn(|l| match &k.single_track[l] {
                None => [0.0; 7],
                Some(integrator) => {
                    let ([x, y], [c, s]) = starts[l];
                    let lr = integrator.model().lr;
                    [x + lr * c, y + lr * s, 0.0, 0.0, libm::atan2(s, c), 0.0, 0.0]
                }
            }),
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

    /// Advances every lane by one fixed step (on the target's baseline instructions; the simulation loop
    /// calls its crate-private `step_on` with the ones it runs on).
    pub fn step(&mut self, k: &StepConstants<W>, command: &Actuations<W>) {
        self.step_on(pulp::Scalar::new(), k, command, &[1.0; W]);
    }

    /// Advances every lane by one fixed step, in `S`'s vectors: the servos and the integration without
    /// branches; a lane whose servo slews at its rate limit then takes libm's `tan` of its new angle. Lanes
    /// of the single-track model, if any, take their own step instead, where `live` is 1.0 (a lane that
    /// stopped is never read again, and its integration is the costliest work of a step).
    #[inline(always)]
    pub(crate) fn step_on<S: Simd>(&mut self, simd: S, k: &StepConstants<W>, command: &Actuations<W>, live: &[f64; W]) {
        if let Some(lanes) = &k.single_track_lanes {
            self.step_single_track_lanes(simd, k, lanes, command, live);
            return;
        }
        self.step_kinematic(simd, k, command);
    }

    /// The kinematic step of every lane.
    #[inline(always)]
    fn step_kinematic<S: Simd>(&mut self, simd: S, k: &StepConstants<W>, command: &Actuations<W>) {
        on_lanes!(S, simd, |simd| {
            let (zero, one) = (F64s::splat(simd, 0.0), F64s::splat(simd, 1.0));
            let mut slewed = Flagged::<W>::none();
            for chunk in 0..chunks_of::<_, W>(simd) {
                let load = |array: &[f64; W]| F64s::load(simd, array, chunk);
                let commanded = load(&command.steering_rad);
                let max_steering = load(&k.max_steering);
                let wanted = commanded.max(-max_steering).min(max_steering);
                let steering = load(&self.steering);
                let change = wanted - steering;
                let limit = load(&k.max_steering_change);
                // The command is reached within the step (its tangent is the controller's), or the servo
                // slews at its rate.
                let changed = !wanted.eq(steering);
                if !changed.any() {
                    // On most steps between commands every servo is where it was told to be.
                    continue;
                }
                let reached = change.abs().le(limit) & wanted.eq(commanded);
                let slewing = steering + change.max(-limit).min(limit);
                changed.select(reached.select(wanted, slewing), steering).store(&mut self.steering, chunk);
                let tan_steering = (changed & reached).select(load(&command.tan_steering), load(&self.tan_steering));
                tan_steering.store(&mut self.tan_steering, chunk);
                slewed.mark(changed & !reached, chunk);
            }
            for l in slewed.lanes() {
                self.tan_steering[l] = libm::tan(self.steering[l]);
            }
            for chunk in 0..chunks_of::<_, W>(simd) {
                let load = |array: &[f64; W]| F64s::load(simd, array, chunk);
                let throttle = load(&command.throttle).clamp(-one, one);
                let accel = throttle * throttle.ge(zero).select(load(&k.max_accel), load(&k.max_brake));
                let speed = load(&self.speed);
                let half_turn = speed * load(&self.tan_steering) * load(&k.half_dt_per_wheelbase);
                // cos and sin of the small angle by their Taylor series to fifth order.
                let a2 = half_turn * half_turn;
                let c = 1.0 - a2 * (0.5 - a2 * (1.0 / 24.0));
                let s = half_turn * (1.0 - a2 * (1.0 / 6.0 - a2 * (1.0 / 120.0)));
                // The midpoint heading moves the position; the full turn (double angle, computed beside it
                // rather than as a second rotation after it) moves the heading.
                let (heading_cos, heading_sin) = (load(&self.heading_cos), load(&self.heading_sin));
                let travel = speed * k.dt;
                (load(&self.x) + travel * (heading_cos * c - heading_sin * s)).store(&mut self.x, chunk);
                (load(&self.y) + travel * (heading_cos * s + heading_sin * c)).store(&mut self.y, chunk);
                let (c2, s2) = (c * c - s * s, 2.0 * c * s);
                (heading_cos * c2 - heading_sin * s2).store(&mut self.heading_cos, chunk);
                (heading_cos * s2 + heading_sin * c2).store(&mut self.heading_sin, chunk);
                (speed + accel * k.dt).max(zero).min(load(&k.top_speed)).store(&mut self.speed, chunk);
            }
        });
    }

    /// A step of a group with single-track lanes: those integrate their dynamics, the others their
    /// kinematics (computed for every lane, which leaves the dynamic state alone, and overwritten in the
    /// single-track ones). The live single-track lanes' Runge–Kutta steps run in `S`'s vectors
    /// ([`single_track::ModelLanes::step_on`]); a lane it cannot take (at low speed, say) takes its
    /// [`single_track::Integrator::step`], the same arithmetic one lane at a time. Out of the loop's line
    /// (a kinematic group never comes here); its kernels re-enter `S`'s instructions through pulp.
    // One lane index into several arrays: the structure of arrays, not an iterator written out by hand.
    #[allow(clippy::needless_range_loop)]
    #[inline(never)]
    fn step_single_track_lanes<S: Simd>(
        &mut self,
        simd: S,
        k: &StepConstants<W>,
        lanes: &single_track::ModelLanes<W>,
        command: &Actuations<W>,
        live: &[f64; W],
    ) {
        if !k.all_single_track {
            self.step_kinematic(simd, k, command);
        }
        let mut inputs = [[0.0; W]; 2];
        for l in 0..W {
            let wanted = command.steering_rad[l].max(-k.max_steering[l]).min(k.max_steering[l]);
            // The servo asks for the angle within the step; the model's constraints bound its rate.
            inputs[0][l] = (wanted - self.dynamic[l][2]) / k.dt;
            let throttle = command.throttle[l].clamp(-1.0, 1.0);
            inputs[1][l] = if throttle >= 0.0 { throttle * k.max_accel[l] } else { throttle * k.max_brake[l] };
        }
        // Lanes too few to fill a register take Integrator::step one by one (the kernel's bits, and on
        // pulp::Scalar the kernel's selects compute what libm's branches skip).
        let kernel = fills::<S, W>().then(|| {
            let state: [[f64; W]; 7] = std::array::from_fn(|i| std::array::from_fn(|l| self.dynamic[l][i]));
            lanes.step_on(simd, &state, [&inputs[0], &inputs[1]])
        });
        let mut yaw = [0.0; W];
        for l in (0..W).filter(|&l| live[l] != 0.0) {
            let Some(integrator) = &k.single_track[l] else { continue };
            let mut next: single_track::State = match &kernel {
                Some((stepped, elsewhere)) if !elsewhere.is(l) => std::array::from_fn(|i| stepped[i][l]),
                _ => integrator.step(&self.dynamic[l], [inputs[0][l], inputs[1][l]]),
            };
            // The drive does not reverse: a braking step that ends below zero ends at rest.
            next[3] = next[3].max(0.0);
            self.dynamic[l] = next;
            yaw[l] = next[4];
        }
        let (sin, cos) = sin_cos_lanes(simd, &yaw);
        for l in (0..W).filter(|&l| live[l] != 0.0) {
            let Some(integrator) = &k.single_track[l] else { continue };
            let next = self.dynamic[l];
            let (s, c) = (sin[l], cos[l]);
            let lr = integrator.model().lr;
            self.x[l] = next[0] - lr * c;
            self.y[l] = next[1] - lr * s;
            self.heading_cos[l] = c;
            self.heading_sin[l] = s;
            self.speed[l] = next[3];
            self.steering[l] = next[2];
        }
    }
}

/// A steering actuator's dead time and first-order lag, per lane: what the servo aims for is the
/// command of `steering_dead_time_s` ago (in whole physics steps), lagged with time constant
/// `steering_time_constant_s` (exactly discretised: each step closes `1 − e^(−dt/τ)` of the gap).
#[derive(Debug, Clone)]
pub struct SteeringDelays<const W: usize> {
    /// Per lane, the commands of the last `steering_dead_time_s` (zeros before there were any).
    lines: [DelayLine<f64>; W],
    lagged: [f64; W],
    gain: [f64; W],
    active: [bool; W],
    /// Kinematic lanes use the tangent of the angle (single-track ones integrate the angle itself).
    needs_tan: [bool; W],
}

impl<const W: usize> SteeringDelays<W> {
    /// The actuators of lanes `params`, for steps of `dt` seconds; `None` when no lane has a delay.
    pub fn new(params: [&VehicleParams; W], dt: f64) -> Option<Self> {
        if !params.iter().any(|p| p.has_steering_delays()) {
            return None;
        }
        let dead_steps = params.map(|p| (p.steering_dead_time_s / dt).round() as usize);
        Some(Self {
            lines: dead_steps.map(|steps| DelayLine::new(steps, 0.0)),
            lagged: [0.0; W],
            gain: params.map(|p| {
                if p.steering_time_constant_s > 0.0 { 1.0 - libm::exp(-dt / p.steering_time_constant_s) } else { 1.0 }
            }),
            active: params.map(VehicleParams::has_steering_delays),
            needs_tan: params.map(|p| p.single_track().is_none()),
        })
    }

    /// This step's commands as the servos see them.
    pub fn apply(&mut self, command: &Actuations<W>) -> Actuations<W> {
        let mut seen = *command;
        for l in 0..W {
            if !self.active[l] {
                continue;
            }
            let delayed = self.lines[l].exchange(command.steering_rad[l]);
            self.lagged[l] += self.gain[l] * (delayed - self.lagged[l]);
            seen.steering_rad[l] = self.lagged[l];
            if self.needs_tan[l] {
                seen.tan_steering[l] = libm::tan(self.lagged[l]);
            }
        }
        seen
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
    /// Single-track lanes' integrators (`None`: kinematic).
    single_track: [Option<single_track::Integrator>; W],
    /// The single-track lanes' models for the lane kernel of their step, if any lane has one.
    single_track_lanes: Option<single_track::ModelLanes<W>>,
    all_single_track: bool,
}

impl<const W: usize> StepConstants<W> {
    /// Constants for steps of `dt` seconds, lane `l` with vehicle `params[l]`.
    pub fn new(params: [&VehicleParams; W], dt: f64) -> Self {
        let single_track = params.map(|p| p.single_track().map(|model| single_track::Integrator::new(model, dt)));
        Self {
            dt,
            half_dt_per_wheelbase: params.map(|p| 0.5 * dt / p.wheelbase_m),
            max_steering: params.map(|p| p.max_steering_rad),
            max_steering_change: params.map(|p| p.steering_rate_rad_s * dt),
            max_accel: params.map(|p| p.max_accel_m_s2),
            max_brake: params.map(|p| p.max_brake_m_s2),
            top_speed: params.map(|p| p.top_speed_m_s),
            single_track_lanes: single_track::ModelLanes::new(&single_track),
            single_track,
            all_single_track: params.iter().all(|p| p.single_track().is_some()),
        }
    }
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
        let mut v = Vehicles::at_rest(&k, [([0.0, 0.0], [1.0, 0.0])]);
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

    fn single_track() -> VehicleParams {
        VehicleParams { model: VehicleModel::SingleTrack(SingleTrackParams::default()), ..VehicleParams::default() }
    }

    #[test]
    fn the_single_track_defaults_are_autorally_with_the_centre_of_mass_between_the_axles() {
        let params = single_track();
        params.validate().expect("valid");
        let model = params.single_track().expect("single-track");
        assert_eq!((model.m, model.i_z, model.lf), (21.7562, 1.124, 0.34));
        assert!((model.lf + model.lr - 0.570).abs() < 1e-15);
        assert_eq!((model.mu * model.c_sf, model.steering_max), (4.0, params.max_steering_rad));
        let beyond = VehicleParams {
            model: VehicleModel::SingleTrack(SingleTrackParams { cog_to_front_m: 0.6, ..SingleTrackParams::default() }),
            ..VehicleParams::default()
        };
        assert!(beyond.validate().expect_err("outside").to_string().contains("cog_to_front_m"));
        assert_eq!(VehicleParams::default().single_track(), None);
    }

    #[test]
    fn at_a_walking_pace_the_single_track_vehicle_turns_as_its_linear_tyres_say() {
        // At 1 m/s with δ = 0.2 the tyres barely slip (0.36 m/s² of lateral acceleration). AutoRally's
        // cornering stiffness is proportional to each axle's load, so the vehicle is neutral-steering:
        // its steady yaw rate is v·δ/L, the kinematic one's v·tan δ/L (1.4 % more, the linear tyre's
        // small-angle slip).
        let dt = 0.005;
        let (kinematic, dynamic) = (VehicleParams::default(), single_track());
        let k = StepConstants::new([&kinematic, &dynamic], dt);
        let mut v = Vehicles::at_rest(&k, [([0.0, 0.0], [1.0, 0.0]); 2]);
        let command = Actuations { steering_rad: [0.2; 2], tan_steering: [libm::tan(0.2); 2], throttle: [0.0; 2] };
        for step in 0..4000 {
            // Up to 1 m/s at 0.5 m/s² on both, then hold it.
            let throttle = if step < 400 { 0.25 } else { 0.0 };
            v.step(&k, &Actuations { throttle: [throttle; 2], ..command });
        }
        assert!((v.speed[1] - 1.0).abs() < 1e-6 && (v.speed[0] - 1.0).abs() < 1e-6, "{:?}", v.speed);
        let yaw_rate = v.dynamic[1][5];
        assert!((yaw_rate / (0.2 / 0.570) - 1.0).abs() < 1e-3, "ψ̇ = {yaw_rate}");
        assert!(v.dynamic[1][6].abs() < 0.1, "a small slip angle: {}", v.dynamic[1][6]);
        // Both rear axles stay on circles about their turning centres: the kinematic one's of radius
        // L / tan δ exactly.
        let radius = 0.570 / libm::tan(0.2);
        let centre = [0.0, radius];
        assert!(((v.x[0] - centre[0]).hypot(v.y[0] - centre[1]) - radius).abs() < 1e-3);
    }

    #[test]
    fn steering_dead_time_and_lag_delay_what_the_servo_aims_for() {
        let dt = 0.01;
        let params = VehicleParams { steering_dead_time_s: 0.05, steering_time_constant_s: 0.1, ..Default::default() };
        let mut delays = SteeringDelays::new([&params], dt).expect("delays");
        let command = Actuations::new(0.2, 0.0);
        let seen: Vec<f64> = (0..40).map(|_| delays.apply(&command).steering_rad[0]).collect();
        assert!(seen[..5].iter().all(|&a| a == 0.0), "nothing for 5 steps: {:?}", &seen[..6]);
        let gain = 1.0 - libm::exp(-0.1);
        assert!((seen[5] - 0.2 * gain).abs() < 1e-15, "then the lag's first step");
        // After 0.05 s dead and 3.5 time constants, within e^-3.5 of the command.
        assert!((seen[39] - 0.2).abs() < 0.2 * libm::exp(-3.4) && seen[39] < 0.2);
        assert!(SteeringDelays::new([&VehicleParams::default()], dt).is_none(), "none without delays");
    }

    #[test]
    fn limits_are_enforced() {
        let params = VehicleParams::default();
        let k = StepConstants::new([&params], 0.01);
        let mut v = Vehicles::at_rest(&k, [([0.0, 0.0], [1.0, 0.0])]);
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
