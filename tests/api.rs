//! The API as a client in another language meets it: optional fields mean the documented defaults,
//! reflection in both versions without a token, `GetInfo`, `NOT_FOUND` for unknown campaigns, the limit
//! `BestGenomes` applied, "no best yet" as an unset field, and campaign-wide progress that only grows.

mod common;

use common::*;
use evoadapt_coordinator::campaign::DEFAULT_SCENARIOS_PER_GENOME;
use evoadapt_proto::auth::{ClientAuth, Token};
use evoadapt_proto::v1 as pb;
use evoadapt_proto::v1::campaign_service_client::CampaignServiceClient;
use tonic::Code;
use tonic::service::interceptor::InterceptedService;
use tonic::transport::Channel;

const TOKEN: &str = "api-test-token-0123456789";

type Client = CampaignServiceClient<InterceptedService<Channel, ClientAuth>>;

async fn channel(url: &str) -> Channel {
    tonic::transport::Endpoint::from_shared(url.to_owned()).expect("url").connect().await.expect("connect")
}

async fn client(url: &str) -> Client {
    let token = Token::new(TOKEN).expect("token");
    CampaignServiceClient::with_interceptor(channel(url).await, ClientAuth::new(Some(&token)))
}

fn tiny(ga: pb::GaConfig) -> pb::CreateCampaignRequest {
    pb::CreateCampaignRequest {
        spec: Some(pb::CampaignSpec {
            name: "api".into(),
            seeds: vec![1],
            presets: vec!["tiny".into()],
            ga: Some(ga),
            ..Default::default()
        }),
    }
}

#[test]
fn the_api_keeps_its_documented_promises() {
    let dir = tempfile::tempdir().expect("tempdir");
    let token_file = dir.path().join("token");
    std::fs::write(&token_file, TOKEN).expect("write");
    let coordinator = start_coordinator(
        &dir.path().join("api.db"),
        "127.0.0.1:0",
        &["--token-file", token_file.to_str().expect("utf-8")],
    );
    let url = coordinator.url.clone();
    block_on(async move {
        // Reflection answers in both versions, without the token.
        use tonic_reflection::pb::v1alpha::server_reflection_client::ServerReflectionClient;
        use tonic_reflection::pb::v1alpha::server_reflection_request::MessageRequest;
        use tonic_reflection::pb::v1alpha::server_reflection_response::MessageResponse;
        let mut reflection = ServerReflectionClient::new(channel(&url).await);
        let request = tonic_reflection::pb::v1alpha::ServerReflectionRequest {
            host: String::new(),
            message_request: Some(MessageRequest::ListServices(String::new())),
        };
        let mut answers =
            reflection.server_reflection_info(tokio_stream::iter([request])).await.expect("v1alpha").into_inner();
        let answer = answers.message().await.expect("answer").expect("one message");
        let Some(MessageResponse::ListServicesResponse(list)) = answer.message_response else {
            panic!("unexpected reflection answer {answer:?}")
        };
        assert!(list.service.iter().any(|s| s.name == "evoadapt.v1.CampaignService"), "{list:?}");

        let mut campaigns = client(&url).await;
        let info = campaigns.get_info(pb::GetInfoRequest {}).await.expect("info").into_inner();
        assert_eq!(
            (info.protocol_version.as_str(), info.sim_version.as_str()),
            (evoadapt_proto::PROTOCOL_VERSION, evoadapt_sim::SIM_VERSION)
        );
        assert_eq!((info.max_population, info.max_runs_per_campaign, info.max_worker_threads), (100_000, 1_000, 1_024));
        assert!(
            info.token_required && info.lease_timeout_ms == 30_000 && info.max_message_bytes == 4 << 20,
            "{info:?}"
        );

        // Unset fields take the defaults a campaign file gets; set ones, zero included, are literal.
        let partial = tiny(pb::GaConfig { population: Some(4), generations: Some(2), ..Default::default() });
        let created = campaigns.create_campaign(partial).await.expect("partial").into_inner();
        let literal = tiny(pb::GaConfig {
            population: Some(4),
            generations: Some(2),
            elites: Some(0),
            mutation_rate: Some(0.0),
            ..Default::default()
        });
        let literal = campaigns.create_campaign(literal).await.expect("literal").into_inner();
        let ga_of = |run: &pb::Run| -> serde_json::Value {
            serde_json::from_str::<serde_json::Value>(&run.config_json).expect("json")["ga"].clone()
        };
        let run = campaigns.get_run(pb::RunRequest { run_id: created.run_ids[0] }).await.expect("run").into_inner();
        let ga = ga_of(&run);
        assert_eq!(
            (ga["elites"].as_u64(), ga["mutation_rate"].as_f64(), ga["crossover_rate"].as_f64()),
            (Some(1), Some(0.075), Some(0.05))
        );
        let run = campaigns.get_run(pb::RunRequest { run_id: literal.run_ids[0] }).await.expect("run").into_inner();
        assert_eq!((ga_of(&run)["elites"].as_u64(), ga_of(&run)["mutation_rate"].as_f64()), (Some(0), Some(0.0)));
        assert_eq!((run.best_fitness, run.best_genome_id), (None, None), "no best before a generation completes");

        let listed = campaigns.list_campaigns(pb::ListCampaignsRequest {}).await.expect("campaigns").into_inner();
        let listed: Vec<(u64, u32, u32)> =
            listed.campaigns.iter().map(|c| (c.campaign_id, c.runs, c.ended_runs)).collect();
        assert_eq!(listed, vec![(created.campaign_id, 1, 0), (literal.campaign_id, 1, 0)]);
        let unknown = campaigns.list_runs(pb::ListRunsRequest { campaign_id: 99 }).await.expect_err("unknown");
        assert_eq!(unknown.code(), Code::NotFound, "{unknown:?}");

        // A worker finishes both; progress only grows and ends at the totals.
        let _worker = start_worker(&url, 2, &["--token-file", token_file.to_str().expect("utf-8")]);
        let mut stream = campaigns
            .watch_campaign(pb::WatchCampaignRequest { campaign_id: created.campaign_id })
            .await
            .expect("watch")
            .into_inner();
        let mut seen = Vec::new();
        while let Some(update) = stream.message().await.expect("progress") {
            seen.push((update.evaluations_done, update.generations_done));
            if update.finished {
                assert_eq!(update.evaluations_done, update.evaluations_total, "every evaluation is in");
                assert_eq!((update.generations_done, update.generations_total), (2, 2));
                break;
            }
        }
        assert!(seen.windows(2).all(|w| w[0].0 <= w[1].0 && w[0].1 <= w[1].1), "monotonic: {seen:?}");
        let best = campaigns
            .best_genomes(pb::BestGenomesRequest { run_id: created.run_ids[0], limit: 0, ..Default::default() })
            .await
            .expect("best")
            .into_inner();
        assert_eq!((best.limit, best.genomes.len()), (1, 1), "0 means the documented default");
        let all = campaigns
            .best_genomes(pb::BestGenomesRequest { run_id: created.run_ids[0], limit: 5000, ..Default::default() })
            .await
            .expect("best")
            .into_inner();
        assert_eq!(all.limit, 1000, "capped");
        let run = campaigns.get_run(pb::RunRequest { run_id: created.run_ids[0] }).await.expect("run").into_inner();
        assert!(run.best_fitness.is_some() && run.best_genome_id.is_some(), "a best once a generation is in");

        // Listings that grow with a campaign come in pages whose concatenation is the whole.
        let genome_id = all.genomes.iter().find(|g| g.generation == 1).expect("a genome of generation 1").genome_id;
        let whole = campaigns
            .lineage(pb::LineageRequest { genome_id, ..Default::default() })
            .await
            .expect("lineage")
            .into_inner();
        assert!(whole.next_page_token.is_empty() && whole.genomes.len() >= 2, "{}", whole.genomes.len());
        let (mut paged, mut token) = (Vec::new(), String::new());
        loop {
            let page = campaigns
                .lineage(pb::LineageRequest { genome_id, page_size: 1, page_token: token, ..Default::default() })
                .await
                .expect("page")
                .into_inner();
            assert_eq!(page.genomes.len(), 1);
            paged.extend(page.genomes);
            if page.next_page_token.is_empty() {
                break;
            }
            token = page.next_page_token;
        }
        assert_eq!(paged, whole.genomes);
        // max_depth keeps the genomes reachable within that many parent steps, computed here from the
        // whole lineage, in the same order.
        for depth in 1..=2u32 {
            let mut within = std::collections::BTreeSet::from([genome_id]);
            for _ in 0..depth {
                let next: Vec<u64> = whole
                    .genomes
                    .iter()
                    .filter(|g| within.contains(&g.genome_id))
                    .flat_map(|g| g.parent_ids.clone())
                    .collect();
                within.extend(next);
            }
            let bounded = campaigns
                .lineage(pb::LineageRequest { genome_id, max_depth: depth, ..Default::default() })
                .await
                .expect("bounded lineage")
                .into_inner();
            let expected: Vec<_> = whole.genomes.iter().filter(|g| within.contains(&g.genome_id)).cloned().collect();
            assert_eq!(bounded.genomes, expected, "depth {depth}");
        }
        // One generation's population, by fitness, is the whole run's listing restricted to it.
        let of_generation = campaigns
            .best_genomes(pb::BestGenomesRequest {
                run_id: created.run_ids[0],
                limit: 1000,
                generation: Some(1),
                ..Default::default()
            })
            .await
            .expect("one generation")
            .into_inner();
        let expected: Vec<_> = all.genomes.iter().filter(|g| g.generation == 1).cloned().collect();
        assert!(!expected.is_empty());
        assert_eq!(of_generation.genomes, expected);
        let history =
            |page_token: &str| pb::HistoryRequest { run_id: run.run_id, page_size: 1, page_token: page_token.into() };
        let first = campaigns.fitness_history(history("")).await.expect("history").into_inner();
        assert_eq!((first.generations.len(), first.next_page_token.is_empty()), (1, false));
        let second = campaigns.fitness_history(history(&first.next_page_token)).await.expect("history").into_inner();
        assert_eq!((second.generations[0].generation, second.next_page_token.as_str()), (1, ""));
        let forged = campaigns.fitness_history(history("not-a-token")).await.expect_err("forged token");
        assert_eq!(forged.code(), Code::InvalidArgument, "{forged:?}");

        // Best genomes page by `limit`; evaluations page too, and each carries its provenance.
        let (mut best_paged, mut token) = (Vec::new(), String::new());
        loop {
            let page = campaigns
                .best_genomes(pb::BestGenomesRequest {
                    run_id: run.run_id,
                    limit: 3,
                    page_token: token,
                    ..Default::default()
                })
                .await
                .expect("best page")
                .into_inner();
            assert!(page.genomes.len() <= 3);
            best_paged.extend(page.genomes);
            if page.next_page_token.is_empty() {
                break;
            }
            token = page.next_page_token;
        }
        assert_eq!(best_paged, all.genomes, "the pages of 3 make up the whole ranking");
        let evaluations =
            |page_token: String| pb::ListEvaluationsRequest { run_id: run.run_id, page_size: 5, page_token };
        let (mut listed, mut token) = (Vec::new(), String::new());
        loop {
            let page = campaigns.list_evaluations(evaluations(token)).await.expect("evaluations").into_inner();
            listed.extend(page.evaluations);
            if page.next_page_token.is_empty() {
                break;
            }
            token = page.next_page_token;
        }
        // Population 4 with the default K over 2 generations: 8 K evaluations, each once, in key order.
        let keys: Vec<(u64, u32)> = listed.iter().map(|e| (e.genome_id, e.scenario_index)).collect();
        assert_eq!(keys.len(), 8 * DEFAULT_SCENARIOS_PER_GENOME as usize, "{keys:?}");
        assert!(keys.windows(2).all(|w| w[0] < w[1]), "ordered, no repeats: {keys:?}");
        assert!(listed.iter().all(|e| e.metrics.is_some() && !e.worker_id.is_empty() && !e.scenario_hash.is_empty()));
        assert!(listed.iter().any(|e| e.confirmed), "the coordinator confirmed the best ones");
        let runs = campaigns.list_runs(pb::ListRunsRequest { campaign_id: 0 }).await.expect("runs").into_inner();
        assert!(runs.runs.iter().all(|r| r.config_json.is_empty()), "listings leave configurations to GetRun");
    });
}

#[test]
fn pareto_front_pages_the_first_front_a_multi_objective_run_stored() {
    let dir = tempfile::tempdir().expect("tempdir");
    let token_file = dir.path().join("token");
    std::fs::write(&token_file, TOKEN).expect("write");
    let token = ["--token-file", token_file.to_str().expect("utf-8")];
    let coordinator = start_coordinator(&dir.path().join("front.db"), "127.0.0.1:0", &token);
    let url = coordinator.url.clone();
    let _worker = start_worker(&url, 2, &token);
    block_on(async move {
        let mut campaigns = client(&url).await;
        let ga = pb::GaConfig { population: Some(8), generations: Some(3), ..Default::default() };
        let mut nsga2 = tiny(ga);
        if let Some(spec) = nsga2.spec.as_mut() {
            spec.strategy = Some(pb::Strategy { kind: pb::StrategyKind::Nsga2 as i32, ..Default::default() });
        }
        let created = campaigns.create_campaign(nsga2).await.expect("create").into_inner();
        let single = tiny(pb::GaConfig { population: Some(4), generations: Some(1), ..Default::default() });
        let single = campaigns.create_campaign(single).await.expect("create").into_inner();
        for campaign_id in [created.campaign_id, single.campaign_id] {
            let mut stream =
                campaigns.watch_campaign(pb::WatchCampaignRequest { campaign_id }).await.expect("watch").into_inner();
            while let Some(update) = stream.message().await.expect("progress") {
                if update.finished {
                    break;
                }
            }
        }
        let run_id = created.run_ids[0];
        let request = |generation: Option<u32>, page_size: u32, page_token: String| pb::ParetoFrontRequest {
            run_id,
            generation,
            page_size,
            page_token,
        };
        let whole = campaigns.pareto_front(request(None, 0, String::new())).await.expect("front").into_inner();
        assert_eq!(whole.generation, 2, "the last complete generation");
        assert_eq!(whole.objectives, ["distance_m:max", "mean_cross_track_m:min"]);
        assert!(!whole.members.is_empty() && whole.next_page_token.is_empty());
        // Its members are exactly the generation's genomes ranked on front 0, ends first, then by crowding.
        let generation = campaigns
            .best_genomes(pb::BestGenomesRequest { run_id, limit: 1000, generation: Some(2), ..Default::default() })
            .await
            .expect("generation")
            .into_inner()
            .genomes;
        assert!(generation.iter().all(|g| g.rank.is_some()), "every genome of an NSGA-II generation is ranked");
        let mut on_front: Vec<u64> =
            generation.iter().filter(|g| g.rank.is_some_and(|r| r.front == 0)).map(|g| g.genome_id).collect();
        let mut members: Vec<u64> = whole.members.iter().map(|g| g.genome_id).collect();
        on_front.sort_unstable();
        members.sort_unstable();
        assert_eq!(members, on_front);
        let crowding: Vec<f64> =
            whole.members.iter().map(|g| g.rank.and_then(|r| r.crowding).unwrap_or(f64::INFINITY)).collect();
        assert!(crowding.windows(2).all(|w| w[0] >= w[1]), "ends first, then by crowding: {crowding:?}");
        // No member beats another in both objectives (more distance, less cross-track).
        let point = |g: &pb::Genome| g.mean_metrics.map(|m| (m.distance_m, m.mean_cross_track_m)).expect("metrics");
        for a in &whole.members {
            for b in &whole.members {
                let (pa, pb) = (point(a), point(b));
                assert!(!(pa.0 >= pb.0 && pa.1 <= pb.1 && pa != pb), "{pa:?} beats {pb:?}");
            }
        }
        // Pages of one make up the whole.
        let (mut paged, mut token) = (Vec::new(), String::new());
        loop {
            let page = campaigns.pareto_front(request(Some(2), 1, token)).await.expect("page").into_inner();
            paged.extend(page.members);
            if page.next_page_token.is_empty() {
                break;
            }
            token = page.next_page_token;
        }
        assert_eq!(paged, whole.members);
        let unfinished = campaigns.pareto_front(request(Some(3), 0, String::new())).await.expect_err("not complete");
        assert_eq!(unfinished.code(), Code::FailedPrecondition, "{unfinished:?}");
        let one_fitness = pb::ParetoFrontRequest { run_id: single.run_ids[0], ..Default::default() };
        let refused = campaigns.pareto_front(one_fitness).await.expect_err("a GA run");
        assert_eq!(refused.code(), Code::FailedPrecondition, "{refused:?}");
        assert!(refused.message().contains("searches with ga"), "{refused:?}");

        // The finished run's validation evaluations, paged, and the validated front drawn from them.
        let validations = |page_token: String| pb::ListValidationsRequest { run_id, page_size: 3, page_token };
        let (mut validated, mut token) = (Vec::new(), String::new());
        loop {
            let page = campaigns.list_validations(validations(token)).await.expect("validations").into_inner();
            assert!(page.validations.len() <= 3);
            validated.extend(page.validations);
            if page.next_page_token.is_empty() {
                break;
            }
            token = page.next_page_token;
        }
        let keys: Vec<(u64, u32)> = validated.iter().map(|v| (v.genome_id, v.scenario_index)).collect();
        assert!(!keys.is_empty() && keys.windows(2).all(|w| w[0] < w[1]), "ordered, no repeats: {keys:?}");
        assert!(validated.iter().all(|v| v.metrics.is_some() && !v.scenario_hash.is_empty()));
        let reported = campaigns.get_run(pb::RunRequest { run_id }).await.expect("run").into_inner();
        assert!(keys.iter().any(|k| Some(k.0) == reported.validated_genome_id), "the reported adapter was validated");
        let unvalidated = pb::ListValidationsRequest { run_id: 99, ..Default::default() };
        assert_eq!(campaigns.list_validations(unvalidated).await.expect_err("no run").code(), Code::NotFound);
        let run_arg = run_id.to_string();
        let front = |location: &[&str]| {
            let mut args = vec!["front", run_arg.as_str(), "--validated", "--json"];
            args.extend_from_slice(location);
            let out =
                std::process::Command::new(binary()).args(&args).env("EVOADAPT_TOKEN", TOKEN).output().expect("front");
            assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
            serde_json::from_slice::<serde_json::Value>(&out.stdout).expect("json")
        };
        let live = front(&["--coordinator", &url]);
        let members = live.as_array().expect("members");
        assert!(!members.is_empty() && members.iter().all(|m| m["on"] == "validation"));
        assert!(members.iter().all(|m| keys.iter().any(|k| Some(k.0) == m["genome_id"].as_u64())), "candidates only");
        // Each member's objectives are the means of its validation evaluations.
        for member in members {
            let id = member["genome_id"].as_u64().expect("id");
            let own: Vec<&pb::Metrics> =
                validated.iter().filter(|v| v.genome_id == id).filter_map(|v| v.metrics.as_ref()).collect();
            let mean = own.iter().map(|m| m.distance_m / own.len() as f64).sum::<f64>();
            let shown = member["objectives"]["distance_m"].as_f64().expect("distance");
            assert!((shown - mean).abs() <= 1e-12 * mean.abs(), "{shown} against {mean}");
        }
    });
}
