//! Completing a generation: its summary, the next generation (a pure function of the run's configuration
//! and the finished generation, [`crate::ga`]), and the reuse of known results for genomes identical to
//! one of their parents.

use std::collections::HashMap;

use evoadapt_sim::Metrics;

use crate::error::Result;
use crate::ga::Offspring;
use crate::model::{EvalKey, FrontRank, GenerationSummary, GenomeId, KeyHasher, KeyMap, KeySet, REUSED, RunId};
use crate::scheduler::state::{RunState, ScenarioSlot, State, generation_scenarios};
use crate::scheduler::{Scheduler, race, validate, verify};
use crate::store::{EvaluationRow, GenerationRows, NewGenome, WriteOp, WriterHandle};
use crate::strategy::{self, StrategyState};

/// A generation's rows, with each genome's id derived from (run, generation, index): the one place that
/// numbers genomes.
pub(super) fn generation_rows(
    run_id: RunId,
    generation: u32,
    offspring: &[Offspring],
    scenarios: Vec<(String, String)>,
    strategy_state: &StrategyState,
) -> GenerationRows {
    GenerationRows {
        strategy_state: strategy_state.to_stored(),
        run_id,
        generation,
        genomes: offspring
            .iter()
            .enumerate()
            .map(|(i, o)| NewGenome {
                id: GenomeId::new(run_id, generation, i as u32),
                genome: o.genome,
                operator: o.operator.name(),
                parents: o.parents.clone(),
            })
            .collect(),
        scenarios,
    }
}

/// The (hash, canonical JSON) rows of a generation's scenarios.
pub(super) fn scenario_rows(scenarios: &[ScenarioSlot]) -> Vec<(String, String)> {
    scenarios.iter().map(|s| (s.hash.clone(), s.json.clone())).collect()
}

/// The (id, genes) of each genome of a generation, for the scheduler's memory.
pub(super) fn members(rows: &GenerationRows) -> Vec<(GenomeId, evoadapt_sim::Genome)> {
    rows.genomes.iter().map(|g| (g.id, g.genome)).collect()
}

impl Scheduler {
    /// Starts [`Scheduler::complete_generations`] for `runs` on a blocking thread, which runs to its end
    /// even if whoever started it (a request) is dropped. Watchers are told once what the completions
    /// wrote is committed, so that a campaign's last generation is seen at once, not at a watcher's next
    /// refresh.
    pub(super) fn spawn_completions(self: &std::sync::Arc<Self>, runs: Vec<RunId>) -> tokio::task::JoinHandle<()> {
        let scheduler = self.clone();
        tokio::task::spawn_blocking(move || {
            runs.into_iter().for_each(|run_id| scheduler.complete_generations(run_id));
            // Queued after the completions' writes, this empty write is acknowledged once they are committed.
            let written = scheduler.writer.send(Vec::new());
            tokio::spawn(async move {
                if WriterHandle::committed(written).await.is_ok() {
                    scheduler.bump_progress();
                }
            });
        })
    }

    /// Completes the run's generation if it is fully evaluated, then the next ones while they are complete
    /// already (a generation made only of copies of the previous one is complete as soon as it exists).
    /// The CPU work — confirming results, breeding, building the next generation's scenarios — runs on a
    /// copy of the generation with the scheduler's lock released, so leases, heartbeats and submissions
    /// of other runs never wait for it; the outcome is applied only if the generation has not changed
    /// meanwhile. A run whose next generation cannot be built fails with the reason. Blocking: call it
    /// from a blocking thread.
    pub(super) fn complete_generations(&self, run_id: RunId) {
        loop {
            let Some(finished) = self.begin_completion(run_id) else { return };
            let outcome = compute(run_id, &finished);
            match self.finish_completion(run_id, &finished, outcome) {
                Ok(true) => continue,
                Ok(false) => return,
                Err(error) => {
                    let mut state = self.lock();
                    let op = super::lease::fail_run(
                        &mut state,
                        run_id,
                        format!("generation {} could not be completed: {error}", finished.generation),
                    );
                    self.writer.queue(vec![op]);
                    self.bump_progress();
                    return;
                }
            }
        }
    }

    /// A copy of the run's generation to complete, if it is complete and nobody is completing it already;
    /// marks it as being completed.
    fn begin_completion(&self, run_id: RunId) -> Option<RunState> {
        let mut state = self.lock();
        let run = state.runs.get(&run_id)?;
        if !run.is_complete() || run.status.is_final() || run.completing {
            return None;
        }
        // Drawn on the run itself, so that this copy and the next ones of the generation carry the draw.
        let streaks: HashMap<&str, u32> = state
            .workers
            .iter()
            .filter(|(_, w)| w.secret.is_some())
            .map(|(id, w)| (id.as_str(), w.confirmed_streak))
            .collect();
        verify::draw_spot_checks(run, |worker| streaks.get(worker).copied());
        // Other workers confirm first, when there are any, the results of the genomes on top once the
        // race has settled which those are; their answers start the completion again.
        if run.is_race_settled() && self.ask_workers_to_confirm(&mut state, run_id, std::time::Instant::now()) {
            return None;
        }
        let run = state.runs.get_mut(&run_id)?;
        run.completing = true;
        Some(run.clone())
    }

    /// Applies a completion computed on `finished` if the run's generation is still exactly that one;
    /// returns whether to look at the run again.
    fn finish_completion(&self, run_id: RunId, finished: &RunState, outcome: Result<Outcome>) -> Result<bool> {
        let mut state = self.lock();
        let Some(run) = state.runs.get_mut(&run_id) else { return Ok(false) };
        run.completing = false;
        let unchanged = run.generation == finished.generation
            && run.done.len() == finished.done.len()
            && run.done.iter().all(|(key, m)| finished.done.get(key).is_some_and(|f| f.bit_eq(m)));
        if !unchanged {
            // Results were discarded or corrected meanwhile (a worker of this run was caught elsewhere):
            // the generation is completed again once it is complete again.
            return Ok(true);
        }
        let outcome = outcome?;
        if let Some(raced) = outcome.race {
            // Settled: look again, now to confirm and advance. Else race the new set, and look again when
            // its results are in (at once if they all were known).
            run.race_settled = raced == run.raced();
            let ops = run.set_raced(raced).into_ops();
            if !ops.is_empty() {
                self.writer.queue(ops);
            }
            let again = run.is_complete();
            if !again {
                self.work_available.notify_waiters();
            }
            return Ok(again);
        }
        self.verified.fetch_add(outcome.checked as u64, std::sync::atomic::Ordering::Relaxed);
        // Unanswered requests for confirmation are settled by the coordinator's own evaluation now.
        run.confirming.clear();
        run.to_confirm.clear();
        if !outcome.confirmed.is_empty() {
            self.writer.queue(vec![WriteOp::ConfirmEvaluations {
                keys: outcome.confirmed.iter().map(|k| (k.genome, k.scenario)).collect(),
                by_coordinator: true,
            }]);
            run.confirmed.extend(outcome.confirmed.iter().copied());
            run.verified.extend(outcome.confirmed.iter().copied());
            let producers: Vec<String> =
                outcome.confirmed.iter().filter_map(|key| run.producer_of(key).map(str::to_owned)).collect();
            credit(&mut state, producers);
        }
        if !outcome.disputes.is_empty() {
            // A confirmer that lied is quarantined, and its unconfirmed results (here too) discarded.
            self.settle_disputes(&mut state, run_id, &outcome.disputes);
            if !state.runs.get(&run_id).is_some_and(RunState::is_complete) {
                return Ok(true);
            }
        }
        let Some(run) = state.runs.get_mut(&run_id) else { return Ok(false) };
        let Some(advance) = outcome.advance else {
            // A result was contradicted: correct it, quarantine its worker, look at the generation again.
            self.correct(&mut state, run_id, &outcome.contradicted);
            return Ok(true);
        };
        // A finished run's validation is written in the transaction that finishes it.
        let mut ops: Vec<WriteOp> = advance.validated.map(|v| v.into_op(run_id)).into_iter().collect();
        ops.push(WriteOp::CompleteGeneration {
            run_id,
            fitness: advance.fitness,
            fronts: advance.fronts,
            summary: advance.summary,
            expected_evaluations: run.task_count() as i64,
            finished: advance.next.is_none(),
        });
        let Some(next) = advance.next else {
            state.runs.remove(&run_id);
            tracing::info!(run = %run_id, best = advance.summary.best_fitness, "run finished");
            self.writer.queue(ops);
            return Ok(false);
        };
        let Reused { done, rows: reused, confirmed, verified, confirmers, origins } = next.reused;
        let mut next_run = RunState::new(
            run.campaign_id,
            run.config.clone(),
            run.status,
            finished.generation + 1,
            members(&next.rows),
            next.scenarios,
            done,
        );
        next_run.producers = reused.iter().map(|row| (row.key(), REUSED.to_owned())).collect();
        next_run.confirmed = confirmed.iter().copied().collect();
        next_run.verified = verified.iter().copied().collect();
        next_run.confirmers = confirmers.into_iter().collect();
        next_run.origins = origins.into_iter().collect();
        next_run.spot_secret = run.spot_secret.clone();
        next_run.strategy_state = next.strategy_state;
        let by_workers: Vec<_> =
            confirmed.iter().filter(|k| !next_run.verified.contains(k)).map(|k| (k.genome, k.scenario)).collect();
        let by_coordinator: Vec<_> = verified.iter().map(|k| (k.genome, k.scenario)).collect();
        ops.push(WriteOp::InsertGeneration(next.rows));
        if !reused.is_empty() {
            ops.push(WriteOp::InsertEvaluations(reused));
        }
        for (keys, by_coordinator) in [(by_workers, false), (by_coordinator, true)] {
            if !keys.is_empty() {
                ops.push(WriteOp::ConfirmEvaluations { keys, by_coordinator });
            }
        }
        let complete = next_run.is_complete();
        self.install(&mut state, run_id, next_run);
        self.writer.queue(ops);
        Ok(complete)
    }
}

/// Lengthens the confirmed streak of each producer, once per result of it confirmed.
pub(super) fn credit(state: &mut State, producers: impl IntoIterator<Item = String>) {
    for producer in producers {
        if let Some(seen) = state.workers.get_mut(&producer) {
            seen.confirmed_streak = seen.confirmed_streak.saturating_add(1);
        }
    }
}

/// What completing a generation found, computed off the lock.
struct Outcome {
    /// When the race is not settled yet (or the generation's settled race was not recorded): the genomes
    /// to race; nothing else is computed then.
    race: Option<Vec<bool>>,
    /// Results the coordinator evaluated again.
    checked: usize,
    /// Of them, those it found equal.
    confirmed: Vec<EvalKey>,
    /// Of them, those it found different: (key, the coordinator's metrics).
    contradicted: Vec<(EvalKey, Metrics)>,
    /// The coordinator's metrics for each disputed result.
    disputes: Vec<(EvalKey, Metrics)>,
    /// When nothing was contradicted: the summary and the next generation.
    advance: Option<Advance>,
}

/// A confirmed generation's summary and what follows it.
struct Advance {
    fitness: Vec<(GenomeId, f64)>,
    fronts: Vec<(GenomeId, FrontRank)>,
    summary: GenerationSummary,
    /// `None` after the last generation.
    next: Option<NextGeneration>,
    /// After the last generation: the adapter the run reports, unless validation is off.
    validated: Option<validate::Validated>,
}

struct NextGeneration {
    rows: GenerationRows,
    scenarios: Vec<ScenarioSlot>,
    reused: Reused,
    strategy_state: StrategyState,
}

/// Confirms what matters of a complete generation and, if everything holds, breeds the next one: a pure
/// function of the generation (and the run's configuration), so where and when it runs changes nothing.
fn compute(run_id: RunId, finished: &RunState) -> Result<Outcome> {
    if !finished.config.racing.is_off() {
        let raced = race::settle(finished);
        if !finished.race_settled || raced != finished.raced() {
            return Ok(Outcome {
                race: Some(raced),
                checked: 0,
                confirmed: Vec::new(),
                contradicted: Vec::new(),
                disputes: Vec::new(),
                advance: None,
            });
        }
    }
    let fitness = finished.fitness();
    let verify::Checked { confirmed, contradicted, disputes } = verify::check(finished, &fitness)?;
    let checked = confirmed.len() + contradicted.len();
    if !contradicted.is_empty() {
        return Ok(Outcome { race: None, checked, confirmed, contradicted, disputes, advance: None });
    }
    let parents = finished.parents(&fitness);
    let fronts = strategy::fronts(&finished.config, &parents)
        .map(|ranks| parents.iter().zip(ranks).map(|(p, (front, crowding))| (p.id, FrontRank::new(front, crowding))))
        .into_iter()
        .flatten()
        .collect();
    let summary = GenerationSummary::of(finished.generation, &fitness);
    let next = finished.generation + 1;
    let last = next >= finished.config.ga.generations;
    let validated = if last { validate::validate(finished, &fitness)? } else { None };
    let next = if last {
        None
    } else {
        let asked = strategy::next_generation(&finished.config, next, &parents, &finished.strategy_state)?;
        let scenarios = generation_scenarios(&finished.config, next)?;
        let rows = generation_rows(run_id, next, &asked.offspring, scenario_rows(&scenarios), &asked.state);
        // What the coordinator just confirmed counts as such for the copies the next generation takes over.
        let reused = reuse_known(finished, &confirmed.iter().copied().collect(), &rows);
        Some(NextGeneration { rows, scenarios, reused, strategy_state: asked.state })
    };
    Ok(Outcome {
        race: None,
        checked,
        confirmed,
        contradicted,
        disputes,
        advance: Some(Advance { fitness, fronts, summary, next, validated }),
    })
}

/// What the next generation takes over from the finished one: the known results, their rows, and those of
/// them whose source result was confirmed (a copy of a confirmed result is confirmed; the others are checked
/// if they come to matter).
struct Reused {
    done: KeyMap<Metrics>,
    rows: Vec<EvaluationRow>,
    confirmed: Vec<EvalKey>,
    /// Those of `confirmed` whose source the coordinator itself confirmed.
    verified: Vec<EvalKey>,
    /// Who confirmed the source of the others.
    confirmers: Vec<(EvalKey, String)>,
    /// Who produced each copy's source.
    origins: Vec<(EvalKey, String)>,
}

/// A known result: its metrics, whether the coordinator confirmed it, else which worker did, and who
/// produced it.
struct Known<'a> {
    metrics: Metrics,
    verified: bool,
    confirmer: Option<&'a str>,
    /// The worker that produced it (following copies back to the original).
    origin: Option<&'a str>,
}

/// Results of the next generation that are already known. Evaluation is a pure function of (genes,
/// scenario): a genome of the next generation identical to one of the finished generation (elites,
/// unvaried copies — about half of each generation at the paper's rates) on a scenario of the same content
/// gets the stored metrics instead of a second simulation.
fn reuse_known(finished: &RunState, just_verified: &KeySet, next: &GenerationRows) -> Reused {
    let k = finished.config.scenarios_per_genome as usize;
    // Identical genomes of the finished generation have identical results; the copy is confirmed (by the
    // coordinator) if any of them was.
    let mut known: HashMap<([u64; 9], &str), Known<'_>, KeyHasher> = HashMap::default();
    // The results kept aside (extra scenarios of genomes not raced) are results all the same.
    // In a fixed order, so that which of identical sources a copy names does not depend on hashing.
    let mut spare: Vec<(EvalKey, &Metrics)> =
        finished.spare.iter().map(|(key, spare)| (*key, &spare.metrics)).collect();
    spare.sort_unstable_by_key(|(key, _)| *key);
    let done = finished.keys().filter_map(|key| finished.done.get(&key).map(|metrics| (key, metrics)));
    for (key, metrics) in done.chain(spare) {
        let Some(genome) = finished.genome(key.genome) else { continue };
        let hash = finished.scenarios[key.scenario as usize].hash.as_str();
        let origin = finished.producer_of(&key);
        let entry = known.entry((genome.to_array().map(f64::to_bits), hash)).or_insert(Known {
            metrics: *metrics,
            verified: false,
            confirmer: None,
            origin,
        });
        entry.verified |= finished.verified.contains(&key) || just_verified.contains(&key);
        if finished.confirmed.contains(&key) {
            entry.confirmer = entry.confirmer.or(finished.confirmers.get(&key).map(String::as_str));
        }
    }
    let mut reused = Reused {
        done: KeyMap::default(),
        rows: Vec::new(),
        confirmed: Vec::new(),
        verified: Vec::new(),
        confirmers: Vec::new(),
        origins: Vec::new(),
    };
    for genome in &next.genomes {
        let bits = genome.genome.to_array().map(f64::to_bits);
        for (scenario, (hash, _)) in next.scenarios.iter().enumerate() {
            if let Some(source) = known.get(&(bits, hash.as_str())) {
                let key = EvalKey { genome: genome.id, scenario: scenario as u32 };
                let metrics = &source.metrics;
                reused.done.insert(key, *metrics);
                if source.verified {
                    reused.confirmed.push(key);
                    reused.verified.push(key);
                } else if let Some(confirmer) = source.confirmer {
                    reused.confirmed.push(key);
                    reused.confirmers.push((key, confirmer.to_owned()));
                }
                if let Some(origin) = source.origin {
                    reused.origins.push((key, origin.to_owned()));
                }
                // A copy on an extra scenario is written only if its genome is raced (`RunState::set_raced`).
                if scenario >= k {
                    continue;
                }
                reused.rows.push(EvaluationRow {
                    genome_id: genome.id,
                    scenario_index: key.scenario,
                    scenario_hash: hash.clone(),
                    metrics: *metrics,
                    worker_id: REUSED.to_owned(),
                    attempt: 0,
                });
            }
        }
    }
    reused
}
