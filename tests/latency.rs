//! No fixed waits between a campaign's submission and its summary: an embedded campaign of cheap
//! evaluations ends as soon as its work does. Each bound is several times what the work takes in a debug
//! build on a loaded 2-core machine, and below what each removed wait cost on its own:
//!
//! * a stopping worker waited up to a second for the answer to the lease it had asked for ahead, which
//!   the coordinator held for its two-second long poll when no work was left (now the worker ends its
//!   session, and the coordinator answers the poll at once);
//! * a watch stream sent the update saying the campaign had ended up to 250 ms late (its rate limit);
//! * the next lease was asked for only after the evaluation's *expected* length, estimated from the
//!   worker's estimate of the cost per task, even when the evaluation had long ended; the estimate starts
//!   at 10 ms and falls to the real cost over several leases, each of which waited about 0.1 s.

mod common;

use std::time::{Duration, Instant};

use common::*;

/// Runs `evolve` of the campaign file `config` on a fresh database; returns its wall time.
fn evolve_time(config: &str) -> Duration {
    let dir = tempfile::tempdir().expect("tempdir");
    let db = dir.path().join("small.db");
    let file = dir.path().join("campaign.toml");
    std::fs::write(&file, config).expect("write the campaign");
    let mut all = vec!["evolve", "--db", db.to_str().expect("utf-8 path"), "--threads", "2"];
    all.extend_from_slice(&["--config", file.to_str().expect("utf-8 path")]);
    let started = Instant::now();
    let out = run_cli(&all);
    let took = started.elapsed();
    assert!(out.status.success(), "evolve failed: {}", String::from_utf8_lossy(&out.stderr));
    took
}

#[test]
fn a_ten_evaluation_campaign_takes_far_less_than_a_second() {
    // 1.3 s with the waits in a release build; 0.09 s in a debug build without them.
    let config =
        "seeds = [1]\npresets = [\"tiny\"]\nscenarios_per_genome = 1\n[ga]\npopulation = 10\ngenerations = 1\n";
    let took = evolve_time(config);
    assert!(took < Duration::from_millis(800), "the campaign took {took:?}");
}

#[test]
fn cheap_evaluations_do_not_wait_for_their_expected_length() {
    // 4 runs × 250 genomes × 3 generations of 0.05-s scenarios, mutated on every gene so that each
    // evaluation is leased (the shape of benches/overhead.toml): about a second of waiting for the next
    // lease while the worker's estimate fell from 10 ms per task to the real cost, on top of the second at
    // the end (2.1 s in all in a release build with the waits; 0.4 s in a debug build without).
    let config = "seeds = [1, 2, 3, 4]\npresets = [\"tiny\"]\nscenarios_per_genome = 1\n[ga]\npopulation = 250\n\
                  generations = 3\nmutation_rate = 1.0\n";
    let took = evolve_time(config);
    assert!(took < Duration::from_millis(1000), "the campaign took {took:?}");
}
