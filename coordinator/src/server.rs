//! Starting and stopping a coordinator: database, scheduler, reaper, gRPC server with health checking and
//! reflection.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use evoadapt_proto::v1 as pb;
use tokio::sync::Notify;
use tokio::task::JoinHandle;
use tonic::service::interceptor::InterceptedService;

use crate::error::{CoordinatorError, Result};
use crate::scheduler::{Scheduler, SchedulerConfig};
use crate::service::{CampaignApi, WorkerApi};
use crate::store::Store;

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
        if self.max_lease_tasks == 0 {
            return Err(CoordinatorError::InvalidArgument("max lease tasks must be at least 1".into()));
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
    stop: Arc<Notify>,
    task: JoinHandle<Result<()>>,
}

impl RunningCoordinator {
    /// Asks the server to stop and waits until it has, with every queued write committed.
    pub async fn shutdown(self) -> Result<()> {
        self.stop.notify_one();
        self.wait().await
    }

    /// Waits until the server stops by itself (a fatal database error) or is shut down.
    pub async fn wait(self) -> Result<()> {
        let result = self.task.await.map_err(|e| CoordinatorError::Server(e.to_string()))?;
        // Everything queued is committed and the WAL copied into the database file, so that the `.db`
        // file alone holds the whole database once the coordinator has stopped.
        if let Err(e) = self.scheduler.checkpoint().await {
            tracing::warn!(error = %e, "final WAL checkpoint failed");
        }
        result
    }

    /// A handle that stops the server when notified (e.g. from a signal handler).
    pub fn stopper(&self) -> Arc<Notify> {
        self.stop.clone()
    }
}

/// Opens the database, resumes every unfinished run and starts serving.
pub async fn start(config: CoordinatorConfig) -> Result<RunningCoordinator> {
    config.validate()?;
    let (store, connection) = Store::open(&config.db).await?;
    let stop = Arc::new(Notify::new());
    let scheduler = Scheduler::resume(
        store,
        connection,
        SchedulerConfig {
            lease_timeout: config.lease_timeout,
            max_lease_tasks: config.max_lease_tasks,
            max_wait: Duration::from_secs(10),
        },
        stop.clone(),
    )
    .await?;
    let listener = tokio::net::TcpListener::bind(config.listen)
        .await
        .map_err(|e| CoordinatorError::Server(format!("cannot listen on {}: {e}", config.listen)))?;
    let addr = listener.local_addr().map_err(|e| CoordinatorError::Server(e.to_string()))?;

    let reaper = scheduler.clone();
    let reap_every = (config.lease_timeout / 4).clamp(Duration::from_millis(50), Duration::from_secs(1));
    tokio::spawn(async move {
        let mut tick = tokio::time::interval(reap_every);
        loop {
            tick.tick().await;
            reaper.reap();
        }
    });

    let (health_reporter, health_service) = tonic_health::server::health_reporter();
    health_reporter.set_serving::<pb::worker_service_server::WorkerServiceServer<WorkerApi>>().await;
    health_reporter.set_serving::<pb::campaign_service_server::CampaignServiceServer<CampaignApi>>().await;
    let reflection = tonic_reflection::server::Builder::configure()
        .register_encoded_file_descriptor_set(evoadapt_proto::FILE_DESCRIPTOR_SET)
        .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
        .build_v1()
        .map_err(|e| CoordinatorError::Server(e.to_string()))?;
    let auth = evoadapt_proto::auth::ServerAuth::new(config.token.clone());
    let worker_api = InterceptedService::new(
        pb::worker_service_server::WorkerServiceServer::new(WorkerApi::new(scheduler.clone(), config.lease_timeout))
            .max_decoding_message_size(config.max_message_bytes),
        auth.clone(),
    );
    let campaign_api = InterceptedService::new(
        pb::campaign_service_server::CampaignServiceServer::new(CampaignApi::new(scheduler.clone()))
            .max_decoding_message_size(config.max_message_bytes),
        auth.clone(),
    );
    let reflection = InterceptedService::new(reflection, auth);

    let mut builder = tonic::transport::Server::builder();
    if let Some(tls) = &config.tls {
        builder = builder.tls_config(tls.config()).map_err(|e| CoordinatorError::Server(format!("TLS: {e}")))?;
    }
    // Without TCP_NODELAY, Nagle's algorithm and delayed ACKs hold small responses back ~40 ms.
    let incoming = tonic::transport::server::TcpIncoming::from(listener).with_nodelay(Some(true));
    let signal = stop.clone();
    let task = tokio::spawn(async move {
        builder
            .add_service(health_service)
            .add_service(reflection)
            .add_service(worker_api)
            .add_service(campaign_api)
            .serve_with_incoming_shutdown(incoming, async move {
                signal.notified().await;
            })
            .await
            .map_err(|e| CoordinatorError::Server(e.to_string()))
    });
    tracing::info!(
        %addr,
        db = %config.db.display(),
        token = config.token.is_some(),
        tls = config.tls.is_some(),
        mutual_tls = config.tls.as_ref().is_some_and(|t| t.mutual()),
        "coordinator listening"
    );
    Ok(RunningCoordinator { addr, scheduler, stop, task })
}
