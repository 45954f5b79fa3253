//! Gradients of the interpolation operators (Secs. III.C–D).

use crate::stencil::{Interpolator, ParcelStencil};
use glam::DVec3;

/// ∇S_ζ at the parcel for the 8 cell-centre nodes of its stencil (1/m), in
/// the node order of [`Interpolator::nodes`] for the cell set. Along each
/// axis the derivative of the linear hat is a top hat, ∓1/h between the two
/// centres and 0 in the half cells next to the boundaries (Sec. III.D); the
/// other two factors are the ordinary hats (Eq. 24).
pub fn centre_gradient_weights(
    interp: &Interpolator,
    st: &ParcelStencil,
    position: DVec3,
) -> [DVec3; 8] {
    let p = position.to_array();
    let d = [0, 1, 2].map(|a| {
        interp
            .axis(mppic_grid::Axis::ALL[a])
            .centre_derivative(p[a])
    });
    let [sx, sy, sz] = st.centre;
    let mut out = [DVec3::ZERO; 8];
    let mut n = 0;
    for (wz, dz) in [(sz.w_lo, d[2].0), (sz.w_hi, d[2].1)] {
        for (wy, dy) in [(sy.w_lo, d[1].0), (sy.w_hi, d[1].1)] {
            for (wx, dx) in [(sx.w_lo, d[0].0), (sx.w_hi, d[0].1)] {
                out[n] = DVec3::new(dx * wy * wz, wx * dy * wz, wx * wy * dz);
                n += 1;
            }
        }
    }
    out
}
