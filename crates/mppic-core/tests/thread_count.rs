//! A run gives the same bits for any thread count: every parallel stage
//! (drag, the coloured scatters, the fluid solve, the θp predictor's fixed
//! parts, the update's per-chunk force sums and contact reactions) fixes its
//! order of additions independently of how rayon splits the work.

mod common;

use mppic_core::simulation::Simulation;

/// 40 steps of the resting bed with stress, the predictor and force chains,
/// the parcels and the fluid state after them.
fn run(threads: usize) -> (mppic_particles::Parcels, Vec<f64>) {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("thread pool");
    pool.install(|| {
        let case = common::resting_bed(&common::stress("ForceChain"));
        let mut sim = Simulation::new(case).expect("sets up");
        for _ in 0..40 {
            sim.step().expect("steps");
        }
        (
            sim.parcels().clone(),
            sim.fluid().pressure.as_slice().to_vec(),
        )
    })
}

#[test]
fn same_bits_for_one_two_and_three_threads() {
    let (parcels_1, pressure_1) = run(1);
    // The bed has moved (a test of a run that stood still proves nothing).
    assert!(parcels_1.velocity.iter().any(|v| v.length() > 1e-6));
    for threads in [2, 3] {
        let (parcels, pressure) = run(threads);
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
