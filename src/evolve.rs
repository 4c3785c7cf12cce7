//! `evoadapt evolve`: a whole campaign in one process, and the Table II-style summary it ends with.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use anyhow::{Result, anyhow};
use clap::Args;
use evoadapt_coordinator::model::{GenomeRecord, RunInfo};
use evoadapt_coordinator::{CampaignSpec, CoordinatorConfig, RunConfig, Store, StrategyConfig, convert};
use evoadapt_sim::{Genome, Metrics, PreparedScenario};

use crate::args::{CampaignArgs, DashboardHosts, worker_config};
use crate::backend::connect;
use crate::exit::CliError;
use crate::output::outln;
use crate::remote::watch;
use crate::signal::shutdown_signal;

#[derive(Debug, Args)]
pub(crate) struct EvolveArgs {
    /// The SQLite database; re-running on the same file continues its unfinished campaign.
    #[arg(long, default_value = "evoadapt.db")]
    pub(crate) db: PathBuf,
    /// Only continue an interrupted campaign; never start a new one.
    #[arg(long, conflicts_with = "new")]
    pub(crate) resume: bool,
    /// Start a new campaign even when one with the same settings has finished in this database (without
    /// it, the same command again prints that campaign's summary).
    #[arg(long)]
    pub(crate) new: bool,
    /// Evaluation threads [default: all cores].
    #[arg(long)]
    pub(crate) threads: Option<usize>,
    /// Print the summary as JSON.
    #[arg(long)]
    pub(crate) json: bool,
    /// Serve the browser dashboard on this address while the campaign runs (e.g. 127.0.0.1:8080).
    #[arg(long)]
    pub(crate) http: Option<SocketAddr>,
    #[command(flatten)]
    pub(crate) http_hosts: DashboardHosts,
    #[command(flatten)]
    pub(crate) campaign: CampaignArgs,
}

/// `evoadapt evolve`: runs (or continues) the campaign, then prints the summary.
pub(crate) async fn evolve(args: EvolveArgs) -> Result<()> {
    let spec = if args.resume { None } else { Some(args.campaign.spec()?) };
    let (store, campaign_id) =
        run_embedded(&args.db, spec.as_ref(), args.threads, args.new, args.http.map(|l| (l, args.http_hosts.names)))
            .await?;
    summary(&store, campaign_id, args.json).await?;
    crate::remote::no_failed_runs(&store.list_runs(Some(campaign_id)).await?)
}

/// Runs a campaign to its end in this process: a coordinator on a loopback port and a worker with
/// `threads` threads, talking gRPC as separate machines would. An unfinished campaign in `db` is continued;
/// otherwise a finished campaign with exactly `spec`'s settings is reported as it is (unless `new`), and
/// else `spec` starts a new one. Re-running a command therefore never repeats an experiment by accident.
/// With `http`, the dashboard is served there while the campaign runs. Returns the store (still readable)
/// and the campaign id.
pub(crate) async fn run_embedded(
    db: &std::path::Path,
    spec: Option<&CampaignSpec>,
    threads: Option<usize>,
    new: bool,
    http: Option<(SocketAddr, Vec<String>)>,
) -> Result<(Store, i64)> {
    // The embedded coordinator is the only writer of `db`; this function reads it only through it.
    let running = evoadapt_coordinator::start(CoordinatorConfig {
        db: db.to_owned(),
        listen: SocketAddr::from(([127, 0, 0, 1], 0)),
        lease_timeout: Duration::from_secs(10),
        ..CoordinatorConfig::default()
    })
    .await?;
    let url = format!("http://{}", running.addr);
    let mut client = connect(&url, None).await?;
    let unfinished: Vec<RunInfo> =
        convert::runs_from(client.list_runs(convert::list_runs_request(None)).await?.get_ref())?
            .into_iter()
            .filter(|r| !r.status.is_final())
            .collect();
    let held: Vec<String> = unfinished.iter().filter_map(RunInfo::cannot_continue).collect();
    if !held.is_empty() {
        running.shutdown().await?;
        return Err(CliError::bad_input(format!(
            "{} holds unfinished runs this release cannot continue, so no campaign was started or continued: {}",
            db.display(),
            held.join("; ")
        ))
        .into());
    }
    let finished = match spec {
        Some(spec) if unfinished.is_empty() && !new => finished_campaign(running.scheduler.store(), spec).await?,
        _ => None,
    };
    let campaign_id = match (unfinished.first(), spec, finished) {
        (Some(run), _, _) => {
            eprintln!(
                "continuing campaign {} from {} ({} unfinished runs)",
                run.campaign_id,
                db.display(),
                unfinished.len()
            );
            run.campaign_id as u64
        }
        (None, None, _) => {
            return Err(
                CliError::bad_input(format!("nothing to resume: {} has no unfinished campaign", db.display())).into()
            );
        }
        (None, Some(_), Some(done)) => {
            eprintln!(
                "campaign {done} in {} already ran with these settings and finished; its summary follows \
                 (add --new to run it again as another campaign)",
                db.display()
            );
            let store = running.scheduler.store().clone();
            running.shutdown().await?;
            return Ok((store, done));
        }
        (None, Some(spec), None) => {
            let response = client.create_campaign(convert::create_campaign_request(spec)).await?.into_inner();
            eprintln!(
                "campaign {}: {} runs × population {} × {} generations, database {}",
                response.campaign_id,
                response.run_ids.len(),
                spec.ga.population,
                spec.ga.generations,
                db.display()
            );
            response.campaign_id
        }
    };
    let dashboard = match http {
        Some((listen, hosts)) => {
            let dashboard = crate::dashboard::start_local(listen, running.scheduler.clone(), None, hosts).await?;
            eprintln!(
                "dashboard on http://{}/ while the campaign runs (afterwards: evoadapt dashboard --db {})",
                dashboard.addr,
                db.display()
            );
            Some(dashboard)
        }
        None => None,
    };
    let (stop_workers, stopped) = tokio::sync::oneshot::channel::<()>();
    let worker = tokio::spawn(evoadapt_worker::run(
        worker_config(url.clone(), threads, Some("embedded".into())),
        Arc::default(),
        async move {
            let _ = stopped.await;
        },
    ));
    let started = std::time::Instant::now();
    let stopper = running.stopper();
    let watched = tokio::select! {
        w = watch(&mut client, campaign_id) => w,
        _ = shutdown_signal() => Err(anyhow!("interrupted; run the same command again to continue")),
        () = stopper.stopped() => Err(anyhow!("the embedded coordinator stopped")),
    };
    let elapsed = started.elapsed();
    let _ = stop_workers.send(());
    if let Some(dashboard) = dashboard {
        dashboard.stop().await?;
    }
    if stopper.cause().is_some() {
        // The coordinator stopped by itself (a database write failed): its error is the one to report,
        // and the worker's undeliverable results are not worth waiting for.
        worker.abort();
        running.wait().await?;
        return Err(watched.err().unwrap_or_else(|| anyhow!("the embedded coordinator stopped")));
    }
    let stats = worker.await.map_err(|e| anyhow!("worker task failed: {e}"))??;
    let store = running.scheduler.store().clone();
    let (total, reused) = store.campaign_evaluation_counts(campaign_id as i64).await?;
    eprintln!(
        "{total} evaluations stored ({reused} reused from identical parents); this session simulated {} in {:.2} s \
         ({:.0} per second) and confirmed {} by evaluating them again",
        stats.accepted,
        elapsed.as_secs_f64(),
        stats.accepted as f64 / elapsed.as_secs_f64(),
        running.scheduler.verified_count()
    );
    running.shutdown().await?;
    watched?;
    Ok((store, campaign_id as i64))
}

/// The finished campaign of `db` whose settings are exactly `spec`'s, as the coordinator stored them
/// (after the same wire conversion `spec` goes through on its way there), if any; the latest if several.
async fn finished_campaign(store: &Store, spec: &CampaignSpec) -> Result<Option<i64>> {
    let sent = convert::campaign_from(Some(&convert::campaign_to(spec)))?;
    let mut matching = None;
    for (campaign_id, stored) in store.campaign_specs().await? {
        if serde_json::from_str::<CampaignSpec>(&stored).is_ok_and(|stored| stored == sent) {
            matching = Some(campaign_id);
        }
    }
    Ok(matching)
}

/// The Table II analog: each run's reported genome (chosen on validation scenarios, or its training best
/// when it was not validated) with its metrics on the training scenarios, then the baseline on them.
async fn summary(store: &Store, campaign_id: i64, json: bool) -> Result<()> {
    let runs = store.list_runs(Some(campaign_id)).await?;
    let mut rows = Vec::new();
    for run in &runs {
        let best = reported_genome(store, run).await?;
        let config: RunConfig = serde_json::from_str(&run.config_json)?;
        let baseline = baseline_metrics(&config)?;
        rows.push((run, best, baseline, chosen_by(&config)));
    }
    if json {
        let out: Vec<_> = rows
            .iter()
            .map(|(run, best, baseline, chosen_by)| {
                serde_json::json!({
                    "run": run.run_id,
                    "seed": run.seed,
                    "status": run.status,
                    "best": best,
                    "chosen_by": chosen_by,
                    "validation_fitness": run.validation_fitness,
                    "baseline": baseline
                })
            })
            .collect();
        return outln!("{}", serde_json::to_string_pretty(&out)?);
    }
    outln!(
        "{:<6} {:>6} {:>10} {:>11} {:>14} {:>11} {:>10}  reported genome (on the training scenarios; validation \
         fitness on unseen ones)",
        "run",
        "seed",
        "fitness",
        "distance",
        "avg xte",
        "max xte",
        "validation"
    )?;
    for (run, best, _, _) in &rows {
        match best.as_ref().and_then(|b| b.mean_metrics.map(|m| (b, m))) {
            Some((b, m)) => outln!(
                "{:<6} {:>6} {:>10.3} {:>10.2}m {:>13.3}m {:>10.3}m {:>10}  {}",
                run.run_id,
                run.seed,
                m.fitness,
                m.distance_m,
                m.mean_cross_track_m,
                m.max_cross_track_m,
                run.validation_fitness.map_or_else(|| "-".to_owned(), |f| format!("{f:.3}")),
                b.genome_id
            )?,
            None => outln!("{:<6} {:>6} {:>10}", run.run_id, run.seed, "-")?,
        }
    }
    for (run, _, m, _) in &rows {
        outln!(
            "{:<6} {:>6} {:>10.3} {:>10.2}m {:>13.3}m {:>10.3}m  ({})",
            "base",
            run.seed,
            m.fitness,
            m.distance_m,
            m.mean_cross_track_m,
            m.max_cross_track_m,
            m.stop.name()
        )?;
    }
    // How each run's reported genome was chosen, once per rule.
    let mut rules: Vec<&str> = rows.iter().map(|row| row.3.as_str()).collect();
    rules.dedup();
    for rule in rules {
        outln!("reported: {rule}")?;
    }
    Ok(())
}

/// How a run chooses the genome it reports, in words.
fn chosen_by(config: &RunConfig) -> String {
    let policy = config.validation;
    if policy.scenarios == 0 {
        return "the best training fitness (validation off)".to_owned();
    }
    let among = match config.strategy {
        StrategyConfig::Nsga2 { objectives, .. } => format!(
            "the first {} distinct genomes of the last generation by front, then crowding distance (ends first: \
             spread along the front of {})",
            policy.candidates,
            objectives.as_slice().iter().map(ToString::to_string).collect::<Vec<_>>().join(", ")
        ),
        _ => format!("the {} fittest distinct genomes of the last generation", policy.candidates),
    };
    format!("the best validation fitness on {} unseen scenarios among {among}", policy.scenarios)
}

/// The genome a run reports: the one chosen on validation scenarios, or its best by training fitness when
/// it was not validated; `None` before any generation has completed.
pub(crate) async fn reported_genome(store: &Store, run: &RunInfo) -> Result<Option<GenomeRecord>> {
    Ok(match run.validated_genome_id {
        Some(genome_id) => Some(store.genome(genome_id).await?),
        None => store.best_genomes(run.run_id, 1).await?.into_iter().next(),
    })
}

/// The non-adapted baseline averaged over a run's generation-0 scenarios.
pub(crate) fn baseline_metrics(config: &RunConfig) -> Result<Metrics> {
    let all = (0..config.scenarios_per_genome.max(1))
        .map(|k| PreparedScenario::new(&config.scenario(0, k))?.evaluate(&Genome::baseline()))
        .collect::<Result<Vec<_>, _>>()?;
    Metrics::mean(&all).ok_or_else(|| anyhow!("a run has at least one scenario"))
}
