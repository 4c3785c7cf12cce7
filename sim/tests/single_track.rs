//! The single-track model against CommonRoad's own Python (`commonroad-vehicle-models` 3.0.2): values its
//! committed script `golden/single_track.py` generated — derivatives on 1 000 random states and inputs
//! (a quarter of them in the kinematic form below 0.1 m/s, speeds and inputs beyond the limits so that
//! the constraints act) and a 20-s closed-loop trajectory from rest integrated with the same
//! Runge–Kutta steps at the default 100-Hz physics rate.

use evoadapt_sim::single_track::{Integrator, Model, State, derivatives, substeps};
use serde::Deserialize;

#[derive(Deserialize)]
struct Golden {
    model: ModelJson,
    samples: Vec<Sample>,
    closed_loop: ClosedLoop,
}

#[derive(Deserialize)]
struct ModelJson {
    mu: f64,
    c_sf: f64,
    c_sr: f64,
    lf: f64,
    lr: f64,
    h: f64,
    m: f64,
    i_z: f64,
    steering_min: f64,
    steering_max: f64,
    steering_v_min: f64,
    steering_v_max: f64,
    v_min: f64,
    v_max: f64,
    v_switch: f64,
    a_max: f64,
}

#[derive(Deserialize)]
struct Sample {
    x: State,
    u: [f64; 2],
    f: State,
}

#[derive(Deserialize)]
struct ClosedLoop {
    dt: f64,
    steps: usize,
    every: usize,
    states: Vec<State>,
}

fn golden() -> (Model, Golden) {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden/single_track.json");
    let golden: Golden = serde_json::from_str(&std::fs::read_to_string(path).expect("golden file")).expect("JSON");
    let j = &golden.model;
    let model = Model {
        mu: j.mu,
        c_sf: j.c_sf,
        c_sr: j.c_sr,
        lf: j.lf,
        lr: j.lr,
        h: j.h,
        m: j.m,
        i_z: j.i_z,
        steering_min: j.steering_min,
        steering_max: j.steering_max,
        steering_v_min: j.steering_v_min,
        steering_v_max: j.steering_v_max,
        v_min: j.v_min,
        v_max: j.v_max,
        v_switch: j.v_switch,
        a_max: j.a_max,
    };
    (model, golden)
}

#[test]
fn derivatives_agree_with_commonroad_to_1e_12_relative() {
    let (model, golden) = golden();
    assert!(golden.samples.len() >= 1000);
    let mut kinematic = 0;
    let mut worst: f64 = 0.0;
    for (i, sample) in golden.samples.iter().enumerate() {
        kinematic += usize::from(sample.x[3].abs() < 0.1);
        let ours = derivatives(&model, &sample.x, sample.u);
        for (k, (a, b)) in ours.iter().zip(&sample.f).enumerate() {
            let error = if *b == 0.0 { a.abs() } else { (a - b).abs() / b.abs() };
            worst = worst.max(error);
            assert!(error <= 1e-12, "sample {i}, derivative {k}: {a} against CommonRoad's {b}");
        }
    }
    assert!(kinematic >= 200, "{kinematic} samples in the kinematic form");
    eprintln!("largest relative difference {worst:e}");
}

#[test]
fn a_closed_loop_trajectory_agrees_with_commonroad_to_a_nanometre() {
    let (model, golden) = golden();
    let run = &golden.closed_loop;
    let integrator = Integrator::new(model, run.dt);
    let mut state: State = [0.0; 7];
    let mut recorded = Vec::new();
    for n in 0..run.steps {
        let t = n as f64 * run.dt;
        let u = [6.0 * (0.25 * libm::sin(0.8 * t) - state[2]), 1.5 * (5.0 - state[3])];
        state = integrator.step(&state, u);
        if (n + 1) % run.every == 0 {
            recorded.push(state);
        }
    }
    assert_eq!(recorded.len(), run.states.len());
    for (i, (ours, theirs)) in recorded.iter().zip(&run.states).enumerate() {
        let distance = (ours[0] - theirs[0]).hypot(ours[1] - theirs[1]);
        assert!(distance <= 1e-9, "after {} s: {distance} m apart", (i + 1) as f64 * run.every as f64 * run.dt);
    }
    assert!(substeps(&model, 0.11, run.dt) > 1 && substeps(&model, 5.0, run.dt) == 1, "the start needs substeps");
    assert_eq!(substeps(&model, 0.0, run.dt), 1, "standing still does not");
    let end = recorded.last().expect("recorded");
    assert!((end[3] - 5.0).abs() < 1e-6 && end[0].hypot(end[1]) > 10.0, "it drove: {end:?}");
}
