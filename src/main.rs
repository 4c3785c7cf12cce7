//! The `evoadapt` command line: coordinator, worker, embedded evolution, campaign submission and queries.
//!
//! `main` only parses, sets up logging and the runtime, dispatches, and maps the error (if any) to one
//! line on stderr and an exit code ([`exit`]); each job lives in its own module.

use std::process::ExitCode;

use anyhow::Result;
use clap::Parser;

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
mod recording;
mod remote;
mod replay;
mod reproduce;
mod serve;

use backend::{genome_id, run_id};
use cli::{Cli, Command};
use exit::ExitKind;
use output::{print_genomes, print_history, print_runs};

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
        Command::Watch(args) => {
            let mut client = backend::connect(&args.coordinator, Some(&args.auth)).await?;
            remote::no_failed_runs(&remote::watch(&mut client, args.campaign).await?)
        }
        Command::Pause(args) => remote::control(args, |mut c, r| Box::pin(async move { c.pause_run(r).await })).await,
        Command::Resume(args) => remote::control(args, |mut c, r| Box::pin(async move { c.resume_run(r).await })).await,
        Command::Cancel(args) => remote::control(args, |mut c, r| Box::pin(async move { c.cancel_run(r).await })).await,
        Command::Reproduce(args) => reproduce::reproduce(args).await,
        Command::Dashboard(args) => dashboard::dashboard(args).await,
        Command::Simulate(args) => replay::simulate(args).await,
        Command::Plot(command) => replay::plot(command).await,
        Command::Export(command) => export::export(command).await,
        Command::Campaigns(args) => {
            let campaigns = args.source.location.open().await?.list_campaigns().await?;
            output::print_campaigns(&campaigns, args.source.json)
        }
        Command::Runs(args) => {
            let runs = args.source.location.open().await?.list_runs().await?;
            print_runs(&runs, args.source.json)
        }
        Command::History(args) => {
            let mut source = args.source.location.open().await?;
            let run = source.run(run_id(args.run)?).await?;
            print_history(&source.history(run.run_id).await?, args.source.json)?;
            if let Some(failure) = &run.failure {
                eprintln!("run {} failed after {} generations: {failure}", run.run_id, run.generations_done);
            }
            Ok(())
        }
        Command::Lineage(args) => {
            let genomes = args.source.location.open().await?.lineage(genome_id(args.genome)?, args.depth).await?;
            print_genomes(&genomes, args.source.json)
        }
        Command::Audit(args) => {
            let tainted = args.source.location.open().await?.audit(run_id(args.run)?).await?;
            output::print_audit(args.run, &tainted, args.source.json)
        }
        Command::Best(args) => {
            let mut backend = args.source.location.open().await?;
            let run = backend.run(run_id(args.run)?).await?;
            let mut genomes = backend.best(run.run_id, None, 0, args.limit).await?.0;
            // The adapter the run reports comes first, then the others by training fitness.
            if let (Some(reported), false) = (run.validated_genome_id, args.by_training) {
                genomes.retain(|g| g.genome_id != reported);
                genomes.truncate(args.limit.saturating_sub(1) as usize);
                genomes.insert(0, backend.genome(reported).await?);
            }
            if !args.source.json {
                output::print_reported(&run, args.by_training)?;
            }
            print_genomes(&genomes, args.source.json)
        }
    }
}
