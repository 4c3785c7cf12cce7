//! The uncertainty adapter: the paper's Equations 1–4 in corrected form, and the nine-gene [`Genome`].
//!
//! # Why the equations differ from the paper's typesetting
//! As printed, `x̂ = clamp(x·(1 − W)·relu(u − O))` is zero whenever `u < O`: the robot would never move at low
//! uncertainty, which contradicts the paper's own account (adaptation inactive at low uncertainty, no
//! steady-state error). We implement the form that matches the text, with `u = ‖Σ‖_F`:
//!
//! ```text
//! x̂ = clamp(x · (1 − W · relu(u − O)))
//! L̂  = clamp_[L_min, L_max](L_b · (1 − W_L · relu(u − O_L)))      W_L ∈ [−5, 5]: L grows (W_L < 0) or shrinks
//! v̂  = clamp_[0, v](v · (1 − W_v · relu(u − O_v)))
//! ω̂  = sign(ω) · clamp_[0, |ω|](|ω| · (1 − W_ω · relu(u − O_ω)))   magnitude scaled, sign kept
//! ```
//!
//! Below its offset each equation is the identity; above it the parameter changes linearly with u.

use pulp::Simd;
use serde::{Deserialize, Serialize};

use crate::error::{Result, SimError};
use crate::vector::{F64s, chunks_of, on_lanes};

/// Names of the nine genes in their canonical order (Table I).
pub const GENE_NAMES: [&str; 9] = ["w_v", "w_omega", "o_v", "o_omega", "l_b", "l_min", "l_max", "w_l", "o_l"];

/// Absolute bounds of each gene in canonical order. The look-ahead genes additionally satisfy
/// `l_min <= l_b <= l_max`.
pub const GENE_BOUNDS: [(f64, f64); 9] =
    [(0.0, 10.0), (0.0, 10.0), (0.0, 1.0), (0.0, 1.0), (0.5, 10.0), (0.5, 10.0), (0.5, 10.0), (-5.0, 5.0), (0.0, 1.0)];

/// The look-ahead distance of the paper's non-adapted baseline, metres.
pub const BASELINE_LOOKAHEAD_M: f64 = 2.65;

/// A documented adapter that completes the default scenario. Found by a seeded random search of 600
/// genomes (genes rounded to 0.1) for the best mean fitness over 12 noise seeds, it finished every one of
/// 60 other noise seeds without aborting and with mean cross-track error ≤ 0.15 m. It keeps full speed
/// below u = 0.2, slows linearly above it and stops at u ≈ 0.34 (σ ≈ 0.5 m), and lengthens its look-ahead
/// from 2.2 m to 2.7 m as u rises. Tests and the benchmark use it as "a genome that completes".
pub const REFERENCE_ADAPTER: Genome =
    Genome { w_v: 7.2, w_omega: 3.8, o_v: 0.2, o_omega: 0.2, l_b: 2.2, l_min: 0.6, l_max: 2.7, w_l: -1.9, o_l: 0.0 };

/// One adapter: the nine Table I genes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Genome {
    /// Weight of the linear-velocity reduction (paper W_x), `[0, 10]`.
    pub w_v: f64,
    /// Weight of the angular-velocity reduction (paper W_θ), `[0, 10]`.
    pub w_omega: f64,
    /// Uncertainty offset of the linear-velocity reduction (paper O_x), `[0, 1]`.
    pub o_v: f64,
    /// Uncertainty offset of the angular-velocity reduction (paper O_θ), `[0, 1]`.
    pub o_omega: f64,
    /// Nominal look-ahead distance, metres, `[l_min, l_max]`.
    pub l_b: f64,
    /// Smallest look-ahead distance, metres, `[0.5, l_max]`.
    pub l_min: f64,
    /// Largest look-ahead distance, metres, `[l_min, 10]`.
    pub l_max: f64,
    /// Weight of the look-ahead change, `[−5, 5]`: negative lengthens the look-ahead as u rises.
    pub w_l: f64,
    /// Uncertainty offset of the look-ahead change, `[0, 1]`.
    pub o_l: f64,
}

impl Genome {
    /// The paper's non-adapted baseline: look-ahead fixed at 2.65 m, commands unmodified. With every weight
    /// zero the adapter is exactly the identity, so the baseline runs through the same code as any adapter.
    pub const fn baseline() -> Genome {
        Genome {
            w_v: 0.0,
            w_omega: 0.0,
            o_v: 0.0,
            o_omega: 0.0,
            l_b: BASELINE_LOOKAHEAD_M,
            l_min: BASELINE_LOOKAHEAD_M,
            l_max: BASELINE_LOOKAHEAD_M,
            w_l: 0.0,
            o_l: 0.0,
        }
    }

    /// The genes in canonical order ([`GENE_NAMES`]).
    pub fn to_array(&self) -> [f64; 9] {
        [self.w_v, self.w_omega, self.o_v, self.o_omega, self.l_b, self.l_min, self.l_max, self.w_l, self.o_l]
    }

    /// A genome from genes in canonical order, without validation.
    pub fn from_array(g: [f64; 9]) -> Genome {
        Genome {
            w_v: g[0],
            w_omega: g[1],
            o_v: g[2],
            o_omega: g[3],
            l_b: g[4],
            l_min: g[5],
            l_max: g[6],
            w_l: g[7],
            o_l: g[8],
        }
    }

    /// A validated genome from a slice of genes in canonical order.
    pub fn from_slice(genes: &[f64]) -> Result<Genome> {
        let array: [f64; 9] =
            genes.try_into().map_err(|_| SimError::GeneCount { expected: GENE_NAMES.len(), got: genes.len() })?;
        let genome = Genome::from_array(array);
        genome.validate()?;
        Ok(genome)
    }

    /// Checks every gene is finite, inside its bounds, and that `l_min <= l_b <= l_max`.
    pub fn validate(&self) -> Result<()> {
        for ((name, value), (min, max)) in GENE_NAMES.iter().zip(self.to_array()).zip(GENE_BOUNDS) {
            if !value.is_finite() {
                return Err(SimError::GeneNotFinite { gene: name, value });
            }
            if !(min..=max).contains(&value) {
                return Err(SimError::GeneOutOfRange { gene: name, value, min, max });
            }
        }
        if !(self.l_min <= self.l_b && self.l_b <= self.l_max) {
            return Err(SimError::LookaheadOrder { l_min: self.l_min, l_b: self.l_b, l_max: self.l_max });
        }
        Ok(())
    }

    /// The nearest valid genome: non-finite genes become the middle of their range, every gene is clamped to
    /// its bounds, and the three look-ahead genes are sorted so `l_min <= l_b <= l_max`.
    pub fn repaired(&self) -> Genome {
        let mut g = self.to_array();
        for (value, (min, max)) in g.iter_mut().zip(GENE_BOUNDS) {
            *value = if value.is_finite() { value.clamp(min, max) } else { 0.5 * (min + max) };
        }
        let mut lookahead = [g[4], g[5], g[6]];
        lookahead.sort_by(f64::total_cmp);
        g[5] = lookahead[0];
        g[4] = lookahead[1];
        g[6] = lookahead[2];
        Genome::from_array(g)
    }

    /// The adapted look-ahead distance at uncertainty `u`.
    pub fn lookahead(&self, u: f64) -> f64 {
        GenomeLanes::new([self]).lookahead(pulp::Scalar::new(), &[u])[0]
    }

    /// The adapted twist `(v̂, ω̂)` for a commanded twist `(v, ω)` at uncertainty `u` (`v >= 0`).
    pub fn twist(&self, v: f64, omega: f64, u: f64) -> (f64, f64) {
        let ([v_hat], [omega_hat]) = GenomeLanes::new([self]).twist(pulp::Scalar::new(), &[v], &[omega], &[u]);
        (v_hat, omega_hat)
    }
}

/// The genomes of `W` lanes, one array per gene, for the adapter's vector kernels: lanes may carry
/// different genomes.
#[derive(Debug, Clone, Copy)]
pub(crate) struct GenomeLanes<const W: usize> {
    w_v: [f64; W],
    w_omega: [f64; W],
    o_v: [f64; W],
    o_omega: [f64; W],
    /// Each lane's nominal look-ahead `L_b` (traces report it).
    pub l_b: [f64; W],
    l_min: [f64; W],
    l_max: [f64; W],
    w_l: [f64; W],
    o_l: [f64; W],
}

impl<const W: usize> GenomeLanes<W> {
    /// Lane `l` with `genomes[l]`.
    pub(crate) fn new(genomes: [&Genome; W]) -> Self {
        Self {
            w_v: genomes.map(|g| g.w_v),
            w_omega: genomes.map(|g| g.w_omega),
            o_v: genomes.map(|g| g.o_v),
            o_omega: genomes.map(|g| g.o_omega),
            l_b: genomes.map(|g| g.l_b),
            l_min: genomes.map(|g| g.l_min),
            l_max: genomes.map(|g| g.l_max),
            w_l: genomes.map(|g| g.w_l),
            o_l: genomes.map(|g| g.o_l),
        }
    }

    /// [`Genome::lookahead`] of every lane, in `S`'s vectors.
    #[inline(always)]
    pub(crate) fn lookahead<S: Simd>(&self, simd: S, u: &[f64; W]) -> [f64; W] {
        on_lanes!(S, simd, |simd| {
            let mut lookahead = [0.0; W];
            for chunk in 0..chunks_of::<_, W>(simd) {
                let load = |array: &[f64; W]| F64s::load(simd, array, chunk);
                let l = load(&self.l_b) * (1.0 - load(&self.w_l) * relu(load(u) - load(&self.o_l)));
                l.clamp(load(&self.l_min), load(&self.l_max)).store(&mut lookahead, chunk);
            }
            lookahead
        })
    }

    /// [`Genome::twist`] of every lane, in `S`'s vectors.
    #[inline(always)]
    pub(crate) fn twist<S: Simd>(&self, simd: S, v: &[f64; W], omega: &[f64; W], u: &[f64; W]) -> ([f64; W], [f64; W]) {
        on_lanes!(S, simd, |simd| {
            let (mut v_hat, mut omega_hat) = ([0.0; W], [0.0; W]);
            let zero = F64s::splat(simd, 0.0);
            for chunk in 0..chunks_of::<_, W>(simd) {
                let load = |array: &[f64; W]| F64s::load(simd, array, chunk);
                let (v, omega, u) = (load(v), load(omega), load(u));
                (v * (1.0 - load(&self.w_v) * relu(u - load(&self.o_v)))).clamp(zero, v).store(&mut v_hat, chunk);
                let magnitude = omega.abs();
                let scaled =
                    (magnitude * (1.0 - load(&self.w_omega) * relu(u - load(&self.o_omega)))).clamp(zero, magnitude);
                scaled.copysign(omega).store(&mut omega_hat, chunk);
            }
            (v_hat, omega_hat)
        })
    }
}

/// `max(x, 0)`; `x` is never NaN here (u and the offsets are finite).
#[inline(always)]
fn relu<S: Simd>(x: F64s<S>) -> F64s<S> {
    x.max(F64s::splat_like(x, 0.0))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn any_genome() -> impl Strategy<Value = Genome> {
        proptest::array::uniform9(-20.0f64..20.0).prop_map(Genome::from_array)
    }

    fn valid_genome() -> impl Strategy<Value = Genome> {
        any_genome().prop_map(|g| g.repaired())
    }

    #[test]
    fn validation_names_the_gene() {
        let mut g = Genome::baseline();
        g.w_omega = f64::NAN;
        assert!(matches!(g.validate(), Err(SimError::GeneNotFinite { gene: "w_omega", .. })));
        let mut g = Genome::baseline();
        g.o_l = 1.5;
        let err = g.validate().expect_err("out of range");
        assert_eq!(err.to_string(), "gene o_l = 1.5 is outside its bounds [0, 1]");
        let mut g = Genome::baseline();
        g.l_b = 5.0;
        assert!(matches!(g.validate(), Err(SimError::LookaheadOrder { .. })));
        assert!(matches!(Genome::from_slice(&[0.0; 8]), Err(SimError::GeneCount { expected: 9, got: 8 })));
    }

    #[test]
    fn baseline_is_the_identity() {
        let b = Genome::baseline();
        b.validate().expect("valid");
        for u in [0.0, 0.5, 3.0, 100.0] {
            assert_eq!(b.lookahead(u), BASELINE_LOOKAHEAD_M);
            assert_eq!(b.twist(1.3, -0.4, u), (1.3, -0.4));
        }
    }

    #[test]
    fn repair_handles_non_finite_genes() {
        let g = Genome::from_array([f64::NAN, f64::INFINITY, -1.0, 2.0, 9.0, 3.0, 1.0, f64::NEG_INFINITY, 0.5]);
        let r = g.repaired();
        r.validate().expect("repaired genome is valid");
        assert_eq!((r.l_min, r.l_b, r.l_max), (1.0, 3.0, 9.0));
    }

    proptest! {
        #[test]
        fn repair_always_yields_a_valid_genome(g in any_genome()) {
            prop_assert!(g.repaired().validate().is_ok());
        }

        #[test]
        fn repair_keeps_valid_genomes(g in valid_genome()) {
            prop_assert_eq!(g.repaired(), g);
        }

        #[test]
        fn adaptation_is_identity_below_offsets(g in valid_genome(), v in 0.0f64..5.0, omega in -3.0f64..3.0, frac in 0.0f64..1.0) {
            let u_v = g.o_v * frac;
            prop_assert_eq!(g.twist(v, omega, u_v).0, v);
            let u_w = g.o_omega * frac;
            prop_assert_eq!(g.twist(v, omega, u_w).1, omega);
            let u_l = g.o_l * frac;
            prop_assert_eq!(g.lookahead(u_l), g.l_b);
        }

        #[test]
        fn adaptation_stays_inside_clamps(g in valid_genome(), v in 0.0f64..5.0, omega in -3.0f64..3.0, u in 0.0f64..50.0) {
            let (v_hat, omega_hat) = g.twist(v, omega, u);
            prop_assert!((0.0..=v).contains(&v_hat));
            prop_assert!(omega_hat.abs() <= omega.abs());
            prop_assert!(omega_hat == 0.0 || omega_hat.signum() == omega.signum());
            let l = g.lookahead(u);
            prop_assert!(g.l_min <= l && l <= g.l_max);
        }
    }
}
