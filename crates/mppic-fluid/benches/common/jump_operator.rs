//! The pressure operator shared by the pressure-solve bench and the
//! `pressure_solvers` example: the 7-point operator of a 10 × 10 × 20 cm box
//! (problem B's) whose couplings triple across the mid plane in z, as θf/ρ
//! does across problem B's interface, with one cell tied to a reference
//! pressure; and a compatible right-hand side with a smooth and a rough
//! part.

use mppic_fluid::Stencil;

/// Fill `op` (any cell counts) with the jump operator.
pub fn fill_jump_operator(op: &mut Stencil) {
    let [nx, ny, nz] = op.dims;
    let h = [0.1 / nx as f64, 0.1 / ny as f64, 0.2 / nz as f64];
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                let c = i + nx * (j + ny * k);
                let s = if k >= nz / 2 { 3.0 } else { 1.0 };
                op.cx[c] = if i + 1 < nx {
                    s * h[1] * h[2] / h[0]
                } else {
                    0.0
                };
                op.cy[c] = if j + 1 < ny {
                    s * h[0] * h[2] / h[1]
                } else {
                    0.0
                };
                op.cz[c] = if k + 1 < nz {
                    (if k + 1 == nz / 2 { 2.0 } else { s }) * h[0] * h[1] / h[2]
                } else {
                    0.0
                };
            }
        }
    }
    // No boundary terms but the reference-cell tie.
    op.diag.fill(0.0);
    op.add_couplings_to_diagonal();
    op.diag[0] *= 2.0;
}

/// A right-hand side of zero sum on `dims` cells.
pub fn compatible_rhs(dims: [usize; 3]) -> Vec<f64> {
    let [nx, ny, nz] = dims;
    let n = nx * ny * nz;
    let mut b: Vec<f64> = (0..n)
        .map(|c| ((c as f64) * 0.37).sin() + ((c / (nx * ny)) as f64 * 0.2).cos())
        .collect();
    let mean = b.iter().sum::<f64>() / n as f64;
    b.iter_mut().for_each(|v| *v -= mean);
    b
}
