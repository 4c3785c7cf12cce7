//! Racing ([`crate::campaign::RacingPolicy`]): which genomes of a generation are evaluated on extra noise
//! seeds before its fitnesses decide anything.
//!
//! The raced set is a pure function of the generation's results: start with nobody raced; while the
//! best `top` distinct genomes as the strategy values them, or the `ga.elites` fittest, include one that
//! is not raced, race it (and every genome with the same genes) and look again once their extra results
//! are in. So it depends only on the K results of every genome and the extra results of the genomes it
//! raced — never on when results arrived, which workers sent them or whether the coordinator was
//! restarted on the way — and a corrected result settles it again from the start. Known extra results of
//! genomes it does not race (copies of a raced parent) are kept aside and count only once it races them.

use std::collections::HashSet;

use crate::scheduler::state::RunState;
use crate::strategy;

/// The genomes (by position) the complete generation `run` races as far as its known results go: either
/// settled (every raced genome's results are in, and the best are all raced), or the set whose extra
/// results are to be evaluated next.
pub(super) fn settle(run: &RunState) -> Vec<bool> {
    let mut raced = vec![false; run.genomes.len()];
    if run.config.racing.is_off() {
        return raced;
    }
    let mut trial = run.clone();
    loop {
        trial.set_raced(raced.clone());
        if !trial.is_complete() {
            return raced;
        }
        let told = trial.parents(&trial.fitness());
        let deciding = contenders(&trial, &told);
        let mut next = raced.clone();
        for (position, (_, genome)) in trial.genomes.iter().enumerate() {
            next[position] |= deciding.contains(&genome.to_array().map(f64::to_bits));
        }
        if next == raced {
            return raced;
        }
        raced = next;
    }
}

/// The genes of the genomes that must be raced before they decide: the `ga.elites` fittest (they become
/// the next generation's elites) and the best `racing.top` distinct ones as the strategy values them (the
/// parents that matter most, what verification confirms and validation chooses among).
fn contenders(run: &RunState, told: &[crate::ga::Parent]) -> HashSet<[u64; 9]> {
    let elites = strategy::fitness_order(told).into_iter().take(run.config.ga.elites as usize);
    let top = strategy::best_distinct(&run.config, told, run.config.racing.top as usize);
    elites.chain(top).map(|i| told[i].genome.to_array().map(f64::to_bits)).collect()
}
