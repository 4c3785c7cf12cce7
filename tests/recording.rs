//! `simulate --mcap`: a recording is the same bytes every time, holds the trace's own numbers, and reads
//! with the reference Python MCAP reader (PyPI `mcap`, which `cargo xtask test` installs when missing) —
//! every channel with its schema, a message per control tick, log times that never go back, and the
//! metadata's metrics equal to `simulate --json`'s.

mod common;

use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;

use common::*;

fn s(path: &Path) -> &str {
    path.to_str().expect("utf-8 path")
}

/// The paper's scenario cut to its first 40 s: an outage from about 30 s in, in which the reference
/// adapter stands still (debug builds record the whole 240 s in about 18 s; this takes a few).
const HORIZON_S: f64 = 40.0;

/// Records the reference adapter (a genome file) on the paper's scenario cut to [`HORIZON_S`], with the
/// baseline, and returns the simulate --json output.
fn simulate(dir: &Path, name: &str) -> serde_json::Value {
    let scenario = dir.join("scenario.json");
    let cut = evoadapt_sim::Scenario { horizon_s: HORIZON_S, ..evoadapt_sim::Scenario::default() };
    std::fs::write(&scenario, serde_json::to_string(&cut).expect("json")).expect("scenario file");
    let genome = dir.join("genome.toml");
    std::fs::write(
        &genome,
        "w_v = 7.2\nw_omega = 3.8\no_v = 0.2\no_omega = 0.2\nl_b = 2.2\nl_min = 0.6\nl_max = 2.7\nw_l = -1.9\no_l = 0.0\n",
    )
    .expect("genome file");
    let mcap = dir.join(format!("{name}.mcap"));
    let trace = dir.join(format!("{name}.csv"));
    let out = run_cli(&[
        "simulate",
        "--genome",
        s(&genome),
        "--scenario",
        s(&scenario),
        "--mcap",
        s(&mcap),
        "--with-baseline",
        "--trace",
        s(&trace),
        "--json",
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("json")
}

#[test]
fn a_recording_is_deterministic_holds_the_trace_and_reads_in_the_reference_reader() {
    let dir = tempfile::tempdir().expect("tempdir");
    let simulated = simulate(dir.path(), "first");
    simulate(dir.path(), "second");
    let bytes = std::fs::read(dir.path().join("first.mcap")).expect("recording");
    assert_eq!(bytes, std::fs::read(dir.path().join("second.mcap")).expect("again"), "the same bytes");

    // The numbers are the CSV trace's, exactly (both print shortest round-trip decimals).
    let csv = std::fs::read_to_string(dir.path().join("first.csv")).expect("trace");
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().expect("header").split(',').collect();
    let rows: Vec<BTreeMap<&str, &str>> = lines.map(|l| header.iter().copied().zip(l.split(',')).collect()).collect();
    let number = |row: &BTreeMap<&str, &str>, column: &str| -> f64 { row[column].parse().expect("a number") };
    let mut commands = Vec::new();
    let mut true_poses = Vec::new();
    let mut lookaheads = Vec::new();
    for message in mcap::MessageStream::new(&bytes).expect("readable") {
        let message = message.expect("message");
        let value: serde_json::Value = serde_json::from_slice(&message.data).expect("json");
        match message.channel.topic.as_str() {
            "/commands" => commands.push(value),
            "/pose/true" => true_poses.push(value),
            "/lookahead" => lookaheads.push(value),
            _ => {}
        }
    }
    assert_eq!((commands.len(), true_poses.len()), (rows.len(), rows.len()), "a message per control tick");
    for ((row, command), (pose, lookahead)) in rows.iter().zip(&commands).zip(true_poses.iter().zip(&lookaheads)) {
        for column in ["t", "v_command", "v_adapted", "omega_adapted", "lookahead_m", "uncertainty", "cross_track_m"] {
            assert_eq!(command[column].as_f64(), Some(number(row, column)), "{column} at t = {}", row["t"]);
        }
        assert_eq!(command["reported_var_x"].as_f64(), Some(number(row, "reported_var_x")));
        assert_eq!(command["condition"].as_str(), Some(row["condition"]));
        assert_eq!(pose["pose"]["position"]["x"].as_f64(), Some(number(row, "true_x")));
        assert_eq!(pose["pose"]["position"]["y"].as_f64(), Some(number(row, "true_y")));
        let point = &lookahead["entities"][0]["spheres"][0]["pose"]["position"];
        assert_eq!(point["x"].as_f64(), Some(number(row, "lookahead_x")));
    }

    // The reference reader.
    let read = Command::new("python3")
        .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/recording/read.py"))
        .arg(dir.path().join("first.mcap"))
        .output()
        .expect("python3 runs (cargo xtask test installs it and PyPI's mcap when missing)");
    assert!(
        read.status.success(),
        "the Python reader (PyPI's mcap; `cargo xtask test` installs it): {}",
        String::from_utf8_lossy(&read.stderr)
    );
    let read: serde_json::Value = serde_json::from_slice(&read.stdout).expect("json");
    assert_eq!(read["monotonic"], true, "log times never go back");
    let topics = read["topics"].as_object().expect("topics");
    for (topic, entry) in topics {
        assert!(entry["schema"].is_string(), "{topic} has its schema");
        assert_eq!(
            (entry["schema_encoding"].as_str(), entry["message_encoding"].as_str()),
            (Some("jsonschema"), Some("json"))
        );
    }
    let ticks = rows.len() as u64;
    for topic in ["/pose/true", "/pose/estimate", "/tf", "/covariance", "/lookahead", "/commands"] {
        assert_eq!(topics[topic]["count"].as_u64(), Some(ticks), "{topic}");
        assert!(topics[&format!("/baseline{topic}")]["count"].as_u64() > Some(0), "/baseline{topic}");
    }
    assert_eq!(topics["/path"]["count"], 1);
    assert_eq!(topics["/pose/true"]["schema"], "foxglove.PoseInFrame");
    assert_eq!(topics["/covariance"]["schema"], "foxglove.SceneUpdate");
    assert_eq!(topics["/events"]["schema"], "foxglove.Log");
    let metadata = &read["metadata"]["evoadapt"];
    let metrics: serde_json::Value =
        serde_json::from_str(metadata["metrics"].as_str().expect("metrics")).expect("metrics json");
    assert_eq!(metrics, simulated["metrics"], "the metadata's metrics are simulate --json's");
    assert_eq!(metadata["scenario_hash"], simulated["scenario_hash"]);
    assert_eq!(metadata["sim_version"], simulated["sim_version"]);
    assert!(read["metadata"]["evoadapt.baseline"]["metrics"].is_string(), "the baseline's too");
    // The events: the outage and the adapter's stop in it, at the CSV's times (nanoseconds).
    let events: Vec<(u64, &str)> = read["events"]
        .as_array()
        .expect("events")
        .iter()
        .map(|e| (e[0].as_u64().expect("log time"), e[1].as_str().expect("message")))
        .collect();
    let at = |row: &BTreeMap<&str, &str>| (number(row, "t") * 1e9).round() as u64;
    let outage = rows.iter().find(|r| r["condition"] == "outage").expect("the cut scenario has an outage");
    let still = rows
        .iter()
        .find(|r| r["condition"] == "outage" && number(r, "speed") < evoadapt_sim::STOPPED_BELOW_M_S)
        .expect("the reference adapter stands still in the outage");
    let entered = events.iter().position(|e| *e == (at(outage), "localization: nominal → outage"));
    let stood = events.iter().position(|e| *e == (at(still), "adapted stands still (outage)"));
    assert!(entered.is_some() && stood.is_some() && entered < stood, "the outage, then the stop, in {events:?}");
    assert!(events.last().is_some_and(|e| e.1.contains("adapted stops at 40.00 s, the horizon elapsed")), "{events:?}");
}

/// `docs/foxglove-layout.json` names only topics a recording with the baseline has, and plots only fields
/// its messages carry: the layout the README hands out shows something in every panel.
#[test]
fn the_foxglove_layout_shows_what_a_recording_holds() {
    let dir = tempfile::tempdir().expect("tempdir");
    simulate(dir.path(), "layout");
    let bytes = std::fs::read(dir.path().join("layout.mcap")).expect("recording");
    let mut first: BTreeMap<String, serde_json::Value> = BTreeMap::new();
    for message in mcap::MessageStream::new(&bytes).expect("readable") {
        let message = message.expect("message");
        first
            .entry(message.channel.topic.clone())
            .or_insert_with(|| serde_json::from_slice(&message.data).expect("json"));
    }
    let layout: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/docs/foxglove-layout.json")).expect("layout"),
    )
    .expect("the layout is JSON");
    let panels = layout["configById"].as_object().expect("panels");
    let mut named = 0;
    for (panel, config) in panels {
        for topic in config["topics"].as_object().into_iter().flat_map(|t| t.keys()) {
            assert!(first.contains_key(topic), "{panel} shows {topic}, which a recording does not have");
            named += 1;
        }
        for path in config["paths"].as_array().into_iter().flatten() {
            let path = path["value"].as_str().expect("a plot path");
            let (topic, field) = path.split_once('.').expect("topic.field");
            assert!(
                first.get(topic).is_some_and(|m| m[field].is_number()),
                "{panel} plots {path}, which is not a number"
            );
            named += 1;
        }
        if let Some(topic) = config["topicToRender"].as_str() {
            assert!(first.contains_key(topic), "{panel} lists {topic}");
            named += 1;
        }
    }
    assert!(named >= 10, "the layout names the recording's topics ({named})");
    // Every panel is placed in the layout tree.
    let tree = layout["layout"].to_string();
    assert!(panels.keys().all(|panel| tree.contains(&format!("\"{panel}\""))), "{tree}");
}

/// `plot recording` draws a recording from its own messages, and refuses what is not one.
#[test]
fn a_recording_plots_and_bad_input_is_refused() {
    let dir = tempfile::tempdir().expect("tempdir");
    simulate(dir.path(), "plotted");
    let mcap = dir.path().join("plotted.mcap");
    let svg = dir.path().join("plotted.svg");
    let out = run_cli(&["plot", "recording", s(&mcap), "--at", "35", "--window", "10", "--out", s(&svg)]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let drawn = std::fs::read_to_string(&svg).expect("svg");
    assert!(
        drawn.starts_with("<svg") && drawn.contains("look-ahead point") && drawn.contains("baseline: true position")
    );
    let out = run_cli(&["plot", "recording", s(&mcap), "--at", "1e6", "--out", s(&svg)]);
    assert_eq!(out.status.code(), Some(3), "a moment outside the recording");
    assert!(String::from_utf8_lossy(&out.stderr).contains("the recording runs from"));
    let csv = dir.path().join("plotted.csv");
    let out = run_cli(&["plot", "recording", s(&csv), "--out", s(&svg)]);
    assert_eq!(out.status.code(), Some(3), "a CSV file is not a recording");
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("not an MCAP file"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn with_baseline_needs_a_recording() {
    let out = run_cli(&["simulate", "--baseline", "--with-baseline"]);
    assert_eq!(out.status.code(), Some(2), "clap: --with-baseline requires --mcap");
}
