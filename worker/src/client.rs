//! The worker's side of `evoadapt.v1.WorkerService`: the one place in this crate that builds and reads
//! wire messages. Leases arrive as [`Lease`]s of domain values; results leave as metrics.

use std::time::Duration;

use evoadapt_proto::auth::{ClientAuth, SessionSecret};
use evoadapt_proto::convert::{genes_from, metrics_to};
use evoadapt_proto::v1 as pb;
use evoadapt_proto::v1::worker_service_client::WorkerServiceClient;
use tonic::Status;
use tonic::service::interceptor::InterceptedService;
use tonic::transport::{Channel, Endpoint};

use crate::evaluate::Outcome;
use crate::lease::{Lease, Task};
use crate::{LeaseSize, WorkerConfig};

/// The worker's gRPC client, with the bearer token added to every call.
pub(crate) type Client = WorkerServiceClient<InterceptedService<Channel, ClientAuth>>;

/// Largest message the worker accepts (a lease of many tasks with their scenarios).
const MAX_DECODING_BYTES: usize = 64 * 1024 * 1024;

/// Longest wait for a registration's answer (before the lease timeout is known).
const REGISTER_DEADLINE: Duration = Duration::from_secs(10);

/// `message` as a request that fails with `DEADLINE_EXCEEDED` after `deadline`.
///
/// Every call of a session has a deadline of about one lease timeout: an answer later than that is of no
/// use (the lease has expired by then), and it makes a worker behind a partition notice within one lease
/// timeout, where the connection's keep-alive would take up to twenty seconds and the endpoint's own
/// timeout a minute.
fn within<T>(message: T, deadline: Duration) -> tonic::Request<T> {
    let mut request = tonic::Request::new(message);
    request.set_timeout(deadline);
    request
}

/// A registration with a coordinator.
#[derive(Debug, Clone)]
pub(crate) struct Session {
    pub client: Client,
    pub worker_id: String,
    /// Proves this worker's identity on every call (`Debug` redacts it).
    pub secret: SessionSecret,
    /// How long a lease lives without a heartbeat.
    pub lease_timeout: Duration,
}

/// Connects (lazily) and registers.
pub(crate) async fn register(endpoint: &Endpoint, config: &WorkerConfig) -> Result<Session, Status> {
    let mut client =
        WorkerServiceClient::with_interceptor(endpoint.connect_lazy(), ClientAuth::new(config.token.as_ref()))
            .max_decoding_message_size(MAX_DECODING_BYTES);
    let request = pb::RegisterRequest {
        protocol_version: evoadapt_proto::PROTOCOL_VERSION.into(),
        sim_version: evoadapt_sim::SIM_VERSION.into(),
        name: config.name.clone(),
        threads: config.threads as u32,
    };
    let registered = client.register(within(request, REGISTER_DEADLINE)).await?.into_inner();
    Ok(Session {
        client,
        secret: SessionSecret::from_wire(&registered.session_secret),
        worker_id: registered.worker_id,
        lease_timeout: Duration::from_millis(u64::from(registered.lease_timeout_ms.max(100))),
    })
}

impl Session {
    /// Asks for up to `size.most` evaluations (not fewer than `size.worth` for the fair share's sake),
    /// waiting up to `wait` for work; `None` when there is none. A task whose genes are missing is a
    /// coordinator bug, refused as `INVALID_ARGUMENT`.
    pub async fn lease(&mut self, size: LeaseSize, wait: Duration) -> Result<Option<Lease>, Status> {
        let request = pb::LeaseRequest {
            worker_id: self.worker_id.clone(),
            session_secret: self.secret.expose().to_owned(),
            max_tasks: size.most,
            min_tasks: size.worth,
            wait_ms: wait.as_millis().min(u128::from(u32::MAX)) as u32,
        };
        let lease = self.client.lease(within(request, wait + self.lease_timeout)).await?.into_inner();
        if lease.lease_id.is_empty() || lease.tasks.is_empty() {
            return Ok(None);
        }
        let tasks = lease
            .tasks
            .into_iter()
            .map(|t| {
                let genome = genes_from(t.genes.as_ref(), "task.genes").map_err(|e| Status::invalid_argument(e.0))?;
                Ok(Task {
                    genome_id: t.genome_id,
                    scenario_index: t.scenario_index,
                    scenario_hash: t.scenario_hash,
                    genome,
                })
            })
            .collect::<Result<_, Status>>()?;
        Ok(Some(Lease { id: lease.lease_id, tasks, scenarios: lease.scenarios }))
    }

    /// Ends the session: the coordinator gives back every lease of it and answers its waiting lease
    /// request at once.
    pub async fn leave(&mut self, deadline: Duration) -> Result<(), Status> {
        let request =
            pb::LeaveRequest { worker_id: self.worker_id.clone(), session_secret: self.secret.expose().to_owned() };
        self.client.leave(within(request, deadline)).await.map(|_| ())
    }

    /// Keeps a lease alive.
    pub async fn heartbeat(&mut self, lease_id: &str) -> Result<(), Status> {
        let request = pb::HeartbeatRequest {
            worker_id: self.worker_id.clone(),
            session_secret: self.secret.expose().to_owned(),
            lease_ids: vec![lease_id.to_owned()],
        };
        self.client.heartbeat(within(request, self.lease_timeout)).await.map(|_| ())
    }
}

/// What goes back for a lease, ready to send (and to send again if an attempt fails): its results, and
/// the lease given back with the tasks that failed and why.
#[derive(Debug, Clone)]
pub(crate) struct Report {
    pub submit: Option<pb::SubmitRequest>,
    pub release: Option<pb::ReleaseRequest>,
}

impl Report {
    /// A lease's report from its tasks' outcomes (in task order).
    pub fn new(session: &Session, lease: &Lease, outcomes: &[Outcome]) -> Report {
        let (mut results, mut failures) = (Vec::new(), Vec::new());
        for (task, outcome) in lease.tasks.iter().zip(outcomes) {
            match outcome {
                Ok(m) => results.push(pb::EvaluationResult {
                    genome_id: task.genome_id,
                    scenario_index: task.scenario_index,
                    metrics: Some(metrics_to(m)),
                }),
                Err(error) => failures.push(pb::TaskFailure {
                    genome_id: task.genome_id,
                    scenario_index: task.scenario_index,
                    reason: error.to_string(),
                }),
            }
        }
        let worker_id = session.worker_id.clone();
        let session_secret = session.secret.expose().to_owned();
        Report {
            release: (!failures.is_empty()).then(|| pb::ReleaseRequest {
                worker_id: worker_id.clone(),
                session_secret: session_secret.clone(),
                lease_id: lease.id.clone(),
                failures,
            }),
            submit: (!results.is_empty()).then(|| pb::SubmitRequest {
                worker_id,
                session_secret,
                lease_id: lease.id.clone(),
                results,
            }),
        }
    }

    /// A lease handed back whole, unevaluated: a release with no failures re-queues all its tasks.
    pub fn give_back(session: &Session, lease: &Lease) -> pb::ReleaseRequest {
        pb::ReleaseRequest {
            worker_id: session.worker_id.clone(),
            session_secret: session.secret.expose().to_owned(),
            lease_id: lease.id.clone(),
            failures: Vec::new(),
        }
    }

    /// Results it carries.
    pub fn results(&self) -> usize {
        self.submit.as_ref().map_or(0, |s| s.results.len())
    }
}

/// Gives a lease back with the tasks that failed, waiting up to `deadline` for the answer.
pub(crate) async fn release(mut client: Client, request: pb::ReleaseRequest, deadline: Duration) -> Result<(), Status> {
    client.release(within(request, deadline)).await.map(|_| ())
}

/// Submits results, waiting up to `deadline` for the answer: (accepted, duplicates and mismatches).
pub(crate) async fn submit(
    mut client: Client,
    request: pb::SubmitRequest,
    deadline: Duration,
) -> Result<(u32, u32), Status> {
    let r = client.submit(within(request, deadline)).await?.into_inner();
    Ok((r.accepted, r.duplicates + r.mismatches))
}
