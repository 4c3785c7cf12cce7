//! The `evoadapt` command line: coordinator, worker, embedded evolution, campaign submission and queries.
//!
//! `main` only parses, sets up logging and the runtime, dispatches, and maps the error (if any) to one
//! line on stderr and an exit code ([`exit`]); each job lives in its own module.

use std::process::ExitCode;

use anyhow::Result;
use clap::Parser;

mod args;
mod backend;
mod cli;
mod dashboard;
mod evolve;
mod exit;
mod export;
mod front;
mod migrate;
mod output;
mod plot;
mod progress;
mod query;
mod recording;
mod remote;
mod replay;
mod reproduce;
mod serve;
mod signal;

use cli::{Cli, Command};
use exit::ExitKind;

// Why jemalloc: see the `jemalloc` feature in Cargo.toml.
#[cfg(all(feature = "jemalloc", not(target_env = "msvc")))]
#[global_allocator]
static ALLOCATOR: tikv_jemallocator::Jemalloc = tikv_jemallocator::Jemalloc;

fn main() -> ExitCode {
    let cli = Cli::parse();
    // Services log their lifecycle by default; one-shot commands only warnings. `evolve` and `reproduce`
    // run a coordinator in-process whose failed answers reach the user as this command's error, so its log
    // of failed requests would say each one twice. EVOADAPT_LOG overrides.
    let default_filter = match cli.command {
        Command::Coordinator(_) | Command::Worker(_) => "warn,evoadapt=info",
        Command::Evolve(_) | Command::Reproduce(_) => "warn,evoadapt_coordinator::error=off",
        _ => "warn",
    };
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_env("EVOADAPT_LOG").unwrap_or_else(|_| default_filter.into()),
        )
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
    let runtime = match tokio::runtime::Runtime::new() {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: cannot start the async runtime: {e}");
            return ExitCode::from(ExitKind::Failure.code());
        }
    };
    let result = runtime.block_on(dispatch(cli.command));
    // Tasks still running in the background (an embedded worker delivering results to a coordinator that
    // stopped) end with the runtime before the error is printed, so that the error is the last line.
    runtime.shutdown_timeout(std::time::Duration::from_secs(1));
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(error) => {
            let kind = exit::kind_of(&error);
            if kind != ExitKind::ReaderGone {
                eprintln!("error: {}", exit::one_line(&error));
            }
            ExitCode::from(kind.code())
        }
    }
}

async fn dispatch(command: Command) -> Result<()> {
    match command {
        Command::Evolve(args) => evolve::evolve(args).await,
        Command::Migrate(args) => migrate::migrate(args).await,
        Command::Front(args) => front::front(args).await,
        Command::Coordinator(args) => serve::coordinator(args).await,
        Command::Worker(args) => serve::worker(args).await,
        Command::Submit(args) => remote::submit(args).await,
        Command::Watch(args) => remote::watch_campaign(args).await,
        Command::Pause(args) => remote::control(args, |mut c, r| Box::pin(async move { c.pause_run(r).await })).await,
        Command::Resume(args) => remote::control(args, |mut c, r| Box::pin(async move { c.resume_run(r).await })).await,
        Command::Cancel(args) => remote::control(args, |mut c, r| Box::pin(async move { c.cancel_run(r).await })).await,
        Command::Reproduce(args) => reproduce::reproduce(args).await,
        Command::Dashboard(args) => dashboard::dashboard(args).await,
        Command::Simulate(args) => replay::simulate(args).await,
        Command::Plot(command) => replay::plot(command).await,
        Command::Export(command) => export::export(command).await,
        Command::Campaigns(args) => query::campaigns(args).await,
        Command::Runs(args) => query::runs(args).await,
        Command::History(args) => query::history(args).await,
        Command::Lineage(args) => query::lineage(args).await,
        Command::Audit(args) => query::audit(args).await,
        Command::Best(args) => query::best(args).await,
    }
}
