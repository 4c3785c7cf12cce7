//! How a run searches: one ask/tell interface over the paper's GA, uniform random search, CMA-ES,
//! differential evolution (DE/rand/1/bin, JADE) and NSGA-II.
//!
//! A strategy is pure: no I/O, and everything it does is a function of the run's configuration and seed,
//! the generation number, the evaluated previous generation and the [`StrategyState`] it carried from
//! there. That state is stored (JSON) with the generation it sampled, so a coordinator killed at any
//! point resumes each run exactly; the GA and random search carry nothing (their next generation follows
//! from what the database holds anyway). Every strategy keeps the `ga.elites` best genomes found so far
//! as the first members of each next generation ([`crate::campaign::StrategyConfig`] says why).

pub mod analytic;
pub mod cmaes;
pub mod de;
pub mod nsga2;
pub mod pareto;

use evoadapt_sim::rng::{SimRng, derive_indexed_seed};
use evoadapt_sim::{GENE_BOUNDS, Genome};
use serde::{Deserialize, Serialize};

/// The dimension the continuous strategies search: the nine genes.
pub const N: usize = 9;

/// A point of the unit cube the continuous strategies (CMA-ES, DE) search, as a genome: gene i is
/// `lo_i + u_i · (hi_i − lo_i)` of its box, so one step means the same share of every gene's range;
/// repaired into the box (a point outside the cube is clipped, the look-ahead bounds ordered).
pub fn genome_of(u: &[f64; N]) -> Genome {
    Genome::from_array(std::array::from_fn(|i| GENE_BOUNDS[i].0 + u[i] * (GENE_BOUNDS[i].1 - GENE_BOUNDS[i].0)))
        .repaired()
}

/// A genome's point in the unit cube.
pub fn point_of(genome: &Genome) -> [f64; N] {
    let genes = genome.to_array();
    std::array::from_fn(|i| (genes[i] - GENE_BOUNDS[i].0) / (GENE_BOUNDS[i].1 - GENE_BOUNDS[i].0))
}

use crate::campaign::{RunConfig, StrategyConfig};
use crate::error::{CoordinatorError, Result};
use crate::ga::{self, Offspring, Operator, Parent};

/// What a strategy carries from one generation to the next.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum StrategyState {
    /// Nothing (the GA, random search).
    #[default]
    Stateless,
    /// CMA-ES's distribution, as it sampled the generation.
    Cmaes(Box<cmaes::CmaState>),
    /// Differential evolution's population (and JADE's archive and means), as it made the generation.
    De(Box<de::DeState>),
    /// NSGA-II's survivors, which bred the generation.
    Nsga2(Box<nsga2::Nsga2State>),
}

impl StrategyState {
    /// The stored form, `None` when there is nothing to store.
    pub fn to_stored(&self) -> Option<String> {
        match self {
            StrategyState::Stateless => None,
            // Serialising plain numbers cannot fail.
            stateful => serde_json::to_string(stateful).ok(),
        }
    }

    /// Reads a stored state (`None`: nothing was stored, as for stateless strategies).
    pub fn from_stored(json: Option<&str>) -> Result<StrategyState> {
        match json {
            None => Ok(StrategyState::Stateless),
            Some(json) => serde_json::from_str(json)
                .map_err(|e| CoordinatorError::Corrupt(format!("strategy_states.state_json: {e}"))),
        }
    }
}

/// A generation a strategy asks to have evaluated, and the state that sampled it.
#[derive(Debug, Clone, PartialEq)]
pub struct Asked {
    /// Its members, in population order.
    pub offspring: Vec<Offspring>,
    /// The state to store with it.
    pub state: StrategyState,
}

/// Generation 0 of a run: `initial_genomes` first, then the strategy's own (ask).
pub fn first_generation(config: &RunConfig) -> Asked {
    let ga_config = &config.ga;
    match config.strategy {
        StrategyConfig::Ga {} | StrategyConfig::Random {} => Asked {
            offspring: ga::initial_population(ga_config, config.seed, &config.initial_genomes),
            state: StrategyState::Stateless,
        },
        // The first population is the GA's uniform one (after the elite places); DE learns it when told.
        StrategyConfig::De { .. } | StrategyConfig::Jade { .. } => Asked {
            offspring: ga::initial_population(ga_config, config.seed, &config.initial_genomes),
            state: StrategyState::De(Box::default()),
        },
        // Generation 0 is the GA's uniform one; NSGA-II has no survivors until it is told.
        StrategyConfig::Nsga2 { .. } => Asked {
            offspring: ga::initial_population(ga_config, config.seed, &config.initial_genomes),
            state: StrategyState::Nsga2(Box::default()),
        },
        StrategyConfig::Cmaes { sigma0, .. } => {
            let elites = ga_config.elites as usize;
            // The elite places of generation 0 hold the initial genomes, or uniform draws (the GA's).
            let mut offspring = ga::initial_population(ga_config, config.seed, &config.initial_genomes);
            offspring.truncate(elites);
            let mut state = cmaes::CmaState::new([0.5; N], sigma0);
            offspring.extend(sampled(&mut state, ga_config.population as usize - elites, config.seed, 0));
            Asked { offspring, state: StrategyState::Cmaes(Box::new(state)) }
        }
    }
}

/// Tells the strategy how generation `generation − 1` did (`previous`, in population order, with the
/// `state` that sampled it) and asks for generation `generation`.
pub fn next_generation(
    config: &RunConfig,
    generation: u32,
    previous: &[Parent],
    state: &StrategyState,
) -> Result<Asked> {
    let ga_config = &config.ga;
    let elites = (ga_config.elites as usize).min(previous.len());
    let population = ga_config.population as usize;
    Ok(match (config.strategy, state) {
        (StrategyConfig::Ga {}, _) => Asked {
            offspring: ga::next_generation(ga_config, config.seed, generation, previous),
            state: StrategyState::Stateless,
        },
        (StrategyConfig::Random {}, _) => {
            let mut offspring = best_so_far(previous, elites);
            let mut rng = SimRng::new(derive_indexed_seed(config.seed, "random", u64::from(generation)));
            offspring.extend((elites..population).map(|_| Offspring {
                genome: Genome::from_array(ga::uniform_genes(&mut rng)).repaired(),
                operator: Operator::Random,
                parents: Vec::new(),
            }));
            Asked { offspring, state: StrategyState::Stateless }
        }
        (StrategyConfig::Cmaes { sigma0, ipop, tol_fun, tol_x }, StrategyState::Cmaes(state)) => {
            let slots = population - ga_config.elites as usize;
            // The candidates are the members after the elite places; told minus the fitness (lower
            // better), as the genomes were evaluated (repaired into the box).
            let candidates: Vec<([f64; N], f64)> =
                previous[elites..].iter().map(|p| (point_of(&p.genome), -p.fitness)).collect();
            let mut state = state.as_ref().clone();
            let rule = ipop.then_some(cmaes::RestartRule { sigma0, tol_fun, tol_x });
            state.tell_generation(slots, &candidates, rule, config.seed);
            let mut offspring = best_so_far(previous, elites);
            offspring.extend(sampled(&mut state, slots, config.seed, generation));
            Asked { offspring, state: StrategyState::Cmaes(Box::new(state)) }
        }
        (StrategyConfig::De { f, cr }, StrategyState::De(state)) => {
            differential(de::Variant::RandOneBin { f, cr }, state, config, generation, previous)
        }
        (StrategyConfig::Jade { c, p }, StrategyState::De(state)) => {
            differential(de::Variant::Jade { c, p }, state, config, generation, previous)
        }
        (StrategyConfig::Nsga2 { objectives, eta_c, eta_m }, StrategyState::Nsga2(state)) => {
            let settings = nsga2::Settings { objectives, eta_c, eta_m };
            let mut state = state.as_ref().clone();
            let mut offspring = best_so_far(previous, elites);
            offspring.extend(state.tell_and_ask(&settings, previous, population - elites, config.seed, generation));
            Asked { offspring, state: StrategyState::Nsga2(Box::new(state)) }
        }
        (strategy, _) => {
            return Err(CoordinatorError::Corrupt(format!(
                "generation {} of a {} run has no stored state of its strategy (strategy_states)",
                generation - 1,
                strategy.name()
            )));
        }
    })
}

/// Differential evolution's next generation: the elites, then the trials of its population.
fn differential(
    variant: de::Variant,
    state: &de::DeState,
    config: &RunConfig,
    generation: u32,
    previous: &[Parent],
) -> Asked {
    let ga_config = &config.ga;
    let elites = (ga_config.elites as usize).min(previous.len());
    let mut state = state.clone();
    let mut offspring = best_so_far(previous, elites);
    offspring.extend(state.tell_and_ask(variant, &previous[elites..], config.seed, generation));
    Asked { offspring, state: StrategyState::De(Box::new(state)) }
}

/// The told generation's members (indices into `told`) in the order the run's strategy values them,
/// best first: by fitness for the single-objective strategies ([`fitness_order`]); for NSGA-II by front
/// under its constrained domination on its objectives, then larger crowding distance, then population
/// order. So the few best that verification confirms and validation chooses among are the fittest — or
/// the front.
pub fn valued_order(config: &RunConfig, told: &[Parent]) -> Vec<usize> {
    match fronts(config, told) {
        Some(ranks) => {
            let mut order: Vec<usize> = (0..told.len()).collect();
            order.sort_by(|&a, &b| ranks[a].0.cmp(&ranks[b].0).then(ranks[b].1.total_cmp(&ranks[a].1)).then(a.cmp(&b)));
            order
        }
        None => fitness_order(told),
    }
}

/// The first `count` members of [`valued_order`] with distinct genes (elites and unvaried copies repeat
/// genes, which score identically): the few best a run races, verifies and validates.
pub fn best_distinct(config: &RunConfig, told: &[Parent], count: usize) -> Vec<usize> {
    let mut seen = std::collections::HashSet::new();
    valued_order(config, told)
        .into_iter()
        .filter(|&i| seen.insert(told[i].genome.to_array().map(f64::to_bits)))
        .take(count)
        .collect()
}

/// For a multi-objective run (NSGA-II), each told member's front and crowding distance in its generation
/// under the run's objectives and constrained domination (the share of its scenarios aborted); `None` for
/// the single-objective strategies.
pub fn fronts(config: &RunConfig, told: &[Parent]) -> Option<Vec<(u32, f64)>> {
    let StrategyConfig::Nsga2 { objectives, .. } = config.strategy else { return None };
    let points: Vec<Vec<f64>> = told.iter().map(|p| objectives.minimised(&p.means)).collect();
    let violations: Vec<f64> = told.iter().map(|p| p.aborted).collect();
    let (rank, crowding) = pareto::rank_and_crowding(&points, &violations);
    Some(rank.into_iter().zip(crowding).collect())
}

/// The told generation's members by fitness, best first, ties in population order (as the GA ranks).
pub fn fitness_order(told: &[Parent]) -> Vec<usize> {
    let mut order: Vec<usize> = (0..told.len()).collect();
    order.sort_by(|&a, &b| told[b].fitness.total_cmp(&told[a].fitness).then(a.cmp(&b)));
    order
}

/// The `count` best of `previous` by fitness, copied unchanged.
fn best_so_far(previous: &[Parent], count: usize) -> Vec<Offspring> {
    fitness_order(previous)[..count]
        .iter()
        .map(|&i| Offspring { genome: previous[i].genome, operator: Operator::Elite, parents: vec![previous[i].id] })
        .collect()
}

/// A generation's `slots` genomes sampled from CMA-ES's distribution (all λ of an iteration, or, after
/// IPOP restarts, its share of them).
fn sampled(
    state: &mut cmaes::CmaState,
    slots: usize,
    seed: u64,
    generation: u32,
) -> impl Iterator<Item = Offspring> + use<> {
    let constants = cmaes::Constants::new(state.lambda(slots));
    let points = state.ask(&constants, slots, &mut cmaes::rng(seed, generation));
    points.into_iter().map(|u| Offspring { genome: genome_of(&u), operator: Operator::Sampled, parents: Vec::new() })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::campaign::CampaignSpec;
    use crate::model::GenomeId;

    fn config(strategy: StrategyConfig) -> RunConfig {
        let mut spec = CampaignSpec { strategy, ..CampaignSpec::default() };
        spec.seeds = vec![4];
        spec.ga.population = 12;
        spec.expand().expect("valid").remove(0)
    }

    /// A smooth landscape: closeness to a point inside the box.
    fn evaluated(offspring: &[Offspring], generation: u32) -> Vec<Parent> {
        offspring
            .iter()
            .enumerate()
            .map(|(i, o)| Parent {
                id: GenomeId::new(crate::model::RunId(1), generation, i as u32),
                genome: o.genome,
                fitness: 10.0 - point_of(&o.genome).iter().map(|u| (u - 0.3) * (u - 0.3)).sum::<f64>(),
                means: [0.0, point_of(&o.genome)[0], point_of(&o.genome)[1], 0.0, 0.0, 0.0],
                aborted: 0.0,
            })
            .collect()
    }

    #[test]
    fn a_genome_and_its_point_correspond_inside_the_box() {
        let u = [0.25, 0.5, 0.75, 0.1, 0.4, 0.2, 0.9, 0.3, 0.6];
        let genome = genome_of(&u);
        let back = point_of(&genome);
        assert!(genome.validate().is_ok());
        assert!(genome_of(&[2.0; N]).validate().is_ok(), "outside the cube is repaired");
        for (a, b) in u.iter().zip(back) {
            assert!((a - b).abs() < 1e-12, "{a} {b}");
        }
    }

    #[test]
    fn every_strategy_is_deterministic_keeps_its_elites_and_stays_in_the_box() {
        for strategy in [
            StrategyConfig::Ga {},
            StrategyConfig::Random {},
            StrategyConfig::named("cmaes").expect("cmaes"),
            StrategyConfig::De { f: 0.5, cr: 0.9 },
            StrategyConfig::Jade { c: 0.1, p: 0.05 },
            StrategyConfig::named("nsga2").expect("nsga2"),
        ] {
            let config = config(strategy);
            let first = first_generation(&config);
            assert_eq!(first, first_generation(&config), "{strategy:?}");
            let mut asked = first;
            for generation in 1..6 {
                let previous = evaluated(&asked.offspring, generation - 1);
                let next = next_generation(&config, generation, &previous, &asked.state).expect("next");
                assert_eq!(next, next_generation(&config, generation, &previous, &asked.state).expect("again"));
                assert_eq!(next.offspring.len(), 12);
                let best = previous.iter().max_by(|a, b| a.fitness.total_cmp(&b.fitness)).expect("best");
                assert_eq!(next.offspring[0].genome, best.genome, "{strategy:?}: the elite is the best so far");
                assert!(next.offspring.iter().all(|o| o.genome.validate().is_ok()));
                let stored = StrategyState::from_stored(next.state.to_stored().as_deref()).expect("stored");
                assert_eq!(stored, next.state, "the state survives storage exactly");
                asked = next;
            }
        }
    }

    #[test]
    fn cmaes_approaches_the_optimum_of_a_smooth_landscape_and_random_search_does_not_use_it() {
        let best_after = |strategy| {
            let config = config(strategy);
            let mut asked = first_generation(&config);
            let mut best = f64::MIN;
            for generation in 1..40 {
                let previous = evaluated(&asked.offspring, generation - 1);
                best = previous.iter().map(|p| p.fitness).fold(best, f64::max);
                asked = next_generation(&config, generation, &previous, &asked.state).expect("next");
            }
            best
        };
        let cma = best_after(StrategyConfig::named("cmaes").expect("cmaes"));
        let random = best_after(StrategyConfig::Random {});
        assert!(cma > 10.0 - 2e-3, "CMA-ES closes in on the optimum: {cma}");
        assert!(cma > random, "and beats random search: {cma} against {random}");
    }
}
