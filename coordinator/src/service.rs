//! The gRPC services: thin adapters from wire requests (through [`crate::convert`]) to the [`Scheduler`]
//! and the store's queries, and from [`CoordinatorError`] to `tonic::Status`.

use std::pin::Pin;
use std::sync::Arc;
use std::time::Duration;

use evoadapt_proto::v1 as pb;
use tokio_stream::Stream;
use tonic::{Request, Response, Status};

use crate::convert;
use crate::error::CoordinatorError;
use crate::model::RunStatus;
use crate::scheduler::{Scheduler, Submitted};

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

fn required<'a>(value: &'a str, field: &str) -> Result<&'a str, CoordinatorError> {
    if value.is_empty() { Err(CoordinatorError::InvalidArgument(format!("{field} is missing"))) } else { Ok(value) }
}

#[tonic::async_trait]
impl pb::worker_service_server::WorkerService for WorkerApi {
    async fn register(&self, request: Request<pb::RegisterRequest>) -> Result<Response<pb::RegisterResponse>, Status> {
        let r = request.into_inner();
        let id = self.scheduler.register(&r.name, r.threads, &r.protocol_version, &r.sim_version).await?;
        tracing::info!(worker = %id, name = %r.name, threads = r.threads, "worker registered");
        Ok(Response::new(pb::RegisterResponse { worker_id: id, lease_timeout_ms: self.lease_timeout_ms }))
    }

    async fn lease(&self, request: Request<pb::LeaseRequest>) -> Result<Response<pb::LeaseResponse>, Status> {
        let r = request.into_inner();
        let worker = required(&r.worker_id, "worker_id")?;
        let grant = self.scheduler.lease(worker, r.max_tasks, Duration::from_millis(u64::from(r.wait_ms))).await?;
        let response = match grant {
            None => pb::LeaseResponse { lease_timeout_ms: self.lease_timeout_ms, ..Default::default() },
            Some(g) => pb::LeaseResponse {
                lease_id: g.lease_id,
                tasks: g
                    .tasks
                    .into_iter()
                    .map(|t| pb::Task {
                        genome_id: t.genome_id as u64,
                        scenario_index: t.scenario_index,
                        scenario_hash: t.scenario_hash,
                        genes: Some(convert::genes_to(t.genes)),
                    })
                    .collect(),
                scenarios: g.scenarios.into_iter().collect(),
                lease_timeout_ms: self.lease_timeout_ms,
            },
        };
        Ok(Response::new(response))
    }

    async fn heartbeat(
        &self,
        request: Request<pb::HeartbeatRequest>,
    ) -> Result<Response<pb::HeartbeatResponse>, Status> {
        let r = request.into_inner();
        let unknown = self.scheduler.heartbeat(required(&r.worker_id, "worker_id")?, &r.lease_ids)?;
        Ok(Response::new(pb::HeartbeatResponse { unknown_lease_ids: unknown }))
    }

    async fn submit(&self, request: Request<pb::SubmitRequest>) -> Result<Response<pb::SubmitResponse>, Status> {
        let r = request.into_inner();
        let worker = required(&r.worker_id, "worker_id")?;
        let lease = required(&r.lease_id, "lease_id")?;
        let results = r
            .results
            .iter()
            .enumerate()
            .map(|(i, res)| {
                Ok(Submitted {
                    genome_id: convert::id_from(res.genome_id, &format!("results[{i}].genome_id"))?,
                    scenario_index: res.scenario_index,
                    metrics: convert::metrics_from(res.metrics.as_ref(), &format!("results[{i}].metrics"))?,
                })
            })
            .collect::<Result<Vec<_>, CoordinatorError>>()?;
        let outcome = self.scheduler.submit(worker, lease, &results).await?;
        Ok(Response::new(pb::SubmitResponse {
            accepted: outcome.accepted,
            duplicates: outcome.duplicates,
            mismatches: outcome.mismatches,
        }))
    }

    async fn release(&self, request: Request<pb::ReleaseRequest>) -> Result<Response<pb::ReleaseResponse>, Status> {
        let r = request.into_inner();
        self.scheduler.release(required(&r.worker_id, "worker_id")?, required(&r.lease_id, "lease_id")?)?;
        Ok(Response::new(pb::ReleaseResponse {}))
    }
}

/// Implements `evoadapt.v1.CampaignService`.
#[derive(Debug, Clone)]
pub struct CampaignApi {
    scheduler: Arc<Scheduler>,
}

impl CampaignApi {
    /// A service over `scheduler`.
    pub fn new(scheduler: Arc<Scheduler>) -> Self {
        Self { scheduler }
    }

    async fn progress(&self, campaign_id: i64) -> Result<pb::CampaignProgress, CoordinatorError> {
        let runs = self.scheduler.store().list_runs(Some(campaign_id)).await?;
        let finished = runs.iter().all(|r| r.status.is_final());
        Ok(pb::CampaignProgress {
            runs: runs.iter().map(convert::run_to).collect(),
            evaluations_done: self.scheduler.evaluations_in_flight(campaign_id),
            finished,
        })
    }

    async fn change_status(
        &self,
        request: Request<pb::RunRequest>,
        status: RunStatus,
    ) -> Result<Response<pb::Run>, Status> {
        let run_id = convert::id_from(request.into_inner().run_id, "run_id")?;
        self.scheduler.set_status(run_id, status).await?;
        Ok(Response::new(convert::run_to(&self.scheduler.store().get_run(run_id).await?)))
    }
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
        tracing::info!(campaign = campaign_id, runs = run_ids.len(), name = %spec.name, "campaign created");
        Ok(Response::new(pb::CreateCampaignResponse {
            campaign_id: campaign_id as u64,
            run_ids: run_ids.into_iter().map(|id| id as u64).collect(),
        }))
    }

    async fn list_runs(&self, request: Request<pb::ListRunsRequest>) -> Result<Response<pb::ListRunsResponse>, Status> {
        let campaign = request.into_inner().campaign_id;
        let campaign = (campaign != 0).then(|| convert::id_from(campaign, "campaign_id")).transpose()?;
        let runs = self.scheduler.store().list_runs(campaign).await?;
        Ok(Response::new(pb::ListRunsResponse { runs: runs.iter().map(convert::run_to).collect() }))
    }

    async fn get_run(&self, request: Request<pb::RunRequest>) -> Result<Response<pb::Run>, Status> {
        let run_id = convert::id_from(request.into_inner().run_id, "run_id")?;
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
        let campaign_id = convert::id_from(request.into_inner().campaign_id, "campaign_id")?;
        if !self.scheduler.store().campaign_exists(campaign_id).await? {
            return Err(CoordinatorError::NotFound(format!("no campaign with id {campaign_id}")).into());
        }
        let api = self.clone();
        let mut changes = self.scheduler.subscribe();
        let (tx, rx) = tokio::sync::mpsc::channel(16);
        tokio::spawn(async move {
            loop {
                changes.borrow_and_update();
                let progress = api.progress(campaign_id).await.map_err(Status::from);
                let finished = progress.as_ref().map(|p| p.finished).unwrap_or(true);
                if tx.send(progress).await.is_err() || finished {
                    return;
                }
                // Wake on the next change, or every few seconds to refresh the evaluation count.
                let _ = tokio::time::timeout(Duration::from_secs(2), changes.changed()).await;
            }
        });
        Ok(Response::new(Box::pin(tokio_stream::wrappers::ReceiverStream::new(rx))))
    }

    async fn fitness_history(
        &self,
        request: Request<pb::RunRequest>,
    ) -> Result<Response<pb::FitnessHistoryResponse>, Status> {
        let run_id = convert::id_from(request.into_inner().run_id, "run_id")?;
        let history = self.scheduler.store().history(run_id).await?;
        Ok(Response::new(pb::FitnessHistoryResponse {
            generations: history.iter().map(convert::generation_to).collect(),
        }))
    }

    async fn lineage(&self, request: Request<pb::LineageRequest>) -> Result<Response<pb::LineageResponse>, Status> {
        let genome_id = convert::id_from(request.into_inner().genome_id, "genome_id")?;
        let genomes = self.scheduler.store().lineage(genome_id).await?;
        Ok(Response::new(pb::LineageResponse { genomes: genomes.iter().map(convert::genome_to).collect() }))
    }

    async fn best_genomes(
        &self,
        request: Request<pb::BestGenomesRequest>,
    ) -> Result<Response<pb::BestGenomesResponse>, Status> {
        let r = request.into_inner();
        let run_id = convert::id_from(r.run_id, "run_id")?;
        let limit = if r.limit == 0 { 1 } else { r.limit.min(1000) };
        let genomes = self.scheduler.store().best_genomes(run_id, limit).await?;
        Ok(Response::new(pb::BestGenomesResponse { genomes: genomes.iter().map(convert::genome_to).collect() }))
    }

    async fn get_scenario(
        &self,
        request: Request<pb::GetScenarioRequest>,
    ) -> Result<Response<pb::GetScenarioResponse>, Status> {
        let hash = request.into_inner().scenario_hash;
        let hash = required(&hash, "scenario_hash")?;
        Ok(Response::new(pb::GetScenarioResponse { scenario_json: self.scheduler.store().scenario(hash).await? }))
    }
}
