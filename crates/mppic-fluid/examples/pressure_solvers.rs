//! Measure the pressure solvers on the 7-point operator of the problem B
//! grids with a factor-3 coefficient jump across the mid plane (z), one
//! reference cell pinned: iterations and ms to a relative residual of 1e-8.
//!
//! `cargo run -p mppic-fluid --release --example pressure_solvers`

use std::time::Instant;

use mppic_fluid::{PressureSolver, PressureSystem, SolverControl};

#[path = "../benches/common/jump_operator.rs"]
mod jump_operator;
use jump_operator::{compatible_rhs, fill_jump_operator};

fn main() {
    let control = SolverControl {
        relative_tolerance: 1e-8,
        absolute_tolerance: 0.0,
        max_iterations: 5000,
    };
    let args: Vec<String> = std::env::args().collect();
    let with_cholesky = args.iter().any(|a| a == "--cholesky");
    // `--repeat N`: median of N warm solves (default 1).
    let repeats = args
        .iter()
        .position(|a| a == "--repeat")
        .and_then(|i| args.get(i + 1))
        .and_then(|v| v.parse::<usize>().ok())
        .unwrap_or(1)
        .max(1);
    let only_mg = args.iter().any(|a| a == "--multigrid-only");
    for dims in [[40, 40, 80], [50, 50, 90], [15, 15, 40], [24, 24, 14]] {
        let mut kinds = vec![PressureSolver::MultigridCg];
        if !only_mg {
            kinds.push(PressureSolver::JacobiCg);
        }
        if with_cholesky {
            kinds.push(PressureSolver::SparseCholesky);
        }
        for kind in kinds {
            let mut sys = PressureSystem::new(dims, kind).unwrap();
            fill_jump_operator(&mut sys.op);
            let n: usize = dims.iter().product();
            let b = compatible_rhs(dims);
            if let Some(mg) = sys.multigrid_mut() {
                // Tuning knobs: MG_SWEEPS, MG_SCALE.
                if let Some(s) = std::env::var("MG_SWEEPS").ok().and_then(|v| v.parse().ok()) {
                    mg.sweeps = s;
                }
                if let Some(s) = std::env::var("MG_SCALE").ok().and_then(|v| v.parse().ok()) {
                    mg.coarse_scale = s;
                }
            }
            let t0 = Instant::now();
            let ok = sys.prepare();
            let setup = t0.elapsed().as_secs_f64() * 1e3;
            let mut x = vec![0.0; n];
            let t1 = Instant::now();
            let out = sys.solve(&b, &mut x, &control);
            let solve = t1.elapsed().as_secs_f64() * 1e3;
            // Repeated solves (warm caches, same operator): the median.
            let mut times = Vec::new();
            let mut out2 = out;
            for _ in 0..repeats {
                x.fill(0.0);
                let t2 = Instant::now();
                out2 = sys.solve(&b, &mut x, &control);
                times.push(t2.elapsed().as_secs_f64() * 1e3);
            }
            times.sort_by(f64::total_cmp);
            let solve2 = times[times.len() / 2];
            println!(
                "{:?} {:>12?}: ok={ok} levels={} setup {setup:7.2} ms, solve {solve:8.2} ms / median {solve2:8.2} ms, {} it, rel res {:.1e} (conv {})",
                dims,
                kind,
                sys.multigrid_depth(),
                out.iterations,
                out2.residual / out2.initial_residual,
                out2.converged
            );
            let _ = out;
        }
    }
}
