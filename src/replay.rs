//! Replaying one evaluation (`simulate`), drawing figures (`plot`) and exporting records (`export`).

use std::path::{Path, PathBuf};

use anyhow::{Result, bail};
use clap::{Args, Subcommand};
use evoadapt_coordinator::model::GenomeRecord;
use evoadapt_coordinator::{RunConfig, Store};
use evoadapt_sim::{GENE_NAMES, Genome, PreparedScenario, SIM_VERSION, Scenario, TraceRow};

use crate::exit::CliError;
use crate::output::{outln, write_stdout};
use crate::plot;

/// Which genome to replay.
#[derive(Debug, Args)]
pub struct GenomeSource {
    /// A genome file: JSON or TOML with the nine named genes (w_v, w_omega, o_v, o_omega, l_b, l_min,
    /// l_max, w_l, o_l).
    #[arg(long, conflicts_with_all = ["genome_id", "baseline"])]
    genome: Option<PathBuf>,
    /// A stored genome, read from `--db` or `--coordinator`; its run's scenario is the default scenario.
    #[arg(long, conflicts_with = "baseline")]
    genome_id: Option<u64>,
    /// The paper's non-adapted baseline (fixed look-ahead 2.65 m).
    #[arg(long)]
    baseline: bool,
    #[command(flatten)]
    location: crate::cli::Location,
}

/// Which scenario to replay on.
#[derive(Debug, Args)]
pub struct ScenarioSource {
    /// A scenario file (JSON or TOML, the fields of evoadapt_sim::Scenario).
    #[arg(long, conflicts_with = "preset")]
    scenario: Option<PathBuf>,
    /// A scenario preset: paper, gnss, nominal, tiny [default: paper, or the genome's run].
    #[arg(long)]
    preset: Option<String>,
}

/// A genome and a scenario to replay it on.
#[derive(Debug, Args)]
pub struct Replay {
    #[command(flatten)]
    genome: GenomeSource,
    #[command(flatten)]
    scenario: ScenarioSource,
}

impl Replay {
    /// The genome and its scenario (the genome's run's, unless one is named), built and validated.
    async fn prepare(&self) -> Result<(Resolved, PreparedScenario)> {
        let resolved = self.genome.resolve().await?;
        let scenario = self.scenario.resolve(resolved.run_scenario.clone())?;
        let prepared = PreparedScenario::new(&scenario)?;
        Ok((resolved, prepared))
    }
}

/// A genome ready to evaluate, with where it came from.
struct Resolved {
    label: String,
    genome: Genome,
    /// The scenario of the genome's run, for stored genomes.
    run_scenario: Option<Scenario>,
    record: Option<GenomeRecord>,
}

fn read_structured<T: serde::de::DeserializeOwned>(path: &Path, what: &str) -> Result<T> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| CliError::bad_input(format!("cannot read {what} file {}: {e}", path.display())))?;
    let parsed = if path.extension().is_some_and(|e| e == "json") {
        serde_json::from_str(&text).map_err(|e| e.to_string())
    } else {
        toml::from_str(&text).map_err(|e| evoadapt_coordinator::campaign::toml_error_line(&text, &e))
    };
    parsed.map_err(|e| CliError::bad_input(format!("{what} file {}: {e}", path.display())).into())
}

impl GenomeSource {
    async fn resolve(&self) -> Result<Resolved> {
        if let Some(path) = &self.genome {
            let genome: Genome = read_structured(path, "genome")?;
            genome.validate().map_err(|e| CliError::bad_input(format!("{}: {e}", path.display())))?;
            return Ok(Resolved { label: "adapted".into(), genome, run_scenario: None, record: None });
        }
        if let Some(id) = self.genome_id {
            let mut backend = self.location.open().await?;
            let record = backend.genome(crate::backend::genome_id(id)?).await?;
            let run = backend.run(record.run_id).await?;
            let config: RunConfig = serde_json::from_str(&run.config_json)?;
            return Ok(Resolved {
                label: format!("genome {id}"),
                genome: record.genes,
                run_scenario: Some(config.scenario(record.generation, 0)),
                record: Some(record),
            });
        }
        if self.baseline {
            return Ok(Resolved {
                label: "baseline".into(),
                genome: Genome::baseline(),
                run_scenario: None,
                record: None,
            });
        }
        bail!(CliError::bad_input("name a genome: --genome FILE, --genome-id ID --db FILE, or --baseline"))
    }
}

impl ScenarioSource {
    fn resolve(&self, fallback: Option<Scenario>) -> Result<Scenario> {
        let scenario = match (&self.scenario, &self.preset, fallback) {
            (Some(path), _, _) => read_structured(path, "scenario")?,
            (None, Some(name), _) => Scenario::preset(name).map_err(|e| CliError::bad_input(e.to_string()))?,
            (None, None, Some(run)) => run,
            (None, None, None) => Scenario::default(),
        };
        scenario.validate().map_err(|e| CliError::bad_input(e.to_string()))?;
        Ok(scenario)
    }
}

/// `evoadapt simulate`.
#[derive(Debug, Args)]
pub struct SimulateArgs {
    #[command(flatten)]
    replay: Replay,
    /// Write every control tick to this CSV file.
    #[arg(long)]
    trace: Option<PathBuf>,
    /// Print the metrics as JSON.
    #[arg(long)]
    json: bool,
}

/// Replays one evaluation and prints its metrics.
pub async fn simulate(args: SimulateArgs) -> Result<()> {
    let (resolved, prepared) = args.replay.prepare().await?;
    let scenario = prepared.scenario();
    let (metrics, trace) = prepared.evaluate_traced(&resolved.genome)?;
    if let Some(path) = &args.trace {
        write_file(path, &trace_csv(&trace))?;
    }
    if args.json {
        outln!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({
                "genome": resolved.genome,
                "scenario_hash": scenario.content_hash(),
                "sim_version": SIM_VERSION,
                "metrics": metrics,
            }))?
        )?;
    } else {
        outln!("{} on scenario {}", resolved.label, &scenario.content_hash()[..12])?;
        outln!(
            "fitness {:.3}  distance {:.2} m  mean xte {:.3} m  max xte {:.3} m  time {:.2} s  stop {}",
            metrics.fitness,
            metrics.distance_m,
            metrics.mean_cross_track_m,
            metrics.max_cross_track_m,
            metrics.sim_time_s,
            metrics.stop.name()
        )?;
    }
    Ok(())
}

fn write_file(path: &Path, contents: &str) -> Result<()> {
    std::fs::write(path, contents)
        .map_err(|e| CliError::failure(format!("cannot write {}: {e}", path.display())).into())
}

/// CSV text: a header and rows, fields quoted when they contain a comma or a quote.
fn csv(header: &[&str], rows: impl Iterator<Item = Vec<String>>) -> String {
    let quote = |f: &str| {
        if f.contains([',', '"', '\n']) { format!("\"{}\"", f.replace('"', "\"\"")) } else { f.to_owned() }
    };
    let mut out = header.join(",");
    out.push('\n');
    for row in rows {
        out.push_str(&row.iter().map(|f| quote(f)).collect::<Vec<_>>().join(","));
        out.push('\n');
    }
    out
}

fn trace_csv(trace: &[TraceRow]) -> String {
    let header = [
        "t",
        "true_x",
        "true_y",
        "true_theta",
        "est_x",
        "est_y",
        "est_theta",
        "uncertainty",
        "lookahead_nominal_m",
        "lookahead_m",
        "v_command",
        "omega_command",
        "v_adapted",
        "omega_adapted",
        "speed",
        "cross_track_m",
        "condition",
    ];
    csv(
        &header,
        trace.iter().map(|r| {
            let mut row: Vec<String> = [r.t]
                .iter()
                .chain(&r.true_pose)
                .chain(&r.estimated_pose)
                .chain(&[
                    r.uncertainty,
                    r.lookahead_nominal_m,
                    r.lookahead_m,
                    r.v_command,
                    r.omega_command,
                    r.v_adapted,
                    r.omega_adapted,
                    r.speed,
                    r.cross_track_m,
                ])
                .map(|v| format!("{v:?}"))
                .collect();
            row.push(r.condition.name().to_owned());
            row
        }),
    )
}

/// `evoadapt plot`.
#[derive(Debug, Subcommand)]
pub enum PlotCommand {
    /// Max and mean fitness per generation of one or more runs (paper Fig. 6).
    ///
    /// Example: evoadapt plot history 1 2 3 --db evoadapt.db --out history.svg
    History {
        /// Run ids.
        #[arg(required = true)]
        runs: Vec<u64>,
        #[command(flatten)]
        location: crate::cli::Location,
        /// Output SVG file.
        #[arg(long)]
        out: PathBuf,
    },
    /// The adapted controller's and the baseline's trajectories against the path (paper Fig. 4).
    ///
    /// Example: evoadapt plot trajectory --genome-id 1099537842189 --db evoadapt.db --out trajectory.svg
    Trajectory {
        #[command(flatten)]
        replay: Replay,
        /// Output SVG file.
        #[arg(long)]
        out: PathBuf,
    },
    /// Commanded vs adapted velocities, look-ahead and u over time (paper Figs. 5 and 8).
    ///
    /// Example: evoadapt plot commands --genome best.toml --preset gnss --out commands.svg
    Commands {
        #[command(flatten)]
        replay: Replay,
        /// Output SVG file.
        #[arg(long)]
        out: PathBuf,
    },
    /// A scenario's path with start and end marked (paper Fig. 3).
    ///
    /// Example: evoadapt plot path --preset paper --out path.svg
    Path {
        #[command(flatten)]
        scenario: ScenarioSource,
        /// Output SVG file.
        #[arg(long)]
        out: PathBuf,
    },
}

/// Draws a figure.
pub async fn plot(command: PlotCommand) -> Result<()> {
    let (out, svg) = match command {
        PlotCommand::History { runs, location, out } => {
            let mut backend = location.open().await?;
            let mut series = Vec::new();
            for run in runs {
                let info = backend.run(crate::backend::run_id(run)?).await?;
                series.push((format!("run {run} (seed {})", info.seed), backend.history(info.run_id).await?));
            }
            (out, plot::fitness_history(&series)?)
        }
        PlotCommand::Trajectory { replay, out } => {
            let (resolved, prepared) = replay.prepare().await?;
            let (adapted, adapted_trace) = prepared.evaluate_traced(&resolved.genome)?;
            let (baseline, baseline_trace) = prepared.evaluate_traced(&Genome::baseline())?;
            let title = format!(
                "{}: {:.1} m, mean xte {:.3} m ({}) vs baseline: {:.1} m ({})",
                resolved.label,
                adapted.distance_m,
                adapted.mean_cross_track_m,
                adapted.stop.name(),
                baseline.distance_m,
                baseline.stop.name()
            );
            let traces = [
                (resolved.label.clone(), adapted_trace.as_slice()),
                ("baseline".to_owned(), baseline_trace.as_slice()),
            ];
            (out, plot::trajectories(prepared.path().points(), &traces, &title)?)
        }
        PlotCommand::Commands { replay, out } => {
            let (resolved, prepared) = replay.prepare().await?;
            let (_, trace) = prepared.evaluate_traced(&resolved.genome)?;
            (out, plot::commands(&trace, &format!("{}: commands and uncertainty over time", resolved.label))?)
        }
        PlotCommand::Path { scenario, out } => {
            let scenario = scenario.resolve(None)?;
            let prepared = PreparedScenario::new(&scenario)?;
            let title = format!("path: {:.0} m", prepared.path().length());
            (out, plot::trajectories(prepared.path().points(), &[], &title)?)
        }
    };
    write_file(&out, &svg)?;
    eprintln!("wrote {}", out.display());
    Ok(())
}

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
                row
            })?;
            emit(r.common.out.as_deref(), &text)
        }
        ExportCommand::Evaluations(r) => {
            let rows =
                Store::open_read_only(&r.common.db).await?.evaluations_of_run(crate::backend::run_id(r.run)?).await?;
            let header = [
                "genome_id",
                "scenario_index",
                "scenario_hash",
                "fitness",
                "distance_m",
                "mean_cross_track_m",
                "max_cross_track_m",
                "sim_time_s",
                "stop",
                "worker_id",
                "attempt",
            ];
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
                        vec![
                            e.genome_id.to_string(),
                            e.scenario_index.to_string(),
                            e.scenario_hash.clone(),
                            format!("{:?}", e.metrics.fitness),
                            format!("{:?}", e.metrics.distance_m),
                            format!("{:?}", e.metrics.mean_cross_track_m),
                            format!("{:?}", e.metrics.max_cross_track_m),
                            format!("{:?}", e.metrics.sim_time_s),
                            e.metrics.stop.name().to_owned(),
                            e.worker_id.clone(),
                            e.attempt.to_string(),
                        ]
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
fn ros2_yaml(node: &str, resolved: &Resolved) -> String {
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
