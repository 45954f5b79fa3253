//! Criterion benchmarks: one full fluid step and the pressure solve alone on
//! the problem B grids (40 × 40 × 80 and 50 × 50 × 90, 10 × 10 × 20 cm),
//! with a factor-3 jump of the coefficients across the mid plane.

use criterion::{criterion_group, criterion_main, Criterion};
use mppic_fluid::*;
use mppic_grid::BoundaryLayout;

#[path = "common/problem_b.rs"]
mod problem_b;
use problem_b::{coupling, problem_b};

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
