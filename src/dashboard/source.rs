//! Where the dashboard's records come from, and who carries out its requests to pause, resume or cancel.

use anyhow::Result;
use evoadapt_coordinator::model::{RunId, RunInfo, RunStatus, WorkerStatus};
use evoadapt_coordinator::scheduler::Scheduler;
use evoadapt_coordinator::{RunConfig, convert};
use std::sync::Arc;

use crate::backend::{Backend, Client};
use crate::exit::CliError;

/// The dashboard's view of one database: records through a [`Backend`] (the same queries as the
/// command line's), and run control when a coordinator is at hand.
#[derive(Clone)]
pub(crate) struct Source {
    /// Every record the pages show.
    pub(crate) reads: Backend,
    /// Who pauses, resumes and cancels, if anyone.
    pub(crate) control: Control,
}

/// Who carries out run control.
#[derive(Clone)]
pub(crate) enum Control {
    /// Nobody: a database file is shown read-only.
    ReadOnly,
    /// The coordinator running in this process (`coordinator --http`, `evolve --http`).
    Local(Arc<Scheduler>),
    /// A coordinator over gRPC (`dashboard --coordinator`).
    Remote(Box<Client>),
}

/// What a user may ask of a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Action {
    Pause,
    Resume,
    Cancel,
}

impl Action {
    /// The action named in a URL.
    pub(crate) fn parse(name: &str) -> Option<Action> {
        match name {
            "pause" => Some(Action::Pause),
            "resume" => Some(Action::Resume),
            "cancel" => Some(Action::Cancel),
            _ => None,
        }
    }

    /// Its name, as in URLs and on buttons.
    pub(crate) fn name(self) -> &'static str {
        match self {
            Action::Pause => "pause",
            Action::Resume => "resume",
            Action::Cancel => "cancel",
        }
    }

    /// The actions that make sense for a run in `status`.
    pub(crate) fn available(status: RunStatus) -> &'static [Action] {
        match status {
            RunStatus::Running => &[Action::Pause, Action::Cancel],
            RunStatus::Paused => &[Action::Resume, Action::Cancel],
            RunStatus::Cancelled | RunStatus::Finished | RunStatus::Failed => &[],
        }
    }
}

impl Source {
    /// Whether pages offer run control.
    pub(crate) fn can_control(&self) -> bool {
        !matches!(self.control, Control::ReadOnly)
    }

    /// Carries out `action` on `run_id`.
    pub(crate) async fn act(&self, run_id: RunId, action: Action) -> Result<()> {
        match &self.control {
            Control::ReadOnly => Err(CliError::bad_input(
                "this dashboard shows a database file read-only; pause, resume and cancel need a coordinator",
            )
            .into()),
            Control::Local(scheduler) => {
                let status = match action {
                    Action::Pause => RunStatus::Paused,
                    Action::Resume => RunStatus::Running,
                    Action::Cancel => RunStatus::Cancelled,
                };
                Ok(scheduler.set_status(run_id, status).await?)
            }
            Control::Remote(client) => {
                let mut client = (**client).clone();
                let request = convert::run_request(run_id);
                match action {
                    Action::Pause => client.pause_run(request).await?,
                    Action::Resume => client.resume_run(request).await?,
                    Action::Cancel => client.cancel_run(request).await?,
                };
                Ok(())
            }
        }
    }

    /// Every worker: the in-process coordinator's live view, else what the backend answers (from a
    /// database file, results counted only when `count_stored`).
    pub(crate) async fn workers(&self, count_stored: bool) -> Result<Vec<WorkerStatus>> {
        match &self.control {
            Control::Local(scheduler) => Ok(scheduler.workers()),
            Control::ReadOnly | Control::Remote(_) => self.reads.clone().workers(count_stored).await,
        }
    }

    /// A run with its configuration parsed.
    pub(crate) async fn run_with_config(&self, run_id: RunId) -> Result<(RunInfo, RunConfig)> {
        let run = self.reads.clone().run(run_id).await?;
        let config: RunConfig = serde_json::from_str(&run.config_json)
            .map_err(|e| anyhow::anyhow!("run {run_id} has an unreadable configuration: {e}"))?;
        Ok((run, config))
    }
}
