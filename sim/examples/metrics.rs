//! Prints the metrics of the non-adapted baseline and the reference adapter on noise seeds `1..=N` of a
//! preset (default `paper`), one JSON object per line: a fixed workload for comparing what two builds of
//! the simulator compute.
//!
//! ```sh
//! cargo run --release -p evoadapt-sim --example metrics -- 200 paper > metrics.jsonl
//! cargo run --release -p evoadapt-sim --example metrics -- 200 paper lockstep > lockstep.jsonl
//! ```
//! The third argument picks the evaluator: `one_by_one` (default: each pair on its own, one lane) or
//! `lockstep` (every pair at once through `evaluate_pairs`, eight lanes of different genomes and seeds
//! to a group, on the detected instructions). Both print the same bytes.

use evoadapt_sim::{Genome, Metrics, PreparedScenario, REFERENCE_ADAPTER, Scenario, evaluate_pairs};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let seeds: u64 = args.next().map_or(Ok(100), |a| a.parse())?;
    let base = Scenario::preset(&args.next().unwrap_or_else(|| "paper".to_owned()))?;
    let evaluator = args.next().unwrap_or_else(|| "one_by_one".to_owned());
    let prepared: Vec<PreparedScenario> = (1..=seeds)
        .map(|noise_seed| PreparedScenario::new(&Scenario { noise_seed, ..base.clone() }))
        .collect::<Result<_, _>>()?;
    let adapters = [("baseline", Genome::baseline()), ("reference", REFERENCE_ADAPTER)];
    let pairs: Vec<(&Genome, &PreparedScenario)> =
        prepared.iter().flat_map(|p| adapters.iter().map(move |(_, genome)| (genome, p))).collect();
    let metrics: Vec<Metrics> = match evaluator.as_str() {
        "one_by_one" => pairs.iter().map(|(genome, p)| p.evaluate(genome)).collect::<Result<_, _>>()?,
        "lockstep" => evaluate_pairs(&pairs).into_iter().collect::<Result<_, _>>()?,
        other => return Err(format!("unknown evaluator {other}: one_by_one or lockstep").into()),
    };
    for (i, m) in metrics.iter().enumerate() {
        let (noise_seed, genome) = (i as u64 / 2 + 1, adapters[i % 2].0);
        println!(
            "{{\"noise_seed\":{noise_seed},\"genome\":\"{genome}\",\"stop\":\"{}\",\"fitness\":{},\"distance_m\":{},\"mean_cross_track_m\":{},\"max_cross_track_m\":{},\"sim_time_s\":{}}}",
            m.stop.name(),
            m.fitness,
            m.distance_m,
            m.mean_cross_track_m,
            m.max_cross_track_m,
            m.sim_time_s
        );
    }
    Ok(())
}
