//! Criterion benchmarks: one full fluid step and the pressure solve alone on
//! the problem B grids (40 × 40 × 80 and 50 × 50 × 90, 10 × 10 × 20 cm),
//! with a factor-3 jump of the coefficients across the mid plane.

use criterion::{criterion_group, criterion_main, Criterion};
use mppic_fluid::*;
use mppic_grid::{BoundaryLayout, Grid};

fn problem_b(cells: [usize; 3]) -> Grid {
    Grid::from_extent(cells, [0.1, 0.1, 0.2], [0.0; 3]).unwrap()
}

/// Particle sums of a θp = 0.2, ρp = 10 suspension in the upper half,
/// D = 1e5 /s, at rest (problem B, case 1).
fn coupling(grid: &Grid, dt: f64) -> Coupling {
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

fn bench(c: &mut Criterion) {
    let dt = 2e-3;
    for cells in [[40, 40, 80], [50, 50, 90]] {
        let grid = problem_b(cells);
        let boundary = BoundaryLayout::walls(&grid);
        let coupling = coupling(&grid, dt);
        let name = format!("{}x{}x{}", cells[0], cells[1], cells[2]);
        for solver in [PressureSolver::MultigridCg, PressureSolver::JacobiCg] {
            let settings = FluidSettings {
                pressure_solver: solver,
                ..FluidSettings::default()
            };
            let mut fluid =
                FluidSolver::new(&grid, &boundary, FluidProperties { density: 1.0 }, settings)
                    .unwrap();
            let mut state = FluidState::at_rest(&grid);
            // Settle to the hydrostatic state first: the benchmark then
            // measures a warm step, as in a run.
            let report = fluid
                .step(&mut state, &coupling, [0.0, 0.0, -9.8], dt)
                .unwrap();
            eprintln!("{name} {solver:?} first step: {report:?}");
            c.bench_function(&format!("fluid_step/{name}/{solver:?}"), |b| {
                b.iter(|| {
                    let mut s = state.clone();
                    fluid.step(&mut s, &coupling, [0.0, 0.0, -9.8], dt).unwrap()
                })
            });
        }
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10);
    targets = bench
}
criterion_main!(benches);
