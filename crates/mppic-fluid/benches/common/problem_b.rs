//! The problem B setup shared by the fluid bench and the step-timing
//! example: the grid and the particle sums of its suspension.

use mppic_fluid::Coupling;
use mppic_grid::Grid;

/// The problem B box (10 × 10 × 20 cm) with `cells` cells.
pub fn problem_b(cells: [usize; 3]) -> Grid {
    Grid::from_extent(cells, [0.1, 0.1, 0.2], [0.0; 3]).unwrap()
}

/// Particle sums of a θp = 0.2, ρp = 10 suspension in the upper half,
/// D = 1e5 /s, at rest (problem B, case 1).
pub fn coupling(grid: &Grid, dt: f64) -> Coupling {
    let mut c = Coupling::zeros(grid);
    let (theta_p, rho_p, d) = (0.2, 10.0, 1e5);
    let r = 1.0 + d * dt;
    let vol = grid.cell_volume();
    let nz = grid.cells()[2];
    macro_rules! fill {
        ($f:expr, $axis:expr, $g:expr) => {{
            let f = &mut $f;
            for n in 0..f.drag.len() {
                let ijk = f.drag.ijk_of(n);
                let kz = ijk[2];
                let upper = if $axis == 2 {
                    kz > nz / 2
                } else {
                    kz >= nz / 2
                };
                let boundary = ijk[$axis] == 0 || ijk[$axis] == grid.cells()[$axis];
                if !upper {
                    continue;
                }
                let om = if boundary { 0.5 * vol } else { vol };
                let v = theta_p * om;
                f.particle_volume[n] = v;
                f.pressure_volume[n] = v / r;
                f.drag[n] = rho_p * v * d / r;
                f.source[n] = rho_p * v * d * (dt * $g) / r;
                if !boundary {
                    f.flux_drag[n] = theta_p * vol * d * dt / r;
                    f.flux_pressure[n] = theta_p * vol * dt / (rho_p * r);
                    f.flux_explicit[n] = theta_p * vol * (dt * $g) / r;
                }
            }
        }};
    }
    fill!(c.x, 0, 0.0);
    fill!(c.y, 1, 0.0);
    fill!(c.z, 2, -9.8);
    c
}
