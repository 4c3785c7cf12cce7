//! The SQLite lineage store (sqlx).
//!
//! Schema: `migrations/` at the repository root, applied when the coordinator opens the file. Journal mode
//! WAL (readers never block the writer), `synchronous = FULL` (an acknowledged result survives power loss,
//! not just a process crash; the cost is one fsync per transaction, which batching amortizes).
//!
//! * [`Store`] — a pool of **read-only** connections: every query, from the coordinator and the command
//!   line alike ([`read`]);
//! * [`WriteConnection`] — the one read-write connection, which `Store::open` (crate-private) hands to the coordinator's
//!   writer task ([`writer`]); every write, campaign creation included, goes through it ([`mod@write`]);
//! * [`rows`] — the one mapping between columns and domain records.

pub mod read;
pub mod rows;
pub mod write;
pub mod writer;

use std::path::{Path, PathBuf};
use std::time::Duration;

use sqlx::sqlite::{
    SqliteConnectOptions, SqliteConnection, SqliteJournalMode, SqlitePool, SqlitePoolOptions, SqliteSynchronous,
};
use sqlx::{ConnectOptions, Connection};

pub use read::{CampaignInfo, FrontPage, LoadedRun, Page, StoredEvaluation, Tainted};
pub use rows::{EvaluationRow, ValidationRow};
pub use write::{GenerationRows, NewGenome, NewRun, WriteConnection, WriteOp};
pub use writer::{NewCampaign, WriterHandle};

use crate::error::{CoordinatorError, Result};

static MIGRATOR: sqlx::migrate::Migrator = sqlx::migrate!("../migrations");

/// How long a statement waits for a lock another connection holds before it fails.
const BUSY_TIMEOUT: Duration = Duration::from_secs(10);

/// Read-only access to an evoadapt database.
#[derive(Debug, Clone)]
pub struct Store {
    pub(crate) pool: SqlitePool,
}

fn database_error(path: &Path, reason: impl std::fmt::Display) -> CoordinatorError {
    CoordinatorError::Database { path: path.display().to_string(), reason: reason.to_string() }
}

impl Store {
    /// Opens (creating if needed) a database for its one writer and applies migrations: the read-only
    /// store for queries and the write connection for the writer task. Only the coordinator calls this.
    pub(crate) async fn open(path: &Path) -> Result<(Store, WriteConnection)> {
        let (store, connection, _upgrade) = Self::open_for_writing(path).await?;
        Ok((store, connection))
    }

    /// [`Store::open`], also saying whether the file was upgraded from an older schema.
    async fn open_for_writing(path: &Path) -> Result<(Store, WriteConnection, Option<Upgrade>)> {
        if path.is_dir() {
            return Err(database_error(path, "a directory, not a database file"));
        }
        if unwritable_directory(path) {
            return Err(database_error(
                path,
                "its directory cannot be written (a read-only medium, or no permission), and a coordinator \
                 creates files beside the database (`-wal`, `-shm`, `-lock`); queries such as `evoadapt runs --db` \
                 only read",
            ));
        }
        let existed = path.exists();
        if existed {
            // Look before touching: opening read-write would switch a foreign file to WAL mode, and
            // migrating would change a file a newer release wrote.
            let mut conn = Self::read_only_options(path).connect().await.map_err(|e| opening_error(path, e))?;
            let checked = async {
                check_foreign(&mut conn, path, true).await?;
                if let SchemaState::Newer { schema } = schema_state(&mut conn).await? {
                    return Err(database_error(path, newer_schema(schema)));
                }
                Ok(())
            }
            .await;
            let _ = conn.close().await;
            checked?;
            if std::fs::metadata(path).map_err(|e| database_error(path, e))?.permissions().readonly() {
                return Err(database_error(
                    path,
                    "the file is read-only, and a coordinator must write it (queries such as `evoadapt runs --db` only read)",
                ));
            }
        }
        // Taken before the schema is touched, so migrations too run under the one writer's lock.
        let lock = WriterLock::acquire(path)?;
        let options = SqliteConnectOptions::new()
            .filename(path)
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            .synchronous(SqliteSynchronous::Full)
            .busy_timeout(BUSY_TIMEOUT)
            .foreign_keys(false);
        let mut conn: SqliteConnection = options.connect().await.map_err(|e| opening_error(path, e))?;
        let upgrade = if existed { back_up_before_migrating(&mut conn, path).await? } else { None };
        migrate(&mut conn).await?;
        check_shape(&mut conn, path).await?;
        // The schema was just checked on the write connection: the readers need not check it again.
        let store = Self::connect_read_only(path).await?;
        Ok((store, WriteConnection { conn, path: path.display().to_string(), _lock: lock }, upgrade))
    }

    /// Opens an existing evoadapt database read-only: queries, from the command line or a coordinator.
    pub async fn open_read_only(path: &Path) -> Result<Store> {
        if !path.exists() {
            return Err(database_error(path, "no such file"));
        }
        if path.is_dir() {
            return Err(database_error(path, "a directory, not a database file"));
        }
        let store = Self::connect_read_only(path).await?;
        let mut conn = store.pool.acquire().await.map_err(|e| opening_error(path, e))?;
        match schema_state(&mut conn).await? {
            SchemaState::Current => check_shape(&mut conn, path).await?,
            SchemaState::Older { schema } => {
                return Err(database_error(
                    path,
                    format!(
                        "written by an older evoadapt (schema {schema}; this release reads schema {}): open it once \
                         with `evoadapt migrate {}`, which upgrades it and keeps a copy of the file as it was",
                        newest_schema(),
                        path.display()
                    ),
                ));
            }
            SchemaState::Newer { schema } => return Err(database_error(path, newer_schema(schema))),
        }
        drop(conn);
        Ok(store)
    }

    /// The read-only pool of an existing file that is SQLite and holds evoadapt's tables.
    async fn connect_read_only(path: &Path) -> Result<Store> {
        let pool = match Self::read_only_pool(path, false).await {
            Ok(pool) => pool,
            // SQLite reads a WAL database through its `-shm` index, which it must be able to create
            // beside the file: on a read-only medium (or in a directory this user may not write) that
            // fails. Nobody can be writing such a file either, so it is read as immutable, without the
            // index. A failure there is reported as the first one.
            Err(first) if unwritable_directory(path) => {
                Self::read_only_pool(path, true).await.map_err(|_| opening_error(path, first))?
            }
            Err(e) => return Err(opening_error(path, e)),
        };
        let mut conn = pool.acquire().await.map_err(|e| opening_error(path, e))?;
        check_foreign(&mut conn, path, false).await?;
        drop(conn);
        Ok(Store { pool })
    }

    /// A pool of read-only connections that has read the file once (the first read is where SQLite
    /// opens the WAL index, and where a file that is not SQLite is found out).
    async fn read_only_pool(path: &Path, immutable: bool) -> std::result::Result<SqlitePool, sqlx::Error> {
        let pool = SqlitePoolOptions::new()
            .max_connections(4)
            .connect_with(Self::read_only_options(path).immutable(immutable))
            .await?;
        sqlx::query("SELECT COUNT(*) FROM sqlite_master").execute(&pool).await?;
        Ok(pool)
    }

    fn read_only_options(path: &Path) -> SqliteConnectOptions {
        SqliteConnectOptions::new().filename(path).read_only(true).busy_timeout(BUSY_TIMEOUT)
    }
}

/// A file upgraded to this release's schema.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Upgrade {
    /// The schema it had.
    pub from_schema: i64,
    /// The schema it has now.
    pub to_schema: i64,
    /// The copy of the file as it was.
    pub backup: PathBuf,
}

/// `evoadapt migrate`: upgrades a database to this release's schema, keeping a copy as it was (see
/// `back_up_before_migrating`), under the one-writer lock; `None` when it already had this schema.
pub async fn migrate_file(path: &Path) -> Result<Option<Upgrade>> {
    if !path.exists() {
        return Err(database_error(path, "no such file"));
    }
    let (store, connection, upgrade) = Store::open_for_writing(path).await?;
    connection.close().await?;
    store.pool.close().await;
    Ok(upgrade)
}

/// The newest schema this release knows: its last migration's version.
pub fn newest_schema() -> i64 {
    MIGRATOR.iter().map(|m| m.version).max().unwrap_or(0)
}

fn newer_schema(schema: i64) -> String {
    format!(
        "written by a newer evoadapt (schema {schema}; this release knows schema {} at most): use that release",
        newest_schema()
    )
}

/// Where a file's schema stands against this release's migrations.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum SchemaState {
    /// Every migration of this release is applied, and no other.
    Current,
    /// Some of this release's migrations are not applied yet (`schema` is the newest applied).
    Older { schema: i64 },
    /// A migration this release does not know is applied (`schema` is the newest applied).
    Newer { schema: i64 },
}

async fn schema_state(conn: &mut SqliteConnection) -> Result<SchemaState> {
    let tracked: i64 =
        sqlx::query_scalar("SELECT COUNT(*) FROM sqlite_master WHERE type = 'table' AND name = '_sqlx_migrations'")
            .fetch_one(&mut *conn)
            .await?;
    if tracked == 0 {
        return Ok(SchemaState::Older { schema: 0 });
    }
    let applied: Vec<i64> =
        sqlx::query_scalar("SELECT version FROM _sqlx_migrations WHERE success").fetch_all(&mut *conn).await?;
    let schema = applied.iter().max().copied().unwrap_or(0);
    Ok(if applied.iter().any(|v| MIGRATOR.iter().all(|m| m.version != *v)) {
        SchemaState::Newer { schema }
    } else if MIGRATOR.iter().any(|m| !applied.contains(&m.version)) {
        SchemaState::Older { schema }
    } else {
        SchemaState::Current
    })
}

/// Refuses a file of the current schema version that lacks a table or column the schema has (a
/// hand-edited or damaged file), naming what is missing, before any query meets it as a raw SQL error.
/// The expected shape is what the migrations build in an empty in-memory database.
async fn check_shape(conn: &mut SqliteConnection, path: &Path) -> Result<()> {
    const SHAPE: &str = "SELECT m.name, c.name FROM sqlite_master m JOIN pragma_table_info(m.name) c
                         WHERE m.type = 'table' AND m.name NOT LIKE 'sqlite_%' ORDER BY m.name, c.cid";
    let mut reference = SqliteConnectOptions::new().in_memory(true).connect().await?;
    MIGRATOR.run_direct(&mut reference).await?;
    let expected: Vec<(String, String)> = sqlx::query_as(SHAPE).fetch_all(&mut reference).await?;
    let _ = reference.close().await;
    let actual: std::collections::HashSet<(String, String)> =
        sqlx::query_as(SHAPE).fetch_all(&mut *conn).await?.into_iter().collect();
    let tables: std::collections::HashSet<&str> = actual.iter().map(|(t, _)| t.as_str()).collect();
    match expected.iter().find(|column| !actual.contains(*column)) {
        None => Ok(()),
        Some((table, column)) => Err(database_error(
            path,
            if tables.contains(table.as_str()) {
                format!("its table {table} has no column {column}, which schema {} has", newest_schema())
            } else {
                format!("it has no table {table}, which schema {} has", newest_schema())
            } + ": a hand-edited or damaged file (restore it from a backup)",
        )),
    }
}

/// Whether `path`'s directory refuses new files (a read-only medium or mount, or no write permission).
fn unwritable_directory(path: &Path) -> bool {
    let dir = match path.parent() {
        Some(dir) if !dir.as_os_str().is_empty() => dir,
        _ => Path::new("."),
    };
    // Only trying tells: permission bits say nothing of a read-only mount, nor of root.
    let probe = dir.join(format!(".evoadapt-probe-{}", std::process::id()));
    match std::fs::OpenOptions::new().write(true).create_new(true).open(&probe) {
        Ok(_) => {
            let _ = std::fs::remove_file(&probe);
            false
        }
        Err(e) => e.kind() != std::io::ErrorKind::NotFound && e.kind() != std::io::ErrorKind::AlreadyExists,
    }
}

/// An error opening a file, in words: SQLite answers a file it may not read with messages that do not
/// say so.
fn opening_error(path: &Path, error: sqlx::Error) -> CoordinatorError {
    let cause = crate::error::sql_cause(&error);
    let reason = if cause.contains("not a database") {
        format!("not a SQLite database ({cause})")
    } else if path.exists() && std::fs::File::open(path).is_err() {
        format!("cannot read the file (permission denied; {cause})")
    } else if unwritable_directory(path) {
        format!("cannot open it ({cause}); its directory cannot be written, which a coordinator needs")
    } else {
        cause
    };
    database_error(path, reason)
}

/// Before migrations change an existing file, copies it beside itself as `FILE.pre-schema-N.db` (N the
/// newest schema version, `-2`, `-3`… appended if that name is taken) with `VACUUM INTO`, a consistent
/// copy taken inside SQLite, and says so: the release that wrote the file can go on reading the copy
/// (once migrated, an older release refuses the file). The log says where the copy is.
async fn back_up_before_migrating(conn: &mut SqliteConnection, path: &Path) -> Result<Option<Upgrade>> {
    // An empty file (schema 0) holds nothing to keep.
    let SchemaState::Older { schema: from @ 1.. } = schema_state(conn).await? else {
        return Ok(None);
    };
    let newest = newest_schema();
    let backup = (1..)
        .map(|n| {
            let mut name = path.as_os_str().to_owned();
            name.push(if n == 1 { format!(".pre-schema-{newest}.db") } else { format!(".pre-schema-{newest}-{n}.db") });
            PathBuf::from(name)
        })
        .find(|candidate| !candidate.exists())
        .unwrap_or_else(|| path.with_extension("pre-schema.db"));
    sqlx::query("VACUUM INTO ?").bind(backup.to_string_lossy().into_owned()).execute(&mut *conn).await.map_err(
        |e| database_error(path, format!("cannot copy it to {} before upgrading it: {e}", backup.display())),
    )?;
    tracing::warn!(
        db = %path.display(),
        backup = %backup.display(),
        "the database was written by an older evoadapt (schema {from}); upgrading it to schema {newest}, the file as it was is kept as the backup"
    );
    Ok(Some(Upgrade { from_schema: from, to_schema: newest, backup }))
}

/// Applies the migrations with foreign-key enforcement off, as SQLite's procedure for rebuilding a table
/// that others reference requires (a transaction cannot switch it), then checks every reference and turns
/// enforcement on for the writer's whole life.
async fn migrate(conn: &mut SqliteConnection) -> Result<()> {
    MIGRATOR.run_direct(&mut *conn).await?;
    let dangling: Vec<(String,)> =
        sqlx::query_as("SELECT \"table\" FROM pragma_foreign_key_check").fetch_all(&mut *conn).await?;
    if let Some((table,)) = dangling.first() {
        return Err(CoordinatorError::Corrupt(format!(
            "{} rows refer to rows that do not exist (first in table {table}); `PRAGMA foreign_key_check` lists them",
            dangling.len()
        )));
    }
    sqlx::query("PRAGMA foreign_keys = ON").execute(&mut *conn).await?;
    Ok(())
}

/// The lock file beside a database (`evoadapt.db-lock`, named like SQLite's own `-wal` and `-shm`).
pub fn lock_path(db: &Path) -> PathBuf {
    let mut name = db.as_os_str().to_owned();
    name.push("-lock");
    PathBuf::from(name)
}

/// The one-writer lock: an exclusive advisory lock (`flock`) on the database's lock file, held by the
/// write connection for as long as it lives. The operating system releases it when the process ends, even
/// by SIGKILL, so a crashed coordinator never leaves a stale lock. The file's text names the owner, for the
/// error a second writer gets; readers (queries, `sqlite3`) never take it.
#[derive(Debug)]
pub(crate) struct WriterLock {
    _file: std::fs::File,
}

impl WriterLock {
    fn acquire(db: &Path) -> Result<WriterLock> {
        let path = lock_path(db);
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(|e| database_error(db, format!("cannot create its lock file {}: {e}", path.display())))?;
        match file.try_lock() {
            Ok(()) => {}
            Err(std::fs::TryLockError::WouldBlock) => {
                let owner = std::fs::read_to_string(&path).unwrap_or_default();
                let owner =
                    if owner.trim().is_empty() { "another process".to_owned() } else { owner.trim().to_owned() };
                return Err(database_error(
                    db,
                    format!(
                        "in use by {owner}; only one coordinator or `evolve` may write a database (queries read it \
                         at any time; to write, stop that process or use another file)"
                    ),
                ));
            }
            Err(std::fs::TryLockError::Error(e)) => {
                return Err(database_error(db, format!("cannot lock {}: {e}", path.display())));
            }
        }
        record_owner(db, &format!("pid {}", std::process::id()));
        Ok(WriterLock { _file: file })
    }
}

/// Describes the lock's owner in its file (best effort: the lock, not the text, is what excludes).
pub(crate) fn record_owner(db: &Path, owner: &str) {
    if let Err(e) = std::fs::write(lock_path(db), format!("{owner}\n")) {
        tracing::warn!(error = %e, "cannot describe the database's owner in its lock file");
    }
}

/// Refuses files that are not SQLite or hold another program's tables.
async fn check_foreign(conn: &mut SqliteConnection, path: &Path, allow_empty: bool) -> Result<()> {
    let tables: Vec<String> = sqlx::query_scalar("SELECT name FROM sqlite_master WHERE type = 'table'")
        .fetch_all(&mut *conn)
        .await
        .map_err(|e| database_error(path, format!("not a SQLite database ({e})")))?;
    let ours = tables.iter().any(|t| t == "runs") && tables.iter().any(|t| t == "_sqlx_migrations");
    // For the coordinator an empty file is a new database, not a foreign one.
    if ours || (allow_empty && tables.is_empty()) {
        Ok(())
    } else {
        Err(database_error(path, "not an evoadapt database (it holds no evoadapt schema)"))
    }
}

#[cfg(test)]
mod tests {
    use evoadapt_sim::{GENE_NAMES, METRIC_NAMES};

    use super::*;

    async fn columns(store: &Store, table: &str) -> Vec<String> {
        sqlx::query_scalar(&format!("SELECT name FROM pragma_table_info('{table}') ORDER BY cid"))
            .fetch_all(&store.pool)
            .await
            .expect("table info")
    }

    #[tokio::test]
    async fn the_schema_has_the_genes_in_canonical_order_and_every_metric() {
        let dir = tempfile::tempdir().expect("tempdir");
        let (store, _writer) = Store::open(&dir.path().join("a.db")).await.expect("open");
        let genomes = columns(&store, "genomes").await;
        let first = genomes.iter().position(|c| c == GENE_NAMES[0]).expect("gene columns");
        assert_eq!(genomes[first..first + 9], GENE_NAMES.map(String::from), "migration and GENE_NAMES agree");
        let evaluations = columns(&store, "evaluations").await;
        for name in METRIC_NAMES.iter().chain(&["stop"]) {
            assert!(evaluations.iter().any(|c| c == name), "evaluations.{name}");
        }
    }

    #[tokio::test]
    async fn a_database_of_the_schema_before_failed_runs_is_upgraded_with_its_rows_and_references() {
        let dir = tempfile::tempdir().expect("tempdir");
        let db = dir.path().join("a.db");
        // The schema as the two earlier migrations left it, with a campaign, a run and a genome in it.
        let earlier = dir.path().join("earlier");
        std::fs::create_dir(&earlier).expect("dir");
        for name in ["0001_lineage.sql", "0002_quarantines.sql"] {
            std::fs::copy(Path::new(env!("CARGO_MANIFEST_DIR")).join("../migrations").join(name), earlier.join(name))
                .expect("copy");
        }
        {
            let options = SqliteConnectOptions::new().filename(&db).create_if_missing(true).foreign_keys(true);
            let mut conn = options.connect().await.expect("connect");
            sqlx::migrate::Migrator::new(earlier.as_path())
                .await
                .expect("migrator")
                .run(&mut conn)
                .await
                .expect("migrate");
            sqlx::query(
                "INSERT INTO campaigns (id, name, spec_json) VALUES (1, 'c', '{}');
                 INSERT INTO runs (id, campaign_id, seed, path_index, variant_index, config_json, sim_version, status)
                 VALUES (1, 1, 9, 0, 0, '{}', 's', 'finished');
                 INSERT INTO genomes (id, run_id, generation, idx, w_v, w_omega, o_v, o_omega, l_b, l_min, l_max, w_l, o_l, operator)
                 VALUES (5, 1, 0, 0, 0, 0, 0, 0, 1, 1, 1, 0, 0, 'init');",
            )
            .execute(&mut conn)
            .await
            .expect("rows");
            conn.close().await.expect("close");
        }
        let (store, mut writer) = Store::open(&db).await.expect("upgraded");
        // The file as the older release left it is kept beside it, readable by that release's schema.
        let newest = MIGRATOR.iter().map(|m| m.version).max().expect("migrations");
        let backup = dir.path().join(format!("a.db.pre-schema-{newest}.db"));
        let mut old =
            SqliteConnectOptions::new().filename(&backup).read_only(true).connect().await.expect("the backup");
        let columns: Vec<String> = sqlx::query_scalar("SELECT name FROM pragma_table_info('runs')")
            .fetch_all(&mut old)
            .await
            .expect("columns");
        assert!(!columns.contains(&"failure".to_owned()), "the backup has the old schema: {columns:?}");
        let kept: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM genomes").fetch_one(&mut old).await.expect("genomes");
        assert_eq!(kept, 1, "and the old rows");
        let (seed, status, failure): (i64, String, Option<String>) =
            sqlx::query_as("SELECT seed, status, failure FROM runs WHERE id = 1")
                .fetch_one(&store.pool)
                .await
                .expect("run");
        assert_eq!((seed, status.as_str(), failure), (9, "finished", None), "the run's row survives the rebuild");
        sqlx::query("UPDATE runs SET status = 'failed', failure = 'why' WHERE id = 1")
            .execute(&mut writer.conn)
            .await
            .expect("the new status is allowed");
        let dangling = sqlx::query("INSERT INTO genomes (id, run_id, generation, idx, w_v, w_omega, o_v, o_omega, l_b, l_min, l_max, w_l, o_l, operator)
                 VALUES (6, 99, 0, 1, 0, 0, 0, 0, 1, 1, 1, 0, 0, 'init')")
            .execute(&mut writer.conn)
            .await;
        assert!(dangling.expect_err("references are enforced again").to_string().contains("FOREIGN KEY"));
        drop((store, writer));
        let _reopened = Store::open(&db).await.expect("reopened");
        let backups = std::fs::read_dir(dir.path())
            .expect("dir")
            .filter(|e| e.as_ref().is_ok_and(|e| e.file_name().to_string_lossy().contains(".pre-schema-")))
            .count();
        assert_eq!(backups, 1, "a file already of the newest schema is not copied again");
    }

    #[tokio::test]
    async fn the_periodic_checkpoint_never_waits_for_a_reader() {
        let dir = tempfile::tempdir().expect("tempdir");
        let db = dir.path().join("a.db");
        let (_store, mut writer) = Store::open(&db).await.expect("open");
        sqlx::query("INSERT INTO campaigns (name, spec_json) VALUES ('x', '{}')")
            .execute(&mut writer.conn)
            .await
            .expect("insert");
        // An outside reader holds a snapshot that needs the WAL (as a `sqlite3` shell in a transaction).
        let mut reader = Store::read_only_options(&db).connect().await.expect("reader");
        sqlx::query("BEGIN").execute(&mut reader).await.expect("begin");
        let _: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM campaigns").fetch_one(&mut reader).await.expect("read");
        sqlx::query("INSERT INTO campaigns (name, spec_json) VALUES ('y', '{}')")
            .execute(&mut writer.conn)
            .await
            .expect("insert");
        let started = std::time::Instant::now();
        writer.checkpoint_passive().await.expect("checkpoint");
        assert!(started.elapsed() < BUSY_TIMEOUT / 4, "waited {:?} for the reader", started.elapsed());
        sqlx::query("COMMIT").execute(&mut reader).await.expect("commit");
    }

    #[tokio::test]
    async fn the_store_cannot_write_and_a_second_open_for_reading_works_beside_the_writer() {
        let dir = tempfile::tempdir().expect("tempdir");
        let db = dir.path().join("a.db");
        let (store, _writer) = Store::open(&db).await.expect("open");
        assert_eq!(std::fs::read_dir(dir.path()).expect("dir").count(), 4, "a new file, -wal, -shm, -lock: no backup");
        let refused =
            sqlx::query("INSERT INTO campaigns (name, spec_json) VALUES ('x', '{}')").execute(&store.pool).await;
        assert!(refused.expect_err("read-only").to_string().contains("readonly"));
        let reader = Store::open_read_only(&db).await.expect("a reader beside the writer");
        assert!(reader.list_runs(None).await.expect("runs").is_empty());
    }

    #[tokio::test]
    async fn a_value_that_does_not_decode_is_an_error_naming_its_column_not_a_panic() {
        let dir = tempfile::tempdir().expect("tempdir");
        let db = dir.path().join("a.db");
        let (store, mut writer) = Store::open(&db).await.expect("open");
        sqlx::query(&format!(
            "INSERT INTO campaigns (id, name, spec_json) VALUES (1, 'c', '{{}}');
             INSERT INTO runs (id, campaign_id, seed, path_index, variant_index, config_json, sim_version, status)
             VALUES (1, 1, 1, 0, 0, '{{}}', '{}', 'running');",
            evoadapt_sim::SIM_VERSION
        ))
        .execute(&mut writer.conn)
        .await
        .expect("insert");
        let unreadable = store.list_runs(None).await.expect_err("config_json is not a RunConfig");
        assert!(matches!(&unreadable, CoordinatorError::Corrupt(m) if m.contains("run 1")), "{unreadable}");
        sqlx::query("UPDATE runs SET generations_done = 'x'").execute(&mut writer.conn).await.expect("update");
        let error = store.load_unfinished().await.expect_err("generations_done is text");
        assert!(matches!(&error, CoordinatorError::Corrupt(m) if m.starts_with("runs.generations_done")), "{error}");
    }

    #[tokio::test]
    async fn foreign_and_missing_files_are_refused() {
        let dir = tempfile::tempdir().expect("tempdir");
        let missing = Store::open_read_only(&dir.path().join("none.db")).await.expect_err("missing");
        assert!(missing.to_string().ends_with("no such file"), "{missing}");
        let text = dir.path().join("notes.txt");
        std::fs::write(&text, "not a database at all, but long enough to be read as one's header").expect("write");
        assert!(Store::open(&text).await.expect_err("foreign").to_string().contains("not a SQLite database"));
    }

    #[tokio::test]
    async fn a_second_writer_is_refused_naming_the_first_and_readers_still_read() {
        let dir = tempfile::tempdir().expect("tempdir");
        let db = dir.path().join("a.db");
        let first = Store::open(&db).await.expect("the first writer");
        let second = Store::open(&db).await.expect_err("a second writer");
        let message = second.to_string();
        assert!(message.contains(&format!("in use by pid {}", std::process::id())), "{message}");
        Store::open_read_only(&db).await.expect("a reader").list_runs(None).await.expect("reads");
        drop(first);
        Store::open(&db).await.expect("free again once the first writer is gone");
    }

    #[tokio::test]
    async fn a_file_without_write_permission_is_called_read_only() {
        let dir = tempfile::tempdir().expect("tempdir");
        let db = dir.path().join("a.db");
        drop(Store::open(&db).await.expect("create"));
        let mut permissions = std::fs::metadata(&db).expect("metadata").permissions();
        permissions.set_readonly(true);
        std::fs::set_permissions(&db, permissions).expect("chmod");
        let error = Store::open(&db).await.expect_err("read-only").to_string();
        assert!(error.contains("the file is read-only"), "{error}");
    }
}
