//! One arithmetic for one parcel and for a block of parcels in SIMD lanes.
//!
//! The split velocity update ([`crate::update`]) and friction
//! ([`crate::friction`]) are written once, generic over [`Real`]: `f64` for
//! one parcel, [`F64x8`] for [`DRAG_LANES`](crate::drag::DRAG_LANES)
//! parcels at once. Every operation of the trait is
//! one IEEE operation per lane, with the same semantics in both types —
//! [`Real::min`] and [`Real::max`] are x86's `minpd`/`maxpd` (`a < b ? a :
//! b`, so a NaN in either gives the second operand) — so a lane of a block
//! is the same bits as the same parcel alone, whatever its neighbours.

use std::ops::{Add, BitAnd, BitOr, Div, Mul, Neg, Sub};

use crate::simd::{F64x8, Lanes, Mask8};
use glam::DVec3;

/// A real number (`f64`) or a block of them in SIMD lanes (`F64x8`), with
/// lane-wise comparisons giving a [`Real::Mask`].
pub trait Real:
    Copy
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
{
    /// The result of a comparison, lane by lane (`bool` for `f64`).
    type Mask: Copy + BitAnd<Output = Self::Mask> + BitOr<Output = Self::Mask>;
    /// `value` in every lane.
    fn splat(value: f64) -> Self;
    /// `self < other`.
    fn lt(self, other: Self) -> Self::Mask;
    /// `self <= other`.
    fn le(self, other: Self) -> Self::Mask;
    /// `self > other`.
    fn gt(self, other: Self) -> Self::Mask;
    /// `self >= other`.
    fn ge(self, other: Self) -> Self::Mask;
    /// `self != other` (true where either is NaN).
    fn ne(self, other: Self) -> Self::Mask;
    /// Where `self` is NaN.
    fn is_nan(self) -> Self::Mask;
    /// `if_true` where `mask` holds, `if_false` elsewhere.
    fn select(mask: Self::Mask, if_true: Self, if_false: Self) -> Self;
    /// The square root.
    fn sqrt(self) -> Self;
    /// `self < other ? self : other` (`minpd`).
    fn min(self, other: Self) -> Self;
    /// `self > other ? self : other` (`maxpd`).
    fn max(self, other: Self) -> Self;
    /// `f64::clamp`'s semantics: `low` below it, `high` above it, a NaN
    /// kept.
    #[inline(always)]
    fn clamp(self, low: Self, high: Self) -> Self {
        Self::select(self.lt(low), low, Self::select(self.gt(high), high, self))
    }
}

impl Real for f64 {
    type Mask = bool;
    #[inline(always)]
    fn splat(value: f64) -> Self {
        value
    }
    #[inline(always)]
    fn lt(self, other: Self) -> bool {
        self < other
    }
    #[inline(always)]
    fn le(self, other: Self) -> bool {
        self <= other
    }
    #[inline(always)]
    fn gt(self, other: Self) -> bool {
        self > other
    }
    #[inline(always)]
    fn ge(self, other: Self) -> bool {
        self >= other
    }
    #[inline(always)]
    fn ne(self, other: Self) -> bool {
        self != other
    }
    #[inline(always)]
    fn is_nan(self) -> bool {
        f64::is_nan(self)
    }
    #[inline(always)]
    fn select(mask: bool, if_true: Self, if_false: Self) -> Self {
        if mask {
            if_true
        } else {
            if_false
        }
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
    #[inline(always)]
    fn min(self, other: Self) -> Self {
        if self < other {
            self
        } else {
            other
        }
    }
    #[inline(always)]
    fn max(self, other: Self) -> Self {
        if self > other {
            self
        } else {
            other
        }
    }
}

impl Real for F64x8 {
    type Mask = Mask8;
    #[inline(always)]
    fn splat(value: f64) -> Self {
        F64x8::splat(value)
    }
    #[inline(always)]
    fn lt(self, other: Self) -> Mask8 {
        F64x8::lt(self, other)
    }
    #[inline(always)]
    fn le(self, other: Self) -> Mask8 {
        F64x8::le(self, other)
    }
    #[inline(always)]
    fn gt(self, other: Self) -> Mask8 {
        F64x8::gt(self, other)
    }
    #[inline(always)]
    fn ge(self, other: Self) -> Mask8 {
        F64x8::ge(self, other)
    }
    #[inline(always)]
    fn ne(self, other: Self) -> Mask8 {
        F64x8::ne(self, other)
    }
    #[inline(always)]
    fn is_nan(self) -> Mask8 {
        F64x8::is_nan(self)
    }
    #[inline(always)]
    fn select(mask: Mask8, if_true: Self, if_false: Self) -> Self {
        mask.select(if_true, if_false)
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        F64x8::sqrt(self)
    }
    #[inline(always)]
    fn min(self, other: Self) -> Self {
        F64x8::min(self, other)
    }
    #[inline(always)]
    fn max(self, other: Self) -> Self {
        F64x8::max(self, other)
    }
}

/// A 3-vector of [`Real`]s: one parcel's (`V3<f64>`, the same bits as
/// `DVec3`) or a block's, component by component.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct V3<T> {
    /// x component.
    pub x: T,
    /// y component.
    pub y: T,
    /// z component.
    pub z: T,
}

impl<T: Real> V3<T> {
    /// (x, y, z).
    #[inline(always)]
    pub fn new(x: T, y: T, z: T) -> Self {
        Self { x, y, z }
    }
    /// `value` in every component and lane.
    #[inline(always)]
    pub fn splat(value: DVec3) -> Self {
        Self::new(T::splat(value.x), T::splat(value.y), T::splat(value.z))
    }
    /// The zero vector.
    #[inline(always)]
    pub fn zero() -> Self {
        Self::splat(DVec3::ZERO)
    }
    /// Each component times `s`.
    #[inline(always)]
    pub fn scale(self, s: T) -> Self {
        Self::new(self.x * s, self.y * s, self.z * s)
    }
    /// x·x' + y·y' + z·z', added left to right (as `DVec3::dot`).
    #[inline(always)]
    pub fn dot(self, other: Self) -> T {
        self.x * other.x + self.y * other.y + self.z * other.z
    }
    /// The length √(v·v) (as `DVec3::length`).
    #[inline(always)]
    pub fn length(self) -> T {
        self.dot(self).sqrt()
    }
    /// `f` applied to each component.
    #[inline(always)]
    pub fn map(self, f: impl Fn(T) -> T) -> Self {
        Self::new(f(self.x), f(self.y), f(self.z))
    }
    /// `f` applied to each component pair.
    #[inline(always)]
    pub fn zip(self, other: Self, f: impl Fn(T, T) -> T) -> Self {
        Self::new(f(self.x, other.x), f(self.y, other.y), f(self.z, other.z))
    }
    /// `f` applied to each component triple.
    #[inline(always)]
    pub fn zip3(self, b: Self, c: Self, f: impl Fn(T, T, T) -> T) -> Self {
        Self::new(
            f(self.x, b.x, c.x),
            f(self.y, b.y, c.y),
            f(self.z, b.z, c.z),
        )
    }
    /// `if_true` where `mask` holds, `if_false` elsewhere (every component).
    #[inline(always)]
    pub fn select(mask: T::Mask, if_true: Self, if_false: Self) -> Self {
        if_true.zip(if_false, |t, f| T::select(mask, t, f))
    }
}

impl<T: Real> Add for V3<T> {
    type Output = Self;
    #[inline(always)]
    fn add(self, o: Self) -> Self {
        self.zip(o, |a, b| a + b)
    }
}

impl<T: Real> Sub for V3<T> {
    type Output = Self;
    #[inline(always)]
    fn sub(self, o: Self) -> Self {
        self.zip(o, |a, b| a - b)
    }
}

impl<T: Real> Neg for V3<T> {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        self.map(|a| -a)
    }
}

impl From<DVec3> for V3<f64> {
    #[inline(always)]
    fn from(v: DVec3) -> Self {
        Self::new(v.x, v.y, v.z)
    }
}

impl From<V3<f64>> for DVec3 {
    #[inline(always)]
    fn from(v: V3<f64>) -> Self {
        DVec3::new(v.x, v.y, v.z)
    }
}

/// Lane `l` from `f(l)`, by a plain loop (an array's `map` is not always
/// inlined, and then copies whole blocks).
#[inline(always)]
pub fn lanes_of<L: Lanes>(f: impl Fn(usize) -> f64) -> L {
    let mut v = [0.0; 8];
    for (l, v) in v.iter_mut().enumerate() {
        *v = f(l);
    }
    L::from_array(v)
}

impl<L: Lanes> V3<L> {
    /// Lane `l` from `f(l)` (as [`lanes_of`]).
    #[inline(always)]
    pub fn lanes_of(f: impl Fn(usize) -> DVec3) -> Self {
        let (mut x, mut y, mut z) = ([0.0; 8], [0.0; 8], [0.0; 8]);
        for l in 0..8 {
            let v = f(l);
            (x[l], y[l], z[l]) = (v.x, v.y, v.z);
        }
        Self::new(L::from_array(x), L::from_array(y), L::from_array(z))
    }
    /// Eight vectors, one per lane.
    #[inline(always)]
    pub fn from_lanes(v: &[DVec3; 8]) -> Self {
        Self::lanes_of(|l| v[l])
    }
    /// The vector of each lane.
    #[inline(always)]
    pub fn to_lanes(self) -> [DVec3; 8] {
        let (x, y, z) = (self.x.to_array(), self.y.to_array(), self.z.to_array());
        let mut out = [DVec3::ZERO; 8];
        for (l, v) in out.iter_mut().enumerate() {
            *v = DVec3::new(x[l], y[l], z[l]);
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SPECIAL: [f64; 7] = [
        0.0,
        -0.0,
        1.0,
        -1.0,
        f64::NAN,
        f64::INFINITY,
        f64::MIN_POSITIVE,
    ];

    /// min, max, clamp, the comparisons and select of every pair of special
    /// values on lanes `L`, as bits (comparisons as a lane's 0 or 1).
    fn special_pairs<L: Lanes>() -> Vec<u64> {
        let mut out = Vec::new();
        for &a in &SPECIAL {
            let va = L::splat(a);
            for &b in &SPECIAL {
                let vb = L::splat(b);
                for v in [
                    va.min(vb),
                    va.max(vb),
                    va.clamp(vb, L::splat(2.0)),
                    L::select(va.lt(vb), va, vb),
                    va + vb,
                    va * vb,
                    va / vb,
                    -va,
                    va.sqrt(),
                ] {
                    out.extend(v.to_array().map(f64::to_bits));
                }
                for m in [
                    va.lt(vb),
                    va.le(vb),
                    va.gt(vb),
                    va.ge(vb),
                    va.ne(vb),
                    va.is_nan(),
                ] {
                    out.push(u64::from(L::bitmask(m)));
                }
            }
        }
        out
    }

    /// The scalar and every kind of lanes agree on every special value,
    /// signed zeros and NaN included (bit for bit), and clamp keeps a NaN.
    #[test]
    fn scalar_and_lanes_agree_on_special_values() {
        let mut scalar = Vec::new();
        for &a in &SPECIAL {
            for &b in &SPECIAL {
                for v in [
                    Real::min(a, b),
                    Real::max(a, b),
                    Real::clamp(a, b, 2.0),
                    if a < b { a } else { b },
                    a + b,
                    a * b,
                    a / b,
                    -a,
                    a.sqrt(),
                ] {
                    scalar.extend([v.to_bits(); 8]);
                }
                for m in [a < b, a <= b, a > b, a >= b, a != b, a.is_nan()] {
                    scalar.push(if m { 0xFF } else { 0 });
                }
            }
        }
        for lanes in crate::simd::on_every_lanes!(special_pairs()) {
            assert_eq!(lanes, scalar);
        }
        assert!(Real::clamp(f64::NAN, 0.0, 1.0).is_nan());
        assert_eq!(Real::min(f64::NAN, 1.0), 1.0);
        assert!(Real::min(1.0, f64::NAN).is_nan());
    }

    #[test]
    fn vector_ops_are_dvec3_bits() {
        let a = DVec3::new(0.1, -2.3, 4.7e-3);
        let b = DVec3::new(-1.9, 0.37, 8.1);
        let (va, vb) = (V3::from(a), V3::from(b));
        assert_eq!(va.dot(vb).to_bits(), a.dot(b).to_bits());
        assert_eq!(va.length().to_bits(), a.length().to_bits());
        assert_eq!(DVec3::from(va + vb), a + b);
        assert_eq!(DVec3::from(va - vb), a - b);
        assert_eq!(DVec3::from(va.scale(0.3)), a * 0.3);
        let block = [a, b, a, b, b, a, a, b];
        assert_eq!(V3::<F64x8>::from_lanes(&block).to_lanes(), block);
        #[cfg(target_arch = "x86_64")]
        assert_eq!(
            V3::<crate::simd_sse2::Sse2>::from_lanes(&block).to_lanes(),
            block
        );
    }
}
