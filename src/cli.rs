//! The command line: `evoadapt`'s subcommands, each with the arguments its module defines beside its run
//! (the argument types several share are in `args`), and `--version`.

use clap::{Parser, Subcommand};

use crate::evolve::EvolveArgs;
use crate::query::{BestQuery, GenomeQuery, QueryArgs, RunQuery};
use crate::remote::{RunControl, SubmitArgs, WatchArgs};
use crate::serve::{CoordinatorArgs, WorkerArgs};
use crate::{export, replay, reproduce};

#[derive(Debug, Parser)]
#[command(
    name = "evoadapt",
    version = version_text(),
    about = "Evolve localization-uncertainty adapters for path-following robots."
)]
pub(crate) struct Cli {
    #[command(subcommand)]
    pub(crate) command: Command,
}

/// `--version`: the release and the three versions that decide what it can read and talk to: the
/// database schema it writes, the worker protocol, and the simulator whose scoring a run keeps from
/// start to end. The release number moves whenever one of them does.
fn version_text() -> &'static str {
    static TEXT: std::sync::LazyLock<String> = std::sync::LazyLock::new(|| {
        format!(
            "{} (database schema {}, protocol {}, simulator {})",
            env!("CARGO_PKG_VERSION"),
            evoadapt_coordinator::store::newest_schema(),
            evoadapt_proto::PROTOCOL_VERSION,
            evoadapt_sim::SIM_VERSION
        )
    });
    &TEXT
}

#[derive(Debug, Subcommand)]
pub(crate) enum Command {
    /// Run the paper's experiment (or a configured campaign) in one process on a local SQLite file.
    ///
    /// Example: evoadapt evolve --db paper.db
    Evolve(EvolveArgs),
    /// Serve campaigns to workers over gRPC, storing everything in a SQLite file.
    ///
    /// Example: evoadapt coordinator --db evoadapt.db --listen 0.0.0.0:50051
    Coordinator(CoordinatorArgs),
    /// Evaluate genomes for a coordinator on all cores.
    ///
    /// Example: evoadapt worker --coordinator http://10.0.0.5:50051
    Worker(WorkerArgs),
    /// Submit a campaign to a running coordinator.
    ///
    /// Example: evoadapt submit --coordinator http://127.0.0.1:50051 --seeds 1,2 --generations 10
    Submit(SubmitArgs),
    /// Follow a campaign's progress until it ends.
    ///
    /// Example: evoadapt watch 1 --coordinator http://127.0.0.1:50051
    Watch(WatchArgs),
    /// Pause a run: no more of its evaluations are leased until it is resumed.
    ///
    /// Example: evoadapt pause 3 --coordinator http://127.0.0.1:50051
    Pause(RunControl),
    /// Resume a paused run.
    ///
    /// Example: evoadapt resume 3 --coordinator http://127.0.0.1:50051
    Resume(RunControl),
    /// Cancel a run for good.
    ///
    /// Example: evoadapt cancel 3 --coordinator http://127.0.0.1:50051
    Cancel(RunControl),
    /// Serve the browser dashboard of a database file (read-only, also while another process writes it)
    /// or of a live coordinator.
    ///
    /// Example: evoadapt dashboard --db evoadapt.db --listen 127.0.0.1:8080
    Dashboard(crate::dashboard::DashboardArgs),
    /// Regenerate docs/REPRODUCTION.md and its figures: the paper's experiment and findings, then
    /// generalization, per-generation paths and GNSS fix states.
    ///
    /// Example: evoadapt reproduce --out docs
    Reproduce(reproduce::ReproduceArgs),
    /// Replay one evaluation of a genome (or the baseline) and print its metrics.
    ///
    /// Example: evoadapt simulate --baseline --preset gnss --trace baseline.csv
    Simulate(replay::SimulateArgs),
    /// Draw a figure as SVG.
    ///
    /// Example: evoadapt plot history 1 2 --db evoadapt.db --out history.svg
    #[command(subcommand)]
    Plot(replay::PlotCommand),
    /// Export runs, history, genomes or evaluations (CSV, JSON), or a genome as ROS 2 parameters.
    ///
    /// Example: evoadapt export genomes 1 --db evoadapt.db --format csv --out genomes.csv
    #[command(subcommand)]
    Export(export::ExportCommand),
    /// List campaigns, with how many of their runs have ended.
    ///
    /// Example: evoadapt campaigns --db evoadapt.db
    Campaigns(QueryArgs),
    /// List runs.
    ///
    /// Example: evoadapt runs --db evoadapt.db
    Runs(QueryArgs),
    /// Fitness history of a run, one row per generation.
    ///
    /// Example: evoadapt history 1 --db evoadapt.db --json
    History(RunQuery),
    /// A genome and all its ancestors.
    ///
    /// Example: evoadapt lineage 1099512676352 --db evoadapt.db
    Lineage(GenomeQuery),
    /// The best genomes of a run.
    ///
    /// Example: evoadapt best 1 --db evoadapt.db --limit 5
    Best(BestQuery),
    /// The Pareto front of a run's genomes over stored metrics: what no other genome beats in every
    /// objective at once (default: distance up, mean cross-track error down).
    ///
    /// Example: evoadapt front 1 --db evoadapt.db --objectives distance_m:max,mean_cross_track_m:min
    Front(crate::front::FrontArgs),
    /// Upgrade a database file written by an older evoadapt to this release's schema, keeping a copy of
    /// it as it was (`FILE.pre-schema-N.db`).
    ///
    /// Example: evoadapt migrate evoadapt.db
    Migrate(crate::migrate::MigrateArgs),
    /// Results of quarantined workers that nobody confirmed in a run's completed generations (exit 0 with
    /// "nothing tainted" when there are none).
    ///
    /// Example: evoadapt audit 1 --db evoadapt.db
    Audit(RunQuery),
}
