//! # mppic-fluid
//!
//! The incompressible continuum phase of the MP-PIC method of Snider (2001,
//! J. Comput. Phys. 170, 523–549, Secs. II.A and V): fluid momentum (Eq. 2)
//! on the staggered faces of `mppic-grid`, implicitly coupled to the parcels
//! through the face sums of Eqs. (47)–(50), and a pressure from the
//! continuity of the mixture volume, solved by SIMPLEC outer iterations.
//!
//! The derivation (momentum node equation, SIMPLEC correction, the 7-point
//! SPD pressure operator, boundaries) is in `docs/pressure-equation.md`.
//!
//! ```
//! use mppic_grid::{BoundaryLayout, Grid};
//! use mppic_fluid::*;
//! let grid = Grid::from_extent([4, 4, 8], [0.1, 0.1, 0.2], [0.0; 3]).unwrap();
//! let boundary = BoundaryLayout::walls(&grid);
//! let mut solver = FluidSolver::new(
//!     &grid, &boundary, FluidProperties { density: 1.0 }, FluidSettings::default(),
//! ).unwrap();
//! let mut state = FluidState::at_rest(&grid);
//! let coupling = Coupling::zeros(&grid);
//! let report = solver.step(&mut state, &coupling, [0.0, 0.0, -9.8], 1e-3).unwrap();
//! assert!(report.converged);
//! // Hydrostatic: dp/dz = ρ g.
//! assert!((state.pressure_gradient.z.at(1, 1, 4) + 9.8).abs() < 1e-6);
//! ```

// Index loops over several parallel node arrays read best with indices.
#![allow(clippy::needless_range_loop)]

mod coupling;
pub mod pressure;
mod solver;
mod team;

use mppic_grid::{CellField, FaceFields, Grid};

pub(crate) use coupling::CouplingView;
pub use coupling::{Coupling, FaceCoupling, PackedCoupling};

pub use pressure::{Multigrid, PressureSystem, SolveOutcome, Stencil};
pub use solver::FluidSolver;

/// Properties of the continuous phase.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FluidProperties {
    /// Fluid density ρf (kg/m³).
    pub density: f64,
}

/// Convergence controls of one equation set.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolverControl {
    /// Stop when ‖r‖₂ ≤ relative_tolerance · ‖b‖₂ (dimensionless) …
    pub relative_tolerance: f64,
    /// … or when ‖r‖₂ ≤ absolute_tolerance (units of the right-hand side:
    /// N for momentum, m³/s for the pressure equation).
    pub absolute_tolerance: f64,
    /// Iteration cap.
    pub max_iterations: usize,
}

/// How the pressure(-correction) equation is solved.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PressureSolver {
    /// Conjugate gradients preconditioned by one geometric multigrid
    /// V-cycle (default; the fastest measured).
    MultigridCg,
    /// Conjugate gradients with a Jacobi (diagonal) preconditioner.
    JacobiCg,
    /// faer's sparse Cholesky LLᵀ, symbolic factorisation reused, numeric
    /// refactorisation every step (allocates in the step).
    SparseCholesky,
}

/// How an outer iteration corrects the velocity after its momentum solve.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum VelocityCorrection {
    /// One pressure correction per outer iteration, SIMPLEC's
    /// u' = −d ∇p' with d = c/(a_P − Σ a_nb) (`docs/pressure-equation.md`).
    /// The default, and the only correction before 2026-12.
    #[default]
    Simplec,
    /// SIMPLEC's correction, then PISO's second corrector (Issa 1986): the
    /// velocity takes the neighbour part SIMPLEC leaves out,
    /// u'' = Σ a_nb (u'_nb − u'_P)/(a_P − Σ a_nb), and a second pressure
    /// correction restores continuity. The solution an outer loop converges
    /// to is the same; where convection couples neighbours strongly (a
    /// bubbling bed: SIMPLEC's outer residual falls only by 0.63 per
    /// iteration) it gets there in far fewer outer iterations, at the price
    /// of a second pressure solve in each.
    NeighbourCorrector,
}

/// Discretisation and solver settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FluidSettings {
    /// Convection blend λ of Eq. (45): 0 = pure upwind, 1 = central, applied
    /// as a deferred correction on an upwind implicit operator.
    pub convection_blend: f64,
    /// Controls of the three momentum solves (Jacobi-preconditioned
    /// BiCGSTAB; the relative tolerance is on max |r| over the momentum
    /// scale, as the outer residual).
    pub momentum: SolverControl,
    /// Controls of the pressure-correction solve.
    pub pressure: SolverControl,
    /// Largest number of SIMPLEC outer iterations per step.
    pub outer_iterations: usize,
    /// Outer convergence: max |momentum residual| / max |momentum terms|
    /// after a pressure correction (dimensionless).
    pub outer_tolerance: f64,
    /// Which pressure solver.
    pub pressure_solver: PressureSolver,
    /// Smallest fluid volume fraction used by the fluid (θf is clamped up to
    /// it where the particle volume over-fills a control volume).
    pub min_fluid_fraction: f64,
    /// How each outer iteration corrects the velocity.
    pub velocity_correction: VelocityCorrection,
}

impl Default for FluidSettings {
    fn default() -> Self {
        Self {
            convection_blend: 0.0,
            momentum: SolverControl {
                relative_tolerance: 1e-10,
                absolute_tolerance: 1e-300,
                max_iterations: 200,
            },
            pressure: SolverControl {
                relative_tolerance: 1e-8,
                absolute_tolerance: 1e-300,
                max_iterations: 500,
            },
            outer_iterations: 20,
            outer_tolerance: 1e-8,
            pressure_solver: PressureSolver::MultigridCg,
            min_fluid_fraction: 1e-3,
            velocity_correction: VelocityCorrection::Simplec,
        }
    }
}

/// The fluid state: old values on entry to [`FluidSolver::step`], new on
/// exit.
#[derive(Debug, Clone, PartialEq)]
pub struct FluidState {
    /// Fluid velocity u_f on the faces (m/s); on a partially open boundary
    /// face the velocity of its open part.
    pub velocity: FaceFields,
    /// Pressure at cell centres (Pa), hydrostatic part included.
    pub pressure: CellField,
    /// Pressure gradient along each face's axis (Pa/m): interior faces
    /// (p_R − p_L)/h; pressure-boundary faces from the boundary pressure
    /// over h/2; wall and velocity-inlet faces copy the first interior face
    /// along the axis (0 when the axis has one cell).
    pub pressure_gradient: FaceFields,
}

impl FluidState {
    /// Fluid at rest at zero pressure.
    pub fn at_rest(grid: &Grid) -> Self {
        Self {
            velocity: FaceFields::zeros(grid),
            pressure: CellField::zeros(grid),
            pressure_gradient: FaceFields::zeros(grid),
        }
    }
}

/// What one fluid step did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepReport {
    /// SIMPLEC outer iterations used.
    pub outer_iterations: usize,
    /// BiCGSTAB iterations of the x, y, z momentum solves, summed over the
    /// outer iterations.
    pub momentum_iterations: [usize; 3],
    /// Pressure-solver iterations, summed over the outer iterations.
    pub pressure_iterations: usize,
    /// Final outer (momentum) residual, as in
    /// [`FluidSettings::outer_tolerance`].
    pub momentum_residual: f64,
    /// max over cells of |Σ mixture volume flow out| Δt / Ω_cell (the
    /// volume-fraction error one step of it would make).
    pub continuity_residual: f64,
    /// Residual of the last pressure solve relative to the right-hand side
    /// of the step's first correction (every correction is held to
    /// `pressure.relative_tolerance` on that scale).
    pub pressure_residual: f64,
    /// Number of face nodes whose θf was clamped to
    /// [`FluidSettings::min_fluid_fraction`].
    pub clamped_faces: usize,
    /// Whether every solve met its tolerance and the outer iteration
    /// converged.
    pub converged: bool,
}

/// Why the fluid solver could not be built or could not step.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FluidError {
    /// A field does not match the grid.
    #[error("{what}: expected node counts {expected:?}, got {got:?}")]
    Shape {
        /// Which input.
        what: &'static str,
        /// Node counts expected.
        expected: [usize; 3],
        /// Node counts given.
        got: [usize; 3],
    },
    /// An input held a NaN or infinity.
    #[error("{what}.{field} is not finite at node {at:?}")]
    NonFinite {
        /// Which input.
        what: &'static str,
        /// Which field.
        field: &'static str,
        /// First bad node.
        at: [usize; 3],
    },
    /// A scalar parameter is out of range.
    #[error("{what} must be {requirement} (got {value})")]
    BadParameter {
        /// Which parameter.
        what: &'static str,
        /// The rule.
        requirement: &'static str,
        /// The value given.
        value: f64,
    },
    /// The boundary layout was laid on another grid.
    #[error("the boundary layout does not match the grid: {0}")]
    BoundaryMismatch(String),
    /// The pressure solver could not be set up.
    #[error(transparent)]
    PressureSetup(#[from] pressure::PressureSetupError),
    /// The solution became non-finite (reported, the state is left at the
    /// last finite iterate where possible).
    #[error("the fluid solution became non-finite in outer iteration {outer}")]
    Diverged {
        /// Outer iteration at which it happened.
        outer: usize,
    },
}
