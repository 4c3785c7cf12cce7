//! Completing a generation: its summary, the next generation (a pure function of the run's configuration
//! and the finished generation, [`crate::ga`]), and the reuse of known results for genomes identical to
//! one of their parents.

use std::collections::HashMap;

use evoadapt_sim::Metrics;

use crate::error::Result;
use crate::ga::{self, Offspring, Parent};
use crate::model::{EvalKey, GenerationSummary, GenomeId, REUSED, RunId};
use crate::scheduler::state::{RunState, ScenarioSlot, State, generation_scenarios};
use crate::scheduler::{Scheduler, verify};
use crate::store::{EvaluationRow, GenerationRows, NewGenome, WriteOp};

/// A generation's rows, with each genome's id derived from (run, generation, index): the one place that
/// numbers genomes.
pub(super) fn generation_rows(
    run_id: RunId,
    generation: u32,
    offspring: &[Offspring],
    scenarios: Vec<(String, String)>,
) -> GenerationRows {
    GenerationRows {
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
    /// If the run's current generation is fully evaluated, completes it and starts the next, queuing the
    /// writes (after the evaluations already queued).
    pub(super) fn advance_if_complete(&self, state: &mut State, run_id: RunId) -> Result<()> {
        // A generation made only of copies of the previous one is complete as soon as it exists.
        while self.advance_once(state, run_id)? {}
        Ok(())
    }

    /// Completes the run's generation if it is fully evaluated; returns whether it did and the next
    /// generation is complete already.
    fn advance_once(&self, state: &mut State, run_id: RunId) -> Result<bool> {
        let Some(run) = state.runs.get(&run_id) else {
            return Ok(false);
        };
        if !run.is_complete() || run.status.is_final() {
            return Ok(false);
        }
        // Nothing of the generation decides anything before the results that matter are confirmed; a
        // correction or a discard means looking at the generation again.
        if let verify::Checked::Changed = self.check_generation(state, run_id)? {
            return Ok(true);
        }
        let Some(run) = state.runs.get(&run_id) else {
            return Ok(false);
        };
        let parents: Vec<Parent> = run
            .genomes
            .iter()
            .map(|(id, genome)| Parent { id: *id, genome: *genome, fitness: run.fitness(*id) })
            .collect();
        let fitness: Vec<(GenomeId, f64)> = parents.iter().map(|p| (p.id, p.fitness)).collect();
        let summary = GenerationSummary::of(run.generation, &fitness);
        let next = run.generation + 1;
        let finished = next >= run.config.ga.generations;
        let mut ops = vec![WriteOp::CompleteGeneration {
            run_id,
            fitness,
            summary,
            expected_evaluations: run.task_count() as i64,
            finished,
        }];
        let mut advanced = false;
        if finished {
            state.runs.remove(&run_id);
            tracing::info!(run = %run_id, best = summary.best_fitness, "run finished");
        } else {
            let offspring = ga::next_generation(&run.config.ga, run.config.seed, next, &parents);
            let scenarios = generation_scenarios(&run.config, next)?;
            let rows = generation_rows(run_id, next, &offspring, scenario_rows(&scenarios));
            let Reused { done, rows: reused, confirmed } = reuse_known(run, &rows);
            let mut next_run =
                RunState::new(run.campaign_id, run.config.clone(), run.status, next, members(&rows), scenarios, done);
            next_run.producers = reused.iter().map(|row| (row.key(), REUSED.to_owned())).collect();
            next_run.confirmed = confirmed.iter().copied().collect();
            let confirmed: Vec<_> = confirmed.iter().map(|k| (k.genome, k.scenario)).collect();
            ops.push(WriteOp::InsertGeneration(rows));
            if !reused.is_empty() {
                ops.push(WriteOp::InsertEvaluations(reused));
            }
            if !confirmed.is_empty() {
                ops.push(WriteOp::ConfirmEvaluations(confirmed));
            }
            advanced = next_run.is_complete();
            self.install(state, run_id, next_run);
        }
        self.writer.queue(ops);
        Ok(advanced)
    }
}

/// What the next generation takes over from the finished one: the known results, their rows, and those of
/// them whose source result was confirmed (a copy of a confirmed result is confirmed; the others are checked
/// if they come to matter).
struct Reused {
    done: HashMap<EvalKey, Metrics>,
    rows: Vec<EvaluationRow>,
    confirmed: Vec<EvalKey>,
}

/// Results of the next generation that are already known. Evaluation is a pure function of (genes,
/// scenario): a genome of the next generation identical to one of the finished generation (elites,
/// unvaried copies — about half of each generation at the paper's rates) on a scenario of the same content
/// gets the stored metrics instead of a second simulation.
fn reuse_known(finished: &RunState, next: &GenerationRows) -> Reused {
    // Identical genomes of the finished generation have identical results; the copy is confirmed if any
    // of them was.
    let mut known: HashMap<([u64; 9], &str), (Metrics, bool)> = HashMap::new();
    for key in finished.keys() {
        let (Some(genome), Some(metrics)) = (finished.genome(key.genome), finished.done.get(&key)) else { continue };
        let hash = finished.scenarios[key.scenario as usize].hash.as_str();
        let entry = known.entry((genome.to_array().map(f64::to_bits), hash)).or_insert((*metrics, false));
        entry.1 |= finished.confirmed.contains(&key);
    }
    let mut reused = Reused { done: HashMap::new(), rows: Vec::new(), confirmed: Vec::new() };
    for genome in &next.genomes {
        let bits = genome.genome.to_array().map(f64::to_bits);
        for (scenario, (hash, _)) in next.scenarios.iter().enumerate() {
            if let Some((metrics, confirmed)) = known.get(&(bits, hash.as_str())) {
                let key = EvalKey { genome: genome.id, scenario: scenario as u32 };
                reused.done.insert(key, *metrics);
                if *confirmed {
                    reused.confirmed.push(key);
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
