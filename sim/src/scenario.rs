//! [`Scenario`]: everything that determines one evaluation, with a stable content hash.
//!
//! A scenario is plain data (serde), so a coordinator can store it and ship it to any worker. Its
//! [`Scenario::content_hash`] is the SHA-256 of its canonical JSON encoding (fields in declaration order,
//! floats in shortest round-trip form), so the same scenario has the same hash on every machine. Changing
//! the schema changes hashes; that is a new [`crate::SIM_VERSION`].
//!
//! # Seeds
//! `noise_seed` drives the localization error: the schedule's random parts use the stream
//! `derive_seed(noise_seed, "schedule")` and the error process `derive_seed(noise_seed, "localization")`. A
//! generated path has its own seed inside [`PathSpec`], so the same noise can be replayed on another path and
//! the other way round.

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::control::ControllerParams;
use crate::error::{Result, SimError, invalid, positive};
use crate::localization::{ErrorModel, GnssParams, Schedule};
use crate::path::PathSpec;
use crate::vehicle::VehicleParams;

/// Update rates of the simulation loop. Control and localization rates must divide the physics rate.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Rates {
    /// Physics integration rate, Hz (default 100).
    pub physics_hz: u32,
    /// Controller rate, Hz (default 50, as AutoRally's Gazebo commands).
    pub control_hz: u32,
    /// Localization update rate, Hz (default 20, AutoRally's GPS).
    pub localization_hz: u32,
}

impl Default for Rates {
    fn default() -> Self {
        Self { physics_hz: 100, control_hz: 50, localization_hz: 20 }
    }
}

/// The path of the paper-like default scenario: 20 generated segments of 10 m.
pub const DEFAULT_PATH_SEED: u64 = 2;
/// Noise seed of the default scenario. Chosen so the non-adapted baseline fails during an early outage, as
/// in the paper (at about 80 s until simulator version 4; at 42 s in version 5, whose noise stream draws
/// other numbers from the same seeds); over noise seeds 1–29 the baseline aborts in 26 cases and the
/// [`crate::REFERENCE_ADAPTER`] completes all of them with mean cross-track error below 0.09 m.
pub const DEFAULT_NOISE_SEED: u64 = 4;

/// Most pieces a σ(t) schedule may have over one horizon (the paper's schedule has about 20).
pub const MAX_SCHEDULE_PIECES: usize = 100_000;

/// A full description of one evaluation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// The path to follow.
    pub path: PathSpec,
    /// Vehicle geometry and limits.
    pub vehicle: VehicleParams,
    /// Controller parameters.
    pub controller: ControllerParams,
    /// Loop rates.
    pub rates: Rates,
    /// Localization error model and σ(t) schedule.
    pub localization: ErrorModel,
    /// Seed of the localization error.
    pub noise_seed: u64,
    /// Simulated time limit, seconds (paper: 240).
    pub horizon_s: f64,
    /// Cross-track error that aborts the run, metres (paper: 2.5).
    pub abort_cross_track_m: f64,
    /// The run ends when the true pose projects within this distance of the path's end, metres.
    pub end_tolerance_m: f64,
}

impl Default for Scenario {
    /// The paper-like scenario: a fixed 200 m generated path, intermittent outages, 240 s.
    fn default() -> Self {
        Self {
            path: PathSpec::generated(DEFAULT_PATH_SEED, 20, 10.0),
            vehicle: VehicleParams::default(),
            controller: ControllerParams::default(),
            rates: Rates::default(),
            localization: ErrorModel::default(),
            noise_seed: DEFAULT_NOISE_SEED,
            horizon_s: 240.0,
            abort_cross_track_m: 2.5,
            end_tolerance_m: 0.25,
        }
    }
}

/// Names of the built-in scenarios, for [`Scenario::preset`].
pub const PRESET_NAMES: [&str; 5] = ["paper", "gnss", "nominal", "tiny", "rally"];

/// The path of the `rally` preset: 40 generated segments of 10 m (90° arcs of radius 6.4 m).
pub const RALLY_PATH_SEED: u64 = 7;

/// The `rally` preset: where speed has a price. A 1:5 car at rally speeds — 5 m/s commanded, where a
/// 6.4-m arc asks for 3.9 m/s² of lateral acceleration and pure pursuit with a short look-ahead nears
/// its stability margin — as CommonRoad's dynamic single-track model with AutoRally's mass, inertia and
/// tyres ([`crate::single_track`]), with the delays of a hobby-grade actuation and localization chain
/// (chosen, not measured: a 50-ms steering dead time and a 50-ms servo lag, about the 0.1 s a standard
/// RC servo takes for the first 60°, and a pose estimate 50 ms old, as a GNSS/INS pipeline delivers it),
/// under the GNSS fix-state chain with a receiver's jumps ([`crate::localization::ReceiverJumps`]), on a
/// 400-m path, at the default rates.
fn rally() -> Scenario {
    Scenario {
        path: PathSpec::generated(RALLY_PATH_SEED, 40, 10.0),
        vehicle: VehicleParams {
            model: crate::vehicle::VehicleModel::SingleTrack(crate::single_track::SingleTrackParams::default()),
            max_accel_m_s2: 4.0,
            max_brake_m_s2: 6.0,
            steering_dead_time_s: 0.05,
            steering_time_constant_s: 0.05,
            ..VehicleParams::default()
        },
        controller: ControllerParams { target_speed_m_s: 5.0, ..ControllerParams::default() },
        localization: ErrorModel {
            schedule: Schedule::GnssFixStates(GnssParams {
                jumps: Some(crate::localization::ReceiverJumps::default()),
                ..GnssParams::default()
            }),
            pose_latency_s: 0.05,
            ..ErrorModel::default()
        },
        horizon_s: 120.0,
        ..Scenario::default()
    }
}

impl Scenario {
    /// A named preset:
    /// * `paper` — [`Scenario::default`], intermittent outages;
    /// * `gnss` — the same path under the GNSS fix-state chain (RTK fix / float / single point);
    /// * `nominal` — the same path at constant RTK-level σ = 0.02 m (no outage);
    /// * `tiny` — the paper scenario cut to 0.05 s, for measuring service overhead rather than simulation;
    /// * `rally` — a dynamic 1:5 car at 5 m/s with actuation and localization delays, under the GNSS chain
    ///   (its parameters and their sources are documented at this module's `rally`).
    pub fn preset(name: &str) -> Result<Scenario> {
        let base = Scenario::default();
        match name {
            "paper" => Ok(base),
            "gnss" => Ok(Scenario {
                localization: ErrorModel {
                    schedule: Schedule::GnssFixStates(GnssParams::default()),
                    ..ErrorModel::default()
                },
                ..base
            }),
            "nominal" => Ok(Scenario {
                localization: ErrorModel { schedule: Schedule::Constant(0.02), ..ErrorModel::default() },
                ..base
            }),
            "tiny" => Ok(Scenario { horizon_s: 0.05, ..base }),
            "rally" => Ok(rally()),
            _ => Err(SimError::UnknownPreset { name: name.to_owned(), known: PRESET_NAMES.join(", ") }),
        }
    }

    /// Checks every field; an evaluation of an invalid scenario is refused with the field's name.
    pub fn validate(&self) -> Result<()> {
        self.vehicle.validate()?;
        self.controller.validate()?;
        self.localization.validate()?;
        let r = &self.rates;
        for (field, hz) in [
            ("rates.physics_hz", r.physics_hz),
            ("rates.control_hz", r.control_hz),
            ("rates.localization_hz", r.localization_hz),
        ] {
            if hz == 0 {
                return Err(invalid(field, "must be > 0"));
            }
        }
        if !r.physics_hz.is_multiple_of(r.control_hz) {
            return Err(invalid("rates.control_hz", format!("must divide physics_hz ({})", r.physics_hz)));
        }
        if !r.physics_hz.is_multiple_of(r.localization_hz) {
            return Err(invalid("rates.localization_hz", format!("must divide physics_hz ({})", r.physics_hz)));
        }
        if let Some(model) = self.vehicle.single_track() {
            let dt = 1.0 / f64::from(r.physics_hz);
            let needed = crate::single_track::stiffness(&model, 0.0) * dt / crate::single_track::STABLE_STEP;
            if needed.is_nan() || needed > f64::from(crate::single_track::MAX_SUBSTEPS) {
                return Err(invalid(
                    "vehicle.model",
                    format!(
                        "its lateral modes near 0.1 m/s need {needed:.0} Runge–Kutta steps per physics step at \
                         {} Hz, at most {}: raise rates.physics_hz",
                        r.physics_hz,
                        crate::single_track::MAX_SUBSTEPS
                    ),
                ));
            }
        }
        positive("horizon_s", self.horizon_s)?;
        if self.horizon_s * r.physics_hz as f64 > 1e9 {
            return Err(invalid("horizon_s", "horizon_s × physics_hz exceeds 10⁹ steps"));
        }
        positive("abort_cross_track_m", self.abort_cross_track_m)?;
        crate::error::non_negative("end_tolerance_m", self.end_tolerance_m)?;
        self.validate_schedule_size()?;
        self.path.build().map(|_| ())
    }

    /// Bounds the σ(t) schedule's pieces over the horizon, which an evaluation holds in memory: a gap or
    /// dwell time of a nanosecond would otherwise ask for 10¹¹ of them.
    fn validate_schedule_size(&self) -> Result<()> {
        let pieces = |shortest: f64| self.horizon_s / shortest;
        let (field, expected) = match &self.localization.schedule {
            Schedule::Constant(_) => return Ok(()),
            Schedule::Outages(p) => ("localization.schedule.outages.gap_s", pieces(p.gap_s[0].min(p.gap_s[1]))),
            Schedule::GnssFixStates(p) => (
                "localization.schedule.gnss.mean_dwell_s",
                pieces(p.mean_dwell_s.iter().copied().fold(f64::INFINITY, f64::min)),
            ),
            Schedule::Series(points) => ("localization.schedule.series", points.len() as f64),
        };
        // NaN (a broken value) is refused too: only a count known to be small passes.
        if expected <= MAX_SCHEDULE_PIECES as f64 {
            Ok(())
        } else {
            Err(invalid(
                field,
                format!(
                    "would make about {expected:.3e} schedule pieces over the horizon (at most {MAX_SCHEDULE_PIECES})"
                ),
            ))
        }
    }

    /// The canonical JSON encoding that [`Scenario::content_hash`] hashes.
    pub fn canonical_json(&self) -> String {
        serde_json::to_string(self).expect("a scenario is plain data and always serializes")
    }

    /// Lowercase hex SHA-256 of [`Scenario::canonical_json`].
    pub fn content_hash(&self) -> String {
        let digest = Sha256::digest(self.canonical_json().as_bytes());
        digest.iter().map(|b| format!("{b:02x}")).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_are_valid_and_distinct() {
        let mut hashes = Vec::new();
        for name in PRESET_NAMES {
            let s = Scenario::preset(name).expect("known preset");
            s.validate().unwrap_or_else(|e| panic!("preset {name}: {e}"));
            hashes.push(s.content_hash());
        }
        hashes.sort();
        hashes.dedup();
        assert_eq!(hashes.len(), PRESET_NAMES.len());
        let err = Scenario::preset("papr").expect_err("unknown");
        assert_eq!(
            err.to_string(),
            "unknown scenario preset \"papr\"; known presets: paper, gnss, nominal, tiny, rally"
        );
    }

    #[test]
    fn hash_is_stable_and_round_trips() {
        let s = Scenario::default();
        let json = s.canonical_json();
        let back: Scenario = serde_json::from_str(&json).expect("round trip");
        assert_eq!(back, s);
        assert_eq!(back.content_hash(), s.content_hash());
        let other = Scenario { noise_seed: 99, ..Scenario::default() };
        assert_ne!(other.content_hash(), s.content_hash());
    }

    #[test]
    fn invalid_fields_are_named() {
        let s =
            Scenario { rates: Rates { physics_hz: 100, control_hz: 30, localization_hz: 20 }, ..Scenario::default() };
        assert_eq!(
            s.validate().expect_err("30 does not divide 100").to_string(),
            "scenario field rates.control_hz is invalid: must divide physics_hz (100)"
        );
        let s = Scenario { horizon_s: f64::NAN, ..Scenario::default() };
        assert!(s.validate().expect_err("NaN").to_string().contains("horizon_s"));
    }

    #[test]
    fn a_dynamic_vehicle_too_stiff_for_the_physics_rate_is_refused() {
        let mut scenario = Scenario::preset("rally").expect("preset");
        scenario.validate().expect("the rally preset is valid at the default rates");
        if let crate::vehicle::VehicleModel::SingleTrack(p) = &mut scenario.vehicle.model {
            p.yaw_inertia_kg_m2 = 1e-4;
        }
        let error = scenario.validate().expect_err("a feather's inertia").to_string();
        assert!(error.contains("vehicle.model") && error.contains("raise rates.physics_hz"), "{error}");
    }

    #[test]
    fn schedules_that_would_take_unbounded_memory_are_refused() {
        let mut scenario = Scenario::default();
        if let Schedule::Outages(p) = &mut scenario.localization.schedule {
            p.gap_s = [1e-9, 1e-9];
        }
        let error = scenario.validate().expect_err("a nanosecond gap").to_string();
        assert!(error.contains("localization.schedule.outages.gap_s") && error.contains("at most 100000"), "{error}");
        Scenario::default().validate().expect("the paper's schedule is far inside the bound");
    }
}
