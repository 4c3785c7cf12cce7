//! Replaying one evaluation (`simulate`) and drawing figures (`plot`), from a genome and a scenario named
//! on the command line.

use std::path::{Path, PathBuf};

use anyhow::{Result, bail};
use clap::{Args, Subcommand};
use evoadapt_coordinator::RunConfig;
use evoadapt_coordinator::model::GenomeRecord;
use evoadapt_sim::{Genome, Metrics, PreparedScenario, SIM_VERSION, Scenario, TraceRow};

use crate::exit::CliError;
use crate::output::{csv, outln, write_file};
use crate::plot;
use crate::recording;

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
    location: crate::args::Location,
}

/// Which scenario to replay on.
#[derive(Debug, Args)]
pub struct ScenarioSource {
    /// A scenario file (JSON or TOML, the fields of evoadapt_sim::Scenario).
    #[arg(long, conflicts_with = "preset")]
    scenario: Option<PathBuf>,
    /// A scenario preset: paper, gnss, nominal, tiny, rally [default: paper, or the genome's run].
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
pub(crate) struct Resolved {
    pub(crate) label: String,
    pub(crate) genome: Genome,
    /// The scenario of the genome's run, for stored genomes.
    pub(crate) run_scenario: Option<Scenario>,
    pub(crate) record: Option<GenomeRecord>,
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

impl Resolved {
    /// A stored genome, without its run's scenario.
    pub(crate) fn stored(record: GenomeRecord) -> Resolved {
        Resolved {
            label: format!("genome {}", record.genome_id),
            genome: record.genes,
            run_scenario: None,
            record: Some(record),
        }
    }
}

impl GenomeSource {
    /// The named genome: from a file, the store, or the baseline.
    pub(crate) async fn resolve(&self) -> Result<Resolved> {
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
    /// Record the evaluation as MCAP, for Foxglove: path, true and estimated poses, covariance ellipse,
    /// look-ahead point, commands and events on the simulated timeline.
    #[arg(long)]
    mcap: Option<PathBuf>,
    /// With --mcap: the non-adapted baseline on the same scenario as a second set of topics
    /// (/baseline/...), to compare on one timeline.
    #[arg(long, requires = "mcap")]
    with_baseline: bool,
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
        write_file(path, trace_csv(&trace))?;
    }
    if let Some(path) = &args.mcap {
        write_file(path, recording(&prepared, &resolved, (&metrics, &trace), args.with_baseline)?)?;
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

/// The MCAP recording of `resolved`'s evaluation (its metrics and trace), with the baseline's when asked.
pub(crate) fn recording(
    prepared: &PreparedScenario,
    resolved: &Resolved,
    (metrics, trace): (&Metrics, &[TraceRow]),
    with_baseline: bool,
) -> Result<Vec<u8>> {
    let adapted = recording::Evaluation { label: &resolved.label, genome: resolved.genome, trace, metrics };
    let baseline = with_baseline.then(|| prepared.evaluate_traced(&Genome::baseline())).transpose()?;
    let baseline = baseline.as_ref().map(|(metrics, trace)| recording::Evaluation::baseline(trace, metrics));
    recording::record(prepared, &adapted, baseline.as_ref())
}

pub(crate) fn trace_csv(trace: &[TraceRow]) -> String {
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
        "steering_command_rad",
        "speed",
        "cross_track_m",
        "condition",
        "reported_var_x",
        "reported_var_y",
        "reported_var_theta",
        "lookahead_x",
        "lookahead_y",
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
                    r.steering_command_rad,
                    r.speed,
                    r.cross_track_m,
                ])
                .map(|v| format!("{v:?}"))
                .collect();
            row.push(r.condition.name().to_owned());
            row.extend(r.reported_variance.iter().chain(&r.lookahead_point).map(|v| format!("{v:?}")));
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
        location: crate::args::Location,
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
    /// A recording (`simulate --mcap`) at one moment, as Foxglove's 3D panel shows it: the path, the last
    /// seconds of the true and estimated positions, the reported covariance ellipse and the look-ahead
    /// point, drawn from the file's own messages.
    ///
    /// Example: evoadapt plot recording outage.mcap --at 118 --out outage.svg
    Recording {
        /// An MCAP file written by `evoadapt simulate --mcap` or the dashboard.
        file: PathBuf,
        /// The moment to draw, simulated seconds [default: where the estimate is farthest from the true
        /// position].
        #[arg(long)]
        at: Option<f64>,
        /// How many seconds of positions before it to draw.
        #[arg(long, default_value_t = 20.0)]
        window: f64,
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
        PlotCommand::Recording { file, at, window, out } => {
            let bytes = std::fs::read(&file)
                .map_err(|e| CliError::bad_input(format!("cannot read recording {}: {e}", file.display())))?;
            let recorded =
                recording::read(&bytes).map_err(|e| CliError::bad_input(format!("{}: {e:#}", file.display())))?;
            if !(window.is_finite() && window > 0.0) {
                bail!(CliError::bad_input(format!("--window must be a positive number of seconds, not {window}")));
            }
            let ticks = &recorded.evaluations[0].ticks;
            let (first, last) = (ticks[0].t, ticks[ticks.len() - 1].t);
            let at = match at {
                Some(at) if (first..=last).contains(&at) => at,
                Some(at) => {
                    bail!(CliError::bad_input(format!("--at {at}: the recording runs from {first} to {last} s")))
                }
                None => {
                    ticks.iter().max_by(|a, b| a.estimate_error().total_cmp(&b.estimate_error())).map_or(last, |t| t.t)
                }
            };
            (out, plot::recording(&recorded, at, window)?)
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

#[cfg(test)]
mod tests {
    use super::*;

    /// Genome files in JSON come back bit for bit (serde_json's `float_roundtrip`): without it, serde_json's
    /// faster float parsing returned some genes one ulp off, and replays of stored genomes gave other
    /// metrics than the stored ones.
    #[test]
    fn a_genome_file_in_json_reads_back_bit_for_bit() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("genome.json");
        // Genes spread over every binade a gene can take, from a fixed-seed generator.
        let mut state = 0x9e37_79b9_7f4a_7c15_u64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            f64::from_bits(0x3f00_0000_0000_0000 | (state >> 12)) * 8.0
        };
        for _ in 0..2_000 {
            let genome = Genome::from_array(std::array::from_fn(|_| next()));
            std::fs::write(&path, serde_json::to_string(&genome).expect("json")).expect("write");
            let read: Genome = read_structured(&path, "genome").expect("read");
            assert_eq!(read.to_array().map(f64::to_bits), genome.to_array().map(f64::to_bits), "{genome:?}");
        }
    }
}
