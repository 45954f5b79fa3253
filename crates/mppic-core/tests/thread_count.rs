//! A run gives the same bits for any thread count: every parallel stage
//! (drag, the coloured scatters, the fluid solve, the θp predictor's fixed
//! parts, the update's per-chunk force sums and contact reactions) fixes its
//! order of additions independently of how rayon splits the work.

mod common;

use mppic_core::simulation::Simulation;

/// `steps` steps of `case` on `threads` threads: the parcels and the fluid
/// pressure after them.
fn run(
    case: &mppic_core::CaseFile,
    steps: usize,
    threads: usize,
) -> (mppic_particles::Parcels, Vec<f64>) {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("thread pool");
    pool.install(|| {
        let mut sim = Simulation::new(case.clone()).expect("sets up");
        for _ in 0..steps {
            sim.step().expect("steps");
        }
        (
            sim.parcels().clone(),
            sim.fluid().pressure.as_slice().to_vec(),
        )
    })
}

/// 40 steps of the resting bed with stress, the predictor and force chains
/// on 4 × 4 × 20 cells, and 15 of a looser bed (θp 0.3, 40,000 parcels)
/// widened to 16 × 16 × 20 cells: a grid of 5,120 cells, too small for
/// rayon's parallel fluid passes, whose outer iterations run on a
/// two-thread team.
#[test]
fn same_bits_for_one_two_and_three_threads() {
    let stress = common::stress("ForceChain");
    let narrow = common::resting_bed(&stress);
    let wide = common::bed_text(&stress, "")
        .replace(
            "cells: (4, 4, 20), size: (0.04, 0.04, 0.20)",
            "cells: (16, 16, 20), size: (0.16, 0.16, 0.20)",
        )
        .replace(
            "max: (0.04, 0.04, 0.10), volume_fraction: 0.58,\n               parcels: 8000",
            "max: (0.16, 0.16, 0.10), volume_fraction: 0.3,\n               parcels: 40000",
        );
    assert!(wide.contains("cells: (16, 16, 20)") && wide.contains("parcels: 40000"));
    let wide = common::parse(&wide, "wide-bed.ron");
    for (case, steps) in [(narrow, 40), (wide, 15)] {
        same_bits(&case, steps);
    }
}

fn same_bits(case: &mppic_core::CaseFile, steps: usize) {
    let (parcels_1, pressure_1) = run(case, steps, 1);
    // The bed has moved (a test of a run that stood still proves nothing).
    assert!(parcels_1.velocity.iter().any(|v| v.length() > 1e-6));
    for threads in [2, 3] {
        let (parcels, pressure) = run(case, steps, threads);
        assert!(
            parcels == parcels_1,
            "parcels differ with {threads} threads"
        );
        let same = pressure
            .iter()
            .zip(&pressure_1)
            .all(|(a, b)| a.to_bits() == b.to_bits());
        assert!(same, "pressure differs with {threads} threads");
    }
}
