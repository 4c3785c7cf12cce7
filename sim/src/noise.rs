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
//! `r (cos θ, sin θ)` with `r = √(−2 ln u₁)` and the kernels of [`crate::lanemath`]. 32-bit words cut the
//! distribution off at `√(−2 ln 2⁻³²)` ≈ 6.66, a tail probability of 3·10⁻¹¹ (once in 400 years of
//! simulated localization at 20 Hz), and resolve the angle to 2π/2³²; 52-bit uniforms would take a
//! third block per draw for nothing a simulation can see.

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

/// The keys of `W` streams, one per lane, as Philox's rounds read them: `rounds[r][word][b][lane]` is
/// word `word` of round `r`'s key (the Weyl sequence `key + r·W`) for block `b` of a draw of the lane's
/// stream (the same for both blocks: stored twice, so that the rounds run over every (block, lane) in one
/// loop). It depends on the stream only and so is computed once; it is held in 64-bit lanes like the
/// counter words.
#[derive(Debug, Clone)]
pub(crate) struct StreamKeys<const W: usize> {
    rounds: [[[[u64; W]; BLOCKS]; 2]; 10],
}

impl<const W: usize> StreamKeys<W> {
    /// The keys of the streams whose 64-bit seeds are `seeds` (low word first).
    pub(crate) fn new(seeds: [u64; W]) -> Self {
        Self {
            rounds: std::array::from_fn(|r| {
                let r = r as u32;
                let low = seeds.map(|seed| u64::from((seed as u32).wrapping_add(r.wrapping_mul(PHILOX_W0))));
                let high = seeds.map(|seed| u64::from(((seed >> 32) as u32).wrapping_add(r.wrapping_mul(PHILOX_W1))));
                [[low; BLOCKS], [high; BLOCKS]]
            }),
        }
    }
}

/// Philox4x32-10 of blocks `[draw, draw >> 32, b, 0]`, `b` = 0 and 1, under every lane's key:
/// `[word][b][lane]`. Each round is one loop over every (block, lane), which compiles to vector
/// multiplications — for one lane too, whose two blocks fill a 128-bit vector.
#[inline(always)]
fn philox_blocks<const W: usize>(draw: u64, keys: &StreamKeys<W>) -> [[[u64; W]; BLOCKS]; 4] {
    // The words are held in 64-bit lanes: AVX2 multiplies 32-bit halves of 64-bit lanes into 64-bit
    // products (`vpmuludq`) and has no cheap way to narrow 64-bit lanes back to 32 bits between rounds.
    const LOW: u64 = 0xffff_ffff;
    let mut words = [
        [[draw & LOW; W]; BLOCKS],
        [[draw >> 32; W]; BLOCKS],
        std::array::from_fn(|b| [b as u64; W]),
        [[0; W]; BLOCKS],
    ];
    for [k0, k1] in &keys.rounds {
        let [c0, c1, c2, c3] = &mut words;
        let (c0, c1, c2, c3) =
            (c0.as_flattened_mut(), c1.as_flattened_mut(), c2.as_flattened_mut(), c3.as_flattened_mut());
        let (k0, k1) = (k0.as_flattened(), k1.as_flattened());
        for i in 0..BLOCKS * W {
            let p0 = (c0[i] & LOW) * u64::from(PHILOX_M0);
            let p1 = (c2[i] & LOW) * u64::from(PHILOX_M1);
            (c0[i], c1[i], c2[i], c3[i]) = ((p1 >> 32) ^ c1[i] ^ k0[i], p1 & LOW, (p0 >> 32) ^ c3[i] ^ k1[i], p0 & LOW);
        }
    }
    words
}

/// The Philox4x32-10 block of `counter` under `key` (Random123's `philox4x32` with its default ten rounds).
pub fn philox4x32_10(counter: [u32; 4], key: [u32; 2]) -> [u32; 4] {
    let keys = StreamKeys::new([u64::from(key[0]) | u64::from(key[1]) << 32]);
    let mut c = counter.map(u64::from);
    for [k0, k1] in &keys.rounds {
        let p0 = c[0] * u64::from(PHILOX_M0);
        let p1 = c[2] * u64::from(PHILOX_M1);
        c = [(p1 >> 32) ^ c[1] ^ k0[0][0], p1 & 0xffff_ffff, (p0 >> 32) ^ c[3] ^ k1[0][0], p0 & 0xffff_ffff];
    }
    c.map(|word| word as u32)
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

/// The deviates of draw `draw` of the streams keyed `keys`, one stream per lane: `[k][lane]` is the
/// `k`-th of the draw's [`NORMALS_PER_DRAW`] deviates of that lane. Block `[draw, draw >> 32, b, 0]` for
/// `b` = 0 gives deviates 0–3 (words 0 and 1, then 2 and 3) and `b` = 1 deviates 4 and 5 (words 0 and 1;
/// the block's other half is unused).
#[inline(always)]
pub(crate) fn normals<const W: usize>(keys: &StreamKeys<W>, draw: u64) -> [[f64; W]; NORMALS_PER_DRAW] {
    let [w0, w1, w2, w3] = philox_blocks(draw, keys);
    // Pair p of lane l: its radius and angle words.
    let radius: [[u32; W]; PAIRS] = [w0[0], w2[0], w0[1]].map(|words| words.map(|w| w as u32));
    let angle: [[u32; W]; PAIRS] = [w1[0], w3[0], w1[1]].map(|words| words.map(|w| w as u32));
    let mut first = [[0.0; W]; PAIRS];
    let mut second = [[0.0; W]; PAIRS];
    {
        let (radius, angle) = (radius.as_flattened(), angle.as_flattened());
        let (first, second) = (first.as_flattened_mut(), second.as_flattened_mut());
        for i in 0..PAIRS * W {
            (first[i], second[i]) = box_muller(radius[i], angle[i]);
        }
    }
    [first[0], second[0], first[1], second[1], first[2], second[2]]
}

/// A uniform deviate in [0, 1) (52 bits) of draw `draw` of the stream keyed `key`, from the draw's third
/// block, which [`normals`] does not use.
pub(crate) fn uniform(key: &StreamKeys<1>, draw: u64) -> f64 {
    let seed = key.rounds[0][0][0][0] | key.rounds[0][1][0][0] << 32;
    let [a, b, ..] = philox4x32_10([draw as u32, (draw >> 32) as u32, 2, 0], [seed as u32, (seed >> 32) as u32]);
    f64::from_bits(0x3ff0_0000_0000_0000 | (u64::from(a) | u64::from(b) << 32) >> 12) - 1.0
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
        let keys = StreamKeys::new([key]);
        (0..).flat_map(|draw| normals(&keys, draw).map(|lane| lane[0])).take(count).collect()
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
    fn every_lane_width_gives_each_lane_its_own_stream() {
        let seeds: [u64; 8] = std::array::from_fn(|l| derive_seed(l as u64, "localization"));
        let keys = StreamKeys::new(seeds);
        for draw in [0, 1, 77, u64::from(u32::MAX) + 3] {
            let eight = normals(&keys, draw);
            for l in 0..8 {
                let one = normals(&StreamKeys::new([seeds[l]]), draw);
                for k in 0..NORMALS_PER_DRAW {
                    assert_eq!(eight[k][l].to_bits(), one[k][0].to_bits(), "draw {draw}, lane {l}, deviate {k}");
                }
            }
        }
    }
}
