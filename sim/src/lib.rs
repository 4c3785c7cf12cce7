//! `evoadapt-sim`: the pure, deterministic simulator every fitness evaluation of evoadapt runs.
//!
//! A path-following 1:5-scale ground vehicle (a kinematic bicycle with AutoRally's geometry, [`vehicle`], or
//! CommonRoad's dynamic single-track model with AutoRally's mass, inertia and tyres, [`single_track`],
//! either with steering dead time and lag)
//! follows a path ([`path`]) with a two-stage controller ([`control`]: Autoware-style pure pursuit, then a
//! twist-to-actuator stage with a PID speed loop) from an estimated pose that carries time-varying,
//! correlated localization error ([`localization`]). An uncertainty adapter ([`adapt`], the paper's Equations
//! 1–4 in corrected form, nine genes) changes the look-ahead distance and scales the velocity commands as
//! `u = ‖Σ‖_F` rises. The loop advances a genome's scenarios together, lane by lane
//! ([`evaluate_lockstep`] in [`eval`]; one scenario is one lane), and [`metrics`] scores each with Equation 5;
//! [`Scenario`] describes one evaluation completely.
//!
//! # What this crate must never do
//! It performs no I/O (files, network, clocks, environment), spawns no threads and depends on no tokio,
//! tonic or sqlx. It draws randomness only from seeded streams ([`rng`], [`noise`]) and computes
//! transcendental functions with the `libm` crate or with branch-free ports of its fdlibm kernels
//! (`lanemath`, pure arithmetic), so the same inputs give bit-identical [`Metrics`] on every thread, run
//! and machine. It contains no `unsafe`: the loop's choice of vector instructions at run time
//! ([`InstructionSet`]) is `pulp`'s, and no choice changes a bit. Anything that changes results must
//! bump [`SIM_VERSION`].
//!
//! # Example
//! ```
//! use evoadapt_sim::{Genome, Scenario, StopReason, evaluate};
//! let metrics = evaluate(&Genome::baseline(), &Scenario::default()).unwrap();
//! assert_eq!(metrics.stop, StopReason::Aborted); // the non-adapted baseline fails, as in the paper
//! ```

pub mod adapt;
pub mod control;
mod delay;
pub mod error;
pub mod eval;
mod lanemath;
pub mod localization;
mod lockstep;
pub mod metrics;
pub mod noise;
pub mod path;
pub mod rng;
pub mod scenario;
pub mod single_track;
mod vector;
pub mod vehicle;

pub use adapt::{BASELINE_LOOKAHEAD_M, GENE_BOUNDS, GENE_NAMES, Genome, REFERENCE_ADAPTER};
pub use control::ControllerParams;
pub use error::{Result, SimError};
pub use eval::{
    PreparedScenario, evaluate, evaluate_lockstep, evaluate_lockstep_on, evaluate_pairs, evaluate_pairs_on,
};
pub use localization::{Condition, ErrorModel, GnssParams, OutageParams, ReceiverJumps, Schedule};
pub use lockstep::InstructionSet;
pub use metrics::{METRIC_NAMES, METRICS, Metrics, STOPPED_BELOW_M_S, StopReason, TraceRow, fitness};
pub use path::{Path, PathShape, PathSpec};
pub use scenario::{PRESET_NAMES, Rates, Scenario};
pub use single_track::SingleTrackParams;
pub use vehicle::{VehicleModel, VehicleParams};

/// Version of the simulator's numerical behaviour. Workers and coordinators of different versions refuse
/// each other, because the same genome would score differently. Bump it whenever results change.
///
/// Version 2: projection onto waypoint paths finds the nearest point across sharp corners (version 1
/// could stop on the leg being left, over-stating cross-track error and aborting falsely); results on
/// generated paths, and so the golden values and the paper's experiment, are unchanged.
///
/// Version 3: the localization can report a mis-calibrated covariance (`covariance_scale`,
/// `covariance_delay_s`). Scenarios without them evaluate and hash exactly as in version 2, but a version
/// 2 worker cannot read the scenarios that have them.
///
/// Version 4: a vehicle may be CommonRoad's dynamic single-track model (`vehicle.model`) and have a
/// steering dead time and lag (`vehicle.steering_dead_time_s`, `vehicle.steering_time_constant_s`), the
/// controller may act on an old pose estimate (`localization.pose_latency_s`), and a GNSS error may jump
/// as a receiver's does (`localization.schedule.gnss.jumps`). Scenarios without them
/// evaluate and hash exactly as in version 3 (the golden values are unchanged), but a version 3 worker
/// cannot read the scenarios that have them.
///
/// Version 5: every result changes, for speed. The localization error's normal deviates come from a
/// counter-based stream (Philox4x32-10 and the Box–Muller transform, [`noise`]) instead of ChaCha8 and a
/// ziggurat, keyed by the same seeds, so that every lane of the loop draws its numbers at once; and the
/// true pose is measured (projected onto the path for the cross-track error, the progress and the stop
/// tests) at the control rate — where the controller reads it — and at the horizon, instead of after
/// every physics step. A noise seed keeps naming one stream, but its numbers differ from version 4's.
pub const SIM_VERSION: &str = "evoadapt-sim/5";
