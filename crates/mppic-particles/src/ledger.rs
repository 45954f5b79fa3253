//! Parcel mass bookkeeping: inside + outflow − inflow is constant.

use crate::error::ParticleError;
use crate::parcels::{Parcels, Species};

/// Cumulative particle mass (kg) inside the box, fed in and gone out.
///
/// The walls, openings and injectors add to `outflow` and `inflow` as they
/// remove and create parcels; [`MassLedger::recount`] sums the mass inside.
/// Parcel mass changes only through those two, so
/// inside + outflow − inflow stays at its initial value to round-off
/// ([`MassLedger::check`]).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MassLedger {
    /// Particle mass inside the box at the last recount (kg).
    pub inside: f64,
    /// Particle mass fed in since the start (kg).
    pub inflow: f64,
    /// Particle mass gone out since the start (kg).
    pub outflow: f64,
    /// Particle mass inside at the start (kg).
    pub initial: f64,
}

impl MassLedger {
    /// A ledger starting from the parcels present now.
    pub fn new(parcels: &Parcels, species: &[Species]) -> Self {
        let inside = parcels.total_mass(species);
        Self {
            inside,
            inflow: 0.0,
            outflow: 0.0,
            initial: inside,
        }
    }

    /// Sum the mass inside from the parcels (kg).
    pub fn recount(&mut self, parcels: &Parcels, species: &[Species]) {
        self.inside = parcels.total_mass(species);
    }

    /// inside + outflow − inflow − initial (kg): zero up to round-off.
    pub fn imbalance(&self) -> f64 {
        (self.inside - self.initial) + (self.outflow - self.inflow)
    }

    /// Fail when |imbalance| exceeds `relative_tolerance` times the largest
    /// of the four totals (e.g. 1e-12 for round-off).
    pub fn check(&self, relative_tolerance: f64) -> Result<(), ParticleError> {
        let scale = self
            .inside
            .abs()
            .max(self.initial.abs())
            .max(self.inflow.abs())
            .max(self.outflow.abs());
        let imbalance = self.imbalance();
        if imbalance.abs() <= relative_tolerance * scale {
            Ok(())
        } else {
            Err(ParticleError::MassImbalance {
                inside: self.inside,
                outflow: self.outflow,
                inflow: self.inflow,
                initial: self.initial,
                imbalance,
            })
        }
    }
}
