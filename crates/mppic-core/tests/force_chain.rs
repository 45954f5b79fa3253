//! Force chains (`ContactReaction::ForceChain`): a packed bed resting on
//! the floor of a closed box under gravity. Every step the limiter stops
//! the bed's parcels from falling into the denser cells below them. With
//! `DenserNeighbour` each stop is handed one cell down as a velocity kick,
//! which the next step's limiter stops again: the bed at rest reports a
//! parcel speed that is not motion. With `ForceChain` the stops pass down
//! through the cells that are themselves pressing, to the floor, in the
//! step they happen.

mod common;

use mppic_core::Simulation;

// Measured: rms 3.1e-2 m/s handed one cell on, 1.7e-3 chained; the floor
// carries 2.16 of the bed's 2.28 N.

/// (rms vertical parcel velocity over steps 300–400 (m/s), the floor's
/// mean force on the parcels over those steps (N), the bed's weight (N)).
fn run(reaction: &str) -> (f64, f64, f64) {
    let mut sim = Simulation::new(common::resting_bed(&common::stress(reaction))).expect("sets up");
    let (mut sum_sq, mut samples, mut floor) = (0.0, 0usize, 0.0);
    for step in 0..400 {
        let d = sim.step().expect("steps");
        if step >= 300 {
            let p = sim.parcels();
            sum_sq += p.velocity.iter().map(|u| u.z * u.z).sum::<f64>() / p.len() as f64;
            samples += 1;
            floor += d.particle_forces.walls.z;
        }
    }
    let weight = sim.last_diagnostics().mass_inside * 9.81;
    (
        (sum_sq / samples as f64).sqrt(),
        floor / samples as f64,
        weight,
    )
}

#[test]
fn a_resting_bed_hands_its_weight_to_the_floor_without_kicks() {
    let (kicked, _, _) = run("DenserNeighbour");
    let (chained, floor, weight) = run("ForceChain");
    assert!(
        chained < 0.2 * kicked,
        "chains leave less pending velocity: {chained:.2e} against {kicked:.2e} m/s"
    );
    assert!(
        floor > 0.8 * weight && floor < weight,
        "with no gas flow the floor carries the weight, less the raw stress's share: {floor:.3} of {weight:.3} N"
    );
}
