//! Evaluates the reference adapter on a preset (default `paper`) with noise seeds `1..=K`, `N` times, one
//! scenario after another or in lockstep, and prints what it did: a fixed workload for counting
//! instructions, which stay the same from run to run where times do not.
//!
//! ```sh
//! cargo build --release -p evoadapt-sim --example evaluate_many
//! valgrind --tool=callgrind target/release/examples/evaluate_many 8 lockstep 2
//! ```
//! Arguments: K (default 8), `lockstep`, `lockstep_avx2` (lockstep on AVX2 even where AVX-512 is
//! present), `lockstep_baseline` (lockstep on the target's baseline instructions only) or
//! `one_after_another` (default lockstep), N (default 1), the preset (default `paper`; `rally` for the
//! dynamic vehicle) and, optionally, `kinematic` to run the preset with the kinematic vehicle instead of
//! its own (the rally preset's cost with each model).

use evoadapt_sim::{
    InstructionSet, Metrics, PreparedScenario, REFERENCE_ADAPTER, Scenario, VehicleModel, evaluate_lockstep_on,
};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let k: u64 = args.next().map_or(Ok(8), |a| a.parse())?;
    let mode = args.next().unwrap_or_else(|| "lockstep".to_owned());
    let repeats: u64 = args.next().map_or(Ok(1), |a| a.parse())?;
    let mut base = Scenario::preset(&args.next().unwrap_or_else(|| "paper".to_owned()))?;
    match args.next().as_deref() {
        None => {}
        Some("kinematic") => base.vehicle.model = VehicleModel::Kinematic,
        Some(other) => return Err(format!("unknown vehicle {other}: kinematic or nothing").into()),
    }
    let physics_hz = f64::from(base.rates.physics_hz);
    let prepared: Vec<PreparedScenario> = (1..=k)
        .map(|noise_seed| PreparedScenario::new(&Scenario { noise_seed, ..base.clone() }))
        .collect::<Result<_, _>>()?;
    let lanes: Vec<&PreparedScenario> = prepared.iter().collect();
    let started = std::time::Instant::now();
    let mut steps = 0.0;
    for _ in 0..repeats {
        let metrics: Vec<Metrics> = match mode.as_str() {
            "lockstep" => evaluate_lockstep_on(InstructionSet::Detected, &REFERENCE_ADAPTER, &lanes)?,
            "lockstep_avx2" => evaluate_lockstep_on(InstructionSet::Avx2, &REFERENCE_ADAPTER, &lanes)?,
            "lockstep_baseline" => evaluate_lockstep_on(InstructionSet::Baseline, &REFERENCE_ADAPTER, &lanes)?,
            "one_after_another" => lanes.iter().map(|p| p.evaluate(&REFERENCE_ADAPTER)).collect::<Result<_, _>>()?,
            other => {
                return Err(format!(
                    "unknown mode {other}: lockstep, lockstep_avx2, lockstep_baseline or one_after_another"
                )
                .into());
            }
        };
        steps += metrics.iter().map(|m| m.sim_time_s * physics_hz).sum::<f64>();
    }
    let elapsed = started.elapsed().as_secs_f64();
    println!(
        "{mode}, K = {k}, {repeats} times: {steps} physics steps, {:.3} ms per scenario-evaluation, {:.1} ns per step",
        elapsed * 1e3 / (k * repeats) as f64,
        elapsed * 1e9 / steps
    );
    Ok(())
}
