//! Domain records the store returns and the services and command line show.

use evoadapt_sim::{Metrics, StopReason};
use serde::{Deserialize, Serialize};

/// Largest population and generation count: genome ids pack (run, generation, index) into 64 bits.
pub const MAX_INDEX: u32 = (1 << 20) - 1;

/// The id of the `idx`-th genome of `generation` in run `run_id`: deterministic, so two executions of the
/// same campaign give the same ids, whatever the order in which runs progressed.
pub fn genome_id(run_id: i64, generation: u32, idx: u32) -> i64 {
    (run_id << 40) | (i64::from(generation) << 20) | i64::from(idx)
}

/// Status of a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RunStatus {
    /// Evaluations are being leased.
    Running,
    /// Paused by a user; resumable.
    Paused,
    /// Cancelled by a user; final.
    Cancelled,
    /// Every generation is done; final.
    Finished,
}

impl RunStatus {
    /// The name stored in the database.
    pub fn name(self) -> &'static str {
        match self {
            RunStatus::Running => "running",
            RunStatus::Paused => "paused",
            RunStatus::Cancelled => "cancelled",
            RunStatus::Finished => "finished",
        }
    }

    /// Parses a stored name.
    pub fn parse(name: &str) -> Option<RunStatus> {
        [RunStatus::Running, RunStatus::Paused, RunStatus::Cancelled, RunStatus::Finished]
            .into_iter()
            .find(|s| s.name() == name)
    }

    /// Whether the run can make no more progress.
    pub fn is_final(self) -> bool {
        matches!(self, RunStatus::Cancelled | RunStatus::Finished)
    }
}

/// A run as listed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunInfo {
    /// Run id.
    pub run_id: i64,
    /// Campaign id.
    pub campaign_id: i64,
    /// Run seed.
    pub seed: u64,
    /// Path index within the campaign.
    pub path_index: u32,
    /// Variant index within the campaign.
    pub variant_index: u32,
    /// Status.
    pub status: RunStatus,
    /// Generations completed.
    pub generations_done: u32,
    /// Generations configured.
    pub generations: u32,
    /// Best fitness of any completed generation.
    pub best_fitness: Option<f64>,
    /// The genome that had it.
    pub best_genome_id: Option<i64>,
    /// Simulator version the run started with.
    pub sim_version: String,
    /// Full configuration as JSON.
    pub config_json: String,
}

/// Summary of one completed generation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GenerationSummary {
    /// Generation index.
    pub generation: u32,
    /// Best fitness.
    pub best_fitness: f64,
    /// Mean fitness.
    pub mean_fitness: f64,
    /// Worst fitness.
    pub min_fitness: f64,
    /// Population standard deviation of fitness.
    pub std_fitness: f64,
    /// Id of the best genome.
    pub best_genome_id: i64,
}

impl GenerationSummary {
    /// Summarises a generation's fitnesses (in population order, with their genome ids).
    pub fn of(generation: u32, fitness: &[(i64, f64)]) -> GenerationSummary {
        let n = fitness.len() as f64;
        let mean = fitness.iter().map(|f| f.1).sum::<f64>() / n;
        let variance = fitness.iter().map(|f| (f.1 - mean) * (f.1 - mean)).sum::<f64>() / n;
        // The first of equal bests wins, so the choice does not depend on anything but the population.
        let best = fitness.iter().fold(fitness[0], |best, f| if f.1 > best.1 { *f } else { best });
        GenerationSummary {
            generation,
            best_fitness: best.1,
            mean_fitness: mean,
            min_fitness: fitness.iter().map(|f| f.1).fold(f64::INFINITY, f64::min),
            std_fitness: variance.sqrt(),
            best_genome_id: best.0,
        }
    }
}

/// A genome with its lineage links and, once evaluated, its mean metrics.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GenomeRecord {
    /// Genome id.
    pub genome_id: i64,
    /// Run id.
    pub run_id: i64,
    /// Generation.
    pub generation: u32,
    /// Genes in canonical order.
    pub genes: [f64; 9],
    /// Operator name.
    pub operator: String,
    /// Parent ids.
    pub parent_ids: Vec<i64>,
    /// Mean fitness over the run's scenarios.
    pub fitness: Option<f64>,
    /// Mean of each metric over the scenarios (stop reason of the first scenario).
    pub mean_metrics: Option<Metrics>,
}

/// Parses a stored stop-reason name.
pub fn parse_stop(name: &str) -> Option<StopReason> {
    [StopReason::Horizon, StopReason::PathEnd, StopReason::Aborted].into_iter().find(|s| s.name() == name)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn genome_ids_pack_and_order() {
        assert!(genome_id(1, 0, 0) < genome_id(1, 0, 1));
        assert!(genome_id(1, 0, MAX_INDEX) < genome_id(1, 1, 0));
        assert!(genome_id(1, MAX_INDEX, MAX_INDEX) < genome_id(2, 0, 0));
    }

    #[test]
    fn summary_statistics() {
        let s = GenerationSummary::of(3, &[(10, 1.0), (11, 3.0), (12, 3.0), (13, 1.0)]);
        assert_eq!(
            (s.best_fitness, s.mean_fitness, s.min_fitness, s.std_fitness, s.best_genome_id),
            (3.0, 2.0, 1.0, 1.0, 11)
        );
    }
}
