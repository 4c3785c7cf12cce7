//! (μ/μ_w, λ)-CMA-ES as in Hansen's tutorial ("The CMA Evolution Strategy: A Tutorial", arXiv:1604.00772)
//! and exactly as its reference implementation `cma.purecma` computes it: positive recombination weights
//! ln(λ/2 + ½) − ln i over the best μ = ⌊λ/2⌋, cumulative step-size adaptation, rank-one and rank-μ
//! covariance updates with the `h_σ` stall, and the eigendecomposition renewed lazily (when more than
//! ½·λ/(n·(c₁ + c_μ)) evaluations have passed since the last one), so that the same candidates and values
//! give the same distribution to rounding (`tests`: relative 1e-12 over 25 iterations against golden
//! values made by `golden/purecma.py`).
//!
//! It searches the unit cube: gene i is `lo_i + u_i · (hi_i − lo_i)` of its box, so one σ means the same
//! share of every gene's range. A sample outside the cube is repaired (clipped, and the look-ahead bounds
//! ordered, by [`super::genome_of`]), and the update learns from the repaired point — what was evaluated
//! is what the distribution is told, as Hansen recommends for repair (tutorial, appendix B.3) — instead of
//! pycma's smooth boundary transformation.
//!
//! # IPOP restarts
//! With `ipop`, a run restarts CMA-ES whenever its distribution has converged or stalled, each time from a
//! uniformly random mean with σ0 and twice the population before — IPOP-CMA-ES (Auger and Hansen, "A
//! Restart CMA Evolution Strategy With Increasing Population Size", CEC 2005), whose larger populations
//! find the wide basins a local search misses. The stopping criteria are that paper's (with pycma's
//! default thresholds `tolfun` = `tolx` = 1e-11, which a campaign may raise): the best values of the last
//! 10 + ⌈30n/λ⌉ iterations are all equal, or they and the latest iteration's values lie within `tol_fun`;
//! σ·√C_ii and σ·|p_c,i| are below `tol_x` in every coordinate; adding 0.1 σ along a principal axis
//! (one per iteration, in turn) or 0.2 σ√C_ii to any coordinate leaves the mean unchanged; the
//! condition number of C exceeds 1e14. A run's generation size stays `population`: an iteration of λ =
//! (population − elites)·2^r candidates (r up to [`MAX_DOUBLINGS`]) spans 2^r generations, which sample
//! from the same distribution, and the state holds the candidates evaluated so far until the iteration is
//! complete (budgets stay in genome evaluations, and a run resumes mid-iteration exactly).
//!
//! Pure: the normal deviates come from the run seed (`derive_indexed_seed(seed, "cmaes", generation)`, a
//! restart's mean from `derive_indexed_seed(seed, "cmaes-restart", r)`) and the state, serialisable, is
//! stored with each generation it sampled.

use evoadapt_sim::rng::{SimRng, derive_indexed_seed};
use nalgebra::{SMatrix, SVector};
use serde::{Deserialize, Serialize};

use super::N;

type Vector = SVector<f64, N>;
type Matrix = SMatrix<f64, N, N>;

/// The strategy's constants for a population of λ, as `cma.purecma.CMAESParameters` sets them.
#[derive(Debug, Clone, PartialEq)]
pub struct Constants {
    /// λ: candidates per iteration.
    pub lambda: usize,
    /// μ: the best candidates that are recombined.
    pub mu: usize,
    /// Recombination weights of the best μ (positive, summing to one).
    pub weights: Vec<f64>,
    /// μ_eff, the variance-effective selection mass.
    pub mueff: f64,
    /// Cumulation constant for the covariance path.
    pub cc: f64,
    /// Cumulation constant for the step-size path.
    pub cs: f64,
    /// Rank-one learning rate.
    pub c1: f64,
    /// Rank-μ learning rate.
    pub cmu: f64,
    /// Step-size damping.
    pub damps: f64,
    /// Evaluations between eigendecompositions.
    pub lazy_gap_evals: f64,
}

impl Constants {
    /// The constants for `lambda` candidates per iteration (at least 2).
    pub fn new(lambda: usize) -> Constants {
        let n = N as f64;
        let mu = lambda / 2;
        let raw: Vec<f64> = (0..mu).map(|i| (lambda as f64 / 2.0 + 0.5).ln() - ((i + 1) as f64).ln()).collect();
        let sum: f64 = raw.iter().sum();
        let weights: Vec<f64> = raw.iter().map(|w| w / sum).collect();
        let mueff = weights.iter().sum::<f64>().powi(2) / weights.iter().map(|w| w * w).sum::<f64>();
        let cc = (4.0 + mueff / n) / (n + 4.0 + 2.0 * mueff / n);
        let cs = (mueff + 2.0) / (n + mueff + 5.0);
        let c1 = 2.0 / ((n + 1.3).powi(2) + mueff);
        let cmu = (1.0 - c1).min(2.0 * (mueff - 2.0 + 1.0 / mueff) / ((n + 2.0).powi(2) + mueff));
        let damps = 2.0 * mueff / lambda as f64 + 0.3 + cs;
        let lazy_gap_evals = 0.5 * n * lambda as f64 * (c1 + cmu).powi(-1) / (n * n);
        Constants { lambda, mu, weights, mueff, cc, cs, c1, cmu, damps, lazy_gap_evals }
    }
}

/// The search distribution and its evolution paths: everything CMA-ES carries between iterations.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CmaState {
    /// The mean, in the unit cube's coordinates.
    pub mean: [f64; N],
    /// The step size σ.
    pub sigma: f64,
    /// The covariance matrix C (rows).
    pub covariance: [[f64; N]; N],
    /// The evolution path of σ.
    pub path_sigma: [f64; N],
    /// The evolution path of C.
    pub path_c: [f64; N],
    /// Evaluations told so far.
    pub evaluations: u64,
    /// C's eigenvectors (columns) as of the last decomposition.
    pub eigenbasis: [[f64; N]; N],
    /// C's eigenvalues as of the last decomposition.
    pub eigenvalues: [f64; N],
    /// C^(−½) as of the last decomposition.
    pub inverse_sqrt: [[f64; N]; N],
    /// `evaluations` at the last decomposition.
    pub decomposed_at: u64,
    /// IPOP restarts so far: this instance's λ is (population − elites)·2^min(restarts, 5).
    #[serde(default)]
    pub restarts: u32,
    /// This iteration's candidates evaluated so far and their values, while its λ spans more than one
    /// generation (IPOP after a restart).
    #[serde(default)]
    pub pending: Vec<([f64; N], f64)>,
    /// The best value of each recent iteration, oldest first (for the `tol_fun` criterion).
    #[serde(default)]
    pub recent_best: Vec<f64>,
}

/// How many times IPOP doubles λ at most; later restarts keep λ = 32·(population − elites). Budgets end
/// the doubling anyway (λ = 32 × 10 needs 31 generations of 11 for one iteration), and the stored state,
/// which holds an iteration's candidates until it is complete, stays bounded by 32 generations' worth.
pub const MAX_DOUBLINGS: u32 = 5;

/// When IPOP restarts — the thresholds of its stopping criteria (the module documentation lists them) —
/// and with which step size.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RestartRule {
    /// σ0 of every instance.
    pub sigma0: f64,
    /// Range of recent best values (and the latest values) below which the search has converged.
    pub tol_fun: f64,
    /// Step length in every coordinate below which it has converged, in the unit cube's coordinates.
    pub tol_x: f64,
}

/// A stopping criterion that held, by the name pycma gives it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stop {
    /// The recent best values are equal, or lie within `tol_fun` with the latest values.
    TolFun,
    /// The step is below `tol_x` in every coordinate.
    TolX,
    /// A step of 0.1 σ along a principal axis does not move the mean.
    NoEffectAxis,
    /// A step of 0.2 σ√C_ii in some coordinate does not move the mean.
    NoEffectCoord,
    /// C's condition number exceeds 1e14.
    ConditionCov,
}

fn matrix(rows: &[[f64; N]; N]) -> Matrix {
    Matrix::from_fn(|i, j| rows[i][j])
}

fn rows(m: &Matrix) -> [[f64; N]; N] {
    std::array::from_fn(|i| std::array::from_fn(|j| m[(i, j)]))
}

fn identity() -> [[f64; N]; N] {
    rows(&Matrix::identity())
}

impl CmaState {
    /// The distribution before the first iteration: `mean`, step size `sigma`, C = I.
    pub fn new(mean: [f64; N], sigma: f64) -> CmaState {
        CmaState {
            mean,
            sigma,
            covariance: identity(),
            path_sigma: [0.0; N],
            path_c: [0.0; N],
            evaluations: 0,
            eigenbasis: identity(),
            eigenvalues: [1.0; N],
            inverse_sqrt: identity(),
            decomposed_at: 0,
            restarts: 0,
            pending: Vec::new(),
            recent_best: Vec::new(),
        }
    }

    /// Renews the eigendecomposition when more than the lazy gap of evaluations has passed since the
    /// last one (purecma's `update_eigensystem`).
    fn decompose_if_due(&mut self, constants: &Constants) {
        if (self.evaluations as f64) <= self.decomposed_at as f64 + constants.lazy_gap_evals {
            return;
        }
        let mut c = matrix(&self.covariance);
        for i in 0..N {
            for j in 0..i {
                let mean = (c[(i, j)] + c[(j, i)]) / 2.0;
                c[(i, j)] = mean;
                c[(j, i)] = mean;
            }
        }
        self.covariance = rows(&c);
        let eigen = nalgebra::SymmetricEigen::new(c);
        // C is positive definite in exact arithmetic; a rounding-level negative eigenvalue is floored so
        // that sampling and C^(−½) stay finite.
        let values = eigen.eigenvalues.map(|v| v.max(f64::MIN_POSITIVE));
        let inverse_sqrt = eigen.eigenvectors
            * Matrix::from_diagonal(&values.map(|v| 1.0 / v.sqrt()))
            * eigen.eigenvectors.transpose();
        self.eigenbasis = rows(&eigen.eigenvectors);
        self.eigenvalues = std::array::from_fn(|i| values[i]);
        self.inverse_sqrt = rows(&inverse_sqrt);
        self.decomposed_at = self.evaluations;
    }

    /// `count` candidates m + σ·B·D·z, z standard normal from `rng` (purecma's `ask`, which draws λ).
    pub fn ask(&mut self, constants: &Constants, count: usize, rng: &mut SimRng) -> Vec<[f64; N]> {
        self.decompose_if_due(constants);
        let basis = matrix(&self.eigenbasis);
        (0..count)
            .map(|_| {
                let z = Vector::from_fn(|i, _| self.sigma * self.eigenvalues[i].sqrt() * rng.normal());
                let y = basis * z;
                std::array::from_fn(|i| self.mean[i] + y[i])
            })
            .collect()
    }

    /// Updates the distribution from evaluated candidates and their values, lower better (purecma's
    /// `tell`; evoadapt tells it minus the fitness). Ties keep the candidates' order.
    pub fn tell(&mut self, constants: &Constants, candidates: &[[f64; N]], values: &[f64]) {
        let n = N as f64;
        self.evaluations += values.len() as u64;
        let mut order: Vec<usize> = (0..values.len()).collect();
        order.sort_by(|&a, &b| values[a].total_cmp(&values[b]));
        let sorted: Vec<Vector> = order.iter().map(|&k| Vector::from(candidates[k])).collect();
        let old = Vector::from(self.mean);
        let mut mean = Vector::zeros();
        for i in 0..N {
            mean[i] = (0..constants.mu).map(|k| sorted[k][i] * constants.weights[k]).sum();
        }
        let y = mean - old;
        let z = matrix(&self.inverse_sqrt) * y;
        let csn = (constants.cs * (2.0 - constants.cs) * constants.mueff).sqrt() / self.sigma;
        for i in 0..N {
            self.path_sigma[i] = (1.0 - constants.cs) * self.path_sigma[i] + csn * z[i];
        }
        let ccn = (constants.cc * (2.0 - constants.cc) * constants.mueff).sqrt() / self.sigma;
        let squared: f64 = self.path_sigma.iter().map(|x| x * x).sum();
        let rounds = 2.0 * self.evaluations as f64 / constants.lambda as f64;
        let hsig = squared / n / (1.0 - (1.0 - constants.cs).powf(rounds)) < 2.0 + 4.0 / (n + 1.0);
        let h = if hsig { 1.0 } else { 0.0 };
        for i in 0..N {
            self.path_c[i] = (1.0 - constants.cc) * self.path_c[i] + ccn * h * y[i];
        }
        let c1a = constants.c1 * (1.0 - (1.0 - h * h) * constants.cc * (2.0 - constants.cc));
        let shrink = 1.0 - c1a - constants.cmu * constants.weights.iter().sum::<f64>();
        let mut c = self.covariance;
        let outer = |c: &mut [[f64; N]; N], b: &[f64; N], factor: f64| {
            for (i, row) in c.iter_mut().enumerate() {
                for (j, cell) in row.iter_mut().enumerate() {
                    *cell += factor * b[i] * b[j];
                }
            }
        };
        for row in c.iter_mut() {
            for cell in row.iter_mut() {
                *cell *= shrink;
            }
        }
        outer(&mut c, &self.path_c, constants.c1);
        for (k, weight) in constants.weights.iter().enumerate() {
            let step: [f64; N] = std::array::from_fn(|i| sorted[k][i] - old[i]);
            outer(&mut c, &step, weight * constants.cmu / (self.sigma * self.sigma));
        }
        self.covariance = c;
        self.mean = std::array::from_fn(|i| mean[i]);
        let squared: f64 = self.path_sigma.iter().map(|x| x * x).sum();
        self.sigma *= ((constants.cs / constants.damps) * (squared / n - 1.0) / 2.0).min(1.0).exp();
    }

    /// Adds a generation's `slots` evaluated candidates (points and values, lower better) to the
    /// iteration; once it holds λ of them, tells the distribution and, under `ipop`, checks the stopping
    /// criteria: a criterion that holds starts the next instance ([`CmaState::restarted`], from the run's
    /// `seed`) and is returned.
    pub fn tell_generation(
        &mut self,
        slots: usize,
        candidates: &[([f64; N], f64)],
        ipop: Option<RestartRule>,
        seed: u64,
    ) -> Option<Stop> {
        self.pending.extend_from_slice(candidates);
        let constants = Constants::new(self.lambda(slots));
        if self.pending.len() < constants.lambda {
            return None;
        }
        let (points, values): (Vec<[f64; N]>, Vec<f64>) = std::mem::take(&mut self.pending).into_iter().unzip();
        self.tell(&constants, &points, &values);
        let history = 10 + (30.0 * N as f64 / constants.lambda as f64).ceil() as usize;
        self.recent_best.push(values.iter().copied().fold(f64::INFINITY, f64::min));
        if self.recent_best.len() > history {
            self.recent_best.remove(0);
        }
        let rule = ipop?;
        let stop = self.stop(&constants, &rule, &values, history)?;
        *self = self.restarted(rule.sigma0, seed);
        Some(stop)
    }

    /// The first of the stopping criteria that holds after an iteration with `values`.
    fn stop(&mut self, constants: &Constants, rule: &RestartRule, values: &[f64], history: usize) -> Option<Stop> {
        let range = |values: &mut dyn Iterator<Item = f64>| {
            let (low, high) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), v| (l.min(v), h.max(v)));
            high - low
        };
        if self.recent_best.len() == history
            && (range(&mut self.recent_best.iter().copied()) == 0.0
                || range(&mut self.recent_best.iter().chain(values).copied()) < rule.tol_fun)
        {
            return Some(Stop::TolFun);
        }
        if (0..N).all(|i| {
            self.sigma * self.covariance[i][i].sqrt() < rule.tol_x && self.sigma * self.path_c[i].abs() < rule.tol_x
        }) {
            return Some(Stop::TolX);
        }
        // The criteria below read the eigensystem; renew it as the next ask would.
        self.decompose_if_due(constants);
        let axis = (self.evaluations / constants.lambda as u64) as usize % N;
        let along = 0.1 * self.sigma * self.eigenvalues[axis].sqrt();
        if (0..N).all(|j| self.mean[j] == self.mean[j] + along * self.eigenbasis[j][axis]) {
            return Some(Stop::NoEffectAxis);
        }
        if (0..N).any(|i| self.mean[i] == self.mean[i] + 0.2 * self.sigma * self.covariance[i][i].sqrt()) {
            return Some(Stop::NoEffectCoord);
        }
        let (low, high) = self.eigenvalues.iter().fold((f64::INFINITY, 0.0f64), |(l, h), &v| (l.min(v), h.max(v)));
        (high > 1e14 * low).then_some(Stop::ConditionCov)
    }

    /// The next IPOP instance: a uniformly random mean in the unit cube, σ0, C = I, twice the population.
    pub fn restarted(&self, sigma0: f64, seed: u64) -> CmaState {
        let restarts = self.restarts + 1;
        let mut rng = SimRng::new(derive_indexed_seed(seed, "cmaes-restart", u64::from(restarts)));
        let mean = std::array::from_fn(|_| rng.uniform());
        CmaState { restarts, ..CmaState::new(mean, sigma0) }
    }

    /// This instance's λ when a generation has `slots` candidates: doubled at each restart, up to
    /// [`MAX_DOUBLINGS`] times.
    pub fn lambda(&self, slots: usize) -> usize {
        slots << self.restarts.min(MAX_DOUBLINGS)
    }
}

/// The generator of generation `generation`'s normal deviates.
pub fn rng(seed: u64, generation: u32) -> SimRng {
    SimRng::new(derive_indexed_seed(seed, "cmaes", u64::from(generation)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Deserialize)]
    struct Golden {
        xstart: [f64; N],
        sigma0: f64,
        lambda: usize,
        constants: GoldenConstants,
        iterations: Vec<Iteration>,
    }

    #[derive(Deserialize)]
    struct GoldenConstants {
        mu: usize,
        weights: Vec<f64>,
        mueff: f64,
        cc: f64,
        cs: f64,
        c1: f64,
        cmu: f64,
        damps: f64,
        lazy_gap_evals: f64,
    }

    #[derive(Deserialize)]
    struct Iteration {
        arx: Vec<[f64; N]>,
        fitvals: Vec<f64>,
        xmean: [f64; N],
        sigma: f64,
        #[serde(rename = "C")]
        c: [[f64; N]; N],
        ps: [f64; N],
        pc: [f64; N],
        counteval: u64,
    }

    fn close(what: &str, ours: f64, theirs: f64) {
        let scale = theirs.abs().max(1e-300);
        assert!((ours - theirs).abs() <= 1e-12 * scale.max(1e-3), "{what}: {ours} against purecma's {theirs}");
    }

    #[test]
    fn the_same_candidates_give_purecmas_distribution_for_25_iterations() {
        let golden: Golden = serde_json::from_str(include_str!("golden/purecma.json")).expect("golden values");
        let constants = Constants::new(golden.lambda);
        let g = &golden.constants;
        assert_eq!((constants.mu, constants.weights.len()), (g.mu, g.weights.iter().filter(|w| **w > 0.0).count()));
        for (name, ours, theirs) in [
            ("mueff", constants.mueff, g.mueff),
            ("cc", constants.cc, g.cc),
            ("cs", constants.cs, g.cs),
            ("c1", constants.c1, g.c1),
            ("cmu", constants.cmu, g.cmu),
            ("damps", constants.damps, g.damps),
            ("lazy_gap_evals", constants.lazy_gap_evals, g.lazy_gap_evals),
        ] {
            close(name, ours, theirs);
        }
        for (ours, theirs) in constants.weights.iter().zip(&g.weights) {
            close("weight", *ours, *theirs);
        }
        let mut state = CmaState::new(golden.xstart, golden.sigma0);
        for (t, it) in golden.iterations.iter().enumerate() {
            // What purecma's ask does before sampling: the decomposition its tell then uses.
            state.decompose_if_due(&constants);
            state.tell(&constants, &it.arx, &it.fitvals);
            assert_eq!(state.evaluations, it.counteval);
            close(&format!("iteration {t}: sigma"), state.sigma, it.sigma);
            for i in 0..N {
                close(&format!("iteration {t}: mean[{i}]"), state.mean[i], it.xmean[i]);
                close(&format!("iteration {t}: p_sigma[{i}]"), state.path_sigma[i], it.ps[i]);
                close(&format!("iteration {t}: p_c[{i}]"), state.path_c[i], it.pc[i]);
                for j in 0..N {
                    close(&format!("iteration {t}: C[{i}][{j}]"), state.covariance[i][j], it.c[i][j]);
                }
            }
        }
    }

    #[test]
    fn ipop_restarts_a_converged_search_with_twice_the_population_spread_over_generations() {
        // The sphere around 0.3 in the unit cube, ten candidates per generation.
        let sphere = |u: &[f64; N]| u.iter().map(|x| (x - 0.3) * (x - 0.3)).sum::<f64>();
        let rule = RestartRule { sigma0: 0.3, tol_fun: 1e-11, tol_x: 1e-11 };
        let mut state = CmaState::new([0.5; N], 0.3);
        let mut stops = Vec::new();
        for generation in 0..2000u32 {
            let constants = Constants::new(state.lambda(10));
            let points = state.ask(&constants, 10, &mut rng(7, generation));
            let told: Vec<([f64; N], f64)> = points.iter().map(|u| (*u, sphere(u))).collect();
            let before = state.clone();
            if let Some(stop) = state.tell_generation(10, &told, Some(rule), 7) {
                stops.push(stop);
                assert!(before.sigma < 1e-6 || stop != Stop::TolX, "{stop:?} at σ {}", before.sigma);
                assert!(sphere(&before.mean) < 1e-9, "the first instance converged: {:?}", before.mean);
                assert_eq!(
                    (state.restarts, state.lambda(10), state.sigma),
                    (before.restarts + 1, 10 << state.restarts, 0.3)
                );
                assert_eq!(state, before.restarted(0.3, 7), "a restart is a function of the seed and its number");
                assert!(state.pending.is_empty() && state.evaluations == 0 && state.recent_best.is_empty());
            } else if state.restarts > 0 && state.pending.is_empty() {
                assert_eq!(state.evaluations % state.lambda(10) as u64, 0, "told once per whole iteration");
            }
            if state.restarts == 2 {
                break;
            }
        }
        assert_eq!(stops.len(), 2, "two restarts in 2 000 generations: {stops:?}");
        assert!(stops.iter().all(|s| *s == Stop::TolFun || *s == Stop::TolX), "{stops:?}");
        // After the first restart an iteration of λ = 20 spans two generations: the first half waits.
        let mut waiting = CmaState::new([0.5; N], 0.3).restarted(0.3, 7);
        let constants = Constants::new(waiting.lambda(10));
        let points = waiting.ask(&constants, 10, &mut rng(7, 0));
        let told: Vec<([f64; N], f64)> = points.iter().map(|u| (*u, sphere(u))).collect();
        let mean = waiting.mean;
        assert_eq!(waiting.tell_generation(10, &told, Some(rule), 7), None);
        assert_eq!((waiting.pending.len(), waiting.mean, waiting.evaluations), (10, mean, 0), "not told yet");
        assert_eq!(waiting.tell_generation(10, &told, Some(rule), 7), None);
        assert_eq!((waiting.pending.len(), waiting.evaluations), (0, 20), "told once, with all twenty");
        // Without IPOP nothing restarts, however converged.
        let mut plain = CmaState::new([0.3; N], 1e-13);
        for generation in 0..60 {
            let constants = Constants::new(plain.lambda(10));
            let told: Vec<([f64; N], f64)> =
                plain.ask(&constants, 10, &mut rng(7, generation)).iter().map(|u| (*u, sphere(u))).collect();
            assert_eq!(plain.tell_generation(10, &told, None, 7), None);
        }
        assert_eq!(plain.restarts, 0);
    }

    #[test]
    fn samples_have_the_distributions_mean_and_covariance_and_repeat_from_the_seed() {
        let constants = Constants::new(8);
        let mut state = CmaState::new([0.5; N], 0.2);
        state.covariance[0][1] = 0.5;
        state.covariance[1][0] = 0.5;
        state.evaluations = 100;
        let mut rng = SimRng::new(3);
        let mut samples = Vec::new();
        for _ in 0..4000 {
            samples.extend(state.ask(&constants, 8, &mut rng));
        }
        let count = samples.len() as f64;
        let mean0 = samples.iter().map(|s| s[0]).sum::<f64>() / count;
        let cov01 = samples.iter().map(|s| (s[0] - 0.5) * (s[1] - 0.5)).sum::<f64>() / count;
        let var2 = samples.iter().map(|s| (s[2] - 0.5).powi(2)).sum::<f64>() / count;
        assert!((mean0 - 0.5).abs() < 0.005, "{mean0}");
        assert!((cov01 - 0.02).abs() < 0.002, "σ² · 0.5 = 0.02: {cov01}");
        assert!((var2 - 0.04).abs() < 0.002, "σ² = 0.04: {var2}");
        let again = state.clone().ask(&constants, 8, &mut SimRng::new(9));
        assert_eq!(again, state.clone().ask(&constants, 8, &mut SimRng::new(9)), "the same deviates, the same samples");
    }
}
