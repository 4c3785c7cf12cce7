//! The strategies on analytic problems beside their reference implementations (the table in
//! docs/PERFORMANCE.md, "Strategies on analytic problems"): each strategy's best value (sphere,
//! Rosenbrock, Rastrigin) or hypervolume (ZDT) at the problem's budget over 10 seeds, median and range, next to what
//! `coordinator/src/strategy/golden/analytic.py` measured with pycma, pymoo and uniform sampling.
//!
//!     cargo run --release -p evoadapt-coordinator --example analytic

use evoadapt_coordinator::StrategyConfig;
use evoadapt_coordinator::strategy::analytic::{self, Problem};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let references = analytic::references();
    println!("| problem (budget) | strategy | evoadapt: median (min – max) | reference | its median (min – max) |");
    println!("|---|---|---|---|---|");
    for problem in Problem::ALL {
        for name in analytic::STRATEGIES {
            let strategy = analytic::strategy(name)?;
            // NSGA-II only where there is a front; the single-objective ones everywhere; IPOP where its
            // restarts matter and its reference is.
            if matches!(strategy, StrategyConfig::Nsga2 { .. }) != problem.is_multi_objective() && name != "random"
                || name == "cmaes_ipop" && problem != Problem::Rastrigin
            {
                continue;
            }
            let ours = analytic::spread(strategy, problem, 10)?;
            let reference = &references["problems"][problem.name()][name];
            let theirs: Vec<f64> = reference["values"]
                .as_array()
                .map(|v| v.iter().filter_map(|x| x.as_f64()).collect())
                .unwrap_or_default();
            let summary = |v: &[f64]| {
                if v.is_empty() {
                    "—".to_owned()
                } else {
                    format!("{:.4e} ({:.4e} – {:.4e})", analytic::median(v), v[0], v[v.len() - 1])
                }
            };
            println!(
                "| {} ({}) | {name} | {} | {} | {} |",
                problem.name(),
                problem.budget(),
                summary(&ours),
                reference["reference"].as_str().unwrap_or("none run"),
                summary(&theirs)
            );
        }
    }
    Ok(())
}
