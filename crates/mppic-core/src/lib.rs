//! # mppic-core
//!
//! The coupling loop of the MP-PIC method (Snider 2001, Secs. IV–V): one
//! time step that maps parcels to the grid, solves the implicitly coupled
//! fluid, updates and moves the parcels, and maps them back; the case
//! description ([`case`]) and its validation; the per-step diagnostics.

pub mod case;
pub mod reaction;
pub mod validate;

pub use case::{CaseError, CaseFile};
pub mod simulation;

pub use simulation::{
    ParticleForces, Simulation, SimulationError, Snapshot, StageTimes, StepDiagnostics,
};
