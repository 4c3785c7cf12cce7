//! Progress display: indicatif bars on a terminal, plain lines otherwise (logs, pipes, tests).

use std::collections::BTreeMap;
use std::io::IsTerminal;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use evoadapt_coordinator::model::{RunId, RunInfo};
use indicatif::{MultiProgress, ProgressBar, ProgressStyle};

/// Progress of one campaign: an overall bar and one bar per run, each with its best fitness so far.
pub struct CampaignProgress {
    campaign_id: u64,
    bars: Option<(MultiProgress, ProgressBar, BTreeMap<RunId, ProgressBar>)>,
    last_line: String,
}

impl CampaignProgress {
    /// Bars when standard error is a terminal, lines otherwise.
    pub fn new(campaign_id: u64) -> Self {
        let bars = std::io::stderr().is_terminal().then(|| {
            let multi = MultiProgress::new();
            let overall = multi.add(ProgressBar::new(0));
            overall.set_style(
                ProgressStyle::with_template(
                    "{prefix:>12} [{bar:40.cyan/blue}] {pos}/{len} generations {msg} ({elapsed})",
                )
                .unwrap_or_else(|_| ProgressStyle::default_bar())
                .progress_chars("=> "),
            );
            overall.set_prefix(format!("campaign {campaign_id}"));
            (multi, overall, BTreeMap::new())
        });
        Self { campaign_id, bars, last_line: String::new() }
    }

    /// Shows the runs' latest state and the evaluations done in their current generations.
    pub fn update(&mut self, runs: &[RunInfo], evaluations: u64) {
        let done: u32 = runs.iter().map(|r| r.generations_done).sum();
        let total: u32 = runs.iter().map(|r| r.generations).sum();
        let best = runs.iter().filter_map(|r| r.best_fitness).fold(f64::NAN, f64::max);
        match &mut self.bars {
            Some((multi, overall, per_run)) => {
                overall.set_length(u64::from(total));
                overall.set_position(u64::from(done));
                overall.set_message(format!("best {best:.3}, {evaluations} evaluations in flight"));
                for run in runs {
                    let bar = per_run.entry(run.run_id).or_insert_with(|| {
                        let bar = multi.add(ProgressBar::new(u64::from(run.generations)));
                        bar.set_style(
                            ProgressStyle::with_template("{prefix:>12} [{bar:40}] {pos}/{len} {msg}")
                                .unwrap_or_else(|_| ProgressStyle::default_bar())
                                .progress_chars("=> "),
                        );
                        bar.set_prefix(format!("run {} s{}", run.run_id, run.seed));
                        bar
                    });
                    bar.set_position(u64::from(run.generations_done));
                    let best = run.best_fitness.map(|f| format!("best {f:.3}")).unwrap_or_default();
                    bar.set_message(format!("{} {best}", run.status.name()));
                }
            }
            None => {
                let line = format!("campaign {}: {done}/{total} generations, best fitness {best:.3}", self.campaign_id);
                if line != self.last_line {
                    eprintln!("{line}");
                    self.last_line = line;
                }
            }
        }
    }

    /// Leaves the bars on screen in their final state.
    pub fn finish(&self) {
        if let Some((_, overall, per_run)) = &self.bars {
            for bar in per_run.values() {
                bar.finish();
            }
            overall.finish();
        }
    }
}

/// On a terminal, a spinner showing a worker's evaluations and their rate, until the returned handle is
/// dropped or aborted.
pub fn worker_throughput(counters: Arc<evoadapt_worker::Counters>) -> Option<tokio::task::JoinHandle<()>> {
    if !std::io::stderr().is_terminal() {
        return None;
    }
    let spinner = ProgressBar::new_spinner();
    spinner.set_style(
        ProgressStyle::with_template("{spinner} {msg}").unwrap_or_else(|_| ProgressStyle::default_spinner()),
    );
    Some(tokio::spawn(async move {
        let started = Instant::now();
        let mut last = (Instant::now(), 0usize);
        let mut tick = tokio::time::interval(Duration::from_millis(500));
        loop {
            tick.tick().await;
            let now = Instant::now();
            let done = counters.evaluated.load(Ordering::Relaxed);
            let rate = (done - last.1) as f64 / now.duration_since(last.0).as_secs_f64().max(1e-3);
            last = (now, done);
            spinner.set_message(format!(
                "{done} evaluations, {rate:.0}/s now, {:.0}/s overall",
                done as f64 / started.elapsed().as_secs_f64().max(1e-3)
            ));
            spinner.tick();
        }
    }))
}
