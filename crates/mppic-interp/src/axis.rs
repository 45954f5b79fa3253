//! Directional (one-axis) interpolation operators, Eqs. (12)–(16).

/// The two nodes bracketing a position along one axis, with their weights.
///
/// `w_lo + w_hi = 1` and both are in `[0, 1]`. When the axis has a single
/// centre node, `lo == hi == 0` and `w_hi == 0`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisStencil {
    /// Lower node index.
    pub lo: u32,
    /// Upper node index (`lo + 1`, or `lo` on a one-node axis).
    pub hi: u32,
    /// Weight of the lower node, S_lo (Eq. 16).
    pub w_lo: f64,
    /// Weight of the upper node, S_hi = 1 − S_lo.
    pub w_hi: f64,
}

/// `u` truncated to a node index. Every caller's `u` is a [`AxisMap::unit`]
/// value (or that plus ½, or its lower clamp at 0 minus ½ and clamped
/// again), so it lies in `[0, n + ½]` with `n < 2³¹ − 1` ([`AxisMap::new`]
/// checks the cell count), is never NaN and fits an `i32`: the truncation
/// is one instruction, without the saturating `as`'s checks for NaN and
/// for the range, which this value cannot need, and for whole lanes at
/// once one packed instruction (packed conversions from `f64` go to signed
/// 32-bit integers and back), so the lanes of [`AxisMap::all_lanes`] stay
/// in SIMD registers.
#[inline(always)]
fn lane_index_of(u: f64) -> i32 {
    debug_assert!(
        (0.0..2.0e9).contains(&u),
        "node coordinate {u} out of range"
    );
    // SAFETY: `u` is finite and in `[0, 2³¹)` (see above), where the
    // conversion is defined and equals `u as i32`.
    unsafe { u.to_int_unchecked::<i32>() }
}

/// [`lane_index_of`] of one position, as the `u32` the stencils hold.
#[inline(always)]
fn index_of(u: f64) -> u32 {
    lane_index_of(u) as u32
}

/// How many parcels [`AxisMap::all_lanes`] and
/// [`crate::Interpolator::stencil_block`] take at once.
pub const STENCIL_LANES: usize = 8;

/// [`AxisMap::all`] of [`STENCIL_LANES`] positions along one axis, each
/// quantity as an array over the lanes (structure of arrays): lane `l`
/// holds what [`AxisMap::all`] gives for position `l`. Only what cannot be
/// had from the rest is stored: each lower weight is 1 minus the upper one
/// (so computed in `all` too), the face operator's lower node is the cell
/// and its upper node the next face, and the centre operator's upper node
/// is its lower one plus [`AxisLanes::centre_step`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AxisLanes {
    /// Centre operator: lower node per lane.
    pub centre_lo: [u32; STENCIL_LANES],
    /// Centre operator: weight of the upper node per lane.
    pub centre_w_hi: [f64; STENCIL_LANES],
    /// The cell per lane, which is the face operator's lower node.
    pub cell: [u32; STENCIL_LANES],
    /// Face operator: weight of the upper face per lane.
    pub face_w_hi: [f64; STENCIL_LANES],
    /// The nearest face per lane.
    pub nearest_face: [u32; STENCIL_LANES],
    /// The centre operator's upper node less its lower one: 1, or 0 on an
    /// axis of one cell.
    pub centre_step: u32,
}

impl AxisLanes {
    /// Lane `l` as [`AxisMap::all`] returns it: `(centre, face,
    /// nearest_face, cell)`.
    #[inline(always)]
    pub fn lane(&self, l: usize) -> (AxisStencil, AxisStencil, u32, u32) {
        let (lo, cell) = (self.centre_lo[l], self.cell[l]);
        let (centre_w_hi, face_w_hi) = (self.centre_w_hi[l], self.face_w_hi[l]);
        (
            AxisStencil {
                lo,
                hi: lo + self.centre_step,
                w_lo: 1.0 - centre_w_hi,
                w_hi: centre_w_hi,
            },
            AxisStencil {
                lo: cell,
                hi: cell + 1,
                w_lo: 1.0 - face_w_hi,
                w_hi: face_w_hi,
            },
            self.nearest_face[l],
            cell,
        )
    }
}

/// One axis of the grid as seen by the interpolation: origin, inverse
/// spacing and cell count.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisMap {
    origin: f64,
    inv_h: f64,
    h: f64,
    cells: u32,
}

impl AxisMap {
    /// An axis of `cells` cells of size `h` (m) starting at `origin` (m).
    pub fn new(origin: f64, h: f64, cells: usize) -> Self {
        assert!(
            cells >= 1 && h > 0.0,
            "an axis needs ≥ 1 cell of positive size"
        );
        assert!(
            cells < i32::MAX as usize,
            "an axis needs fewer than 2³¹ − 1 cells"
        );
        Self {
            origin,
            inv_h: 1.0 / h,
            h,
            cells: cells as u32,
        }
    }

    /// Number of cells.
    #[inline]
    pub fn cells(&self) -> usize {
        self.cells as usize
    }

    /// Cell size (m).
    #[inline]
    pub fn h(&self) -> f64 {
        self.h
    }

    /// The position in cell units, clamped to the box `[0, n]` (never NaN:
    /// a NaN position maps to 0, and so does −0).
    #[inline(always)]
    fn unit(&self, x: f64) -> f64 {
        let s = (x - self.origin) * self.inv_h;
        // The lower clamp first, as a comparison that is false for NaN.
        let s = if s > 0.0 { s } else { 0.0 };
        let n = self.cells as f64;
        if s < n {
            s
        } else {
            n
        }
    }

    /// Every directional quantity of one position at once (the position is
    /// converted to cell units once): `(centre, face, nearest_face, cell)`.
    #[inline(always)]
    pub fn all(&self, x: f64) -> (AxisStencil, AxisStencil, u32, u32) {
        let u = self.unit(x);
        let n = self.cells;
        let cell = index_of(u).min(n - 1);
        // u − cell is exact and in [0, 1] (u ∈ [0, n], cell = ⌊u⌋, or n − 1
        // at u = n), so the face weights need no clamp.
        let frac = u - cell as f64;
        let face = AxisStencil {
            lo: cell,
            hi: cell + 1,
            w_lo: 1.0 - frac,
            w_hi: frac,
        };
        let nearest = index_of(u + 0.5).min(n);
        (self.centre_of_unit(u), face, nearest, cell)
    }

    /// [`AxisMap::all`] of [`STENCIL_LANES`] positions `x` (m) at once,
    /// into `out`: each step over all the lanes, so that the compiler can
    /// take the lanes into SIMD registers (a stencil one parcel at a time
    /// is a chain of scalar conversions, about 13 ns a parcel for the three
    /// axes). Lane `l` is the same bits as `all(x[l])`: the clamps are the
    /// same comparisons, and the node indices the same integers, converted
    /// as `i32` here (packed conversions go to and from signed integers;
    /// [`AxisMap::new`] keeps the cell count below 2³¹ − 1).
    #[inline(always)]
    pub fn all_lanes(&self, x: &[f64; STENCIL_LANES], out: &mut AxisLanes) {
        let n = self.cells as i32;
        let top = self.cells as f64;
        let mut u = [0.0; STENCIL_LANES];
        for (u, &x) in u.iter_mut().zip(x) {
            // `unit`, lane by lane.
            let s = (x - self.origin) * self.inv_h;
            let s = if s > 0.0 { s } else { 0.0 };
            *u = if s < top { s } else { top };
        }
        for (l, &u) in u.iter().enumerate() {
            let cell = lane_index_of(u).min(n - 1);
            out.cell[l] = cell as u32;
            out.face_w_hi[l] = u - cell as f64;
            out.nearest_face[l] = lane_index_of(u + 0.5).min(n) as u32;
        }
        if self.cells == 1 {
            // `centre_of_unit`'s one-cell operator: node 0, weight 1.
            out.centre_lo = [0; STENCIL_LANES];
            out.centre_w_hi = [0.0; STENCIL_LANES];
            out.centre_step = 0;
            return;
        }
        for (l, &u) in u.iter().enumerate() {
            let s = u - 0.5;
            let lo = lane_index_of(if s > 0.0 { s } else { 0.0 }).min(n - 2);
            out.centre_lo[l] = lo as u32;
            out.centre_w_hi[l] = (s - lo as f64).clamp(0.0, 1.0);
        }
        out.centre_step = 1;
    }

    /// The centre operator for a position already in cell units.
    #[inline(always)]
    fn centre_of_unit(&self, u: f64) -> AxisStencil {
        let n = self.cells;
        if n == 1 {
            return AxisStencil {
                lo: 0,
                hi: 0,
                w_lo: 1.0,
                w_hi: 0.0,
            };
        }
        // One path for every position on an axis of two or more cells, the
        // half cells at the walls being clamps rather than branches: below
        // the first centre `lo` clamps to 0 and `frac` to 0, past the last
        // `lo` clamps to n − 2 and `frac` to 1, so the whole weight goes to
        // the real node next to the wall (interior positions are untouched
        // by either clamp). The one-cell test above stays a branch: folding
        // it into precomputed factors made the coloured scatter of
        // `benches/map_and_back.rs` about 20 % slower.
        let s = u - 0.5;
        let lo = index_of(if s > 0.0 { s } else { 0.0 }).min(n - 2);
        let frac = (s - lo as f64).clamp(0.0, 1.0);
        AxisStencil {
            lo,
            hi: lo + 1,
            w_lo: 1.0 - frac,
            w_hi: frac,
        }
    }

    /// Cell index containing `x` (the upper boundary belongs to the last cell).
    #[inline]
    pub fn cell(&self, x: f64) -> u32 {
        index_of(self.unit(x)).min(self.cells - 1)
    }

    /// The centre-node operator at `x`: a hat between the bracketing cell
    /// centres, clamped flat in the half cells next to the boundaries.
    #[inline]
    pub fn centre(&self, x: f64) -> AxisStencil {
        self.centre_of_unit(self.unit(x))
    }

    /// The face-node operator at `x`: a hat between the bracketing faces.
    #[inline]
    pub fn face(&self, x: f64) -> AxisStencil {
        let s = self.unit(x);
        let lo = index_of(s).min(self.cells - 1);
        // Exact and in [0, 1], as in `all`.
        let frac = s - lo as f64;
        AxisStencil {
            lo,
            hi: lo + 1,
            w_lo: 1.0 - frac,
            w_hi: frac,
        }
    }

    /// The face nearest to `x`, `0..=n`: the support of the top-hat
    /// derivative of the centre operator (Sec. III.D). A parcel between two
    /// cell centres moves volume between those cells across this face.
    #[inline]
    pub fn nearest_face(&self, x: f64) -> u32 {
        index_of(self.unit(x) + 0.5).min(self.cells)
    }

    /// Derivative of the centre operator at `x` with respect to `x` for the
    /// lower and upper node (1/m): `(−1/h, +1/h)` between centres, `(0, 0)`
    /// in the half cells next to the boundaries (where the operator is flat).
    #[inline]
    pub fn centre_derivative(&self, x: f64) -> (f64, f64) {
        if self.cells == 1 {
            return (0.0, 0.0);
        }
        let s = self.unit(x) - 0.5;
        if s <= 0.0 || s >= (self.cells - 1) as f64 {
            (0.0, 0.0)
        } else {
            (-self.inv_h, self.inv_h)
        }
    }

    /// Derivative of the face operator at `x` (1/m): `(−1/h, +1/h)`.
    #[inline]
    pub fn face_derivative(&self, _x: f64) -> (f64, f64) {
        (-self.inv_h, self.inv_h)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn centre_operator_hand_values() {
        let a = AxisMap::new(0.0, 0.1, 4);
        // Between centres 0.05 and 0.15.
        let s = a.centre(0.075);
        assert_eq!((s.lo, s.hi), (0, 1));
        assert!((s.w_lo - 0.75).abs() < 1e-14 && (s.w_hi - 0.25).abs() < 1e-14);
        // In the half cell next to the lower wall: all to centre 0.
        let s = a.centre(0.02);
        assert_eq!((s.lo, s.w_lo, s.w_hi), (0, 1.0, 0.0));
        // In the upper half cell: all to centre 3.
        let s = a.centre(0.399);
        assert_eq!((s.hi, s.w_hi), (3, 1.0));
        assert_eq!(a.centre_derivative(0.02), (0.0, 0.0));
        assert_eq!(a.centre_derivative(0.2), (-10.0, 10.0));
    }

    #[test]
    fn face_operator_hand_values() {
        let a = AxisMap::new(1.0, 0.5, 3);
        let s = a.face(1.6);
        assert_eq!((s.lo, s.hi), (1, 2));
        assert!((s.w_hi - 0.2).abs() < 1e-14);
        let s = a.face(2.5);
        assert_eq!((s.lo, s.hi, s.w_hi), (2, 3, 1.0));
        assert_eq!(a.nearest_face(1.0), 0);
        assert_eq!(a.nearest_face(1.3), 1);
        assert_eq!(a.nearest_face(2.5), 3);
    }

    #[test]
    fn all_at_once_agrees_with_each_operator() {
        for n in [1usize, 2, 5] {
            let a = AxisMap::new(-0.3, 0.1, n);
            for i in -20..=(n as i32 * 40 + 20) {
                let x = -0.3 + i as f64 * 0.0025;
                let (c, f, near, cell) = a.all(x);
                assert_eq!(c, a.centre(x));
                assert_eq!(f, a.face(x));
                assert_eq!(near, a.nearest_face(x));
                assert_eq!(cell, a.cell(x));
            }
        }
    }

    #[test]
    fn one_cell_axis_puts_everything_on_its_centre() {
        let a = AxisMap::new(0.0, 1.0, 1);
        for x in [0.0, 0.3, 0.5, 0.9, 1.0] {
            let s = a.centre(x);
            assert_eq!((s.lo, s.hi, s.w_lo, s.w_hi), (0, 0, 1.0, 0.0));
        }
    }

    #[test]
    fn outside_and_nan_positions_are_clamped_not_out_of_bounds() {
        let a = AxisMap::new(0.0, 1.0, 5);
        for x in [-3.0, 7.0, f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let c = a.centre(x);
            let f = a.face(x);
            assert!(c.hi < 5 && f.hi <= 5 && a.nearest_face(x) <= 5);
            assert!((c.w_lo + c.w_hi - 1.0).abs() < 1e-15);
            assert!((f.w_lo + f.w_hi - 1.0).abs() < 1e-15);
        }
    }
}
