//! The command line's error type and the one mapping from any error to the documented exit codes.
//!
//! | code | [`ExitKind`] | meaning |
//! |---|---|---|
//! | 0 | — | success (also when the reader of standard output went away, as after `evoadapt runs \| head`) |
//! | 1 | [`ExitKind::Failure`] | runtime failure: a bug, an I/O failure, a database that failed while in use |
//! | 2 | — | usage error: unknown flag or subcommand (clap reports it and exits before anything runs) |
//! | 3 | [`ExitKind::BadInput`] | invalid input: bad campaign, configuration or file, unknown id, request refused |
//! | 4 | [`ExitKind::Unavailable`] | coordinator unreachable; database missing, not an evoadapt database, or holding a value that cannot be read |
//! | 5 | [`ExitKind::StorageFailed`] | a database write failed (disk full, read-only file, lock held elsewhere) and the coordinator stopped |
//!
//! Library errors carry their own kind ([`CoordinatorError`], [`WorkerError`], [`SimError`], gRPC status
//! codes); errors the command line raises itself are [`CliError`]s that name their kind.

use evoadapt_coordinator::CoordinatorError;
use evoadapt_sim::SimError;
use evoadapt_worker::WorkerError;

/// What kind of failure ended the command, which decides its exit code.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ExitKind {
    /// Standard output was closed by its reader: end quietly with success, as tools do on SIGPIPE.
    ReaderGone,
    /// A runtime failure (exit 1).
    Failure,
    /// Invalid input (exit 3).
    BadInput,
    /// Something needed is unreachable or missing (exit 4).
    Unavailable,
    /// A database write failed and the coordinator stopped (exit 5); a supervisor should restart it once
    /// the cause is fixed.
    StorageFailed,
}

impl ExitKind {
    /// The process exit code.
    pub fn code(self) -> u8 {
        match self {
            ExitKind::ReaderGone => 0,
            ExitKind::Failure => 1,
            ExitKind::BadInput => 3,
            ExitKind::Unavailable => 4,
            ExitKind::StorageFailed => 5,
        }
    }
}

/// An error the command line raises itself, with the kind that decides its exit code.
#[derive(Debug, thiserror::Error)]
#[error("{message}")]
pub struct CliError {
    kind: ExitKind,
    message: String,
}

impl CliError {
    /// Invalid input (exit 3).
    pub fn bad_input(message: impl Into<String>) -> Self {
        Self { kind: ExitKind::BadInput, message: message.into() }
    }

    /// A runtime failure (exit 1), e.g. an output file that cannot be written.
    pub fn failure(message: impl Into<String>) -> Self {
        Self { kind: ExitKind::Failure, message: message.into() }
    }

    /// Standard output's reader went away.
    pub fn reader_gone() -> Self {
        Self { kind: ExitKind::ReaderGone, message: "standard output was closed".into() }
    }
}

/// The kind of an error: the first cause in its chain whose type says what kind it is; a runtime failure
/// when none does.
pub fn kind_of(error: &anyhow::Error) -> ExitKind {
    error.chain().find_map(kind_of_cause).unwrap_or(ExitKind::Failure)
}

fn kind_of_cause(cause: &(dyn std::error::Error + 'static)) -> Option<ExitKind> {
    if let Some(e) = cause.downcast_ref::<CliError>() {
        return Some(e.kind);
    }
    if let Some(e) = cause.downcast_ref::<CoordinatorError>() {
        return Some(match e {
            CoordinatorError::InvalidArgument(_)
            | CoordinatorError::InvalidConfig(_)
            | CoordinatorError::NotFound(_)
            | CoordinatorError::PermissionDenied(_)
            | CoordinatorError::Unauthenticated(_)
            | CoordinatorError::FailedPrecondition(_) => ExitKind::BadInput,
            CoordinatorError::ResourceExhausted(_) => ExitKind::Unavailable,
            CoordinatorError::Database { .. } | CoordinatorError::Corrupt(_) => ExitKind::Unavailable,
            CoordinatorError::WriteFailed(_) => ExitKind::StorageFailed,
            _ => ExitKind::Failure,
        });
    }
    if let Some(status) = cause.downcast_ref::<tonic::Status>() {
        return Some(match status.code() {
            tonic::Code::Unavailable | tonic::Code::DeadlineExceeded | tonic::Code::DataLoss => ExitKind::Unavailable,
            tonic::Code::Internal | tonic::Code::Unknown => ExitKind::Failure,
            _ => ExitKind::BadInput,
        });
    }
    if cause.downcast_ref::<tonic::transport::Error>().is_some() {
        return Some(ExitKind::Unavailable);
    }
    if let Some(e) = cause.downcast_ref::<WorkerError>() {
        return Some(match e {
            WorkerError::Refused(_) | WorkerError::InvalidConfig(_) | WorkerError::InvalidAddress { .. } => {
                ExitKind::BadInput
            }
        });
    }
    if cause.downcast_ref::<SimError>().is_some() {
        // The simulator only rejects what it was given: a genome or scenario out of bounds.
        return Some(ExitKind::BadInput);
    }
    None
}

/// The error and its causes in one line, without repeating a cause that its parent already quotes.
pub fn one_line(error: &anyhow::Error) -> String {
    let mut parts: Vec<String> = Vec::new();
    for cause in error.chain() {
        // A status's message says what happened; its code is in the exit code.
        let text = match cause.downcast_ref::<tonic::Status>() {
            Some(status) if !status.message().is_empty() => status.message().to_owned(),
            _ => cause.to_string(),
        };
        if !parts.last().is_some_and(|last| last.contains(&text)) {
            parts.push(text);
        }
    }
    parts.join(": ")
}

#[cfg(test)]
mod tests {
    use anyhow::Context;

    use super::*;

    #[test]
    fn every_kind_has_its_documented_code() {
        let codes: Vec<u8> = [
            ExitKind::ReaderGone,
            ExitKind::Failure,
            ExitKind::BadInput,
            ExitKind::Unavailable,
            ExitKind::StorageFailed,
        ]
        .map(ExitKind::code)
        .to_vec();
        assert_eq!(codes, vec![0, 1, 3, 4, 5], "2 is clap's usage error");
    }

    #[test]
    fn kinds_come_from_the_first_cause_that_has_one() {
        let io = anyhow::Error::new(std::io::Error::other("disk full")).context("cannot write out.svg");
        assert_eq!(kind_of(&io), ExitKind::Failure, "I/O failures exit 1 as the README says");
        let bad = anyhow::Error::new(CliError::bad_input("no such run")).context("history");
        assert_eq!(kind_of(&bad), ExitKind::BadInput);
        let missing =
            anyhow::Error::new(CoordinatorError::Database { path: "x.db".into(), reason: "no such file".into() });
        assert_eq!(kind_of(&missing), ExitKind::Unavailable);
        let refused: anyhow::Error = tonic::Status::unauthenticated("token").into();
        assert_eq!(kind_of(&refused), ExitKind::BadInput);
        let down: anyhow::Error = tonic::Status::unavailable("down").into();
        assert_eq!(kind_of(&down), ExitKind::Unavailable);
        let sim: anyhow::Error = SimError::GeneCount { expected: 9, got: 3 }.into();
        assert_eq!(kind_of(&sim), ExitKind::BadInput);
    }

    #[test]
    fn one_line_skips_causes_already_quoted() {
        let e = anyhow::Error::new(std::io::Error::other("gone")).context("cannot read a.toml");
        assert_eq!(one_line(&e), "cannot read a.toml: gone");
        let quoted = Err::<(), _>(std::io::Error::other("gone")).context("read failed: gone").expect_err("error");
        assert_eq!(one_line(&quoted), "read failed: gone");
    }
}
