//! One evaluation as an MCAP recording for Foxglove (and anything else that reads MCAP, such as ROS 2's
//! rosbag2 tools): the path, the true and estimated poses, the reported covariance as an ellipse, the
//! look-ahead point, the commands, the localization's condition and the stop, on one timeline whose log
//! time is simulated time (nanoseconds from the start).
//!
//! Messages are JSON with JSON Schemas (`jsonschema`), Foxglove's well-known schemas for what it draws
//! (`foxglove.SceneUpdate`, `foxglove.PoseInFrame`, `foxglove.FrameTransform`, `foxglove.Log`) and one of
//! ours for the plotted numbers (`evoadapt.Commands`). JSON rather than protobuf: a recording then needs
//! no descriptor set to be read by any language's MCAP reader, every number in it is the trace's own
//! (serde_json writes the shortest representation that reads back to the same f64), and its size — a
//! few megabytes for a 240-s evaluation once compressed — does not matter for one evaluation. Chunks are
//! compressed with zstd on one thread, so the bytes depend on nothing but the evaluation (and the zstd
//! version the build links): the same genome and scenario give the same file.

use std::collections::BTreeMap;
use std::io::Cursor;

use anyhow::{Context, Result};
use evoadapt_sim::{Condition, Genome, Metrics, PreparedScenario, SIM_VERSION, StopReason, TraceRow};
use serde_json::{Value, json};

/// The frame every position is in.
const FRAME: &str = "map";
/// The vehicle's frame, which `/tf` places in [`FRAME`].
const VEHICLE_FRAME: &str = "base_link";
/// Where the baseline's topics go: the same names under this prefix.
const BASELINE_PREFIX: &str = "/baseline";
/// The reference path, once.
const PATH: &str = "/path";

/// The per-tick topics of one evaluation (under its prefix).
const POSE_TRUE: &str = "/pose/true";
const POSE_ESTIMATE: &str = "/pose/estimate";
const TF: &str = "/tf";
const COVARIANCE: &str = "/covariance";
const LOOKAHEAD: &str = "/lookahead";
const COMMANDS: &str = "/commands";
const EVENTS: &str = "/events";

/// The metadata record of the evaluation whose topics are under `prefix`: `evoadapt` for the recorded
/// one, `evoadapt.baseline` for the baseline.
fn metadata_name(prefix: &str) -> String {
    match prefix.strip_prefix('/') {
        Some(name) => format!("evoadapt.{name}"),
        None => "evoadapt".to_owned(),
    }
}

/// One evaluation to record: what to call it, the genome, its trace and metrics.
pub(crate) struct Evaluation<'a> {
    pub(crate) label: &'a str,
    pub(crate) genome: Genome,
    pub(crate) trace: &'a [TraceRow],
    pub(crate) metrics: &'a Metrics,
}

impl<'a> Evaluation<'a> {
    /// The non-adapted baseline's evaluation.
    pub(crate) fn baseline(trace: &'a [TraceRow], metrics: &'a Metrics) -> Evaluation<'a> {
        Evaluation { label: "baseline", genome: Genome::baseline(), trace, metrics }
    }
}

/// The recording of `adapted` on `scenario`, with `baseline` on the same scenario under `/baseline/…`.
pub(crate) fn record(
    scenario: &PreparedScenario,
    adapted: &Evaluation,
    baseline: Option<&Evaluation>,
) -> Result<Vec<u8>> {
    // zstd on one thread: its output depends on the level and the library alone, not on how many
    // threads a machine gives it.
    let options = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .compression_threads(0)
        .profile("")
        .library(format!("evoadapt {} ({SIM_VERSION})", env!("CARGO_PKG_VERSION")));
    let mut writer = options.create(Cursor::new(Vec::new())).context("cannot start the recording")?;
    let mut schemas = BTreeMap::new();
    for (name, schema) in schemas_by_name() {
        let id = writer.add_schema(name, "jsonschema", serde_json::to_string(&schema)?.as_bytes())?;
        schemas.insert(name, id);
    }
    let mut channel = |topic: &str, schema: &str| -> Result<u16> {
        Ok(writer.add_channel(schemas[schema], topic, "json", &BTreeMap::new())?)
    };
    let path_channel = channel(PATH, "foxglove.SceneUpdate")?;
    let adapted_channels = Channels::add("", &mut channel)?;
    let baseline_channels = baseline.map(|_| Channels::add(BASELINE_PREFIX, &mut channel)).transpose()?;

    let mut sequence = 0u32;
    let mut write = |channel_id: u16, t: f64, message: &Value| -> Result<()> {
        let time = nanoseconds(t);
        sequence += 1;
        let header = mcap::records::MessageHeader { channel_id, sequence, log_time: time, publish_time: time };
        writer.write_to_known_channel(&header, serde_json::to_string(message)?.as_bytes())?;
        Ok(())
    };
    let points: Vec<Value> =
        scenario.path().points().iter().map(|p| json!({ "x": p[0], "y": p[1], "z": 0.0 })).collect();
    let path_line = json!({
        "type": 0, "pose": pose(0.0, 0.0, 0.0), "thickness": 0.05, "scale_invariant": false, "points": points,
        "color": color(0.4, 0.4, 0.4, 1.0), "colors": [], "indices": [],
    });
    write(path_channel, 0.0, &scene(0.0, "path", json!({ "lines": [path_line] })))?;
    let rows = adapted.trace.len().max(baseline.map_or(0, |b| b.trace.len()));
    for i in 0..rows {
        adapted_channels.tick(adapted, i, &mut write)?;
        if let (Some(baseline), Some(channels)) = (baseline, &baseline_channels) {
            channels.tick(baseline, i, &mut write)?;
        }
    }
    let mut metadata = |name: &str, evaluation: &Evaluation| -> Result<()> {
        let fields = BTreeMap::from([
            ("label".to_owned(), evaluation.label.to_owned()),
            ("genome".to_owned(), serde_json::to_string(&evaluation.genome)?),
            ("metrics".to_owned(), serde_json::to_string(evaluation.metrics)?),
            ("scenario".to_owned(), scenario.scenario().canonical_json()),
            ("scenario_hash".to_owned(), scenario.scenario().content_hash()),
            ("sim_version".to_owned(), SIM_VERSION.to_owned()),
        ]);
        writer.write_metadata(&mcap::records::Metadata { name: name.to_owned(), metadata: fields })?;
        Ok(())
    };
    metadata(&metadata_name(""), adapted)?;
    if let Some(baseline) = baseline {
        metadata(&metadata_name(BASELINE_PREFIX), baseline)?;
    }
    writer.finish()?;
    Ok(writer.into_inner().into_inner())
}

/// The channels of one evaluation, under a prefix.
struct Channels {
    true_pose: u16,
    estimate: u16,
    tf: u16,
    covariance: u16,
    lookahead: u16,
    commands: u16,
    events: u16,
    /// The vehicle's frame in `/tf` (`base_link`, or `baseline/base_link`).
    vehicle_frame: String,
}

impl Channels {
    fn add(prefix: &str, channel: &mut impl FnMut(&str, &str) -> Result<u16>) -> Result<Channels> {
        let mut on = |topic: &str, schema: &str| channel(&format!("{prefix}{topic}"), schema);
        Ok(Channels {
            true_pose: on(POSE_TRUE, "foxglove.PoseInFrame")?,
            estimate: on(POSE_ESTIMATE, "foxglove.PoseInFrame")?,
            tf: on(TF, "foxglove.FrameTransform")?,
            covariance: on(COVARIANCE, "foxglove.SceneUpdate")?,
            lookahead: on(LOOKAHEAD, "foxglove.SceneUpdate")?,
            commands: on(COMMANDS, "evoadapt.Commands")?,
            events: on(EVENTS, "foxglove.Log")?,
            vehicle_frame: if prefix.is_empty() {
                VEHICLE_FRAME.to_owned()
            } else {
                format!("{}/{VEHICLE_FRAME}", prefix.trim_start_matches('/'))
            },
        })
    }

    /// Control tick `i` of `evaluation` (nothing once it has stopped), and its events.
    fn tick(
        &self,
        evaluation: &Evaluation,
        i: usize,
        write: &mut impl FnMut(u16, f64, &Value) -> Result<()>,
    ) -> Result<()> {
        let Some(r) = evaluation.trace.get(i) else { return Ok(()) };
        let t = r.t;
        let [x, y, theta] = r.true_pose;
        let [ex, ey, etheta] = r.estimated_pose;
        write(self.true_pose, t, &json!({ "timestamp": stamp(t), "frame_id": FRAME, "pose": pose(x, y, theta) }))?;
        write(self.estimate, t, &json!({ "timestamp": stamp(t), "frame_id": FRAME, "pose": pose(ex, ey, etheta) }))?;
        write(
            self.tf,
            t,
            &json!({
                "timestamp": stamp(t), "parent_frame_id": FRAME, "child_frame_id": self.vehicle_frame,
                "translation": { "x": x, "y": y, "z": 0.0 }, "rotation": quaternion(theta),
            }),
        )?;
        // One standard deviation of the reported position: an ellipse with axes 2σ_x and 2σ_y (the
        // reported Σ is diagonal in the map frame), drawn as a flat sphere at the estimate.
        let [var_x, var_y, _] = r.reported_variance;
        let ellipse = json!({
            "pose": pose(ex, ey, 0.0),
            "size": { "x": 2.0 * var_x.sqrt(), "y": 2.0 * var_y.sqrt(), "z": 0.01 },
            "color": color(0.12, 0.47, 0.71, 0.35),
        });
        write(self.covariance, t, &scene(t, "covariance", json!({ "spheres": [ellipse] })))?;
        let [lx, ly] = r.lookahead_point;
        let point = json!({ "pose": pose(lx, ly, 0.0), "size": { "x": 0.15, "y": 0.15, "z": 0.15 }, "color": color(0.84, 0.15, 0.16, 1.0) });
        write(self.lookahead, t, &scene(t, "lookahead", json!({ "spheres": [point] })))?;
        write(self.commands, t, &commands(r))?;
        let previous = i.checked_sub(1).and_then(|p| evaluation.trace.get(p));
        match previous {
            None => {
                write(self.events, t, &log(t, 2, format!("{} starts in {}", evaluation.label, r.condition.name())))?
            }
            Some(p) if p.condition != r.condition => write(
                self.events,
                t,
                &log(t, 2, format!("localization: {} → {}", p.condition.name(), r.condition.name())),
            )?,
            Some(_) => {}
        }
        if previous.is_some_and(|p| p.stands_still() != r.stands_still()) {
            let what = if r.stands_still() { "stands still" } else { "drives off" };
            write(self.events, t, &log(t, 2, format!("{} {what} ({})", evaluation.label, r.condition.name())))?;
        }
        if i + 1 == evaluation.trace.len() {
            let m = evaluation.metrics;
            let (level, why) = match m.stop {
                StopReason::Aborted => (4, "aborted: the cross-track error passed the abort threshold"),
                StopReason::PathEnd => (2, "reached the end of the path"),
                StopReason::Horizon => (2, "the horizon elapsed"),
            };
            let text = format!(
                "{} stops at {:.2} s, {why}: distance {:.2} m, mean cross-track {:.3} m, fitness {:.3}",
                evaluation.label, m.sim_time_s, m.distance_m, m.mean_cross_track_m, m.fitness
            );
            write(self.events, t, &log(t, level, text))?;
        }
        Ok(())
    }
}

/// The numbers a Foxglove plot panel draws, one message per control tick: the trace row's fields.
fn commands(r: &TraceRow) -> Value {
    let mut message: serde_json::Map<String, Value> =
        COMMAND_NUMBERS.iter().map(|(name, of)| ((*name).to_owned(), json!(of(r)))).collect();
    message.insert("timestamp".into(), stamp(r.t));
    message.insert("condition".into(), json!(r.condition.name()));
    message.insert("condition_code".into(), json!(condition_code(r.condition)));
    Value::Object(message)
}

/// A numeric field of `/commands`: its name (the trace CSV's column) and where it comes from.
type CommandNumber = (&'static str, fn(&TraceRow) -> f64);

/// The numeric fields of `/commands`.
const COMMAND_NUMBERS: [CommandNumber; 14] = [
    ("t", |r| r.t),
    ("v_command", |r| r.v_command),
    ("omega_command", |r| r.omega_command),
    ("v_adapted", |r| r.v_adapted),
    ("omega_adapted", |r| r.omega_adapted),
    ("steering_command_rad", |r| r.steering_command_rad),
    ("speed", |r| r.speed),
    ("lookahead_nominal_m", |r| r.lookahead_nominal_m),
    ("lookahead_m", |r| r.lookahead_m),
    ("uncertainty", |r| r.uncertainty),
    ("reported_var_x", |r| r.reported_variance[0]),
    ("reported_var_y", |r| r.reported_variance[1]),
    ("reported_var_theta", |r| r.reported_variance[2]),
    ("cross_track_m", |r| r.cross_track_m),
];

/// A condition as a number a plot can draw (0 the best localization, higher worse).
fn condition_code(condition: Condition) -> u32 {
    match condition {
        Condition::Nominal | Condition::RtkFix | Condition::Series => 0,
        Condition::RtkFloat => 1,
        Condition::SinglePoint => 2,
        Condition::Outage => 3,
    }
}

/// Simulated time as MCAP log time: nanoseconds, rounded.
fn nanoseconds(t: f64) -> u64 {
    (t * 1e9).round() as u64
}

fn stamp(t: f64) -> Value {
    let ns = nanoseconds(t);
    json!({ "sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000 })
}

fn quaternion(theta: f64) -> Value {
    json!({ "x": 0.0, "y": 0.0, "z": libm::sin(theta / 2.0), "w": libm::cos(theta / 2.0) })
}

fn pose(x: f64, y: f64, theta: f64) -> Value {
    json!({ "position": { "x": x, "y": y, "z": 0.0 }, "orientation": quaternion(theta) })
}

fn color(r: f64, g: f64, b: f64, a: f64) -> Value {
    json!({ "r": r, "g": g, "b": b, "a": a })
}

/// A scene update replacing entity `id` with the given primitives (the rest of its arrays empty).
fn scene(t: f64, id: &str, primitives: Value) -> Value {
    let mut entity = json!({
        "timestamp": stamp(t), "frame_id": FRAME, "id": id, "lifetime": { "sec": 0, "nsec": 0 },
        "frame_locked": false, "metadata": [], "arrows": [], "cubes": [], "spheres": [], "cylinders": [],
        "lines": [], "triangles": [], "texts": [], "models": [],
    });
    if let (Some(entity), Value::Object(primitives)) = (entity.as_object_mut(), primitives) {
        entity.extend(primitives);
    }
    json!({ "deletions": [], "entities": [entity] })
}

fn log(t: f64, level: u32, message: String) -> Value {
    json!({ "timestamp": stamp(t), "level": level, "message": message, "name": "evoadapt", "file": "", "line": 0 })
}

/// The JSON Schemas of the messages, by schema name: Foxglove's (the fields of its published schemas
/// that a recording uses, with their types) and `evoadapt.Commands`.
fn schemas_by_name() -> Vec<(&'static str, Value)> {
    let number = json!({ "type": "number" });
    let time =
        json!({ "type": "object", "properties": { "sec": { "type": "integer" }, "nsec": { "type": "integer" } } });
    let vector = json!({ "type": "object", "properties": { "x": number, "y": number, "z": number } });
    let quaternion = json!({ "type": "object", "properties": { "x": number, "y": number, "z": number, "w": number } });
    let pose = json!({ "type": "object", "properties": { "position": vector, "orientation": quaternion } });
    let color = json!({ "type": "object", "properties": { "r": number, "g": number, "b": number, "a": number } });
    let array = |items: &Value| json!({ "type": "array", "items": items });
    let sphere = json!({ "type": "object", "properties": { "pose": pose, "size": vector, "color": color } });
    let line = json!({
        "type": "object",
        "properties": {
            "type": { "type": "integer", "description": "0 LINE_STRIP, 1 LINE_LOOP, 2 LINE_LIST" },
            "pose": pose, "thickness": number, "scale_invariant": { "type": "boolean" }, "points": array(&vector),
            "color": color, "colors": array(&color), "indices": array(&json!({ "type": "integer" })),
        }
    });
    let anything = json!({ "type": "object" });
    let entity = json!({
        "type": "object",
        "properties": {
            "timestamp": time, "frame_id": { "type": "string" }, "id": { "type": "string" }, "lifetime": time,
            "frame_locked": { "type": "boolean" }, "metadata": array(&anything), "arrows": array(&anything),
            "cubes": array(&anything), "spheres": array(&sphere), "cylinders": array(&anything),
            "lines": array(&line), "triangles": array(&anything), "texts": array(&anything), "models": array(&anything),
        }
    });
    let commands: serde_json::Map<String, Value> = COMMAND_NUMBERS
    .iter()
    .map(|(name, _)| ((*name).to_owned(), number.clone()))
    .chain([
        ("timestamp".to_owned(), time.clone()),
        ("condition".to_owned(), json!({ "type": "string" })),
        ("condition_code".to_owned(), json!({ "type": "integer", "description": "0 nominal or RTK fixed, 1 RTK float, 2 single point, 3 outage" })),
    ])
    .collect();
    vec![
        (
            "foxglove.SceneUpdate",
            json!({
                "title": "foxglove.SceneUpdate", "type": "object",
                "properties": { "deletions": array(&anything), "entities": array(&entity) }
            }),
        ),
        (
            "foxglove.PoseInFrame",
            json!({
                "title": "foxglove.PoseInFrame", "type": "object",
                "properties": { "timestamp": time, "frame_id": { "type": "string" }, "pose": pose }
            }),
        ),
        (
            "foxglove.FrameTransform",
            json!({
                "title": "foxglove.FrameTransform", "type": "object",
                "properties": {
                    "timestamp": time, "parent_frame_id": { "type": "string" }, "child_frame_id": { "type": "string" },
                    "translation": vector, "rotation": quaternion,
                }
            }),
        ),
        (
            "foxglove.Log",
            json!({
                "title": "foxglove.Log", "type": "object",
                "properties": {
                    "timestamp": time,
                    "level": { "type": "integer", "description": "1 DEBUG, 2 INFO, 3 WARNING, 4 ERROR, 5 FATAL" },
                    "message": { "type": "string" }, "name": { "type": "string" }, "file": { "type": "string" },
                    "line": { "type": "integer" },
                }
            }),
        ),
        ("evoadapt.Commands", json!({ "title": "evoadapt.Commands", "type": "object", "properties": commands })),
    ]
}

/// What a recording shows of one evaluation, read back from its messages.
#[derive(Debug, Default)]
pub(crate) struct RecordedEvaluation {
    /// The metadata's label (`genome 42`, `baseline`, …).
    pub(crate) label: String,
    /// Control ticks in log-time order.
    pub(crate) ticks: Vec<RecordedTick>,
}

/// One control tick of a recording: what Foxglove's 3D panel draws at that time.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct RecordedTick {
    pub(crate) t: f64,
    pub(crate) true_position: [f64; 2],
    pub(crate) estimate: [f64; 2],
    /// The ellipse's semi-axes: one reported standard deviation in x and y, m.
    pub(crate) sigma: [f64; 2],
    pub(crate) lookahead: [f64; 2],
    pub(crate) condition: String,
}

impl RecordedTick {
    /// How far the estimate is from the true position, m.
    pub(crate) fn estimate_error(&self) -> f64 {
        (self.estimate[0] - self.true_position[0]).hypot(self.estimate[1] - self.true_position[1])
    }
}

/// A recording read back: the path and each evaluation in it (the recorded one first, then the baseline
/// if there is one).
#[derive(Debug)]
pub(crate) struct Recorded {
    pub(crate) path: Vec<[f64; 2]>,
    pub(crate) evaluations: Vec<RecordedEvaluation>,
}

/// Reads a recording `record` wrote, from its messages and metadata alone (not from a simulation): what
/// the figure of a recording draws, so that the figure shows the file's contents.
pub(crate) fn read(bytes: &[u8]) -> Result<Recorded> {
    let number = |value: &Value, pointer: &str| -> Result<f64> {
        value.pointer(pointer).and_then(Value::as_f64).with_context(|| format!("a message without {pointer}"))
    };
    let position = |value: &Value, pointer: &str| -> Result<[f64; 2]> {
        Ok([number(value, &format!("{pointer}/x"))?, number(value, &format!("{pointer}/y"))?])
    };
    if !bytes.starts_with(mcap::MAGIC) {
        anyhow::bail!("not an MCAP file (it does not start with MCAP's magic bytes)");
    }
    let mut path = Vec::new();
    // The evaluations by topic prefix ("" and "/baseline"), each with its ticks keyed by log time.
    let mut by_prefix: BTreeMap<String, BTreeMap<u64, RecordedTick>> = BTreeMap::new();
    for message in mcap::MessageStream::new(bytes).context("a damaged MCAP file")? {
        let message = message.context("a damaged MCAP file")?;
        let topic = message.channel.topic.as_str();
        let value: Value = serde_json::from_slice(&message.data)
            .with_context(|| format!("{topic}: a message that is not JSON (not an evoadapt recording)"))?;
        if topic == PATH {
            let points = value
                .pointer("/entities/0/lines/0/points")
                .and_then(Value::as_array)
                .context("/path without points")?;
            path = points.iter().map(|p| Ok([number(p, "/x")?, number(p, "/y")?])).collect::<Result<_>>()?;
            continue;
        }
        let Some((prefix, kind)) = [POSE_TRUE, POSE_ESTIMATE, COVARIANCE, LOOKAHEAD, COMMANDS]
            .iter()
            .find_map(|kind| topic.strip_suffix(kind).map(|prefix| (prefix, *kind)))
        else {
            continue;
        };
        let tick =
            by_prefix.entry(prefix.to_owned()).or_default().entry(message.log_time).or_insert_with(|| RecordedTick {
                t: message.log_time as f64 / 1e9,
                true_position: [f64::NAN; 2],
                estimate: [f64::NAN; 2],
                sigma: [f64::NAN; 2],
                lookahead: [f64::NAN; 2],
                condition: String::new(),
            });
        match kind {
            POSE_TRUE => tick.true_position = position(&value, "/pose/position")?,
            POSE_ESTIMATE => tick.estimate = position(&value, "/pose/position")?,
            COVARIANCE => {
                let [x, y] = position(&value, "/entities/0/spheres/0/size")?;
                tick.sigma = [x / 2.0, y / 2.0];
            }
            LOOKAHEAD => tick.lookahead = position(&value, "/entities/0/spheres/0/pose/position")?,
            _ => {
                tick.t = number(&value, "/t")?;
                tick.condition = value["condition"].as_str().context("/commands without its condition")?.to_owned();
            }
        }
    }
    let summary =
        mcap::Summary::read(bytes).context("a damaged MCAP file")?.context("an MCAP file without its summary")?;
    let mut labels = BTreeMap::new();
    for index in &summary.metadata_indexes {
        let metadata = mcap::read::metadata(bytes, index).context("a damaged metadata record")?;
        labels.insert(metadata.name, metadata.metadata.get("label").cloned().unwrap_or_default());
    }
    let evaluations = by_prefix
        .into_iter()
        .map(|(prefix, ticks)| {
            let label = labels
                .get(&metadata_name(&prefix))
                .cloned()
                .unwrap_or_else(|| if prefix.is_empty() { "recorded".into() } else { prefix.clone() });
            let ticks: Vec<RecordedTick> = ticks.into_values().collect();
            match ticks.iter().find(|t| {
                t.condition.is_empty()
                    || t.sigma[0].is_nan()
                    || t.lookahead[0].is_nan()
                    || t.estimate[0].is_nan()
                    || t.true_position[0].is_nan()
            }) {
                Some(incomplete) => anyhow::bail!("{label}: the tick at {} s lacks some of its topics", incomplete.t),
                None => Ok(RecordedEvaluation { label, ticks }),
            }
        })
        .collect::<Result<Vec<_>>>()?;
    if path.is_empty() || evaluations.is_empty() {
        anyhow::bail!("no /path or no poses: not an evoadapt recording");
    }
    Ok(Recorded { path, evaluations })
}

#[cfg(test)]
mod tests {
    use super::*;
    use evoadapt_sim::Scenario;

    fn recorded(with_baseline: bool) -> (Vec<u8>, Vec<TraceRow>, Metrics) {
        let scenario = PreparedScenario::new(&Scenario::preset("tiny").expect("preset")).expect("valid");
        let genome = evoadapt_sim::REFERENCE_ADAPTER;
        let (metrics, trace) = scenario.evaluate_traced(&genome).expect("evaluates");
        let (baseline_metrics, baseline_trace) = scenario.evaluate_traced(&Genome::baseline()).expect("evaluates");
        let adapted = Evaluation { label: "adapter", genome, trace: &trace, metrics: &metrics };
        let baseline = Evaluation::baseline(&baseline_trace, &baseline_metrics);
        let bytes = record(&scenario, &adapted, with_baseline.then_some(&baseline)).expect("recorded");
        (bytes, trace, metrics)
    }

    #[test]
    fn a_recording_is_deterministic_and_holds_the_traces_numbers() {
        let (bytes, trace, metrics) = recorded(true);
        assert_eq!(bytes, recorded(true).0, "byte for byte the same");
        let mut count: BTreeMap<String, usize> = BTreeMap::new();
        let mut last_time = 0;
        let mut commands = Vec::new();
        for message in mcap::MessageStream::new(&bytes).expect("readable") {
            let message = message.expect("a message");
            assert!(message.log_time >= last_time, "log time never goes back");
            last_time = message.log_time;
            let schema = message.channel.schema.as_ref().expect("every channel has its schema");
            assert_eq!(schema.encoding, "jsonschema");
            *count.entry(message.channel.topic.clone()).or_default() += 1;
            if message.channel.topic == "/commands" {
                commands.push(serde_json::from_slice::<Value>(&message.data).expect("json"));
            }
        }
        assert_eq!(count["/path"], 1);
        for topic in ["/pose/true", "/pose/estimate", "/tf", "/covariance", "/lookahead", "/commands"] {
            assert_eq!(count[topic], trace.len(), "{topic}: one message per control tick");
            assert!(count.contains_key(&format!("/baseline{topic}")));
        }
        for (row, message) in trace.iter().zip(&commands) {
            assert_eq!(message["t"].as_f64(), Some(row.t));
            assert_eq!(message["v_adapted"].as_f64(), Some(row.v_adapted), "the trace's numbers, exactly");
            assert_eq!(message["reported_var_x"].as_f64(), Some(row.reported_variance[0]));
            assert_eq!(message["lookahead_m"].as_f64(), Some(row.lookahead_m));
        }
        let summary = mcap::Summary::read(&bytes).expect("summary").expect("a summary section");
        assert_eq!(summary.stats.map(|s| s.metadata_count), Some(2), "the evaluation's and the baseline's");
        let (without, _, _) = recorded(false);
        let topics: Vec<String> = mcap::MessageStream::new(&without)
            .expect("readable")
            .map(|m| m.expect("message").channel.topic.clone())
            .collect();
        assert!(topics.iter().all(|t| !t.starts_with("/baseline")), "a baseline only when asked");
        assert!(metrics.sim_time_s > 0.0);
    }

    #[test]
    fn a_recording_reads_back_as_the_trace_it_was_made_of() {
        let (bytes, trace, _) = recorded(true);
        let back = read(&bytes).expect("reads");
        assert_eq!(back.evaluations.iter().map(|e| e.label.as_str()).collect::<Vec<_>>(), ["adapter", "baseline"]);
        assert_eq!(back.evaluations[0].ticks.len(), trace.len());
        for (tick, row) in back.evaluations[0].ticks.iter().zip(&trace) {
            assert_eq!(tick.t, row.t);
            assert_eq!(tick.true_position, [row.true_pose[0], row.true_pose[1]]);
            assert_eq!(tick.estimate, [row.estimated_pose[0], row.estimated_pose[1]]);
            assert_eq!(tick.lookahead, row.lookahead_point);
            assert_eq!(tick.sigma, [row.reported_variance[0].sqrt(), row.reported_variance[1].sqrt()]);
            assert_eq!(tick.condition, row.condition.name());
        }
        assert!(back.path.len() > 2);
        assert!(read(b"not a recording").is_err_and(|e| e.to_string().contains("not an MCAP file")));
    }
}
