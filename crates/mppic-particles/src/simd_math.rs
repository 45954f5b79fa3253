//! `ln` and `exp` on eight lanes ([`Lanes`]), for the drag law's
//! θf^−2.65 and Re^0.687 (`exp(a ln x)`).
//!
//! The algorithms are the classic vector ones (Cephes' rational ln on
//! [√½, √2), and exp by reduction with ln 2 split in two, a degree-13
//! Taylor polynomial in Estrin's scheme and 2ⁿ built in the exponent bits),
//! with the constants and the order of operations of `wide` 1.8.0 on SSE2,
//! which the project used before: each result is the same bits as that
//! crate's (a test below checks it on random and special inputs), and
//! agrees with the standard library's to 33 ULP at most over the drag
//! law's ranges. Every step is one IEEE operation per lane (no fused
//! multiply–add), so the bits do not depend on the instructions that
//! compute them.

use crate::simd::Lanes;

/// 2⁵².
const POW2_52: f64 = 4_503_599_627_370_496.0;
/// The exponent bias of an `f64`.
const BIAS: f64 = 1023.0;
/// The sign bit.
const SIGN: u64 = 1 << 63;
/// The exponent bits.
const EXPONENT: u64 = 0x7FF0_0000_0000_0000;
/// The NaN both functions return for an invalid argument.
const NAN_BITS: u64 = 0x7FF8_0000_0000_0000 | (0x101 << 29);

/// `a·b + c`, rounded twice (as `wide`'s `mul_add` without FMA).
#[inline(always)]
fn mul_add<L: Lanes>(a: L, b: L, c: L) -> L {
    a * b + c
}

/// Where a lane is neither infinite nor NaN.
#[inline(always)]
fn is_finite<L: Lanes>(x: L) -> L::Mask {
    L::not(x.and_bits(EXPONENT).bits_eq(EXPONENT))
}

/// Where a lane's sign bit is set (−0.0 and negative NaNs included).
#[inline(always)]
fn is_sign_negative<L: Lanes>(x: L) -> L::Mask {
    L::not(x.and_bits(SIGN).bits_eq(0))
}

/// Each lane rounded to the nearest integer, ties to even, by adding and
/// subtracting 2⁵² with the lane's sign; the result keeps the lane's sign
/// (−0.3 → −0.0), and lanes of magnitude above 2⁵² (or NaN) pass unchanged.
#[inline(always)]
fn round_ties_even<L: Lanes>(x: L) -> L {
    let sign = x.and_bits(SIGN);
    let magic = sign.or_bits(POW2_52.to_bits());
    let rounded = (x + magic) - magic;
    let in_range = x.and_bits(!SIGN).le(L::splat(POW2_52));
    L::select(in_range, rounded.and_bits(!SIGN).or(sign), x)
}

/// 2ⁿ for integral n in each lane, built in the exponent bits, with the
/// subnormal powers 2⁻¹⁰⁷⁴…2⁻¹⁰²³ from a shifted mantissa bit and 0 below.
#[inline(always)]
fn pow2n<L: Lanes>(n: L) -> L {
    let normal = (n + L::splat(BIAS + POW2_52)).shl52();
    let subnormal = n.lt(L::splat(-1022.0));
    if !L::any(subnormal) {
        return normal;
    }
    // Rare: lane by lane.
    let tiny = n.to_array().map(|n| {
        if n >= -1074.0 {
            f64::from_bits(1u64.wrapping_shl((n + 1074.0) as i64 as u32))
        } else {
            0.0
        }
    });
    L::select(subnormal, L::from_array(tiny), normal)
}

/// The unbiased exponent of each lane as an `f64` (the sign bit, if set,
/// adds 2048: callers mask such lanes).
#[inline(always)]
fn exponent<L: Lanes>(x: L) -> L {
    x.shr52().or_bits(POW2_52.to_bits()) - L::splat(POW2_52 + BIAS)
}

/// The mantissa of each lane scaled to [0.5, 1).
#[inline(always)]
fn fraction_half<L: Lanes>(x: L) -> L {
    x.and_bits(0x000F_FFFF_FFFF_FFFF)
        .or_bits(0x3FE0_0000_0000_0000)
}

/// The natural logarithm of each lane: NaN below the smallest normal
/// number (and for −∞), −∞ for ±0 and subnormals, +∞ for +∞, NaN for NaN.
#[inline(always)]
// The constants as Cephes publishes them, digits beyond f64's included.
#[allow(clippy::excessive_precision)]
pub fn ln<L: Lanes>(value: L) -> L {
    const P: [f64; 6] = [
        7.708_387_337_558_853_916_66E0,
        1.793_686_785_078_198_163_13E1,
        1.449_892_253_416_109_308_46E1,
        4.705_791_198_788_817_258_54E0,
        4.974_949_949_767_470_014_25E-1,
        1.018_756_638_045_809_317_96E-4,
    ];
    const Q: [f64; 5] = [
        2.312_516_201_267_653_405_83E1,
        7.115_447_506_185_638_944_66E1,
        8.298_752_669_127_766_032_11E1,
        4.522_791_458_375_322_211_05E1,
        1.128_735_871_891_674_505_90E1,
    ];
    let splat = L::splat;
    // ln 2 = HI + LO, HI with trailing zero bits (fdlibm's e_log.c).
    let ln2_hi = splat(f64::from_bits(0x3FE6_2E42_FEE0_0000));
    let ln2_lo = splat(f64::from_bits(0x3DEA_39EF_3579_3C76));
    let half = splat(0.5);
    let one = splat(1.0);
    let sqrt2 = splat(std::f64::consts::SQRT_2);

    let x = fraction_half(value);
    let e = exponent(value);
    // Mantissa in [√½, √2): below √½ take 2x and one less in the exponent.
    let upper = x.gt(sqrt2 * half);
    let x = L::select(upper, x, x + x);
    let e = L::select(upper, e + one, e);
    let x = x - one;
    let c = |k: usize| splat(P[k]);
    let x2 = x * x;
    let x4 = x2 * x2;
    // P(x) = c0 + … + c5 x⁵ (Estrin).
    let p = mul_add(
        mul_add(c(3), x, c(2)),
        x2,
        mul_add(mul_add(c(5), x, c(4)), x4, mul_add(c(1), x, c(0))),
    );
    let p = x2 * x * p;
    let d = |k: usize| splat(Q[k]);
    // Q(x) = d0 + … + d4 x⁴ + x⁵ (monic).
    let q = mul_add(
        x2,
        mul_add(x, d(3), d(2)),
        mul_add(x4, d(4) + x, mul_add(x, d(1), d(0))),
    );
    let r = p / q;
    let r = mul_add(e, ln2_lo, r);
    let r = r + (x - x2 * half);
    let r = mul_add(e, ln2_hi, r);

    let not_finite = L::not(is_finite(value));
    let below_normal = value.lt(splat(f64::MIN_POSITIVE));
    if !L::any(not_finite | below_normal) {
        return r;
    }
    let nan = splat(f64::from_bits(NAN_BITS));
    let zero_or_subnormal = value.and_bits(EXPONENT).bits_eq(0);
    let r = L::select(below_normal, nan, r);
    let r = L::select(zero_or_subnormal, splat(f64::NEG_INFINITY), r);
    let r = L::select(not_finite, value, r);
    L::select(not_finite & is_sign_negative(value), nan, r)
}

/// e to the power of each lane: 0 below −744.79 (and for −∞), +∞ above
/// 709.783 (and for +∞), NaN for NaN.
#[inline(always)]
// fdlibm's constant as published, digits beyond f64's included.
#[allow(clippy::excessive_precision)]
pub fn exp<L: Lanes>(value: L) -> L {
    // 1/k! for k = 2…13.
    const C: [f64; 12] = [
        1.0 / 2.0,
        1.0 / 6.0,
        1.0 / 24.0,
        1.0 / 120.0,
        1.0 / 720.0,
        1.0 / 5040.0,
        1.0 / 40320.0,
        1.0 / 362880.0,
        1.0 / 3628800.0,
        1.0 / 39916800.0,
        1.0 / 479001600.0,
        1.0 / 6227020800.0,
    ];
    let splat = L::splat;
    let c = |k: usize| splat(C[k]);
    // ln 2 = HI + LO (fdlibm's e_exp.c split).
    let ln2_hi = splat(0.693_145_751_953_125);
    let ln2_lo = splat(1.428_606_820_309_417_232_12E-6);
    let zero = splat(0.0);
    let finite = is_finite(value);
    let underflow = value.lt(splat(-744.79)) & finite;
    if L::all(underflow) {
        return zero;
    }
    let max_r = splat(1023.0);
    let r = round_ties_even(value * splat(std::f64::consts::LOG2_E));
    // 2^r in two factors where r > 1023.
    let big = r.gt(max_r);
    let r_safe = L::select(big, max_r, r);
    let excess = L::select(big, r - max_r, zero);
    let scale = pow2n(excess);
    let x = value - r * ln2_hi;
    let x = x - r * ln2_lo;
    let x2 = x * x;
    let x4 = x2 * x2;
    let x8 = x4 * x4;
    // x + x²/2! + … + x¹³/13! (Estrin).
    let z = mul_add(
        x8,
        mul_add(
            x4,
            mul_add(x, c(11), c(10)),
            mul_add(x2, mul_add(x, c(9), c(8)), mul_add(x, c(7), c(6))),
        ),
        mul_add(
            x4,
            mul_add(x2, mul_add(x, c(5), c(4)), mul_add(x, c(3), c(2))),
            mul_add(x2, mul_add(x, c(1), c(0)), x),
        ),
    );
    let z = (z + splat(1.0)) * scale * pow2n(r_safe);

    let infinity = splat(f64::INFINITY);
    let nan = value.is_nan();
    let negative = is_sign_negative(value);
    let infinite = L::not(finite) & L::not(nan);
    let z = L::select(nan, splat(f64::from_bits(NAN_BITS)), z);
    let z = L::select(value.gt(splat(709.783)) & finite, infinity, z);
    let z = L::select(underflow, zero, z);
    let z = L::select(infinite & L::not(negative), infinity, z);
    L::select(infinite & negative, zero, z)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::simd::F64x8;
    use proptest::prelude::*;

    /// ln and exp of `x` on every kind of lanes this CPU runs (plain
    /// arrays, SSE2, and AVX2 and AVX-512 where the CPU has them), as bits.
    fn ours(x: [f64; 8]) -> Vec<[[u64; 8]; 2]> {
        let bits = |v: [f64; 8]| v.map(f64::to_bits);
        let mut out = vec![[ln(F64x8(x)).to_bits(), exp(F64x8(x)).to_bits()]];
        #[cfg(target_arch = "x86_64")]
        {
            use crate::simd_sse2::Sse2;
            let v = Sse2::from_array(x);
            out.push([bits(ln(v).to_array()), bits(exp(v).to_array())]);
        }
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            #[target_feature(enable = "avx2")]
            fn on_avx2(x: [f64; 8]) -> [[f64; 8]; 2] {
                use crate::simd_avx2::Avx2;
                let v = Avx2::from_array(x);
                [ln(v).to_array(), exp(v).to_array()]
            }
            // SAFETY: the CPU has AVX2 (checked above).
            let [l, e] = unsafe { on_avx2(x) };
            out.push([bits(l), bits(e)]);
        }
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx512f") {
            #[target_feature(enable = "avx512f")]
            fn on_avx512(x: [f64; 8]) -> [[f64; 8]; 2] {
                use crate::simd_avx512::Avx512;
                let v = Avx512::from_array(x);
                [ln(v).to_array(), exp(v).to_array()]
            }
            // SAFETY: the CPU has AVX-512F (checked above).
            let [l, e] = unsafe { on_avx512(x) };
            out.push([bits(l), bits(e)]);
        }
        out
    }
    fn same_as_wide(x: [f64; 8]) {
        let w = wide::f64x8::from(x);
        let theirs = [w.ln(), w.exp()].map(|v| v.to_array().map(f64::to_bits));
        for [l, e] in ours(x) {
            assert_eq!(l, theirs[0], "ln {x:?}");
            assert_eq!(e, theirs[1], "exp {x:?}");
        }
    }

    /// Zeros, infinities, NaNs, subnormals, the cut-offs and their
    /// neighbours give wide's bits.
    #[test]
    fn special_values_are_wides_bits() {
        let special = [
            0.0,
            -0.0,
            1.0,
            -1.0,
            0.5,
            f64::NAN,
            -f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::MIN_POSITIVE,
            f64::MIN_POSITIVE / 4.0,
            5e-324,
            f64::MAX,
            -f64::MAX,
            709.783,
            709.79,
            -744.79,
            -744.8,
            -708.5,
            -720.0,
            -745.2,
            1e-300,
            0.3,
            -0.3,
            2.5,
            -2.5,
            std::f64::consts::SQRT_2 * 0.5,
            std::f64::consts::SQRT_2,
        ];
        for chunk in special.chunks(8) {
            let mut x = [1.0; 8];
            x[..chunk.len()].copy_from_slice(chunk);
            same_as_wide(x);
        }
        for &v in &special {
            same_as_wide([v; 8]);
        }
    }

    /// Against the standard library, over the drag law's ranges.
    #[test]
    fn close_to_the_standard_library() {
        for k in 0..=2000 {
            let theta = 0.01 + 0.99 * k as f64 / 2000.0;
            let l = ln(F64x8::splat(theta)).0[0];
            let ulp = |a: f64, b: f64| (a.to_bits() as i64 - b.to_bits() as i64).abs();
            assert!(ulp(l, theta.ln()) <= 33, "ln {theta}");
            let h = exp(F64x8::splat(-2.65 * l)).0[0];
            assert!(
                ((h - theta.powf(-2.65)) / h).abs() < 4e-15,
                "θf^-2.65 {theta}"
            );
        }
    }

    proptest! {
        /// Random lanes of any bits, and random moderate values, give
        /// wide's bits.
        #[test]
        fn random_lanes_are_wides_bits(
            bits in proptest::array::uniform8(any::<u64>()),
            moderate in proptest::array::uniform8(-800.0f64..800.0),
            positive in proptest::array::uniform8(1e-310f64..1e5),
        ) {
            same_as_wide(bits.map(f64::from_bits));
            same_as_wide(moderate);
            same_as_wide(positive);
        }
    }
}
