//! `evoadapt reproduce`: regenerates every number and figure of `docs/REPRODUCTION.md` from scratch — the
//! paper's Table II analog and findings, then generalization, per-generation paths, the GNSS fix-state
//! transfer test the paper left as future work, the same question where speed has a price (the dynamic
//! vehicle of the `rally` preset), and how to search.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::Args;
use evoadapt_coordinator::campaign::NoiseRegime;
use evoadapt_coordinator::campaign::Objectives;
use evoadapt_coordinator::model::GenomeRecord;
use evoadapt_coordinator::strategy::{StrategyState, pareto};
use evoadapt_coordinator::{CampaignSpec, GaConfig, PathRegime, RunConfig, Store, StrategyConfig};
use evoadapt_sim::rng::{SimRng, derive_seed};
use evoadapt_sim::{
    Condition, GENE_BOUNDS, GENE_NAMES, Genome, Metrics, OutageParams, PathSpec, PreparedScenario, SIM_VERSION,
    STOPPED_BELOW_M_S, Scenario, Schedule, StopReason, VehicleParams, evaluate_lockstep,
};

use crate::plot;

/// `evoadapt reproduce`.
#[derive(Debug, Args)]
pub struct ReproduceArgs {
    /// Where REPRODUCTION.md and figures/ are written.
    #[arg(long, default_value = "docs")]
    out: PathBuf,
    /// Seeds (runs per experiment).
    #[arg(long, default_value_t = 5)]
    seeds: u64,
    /// Population size.
    #[arg(long, default_value_t = 50)]
    population: u32,
    /// Generations.
    #[arg(long, default_value_t = 25)]
    generations: u32,
    /// Held-out scenarios for the generalization test.
    #[arg(long, default_value_t = 100)]
    held_out: u64,
    /// Runs per strategy in "How to search".
    #[arg(long, default_value_t = 10)]
    search_seeds: u64,
    /// Evaluation threads [default: all cores].
    #[arg(long)]
    threads: Option<usize>,
    /// Where the experiments' databases are kept while it runs, removed when it succeeds [default: a
    /// directory in the system's temporary directory named by the settings]. The same command after an
    /// interruption (even SIGKILL) continues from what is there instead of starting again.
    #[arg(long)]
    work: Option<PathBuf>,
}

impl ReproduceArgs {
    /// The default working directory: one per set of settings that change results (not `--out` or
    /// `--threads`) and per release, so that a rerun finds its own work and nothing else's.
    fn work_dir(&self) -> PathBuf {
        use std::hash::{Hash, Hasher};
        let mut hasher = std::hash::DefaultHasher::new();
        (self.seeds, self.population, self.generations, self.held_out, self.search_seeds).hash(&mut hasher);
        (SIM_VERSION, env!("CARGO_PKG_VERSION")).hash(&mut hasher);
        std::env::temp_dir().join(format!("evoadapt-reproduce-{:016x}", hasher.finish()))
    }
}

/// A run's chosen adapter: the genome it reports ([`crate::evolve::reported_genome`]).
struct Evolved {
    seed: u64,
    run_id: evoadapt_coordinator::model::RunId,
    record: GenomeRecord,
    /// The fitness that chose it on the validation scenarios (`None` when the run was not validated).
    validation_fitness: Option<f64>,
    run_scenario: Scenario,
    baseline: Metrics,
}

async fn evolved(store: &Store, campaign_id: i64) -> Result<Vec<Evolved>> {
    let mut out = Vec::new();
    for run in store.list_runs(Some(campaign_id)).await? {
        let record = crate::evolve::reported_genome(store, &run).await?.context("a finished run has genomes")?;
        let config: RunConfig = serde_json::from_str(&run.config_json)?;
        out.push(Evolved {
            seed: run.seed,
            run_id: run.run_id,
            validation_fitness: run.validation_fitness,
            baseline: crate::evolve::baseline_metrics(&config)?,
            run_scenario: config.scenario(record.generation, 0),
            record,
        });
    }
    Ok(out)
}

/// For each run whose best genome on its training scenario is not the adapter it reports: its seed and
/// that genome.
async fn training_best(store: &Store, campaign_id: i64, reported: &[Evolved]) -> Result<Vec<(u64, Genome)>> {
    let mut out = Vec::new();
    for (run, e) in store.list_runs(Some(campaign_id)).await?.into_iter().zip(reported) {
        let best = store.best_genomes(run.run_id, 1).await?.into_iter().next().context("a finished run has genomes")?;
        if best.genes != e.record.genes {
            out.push((run.seed, best.genes));
        }
    }
    Ok(out)
}

/// A campaign of the paper's setup: one scenario per genome, as the paper scored its genomes (the
/// product's default K is larger; the K study below is why).
fn spec(args: &ReproduceArgs, name: &str, regime: PathRegime) -> CampaignSpec {
    CampaignSpec {
        name: name.into(),
        seeds: (1..=args.seeds).collect(),
        ga: GaConfig { population: args.population, generations: args.generations, ..GaConfig::default() },
        path_regime: regime,
        scenarios_per_genome: 1,
        ..CampaignSpec::default()
    }
}

/// The held-out suite, none of it seen in evolution or validation: scenario i is the default scenario on
/// generated path seed 1000 + i and noise seed 2000 + i, with, drawn from the stream
/// `derive_seed(3000 + i, "held-out")`, a target speed in [1, 2] m/s, outages of 6–18 s plus up to 12 s
/// more, gaps of 8–25 s plus up to 15 s more, a drift time constant in [2, 10] s and a white-noise share
/// in [0, 0.3].
fn held_out(n: u64) -> Vec<Scenario> {
    (0..n)
        .map(|i| {
            let mut draw = SimRng::new(derive_seed(3000 + i, "held-out"));
            let mut s =
                Scenario { path: PathSpec::generated(1000 + i, 20, 10.0), noise_seed: 2000 + i, ..Scenario::default() };
            s.controller.target_speed_m_s = draw.uniform_in(1.0, 2.0);
            let duration = draw.uniform_in(6.0, 18.0);
            let gap = draw.uniform_in(8.0, 25.0);
            s.localization.schedule = Schedule::Outages(OutageParams {
                duration_s: [duration, duration + draw.uniform_in(0.0, 12.0)],
                gap_s: [gap, gap + draw.uniform_in(0.0, 15.0)],
                ..OutageParams::default()
            });
            s.localization.time_constant_s = draw.uniform_in(2.0, 10.0);
            s.localization.white_fraction = draw.uniform_in(0.0, 0.3);
            // Σ reported over- or under-confident by up to 4× either way (log-uniform) and late by up to 2 s.
            s.localization.covariance_scale = libm::exp2(draw.uniform_in(-2.0, 2.0));
            s.localization.covariance_delay_s = draw.uniform_in(0.0, 2.0);
            s
        })
        .collect()
}

/// The GNSS fix states, in the order the per-state tables list them.
const FIX_STATES: [Condition; 3] = [Condition::RtkFix, Condition::RtkFloat, Condition::SinglePoint];

/// A controller on scenarios with GNSS fix states: per fix state the mean adapted speed command and
/// look-ahead, the mean u and the largest |cross-track error| over the control ticks in that state; and
/// over the scenarios the aborted count and the mean fitness.
struct PerState {
    means: StateMeans,
    uncertainty: [f64; 3],
    max_xte: [f64; 3],
    aborted: usize,
    fitness: f64,
}

/// Mean (v, L) in RTK fix, RTK float and single point.
type StateMeans = [(f64, f64); 3];

/// A per-fix-state table's row: `label`, then the controller's mean v and L in each fix state and how many
/// of `scenarios` it aborted.
fn per_state_row(doc: &mut String, label: &str, genome: &Genome, scenarios: &[PreparedScenario]) -> Result<PerState> {
    let p = per_state(genome, scenarios)?;
    let m = p.means;
    writeln!(
        doc,
        "| {label} | {:.2} m/s, {:.2} m | {:.2} m/s, {:.2} m | {:.2} m/s, {:.2} m | {}/{} |",
        m[0].0,
        m[0].1,
        m[1].0,
        m[1].1,
        m[2].0,
        m[2].1,
        p.aborted,
        scenarios.len()
    )?;
    Ok(p)
}

fn per_state(genome: &Genome, scenarios: &[PreparedScenario]) -> Result<PerState> {
    let mut sums = [(0.0, 0.0, 0.0, 0usize); 3];
    let mut max_xte = [0.0f64; 3];
    let (mut aborted, mut fitness) = (0, 0.0);
    for scenario in scenarios {
        let (m, trace) = scenario.evaluate_traced(genome)?;
        aborted += usize::from(m.stop == StopReason::Aborted);
        fitness += m.fitness / scenarios.len() as f64;
        for r in &trace {
            if let Some(i) = FIX_STATES.iter().position(|c| *c == r.condition) {
                sums[i].0 += r.v_adapted;
                sums[i].1 += r.lookahead_m;
                sums[i].2 += r.uncertainty;
                sums[i].3 += 1;
                max_xte[i] = max_xte[i].max(r.cross_track_m.abs());
            }
        }
    }
    let mean = |x: f64, n: usize| if n == 0 { f64::NAN } else { x / n as f64 };
    Ok(PerState {
        means: sums.map(|(v, l, _, n)| (mean(v, n), mean(l, n))),
        uncertainty: sums.map(|(_, _, u, n)| mean(u, n)),
        max_xte,
        aborted,
        fitness,
    })
}

/// The numbers of scenarios per genome compared in the K study (1 is the paper's setup).
const SCENARIOS_PER_GENOME_STUDIED: [u32; 4] = [1, 2, 4, 8];

struct Generalization {
    completed: usize,
    total: usize,
    /// Completed and total over the scenarios whose reported Σ is over-confident (scaled below 1).
    over_confident: (usize, usize),
    mean_xte: f64,
    max_xte: f64,
    distance: f64,
    /// Share of control ticks spent stopped.
    stopped: f64,
    /// Sum of the runs' fitness, in the scenarios' order.
    fitness_sum: f64,
}

fn generalize(genome: &Genome, scenarios: &[PreparedScenario]) -> Result<Generalization> {
    let mut metrics = Vec::with_capacity(scenarios.len());
    let (mut stopped, mut ticks) = (0usize, 0usize);
    let mut over_confident = (0, 0);
    for scenario in scenarios {
        let (m, trace) = scenario.evaluate_traced(genome)?;
        stopped += trace.iter().filter(|row| row.stands_still()).count();
        ticks += trace.len();
        if scenario.scenario().localization.covariance_scale < 1.0 {
            over_confident.0 += usize::from(m.stop != StopReason::Aborted);
            over_confident.1 += 1;
        }
        metrics.push(m);
    }
    let n = metrics.len() as f64;
    Ok(Generalization {
        completed: metrics.iter().filter(|m| m.stop != StopReason::Aborted).count(),
        total: metrics.len(),
        over_confident,
        mean_xte: metrics.iter().map(|m| m.mean_cross_track_m).sum::<f64>() / n,
        max_xte: metrics.iter().map(|m| m.max_cross_track_m).fold(0.0, f64::max),
        distance: metrics.iter().map(|m| m.distance_m).sum::<f64>() / n,
        stopped: stopped as f64 / ticks.max(1) as f64,
        fitness_sum: metrics.iter().map(|m| m.fitness).sum::<f64>(),
    })
}

/// The Wilson score interval of a proportion at 95 % (z = 1.96), as percentages.
fn wilson_95(successes: usize, trials: usize) -> (f64, f64) {
    if trials == 0 {
        return (0.0, 100.0);
    }
    let (z, n) = (1.96_f64, trials as f64);
    let p = successes as f64 / n;
    let centre = p + z * z / (2.0 * n);
    let spread = z * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt();
    let denominator = 1.0 + z * z / n;
    // Rounding can put a bound a hair outside [0, 1] when every or no trial succeeded.
    let bound = |x: f64| (100.0 * x / denominator).clamp(0.0, 100.0);
    (bound(centre - spread), bound(centre + spread))
}

/// σ (m) at which u = ‖Σ‖_F reaches `u` when x and y carry σ² each (heading's share is negligible).
fn sigma_at(u: f64) -> f64 {
    (u.max(0.0) / std::f64::consts::SQRT_2).sqrt()
}

/// Regenerates REPRODUCTION.md and its figures.
pub async fn reproduce(args: ReproduceArgs) -> Result<()> {
    let started = std::time::Instant::now();
    let figures = args.out.join("figures");
    std::fs::create_dir_all(&figures).with_context(|| format!("cannot create {}", figures.display()))?;
    let work = args.work.clone().unwrap_or_else(|| args.work_dir());
    std::fs::create_dir_all(&work).with_context(|| format!("cannot create {}", work.display()))?;
    eprintln!("working in {} (kept if interrupted: the same command continues from it)", work.display());
    let doc = run(&args, &figures, &work).await?;
    std::fs::remove_dir_all(&work).with_context(|| format!("cannot remove {}", work.display()))?;
    let path = args.out.join("REPRODUCTION.md");
    std::fs::write(&path, doc).with_context(|| format!("cannot write {}", path.display()))?;
    eprintln!("wrote {} and {} in {:.0} s", path.display(), figures.display(), started.elapsed().as_secs_f64());
    Ok(())
}

async fn run(args: &ReproduceArgs, figures: &Path, work: &Path) -> Result<String> {
    let command = format!(
        "evoadapt reproduce --out {} --seeds {} --population {} --generations {} --held-out {} --search-seeds {}",
        args.out.display(),
        args.seeds,
        args.population,
        args.generations,
        args.held_out,
        args.search_seeds
    );
    let validation = evoadapt_coordinator::campaign::ValidationPolicy::default();
    let mut doc = String::new();
    writeln!(doc, "# Reproducing the paper\n")?;
    writeln!(
        doc,
        "Generated by `{command}` with simulator `{SIM_VERSION}`. Every number and figure below comes from that \
         one command; nothing is edited by hand. GA: population {}, {} generations, tournament of 2, 1 elite, \
         mutation 7.5 % per gene (Gaussian, σ = 10 % of the range), crossover 5 % (uniform). Each run's \
         scenario is the default (paper-like) scenario with the noise seed derived from the run seed; the \
         baseline is the non-adapted controller (fixed look-ahead 2.65 m) on the same scenario. Each run's \
         adapter is the one it reports: of the {} fittest distinct genomes of its last generation, the best on \
         {} validation scenarios the GA never saw (the default path with noise seeds from the run's \
         `validation-noise` stream; per-generation-path runs also on paths from its `validation-path` \
         stream). Numbers in the tables are on the run's training scenario unless a table says otherwise; \
         the held-out scenarios below are separate from both sets.\n",
        args.population, args.generations, validation.candidates, validation.scenarios
    )?;

    // 1. Table II analog.
    let paper = spec(args, "paper", PathRegime::Fixed);
    let (store, campaign) =
        crate::evolve::run_embedded(&work.join("paper.db"), Some(&paper), args.threads, false, None).await?;
    let adapters = evolved(&store, campaign).await?;
    let provenance = format!(
        "*Produced by `{command}` (`{SIM_VERSION}`): {} seeds × population {} × {} generations.*\n",
        args.seeds, args.population, args.generations
    );
    writeln!(doc, "## Table II analog\n\n{provenance}")?;
    writeln!(doc, "| run (seed) | fitness | distance | avg. cross-track | max cross-track | stop |")?;
    writeln!(doc, "|---|---|---|---|---|---|")?;
    let row = |label: String, m: &Metrics| {
        format!(
            "| {label} | {:.3} | {:.2} m | {:.3} m | {:.3} m | {} |",
            m.fitness,
            m.distance_m,
            m.mean_cross_track_m,
            m.max_cross_track_m,
            m.stop.name()
        )
    };
    for e in &adapters {
        writeln!(doc, "{}", row(e.seed.to_string(), &e.record.mean_metrics.context("evaluated genome")?))?;
    }
    for e in &adapters {
        writeln!(doc, "{}", row(format!("baseline ({})", e.seed), &e.baseline))?;
    }
    writeln!(
        doc,
        "\nThe paper's absolute numbers are not the target (its own Table II fitness column does not follow \
         from its distance and error columns except for the baseline row); its findings are.\n"
    )?;

    // 2. Findings.
    writeln!(doc, "## The paper's findings, checked\n\n{provenance}")?;
    let aborted = adapters
        .iter()
        .filter(|e| e.baseline.stop == StopReason::Aborted && e.baseline.max_cross_track_m > 2.5)
        .count();
    writeln!(
        doc,
        "1. **The baseline aborts above 2.5 m**: on {aborted} of {} runs' scenarios the baseline exceeded 2.5 m \
         and aborted{}.",
        adapters.len(),
        if aborted == adapters.len() {
            ""
        } else {
            " (on the others it survived the outages: the finding holds on most, not all, noise seeds)"
        }
    )?;
    let good = adapters
        .iter()
        .filter(|e| {
            e.record.mean_metrics.is_some_and(|m| m.stop != StopReason::Aborted && m.mean_cross_track_m <= 0.15)
        })
        .count();
    writeln!(
        doc,
        "2. **Evolved adapters finish with mean cross-track error ≤ 0.15 m**: {good} of {} (table above).",
        adapters.len()
    )?;
    writeln!(
        doc,
        "3. **Adapters cut v and ω as u rises** (paper Fig. 5): mean adapted/commanded ratio (of magnitudes, \
         for ω) per band of u = ‖Σ‖_F, over each run's adapter on its own scenario:\n"
    )?;
    let bands = [(0.0, 0.05), (0.05, 0.2), (0.2, 1.0), (1.0, 5.0), (5.0, f64::INFINITY)];
    let mut header = "| seed |".to_owned();
    let mut rule = "|---|".to_owned();
    for (lo, hi) in bands {
        let label = if hi.is_finite() { format!("{lo} ≤ u < {hi}") } else { format!("u ≥ {lo}") };
        write!(header, " v̂/v, ω̂/ω ({label}) |")?;
        rule.push_str("---|");
    }
    writeln!(doc, "{header}\n{rule}")?;
    for e in &adapters {
        let (_, trace) = PreparedScenario::new(&e.run_scenario)?.evaluate_traced(&e.record.genes)?;
        let mut row = format!("| {} |", e.seed);
        for (lo, hi) in bands {
            let rows: Vec<_> =
                trace.iter().filter(|r| r.uncertainty >= lo && r.uncertainty < hi && r.v_command > 0.0).collect();
            if rows.is_empty() {
                row.push_str(" — |");
                continue;
            }
            let v = rows.iter().map(|r| r.v_adapted / r.v_command).sum::<f64>() / rows.len() as f64;
            let turning: Vec<_> = rows.iter().filter(|r| r.omega_command.abs() > 1e-6).collect();
            let w = turning.iter().map(|r| r.omega_adapted.abs() / r.omega_command.abs()).sum::<f64>()
                / turning.len().max(1) as f64;
            write!(row, " {v:.2}, {w:.2} |")?;
        }
        writeln!(doc, "{row}")?;
    }
    let positive = adapters.iter().filter(|e| e.record.genes.w_l > 0.0).count();
    writeln!(
        doc,
        "\n4. **The sign of W_L varies**: {positive} of {} adapters have W_L > 0 (look-ahead shrinks as u \
         rises), {} have W_L ≤ 0 (it grows). The paper saw both signs.\n",
        adapters.len(),
        adapters.len() - positive
    )?;
    writeln!(
        doc,
        "5. **Offsets as sensitivity thresholds**: each offset O is the uncertainty at which its adaptation \
         starts; below, the σ at which u reaches it (u ≈ √2·σ² for equal x and y variance). The linear \
         velocity stops entirely at u = O_v + 1/W_v.\n"
    )?;
    write!(doc, "| seed |")?;
    for name in GENE_NAMES {
        write!(doc, " {name} |")?;
    }
    writeln!(doc, " v starts to drop at σ | v stops at σ | ω starts to drop at σ | L starts to change at σ |")?;
    writeln!(doc, "|---|{}---|---|---|---|", "---|".repeat(GENE_NAMES.len()))?;
    for e in &adapters {
        let g = e.record.genes;
        write!(doc, "| {} |", e.seed)?;
        for v in e.record.genes.to_array() {
            write!(doc, " {v:.3} |")?;
        }
        let stop = if g.w_v > 0.0 { format!("{:.2} m", sigma_at(g.o_v + 1.0 / g.w_v)) } else { "never".into() };
        writeln!(
            doc,
            " {:.2} m | {stop} | {:.2} m | {:.2} m |",
            sigma_at(g.o_v),
            sigma_at(g.o_omega),
            sigma_at(g.o_l)
        )?;
    }

    writeln!(
        doc,
        "\n6. **How they do it: stopping, and the curvature of the adapted twist.** The controller turns the adapted twist \
         (v̂, ω̂) into a steering angle δ = atan(wheelbase·ω̂/|v̂|) (the paper's two-stage design), so an \
         adapter that cuts v more than ω raises the commanded curvature ω̂/v̂ above pure pursuit's ω/v: it \
         steers harder, up to the vehicle's limit of {:.0}°. And an adapter that cuts v to zero while u is \
         high simply waits for the localization to recover: standing still, it neither drifts off the path \
         nor loses distance it would have to cover blind. Each run's adapter on its own scenario: share of \
         control ticks stopped (speed < {STOPPED_BELOW_M_S} m/s); over the ticks where it cut v (v̂ < v) \
         while turning, the median curvature gain (ω̂/v̂)/(ω/v) and the share with the steering command at \
         the limit:\n",
        VehicleParams::default().max_steering_rad.to_degrees()
    )?;
    writeln!(doc, "| seed | stopped | v cut while turning | median curvature gain | steering at the limit |")?;
    writeln!(doc, "|---|---|---|---|---|")?;
    let (mut mostly_stopped, mut harder, mut at_limit) = (0, 0, 0);
    for e in &adapters {
        let vehicle = &e.run_scenario.vehicle;
        let (_, trace) = PreparedScenario::new(&e.run_scenario)?.evaluate_traced(&e.record.genes)?;
        let stopped = trace.iter().filter(|r| r.stands_still()).count();
        let cut: Vec<_> = trace
            .iter()
            .filter(|r| r.v_adapted < r.v_command && r.v_adapted > 1e-6 && r.omega_command.abs() > 1e-6)
            .collect();
        let mut gains: Vec<f64> =
            cut.iter().map(|r| (r.omega_adapted.abs() / r.v_adapted) / (r.omega_command.abs() / r.v_command)).collect();
        gains.sort_by(f64::total_cmp);
        let median = gains.get(gains.len() / 2).copied();
        let saturated = cut.iter().filter(|r| r.steering_command_rad.abs() >= vehicle.max_steering_rad).count();
        let share = |n: usize, of: usize| 100.0 * n as f64 / of.max(1) as f64;
        mostly_stopped += usize::from(share(stopped, trace.len()) >= 15.0);
        harder += usize::from(median.is_some_and(|g| g > 1.0));
        at_limit += usize::from(saturated > 0);
        writeln!(
            doc,
            "| {} | {:.0} % | {:.0} % of ticks | {} | {:.0} % |",
            e.seed,
            share(stopped, trace.len()),
            share(cut.len(), trace.len()),
            median.map_or_else(|| "—".to_owned(), |g| format!("{g:.1}×")),
            share(saturated, cut.len())
        )?;
    }
    writeln!(
        doc,
        "\n{mostly_stopped} of {n} adapters stand still at least 15 % of the time: their main tool is to stop \
         and wait for the localization to recover, not to drive carefully through the outage. {harder} of {n} \
         steer harder than pure pursuit while they slow down (median gain above 1), {at_limit} of them at times \
         up to the steering limit; the others cut ω at least as much as v. Both follow from the paper's \
         two-stage design and are worth knowing before deploying an adapter on a vehicle whose stopping or \
         steering behaves otherwise.",
        n = adapters.len()
    )?;

    // 3. Figures.
    let mut series = Vec::new();
    for run in store.list_runs(Some(campaign)).await? {
        series.push((format!("seed {}", run.seed), store.history(run.run_id).await?));
    }
    std::fs::write(figures.join("fitness_history.svg"), plot::fitness_history(&series)?)?;
    // The figure's adapter is the one that did best on scenarios it was not chosen on — validation — not
    // the one with the luckiest training scenario.
    let merit = |e: &Evolved| e.validation_fitness.or(e.record.fitness).unwrap_or(0.0);
    let best = adapters.iter().max_by(|a, b| merit(a).total_cmp(&merit(b))).context("at least one run")?;
    // Shown on the default scenario, which no run trains on (each run's noise seed derives from its run
    // seed), so the figure is a scenario the adapter has never seen — where the baseline fails.
    let prepared = PreparedScenario::new(&Scenario::default())?;
    let genome = best.record.genes;
    let (adapted, adapted_trace) = prepared.evaluate_traced(&genome)?;
    let (baseline, baseline_trace) = prepared.evaluate_traced(&Genome::baseline())?;
    let title = format!(
        "seed {}: adapted {:.1} m, mean xte {:.3} m vs baseline {:.1} m ({})",
        best.seed,
        adapted.distance_m,
        adapted.mean_cross_track_m,
        baseline.distance_m,
        baseline.stop.name()
    );
    let traces = [
        (format!("adapted (seed {})", best.seed), adapted_trace.as_slice()),
        ("baseline".into(), baseline_trace.as_slice()),
    ];
    std::fs::write(figures.join("trajectory.svg"), plot::trajectories(prepared.path().points(), &traces, &title)?)?;
    std::fs::write(
        figures.join("commands.svg"),
        plot::commands(&adapted_trace, &format!("seed {}: commands and uncertainty over time", best.seed))?,
    )?;
    std::fs::write(
        figures.join("cross_track.svg"),
        plot::cross_track(&traces, &format!("seed {}: cross-track error, adapted and baseline", best.seed))?,
    )?;
    std::fs::write(
        figures.join("fitness_spread.svg"),
        plot::run_history(
            &store.history(best.run_id).await?,
            &format!("seed {}: the population per generation", best.seed),
        )?,
    )?;
    let default_path = PreparedScenario::new(&Scenario::default())?;
    let path_title = format!("default path: {:.0} m", default_path.path().length());
    std::fs::write(figures.join("path.svg"), plot::trajectories(default_path.path().points(), &[], &path_title)?)?;
    writeln!(doc, "\n## Figures\n\n{provenance}")?;
    writeln!(doc, "The default scenario's path (paper Fig. 3):\n\n![path](figures/path.svg)\n")?;
    writeln!(doc, "Fitness history of every run (paper Fig. 6):\n\n![fitness history](figures/fitness_history.svg)\n")?;
    writeln!(
        doc,
        "The adapter with the best validation fitness ({}; seed {}, genome {}) and the baseline on the default \
         scenario, which no run trained on (paper Fig. 4):\n\n![trajectory](figures/trajectory.svg)\n",
        best.validation_fitness.map_or_else(|| "not validated".to_owned(), |f| format!("{f:.1}")),
        best.seed,
        best.record.genome_id
    )?;
    writeln!(
        doc,
        "Its cross-track error and the baseline's over time, with the intervals of degraded localization and \
         those in which the adapted vehicle stood still shaded (time, not distance, on the axis, so that a stop \
         has a width):\n\n![cross-track error](figures/cross_track.svg)\n"
    )?;
    writeln!(
        doc,
        "Its commands over time, each on its own axis: speeds, angular velocities, the steering angle \
         commanded, the look-ahead, and u with degraded localization shaded (paper Fig. 5):\n\n\
         ![commands](figures/commands.svg)\n"
    )?;
    writeln!(
        doc,
        "Its run's population per generation: best, mean ± one standard deviation, and worst:\n\n\
         ![fitness spread](figures/fitness_spread.svg)\n"
    )?;

    // 4. Past the paper: generalization.
    let held = held_out(args.held_out);
    let held_prepared: Vec<PreparedScenario> = held.iter().map(PreparedScenario::new).collect::<Result<_, _>>()?;
    let per_generation = spec(args, "per-generation paths", PathRegime::PerGeneration);
    let (pg_store, pg_campaign) =
        crate::evolve::run_embedded(&work.join("per_generation.db"), Some(&per_generation), args.threads, false, None)
            .await?;
    let pg_adapters = evolved(&pg_store, pg_campaign).await?;
    // Outages and GNSS fix states together: every genome scored on one scenario of each.
    let mixed_spec = CampaignSpec {
        presets: vec!["paper".into(), "gnss".into()],
        mix_variants: true,
        scenarios_per_genome: 2,
        ..spec(args, "outages + GNSS", PathRegime::Fixed)
    };
    let (mixed_store, mixed_campaign) =
        crate::evolve::run_embedded(&work.join("mixed.db"), Some(&mixed_spec), args.threads, false, None).await?;
    let mixed_adapters = evolved(&mixed_store, mixed_campaign).await?;
    writeln!(doc, "## Past the paper\n\n{provenance}")?;
    writeln!(
        doc,
        "### Generalization to unseen paths and noise\n\n{} held-out scenarios, none seen in evolution or \
         validation: the default scenario on generated path seeds 1000–{} and noise seeds 2000–{}, each with \
         its own target speed (1–2 m/s), outage length and gap, drift time constant (2–10 s) and white-noise \
         share (0–0.3), and a mis-calibrated reported covariance — Σ scaled by 2^x with x uniform in [−2, 2] \
         (over-confident below 1, as real localization stacks often are, under-confident above) and delayed \
         by 0–2 s — drawn from the stream `derive_seed(3000 + i, \"held-out\")` (see `held_out` in \
         `src/reproduce.rs`). \"Fixed path\" adapters evolved on the default path (the paper's setup), and \
         each is the one its run reports (chosen on validation scenarios); \"training best\" rows are a \
         run's best genome on its one training scenario where that is another genome — the adapter reported \
         before validation existed. \"New path per generation\" adapters evolved with a new generated path \
         every generation. \"Outages + GNSS\" adapters scored every genome on one outage scenario and one \
         GNSS fix-state scenario (see below). Completed = not aborted, with its 95 % Wilson interval; \
         over-confident Σ = completed among the scenarios whose Σ is scaled below 1; stopped = share of \
         control ticks below {STOPPED_BELOW_M_S} m/s.\n",
        held.len(),
        999 + held.len(),
        1999 + held.len()
    )?;
    writeln!(
        doc,
        "| controller | completed | 95 % interval | over-confident Σ | mean distance | mean avg. cross-track | \
         worst max cross-track | stopped |"
    )?;
    writeln!(doc, "|---|---|---|---|---|---|---|---|")?;
    let mut completions = Vec::new();
    let mut line = |label: String, g: &Generalization| {
        let (low, high) = wilson_95(g.completed, g.total);
        completions.push(plot::Completion {
            label: label.clone(),
            completed: g.completed,
            trials: g.total,
            interval: (low, high),
        });
        writeln!(
            doc,
            "| {label} | {}/{} | {low:.0}–{high:.0} % | {}/{} | {:.1} m | {:.3} m | {:.3} m | {:.0} % |",
            g.completed,
            g.total,
            g.over_confident.0,
            g.over_confident.1,
            g.distance,
            g.mean_xte,
            g.max_xte,
            100.0 * g.stopped
        )
    };
    line("baseline".into(), &generalize(&Genome::baseline(), &held_prepared)?)?;
    let mut fixed_held = 0;
    for e in &adapters {
        let g = generalize(&e.record.genes, &held_prepared)?;
        fixed_held += usize::from(g.completed as f64 >= 0.95 * g.total as f64);
        line(format!("fixed path, seed {}", e.seed), &g)?;
    }
    for (seed, genome) in training_best(&store, campaign, &adapters).await? {
        line(format!("fixed path, seed {seed}, training best"), &generalize(&genome, &held_prepared)?)?;
    }
    for e in &pg_adapters {
        line(format!("new path per generation, seed {}", e.seed), &generalize(&e.record.genes, &held_prepared)?)?;
    }
    let mut mixed_completion = Vec::new();
    for e in &mixed_adapters {
        let g = generalize(&e.record.genes, &held_prepared)?;
        line(format!("outages + GNSS, seed {}", e.seed), &g)?;
        mixed_completion.push(g.completed as f64 / g.total.max(1) as f64);
    }
    std::fs::write(
        figures.join("held_out.svg"),
        plot::completion(&completions, &format!("{} held-out scenarios: completed", held.len()))?,
    )?;
    writeln!(doc, "\n![held-out completion](figures/held_out.svg)")?;

    // 4b. Which genes carry weight: the reported adapters with one gene changed, on the same suite.
    writeln!(
        doc,
        "\n### Which genes matter (ablation)\n\nEach fixed-path run's reported adapter as evolved, with W_L \
         set to 0, with W_L's sign flipped, and with W_ω set to 0, on the same {} held-out scenarios: \
         completed, and mean fitness (Equation 5). A finding about a gene carries weight only if changing \
         the gene changes these.\n",
        held.len()
    )?;
    writeln!(doc, "| seed | as evolved | W_L = 0 | −W_L | W_ω = 0 |")?;
    writeln!(doc, "|---|---|---|---|---|")?;
    let (mut negligible_w_l, mut harmful_w_omega) = (0, 0);
    for e in &adapters {
        let g = e.record.genes;
        let variants = [g, Genome { w_l: 0.0, ..g }, Genome { w_l: -g.w_l, ..g }, Genome { w_omega: 0.0, ..g }];
        let mut cells = Vec::new();
        let mut means = Vec::new();
        for variant in &variants {
            let metrics = evaluate_lockstep(variant, &held_prepared.iter().collect::<Vec<_>>())?;
            let completed = metrics.iter().filter(|m| m.stop != StopReason::Aborted).count();
            let mean = metrics.iter().map(|m| m.fitness).sum::<f64>() / metrics.len().max(1) as f64;
            cells.push(format!("{completed}/{}, {mean:.1}", metrics.len()));
            means.push(mean);
        }
        // Within 1 % of the evolved adapter's mean fitness both ways: W_L does not matter for this adapter.
        if [means[1], means[2]].iter().all(|m| (m - means[0]).abs() <= 0.01 * means[0].abs()) {
            negligible_w_l += 1;
        }
        // More than 1 % better without the angular-velocity reduction: it hurts this adapter.
        if means[3] > means[0] + 0.01 * means[0].abs() {
            harmful_w_omega += 1;
        }
        writeln!(doc, "| {} | {} |", e.seed, cells.join(" | "))?;
    }
    writeln!(
        doc,
        "\nZeroing or flipping W_L moves the mean fitness by at most 1 % for {negligible_w_l} of {} adapters: \
         for those, finding 4 (the sign of W_L) says nothing about the adapter. Zeroing W_ω raises it by more \
         than 1 % for {harmful_w_omega} of them: there the evolved angular-velocity reduction hurts on unseen \
         scenarios.",
        adapters.len()
    )?;

    // 4c. How many scenarios per genome: the same campaign scored on K noise seeds per genome.
    writeln!(
        doc,
        "\n### How many scenarios per genome (K)\n\nThe fixed-path campaign again with each genome scored on K \
         scenarios (the default path with K noise seeds; fitness the mean over them), K = {}. Each run \
         reports its adapter as above (validation on unseen scenarios); all {} runs' adapters are pooled on \
         the {} held-out scenarios ({} trials per K). Evaluations stored measures the cost: simulation time \
         grows with it.\n",
        SCENARIOS_PER_GENOME_STUDIED.map(|k| k.to_string()).join(", "),
        args.seeds,
        held.len(),
        args.seeds as usize * held.len()
    )?;
    writeln!(
        doc,
        "| K | evaluations stored | completed | 95 % interval | mean distance | mean avg. cross-track | mean fitness |"
    )?;
    writeln!(doc, "|---|---|---|---|---|---|---|")?;
    let mut pooled_by_k = Vec::new();
    for k in SCENARIOS_PER_GENOME_STUDIED {
        let (k_store, k_campaign) = if k == 1 {
            (store.clone(), campaign)
        } else {
            let k_spec = CampaignSpec { scenarios_per_genome: k, ..spec(args, &format!("K = {k}"), PathRegime::Fixed) };
            crate::evolve::run_embedded(&work.join(format!("k{k}.db")), Some(&k_spec), args.threads, false, None)
                .await?
        };
        let (stored, _) = k_store.campaign_evaluation_counts(k_campaign).await?;
        let (mut completed, mut trials, mut distance, mut xte, mut fitness) = (0, 0, 0.0, 0.0, 0.0);
        for e in evolved(&k_store, k_campaign).await? {
            for m in evaluate_lockstep(&e.record.genes, &held_prepared.iter().collect::<Vec<_>>())? {
                completed += usize::from(m.stop != StopReason::Aborted);
                trials += 1;
                distance += m.distance_m;
                xte += m.mean_cross_track_m;
                fitness += m.fitness;
            }
        }
        let n = trials.max(1) as f64;
        let (low, high) = wilson_95(completed, trials);
        writeln!(
            doc,
            "| {k} | {stored} | {completed}/{trials} | {low:.0}–{high:.0} % | {:.1} m | {:.3} m | {:.1} |",
            distance / n,
            xte / n,
            fitness / n
        )?;
        pooled_by_k.push((k, completed, trials, low, high));
    }
    let default_k = evoadapt_coordinator::CampaignSpec::default().scenarios_per_genome;
    // The smallest K among those that completed the most, against the default.
    let best = pooled_by_k.iter().max_by_key(|p| (p.1, std::cmp::Reverse(p.0)));
    if let (Some(best), Some(chosen)) = (best, pooled_by_k.iter().find(|p| p.0 == default_k)) {
        let verdict = if chosen.0 == best.0 {
            String::new()
        } else if chosen.4 >= best.3 {
            " — within the 95 % interval of the best: more simulation would buy no completion this test can tell \
             apart"
                .to_owned()
        } else {
            format!(" — outside the best's 95 % interval: K = {} generalizes measurably better here", best.0)
        };
        writeln!(
            doc,
            "\nThe most held-out scenarios were completed with K = {} ({}/{}; the smallest K that did); \
             evoadapt's default, K = {default_k} (the paper's experiment above is K = 1), completed {}/{}{verdict}.",
            best.0, best.1, best.2, chosen.1, chosen.2,
        )?;
    }

    // 5. GNSS fix states (the paper's physical test, Fig. 8): the outage adapters transferred, and the
    // adapters evolved on outages and GNSS together.
    writeln!(
        doc,
        "\n### GNSS fix states (paper §V, Fig. 8)\n\nThe `gnss` preset: RTK fix σ = 0.02 m, RTK float 0.4 m, \
         single point 2.5 m, as a Markov chain, on noise seeds 1–{} (no run trained on them). \"Adapter\" rows \
         evolved on outages only and are transferred unchanged; \"outages + GNSS\" rows evolved with every \
         genome scored on one outage scenario and one GNSS scenario (`presets = [\"paper\", \"gnss\"]`, \
         `mix_variants = true`, K = 2) and chosen on validation scenarios of both kinds. Mean adapted speed \
         command and look-ahead per fix state, over all control ticks in that state:\n",
        args.seeds
    )?;
    writeln!(doc, "| controller | RTK fix: v, L | RTK float: v, L | single point: v, L | aborted |")?;
    writeln!(doc, "|---|---|---|---|---|")?;
    let gnss: Vec<PreparedScenario> = (1..=args.seeds)
        .map(|seed| PreparedScenario::new(&Scenario { noise_seed: seed, ..Scenario::preset("gnss").expect("preset") }))
        .collect::<Result<_, _>>()?;
    let mut figure_rows = Vec::new();
    let row = |label: String, genome: &Genome, doc: &mut String| per_state_row(doc, &label, genome, &gnss);
    let baseline_states = row("baseline".into(), &Genome::baseline(), &mut doc)?;
    figure_rows.push(("baseline".to_owned(), baseline_states.means));
    let mut transferred = Vec::new();
    for e in &adapters {
        transferred.push(row(format!("adapter, seed {}", e.seed), &e.record.genes, &mut doc)?.means);
    }
    let mut mixed = Vec::new();
    for e in &mixed_adapters {
        let p = row(format!("outages + GNSS, seed {}", e.seed), &e.record.genes, &mut doc)?;
        figure_rows.push((format!("outages + GNSS, seed {}", e.seed), p.means));
        mixed.push(p);
    }
    std::fs::write(
        figures.join("fix_states.svg"),
        plot::fix_states(&figure_rows, "Speed command and look-ahead per GNSS fix state")?,
    )?;
    writeln!(doc, "\n![per fix state](figures/fix_states.svg)\n")?;
    let stops_in_single_point = |m: &StateMeans| m[2].0 < 0.05;
    let slower_in_float = |m: &StateMeans| m[1].0 <= 0.8 * m[0].0;
    let count = |set: &[StateMeans], test: &dyn Fn(&StateMeans) -> bool| set.iter().filter(|m| test(m)).count();
    let mixed_means: Vec<StateMeans> = mixed.iter().map(|p| p.means).collect();
    let all_three = mixed_means
        .iter()
        .zip(&mixed_completion)
        .filter(|(m, c)| stops_in_single_point(m) && slower_in_float(m) && **c >= 0.95)
        .count();
    writeln!(
        doc,
        "On the real car the adapter stopped in single point and drove slower in float. Transferred from \
         outages, {} of {} adapters nearly stop in single point (mean v < 0.05 m/s) and {} of {} drive at most \
         0.8 × their fix speed in float. Evolved on outages and GNSS, {} of {} nearly stop in single point, {} \
         of {} drive at most 0.8 × their fix speed in float, and {} of {} do both while completing ≥ 95 % of the \
         held-out suite (the goal was 4 of 5). The baseline does not adapt.\n",
        count(&transferred, &stops_in_single_point),
        transferred.len(),
        count(&transferred, &slower_in_float),
        transferred.len(),
        count(&mixed_means, &stops_in_single_point),
        mixed.len(),
        count(&mixed_means, &slower_in_float),
        mixed.len(),
        all_three,
        mixed.len()
    )?;
    // Why float does or does not slow them: what slowing to 0.8 × in float would have scored, with the
    // speed gain's offset moved so that v̂ = 0.8 v at float's mean u and nothing else changed.
    writeln!(
        doc,
        "What slowing in float would buy here: each outages + GNSS adapter as evolved against the same adapter \
         with its speed offset O_v moved so that v̂ = 0.8·v at the mean u of float ticks (everything else \
         unchanged), mean fitness over the {} GNSS scenarios; and the largest |cross-track error| seen in \
         float (abort at 2.5 m):\n",
        gnss.len()
    )?;
    writeln!(
        doc,
        "| seed | u in float | v float / fix | fitness as evolved | fitness slowing in float | max cross-track in float |"
    )?;
    writeln!(doc, "|---|---|---|---|---|---|")?;
    // Relative change of the mean GNSS fitness when the adapter slows in float, per adapter that can.
    let mut changes = Vec::new();
    for (e, p) in mixed_adapters.iter().zip(&mixed) {
        let g = e.record.genes;
        let u_float = p.uncertainty[1];
        let slowed = if g.w_v > 0.0 && u_float.is_finite() {
            let o_v = (u_float - 0.2 / g.w_v).clamp(GENE_BOUNDS[2].0, GENE_BOUNDS[2].1);
            Some(per_state(&Genome { o_v, ..g }, &gnss)?)
        } else {
            None
        };
        let ratio = p.means[1].0 / p.means[0].0;
        let slowed_cell = match &slowed {
            Some(q) => {
                let change = 100.0 * (q.fitness - p.fitness) / p.fitness.abs().max(1e-9);
                changes.push(change);
                format!("{:.1} ({change:+.1} %; v float / fix {:.2})", q.fitness, q.means[1].0 / q.means[0].0)
            }
            None => "— (W_v = 0: v never adapts)".to_owned(),
        };
        writeln!(
            doc,
            "| {} | {u_float:.3} | {ratio:.2} | {:.1} | {slowed_cell} | {:.2} m |",
            e.seed, p.fitness, p.max_xte[1]
        )?;
    }
    let largest = changes.iter().fold(0.0f64, |m, c| m.max(c.abs()));
    let gain = changes.iter().fold(0.0f64, |m, c| m.max(*c));
    let loss = changes.iter().fold(0.0f64, |m, c| m.max(-c));
    let within_one = changes.iter().filter(|c| c.abs() <= 1.0).count();
    let held = mixed_completion.iter().filter(|c| **c >= 0.95).count();
    let model = "The reason is in the model: a float solution's error is a slowly drifting offset of about 0.4 m \
                 that does not grow with speed and stays far from the 2.5 m abort, so driving slower covers less \
                 distance (which fitness rewards) without reducing the cross-track error (which it penalizes). On \
                 the car, slower driving presumably helped through what this kinematic model leaves out (tracking \
                 lag and tyre dynamics that grow with speed, a controller reacting to a jumping estimate); \
                 reproducing the finding needs a vehicle model in which speed makes a given localization error \
                 costlier.";
    let why = if gain > 3.0 {
        format!(
            "Moving float speed to about 0.8 × raised the mean fitness by up to {gain:.1} %: there is a reward to \
             find, and the GA did not find it everywhere within this budget."
        )
    } else if largest <= 3.0 {
        format!(
            "Float speed is nearly free of consequence here: moving it to about 0.8 × changed the mean fitness by \
             at most {largest:.1} % ({within_one} of {} within 1 %), so selection barely acts on it and the \
             evolved float speed is whatever the adapter's outage behaviour implies. {model}",
            changes.len()
        )
    } else {
        format!(
            "Slowing in float does not pay here: moving float speed to about 0.8 × lowered the mean fitness by up \
             to {loss:.1} % and raised it by at most {gain:.1} %, so selection keeps the fix speed. {model}"
        )
    };
    writeln!(
        doc,
        "\nThe baseline, which never slows, stayed within {:.2} m of the path in float (single point: {:.2} m). \
         {why} Training on both kinds of degradation also halves the outage scenarios each genome is scored on: \
         {held} of {} outages + GNSS adapters completed ≥ 95 % of the held-out (outage) suite, against {} of {} \
         fixed-path ones.\n",
        baseline_states.max_xte[1],
        baseline_states.max_xte[2],
        mixed_completion.len(),
        fixed_held,
        adapters.len()
    )?;
    where_speed_has_a_price(args, figures, work, &command, &adapters, &mut doc).await?;
    how_to_search(args, figures, work, &command, &mut doc).await?;
    writeln!(
        doc,
        "## How to regenerate\n\n```sh\ncargo run --release -- reproduce --out docs\n```\n\nThe run is deterministic: \
         the same command on any machine gives the same tables and figures (`{SIM_VERSION}`)."
    )?;
    Ok(doc)
}

/// The rally suite held out from evolution: scenario i is the rally preset on generated path seed
/// 5000 + i (40 segments of 10 m) and noise seed 6000 + i, at a target speed drawn in [4, 6] m/s from the
/// stream `derive_seed(7000 + i, "rally-held-out")`.
fn rally_held_out(n: u64) -> Vec<Scenario> {
    let rally = Scenario::preset("rally").expect("preset");
    (0..n)
        .map(|i| {
            let mut draw = SimRng::new(derive_seed(7000 + i, "rally-held-out"));
            let mut s =
                Scenario { path: PathSpec::generated(5000 + i, 40, 10.0), noise_seed: 6000 + i, ..rally.clone() };
            s.controller.target_speed_m_s = draw.uniform_in(4.0, 6.0);
            s
        })
        .collect()
}

/// A controller on a suite: completed, total, mean fitness, mean of the runs' mean cross-track errors and
/// the share of control ticks it stood still.
fn on_suite(genome: &Genome, suite: &[PreparedScenario]) -> Result<(usize, usize, f64, f64, f64)> {
    let g = generalize(genome, suite)?;
    Ok((g.completed, g.total, g.fitness_sum / suite.len().max(1) as f64, g.mean_xte, g.stopped))
}

/// "Where speed has a price": adapters evolved on the rally preset (a dynamic vehicle at 5 m/s with
/// delays, under GNSS fix states), per fix state and on a held-out rally suite, with the W_L ablation;
/// how the outage adapters' float speed depends on the float σ and on the reported Σ's calibration; and
/// the two vehicle models side by side on the paper's own scenario.
async fn where_speed_has_a_price(
    args: &ReproduceArgs,
    figures: &Path,
    work: &Path,
    command: &str,
    adapters: &[Evolved],
    doc: &mut String,
) -> Result<()> {
    let k = CampaignSpec::default().scenarios_per_genome;
    let campaign = CampaignSpec {
        presets: vec!["rally".into()],
        scenarios_per_genome: k,
        ..spec(args, "rally", PathRegime::Fixed)
    };
    let (store, campaign_id) =
        crate::evolve::run_embedded(&work.join("rally.db"), Some(&campaign), args.threads, false, None).await?;
    let rally = evolved(&store, campaign_id).await?;
    let preset = Scenario::preset("rally")?;
    writeln!(
        doc,
        "\n## Where speed has a price: the rally preset\n\n*Produced by `{command}` (`{SIM_VERSION}`): {} seeds × \
         population {} × {} generations, K = {k}, validation as above.*\n\nThe kinematic model at 1 m/s makes \
         float speed nearly free (above). The `rally` preset gives speed its price: CommonRoad's dynamic \
         single-track model with AutoRally's mass, inertia and tyres, a 50-ms steering dead time and a 50-ms \
         servo lag, a pose estimate 50 ms old, 5 m/s commanded on a 400-m path of 6.4-m arcs (3.9 m/s² of \
         lateral acceleration), under the GNSS fix-state chain of the `gnss` preset. Adapters evolved on it, \
         per fix state over rally noise seeds 1–{} (mean adapted speed command and look-ahead over the control \
         ticks in that state):\n",
        args.seeds, args.population, args.generations, args.seeds
    )?;
    let scenarios: Vec<PreparedScenario> = (1..=args.seeds)
        .map(|seed| PreparedScenario::new(&Scenario { noise_seed: seed, ..preset.clone() }))
        .collect::<Result<_, _>>()?;
    writeln!(doc, "| controller | RTK fix: v, L | RTK float: v, L | single point: v, L | aborted |")?;
    writeln!(doc, "|---|---|---|---|---|")?;
    let mut figure_rows = Vec::new();
    let mut evolved_states = Vec::new();
    let controllers = std::iter::once(("baseline".to_owned(), Genome::baseline()))
        .chain(rally.iter().map(|e| (format!("rally adapter, seed {}", e.seed), e.record.genes)));
    for (label, genome) in controllers {
        let m = per_state_row(doc, &label, &genome, &scenarios)?.means;
        if label != "baseline" {
            evolved_states.push(m);
        }
        figure_rows.push((label, m));
    }
    std::fs::write(
        figures.join("rally_fix_states.svg"),
        plot::fix_states(&figure_rows, "Rally: speed command and look-ahead per GNSS fix state")?,
    )?;
    writeln!(doc, "\n![rally, per fix state](figures/rally_fix_states.svg)\n")?;
    let count = |test: &dyn Fn(&StateMeans) -> bool| evolved_states.iter().filter(|m| test(m)).count();
    writeln!(
        doc,
        "Of {} rally adapters, {} nearly stop in single point (a mean v of at most 5 % of their fix speed: the \
         0.05 m/s of the 1-m/s tables above, scaled), {} drive at most 0.8 × their fix speed in float, and {} use \
         a longer look-ahead in float than in fix (the paper's Fig. 8 has all three).\n",
        evolved_states.len(),
        count(&|m| m[2].0 <= 0.05 * m[0].0),
        count(&|m| m[1].0 <= 0.8 * m[0].0),
        count(&|m| m[1].1 > m[0].1),
    )?;
    // Held out, with the W_L ablation.
    let held: Vec<PreparedScenario> =
        rally_held_out(args.held_out).iter().map(PreparedScenario::new).collect::<Result<_, _>>()?;
    writeln!(
        doc,
        "On {} held-out rally scenarios (new 400-m paths and noise, a target speed of 4–6 m/s), each controller \
         and each rally adapter with W_L set to 0 (the look-ahead then no longer follows u): completed (95 % \
         interval), mean fitness, mean cross-track error, share of control ticks stood still:\n",
        held.len()
    )?;
    writeln!(
        doc,
        "| controller | completed | mean fitness | mean cross-track | stood still | with W_L = 0: completed, mean fitness |"
    )?;
    writeln!(doc, "|---|---|---|---|---|---|")?;
    let (done, total, fitness, xte, still) = on_suite(&Genome::baseline(), &held)?;
    let (lo, hi) = wilson_95(done, total);
    writeln!(
        doc,
        "| baseline | {done}/{total} ({lo:.0}–{hi:.0} %) | {fitness:.1} | {xte:.3} m | {:.1} % | — |",
        100.0 * still
    )?;
    let mut w_l_neutral = 0;
    for e in &rally {
        let (done, total, fitness, xte, still) = on_suite(&e.record.genes, &held)?;
        let (lo, hi) = wilson_95(done, total);
        let (done_0, _, fitness_0, _, _) = on_suite(&Genome { w_l: 0.0, ..e.record.genes }, &held)?;
        w_l_neutral += usize::from((fitness_0 - fitness).abs() <= 0.01 * fitness.abs());
        writeln!(
            doc,
            "| rally adapter, seed {} | {done}/{total} ({lo:.0}–{hi:.0} %) | {fitness:.1} | {xte:.3} m | {:.1} % | \
             {done_0}/{total}, {fitness_0:.1} |",
            e.seed,
            100.0 * still
        )?;
    }
    writeln!(
        doc,
        "\nZeroing W_L moves the held-out mean fitness by at most 1 % for {w_l_neutral} of {} rally adapters \
         (on the paper's scenario, above, the same test).\n",
        rally.len()
    )?;
    // The transfer's dependence on the float σ and on the reported Σ's calibration.
    let sigmas = [0.2, 0.4, 0.6, 0.8, 1.0];
    let scales = [0.5, 1.0, 2.0];
    writeln!(
        doc,
        "How the outage adapters (the Table II runs, kinematic, 1 m/s) would treat RTK float depends on where \
         their evolved offsets sit relative to float's covariance: on the `gnss` preset (noise seeds 1–{}) with \
         float's σ and the reported Σ's scale changed, the median over the {} adapters of their float/fix \
         speed ratio, and how many drive at most 0.8 × their fix speed in float:\n",
        args.seeds,
        adapters.len()
    )?;
    let mut header = "| float σ |".to_owned();
    let mut rule = "|---|".to_owned();
    for scale in scales {
        write!(header, " reported Σ × {scale} |")?;
        rule.push_str("---|");
    }
    writeln!(doc, "{header}\n{rule}")?;
    for sigma in sigmas {
        let mut line = format!("| {sigma} m |");
        for scale in scales {
            let mut gnss = Scenario::preset("gnss")?;
            if let Schedule::GnssFixStates(p) = &mut gnss.localization.schedule {
                p.sigma_m[1] = sigma;
            }
            gnss.localization.covariance_scale = scale;
            let suite: Vec<PreparedScenario> = (1..=args.seeds)
                .map(|seed| PreparedScenario::new(&Scenario { noise_seed: seed, ..gnss.clone() }))
                .collect::<Result<_, _>>()?;
            let mut ratios = Vec::new();
            for e in adapters {
                let m = per_state(&e.record.genes, &suite)?.means;
                ratios.push(m[1].0 / m[0].0);
            }
            ratios.sort_by(f64::total_cmp);
            let slower = ratios.iter().filter(|r| **r <= 0.8).count();
            write!(line, " {:.2} ({slower}/{}) |", quantile(&ratios, 0.5), ratios.len())?;
        }
        writeln!(doc, "{line}")?;
    }
    // The two vehicle models on the paper's scenario.
    writeln!(
        doc,
        "\nThe kinematic and the dynamic vehicle on the paper's own scenario (each Table II run's scenario, \
         1 m/s, no delays), the run's adapter and the baseline: mean cross-track error with each model and \
         how the runs ended.\n"
    )?;
    writeln!(
        doc,
        "| run (seed) | adapter: kinematic | adapter: single-track | baseline: kinematic | baseline: single-track |"
    )?;
    writeln!(doc, "|---|---|---|---|---|")?;
    let mut largest: f64 = 0.0;
    for e in adapters {
        let dynamic = Scenario {
            vehicle: VehicleParams { model: preset.vehicle.model.clone(), ..e.run_scenario.vehicle.clone() },
            ..e.run_scenario.clone()
        };
        let mut cells = Vec::new();
        for genome in [e.record.genes, Genome::baseline()] {
            let kinematic = PreparedScenario::new(&e.run_scenario)?.evaluate(&genome)?;
            let single_track = PreparedScenario::new(&dynamic)?.evaluate(&genome)?;
            if kinematic.stop != StopReason::Aborted && single_track.stop != StopReason::Aborted {
                largest = largest.max((kinematic.mean_cross_track_m - single_track.mean_cross_track_m).abs());
            }
            for m in [kinematic, single_track] {
                cells.push(format!("{:.3} m ({})", m.mean_cross_track_m, m.stop.name()));
            }
        }
        writeln!(doc, "| {} | {} |", e.seed, cells.join(" | "))?;
    }
    writeln!(
        doc,
        "\nWhere both completed, the two models' mean cross-track errors differ by at most {largest:.3} m: at 1 m/s \
         and 0.36 m/s² of lateral acceleration the tyres barely slip (AutoRally's cornering stiffness is \
         proportional to axle load, so the car is neutral-steering and its steady yaw rate is v·δ/L, the \
         kinematic one's v·tan δ/L), and the slip dynamics settle in a few hundredths of a second. What \
         separates the models is speed and delay, not the model at walking pace.\n"
    )?;
    Ok(())
}

/// One search "How to search" compares.
struct Search {
    /// The row's label.
    label: &'static str,
    /// The strategy.
    strategy: &'static str,
    /// The population it runs at (0: the paper's): CMA-ES at purecma's default λ = 10 for nine genes plus
    /// the elite, differential evolution at NP = 25 plus the elite.
    population: u32,
    /// The least population it can run with.
    least: u32,
    /// Whether every generation draws new noise seeds.
    new_noise: bool,
    /// Noise seeds per genome (0: the campaign default); more of them buy fewer generations, so that
    /// every row simulates about as many scenario-evaluations.
    scenarios_per_genome: u32,
    /// Genomes raced on [`RACE_SCENARIOS`] more noise seeds at the top of every generation (0: none); the
    /// row runs fewer generations for them, as if each generation raced one wave.
    race_top: u32,
    /// NSGA-II's objectives (empty: its default, distance against mean cross-track error).
    objectives: &'static [&'static str],
    /// Whether CMA-ES restarts (IPOP, with [`IPOP_TOL_FUN`] and [`IPOP_TOL_X`]).
    ipop: bool,
}

/// The IPOP row's stopping thresholds: pycma's 1e-11 would never stop a search of 1 250 evaluations,
/// whose step stays above 1e-3 of a gene's range; fitness is ~160 here, and best values within 0.1 of
/// each other over 37 iterations, or a step below 0.1 % of every gene's range, make no difference an
/// adapter's fitness could show.
const IPOP_TOL_FUN: f64 = 0.1;
const IPOP_TOL_X: f64 = 1e-3;

/// The label of the CMA-ES row with IPOP restarts.
const CMAES_IPOP: &str = "cmaes, IPOP restarts";

/// Extra noise seeds of a raced genome in "How to search".
const RACE_SCENARIOS: u32 = 8;

impl Search {
    /// A row at the campaign's K, on fixed noise, racing nothing.
    const fn new(label: &'static str, strategy: &'static str, population: u32, least: u32) -> Search {
        Search {
            label,
            strategy,
            population,
            least,
            new_noise: false,
            scenarios_per_genome: 0,
            race_top: 0,
            objectives: &[],
            ipop: false,
        }
    }

    /// The row with new noise seeds every generation.
    const fn with_new_noise(self) -> Search {
        Search { new_noise: true, ..self }
    }

    /// The row with `k` noise seeds per genome.
    const fn with_seeds(self, k: u32) -> Search {
        Search { scenarios_per_genome: k, ..self }
    }

    /// The row racing the best `top` genomes of every generation.
    const fn racing(self, top: u32) -> Search {
        Search { race_top: top, ..self }
    }

    /// The NSGA-II row trading off `objectives`.
    const fn trading(self, objectives: &'static [&'static str]) -> Search {
        Search { objectives, ..self }
    }

    /// The CMA-ES row with IPOP restarts.
    const fn restarting(self) -> Search {
        Search { ipop: true, ..self }
    }
}

/// The label of the NSGA-II row that trades distance against the time stood still.
const NSGA2_STILL: &str = "nsga2, distance against time stood still";

const SEARCHES: [Search; 14] = [
    Search::new("ga", "ga", 0, 2),
    Search::new("nsga2", "nsga2", 0, 3),
    Search::new(NSGA2_STILL, "nsga2", 0, 3).trading(&["distance_m:max", "still_s:min"]),
    Search::new("random", "random", 0, 2),
    Search::new("cmaes", "cmaes", 11, 3),
    Search::new(CMAES_IPOP, "cmaes", 11, 3).restarting(),
    Search::new("de", "de", 26, 5),
    Search::new("jade", "jade", 26, 5),
    Search::new("ga, new noise every generation", "ga", 0, 2).with_new_noise(),
    Search::new("de, new noise every generation", "de", 26, 5).with_new_noise(),
    Search::new("ga, K = 8", "ga", 0, 2).with_seeds(8),
    Search::new("de, K = 8", "de", 26, 5).with_seeds(8),
    Search::new("ga, racing the best 5", "ga", 0, 6).racing(5),
    Search::new("de, racing the best 5", "de", 26, 6).racing(5),
];

/// Noise seeds per run on which each reported adapter is scored afresh.
const FRESH_NOISE_SEEDS: u64 = 20;

/// The `q`-quantile of sorted `values` (nearest rank).
fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() as f64 - 1.0) * q).round() as usize]
}

/// Mean and standard error.
fn mean_and_se(values: &[f64]) -> (f64, f64) {
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0);
    (mean, (var / n).sqrt())
}

/// One strategy's runs in "How to search".
struct Searched {
    name: &'static str,
    /// Whether its generations drew new noise seeds.
    new_noise: bool,
    /// Whether it scored each genome on more noise seeds than the others (and so ran fewer generations).
    more_seeds: bool,
    population: u32,
    generations: u32,
    /// Per run: best-so-far training fitness after each generation, with the evaluations spent by then.
    curves: Vec<Vec<(u32, f64)>>,
    /// Per run: its reported adapter's mean fitness on fresh noise seeds.
    fresh: Vec<f64>,
    /// Per run: its reported adapter's training fitness.
    training: Vec<f64>,
    /// Simulated evaluations per run (stored minus reused).
    simulated: f64,
}

impl Searched {
    /// Whether its training fitnesses compare with the other rows': the same noise seeds for a genome
    /// throughout, as many of them.
    fn comparable_in_training(&self) -> bool {
        !self.new_noise && !self.more_seeds
    }

    /// Best-so-far fitness of each run once `evaluations` are spent (its generation 0 if fewer).
    fn at(&self, evaluations: u32) -> Vec<f64> {
        let mut out: Vec<f64> = self
            .curves
            .iter()
            .filter_map(|c| c.iter().take_while(|p| p.0 <= evaluations).last().or(c.first()).map(|p| p.1))
            .collect();
        out.sort_by(f64::total_cmp);
        out
    }
}

/// "How to search": the same problem (the default scenario, K = 2 and validation, as `evolve` runs it) at
/// the same budget in genome evaluations for each strategy, over `--search-seeds` runs each.
/// Runs each of `searches` on `preset` over `--search-seeds` runs at the budget of the paper's GA, and
/// scores each run's reported adapter on fresh noise; also returns each search's store and campaign.
async fn run_searches(
    args: &ReproduceArgs,
    work: &Path,
    preset: &str,
    searches: &[Search],
) -> Result<(Vec<Searched>, Vec<(&'static str, Store, i64)>)> {
    let budget = args.population * args.generations;
    let seeds: Vec<u64> = (1..=args.search_seeds).collect();
    let mut searched = Vec::new();
    // Per strategy: its store and campaign, for the trade-offs.
    let mut stores = Vec::new();
    let default_k = CampaignSpec::default().scenarios_per_genome;
    for (i, search) in searches.iter().enumerate() {
        let population = match search.population {
            0 => args.population,
            preferred => preferred.min(args.population.max(search.least)),
        };
        let k = if search.scenarios_per_genome == 0 { default_k } else { search.scenarios_per_genome };
        let racing = evoadapt_coordinator::campaign::RacingPolicy { top: search.race_top, scenarios: RACE_SCENARIOS };
        let per_generation = population * k + racing.top * racing.extra_scenarios();
        let generations = (budget * default_k / per_generation).max(1);
        let spec = CampaignSpec {
            name: format!("search: {}", search.label),
            seeds: seeds.clone(),
            ga: GaConfig { population, generations, ..GaConfig::default() },
            strategy: match evoadapt_coordinator::StrategyConfig::named(search.strategy)? {
                StrategyConfig::Nsga2 { eta_c, eta_m, .. } if !search.objectives.is_empty() => {
                    StrategyConfig::Nsga2 { objectives: Objectives::parse(search.objectives)?, eta_c, eta_m }
                }
                StrategyConfig::Cmaes { sigma0, .. } if search.ipop => {
                    StrategyConfig::Cmaes { sigma0, ipop: true, tol_fun: IPOP_TOL_FUN, tol_x: IPOP_TOL_X }
                }
                strategy => strategy,
            },
            noise_regime: if search.new_noise { NoiseRegime::PerGeneration } else { NoiseRegime::Fixed },
            scenarios_per_genome: k,
            racing,
            presets: vec![preset.into()],
            ..CampaignSpec::default()
        };
        let db = work.join(format!("search-{preset}-{i}-{}.db", search.strategy));
        let (store, campaign) = crate::evolve::run_embedded(&db, Some(&spec), args.threads, false, None).await?;
        let (stored, reused) = store.campaign_evaluation_counts(campaign).await?;
        let mut result = Searched {
            name: search.label,
            new_noise: search.new_noise,
            more_seeds: k > default_k || !racing.is_off(),
            population,
            generations,
            curves: Vec::new(),
            fresh: Vec::new(),
            training: Vec::new(),
            simulated: (stored - reused) as f64 / seeds.len() as f64,
        };
        for run in store.list_runs(Some(campaign)).await? {
            let mut best = f64::NEG_INFINITY;
            let curve = store
                .history(run.run_id)
                .await?
                .iter()
                .map(|g| {
                    best = best.max(g.best_fitness);
                    ((g.generation + 1) * population, best)
                })
                .collect();
            result.curves.push(curve);
            let record = crate::evolve::reported_genome(&store, &run).await?.context("a finished run has genomes")?;
            result.training.push(record.mean_metrics.map_or(f64::NAN, |m| m.fitness));
            let config: RunConfig = serde_json::from_str(&run.config_json)?;
            let fresh: Vec<PreparedScenario> = (0..FRESH_NOISE_SEEDS)
                .map(|j| {
                    PreparedScenario::new(&Scenario {
                        noise_seed: evoadapt_sim::rng::derive_indexed_seed(run.seed, "fresh-noise", j),
                        ..config.base_scenario.clone()
                    })
                })
                .collect::<Result<_, _>>()?;
            let mut total = 0.0;
            for m in evaluate_lockstep(&record.genes, &fresh.iter().collect::<Vec<_>>())? {
                total += m.fitness;
            }
            result.fresh.push(total / FRESH_NOISE_SEEDS as f64);
        }
        searched.push(result);
        stores.push((search.label, store, campaign));
    }
    Ok((searched, stores))
}

/// The comparison table of `searched` (which holds random search) at `budget`, with each search's
/// verdict against random search and how many runs reached the GA's median final training fitness.
fn search_table(doc: &mut String, searched: &[Searched], budget: u32) -> Result<()> {
    let checkpoints = [budget / 5, 2 * budget / 5, budget];
    writeln!(
        doc,
        "| strategy | population × generations | scenario-evaluations simulated per run | after {} | after {} | after {} | reported adapter, training | fresh noise |",
        checkpoints[0], checkpoints[1], checkpoints[2]
    )?;
    writeln!(doc, "|---|---|---|---|---|---|---|---|")?;
    let cell = |values: &[f64]| {
        format!("{:.1} ({:.1}–{:.1})", quantile(values, 0.5), quantile(values, 0.25), quantile(values, 0.75))
    };
    for s in searched {
        let mut training = s.training.clone();
        training.sort_by(f64::total_cmp);
        let (fresh, se) = mean_and_se(&s.fresh);
        writeln!(
            doc,
            "| {} | {} × {} | {:.0} | {} | {} | {} | {} | {fresh:.1} ± {:.1} |",
            s.name,
            s.population,
            s.generations,
            s.simulated,
            cell(&s.at(checkpoints[0])),
            cell(&s.at(checkpoints[1])),
            cell(&s.at(checkpoints[2])),
            cell(&training),
            2.0 * se
        )?;
    }
    // Against the baseline every comparison needs: random search.
    let random = searched.iter().find(|s| s.name == "random").context("random search is compared")?;
    let (random_fresh, random_se) = mean_and_se(&random.fresh);
    let random_final = random.at(budget);
    let mut verdicts = Vec::new();
    for s in searched.iter().filter(|s| s.name != "random") {
        let (fresh, se) = mean_and_se(&s.fresh);
        let spread = 2.0 * (se * se + random_se * random_se).sqrt();
        let training = quantile(&s.at(budget), 0.5);
        let training_verdict = if s.new_noise {
            "training not comparable (other noise every generation)"
        } else if s.more_seeds {
            "training not comparable (means over more noise seeds)"
        } else if training > quantile(&random_final, 0.75) {
            "above random search's third quartile in training"
        } else if training < quantile(&random_final, 0.25) {
            "below random search's first quartile in training"
        } else {
            "within random search's interquartile range in training"
        };
        let fresh_verdict = if fresh - random_fresh > spread {
            format!(
                "better than random on fresh noise by {:.1} (more than the {spread:.1} two standard errors)",
                fresh - random_fresh
            )
        } else if random_fresh - fresh > spread {
            format!("worse than random on fresh noise by {:.1} (more than {spread:.1})", random_fresh - fresh)
        } else {
            format!("within two standard errors ({spread:.1}) of random on fresh noise ({:+.1})", fresh - random_fresh)
        };
        verdicts.push(format!("**{}**: {training_verdict}; {fresh_verdict}", s.name));
    }
    writeln!(doc, "\nAgainst random search: {}.\n", verdicts.join("; "))?;
    if let Some(ga) = searched.iter().find(|s| s.name == "ga") {
        let target = quantile(&ga.at(budget), 0.5);
        let reached: Vec<String> = searched
            .iter()
            .filter(|s| s.comparable_in_training())
            .map(|s| {
                let mut needed: Vec<f64> =
                    s.curves.iter().filter_map(|c| c.iter().find(|p| p.1 >= target).map(|p| f64::from(p.0))).collect();
                needed.sort_by(f64::total_cmp);
                match needed.len() {
                    0 => format!("{} 0 of {}", s.name, s.curves.len()),
                    n => format!("{} {n} of {} (median {:.0})", s.name, s.curves.len(), quantile(&needed, 0.5)),
                }
            })
            .collect();
        writeln!(
            doc,
            "Runs whose best so far reaches the GA's median final training fitness ({target:.1}) within the budget, \
             and the evaluations they needed: {}.\n",
            reached.join(", ")
        )?;
    }
    Ok(())
}

async fn how_to_search(
    args: &ReproduceArgs,
    figures: &Path,
    work: &Path,
    command: &str,
    doc: &mut String,
) -> Result<()> {
    let budget = args.population * args.generations;
    let seeds = args.search_seeds;
    let (searched, stores) = run_searches(args, work, "paper", &SEARCHES).await?;
    writeln!(
        doc,
        "\n## How to search\n\n*Produced by `{command}` (`{SIM_VERSION}`): {} runs per strategy (seeds 1–{}), each \
         at a budget of {budget} genome evaluations (population × generations, copies included), on the \
         default scenario with K = 2 noise seeds per genome and the reported adapter chosen on validation, as \
         `evolve` runs a campaign.*\n\nThe paper's GA against uniform random search, CMA-ES (λ = population − 1) \
         and differential evolution (DE/rand/1/bin and JADE, NP = population − 1), each keeping its best genome \
         as an elite, and NSGA-II on distance ↑ and mean cross-track error ↓ (N = population − 1, its fitness \
         columns the Equation 5 fitness it does not optimise; its reported adapter is the member of the last \
         generation's front, of up to five spread along it by crowding distance, with the best validation \
         fitness); two rows resample noise (`noise_regime = \"per_generation\"`): every generation \
         draws K new noise seeds, so a surviving genome is scored again on noise it was not chosen on, and \
         its training fitness is that of its own generation's seeds (their best-so-far columns are therefore \
         maxima over many more noise draws and do not compare with the other rows; fresh noise does); the \
         last two score every genome on K = 8 noise seeds instead of 2 and so run a quarter of the genome \
         evaluations, for about the same number of simulated scenario-evaluations (their training means are \
         over other, more seeds: only fresh noise compares; they are left out of the figure); the two \
         racing rows (`[racing] top = 5, scenarios = {RACE_SCENARIOS}`) evaluate the five best distinct \
         genomes of every generation and its elite on {RACE_SCENARIOS} more noise seeds once its K = 2 \
         results are in, in waves until the five best are all raced, and run as many generations as a \
         budget spent on one wave per generation allows (the column of simulated scenario-evaluations \
         says what the waves really cost; their raced genomes' training means are over 10 seeds: only \
         fresh noise compares, and they are left out of the figure). Best \
         training fitness so far: median (first–third quartile) over the runs. \"Fresh \
         noise\": each run's reported adapter scored on {FRESH_NOISE_SEEDS} noise seeds no run trained or \
         validated on (its run's scenario; the stream `fresh-noise`), mean over the runs ± 2 standard errors.\n",
        seeds, seeds
    )?;
    search_table(doc, &searched, budget)?;
    restarts(&stores, doc).await?;
    // In genome evaluations: the rows with more seeds per genome pay more for each, so they are left out.
    // The second NSGA-II row and the IPOP row are left out too, for the figure's eight colours: the first
    // does not aim at fitness any more than the first NSGA-II row does, the second is CMA-ES's curve until
    // its first restart.
    let curves: Vec<plot::SearchCurve> = searched
        .iter()
        .filter(|s| !s.more_seeds && s.name != NSGA2_STILL && s.name != CMAES_IPOP)
        .map(|s| {
            let mut points = Vec::new();
            let longest = s.curves.iter().map(Vec::len).max().unwrap_or(0);
            for g in 0..longest {
                let evaluations = (g as u32 + 1) * s.population;
                let at = s.at(evaluations);
                points.push((f64::from(evaluations), quantile(&at, 0.5), quantile(&at, 0.25), quantile(&at, 0.75)));
            }
            plot::SearchCurve { label: s.name.to_owned(), points }
        })
        .collect();
    std::fs::write(
        figures.join("search_strategies.svg"),
        plot::search_curves(&curves, "Best training fitness so far: median and interquartile band")?,
    )?;
    writeln!(doc, "![best so far per strategy](figures/search_strategies.svg)\n")?;
    tradeoffs(&stores, figures, doc).await?;
    how_to_search_on_rally(args, work, command, doc).await
}

/// The searches "How to search" repeats on the rally preset: the paper's GA, the random baseline, and the
/// two that were best on fresh noise or in training on the paper's scenario.
const RALLY_SEARCHES: [Search; 4] = [
    Search::new("ga", "ga", 0, 2),
    Search::new("random", "random", 0, 2),
    Search::new("cmaes", "cmaes", 11, 3),
    Search::new("de", "de", 26, 5),
];

/// "How to search" again where speed has a price: on the rally preset.
async fn how_to_search_on_rally(args: &ReproduceArgs, work: &Path, command: &str, doc: &mut String) -> Result<()> {
    let budget = args.population * args.generations;
    let (searched, _) = run_searches(args, work, "rally", &RALLY_SEARCHES).await?;
    writeln!(
        doc,
        "### On the rally preset\n\n*Produced by `{command}` (`{SIM_VERSION}`): {} runs per strategy, the same \
         budgets and settings as above, on the `rally` preset (the dynamic vehicle of \"Where speed has a \
         price\"); fresh noise: {FRESH_NOISE_SEEDS} unseen noise seeds of each run's rally scenario.*\n\nThe \
         same question where the adapter's speed has consequences: does the way of searching change the \
         adapter a user gets?\n",
        args.search_seeds
    )?;
    search_table(doc, &searched, budget)
}

/// How often the IPOP row's runs restarted CMA-ES (from each run's last stored state).
async fn restarts(stores: &[(&str, Store, i64)], doc: &mut String) -> Result<()> {
    let (_, store, campaign) = stores.iter().find(|s| s.0 == CMAES_IPOP).context("compared above")?;
    let mut counts = Vec::new();
    for run in store.list_runs(Some(*campaign)).await? {
        let states = store.strategy_states(run.run_id).await?;
        let (_, last) = states.last().context("a CMA-ES run stores its states")?;
        let StrategyState::Cmaes(state) = StrategyState::from_stored(Some(last))? else {
            anyhow::bail!("run {} of the IPOP row stored no CMA-ES state", run.run_id);
        };
        counts.push(state.restarts);
    }
    let restarted = counts.iter().filter(|&&c| c > 0).count();
    writeln!(
        doc,
        "The IPOP row (`ipop = true`, `tol_fun = {IPOP_TOL_FUN}`, `tol_x = {IPOP_TOL_X}`: fitness is about 160 \
         here, and a step below 0.1 % of every gene's range changes nothing an adapter's fitness could show; \
         pycma's 1e-11 would never stop a search of this budget) restarted CMA-ES in {restarted} of {} runs \
         ({} restarts in all).\n",
        counts.len(),
        counts.iter().sum::<u32>()
    )?;
    Ok(())
}

/// A second objective "What one fitness hides" sets against distance travelled, minimised: the NSGA-II
/// row that traded it off, how it is read from a genome's mean metrics, and how it is written.
struct Against {
    /// The label of the NSGA-II row of [`SEARCHES`] whose runs traded distance against it.
    search: &'static str,
    /// Its value in a genome's mean metrics.
    value: fn(&Metrics) -> f64,
    /// What it is, in a sentence's words.
    words: &'static str,
    /// The figure's file and its axis.
    figure: &'static str,
    axis: &'static str,
    /// A value with its unit.
    show: fn(f64) -> String,
    /// Whether the table also shows the mean cross-track error, which the fronts do not trade off.
    with_cross_track: bool,
}

const AGAINST_CROSS_TRACK: Against = Against {
    search: "nsga2",
    value: |m| m.mean_cross_track_m,
    words: "mean cross-track error",
    figure: "search_fronts.svg",
    axis: "mean cross-track error, m (less is better)",
    show: |v| format!("{v:.3} m"),
    with_cross_track: false,
};

const AGAINST_STILL: Against = Against {
    search: NSGA2_STILL,
    value: |m| m.still_s,
    words: "time stood still",
    figure: "search_fronts_still.svg",
    axis: "time stood still, s (less is better)",
    show: |v| format!("{v:.1} s"),
    with_cross_track: true,
};

/// "What one fitness hides": each NSGA-II run's front of distance against mean cross-track error, and
/// of the runs that traded distance against the time stood still, with the GA's reported adapter of the
/// same seed — trained on the same scenarios — placed on each.
async fn tradeoffs(stores: &[(&str, Store, i64)], figures: &Path, doc: &mut String) -> Result<()> {
    writeln!(
        doc,
        "### What one fitness hides

Equation 5 weighs distance against cross-track error at fixed rates, and does not see how long an \
         adapter stands still as long as it arrives. NSGA-II searches such trade-offs itself: each run's first \
         front over all it evaluated (training scenarios' means), with the GA's reported adapter of the same \
         seed — trained on the same two scenarios — placed on it. \"Beaten by\": front members with at least \
         its distance and at most its value of the other objective.\n"
    )?;
    for against in [AGAINST_CROSS_TRACK, AGAINST_STILL] {
        front_against(stores, &against, figures, doc).await?;
    }
    Ok(())
}

/// One table and figure of [`tradeoffs`]: the fronts of distance against `against`.
async fn front_against(
    stores: &[(&str, Store, i64)],
    against: &Against,
    figures: &Path,
    doc: &mut String,
) -> Result<()> {
    let find = |label: &str| stores.iter().find(|s| s.0 == label).context("compared above");
    let ((_, nsga2, nsga2_campaign), (_, ga, ga_campaign)) = (find(against.search)?, find("ga")?);
    let ga_runs = ga.list_runs(Some(*ga_campaign)).await?;
    let point = |g: &GenomeRecord| g.mean_metrics.map(|m| (m.distance_m, (against.value)(&m)));
    let cross_track = |g: &GenomeRecord| g.mean_metrics.map_or(f64::NAN, |m| m.mean_cross_track_m);
    let show = |p: (f64, f64)| format!("{:.1} m, {}", p.0, (against.show)(p.1));
    let mut fronts = Vec::new();
    let (mut ga_points, mut nsga2_points) = (Vec::new(), Vec::new());
    let mut rows = Vec::new();
    let (mut beaten, mut beyond) = (0, 0);
    for run in nsga2.list_runs(Some(*nsga2_campaign)).await? {
        // Everything the run evaluated: its first front over all generations.
        let genomes: Vec<GenomeRecord> =
            nsga2.genomes_of_run(run.run_id).await?.into_iter().filter(|g| g.mean_metrics.is_some()).collect();
        let evaluated: Vec<(f64, f64)> = genomes.iter().filter_map(point).collect();
        let minimised: Vec<Vec<f64>> = evaluated.iter().map(|p| vec![-p.0, p.1]).collect();
        let first = pareto::first_front(&minimised);
        let (low, high) = first
            .iter()
            .map(|&i| cross_track(&genomes[i]))
            .fold((f64::INFINITY, 0.0f64), |(l, h), x| (l.min(x), h.max(x)));
        let mut front: Vec<(f64, f64)> = first.into_iter().map(|i| evaluated[i]).collect();
        front.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
        front.dedup();
        let ga_run = ga_runs.iter().find(|r| r.seed == run.seed).context("the GA ran the same seeds")?;
        let ga_genome = crate::evolve::reported_genome(ga, ga_run).await?;
        let ga_cross_track = ga_genome.as_ref().map_or(f64::NAN, cross_track);
        let ga_adapter = ga_genome.and_then(|g| point(&g));
        let nsga2_adapter = crate::evolve::reported_genome(nsga2, &run).await?.and_then(|g| point(&g));
        let (Some(ga_adapter), Some(nsga2_adapter)) = (ga_adapter, nsga2_adapter) else { continue };
        let dominated_by =
            front.iter().filter(|p| p.0 >= ga_adapter.0 && p.1 <= ga_adapter.1 && **p != ga_adapter).count();
        beaten += usize::from(dominated_by > 0);
        beyond += usize::from(front.iter().all(|p| p.1 > ga_adapter.1));
        let (far, close) = (front.last().copied().unwrap_or_default(), front.first().copied().unwrap_or_default());
        let cross_track_cell = if against.with_cross_track {
            format!(" {low:.3}–{high:.3} m ({ga_cross_track:.3} m) |")
        } else {
            String::new()
        };
        rows.push(format!(
            "| {} | {} | {} … {} | {} | {dominated_by} |{cross_track_cell}",
            run.seed,
            front.len(),
            show(close),
            show(far),
            show(ga_adapter)
        ));
        fronts.push(front);
        ga_points.push(ga_adapter);
        nsga2_points.push(nsga2_adapter);
    }
    writeln!(doc, "Distance travelled against {}:\n", against.words)?;
    if against.with_cross_track {
        writeln!(
            doc,
            "| seed | front members | least … most distance | GA's reported adapter | beaten by | front's mean \
             cross-track error (GA's adapter's) |"
        )?;
        writeln!(doc, "|---|---|---|---|---|---|")?;
    } else {
        writeln!(doc, "| seed | front members | least … most distance | GA's reported adapter | beaten by |")?;
        writeln!(doc, "|---|---|---|---|---|")?;
    }
    for row in &rows {
        writeln!(doc, "{row}")?;
    }
    writeln!(
        doc,
        "\nThe GA's adapter is beaten by its seed's NSGA-II front in {beaten} of {} runs{}.\n",
        rows.len(),
        if beyond > 0 {
            format!(", and has less {} than every member of that front in {beyond}", against.words)
        } else {
            String::new()
        }
    )?;
    if against.with_cross_track {
        writeln!(
            doc,
            "This front does not trade off the cross-track error (the last column), which Equation 5 weighs: \
             that an adapter which never stands still reaches farther is only half of the trade-off, and the \
             row's fresh-noise fitness in the table above is the other half.\n"
        )?;
    }
    let title = format!("NSGA-II fronts (red) of distance against {} and the reported adapters", against.words);
    std::fs::write(
        figures.join(against.figure),
        plot::fronts(&fronts, &ga_points, &nsga2_points, against.axis, &title)?,
    )?;
    writeln!(
        doc,
        "![NSGA-II fronts of distance against {} with the GA's adapters](figures/{})\n",
        against.words, against.figure
    )?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_wilson_interval_matches_its_formula_and_stays_inside_0_to_100() {
        // 35 of 100: p = 0.35, z = 1.96 gives 26.36 % to 44.75 % (worked by hand from the formula).
        let (low, high) = wilson_95(35, 100);
        assert!((low - 26.36).abs() < 0.01 && (high - 44.75).abs() < 0.01, "{low} {high}");
        let (low, high) = wilson_95(100, 100);
        assert!((low - 96.30).abs() < 0.01 && (high - 100.0).abs() < 1e-9, "{low} {high}");
        assert_eq!(wilson_95(0, 10).0, 0.0);
        assert_eq!(wilson_95(0, 0), (0.0, 100.0));
    }

    #[test]
    fn held_out_scenarios_are_valid_distinct_and_vary_what_the_document_says() {
        let suite = held_out(100);
        for s in &suite {
            s.validate().expect("valid");
            assert!((1.0..=2.0).contains(&s.controller.target_speed_m_s));
            assert!((2.0..=10.0).contains(&s.localization.time_constant_s));
            assert!((0.0..=0.3).contains(&s.localization.white_fraction));
            assert!((0.25..=4.0).contains(&s.localization.covariance_scale));
            assert!((0.0..=2.0).contains(&s.localization.covariance_delay_s));
        }
        let over_confident = suite.iter().filter(|s| s.localization.covariance_scale < 1.0).count();
        assert!((30..=70).contains(&over_confident), "both kinds of mis-calibration: {over_confident} over-confident");
        let hashes: std::collections::HashSet<String> = suite.iter().map(Scenario::content_hash).collect();
        assert_eq!(hashes.len(), 100);
        assert_eq!(held_out(3), suite[..3].to_vec(), "deterministic");
    }
}
