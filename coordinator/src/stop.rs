//! Why and when a coordinator stops: because it was asked to (a signal, [`Stopper::stop`]) or because a
//! database write failed ([`Stopper::fail`]). Everything that must end with the coordinator — the gRPC
//! server, open watch streams, the writer — watches the same [`Stopper`].

use std::sync::Arc;

use tokio::sync::watch;

/// Why the coordinator is stopping.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum StopCause {
    /// A clean stop was requested.
    Requested,
    /// A database write failed; memory may hold what the database does not, so the coordinator stops
    /// (crash-only) and a restart rebuilds memory from what was committed.
    WriteFailed(String),
}

/// A shared stop signal. Cloning gives another handle on the same signal.
#[derive(Debug, Clone)]
pub struct Stopper {
    cause: Arc<watch::Sender<Option<StopCause>>>,
}

impl Default for Stopper {
    fn default() -> Self {
        Self { cause: Arc::new(watch::channel(None).0) }
    }
}

impl Stopper {
    /// Asks for a clean stop (unless the coordinator is already stopping).
    pub fn stop(&self) {
        self.cause.send_if_modified(|cause| cause.get_or_insert(StopCause::Requested) == &StopCause::Requested);
    }

    /// Stops because a write failed; this cause wins over a requested stop.
    pub fn fail(&self, reason: String) {
        self.cause.send_replace(Some(StopCause::WriteFailed(reason)));
    }

    /// Why the coordinator is stopping, if it is.
    pub fn cause(&self) -> Option<StopCause> {
        self.cause.borrow().clone()
    }

    /// Resolves once a stop has been requested or a write has failed.
    pub fn stopped(&self) -> impl Future<Output = ()> + Send + 'static {
        let mut receiver = self.cause.subscribe();
        async move {
            // The sender lives in `self.cause`, shared by every handle, so `wait_for` only ends with a stop.
            let _ = receiver.wait_for(Option::is_some).await;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn a_failure_wins_over_a_requested_stop_and_wakes_every_waiter() {
        let stopper = Stopper::default();
        let (a, b) = (stopper.stopped(), stopper.clone().stopped());
        assert_eq!(stopper.cause(), None);
        stopper.stop();
        a.await;
        b.await;
        assert_eq!(stopper.cause(), Some(StopCause::Requested));
        stopper.fail("disk full".into());
        stopper.stop();
        assert_eq!(stopper.cause(), Some(StopCause::WriteFailed("disk full".into())));
    }
}
