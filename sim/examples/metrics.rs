//! Prints the metrics of the non-adapted baseline and the reference adapter on noise seeds `1..=N` of a
//! preset (default `paper`), one JSON object per line: a fixed workload for comparing what two builds of
//! the simulator compute.
//!
//! ```sh
//! cargo run --release -p evoadapt-sim --example metrics -- 200 paper > metrics.jsonl
//! ```

use evoadapt_sim::{Genome, PreparedScenario, REFERENCE_ADAPTER, Scenario};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let seeds: u64 = args.next().map_or(Ok(100), |a| a.parse())?;
    let base = Scenario::preset(&args.next().unwrap_or_else(|| "paper".to_owned()))?;
    for noise_seed in 1..=seeds {
        let prepared = PreparedScenario::new(&Scenario { noise_seed, ..base.clone() })?;
        for (genome, adapter) in [("baseline", Genome::baseline()), ("reference", REFERENCE_ADAPTER)] {
            let m = prepared.evaluate(&adapter)?;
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
    }
    Ok(())
}
