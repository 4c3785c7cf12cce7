//! Transcendental functions without branches, for the simulation loop's lanes.
//!
//! libm's functions branch on their argument (range reduction, special cases), so a loop over lanes that
//! calls them runs lane by lane. These kernels are straight-line arithmetic and bit operations on
//! arguments the loop guarantees to be in range, so a loop over lanes compiles to vector instructions. They
//! are fdlibm's (Sun Microsystems, 1993; the algorithms and coefficients of `e_log.c`, `k_sin.c` and
//! `k_cos.c`, as the `libm` crate ports them) with the branches for arguments outside the stated range
//! removed: on that range they return libm's bits or differ by at most one unit in the last place (the
//! tests state and check the bound). Every lane width runs the same operations, so a result does not
//! depend on how many lanes ran beside it.

// fdlibm's coefficients as published, with more digits than a double holds (they round to the bits
// fdlibm uses), so that they can be compared with its sources.
#![allow(clippy::excessive_precision)]

use pulp::Simd;

use crate::vector::{F64s, Flagged, Mask, chunks, fills};

/// `ln(2)` split so that `k · LN2_HI` is exact for the exponents `ln` meets.
const LN2_HI: f64 = 6.931_471_803_691_238_164_90e-01;
const LN2_LO: f64 = 1.908_214_929_270_587_700_02e-10;
const LG1: f64 = 6.666_666_666_666_735_130e-01;
const LG2: f64 = 3.999_999_999_940_941_908e-01;
const LG3: f64 = 2.857_142_874_366_239_149e-01;
const LG4: f64 = 2.222_219_843_214_978_396e-01;
const LG5: f64 = 1.818_357_216_161_805_012e-01;
const LG6: f64 = 1.531_383_769_920_937_332e-01;
const LG7: f64 = 1.479_819_860_511_658_591e-01;

/// The natural logarithm of a positive, normal, finite `x` (for the loop: a uniform deviate in (0, 1]).
///
/// fdlibm's method: `x = 2^k · m` with `m` in [√½, √2), and `ln m` from `s = (m − 1)/(m + 1)` by a
/// polynomial in `s²`. The split into `k` and `m` is integer arithmetic on the bits (the same adjustment
/// as musl's `log`), and `k` becomes a float through the 2^52 trick, because AVX2 has no 64-bit integer
/// conversion.
#[inline(always)]
pub(crate) fn ln(x: f64) -> f64 {
    const SQRT_HALF_BITS: u64 = 0x3fe6_a09e_667f_3bcd;
    const ONE_BITS: u64 = 0x3ff0_0000_0000_0000;
    const TWO_52: f64 = 4_503_599_627_370_496.0;
    // Adding 1 − √½ to the bits carries into the exponent exactly when the mantissa is at least √2/2·2.
    let shifted = x.to_bits().wrapping_add(ONE_BITS - SQRT_HALF_BITS);
    let biased_exponent = shifted >> 52;
    let k = f64::from_bits(0x4330_0000_0000_0000 | biased_exponent) - (TWO_52 + 1023.0);
    let m = f64::from_bits((shifted & 0x000f_ffff_ffff_ffff) + SQRT_HALF_BITS);
    let f = m - 1.0;
    let hfsq = 0.5 * f * f;
    let s = f / (2.0 + f);
    let z = s * s;
    let w = z * z;
    let t1 = w * (LG2 + w * (LG4 + w * LG6));
    let t2 = z * (LG1 + w * (LG3 + w * (LG5 + w * LG7)));
    let r = t2 + t1;
    s * (hfsq + r) + k * LN2_LO - hfsq + f + k * LN2_HI
}

const S1: f64 = -1.666_666_666_666_663_243_48e-01;
const S2: f64 = 8.333_333_333_322_489_461_24e-03;
const S3: f64 = -1.984_126_982_985_794_931_34e-04;
const S4: f64 = 2.755_731_370_707_006_767_89e-06;
const S5: f64 = -2.505_076_025_340_686_341_95e-08;
const S6: f64 = 1.589_690_995_211_550_102_21e-10;
const C1: f64 = 4.166_666_666_666_660_190_37e-02;
const C2: f64 = -1.388_888_888_887_410_957_49e-03;
const C3: f64 = 2.480_158_728_947_672_941_78e-05;
const C4: f64 = -2.755_731_435_139_066_330_35e-07;
const C5: f64 = 2.087_572_321_298_174_827_90e-09;
const C6: f64 = -1.135_964_755_778_819_482_65e-11;

/// `(cos x, sin x)` for `|x| ≤ π/4`: fdlibm's kernels, which need no range reduction there.
#[inline(always)]
pub(crate) fn cos_sin_quarter(x: f64) -> (f64, f64) {
    let z = x * x;
    let w = z * z;
    let r = S2 + z * (S3 + z * S4) + z * w * (S5 + z * S6);
    let sin = x + z * x * (S1 + z * r);
    let r = z * (C1 + z * (C2 + z * C3)) + w * w * (C4 + z * (C5 + z * C6));
    let hz = 0.5 * z;
    let one_minus_hz = 1.0 - hz;
    let cos = one_minus_hz + (((1.0 - one_minus_hz) - hz) + z * r);
    (cos, sin)
}

/// fdlibm's `__rem_pio2` constants: π/2 in a 33-bit head and its tail, `2/π` (fdlibm's `invpio2`,
/// 0x3FE45F30_6DC9C883, which is the standard library's rounding of it), and 1.5 · 2⁵² (adding and
/// subtracting it rounds to an integer).
const PIO2_1: f64 = 1.570_796_326_734_125_614_17e+00;
const PIO2_1T: f64 = 6.077_100_506_506_192_249_32e-11;
const INV_PIO2: f64 = std::f64::consts::FRAC_2_PI;
const TO_INT: f64 = 1.5 / f64::EPSILON;

/// The double whose high word is `high` and low word zero: libm tests `|x|`'s high word against
/// constants, which on non-negative doubles is comparing `|x|` with these.
const fn high_word(high: u64) -> f64 {
    f64::from_bits(high << 32)
}

/// `(sin x, cos x)` in every lane, bit for bit `libm::sincos` (which is `libm::sin` and `libm::cos`)
/// where the returned mask is false; where it is true the lane needs libm itself.
///
/// libm's reduction by π/2 takes one of three forms by the size of `|x|`: none up to π/4; up to 9π/4 a
/// quadrant `n` chosen by comparing the high word with four constants; beyond that, up to 2²⁰·π/2,
/// `n = rint(x · 2/π)`. Both reduced forms then compute `y₀ = (x − n·π/2₁) − n·π/2₁ₜ` and its tail
/// `y₁` with the same operations, so every lane computes them with its own `n` (the constants `n·π/2₁`
/// are exact products, `n·π/2₁ₜ` the product libm's constant folding rounds, as here). Then fdlibm's
/// `k_sin` and `k_cos` of `(y₀, y₁)` and the quadrant's swap and signs. The mask marks what this does
/// not transcribe: the three high words where libm switches to the large form because of cancellation,
/// the large form's second and third rounds (when `y₀` lost more than 16 bits of `x`'s exponent),
/// arguments beyond 2²⁰·π/2, infinities and NaN — for the simulation's angles, almost never.
#[inline(always)]
pub(crate) fn sin_cos<S: Simd>(x: F64s<S>) -> (F64s<S>, F64s<S>, Mask<S>) {
    let c = |value: f64| F64s::splat_like(x, value);
    let ax = x.abs();
    let in_high_word = |high: u64| ax.ge(c(high_word(high))) & ax.lt(c(high_word(high + 1)));
    let tiny = ax.lt(c(high_word(0x3e46a09e)));
    let quarter = ax.lt(c(high_word(0x3fe921fb + 1)));
    let small = ax.lt(c(high_word(0x401c463b + 1)));
    let medium = ax.lt(c(high_word(0x413921fb)));
    // The quadrant of libm's small form: ±1 to ~3π/4, ±2 to ~5π/4, ±3 to ~7π/4, ±4 to ~9π/4.
    let small_quadrant = ax.lt(c(high_word(0x4002d97c + 1))).select(
        c(1.0),
        ax.lt(c(high_word(0x400f6a7a + 1))).select(c(2.0), ax.lt(c(high_word(0x4015fdbc + 1))).select(c(3.0), c(4.0))),
    );
    let rounded = (x * INV_PIO2 + TO_INT) - TO_INT;
    let n = quarter.select(c(0.0), small.select(small_quadrant.copysign(x), rounded));
    let r = x - n * PIO2_1;
    let w = n * PIO2_1T;
    let y0 = quarter.select(x, r - w);
    let y1 = quarter.select(c(0.0), (r - y0) - w);
    // The large form's first round is not enough when y₀'s exponent is more than 16 below x's.
    let second_round = !small & y0.abs().lt(ax.and_bits(0x7ff0_0000_0000_0000) * f64::from_bits(0x3ef0_0000_0000_0000));
    let cancellation =
        in_high_word(0x3ff921fb) | in_high_word(0x400921fb) | in_high_word(0x4012d97c) | in_high_word(0x401921fb);
    let libm_needed = second_round | cancellation | !medium | x.is_nan();
    // fdlibm's k_sin (with its tail for a reduced argument) and k_cos.
    let z = y0 * y0;
    let w = z * z;
    let r = S2 + z * (S3 + z * S4) + z * w * (S5 + z * S6);
    let v = z * y0;
    let sin = quarter.select(y0 + v * (S1 + z * r), y0 - ((z * (0.5 * y1 - v * r) - y1) - v * S1));
    let r = z * (C1 + z * (C2 + z * C3)) + w * w * (C4 + z * (C5 + z * C6));
    let hz = 0.5 * z;
    let w = 1.0 - hz;
    let cos = w + (((1.0 - w) - hz) + (z * r - y0 * y1));
    // The quadrant n mod 4 (n − 4·⌊n/4⌋, exact: ⌊n/4⌋ is n/4 − 3/8 rounded, which has no ties).
    let quadrant = n - 4.0 * (((n * 0.25 - 0.375) + TO_INT) - TO_INT);
    let odd = quadrant.eq(c(1.0)) | quadrant.eq(c(3.0));
    let (sin_out, cos_out) = (odd.select(cos, sin), odd.select(sin, cos));
    let sin_out = quadrant.ge(c(2.0)).select(-sin_out, sin_out);
    let cos_out = (quadrant.eq(c(1.0)) | quadrant.eq(c(2.0))).select(-cos_out, cos_out);
    (tiny.select(x, sin_out), tiny.select(c(1.0), cos_out), libm_needed)
}

/// `libm::sincos` of every lane of `x`: [`sin_cos`] in `S`'s vectors, in a function compiled for them,
/// and libm for the lanes it leaves to libm — and for all of them when they do not fill a register (on
/// `pulp::Scalar` the kernel's selects compute what libm's branches skip).
pub(crate) fn sin_cos_lanes<S: Simd, const W: usize>(simd: S, x: &[f64; W]) -> ([f64; W], [f64; W]) {
    struct SinCos<'a, const W: usize>(&'a [f64; W]);
    impl<const W: usize> pulp::WithSimd for SinCos<'_, W> {
        type Output = ([f64; W], [f64; W]);
        #[inline(always)]
        fn with_simd<S: Simd>(self, simd: S) -> Self::Output {
            sin_cos_of(simd, self.0)
        }
    }
    if !fills::<S, W>() {
        return libm_sin_cos(x);
    }
    simd.vectorize(SinCos(x))
}

#[inline(always)]
fn sin_cos_of<S: Simd, const W: usize>(simd: S, x: &[f64; W]) -> ([f64; W], [f64; W]) {
    let (mut sin, mut cos) = ([0.0; W], [0.0; W]);
    let mut libm_needed = Flagged::<W>::none();
    for chunk in 0..chunks::<S, W>() {
        let (s, c, needed) = sin_cos(F64s::load(simd, x, chunk));
        s.store(&mut sin, chunk);
        c.store(&mut cos, chunk);
        libm_needed.mark(needed, chunk);
    }
    for l in libm_needed.lanes() {
        (sin[l], cos[l]) = libm::sincos(x[l]);
    }
    (sin, cos)
}

/// `libm::sincos` of every lane, one by one.
fn libm_sin_cos<const W: usize>(x: &[f64; W]) -> ([f64; W], [f64; W]) {
    let both = x.map(libm::sincos);
    (both.map(|(sin, _)| sin), both.map(|(_, cos)| cos))
}

/// fdlibm's `atan(x)` at the breakpoints of its argument reduction: `atan(0.5)`, `atan(1)`, `atan(1.5)`,
/// `atan(∞)`, each as a high part and the low part the high part misses. (Two of the high parts are π/4
/// and π/2 to the bit; fdlibm's digits are kept, to compare with its source.)
#[allow(clippy::approx_constant)]
const ATAN_HI: [f64; 4] = [
    4.636_476_090_008_060_935_15e-01,
    7.853_981_633_974_482_789_99e-01,
    9.827_937_232_473_290_540_82e-01,
    1.570_796_326_794_896_558_00e+00,
];
const ATAN_LO: [f64; 4] = [
    2.269_877_745_296_168_709_24e-17,
    3.061_616_997_868_383_017_93e-17,
    1.390_331_103_123_099_845_16e-17,
    6.123_233_995_736_766_035_87e-17,
];
/// fdlibm's odd polynomial for `atan` on `|x| < 7/16`.
const AT: [f64; 11] = [
    3.333_333_333_333_293_180_27e-01,
    -1.999_999_999_987_648_324_76e-01,
    1.428_571_427_250_346_637_11e-01,
    -1.111_111_040_546_235_578_80e-01,
    9.090_887_133_436_506_561_96e-02,
    -7.691_876_205_044_829_994_95e-02,
    6.661_073_137_387_531_206_69e-02,
    -5.833_570_133_790_573_486_45e-02,
    4.976_877_994_615_932_360_17e-02,
    -3.653_157_274_421_691_552_70e-02,
    1.628_582_011_536_578_236_23e-02,
];

/// `atan(x)` for every `x`, bit for bit `libm::atan`, in every lane of a vector: fdlibm's reduction
/// computed for all five of its intervals at once and the interval's numerator, denominator and
/// constants selected, so that one division and one polynomial serve every lane. On each interval it
/// performs exactly libm's operations in libm's order, so its bits are libm's by construction (the test
/// checks two million arguments over every binade it reduces differently, and the intervals' edges).
///
/// The loop's arguments (tangents of steering angles) are nearly always below 7/16, where libm reduces
/// nothing: when every lane's is, only that interval is computed (the same operations, so the same bits).
#[inline(always)]
pub(crate) fn atan<S: Simd>(x: F64s<S>) -> F64s<S> {
    let c = |value: f64| F64s::splat_like(x, value);
    let ax = x.abs();
    // libm compares the high word of |x|'s bits with these; on non-negative doubles that is comparing
    // the doubles themselves with the doubles whose high word they are (NaN falls through every test and
    // is returned at the end).
    let below_2_pow_minus_27 = ax.lt(c(f64::from_bits(0x3e40_0000_0000_0000)));
    let below_7_16 = ax.lt(c(0.4375));
    if !(!below_7_16).any() {
        return below_2_pow_minus_27.select(x, x - x * atan_series(x));
    }
    let below_11_16 = ax.lt(c(0.6875));
    let below_19_16 = ax.lt(c(1.1875));
    let below_39_16 = ax.lt(c(2.4375));
    let below_2_pow_66 = ax.lt(c(f64::from_bits(0x4410_0000_0000_0000)));
    // The intervals from the last: [39/16, 2^66), [19/16, 39/16), [11/16, 19/16), [7/16, 11/16).
    let pick = |candidates: [F64s<S>; 4]| {
        let v = below_39_16.select(candidates[2], candidates[3]);
        let v = below_19_16.select(candidates[1], v);
        below_11_16.select(candidates[0], v)
    };
    let numerator = pick([2. * ax - 1., ax - 1., ax - 1.5, c(-1.)]);
    let denominator = pick([2. + ax, ax + 1., 1. + 1.5 * ax, ax]);
    let hi = pick(ATAN_HI.map(c));
    let lo = pick(ATAN_LO.map(c));
    let reduced = below_7_16.select(x, numerator / denominator);
    let series = atan_series(reduced);
    let near_zero = reduced - reduced * series;
    let magnitude = hi - (reduced * series - lo - reduced);
    // libm's value beyond 2^66, with its addend (which rounds away).
    let magnitude = below_2_pow_66.select(magnitude, c(ATAN_HI[3] + f64::from_bits(0x0380_0000)));
    // libm negates a positive magnitude for a negative `x`: the magnitude with `x`'s sign.
    let reduced_result = magnitude.copysign(x);
    (below_2_pow_minus_27 | x.is_nan()).select(x, below_7_16.select(near_zero, reduced_result))
}

/// fdlibm's `s1 + s2`: the odd and even halves of its polynomial in the reduced argument's square.
#[inline(always)]
fn atan_series<S: Simd>(reduced: F64s<S>) -> F64s<S> {
    let z = reduced * reduced;
    let w = z * z;
    let s1 = z * (AT[0] + w * (AT[2] + w * (AT[4] + w * (AT[6] + w * (AT[8] + w * AT[10])))));
    let s2 = w * (AT[1] + w * (AT[3] + w * (AT[5] + w * (AT[7] + w * AT[9]))));
    s1 + s2
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Distance in units in the last place between two finite doubles of the same sign.
    fn ulps(a: f64, b: f64) -> u64 {
        if a == b {
            return 0;
        }
        assert_eq!(a.is_sign_negative(), b.is_sign_negative(), "{a} {b}");
        a.to_bits().abs_diff(b.to_bits())
    }

    #[test]
    fn ln_is_within_one_ulp_of_libm_on_the_unit_interval_and_beyond() {
        let mut worst = 0;
        // Every binade a 52-bit uniform deviate reaches (2^-53 to 1), with pseudo-random mantissas, and
        // a few beyond it.
        for k in 0..2_000_000u64 {
            let exponent = 1023 - 53 + k % 58;
            let x = f64::from_bits((exponent << 52) | (crate::rng::splitmix64(k) & 0x000f_ffff_ffff_ffff));
            worst = worst.max(ulps(ln(x), libm::log(x)));
        }
        for x in [1.0, 0.5, 2f64.powi(-52), 1.0 - f64::EPSILON / 2.0, 0.75, 1e10, std::f64::consts::E] {
            worst = worst.max(ulps(ln(x), libm::log(x)));
        }
        assert!(worst <= 1, "{worst} ulps");
        assert_eq!(ln(1.0), 0.0);
    }

    #[test]
    fn cos_sin_quarter_is_within_one_ulp_of_libm() {
        let quarter = std::f64::consts::FRAC_PI_4;
        let mut worst = (0, 0);
        for k in -1_000_000..=1_000_000 {
            let x = quarter * k as f64 / 1_000_000.0;
            let (c, s) = cos_sin_quarter(x);
            worst.0 = worst.0.max(ulps(c, libm::cos(x)));
            worst.1 = worst.1.max(ulps(s, libm::sin(x)));
        }
        assert!(worst.0 <= 1 && worst.1 <= 1, "{worst:?} ulps");
    }

    /// Eight arguments from `k` on: pseudo-random mantissas, both signs, and exponents cycling through the
    /// `binades` binades from 2^-40 up.
    fn binade_arguments(k: u64, binades: u64) -> [f64; 8] {
        std::array::from_fn(|i| {
            let k = k + i as u64;
            let exponent = 1023 - 40 + k % binades;
            let sign = (k & 1) << 63;
            f64::from_bits(sign | (exponent << 52) | (crate::rng::splitmix64(k) & 0x000f_ffff_ffff_ffff))
        })
    }

    /// `sin_cos` on every lane of `xs`, in `S`'s vectors: the sines, cosines and whether libm is needed.
    struct SinCos<'a>(&'a [f64; 8]);

    impl pulp::WithSimd for SinCos<'_> {
        type Output = [[f64; 8]; 3];
        fn with_simd<S: Simd>(self, simd: S) -> [[f64; 8]; 3] {
            let mut out = [[0.0; 8]; 3];
            for chunk in 0..crate::vector::chunks::<S, 8>() {
                let (sin, cos, libm_needed) = sin_cos(F64s::load(simd, self.0, chunk));
                sin.store(&mut out[0], chunk);
                cos.store(&mut out[1], chunk);
                libm_needed.select(F64s::splat(simd, 1.0), F64s::splat(simd, 0.0)).store(&mut out[2], chunk);
            }
            out
        }
    }

    /// Checks `sin_cos` against libm on `xs` on every instruction set; returns how many lanes needed libm.
    fn assert_sin_cos_is_libms(xs: &[f64; 8]) -> usize {
        let mut needed = 0;
        for arch in crate::vector::every_arch() {
            let [sin, cos, libm_needed] = arch.dispatch(SinCos(xs));
            for l in 0..8 {
                if libm_needed[l] != 0.0 {
                    needed += 1;
                    continue;
                }
                let (s, c) = libm::sincos(xs[l]);
                assert_eq!((sin[l].to_bits(), cos[l].to_bits()), (s.to_bits(), c.to_bits()), "{:e}", xs[l]);
            }
        }
        needed
    }

    #[test]
    fn sin_cos_is_libms_bit_for_bit_where_it_does_not_ask_for_libm() {
        assert_eq!(INV_PIO2.to_bits(), 0x3fe4_5f30_6dc9_c883, "fdlibm's invpio2");
        // Every binade from 2^-40 to 2^24 with pseudo-random mantissas and both signs (no reduction, the
        // small and the large form), and angles of a few turns densely.
        for k in (0..2_000_000u64).step_by(8) {
            assert_sin_cos_is_libms(&binade_arguments(k, 65));
        }
        // Headings of a few turns either way, densely: libm's second round (y₀ within 2⁻¹⁶·2^⌊log₂|x|⌋ of
        // zero) and its switches of form are all that ask for libm, a few lanes in ten thousand.
        let mut needed = 0;
        for k in (0..2_000_000u64).step_by(8) {
            let turns: [f64; 8] = std::array::from_fn(|i| (k + i as u64) as f64 * 1.3e-5 - 13.0);
            needed += assert_sin_cos_is_libms(&turns);
        }
        assert!(needed < 2 * 2_000_000 / 1000, "{needed} of {} lanes needed libm", 2 * 2_000_000);
        // The edges of every form and quadrant, and the high words where libm changes form.
        let edges = [
            0x3e46a09e, 0x3fe921fb, 0x3ff921fb, 0x4002d97c, 0x400921fb, 0x400f6a7a, 0x4012d97c, 0x4015fdbc, 0x401921fb,
            0x401c463b, 0x413921fb,
        ];
        for high in edges {
            let at = high_word(high);
            let above = high_word(high + 1);
            assert_sin_cos_is_libms(&[
                at,
                at.next_down(),
                above,
                above.next_down(),
                -at,
                -above.next_down(),
                0.0,
                -0.0,
            ]);
        }
        for arch in crate::vector::every_arch() {
            let [sin, cos, needed] = arch.dispatch(SinCos(&[f64::NAN, f64::INFINITY, 1e300, 1.0, 0.0, 0.0, 0.0, 0.0]));
            assert_eq!(needed[..4], [1.0, 1.0, 1.0, 0.0]);
            assert_eq!((sin[4], cos[4]), (0.0, 1.0));
        }
    }

    /// `atan` on every lane of `xs`, in `S`'s vectors.
    struct Atan<'a>(&'a [f64; 8]);

    impl pulp::WithSimd for Atan<'_> {
        type Output = [f64; 8];
        fn with_simd<S: Simd>(self, simd: S) -> [f64; 8] {
            let mut out = [0.0; 8];
            for chunk in 0..crate::vector::chunks::<S, 8>() {
                atan(F64s::load(simd, self.0, chunk)).store(&mut out, chunk);
            }
            out
        }
    }

    fn assert_atan_is_libms(xs: &[f64; 8]) {
        for arch in crate::vector::every_arch() {
            let got = arch.dispatch(Atan(xs));
            for (x, y) in xs.iter().zip(got) {
                assert_eq!(y.to_bits(), libm::atan(*x).to_bits(), "{x:e}");
            }
        }
    }

    #[test]
    fn atan_is_libms_bit_for_bit_everywhere() {
        // Every binade from 2^-40 to 2^80 with pseudo-random mantissas and both signs: all five reduction
        // intervals, the tiny and huge cases and their edges.
        for k in (0..2_000_000u64).step_by(8) {
            assert_atan_is_libms(&binade_arguments(k, 121));
        }
        let edges = [0.0, 2f64.powi(-27), 0.4375, 0.6875, 1.1875, 2.4375, 2f64.powi(66), f64::INFINITY, 1e-310];
        for edge in edges {
            assert_atan_is_libms(&[
                edge,
                edge.next_down(),
                edge.next_up(),
                -edge,
                -edge.next_up(),
                -edge.next_down(),
                1.0,
                -1.0,
            ]);
        }
        assert!(
            crate::vector::every_arch()
                .into_iter()
                .all(|arch| arch.dispatch(Atan(&[f64::NAN; 8])).iter().all(|y| y.is_nan()))
        );
    }
}
