//! The coordinator's error type and its one mapping to `tonic::Status`.

/// Everything the coordinator can refuse or fail at.
#[derive(Debug, thiserror::Error)]
pub enum CoordinatorError {
    /// A request field is missing or invalid.
    #[error("{0}")]
    InvalidArgument(String),
    /// A campaign configuration is invalid.
    #[error("invalid campaign: {0}")]
    InvalidConfig(String),
    /// An id names nothing.
    #[error("{0}")]
    NotFound(String),
    /// The caller did not prove who it is (a worker's session secret is wrong or from an earlier
    /// coordinator).
    #[error("{0}")]
    Unauthenticated(String),
    /// The caller is not allowed to act on this object (e.g. another worker's lease).
    #[error("{0}")]
    PermissionDenied(String),
    /// A limit on what the coordinator holds was reached (registered workers, ...).
    #[error("{0}")]
    ResourceExhausted(String),
    /// The request cannot be served in the current state (versions differ, run finished, ...).
    #[error("{0}")]
    FailedPrecondition(String),
    /// The database file is not an evoadapt database or cannot be opened.
    #[error("database {path}: {reason}")]
    Database {
        /// The file.
        path: String,
        /// What went wrong.
        reason: String,
    },
    /// The database holds a value evoadapt cannot read (a hand-edited, damaged or foreign file); the
    /// message names the table and column.
    #[error("the database holds an unreadable value: {0}")]
    Corrupt(String),
    /// A query failed.
    #[error("database error: {}", sql_cause(.0))]
    Sql(#[from] sqlx::Error),
    /// Applying migrations failed.
    #[error("database migration failed: {0}")]
    Migrate(#[from] sqlx::migrate::MigrateError),
    /// A database write failed and the coordinator stopped (crash-only): restart it once the cause is
    /// fixed, and it continues from what was committed.
    #[error("{0}; the coordinator stopped (restart it once the cause is fixed: it continues from what was committed)")]
    WriteFailed(String),
    /// The server could not start or stopped with an error.
    #[error("server error: {0}")]
    Server(String),
}

/// The cause of a sqlx error in a few words: SQLite's own message rather than sqlx's wrapping of it.
pub(crate) fn sql_cause(error: &sqlx::Error) -> String {
    match error {
        sqlx::Error::Database(e) => e.message().to_owned(),
        sqlx::Error::Io(e) => e.to_string(),
        other => other.to_string(),
    }
}

/// Shorthand for results of this crate.
pub type Result<T> = std::result::Result<T, CoordinatorError>;

impl From<CoordinatorError> for tonic::Status {
    fn from(error: CoordinatorError) -> Self {
        use CoordinatorError as E;
        let message = error.to_string();
        match error {
            E::InvalidArgument(_) | E::InvalidConfig(_) => tonic::Status::invalid_argument(message),
            E::NotFound(_) => tonic::Status::not_found(message),
            E::PermissionDenied(_) => tonic::Status::permission_denied(message),
            E::Unauthenticated(_) => tonic::Status::unauthenticated(message),
            E::FailedPrecondition(_) => tonic::Status::failed_precondition(message),
            E::ResourceExhausted(_) => tonic::Status::resource_exhausted(message),
            E::Corrupt(_) => {
                tracing::error!(%message, "unreadable database value");
                tonic::Status::data_loss(message)
            }
            E::Database { .. } | E::Sql(_) | E::Migrate(_) | E::Server(_) | E::WriteFailed(_) => {
                tracing::error!(%message, "internal error");
                tonic::Status::internal(message)
            }
        }
    }
}
