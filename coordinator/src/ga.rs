//! The genetic algorithm, as pure functions of (configuration, run seed, generation, previous population).
//!
//! Generation 0 is drawn uniformly inside Table I's bounds and repaired. Each later generation copies the
//! `elites` best individuals unchanged, then fills the rest as DEAP's `varAnd` does: select parents, pair
//! them, cross each pair with probability `crossover_rate`, mutate each gene with probability
//! `mutation_rate`, repair. All randomness of generation `g` comes from
//! `derive_indexed_seed(run_seed, "ga", g)`, so a generation is reproducible from the database alone, on
//! any machine and after any interruption.

use evoadapt_sim::rng::{SimRng, derive_indexed_seed};
use evoadapt_sim::{GENE_BOUNDS, Genome};

use crate::campaign::{CrossoverKind, GaConfig, MutationKind, Selection};
use crate::model::GenomeId;

/// How an individual came to be.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Operator {
    /// Drawn at random in generation 0.
    Init,
    /// Given by the user for generation 0.
    Seeded,
    /// Copied unchanged as one of the best of its parents' generation.
    Elite,
    /// A selected parent, copied without variation.
    Copy,
    /// Crossover of two selected parents.
    Crossover,
    /// Mutation of one selected parent.
    Mutation,
    /// Crossover, then mutation.
    CrossoverMutation,
    /// Drawn uniformly in the gene box by random search.
    Random,
    /// Sampled from CMA-ES's distribution, stored with its generation (`strategy_states`).
    Sampled,
    /// A differential-evolution trial: parent 1 its target, parent 2 its base vector.
    Differential,
}

impl Operator {
    /// The name stored in the database.
    pub fn name(self) -> &'static str {
        match self {
            Operator::Init => "init",
            Operator::Seeded => "seeded",
            Operator::Elite => "elite",
            Operator::Copy => "copy",
            Operator::Crossover => "crossover",
            Operator::Mutation => "mutation",
            Operator::CrossoverMutation => "crossover+mutation",
            Operator::Random => "random",
            Operator::Sampled => "sampled",
            Operator::Differential => "differential",
        }
    }
}

/// An evaluated member of the previous generation.
#[derive(Debug, Clone, PartialEq)]
pub struct Parent {
    /// Its id.
    pub id: GenomeId,
    /// Its genes.
    pub genome: Genome,
    /// Its fitness: the run's aggregate of its scenarios' fitnesses.
    pub fitness: f64,
    /// The mean over its scenarios of each metric, in [`evoadapt_sim::METRIC_NAMES`] order (what a
    /// multi-objective search trades off).
    pub means: [f64; evoadapt_sim::METRIC_NAMES.len()],
    /// The share of its scenarios on which it was aborted.
    pub aborted: f64,
}

/// A member of the next generation.
#[derive(Debug, Clone, PartialEq)]
pub struct Offspring {
    /// Its genes, repaired.
    pub genome: Genome,
    /// How it was made.
    pub operator: Operator,
    /// Ids of the parents it came from (none for `Init`).
    pub parents: Vec<GenomeId>,
}

/// Genes drawn uniformly inside Table I's bounds, in canonical order (not yet repaired).
pub fn uniform_genes(rng: &mut SimRng) -> [f64; 9] {
    std::array::from_fn(|i| rng.uniform_in(GENE_BOUNDS[i].0, GENE_BOUNDS[i].1))
}

/// Generation 0: the `seeded` genomes first, the rest uniform inside the bounds, repaired.
pub fn initial_population(config: &GaConfig, run_seed: u64, seeded: &[Genome]) -> Vec<Offspring> {
    let mut rng = SimRng::new(derive_indexed_seed(run_seed, "ga", 0));
    (0..config.population as usize)
        .map(|slot| {
            // Draw for every slot, seeded or not, so seeding changes nothing about the random individuals.
            let genes = uniform_genes(&mut rng);
            match seeded.get(slot) {
                Some(genome) => Offspring { genome: genome.repaired(), operator: Operator::Seeded, parents: vec![] },
                None => Offspring {
                    genome: Genome::from_array(genes).repaired(),
                    operator: Operator::Init,
                    parents: vec![],
                },
            }
        })
        .collect()
}

/// Generation `generation` (≥ 1) from the evaluated previous generation, in population order.
pub fn next_generation(config: &GaConfig, run_seed: u64, generation: u32, previous: &[Parent]) -> Vec<Offspring> {
    let mut rng = SimRng::new(derive_indexed_seed(run_seed, "ga", u64::from(generation)));
    let n = config.population as usize;
    let mut ranked: Vec<usize> = (0..previous.len()).collect();
    // Best first; ties keep population order, so the ranking is total and deterministic.
    ranked.sort_by(|&a, &b| previous[b].fitness.total_cmp(&previous[a].fitness).then(a.cmp(&b)));
    let elites = (config.elites as usize).min(n).min(previous.len());
    let mut out: Vec<Offspring> = ranked[..elites]
        .iter()
        .map(|&i| Offspring { genome: previous[i].genome, operator: Operator::Elite, parents: vec![previous[i].id] })
        .collect();

    let selected: Vec<usize> = (0..n - elites).map(|_| select(config, previous, &mut rng)).collect();
    for pair in selected.chunks(2) {
        let (a, b) = (pair[0], pair.get(1).copied());
        // Variation works on the genes as an array in canonical order.
        let genes = |i: usize| previous[i].genome.to_array();
        let mut children = vec![(genes(a), vec![previous[a].id], false)];
        if let Some(b) = b {
            children.push((genes(b), vec![previous[b].id], false));
            if rng.chance(config.crossover_rate) {
                let (x, y) = crossover(config.crossover, &genes(a), &genes(b), &mut rng);
                // A genome crossed with itself (selected twice) has one parent, not the same one twice.
                let parents = if previous[a].id == previous[b].id {
                    vec![previous[a].id]
                } else {
                    vec![previous[a].id, previous[b].id]
                };
                children = vec![(x, parents.clone(), true), (y, parents, true)];
            }
        }
        for (mut genes, parents, crossed) in children {
            let mutated = mutate(config, &mut genes, &mut rng);
            let operator = match (crossed, mutated) {
                (false, false) => Operator::Copy,
                (true, false) => Operator::Crossover,
                (false, true) => Operator::Mutation,
                (true, true) => Operator::CrossoverMutation,
            };
            out.push(Offspring { genome: Genome::from_array(genes).repaired(), operator, parents });
        }
    }
    out.truncate(n);
    out
}

fn select(config: &GaConfig, population: &[Parent], rng: &mut SimRng) -> usize {
    match config.selection {
        Selection::Tournament => {
            let mut best = rng.index(population.len());
            for _ in 1..config.tournament_size {
                let contender = rng.index(population.len());
                if population[contender].fitness > population[best].fitness {
                    best = contender;
                }
            }
            best
        }
        Selection::Roulette => {
            let total: f64 = population.iter().map(|p| p.fitness.max(0.0)).sum();
            if total <= 0.0 {
                return rng.index(population.len());
            }
            let mut target = rng.uniform() * total;
            for (i, p) in population.iter().enumerate() {
                target -= p.fitness.max(0.0);
                if target < 0.0 {
                    return i;
                }
            }
            population.len() - 1
        }
    }
}

fn crossover(kind: CrossoverKind, a: &[f64; 9], b: &[f64; 9], rng: &mut SimRng) -> ([f64; 9], [f64; 9]) {
    let mut x = *a;
    let mut y = *b;
    match kind {
        CrossoverKind::Uniform => {
            for i in 0..9 {
                if rng.chance(0.5) {
                    std::mem::swap(&mut x[i], &mut y[i]);
                }
            }
        }
        CrossoverKind::OnePoint => {
            let cut = 1 + rng.index(8);
            for i in cut..9 {
                std::mem::swap(&mut x[i], &mut y[i]);
            }
        }
        CrossoverKind::Blend => {
            for i in 0..9 {
                let w = rng.uniform();
                x[i] = w * a[i] + (1.0 - w) * b[i];
                y[i] = (1.0 - w) * a[i] + w * b[i];
            }
        }
    }
    (x, y)
}

/// Mutates `genes` in place; returns whether any gene changed.
fn mutate(config: &GaConfig, genes: &mut [f64; 9], rng: &mut SimRng) -> bool {
    let mut mutated = false;
    for (gene, (min, max)) in genes.iter_mut().zip(GENE_BOUNDS) {
        if rng.chance(config.mutation_rate) {
            *gene = match config.mutation {
                MutationKind::Gaussian => *gene + config.mutation_sigma_fraction * (max - min) * rng.normal(),
                MutationKind::Uniform => rng.uniform_in(min, max),
            };
            mutated = true;
        }
    }
    mutated
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn evaluated(offspring: &[Offspring]) -> Vec<Parent> {
        offspring
            .iter()
            .enumerate()
            .map(|(i, o)| Parent {
                id: GenomeId(i as i64 + 1),
                genome: o.genome,
                fitness: o.genome.w_v * 10.0 + i as f64 * 0.01,
                means: [0.0; evoadapt_sim::METRICS],
                aborted: 0.0,
            })
            .collect()
    }

    #[test]
    fn generations_are_reproducible_and_valid() {
        let config = GaConfig { population: 20, ..GaConfig::default() };
        let g0 = initial_population(&config, 7, &[]);
        assert_eq!(g0, initial_population(&config, 7, &[]));
        assert_ne!(g0, initial_population(&config, 8, &[]));
        let g1 = next_generation(&config, 7, 1, &evaluated(&g0));
        assert_eq!(g1, next_generation(&config, 7, 1, &evaluated(&g0)));
        assert_eq!(g1.len(), 20);
        assert_eq!(g1[0].operator, Operator::Elite);
        let best = evaluated(&g0).into_iter().max_by(|a, b| a.fitness.total_cmp(&b.fitness)).expect("non-empty");
        assert_eq!(g1[0].genome, best.genome, "the elite is the best");
    }

    proptest! {
        #[test]
        fn offspring_are_always_valid(seed in any::<u64>(), population in 2u32..30, mutation_rate in 0.0f64..1.0, crossover_rate in 0.0f64..1.0, kind in 0usize..3) {
            let config = GaConfig {
                population,
                mutation_rate,
                crossover_rate,
                crossover: [CrossoverKind::Uniform, CrossoverKind::OnePoint, CrossoverKind::Blend][kind],
                mutation: if kind == 1 { MutationKind::Uniform } else { MutationKind::Gaussian },
                ..GaConfig::default()
            };
            let g0 = initial_population(&config, seed, &[]);
            let g1 = next_generation(&config, seed, 1, &evaluated(&g0));
            prop_assert_eq!(g1.len(), population as usize);
            for o in g0.iter().chain(&g1) {
                prop_assert!(o.genome.validate().is_ok());
                prop_assert!(o.parents.len() < 2 || o.parents[0] != o.parents[1], "a parent is listed once");
            }
        }
    }
}
