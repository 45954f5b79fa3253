//! The SIMPLEC step: momentum assembly (Eqs. 44–50), Jacobi momentum
//! solves, pressure correction from mixture-volume continuity.

use faer::sparse::{SparseRowMat, SymbolicSparseRowMat};
use mppic_grid::{BoundaryKind, BoundaryLayout, Grid, Side};
use rayon::prelude::*;

use crate::pressure::{
    dot, dot_chunk, for_chunks_mut, for_chunks_mut2, reduce_chunks_mut, team_for,
    team_serves_solve, PressureSystem, Reduce, SolveOutcome, PAR_MIN,
};
use crate::team::{with_team, Team};
use crate::{
    Coupling, CouplingView, FluidError, FluidProperties, FluidSettings, FluidState, PackedCoupling,
    StepReport, VelocityCorrection,
};

/// What a face node is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum NodeKind {
    /// Interior face: unknown velocity, control volume one cell.
    Interior,
    /// Open boundary face with a fixed pressure: unknown velocity, control
    /// volume half a cell, ∇p from the boundary pressure over h/2.
    Pressure,
    /// Wall or velocity inlet: fixed flux.
    Fixed,
}

/// Direction marker of the diagonal entry (see [`row_dirs`]).
const DIAG: u8 = 6;

/// The column of a stored entry of row `row`: the neighbour one stride
/// down (direction `2·axis`) or up (`2·axis + 1`), or the row itself
/// (`DIAG`), as `row + offset[dir]` without a branch.
#[inline(always)]
fn column(offsets: &[isize; 7], row: usize, dir: u8) -> usize {
    row.wrapping_add_signed(offsets[dir as usize])
}

/// The order of a row's stored entries: −z, −y, −x, diagonal, +x, +y, +z
/// (directions 2·axis + upper, and [`DIAG`]).
const ROW_ORDER: [u8; 7] = [4, 2, 0, DIAG, 1, 3, 5];

/// For every row mask (bit `d` set when direction `d` is stored), the
/// directions of the row's entries in stored order (unused slots `DIAG`):
/// a 1 KB table, so that a short row reads its directions as it read them
/// when each entry stored its own.
const DIRS_OF_MASK: [[u8; 7]; 128] = {
    let mut table = [[DIAG; 7]; 128];
    let mut mask = 0;
    while mask < 128 {
        let mut n = 0;
        let mut q = 0;
        while q < 7 {
            let d = ROW_ORDER[q];
            if mask & (1 << d) != 0 {
                table[mask][n] = d;
                n += 1;
            }
            q += 1;
        }
        mask += 1;
    }
    table
};

/// The directions of a row's stored entries, in stored order, from the
/// row's mask (bit `d` set when direction `d` is stored); zip with the
/// row's entries.
#[inline]
fn row_dirs(mask: u8) -> &'static [u8; 7] {
    &DIRS_OF_MASK[(mask & 0x7f) as usize]
}

/// The column offsets of the seven directions of a set with `strides`.
fn column_offsets(strides: [usize; 3]) -> [isize; 7] {
    let s = strides.map(|v| v as isize);
    [-s[0], s[0], -s[1], s[1], -s[2], s[2], 0]
}

/// What a boundary node of a face set carries.
#[derive(Debug, Clone, Copy)]
struct BoundaryNode {
    /// Open fraction (0 for walls).
    open: f64,
    /// The boundary pressure (Pa) of a `Pressure` node, the fixed volume
    /// flow along +axis (m³/s, A·f·(±U)) of a `Fixed` node.
    value: f64,
    /// A pressure node fed from a reservoir at rest (a pressure inlet):
    /// fluid entering through it brings no momentum.
    reservoir: bool,
}

/// The boundary nodes of one face set, the two ends of every line of nodes
/// along the set's axis: a table of two entries per line instead of arrays
/// over every node, which interior nodes (all but 2 in n + 1) would fill
/// with 1, 0 and false (17 B per face).
#[derive(Debug)]
struct BoundaryTable {
    nodes: Vec<BoundaryNode>,
    dims: [usize; 3],
    axis: usize,
}

impl BoundaryTable {
    fn new(dims: [usize; 3], axis: usize) -> Self {
        let lines = dims.iter().product::<usize>() / dims[axis];
        let closed = BoundaryNode {
            open: 0.0,
            value: 0.0,
            reservoir: false,
        };
        Self {
            nodes: vec![closed; 2 * lines],
            dims,
            axis,
        }
    }

    /// The slot of the boundary node at `ijk` (its index along the axis is
    /// 0 or the last).
    #[inline]
    fn slot(&self, ijk: [usize; 3]) -> usize {
        let d = self.dims;
        let (line, upper) = match self.axis {
            0 => (ijk[1] + d[1] * ijk[2], ijk[0] > 0),
            1 => (ijk[0] + d[0] * ijk[2], ijk[1] > 0),
            _ => (ijk[0] + d[0] * ijk[1], ijk[2] > 0),
        };
        2 * line + usize::from(upper)
    }

    fn at_mut(&mut self, ijk: [usize; 3]) -> &mut BoundaryNode {
        let s = self.slot(ijk);
        &mut self.nodes[s]
    }

    /// The boundary node at `ijk` (only for nodes that are not `Interior`).
    #[inline]
    fn at(&self, ijk: [usize; 3]) -> &BoundaryNode {
        &self.nodes[self.slot(ijk)]
    }

    /// The boundary node with linear node index `idx` (only for nodes that
    /// are not `Interior`).
    #[inline]
    fn of(&self, idx: usize) -> &BoundaryNode {
        self.at(node_ijk(idx, self.dims))
    }
}

/// No adjacent cell (a boundary face's outer side).
const NO_CELL: u32 = u32::MAX;

/// `m.max(v)` for a running maximum `m` that starts at +0 and is only ever
/// given values ≥ +0 or NaN: the same value (a NaN `v` leaves `m`, as
/// `f64::max` does; `m` is never NaN), as one compare-and-select, where
/// `f64::max`'s NaN rule takes four instructions per value.
#[inline(always)]
fn running_max(m: f64, v: f64) -> f64 {
    if v > m {
        v
    } else {
        m
    }
}

/// Rows whose products [`FaceSet::add_neighbour_correction`] keeps on the
/// stack at a time (1 KB).
const ROW_BLOCK: usize = 128;

/// Work vectors of a face set's BiCGSTAB momentum solve.
const MOMENTUM_WORK: usize = 6;

/// One face set (the nodes of one momentum component) with its matrix and
/// scratch.
#[derive(Debug)]
struct FaceSet {
    axis: usize,
    dims: [usize; 3],
    strides: [usize; 3],
    /// Cells along the axis.
    n_axis: usize,
    /// Cell size along the axis (m).
    h: f64,
    /// Face area (m²).
    area: f64,
    kind: Vec<NodeKind>,
    /// Open fraction, boundary pressure or flow and reservoir flag of the
    /// boundary nodes (interior nodes are fully open and carry none).
    boundary: BoundaryTable,
    /// The control volume Ω_ζ (m³) of an interior node (one cell); the
    /// boundary nodes, the only others, have half of it
    /// ([`FaceSet::omega`]).
    cell_volume: f64,
    /// Half a cell (m³), the control volume of a boundary node.
    half_cell_volume: f64,
    /// Adjacent cells (lower, upper) as u32 (a grid has fewer than 2³²
    /// nodes); [`NO_CELL`] where none.
    cells: Vec<[u32; 2]>,
    // --- per step ---
    theta: Vec<f64>,
    /// Pressure coefficient Ω − G (m³).
    c: Vec<f64>,
    /// a_P − Σ a_nb (kg/s); 1 on fixed nodes. With `c` it gives SIMPLEC's
    /// d ([`FaceSet::d`]).
    a_sum: Vec<f64>,
    /// Everything but the pressure and deferred-correction terms (N).
    base_rhs: Vec<f64>,
    grad: Vec<f64>,
    /// BiCGSTAB scratch ([`MOMENTUM_WORK`] vectors; `work[0]` is the residual).
    work: [Vec<f64>; MOMENTUM_WORK],
    /// Per-chunk partial sums of the fused reductions in BiCGSTAB.
    partials: Vec<f64>,
    /// What [`FaceSet::residual`] found while `grad` and `work[0]`
    /// (= rhs − A u) are still those of the current u and p: the next
    /// momentum solve starts from them instead of computing the same again.
    /// `None` once u, p or the matrix change.
    fresh: Option<FreshResidual>,
    /// Diagonal coefficient a_P (kg/s).
    a_p: Vec<f64>,
    /// Momentum matrix in compressed rows, structure fixed at
    /// construction: row pointers as u32 (a face set has at most 2³²
    /// entries) and the values; an entry's column is not stored but follows
    /// from its direction and the strides ([`column`]), which keeps 96 B
    /// per face off the usize columns and row pointers of a general sparse
    /// matrix, and the directions are one mask per row ([`row_dirs`]), not
    /// one byte per entry.
    row_ptr: Vec<u32>,
    values: Vec<f64>,
    /// [`column_offsets`] of this set's strides.
    column_offsets: [isize; 7],
    /// Per row, which directions are stored (bit 2·axis + upper, and bit
    /// [`DIAG`]); the entries follow [`ROW_ORDER`].
    row_mask: Vec<u8>,
    /// |ṁ| through the CV face towards each stored neighbour (kg/s), for
    /// the deferred correction; empty (and never written) when the
    /// settings' `convection_blend` is 0, which leaves it unused: 56 B per
    /// face that a pure-upwind run does not pay for.
    entry_flux: Vec<f64>,
}

#[inline]
fn node_ijk(index: usize, dims: [usize; 3]) -> [usize; 3] {
    [
        index % dims[0],
        (index / dims[0]) % dims[1],
        index / (dims[0] * dims[1]),
    ]
}

/// Whether row (`j`, `k`) of a set of `dims` nodes has inner nodes (its
/// nodes 1 ..= dims[0] − 2, off every face of the set's box): a row off the
/// box's y and z faces, at least three nodes long.
#[inline]
fn is_inner_row([d0, d1, d2]: [usize; 3], j: usize, k: usize) -> bool {
    j > 0 && j + 1 < d1 && k > 0 && k + 1 < d2 && d0 >= 3
}

#[inline]
fn lin(ijk: [usize; 3], dims: [usize; 3]) -> usize {
    ijk[0] + dims[0] * (ijk[1] + dims[1] * ijk[2])
}

impl FaceSet {
    /// SIMPLEC d = c / (a_P − Σ a_nb) (m³ s/kg) of an unknown node (not
    /// `Fixed`), from the values of the last assembly; computed where it is
    /// used rather than stored (8 B per face).
    #[inline]
    fn d(&self, idx: usize) -> f64 {
        self.c[idx] / self.a_sum[idx]
    }

    /// The open fraction of node `idx`: 1 inside, the face's on the boundary.
    #[inline]
    fn open(&self, idx: usize) -> f64 {
        if self.kind[idx] == NodeKind::Interior {
            1.0
        } else {
            self.boundary.of(idx).open
        }
    }

    /// The control volume Ω_ζ of node `idx` (m³): one cell inside, half a
    /// cell on the boundary (every boundary node is `Fixed` or `Pressure`,
    /// every other node `Interior`).
    #[inline]
    fn omega(&self, idx: usize) -> f64 {
        if self.kind[idx] == NodeKind::Interior {
            self.cell_volume
        } else {
            self.half_cell_volume
        }
    }

    fn new(grid: &Grid, boundary: &BoundaryLayout, axis: usize) -> Result<Self, FluidError> {
        let cells_dims = grid.cells();
        let mut dims = cells_dims;
        dims[axis] += 1;
        let strides = [1, dims[0], dims[0] * dims[1]];
        let n = dims.iter().product::<usize>();
        let ax = mppic_grid::Axis::ALL[axis];
        let h = grid.h(ax);
        let area = grid.face_area(ax);
        let vol = grid.cell_volume();
        let n_axis = cells_dims[axis];
        let [pa, pb] = ax.others();
        let (lower_side, upper_side) = match axis {
            0 => (Side::XMin, Side::XMax),
            1 => (Side::YMin, Side::YMax),
            _ => (Side::ZMin, Side::ZMax),
        };
        for side in [lower_side, upper_side] {
            let (na, nb, _) = boundary.side_faces(side);
            if na != grid.n(pa) || nb != grid.n(pb) {
                return Err(FluidError::BoundaryMismatch(format!(
                    "side {} has {na} × {nb} faces, the grid {} × {}",
                    side.name(),
                    grid.n(pa),
                    grid.n(pb)
                )));
            }
        }
        let mut kind = vec![NodeKind::Interior; n];
        let mut boundary_table = BoundaryTable::new(dims, axis);
        let mut cells = vec![[NO_CELL; 2]; n];
        for (idx, cell_pair) in cells.iter_mut().enumerate() {
            let ijk = node_ijk(idx, dims);
            let ia = ijk[axis];
            if ia > 0 {
                let mut c = ijk;
                c[axis] = ia - 1;
                cell_pair[0] = lin(c, cells_dims) as u32;
            }
            if ia < n_axis {
                cell_pair[1] = lin(ijk, cells_dims) as u32;
            }
            if ia == 0 || ia == n_axis {
                let side = if ia == 0 { lower_side } else { upper_side };
                let face = boundary.face(side, ijk[pa.index()], ijk[pb.index()]);
                let k = boundary.kind_of(face);
                let f = face.open_fraction;
                // Into the box is +axis on the lower side, −axis on the upper.
                let inward = if ia == 0 { 1.0 } else { -1.0 };
                let node = boundary_table.at_mut(ijk);
                match k {
                    BoundaryKind::Wall => {
                        kind[idx] = NodeKind::Fixed;
                        node.open = 0.0;
                    }
                    _ if f <= 0.0 => {
                        kind[idx] = NodeKind::Fixed;
                        node.open = 0.0;
                    }
                    BoundaryKind::PressureOpening { pressure } => {
                        kind[idx] = NodeKind::Pressure;
                        node.open = f;
                        node.value = pressure;
                    }
                    BoundaryKind::PressureInlet { pressure } => {
                        kind[idx] = NodeKind::Pressure;
                        node.open = f;
                        node.value = pressure;
                        node.reservoir = true;
                    }
                    BoundaryKind::VelocityInlet {
                        superficial_velocity,
                    } => {
                        kind[idx] = NodeKind::Fixed;
                        node.open = f;
                        node.value = inward * area * f * superficial_velocity;
                    }
                }
            }
        }
        // Momentum matrix structure: unknown rows have the diagonal and every
        // neighbour in the set; fixed rows only the diagonal.
        // The entries of a row are ordered −z, −y, −x, diagonal, +x, +y, +z;
        // each entry keeps only its direction, its column being
        // [`column`] of it.
        let mut row_ptr = Vec::with_capacity(n + 1);
        let mut row_mask = Vec::with_capacity(n);
        let mut nnz = 0usize;
        row_ptr.push(0);
        for idx in 0..n {
            let mut mask = 1u8 << DIAG;
            if kind[idx] != NodeKind::Fixed {
                let ijk = node_ijk(idx, dims);
                for b in 0..3 {
                    if ijk[b] > 0 {
                        mask |= 1 << (2 * b);
                    }
                    if ijk[b] + 1 < dims[b] {
                        mask |= 1 << (2 * b + 1);
                    }
                }
            }
            row_mask.push(mask);
            nnz += mask.count_ones() as usize;
            row_ptr.push(nnz);
        }
        let row_ptr: Vec<u32> = row_ptr
            .iter()
            .map(|&r| u32::try_from(r))
            .collect::<Result<_, _>>()
            .map_err(|_| FluidError::BadParameter {
                what: "momentum matrix entries per face set",
                requirement: "at most 2³² (u32 indices)",
                value: nnz as f64,
            })?;
        Ok(Self {
            axis,
            dims,
            strides,
            n_axis,
            h,
            area,
            kind,
            boundary: boundary_table,
            cell_volume: vol,
            half_cell_volume: 0.5 * vol,
            cells,
            theta: vec![1.0; n],
            c: vec![0.0; n],
            a_sum: vec![0.0; n],
            base_rhs: vec![0.0; n],
            grad: vec![0.0; n],
            work: std::array::from_fn(|_| vec![0.0; n]),
            partials: Vec::new(),
            fresh: None,
            a_p: vec![1.0; n],
            row_ptr,
            values: vec![0.0; nnz],
            column_offsets: column_offsets(strides),
            row_mask,
            entry_flux: Vec::new(),
        })
    }

    fn len(&self) -> usize {
        self.kind.len()
    }

    /// θf, c, the old flux per area; fixed-node velocities. Returns the
    /// number of clamped nodes.
    fn prepare(
        &mut self,
        cv: &CouplingView<'_>,
        u: &mut [f64],
        phi: &mut [f64],
        min_theta: f64,
    ) -> usize {
        let mut clamped = 0;
        for idx in 0..self.len() {
            let om = self.omega(idx);
            let mut th = 1.0 - cv.particle_volume.at(idx) / om;
            if th < min_theta {
                th = min_theta;
                clamped += 1;
            }
            th = th.min(1.0);
            self.theta[idx] = th;
            self.c[idx] = (om - cv.pressure_volume.at(idx))
                .max(min_theta * om)
                .min(om);
            if self.kind[idx] == NodeKind::Fixed {
                let node = self.boundary.of(idx);
                let f = node.open;
                u[idx] = if f > 0.0 {
                    node.value / (self.area * f * th)
                } else {
                    0.0
                };
            }
            phi[idx] = self.open(idx) * th * u[idx];
        }
        clamped
    }

    /// Outward mass flux (kg/s) through the CV face of node `idx` (at
    /// `ijk`) of this set, whose axis is `A`, towards direction (`B`,
    /// `UPPER`); `None` for the CV face that is the boundary face itself
    /// (own axis at a boundary node). The axes are constants so that `ijk`
    /// stays in registers: indexed by a run-time axis it went through the
    /// stack on every entry, and the reload after the store stalled.
    #[inline(always)]
    fn cv_face_flux<const A: usize, const B: usize, const UPPER: bool>(
        &self,
        idx: usize,
        ijk: [usize; 3],
        rho: f64,
        geom: &Geometry,
        phi: &[Vec<f64>; 3],
    ) -> Option<f64> {
        let ia = ijk[A];
        let coef = self.cv_flux_coefficient::<A>(B, rho, geom);
        if B == A {
            let s = self.strides[A];
            let p = &phi[A];
            if UPPER {
                (ia < self.n_axis).then(|| coef * (p[idx] + p[idx + s]))
            } else {
                (ia > 0).then(|| -(coef * (p[idx - s] + p[idx])))
            }
        } else {
            let other_dims = geom.set_dims[B];
            let other = &phi[B];
            let mut sum = 0.0;
            let mut node = ijk;
            node[B] = if UPPER { ijk[B] + 1 } else { ijk[B] };
            if ia > 0 {
                node[A] = ia - 1;
                sum += other[lin(node, other_dims)];
            }
            if ia < self.n_axis {
                node[A] = ia;
                sum += other[lin(node, other_dims)];
            }
            let m = coef * sum;
            Some(if UPPER { m } else { -m })
        }
    }

    /// The factor (kg/m³ · m²) that turns the sum of the two volume fluxes
    /// (m/s) on the CV face of this set (axis `A`) normal to axis `b` into
    /// its mass flux: ρ · A/2 along the set's own axis (the mean of two
    /// node fluxes), ρ · (h_A h_c)/2 across (the other set's two nodes, each
    /// on half the face). The lower face's flux is its negative.
    #[inline(always)]
    fn cv_flux_coefficient<const A: usize>(&self, b: usize, rho: f64, geom: &Geometry) -> f64 {
        if b == A {
            rho * self.area * 0.5
        } else {
            rho * (0.5 * geom.spacing[A] * geom.spacing[3 - A - b])
        }
    }

    /// [`FaceSet::cv_face_flux`] towards the direction `dir` of a stored
    /// entry (2·axis + upper; not [`DIAG`]).
    #[inline(always)]
    fn cv_face_flux_towards<const A: usize>(
        &self,
        idx: usize,
        ijk: [usize; 3],
        dir: u8,
        rho: f64,
        geom: &Geometry,
        phi: &[Vec<f64>; 3],
    ) -> Option<f64> {
        match dir {
            0 => self.cv_face_flux::<A, 0, false>(idx, ijk, rho, geom, phi),
            1 => self.cv_face_flux::<A, 0, true>(idx, ijk, rho, geom, phi),
            2 => self.cv_face_flux::<A, 1, false>(idx, ijk, rho, geom, phi),
            3 => self.cv_face_flux::<A, 1, true>(idx, ijk, rho, geom, phi),
            4 => self.cv_face_flux::<A, 2, false>(idx, ijk, rho, geom, phi),
            _ => self.cv_face_flux::<A, 2, true>(idx, ijk, rho, geom, phi),
        }
    }
}

/// What a residual check leaves for the momentum solve that follows it
/// from the same u and p ([`FaceSet::residual`]).
#[derive(Debug, Clone, Copy)]
struct FreshResidual {
    /// The scale of the momentum terms (N).
    scale: f64,
    /// max |rhs − A u| over every node (N).
    max_residual: f64,
    /// max |rhs − A u| over the unknown nodes (N): the outer residual's
    /// numerator.
    max_unknown_residual: f64,
}

/// Grid geometry needed for the cross-set fluxes.
#[derive(Debug, Clone, Copy)]
struct Geometry {
    set_dims: [[usize; 3]; 3],
    spacing: [f64; 3],
}

/// What the momentum assembly of a face set takes: its particle sums, its
/// old velocity component (m/s), gravity along its axis (m/s²), the time
/// step (s), the fluid density (kg/m³), the grid geometry and the old
/// volume fluxes of all three sets (m/s).
#[derive(Clone, Copy)]
struct AssemblyTerms<'a> {
    cv: &'a CouplingView<'a>,
    u_old: &'a [f64],
    g: f64,
    dt: f64,
    rho: f64,
    geom: &'a Geometry,
    phi: &'a [Vec<f64>; 3],
}

/// The fluid solver: owns the grid topology, the assembled structures and
/// all scratch, so that [`FluidSolver::step`] does not allocate after the
/// first step (the `SparseCholesky` option excepted).
#[derive(Debug)]
pub struct FluidSolver {
    cells: [usize; 3],
    cell_volume: f64,
    props: FluidProperties,
    settings: FluidSettings,
    sets: [FaceSet; 3],
    /// Old fluid volume flux per face area f θf uⁿ (m/s), per face set.
    phi: [Vec<f64>; 3],
    geom: Geometry,
    pinned: bool,
    pressure: PressureSystem,
    /// Mixture volume flow out of every cell (m³/s); negated in place as
    /// the right-hand side of each pressure correction.
    div: Vec<f64>,
    /// Particle volume flow out of every cell at the end of the step (m³/s):
    /// the part of `div` the particle flux carries (drag-only velocity u*).
    particle_div: Vec<f64>,
    p_corr: Vec<f64>,
}

impl FluidSolver {
    /// Build the solver for `grid` with its `boundary` layout.
    pub fn new(
        grid: &Grid,
        boundary: &BoundaryLayout,
        props: FluidProperties,
        settings: FluidSettings,
    ) -> Result<Self, FluidError> {
        let bad = |what, requirement, value| FluidError::BadParameter {
            what,
            requirement,
            value,
        };
        if !(props.density.is_finite() && props.density > 0.0) {
            return Err(bad("fluid density", "positive and finite", props.density));
        }
        if !(0.0..=1.0).contains(&settings.convection_blend) {
            return Err(bad(
                "convection blend",
                "in [0, 1]",
                settings.convection_blend,
            ));
        }
        if !(settings.min_fluid_fraction > 0.0 && settings.min_fluid_fraction <= 1.0) {
            return Err(bad(
                "minimum fluid fraction",
                "in (0, 1]",
                settings.min_fluid_fraction,
            ));
        }
        for (what, c) in [
            ("momentum", settings.momentum),
            ("pressure", settings.pressure),
        ] {
            if !(c.relative_tolerance >= 0.0 && c.absolute_tolerance >= 0.0) {
                return Err(bad(what, "given non-negative tolerances", f64::NAN));
            }
        }
        if settings.outer_tolerance.is_nan() || settings.outer_tolerance < 0.0 {
            return Err(bad(
                "outer tolerance",
                "non-negative",
                settings.outer_tolerance,
            ));
        }
        let mut sets = [
            FaceSet::new(grid, boundary, 0)?,
            FaceSet::new(grid, boundary, 1)?,
            FaceSet::new(grid, boundary, 2)?,
        ];
        if settings.convection_blend > 0.0 {
            for set in &mut sets {
                set.entry_flux = vec![0.0; set.values.len()];
            }
        }
        let n = grid.cell_count();
        let pressure = PressureSystem::new(grid.cells(), settings.pressure_solver)?;
        let pinned = !sets.iter().any(|s| s.kind.contains(&NodeKind::Pressure));
        let phi = [
            vec![0.0; sets[0].len()],
            vec![0.0; sets[1].len()],
            vec![0.0; sets[2].len()],
        ];
        let geom = Geometry {
            set_dims: [sets[0].dims, sets[1].dims, sets[2].dims],
            spacing: grid.spacing(),
        };
        Ok(Self {
            phi,
            geom,
            cells: grid.cells(),
            cell_volume: grid.cell_volume(),
            props,
            settings,
            sets,
            pinned,
            pressure,
            div: vec![0.0; n],
            particle_div: vec![0.0; n],
            p_corr: vec![0.0; n],
        })
    }

    /// The settings in use.
    pub fn settings(&self) -> &FluidSettings {
        &self.settings
    }

    /// Whether the pressure level is pinned at cell 0 (no pressure boundary).
    pub fn is_pinned(&self) -> bool {
        self.pinned
    }

    /// The pressure system (operator of the last step, solver).
    pub fn pressure_system(&self) -> &PressureSystem {
        &self.pressure
    }

    /// Advance the fluid by `dt` (s) under `gravity` (m/s²) with the
    /// particle sums `coupling`. `state` holds the old velocity and pressure
    /// on entry (the pressure is the initial guess) and the new ones on
    /// exit. A solve that misses its tolerance is reported in
    /// [`StepReport::converged`], not as an error.
    pub fn step(
        &mut self,
        state: &mut FluidState,
        coupling: &Coupling,
        gravity: [f64; 3],
        dt: f64,
    ) -> Result<StepReport, FluidError> {
        self.check_inputs(state, gravity, dt)?;
        coupling.x.check("coupling.x", self.sets[0].dims)?;
        coupling.y.check("coupling.y", self.sets[1].dims)?;
        coupling.z.check("coupling.z", self.sets[2].dims)?;
        let views = [coupling.x.view(), coupling.y.view(), coupling.z.view()];
        self.step_with(state, views, gravity, dt)
    }

    /// [`FluidSolver::step`] with the sums in the node-by-node layout of
    /// [`PackedCoupling`], read in place; the same bits as `step` given
    /// the same sums.
    pub fn step_packed(
        &mut self,
        state: &mut FluidState,
        coupling: &PackedCoupling,
        gravity: [f64; 3],
        dt: f64,
    ) -> Result<StepReport, FluidError> {
        self.check_inputs(state, gravity, dt)?;
        const NAMES: [&str; 3] = ["coupling.x", "coupling.y", "coupling.z"];
        for (a, name) in NAMES.into_iter().enumerate() {
            coupling.check(a, name, self.sets[a].dims)?;
        }
        let views = [coupling.view(0), coupling.view(1), coupling.view(2)];
        self.step_with(state, views, gravity, dt)
    }

    /// The time step, gravity and state, checked before the sums.
    fn check_inputs(
        &self,
        state: &FluidState,
        gravity: [f64; 3],
        dt: f64,
    ) -> Result<(), FluidError> {
        if !(dt.is_finite() && dt > 0.0) {
            return Err(FluidError::BadParameter {
                what: "time step",
                requirement: "positive and finite",
                value: dt,
            });
        }
        if let Some(g) = gravity.iter().find(|g| !g.is_finite()) {
            return Err(FluidError::BadParameter {
                what: "gravity",
                requirement: "finite",
                value: *g,
            });
        }
        self.check_state(state)
    }

    /// The step of [`FluidSolver::step`] on checked inputs.
    fn step_with(
        &mut self,
        state: &mut FluidState,
        views: [CouplingView<'_>; 3],
        gravity: [f64; 3],
        dt: f64,
    ) -> Result<StepReport, FluidError> {
        let rho = self.props.density;
        let min_theta = self.settings.min_fluid_fraction;

        // θf, c, old fluxes: the three sets at once (each writes only its
        // own nodes, velocities and fluxes).
        let [set_x, set_y, set_z] = &mut self.sets;
        let [phi_x, phi_y, phi_z] = &mut self.phi;
        let velocity = &mut state.velocity;
        let (u_x, u_y, u_z) = (
            velocity.x.as_mut_slice(),
            velocity.y.as_mut_slice(),
            velocity.z.as_mut_slice(),
        );
        let clamped: usize = join3(
            || set_x.prepare(&views[0], u_x, phi_x, min_theta),
            || set_y.prepare(&views[1], u_y, phi_y, min_theta),
            || set_z.prepare(&views[2], u_z, phi_z, min_theta),
        )
        .iter()
        .sum();
        // Momentum coefficients (the three face sets at once: each writes
        // only its own rows) and the pressure operator.
        let (geom, phi, velocity) = (&self.geom, &self.phi, &state.velocity);
        each_set(&mut self.sets, |a, set| {
            let (u_old, _) = velocity.component(mppic_grid::Axis::ALL[a]);
            // The set's axis as a constant of the assembly.
            let assemble = match a {
                0 => FaceSet::assemble_momentum::<0>,
                1 => FaceSet::assemble_momentum::<1>,
                _ => FaceSet::assemble_momentum::<2>,
            };
            assemble(set, &views[a], u_old, gravity[a], dt, rho, geom, phi);
        });
        self.assemble_pressure(&views);
        let pressure_ok = self.pressure.prepare();

        let mut report = StepReport {
            outer_iterations: 0,
            momentum_iterations: [0; 3],
            pressure_iterations: 0,
            momentum_residual: f64::INFINITY,
            continuity_residual: f64::INFINITY,
            pressure_residual: f64::NAN,
            clamped_faces: clamped,
            converged: false,
        };
        // On two threads, a grid too small for rayon's parallel passes runs
        // the outer iterations on a team: the three components one after
        // another, each pass split between this thread and a spinning
        // helper, instead of the components side by side on rayon's
        // threads (three on two) with a wake-up per pass. Same bits.
        let on_team = rayon::current_num_threads() > 1
            && team_serves_solve(self.p_corr.len())
            && self.sets.iter().all(|set| set.a_p.len() < PAR_MIN);
        // Then the final continuity; the pressure gradient on every face.
        if on_team {
            with_team(|team| {
                self.outer_loop(Some(team), &views, state, pressure_ok, &mut report)?;
                self.divergences(Some(team), &views, state);
                Ok::<_, FluidError>(())
            })?;
        } else {
            self.outer_loop(None, &views, state, pressure_ok, &mut report)?;
            self.divergences(None, &views, state);
        }
        let scale = dt / self.cell_volume;
        report.continuity_residual = self.div.iter().fold(0.0f64, |m, d| m.max(d.abs())) * scale;
        // Every way out of the loop above ends with the outer residual, whose
        // pass left ∇p of the final pressure in each set's `grad`.
        each_set(&mut self.sets, |_, set| set.extrapolate_gradient());
        for a in 0..3 {
            let set = &self.sets[a];
            let (g, _) = state
                .pressure_gradient
                .component_mut(mppic_grid::Axis::ALL[a]);
            g.copy_from_slice(&set.grad);
        }
        Ok(report)
    }

    /// The outer iterations of [`FluidSolver::step_with`] after the
    /// assembly: momentum, pressure corrections and the outer residual,
    /// until it converges or the iteration cap; each component's passes
    /// split on `team` when one is given.
    fn outer_loop(
        &mut self,
        team: Option<&Team>,
        views: &[CouplingView<'_>; 3],
        state: &mut FluidState,
        pressure_ok: bool,
        report: &mut StepReport,
    ) -> Result<(), FluidError> {
        let mut all_solves_ok = pressure_ok;
        let blend = self.settings.convection_blend;
        // ‖b‖ of the first pressure correction: every later correction is
        // solved to the divergence the first one may leave (relative
        // tolerance × this), not to its own, smaller, right-hand side.
        let mut first_rhs_norm = f64::NAN;
        for outer in 1..=self.settings.outer_iterations.max(1) {
            report.outer_iterations = outer;
            // Momentum with the current pressure → u*, the three components
            // at once (independent systems).
            let momentum_control = &self.settings.momentum;
            let pressure = state.pressure.as_slice();
            let solved = each_component(team, &mut self.sets, &mut state.velocity, |set, u| {
                // After the first outer iteration the last residual check
                // already built ∇p and the residual for this u and p.
                let fresh = match set.fresh {
                    Some(fresh) => fresh,
                    None => set.residual(team, pressure, u, blend),
                };
                set.solve_momentum(team, u, fresh, momentum_control)
            });
            for (a, (it, ok)) in solved.into_iter().enumerate() {
                report.momentum_iterations[a] += it;
                all_solves_ok &= ok;
            }
            // Continuity of the mixture volume → pressure correction.
            let mut outcome = self.correct_pressure(team, views, state, &mut first_rhs_norm);
            report.pressure_iterations += outcome.iterations;
            let mut corrections_converged = outcome.converged;
            if outcome.residual.is_finite()
                && self.settings.velocity_correction == VelocityCorrection::NeighbourCorrector
            {
                // PISO's second corrector: the neighbour part of the
                // velocity correction, then continuity again, whose particle
                // flows must see the corrected pressure's gradient.
                let (p_corr, pressure) = (&self.p_corr, state.pressure.as_slice());
                each_component(team, &mut self.sets, &mut state.velocity, |set, u| {
                    set.pressure_gradient(team, pressure);
                    set.add_neighbour_correction(team, u, p_corr)
                });
                outcome = self.correct_pressure(team, views, state, &mut first_rhs_norm);
                report.pressure_iterations += outcome.iterations;
                corrections_converged &= outcome.converged;
            }
            report.pressure_residual = if first_rhs_norm > 0.0 {
                outcome.residual / first_rhs_norm
            } else {
                0.0
            };
            let pressure_converged = corrections_converged && pressure_ok;
            if !outcome.residual.is_finite() {
                return Err(FluidError::Diverged { outer });
            }
            // Outer residual with the corrected fields.
            let mut num = 0.0f64;
            let mut den = 0.0f64;
            let pressure = state.pressure.as_slice();
            let residuals = each_component(team, &mut self.sets, &mut state.velocity, |set, u| {
                set.residual(team, pressure, u, blend)
            });
            for fresh in residuals {
                num = num.max(fresh.max_unknown_residual);
                den = den.max(fresh.scale);
            }
            report.momentum_residual = if den > 0.0 { num / den } else { 0.0 };
            if !report.momentum_residual.is_finite() {
                return Err(FluidError::Diverged { outer });
            }
            if report.momentum_residual <= self.settings.outer_tolerance && pressure_converged {
                report.converged = all_solves_ok;
                break;
            }
            if outer == self.settings.outer_iterations.max(1) {
                report.converged = false;
            }
        }
        Ok(())
    }

    /// One pressure correction: p' from the continuity of the mixture
    /// volume at the current velocities (the 7-point operator of
    /// `docs/pressure-equation.md`), then u −= d ∇p' on every face set and
    /// p += p'. Leaves p' in `p_corr`.
    fn correct_pressure(
        &mut self,
        team: Option<&Team>,
        views: &[CouplingView<'_>; 3],
        state: &mut FluidState,
        first_rhs_norm: &mut f64,
    ) -> SolveOutcome {
        self.divergence(team, views, state);
        // The right-hand side −div, formed in `div` itself: nothing reads
        // the divergence again before the next `divergence` rewrites it.
        for d in self.div.iter_mut() {
            *d = -*d;
        }
        self.p_corr.fill(0.0);
        let control = correction_control(&self.settings.pressure, &self.div, first_rhs_norm);
        let outcome = self
            .pressure
            .solve_on(team, &self.div, &mut self.p_corr, &control);
        if outcome.residual.is_finite() {
            let p_corr = &self.p_corr;
            each_component(team, &mut self.sets, &mut state.velocity, |set, u| {
                set.correct(team, u, p_corr)
            });
            for (p, dp) in state.pressure.as_mut_slice().iter_mut().zip(&self.p_corr) {
                *p += dp;
            }
        }
        outcome
    }

    fn check_state(&self, state: &FluidState) -> Result<(), FluidError> {
        let cells = self.cells;
        if state.pressure.dims() != cells {
            return Err(FluidError::Shape {
                what: "state.pressure",
                expected: cells,
                got: state.pressure.dims(),
            });
        }
        if let Some(at) = state.pressure.first_non_finite() {
            return Err(FluidError::NonFinite {
                what: "state",
                field: "pressure",
                at,
            });
        }
        for a in 0..3 {
            let ax = mppic_grid::Axis::ALL[a];
            let (u, dims) = state.velocity.component(ax);
            if dims != self.sets[a].dims {
                return Err(FluidError::Shape {
                    what: "state.velocity",
                    expected: self.sets[a].dims,
                    got: dims,
                });
            }
            if let Some(i) = u.iter().position(|v| !v.is_finite()) {
                return Err(FluidError::NonFinite {
                    what: "state",
                    field: "velocity",
                    at: node_ijk(i, dims),
                });
            }
            let (_, gd) = state.pressure_gradient.component(ax);
            if gd != self.sets[a].dims {
                return Err(FluidError::Shape {
                    what: "state.pressure_gradient",
                    expected: self.sets[a].dims,
                    got: gd,
                });
            }
        }
        Ok(())
    }

    /// The assembled momentum matrix of face set `axis` (0 = x, 1 = y,
    /// 2 = z) of the last step: rows of fixed nodes are identity rows. A
    /// copy, built as a faer matrix on each call (the solver keeps its own
    /// compressed rows); for inspection and tests, not for a hot loop.
    pub fn momentum_matrix(&self, axis: usize) -> SparseRowMat<u32, f64> {
        let set = &self.sets[axis];
        let n = set.len();
        let offsets = set.column_offsets;
        let columns = (0..n)
            .flat_map(|row| {
                let (s, e) = (set.row_ptr[row] as usize, set.row_ptr[row + 1] as usize);
                debug_assert_eq!(e - s, set.row_mask[row].count_ones() as usize);
                row_dirs(set.row_mask[row])[..e - s]
                    .iter()
                    .map(move |&dir| column(&offsets, row, dir) as u32)
            })
            .collect();
        let symbolic = SymbolicSparseRowMat::new_checked(n, n, set.row_ptr.clone(), None, columns);
        SparseRowMat::new(symbolic, set.values.clone())
    }

    /// Mixture volume flow out of every cell (m³/s) into `self.div`, with
    /// the current velocities and the gradients stored in the sets.
    fn divergence(
        &mut self,
        team: Option<&Team>,
        views: &[CouplingView<'_>; 3],
        state: &FluidState,
    ) {
        outflow(team, &self.sets, views, state, [&mut self.div]);
    }

    /// [`FluidSolver::divergence`], and the particle volume flow out of
    /// every cell (m³/s) into `self.particle_div`, in one pass over the
    /// faces: the particle part of the face flux of
    /// `../shared/FORMULATION.md`, q + δ u_f − e ∇p, with the current
    /// velocities and gradients ([`FaceSet::flows`]).
    fn divergences(
        &mut self,
        team: Option<&Team>,
        views: &[CouplingView<'_>; 3],
        state: &FluidState,
    ) {
        outflow(
            team,
            &self.sets,
            views,
            state,
            [&mut self.div, &mut self.particle_div],
        );
    }

    /// The particle volume flow out of every cell (m³/s) that the last
    /// step's pressure equation assumed: parcels moving with the drag-only
    /// velocity u* of Eq. (28). The particle stress, the limiter and the
    /// contact reactions then move them differently; comparing this with
    /// the change of the mapped θp measures that mismatch.
    pub fn particle_outflow(&self) -> &[f64] {
        &self.particle_div
    }

    /// Face coefficients K_ζ/h of the 7-point pressure-correction operator.
    /// Cell plane by cell plane (rayon's jobs on a grid of [`PAR_MIN`]
    /// cells or more): each plane's coefficients come from the face nodes
    /// whose cells lie in it, and each cell takes its boundary terms in the
    /// order of a pass over the sets' nodes (x, y, then z, each in node
    /// order), so the operator is the same bits on any path.
    fn assemble_pressure(&mut self, views: &[CouplingView<'_>; 3]) {
        let op = &mut self.pressure.op;
        let [nx, ny, _] = op.dims;
        let plane = nx * ny;
        let parallel = op.len() >= PAR_MIN && rayon::current_num_threads() > 1;
        let sets = &self.sets;
        let fill = |k: usize, [cx, cy, cz, diag]: [&mut [f64]; 4]| {
            for v in [&mut *cx, &mut *cy, &mut *cz, &mut *diag] {
                v.fill(0.0);
            }
            let cells = k * plane..(k + 1) * plane;
            for (a, (set, cv)) in sets.iter().zip(views).enumerate() {
                // This plane's nodes of the set: one node plane of the x
                // and y sets; the z set's planes k and k + 1, below and
                // above it.
                let [dx, dy, _] = set.dims;
                let nodes = match a {
                    2 => k * dx * dy..(k + 2) * dx * dy,
                    _ => k * dx * dy..(k + 1) * dx * dy,
                };
                let inv_h = 1.0 / set.h;
                for idx in nodes {
                    let kind = set.kind[idx];
                    if kind == NodeKind::Fixed {
                        continue;
                    }
                    // The cell this node writes: an interior node its
                    // coupling of the cell below, a boundary node its
                    // cell's diagonal. The z nodes of this plane's lower
                    // face belong to the plane below: skipped before any
                    // arithmetic.
                    let [lo, up] = set.cells[idx];
                    let (lo, up) = (lo as usize, up as usize);
                    let interior = kind == NodeKind::Interior;
                    let cell = if interior || lo != NO_CELL as usize {
                        lo
                    } else {
                        up
                    };
                    if !cells.contains(&cell) {
                        continue;
                    }
                    let conductance = (set.area * set.open(idx) * set.theta[idx]
                        + cv.flux_drag.at(idx) * inv_h)
                        * set.d(idx)
                        + cv.flux_pressure.at(idx) * inv_h;
                    let coeff = conductance * inv_h;
                    if interior {
                        let c = match a {
                            0 => &mut *cx,
                            1 => &mut *cy,
                            _ => &mut *cz,
                        };
                        c[cell - cells.start] = coeff;
                    } else {
                        diag[cell - cells.start] += 2.0 * coeff;
                    }
                }
            }
        };
        if plane > 0 {
            let crate::Stencil {
                cx, cy, cz, diag, ..
            } = &mut *op;
            if parallel {
                cx.par_chunks_mut(plane)
                    .zip(cy.par_chunks_mut(plane))
                    .zip(cz.par_chunks_mut(plane))
                    .zip(diag.par_chunks_mut(plane))
                    .enumerate()
                    .for_each(|(k, (((x, y), z), d))| fill(k, [x, y, z, d]));
            } else {
                for (k, (((x, y), z), d)) in cx
                    .chunks_mut(plane)
                    .zip(cy.chunks_mut(plane))
                    .zip(cz.chunks_mut(plane))
                    .zip(diag.chunks_mut(plane))
                    .enumerate()
                {
                    fill(k, [x, y, z, d]);
                }
            }
        }
        op.add_couplings_to_diagonal_on(parallel);
        if self.pinned {
            // Dirichlet tie of the correction at cell 0: with a compatible
            // right-hand side (Σ = 0) it forces p'_0 = 0 exactly.
            let tie = if op.diag[0] > 0.0 { op.diag[0] } else { 1.0 };
            op.diag[0] += tie;
        }
    }
}

/// The share of the first correction's allowed divergence that a later
/// correction may leave (see [`correction_control`]): a tenth, so the
/// divergence left over the whole outer loop stays within the first's.
const LATER_CORRECTION_SHARE: f64 = 0.1;

/// Runs `work` on the three face sets, each with its velocity component,
/// the three at once on rayon's threads, or one after another when the
/// outer loop runs on a `team` (whose passes `work` splits): the momentum
/// systems of x, y and z share nothing they write, and each runs its own
/// work in order, so the results are the same bits for any thread count.
/// Results come back in axis order.
fn each_component<R: Send>(
    team: Option<&Team>,
    sets: &mut [FaceSet; 3],
    velocity: &mut mppic_grid::FaceFields,
    work: impl Fn(&mut FaceSet, &mut [f64]) -> R + Sync,
) -> [R; 3] {
    let [set_x, set_y, set_z] = sets;
    let (u_x, u_y, u_z) = (
        velocity.x.as_mut_slice(),
        velocity.y.as_mut_slice(),
        velocity.z.as_mut_slice(),
    );
    if team.is_some() {
        // The team's helper spins for the passes of each component (whose
        // work gets the team), so the components run one after another.
        return [work(set_x, u_x), work(set_y, u_y), work(set_z, u_z)];
    }
    join3(
        || work(set_x, u_x),
        || work(set_y, u_y),
        || work(set_z, u_z),
    )
}

/// Runs `work` on the three face sets at once on rayon's threads, with
/// each set's axis index; as in [`each_component`], every set runs its own
/// work in order, so the results do not depend on the thread count.
fn each_set<R: Send>(
    sets: &mut [FaceSet; 3],
    work: impl Fn(usize, &mut FaceSet) -> R + Sync,
) -> [R; 3] {
    let [set_x, set_y, set_z] = sets;
    join3(|| work(0, set_x), || work(1, set_y), || work(2, set_z))
}

/// Three closures at once on rayon's threads, their results in order.
fn join3<R: Send>(
    x: impl FnOnce() -> R + Send,
    y: impl FnOnce() -> R + Send,
    z: impl FnOnce() -> R + Send,
) -> [R; 3] {
    let ((r_x, r_y), r_z) = rayon::join(|| rayon::join(x, y), z);
    [r_x, r_y, r_z]
}

/// The controls of one pressure-correction solve in the outer loop.
///
/// The first correction of a step (`first_rhs_norm` still NaN, set here to
/// ‖b‖₂) is solved to `pressure` as given. A later correction's right-hand
/// side is the divergence the momentum re-solve left, already far smaller,
/// and solving it to the same *relative* tolerance would leave a divergence
/// orders of magnitude below what the first solve was allowed; so it stops
/// at a tenth of the first correction's absolute level,
/// 0.1 · relative_tolerance · ‖b₁‖₂ (or `pressure`'s own absolute
/// tolerance, if larger). Each
/// correction still meets that level, so what the step converges to is held
/// to the same continuity bound, while the later solves take a few
/// iterations instead of the full count.
fn correction_control(
    pressure: &crate::SolverControl,
    rhs: &[f64],
    first_rhs_norm: &mut f64,
) -> crate::SolverControl {
    if first_rhs_norm.is_nan() {
        *first_rhs_norm = rhs.iter().map(|b| b * b).sum::<f64>().sqrt();
        return *pressure;
    }
    crate::SolverControl {
        absolute_tolerance: pressure
            .absolute_tolerance
            .max(LATER_CORRECTION_SHARE * pressure.relative_tolerance * *first_rhs_norm),
        ..*pressure
    }
}

/// Volume flows out of every cell (m³/s) into `outs`: the first `N` of
/// [`FaceSet::flows`] (the mixture's, then the particles') through each
/// node of the three face sets (along +axis), out of the cell below the
/// node and into the cell above it. On a `team` that serves the grid, the
/// lower and the upper half of the cell planes are two jobs; on a grid of
/// [`PAR_MIN`] cells or more, groups of planes are rayon's jobs. Each
/// cell's sum is the one-thread pass's on every path: it takes the same
/// six flows, set by set in node order.
fn outflow<const N: usize>(
    team: Option<&Team>,
    sets: &[FaceSet; 3],
    views: &[CouplingView<'_>; 3],
    state: &FluidState,
    outs: [&mut [f64]; N],
) {
    // Cells per plane and planes, from the x set's nodes (nx + 1, ny, nz).
    let [_, ny, nz] = sets[0].dims;
    let plane = sets[1].dims[0] * ny;
    let cells = plane * nz;
    assert!(
        outs.iter().all(|out| out.len() == cells),
        "outflow: one value per cell"
    );
    match team_for(team, cells) {
        Some(team) if nz >= 2 => {
            let (lower, upper) = split_planes(outs, nz / 2 * plane);
            team.join(
                || outflow_planes(sets, views, state, lower, plane, 0..nz / 2),
                || outflow_planes(sets, views, state, upper, plane, nz / 2..nz),
            );
        }
        _ if cells >= PAR_MIN && rayon::current_num_threads() > 1 => {
            let grain = OUTFLOW_JOB_CELLS.div_ceil(plane).max(1);
            outflow_in_groups(sets, views, state, outs, plane, 0..nz, grain);
        }
        _ => outflow_planes(sets, views, state, outs, plane, 0..nz),
    }
}

/// The fewest cells in one rayon job of [`outflow`] (problem B's
/// 40 × 40 × 80 grid makes 16 jobs of 5 planes).
const OUTFLOW_JOB_CELLS: usize = 8192;

/// Each of `outs` split after its first `at` values.
fn split_planes<const N: usize>(
    outs: [&mut [f64]; N],
    at: usize,
) -> ([&mut [f64]; N], [&mut [f64]; N]) {
    let mut lower = outs;
    let upper: [&mut [f64]; N] = std::array::from_fn(|q| {
        let (lo, up) = std::mem::take(&mut lower[q]).split_at_mut(at);
        lower[q] = lo;
        up
    });
    (lower, upper)
}

/// [`outflow_planes`] of the cell planes `planes`, halved by
/// `rayon::join` down to groups of at most `grain` planes.
fn outflow_in_groups<const N: usize>(
    sets: &[FaceSet; 3],
    views: &[CouplingView<'_>; 3],
    state: &FluidState,
    outs: [&mut [f64]; N],
    plane: usize,
    planes: std::ops::Range<usize>,
    grain: usize,
) {
    if planes.len() <= grain {
        outflow_planes(sets, views, state, outs, plane, planes);
        return;
    }
    let mid = planes.start + planes.len() / 2;
    let (lower, upper) = split_planes(outs, (mid - planes.start) * plane);
    rayon::join(
        || outflow_in_groups(sets, views, state, lower, plane, planes.start..mid, grain),
        || outflow_in_groups(sets, views, state, upper, plane, mid..planes.end, grain),
    );
}

/// [`outflow`] into the cells of the cell planes `planes` (`plane` cells
/// each), whose values `outs` hold: the nodes of those planes of the x and
/// y sets, and of the z set those of node planes `planes.start ..=
/// planes.end` (the lowest and the highest of these also face a cell
/// outside `planes`, which they leave alone).
///
/// Every node's flow is taken once and goes out of the cell below it and
/// into the cell above, set by set: each cell gets, in this order, −(x
/// flow in) + (x flow out), then the same along y and z, as a pass over
/// the nodes in storage order gives. The loops know each node's cells from
/// its place in the grid. Along x, each row's flow through the face
/// between two cells is carried from one cell to the next.
fn outflow_planes<const N: usize>(
    sets: &[FaceSet; 3],
    views: &[CouplingView<'_>; 3],
    state: &FluidState,
    mut outs: [&mut [f64]; N],
    plane: usize,
    planes: std::ops::Range<usize>,
) {
    // The first N flows of a node; `interior` when it is known to be
    // `Interior` (off both ends of its line along the set's axis).
    #[inline(always)]
    fn flow<const N: usize>(
        set: &FaceSet,
        idx: usize,
        u: f64,
        cv: &CouplingView<'_>,
        inv_h: f64,
        interior: bool,
    ) -> [f64; N] {
        let flows = if interior {
            set.interior_flows(idx, u, cv, inv_h)
        } else {
            set.flows(idx, u, cv, inv_h)
        };
        std::array::from_fn(|q| flows[q])
    }
    // Cells per row and rows per plane (the y set has nx nodes per row,
    // the x set ny rows per plane).
    let (nx, ny) = (sets[1].dims[0], sets[0].dims[1]);
    debug_assert_eq!(plane, nx * ny, "outflow: a cell plane is nx × ny");
    let first = planes.start * plane;
    for out in outs.iter() {
        assert_eq!(
            out.len(),
            planes.len() * plane,
            "outflow: one value per cell"
        );
    }
    let velocity = |a: usize| state.velocity.component(mppic_grid::Axis::ALL[a]).0;
    // x: node i of a row is the low face of cell i and the high face of
    // cell i − 1; the first and the last face one cell each.
    {
        let (set, cv, u) = (&sets[0], &views[0], velocity(0));
        let inv_h = 1.0 / set.h;
        for k in planes.clone() {
            for j in 0..ny {
                let node = (nx + 1) * (j + ny * k);
                let cell = nx * (j + ny * k) - first;
                let mut inflow = flow::<N>(set, node, u[node], cv, inv_h, false);
                let mut rows = outs.each_mut().map(|out| &mut out[cell..cell + nx]);
                // Faces 1 ..= nx − 1 are interior, the last one is not.
                set.interior_flows_run(node + 1, nx - 1, u, cv, inv_h, |i, q| {
                    let outflow: [f64; N] = std::array::from_fn(|n| q[n]);
                    for (row, (q_in, q_out)) in rows.iter_mut().zip(inflow.iter().zip(&outflow)) {
                        row[i] = (0.0 - q_in) + q_out;
                    }
                    inflow = outflow;
                });
                let last = node + nx;
                let outflow = flow::<N>(set, last, u[last], cv, inv_h, false);
                for (row, (q_in, q_out)) in rows.iter_mut().zip(inflow.iter().zip(&outflow)) {
                    row[nx - 1] = (0.0 - q_in) + q_out;
                }
            }
        }
    }
    // y: node row jj of a plane is the low face of cell row jj and the
    // high face of row jj − 1.
    {
        let (set, cv, u) = (&sets[1], &views[1], velocity(1));
        let inv_h = 1.0 / set.h;
        for k in planes.clone() {
            for jj in 0..=ny {
                let node = nx * (jj + (ny + 1) * k);
                if jj > 0 && jj < ny {
                    // An interior row of nodes: the high faces of cell row
                    // jj − 1 and the low faces of row jj.
                    let row = nx * (jj + ny * k) - first;
                    let mut rows = outs
                        .each_mut()
                        .map(|out| out[row - nx..row + nx].split_at_mut(nx));
                    set.interior_flows_run(node, nx, u, cv, inv_h, |i, q| {
                        for ((below, above), q) in rows.iter_mut().zip(q) {
                            below[i] += q;
                            above[i] -= q;
                        }
                    });
                    continue;
                }
                for i in 0..nx {
                    let idx = node + i;
                    let q = flow::<N>(set, idx, u[idx], cv, inv_h, false);
                    let cell = i + nx * (jj + ny * k);
                    for (out, q) in outs.iter_mut().zip(q) {
                        if jj > 0 {
                            out[cell - nx - first] += q;
                        }
                        if jj < ny {
                            out[cell - first] -= q;
                        }
                    }
                }
            }
        }
    }
    // z: node plane kk is the low face of cell plane kk and the high face
    // of plane kk − 1, each where it lies in `planes`.
    let (set, cv, u) = (&sets[2], &views[2], velocity(2));
    let inv_h = 1.0 / set.h;
    for kk in planes.start..=planes.end {
        let (below, above) = (kk > planes.start, kk < planes.end);
        let interior = kk > 0 && kk < set.n_axis;
        if interior && below && above {
            // The high faces of cell plane kk − 1 and the low faces of kk.
            let at = plane * kk - first;
            let mut planes = outs
                .each_mut()
                .map(|out| out[at - plane..at + plane].split_at_mut(plane));
            set.interior_flows_run(plane * kk, plane, u, cv, inv_h, |c, q| {
                for ((below, above), q) in planes.iter_mut().zip(q) {
                    below[c] += q;
                    above[c] -= q;
                }
            });
            continue;
        }
        for c in 0..plane {
            let idx = c + plane * kk;
            let q = flow::<N>(set, idx, u[idx], cv, inv_h, interior);
            for (out, q) in outs.iter_mut().zip(q) {
                if below {
                    out[idx - plane - first] += q;
                }
                if above {
                    out[idx - first] -= q;
                }
            }
        }
    }
}

/// (q + δ u − e ∇p)/h (m³/s): the particle volume flow through a face node
/// from its explicit, drag and pressure flux sums [q, δ, e], its velocity
/// `u` and ∇p there.
#[inline(always)]
fn particle_flow_of([explicit, drag, pressure]: [f64; 3], u: f64, grad: f64, inv_h: f64) -> f64 {
    (explicit + drag * u - pressure * grad) * inv_h
}

impl FaceSet {
    /// The mixture and the particle volume flows (m³/s) along +axis through
    /// node `idx`. Fixed faces (walls, velocity inlets) carry their fixed
    /// flow and no particle flux.
    #[inline(always)]
    fn flows(&self, idx: usize, u: f64, cv: &CouplingView<'_>, inv_h: f64) -> [f64; 2] {
        match self.kind[idx] {
            NodeKind::Fixed => [self.boundary.of(idx).value, 0.0],
            _ => {
                let particle = self.particle_flow(idx, u, cv, inv_h);
                [
                    self.area * self.open(idx) * self.theta[idx] * u + particle,
                    particle,
                ]
            }
        }
    }

    /// [`FaceSet::flows`] of an `Interior` node, without looking up its
    /// kind and open fraction: fully open, so its mixture flow is
    /// `area · 1 · θf · u + particle`, the same bits as `area · θf · u +
    /// particle` (a product by 1 is exact).
    #[inline(always)]
    fn interior_flows(&self, idx: usize, u: f64, cv: &CouplingView<'_>, inv_h: f64) -> [f64; 2] {
        debug_assert_eq!(self.kind[idx], NodeKind::Interior);
        let particle = self.particle_flow(idx, u, cv, inv_h);
        [self.area * self.theta[idx] * u + particle, particle]
    }

    /// [`FaceSet::interior_flows`] of the `len` nodes from `first`, all
    /// `Interior`, handed to `each(t, flows)` in order: the same
    /// expressions, on the run's values read in order rather than node by
    /// node.
    #[inline(always)]
    fn interior_flows_run(
        &self,
        first: usize,
        len: usize,
        u: &[f64],
        cv: &CouplingView<'_>,
        inv_h: f64,
        mut each: impl FnMut(usize, [f64; 2]),
    ) {
        let run = first..first + len;
        let (theta, grad, u) = (&self.theta[run.clone()], &self.grad[run.clone()], &u[run]);
        let sums = cv
            .flux_explicit
            .run(first, len)
            .zip(cv.flux_drag.run(first, len))
            .zip(cv.flux_pressure.run(first, len));
        for (t, ((explicit, drag), pressure)) in sums.enumerate() {
            debug_assert_eq!(self.kind[first + t], NodeKind::Interior);
            let particle = particle_flow_of([explicit, drag, pressure], u[t], grad[t], inv_h);
            each(t, [self.area * theta[t] * u[t] + particle, particle]);
        }
    }

    /// The particle part of [`FaceSet::flows`] at a non-fixed node
    /// (m³/s): (q + δ u − e ∇p)/h with the sums of the coupling.
    #[inline]
    fn particle_flow(&self, idx: usize, u: f64, cv: &CouplingView<'_>, inv_h: f64) -> f64 {
        let sums = [&cv.flux_explicit, &cv.flux_drag, &cv.flux_pressure].map(|f| f.at(idx));
        particle_flow_of(sums, u, self.grad[idx], inv_h)
    }

    /// Matrix values, a_P, d and the pressure-free right-hand side
    /// (Eq. 44 with Eqs. 45, 48, 50) of the set of axis `A`.
    #[allow(clippy::too_many_arguments)]
    fn assemble_momentum<const A: usize>(
        &mut self,
        cv: &CouplingView<'_>,
        u_old: &[f64],
        g: f64,
        dt: f64,
        rho: f64,
        geom: &Geometry,
        phi: &[Vec<f64>; 3],
    ) {
        debug_assert_eq!(self.axis, A, "momentum assembly: the set's axis");
        self.fresh = None;
        let dims = self.dims;
        let terms = AssemblyTerms {
            cv,
            u_old,
            g,
            dt,
            rho,
            geom,
            phi,
        };
        // Rows in storage order, each node's (i, j, k) from the loops rather
        // than divided out of the index; the inner nodes of a row (as
        // [`FaceSet::for_row_runs`] finds them) on their own path, the same
        // arithmetic in the same order.
        let [d0, d1, d2] = dims;
        for k in 0..d2 {
            for j in 0..d1 {
                let row = d0 * (j + d1 * k);
                if is_inner_row(dims, j, k) {
                    self.assemble_node::<A>(&terms, row, [0, j, k]);
                    self.assemble_inner_run::<A>(&terms, row + 1..row + d0 - 1, [j, k]);
                    let last = d0 - 1;
                    self.assemble_node::<A>(&terms, row + last, [last, j, k]);
                } else {
                    for i in 0..d0 {
                        self.assemble_node::<A>(&terms, row + i, [i, j, k]);
                    }
                }
            }
        }
    }

    /// [`FaceSet::assemble_momentum`] of node `idx` at `ijk`, any node.
    #[inline(always)]
    fn assemble_node<const A: usize>(
        &mut self,
        terms: &AssemblyTerms<'_>,
        idx: usize,
        ijk: [usize; 3],
    ) {
        let AssemblyTerms {
            cv,
            u_old,
            g,
            dt,
            rho,
            geom,
            phi,
        } = *terms;
        let dims = self.dims;
        let start = self.row_ptr[idx] as usize;
        let end = self.row_ptr[idx + 1] as usize;
        if self.kind[idx] == NodeKind::Fixed {
            self.values[start] = 1.0;
            self.a_p[idx] = 1.0;
            self.a_sum[idx] = 1.0;
            self.base_rhs[idx] = 0.0;
            return;
        }
        let th = self.theta[idx];
        let om = self.omega(idx);
        let inertia = rho * th * om / dt;
        // Diagonal: inertia + implicit drag (Eq. 50). A molecular
        // viscosity would add its face conductances here and to the
        // neighbours below.
        let mut a_p = inertia + cv.drag.at(idx);
        let mut a_nb_sum = 0.0;
        let mut diag_pos = start;
        // One neighbour entry at `pos` with the CV face flux `m`.
        macro_rules! neighbour {
            ($pos:expr, $m:expr) => {{
                let (pos, m): (usize, Option<f64>) = ($pos, $m);
                let m = m.unwrap_or(0.0);
                // Upwind (Eq. 45): an inflow face couples to the
                // neighbour.
                let a_nb = (-m).max(0.0);
                a_p += a_nb;
                a_nb_sum += a_nb;
                self.values[pos] = -a_nb;
                if let Some(flux) = self.entry_flux.get_mut(pos) {
                    *flux = m.abs();
                }
            }};
        }
        if end - start == 7 {
            // A full row (an interior node: every neighbour in the set,
            // no boundary along any axis): the entries in `ROW_ORDER`
            // written out, so that each face's axes are constants, as
            // the loop below would visit them.
            macro_rules! flux {
                ($b:literal, $upper:literal) => {
                    self.cv_face_flux::<A, $b, $upper>(idx, ijk, rho, geom, phi)
                };
            }
            neighbour!(start, flux!(2, false));
            neighbour!(start + 1, flux!(1, false));
            neighbour!(start + 2, flux!(0, false));
            diag_pos = start + 3;
            neighbour!(start + 4, flux!(0, true));
            neighbour!(start + 5, flux!(1, true));
            neighbour!(start + 6, flux!(2, true));
        } else {
            for (pos, &dir) in (start..end).zip(row_dirs(self.row_mask[idx])) {
                if dir == DIAG {
                    diag_pos = pos;
                    continue;
                }
                neighbour!(
                    pos,
                    self.cv_face_flux_towards::<A>(idx, ijk, dir, rho, geom, phi)
                );
            }
        }
        // Cross-axis CV faces on the domain boundary: inflow brings zero
        // tangential momentum.
        for b in 0..3 {
            if b == A {
                continue;
            }
            if ijk[b] + 1 == dims[b] {
                if let Some(m) =
                    self.cv_face_flux_towards::<A>(idx, ijk, 2 * b as u8 + 1, rho, geom, phi)
                {
                    a_p += (-m).max(0.0);
                }
            }
            if ijk[b] == 0 {
                if let Some(m) =
                    self.cv_face_flux_towards::<A>(idx, ijk, 2 * b as u8, rho, geom, phi)
                {
                    a_p += (-m).max(0.0);
                }
            }
        }
        // A pressure inlet is fed from a reservoir at rest: fluid that
        // enters brings no momentum (upwind with zero outside velocity),
        // so the steady inflow speed is bounded by Δp = ρ θf u² (a sudden
        // expansion from the reservoir) instead of accelerating without
        // bound. Pressure openings keep the zero-gradient outside
        // velocity (a static ambient pressure).
        if self.kind[idx] == NodeKind::Pressure {
            // ijk is at hand: no second conversion from idx.
            let node = self.boundary.at(ijk);
            if node.reservoir {
                let outward = if ijk[A] == 0 { -1.0 } else { 1.0 };
                let inflow = -outward * u_old[idx];
                if inflow > 0.0 {
                    a_p += rho * th * self.area * node.open * inflow;
                }
            }
        }
        self.values[diag_pos] = a_p;
        self.a_p[idx] = a_p;
        let s = a_p - a_nb_sum;
        self.a_sum[idx] = s;
        self.base_rhs[idx] = inertia * u_old[idx] + cv.source.at(idx) + rho * th * om * g;
    }

    /// [`FaceSet::assemble_node`] of the inner nodes `run` of row (`j`,
    /// `k`) ([`FaceSet::for_row_runs`]): `Interior`, with all seven entries stored one
    /// row after another and every CV face inside the box, so no boundary
    /// term. The same operations in the same order (the same bits), on
    /// slices that start at the run: the neighbours' fluxes step by one
    /// node along the row, as the nodes do, instead of being indexed from
    /// (i, j, k) node by node.
    #[inline(always)]
    fn assemble_inner_run<const A: usize>(
        &mut self,
        terms: &AssemblyTerms<'_>,
        run: std::ops::Range<usize>,
        [j, k]: [usize; 2],
    ) {
        let AssemblyTerms {
            cv,
            u_old,
            g,
            dt,
            rho,
            geom,
            phi,
        } = *terms;
        let (first, len) = (run.start, run.len());
        let ijk = [first - self.dims[0] * (j + self.dims[1] * k), j, k];
        // Along the set's own axis: its own fluxes, half a node each way.
        let s = self.strides[A];
        let own = &phi[A];
        let (own_lo, own_here, own_hi) = (
            &own[first - s..first - s + len],
            &own[first..first + len],
            &own[first + s..first + s + len],
        );
        let own_coef = self.cv_flux_coefficient::<A>(A, rho, geom);
        // Across: the other set's fluxes on the CV face's two halves (its
        // nodes at A-index ia − 1 and ia), below and above along B.
        let empty: &[f64] = &[];
        let mut across = [[(empty, empty); 2]; 3];
        let mut cross_coef = [0.0; 3];
        for b in (0..3).filter(|&b| b != A) {
            let other_dims = geom.set_dims[b];
            let other = &phi[b];
            cross_coef[b] = self.cv_flux_coefficient::<A>(b, rho, geom);
            let step = [1, other_dims[0], other_dims[0] * other_dims[1]][A];
            for upper in [false, true] {
                let mut node = ijk;
                node[b] += usize::from(upper);
                node[A] -= 1;
                let lo = lin(node, other_dims);
                across[b][usize::from(upper)] =
                    (&other[lo..lo + len], &other[lo + step..lo + step + len]);
            }
        }
        let start = self.row_ptr[first] as usize;
        let Self {
            values,
            entry_flux,
            a_p: a_p_out,
            a_sum,
            base_rhs,
            theta,
            cell_volume,
            ..
        } = self;
        let values = &mut values[start..start + 7 * len];
        let mut fluxes = (!entry_flux.is_empty()).then(|| &mut entry_flux[start..start + 7 * len]);
        let (a_p_out, a_sum) = (
            &mut a_p_out[first..first + len],
            &mut a_sum[first..first + len],
        );
        let base_rhs = &mut base_rhs[first..first + len];
        let (theta, u_old) = (&theta[first..first + len], &u_old[first..first + len]);
        let om = *cell_volume;
        for (t, row_values) in values.chunks_exact_mut(7).enumerate() {
            let row_values: &mut [f64; 7] = row_values.try_into().expect("seven entries");
            let idx = first + t;
            let th = theta[t];
            let inertia = rho * th * om / dt;
            let mut a_p = inertia + cv.drag.at(idx);
            let mut a_nb_sum = 0.0;
            // The CV face flux towards (`b`, `upper`), as `cv_face_flux`.
            macro_rules! flux {
                ($b:literal, $upper:literal) => {{
                    if $b == A {
                        if $upper {
                            own_coef * (own_here[t] + own_hi[t])
                        } else {
                            -(own_coef * (own_lo[t] + own_here[t]))
                        }
                    } else {
                        let (lo, hi) = across[$b][$upper as usize];
                        let mut sum = 0.0;
                        sum += lo[t];
                        sum += hi[t];
                        let m = cross_coef[$b] * sum;
                        if $upper {
                            m
                        } else {
                            -m
                        }
                    }
                }};
            }
            // The entries in `ROW_ORDER`, as `assemble_node` writes a full row.
            let row = 7 * t;
            for (slot, m) in [0, 1, 2, 4, 5, 6].into_iter().zip([
                flux!(2, false),
                flux!(1, false),
                flux!(0, false),
                flux!(0, true),
                flux!(1, true),
                flux!(2, true),
            ]) {
                let a_nb = (-m).max(0.0);
                a_p += a_nb;
                a_nb_sum += a_nb;
                row_values[slot] = -a_nb;
                if let Some(f) = fluxes.as_deref_mut() {
                    f[row + slot] = m.abs();
                }
            }
            row_values[3] = a_p;
            a_p_out[t] = a_p;
            a_sum[t] = a_p - a_nb_sum;
            base_rhs[t] = inertia * u_old[t] + cv.source.at(idx) + rho * th * om * g;
        }
    }

    /// ∇p on the unknown nodes from cell pressures and boundary pressures.
    fn pressure_gradient(&mut self, team: Option<&Team>, p: &[f64]) {
        let inv_h = 1.0 / self.h;
        let mut grad = std::mem::take(&mut self.grad);
        let this = &*self;
        for_chunks_mut(team, &mut grad, |o, gc| {
            this.for_row_runs(o..o + gc.len(), |run, inner| {
                if inner {
                    let (above, below) = this.inner_cell_values(p, &run);
                    let gc = &mut gc[run.start - o..][..run.len()];
                    for ((g, hi), lo) in gc.iter_mut().zip(above).zip(below) {
                        *g = (hi - lo) * inv_h;
                    }
                } else {
                    for idx in run {
                        gc[idx - o] = this.gradient_at(p, idx, inv_h);
                    }
                }
            });
        });
        self.grad = grad;
    }

    /// ∇p at node `idx` (Pa/m): the difference of its two cells over h, or
    /// of its cell and the boundary pressure over h/2; 0 on fixed nodes.
    #[inline(always)]
    fn gradient_at(&self, p: &[f64], idx: usize, inv_h: f64) -> f64 {
        let [lo, up] = self.cells[idx];
        let (lo, up) = (lo as usize, up as usize);
        match self.kind[idx] {
            NodeKind::Fixed => 0.0,
            NodeKind::Interior => (p[up] - p[lo]) * inv_h,
            NodeKind::Pressure => {
                let pb = self.boundary.of(idx).value;
                if lo == NO_CELL as usize {
                    (p[up] - pb) * 2.0 * inv_h
                } else {
                    (pb - p[lo]) * 2.0 * inv_h
                }
            }
        }
    }

    /// Fixed nodes take the gradient of the first interior face along the
    /// axis (constant extrapolation); 0 when the axis has one cell.
    fn extrapolate_gradient(&mut self) {
        let s = self.strides[self.axis];
        for idx in 0..self.len() {
            if self.kind[idx] != NodeKind::Fixed {
                continue;
            }
            let ia = node_ijk(idx, self.dims)[self.axis];
            self.grad[idx] = if self.n_axis < 2 {
                0.0
            } else if ia == 0 {
                self.grad[idx + s]
            } else {
                self.grad[idx - s]
            };
        }
    }

    /// The right-hand side of node `idx` with the pressure gradient `grad`
    /// there and the deferred central-difference correction evaluated at
    /// `u`; a fixed node's own velocity.
    #[inline(always)]
    fn rhs_at(&self, u: &[f64], idx: usize, grad: f64, blend: f64) -> f64 {
        if self.kind[idx] == NodeKind::Fixed {
            return u[idx];
        }
        let mut r = self.base_rhs[idx] - self.c[idx] * grad;
        if blend > 0.0 {
            let mut dc = 0.0;
            let up = u[idx];
            let entries = self.row_ptr[idx] as usize..self.row_ptr[idx + 1] as usize;
            for (pos, &dir) in entries.zip(row_dirs(self.row_mask[idx])) {
                if dir != DIAG {
                    let nb = column(&self.column_offsets, idx, dir);
                    dc += self.entry_flux[pos] * (u[nb] - up);
                }
            }
            r -= 0.5 * blend * dc;
        }
        r
    }

    /// Splits the nodes `nodes` into runs and calls `each(run, inner)` on
    /// them in order: `inner` is true for a run of consecutive nodes
    /// strictly inside the set's box (off every face of it: `Interior`,
    /// with all seven matrix entries, stored one row after another), false
    /// for the others.
    #[inline(always)]
    fn for_row_runs(
        &self,
        nodes: std::ops::Range<usize>,
        mut each: impl FnMut(std::ops::Range<usize>, bool),
    ) {
        let [d0, d1, _] = self.dims;
        let mut idx = nodes.start;
        // The row of `idx` and its (j, k), divided out once and then
        // stepped.
        let mut row = idx / d0.max(1);
        let (mut j, mut k) = (row % d1.max(1), row / d1.max(1));
        while idx < nodes.end {
            let row_end = ((row + 1) * d0).min(nodes.end);
            let edge_row = !is_inner_row(self.dims, j, k);
            if edge_row {
                each(idx..row_end, false);
            } else {
                // Nodes 1 ..= d0 − 2 of the row are inner.
                let start = idx.max(row * d0 + 1).min(row_end);
                let end = row_end.min(row * d0 + d0 - 1).max(start);
                if idx < start {
                    each(idx..start, false);
                }
                if start < end {
                    each(start..end, true);
                }
                if end < row_end {
                    each(end..row_end, false);
                }
            }
            idx = row_end;
            row += 1;
            j += 1;
            if j == d1 {
                j = 0;
                k += 1;
            }
        }
    }

    /// Rows `off..off + y.len()` of y = A x with the momentum matrix, each
    /// row summed in its stored order (callers run chunks of rows in
    /// parallel on large sets).
    ///
    /// A row with all seven entries (every node not next to the set's
    /// boundary) is stored as −z, −y, −x, diagonal, +x, +y, +z neighbours
    /// (the construction above) and read in that order; shorter rows find
    /// each entry's column from its direction ([`column`]). Runs of inner
    /// rows ([`FaceSet::for_row_runs`]) are read as such, without looking
    /// up each row's length.
    #[inline]
    fn apply_rows(&self, x: &[f64], off: usize, y: &mut [f64]) {
        self.for_row_runs(off..off + y.len(), |run, inner| {
            if inner {
                let (first, len) = (run.start, run.len());
                self.inner_rows_times(x, first, &mut y[first - off..first - off + len]);
            } else {
                for row in run {
                    y[row - off] = self.row_times(x, row);
                }
            }
        });
    }

    /// (A x) of the inner rows `first..first + out.len()` (see
    /// [`FaceSet::for_row_runs`]) into `out`: [`FaceSet::row_times`] of each,
    /// the seven entries in the same order. Written out rather than through
    /// a helper shared with `row_times` (an array of the seven values
    /// handed to one function): that version gave the same bits and made
    /// B's fluid stage 6–10 % longer late in its run.
    #[inline(always)]
    fn inner_rows_times(&self, x: &[f64], first: usize, out: &mut [f64]) {
        let len = out.len();
        let [sx, sy, sz] = self.strides;
        let start = self.row_ptr[first] as usize;
        let values = &self.values[start..start + 7 * len];
        let (below, above) = (
            &x[first - sz..first - sz + len],
            &x[first + sz..first + sz + len],
        );
        let (south, north) = (
            &x[first - sy..first - sy + len],
            &x[first + sy..first + sy + len],
        );
        let (west, east) = (
            &x[first - sx..first - sx + len],
            &x[first + sx..first + sx + len],
        );
        let here = &x[first..first + len];
        for (t, (out, a)) in out.iter_mut().zip(values.chunks_exact(7)).enumerate() {
            debug_assert_eq!(self.row_ptr[first + t] as usize, start + 7 * t);
            let mut v = 0.0;
            v += a[0] * below[t];
            v += a[1] * south[t];
            v += a[2] * west[t];
            v += a[3] * here[t];
            v += a[4] * east[t];
            v += a[5] * north[t];
            v += a[6] * above[t];
            *out = v;
        }
    }

    /// (A x) of one row, its entries summed in stored order.
    #[inline(always)]
    fn row_times(&self, x: &[f64], row: usize) -> f64 {
        let vals = &self.values;
        let (rp, masks, offsets) = (&self.row_ptr, &self.row_mask, &self.column_offsets);
        let [sx, sy, sz] = self.strides;
        let (s, e) = (rp[row] as usize, rp[row + 1] as usize);
        let mut v = 0.0;
        if e - s == 7 {
            let a = &vals[s..e];
            v += a[0] * x[row - sz];
            v += a[1] * x[row - sy];
            v += a[2] * x[row - sx];
            v += a[3] * x[row];
            v += a[4] * x[row + sx];
            v += a[5] * x[row + sy];
            v += a[6] * x[row + sz];
        } else {
            for (a, &dir) in vals[s..e].iter().zip(row_dirs(masks[row])) {
                v += a * x[column(offsets, row, dir)];
            }
        }
        v
    }

    /// BiCGSTAB with a Jacobi preconditioner on the momentum system,
    /// stopping on max |r| ≤ rel · scale (the outer residual's measure) or
    /// ≤ abs. Starts from the residual `fresh` that [`FaceSet::residual`]
    /// left in `work[0]` for this u and p. Returns (iterations, converged).
    fn solve_momentum(
        &mut self,
        team: Option<&Team>,
        u: &mut [f64],
        fresh: FreshResidual,
        control: &crate::SolverControl,
    ) -> (usize, bool) {
        // u changes here: the residual is no longer that of u.
        self.fresh = None;
        let mut w = std::mem::take(&mut self.work);
        let mut partials = std::mem::take(&mut self.partials);
        // Six vectors: s = r − α v is formed in r (r is not read again
        // before the next residual, which is written over it), and the
        // preconditioned y = p/a_P and z = s/a_P share one vector (y is dead
        // once u has taken α y, before z is formed). The arithmetic is that
        // of the textbook eight-vector form, value for value.
        let [r, rhat, p, v, yz, t] = &mut w;
        // r = rhs − A u is already in r from the residual check.
        let (mut res, scale) = (fresh.max_residual, fresh.scale);
        let target = (control.relative_tolerance * scale).max(control.absolute_tolerance);
        let a_p = &self.a_p;
        let mut it = 0;
        let mut ok = res <= target;
        if !ok && res.is_finite() {
            rhat.copy_from_slice(r);
            p.fill(0.0);
            v.fill(0.0);
            let (mut rho, mut alpha, mut omega) = (1.0, 1.0, 1.0);
            // r̂·r of the current r: computed here once, then by the last
            // update of each iteration, as it writes r.
            let mut rho_new = dot(team, rhat, r);
            // Every dot product and max below is taken, chunk by chunk, by
            // the loop that wrote its vector ([`reduce_chunks_mut`]): the
            // same values, bit for bit, as separate passes of `dot` and
            // `maxabs`, with a third fewer passes over memory.
            while it < control.max_iterations {
                it += 1;
                if rho_new == 0.0 || !rho_new.is_finite() {
                    break;
                }
                let beta = (rho_new / rho) * (alpha / omega);
                rho = rho_new;
                let (rr, vv) = (&*r, &*v);
                // Each chunk's slices cut to its length, so that the loops
                // index without bounds checks (and are vectorised).
                for_chunks_mut2(team, p, yz, |o, pc, yc| {
                    let len = pc.len();
                    let (rr, vv, ap, yc) = (
                        &rr[o..o + len],
                        &vv[o..o + len],
                        &a_p[o..o + len],
                        &mut yc[..len],
                    );
                    for t in 0..len {
                        pc[t] = rr[t] + beta * (pc[t] - omega * vv[t]);
                        yc[t] = pc[t] / ap[t];
                    }
                });
                // v = A y, and r̂·v.
                let (yy, hat) = (&*yz, &*rhat);
                let [rv] =
                    reduce_chunks_mut(team, [&mut **v], &mut partials, [Reduce::Sum], |o, [vc]| {
                        self.apply_rows(yy, o, vc);
                        [dot_chunk(&hat[o..o + vc.len()], vc)]
                    });
                if rv == 0.0 || !rv.is_finite() {
                    break;
                }
                alpha = rho / rv;
                // u += α y; s = r − α v, in r; max |s|; z = s/a_P, in the
                // vector of y (each y read before its z is written).
                let vv = &*v;
                let [s_max] = reduce_chunks_mut(
                    team,
                    [&mut *u, &mut **r, &mut **yz],
                    &mut partials,
                    [Reduce::Max],
                    |o, [uc, sc, zc]| {
                        let mut m = 0.0f64;
                        let len = uc.len();
                        let (sc, zc) = (&mut sc[..len], &mut zc[..len]);
                        let (vv, ap) = (&vv[o..o + len], &a_p[o..o + len]);
                        for t in 0..len {
                            uc[t] += alpha * zc[t];
                            sc[t] -= alpha * vv[t];
                            m = running_max(m, sc[t].abs());
                            zc[t] = sc[t] / ap[t];
                        }
                        [m]
                    },
                );
                res = s_max;
                if res <= target {
                    ok = true;
                    break;
                }
                // t = A z, t·t and t·s.
                let (zz, ss) = (&*yz, &*r);
                let [tt, ts] = reduce_chunks_mut(
                    team,
                    [&mut **t],
                    &mut partials,
                    [Reduce::Sum, Reduce::Sum],
                    |o, [tc]| {
                        self.apply_rows(zz, o, tc);
                        [dot_chunk(tc, tc), dot_chunk(tc, &ss[o..o + tc.len()])]
                    },
                );
                omega = if tt > 0.0 { ts / tt } else { 0.0 };
                // u += ω z; r = s − ω t, in r; max |r| and r̂·r.
                let (zz, tv, hat) = (&*yz, &*t, &*rhat);
                let [r_max, rho_next] = reduce_chunks_mut(
                    team,
                    [&mut *u, &mut **r],
                    &mut partials,
                    [Reduce::Max, Reduce::Sum],
                    |o, [uc, rc]| {
                        let mut m = 0.0f64;
                        let len = uc.len();
                        let rc = &mut rc[..len];
                        let (zz, tv) = (&zz[o..o + len], &tv[o..o + len]);
                        for q in 0..len {
                            uc[q] += omega * zz[q];
                            rc[q] -= omega * tv[q];
                            m = running_max(m, rc[q].abs());
                        }
                        [m, dot_chunk(&hat[o..o + rc.len()], rc)]
                    },
                );
                res = r_max;
                rho_new = rho_next;
                if res <= target {
                    ok = true;
                    break;
                }
                if omega == 0.0 || !res.is_finite() {
                    break;
                }
            }
        }
        self.partials = partials;
        self.work = w;
        (it, ok && res.is_finite())
    }

    /// u ← u − d ∇p′ on the unknown nodes (p′ = 0 on pressure boundaries).
    fn correct(&self, team: Option<&Team>, u: &mut [f64], p_corr: &[f64]) {
        let inv_h = 1.0 / self.h;
        for_chunks_mut(team, u, |o, uc| {
            self.for_row_runs(o..o + uc.len(), |run, inner| {
                if inner {
                    let uc = &mut uc[run.start - o..][..run.len()];
                    self.inner_corrections(p_corr, &run, inv_h, |t, c| uc[t] -= c);
                } else {
                    for idx in run {
                        if let Some(c) = self.correction_at(p_corr, idx, inv_h) {
                            uc[idx - o] -= c;
                        }
                    }
                }
            });
        });
    }

    /// [`FaceSet::correction_at`] of each node `run.start + t` of a run of
    /// inner nodes ([`FaceSet::for_row_runs`]), handed to `each(t, d ∇p′)`:
    /// the same expression, with the run's cells read as two rows
    /// ([`FaceSet::inner_cell_values`]).
    #[inline(always)]
    fn inner_corrections(
        &self,
        p_corr: &[f64],
        run: &std::ops::Range<usize>,
        inv_h: f64,
        mut each: impl FnMut(usize, f64),
    ) {
        let (above, below) = self.inner_cell_values(p_corr, run);
        let (c, sums) = (&self.c[run.clone()], &self.a_sum[run.clone()]);
        for t in 0..run.len() {
            let g = (above[t] - below[t]) * inv_h;
            each(t, (c[t] / sums[t]) * g);
        }
    }

    /// The values of a cell field `p` in the cells above and below each node
    /// of a run of inner nodes ([`FaceSet::for_row_runs`]) along the set's
    /// axis, as two slices of the run's length: along such a run the cells
    /// of consecutive nodes are consecutive, so node `run.start + t` lies
    /// between cells `up + t − stride` and `up + t` (what `cells` holds for
    /// it, without reading it).
    #[inline(always)]
    fn inner_cell_values<'a>(
        &self,
        p: &'a [f64],
        run: &std::ops::Range<usize>,
    ) -> (&'a [f64], &'a [f64]) {
        let mut cell_dims = self.dims;
        cell_dims[self.axis] -= 1;
        let up = lin(node_ijk(run.start, self.dims), cell_dims);
        let stride = [1, cell_dims[0], cell_dims[0] * cell_dims[1]][self.axis];
        debug_assert_eq!(self.cells[run.start], [(up - stride) as u32, up as u32]);
        let len = run.len();
        (&p[up..up + len], &p[up - stride..up - stride + len])
    }

    /// d ∇p′ at node `idx` (m/s), what [`FaceSet::correct`] takes from its
    /// velocity; `None` on fixed nodes.
    #[inline(always)]
    fn correction_at(&self, p_corr: &[f64], idx: usize, inv_h: f64) -> Option<f64> {
        let [lo, up] = self.cells[idx];
        let (lo, up) = (lo as usize, up as usize);
        let g = match self.kind[idx] {
            NodeKind::Fixed => return None,
            NodeKind::Interior => (p_corr[up] - p_corr[lo]) * inv_h,
            NodeKind::Pressure => {
                if lo == NO_CELL as usize {
                    p_corr[up] * 2.0 * inv_h
                } else {
                    -p_corr[lo] * 2.0 * inv_h
                }
            }
        };
        Some(self.d(idx) * g)
    }

    /// PISO's second velocity corrector (Issa 1986) on this face set.
    ///
    /// The node equation of a correction is a_P u'_P = Σ a_nb u'_nb − c ∇p';
    /// SIMPLEC ([`FaceSet::correct`]) takes u'_nb = u'_P, giving
    /// u' = −d ∇p' with d = c/(a_P − Σ a_nb). This adds the part it left
    /// out, evaluated with that u':
    ///
    /// u'' = Σ a_nb (u'_nb − u'_P)/(a_P − Σ a_nb) = u' − (A u')/(a_P − Σ a_nb),
    ///
    /// (A the momentum matrix, whose off-diagonal entries are −a_nb), so that
    /// a second pressure correction can restore continuity. Fixed nodes do
    /// not move. Uses the first BiCGSTAB work vector.
    fn add_neighbour_correction(&mut self, team: Option<&Team>, u: &mut [f64], p_corr: &[f64]) {
        let mut w = std::mem::take(&mut self.work);
        {
            let [first, ..] = &mut w;
            // u′ = −d ∇p′ (written as 0 − d ∇p′, the value `correct` gives
            // a zero vector), 0 on fixed nodes.
            let inv_h = 1.0 / self.h;
            let this = &*self;
            for_chunks_mut(team, first, |o, dc| {
                this.for_row_runs(o..o + dc.len(), |run, inner| {
                    if inner {
                        let dc = &mut dc[run.start - o..][..run.len()];
                        this.inner_corrections(p_corr, &run, inv_h, |t, c| dc[t] = 0.0 - c);
                    } else {
                        for idx in run {
                            dc[idx - o] = match this.correction_at(p_corr, idx, inv_h) {
                                Some(c) => 0.0 - c,
                                None => 0.0,
                            };
                        }
                    }
                });
            });
            // (A u')_row where it is used: no vector of A u' is stored.
            // Runs of inner rows ([`FaceSet::for_row_runs`], none of them
            // fixed) take their products as `apply_rows` does.
            let du = &*first;
            for_chunks_mut(team, u, |o, uc| {
                this.for_row_runs(o..o + uc.len(), |run, inner| {
                    if inner {
                        // The products a block of rows at a time, on the stack.
                        let mut products = [0.0; ROW_BLOCK];
                        for start in run.clone().step_by(ROW_BLOCK) {
                            let len = ROW_BLOCK.min(run.end - start);
                            let products = &mut products[..len];
                            this.inner_rows_times(du, start, products);
                            let (us, dus) = (&mut uc[start - o..][..len], &du[start..][..len]);
                            let sums = &this.a_sum[start..][..len];
                            for t in 0..len {
                                us[t] += dus[t] - products[t] / sums[t];
                            }
                        }
                    } else {
                        for idx in run {
                            if this.kind[idx] != NodeKind::Fixed {
                                uc[idx - o] += du[idx] - this.row_times(du, idx) / this.a_sum[idx];
                            }
                        }
                    }
                });
            });
        }
        self.work = w;
    }

    /// The momentum residual at `u` and pressure `p`.
    ///
    /// One pass builds ∇p in `grad` and rhs − A u in `work[0]` (the
    /// right-hand side itself is not kept: nothing reads it again), and
    /// leaves in `fresh` what the next [`FaceSet::solve_momentum`] from the
    /// same u and p starts from.
    fn residual(&mut self, team: Option<&Team>, p: &[f64], u: &[f64], blend: f64) -> FreshResidual {
        let mut w = std::mem::take(&mut self.work);
        let mut grad = std::mem::take(&mut self.grad);
        let mut partials = std::mem::take(&mut self.partials);
        let [all, num, scale] =
            self.residual_pass(team, p, u, blend, [&mut grad, &mut w[0]], &mut partials);
        self.partials = partials;
        self.grad = grad;
        self.work = w;
        let fresh = FreshResidual {
            scale,
            max_residual: all,
            max_unknown_residual: num,
        };
        self.fresh = Some(fresh);
        fresh
    }

    /// ∇p and r = rhs − A u in one pass (into `[grad, r]`), with max |r|
    /// over every node, max |r| over the unknown nodes, and the scale of
    /// the momentum terms, max over the unknown nodes of
    /// |b| + |c ∇p| + a_P |u| (N). Each node's values are
    /// those of [`FaceSet::pressure_gradient`], [`FaceSet::rhs_at`] and the
    /// matrix row, computed while its row is at hand.
    fn residual_pass(
        &self,
        team: Option<&Team>,
        p: &[f64],
        u: &[f64],
        blend: f64,
        out: [&mut [f64]; 2],
        partials: &mut Vec<f64>,
    ) -> [f64; 3] {
        let inv_h = 1.0 / self.h;
        reduce_chunks_mut(
            team,
            out,
            partials,
            [Reduce::Max, Reduce::Max, Reduce::Max],
            |o, [gc, rc]| {
                let mut acc = [0.0f64; 3];
                let inputs = (p, u, blend, inv_h);
                self.for_row_runs(o..o + rc.len(), |run, inner| {
                    self.residual_run(inputs, run, inner, o, [&mut *gc, &mut *rc], &mut acc);
                });
                acc
            },
        )
    }

    /// [`FaceSet::residual_pass`] on the nodes `nodes` of a chunk starting at
    /// node `o` (its slices `gc`, `rc`), folding into `acc` = [max |r|, max
    /// |r| over the unknown nodes, the momentum scale]. A run of `inner`
    /// nodes ([`FaceSet::for_row_runs`]) without the deferred correction
    /// goes the short way: each is `Interior`, so its gradient and
    /// right-hand side are those of the general loop without its per-node
    /// cases, and A u is [`FaceSet::inner_rows_times`] (into `rc`, then
    /// replaced by r).
    #[inline(always)]
    fn residual_run(
        &self,
        (p, u, blend, inv_h): (&[f64], &[f64], f64, f64),
        nodes: std::ops::Range<usize>,
        inner: bool,
        o: usize,
        [gc, rc]: [&mut [f64]; 2],
        acc: &mut [f64; 3],
    ) {
        if !inner || blend != 0.0 {
            let [all, m, den] = acc;
            for idx in nodes {
                let t = idx - o;
                let grad = self.gradient_at(p, idx, inv_h);
                gc[t] = grad;
                let rhs = self.rhs_at(u, idx, grad, blend);
                let ri = rhs - self.row_times(u, idx);
                rc[t] = ri;
                *all = running_max(*all, ri.abs());
                if self.kind[idx] != NodeKind::Fixed {
                    *m = running_max(*m, ri.abs());
                    *den = running_max(
                        *den,
                        self.base_rhs[idx].abs()
                            + (self.c[idx] * grad).abs()
                            + (self.a_p[idx] * u[idx]).abs(),
                    );
                }
            }
            return;
        }
        let [all, m, den] = acc;
        let (first, len) = (nodes.start, nodes.len());
        let (gc, rc) = (
            &mut gc[first - o..first - o + len],
            &mut rc[first - o..first - o + len],
        );
        self.inner_rows_times(u, first, rc);
        let (above, below) = self.inner_cell_values(p, &nodes);
        let (base, c, a_p) = (
            &self.base_rhs[first..first + len],
            &self.c[first..first + len],
            &self.a_p[first..first + len],
        );
        let here = &u[first..first + len];
        for t in 0..len {
            debug_assert!(self.kind[first + t] == NodeKind::Interior);
            let grad = (above[t] - below[t]) * inv_h;
            gc[t] = grad;
            let ri = (base[t] - c[t] * grad) - rc[t];
            rc[t] = ri;
            *all = running_max(*all, ri.abs());
            *m = running_max(*m, ri.abs());
            *den = running_max(
                *den,
                base[t].abs() + (c[t] * grad).abs() + (a_p[t] * here[t]).abs(),
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Coupling, FluidProperties, FluidState};
    use mppic_grid::{Patch, PatchRegion};

    /// Values in [lo, hi) from a seed (a linear congruential sequence).
    fn noise(n: usize, seed: u64, lo: f64, hi: f64) -> Vec<f64> {
        let mut s = seed.wrapping_mul(6364136223846793005) | 1;
        (0..n)
            .map(|_| {
                s = s
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                lo + (hi - lo) * ((s >> 11) as f64 / (1u64 << 53) as f64)
            })
            .collect()
    }

    /// A solver after a few steps of flow through a box with a velocity
    /// inlet over part of its floor, an opening on top and walls elsewhere,
    /// with particle volume on the x faces and drag on the z faces:
    /// matrices whose rows differ, and rows of every kind (fixed,
    /// pressure, interior, short and full).
    fn stepped_solver() -> (FluidSolver, FluidState) {
        stepped_solver_on([6, 5, 7])
    }

    /// [`stepped_solver`] on `cells` cells of 1 cm.
    fn stepped_solver_on(cells: [usize; 3]) -> (FluidSolver, FluidState) {
        let (fluid, state, _) = stepped_solver_with(cells, FluidSettings::default());
        (fluid, state)
    }

    /// [`stepped_solver_on`] with `settings`, and the particle sums it
    /// stepped with.
    fn stepped_solver_with(
        cells: [usize; 3],
        settings: FluidSettings,
    ) -> (FluidSolver, FluidState, Coupling) {
        let grid = Grid::from_extent(cells, cells.map(|n| 0.01 * n as f64), [0.0; 3]).unwrap();
        let inlet = Patch {
            name: "inlet".into(),
            side: Side::ZMin,
            region: PatchRegion::Rectangle {
                min: [0.01, 0.01],
                max: [0.04, 0.03],
            },
            kind: BoundaryKind::VelocityInlet {
                superficial_velocity: 0.4,
            },
        };
        let top = Patch {
            name: "top".into(),
            side: Side::ZMax,
            region: PatchRegion::Whole,
            kind: BoundaryKind::PressureOpening { pressure: 0.0 },
        };
        let boundary = BoundaryLayout::new(&grid, vec![inlet, top]).unwrap();
        let mut fluid =
            FluidSolver::new(&grid, &boundary, FluidProperties { density: 1.2 }, settings).unwrap();
        let mut state = FluidState::at_rest(&grid);
        let mut coupling = Coupling::zeros(&grid);
        let om = grid.cell_volume();
        let v = noise(coupling.x.drag.len(), 1, 0.0, 0.2 * om);
        for (n, value) in coupling
            .x
            .particle_volume
            .as_mut_slice()
            .iter_mut()
            .enumerate()
        {
            *value = v[n];
        }
        let drag = noise(coupling.z.drag.len(), 2, 0.0, 5.0);
        coupling.z.drag.as_mut_slice().copy_from_slice(&drag);
        for _ in 0..3 {
            fluid
                .step(&mut state, &coupling, [0.0, 0.0, -9.8], 1e-3)
                .unwrap();
        }
        (fluid, state, coupling)
    }

    /// `running_max` folds to `f64::max`'s bits over magnitudes, NaN among
    /// them (skipped by both), from +0.
    #[test]
    fn running_max_is_f64_max_over_magnitudes() {
        let values = [
            0.0,
            -0.0f64,
            f64::NAN,
            1e-310,
            3.5,
            f64::NAN,
            2.0,
            f64::INFINITY,
            7.0,
        ];
        for start in 0..values.len() {
            let tail = values[start..].iter().map(|v| v.abs());
            let ours = tail.clone().fold(0.0, running_max);
            let std = tail.fold(0.0, f64::max);
            assert_eq!(ours.to_bits(), std.to_bits(), "from value {start}");
        }
        assert_eq!(running_max(0.0, f64::NAN).to_bits(), 0.0f64.to_bits());
    }

    /// The momentum assembly's way through the inner nodes of a row gives
    /// the bits of assembling every node on its own (every matrix entry,
    /// a_P, a_P − Σ a_nb, right-hand side and, with a convection blend,
    /// entry flux of each set); the divergences' flows of interior nodes,
    /// ∇p and the velocity correction on inner runs give those of the
    /// node-by-node ways.
    #[test]
    fn inner_assembly_and_interior_flows_give_the_general_bits() {
        let settings = FluidSettings {
            convection_blend: 0.5,
            ..FluidSettings::default()
        };
        let (mut fluid, state, coupling) = stepped_solver_with([6, 5, 7], settings);
        let views = [coupling.x.view(), coupling.y.view(), coupling.z.view()];
        let (geom, phi) = (fluid.geom, fluid.phi.clone());
        let cells = fluid.cells.iter().product();
        assert!(phi.iter().flatten().any(|&f| f != 0.0), "the flow moves");
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        for (a, set) in fluid.sets.iter_mut().enumerate() {
            let u_old = state.velocity.component(mppic_grid::Axis::ALL[a]).0;
            let terms = AssemblyTerms {
                cv: &views[a],
                u_old,
                g: [0.3, -0.2, -9.8][a],
                dt: 1e-3,
                rho: 1.2,
                geom: &geom,
                phi: &phi,
            };
            let assembled = |set: &mut FaceSet, node_by_node: bool| {
                for v in [
                    &mut set.values,
                    &mut set.a_p,
                    &mut set.a_sum,
                    &mut set.base_rhs,
                    &mut set.entry_flux,
                ] {
                    v.fill(f64::NAN);
                }
                let AssemblyTerms {
                    u_old, g, dt, rho, ..
                } = terms;
                if node_by_node {
                    for idx in 0..set.len() {
                        let ijk = node_ijk(idx, set.dims);
                        match a {
                            0 => set.assemble_node::<0>(&terms, idx, ijk),
                            1 => set.assemble_node::<1>(&terms, idx, ijk),
                            _ => set.assemble_node::<2>(&terms, idx, ijk),
                        }
                    }
                } else {
                    let assemble = match a {
                        0 => FaceSet::assemble_momentum::<0>,
                        1 => FaceSet::assemble_momentum::<1>,
                        _ => FaceSet::assemble_momentum::<2>,
                    };
                    assemble(set, &views[a], u_old, g, dt, rho, &geom, &phi);
                }
                [
                    &set.values,
                    &set.a_p,
                    &set.a_sum,
                    &set.base_rhs,
                    &set.entry_flux,
                ]
                .map(|v| bits(v))
            };
            assert!(!set.entry_flux.is_empty(), "a blend keeps the entry fluxes");
            let by_rows = assembled(set, false);
            assert_eq!(by_rows, assembled(set, true), "set {a}");
            let inv_h = 1.0 / set.h;
            let interior: Vec<usize> = (0..set.len())
                .filter(|&i| set.kind[i] == NodeKind::Interior)
                .collect();
            assert!(!interior.is_empty());
            for idx in interior {
                let (u, cv) = (u_old[idx], &views[a]);
                let fast = set.interior_flows(idx, u, cv, inv_h);
                assert_eq!(
                    bits(&fast),
                    bits(&set.flows(idx, u, cv, inv_h)),
                    "set {a}, node {idx}"
                );
            }
            // Runs of interior nodes read in order give each node's flows.
            let mut start = 0;
            while start < set.len() {
                let end = (start..set.len())
                    .find(|&i| set.kind[i] != NodeKind::Interior)
                    .unwrap_or(set.len());
                let cv = &views[a];
                let mut seen = 0;
                set.interior_flows_run(start, end - start, u_old, cv, inv_h, |t, q| {
                    let idx = start + t;
                    let one = set.interior_flows(idx, u_old[idx], cv, inv_h);
                    assert_eq!(bits(&q), bits(&one), "set {a}, run node {idx}");
                    seen += 1;
                });
                assert_eq!(seen, end - start, "set {a}: the whole run");
                start = end + 1;
            }
            // ∇p and the velocity correction, the inner runs from their
            // rows of cells, against node by node.
            let n = set.len();
            let p = noise(cells, 30 + a as u64, -50.0, 50.0);
            set.pressure_gradient(None, &p);
            let by_node: Vec<f64> = (0..n).map(|i| set.gradient_at(&p, i, inv_h)).collect();
            assert_eq!(bits(&set.grad), bits(&by_node), "set {a}: ∇p");
            let mut corrected = u_old.to_vec();
            set.correct(None, &mut corrected, &p);
            let by_node: Vec<f64> = (0..n)
                .map(|i| match set.correction_at(&p, i, inv_h) {
                    Some(c) => u_old[i] - c,
                    None => u_old[i],
                })
                .collect();
            assert_eq!(bits(&corrected), bits(&by_node), "set {a}: correction");
        }
    }

    /// On a grid of at least `PAR_MIN` cells, whose passes (the
    /// divergences' plane groups among them) are rayon's jobs, three steps
    /// give the same bits on one thread and on three: velocities,
    /// pressure and the particle outflow of every cell.
    #[test]
    fn a_large_grid_steps_the_same_bits_on_any_thread_count() {
        let cells = [34, 32, 31];
        assert!(cells.iter().product::<usize>() >= PAR_MIN);
        let on = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| {
                let (fluid, state) = stepped_solver_on(cells);
                let mut bits: Vec<u64> = fluid
                    .particle_outflow()
                    .iter()
                    .map(|v| v.to_bits())
                    .collect();
                for a in mppic_grid::Axis::ALL {
                    bits.extend(state.velocity.component(a).0.iter().map(|v| v.to_bits()));
                }
                bits.extend(state.pressure.as_slice().iter().map(|v| v.to_bits()));
                bits
            })
        };
        let one = on(1);
        assert!(one.iter().any(|&b| f64::from_bits(b) != 0.0));
        assert!(one == on(3), "three threads differ from one");
    }

    /// The inner rows' short ways give every row's bits of the general
    /// one: A x over windows of rows that start and end inside rows and
    /// runs, and the residual pass (∇p, r and its three maxima) against
    /// the general loop over all nodes.
    #[test]
    fn inner_rows_give_the_general_rows_bits() {
        let (fluid, state) = stepped_solver();
        let p = state.pressure.as_slice();
        for (a, set) in fluid.sets.iter().enumerate() {
            let n = set.len();
            let inner = (0..n)
                .filter(|&r| {
                    let ijk = node_ijk(r, set.dims);
                    (0..3).all(|b| ijk[b] > 0 && ijk[b] + 1 < set.dims[b])
                })
                .count();
            assert!(inner > 0 && inner < n, "set {a}: {inner} inner of {n}");
            let x = noise(n, 10 + a as u64, -1.0, 1.0);
            let general: Vec<u64> = (0..n).map(|r| set.row_times(&x, r).to_bits()).collect();
            for (off, len) in [
                (0, n),
                (1, n - 1),
                (3, 17),
                (set.dims[0] + 1, 2 * set.dims[0] + 3),
            ] {
                let mut y = vec![f64::NAN; len];
                set.apply_rows(&x, off, &mut y);
                let got: Vec<u64> = y.iter().map(|v| v.to_bits()).collect();
                assert_eq!(got, general[off..off + len], "set {a}, rows {off}+{len}");
            }
            let u = noise(n, 20 + a as u64, -0.5, 0.5);
            let (mut grad, mut r) = (vec![f64::NAN; n], vec![f64::NAN; n]);
            let mut partials = Vec::new();
            let pass = set.residual_pass(None, p, &u, 0.0, [&mut grad, &mut r], &mut partials);
            let (mut grad_g, mut r_g) = (vec![f64::NAN; n], vec![f64::NAN; n]);
            let mut acc = [0.0; 3];
            let inputs = (p, u.as_slice(), 0.0, 1.0 / set.h);
            set.residual_run(inputs, 0..n, false, 0, [&mut grad_g, &mut r_g], &mut acc);
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&grad), bits(&grad_g), "set {a}: ∇p");
            assert_eq!(bits(&r), bits(&r_g), "set {a}: r");
            assert_eq!(bits(&pass), bits(&acc), "set {a}: maxima");
        }
    }
}
