//! End-to-end: a coordinator and worker processes on loopback complete campaigns; results do not depend
//! on the number of workers or on coordinator crashes; killed workers' work is re-leased exactly once.

mod common;

use std::time::Duration;

use common::*;

fn finish(coordinator: &Coordinator, limit: Duration) {
    wait_until(limit, "the campaign to finish", || all_finished(&coordinator.db));
}

#[test]
fn coordinator_and_two_workers_complete_a_campaign() {
    let dir = tempfile::tempdir().expect("tempdir");
    let coordinator = start_coordinator(&dir.path().join("c.db"), "127.0.0.1:0", &[]);
    let _w1 = start_worker(&coordinator.url, 1, &[]);
    let _w2 = start_worker(&coordinator.url, 1, &[]);
    let campaign = submit(&coordinator.url, dir.path(), SMALL_CAMPAIGN);
    let watched = run_cli(&["watch", &campaign.to_string(), "--coordinator", &coordinator.url]);
    assert!(watched.status.success(), "{}", String::from_utf8_lossy(&watched.stderr));
    finish(&coordinator, Duration::from_secs(60));
    let (stored, distinct, _) = evaluation_stats(&coordinator.db);
    assert_eq!((stored, distinct), (SMALL_EVALUATIONS, SMALL_EVALUATIONS));
    let snap = snapshot(&coordinator.db);
    assert_eq!(snap.runs.len(), 4);
    assert!(snap.history.iter().all(|h| h.len() == 4));
    // Elitism keeps the best: best fitness never decreases within a run.
    for h in &snap.history {
        assert!(h.windows(2).all(|w| w[1].best_fitness >= w[0].best_fitness), "{h:?}");
    }
    // The live query answers what the file says.
    let live = run_cli(&["runs", "--coordinator", &coordinator.url, "--json"]);
    let file = run_cli(&["runs", "--db", coordinator.db.to_str().expect("utf-8"), "--json"]);
    assert!(live.status.success() && file.status.success());
    assert_eq!(live.stdout, file.stdout);
    // A newcomer's last step: plot the history and the best adapter's trajectory from the live coordinator.
    let history_svg = dir.path().join("history.svg");
    let plotted = run_cli(&[
        "plot",
        "history",
        "1",
        "2",
        "--coordinator",
        &coordinator.url,
        "--out",
        history_svg.to_str().expect("utf-8"),
    ]);
    assert!(plotted.status.success(), "{}", String::from_utf8_lossy(&plotted.stderr));
    assert!(std::fs::read_to_string(&history_svg).expect("svg").contains("run 2 (seed 2) max"));
    let best = run_cli(&["best", "1", "--coordinator", &coordinator.url, "--json"]);
    let best: serde_json::Value = serde_json::from_slice(&best.stdout).expect("json");
    let genome = best[0]["genome_id"].as_u64().expect("id").to_string();
    let trajectory_svg = dir.path().join("trajectory.svg");
    let plotted = run_cli(&[
        "plot",
        "trajectory",
        "--genome-id",
        &genome,
        "--coordinator",
        &coordinator.url,
        "--out",
        trajectory_svg.to_str().expect("utf-8"),
    ]);
    assert!(plotted.status.success(), "{}", String::from_utf8_lossy(&plotted.stderr));
    assert!(std::fs::read_to_string(&trajectory_svg).expect("svg").contains("baseline"));
}

#[test]
fn results_do_not_depend_on_workers_or_coordinator_crashes() {
    let dir = tempfile::tempdir().expect("tempdir");

    // One worker.
    let one = start_coordinator(&dir.path().join("one.db"), "127.0.0.1:0", &[]);
    let _w = start_worker(&one.url, 1, &[]);
    submit(&one.url, dir.path(), SMALL_CAMPAIGN);
    finish(&one, Duration::from_secs(60));

    // Three workers.
    let three = start_coordinator(&dir.path().join("three.db"), "127.0.0.1:0", &[]);
    let _ws: Vec<_> = (0..3).map(|_| start_worker(&three.url, 1, &[])).collect();
    submit(&three.url, dir.path(), SMALL_CAMPAIGN);
    finish(&three, Duration::from_secs(60));

    // A coordinator SIGKILLed mid-run, restarted on the same port and database.
    let db = dir.path().join("crash.db");
    let mut crash = start_coordinator(&db, "127.0.0.1:0", &["--lease-timeout-ms", "1000"]);
    let listen = crash.url.trim_start_matches("http://").to_owned();
    let _w = start_worker(&crash.url, 1, &[]);
    submit(&crash.url, dir.path(), SMALL_CAMPAIGN);
    let mut kills = 0;
    for _ in 0..3 {
        wait_until(Duration::from_secs(60), "progress before the kill", || {
            let done: u32 = runs(&db).iter().map(|r| r.generations_done).sum();
            done > kills * 3
        });
        if all_finished(&db) {
            break;
        }
        crash.proc.kill();
        kills += 1;
        crash = start_coordinator(&db, &listen, &["--lease-timeout-ms", "1000"]);
    }
    assert!(kills >= 1, "the coordinator was killed at least once mid-run");
    finish(&crash, Duration::from_secs(60));

    let reference = snapshot(&one.db);
    assert_eq!(reference.runs.len(), 4);
    assert_eq!(snapshot(&three.db), reference, "3 workers vs 1");
    assert_eq!(snapshot(&db), reference, "crashed and resumed vs uninterrupted");
    let (stored, distinct, _) = evaluation_stats(&db);
    assert_eq!((stored, distinct), (SMALL_EVALUATIONS, SMALL_EVALUATIONS));
}

#[test]
fn killed_worker_work_is_re_leased_exactly_once() {
    let dir = tempfile::tempdir().expect("tempdir");
    let coordinator = start_coordinator(&dir.path().join("w.db"), "127.0.0.1:0", &["--lease-timeout-ms", "1000"]);
    // A lone registered worker takes all of generation 0 in one lease the moment the campaign exists, and
    // needs a few hundred milliseconds to evaluate it: killed 100 ms in, it dies in the middle of it.
    let mut doomed = start_worker(&coordinator.url, 1, &[]);
    wait_for_workers(&coordinator.db, 1);
    submit(&coordinator.url, dir.path(), LONG_LEASE_CAMPAIGN);
    std::thread::sleep(Duration::from_millis(100));
    doomed.kill();
    let _rescuer = start_worker(&coordinator.url, 2, &[]);
    finish(&coordinator, Duration::from_secs(90));
    let (stored, distinct, max_attempt) = evaluation_stats(&coordinator.db);
    assert_eq!(
        (stored, distinct),
        (LONG_LEASE_EVALUATIONS, LONG_LEASE_EVALUATIONS),
        "exactly one per genome × scenario"
    );
    assert!(max_attempt >= 2, "the killed worker's lease was re-leased");
}

#[test]
fn runs_can_be_paused_resumed_and_cancelled() {
    let dir = tempfile::tempdir().expect("tempdir");
    let coordinator = start_coordinator(&dir.path().join("p.db"), "127.0.0.1:0", &[]);
    submit(&coordinator.url, dir.path(), SMALL_CAMPAIGN);
    let control = |verb: &str, run: &str| run_cli(&[verb, run, "--coordinator", &coordinator.url]);
    assert!(control("pause", "1").status.success());
    assert!(control("cancel", "2").status.success());
    let _worker = start_worker(&coordinator.url, 2, &[]);
    wait_until(Duration::from_secs(60), "the other runs to finish", || {
        runs(&coordinator.db).iter().filter(|r| r.status.name() == "finished").count() == 2
    });
    let status: Vec<(String, u32)> =
        runs(&coordinator.db).iter().map(|r| (r.status.name().to_owned(), r.generations_done)).collect();
    assert_eq!(status[0], ("paused".to_owned(), 0), "a paused run gets no work");
    assert_eq!(status[1], ("cancelled".to_owned(), 0));
    let again = control("cancel", "2");
    assert_eq!(again.status.code(), Some(3));
    assert!(String::from_utf8_lossy(&again.stderr).contains("run 2 is cancelled and can no longer change"));
    let unknown = control("pause", "99");
    assert_eq!(unknown.status.code(), Some(3));
    assert!(String::from_utf8_lossy(&unknown.stderr).contains("no run with id 99"));
    assert!(control("resume", "1").status.success());
    wait_until(Duration::from_secs(60), "the resumed run to finish", || {
        runs(&coordinator.db)[0].status.name() == "finished"
    });
}

/// The rally preset's dynamic vehicle, with its delays, evolves through a coordinator and a worker, and
/// its distributed results are the embedded ones.
#[test]
fn a_rally_campaign_evolves_distributed_as_embedded() {
    let dir = tempfile::tempdir().expect("tempdir");
    let campaign =
        "seeds = [1]\npresets = [\"rally\"]\nscenarios_per_genome = 2\n[ga]\npopulation = 6\ngenerations = 3\n";
    let coordinator = start_coordinator(&dir.path().join("c.db"), "127.0.0.1:0", &[]);
    let _worker = start_worker(&coordinator.url, 2, &[]);
    submit(&coordinator.url, dir.path(), campaign);
    finish(&coordinator, Duration::from_secs(120));
    let file = dir.path().join("rally.toml");
    std::fs::write(&file, campaign).expect("write");
    let embedded = dir.path().join("embedded.db");
    let out =
        run_cli(&["evolve", "--db", embedded.to_str().expect("utf-8"), "--config", file.to_str().expect("utf-8")]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let (distributed, embedded) = (snapshot(&coordinator.db), snapshot(&embedded));
    assert_eq!(distributed.genomes, embedded.genomes, "the same genomes, lineage and fitness");
    assert_eq!(distributed.history, embedded.history);
    let best = distributed.best[0][0].mean_metrics.expect("evaluated");
    assert!(best.distance_m > 100.0, "the dynamic car drove: {best:?}");
}
