//! The SQLite lineage store (sqlx).
//!
//! Schema: `migrations/` at the repository root, applied at open. Journal mode WAL (readers never block the
//! writer), `synchronous = FULL` (an acknowledged result survives power loss, not just a process crash; the
//! cost is one fsync per transaction, which batching amortizes). Only the coordinator's single writer task
//! calls [`Store::write`]; everything else reads. A long-running coordinator checkpoints the WAL
//! ([`Store::checkpoint`]) so the file does not grow without bound.

use std::path::Path;
use std::time::Duration;

use evoadapt_sim::{Metrics, StopReason};
use sqlx::sqlite::{
    SqliteConnectOptions, SqliteJournalMode, SqlitePool, SqlitePoolOptions, SqliteRow, SqliteSynchronous,
};
use sqlx::{QueryBuilder, Row, Sqlite, Transaction};

use crate::campaign::{CampaignSpec, RunConfig};
use crate::error::{CoordinatorError, Result};
use crate::model::{GenerationSummary, GenomeRecord, RunInfo, RunStatus, parse_stop};

static MIGRATOR: sqlx::migrate::Migrator = sqlx::migrate!("../migrations");

/// A genome to insert.
#[derive(Debug, Clone, PartialEq)]
pub struct NewGenome {
    /// Its deterministic id ([`crate::model::genome_id`]).
    pub id: i64,
    /// Index in the population.
    pub idx: u32,
    /// Genes in canonical order.
    pub genes: [f64; 9],
    /// Operator name.
    pub operator: &'static str,
    /// Up to two parent ids.
    pub parents: Vec<i64>,
}

/// One stored evaluation.
#[derive(Debug, Clone, PartialEq)]
pub struct EvaluationRow {
    /// Genome id.
    pub genome_id: i64,
    /// Scenario index k.
    pub scenario_index: u32,
    /// Scenario content hash.
    pub scenario_hash: String,
    /// The metrics.
    pub metrics: Metrics,
    /// Worker that produced it.
    pub worker_id: String,
    /// How many times the evaluation had been leased.
    pub attempt: u32,
}

/// One write, applied inside a transaction with the others of its batch.
#[derive(Debug, Clone)]
pub enum WriteOp {
    /// A new generation's genomes and the scenarios they are evaluated on.
    InsertGeneration {
        /// Run id.
        run_id: i64,
        /// Generation.
        generation: u32,
        /// Genomes.
        genomes: Vec<NewGenome>,
        /// (hash, canonical JSON) of each scenario.
        scenarios: Vec<(String, String)>,
    },
    /// Evaluation results.
    InsertEvaluations(Vec<EvaluationRow>),
    /// A generation is fully evaluated: genome fitnesses, summary, and the run's progress.
    CompleteGeneration {
        /// Run id.
        run_id: i64,
        /// Mean fitness of each genome.
        fitness: Vec<(i64, f64)>,
        /// The summary row.
        summary: GenerationSummary,
        /// Evaluations the generation must have; the transaction fails if fewer are stored.
        expected_evaluations: i64,
        /// Whether this was the last generation.
        finished: bool,
    },
    /// A status change by a user.
    SetStatus {
        /// Run id.
        run_id: i64,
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
    },
    /// A duplicate result differed from the stored one.
    RecordMismatch {
        /// Genome id.
        genome_id: i64,
        /// Scenario index.
        scenario_index: u32,
        /// Worker that sent it.
        worker_id: String,
        /// What differed.
        message: String,
    },
}

/// An unfinished run as loaded at start-up.
#[derive(Debug, Clone)]
pub struct LoadedRun {
    /// Run id.
    pub run_id: i64,
    /// Campaign id.
    pub campaign_id: i64,
    /// Configuration.
    pub config: RunConfig,
    /// Status (running or paused).
    pub status: RunStatus,
    /// The generation being evaluated.
    pub generation: u32,
    /// Its genomes in population order: (id, genes).
    pub genomes: Vec<(i64, [f64; 9])>,
    /// Evaluations already stored for them.
    pub evaluations: Vec<EvaluationRow>,
}

/// A handle on the database.
#[derive(Debug, Clone)]
pub struct Store {
    pool: SqlitePool,
}

/// Rows per multi-row statement: well under SQLite's limit of 32766 bound parameters at 16 columns.
const ROWS_PER_STATEMENT: usize = 1000;

const GENE_COLUMNS: &str = "w_v, w_omega, o_v, o_omega, l_b, l_min, l_max, w_l, o_l";

impl Store {
    /// Opens (creating if needed) a database for the coordinator and applies migrations.
    pub async fn open(path: &Path) -> Result<Store> {
        if path.exists() {
            // Look before touching: opening read-write would switch a foreign file to WAL mode.
            let pool = Self::read_only_pool(path).await?;
            let checked = Self::check_foreign(&pool, path, true).await;
            pool.close().await;
            checked?;
        }
        let options = SqliteConnectOptions::new()
            .filename(path)
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            .synchronous(SqliteSynchronous::Full)
            .busy_timeout(Duration::from_secs(10))
            .foreign_keys(true);
        let pool = SqlitePoolOptions::new()
            .max_connections(4)
            .connect_with(options)
            .await
            .map_err(|e| CoordinatorError::Database { path: path.display().to_string(), reason: e.to_string() })?;
        MIGRATOR.run(&pool).await?;
        Ok(Store { pool })
    }

    /// Opens an existing evoadapt database read-only (queries from the command line).
    pub async fn open_read_only(path: &Path) -> Result<Store> {
        let pool = Self::read_only_pool(path).await?;
        Self::check_foreign(&pool, path, false).await?;
        Ok(Store { pool })
    }

    async fn read_only_pool(path: &Path) -> Result<SqlitePool> {
        if !path.exists() {
            return Err(CoordinatorError::Database { path: path.display().to_string(), reason: "no such file".into() });
        }
        let options = SqliteConnectOptions::new().filename(path).read_only(true).busy_timeout(Duration::from_secs(10));
        SqlitePoolOptions::new()
            .max_connections(2)
            .connect_with(options)
            .await
            .map_err(|e| CoordinatorError::Database { path: path.display().to_string(), reason: e.to_string() })
    }

    /// Refuses files that are not SQLite or hold another program's tables.
    async fn check_foreign(pool: &SqlitePool, path: &Path, allow_empty: bool) -> Result<()> {
        let tables: Vec<String> = sqlx::query_scalar("SELECT name FROM sqlite_master WHERE type = 'table'")
            .fetch_all(pool)
            .await
            .map_err(|e| CoordinatorError::Database {
                path: path.display().to_string(),
                reason: format!("not a SQLite database ({e})"),
            })?;
        let ours = tables.iter().any(|t| t == "runs") && tables.iter().any(|t| t == "_sqlx_migrations");
        // For the coordinator an empty file is a new database, not a foreign one.
        if ours || (allow_empty && tables.is_empty()) {
            Ok(())
        } else {
            Err(CoordinatorError::Database {
                path: path.display().to_string(),
                reason: "not an evoadapt database (it holds no evoadapt schema)".into(),
            })
        }
    }

    /// Stores a campaign and its runs, and each run's generation 0 from `generation_zero`, atomically.
    pub async fn create_campaign(
        &self,
        spec: &CampaignSpec,
        runs: &[RunConfig],
        generation_zero: impl Fn(i64, &RunConfig) -> WriteOp,
    ) -> Result<(i64, Vec<i64>)> {
        let mut tx = self.pool.begin().await?;
        let spec_json = serde_json::to_string(spec).map_err(|e| CoordinatorError::InvalidConfig(e.to_string()))?;
        let campaign_id: i64 = sqlx::query_scalar("INSERT INTO campaigns (name, spec_json) VALUES (?, ?) RETURNING id")
            .bind(&spec.name)
            .bind(spec_json)
            .fetch_one(&mut *tx)
            .await?;
        let mut run_ids = Vec::new();
        for config in runs {
            let config_json =
                serde_json::to_string(config).map_err(|e| CoordinatorError::InvalidConfig(e.to_string()))?;
            let run_id: i64 = sqlx::query_scalar(
                "INSERT INTO runs (campaign_id, seed, path_index, variant_index, config_json, sim_version, status)
                 VALUES (?, ?, ?, ?, ?, ?, 'running') RETURNING id",
            )
            .bind(campaign_id)
            .bind(config.seed as i64)
            .bind(config.path_index)
            .bind(config.variant_index)
            .bind(config_json)
            .bind(&config.sim_version)
            .fetch_one(&mut *tx)
            .await?;
            apply(&mut tx, &generation_zero(run_id, config)).await?;
            run_ids.push(run_id);
        }
        tx.commit().await?;
        Ok((campaign_id, run_ids))
    }

    /// Applies `ops` in one transaction, in order. Nothing is written unless all succeed.
    pub async fn write(&self, ops: &[WriteOp]) -> Result<()> {
        let mut tx = self.pool.begin().await?;
        for op in ops {
            apply(&mut tx, op).await?;
        }
        tx.commit().await?;
        Ok(())
    }

    /// Checkpoints the WAL into the database file and truncates it.
    pub async fn checkpoint(&self) -> Result<()> {
        sqlx::query("PRAGMA wal_checkpoint(TRUNCATE)").execute(&self.pool).await?;
        Ok(())
    }

    /// `PRAGMA integrity_check`'s answer (`"ok"` when healthy).
    pub async fn integrity_check(&self) -> Result<String> {
        Ok(sqlx::query_scalar("PRAGMA integrity_check").fetch_one(&self.pool).await?)
    }

    /// Every run that is running or paused, with the state needed to continue it.
    pub async fn load_unfinished(&self) -> Result<Vec<LoadedRun>> {
        let rows = sqlx::query(
            "SELECT id, campaign_id, config_json, status, generations_done FROM runs
             WHERE status IN ('running', 'paused') ORDER BY id",
        )
        .fetch_all(&self.pool)
        .await?;
        let mut out = Vec::new();
        for row in rows {
            let run_id: i64 = row.get("id");
            let generation: u32 = row.get("generations_done");
            let config: RunConfig = parse_config(row.get("config_json"), run_id)?;
            let status = parse_status(row.get("status"))?;
            let genomes = sqlx::query(&format!(
                "SELECT id, {GENE_COLUMNS} FROM genomes WHERE run_id = ? AND generation = ? ORDER BY idx"
            ))
            .bind(run_id)
            .bind(generation)
            .fetch_all(&self.pool)
            .await?
            .iter()
            .map(|r| (r.get::<i64, _>("id"), genes_of(r)))
            .collect();
            let evaluations = sqlx::query(
                "SELECT e.* FROM evaluations e JOIN genomes g ON g.id = e.genome_id
                 WHERE g.run_id = ? AND g.generation = ?",
            )
            .bind(run_id)
            .bind(generation)
            .fetch_all(&self.pool)
            .await?
            .iter()
            .map(evaluation_of)
            .collect::<Result<Vec<_>>>()?;
            out.push(LoadedRun {
                run_id,
                campaign_id: row.get("campaign_id"),
                config,
                status,
                generation,
                genomes,
                evaluations,
            });
        }
        Ok(out)
    }

    /// Registered workers of this protocol and simulator version: (id, threads). Workers of other versions
    /// (registered by an older coordinator) must register again.
    pub async fn workers(&self) -> Result<Vec<(String, u32)>> {
        let rows = sqlx::query("SELECT id, threads FROM workers WHERE protocol_version = ? AND sim_version = ?")
            .bind(evoadapt_proto::PROTOCOL_VERSION)
            .bind(evoadapt_sim::SIM_VERSION)
            .fetch_all(&self.pool)
            .await?;
        Ok(rows.iter().map(|r| (r.get("id"), r.get("threads"))).collect())
    }

    /// Runs of one campaign, or of all when `campaign_id` is `None`, by id.
    pub async fn list_runs(&self, campaign_id: Option<i64>) -> Result<Vec<RunInfo>> {
        let rows = sqlx::query(&format!("{RUN_SELECT} WHERE (?1 IS NULL OR r.campaign_id = ?1) ORDER BY r.id"))
            .bind(campaign_id)
            .fetch_all(&self.pool)
            .await?;
        rows.iter().map(run_of).collect()
    }

    /// One run.
    pub async fn get_run(&self, run_id: i64) -> Result<RunInfo> {
        let row = sqlx::query(&format!("{RUN_SELECT} WHERE r.id = ?"))
            .bind(run_id)
            .fetch_optional(&self.pool)
            .await?
            .ok_or_else(|| CoordinatorError::NotFound(format!("no run with id {run_id}")))?;
        run_of(&row)
    }

    /// Whether a campaign exists.
    pub async fn campaign_exists(&self, campaign_id: i64) -> Result<bool> {
        let found: Option<i64> = sqlx::query_scalar("SELECT id FROM campaigns WHERE id = ?")
            .bind(campaign_id)
            .fetch_optional(&self.pool)
            .await?;
        Ok(found.is_some())
    }

    /// A run's generation summaries in order.
    pub async fn history(&self, run_id: i64) -> Result<Vec<GenerationSummary>> {
        self.get_run(run_id).await?;
        let rows = sqlx::query("SELECT * FROM generations WHERE run_id = ? ORDER BY generation")
            .bind(run_id)
            .fetch_all(&self.pool)
            .await?;
        Ok(rows
            .iter()
            .map(|r| GenerationSummary {
                generation: r.get("generation"),
                best_fitness: r.get("best_fitness"),
                mean_fitness: r.get("mean_fitness"),
                min_fitness: r.get("min_fitness"),
                std_fitness: r.get("std_fitness"),
                best_genome_id: r.get("best_genome_id"),
            })
            .collect())
    }

    /// A genome and all its ancestors (recursive over both parents), latest generation first.
    pub async fn lineage(&self, genome_id: i64) -> Result<Vec<GenomeRecord>> {
        let rows = sqlx::query(&format!(
            "WITH RECURSIVE ancestors(id) AS (
                 SELECT id FROM genomes WHERE id = ?1
                 UNION
                 SELECT p.id FROM ancestors a JOIN genomes c ON c.id = a.id
                 JOIN genomes p ON p.id = c.parent1 OR p.id = c.parent2
             )
             {GENOME_SELECT} WHERE g.id IN (SELECT id FROM ancestors)
             GROUP BY g.id ORDER BY g.generation DESC, g.idx"
        ))
        .bind(genome_id)
        .fetch_all(&self.pool)
        .await?;
        if rows.is_empty() {
            return Err(CoordinatorError::NotFound(format!("no genome with id {genome_id}")));
        }
        rows.iter().map(genome_of).collect()
    }

    /// The `limit` fittest evaluated genomes of a run (each genome once; elites are copies and count once
    /// per generation they appear in).
    pub async fn best_genomes(&self, run_id: i64, limit: u32) -> Result<Vec<GenomeRecord>> {
        self.get_run(run_id).await?;
        let rows = sqlx::query(&format!(
            "{GENOME_SELECT} WHERE g.run_id = ? AND g.fitness IS NOT NULL
             GROUP BY g.id ORDER BY g.fitness DESC, g.id LIMIT ?"
        ))
        .bind(run_id)
        .bind(limit.max(1))
        .fetch_all(&self.pool)
        .await?;
        rows.iter().map(genome_of).collect()
    }

    /// Every genome of a run with lineage links, by id (for exports and exact comparisons).
    pub async fn genomes_of_run(&self, run_id: i64) -> Result<Vec<GenomeRecord>> {
        self.get_run(run_id).await?;
        let rows = sqlx::query(&format!("{GENOME_SELECT} WHERE g.run_id = ? GROUP BY g.id ORDER BY g.id"))
            .bind(run_id)
            .fetch_all(&self.pool)
            .await?;
        rows.iter().map(genome_of).collect()
    }

    /// One genome.
    pub async fn genome(&self, genome_id: i64) -> Result<GenomeRecord> {
        let row = sqlx::query(&format!("{GENOME_SELECT} WHERE g.id = ? GROUP BY g.id"))
            .bind(genome_id)
            .fetch_optional(&self.pool)
            .await?
            .ok_or_else(|| CoordinatorError::NotFound(format!("no genome with id {genome_id}")))?;
        genome_of(&row)
    }

    /// The stored metrics of one evaluation, if any.
    pub async fn evaluation_metrics(&self, genome_id: i64, scenario_index: u32) -> Result<Option<Metrics>> {
        let row = sqlx::query("SELECT * FROM evaluations WHERE genome_id = ? AND scenario_index = ?")
            .bind(genome_id)
            .bind(scenario_index)
            .fetch_optional(&self.pool)
            .await?;
        row.as_ref().map(|r| evaluation_of(r).map(|e| e.metrics)).transpose()
    }

    /// Every stored evaluation of a run's genomes, by genome and scenario index.
    pub async fn evaluations_of_run(&self, run_id: i64) -> Result<Vec<EvaluationRow>> {
        self.get_run(run_id).await?;
        let rows = sqlx::query(
            "SELECT e.* FROM evaluations e JOIN genomes g ON g.id = e.genome_id WHERE g.run_id = ?
             ORDER BY e.genome_id, e.scenario_index",
        )
        .bind(run_id)
        .fetch_all(&self.pool)
        .await?;
        rows.iter().map(evaluation_of).collect()
    }

    /// A scenario's canonical JSON by content hash.
    pub async fn scenario(&self, hash: &str) -> Result<String> {
        sqlx::query_scalar("SELECT json FROM scenarios WHERE hash = ?")
            .bind(hash)
            .fetch_optional(&self.pool)
            .await?
            .ok_or_else(|| CoordinatorError::NotFound(format!("no scenario with hash {hash}")))
    }

    /// Number of evaluations stored for (genome, scenario) pairs, and the number of distinct pairs: equal
    /// when nothing is stored twice (the primary key guarantees it; tests check it anyway).
    pub async fn evaluation_counts(&self) -> Result<(i64, i64)> {
        let row = sqlx::query(
            "SELECT COUNT(*) AS n, (SELECT COUNT(*) FROM (SELECT DISTINCT genome_id, scenario_index FROM evaluations)) AS d FROM evaluations",
        )
        .fetch_one(&self.pool)
        .await?;
        Ok((row.get("n"), row.get("d")))
    }

    /// The largest attempt number of any stored evaluation (above 1 when some work was re-leased).
    pub async fn max_attempt(&self) -> Result<i64> {
        Ok(sqlx::query_scalar("SELECT COALESCE(MAX(attempt), 0) FROM evaluations").fetch_one(&self.pool).await?)
    }

    /// Evaluations stored for a campaign's runs, and how many of them were reused from an identical genome
    /// of the previous generation rather than simulated.
    pub async fn campaign_evaluation_counts(&self, campaign_id: i64) -> Result<(i64, i64)> {
        let row = sqlx::query(
            "SELECT COUNT(*) AS total, COALESCE(SUM(e.worker_id = ?), 0) AS reused
             FROM evaluations e JOIN genomes g ON g.id = e.genome_id JOIN runs r ON r.id = g.run_id
             WHERE r.campaign_id = ?",
        )
        .bind(crate::scheduler::REUSED)
        .bind(campaign_id)
        .fetch_one(&self.pool)
        .await?;
        Ok((row.get("total"), row.get("reused")))
    }

    /// Number of recorded mismatching duplicates.
    pub async fn mismatch_count(&self) -> Result<i64> {
        Ok(sqlx::query_scalar("SELECT COUNT(*) FROM evaluation_errors").fetch_one(&self.pool).await?)
    }
}

const RUN_SELECT: &str = "SELECT r.*, (SELECT MAX(best_fitness) FROM generations WHERE run_id = r.id) AS best_fitness,
       (SELECT best_genome_id FROM generations WHERE run_id = r.id ORDER BY best_fitness DESC, generation LIMIT 1) AS best_genome_id
       FROM runs r";

const GENOME_SELECT: &str = "SELECT g.*, COUNT(e.genome_id) AS evaluations, AVG(e.distance_m) AS distance_m,
       AVG(e.mean_cross_track_m) AS mean_cross_track_m, AVG(e.max_cross_track_m) AS max_cross_track_m,
       AVG(e.sim_time_s) AS sim_time_s, MIN(e.stop) AS stop, AVG(e.fitness) AS eval_fitness
       FROM genomes g LEFT JOIN evaluations e ON e.genome_id = g.id";

async fn apply(tx: &mut Transaction<'_, Sqlite>, op: &WriteOp) -> Result<()> {
    match op {
        WriteOp::InsertGeneration { run_id, generation, genomes, scenarios } => {
            for (hash, json) in scenarios {
                sqlx::query("INSERT OR IGNORE INTO scenarios (hash, json) VALUES (?, ?)")
                    .bind(hash)
                    .bind(json)
                    .execute(&mut **tx)
                    .await?;
            }
            // Multi-row statements: the sqlite driver runs each statement on its own thread, so one
            // statement per row would cost two context switches per row.
            for chunk in genomes.chunks(ROWS_PER_STATEMENT) {
                let mut q = QueryBuilder::<Sqlite>::new(format!(
                    "INSERT INTO genomes (id, run_id, generation, idx, {GENE_COLUMNS}, operator, parent1, parent2) "
                ));
                q.push_values(chunk, |mut row, g| {
                    row.push_bind(g.id).push_bind(run_id).push_bind(generation).push_bind(g.idx);
                    for gene in g.genes {
                        row.push_bind(gene);
                    }
                    row.push_bind(g.operator)
                        .push_bind(g.parents.first().copied())
                        .push_bind(g.parents.get(1).copied());
                });
                q.build().execute(&mut **tx).await?;
            }
        }
        WriteOp::InsertEvaluations(rows) => {
            for chunk in rows.chunks(ROWS_PER_STATEMENT) {
                let mut q = QueryBuilder::<Sqlite>::new(
                    "INSERT INTO evaluations (genome_id, scenario_index, scenario_hash, fitness, distance_m,
                     mean_cross_track_m, max_cross_track_m, sim_time_s, stop, worker_id, attempt) ",
                );
                q.push_values(chunk, |mut row, e| {
                    row.push_bind(e.genome_id)
                        .push_bind(e.scenario_index)
                        .push_bind(&e.scenario_hash)
                        .push_bind(e.metrics.fitness)
                        .push_bind(e.metrics.distance_m)
                        .push_bind(e.metrics.mean_cross_track_m)
                        .push_bind(e.metrics.max_cross_track_m)
                        .push_bind(e.metrics.sim_time_s)
                        .push_bind(e.metrics.stop.name())
                        .push_bind(&e.worker_id)
                        .push_bind(e.attempt);
                });
                q.build().execute(&mut **tx).await?;
            }
        }
        WriteOp::CompleteGeneration { run_id, fitness, summary, expected_evaluations, finished } => {
            let stored: i64 = sqlx::query_scalar(
                "SELECT COUNT(*) FROM evaluations e JOIN genomes g ON g.id = e.genome_id WHERE g.run_id = ? AND g.generation = ?",
            )
            .bind(run_id)
            .bind(summary.generation)
            .fetch_one(&mut **tx)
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
                q.build().execute(&mut **tx).await?;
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
            .execute(&mut **tx)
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
            .execute(&mut **tx)
            .await?;
        }
        WriteOp::SetStatus { run_id, status } => {
            sqlx::query("UPDATE runs SET status = ? WHERE id = ?")
                .bind(status.name())
                .bind(run_id)
                .execute(&mut **tx)
                .await?;
        }
        WriteOp::RegisterWorker { id, name, threads, protocol_version, sim_version } => {
            sqlx::query("INSERT OR REPLACE INTO workers (id, name, threads, protocol_version, sim_version) VALUES (?, ?, ?, ?, ?)")
                .bind(id)
                .bind(name)
                .bind(threads)
                .bind(protocol_version)
                .bind(sim_version)
                .execute(&mut **tx)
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
            .execute(&mut **tx)
            .await?;
        }
    }
    Ok(())
}

fn parse_config(json: String, run_id: i64) -> Result<RunConfig> {
    serde_json::from_str(&json)
        .map_err(|e| CoordinatorError::Server(format!("run {run_id} has an unreadable configuration: {e}")))
}

fn parse_status(name: String) -> Result<RunStatus> {
    RunStatus::parse(&name).ok_or_else(|| CoordinatorError::Server(format!("unknown run status {name:?} in database")))
}

fn genes_of(row: &SqliteRow) -> [f64; 9] {
    evoadapt_sim::GENE_NAMES.map(|name| row.get::<f64, _>(name))
}

fn evaluation_of(row: &SqliteRow) -> Result<EvaluationRow> {
    let stop: String = row.get("stop");
    Ok(EvaluationRow {
        genome_id: row.get("genome_id"),
        scenario_index: row.get("scenario_index"),
        scenario_hash: row.get("scenario_hash"),
        metrics: Metrics {
            fitness: row.get("fitness"),
            distance_m: row.get("distance_m"),
            mean_cross_track_m: row.get("mean_cross_track_m"),
            max_cross_track_m: row.get("max_cross_track_m"),
            sim_time_s: row.get("sim_time_s"),
            stop: parse_stop(&stop)
                .ok_or_else(|| CoordinatorError::Server(format!("unknown stop reason {stop:?} in database")))?,
        },
        worker_id: row.get("worker_id"),
        attempt: row.get("attempt"),
    })
}

fn run_of(row: &SqliteRow) -> Result<RunInfo> {
    let run_id: i64 = row.get("id");
    let config = parse_config(row.get("config_json"), run_id)?;
    Ok(RunInfo {
        run_id,
        campaign_id: row.get("campaign_id"),
        seed: row.get::<i64, _>("seed") as u64,
        path_index: row.get("path_index"),
        variant_index: row.get("variant_index"),
        status: parse_status(row.get("status"))?,
        generations_done: row.get("generations_done"),
        generations: config.ga.generations,
        best_fitness: row.get("best_fitness"),
        best_genome_id: row.get("best_genome_id"),
        sim_version: row.get("sim_version"),
        config_json: row.get("config_json"),
    })
}

fn genome_of(row: &SqliteRow) -> Result<GenomeRecord> {
    let parents = [row.get::<Option<i64>, _>("parent1"), row.get::<Option<i64>, _>("parent2")];
    let evaluations: i64 = row.get("evaluations");
    let mean_metrics = if evaluations > 0 {
        let stop: String = row.get("stop");
        Some(Metrics {
            fitness: row.get("eval_fitness"),
            distance_m: row.get("distance_m"),
            mean_cross_track_m: row.get("mean_cross_track_m"),
            max_cross_track_m: row.get("max_cross_track_m"),
            sim_time_s: row.get("sim_time_s"),
            stop: parse_stop(&stop).unwrap_or(StopReason::Horizon),
        })
    } else {
        None
    };
    Ok(GenomeRecord {
        genome_id: row.get("id"),
        run_id: row.get("run_id"),
        generation: row.get("generation"),
        genes: genes_of(row),
        operator: row.get("operator"),
        parent_ids: parents.into_iter().flatten().collect(),
        fitness: row.get("fitness"),
        mean_metrics,
    })
}
