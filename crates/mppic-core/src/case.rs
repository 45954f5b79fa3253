//! The case file: one RON document that describes a scene.
//!
//! [`CaseFile`] is what the file says (serde, unknown fields rejected);
//! [`CaseFile::validate`] checks every value against its physical range
//! before a run starts and names the file, line, field and allowed range of
//! the first value that is wrong. `docs/case-files.md` documents every field;
//! a test keeps it in step with [`FIELD_PATHS`].

use std::fmt;
use std::path::{Path, PathBuf};

use mppic_grid::{BoundaryKind, PatchRegion, Side};
use mppic_particles::friction::Friction;
use mppic_particles::placement::PlacementPattern;
use mppic_particles::relief::OverpackRelief;
use mppic_particles::update::StressLimiter;
use mppic_particles::walls::WallReflection;
use mppic_particles::{DragModel, Species, StressModel};
use serde::{Deserialize, Serialize};

/// A whole scene, as written in a case file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
#[serde(rename = "Case")]
pub struct CaseFile {
    /// A short name; output files are named after it.
    pub name: String,
    /// Free text: what the case is and where its numbers come from.
    #[serde(default)]
    pub description: String,
    /// The box and its cells.
    pub domain: DomainConfig,
    /// Gravitational acceleration (m/s²).
    pub gravity: [f64; 3],
    /// The continuous phase.
    pub fluid: FluidConfig,
    /// Particle species (density and radius distribution).
    pub species: Vec<Species>,
    /// Regions filled with parcels at t = 0.
    #[serde(default)]
    pub initial: Vec<RegionConfig>,
    /// The interphase drag model (Sec. IV.B).
    pub drag: DragModel,
    /// The particle normal stress model and its limiter (Sec. IV.C); leave
    /// it out when particles stay far below close pack.
    #[serde(default)]
    pub stress: Option<StressConfig>,
    /// Boundary patches; every side is a wall where no patch opens it.
    #[serde(default)]
    pub boundaries: Vec<PatchConfig>,
    /// Particle feeds through inlet patches.
    #[serde(default)]
    pub injection: Vec<InjectionConfig>,
    /// How parcels bounce off walls.
    #[serde(default)]
    pub walls: WallReflection,
    /// Time step and end time.
    pub time: TimeConfig,
    /// Fluid solver controls.
    #[serde(default)]
    pub solver: SolverConfig,
    /// What is recorded and how often.
    #[serde(default)]
    pub output: OutputConfig,
}

/// The box: cell counts, size and origin.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
#[serde(rename = "Domain")]
pub struct DomainConfig {
    /// Cells along x, y, z.
    pub cells: [usize; 3],
    /// Size of the box along x, y, z (m).
    pub size: [f64; 3],
    /// Lower corner (m).
    #[serde(default)]
    pub origin: [f64; 3],
}

/// Fluid properties.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
#[serde(rename = "Fluid")]
pub struct FluidConfig {
    /// Density ρf (kg/m³).
    pub density: f64,
    /// Dynamic viscosity μf (kg/(m s)); enters only the drag (Eq. 31).
    pub viscosity: f64,
}

/// A region filled with parcels of one species at t = 0.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
#[serde(rename = "Region")]
pub struct RegionConfig {
    /// Name of the species (from `species`).
    pub species: String,
    /// The box filled, `[min, max]` (m); must lie inside the domain.
    pub min: [f64; 3],
    /// Upper corner of the filled box (m).
    pub max: [f64; 3],
    /// Target particle volume fraction θp in the region.
    pub volume_fraction: f64,
    /// Number of parcels; the particles per parcel follow.
    pub parcels: usize,
    /// How parcels are placed.
    #[serde(default = "default_placement")]
    pub placement: PlacementPattern,
    /// Initial parcel velocity (m/s).
    #[serde(default)]
    pub velocity: [f64; 3],
}

fn default_placement() -> PlacementPattern {
    PlacementPattern::UniformRandom { seed: 1 }
}

/// The particle stress model and its limiter.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
#[serde(rename = "Stress")]
pub struct StressConfig {
    /// The continuum stress τ(θp) (Eq. 33 or Eqs. 34–36).
    pub model: StressModel,
    /// The split velocity update's limiter (Eqs. 40–43).
    pub limiter: StressLimiter,
    /// Take τ from a predicted θp: the parcels moved with every force but
    /// the stress (Eq. 38) and mapped to the grid (the intermediate volume
    /// fraction Snider describes after Eq. 39), so a stream is stopped in the
    /// step it would overpack a cell rather than the step after.
    #[serde(default = "default_true")]
    pub predictor: bool,
    /// Coulomb friction where a packed bed rests on a boundary
    /// (`mppic_particles::friction`); needs the predictor. `None` (the
    /// default) is the paper as written.
    #[serde(default)]
    pub friction: Option<Friction>,
    /// Overpack relief: a grid-level projection that spreads θp above a
    /// ceiling just over close pack to the neighbouring cells and displaces
    /// the parcels with it (`mppic_particles::relief`). `None` (the
    /// default) is the paper as written.
    #[serde(default)]
    pub relief: Option<OverpackRelief>,
}

fn default_true() -> bool {
    true
}

/// A boundary patch.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
#[serde(rename = "Patch")]
pub struct PatchConfig {
    /// A name, referred to by `injection`.
    pub name: String,
    /// The side it lies on.
    pub side: Side,
    /// The part of the side (default: the whole side).
    #[serde(default = "whole")]
    pub region: PatchRegion,
    /// What fluid and parcels meet there.
    pub kind: BoundaryKind,
}

fn whole() -> PatchRegion {
    PatchRegion::Whole
}

/// A particle feed through an inlet patch.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
#[serde(rename = "Injection")]
pub struct InjectionConfig {
    /// The patch (a `PressureInlet`) parcels enter through.
    pub patch: String,
    /// The species fed.
    pub species: String,
    /// Particle volume fraction θp of the feed.
    pub volume_fraction: f64,
    /// Speed of the fed parcels into the box.
    #[serde(default)]
    pub velocity: FeedVelocity,
    /// Particles per fed parcel.
    pub particles_per_parcel: f64,
    /// Seed of the feed's generator.
    #[serde(default)]
    pub seed: u64,
}

/// Speed of fed parcels.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub enum FeedVelocity {
    /// The fluid velocity on the inlet face (the fed momentum comes free;
    /// see `mppic_particles::injection::InjectionVelocity::LocalGas`).
    #[default]
    LocalGas,
    /// At the rate the local gas gives (θp × its speed into the box), fed
    /// at rest: the gas accelerates the particles and pays their momentum.
    EntrainedByGas,
    /// A fixed speed into the box (m/s).
    Fixed(f64),
}

/// Time stepping.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
#[serde(rename = "Time")]
pub struct TimeConfig {
    /// Time step Δt (s).
    pub step: f64,
    /// End time (s).
    pub end: f64,
    /// Start time (s).
    #[serde(default)]
    pub start: f64,
}

/// Convergence controls of one equation set.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
#[serde(rename = "Tolerance")]
pub struct ToleranceConfig {
    /// Stop when the residual falls below this fraction of its scale: for
    /// the momentum solves max |r| over the momentum scale (the outer
    /// residual's measure), for the pressure solves ‖r‖ over the right-hand
    /// side of the step's first pressure correction.
    pub relative: f64,
    /// Or below this absolute value.
    pub absolute: f64,
    /// At most this many iterations.
    pub max_iterations: usize,
}

/// Fluid solver controls.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
#[serde(rename = "Solver")]
pub struct SolverConfig {
    /// Central share of the convection blend (Eq. 45): 0 upwind, 1 central.
    #[serde(default)]
    pub convection_blend: f64,
    /// Momentum equation controls.
    #[serde(default = "momentum_defaults")]
    pub momentum: ToleranceConfig,
    /// Pressure equation controls.
    #[serde(default = "pressure_defaults")]
    pub pressure: ToleranceConfig,
    /// Largest number of outer (SIMPLE) iterations per step.
    #[serde(default = "default_outer")]
    pub outer_iterations: usize,
    /// Outer iterations stop when the momentum residual after a pressure
    /// correction, max |r| over the largest momentum term of any face
    /// (dimensionless), falls below this and the pressure solves converged.
    #[serde(default = "default_outer_tolerance")]
    pub outer_tolerance: f64,
    /// How each outer iteration corrects the velocity (default `Simplec`).
    #[serde(default)]
    pub velocity_correction: VelocityCorrectionConfig,
}

/// How each outer iteration corrects the velocity after its momentum solve
/// (`mppic_fluid::VelocityCorrection`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum VelocityCorrectionConfig {
    /// One SIMPLEC pressure correction per outer iteration.
    #[default]
    Simplec,
    /// SIMPLEC, then PISO's second corrector (the neighbour velocity
    /// corrections SIMPLEC leaves out) and a second pressure correction:
    /// far fewer outer iterations where convection is strong (a bubbling
    /// bed), a second pressure solve in each.
    NeighbourCorrector,
}

impl From<VelocityCorrectionConfig> for mppic_fluid::VelocityCorrection {
    fn from(c: VelocityCorrectionConfig) -> Self {
        match c {
            VelocityCorrectionConfig::Simplec => Self::Simplec,
            VelocityCorrectionConfig::NeighbourCorrector => Self::NeighbourCorrector,
        }
    }
}

// The defaults until session 10 were 1e-10 (momentum) and 1e-8 (outer). With
// 1e-8 and 1e-6, problem B's metrics are the same to four digits, C's, D's
// and the bed's move in the fourth (the bed's within its seed spread), and
// B, C, D and the bed run 3-20 % faster with fewer steps at the outer cap
// (docs/verification.md, "Session 10"). Session 21 took the momentum
// solves from 1e-8 to 1e-7, 10x tighter than the outer residual, which they
// must reach: every verify row of A and B the same, C's checks and D's
// under-jet θp moving in the fourth digit, the bubbling bed's as a chaotic
// flow's do (all pass), and a quarter fewer momentum iterations in B and
// the bed (docs/verification.md, "Session 21").
fn momentum_defaults() -> ToleranceConfig {
    ToleranceConfig {
        relative: 1e-7,
        absolute: 1e-14,
        max_iterations: 200,
    }
}
fn pressure_defaults() -> ToleranceConfig {
    ToleranceConfig {
        relative: 1e-8,
        absolute: 1e-14,
        max_iterations: 500,
    }
}
fn default_outer() -> usize {
    10
}
fn default_outer_tolerance() -> f64 {
    1e-6
}

impl Default for SolverConfig {
    fn default() -> Self {
        Self {
            convection_blend: 0.0,
            momentum: momentum_defaults(),
            pressure: pressure_defaults(),
            outer_iterations: default_outer(),
            outer_tolerance: default_outer_tolerance(),
            velocity_correction: VelocityCorrectionConfig::Simplec,
        }
    }
}

/// Recorded output.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
#[serde(rename = "Output")]
pub struct OutputConfig {
    /// Simulated time between frames (s).
    #[serde(default = "default_interval")]
    pub interval: f64,
    /// Whether frames include the parcels.
    #[serde(default = "default_true")]
    pub parcels: bool,
    /// Write a checkpoint every this many steps (none when absent).
    #[serde(default)]
    pub checkpoint_every: Option<usize>,
}

fn default_interval() -> f64 {
    0.05
}

impl Default for OutputConfig {
    fn default() -> Self {
        Self {
            interval: default_interval(),
            parcels: true,
            checkpoint_every: None,
        }
    }
}

/// Every field path the parser knows, for the documentation check.
pub const FIELD_PATHS: &[&str] = &[
    "name",
    "description",
    "domain",
    "domain.cells",
    "domain.size",
    "domain.origin",
    "gravity",
    "fluid",
    "fluid.density",
    "fluid.viscosity",
    "species",
    "species.name",
    "species.density",
    "species.radius",
    "initial",
    "initial.species",
    "initial.min",
    "initial.max",
    "initial.volume_fraction",
    "initial.parcels",
    "initial.placement",
    "initial.velocity",
    "drag",
    "stress",
    "stress.model",
    "stress.limiter",
    "stress.limiter.mean_velocity",
    "stress.limiter.restitution",
    "stress.limiter.mean_free_path",
    "stress.limiter.reaction",
    "stress.predictor",
    "stress.friction",
    "stress.friction.coefficient",
    "stress.friction.onset",
    "stress.friction.min_load_share",
    "stress.relief",
    "stress.relief.ceiling",
    "stress.relief.tolerance",
    "stress.relief.passes",
    "boundaries",
    "boundaries.name",
    "boundaries.side",
    "boundaries.region",
    "boundaries.kind",
    "injection",
    "injection.patch",
    "injection.species",
    "injection.volume_fraction",
    "injection.velocity",
    "injection.particles_per_parcel",
    "injection.seed",
    "walls",
    "walls.normal_restitution",
    "walls.tangential_retention",
    "time",
    "time.step",
    "time.end",
    "time.start",
    "solver",
    "solver.convection_blend",
    "solver.momentum",
    "solver.pressure",
    "solver.outer_iterations",
    "solver.outer_tolerance",
    "solver.velocity_correction",
    "output",
    "output.interval",
    "output.parcels",
    "output.checkpoint_every",
];

/// A problem in a case file, located as precisely as the parser allows.
#[derive(Debug, Clone, PartialEq)]
pub struct CaseError {
    /// The file (or `<string>` for text not read from a file).
    pub file: PathBuf,
    /// 1-based line, when known.
    pub line: Option<usize>,
    /// 1-based column, when known.
    pub column: Option<usize>,
    /// The field path (`species[0].density`), when the problem is a value.
    pub field: Option<String>,
    /// What is wrong, with the allowed range or choices.
    pub message: String,
}

impl fmt::Display for CaseError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file.display())?;
        if let Some(line) = self.line {
            write!(f, ":{line}")?;
            if let Some(column) = self.column {
                write!(f, ":{column}")?;
            }
        }
        write!(f, ": ")?;
        if let Some(field) = &self.field {
            write!(f, "field `{field}`: ")?;
        }
        write!(f, "{}", self.message)
    }
}

impl std::error::Error for CaseError {}

impl CaseFile {
    /// Read and parse a case file (syntax, types, unknown fields).
    pub fn read(path: &Path) -> Result<(Self, String), CaseError> {
        let text = std::fs::read_to_string(path).map_err(|e| CaseError {
            file: path.to_path_buf(),
            line: None,
            column: None,
            field: None,
            message: format!("cannot read the case file: {e}"),
        })?;
        let case = Self::parse(&text, path)?;
        Ok((case, text))
    }

    /// Parse case text; `file` names it in errors.
    pub fn parse(text: &str, file: &Path) -> Result<Self, CaseError> {
        ron::Options::default()
            .from_str::<CaseFile>(text)
            .map_err(|e| CaseError {
                file: file.to_path_buf(),
                line: Some(e.span.start.line),
                column: Some(e.span.start.col),
                field: None,
                message: e.code.to_string(),
            })
    }
}
