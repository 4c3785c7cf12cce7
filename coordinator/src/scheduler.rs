//! The coordinator's in-memory state: runs' current generations, pending evaluations, leases; and the one
//! writer task that batches every database write.
//!
//! # Consistency
//! The database is the truth; memory is rebuilt from it at start-up ([`Scheduler::resume`]). Every state
//! change that must be durable is queued to the writer *while the state lock is held*, so writes reach the
//! database in the order the state changed: a generation's completion is always written after all of its
//! evaluations. A submission is acknowledged only after the writer has committed its results. If the
//! writer ever fails, the coordinator stops (crash-only): a restart rebuilds memory from what was
//! committed, so nothing acknowledged is lost and nothing unacknowledged is believed.
//!
//! # Determinism
//! The next generation is a pure function of the run's configuration and the finished generation
//! ([`crate::ga`]); genome ids are derived from (run, generation, index). So the order in which workers
//! return results, and how many there are, changes nothing in what is stored.

use std::collections::{BTreeMap, HashMap, HashSet, VecDeque};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use evoadapt_sim::{Genome, Metrics, PreparedScenario, Scenario, StopReason};
use tokio::sync::{Notify, mpsc, oneshot, watch};

use crate::campaign::{CampaignSpec, RunConfig};
use crate::error::{CoordinatorError, Result};
use crate::ga::{self, Offspring, Parent};
use crate::model::{GenerationSummary, MAX_INDEX, RunStatus, genome_id};
use crate::store::{EvaluationRow, LoadedRun, NewGenome, Store, WriteOp};

/// The `worker_id` of an evaluation copied from an identical genome of the previous generation.
pub const REUSED: &str = "reused";

/// Key of one evaluation: (genome id, scenario index).
pub type TaskKey = (i64, u32);

/// A leased evaluation, as handed to a worker.
#[derive(Debug, Clone)]
pub struct LeasedTask {
    /// Genome id.
    pub genome_id: i64,
    /// Scenario index.
    pub scenario_index: u32,
    /// Scenario content hash.
    pub scenario_hash: String,
    /// Genes.
    pub genes: [f64; 9],
}

/// A granted lease.
#[derive(Debug, Clone)]
pub struct Grant {
    /// Lease id.
    pub lease_id: String,
    /// The tasks.
    pub tasks: Vec<LeasedTask>,
    /// Canonical JSON of each scenario the tasks use, by hash.
    pub scenarios: HashMap<String, String>,
}

/// A submitted result.
#[derive(Debug, Clone, Copy)]
pub struct Submitted {
    /// Genome id.
    pub genome_id: i64,
    /// Scenario index.
    pub scenario_index: u32,
    /// Metrics.
    pub metrics: Metrics,
}

/// Outcome of a submission.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SubmitOutcome {
    /// Newly stored.
    pub accepted: u32,
    /// Already stored, bit-identical.
    pub duplicates: u32,
    /// Already stored, different (recorded as an error).
    pub mismatches: u32,
}

/// Scheduler tuning.
#[derive(Debug, Clone)]
pub struct SchedulerConfig {
    /// How long a lease lives without a heartbeat.
    pub lease_timeout: Duration,
    /// Most tasks in one lease.
    pub max_lease_tasks: u32,
    /// Longest long-poll wait.
    pub max_wait: Duration,
}

/// One generation's scenarios, prepared for validation.
#[derive(Debug)]
struct GenerationScenarios {
    hashes: Vec<String>,
    json: Vec<String>,
    path_lengths: Vec<f64>,
    scenarios: Vec<Scenario>,
}

impl GenerationScenarios {
    fn of(config: &RunConfig, generation: u32) -> Result<Self> {
        let mut out = GenerationScenarios { hashes: vec![], json: vec![], path_lengths: vec![], scenarios: vec![] };
        for k in 0..config.scenarios_per_genome {
            let scenario = config.scenario(generation, k);
            let prepared =
                PreparedScenario::new(&scenario).map_err(|e| CoordinatorError::InvalidConfig(e.to_string()))?;
            out.path_lengths.push(prepared.path().length());
            out.hashes.push(scenario.content_hash());
            out.json.push(scenario.canonical_json());
            out.scenarios.push(scenario);
        }
        Ok(out)
    }
}

#[derive(Debug)]
struct RunState {
    campaign_id: i64,
    config: RunConfig,
    status: RunStatus,
    generation: u32,
    genomes: Vec<(i64, [f64; 9])>,
    scenarios: GenerationScenarios,
    done: HashMap<TaskKey, Metrics>,
    pending: VecDeque<TaskKey>,
    attempts: HashMap<TaskKey, u32>,
}

impl RunState {
    fn task_count(&self) -> usize {
        self.genomes.len() * self.config.scenarios_per_genome as usize
    }

    fn is_complete(&self) -> bool {
        self.done.len() == self.task_count()
    }
}

#[derive(Debug)]
struct Lease {
    worker_id: String,
    tasks: Vec<(i64, TaskKey)>,
    expires: Instant,
    expired: bool,
}

#[derive(Debug)]
struct WorkerSeen {
    threads: u32,
    /// Last lease, heartbeat or submission; `None` until the first call after a coordinator start.
    last_seen: Option<Instant>,
}

#[derive(Debug, Default)]
struct State {
    runs: BTreeMap<i64, RunState>,
    leases: HashMap<String, Lease>,
    /// Registered workers (versions were checked at registration).
    workers: HashMap<String, WorkerSeen>,
    next_lease: u64,
    /// Round-robin position over runs, for fairness.
    cursor: i64,
}

/// Writes for the writer task, with an acknowledgement channel when the sender waits for the commit.
struct Command {
    ops: Vec<WriteOp>,
    ack: Option<oneshot::Sender<Result<()>>>,
}

/// The shared coordinator core used by both gRPC services.
#[derive(Debug)]
pub struct Scheduler {
    state: Mutex<State>,
    store: Store,
    writer: mpsc::UnboundedSender<Command>,
    config: SchedulerConfig,
    work_available: Notify,
    progress: watch::Sender<u64>,
    /// Random per process start, so lease ids of a previous coordinator are never mistaken for current ones.
    epoch: u64,
}

impl std::fmt::Debug for Command {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Command")
    }
}

impl Scheduler {
    /// Builds the scheduler from the database and starts the writer. `fatal` fires if a write fails.
    pub async fn resume(store: Store, config: SchedulerConfig, fatal: Arc<Notify>) -> Result<Arc<Scheduler>> {
        let (writer, commands) = mpsc::unbounded_channel();
        tokio::spawn(writer_loop(store.clone(), commands, fatal));
        let epoch = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_nanos() as u64)
            .unwrap_or(0);
        let scheduler = Arc::new(Scheduler {
            state: Mutex::new(State::default()),
            store: store.clone(),
            writer,
            config,
            work_available: Notify::new(),
            progress: watch::channel(0).0,
            epoch: evoadapt_sim::rng::splitmix64(epoch),
        });
        let loaded = store.load_unfinished().await?;
        let workers = store.workers().await?;
        {
            let mut state = scheduler.lock();
            for (id, threads) in workers {
                state.workers.insert(id, WorkerSeen { threads, last_seen: None });
            }
            for run in loaded {
                let run_id = run.run_id;
                scheduler.install_loaded(&mut state, run)?;
                // A crash between a generation's last result and its completion leaves it complete here.
                scheduler.advance_if_complete(&mut state, run_id)?;
            }
        }
        Ok(scheduler)
    }

    fn lock(&self) -> MutexGuard<'_, State> {
        // A panic while holding the lock would be a bug; the state is still the best we have.
        self.state.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
    }

    /// The store (for read queries).
    pub fn store(&self) -> &Store {
        &self.store
    }

    /// Subscribes to progress: the value changes whenever a generation completes or a status changes.
    pub fn subscribe(&self) -> watch::Receiver<u64> {
        self.progress.subscribe()
    }

    fn bump_progress(&self) {
        self.progress.send_modify(|v| *v += 1);
    }

    fn send(&self, ops: Vec<WriteOp>) -> oneshot::Receiver<Result<()>> {
        let (tx, rx) = oneshot::channel();
        // The writer lives as long as the runtime; if it is gone the receiver reports the failure.
        let _ = self.writer.send(Command { ops, ack: Some(tx) });
        rx
    }

    async fn committed(rx: oneshot::Receiver<Result<()>>) -> Result<()> {
        rx.await.map_err(|_| CoordinatorError::Server("the database writer stopped".into()))?
    }

    fn install_loaded(&self, state: &mut State, run: LoadedRun) -> Result<()> {
        let scenarios = GenerationScenarios::of(&run.config, run.generation)?;
        let mut rs = RunState {
            campaign_id: run.campaign_id,
            status: run.status,
            generation: run.generation,
            genomes: run.genomes,
            scenarios,
            done: HashMap::new(),
            pending: VecDeque::new(),
            attempts: HashMap::new(),
            config: run.config,
        };
        for e in run.evaluations {
            rs.attempts.insert((e.genome_id, e.scenario_index), e.attempt);
            rs.done.insert((e.genome_id, e.scenario_index), e.metrics);
        }
        self.install(state, run.run_id, rs);
        Ok(())
    }

    fn install(&self, state: &mut State, run_id: i64, mut rs: RunState) {
        rs.pending.clear();
        for (id, _) in &rs.genomes {
            for k in 0..rs.config.scenarios_per_genome {
                if !rs.done.contains_key(&(*id, k)) {
                    rs.pending.push_back((*id, k));
                }
            }
        }
        state.runs.insert(run_id, rs);
        self.work_available.notify_waiters();
    }

    /// Creates a campaign: validates, stores it with every run's generation 0, and starts scheduling.
    pub async fn create_campaign(&self, spec: &CampaignSpec) -> Result<(i64, Vec<i64>)> {
        let configs = spec.expand()?;
        for config in &configs {
            if config.ga.population > MAX_INDEX {
                return Err(CoordinatorError::InvalidConfig(format!("ga.population: at most {MAX_INDEX}")));
            }
        }
        let plans: Vec<(Vec<Offspring>, GenerationScenarios)> = configs
            .iter()
            .map(|c| Ok((ga::initial_population(&c.ga, c.seed, &c.initial_genomes), GenerationScenarios::of(c, 0)?)))
            .collect::<Result<_>>()?;
        let (campaign_id, run_ids) = self
            .store
            .create_campaign(spec, &configs, |run_id, config| {
                let index = configs.iter().position(|c| std::ptr::eq(c, config)).unwrap_or(0);
                generation_op(run_id, 0, &plans[index].0, &plans[index].1)
            })
            .await?;
        {
            let mut state = self.lock();
            for ((run_id, config), (offspring, scenarios)) in run_ids.iter().zip(configs).zip(plans) {
                let genomes =
                    offspring.iter().enumerate().map(|(i, o)| (genome_id(*run_id, 0, i as u32), o.genes)).collect();
                let rs = RunState {
                    campaign_id,
                    config,
                    status: RunStatus::Running,
                    generation: 0,
                    genomes,
                    scenarios,
                    done: HashMap::new(),
                    pending: VecDeque::new(),
                    attempts: HashMap::new(),
                };
                self.install(&mut state, *run_id, rs);
            }
        }
        self.bump_progress();
        Ok((campaign_id, run_ids))
    }

    /// Registers a worker after checking its versions.
    pub async fn register(&self, name: &str, threads: u32, protocol: &str, sim: &str) -> Result<String> {
        if protocol != evoadapt_proto::PROTOCOL_VERSION || sim != evoadapt_sim::SIM_VERSION {
            return Err(CoordinatorError::FailedPrecondition(format!(
                "version mismatch: this coordinator speaks protocol {} with simulator {}, the worker has protocol {protocol:?} with simulator {sim:?}; run the same evoadapt release on both",
                evoadapt_proto::PROTOCOL_VERSION,
                evoadapt_sim::SIM_VERSION
            )));
        }
        let (commit, id) = {
            let mut state = self.lock();
            let id = format!(
                "w{:016x}",
                evoadapt_sim::rng::derive_indexed_seed(self.epoch, "worker", state.workers.len() as u64)
            );
            state.workers.insert(id.clone(), WorkerSeen { threads, last_seen: Some(Instant::now()) });
            let op = WriteOp::RegisterWorker {
                id: id.clone(),
                name: name.to_owned(),
                threads,
                protocol_version: protocol.to_owned(),
                sim_version: sim.to_owned(),
            };
            (self.send(vec![op]), id)
        };
        Self::committed(commit).await?;
        Ok(id)
    }

    /// Checks the worker is registered and records that it is alive.
    fn check_worker(state: &mut State, worker_id: &str) -> Result<()> {
        match state.workers.get_mut(worker_id) {
            Some(worker) => {
                worker.last_seen = Some(Instant::now());
                Ok(())
            }
            None => Err(CoordinatorError::NotFound(format!("unknown worker id {worker_id:?}; register first"))),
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
            let _ = tokio::time::timeout(deadline - now, notified).await;
        }
    }

    fn try_lease(&self, worker_id: &str, max_tasks: u32) -> Result<Option<Grant>> {
        let mut state = self.lock();
        Self::check_worker(&mut state, worker_id)?;
        let runnable: Vec<i64> = state
            .runs
            .iter()
            .filter(|(_, r)| r.status == RunStatus::Running && !r.pending.is_empty())
            .map(|(id, _)| *id)
            .collect();
        if runnable.is_empty() {
            return Ok(None);
        }
        let pending: usize = runnable.iter().map(|id| state.runs[id].pending.len()).sum();
        let max =
            (max_tasks.clamp(1, self.config.max_lease_tasks) as usize).min(self.fair_share(&state, worker_id, pending));
        // Fair across runs over time: each lease starts with the run after the one the previous lease started
        // with, and drains runs in turn from there. Taking a whole run's share together (rather than one task
        // of every run) lets that run's generation complete, and its next one become leasable, while the
        // other runs are still being evaluated, so workers do not all wait at one barrier.
        let start = runnable.iter().position(|id| *id > state.cursor).unwrap_or(0);
        let mut picked: Vec<(i64, TaskKey)> = Vec::new();
        for offset in 0..runnable.len() {
            let run_id = runnable[(start + offset) % runnable.len()];
            let run = state.runs.get_mut(&run_id).expect("listed above");
            while picked.len() < max {
                match run.pending.pop_front() {
                    Some(key) if run.done.contains_key(&key) => {}
                    Some(key) => {
                        *run.attempts.entry(key).or_insert(0) += 1;
                        picked.push((run_id, key));
                    }
                    None => break,
                }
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
        for (run_id, (genome, k)) in &picked {
            let run = &state.runs[run_id];
            let genes = run.genomes.iter().find(|g| g.0 == *genome).map(|g| g.1).expect("pending genomes exist");
            let hash = run.scenarios.hashes[*k as usize].clone();
            scenarios.entry(hash.clone()).or_insert_with(|| run.scenarios.json[*k as usize].clone());
            tasks.push(LeasedTask { genome_id: *genome, scenario_index: *k, scenario_hash: hash, genes });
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

    /// Extends the worker's named leases; returns the ids that are unknown or expired.
    pub fn heartbeat(&self, worker_id: &str, lease_ids: &[String]) -> Result<Vec<String>> {
        let mut state = self.lock();
        Self::check_worker(&mut state, worker_id)?;
        let expires = Instant::now() + self.config.lease_timeout;
        let mut unknown = Vec::new();
        for id in lease_ids {
            match state.leases.get_mut(id) {
                Some(lease) if lease.worker_id == worker_id && !lease.expired => lease.expires = expires,
                _ => unknown.push(id.clone()),
            }
        }
        Ok(unknown)
    }

    /// Gives a lease back: its unfinished tasks are re-queued at once.
    pub fn release(&self, worker_id: &str, lease_id: &str) -> Result<()> {
        let mut state = self.lock();
        Self::check_worker(&mut state, worker_id)?;
        let owner = state.leases.get(lease_id).map(|l| l.worker_id.clone());
        match owner {
            None => Err(CoordinatorError::NotFound(format!("unknown lease id {lease_id:?}"))),
            Some(owner) if owner != worker_id => {
                Err(CoordinatorError::PermissionDenied(format!("lease {lease_id} belongs to another worker")))
            }
            Some(_) => {
                let lease = state.leases.remove(lease_id).expect("checked above");
                if !lease.expired {
                    requeue(&mut state, &lease.tasks);
                    self.work_available.notify_waiters();
                }
                Ok(())
            }
        }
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
            let tasks = {
                let lease = state.leases.get_mut(id).expect("just listed");
                lease.expired = true;
                lease.tasks.clone()
            };
            requeue(&mut state, &tasks);
        }
        if !expired.is_empty() {
            tracing::info!(leases = expired.len(), "re-queued expired leases");
            self.work_available.notify_waiters();
        }
        expired.len()
    }

    /// Validates and stores results; acknowledges after they are committed.
    pub async fn submit(&self, worker_id: &str, lease_id: &str, results: &[Submitted]) -> Result<SubmitOutcome> {
        let (mut outcome, commit, touched, stale) = {
            let mut state = self.lock();
            Self::check_worker(&mut state, worker_id)?;
            let lease = state
                .leases
                .get(lease_id)
                .ok_or_else(|| CoordinatorError::NotFound(format!("unknown lease id {lease_id:?}")))?;
            if lease.worker_id != worker_id {
                return Err(CoordinatorError::PermissionDenied(format!("lease {lease_id} belongs to another worker")));
            }
            let leased: HashMap<TaskKey, i64> = lease.tasks.iter().map(|(run, key)| (*key, *run)).collect();
            // Validate everything before changing anything: a bad result rejects the whole request.
            let mut seen = HashSet::new();
            for r in results {
                let key = (r.genome_id, r.scenario_index);
                let run_id = *leased.get(&key).ok_or_else(|| {
                    CoordinatorError::InvalidArgument(format!(
                        "genome {} scenario {} is not part of lease {lease_id}",
                        r.genome_id, r.scenario_index
                    ))
                })?;
                if !seen.insert(key) {
                    return Err(CoordinatorError::InvalidArgument(format!(
                        "genome {} scenario {} appears twice in one submission",
                        r.genome_id, r.scenario_index
                    )));
                }
                if let Some(run) = state.runs.get(&run_id) {
                    validate_metrics(&r.metrics, &run.scenarios, r.scenario_index)?;
                }
            }
            let mut outcome = SubmitOutcome::default();
            let mut stale = Vec::new();
            let mut rows = Vec::new();
            let mut ops = Vec::new();
            let mut touched = Vec::new();
            for r in results {
                let key = (r.genome_id, r.scenario_index);
                let run_id = leased[&key];
                // A run that has moved on (its generation completed) or ended keeps its results only in the
                // database: those are compared after the lock is released.
                let Some(run) = state.runs.get_mut(&run_id) else {
                    stale.push(*r);
                    continue;
                };
                if run.generation != generation_of(r.genome_id) {
                    stale.push(*r);
                    continue;
                }
                match run.done.get(&key) {
                    Some(stored) => {
                        if same_bits(stored, &r.metrics) {
                            outcome.duplicates += 1;
                        } else {
                            outcome.mismatches += 1;
                            ops.push(mismatch(worker_id, r, stored));
                        }
                    }
                    None => {
                        // A still-queued copy of the key (a re-queued lease) is skipped when leased.
                        run.done.insert(key, r.metrics);
                        rows.push(EvaluationRow {
                            genome_id: r.genome_id,
                            scenario_index: r.scenario_index,
                            scenario_hash: run.scenarios.hashes[r.scenario_index as usize].clone(),
                            metrics: r.metrics,
                            worker_id: worker_id.to_owned(),
                            attempt: run.attempts.get(&key).copied().unwrap_or(1),
                        });
                        outcome.accepted += 1;
                        touched.push(run_id);
                    }
                }
            }
            if !rows.is_empty() {
                ops.insert(0, WriteOp::InsertEvaluations(rows));
            }
            let commit = if ops.is_empty() { None } else { Some(self.send(ops)) };
            touched.sort_unstable();
            touched.dedup();
            for run_id in &touched {
                self.advance_if_complete(&mut state, *run_id)?;
            }
            (outcome, commit, touched, stale)
        };
        if let Some(commit) = commit {
            Self::committed(commit).await?;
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
        self.flush().await?;
        let mut mismatches = Vec::new();
        for r in late {
            match self.store.evaluation_metrics(r.genome_id, r.scenario_index).await? {
                Some(stored) if same_bits(&stored, &r.metrics) => outcome.duplicates += 1,
                Some(stored) => {
                    outcome.mismatches += 1;
                    mismatches.push(mismatch(worker_id, r, &stored));
                }
                None => {}
            }
        }
        if !mismatches.is_empty() {
            Self::committed(self.send(mismatches)).await?;
        }
        Ok(())
    }

    /// If the run's current generation is fully evaluated, completes it and starts the next, queuing the
    /// writes (after the evaluations already queued).
    fn advance_if_complete(&self, state: &mut State, run_id: i64) -> Result<()> {
        // A generation made only of copies of the previous one is complete as soon as it exists.
        while self.advance_once(state, run_id)? {}
        Ok(())
    }

    /// Completes the run's generation if it is fully evaluated; returns whether it did and the run goes on.
    fn advance_once(&self, state: &mut State, run_id: i64) -> Result<bool> {
        let Some(run) = state.runs.get(&run_id) else {
            return Ok(false);
        };
        if !run.is_complete() || run.status.is_final() {
            return Ok(false);
        }
        let k = run.config.scenarios_per_genome;
        let parents: Vec<Parent> = run
            .genomes
            .iter()
            .map(|(id, genes)| {
                let total: f64 = (0..k).map(|i| run.done[&(*id, i)].fitness).sum();
                Parent { id: *id, genes: *genes, fitness: total / f64::from(k) }
            })
            .collect();
        let fitness: Vec<(i64, f64)> = parents.iter().map(|p| (p.id, p.fitness)).collect();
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
        let config = run.config.clone();
        let campaign_id = run.campaign_id;
        let status = run.status;
        // Evaluation is a pure function of (genes, scenario): a genome of the next generation identical to
        // one of this generation (elites, unvaried copies — about half of each generation at the paper's
        // rates) on the same scenario gets the stored metrics instead of a second simulation.
        let known: HashMap<([u64; 9], &str), Metrics> = run
            .genomes
            .iter()
            .flat_map(|(id, genes)| {
                let hashes = &run.scenarios.hashes;
                (0..k).map(move |i| ((genes.map(f64::to_bits), hashes[i as usize].as_str()), run.done[&(*id, i)]))
            })
            .collect();
        let mut advanced = false;
        if finished {
            state.runs.remove(&run_id);
            tracing::info!(run = run_id, best = summary.best_fitness, "run finished");
        } else {
            let offspring = ga::next_generation(&config.ga, config.seed, next, &parents);
            let scenarios = GenerationScenarios::of(&config, next)?;
            ops.push(generation_op(run_id, next, &offspring, &scenarios));
            let genomes: Vec<(i64, [f64; 9])> =
                offspring.iter().enumerate().map(|(i, o)| (genome_id(run_id, next, i as u32), o.genes)).collect();
            let mut done = HashMap::new();
            let mut reused = Vec::new();
            for (id, genes) in &genomes {
                for i in 0..k {
                    let hash = &scenarios.hashes[i as usize];
                    if let Some(metrics) = known.get(&(genes.map(f64::to_bits), hash.as_str())) {
                        done.insert((*id, i), *metrics);
                        reused.push(EvaluationRow {
                            genome_id: *id,
                            scenario_index: i,
                            scenario_hash: hash.clone(),
                            metrics: *metrics,
                            worker_id: REUSED.to_owned(),
                            attempt: 0,
                        });
                    }
                }
            }
            if !reused.is_empty() {
                ops.push(WriteOp::InsertEvaluations(reused));
            }
            let rs = RunState {
                campaign_id,
                config,
                status,
                generation: next,
                genomes,
                scenarios,
                done,
                pending: VecDeque::new(),
                attempts: HashMap::new(),
            };
            advanced = rs.is_complete();
            self.install(state, run_id, rs);
        }
        let _ = self.writer.send(Command { ops, ack: None });
        Ok(advanced)
    }

    /// Pauses, resumes or cancels a run.
    pub async fn set_status(&self, run_id: i64, wanted: RunStatus) -> Result<()> {
        let current = self.store.get_run(run_id).await?.status;
        let commit = {
            let mut state = self.lock();
            let live = state.runs.get(&run_id).map(|r| r.status).unwrap_or(current);
            if live.is_final() {
                return Err(CoordinatorError::FailedPrecondition(format!(
                    "run {run_id} is {} and can no longer change",
                    live.name()
                )));
            }
            if let Some(run) = state.runs.get_mut(&run_id) {
                run.status = wanted;
            }
            if wanted == RunStatus::Cancelled {
                state.runs.remove(&run_id);
            }
            self.work_available.notify_waiters();
            self.send(vec![WriteOp::SetStatus { run_id, status: wanted }])
        };
        Self::committed(commit).await?;
        self.bump_progress();
        Ok(())
    }

    /// Evaluations stored so far in the current generations of a campaign's live runs.
    pub fn evaluations_in_flight(&self, campaign_id: i64) -> u64 {
        let state = self.lock();
        state.runs.values().filter(|r| r.campaign_id == campaign_id).map(|r| r.done.len() as u64).sum()
    }

    /// Waits until every queued write is committed (used at shutdown and by tests).
    pub async fn flush(&self) -> Result<()> {
        Self::committed(self.send(Vec::new())).await
    }
}

fn generation_of(genome_id: i64) -> u32 {
    ((genome_id >> 20) & i64::from(MAX_INDEX)) as u32
}

fn requeue(state: &mut State, tasks: &[(i64, TaskKey)]) {
    // Front of the queue, in their original order, so re-leased work goes out first.
    for (run_id, key) in tasks.iter().rev() {
        if let Some(run) = state.runs.get_mut(run_id)
            && !run.done.contains_key(key)
            && !run.pending.contains(key)
            && run.genomes.iter().any(|g| g.0 == key.0)
        {
            run.pending.push_front(*key);
        }
    }
}

fn generation_op(run_id: i64, generation: u32, offspring: &[Offspring], scenarios: &GenerationScenarios) -> WriteOp {
    WriteOp::InsertGeneration {
        run_id,
        generation,
        genomes: offspring
            .iter()
            .enumerate()
            .map(|(i, o)| NewGenome {
                id: genome_id(run_id, generation, i as u32),
                idx: i as u32,
                genes: o.genes,
                operator: o.operator.name(),
                parents: o.parents.clone(),
            })
            .collect(),
        scenarios: scenarios.hashes.iter().cloned().zip(scenarios.json.iter().cloned()).collect(),
    }
}

/// Logs a duplicate that differs from the stored result and returns the write that records it.
fn mismatch(worker_id: &str, result: &Submitted, stored: &Metrics) -> WriteOp {
    tracing::warn!(
        genome = result.genome_id,
        k = result.scenario_index,
        worker = worker_id,
        "duplicate result differs"
    );
    WriteOp::RecordMismatch {
        genome_id: result.genome_id,
        scenario_index: result.scenario_index,
        worker_id: worker_id.to_owned(),
        message: format!("stored {stored:?}, received {:?}", result.metrics),
    }
}

fn same_bits(a: &Metrics, b: &Metrics) -> bool {
    a.fitness.to_bits() == b.fitness.to_bits()
        && a.distance_m.to_bits() == b.distance_m.to_bits()
        && a.mean_cross_track_m.to_bits() == b.mean_cross_track_m.to_bits()
        && a.max_cross_track_m.to_bits() == b.max_cross_track_m.to_bits()
        && a.sim_time_s.to_bits() == b.sim_time_s.to_bits()
        && a.stop == b.stop
}

/// Checks a result is physically possible for its scenario before it is stored.
fn validate_metrics(m: &Metrics, scenarios: &GenerationScenarios, k: u32) -> Result<()> {
    let bad = |reason: String| Err(CoordinatorError::InvalidArgument(format!("invalid metrics: {reason}")));
    for (name, value) in [
        ("fitness", m.fitness),
        ("distance_m", m.distance_m),
        ("mean_cross_track_m", m.mean_cross_track_m),
        ("max_cross_track_m", m.max_cross_track_m),
        ("sim_time_s", m.sim_time_s),
    ] {
        if !value.is_finite() || value < 0.0 {
            return bad(format!("{name} must be a finite number >= 0, got {value}"));
        }
    }
    let scenario = &scenarios.scenarios[k as usize];
    let length = scenarios.path_lengths[k as usize];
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

/// Validates genes sent by a client (e.g. for replay), naming the gene.
pub fn validate_genes(genes: [f64; 9]) -> Result<Genome> {
    let genome = Genome::from_array(genes);
    genome.validate().map_err(|e| CoordinatorError::InvalidArgument(e.to_string()))?;
    Ok(genome)
}

/// Batches queued writes into transactions: whatever has accumulated is committed together.
async fn writer_loop(store: Store, mut commands: mpsc::UnboundedReceiver<Command>, fatal: Arc<Notify>) {
    let mut last_checkpoint = Instant::now();
    while let Some(first) = commands.recv().await {
        let mut batch = vec![first];
        while batch.len() < 512 {
            match commands.try_recv() {
                Ok(c) => batch.push(c),
                Err(_) => break,
            }
        }
        let mut ops = Vec::new();
        let mut acks = Vec::new();
        for command in batch {
            ops.extend(command.ops);
            acks.extend(command.ack);
        }
        let result = if ops.is_empty() { Ok(()) } else { store.write(&ops).await };
        match result {
            Ok(()) => {
                for ack in acks {
                    let _ = ack.send(Ok(()));
                }
            }
            Err(e) => {
                tracing::error!(error = %e, "database write failed; stopping the coordinator");
                for ack in acks {
                    let _ = ack.send(Err(CoordinatorError::Server(format!("database write failed: {e}"))));
                }
                fatal.notify_one();
                return;
            }
        }
        if last_checkpoint.elapsed() > Duration::from_secs(60) {
            last_checkpoint = Instant::now();
            if let Err(e) = store.checkpoint().await {
                tracing::warn!(error = %e, "WAL checkpoint failed");
            }
        }
    }
}
