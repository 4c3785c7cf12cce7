//! The coordinator's in-memory state: runs' current generations, pending evaluations, leases.
//!
//! * `state` — what is kept behind the one lock;
//! * `lease` — leases, fair share, backup copies for stragglers, heartbeats, releases, the reaper;
//! * `submit` — checking and storing results, comparing duplicates;
//! * `verify` — the coordinator's own re-evaluation of the results that matter, quarantine;
//! * `race` — which genomes are evaluated on more noise seeds before they decide anything;
//! * `advance` — completing a generation and starting the next, with reuse of known results;
//! * `validate` — choosing a finished run's reported adapter on scenarios the GA never saw.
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

mod advance;
mod lease;
mod race;
mod state;
mod submit;
#[cfg(test)]
mod tests;
mod validate;
mod verify;

use std::collections::HashMap;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use evoadapt_sim::{Genome, Metrics};
use tokio::sync::{Notify, watch};

use crate::stop::Stopper;
use evoadapt_proto::auth::SessionSecret;

use crate::campaign::CampaignSpec;
use crate::error::{CoordinatorError, Result};
use crate::limits::{MAX_VERSION_BYTES, MAX_WORKER_NAME_BYTES, MAX_WORKER_THREADS};
use crate::model::{EvalKey, KeyMap, RunId, RunStatus, WorkerStatus, cannot_continue};
use crate::store::{LoadedRun, NewCampaign, NewRun, Store, WriteConnection, WriteOp, WriterHandle, writer};
use advance::{generation_rows, members, scenario_rows};
pub use lease::TaskFailure;
pub use state::ScenarioSlot;
use state::{RunState, State, WorkerSeen, generation_scenarios};
pub use submit::validate_metrics;

/// A worker silent for this many lease timeouts (and holding no lease) is forgotten; it registers again
/// if it comes back.
pub const WORKER_IDLE_TIMEOUTS: u32 = 20;

/// A record as stored JSON.
fn json<T: serde::Serialize>(value: &T) -> Result<String> {
    serde_json::to_string(value).map_err(|e| CoordinatorError::InvalidConfig(e.to_string()))
}

/// Everything a new campaign needs before it is written: computed first, so that a campaign whose runs
/// or scenarios cannot be built is refused whole and nothing of it is stored.
struct CampaignPlan {
    configs: Vec<crate::campaign::RunConfig>,
    runs: Vec<NewRun>,
    /// Each run's generation-0 scenarios.
    scenarios: Vec<Vec<ScenarioSlot>>,
    /// Each run's generation 0, as its strategy asked for it.
    generations: Vec<crate::strategy::Asked>,
}

fn plan_campaign(spec: &CampaignSpec) -> Result<CampaignPlan> {
    let configs = spec.expand()?;
    let runs = configs
        .iter()
        .map(|c| {
            Ok(NewRun {
                seed: c.seed,
                path_index: c.path_index,
                variant_index: c.variant_index,
                config_json: json(c)?,
                sim_version: c.sim_version.clone(),
            })
        })
        .collect::<Result<Vec<_>>>()?;
    let scenarios = configs.iter().map(|c| generation_scenarios(c, 0)).collect::<Result<_>>()?;
    let generations = configs.iter().map(crate::strategy::first_generation).collect();
    Ok(CampaignPlan { configs, runs, scenarios, generations })
}

/// Checks a campaign exactly as [`Scheduler::create_campaign`] does before it writes anything.
pub fn validate_campaign(spec: &CampaignSpec) -> Result<()> {
    plan_campaign(spec).map(drop)
}

/// Who makes a worker call: the readable id and the session secret that proves it (`Debug` redacts the
/// secret).
#[derive(Debug, Clone)]
pub struct WorkerSession {
    /// The worker's id, for people and logs.
    pub worker_id: String,
    /// The secret `register` handed out.
    pub secret: SessionSecret,
}

/// A leased evaluation, as handed to a worker.
#[derive(Debug, Clone)]
pub struct LeasedTask {
    /// The evaluation.
    pub key: EvalKey,
    /// Content hash of its scenario.
    pub scenario_hash: String,
    /// The genome's genes.
    pub genome: Genome,
}

/// How many evaluations a worker asks for in one lease.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LeaseSize {
    /// At most this many (and at most the coordinator's `max_lease_tasks`; at least one).
    pub most: u32,
    /// The fewest worth a round trip to the worker. The fair share, which leaves work for the other
    /// workers, does not cut a lease below this (though fewer may be pending): when evaluations take less
    /// time than the call that carries them, dividing a generation among all workers only multiplies the
    /// calls — at a thousand workers, leases of four evaluations cost two thirds of the throughput.
    pub worth: u32,
}

impl LeaseSize {
    /// Up to `most` evaluations, as few as the fair share says.
    pub fn up_to(most: u32) -> LeaseSize {
        LeaseSize { most, worth: 0 }
    }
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
    /// The evaluation.
    pub key: EvalKey,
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
    /// Longest a lease may live, heartbeats or not: a worker that heartbeats but never submits loses its
    /// lease then.
    pub max_lease_age: Duration,
    /// Under mutual TLS: a worker name, once registered with a client certificate, may register again
    /// only with a certificate of the same subject (and registering needs a certificate at all).
    pub bind_worker_names: bool,
}

/// The shared coordinator core used by both gRPC services.
#[derive(Debug)]
pub struct Scheduler {
    state: Mutex<State>,
    store: Store,
    writer: WriterHandle,
    config: SchedulerConfig,
    work_available: Notify,
    progress: watch::Sender<u64>,
    /// Random per process start, so lease ids of a previous coordinator are never mistaken for current ones.
    epoch: u64,
    /// The coordinator's stop signal.
    stopper: Stopper,
    /// Results the coordinator evaluated itself to confirm them.
    verified: std::sync::atomic::AtomicU64,
    /// Results other workers confirmed.
    cross_checked: std::sync::atomic::AtomicU64,
}

impl Scheduler {
    /// Builds the scheduler from the database and starts the writer on `connection`, the database's one
    /// write connection. A failed write stops the coordinator through `stopper`.
    pub async fn resume(
        store: Store,
        connection: WriteConnection,
        config: SchedulerConfig,
        stopper: Stopper,
    ) -> Result<Arc<Scheduler>> {
        let writer = writer::spawn(connection, stopper.clone());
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
            stopper,
            verified: std::sync::atomic::AtomicU64::new(0),
            cross_checked: std::sync::atomic::AtomicU64::new(0),
        });
        let loaded = store.load_unfinished().await?;
        let other_simulators = store.unfinished_of_other_simulators().await?;
        let run_ids: Vec<RunId> = loaded.iter().map(|run| run.run_id).collect();
        let workers = store.workers().await?;
        let quarantined_certificates = store.quarantined_certificates().await?;
        {
            let mut state = scheduler.lock();
            // Workers registered with another protocol or simulator version must register again.
            for worker in workers.into_iter().filter(|w| {
                w.protocol_version == evoadapt_proto::PROTOCOL_VERSION && w.sim_version == evoadapt_sim::SIM_VERSION
            }) {
                if let Some(subject) = &worker.certificate_subject {
                    state.name_certificates.entry(worker.name.clone()).or_insert_with(|| subject.clone());
                }
                let mut seen = WorkerSeen::new(&worker.name, worker.threads, None, None);
                seen.certificate = worker.certificate_subject;
                state.workers.insert(worker.id, seen);
            }
            state.quarantined_certificates.extend(quarantined_certificates);
            let mut resumed = 0usize;
            for run in loaded {
                scheduler.install(&mut state, run.run_id, Self::loaded_state(run)?);
                resumed += 1;
            }
            // A run is evaluated by one simulator from start to end, or its results would mix two scorings
            // of the same genome; one begun by another version stays as it is, paused, for the release
            // that started it.
            let mut held = Vec::new();
            for (run_id, status, sim_version) in other_simulators {
                // Info, not a warning: whoever acts on the run (`evolve`, `resume`) is told as an error.
                tracing::info!(run = %run_id, reason = %cannot_continue(run_id, &sim_version), "run held");
                if status == RunStatus::Running {
                    held.push(WriteOp::SetStatus { run_id, status: RunStatus::Paused });
                }
            }
            if resumed > 0 {
                tracing::info!(runs = resumed, "resumed unfinished runs from the database");
            }
            if !held.is_empty() {
                scheduler.writer.queue(held);
            }
        }
        // A crash between a generation's last result and its completion leaves it complete here.
        scheduler
            .spawn_completions(run_ids)
            .await
            .map_err(|e| CoordinatorError::Server(format!("completing a generation failed: {e}")))?;
        Ok(scheduler)
    }

    fn lock(&self) -> MutexGuard<'_, State> {
        // A panic while holding the lock would be a bug; the state is still the best we have.
        self.state.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
    }

    /// The coordinator's stop signal (streams end when it fires).
    pub fn stopper(&self) -> &Stopper {
        &self.stopper
    }

    /// The store (for read queries).
    pub fn store(&self) -> &Store {
        &self.store
    }

    /// Subscribes to progress: the value changes whenever a generation completes or a status changes.
    pub fn subscribe(&self) -> watch::Receiver<u64> {
        self.progress.subscribe()
    }

    /// Whether no run of the campaign can change any more: all finished, cancelled or failed (a run leaves
    /// memory when it finishes). Cheap, from memory, for watchers deciding whether to look now.
    pub fn campaign_settled(&self, campaign_id: i64) -> bool {
        !self.lock().runs.values().any(|r| r.campaign_id == campaign_id && !r.status.is_final())
    }

    fn bump_progress(&self) {
        self.progress.send_modify(|v| *v += 1);
    }

    fn loaded_state(run: LoadedRun) -> Result<RunState> {
        let scenarios = generation_scenarios(&run.config, run.generation)?;
        let done = run.evaluations.iter().map(|e| (e.key(), e.metrics)).collect();
        let mut state =
            RunState::new(run.campaign_id, run.config, run.status, run.generation, run.genomes, scenarios, done);
        // Results on extra scenarios come from the database here: the race takes them back without
        // writing them again (`race`).
        state.spare.values_mut().for_each(|spare| spare.stored = true);
        state.attempts = run.evaluations.iter().map(|e| (e.key(), e.attempt)).collect();
        state.producers = run.evaluations.iter().map(|e| (e.key(), e.worker_id.clone())).collect();
        let key = |genome: crate::model::GenomeId, scenario: u32| EvalKey { genome, scenario };
        state.confirmed = run.confirmed.iter().map(|(genome, scenario, _)| key(*genome, *scenario)).collect();
        state.verified =
            run.confirmed.iter().filter(|c| c.2).map(|(genome, scenario, _)| key(*genome, *scenario)).collect();
        state.spot_secret = run.spot_check_secret.map(verify::SpotSecret::from_stored);
        state.strategy_state = crate::strategy::StrategyState::from_stored(run.strategy_state.as_deref())?;
        Ok(state)
    }

    fn install(&self, state: &mut State, run_id: RunId, run: RunState) {
        state.runs.insert(run_id, run);
        self.work_available.notify_waiters();
    }

    /// Creates a campaign: validates, stores it with every run's generation 0, and starts scheduling.
    pub async fn create_campaign(&self, spec: &CampaignSpec) -> Result<(i64, Vec<RunId>)> {
        let CampaignPlan { configs, runs, scenarios, generations: asked } = plan_campaign(spec)?;
        let states: Vec<_> = asked.iter().map(|a| a.state.clone()).collect();
        let scenario_json: Vec<Vec<(String, String)>> = scenarios.iter().map(|s| scenario_rows(s)).collect();
        let spot_secret = verify::SpotSecret::generate()?;
        let (campaign_id, generations) = self
            .writer
            .create_campaign(NewCampaign {
                name: spec.name.clone(),
                spec_json: json(spec)?,
                spot_check_secret: spot_secret.expose().to_owned(),
                runs,
                generation_zero: Box::new(move |run_id, i| {
                    generation_rows(run_id, 0, &asked[i].offspring, scenario_json[i].clone(), &asked[i].state)
                }),
            })
            .await?;
        let run_ids: Vec<RunId> = generations.iter().map(|g| g.run_id).collect();
        {
            let mut state = self.lock();
            for (((rows, config), scenarios), strategy_state) in
                generations.iter().zip(configs).zip(scenarios).zip(states)
            {
                let mut run = RunState::new(
                    campaign_id,
                    config,
                    RunStatus::Running,
                    0,
                    members(rows),
                    scenarios,
                    KeyMap::default(),
                );
                run.spot_secret = Some(spot_secret.clone());
                run.strategy_state = strategy_state;
                self.install(&mut state, rows.run_id, run);
            }
        }
        self.bump_progress();
        Ok((campaign_id, run_ids))
    }

    /// Registers a worker after checking its versions; returns its id and session secret.
    /// Every worker this coordinator knows, by id, with what its memory holds of them.
    pub fn workers(&self) -> Vec<WorkerStatus> {
        let state = self.lock();
        let now = Instant::now();
        let mut leases: HashMap<&str, u32> = HashMap::new();
        for lease in state.leases.values().filter(|l| l.is_open()) {
            *leases.entry(lease.worker_id.as_str()).or_default() += 1;
        }
        let mut workers: Vec<WorkerStatus> = state
            .workers
            .iter()
            .map(|(id, w)| WorkerStatus {
                id: id.clone(),
                name: w.name.clone(),
                threads: w.threads,
                certificate_subject: w.certificate.clone(),
                last_seen_s: w.last_seen.map(|t| now.duration_since(t).as_secs_f64()),
                registered_s: Some(now.duration_since(w.since).as_secs_f64()),
                leases: leases.get(id.as_str()).copied().unwrap_or(0),
                accepted: Some(w.accepted),
                quarantined: w.quarantined.clone(),
            })
            .collect();
        workers.sort_by(|a, b| a.id.cmp(&b.id));
        workers
    }

    /// Registers a worker; `certificate` is the subject of the client certificate it connected with, under
    /// mutual TLS. A certificate of a quarantined worker is refused, and so, with
    /// [`SchedulerConfig::bind_worker_names`], is a name first registered with another certificate.
    ///
    /// Admission: `address` (the connection's peer) or, under mutual TLS, the certificate names the
    /// client; a client holding [`MAX_UNPROVEN_SESSIONS_PER_CLIENT`](crate::limits::MAX_UNPROVEN_SESSIONS_PER_CLIENT) sessions that have not delivered is
    /// refused, and a full table makes room by forgetting the longest-idle such session of anyone that
    /// holds no lease ([`MAX_REGISTERED_WORKERS`](crate::limits::MAX_REGISTERED_WORKERS)). Free text is bounded before anything is kept.
    pub async fn register(
        &self,
        name: &str,
        threads: u32,
        protocol: &str,
        sim: &str,
        certificate: Option<&str>,
        address: Option<std::net::IpAddr>,
    ) -> Result<WorkerSession> {
        for (field, value, most) in [
            ("name", name, MAX_WORKER_NAME_BYTES),
            ("protocol_version", protocol, MAX_VERSION_BYTES),
            ("sim_version", sim, MAX_VERSION_BYTES),
        ] {
            if value.len() > most {
                return Err(CoordinatorError::InvalidArgument(format!(
                    "{field} is {} bytes; at most {most} are accepted",
                    value.len()
                )));
            }
        }
        if threads == 0 || threads > MAX_WORKER_THREADS {
            return Err(CoordinatorError::InvalidArgument(format!(
                "threads must lie in 1..={MAX_WORKER_THREADS}, got {threads}"
            )));
        }
        if protocol != evoadapt_proto::PROTOCOL_VERSION || sim != evoadapt_sim::SIM_VERSION {
            return Err(CoordinatorError::FailedPrecondition(format!(
                "version mismatch: this coordinator speaks protocol {} with simulator {}, the worker has protocol {protocol:?} with simulator {sim:?}; run the same evoadapt release on both",
                evoadapt_proto::PROTOCOL_VERSION,
                evoadapt_sim::SIM_VERSION
            )));
        }
        let client = match (certificate, address) {
            (Some(subject), _) => format!("certificate {subject}"),
            (None, Some(address)) => format!("address {address}"),
            (None, None) => "unknown".to_owned(),
        };
        let (commit, id) = {
            let mut state = self.lock();
            self.admit(&mut state, &client)?;
            if let Some(subject) = certificate
                && state.quarantined_certificates.contains(subject)
            {
                return Err(CoordinatorError::PermissionDenied(format!(
                    "the client certificate {subject:?} belongs to a quarantined worker"
                )));
            }
            if self.config.bind_worker_names {
                let subject = certificate.ok_or_else(|| {
                    CoordinatorError::Unauthenticated(
                        "this coordinator binds worker names to client certificates; connect with mutual TLS".into(),
                    )
                })?;
                match state.name_certificates.get(name) {
                    Some(bound) if bound != subject => {
                        return Err(CoordinatorError::PermissionDenied(format!(
                            "worker name {name:?} is bound to another client certificate ({bound:?}, not {subject:?})"
                        )));
                    }
                    Some(_) => {}
                    None => {
                        state.name_certificates.insert(name.to_owned(), subject.to_owned());
                    }
                }
            }
            // Numbered by registrations, never by the table's size, which shrinks as workers are forgotten:
            // a number used twice would give a new session a live worker's id.
            state.registrations += 1;
            let id =
                format!("w{:016x}", evoadapt_sim::rng::derive_indexed_seed(self.epoch, "worker", state.registrations));
            let secret = SessionSecret::generate()
                .map_err(|e| CoordinatorError::Server(format!("the OS random source failed: {e}")))?;
            let mut seen = WorkerSeen::new(name, threads, Some(Instant::now()), Some(secret.clone()));
            seen.certificate = certificate.map(str::to_owned);
            seen.client = client;
            state.workers.insert(id.clone(), seen);
            let op = WriteOp::RegisterWorker {
                id: id.clone(),
                name: name.to_owned(),
                threads,
                protocol_version: protocol.to_owned(),
                sim_version: sim.to_owned(),
                certificate_subject: certificate.map(str::to_owned),
            };
            (self.writer.send(vec![op]), WorkerSession { worker_id: id, secret })
        };
        WriterHandle::committed(commit).await?;
        Ok(id)
    }

    /// Pauses, resumes or cancels a run.
    pub async fn set_status(&self, run_id: RunId, wanted: RunStatus) -> Result<()> {
        let stored = self.store.get_run(run_id).await?;
        if wanted == RunStatus::Running && !stored.status.is_final() && stored.sim_version != evoadapt_sim::SIM_VERSION
        {
            return Err(CoordinatorError::FailedPrecondition(cannot_continue(run_id, &stored.sim_version)));
        }
        let current = stored.status;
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
            self.writer.send(vec![WriteOp::SetStatus { run_id, status: wanted }])
        };
        WriterHandle::committed(commit).await?;
        self.bump_progress();
        Ok(())
    }

    /// How many results this coordinator has evaluated itself to confirm them since it started.
    pub fn verified_count(&self) -> u64 {
        self.verified.load(std::sync::atomic::Ordering::Relaxed)
    }

    /// How many results other workers have confirmed since it started.
    pub fn cross_checked_count(&self) -> u64 {
        self.cross_checked.load(std::sync::atomic::Ordering::Relaxed)
    }

    /// Waits until every queued write is committed (used at shutdown and by tests).
    pub async fn flush(&self) -> Result<()> {
        self.writer.flush().await
    }

    /// Commits every queued write and checkpoints the WAL into the database file (at a clean stop).
    pub async fn checkpoint(&self) -> Result<()> {
        self.writer.checkpoint().await
    }
}
