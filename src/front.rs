//! `evoadapt front`: the trade-offs one weighted fitness hides. A run's genomes (all of them, or one
//! generation's) that no other genome beats in every chosen objective at once — the Pareto front of the
//! stored mean metrics — with each member's objective values, crowding distance and whether it is the
//! adapter the run reports; or, with `--validated`, the front of the candidates its validation scored,
//! on the validation scenarios.

use anyhow::Result;
use clap::Args;
use evoadapt_coordinator::StrategyConfig;
use evoadapt_coordinator::campaign::{Objectives, RunConfig};
use evoadapt_coordinator::model::{GenomeRecord, RunId};
use evoadapt_coordinator::strategy::pareto;
use evoadapt_sim::{METRIC_NAMES, StopReason};

use crate::args::{Source, objectives_arg};
use crate::backend::{Backend, run_id};
use crate::exit::CliError;
use crate::output::outln;

/// `evoadapt front RUN`.
#[derive(Debug, Args)]
pub(crate) struct FrontArgs {
    /// Run id.
    pub(crate) run: u64,
    /// One generation only [default: every generation of the run].
    #[arg(long, conflicts_with = "validated")]
    pub(crate) generation: Option<u32>,
    /// The front of the candidates the finished run validated, by their means over its validation
    /// scenarios (scenarios the search never saw, which chose the adapter it reports): what holds up
    /// beyond the training noise. A candidate that aborted on some of them ranks behind every one that
    /// never did.
    #[arg(long)]
    pub(crate) validated: bool,
    /// Objectives, comma separated, each a stored metric and its direction (fitness, distance_m,
    /// mean_cross_track_m, max_cross_track_m, sim_time_s, still_s; :max or :min) [default: an NSGA-II
    /// run's own, else distance_m:max,mean_cross_track_m:min].
    #[arg(long, value_delimiter = ',')]
    pub(crate) objectives: Option<Vec<String>>,
    #[command(flatten)]
    pub(crate) source: Source,
}

/// Prints the front.
pub(crate) async fn front(args: FrontArgs) -> Result<()> {
    let given = args.objectives.as_deref().map(objectives_arg).transpose()?;
    let mut backend = args.source.location.open().await?;
    let run = backend.run(run_id(args.run)?).await?;
    let objectives = match given {
        Some(objectives) => objectives,
        None => match serde_json::from_str::<RunConfig>(&run.config_json).map(|c| c.strategy) {
            Ok(StrategyConfig::Nsga2 { objectives, .. }) => objectives,
            _ => Objectives::default(),
        },
    };
    let objectives = objectives.as_slice();
    let candidates = if args.validated {
        validated_candidates(&mut backend, run.run_id).await?
    } else {
        trained_candidates(&mut backend, run.run_id, args.generation).await?
    };
    let values = |c: &Candidate| -> Vec<f64> { objectives.iter().map(|o| c.numbers[o.metric]).collect() };
    // Minimised, as the sort wants them.
    let points: Vec<Vec<f64>> =
        candidates.iter().map(|c| objectives.iter().map(|o| o.minimised(&c.numbers)).collect()).collect();
    let violations: Vec<f64> = candidates.iter().map(|c| c.aborted).collect();
    let (rank, crowding) = pareto::rank_and_crowding(&points, &violations);
    let mut members: Vec<(usize, f64)> =
        (0..candidates.len()).filter(|&i| rank[i] == 0).map(|i| (i, crowding[i])).collect();
    let genomes: Vec<&GenomeRecord> = candidates.iter().map(|c| &c.genome).collect();
    // Along the first objective, best first.
    members.sort_by(|a, b| {
        points[a.0][0].total_cmp(&points[b.0][0]).then(genomes[a.0].genome_id.cmp(&genomes[b.0].genome_id))
    });
    let names: Vec<String> =
        objectives.iter().map(|o| format!("{} ({})", o.name(), if o.maximise { "max" } else { "min" })).collect();
    let reported = run.validated_genome_id;
    if args.source.json {
        let rows: Vec<_> = members
            .iter()
            .map(|&(i, crowding)| {
                let g = genomes[i];
                serde_json::json!({
                    "genome_id": g.genome_id,
                    "generation": g.generation,
                    "on": if args.validated { "validation" } else { "training" },
                    "aborted": candidates[i].aborted,
                    "objectives": objectives
                        .iter()
                        .zip(values(&candidates[i]))
                        .map(|(o, v)| (o.name().to_owned(), serde_json::json!(v)))
                        .collect::<serde_json::Map<_, _>>(),
                    "fitness": candidates[i].numbers[0],
                    "crowding": if crowding.is_finite() { serde_json::json!(crowding) } else { serde_json::Value::Null },
                    "reported": Some(g.genome_id) == reported,
                })
            })
            .collect();
        return outln!("{}", serde_json::to_string_pretty(&rows)?);
    }
    let scope = match (args.validated, args.generation) {
        (true, _) => {
            " validated (means over its validation scenarios; one that ever aborted ranks behind any that never did)"
                .to_owned()
        }
        (false, Some(g)) => format!(" (generation {g})"),
        (false, None) => String::new(),
    };
    outln!(
        "{} of {} distinct genomes of run {}{scope} are on the front of {}:",
        members.len(),
        genomes.len(),
        run.run_id,
        names.join(", ")
    )?;
    let header: Vec<&str> = objectives.iter().map(|o| o.name()).collect();
    outln!(
        "{:<16} {:>10} {}  {:>10} {:>9}",
        "genome",
        "generation",
        header.iter().map(|h| format!(" {h:>18}")).collect::<String>(),
        "fitness",
        "crowding"
    )?;
    for &(i, crowding) in &members {
        let g = genomes[i];
        let mark = if Some(g.genome_id) == reported { "  (reported)" } else { "" };
        outln!(
            "{:<16} {:>10} {}  {:>10.3} {:>9}{mark}",
            g.genome_id,
            g.generation,
            values(&candidates[i]).iter().map(|v| format!(" {v:>18.4}")).collect::<String>(),
            candidates[i].numbers[0],
            if crowding.is_finite() { format!("{crowding:.3}") } else { "end".to_owned() }
        )?;
    }
    // The reported adapter, when it is among the genomes looked at but not on the front.
    let outside = reported
        .and_then(|id| genomes.iter().position(|g| g.genome_id == id))
        .filter(|&r| !members.iter().any(|&(i, _)| i == r));
    if let Some(r) = outside {
        let by = members
            .iter()
            .filter(|&&(i, _)| pareto::constrained_dominates((&points[i], violations[i]), (&points[r], violations[r])))
            .count();
        outln!(
            "the adapter the run reports ({}) is not on it: {by} front members beat it in every objective",
            genomes[r].genome_id
        )?;
    }
    Ok(())
}

/// A genome the front is drawn from: its record, the mean of each metric over the scenarios looked at
/// ([`evoadapt_sim::METRIC_NAMES`] order), and the share of them it aborted on.
struct Candidate {
    genome: GenomeRecord,
    numbers: [f64; METRIC_NAMES.len()],
    aborted: f64,
}

/// The run's genomes (all, or one generation's) on their training scenarios. Identical genes are one
/// point (elites and unvaried copies repeat): its first, fittest, record. Aborts are not counted against
/// them: the front is of the stored means alone, as it has always been.
async fn trained_candidates(backend: &mut Backend, run: RunId, generation: Option<u32>) -> Result<Vec<Candidate>> {
    let mut genomes: Vec<GenomeRecord> = Vec::new();
    let mut offset = 0;
    loop {
        let (page, more) = backend.best(run, generation, offset, 1000).await?;
        offset += page.len() as u64;
        genomes.extend(page);
        if !more {
            break;
        }
    }
    let mut seen = std::collections::HashSet::new();
    Ok(genomes
        .into_iter()
        .filter(|g| seen.insert(g.genes.to_array().map(f64::to_bits)))
        .filter_map(|genome| Some(Candidate { numbers: genome.mean_metrics?.numbers(), genome, aborted: 0.0 }))
        .collect())
}

/// The candidates a finished run validated, on its validation scenarios: the means of their validation
/// evaluations, and the share of those that aborted (ranking them behind every candidate that never
/// did, as NSGA-II's constrained domination does).
async fn validated_candidates(backend: &mut Backend, run: RunId) -> Result<Vec<Candidate>> {
    let rows = backend.validations(run).await?;
    if rows.is_empty() {
        return Err(CliError::bad_input(format!(
            "run {run} has no validation evaluations: it has not finished, or its campaign turned validation off"
        ))
        .into());
    }
    let mut candidates = Vec::new();
    for same in rows.chunk_by(|a, b| a.genome_id == b.genome_id) {
        let n = same.len() as f64;
        let mut numbers = [0.0; METRIC_NAMES.len()];
        for row in same {
            for (sum, value) in numbers.iter_mut().zip(row.metrics.numbers()) {
                *sum += value / n;
            }
        }
        let aborted = same.iter().filter(|r| r.metrics.stop == StopReason::Aborted).count() as f64 / n;
        candidates.push(Candidate { genome: backend.genome(same[0].genome_id).await?, numbers, aborted });
    }
    Ok(candidates)
}
