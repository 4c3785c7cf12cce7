//! The default scenario reproduces the paper's qualitative finding — the non-adapted baseline drifts off
//! the path during an outage and aborts, while an adapter that slows down as uncertainty rises finishes —
//! and evaluation is deterministic across threads.

use evoadapt_sim::rng::SimRng;
use evoadapt_sim::{
    Condition, GENE_BOUNDS, Genome, PreparedScenario, REFERENCE_ADAPTER, Scenario, StopReason, evaluate,
};

#[test]
fn baseline_aborts_above_the_threshold() {
    let m = evaluate(&Genome::baseline(), &Scenario::default()).expect("valid");
    assert_eq!(m.stop, StopReason::Aborted, "{m:?}");
    assert!(m.max_cross_track_m > 2.5, "{m:?}");
    assert!(m.sim_time_s < 120.0, "fails during an early outage: {m:?}");
}

#[test]
fn reference_adapter_finishes_with_small_error() {
    let m = evaluate(&REFERENCE_ADAPTER, &Scenario::default()).expect("valid");
    assert_ne!(m.stop, StopReason::Aborted, "{m:?}");
    assert!(m.mean_cross_track_m <= 0.15, "{m:?}");
    // It must not stop for good: it covers most of the 200 m path.
    assert!(m.distance_m > 150.0, "{m:?}");
}

#[test]
fn a_small_random_search_finds_finishing_adapters() {
    let prepared = PreparedScenario::new(&Scenario::default()).expect("valid");
    let mut rng = SimRng::new(2024);
    let best = (0..48)
        .map(|_| {
            let genes = std::array::from_fn(|i| rng.uniform_in(GENE_BOUNDS[i].0, GENE_BOUNDS[i].1));
            prepared.evaluate(&Genome::from_array(genes).repaired()).expect("repaired genome is valid")
        })
        .max_by(|a, b| a.fitness.total_cmp(&b.fitness))
        .expect("non-empty");
    assert_ne!(best.stop, StopReason::Aborted, "{best:?}");
    assert!(best.mean_cross_track_m <= 0.15, "{best:?}");
}

#[test]
fn finishing_requires_slowing_down_but_not_stopping() {
    // An adapter that stops whenever u leaves its nominal level never aborts but covers little ground;
    // one that never slows is the baseline and aborts. The reference adapter beats both.
    let scenario = Scenario::default();
    let timid = Genome { w_v: 10.0, o_v: 0.0, ..Genome::baseline() };
    let timid = evaluate(&timid, &scenario).expect("valid");
    let reference = evaluate(&REFERENCE_ADAPTER, &scenario).expect("valid");
    let baseline = evaluate(&Genome::baseline(), &scenario).expect("valid");
    assert!(reference.fitness > timid.fitness, "{reference:?} vs {timid:?}");
    assert!(reference.fitness > baseline.fitness, "{reference:?} vs {baseline:?}");
}

#[test]
fn adapter_cuts_commands_as_uncertainty_rises() {
    let prepared = PreparedScenario::new(&Scenario::default()).expect("valid");
    let (_, trace) = prepared.evaluate_traced(&REFERENCE_ADAPTER).expect("valid");
    let mean = |rows: Vec<f64>| rows.iter().sum::<f64>() / rows.len().max(1) as f64;
    let calm = mean(trace.iter().filter(|r| r.uncertainty < 0.5).map(|r| r.v_adapted).collect());
    let uncertain = mean(trace.iter().filter(|r| r.uncertainty > 1.5).map(|r| r.v_adapted).collect());
    assert!(calm > 0.9, "near full speed when certain: {calm}");
    assert!(uncertain < 0.05, "nearly stopped when uncertain: {uncertain}");
    assert!(trace.iter().any(|r| r.condition == Condition::Outage));
    assert!(trace.iter().all(|r| r.omega_adapted.abs() <= r.omega_command.abs()));
}

#[test]
fn evaluation_is_identical_on_every_thread() {
    let scenario = Scenario::default();
    let reference = evaluate(&REFERENCE_ADAPTER, &scenario).expect("valid");
    let results: Vec<_> = std::thread::scope(|scope| {
        let handles: Vec<_> =
            (0..4).map(|_| scope.spawn(|| evaluate(&REFERENCE_ADAPTER, &scenario).expect("valid"))).collect();
        handles.into_iter().map(|h| h.join().expect("no panic")).collect()
    });
    for m in results {
        assert_eq!(m.fitness.to_bits(), reference.fitness.to_bits());
        assert_eq!(m.mean_cross_track_m.to_bits(), reference.mean_cross_track_m.to_bits());
    }
}
