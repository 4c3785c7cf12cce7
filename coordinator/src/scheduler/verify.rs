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

/// What evaluating a generation's results again found.
#[derive(Debug, Default)]
pub(super) struct Checked {
    /// Results found equal.
    pub confirmed: Vec<EvalKey>,
    /// Results found different, with the coordinator's metrics.
    pub contradicted: Vec<(EvalKey, Metrics)>,
}

/// Evaluates again the results of a complete generation that must be confirmed before they can matter
/// (see the module doc). Pure, so it runs without the scheduler's lock.
pub(super) fn check(run: &RunState) -> Result<Checked> {
    let mut checked = Checked::default();
    if !run.config.verification.enabled {
        return Ok(checked);
    }
    let mut prepared: HashMap<u32, PreparedScenario> = HashMap::new();
    for key in to_check(run) {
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
        if truth.bit_eq(&run.done[&key]) {
            checked.confirmed.push(key);
        } else {
            checked.contradicted.push((key, truth));
        }
    }
    Ok(checked)
}

impl Scheduler {
    /// Replaces contradicted results of `run_id`'s generation by the coordinator's own, quarantines the
    /// workers that sent them, and discards everything else they sent that nobody confirmed.
    pub(super) fn correct(&self, state: &mut State, run_id: RunId, contradicted: &[(EvalKey, Metrics)]) {
        let mut ops = Vec::new();
        let mut quarantined = HashSet::new();
        for (key, truth) in contradicted {
            let Some(run) = state.runs.get_mut(&run_id) else { return };
            let Some(claimed) = run.done.insert(*key, *truth) else { continue };
            let producer = run.producers.insert(*key, VERIFIER.to_owned()).unwrap_or_else(|| REUSED.to_owned());
            tracing::warn!(worker = %producer, genome = %key.genome, k = key.scenario, "a result contradicted by the coordinator's own evaluation");
            run.confirmed.insert(*key);
            ops.push(WriteOp::CorrectEvaluation {
                genome_id: key.genome,
                scenario_index: key.scenario,
                metrics: *truth,
                worker_id: VERIFIER.to_owned(),
            });
            if let Some(worker) = state.workers.get_mut(&producer) {
                let reason = format!(
                    "its result for genome {} scenario {} differed from the coordinator's evaluation",
                    key.genome, key.scenario
                );
                worker.quarantined.get_or_insert(reason);
                let certificate = worker.certificate.clone();
                if let Some(subject) = &certificate {
                    state.quarantined_certificates.insert(subject.clone());
                }
                quarantined.insert(producer.clone());
                ops.push(WriteOp::Quarantine {
                    worker_id: producer.clone(),
                    genome_id: key.genome,
                    scenario_index: key.scenario,
                    claimed_json: serde_json::to_string(&claimed).unwrap_or_default(),
                    actual_json: serde_json::to_string(truth).unwrap_or_default(),
                    certificate_subject: certificate,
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
    }
}
