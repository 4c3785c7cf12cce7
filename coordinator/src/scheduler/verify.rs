//! Confirming results before they can matter (the policy is [`crate::campaign::VerificationPolicy`]).
//! Evaluation is bit-for-bit deterministic, so the coordinator's own evaluation of a result is an exact
//! check: equal bits confirm it, anything else is a lie (or a broken worker) and is treated the same way.

use std::collections::{HashMap, HashSet};

use evoadapt_sim::{Metrics, PreparedScenario};

use crate::error::{CoordinatorError, Result};
use crate::model::{EvalKey, REUSED, RunId, VERIFIER};
use crate::scheduler::Scheduler;
use crate::scheduler::state::{RunState, State};
use crate::store::WriteOp;

/// What checking a complete generation found.
pub(super) enum Checked {
    /// Every result that matters is confirmed: the generation may advance.
    Confirmed,
    /// Results were corrected or discarded: look at the generation again.
    Changed,
}

/// Whether the seeded draw picks this result for a spot check: a function of the run seed and the key
/// only, so which results are checked does not depend on timing or workers.
fn spot_checked(run_seed: u64, key: EvalKey, fraction: f64) -> bool {
    if fraction <= 0.0 {
        return false;
    }
    let draw = evoadapt_sim::rng::derive_indexed_seed(
        run_seed,
        "spot-check",
        (key.genome.0 as u64) << 8 | u64::from(key.scenario),
    );
    ((draw >> 11) as f64 / (1u64 << 53) as f64) < fraction
}

/// The results of `run`'s complete generation to check now: every unconfirmed result of its best
/// `elites + top_extra` genomes (by mean fitness, ties by population order, as selection ranks them),
/// then the spot checks.
fn to_check(run: &RunState) -> Vec<EvalKey> {
    let policy = run.config.verification;
    let k = run.config.scenarios_per_genome;
    let mut ranked: Vec<(usize, f64)> =
        run.genomes.iter().enumerate().map(|(i, (id, _))| (i, run.fitness(*id))).collect();
    ranked.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
    let top = (run.config.ga.elites + policy.top_extra) as usize;
    let mut keys: Vec<EvalKey> = ranked
        .iter()
        .take(top)
        .flat_map(|(i, _)| (0..k).map(move |scenario| EvalKey { genome: run.genomes[*i].0, scenario }))
        .collect();
    let chosen: HashSet<EvalKey> = keys.iter().copied().collect();
    keys.extend(
        run.keys().filter(|key| !chosen.contains(key) && spot_checked(run.config.seed, *key, policy.spot_fraction)),
    );
    keys.retain(|key| !run.confirmed.contains(key));
    keys
}

impl Scheduler {
    /// Checks the complete generation of `run_id` before it advances (see the module doc).
    pub(super) fn check_generation(&self, state: &mut State, run_id: RunId) -> Result<Checked> {
        let Some(run) = state.runs.get(&run_id) else { return Ok(Checked::Confirmed) };
        if !run.config.verification.enabled {
            return Ok(Checked::Confirmed);
        }
        let keys = to_check(run);
        if keys.is_empty() {
            return Ok(Checked::Confirmed);
        }
        let mut prepared: HashMap<u32, PreparedScenario> = HashMap::new();
        let mut liars: Vec<(EvalKey, String, Metrics, Metrics)> = Vec::new();
        let mut confirmed = Vec::new();
        for key in &keys {
            let genome = run
                .genome(key.genome)
                .ok_or_else(|| CoordinatorError::Server(format!("genome {} is not in its generation", key.genome)))?;
            let scenario = match prepared.entry(key.scenario) {
                std::collections::hash_map::Entry::Occupied(e) => e.into_mut(),
                std::collections::hash_map::Entry::Vacant(e) => e.insert(
                    PreparedScenario::new(&run.scenarios[key.scenario as usize].scenario)
                        .map_err(|e| CoordinatorError::Server(e.to_string()))?,
                ),
            };
            let truth = scenario.evaluate(genome).map_err(|e| CoordinatorError::Server(e.to_string()))?;
            let claimed = run.done[key];
            if truth.bit_eq(&claimed) {
                confirmed.push(*key);
            } else {
                let producer = run.producers.get(key).cloned().unwrap_or_else(|| REUSED.to_owned());
                liars.push((*key, producer, claimed, truth));
            }
        }
        let checked = keys.len();
        let run = state.runs.get_mut(&run_id).ok_or_else(|| CoordinatorError::Server("run vanished".into()))?;
        if !confirmed.is_empty() {
            self.writer
                .queue(vec![WriteOp::ConfirmEvaluations(confirmed.iter().map(|k| (k.genome, k.scenario)).collect())]);
        }
        run.confirmed.extend(confirmed);
        self.verified.fetch_add(checked as u64, std::sync::atomic::Ordering::Relaxed);
        if liars.is_empty() {
            return Ok(Checked::Confirmed);
        }
        let mut ops = Vec::new();
        let mut quarantined = HashSet::new();
        for (key, producer, claimed, truth) in &liars {
            tracing::warn!(worker = %producer, genome = %key.genome, k = key.scenario, "a result contradicted by the coordinator's own evaluation");
            let run = state.runs.get_mut(&run_id).ok_or_else(|| CoordinatorError::Server("run vanished".into()))?;
            run.done.insert(*key, *truth);
            run.producers.insert(*key, VERIFIER.to_owned());
            run.confirmed.insert(*key);
            ops.push(WriteOp::CorrectEvaluation {
                genome_id: key.genome,
                scenario_index: key.scenario,
                metrics: *truth,
                worker_id: VERIFIER.to_owned(),
            });
            if let Some(worker) = state.workers.get_mut(producer) {
                let reason = format!(
                    "its result for genome {} scenario {} differed from the coordinator's evaluation",
                    key.genome, key.scenario
                );
                worker.quarantined.get_or_insert(reason);
                quarantined.insert(producer.clone());
                ops.push(WriteOp::Quarantine {
                    worker_id: producer.clone(),
                    genome_id: key.genome,
                    scenario_index: key.scenario,
                    claimed_json: serde_json::to_string(claimed).unwrap_or_default(),
                    actual_json: serde_json::to_string(truth).unwrap_or_default(),
                });
            }
        }
        // Everything else a quarantined worker sent and nobody confirmed is evaluated again, in every run's
        // current generation (completed generations are in the database; their use of such results is
        // what an audit lists).
        for run in state.runs.values_mut() {
            let discarded: Vec<EvalKey> = run
                .producers
                .iter()
                .filter(|(key, producer)| quarantined.contains(*producer) && !run.confirmed.contains(key))
                .map(|(key, _)| *key)
                .collect();
            if discarded.is_empty() {
                continue;
            }
            for key in &discarded {
                run.done.remove(key);
                run.producers.remove(key);
                run.requeue_front(*key);
            }
            ops.push(WriteOp::DiscardEvaluations(discarded.iter().map(|k| (k.genome, k.scenario)).collect()));
        }
        self.writer.queue(ops);
        self.work_available.notify_waiters();
        Ok(Checked::Changed)
    }
}
