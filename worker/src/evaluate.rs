//! Evaluating a lease on all threads. Pure computation over the lease's values: no network, no clock.

use std::collections::HashMap;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use evoadapt_sim::{Metrics, PreparedScenario, Scenario};

use crate::Counters;
use crate::client::{Lease, Task};

/// Why a task could not be evaluated. The worker reports it when it gives the lease back, so that the
/// coordinator hands the task to another worker (and fails its run if no worker can evaluate it).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EvaluationError {
    /// A scenario does not parse, does not match its hash, or cannot be built.
    #[error("scenario {hash}: {reason}")]
    Scenario {
        /// The scenario's hash.
        hash: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A task names a scenario the lease does not carry.
    #[error("the lease lacks scenario {0}")]
    MissingScenario(String),
    /// The simulator refused a genome.
    #[error("genome {genome_id}: {reason}")]
    Genome {
        /// The genome.
        genome_id: u64,
        /// Why.
        reason: String,
    },
    /// An evaluation thread panicked.
    #[error("an evaluation thread panicked")]
    Panicked,
}

/// One task's outcome.
pub(crate) type Outcome = Result<Metrics, EvaluationError>;

/// Evaluates every task of a lease on `threads` threads; the outcomes keep the lease's task order. A task
/// fails alone: a scenario that cannot be built fails the tasks that use it, not the others.
pub(crate) fn evaluate_lease(lease: &Lease, threads: usize, counters: &Counters) -> Vec<Outcome> {
    let prepared = prepare_scenarios(&lease.scenarios);
    let next = AtomicUsize::new(0);
    let slots: Vec<Mutex<Option<Outcome>>> = lease.tasks.iter().map(|_| Mutex::new(None)).collect();
    std::thread::scope(|scope| {
        for _ in 0..threads.min(lease.tasks.len()) {
            scope.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(task) = lease.tasks.get(i) else {
                        break;
                    };
                    let outcome = evaluate_task(task, &prepared);
                    counters.evaluated.fetch_add(1, Ordering::Relaxed);
                    if let Ok(mut slot) = slots[i].lock() {
                        *slot = Some(outcome);
                    }
                }
            });
        }
    });
    slots.into_iter().map(|slot| slot.into_inner().ok().flatten().unwrap_or(Err(EvaluationError::Panicked))).collect()
}

/// Each scenario of a lease, built, or why it cannot be.
fn prepare_scenarios(
    scenarios: &HashMap<String, String>,
) -> HashMap<String, Result<PreparedScenario, EvaluationError>> {
    let invalid = |hash: &str, reason: String| EvaluationError::Scenario { hash: hash.to_owned(), reason };
    scenarios
        .iter()
        .map(|(hash, json)| {
            let prepared =
                serde_json::from_str::<Scenario>(json).map_err(|e| invalid(hash, e.to_string())).and_then(|scenario| {
                    if scenario.content_hash() == *hash {
                        PreparedScenario::new(&scenario).map_err(|e| invalid(hash, e.to_string()))
                    } else {
                        Err(invalid(hash, "does not match its content hash".into()))
                    }
                });
            (hash.clone(), prepared)
        })
        .collect()
}

fn evaluate_task(task: &Task, prepared: &HashMap<String, Result<PreparedScenario, EvaluationError>>) -> Outcome {
    let scenario = prepared
        .get(&task.scenario_hash)
        .ok_or_else(|| EvaluationError::MissingScenario(task.scenario_hash.clone()))?
        .as_ref()
        .map_err(Clone::clone)?;
    scenario
        .evaluate(&task.genome)
        .map_err(|e| EvaluationError::Genome { genome_id: task.genome_id, reason: e.to_string() })
}

#[cfg(test)]
mod tests {
    use evoadapt_sim::Genome;

    use super::*;

    fn lease(scenario: &Scenario, genomes: &[Genome]) -> Lease {
        let hash = scenario.content_hash();
        Lease {
            id: "l".into(),
            tasks: genomes
                .iter()
                .enumerate()
                .map(|(i, g)| Task {
                    genome_id: i as u64 + 1,
                    scenario_index: 0,
                    scenario_hash: hash.clone(),
                    genome: *g,
                })
                .collect(),
            scenarios: HashMap::from([(hash, scenario.canonical_json())]),
        }
    }

    #[test]
    fn results_keep_task_order_and_equal_a_direct_evaluation_on_any_thread_count() {
        let scenario = Scenario::preset("tiny").expect("preset");
        let genomes = [Genome::baseline(), evoadapt_sim::REFERENCE_ADAPTER, Genome::baseline()];
        let direct: Vec<Metrics> =
            genomes.iter().map(|g| evoadapt_sim::evaluate(g, &scenario).expect("valid")).collect();
        for threads in [1, 2, 8] {
            let got = evaluate_lease(&lease(&scenario, &genomes), threads, &Counters::default());
            assert_eq!(got.len(), direct.len());
            assert!(got.iter().zip(&direct).all(|(a, b)| a.as_ref().is_ok_and(|a| a.bit_eq(b))), "threads {threads}");
        }
    }

    #[test]
    fn a_task_whose_scenario_does_not_match_its_hash_or_is_missing_fails_alone() {
        let scenario = Scenario::preset("tiny").expect("preset");
        let good = lease(&scenario, &[Genome::baseline(), Genome::baseline()]);
        let hash = good.tasks[0].scenario_hash.clone();
        let mut tampered = good.clone();
        let json = tampered.scenarios[&hash].replace("\"noise_seed\":", "\"noise_seed\":1");
        tampered.scenarios.insert(hash.clone(), json);
        let outcomes = evaluate_lease(&tampered, 1, &Counters::default());
        for outcome in &outcomes {
            assert_eq!(
                outcome.as_ref().expect_err("tampered").to_string(),
                format!("scenario {hash}: does not match its content hash")
            );
        }
        let mut missing = good;
        missing.tasks[1].scenario_hash = "elsewhere".into();
        let outcomes = evaluate_lease(&missing, 2, &Counters::default());
        assert!(outcomes[0].is_ok(), "the other task is evaluated");
        assert_eq!(outcomes[1], Err(EvaluationError::MissingScenario("elsewhere".into())));
    }
}
