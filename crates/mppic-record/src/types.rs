//! The plain data the solver hands to the recorder.

use serde::{Deserialize, Serialize};

/// The uniform Cartesian grid of the cell fields.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GridInfo {
    /// Number of cells along x, y and z.
    pub cells: [usize; 3],
    /// Cell size along x, y and z, in metres.
    pub spacing: [f64; 3],
    /// Position of the low corner of the domain (the node of cell (0,0,0)), in metres.
    pub origin: [f64; 3],
}

impl GridInfo {
    /// Total number of cells, `cells[0] * cells[1] * cells[2]`.
    pub fn cell_count(&self) -> usize {
        self.cells.iter().product()
    }
}

/// What a recording is a recording of: written once, at the start.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunMetadata {
    /// Name of the case (usually the case file's stem).
    pub case_name: String,
    /// The case file itself, verbatim.
    pub case_text: String,
    /// Version of the program that made the recording.
    pub version: String,
    /// Number of worker threads of the run.
    pub threads: usize,
    /// The grid of the cell fields.
    pub grid: GridInfo,
    /// Wall-clock start of the run, ISO 8601 in UTC, if the caller knows it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub started_utc: Option<String>,
}

/// Diagnostics of one time step (topic `/diagnostics`, one message per step).
///
/// Non-finite values are recorded as the JSON strings `"NaN"`, `"Infinity"`
/// and `"-Infinity"`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StepDiagnostics {
    /// Step number (the first step is 1; 0 is the initial state).
    pub step: u64,
    /// Simulated time at the end of the step, in seconds.
    #[serde(with = "crate::json::f64")]
    pub time: f64,
    /// Time step used, in seconds.
    #[serde(with = "crate::json::f64")]
    pub dt: f64,
    /// Number of parcels in the domain after the step.
    pub parcels: u64,
    /// Particle mass inside the domain after the step, in kg.
    #[serde(with = "crate::json::f64")]
    pub mass_inside: f64,
    /// Particle mass that entered through inlets since the start, in kg.
    #[serde(with = "crate::json::f64")]
    pub mass_in: f64,
    /// Particle mass that left through openings since the start, in kg.
    #[serde(with = "crate::json::f64")]
    pub mass_out: f64,
    /// Largest particle volume fraction θp over the cells (dimensionless).
    #[serde(with = "crate::json::f64")]
    pub max_volume_fraction: f64,
    /// Largest fluid continuity residual over the cells (units of the solver's residual).
    #[serde(with = "crate::json::f64")]
    pub continuity_residual: f64,
    /// Largest mismatch over the cells between the step's change of θp and
    /// the particle flux its pressure equation assumed (θp per step;
    /// absent, read as 0, in recordings made before it existed).
    #[serde(default, with = "crate::json::f64")]
    pub volume_mismatch: f64,
    /// Largest fluid or particle speed, in m/s.
    #[serde(with = "crate::json::f64")]
    pub max_velocity: f64,
    /// Largest Courant number |u|·Δt/Δx (dimensionless).
    #[serde(with = "crate::json::f64")]
    pub courant: f64,
    /// Pressure solver iterations in this step.
    pub pressure_iterations: usize,
    /// Momentum solver iterations in this step, per velocity component.
    pub momentum_iterations: [usize; 3],
    /// Outer (coupling) iterations in this step.
    pub outer_iterations: usize,
    /// Whether the step's solvers converged.
    pub converged: bool,
    /// Wall-clock time spent on the step, in seconds.
    #[serde(with = "crate::json::f64")]
    pub wall_seconds: f64,
}

/// One named cell-centred field, x fastest then y then z.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct NamedField {
    /// Field name, e.g. `particle_volume_fraction`, `pressure`, `fluid_velocity_x`.
    pub name: String,
    /// One value per cell, index `i + nx * (j + ny * k)`.
    #[serde(with = "crate::json::vec")]
    pub values: Vec<f64>,
}

/// The parcels of a frame, as parallel arrays (one entry per parcel).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ParcelFrame {
    /// Parcel positions, in metres.
    #[serde(with = "crate::json::vec3")]
    pub position: Vec<[f64; 3]>,
    /// Parcel velocities, in m/s.
    #[serde(with = "crate::json::vec3")]
    pub velocity: Vec<[f64; 3]>,
    /// Particle radius, in metres.
    #[serde(with = "crate::json::vec")]
    pub radius: Vec<f64>,
    /// Number of physical particles the parcel stands for (n, not necessarily whole).
    #[serde(with = "crate::json::vec")]
    pub count: Vec<f64>,
    /// Species index of the parcel.
    pub species: Vec<u16>,
}

impl ParcelFrame {
    /// Number of parcels (the length of `position`).
    pub fn len(&self) -> usize {
        self.position.len()
    }

    /// Whether there are no parcels.
    pub fn is_empty(&self) -> bool {
        self.position.is_empty()
    }

    /// Checks that every array has one entry per position.
    pub fn check_lengths(&self) -> Result<(), crate::RecordError> {
        let n = self.position.len();
        let lens = [
            ("velocity", self.velocity.len()),
            ("radius", self.radius.len()),
            ("count", self.count.len()),
            ("species", self.species.len()),
        ];
        for (array, found) in lens {
            if found != n {
                return Err(crate::RecordError::ParcelLength {
                    array,
                    expected: n,
                    found,
                });
            }
        }
        Ok(())
    }
}

/// One output frame: the state at a step.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    /// Step number.
    pub step: u64,
    /// Simulated time, in seconds.
    pub time: f64,
    /// Cell-centred fields on the run's grid.
    pub cell_fields: Vec<NamedField>,
    /// The parcels.
    pub parcels: ParcelFrame,
}

impl Frame {
    /// The cell field with this name, if the frame has it.
    pub fn field(&self, name: &str) -> Option<&[f64]> {
        self.cell_fields
            .iter()
            .find(|f| f.name == name)
            .map(|f| f.values.as_slice())
    }
}

/// The message on `/frame/fields` (JSON).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FieldsMessage {
    /// Step number.
    pub step: u64,
    /// Simulated time, in seconds.
    #[serde(with = "crate::json::f64")]
    pub time: f64,
    /// Number of cells along x, y, z (the layout of every `values` array).
    pub cells: [usize; 3],
    /// The fields.
    pub fields: Vec<NamedField>,
}

/// The message on `/frame/parcels` (JSON).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ParcelsMessage {
    /// Step number.
    pub step: u64,
    /// Simulated time, in seconds.
    #[serde(with = "crate::json::f64")]
    pub time: f64,
    /// The parcels.
    pub parcels: ParcelFrame,
}

/// Borrowed twin of [`FieldsMessage`], for writing without copying.
#[derive(Serialize)]
pub(crate) struct FieldsMessageRef<'a> {
    pub step: u64,
    #[serde(with = "crate::json::f64")]
    pub time: f64,
    pub cells: [usize; 3],
    pub fields: &'a [NamedField],
}

/// Borrowed twin of [`ParcelsMessage`], for writing without copying.
#[derive(Serialize)]
pub(crate) struct ParcelsMessageRef<'a> {
    pub step: u64,
    #[serde(with = "crate::json::f64")]
    pub time: f64,
    pub parcels: &'a ParcelFrame,
}
