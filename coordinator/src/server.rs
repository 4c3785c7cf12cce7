//! Starting and stopping a coordinator: database, scheduler, reaper, gRPC server with health checking and
//! reflection.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use evoadapt_proto::v1 as pb;
use tokio::task::JoinHandle;
use tonic::service::interceptor::InterceptedService;

use crate::error::{CoordinatorError, Result};
use crate::scheduler::{Scheduler, SchedulerConfig};
use crate::service::{CampaignApi, WorkerApi};
use crate::stop::{StopCause, Stopper};
use crate::store::Store;

/// How long a stopping coordinator waits for open requests before it closes their connections.
pub const SHUTDOWN_GRACE: Duration = Duration::from_secs(5);

/// Coordinator configuration; build it from the command line and [`CoordinatorConfig::validate`] it.
#[derive(Debug, Clone)]
pub struct CoordinatorConfig {
    /// The SQLite database file (created if missing).
    pub db: PathBuf,
    /// Address to listen on; port 0 picks a free port.
    pub listen: SocketAddr,
    /// Lease lifetime without a heartbeat.
    pub lease_timeout: Duration,
    /// Largest gRPC message accepted, bytes.
    pub max_message_bytes: usize,
    /// Most tasks in one lease.
    pub max_lease_tasks: u32,
    /// When set, every RPC but health checking needs `authorization: Bearer <token>`.
    pub token: Option<evoadapt_proto::auth::Token>,
    /// When set, the server speaks TLS (and, with a client CA, requires client certificates).
    pub tls: Option<evoadapt_proto::tls::ServerTls>,
    /// Under mutual TLS, bind each worker name to the client certificate it first registered with.
    pub bind_worker_names: bool,
}

impl Default for CoordinatorConfig {
    fn default() -> Self {
        Self {
            db: PathBuf::from("evoadapt.db"),
            listen: SocketAddr::from(([127, 0, 0, 1], 50051)),
            lease_timeout: Duration::from_secs(30),
            max_message_bytes: 4 * 1024 * 1024,
            max_lease_tasks: 4096,
            token: None,
            tls: None,
            bind_worker_names: false,
        }
    }
}

impl CoordinatorConfig {
    /// Checks the settings.
    pub fn validate(&self) -> Result<()> {
        if self.lease_timeout < Duration::from_millis(100) {
            return Err(CoordinatorError::InvalidArgument("lease timeout must be at least 100 ms".into()));
        }
        if self.max_message_bytes < 1024 {
            return Err(CoordinatorError::InvalidArgument("max message size must be at least 1024 bytes".into()));
        }
        if let Some(weakness) = self.token.as_ref().and_then(evoadapt_proto::auth::Token::weakness) {
            return Err(CoordinatorError::InvalidArgument(format!("the token {weakness}")));
        }
        if self.max_lease_tasks == 0 {
            return Err(CoordinatorError::InvalidArgument("max lease tasks must be at least 1".into()));
        }
        if self.bind_worker_names && !self.tls.as_ref().is_some_and(|t| t.mutual()) {
            return Err(CoordinatorError::InvalidArgument(
                "binding worker names to certificates needs mutual TLS (--tls-client-ca)".into(),
            ));
        }
        Ok(())
    }
}

/// A coordinator serving in the background.
#[derive(Debug)]
pub struct RunningCoordinator {
    /// The address it listens on.
    pub addr: SocketAddr,
    /// The scheduler (for embedded use and tests).
    pub scheduler: Arc<Scheduler>,
    stopper: Stopper,
    task: JoinHandle<Result<()>>,
}

impl RunningCoordinator {
    /// Asks the server to stop and waits until it has, with every queued write committed.
    pub async fn shutdown(self) -> Result<()> {
        self.stopper.stop();
        self.wait().await
    }

    /// Waits until the server stops: asked to (then `Ok`), or because a database write failed (then
    /// [`CoordinatorError::WriteFailed`], so that the process exits non-zero and a supervisor restarts it).
    pub async fn wait(self) -> Result<()> {
        let served = self.task.await.map_err(|e| CoordinatorError::Server(e.to_string()))?;
        if let Some(StopCause::WriteFailed(reason)) = self.stopper.cause() {
            return Err(CoordinatorError::WriteFailed(reason));
        }
        // Everything queued is committed and the WAL copied into the database file, so that the `.db`
        // file alone holds the whole database once the coordinator has stopped.
        if let Err(e) = self.scheduler.checkpoint().await {
            tracing::warn!(error = %e, "final WAL checkpoint failed");
        }
        served
    }

    /// A handle that stops the server (e.g. from a signal handler).
    pub fn stopper(&self) -> Stopper {
        self.stopper.clone()
    }
}

/// Opens the database, resumes every unfinished run and starts serving.
pub async fn start(config: CoordinatorConfig) -> Result<RunningCoordinator> {
    config.validate()?;
    let (store, connection) = Store::open(&config.db).await?;
    let stopper = Stopper::default();
    // Leases are sized to about half a second of work; ten lease timeouts is far beyond any honest
    // batch, and short enough that a worker which heartbeats without ever submitting cannot hold work for
    // long (backup copies usually finish it much sooner, see `scheduler::lease`).
    let max_lease_age = config.lease_timeout * 10;
    let scheduler = Scheduler::resume(
        store,
        connection,
        SchedulerConfig {
            lease_timeout: config.lease_timeout,
            max_lease_tasks: config.max_lease_tasks,
            max_wait: Duration::from_secs(10),
            max_lease_age,
            bind_worker_names: config.bind_worker_names,
        },
        stopper.clone(),
    )
    .await?;
    let listener = tokio::net::TcpListener::bind(config.listen)
        .await
        .map_err(|e| CoordinatorError::Server(format!("cannot listen on {}: {e}", config.listen)))?;
    let addr = listener.local_addr().map_err(|e| CoordinatorError::Server(e.to_string()))?;
    crate::store::record_owner(&config.db, &format!("pid {}, a coordinator listening on {addr}", std::process::id()));

    let reaper = scheduler.clone();
    // Often enough that a lease whose work another worker finished (a straggler's, a hog's) ends, and its
    // worker is struck, soon after.
    let reap_every = (config.lease_timeout / 4).clamp(Duration::from_millis(50), Duration::from_millis(100));
    let reaper_stopped = stopper.stopped();
    tokio::spawn(async move {
        let reap = async {
            let mut tick = tokio::time::interval(reap_every);
            loop {
                tick.tick().await;
                reaper.tick();
            }
        };
        tokio::select! {
            () = reap => {}
            () = reaper_stopped => {}
        }
    });

    let (health_reporter, health_service) = tonic_health::server::health_reporter();
    health_reporter.set_serving::<pb::worker_service_server::WorkerServiceServer<WorkerApi>>().await;
    health_reporter.set_serving::<pb::campaign_service_server::CampaignServiceServer<CampaignApi>>().await;
    // Reflection, both versions (v1alpha for Python's grpcio-reflection and older grpcurl). Like health
    // checking it needs no token: it describes only the public API of the .proto files.
    let reflection = || {
        tonic_reflection::server::Builder::configure()
            .register_encoded_file_descriptor_set(evoadapt_proto::FILE_DESCRIPTOR_SET)
            .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
    };
    let reflection_v1 = reflection().build_v1().map_err(|e| CoordinatorError::Server(e.to_string()))?;
    let reflection_v1alpha = reflection().build_v1alpha().map_err(|e| CoordinatorError::Server(e.to_string()))?;
    let auth = evoadapt_proto::auth::ServerAuth::new(config.token.clone());
    let worker_api = InterceptedService::new(
        pb::worker_service_server::WorkerServiceServer::new(WorkerApi::new(scheduler.clone(), config.lease_timeout))
            .max_decoding_message_size(config.max_message_bytes),
        auth.clone(),
    );
    let campaign_api = InterceptedService::new(
        pb::campaign_service_server::CampaignServiceServer::new(CampaignApi::new(
            scheduler.clone(),
            crate::convert::ServiceInfo {
                max_message_bytes: config.max_message_bytes,
                lease_timeout: config.lease_timeout,
                max_lease_age,
                max_lease_tasks: config.max_lease_tasks,
                token_required: config.token.is_some(),
            },
        ))
        .max_decoding_message_size(config.max_message_bytes),
        auth.clone(),
    );

    // HTTP/2 pings find clients that went away without closing their connection.
    let mut builder = tonic::transport::Server::builder()
        .http2_keepalive_interval(Some(evoadapt_proto::tls::KEEP_ALIVE_INTERVAL))
        .http2_keepalive_timeout(Some(evoadapt_proto::tls::KEEP_ALIVE_TIMEOUT));
    if let Some(tls) = &config.tls {
        builder = builder.tls_config(tls.config()).map_err(|e| CoordinatorError::Server(format!("TLS: {e}")))?;
    }
    // Without TCP_NODELAY, Nagle's algorithm and delayed ACKs hold small responses back ~40 ms.
    let incoming = tonic::transport::server::TcpIncoming::from(listener).with_nodelay(Some(true));
    let (graceful, grace_over) = (stopper.stopped(), stopper.stopped());
    let task = tokio::spawn(async move {
        let serve = builder
            .add_service(health_service)
            .add_service(reflection_v1)
            .add_service(reflection_v1alpha)
            .add_service(worker_api)
            .add_service(campaign_api)
            .serve_with_incoming_shutdown(incoming, graceful);
        // Streams end with the stop and long polls are short, so a graceful shutdown is quick; a client
        // that keeps a request open past the grace period has its connection closed (the listener closes
        // at the stop either way).
        tokio::select! {
            served = serve => served.map_err(|e| CoordinatorError::Server(e.to_string())),
            () = async move {
                grace_over.await;
                tokio::time::sleep(SHUTDOWN_GRACE).await;
            } => {
                tracing::warn!(grace = ?SHUTDOWN_GRACE, "requests still open after the grace period; closing their connections");
                Ok(())
            }
        }
    });
    tracing::info!(
        %addr,
        db = %config.db.display(),
        token = config.token.is_some(),
        tls = config.tls.is_some(),
        mutual_tls = config.tls.as_ref().is_some_and(|t| t.mutual()),
        "coordinator listening"
    );
    Ok(RunningCoordinator { addr, scheduler, stopper, task })
}
