//! Project tasks: `cargo xtask verify [--quick|--sweep]`.

mod metrics;

use std::path::PathBuf;
use std::time::Instant;

use mppic_core::{CaseFile, Simulation};

fn load(name: &str) -> CaseFile {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../cases")
        .join(name);
    let (case, text) = CaseFile::read(&path).unwrap_or_else(|e| panic!("{e}"));
    case.validate(&text, &path)
        .unwrap_or_else(|e| panic!("{e}"));
    case
}

fn profile_z(sim: &Simulation) -> (Vec<f64>, Vec<f64>) {
    let g = sim.grid();
    let p = metrics::plane_average(sim.volume_fraction().as_slice(), g.cells(), 2);
    let z = metrics::centres(g.cells()[2], g.spacing()[2], g.origin()[2]);
    (p, z)
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let end: f64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(0.35);
    let mut case = load("gravity-settling.ron");
    case.time.end = end;
    let started = Instant::now();
    let mut sim = Simulation::new(case).unwrap();
    let marks = [0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.5, 1.0, 2.0, 4.0, 8.0];
    let mut max_cell_after = 0.0f64;
    let mut max_plane_after = 0.0f64;
    while sim.time() < end - 1e-9 {
        let d = sim.step().unwrap();
        let (p, z) = profile_z(&sim);
        if d.time > 0.3 - 1e-9 {
            max_cell_after = max_cell_after.max(d.max_volume_fraction);
            max_plane_after = max_plane_after.max(p.iter().cloned().fold(0.0, f64::max));
        }
        if marks.iter().any(|m| (m - d.time).abs() < 1e-9) {
            println!(
                "t={:.3} interface(0.15)={:?} bedtop(0.3)={:?} maxcell={:.4} maxplane={:.4} mass_imb={:.2e} cont={:.2e} wall={:.1}s",
                d.time,
                metrics::crossing_from_above(&p, &z, 0.15),
                metrics::crossing_from_above(&p, &z, 0.3),
                d.max_volume_fraction,
                p.iter().cloned().fold(0.0, f64::max),
                d.mass_imbalance,
                d.continuity_residual,
                started.elapsed().as_secs_f64()
            );
        }
    }
    println!("after 0.3 s: max cell {max_cell_after:.4}, max plane {max_plane_after:.4}");
    let (p, _) = profile_z(&sim);
    println!(
        "final profile: {:?}",
        p.iter()
            .map(|v| (v * 1000.0).round() / 1000.0)
            .collect::<Vec<_>>()
    );
}
