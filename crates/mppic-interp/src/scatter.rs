//! Scatter (parcel → grid, Eq. 17 and the sums of Eq. 47) and gather
//! (grid → parcel, Eqs. 20 and 22) for one parcel.

use mppic_grid::{Axis, BoundaryLayout, FaceFields, Grid, Side};

use crate::stencil::{Interpolator, OperatorSet, ParcelStencil};

/// Grid value at a parcel, Σ_ξ S_ξ Q_ξ (Eq. 20). With `field` a gradient
/// stored on faces this is Eq. (22), the interpolated gradient.
#[inline(always)]
pub fn gather(interp: &Interpolator, set: OperatorSet, st: &ParcelStencil, field: &[f64]) -> f64 {
    let [sx, sy, sz] = st.axes(set);
    let d = interp.dims(set);
    let (nx, nxy) = (d[0], d[0] * d[1]);
    let row = |ky: u32, kz: u32| {
        let base = ky as usize * nx + kz as usize * nxy;
        sx.w_lo * field[base + sx.lo as usize] + sx.w_hi * field[base + sx.hi as usize]
    };
    sz.w_lo * (sy.w_lo * row(sy.lo, sz.lo) + sy.w_hi * row(sy.hi, sz.lo))
        + sz.w_hi * (sy.w_lo * row(sy.lo, sz.hi) + sy.w_hi * row(sy.hi, sz.hi))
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
    let d = interp.dims(set);
    let (nx, nxy) = (d[0], d[0] * d[1]);
    for (kz, wz) in [(sz.lo, sz.w_lo), (sz.hi, sz.w_hi)] {
        for (ky, wy) in [(sy.lo, sy.w_lo), (sy.hi, sy.w_hi)] {
            let wyz = wy * wz;
            let base = ky as usize * nx + kz as usize * nxy;
            visit(base + sx.lo as usize, sx.w_lo * wyz);
            visit(base + sx.hi as usize, sx.w_hi * wyz);
        }
    }
}

/// Add `value · S_ζ` to every node ζ of the parcel's support in `field`
/// (Eq. 17 with `value = n V / Ω`, or the sums of Eq. 47). With a parcel's
/// implicit coefficient as `value` this is the product rule, Eq. (19).
#[inline]
pub fn scatter(
    interp: &Interpolator,
    set: OperatorSet,
    st: &ParcelStencil,
    field: &mut [f64],
    value: f64,
) {
    for_each_node(interp, set, st, |n, w| field[n] += w * value);
}

/// Per face node of each face set, the multiplier of the top-hat flux
/// operator W: 1 on interior faces; on boundary faces 2 × open fraction where
/// parcels may leave (the nearest-face interval there is a half cell), and 0
/// on walls and velocity inlets (parcels reflect: no particle volume crosses).
#[derive(Debug, Clone, PartialEq)]
pub struct FluxWeights {
    /// Multipliers on the x-, y- and z-face sets.
    pub faces: FaceFields,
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
    let d = interp.dims(OperatorSet::Face(axis));
    let strides = [1, d[0], d[0] * d[1]];
    let a = axis.index();
    let [b, c] = axis.others().map(|x| x.index());
    let base_a = st.nearest_face[a] as usize * strides[a];
    let (sb, sc) = (st.centre[b], st.centre[c]);
    for (kc, wc) in [(sc.lo, sc.w_lo), (sc.hi, sc.w_hi)] {
        for (kb, wb) in [(sb.lo, sb.w_lo), (sb.hi, sb.w_hi)] {
            visit(
                base_a + kb as usize * strides[b] + kc as usize * strides[c],
                wb * wc,
            );
        }
    }
}

/// Add `value · W_ζ` to the flux nodes of the parcel on the face set normal
/// to `axis` (see [`for_each_flux_node`]), times the face's [`FluxWeights`]
/// multiplier.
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
    let w = weights.of(axis);
    for_each_flux_node(interp, axis, st, |n, hat| field[n] += w[n] * hat * value);
}
