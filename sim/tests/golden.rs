//! Golden values: exact Metrics (as IEEE-754 bit patterns) for fixed scenarios and genomes.
//!
//! If a deliberate change alters simulator results, bump `SIM_VERSION` and regenerate with
//!
//! ```text
//! EVOADAPT_BLESS=1 cargo test -p evoadapt-sim --test golden
//! ```
//!
//! which rewrites `sim/tests/golden/metrics.json`. Review the diff: an unexpected change here means the
//! simulator is no longer deterministic or no longer computes what it did.

use evoadapt_sim::{
    Genome, InstructionSet, Metrics, PreparedScenario, REFERENCE_ADAPTER, SIM_VERSION, Scenario, evaluate,
    evaluate_lockstep_on,
};
use serde_json::{Value, json};

fn case(preset: &str, name: &str, genome: &Genome) -> (String, Value) {
    let scenario = Scenario::preset(preset).expect("preset");
    let m: Metrics = evaluate(genome, &scenario).expect("valid");
    // The golden values hold on the target's baseline instructions as on the detected vector ones.
    let prepared = PreparedScenario::new(&scenario).expect("valid");
    let baseline = evaluate_lockstep_on(InstructionSet::Baseline, genome, &[&prepared]).expect("valid");
    assert!(baseline[0].bit_eq(&m), "{preset}/{name}: {:?} on baseline instructions, {m:?} detected", baseline[0]);
    let key = format!("{preset}/{name}");
    let value = json!({
        "scenario_hash": scenario.content_hash(),
        "stop": m.stop.name(),
        "fitness": format!("{:016x}", m.fitness.to_bits()),
        "distance_m": format!("{:016x}", m.distance_m.to_bits()),
        "mean_cross_track_m": format!("{:016x}", m.mean_cross_track_m.to_bits()),
        "max_cross_track_m": format!("{:016x}", m.max_cross_track_m.to_bits()),
        "sim_time_s": format!("{:016x}", m.sim_time_s.to_bits()),
        "still_s": format!("{:016x}", m.still_s.to_bits()),
        "readable": format!("fitness {} distance {} mean {} max {} time {} still {}", m.fitness, m.distance_m, m.mean_cross_track_m, m.max_cross_track_m, m.sim_time_s, m.still_s),
    });
    (key, value)
}

#[test]
fn metrics_match_golden_values() {
    let mut actual = serde_json::Map::new();
    actual.insert("sim_version".into(), json!(SIM_VERSION));
    for (preset, name, genome) in [
        ("paper", "baseline", Genome::baseline()),
        ("paper", "reference_adapter", REFERENCE_ADAPTER),
        ("gnss", "baseline", Genome::baseline()),
        ("gnss", "reference_adapter", REFERENCE_ADAPTER),
        ("rally", "baseline", Genome::baseline()),
        ("rally", "reference_adapter", REFERENCE_ADAPTER),
    ] {
        let (key, value) = case(preset, name, &genome);
        actual.insert(key, value);
    }
    let actual = Value::Object(actual);
    let file = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden/metrics.json");
    if std::env::var_os("EVOADAPT_BLESS").is_some() {
        let text = serde_json::to_string_pretty(&actual).expect("serializable") + "\n";
        std::fs::write(&file, text).expect("write golden file");
        return;
    }
    let text = std::fs::read_to_string(&file).expect("golden file exists; run with EVOADAPT_BLESS=1 to create");
    let expected: Value = serde_json::from_str(&text).expect("golden file is JSON");
    assert_eq!(actual, expected, "simulator output changed; see sim/tests/golden.rs for how to regenerate");
}
