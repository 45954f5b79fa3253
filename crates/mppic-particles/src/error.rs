//! Errors of the particle stage.

use thiserror::Error;

/// Why a particle-stage input was rejected.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ParticleError {
    /// A parameter is out of its valid range.
    #[error("{field} = {value} is invalid: expected {expected}")]
    BadValue {
        /// The parameter's name, as in the case file.
        field: &'static str,
        /// The value given.
        value: f64,
        /// The valid range, in words.
        expected: &'static str,
    },
    /// A species index that is not in the species table.
    #[error("species {index} does not exist (the table has {count} species)")]
    UnknownSpecies {
        /// The index given.
        index: usize,
        /// The number of species.
        count: usize,
    },
    /// A placement region with no volume or outside the grid.
    #[error("placement region {min:?}–{max:?}: {reason}")]
    BadRegion {
        /// Lower corner (m).
        min: [f64; 3],
        /// Upper corner (m).
        max: [f64; 3],
        /// What is wrong.
        reason: &'static str,
    },
    /// A lattice placement whose region does not start and end on cell faces.
    #[error(
        "lattice placement needs a region aligned with the cell faces along {axis} \
         (got {min}–{max} m on cells of {h} m)"
    )]
    LatticeNotAligned {
        /// The axis name.
        axis: &'static str,
        /// Region start (m).
        min: f64,
        /// Region end (m).
        max: f64,
        /// Cell size (m).
        h: f64,
    },
    /// The Lun et al. stress model needs per-cell granular statistics.
    #[error("the Lun stress model needs the per-cell granular statistics (none were given)")]
    MissingStatistics,
    /// A patch that cannot feed parcels.
    #[error("patch {patch} cannot feed parcels: {reason}")]
    BadInjectionPatch {
        /// The patch index.
        patch: usize,
        /// What is wrong.
        reason: &'static str,
    },
    /// Parcel mass is not conserved.
    #[error(
        "parcel mass is not conserved: inside {inside} kg + outflow {outflow} kg − inflow \
         {inflow} kg differs from its initial value {initial} kg by {imbalance} kg"
    )]
    MassImbalance {
        /// Mass inside now (kg).
        inside: f64,
        /// Cumulative outflow (kg).
        outflow: f64,
        /// Cumulative inflow (kg).
        inflow: f64,
        /// Mass inside at the start (kg).
        initial: f64,
        /// The discrepancy (kg).
        imbalance: f64,
    },
}

/// Check that `value` is finite and `> 0`.
pub(crate) fn positive(field: &'static str, value: f64) -> Result<f64, ParticleError> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(ParticleError::BadValue {
            field,
            value,
            expected: "a positive finite number",
        })
    }
}

/// Check that `value` is finite and `≥ 0`.
pub(crate) fn non_negative(field: &'static str, value: f64) -> Result<f64, ParticleError> {
    if value.is_finite() && value >= 0.0 {
        Ok(value)
    } else {
        Err(ParticleError::BadValue {
            field,
            value,
            expected: "a finite number ≥ 0",
        })
    }
}

/// Check that `value` lies in `[lo, hi]`.
pub(crate) fn in_range(
    field: &'static str,
    value: f64,
    lo: f64,
    hi: f64,
    expected: &'static str,
) -> Result<f64, ParticleError> {
    if value.is_finite() && value >= lo && value <= hi {
        Ok(value)
    } else {
        Err(ParticleError::BadValue {
            field,
            value,
            expected,
        })
    }
}
