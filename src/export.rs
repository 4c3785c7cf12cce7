//! `evoadapt export`: runs, history, genomes or evaluations as CSV or JSON, and a genome as ROS 2
//! parameters. Numbers are written with Rust's shortest round-trip form, so an export read back gives the
//! stored `f64`s bit for bit.

use std::path::{Path, PathBuf};

use anyhow::Result;
use clap::{Args, Subcommand};
use evoadapt_coordinator::Store;
use evoadapt_sim::{GENE_NAMES, METRIC_NAMES, SIM_VERSION};

use crate::output::{csv, write_file, write_stdout};
use crate::replay::{GenomeSource, Resolved};

/// What `export` writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    /// Comma-separated values with a header row.
    Csv,
    /// A JSON array.
    Json,
}

/// `evoadapt export`.
#[derive(Debug, Subcommand)]
#[allow(clippy::large_enum_variant)] // Parsed once per process; boxing would not pay for itself.
pub enum ExportCommand {
    /// Every run.
    ///
    /// Example: evoadapt export runs --db evoadapt.db --format csv --out runs.csv
    Runs(ExportArgs),
    /// A run's generation summaries.
    ///
    /// Example: evoadapt export history 1 --db evoadapt.db --format csv
    History(RunExport),
    /// A run's genomes with their lineage links.
    ///
    /// Example: evoadapt export genomes 1 --db evoadapt.db --format json --out genomes.json
    Genomes(RunExport),
    /// What a run's strategy carried from each generation to the next: CMA-ES's mean, step size,
    /// covariance and evolution paths; DE's population; NSGA-II's survivors (none for the GA and random
    /// search).
    ///
    /// Example: evoadapt export states 1 --db evoadapt.db --format json
    States(RunExport),
    /// A run's evaluations (one row per genome × scenario).
    ///
    /// Example: evoadapt export evaluations 1 --db evoadapt.db --format csv
    Evaluations(RunExport),
    /// A genome as a ROS 2 parameter file for an uncertainty-adapter node.
    ///
    /// Example: evoadapt export ros2 --genome-id 1099537842189 --db evoadapt.db --out adapter.yaml
    Ros2 {
        #[command(flatten)]
        genome: GenomeSource,
        /// The ROS 2 node name the parameters are for.
        #[arg(long, default_value = "uncertainty_adapter")]
        node: String,
        /// Output file [default: standard output].
        #[arg(long)]
        out: Option<PathBuf>,
    },
}

/// Options shared by the table exports.
#[derive(Debug, Args)]
pub struct ExportArgs {
    /// The database.
    #[arg(long, default_value = "evoadapt.db")]
    db: PathBuf,
    /// Output format.
    #[arg(long, value_enum, default_value_t = Format::Csv)]
    format: Format,
    /// Output file [default: standard output].
    #[arg(long)]
    out: Option<PathBuf>,
}

/// A table export of one run.
#[derive(Debug, Args)]
pub struct RunExport {
    /// Run id.
    run: u64,
    #[command(flatten)]
    common: ExportArgs,
}

fn emit(out: Option<&Path>, text: &str) -> Result<()> {
    match out {
        Some(path) => write_file(path, text),
        None => write_stdout(text),
    }
}

fn table<T: serde::Serialize>(
    format: Format,
    header: &[&str],
    rows: &[T],
    csv_row: impl Fn(&T) -> Vec<String>,
) -> Result<String> {
    Ok(match format {
        Format::Json => serde_json::to_string_pretty(rows)? + "\n",
        Format::Csv => csv(header, rows.iter().map(csv_row)),
    })
}

fn opt<T: ToString>(v: Option<T>) -> String {
    v.map(|v| v.to_string()).unwrap_or_default()
}

/// Writes an export.
pub async fn export(command: ExportCommand) -> Result<()> {
    match command {
        ExportCommand::Runs(a) => {
            let runs = Store::open_read_only(&a.db).await?.list_runs(None).await?;
            let header = [
                "run_id",
                "campaign_id",
                "seed",
                "path_index",
                "variant_index",
                "status",
                "generations_done",
                "generations",
                "best_fitness",
                "best_genome_id",
                "validated_genome_id",
                "validation_fitness",
                "sim_version",
            ];
            let text = table(a.format, &header, &runs, |r| {
                vec![
                    r.run_id.to_string(),
                    r.campaign_id.to_string(),
                    r.seed.to_string(),
                    r.path_index.to_string(),
                    r.variant_index.to_string(),
                    r.status.name().to_owned(),
                    r.generations_done.to_string(),
                    r.generations.to_string(),
                    opt(r.best_fitness),
                    opt(r.best_genome_id),
                    opt(r.validated_genome_id),
                    opt(r.validation_fitness),
                    r.sim_version.clone(),
                ]
            })?;
            emit(a.out.as_deref(), &text)
        }
        ExportCommand::History(r) => {
            let history = Store::open_read_only(&r.common.db).await?.history(crate::backend::run_id(r.run)?).await?;
            let header = ["generation", "best_fitness", "mean_fitness", "min_fitness", "std_fitness", "best_genome_id"];
            let text = table(r.common.format, &header, &history, |g| {
                vec![
                    g.generation.to_string(),
                    format!("{:?}", g.best_fitness),
                    format!("{:?}", g.mean_fitness),
                    format!("{:?}", g.min_fitness),
                    format!("{:?}", g.std_fitness),
                    g.best_genome_id.to_string(),
                ]
            })?;
            emit(r.common.out.as_deref(), &text)
        }
        ExportCommand::Genomes(r) => {
            let genomes =
                Store::open_read_only(&r.common.db).await?.genomes_of_run(crate::backend::run_id(r.run)?).await?;
            let mut header = vec!["genome_id", "run_id", "generation", "operator", "parent1", "parent2", "fitness"];
            header.extend(GENE_NAMES);
            // A multi-objective run's genomes carry their front and crowding distance (empty at an end).
            let ranked = genomes.iter().any(|g| g.rank.is_some());
            if ranked {
                header.extend(["front", "crowding"]);
            }
            // Last, so that the columns before it stay where they were: K, or K + racing's when raced.
            header.push("evaluations");
            let text = table(r.common.format, &header, &genomes, |g| {
                let mut row = vec![
                    g.genome_id.to_string(),
                    g.run_id.to_string(),
                    g.generation.to_string(),
                    g.operator.clone(),
                    opt(g.parent_ids.first()),
                    opt(g.parent_ids.get(1)),
                    opt(g.fitness.map(|f| format!("{f:?}"))),
                ];
                row.extend(g.genes.to_array().iter().map(|v| format!("{v:?}")));
                if ranked {
                    row.push(opt(g.rank.map(|r| r.front)));
                    row.push(opt(g.rank.and_then(|r| r.crowding).map(|c| format!("{c:?}"))));
                }
                row.push(g.evaluations.to_string());
                row
            })?;
            emit(r.common.out.as_deref(), &text)
        }
        ExportCommand::States(r) => {
            let states =
                Store::open_read_only(&r.common.db).await?.strategy_states(crate::backend::run_id(r.run)?).await?;
            let text = match r.common.format {
                Format::Json => {
                    let rows = states
                        .iter()
                        .map(|(generation, json)| {
                            let state: serde_json::Value = serde_json::from_str(json)
                                .map_err(|e| anyhow::anyhow!("strategy state of generation {generation}: {e}"))?;
                            Ok(serde_json::json!({ "generation": generation, "state": state }))
                        })
                        .collect::<Result<Vec<_>>>()?;
                    serde_json::to_string_pretty(&rows)? + "\n"
                }
                Format::Csv => csv(
                    &["generation", "state_json"],
                    states.iter().map(|(generation, json)| vec![generation.to_string(), json.clone()]),
                ),
            };
            emit(r.common.out.as_deref(), &text)
        }
        ExportCommand::Evaluations(r) => {
            let rows =
                Store::open_read_only(&r.common.db).await?.evaluations_of_run(crate::backend::run_id(r.run)?).await?;
            let mut header = vec!["genome_id", "scenario_index", "scenario_hash"];
            header.extend(METRIC_NAMES);
            header.extend(["stop", "worker_id", "attempt"]);
            let text = match r.common.format {
                Format::Json => {
                    let json: Vec<_> = rows
                        .iter()
                        .map(|e| {
                            serde_json::json!({
                                "genome_id": e.genome_id, "scenario_index": e.scenario_index,
                                "scenario_hash": e.scenario_hash, "metrics": e.metrics,
                                "worker_id": e.worker_id, "attempt": e.attempt,
                            })
                        })
                        .collect();
                    serde_json::to_string_pretty(&json)? + "\n"
                }
                Format::Csv => csv(
                    &header,
                    rows.iter().map(|e| {
                        let mut row =
                            vec![e.genome_id.to_string(), e.scenario_index.to_string(), e.scenario_hash.clone()];
                        row.extend(e.metrics.numbers().iter().map(|v| format!("{v:?}")));
                        row.extend([e.metrics.stop.name().to_owned(), e.worker_id.clone(), e.attempt.to_string()]);
                        row
                    }),
                ),
            };
            emit(r.common.out.as_deref(), &text)
        }
        ExportCommand::Ros2 { genome, node, out } => {
            let resolved = genome.resolve().await?;
            emit(out.as_deref(), &ros2_yaml(&node, &resolved))
        }
    }
}

/// A ROS 2 parameter file (`ros2 run ... --ros-args --params-file FILE`).
pub(crate) fn ros2_yaml(node: &str, resolved: &Resolved) -> String {
    let origin = match &resolved.record {
        Some(r) => format!(
            "genome {} of run {}, generation {}, fitness {}",
            r.genome_id,
            r.run_id,
            r.generation,
            opt(r.fitness.map(|f| format!("{f:.4}")))
        ),
        None => resolved.label.clone(),
    };
    let mut out = format!(
        "# Uncertainty adapter evolved with evoadapt ({origin}; simulator {SIM_VERSION}).\n\
         # Each command x becomes clamp(x * (1 - W * max(0, u - O))) with u the Frobenius norm of the pose\n\
         # covariance; the look-ahead is clamped to [l_min, l_max], velocity to [0, v], |omega| to [0, |omega|].\n\
         {node}:\n  ros__parameters:\n"
    );
    for (name, value) in GENE_NAMES.iter().zip(resolved.genome.to_array()) {
        out.push_str(&format!("    {name}: {value:?}\n"));
    }
    out
}
