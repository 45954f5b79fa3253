//! Scatter (parcel → grid, Eq. 17 and the sums of Eq. 47) and gather
//! (grid → parcel, Eqs. 20 and 22) for one parcel.

use mppic_grid::{Axis, BoundaryLayout, FaceFields, Grid, Side};

use crate::row::RowWeights;
use crate::stencil::{Interpolator, OperatorSet, ParcelStencil};

/// Grid value at a parcel, Σ_ξ S_ξ Q_ξ (Eq. 20). With `field` a gradient
/// stored on faces this is Eq. (22), the interpolated gradient.
///
/// Each row of two x-neighbours is read as one pair (`row.rs`); the
/// sum is the same, in the same order, as the scalar
/// `w_lo · Q_lo + w_hi · Q_hi` per row, then y, then z.
///
/// # Panics
/// If the support reaches past the end of `field` (a field of the wrong set).
#[inline(always)]
pub fn gather(interp: &Interpolator, set: OperatorSet, st: &ParcelStencil, field: &[f64]) -> f64 {
    let [sx, sy, sz] = st.axes(set);
    let [dx, dy, dz] = interp.node_steps(set);
    let (first, last) = interp.support(set, st);
    assert!(
        last < field.len(),
        "gather: the support leaves the field (a stencil of another grid?)"
    );
    let ptr = field.as_ptr();
    if dx == 1 {
        let wx = RowWeights::new(sx.w_lo, sx.w_hi);
        // SAFETY: every node of the rows is at or below `last`, which is
        // inside `field`.
        let rows = unsafe {
            [
                ptr.add(first),
                ptr.add(first + dy),
                ptr.add(first + dz),
                ptr.add(first + dy + dz),
            ]
        };
        // SAFETY: as above.
        return unsafe { wx.trilinear(rows, (sy.w_lo, sy.w_hi), (sz.w_lo, sz.w_hi)) };
    }
    // SAFETY: as above.
    let row = |r: usize| unsafe { sx.w_lo * *ptr.add(r) + sx.w_hi * *ptr.add(r + dx) };
    sz.w_lo * (sy.w_lo * row(first) + sy.w_hi * row(first + dy))
        + sz.w_hi * (sy.w_lo * row(first + dz) + sy.w_hi * row(first + dy + dz))
}

/// [`gather`] of several fields of one set at one parcel: the stencil's
/// node indices and weights are worked out once and each field is read
/// with them. Each result is the same bits as [`gather`] of that field.
/// (`gather` is not written as this with one field: measured, that made
/// the gather of `benches/map_and_back.rs` about a third slower.)
///
/// # Panics
/// If the support reaches past the end of any of the fields.
#[inline(always)]
pub fn gather_many<const K: usize>(
    interp: &Interpolator,
    set: OperatorSet,
    st: &ParcelStencil,
    fields: [&[f64]; K],
) -> [f64; K] {
    let [sx, sy, sz] = st.axes(set);
    let [dx, dy, dz] = interp.node_steps(set);
    // Plain loops, not `map`: an array's `map` is not always inlined (into
    // a caller compiled for other instructions, say), and then each field
    // is a call.
    let mut out = [0.0; K];
    if dx != 1 {
        for (o, f) in out.iter_mut().zip(fields) {
            *o = gather(interp, set, st, f);
        }
        return out;
    }
    let (first, last) = interp.support(set, st);
    let shortest = fields.iter().map(|f| f.len()).min().unwrap_or(usize::MAX);
    assert!(
        last < shortest,
        "gather: the support leaves the field (a stencil of another grid?)"
    );
    let wx = RowWeights::new(sx.w_lo, sx.w_hi);
    let rows = [first, first + dy, first + dz, first + dy + dz];
    for (o, field) in out.iter_mut().zip(fields) {
        let ptr = field.as_ptr();
        // SAFETY: every row's two nodes are at or below `last`, which is
        // inside every field (checked above).
        *o = unsafe {
            wx.trilinear(
                [
                    ptr.add(rows[0]),
                    ptr.add(rows[1]),
                    ptr.add(rows[2]),
                    ptr.add(rows[3]),
                ],
                (sy.w_lo, sy.w_hi),
                (sz.w_lo, sz.w_hi),
            )
        };
    }
    out
}

/// Visit the 8 nodes of the parcel's support in `set` with their weights
/// S_ζ (Eq. 11). Duplicate nodes on one-cell axes come with weight 0.
#[inline(always)]
pub fn for_each_node(
    interp: &Interpolator,
    set: OperatorSet,
    st: &ParcelStencil,
    mut visit: impl FnMut(usize, f64),
) {
    let [sx, sy, sz] = st.axes(set);
    let [dx, dy, dz] = interp.node_steps(set);
    let first = st.first[set.index()] as usize;
    for (oz, wz) in [(0, sz.w_lo), (dz, sz.w_hi)] {
        for (oy, wy) in [(0, sy.w_lo), (dy, sy.w_hi)] {
            let wyz = wy * wz;
            let base = first + oy + oz;
            visit(base, sx.w_lo * wyz);
            visit(base + dx, sx.w_hi * wyz);
        }
    }
}

/// Add `value · S_ζ` to every node ζ of the parcel's support in `field`
/// (Eq. 17 with `value = n V / Ω`, or the sums of Eq. 47). With a parcel's
/// implicit coefficient as `value` this is the product rule, Eq. (19).
#[inline(always)]
pub fn scatter(
    interp: &Interpolator,
    set: OperatorSet,
    st: &ParcelStencil,
    field: &mut [f64],
    value: f64,
) {
    let ptr = field.as_mut_ptr();
    // SAFETY: `for_each_row` checks that every node is inside `field`, and
    // `field` is borrowed mutably for the whole call.
    let paired = for_each_row(interp, set, st, 0..field.len(), |n, w| unsafe {
        w.add_scaled(ptr.add(n), value)
    });
    if !paired {
        for_each_node(interp, set, st, |n, w| field[n] += w * value);
    }
}

/// Visit the four rows of two x-neighbours of the parcel's support in `set`
/// (z outer, then y, as [`for_each_node`]): the index of each row's `lo`
/// node and the x weights scaled by the row's `S_y · S_z`, so that row node
/// `q` gets exactly the weight `for_each_node` gives it. Returns `false`,
/// visiting nothing, when the x stencil is not two adjacent nodes (the
/// centre set on a one-cell axis).
///
/// # Panics
/// If a node of the support lies outside `allowed` (node indices grow with
/// every axis's `lo` → `hi`, so checking the first and the last node covers
/// all eight).
#[inline(always)]
pub(crate) fn for_each_row(
    interp: &Interpolator,
    set: OperatorSet,
    st: &ParcelStencil,
    allowed: std::ops::Range<usize>,
    mut visit: impl FnMut(usize, RowWeights),
) -> bool {
    let [sx, sy, sz] = st.axes(set);
    let [dx, dy, dz] = interp.node_steps(set);
    if dx != 1 {
        return false;
    }
    let (first, last) = interp.support(set, st);
    assert!(
        first >= allowed.start && last < allowed.end,
        "scatter outside the allowed nodes: a stencil of another grid, or parcels not grouped by cell layer"
    );
    let wx = RowWeights::new(sx.w_lo, sx.w_hi);
    for (oz, wz) in [(0, sz.w_lo), (dz, sz.w_hi)] {
        for (oy, wy) in [(0, sy.w_lo), (dy, sy.w_hi)] {
            visit(first + oy + oz, wx.scaled(wy * wz));
        }
    }
    true
}

/// Per face node of each face set, the multiplier of the top-hat flux
/// operator W: 1 on interior faces; on boundary faces 2 × open fraction where
/// parcels may leave (the nearest-face interval there is a half cell), and 0
/// on walls and velocity inlets (parcels reflect: no particle volume crosses).
#[derive(Debug, Clone, PartialEq)]
pub struct FluxWeights {
    /// Multipliers on the x-, y- and z-face sets: exactly 1 off the
    /// boundary layers (the flux scatters rely on it).
    faces: FaceFields,
}

impl FluxWeights {
    /// Weights for `grid` with the boundary `layout`.
    pub fn new(grid: &Grid, layout: &BoundaryLayout) -> Self {
        let mut faces = FaceFields::zeros(grid);
        faces.fill(1.0);
        for side in Side::ALL {
            let axis = side.axis();
            let [a, b] = side.plane_axes();
            let (values, dims) = faces.component_mut(axis);
            let layer = side.face_layer(grid);
            let (na, nb, boundary) = layout.side_faces(side);
            for ib in 0..nb {
                for ia in 0..na {
                    let mut ijk = [0usize; 3];
                    ijk[axis.index()] = layer;
                    ijk[a.index()] = ia;
                    ijk[b.index()] = ib;
                    let n = ijk[0] + dims[0] * (ijk[1] + dims[1] * ijk[2]);
                    let face = boundary[ia + na * ib];
                    values[n] = if layout.kind_of(face).lets_parcels_out() {
                        2.0 * face.open_fraction
                    } else {
                        0.0
                    };
                }
            }
        }
        Self { faces }
    }

    /// The multipliers of the face set normal to `axis`.
    #[inline]
    pub fn of(&self, axis: Axis) -> &[f64] {
        self.faces.component(axis).0
    }
}

/// Visit the 4 top-hat flux nodes of the parcel on the face set normal to
/// `axis`: the nearest face along `axis` times the centre-node hats across
/// it. The weight passed excludes the [`FluxWeights`] multiplier.
#[inline(always)]
pub fn for_each_flux_node(
    interp: &Interpolator,
    axis: Axis,
    st: &ParcelStencil,
    mut visit: impl FnMut(usize, f64),
) {
    let steps = interp.node_steps(OperatorSet::Face(axis));
    let [b, c] = axis.others().map(|x| x.index());
    let first = st.flux_first[axis.index()] as usize;
    let (sb, sc) = (st.centre[b], st.centre[c]);
    for (oc, wc) in [(0, sc.w_lo), (steps[c], sc.w_hi)] {
        for (ob, wb) in [(0, sb.w_lo), (steps[b], sb.w_hi)] {
            visit(first + ob + oc, wb * wc);
        }
    }
}

/// Visit the 4 flux nodes of the parcel on the face set normal to `axis`
/// with their whole weight W_ζ: the top hat of [`for_each_flux_node`] times
/// the face's [`FluxWeights`] multiplier. A nearest face inside the box is
/// an interior face, whose multiplier is exactly 1 ([`FluxWeights::new`]
/// changes only the boundary layers), so there the hat is passed as it is,
/// with no load of the multipliers: the same weights, bit for bit.
#[inline(always)]
pub fn for_each_weighted_flux_node(
    interp: &Interpolator,
    axis: Axis,
    st: &ParcelStencil,
    weights: &FluxWeights,
    mut visit: impl FnMut(usize, f64),
) {
    let a = axis.index();
    let face = st.nearest_face[a] as usize;
    if face > 0 && face < interp.dims(OperatorSet::Cell)[a] {
        for_each_flux_node(interp, axis, st, visit);
    } else {
        let w = weights.of(axis);
        for_each_flux_node(interp, axis, st, |n, hat| visit(n, w[n] * hat));
    }
}

/// Add `value · W_ζ` to the flux nodes of the parcel on the face set normal
/// to `axis` (see [`for_each_weighted_flux_node`]).
///
/// Summed with `value = n V u_axis`, divided by `h_axis`, this is the
/// particle volume flow rate through each face (m³/s) whose divergence is
/// the rate of change of the cell volume of Eq. (17) for parcels moving at
/// u: the derivative of the centre operator is the top hat (Sec. III.D).
#[inline]
pub fn scatter_flux(
    interp: &Interpolator,
    axis: Axis,
    st: &ParcelStencil,
    weights: &FluxWeights,
    field: &mut [f64],
    value: f64,
) {
    for_each_weighted_flux_node(interp, axis, st, weights, |n, w| field[n] += w * value);
}
