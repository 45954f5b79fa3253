//! [`Lanes`] on AVX-512F: eight lanes in one `zmm` register, comparisons in
//! a `k` mask register.
//!
//! Each operation is one AVX-512F instruction doing, lane by lane, the
//! IEEE operation [`F64x8`](crate::simd::F64x8) does, so a block gives the
//! same bits on either. The operations are `#[inline(always)]` and reach
//! their instructions only when inlined into a function compiled with
//! `#[target_feature(enable = "avx512f")]`; that is the only place this
//! type may be used: a value of it exists only inside functions that run
//! after [`lane_kind`](crate::simd::lane_kind) chose them.

use std::arch::x86_64::*;
use std::ops::{Add, BitAnd, BitOr, Div, Mul, Neg, Sub};

use crate::lanes::Real;
use crate::simd::{Lanes, LANES};

/// Eight `f64` lanes in an AVX-512 register.
#[derive(Clone, Copy)]
pub(crate) struct Avx512(__m512d);

/// A comparison's result, one bit per lane.
#[derive(Clone, Copy, PartialEq, Eq)]
pub(crate) struct Avx512Mask(__mmask8);

// SAFETY (every `unsafe` block below): the intrinsics need AVX-512F, which
// the CPU has wherever an `Avx512` exists (module docs); the loads and
// stores read and write exactly the eight f64 of an array they borrow.

#[inline(always)]
fn bits(x: __m512d) -> __m512i {
    unsafe { _mm512_castpd_si512(x) }
}

#[inline(always)]
fn real(x: __m512i) -> Avx512 {
    Avx512(unsafe { _mm512_castsi512_pd(x) })
}

#[inline(always)]
fn splat_bits(b: u64) -> __m512i {
    unsafe { _mm512_set1_epi64(b as i64) }
}

macro_rules! lane_op {
    ($trait:ident, $method:ident, $intrinsic:ident) => {
        impl $trait for Avx512 {
            type Output = Self;
            #[inline(always)]
            fn $method(self, other: Self) -> Self {
                Self(unsafe { $intrinsic(self.0, other.0) })
            }
        }
    };
}
lane_op!(Add, add, _mm512_add_pd);
lane_op!(Sub, sub, _mm512_sub_pd);
lane_op!(Mul, mul, _mm512_mul_pd);
lane_op!(Div, div, _mm512_div_pd);

impl Neg for Avx512 {
    type Output = Self;
    /// The sign bit flipped (as `-x` on an `f64`, NaNs included).
    #[inline(always)]
    fn neg(self) -> Self {
        real(unsafe { _mm512_xor_si512(bits(self.0), splat_bits(1 << 63)) })
    }
}

impl BitAnd for Avx512Mask {
    type Output = Self;
    #[inline(always)]
    fn bitand(self, other: Self) -> Self {
        Self(self.0 & other.0)
    }
}

impl BitOr for Avx512Mask {
    type Output = Self;
    #[inline(always)]
    fn bitor(self, other: Self) -> Self {
        Self(self.0 | other.0)
    }
}

/// The comparison `$predicate` lane by lane.
macro_rules! compare {
    ($a:expr, $b:expr, $predicate:ident) => {
        Avx512Mask(unsafe { _mm512_cmp_pd_mask::<$predicate>($a.0, $b.0) })
    };
}

impl Real for Avx512 {
    type Mask = Avx512Mask;
    #[inline(always)]
    fn splat(value: f64) -> Self {
        Self(unsafe { _mm512_set1_pd(value) })
    }
    #[inline(always)]
    fn lt(self, other: Self) -> Avx512Mask {
        compare!(self, other, _CMP_LT_OQ)
    }
    #[inline(always)]
    fn le(self, other: Self) -> Avx512Mask {
        compare!(self, other, _CMP_LE_OQ)
    }
    #[inline(always)]
    fn gt(self, other: Self) -> Avx512Mask {
        compare!(self, other, _CMP_GT_OQ)
    }
    #[inline(always)]
    fn ge(self, other: Self) -> Avx512Mask {
        compare!(self, other, _CMP_GE_OQ)
    }
    #[inline(always)]
    fn ne(self, other: Self) -> Avx512Mask {
        compare!(self, other, _CMP_NEQ_UQ)
    }
    #[inline(always)]
    fn is_nan(self) -> Avx512Mask {
        compare!(self, self, _CMP_UNORD_Q)
    }
    #[inline(always)]
    fn select(mask: Avx512Mask, if_true: Self, if_false: Self) -> Self {
        Self(unsafe { _mm512_mask_blend_pd(mask.0, if_false.0, if_true.0) })
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        Self(unsafe { _mm512_sqrt_pd(self.0) })
    }
    /// `vminpd`: `self < other ? self : other`, as `minpd`.
    #[inline(always)]
    fn min(self, other: Self) -> Self {
        Self(unsafe { _mm512_min_pd(self.0, other.0) })
    }
    /// `vmaxpd`: `self > other ? self : other`, as `maxpd`.
    #[inline(always)]
    fn max(self, other: Self) -> Self {
        Self(unsafe { _mm512_max_pd(self.0, other.0) })
    }
}

impl Lanes for Avx512 {
    #[inline(always)]
    fn from_array(values: [f64; LANES]) -> Self {
        Self(unsafe { _mm512_loadu_pd(values.as_ptr()) })
    }
    #[inline(always)]
    fn to_array(self) -> [f64; LANES] {
        let mut out = [0.0; LANES];
        unsafe { _mm512_storeu_pd(out.as_mut_ptr(), self.0) };
        out
    }
    #[inline(always)]
    fn all(mask: Avx512Mask) -> bool {
        mask.0 == 0xFF
    }
    #[inline(always)]
    fn any(mask: Avx512Mask) -> bool {
        mask.0 != 0
    }
    #[inline(always)]
    fn bitmask(mask: Avx512Mask) -> u32 {
        u32::from(mask.0)
    }
    #[inline(always)]
    fn not(mask: Avx512Mask) -> Avx512Mask {
        Avx512Mask(!mask.0)
    }
    #[inline(always)]
    fn and_bits(self, b: u64) -> Self {
        real(unsafe { _mm512_and_si512(bits(self.0), splat_bits(b)) })
    }
    #[inline(always)]
    fn or_bits(self, b: u64) -> Self {
        real(unsafe { _mm512_or_si512(bits(self.0), splat_bits(b)) })
    }
    #[inline(always)]
    fn or(self, other: Self) -> Self {
        real(unsafe { _mm512_or_si512(bits(self.0), bits(other.0)) })
    }
    #[inline(always)]
    fn shr52(self) -> Self {
        real(unsafe { _mm512_srli_epi64::<52>(bits(self.0)) })
    }
    #[inline(always)]
    fn shl52(self) -> Self {
        real(unsafe { _mm512_slli_epi64::<52>(bits(self.0)) })
    }
    #[inline(always)]
    fn bits_eq(self, b: u64) -> Avx512Mask {
        Avx512Mask(unsafe { _mm512_cmpeq_epi64_mask(bits(self.0), splat_bits(b)) })
    }
}
