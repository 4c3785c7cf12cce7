//! Choosing the adapter a finished run reports, on validation scenarios the GA never saw
//! ([`crate::campaign::ValidationPolicy`]). A pure function of the last generation and the run's
//! configuration, computed off the lock with the rest of the last generation's completion.

use evoadapt_sim::{Genome, PreparedScenario, Scenario};

use crate::error::{CoordinatorError, Result};
use crate::model::GenomeId;
use crate::scheduler::state::RunState;
use crate::store::{ValidationRow, WriteOp};
use crate::strategy;

/// The chosen genome, with what chose it.
pub(super) struct Validated {
    pub(super) scenarios: Vec<(String, String)>,
    pub(super) rows: Vec<ValidationRow>,
    pub(super) chosen: GenomeId,
    pub(super) fitness: f64,
}

impl Validated {
    /// The write that records it.
    pub(super) fn into_op(self, run_id: crate::model::RunId) -> WriteOp {
        WriteOp::RecordValidation {
            run_id,
            scenarios: self.scenarios,
            rows: self.rows,
            chosen: self.chosen,
            fitness: self.fitness,
        }
    }
}

/// Validates the fittest distinct genomes of the run's last generation (`fitness` is each genome's
/// training fitness) and picks the best on validation; `None` when the run's policy turns validation off.
pub(super) fn validate(last: &RunState, fitness: &[(GenomeId, f64)]) -> Result<Option<Validated>> {
    let policy = last.config.validation;
    if policy.scenarios == 0 {
        return Ok(None);
    }
    let told = last.parents(fitness);
    // Identical genes score identically, so each is validated once (elites and unchanged copies repeat).
    let candidates: Vec<(GenomeId, Genome, f64)> =
        strategy::best_distinct(&last.config, &told, policy.candidates as usize)
            .into_iter()
            .map(|i| (told[i].id, told[i].genome, told[i].fitness))
            .collect();
    let scenarios: Vec<Scenario> = (0..policy.scenarios).map(|j| last.config.validation_scenario(j)).collect();
    let prepared: Vec<PreparedScenario> = scenarios
        .iter()
        .map(|scenario| PreparedScenario::new(scenario).map_err(|e| CoordinatorError::InvalidConfig(e.to_string())))
        .collect::<Result<_>>()?;
    let hashes: Vec<String> = scenarios.iter().map(Scenario::content_hash).collect();
    let lanes: Vec<&PreparedScenario> = prepared.iter().collect();
    let mut rows = Vec::with_capacity(candidates.len() * lanes.len());
    // (validation fitness, training fitness, id) of the best so far: higher fitnesses, then the lower id.
    let mut best: Option<(f64, f64, GenomeId)> = None;
    for (id, genome, training) in candidates {
        let metrics = evoadapt_sim::evaluate_lockstep(&genome, &lanes)
            .map_err(|e| CoordinatorError::Server(format!("genome {id} cannot be validated: {e}")))?;
        let mut fitnesses: Vec<f64> = metrics.iter().map(|m| m.fitness).collect();
        let score = last.config.fitness_aggregate.of(&mut fitnesses);
        let better = best.is_none_or(|(s, t, _)| score.total_cmp(&s).then(training.total_cmp(&t)).is_gt());
        if better {
            best = Some((score, training, id));
        }
        rows.extend(metrics.into_iter().zip(&hashes).enumerate().map(|(j, (metrics, hash))| ValidationRow {
            genome_id: id,
            scenario_index: j as u32,
            scenario_hash: hash.clone(),
            metrics,
        }));
    }
    let Some((fitness, _, chosen)) = best else { return Ok(None) };
    let scenarios =
        hashes.into_iter().zip(&scenarios).map(|(hash, scenario)| (hash, scenario.canonical_json())).collect();
    Ok(Some(Validated { scenarios, rows, chosen, fitness }))
}
