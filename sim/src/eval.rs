//! One evaluation: simulate a genome on a scenario and score it with the paper's Equation 5.
//!
//! # Loop
//! Fixed physics steps of `1/physics_hz`. On a localization tick the error process advances and Σ, u are
//! updated; on a control tick the controller reads the estimated pose (true pose + current error), adapts the
//! look-ahead and twist with the genome, and sets the actuators, which then hold until the next control
//! tick. After each physics step whose pose the next control tick reads, and at the horizon, the TRUE pose
//! is projected onto the path; its absolute cross-track error feeds the average over those measurements and
//! the maximum, and its arc length is the distance travelled (cutting corners earns nothing). The run
//! stops when the error exceeds `abort_cross_track_m` (aborted), when the true pose is within
//! `end_tolerance_m` of the path's end (path end), or at `horizon_s` (horizon).
//!
//! The fitness of the stopped run is Equation 5 ([`crate::metrics`]).
//!
//! # Many evaluations at once
//! [`evaluate_lockstep`] and [`evaluate_pairs`] advance several evaluations together in the lanes of
//! one loop (the loop's module, `lockstep.rs`, says how and why); each result is bit-identical to the
//! evaluation on its own, and one evaluation is that loop with one lane.

use crate::adapt::Genome;
use crate::error::Result;
use crate::lockstep::{self, InstructionSet, Lanes};
use crate::metrics::{Metrics, TraceRow};
use crate::path::Path;
use crate::scenario::Scenario;

/// A scenario whose path is built and validated once, for evaluating many genomes.
#[derive(Debug, Clone)]
pub struct PreparedScenario {
    scenario: Scenario,
    path: Path,
}

impl PreparedScenario {
    /// Validates `scenario` and builds its path.
    pub fn new(scenario: &Scenario) -> Result<Self> {
        scenario.validate()?;
        Ok(Self { path: scenario.path.build()?, scenario: scenario.clone() })
    }

    /// The scenario.
    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    /// The built path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Evaluates a validated genome.
    pub fn evaluate(&self, genome: &Genome) -> Result<Metrics> {
        genome.validate()?;
        Ok(self.run::<false>(genome, &mut |_| {}))
    }

    /// Evaluates a validated genome and records every control tick.
    pub fn evaluate_traced(&self, genome: &Genome) -> Result<(Metrics, Vec<TraceRow>)> {
        genome.validate()?;
        let mut trace = Vec::new();
        let metrics = self.run::<true>(genome, &mut |row| trace.push(row));
        Ok((metrics, trace))
    }

    /// The simulation loop of one evaluation: the lockstep loop with one lane. `TRACE` is a compile-time
    /// switch so the untraced loop computes no trace rows.
    fn run<const TRACE: bool>(&self, genome: &Genome, record: &mut impl FnMut(TraceRow)) -> Metrics {
        let metrics =
            Lanes::<1>::new(&[(genome, &self.scenario, &self.path)]).run::<TRACE>(InstructionSet::Detected, record);
        metrics[0]
    }
}

/// Validates and evaluates `genome` on `scenario` (builds the path; use [`PreparedScenario`] for many genomes).
pub fn evaluate(genome: &Genome, scenario: &Scenario) -> Result<Metrics> {
    PreparedScenario::new(scenario)?.evaluate(genome)
}

/// Evaluates one validated genome on several prepared scenarios in lockstep and returns their metrics
/// in the order of `scenarios`, each bit-identical to [`PreparedScenario::evaluate`] on its own.
///
/// Scenarios with the same rates are evaluated together, up to eight at a time.
pub fn evaluate_lockstep(genome: &Genome, scenarios: &[&PreparedScenario]) -> Result<Vec<Metrics>> {
    evaluate_lockstep_on(InstructionSet::Detected, genome, scenarios)
}

/// [`evaluate_lockstep`] on the given instructions.
pub fn evaluate_lockstep_on(
    instructions: InstructionSet,
    genome: &Genome,
    scenarios: &[&PreparedScenario],
) -> Result<Vec<Metrics>> {
    genome.validate()?;
    let pairs: Vec<(&Genome, &PreparedScenario)> = scenarios.iter().map(|&s| (genome, s)).collect();
    evaluate_pairs_on(instructions, &pairs).into_iter().collect()
}

/// Evaluates each (genome, scenario) pair, in lockstep with the others: lanes may carry different
/// genomes, so that a worker fills eight lanes from several genomes when each has fewer scenarios (at
/// `evolve`'s default of two scenarios per genome, four genomes at a time). Returns each pair's metrics
/// in order, bit-identical to [`PreparedScenario::evaluate`] on its own, or why its genome is invalid
/// (which fails that genome's pairs only).
pub fn evaluate_pairs(pairs: &[(&Genome, &PreparedScenario)]) -> Vec<Result<Metrics>> {
    evaluate_pairs_on(InstructionSet::Detected, pairs)
}

/// [`evaluate_pairs`] on the given instructions.
pub fn evaluate_pairs_on(instructions: InstructionSet, pairs: &[(&Genome, &PreparedScenario)]) -> Vec<Result<Metrics>> {
    let mut results: Vec<Option<Result<Metrics>>> =
        pairs.iter().map(|(genome, _)| genome.validate().err().map(Err)).collect();
    let valid: Vec<usize> = (0..pairs.len()).filter(|&i| results[i].is_none()).collect();
    let evaluations: Vec<(&Genome, &Scenario, &Path)> =
        valid.iter().map(|&i| (pairs[i].0, pairs[i].1.scenario(), pairs[i].1.path())).collect();
    for (i, metrics) in valid.into_iter().zip(lockstep::evaluate_in_groups(instructions, &evaluations)) {
        results[i] = Some(Ok(metrics));
    }
    results.into_iter().flatten().collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::StopReason;

    #[test]
    fn noiseless_run_follows_the_path_to_its_end() {
        let scenario = Scenario::preset("nominal").expect("preset");
        let scenario = Scenario {
            localization: crate::ErrorModel { schedule: crate::Schedule::Constant(0.0), ..scenario.localization },
            ..scenario
        };
        let m = evaluate(&Genome::baseline(), &scenario).expect("valid");
        assert_eq!(m.stop, StopReason::PathEnd, "{m:?}");
        assert!(m.mean_cross_track_m < 0.1, "{m:?}");
        assert!(m.sim_time_s < 240.0);
    }

    #[test]
    fn trace_has_one_row_per_control_tick() {
        let scenario = Scenario { horizon_s: 2.0, ..Scenario::default() };
        let prepared = PreparedScenario::new(&scenario).expect("valid");
        let (metrics, trace) = prepared.evaluate_traced(&Genome::baseline()).expect("valid");
        assert_eq!(trace.len(), 100);
        assert_eq!(metrics, prepared.evaluate(&Genome::baseline()).expect("valid"));
        assert!(trace.windows(2).all(|w| w[1].t > w[0].t));
    }

    #[test]
    fn still_time_is_the_time_spent_below_the_stop_speed() {
        // The reference adapter stops in the paper scenario's outages; the baseline never stops but for its
        // first steps from rest.
        let prepared = PreparedScenario::new(&Scenario::preset("paper").expect("preset")).expect("valid");
        let control_dt = 1.0 / prepared.scenario().rates.control_hz as f64;
        for genome in [crate::REFERENCE_ADAPTER, Genome::baseline()] {
            let (metrics, trace) = prepared.evaluate_traced(&genome).expect("valid");
            // The trace samples the speed once per control tick, so each stop or start may be off by one tick.
            let still_ticks = trace.iter().filter(|r| r.stands_still()).count() as f64;
            let changes = trace.windows(2).filter(|w| w[0].stands_still() != w[1].stands_still()).count() as f64;
            let ticks = metrics.still_s / control_dt;
            assert!((ticks - still_ticks).abs() <= changes + 1.0, "{genome:?}: {ticks} against {still_ticks} ticks");
            assert!((0.0..=metrics.sim_time_s).contains(&metrics.still_s), "{metrics:?}");
        }
        let stopping = prepared.evaluate(&crate::REFERENCE_ADAPTER).expect("valid");
        let moving = prepared.evaluate(&Genome::baseline()).expect("valid");
        assert!(stopping.still_s > 10.0 && moving.still_s < 0.5, "{stopping:?} {moving:?}");
    }

    #[test]
    fn invalid_genome_is_refused() {
        let mut g = Genome::baseline();
        g.w_v = -1.0;
        assert!(evaluate(&g, &Scenario::default()).is_err());
    }
}
