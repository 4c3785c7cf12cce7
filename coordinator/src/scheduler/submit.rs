//! Taking results: every result is checked against its lease and its scenario before anything is stored;
//! a result for an evaluation that already has one is compared bit for bit, never stored twice.

use std::sync::Arc;
use std::time::Instant;

use evoadapt_sim::{Metrics, StopReason};

use crate::error::{CoordinatorError, Result};
use crate::model::RunId;
use crate::scheduler::state::{ScenarioSlot, State};
use crate::scheduler::{Scheduler, SubmitOutcome, Submitted, WorkerSession};
use crate::store::{EvaluationRow, WriteOp, WriterHandle};

impl Scheduler {
    /// Validates and stores results; acknowledges after they are committed.
    pub async fn submit(
        self: &Arc<Self>,
        caller: &WorkerSession,
        lease_id: &str,
        results: &[Submitted],
    ) -> Result<SubmitOutcome> {
        let worker_id = caller.worker_id.as_str();
        let (mut outcome, commit, touched, stale, completion) = {
            let mut state = self.lock();
            state.check_worker(caller)?;
            let lease = state.owned_lease(worker_id, lease_id)?;
            // Validate everything before changing anything: a bad result rejects the whole request.
            let leased = lease.checked_tasks(lease_id, results.iter().map(|r| r.key), "", " in one submission")?;
            let granted = lease.granted;
            for r in results {
                let run_id = leased[&r.key];
                if let Some(run) = state.runs.get(&run_id)
                    && run.generation == r.key.genome.generation()
                {
                    validate_metrics(&r.metrics, &run.scenarios[r.key.scenario as usize])?;
                }
            }
            let mut outcome = SubmitOutcome::default();
            let mut stale = Vec::new();
            let mut rows = Vec::new();
            let mut ops = Vec::new();
            let mut touched = Vec::new();
            let mut confirmed = Vec::new();
            let mut credited = Vec::new();
            for r in results {
                let run_id = leased[&r.key];
                // A run that has moved on (its generation completed) or ended keeps its results only in the
                // database: those are compared after the lock is released; so are results on extra scenarios
                // of a genome that left the race meanwhile.
                let Some(run) = state
                    .runs
                    .get_mut(&run_id)
                    .filter(|run| run.generation == r.key.genome.generation() && run.contains(r.key))
                else {
                    stale.push(*r);
                    continue;
                };
                // An answer to a request for confirmation, from a worker other than the producer.
                let confirming = run.confirming.get(&r.key).filter(|c| c.producer != worker_id);
                let producer = confirming.map(|c| c.producer.clone());
                let confirming = confirming.is_some();
                match run.done.get(&r.key) {
                    Some(stored) if stored.bit_eq(&r.metrics) => {
                        outcome.duplicates += 1;
                        if confirming {
                            run.confirming.remove(&r.key);
                            run.confirmed.insert(r.key);
                            run.confirmers.insert(r.key, worker_id.to_owned());
                            confirmed.push((r.key.genome, r.key.scenario));
                            credited.extend(producer);
                            touched.push(run_id);
                        }
                    }
                    Some(stored) => {
                        outcome.mismatches += 1;
                        ops.push(mismatch(worker_id, r, stored));
                        if confirming {
                            run.confirming.remove(&r.key);
                            run.disputed.insert(r.key, (worker_id.to_owned(), r.metrics));
                            touched.push(run_id);
                        }
                    }
                    None => {
                        run.done.insert(r.key, r.metrics);
                        run.producers.insert(r.key, worker_id.to_owned());
                        rows.push(EvaluationRow {
                            genome_id: r.key.genome,
                            scenario_index: r.key.scenario,
                            scenario_hash: run.scenarios[r.key.scenario as usize].hash.clone(),
                            metrics: r.metrics,
                            worker_id: worker_id.to_owned(),
                            attempt: run.attempts.get(&r.key).copied().unwrap_or(1),
                        });
                        outcome.accepted += 1;
                        touched.push(run_id);
                    }
                }
            }
            if !rows.is_empty() {
                ops.insert(0, WriteOp::InsertEvaluations(rows));
            }
            if !confirmed.is_empty() {
                self.cross_checked.fetch_add(confirmed.len() as u64, std::sync::atomic::Ordering::Relaxed);
                ops.push(WriteOp::ConfirmEvaluations { keys: confirmed, by_coordinator: false });
            }
            super::advance::credit(&mut state, credited);
            record_delivery(&mut state, worker_id, lease_id, granted, u64::from(outcome.accepted));
            let commit = if ops.is_empty() { None } else { Some(self.writer.send(ops)) };
            touched.sort_unstable();
            touched.dedup();
            // Started here, under the lock, on a blocking thread: it runs to its end even if this request
            // is dropped (its worker gone) before it is acknowledged, and its writes queue after these
            // results.
            let complete: Vec<RunId> =
                touched.iter().copied().filter(|id| state.runs.get(id).is_some_and(|r| r.is_complete())).collect();
            let completion = (!complete.is_empty()).then(|| self.spawn_completions(complete));
            (outcome, commit, touched, stale, completion)
        };
        if let Some(commit) = commit {
            WriterHandle::committed(commit).await?;
        }
        if let Some(completion) = completion {
            completion.await.map_err(|e| CoordinatorError::Server(format!("completing a generation failed: {e}")))?;
        }
        if !stale.is_empty() {
            self.compare_with_stored(worker_id, &stale, &mut outcome).await?;
        }
        if !touched.is_empty() {
            self.bump_progress();
        }
        Ok(outcome)
    }

    /// Compares late results of completed generations with what the database holds. Results of cancelled
    /// runs, which were never stored, are ignored.
    async fn compare_with_stored(
        &self,
        worker_id: &str,
        late: &[Submitted],
        outcome: &mut SubmitOutcome,
    ) -> Result<()> {
        // Everything queued so far (the generation's own results among it) must be readable first.
        self.writer.flush().await?;
        let mut mismatches = Vec::new();
        for r in late {
            match self.store.evaluation_metrics(r.key).await? {
                Some(stored) if stored.bit_eq(&r.metrics) => outcome.duplicates += 1,
                Some(stored) => {
                    outcome.mismatches += 1;
                    mismatches.push(mismatch(worker_id, r, &stored));
                }
                None => {}
            }
        }
        if !mismatches.is_empty() {
            WriterHandle::committed(self.writer.send(mismatches)).await?;
        }
        Ok(())
    }
}

/// Marks the lease delivered, feeds how long it took into the straggler estimate, counts the worker's
/// `accepted` new results and clears its strikes when it brought any.
fn record_delivery(state: &mut State, worker_id: &str, lease_id: &str, granted: Instant, accepted: u64) {
    if let Some(lease) = state.leases.get_mut(lease_id)
        && lease.delivered_at.is_none()
    {
        lease.delivered_at = Some(Instant::now());
        let seconds = granted.elapsed().as_secs_f64();
        state.lease_seconds = Some(state.lease_seconds.map_or(seconds, |s| 0.8 * s + 0.2 * seconds));
        state.close(lease_id, granted);
    }
    if accepted > 0
        && let Some(worker) = state.workers.get_mut(worker_id)
    {
        worker.strikes = 0;
        worker.proven = true;
        worker.accepted += accepted;
    }
}

/// Logs a duplicate that differs from the stored result and returns the write that records it.
fn mismatch(worker_id: &str, result: &Submitted, stored: &Metrics) -> WriteOp {
    tracing::warn!(genome = %result.key.genome, k = result.key.scenario, worker = worker_id, "duplicate result differs");
    WriteOp::RecordMismatch {
        genome_id: result.key.genome,
        scenario_index: result.key.scenario,
        worker_id: worker_id.to_owned(),
        message: format!("stored {stored:?}, received {:?}", result.metrics),
    }
}

/// Checks a result is physically possible for its scenario before it is stored.
pub fn validate_metrics(m: &Metrics, slot: &ScenarioSlot) -> Result<()> {
    let bad = |reason: String| Err(CoordinatorError::InvalidArgument(format!("invalid metrics: {reason}")));
    for (name, value) in evoadapt_sim::METRIC_NAMES.into_iter().zip(m.numbers()) {
        if !value.is_finite() || value < 0.0 {
            return bad(format!("{name} must be a finite number >= 0, got {value}"));
        }
    }
    let scenario = &slot.scenario;
    let length = slot.path_length;
    if m.distance_m > length + 1e-9 {
        return bad(format!("distance_m {} exceeds the path length {length}", m.distance_m));
    }
    if m.mean_cross_track_m > m.max_cross_track_m {
        return bad(format!(
            "mean_cross_track_m {} exceeds max_cross_track_m {}",
            m.mean_cross_track_m, m.max_cross_track_m
        ));
    }
    let step = 1.0 / f64::from(scenario.rates.physics_hz);
    if m.sim_time_s <= 0.0 || m.sim_time_s > scenario.horizon_s + step {
        return bad(format!("sim_time_s {} lies outside (0, {}]", m.sim_time_s, scenario.horizon_s));
    }
    if m.still_s > m.sim_time_s {
        return bad(format!("still_s {} exceeds sim_time_s {}", m.still_s, m.sim_time_s));
    }
    let expected = evoadapt_sim::fitness(m.distance_m, m.mean_cross_track_m);
    if expected.to_bits() != m.fitness.to_bits() {
        return bad(format!(
            "fitness {} is inconsistent with distance and mean error (Equation 5 gives {expected})",
            m.fitness
        ));
    }
    match m.stop {
        StopReason::Aborted if m.max_cross_track_m <= scenario.abort_cross_track_m => {
            bad(format!("stop is aborted but max_cross_track_m {} is within the threshold", m.max_cross_track_m))
        }
        StopReason::PathEnd if m.distance_m < length - scenario.end_tolerance_m - 1e-9 => {
            bad(format!("stop is path_end but distance_m {} is short of the end", m.distance_m))
        }
        _ => Ok(()),
    }
}
