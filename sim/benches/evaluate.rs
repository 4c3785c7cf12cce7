//! One default-scenario evaluation of a completing genome: the cost of one fitness evaluation.
//!
//! Run with `cargo bench -p evoadapt-sim`. Figures are recorded in `docs/PERFORMANCE.md`.

use criterion::{Criterion, criterion_group, criterion_main};
use evoadapt_sim::{Genome, PreparedScenario, Scenario};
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

criterion_group!(benches, evaluate_default);
criterion_main!(benches);
