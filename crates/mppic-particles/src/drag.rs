//! Interphase drag coefficient D (1/s), Sec. IV.B.
//!
//! The drag acceleration on a particle is D (u_f − u_p) (Eq. 4). The case
//! file picks one [`DragModel`]; the coupling loop matches it once and runs a
//! kernel monomorphised over the matching [`DragLaw`] ([`Snider2001Law`],
//! [`HinderedStokesLaw`], [`ConstantLaw`]), so no branch on the model is
//! taken per parcel.
//!
//! Every law is written in the form D = 9 μf θf^−2.65 / (2 ρp r²) · φ(Re) or
//! directly, never as Cd/Re · |u_r|, so a vanishing slip speed gives the
//! Stokes limit instead of 0/0.

use serde::{Deserialize, Serialize};

use crate::error::{non_negative, positive, ParticleError};
use crate::lanes::lanes_of;
use crate::simd::{on_best_lanes, Lanes};

/// The exponent of the hindered-settling factor θf^−2.65 in Eq. (30).
pub const HINDRANCE_EXPONENT: f64 = 2.65;

/// The smallest fluid volume fraction θf the drag laws use (dimensionless).
///
/// An overpacked cell can map θp ≥ 1 (θf ≤ 0) to a parcel, where θf^−2.65
/// is infinite or NaN. The hindrance is evaluated at max(θf, 0.01), i.e. at
/// most 0.01^−2.65 ≈ 2.0·10⁵: drag stays finite, and the implicit update
/// (Eq. 38) is stable for any finite D.
pub const MIN_FLUID_FRACTION: f64 = 0.01;

/// The Reynolds number above which Eq. (30) uses Cd = 0.44 θf^−2.65.
pub const NEWTON_REYNOLDS: f64 = 1000.0;

/// Hindered-settling factor θf^−2.65 of Eq. (30) (dimensionless), with θf
/// clamped to [[`MIN_FLUID_FRACTION`], 1].
#[inline]
pub fn hindrance(fluid_fraction: f64) -> f64 {
    let f = fluid_fraction.clamp(MIN_FLUID_FRACTION, 1.0);
    // NaN from clamp of NaN is excluded by the finite-input contract; guard
    // anyway so the laws never return NaN.
    if f.is_nan() {
        return 1.0;
    }
    (-HINDRANCE_EXPONENT * f.ln()).exp()
}

/// Particle Reynolds number Re = 2 ρf |u_f − u_p| r / μf, Eq. (31).
#[inline]
pub fn reynolds_number(
    fluid_density: f64,
    fluid_viscosity: f64,
    radius: f64,
    slip_speed: f64,
) -> f64 {
    2.0 * fluid_density * slip_speed * radius / fluid_viscosity
}

/// Drag coefficient Cd of Eq. (30) (dimensionless), Schiller–Naumann form.
///
/// Cd = 24/Re θf^−2.65 (1 + 0.15 Re^0.687) for Re < 1000, and
/// Cd = 0.44 θf^−2.65 for Re ≥ 1000. The paper's text prints 0.5 for the
/// 0.15: with 0.5 the branches disagree at Re = 1000 (Cd·θf^2.65 = 1.41
/// against 0.44), while the Schiller–Naumann 0.15 (the paper's reference
/// \[4\], Gidaspow) joins them (0.438 against 0.44). This is infinite at
/// Re = 0; use [`DragLaw::coefficient`] for D, which is finite there.
pub fn drag_coefficient(reynolds: f64, fluid_fraction: f64) -> f64 {
    let h = hindrance(fluid_fraction);
    if reynolds < NEWTON_REYNOLDS {
        24.0 / reynolds * h * (1.0 + 0.15 * reynolds.powf(0.687))
    } else {
        0.44 * h
    }
}

/// The per-parcel values a drag law reads.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DragInputs {
    /// Particle material density ρp (kg/m³).
    pub particle_density: f64,
    /// Particle radius r (m).
    pub radius: f64,
    /// Fluid volume fraction at the parcel θf = 1 − θp (dimensionless).
    pub fluid_fraction: f64,
    /// Slip speed |u_f − u_p| (m/s), old-time.
    pub slip_speed: f64,
}

/// How many parcels [`DragLaw::coefficients`] takes at once.
pub const DRAG_LANES: usize = 8;

/// Which interpolated inputs a drag law reads ([`DragLaw::reads`]): a pass
/// may leave the others at their defaults (θf = 1, slip 0) and skip the
/// gathers they need. The parcel's density and radius are always read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DragReads {
    /// Whether [`DragInputs::fluid_fraction`] is read (a θp gather).
    pub fluid_fraction: bool,
    /// Whether [`DragInputs::slip_speed`] is read (a u_f gather).
    pub slip_speed: bool,
}

impl DragReads {
    /// Every input.
    pub const ALL: Self = Self {
        fluid_fraction: true,
        slip_speed: true,
    };
}

/// One drag law: the coefficient D (1/s) of a parcel. Implementations are
/// small `Copy` values with the fluid properties folded in.
pub trait DragLaw: Copy + Send + Sync {
    /// The drag coefficient D (1/s), finite and ≥ 0 for finite inputs with
    /// positive density and radius.
    fn coefficient(&self, p: &DragInputs) -> f64;

    /// D (1/s) of [`DRAG_LANES`] parcels at once, each the same bits as
    /// [`DragLaw::coefficient`] of that parcel. A pass over many parcels
    /// gathers their inputs a block at a time and calls this, so that the
    /// law's arithmetic runs apart from the interpolation (and, where a law
    /// has one, in SIMD lanes).
    #[inline]
    fn coefficients(&self, p: &[DragInputs; DRAG_LANES]) -> [f64; DRAG_LANES] {
        p.map(|p| self.coefficient(&p))
    }

    /// The interpolated inputs this law reads (default: all); D must not
    /// depend on the others.
    #[inline]
    fn reads(&self) -> DragReads {
        DragReads::ALL
    }
}

/// The paper's drag, Eqs. (29)–(31), with Schiller–Naumann's 0.15 (see
/// [`drag_coefficient`]):
///
/// D = Cd (3/8)(ρf/ρp)|u_f − u_p|/r
///   = 9 μf θf^−2.65 / (2 ρp r²) · (1 + 0.15 Re^0.687)       (Re < 1000)
///   = 0.44 θf^−2.65 (3/8)(ρf/ρp)|u_f − u_p|/r                (Re ≥ 1000).
///
/// As |u_r| → 0 it tends to the hindered Stokes value 9 μf θf^−2.65/(2ρp r²).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Snider2001Law {
    /// Fluid density ρf (kg/m³).
    pub fluid_density: f64,
    /// Fluid dynamic viscosity μf (kg/(m s)).
    pub fluid_viscosity: f64,
}

impl DragLaw for Snider2001Law {
    /// One parcel through the same eight-lane code as
    /// [`DragLaw::coefficients`] (the parcel in every lane), so that a
    /// single D is the same bits as the simulation's.
    #[inline]
    fn coefficient(&self, p: &DragInputs) -> f64 {
        self.coefficients(&[*p; DRAG_LANES])[0]
    }

    /// Eight parcels in SIMD lanes (the widest the CPU has, [`Lanes`]).
    /// θf^−2.65 and Re^0.687 are `exp(a ln x)` with [`crate::simd_math`]'s
    /// `ln` and `exp` (the bits of `wide` 1.8.0's on SSE2), which agree with
    /// the standard library's to 33 ULP at most
    /// (4·10⁻¹⁵ relative) over θf ∈ [0.01, 1] and Re ∈ (0, 1000); at θf = 1
    /// the hindrance is exactly 1, at Re = 0 the correction exactly 0. Each
    /// lane is computed on its own, so a parcel's D does not depend on its
    /// neighbours in the block.
    #[inline]
    fn coefficients(&self, p: &[DragInputs; DRAG_LANES]) -> [f64; DRAG_LANES] {
        snider_coefficients(self, p)
    }
}

on_best_lanes! {
    /// [`Snider2001Law`]'s eight lanes, on the widest the CPU has (same
    /// bits: [`crate::simd`]).
    fn snider_coefficients(
        law: &Snider2001Law,
        p: &[DragInputs; DRAG_LANES],
    ) -> [f64; DRAG_LANES] => snider_coefficients_in;
}

#[inline(always)]
fn snider_coefficients_in<L: Lanes>(
    law: &Snider2001Law,
    p: &[DragInputs; DRAG_LANES],
) -> [f64; DRAG_LANES] {
    let lanes = |f: fn(&DragInputs) -> f64| lanes_of::<L>(|l| f(&p[l]));
    let density = lanes(|q| q.particle_density);
    let radius = lanes(|q| q.radius);
    let fluid_fraction = lanes(|q| q.fluid_fraction);
    let slip = lanes(|q| q.slip_speed);
    let s = L::splat;
    let one = s(1.0);
    let zero = s(0.0);
    // Hindrance θf^−2.65, θf clamped as in `hindrance` (NaN → 1).
    let clamped = fluid_fraction.max(s(MIN_FLUID_FRACTION)).min(one);
    let h = Lanes::exp(s(-HINDRANCE_EXPONENT) * Lanes::ln(clamped));
    let h = L::select(fluid_fraction.is_nan(), one, h);
    let (rho_f, mu_f) = (s(law.fluid_density), s(law.fluid_viscosity));
    // Eq. (31).
    let re = s(2.0) * rho_f * slip * radius / mu_f;
    let stokes = s(4.5) * mu_f / (density * radius * radius);
    // Re^0.687 as exp(0.687 ln Re); Re = 0 gives 0, never NaN.
    let correction = Lanes::exp(s(0.687) * Lanes::ln(re));
    let correction = L::select(re.gt(zero), correction, zero);
    let below = stokes * h * (one + s(0.15) * correction);
    // Re < 1000 in every lane is the usual case; otherwise (or for a
    // NaN Re, as in the scalar branch) Cd = 0.44 θf^−2.65.
    let stokes_side = re.lt(s(NEWTON_REYNOLDS));
    let d = if L::all(stokes_side) {
        below
    } else {
        let above = s(0.44) * h * s(0.375) * (rho_f / density) * slip / radius;
        L::select(stokes_side, below, above)
    };
    d.to_array()
}

/// Problem A's truncated drag, Cd = 24/Re θf^−2.65, i.e.
/// D = 9 μf θf^−2.65 / (2 ρp r²) (Stokes drag with hindrance; Sec. VI.A).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HinderedStokesLaw {
    /// Fluid dynamic viscosity μf (kg/(m s)).
    pub fluid_viscosity: f64,
}

impl DragLaw for HinderedStokesLaw {
    #[inline]
    fn coefficient(&self, p: &DragInputs) -> f64 {
        4.5 * self.fluid_viscosity / (p.particle_density * p.radius * p.radius)
            * hindrance(p.fluid_fraction)
    }

    /// θf only: Stokes drag does not depend on the slip.
    #[inline]
    fn reads(&self) -> DragReads {
        DragReads {
            fluid_fraction: true,
            slip_speed: false,
        }
    }
}

/// A constant D (1/s), problem B's 10⁵ s⁻¹.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ConstantLaw {
    /// The drag coefficient D (1/s).
    pub coefficient: f64,
}

impl DragLaw for ConstantLaw {
    #[inline]
    fn coefficient(&self, _p: &DragInputs) -> f64 {
        self.coefficient
    }

    /// Nothing interpolated.
    #[inline]
    fn reads(&self) -> DragReads {
        DragReads {
            fluid_fraction: false,
            slip_speed: false,
        }
    }
}

/// Fluid properties the drag laws need.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FluidProperties {
    /// Fluid density ρf (kg/m³).
    pub density: f64,
    /// Fluid dynamic viscosity μf (kg/(m s)).
    pub viscosity: f64,
}

/// The drag model a case file names (Sec. IV.B).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum DragModel {
    /// Eqs. (29)–(31) with Schiller–Naumann's 0.15: [`Snider2001Law`].
    Snider2001,
    /// Cd = 24/Re θf^−2.65 (problem A): [`HinderedStokesLaw`].
    HinderedStokes,
    /// A fixed D (problem B: 1e5 1/s): [`ConstantLaw`].
    Constant {
        /// The drag coefficient D (1/s).
        coefficient: f64,
    },
}

impl DragModel {
    /// Check the model's parameters and the fluid properties it reads.
    pub fn validate(&self, fluid: &FluidProperties) -> Result<(), ParticleError> {
        match *self {
            DragModel::Snider2001 => {
                positive("fluid.density", fluid.density)?;
                positive("fluid.viscosity", fluid.viscosity)?;
            }
            DragModel::HinderedStokes => {
                positive("fluid.viscosity", fluid.viscosity)?;
            }
            DragModel::Constant { coefficient } => {
                non_negative("drag.coefficient", coefficient)?;
            }
        }
        Ok(())
    }

    /// The drag coefficient D (1/s) of one parcel. Convenient outside hot
    /// loops; inside them, match once and use the [`DragLaw`] directly.
    pub fn coefficient(&self, fluid: &FluidProperties, p: &DragInputs) -> f64 {
        match *self {
            DragModel::Snider2001 => Snider2001Law {
                fluid_density: fluid.density,
                fluid_viscosity: fluid.viscosity,
            }
            .coefficient(p),
            DragModel::HinderedStokes => HinderedStokesLaw {
                fluid_viscosity: fluid.viscosity,
            }
            .coefficient(p),
            DragModel::Constant { coefficient } => coefficient,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const AIR: FluidProperties = FluidProperties {
        density: 1.093,
        viscosity: 1.95e-5,
    };

    /// A law's D does not move when an input it says it does not read
    /// changes, and the paper's law reads both.
    #[test]
    fn reads_are_honest() {
        let snider = Snider2001Law {
            fluid_density: AIR.density,
            fluid_viscosity: AIR.viscosity,
        };
        let stokes = HinderedStokesLaw {
            fluid_viscosity: AIR.viscosity,
        };
        let constant = ConstantLaw { coefficient: 1e5 };
        assert_eq!(snider.reads(), DragReads::ALL);
        let check = |law: &dyn Fn(&DragInputs) -> f64, reads: DragReads| {
            for (slip, theta_f) in [(0.0, 1.0), (0.3, 0.5), (40.0, 0.45), (2.0, 0.9)] {
                let d = law(&inputs(slip, theta_f));
                if !reads.slip_speed {
                    assert_eq!(d.to_bits(), law(&inputs(0.0, theta_f)).to_bits());
                }
                if !reads.fluid_fraction {
                    assert_eq!(d.to_bits(), law(&inputs(slip, 1.0)).to_bits());
                }
            }
        };
        check(&|p| stokes.coefficient(p), stokes.reads());
        check(&|p| constant.coefficient(p), constant.reads());
        assert!(!stokes.reads().slip_speed && stokes.reads().fluid_fraction);
        assert_eq!(
            constant.reads(),
            DragReads {
                fluid_fraction: false,
                slip_speed: false
            }
        );
    }

    fn inputs(slip: f64, theta_f: f64) -> DragInputs {
        DragInputs {
            particle_density: 2500.0,
            radius: 3e-4,
            fluid_fraction: theta_f,
            slip_speed: slip,
        }
    }

    #[test]
    fn branches_join_at_re_1000() {
        let below = drag_coefficient(1000.0 - 1e-9, 1.0);
        let above = drag_coefficient(1000.0, 1.0);
        assert!((below - 0.4376).abs() < 1e-3, "{below}");
        assert!((below - above).abs() / above < 0.006);
    }

    #[test]
    fn law_matches_cd_form() {
        let law = Snider2001Law {
            fluid_density: AIR.density,
            fluid_viscosity: AIR.viscosity,
        };
        for slip in [0.01, 0.3, 2.0, 40.0, 200.0] {
            let p = inputs(slip, 0.7);
            let re = reynolds_number(AIR.density, AIR.viscosity, p.radius, slip);
            let cd = drag_coefficient(re, 0.7);
            let d = cd * 0.375 * AIR.density / p.particle_density * slip / p.radius;
            let got = law.coefficient(&p);
            assert!((got - d).abs() <= 1e-12 * d, "slip {slip}: {got} vs {d}");
        }
    }

    #[test]
    fn zero_slip_is_hindered_stokes() {
        let law = Snider2001Law {
            fluid_density: AIR.density,
            fluid_viscosity: AIR.viscosity,
        };
        let d0 = law.coefficient(&inputs(0.0, 0.7));
        let stokes = 9.0 * AIR.viscosity * 0.7f64.powf(-2.65) / (2.0 * 2500.0 * 9e-8);
        assert!((d0 - stokes).abs() < 1e-12 * stokes);
        let hs = HinderedStokesLaw {
            fluid_viscosity: AIR.viscosity,
        };
        assert!((hs.coefficient(&inputs(5.0, 0.7)) - stokes).abs() < 1e-12 * stokes);
    }

    #[test]
    fn hindered_settling_factor() {
        // θf^−2.65 at θf = 0.8: exp(−2.65 ln 0.8) = 1.80639...
        assert!((hindrance(0.8) - (-2.65 * 0.8f64.ln()).exp()).abs() < 1e-14);
        assert!((hindrance(0.8) - 1.806_39).abs() < 1e-5);
        assert_eq!(hindrance(1.0), 1.0);
        // Problem A: D = 90 θf^−2.65 1/s.
        let a = HinderedStokesLaw {
            fluid_viscosity: 0.02,
        };
        let p = DragInputs {
            particle_density: 1000.0,
            radius: 1e-3,
            fluid_fraction: 0.8,
            slip_speed: 1.0,
        };
        assert!((a.coefficient(&p) - 90.0 * hindrance(0.8)).abs() < 1e-10);
        // Overpacked: finite.
        assert!(hindrance(-2.0).is_finite() && hindrance(0.0).is_finite());
    }

    #[test]
    fn constant_is_constant_and_validated() {
        let m = DragModel::Constant { coefficient: 1e5 };
        assert_eq!(m.coefficient(&AIR, &inputs(1.0, 0.5)), 1e5);
        assert!(m.validate(&AIR).is_ok());
        assert!(DragModel::Constant { coefficient: -1.0 }
            .validate(&AIR)
            .is_err());
    }

    /// The paper's D with the standard library's `ln`/`exp`: the reference
    /// the eight-lane kernel is held to.
    fn snider_by_std(law: &Snider2001Law, p: &DragInputs) -> f64 {
        let h = hindrance(p.fluid_fraction);
        let re = reynolds_number(
            law.fluid_density,
            law.fluid_viscosity,
            p.radius,
            p.slip_speed,
        );
        if re < NEWTON_REYNOLDS {
            let stokes = 4.5 * law.fluid_viscosity / (p.particle_density * p.radius * p.radius);
            let correction = if re > 0.0 {
                (0.687 * re.ln()).exp()
            } else {
                0.0
            };
            stokes * h * (1.0 + 0.15 * correction)
        } else {
            0.44 * h * 0.375 * (law.fluid_density / p.particle_density) * p.slip_speed / p.radius
        }
    }

    #[test]
    fn eight_lane_law_agrees_with_the_standard_library() {
        let law = Snider2001Law {
            fluid_density: AIR.density,
            fluid_viscosity: AIR.viscosity,
        };
        let mut worst = 0.0f64;
        // θf from past close pack to clear fluid; slips from 0 through the
        // Newton branch (Re = 1000 at about 30 m/s here).
        for i in 0..=200 {
            let theta_f = 0.005 + 0.995 * i as f64 / 200.0;
            for slip in [
                0.0, 1e-9, 1e-4, 0.01, 0.1, 0.5, 1.0, 3.0, 10.0, 29.0, 29.74, 30.0, 80.0,
            ] {
                let p = inputs(slip, theta_f);
                let d = law.coefficient(&p);
                let reference = snider_by_std(&law, &p);
                worst = worst.max((d - reference).abs() / reference);
            }
        }
        assert!(worst < 1e-14, "largest relative difference {worst:e}");
        // θf = 1 and no slip: exactly the Stokes value, hindrance 1, no
        // Reynolds correction.
        let stokes = 4.5 * AIR.viscosity / (2500.0 * 3e-4 * 3e-4);
        assert_eq!(law.coefficient(&inputs(0.0, 1.0)), stokes);
    }

    proptest::proptest! {
        /// A parcel's D does not depend on where it sits in a block or on
        /// the parcels beside it (so not on the order of the parcels, the
        /// chunking or the thread count).
        #[test]
        fn a_lane_does_not_see_its_neighbours(
            theta_f in proptest::collection::vec(0.0f64..1.2, 8),
            slip in proptest::collection::vec(0.0f64..60.0, 8),
            radius in proptest::collection::vec(1e-5f64..1e-3, 8),
            lane in 0usize..8,
        ) {
            let law = Snider2001Law { fluid_density: AIR.density, fluid_viscosity: AIR.viscosity };
            let block = sand_block(&theta_f, &slip, &radius);
            let d = law.coefficients(&block);
            let alone = law.coefficient(&block[lane]);
            proptest::prop_assert_eq!(d[lane].to_bits(), alone.to_bits());
            proptest::prop_assert!(d[lane].is_finite() && d[lane] > 0.0);
        }
    }

    /// Eight parcels of sand (ρp 2500 kg/m³) with the given θf, slip
    /// speeds (m/s) and radii (m), for the lane tests.
    fn sand_block(theta_f: &[f64], slip: &[f64], radius: &[f64]) -> [DragInputs; DRAG_LANES] {
        std::array::from_fn(|l| DragInputs {
            particle_density: 2500.0,
            radius: radius[l],
            fluid_fraction: theta_f[l],
            slip_speed: slip[l],
        })
    }

    proptest::proptest! {
        /// The law's lanes give the same bits on every kind of lanes (plain
        /// arrays, SSE2, AVX2 and AVX-512 where the CPU has them), on both sides of
        /// Re = 1000 and for θf outside [0, 1] or NaN.
        #[test]
        fn every_kind_of_lanes_gives_the_same_bits(
            theta_f in proptest::array::uniform8(proptest::prop_oneof![proptest::strategy::Just(f64::NAN), -0.5f64..1.5]),
            slip in proptest::array::uniform8(proptest::prop_oneof![proptest::strategy::Just(0.0), 0.0f64..1e3]),
            radius in proptest::array::uniform8(1e-6f64..1e-2),
        ) {
            let law = Snider2001Law { fluid_density: AIR.density, fluid_viscosity: AIR.viscosity };
            let block = sand_block(&theta_f, &slip, &radius);
            let all = crate::simd::on_every_lanes!(snider_coefficients_in(&law, &block));
            for other in &all[1..] {
                proptest::prop_assert_eq!(other.map(f64::to_bits), all[0].map(f64::to_bits));
            }
        }
    }
}
