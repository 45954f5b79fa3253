//! The four trilinear operator sets (Eq. 11) and a parcel's stencil.

use std::ops::Range;

use glam::DVec3;
use mppic_grid::{Axis, Grid};

use crate::axis::{AxisLanes, AxisMap, AxisStencil, STENCIL_LANES};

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

/// The stencils of up to [`STENCIL_LANES`] parcels, built at once by
/// [`Interpolator::stencil_block`] (structure of arrays, one
/// [`AxisLanes`] per axis); [`StencilBlock::lane`] is each parcel's
/// [`ParcelStencil`]. Built in place: a block is kept and refilled, since
/// one returned by value (over a kilobyte) is moved with a `memcpy`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StencilBlock {
    /// x, y and z.
    pub axes: [AxisLanes; 3],
}

impl StencilBlock {
    /// Lane `l`'s stencil: the same as [`Interpolator::stencil`] of that
    /// lane's position.
    #[inline(always)]
    pub fn lane(&self, l: usize) -> ParcelStencil {
        let (cx, fx, nx, kx) = self.axes[0].lane(l);
        let (cy, fy, ny, ky) = self.axes[1].lane(l);
        let (cz, fz, nz, kz) = self.axes[2].lane(l);
        ParcelStencil {
            centre: [cx, cy, cz],
            face: [fx, fy, fz],
            nearest_face: [nx, ny, nz],
            cell: [kx, ky, kz],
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

    /// The stencils of 1 to [`STENCIL_LANES`] parcels at `positions` (m)
    /// into `block`, every step over all the lanes at once (see
    /// [`AxisMap::all_lanes`]); the spare lanes repeat the last parcel.
    /// Lane `l` is the same bits as `stencil(positions[l])`.
    ///
    /// # Panics
    /// If `positions` is empty or longer than [`STENCIL_LANES`].
    #[inline(always)]
    pub fn stencil_block(&self, positions: &[DVec3], block: &mut StencilBlock) {
        let len = positions.len();
        assert!(
            (1..=STENCIL_LANES).contains(&len),
            "a stencil block takes 1 to {STENCIL_LANES} positions"
        );
        // Lane by lane, not `copy_from_slice`: a copy of a run-time length
        // is a call of `memcpy`.
        let mut coordinates = [[0.0; STENCIL_LANES]; 3];
        for l in 0..STENCIL_LANES {
            let p = positions[l.min(len - 1)];
            coordinates[0][l] = p.x;
            coordinates[1][l] = p.y;
            coordinates[2][l] = p.z;
        }
        let [x, y, z] = &mut block.axes;
        self.axes[0].all_lanes(&coordinates[0], x);
        self.axes[1].all_lanes(&coordinates[1], y);
        self.axes[2].all_lanes(&coordinates[2], z);
    }

    /// `f(n, stencil of positions[n])` for every `n` of `range` in order,
    /// the stencils built [`STENCIL_LANES`] at a time by
    /// [`Interpolator::stencil_block`].
    ///
    /// # Panics
    /// If `range` reaches past the end of `positions`.
    #[inline(always)]
    pub fn for_each_stencil(
        &self,
        positions: &[DVec3],
        range: Range<usize>,
        mut f: impl FnMut(usize, &ParcelStencil),
    ) {
        let start = range.start;
        let mut stencils = StencilBlock::default();
        for (b, block) in positions[range].chunks(STENCIL_LANES).enumerate() {
            self.stencil_block(block, &mut stencils);
            for l in 0..block.len() {
                f(start + b * STENCIL_LANES + l, &stencils.lane(l));
            }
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

#[cfg(test)]
mod tests {
    use super::*;
    use mppic_grid::Grid;

    /// Positions along a line through and past the box, with the
    /// boundaries, the cell centres and faces, and non-finite values.
    fn positions(grid: &Grid) -> Vec<DVec3> {
        let lo = DVec3::from_array(grid.origin());
        let hi = DVec3::from_array(grid.upper());
        let mut out = Vec::new();
        for i in -7..=53 {
            let t = i as f64 / 46.0;
            out.push(lo + (hi - lo) * DVec3::new(t, 1.0 - t, 0.5 * t + 0.25));
        }
        out.extend([
            lo,
            hi,
            (lo + hi) * 0.5,
            DVec3::new(f64::NAN, hi.y, -0.0),
            DVec3::new(f64::INFINITY, f64::NEG_INFINITY, lo.z),
        ]);
        out
    }

    #[test]
    fn block_stencils_are_the_single_stencils_bit_for_bit() {
        // Axes of one, two and several cells.
        for cells in [[1, 2, 7], [5, 1, 3], [4, 6, 1]] {
            let spacing = [0.1, 0.03, 0.07];
            let grid = Grid::new(cells, spacing, [-0.2, 0.1, 0.0]).unwrap();
            let interp = Interpolator::new(&grid);
            let p = positions(&grid);
            // From the second position: the indices given are the slice's.
            let mut seen = 1;
            interp.for_each_stencil(&p, 1..p.len(), |i, st| {
                assert_eq!(*st, interp.stencil(p[i]), "position {:?}", p[i]);
                // Weights compared as bits too (−0 against +0, say).
                let single = interp.stencil(p[i]);
                let pairs = st.centre.iter().zip(&single.centre);
                for (a, b) in pairs.chain(st.face.iter().zip(&single.face)) {
                    let bits = |s: &AxisStencil| (s.w_lo.to_bits(), s.w_hi.to_bits());
                    assert_eq!(bits(a), bits(b), "position {:?}", p[i]);
                }
                assert_eq!(i, seen);
                seen += 1;
            });
            assert_eq!(seen, p.len());
        }
    }
}
