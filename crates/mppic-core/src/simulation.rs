//! The coupled MP-PIC time step (Snider 2001, Secs. IV–V).
//!
//! One [`Simulation::step`], in order (old time n, new time n + 1; the
//! parcels are sorted by cell and θpⁿ is mapped on entry):
//!
//! 1. **Drag** (Eqs. 29–31): each parcel's D from its old slip |u_fⁿ − u_pⁿ|
//!    and θfⁿ interpolated to it (Eq. 20).
//! 2. **Map to the face nodes** (Eqs. 47–48 with the product rule, Eq. 19):
//!    the implicit drag, pressure share and explicit source of every
//!    momentum node, the particle volume there, and the particle volume flux
//!    through every face (the top hat), all with old-time parcel velocities.
//! 3. **Fluid** (`mppic-fluid`): momentum and pressure solved implicitly
//!    with the particles coupled, giving u_f^{n+1}, p^{n+1}, ∇p^{n+1}.
//! 4. **Particle stress** (Eq. 33), when the case has a model: τ from θp —
//!    from a predicted θp* (parcels moved with Eq. 38 alone and mapped) when
//!    the predictor is on, else from θpⁿ — and ∇τ on the faces.
//! 5. **Parcels** (Eqs. 37–43, 27): gather u_f^{n+1}, ∇p^{n+1}, ∇τ, θp and
//!    Ūp at each parcel (Eqs. 20, 22), the split update with the limiter,
//!    the move, walls and openings.
//! 6. **Inlets, sort, map** (Eq. 17): feed new parcels, sort by cell, map
//!    θp^{n+1}.
//!
//! The stress acts on the fluid only through the drag of the parcels it
//! moved (next step): the unlimited ∇τ near close pack is astronomically
//! large (ε ≈ 1e−7 in Eq. 33), and the limiter, not ∇τ, decides how far a
//! packed parcel moves; putting the unlimited gradient into the fluid source
//! (the last term of Eq. 48 taken literally) would push the fluid with a
//! force no parcel feels. See `docs/time-step.md`.

use std::time::Instant;

use glam::DVec3;
use mppic_fluid::{
    FluidSettings, FluidSolver, FluidState, PackedCoupling, PressureSolver, SolverControl,
};
use mppic_grid::{Axis, BoundaryLayout, CellField, FaceFields, Grid};
use mppic_interp::coloured::Target;
use mppic_interp::{
    gather, gather_many, scatter, ColouredScatter, FluxWeights, Interpolator, OperatorSet,
    StencilBlock, STENCIL_LANES,
};
use mppic_particles::drag::{ConstantLaw, DragReads, HinderedStokesLaw, Snider2001Law, DRAG_LANES};
use mppic_particles::friction::ContactLoad;
use mppic_particles::injection::{InjectionSpec, InjectionVelocity, Injector, InjectorState};
use mppic_particles::ledger::MassLedger;
use mppic_particles::parcels::particle_volume;
use mppic_particles::placement::{place, BoxRegion, Placement as PlacementSpec, PlacementReport};
use mppic_particles::relief::{OverpackRelief, ReliefField};
use mppic_particles::stress::{fill_stress, stress_gradient, CellStatistics};
use mppic_particles::update::{
    drag_velocity, split_block, update_block, BlockLanes, ContactReaction, Gathered, MeanVelocity,
    ParcelProperties, StepConstants, StressStage,
};
use mppic_particles::walls::{move_block, MoveOutcome, WallReflection};
use mppic_particles::widest_instructions;
use mppic_particles::{CellSort, DragInputs, DragLaw, DragModel, Parcels, Species, StressModel};
use rayon::prelude::*;

// The blocks of the drag law and of the update are blocks of stencils.
const _: () = assert!(DRAG_LANES == STENCIL_LANES);

use crate::case::{CaseFile, FeedVelocity};
use crate::reaction::{Reaction, ReactionBook, PAST_THE_BOX};

/// Parcels per rayon task in the per-parcel passes.
const CHUNK: usize = 2048;

/// The predictor's scatter of θp* (Eq. 17 at the predicted positions) runs
/// over this many fixed parts of the parcel list, in parallel, each into its
/// own cell field; the fields are then summed in part order. A predicted
/// position can leave its z-layer, so the coloured layer scatter (whose
/// windows reach one layer either side) cannot take it; fixed parts give the
/// same bits for any thread count at the cost of 8 cell fields.
const PREDICTOR_PARTS: usize = 8;

/// Why a simulation could not be set up or could not go on.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimulationError {
    /// The case cannot be turned into a simulation.
    #[error("case setup: {0}")]
    Setup(String),
    /// A field became NaN or infinite.
    #[error("step {step} (t = {time:.6} s): {field} is not finite at {location}")]
    NonFinite {
        /// Step number.
        step: u64,
        /// Simulated time (s).
        time: f64,
        /// The field.
        field: &'static str,
        /// Where (cell or parcel).
        location: String,
    },
    /// A cell holds more particle volume than the cell (θp ≥ 1, so θf ≤ 0):
    /// no room is left for the fluid, and the particle stress did not hold
    /// close pack at this time step.
    #[error(
        "step {step} (t = {time:.6} s): cell {cell:?} is overfilled with particles \
         (θp = {volume_fraction:.4}, so θf ≤ 0{close_pack}); {hint}"
    )]
    Overfilled {
        /// Step number.
        step: u64,
        /// Simulated time (s).
        time: f64,
        /// The cell (i, j, k).
        cell: [usize; 3],
        /// Its θp.
        volume_fraction: f64,
        /// ", close pack 0.6" when the case has a stress model, else "".
        close_pack: String,
        /// What to change.
        hint: &'static str,
    },
    /// The fluid solver failed.
    #[error("step {step}: fluid solver: {message}")]
    Fluid {
        /// Step number.
        step: u64,
        /// The solver's message.
        message: String,
    },
}

/// What one step did (recorded every step).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StepDiagnostics {
    /// Step number after the step (1 for the first).
    pub step: u64,
    /// Simulated time after the step (s).
    pub time: f64,
    /// The step (s).
    pub dt: f64,
    /// Parcels in the box.
    pub parcels: usize,
    /// Particle mass in the box (kg).
    pub mass_inside: f64,
    /// Particle mass fed in so far (kg).
    pub mass_in: f64,
    /// Particle mass gone out so far (kg).
    pub mass_out: f64,
    /// inside + out − in − initial (kg): zero to round-off.
    pub mass_imbalance: f64,
    /// Largest cell θp.
    pub max_volume_fraction: f64,
    /// The fluid solver's continuity residual (see `mppic_fluid::StepReport`).
    pub continuity_residual: f64,
    /// Largest fluid face speed (m/s).
    pub max_fluid_velocity: f64,
    /// Largest parcel speed (m/s).
    pub max_parcel_velocity: f64,
    /// max |u| Δt / h over fluid faces and parcels.
    pub courant: f64,
    /// Pressure iterations.
    pub pressure_iterations: usize,
    /// Momentum iterations (x, y, z).
    pub momentum_iterations: [usize; 3],
    /// Outer iterations.
    pub outer_iterations: usize,
    /// Whether the fluid solve converged.
    pub converged: bool,
    /// [`Simulation::volume_mismatch`] after this step (θp per step).
    pub volume_mismatch: f64,
    /// Parcels fed this step.
    pub injected: usize,
    /// Parcels that left this step.
    pub left: usize,
    /// Cells the overpack relief found above its ceiling after this step's
    /// move (`stress.relief`; 0 without it).
    pub relieved_cells: usize,
    /// Wall time of the step (s).
    pub wall_seconds: f64,
    /// Wall time of each stage (s).
    pub stages: StageTimes,
    /// The forces on the particles this step, booked by their source.
    pub particle_forces: ParticleForces,
}

/// The forces on all the parcels in one step (N), from the momentum each
/// part of the update gave them: Σ m Δu / Δt. Gravity is M g and is not
/// repeated here. Over a time average, a steady bed has
/// `fluid + stress + walls + M g ≈ 0`, and the pressure drop that carries
/// the bed is −fluid·ĝ / A: what `stress` and `walls` carry, the gas does
/// not (issue 9).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ParticleForces {
    /// From the fluid: drag and pressure gradient, Eq. (38)'s
    /// m (ũp − uⁿ)/Δt less gravity.
    pub fluid: DVec3,
    /// From the particle stress through the limiter, Eqs. (39)–(43):
    /// m (u^{n+1} − ũp)/Δt.
    pub stress: DVec3,
    /// From the walls (reflections, Sec. IV.A's boundary handling):
    /// m (u_after − u^{n+1})/Δt for parcels that stay in the box.
    pub walls: DVec3,
}

/// What one chunk of `update_parcels` books (its buffers kept between steps).
#[derive(Debug, Clone, Default)]
struct ChunkBook {
    /// Impulses by source (kg m/s).
    impulse: ParticleForces,
    reactions: Vec<Reaction>,
    /// How many of the chunk's parcels left the box.
    left: usize,
}

impl std::ops::AddAssign for ParticleForces {
    fn add_assign(&mut self, other: Self) {
        self.fluid += other.fluid;
        self.stress += other.stress;
        self.walls += other.walls;
    }
}

impl std::ops::Mul<f64> for ParticleForces {
    type Output = Self;
    fn mul(self, factor: f64) -> Self {
        Self {
            fluid: self.fluid * factor,
            stress: self.stress * factor,
            walls: self.walls * factor,
        }
    }
}

/// Wall time of each stage of one step (s).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StageTimes {
    /// Drag coefficients and the face-node sums (steps 1 and 2, one pass),
    /// and the mean velocity.
    pub drag_and_map: f64,
    /// Fluid momentum and pressure (step 3).
    pub fluid: f64,
    /// Particle stress and the predictor (step 4).
    pub stress: f64,
    /// Velocity update, move, walls (step 5).
    pub update: f64,
    /// Exits, inlets, sort, θp map, contact reactions, the overpack relief,
    /// diagnostics (step 6).
    pub sort_and_map: f64,
}

impl StageTimes {
    /// The stages as (name, seconds), in step order.
    pub fn named(&self) -> [(&'static str, f64); 5] {
        [
            ("drag + map to faces", self.drag_and_map),
            ("fluid solve", self.fluid),
            ("stress", self.stress),
            ("update + move", self.update),
            ("sort + map θp", self.sort_and_map),
        ]
    }
}

/// The state a step hands the next (see [`Simulation::snapshot`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Snapshot {
    /// Steps taken.
    pub step: u64,
    /// Simulated time (s).
    pub time: f64,
    /// The parcels (sorted by cell).
    pub parcels: Parcels,
    /// Fluid velocity, pressure and pressure gradient.
    pub fluid: FluidState,
    /// Particle mass inside, in and out.
    pub ledger: MassLedger,
    /// Each inlet feed's carried volume and generator state.
    pub injectors: Vec<InjectorState>,
}

/// The stress stage's state: only built when the case has a model.
struct StressState {
    model: StressModel,
    stage: StressStage,
    predictor: bool,
    tau: CellField,
    gradient: FaceFields,
    predicted: CellField,
    /// [`PREDICTOR_PARTS`] partial θp* fields, one per fixed part of the
    /// parcels, summed in part order (empty without the predictor).
    predicted_parts: Vec<f64>,
    /// Each parcel's ũp (Eq. 38) from the predictor, which the update
    /// reuses instead of gathering the fluid again (empty without it).
    drag_velocity: Vec<DVec3>,
    statistics: Option<CellStatistics>,
    mean: Option<MeanVelocityState>,
    /// The contact pressure friction reads (with friction only).
    contact_load: Option<ContactLoad>,
    /// The overpack relief and its grid state (with `stress.relief` only).
    relief: Option<(OverpackRelief, ReliefField)>,
}

/// Σ S n m u and Σ S n m per face set, and their ratio Ūp.
struct MeanVelocityState {
    momentum: FaceFields,
    mass: FaceFields,
    velocity: FaceFields,
}

/// A running case: grid, parcels, fluid and everything the step reuses.
pub struct Simulation {
    case: CaseFile,
    grid: Grid,
    boundary: BoundaryLayout,
    interp: Interpolator,
    flux_weights: FluxWeights,
    species: Vec<Species>,
    walls: WallReflection,
    /// The parcels, sorted by cell.
    parcels: Parcels,
    sorter: CellSort,
    layer_offsets: Vec<usize>,
    fluid: FluidSolver,
    fluid_state: FluidState,
    /// The face-node sums, accumulated node by node by `drag_and_map_with` and
    /// read in place by the fluid.
    coupling: PackedCoupling,
    theta_p: CellField,
    /// θp at the start of the last step, for [`Simulation::volume_mismatch`].
    theta_before: Vec<f64>,
    /// Whether a step has run since the start or the last restore.
    stepped: bool,
    drag: Vec<f64>,
    outcome: Vec<MoveOutcome>,
    /// Per-chunk force sums and contact reactions of `update_parcels`,
    /// added in chunk order.
    chunk_books: Vec<ChunkBook>,
    /// Contact reactions per cell waiting to be shared by its parcels.
    reactions: ReactionBook,
    stress: Option<StressState>,
    injectors: Vec<Injector>,
    ledger: MassLedger,
    placement: Vec<PlacementReport>,
    time: f64,
    step: u64,
    dt: f64,
    gravity: DVec3,
    last: StepDiagnostics,
}

impl Simulation {
    /// Build a simulation from a validated case.
    pub fn new(case: CaseFile) -> Result<Self, SimulationError> {
        let setup = |e: String| SimulationError::Setup(e);
        let d = &case.domain;
        let grid =
            Grid::from_extent(d.cells, d.size, d.origin).map_err(|e| setup(e.to_string()))?;
        let boundary =
            BoundaryLayout::new(&grid, case.patches()).map_err(|e| setup(e.to_string()))?;
        let interp = Interpolator::new(&grid);
        let flux_weights = FluxWeights::new(&grid, &boundary);
        let species = case.species.clone();
        let species_index = |name: &str| {
            species
                .iter()
                .position(|s| s.name == name)
                .map(|i| i as u16)
        };
        let mut parcels = Parcels::new();
        let mut placement = Vec::new();
        for r in &case.initial {
            let spec = PlacementSpec {
                region: BoxRegion {
                    min: r.min,
                    max: r.max,
                },
                volume_fraction: r.volume_fraction,
                parcel_count: r.parcels,
                species: species_index(&r.species)
                    .ok_or_else(|| setup(format!("unknown species {}", r.species)))?,
                velocity: r.velocity,
                pattern: r.placement,
            };
            placement.push(
                place(&grid, &species, &spec, &mut parcels).map_err(|e| setup(e.to_string()))?,
            );
        }
        let s = &case.solver;
        let control = |t: crate::case::ToleranceConfig| SolverControl {
            relative_tolerance: t.relative,
            absolute_tolerance: t.absolute,
            max_iterations: t.max_iterations,
        };
        let settings = FluidSettings {
            convection_blend: s.convection_blend,
            momentum: control(s.momentum),
            pressure: control(s.pressure),
            outer_iterations: s.outer_iterations,
            outer_tolerance: s.outer_tolerance,
            pressure_solver: PressureSolver::MultigridCg,
            velocity_correction: s.velocity_correction.into(),
            ..FluidSettings::default()
        };
        let fluid = FluidSolver::new(
            &grid,
            &boundary,
            mppic_fluid::FluidProperties {
                density: case.fluid.density,
            },
            settings,
        )
        .map_err(|e| setup(e.to_string()))?;
        let stress = case.stress.as_ref().map(|cfg| {
            let needs_mean = cfg.limiter.mean_velocity != MeanVelocity::Zero;
            StressState {
                model: cfg.model,
                stage: StressStage {
                    limiter: cfg.limiter,
                    close_pack: cfg.model.close_pack(),
                    friction: cfg.friction,
                },
                predictor: cfg.predictor,
                tau: CellField::zeros(&grid),
                gradient: FaceFields::zeros(&grid),
                predicted: CellField::zeros(&grid),
                predicted_parts: if cfg.predictor {
                    vec![0.0; PREDICTOR_PARTS * grid.cell_count()]
                } else {
                    Vec::new()
                },
                drag_velocity: Vec::new(),
                statistics: cfg.model.needs_statistics().then(CellStatistics::new),
                contact_load: cfg.friction.map(|_| ContactLoad::new()),
                relief: cfg.relief.map(|r| (r, ReliefField::new(&grid))),
                mean: needs_mean.then(|| MeanVelocityState {
                    momentum: FaceFields::zeros(&grid),
                    mass: FaceFields::zeros(&grid),
                    velocity: FaceFields::zeros(&grid),
                }),
            }
        });
        let mut injectors = Vec::new();
        for inj in &case.injection {
            let patch = boundary
                .patches()
                .iter()
                .position(|p| p.name == inj.patch)
                .ok_or_else(|| setup(format!("unknown patch {}", inj.patch)))?;
            let spec = InjectionSpec {
                patch: patch as u16,
                species: species_index(&inj.species)
                    .ok_or_else(|| setup(format!("unknown species {}", inj.species)))?,
                volume_fraction: inj.volume_fraction,
                velocity: match inj.velocity {
                    FeedVelocity::LocalGas => InjectionVelocity::LocalGas,
                    FeedVelocity::EntrainedByGas => InjectionVelocity::EntrainedByGas,
                    FeedVelocity::Fixed(speed) => {
                        let side = boundary.patches()[patch].side;
                        let mut v = [0.0; 3];
                        v[side.axis().index()] = -side.outward_sign() * speed;
                        InjectionVelocity::Fixed { velocity: v }
                    }
                },
                particles_per_parcel: inj.particles_per_parcel,
                seed: inj.seed,
            };
            injectors.push(
                Injector::new(&grid, &boundary, &species, spec)
                    .map_err(|e| setup(e.to_string()))?,
            );
        }
        let ledger = MassLedger::new(&parcels, &species);
        let walls = case.walls;
        let mut sim = Self {
            dt: case.time.step,
            time: case.time.start,
            gravity: DVec3::from_array(case.gravity),
            fluid_state: FluidState::at_rest(&grid),
            coupling: PackedCoupling::zeros(&grid),
            theta_p: CellField::zeros(&grid),
            theta_before: vec![0.0; grid.cell_count()],
            stepped: false,
            layer_offsets: vec![0; grid.n(Axis::Z) + 1],
            drag: Vec::new(),
            outcome: Vec::new(),
            chunk_books: Vec::new(),
            reactions: ReactionBook::default(),
            sorter: CellSort::new(),
            step: 0,
            last: StepDiagnostics::default(),
            case,
            grid,
            boundary,
            interp,
            flux_weights,
            species,
            walls,
            parcels,
            fluid,
            stress,
            injectors,
            ledger,
            placement,
        };
        sim.sort_and_map();
        sim.last = sim.diagnostics_now();
        Ok(sim)
    }

    /// The contact pressure σ per cell (Pa) that friction read this step
    /// (`stress.friction`); `None` without friction.
    pub fn contact_load(&self) -> Option<&[f64]> {
        self.stress
            .as_ref()
            .and_then(|s| s.contact_load.as_ref())
            .map(ContactLoad::as_slice)
    }

    /// The case this simulation runs.
    pub fn case(&self) -> &CaseFile {
        &self.case
    }
    /// The grid.
    pub fn grid(&self) -> &Grid {
        &self.grid
    }
    /// The boundary layout.
    pub fn boundary(&self) -> &BoundaryLayout {
        &self.boundary
    }
    /// The parcels (sorted by cell).
    pub fn parcels(&self) -> &Parcels {
        &self.parcels
    }
    /// The species table.
    pub fn species(&self) -> &[Species] {
        &self.species
    }
    /// The fluid state (velocity, pressure, pressure gradient).
    pub fn fluid(&self) -> &FluidState {
        &self.fluid_state
    }
    /// The mapped particle volume fraction θp at cell centres (Eq. 17).
    pub fn volume_fraction(&self) -> &CellField {
        &self.theta_p
    }
    /// The particle stress τ (Pa), when the case has a model.
    pub fn stress(&self) -> Option<&CellField> {
        self.stress.as_ref().map(|s| &s.tau)
    }
    /// Simulated time (s).
    pub fn time(&self) -> f64 {
        self.time
    }
    /// Steps taken.
    pub fn step_count(&self) -> u64 {
        self.step
    }
    /// The time step (s).
    pub fn dt(&self) -> f64 {
        self.dt
    }
    /// The mass ledger.
    pub fn ledger(&self) -> &MassLedger {
        &self.ledger
    }
    /// What the initial placement realised, per region.
    pub fn placement(&self) -> &[PlacementReport] {
        &self.placement
    }
    /// The diagnostics of the last step (or of the initial state).
    pub fn last_diagnostics(&self) -> &StepDiagnostics {
        &self.last
    }
    /// The interpolation operators.
    pub fn interpolator(&self) -> &Interpolator {
        &self.interp
    }

    /// Everything one step hands the next: the parcels, the fluid state,
    /// the clock, the mass ledger and the inlets' feed state. Restoring it
    /// into a simulation of the same case continues bit for bit (the rest is
    /// recomputed every step).
    pub fn snapshot(&self) -> Snapshot {
        Snapshot {
            step: self.step,
            time: self.time,
            parcels: self.parcels.clone(),
            fluid: self.fluid_state.clone(),
            ledger: self.ledger,
            injectors: self.injector_states(),
        }
    }

    /// Each inlet feed's carried volume and generator state (what a
    /// [`Snapshot`] holds of them).
    pub fn injector_states(&self) -> Vec<InjectorState> {
        self.injectors.iter().map(|i| i.state()).collect()
    }

    /// Continue from a [`Snapshot`] of a simulation of the same case.
    pub fn restore(&mut self, snapshot: Snapshot) -> Result<(), SimulationError> {
        let bad = |what: &str| {
            SimulationError::Setup(format!("the checkpoint does not match this case: {what}"))
        };
        let f = &snapshot.fluid;
        if f.pressure.dims() != self.fluid_state.pressure.dims()
            || f.velocity.x.dims() != self.fluid_state.velocity.x.dims()
            || f.velocity.y.dims() != self.fluid_state.velocity.y.dims()
            || f.velocity.z.dims() != self.fluid_state.velocity.z.dims()
        {
            return Err(bad("grid size"));
        }
        if snapshot.injectors.len() != self.injectors.len() {
            return Err(bad("number of inlet feeds"));
        }
        snapshot
            .parcels
            .check_species(self.species.len())
            .map_err(|e| bad(&e.to_string()))?;
        self.step = snapshot.step;
        self.time = snapshot.time;
        self.parcels = snapshot.parcels;
        self.fluid_state = snapshot.fluid;
        self.ledger = snapshot.ledger;
        for (injector, state) in self.injectors.iter_mut().zip(&snapshot.injectors) {
            injector.restore(state);
        }
        self.sort_and_map();
        self.last = self.diagnostics_now();
        self.stepped = false;
        Ok(())
    }

    /// Overpack relief (`stress.relief`, [`mppic_particles::relief`]): up to
    /// `passes` passes of the grid projection over the cells whose parcels
    /// move, each displacing the parcels along the face displacement
    /// (interpolated with Eqs. 20, 22) and re-mapping θp; they stop once no
    /// such cell is above the ceiling. Velocities are left alone. Returns
    /// the moving cells above the ceiling before the first pass (0 without
    /// relief). The same bits for any thread count: the grid part is
    /// sequential and each parcel moves on its own.
    fn relieve(&mut self) -> usize {
        // Taken out for the passes (a move, no allocation), so that the
        // re-mapping can borrow the simulation.
        let Some(stress) = self.stress.as_mut() else {
            return 0;
        };
        let close_pack = stress.model.close_pack();
        let Some((relief, mut field)) = stress.relief.take() else {
            return 0;
        };
        let (ceiling, tolerance) = (relief.ceiling_fraction(close_pack), relief.tolerance);
        let mut first = None;
        for _ in 0..relief.passes {
            // Most steps have no cell above the ceiling: skip the pass over
            // the parcels that finds the moving cells.
            let over = |&t: &f64| t - ceiling > tolerance;
            if !self.theta_p.as_slice().iter().any(over) {
                first.get_or_insert(0);
                break;
            }
            field.mark_moving(
                &self.sorter,
                &self.parcels,
                &self.species,
                self.gravity,
                self.dt,
            );
            let relieved = field.solve(&self.grid, self.theta_p.as_slice(), ceiling, tolerance);
            first.get_or_insert(relieved);
            if relieved == 0 {
                break;
            }
            let lo = DVec3::from_array(self.grid.origin());
            let hi = DVec3::from_array(self.grid.upper());
            let interp = &self.interp;
            let displacement = field.displacement();
            self.parcels
                .position
                .par_chunks_mut(CHUNK)
                .for_each(|chunk| {
                    for x in chunk.iter_mut() {
                        let d = gather_faces(interp, &interp.stencil(*x), displacement);
                        if d != DVec3::ZERO {
                            // The displacement vanishes on the box's faces,
                            // so this clamp only guards round-off.
                            *x = (*x + d).clamp(lo, hi);
                        }
                    }
                });
            self.sort_and_map();
        }
        if let Some(stress) = self.stress.as_mut() {
            stress.relief = Some((relief, field));
        }
        first.unwrap_or(0)
    }

    widest_instructions! {
        /// Sort parcels by cell, rebuild the layer offsets, map θp (Eq. 17).
        fn sort_and_map(&mut self) [sort_and_map_avx512, sort_and_map_avx2, sort_and_map_portable] {
            self.sorter.sort(&self.grid, &mut self.parcels);
            let per_layer = self.grid.n(Axis::X) * self.grid.n(Axis::Y);
            let offsets = self.sorter.cell_offsets();
            for (k, o) in self.layer_offsets.iter_mut().enumerate() {
                *o = offsets[k * per_layer];
            }
            let omega = self.grid.cell_volume();
            let interp = &self.interp;
            let parcels = &self.parcels;
            ColouredScatter::run(
                &self.layer_offsets,
                [Target::new(
                    self.theta_p.as_mut_slice(),
                    interp,
                    OperatorSet::Cell,
                )
                .zeroed()],
                |_, range, sink| {
                    interp.for_each_stencil(&parcels.position, range, |n, st| {
                        let volume = parcels.parcel_volume(n) / omega;
                        sink.scatter(0, interp, OperatorSet::Cell, st, volume);
                    });
                },
            );
        }
    }

    /// Steps 1 and 2: each parcel's drag coefficient D (1/s), Eqs. (29)–(31),
    /// and the face-node sums that use it, in one pass over the parcels.
    fn drag_and_map(&mut self) {
        let fluid = &self.case.fluid;
        match self.case.drag {
            DragModel::Snider2001 => self.drag_and_map_with(Snider2001Law {
                fluid_density: fluid.density,
                fluid_viscosity: fluid.viscosity,
            }),
            DragModel::HinderedStokes => self.drag_and_map_with(HinderedStokesLaw {
                fluid_viscosity: fluid.viscosity,
            }),
            DragModel::Constant { coefficient } => {
                self.drag_and_map_with(ConstantLaw { coefficient })
            }
        }
    }

    widest_instructions! {
        /// Steps 1 and 2 with drag law `law`: a block of parcels at a time,
        /// their stencils, their D (Eqs. 29–31, from θp and the old fluid
        /// velocity), then each parcel's share of the face-node sums of
        /// Eqs. (47)–(48) (see docs/interfaces.md).
        ///
        /// The four hat sums (B, G, Σ, P) and the three flux sums of a node are
        /// accumulated interleaved, one cache line per node, then copied into the
        /// fluid's fields; the order of the additions, and so every bit of the
        /// sums, is that of seven separate scatters. D is each parcel's own
        /// (the law's lanes do not mix), so its bits do not depend on how the
        /// parcels fall into blocks.
        fn drag_and_map_with<L: DragLaw>(&mut self, law: L) [drag_and_map_avx512, drag_and_map_avx2, drag_and_map_portable] {
            let dt = self.dt;
            let g = self.gravity.to_array();
            let interp = &self.interp;
            let weights = &self.flux_weights;
            let parcels = &self.parcels;
            let species = &self.species;
            let theta = self.theta_p.as_slice();
            let velocity = &self.fluid_state.velocity;
            let reads = law.reads();
            self.drag.resize(parcels.len(), 0.0);
            // The sums start from zero: each part is zeroed by the scatter
            // just before it is added into (see `Target::zeroed`).
            let ([hx, hy, hz], [fx, fy, fz]) = self.coupling.rows_mut();
            let set = |a: Axis| OperatorSet::Face(a);
            let targets = [
                Target::interleaved(hx, interp, set(Axis::X), HAT_SUMS),
                Target::interleaved(hy, interp, set(Axis::Y), HAT_SUMS),
                Target::interleaved(hz, interp, set(Axis::Z), HAT_SUMS),
                Target::interleaved(fx, interp, set(Axis::X), FLUX_SUMS),
                Target::interleaved(fy, interp, set(Axis::Y), FLUX_SUMS),
                Target::interleaved(fz, interp, set(Axis::Z), FLUX_SUMS),
            ]
            .map(Target::zeroed);
            let slots = self.drag.as_mut_slice();
            ColouredScatter::run_with_slots(&self.layer_offsets, targets, slots, |_, range, drag, sink| {
                let mut stencils = StencilBlock::default();
                for (b, drag) in drag.chunks_mut(STENCIL_LANES).enumerate() {
                    let first = range.start + b * STENCIL_LANES;
                    let len = drag.len();
                    interp.stencil_block(&parcels.position[first..first + len], &mut stencils);
                    let d = drag_block(&law, reads, interp, &stencils, parcels, first, len, species, theta, velocity);
                    drag.copy_from_slice(&d[..len]);
                    for (l, &d) in d[..len].iter().enumerate() {
                        let n = first + l;
                        let st = &stencils.lane(l);
                        let rho = species[parcels.species[n] as usize].density;
                        let volume = parcels.parcel_volume(n); // n V
                        let ddt = (d * dt).min(1e300);
                        let w_old = 1.0 / (1.0 + ddt);
                        let u = parcels.velocity[n].to_array();
                        let mass = rho * volume;
                        // What all three axes scatter, worked out once: the
                        // scatters write through raw pointers, so the compiler
                        // does not reuse a value across them, and took this
                        // parcel's division by ρ three times (the same
                        // expressions, so the same bits).
                        let mass_d = mass * d;
                        let drag_sum = mass_d * w_old;
                        let inertia_sum = volume * w_old;
                        let drag_flux = volume * ddt * w_old;
                        let pressure_flux = volume * dt * w_old / rho;
                        // Written out per axis rather than as a loop over the axes,
                        // so that each axis's strides and stencil parts are
                        // constants of its copy (as a loop the axis stayed a
                        // run-time index).
                        macro_rules! axis {
                            ($axis:expr) => {{
                                let axis: Axis = $axis;
                                let a = axis.index();
                                let explicit = (u[a] + dt * g[a]) * w_old;
                                sink.scatter_many(
                                    a,
                                    interp,
                                    OperatorSet::Face(axis),
                                    st,
                                    [drag_sum, inertia_sum, mass_d * explicit, volume],
                                );
                                sink.scatter_flux_many(
                                    3 + a,
                                    interp,
                                    axis,
                                    st,
                                    weights,
                                    [drag_flux, pressure_flux, volume * explicit],
                                );
                            }};
                        }
                        axis!(Axis::X);
                        axis!(Axis::Y);
                        axis!(Axis::Z);
                    }
                }
            });
        }
    }

    widest_instructions! {
        /// The local mass-averaged old-time parcel velocity on the face nodes,
        /// Ūp = Σ S n m u / Σ S n m (for the limiter, Eqs. 40–41).
        fn map_mean_velocity(&mut self) [map_mean_velocity_avx512, map_mean_velocity_avx2, map_mean_velocity_portable] {
            let Some(mean) = self.stress.as_mut().and_then(|s| s.mean.as_mut()) else {
                return;
            };
            let interp = &self.interp;
            let parcels = &self.parcels;
            let species = &self.species;
            let set = |a: Axis| OperatorSet::Face(a);
            let targets = [
                Target::new(mean.momentum.x.as_mut_slice(), interp, set(Axis::X)),
                Target::new(mean.momentum.y.as_mut_slice(), interp, set(Axis::Y)),
                Target::new(mean.momentum.z.as_mut_slice(), interp, set(Axis::Z)),
                Target::new(mean.mass.x.as_mut_slice(), interp, set(Axis::X)),
                Target::new(mean.mass.y.as_mut_slice(), interp, set(Axis::Y)),
                Target::new(mean.mass.z.as_mut_slice(), interp, set(Axis::Z)),
            ]
            .map(Target::zeroed);
            ColouredScatter::run(&self.layer_offsets, targets, |_, range, sink| {
                interp.for_each_stencil(&parcels.position, range, |n, st| {
                    let mass = parcels.parcel_mass(n, species);
                    let u = parcels.velocity[n].to_array();
                    // Per axis, as in `drag_and_map_with`: constant axes.
                    macro_rules! axis {
                        ($axis:expr) => {{
                            let axis: Axis = $axis;
                            let a = axis.index();
                            sink.scatter(a, interp, OperatorSet::Face(axis), st, mass * u[a]);
                            sink.scatter(3 + a, interp, OperatorSet::Face(axis), st, mass);
                        }};
                    }
                    axis!(Axis::X);
                    axis!(Axis::Y);
                    axis!(Axis::Z);
                });
            });
            for axis in Axis::ALL {
                let (m, _) = mean.momentum.component(axis);
                let (w, _) = mean.mass.component(axis);
                let (v, _) = mean.velocity.component_mut(axis);
                for ((v, m), w) in v.iter_mut().zip(m).zip(w) {
                    *v = if *w > 0.0 { m / w } else { 0.0 };
                }
            }
        }
    }

    widest_instructions! {
        /// Step 4: τ and ∇τ, from the predicted θp* when the predictor is on.
        fn compute_stress(&mut self) -> Result<(), SimulationError> [compute_stress_avx512, compute_stress_avx2, compute_stress_portable] {
            let Some(stress) = self.stress.as_mut() else {
                return Ok(());
            };
            if let Some(stats) = stress.statistics.as_mut() {
                stats.accumulate(&self.grid, &self.parcels, &self.species, &self.sorter);
            }
            let source = if stress.predictor {
                // θp*: parcels moved with Eq. (38) (new fluid, no stress), kept in
                // the box, mapped with Eq. (17).
                let omega = self.grid.cell_volume();
                let lo = DVec3::from_array(self.grid.origin());
                let hi = DVec3::from_array(self.grid.upper());
                let step = StepConstants {
                    dt: self.dt,
                    gravity: self.gravity,
                };
                let (interp, parcels, species) = (&self.interp, &self.parcels, &self.species);
                let (fluid, drag, dt) = (&self.fluid_state, &self.drag, self.dt);
                let cells = self.grid.cell_count();
                let per_part = parcels.len().div_ceil(PREDICTOR_PARTS).max(1);
                // Parts in use (fewer than PREDICTOR_PARTS for a handful of parcels).
                let used = parcels.len().div_ceil(per_part);
                stress.drag_velocity.resize(parcels.len(), DVec3::ZERO);
                stress.predicted_parts[..used * cells]
                    .par_chunks_mut(cells)
                    .zip(stress.drag_velocity.par_chunks_mut(per_part))
                    .enumerate()
                    .for_each(|(part, (field, tilde))| {
                        field.fill(0.0);
                        let (mut at, mut to) = (StencilBlock::default(), StencilBlock::default());
                        // Blocks of parcels: the stencils where they are, the
                        // gathers and ũp, the stencils where ũp takes them,
                        // then the scatters in parcel order.
                        for (b, tilde) in tilde.chunks_mut(STENCIL_LANES).enumerate() {
                            let first = part * per_part + b * STENCIL_LANES;
                            let len = tilde.len();
                            interp.stencil_block(&parcels.position[first..first + len], &mut at);
                            let mut moved = [DVec3::ZERO; STENCIL_LANES];
                            for (l, u_tilde) in tilde.iter_mut().enumerate() {
                                let n = first + l;
                                let [uf, gp] = gather_faces_many(
                                    interp,
                                    &at.lane(l),
                                    [&fluid.velocity, &fluid.pressure_gradient],
                                );
                                let rho = species[parcels.species[n] as usize].density;
                                let u0 = parcels.velocity[n];
                                let u = drag_velocity(u0, rho, drag[n], uf, gp, &step);
                                *u_tilde = u;
                                moved[l] = (parcels.position[n] + dt * u).clamp(lo, hi);
                            }
                            interp.stencil_block(&moved[..len], &mut to);
                            for l in 0..len {
                                scatter(
                                    interp,
                                    OperatorSet::Cell,
                                    &to.lane(l),
                                    field,
                                    parcels.parcel_volume(first + l) / omega,
                                );
                            }
                        }
                    });
                let parts = &stress.predicted_parts;
                stress
                    .predicted
                    .as_mut_slice()
                    .par_chunks_mut(CHUNK)
                    .enumerate()
                    .for_each(|(c, out)| {
                        for (i, v) in out.iter_mut().enumerate() {
                            let cell = c * CHUNK + i;
                            *v = (0..used).fold(0.0, |sum, part| sum + parts[part * cells + cell]);
                        }
                    });
                &stress.predicted
            } else {
                &self.theta_p
            };
            fill_stress(
                &stress.model,
                source,
                stress.statistics.as_ref(),
                &mut stress.tau,
            )
            .map_err(|e| SimulationError::Setup(e.to_string()))?;
            stress_gradient(&self.grid, &stress.tau, &mut stress.gradient);
            if let (Some(load), Some(f)) = (stress.contact_load.as_mut(), stress.stage.friction) {
                // The parcels are still where the last sort put them, and the
                // predictor has every ũp (validation requires it with friction).
                load.measure(
                    &self.grid,
                    &self.sorter,
                    &self.parcels,
                    &self.species,
                    &stress.drag_velocity,
                    self.theta_p.as_slice(),
                    self.gravity,
                    self.dt,
                    f.onset,
                    f.min_load_share,
                );
            }
            Ok(())
        }
    }

    widest_instructions! {
        /// Step 5: the split velocity update, the move, walls and openings;
        /// returns the forces the parcels felt, summed per chunk of parcels and
        /// then in chunk order (the same bits for any thread count).
        fn update_parcels(&mut self) -> ParticleForces [update_parcels_avx512, update_parcels_avx2, update_parcels_portable; INSTRUCTIONS] {
            let n = self.parcels.len();
            // Every parcel's outcome is written below: only new slots need one.
            self.outcome.resize(n, MoveOutcome::Inside);
            let chunks = n.div_ceil(CHUNK);
            if self.chunk_books.len() < chunks {
                self.chunk_books.resize(chunks, ChunkBook::default());
            }
            let reaction = self
                .stress
                .as_ref()
                .map_or(ContactReaction::Discarded, |s| s.stage.limiter.reaction);
            let react = reaction != ContactReaction::Discarded;
            // Only force chains need to know who pressed on the boundary.
            let mark_boundary = reaction == ContactReaction::ForceChain;
            let interp = &self.interp;
            let grid = &self.grid;
            let boundary = &self.boundary;
            let walls = &self.walls;
            let species = &self.species;
            let drag = &self.drag;
            let theta = self.theta_p.as_slice();
            let fluid = &self.fluid_state;
            let stress = self.stress.as_ref();
            // With the predictor every parcel's ũp is already known.
            let predicted = stress
                .filter(|s| s.predictor)
                .map(|s| s.drag_velocity.as_slice());
            let step = StepConstants {
                dt: self.dt,
                gravity: self.gravity,
            };
            let dt = self.dt;
            // The split update's lanes, for this copy's instructions.
            // SAFETY: a copy runs only where the CPU has its instructions
            // (`widest_instructions!`).
            let lanes = unsafe { BlockLanes::for_code_unchecked(INSTRUCTIONS) };
            let Parcels {
                position,
                velocity,
                radius,
                count,
                species: kind,
            } = &mut self.parcels;
            let (radius, count, kind) = (&*radius, &*count, &*kind);
            position
                .par_chunks_mut(CHUNK)
                .zip(velocity.par_chunks_mut(CHUNK))
                .zip(self.outcome.par_chunks_mut(CHUNK))
                .zip(self.chunk_books[..chunks].par_iter_mut())
                .enumerate()
                .for_each(|(c, (((pos, vel), out), book))| {
                    let mut impulse = ParticleForces::default();
                    let mut stencils = StencilBlock::default();
                    book.reactions.clear();
                    book.left = 0;
                    // Blocks of DRAG_LANES parcels: gather each parcel's values,
                    // then the split update and the move in SIMD lanes (a short
                    // block repeats its last parcel), then each parcel's books
                    // in parcel order.
                    let blocks = pos
                        .chunks_mut(DRAG_LANES)
                        .zip(vel.chunks_mut(DRAG_LANES))
                        .zip(out.chunks_mut(DRAG_LANES));
                    // The block loop written out once per path (ũp from the
                    // predictor or from Eq. 38 here), so that each loop holds only
                    // its own path's code: with both in one loop, the AVX2 lanes of
                    // the stress split made the other path slower (problem B's
                    // update pass 28.3–28.9 → 30.6–31.3 ms per step, session 27).
                    macro_rules! block_loop {
                        ($predicted:expr) => {{
                            let predicted: Option<&[DVec3]> = $predicted;
                            for (b, ((pos, vel), out)) in blocks.enumerate() {
                                let first = c * CHUNK + b * DRAG_LANES;
                                let len = pos.len();
                                let lane = |l: usize| l.min(len - 1);
                                // Filled in place (see `drag_block`).
                                let mut gathered = [Gathered::default(); DRAG_LANES];
                                let mut start = [DVec3::ZERO; DRAG_LANES];
                                let mut parcel = [ParcelProperties {
                                    density: 0.0,
                                    radius: 0.0,
                                }; DRAG_LANES];
                                let mut d = [0.0; DRAG_LANES];
                                // Each parcel's cell, from its stencil (the same cell as
                                // `cell_index_of`, `tests/cell_agreement.rs`).
                                let mut cells = [0usize; DRAG_LANES];
                                interp.stencil_block(pos, &mut stencils);
                                for (l, g) in gathered.iter_mut().enumerate() {
                                    let (i, n) = (lane(l), first + lane(l));
                                    parcel[l] = ParcelProperties {
                                        density: species[kind[n] as usize].density,
                                        radius: radius[n],
                                    };
                                    d[l] = drag[n];
                                    let st = stencils.lane(i);
                                    let [ci, cj, ck] = st.cell.map(|c| c as usize);
                                    cells[l] = grid.cell_index(ci, cj, ck);
                                    match predicted {
                                        Some(tilde) => start[l] = tilde[n],
                                        None => {
                                            let [fluid_velocity, pressure_gradient] = gather_faces_many(
                                                interp,
                                                &st,
                                                [&fluid.velocity, &fluid.pressure_gradient],
                                            );
                                            g.fluid_velocity = fluid_velocity;
                                            g.pressure_gradient = pressure_gradient;
                                            start[l] = vel[i];
                                        }
                                    }
                                    if let Some(s) = stress {
                                        g.stress_gradient = gather_faces(interp, &st, &s.gradient);
                                        g.volume_fraction = gather(interp, OperatorSet::Cell, &st, theta);
                                        if let Some(mean) = &s.mean {
                                            g.mean_velocity = gather_faces(interp, &st, &mean.velocity);
                                        }
                                        if let Some(load) = &s.contact_load {
                                            g.contact_load = load.at(cells[l]);
                                        }
                                    }
                                }
                                let stage = stress.map(|s| &s.stage);
                                let split = match predicted {
                                    Some(_) => split_block(lanes, &start, &parcel, &d, &gathered, &step, stage),
                                    None => update_block(lanes, &start, &parcel, &d, &gathered, &step, stage),
                                };
                                let mut x = [DVec3::ZERO; DRAG_LANES];
                                x[..len].copy_from_slice(pos);
                                let mut v = [DVec3::ZERO; DRAG_LANES];
                                for (v, split) in v.iter_mut().zip(&split) {
                                    *v = split.velocity;
                                }
                                let mut outcome = [MoveOutcome::Inside; DRAG_LANES];
                                move_block(
                                    grid,
                                    boundary,
                                    walls,
                                    &mut x[..len],
                                    &mut v[..len],
                                    &mut outcome[..len],
                                    dt,
                                );
                                for k in 0..len {
                                    let n = first + k;
                                    let split = &split[k];
                                    let u = split.velocity;
                                    let mass = parcel[k].density * count[n] * particle_volume(radius[n]);
                                    impulse.fluid += mass * (split.drag_velocity - vel[k] - dt * step.gravity);
                                    // Friction is the push of the boundary the bed rests on.
                                    impulse.stress += mass * (u - split.drag_velocity - split.friction);
                                    impulse.walls += mass * split.friction;
                                    if matches!(outcome[k], MoveOutcome::Left { .. }) {
                                        book.left += 1;
                                    } else {
                                        impulse.walls += mass * (v[k] - u);
                                    }
                                    if react && split.contact != DVec3::ZERO {
                                        // The reaction goes one cell toward rising τ (the
                                        // dense side); past the box the boundary takes it.
                                        let home_cell = cells[k];
                                        let home = grid.cell_ijk(home_cell);
                                        let grad = gathered[k].stress_gradient.to_array();
                                        for (a, (&j, &g)) in
                                            split.contact.to_array().iter().zip(&grad).enumerate()
                                        {
                                            if j == 0.0 {
                                                continue;
                                            }
                                            let target = grid.neighbour(home, Axis::ALL[a], g > 0.0);
                                            if target.is_none() {
                                                impulse.walls[a] += mass * j;
                                                impulse.stress[a] -= mass * j;
                                                if !mark_boundary {
                                                    continue;
                                                }
                                            }
                                            book.reactions.push(Reaction {
                                                // Past the box it only marks the cell as
                                                // pressing on the boundary.
                                                cell: target.map_or(PAST_THE_BOX, |c| c as u32),
                                                home: home_cell as u32,
                                                axis: a as u8,
                                                upper: g > 0.0,
                                                impulse: if target.is_some() { -mass * j } else { 0.0 },
                                                donor_mass: mass,
                                                donor_velocity: split.drag_velocity[a],
                                            });
                                        }
                                    }
                                    pos[k] = x[k];
                                    vel[k] = v[k];
                                    out[k] = outcome[k];
                                }
                            }
                        }};
                    }
                    match predicted {
                        Some(tilde) => block_loop!(Some(tilde)),
                        None => block_loop!(None),
                    }
                    book.impulse = impulse;
                });
            let mut total = ParticleForces::default();
            for book in &self.chunk_books[..chunks] {
                total += book.impulse;
            }
            total * (1.0 / self.dt)
        }
    }

    /// Share the contact reactions booked by `update_parcels` among the
    /// parcels now in each target cell (after the sort), as the case's
    /// `ContactReaction` says (see [`crate::reaction`]). Returns (force
    /// given, force held back) (N).
    fn apply_reactions(&mut self, parcels_before: usize) -> (DVec3, DVec3) {
        let chunks = parcels_before.div_ceil(CHUNK);
        let books = &self.chunk_books[..chunks];
        if books.iter().all(|b| b.reactions.is_empty()) {
            return (DVec3::ZERO, DVec3::ZERO);
        }
        let chain = self
            .stress
            .as_ref()
            .is_some_and(|s| s.stage.limiter.reaction == ContactReaction::ForceChain);
        let out = self.reactions.apply(
            &self.grid,
            &self.sorter,
            &mut self.parcels,
            &self.species,
            books.iter().flat_map(|b| b.reactions.iter()),
            chain,
        );
        (out.given / self.dt, out.held / self.dt)
    }

    /// Remove parcels that left; their mass goes to the outflow. Only the
    /// chunks of `update_parcels` that booked a leaver are walked.
    fn remove_exited(&mut self) -> usize {
        let mut left = 0;
        let chunks = self.outcome.len().div_ceil(CHUNK);
        // Walk backwards so swap_remove never moves an unvisited parcel:
        // the chunks last to first, each from its end.
        for c in (0..chunks).rev() {
            if self.chunk_books[c].left == 0 {
                continue;
            }
            let end = ((c + 1) * CHUNK).min(self.outcome.len());
            for n in (c * CHUNK..end).rev() {
                if let MoveOutcome::Left { .. } = self.outcome[n] {
                    self.ledger.outflow += self.parcels.parcel_mass(n, &self.species);
                    self.parcels.swap_remove(n);
                    left += 1;
                }
            }
        }
        left
    }

    /// Advance one time step.
    pub fn step(&mut self) -> Result<StepDiagnostics, SimulationError> {
        let started = Instant::now();
        let mut stages = StageTimes::default();
        let mut clock = Instant::now();
        let mut lap = |slot: &mut f64| {
            let now = Instant::now();
            *slot = (now - clock).as_secs_f64();
            clock = now;
        };
        self.theta_before.copy_from_slice(self.theta_p.as_slice());
        self.drag_and_map();
        self.map_mean_velocity();
        lap(&mut stages.drag_and_map);
        let report = self
            .fluid
            .step_packed(
                &mut self.fluid_state,
                &self.coupling,
                self.gravity.to_array(),
                self.dt,
            )
            .map_err(|e| SimulationError::Fluid {
                step: self.step + 1,
                message: e.to_string(),
            })?;
        lap(&mut stages.fluid);
        self.compute_stress()?;
        lap(&mut stages.stress);
        let parcels_updated = self.parcels.len();
        let mut particle_forces = self.update_parcels();
        lap(&mut stages.update);
        let left = self.remove_exited();
        let mut injected = 0;
        for injector in &mut self.injectors {
            let interp = &self.interp;
            let velocity = &self.fluid_state.velocity;
            injected += injector.inject(
                &self.species,
                self.dt,
                |p| gather_faces(interp, &interp.stencil(p), velocity),
                &mut self.parcels,
                &mut self.ledger,
            );
        }
        self.sort_and_map();
        let (given, held) = self.apply_reactions(parcels_updated);
        let relieved = self.relieve();
        // What no cell took stays with the limiter as an external push: book
        // it with the walls, so `stress` keeps only the internal part.
        particle_forces.stress += given + held;
        particle_forces.walls -= held;
        self.step += 1;
        self.time = self.case.time.start + self.step as f64 * self.dt;
        let mut diag = self.diagnostics_now();
        diag.continuity_residual = report.continuity_residual;
        diag.pressure_iterations = report.pressure_iterations;
        diag.momentum_iterations = report.momentum_iterations;
        diag.outer_iterations = report.outer_iterations;
        diag.converged = report.converged;
        diag.injected = injected;
        diag.left = left;
        diag.relieved_cells = relieved;
        lap(&mut stages.sort_and_map);
        diag.stages = stages;
        diag.particle_forces = particle_forces;
        diag.wall_seconds = started.elapsed().as_secs_f64();
        self.stepped = true;
        diag.volume_mismatch = self.volume_mismatch().0;
        self.last = diag;
        self.check_finite()?;
        self.check_overfilled()?;
        Ok(diag)
    }

    /// The largest mismatch, over the cells, between what the last step did
    /// to θp and what its pressure equation assumed (dimensionless, θp per
    /// step), and the cell: |θp^{n+1} − θpⁿ + Δt/Ω · Q_p| with Q_p the
    /// particle volume flow out of the cell at the drag-only velocity u*
    /// ([`FluidSolver::particle_outflow`]). The particle stress, the limiter,
    /// the contact reactions, walls, openings and injection all move
    /// particle volume the pressure equation did not see; the gas makes up
    /// the difference in the next step. Zero before the first step after
    /// the start or a restore.
    pub fn volume_mismatch(&self) -> (f64, [usize; 3]) {
        if !self.stepped {
            return (0.0, [0; 3]);
        }
        let scale = self.dt / self.grid.cell_volume();
        let (cell, worst) = self
            .theta_p
            .as_slice()
            .iter()
            .zip(&self.theta_before)
            .zip(self.fluid.particle_outflow())
            .map(|((new, old), q)| (new - old + scale * q).abs())
            .enumerate()
            .fold(
                (0, 0.0f64),
                |best, (c, m)| if m > best.1 { (c, m) } else { best },
            );
        (worst, self.grid.cell_ijk(cell))
    }

    /// Stop at the first step that leaves a cell overfilled (θp ≥ 1): the
    /// fluid has no volume left there, and every later step would run on a
    /// floored θf.
    fn check_overfilled(&self) -> Result<(), SimulationError> {
        if self.last.max_volume_fraction < 1.0 {
            return Ok(());
        }
        let theta = self.theta_p.as_slice();
        let (cell, &volume_fraction) = theta
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))
            .expect("a grid has cells");
        let (close_pack, hint) = match &self.stress {
            Some(s) => (
                format!(", close pack {}", s.stage.close_pack),
                "the particle stress could not stop the parcels within one step: \
                 reduce time.step (or the inflow), or start below close pack",
            ),
            None => (
                String::new(),
                "the case has no particle stress model, so nothing keeps parcels \
                 apart: add stress (see docs/case-files.md)",
            ),
        };
        Err(SimulationError::Overfilled {
            step: self.step,
            time: self.time,
            cell: self.grid.cell_ijk(cell),
            volume_fraction,
            close_pack,
            hint,
        })
    }

    fn diagnostics_now(&mut self) -> StepDiagnostics {
        self.ledger.recount(&self.parcels, &self.species);
        let h = self.grid.spacing();
        let hmin = h[0].min(h[1]).min(h[2]);
        let max_face = |f: &FaceFields| {
            [f.x.as_slice(), f.y.as_slice(), f.z.as_slice()]
                .iter()
                .flat_map(|s| s.iter())
                .fold(0.0f64, |m, v| m.max(v.abs()))
        };
        let max_fluid = max_face(&self.fluid_state.velocity);
        // The largest speed is the same whichever way the chunks split; the
        // square root of the largest |u|² is the largest |u| (the root is
        // monotone and correctly rounded), with one root per chunk.
        let max_parcel = self
            .parcels
            .velocity
            .par_chunks(CHUNK)
            .map(|c| {
                c.iter()
                    .fold(0.0f64, |m, v| m.max(v.length_squared()))
                    .sqrt()
            })
            .reduce(|| 0.0, f64::max);
        StepDiagnostics {
            step: self.step,
            time: self.time,
            dt: self.dt,
            parcels: self.parcels.len(),
            mass_inside: self.ledger.inside,
            mass_in: self.ledger.inflow,
            mass_out: self.ledger.outflow,
            mass_imbalance: self.ledger.imbalance(),
            max_volume_fraction: self.theta_p.max(),
            max_fluid_velocity: max_fluid,
            max_parcel_velocity: max_parcel,
            courant: max_fluid.max(max_parcel) * self.dt / hmin,
            converged: true,
            ..StepDiagnostics::default()
        }
    }

    fn check_finite(&self) -> Result<(), SimulationError> {
        let bad = |field: &'static str, location: String| SimulationError::NonFinite {
            step: self.step,
            time: self.time,
            field,
            location,
        };
        if let Some(c) = self.theta_p.first_non_finite() {
            return Err(bad("particle volume fraction", format!("cell {c:?}")));
        }
        if let Some(c) = self.fluid_state.pressure.first_non_finite() {
            return Err(bad("pressure", format!("cell {c:?}")));
        }
        for (name, f) in [
            (
                "fluid velocity (x)",
                self.fluid_state.velocity.x.first_non_finite(),
            ),
            (
                "fluid velocity (y)",
                self.fluid_state.velocity.y.first_non_finite(),
            ),
            (
                "fluid velocity (z)",
                self.fluid_state.velocity.z.first_non_finite(),
            ),
        ] {
            if let Some(c) = f {
                return Err(bad(name, format!("face {c:?}")));
            }
        }
        // The first such parcel, whichever way the search splits: the first
        // chunk holding one, then its place in the chunk (a search item by
        // item through rayon's `position_first` took 2.5 ms per step on
        // C's 162,057 parcels, 4 % of the step).
        let first_in = |c: &[DVec3]| c.iter().position(|v| !v.is_finite());
        if let Some(n) = self
            .parcels
            .velocity
            .par_chunks(CHUNK)
            .enumerate()
            .find_map_first(|(k, c)| first_in(c).map(|i| k * CHUNK + i))
        {
            return Err(bad(
                "parcel velocity",
                format!("parcel {n} at {:?}", self.parcels.position[n]),
            ));
        }
        Ok(())
    }
}

/// Smallest θf the drag sees (θf^−2.65 stays finite past close pack).
const MIN_FLUID_FRACTION: f64 = 0.05;

/// Several staggered vector fields at one parcel ([`gather_faces`] of each,
/// the same bits), each face set's stencil worked out once for all of them.
#[inline(always)]
pub fn gather_faces_many<const K: usize>(
    interp: &Interpolator,
    st: &mppic_interp::ParcelStencil,
    fields: [&FaceFields; K],
) -> [DVec3; K] {
    // Plain loops, not `map` (see `gather_many`).
    let (mut xs, mut ys, mut zs) = ([&[][..]; K], [&[][..]; K], [&[][..]; K]);
    for (k, f) in fields.iter().enumerate() {
        (xs[k], ys[k], zs[k]) = (f.x.as_slice(), f.y.as_slice(), f.z.as_slice());
    }
    let x = gather_many(interp, OperatorSet::Face(Axis::X), st, xs);
    let y = gather_many(interp, OperatorSet::Face(Axis::Y), st, ys);
    let z = gather_many(interp, OperatorSet::Face(Axis::Z), st, zs);
    let mut out = [DVec3::ZERO; K];
    for (k, o) in out.iter_mut().enumerate() {
        *o = DVec3::new(x[k], y[k], z[k]);
    }
    out
}

/// The staggered vector field at a parcel: each component from its own face
/// set (Eqs. 20, 22).
#[inline(always)]
pub fn gather_faces(
    interp: &Interpolator,
    st: &mppic_interp::ParcelStencil,
    f: &FaceFields,
) -> DVec3 {
    DVec3::new(
        gather(interp, OperatorSet::Face(Axis::X), st, f.x.as_slice()),
        gather(interp, OperatorSet::Face(Axis::Y), st, f.y.as_slice()),
        gather(interp, OperatorSet::Face(Axis::Z), st, f.z.as_slice()),
    )
}

/// Hat sums per face node: B, G, Σ, P (docs/interfaces.md).
const HAT_SUMS: usize = PackedCoupling::HAT;
/// Flux sums per face node: drag, pressure and explicit responses.
const FLUX_SUMS: usize = PackedCoupling::FLUX;

/// D (1/s) of the 1 to [`DRAG_LANES`] parcels `first..first + len`, whose
/// stencils are in `stencils`: each parcel's inputs gathered (only those
/// the law reads: a constant D reads none, Stokes drag no slip), then one
/// call of the law. A short block repeats its last parcel, so every parcel
/// goes through the same code; the spare lanes' values are to be dropped.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn drag_block<L: DragLaw>(
    law: &L,
    reads: DragReads,
    interp: &Interpolator,
    stencils: &StencilBlock,
    parcels: &Parcels,
    first: usize,
    len: usize,
    species: &[Species],
    theta: &[f64],
    velocity: &FaceFields,
) -> [f64; DRAG_LANES] {
    // Filled in place: an array built by `from_fn` is moved with a `memcpy`.
    let mut inputs = [DragInputs::default(); DRAG_LANES];
    // Each parcel's slip uf − up, whose lengths are taken after the loop,
    // all lanes at once (one at a time, each square root held up its
    // lane's store).
    let mut slip = [[0.0; DRAG_LANES]; 3];
    for (l, input) in inputs.iter_mut().enumerate() {
        let n = first + l.min(len - 1);
        *input = DragInputs {
            particle_density: species[parcels.species[n] as usize].density,
            radius: parcels.radius[n],
            fluid_fraction: 1.0,
            slip_speed: 0.0,
        };
        // A spare lane's stencil is the last parcel's.
        let st = stencils.lane(l);
        if reads.fluid_fraction {
            let theta_p = gather(interp, OperatorSet::Cell, &st, theta);
            input.fluid_fraction = (1.0 - theta_p).max(MIN_FLUID_FRACTION);
        }
        if reads.slip_speed {
            let uf = gather_faces(interp, &st, velocity);
            let [x, y, z] = (uf - parcels.velocity[n]).to_array();
            (slip[0][l], slip[1][l], slip[2][l]) = (x, y, z);
        }
    }
    if reads.slip_speed {
        // `DVec3::length`'s sum, lane by lane.
        let [x, y, z] = &slip;
        for (l, input) in inputs.iter_mut().enumerate() {
            let squared = x[l] * x[l] + y[l] * y[l] + z[l] * z[l];
            input.slip_speed = squared.sqrt();
        }
    }
    law.coefficients(&inputs)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The finiteness check passes a finite state and names the first
    /// parcel whose velocity is not finite, whichever chunk holds it and
    /// whatever later chunks hold.
    #[test]
    fn the_first_parcel_with_a_non_finite_velocity_is_named() {
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../cases/quickstart.ron");
        let (case, _) = CaseFile::read(&path).expect("the quick-start case");
        let mut sim = Simulation::new(case).expect("sets up");
        let n = sim.parcels.len();
        assert!(n > 2 * CHUNK, "{n} parcels: the test needs three chunks");
        assert!(sim.check_finite().is_ok());
        let named = |sim: &Simulation| match sim.check_finite() {
            Err(SimulationError::NonFinite {
                field: "parcel velocity",
                location,
                ..
            }) => location,
            other => panic!("{other:?}"),
        };
        sim.parcels.velocity[n - 1].y = f64::INFINITY;
        assert!(named(&sim).starts_with(&format!("parcel {} at", n - 1)));
        sim.parcels.velocity[CHUNK + 7].z = f64::NAN;
        assert!(named(&sim).starts_with(&format!("parcel {} at", CHUNK + 7)));
        sim.parcels.velocity[CHUNK - 1].x = f64::NEG_INFINITY;
        assert!(named(&sim).starts_with(&format!("parcel {} at", CHUNK - 1)));
    }
}
