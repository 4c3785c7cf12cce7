//! One default-scenario evaluation of a completing genome: the cost of one fitness evaluation; and one
//! genome on K noise seeds, evaluated one after the other and in lockstep (on the detected vector
//! instructions, and on the target's baseline ones); and the vehicle models on the rally preset: the
//! kinematic bicycle against CommonRoad's single-track model, each with and without the preset's
//! actuation and pose delays (the baseline controller, which completes the 400-m path in about 82 s).
//!
//! Run with `cargo bench -p evoadapt-sim`. Figures are recorded in `docs/PERFORMANCE.md`.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use evoadapt_sim::{Genome, InstructionSet, PreparedScenario, Scenario, evaluate_lockstep_on};
use std::hint::black_box;

fn evaluate_default(c: &mut Criterion) {
    let scenario = Scenario::default();
    let prepared = PreparedScenario::new(&scenario).expect("default scenario is valid");
    let genome = evoadapt_sim::REFERENCE_ADAPTER;
    let metrics = prepared.evaluate(&genome).expect("valid genome");
    let steps = (metrics.sim_time_s * scenario.rates.physics_hz as f64).round();
    eprintln!("reference adapter: {metrics:?} ({steps} physics steps per evaluation)");
    c.bench_function("evaluate/default_scenario/reference_adapter", |b| {
        b.iter(|| prepared.evaluate(black_box(&genome)).expect("valid"))
    });
    c.bench_function("evaluate/default_scenario/baseline", |b| {
        b.iter(|| prepared.evaluate(black_box(&Genome::baseline())).expect("valid"))
    });
    c.bench_function("prepare/default_scenario", |b| {
        b.iter(|| PreparedScenario::new(black_box(&scenario)).expect("valid"))
    });
}

/// The reference adapter on the default scenario with noise seeds `1..=K`; throughput is per
/// scenario-evaluation, so the figures of different K compare directly.
fn evaluate_k_scenarios(c: &mut Criterion) {
    let genome = evoadapt_sim::REFERENCE_ADAPTER;
    let mut group = c.benchmark_group("scenarios_per_genome");
    for k in [1u64, 4, 8, 16] {
        let prepared: Vec<PreparedScenario> = (1..=k)
            .map(|noise_seed| PreparedScenario::new(&Scenario { noise_seed, ..Scenario::default() }).expect("valid"))
            .collect();
        let lanes: Vec<&PreparedScenario> = prepared.iter().collect();
        group.throughput(Throughput::Elements(k));
        group.bench_with_input(BenchmarkId::new("one_after_another", k), &lanes, |b, lanes| {
            b.iter(|| lanes.iter().map(|p| p.evaluate(black_box(&genome)).expect("valid")).collect::<Vec<_>>())
        });
        group.bench_with_input(BenchmarkId::new("lockstep", k), &lanes, |b, lanes| {
            b.iter(|| evaluate_lockstep_on(InstructionSet::Detected, black_box(&genome), lanes).expect("valid"))
        });
        group.bench_with_input(BenchmarkId::new("lockstep_avx2", k), &lanes, |b, lanes| {
            b.iter(|| evaluate_lockstep_on(InstructionSet::Avx2, black_box(&genome), lanes).expect("valid"))
        });
        group.bench_with_input(BenchmarkId::new("lockstep_baseline_instructions", k), &lanes, |b, lanes| {
            b.iter(|| evaluate_lockstep_on(InstructionSet::Baseline, black_box(&genome), lanes).expect("valid"))
        });
    }
    group.finish();
}

/// The rally preset with each vehicle model, with its delays and without them.
fn evaluate_vehicle_models(c: &mut Criterion) {
    let rally = Scenario::preset("rally").expect("preset");
    let mut group = c.benchmark_group("rally");
    for (model, vehicle_model) in
        [("kinematic", evoadapt_sim::VehicleModel::Kinematic), ("single_track", rally.vehicle.model.clone())]
    {
        for delays in [true, false] {
            let mut scenario = rally.clone();
            scenario.vehicle.model = vehicle_model.clone();
            if !delays {
                scenario.vehicle.steering_dead_time_s = 0.0;
                scenario.vehicle.steering_time_constant_s = 0.0;
                scenario.localization.pose_latency_s = 0.0;
            }
            let prepared = PreparedScenario::new(&scenario).expect("valid");
            let name = format!("{model}/{}", if delays { "delays" } else { "no_delays" });
            eprintln!("{name}: {:?}", prepared.evaluate(&Genome::baseline()).expect("valid"));
            group.bench_function(&name, |b| {
                b.iter(|| prepared.evaluate(black_box(&Genome::baseline())).expect("valid"))
            });
        }
    }
    group.finish();
}

criterion_group!(benches, evaluate_default, evaluate_k_scenarios, evaluate_vehicle_models);
criterion_main!(benches);
