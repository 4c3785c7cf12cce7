//! Handing out work: leases sized by fair share, heartbeats, releases, and the reaper that re-queues the
//! work of leases whose worker went silent.

use std::collections::HashMap;
use std::time::{Duration, Instant};

use crate::error::{CoordinatorError, Result};
use crate::limits::{MAX_FAILURE_REASON, MAX_REGISTERED_WORKERS, MAX_UNPROVEN_SESSIONS_PER_CLIENT, UNPROVEN_IDLE};
use crate::model::{EvalKey, RunId, RunStatus};
use crate::scheduler::state::{Lease, MAX_STRIKES, State, TaskFailures, WorkerSeen};
use crate::scheduler::{Grant, LeaseSize, LeasedTask, Scheduler, WORKER_IDLE_TIMEOUTS, WorkerSession};
use crate::store::{WriteOp, WriterHandle};
use evoadapt_proto::auth::random_hex;

impl Scheduler {
    /// Leases up to `size.most` evaluations, waiting up to `wait` for work.
    pub async fn lease(&self, caller: &WorkerSession, size: LeaseSize, wait: Duration) -> Result<Option<Grant>> {
        let worker_id = caller.worker_id.as_str();
        let deadline = Instant::now() + wait.min(self.config.max_wait);
        let _waiting = Waiting::new(self, worker_id);
        // When this call first yielded to a worker behind: it yields for at most YIELD_LIMIT, so that a
        // worker behind that cannot take the work (benched, or the tasks failed on it) holds nobody up.
        let mut yielded: Option<Instant> = None;
        loop {
            let notified = self.work_available.notified();
            tokio::pin!(notified);
            notified.as_mut().enable();
            let drained = self.writer.drained();
            tokio::pin!(drained);
            drained.as_mut().enable();
            let may_yield = yielded.is_none_or(|at| at.elapsed() < YIELD_LIMIT);
            match self.try_lease(caller, size, may_yield)? {
                Leased::Granted(grant) => return Ok(Some(grant)),
                Leased::Yielded => {
                    yielded.get_or_insert_with(Instant::now);
                }
                Leased::Nothing => {}
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(None);
            }
            // New work is announced, and so is the end of a backlog of writes; a lease turning into a
            // straggler is not, so wake for that too, and for the end of a yield.
            let wake = self.next_straggler(worker_id).map_or(deadline, |at| at.clamp(now, deadline));
            let wake = yielded.map_or(wake, |at| wake.min((at + YIELD_LIMIT).max(now)));
            // A stopping coordinator answers long polls at once, so that its shutdown does not wait.
            tokio::select! {
                _ = tokio::time::timeout(wake - now, notified) => {}
                () = drained => {}
                () = self.stopper.stopped() => return Ok(None),
            }
        }
    }

    /// The most tasks this worker should take now: its share, by threads, of the pending work among the
    /// workers seen within a lease timeout. Without the cap the first worker to ask would take a whole
    /// generation and leave the others idle until the next one. Declared threads count once a worker
    /// has delivered (see [`WorkerSeen::share_weight`]).
    ///
    /// A worker that has not delivered more than its share so far (by threads, give or take one lease)
    /// gets at least `worth` — the tasks worth a round trip to it, [`LeaseSize::worth`] — so that cheap
    /// evaluations are not cut into leases that cost more in calls than in work. Those ahead get only the
    /// share, so the others catch up: which workers get the big leases follows who is behind, not who
    /// asks first.
    ///
    /// The caller yields (`None`: it waits, for at most [`YIELD_LIMIT`]) while a worker more than one lease
    /// (per thread) behind it waits in a long poll: when there is less work than workers want — a
    /// generation is a barrier, so under many workers there usually is — the work goes to those furthest
    /// behind, instead of to whoever the wake-up happens to reach first, which over thirty seconds left
    /// some of a thousand sessions with nothing at all.
    fn fair_share(
        &self,
        state: &State,
        worker_id: &str,
        pending: usize,
        worth: usize,
        may_yield: bool,
    ) -> Option<usize> {
        let now = Instant::now();
        let (mut active, mut accepted) = (0u64, 0u64);
        // Sessions that only register and heartbeat get no share for long: a worker counts once it has
        // delivered, while it holds a lease, and for one lease timeout after registering (its chance to
        // ask); the caller counts itself below.
        let timeout = self.config.lease_timeout;
        let holding = lease_holders(state);
        for (_, worker) in state.workers.iter().filter(|(id, w)| {
            *id != worker_id
                && !w.left
                && w.secret.is_some()
                && (w.proven || holding.contains(id.as_str()) || now.duration_since(w.since) <= timeout)
                && w.last_seen.is_some_and(|t| now.duration_since(t) <= timeout)
        }) {
            active += worker.share_weight();
            accepted += worker.accepted;
        }
        let me = state.workers.get(worker_id);
        let mine = me.map_or(1, WorkerSeen::share_weight);
        accepted += me.map_or(0, |w| w.accepted);
        let active = active + mine;
        let share = ((pending as u64 * mine).div_ceil(active) as usize).max(1);
        // Mine per thread at most the mean per thread plus one lease of `worth`: cross-multiplied.
        let behind = me.is_none_or(|w| {
            u128::from(w.accepted) * u128::from(active)
                <= u128::from(accepted) * u128::from(mine) + worth as u128 * u128::from(active)
        });
        let size = if behind { share.max(worth) } else { share };
        // Per thread, more than one lease of `worth` behind the caller: cross-multiplied.
        let (my_accepted, my_weight) = me.map_or((0, 1), |w| (w.accepted, w.share_weight()));
        let further_behind = |w: &WorkerSeen| {
            u128::from(w.accepted) * u128::from(my_weight) + worth as u128 * u128::from(w.share_weight())
                < u128::from(my_accepted) * u128::from(w.share_weight())
        };
        let someone_further_behind_waits = may_yield
            && state.waiting.keys().any(|id| {
                id != worker_id
                    && state.workers.get(id).is_some_and(|w| {
                        !w.left && w.benched_until.is_none_or(|until| now >= until) && further_behind(w)
                    })
            });
        (!someone_further_behind_waits).then_some(size)
    }

    fn try_lease(&self, caller: &WorkerSession, size: LeaseSize, may_yield: bool) -> Result<Leased> {
        let mut state = self.lock();
        state.check_worker(caller)?;
        let worker_id = caller.worker_id.as_str();
        let now = Instant::now();
        // A worker whose leases keep ending without its results gets smaller leases, then none for a while.
        let strikes = match state.workers.get_mut(worker_id) {
            Some(worker) if worker.benched_until.is_some_and(|until| now < until) => return Ok(Leased::Nothing),
            Some(worker) => {
                worker.benched_until = None;
                worker.strikes
            }
            None => 0,
        };
        let runnable: Vec<RunId> = state
            .runs
            .iter()
            .filter(|(_, r)| r.status == RunStatus::Running && r.pending_len() > 0)
            .map(|(id, _)| *id)
            .collect();
        let wanted = size.most.clamp(1, self.config.max_lease_tasks) as usize;
        // Confirmations first: a complete generation waits for them.
        let confirmations = pick_confirmations(&mut state, worker_id, wanted);
        let picked = if !confirmations.is_empty() {
            confirmations
        } else if runnable.is_empty() {
            self.pick_backups(&mut state, worker_id, (wanted >> strikes.min(16)).max(1), now)
        } else if self.writer.is_backlogged() {
            // New results would only queue behind the ones the disk has not taken yet.
            Vec::new()
        } else {
            let pending: usize = runnable.iter().map(|id| state.runs[id].pending_len()).sum();
            let worth = (size.worth as usize).min(wanted);
            match self.fair_share(&state, worker_id, pending, worth, may_yield) {
                Some(share) => {
                    pick_pending(&mut state, &runnable, worker_id, (wanted.min(share) >> strikes.min(16)).max(1))
                }
                None => return Ok(Leased::Yielded),
            }
        };
        if picked.is_empty() {
            return Ok(Leased::Nothing);
        }
        // Unguessable, so that knowing another worker's lease ids grants nothing either.
        let lease_id = format!(
            "l{}",
            random_hex(16).map_err(|e| CoordinatorError::Server(format!("the OS random source failed: {e}")))?
        );
        let mut tasks = Vec::with_capacity(picked.len());
        let mut scenarios = HashMap::new();
        for (run_id, key) in &picked {
            let run = &state.runs[run_id];
            // Picked keys always name a genome of the run's current generation.
            let Some(genome) = run.genome(key.genome) else { continue };
            let slot = &run.scenarios[key.scenario as usize];
            scenarios.entry(slot.hash.clone()).or_insert_with(|| slot.json.clone());
            tasks.push(LeasedTask { key: *key, scenario_hash: slot.hash.clone(), genome: *genome });
        }
        state.grant(
            lease_id.clone(),
            Lease {
                worker_id: worker_id.to_owned(),
                tasks: picked,
                granted: now,
                expires: now + self.config.lease_timeout,
                expired: false,
                delivered_at: None,
            },
        );
        Ok(Leased::Granted(Grant { lease_id, tasks, scenarios }))
    }

    /// Backup copies, for an idle worker, of evaluations that other workers' leases have held for much
    /// longer than leases take: a generation never waits on one slow or stalled worker while others idle.
    /// Results are deterministic, so whichever copy arrives second is compared as a duplicate. Each
    /// evaluation gets at most one backup.
    fn pick_backups(&self, state: &mut State, worker_id: &str, max: usize, now: Instant) -> Vec<(RunId, EvalKey)> {
        let after = straggling_after(state);
        let mut candidates: Vec<(Instant, RunId, EvalKey)> = backup_candidates(state, worker_id)
            .take_while(|(granted, ..)| now.duration_since(*granted) > after)
            .collect();
        // Oldest leases first, then in key order, so the choice depends on nothing but the state.
        candidates.sort_unstable_by(|a, b| a.0.cmp(&b.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
        candidates.truncate(max);
        let mut picked = Vec::with_capacity(candidates.len());
        for (_, run_id, key) in candidates {
            if let Some(run) = state.runs.get_mut(&run_id)
                && run.backed_up.insert(key)
            {
                *run.attempts.entry(key).or_insert(0) += 1;
                picked.push((run_id, key));
            }
        }
        if !picked.is_empty() {
            tracing::info!(worker = worker_id, tasks = picked.len(), "backup copies of straggling leases");
        }
        picked
    }

    /// Extends the worker's named leases; returns the ids that are unknown, expired or not its own.
    pub fn heartbeat(&self, caller: &WorkerSession, lease_ids: &[String]) -> Result<Vec<String>> {
        let mut state = self.lock();
        state.check_worker(caller)?;
        let worker_id = caller.worker_id.as_str();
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

    /// Gives a lease back: its tasks without a result are re-queued at once. `failures` names tasks the
    /// worker could not evaluate: each is recorded, never leased to that worker again, and fails its run
    /// once it has failed on the campaign's `max_task_failures` different workers (or, see
    /// [`Scheduler::reap`], when no live worker has been left to try it for a lease timeout). Returns
    /// after the failures are committed.
    pub async fn release(&self, caller: &WorkerSession, lease_id: &str, failures: &[TaskFailure]) -> Result<()> {
        let worker_id = caller.worker_id.as_str();
        let (commit, failed_runs) = {
            let mut state = self.lock();
            state.check_worker(caller)?;
            // Validate everything before changing anything.
            let leased = state.owned_lease(worker_id, lease_id)?.checked_tasks(
                lease_id,
                failures.iter().map(|f| f.key),
                "failures: ",
                "",
            )?;
            let mut ops = Vec::new();
            let mut failed_runs = Vec::new();
            for failure in failures {
                let run_id = leased[&failure.key];
                // A confirmation this worker cannot give goes to another worker, or to the coordinator.
                if let Some(confirmation) =
                    state.runs.get_mut(&run_id).and_then(|run| run.confirming.get_mut(&failure.key))
                {
                    confirmation.refused_by.push(worker_id.to_owned());
                    continue;
                }
                let reason = bounded_reason(&failure.reason);
                tracing::warn!(worker = worker_id, genome = %failure.key.genome, scenario = failure.key.scenario, ?reason, "a worker could not evaluate a task");
                ops.push(WriteOp::RecordTaskFailure {
                    key: failure.key,
                    worker_id: worker_id.to_owned(),
                    reason: reason.clone(),
                });
                if let Some(run_failure) = count_failure(&mut state, run_id, failure.key, worker_id, reason) {
                    ops.push(fail_run(&mut state, run_id, run_failure));
                    failed_runs.push(run_id);
                }
            }
            if let Some(lease) = state.leases.remove(lease_id)
                && !lease.expired
            {
                state.close(lease_id, lease.granted);
                requeue(&mut state, &lease.tasks);
                self.work_available.notify_waiters();
            }
            ((!ops.is_empty()).then(|| self.writer.send(ops)), failed_runs)
        };
        if let Some(commit) = commit {
            WriterHandle::committed(commit).await?;
        }
        if !failed_runs.is_empty() {
            self.bump_progress();
        }
        Ok(())
    }

    /// Ends a worker's session: its open leases are given back (their tasks re-queued at once), its long
    /// poll is woken to find the session gone, and later calls with its id are refused until it registers
    /// again. Its record stays (quarantine and audit can still name it) until it is forgotten as idle.
    pub fn leave(&self, caller: &WorkerSession) -> Result<()> {
        let mut state = self.lock();
        state.check_session(caller)?;
        let worker_id = caller.worker_id.as_str();
        let held: Vec<String> =
            state.open().filter(|(_, l)| l.worker_id == worker_id).map(|(id, _)| id.to_owned()).collect();
        for lease_id in &held {
            if let Some(lease) = state.leases.remove(lease_id) {
                state.close(lease_id, lease.granted);
                requeue(&mut state, &lease.tasks);
            }
        }
        if let Some(worker) = state.workers.get_mut(worker_id) {
            worker.left = true;
        }
        // Wakes this worker's own long poll too, which then finds its session ended.
        self.work_available.notify_waiters();
        tracing::debug!(worker = worker_id, leases = held.len(), "worker left");
        Ok(())
    }

    /// Fails runs with an evaluation that every live worker has failed, when none has come that could try
    /// it for a lease timeout since: with one worker (`evolve`) a run fails soon, not never; with many,
    /// a worker that joins in time still gets its chance.
    fn fail_stranded_runs(&self, state: &mut State, now: Instant) {
        let timeout = self.config.lease_timeout;
        let live: Vec<&str> =
            state.workers.iter().filter(|(_, w)| w.is_live(now, timeout)).map(|(id, _)| id.as_str()).collect();
        let stranded: Vec<(RunId, String)> = state
            .runs
            .iter()
            .filter(|(_, run)| run.status == RunStatus::Running)
            .filter_map(|(run_id, run)| {
                let (key, failures) =
                    run.failed.iter().filter(|(key, _)| !run.done.contains_key(key)).find(|(_, f)| {
                        now.duration_since(f.last) >= timeout && live.iter().all(|w| f.workers.iter().any(|f| f == w))
                    })?;
                Some((
                    *run_id,
                    format!(
                        "genome {} scenario {} failed on every worker there is ({} of them; no other came within the \
                         lease timeout, max_task_failures = {}); the last said: {}",
                        key.genome,
                        key.scenario,
                        failures.workers.len(),
                        run.config.max_task_failures,
                        failures.reason
                    ),
                ))
            })
            .collect();
        if stranded.is_empty() {
            return;
        }
        let ops = stranded.into_iter().map(|(run_id, reason)| fail_run(state, run_id, reason)).collect();
        self.writer.queue(ops);
        self.bump_progress();
    }

    /// Ends leases whose worker went silent (no heartbeat within the lease timeout), that outlived the
    /// maximum lease age, or whose every evaluation another worker delivered first; re-queues what they
    /// held, strikes their workers, and forgets leases long ended. Returns how many ended.
    pub fn reap(&self) -> usize {
        let mut state = self.lock();
        debug_assert_eq!(
            state.open_leases.len(),
            state.leases.values().filter(|l| l.is_open()).count(),
            "the index of open leases names exactly the open leases"
        );
        let now = Instant::now();
        let forget_after = self.config.lease_timeout * 20;
        let max_age = self.config.max_lease_age;
        let runs = &state.runs;
        let superseded = |lease: &Lease| {
            lease.tasks.iter().all(|(run, key)| {
                runs.get(run).is_none_or(|r| {
                    r.generation != key.genome.generation()
                        || (r.done.contains_key(key) && !r.confirming.contains_key(key))
                })
            })
        };
        let ended: Vec<(String, String)> = state
            .open()
            .filter(|(_, l)| l.expires <= now || now.duration_since(l.granted) >= max_age || superseded(l))
            .map(|(id, l)| (id.to_owned(), l.worker_id.clone()))
            .collect();
        // Keep ended leases a while so that a late result from their worker is still recognised as its own:
        // an expired one long (its worker may come back from a partition with its results), a delivered
        // one for one lease timeout, which covers a worker resending a submission whose answer it lost.
        // Delivered leases are most leases — thousands a second under many workers — and holding each
        // for 20 lease timeouts made the coordinator's memory grow for ten minutes at full rate.
        let delivered_grace = self.config.lease_timeout;
        state.leases.retain(|_, lease| match lease.delivered_at {
            Some(at) => at + delivered_grace > now,
            None => !(lease.expired && lease.expires + forget_after <= now),
        });
        for (id, worker_id) in &ended {
            let (tasks, granted) = match state.leases.get_mut(id) {
                Some(lease) => {
                    lease.expired = true;
                    (lease.tasks.clone(), lease.granted)
                }
                None => continue,
            };
            state.close(id, granted);
            requeue(&mut state, &tasks);
            let bench = self.config.lease_timeout * 2;
            if let Some(worker) = state.workers.get_mut(worker_id) {
                worker.strikes += 1;
                if worker.strikes >= MAX_STRIKES {
                    worker.benched_until = Some(now + bench);
                    tracing::warn!(worker = %worker_id, strikes = worker.strikes, ?bench, "worker's leases keep ending without its results; no leases for a while");
                }
            }
        }
        if !ended.is_empty() {
            tracing::info!(leases = ended.len(), "leases ended without their results; work re-queued");
            self.work_available.notify_waiters();
        }
        self.fail_stranded_runs(&mut state, now);
        self.forget_idle_workers(&mut state, now);
        ended.len()
    }
}

/// A task a worker could not evaluate.
#[derive(Debug, Clone, PartialEq)]
pub struct TaskFailure {
    /// The evaluation.
    pub key: EvalKey,
    /// Why, as the worker says.
    pub reason: String,
}

/// Records that `key` failed on `worker_id`; returns why its run fails, if it now does.
fn count_failure(state: &mut State, run_id: RunId, key: EvalKey, worker_id: &str, reason: String) -> Option<String> {
    let run = state.runs.get_mut(&run_id).filter(|run| run.contains(key) && !run.done.contains_key(&key))?;
    let failures = run.failed.entry(key).or_insert_with(|| TaskFailures {
        workers: Vec::new(),
        last: Instant::now(),
        reason: String::new(),
    });
    if !failures.workers.iter().any(|w| w == worker_id) {
        failures.workers.push(worker_id.to_owned());
    }
    failures.last = Instant::now();
    failures.reason = reason;
    let limit = run.config.max_task_failures as usize;
    (failures.workers.len() >= limit).then(|| {
        format!(
            "genome {} scenario {} failed on {} different workers (max_task_failures = {limit}); the last said: {}",
            key.genome,
            key.scenario,
            failures.workers.len(),
            failures.reason
        )
    })
}

/// Ends a run as failed: it leaves the scheduler (its leases' late results are ignored) and the returned
/// write stores the status with the reason.
pub(super) fn fail_run(state: &mut State, run_id: RunId, reason: String) -> WriteOp {
    tracing::error!(run = %run_id, ?reason, "run failed");
    state.runs.remove(&run_id);
    WriteOp::FailRun { run_id, reason }
}

/// A worker's reason, cut to [`MAX_FAILURE_REASON`] bytes at a character boundary.
fn bounded_reason(reason: &str) -> String {
    if reason.trim().is_empty() {
        return "no reason given".into();
    }
    let mut end = reason.len().min(MAX_FAILURE_REASON);
    while !reason.is_char_boundary(end) {
        end -= 1;
    }
    reason[..end].to_owned()
}

/// A lease counts as straggling after this long at least…
pub(super) const STRAGGLER_MIN: Duration = Duration::from_millis(500);
/// …and after this many times the smoothed duration of recent leases.
const STRAGGLER_FACTOR: f64 = 3.0;

/// How old a lease must be to count as straggling (also how long a generation waits for confirmations).
pub(super) fn straggling_after(state: &State) -> Duration {
    STRAGGLER_MIN.max(Duration::from_secs_f64(STRAGGLER_FACTOR * state.lease_seconds.unwrap_or(0.0)))
}

/// Evaluations another worker's open lease holds that could get a backup copy, oldest lease first:
/// (lease granted, run, key).
fn backup_candidates<'a>(state: &'a State, worker_id: &'a str) -> impl Iterator<Item = (Instant, RunId, EvalKey)> + 'a {
    state
        .open()
        .filter(move |(_, l)| l.worker_id != worker_id)
        .flat_map(|(_, l)| l.tasks.iter().map(move |(run, key)| (l.granted, *run, *key)))
        .filter(|(_, run, key)| could_back_up(state, *run, *key, worker_id))
}

/// Whether `worker_id` could take a backup copy of this leased evaluation.
fn could_back_up(state: &State, run: RunId, key: EvalKey, worker_id: &str) -> bool {
    state.runs.get(&run).is_some_and(|r| {
        r.status == RunStatus::Running
            && r.contains(key)
            && !r.done.contains_key(&key)
            && !r.backed_up.contains(&key)
            && !r.failed_on_worker(key, worker_id)
    })
}

impl Scheduler {
    /// Forgets workers that hold no lease and have been silent for [`WORKER_IDLE_TIMEOUTS`] lease
    /// timeouts, or for [`UNPROVEN_IDLE`] if sooner and they never delivered a result in this coordinator
    /// session, in memory and in the database, so that registrations cannot pile up.
    pub(super) fn forget_idle_workers(&self, state: &mut State, now: Instant) {
        let idle_after = self.config.lease_timeout * WORKER_IDLE_TIMEOUTS;
        let holding = lease_holders(state);
        let mut idle: Vec<String> = state
            .workers
            .iter()
            .filter(|(id, w)| {
                let silent = now.duration_since(w.last_heard());
                !holding.contains(id.as_str())
                    && silent > if w.proven { idle_after } else { UNPROVEN_IDLE.min(idle_after) }
            })
            .map(|(id, _)| id.clone())
            .collect();
        if idle.is_empty() {
            return;
        }
        idle.sort();
        for id in &idle {
            state.workers.remove(id);
        }
        tracing::info!(workers = idle.len(), "forgot idle workers");
        self.writer.queue(vec![WriteOp::ForgetWorkers(idle)]);
    }

    /// Makes room for a registration of `client`, or refuses it: see [`Scheduler::register`]. A client
    /// with too many sessions that have not delivered is refused (the flooder, not the next worker); a
    /// full table forgets the longest-silent session that has not delivered (or has left) and holds no
    /// lease, and is refused only when every session has delivered or holds a lease.
    pub(super) fn admit(&self, state: &mut State, client: &str) -> Result<()> {
        let unproven_mine = state.workers.values().filter(|w| !w.proven && !w.left && w.client == client).count();
        if unproven_mine >= MAX_UNPROVEN_SESSIONS_PER_CLIENT {
            return Err(CoordinatorError::ResourceExhausted(format!(
                "this client ({client}) holds {unproven_mine} worker sessions that have not delivered a result, the \
                 most one client may; a session that does not deliver is forgotten {UNPROVEN_IDLE:?} after its last call"
            )));
        }
        if state.workers.len() < MAX_REGISTERED_WORKERS {
            return Ok(());
        }
        let holding = lease_holders(state);
        let evicted = state
            .workers
            .iter()
            .filter(|(id, w)| (!w.proven || w.left) && !holding.contains(id.as_str()))
            .min_by(|a, b| (!a.1.left, a.1.last_heard(), a.0).cmp(&(!b.1.left, b.1.last_heard(), b.0)))
            .map(|(id, _)| id.clone());
        let Some(evicted) = evicted else {
            return Err(CoordinatorError::ResourceExhausted(format!(
                "{MAX_REGISTERED_WORKERS} workers are registered, and every one has delivered results or holds a lease"
            )));
        };
        state.workers.remove(&evicted);
        tracing::debug!(worker = %evicted, "forgot a session that never delivered, to make room for a registration");
        self.writer.queue(vec![WriteOp::ForgetWorkers(vec![evicted])]);
        Ok(())
    }

    /// When the oldest lease of another worker that could be backed up turns into a straggler. A lease not
    /// straggling yet counts without a look at its evaluations — at worst the worker wakes once for
    /// nothing — so that a thousand workers waiting for work do not each walk every lease's evaluations.
    fn next_straggler(&self, worker_id: &str) -> Option<Instant> {
        let state = self.lock();
        let after = straggling_after(&state);
        let now = Instant::now();
        state.open().filter(|(_, l)| l.worker_id != worker_id).find_map(|(_, l)| {
            let at = l.granted + after;
            (at > now || l.tasks.iter().any(|(run, key)| could_back_up(&state, *run, *key, worker_id))).then_some(at)
        })
    }
}

/// Up to `max` pending evaluations. Fair across runs over time: each lease starts with the run after the
/// one the previous lease started with, and drains runs in turn from there. Taking a whole run's share
/// together (rather than one task of every run) lets that run's generation complete, and its next one
/// become leasable, while the other runs are still being evaluated, so workers do not all wait at one
/// barrier.
fn pick_pending(state: &mut State, runnable: &[RunId], worker_id: &str, max: usize) -> Vec<(RunId, EvalKey)> {
    let start = runnable.iter().position(|id| *id > state.cursor).unwrap_or(0);
    let mut picked = Vec::new();
    for offset in 0..runnable.len() {
        let run_id = runnable[(start + offset) % runnable.len()];
        let Some(run) = state.runs.get_mut(&run_id) else { continue };
        // Evaluations that failed on this worker wait for another one, at the front of the queue.
        let mut passed_over = Vec::new();
        while picked.len() < max {
            let Some(key) = run.pop_pending() else { break };
            if run.failed_on_worker(key, worker_id) {
                passed_over.push(key);
                continue;
            }
            *run.attempts.entry(key).or_insert(0) += 1;
            picked.push((run_id, key));
        }
        for key in passed_over.into_iter().rev() {
            run.requeue_front(key);
        }
        if picked.len() >= max {
            break;
        }
    }
    state.cursor = runnable[start];
    picked
}

/// Puts leased tasks back at the front of their runs' queues, in their original order, so re-leased work
/// goes out first; unanswered confirmations go back to theirs.
/// What one look for work found.
enum Leased {
    Granted(Grant),
    Nothing,
    /// There was work, but this worker is ahead and left it to a worker behind that is waiting for some.
    Yielded,
}

/// How long a lease call yields to workers behind, at most: the workers behind were woken by the same
/// announcement of work and take their leases within it; then the one that yielded takes what is left.
const YIELD_LIMIT: Duration = Duration::from_millis(25);

/// A worker's place among those waiting in a long poll (for the fair share), while its lease call lasts.
struct Waiting<'a> {
    scheduler: &'a Scheduler,
    worker_id: &'a str,
}

impl<'a> Waiting<'a> {
    fn new(scheduler: &'a Scheduler, worker_id: &'a str) -> Self {
        *scheduler.lock().waiting.entry(worker_id.to_owned()).or_insert(0) += 1;
        Waiting { scheduler, worker_id }
    }
}

impl Drop for Waiting<'_> {
    fn drop(&mut self) {
        let mut state = self.scheduler.lock();
        if let Some(calls) = state.waiting.get_mut(self.worker_id) {
            *calls -= 1;
            if *calls == 0 {
                state.waiting.remove(self.worker_id);
            }
        }
    }
}

/// The workers holding an open lease.
fn lease_holders(state: &State) -> std::collections::HashSet<&str> {
    state.open().map(|(_, l)| l.worker_id.as_str()).collect()
}

fn requeue(state: &mut State, tasks: &[(RunId, EvalKey)]) {
    for (run_id, key) in tasks.iter().rev() {
        if let Some(run) = state.runs.get_mut(run_id) {
            if run.confirming.contains_key(key) && !run.to_confirm.contains(key) {
                run.to_confirm.push_front(*key);
            }
            run.requeue_front(*key);
        }
    }
}

/// Up to `max` results other workers asked to confirm that this worker may confirm: not its own, and
/// from another host when one was there to ask.
fn pick_confirmations(state: &mut State, worker_id: &str, max: usize) -> Vec<(RunId, EvalKey)> {
    let name = state.workers.get(worker_id).map(|w| w.name.clone());
    let mut picked = Vec::new();
    for (run_id, run) in state.runs.iter_mut() {
        if run.to_confirm.is_empty() || run.status != RunStatus::Running {
            continue;
        }
        let mut kept = std::collections::VecDeque::new();
        while let Some(key) = run.to_confirm.pop_front() {
            let eligible = run.confirming.get(&key).is_some_and(|c| {
                c.producer != worker_id
                    && !c.refused_by.iter().any(|w| w == worker_id)
                    && !(c.other_host_only && c.producer_name.is_some() && c.producer_name == name)
            });
            if eligible && picked.len() < max {
                picked.push((*run_id, key));
            } else if run.confirming.contains_key(&key) {
                kept.push_back(key);
            }
        }
        run.to_confirm = kept;
        if picked.len() >= max {
            break;
        }
    }
    picked
}

impl Scheduler {
    /// The reaper's round ([`Scheduler::reap`]), and completing the generations whose confirmations by
    /// other workers have gone unanswered for a lease timeout: the coordinator then checks them itself.
    pub fn tick(self: &std::sync::Arc<Self>) {
        self.reap();
        let now = Instant::now();
        let overdue: Vec<RunId> = {
            let state = self.lock();
            let patience = straggling_after(&state);
            state
                .runs
                .iter()
                .filter(|(_, r)| !r.completing && !r.confirming.is_empty() && !r.awaiting_confirmations(now, patience))
                .map(|(id, _)| *id)
                .collect()
        };
        if !overdue.is_empty() {
            self.spawn_completions(overdue);
        }
    }
}
