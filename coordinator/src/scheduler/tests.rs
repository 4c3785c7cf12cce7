//! The scheduler on a temporary SQLite file, with no gRPC in between: leasing, fair share, expiry and
//! re-lease, ownership, duplicate comparison, generation advance, and resuming a half-evaluated generation.

use std::path::Path;
use std::sync::Arc;
use std::time::Duration;

use evoadapt_sim::{Metrics, Scenario};

use super::lease::STRAGGLER_MIN;
use super::state::MAX_STRIKES;
use super::*;
use crate::campaign::{GaConfig, VerificationPolicy};
use crate::limits::{MAX_REGISTERED_WORKERS, MAX_UNPROVEN_SESSIONS_PER_CLIENT, UNPROVEN_IDLE};
use crate::store::Store;

/// One run of population 4, 3 generations, 2 scenarios per genome, on the 0.05-s `tiny` scenario.
fn spec() -> CampaignSpec {
    CampaignSpec {
        name: "unit".into(),
        seeds: vec![7],
        presets: vec!["tiny".into()],
        scenarios_per_genome: 2,
        ga: GaConfig { population: 4, generations: 3, ..GaConfig::default() },
        ..CampaignSpec::default()
    }
}

/// `spec` with every check made by the coordinator itself. For tests that drive one worker at a time: a
/// second registered worker that never leases would leave requests for confirmation unanswered for a
/// lease timeout.
fn by_the_coordinator(mut spec: CampaignSpec) -> CampaignSpec {
    spec.verification.by_workers = false;
    spec
}

async fn scheduler(db: &Path, lease_timeout: Duration) -> Arc<Scheduler> {
    scheduler_binding_names(db, lease_timeout, false).await
}

async fn scheduler_binding_names(db: &Path, lease_timeout: Duration, bind_worker_names: bool) -> Arc<Scheduler> {
    // A scheduler dropped just before is released by its writer task as soon as that task runs again.
    let mut attempts = 0;
    let (store, connection) = loop {
        match Store::open(db).await {
            Ok(opened) => break opened,
            Err(e) if e.to_string().contains("in use by") && attempts < 100 => {
                attempts += 1;
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
            Err(e) => panic!("open: {e}"),
        }
    };
    let config = SchedulerConfig {
        lease_timeout,
        max_lease_tasks: 4096,
        max_wait: Duration::from_millis(50),
        max_lease_age: lease_timeout * 10,
        bind_worker_names,
    };
    Scheduler::resume(store, connection, config, crate::stop::Stopper::default()).await.expect("resume")
}

async fn worker(s: &Scheduler, threads: u32) -> WorkerSession {
    s.register("unit", threads, evoadapt_proto::PROTOCOL_VERSION, evoadapt_sim::SIM_VERSION, None, None)
        .await
        .expect("register")
}

/// The true result of a leased task, computed as a worker would.
fn evaluate(grant: &Grant, task: &LeasedTask) -> Submitted {
    let scenario: Scenario = serde_json::from_str(&grant.scenarios[&task.scenario_hash]).expect("scenario");
    Submitted { key: task.key, metrics: evoadapt_sim::evaluate(&task.genome, &scenario).expect("valid") }
}

fn results(grant: &Grant) -> Vec<Submitted> {
    grant.tasks.iter().map(|t| evaluate(grant, t)).collect()
}

async fn lease(s: &Scheduler, worker: &WorkerSession, max: u32) -> Grant {
    s.lease(worker, LeaseSize::up_to(max), Duration::ZERO).await.expect("lease").expect("work available")
}

/// Leases and submits everything until no run is left; returns how many results were accepted.
async fn drain(s: &Arc<Scheduler>, worker: &WorkerSession) -> u32 {
    let mut accepted = 0;
    while let Some(grant) = s.lease(worker, LeaseSize::up_to(1000), Duration::ZERO).await.expect("lease") {
        accepted += s.submit(worker, &grant.lease_id, &results(&grant)).await.expect("submit").accepted;
    }
    s.flush().await.expect("flush");
    accepted
}

#[tokio::test]
async fn a_lease_hands_out_each_pending_evaluation_once() {
    let dir = tempfile::tempdir().expect("tempdir");
    let s = scheduler(&dir.path().join("a.db"), Duration::from_secs(30)).await;
    let (_, runs) = s.create_campaign(&spec()).await.expect("create");
    let w = worker(&s, 1).await;
    let first = lease(&s, &w, 3).await;
    let second = lease(&s, &w, 100).await;
    assert_eq!((first.tasks.len(), second.tasks.len()), (3, 5), "8 evaluations in generation 0");
    let mut keys: Vec<EvalKey> = first.tasks.iter().chain(&second.tasks).map(|t| t.key).collect();
    keys.sort();
    keys.dedup();
    assert_eq!(keys.len(), 8, "no evaluation is handed out twice");
    assert!(keys.iter().all(|k| k.genome.run() == runs[0] && k.genome.generation() == 0));
    assert!(
        s.lease(&w, LeaseSize::up_to(100), Duration::ZERO).await.expect("lease").is_none(),
        "nothing left until results come"
    );
}

#[tokio::test]
async fn fair_share_leaves_work_for_other_active_workers() {
    let dir = tempfile::tempdir().expect("tempdir");
    let s = scheduler(&dir.path().join("a.db"), Duration::from_secs(30)).await;
    s.create_campaign(&spec()).await.expect("create");
    let big = worker(&s, 3).await;
    let small = worker(&s, 1).await;
    // Each lease takes at most the worker's share of what is pending at that moment: by declared threads
    // once a worker has delivered, one thread's worth until then.
    let first = lease(&s, &big, 100).await;
    assert_eq!(first.tasks.len(), 4, "nothing delivered yet, so 1 : 1: 4 of 8 evaluations");
    s.submit(&big, &first.lease_id, &results(&first)).await.expect("submit");
    assert_eq!(lease(&s, &small, 100).await.tasks.len(), 1, "3 : 1 now: 1 of the 4 left");
    assert_eq!(lease(&s, &big, 100).await.tasks.len(), 3, "3 of 4 threads: the 3 left");
}

#[tokio::test]
async fn a_round_trip_worth_of_tasks_is_not_cut_by_the_fair_share_while_its_worker_is_not_ahead() {
    let dir = tempfile::tempdir().expect("tempdir");
    let s = scheduler(&dir.path().join("a.db"), Duration::from_secs(30)).await;
    s.create_campaign(&by_the_coordinator(spec())).await.expect("create");
    let (a, b, _c, _d) = (worker(&s, 1).await, worker(&s, 1).await, worker(&s, 1).await, worker(&s, 1).await);
    let sized = |worth| LeaseSize { most: 100, worth };
    let first = s.lease(&a, sized(6), Duration::ZERO).await.expect("lease").expect("work");
    assert_eq!(first.tasks.len(), 6, "the fair share of 8 among 4 is 2, but 6 are worth a's round trip");
    s.submit(&a, &first.lease_id, &results(&first)).await.expect("submit");
    let ahead = s.lease(&a, sized(2), Duration::ZERO).await.expect("lease").expect("work");
    assert_eq!(ahead.tasks.len(), 1, "a has 6 of 6 results, more than its share and a lease: only its share of 2");
    let behind = s.lease(&b, sized(2), Duration::ZERO).await.expect("lease").expect("work");
    assert_eq!(behind.tasks.len(), 1, "b is behind and gets what is left");
    assert!(s.lease(&b, sized(2), Duration::ZERO).await.expect("lease").is_none(), "all 8 handed out once");
}

/// On the test's current-thread runtime the writer task runs only when the test waits: a submission
/// polled once has queued its results and waits for their commit.
#[tokio::test]
async fn no_work_is_leased_while_the_writer_is_backlogged_and_leasing_resumes_when_it_catches_up() {
    let dir = tempfile::tempdir().expect("tempdir");
    let s = scheduler(&dir.path().join("a.db"), Duration::from_secs(30)).await;
    let mut big = by_the_coordinator(spec());
    big.scenarios_per_genome = 1;
    big.ga.population = (crate::store::writer::MAX_BACKLOG + 100) as u32;
    s.create_campaign(&big).await.expect("create");
    let w = worker(&s, 1).await;
    let mut queued = Vec::new();
    while !s.writer.is_backlogged() {
        let grant = lease(&s, &w, 4096).await;
        let (results, s, w) = (results(&grant), s.clone(), w.clone());
        let mut submit = Box::pin(async move { s.submit(&w, &grant.lease_id, &results).await.map(|_| ()) });
        let polled = submit.as_mut().poll(&mut std::task::Context::from_waker(std::task::Waker::noop()));
        assert!(polled.is_pending(), "queued, waiting for the commit");
        queued.push(submit);
    }
    assert!(s.lease(&w, LeaseSize::up_to(10), Duration::ZERO).await.expect("lease").is_none(), "paused");
    for submit in queued {
        submit.await.expect("committed");
    }
    assert!(!s.writer.is_backlogged());
    assert_eq!(lease(&s, &w, 1000).await.tasks.len(), 100, "the rest of the generation");
}

#[tokio::test]
async fn expired_leases_are_re_leased_and_only_the_owner_may_act_on_a_lease() {
    let dir = tempfile::tempdir().expect("tempdir");
    let s = scheduler(&dir.path().join("a.db"), Duration::from_millis(100)).await;
    s.create_campaign(&spec()).await.expect("create");
    let (a, b) = (worker(&s, 1).await, worker(&s, 1).await);
    let grant = lease(&s, &a, 2).await;
    let stolen = s.submit(&b, &grant.lease_id, &results(&grant)).await.expect_err("not b's lease");
    assert!(matches!(stolen, CoordinatorError::PermissionDenied(_)), "{stolen}");
    assert!(matches!(s.release(&b, &grant.lease_id, &[]).await, Err(CoordinatorError::PermissionDenied(_))));
    assert_eq!(
        s.heartbeat(&b, std::slice::from_ref(&grant.lease_id)).expect("heartbeat"),
        vec![grant.lease_id.clone()]
    );
    assert_eq!(s.reap(), 0, "not expired yet");
    tokio::time::sleep(Duration::from_millis(150)).await;
    assert_eq!(s.reap(), 1);
    let again = lease(&s, &b, 2).await;
    assert_eq!(
        again.tasks.iter().map(|t| t.key).collect::<Vec<_>>(),
        grant.tasks.iter().map(|t| t.key).collect::<Vec<_>>(),
        "re-queued work goes out first"
    );
    // The late result of the expired lease is still accepted, and b's copy is then a duplicate.
    assert_eq!(s.submit(&a, &grant.lease_id, &results(&grant)).await.expect("late").accepted, 2);
    let outcome = s.submit(&b, &again.lease_id, &results(&again)).await.expect("duplicate");
    assert_eq!(outcome, SubmitOutcome { accepted: 0, duplicates: 2, mismatches: 0 });
    s.flush().await.expect("flush");
    assert_eq!(s.store().max_attempt().await.expect("attempts"), 2, "stored with how often it had been leased");
}

#[tokio::test]
async fn delivered_leases_are_forgotten_after_one_lease_timeout_and_expired_ones_kept_longer() {
    let dir = tempfile::tempdir().expect("tempdir");
    let s = scheduler(&dir.path().join("a.db"), Duration::from_millis(100)).await;
    s.create_campaign(&spec()).await.expect("create");
    let (a, b) = (worker(&s, 1).await, worker(&s, 1).await);
    let delivered = lease(&s, &a, 2).await;
    let silent = lease(&s, &b, 2).await;
    assert_eq!(s.submit(&a, &delivered.lease_id, &results(&delivered)).await.expect("submit").accepted, 2);
    // A resent submission (its answer lost) is still recognised as the worker's own within a lease timeout.
    let resent = s.submit(&a, &delivered.lease_id, &results(&delivered)).await.expect("resent");
    assert_eq!(resent, SubmitOutcome { accepted: 0, duplicates: 2, mismatches: 0 });
    tokio::time::sleep(Duration::from_millis(150)).await;
    assert_eq!(s.reap(), 1, "b's lease expired");
    // Delivered leases are most leases: holding them longer would make memory grow with the rate.
    let forgotten = s.submit(&a, &delivered.lease_id, &results(&delivered)).await.expect_err("forgotten");
    assert!(matches!(forgotten, CoordinatorError::NotFound(_)), "{forgotten}");
    // An expired lease is kept for 20 lease timeouts: a worker back from a partition still delivers.
    assert_eq!(s.submit(&b, &silent.lease_id, &results(&silent)).await.expect("late").accepted, 2);
}

#[tokio::test]
async fn a_different_duplicate_is_recorded_as_a_mismatch_and_an_impossible_result_is_refused() {
    let dir = tempfile::tempdir().expect("tempdir");
    let s = scheduler(&dir.path().join("a.db"), Duration::from_millis(100)).await;
    s.create_campaign(&spec()).await.expect("create");
    let w = worker(&s, 1).await;
    let grant = lease(&s, &w, 1).await;
    let honest = results(&grant);
    let far = Metrics { distance_m: 1e6, ..honest[0].metrics };
    let refused = s.submit(&w, &grant.lease_id, &[Submitted { metrics: far, ..honest[0] }]).await;
    assert!(matches!(refused, Err(CoordinatorError::InvalidArgument(m)) if m.contains("exceeds the path length")));
    let still = Metrics { still_s: honest[0].metrics.sim_time_s + 0.01, ..honest[0].metrics };
    let refused = s.submit(&w, &grant.lease_id, &[Submitted { metrics: still, ..honest[0] }]).await;
    assert!(matches!(refused, Err(CoordinatorError::InvalidArgument(ref m)) if m.contains("still_s")), "{refused:?}");
    assert_eq!(s.submit(&w, &grant.lease_id, &honest).await.expect("submit").accepted, 1);
    let other = Metrics { sim_time_s: honest[0].metrics.sim_time_s / 2.0, ..honest[0].metrics };
    let outcome = s.submit(&w, &grant.lease_id, &[Submitted { metrics: other, ..honest[0] }]).await.expect("submit");
    assert_eq!(outcome.mismatches, 1);
    s.flush().await.expect("flush");
    assert_eq!(s.store().mismatch_count().await.expect("count"), 1);
    assert_eq!(s.store().evaluation_metrics(honest[0].key).await.expect("read"), Some(honest[0].metrics));
}

#[tokio::test]
async fn completed_generations_advance_to_the_end_with_reuse_of_identical_genomes() {
    let dir = tempfile::tempdir().expect("tempdir");
    let s = scheduler(&dir.path().join("a.db"), Duration::from_secs(30)).await;
    let (campaign, runs) = s.create_campaign(&spec()).await.expect("create");
    let w = worker(&s, 1).await;
    let simulated = drain(&s, &w).await;
    let run = s.store().get_run(runs[0]).await.expect("run");
    assert_eq!((run.status, run.generations_done), (RunStatus::Finished, 3));
    let history = s.store().history(runs[0]).await.expect("history");
    assert_eq!(history.iter().map(|g| g.generation).collect::<Vec<_>>(), vec![0, 1, 2]);
    let (stored, reused) = s.store().campaign_evaluation_counts(campaign).await.expect("counts");
    assert_eq!(stored, 3 * 4 * 2, "one evaluation per genome and scenario");
    assert!(reused > 0, "the elite of each generation is reused");
    assert_eq!(i64::from(simulated) + reused, stored);
}

/// The genomes (with lineage and fitness) and history of the first run of the database at `db`.
async fn genomes_and_history(db: &Path) -> (Vec<crate::model::GenomeRecord>, Vec<crate::model::GenerationSummary>) {
    let store = Store::open_read_only(db).await.expect("open");
    let run = store.list_runs(None).await.expect("runs")[0].run_id;
    (store.genomes_of_run(run).await.expect("genomes"), store.history(run).await.expect("history"))
}

#[tokio::test]
async fn with_new_noise_every_generation_survivors_are_simulated_again_not_reused() {
    let dir = tempfile::tempdir().expect("tempdir");
    let s = scheduler(&dir.path().join("a.db"), Duration::from_secs(30)).await;
    let campaign = CampaignSpec { noise_regime: crate::campaign::NoiseRegime::PerGeneration, ..spec() };
    let (campaign_id, runs) = s.create_campaign(&campaign).await.expect("create");
    let simulated = drain(&s, &worker(&s, 1).await).await;
    let (stored, reused) = s.store().campaign_evaluation_counts(campaign_id).await.expect("counts");
    assert_eq!((stored, reused, i64::from(simulated)), (3 * 4 * 2, 0, 3 * 4 * 2), "nothing is reused");
    let genomes = s.store().genomes_of_run(runs[0]).await.expect("genomes");
    let elite = genomes.iter().find(|g| g.generation == 1 && g.operator == "elite").expect("an elite");
    let parent = genomes.iter().find(|g| Some(&g.genome_id) == elite.parent_ids.first()).expect("its parent");
    assert_eq!(elite.genes, parent.genes);
    assert_ne!(elite.fitness, parent.fitness, "the same genes scored on other noise");
}

#[tokio::test]
async fn a_half_evaluated_generation_resumes_to_the_same_result() {
    let dir = tempfile::tempdir().expect("tempdir");
    let uninterrupted = dir.path().join("whole.db");
    {
        let s = scheduler(&uninterrupted, Duration::from_secs(30)).await;
        s.create_campaign(&spec()).await.expect("create");
        let w = worker(&s, 1).await;
        drain(&s, &w).await;
    }
    let resumed = dir.path().join("resumed.db");
    {
        let s = scheduler(&resumed, Duration::from_secs(30)).await;
        s.create_campaign(&spec()).await.expect("create");
        let w = worker(&s, 1).await;
        let grant = lease(&s, &w, 3).await;
        s.submit(&w, &grant.lease_id, &results(&grant)).await.expect("submit");
        lease(&s, &w, 100).await; // leased, never submitted: lost with the process
    }
    let s = scheduler(&resumed, Duration::from_secs(30)).await;
    let w = worker(&s, 1).await;
    let rest = lease(&s, &w, 100).await;
    assert_eq!(rest.tasks.len(), 5, "only what was not stored is pending again");
    s.submit(&w, &rest.lease_id, &results(&rest)).await.expect("submit");
    drain(&s, &w).await;
    assert_eq!(
        genomes_and_history(&resumed).await,
        genomes_and_history(&uninterrupted).await,
        "genomes, lineage, fitness and history identical"
    );
}

#[tokio::test]
async fn every_strategy_resumes_mid_run_to_the_same_result() {
    for strategy in [
        crate::campaign::StrategyConfig::Random {},
        crate::campaign::StrategyConfig::named("cmaes").expect("cmaes"),
        // Restarting after every iteration (any step is below tol_x = 1): the third generation, where the
        // run stops, is the first half of a λ = 10 iteration.
        crate::campaign::StrategyConfig::Cmaes { sigma0: 0.3, ipop: true, tol_fun: 1e-11, tol_x: 1.0 },
        crate::campaign::StrategyConfig::De { f: 0.5, cr: 0.9 },
        crate::campaign::StrategyConfig::Jade { c: 0.1, p: 0.05 },
        crate::campaign::StrategyConfig::named("nsga2").expect("nsga2"),
        crate::campaign::StrategyConfig::Ga {},
    ] {
        let campaign =
            CampaignSpec { strategy, ga: GaConfig { population: 6, generations: 4, ..GaConfig::default() }, ..spec() };
        let dir = tempfile::tempdir().expect("tempdir");
        let uninterrupted = dir.path().join("whole.db");
        {
            let s = scheduler(&uninterrupted, Duration::from_secs(30)).await;
            s.create_campaign(&campaign).await.expect("create");
            drain(&s, &worker(&s, 1).await).await;
        }
        // Stopped with two generations complete and the third half-evaluated.
        let resumed = dir.path().join("resumed.db");
        {
            let s = scheduler(&resumed, Duration::from_secs(30)).await;
            let (_, runs) = s.create_campaign(&campaign).await.expect("create");
            let w = worker(&s, 1).await;
            while s.store().get_run(runs[0]).await.expect("run").generations_done < 2 {
                let grant = lease(&s, &w, 1000).await;
                s.submit(&w, &grant.lease_id, &results(&grant)).await.expect("submit");
                s.flush().await.expect("flush");
            }
            let grant = lease(&s, &w, 3).await;
            s.submit(&w, &grant.lease_id, &results(&grant)).await.expect("submit");
            s.flush().await.expect("flush");
        }
        let s = scheduler(&resumed, Duration::from_secs(30)).await;
        drain(&s, &worker(&s, 1).await).await;
        let (genomes, history) = genomes_and_history(&resumed).await;
        assert_eq!((genomes.len(), history.len()), (24, 4), "{strategy:?}");
        assert_eq!(
            (genomes, history),
            genomes_and_history(&uninterrupted).await,
            "{strategy:?}: the same genomes, lineage and history"
        );
    }
}

/// `spec` racing the best two distinct genomes of each of three generations of six on three more noise
/// seeds, on the first 30 s of the paper's scenario (long enough for noise to reorder genomes, which the
/// 0.05-s `tiny` one is not).
fn racing(spec: CampaignSpec) -> CampaignSpec {
    let scenario = Scenario { horizon_s: 30.0, ..Scenario::preset("paper").expect("preset") };
    CampaignSpec {
        presets: Vec::new(),
        scenarios: vec![scenario],
        racing: crate::campaign::RacingPolicy { top: 2, scenarios: 3 },
        ga: GaConfig { population: 6, generations: 3, ..GaConfig::default() },
        ..spec
    }
}

/// Every stored evaluation of the database's first run, without who made it: (genome, scenario, metrics).
async fn evaluations(s: &Scheduler) -> Vec<(crate::model::GenomeId, u32, Metrics)> {
    let run = s.store().list_runs(None).await.expect("runs")[0].run_id;
    let mut rows: Vec<_> = s
        .store()
        .evaluations_of_run(run)
        .await
        .expect("evaluations")
        .into_iter()
        .map(|e| (e.genome_id, e.scenario_index, e.metrics))
        .collect();
    rows.sort_by_key(|(genome, scenario, _)| (*genome, *scenario));
    rows
}

#[tokio::test]
async fn racing_scores_the_best_of_every_generation_on_more_noise_seeds_before_they_decide() {
    let dir = tempfile::tempdir().expect("tempdir");
    let s = scheduler(&dir.path().join("a.db"), Duration::from_secs(30)).await;
    let campaign = racing(spec());
    let config = campaign.expand().expect("runs").remove(0);
    let (campaign_id, runs) = s.create_campaign(&campaign).await.expect("create");
    drain(&s, &worker(&s, 1).await).await;
    let stored = evaluations(&s).await;
    let genomes = s.store().genomes_of_run(runs[0]).await.expect("genomes");
    let mut raced_in_all = 0;
    for generation in 0..3 {
        let members: Vec<_> = genomes.iter().filter(|g| g.generation == generation).collect();
        let results_of = |id| -> Vec<(u32, f64)> {
            stored.iter().filter(|(g, _, _)| *g == id).map(|(_, k, m)| (*k, m.fitness)).collect()
        };
        for member in &members {
            let results = results_of(member.genome_id);
            let count = results.len() as u32;
            assert!(count == 2 || count == 5, "K = 2, or K + 3 when raced: {count}");
            assert_eq!(results.iter().map(|(k, _)| *k).collect::<Vec<_>>(), (0..count).collect::<Vec<_>>());
            let mean = results.iter().map(|(_, f)| f).sum::<f64>() / f64::from(count);
            assert_eq!(member.fitness, Some(mean), "the fitness is the mean over every result it has");
        }
        // Nobody reaches the top two distinct places, or the elite's, on its K seeds alone.
        let mut ranked = members.clone();
        ranked.sort_by(|a, b| b.fitness.expect("scored").total_cmp(&a.fitness.expect("scored")));
        let mut distinct: Vec<&crate::model::GenomeRecord> = Vec::new();
        for member in &ranked {
            if distinct.iter().all(|d| d.genes != member.genes) {
                distinct.push(member);
            }
        }
        for top in distinct.iter().take(2) {
            assert_eq!(results_of(top.genome_id).len(), 5, "generation {generation}: a best genome is raced");
        }
        let raced = members.iter().filter(|m| results_of(m.genome_id).len() == 5).count();
        assert!(raced < members.len(), "generation {generation}: not everybody is raced");
        raced_in_all += raced;
    }
    assert!(raced_in_all >= 6, "two or more per generation");
    // The extra scenarios are those a larger K would draw: noise seeds 2, 3 and 4 of the run.
    let extra: std::collections::HashSet<String> = (2..5)
        .map(|k| {
            evoadapt_sim::PreparedScenario::new(&config.scenario(0, k))
                .map(|_| config.scenario(0, k).content_hash())
                .expect("valid")
        })
        .collect();
    let rows = s.store().evaluations_of_run(runs[0]).await.expect("evaluations");
    assert!(rows.iter().filter(|e| e.scenario_index >= 2).all(|e| extra.contains(&e.scenario_hash)));
    let (count, _) = s.store().campaign_evaluation_counts(campaign_id).await.expect("counts");
    let progress = s.store().campaign_progress(campaign_id).await.expect("progress");
    assert_eq!((progress.evaluations_done, progress.evaluations_total), (count as u64, count as u64));
    assert_eq!(count as usize, stored.len());
}

#[tokio::test]
async fn a_race_stopped_midway_resumes_to_the_same_result_for_every_kind_of_strategy() {
    for strategy in [
        crate::campaign::StrategyConfig::Ga {},
        crate::campaign::StrategyConfig::named("cmaes").expect("cmaes"),
        crate::campaign::StrategyConfig::named("nsga2").expect("nsga2"),
    ] {
        let campaign = CampaignSpec { strategy, ..racing(spec()) };
        let dir = tempfile::tempdir().expect("tempdir");
        let whole = scheduler(&dir.path().join("whole.db"), Duration::from_secs(30)).await;
        whole.create_campaign(&campaign).await.expect("create");
        drain(&whole, &worker(&whole, 1).await).await;
        let resumed = dir.path().join("resumed.db");
        {
            let s = scheduler(&resumed, Duration::from_secs(30)).await;
            s.create_campaign(&campaign).await.expect("create");
            let w = worker(&s, 1).await;
            // One evaluation at a time, until the first race evaluation after generation 0's has been
            // stored, with the next one leased and never submitted: lost with the process.
            let mut raced_later = false;
            while let Some(grant) = s.lease(&w, LeaseSize::up_to(1), Duration::ZERO).await.expect("lease") {
                if raced_later {
                    break;
                }
                s.submit(&w, &grant.lease_id, &results(&grant)).await.expect("submit");
                let key = grant.tasks[0].key;
                raced_later = key.genome.generation() >= 1 && key.scenario >= 2;
            }
            assert!(raced_later, "{strategy:?}: a later generation races");
            s.flush().await.expect("flush");
        }
        let s = scheduler(&resumed, Duration::from_secs(30)).await;
        drain(&s, &worker(&s, 1).await).await;
        assert_eq!(
            genomes_and_history(&resumed).await,
            genomes_and_history(&dir.path().join("whole.db")).await,
            "{strategy:?}: the same genomes, lineage, fitness and history"
        );
        assert_eq!(evaluations(&s).await, evaluations(&whole).await, "{strategy:?}: the same evaluations");
    }
}

#[tokio::test]
async fn a_straggling_lease_is_backed_up_once_for_an_idle_worker() {
    let dir = tempfile::tempdir().expect("tempdir");
    let s = scheduler(&dir.path().join("a.db"), Duration::from_secs(30)).await;
    s.create_campaign(&spec()).await.expect("create");
    let slow = worker(&s, 1).await;
    let held = lease(&s, &slow, 100).await;
    assert_eq!(held.tasks.len(), 8, "alone, it takes the whole generation");
    let idle = worker(&s, 1).await;
    assert!(
        s.lease(&idle, LeaseSize::up_to(100), Duration::ZERO).await.expect("lease").is_none(),
        "not straggling yet"
    );
    tokio::time::sleep(STRAGGLER_MIN + Duration::from_millis(100)).await;
    let backup = lease(&s, &idle, 100).await;
    assert_eq!(
        backup.tasks.iter().map(|t| t.key).collect::<Vec<_>>(),
        held.tasks.iter().map(|t| t.key).collect::<Vec<_>>(),
        "the straggler's evaluations, once each"
    );
    assert_eq!(s.submit(&idle, &backup.lease_id, &results(&backup)).await.expect("submit").accepted, 8);
    let late = s.submit(&slow, &held.lease_id, &results(&held)).await.expect("late");
    assert_eq!((late.accepted, late.duplicates), (0, 8), "the slower copy is a compared duplicate");
    let next = lease(&s, &idle, 100).await;
    let generations: Vec<u32> = next.tasks.iter().map(|t| t.key.genome.generation()).collect();
    assert!(generations.iter().all(|g| *g > 0), "the generation moved on: {generations:?}");
}

#[tokio::test]
async fn a_worker_whose_leases_keep_ending_without_results_gets_smaller_leases_then_none() {
    let dir = tempfile::tempdir().expect("tempdir");
    let s = scheduler(&dir.path().join("a.db"), Duration::from_millis(100)).await;
    s.create_campaign(&spec()).await.expect("create");
    let hog = worker(&s, 1).await;
    let mut sizes = Vec::new();
    for _ in 0..MAX_STRIKES {
        sizes.push(lease(&s, &hog, 100).await.tasks.len());
        tokio::time::sleep(Duration::from_millis(130)).await;
        assert_eq!(s.reap(), 1, "silent past its lease timeout");
    }
    assert_eq!(sizes, vec![8, 4, 2], "each strike halves the next lease");
    assert!(s.lease(&hog, LeaseSize::up_to(100), Duration::ZERO).await.expect("lease").is_none(), "benched");
    let honest = worker(&s, 1).await;
    assert!(drain(&s, &honest).await > 0, "everything the hog held is done by the honest worker");
    assert_eq!(s.store().list_runs(None).await.expect("runs")[0].status, RunStatus::Finished);
}

#[tokio::test]
async fn idle_workers_are_forgotten_in_memory_and_in_the_database() {
    let dir = tempfile::tempdir().expect("tempdir");
    let timeout = Duration::from_millis(10);
    let s = scheduler(&dir.path().join("a.db"), timeout).await;
    let gone = worker(&s, 1).await;
    s.flush().await.expect("flush");
    assert_eq!(s.store().workers().await.expect("workers").len(), 1);
    tokio::time::sleep(timeout * WORKER_IDLE_TIMEOUTS + Duration::from_millis(50)).await;
    let fresh = worker(&s, 1).await;
    s.reap();
    s.flush().await.expect("flush");
    let stored: Vec<String> = s.store().workers().await.expect("workers").into_iter().map(|w| w.id).collect();
    assert_eq!(stored, vec![fresh.worker_id.clone()], "only the worker heard from recently remains");
    let forgotten = s.lease(&gone, LeaseSize::up_to(1), Duration::ZERO).await.expect_err("forgotten");
    assert!(matches!(forgotten, CoordinatorError::NotFound(m) if m.contains("register first")));
}

#[tokio::test]
async fn only_the_session_secret_proves_who_calls_and_it_never_shows() {
    let dir = tempfile::tempdir().expect("tempdir");
    let s = scheduler(&dir.path().join("a.db"), Duration::from_secs(30)).await;
    s.create_campaign(&spec()).await.expect("create");
    let (victim, attacker) = (worker(&s, 1).await, worker(&s, 1).await);
    let grant = lease(&s, &victim, 2).await;
    assert!(grant.lease_id.len() >= 33, "lease ids carry 128 random bits: {}", grant.lease_id);
    // Naming the victim's id (and lease) with the attacker's own secret, or a guessed one, proves nothing.
    for secret in [attacker.secret.clone(), evoadapt_proto::auth::SessionSecret::from_wire("0123456789abcdef")] {
        let posing = WorkerSession { worker_id: victim.worker_id.clone(), secret };
        let refused = s.submit(&posing, &grant.lease_id, &results(&grant)).await.expect_err("impersonation");
        assert!(matches!(refused, CoordinatorError::Unauthenticated(_)), "{refused}");
        assert!(matches!(s.release(&posing, &grant.lease_id, &[]).await, Err(CoordinatorError::Unauthenticated(_))));
        assert!(matches!(s.heartbeat(&posing, &[]), Err(CoordinatorError::Unauthenticated(_))));
        assert!(matches!(
            s.lease(&posing, LeaseSize::up_to(1), Duration::ZERO).await,
            Err(CoordinatorError::Unauthenticated(_))
        ));
    }
    // As itself, the attacker may not touch the victim's lease.
    let denied = s.submit(&attacker, &grant.lease_id, &results(&grant)).await.expect_err("another's lease");
    assert!(matches!(denied, CoordinatorError::PermissionDenied(_)), "{denied}");
    s.flush().await.expect("flush");
    assert_eq!(s.store().evaluation_counts().await.expect("counts"), (0, 0), "nothing was stored");
    assert_eq!(s.submit(&victim, &grant.lease_id, &results(&grant)).await.expect("owner").accepted, 2);
    let shown = format!("{victim:?}");
    assert!(!shown.contains(victim.secret.expose()) && shown.contains("<redacted>"), "{shown}");
}

/// Fabricated but consistent metrics that make a genome look better than it is: a little further along
/// the path with no cross-track error, fitness by Equation 5, so that every plausibility check passes.
fn inflated(truth: Metrics) -> Metrics {
    let distance_m = truth.distance_m + 0.25;
    Metrics {
        distance_m,
        mean_cross_track_m: 0.0,
        fitness: evoadapt_sim::fitness(distance_m, 0.0),
        stop: evoadapt_sim::StopReason::Horizon,
        ..truth
    }
}

async fn snapshot_of(s: &Scheduler) -> Vec<(Vec<crate::model::GenomeRecord>, Vec<crate::model::GenerationSummary>)> {
    let mut out = Vec::new();
    for run in s.store().list_runs(None).await.expect("runs") {
        out.push((
            s.store().genomes_of_run(run.run_id).await.expect("genomes"),
            s.store().history(run.run_id).await.expect("history"),
        ));
    }
    out
}

#[tokio::test]
async fn an_inflating_liar_is_caught_before_selection_and_changes_nothing() {
    for campaign in [spec(), racing(spec())] {
        an_inflating_liar_changes_nothing_in(campaign).await;
    }
}

async fn an_inflating_liar_changes_nothing_in(campaign: CampaignSpec) {
    let spec = || campaign.clone();
    let dir = tempfile::tempdir().expect("tempdir");
    let honest = scheduler(&dir.path().join("honest.db"), Duration::from_secs(30)).await;
    honest.create_campaign(&by_the_coordinator(spec())).await.expect("create");
    let w = worker(&honest, 1).await;
    drain(&honest, &w).await;
    let expected = snapshot_of(&honest).await;

    let s = scheduler(&dir.path().join("hostile.db"), Duration::from_secs(30)).await;
    s.create_campaign(&by_the_coordinator(spec())).await.expect("create");
    let liar = worker(&s, 1).await;
    let grant = lease(&s, &liar, 3).await;
    let lies: Vec<Submitted> =
        results(&grant).into_iter().map(|r| Submitted { metrics: inflated(r.metrics), ..r }).collect();
    assert_eq!(s.submit(&liar, &grant.lease_id, &lies).await.expect("plausible lies pass validation").accepted, 3);
    let h = worker(&s, 1).await;
    drain(&s, &h).await;
    assert_eq!(snapshot_of(&s).await, expected, "genomes, lineage, fitness and history as if nobody lied");
    let refused = s.lease(&liar, LeaseSize::up_to(1), Duration::ZERO).await.expect_err("quarantined");
    assert!(matches!(&refused, CoordinatorError::PermissionDenied(m) if m.contains("quarantined")), "{refused}");
    assert!(s.verified_count() > 0);

    // The control: with verification off, the same lies do change the results.
    let trusting = scheduler(&dir.path().join("trusting.db"), Duration::from_secs(30)).await;
    let mut off = spec();
    off.verification.enabled = false;
    trusting.create_campaign(&off).await.expect("create");
    let liar = worker(&trusting, 1).await;
    let grant = lease(&trusting, &liar, 3).await;
    let lies: Vec<Submitted> =
        results(&grant).into_iter().map(|r| Submitted { metrics: inflated(r.metrics), ..r }).collect();
    trusting.submit(&liar, &grant.lease_id, &lies).await.expect("accepted");
    let h = worker(&trusting, 1).await;
    drain(&trusting, &h).await;
    assert_ne!(snapshot_of(&trusting).await, expected, "unverified lies reach the results");
}

#[tokio::test]
async fn an_audit_lists_what_a_later_caught_liar_contributed_unchecked() {
    let dir = tempfile::tempdir().expect("tempdir");
    let s = scheduler(&dir.path().join("audit.db"), Duration::from_secs(30)).await;
    let wide = by_the_coordinator(CampaignSpec {
        ga: GaConfig { population: 12, generations: 3, ..GaConfig::default() },
        ..spec()
    });
    let (_, runs) = s.create_campaign(&wide).await.expect("create");
    let liar = worker(&s, 1).await;
    // A session with a long record of confirmed results, whose results are checked at the floor's chance
    // only (a new session's are all checked)…
    s.lock().workers.get_mut(&liar.worker_id).expect("registered").confirmed_streak = 1_000;
    // …honest in generation 0, where most of its results are neither among the best nor spot-checked…
    let first = lease(&s, &liar, 20).await;
    s.submit(&liar, &first.lease_id, &results(&first)).await.expect("honest");
    let h = worker(&s, 1).await;
    while s.store().get_run(runs[0]).await.expect("run").generations_done == 0 {
        let grant = lease(&s, &h, 100).await;
        s.submit(&h, &grant.lease_id, &results(&grant)).await.expect("submit");
        s.flush().await.expect("flush");
    }
    assert!(s.store().audit(runs[0]).await.expect("audit").is_empty(), "nobody is quarantined yet");
    // …then it lies, is caught, and its unconfirmed part in the committed generation 0 is listed.
    let second = lease(&s, &liar, 100).await;
    let lies: Vec<Submitted> =
        results(&second).into_iter().map(|r| Submitted { metrics: inflated(r.metrics), ..r }).collect();
    s.submit(&liar, &second.lease_id, &lies).await.expect("plausible");
    drain(&s, &h).await;
    let tainted = s.store().audit(runs[0]).await.expect("audit");
    assert!(!tainted.is_empty(), "generation 0 used results nobody checked");
    assert!(tainted.iter().all(|t| t.generation == 0 && t.worker_id == liar.worker_id), "{tainted:?}");
    assert!(tainted.len() < first.tasks.len(), "its confirmed results are not listed");
    // Its unchecked results were not carried forward either: no copy in a later generation stands on one
    // unless the copy itself was checked (a spot check may draw it).
    let tainted: std::collections::HashSet<(crate::model::GenomeId, u32)> =
        tainted.iter().map(|t| (t.genome_id, t.scenario_index)).collect();
    let genomes = s.store().genomes_of_run(runs[0]).await.expect("genomes");
    let (evaluations, _) = s.store().evaluations_page(runs[0], crate::store::Page::ALL).await.expect("evaluations");
    for copy in evaluations.iter().filter(|e| e.row.worker_id == crate::model::REUSED && !e.confirmed).map(|e| &e.row) {
        let genome = genomes.iter().find(|g| g.genome_id == copy.genome_id).expect("its genome");
        let source = genomes.iter().find(|g| g.generation + 1 == genome.generation && g.genes == genome.genes);
        if let Some(source) = source {
            assert!(
                !tainted.contains(&(source.genome_id, copy.scenario_index)),
                "genome {} copies an unchecked result of the quarantined worker",
                copy.genome_id
            );
        }
    }
}

#[tokio::test]
async fn a_new_session_that_makes_good_genomes_look_bad_is_caught_at_once() {
    let dir = tempfile::tempdir().expect("tempdir");
    // Deflated results sink out of the top, so only spot checks can catch them; at the default spot
    // fraction, because every result of a new session is checked (adaptive replication).
    let all_checked = by_the_coordinator(CampaignSpec {
        ga: GaConfig { population: 12, generations: 2, ..GaConfig::default() },
        ..spec()
    });
    let s = scheduler(&dir.path().join("deflating.db"), Duration::from_secs(30)).await;
    s.create_campaign(&all_checked).await.expect("create");
    let liar = worker(&s, 1).await;
    let grant = lease(&s, &liar, 4).await;
    let deflated: Vec<Submitted> = results(&grant)
        .into_iter()
        .map(|r| {
            let distance_m = r.metrics.distance_m / 2.0;
            let fitness = evoadapt_sim::fitness(distance_m, r.metrics.mean_cross_track_m);
            Submitted {
                metrics: Metrics { distance_m, fitness, stop: evoadapt_sim::StopReason::Horizon, ..r.metrics },
                ..r
            }
        })
        .collect();
    s.submit(&liar, &grant.lease_id, &deflated).await.expect("plausible");
    let h = worker(&s, 1).await;
    drain(&s, &h).await;
    let refused = s.lease(&liar, LeaseSize::up_to(1), Duration::ZERO).await.expect_err("quarantined");
    assert!(matches!(refused, CoordinatorError::PermissionDenied(_)), "{refused}");

    let honest = scheduler(&dir.path().join("honest.db"), Duration::from_secs(30)).await;
    honest.create_campaign(&all_checked).await.expect("create");
    let w = worker(&honest, 1).await;
    drain(&honest, &w).await;
    assert_eq!(snapshot_of(&s).await, snapshot_of(&honest).await, "as if nobody had lied");
}

#[tokio::test]
async fn a_trusted_session_has_its_results_checked_at_the_floor_and_a_new_one_all() {
    let checks = |streak: u32| async move {
        let dir = tempfile::tempdir().expect("tempdir");
        let s = scheduler(&dir.path().join("a.db"), Duration::from_secs(30)).await;
        let campaign = by_the_coordinator(CampaignSpec {
            ga: GaConfig { population: 100, generations: 1, ..GaConfig::default() },
            verification: VerificationPolicy { top_extra: 0, ..VerificationPolicy::default() },
            ..spec()
        });
        s.create_campaign(&campaign).await.expect("create");
        let w = worker(&s, 1).await;
        s.lock().workers.get_mut(&w.worker_id).expect("registered").confirmed_streak = streak;
        drain(&s, &w).await;
        s.verified_count()
    };
    // 100 genomes × K = 2, one elite (always checked, 2 results).
    assert_eq!(checks(0).await, 200, "a new session: everything");
    let trusted = checks(1_000_000).await;
    assert!((2..=2 + 20).contains(&trusted), "the elite and about 2.5 % of 198: {trusted}");
}

#[tokio::test]
async fn a_failed_task_goes_to_another_worker_and_fails_its_run_after_max_task_failures_workers() {
    let dir = tempfile::tempdir().expect("tempdir");
    let s = scheduler(&dir.path().join("a.db"), Duration::from_secs(30)).await;
    let (_, runs) = s.create_campaign(&CampaignSpec { max_task_failures: 2, ..spec() }).await.expect("create");
    let (a, b, c) = (worker(&s, 1).await, worker(&s, 1).await, worker(&s, 1).await);
    let fail = |grant: &Grant, reason: &str| vec![TaskFailure { key: grant.tasks[0].key, reason: reason.to_owned() }];
    // A failure names a task of the lease, once.
    let grant = lease(&s, &a, 1).await;
    let foreign = TaskFailure { key: EvalKey { genome: crate::model::GenomeId(1), scenario: 0 }, reason: "x".into() };
    let refused = s.release(&a, &grant.lease_id, &[foreign]).await.expect_err("not in the lease");
    assert!(matches!(refused, CoordinatorError::InvalidArgument(_)), "{refused}");
    let twice = [fail(&grant, "x"), fail(&grant, "y")].concat();
    assert!(matches!(s.release(&a, &grant.lease_id, &twice).await, Err(CoordinatorError::InvalidArgument(_))));
    let failed_key = grant.tasks[0].key;
    s.release(&a, &grant.lease_id, &fail(&grant, "out of memory")).await.expect("release");
    // Worker a never gets that task again; the next worker does, first.
    let mut everything_else = Vec::new();
    while let Some(grant) = s.lease(&a, LeaseSize::up_to(100), Duration::ZERO).await.expect("lease") {
        everything_else.push(grant);
    }
    let keys: Vec<EvalKey> = everything_else.iter().flat_map(|g| g.tasks.iter().map(|t| t.key)).collect();
    assert!(!keys.contains(&failed_key), "not leased again to the worker it failed on");
    assert_eq!(keys.len(), 7, "a gets every other task");
    let retry = lease(&s, &b, 100).await;
    assert_eq!(retry.tasks.iter().map(|t| t.key).collect::<Vec<_>>(), vec![failed_key]);
    // Its second different worker reaches max_task_failures = 2: the run fails, with the reason.
    s.release(&b, &retry.lease_id, &fail(&retry, "a".repeat(5000).as_str())).await.expect("release");
    let run = s.store().get_run(runs[0]).await.expect("run");
    assert_eq!(run.status, RunStatus::Failed);
    let failure = run.failure.expect("a reason");
    assert!(
        failure.starts_with(&format!(
            "genome {} scenario {} failed on 2 different workers (max_task_failures = 2)",
            failed_key.genome, failed_key.scenario
        )),
        "{failure}"
    );
    assert!(failure.len() < 1200, "a worker's reason is bounded: {} bytes", failure.len());
    assert!(
        s.lease(&c, LeaseSize::up_to(100), Duration::ZERO).await.expect("lease").is_none(),
        "a failed run leases nothing"
    );
    // The other results of the failed run are ignored, not errors.
    for grant in &everything_else {
        s.submit(&a, &grant.lease_id, &results(grant)).await.expect("late results of a failed run");
    }
    let stored: i64 =
        sqlx::query_scalar("SELECT COUNT(*) FROM task_failures").fetch_one(&s.store().pool).await.expect("count");
    assert_eq!(stored, 2, "each failure is stored with its worker and reason");
}

#[tokio::test]
async fn a_task_that_every_live_worker_failed_fails_its_run_when_no_other_comes_within_a_lease_timeout() {
    let dir = tempfile::tempdir().expect("tempdir");
    let timeout = Duration::from_millis(200);
    let s = scheduler(&dir.path().join("a.db"), timeout).await;
    let (_, runs) = s.create_campaign(&spec()).await.expect("create");
    let only = worker(&s, 1).await;
    let grant = lease(&s, &only, 8).await;
    let failure = [TaskFailure { key: grant.tasks[0].key, reason: "cannot build the path".into() }];
    s.release(&only, &grant.lease_id, &failure).await.expect("release");
    s.reap();
    assert_eq!(s.store().get_run(runs[0]).await.expect("run").status, RunStatus::Running, "another worker may come");
    tokio::time::sleep(timeout + Duration::from_millis(50)).await;
    s.heartbeat(&only, &[]).expect("still alive");
    s.reap();
    s.flush().await.expect("flush");
    let run = s.store().get_run(runs[0]).await.expect("run");
    assert_eq!(run.status, RunStatus::Failed, "one worker, and it cannot: nothing would ever evaluate the task");
    assert!(
        run.failure.as_deref().is_some_and(|f| f.contains("failed on every worker there is (1 of them;")),
        "{:?}",
        run.failure
    );
}

async fn worker_with_certificate(s: &Scheduler, name: &str, subject: &str) -> Result<WorkerSession> {
    s.register(name, 1, evoadapt_proto::PROTOCOL_VERSION, evoadapt_sim::SIM_VERSION, Some(subject), None).await
}

#[tokio::test]
async fn a_quarantined_workers_certificate_cannot_register_again_even_after_a_restart() {
    let dir = tempfile::tempdir().expect("tempdir");
    let db = dir.path().join("a.db");
    let s = scheduler(&db, Duration::from_secs(30)).await;
    s.create_campaign(&by_the_coordinator(spec())).await.expect("create");
    let liar = worker_with_certificate(&s, "liar", "CN=liar").await.expect("register");
    let grant = lease(&s, &liar, 3).await;
    let lies: Vec<Submitted> =
        results(&grant).into_iter().map(|r| Submitted { metrics: inflated(r.metrics), ..r }).collect();
    s.submit(&liar, &grant.lease_id, &lies).await.expect("plausible lies pass validation");
    let honest = worker_with_certificate(&s, "honest", "CN=honest").await.expect("register");
    drain(&s, &honest).await;
    let again = worker_with_certificate(&s, "a new name", "CN=liar").await.expect_err("its certificate is known");
    assert!(matches!(&again, CoordinatorError::PermissionDenied(m) if m.contains("CN=liar")), "{again}");
    worker_with_certificate(&s, "other", "CN=other").await.expect("other certificates still register");
    let stored: Option<String> = sqlx::query_scalar("SELECT certificate_subject FROM workers WHERE name = 'honest'")
        .fetch_one(&s.store().pool)
        .await
        .expect("row");
    assert_eq!(stored.as_deref(), Some("CN=honest"), "the subject is recorded with the worker");
    drop(s);
    let restarted = scheduler(&db, Duration::from_secs(30)).await;
    let after = worker_with_certificate(&restarted, "liar", "CN=liar").await.expect_err("remembered");
    assert!(matches!(after, CoordinatorError::PermissionDenied(_)), "{after}");
}

#[tokio::test]
async fn bound_worker_names_register_again_only_with_their_certificate() {
    let dir = tempfile::tempdir().expect("tempdir");
    let db = dir.path().join("a.db");
    let s = scheduler_binding_names(&db, Duration::from_secs(30), true).await;
    worker_with_certificate(&s, "rack-1", "CN=rack-1").await.expect("first registration binds the name");
    worker_with_certificate(&s, "rack-1", "CN=rack-1").await.expect("the same certificate registers again");
    let posing = worker_with_certificate(&s, "rack-1", "CN=rack-2").await.expect_err("another certificate");
    assert!(matches!(&posing, CoordinatorError::PermissionDenied(m) if m.contains("bound to another")), "{posing}");
    let bare = s.register("rack-3", 1, evoadapt_proto::PROTOCOL_VERSION, evoadapt_sim::SIM_VERSION, None, None).await;
    assert!(matches!(bare, Err(CoordinatorError::Unauthenticated(_))), "a certificate is needed at all");
    drop(s);
    let restarted = scheduler_binding_names(&db, Duration::from_secs(30), true).await;
    let posing = worker_with_certificate(&restarted, "rack-1", "CN=rack-2").await;
    assert!(matches!(posing, Err(CoordinatorError::PermissionDenied(_))), "the binding outlives a restart");
}

#[tokio::test]
async fn a_generation_completes_even_if_the_submission_completing_it_is_dropped_unanswered() {
    let dir = tempfile::tempdir().expect("tempdir");
    let s = scheduler(&dir.path().join("a.db"), Duration::from_secs(30)).await;
    s.create_campaign(&spec()).await.expect("create");
    let w = worker(&s, 1).await;
    let grant = lease(&s, &w, 100).await;
    assert_eq!(grant.tasks.len(), 8, "all of generation 0");
    // Polled once, then dropped while it waits for its commit: as when the worker dies mid-call.
    let dropped = tokio::time::timeout(Duration::ZERO, s.submit(&w, &grant.lease_id, &results(&grant))).await;
    assert!(dropped.is_err(), "the submission was cut short");
    let deadline = std::time::Instant::now() + Duration::from_secs(10);
    let next = loop {
        if let Some(next) = s.lease(&w, LeaseSize::up_to(100), Duration::from_millis(50)).await.expect("lease") {
            break next;
        }
        assert!(std::time::Instant::now() < deadline, "no later generation became leasable");
    };
    // Generation 1 may be complete at once (copies of generation 0 reuse its results).
    assert!(next.tasks.iter().all(|t| t.key.genome.generation() >= 1), "the generation completed regardless");
}

/// How a test worker answers a lease.
type Answer<'a> = &'a dyn Fn(&Grant) -> Vec<Submitted>;

/// Leases and submits with each worker in turn, each answering with its `Answer`, until a round in which
/// no worker got work (a quarantined worker gets none).
async fn drain_together(s: &Arc<Scheduler>, workers: &[(&WorkerSession, Answer<'_>)]) {
    loop {
        let mut progressed = false;
        for (worker, answer) in workers {
            if let Ok(Some(grant)) = s.lease(worker, LeaseSize::up_to(1000), Duration::ZERO).await {
                s.submit(worker, &grant.lease_id, &answer(&grant)).await.expect("submit");
                progressed = true;
            }
        }
        if !progressed {
            break;
        }
    }
    s.flush().await.expect("flush");
}

/// What one honest worker alone gets for `campaign` (the coordinator confirms everything then).
async fn honest_alone(
    dir: &Path,
    campaign: &CampaignSpec,
) -> Vec<(Vec<crate::model::GenomeRecord>, Vec<crate::model::GenerationSummary>)> {
    let s = scheduler(&dir.join("alone.db"), Duration::from_secs(30)).await;
    s.create_campaign(campaign).await.expect("create");
    let w = worker(&s, 1).await;
    drain(&s, &w).await;
    assert!(s.verified_count() > 0 && s.cross_checked_count() == 0, "alone, the coordinator confirms");
    snapshot_of(&s).await
}

#[tokio::test]
async fn results_are_confirmed_by_another_worker_when_there_is_one() {
    let dir = tempfile::tempdir().expect("tempdir");
    let expected = honest_alone(dir.path(), &spec()).await;
    let s = scheduler(&dir.path().join("two.db"), Duration::from_secs(30)).await;
    s.create_campaign(&spec()).await.expect("create");
    let (a, b) = (worker(&s, 1).await, worker(&s, 1).await);
    drain_together(&s, &[(&a, &results), (&b, &results)]).await;
    assert_eq!(snapshot_of(&s).await, expected, "who confirms changes nothing");
    assert!(s.cross_checked_count() > 0, "the other worker confirmed");
    let elites_only = u64::from(spec().ga.elites * spec().scenarios_per_genome * spec().ga.generations);
    assert!(s.verified_count() <= elites_only, "the coordinator checked the elites, at most: {}", s.verified_count());
}

#[tokio::test]
async fn a_liar_is_caught_through_the_confirmations_it_is_asked_for_and_those_it_gives() {
    let dir = tempfile::tempdir().expect("tempdir");
    let expected = honest_alone(dir.path(), &spec()).await;
    let s = scheduler(&dir.path().join("liar.db"), Duration::from_secs(30)).await;
    s.create_campaign(&spec()).await.expect("create");
    let (liar, h) = (worker(&s, 1).await, worker(&s, 1).await);
    let lies = |grant: &Grant| -> Vec<Submitted> {
        results(grant).into_iter().map(|r| Submitted { metrics: inflated(r.metrics), ..r }).collect()
    };
    drain_together(&s, &[(&liar, &lies), (&h, &results)]).await;
    assert_eq!(snapshot_of(&s).await, expected, "genomes, lineage and history as if nobody lied");
    let refused = s.lease(&liar, LeaseSize::up_to(1), Duration::ZERO).await.expect_err("quarantined");
    assert!(matches!(&refused, CoordinatorError::PermissionDenied(m) if m.contains("quarantined")), "{refused}");
    assert!(s.lease(&h, LeaseSize::up_to(1), Duration::ZERO).await.is_ok(), "the honest worker is not");
    let evidence: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM quarantines WHERE worker_id = ?")
        .bind(&liar.worker_id)
        .fetch_one(&s.store().pool)
        .await
        .expect("count");
    assert!(evidence > 0, "the evidence is stored");
}

#[tokio::test]
async fn confirmations_left_unanswered_fall_back_to_the_coordinator_soon() {
    let dir = tempfile::tempdir().expect("tempdir");
    let s = scheduler(&dir.path().join("silent.db"), Duration::from_secs(30)).await;
    s.create_campaign(&spec()).await.expect("create");
    let (busy, silent) = (worker(&s, 1).await, worker(&s, 1).await);
    // The silent worker delivers once (so it counts as a worker that can be asked), then goes silent.
    let once = lease(&s, &silent, 1).await;
    s.submit(&silent, &once.lease_id, &results(&once)).await.expect("submit");
    while let Some(grant) = s.lease(&busy, LeaseSize::up_to(100), Duration::ZERO).await.expect("lease") {
        assert!(grant.tasks.iter().all(|t| t.key.genome.generation() == 0), "generation 0 waits");
        s.submit(&busy, &grant.lease_id, &results(&grant)).await.expect("submit");
    }
    // Generation 0 is complete; the busy worker may not confirm its own results, which wait for the
    // silent worker. Half a second later the coordinator takes over.
    let verified_before = s.verified_count();
    tokio::time::sleep(super::lease::STRAGGLER_MIN + Duration::from_millis(50)).await;
    s.tick();
    let deadline = std::time::Instant::now() + Duration::from_secs(10);
    let next = loop {
        if let Some(next) = s.lease(&busy, LeaseSize::up_to(100), Duration::from_millis(50)).await.expect("lease") {
            break next;
        }
        assert!(std::time::Instant::now() < deadline, "the coordinator never took over");
    };
    assert!(next.tasks.iter().all(|t| t.key.genome.generation() >= 1), "generation 0 completed");
    assert!(s.verified_count() > verified_before, "the coordinator confirmed what was left unanswered");
}

#[tokio::test]
async fn colluding_liars_that_confirm_each_other_never_reach_an_elite_or_the_best_and_are_both_caught() {
    let dir = tempfile::tempdir().expect("tempdir");
    let s = scheduler(&dir.path().join("collusion.db"), Duration::from_secs(30)).await;
    let wide = CampaignSpec { ga: GaConfig { population: 8, generations: 3, ..GaConfig::default() }, ..spec() };
    let (_, runs) = s.create_campaign(&wide).await.expect("create");
    let (a, b, h) = (worker(&s, 1).await, worker(&s, 1).await, worker(&s, 1).await);
    // Both fabricate the same way, so each confirms the other's lies.
    let lies = |grant: &Grant| -> Vec<Submitted> {
        results(grant).into_iter().map(|r| Submitted { metrics: inflated(r.metrics), ..r }).collect()
    };
    drain_together(&s, &[(&a, &lies), (&b, &lies), (&h, &results)]).await;
    for liar in [&a, &b] {
        let refused = s.lease(liar, LeaseSize::up_to(1), Duration::ZERO).await.expect_err("quarantined");
        assert!(matches!(refused, CoordinatorError::PermissionDenied(_)), "{refused}");
    }
    let genomes = s.store().genomes_of_run(runs[0]).await.expect("genomes");
    let evaluations = s.store().evaluations_of_run(runs[0]).await.expect("evaluations");
    let config: crate::RunConfig =
        serde_json::from_str(&s.store().get_run(runs[0]).await.expect("run").config_json).expect("config");
    let best = s.store().best_genomes(runs[0], 1).await.expect("best").remove(0);
    for genome in genomes.iter().filter(|g| g.operator == "elite" || g.genome_id == best.genome_id) {
        for row in evaluations.iter().filter(|e| e.genome_id == genome.genome_id) {
            let scenario = config.scenario(genome.generation, row.scenario_index);
            let real = evoadapt_sim::evaluate(&genome.genes, &scenario).expect("valid");
            assert!(row.metrics.bit_eq(&real), "genome {} (an elite or the best) holds a lie", genome.genome_id);
        }
    }
}

#[tokio::test]
async fn a_worker_never_confirms_a_copy_of_a_result_because_its_source_may_be_its_own() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut campaign =
        CampaignSpec { ga: GaConfig { population: 20, generations: 5, ..GaConfig::default() }, ..spec() };
    campaign.verification.spot_fraction = 0.5;
    // `honest_alone` asserts that one worker confirms nothing: copies (`reused`) are the coordinator's.
    honest_alone(dir.path(), &campaign).await;
}

#[tokio::test]
async fn a_run_begun_by_another_simulator_version_stays_paused_with_the_reason_instead_of_mixing_two_scorings() {
    let dir = tempfile::tempdir().expect("tempdir");
    let db = dir.path().join("a.db");
    let s = scheduler(&db, Duration::from_secs(30)).await;
    let (_, runs) = s.create_campaign(&spec()).await.expect("create");
    s.flush().await.expect("flush");
    drop(s);
    {
        // As a database left by an older release would be.
        let (store, mut writer) = loop {
            match Store::open(&db).await {
                Ok(opened) => break opened,
                Err(_) => tokio::time::sleep(Duration::from_millis(20)).await,
            }
        };
        sqlx::query(
            "UPDATE runs SET sim_version = 'evoadapt-sim/0',
                             config_json = json_set(config_json, '$.sim_version', 'evoadapt-sim/0')",
        )
        .execute(&mut writer.conn)
        .await
        .expect("edit");
        drop((store, writer));
    }
    let s = scheduler(&db, Duration::from_secs(30)).await;
    s.flush().await.expect("flush");
    let run = s.store().get_run(runs[0]).await.expect("run");
    assert_eq!((run.status, &run.failure), (RunStatus::Paused, &None), "paused, never failed");
    assert!(run.cannot_continue().is_some_and(|why| why.contains("needs evoadapt-sim/0")), "{run:?}");
    let w = worker(&s, 1).await;
    assert!(
        s.lease(&w, LeaseSize::up_to(10), Duration::ZERO).await.expect("lease").is_none(),
        "nothing of it is leased"
    );
    let refused = s.set_status(runs[0], RunStatus::Running).await;
    assert!(
        matches!(&refused, Err(CoordinatorError::FailedPrecondition(m)) if m.contains("needs evoadapt-sim/0")),
        "{refused:?}"
    );
}

#[tokio::test]
async fn a_risk_averse_run_scores_each_genome_by_its_worst_quarter_of_scenarios() {
    let dir = tempfile::tempdir().expect("tempdir");
    let s = scheduler(&dir.path().join("a.db"), Duration::from_secs(30)).await;
    let campaign = CampaignSpec {
        scenarios_per_genome: 4,
        fitness_aggregate: crate::campaign::FitnessAggregate::WorstQuarter,
        ga: GaConfig { population: 4, generations: 1, ..GaConfig::default() },
        ..spec()
    };
    let (_, runs) = s.create_campaign(&campaign).await.expect("create");
    let w = worker(&s, 1).await;
    drain(&s, &w).await;
    let evaluations = s.store().evaluations_of_run(runs[0]).await.expect("evaluations");
    for genome in s.store().genomes_of_run(runs[0]).await.expect("genomes") {
        let worst = evaluations
            .iter()
            .filter(|e| e.genome_id == genome.genome_id)
            .map(|e| e.metrics.fitness)
            .fold(f64::INFINITY, f64::min);
        assert_eq!(genome.fitness, Some(worst), "⌈4/4⌉ = 1: the worst of its 4 scenarios");
    }
}

#[tokio::test]
async fn a_finished_run_reports_the_candidate_best_on_validation_scenarios_and_stores_its_evidence() {
    let dir = tempfile::tempdir().expect("tempdir");
    let db = dir.path().join("a.db");
    let mut campaign = CampaignSpec { ga: GaConfig { population: 8, generations: 3, ..GaConfig::default() }, ..spec() };
    // On the nominal scenario (a whole path, no outage) candidates drive different distances on validation,
    // so the choice means something.
    campaign.presets = vec!["nominal".into()];
    campaign.validation = crate::campaign::ValidationPolicy { scenarios: 3, candidates: 4 };
    let s = scheduler(&db, Duration::from_secs(30)).await;
    let (_, runs) = s.create_campaign(&campaign).await.expect("create");
    let w = worker(&s, 2).await;
    drain(&s, &w).await;
    let run = s.store().get_run(runs[0]).await.expect("run");
    assert_eq!(run.status, crate::model::RunStatus::Finished);
    let config: crate::RunConfig = serde_json::from_str(&run.config_json).expect("config");

    // The choice, recomputed from the stored last generation with the simulator alone.
    let last: Vec<_> =
        s.store().genomes_of_run(runs[0]).await.expect("genomes").into_iter().filter(|g| g.generation == 2).collect();
    let mut ranked: Vec<_> = last.iter().map(|g| (g.fitness.expect("fitness"), g.genome_id, g.genes)).collect();
    ranked.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
    let mut candidates: Vec<(f64, crate::model::GenomeId, evoadapt_sim::Genome)> = Vec::new();
    for entry in ranked {
        if candidates.iter().all(|c| c.2.to_array().map(f64::to_bits) != entry.2.to_array().map(f64::to_bits)) {
            candidates.push(entry);
        }
    }
    candidates.truncate(4);
    let scored: Vec<(f64, f64, crate::model::GenomeId)> = candidates
        .iter()
        .map(|(training, id, genes)| {
            let mut fitnesses: Vec<f64> = (0..3)
                .map(|j| evoadapt_sim::evaluate(genes, &config.validation_scenario(j)).expect("valid").fitness)
                .collect();
            (config.fitness_aggregate.of(&mut fitnesses), *training, *id)
        })
        .collect();
    let chosen = scored
        .iter()
        .copied()
        .reduce(|best, c| if c.0.total_cmp(&best.0).then(c.1.total_cmp(&best.1)).is_gt() { c } else { best })
        .expect("candidates");
    assert_eq!(run.validated_genome_id, Some(chosen.2));
    assert_eq!(run.validation_fitness.map(f64::to_bits), Some(chosen.0.to_bits()));
    assert!(scored.iter().any(|c| c.0 != chosen.0), "the candidates differ on validation: {scored:?}");

    // Validation scenarios are none the GA trained on.
    let training: Vec<u64> = (0..config.scenarios_per_genome).map(|k| config.scenario(0, k).noise_seed).collect();
    assert!((0..3).all(|j| !training.contains(&config.validation_scenario(j).noise_seed)));

    // Every candidate's evaluation on every validation scenario is stored, with its scenario.
    drop(s);
    let pool = sqlx::SqlitePool::connect(&format!("sqlite://{}?mode=ro", db.display())).await.expect("read");
    let (rows, scenarios): (i64, i64) = sqlx::query_as(
        "SELECT COUNT(*), COUNT(DISTINCT v.scenario_hash) FROM validations v JOIN scenarios s ON s.hash = v.scenario_hash
         WHERE v.run_id = ?",
    )
    .bind(runs[0])
    .fetch_one(&pool)
    .await
    .expect("count");
    assert_eq!((rows, scenarios), (candidates.len() as i64 * 3, 3));
}

#[tokio::test]
async fn with_validation_off_a_run_reports_nothing_validated_and_evolves_the_same() {
    let dir = tempfile::tempdir().expect("tempdir");
    let with = honest_alone(dir.path(), &spec()).await;
    let mut off = spec();
    off.validation.scenarios = 0;
    let s = scheduler(&dir.path().join("off.db"), Duration::from_secs(30)).await;
    let (_, runs) = s.create_campaign(&off).await.expect("create");
    let w = worker(&s, 1).await;
    drain(&s, &w).await;
    let run = s.store().get_run(runs[0]).await.expect("run");
    assert_eq!((run.validated_genome_id, run.validation_fitness), (None, None));
    assert_eq!(snapshot_of(&s).await, with, "validation chooses what is reported, never what evolves");
}

async fn worker_at(s: &Scheduler, address: [u8; 4]) -> Result<WorkerSession> {
    let address = std::net::IpAddr::from(address);
    s.register("flood", 1, evoadapt_proto::PROTOCOL_VERSION, evoadapt_sim::SIM_VERSION, None, Some(address)).await
}

/// `n` registrations from `address` at once (so that the writer commits them in few transactions).
async fn register_many(s: &Arc<Scheduler>, address: [u8; 4], n: usize) -> Vec<WorkerSession> {
    let mut tasks = tokio::task::JoinSet::new();
    for _ in 0..n {
        let s = s.clone();
        tasks.spawn(async move { worker_at(&s, address).await.expect("register") });
    }
    tasks.join_all().await
}

#[tokio::test]
async fn a_registration_flood_is_refused_to_the_flooder_not_to_the_next_worker() {
    let dir = tempfile::tempdir().expect("tempdir");
    let s = scheduler(&dir.path().join("a.db"), Duration::from_secs(30)).await;
    register_many(&s, [10, 0, 0, 1], MAX_UNPROVEN_SESSIONS_PER_CLIENT).await;
    let refused = worker_at(&s, [10, 0, 0, 1]).await.expect_err("the flooder is refused");
    assert!(matches!(&refused, CoordinatorError::ResourceExhausted(m) if m.contains("address 10.0.0.1")), "{refused}");
    worker_at(&s, [10, 0, 0, 2]).await.expect("another client registers");
}

#[tokio::test]
async fn a_full_table_makes_room_by_forgetting_sessions_that_never_delivered() {
    let dir = tempfile::tempdir().expect("tempdir");
    let s = scheduler(&dir.path().join("a.db"), Duration::from_secs(30)).await;
    s.create_campaign(&by_the_coordinator(spec())).await.expect("create");
    let honest = worker(&s, 1).await;
    let grant = lease(&s, &honest, 1).await;
    s.submit(&honest, &grant.lease_id, &results(&grant)).await.expect("submit");
    let holder = worker(&s, 1).await;
    lease(&s, &holder, 1).await;
    let mut flood = Vec::new();
    for client in 0..10u8 {
        let room = MAX_REGISTERED_WORKERS - 2 - flood.len();
        flood.extend(register_many(&s, [10, 0, 1, client], room.min(MAX_UNPROVEN_SESSIONS_PER_CLIENT)).await);
    }
    assert_eq!(s.workers().len(), MAX_REGISTERED_WORKERS, "full");
    let newcomer = worker_at(&s, [10, 0, 2, 1]).await.expect("a new worker finds room");
    let known: std::collections::HashSet<String> = s.workers().into_iter().map(|w| w.id).collect();
    assert_eq!(known.len(), MAX_REGISTERED_WORKERS);
    for kept in [&honest, &holder, &newcomer] {
        assert!(known.contains(&kept.worker_id), "{} is kept", kept.worker_id);
    }
    assert!(!known.contains(&flood[0].worker_id), "the session silent longest that never delivered made room");
}

#[tokio::test]
async fn sessions_that_never_deliver_are_forgotten_within_seconds() {
    let dir = tempfile::tempdir().expect("tempdir");
    let s = scheduler(&dir.path().join("a.db"), Duration::from_secs(30)).await;
    s.create_campaign(&by_the_coordinator(spec())).await.expect("create");
    let (idle, delivered) = (worker(&s, 1).await, worker(&s, 1).await);
    let grant = lease(&s, &delivered, 1).await;
    s.submit(&delivered, &grant.lease_id, &results(&grant)).await.expect("submit");
    let later = std::time::Instant::now() + UNPROVEN_IDLE + Duration::from_secs(1);
    s.forget_idle_workers(&mut s.lock(), later);
    let known: Vec<String> = s.workers().into_iter().map(|w| w.id).collect();
    assert_eq!(
        known,
        vec![delivered.worker_id.clone()],
        "not 20 lease timeouts (10 min) for a session that did nothing"
    );
    let forgotten = s.heartbeat(&idle, &[]).expect_err("forgotten");
    assert!(matches!(forgotten, CoordinatorError::NotFound(_)), "{forgotten}");
}

#[tokio::test]
async fn sessions_that_only_heartbeat_take_no_share_of_the_work() {
    let dir = tempfile::tempdir().expect("tempdir");
    let timeout = Duration::from_millis(300);
    let s = scheduler(&dir.path().join("a.db"), timeout).await;
    s.create_campaign(&by_the_coordinator(spec())).await.expect("create");
    let idlers = register_many(&s, [10, 0, 0, 1], 300).await;
    // They keep their sessions alive past the lease timeout after registering, and never ask for work.
    for _ in 0..4 {
        tokio::time::sleep(timeout / 3).await;
        for idler in &idlers {
            s.heartbeat(idler, &[]).expect("heartbeat");
        }
    }
    let honest = worker(&s, 1).await;
    assert_eq!(lease(&s, &honest, 100).await.tasks.len(), 8, "all 8 pending evaluations, not 1 in 301");
}

#[tokio::test]
async fn worker_ids_stay_unique_when_workers_are_forgotten() {
    let dir = tempfile::tempdir().expect("tempdir");
    let s = scheduler(&dir.path().join("a.db"), Duration::from_secs(30)).await;
    s.create_campaign(&by_the_coordinator(spec())).await.expect("create");
    let (_first, holder) = (worker(&s, 1).await, worker(&s, 1).await);
    lease(&s, &holder, 1).await;
    s.forget_idle_workers(&mut s.lock(), std::time::Instant::now() + UNPROVEN_IDLE + Duration::from_secs(1));
    assert_eq!(s.workers().len(), 1, "the first is forgotten, the lease holder kept");
    let next = worker(&s, 1).await;
    assert_ne!(next.worker_id, holder.worker_id, "a new session never gets a live worker's id");
    s.heartbeat(&holder, &[]).expect("the holder's session is still its own");
}

#[tokio::test]
async fn a_worker_that_leaves_hands_back_its_leases_and_its_session_ends() {
    let dir = tempfile::tempdir().expect("tempdir");
    let s = scheduler(&dir.path().join("a.db"), Duration::from_secs(30)).await;
    s.create_campaign(&by_the_coordinator(spec())).await.expect("create");
    let (leaving, staying) = (worker(&s, 1).await, worker(&s, 1).await);
    let held = lease(&s, &leaving, 100).await.tasks.len();
    let mut rest = 0;
    while let Some(grant) = s.lease(&staying, LeaseSize::up_to(100), Duration::ZERO).await.expect("lease") {
        rest += grant.tasks.len();
    }
    assert_eq!(held + rest, 8);
    s.leave(&leaving).expect("leave");
    assert_eq!(lease(&s, &staying, 100).await.tasks.len(), held, "its tasks are leased again at once");
    let gone = s.lease(&leaving, LeaseSize::up_to(1), Duration::ZERO).await.expect_err("session ended");
    assert!(matches!(gone, CoordinatorError::NotFound(m) if m.contains("register")));
}

#[tokio::test]
async fn registrations_carry_bounded_text() {
    let dir = tempfile::tempdir().expect("tempdir");
    let s = scheduler(&dir.path().join("a.db"), Duration::from_secs(30)).await;
    let register = |name: String| {
        let s = s.clone();
        async move { s.register(&name, 1, evoadapt_proto::PROTOCOL_VERSION, evoadapt_sim::SIM_VERSION, None, None).await }
    };
    register("h".repeat(MAX_WORKER_NAME_BYTES)).await.expect("a name of the most bytes");
    let long = register("h".repeat(MAX_WORKER_NAME_BYTES + 1)).await.expect_err("too long");
    assert!(matches!(&long, CoordinatorError::InvalidArgument(m) if m.contains("name is 257 bytes")), "{long}");
    let version = "v".repeat(3 << 20);
    let refused = s.register("h", 1, &version, evoadapt_sim::SIM_VERSION, None, None).await.expect_err("too long");
    assert!(refused.to_string().len() < 200, "a long field is not echoed back: {refused}");
    s.flush().await.expect("flush");
    assert_eq!(s.store().workers().await.expect("workers").len(), 1, "nothing of the refused ones is stored");
}

#[tokio::test]
async fn scarce_work_goes_first_to_the_waiting_workers_furthest_behind_and_nobody_waits_long() {
    let dir = tempfile::tempdir().expect("tempdir");
    let s = scheduler(&dir.path().join("a.db"), Duration::from_secs(30)).await;
    s.create_campaign(&by_the_coordinator(spec())).await.expect("create");
    let (ahead, behind) = (worker(&s, 1).await, worker(&s, 1).await);
    // `ahead` delivers generation 0 alone: 8 results to `behind`'s none.
    loop {
        let grant = lease(&s, &ahead, 100).await;
        if grant.tasks[0].key.genome.generation() > 0 {
            s.release(&ahead, &grant.lease_id, &[]).await.expect("give generation 1 back");
            break;
        }
        s.submit(&ahead, &grant.lease_id, &results(&grant)).await.expect("submit");
    }
    // `behind` is in a long poll (as when a new generation wakes every waiting worker at once).
    s.lock().waiting.insert(behind.worker_id.clone(), 1);
    let size = LeaseSize { most: 100, worth: 2 };
    let yielded = s.lease(&ahead, size, Duration::ZERO).await.expect("lease");
    assert!(yielded.is_none(), "more than a lease ahead of a waiting worker, it leaves the work to it");
    let started = std::time::Instant::now();
    let taken = s.lease(&ahead, size, Duration::from_secs(2)).await.expect("lease").expect("work");
    assert!(
        started.elapsed() < Duration::from_secs(1) && !taken.tasks.is_empty(),
        "a worker behind that does not take the work holds nobody up for long: {:?}",
        started.elapsed()
    );
    s.lock().waiting.remove(&behind.worker_id);
    assert!(!lease(&s, &behind, 100).await.tasks.is_empty(), "the worker behind is served");
}

/// A scheduler whose run's generation 1 holds a copy of a result `producer` delivered in generation 0:
/// the scheduler, the run, the producer, the copy's key and the metrics it carries.
async fn a_copy_of_a_delivered_result(db: &Path) -> (Arc<Scheduler>, RunId, WorkerSession, EvalKey, Metrics) {
    let s = scheduler(db, Duration::from_secs(30)).await;
    let (_, runs) = s.create_campaign(&by_the_coordinator(spec())).await.expect("create");
    let producer = worker(&s, 1).await;
    loop {
        let grant = lease(&s, &producer, 100).await;
        if grant.tasks[0].key.genome.generation() > 0 {
            s.release(&producer, &grant.lease_id, &[]).await.expect("give generation 1 back");
            break;
        }
        s.submit(&producer, &grant.lease_id, &results(&grant)).await.expect("submit");
    }
    // Generation 1 carries copies of generation-0 results (its elite at least).
    let (copy, claimed) = {
        let state = s.lock();
        let run = &state.runs[&runs[0]];
        let key = *run.producers.iter().find(|(_, p)| *p == crate::model::REUSED).expect("a reused copy").0;
        (key, run.done[&key])
    };
    (s, runs[0], producer, copy, claimed)
}

async fn quarantines_of(s: &Scheduler, worker: &WorkerSession) -> i64 {
    s.flush().await.expect("flush");
    sqlx::query_scalar("SELECT COUNT(*) FROM quarantines WHERE worker_id = ?")
        .bind(&worker.worker_id)
        .fetch_one(&s.store().pool)
        .await
        .expect("count")
}

#[tokio::test]
async fn a_lie_found_on_a_reused_copy_quarantines_the_worker_that_produced_the_original() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (s, run, producer, copy, claimed) = a_copy_of_a_delivered_result(&dir.path().join("a.db")).await;
    // Suppose the coordinator's own evaluation contradicts the copy: the original was a lie.
    let truth = Metrics { distance_m: claimed.distance_m / 2.0, ..claimed };
    s.correct(&mut s.lock(), run, &[(copy, truth)]);
    let listed = s.workers();
    let blamed = listed.iter().find(|w| w.id == producer.worker_id).expect("the producer");
    assert!(blamed.quarantined.is_some(), "the original's producer is quarantined");
    assert!(listed.iter().all(|w| w.id != crate::model::REUSED), "nobody called 'reused' is");
    assert_eq!(quarantines_of(&s, &producer).await, 1, "the quarantine is recorded against the producer");
}

#[tokio::test]
async fn a_liar_that_left_and_was_forgotten_is_quarantined_all_the_same() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (s, run, producer, copy, claimed) = a_copy_of_a_delivered_result(&dir.path().join("a.db")).await;
    s.leave(&producer).expect("leave");
    let much_later =
        std::time::Instant::now() + Duration::from_secs(30) * WORKER_IDLE_TIMEOUTS + Duration::from_secs(1);
    s.forget_idle_workers(&mut s.lock(), much_later);
    assert!(s.workers().is_empty(), "forgotten");
    let truth = Metrics { distance_m: claimed.distance_m / 2.0, ..claimed };
    s.correct(&mut s.lock(), run, &[(copy, truth)]);
    assert_eq!(quarantines_of(&s, &producer).await, 1, "recorded though no longer in memory");
}

/// Which of a run's current evaluations the spot-check draw picks (at a fraction of one half).
fn spot_picks(s: &Scheduler, run: RunId) -> Vec<EvalKey> {
    let state = s.lock();
    let run = &state.runs[&run];
    run.keys().filter(|key| super::verify::spot_value(run, *key) < 0.5).collect()
}

#[tokio::test]
async fn the_spot_check_draw_is_keyed_by_a_secret_that_no_answer_shows_and_resume_keeps() {
    let dir = tempfile::tempdir().expect("tempdir");
    let db = dir.path().join("a.db");
    let mut campaign = spec();
    campaign.ga.population = 64;
    let (picks_before, run) = {
        let s = scheduler(&db, Duration::from_secs(30)).await;
        let (_, first) = s.create_campaign(&campaign).await.expect("create");
        let (_, second) = s.create_campaign(&campaign).await.expect("the same campaign again");
        let picks = (spot_picks(&s, first[0]), spot_picks(&s, second[0]));
        // Same seed, same keys but for the run id: what a worker can read decides nothing.
        let relabel = |keys: &[EvalKey]| -> Vec<(u32, u32, u32)> {
            keys.iter().map(|k| (k.genome.generation(), k.genome.index(), k.scenario)).collect()
        };
        assert_ne!(relabel(&picks.0), relabel(&picks.1), "two campaigns of one seed draw differently");
        let secret = s.lock().runs[&first[0]].spot_secret.clone().expect("a new campaign has a secret");
        assert!(!format!("{:?}", s.lock().runs[&first[0]].spot_secret).contains(secret.expose()), "Debug redacts");
        let shown = format!(
            "{}{}{}",
            serde_json::to_string(&s.store().list_campaigns().await.expect("campaigns")).expect("json"),
            serde_json::to_string(&s.store().list_runs(None).await.expect("runs")).expect("json"),
            s.store().campaign_specs().await.expect("specs").into_iter().map(|(_, spec)| spec).collect::<String>(),
        );
        assert!(!shown.contains(secret.expose()), "no listing, run or specification carries the secret");
        s.flush().await.expect("flush");
        (picks.0, first[0])
    };
    let resumed = scheduler(&db, Duration::from_secs(30)).await;
    assert_eq!(spot_picks(&resumed, run), picks_before, "a restarted coordinator draws exactly as before");
}
