//! The dynamic single-track vehicle: CommonRoad's `vehicle_dynamics_st` (M. Althoff and G. Würsching,
//! "CommonRoad: Vehicle Models", version 2020a, Section 5, as implemented in the `commonroad-vehicle-models`
//! package 3.0.2, `vehicle_dynamics_st.py`), with its switch to the kinematic single-track model about the
//! centre of mass below 0.1 m/s, its steering and acceleration constraints, and classical fourth-order
//! Runge–Kutta steps — several per physics step where the lateral modes are stiff ([`substeps`]: just
//! above 0.1 m/s the tyre terms, which divide by the speed, make them too fast for one step at 100 Hz, and
//! the state would diverge).
//!
//! State (CommonRoad's order): centre-of-mass position x, y; front steering angle δ; speed v at the centre
//! of mass; yaw angle ψ; yaw rate ψ̇; slip angle β at the centre of mass. Inputs: steering velocity and
//! longitudinal acceleration, both constrained as CommonRoad constrains them (the steering stops at its
//! limits and its rate is bounded; the acceleration is bounded, and above `v_switch` limited by power).
//! The tyres are linear in slip with a load transfer from the longitudinal acceleration: the lateral force
//! of an axle is μ · C_S · F_z · α.
//!
//! Each expression is written in CommonRoad's order of operations, so that the derivatives agree with its
//! Python to rounding (`sim/tests/single_track.rs` checks 1e-12 relative on 1 000 random states and inputs,
//! and a closed-loop trajectory to 1e-9 m, against values its committed script generated).

use serde::{Deserialize, Serialize};

use crate::error::{Result, invalid, positive};

/// Gravity, as CommonRoad sets it.
const G: f64 = 9.81;

/// Below this speed (m/s) CommonRoad switches to the kinematic model, where the tyre model's slip terms,
/// which divide by the speed, are undefined.
pub const KINEMATIC_BELOW_M_S: f64 = 0.1;

/// Mass, inertia, geometry and tyres of the single-track model. Defaults: the 1:5-scale AutoRally
/// platform (Goldfain et al., "AutoRally: An open platform for aggressive autonomous driving", IEEE
/// Control Systems Magazine 39(1), 2019; 0.570 m wheelbase), with the mass, yaw inertia, centre-of-mass
/// position and height and the magic-formula tyre (B = 4, C = 1, D = μ = 1) of the platform's
/// identified model in Georgia Tech's public AutoRally modelling code (github.com/jwknaup/
/// autorally_modelling_control, `cs_model.py`). A linear tyre with that curve's slope at zero slip has
/// C_S = B·C = 4 per radian per unit load.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SingleTrackParams {
    /// Mass, kg (AutoRally: 21.7562).
    pub mass_kg: f64,
    /// Yaw moment of inertia, kg·m² (AutoRally: 1.124).
    pub yaw_inertia_kg_m2: f64,
    /// Distance from the centre of mass to the front axle, m (AutoRally: 0.34; the rear axle is
    /// `wheelbase_m` minus this behind it).
    pub cog_to_front_m: f64,
    /// Height of the centre of mass, m (AutoRally: 0.12).
    pub cog_height_m: f64,
    /// Friction coefficient μ (AutoRally's tyre: 1.0).
    pub friction: f64,
    /// Cornering stiffness of the front tyre per unit load, 1/rad (AutoRally's tyre: 4.0).
    pub cornering_stiffness_front: f64,
    /// Cornering stiffness of the rear tyre per unit load, 1/rad (AutoRally's tyre: 4.0).
    pub cornering_stiffness_rear: f64,
    /// Above this speed the drive's power limits the acceleration to `max_accel · v_switch / v`, m/s
    /// (default 10, AutoRally's default top speed here: no power limit below it).
    pub v_switch_m_s: f64,
}

impl Default for SingleTrackParams {
    fn default() -> Self {
        Self {
            mass_kg: 21.7562,
            yaw_inertia_kg_m2: 1.124,
            cog_to_front_m: 0.34,
            cog_height_m: 0.12,
            friction: 1.0,
            cornering_stiffness_front: 4.0,
            cornering_stiffness_rear: 4.0,
            v_switch_m_s: 10.0,
        }
    }
}

impl SingleTrackParams {
    /// Checks every parameter, the centre of mass between the axles of a `wheelbase_m` vehicle.
    pub fn validate(&self, wheelbase_m: f64) -> Result<()> {
        positive("vehicle.model.mass_kg", self.mass_kg)?;
        positive("vehicle.model.yaw_inertia_kg_m2", self.yaw_inertia_kg_m2)?;
        positive("vehicle.model.cog_to_front_m", self.cog_to_front_m)?;
        if self.cog_to_front_m >= wheelbase_m {
            return Err(invalid(
                "vehicle.model.cog_to_front_m",
                format!("must be below the wheelbase ({wheelbase_m})"),
            ));
        }
        crate::error::non_negative("vehicle.model.cog_height_m", self.cog_height_m)?;
        positive("vehicle.model.friction", self.friction)?;
        positive("vehicle.model.cornering_stiffness_front", self.cornering_stiffness_front)?;
        positive("vehicle.model.cornering_stiffness_rear", self.cornering_stiffness_rear)?;
        positive("vehicle.model.v_switch_m_s", self.v_switch_m_s)
    }
}

/// Everything the derivatives need, derived once from the parameters (CommonRoad's `p`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Model {
    /// Friction coefficient μ (CommonRoad's `p.tire.p_dy1`).
    pub mu: f64,
    /// Front cornering stiffness per unit load C_Sf, 1/rad.
    pub c_sf: f64,
    /// Rear cornering stiffness per unit load C_Sr, 1/rad.
    pub c_sr: f64,
    /// Centre of mass to front axle l_f, m (CommonRoad's `p.a`).
    pub lf: f64,
    /// Centre of mass to rear axle l_r, m (CommonRoad's `p.b`).
    pub lr: f64,
    /// Height of the centre of mass h, m (CommonRoad's `p.h_s`).
    pub h: f64,
    /// Mass m, kg.
    pub m: f64,
    /// Yaw moment of inertia I_z, kg·m².
    pub i_z: f64,
    /// Smallest steering angle, rad (CommonRoad's `p.steering.min`).
    pub steering_min: f64,
    /// Largest steering angle, rad (`p.steering.max`).
    pub steering_max: f64,
    /// Smallest steering velocity, rad/s (`p.steering.v_min`).
    pub steering_v_min: f64,
    /// Largest steering velocity, rad/s (`p.steering.v_max`).
    pub steering_v_max: f64,
    /// Smallest speed, m/s (`p.longitudinal.v_min`).
    pub v_min: f64,
    /// Largest speed, m/s (`p.longitudinal.v_max`).
    pub v_max: f64,
    /// Speed above which the power limits the acceleration, m/s (`p.longitudinal.v_switch`).
    pub v_switch: f64,
    /// Largest acceleration and deceleration, m/s² (`p.longitudinal.a_max`).
    pub a_max: f64,
}

/// A state, in CommonRoad's order: x, y, δ, v, ψ, ψ̇, β.
pub type State = [f64; 7];

/// Right-hand side of the differential equations (CommonRoad's `vehicle_dynamics_st`), inputs
/// (steering velocity, longitudinal acceleration) constrained first.
#[inline(always)]
pub fn derivatives(p: &Model, x: &State, u_init: [f64; 2]) -> State {
    let u = [steering_constraints(p, x[2], u_init[0]), acceleration_constraints(p, x[3], u_init[1])];
    if x[3].abs() < KINEMATIC_BELOW_M_S {
        let lwb = p.lf + p.lr;
        // Each function of each argument is evaluated once (CommonRoad's code calls tan(δ) three times and
        // cos(β) twice), and sin and cos of one argument together: libm's sincos is its sin and cos, bit
        // for bit, with one range reduction. The vehicle stands still in this branch, which at times is
        // a third of a run's steps.
        let (tan_delta, cos_delta) = (libm::tan(x[2]), libm::cos(x[2]));
        let (sin_slip, cos_slip) = libm::sincos(x[6]);
        // CommonRoad's `vehicle_dynamics_ks_cog`, whose own constraints leave `u` as it is.
        let beta = libm::atan(tan_delta * p.lr / lwb);
        let (sin_course, cos_course) = libm::sincos(beta + x[4]);
        let f_ks = [x[3] * cos_course, x[3] * sin_course, u[0], u[1], x[3] * libm::cos(beta) * tan_delta / lwb];
        let d_beta = (p.lr * u[0]) / (lwb * cos_delta.powi(2) * (1.0 + (tan_delta.powi(2) * p.lr / lwb).powi(2)));
        let dd_psi = 1.0 / lwb
            * (u[1] * cos_slip * tan_delta - x[3] * sin_slip * d_beta * tan_delta
                + x[3] * cos_slip * u[0] / cos_delta.powi(2));
        return [f_ks[0], f_ks[1], f_ks[2], f_ks[3], f_ks[4], dd_psi, d_beta];
    }
    let (mu, m, i_z, lf, lr, h) = (p.mu, p.m, p.i_z, p.lf, p.lr, p.h);
    let (c_sf, c_sr) = (p.c_sf, p.c_sr);
    // Normal-load terms of the front and rear axle with the longitudinal load transfer.
    let front = G * lr - u[1] * h;
    let rear = G * lf + u[1] * h;
    // One range reduction for both (the same kernels, and so the same bits, as `sin` and `cos`).
    let (sin, cos) = libm::sincos(x[6] + x[4]);
    [
        x[3] * cos,
        x[3] * sin,
        u[0],
        u[1],
        x[5],
        -mu * m / (x[3] * i_z * (lr + lf)) * (lf.powi(2) * c_sf * front + lr.powi(2) * c_sr * rear) * x[5]
            + mu * m / (i_z * (lr + lf)) * (lr * c_sr * rear - lf * c_sf * front) * x[6]
            + mu * m / (i_z * (lr + lf)) * lf * c_sf * front * x[2],
        (mu / (x[3].powi(2) * (lr + lf)) * (c_sr * rear * lr - c_sf * front * lf) - 1.0) * x[5]
            - mu / (x[3] * (lr + lf)) * (c_sr * rear + c_sf * front) * x[6]
            + mu / (x[3] * (lr + lf)) * (c_sf * front) * x[2],
    ]
}

/// CommonRoad's `steering_constraints`: no steering further past a limit, and a bounded rate.
#[inline(always)]
pub fn steering_constraints(p: &Model, steering_angle: f64, steering_velocity: f64) -> f64 {
    if (steering_angle <= p.steering_min && steering_velocity <= 0.0)
        || (steering_angle >= p.steering_max && steering_velocity >= 0.0)
    {
        0.0
    } else if steering_velocity <= p.steering_v_min {
        p.steering_v_min
    } else if steering_velocity >= p.steering_v_max {
        p.steering_v_max
    } else {
        steering_velocity
    }
}

/// CommonRoad's `acceleration_constraints`: no acceleration past the speed limits, at most `a_max` in
/// either direction, and above `v_switch` at most the power limit `a_max · v_switch / v`.
#[inline(always)]
pub fn acceleration_constraints(p: &Model, velocity: f64, acceleration: f64) -> f64 {
    let pos_limit = if velocity > p.v_switch { p.a_max * p.v_switch / velocity } else { p.a_max };
    if (velocity <= p.v_min && acceleration <= 0.0) || (velocity >= p.v_max && acceleration >= 0.0) {
        0.0
    } else if acceleration <= -p.a_max {
        -p.a_max
    } else if acceleration >= pos_limit {
        pos_limit
    } else {
        acceleration
    }
}

/// RK4's stability limit on the negative real axis is |λ·h| ≈ 2.785; steps stay below this.
pub const STABLE_STEP: f64 = 2.5;

/// Most Runge–Kutta steps one physics step may take (see [`substeps`]); a vehicle that would need more
/// at [`KINEMATIC_BELOW_M_S`] is refused at validation.
pub const MAX_SUBSTEPS: u32 = 64;

/// A bound on the magnitude of the eigenvalues of the lateral dynamics (yaw rate and slip: the
/// Jacobian of their two equations, which are linear in ψ̇ and β) at speed `v`, by Gershgorin's theorem
/// (the larger row sum of magnitudes, each entry bounded term by term so that the bound falls as the
/// speed rises), at the largest acceleration either way (it moves load between the axles). The tyre terms divide by v (and v²), so near the 0.1-m/s switch the modes are stiff — for
/// AutoRally a bound of 670 s⁻¹ at 0.1 m/s, where one 100-Hz Runge–Kutta step diverges — and from walking
/// pace on they are not.
pub fn stiffness(p: &Model, v: f64) -> f64 {
    let v = v.abs().max(KINEMATIC_BELOW_M_S);
    let (mu, m, i_z, lf, lr, h) = (p.mu, p.m, p.i_z, p.lf, p.lr, p.h);
    let (c_sf, c_sr) = (p.c_sf, p.c_sr);
    let bound = |a: f64| {
        let front = G * lr - a * h;
        let rear = G * lf + a * h;
        // ∂ψ̈/∂ψ̇, ∂ψ̈/∂β, ∂β̇/∂ψ̇, ∂β̇/∂β of `derivatives`.
        let yaw_yaw = -mu * m / (v * i_z * (lr + lf)) * (lf.powi(2) * c_sf * front + lr.powi(2) * c_sr * rear);
        let yaw_slip = mu * m / (i_z * (lr + lf)) * (lr * c_sr * rear - lf * c_sf * front);
        let slip_yaw = (mu / (v.powi(2) * (lr + lf)) * (c_sr * rear * lr - c_sf * front * lf)).abs() + 1.0;
        let slip_slip = -mu / (v * (lr + lf)) * (c_sr * rear + c_sf * front);
        (yaw_yaw.abs() + yaw_slip.abs()).max(slip_yaw.abs() + slip_slip.abs())
    };
    bound(-p.a_max).max(bound(p.a_max))
}

/// How many equal Runge–Kutta steps a physics step of `dt` from speed `v` takes: enough that each stays
/// within [`STABLE_STEP`] of the [`stiffness`] bound, at most [`MAX_SUBSTEPS`] — one at ordinary speeds,
/// and one where the step cannot leave the kinematic form (`|v| + a_max·dt` below the switch: standing
/// still, say), whose equations have no fast modes.
pub fn substeps(p: &Model, v: f64, dt: f64) -> u32 {
    if v.abs() + p.a_max * dt < KINEMATIC_BELOW_M_S {
        return 1;
    }
    ((stiffness(p, v) * dt / STABLE_STEP).ceil() as u32).clamp(1, MAX_SUBSTEPS)
}

/// Physics steps of one length for one vehicle: [`substeps`] classical Runge–Kutta steps each, their
/// number chosen from the speed at the step's start (found without computing the bound at speeds where
/// it allows one step, since it falls as the speed rises).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Integrator {
    model: Model,
    dt: f64,
    /// From this speed up one Runge–Kutta step per physics step is enough.
    one_step_from: f64,
}

impl Integrator {
    /// Steps of `dt` seconds for `model`.
    pub fn new(model: Model, dt: f64) -> Self {
        // Bisection for the speed at which the bound allows one step (within 1e-9 m/s, above it).
        let (mut low, mut high) = (0.0, 1.0);
        while substeps(&model, high, dt) > 1 {
            high *= 2.0;
        }
        for _ in 0..64 {
            let middle = 0.5 * (low + high);
            if substeps(&model, middle, dt) > 1 { low = middle } else { high = middle }
        }
        Self { model, dt, one_step_from: high }
    }

    /// The model.
    pub fn model(&self) -> &Model {
        &self.model
    }

    /// One physics step with the inputs held.
    pub fn step(&self, x: &State, u: [f64; 2]) -> State {
        let n = if x[3].abs() >= self.one_step_from { 1 } else { substeps(&self.model, x[3], self.dt) };
        let h = self.dt / f64::from(n);
        let mut state = *x;
        for _ in 0..n {
            state = rk4_step(&self.model, &state, u, h);
        }
        state
    }
}

/// One classical Runge–Kutta step of `dt` seconds with the inputs held.
#[inline(always)]
pub fn rk4_step(p: &Model, x: &State, u: [f64; 2], dt: f64) -> State {
    let along = |x: &State, k: &State, h: f64| -> State { std::array::from_fn(|i| x[i] + h * k[i]) };
    let k1 = derivatives(p, x, u);
    let k2 = derivatives(p, &along(x, &k1, 0.5 * dt), u);
    let k3 = derivatives(p, &along(x, &k2, 0.5 * dt), u);
    let k4 = derivatives(p, &along(x, &k3, dt), u);
    std::array::from_fn(|i| x[i] + dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]))
}
