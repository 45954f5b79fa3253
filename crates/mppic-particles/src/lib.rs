//! # mppic-particles
//!
//! Everything that happens to a parcel in the MP-PIC method of Snider (2001,
//! J. Comput. Phys. 170, 523–549), Secs. II.B and IV.A–C.
pub mod drag;
pub mod error;
pub mod injection;
pub mod ledger;
pub mod openings;
pub mod parcels;
pub mod placement;
pub mod stress;
pub mod update;
pub mod walls;

pub use drag::{DragInputs, DragLaw, DragModel, FluidProperties};
pub use error::ParticleError;
pub use injection::{InjectionSpec, InjectionVelocity, Injector};
pub use ledger::MassLedger;
pub use parcels::{CellSort, Parcels, RadiusDistribution, Species};
pub use placement::{place, BoxRegion, Placement, PlacementPattern, PlacementReport};
pub use stress::{CellStatistics, HarrisCrighton, Lun, StressModel};
pub use update::{
    Gathered, MeanFreePath, MeanVelocity, ParcelProperties, StepConstants, StressLimiter,
    StressStage,
};
pub use walls::{MoveOutcome, WallReflection};
