//! Differential evolution over the genes scaled to the unit cube, in two variants:
//!
//! * DE/rand/1/bin (Storn & Price, "Differential Evolution – A Simple and Efficient Heuristic for Global
//!   Optimization over Continuous Spaces", J. Global Optimization 11, 1997): the mutant of target i is
//!   x_r1 + F·(x_r2 − x_r3) for distinct r1, r2, r3 ≠ i, crossed binomially with the target (each
//!   coordinate from the mutant with probability CR, one coordinate always), and the trial replaces its
//!   target when it is at least as fit;
//! * JADE (Zhang & Sanderson, "JADE: Adaptive Differential Evolution with Optional External Archive",
//!   IEEE TEC 13(5), 2009): DE/current-to-pbest/1/bin with an archive — the mutant is
//!   x_i + F_i·(x_pbest − x_i) + F_i·(x_r1 − x̃_r2), x_pbest one of the best ⌈p·NP⌉, x̃_r2 drawn from the
//!   population and the archive of replaced targets — with F_i ~ Cauchy(μ_F, 0.1) and CR_i ~ N(μ_CR, 0.1)
//!   per trial, and μ_F, μ_CR moved by c towards the Lehmer mean of the successful F_i and the arithmetic
//!   mean of the successful CR_i. A trial replaces its target only when strictly fitter.
//!
//! A mutant coordinate outside [0, 1] is set halfway between its target's and the bound it crossed, as
//! JADE does (for both variants). The trial evaluated is the repaired genome, and the population holds
//! the repaired point (what was evaluated is what survives). A trial's lineage names its target and its
//! base (x_r1, or x_pbest for JADE). Pure: all randomness comes from
//! `derive_indexed_seed(seed, "de", generation)`, and the population, archive and means are the state
//! stored with each generation.

use evoadapt_sim::rng::{SimRng, derive_indexed_seed};
use serde::{Deserialize, Serialize};

use super::{N, genome_of, point_of};
use crate::ga::{Offspring, Operator, Parent};
use crate::model::GenomeId;

/// Which differential evolution.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Variant {
    /// DE/rand/1/bin with fixed F and CR.
    RandOneBin {
        /// The differential weight F.
        f: f64,
        /// The crossover probability CR.
        cr: f64,
    },
    /// JADE with archive.
    Jade {
        /// The adaptation rate c of μ_F and μ_CR (the paper's 0.1).
        c: f64,
        /// The greedy share p of the population x_pbest is drawn from (the paper's 0.05).
        p: f64,
    },
}

/// A member of the population: its point, its fitness (higher better) and its genome's id.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Member {
    /// Its point in the unit cube.
    pub point: [f64; N],
    /// Its training fitness.
    pub fitness: f64,
    /// The genome it was evaluated as.
    pub id: GenomeId,
}

/// What DE carries between generations.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DeState {
    /// The population (empty until generation 0 has been told: its members are the first trials).
    pub population: Vec<Member>,
    /// JADE's archive of replaced targets' points (at most NP).
    pub archive: Vec<[f64; N]>,
    /// JADE's μ_F.
    pub mean_f: f64,
    /// JADE's μ_CR.
    pub mean_cr: f64,
    /// The (F, CR) each trial of the asked generation was made with, in trial order.
    pub asked: Vec<(f64, f64)>,
}

impl DeState {
    /// Before generation 0 is told.
    pub fn new() -> DeState {
        DeState { population: Vec::new(), archive: Vec::new(), mean_f: 0.5, mean_cr: 0.5, asked: Vec::new() }
    }

    /// Tells the evaluated trials (in trial order: the generation's members after the elite places) and
    /// asks for the next NP trials, with their parents.
    pub fn tell_and_ask(&mut self, variant: Variant, trials: &[Parent], seed: u64, generation: u32) -> Vec<Offspring> {
        let mut rng = SimRng::new(derive_indexed_seed(seed, "de", u64::from(generation)));
        let members: Vec<Member> =
            trials.iter().map(|t| Member { point: point_of(&t.genome), fitness: t.fitness, id: t.id }).collect();
        if self.population.is_empty() {
            self.population = members;
        } else {
            self.select(variant, members, &mut rng);
        }
        let np = self.population.len();
        let mut ranked: Vec<usize> = (0..np).collect();
        ranked.sort_by(|&a, &b| self.population[b].fitness.total_cmp(&self.population[a].fitness).then(a.cmp(&b)));
        self.asked.clear();
        (0..np)
            .map(|i| {
                let target = &self.population[i];
                let (f, cr) = match variant {
                    Variant::RandOneBin { f, cr } => (f, cr),
                    Variant::Jade { .. } => (cauchy_f(self.mean_f, &mut rng), normal_cr(self.mean_cr, &mut rng)),
                };
                let (mutant, base): ([f64; N], GenomeId) = match variant {
                    Variant::RandOneBin { .. } => {
                        let [r1, r2, r3] = distinct(np, i, &mut rng);
                        let (a, b, c) = (&self.population[r1], &self.population[r2], &self.population[r3]);
                        (std::array::from_fn(|j| a.point[j] + f * (b.point[j] - c.point[j])), a.id)
                    }
                    Variant::Jade { p, .. } => {
                        let greedy = ((p * np as f64).ceil() as usize).clamp(1, np);
                        let best = &self.population[ranked[rng.index(greedy)]];
                        let [r1] = distinct(np, i, &mut rng);
                        // x̃_r2 from the population and the archive, neither the target nor r1.
                        let r2 = loop {
                            let k = rng.index(np + self.archive.len());
                            if k != i && k != r1 {
                                break k;
                            }
                        };
                        let other = if r2 < np { self.population[r2].point } else { self.archive[r2 - np] };
                        let x = &target.point;
                        let r1 = &self.population[r1].point;
                        (std::array::from_fn(|j| x[j] + f * (best.point[j] - x[j]) + f * (r1[j] - other[j])), best.id)
                    }
                };
                let always = rng.index(N);
                let trial: [f64; N] = std::array::from_fn(|j| {
                    let from_mutant = j == always || rng.uniform() < cr;
                    if !from_mutant {
                        target.point[j]
                    } else if mutant[j] < 0.0 {
                        target.point[j] / 2.0
                    } else if mutant[j] > 1.0 {
                        (target.point[j] + 1.0) / 2.0
                    } else {
                        mutant[j]
                    }
                });
                self.asked.push((f, cr));
                let parents = if base == target.id { vec![target.id] } else { vec![target.id, base] };
                Offspring { genome: genome_of(&trial), operator: Operator::Differential, parents }
            })
            .collect()
    }

    /// One-to-one survivor selection, and JADE's adaptation from the successful trials.
    fn select(&mut self, variant: Variant, trials: Vec<Member>, rng: &mut SimRng) {
        let (mut successful_f, mut successful_cr) = (Vec::new(), Vec::new());
        for (i, trial) in trials.into_iter().enumerate() {
            let Some(target) = self.population.get(i) else { break };
            let replaces = match variant {
                Variant::RandOneBin { .. } => trial.fitness >= target.fitness,
                Variant::Jade { .. } => trial.fitness > target.fitness,
            };
            if !replaces {
                continue;
            }
            if let (Variant::Jade { .. }, Some(&(f, cr))) = (variant, self.asked.get(i)) {
                successful_f.push(f);
                successful_cr.push(cr);
                self.archive.push(target.point);
            }
            self.population[i] = trial;
        }
        if let Variant::Jade { c, .. } = variant {
            let np = self.population.len();
            while self.archive.len() > np {
                let k = rng.index(self.archive.len());
                self.archive.swap_remove(k);
            }
            if !successful_f.is_empty() {
                let lehmer = successful_f.iter().map(|f| f * f).sum::<f64>() / successful_f.iter().sum::<f64>();
                let mean = successful_cr.iter().sum::<f64>() / successful_cr.len() as f64;
                self.mean_f = (1.0 - c) * self.mean_f + c * lehmer;
                self.mean_cr = (1.0 - c) * self.mean_cr + c * mean;
            }
        }
    }
}

impl Default for DeState {
    fn default() -> Self {
        DeState::new()
    }
}

/// `K` distinct indices of 0..np, none of them `i` (np > K).
fn distinct<const K: usize>(np: usize, i: usize, rng: &mut SimRng) -> [usize; K] {
    let mut out = [usize::MAX; K];
    for slot in 0..K {
        out[slot] = loop {
            let r = rng.index(np);
            if r != i && !out[..slot].contains(&r) {
                break r;
            }
        };
    }
    out
}

/// JADE's F_i: Cauchy(μ_F, 0.1), drawn again while ≤ 0, at most 1.
fn cauchy_f(mean: f64, rng: &mut SimRng) -> f64 {
    loop {
        let f = mean + 0.1 * (std::f64::consts::PI * (rng.uniform() - 0.5)).tan();
        if f > 0.0 {
            return f.min(1.0);
        }
    }
}

/// JADE's CR_i: N(μ_CR, 0.1) clipped to [0, 1].
fn normal_cr(mean: f64, rng: &mut SimRng) -> f64 {
    (mean + 0.1 * rng.normal()).clamp(0.0, 1.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::RunId;

    fn evaluated(offspring: &[Offspring], generation: u32) -> Vec<Parent> {
        offspring
            .iter()
            .enumerate()
            .map(|(i, o)| Parent {
                id: GenomeId::new(RunId(1), generation, i as u32),
                genome: o.genome,
                fitness: -point_of(&o.genome).iter().map(|u| (u - 0.3) * (u - 0.3)).sum::<f64>(),
                means: [0.0; evoadapt_sim::METRICS],
                aborted: 0.0,
            })
            .collect()
    }

    fn first(np: usize) -> Vec<Offspring> {
        let mut rng = SimRng::new(5);
        (0..np)
            .map(|_| Offspring {
                genome: genome_of(&std::array::from_fn(|_| rng.uniform())),
                operator: Operator::Init,
                parents: vec![],
            })
            .collect()
    }

    #[test]
    fn the_population_only_improves_and_trials_name_their_target_and_base() {
        for variant in [Variant::RandOneBin { f: 0.5, cr: 0.9 }, Variant::Jade { c: 0.1, p: 0.05 }] {
            let mut state = DeState::new();
            let mut trials = first(12);
            let mut best = Vec::new();
            for generation in 1..30 {
                let told = evaluated(&trials, generation - 1);
                trials = state.tell_and_ask(variant, &told, 3, generation);
                assert_eq!(trials.len(), 12);
                for (i, trial) in trials.iter().enumerate() {
                    assert_eq!(trial.parents[0], state.population[i].id, "{variant:?}: parent 1 is the target");
                    assert!(trial.genome.validate().is_ok());
                }
                best.push(state.population.iter().map(|m| m.fitness).fold(f64::MIN, f64::max));
                assert!(state.archive.len() <= 12);
            }
            assert!(best.windows(2).all(|w| w[1] >= w[0]), "{variant:?}: survivors never get worse: {best:?}");
            assert!(best[best.len() - 1] > best[0] / 4.0, "{variant:?} closes in on the optimum: {best:?}");
        }
    }

    #[test]
    fn jade_draws_f_and_cr_within_their_ranges() {
        let mut rng = SimRng::new(1);
        for _ in 0..2000 {
            let f = cauchy_f(0.5, &mut rng);
            assert!(f > 0.0 && f <= 1.0);
            let cr = normal_cr(0.95, &mut rng);
            assert!((0.0..=1.0).contains(&cr));
        }
    }
}
