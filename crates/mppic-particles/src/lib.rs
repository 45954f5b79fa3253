//! # mppic-particles
//!
//! Everything that happens to a parcel in the MP-PIC method of Snider (2001,
//! J. Comput. Phys. 170, 523–549), Secs. II.B and IV.A–C, as pure
//! per-parcel functions of values the coupling loop gathers from the grid,
//! so gather, update and move can be fused in one pass.
//!
//! One concept per module, in the order of a step:
//!
//! - [`parcels`]: the structure-of-arrays parcel store, species and radius
//!   distributions (Eq. 32), and the counting sort by cell ([`CellSort`]).
//! - [`placement`]: initial parcels at a target θp (random, or a lattice
//!   identical in every cell for problem A).
//! - [`drag`]: D (1/s), Eqs. (29)–(31) with Schiller–Naumann's 0.15, the
//!   hindered Stokes form, or a constant; one serde enum, one `Copy` law each.
//! - [`stress`]: the optional particle normal stress τ, Eq. (33) or
//!   Eqs. (34)–(36), on cells, and ∇τ on the faces.
//! - [`update`]: Eq. (38) (implicit drag), Eq. (39), the limiter of
//!   Eqs. (40)–(41) with Ūp read through [`MeanVelocity`], the
//!   mean-free-path cap of Eqs. (42)–(43); Fig. 1's particles A, B, C.
//! - [`friction`]: optional Coulomb friction where a packed bed rests on a
//!   boundary, with the contact pressure its columns carry (issue 9).
//! - [`relief`]: optional overpack relief, a grid-level projection that
//!   spreads θp above a ceiling just over close pack to the neighbouring
//!   cells and displaces the parcels with it (issue 9).
//! - [`lanes`]: the one arithmetic the update and friction are written in,
//!   for one parcel (`f64`) or eight in SIMD lanes ([`simd::F64x8`], with
//!   `ln` and `exp` in [`simd_math`]).
//! - [`walls`]: Eq. (27) traced through the box, reflecting off walls and
//!   leaving through openings ([`openings`]).
//! - [`injection`]: feeding parcels through an inlet patch.
//! - [`ledger`]: inside + outflow − inflow = constant.
//!
//! Old and new time levels: D is evaluated with the old-time slip; the
//! fluid velocity and pressure gradient are the new-time values gathered
//! after the fluid solve; ∇τ and θp are old-time (mapped from the parcels
//! at the start of the step); Ūp is whatever the caller gathers (old-time
//! mass-averaged parcel velocity).
//!
//! Layout: the `update` benchmark (fused drag + stress split + limiter +
//! move with walls, 10⁶ parcels, problem C's grid, one thread, on a shared
//! 2-core machine) measured structure of arrays at 85–102 ns per parcel and
//! array of structures at 89–104 ns in three runs; SoA was never slower, so
//! it is kept.
//!
//! ```
//! use glam::DVec3;
//! use mppic_particles::drag::{DragInputs, DragLaw, HinderedStokesLaw};
//! use mppic_particles::update::{update_velocity, Gathered, ParcelProperties, StepConstants};
//! // Problem A's particle settles at the Stokes terminal velocity g/D = 0.1 m/s.
//! let law = HinderedStokesLaw { fluid_viscosity: 0.02 };
//! let parcel = ParcelProperties { density: 1000.0, radius: 1e-3 };
//! let step = StepConstants { dt: 1e-3, gravity: DVec3::new(-9.0, 0.0, 0.0) };
//! let gathered = Gathered::default();
//! let mut u = DVec3::ZERO;
//! for _ in 0..2000 {
//!     let d = law.coefficient(&DragInputs {
//!         particle_density: 1000.0, radius: 1e-3, fluid_fraction: 1.0, slip_speed: u.length(),
//!     });
//!     u = update_velocity(u, parcel, d, &gathered, &step, None);
//! }
//! assert!((u.x + 0.1).abs() < 1e-12);
//! ```

pub mod drag;
pub mod error;
pub mod friction;
pub mod injection;
pub mod lanes;
pub mod ledger;
pub mod openings;
pub mod parcels;
pub mod placement;
pub mod relief;
pub mod simd;
#[cfg(target_arch = "x86_64")]
mod simd_avx2;
#[cfg(target_arch = "x86_64")]
mod simd_avx512;
pub mod simd_math;
#[cfg(target_arch = "x86_64")]
pub mod simd_sse2;
pub mod stress;
pub mod update;
pub mod walls;

pub use drag::{DragInputs, DragLaw, DragModel, DragReads, FluidProperties};
pub use error::ParticleError;
pub use injection::{InjectionSpec, InjectionVelocity, Injector};
pub use ledger::MassLedger;
pub use parcels::{CellSort, Parcels, RadiusDistribution, Species};
pub use placement::{place, BoxRegion, Placement, PlacementPattern, PlacementReport};
pub use relief::{OverpackRelief, ReliefField};
pub use stress::{CellStatistics, HarrisCrighton, Lun, StressModel};
pub use update::{
    Gathered, MeanFreePath, MeanVelocity, ParcelProperties, StepConstants, StressLimiter,
    StressStage,
};
pub use walls::{MoveOutcome, WallReflection};
