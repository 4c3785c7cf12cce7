//! Domain records the store returns and the services and command line show.

use evoadapt_sim::{Genome, Metrics, StopReason};
use serde::{Deserialize, Serialize};

/// Largest population and generation count: genome ids pack (run, generation, index) into 64 bits.
pub const MAX_INDEX: u32 = (1 << 20) - 1;

/// The `worker_id` of an evaluation copied from an identical genome of the previous generation.
pub const REUSED: &str = "reused";

/// The `worker_id` of an evaluation the coordinator computed itself, replacing a worker's result that
/// its verification contradicted.
pub const VERIFIER: &str = "coordinator";

/// A run's id: the database's row id, positive (the default, 0, names no run).
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize, sqlx::Type)]
#[serde(transparent)]
#[sqlx(transparent)]
pub struct RunId(pub i64);

impl std::fmt::Display for RunId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        self.0.fmt(f)
    }
}

/// A genome's id: (run, generation, index in the population) packed into 64 bits, so two executions of
/// the same campaign give the same ids whatever the order in which runs progressed, and ids sort by run,
/// then generation, then index.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize, sqlx::Type)]
#[serde(transparent)]
#[sqlx(transparent)]
pub struct GenomeId(pub i64);

impl GenomeId {
    /// The id of the `index`-th genome of `generation` in `run`.
    pub fn new(run: RunId, generation: u32, index: u32) -> GenomeId {
        GenomeId((run.0 << 40) | (i64::from(generation & MAX_INDEX) << 20) | i64::from(index & MAX_INDEX))
    }

    /// The run it belongs to.
    pub fn run(self) -> RunId {
        RunId(self.0 >> 40)
    }

    /// Its generation.
    pub fn generation(self) -> u32 {
        ((self.0 >> 20) & i64::from(MAX_INDEX)) as u32
    }

    /// Its index in its generation's population.
    pub fn index(self) -> u32 {
        (self.0 & i64::from(MAX_INDEX)) as u32
    }
}

impl std::fmt::Display for GenomeId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        self.0.fmt(f)
    }
}

/// One evaluation: a genome on one of its run's scenarios (index k of the generation's K scenarios).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct EvalKey {
    /// The genome.
    pub genome: GenomeId,
    /// The scenario index k.
    pub scenario: u32,
}

/// The hasher of the coordinator's per-evaluation maps. Each result passes through several of them
/// (known results, producers, attempts, the queue), so the standard SipHash was 4 % of the coordinator's
/// CPU under a thousand workers; foldhash is several times cheaper on small keys and still seeded at
/// random per process. The keys are ids the coordinator assigns, and no output depends on a map's order.
pub type KeyHasher = foldhash::fast::RandomState;
/// A map keyed by evaluation.
pub type KeyMap<V> = std::collections::HashMap<EvalKey, V, KeyHasher>;
/// A set of evaluations.
pub type KeySet = std::collections::HashSet<EvalKey, KeyHasher>;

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
    /// An evaluation failed on as many workers as its campaign allows; final (the reason is stored).
    Failed,
}

impl RunStatus {
    /// The name stored in the database.
    pub fn name(self) -> &'static str {
        match self {
            RunStatus::Running => "running",
            RunStatus::Paused => "paused",
            RunStatus::Cancelled => "cancelled",
            RunStatus::Finished => "finished",
            RunStatus::Failed => "failed",
        }
    }

    /// Parses a stored name.
    pub fn parse(name: &str) -> Option<RunStatus> {
        [RunStatus::Running, RunStatus::Paused, RunStatus::Cancelled, RunStatus::Finished, RunStatus::Failed]
            .into_iter()
            .find(|s| s.name() == name)
    }

    /// Whether the run can make no more progress.
    pub fn is_final(self) -> bool {
        matches!(self, RunStatus::Cancelled | RunStatus::Finished | RunStatus::Failed)
    }
}

/// A run as listed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunInfo {
    /// Run id.
    pub run_id: RunId,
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
    pub best_genome_id: Option<GenomeId>,
    /// The adapter the run reports, chosen on validation scenarios when its last generation completed
    /// (see [`crate::campaign::ValidationPolicy`]); `None` before, or without validation.
    pub validated_genome_id: Option<GenomeId>,
    /// Its validation fitness.
    pub validation_fitness: Option<f64>,
    /// Simulator version the run started with.
    pub sim_version: String,
    /// Full configuration as JSON.
    pub config_json: String,
    /// Why a failed run failed.
    pub failure: Option<String>,
}

impl RunInfo {
    /// Why this release cannot continue the run: it is unfinished and was started by another simulator.
    pub fn cannot_continue(&self) -> Option<String> {
        (!self.status.is_final() && self.sim_version != evoadapt_sim::SIM_VERSION)
            .then(|| cannot_continue(self.run_id, &self.sim_version))
    }
}

/// Why an unfinished run started by simulator `sim_version` stays paused under this release.
pub fn cannot_continue(run: RunId, sim_version: &str) -> String {
    format!(
        "run {run} needs {sim_version} and this release has {}: a run is scored by one simulator from start to end, \
         so it stays paused here; finish it with the release that started it (on the copy `FILE.pre-schema-N.db` \
         kept when this release upgraded the file), or end it with `evoadapt cancel {run} --db FILE`",
        evoadapt_sim::SIM_VERSION
    )
}

/// Why a worker was quarantined: its result for `key` differed from the coordinator's own evaluation.
pub fn quarantine_reason(key: EvalKey) -> String {
    format!("its result for genome {} scenario {} differed from the coordinator's evaluation", key.genome, key.scenario)
}

/// A worker as the coordinator knows it: from its memory (live figures) or from the database alone.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct WorkerStatus {
    /// Its id (assigned at registration).
    pub id: String,
    /// The name it registered with (by default its host name).
    pub name: String,
    /// Evaluation threads it declared.
    pub threads: u32,
    /// Its client certificate's subject, under mutual TLS.
    pub certificate_subject: Option<String>,
    /// Seconds since its last call; `None` if it has not called this coordinator process (or the answer
    /// comes from a database file, which keeps no such times).
    pub last_seen_s: Option<f64>,
    /// Seconds since it registered with this coordinator process (or since the process started, for
    /// workers registered before); `None` from a database file.
    pub registered_s: Option<f64>,
    /// Its open leases.
    pub leases: u32,
    /// Results of it accepted: in this coordinator process, or (from a database file, when counted)
    /// stored in all.
    pub accepted: Option<u64>,
    /// Why it may not work any more, if quarantined.
    pub quarantined: Option<String>,
}

/// A campaign's runs and how far it has come.
#[derive(Debug, Clone, PartialEq)]
pub struct CampaignProgress {
    /// Its runs, without their configurations.
    pub runs: Vec<RunInfo>,
    /// Evaluations stored so far (simulated or reused), over all generations.
    pub evaluations_done: u64,
    /// Evaluations it has when every run finishes (population × scenarios per genome × generations); for a
    /// racing run an estimate ([`crate::Store::campaign_progress`]).
    pub evaluations_total: u64,
}

impl CampaignProgress {
    /// Every run has ended (finished, cancelled or failed).
    pub fn finished(&self) -> bool {
        self.runs.iter().all(|r| r.status.is_final())
    }

    /// Generations completed, summed over the runs.
    pub fn generations_done(&self) -> u64 {
        self.runs.iter().map(|r| u64::from(r.generations_done)).sum()
    }

    /// Generations the runs are heading for, summed.
    pub fn generations_total(&self) -> u64 {
        self.runs.iter().map(|r| u64::from(r.generations)).sum()
    }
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
    pub best_genome_id: GenomeId,
}

impl GenerationSummary {
    /// Summarises a generation's fitnesses (in population order, with their genome ids).
    pub fn of(generation: u32, fitness: &[(GenomeId, f64)]) -> GenerationSummary {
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
    pub genome_id: GenomeId,
    /// Run id.
    pub run_id: RunId,
    /// Generation.
    pub generation: u32,
    /// The genes (as an array in canonical order in JSON, as stored).
    #[serde(with = "genes_as_array")]
    pub genes: Genome,
    /// Operator name.
    pub operator: String,
    /// Parent ids.
    pub parent_ids: Vec<GenomeId>,
    /// Mean fitness over the run's scenarios.
    pub fitness: Option<f64>,
    /// Mean of each metric over the scenarios (stop reason of the first scenario).
    pub mean_metrics: Option<Metrics>,
    /// Scenarios it has been evaluated on: K, or K + `racing.scenarios` when it was raced.
    #[serde(default)]
    pub evaluations: u32,
    /// Where it stands in its generation, for a multi-objective run once the generation is complete.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rank: Option<FrontRank>,
}

/// A genome's place among its generation's trade-offs ([`crate::strategy::nsga2`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FrontRank {
    /// Its non-dominated front, 0 the first.
    pub front: u32,
    /// Its crowding distance in that front; `None` at either end of an objective (infinite).
    pub crowding: Option<f64>,
}

impl FrontRank {
    /// From a front and a crowding distance that may be infinite.
    pub fn new(front: u32, crowding: f64) -> FrontRank {
        FrontRank { front, crowding: crowding.is_finite().then_some(crowding) }
    }
}

/// Genes serialized as the array of [`evoadapt_sim::GENE_NAMES`] order, the format `--json` has always
/// printed.
mod genes_as_array {
    use evoadapt_sim::Genome;
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    pub fn serialize<S: Serializer>(genome: &Genome, serializer: S) -> Result<S::Ok, S::Error> {
        genome.to_array().serialize(serializer)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(deserializer: D) -> Result<Genome, D::Error> {
        <[f64; 9]>::deserialize(deserializer).map(Genome::from_array)
    }
}

/// Parses a stored stop-reason name.
pub fn parse_stop(name: &str) -> Option<StopReason> {
    [StopReason::Horizon, StopReason::PathEnd, StopReason::Aborted].into_iter().find(|s| s.name() == name)
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

    use super::*;

    #[test]
    fn genome_ids_pack_and_order() {
        let id = |run, generation, index| GenomeId::new(RunId(run), generation, index);
        assert!(id(1, 0, 0) < id(1, 0, 1));
        assert!(id(1, 0, MAX_INDEX) < id(1, 1, 0));
        assert!(id(1, MAX_INDEX, MAX_INDEX) < id(2, 0, 0));
        assert_eq!(id(1, 0, 0).0, 1 << 40, "the packing is part of the stored data and must not change");
    }

    proptest! {
        #[test]
        fn genome_id_accessors_invert_new(run in 1i64..(1 << 22), generation in 0..=MAX_INDEX, index in 0..=MAX_INDEX) {
            let id = GenomeId::new(RunId(run), generation, index);
            prop_assert_eq!((id.run(), id.generation(), id.index()), (RunId(run), generation, index));
        }
    }

    #[test]
    fn summary_statistics() {
        let s = GenerationSummary::of(
            3,
            &[(GenomeId(10), 1.0), (GenomeId(11), 3.0), (GenomeId(12), 3.0), (GenomeId(13), 1.0)],
        );
        assert_eq!(
            (s.best_fitness, s.mean_fitness, s.min_fitness, s.std_fitness, s.best_genome_id),
            (3.0, 2.0, 1.0, 1.0, GenomeId(11))
        );
    }
}
