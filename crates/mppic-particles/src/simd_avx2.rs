//! [`Lanes`] on AVX2: eight lanes in two `ymm` registers, comparisons as
//! all-ones or all-zero lanes.
//!
//! Each operation is, four lanes at a time, the AVX instruction doing the
//! IEEE operation [`F64x8`](crate::simd::F64x8) does lane by lane, so a
//! block gives the same bits on either (and on SSE2). The operations are
//! `#[inline(always)]` and reach their instructions only when inlined into
//! a function compiled with `#[target_feature(enable = "avx2")]`; that is
//! the only place this type may be used: a value of it exists only inside
//! functions that run after [`lane_kind`](crate::simd::lane_kind) chose them.

use std::arch::x86_64::*;
use std::ops::{Add, BitAnd, BitOr, Div, Mul, Neg, Sub};

use crate::lanes::Real;
use crate::simd::{Lanes, LANES};

/// Eight `f64` lanes in two AVX registers, lanes 4k…4k + 3 in the k-th.
#[derive(Clone, Copy)]
pub(crate) struct Avx2([__m256d; 2]);

/// A comparison's result: each lane all ones (true) or all zeros.
#[derive(Clone, Copy)]
pub(crate) struct Avx2Mask([__m256d; 2]);

// SAFETY (every `unsafe` block below): the intrinsics need AVX2, which the
// CPU has wherever an `Avx2` exists (module docs); the loads and stores
// read and write exactly the eight f64 of an array they borrow.

/// `f` on each register.
#[inline(always)]
fn each(a: [__m256d; 2], f: impl Fn(__m256d) -> __m256d) -> [__m256d; 2] {
    [f(a[0]), f(a[1])]
}

/// `f` on each pair of registers.
#[inline(always)]
fn each2(
    a: [__m256d; 2],
    b: [__m256d; 2],
    f: impl Fn(__m256d, __m256d) -> __m256d,
) -> [__m256d; 2] {
    [f(a[0], b[0]), f(a[1], b[1])]
}

#[inline(always)]
fn splat_bits(b: u64) -> __m256d {
    unsafe { _mm256_castsi256_pd(_mm256_set1_epi64x(b as i64)) }
}

macro_rules! lane_op {
    ($trait:ident, $method:ident, $intrinsic:ident) => {
        impl $trait for Avx2 {
            type Output = Self;
            #[inline(always)]
            fn $method(self, other: Self) -> Self {
                Self(each2(self.0, other.0, |a, b| unsafe { $intrinsic(a, b) }))
            }
        }
    };
}
lane_op!(Add, add, _mm256_add_pd);
lane_op!(Sub, sub, _mm256_sub_pd);
lane_op!(Mul, mul, _mm256_mul_pd);
lane_op!(Div, div, _mm256_div_pd);

impl Neg for Avx2 {
    type Output = Self;
    /// The sign bit flipped (as `-x` on an `f64`, NaNs included).
    #[inline(always)]
    fn neg(self) -> Self {
        let sign = splat_bits(1 << 63);
        Self(each(self.0, |a| unsafe { _mm256_xor_pd(a, sign) }))
    }
}

impl BitAnd for Avx2Mask {
    type Output = Self;
    #[inline(always)]
    fn bitand(self, other: Self) -> Self {
        Self(each2(self.0, other.0, |a, b| unsafe {
            _mm256_and_pd(a, b)
        }))
    }
}

impl BitOr for Avx2Mask {
    type Output = Self;
    #[inline(always)]
    fn bitor(self, other: Self) -> Self {
        Self(each2(self.0, other.0, |a, b| unsafe { _mm256_or_pd(a, b) }))
    }
}

/// The comparison `$predicate` register by register.
macro_rules! compare {
    ($a:expr, $b:expr, $predicate:ident) => {
        Avx2Mask(each2($a.0, $b.0, |a, b| unsafe {
            _mm256_cmp_pd::<$predicate>(a, b)
        }))
    };
}

impl Real for Avx2 {
    type Mask = Avx2Mask;
    #[inline(always)]
    fn splat(value: f64) -> Self {
        let v = unsafe { _mm256_set1_pd(value) };
        Self([v; 2])
    }
    #[inline(always)]
    fn lt(self, other: Self) -> Avx2Mask {
        compare!(self, other, _CMP_LT_OQ)
    }
    #[inline(always)]
    fn le(self, other: Self) -> Avx2Mask {
        compare!(self, other, _CMP_LE_OQ)
    }
    #[inline(always)]
    fn gt(self, other: Self) -> Avx2Mask {
        compare!(self, other, _CMP_GT_OQ)
    }
    #[inline(always)]
    fn ge(self, other: Self) -> Avx2Mask {
        compare!(self, other, _CMP_GE_OQ)
    }
    #[inline(always)]
    fn ne(self, other: Self) -> Avx2Mask {
        compare!(self, other, _CMP_NEQ_UQ)
    }
    #[inline(always)]
    fn is_nan(self) -> Avx2Mask {
        compare!(self, self, _CMP_UNORD_Q)
    }
    /// `vblendvpd` on the lanes' sign bits: a mask lane is all ones or all
    /// zeros, so this is the bit blend of the other lanes.
    #[inline(always)]
    fn select(mask: Avx2Mask, if_true: Self, if_false: Self) -> Self {
        let mut out = if_false.0;
        for ((o, t), m) in out.iter_mut().zip(if_true.0).zip(mask.0) {
            *o = unsafe { _mm256_blendv_pd(*o, t, m) };
        }
        Self(out)
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        Self(each(self.0, |a| unsafe { _mm256_sqrt_pd(a) }))
    }
    /// `minpd`: `self < other ? self : other`.
    #[inline(always)]
    fn min(self, other: Self) -> Self {
        Self(each2(self.0, other.0, |a, b| unsafe {
            _mm256_min_pd(a, b)
        }))
    }
    /// `maxpd`: `self > other ? self : other`.
    #[inline(always)]
    fn max(self, other: Self) -> Self {
        Self(each2(self.0, other.0, |a, b| unsafe {
            _mm256_max_pd(a, b)
        }))
    }
}

/// Bit `l` set where lane `l` of `mask` holds.
#[inline(always)]
fn movemask(mask: Avx2Mask) -> u32 {
    let m = unsafe { [_mm256_movemask_pd(mask.0[0]), _mm256_movemask_pd(mask.0[1])] };
    (m[0] as u32) | ((m[1] as u32) << 4)
}

impl Lanes for Avx2 {
    #[inline(always)]
    fn from_array(values: [f64; LANES]) -> Self {
        let p = values.as_ptr();
        Self(unsafe { [_mm256_loadu_pd(p), _mm256_loadu_pd(p.add(4))] })
    }
    #[inline(always)]
    fn to_array(self) -> [f64; LANES] {
        let mut out = [0.0; LANES];
        let p = out.as_mut_ptr();
        unsafe {
            _mm256_storeu_pd(p, self.0[0]);
            _mm256_storeu_pd(p.add(4), self.0[1]);
        }
        out
    }
    #[inline(always)]
    fn all(mask: Avx2Mask) -> bool {
        movemask(mask) == 0xFF
    }
    #[inline(always)]
    fn any(mask: Avx2Mask) -> bool {
        movemask(mask) != 0
    }
    #[inline(always)]
    fn bitmask(mask: Avx2Mask) -> u32 {
        movemask(mask)
    }
    #[inline(always)]
    fn not(mask: Avx2Mask) -> Avx2Mask {
        let ones = splat_bits(u64::MAX);
        Avx2Mask(each(mask.0, |a| unsafe { _mm256_xor_pd(a, ones) }))
    }
    #[inline(always)]
    fn and_bits(self, b: u64) -> Self {
        let b = splat_bits(b);
        Self(each(self.0, |a| unsafe { _mm256_and_pd(a, b) }))
    }
    #[inline(always)]
    fn or_bits(self, b: u64) -> Self {
        let b = splat_bits(b);
        Self(each(self.0, |a| unsafe { _mm256_or_pd(a, b) }))
    }
    #[inline(always)]
    fn or(self, other: Self) -> Self {
        Self(each2(self.0, other.0, |a, b| unsafe { _mm256_or_pd(a, b) }))
    }
    #[inline(always)]
    fn shr52(self) -> Self {
        Self(each(self.0, |a| unsafe {
            _mm256_castsi256_pd(_mm256_srli_epi64::<52>(_mm256_castpd_si256(a)))
        }))
    }
    #[inline(always)]
    fn shl52(self) -> Self {
        Self(each(self.0, |a| unsafe {
            _mm256_castsi256_pd(_mm256_slli_epi64::<52>(_mm256_castpd_si256(a)))
        }))
    }
    #[inline(always)]
    fn bits_eq(self, b: u64) -> Avx2Mask {
        let b = unsafe { _mm256_castpd_si256(splat_bits(b)) };
        Avx2Mask(each(self.0, |a| unsafe {
            _mm256_castsi256_pd(_mm256_cmpeq_epi64(_mm256_castpd_si256(a), b))
        }))
    }
}
