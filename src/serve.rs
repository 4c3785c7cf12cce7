//! The long-running commands: `coordinator` and `worker`, and the signals that stop them.

use std::sync::Arc;

use anyhow::Result;

use crate::cli::{CoordinatorArgs, WorkerArgs};
use crate::progress;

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

/// Resolves at the first SIGINT (Ctrl-C) or SIGTERM.
pub(crate) async fn shutdown_signal() {
    #[cfg(unix)]
    {
        let mut term = match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(s) => s,
            Err(_) => return std::future::pending().await,
        };
        tokio::select! {
            _ = tokio::signal::ctrl_c() => {}
            _ = term.recv() => {}
        }
    }
    #[cfg(not(unix))]
    {
        let _ = tokio::signal::ctrl_c().await;
    }
}
