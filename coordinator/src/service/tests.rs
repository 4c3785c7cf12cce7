//! Arbitrary requests sent straight to the handlers (no network): every one is answered, with a
//! response or a status, and none panics. Sizes are kept small so that each case stays fast; the limits on
//! them are tested in `campaign::tests` and `tests/bad_requests.rs`.

use std::sync::LazyLock;

use evoadapt_proto::v1::campaign_service_server::CampaignService;
use evoadapt_proto::v1::worker_service_server::WorkerService;
use proptest::prelude::*;

use super::*;
use crate::scheduler::{LeaseSize, SchedulerConfig};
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
        bind_worker_names: false,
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
        .register("t", 1, evoadapt_proto::PROTOCOL_VERSION, evoadapt_sim::SIM_VERSION, None, None)
        .await
        .expect("register");
    let grant = scheduler.lease(&session, LeaseSize::up_to(2), Duration::ZERO).await.expect("lease").expect("work");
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
    let numbers = (number.clone(), number.clone(), number.clone(), number.clone(), number.clone(), number);
    proptest::option::of((numbers, -1i32..5).prop_map(
        |((fitness, distance_m, mean_cross_track_m, max_cross_track_m, sim_time_s, still_s), stop)| pb::Metrics {
            fitness,
            distance_m,
            mean_cross_track_m,
            max_cross_track_m,
            sim_time_s,
            still_s,
            stop,
        },
    ))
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
                max_task_failures: None,
                fitness_aggregate: path_regime,
                // Arbitrary, out-of-range values included: the handler refuses them, it never panics.
                validation: Some(pb::ValidationPolicy { scenarios: Some(k * 40), candidates: Some(k) }),
                mix_variants: k % 2 == 1,
                noise_regime: path_regime,
                // Off, on, and more genomes or scenarios than allowed.
                racing: (k > 0).then_some(pb::RacingPolicy { top: Some(k * k * 3), scenarios: Some(k * 31) }),
                // Every kind, unknown ones and out-of-range step sizes included.
                strategy: Some(pb::Strategy {
                    kind: path_regime,
                    sigma0: Some(f64::from(k) - 1.0),
                    f: (k == 1).then_some(3.0),
                    objectives: (0..k % 4)
                        .map(|i| ["distance_m:max", "fitness:min", "fitness:max"][i as usize % 3].into())
                        .collect(),
                    eta_c: (k == 2).then_some(0.0),
                    ..pb::Strategy::default()
                }),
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
        // Requests as if from client address 10.0.0.`client`.
        let request = |client: u8| {
            let mut request = Request::new(pb::WatchCampaignRequest { campaign_id: 1 });
            request.extensions_mut().insert(tonic::transport::server::TcpConnectInfo {
                local_addr: None,
                remote_addr: Some(std::net::SocketAddr::from(([10, 0, 0, client], 40000))),
            });
            request
        };
        let mut open = Vec::new();
        for _ in 0..MAX_WATCH_STREAMS_PER_CLIENT {
            open.push(s.campaigns.watch_campaign(request(0)).await.expect("within the client's bound"));
        }
        let Err(greedy) = s.campaigns.watch_campaign(request(0)).await else {
            panic!("one client got more than its share of streams")
        };
        assert_eq!(greedy.code(), tonic::Code::ResourceExhausted, "{greedy:?}");
        assert!(greedy.message().contains("the most one client may"), "{greedy:?}");
        let mut client = 1;
        while open.len() < MAX_WATCH_STREAMS {
            match s.campaigns.watch_campaign(request(client)).await {
                Ok(stream) => open.push(stream),
                Err(_) => client += 1,
            }
        }
        let Err(refused) = s.campaigns.watch_campaign(request(client + 1)).await else {
            panic!("one stream too many was accepted")
        };
        assert_eq!(refused.code(), tonic::Code::ResourceExhausted, "{refused:?}");
        assert!(refused.message().starts_with(&format!("{MAX_WATCH_STREAMS} watch streams are open")), "{refused:?}");
        drop(open.remove(0));
        let deadline = std::time::Instant::now() + Duration::from_secs(5);
        while s.campaigns.watch_campaign(request(0)).await.is_err() {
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
        failures in proptest::collection::vec((id(), 0u32..3, text("reason")), 0..3),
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
            answered(s.workers.lease(Request::new(pb::LeaseRequest { worker_id: worker.clone(), session_secret: session_secret.clone(), max_tasks: max_tasks % 3, wait_ms: 0, min_tasks: max_tasks.rotate_left(16) })).await);
            if lease != s.lease_id {
                let failures = failures
                    .into_iter()
                    .map(|(genome_id, scenario_index, reason)| pb::TaskFailure { genome_id, scenario_index, reason })
                    .collect();
                answered(s.workers.release(Request::new(pb::ReleaseRequest { worker_id: worker, session_secret, lease_id: lease, failures })).await);
            }
        });
    }

    #[test]
    fn no_campaign_request_panics_a_handler(run in id(), genome in id(), limit in any::<u32>(), hash in text("x")) {
        let s = &*SERVICES;
        RUNTIME.block_on(async {
            let request = || Request::new(pb::RunRequest { run_id: run });
            answered(s.campaigns.get_run(request()).await);
            answered(s.campaigns.fitness_history(Request::new(pb::HistoryRequest { run_id: run, page_size: limit, page_token: hash.clone() })).await);
            answered(s.campaigns.pause_run(request()).await);
            answered(s.campaigns.resume_run(request()).await);
            answered(s.campaigns.list_runs(Request::new(pb::ListRunsRequest { campaign_id: run })).await);
            answered(s.campaigns.best_genomes(Request::new(pb::BestGenomesRequest { run_id: run, limit, page_token: hash.clone(), generation: Some(limit % 3) })).await);
            answered(s.campaigns.pareto_front(Request::new(pb::ParetoFrontRequest { run_id: run, generation: Some(limit % 3), page_size: limit, page_token: hash.clone() })).await);
            answered(s.campaigns.list_evaluations(Request::new(pb::ListEvaluationsRequest { run_id: run, page_size: limit, page_token: hash.clone() })).await);
            answered(s.campaigns.list_validations(Request::new(pb::ListValidationsRequest { run_id: run, page_size: limit, page_token: hash.clone() })).await);
            answered(s.campaigns.audit(Request::new(pb::AuditRequest { run_id: run, page_size: limit, page_token: hash.clone() })).await);
            answered(s.campaigns.lineage(Request::new(pb::LineageRequest { genome_id: genome, page_size: limit, page_token: hash.clone(), max_depth: limit % 4 })).await);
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
