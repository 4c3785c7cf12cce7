//! `evoadapt-worker`: a stateless evaluation client.
//!
//! It registers with a coordinator (which refuses other protocol or simulator versions), then loops: lease
//! a batch sized to keep its threads busy for ten round trips to the coordinator, between a tenth of a
//! second and [`WorkerConfig::batch_seconds`] (half a second by default), evaluate it on all threads
//! while a heartbeat keeps the lease alive, and submit the metrics in the background while the next batch
//! is evaluated. The next lease is asked for one measured round trip before the current evaluation should
//! end, so that across a slow network the threads do not wait for it; one that will not be evaluated (the
//! worker stops) is handed back. It reconnects with exponential backoff when the coordinator is
//! unreachable or restarts, and on shutdown finishes the batch in hand, submits it, ends its session
//! (which answers its waiting lease request at once) and exits.
//!
//! * `client` — the wire messages of the worker service (the only module that touches them);
//! * `lease` — a lease's tasks and scenarios, the values `client` makes from the wire;
//! * `evaluate` — a lease's evaluation on all threads.
//!
//! # What this crate must never do
//! It keeps no state between leases (every lease carries its scenarios), never writes a file, and never
//! holds a result longer than [`LATE_DELIVERY_LEASES`] lease timeouts: a result that cannot be delivered
//! by then is dropped, because the coordinator has re-leased the work and soon forgets the lease.

mod client;
mod evaluate;
mod lease;

use std::future::Future;
use std::sync::Arc;
use std::sync::atomic::AtomicUsize;
use std::time::{Duration, Instant};

use tokio::sync::watch;
use tokio::task::JoinHandle;
use tonic::Code;
use tonic::transport::Endpoint;

use client::{Client, Session};
pub use evaluate::EvaluationError;
use lease::Lease;

/// How many evaluations a lease request asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LeaseSize {
    /// At most this many.
    pub most: u32,
    /// The fewest worth the round trip (see [`tasks_per_round_trip`]); the coordinator's fair share does
    /// not cut a lease below it.
    pub worth: u32,
}

/// Most tasks per thread in one lease.
const MAX_TASKS_PER_THREAD: usize = 2048;

/// Tasks that keep `threads` threads busy for one `round_trip` at `seconds_per_task` each (per thread):
/// the fewest worth a lease. With fewer, the worker waits for calls longer than it evaluates, and the
/// coordinator spends its time on calls instead of results: a thousand single-thread workers sharing a
/// generation of cheap evaluations fairly would get leases of four. Zero until a round trip is measured.
pub fn tasks_per_round_trip(round_trip: Duration, seconds_per_task: f64, threads: usize) -> u32 {
    let per_thread = (round_trip.as_secs_f64() / seconds_per_task.max(1e-9)).ceil();
    ((per_thread as usize).min(MAX_TASKS_PER_THREAD) * threads) as u32
}

/// Worker errors that end the worker (everything else is retried).
#[derive(Debug, thiserror::Error)]
pub enum WorkerError {
    /// The coordinator URL is malformed.
    #[error("invalid coordinator address {url:?}: {reason}")]
    InvalidAddress {
        /// The URL.
        url: String,
        /// Why.
        reason: String,
    },
    /// The coordinator refused this worker (e.g. versions differ).
    #[error("the coordinator refused this worker: {0}")]
    Refused(String),
    /// The configuration is invalid.
    #[error("invalid worker configuration: {0}")]
    InvalidConfig(String),
}

/// Worker configuration.
#[derive(Debug, Clone)]
pub struct WorkerConfig {
    /// The coordinator's URL, e.g. `http://127.0.0.1:50051`.
    pub coordinator: String,
    /// Evaluation threads (default: all cores).
    pub threads: usize,
    /// A name for logs and the workers table.
    pub name: String,
    /// Longest wait between reconnection attempts.
    pub max_backoff: Duration,
    /// The most work to lease per batch, in seconds of evaluation per thread (batches are smaller when
    /// the coordinator is near: ten round trips' worth, at least 0.1 s).
    pub batch_seconds: f64,
    /// The coordinator's bearer token, if it requires one.
    pub token: Option<evoadapt_proto::auth::Token>,
    /// TLS settings for an `https://` coordinator.
    pub tls: evoadapt_proto::tls::ClientTls,
}

impl Default for WorkerConfig {
    fn default() -> Self {
        Self {
            coordinator: "http://127.0.0.1:50051".into(),
            threads: std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1),
            name: "worker".into(),
            max_backoff: Duration::from_secs(10),
            batch_seconds: 0.5,
            token: None,
            tls: evoadapt_proto::tls::ClientTls::default(),
        }
    }
}

impl WorkerConfig {
    /// Checks the settings.
    pub fn validate(&self) -> Result<(), WorkerError> {
        if self.threads == 0 || self.threads > 1024 {
            return Err(WorkerError::InvalidConfig(format!("threads must lie in 1..=1024, got {}", self.threads)));
        }
        if !(self.batch_seconds.is_finite() && self.batch_seconds > 0.0) {
            return Err(WorkerError::InvalidConfig("batch seconds must be > 0".into()));
        }
        evoadapt_proto::tls::endpoint(&self.coordinator, &self.tls)
            .map_err(|e| WorkerError::InvalidAddress { url: self.coordinator.clone(), reason: e.to_string() })?;
        Ok(())
    }
}

/// What a worker did before it stopped.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct WorkerStats {
    /// Evaluations run.
    pub evaluated: u64,
    /// Results the coordinator accepted as new.
    pub accepted: u64,
    /// Results it already had.
    pub duplicates: u64,
    /// Results dropped because they could not be delivered in time.
    pub dropped: u64,
    /// Tasks that could not be evaluated here (reported to the coordinator with their reasons).
    pub failed: u64,
}

/// Live counters a caller can watch (for progress display).
#[derive(Debug, Default)]
pub struct Counters {
    /// Evaluations completed.
    pub evaluated: AtomicUsize,
}

/// Runs a worker until `shutdown` resolves or the coordinator refuses it.
pub async fn run(
    config: WorkerConfig,
    counters: Arc<Counters>,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> Result<WorkerStats, WorkerError> {
    config.validate()?;
    let (stop_tx, stop) = watch::channel(false);
    tokio::spawn(async move {
        shutdown.await;
        let _ = stop_tx.send(true);
    });
    let endpoint = evoadapt_proto::tls::endpoint(&config.coordinator, &config.tls)
        .map_err(|e| WorkerError::InvalidAddress { url: config.coordinator.clone(), reason: e.to_string() })?
        .connect_timeout(Duration::from_secs(3))
        .tcp_nodelay(true);
    let mut worker = Worker {
        backoff: Backoff::new(config.max_backoff),
        config,
        counters,
        stop,
        stats: WorkerStats::default(),
        seconds_per_task: 0.01,
        in_flight: None,
        round_trip: RoundTrip::default(),
    };
    let served = worker.serve(&endpoint).await;
    worker.finish_delivery().await;
    served.map(|()| worker.stats)
}

/// What the worker does next after a step of its loop.
enum Next {
    /// Shutdown was requested.
    Stop,
    /// The coordinator is gone or forgot this worker: register again (after a backoff).
    Reconnect,
}

/// The worker's loop state. Nothing here outlives a lease but the statistics and the batch-size estimate.
struct Worker {
    config: WorkerConfig,
    counters: Arc<Counters>,
    stop: watch::Receiver<bool>,
    stats: WorkerStats,
    backoff: Backoff,
    /// Seconds per evaluation and thread, smoothed; sizes batches to about `batch_seconds` of work.
    seconds_per_task: f64,
    /// The previous lease's delivery and its number of results (at most one is in flight).
    in_flight: Option<(JoinHandle<Delivery>, usize)>,
    /// How long a lease request takes to be answered when there is work.
    round_trip: RoundTrip,
}

/// What a lease request returns.
type Leased = Result<Option<Lease>, tonic::Status>;

/// A lease request's answer, how long it took, and the heartbeat that keeps a granted lease alive until
/// its evaluation starts its own.
struct Fetched {
    leased: Leased,
    took: Duration,
    heartbeat: Option<JoinHandle<()>>,
}

impl Fetched {
    /// The answer; the interim heartbeat stops (the evaluation, or the hand-back, takes over).
    fn into_leased(self) -> Leased {
        if let Some(heartbeat) = self.heartbeat {
            heartbeat.abort();
        }
        self.leased
    }
}

/// A lease request running on its own task: the next lease, asked for ahead of time (or at once).
struct Prefetch {
    task: JoinHandle<Fetched>,
    /// Set when the request goes out (after the lead time).
    sent: Arc<std::sync::atomic::AtomicBool>,
    /// Sends the request now, whatever is left of the lead time.
    now: Arc<tokio::sync::Notify>,
}

impl Prefetch {
    /// Asks for `wanted` tasks after `lead`, or when [`Prefetch::send_now`] is called if that is sooner.
    fn spawn(mut session: Session, wanted: LeaseSize, lead: Duration) -> Prefetch {
        let sent = Arc::new(std::sync::atomic::AtomicBool::new(false));
        let now = Arc::new(tokio::sync::Notify::new());
        let (flag, go) = (sent.clone(), now.clone());
        let task = tokio::spawn(async move {
            tokio::select! {
                () = tokio::time::sleep(lead) => {}
                () = go.notified() => {}
            }
            flag.store(true, std::sync::atomic::Ordering::Release);
            let asked = Instant::now();
            let leased = session.lease(wanted, LONG_POLL).await;
            let took = asked.elapsed();
            let heartbeat = match &leased {
                Ok(Some(lease)) => Some(spawn_heartbeat(session.clone(), lease.id.clone())),
                _ => None,
            };
            Fetched { leased, took, heartbeat }
        });
        Prefetch { task, sent, now }
    }

    /// Sends the request at once: the lead time was estimated from the evaluation's expected length, and
    /// an evaluation that ended sooner must not wait for it.
    fn send_now(&self) {
        // A stored permit: works whether or not the task is already waiting.
        self.now.notify_one();
    }
}

/// A lease holds at least this many round trips of work…
const ROUND_TRIPS_PER_BATCH: f64 = 10.0;
/// …and at least this much (seconds per thread).
const MIN_BATCH_SECONDS: f64 = 0.1;

/// How long a stopping or reconnecting worker waits for the answer to a lease it asked for ahead.
const GIVE_BACK_WAIT: Duration = Duration::from_secs(1);

/// Hands back a lease asked for ahead of time that will not be evaluated (the worker stops or
/// reconnects), so that its tasks go to another worker now instead of when it expires.
async fn give_back(next: Option<Prefetch>, session: &Session) {
    let Some(Prefetch { mut task, sent, .. }) = next else { return };
    if !sent.load(std::sync::atomic::Ordering::Acquire) {
        task.abort();
        return;
    }
    // Asked already: wait briefly for the answer (an unresponsive coordinator lets the lease expire).
    match tokio::time::timeout(GIVE_BACK_WAIT, &mut task).await {
        Ok(Ok(fetched)) => {
            if let Ok(Some(lease)) = fetched.into_leased() {
                hand_back(&lease, session).await;
            }
        }
        Ok(Err(_)) => {}
        Err(_) => task.abort(),
    }
}

/// Hands back a lease that will not be evaluated or whose results will not be submitted; if the
/// coordinator cannot be told, the lease expires instead.
async fn hand_back(lease: &Lease, session: &Session) {
    let request = client::Report::give_back(session, lease);
    if let Err(status) = client::release(session.client.clone(), request, GIVE_BACK_WAIT).await {
        tracing::debug!(code = ?status.code(), "a lease could not be handed back; it will expire");
    }
}

/// The time a lease request takes to come back with work: the smallest of the last few, since a request
/// that waited for work says nothing about the network.
#[derive(Debug, Default)]
struct RoundTrip {
    recent: std::collections::VecDeque<Duration>,
}

impl RoundTrip {
    const KEPT: usize = 8;

    fn observe(&mut self, took: Duration) {
        if self.recent.len() == Self::KEPT {
            self.recent.pop_front();
        }
        self.recent.push_back(took);
    }

    fn estimate(&self) -> Duration {
        self.recent.iter().min().copied().unwrap_or(Duration::ZERO)
    }
}

impl Worker {
    /// Registers and works until stopped; returns an error only when the coordinator refuses the worker.
    async fn serve(&mut self, endpoint: &Endpoint) -> Result<(), WorkerError> {
        while !self.stopping() {
            let mut session = match client::register(endpoint, &self.config).await {
                Ok(session) => session,
                Err(status) if refuses_worker(status.code()) => {
                    return Err(WorkerError::Refused(status.message().to_owned()));
                }
                Err(status) => {
                    tracing::warn!(code = ?status.code(), message = status.message(), "coordinator unreachable; retrying");
                    self.pause().await;
                    continue;
                }
            };
            self.backoff.reset();
            tracing::info!(worker_id = %session.worker_id, threads = self.config.threads, "registered");
            match self.work(&mut session).await {
                Next::Stop => return Ok(()),
                Next::Reconnect => self.pause().await,
            }
        }
        Ok(())
    }

    /// Waits for the delivery in flight, but no longer than the grace period: a coordinator that stopped
    /// answering must not keep a stopping worker alive.
    async fn finish_delivery(&mut self) {
        if let Some((delivery, results)) = self.in_flight.take() {
            match tokio::time::timeout(STOP_GRACE, delivery).await {
                Ok(delivered) => {
                    absorb(&mut self.stats, delivered);
                }
                Err(_) => {
                    tracing::warn!(results, grace = ?STOP_GRACE, "the coordinator did not take the last results in time; dropping them");
                    self.stats.dropped += results as u64;
                }
            }
        }
    }

    /// Stops working for the coordinator: the last results are delivered, then the session ends, which
    /// gives back any lease asked for ahead (granted or not) and answers its request at once — without it,
    /// a stopping worker would wait for its long poll to run out when there is no more work. A
    /// coordinator that does not know the call (an older release) gets the lease handed back instead.
    async fn leave(&mut self, session: &mut Session, next: Option<Prefetch>) -> Next {
        self.finish_delivery().await;
        match session.leave(GIVE_BACK_WAIT).await {
            Ok(()) => {
                if let Some(Prefetch { mut task, .. }) = next {
                    // Answered at once now; its lease, if one was granted, was given back by the leave.
                    match tokio::time::timeout(GIVE_BACK_WAIT, &mut task).await {
                        Ok(Ok(fetched)) => drop(fetched.into_leased()),
                        Ok(Err(_)) => {}
                        Err(_) => task.abort(),
                    }
                }
            }
            Err(status) => {
                tracing::debug!(code = ?status.code(), "the coordinator could not be told this worker leaves");
                give_back(next, session).await;
            }
        }
        Next::Stop
    }

    fn stopping(&self) -> bool {
        *self.stop.borrow()
    }

    /// Waits for the backoff, or less if shutdown is requested meanwhile.
    async fn pause(&mut self) {
        let mut watcher = self.stop.clone();
        tokio::select! {
            _ = tokio::time::sleep(self.backoff.next()) => {}
            _ = watcher.wait_for(|s| *s) => {}
        }
    }

    /// Tasks to ask for: work for [`Worker::batch_seconds`] on all threads, and no fewer than a round
    /// trip's worth.
    fn wanted(&self) -> LeaseSize {
        let threads = self.config.threads;
        let most = ((self.batch_seconds() / self.seconds_per_task) as usize).clamp(1, MAX_TASKS_PER_THREAD) * threads;
        let worth = tasks_per_round_trip(self.round_trip.estimate(), self.seconds_per_task, threads);
        LeaseSize { most: most as u32, worth: worth.min(most as u32) }
    }

    /// Seconds of work per lease: [`ROUND_TRIPS_PER_BATCH`] round trips' worth, but at least
    /// [`MIN_BATCH_SECONDS`] and at most the configured `batch_seconds`. A generation is a barrier — its
    /// next one exists only when all of its results are in — so a big lease holds a run back until its
    /// last task is done, and small leases let runs finish their generations sooner; but each lease costs
    /// a round trip and the coordinator's work. The round trip includes the coordinator's queueing, so a
    /// busy coordinator gets bigger leases by itself. On one machine's loopback this took two workers
    /// from 1.6× to 1.9× one worker's throughput.
    fn batch_seconds(&self) -> f64 {
        let wanted = (ROUND_TRIPS_PER_BATCH * self.round_trip.estimate().as_secs_f64()).max(MIN_BATCH_SECONDS);
        wanted.min(self.config.batch_seconds)
    }

    /// Leases, evaluates and delivers until stopped or the session breaks.
    async fn work(&mut self, session: &mut Session) -> Next {
        // The next lease, asked for one round trip before the current evaluation is expected to end.
        let mut next: Option<Prefetch> = None;
        loop {
            if self.stopping() {
                return self.leave(session, next.take()).await;
            }
            // The lease asked for ahead, or, without one, a request now.
            let mut asked =
                next.take().unwrap_or_else(|| Prefetch::spawn(session.clone(), self.wanted(), Duration::ZERO));
            asked.send_now();
            let mut watcher = self.stop.clone();
            let fetched = tokio::select! {
                fetched = &mut asked.task => Some(fetched),
                _ = watcher.wait_for(|s| *s) => None,
            };
            let leased = match fetched {
                Some(Ok(fetched)) => {
                    if matches!(fetched.leased, Ok(Some(_))) {
                        self.round_trip.observe(fetched.took);
                    }
                    fetched.into_leased()
                }
                Some(Err(join)) => Err(tonic::Status::unknown(format!("asking for a lease failed: {join}"))),
                // The lease may be granted by now: leaving hands it back rather than let it expire.
                None => return self.leave(session, Some(asked)).await,
            };
            let lease = match leased {
                Ok(Some(lease)) => lease,
                Ok(None) => continue,
                Err(status) => {
                    tracing::warn!(code = ?status.code(), message = status.message(), "lease failed; reconnecting");
                    return Next::Reconnect;
                }
            };
            // Ask for the next lease so that its answer arrives when this evaluation ends: across a slow
            // network a worker would otherwise idle one round trip per lease. Asking earlier would hold
            // work that an idle worker could start now.
            let expected =
                Duration::from_secs_f64(lease.tasks.len() as f64 * self.seconds_per_task / self.config.threads as f64);
            let lead = expected.saturating_sub(self.round_trip.estimate());
            next = Some(Prefetch::spawn(session.clone(), self.wanted(), lead));
            let Some(outcomes) = self.evaluate(session, &lease).await else { continue };
            let report = client::Report::new(session, &lease, &outcomes);
            // Deliver in the background while the next lease is evaluated, so the cores do not wait for
            // the coordinator's commit.
            let reconnect = match self.in_flight.take() {
                Some((mut previous, results)) => {
                    let mut watcher = self.stop.clone();
                    let delivered = tokio::select! {
                        delivered = &mut previous => Some(delivered),
                        _ = watcher.wait_for(|s| *s) => None,
                    };
                    match delivered {
                        Some(delivered) => absorb(&mut self.stats, delivered),
                        // Stopping: the new results are dropped and their lease handed back, so the
                        // coordinator re-leases the work at once; the previous delivery gets the grace
                        // period in `run`.
                        None => {
                            self.stats.dropped += report.results() as u64;
                            self.in_flight = Some((previous, results));
                            hand_back(&lease, session).await;
                            return self.leave(session, next.take()).await;
                        }
                    }
                }
                None => false,
            };
            let heartbeat = spawn_heartbeat(session.clone(), lease.id.clone());
            let results = report.results();
            let delivery = tokio::spawn(deliver(session.client.clone(), report, heartbeat, session.lease_timeout));
            self.in_flight = Some((delivery, results));
            if reconnect {
                give_back(next.take(), session).await;
                return Next::Reconnect;
            }
            self.backoff.reset();
        }
    }

    /// Evaluates a lease on all threads while a heartbeat keeps it alive; `None` if the evaluation itself
    /// broke (the lease is left to expire, so another worker gets it).
    async fn evaluate(&mut self, session: &Session, lease: &Lease) -> Option<Vec<evaluate::Outcome>> {
        let started = Instant::now();
        let heartbeat = spawn_heartbeat(session.clone(), lease.id.clone());
        let (threads, counters, owned) = (self.config.threads, self.counters.clone(), lease.clone());
        let evaluated = tokio::task::spawn_blocking(move || evaluate::evaluate_lease(&owned, threads, &counters)).await;
        heartbeat.abort();
        let outcomes = match evaluated {
            Ok(outcomes) => outcomes,
            Err(join) => {
                tracing::error!(error = %join, "evaluation thread failed");
                return None;
            }
        };
        for (task, outcome) in lease.tasks.iter().zip(&outcomes) {
            match outcome {
                Ok(_) => self.stats.evaluated += 1,
                Err(error) => {
                    tracing::error!(%error, genome = task.genome_id, scenario = task.scenario_index, "task could not be evaluated; reporting it");
                    self.stats.failed += 1;
                }
            }
        }
        let per_task = started.elapsed().as_secs_f64() * threads as f64 / lease.tasks.len() as f64;
        self.seconds_per_task = 0.7 * self.seconds_per_task + 0.3 * per_task.max(1e-6);
        Some(outcomes)
    }
}

/// How long a stopping worker waits for its last delivery.
pub const STOP_GRACE: Duration = Duration::from_secs(10);

/// For how many lease timeouts a worker keeps trying to deliver results. Results that arrive after their
/// lease expired are still worth sending: the coordinator stores them if nobody has delivered the same
/// work yet, and otherwise compares them with what was stored, which is how a worker back from a
/// partition is checked. The coordinator recognises an expired lease as the worker's own for 20 lease
/// timeouts; half that leaves a margin.
pub const LATE_DELIVERY_LEASES: u32 = 10;

/// How long a lease request waits for work before the coordinator answers with none.
const LONG_POLL: Duration = Duration::from_secs(2);

/// Whether a registration failure means the coordinator will never take this worker (versions differ,
/// the token is wrong), as opposed to it being unreachable for now.
fn refuses_worker(code: Code) -> bool {
    matches!(code, Code::FailedPrecondition | Code::InvalidArgument | Code::Unauthenticated | Code::PermissionDenied)
}

/// How a delivery ended.
#[derive(Debug)]
enum Delivery {
    /// The coordinator answered.
    Done { accepted: u32, duplicates: u32 },
    /// The results could not be delivered (dropped) and the worker should register again.
    Dropped(usize),
}

/// Adds a finished delivery to the statistics; returns whether the worker must reconnect.
fn absorb(stats: &mut WorkerStats, delivery: Result<Delivery, tokio::task::JoinError>) -> bool {
    match delivery {
        Ok(Delivery::Done { accepted, duplicates }) => {
            stats.accepted += u64::from(accepted);
            stats.duplicates += u64::from(duplicates);
            false
        }
        Ok(Delivery::Dropped(n)) => {
            stats.dropped += n as u64;
            true
        }
        Err(_) => true,
    }
}

/// Submits a lease's results, then gives the lease back with its failed tasks, if any; each call is
/// retried on transient failures for [`LATE_DELIVERY_LEASES`] lease timeouts (the heartbeat keeps the
/// lease alive while the coordinator can be reached). Results that cannot be delivered by then are
/// dropped, because the coordinator re-leases the work; so are unreported failures (the tasks come back
/// when the lease expires).
async fn deliver(
    client: Client,
    report: client::Report,
    heartbeat: JoinHandle<()>,
    lease_timeout: Duration,
) -> Delivery {
    let deadline = Instant::now() + lease_timeout * LATE_DELIVERY_LEASES;
    let mut backoff = Backoff::new(lease_timeout / 4);
    let results = report.results();
    let mut delivered = Delivery::Done { accepted: 0, duplicates: 0 };
    if let Some(request) = report.submit {
        match retried(deadline, &mut backoff, || client::submit(client.clone(), request.clone(), lease_timeout)).await {
            Ok((accepted, duplicates)) => delivered = Delivery::Done { accepted, duplicates },
            Err(status) => {
                // The lease or worker is unknown (the coordinator restarted), the results were refused, or
                // the lease ran out: nothing to retry.
                tracing::warn!(code = ?status.code(), message = status.message(), "results not delivered");
                delivered = Delivery::Dropped(results);
            }
        }
    }
    if let (Some(request), Delivery::Done { .. }) = (report.release, &delivered)
        && let Err(status) =
            retried(deadline, &mut backoff, || client::release(client.clone(), request.clone(), lease_timeout)).await
    {
        tracing::warn!(code = ?status.code(), message = status.message(), "failed tasks not reported");
    }
    heartbeat.abort();
    delivered
}

/// `call`, again after a backoff while it fails transiently and `deadline` has not passed.
async fn retried<T, F, Fut>(deadline: Instant, backoff: &mut Backoff, mut call: F) -> Result<T, tonic::Status>
where
    F: FnMut() -> Fut,
    Fut: Future<Output = Result<T, tonic::Status>>,
{
    let mut warned = false;
    loop {
        match call().await {
            Err(status)
                if matches!(
                    status.code(),
                    Code::Unavailable | Code::Unknown | Code::Cancelled | Code::DeadlineExceeded
                ) && Instant::now() < deadline =>
            {
                // Said once per delivery, so that a worker behind a partition says so while it waits.
                if !warned {
                    let left = deadline.saturating_duration_since(Instant::now());
                    tracing::warn!(code = ?status.code(), message = status.message(), ?left, "coordinator unreachable while delivering results; retrying");
                    warned = true;
                }
                tokio::time::sleep(backoff.next().min(deadline.saturating_duration_since(Instant::now()))).await;
            }
            outcome => return outcome,
        }
    }
}

/// Heartbeats a lease every third of the lease timeout until aborted.
fn spawn_heartbeat(mut session: Session, lease_id: String) -> JoinHandle<()> {
    tokio::spawn(async move {
        let mut tick = tokio::time::interval(session.lease_timeout / 3);
        tick.tick().await;
        loop {
            tick.tick().await;
            if let Err(status) = session.heartbeat(&lease_id).await {
                tracing::debug!(code = ?status.code(), "heartbeat failed");
            }
        }
    })
}

/// Exponential backoff from 100 ms to a cap, with no randomness (workers are few; determinism helps tests).
#[derive(Debug)]
struct Backoff {
    current: Duration,
    max: Duration,
}

impl Backoff {
    fn new(max: Duration) -> Self {
        Self { current: Duration::from_millis(100), max }
    }

    fn next(&mut self) -> Duration {
        let now = self.current;
        self.current = (self.current * 2).min(self.max);
        now
    }

    fn reset(&mut self) {
        self.current = Duration::from_millis(100);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn backoff_doubles_to_its_cap() {
        let mut b = Backoff::new(Duration::from_millis(500));
        let seq: Vec<u128> = (0..5).map(|_| b.next().as_millis()).collect();
        assert_eq!(seq, vec![100, 200, 400, 500, 500]);
        b.reset();
        assert_eq!(b.next().as_millis(), 100);
    }

    #[test]
    fn a_round_trip_is_worth_the_tasks_that_fill_it_on_every_thread() {
        let ms = Duration::from_millis;
        assert_eq!(tasks_per_round_trip(Duration::ZERO, 1e-3, 4), 0, "nothing measured yet: no floor");
        assert_eq!(tasks_per_round_trip(ms(50), 1e-3, 1), 50);
        assert_eq!(tasks_per_round_trip(ms(50), 1e-3, 4), 200, "per thread");
        assert_eq!(tasks_per_round_trip(ms(1), 3e-3, 2), 2, "at least one per thread once measured");
        assert_eq!(tasks_per_round_trip(ms(100), 1e-9, 1), MAX_TASKS_PER_THREAD as u32, "capped");
    }

    #[test]
    fn config_is_validated() {
        assert!(WorkerConfig { threads: 0, ..WorkerConfig::default() }.validate().is_err());
        assert!(WorkerConfig { coordinator: "not a url".into(), ..WorkerConfig::default() }.validate().is_err());
        WorkerConfig::default().validate().expect("defaults are valid");
    }
}
