//! Evaluating a lease on all threads. Pure computation over the lease's values: no network, no clock.

use std::collections::HashMap;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use evoadapt_sim::{Metrics, PreparedScenario, Scenario};

use crate::Counters;
use crate::lease::{Lease, Task};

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
///
/// Consecutive tasks — one genome's scenarios or several genomes' — are one unit of work of up to eight,
/// evaluated in lockstep by [`evoadapt_sim::evaluate_pairs`], whose lanes may carry different genomes;
/// its results are bit-identical to evaluating each task alone, so how the lease is cut does not matter
/// to them. Units are as large as keeps every thread busy: eight tasks fill two AVX2 registers per
/// quantity, and at the default two scenarios per genome a genome alone would fill half of one.
pub(crate) fn evaluate_lease(lease: &Lease, threads: usize, counters: &Counters) -> Vec<Outcome> {
    let prepared = prepare_scenarios(&lease.scenarios);
    let units = units_of(lease.tasks.len(), threads);
    let next = AtomicUsize::new(0);
    let slots: Vec<Mutex<Option<Outcome>>> = lease.tasks.iter().map(|_| Mutex::new(None)).collect();
    std::thread::scope(|scope| {
        for _ in 0..threads.min(units.len()) {
            scope.spawn(|| {
                while let Some(unit) = units.get(next.fetch_add(1, Ordering::Relaxed)) {
                    let tasks = &lease.tasks[unit.clone()];
                    for (i, outcome) in unit.clone().zip(evaluate_unit(tasks, &prepared)) {
                        if let Ok(mut slot) = slots[i].lock() {
                            *slot = Some(outcome);
                        }
                    }
                    counters.evaluated.fetch_add(tasks.len(), Ordering::Relaxed);
                }
            });
        }
    });
    slots.into_iter().map(|slot| slot.into_inner().ok().flatten().unwrap_or(Err(EvaluationError::Panicked))).collect()
}

/// Most tasks evaluated in lockstep as one unit (a group of lanes of the simulator's loop).
const TASKS_PER_UNIT: usize = 8;

/// `tasks` consecutive tasks cut into units of equal size, at most [`TASKS_PER_UNIT`], and at least one
/// per thread while there are that many tasks.
fn units_of(tasks: usize, threads: usize) -> Vec<std::ops::Range<usize>> {
    let size = tasks.div_ceil(threads.max(1)).clamp(1, TASKS_PER_UNIT);
    (0..tasks).step_by(size).map(|start| start..(start + size).min(tasks)).collect()
}

/// The outcomes of consecutive tasks, in their order: the tasks whose scenario is usable are evaluated
/// together, the others fail with their scenario's error; a task whose genome the simulator refuses fails
/// with that.
fn evaluate_unit(
    tasks: &[Task],
    prepared: &HashMap<String, Result<PreparedScenario, EvaluationError>>,
) -> Vec<Outcome> {
    let scenarios: Vec<Result<&PreparedScenario, EvaluationError>> = tasks
        .iter()
        .map(|task| {
            prepared
                .get(&task.scenario_hash)
                .ok_or_else(|| EvaluationError::MissingScenario(task.scenario_hash.clone()))?
                .as_ref()
                .map_err(Clone::clone)
        })
        .collect();
    let usable: Vec<(&Task, &PreparedScenario)> =
        tasks.iter().zip(&scenarios).filter_map(|(task, s)| s.as_ref().ok().map(|&s| (task, s))).collect();
    let pairs: Vec<(&evoadapt_sim::Genome, &PreparedScenario)> =
        usable.iter().map(|(task, scenario)| (&task.genome, *scenario)).collect();
    let mut metrics = evoadapt_sim::evaluate_pairs(&pairs).into_iter().zip(&usable).map(|(result, (task, _))| {
        result.map_err(|e| EvaluationError::Genome { genome_id: task.genome_id, reason: e.to_string() })
    });
    scenarios
        .into_iter()
        .map(|scenario| match scenario {
            Ok(_) => metrics.next().unwrap_or(Err(EvaluationError::Panicked)),
            Err(e) => Err(e),
        })
        .collect()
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
    fn leases_are_cut_into_units_of_up_to_eight_that_keep_every_thread_busy() {
        assert_eq!(units_of(0, 2), vec![]);
        assert_eq!(units_of(7, 2), vec![0..4, 4..7]);
        assert_eq!(units_of(16, 2), vec![0..8, 8..16]);
        assert_eq!(units_of(20, 1), vec![0..8, 8..16, 16..20]);
        assert_eq!(units_of(3, 8), vec![0..1, 1..2, 2..3]);
    }

    #[test]
    fn genomes_evaluated_together_each_equal_a_direct_evaluation() {
        // Two genomes on three noise seeds each, listed genome by genome as the coordinator leases them
        // (on one thread, one unit: lanes of both genomes), and a task of the first genome whose scenario
        // the lease lacks: it fails alone, the others are the bits of evaluating each task by itself.
        let scenarios: Vec<Scenario> = (0..3)
            .map(|seed| Scenario { noise_seed: seed, horizon_s: 20.0, ..Scenario::preset("nominal").expect("preset") })
            .collect();
        let genomes = [evoadapt_sim::REFERENCE_ADAPTER, Genome::baseline()];
        let mut tasks = Vec::new();
        for (g, genome) in genomes.iter().enumerate() {
            for (k, scenario) in scenarios.iter().enumerate() {
                tasks.push(Task {
                    genome_id: g as u64 + 1,
                    scenario_index: k as u32,
                    scenario_hash: scenario.content_hash(),
                    genome: *genome,
                });
            }
        }
        tasks.insert(1, Task { scenario_hash: "elsewhere".into(), ..tasks[0].clone() });
        let lease = Lease {
            id: "l".into(),
            scenarios: scenarios.iter().map(|s| (s.content_hash(), s.canonical_json())).collect(),
            tasks,
        };
        for threads in [1, 2] {
            let outcomes = evaluate_lease(&lease, threads, &Counters::default());
            assert_eq!(outcomes[1], Err(EvaluationError::MissingScenario("elsewhere".into())));
            for (task, outcome) in lease.tasks.iter().zip(&outcomes).filter(|(t, _)| t.scenario_hash != "elsewhere") {
                let scenario = &scenarios[task.scenario_index as usize];
                let direct = evoadapt_sim::evaluate(&task.genome, scenario).expect("valid");
                assert!(outcome.as_ref().is_ok_and(|m| m.bit_eq(&direct)), "{task:?}");
            }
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
