//! Criterion benchmarks of the fluid solver:
//! - `fluid_step/…`: one full fluid step on the problem B grids (40 × 40 × 80
//!   and 50 × 50 × 90, 10 × 10 × 20 cm) with the particle sums of its
//!   suspension, from the settled hydrostatic state;
//! - `pressure_solve/…`: the pressure solve alone (multigrid CG to a
//!   relative residual of 1e−8, one warm solve per iteration of the bench)
//!   on the problem B grids and problem C's 15 × 15 × 40, on an operator
//!   whose couplings triple across the mid plane, with one reference cell.

use criterion::{criterion_group, criterion_main, Criterion};
use mppic_fluid::*;
use mppic_grid::BoundaryLayout;

#[path = "common/problem_b.rs"]
mod problem_b;
use problem_b::{coupling, problem_b};

#[path = "common/jump_operator.rs"]
mod jump_operator;
use jump_operator::{compatible_rhs, fill_jump_operator};

fn fluid_step(c: &mut Criterion) {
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

fn pressure_solve(c: &mut Criterion) {
    let control = SolverControl {
        relative_tolerance: 1e-8,
        absolute_tolerance: 0.0,
        max_iterations: 500,
    };
    for dims in [[40, 40, 80], [50, 50, 90], [15, 15, 40]] {
        let mut sys = PressureSystem::new(dims, PressureSolver::MultigridCg).unwrap();
        fill_jump_operator(&mut sys.op);
        assert!(sys.prepare(), "the jump operator is positive definite");
        let b = compatible_rhs(dims);
        let mut x = vec![0.0; b.len()];
        let first = sys.solve(&b, &mut x, &control);
        assert!(first.converged, "{first:?}");
        eprintln!("{dims:?} pressure solve: {} iterations", first.iterations);
        let name = format!("{}x{}x{}", dims[0], dims[1], dims[2]);
        c.bench_function(&format!("pressure_solve/{name}/MultigridCg"), |bench| {
            bench.iter(|| {
                x.fill(0.0);
                sys.solve(&b, &mut x, &control)
            })
        });
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10);
    targets = fluid_step, pressure_solve
}
criterion_main!(benches);
