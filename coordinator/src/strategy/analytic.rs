//! Analytic problems for checking the strategies against reference implementations: 9-D sphere,
//! Rosenbrock and Rastrigin (where CMA-ES's IPOP restarts are checked), and ZDT1 and ZDT2 with 9 variables, searched through the same [`first_generation`] /
//! [`next_generation`] calls a run makes, at a fixed budget of evaluations.
//!
//! The problems live in the unit cube the continuous strategies search and are evaluated at the point of
//! the repaired genome (clipped to the box, look-ahead bounds ordered): what a strategy is told is what
//! was evaluated, as in a run. Their optima are left alone by the repair: sphere, Rosenbrock and
//! Rastrigin have theirs at the reference adapter's point, ZDT's Pareto set is `u_1 … u_8 = 0`. The measure is the best
//! value among everything evaluated within the budget (sphere, Rosenbrock, Rastrigin), or the hypervolume with
//! reference point (1.1, 1.1) of the non-dominated set of everything evaluated (ZDT).
//! `golden/analytic.py` measures the same with pycma, pymoo's DE and NSGA-II and uniform sampling over
//! 10 seeds; the test below holds each strategy's median within its reference's spread, and
//! `examples/analytic.rs` prints the table of docs/PERFORMANCE.md.

use evoadapt_sim::REFERENCE_ADAPTER;

use super::{N, first_generation, next_generation, point_of};
use crate::campaign::{CampaignSpec, Objective, Objectives, StrategyConfig};
use crate::error::Result;
use crate::ga::Parent;
use crate::model::{GenomeId, RunId};

/// An analytic problem over the unit cube.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Problem {
    /// `Σ (u_i − c_i)²`, `c` the reference adapter's point.
    Sphere,
    /// Rosenbrock's function of `x = 1 + 4 (u − c)`: its valley from `x = 1` at the reference adapter.
    Rosenbrock,
    /// Rastrigin's function of `x = 10 (u − c)`: about ten local minima across each coordinate, its
    /// global one at the reference adapter.
    Rastrigin,
    /// ZDT1 (convex front) with 9 variables.
    Zdt1,
    /// ZDT2 (concave front) with 9 variables.
    Zdt2,
}

impl Problem {
    /// Every problem, in the table's order.
    pub const ALL: [Problem; 5] =
        [Problem::Sphere, Problem::Rosenbrock, Problem::Rastrigin, Problem::Zdt1, Problem::Zdt2];

    /// Its name in the reference file.
    pub fn name(self) -> &'static str {
        match self {
            Problem::Sphere => "sphere",
            Problem::Rosenbrock => "rosenbrock",
            Problem::Rastrigin => "rastrigin",
            Problem::Zdt1 => "zdt1",
            Problem::Zdt2 => "zdt2",
        }
    }

    /// Whether it has two objectives.
    pub fn is_multi_objective(self) -> bool {
        matches!(self, Problem::Zdt1 | Problem::Zdt2)
    }

    /// The evaluations a search may make on it.
    pub fn budget(self) -> usize {
        match self {
            Problem::Zdt1 | Problem::Zdt2 => 5_000,
            // Its local minima need the restarts' larger populations, and evaluations for them.
            Problem::Rastrigin => 10_000,
            Problem::Sphere | Problem::Rosenbrock => 2_000,
        }
    }

    /// Its objectives at `u` (minimised): one, or ZDT's two.
    pub fn objectives(self, u: &[f64; N]) -> (f64, f64) {
        let centre = point_of(&REFERENCE_ADAPTER);
        match self {
            Problem::Sphere => (u.iter().zip(centre).map(|(u, c)| (u - c) * (u - c)).sum(), 0.0),
            Problem::Rosenbrock => {
                let x: [f64; N] = std::array::from_fn(|i| 1.0 + 4.0 * (u[i] - centre[i]));
                let f = x.windows(2).map(|w| 100.0 * (w[1] - w[0] * w[0]).powi(2) + (1.0 - w[0]).powi(2)).sum();
                (f, 0.0)
            }
            Problem::Rastrigin => {
                let x = u.iter().zip(centre).map(|(u, c)| 10.0 * (u - c));
                let f = x.map(|x| x * x - 10.0 * (2.0 * std::f64::consts::PI * x).cos()).sum::<f64>();
                (10.0 * N as f64 + f, 0.0)
            }
            Problem::Zdt1 | Problem::Zdt2 => {
                let f1 = u[0];
                let g = 1.0 + 9.0 / (N as f64 - 1.0) * u[1..].iter().sum::<f64>();
                let ratio = f1 / g;
                let f2 = if self == Problem::Zdt1 { g * (1.0 - ratio.sqrt()) } else { g * (1.0 - ratio * ratio) };
                (f1, f2)
            }
        }
    }
}

/// The strategies the table compares, by the names the reference file gives them: each strategy, and
/// `cmaes_ipop`, CMA-ES with IPOP restarts (pycma's thresholds).
pub const STRATEGIES: [&str; 7] = ["random", "ga", "cmaes", "cmaes_ipop", "de", "jade", "nsga2"];

/// The strategy of a name in [`STRATEGIES`], with its default parameters.
pub fn strategy(name: &str) -> Result<StrategyConfig> {
    match (name, StrategyConfig::named(name.trim_end_matches("_ipop"))?) {
        ("cmaes_ipop", StrategyConfig::Cmaes { sigma0, tol_fun, tol_x, .. }) => {
            Ok(StrategyConfig::Cmaes { sigma0, ipop: true, tol_fun, tol_x })
        }
        (_, strategy) => Ok(strategy),
    }
}

/// The population each strategy searches with here: CMA-ES's λ = 10 (its default in 9-D, 4 + ⌊3 ln 9⌋)
/// plus the elite place; 50, the paper's, for the others (NSGA-II without an elite place, see
/// [`reached`]).
pub fn population(strategy: StrategyConfig) -> u32 {
    if matches!(strategy, StrategyConfig::Cmaes { .. }) { 11 } else { 50 }
}

/// What `strategy` reaches on `problem` with seed `seed` within the problem's budget of distinct genomes
/// evaluated (as a run simulates them: a genome told again, such as an elite, is not evaluated again):
/// the best value evaluated, or the hypervolume of everything evaluated. NSGA-II trades ZDT's two objectives off (they
/// are told as the means of two metrics); the single-objective strategies are told the objective's
/// negation as fitness (ZDT's sum of both, which makes no front).
pub fn reached(strategy: StrategyConfig, problem: Problem, seed: u64) -> Result<f64> {
    let strategy = match strategy {
        StrategyConfig::Nsga2 { eta_c, eta_m, .. } => {
            let minimised = |metric| Objective { metric, maximise: false };
            StrategyConfig::Nsga2 { objectives: Objectives::new(&[minimised(1), minimised(2)])?, eta_c, eta_m }
        }
        other => other,
    };
    let mut spec = CampaignSpec { strategy, ..CampaignSpec::default() };
    spec.seeds = vec![seed];
    spec.ga.population = population(strategy);
    // NSGA-II's survivors are its elite already; an elite place besides them would leave it 49 to breed
    // where pymoo's NSGA-II has 50 (with it, the median on ZDT1 falls from 0.8719 to 0.8710).
    if matches!(strategy, StrategyConfig::Nsga2 { .. }) {
        spec.ga.elites = 0;
    }
    // A bound, not the budget: the search stops once it has evaluated the budget's distinct genomes, and
    // every generation brings at least one unless a strategy only repeats itself.
    spec.ga.generations = u32::try_from(problem.budget()).unwrap_or(u32::MAX);
    let config = spec.expand()?.remove(0);
    let mut asked = first_generation(&config);
    let mut evaluated: Vec<(f64, f64)> = Vec::with_capacity(problem.budget());
    let mut known = std::collections::HashSet::new();
    for generation in 0..config.ga.generations {
        let told: Vec<Parent> = asked
            .offspring
            .iter()
            .enumerate()
            .map(|(i, o)| {
                let (f1, f2) = problem.objectives(&point_of(&o.genome));
                Parent {
                    id: GenomeId::new(RunId(1), generation, i as u32),
                    genome: o.genome,
                    fitness: -(f1 + f2),
                    means: [-(f1 + f2), f1, f2, 0.0, 0.0, 0.0],
                    aborted: 0.0,
                }
            })
            .collect();
        // A genome evaluated before (an elite, an unchanged copy) costs nothing: a run reuses its metrics.
        for parent in &told {
            if evaluated.len() < problem.budget() && known.insert(parent.genome.to_array().map(f64::to_bits)) {
                evaluated.push((parent.means[1], parent.means[2]));
            }
        }
        if evaluated.len() == problem.budget() {
            break;
        }
        asked = next_generation(&config, generation + 1, &told, &asked.state)?;
    }
    Ok(if problem.is_multi_objective() {
        hypervolume(&evaluated, (1.1, 1.1))
    } else {
        evaluated.iter().map(|e| e.0).fold(f64::INFINITY, f64::min)
    })
}

/// The area that `points` (both coordinates minimised) dominate within `reference`.
pub fn hypervolume(points: &[(f64, f64)], reference: (f64, f64)) -> f64 {
    let mut inside: Vec<(f64, f64)> =
        points.iter().copied().filter(|p| p.0 < reference.0 && p.1 < reference.1).collect();
    inside.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
    let (mut area, mut lowest) = (0.0, reference.1);
    for (a, b) in inside {
        if b < lowest {
            area += (reference.0 - a) * (lowest - b);
            lowest = b;
        }
    }
    area
}

/// The reference results (`golden/analytic.json`): for each problem and strategy, the reference
/// implementation's name and its 10 seeds' results, sorted.
pub fn references() -> serde_json::Value {
    // Committed and checked by the test below; a parse failure is a broken checkout.
    serde_json::from_str(include_str!("golden/analytic.json")).unwrap_or_default()
}

/// The median of a sorted list of results.
pub fn median(sorted: &[f64]) -> f64 {
    let n = sorted.len();
    if n == 0 { f64::NAN } else { 0.5 * (sorted[(n - 1) / 2] + sorted[n / 2]) }
}

/// `strategy`'s results on `problem` over the seeds `0..seeds`, sorted.
pub fn spread(strategy: StrategyConfig, problem: Problem, seeds: u64) -> Result<Vec<f64>> {
    let mut values = (0..seeds).map(|seed| reached(strategy, problem, seed)).collect::<Result<Vec<f64>>>()?;
    values.sort_by(f64::total_cmp);
    Ok(values)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_problems_are_those_of_the_reference_script() {
        let centre = point_of(&REFERENCE_ADAPTER);
        let reference = references();
        let golden: Vec<f64> =
            reference["centre"].as_array().expect("centre").iter().map(|v| v.as_f64().expect("number")).collect();
        for (a, b) in centre.iter().zip(&golden) {
            assert!((a - b).abs() < 1e-15, "the reference adapter's point: {a} against {b}");
        }
        assert_eq!(Problem::Sphere.objectives(&centre).0, 0.0);
        assert!(Problem::Rosenbrock.objectives(&centre).0.abs() < 1e-24);
        let on_front = [0.25, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        assert_eq!(Problem::Zdt1.objectives(&on_front), (0.25, 0.5));
        assert_eq!(Problem::Zdt2.objectives(&on_front), (0.25, 0.9375));
        assert_eq!(
            super::super::genome_of(&on_front).to_array(),
            super::super::genome_of(&on_front).repaired().to_array()
        );
        // One rectangle, then a staircase with a dominated point that adds nothing.
        assert_eq!(hypervolume(&[(0.1, 0.1)], (1.1, 1.1)), 1.0);
        let staircase = hypervolume(&[(0.0, 1.0), (0.5, 0.5), (0.6, 0.6), (1.0, 0.0)], (1.1, 1.1));
        assert!((staircase - (1.1 * 0.1 + 0.6 * 0.5 + 0.1 * 0.5)).abs() < 1e-12, "{staircase}");
    }

    /// Each strategy with a reference implementation reaches, in the median over 10 seeds, at least
    /// what the reference reaches on its worst of 10 seeds: within the reference's spread, or better.
    #[test]
    fn every_strategy_is_within_its_reference_spread_on_the_analytic_problems() {
        let reference = references();
        for problem in Problem::ALL {
            let entries = reference["problems"][problem.name()].as_object().expect("the problem's references");
            for (name, entry) in entries {
                let strategy = strategy(name).expect("a strategy");
                let theirs: Vec<f64> =
                    entry["values"].as_array().expect("values").iter().map(|v| v.as_f64().expect("number")).collect();
                let ours = median(&spread(strategy, problem, 10).expect("runs"));
                let (best, worst) = if problem.is_multi_objective() {
                    (theirs[theirs.len() - 1], theirs[0])
                } else {
                    (theirs[0], theirs[theirs.len() - 1])
                };
                let within = if problem.is_multi_objective() { ours >= worst } else { ours <= worst };
                assert!(
                    within,
                    "{name} on {}: median {ours} against {} ({best} … {worst})",
                    problem.name(),
                    entry["reference"]
                );
            }
        }
    }
}
