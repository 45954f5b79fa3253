//! [`Lanes`] on SSE2, which every x86_64 CPU has: eight lanes in four `xmm`
//! registers, comparisons as all-ones or all-zero lanes.
//!
//! Each operation is, pair by pair, the SSE2 instruction doing the IEEE
//! operation [`F64x8`](crate::simd::F64x8) does lane by lane, so a block
//! gives the same bits on either (and on AVX-512). The compiler does not
//! always find these instructions for the plain arrays of [`F64x8`](crate::simd::F64x8); here
//! they are spelt out.

use std::arch::x86_64::*;
use std::ops::{Add, BitAnd, BitOr, Div, Mul, Neg, Sub};

use crate::lanes::Real;
use crate::simd::{Lanes, LANES};

/// Eight `f64` lanes in four SSE2 registers, lanes 2k and 2k + 1 in the
/// k-th.
#[derive(Clone, Copy)]
pub struct Sse2([__m128d; 4]);

/// A comparison's result: each lane all ones (true) or all zeros.
#[derive(Clone, Copy)]
pub struct Sse2Mask([__m128d; 4]);

// SAFETY (every `unsafe` block below): SSE2 is part of x86_64, so its
// intrinsics run on any CPU this module is compiled for; the loads and
// stores read and write exactly the eight f64 of an array they borrow.

/// `f` on each register.
#[inline(always)]
fn each(a: [__m128d; 4], f: impl Fn(__m128d) -> __m128d) -> [__m128d; 4] {
    [f(a[0]), f(a[1]), f(a[2]), f(a[3])]
}

/// `f` on each pair of registers.
#[inline(always)]
fn each2(
    a: [__m128d; 4],
    b: [__m128d; 4],
    f: impl Fn(__m128d, __m128d) -> __m128d,
) -> [__m128d; 4] {
    [f(a[0], b[0]), f(a[1], b[1]), f(a[2], b[2]), f(a[3], b[3])]
}

#[inline(always)]
fn splat_bits(b: u64) -> __m128d {
    unsafe { _mm_castsi128_pd(_mm_set1_epi64x(b as i64)) }
}

macro_rules! lane_op {
    ($trait:ident, $method:ident, $intrinsic:ident) => {
        impl $trait for Sse2 {
            type Output = Self;
            #[inline(always)]
            fn $method(self, other: Self) -> Self {
                Self(each2(self.0, other.0, |a, b| unsafe { $intrinsic(a, b) }))
            }
        }
    };
}
lane_op!(Add, add, _mm_add_pd);
lane_op!(Sub, sub, _mm_sub_pd);
lane_op!(Mul, mul, _mm_mul_pd);
lane_op!(Div, div, _mm_div_pd);

impl Neg for Sse2 {
    type Output = Self;
    /// The sign bit flipped (as `-x` on an `f64`, NaNs included).
    #[inline(always)]
    fn neg(self) -> Self {
        let sign = splat_bits(1 << 63);
        Self(each(self.0, |a| unsafe { _mm_xor_pd(a, sign) }))
    }
}

impl BitAnd for Sse2Mask {
    type Output = Self;
    #[inline(always)]
    fn bitand(self, other: Self) -> Self {
        Self(each2(self.0, other.0, |a, b| unsafe { _mm_and_pd(a, b) }))
    }
}

impl BitOr for Sse2Mask {
    type Output = Self;
    #[inline(always)]
    fn bitor(self, other: Self) -> Self {
        Self(each2(self.0, other.0, |a, b| unsafe { _mm_or_pd(a, b) }))
    }
}

/// The comparison `$intrinsic` register by register.
macro_rules! compare {
    ($a:expr, $b:expr, $intrinsic:ident) => {
        Sse2Mask(each2($a.0, $b.0, |a, b| unsafe { $intrinsic(a, b) }))
    };
}

impl Real for Sse2 {
    type Mask = Sse2Mask;
    #[inline(always)]
    fn splat(value: f64) -> Self {
        let v = unsafe { _mm_set1_pd(value) };
        Self([v; 4])
    }
    #[inline(always)]
    fn lt(self, other: Self) -> Sse2Mask {
        compare!(self, other, _mm_cmplt_pd)
    }
    #[inline(always)]
    fn le(self, other: Self) -> Sse2Mask {
        compare!(self, other, _mm_cmple_pd)
    }
    #[inline(always)]
    fn gt(self, other: Self) -> Sse2Mask {
        compare!(self, other, _mm_cmpgt_pd)
    }
    #[inline(always)]
    fn ge(self, other: Self) -> Sse2Mask {
        compare!(self, other, _mm_cmpge_pd)
    }
    #[inline(always)]
    fn ne(self, other: Self) -> Sse2Mask {
        compare!(self, other, _mm_cmpneq_pd)
    }
    #[inline(always)]
    fn is_nan(self) -> Sse2Mask {
        compare!(self, self, _mm_cmpunord_pd)
    }
    /// A bit blend: `(mask & if_true) | (!mask & if_false)`.
    #[inline(always)]
    fn select(mask: Sse2Mask, if_true: Self, if_false: Self) -> Self {
        let mut out = if_false.0;
        for ((o, t), m) in out.iter_mut().zip(if_true.0).zip(mask.0) {
            *o = unsafe { _mm_or_pd(_mm_and_pd(m, t), _mm_andnot_pd(m, *o)) };
        }
        Self(out)
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        Self(each(self.0, |a| unsafe { _mm_sqrt_pd(a) }))
    }
    /// `minpd`: `self < other ? self : other`.
    #[inline(always)]
    fn min(self, other: Self) -> Self {
        Self(each2(self.0, other.0, |a, b| unsafe { _mm_min_pd(a, b) }))
    }
    /// `maxpd`: `self > other ? self : other`.
    #[inline(always)]
    fn max(self, other: Self) -> Self {
        Self(each2(self.0, other.0, |a, b| unsafe { _mm_max_pd(a, b) }))
    }
}

/// Bit `l` set where lane `l` of `mask` holds.
#[inline(always)]
fn movemask(mask: Sse2Mask) -> u32 {
    let m = mask.0.map(|r| unsafe { _mm_movemask_pd(r) } as u32);
    m[0] | (m[1] << 2) | (m[2] << 4) | (m[3] << 6)
}

impl Lanes for Sse2 {
    #[inline(always)]
    fn from_array(values: [f64; LANES]) -> Self {
        let p = values.as_ptr();
        Self(unsafe {
            [
                _mm_loadu_pd(p),
                _mm_loadu_pd(p.add(2)),
                _mm_loadu_pd(p.add(4)),
                _mm_loadu_pd(p.add(6)),
            ]
        })
    }
    #[inline(always)]
    fn to_array(self) -> [f64; LANES] {
        let mut out = [0.0; LANES];
        let p = out.as_mut_ptr();
        unsafe {
            _mm_storeu_pd(p, self.0[0]);
            _mm_storeu_pd(p.add(2), self.0[1]);
            _mm_storeu_pd(p.add(4), self.0[2]);
            _mm_storeu_pd(p.add(6), self.0[3]);
        }
        out
    }
    #[inline(always)]
    fn all(mask: Sse2Mask) -> bool {
        movemask(mask) == 0xFF
    }
    #[inline(always)]
    fn any(mask: Sse2Mask) -> bool {
        movemask(mask) != 0
    }
    #[inline(always)]
    fn bitmask(mask: Sse2Mask) -> u32 {
        movemask(mask)
    }
    #[inline(always)]
    fn not(mask: Sse2Mask) -> Sse2Mask {
        let ones = splat_bits(u64::MAX);
        Sse2Mask(each(mask.0, |a| unsafe { _mm_xor_pd(a, ones) }))
    }
    #[inline(always)]
    fn and_bits(self, b: u64) -> Self {
        let b = splat_bits(b);
        Self(each(self.0, |a| unsafe { _mm_and_pd(a, b) }))
    }
    #[inline(always)]
    fn or_bits(self, b: u64) -> Self {
        let b = splat_bits(b);
        Self(each(self.0, |a| unsafe { _mm_or_pd(a, b) }))
    }
    #[inline(always)]
    fn or(self, other: Self) -> Self {
        Self(each2(self.0, other.0, |a, b| unsafe { _mm_or_pd(a, b) }))
    }
    #[inline(always)]
    fn shr52(self) -> Self {
        Self(each(self.0, |a| unsafe {
            _mm_castsi128_pd(_mm_srli_epi64::<52>(_mm_castpd_si128(a)))
        }))
    }
    #[inline(always)]
    fn shl52(self) -> Self {
        Self(each(self.0, |a| unsafe {
            _mm_castsi128_pd(_mm_slli_epi64::<52>(_mm_castpd_si128(a)))
        }))
    }
    /// 64-bit equality from SSE2's 32-bit one: both halves equal.
    #[inline(always)]
    fn bits_eq(self, b: u64) -> Sse2Mask {
        let b = unsafe { _mm_castpd_si128(splat_bits(b)) };
        Sse2Mask(each(self.0, |a| unsafe {
            let halves = _mm_cmpeq_epi32(_mm_castpd_si128(a), b);
            let swapped = _mm_shuffle_epi32::<0b10_11_00_01>(halves);
            _mm_castsi128_pd(_mm_and_si128(halves, swapped))
        }))
    }
    /// Out of line: sixteen registers hold four values of eight lanes, and
    /// inlined into a caller the polynomials spill more than a call costs.
    #[inline(never)]
    fn ln(self) -> Self {
        crate::simd_math::ln(self)
    }
    /// Out of line, as [`Sse2::ln`].
    #[inline(never)]
    fn exp(self) -> Self {
        crate::simd_math::exp(self)
    }
}
