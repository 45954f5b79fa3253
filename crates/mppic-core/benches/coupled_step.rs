//! Criterion benchmark of the whole coupled step (drag, coupling map, fluid
//! solve, particle stress, update and move, sort) on the shipped cases of
//! problems C (162,057 parcels, 15 × 15 × 40 cells) and B case 1 (530,000
//! parcels, 40 × 40 × 80 cells), after a few warm steps; each iteration of
//! the bench advances the run by one step. `cargo xtask bench` prints the
//! same step stage by stage.

use std::path::PathBuf;

use criterion::{criterion_group, criterion_main, Criterion};
use mppic_core::{CaseFile, Simulation};

/// A shipped case, read and validated as `mppic run` does.
fn shipped(name: &str) -> CaseFile {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../cases")
        .join(name);
    CaseFile::load(&path).unwrap_or_else(|e| panic!("{e}")).0
}

fn coupled_step(c: &mut Criterion) {
    for (name, file, warm) in [
        ("C", "gravity-settling.ron", 20),
        ("B1", "rayleigh-taylor-a0.47.ron", 5),
    ] {
        let mut sim = Simulation::new(shipped(file)).unwrap_or_else(|e| panic!("{file}: {e}"));
        for _ in 0..warm {
            sim.step().unwrap_or_else(|e| panic!("{file}: {e}"));
        }
        c.bench_function(&format!("coupled_step/{name}"), |b| {
            b.iter(|| sim.step().unwrap_or_else(|e| panic!("{file}: {e}")))
        });
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10);
    targets = coupled_step
}
criterion_main!(benches);
