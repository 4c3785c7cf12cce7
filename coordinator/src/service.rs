//! The gRPC services: thin adapters from wire requests (through [`crate::convert`], which builds and
//! checks every wire message) to the [`Scheduler`] and the store's queries, and from [`CoordinatorError`]
//! to `tonic::Status`. Nothing here reads or builds a wire message's fields itself.

use std::pin::Pin;
use std::sync::Arc;
use std::time::Duration;

use evoadapt_proto::v1 as pb;
use tokio_stream::Stream;
use tonic::{Request, Response, Status};

use crate::campaign::RunConfig;
use crate::convert::{self, required};
use crate::error::CoordinatorError;
use crate::model::{RunId, RunStatus};
use crate::scheduler::Scheduler;

/// Largest `BestGenomes` answer.
const MAX_BEST: u32 = 1000;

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
        let r = request.into_inner();
        let session = self.scheduler.register(&r.name, r.threads, &r.protocol_version, &r.sim_version).await?;
        tracing::info!(worker = %session.worker_id, name = %r.name, threads = r.threads, "worker registered");
        Ok(Response::new(convert::registered_to(session, self.lease_timeout_ms)))
    }

    async fn lease(&self, request: Request<pb::LeaseRequest>) -> Result<Response<pb::LeaseResponse>, Status> {
        let r = request.into_inner();
        let caller = convert::caller_from(&r.worker_id, &r.session_secret)?;
        let grant = self.scheduler.lease(&caller, r.max_tasks, Duration::from_millis(u64::from(r.wait_ms))).await?;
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
        self.scheduler.release(&caller, required(&r.lease_id, "lease_id")?)?;
        Ok(Response::new(convert::released_to()))
    }
}

/// Implements `evoadapt.v1.CampaignService`.
#[derive(Debug, Clone)]
pub struct CampaignApi {
    scheduler: Arc<Scheduler>,
    info: convert::ServiceInfo,
    /// One permit per open watch stream.
    watch_permits: Arc<tokio::sync::Semaphore>,
}

/// Most watch streams open at once: each costs a task and a database query per update.
pub const MAX_WATCH_STREAMS: usize = 256;

/// A watch stream sends at most one update per this interval, however often generations complete.
const WATCH_MIN_INTERVAL: Duration = Duration::from_millis(250);

impl CampaignApi {
    /// A service over `scheduler`, describing itself with `info`.
    pub fn new(scheduler: Arc<Scheduler>, info: convert::ServiceInfo) -> Self {
        Self { scheduler, info, watch_permits: Arc::new(tokio::sync::Semaphore::new(MAX_WATCH_STREAMS)) }
    }

    async fn progress(&self, campaign_id: i64) -> Result<pb::CampaignProgress, CoordinatorError> {
        let store = self.scheduler.store();
        let runs = store.list_runs(Some(campaign_id)).await?;
        let (stored, _) = store.campaign_evaluation_counts(campaign_id).await?;
        let mut total = 0u64;
        for run in &runs {
            let config: RunConfig = serde_json::from_str(&run.config_json).map_err(|e| {
                CoordinatorError::Corrupt(format!("run {} has an unreadable configuration: {e}", run.run_id))
            })?;
            total += u64::from(config.ga.population)
                * u64::from(config.scenarios_per_genome)
                * u64::from(config.ga.generations);
        }
        Ok(convert::progress_to(&runs, stored.max(0) as u64, total))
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
        tracing::info!(campaign = campaign_id, runs = run_ids.len(), name = %spec.name, "campaign created");
        Ok(Response::new(convert::created_to(campaign_id, &run_ids)))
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
        let campaign_id = convert::id_from(request.into_inner().campaign_id, "campaign_id")?;
        if !self.scheduler.store().campaign_exists(campaign_id).await? {
            return Err(CoordinatorError::NotFound(format!("no campaign with id {campaign_id}")).into());
        }
        let permit = self.watch_permits.clone().try_acquire_owned().map_err(|_| {
            CoordinatorError::ResourceExhausted(format!(
                "{MAX_WATCH_STREAMS} watch streams are open; close one or poll ListRuns instead"
            ))
        })?;
        let api = self.clone();
        let mut changes = self.scheduler.subscribe();
        let stopped = self.scheduler.stopper().stopped();
        let (tx, rx) = tokio::sync::mpsc::channel(16);
        let updates = async move {
            let _permit = permit;
            loop {
                changes.borrow_and_update();
                let progress = api.progress(campaign_id).await.map_err(Status::from);
                let finished = progress.as_ref().map(|p| p.finished).unwrap_or(true);
                if tx.send(progress).await.is_err() || finished {
                    return;
                }
                tokio::time::sleep(WATCH_MIN_INTERVAL).await;
                // Wake on the next change, or every few seconds to refresh the evaluation count.
                let _ = tokio::time::timeout(Duration::from_secs(2), changes.changed()).await;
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
        request: Request<pb::RunRequest>,
    ) -> Result<Response<pb::FitnessHistoryResponse>, Status> {
        let run_id = run_of(&request.into_inner())?;
        Ok(Response::new(convert::history_to(&self.scheduler.store().history(run_id).await?)))
    }

    async fn lineage(&self, request: Request<pb::LineageRequest>) -> Result<Response<pb::LineageResponse>, Status> {
        let genome_id = convert::genome_id_from(request.into_inner().genome_id, "genome_id")?;
        Ok(Response::new(convert::lineage_to(&self.scheduler.store().lineage(genome_id).await?)))
    }

    async fn best_genomes(
        &self,
        request: Request<pb::BestGenomesRequest>,
    ) -> Result<Response<pb::BestGenomesResponse>, Status> {
        let r = request.into_inner();
        let run_id = convert::run_id_from(r.run_id, "run_id")?;
        let limit = if r.limit == 0 { 1 } else { r.limit.min(MAX_BEST) };
        Ok(Response::new(convert::best_to(&self.scheduler.store().best_genomes(run_id, limit).await?, limit)))
    }

    async fn get_scenario(
        &self,
        request: Request<pb::GetScenarioRequest>,
    ) -> Result<Response<pb::GetScenarioResponse>, Status> {
        let hash = request.into_inner().scenario_hash;
        let hash = required(&hash, "scenario_hash")?;
        Ok(Response::new(convert::scenario_to(self.scheduler.store().scenario(hash).await?)))
    }

    async fn audit(&self, request: Request<pb::RunRequest>) -> Result<Response<pb::AuditResponse>, Status> {
        let run_id = run_of(&request.into_inner())?;
        Ok(Response::new(convert::audit_to(&self.scheduler.store().audit(run_id).await?)))
    }

    async fn get_info(&self, _request: Request<pb::GetInfoRequest>) -> Result<Response<pb::Info>, Status> {
        Ok(Response::new(convert::info_to(&self.info)))
    }
}

#[cfg(test)]
mod tests {
    //! Arbitrary requests sent straight to the handlers (no network): every one is answered, with a
    //! response or a status, and none panics. Sizes that issue-level limits do not bound yet (population,
    //! seeds, tournament size) are kept small here so that each case stays fast.

    use std::sync::LazyLock;

    use evoadapt_proto::v1::campaign_service_server::CampaignService;
    use evoadapt_proto::v1::worker_service_server::WorkerService;
    use proptest::prelude::*;

    use super::*;
    use crate::scheduler::SchedulerConfig;
    use crate::store::Store;

    struct Services {
        workers: WorkerApi,
        campaigns: CampaignApi,
        worker_id: String,
        secret: String,
        lease_id: String,
        _dir: tempfile::TempDir,
    }

    static RUNTIME: LazyLock<tokio::runtime::Runtime> = LazyLock::new(|| {
        tokio::runtime::Builder::new_multi_thread().worker_threads(1).enable_all().build().expect("runtime")
    });

    static SERVICES: LazyLock<Services> = LazyLock::new(|| RUNTIME.block_on(services()));

    /// A coordinator's services with one small campaign, one registered worker and one lease out.
    async fn services() -> Services {
        let dir = tempfile::tempdir().expect("tempdir");
        let (store, connection) = Store::open(&dir.path().join("a.db")).await.expect("open");
        let config = SchedulerConfig {
            lease_timeout: Duration::from_secs(600),
            max_lease_tasks: 64,
            max_wait: Duration::from_millis(5),
            max_lease_age: Duration::from_secs(6000),
        };
        let scheduler =
            Scheduler::resume(store, connection, config, crate::stop::Stopper::default()).await.expect("resume");
        let spec = crate::CampaignSpec {
            presets: vec!["tiny".into()],
            seeds: vec![1],
            ga: crate::GaConfig { population: 6, generations: 2, ..Default::default() },
            ..Default::default()
        };
        scheduler.create_campaign(&spec).await.expect("campaign");
        let session = scheduler
            .register("t", 1, evoadapt_proto::PROTOCOL_VERSION, evoadapt_sim::SIM_VERSION)
            .await
            .expect("register");
        let grant = scheduler.lease(&session, 2, Duration::ZERO).await.expect("lease").expect("work");
        Services {
            workers: WorkerApi::new(scheduler.clone(), Duration::from_secs(600)),
            campaigns: CampaignApi::new(
                scheduler,
                convert::ServiceInfo {
                    max_message_bytes: 1 << 22,
                    lease_timeout: Duration::from_secs(600),
                    max_lease_age: Duration::from_secs(6000),
                    max_lease_tasks: 64,
                    token_required: false,
                },
            ),
            worker_id: session.worker_id.clone(),
            secret: session.secret.expose().to_owned(),
            lease_id: grant.lease_id,
            _dir: dir,
        }
    }

    fn id() -> impl Strategy<Value = u64> {
        prop_oneof![Just(0u64), 1u64..4, Just(1 << 40), Just((1 << 40) + 1), any::<u64>()]
    }

    fn text(known: &'static str) -> impl Strategy<Value = String> {
        prop_oneof![Just(String::new()), Just(known.to_owned()), "[a-z0-9-]{0,12}"]
    }

    fn metrics() -> impl Strategy<Value = Option<pb::Metrics>> {
        let number = prop_oneof![any::<f64>(), 0.0f64..300.0, Just(f64::NAN), Just(-0.0)];
        proptest::option::of(
            (number.clone(), number.clone(), number.clone(), number.clone(), number, -1i32..5).prop_map(
                |(fitness, distance_m, mean_cross_track_m, max_cross_track_m, sim_time_s, stop)| pb::Metrics {
                    fitness,
                    distance_m,
                    mean_cross_track_m,
                    max_cross_track_m,
                    sim_time_s,
                    stop,
                },
            ),
        )
    }

    fn genes() -> impl Strategy<Value = pb::Genes> {
        proptest::array::uniform9(prop_oneof![any::<f64>(), -1.0f64..11.0])
            .prop_map(|g| evoadapt_proto::convert::genes_to(&evoadapt_sim::Genome::from_array(g)))
    }

    fn campaign() -> impl Strategy<Value = pb::CampaignSpec> {
        use proptest::option::of;
        let ga = (
            of(0u32..12),
            of(0u32..3),
            -1i32..4,
            of(0u32..6),
            of(0u32..6),
            of(any::<f64>()),
            of(0.0f64..1.0),
            -1i32..4,
            -1i32..5,
            of(any::<f64>()),
        )
            .prop_map(
                |(population, generations, selection, tournament_size, elites, m, c, mutation, crossover, sigma)| {
                    pb::GaConfig {
                        population,
                        generations,
                        selection,
                        tournament_size,
                        elites,
                        mutation_rate: m,
                        crossover_rate: c,
                        mutation,
                        crossover,
                        mutation_sigma_fraction: sigma,
                    }
                },
            );
        let presets = proptest::collection::vec(prop_oneof![Just("tiny".to_owned()), "[a-z]{0,6}"], 0..2);
        let scenarios = proptest::collection::vec(
            prop_oneof![Just(evoadapt_sim::Scenario::preset("tiny").expect("tiny").canonical_json()), ".{0,20}"],
            0..2,
        );
        (
            proptest::option::of(ga),
            proptest::collection::vec(any::<u64>(), 0..3),
            presets,
            scenarios,
            proptest::collection::vec(any::<u64>(), 0..2),
            0u32..3,
            -1i32..5,
            proptest::collection::vec(genes(), 0..2),
        )
            .prop_map(|(ga, seeds, presets, scenarios_json, path_seeds, k, path_regime, initial_genomes)| {
                pb::CampaignSpec {
                    name: "p".into(),
                    seeds,
                    presets,
                    scenarios_json,
                    path_seeds,
                    ga,
                    scenarios_per_genome: Some(k),
                    path_regime,
                    initial_genomes,
                    verification: None,
                }
            })
    }

    fn answered<T>(result: Result<Response<T>, Status>) {
        // Either outcome is fine; reaching here without a panic is the property.
        let _ = result.map(Response::into_inner);
    }

    #[test]
    fn watch_streams_are_bounded_and_a_closed_one_frees_its_place() {
        RUNTIME.block_on(async {
            let s = services().await;
            let request = || Request::new(pb::WatchCampaignRequest { campaign_id: 1 });
            let mut open = Vec::new();
            for _ in 0..MAX_WATCH_STREAMS {
                open.push(s.campaigns.watch_campaign(request()).await.expect("within the bound"));
            }
            let Err(refused) = s.campaigns.watch_campaign(request()).await else {
                panic!("one stream too many was accepted")
            };
            assert_eq!(refused.code(), tonic::Code::ResourceExhausted, "{refused:?}");
            drop(open.pop());
            let deadline = std::time::Instant::now() + Duration::from_secs(5);
            while s.campaigns.watch_campaign(request()).await.is_err() {
                assert!(std::time::Instant::now() < deadline, "a closed stream frees its place within seconds");
                tokio::time::sleep(Duration::from_millis(50)).await;
            }
        });
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 96, ..ProptestConfig::default() })]

        #[test]
        fn no_worker_request_panics_a_handler(
            worker in text("known"),
            secret in text("known"),
            lease in text("known"),
            max_tasks in any::<u32>(),
            results in proptest::collection::vec((id(), 0u32..3, metrics()), 0..4),
        ) {
            let s = &*SERVICES;
            let worker = if worker == "known" { s.worker_id.clone() } else { worker };
            let lease = if lease == "known" { s.lease_id.clone() } else { lease };
            let session_secret = if secret == "known" { s.secret.clone() } else { secret };
            RUNTIME.block_on(async {
                let results = results
                    .into_iter()
                    .map(|(genome_id, scenario_index, metrics)| pb::EvaluationResult { genome_id, scenario_index, metrics })
                    .collect();
                answered(s.workers.submit(Request::new(pb::SubmitRequest { worker_id: worker.clone(), session_secret: session_secret.clone(), lease_id: lease.clone(), results })).await);
                answered(s.workers.heartbeat(Request::new(pb::HeartbeatRequest { worker_id: worker.clone(), session_secret: session_secret.clone(), lease_ids: vec![lease.clone()] })).await);
                answered(s.workers.lease(Request::new(pb::LeaseRequest { worker_id: worker.clone(), session_secret: session_secret.clone(), max_tasks: max_tasks % 3, wait_ms: 0 })).await);
                if lease != s.lease_id {
                    answered(s.workers.release(Request::new(pb::ReleaseRequest { worker_id: worker, session_secret, lease_id: lease })).await);
                }
            });
        }

        #[test]
        fn no_campaign_request_panics_a_handler(run in id(), genome in id(), limit in any::<u32>(), hash in text("x")) {
            let s = &*SERVICES;
            RUNTIME.block_on(async {
                let request = || Request::new(pb::RunRequest { run_id: run });
                answered(s.campaigns.get_run(request()).await);
                answered(s.campaigns.fitness_history(request()).await);
                answered(s.campaigns.pause_run(request()).await);
                answered(s.campaigns.resume_run(request()).await);
                answered(s.campaigns.list_runs(Request::new(pb::ListRunsRequest { campaign_id: run })).await);
                answered(s.campaigns.best_genomes(Request::new(pb::BestGenomesRequest { run_id: run, limit })).await);
                answered(s.campaigns.lineage(Request::new(pb::LineageRequest { genome_id: genome })).await);
                answered(s.campaigns.get_scenario(Request::new(pb::GetScenarioRequest { scenario_hash: hash })).await);
                if let Ok(stream) = s.campaigns.watch_campaign(Request::new(pb::WatchCampaignRequest { campaign_id: genome })).await {
                    drop(stream);
                }
            });
        }

        #[test]
        fn no_campaign_spec_panics_create_campaign(spec in proptest::option::of(campaign())) {
            let s = &*SERVICES;
            RUNTIME.block_on(async {
                answered(s.campaigns.create_campaign(Request::new(pb::CreateCampaignRequest { spec })).await);
            });
        }
    }
}
