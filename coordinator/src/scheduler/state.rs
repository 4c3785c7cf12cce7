//! What the scheduler keeps in memory, behind its one lock: each live run's current generation with its
//! queue of pending evaluations, the leases out, and the registered workers.

use std::collections::{BTreeMap, BTreeSet, HashMap, HashSet, VecDeque};
use std::time::Instant;

use evoadapt_sim::{Genome, METRIC_NAMES, Metrics, PreparedScenario, Scenario, StopReason};

use crate::campaign::RunConfig;
use crate::error::{CoordinatorError, Result};
use crate::ga::Parent;
use crate::model::{EvalKey, GenomeId, KeyMap, KeySet, REUSED, RunId, RunStatus, VERIFIER};
use crate::scheduler::WorkerSession;
use evoadapt_proto::auth::SessionSecret;

/// One of a generation's K scenarios, prepared for handing out and for checking results.
#[derive(Debug, Clone)]
pub struct ScenarioSlot {
    /// Content hash.
    pub(crate) hash: String,
    /// Canonical JSON, as workers receive it.
    pub(crate) json: String,
    /// Length of its path, metres (a result cannot have driven further).
    pub(crate) path_length: f64,
    /// The scenario.
    pub(crate) scenario: Scenario,
}

impl ScenarioSlot {
    /// Prepares a scenario: builds its path (which also checks it can be built).
    pub fn prepare(scenario: Scenario) -> Result<ScenarioSlot> {
        let prepared = PreparedScenario::new(&scenario).map_err(|e| CoordinatorError::InvalidConfig(e.to_string()))?;
        Ok(ScenarioSlot {
            hash: scenario.content_hash(),
            json: scenario.canonical_json(),
            path_length: prepared.path().length(),
            scenario,
        })
    }
}

/// The scenarios of a run's generation, in scenario-index order: the K every genome is evaluated on, then
/// the extra ones of racing ([`crate::campaign::RacingPolicy`]), which only raced genomes are.
pub(super) fn generation_scenarios(config: &RunConfig, generation: u32) -> Result<Vec<ScenarioSlot>> {
    (0..config.scenario_count(true)).map(|k| ScenarioSlot::prepare(config.scenario(generation, k))).collect()
}

/// A live run: its current generation and how far its evaluation has come.
#[derive(Debug, Clone)]
pub(super) struct RunState {
    pub campaign_id: i64,
    pub config: RunConfig,
    pub status: RunStatus,
    pub generation: u32,
    /// The generation's genomes; a genome's position is its id's index.
    pub genomes: Vec<(GenomeId, Genome)>,
    pub scenarios: Vec<ScenarioSlot>,
    /// Results known for this generation's evaluations (stored, or queued to the writer): the K of every
    /// genome and the extra ones of raced genomes, nothing else.
    pub done: KeyMap<Metrics>,
    /// Which genomes are raced (by position): their extra scenarios are evaluations of the generation
    /// (see `race`). All false without racing.
    raced: Vec<bool>,
    /// Evaluations of the generation: K per genome and the extra ones per raced genome.
    tasks: usize,
    /// Known results on extra scenarios of genomes not raced (now): copies of a raced parent's, which
    /// count once the genome is raced, and results of genomes that left the race when a corrected result
    /// changed it.
    pub spare: KeyMap<Spare>,
    /// The race has been settled on the generation's current results (see `race`): whoever is asked to
    /// confirm results is asked only then, for the genomes that came out on top.
    pub race_settled: bool,
    /// Evaluations to lease, in order; `queued` holds the same keys, for constant-time membership.
    pending: VecDeque<EvalKey>,
    queued: KeySet,
    /// How many times each evaluation has been leased.
    pub attempts: KeyMap<u32>,
    /// Evaluations of straggling leases that were also handed to another worker.
    pub backed_up: KeySet,
    /// Who produced each known result (a worker id, [`crate::model::REUSED`] or
    /// [`crate::model::VERIFIER`]).
    pub producers: KeyMap<String>,
    /// Results a second evaluation confirmed: another worker's or the coordinator's.
    pub confirmed: KeySet,
    /// Those of them the coordinator's own evaluation confirmed (or computed).
    pub verified: KeySet,
    /// The worker that confirmed each result another worker confirmed: if it is ever caught lying, its
    /// confirmations count for nothing.
    pub confirmers: KeyMap<String>,
    /// For copies ([`crate::model::REUSED`]), the worker that produced the result they copy (in this
    /// coordinator's memory only): a copy of a liar's result goes with the liar's results.
    pub origins: KeyMap<String>,
    /// Evaluations that failed on workers; they are not leased to those workers again.
    pub failed: KeyMap<TaskFailures>,
    /// The complete generation is being completed off the lock (see `advance`).
    pub completing: bool,
    /// The key of its campaign's spot-check draw (`None` for campaigns older than it).
    pub spot_secret: Option<super::verify::SpotSecret>,
    /// The generation's results its spot-check draw picks, drawn on first use (see `verify`).
    pub spot_draw: std::sync::OnceLock<KeySet>,
    /// What the run's search strategy carried into this generation (it sampled it).
    pub strategy_state: crate::strategy::StrategyState,
    /// Results that other workers were asked to confirm (see `verify`), not confirmed yet.
    pub confirming: KeyMap<Confirmation>,
    /// Of those, the ones waiting for a lease, in the order they were asked for.
    pub to_confirm: VecDeque<EvalKey>,
    /// Confirmations that disagreed with the stored result: who sent them, and what. The coordinator's
    /// own evaluation decides which side is wrong.
    pub disputed: KeyMap<(String, Metrics)>,
}

/// What a change of the raced genomes must write: copies that became the generation's evaluations, and
/// evaluations of genomes that left the race, which are kept aside in memory only.
#[derive(Debug, Default)]
pub(super) struct RaceWrites {
    pub rows: Vec<crate::store::EvaluationRow>,
    pub discarded: Vec<(GenomeId, u32)>,
}

impl RaceWrites {
    /// The writes, in order.
    pub fn into_ops(self) -> Vec<crate::store::WriteOp> {
        let mut ops = Vec::new();
        if !self.discarded.is_empty() {
            ops.push(crate::store::WriteOp::DiscardEvaluations(self.discarded));
        }
        if !self.rows.is_empty() {
            ops.push(crate::store::WriteOp::InsertEvaluations(self.rows));
        }
        ops
    }
}

/// A known result on an extra scenario of a genome that is not raced.
#[derive(Debug, Clone, Copy)]
pub(super) struct Spare {
    pub metrics: Metrics,
    /// In the database already (else a copy, written when its genome is raced).
    pub stored: bool,
}

/// A result another worker is asked to evaluate again.
#[derive(Debug, Clone)]
pub(super) struct Confirmation {
    /// Who produced the stored result (it may not confirm it itself).
    pub producer: String,
    /// The producer's name, usually its host; `None` if not known.
    pub producer_name: Option<String>,
    /// A live worker of another name was there when it was asked for, so only such a worker may confirm.
    pub other_host_only: bool,
    /// When it was asked for.
    pub asked: Instant,
    /// Workers that reported they cannot evaluate it: it is not leased to them again.
    pub refused_by: Vec<String>,
}

/// The failures of one evaluation.
#[derive(Debug, Clone)]
pub(super) struct TaskFailures {
    /// The workers it failed on, each once.
    pub workers: Vec<String>,
    /// When it last failed, and why.
    pub last: Instant,
    pub reason: String,
}

impl RunState {
    /// A run's generation with the results already known, no genome raced (results on extra scenarios
    /// are kept aside, not stored); everything else is pending, in population order then scenario order.
    pub fn new(
        campaign_id: i64,
        config: RunConfig,
        status: RunStatus,
        generation: u32,
        genomes: Vec<(GenomeId, Genome)>,
        scenarios: Vec<ScenarioSlot>,
        done: KeyMap<Metrics>,
    ) -> RunState {
        let k = config.scenarios_per_genome;
        let (done, extra): (KeyMap<Metrics>, KeyMap<Metrics>) = done.into_iter().partition(|(key, _)| key.scenario < k);
        let mut run = RunState {
            campaign_id,
            status,
            generation,
            raced: vec![false; genomes.len()],
            tasks: genomes.len() * k as usize,
            spare: extra.into_iter().map(|(key, metrics)| (key, Spare { metrics, stored: false })).collect(),
            race_settled: false,
            genomes,
            scenarios,
            done,
            pending: VecDeque::new(),
            queued: Default::default(),
            attempts: Default::default(),
            backed_up: Default::default(),
            producers: Default::default(),
            confirmed: Default::default(),
            verified: Default::default(),
            confirmers: Default::default(),
            origins: Default::default(),
            failed: Default::default(),
            completing: false,
            spot_secret: None,
            spot_draw: std::sync::OnceLock::new(),
            strategy_state: Default::default(),
            confirming: Default::default(),
            to_confirm: VecDeque::new(),
            disputed: Default::default(),
            config,
        };
        let keys: Vec<EvalKey> = run.keys().filter(|key| !run.done.contains_key(key)).collect();
        for key in keys {
            run.queued.insert(key);
            run.pending.push_back(key);
        }
        run
    }

    /// Who produced a result: the worker that sent it, or for a copy of an earlier generation's result
    /// the worker that sent the original (when known); `None` for the coordinator's own results.
    pub fn producer_of(&self, key: &EvalKey) -> Option<&str> {
        match self.producers.get(key).map(String::as_str) {
            Some(REUSED) => self.origins.get(key).map(String::as_str),
            Some(VERIFIER) | None => None,
            Some(worker) => Some(worker),
        }
    }

    /// Every evaluation of the generation, in population order then scenario order.
    pub fn keys(&self) -> impl Iterator<Item = EvalKey> + '_ {
        self.genomes.iter().flat_map(move |(genome, _)| self.keys_of(*genome))
    }

    /// The evaluations of one of the generation's genomes, in scenario order.
    pub fn keys_of(&self, genome: GenomeId) -> impl Iterator<Item = EvalKey> + use<> {
        (0..self.scenario_count(genome.index() as usize)).map(move |scenario| EvalKey { genome, scenario })
    }

    /// Evaluations in a generation.
    pub fn task_count(&self) -> usize {
        self.tasks
    }

    /// How many scenarios the genome at `position` is evaluated on.
    fn scenario_count(&self, position: usize) -> u32 {
        self.config.scenario_count(self.raced[position])
    }

    /// Whether the genomes that decide are final: racing is off, or its race is settled.
    pub fn is_race_settled(&self) -> bool {
        self.config.racing.is_off() || self.race_settled
    }

    /// Which genomes are raced, by position.
    pub fn raced(&self) -> &[bool] {
        &self.raced
    }

    /// Races exactly the genomes `raced` marks (by position): a genome that joins takes the results kept
    /// aside for it and has the others queued, one that leaves puts its extra results aside. Returns what
    /// the database must be told so that it holds exactly the generation's evaluations.
    pub fn set_raced(&mut self, raced: Vec<bool>) -> RaceWrites {
        let k = self.config.scenarios_per_genome;
        let extra = self.config.racing.extra_scenarios();
        let mut writes = RaceWrites::default();
        for (position, &now) in raced.iter().enumerate() {
            if now == self.raced[position] {
                continue;
            }
            let genome = self.genomes[position].0;
            let keys = (k..k + extra).map(|scenario| EvalKey { genome, scenario });
            if now {
                for key in keys {
                    match self.spare.remove(&key) {
                        Some(spare) => {
                            self.done.insert(key, spare.metrics);
                            if !spare.stored {
                                self.producers.insert(key, REUSED.to_owned());
                                writes.rows.push(crate::store::EvaluationRow {
                                    genome_id: genome,
                                    scenario_index: key.scenario,
                                    scenario_hash: self.scenarios[key.scenario as usize].hash.clone(),
                                    metrics: spare.metrics,
                                    worker_id: REUSED.to_owned(),
                                    attempt: 0,
                                });
                            }
                        }
                        None => {
                            if self.queued.insert(key) {
                                self.pending.push_back(key);
                            }
                        }
                    }
                }
                self.tasks += extra as usize;
            } else {
                // Kept aside as a copy: what the genome's stored evaluations and fitness say must agree.
                for key in keys {
                    if let Some(metrics) = self.done.remove(&key) {
                        self.spare.insert(key, Spare { metrics, stored: false });
                        writes.discarded.push((genome, key.scenario));
                    }
                }
                self.tasks -= extra as usize;
            }
        }
        self.raced = raced;
        writes
    }

    /// Every genome's fitness, in population order: the run's aggregate (by default the mean) of its
    /// results (K, or K + the extra ones when raced), all of which must be known. Computed once per use
    /// and passed on, since a generation of many genomes costs a hash lookup per result.
    pub fn fitness(&self) -> Vec<(GenomeId, f64)> {
        let mut results = Vec::with_capacity(self.config.scenario_count(true) as usize);
        self.genomes
            .iter()
            .enumerate()
            .map(|(position, &(genome, _))| {
                results.clear();
                results.extend(
                    (0..self.scenario_count(position)).map(|scenario| self.done[&EvalKey { genome, scenario }].fitness),
                );
                (genome, self.config.fitness_aggregate.of(&mut results))
            })
            .collect()
    }

    /// The generation's members as a strategy is told them, in population order: genes, `fitness` (from
    /// [`Self::fitness`]), the mean of each metric over the genome's results and the share of them
    /// aborted.
    pub fn parents(&self, fitness: &[(GenomeId, f64)]) -> Vec<Parent> {
        self.genomes
            .iter()
            .enumerate()
            .zip(fitness)
            .map(|((position, &(id, genome)), &(_, fitness))| {
                let k = self.scenario_count(position);
                let mut sums = [0.0; METRIC_NAMES.len()];
                let mut aborted = 0u32;
                for scenario in 0..k {
                    let metrics = &self.done[&EvalKey { genome: id, scenario }];
                    for (sum, value) in sums.iter_mut().zip(metrics.numbers()) {
                        *sum += value;
                    }
                    aborted += u32::from(metrics.stop == StopReason::Aborted);
                }
                Parent {
                    id,
                    genome,
                    fitness,
                    means: sums.map(|sum| sum / f64::from(k)),
                    aborted: f64::from(aborted) / f64::from(k),
                }
            })
            .collect()
    }

    /// Whether every evaluation of the generation has a result.
    pub fn is_complete(&self) -> bool {
        self.done.len() == self.task_count()
    }

    /// Whether `key` is an evaluation of this generation.
    pub fn contains(&self, key: EvalKey) -> bool {
        self.genome(key.genome).is_some() && key.scenario < self.scenario_count(key.genome.index() as usize)
    }

    /// The genes of one of the generation's genomes.
    pub fn genome(&self, id: GenomeId) -> Option<&Genome> {
        self.genomes.get(id.index() as usize).filter(|(g, _)| *g == id).map(|(_, genome)| genome)
    }

    /// Whether an answer to a request for confirmation may still come: one was asked for less than
    /// `patience` ago.
    pub fn awaiting_confirmations(&self, now: Instant, patience: std::time::Duration) -> bool {
        self.confirming.values().any(|c| now.duration_since(c.asked) < patience)
    }

    /// Whether `worker_id` reported that it cannot evaluate `key`.
    pub fn failed_on_worker(&self, key: EvalKey, worker_id: &str) -> bool {
        self.failed.get(&key).is_some_and(|f| f.workers.iter().any(|w| w == worker_id))
    }

    /// Evaluations waiting to be leased.
    pub fn pending_len(&self) -> usize {
        self.pending.len()
    }

    /// The next evaluation to lease that has no result yet.
    pub fn pop_pending(&mut self) -> Option<EvalKey> {
        while let Some(key) = self.pending.pop_front() {
            self.queued.remove(&key);
            // An extra evaluation of a genome that left the race is no longer wanted.
            if !self.done.contains_key(&key) && self.contains(key) {
                return Some(key);
            }
        }
        None
    }

    /// Puts an evaluation back at the front of the queue, unless it has a result, is queued already or is
    /// not part of this generation.
    pub fn requeue_front(&mut self, key: EvalKey) {
        if !self.done.contains_key(&key) && self.contains(key) && self.queued.insert(key) {
            self.pending.push_front(key);
        }
    }
}

/// Evaluations handed to one worker.
#[derive(Debug)]
pub(super) struct Lease {
    pub worker_id: String,
    pub tasks: Vec<(RunId, EvalKey)>,
    pub granted: Instant,
    pub expires: Instant,
    /// It ended without its results (its tasks were re-queued); it is kept a while so that a late result
    /// is still recognised.
    pub expired: bool,
    /// When its worker submitted results on it (`None` until then).
    pub delivered_at: Option<Instant>,
}

impl Lease {
    /// Neither expired nor delivered: its worker is still expected to answer it.
    pub fn is_open(&self) -> bool {
        !self.expired && self.delivered_at.is_none()
    }

    /// The run of each of the lease's tasks, after checking that `keys` are tasks of the lease named once
    /// each: the one check of what a worker sends back on a lease. `field` prefixes the error and `within`
    /// says where a key may not appear twice.
    pub fn checked_tasks(
        &self,
        lease_id: &str,
        keys: impl IntoIterator<Item = EvalKey>,
        field: &str,
        within: &str,
    ) -> Result<KeyMap<RunId>> {
        let leased: KeyMap<RunId> = self.tasks.iter().map(|(run, key)| (*key, *run)).collect();
        let mut seen = KeySet::default();
        for key in keys {
            if !leased.contains_key(&key) {
                return Err(CoordinatorError::InvalidArgument(format!(
                    "{field}genome {} scenario {} is not part of lease {lease_id}",
                    key.genome, key.scenario
                )));
            }
            if !seen.insert(key) {
                return Err(CoordinatorError::InvalidArgument(format!(
                    "{field}genome {} scenario {} appears twice{within}",
                    key.genome, key.scenario
                )));
            }
        }
        Ok(leased)
    }
}

/// A registered worker.
#[derive(Debug)]
pub(super) struct WorkerSeen {
    pub threads: u32,
    /// Last lease, heartbeat or submission; `None` until the first call after a coordinator start.
    pub last_seen: Option<Instant>,
    /// Registration, or the coordinator's start for workers loaded from the database.
    pub since: Instant,
    /// What its calls must present; `None` for workers loaded from the database (registered with a
    /// previous coordinator, whose secrets were never stored).
    pub secret: Option<SessionSecret>,
    /// Leases of this worker that ended without its results (expired, or finished by another worker)
    /// since it last delivered something new: each halves its next leases.
    pub strikes: u32,
    /// After [`MAX_STRIKES`], no leases until then.
    pub benched_until: Option<Instant>,
    /// Why it may not work for this coordinator any more (a result its verification contradicted).
    pub quarantined: Option<String>,
    /// Its client certificate's subject, under mutual TLS.
    pub certificate: Option<String>,
    /// The name it registered with (by default its host name).
    pub name: String,
    /// It has delivered new results in this session: until then its declared threads are not believed.
    pub proven: bool,
    /// Results of it accepted in this coordinator session (new ones, not duplicates).
    pub accepted: u64,
    /// Who registered it, for admission: its client certificate, else its address.
    pub client: String,
    /// It ended its session ([`crate::scheduler::Scheduler::leave`]): its calls are refused, and it
    /// counts in no fair share.
    pub left: bool,
    /// Its results confirmed in this session, by the coordinator or another worker (one contradicted
    /// result quarantines it, so this is a streak): the longer, the fewer of its results are checked
    /// ([`super::verify::check_chance`]).
    pub confirmed_streak: u32,
}

impl WorkerSeen {
    /// Its weight in fair shares: the threads it declares once it has delivered, one until then, so that
    /// a worker declaring many threads cannot take most of a generation before it has shown any work.
    pub fn share_weight(&self) -> u64 {
        if self.proven { u64::from(self.threads.max(1)) } else { 1 }
    }

    /// Whether it may still work for this coordinator: not quarantined, and heard from within `timeout`.
    pub fn is_live(&self, now: Instant, timeout: std::time::Duration) -> bool {
        !self.left && self.quarantined.is_none() && now.duration_since(self.last_heard()) <= timeout
    }

    /// When it was last heard from (its registration, or the coordinator's start, if never since).
    pub fn last_heard(&self) -> Instant {
        self.last_seen.unwrap_or(self.since)
    }
}

/// Strikes after which a worker gets no leases for a while.
pub(super) const MAX_STRIKES: u32 = 3;

impl WorkerSeen {
    /// A worker as registered (or as loaded at start-up, `last_seen` unknown).
    pub fn new(name: &str, threads: u32, last_seen: Option<Instant>, secret: Option<SessionSecret>) -> WorkerSeen {
        WorkerSeen {
            name: name.to_owned(),
            threads,
            last_seen,
            since: Instant::now(),
            secret,
            strikes: 0,
            benched_until: None,
            quarantined: None,
            certificate: None,
            proven: false,
            accepted: 0,
            confirmed_streak: 0,
            client: String::new(),
            left: false,
        }
    }
}

/// Everything behind the scheduler's lock.
#[derive(Debug, Default)]
pub(super) struct State {
    pub runs: BTreeMap<RunId, RunState>,
    pub leases: HashMap<String, Lease>,
    /// The open leases ([`Lease::is_open`]) by grant time and id, oldest first. Most of `leases` are
    /// ended ones kept to recognise late results — tens of thousands under a thousand workers — so what
    /// looks for open ones, on every long poll (stragglers) and every reaper round, walks this instead.
    pub open_leases: BTreeSet<(Instant, String)>,
    /// Registered workers (versions were checked at registration).
    pub workers: HashMap<String, WorkerSeen>,
    /// Round-robin position over runs, for fairness.
    pub cursor: RunId,
    /// Seconds from grant to submission of recent leases (exponentially smoothed): what a normal lease
    /// takes, against which stragglers are judged.
    pub lease_seconds: Option<f64>,
    /// Client certificate subjects of quarantined workers: they may not register again.
    pub quarantined_certificates: HashSet<String>,
    /// The certificate subject each worker name registered with first, when names are bound to
    /// certificates ([`crate::scheduler::SchedulerConfig::bind_worker_names`]).
    pub name_certificates: HashMap<String, String>,
    /// Registrations so far in this coordinator session (numbers worker ids).
    pub registrations: u64,
    /// Workers in a lease call now, with how many such calls each has open.
    pub waiting: HashMap<String, u32>,
}

impl State {
    /// Records a granted lease, open.
    pub fn grant(&mut self, id: String, lease: Lease) {
        self.open_leases.insert((lease.granted, id.clone()));
        self.leases.insert(id, lease);
    }

    /// Takes a lease that was delivered, expired or given back off the open ones (if it is still among
    /// them: closing twice is harmless).
    pub fn close(&mut self, id: &str, granted: Instant) {
        self.open_leases.remove(&(granted, id.to_owned()));
    }

    /// The open leases, oldest first, with their ids.
    pub fn open(&self) -> impl Iterator<Item = (&str, &Lease)> {
        self.open_leases.iter().filter_map(|(_, id)| self.leases.get_key_value(id).map(|(id, l)| (id.as_str(), l)))
    }

    /// Checks the caller is a registered worker proving its identity with its session secret, and
    /// records that it is alive. Ownership is decided by the secret, never by an id the client names.
    pub fn check_worker(&mut self, caller: &WorkerSession) -> Result<()> {
        self.check_session(caller)?;
        let id = &caller.worker_id;
        let worker = self.workers.get_mut(id).ok_or_else(|| unknown_worker(id))?;
        worker.last_seen = Some(Instant::now());
        match &worker.quarantined {
            Some(reason) => Err(CoordinatorError::PermissionDenied(format!("worker {id:?} is quarantined: {reason}"))),
            None => Ok(()),
        }
    }

    /// Checks the caller's session secret (and that the session has not ended), without recording a call.
    pub fn check_session(&self, caller: &WorkerSession) -> Result<()> {
        let id = &caller.worker_id;
        let worker = self.workers.get(id).filter(|w| !w.left).ok_or_else(|| unknown_worker(id))?;
        match &worker.secret {
            Some(secret) if secret.matches(&caller.secret) => Ok(()),
            // Loaded from the database after a restart: its session ended with the previous coordinator.
            None => Err(CoordinatorError::Unauthenticated(format!(
                "worker {id:?} registered with a previous coordinator; register again"
            ))),
            Some(_) => Err(CoordinatorError::Unauthenticated(format!(
                "the session secret is not worker {id:?}'s; register to get your own"
            ))),
        }
    }

    /// The lease `lease_id` if it exists and belongs to `worker_id`: the one ownership check.
    pub fn owned_lease(&self, worker_id: &str, lease_id: &str) -> Result<&Lease> {
        let lease = self
            .leases
            .get(lease_id)
            .ok_or_else(|| CoordinatorError::NotFound(format!("unknown lease id {lease_id:?}")))?;
        if lease.worker_id != worker_id {
            return Err(CoordinatorError::PermissionDenied(format!("lease {lease_id} belongs to another worker")));
        }
        Ok(lease)
    }
}

fn unknown_worker(id: &str) -> CoordinatorError {
    CoordinatorError::NotFound(format!("unknown worker id {id:?}; register first"))
}
