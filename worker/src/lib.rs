//! `evoadapt-worker`: a stateless evaluation client.
//!
//! It registers with a coordinator (which refuses other protocol or simulator versions), then loops: lease
//! a batch sized to keep its threads busy for about a second, evaluate it on all threads while a heartbeat
//! keeps the lease alive, submit the metrics. It reconnects with exponential backoff when the coordinator
//! is unreachable or restarts, and on shutdown finishes the batch in hand, submits it, and exits.
//!
//! # What this crate must never do
//! It keeps no state between leases (every lease carries its scenarios), never writes a file, and never
//! holds a result longer than its lease: a result that cannot be delivered before then is dropped, because
//! the coordinator will have re-leased the work.

use std::future::Future;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use evoadapt_proto::auth::ClientAuth;
use evoadapt_proto::v1 as pb;
use evoadapt_proto::v1::worker_service_client::WorkerServiceClient;
use evoadapt_sim::{Genome, Metrics, PreparedScenario, Scenario};
use tokio::sync::watch;
use tonic::Code;
use tonic::service::interceptor::InterceptedService;
use tonic::transport::Channel;

/// The worker's gRPC client, with the bearer token added to every call.
type Client = WorkerServiceClient<InterceptedService<Channel, ClientAuth>>;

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
    /// How much work to lease per batch, in seconds of evaluation per thread.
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
    let mut stats = WorkerStats::default();
    let mut backoff = Backoff::new(config.max_backoff);
    // Seconds per evaluation, smoothed; sizes batches so a lease is about `batch_seconds` of work.
    let mut seconds_per_task = 0.01;
    let mut in_flight: Option<tokio::task::JoinHandle<Delivery>> = None;
    'connect: loop {
        if *stop.borrow() {
            return Ok(finish(stats, in_flight.take()).await);
        }
        let channel = endpoint.connect_lazy();
        let mut client = WorkerServiceClient::with_interceptor(channel, ClientAuth::new(config.token.as_ref()))
            .max_decoding_message_size(64 * 1024 * 1024);
        let registered = client
            .register(pb::RegisterRequest {
                protocol_version: evoadapt_proto::PROTOCOL_VERSION.into(),
                sim_version: evoadapt_sim::SIM_VERSION.into(),
                name: config.name.clone(),
                threads: config.threads as u32,
            })
            .await;
        let (worker_id, lease_timeout) = match registered {
            Ok(r) => {
                let r = r.into_inner();
                (r.worker_id, Duration::from_millis(u64::from(r.lease_timeout_ms.max(100))))
            }
            Err(status) if status.code() == Code::FailedPrecondition || status.code() == Code::InvalidArgument => {
                return Err(WorkerError::Refused(status.message().to_owned()));
            }
            Err(status) if matches!(status.code(), Code::Unauthenticated | Code::PermissionDenied) => {
                return Err(WorkerError::Refused(status.message().to_owned()));
            }
            Err(status) => {
                tracing::warn!(code = ?status.code(), message = status.message(), "coordinator unreachable; retrying");
                if wait_or_stop(&stop, backoff.next()).await {
                    return Ok(finish(stats, in_flight.take()).await);
                }
                continue 'connect;
            }
        };
        backoff.reset();
        tracing::info!(%worker_id, threads = config.threads, "registered");
        loop {
            if *stop.borrow() {
                return Ok(finish(stats, in_flight.take()).await);
            }
            let wanted = ((config.batch_seconds / seconds_per_task) as usize).clamp(1, 2048) * config.threads;
            let request = pb::LeaseRequest { worker_id: worker_id.clone(), max_tasks: wanted as u32, wait_ms: 2000 };
            let mut watcher = stop.clone();
            let leased = tokio::select! {
                leased = client.lease(request) => Some(leased),
                // Nothing is leased yet, so stopping here loses nothing.
                _ = watcher.wait_for(|s| *s) => None,
            };
            let Some(leased) = leased else {
                return Ok(finish(stats, in_flight.take()).await);
            };
            let lease = match leased {
                Ok(l) => l.into_inner(),
                Err(status) => {
                    tracing::warn!(code = ?status.code(), message = status.message(), "lease failed; reconnecting");
                    if wait_or_stop(&stop, backoff.next()).await {
                        return Ok(finish(stats, in_flight.take()).await);
                    }
                    continue 'connect;
                }
            };
            if lease.lease_id.is_empty() || lease.tasks.is_empty() {
                continue;
            }
            let started = Instant::now();
            let heartbeat = spawn_heartbeat(client.clone(), worker_id.clone(), lease.lease_id.clone(), lease_timeout);
            let threads = config.threads;
            let evaluate_counters = counters.clone();
            let task_count = lease.tasks.len();
            let evaluated =
                tokio::task::spawn_blocking(move || evaluate_lease(&lease, threads, &evaluate_counters)).await;
            let (lease_id, results) = match evaluated {
                Ok(Ok(done)) => done,
                Ok(Err(message)) => {
                    heartbeat.abort();
                    tracing::error!(%message, "lease could not be evaluated; leaving it to expire");
                    continue;
                }
                Err(join) => {
                    heartbeat.abort();
                    tracing::error!(error = %join, "evaluation thread failed");
                    continue;
                }
            };
            stats.evaluated += results.len() as u64;
            let per_task = started.elapsed().as_secs_f64() * threads as f64 / task_count as f64;
            seconds_per_task = 0.7 * seconds_per_task + 0.3 * per_task.max(1e-6);
            // Deliver in the background while the next lease is evaluated, so the cores do not wait for
            // the coordinator's commit. At most one delivery is in flight.
            let reconnect = match in_flight.take() {
                Some(previous) => absorb(&mut stats, previous.await),
                None => false,
            };
            let request = pb::SubmitRequest { worker_id: worker_id.clone(), lease_id, results };
            in_flight = Some(tokio::spawn(deliver(client.clone(), request, heartbeat, lease_timeout)));
            if reconnect {
                continue 'connect;
            }
            backoff.reset();
        }
    }
}

/// Waits for the last delivery before the worker exits.
async fn finish(mut stats: WorkerStats, in_flight: Option<tokio::task::JoinHandle<Delivery>>) -> WorkerStats {
    if let Some(delivery) = in_flight {
        absorb(&mut stats, delivery.await);
    }
    stats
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

/// Submits results, retrying transient failures while the lease still stands (the heartbeat keeps it alive
/// until the delivery ends); a result that cannot be delivered by then is dropped, because the coordinator
/// will re-lease the work.
async fn deliver(
    mut client: Client,
    request: pb::SubmitRequest,
    heartbeat: tokio::task::JoinHandle<()>,
    lease_timeout: Duration,
) -> Delivery {
    let deadline = Instant::now() + lease_timeout;
    let mut backoff = Backoff::new(lease_timeout / 4);
    let outcome = loop {
        match client.submit(request.clone()).await {
            Ok(r) => {
                let r = r.into_inner();
                break Delivery::Done { accepted: r.accepted, duplicates: r.duplicates + r.mismatches };
            }
            Err(status)
                if matches!(
                    status.code(),
                    Code::Unavailable | Code::Unknown | Code::Cancelled | Code::DeadlineExceeded
                ) && Instant::now() < deadline =>
            {
                tokio::time::sleep(backoff.next().min(deadline.saturating_duration_since(Instant::now()))).await;
            }
            Err(status) => {
                // The lease or worker is unknown (the coordinator restarted), the results were refused, or
                // the lease ran out: nothing to retry.
                tracing::warn!(code = ?status.code(), message = status.message(), "results not delivered");
                break Delivery::Dropped(request.results.len());
            }
        }
    };
    heartbeat.abort();
    outcome
}

fn spawn_heartbeat(
    mut client: Client,
    worker_id: String,
    lease_id: String,
    lease_timeout: Duration,
) -> tokio::task::JoinHandle<()> {
    tokio::spawn(async move {
        let mut tick = tokio::time::interval(lease_timeout / 3);
        tick.tick().await;
        loop {
            tick.tick().await;
            let request = pb::HeartbeatRequest { worker_id: worker_id.clone(), lease_ids: vec![lease_id.clone()] };
            if let Err(status) = client.heartbeat(request).await {
                tracing::debug!(code = ?status.code(), "heartbeat failed");
            }
        }
    })
}

/// Evaluates every task of a lease on `threads` threads; results keep the lease's order.
fn evaluate_lease(
    lease: &pb::LeaseResponse,
    threads: usize,
    counters: &Counters,
) -> Result<(String, Vec<pb::EvaluationResult>), String> {
    let mut prepared = std::collections::HashMap::new();
    for (hash, json) in &lease.scenarios {
        let scenario: Scenario = serde_json::from_str(json).map_err(|e| format!("scenario {hash}: {e}"))?;
        if scenario.content_hash() != *hash {
            return Err(format!("scenario {hash} does not match its content hash"));
        }
        prepared.insert(hash.clone(), PreparedScenario::new(&scenario).map_err(|e| format!("scenario {hash}: {e}"))?);
    }
    let next = AtomicUsize::new(0);
    let slots: Vec<std::sync::Mutex<Option<Result<Metrics, String>>>> =
        lease.tasks.iter().map(|_| std::sync::Mutex::new(None)).collect();
    std::thread::scope(|scope| {
        for _ in 0..threads.min(lease.tasks.len()) {
            scope.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(task) = lease.tasks.get(i) else {
                        break;
                    };
                    let outcome = evaluate_task(task, &prepared);
                    counters.evaluated.fetch_add(1, Ordering::Relaxed);
                    if let Ok(mut slot) = slots[i].lock() {
                        *slot = Some(outcome);
                    }
                }
            });
        }
    });
    let mut results = Vec::with_capacity(lease.tasks.len());
    for (task, slot) in lease.tasks.iter().zip(slots) {
        let outcome = slot.into_inner().map_err(|_| "evaluation thread panicked".to_owned())?;
        let metrics = outcome.ok_or("task not evaluated")??;
        results.push(pb::EvaluationResult {
            genome_id: task.genome_id,
            scenario_index: task.scenario_index,
            metrics: Some(evoadapt_proto::convert::metrics_to(&metrics)),
        });
    }
    Ok((lease.lease_id.clone(), results))
}

fn evaluate_task(
    task: &pb::Task,
    prepared: &std::collections::HashMap<String, PreparedScenario>,
) -> Result<Metrics, String> {
    let scenario =
        prepared.get(&task.scenario_hash).ok_or_else(|| format!("lease lacks scenario {}", task.scenario_hash))?;
    let genes = evoadapt_proto::convert::genes_from(task.genes.as_ref(), "task.genes").map_err(|e| e.0)?;
    let genome = Genome::from_array(genes);
    scenario.evaluate(&genome).map_err(|e| format!("genome {}: {e}", task.genome_id))
}

/// Sleeps `duration` unless asked to stop first; returns whether to stop.
async fn wait_or_stop(stop: &watch::Receiver<bool>, duration: Duration) -> bool {
    let mut watcher = stop.clone();
    tokio::select! {
        _ = tokio::time::sleep(duration) => *stop.borrow(),
        _ = watcher.wait_for(|s| *s) => true,
    }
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
    fn config_is_validated() {
        assert!(WorkerConfig { threads: 0, ..WorkerConfig::default() }.validate().is_err());
        assert!(WorkerConfig { coordinator: "not a url".into(), ..WorkerConfig::default() }.validate().is_err());
        WorkerConfig::default().validate().expect("defaults are valid");
    }
}
