//! The long-running commands, `coordinator` and `worker`: their arguments, configurations and runs.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use anyhow::Result;
use clap::Args;
use evoadapt_coordinator::CoordinatorConfig;
use evoadapt_proto::tls::ServerTls;
use evoadapt_worker::WorkerConfig;

use crate::args::{ConnectArgs, DashboardHosts, TokenArgs, worker_config};
use crate::exit::CliError;
use crate::progress;
use crate::signal::shutdown_signal;

#[derive(Debug, Args)]
pub(crate) struct CoordinatorArgs {
    /// The SQLite database (created if missing).
    #[arg(long, default_value = "evoadapt.db")]
    pub(crate) db: PathBuf,
    /// Address to listen on.
    #[arg(long, default_value = "127.0.0.1:50051")]
    pub(crate) listen: SocketAddr,
    /// Lease lifetime without a heartbeat, milliseconds.
    #[arg(long, default_value_t = 30_000)]
    pub(crate) lease_timeout_ms: u64,
    /// Largest request accepted, bytes.
    #[arg(long, default_value_t = 4 * 1024 * 1024)]
    pub(crate) max_message_bytes: usize,
    #[command(flatten)]
    pub(crate) auth: TokenArgs,
    /// This process's certificate (PEM): for the coordinator, its server certificate; enables TLS.
    #[arg(long, requires = "tls_key")]
    pub(crate) tls_cert: Option<PathBuf>,
    /// This process's private key (PEM), with --tls-cert.
    #[arg(long, requires = "tls_cert")]
    pub(crate) tls_key: Option<PathBuf>,
    /// Require client certificates signed by this CA (mutual TLS).
    #[arg(long, requires = "tls_cert")]
    pub(crate) tls_client_ca: Option<PathBuf>,
    /// Bind each worker name to the client certificate it first registered with: the name may then
    /// register again only with a certificate of the same subject (needs --tls-client-ca).
    #[arg(long, requires = "tls_client_ca")]
    pub(crate) bind_worker_names: bool,
    /// Also serve the browser dashboard on this address (e.g. 127.0.0.1:8080); with a token, its pages
    /// ask for it.
    #[arg(long)]
    pub(crate) http: Option<SocketAddr>,
    #[command(flatten)]
    pub(crate) http_hosts: DashboardHosts,
}

#[derive(Debug, Args)]
pub(crate) struct WorkerArgs {
    /// The coordinator's URL.
    #[arg(long, default_value = "http://127.0.0.1:50051")]
    pub(crate) coordinator: String,
    /// Evaluation threads [default: all cores].
    #[arg(long)]
    pub(crate) threads: Option<usize>,
    /// A name for the coordinator's workers table [default: the host name].
    #[arg(long)]
    pub(crate) name: Option<String>,
    /// Most work per lease, in seconds of evaluation per thread: larger batches mean fewer round trips,
    /// smaller ones less work redone if this worker dies. Leases hold ten round trips' worth of work
    /// (at least 0.1 s) up to this.
    #[arg(long, default_value_t = 0.5)]
    pub(crate) batch_seconds: f64,
    #[command(flatten)]
    pub(crate) auth: ConnectArgs,
}

impl CoordinatorArgs {
    /// The coordinator's configuration (validated when the coordinator starts).
    pub(crate) fn config(&self) -> Result<CoordinatorConfig> {
        let tls = match (&self.tls_cert, &self.tls_key) {
            (Some(cert), Some(key)) => Some(
                ServerTls::from_files(cert, key, self.tls_client_ca.as_deref())
                    .map_err(|e| CliError::bad_input(e.to_string()))?,
            ),
            _ => None,
        };
        Ok(CoordinatorConfig {
            db: self.db.clone(),
            listen: self.listen,
            lease_timeout: Duration::from_millis(self.lease_timeout_ms),
            max_message_bytes: self.max_message_bytes,
            token: self.auth.resolve()?,
            tls,
            bind_worker_names: self.bind_worker_names,
            ..CoordinatorConfig::default()
        })
    }
}

impl WorkerArgs {
    /// The worker's configuration (validated when the worker starts).
    pub(crate) fn config(&self) -> Result<WorkerConfig> {
        Ok(WorkerConfig {
            batch_seconds: self.batch_seconds,
            token: self.auth.token.resolve()?,
            tls: self.auth.tls()?,
            ..worker_config(self.coordinator.clone(), self.threads, self.name.clone())
        })
    }
}

/// `evoadapt coordinator`: serves until SIGINT/SIGTERM or a fatal database error.
pub(crate) async fn coordinator(args: CoordinatorArgs) -> Result<()> {
    let config = args.config()?;
    let token = config.token.clone();
    let running = evoadapt_coordinator::start(config).await?;
    eprintln!("coordinator listening on {}", running.addr);
    let dashboard = match args.http {
        Some(listen) => {
            let dashboard =
                crate::dashboard::start_local(listen, running.scheduler.clone(), token, args.http_hosts.names.clone())
                    .await?;
            eprintln!("dashboard on http://{}/", dashboard.addr);
            Some(dashboard)
        }
        None => None,
    };
    let stopper = running.stopper();
    tokio::spawn(async move {
        shutdown_signal().await;
        stopper.stop();
    });
    let scheduler = running.scheduler.clone();
    let stopped = running.wait().await;
    if let Some(dashboard) = dashboard {
        dashboard.stop().await?;
    }
    stopped?;
    eprintln!(
        "coordinator stopped: {} results confirmed by other workers, {} by its own evaluation",
        scheduler.cross_checked_count(),
        scheduler.verified_count()
    );
    Ok(())
}

/// `evoadapt worker`: evaluates until SIGINT/SIGTERM, then delivers the batch in hand and reports.
pub(crate) async fn worker(args: WorkerArgs) -> Result<()> {
    let config = args.config()?;
    eprintln!("worker with {} threads for {}", config.threads, config.coordinator);
    let counters = Arc::new(evoadapt_worker::Counters::default());
    let display = progress::worker_throughput(counters.clone());
    let stats = evoadapt_worker::run(config, counters, shutdown_signal()).await;
    if let Some(display) = display {
        display.abort();
    }
    let stats = stats?;
    eprintln!(
        "worker stopped: {} evaluated, {} accepted, {} duplicates, {} dropped, {} failed",
        stats.evaluated, stats.accepted, stats.duplicates, stats.dropped, stats.failed
    );
    Ok(())
}
