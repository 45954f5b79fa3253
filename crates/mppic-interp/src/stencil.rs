//! The four trilinear operator sets (Eq. 11) and a parcel's stencil.

use glam::DVec3;
use mppic_grid::{Axis, Grid};

use crate::axis::{AxisMap, AxisStencil};

/// Which of the four operator sets (Sec. III.A).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum OperatorSet {
    /// Cell centres: scalars (θp, τ, p).
    Cell,
    /// Faces normal to an axis: that momentum component.
    Face(Axis),
}

impl OperatorSet {
    /// All four sets.
    pub const ALL: [OperatorSet; 4] = [
        OperatorSet::Cell,
        OperatorSet::Face(Axis::X),
        OperatorSet::Face(Axis::Y),
        OperatorSet::Face(Axis::Z),
    ];

    /// Node counts of this set on `grid`.
    pub fn dims(self, grid: &Grid) -> [usize; 3] {
        let mut d = grid.cells();
        if let OperatorSet::Face(a) = self {
            d[a.index()] += 1;
        }
        d
    }
}

/// Everything the operators need to know about one parcel position: the
/// centre and face directional operators along each axis and the nearest
/// face along each axis (the top-hat support). Computed once per parcel and
/// reused for every gather and scatter of that parcel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ParcelStencil {
    /// Centre-node operator along x, y, z.
    pub centre: [AxisStencil; 3],
    /// Face-node operator along x, y, z.
    pub face: [AxisStencil; 3],
    /// Nearest face along x, y, z (top-hat support of the centre derivative).
    pub nearest_face: [u32; 3],
    /// The cell containing the parcel, `[i, j, k]`.
    pub cell: [u32; 3],
}

impl ParcelStencil {
    /// The three directional operators of `set` (Eq. 11).
    #[inline(always)]
    pub fn axes(&self, set: OperatorSet) -> [AxisStencil; 3] {
        match set {
            OperatorSet::Cell => self.centre,
            OperatorSet::Face(Axis::X) => [self.face[0], self.centre[1], self.centre[2]],
            OperatorSet::Face(Axis::Y) => [self.centre[0], self.face[1], self.centre[2]],
            OperatorSet::Face(Axis::Z) => [self.centre[0], self.centre[1], self.face[2]],
        }
    }
}

/// The operators on one grid: builds [`ParcelStencil`]s and knows the node
/// counts of each set.
#[derive(Debug, Clone, PartialEq)]
pub struct Interpolator {
    axes: [AxisMap; 3],
    cells: [usize; 3],
}

impl Interpolator {
    /// Operators for `grid`.
    pub fn new(grid: &Grid) -> Self {
        let o = grid.origin();
        let h = grid.spacing();
        let n = grid.cells();
        Self {
            axes: [0, 1, 2].map(|a| AxisMap::new(o[a], h[a], n[a])),
            cells: n,
        }
    }

    /// The directional map along `axis`.
    #[inline]
    pub fn axis(&self, axis: Axis) -> &AxisMap {
        &self.axes[axis.index()]
    }

    /// Cell counts.
    #[inline]
    pub fn cells(&self) -> [usize; 3] {
        self.cells
    }

    /// Node counts of `set`.
    #[inline]
    pub fn dims(&self, set: OperatorSet) -> [usize; 3] {
        let mut d = self.cells;
        if let OperatorSet::Face(a) = set {
            d[a.index()] += 1;
        }
        d
    }

    /// The stencil of a parcel at `position` (m).
    #[inline(always)]
    pub fn stencil(&self, position: DVec3) -> ParcelStencil {
        let p = position.to_array();
        let (cx, fx, nx, kx) = self.axes[0].all(p[0]);
        let (cy, fy, ny, ky) = self.axes[1].all(p[1]);
        let (cz, fz, nz, kz) = self.axes[2].all(p[2]);
        ParcelStencil {
            centre: [cx, cy, cz],
            face: [fx, fy, fz],
            nearest_face: [nx, ny, nz],
            cell: [kx, ky, kz],
        }
    }

    /// The linear cell index of the cell holding `position`.
    #[inline]
    pub fn cell_index(&self, position: DVec3) -> usize {
        let p = position.to_array();
        let i = self.axes[0].cell(p[0]) as usize;
        let j = self.axes[1].cell(p[1]) as usize;
        let k = self.axes[2].cell(p[2]) as usize;
        i + self.cells[0] * (j + self.cells[1] * k)
    }

    /// The 8 (node linear index, weight) pairs of `set` for a stencil, in
    /// z-, y-, x-major order. Duplicate nodes (one-cell axes) carry weight 0
    /// in their second copy.
    #[inline]
    pub fn nodes(&self, set: OperatorSet, st: &ParcelStencil) -> [(usize, f64); 8] {
        let [sx, sy, sz] = st.axes(set);
        let d = self.dims(set);
        let (nx, nxy) = (d[0], d[0] * d[1]);
        let mut out = [(0usize, 0.0f64); 8];
        let mut n = 0;
        for (kz, wz) in [(sz.lo, sz.w_lo), (sz.hi, sz.w_hi)] {
            for (ky, wy) in [(sy.lo, sy.w_lo), (sy.hi, sy.w_hi)] {
                let base = ky as usize * nx + kz as usize * nxy;
                let wyz = wy * wz;
                out[n] = (base + sx.lo as usize, sx.w_lo * wyz);
                out[n + 1] = (base + sx.hi as usize, sx.w_hi * wyz);
                n += 2;
            }
        }
        out
    }
}
