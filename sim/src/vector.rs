//! Lane arithmetic in vector registers: `[f64; W]` arrays (one entry per lane of a lockstep evaluation)
//! loaded in chunks of `S`'s width and computed with operators, so that a kernel reads like the scalar
//! expression it transcribes.
//!
//! # Why not leave it to the compiler
//! The compiler vectorizes a loop over lanes only when it can prove every branch a select and finds no
//! better pairing inside one lane; on the controller's and the projections' loops it did neither (each
//! lane ran on its own, half of a register's lanes pairing two terms of one polynomial). Written here,
//! the lanes are the vector lanes by construction.
//!
//! # Why the bits are the same
//! Every operator is one IEEE-754 operation per lane (`+ − × ÷ √`, comparisons, selects, sign-bit
//! masks), exactly what the scalar expression performs, never fused; so any chunk width, `pulp::Scalar`
//! included, gives every lane the bits of the scalar code. The last chunk of a width that does not divide
//! `W` is padded with zeros, computed, and not stored. Loads and stores are casts of the arrays (pulp's
//! partial loads are assembly the compiler cannot see through, and cost more than the arithmetic).

use std::ops::{Add, BitAnd, BitOr, Div, Mul, Neg, Not, Sub};

use pulp::Simd;

/// Room for one register of the widest instruction set (AVX-512's 8 doubles, twice over).
const PADDED: usize = 16;

/// Chunks of `S`'s width that cover `W` lanes.
#[inline(always)]
pub(crate) fn chunks<S: Simd, const W: usize>() -> usize {
    W.div_ceil(S::F64_LANES)
}

/// [`chunks`] of the instructions `simd` stands for (in a kernel's body under [`on_lanes`], whose
/// instructions are `S`'s or `pulp::Scalar`'s).
#[inline(always)]
pub(crate) fn chunks_of<T: Simd, const W: usize>(_simd: T) -> usize {
    chunks::<T, W>()
}

/// Whether `W` lanes fill at least one of `S`'s registers. Kernels run narrower groups of lanes on
/// `pulp::Scalar` instead (the same bits): padding a register costs more than the lanes gain.
#[inline(always)]
pub(crate) fn fills<S: Simd, const W: usize>() -> bool {
    W >= S::F64_LANES
}

/// Whether `S` stands for x86-64 vector registers, whose MAXPD and MINPD are selects (`pulp::Scalar`'s
/// `max_f64s` is `f64::max`, whose choice between zeros and NaN handling are not those selects).
#[allow(non_snake_case)]
const fn X86_VECTORS<S: Simd>() -> bool {
    cfg!(target_arch = "x86_64") && S::F64_LANES > 1
}

/// 1.0 where `b`, else 0.0: a condition as the kernels read it from an array of lanes (see
/// [`F64s::gt`] against zero).
#[inline(always)]
pub(crate) fn flag(b: bool) -> f64 {
    f64::from(u8::from(b))
}

/// The lanes a kernel flags for lane-by-lane work (the rare cases: a projection's walk, a cursor's
/// search, a slewing servo's `tan`, a stop), and whether it flagged any: on most steps no lane is, and
/// then the pass over them is one branch instead of a compare and a branch per lane.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Flagged<const W: usize> {
    /// 1.0 where flagged.
    flags: [f64; W],
    /// Whether any lane of a marked register is set, padding included (the padding of a partial chunk
    /// can only cost a pass that finds nothing); always, once `pulp::Scalar`'s one-lane registers are
    /// marked (testing each lane as it is marked and again in the pass cost 10 % of the baseline
    /// instructions' loop).
    any: bool,
}

impl<const W: usize> Flagged<W> {
    /// No lane flagged.
    #[inline(always)]
    pub(crate) fn none() -> Self {
        Self { flags: [0.0; W], any: false }
    }

    /// Flags chunk `chunk`'s lanes where `mask` is true (and clears the others).
    #[inline(always)]
    pub(crate) fn mark<S: Simd>(&mut self, mask: Mask<S>, chunk: usize) {
        let (zero, one) = (F64s::splat(mask.simd, 0.0), F64s::splat(mask.simd, 1.0));
        mask.select(one, zero).store(&mut self.flags, chunk);
        self.any |= S::F64_LANES == 1 || mask.any();
    }

    /// Whether any lane is flagged.
    #[inline(always)]
    pub(crate) fn any(&self) -> bool {
        self.any
    }

    /// Whether lane `l` is flagged.
    #[inline(always)]
    pub(crate) fn is(&self, l: usize) -> bool {
        self.flags[l] != 0.0
    }

    /// The flagged lanes, in order.
    #[inline(always)]
    pub(crate) fn lanes(&self) -> impl Iterator<Item = usize> + '_ {
        (0..if self.any { W } else { 0 }).filter(|&l| self.flags[l] != 0.0)
    }
}

/// `$body` with `$s` bound to `$simd` when `W` lanes fill `S`'s registers ([`fills`]), and to
/// `pulp::Scalar` otherwise: how every kernel is called. The body is compiled for both, so it must name
/// its chunks by [`chunks_of`]`(s)`, not by `S`.
macro_rules! on_lanes {
    ($S:ty, $simd:expr, |$s:ident| $body:expr) => {
        if $crate::vector::fills::<$S, W>() {
            // The body names the instructions as its caller did.
            #[allow(clippy::redundant_locals)]
            let $s = $simd;
            $body
        } else {
            let $s = pulp::Scalar::new();
            $body
        }
    };
}
pub(crate) use on_lanes;

/// One register of lane values.
#[derive(Clone, Copy)]
pub(crate) struct F64s<S: Simd> {
    simd: S,
    value: S::f64s,
}

/// One register of lane conditions (all bits set where true).
#[derive(Clone, Copy)]
pub(crate) struct Mask<S: Simd> {
    simd: S,
    value: S::m64s,
}

impl<S: Simd> F64s<S> {
    /// Chunk `chunk` of `array`.
    #[inline(always)]
    pub(crate) fn load<const W: usize>(simd: S, array: &[f64; W], chunk: usize) -> Self {
        let (whole, rest) = S::as_simd_f64s(array);
        let value = match whole.get(chunk) {
            Some(&value) => value,
            None => {
                let mut padded = [0.0; PADDED];
                padded[..rest.len()].copy_from_slice(rest);
                S::as_simd_f64s(&padded[..S::F64_LANES]).0[0]
            }
        };
        F64s { simd, value }
    }

    /// Writes this register to chunk `chunk` of `array`.
    #[inline(always)]
    pub(crate) fn store<const W: usize>(self, array: &mut [f64; W], chunk: usize) {
        let (whole, rest) = S::as_mut_simd_f64s(array);
        match whole.get_mut(chunk) {
            Some(slot) => *slot = self.value,
            None => {
                let mut padded = [0.0; PADDED];
                S::as_mut_simd_f64s(&mut padded[..S::F64_LANES]).0[0] = self.value;
                let n = rest.len();
                rest.copy_from_slice(&padded[..n]);
            }
        }
    }

    /// `x` in every lane.
    #[inline(always)]
    pub(crate) fn splat(simd: S, x: f64) -> Self {
        F64s { simd, value: simd.splat_f64s(x) }
    }

    /// `x` in every lane, on `like`'s instructions.
    #[inline(always)]
    pub(crate) fn splat_like(like: Self, x: f64) -> Self {
        Self::splat(like.simd, x)
    }

    /// `f64::abs` (clears the sign bit).
    #[inline(always)]
    pub(crate) fn abs(self) -> Self {
        F64s { value: self.simd.abs_f64s(self.value), ..self }
    }

    /// `f64::sqrt`.
    #[inline(always)]
    pub(crate) fn sqrt(self) -> Self {
        F64s { value: self.simd.sqrt_f64s(self.value), ..self }
    }

    /// The bits of `self` where `bits` has ones, zeros elsewhere (`f64::from_bits(x.to_bits() & bits)`).
    #[inline(always)]
    pub(crate) fn and_bits(self, bits: u64) -> Self {
        F64s { value: self.simd.and_f64s(self.value, self.simd.splat_f64s(f64::from_bits(bits))), ..self }
    }

    /// `f64::copysign`: the magnitude of `self` with the sign of `sign`.
    #[inline(always)]
    pub(crate) fn copysign(self, sign: Self) -> Self {
        let simd = self.simd;
        let sign_bit = simd.splat_f64s(-0.0);
        let magnitude = simd.and_f64s(simd.not_f64s(sign_bit), self.value);
        F64s { value: simd.or_f64s(magnitude, simd.and_f64s(sign_bit, sign.value)), ..self }
    }

    /// `f64::clamp` without its check that `min ≤ max`: its comparisons and results, lane by lane.
    #[inline(always)]
    pub(crate) fn clamp(self, min: Self, max: Self) -> Self {
        self.max(min).min(max)
    }

    /// `max(self, other)` for lanes that are not NaN: `other` where it is greater, else `self` — what
    /// `f64::max` compiles to on x86-64 in scalar code (which of two zeros it returns is otherwise
    /// unspecified). With NaN it is `self`, so that [`F64s::clamp`] keeps a NaN as `f64::clamp` does.
    #[inline(always)]
    pub(crate) fn max(self, other: Self) -> Self {
        if const { X86_VECTORS::<S>() } {
            // MAXPD(a, b) is `a > b ? a : b` lane by lane, NaN and zeros included: this select, in one
            // instruction.
            F64s { value: self.simd.max_f64s(other.value, self.value), ..self }
        } else {
            other.gt(self).select(other, self)
        }
    }

    /// `min(self, other)` for lanes that are not NaN: `other` where it is less, else `self` (`self` with
    /// NaN).
    #[inline(always)]
    pub(crate) fn min(self, other: Self) -> Self {
        if const { X86_VECTORS::<S>() } {
            // MINPD(a, b) is `a < b ? a : b`.
            F64s { value: self.simd.min_f64s(other.value, self.value), ..self }
        } else {
            other.lt(self).select(other, self)
        }
    }

    /// `self == other`.
    #[inline(always)]
    pub(crate) fn eq(self, other: Self) -> Mask<S> {
        Mask { simd: self.simd, value: self.simd.equal_f64s(self.value, other.value) }
    }

    /// `f64::is_sign_negative`.
    #[inline(always)]
    pub(crate) fn is_sign_negative(self) -> Mask<S> {
        F64s::splat(self.simd, 1.0).copysign(self).lt(F64s::splat(self.simd, 0.0))
    }

    /// `f64::is_nan`.
    #[inline(always)]
    pub(crate) fn is_nan(self) -> Mask<S> {
        !self.eq(self)
    }

    /// `self < other`.
    #[inline(always)]
    pub(crate) fn lt(self, other: Self) -> Mask<S> {
        Mask { simd: self.simd, value: self.simd.less_than_f64s(self.value, other.value) }
    }

    /// `self <= other`.
    #[inline(always)]
    pub(crate) fn le(self, other: Self) -> Mask<S> {
        Mask { simd: self.simd, value: self.simd.less_than_or_equal_f64s(self.value, other.value) }
    }

    /// `self > other`.
    #[inline(always)]
    pub(crate) fn gt(self, other: Self) -> Mask<S> {
        Mask { simd: self.simd, value: self.simd.greater_than_f64s(self.value, other.value) }
    }

    /// `self >= other`.
    #[inline(always)]
    pub(crate) fn ge(self, other: Self) -> Mask<S> {
        Mask { simd: self.simd, value: self.simd.greater_than_or_equal_f64s(self.value, other.value) }
    }
}

impl<S: Simd> Mask<S> {
    /// Whether any lane is true.
    #[inline(always)]
    pub(crate) fn any(self) -> bool {
        self.simd.first_true_m64s(self.value) < S::F64_LANES
    }

    /// `if self { if_true } else { if_false }`, lane by lane.
    #[inline(always)]
    pub(crate) fn select(self, if_true: F64s<S>, if_false: F64s<S>) -> F64s<S> {
        F64s { simd: self.simd, value: self.simd.select_f64s(self.value, if_true.value, if_false.value) }
    }
}

macro_rules! binary {
    ($trait:ident, $method:ident, $simd:ident) => {
        impl<S: Simd> $trait for F64s<S> {
            type Output = Self;
            #[inline(always)]
            fn $method(self, other: Self) -> Self {
                F64s { value: self.simd.$simd(self.value, other.value), ..self }
            }
        }
        impl<S: Simd> $trait<f64> for F64s<S> {
            type Output = Self;
            #[inline(always)]
            fn $method(self, other: f64) -> Self {
                F64s { value: self.simd.$simd(self.value, self.simd.splat_f64s(other)), ..self }
            }
        }
        impl<S: Simd> $trait<F64s<S>> for f64 {
            type Output = F64s<S>;
            #[inline(always)]
            fn $method(self, other: F64s<S>) -> F64s<S> {
                F64s { value: other.simd.$simd(other.simd.splat_f64s(self), other.value), ..other }
            }
        }
    };
}

binary!(Add, add, add_f64s);
binary!(Sub, sub, sub_f64s);
binary!(Mul, mul, mul_f64s);
binary!(Div, div, div_f64s);

impl<S: Simd> Neg for F64s<S> {
    type Output = Self;
    /// Flips the sign bit, as `-x` does.
    #[inline(always)]
    fn neg(self) -> Self {
        F64s { value: self.simd.xor_f64s(self.value, self.simd.splat_f64s(-0.0)), ..self }
    }
}

impl<S: Simd> BitAnd for Mask<S> {
    type Output = Self;
    #[inline(always)]
    fn bitand(self, other: Self) -> Self {
        Mask { value: self.simd.and_m64s(self.value, other.value), ..self }
    }
}

impl<S: Simd> BitOr for Mask<S> {
    type Output = Self;
    #[inline(always)]
    fn bitor(self, other: Self) -> Self {
        Mask { value: self.simd.or_m64s(self.value, other.value), ..self }
    }
}

impl<S: Simd> Not for Mask<S> {
    type Output = Self;
    #[inline(always)]
    fn not(self) -> Self {
        Mask { value: self.simd.not_m64s(self.value), ..self }
    }
}

/// Every instruction set this processor runs that the loop is compiled for, widest first, with
/// `pulp::Scalar` last: what the tests of the kernels compare.
#[cfg(test)]
pub(crate) fn every_arch() -> Vec<pulp::Arch> {
    let mut arches = Vec::new();
    #[cfg(target_arch = "x86_64")]
    {
        arches.extend(pulp::x86::V4::try_new().map(pulp::Arch::V4));
        arches.extend(pulp::x86::V3::try_new().map(pulp::Arch::V3));
    }
    #[cfg(not(target_arch = "x86_64"))]
    arches.push(pulp::Arch::new());
    arches.push(pulp::Arch::Scalar);
    arches
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A kernel with every operator, run on 5 lanes (a width that leaves a partial chunk on every
    /// instruction set).
    fn kernel<S: Simd>(simd: S, a: &[f64; 5], b: &[f64; 5], out: &mut [f64; 5], flags: &mut [f64; 5]) {
        for chunk in 0..chunks::<S, 5>() {
            let (x, y) = (F64s::load(simd, a, chunk), F64s::load(simd, b, chunk));
            let picked = (x.lt(y) | x.ge(y * 2.0)).select(-(x * y - 1.0) / (y + 0.5), (x.abs() + 2.0).sqrt());
            picked.store(out, chunk);
            (!(x.le(y) & y.gt(F64s::splat(simd, 0.0))))
                .select(F64s::splat(simd, 1.0), F64s::splat(simd, 0.0))
                .store(flags, chunk);
        }
    }

    struct Run {
        a: [f64; 5],
        b: [f64; 5],
    }

    impl pulp::WithSimd for Run {
        type Output = ([f64; 5], [f64; 5]);
        fn with_simd<S: Simd>(self, simd: S) -> Self::Output {
            let mut out = ([0.0; 5], [0.0; 5]);
            kernel(simd, &self.a, &self.b, &mut out.0, &mut out.1);
            out
        }
    }

    /// `F64s::clamp` on one lane.
    fn clamp(x: f64, min: f64, max: f64) -> f64 {
        let s = pulp::Scalar::new();
        let mut out = [0.0];
        F64s::load(s, &[x], 0).clamp(F64s::splat(s, min), F64s::splat(s, max)).store(&mut out, 0);
        out[0]
    }

    #[test]
    fn clamp_is_f64_clamp() {
        let values = [-2.0, -1.0, -0.0, 0.0, 0.5, 1.0, 3.0, f64::NAN, f64::INFINITY, f64::NEG_INFINITY];
        for x in values {
            for (min, max) in [(-1.0, 1.0), (0.0, 0.0), (-0.0, 0.0), (0.0, 2.0), (1.0, 1.0)] {
                assert_eq!(clamp(x, min, max).to_bits(), x.clamp(min, max).to_bits(), "{x} in [{min}, {max}]");
            }
        }
    }

    /// `max`, `min` and `clamp` of 8 lane pairs (a register or two on every vector instruction set).
    struct MaxMinClamp {
        a: [f64; 8],
        b: [f64; 8],
    }

    impl pulp::WithSimd for MaxMinClamp {
        type Output = [[f64; 8]; 3];
        fn with_simd<S: Simd>(self, simd: S) -> Self::Output {
            let mut out = [[0.0; 8]; 3];
            for chunk in 0..chunks::<S, 8>() {
                let (x, y) = (F64s::load(simd, &self.a, chunk), F64s::load(simd, &self.b, chunk));
                x.max(y).store(&mut out[0], chunk);
                x.min(y).store(&mut out[1], chunk);
                x.clamp(F64s::splat(simd, -0.0), y.abs()).store(&mut out[2], chunk);
            }
            out
        }
    }

    #[test]
    fn max_and_min_are_their_selects_and_clamp_is_f64_clamp_on_every_instruction_set() {
        let values = [0.0, -0.0, 1.0, -1.0, f64::NAN, f64::INFINITY, f64::NEG_INFINITY, 2.5];
        for shift in 0..8 {
            let a = values;
            let b: [f64; 8] = std::array::from_fn(|l| values[(l + shift) % 8]);
            let expected: [[u64; 8]; 3] = [
                std::array::from_fn(|l| if b[l] > a[l] { b[l] } else { a[l] }.to_bits()),
                std::array::from_fn(|l| if b[l] < a[l] { b[l] } else { a[l] }.to_bits()),
                // NaN bounds are outside clamp's contract (f64::clamp panics on them).
                std::array::from_fn(|l| if b[l].is_nan() { 0 } else { a[l].clamp(-0.0, b[l].abs()).to_bits() }),
            ];
            for arch in every_arch() {
                let got = arch.dispatch(MaxMinClamp { a, b }).map(|lanes| lanes.map(f64::to_bits));
                for l in (0..8).filter(|&l| !b[l].is_nan()) {
                    assert_eq!(got[2][l], expected[2][l], "clamp({}, -0, {})", a[l], b[l].abs());
                }
                assert_eq!(got[..2], expected[..2], "{a:?} against {b:?}");
            }
        }
    }

    #[test]
    fn every_width_computes_the_scalar_expression() {
        let a: [f64; 5] = [1.5, -2.0, 0.3, -0.0, 7.0];
        let b: [f64; 5] = [2.0, -3.0, 0.1, 4.0, 3.0];
        let expected: Vec<(u64, bool)> = (0..5)
            .map(|l| {
                let (x, y) = (a[l], b[l]);
                let picked = if x < y || x >= y * 2.0 { -(x * y - 1.0) / (y + 0.5) } else { (x.abs() + 2.0).sqrt() };
                (picked.to_bits(), !(x <= y && y > 0.0))
            })
            .collect();
        for arch in every_arch() {
            let (out, flags) = arch.dispatch(Run { a, b });
            let got: Vec<(u64, bool)> = (0..5).map(|l| (out[l].to_bits(), flags[l] != 0.0)).collect();
            assert_eq!(got, expected);
        }
    }
}
