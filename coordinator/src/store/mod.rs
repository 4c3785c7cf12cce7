//! The SQLite lineage store (sqlx).
//!
//! Schema: `migrations/` at the repository root, applied when the coordinator opens the file. Journal mode
//! WAL (readers never block the writer), `synchronous = FULL` (an acknowledged result survives power loss,
//! not just a process crash; the cost is one fsync per transaction, which batching amortizes).
//!
//! * [`Store`] — a pool of **read-only** connections: every query, from the coordinator and the command
//!   line alike ([`read`]);
//! * [`WriteConnection`] — the one read-write connection, which [`Store::open`] hands to the coordinator's
//!   writer task ([`writer`]); every write, campaign creation included, goes through it ([`write`]);
//! * [`rows`] — the one mapping between columns and domain records.

pub mod read;
pub mod rows;
pub mod write;
pub mod writer;

use std::path::Path;
use std::time::Duration;

use sqlx::sqlite::{
    SqliteConnectOptions, SqliteConnection, SqliteJournalMode, SqlitePool, SqlitePoolOptions, SqliteSynchronous,
};
use sqlx::{ConnectOptions, Connection};

pub use read::LoadedRun;
pub use write::{EvaluationRow, GenerationRows, NewGenome, NewRun, WriteConnection, WriteOp};
pub use writer::{NewCampaign, WriterHandle};

use crate::error::{CoordinatorError, Result};

static MIGRATOR: sqlx::migrate::Migrator = sqlx::migrate!("../migrations");

/// How long a statement waits for a lock another connection holds before it fails.
const BUSY_TIMEOUT: Duration = Duration::from_secs(10);

/// Read-only access to an evoadapt database.
#[derive(Debug, Clone)]
pub struct Store {
    pool: SqlitePool,
}

fn database_error(path: &Path, reason: impl std::fmt::Display) -> CoordinatorError {
    CoordinatorError::Database { path: path.display().to_string(), reason: reason.to_string() }
}

impl Store {
    /// Opens (creating if needed) a database for its one writer and applies migrations: the read-only
    /// store for queries and the write connection for the writer task. Only the coordinator calls this.
    pub(crate) async fn open(path: &Path) -> Result<(Store, WriteConnection)> {
        if path.exists() {
            // Look before touching: opening read-write would switch a foreign file to WAL mode.
            let mut conn = Self::read_only_options(path).connect().await.map_err(|e| database_error(path, e))?;
            let checked = check_foreign(&mut conn, path, true).await;
            let _ = conn.close().await;
            checked?;
        }
        let options = SqliteConnectOptions::new()
            .filename(path)
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            .synchronous(SqliteSynchronous::Full)
            .busy_timeout(BUSY_TIMEOUT)
            .foreign_keys(true);
        let mut conn: SqliteConnection = options.connect().await.map_err(|e| database_error(path, e))?;
        MIGRATOR.run(&mut conn).await?;
        let store = Self::open_read_only(path).await?;
        Ok((store, WriteConnection { conn, path: path.display().to_string() }))
    }

    /// Opens an existing evoadapt database read-only: queries, from the command line or a coordinator.
    pub async fn open_read_only(path: &Path) -> Result<Store> {
        if !path.exists() {
            return Err(database_error(path, "no such file"));
        }
        let pool = SqlitePoolOptions::new()
            .max_connections(4)
            .connect_with(Self::read_only_options(path))
            .await
            .map_err(|e| database_error(path, e))?;
        let mut conn = pool.acquire().await.map_err(|e| database_error(path, e))?;
        check_foreign(&mut conn, path, false).await?;
        drop(conn);
        Ok(Store { pool })
    }

    fn read_only_options(path: &Path) -> SqliteConnectOptions {
        SqliteConnectOptions::new().filename(path).read_only(true).busy_timeout(BUSY_TIMEOUT)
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
