//! Every query: runs, history, lineage, best genomes, evaluations, and the state a coordinator resumes
//! from. All run on the store's read-only connections.

use std::sync::LazyLock;

use evoadapt_sim::{Genome, METRIC_NAMES, Metrics};

use crate::campaign::RunConfig;
use crate::error::{CoordinatorError, Result};
use crate::model::{
    CampaignProgress, EvalKey, GenerationSummary, GenomeId, GenomeRecord, REUSED, RunId, RunInfo, RunStatus,
    WorkerStatus, quarantine_reason,
};
use crate::store::Store;
use crate::store::rows::{self, GENE_COLUMNS, column};
use crate::store::rows::{EvaluationRow, ValidationRow};

/// An unfinished run as loaded at start-up.
#[derive(Debug, Clone)]
pub struct LoadedRun {
    /// Run id.
    pub run_id: RunId,
    /// Campaign id.
    pub campaign_id: i64,
    /// Configuration.
    pub config: RunConfig,
    /// Status (running or paused).
    pub status: RunStatus,
    /// The generation being evaluated.
    pub generation: u32,
    /// Its genomes in population order.
    pub genomes: Vec<(GenomeId, Genome)>,
    /// Evaluations already stored for them.
    pub evaluations: Vec<EvaluationRow>,
    /// Those of them a second evaluation confirmed: (genome, scenario index, whether the coordinator's).
    pub confirmed: Vec<(GenomeId, u32, bool)>,
    /// The campaign's spot-check secret (hex); `None` for campaigns made before there was one.
    pub spot_check_secret: Option<String>,
    /// The search strategy's state that sampled the generation (JSON), if it carries any.
    pub strategy_state: Option<String>,
}

/// A page of a listing: `size` items from `offset`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Page {
    /// Items skipped.
    pub offset: u64,
    /// Items wanted.
    pub size: u32,
}

impl Page {
    /// Everything at once (for the command line reading a file).
    pub const ALL: Page = Page { offset: 0, size: u32::MAX };

    /// Rows to fetch: one more than wanted, to learn whether another page follows.
    fn fetch(self) -> i64 {
        i64::from(self.size) + 1
    }

    /// The page's items and the offset of the next page, if any.
    fn split<T>(self, mut items: Vec<T>) -> (Vec<T>, Option<u64>) {
        let more = items.len() > self.size as usize;
        items.truncate(self.size as usize);
        let next = more.then(|| self.offset + u64::from(self.size));
        (items, next)
    }
}

/// A page of a multi-objective run's front ([`Store::front_page`]).
#[derive(Debug, Clone, PartialEq)]
pub struct FrontPage {
    /// The generation it is of.
    pub generation: u32,
    /// The run's objectives.
    pub objectives: crate::campaign::Objectives,
    /// Its members on this page.
    pub members: Vec<GenomeRecord>,
    /// The offset of the next page, if any.
    pub next: Option<u64>,
}

/// A campaign as listed.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct CampaignInfo {
    /// Campaign id.
    pub campaign_id: i64,
    /// Its name.
    pub name: String,
    /// When it was created (RFC 3339, UTC).
    pub created_at: String,
    /// Its runs.
    pub runs: u32,
    /// Those that are finished or cancelled.
    pub ended_runs: u32,
}

/// A stored result of a quarantined worker that nobody confirmed, in a generation already completed (so
/// it may have taken part in selection).
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct Tainted {
    /// The generation it belongs to.
    pub generation: u32,
    /// The genome.
    pub genome_id: GenomeId,
    /// Its scenario index.
    pub scenario_index: u32,
    /// The quarantined worker.
    pub worker_id: String,
}

/// A stored evaluation, with whether a second evaluation confirmed it.
#[derive(Debug, Clone, PartialEq)]
pub struct StoredEvaluation {
    /// The row.
    pub row: EvaluationRow,
    /// Another worker or the coordinator evaluated it again and found it equal (or the coordinator
    /// computed it).
    pub confirmed: bool,
}

/// A registered worker as stored.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StoredWorker {
    /// Worker id.
    pub id: String,
    /// Its evaluation threads.
    pub threads: u32,
    /// Its protocol version.
    pub protocol_version: String,
    /// Its simulator version.
    pub sim_version: String,
    /// The name it registered with.
    pub name: String,
    /// Its client certificate's subject, under mutual TLS.
    pub certificate_subject: Option<String>,
}

impl Store {
    /// `PRAGMA integrity_check`'s answer (`"ok"` when healthy).
    pub async fn integrity_check(&self) -> Result<String> {
        Ok(sqlx::query_scalar("PRAGMA integrity_check").fetch_one(&self.pool).await?)
    }

    /// Every run that is running or paused and was started by this release's simulator, with the state
    /// needed to continue it (runs of another simulator: [`Store::unfinished_of_other_simulators`]; their
    /// configurations, written by another release, are not decoded).
    pub async fn load_unfinished(&self) -> Result<Vec<LoadedRun>> {
        let rows = sqlx::query(
            "SELECT id, campaign_id, config_json, status, generations_done,
                    (SELECT spot_check_secret FROM campaigns c WHERE c.id = runs.campaign_id) AS spot_check_secret,
                    (SELECT state_json FROM strategy_states s
                     WHERE s.run_id = runs.id AND s.generation = runs.generations_done) AS state_json
             FROM runs WHERE status IN ('running', 'paused') AND sim_version = ? ORDER BY id",
        )
        .bind(evoadapt_sim::SIM_VERSION)
        .fetch_all(&self.pool)
        .await?;
        let mut out = Vec::new();
        for row in rows {
            let run_id: RunId = column(&row, "runs", "id")?;
            let generation: u32 = column(&row, "runs", "generations_done")?;
            let genomes = sqlx::query(&format!(
                "SELECT id, {} FROM genomes WHERE run_id = ? AND generation = ? ORDER BY idx",
                *GENE_COLUMNS
            ))
            .bind(run_id)
            .bind(generation)
            .fetch_all(&self.pool)
            .await?
            .iter()
            .map(|r| Ok((column(r, "genomes", "id")?, rows::genes_of(r)?)))
            .collect::<Result<_>>()?;
            let evaluations = sqlx::query(
                "SELECT e.* FROM evaluations e JOIN genomes g ON g.id = e.genome_id
                 WHERE g.run_id = ? AND g.generation = ?",
            )
            .bind(run_id)
            .bind(generation)
            .fetch_all(&self.pool)
            .await?
            .iter()
            .map(rows::evaluation_of)
            .collect::<Result<Vec<_>>>()?;
            let confirmed = sqlx::query(
                "SELECT e.genome_id, e.scenario_index, e.confirmed FROM evaluations e JOIN genomes g ON g.id = e.genome_id
                 WHERE g.run_id = ? AND g.generation = ? AND e.confirmed > 0",
            )
            .bind(run_id)
            .bind(generation)
            .fetch_all(&self.pool)
            .await?
            .iter()
            .map(|r| {
                Ok((
                    column(r, "evaluations", "genome_id")?,
                    column(r, "evaluations", "scenario_index")?,
                    column::<i64>(r, "evaluations", "confirmed")? >= 2,
                ))
            })
            .collect::<Result<Vec<_>>>()?;
            out.push(LoadedRun {
                run_id,
                campaign_id: column(&row, "runs", "campaign_id")?,
                config: rows::config_of(&row, run_id)?,
                status: rows::status_of(&row)?,
                generation,
                genomes,
                evaluations,
                confirmed,
                spot_check_secret: column(&row, "campaigns", "spot_check_secret")?,
                strategy_state: column(&row, "strategy_states", "state_json")?,
            });
        }
        Ok(out)
    }

    /// The running or paused runs started by another simulator version than this release's: (run, its
    /// status, its simulator version).
    pub async fn unfinished_of_other_simulators(&self) -> Result<Vec<(RunId, RunStatus, String)>> {
        let rows = sqlx::query(
            "SELECT id, status, sim_version FROM runs
             WHERE status IN ('running', 'paused') AND sim_version <> ? ORDER BY id",
        )
        .bind(evoadapt_sim::SIM_VERSION)
        .fetch_all(&self.pool)
        .await?;
        rows.iter()
            .map(|r| Ok((column(r, "runs", "id")?, rows::status_of(r)?, column(r, "runs", "sim_version")?)))
            .collect()
    }

    /// The client certificate subjects of quarantined workers.
    pub async fn quarantined_certificates(&self) -> Result<Vec<String>> {
        let rows = sqlx::query(
            "SELECT DISTINCT certificate_subject FROM quarantines WHERE certificate_subject IS NOT NULL ORDER BY 1",
        )
        .fetch_all(&self.pool)
        .await?;
        rows.iter().map(|r| column(r, "quarantines", "certificate_subject")).collect()
    }

    /// Every registered worker.
    pub async fn workers(&self) -> Result<Vec<StoredWorker>> {
        let rows = sqlx::query(
            "SELECT id, name, threads, protocol_version, sim_version, certificate_subject FROM workers ORDER BY id",
        )
        .fetch_all(&self.pool)
        .await?;
        rows.iter()
            .map(|r| {
                Ok(StoredWorker {
                    id: column(r, "workers", "id")?,
                    threads: column(r, "workers", "threads")?,
                    protocol_version: column(r, "workers", "protocol_version")?,
                    sim_version: column(r, "workers", "sim_version")?,
                    name: column(r, "workers", "name")?,
                    certificate_subject: column(r, "workers", "certificate_subject")?,
                })
            })
            .collect()
    }

    /// Every registered worker as the database knows it: no times or open leases, its first quarantine
    /// if any, and (with `count_results`) its stored results in all. Counting reads every evaluation:
    /// half a second on a run of a million.
    pub async fn worker_statuses(&self, count_results: bool) -> Result<Vec<WorkerStatus>> {
        let accepted =
            if count_results { "(SELECT COUNT(*) FROM evaluations e WHERE e.worker_id = w.id)" } else { "NULL" };
        let rows = sqlx::query(&format!(
            "SELECT w.id, w.name, w.threads, w.certificate_subject, {accepted} AS accepted,
                    q.genome_id AS quarantined_genome, q.scenario_index AS quarantined_scenario
             FROM workers w
             LEFT JOIN quarantines q ON q.id = (SELECT MIN(id) FROM quarantines WHERE worker_id = w.id)
             ORDER BY w.id"
        ))
        .fetch_all(&self.pool)
        .await?;
        rows.iter()
            .map(|r| {
                let genome: Option<GenomeId> = column(r, "quarantines", "quarantined_genome")?;
                let scenario: Option<u32> = column(r, "quarantines", "quarantined_scenario")?;
                let accepted: Option<i64> = column(r, "evaluations", "accepted")?;
                Ok(WorkerStatus {
                    id: column(r, "workers", "id")?,
                    name: column(r, "workers", "name")?,
                    threads: column(r, "workers", "threads")?,
                    certificate_subject: column(r, "workers", "certificate_subject")?,
                    last_seen_s: None,
                    registered_s: None,
                    leases: 0,
                    accepted: accepted.map(|n| n.max(0) as u64),
                    quarantined: genome
                        .zip(scenario)
                        .map(|(genome, scenario)| quarantine_reason(EvalKey { genome, scenario })),
                })
            })
            .collect()
    }

    /// Runs of one campaign, or of all when `campaign_id` is `None`, by id.
    pub async fn list_runs(&self, campaign_id: Option<i64>) -> Result<Vec<RunInfo>> {
        let rows = sqlx::query(&format!("{RUN_SELECT} WHERE (?1 IS NULL OR r.campaign_id = ?1) ORDER BY r.id"))
            .bind(campaign_id)
            .fetch_all(&self.pool)
            .await?;
        rows.iter().map(rows::run_of).collect()
    }

    /// One run.
    pub async fn get_run(&self, run_id: RunId) -> Result<RunInfo> {
        let row = sqlx::query(&format!("{RUN_SELECT} WHERE r.id = ?"))
            .bind(run_id)
            .fetch_optional(&self.pool)
            .await?
            .ok_or_else(|| CoordinatorError::NotFound(format!("no run with id {run_id}")))?;
        rows::run_of(&row)
    }

    /// Every campaign, by id.
    pub async fn list_campaigns(&self) -> Result<Vec<CampaignInfo>> {
        let rows = sqlx::query(
            "SELECT c.id, c.name, c.created_at, COUNT(r.id) AS runs,
                    COALESCE(SUM(r.status IN ('finished', 'cancelled', 'failed')), 0) AS ended_runs
             FROM campaigns c LEFT JOIN runs r ON r.campaign_id = c.id GROUP BY c.id ORDER BY c.id",
        )
        .fetch_all(&self.pool)
        .await?;
        rows.iter()
            .map(|r| {
                Ok(CampaignInfo {
                    campaign_id: column(r, "campaigns", "id")?,
                    name: column(r, "campaigns", "name")?,
                    created_at: column(r, "campaigns", "created_at")?,
                    runs: column(r, "runs", "runs")?,
                    ended_runs: column(r, "runs", "ended_runs")?,
                })
            })
            .collect()
    }

    /// Every campaign's id and stored specification (JSON), by id.
    pub async fn campaign_specs(&self) -> Result<Vec<(i64, String)>> {
        let rows = sqlx::query("SELECT id, spec_json FROM campaigns ORDER BY id").fetch_all(&self.pool).await?;
        rows.iter().map(|r| Ok((column(r, "campaigns", "id")?, column(r, "campaigns", "spec_json")?))).collect()
    }

    /// Results of quarantined workers that nobody confirmed in the run's completed generations: what may
    /// have steered its selection without being checked (empty when nothing is tainted).
    pub async fn audit(&self, run_id: RunId) -> Result<Vec<Tainted>> {
        Ok(self.audit_page(run_id, Page::ALL).await?.0)
    }

    /// One page of [`Store::audit`], and the offset of the next page if there is one.
    pub async fn audit_page(&self, run_id: RunId, page: Page) -> Result<(Vec<Tainted>, Option<u64>)> {
        self.get_run(run_id).await?;
        let rows = sqlx::query(
            "SELECT g.generation, e.genome_id, e.scenario_index, e.worker_id
             FROM evaluations e JOIN genomes g ON g.id = e.genome_id JOIN runs r ON r.id = g.run_id
             WHERE g.run_id = ? AND g.generation < r.generations_done AND e.confirmed = 0
               AND e.worker_id IN (SELECT worker_id FROM quarantines)
             ORDER BY g.generation, e.genome_id, e.scenario_index LIMIT ? OFFSET ?",
        )
        .bind(run_id)
        .bind(page.fetch())
        .bind(page.offset as i64)
        .fetch_all(&self.pool)
        .await?;
        let items = rows
            .iter()
            .map(|r| {
                Ok(Tainted {
                    generation: column(r, "genomes", "generation")?,
                    genome_id: column(r, "evaluations", "genome_id")?,
                    scenario_index: column(r, "evaluations", "scenario_index")?,
                    worker_id: column(r, "evaluations", "worker_id")?,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(page.split(items))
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
    pub async fn history(&self, run_id: RunId) -> Result<Vec<GenerationSummary>> {
        Ok(self.history_page(run_id, Page::ALL).await?.0)
    }

    /// One page of a run's generation summaries, and the offset of the next page if there is one.
    pub async fn history_page(&self, run_id: RunId, page: Page) -> Result<(Vec<GenerationSummary>, Option<u64>)> {
        self.get_run(run_id).await?;
        let rows = sqlx::query("SELECT * FROM generations WHERE run_id = ? ORDER BY generation LIMIT ? OFFSET ?")
            .bind(run_id)
            .bind(page.fetch())
            .bind(page.offset as i64)
            .fetch_all(&self.pool)
            .await?;
        let items = rows.iter().map(rows::generation_of).collect::<Result<Vec<_>>>()?;
        Ok(page.split(items))
    }

    /// The states a run's strategy stored, one per generation it made, by generation: (generation, the
    /// state as JSON). Empty for the GA and random search, which carry none.
    pub async fn strategy_states(&self, run_id: RunId) -> Result<Vec<(u32, String)>> {
        self.get_run(run_id).await?;
        let rows =
            sqlx::query("SELECT generation, state_json FROM strategy_states WHERE run_id = ? ORDER BY generation")
                .bind(run_id)
                .fetch_all(&self.pool)
                .await?;
        rows.iter()
            .map(|row| {
                Ok((column(row, "strategy_states", "generation")?, column(row, "strategy_states", "state_json")?))
            })
            .collect()
    }

    /// A genome and all its ancestors (recursive over both parents), latest generation first.
    pub async fn lineage(&self, genome_id: GenomeId) -> Result<Vec<GenomeRecord>> {
        Ok(self.lineage_page(genome_id, None, Page::ALL).await?.0)
    }

    /// One page of a genome's lineage — every ancestor, or (with `max_depth`) those at most that many
    /// generations of parents back — and the offset of the next page if there is one.
    pub async fn lineage_page(
        &self,
        genome_id: GenomeId,
        max_depth: Option<u32>,
        page: Page,
    ) -> Result<(Vec<GenomeRecord>, Option<u64>)> {
        // Without a bound, UNION over ids alone visits each ancestor once. With one, the depth is part of
        // the row, so an ancestor reachable along several paths is visited once per depth: at most
        // 2^(depth+1) rows, which the bound keeps small; `IN` below counts each genome once.
        let ancestors = match max_depth {
            None => {
                "ancestors(id) AS (
                     SELECT id FROM genomes WHERE id = ?1
                     UNION
                     SELECT p.id FROM ancestors a JOIN genomes c ON c.id = a.id
                     JOIN genomes p ON p.id = c.parent1 OR p.id = c.parent2
                 )"
            }
            Some(_) => {
                "ancestors(id, depth) AS (
                     SELECT id, 0 FROM genomes WHERE id = ?1
                     UNION
                     SELECT p.id, a.depth + 1 FROM ancestors a JOIN genomes c ON c.id = a.id
                     JOIN genomes p ON p.id = c.parent1 OR p.id = c.parent2
                     WHERE a.depth < ?4
                 )"
            }
        };
        let sql = format!(
            "WITH RECURSIVE {ancestors}
             {} WHERE g.id IN (SELECT id FROM ancestors)
             GROUP BY g.id ORDER BY g.generation DESC, g.idx LIMIT ?2 OFFSET ?3",
            *GENOME_SELECT
        );
        let mut query = sqlx::query(&sql).bind(genome_id).bind(page.fetch()).bind(page.offset as i64);
        if let Some(depth) = max_depth {
            query = query.bind(i64::from(depth));
        }
        let rows = query.fetch_all(&self.pool).await?;
        if rows.is_empty() && page.offset == 0 {
            return Err(CoordinatorError::NotFound(format!("no genome with id {genome_id}")));
        }
        let items = rows.iter().map(rows::genome_of).collect::<Result<Vec<_>>>()?;
        Ok(page.split(items))
    }

    /// The `limit` fittest evaluated genomes of a run (each genome once; elites are copies and count once
    /// per generation they appear in).
    pub async fn best_genomes(&self, run_id: RunId, limit: u32) -> Result<Vec<GenomeRecord>> {
        Ok(self.best_genomes_page(run_id, None, Page { offset: 0, size: limit.max(1) }).await?.0)
    }

    /// One page of a run's evaluated genomes — of every generation, or of one — by fitness descending
    /// (ties by id), and the offset of the next page if there is one.
    pub async fn best_genomes_page(
        &self,
        run_id: RunId,
        generation: Option<u32>,
        page: Page,
    ) -> Result<(Vec<GenomeRecord>, Option<u64>)> {
        self.get_run(run_id).await?;
        // The page's ids come first, sorted from the genomes alone; only they are joined with their
        // evaluations. (Grouping every genome of the run with its evaluations before sorting took 6.9 s on a
        // run of a million genomes, this 0.5 s. An index on (run_id, fitness DESC, id) would answer in
        // milliseconds but cost a quarter of the write throughput, since every genome's fitness is
        // written once into it: not taken.)
        // One generation's ids come from the (run_id, generation) index.
        let generation_filter = if generation.is_some() { "AND generation = ?4" } else { "" };
        let sql = format!(
            "{} WHERE g.id IN (SELECT id FROM genomes WHERE run_id = ?1 {generation_filter} AND fitness IS NOT NULL
                               ORDER BY fitness DESC, id LIMIT ?2 OFFSET ?3)
             GROUP BY g.id ORDER BY g.fitness DESC, g.id",
            *GENOME_SELECT
        );
        let mut query = sqlx::query(&sql).bind(run_id).bind(page.fetch()).bind(page.offset as i64);
        if let Some(generation) = generation {
            query = query.bind(i64::from(generation));
        }
        let rows = query.fetch_all(&self.pool).await?;
        let items = rows.iter().map(rows::genome_of).collect::<Result<Vec<_>>>()?;
        Ok(page.split(items))
    }

    /// A page of the first front of `generation` of a multi-objective run (default: its last complete
    /// generation), the ends first, then by crowding distance, ties by id; with the generation it is of.
    pub async fn front_page(&self, run_id: RunId, generation: Option<u32>, page: Page) -> Result<FrontPage> {
        let run = self.get_run(run_id).await?;
        let strategy = serde_json::from_str::<crate::campaign::RunConfig>(&run.config_json).map(|c| c.strategy);
        let objectives = match strategy {
            Ok(crate::campaign::StrategyConfig::Nsga2 { objectives, .. }) => objectives,
            other => {
                let name = other.as_ref().map_or("an earlier release's strategy", |s| s.name());
                return Err(CoordinatorError::FailedPrecondition(format!(
                    "run {run_id} searches with {name}, which ranks by one fitness and stores no fronts; `evoadapt \
                     front {run_id} --objectives …` computes one from its stored metrics"
                )));
            }
        };
        let generation = match generation {
            Some(g) if g < run.generations_done => g,
            Some(g) => {
                return Err(CoordinatorError::FailedPrecondition(format!(
                    "generation {g} of run {run_id} is not complete ({} of {} are)",
                    run.generations_done, run.generations
                )));
            }
            None => run.generations_done.checked_sub(1).ok_or_else(|| {
                CoordinatorError::FailedPrecondition(format!("run {run_id} has no complete generation yet"))
            })?,
        };
        // The page's ids from the fronts of the generation alone (a population's rows), then joined.
        let sql = format!(
            "{} WHERE g.id IN (SELECT f.genome_id FROM fronts f JOIN genomes m ON m.id = f.genome_id
                               WHERE m.run_id = ?1 AND m.generation = ?2 AND f.front = 0
                               ORDER BY f.crowding IS NOT NULL, f.crowding DESC, f.genome_id LIMIT ?3 OFFSET ?4)
             GROUP BY g.id ORDER BY f.crowding IS NOT NULL, f.crowding DESC, g.id",
            *GENOME_SELECT
        );
        let rows = sqlx::query(&sql)
            .bind(run_id)
            .bind(i64::from(generation))
            .bind(page.fetch())
            .bind(page.offset as i64)
            .fetch_all(&self.pool)
            .await?;
        let items = rows.iter().map(rows::genome_of).collect::<Result<Vec<_>>>()?;
        let (members, next) = page.split(items);
        Ok(FrontPage { generation, objectives, members, next })
    }

    /// Every genome of a run with lineage links, by id (for exports and exact comparisons).
    pub async fn genomes_of_run(&self, run_id: RunId) -> Result<Vec<GenomeRecord>> {
        self.get_run(run_id).await?;
        let rows = sqlx::query(&format!("{} WHERE g.run_id = ? GROUP BY g.id ORDER BY g.id", *GENOME_SELECT))
            .bind(run_id)
            .fetch_all(&self.pool)
            .await?;
        rows.iter().map(rows::genome_of).collect()
    }

    /// One genome.
    pub async fn genome(&self, genome_id: GenomeId) -> Result<GenomeRecord> {
        let row = sqlx::query(&format!("{} WHERE g.id = ? GROUP BY g.id", *GENOME_SELECT))
            .bind(genome_id)
            .fetch_optional(&self.pool)
            .await?
            .ok_or_else(|| CoordinatorError::NotFound(format!("no genome with id {genome_id}")))?;
        rows::genome_of(&row)
    }

    /// The stored metrics of one evaluation, if any.
    pub async fn evaluation_metrics(&self, key: EvalKey) -> Result<Option<Metrics>> {
        let row = sqlx::query("SELECT * FROM evaluations WHERE genome_id = ? AND scenario_index = ?")
            .bind(key.genome)
            .bind(key.scenario)
            .fetch_optional(&self.pool)
            .await?;
        row.as_ref().map(|r| rows::evaluation_of(r).map(|e| e.metrics)).transpose()
    }

    /// Every stored evaluation of a run's genomes, by genome and scenario index.
    pub async fn evaluations_of_run(&self, run_id: RunId) -> Result<Vec<EvaluationRow>> {
        Ok(self.evaluations_page(run_id, Page::ALL).await?.0.into_iter().map(|e| e.row).collect())
    }

    /// One page of a run's stored evaluations, by genome and scenario index, and the offset of the next
    /// page if there is one.
    pub async fn evaluations_page(&self, run_id: RunId, page: Page) -> Result<(Vec<StoredEvaluation>, Option<u64>)> {
        self.get_run(run_id).await?;
        // Genome ids start with their run's id (`GenomeId::new`), so the run's evaluations are one range of
        // the primary key.
        let (first, last) = (GenomeId::new(run_id, 0, 0), GenomeId::new(RunId(run_id.0 + 1), 0, 0));
        let rows = sqlx::query(
            "SELECT * FROM evaluations WHERE genome_id >= ? AND genome_id < ?
             ORDER BY genome_id, scenario_index LIMIT ? OFFSET ?",
        )
        .bind(first)
        .bind(last)
        .bind(page.fetch())
        .bind(page.offset as i64)
        .fetch_all(&self.pool)
        .await?;
        let items = rows
            .iter()
            .map(|r| {
                Ok(StoredEvaluation {
                    row: rows::evaluation_of(r)?,
                    confirmed: column::<i64>(r, "evaluations", "confirmed")? > 0,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(page.split(items))
    }

    /// One page of a run's validation evaluations (its candidates on its validation scenarios), by
    /// genome and scenario index, and the offset of the next page if there is one. Empty for a run that
    /// has not finished or was not validated.
    pub async fn validations_page(&self, run_id: RunId, page: Page) -> Result<(Vec<ValidationRow>, Option<u64>)> {
        self.get_run(run_id).await?;
        let rows = sqlx::query(
            "SELECT * FROM validations WHERE run_id = ? ORDER BY genome_id, scenario_index LIMIT ? OFFSET ?",
        )
        .bind(run_id)
        .bind(page.fetch())
        .bind(page.offset as i64)
        .fetch_all(&self.pool)
        .await?;
        let items = rows.iter().map(rows::validation_of).collect::<Result<Vec<_>>>()?;
        Ok(page.split(items))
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
        Ok((column(&row, "evaluations", "n")?, column(&row, "evaluations", "d")?))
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
        .bind(REUSED)
        .bind(campaign_id)
        .fetch_one(&self.pool)
        .await?;
        Ok((column(&row, "evaluations", "total")?, column(&row, "evaluations", "reused")?))
    }

    /// A campaign's runs (without configurations) and its evaluation counts. Without racing, every
    /// completed generation holds exactly population × K evaluations (one per genome and scenario,
    /// simulated or reused), so only the generation in progress is counted, over its range of genome
    /// ids: milliseconds on a campaign of millions of evaluations, where counting them all takes a large
    /// part of a second. A racing run's generations hold as many as its races took, so its evaluations
    /// are counted over the run's range, and its generations to come are estimated at population × K +
    /// `racing.top` × `racing.scenarios` (one wave).
    pub async fn campaign_progress(&self, campaign_id: i64) -> Result<CampaignProgress> {
        let mut runs = self.list_runs(Some(campaign_id)).await?;
        let (mut done, mut total) = (0u64, 0u64);
        for run in &mut runs {
            let config: RunConfig = serde_json::from_str(&run.config_json).map_err(|e| {
                CoordinatorError::Corrupt(format!("run {} has an unreadable configuration: {e}", run.run_id))
            })?;
            let per_generation = u64::from(config.ga.population) * u64::from(config.scenarios_per_genome);
            let generations_left = u64::from(config.ga.generations.saturating_sub(run.generations_done));
            let in_progress = if run.generations_done < config.ga.generations {
                self.evaluations_between(run.run_id, run.generations_done, run.generations_done + 1).await?
            } else {
                0
            };
            let completed = if config.racing.is_off() {
                per_generation * u64::from(run.generations_done)
            } else {
                self.evaluations_between(run.run_id, 0, run.generations_done).await?
            };
            let raced = u64::from(config.racing.top) * u64::from(config.racing.extra_scenarios());
            done += completed + in_progress;
            total += completed + ((per_generation + raced) * generations_left).max(in_progress);
            run.config_json = String::new();
        }
        Ok(CampaignProgress { runs, evaluations_done: done, evaluations_total: total })
    }

    /// Evaluations stored for a run's generations `from..to`, counted over their range of genome ids.
    async fn evaluations_between(&self, run_id: RunId, from: u32, to: u32) -> Result<u64> {
        let count: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM evaluations WHERE genome_id >= ? AND genome_id < ?")
            .bind(GenomeId::new(run_id, from, 0))
            .bind(GenomeId::new(run_id, to, 0))
            .fetch_one(&self.pool)
            .await?;
        Ok(count.max(0) as u64)
    }

    /// Number of recorded mismatching duplicates.
    pub async fn mismatch_count(&self) -> Result<i64> {
        Ok(sqlx::query_scalar("SELECT COUNT(*) FROM evaluation_errors").fetch_one(&self.pool).await?)
    }
}

const RUN_SELECT: &str = "SELECT r.*, (SELECT MAX(best_fitness) FROM generations WHERE run_id = r.id) AS best_fitness,
       (SELECT best_genome_id FROM generations WHERE run_id = r.id ORDER BY best_fitness DESC, generation LIMIT 1) AS best_genome_id
       FROM runs r";

/// A genome with the mean of each metric over its evaluations (`fitness` renamed `eval_fitness`, since the
/// genome has a `fitness` of its own), one of their stop reasons, and its front and crowding distance
/// when it has them.
static GENOME_SELECT: LazyLock<String> = LazyLock::new(|| {
    let means: Vec<String> = METRIC_NAMES
        .iter()
        .map(|m| format!("AVG(e.{m}) AS {}", if *m == "fitness" { "eval_fitness" } else { m }))
        .collect();
    format!(
        "SELECT g.*, COUNT(e.genome_id) AS evaluations, {}, MIN(e.stop) AS stop, f.front, f.crowding
         FROM genomes g LEFT JOIN evaluations e ON e.genome_id = g.id LEFT JOIN fronts f ON f.genome_id = g.id",
        means.join(", ")
    )
});
