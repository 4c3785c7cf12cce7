//! NSGA-II (Deb, Pratap, Agarwal and Meyarivan, "A Fast and Elitist Multiobjective Genetic Algorithm:
//! NSGA-II", IEEE TEC 6(2), 2002) over the genes scaled to the unit cube, on the campaign's objectives.
//!
//! Each generation's N offspring (the members after the elite places) are told together with the N
//! survivors that bred them; from that union R (identical genes once: the newest evaluation) the N best
//! by front, then crowding distance (the last front cut by larger distance first, ties in R's order)
//! survive — the paper's (μ + λ) elitism. Fronts are sorted under its constrained domination
//! (Section VI), with the share of a genome's scenarios that aborted as the violation: an adapter that
//! ever leaves the path ranks behind every one that never does, whatever its objectives. The next
//! offspring come from binary tournaments among the survivors as the reference code holds them
//! (`tselect`: entrants taken in turn from random permutations of the survivors; the one that
//! constrained-dominates wins, else the larger crowding distance, else a coin), paired, crossed with
//! probability 0.9 by simulated binary crossover (each coordinate with probability ½,
//! distribution index η_c) and mutated by polynomial mutation (each coordinate with probability 1/n,
//! index η_m) — both in their bounded forms from the authors' reference C code (`realcross`,
//! `real_mutate_ind` of NSGA-II v1.1.6), the parameters of the paper's Section VII. Children are the
//! repaired genomes; their lineage names the parents crossed (or the one copied or mutated).
//!
//! Pure: all randomness comes from `derive_indexed_seed(seed, "nsga2", generation)`, and the survivors
//! are the state stored with each generation.

use evoadapt_sim::rng::{SimRng, derive_indexed_seed};
use serde::{Deserialize, Serialize};

use super::pareto;
use super::{N, genome_of, point_of};
use crate::campaign::Objectives;
use crate::ga::{Offspring, Operator, Parent};
use crate::model::GenomeId;

/// The probability that a pair of parents is crossed (the paper's 0.9).
const CROSSOVER_PROBABILITY: f64 = 0.9;

/// A member of the surviving population.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Survivor {
    /// The genome it was evaluated as.
    pub id: GenomeId,
    /// Its point in the unit cube.
    pub point: [f64; N],
    /// Its objective values, all minimised (a maximised metric negated).
    pub objectives: Vec<f64>,
    /// The share of its scenarios that aborted.
    pub violation: f64,
}

/// What NSGA-II carries between generations: the survivors (empty until generation 0 is told).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct Nsga2State {
    /// The population P_t the next offspring are bred from, in survival order.
    pub survivors: Vec<Survivor>,
}

/// NSGA-II's parameters.
#[derive(Debug, Clone, Copy)]
pub struct Settings {
    /// What it trades off.
    pub objectives: Objectives,
    /// SBX's distribution index.
    pub eta_c: f64,
    /// Polynomial mutation's distribution index.
    pub eta_m: f64,
}

impl Survivor {
    /// A told genome as a member of R.
    pub fn of(parent: &Parent, objectives: &Objectives) -> Survivor {
        Survivor {
            id: parent.id,
            point: point_of(&parent.genome),
            objectives: objectives.minimised(&parent.means),
            violation: parent.aborted,
        }
    }
}

impl Nsga2State {
    /// Tells the evaluated generation `told` (all its members: elites too, since their evaluation is as
    /// good as any), keeps the `count` best of it and the survivors, and asks for `count` offspring.
    pub fn tell_and_ask(
        &mut self,
        settings: &Settings,
        told: &[Parent],
        count: usize,
        seed: u64,
        generation: u32,
    ) -> Vec<Offspring> {
        let mut rng = SimRng::new(derive_indexed_seed(seed, "nsga2", u64::from(generation)));
        // R: the told generation first, so that a genome told again keeps its newest evaluation.
        let mut union: Vec<Survivor> = Vec::with_capacity(told.len() + self.survivors.len());
        let mut seen = std::collections::HashSet::new();
        for member in told.iter().map(|p| Survivor::of(p, &settings.objectives)).chain(self.survivors.drain(..)) {
            if seen.insert(member.point.map(f64::to_bits)) {
                union.push(member);
            }
        }
        let (rank, crowding) = survival_order(&union);
        let mut order: Vec<usize> = (0..union.len()).collect();
        order.sort_by(|&a, &b| rank[a].cmp(&rank[b]).then(crowding[b].total_cmp(&crowding[a])).then(a.cmp(&b)));
        order.truncate(count);
        let crowding: Vec<f64> = order.iter().map(|&i| crowding[i]).collect();
        let mut union: Vec<Option<Survivor>> = union.into_iter().map(Some).collect();
        self.survivors = order.iter().filter_map(|&i| union[i].take()).collect();

        let mut offspring = Vec::with_capacity(count);
        let mut entrants = Vec::new();
        while offspring.len() < count {
            let a = self.tournament(&mut entrants, &crowding, &mut rng);
            let b = self.tournament(&mut entrants, &crowding, &mut rng);
            let (pa, pb) = (&self.survivors[a], &self.survivors[b]);
            // A survivor drawn twice (or two with the same genes) has nothing to cross.
            let crossed = rng.uniform() <= CROSSOVER_PROBABILITY && pa.point != pb.point;
            let (mut first, mut second) = if crossed {
                simulated_binary_crossover(&pa.point, &pb.point, settings.eta_c, &mut rng)
            } else {
                (pa.point, pb.point)
            };
            for (child, own) in [(&mut first, pa), (&mut second, pb)] {
                let mutated = polynomial_mutation(child, settings.eta_m, &mut rng);
                if offspring.len() == count {
                    break;
                }
                let (operator, parents) = match (crossed, mutated) {
                    (true, true) => (Operator::CrossoverMutation, vec![pa.id, pb.id]),
                    (true, false) => (Operator::Crossover, vec![pa.id, pb.id]),
                    (false, true) => (Operator::Mutation, vec![own.id]),
                    (false, false) => (Operator::Copy, vec![own.id]),
                };
                offspring.push(Offspring { genome: genome_of(child), operator, parents });
            }
        }
        offspring
    }

    /// The winner of a binary tournament as the reference code's `tselect` holds it: the entrants are the
    /// next two of a random permutation of the survivors (a new one drawn when it runs out, so each
    /// survivor enters as often as any other), the one that constrained-dominates the other wins, else
    /// the one with the larger crowding distance, else either with probability ½.
    fn tournament(&self, entrants: &mut Vec<usize>, crowding: &[f64], rng: &mut SimRng) -> usize {
        let mut entrant = || {
            if entrants.is_empty() {
                entrants.extend(0..self.survivors.len());
                // Fisher–Yates, drawn from the back (what `pop` takes first).
                for i in (1..entrants.len()).rev() {
                    entrants.swap(i, rng.index(i + 1));
                }
            }
            entrants.pop().unwrap_or(0)
        };
        let (a, b) = (entrant(), entrant());
        let (x, y) = (&self.survivors[a], &self.survivors[b]);
        if pareto::constrained_dominates((&x.objectives, x.violation), (&y.objectives, y.violation)) {
            a
        } else if pareto::constrained_dominates((&y.objectives, y.violation), (&x.objectives, x.violation)) {
            b
        } else if crowding[a] != crowding[b] {
            if crowding[a] > crowding[b] { a } else { b }
        } else if rng.uniform() <= 0.5 {
            a
        } else {
            b
        }
    }
}

/// Each member's front and crowding distance in `union` under constrained domination.
fn survival_order(union: &[Survivor]) -> (Vec<u32>, Vec<f64>) {
    let points: Vec<Vec<f64>> = union.iter().map(|m| m.objectives.clone()).collect();
    let violations: Vec<f64> = union.iter().map(|m| m.violation).collect();
    pareto::rank_and_crowding(&points, &violations)
}

/// Coordinates closer than this are not crossed (the reference code's EPS).
const SAME_COORDINATE: f64 = 1e-14;

/// Bounded simulated binary crossover on [0, 1]ⁿ (Deb and Agrawal 1995, as the NSGA-II reference code
/// `realcross` applies it): each coordinate with probability ½, the two children's values spread around
/// the parents' by a polynomial distribution of index `eta` truncated at the bounds, and swapped with
/// probability ½.
fn simulated_binary_crossover(a: &[f64; N], b: &[f64; N], eta: f64, rng: &mut SimRng) -> ([f64; N], [f64; N]) {
    let (mut first, mut second) = (*a, *b);
    let spread = |beta: f64, u: f64| {
        let alpha = 2.0 - beta.powf(-(eta + 1.0));
        if u <= 1.0 / alpha {
            (u * alpha).powf(1.0 / (eta + 1.0))
        } else {
            (1.0 / (2.0 - u * alpha)).powf(1.0 / (eta + 1.0))
        }
    };
    for j in 0..N {
        if rng.uniform() > 0.5 || (a[j] - b[j]).abs() <= SAME_COORDINATE {
            continue;
        }
        let (y1, y2) = (a[j].min(b[j]), a[j].max(b[j]));
        let u = rng.uniform();
        let low = 0.5 * ((y1 + y2) - spread(1.0 + 2.0 * y1 / (y2 - y1), u) * (y2 - y1));
        let high = 0.5 * ((y1 + y2) + spread(1.0 + 2.0 * (1.0 - y2) / (y2 - y1), u) * (y2 - y1));
        let (low, high) = (low.clamp(0.0, 1.0), high.clamp(0.0, 1.0));
        if rng.uniform() <= 0.5 {
            (first[j], second[j]) = (high, low);
        } else {
            (first[j], second[j]) = (low, high);
        }
    }
    (first, second)
}

/// Bounded polynomial mutation on [0, 1]ⁿ (Deb and Goyal 1996, as the NSGA-II reference code
/// `real_mutate_ind` applies it): each coordinate with probability 1/n moved by a polynomial
/// distribution of index `eta` that shrinks towards the nearer bound. Whether anything moved.
fn polynomial_mutation(point: &mut [f64; N], eta: f64, rng: &mut SimRng) -> bool {
    let power = 1.0 / (eta + 1.0);
    let mut mutated = false;
    for y in point.iter_mut() {
        if rng.uniform() > 1.0 / N as f64 {
            continue;
        }
        let u = rng.uniform();
        let delta = if u <= 0.5 {
            let xy = 1.0 - *y;
            (2.0 * u + (1.0 - 2.0 * u) * xy.powf(eta + 1.0)).powf(power) - 1.0
        } else {
            let xy = *y;
            1.0 - (2.0 * (1.0 - u) + 2.0 * (u - 0.5) * xy.powf(eta + 1.0)).powf(power)
        };
        *y = (*y + delta).clamp(0.0, 1.0);
        mutated = true;
    }
    mutated
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::RunId;

    fn settings() -> Settings {
        Settings { objectives: Objectives::default(), eta_c: 20.0, eta_m: 20.0 }
    }

    /// A two-objective landscape with a known front: distance grows with gene 0, cross-track with gene 0
    /// and every other gene's distance from 0.5, so the front is gene 0 anywhere and the rest at 0.5;
    /// genes 1 above 0.9 abort.
    fn told(offspring: &[Offspring], generation: u32) -> Vec<Parent> {
        offspring
            .iter()
            .enumerate()
            .map(|(i, o)| {
                let u = point_of(&o.genome);
                let off: f64 = u[1..].iter().map(|x| (x - 0.5) * (x - 0.5)).sum();
                Parent {
                    id: GenomeId::new(RunId(1), generation, i as u32),
                    genome: o.genome,
                    fitness: u[0],
                    means: [u[0], u[0], u[0] * u[0] + off, 0.0, 0.0, 0.0],
                    aborted: if u[1] > 0.9 { 0.5 } else { 0.0 },
                }
            })
            .collect()
    }

    #[test]
    fn crossover_and_mutation_stay_in_the_cube_and_spread_around_the_parents() {
        let mut rng = SimRng::new(3);
        for _ in 0..2000 {
            let a: [f64; N] = std::array::from_fn(|_| rng.uniform());
            let b: [f64; N] = std::array::from_fn(|_| rng.uniform());
            let (c, d) = simulated_binary_crossover(&a, &b, 20.0, &mut rng);
            for j in 0..N {
                assert!((0.0..=1.0).contains(&c[j]) && (0.0..=1.0).contains(&d[j]));
                // A coordinate is the parents' or spread to either side of their midpoint.
                let mid = (a[j] + b[j]) / 2.0;
                let kept = (c[j], d[j]) == (a[j], b[j]);
                assert!(
                    kept || (c[j].min(d[j]) <= mid && mid <= c[j].max(d[j])),
                    "{} {} → {} {}",
                    a[j],
                    b[j],
                    c[j],
                    d[j]
                );
            }
            let mut m = a;
            polynomial_mutation(&mut m, 20.0, &mut rng);
            assert!(m.iter().all(|x| (0.0..=1.0).contains(x)));
        }
    }

    #[test]
    fn survivors_approach_the_known_front_and_the_feasible_region() {
        let mut rng = SimRng::new(11);
        let first: Vec<Offspring> = (0..40)
            .map(|_| Offspring {
                genome: genome_of(&std::array::from_fn(|_| rng.uniform())),
                operator: Operator::Init,
                parents: Vec::new(),
            })
            .collect();
        let spread_from_front = |state: &Nsga2State| -> f64 {
            state.survivors.iter().map(|s| s.point[1..].iter().map(|x| (x - 0.5).abs()).sum::<f64>()).sum::<f64>()
                / state.survivors.len() as f64
        };
        let mut state = Nsga2State::default();
        let mut offspring = state.tell_and_ask(&settings(), &told(&first, 0), 40, 9, 1);
        let early = spread_from_front(&state);
        for generation in 1..40 {
            let again = state.clone().tell_and_ask(&settings(), &told(&offspring, generation), 40, 9, generation + 1);
            offspring = state.tell_and_ask(&settings(), &told(&offspring, generation), 40, 9, generation + 1);
            assert_eq!(again, offspring, "deterministic");
            assert_eq!(offspring.len(), 40);
            assert!(offspring.iter().all(|o| o.genome.validate().is_ok() && !o.parents.is_empty()));
        }
        let late = spread_from_front(&state);
        assert!(late < early / 4.0, "the survivors close in on the front: {early} → {late}");
        assert!(state.survivors.iter().all(|s| s.violation == 0.0), "and none of them aborts");
        // The front is spread out along gene 0, not collapsed onto one end.
        let (low, high) = state
            .survivors
            .iter()
            .fold((f64::MAX, f64::MIN), |(low, high), s| (low.min(s.point[0]), high.max(s.point[0])));
        assert!(high - low > 0.8, "gene 0 spans {low}..{high}");
    }
}
