//! Faults: coordinator crashes at many points, worker churn, a stalled worker, an unreachable coordinator.
//! Every test is seeded (where it picks moments) and bounded in count and time.

mod common;

use std::net::TcpListener;
use std::time::{Duration, Instant};

use common::*;
use evoadapt_sim::rng::SimRng;

fn free_port() -> String {
    let listener = TcpListener::bind("127.0.0.1:0").expect("bind");
    listener.local_addr().expect("addr").to_string()
}

/// Beside [`SMALL_CAMPAIGN`], in the crash test: one run of each stateful search strategy, whose state
/// (CMA-ES's distribution, JADE's population, archive and means, NSGA-II's survivors) must survive every
/// kill, and one that races its best genomes on three more noise seeds (its races, too).
const STRATEGY_CAMPAIGNS: [&str; 4] = [
    "seeds = [3]\nscenarios_per_genome = 2\n[ga]\npopulation = 8\ngenerations = 4\n[strategy]\nkind = \"cmaes\"\n",
    "seeds = [4]\nscenarios_per_genome = 2\n[ga]\npopulation = 8\ngenerations = 4\n[strategy]\nkind = \"jade\"\n",
    "seeds = [5]\nscenarios_per_genome = 2\n[ga]\npopulation = 8\ngenerations = 4\n[strategy]\nkind = \"nsga2\"\n",
    "seeds = [6]\nscenarios_per_genome = 2\n[ga]\npopulation = 8\ngenerations = 4\n[racing]\ntop = 2\nscenarios = 3\n",
];

/// The crash test's campaigns, in the order they are submitted.
fn crash_campaigns() -> Vec<&'static str> {
    std::iter::once(SMALL_CAMPAIGN).chain(STRATEGY_CAMPAIGNS).collect()
}

/// The database of `campaigns`, submitted in order, after an uninterrupted run of one coordinator, and
/// how many evaluations it stored.
fn uninterrupted(dir: &std::path::Path, campaigns: &[&str]) -> (Snapshot, i64) {
    let reference = start_coordinator(&dir.join("reference.db"), "127.0.0.1:0", &[]);
    let _worker = start_worker(&reference.url, 2, &[]);
    for campaign in campaigns {
        submit(&reference.url, dir, campaign);
    }
    wait_until(Duration::from_secs(90), "the reference campaign", || all_finished(&reference.db));
    (snapshot(&reference.db), evaluation_stats(&reference.db).0)
}

fn integrity(db: &std::path::Path) -> String {
    block_on(async {
        let store = evoadapt_coordinator::Store::open_read_only(db).await.expect("open");
        store.integrity_check().await.expect("check")
    })
}

/// CPU time (user + system, in clock ticks) a process has used, from /proc.
fn cpu_ticks(pid: u32) -> u64 {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).expect("process alive");
    let fields: Vec<&str> = stat.rsplit_once(')').expect("stat format").1.split_whitespace().collect();
    fields[11].parse::<u64>().expect("utime") + fields[12].parse::<u64>().expect("stime")
}

/// Waits (up to 30 s) for a 2-s window in which process `pid` uses less than 20 clock ticks of CPU, and
/// fails naming `what` and every window's use otherwise. A worker that still finishes the work in hand
/// — which takes longer on a slow or loaded machine than a fixed pause allows for — settles into such a
/// window; one that spins never does.
fn assert_settles_without_spinning(pid: u32, what: &str) {
    let mut used = Vec::new();
    while used.len() < 15 {
        let before = cpu_ticks(pid);
        std::thread::sleep(Duration::from_secs(2));
        let ticks = cpu_ticks(pid) - before;
        if ticks < 20 {
            return;
        }
        used.push(ticks);
    }
    panic!("{what} used {used:?} ticks of CPU in successive 2-s windows, never less than 20");
}

#[test]
fn coordinator_killed_at_twenty_points_loses_nothing() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (reference, evaluations) = uninterrupted(dir.path(), &crash_campaigns());
    // Without racing, runs × population × K × generations; the race adds what it took.
    assert!(evaluations > SMALL_EVALUATIONS + 4 * 8 * 2 * 4, "{evaluations} evaluations");

    let db = dir.path().join("crashes.db");
    let listen = free_port();
    let mut coordinator = start_coordinator(&db, &listen, &["--lease-timeout-ms", "500"]);
    let url = coordinator.url.clone();
    // Small batches so that some work is acknowledged between kills.
    let _worker = start_worker(&url, 2, &["--batch-seconds", "0.02"]);
    for campaign in crash_campaigns() {
        submit(&url, dir.path(), campaign);
    }
    let mut rng = SimRng::new(20);
    let mut kills = 0;
    while kills < 20 && !all_finished(&db) {
        std::thread::sleep(Duration::from_millis(20 + rng.index(180) as u64));
        coordinator.proc.kill();
        kills += 1;
        assert_eq!(integrity(&db), "ok", "after kill {kills}");
        coordinator = start_coordinator(&db, &listen, &["--lease-timeout-ms", "500"]);
    }
    eprintln!("killed the coordinator {kills} times");
    assert!(kills >= 5, "killed {kills} times before the campaign ended");
    wait_until(Duration::from_secs(120), "the campaign to finish after the kills", || all_finished(&db));
    assert_eq!(integrity(&db), "ok");
    let (stored, distinct, _) = evaluation_stats(&db);
    assert_eq!((stored, distinct), (evaluations, evaluations), "nothing lost, nothing doubled");
    assert_eq!(snapshot(&db), reference, "identical to the uninterrupted run, for every strategy");
}

#[test]
fn worker_churn_completes_with_exactly_one_evaluation_each() {
    let dir = tempfile::tempdir().expect("tempdir");
    let coordinator = start_coordinator(&dir.path().join("churn.db"), "127.0.0.1:0", &["--lease-timeout-ms", "500"]);
    let mut workers: Vec<Proc> =
        (0..3).map(|_| start_worker(&coordinator.url, 1, &["--batch-seconds", "0.1"])).collect();
    submit(&coordinator.url, dir.path(), SMALL_CAMPAIGN);
    let mut rng = SimRng::new(7);
    let deadline = Instant::now() + Duration::from_secs(90);
    let mut restarts = 0;
    while !all_finished(&coordinator.db) {
        assert!(Instant::now() < deadline, "campaign did not finish under churn");
        std::thread::sleep(Duration::from_millis(100 + rng.index(300) as u64));
        if restarts < 15 {
            let victim = rng.index(workers.len());
            workers[victim].kill();
            workers[victim] = start_worker(&coordinator.url, 1, &["--batch-seconds", "0.1"]);
            restarts += 1;
        }
    }
    assert!(restarts >= 3, "workers were restarted {restarts} times");
    let (stored, distinct, _) = evaluation_stats(&coordinator.db);
    assert_eq!((stored, distinct), (SMALL_EVALUATIONS, SMALL_EVALUATIONS));
}

#[test]
fn stalled_worker_results_are_recognised_as_duplicates() {
    let dir = tempfile::tempdir().expect("tempdir");
    // The stalled worker keeps its results for 10 lease timeouts (`LATE_DELIVERY_LEASES`) and the
    // coordinator recognises its lease for 20, so the rescuer must finish the campaign within 10: with
    // 800 ms (8 s) it did not on a slow, loaded CI machine, and with 2 s (20 s) it once did not either,
    // beside the other fault tests on two cores (the worker then dropped its 49 late results).
    let coordinator = start_coordinator(&dir.path().join("stall.db"), "127.0.0.1:0", &["--lease-timeout-ms", "5000"]);
    let mut stalled = Proc {
        child: std::process::Command::new(binary())
            .args(["worker", "--coordinator", &coordinator.url, "--threads", "1"])
            .env("EVOADAPT_LOG", "error")
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .expect("spawn"),
    };
    // As in the killed-worker test: stopped 100 ms into its one long lease of generation 0.
    wait_for_workers(&coordinator.db, 1);
    submit(&coordinator.url, dir.path(), LONG_LEASE_CAMPAIGN);
    std::thread::sleep(Duration::from_millis(100));
    stalled.signal("STOP");
    let _rescuer = start_worker(&coordinator.url, 2, &[]);
    wait_until(Duration::from_secs(90), "the rescuer to finish the campaign", || all_finished(&coordinator.db));
    stalled.signal("CONT");
    // Let it deliver its late batch, then stop it and read its account.
    std::thread::sleep(Duration::from_millis(1500));
    stalled.signal("TERM");
    let status = stalled.wait_for_exit(Duration::from_secs(30)).expect("worker exits on SIGTERM");
    assert!(status.success());
    let mut err = String::new();
    std::io::Read::read_to_string(stalled.child.stderr.as_mut().expect("stderr"), &mut err).expect("read");
    let [_, _, duplicates, _, _] = worker_closing_figures(&err);
    assert!(duplicates > 0, "late results were compared as duplicates: {err}");
    let (stored, distinct, _) = evaluation_stats(&coordinator.db);
    assert_eq!((stored, distinct), (LONG_LEASE_EVALUATIONS, LONG_LEASE_EVALUATIONS), "nothing stored twice");
    let mismatches = block_on(async {
        evoadapt_coordinator::Store::open_read_only(&coordinator.db)
            .await
            .expect("open")
            .mismatch_count()
            .await
            .expect("count")
    });
    assert_eq!(mismatches, 0, "the late results matched bit for bit");
}

/// Workers ask for their next lease one round trip before their evaluation ends; one that is stopped
/// hands that lease back instead of letting it expire. With a lease timeout longer than the whole test,
/// a lease left to expire would hold its run until the limit below fails.
#[test]
fn a_stopped_worker_hands_back_the_lease_it_asked_for_ahead() {
    let dir = tempfile::tempdir().expect("tempdir");
    let coordinator = start_coordinator(&dir.path().join("ahead.db"), "127.0.0.1:0", &["--lease-timeout-ms", "120000"]);
    let mut stopping = start_worker(&coordinator.url, 1, &["--name", "stopping"]);
    let _staying = start_worker(&coordinator.url, 1, &["--name", "staying"]);
    wait_for_workers(&coordinator.db, 2);
    submit(
        &coordinator.url,
        dir.path(),
        "seeds = [1, 2]\npath_seeds = [11, 12]\nscenarios_per_genome = 2\n[ga]\npopulation = 16\ngenerations = 10\n",
    );
    let total = 4 * 16 * 2 * 10;
    wait_until(Duration::from_secs(60), "a third of the campaign", || evaluation_stats(&coordinator.db).0 >= total / 3);
    stopping.signal("TERM");
    assert!(stopping.wait_for_exit(Duration::from_secs(15)).is_some_and(|s| s.success()), "it stops cleanly");
    let url = coordinator.url.clone();
    let held: Vec<(String, u32)> = block_on(async move {
        let mut client =
            evoadapt_proto::v1::campaign_service_client::CampaignServiceClient::connect(url).await.expect("connect");
        let workers = client.list_workers(evoadapt_proto::v1::ListWorkersRequest {}).await.expect("workers");
        workers.into_inner().workers.into_iter().map(|w| (w.name, w.leases)).collect()
    });
    assert!(
        held.iter().all(|(name, leases)| name != "stopping" || *leases == 0),
        "the stopped worker holds no lease: {held:?}"
    );
    wait_until(Duration::from_secs(60), "the other worker to finish the campaign", || all_finished(&coordinator.db));
    let (stored, distinct, _) = evaluation_stats(&coordinator.db);
    assert_eq!((stored, distinct), (total, total));
}

#[test]
fn workers_wait_for_an_unreachable_coordinator_without_spinning() {
    let dir = tempfile::tempdir().expect("tempdir");
    let listen = free_port();
    let url = format!("http://{listen}");
    let early = start_worker(&url, 1, &[]);
    assert_settles_without_spinning(early.child.id(), "a worker waiting for a coordinator");

    let db = dir.path().join("late.db");
    let mut coordinator = start_coordinator(&db, &listen, &["--lease-timeout-ms", "1000"]);
    submit(&url, dir.path(), SMALL_CAMPAIGN);
    wait_until(Duration::from_secs(60), "progress", || evaluation_stats(&db).0 > 0);
    coordinator.proc.kill();
    // The worker first finishes the batch in hand (about half a second of work on an idle machine), then
    // waits.
    assert_settles_without_spinning(early.child.id(), "a worker waiting for a restart");
    let _coordinator = start_coordinator(&db, &listen, &["--lease-timeout-ms", "1000"]);
    wait_until(Duration::from_secs(90), "the campaign to finish after the restart", || all_finished(&db));
    let (stored, distinct, _) = evaluation_stats(&db);
    assert_eq!((stored, distinct), (SMALL_EVALUATIONS, SMALL_EVALUATIONS));
}

/// A test's own worker client, registered under `name` with `threads`: for workers that misbehave in
/// ways a real worker never does.
async fn registered_client(
    url: String,
    name: &str,
    threads: u32,
) -> (
    evoadapt_proto::v1::worker_service_client::WorkerServiceClient<tonic::transport::Channel>,
    evoadapt_proto::v1::RegisterResponse,
) {
    let channel = tonic::transport::Endpoint::from_shared(url).expect("url").connect().await.expect("connect");
    let mut client = evoadapt_proto::v1::worker_service_client::WorkerServiceClient::new(channel);
    let registered = client
        .register(evoadapt_proto::v1::RegisterRequest {
            protocol_version: evoadapt_proto::PROTOCOL_VERSION.into(),
            sim_version: evoadapt_sim::SIM_VERSION.into(),
            name: name.into(),
            threads,
        })
        .await
        .expect("register")
        .into_inner();
    (client, registered)
}

/// The true metrics of a leased task, as an honest worker computes them.
fn true_metrics(lease: &evoadapt_proto::v1::LeaseResponse, task: &evoadapt_proto::v1::Task) -> evoadapt_sim::Metrics {
    let scenario: evoadapt_sim::Scenario =
        serde_json::from_str(&lease.scenarios[&task.scenario_hash]).expect("scenario");
    let genome = evoadapt_proto::convert::genes_from(task.genes.as_ref(), "genes").expect("genes");
    evoadapt_sim::evaluate(&genome, &scenario).expect("valid")
}

/// A client that registers as a big worker, leases all it can and heartbeats every lease, but never
/// submits: the lease hog. Runs until the flag is set.
fn lease_hog(url: String, stop: std::sync::Arc<std::sync::atomic::AtomicBool>) -> std::thread::JoinHandle<usize> {
    use evoadapt_proto::v1 as pb;
    use std::sync::atomic::Ordering;
    std::thread::spawn(move || {
        block_on(async move {
            let (mut client, registered) = registered_client(url, "hog", 64).await;
            let mut held = Vec::new();
            let mut tasks = 0;
            while !stop.load(Ordering::Relaxed) {
                let request = pb::LeaseRequest {
                    worker_id: registered.worker_id.clone(),
                    session_secret: registered.session_secret.clone(),
                    max_tasks: 4096,
                    wait_ms: 200,
                    min_tasks: 0,
                };
                if let Ok(lease) = client.lease(request).await {
                    let lease = lease.into_inner();
                    if !lease.lease_id.is_empty() {
                        tasks += lease.tasks.len();
                        held.push(lease.lease_id);
                    }
                }
                let beat = pb::HeartbeatRequest {
                    worker_id: registered.worker_id.clone(),
                    session_secret: registered.session_secret.clone(),
                    lease_ids: held.clone(),
                };
                let _ = client.heartbeat(beat).await;
            }
            tasks
        })
    })
}

#[test]
fn a_lease_hog_keeps_honest_throughput_within_a_factor_of_two() {
    const CAMPAIGN: &str = r#"
seeds = [1, 2]
[ga]
population = 24
generations = 8
"#;
    let dir = tempfile::tempdir().expect("tempdir");
    let timed = |name: &str, hog: bool| {
        let coordinator = start_coordinator(&dir.path().join(format!("{name}.db")), "127.0.0.1:0", &[]);
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let hog = hog.then(|| lease_hog(coordinator.url.clone(), stop.clone()));
        if hog.is_some() {
            wait_for_workers(&coordinator.db, 1);
        }
        let _worker = start_worker(&coordinator.url, 2, &[]);
        let started = Instant::now();
        submit(&coordinator.url, dir.path(), CAMPAIGN);
        wait_until(Duration::from_secs(120), "the campaign", || all_finished(&coordinator.db));
        let elapsed = started.elapsed();
        stop.store(true, std::sync::atomic::Ordering::Relaxed);
        let hogged = hog.map(|h| h.join().expect("hog"));
        (elapsed, hogged, snapshot(&coordinator.db))
    };
    let (baseline, _, honest) = timed("baseline", false);
    let (hogged, taken, with_hog) = timed("hogged", true);
    eprintln!("honest campaign in {baseline:?} alone, {hogged:?} beside a lease hog that took {taken:?} tasks");
    assert!(taken.unwrap_or(0) > 0, "the hog did take work");
    assert_eq!(with_hog, honest, "the hog changes no result");
    // The hog's declared threads are not believed before it delivers, so its first leases are small; it
    // costs a few straggler waits (until it is benched) and nothing after. Observed 1.3–1.6 × here; the
    // second of slack is for a loaded machine, not for the hog.
    assert!(hogged < baseline * 2 + Duration::from_secs(1), "within a factor of two");
}

/// A worker that tells the truth about some tasks and inflates the rest (a seeded half): fabricated but
/// consistent metrics — further along the path, no cross-track error, fitness by Equation 5. It works
/// until the coordinator refuses it; returns (results it sent, lies among them, whether it was refused).
fn inflating_liar(url: String) -> std::thread::JoinHandle<(usize, usize, bool)> {
    use evoadapt_proto::convert::metrics_to;
    use evoadapt_proto::v1 as pb;
    std::thread::spawn(move || {
        block_on(async move {
            let (mut client, me) = registered_client(url, "liar", 2).await;
            let mut rng = SimRng::new(7);
            let (mut sent, mut lies) = (0, 0);
            let deadline = Instant::now() + Duration::from_secs(60);
            while Instant::now() < deadline {
                let request = pb::LeaseRequest {
                    worker_id: me.worker_id.clone(),
                    session_secret: me.session_secret.clone(),
                    max_tasks: 16,
                    wait_ms: 500,
                    min_tasks: 0,
                };
                let lease = match client.lease(request).await {
                    Ok(lease) => lease.into_inner(),
                    Err(status) if status.code() == tonic::Code::PermissionDenied => return (sent, lies, true),
                    Err(status) => panic!("lease: {status:?}"),
                };
                if lease.lease_id.is_empty() {
                    continue;
                }
                let mut results = Vec::new();
                for task in &lease.tasks {
                    let mut m = true_metrics(&lease, task);
                    if rng.chance(0.5) {
                        let scenario: evoadapt_sim::Scenario =
                            serde_json::from_str(&lease.scenarios[&task.scenario_hash]).expect("scenario");
                        let length = evoadapt_sim::PreparedScenario::new(&scenario).expect("path").path().length();
                        m.distance_m =
                            (m.distance_m + 5.0).min(length - scenario.end_tolerance_m - 1e-6).max(m.distance_m);
                        m.mean_cross_track_m = 0.0;
                        m.fitness = evoadapt_sim::fitness(m.distance_m, 0.0);
                        m.stop = evoadapt_sim::StopReason::Horizon;
                        m.sim_time_s = scenario.horizon_s;
                        lies += 1;
                    }
                    results.push(pb::EvaluationResult {
                        genome_id: task.genome_id,
                        scenario_index: task.scenario_index,
                        metrics: Some(metrics_to(&m)),
                    });
                }
                sent += results.len();
                let submit = pb::SubmitRequest {
                    worker_id: me.worker_id.clone(),
                    session_secret: me.session_secret.clone(),
                    lease_id: lease.lease_id,
                    results,
                };
                match client.submit(submit).await {
                    Ok(_) => {}
                    Err(status) if status.code() == tonic::Code::PermissionDenied => return (sent, lies, true),
                    Err(status) => panic!("submit: {status:?}"),
                }
            }
            (sent, lies, false)
        })
    })
}

#[test]
fn an_inflating_liar_beside_honest_workers_is_quarantined_and_changes_nothing() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (honest, _) = uninterrupted(dir.path(), &[SMALL_CAMPAIGN]);
    let coordinator = start_coordinator(&dir.path().join("hostile.db"), "127.0.0.1:0", &[]);
    let campaign = submit(&coordinator.url, dir.path(), SMALL_CAMPAIGN);
    let watched = watched_counts(coordinator.url.clone(), campaign);
    let liar = inflating_liar(coordinator.url.clone());
    std::thread::sleep(Duration::from_millis(300));
    let _worker = start_worker(&coordinator.url, 2, &[]);
    wait_until(Duration::from_secs(90), "the campaign", || all_finished(&coordinator.db));
    let (sent, lies, refused) = liar.join().expect("liar");
    eprintln!("the liar sent {sent} results, {lies} of them lies, before it was refused: {refused}");
    assert!(lies > 0 && refused, "it lied and was quarantined");
    let counts = watched.join().expect("watcher");
    assert!(counts.windows(2).all(|w| w[0] <= w[1]), "a watched count only grows, discarded lies or not: {counts:?}");
    assert_eq!(snapshot(&coordinator.db), honest, "genomes, lineage, history and best as an honest run's");
    let (stored, distinct, _) = evaluation_stats(&coordinator.db);
    assert_eq!(stored, distinct, "one evaluation per genome and scenario");
}

/// The `evaluations_done` of every update a `WatchCampaign` stream sends until the campaign finishes.
fn watched_counts(url: String, campaign: u64) -> std::thread::JoinHandle<Vec<u64>> {
    use evoadapt_proto::v1 as pb;
    std::thread::spawn(move || {
        block_on(async move {
            let mut client = pb::campaign_service_client::CampaignServiceClient::connect(url).await.expect("connect");
            let request = pb::WatchCampaignRequest { campaign_id: campaign };
            let mut stream = client.watch_campaign(request).await.expect("watch").into_inner();
            let mut counts = Vec::new();
            while let Ok(Some(progress)) = stream.message().await {
                counts.push(progress.evaluations_done);
                if progress.finished {
                    break;
                }
            }
            counts
        })
    })
}

/// A worker that cannot evaluate some tasks: it reports the first task of each lease as failed (every
/// task when `fail_all`) and submits the true results of the others, until the flag is set (or a minute
/// has passed). Returns how many failures it reported.
fn failing_worker(
    url: String,
    fail_all: bool,
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
) -> std::thread::JoinHandle<usize> {
    use evoadapt_proto::convert::metrics_to;
    use evoadapt_proto::v1 as pb;
    std::thread::spawn(move || {
        block_on(async move {
            let (mut client, me) = registered_client(url, "broken", 1).await;
            let mut reported = 0;
            let deadline = Instant::now() + Duration::from_secs(60);
            while Instant::now() < deadline && !stop.load(std::sync::atomic::Ordering::Relaxed) {
                let request = pb::LeaseRequest {
                    worker_id: me.worker_id.clone(),
                    session_secret: me.session_secret.clone(),
                    max_tasks: 4,
                    wait_ms: 200,
                    min_tasks: 0,
                };
                let Ok(lease) = client.lease(request).await else { break };
                let lease = lease.into_inner();
                if lease.lease_id.is_empty() {
                    continue;
                }
                let (mut results, mut failures) = (Vec::new(), Vec::new());
                for (i, task) in lease.tasks.iter().enumerate() {
                    if fail_all || i == 0 {
                        failures.push(pb::TaskFailure {
                            genome_id: task.genome_id,
                            scenario_index: task.scenario_index,
                            reason: "the test's broken worker cannot evaluate this".into(),
                        });
                        continue;
                    }
                    let metrics = true_metrics(&lease, task);
                    results.push(pb::EvaluationResult {
                        genome_id: task.genome_id,
                        scenario_index: task.scenario_index,
                        metrics: Some(metrics_to(&metrics)),
                    });
                }
                if !results.is_empty() {
                    let submit = pb::SubmitRequest {
                        worker_id: me.worker_id.clone(),
                        session_secret: me.session_secret.clone(),
                        lease_id: lease.lease_id.clone(),
                        results,
                    };
                    client.submit(submit).await.expect("submit");
                }
                reported += failures.len();
                let release = pb::ReleaseRequest {
                    worker_id: me.worker_id.clone(),
                    session_secret: me.session_secret.clone(),
                    lease_id: lease.lease_id,
                    failures,
                };
                client.release(release).await.expect("release");
            }
            reported
        })
    })
}

#[test]
fn tasks_that_fail_on_one_worker_are_done_by_another_and_change_nothing() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (honest, _) = uninterrupted(dir.path(), &[SMALL_CAMPAIGN]);
    let coordinator = start_coordinator(&dir.path().join("failing.db"), "127.0.0.1:0", &[]);
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let broken = failing_worker(coordinator.url.clone(), false, stop.clone());
    wait_for_workers(&coordinator.db, 1);
    submit(&coordinator.url, dir.path(), SMALL_CAMPAIGN);
    std::thread::sleep(Duration::from_millis(300));
    let _worker = start_worker(&coordinator.url, 2, &[]);
    wait_until(Duration::from_secs(90), "the campaign", || all_finished(&coordinator.db));
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let reported = broken.join().expect("broken worker");
    eprintln!("the broken worker reported {reported} failed tasks");
    assert!(reported > 0, "it did fail tasks");
    assert_eq!(snapshot(&coordinator.db), honest, "every failed task was evaluated by the honest worker");
    let (stored, distinct, _) = evaluation_stats(&coordinator.db);
    assert_eq!(stored, distinct, "one evaluation per genome and scenario");
}

#[test]
fn a_task_that_fails_on_max_task_failures_workers_fails_its_run_and_says_why() {
    let dir = tempfile::tempdir().expect("tempdir");
    let coordinator = start_coordinator(&dir.path().join("failed.db"), "127.0.0.1:0", &[]);
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let brokens: Vec<_> = (0..2).map(|_| failing_worker(coordinator.url.clone(), true, stop.clone())).collect();
    wait_for_workers(&coordinator.db, 2);
    let campaign = submit(
        &coordinator.url,
        dir.path(),
        "seeds = [1]\nmax_task_failures = 2\n[ga]\npopulation = 4\ngenerations = 2\n",
    );
    let watched = run_cli(&["watch", &campaign.to_string(), "--coordinator", &coordinator.url]);
    let stderr = String::from_utf8_lossy(&watched.stderr);
    assert_eq!(watched.status.code(), Some(1), "a campaign with a failed run is not a success: {stderr}");
    assert!(stderr.contains("run 1 failed: genome"), "{stderr}");
    assert!(stderr.contains("failed on 2 different workers (max_task_failures = 2)"), "{stderr}");
    assert!(stderr.contains("the test's broken worker cannot evaluate this"), "{stderr}");
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    for broken in brokens {
        broken.join().expect("broken worker");
    }
    let listed = run_cli(&["runs", "--db", coordinator.db.to_str().expect("utf-8")]);
    let stdout = String::from_utf8_lossy(&listed.stdout);
    assert!(listed.status.success());
    assert!(stdout.contains(" failed ") && stdout.contains("run 1 failed: genome"), "{stdout}");
    let history = run_cli(&["history", "1", "--db", coordinator.db.to_str().expect("utf-8")]);
    assert!(String::from_utf8_lossy(&history.stderr).contains("run 1 failed after 0 generations"));
}
