//! Localization error: what the controller believes versus where the vehicle is, and the covariance Σ the
//! localization reports.
//!
//! # Error model
//! Each of x, y and θ carries a first-order Gauss–Markov drift plus white noise. A [`Schedule`] gives the
//! position standard deviation σ(t); heading uses `σθ(t) = heading_sigma_per_m · σ(t)`. At every
//! localization update (period Δ, `φ = exp(−Δ/τ)`), per axis with target variance `q = σ_axis(t)²` and drift
//! variance `P`:
//!
//! ```text
//! q ≥ P:  e ← φ·e + sqrt((1 − φ²)·q)·N(0,1),   P ← φ²·P + (1 − φ²)·q     (drift grows towards σ)
//! q < P:  e ← e·sqrt(q/P),                     P ← q                    (a fix pulls the estimate back)
//! reported error = e + white_fraction·σ_axis(t)·N(0,1)
//! Σ = diag(P_x + w_x², P_y + w_y², P_θ + w_θ²),  w_axis = white_fraction·σ_axis(t)
//! ```
//!
//! Because `P` is propagated exactly, Σ is the true variance of the injected error at every update, not a
//! guess: by default the covariance the adapter reads is consistent with the error the controller suffers.
//! Between updates the error is held while the true pose moves, as an INS that integrates odometry at a
//! high rate and is corrected at the localization rate would report it.
//!
//! # Mis-calibrated covariance
//! Real localization stacks rarely report their own error that well: filters tuned for the nominal case
//! report optimistic covariances, and a covariance computed by a slower back end arrives late. Two
//! parameters model this without touching the error itself: the reported Σ is the consistent Σ times
//! `covariance_scale` (below 1 over-confident, above 1 under-confident), and it is the one of
//! `covariance_delay_s` earlier (rounded to whole updates; before that much time has passed, the first
//! update's). The defaults (1 and 0) report the consistent Σ exactly as before.
//!
//! # Schedules
//! * [`Schedule::Outages`] — the paper-like intermittent outages: nominal RTK-level σ, outages at seeded
//!   random times during which σ grows linearly (INS drift) up to a cap, then recovery at the outage's end.
//! * [`Schedule::GnssFixStates`] — a continuous-time Markov chain over RTK fix / RTK float / single point,
//!   each with its own σ and mean dwell time (the paper's physical test, Fig. 8).
//! * [`Schedule::Series`] — an explicit time series (t, σ), linearly interpolated, held constant outside.
//!
//! Every schedule compiles to a list of [`Piece`]s before the run, so σ(t) during the run is a cursor walk
//! with no randomness.

use serde::{Deserialize, Serialize};

use crate::delay::DelayLine;
use crate::error::{Result, invalid, non_negative, ordered, positive};
use crate::noise::NormalStreams;
use crate::rng::{SimRng, derive_seed};

/// What the localization is doing during a piece of the schedule.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Condition {
    /// Nominal accuracy (outage schedule).
    Nominal,
    /// An outage: drift growing (outage schedule).
    Outage,
    /// GNSS RTK fixed solution.
    RtkFix,
    /// GNSS RTK float solution.
    RtkFloat,
    /// GNSS single-point positioning.
    SinglePoint,
    /// A point of an explicit time series.
    Series,
}

impl Condition {
    /// A short lowercase name, as used in traces and tables.
    pub fn name(self) -> &'static str {
        match self {
            Condition::Nominal => "nominal",
            Condition::Outage => "outage",
            Condition::RtkFix => "rtk_fix",
            Condition::RtkFloat => "rtk_float",
            Condition::SinglePoint => "single_point",
            Condition::Series => "series",
        }
    }
}

/// Parameters of the paper-like outage schedule.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutageParams {
    /// σ outside outages, metres (RTK-level, default 0.02).
    pub nominal_sigma_m: f64,
    /// σ growth rate during an outage, m/s (default 0.2).
    pub growth_m_per_s: f64,
    /// Cap on σ during an outage, metres (default 3.0).
    pub max_sigma_m: f64,
    /// Time before the first outage may start, seconds (the gap is drawn on top of it; default 0).
    pub first_after_s: f64,
    /// Shortest and longest gap between outages, seconds (default 15–30).
    pub gap_s: [f64; 2],
    /// Shortest and longest outage, seconds (default 12–24).
    pub duration_s: [f64; 2],
}

impl Default for OutageParams {
    fn default() -> Self {
        Self {
            nominal_sigma_m: 0.02,
            growth_m_per_s: 0.2,
            max_sigma_m: 3.0,
            first_after_s: 0.0,
            gap_s: [15.0, 30.0],
            duration_s: [12.0, 24.0],
        }
    }
}

/// Parameters of the GNSS fix-state Markov chain. Index 0 = RTK fix, 1 = RTK float, 2 = single point.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GnssParams {
    /// σ of each state, metres (defaults 0.02, 0.4, 2.5: ROS drivers' typical 1-σ horizontal errors).
    pub sigma_m: [f64; 3],
    /// Mean dwell time in each state, seconds (defaults 40, 15, 10).
    pub mean_dwell_s: [f64; 3],
    /// Row i: probabilities of jumping to each state when leaving state i (the diagonal must be 0).
    pub transitions: [[f64; 3]; 3],
    /// The state at t = 0.
    pub initial_state: usize,
    /// Whether the error jumps as a receiver's does (default: it drifts smoothly). Left out of the JSON
    /// when unset.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub jumps: Option<ReceiverJumps>,
}

impl Default for GnssParams {
    fn default() -> Self {
        Self {
            sigma_m: [0.02, 0.4, 2.5],
            mean_dwell_s: [40.0, 15.0, 10.0],
            transitions: [[0.0, 0.8, 0.2], [0.6, 0.0, 0.4], [0.3, 0.7, 0.0]],
            initial_state: 0,
            jumps: None,
        }
    }
}

/// A receiver's error jumps instead of drifting: its solution changes in steps when it switches between
/// single point, float and fixed (NovAtel, OEMV Family Installation and Operation User Manual, rev. 5B,
/// ch. 5: the RTK solution's accuracy converges in "pronounced steps" at those switches), a float
/// solution's offset — decimetres to under a metre (Point One Navigation, "Float RTK"), the float σ of
/// 0.4 m — is a new one each time the ambiguity estimate re-converges, and single-point solutions jump
/// with multipath. So on entering float or single point the drift is drawn anew from the state's σ, and
/// within them again at random times (a Poisson process of the given mean interval; both intervals are
/// chosen, not measured). The draws come from their own stream, `derive_seed(noise_seed, "jumps")`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ReceiverJumps {
    /// Mean time between re-convergences while in RTK float, seconds (default 8).
    pub float_every_s: f64,
    /// Mean time between multipath jumps while in single point, seconds (default 4).
    pub single_point_every_s: f64,
}

impl Default for ReceiverJumps {
    fn default() -> Self {
        Self { float_every_s: 8.0, single_point_every_s: 4.0 }
    }
}

const GNSS_CONDITIONS: [Condition; 3] = [Condition::RtkFix, Condition::RtkFloat, Condition::SinglePoint];

/// Where σ(t) comes from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Schedule {
    /// Constant σ, metres.
    Constant(f64),
    /// Paper-like intermittent outages.
    Outages(OutageParams),
    /// GNSS fix states as a Markov chain.
    GnssFixStates(GnssParams),
    /// An explicit series of (t seconds, σ metres) points with increasing t.
    Series(Vec<[f64; 2]>),
}

/// The localization error model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ErrorModel {
    /// Time constant τ of the Gauss–Markov drift, seconds (default 5).
    pub time_constant_s: f64,
    /// White noise σ as a fraction of the drift σ (default 0.1).
    pub white_fraction: f64,
    /// Heading σ per metre of position σ, radians per metre (default 0.05).
    pub heading_sigma_per_m: f64,
    /// σ(t).
    pub schedule: Schedule,
    /// Factor on the reported Σ: below 1 the localization is over-confident, above 1 under-confident
    /// (default 1, consistent). Left out of the JSON when 1, so scenarios without it keep their hashes.
    #[serde(default = "one", skip_serializing_if = "is_one")]
    pub covariance_scale: f64,
    /// How late the reported Σ is, seconds (default 0). Left out of the JSON when 0.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub covariance_delay_s: f64,
    /// How old the pose estimate the controller acts on is, seconds: it reads the estimate (true pose and
    /// error, with its Σ) of this long ago, rounded to whole control periods (default 0, at most
    /// [`MAX_POSE_LATENCY_S`]). Left out of the JSON when 0.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub pose_latency_s: f64,
}

/// Longest [`ErrorModel::pose_latency_s`], seconds.
pub const MAX_POSE_LATENCY_S: f64 = 1.0;

fn one() -> f64 {
    1.0
}

// Serde's `skip_serializing_if` hands the field by reference.
#[allow(clippy::trivially_copy_pass_by_ref)]
fn is_one(x: &f64) -> bool {
    *x == 1.0
}

#[allow(clippy::trivially_copy_pass_by_ref)]
pub(crate) fn is_zero(x: &f64) -> bool {
    *x == 0.0
}

/// Longest [`ErrorModel::covariance_delay_s`], seconds: the delayed covariances are kept in a buffer of
/// one entry per update.
pub const MAX_COVARIANCE_DELAY_S: f64 = 60.0;

impl Default for ErrorModel {
    fn default() -> Self {
        Self {
            time_constant_s: 5.0,
            white_fraction: 0.1,
            heading_sigma_per_m: 0.05,
            schedule: Schedule::Outages(OutageParams::default()),
            covariance_scale: 1.0,
            covariance_delay_s: 0.0,
            pose_latency_s: 0.0,
        }
    }
}

impl ErrorModel {
    /// Checks every parameter.
    pub fn validate(&self) -> Result<()> {
        positive("localization.time_constant_s", self.time_constant_s)?;
        non_negative("localization.white_fraction", self.white_fraction)?;
        non_negative("localization.heading_sigma_per_m", self.heading_sigma_per_m)?;
        positive("localization.covariance_scale", self.covariance_scale)?;
        non_negative("localization.covariance_delay_s", self.covariance_delay_s)?;
        if self.covariance_delay_s > MAX_COVARIANCE_DELAY_S {
            return Err(invalid("localization.covariance_delay_s", format!("at most {MAX_COVARIANCE_DELAY_S} s")));
        }
        non_negative("localization.pose_latency_s", self.pose_latency_s)?;
        if self.pose_latency_s > MAX_POSE_LATENCY_S {
            return Err(invalid("localization.pose_latency_s", format!("at most {MAX_POSE_LATENCY_S} s")));
        }
        match &self.schedule {
            Schedule::Constant(sigma) => non_negative("localization.schedule.constant", *sigma),
            Schedule::Outages(p) => {
                non_negative("localization.schedule.outages.nominal_sigma_m", p.nominal_sigma_m)?;
                non_negative("localization.schedule.outages.growth_m_per_s", p.growth_m_per_s)?;
                non_negative("localization.schedule.outages.max_sigma_m", p.max_sigma_m)?;
                non_negative("localization.schedule.outages.first_after_s", p.first_after_s)?;
                positive("localization.schedule.outages.gap_s[0]", p.gap_s[0])?;
                non_negative("localization.schedule.outages.duration_s[0]", p.duration_s[0])?;
                positive("localization.schedule.outages.gap_s[1]", p.gap_s[1])?;
                non_negative("localization.schedule.outages.duration_s[1]", p.duration_s[1])?;
                ordered("localization.schedule.outages.gap_s", p.gap_s[0], p.gap_s[1])?;
                ordered("localization.schedule.outages.duration_s", p.duration_s[0], p.duration_s[1])
            }
            Schedule::GnssFixStates(p) => {
                for i in 0..3 {
                    non_negative(&format!("localization.schedule.gnss.sigma_m[{i}]"), p.sigma_m[i])?;
                    positive(&format!("localization.schedule.gnss.mean_dwell_s[{i}]"), p.mean_dwell_s[i])?;
                    let row = p.transitions[i];
                    let field = format!("localization.schedule.gnss.transitions[{i}]");
                    if row.iter().any(|x| !(x.is_finite() && *x >= 0.0)) || row[i] != 0.0 {
                        return Err(invalid(&field, "entries must be >= 0 with a zero diagonal"));
                    }
                    if (row.iter().sum::<f64>() - 1.0).abs() > 1e-9 {
                        return Err(invalid(&field, "must sum to 1"));
                    }
                }
                if p.initial_state > 2 {
                    return Err(invalid("localization.schedule.gnss.initial_state", "must be 0, 1 or 2"));
                }
                if let Some(jumps) = &p.jumps {
                    positive("localization.schedule.gnss.jumps.float_every_s", jumps.float_every_s)?;
                    positive("localization.schedule.gnss.jumps.single_point_every_s", jumps.single_point_every_s)?;
                }
                Ok(())
            }
            Schedule::Series(points) => {
                if points.is_empty() {
                    return Err(invalid("localization.schedule.series", "needs at least one point"));
                }
                for (i, p) in points.iter().enumerate() {
                    non_negative(&format!("localization.schedule.series[{i}].t"), p[0])?;
                    non_negative(&format!("localization.schedule.series[{i}].sigma"), p[1])?;
                    if i > 0 && p[0] <= points[i - 1][0] {
                        return Err(invalid(
                            &format!("localization.schedule.series[{i}].t"),
                            "times must strictly increase",
                        ));
                    }
                }
                Ok(())
            }
        }
    }
}

/// A stretch of σ(t): `σ = min(cap, sigma0 + slope·(t − start))` for `start ≤ t < next piece's start`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Piece {
    /// Start time, seconds.
    pub start_s: f64,
    /// σ at the start, metres.
    pub sigma0_m: f64,
    /// dσ/dt, m/s.
    pub slope: f64,
    /// Upper bound of σ in this piece.
    pub cap_m: f64,
    /// What the localization is doing.
    pub condition: Condition,
}

/// A schedule compiled for one run.
#[derive(Debug, Clone)]
pub struct SigmaProfile {
    pieces: Vec<Piece>,
    cursor: usize,
}

impl SigmaProfile {
    /// Compiles `schedule` up to `horizon_s`, drawing its random parts from `seed`.
    pub fn compile(schedule: &Schedule, seed: u64, horizon_s: f64) -> Self {
        let flat =
            |start_s, sigma, condition| Piece { start_s, sigma0_m: sigma, slope: 0.0, cap_m: f64::INFINITY, condition };
        let mut rng = SimRng::new(derive_seed(seed, "schedule"));
        let pieces = match schedule {
            Schedule::Constant(sigma) => vec![flat(0.0, *sigma, Condition::Nominal)],
            Schedule::Outages(p) => {
                let mut pieces = vec![flat(0.0, p.nominal_sigma_m, Condition::Nominal)];
                let mut t = p.first_after_s;
                loop {
                    t += rng.uniform_in(p.gap_s[0], p.gap_s[1]);
                    if t >= horizon_s {
                        break;
                    }
                    pieces.push(Piece {
                        start_s: t,
                        sigma0_m: p.nominal_sigma_m,
                        slope: p.growth_m_per_s,
                        cap_m: p.max_sigma_m.max(p.nominal_sigma_m),
                        condition: Condition::Outage,
                    });
                    t += rng.uniform_in(p.duration_s[0], p.duration_s[1]);
                    pieces.push(flat(t, p.nominal_sigma_m, Condition::Nominal));
                }
                pieces
            }
            Schedule::GnssFixStates(p) => {
                let mut state = p.initial_state.min(2);
                let mut t = 0.0;
                let mut pieces = Vec::new();
                while t < horizon_s {
                    pieces.push(flat(t, p.sigma_m[state], GNSS_CONDITIONS[state]));
                    t += rng.exponential(p.mean_dwell_s[state]);
                    let draw = rng.uniform();
                    let row = p.transitions[state];
                    state = if draw < row[(state + 1) % 3] { (state + 1) % 3 } else { (state + 2) % 3 };
                    // Rows are validated to sum to one with a zero diagonal, so the two off-diagonal
                    // entries partition [0, 1).
                }
                pieces
            }
            Schedule::Series(points) => {
                let mut pieces = vec![flat(0.0, points[0][1], Condition::Series)];
                for pair in points.windows(2) {
                    let (a, b) = (pair[0], pair[1]);
                    pieces.push(Piece {
                        start_s: a[0],
                        sigma0_m: a[1],
                        slope: (b[1] - a[1]) / (b[0] - a[0]),
                        cap_m: a[1].max(b[1]),
                        condition: Condition::Series,
                    });
                }
                let last = points[points.len() - 1];
                pieces.push(flat(last[0], last[1], Condition::Series));
                pieces
            }
        };
        Self { pieces, cursor: 0 }
    }

    /// The compiled pieces.
    pub fn pieces(&self) -> &[Piece] {
        &self.pieces
    }

    /// σ(t) and the condition at `t`; amortized O(1) for non-decreasing `t`.
    pub fn at(&mut self, t: f64) -> (f64, Condition) {
        while self.cursor + 1 < self.pieces.len() && self.pieces[self.cursor + 1].start_s <= t {
            self.cursor += 1;
        }
        while self.cursor > 0 && self.pieces[self.cursor].start_s > t {
            self.cursor -= 1;
        }
        let p = self.pieces[self.cursor];
        let sigma = (p.sigma0_m + p.slope * (t - p.start_s).max(0.0)).min(p.cap_m).max(0.0);
        (sigma, p.condition)
    }
}

/// The error and reported covariance after one localization update.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    /// Error added to the true (x, y), metres.
    pub position_error: [f64; 2],
    /// Error added to the true heading, radians.
    pub heading_error: f64,
    /// The reported covariance of (x, y, θ).
    pub covariance: nalgebra::Matrix3<f64>,
    /// What the localization was doing.
    pub condition: Condition,
}

impl Estimate {
    /// The adapter's uncertainty measure `u = ‖Σ‖_F`.
    pub fn uncertainty(&self) -> f64 {
        self.covariance.norm()
    }
}

/// The running error process of one evaluation: the simulation loop's `ErrorLanes` with one lane, for
/// callers outside the loop.
#[derive(Debug, Clone)]
pub struct ErrorProcess(ErrorLanes<1>);

impl ErrorProcess {
    /// Starts the process at t = 0 with the drift drawn from its stationary distribution.
    pub fn new(model: &ErrorModel, update_period_s: f64, seed: u64, horizon_s: f64) -> Self {
        Self(ErrorLanes::new([model], update_period_s, [seed], [horizon_s]))
    }

    /// Advances the process to time `t` (one localization update) and reports the error.
    pub fn update(&mut self, t: f64) -> Estimate {
        let samples = self.0.advance(pulp::Scalar::new(), t);
        let d = samples.covariance_diagonal.map(|axis| axis[0]);
        Estimate {
            position_error: [samples.position_error[0][0], samples.position_error[1][0]],
            heading_error: samples.heading_error[0],
            covariance: nalgebra::Matrix3::from_diagonal(&nalgebra::Vector3::new(d[0], d[1], d[2])),
            condition: samples.condition[0],
        }
    }
}

/// The error processes of `W` evaluations whose localization updates fall on the same times, as a
/// structure of arrays: one update of every lane is straight-line arithmetic over the lanes (the
/// deviates of [`crate::noise`], the drift's growth or shrinkage as a select), except for what few
/// scenarios have — a late covariance, receiver jumps — and the walk of each lane's σ schedule, which
/// are lane by lane.
#[derive(Debug, Clone)]
pub(crate) struct ErrorLanes<const W: usize> {
    profiles: [SigmaProfile; W],
    /// Each lane's stream of deviates, `derive_seed(seed, "localization")`.
    deviates: NormalStreams<W>,
    /// Updates so far: update `n` takes draw `n` of the streams (draw 0 gave the initial drift).
    updates: u64,
    heading_ratio: [f64; W],
    /// Per axis and lane (the same for the three axes of a lane, so that the update is one loop).
    phi: [[f64; W]; 3],
    white_fraction: [[f64; W]; 3],
    covariance_scale: [[f64; W]; 3],
    /// Per axis (x, y, θ) and lane: the drift and its variance.
    drift: [[f64; W]; 3],
    variance: [[f64; W]; 3],
    /// Per lane, when its reported Σ is late: the consistent covariance diagonals of the delay.
    delayed: [Option<DelayLine<[f64; 3]>>; W],
    /// Receiver-like jumps, for the lanes whose schedule has them.
    jumps: [Option<Jumps>; W],
    /// Whether any lane has a late covariance, and whether any has jumps: one test per update on the
    /// loop's path instead of one per lane.
    any_delayed: bool,
    any_jumps: bool,
}

/// The running state of [`ReceiverJumps`].
#[derive(Debug, Clone)]
struct Jumps {
    /// The jumps' stream of deviates, `derive_seed(seed, "jumps")`.
    deviates: NormalStreams<1>,
    /// Chance of a jump per update in float and in single point.
    float_chance: f64,
    single_point_chance: f64,
    /// The condition of the previous update.
    last: Option<Condition>,
}

impl Jumps {
    /// The drift's new draw (three standard normal deviates) if it jumps at update `update`, in
    /// `condition`. The deviates and the chance's uniform deviate are those of the update's draw of the
    /// jumps' stream, so whether one jump happens does not move the numbers of another.
    fn now(&mut self, condition: Condition, update: u64) -> Option<[f64; 3]> {
        let entered = self.last != Some(condition);
        self.last = Some(condition);
        let chance = match condition {
            Condition::RtkFloat => self.float_chance,
            Condition::SinglePoint => self.single_point_chance,
            _ => return None,
        };
        (entered || self.deviates.uniform(0, update) < chance).then(|| {
            let z = self.deviates.draw(pulp::Scalar::new(), update);
            [z[0][0], z[1][0], z[2][0]]
        })
    }
}

// A loop over the lanes indexes several arrays with one lane index: that is the structure of arrays, not
// an iterator written out by hand.
#[allow(clippy::needless_range_loop)]
impl<const W: usize> ErrorLanes<W> {
    /// Starts each lane's process at t = 0 with the drift drawn from its stationary distribution.
    pub(crate) fn new(models: [&ErrorModel; W], update_period_s: f64, seeds: [u64; W], horizons_s: [f64; W]) -> Self {
        let mut profiles: [SigmaProfile; W] =
            std::array::from_fn(|l| SigmaProfile::compile(&models[l].schedule, seeds[l], horizons_s[l]));
        let mut deviates = NormalStreams::new(seeds.map(|seed| derive_seed(seed, "localization")));
        let heading_ratio = models.map(|m| m.heading_sigma_per_m);
        let sigma: [f64; W] = std::array::from_fn(|l| profiles[l].at(0.0).0);
        let first = deviates.draw(pulp::Scalar::new(), 0);
        let sigmas = |axis: usize, l: usize| if axis == 2 { heading_ratio[l] * sigma[l] } else { sigma[l] };
        // Until the delay has passed, the first Σ is reported.
        let delayed: [Option<DelayLine<[f64; 3]>>; W] = models.map(|m| {
            let updates = (m.covariance_delay_s / update_period_s).round() as usize;
            (updates > 0).then(|| DelayLine::holding_first(updates))
        });
        let jumps: [Option<Jumps>; W] = std::array::from_fn(|l| match &models[l].schedule {
            Schedule::GnssFixStates(GnssParams { jumps: Some(j), .. }) => Some(Jumps {
                deviates: NormalStreams::new([derive_seed(seeds[l], "jumps")]),
                float_chance: 1.0 - libm::exp(-update_period_s / j.float_every_s),
                single_point_chance: 1.0 - libm::exp(-update_period_s / j.single_point_every_s),
                last: None,
            }),
            _ => None,
        });
        Self {
            profiles,
            deviates,
            updates: 0,
            phi: [models.map(|m| libm::exp(-update_period_s / m.time_constant_s)); 3],
            white_fraction: [models.map(|m| m.white_fraction); 3],
            heading_ratio,
            covariance_scale: [models.map(|m| m.covariance_scale); 3],
            drift: std::array::from_fn(|axis| std::array::from_fn(|l| sigmas(axis, l) * first[2 * axis][l])),
            variance: std::array::from_fn(|axis| std::array::from_fn(|l| sigmas(axis, l) * sigmas(axis, l))),
            any_delayed: delayed.iter().any(Option::is_some),
            any_jumps: jumps.iter().any(Option::is_some),
            delayed,
            jumps,
        }
    }

    /// Advances every lane to time `t` (one localization update) and reports the errors.
    #[inline(always)]
    pub(crate) fn advance<S: pulp::Simd>(&mut self, simd: S, t: f64) -> Samples<W> {
        self.updates += 1;
        let mut sigma = [0.0; W];
        let mut condition = [Condition::Nominal; W];
        for l in 0..W {
            (sigma[l], condition[l]) = self.profiles[l].at(t);
        }
        let sigmas: [[f64; W]; 3] = [sigma, sigma, std::array::from_fn(|l| self.heading_ratio[l] * sigma[l])];
        if self.any_jumps {
            for l in 0..W {
                if let Some(jumps) = &mut self.jumps[l]
                    && let Some(z) = jumps.now(condition[l], self.updates)
                {
                    for axis in 0..3 {
                        self.drift[axis][l] = sigmas[axis][l] * z[axis];
                        self.variance[axis][l] = sigmas[axis][l] * sigmas[axis][l];
                    }
                }
            }
        }
        let z = self.deviates.draw(simd, self.updates);
        let drift_deviates = [z[0], z[2], z[4]];
        let white_deviates = [z[1], z[3], z[5]];
        let mut reported = [[0.0; W]; 3];
        let mut diagonal = [[0.0; W]; 3];
        // One loop over every (axis, lane), so that one lane's three axes fill a vector as well as many
        // lanes do.
        let (drift, variance) = (self.drift.as_flattened_mut(), self.variance.as_flattened_mut());
        let (phi, white_fraction) = (self.phi.as_flattened(), self.white_fraction.as_flattened());
        let (sigmas, drift_deviates, white_deviates) =
            (sigmas.as_flattened(), drift_deviates.as_flattened(), white_deviates.as_flattened());
        let (reported_flat, diagonal_flat) = (reported.as_flattened_mut(), diagonal.as_flattened_mut());
        for i in 0..3 * W {
            let phi2 = phi[i] * phi[i];
            let q = sigmas[i] * sigmas[i];
            // σ at or above the drift's: it grows towards σ; below: a fix pulls it back. Both are computed
            // and one is selected. The shrinking one is selected only when the variance exceeds q ≥ 0, so
            // its division is by a positive number whenever it counts.
            let grows = q >= variance[i];
            let grown = phi[i] * drift[i] + ((1.0 - phi2) * q).sqrt() * drift_deviates[i];
            let shrunk = drift[i] * (q / variance[i]).sqrt();
            drift[i] = if grows { grown } else { shrunk };
            variance[i] = if grows { phi2 * variance[i] + (1.0 - phi2) * q } else { q };
            let white = white_fraction[i] * sigmas[i];
            reported_flat[i] = drift[i] + white * white_deviates[i];
            diagonal_flat[i] = variance[i] + white * white;
        }
        if self.any_delayed {
            for l in 0..W {
                if let Some(delayed) = &mut self.delayed[l] {
                    let late = delayed.exchange([diagonal[0][l], diagonal[1][l], diagonal[2][l]]);
                    for axis in 0..3 {
                        diagonal[axis][l] = late[axis];
                    }
                }
            }
        }
        let scale = self.covariance_scale.as_flattened();
        for (d, scale) in diagonal.as_flattened_mut().iter_mut().zip(scale) {
            *d *= scale;
        }
        Samples {
            position_error: [reported[0], reported[1]],
            heading_error: reported[2],
            covariance_diagonal: diagonal,
            condition,
        }
    }
}

/// One localization update of every lane as the simulation loop reads it: the error and the diagonal of
/// the reported covariance (which is diagonal: the axes are independent), per axis and lane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Samples<const W: usize> {
    pub position_error: [[f64; W]; 2],
    pub heading_error: [f64; W],
    pub covariance_diagonal: [[f64; W]; 3],
    pub condition: [Condition; W],
}

impl<const W: usize> Samples<W> {
    /// `u = ‖Σ‖_F` of lane `l`'s diagonal Σ, summed in the order nalgebra's `norm` sums a 3 × 3 matrix
    /// (column by column, so the zero entries add nothing), so that it equals [`Estimate::uncertainty`]
    /// bit for bit.
    #[inline(always)]
    pub fn uncertainty(&self, l: usize) -> f64 {
        let d = self.covariance_diagonal;
        (d[0][l] * d[0][l] + d[1][l] * d[1][l] + d[2][l] * d[2][l]).sqrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn outage_profile_ramps_and_recovers() {
        let schedule = Schedule::Outages(OutageParams::default());
        let mut profile = SigmaProfile::compile(&schedule, 1, 240.0);
        let pieces = profile.pieces().to_vec();
        assert!(pieces.len() >= 5, "several outages in 240 s");
        let outage = pieces.iter().position(|p| p.condition == Condition::Outage).expect("an outage");
        let start = pieces[outage].start_s;
        let end = pieces[outage + 1].start_s;
        assert_eq!(profile.at(start - 0.01).0, 0.02);
        let (mid, c) = profile.at(start + 5.0);
        assert_eq!(c, Condition::Outage);
        let p = OutageParams::default();
        assert!((mid - (p.nominal_sigma_m + p.growth_m_per_s * 5.0)).abs() < 1e-12);
        assert!(profile.at(end - 1e-6).0 <= p.max_sigma_m);
        assert_eq!(profile.at(end).0, 0.02);
    }

    #[test]
    fn series_interpolates_and_holds() {
        let schedule = Schedule::Series(vec![[10.0, 0.1], [20.0, 1.1]]);
        let mut profile = SigmaProfile::compile(&schedule, 0, 100.0);
        assert_eq!(profile.at(0.0).0, 0.1);
        assert!((profile.at(15.0).0 - 0.6).abs() < 1e-12);
        assert_eq!(profile.at(50.0).0, 1.1);
    }

    #[test]
    fn gnss_chain_visits_every_state() {
        let schedule = Schedule::GnssFixStates(GnssParams::default());
        let profile = SigmaProfile::compile(&schedule, 3, 2000.0);
        for c in GNSS_CONDITIONS {
            assert!(profile.pieces().iter().any(|p| p.condition == c), "{c:?} visited");
        }
        for pair in profile.pieces().windows(2) {
            assert_ne!(pair[0].condition, pair[1].condition, "a jump always changes state");
        }
    }

    #[test]
    fn a_receivers_float_offset_jumps_where_a_smooth_drift_does_not() {
        // Ten minutes in RTK float (σ 0.4 m): steps of the x error larger than 0.5 m between two updates
        // 50 ms apart. A smooth drift's steps have a standard deviation of 0.08 m (its innovation and two
        // white-noise draws), so 0.5 m is six of them; a re-convergence every 8 s on average draws a whole
        // new offset.
        let float = |jumps| ErrorModel {
            schedule: Schedule::GnssFixStates(GnssParams {
                initial_state: 1,
                mean_dwell_s: [40.0, 1e6, 10.0],
                jumps,
                ..GnssParams::default()
            }),
            ..ErrorModel::default()
        };
        let big_steps = |model: &ErrorModel| {
            let mut process = ErrorProcess::new(model, 0.05, 3, 600.0);
            let mut last = process.update(0.0).position_error[0];
            (1..12_000)
                .filter(|k| {
                    let e = process.update(*k as f64 * 0.05).position_error[0];
                    let step = (e - last).abs();
                    last = e;
                    step > 0.5
                })
                .count()
        };
        let (smooth, jumping) = (big_steps(&float(None)), big_steps(&float(Some(ReceiverJumps::default()))));
        assert_eq!(smooth, 0, "a smooth drift does not jump");
        // 75 re-convergences expected in 600 s; a new draw moves the offset by more than 0.5 m 38 % of the
        // time (the difference of two N(0, 0.4²) draws): 28 expected.
        assert!((14..=45).contains(&jumping), "{jumping} jumps");
        assert_eq!(big_steps(&float(Some(ReceiverJumps::default()))), jumping, "the same draws every time");
        let bad = ErrorModel {
            schedule: Schedule::GnssFixStates(GnssParams {
                jumps: Some(ReceiverJumps { float_every_s: 0.0, ..ReceiverJumps::default() }),
                ..GnssParams::default()
            }),
            ..ErrorModel::default()
        };
        assert!(bad.validate().expect_err("zero interval").to_string().contains("jumps.float_every_s"));
    }

    #[test]
    fn reported_covariance_matches_injected_error() {
        // Over many independent runs, the empirical variance of the reported x error at a fixed time equals
        // the reported Σ_xx at that time.
        let model = ErrorModel { schedule: Schedule::Series(vec![[0.0, 0.05], [10.0, 1.0]]), ..ErrorModel::default() };
        let runs = 4000;
        let mut sum_sq = 0.0;
        let mut reported = 0.0;
        for seed in 0..runs {
            let mut process = ErrorProcess::new(&model, 0.05, seed, 20.0);
            let mut last = None;
            for k in 1..=100 {
                last = Some(process.update(k as f64 * 0.05));
            }
            let e = last.expect("updated");
            sum_sq += e.position_error[0] * e.position_error[0];
            reported = e.covariance[(0, 0)];
        }
        let empirical = sum_sq / runs as f64;
        assert!((empirical / reported - 1.0).abs() < 0.08, "empirical {empirical} vs reported {reported}");
    }

    #[test]
    fn a_miscalibrated_covariance_changes_what_is_reported_and_nothing_else() {
        let model = ErrorModel { schedule: Schedule::Series(vec![[0.0, 0.05], [10.0, 1.0]]), ..ErrorModel::default() };
        let period = 0.05;
        let run = |model: &ErrorModel| {
            let mut process = ErrorProcess::new(model, period, 7, 20.0);
            (0..=200).map(|k| process.update(k as f64 * period)).collect::<Vec<_>>()
        };
        let consistent = run(&model);
        let scaled = run(&ErrorModel { covariance_scale: 0.25, ..model.clone() });
        let late = run(&ErrorModel { covariance_delay_s: 1.0, ..model.clone() });
        for k in 0..consistent.len() {
            // The error the controller suffers is the same bit for bit; only the reported Σ differs.
            assert_eq!(scaled[k].position_error, consistent[k].position_error);
            assert_eq!(late[k].position_error, consistent[k].position_error);
            assert_eq!(scaled[k].covariance, consistent[k].covariance * 0.25);
            // One second late at 20 Hz: the Σ of 20 updates earlier, the first one before that.
            assert_eq!(late[k].covariance, consistent[k.saturating_sub(20)].covariance, "update {k}");
        }
        assert!(late[100].uncertainty() < consistent[100].uncertainty(), "a growing σ is reported late and low");
    }

    #[test]
    fn covariance_calibration_is_validated_and_left_out_of_the_json_when_default() {
        let bad = |model: ErrorModel| model.validate().expect_err("invalid").to_string();
        assert!(bad(ErrorModel { covariance_scale: 0.0, ..ErrorModel::default() }).contains("covariance_scale"));
        assert!(bad(ErrorModel { covariance_delay_s: -1.0, ..ErrorModel::default() }).contains("covariance_delay_s"));
        assert!(bad(ErrorModel { covariance_delay_s: 61.0, ..ErrorModel::default() }).contains("at most 60"));
        let json = serde_json::to_string(&ErrorModel::default()).expect("json");
        assert!(!json.contains("covariance"), "{json}");
        let round: ErrorModel = serde_json::from_str(&json).expect("parse");
        assert_eq!(round, ErrorModel::default());
        let tuned = ErrorModel { covariance_scale: 2.0, covariance_delay_s: 0.5, ..ErrorModel::default() };
        let back: ErrorModel = serde_json::from_str(&serde_json::to_string(&tuned).expect("json")).expect("parse");
        assert_eq!(back, tuned);
    }

    #[test]
    fn the_loops_uncertainty_has_the_bits_of_the_estimates() {
        let model = ErrorModel { covariance_scale: 1.7, ..ErrorModel::default() };
        let mut a = ErrorProcess::new(&model, 0.05, 11, 240.0);
        let mut b = a.clone();
        for k in 0..4800 {
            let t = k as f64 * 0.05;
            let (estimate, samples) = (a.update(t), b.0.advance(pulp::Scalar::new(), t));
            assert_eq!(estimate.uncertainty().to_bits(), samples.uncertainty(0).to_bits(), "update {k}");
            assert_eq!(
                (estimate.position_error, estimate.heading_error),
                ([samples.position_error[0][0], samples.position_error[1][0]], samples.heading_error[0])
            );
        }
    }

    #[test]
    fn recovery_pulls_the_error_back() {
        let model = ErrorModel {
            schedule: Schedule::Series(vec![[0.0, 2.0], [10.0, 2.0], [10.05, 0.02]]),
            ..ErrorModel::default()
        };
        let mut process = ErrorProcess::new(&model, 0.05, 9, 20.0);
        let mut e = process.update(0.05);
        for k in 2..=220 {
            e = process.update(k as f64 * 0.05);
        }
        assert!(e.uncertainty() < 1e-3, "u back to nominal: {}", e.uncertainty());
        assert!(e.position_error[0].abs() < 0.2);
    }
}
