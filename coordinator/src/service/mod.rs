//! The gRPC services: thin adapters from wire requests (through [`crate::convert`], which builds and
//! checks every wire message) to the [`Scheduler`] and the store's queries, and from [`CoordinatorError`]
//! to `tonic::Status`. Nothing here reads or builds a wire message's fields itself.

use std::collections::HashMap;
use std::net::IpAddr;
use std::pin::Pin;
use std::sync::Arc;
use std::time::{Duration, Instant};

use evoadapt_proto::v1 as pb;
use tokio_stream::Stream;
use tonic::{Request, Response, Status};

use crate::convert::{self, required};
use crate::error::CoordinatorError;
use crate::limits::{MAX_BEST, MAX_WATCH_STREAMS, MAX_WATCH_STREAMS_PER_CLIENT};
use crate::model::{RunId, RunStatus};
use crate::scheduler::Scheduler;
use crate::store::Page;

/// Implements `evoadapt.v1.WorkerService`.
#[derive(Debug, Clone)]
pub struct WorkerApi {
    scheduler: Arc<Scheduler>,
    lease_timeout_ms: u32,
}

impl WorkerApi {
    /// A service over `scheduler`.
    pub fn new(scheduler: Arc<Scheduler>, lease_timeout: Duration) -> Self {
        Self { scheduler, lease_timeout_ms: lease_timeout.as_millis().min(u128::from(u32::MAX)) as u32 }
    }
}

#[tonic::async_trait]
impl pb::worker_service_server::WorkerService for WorkerApi {
    async fn register(&self, request: Request<pb::RegisterRequest>) -> Result<Response<pb::RegisterResponse>, Status> {
        let certificate = evoadapt_proto::tls::client_subject(&request);
        let address = request.remote_addr().map(|a| a.ip());
        let r = request.into_inner();
        let session = self
            .scheduler
            .register(&r.name, r.threads, &r.protocol_version, &r.sim_version, certificate.as_deref(), address)
            .await?;
        tracing::info!(worker = %session.worker_id, name = ?r.name, threads = r.threads, certificate = ?certificate, "worker registered");
        Ok(Response::new(convert::registered_to(session, self.lease_timeout_ms)))
    }

    async fn lease(&self, request: Request<pb::LeaseRequest>) -> Result<Response<pb::LeaseResponse>, Status> {
        let r = request.into_inner();
        let caller = convert::caller_from(&r.worker_id, &r.session_secret)?;
        let grant = self
            .scheduler
            .lease(&caller, convert::lease_size_from(&r), Duration::from_millis(u64::from(r.wait_ms)))
            .await?;
        Ok(Response::new(convert::lease_to(grant, self.lease_timeout_ms)))
    }

    async fn heartbeat(
        &self,
        request: Request<pb::HeartbeatRequest>,
    ) -> Result<Response<pb::HeartbeatResponse>, Status> {
        let r = request.into_inner();
        let unknown =
            self.scheduler.heartbeat(&convert::caller_from(&r.worker_id, &r.session_secret)?, &r.lease_ids)?;
        Ok(Response::new(convert::heartbeat_to(unknown)))
    }

    async fn submit(&self, request: Request<pb::SubmitRequest>) -> Result<Response<pb::SubmitResponse>, Status> {
        let r = request.into_inner();
        let caller = convert::caller_from(&r.worker_id, &r.session_secret)?;
        let lease = required(&r.lease_id, "lease_id")?;
        let results = convert::submitted_from(&r.results)?;
        let outcome = self.scheduler.submit(&caller, lease, &results).await?;
        Ok(Response::new(convert::submit_outcome_to(outcome)))
    }

    async fn release(&self, request: Request<pb::ReleaseRequest>) -> Result<Response<pb::ReleaseResponse>, Status> {
        let r = request.into_inner();
        let caller = convert::caller_from(&r.worker_id, &r.session_secret)?;
        let failures = convert::failures_from(&r.failures)?;
        self.scheduler.release(&caller, required(&r.lease_id, "lease_id")?, &failures).await?;
        Ok(Response::new(convert::released_to()))
    }

    async fn leave(&self, request: Request<pb::LeaveRequest>) -> Result<Response<pb::LeaveResponse>, Status> {
        let r = request.into_inner();
        self.scheduler.leave(&convert::caller_from(&r.worker_id, &r.session_secret)?)?;
        Ok(Response::new(convert::left_to()))
    }
}

/// Implements `evoadapt.v1.CampaignService`.
#[derive(Debug, Clone)]
pub struct CampaignApi {
    scheduler: Arc<Scheduler>,
    info: convert::ServiceInfo,
    /// The open watch streams, by client.
    watch_slots: Arc<StreamSlots>,
}

/// Places for long-lived streams (gRPC watches here, the dashboard's event streams), counted in all and
/// per client address (`None`: a transport without one): each open stream costs a task and a query per
/// update, so their number is bounded, and one client cannot take every place.
#[derive(Debug)]
pub struct StreamSlots {
    most: usize,
    most_per_client: usize,
    /// What the streams are, for the refusal ("watch streams").
    what: &'static str,
    open: std::sync::Mutex<(usize, HashMap<Option<IpAddr>, usize>)>,
}

/// One open stream's place, given back when it is dropped (with the stream).
#[derive(Debug)]
pub struct StreamSlot {
    slots: Arc<StreamSlots>,
    client: Option<IpAddr>,
}

impl StreamSlots {
    /// Places for at most `most` streams, `most_per_client` of one client; `what` names them in refusals.
    pub fn new(most: usize, most_per_client: usize, what: &'static str) -> Arc<StreamSlots> {
        Arc::new(StreamSlots { most, most_per_client, what, open: std::sync::Mutex::default() })
    }

    /// A place for a stream of `client`, or `RESOURCE_EXHAUSTED` naming the bound that is reached.
    pub fn take(self: &Arc<Self>, client: Option<IpAddr>) -> Result<StreamSlot, CoordinatorError> {
        let mut open = self.open.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        let (total, by_client) = &mut *open;
        if *total >= self.most {
            return Err(CoordinatorError::ResourceExhausted(format!(
                "{} {} are open, the most there may be; close one or poll instead",
                self.most, self.what
            )));
        }
        let mine = by_client.entry(client).or_insert(0);
        if *mine >= self.most_per_client {
            return Err(CoordinatorError::ResourceExhausted(format!(
                "this client holds {} {}, the most one client may; close one or poll instead",
                self.most_per_client, self.what
            )));
        }
        *mine += 1;
        *total += 1;
        Ok(StreamSlot { slots: self.clone(), client })
    }
}

impl Drop for StreamSlot {
    fn drop(&mut self) {
        let mut open = self.slots.open.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        let (total, by_client) = &mut *open;
        *total -= 1;
        if let Some(mine) = by_client.get_mut(&self.client) {
            *mine -= 1;
            if *mine == 0 {
                by_client.remove(&self.client);
            }
        }
    }
}

/// A watch stream sends at most one update per this interval, however often generations complete (but
/// the last one at once).
const WATCH_MIN_INTERVAL: Duration = Duration::from_millis(250);
/// Without a change, a watch stream sends an update this often (the evaluation count moves between
/// generations).
const WATCH_REFRESH: Duration = Duration::from_secs(2);

impl CampaignApi {
    /// A service over `scheduler`, describing itself with `info`.
    pub fn new(scheduler: Arc<Scheduler>, info: convert::ServiceInfo) -> Self {
        Self {
            scheduler,
            info,
            watch_slots: StreamSlots::new(MAX_WATCH_STREAMS, MAX_WATCH_STREAMS_PER_CLIENT, "watch streams"),
        }
    }

    async fn progress(&self, campaign_id: i64) -> Result<pb::CampaignProgress, CoordinatorError> {
        Ok(convert::progress_to(&self.scheduler.store().campaign_progress(campaign_id).await?))
    }

    async fn change_status(
        &self,
        request: Request<pb::RunRequest>,
        status: RunStatus,
    ) -> Result<Response<pb::Run>, Status> {
        let run_id = run_of(&request.into_inner())?;
        self.scheduler.set_status(run_id, status).await?;
        Ok(Response::new(convert::run_to(&self.scheduler.store().get_run(run_id).await?)))
    }
}

fn run_of(request: &pb::RunRequest) -> Result<RunId, CoordinatorError> {
    convert::run_id_from(request.run_id, "run_id")
}

type ProgressStream = Pin<Box<dyn Stream<Item = Result<pb::CampaignProgress, Status>> + Send + 'static>>;

#[tonic::async_trait]
impl pb::campaign_service_server::CampaignService for CampaignApi {
    async fn create_campaign(
        &self,
        request: Request<pb::CreateCampaignRequest>,
    ) -> Result<Response<pb::CreateCampaignResponse>, Status> {
        let spec = convert::campaign_from(request.into_inner().spec.as_ref())?;
        let (campaign_id, run_ids) = self.scheduler.create_campaign(&spec).await?;
        tracing::info!(campaign = campaign_id, runs = run_ids.len(), name = ?spec.name, "campaign created");
        Ok(Response::new(convert::created_to(campaign_id, &run_ids)))
    }

    async fn list_campaigns(
        &self,
        _request: Request<pb::ListCampaignsRequest>,
    ) -> Result<Response<pb::ListCampaignsResponse>, Status> {
        Ok(Response::new(convert::campaigns_to(&self.scheduler.store().list_campaigns().await?)))
    }

    async fn list_runs(&self, request: Request<pb::ListRunsRequest>) -> Result<Response<pb::ListRunsResponse>, Status> {
        let campaign = request.into_inner().campaign_id;
        // 0 (unset) lists every campaign's runs.
        let campaign = (campaign != 0).then(|| convert::id_from(campaign, "campaign_id")).transpose()?;
        if let Some(id) = campaign
            && !self.scheduler.store().campaign_exists(id).await?
        {
            return Err(CoordinatorError::NotFound(format!("no campaign with id {id}")).into());
        }
        let runs = self.scheduler.store().list_runs(campaign).await?;
        Ok(Response::new(convert::runs_to(&runs)))
    }

    async fn get_run(&self, request: Request<pb::RunRequest>) -> Result<Response<pb::Run>, Status> {
        let run_id = run_of(&request.into_inner())?;
        Ok(Response::new(convert::run_to(&self.scheduler.store().get_run(run_id).await?)))
    }

    async fn pause_run(&self, request: Request<pb::RunRequest>) -> Result<Response<pb::Run>, Status> {
        self.change_status(request, RunStatus::Paused).await
    }

    async fn resume_run(&self, request: Request<pb::RunRequest>) -> Result<Response<pb::Run>, Status> {
        self.change_status(request, RunStatus::Running).await
    }

    async fn cancel_run(&self, request: Request<pb::RunRequest>) -> Result<Response<pb::Run>, Status> {
        self.change_status(request, RunStatus::Cancelled).await
    }

    type WatchCampaignStream = ProgressStream;

    async fn watch_campaign(
        &self,
        request: Request<pb::WatchCampaignRequest>,
    ) -> Result<Response<Self::WatchCampaignStream>, Status> {
        let client = request.remote_addr().map(|addr| addr.ip());
        let campaign_id = convert::id_from(request.into_inner().campaign_id, "campaign_id")?;
        if !self.scheduler.store().campaign_exists(campaign_id).await? {
            return Err(CoordinatorError::NotFound(format!("no campaign with id {campaign_id}")).into());
        }
        let permit = self.watch_slots.take(client)?;
        let api = self.clone();
        let mut changes = self.scheduler.subscribe();
        let stopped = self.scheduler.stopper().stopped();
        let (tx, rx) = tokio::sync::mpsc::channel(16);
        let updates = async move {
            let _permit = permit;
            // The promise of `evaluations_done`: it never goes down on one stream, even when a caught
            // liar's results are discarded and evaluated again.
            let mut most_done = 0;
            loop {
                changes.borrow_and_update();
                let progress = api.progress(campaign_id).await.map_err(Status::from).map(|mut p| {
                    most_done = p.evaluations_done.max(most_done);
                    p.evaluations_done = most_done;
                    p
                });
                let finished = progress.as_ref().map(|p| p.finished).unwrap_or(true);
                if tx.send(progress).await.is_err() || finished {
                    return;
                }
                let sent = Instant::now();
                // Wake on the next change, or every few seconds to refresh the evaluation count; send at
                // most one update per interval, except the one saying the campaign has ended, which goes
                // out at once (a small campaign must not wait for the interval to end).
                let _ = tokio::time::timeout(WATCH_REFRESH, changes.changed()).await;
                while !api.scheduler.campaign_settled(campaign_id) {
                    let left = (sent + WATCH_MIN_INTERVAL).saturating_duration_since(Instant::now());
                    if left.is_zero() {
                        break;
                    }
                    let _ = tokio::time::timeout(left, changes.changed()).await;
                }
            }
        };
        // A stopping coordinator ends every stream at once (the client sees the stream end), so that
        // shutdown never waits for campaigns to finish.
        tokio::spawn(async move {
            tokio::select! {
                () = updates => {}
                () = stopped => {}
            }
        });
        Ok(Response::new(Box::pin(tokio_stream::wrappers::ReceiverStream::new(rx))))
    }

    async fn fitness_history(
        &self,
        request: Request<pb::HistoryRequest>,
    ) -> Result<Response<pb::FitnessHistoryResponse>, Status> {
        let r = request.into_inner();
        let run_id = convert::run_id_from(r.run_id, "run_id")?;
        let page = convert::page_from(r.page_size, &r.page_token)?;
        let (history, next) = self.scheduler.store().history_page(run_id, page).await?;
        Ok(Response::new(convert::history_to(&history, next)))
    }

    async fn lineage(&self, request: Request<pb::LineageRequest>) -> Result<Response<pb::LineageResponse>, Status> {
        let r = request.into_inner();
        let genome_id = convert::genome_id_from(r.genome_id, "genome_id")?;
        let page = convert::page_from(r.page_size, &r.page_token)?;
        let max_depth = (r.max_depth > 0).then_some(r.max_depth);
        let (genomes, next) = self.scheduler.store().lineage_page(genome_id, max_depth, page).await?;
        Ok(Response::new(convert::lineage_to(&genomes, next)))
    }

    async fn best_genomes(
        &self,
        request: Request<pb::BestGenomesRequest>,
    ) -> Result<Response<pb::BestGenomesResponse>, Status> {
        let r = request.into_inner();
        let run_id = convert::run_id_from(r.run_id, "run_id")?;
        let limit = if r.limit == 0 { 1 } else { r.limit.min(MAX_BEST) };
        let Page { offset, .. } = convert::page_from(limit, &r.page_token)?;
        let (genomes, next) =
            self.scheduler.store().best_genomes_page(run_id, r.generation, Page { offset, size: limit }).await?;
        Ok(Response::new(convert::best_to(&genomes, limit, next)))
    }

    async fn pareto_front(
        &self,
        request: Request<pb::ParetoFrontRequest>,
    ) -> Result<Response<pb::ParetoFrontResponse>, Status> {
        let r = request.into_inner();
        let run_id = convert::run_id_from(r.run_id, "run_id")?;
        let page = convert::page_from(r.page_size, &r.page_token)?;
        Ok(Response::new(convert::front_to(&self.scheduler.store().front_page(run_id, r.generation, page).await?)))
    }

    async fn list_evaluations(
        &self,
        request: Request<pb::ListEvaluationsRequest>,
    ) -> Result<Response<pb::ListEvaluationsResponse>, Status> {
        let r = request.into_inner();
        let run_id = convert::run_id_from(r.run_id, "run_id")?;
        let page = convert::page_from(r.page_size, &r.page_token)?;
        let (evaluations, next) = self.scheduler.store().evaluations_page(run_id, page).await?;
        Ok(Response::new(convert::evaluations_to(&evaluations, next)))
    }

    async fn list_validations(
        &self,
        request: Request<pb::ListValidationsRequest>,
    ) -> Result<Response<pb::ListValidationsResponse>, Status> {
        let r = request.into_inner();
        let run_id = convert::run_id_from(r.run_id, "run_id")?;
        let page = convert::page_from(r.page_size, &r.page_token)?;
        let (validations, next) = self.scheduler.store().validations_page(run_id, page).await?;
        Ok(Response::new(convert::validations_to(&validations, next)))
    }

    async fn get_scenario(
        &self,
        request: Request<pb::GetScenarioRequest>,
    ) -> Result<Response<pb::GetScenarioResponse>, Status> {
        let hash = request.into_inner().scenario_hash;
        let hash = required(&hash, "scenario_hash")?;
        Ok(Response::new(convert::scenario_to(self.scheduler.store().scenario(hash).await?)))
    }

    async fn audit(&self, request: Request<pb::AuditRequest>) -> Result<Response<pb::AuditResponse>, Status> {
        let r = request.into_inner();
        let run_id = convert::run_id_from(r.run_id, "run_id")?;
        let page = convert::page_from(r.page_size, &r.page_token)?;
        let (tainted, next) = self.scheduler.store().audit_page(run_id, page).await?;
        Ok(Response::new(convert::audit_to(&tainted, next)))
    }

    async fn get_info(&self, _request: Request<pb::GetInfoRequest>) -> Result<Response<pb::Info>, Status> {
        Ok(Response::new(convert::info_to(&self.info)))
    }

    async fn list_workers(
        &self,
        _request: Request<pb::ListWorkersRequest>,
    ) -> Result<Response<pb::ListWorkersResponse>, Status> {
        Ok(Response::new(convert::workers_to(&self.scheduler.workers())))
    }
}

#[cfg(test)]
mod tests;
