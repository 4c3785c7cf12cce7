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

use pulp::Simd;
use serde::{Deserialize, Serialize};

use crate::error::{Result, invalid, positive};
use crate::lanemath::sin_cos;
use crate::vector::{F64s, Flagged, Mask, chunks, on_lanes};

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

/// The single-track models of `W` lanes as a structure of arrays, for a lane kernel of their physics
/// step: [`Integrator::step`]'s operations in `S`'s vectors, for the lanes whose step is one Runge–Kutta
/// step in the dynamic form (from [`Integrator`]'s one-step speed up, where every lane of a running
/// vehicle spends nearly all its steps).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct ModelLanes<const W: usize> {
    /// Each of [`Model`]'s parameters, one entry per lane.
    model: ModelFields<[f64; W]>,
    one_step_from: [f64; W],
    /// The physics step, the same for every lane.
    dt: f64,
}

/// [`Model`]'s parameters, each a `T`: every lane's (`[f64; W]`), or a chunk's lanes in
/// registers.
#[derive(Debug, Clone, Copy, PartialEq)]
struct ModelFields<T> {
    mu: T,
    c_sf: T,
    c_sr: T,
    lf: T,
    lr: T,
    h: T,
    m: T,
    i_z: T,
    steering_min: T,
    steering_max: T,
    steering_v_min: T,
    steering_v_max: T,
    v_min: T,
    v_max: T,
    v_switch: T,
    a_max: T,
}

impl<T> ModelFields<T> {
    /// Each parameter through `f`.
    #[inline(always)]
    fn map<U>(&self, f: impl Fn(&T) -> U) -> ModelFields<U> {
        ModelFields {
            mu: f(&self.mu),
            c_sf: f(&self.c_sf),
            c_sr: f(&self.c_sr),
            lf: f(&self.lf),
            lr: f(&self.lr),
            h: f(&self.h),
            m: f(&self.m),
            i_z: f(&self.i_z),
            steering_min: f(&self.steering_min),
            steering_max: f(&self.steering_max),
            steering_v_min: f(&self.steering_v_min),
            steering_v_max: f(&self.steering_v_max),
            v_min: f(&self.v_min),
            v_max: f(&self.v_max),
            v_switch: f(&self.v_switch),
            a_max: f(&self.a_max),
        }
    }
}

impl<const W: usize> ModelFields<[f64; W]> {
    /// Every lane's parameters, lane `l`'s from `models[l]`.
    fn of_lanes(models: [&Model; W]) -> Self {
        ModelFields {
            mu: models.map(|p| p.mu),
            c_sf: models.map(|p| p.c_sf),
            c_sr: models.map(|p| p.c_sr),
            lf: models.map(|p| p.lf),
            lr: models.map(|p| p.lr),
            h: models.map(|p| p.h),
            m: models.map(|p| p.m),
            i_z: models.map(|p| p.i_z),
            steering_min: models.map(|p| p.steering_min),
            steering_max: models.map(|p| p.steering_max),
            steering_v_min: models.map(|p| p.steering_v_min),
            steering_v_max: models.map(|p| p.steering_v_max),
            v_min: models.map(|p| p.v_min),
            v_max: models.map(|p| p.v_max),
            v_switch: models.map(|p| p.v_switch),
            a_max: models.map(|p| p.a_max),
        }
    }
}

/// A state of the lanes of one chunk, component by component.
type StateLanes<S> = [F64s<S>; 7];

impl<const W: usize> ModelLanes<W> {
    /// The lanes' integrators (all of one physics step); a lane without one computes the first lane's
    /// model, and is not read. `None` when no lane has one.
    pub(crate) fn new(integrators: &[Option<Integrator>; W]) -> Option<Self> {
        let first = integrators.iter().flatten().next()?;
        let of = |l: usize| integrators[l].as_ref().unwrap_or(first);
        Some(Self {
            model: ModelFields::of_lanes(std::array::from_fn(|l| &of(l).model)),
            one_step_from: std::array::from_fn(|l| of(l).one_step_from),
            dt: first.dt,
        })
    }

    /// One physics step of every lane: `state[i][l]` is component `i` of lane `l`'s state, `inputs` the
    /// steering velocities and accelerations held over it. Returns the states after the step and flags
    /// the lanes whose step this does not compute — several Runge–Kutta steps (below the one-step speed),
    /// a stage in the kinematic form, or an angle whose sine needs libm — which [`Integrator::step`] must
    /// take instead; the others' bits are its bits (the same operations in the same order).
    ///
    /// The kernel runs on `S`'s instructions when the lanes fill its registers, on `pulp::Scalar`
    /// otherwise, in a function compiled for them (so that a caller compiled without them can call it).
    pub(crate) fn step_on<S: Simd>(
        &self,
        simd: S,
        state: &[[f64; W]; 7],
        inputs: [&[f64; W]; 2],
    ) -> ([[f64; W]; 7], Flagged<W>) {
        struct Step<'a, const W: usize> {
            lanes: &'a ModelLanes<W>,
            state: &'a [[f64; W]; 7],
            inputs: [&'a [f64; W]; 2],
        }
        impl<const W: usize> pulp::WithSimd for Step<'_, W> {
            type Output = ([[f64; W]; 7], Flagged<W>);
            #[inline(always)]
            fn with_simd<S: Simd>(self, simd: S) -> Self::Output {
                on_lanes!(S, simd, |s| self.lanes.step(s, self.state, self.inputs))
            }
        }
        simd.vectorize(Step { lanes: self, state, inputs })
    }

    #[inline(always)]
    fn step<S: Simd>(&self, simd: S, state: &[[f64; W]; 7], inputs: [&[f64; W]; 2]) -> ([[f64; W]; 7], Flagged<W>) {
        let mut next = [[0.0; W]; 7];
        let mut elsewhere = Flagged::none();
        for chunk in 0..chunks::<S, W>() {
            let load = |array: &[f64; W]| F64s::load(simd, array, chunk);
            let p = self.model.map(|lanes| load(lanes));
            let x: StateLanes<S> = std::array::from_fn(|i| load(&state[i]));
            let u = [load(inputs[0]), load(inputs[1])];
            let dt = self.dt;
            let along = |k: &StateLanes<S>, h: f64| -> StateLanes<S> { std::array::from_fn(|i| x[i] + h * k[i]) };
            let (k1, not1) = derivative_lanes(&p, &x, u);
            let (k2, not2) = derivative_lanes(&p, &along(&k1, 0.5 * dt), u);
            let (k3, not3) = derivative_lanes(&p, &along(&k2, 0.5 * dt), u);
            let (k4, not4) = derivative_lanes(&p, &along(&k3, dt), u);
            for i in 0..7 {
                (x[i] + dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])).store(&mut next[i], chunk);
            }
            let substeps = !x[3].abs().ge(load(&self.one_step_from));
            elsewhere.mark(substeps | not1 | not2 | not3 | not4, chunk);
        }
        (next, elsewhere)
    }
}

/// [`derivatives`] in the dynamic form, for the lanes of one chunk, with [`steering_constraints`] and
/// [`acceleration_constraints`] as selects; the mask marks the lanes in the kinematic form (their result
/// here is not `derivatives`') or whose sine and cosine need libm.
#[inline(always)]
fn derivative_lanes<S: Simd>(
    p: &ModelFields<F64s<S>>,
    x: &StateLanes<S>,
    u_init: [F64s<S>; 2],
) -> (StateLanes<S>, Mask<S>) {
    let c = |value: f64| F64s::splat_like(x[0], value);
    let zero = c(0.0);
    let (angle, rate) = (x[2], u_init[0]);
    let held = (angle.le(p.steering_min) & rate.le(zero)) | (angle.ge(p.steering_max) & rate.ge(zero));
    let bounded_rate =
        rate.le(p.steering_v_min).select(p.steering_v_min, rate.ge(p.steering_v_max).select(p.steering_v_max, rate));
    let u0 = held.select(zero, bounded_rate);
    let (velocity, acceleration) = (x[3], u_init[1]);
    let pos_limit = velocity.gt(p.v_switch).select(p.a_max * p.v_switch / velocity, p.a_max);
    let stopped = (velocity.le(p.v_min) & acceleration.le(zero)) | (velocity.ge(p.v_max) & acceleration.ge(zero));
    let bounded =
        acceleration.le(-p.a_max).select(-p.a_max, acceleration.ge(pos_limit).select(pos_limit, acceleration));
    let u1 = stopped.select(zero, bounded);
    let kinematic = x[3].abs().lt(c(KINEMATIC_BELOW_M_S));
    let (mu, m, i_z, lf, lr, h) = (p.mu, p.m, p.i_z, p.lf, p.lr, p.h);
    let (c_sf, c_sr) = (p.c_sf, p.c_sr);
    let front = G * lr - u1 * h;
    let rear = G * lf + u1 * h;
    let (sin, cos, libm_needed) = sin_cos(x[6] + x[4]);
    let derivative = [
        x[3] * cos,
        x[3] * sin,
        u0,
        u1,
        x[5],
        -mu * m / (x[3] * i_z * (lr + lf)) * (lf * lf * c_sf * front + lr * lr * c_sr * rear) * x[5]
            + mu * m / (i_z * (lr + lf)) * (lr * c_sr * rear - lf * c_sf * front) * x[6]
            + mu * m / (i_z * (lr + lf)) * lf * c_sf * front * x[2],
        (mu / (x[3] * x[3] * (lr + lf)) * (c_sr * rear * lr - c_sf * front * lf) - 1.0) * x[5]
            - mu / (x[3] * (lr + lf)) * (c_sr * rear + c_sf * front) * x[6]
            + mu / (x[3] * (lr + lf)) * (c_sf * front) * x[2],
    ];
    (derivative, kinematic | libm_needed)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `ModelLanes::step_on` of eight lanes on the instructions `S`.
    struct Step<'a>(&'a ModelLanes<8>, &'a [[f64; 8]; 7], [&'a [f64; 8]; 2]);

    impl pulp::WithSimd for Step<'_> {
        type Output = ([[f64; 8]; 7], Flagged<8>);
        fn with_simd<S: Simd>(self, simd: S) -> Self::Output {
            self.0.step_on(simd, self.1, self.2)
        }
    }

    #[test]
    fn the_lane_kernel_takes_integrator_steps_bit_for_bit_and_leaves_only_slow_lanes_to_it() {
        let vehicle = crate::Scenario::preset("rally").expect("preset").vehicle;
        let integrator = Integrator::new(vehicle.single_track().expect("single-track"), 0.01);
        let lanes = ModelLanes::new(&[Some(integrator); 8]).expect("single-track lanes");
        let model = integrator.model;
        let mut seed = 0x5eed_u64;
        let mut uniform = |low: f64, high: f64| {
            seed = crate::rng::splitmix64(seed);
            low + (high - low) * (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        let (mut taken, mut fast) = (0, 0);
        for group in 0..4000 {
            // States across the envelope (steering at and beyond its stops, standing still, around the
            // kinematic switch, up to the top speed, headings of several turns), inputs beyond the limits.
            let mut state = [[0.0; 8]; 7];
            let mut inputs = [[0.0; 8]; 2];
            for l in 0..8 {
                let speed = match (group + l) % 5 {
                    0 => 0.0,
                    1 => uniform(0.0, 2.0 * KINEMATIC_BELOW_M_S),
                    2 => model.v_max,
                    _ => uniform(0.0, model.v_max),
                };
                let steering = if l == 3 { model.steering_max } else { uniform(-1.2, 1.2) * model.steering_max };
                let s = [uniform(-50.0, 50.0), uniform(-50.0, 50.0), steering, speed, uniform(-40.0, 40.0)];
                let s = [s[0], s[1], s[2], s[3], s[4], uniform(-4.0, 4.0), uniform(-0.4, 0.4)];
                for i in 0..7 {
                    state[i][l] = s[i];
                }
                inputs[0][l] = uniform(-1.5, 1.5) * model.steering_v_max;
                inputs[1][l] = uniform(-1.5, 1.5) * model.a_max;
            }
            for arch in crate::vector::every_arch() {
                let (next, elsewhere) = arch.dispatch(Step(&lanes, &state, [&inputs[0], &inputs[1]]));
                for l in 0..8 {
                    let one: State = std::array::from_fn(|i| state[i][l]);
                    if one[3].abs() >= integrator.one_step_from {
                        fast += 1;
                    }
                    if elsewhere.is(l) {
                        continue;
                    }
                    taken += 1;
                    let expected = integrator.step(&one, [inputs[0][l], inputs[1][l]]);
                    let got: State = std::array::from_fn(|i| next[i][l]);
                    assert_eq!(
                        got.map(f64::to_bits),
                        expected.map(f64::to_bits),
                        "{one:?} {:?}",
                        [inputs[0][l], inputs[1][l]]
                    );
                }
            }
        }
        // Every lane fast enough for one step in the dynamic form is taken but for libm's rare angles.
        assert!(taken * 1000 >= fast * 999, "{taken} of {fast} fast lanes taken");
    }
}
