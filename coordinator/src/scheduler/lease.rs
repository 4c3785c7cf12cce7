//! Handing out work: leases sized by fair share, heartbeats, releases, and the reaper that re-queues the
//! work of leases whose worker went silent.

use std::collections::HashMap;
use std::time::{Duration, Instant};

use crate::error::Result;
use crate::model::{EvalKey, RunId, RunStatus};
use crate::scheduler::state::{Lease, State};
use crate::scheduler::{Grant, LeasedTask, Scheduler};

impl Scheduler {
    /// Leases up to `max_tasks` evaluations, waiting up to `wait` for work.
    pub async fn lease(&self, worker_id: &str, max_tasks: u32, wait: Duration) -> Result<Option<Grant>> {
        let deadline = Instant::now() + wait.min(self.config.max_wait);
        loop {
            let notified = self.work_available.notified();
            tokio::pin!(notified);
            notified.as_mut().enable();
            if let Some(grant) = self.try_lease(worker_id, max_tasks)? {
                return Ok(Some(grant));
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(None);
            }
            // A stopping coordinator answers long polls at once, so that its shutdown does not wait.
            tokio::select! {
                _ = tokio::time::timeout(deadline - now, notified) => {}
                () = self.stopper.stopped() => return Ok(None),
            }
        }
    }

    /// The most tasks this worker should take now: its share, by threads, of the pending work among the
    /// workers seen within a lease timeout. Without the cap the first worker to ask would take a whole
    /// generation and leave the others idle until the next one.
    fn fair_share(&self, state: &State, worker_id: &str, pending: usize) -> usize {
        let now = Instant::now();
        let active: u64 = state
            .workers
            .values()
            .filter(|w| w.last_seen.is_some_and(|t| now.duration_since(t) <= self.config.lease_timeout))
            .map(|w| u64::from(w.threads.max(1)))
            .sum();
        let mine = state.workers.get(worker_id).map_or(1, |w| u64::from(w.threads.max(1)));
        ((pending as u64 * mine).div_ceil(active.max(mine)) as usize).max(1)
    }

    fn try_lease(&self, worker_id: &str, max_tasks: u32) -> Result<Option<Grant>> {
        let mut state = self.lock();
        state.check_worker(worker_id)?;
        let runnable: Vec<RunId> = state
            .runs
            .iter()
            .filter(|(_, r)| r.status == RunStatus::Running && r.pending_len() > 0)
            .map(|(id, _)| *id)
            .collect();
        if runnable.is_empty() {
            return Ok(None);
        }
        let pending: usize = runnable.iter().map(|id| state.runs[id].pending_len()).sum();
        let max =
            (max_tasks.clamp(1, self.config.max_lease_tasks) as usize).min(self.fair_share(&state, worker_id, pending));
        // Fair across runs over time: each lease starts with the run after the one the previous lease started
        // with, and drains runs in turn from there. Taking a whole run's share together (rather than one task
        // of every run) lets that run's generation complete, and its next one become leasable, while the
        // other runs are still being evaluated, so workers do not all wait at one barrier.
        let start = runnable.iter().position(|id| *id > state.cursor).unwrap_or(0);
        let mut picked: Vec<(RunId, EvalKey)> = Vec::new();
        for offset in 0..runnable.len() {
            let run_id = runnable[(start + offset) % runnable.len()];
            let Some(run) = state.runs.get_mut(&run_id) else { continue };
            while picked.len() < max {
                let Some(key) = run.pop_pending() else { break };
                *run.attempts.entry(key).or_insert(0) += 1;
                picked.push((run_id, key));
            }
            if picked.len() >= max {
                break;
            }
        }
        state.cursor = runnable[start];
        state.next_lease += 1;
        let lease_id = format!("l{:016x}-{}", self.epoch, state.next_lease);
        let mut tasks = Vec::with_capacity(picked.len());
        let mut scenarios = HashMap::new();
        for (run_id, key) in &picked {
            let run = &state.runs[run_id];
            // Pending keys always name a genome of the run's current generation.
            let Some(genome) = run.genome(key.genome) else { continue };
            let slot = &run.scenarios[key.scenario as usize];
            scenarios.entry(slot.hash.clone()).or_insert_with(|| slot.json.clone());
            tasks.push(LeasedTask { key: *key, scenario_hash: slot.hash.clone(), genome: *genome });
        }
        state.leases.insert(
            lease_id.clone(),
            Lease {
                worker_id: worker_id.to_owned(),
                tasks: picked,
                expires: Instant::now() + self.config.lease_timeout,
                expired: false,
            },
        );
        Ok(Some(Grant { lease_id, tasks, scenarios }))
    }

    /// Extends the worker's named leases; returns the ids that are unknown, expired or not its own.
    pub fn heartbeat(&self, worker_id: &str, lease_ids: &[String]) -> Result<Vec<String>> {
        let mut state = self.lock();
        state.check_worker(worker_id)?;
        let expires = Instant::now() + self.config.lease_timeout;
        let mut unknown = Vec::new();
        for id in lease_ids {
            let live = state.owned_lease(worker_id, id).is_ok_and(|lease| !lease.expired);
            match state.leases.get_mut(id) {
                Some(lease) if live => lease.expires = expires,
                _ => unknown.push(id.clone()),
            }
        }
        Ok(unknown)
    }

    /// Gives a lease back: its unfinished tasks are re-queued at once.
    pub fn release(&self, worker_id: &str, lease_id: &str) -> Result<()> {
        let mut state = self.lock();
        state.check_worker(worker_id)?;
        state.owned_lease(worker_id, lease_id)?;
        if let Some(lease) = state.leases.remove(lease_id)
            && !lease.expired
        {
            requeue(&mut state, &lease.tasks);
            self.work_available.notify_waiters();
        }
        Ok(())
    }

    /// Re-queues the tasks of expired leases; forgets leases long expired. Returns how many expired.
    pub fn reap(&self) -> usize {
        let mut state = self.lock();
        let now = Instant::now();
        let forget_after = self.config.lease_timeout * 20;
        let mut expired = Vec::new();
        state.leases.retain(|id, lease| {
            if !lease.expired && lease.expires <= now {
                expired.push(id.clone());
            }
            // Keep expired leases a while so a late result from their worker is still recognised.
            !(lease.expired && lease.expires + forget_after <= now)
        });
        for id in &expired {
            let tasks = match state.leases.get_mut(id) {
                Some(lease) => {
                    lease.expired = true;
                    std::mem::take(&mut lease.tasks)
                }
                None => continue,
            };
            requeue(&mut state, &tasks);
            // The tasks stay on the lease so that a late result is recognised as its own.
            if let Some(lease) = state.leases.get_mut(id) {
                lease.tasks = tasks;
            }
        }
        if !expired.is_empty() {
            tracing::info!(leases = expired.len(), "re-queued expired leases");
            self.work_available.notify_waiters();
        }
        expired.len()
    }
}

/// Puts leased tasks back at the front of their runs' queues, in their original order, so re-leased work
/// goes out first.
fn requeue(state: &mut State, tasks: &[(RunId, EvalKey)]) {
    for (run_id, key) in tasks.iter().rev() {
        if let Some(run) = state.runs.get_mut(run_id) {
            run.requeue_front(*key);
        }
    }
}
