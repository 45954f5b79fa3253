//! Blocks of eight `f64` lanes: the [`Lanes`] operations the block code
//! is written in, [`F64x8`] (a plain array of eight, with its comparison
//! masks [`Mask8`]) which any CPU runs, and the choice of lanes at run time.
//!
//! On x86_64 there are three more: SSE2 ([`Portable`], which every x86_64
//! CPU has), and AVX2 and AVX-512, which `on_best_lanes!` uses inside
//! functions compiled for them where [`lane_kind`] says the CPU has them.
//! Each does one IEEE operation per lane for each operation of the trait,
//! and Rust never fuses a multiply and an add unless asked, so a lane is
//! the same bits on all of them (`ln` and `exp`, [`crate::simd_math`], are
//! written in these operations and keep that property; tests check every
//! kind against the others and against `wide` 1.8.0, which the project
//! used before).
//!
//! Wider lanes pay only where a block does much arithmetic per value it
//! moves in and out: the drag law (two `ln` and two `exp` per parcel) runs
//! on the best lanes the CPU has; the split update and the move, whose
//! arithmetic is short beside moving eight vectors into lanes and back,
//! stay on [`Portable`] (`docs/performance.md`, session 14).

use std::ops::{Add, BitAnd, BitOr, Div, Mul, Neg, Not, Sub};

use crate::lanes::Real;

/// A block of eight lanes: [`Real`] plus the moves in and out and the few
/// bit operations `ln` and `exp` need. Every operation acts on each lane on
/// its own.
pub trait Lanes: Real {
    /// The eight values in lanes.
    fn from_array(values: [f64; LANES]) -> Self;
    /// The lanes as an array.
    fn to_array(self) -> [f64; LANES];
    /// True if `mask` holds in every lane.
    fn all(mask: Self::Mask) -> bool;
    /// True if `mask` holds in any lane.
    fn any(mask: Self::Mask) -> bool;
    /// Bit `l` set where `mask` holds in lane `l`.
    fn bitmask(mask: Self::Mask) -> u32;
    /// Where `mask` does not hold.
    fn not(mask: Self::Mask) -> Self::Mask;
    /// Each lane's bits and `bits`.
    fn and_bits(self, bits: u64) -> Self;
    /// Each lane's bits or `bits`.
    fn or_bits(self, bits: u64) -> Self;
    /// The lanes' bits or `other`'s.
    fn or(self, other: Self) -> Self;
    /// Each lane's bits shifted right by 52 (zeros in): the sign and
    /// exponent of an `f64` as an integer.
    fn shr52(self) -> Self;
    /// Each lane's bits shifted left by 52: an integer into the exponent.
    fn shl52(self) -> Self;
    /// Where a lane's bits equal `bits`.
    fn bits_eq(self, bits: u64) -> Self::Mask;
    /// The natural logarithm of each lane ([`crate::simd_math::ln`]).
    #[inline(always)]
    fn ln(self) -> Self {
        crate::simd_math::ln(self)
    }
    /// e to the power of each lane ([`crate::simd_math::exp`]).
    #[inline(always)]
    fn exp(self) -> Self {
        crate::simd_math::exp(self)
    }
}

/// `pub fn name(args) -> R` that runs `generic::<L>(args)` with the lanes
/// [`lane_kind`] picks, inside a function compiled for their instructions.
/// `generic` must be `#[inline(always)]`, so that all of it is compiled for
/// those instructions.
macro_rules! on_best_lanes {
    ($(#[$attr:meta])* $vis:vis fn $name:ident($($arg:ident: $ty:ty),* $(,)?) -> $ret:ty
        => $generic:ident;) => {
        $(#[$attr])*
        #[inline]
        $vis fn $name($($arg: $ty),*) -> $ret {
            #[cfg(target_arch = "x86_64")]
            match $crate::simd::lane_kind() {
                $crate::simd::LaneKind::Avx512 => {
                    #[target_feature(enable = "avx512f")]
                    fn on_avx512($($arg: $ty),*) -> $ret {
                        $generic::<$crate::simd_avx512::Avx512>($($arg),*)
                    }
                    // SAFETY: the CPU has AVX-512F (`lane_kind`).
                    return unsafe { on_avx512($($arg),*) };
                }
                $crate::simd::LaneKind::Avx2 => {
                    #[target_feature(enable = "avx2")]
                    fn on_avx2($($arg: $ty),*) -> $ret {
                        $generic::<$crate::simd_avx2::Avx2>($($arg),*)
                    }
                    // SAFETY: the CPU has AVX2 (`lane_kind`).
                    return unsafe { on_avx2($($arg),*) };
                }
                $crate::simd::LaneKind::Portable => {}
            }
            $generic::<$crate::simd::Portable>($($arg),*)
        }
    };
}
pub(crate) use on_best_lanes;

/// `f()` inside a function compiled for AVX-512F: for tests that run the
/// block code on `simd_avx512::Avx512` beside the other lanes (whether or
/// not `f` is inlined, each of its AVX-512 operations runs as compiled).
///
/// # Safety
/// The CPU must have AVX-512F.
#[cfg(all(test, target_arch = "x86_64"))]
#[target_feature(enable = "avx512f")]
pub(crate) unsafe fn on_avx512<R>(f: impl FnOnce() -> R) -> R {
    f()
}

/// `f()` inside a function compiled for AVX2 (as [`on_avx512`]).
///
/// # Safety
/// The CPU must have AVX2.
#[cfg(all(test, target_arch = "x86_64"))]
#[target_feature(enable = "avx2")]
pub(crate) unsafe fn on_avx2<R>(f: impl FnOnce() -> R) -> R {
    f()
}

/// The results of `generic::<L>(args)` for every kind of lanes this CPU
/// runs: [`F64x8`], SSE2's, and AVX2's and AVX-512's where the CPU has
/// them (tests).
#[cfg(test)]
macro_rules! on_every_lanes {
    ($generic:ident ( $($arg:expr),* $(,)? )) => {{
        #[allow(unused_mut)]
        let mut out = vec![$generic::<$crate::simd::F64x8>($($arg),*)];
        #[cfg(target_arch = "x86_64")]
        {
            out.push($generic::<$crate::simd_sse2::Sse2>($($arg),*));
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU has AVX2 (checked just above).
                out.push(unsafe {
                    $crate::simd::on_avx2(|| $generic::<$crate::simd_avx2::Avx2>($($arg),*))
                });
            }
            if std::arch::is_x86_feature_detected!("avx512f") {
                // SAFETY: the CPU has AVX-512F (checked just above).
                out.push(unsafe {
                    $crate::simd::on_avx512(|| {
                        $generic::<$crate::simd_avx512::Avx512>($($arg),*)
                    })
                });
            }
        }
        out
    }};
}
#[cfg(test)]
pub(crate) use on_every_lanes;

/// The lanes every CPU of the target runs: SSE2's on x86_64, [`F64x8`]
/// elsewhere (the split update's and the move's, and the drag law's on a
/// CPU without AVX2).
#[cfg(target_arch = "x86_64")]
pub type Portable = crate::simd_sse2::Sse2;
/// The lanes every CPU of the target runs: SSE2's on x86_64, [`F64x8`]
/// elsewhere (the split update's and the move's, and the drag law's on a
/// CPU without AVX2).
#[cfg(not(target_arch = "x86_64"))]
pub type Portable = F64x8;

/// The environment variable that picks the lanes of `on_best_lanes!`'s
/// functions (the drag law): `portable`, `avx2` or `avx512` ([`lane_kind`];
/// to compare them, or to rule the vector unit out when chasing a
/// problem).
pub const SIMD_ENV: &str = "MPPIC_SIMD";

/// The lanes `on_best_lanes!`'s functions (the drag law) run on, and the
/// instructions `widest_instructions!`'s methods (the particle stages)
/// are compiled for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LaneKind {
    /// [`Portable`]: SSE2 on x86_64, [`F64x8`] elsewhere.
    Portable,
    /// AVX2, two 256-bit registers per block; for the particle stages,
    /// all of x86-64-v3.
    Avx2,
    /// AVX-512F, one 512-bit register per block; for the particle stages,
    /// all of x86-64-v4 (AVX-512 F, BW, CD, DQ and VL, and v3).
    Avx512,
}

/// The lanes of this process: what [`SIMD_ENV`] names (`portable`, `avx2`
/// or `avx512`) if the CPU runs it, else the widest the CPU has, where
/// AVX2 needs all of x86-64-v3 and AVX-512 all of x86-64-v4 (every CPU
/// with AVX-512 but the Xeon Phi has them). Decided once per process
/// (then an atomic load).
#[inline]
pub fn lane_kind() -> LaneKind {
    static CHOICE: std::sync::OnceLock<LaneKind> = std::sync::OnceLock::new();
    *CHOICE.get_or_init(|| {
        #[cfg(target_arch = "x86_64")]
        {
            let avx2 = x86_64_v3();
            let avx512 = avx2 && x86_64_v4();
            let asked = std::env::var(SIMD_ENV).unwrap_or_default();
            match asked.as_str() {
                "portable" => LaneKind::Portable,
                "avx2" if avx2 => LaneKind::Avx2,
                _ if avx512 => LaneKind::Avx512,
                _ if avx2 => LaneKind::Avx2,
                _ => LaneKind::Portable,
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            LaneKind::Portable
        }
    })
}

/// A method whose body is compiled three times, for x86-64-v4 (AVX-512),
/// for x86-64-v3 (AVX2) and for the target's baseline, and which runs the
/// copy [`lane_kind`] picks: a stage's loops over its parcels, written
/// once in plain Rust and the [`Portable`] lanes, run with the CPU's
/// wider instructions.
///
/// ```ignore
/// widest_instructions! {
///     /// Docs of the method.
///     fn map_coupling(&mut self) [map_coupling_avx512, map_coupling_avx2, map_coupling_portable] {
///         /* body */
///     }
/// }
/// ```
///
/// The three names in brackets are the copies' (private) names. After
/// them, `; NAME` declares in each copy a constant `NAME: LaneKind` saying
/// which instructions that copy is compiled for (`Avx512`, `Avx2` or
/// `Portable`), for the calls whose lanes follow the code's instructions
/// (`update::BlockLanes`). Closures
/// in the body are compiled for the instructions of the copy they are
/// written in, so the per-chunk closures a stage hands to rayon, with
/// their `#[inline(always)]` stencils, gathers and scatters, get the wide
/// instructions too. The bits do not change: Rust never fuses a multiply
/// and an add unless asked, so each operation is the same IEEE operation
/// in every encoding (a run's checkpoint under each `MPPIC_SIMD` is
/// compared byte for byte in `crates/mppic/tests/lanes.rs`). The lanes
/// stay what the code says (only the drag law's widen, `on_best_lanes!`);
/// what changes is the compiler's choice of encodings, registers and
/// conversions, which made problem C's step 12–13 % shorter on one thread
/// with the v4 copies on a Zen 5 (the coupling map 21 %, the update 14 %;
/// session 22) and 4–9 % with the v3 copies on a Zen 3 (session 23;
/// `docs/performance.md`).
#[macro_export]
macro_rules! widest_instructions {
    (
        $(#[$attr:meta])*
        $vis:vis fn $name:ident $(<$($generic:ident: $bound:path),* $(,)?>)?
            (&mut $this:ident $(, $arg:ident: $ty:ty)* $(,)?) $(-> $ret:ty)?
            [$on_avx512:ident, $on_avx2:ident, $portable:ident $(; $copy:ident)?]
            $body:block
    ) => {
        $(#[$attr])*
        #[inline]
        $vis fn $name $(<$($generic: $bound),*>)? (&mut $this $(, $arg: $ty)*) $(-> $ret)? {
            #[cfg(target_arch = "x86_64")]
            match $crate::simd::lane_kind() {
                $crate::simd::LaneKind::Avx512 => {
                    // SAFETY: the CPU has all of x86-64-v4 (`lane_kind`).
                    return unsafe { $this.$on_avx512($($arg),*) };
                }
                $crate::simd::LaneKind::Avx2 => {
                    // SAFETY: the CPU has all of x86-64-v3 (`lane_kind`).
                    return unsafe { $this.$on_avx2($($arg),*) };
                }
                $crate::simd::LaneKind::Portable => {}
            }
            $this.$portable($($arg),*)
        }

        #[cfg(target_arch = "x86_64")]
        #[target_feature(
            enable = "avx512f,avx512bw,avx512cd,avx512dq,avx512vl,avx2,fma,bmi1,bmi2,lzcnt,movbe,f16c,popcnt"
        )]
        fn $on_avx512 $(<$($generic: $bound),*>)? (&mut $this $(, $arg: $ty)*) $(-> $ret)? {
            $(const $copy: $crate::simd::LaneKind = $crate::simd::LaneKind::Avx512;)?
            $body
        }

        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt,movbe,f16c,popcnt")]
        fn $on_avx2 $(<$($generic: $bound),*>)? (&mut $this $(, $arg: $ty)*) $(-> $ret)? {
            $(const $copy: $crate::simd::LaneKind = $crate::simd::LaneKind::Avx2;)?
            $body
        }

        #[inline(always)]
        fn $portable $(<$($generic: $bound),*>)? (&mut $this $(, $arg: $ty)*) $(-> $ret)? {
            $(const $copy: $crate::simd::LaneKind = $crate::simd::LaneKind::Portable;)?
            $body
        }
    };
}

/// Whether the CPU runs x86-64-v3 (AVX2, FMA, BMI1/2, LZCNT, MOVBE, F16C,
/// POPCNT), which [`widest_instructions!`]'s AVX2 copies are compiled for.
#[cfg(target_arch = "x86_64")]
fn x86_64_v3() -> bool {
    use std::arch::is_x86_feature_detected as has;
    has!("avx2")
        && has!("fma")
        && has!("bmi1")
        && has!("bmi2")
        && has!("lzcnt")
        && has!("movbe")
        && has!("f16c")
        && has!("popcnt")
}

/// Whether the CPU runs x86-64-v4's AVX-512 (F, BW, CD, DQ, VL), which
/// [`widest_instructions!`]'s AVX-512 copies are compiled for with v3's.
/// The DQ and VL parts matter: with AVX-512F alone problem C's update took
/// 7.0 ms per step, with all of v4 6.5 (session 22).
#[cfg(target_arch = "x86_64")]
fn x86_64_v4() -> bool {
    use std::arch::is_x86_feature_detected as has;
    has!("avx512f") && has!("avx512bw") && has!("avx512cd") && has!("avx512dq") && has!("avx512vl")
}

/// Lanes in a block.
pub const LANES: usize = 8;

/// Eight `f64` lanes.
#[derive(Debug, Clone, Copy, PartialEq)]
#[repr(C, align(64))]
pub struct F64x8(pub [f64; LANES]);

/// A lane-wise truth value: all 64 bits set where true, none where false
/// (the bit pattern of x86's packed comparisons).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(C, align(64))]
pub struct Mask8(pub [u64; LANES]);

/// `f` on each lane.
#[inline(always)]
fn each<T: Copy, U: Copy + Default>(a: [T; LANES], f: impl Fn(T) -> U) -> [U; LANES] {
    let mut out = [U::default(); LANES];
    for (o, &x) in out.iter_mut().zip(&a) {
        *o = f(x);
    }
    out
}

/// `f` on each pair of lanes.
#[inline(always)]
fn each2<T: Copy, U: Copy + Default>(
    a: [T; LANES],
    b: [T; LANES],
    f: impl Fn(T, T) -> U,
) -> [U; LANES] {
    let mut out = [U::default(); LANES];
    for ((o, &x), &y) in out.iter_mut().zip(&a).zip(&b) {
        *o = f(x, y);
    }
    out
}

/// All bits where `b` holds.
#[inline(always)]
fn bits_of(b: bool) -> u64 {
    if b {
        u64::MAX
    } else {
        0
    }
}

impl F64x8 {
    /// Every lane zero.
    pub const ZERO: Self = Self([0.0; LANES]);

    /// `value` in every lane.
    #[inline(always)]
    pub fn splat(value: f64) -> Self {
        Self([value; LANES])
    }
    /// The lanes as an array.
    #[inline(always)]
    pub fn to_array(self) -> [f64; LANES] {
        self.0
    }
    /// Each lane's bits.
    #[inline(always)]
    pub fn to_bits(self) -> [u64; LANES] {
        each(self.0, f64::to_bits)
    }
    /// Lanes from their bits.
    #[inline(always)]
    pub fn from_bits(bits: [u64; LANES]) -> Self {
        Self(each(bits, f64::from_bits))
    }
    /// `self < other` (false where either is NaN).
    #[inline(always)]
    pub fn lt(self, other: Self) -> Mask8 {
        Mask8(each2(self.0, other.0, |a, b| bits_of(a < b)))
    }
    /// `self <= other`.
    #[inline(always)]
    pub fn le(self, other: Self) -> Mask8 {
        Mask8(each2(self.0, other.0, |a, b| bits_of(a <= b)))
    }
    /// `self > other`.
    #[inline(always)]
    pub fn gt(self, other: Self) -> Mask8 {
        Mask8(each2(self.0, other.0, |a, b| bits_of(a > b)))
    }
    /// `self >= other`.
    #[inline(always)]
    pub fn ge(self, other: Self) -> Mask8 {
        Mask8(each2(self.0, other.0, |a, b| bits_of(a >= b)))
    }
    /// `self != other` (true where either is NaN).
    #[inline(always)]
    pub fn ne(self, other: Self) -> Mask8 {
        Mask8(each2(self.0, other.0, |a, b| bits_of(a != b)))
    }
    /// Where a lane is NaN.
    #[inline(always)]
    pub fn is_nan(self) -> Mask8 {
        Mask8(each(self.0, |a| bits_of(a.is_nan())))
    }
    /// `self < other ? self : other` in each lane (x86's `minpd`: a NaN in
    /// either gives `other`).
    #[inline(always)]
    pub fn min(self, other: Self) -> Self {
        Self(each2(self.0, other.0, |a, b| if a < b { a } else { b }))
    }
    /// `self > other ? self : other` in each lane (`maxpd`).
    #[inline(always)]
    pub fn max(self, other: Self) -> Self {
        Self(each2(self.0, other.0, |a, b| if a > b { a } else { b }))
    }
    /// The correctly rounded square root of each lane.
    #[inline(always)]
    pub fn sqrt(self) -> Self {
        Self(each(self.0, f64::sqrt))
    }
}

impl Mask8 {
    /// `if_true` where the mask holds, `if_false` elsewhere (a bit blend).
    #[inline(always)]
    pub fn select(self, if_true: F64x8, if_false: F64x8) -> F64x8 {
        let (t, f) = (if_true.to_bits(), if_false.to_bits());
        let mut out = f;
        for ((o, &t), &m) in out.iter_mut().zip(&t).zip(&self.0) {
            *o = (t & m) | (*o & !m);
        }
        F64x8::from_bits(out)
    }
    /// True if every lane holds.
    #[inline(always)]
    pub fn all(self) -> bool {
        self.0.iter().fold(u64::MAX, |a, &m| a & m) != 0
    }
    /// True if any lane holds.
    #[inline(always)]
    pub fn any(self) -> bool {
        self.0.iter().fold(0, |a, &m| a | m) != 0
    }
    /// Bit `l` set where lane `l` holds.
    #[inline(always)]
    pub fn to_bitmask(self) -> u32 {
        let mut out = 0;
        for (l, &m) in self.0.iter().enumerate() {
            out |= ((m >> 63) as u32) << l;
        }
        out
    }
}

impl Lanes for F64x8 {
    #[inline(always)]
    fn from_array(values: [f64; LANES]) -> Self {
        Self(values)
    }
    #[inline(always)]
    fn to_array(self) -> [f64; LANES] {
        self.0
    }
    #[inline(always)]
    fn all(mask: Mask8) -> bool {
        mask.all()
    }
    #[inline(always)]
    fn any(mask: Mask8) -> bool {
        mask.any()
    }
    #[inline(always)]
    fn bitmask(mask: Mask8) -> u32 {
        mask.to_bitmask()
    }
    #[inline(always)]
    fn not(mask: Mask8) -> Mask8 {
        !mask
    }
    #[inline(always)]
    fn and_bits(self, bits: u64) -> Self {
        Self::from_bits(each(self.to_bits(), |b| b & bits))
    }
    #[inline(always)]
    fn or_bits(self, bits: u64) -> Self {
        Self::from_bits(each(self.to_bits(), |b| b | bits))
    }
    #[inline(always)]
    fn or(self, other: Self) -> Self {
        Self::from_bits(each2(self.to_bits(), other.to_bits(), |a, b| a | b))
    }
    #[inline(always)]
    fn shr52(self) -> Self {
        Self::from_bits(each(self.to_bits(), |b| b >> 52))
    }
    #[inline(always)]
    fn shl52(self) -> Self {
        Self::from_bits(each(self.to_bits(), |b| b << 52))
    }
    #[inline(always)]
    fn bits_eq(self, bits: u64) -> Mask8 {
        Mask8(each(self.to_bits(), |b| bits_of(b == bits)))
    }
}

impl From<[f64; LANES]> for F64x8 {
    #[inline(always)]
    fn from(values: [f64; LANES]) -> Self {
        Self(values)
    }
}

macro_rules! lane_op {
    ($trait:ident, $method:ident, $op:tt) => {
        impl $trait for F64x8 {
            type Output = Self;
            #[inline(always)]
            fn $method(self, other: Self) -> Self {
                Self(each2(self.0, other.0, |a, b| a $op b))
            }
        }
    };
}
lane_op!(Add, add, +);
lane_op!(Sub, sub, -);
lane_op!(Mul, mul, *);
lane_op!(Div, div, /);

impl Neg for F64x8 {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        Self(each(self.0, |a| -a))
    }
}

impl BitAnd for Mask8 {
    type Output = Self;
    #[inline(always)]
    fn bitand(self, other: Self) -> Self {
        Self(each2(self.0, other.0, |a, b| a & b))
    }
}

impl BitOr for Mask8 {
    type Output = Self;
    #[inline(always)]
    fn bitor(self, other: Self) -> Self {
        Self(each2(self.0, other.0, |a, b| a | b))
    }
}

impl Not for Mask8 {
    type Output = Self;
    #[inline(always)]
    fn not(self) -> Self {
        Self(each(self.0, |a| !a))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn comparisons_select_and_bitmask_follow_the_lanes() {
        let a = F64x8([0.0, -0.0, 1.0, f64::NAN, -2.0, 3.0, f64::INFINITY, 5.0]);
        let b = F64x8::splat(1.0);
        let lt = a.lt(b);
        assert_eq!(lt.to_bitmask(), 0b0001_0011);
        assert_eq!(a.ge(b).to_bitmask(), 0b1110_0100);
        assert_eq!(a.ne(b).to_bitmask(), 0b1111_1011);
        assert_eq!(a.is_nan().to_bitmask(), 0b0000_1000);
        let picked = lt.select(a, F64x8::splat(7.0)).to_array();
        assert_eq!(picked[0].to_bits(), 0.0f64.to_bits());
        assert_eq!(picked[1].to_bits(), (-0.0f64).to_bits());
        assert_eq!(picked[2], 7.0);
        assert_eq!(picked[4], -2.0);
        assert!(lt.any() && !lt.all());
        assert!(b.le(b).all() && !b.lt(b).any());
        assert_eq!((lt | !lt).to_bitmask(), 0xFF);
        assert_eq!((lt & !lt).to_bitmask(), 0);
    }

    #[test]
    fn arithmetic_is_one_ieee_operation_per_lane() {
        let a = F64x8([0.1, -2.3, 4.7e-3, 1e300, -1e-300, 3.0, 7.0, -0.0]);
        let b = F64x8([-1.9, 0.37, 8.1, 1e10, 1e-10, 3.0, 0.0, 2.0]);
        type Op = fn(f64, f64) -> f64;
        let ops: [(F64x8, Op); 4] = [
            (a + b, |x, y| x + y),
            (a - b, |x, y| x - y),
            (a * b, |x, y| x * y),
            (a / b, |x, y| x / y),
        ];
        for (lanes, op) in ops {
            for l in 0..LANES {
                assert_eq!(lanes.0[l].to_bits(), op(a.0[l], b.0[l]).to_bits());
            }
        }
        for l in 0..LANES {
            assert_eq!((-a).0[l].to_bits(), (-a.0[l]).to_bits());
            assert_eq!(a.sqrt().0[l].to_bits(), a.0[l].sqrt().to_bits());
        }
    }
}
