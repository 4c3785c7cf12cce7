//! `evoadapt front`: the trade-offs one weighted fitness hides. A run's genomes (all of them, or one
//! generation's) that no other genome beats in every chosen objective at once — the Pareto front of the
//! stored mean metrics — with each member's objective values, crowding distance and whether it is the
//! adapter the run reports.

use anyhow::Result;
use clap::Args;
use evoadapt_coordinator::StrategyConfig;
use evoadapt_coordinator::campaign::{Objectives, RunConfig};
use evoadapt_coordinator::model::GenomeRecord;
use evoadapt_coordinator::strategy::pareto;

use crate::backend::run_id;
use crate::cli::{Source, objectives_arg};
use crate::output::outln;

/// `evoadapt front RUN`.
#[derive(Debug, Args)]
pub(crate) struct FrontArgs {
    /// Run id.
    pub(crate) run: u64,
    /// One generation only [default: every generation of the run].
    #[arg(long)]
    pub(crate) generation: Option<u32>,
    /// Objectives, comma separated, each a stored metric and its direction (fitness, distance_m,
    /// mean_cross_track_m, max_cross_track_m, sim_time_s; :max or :min) [default: an NSGA-II run's own,
    /// else distance_m:max,mean_cross_track_m:min].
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
    let mut genomes: Vec<GenomeRecord> = Vec::new();
    let mut offset = 0;
    loop {
        let (page, more) = backend.best(run.run_id, args.generation, offset, 1000).await?;
        offset += page.len() as u64;
        genomes.extend(page);
        if !more {
            break;
        }
    }
    // Identical genes are one point (elites and unvaried copies repeat): its first, fittest, record.
    let mut seen = std::collections::HashSet::new();
    genomes.retain(|g| g.mean_metrics.is_some() && seen.insert(g.genes.to_array().map(f64::to_bits)));
    let values = |g: &GenomeRecord| -> Vec<f64> {
        let numbers = g.mean_metrics.map(|m| m.numbers()).unwrap_or_default();
        objectives.iter().map(|o| numbers[o.metric]).collect()
    };
    // Minimised, as the sort wants them.
    let points: Vec<Vec<f64>> = genomes
        .iter()
        .map(|g| values(g).iter().zip(objectives).map(|(v, o)| if o.maximise { -v } else { *v }).collect())
        .collect();
    let first = pareto::first_front(&points);
    let crowding = pareto::crowding_distances(&first.iter().map(|&i| points[i].as_slice()).collect::<Vec<_>>());
    let mut members: Vec<(usize, f64)> = first.into_iter().zip(crowding).collect();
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
                let g = &genomes[i];
                serde_json::json!({
                    "genome_id": g.genome_id,
                    "generation": g.generation,
                    "objectives": objectives
                        .iter()
                        .zip(values(g))
                        .map(|(o, v)| (o.name().to_owned(), serde_json::json!(v)))
                        .collect::<serde_json::Map<_, _>>(),
                    "fitness": g.mean_metrics.map(|m| m.fitness),
                    "crowding": if crowding.is_finite() { serde_json::json!(crowding) } else { serde_json::Value::Null },
                    "reported": Some(g.genome_id) == reported,
                })
            })
            .collect();
        return outln!("{}", serde_json::to_string_pretty(&rows)?);
    }
    outln!(
        "{} of {} distinct genomes of run {}{} are on the front of {}:",
        members.len(),
        genomes.len(),
        run.run_id,
        args.generation.map(|g| format!(" (generation {g})")).unwrap_or_default(),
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
        let g = &genomes[i];
        let mark = if Some(g.genome_id) == reported { "  (reported)" } else { "" };
        outln!(
            "{:<16} {:>10} {}  {:>10.3} {:>9}{mark}",
            g.genome_id,
            g.generation,
            values(g).iter().map(|v| format!(" {v:>18.4}")).collect::<String>(),
            g.mean_metrics.map_or(f64::NAN, |m| m.fitness),
            if crowding.is_finite() { format!("{crowding:.3}") } else { "end".to_owned() }
        )?;
    }
    // The reported adapter, when it is among the genomes looked at but not on the front.
    let outside = reported
        .and_then(|id| genomes.iter().position(|g| g.genome_id == id))
        .filter(|&r| !members.iter().any(|&(i, _)| i == r));
    if let Some(r) = outside {
        let by = members.iter().filter(|&&(i, _)| pareto::dominates(&points[i], &points[r])).count();
        outln!(
            "the adapter the run reports ({}) is not on it: {by} front members beat it in every objective",
            genomes[r].genome_id
        )?;
    }
    Ok(())
}
