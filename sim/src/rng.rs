//! Seeded randomness with a documented, platform-independent derivation.
//!
//! Every random number in evoadapt comes from a [`SimRng`], a ChaCha8 stream whose output is fixed by the
//! `rand_chacha` crate's specification (it does not change between platforms or releases of that crate),
//! except the localization error's normal deviates, which come from the counter-based streams of
//! [`crate::noise`] (Philox4x32-10, keyed by seeds derived here). Independent streams are derived from one
//! seed with [`derive_seed`]:
//!
//! ```text
//! derive_seed(seed, label) = splitmix64(seed ^ fnv1a64(label))
//! ```
//!
//! so that, for example, the path of a scenario and its localization noise never share a stream, and adding a
//! new consumer of randomness never shifts the numbers an existing one draws. Uniform floats take the top 53
//! bits of a `u64`; normal deviates use a 256-layer ziggurat whose tables and tail use the `libm` crate, so
//! the same seed gives bit-identical numbers on every machine.

use rand_chacha::ChaCha8Rng;
use rand_core::{RngCore, SeedableRng};

/// The 64-bit FNV-1a hash of a label, used to name derived streams.
const fn fnv1a64(label: &str) -> u64 {
    let bytes = label.as_bytes();
    let mut hash = 0xcbf2_9ce4_8422_2325_u64;
    let mut i = 0;
    while i < bytes.len() {
        hash ^= bytes[i] as u64;
        hash = hash.wrapping_mul(0x0000_0100_0000_01b3);
        i += 1;
    }
    hash
}

/// The SplitMix64 finalizer: a bijective mix that spreads every input bit over the output.
pub const fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// Derives the seed of an independent stream named `label` from `seed`.
pub const fn derive_seed(seed: u64, label: &str) -> u64 {
    splitmix64(seed ^ fnv1a64(label))
}

/// Derives the seed of the `index`-th member of a family of streams named `label` (per generation, per
/// scenario, ...).
pub const fn derive_indexed_seed(seed: u64, label: &str, index: u64) -> u64 {
    splitmix64(derive_seed(seed, label) ^ splitmix64(index))
}

/// Where the ziggurat's base layer meets the tail (Marsaglia & Tsang, 256 layers).
const ZIGGURAT_R: f64 = 3.654_152_885_361_009;
/// The area of each ziggurat layer.
const ZIGGURAT_AREA: f64 = 0.004_928_673_233_99;

/// Layer edges `x[i]` (decreasing, `x[1] = R`, `x[256] = 0`) and `f[i] = exp(−x[i]²/2)`, computed once with
/// `libm` so they are the same on every machine.
fn ziggurat_tables() -> &'static ([f64; 257], [f64; 257]) {
    static TABLES: std::sync::OnceLock<([f64; 257], [f64; 257])> = std::sync::OnceLock::new();
    TABLES.get_or_init(|| {
        let pdf = |x: f64| libm::exp(-0.5 * x * x);
        let mut x = [0.0; 257];
        x[0] = ZIGGURAT_AREA / pdf(ZIGGURAT_R);
        x[1] = ZIGGURAT_R;
        for i in 1..255 {
            x[i + 1] = (-2.0 * libm::log(ZIGGURAT_AREA / x[i] + pdf(x[i]))).sqrt();
        }
        x[256] = 0.0;
        let mut f = [0.0; 257];
        for i in 0..257 {
            f[i] = pdf(x[i]);
        }
        (x, f)
    })
}

/// A seeded, portable random stream.
#[derive(Debug, Clone)]
pub struct SimRng {
    inner: ChaCha8Rng,
    /// The ziggurat's tables, looked up once per stream rather than once per normal deviate.
    ziggurat: &'static ([f64; 257], [f64; 257]),
}

impl SimRng {
    /// A stream seeded with `seed` (use [`derive_seed`] to make independent ones).
    pub fn new(seed: u64) -> Self {
        Self { inner: ChaCha8Rng::seed_from_u64(seed), ziggurat: ziggurat_tables() }
    }

    /// The next raw 64-bit value.
    pub fn next_u64(&mut self) -> u64 {
        self.inner.next_u64()
    }

    /// A uniform deviate in `[0, 1)` with 53 random bits.
    pub fn uniform(&mut self) -> f64 {
        ((self.next_u64() >> 11) as i64) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// A uniform deviate in `[low, high)`.
    pub fn uniform_in(&mut self, low: f64, high: f64) -> f64 {
        low + (high - low) * self.uniform()
    }

    /// A uniform index in `0..n` (Lemire's multiply-shift; the tiny bias for huge `n` is irrelevant here).
    ///
    /// # Panics
    /// If `n` is zero.
    pub fn index(&mut self, n: usize) -> usize {
        assert!(n > 0, "SimRng::index needs a non-empty range");
        ((self.next_u64() as u128 * n as u128) >> 64) as usize
    }

    /// `true` with probability `p`.
    pub fn chance(&mut self, p: f64) -> bool {
        self.uniform() < p
    }

    /// A standard normal deviate (256-layer ziggurat; tables and tail use `libm`).
    ///
    /// The usual case (about 99 % of draws: the candidate lies inside its layer's rectangle) is small and
    /// inlined; the rest, which calls libm, is a separate cold function, so that the usual case does not
    /// pay for saving the registers the libm calls need.
    #[inline]
    pub fn normal(&mut self) -> f64 {
        let (bits, candidate) = self.ziggurat_candidate();
        let layer = (bits & 0xff) as usize;
        if candidate.abs() < self.ziggurat.0[layer + 1] {
            return candidate;
        }
        self.normal_outside_rectangle(bits, candidate)
    }

    /// A layer and a candidate: the low 8 bits of a draw pick the layer, the top 53 bits make a uniform
    /// deviate in (-1, 1) that scales the layer's edge.
    #[inline(always)]
    fn ziggurat_candidate(&mut self) -> (u64, f64) {
        let bits = self.next_u64();
        let layer = (bits & 0xff) as usize;
        // `bits >> 11` is below 2^53, so converting it through i64 is exact and takes one instruction
        // (there is no unsigned 64-bit conversion before AVX-512).
        let u = 2.0 * (((bits >> 11) as i64) as f64 + 0.5) * (1.0 / (1u64 << 53) as f64) - 1.0;
        (bits, u * self.ziggurat.0[layer])
    }

    /// The ziggurat's rare cases, from a first candidate outside its layer's rectangle: the tail beyond R,
    /// the wedge test, and new draws after a rejection.
    #[cold]
    #[inline(never)]
    fn normal_outside_rectangle(&mut self, mut bits: u64, mut candidate: f64) -> f64 {
        let (x, f) = self.ziggurat;
        loop {
            let layer = (bits & 0xff) as usize;
            if candidate.abs() < x[layer + 1] {
                return candidate;
            }
            if layer == 0 {
                // The base layer's part beyond R: Marsaglia's exact tail method.
                loop {
                    let t = -libm::log(1.0 - self.uniform()) / ZIGGURAT_R;
                    let y = -libm::log(1.0 - self.uniform());
                    if 2.0 * y >= t * t {
                        return (ZIGGURAT_R + t).copysign(candidate);
                    }
                }
            }
            if f[layer + 1] + (f[layer] - f[layer + 1]) * self.uniform() < libm::exp(-0.5 * candidate * candidate) {
                return candidate;
            }
            (bits, candidate) = self.ziggurat_candidate();
        }
    }

    /// An exponential deviate with the given mean.
    pub fn exponential(&mut self, mean: f64) -> f64 {
        // 1 - U lies in (0, 1], so the logarithm is finite.
        -mean * libm::log(1.0 - self.uniform())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn derived_streams_differ_and_repeat() {
        assert_eq!(derive_seed(1, "path"), derive_seed(1, "path"));
        assert_ne!(derive_seed(1, "path"), derive_seed(1, "noise"));
        assert_ne!(derive_seed(1, "path"), derive_seed(2, "path"));
        assert_ne!(derive_indexed_seed(1, "gen", 0), derive_indexed_seed(1, "gen", 1));
    }

    #[test]
    fn uniform_stays_in_unit_interval_and_normal_has_unit_variance() {
        let mut rng = SimRng::new(42);
        let n = 20_000;
        let mut sum = 0.0;
        let mut sum_sq = 0.0;
        for _ in 0..n {
            let u = rng.uniform();
            assert!((0.0..1.0).contains(&u));
            let z = rng.normal();
            sum += z;
            sum_sq += z * z;
        }
        let mean = sum / n as f64;
        let var = sum_sq / n as f64 - mean * mean;
        assert!(mean.abs() < 0.03, "mean {mean}");
        assert!((var - 1.0).abs() < 0.05, "variance {var}");
    }

    #[test]
    fn normal_tails_match_the_gaussian() {
        let mut rng = SimRng::new(3);
        let n = 400_000;
        let samples: Vec<f64> = (0..n).map(|_| rng.normal()).collect();
        let beyond = |t: f64| samples.iter().filter(|z| z.abs() > t).count() as f64 / n as f64;
        // P(|Z| > 1) = 0.3173, P(|Z| > 2) = 0.0455, P(|Z| > 3.654) = 2.58e-4 (the ziggurat's tail region).
        assert!((beyond(1.0) - 0.3173).abs() < 0.004, "{}", beyond(1.0));
        assert!((beyond(2.0) - 0.0455).abs() < 0.0015, "{}", beyond(2.0));
        assert!((beyond(3.654) - 2.58e-4).abs() < 1.2e-4, "{}", beyond(3.654));
        let kurtosis = samples.iter().map(|z| z.powi(4)).sum::<f64>() / n as f64;
        assert!((kurtosis - 3.0).abs() < 0.06, "fourth moment {kurtosis}");
    }

    #[test]
    fn index_covers_range() {
        let mut rng = SimRng::new(7);
        let mut seen = [false; 5];
        for _ in 0..200 {
            seen[rng.index(5)] = true;
        }
        assert!(seen.iter().all(|&s| s));
    }
}
