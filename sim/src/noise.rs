//! The localization error's normal deviates: a counter-based stream that gives every lane its numbers at
//! once.
//!
//! # Why counter-based
//! A sequential generator (ChaCha8 behind a buffer, then a ziggurat with its rejections) hands out one
//! number at a time, so each lane of the simulation loop draws its own, lane by lane. A counter-based
//! generator is a function of (key, counter): the deviates of localization update `n` of a stream are
//! `f(key, n)`, with no state to carry and no loop to leave early, so one straight-line computation
//! produces them for every lane, in vector instructions. Which deviates an update uses also no longer
//! depends on the history (the drift's update consumed a deviate only while it grew, before).
//!
//! # The stream
//! Philox4x32-10 (Salmon, Moraes, Dror and Shaw, "Parallel random numbers: as easy as 1, 2, 3", SC 2011):
//! ten rounds of two 32 × 32 → 64-bit multiplications on a 128-bit counter under a 64-bit key, which pass
//! TestU01's BigCrush; [`philox4x32_10`] reproduces the known-answer vectors of the authors' Random123
//! library (`kat_vectors`, checked in the tests). The key is the stream's seed as before
//! (`derive_seed(noise_seed, "localization")`, low word first), so a noise seed still names one
//! noise. Draw `n` (localization update `n`) is the counter blocks `[n, n >> 32, b, 0]`, whose 32-bit
//! words are turned into deviates two at a time by the Box–Muller transform — no rejection, so every
//! lane takes the same path: one word gives `u₁ ∈ (0, 1]`, the next an angle θ, and the pair is
//! `r (cos θ, sin θ)` with `r = √(−2 ln u₁)` and the kernels of `lanemath`. 32-bit words cut the
//! distribution off at `√(−2 ln 2⁻³²)` ≈ 6.66, a tail probability of 3·10⁻¹¹ (once in 400 years of
//! simulated localization at 20 Hz), and resolve the angle to 2π/2³²; 52-bit uniforms would take a
//! third block per draw for nothing a simulation can see.
//!
//! # How it is computed
//! `NormalStreams` computes eight draws of each lane's stream at once, so that every loop is eight
//! draws long whatever the number of lanes: Philox's rounds in the 32-bit lanes of the loop's vector
//! instructions (`pulp`'s widening multiplication, eight blocks per AVX2 register), the Box–Muller
//! transform in loops the compiler vectorizes. Since a draw is a function of its index, the numbers do
//! not depend on the batching, the lane width or the instructions (tests check all three).

use crate::lanemath::{cos_sin_quarter, ln};

/// Normal deviates per draw and lane: the drift and white noise of x, y and θ.
pub const NORMALS_PER_DRAW: usize = 6;

const PHILOX_M0: u32 = 0xd251_1f53;
const PHILOX_M1: u32 = 0xcd9e_8d57;
const PHILOX_W0: u32 = 0x9e37_79b9;
const PHILOX_W1: u32 = 0xbb67_ae85;

/// Philox blocks per draw and lane, and Box–Muller pairs per draw and lane.
const BLOCKS: usize = 2;
const PAIRS: usize = NORMALS_PER_DRAW / 2;
/// Draws computed together. The deviates of a draw are a function of the key and the draw's index, so
/// computing the next eight at once gives the same numbers as computing them one at a time; it makes the
/// loops eight draws long for every lane, so that they run in vector instructions however few lanes
/// there are (one lane's two blocks of a single draw do not fill a vector, and the compiler leaves so
/// short a loop scalar).
const BATCH: usize = 8;

/// Philox4x32-10's round keys of a stream: round `r`'s key is the Weyl sequence `key + r·(W0, W1)`. They
/// depend on the stream only, so they are computed once.
fn round_keys(seed: u64) -> [[u32; 2]; 10] {
    std::array::from_fn(|r| {
        let r = r as u32;
        [
            (seed as u32).wrapping_add(r.wrapping_mul(PHILOX_W0)),
            ((seed >> 32) as u32).wrapping_add(r.wrapping_mul(PHILOX_W1)),
        ]
    })
}

/// One Philox4x32 round of one block.
#[inline(always)]
fn round([c0, c1, c2, c3]: [u32; 4], [k0, k1]: [u32; 2]) -> [u32; 4] {
    let p0 = u64::from(PHILOX_M0) * u64::from(c0);
    let p1 = u64::from(PHILOX_M1) * u64::from(c2);
    [(p1 >> 32) as u32 ^ c1 ^ k0, p1 as u32, (p0 >> 32) as u32 ^ c3 ^ k1, p0 as u32]
}

/// The ten rounds of one block under a stream's round keys.
#[inline(always)]
fn block(counter: [u32; 4], keys: &[[u32; 2]; 10]) -> [u32; 4] {
    keys.iter().fold(counter, |c, &k| round(c, k))
}

/// The Philox4x32-10 block of `counter` under `key` (Random123's `philox4x32` with its default ten rounds).
pub fn philox4x32_10(counter: [u32; 4], key: [u32; 2]) -> [u32; 4] {
    block(counter, &round_keys(u64::from(key[0]) | u64::from(key[1]) << 32))
}

/// Philox4x32-10 of as many blocks as the slices hold, under one key, in place: `words[w][d]` is word `w`
/// of block `d`. The blocks run side by side in `S`'s vectors of 32-bit lanes, whose widening
/// multiplication gives a round's products directly; what does not fill a vector (on the baseline
/// instructions, everything) takes [`round`].
#[inline(always)]
fn philox_batch<S: pulp::Simd>(simd: S, [w0, w1, w2, w3]: [&mut [u32]; 4], keys: &[[u32; 2]; 10]) {
    let ((v0, t0), (v1, t1), (v2, t2), (v3, t3)) =
        (S::as_mut_simd_u32s(w0), S::as_mut_simd_u32s(w1), S::as_mut_simd_u32s(w2), S::as_mut_simd_u32s(w3));
    let (m0, m1) = (simd.splat_u32s(PHILOX_M0), simd.splat_u32s(PHILOX_M1));
    for i in 0..v0.len() {
        let (mut c0, mut c1, mut c2, mut c3) = (v0[i], v1[i], v2[i], v3[i]);
        for &[k0, k1] in keys {
            let (lo0, hi0) = simd.widening_mul_u32s(m0, c0);
            let (lo1, hi1) = simd.widening_mul_u32s(m1, c2);
            (c0, c1, c2, c3) = (
                simd.xor_u32s(simd.xor_u32s(hi1, c1), simd.splat_u32s(k0)),
                lo1,
                simd.xor_u32s(simd.xor_u32s(hi0, c3), simd.splat_u32s(k1)),
                lo0,
            );
        }
        (v0[i], v1[i], v2[i], v3[i]) = (c0, c1, c2, c3);
    }
    for i in 0..t0.len() {
        [t0[i], t1[i], t2[i], t3[i]] = block([t0[i], t1[i], t2[i], t3[i]], keys);
    }
}

/// The normal deviates of `W` streams (one per lane), computed [`BATCH`] draws at a time.
#[derive(Debug, Clone)]
pub(crate) struct NormalStreams<const W: usize> {
    /// Each lane's round keys.
    keys: [[[u32; 2]; 10]; W],
    /// The first draw in `deviates`.
    first: u64,
    /// `deviates[lane][k][d]`: deviate `k` of draw `first + d` of the lane's stream.
    deviates: [[[f64; BATCH]; NORMALS_PER_DRAW]; W],
}

impl<const W: usize> NormalStreams<W> {
    /// The streams whose 64-bit seeds are `seeds` (the keys, low word first).
    pub(crate) fn new(seeds: [u64; W]) -> Self {
        let mut streams =
            Self { keys: seeds.map(round_keys), first: 0, deviates: [[[0.0; BATCH]; NORMALS_PER_DRAW]; W] };
        streams.fill(pulp::Scalar::new(), 0);
        streams
    }

    /// The deviates of draw `draw`: `[k][lane]` is the `k`-th of its [`NORMALS_PER_DRAW`] deviates of that
    /// lane's stream. Block `[draw, draw >> 32, b, 0]` for `b` = 0 gives deviates 0–3 (words 0 and 1, then
    /// 2 and 3) and `b` = 1 deviates 4 and 5 (words 0 and 1; its other half is unused). Every `S` gives
    /// the same numbers.
    #[inline(always)]
    pub(crate) fn draw<S: pulp::Simd>(&mut self, simd: S, draw: u64) -> [[f64; W]; NORMALS_PER_DRAW] {
        if draw.wrapping_sub(self.first) >= BATCH as u64 {
            self.fill(simd, draw);
        }
        let d = (draw - self.first) as usize;
        std::array::from_fn(|k| std::array::from_fn(|l| self.deviates[l][k][d]))
    }

    /// A uniform deviate in [0, 1) (52 bits) of draw `draw` of lane `lane`'s stream, from the draw's third
    /// block, which [`NormalStreams::draw`] does not use.
    pub(crate) fn uniform(&self, lane: usize, draw: u64) -> f64 {
        let [a, b, ..] = block([draw as u32, (draw >> 32) as u32, 2, 0], &self.keys[lane]);
        f64::from_bits(0x3ff0_0000_0000_0000 | (u64::from(a) | u64::from(b) << 32) >> 12) - 1.0
    }

    /// Computes draws `first..first + BATCH`.
    #[inline(always)]
    fn fill<S: pulp::Simd>(&mut self, simd: S, first: u64) {
        self.first = first;
        let draws: [u64; BATCH] = std::array::from_fn(|d| first.wrapping_add(d as u64));
        let (low, high) = (draws.map(|n| n as u32), draws.map(|n| (n >> 32) as u32));
        for l in 0..W {
            // Both blocks of the batch's draws at once (`words[w][b][d]`: word w of block b of draw d):
            // sixteen blocks fill one register of AVX-512's 32-bit lanes, or two of AVX2's.
            let block_index: [[u32; BATCH]; BLOCKS] = std::array::from_fn(|b| [b as u32; BATCH]);
            let mut words = [[low; BLOCKS], [high; BLOCKS], block_index, [[0; BATCH]; BLOCKS]];
            philox_batch(simd, words.each_mut().map(|w| w.as_flattened_mut()), &self.keys[l]);
            // Pair p: its radius and angle words.
            let radius = [words[0][0], words[2][0], words[0][1]];
            let angle = [words[1][0], words[3][0], words[1][1]];
            // Plain loops rather than a closure: a closure is a function of its own, compiled without the
            // vector instructions that `simd` stands for, and would call each of its operations.
            for p in 0..PAIRS {
                for d in 0..BATCH {
                    (self.deviates[l][2 * p][d], self.deviates[l][2 * p + 1][d]) =
                        box_muller(radius[p][d], angle[p][d]);
                }
            }
        }
    }
}

/// Two standard normal deviates from two 32-bit words, by the Box–Muller transform.
#[inline(always)]
fn box_muller(radius_bits: u32, angle_bits: u32) -> (f64, f64) {
    const ONE_BITS: u64 = 0x3ff0_0000_0000_0000;
    // 32 random bits as the top of a mantissa give [1, 2); two minus that is in (0, 1], whose logarithm is
    // finite.
    let u1 = 2.0 - f64::from_bits(ONE_BITS | u64::from(radius_bits) << 20);
    let radius = (-2.0 * ln(u1)).sqrt();
    // The angle's top two bits pick a quarter turn; the other 30 an angle within it, centred on zero so
    // that the kernels need no range reduction: θ = quarter · π/2 + ψ, ψ ∈ [−π/4, π/4).
    let quarter = angle_bits >> 30;
    let within = f64::from_bits(ONE_BITS | u64::from(angle_bits << 2) << 20) - 1.5;
    let (c, s) = cos_sin_quarter(within * std::f64::consts::FRAC_PI_2);
    // Rotating by quarter turns swaps and negates: exact, and selects rather than branches.
    let odd = quarter & 1 == 1;
    let (cos, sin) = (if odd { -s } else { c }, if odd { c } else { s });
    let negate = u64::from(quarter >> 1) << 63;
    (radius * f64::from_bits(cos.to_bits() ^ negate), radius * f64::from_bits(sin.to_bits() ^ negate))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::derive_seed;

    #[test]
    fn philox_reproduces_random123s_known_answers() {
        // Random123 1.14, tests/kat_vectors, the three philox4x32 10-round lines.
        assert_eq!(philox4x32_10([0; 4], [0; 2]), [0x6627_e8d5, 0xe169_c58d, 0xbc57_ac4c, 0x9b00_dbd8]);
        assert_eq!(philox4x32_10([u32::MAX; 4], [u32::MAX; 2]), [0x408f_276d, 0x41c8_3b0e, 0xa20b_c7c6, 0x6d54_51fd]);
        assert_eq!(
            philox4x32_10([0x243f_6a88, 0x85a3_08d3, 0x1319_8a2e, 0x0370_7344], [0xa409_3822, 0x299f_31d0]),
            [0xd16c_fe09, 0x94fd_cceb, 0x5001_e420, 0x2412_6ea1]
        );
    }

    /// `count` deviates of one stream, draw after draw.
    fn stream(key: u64, count: usize) -> Vec<f64> {
        let mut streams = NormalStreams::new([key]);
        (0..).flat_map(|draw| streams.draw(pulp::Scalar::new(), draw).map(|lane| lane[0])).take(count).collect()
    }

    /// The standard normal distribution function.
    fn phi(x: f64) -> f64 {
        0.5 * libm::erfc(-x / std::f64::consts::SQRT_2)
    }

    #[test]
    fn deviates_have_the_normal_moments() {
        let n = 600_000;
        let z = stream(derive_seed(1, "localization"), n);
        let moment = |k: i32| z.iter().map(|x| x.powi(k)).sum::<f64>() / n as f64;
        // Standard errors at n = 600 000: mean 0.0013, variance 0.0018, skewness 0.0032, kurtosis 0.013;
        // the bounds are about four of them.
        assert!(moment(1).abs() < 0.006, "mean {}", moment(1));
        assert!((moment(2) - 1.0).abs() < 0.008, "variance {}", moment(2));
        assert!(moment(3).abs() < 0.013, "third moment {}", moment(3));
        assert!((moment(4) - 3.0).abs() < 0.055, "fourth moment {}", moment(4));
        let beyond = |t: f64| z.iter().filter(|x| x.abs() > t).count() as f64 / n as f64;
        assert!((beyond(3.0) - 2.0 * phi(-3.0)).abs() < 2.5e-4, "P(|Z| > 3) = {}", beyond(3.0));
    }

    #[test]
    fn deviates_pass_a_kolmogorov_smirnov_test_against_the_normal() {
        for seed in [1, 2, 3] {
            let n = 200_000;
            let mut z = stream(derive_seed(seed, "localization"), n);
            z.sort_by(f64::total_cmp);
            let d = z
                .iter()
                .enumerate()
                .map(|(i, &x)| {
                    let f = phi(x);
                    (f - i as f64 / n as f64).max((i + 1) as f64 / n as f64 - f)
                })
                .fold(0.0, f64::max);
            // The 1 % critical value of D is 1.628/√n.
            let critical = 1.628 / (n as f64).sqrt();
            assert!(d < critical, "seed {seed}: D = {d}, critical {critical}");
        }
    }

    #[test]
    fn successive_deviates_and_neighbouring_streams_are_uncorrelated() {
        let n = 300_000;
        let a = stream(derive_seed(5, "localization"), n);
        let correlation = |x: &[f64], y: &[f64]| {
            let m = x.len() as f64;
            x.iter().zip(y).map(|(p, q)| p * q).sum::<f64>() / m
        };
        // A standard error of 1/√n = 0.0018; four of them.
        let bound = 4.0 / (n as f64).sqrt();
        for lag in 1..=12 {
            let r = correlation(&a[..n - lag], &a[lag..]);
            assert!(r.abs() < bound, "lag {lag}: {r}");
        }
        let squares: Vec<f64> = a.iter().map(|x| x * x - 1.0).collect();
        let r = correlation(&squares[..n - 1], &squares[1..]) / 2.0;
        assert!(r.abs() < bound, "lag-1 correlation of the squares: {r}");
        // Streams of neighbouring noise seeds (the lanes of a genome's scenarios).
        let b = stream(derive_seed(6, "localization"), n);
        assert!(correlation(&a, &b).abs() < bound);
    }

    #[test]
    fn every_lane_width_order_of_draws_and_instruction_set_gives_the_same_deviates() {
        let seeds: [u64; 8] = std::array::from_fn(|l| derive_seed(l as u64, "localization"));
        // In order, then jumping back and far ahead (the batches are refilled wherever a draw falls), on
        // every instruction set the processor has and on scalar ones.
        struct Compare<'a>(&'a mut NormalStreams<8>, &'a mut [NormalStreams<1>; 8]);
        impl pulp::WithSimd for Compare<'_> {
            type Output = ();
            fn with_simd<S: pulp::Simd>(self, simd: S) {
                for draw in (0..20).chain([3, 77, u64::from(u32::MAX) + 3, 5]) {
                    let all = self.0.draw(simd, draw);
                    for (l, lane) in self.1.iter_mut().enumerate() {
                        let one = lane.draw(pulp::Scalar::new(), draw);
                        for k in 0..NORMALS_PER_DRAW {
                            assert_eq!(all[k][l].to_bits(), one[k][0].to_bits(), "draw {draw}, lane {l}, deviate {k}");
                        }
                    }
                }
            }
        }
        for arch in crate::vector::every_arch() {
            let mut eight = NormalStreams::new(seeds);
            let mut ones = seeds.map(|seed| NormalStreams::new([seed]));
            arch.dispatch(Compare(&mut eight, &mut ones));
            let fresh = NormalStreams::new([seeds[2]]).draw(pulp::Scalar::new(), 77);
            assert_eq!(fresh, ones[2].draw(pulp::Scalar::new(), 77), "a fresh stream agrees");
        }
    }
}
