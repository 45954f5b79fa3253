//! Force chains (`ContactReaction::ForceChain`): a packed bed resting on
//! the floor of a closed box under gravity. Every step the limiter stops
//! the bed's parcels from falling into the denser cells below them. With
//! `DenserNeighbour` each stop is handed one cell down as a velocity kick,
//! which the next step's limiter stops again: the bed at rest reports a
//! parcel speed that is not motion. With `ForceChain` the stops pass down
//! through the cells that are themselves pressing, to the floor, in the
//! step they happen.

mod common;

// Measured: rms 3.1e-2 m/s handed one cell on, 1.7e-3 chained; the floor
// carries 2.16 of the bed's 2.28 N.

/// (rms vertical parcel velocity over steps 300–400 (m/s), the floor's
/// mean force on the parcels over those steps (N), the bed's weight (N)).
fn run(reaction: &str) -> (f64, f64, f64) {
    common::settle(
        common::resting_bed(&common::stress(reaction)),
        400,
        300,
        |u| u.z,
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
