//! Bad requests — missing fields, unknown ids, invalid values, foreign leases — get the right status code and a precise message, write nothing, and leave the
//! coordinator serving.

mod common;

use common::*;
use evoadapt_proto::v1 as pb;
use evoadapt_proto::v1::campaign_service_client::CampaignServiceClient;
use evoadapt_proto::v1::worker_service_client::WorkerServiceClient;
use tonic::Code;
use tonic::transport::Channel;

struct Fixture {
    _dir: tempfile::TempDir,
    coordinator: Coordinator,
}

fn fixture() -> Fixture {
    let dir = tempfile::tempdir().expect("tempdir");
    let coordinator = start_coordinator(&dir.path().join("bad.db"), "127.0.0.1:0", &["--max-message-bytes", "65536"]);
    Fixture { _dir: dir, coordinator }
}

async fn clients(url: &str) -> (WorkerServiceClient<Channel>, CampaignServiceClient<Channel>) {
    let channel =
        tonic::transport::Endpoint::from_shared(url.to_owned()).expect("url").connect().await.expect("connect");
    (WorkerServiceClient::new(channel.clone()), CampaignServiceClient::new(channel))
}

fn register_request() -> pb::RegisterRequest {
    pb::RegisterRequest {
        protocol_version: evoadapt_proto::PROTOCOL_VERSION.into(),
        sim_version: evoadapt_sim::SIM_VERSION.into(),
        name: "test".into(),
        threads: 1,
    }
}

fn small_campaign() -> pb::CampaignSpec {
    pb::CampaignSpec {
        name: "bad-requests".into(),
        seeds: vec![1],
        presets: vec!["tiny".into()],
        ga: Some(pb::GaConfig { population: Some(2), generations: Some(1), ..Default::default() }),
        ..Default::default()
    }
}

fn assert_status<T: std::fmt::Debug>(result: Result<T, tonic::Status>, code: Code, needle: &str) {
    let status = result.expect_err("the request must be refused");
    assert_eq!(status.code(), code, "{status:?}");
    assert!(status.message().contains(needle), "message {:?} should mention {needle:?}", status.message());
}

/// A real lease over one task and the metrics a correct worker would send for it.
async fn lease_one(
    worker: &mut WorkerServiceClient<Channel>,
    me: &pb::RegisterResponse,
) -> (pb::LeaseResponse, pb::Metrics) {
    let lease = worker
        .lease(pb::LeaseRequest {
            worker_id: me.worker_id.clone(),
            session_secret: me.session_secret.clone(),
            max_tasks: 1,
            wait_ms: 5000,
            min_tasks: 0,
        })
        .await
        .expect("lease")
        .into_inner();
    assert_eq!(lease.tasks.len(), 1);
    let task = &lease.tasks[0];
    let scenario: evoadapt_sim::Scenario = serde_json::from_str(&lease.scenarios[&task.scenario_hash]).expect("json");
    let g = task.genes.expect("genes");
    let genome =
        evoadapt_sim::Genome::from_array([g.w_v, g.w_omega, g.o_v, g.o_omega, g.l_b, g.l_min, g.l_max, g.w_l, g.o_l]);
    let m = evoadapt_sim::evaluate(&genome, &scenario).expect("valid");
    (lease, evoadapt_proto::convert::metrics_to(&m))
}

fn submit_one(me: &pb::RegisterResponse, lease: &pb::LeaseResponse, metrics: pb::Metrics) -> pb::SubmitRequest {
    pb::SubmitRequest {
        worker_id: me.worker_id.clone(),
        session_secret: me.session_secret.clone(),
        lease_id: lease.lease_id.clone(),
        results: vec![pb::EvaluationResult {
            genome_id: lease.tasks[0].genome_id,
            scenario_index: lease.tasks[0].scenario_index,
            metrics: Some(metrics),
        }],
    }
}

#[test]
fn bad_requests_are_refused_precisely_and_write_nothing() {
    let f = fixture();
    let url = f.coordinator.url.clone();
    block_on(async move {
        let (mut worker, mut campaigns) = clients(&url).await;

        // Versions.
        let mut other = register_request();
        other.sim_version = "evoadapt-sim/0".into();
        assert_status(worker.register(other).await, Code::FailedPrecondition, "evoadapt-sim/0");
        let mut other = register_request();
        other.protocol_version = "evoadapt.v0".into();
        assert_status(worker.register(other).await, Code::FailedPrecondition, "protocol");

        // Malformed campaigns.
        let mut spec = small_campaign();
        spec.ga.as_mut().expect("ga").population = Some(0);
        let bad = |spec: pb::CampaignSpec| pb::CreateCampaignRequest { spec: Some(spec) };
        assert_status(campaigns.create_campaign(bad(spec)).await, Code::InvalidArgument, "ga.population");
        let mut spec = small_campaign();
        spec.ga.as_mut().expect("ga").generations = Some(0);
        spec.ga.as_mut().expect("ga").population = Some(2);
        assert_status(campaigns.create_campaign(bad(spec)).await, Code::InvalidArgument, "ga.generations");
        let mut spec = small_campaign();
        spec.ga.as_mut().expect("ga").mutation_rate = Some(1.5);
        assert_status(campaigns.create_campaign(bad(spec)).await, Code::InvalidArgument, "ga.mutation_rate");
        let mut spec = small_campaign();
        spec.ga.as_mut().expect("ga").crossover_rate = Some(-0.1);
        assert_status(campaigns.create_campaign(bad(spec)).await, Code::InvalidArgument, "ga.crossover_rate");
        let mut spec = small_campaign();
        spec.presets = vec!["papr".into()];
        assert_status(campaigns.create_campaign(bad(spec)).await, Code::InvalidArgument, "known presets");
        let mut spec = small_campaign();
        spec.path_regime = 77;
        assert_status(campaigns.create_campaign(bad(spec)).await, Code::InvalidArgument, "spec.path_regime");
        let mut spec = small_campaign();
        spec.initial_genomes =
            vec![pb::Genes { w_v: f64::NAN, l_b: 2.0, l_min: 1.0, l_max: 3.0, ..Default::default() }];
        assert_status(campaigns.create_campaign(bad(spec)).await, Code::InvalidArgument, "gene w_v");
        let mut spec = small_campaign();
        spec.initial_genomes = vec![pb::Genes { w_l: 7.0, l_b: 2.0, l_min: 1.0, l_max: 3.0, ..Default::default() }];
        assert_status(campaigns.create_campaign(bad(spec)).await, Code::InvalidArgument, "gene w_l = 7");
        let mut inverted = evoadapt_sim::Scenario::default();
        if let evoadapt_sim::Schedule::Outages(p) = &mut inverted.localization.schedule {
            p.gap_s = [30.0, 15.0];
        }
        let mut spec = small_campaign();
        spec.presets.clear();
        spec.scenarios_json = vec![inverted.canonical_json()];
        assert_status(
            campaigns.create_campaign(bad(spec)).await,
            Code::InvalidArgument,
            "gap_s is invalid: range is inverted",
        );
        let mut spec = small_campaign();
        spec.scenarios_json = vec!["{\"not\": \"a scenario\"}".into()];
        assert_status(campaigns.create_campaign(bad(spec)).await, Code::InvalidArgument, "scenarios_json[0]");
        assert_status(
            campaigns.create_campaign(pb::CreateCampaignRequest { spec: None }).await,
            Code::InvalidArgument,
            "spec is missing",
        );

        // Unknown ids.
        assert_status(campaigns.get_run(pb::RunRequest { run_id: 999 }).await, Code::NotFound, "no run with id 999");
        assert_status(campaigns.get_run(pb::RunRequest { run_id: 0 }).await, Code::InvalidArgument, "run_id");
        assert_status(
            campaigns.lineage(pb::LineageRequest { genome_id: 12345, ..Default::default() }).await,
            Code::NotFound,
            "genome",
        );
        assert_status(
            campaigns.get_scenario(pb::GetScenarioRequest { scenario_hash: "abc".into() }).await,
            Code::NotFound,
            "scenario",
        );
        assert_status(
            worker
                .lease(pb::LeaseRequest {
                    worker_id: "nobody".into(),
                    session_secret: "x".into(),
                    max_tasks: 1,
                    wait_ms: 0,
                    min_tasks: 0,
                })
                .await,
            Code::NotFound,
            "unknown worker",
        );

        // Nothing was written by any of the above.
        assert!(runs(&f.coordinator.db).is_empty());

        // A real campaign and two workers.
        let created = campaigns
            .create_campaign(pb::CreateCampaignRequest { spec: Some(small_campaign()) })
            .await
            .expect("valid campaign")
            .into_inner();
        assert_eq!(created.run_ids.len(), 1);
        let alice = worker.register(register_request()).await.expect("register").into_inner();
        let bob = worker.register(register_request()).await.expect("register").into_inner();
        let (lease, metrics) = lease_one(&mut worker, &alice).await;

        let bad_metrics = |f: &dyn Fn(&mut pb::Metrics)| {
            let mut m = metrics;
            f(&mut m);
            m
        };
        assert_status(
            worker.submit(submit_one(&alice, &lease, bad_metrics(&|m| m.fitness = f64::NAN))).await,
            Code::InvalidArgument,
            "fitness must be a finite number",
        );
        assert_status(
            worker.submit(submit_one(&alice, &lease, bad_metrics(&|m| m.distance_m = f64::INFINITY))).await,
            Code::InvalidArgument,
            "distance_m",
        );
        assert_status(
            worker.submit(submit_one(&alice, &lease, bad_metrics(&|m| m.mean_cross_track_m = f64::NEG_INFINITY))).await,
            Code::InvalidArgument,
            "mean_cross_track_m",
        );
        assert_status(
            worker.submit(submit_one(&alice, &lease, bad_metrics(&|m| m.fitness += 1.0))).await,
            Code::InvalidArgument,
            "inconsistent",
        );
        assert_status(
            worker.submit(submit_one(&alice, &lease, bad_metrics(&|m| m.stop = 42))).await,
            Code::InvalidArgument,
            "unknown value 42",
        );
        assert_status(worker.submit(submit_one(&bob, &lease, metrics)).await, Code::PermissionDenied, "another worker");
        // Knowing alice's worker id and lease id is not enough: without her secret, bob is refused.
        let mut posing = submit_one(&alice, &lease, metrics);
        posing.session_secret = bob.session_secret.clone();
        assert_status(worker.submit(posing).await, Code::Unauthenticated, "session secret");
        let mut missing = submit_one(&alice, &lease, metrics);
        missing.session_secret.clear();
        assert_status(worker.submit(missing).await, Code::InvalidArgument, "session_secret is missing");
        let mut unknown = submit_one(&alice, &lease, metrics);
        unknown.lease_id = "l-nope".into();
        assert_status(worker.submit(unknown).await, Code::NotFound, "unknown lease");
        let mut foreign = submit_one(&alice, &lease, metrics);
        foreign.results[0].genome_id += 1000;
        assert_status(worker.submit(foreign).await, Code::InvalidArgument, "not part of lease");
        let mut huge = submit_one(&alice, &lease, metrics);
        huge.worker_id = "x".repeat(100_000);
        let status = worker.submit(huge).await.expect_err("oversized");
        assert_eq!(status.code(), Code::OutOfRange, "{status:?}");
        assert!(status.message().contains("limit"), "{status:?}");

        // Nothing stored yet; the coordinator still serves, and the valid result is accepted once.
        assert_eq!(evaluation_stats(&f.coordinator.db).0, 0);
        let ok = worker.submit(submit_one(&alice, &lease, metrics)).await.expect("valid").into_inner();
        assert_eq!((ok.accepted, ok.duplicates), (1, 0));
        let again = worker.submit(submit_one(&alice, &lease, metrics)).await.expect("duplicate").into_inner();
        assert_eq!((again.accepted, again.duplicates), (0, 1));
        assert_eq!(evaluation_stats(&f.coordinator.db).0, 1);
    });
}

#[test]
fn campaigns_that_would_exhaust_the_coordinator_are_refused_and_it_keeps_serving() {
    let f = fixture();
    let url = f.coordinator.url.clone();
    block_on(async move {
        let (mut worker, mut campaigns) = clients(&url).await;
        let started = std::time::Instant::now();
        let with = |edit: &dyn Fn(&mut pb::CampaignSpec)| {
            let mut spec = small_campaign();
            edit(&mut spec);
            pb::CreateCampaignRequest { spec: Some(spec) }
        };
        let huge = with(&|s| {
            s.seeds = (0..5000).collect();
            s.ga = Some(pb::GaConfig { population: Some(100_000), generations: Some(1), ..Default::default() });
        });
        assert_status(campaigns.create_campaign(huge).await, Code::InvalidArgument, "5000 runs, at most 1000");
        let many_paths = with(&|s| s.path_seeds = (0..5000).collect());
        assert_status(campaigns.create_campaign(many_paths).await, Code::InvalidArgument, "at most 1000 per campaign");
        let wedging = with(&|s| {
            s.ga = Some(pb::GaConfig {
                population: Some(2),
                generations: Some(1),
                tournament_size: Some(4_000_000_000),
                ..Default::default()
            })
        });
        assert_status(campaigns.create_campaign(wedging).await, Code::InvalidArgument, "ga.tournament_size");
        let mut far = evoadapt_sim::Scenario::preset("tiny").expect("tiny");
        far.path = evoadapt_sim::PathSpec {
            shape: evoadapt_sim::PathShape::Waypoints(vec![[0.0, 0.0], [1e12, 0.0]]),
            spacing_m: 0.25,
        };
        let far = with(&|s| {
            s.presets.clear();
            s.scenarios_json = vec![serde_json::to_string(&far).expect("json")];
        });
        assert_status(campaigns.create_campaign(far).await, Code::InvalidArgument, "samples");
        let mut fine = evoadapt_sim::Scenario::preset("tiny").expect("tiny");
        fine.path.spacing_m = 1e-7;
        let fine = with(&|s| {
            s.presets.clear();
            s.scenarios_json = vec![serde_json::to_string(&fine).expect("json")];
        });
        assert_status(campaigns.create_campaign(fine).await, Code::InvalidArgument, "raise spacing_m");
        let mut typo = serde_json::to_value(evoadapt_sim::Scenario::preset("tiny").expect("tiny")).expect("json");
        typo["horizon"] = serde_json::json!(10.0);
        let typo = with(&|s| {
            s.presets.clear();
            s.scenarios_json = vec![typo.to_string()];
        });
        assert_status(campaigns.create_campaign(typo).await, Code::InvalidArgument, "unknown field `horizon`");
        let mut threads = register_request();
        threads.threads = u32::MAX;
        assert_status(worker.register(threads).await, Code::InvalidArgument, "threads must lie in 1..=1024");
        eprintln!("six exhausting requests refused in {:?}", started.elapsed());
        assert!(started.elapsed() < std::time::Duration::from_secs(10), "refused before any work");
        assert!(runs(&f.coordinator.db).is_empty(), "nothing was written");
        campaigns
            .create_campaign(pb::CreateCampaignRequest { spec: Some(small_campaign()) })
            .await
            .expect("still serving");
    });
}

#[test]
fn health_checking_and_reflection_answer_any_grpc_client() {
    use tonic_health::pb::health_check_response::ServingStatus;
    use tonic_reflection::pb::v1::server_reflection_request::MessageRequest;
    use tonic_reflection::pb::v1::server_reflection_response::MessageResponse;
    use tonic_reflection::pb::v1::{ServerReflectionRequest, server_reflection_client::ServerReflectionClient};

    let f = fixture();
    let url = f.coordinator.url.clone();
    block_on(async move {
        let channel = tonic::transport::Endpoint::from_shared(url).expect("url").connect().await.expect("connect");
        let mut health = tonic_health::pb::health_client::HealthClient::new(channel.clone());
        for service in ["", "evoadapt.v1.WorkerService", "evoadapt.v1.CampaignService"] {
            let request = tonic_health::pb::HealthCheckRequest { service: service.into() };
            let status = health.check(request).await.expect("health").into_inner().status;
            assert_eq!(status, ServingStatus::Serving as i32, "{service:?}");
        }
        let mut reflection = ServerReflectionClient::new(channel);
        let request = ServerReflectionRequest {
            host: String::new(),
            message_request: Some(MessageRequest::ListServices(String::new())),
        };
        let mut answers =
            reflection.server_reflection_info(tokio_stream::iter([request])).await.expect("reflection").into_inner();
        let answer = answers.message().await.expect("answer").expect("one message");
        let Some(MessageResponse::ListServicesResponse(list)) = answer.message_response else {
            panic!("unexpected reflection answer {answer:?}")
        };
        let names: Vec<String> = list.service.into_iter().map(|s| s.name).collect();
        for wanted in ["evoadapt.v1.WorkerService", "evoadapt.v1.CampaignService", "grpc.health.v1.Health"] {
            assert!(names.iter().any(|n| n == wanted), "{wanted} in {names:?}");
        }
    });
}
