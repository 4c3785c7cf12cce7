//! The browser dashboard: `evoadapt dashboard --db FILE | --coordinator URL`, and `--http ADDR` on
//! `coordinator` and `evolve`.
//!
//! Pages are rendered on the server: HTML by maud, which escapes every string it splices in (campaign and
//! worker names are the users' own text), charts as SVG by the same plotting code as `evoadapt plot`,
//! served as images. One small embedded script (`assets/dashboard.js`) follows server-sent events to
//! update numbers, append history rows and reload the history chart when a generation completes, and
//! sorts and filters tables. Nothing is fetched from the network: both assets are compiled in.
//!
//! Records come through the command line's [`Backend`] (a database file read-only, or a coordinator over
//! gRPC), so the dashboard shows exactly what `runs`, `history`, `lineage` and `best` print. Queries are
//! the paged, indexed ones: a population is one generation, a lineage a few levels of parents.

mod gate;
mod pages;
mod routes;
mod source;
mod tradeoffs;

use std::net::SocketAddr;
use std::sync::Arc;

use anyhow::{Context, Result};
use clap::Args;
use evoadapt_coordinator::service::StreamSlots;
use evoadapt_proto::auth::Token;
use tokio::sync::watch;

use crate::args::{DashboardHosts, Location};
use crate::backend::Backend;
pub(crate) use source::{Control, Source};

/// `evoadapt dashboard`.
#[derive(Debug, Args)]
pub(crate) struct DashboardArgs {
    #[command(flatten)]
    location: Location,
    /// Address to serve the dashboard on (loopback unless you mean to share it; with a token the pages
    /// then ask for it).
    #[arg(long, default_value = "127.0.0.1:8080")]
    listen: SocketAddr,
    #[command(flatten)]
    hosts: DashboardHosts,
}

/// `evoadapt dashboard`: serves until SIGINT/SIGTERM.
pub(crate) async fn dashboard(args: DashboardArgs) -> Result<()> {
    let reads = args.location.open().await?;
    let control = match &reads {
        Backend::Live(client) => Control::Remote(client.clone()),
        Backend::File(_) => Control::ReadOnly,
    };
    let token = args.location.auth.token.resolve()?;
    let running = start(args.listen, Source { reads, control }, token, args.hosts.names).await?;
    eprintln!("dashboard on http://{}/", running.addr);
    crate::signal::shutdown_signal().await;
    running.stop().await
}

/// A dashboard being served.
pub(crate) struct RunningDashboard {
    /// Where it listens.
    pub(crate) addr: SocketAddr,
    stop: watch::Sender<bool>,
    task: tokio::task::JoinHandle<std::io::Result<()>>,
}

impl RunningDashboard {
    /// Ends its event streams and stops serving.
    pub(crate) async fn stop(self) -> Result<()> {
        let _ = self.stop.send(true);
        self.task.await.context("the dashboard task failed")?.context("the dashboard stopped serving")
    }
}

/// Starts serving `source` on `listen`; with `token`, every page asks for it first. Requests must name
/// a loopback name, an IP address or one of `hosts` in `Host`.
pub(crate) async fn start(
    listen: SocketAddr,
    source: Source,
    token: Option<Token>,
    hosts: Vec<String>,
) -> Result<RunningDashboard> {
    if let Some(weakness) = token.as_ref().and_then(Token::weakness) {
        return Err(crate::exit::CliError::bad_input(format!("the dashboard's token {weakness}")).into());
    }
    let listener = tokio::net::TcpListener::bind(listen)
        .await
        .map_err(|e| crate::exit::CliError::bad_input(format!("cannot serve the dashboard on {listen}: {e}")))?;
    let addr = listener.local_addr()?;
    let (stop, stopped) = watch::channel(false);
    let app = routes::router(routes::App {
        source,
        gate: gate::Gate::new(token, hosts),
        stopped: stopped.clone(),
        streams: StreamSlots::new(routes::MAX_EVENT_STREAMS, routes::MAX_EVENT_STREAMS_PER_CLIENT, "event streams"),
    });
    let mut on_stop = stopped;
    let task = tokio::spawn(async move {
        axum::serve(listener, app.into_make_service_with_connect_info::<SocketAddr>())
            .with_graceful_shutdown(async move {
                let _ = on_stop.wait_for(|s| *s).await;
            })
            .await
    });
    Ok(RunningDashboard { addr, stop, task })
}

/// The dashboard of a coordinator in this process, reading its database through the scheduler's
/// read-only pool and controlling runs through the scheduler itself.
pub(crate) async fn start_local(
    listen: SocketAddr,
    scheduler: Arc<evoadapt_coordinator::scheduler::Scheduler>,
    token: Option<Token>,
    hosts: Vec<String>,
) -> Result<RunningDashboard> {
    let source = Source { reads: Backend::File(scheduler.store().clone()), control: Control::Local(scheduler) };
    start(listen, source, token, hosts).await
}
