//! The dashboard's HTTP side without a browser: `dashboard --db` (read-only), `dashboard --coordinator`
//! (run control over gRPC) and `coordinator --http`, their answers to bad requests, and that what they
//! serve is what the command line prints.

mod common;

use std::io::{Read, Write};
use std::net::TcpStream;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

use common::browser::http;
use common::{Proc, announcements, binary, run_cli, start_coordinator, start_worker, wait_until};
use serde_json::Value;

const TOKEN: &str = "dashboard-test-token-0123456789";

/// Starts `evoadapt dashboard ARGS --listen 127.0.0.1:0` and returns it with its address.
fn start_dashboard(args: &[&str]) -> (Proc, String) {
    let mut child = Command::new(binary())
        .arg("dashboard")
        .args(args)
        .args(["--listen", "127.0.0.1:0"])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn dashboard");
    let announced = announcements(&mut child, &["dashboard on http://"]);
    let addr = announced.recv_timeout(Duration::from_secs(30)).expect("the dashboard started listening");
    (Proc { child }, addr.trim_end_matches('/').to_owned())
}

fn cli_json(args: &[&str]) -> Value {
    let out = run_cli(args);
    assert!(out.status.success(), "evoadapt {args:?}: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("json")
}

fn get_json(addr: &str, path: &str, headers: &[(&str, &str)]) -> Value {
    let (code, body) = http(addr, "GET", path, headers, "");
    assert_eq!(code, 200, "GET {path}: {body}");
    serde_json::from_str(&body).expect("json")
}

/// An open `/events` stream (its connection), if the dashboard answered 200.
fn open_event_stream(addr: &str) -> Option<TcpStream> {
    open_stream(addr, "/events")
}

/// An open event stream at `path`, if the dashboard answered 200.
fn open_stream(addr: &str, path: &str) -> Option<TcpStream> {
    let mut stream = TcpStream::connect(addr).expect("connect");
    stream.set_read_timeout(Some(Duration::from_secs(10))).expect("timeout");
    write!(stream, "GET {path} HTTP/1.1\r\nHost: {addr}\r\nAccept: text/event-stream\r\n\r\n").expect("send");
    let mut head = Vec::new();
    let mut byte = [0u8; 1];
    while !head.ends_with(b"\r\n\r\n") {
        stream.read_exact(&mut byte).expect("the answer's head");
        head.push(byte[0]);
    }
    String::from_utf8_lossy(&head).starts_with("HTTP/1.1 200").then_some(stream)
}

/// The data of the first event of the stream at `path`.
fn first_event(addr: &str, path: &str) -> Value {
    let mut stream = open_stream(addr, path).expect("a stream");
    let mut body = String::new();
    let mut byte = [0u8; 1];
    loop {
        stream.read_exact(&mut byte).expect("an event");
        body.push(byte[0] as char);
        if let Some(data) = body.lines().find_map(|l| l.strip_prefix("data: ")).filter(|_| body.ends_with("\n\n")) {
            return serde_json::from_str(data).expect("json");
        }
    }
}

fn evolve_small(db: &Path) {
    let out = run_cli(&[
        "evolve",
        "--db",
        db.to_str().expect("utf-8"),
        "--preset",
        "tiny",
        "--seeds",
        "1,2",
        "--population",
        "6",
        "--generations",
        "3",
        "--threads",
        "1",
    ]);
    assert!(out.status.success(), "evolve: {}", String::from_utf8_lossy(&out.stderr));
}

#[test]
fn a_database_file_is_served_read_only_and_bad_requests_get_clear_answers() {
    let dir = tempfile::tempdir().expect("tempdir");
    let db = dir.path().join("d.db");
    evolve_small(&db);
    let db_arg = db.to_str().expect("utf-8");
    let (_dashboard, addr) = start_dashboard(&["--db", db_arg]);

    // A page elsewhere that rebinds its own name to this address reaches the dashboard with that name.
    let (code, body) =
        http(&addr, "GET", "/api/campaigns", &[("Host", "evil.example"), ("Origin", "http://evil.example")], "");
    assert_eq!(code, 421, "DNS rebinding is refused: {body}");

    // Event streams are bounded per client (and in all): the 17th of one address is refused, and a closed
    // one gives its place back.
    let mut streams: Vec<TcpStream> = (0..16).map(|_| open_event_stream(&addr).expect("a stream")).collect();
    let (code, body) = http(&addr, "GET", "/events", &[], "");
    assert_eq!(code, 429, "{body}");
    assert!(body.contains("this client holds 16 event streams"), "{body}");
    streams.pop();
    wait_until(Duration::from_secs(10), "a closed stream's place", || open_event_stream(&addr).is_some());
    drop(streams);

    // The same runs as `evoadapt runs`, the same history as `evoadapt history`.
    let campaigns = get_json(&addr, "/api/campaigns", &[]);
    let runs = cli_json(&["runs", "--db", db_arg, "--json"]);
    let served = campaigns[0]["runs"].as_array().expect("runs");
    assert_eq!(served.len(), runs.as_array().expect("runs").len());
    for (served, listed) in served.iter().zip(runs.as_array().expect("runs")) {
        assert_eq!(served["run_id"], listed["run_id"]);
        assert_eq!(served["best_fitness"], listed["best_fitness"], "the same bits of the best fitness");
        assert_eq!(served["validated_genome_id"], listed["validated_genome_id"]);
    }
    assert_eq!(campaigns[0]["evaluations_done"], campaigns[0]["evaluations_total"]);
    let k = u64::from(evoadapt_coordinator::campaign::DEFAULT_SCENARIOS_PER_GENOME);
    assert_eq!(campaigns[0]["evaluations_done"], 2 * 6 * 3 * k, "runs × population × generations × K");
    let history = get_json(&addr, "/api/runs/1/history", &[]);
    assert_eq!(history["history"], cli_json(&["history", "1", "--db", db_arg, "--json"]));
    // A run's event stream sends only the generations its page does not show.
    let increment = first_event(&addr, "/runs/1/events?from=1");
    assert_eq!(increment["history_from"], 1);
    assert_eq!(increment["history"].as_array().expect("rows")[..], history["history"].as_array().expect("rows")[1..]);
    let none_new = first_event(&addr, "/runs/1/events?from=3");
    assert_eq!(
        (none_new["history"].as_array().map(Vec::len), &none_new["run"]["run_id"]),
        (Some(0), &history["run"]["run_id"])
    );
    let population = get_json(&addr, "/api/runs/1/population?generation=2", &[]);
    assert_eq!(population.as_array().expect("genomes").len(), 6, "the whole last generation");
    let best = cli_json(&["best", "1", "--db", db_arg, "--json"]);
    // Elitism carries the run's best into the last generation (as a copy, under a new id).
    assert_eq!(population[0]["fitness"], best[0]["fitness"], "its fittest first, as fit as `best` says");
    let genome = best[0]["genome_id"].as_u64().expect("id");
    // The lineage of a last-generation genome with the most parents, two generations back.
    let child = population
        .as_array()
        .expect("genomes")
        .iter()
        .max_by_key(|g| g["parent_ids"].as_array().map_or(0, Vec::len))
        .expect("a genome")["genome_id"]
        .as_u64()
        .expect("id");
    let lineage = get_json(&addr, &format!("/api/genomes/{child}/lineage?depth=2"), &[]);
    assert!(lineage.as_array().expect("lineage").len() > 1, "it has ancestors: {lineage}");
    assert_eq!(lineage, cli_json(&["lineage", &child.to_string(), "--depth", "2", "--db", db_arg, "--json"]));
    for path in [
        format!("/genomes/{genome}"),
        format!("/genomes/{genome}/trajectory.svg?scenario=preset-gnss"),
        format!("/genomes/{genome}/ros2.yaml"),
        "/runs/1/genes.svg".to_owned(),
        "/workers?count=true".to_owned(),
    ] {
        let (code, body) = http(&addr, "GET", &path, &[], "");
        assert_eq!(code, 200, "GET {path}: {body}");
    }
    // The page's evaluation as an MCAP recording (its contents are checked in tests/recording.rs).
    let (code, body) = http(&addr, "GET", &format!("/genomes/{genome}/recording.mcap?scenario=preset-tiny"), &[], "");
    assert_eq!(code, 200);
    assert!(body.starts_with('\u{FFFD}') && body[3..].starts_with("MCAP0\r\n"), "MCAP's magic first");

    // Read-only: run control is refused with the reason, and changes nothing.
    let origin = format!("http://{addr}");
    let (code, body) = http(&addr, "POST", "/runs/1/cancel", &[("Origin", &origin)], "");
    assert_eq!(code, 400, "{body}");
    assert!(body.contains("read-only"), "{body}");
    // Bad input: unknown records are 404, malformed ones 400, each with a message.
    for (path, code, needle) in [
        ("/runs/99", 404, "no run"),
        ("/genomes/12345", 404, "no genome"),
        ("/runs/0", 400, "run id"),
        (&format!("/genomes/{genome}?scenario=training-7"), 400, "training scenarios"),
        (&format!("/genomes/{genome}?scenario=preset-moon"), 400, "no scenario"),
        ("/compare?runs=1,x", 400, "not an id"),
    ] {
        let (got, body) = http(&addr, "GET", path, &[], "");
        assert_eq!(got, code, "GET {path}: {body}");
        assert!(body.contains(needle), "GET {path} should say {needle:?}: {body}");
    }
    let (code, _) = http(&addr, "POST", "/runs/1/explode", &[("Origin", &origin)], "");
    assert_eq!(code, 400);
}

#[test]
fn a_live_coordinator_is_controlled_through_its_dashboards_and_only_with_the_token() {
    let dir = tempfile::tempdir().expect("tempdir");
    let db = dir.path().join("live.db");
    let coordinator = start_coordinator(&db, "127.0.0.1:0", &["--token", TOKEN, "--http", "127.0.0.1:0"]);
    let local = coordinator.dashboard.clone().expect("dashboard").trim_start_matches("http://").to_owned();
    let campaign = dir.path().join("c.toml");
    std::fs::write(&campaign, "seeds = [1]\npresets = [\"tiny\"]\n[ga]\npopulation = 6\ngenerations = 400\n")
        .expect("write");
    let out = run_cli(&[
        "submit",
        "--coordinator",
        &coordinator.url,
        "--config",
        campaign.to_str().expect("utf-8"),
        "--token",
        TOKEN,
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let _worker = start_worker(&coordinator.url, 1, &["--token", TOKEN, "--name", "<b>bold</b>"]);
    let (_remote, remote) = start_dashboard(&["--coordinator", &coordinator.url, "--token", TOKEN]);
    let bearer = format!("Bearer {TOKEN}");
    let status =
        |addr: &str| get_json(addr, "/api/campaigns", &[("Authorization", &bearer)])[0]["runs"][0]["status"].clone();

    for addr in [&local, &remote] {
        let origin = format!("http://{addr}");
        assert_eq!(http(addr, "GET", "/api/campaigns", &[], "").0, 401, "no token, no data");
        assert_eq!(http(addr, "GET", "/api/campaigns", &[("Authorization", "Bearer wrong")], "").0, 401);
        let (code, _) =
            http(addr, "POST", "/runs/1/pause", &[("Authorization", &bearer), ("Origin", "http://evil.example")], "");
        assert_eq!(code, 403, "a cross-site POST is refused even with the token");
        assert_eq!(status(addr), "running");
        let (code, body) = http(addr, "POST", "/runs/1/pause", &[("Authorization", &bearer), ("Origin", &origin)], "");
        assert_eq!(code, 303, "{body}");
        assert_eq!(status(addr), "paused");
        let (code, _) = http(addr, "POST", "/runs/1/resume", &[("Authorization", &bearer), ("Origin", &origin)], "");
        assert_eq!(code, 303);
        assert_eq!(status(addr), "running");
        // The worker, with its live figures, its name as text.
        common::wait_until(Duration::from_secs(30), "the worker to deliver", || {
            get_json(addr, "/api/workers", &[("Authorization", &bearer)])[0]["accepted"].as_u64().unwrap_or(0) > 0
        });
        let (code, page) = http(addr, "GET", "/workers", &[("Authorization", &bearer)], "");
        assert_eq!(code, 200);
        assert!(page.contains("&lt;b&gt;bold&lt;/b&gt;") && !page.contains("<b>bold</b>"), "names are escaped: {page}");
    }
    let (code, _) = http(
        &local,
        "POST",
        "/runs/1/cancel",
        &[("Authorization", &bearer), ("Origin", &format!("http://{local}"))],
        "",
    );
    assert_eq!(code, 303);
    assert_eq!(
        cli_json(&["runs", "--coordinator", &coordinator.url, "--token", TOKEN, "--json"])[0]["status"],
        "cancelled"
    );
}
