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

    /// The set's place in [`OperatorSet::ALL`]: 0 for the cell centres,
    /// 1 + the axis for a face set (the index of [`ParcelStencil::first`]).
    #[inline(always)]
    pub const fn index(self) -> usize {
        match self {
            OperatorSet::Cell => 0,
            OperatorSet::Face(a) => 1 + a.index(),
        }
    }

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
/// face along each axis (the top-hat support), and where each set's support
/// starts in that set's node array. Computed once per parcel and reused for
/// every gather and scatter of that parcel; built by [`Interpolator`], whose
/// [`Interpolator::node_steps`] lead from a support's first node to the
/// others.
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
    /// Per set, in [`OperatorSet::ALL`]'s order, the linear index of the
    /// support's first node (the `lo` node along every axis of
    /// [`ParcelStencil::axes`]) in that set's node array, x fastest.
    pub first: [u32; 4],
    /// Per face set (normal to x, y, z), the linear index of the first
    /// top-hat flux node: the nearest face along that axis, the centre
    /// operators' `lo` nodes across it.
    pub flux_first: [u32; 3],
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
    /// [`ParcelStencil::first`] per set, each lane's.
    pub first: [[u32; STENCIL_LANES]; 4],
    /// [`ParcelStencil::flux_first`] per face set, each lane's.
    pub flux_first: [[u32; STENCIL_LANES]; 3],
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
            // Indexed in place: `map` copied each lane array to the stack
            // to index the copy.
            first: [
                self.first[0][l],
                self.first[1][l],
                self.first[2][l],
                self.first[3][l],
            ],
            flux_first: [
                self.flux_first[0][l],
                self.flux_first[1][l],
                self.flux_first[2][l],
            ],
        }
    }
}

/// The linear index of node `ijk` with node `strides` (1, nx, nx·ny). Node
/// indices fit a `u32` (`Grid::MAX_NODES`), and so does every sum here.
#[inline(always)]
fn linear(strides: [u32; 3], ijk: [u32; 3]) -> u32 {
    ijk[0] + strides[1] * ijk[1] + strides[2] * ijk[2]
}

/// The operators on one grid: builds [`ParcelStencil`]s and knows the node
/// counts of each set.
#[derive(Debug, Clone, PartialEq)]
pub struct Interpolator {
    axes: [AxisMap; 3],
    cells: [usize; 3],
    /// Per set, node strides along x, y, z: 1, nx, nx·ny of its node counts.
    strides: [[u32; 3]; 4],
    /// Per set, the index steps from a support's `lo` node to its `hi`
    /// node along x, y, z ([`Interpolator::node_steps`]).
    steps: [[usize; 3]; 4],
}

impl Interpolator {
    /// Operators for `grid`.
    pub fn new(grid: &Grid) -> Self {
        let o = grid.origin();
        let h = grid.spacing();
        let n = grid.cells();
        let mut strides = [[0u32; 3]; 4];
        let mut steps = [[0usize; 3]; 4];
        for set in OperatorSet::ALL {
            let d = set.dims(grid);
            let s = [1, d[0], d[0] * d[1]];
            for a in 0..3 {
                // The face operator's hi node is always lo + 1; the centre
                // operator's too, except on an axis of one cell.
                let face = set == OperatorSet::Face(Axis::ALL[a]);
                let apart = usize::from(face || n[a] > 1);
                strides[set.index()][a] = s[a] as u32;
                steps[set.index()][a] = apart * s[a];
            }
        }
        Self {
            axes: [0, 1, 2].map(|a| AxisMap::new(o[a], h[a], n[a])),
            cells: n,
            strides,
            steps,
        }
    }

    /// The index steps, in `set`'s node array, from a stencil's first node
    /// ([`ParcelStencil::first`]) to its upper node along x, y and z: 1,
    /// nx and nx·ny of the set's node counts, or 0 along an axis of one
    /// cell where the centre operator has a single node. Node
    /// `first + a·x + b·y + c·z` (a, b, c ∈ {0, 1}) is the support's node
    /// of `hi` along each axis where the factor is 1. The flux nodes of a
    /// face set step across its axis likewise, from
    /// [`ParcelStencil::flux_first`].
    #[inline(always)]
    pub fn node_steps(&self, set: OperatorSet) -> [usize; 3] {
        let mut steps = self.steps[set.index()];
        if set == OperatorSet::Face(Axis::X) {
            // The face operator always has two nodes, so along x a step of
            // 1: known here without a load, and for a constant `set` the
            // paired-row test of the x-face set's gathers and scatters
            // folds away.
            steps[0] = 1;
        }
        steps
    }

    /// The first and the last node of a stencil's support in `set`: every
    /// node of it is the first plus some of [`Interpolator::node_steps`],
    /// so all lie between the two.
    #[inline(always)]
    pub fn support(&self, set: OperatorSet, st: &ParcelStencil) -> (usize, usize) {
        let [dx, dy, dz] = self.node_steps(set);
        let first = st.first[set.index()] as usize;
        (first, first + dx + dy + dz)
    }

    /// The first and the last of a stencil's top-hat flux nodes on the face
    /// set normal to `axis` (see [`Interpolator::support`]).
    #[inline(always)]
    pub fn flux_support(&self, axis: Axis, st: &ParcelStencil) -> (usize, usize) {
        let steps = self.node_steps(OperatorSet::Face(axis));
        let [b, c] = axis.others().map(|x| x.index());
        let first = st.flux_first[axis.index()] as usize;
        (first, first + steps[b] + steps[c])
    }

    /// [`ParcelStencil::first`] and [`ParcelStencil::flux_first`] from the
    /// centre operators' `lo` nodes, the cell and the nearest face along
    /// each axis.
    #[inline(always)]
    fn firsts(&self, centre: [u32; 3], cell: [u32; 3], nearest: [u32; 3]) -> ([u32; 4], [u32; 3]) {
        let s = &self.strides;
        let [c0, c1, c2] = centre;
        (
            [
                linear(s[0], centre),
                linear(s[1], [cell[0], c1, c2]),
                linear(s[2], [c0, cell[1], c2]),
                linear(s[3], [c0, c1, cell[2]]),
            ],
            [
                linear(s[1], [nearest[0], c1, c2]),
                linear(s[2], [c0, nearest[1], c2]),
                linear(s[3], [c0, c1, nearest[2]]),
            ],
        )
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
        let (first, flux_first) = self.firsts([cx.lo, cy.lo, cz.lo], [kx, ky, kz], [nx, ny, nz]);
        ParcelStencil {
            centre: [cx, cy, cz],
            face: [fx, fy, fz],
            nearest_face: [nx, ny, nz],
            cell: [kx, ky, kz],
            first,
            flux_first,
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
        // Each set's sums over all the lanes at once, as packed integer
        // instructions ([`Interpolator::firsts`] lane by lane).
        let [x, y, z] = &block.axes;
        let s = &self.strides;
        let lanes =
            |out: &mut [u32; STENCIL_LANES], strides: [u32; 3], ijk: [&[u32; STENCIL_LANES]; 3]| {
                for (l, o) in out.iter_mut().enumerate() {
                    *o = linear(strides, [ijk[0][l], ijk[1][l], ijk[2][l]]);
                }
            };
        let (cx, cy, cz) = (&x.centre_lo, &y.centre_lo, &z.centre_lo);
        let [first_c, first_x, first_y, first_z] = &mut block.first;
        lanes(first_c, s[0], [cx, cy, cz]);
        lanes(first_x, s[1], [&x.cell, cy, cz]);
        lanes(first_y, s[2], [cx, &y.cell, cz]);
        lanes(first_z, s[3], [cx, cy, &z.cell]);
        let [flux_x, flux_y, flux_z] = &mut block.flux_first;
        lanes(flux_x, s[1], [&x.nearest_face, cy, cz]);
        lanes(flux_y, s[2], [cx, &y.nearest_face, cz]);
        lanes(flux_z, s[3], [cx, cy, &z.nearest_face]);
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
        let mut out = [(0usize, 0.0f64); 8];
        let mut n = 0;
        crate::scatter::for_each_node(self, set, st, |node, w| {
            out[n] = (node, w);
            n += 1;
        });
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
    fn first_nodes_and_steps_index_every_node_of_the_support() {
        for cells in [[1, 2, 7], [5, 1, 3], [4, 6, 1], [3, 4, 5]] {
            let grid = Grid::new(cells, [0.1, 0.03, 0.07], [-0.2, 0.1, 0.0]).unwrap();
            let interp = Interpolator::new(&grid);
            let p = positions(&grid);
            interp.for_each_stencil(&p, 0..p.len(), |_, st| {
                for set in OperatorSet::ALL {
                    let d = interp.dims(set);
                    let index = |i: u32, j: u32, k: u32| {
                        i as usize + d[0] * (j as usize + d[1] * k as usize)
                    };
                    let [sx, sy, sz] = st.axes(set);
                    let [dx, dy, dz] = interp.node_steps(set);
                    let first = st.first[set.index()] as usize;
                    assert_eq!(first, index(sx.lo, sy.lo, sz.lo), "{set:?}");
                    assert_eq!(first + dx, index(sx.hi, sy.lo, sz.lo), "{set:?}");
                    assert_eq!(first + dy, index(sx.lo, sy.hi, sz.lo), "{set:?}");
                    assert_eq!(first + dz, index(sx.lo, sy.lo, sz.hi), "{set:?}");
                    assert_eq!(first + dx + dy + dz, index(sx.hi, sy.hi, sz.hi));
                }
                for axis in Axis::ALL {
                    let d = interp.dims(OperatorSet::Face(axis));
                    let mut ijk = st.centre.map(|c| c.lo as usize);
                    ijk[axis.index()] = st.nearest_face[axis.index()] as usize;
                    let n = ijk[0] + d[0] * (ijk[1] + d[1] * ijk[2]);
                    assert_eq!(st.flux_first[axis.index()] as usize, n, "{axis:?}");
                }
            });
        }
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
