//! The one mapping between stored rows and domain records. Every column is read with `try_get`, so a
//! column that is missing or holds the wrong type (a hand-edited or foreign file) becomes an error that
//! names the table and column, never a panic.

use std::sync::LazyLock;

use evoadapt_sim::{GENE_NAMES, Genome, METRIC_NAMES, METRICS, Metrics, StopReason};
use sqlx::sqlite::SqliteRow;
use sqlx::{Decode, Row, Sqlite, Type};

use crate::campaign::RunConfig;
use crate::error::{CoordinatorError, Result};
use crate::model::{EvalKey, FrontRank, GenerationSummary, GenomeId, GenomeRecord, RunId, RunInfo, RunStatus};

/// The gene columns of `genomes`, in canonical gene order (the names are the genes' names).
pub static GENE_COLUMNS: LazyLock<String> = LazyLock::new(|| GENE_NAMES.join(", "));

/// The metric columns of `evaluations`, in [`METRIC_NAMES`] order, then `stop`.
pub static METRIC_COLUMNS: LazyLock<String> = LazyLock::new(|| format!("{}, stop", METRIC_NAMES.join(", ")));

/// Reads one column, naming it when it is missing or does not decode.
pub fn column<'r, T: Decode<'r, Sqlite> + Type<Sqlite>>(row: &'r SqliteRow, table: &str, name: &str) -> Result<T> {
    row.try_get(name).map_err(|e| CoordinatorError::Corrupt(format!("{table}.{name}: {}", short(&e))))
}

/// The useful part of a sqlx decoding error (its chain repeats the column name).
fn short(error: &sqlx::Error) -> String {
    match error {
        sqlx::Error::ColumnDecode { source, .. } => source.to_string(),
        sqlx::Error::ColumnNotFound(name) => format!("no column {name:?} (is this evoadapt's schema?)"),
        other => other.to_string(),
    }
}

fn stop_of(row: &SqliteRow, table: &str) -> Result<StopReason> {
    let name: String = column(row, table, "stop")?;
    StopReason::from_name(&name)
        .ok_or_else(|| CoordinatorError::Corrupt(format!("{table}.stop: unknown stop reason {name:?}")))
}

/// Genes from the gene columns.
pub fn genes_of(row: &SqliteRow) -> Result<Genome> {
    let mut genes = [0.0; 9];
    for (gene, name) in genes.iter_mut().zip(GENE_NAMES) {
        *gene = column(row, "genomes", name)?;
    }
    Ok(Genome::from_array(genes))
}

/// Metrics from the metric columns (named as in [`METRIC_NAMES`], but `fitness` read from
/// `fitness_column` where a query renames it) and `stop`.
fn metrics_of(row: &SqliteRow, table: &str, fitness_column: &str) -> Result<Metrics> {
    let mut numbers = [0.0; METRICS];
    for (value, name) in numbers.iter_mut().zip(METRIC_NAMES) {
        let stored: Option<f64> = column(row, table, if name == "fitness" { fitness_column } else { name })?;
        // SQLite stores a NaN as NULL, and NULL is what `still_s` holds for simulators that did not measure
        // it (migration 0010); every other metric column is NOT NULL.
        *value = stored.unwrap_or(f64::NAN);
    }
    Ok(Metrics::from_numbers(numbers, stop_of(row, table)?))
}

/// One stored evaluation.
#[derive(Debug, Clone, PartialEq)]
pub struct EvaluationRow {
    /// Genome id.
    pub genome_id: GenomeId,
    /// Scenario index k.
    pub scenario_index: u32,
    /// Scenario content hash.
    pub scenario_hash: String,
    /// The metrics.
    pub metrics: Metrics,
    /// Worker that produced it, or [`crate::model::REUSED`].
    pub worker_id: String,
    /// How many times the evaluation had been leased.
    pub attempt: u32,
}

impl EvaluationRow {
    /// The evaluation it stores.
    pub fn key(&self) -> EvalKey {
        EvalKey { genome: self.genome_id, scenario: self.scenario_index }
    }
}

/// A row of `evaluations`.
pub fn evaluation_of(row: &SqliteRow) -> Result<EvaluationRow> {
    Ok(EvaluationRow {
        genome_id: column(row, "evaluations", "genome_id")?,
        scenario_index: column(row, "evaluations", "scenario_index")?,
        scenario_hash: column(row, "evaluations", "scenario_hash")?,
        metrics: metrics_of(row, "evaluations", "fitness")?,
        worker_id: column(row, "evaluations", "worker_id")?,
        attempt: column(row, "evaluations", "attempt")?,
    })
}

/// One evaluation of a validation candidate on one of its run's validation scenarios.
#[derive(Debug, Clone, PartialEq)]
pub struct ValidationRow {
    /// The candidate.
    pub genome_id: GenomeId,
    /// j of validation scenario j.
    pub scenario_index: u32,
    /// Scenario content hash.
    pub scenario_hash: String,
    /// The metrics.
    pub metrics: Metrics,
}

/// A stored validation evaluation.
pub fn validation_of(row: &SqliteRow) -> Result<ValidationRow> {
    Ok(ValidationRow {
        genome_id: column(row, "validations", "genome_id")?,
        scenario_index: column(row, "validations", "scenario_index")?,
        scenario_hash: column(row, "validations", "scenario_hash")?,
        metrics: metrics_of(row, "validations", "fitness")?,
    })
}

/// A run's stored configuration.
pub fn config_of(row: &SqliteRow, run_id: RunId) -> Result<RunConfig> {
    let json: String = column(row, "runs", "config_json")?;
    serde_json::from_str(&json)
        .map_err(|e| CoordinatorError::Corrupt(format!("run {run_id} has an unreadable configuration: {e}")))
}

/// A run's stored status.
pub fn status_of(row: &SqliteRow) -> Result<RunStatus> {
    let name: String = column(row, "runs", "status")?;
    RunStatus::parse(&name).ok_or_else(|| CoordinatorError::Corrupt(format!("runs.status: unknown status {name:?}")))
}

/// A row of [`crate::store::read`]'s run query.
pub fn run_of(row: &SqliteRow) -> Result<RunInfo> {
    let run_id: RunId = column(row, "runs", "id")?;
    let config = config_of(row, run_id)?;
    Ok(RunInfo {
        run_id,
        campaign_id: column(row, "runs", "campaign_id")?,
        seed: column::<i64>(row, "runs", "seed")? as u64,
        path_index: column(row, "runs", "path_index")?,
        variant_index: column(row, "runs", "variant_index")?,
        status: status_of(row)?,
        generations_done: column(row, "runs", "generations_done")?,
        generations: config.ga.generations,
        best_fitness: column(row, "generations", "best_fitness")?,
        best_genome_id: column(row, "generations", "best_genome_id")?,
        validated_genome_id: column(row, "runs", "validated_genome_id")?,
        validation_fitness: column(row, "runs", "validation_fitness")?,
        sim_version: column(row, "runs", "sim_version")?,
        config_json: column(row, "runs", "config_json")?,
        failure: column(row, "runs", "failure")?,
    })
}

/// A row of `generations`.
pub fn generation_of(row: &SqliteRow) -> Result<GenerationSummary> {
    Ok(GenerationSummary {
        generation: column(row, "generations", "generation")?,
        best_fitness: column(row, "generations", "best_fitness")?,
        mean_fitness: column(row, "generations", "mean_fitness")?,
        min_fitness: column(row, "generations", "min_fitness")?,
        std_fitness: column(row, "generations", "std_fitness")?,
        best_genome_id: column(row, "generations", "best_genome_id")?,
    })
}

/// A row of [`crate::store::read`]'s genome query (a genome with the means of its evaluations).
pub fn genome_of(row: &SqliteRow) -> Result<GenomeRecord> {
    let parents: [Option<GenomeId>; 2] = [column(row, "genomes", "parent1")?, column(row, "genomes", "parent2")?];
    let evaluations: u32 = column(row, "evaluations", "evaluations")?;
    let mean_metrics = if evaluations > 0 { Some(metrics_of(row, "evaluations", "eval_fitness")?) } else { None };
    Ok(GenomeRecord {
        genome_id: column(row, "genomes", "id")?,
        run_id: column(row, "genomes", "run_id")?,
        generation: column(row, "genomes", "generation")?,
        genes: genes_of(row)?,
        operator: column(row, "genomes", "operator")?,
        parent_ids: parents.into_iter().flatten().collect(),
        fitness: column(row, "genomes", "fitness")?,
        mean_metrics,
        evaluations,
        rank: column::<Option<u32>>(row, "fronts", "front")?
            .map(|front| -> Result<FrontRank> { Ok(FrontRank { front, crowding: column(row, "fronts", "crowding")? }) })
            .transpose()?,
    })
}
