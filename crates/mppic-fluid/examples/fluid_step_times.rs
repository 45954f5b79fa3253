//! Time warm fluid steps (MultigridCg) on the problem B grids with the
//! bench's suspension: median and minimum of repeated steps.
//!
//! `cargo run -p mppic-fluid --release --example fluid_step_times [-- N]`

use std::time::Instant;

use mppic_fluid::*;
use mppic_grid::BoundaryLayout;

#[path = "../benches/common/problem_b.rs"]
mod problem_b;
use problem_b::{coupling, problem_b};

fn main() {
    let reps: usize = std::env::args()
        .nth(1)
        .and_then(|v| v.parse().ok())
        .unwrap_or(10);
    let dt = 2e-3;
    for cells in [[40, 40, 80], [50, 50, 90], [15, 15, 40]] {
        let grid = problem_b(cells);
        let boundary = BoundaryLayout::walls(&grid);
        let coupling = coupling(&grid, dt);
        let mut fluid = FluidSolver::new(
            &grid,
            &boundary,
            FluidProperties { density: 1.0 },
            FluidSettings::default(),
        )
        .unwrap();
        let mut state = FluidState::at_rest(&grid);
        let first = fluid
            .step(&mut state, &coupling, [0.0, 0.0, -9.8], dt)
            .unwrap();
        let mut times = Vec::new();
        let mut report = first;
        let mut s = state.clone();
        for _ in 0..reps {
            s.clone_from(&state);
            let t0 = Instant::now();
            report = fluid.step(&mut s, &coupling, [0.0, 0.0, -9.8], dt).unwrap();
            times.push(t0.elapsed().as_secs_f64() * 1e3);
        }
        times.sort_by(f64::total_cmp);
        println!(
            "{cells:?}: digest {:016x}, step median {:.2} ms, min {:.2} ms; first step: {} outer, {} p-it; warm: {} outer, {} p-it, mom {:?}",
            digest(&s),
            times[times.len() / 2],
            times[0],
            first.outer_iterations,
            first.pressure_iterations,
            report.outer_iterations,
            report.pressure_iterations,
            report.momentum_iterations
        );
    }
}

/// Bit pattern digest of a state (for comparing runs across thread counts).
#[allow(dead_code)]
fn digest(s: &FluidState) -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    let mut eat = |v: &[f64]| {
        for x in v {
            h = (h ^ x.to_bits()).wrapping_mul(0x0100_0000_01b3);
        }
    };
    eat(s.pressure.as_slice());
    for f in [
        &s.velocity.x.as_slice(),
        &s.velocity.y.as_slice(),
        &s.velocity.z.as_slice(),
    ] {
        eat(f);
    }
    h
}
