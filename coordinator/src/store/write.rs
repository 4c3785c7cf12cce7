//! Every write the database receives: [`WriteOp`]s applied in order inside one transaction, on the one
//! read-write connection ([`WriteConnection`]) that the writer task owns.

use std::path::Path;
use std::sync::LazyLock;

use evoadapt_sim::{Genome, Metrics};
use sqlx::sqlite::{SqliteArguments, SqliteConnection};
use sqlx::{Connection, QueryBuilder, Sqlite};

use crate::error::{CoordinatorError, Result};
use crate::model::{EvalKey, FrontRank, GenerationSummary, GenomeId, RunId, RunStatus};
use crate::store::rows::{EvaluationRow, GENE_COLUMNS, METRIC_COLUMNS, ValidationRow};

/// Rows per multi-row statement: well under SQLite's limit of 32766 bound parameters at 16 columns.
const ROWS_PER_STATEMENT: usize = 1000;

/// A genome to insert.
#[derive(Debug, Clone, PartialEq)]
pub struct NewGenome {
    /// Its deterministic id, which also gives its generation and index.
    pub id: GenomeId,
    /// Its genes.
    pub genome: Genome,
    /// Operator name.
    pub operator: &'static str,
    /// Up to two parent ids.
    pub parents: Vec<GenomeId>,
}

/// A generation's genomes and the scenarios they are evaluated on.
#[derive(Debug, Clone, PartialEq)]
pub struct GenerationRows {
    /// Run id.
    pub run_id: RunId,
    /// Generation.
    pub generation: u32,
    /// Genomes in population order.
    pub genomes: Vec<NewGenome>,
    /// (hash, canonical JSON) of each scenario.
    pub scenarios: Vec<(String, String)>,
    /// The search strategy's state that sampled the generation (JSON), if it carries any.
    pub strategy_state: Option<String>,
}

/// A run of a new campaign, with its generation 0.
#[derive(Debug, Clone)]
pub struct NewRun {
    /// Run seed.
    pub seed: u64,
    /// Path index within the campaign.
    pub path_index: u32,
    /// Variant index within the campaign.
    pub variant_index: u32,
    /// The run's configuration as JSON.
    pub config_json: String,
    /// Simulator version.
    pub sim_version: String,
}

impl WriteOp {
    /// Evaluation results it stores: what the writer's backlog is counted in.
    pub fn evaluation_rows(&self) -> usize {
        match self {
            WriteOp::InsertEvaluations(rows) => rows.len(),
            _ => 0,
        }
    }
}

/// One write, applied inside a transaction with the others of its batch.
#[derive(Debug, Clone)]
pub enum WriteOp {
    /// A new generation's genomes and scenarios.
    InsertGeneration(GenerationRows),
    /// Evaluation results.
    InsertEvaluations(Vec<EvaluationRow>),
    /// A generation is fully evaluated: genome fitnesses, summary, and the run's progress.
    CompleteGeneration {
        /// Run id.
        run_id: RunId,
        /// Mean fitness of each genome.
        fitness: Vec<(GenomeId, f64)>,
        /// Each genome's front and crowding distance, for a multi-objective run (else empty).
        fronts: Vec<(GenomeId, FrontRank)>,
        /// The summary row.
        summary: GenerationSummary,
        /// Evaluations the generation must have; the transaction fails if fewer are stored.
        expected_evaluations: i64,
        /// Whether this was the last generation.
        finished: bool,
    },
    /// A finished run's validation: its scenarios, every candidate's evaluations on them, and the genome
    /// the run reports. Queued with the run's last [`WriteOp::CompleteGeneration`], in one transaction.
    RecordValidation {
        /// Run id.
        run_id: RunId,
        /// (hash, canonical JSON) of each validation scenario.
        scenarios: Vec<(String, String)>,
        /// The evaluations.
        rows: Vec<ValidationRow>,
        /// The chosen genome.
        chosen: GenomeId,
        /// Its validation fitness.
        fitness: f64,
    },
    /// A status change by a user.
    SetStatus {
        /// Run id.
        run_id: RunId,
        /// New status.
        status: RunStatus,
    },
    /// A worker registered.
    RegisterWorker {
        /// Worker id.
        id: String,
        /// Its name.
        name: String,
        /// Its evaluation threads.
        threads: u32,
        /// Its protocol version.
        protocol_version: String,
        /// Its simulator version.
        sim_version: String,
        /// Its client certificate's subject, under mutual TLS.
        certificate_subject: Option<String>,
    },
    /// Workers idle for long: their rows are removed (their evaluations keep their ids).
    ForgetWorkers(Vec<String>),
    /// A stored result the coordinator's own evaluation contradicted, replaced by that evaluation.
    CorrectEvaluation {
        /// Genome id.
        genome_id: GenomeId,
        /// Scenario index.
        scenario_index: u32,
        /// The coordinator's metrics.
        metrics: Metrics,
        /// Who the row is now attributed to ([`crate::model::VERIFIER`]).
        worker_id: String,
    },
    /// Results confirmed by a second evaluation: another worker's, or (`by_coordinator`) the
    /// coordinator's own, which counts for more (`evaluations.confirmed` 1 or 2).
    ConfirmEvaluations {
        /// The results.
        keys: Vec<(GenomeId, u32)>,
        /// Whether the coordinator's own evaluation confirmed them.
        by_coordinator: bool,
    },
    /// Confirmations by a worker since quarantined, which count for nothing (`confirmed` 1 back to 0).
    RevokeConfirmations(Vec<(GenomeId, u32)>),
    /// Results of a quarantined worker that nobody confirmed, removed so that they are evaluated again.
    DiscardEvaluations(Vec<(GenomeId, u32)>),
    /// A worker caught returning a result that the coordinator's own evaluation contradicts.
    Quarantine {
        /// The worker.
        worker_id: String,
        /// The evaluation.
        genome_id: GenomeId,
        /// Its scenario index.
        scenario_index: u32,
        /// What the worker claimed (JSON).
        claimed_json: String,
        /// What the coordinator computed (JSON).
        actual_json: String,
        /// The worker's client certificate subject, under mutual TLS: it may not register again.
        certificate_subject: Option<String>,
    },
    /// An evaluation failed on a worker.
    RecordTaskFailure {
        /// The evaluation.
        key: EvalKey,
        /// The worker that reported it.
        worker_id: String,
        /// Why, as the worker said.
        reason: String,
    },
    /// A run failed: final, with the reason.
    FailRun {
        /// Run id.
        run_id: RunId,
        /// Why.
        reason: String,
    },
    /// A duplicate result differed from the stored one.
    RecordMismatch {
        /// Genome id.
        genome_id: GenomeId,
        /// Scenario index.
        scenario_index: u32,
        /// Worker that sent it.
        worker_id: String,
        /// What differed.
        message: String,
    },
}

/// The database's one read-write connection. Only [`crate::store::writer`] holds one, and
/// `Store::open` (crate-private) is the only way to get it, so a single writer is a fact of the types,
/// not a convention.
#[derive(Debug)]
pub struct WriteConnection {
    pub(crate) conn: SqliteConnection,
    pub(crate) path: String,
    /// Held for as long as the connection lives: no other process may write the file meanwhile.
    pub(crate) _lock: crate::store::WriterLock,
}

impl WriteConnection {
    /// Closes the connection cleanly (SQLite checkpoints the WAL into the file) and releases the lock.
    pub(crate) async fn close(self) -> Result<()> {
        self.conn.close().await?;
        Ok(())
    }

    /// Applies `ops` in one transaction, in order. Nothing is written unless all succeed.
    pub async fn write(&mut self, ops: &[WriteOp]) -> Result<()> {
        let mut tx = self.conn.begin().await?;
        // A batch holds one evaluation insert per submission; under many workers that is hundreds of
        // inserts of a few rows each. Adjacent ones go in together, as few statements as their rows need
        // (nothing between them reads the table, so the order within the run does not matter).
        let adjacent_inserts =
            |a: &WriteOp, b: &WriteOp| matches!((a, b), (WriteOp::InsertEvaluations(_), WriteOp::InsertEvaluations(_)));
        for group in ops.chunk_by(adjacent_inserts) {
            if let [WriteOp::InsertEvaluations(_), ..] = group {
                let rows: Vec<&EvaluationRow> = group
                    .iter()
                    .flat_map(|op| match op {
                        WriteOp::InsertEvaluations(rows) => rows.as_slice(),
                        _ => &[],
                    })
                    .collect();
                insert_evaluations(&mut tx, &rows).await?;
            } else {
                for op in group {
                    apply(&mut tx, op).await?;
                }
            }
        }
        tx.commit().await?;
        Ok(())
    }

    /// Stores a campaign, its runs, and each run's generation 0 (from `generation_zero`, given the run's
    /// id and its position in `runs`), atomically. Returns the campaign id and each run's generation 0.
    pub async fn create_campaign(
        &mut self,
        name: &str,
        spec_json: &str,
        spot_check_secret: &str,
        runs: &[NewRun],
        generation_zero: &(dyn Fn(RunId, usize) -> GenerationRows + Send + Sync),
    ) -> Result<(i64, Vec<GenerationRows>)> {
        let mut tx = self.conn.begin().await?;
        let campaign_id: i64 = sqlx::query_scalar(
            "INSERT INTO campaigns (name, spec_json, spot_check_secret) VALUES (?, ?, ?) RETURNING id",
        )
        .bind(name)
        .bind(spec_json)
        .bind(spot_check_secret)
        .fetch_one(&mut *tx)
        .await?;
        let mut generations = Vec::with_capacity(runs.len());
        for (i, run) in runs.iter().enumerate() {
            let run_id: RunId = sqlx::query_scalar(
                "INSERT INTO runs (campaign_id, seed, path_index, variant_index, config_json, sim_version, status)
                 VALUES (?, ?, ?, ?, ?, ?, 'running') RETURNING id",
            )
            .bind(campaign_id)
            .bind(run.seed as i64)
            .bind(run.path_index)
            .bind(run.variant_index)
            .bind(&run.config_json)
            .bind(&run.sim_version)
            .fetch_one(&mut *tx)
            .await?;
            let rows = generation_zero(run_id, i);
            insert_generation(&mut tx, &rows).await?;
            generations.push(rows);
        }
        tx.commit().await?;
        Ok((campaign_id, generations))
    }

    /// Checkpoints the WAL into the database file and truncates it; waits (up to the busy timeout) for
    /// readers whose snapshots still need the WAL. For a clean stop.
    pub async fn checkpoint(&mut self) -> Result<()> {
        sqlx::query("PRAGMA wal_checkpoint(TRUNCATE)").execute(&mut self.conn).await?;
        Ok(())
    }

    /// Copies what it can of the WAL into the database file without waiting for anyone: frames a reader's
    /// snapshot still needs stay in the WAL until a later checkpoint. For the periodic checkpoint of a
    /// running writer, which must never stall on an outside reader (a `sqlite3` shell holding a
    /// transaction open stalled every write for the 10-s busy timeout).
    pub async fn checkpoint_passive(&mut self) -> Result<()> {
        sqlx::query("PRAGMA wal_checkpoint(PASSIVE)").execute(&mut self.conn).await?;
        Ok(())
    }

    /// The file this connection writes.
    pub fn path(&self) -> &Path {
        Path::new(&self.path)
    }
}

async fn insert_generation(tx: &mut SqliteConnection, rows: &GenerationRows) -> Result<()> {
    insert_scenarios(&mut *tx, &rows.scenarios).await?;
    if let Some(state) = &rows.strategy_state {
        sqlx::query("INSERT INTO strategy_states (run_id, generation, state_json) VALUES (?, ?, ?)")
            .bind(rows.run_id)
            .bind(rows.generation)
            .bind(state)
            .execute(&mut *tx)
            .await?;
    }
    INSERT_GENOMES
        .insert(tx, &rows.genomes, |q, g| {
            let q = q.bind(g.id).bind(rows.run_id).bind(rows.generation).bind(g.id.index());
            g.genome
                .to_array()
                .into_iter()
                .fold(q, |q, gene| q.bind(gene))
                .bind(g.operator)
                .bind(g.parents.first().copied())
                .bind(g.parents.get(1).copied())
        })
        .await
}

/// Stores (hash, canonical JSON) scenario rows that are not stored yet.
async fn insert_scenarios(tx: &mut SqliteConnection, scenarios: &[(String, String)]) -> Result<()> {
    for (hash, json) in scenarios {
        sqlx::query("INSERT OR IGNORE INTO scenarios (hash, json) VALUES (?, ?)")
            .bind(hash)
            .bind(json)
            .execute(&mut *tx)
            .await?;
    }
    Ok(())
}

/// `rows` cut into statements of [`ROWS_PER_STATEMENT`] rows and, for the rest, of powers of two (largest
/// first). Each row count is its own SQL text, prepared once and then found in the connection's statement
/// cache; with any count allowed, batches of varying size would prepare a new statement (hundreds of
/// parameters to parse) almost every time, and push the useful ones out of the cache.
fn statement_chunks<T>(rows: &[T]) -> impl Iterator<Item = &[T]> {
    let mut rest = rows;
    std::iter::from_fn(move || {
        if rest.is_empty() {
            return None;
        }
        let (chunk, after) = rest.split_at(chunk_len(rest.len()));
        rest = after;
        Some(chunk)
    })
}

/// The rows of the next statement when `remaining` (at least one) are left: the one rule of
/// [`statement_chunks`], which [`InsertTexts`] also builds its texts from.
fn chunk_len(remaining: usize) -> usize {
    if remaining >= ROWS_PER_STATEMENT { ROWS_PER_STATEMENT } else { 1 << remaining.ilog2() }
}

/// A statement with its values bound so far.
type BoundQuery<'q> = sqlx::query::Query<'q, Sqlite, SqliteArguments<'q>>;

/// Binds the values of [`METRIC_COLUMNS`] (every numeric metric, then the stop reason).
fn bind_metrics<'q>(q: BoundQuery<'q>, metrics: &Metrics) -> BoundQuery<'q> {
    metrics.numbers().into_iter().fold(q, |q, value| q.bind(value)).bind(metrics.stop.name())
}

async fn insert_evaluations(tx: &mut SqliteConnection, rows: &[&EvaluationRow]) -> Result<()> {
    INSERT_EVALUATIONS
        .insert(tx, rows, |q, e| {
            let q = q.bind(e.genome_id).bind(e.scenario_index).bind(e.scenario_hash.as_str());
            bind_metrics(q, &e.metrics).bind(e.worker_id.as_str()).bind(e.attempt)
        })
        .await
}

/// A multi-row `INSERT` whose texts are built once, for every row count [`statement_chunks`] makes:
/// formatting the thousands of placeholders of each statement anew (as `QueryBuilder` does) took a few
/// percent of a busy coordinator's CPU. Multi-row, because the sqlite driver runs each statement on its
/// own thread, so one statement per row would cost two context switches per row.
struct InsertTexts {
    texts: Vec<(usize, String)>,
}

impl InsertTexts {
    fn new(table: &str, columns: &str) -> Self {
        let row = format!("({})", vec!["?"; columns.split(',').count()].join(", "));
        // Every row count `chunk_len` can give, in increasing order (it never decreases as rows grow).
        let mut lens: Vec<usize> = (1..=ROWS_PER_STATEMENT).map(chunk_len).collect();
        lens.dedup();
        let texts = lens
            .into_iter()
            .map(|len| (len, format!("INSERT INTO {table} ({columns}) VALUES {}", vec![row.as_str(); len].join(", "))))
            .collect();
        InsertTexts { texts }
    }

    /// Inserts `rows`, `bind` binding each row's values in column order.
    async fn insert<'q, T>(
        &'q self,
        tx: &mut SqliteConnection,
        rows: &'q [T],
        bind: impl Fn(BoundQuery<'q>, &'q T) -> BoundQuery<'q>,
    ) -> Result<()> {
        for chunk in statement_chunks(rows) {
            let sql = self.text(chunk.len()).ok_or_else(|| {
                CoordinatorError::Server(format!("no statement text for {} rows (statement_chunks)", chunk.len()))
            })?;
            chunk.iter().fold(sqlx::query(sql), &bind).execute(&mut *tx).await?;
        }
        Ok(())
    }

    fn text(&self, rows: usize) -> Option<&str> {
        self.texts.iter().find(|(len, _)| *len == rows).map(|(_, text)| text.as_str())
    }
}

static INSERT_EVALUATIONS: LazyLock<InsertTexts> = LazyLock::new(|| {
    InsertTexts::new(
        "evaluations",
        &format!("genome_id, scenario_index, scenario_hash, {}, worker_id, attempt", *METRIC_COLUMNS),
    )
});

static INSERT_GENOMES: LazyLock<InsertTexts> = LazyLock::new(|| {
    InsertTexts::new("genomes", &format!("id, run_id, generation, idx, {}, operator, parent1, parent2", *GENE_COLUMNS))
});

static INSERT_VALIDATIONS: LazyLock<InsertTexts> = LazyLock::new(|| {
    InsertTexts::new("validations", &format!("run_id, genome_id, scenario_index, scenario_hash, {}", *METRIC_COLUMNS))
});

async fn apply(tx: &mut SqliteConnection, op: &WriteOp) -> Result<()> {
    match op {
        WriteOp::InsertGeneration(rows) => insert_generation(tx, rows).await?,
        WriteOp::InsertEvaluations(rows) => insert_evaluations(tx, &rows.iter().collect::<Vec<_>>()).await?,
        WriteOp::CompleteGeneration { run_id, fitness, fronts, summary, expected_evaluations, finished } => {
            let stored: i64 = sqlx::query_scalar(
                "SELECT COUNT(*) FROM evaluations e JOIN genomes g ON g.id = e.genome_id
                 WHERE g.run_id = ? AND g.generation = ?",
            )
            .bind(run_id)
            .bind(summary.generation)
            .fetch_one(&mut *tx)
            .await?;
            if stored != *expected_evaluations {
                return Err(CoordinatorError::Server(format!(
                    "run {run_id} generation {}: {stored} evaluations stored, {expected_evaluations} expected",
                    summary.generation
                )));
            }
            for chunk in fitness.chunks(ROWS_PER_STATEMENT) {
                let mut q = QueryBuilder::<Sqlite>::new("WITH v(id, fitness) AS (");
                q.push_values(chunk, |mut row, (id, f)| {
                    row.push_bind(id).push_bind(f);
                });
                q.push(") UPDATE genomes SET fitness = v.fitness FROM v WHERE genomes.id = v.id");
                q.build().execute(&mut *tx).await?;
            }
            for chunk in fronts.chunks(ROWS_PER_STATEMENT) {
                let mut q = QueryBuilder::<Sqlite>::new("INSERT INTO fronts (genome_id, front, crowding) ");
                q.push_values(chunk, |mut row, (id, rank)| {
                    row.push_bind(id).push_bind(rank.front).push_bind(rank.crowding);
                });
                q.build().execute(&mut *tx).await?;
            }
            sqlx::query(
                "INSERT INTO generations (run_id, generation, best_fitness, mean_fitness, min_fitness, std_fitness, best_genome_id)
                 VALUES (?, ?, ?, ?, ?, ?, ?)",
            )
            .bind(run_id)
            .bind(summary.generation)
            .bind(summary.best_fitness)
            .bind(summary.mean_fitness)
            .bind(summary.min_fitness)
            .bind(summary.std_fitness)
            .bind(summary.best_genome_id)
            .execute(&mut *tx)
            .await?;
            sqlx::query(
                "UPDATE runs SET generations_done = ?,
                   status = CASE WHEN ? THEN 'finished' ELSE status END,
                   finished_at = CASE WHEN ? THEN strftime('%Y-%m-%dT%H:%M:%fZ', 'now') ELSE finished_at END
                 WHERE id = ?",
            )
            .bind(summary.generation + 1)
            .bind(finished)
            .bind(finished)
            .bind(run_id)
            .execute(&mut *tx)
            .await?;
        }
        WriteOp::RecordValidation { run_id, scenarios, rows, chosen, fitness } => {
            insert_scenarios(&mut *tx, scenarios).await?;
            INSERT_VALIDATIONS
                .insert(tx, rows, |q, v| {
                    let q = q.bind(run_id).bind(v.genome_id).bind(v.scenario_index).bind(v.scenario_hash.as_str());
                    bind_metrics(q, &v.metrics)
                })
                .await?;
            sqlx::query("UPDATE runs SET validated_genome_id = ?, validation_fitness = ? WHERE id = ?")
                .bind(chosen)
                .bind(fitness)
                .bind(run_id)
                .execute(&mut *tx)
                .await?;
        }
        WriteOp::SetStatus { run_id, status } => {
            sqlx::query("UPDATE runs SET status = ? WHERE id = ?")
                .bind(status.name())
                .bind(run_id)
                .execute(&mut *tx)
                .await?;
        }
        WriteOp::RegisterWorker { id, name, threads, protocol_version, sim_version, certificate_subject } => {
            sqlx::query(
                "INSERT OR REPLACE INTO workers (id, name, threads, protocol_version, sim_version, certificate_subject)
                 VALUES (?, ?, ?, ?, ?, ?)",
            )
            .bind(id)
            .bind(name)
            .bind(threads)
            .bind(protocol_version)
            .bind(sim_version)
            .bind(certificate_subject)
            .execute(&mut *tx)
            .await?;
        }
        WriteOp::CorrectEvaluation { genome_id, scenario_index, metrics, worker_id } => {
            let sets: Vec<String> = evoadapt_sim::METRIC_NAMES.iter().map(|m| format!("{m} = ?")).collect();
            let statement = format!(
                "UPDATE evaluations SET {}, stop = ?, worker_id = ?, confirmed = 2 WHERE genome_id = ? AND scenario_index = ?",
                sets.join(", ")
            );
            let mut q = sqlx::query(&statement);
            for value in metrics.numbers() {
                q = q.bind(value);
            }
            q.bind(metrics.stop.name()).bind(worker_id).bind(genome_id).bind(scenario_index).execute(&mut *tx).await?;
        }
        WriteOp::ConfirmEvaluations { keys, by_coordinator } => {
            let level = if *by_coordinator { 2 } else { 1 };
            for chunk in keys.chunks(ROWS_PER_STATEMENT) {
                let mut q = QueryBuilder::<Sqlite>::new("UPDATE evaluations SET confirmed = MAX(confirmed, ");
                q.push_bind(level);
                q.push(") WHERE (genome_id, scenario_index) IN (");
                q.push_values(chunk, |mut row, (genome, k)| {
                    row.push_bind(genome).push_bind(k);
                });
                q.push(")");
                q.build().execute(&mut *tx).await?;
            }
        }
        WriteOp::RevokeConfirmations(keys) => {
            for chunk in keys.chunks(ROWS_PER_STATEMENT) {
                let mut q = QueryBuilder::<Sqlite>::new(
                    "UPDATE evaluations SET confirmed = 0 WHERE confirmed = 1 AND (genome_id, scenario_index) IN (",
                );
                q.push_values(chunk, |mut row, (genome, k)| {
                    row.push_bind(genome).push_bind(k);
                });
                q.push(")");
                q.build().execute(&mut *tx).await?;
            }
        }
        WriteOp::DiscardEvaluations(keys) => {
            for chunk in keys.chunks(ROWS_PER_STATEMENT) {
                let mut q =
                    QueryBuilder::<Sqlite>::new("DELETE FROM evaluations WHERE (genome_id, scenario_index) IN (");
                q.push_values(chunk, |mut row, (genome, k)| {
                    row.push_bind(genome).push_bind(k);
                });
                q.push(")");
                q.build().execute(&mut *tx).await?;
            }
        }
        WriteOp::Quarantine {
            worker_id,
            genome_id,
            scenario_index,
            claimed_json,
            actual_json,
            certificate_subject,
        } => {
            sqlx::query(
                "INSERT INTO quarantines (worker_id, genome_id, scenario_index, claimed_json, actual_json, certificate_subject)
                 VALUES (?, ?, ?, ?, ?, ?)",
            )
            .bind(worker_id)
            .bind(genome_id)
            .bind(scenario_index)
            .bind(claimed_json)
            .bind(actual_json)
            .bind(certificate_subject)
            .execute(&mut *tx)
            .await?;
        }
        WriteOp::ForgetWorkers(ids) => {
            for chunk in ids.chunks(ROWS_PER_STATEMENT) {
                let mut q = QueryBuilder::<Sqlite>::new("DELETE FROM workers WHERE id IN ");
                q.push_tuples(chunk, |mut row, id| {
                    row.push_bind(id);
                });
                q.build().execute(&mut *tx).await?;
            }
        }
        WriteOp::RecordTaskFailure { key, worker_id, reason } => {
            sqlx::query("INSERT INTO task_failures (genome_id, scenario_index, worker_id, reason) VALUES (?, ?, ?, ?)")
                .bind(key.genome)
                .bind(key.scenario)
                .bind(worker_id)
                .bind(reason)
                .execute(&mut *tx)
                .await?;
        }
        WriteOp::FailRun { run_id, reason } => {
            sqlx::query(
                "UPDATE runs SET status = 'failed', failure = ?, finished_at = strftime('%Y-%m-%dT%H:%M:%fZ', 'now')
                 WHERE id = ?",
            )
            .bind(reason)
            .bind(run_id)
            .execute(&mut *tx)
            .await?;
        }
        WriteOp::RecordMismatch { genome_id, scenario_index, worker_id, message } => {
            sqlx::query(
                "INSERT INTO evaluation_errors (genome_id, scenario_index, worker_id, message) VALUES (?, ?, ?, ?)",
            )
            .bind(genome_id)
            .bind(scenario_index)
            .bind(worker_id)
            .bind(message)
            .execute(&mut *tx)
            .await?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

    use super::{INSERT_EVALUATIONS, INSERT_GENOMES, INSERT_VALIDATIONS, ROWS_PER_STATEMENT, statement_chunks};

    proptest! {
        /// Any number of rows is covered in order, by chunks of at most eleven sizes, so that every
        /// statement's text is one the connection has prepared before, and built once.
        #[test]
        fn statement_chunks_cover_the_rows_in_order_with_few_sizes(len in 0usize..5000) {
            let rows: Vec<usize> = (0..len).collect();
            let chunks: Vec<&[usize]> = statement_chunks(&rows).collect();
            prop_assert_eq!(&chunks.concat(), &rows);
            for pair in chunks.windows(2) {
                prop_assert!(pair[0].len() >= pair[1].len(), "largest first");
            }
            for chunk in &chunks {
                prop_assert!(chunk.len() == ROWS_PER_STATEMENT || (chunk.len().is_power_of_two() && chunk.len() < ROWS_PER_STATEMENT));
                for texts in [&*INSERT_EVALUATIONS, &*INSERT_GENOMES, &*INSERT_VALIDATIONS] {
                    prop_assert!(texts.text(chunk.len()).is_some());
                }
            }
            prop_assert!(chunks.len() <= len / ROWS_PER_STATEMENT + 10);
        }
    }
}
