//! The writer task: the only code that writes the database. It owns the [`WriteConnection`] and commits
//! whatever has been queued since its last commit in one transaction, so many small submissions cost one
//! fsync. Senders queue through a [`WriterHandle`]; the order of the queue is the order of the writes.
//!
//! If a write fails the task stops, fails every waiting sender and stops the coordinator through its
//! [`Stopper`]: the coordinator stops
//! rather than go on with memory that the database does not back (crash-only; a restart rebuilds memory
//! from what was committed).

use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use tokio::sync::{Notify, mpsc, oneshot};

use crate::error::{CoordinatorError, Result};
use crate::model::RunId;
use crate::stop::Stopper;
use crate::store::write::{GenerationRows, NewRun, WriteConnection, WriteOp};

/// Most queued commands committed in one transaction…
const MAX_BATCH: usize = 512;
/// …and about the most evaluation results: a backlog is committed in parts, so that the scheduler
/// leases again (when it falls below [`MAX_BACKLOG`]) while the writer still has work queued.
const MAX_BATCH_ROWS: usize = MAX_BACKLOG / 4;

/// How often a long-running writer checkpoints the WAL into the database file.
const CHECKPOINT_EVERY: Duration = Duration::from_secs(60);

/// The answer to a queued write, once it is committed (or failed).
pub type Pending = oneshot::Receiver<Result<()>>;

/// Builds a new run's generation 0 from its run id and its position in the campaign.
pub type GenerationZero = Box<dyn Fn(RunId, usize) -> GenerationRows + Send + Sync>;

/// A new campaign for the writer: its rows and how to build each run's generation 0 once the run has an
/// id.
pub struct NewCampaign {
    /// Campaign name.
    pub name: String,
    /// The campaign's specification as JSON.
    pub spec_json: String,
    /// The key of its spot-check draw (hex), never shown.
    pub spot_check_secret: String,
    /// Its runs.
    pub runs: Vec<NewRun>,
    /// Each run's generation 0.
    pub generation_zero: GenerationZero,
}

enum Command {
    Write { ops: Vec<WriteOp>, ack: Option<oneshot::Sender<Result<()>>> },
    Checkpoint { ack: oneshot::Sender<Result<()>> },
    CreateCampaign { campaign: NewCampaign, ack: oneshot::Sender<Result<(i64, Vec<GenerationRows>)>> },
}

/// Queues writes for the writer task. Cloning it gives another sender to the same writer.
#[derive(Debug, Clone)]
pub struct WriterHandle {
    commands: mpsc::UnboundedSender<Command>,
    backlog: Arc<Backlog>,
}

/// Evaluation results queued and not yet committed, and the signal that their number fell below
/// [`MAX_BACKLOG`].
#[derive(Debug, Default)]
struct Backlog {
    rows: AtomicUsize,
    drained: Notify,
}

/// Evaluation results queued for the database, not yet committed, beyond which the scheduler leases no
/// new work (about half a second of the writer's work on a slow machine): see
/// [`WriterHandle::is_backlogged`].
pub const MAX_BACKLOG: usize = 16_384;

impl std::fmt::Debug for Command {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Command::Write { .. } => "Write",
            Command::CreateCampaign { .. } => "CreateCampaign",
            Command::Checkpoint { .. } => "Checkpoint",
        })
    }
}

fn writer_stopped() -> CoordinatorError {
    CoordinatorError::Server("the database writer stopped".into())
}

impl WriterHandle {
    /// Queues writes without waiting for them; they are committed in queue order.
    pub fn queue(&self, ops: Vec<WriteOp>) {
        self.enqueue(ops, None);
    }

    /// Queues writes; the returned receiver answers once they are committed.
    pub fn send(&self, ops: Vec<WriteOp>) -> Pending {
        let (tx, rx) = oneshot::channel();
        self.enqueue(ops, Some(tx));
        rx
    }

    fn enqueue(&self, ops: Vec<WriteOp>, ack: Option<oneshot::Sender<Result<()>>>) {
        self.backlog.rows.fetch_add(ops.iter().map(WriteOp::evaluation_rows).sum(), Ordering::Relaxed);
        // If the writer is gone the coordinator is stopping; the next acknowledged write reports it.
        let _ = self.commands.send(Command::Write { ops, ack });
    }

    /// Whether [`MAX_BACKLOG`] evaluation results wait for their commit. The scheduler leases no new work
    /// then, so that workers wait for a lease rather than for their results' commit, and memory holds a
    /// bounded queue instead of everything a thousand workers can deliver faster than the disk takes it.
    pub fn is_backlogged(&self) -> bool {
        self.backlog.rows.load(Ordering::Relaxed) >= MAX_BACKLOG
    }

    /// Resolves once a commit takes the backlog below [`MAX_BACKLOG`] (enable it before checking
    /// [`WriterHandle::is_backlogged`], so that the signal is not missed in between).
    pub fn drained(&self) -> tokio::sync::futures::Notified<'_> {
        self.backlog.drained.notified()
    }

    /// Waits for a queued write's commit.
    pub async fn committed(pending: Pending) -> Result<()> {
        pending.await.map_err(|_| writer_stopped())?
    }

    /// Waits until everything queued so far is committed.
    pub async fn flush(&self) -> Result<()> {
        Self::committed(self.send(Vec::new())).await
    }

    /// Commits everything queued so far, then copies the WAL into the database file and empties it, so
    /// that the `.db` file alone holds everything (what people copy as a backup). Called at a clean stop.
    pub async fn checkpoint(&self) -> Result<()> {
        let (tx, rx) = oneshot::channel();
        self.commands.send(Command::Checkpoint { ack: tx }).map_err(|_| writer_stopped())?;
        rx.await.map_err(|_| writer_stopped())?
    }

    /// Stores a new campaign (after everything queued before it); returns its id and each run's
    /// generation 0 as stored.
    pub async fn create_campaign(&self, campaign: NewCampaign) -> Result<(i64, Vec<GenerationRows>)> {
        let (tx, rx) = oneshot::channel();
        self.commands.send(Command::CreateCampaign { campaign, ack: tx }).map_err(|_| writer_stopped())?;
        rx.await.map_err(|_| writer_stopped())?
    }
}

/// Starts the writer task on `connection`; it stops the coordinator through `stopper` if a write fails.
pub fn spawn(connection: WriteConnection, stopper: Stopper) -> WriterHandle {
    let (commands, receiver) = mpsc::unbounded_channel();
    let backlog = Arc::new(Backlog::default());
    tokio::spawn(run(connection, receiver, stopper, backlog.clone()));
    WriterHandle { commands, backlog }
}

async fn run(
    mut connection: WriteConnection,
    mut commands: mpsc::UnboundedReceiver<Command>,
    stopper: Stopper,
    backlog: Arc<Backlog>,
) {
    let mut last_checkpoint = Instant::now();
    let mut next: Option<Command> = None;
    loop {
        let first = match next.take() {
            Some(command) => command,
            None => match commands.recv().await {
                Some(command) => command,
                None => return,
            },
        };
        let failure = match first {
            Command::Checkpoint { ack } => {
                let _ = ack.send(connection.checkpoint().await);
                last_checkpoint = Instant::now();
                None
            }
            Command::CreateCampaign { campaign, ack } => {
                let result = connection
                    .create_campaign(
                        &campaign.name,
                        &campaign.spec_json,
                        &campaign.spot_check_secret,
                        &campaign.runs,
                        &*campaign.generation_zero,
                    )
                    .await;
                // A campaign that cannot be stored changes neither the database (its transaction rolls back)
                // nor memory (nothing is installed before the answer), so it is refused, not fatal.
                let _ = ack.send(result);
                None
            }
            Command::Write { ops, ack } => {
                let mut ops = ops;
                let mut acks: Vec<_> = ack.into_iter().collect();
                // Take whatever else is queued, up to a campaign creation, which commits on its own.
                let mut rows: usize = ops.iter().map(WriteOp::evaluation_rows).sum();
                while acks.len() < MAX_BATCH && rows < MAX_BATCH_ROWS {
                    match commands.try_recv() {
                        Ok(Command::Write { ops: more, ack }) => {
                            rows += more.iter().map(WriteOp::evaluation_rows).sum::<usize>();
                            ops.extend(more);
                            acks.extend(ack);
                        }
                        Ok(other) => {
                            next = Some(other);
                            break;
                        }
                        Err(_) => break,
                    }
                }
                let result = if ops.is_empty() { Ok(()) } else { connection.write(&ops).await };
                if backlog.rows.fetch_sub(rows, Ordering::Relaxed) >= MAX_BACKLOG
                    && backlog.rows.load(Ordering::Relaxed) < MAX_BACKLOG
                {
                    backlog.drained.notify_waiters();
                }
                match result {
                    Ok(()) => {
                        for ack in acks {
                            let _ = ack.send(Ok(()));
                        }
                        None
                    }
                    Err(e) => {
                        let reason = match &e {
                            CoordinatorError::Sql(sql) => crate::error::sql_cause(sql),
                            other => other.to_string(),
                        };
                        for ack in acks {
                            let _ = ack.send(Err(CoordinatorError::Server(format!("database write failed: {reason}"))));
                        }
                        Some(reason)
                    }
                }
            }
        };
        if let Some(reason) = failure {
            tracing::error!(error = %reason, db = %connection.path().display(), "database write failed; stopping the coordinator");
            stopper.fail(format!("database {} write failed: {reason}", connection.path().display()));
            // Later commands are answered with the failure too (their senders drop), never left waiting.
            return;
        }
        if last_checkpoint.elapsed() > CHECKPOINT_EVERY {
            last_checkpoint = Instant::now();
            if let Err(e) = connection.checkpoint_passive().await {
                tracing::warn!(error = %e, "WAL checkpoint failed");
            }
        }
    }
}
