//! `Simulation::volume_mismatch`: how far each step's change of the mapped
//! θp departs from the particle flux its pressure equation assumed (the
//! drag-only velocity u* of Eq. 28). A bed packed on the floor of a closed
//! box: the limiter stops parcels the pressure equation let fall, so the
//! mismatch is far larger with the particle stress than without it (where
//! only the walls and the difference between the top-hat flux and the
//! trilinear map remain). Zero before the first step and after a restore.

mod common;

use mppic_core::Simulation;

fn case(stress: bool) -> mppic_core::CaseFile {
    common::resting_bed(&if stress {
        common::stress("Discarded")
    } else {
        String::new()
    })
}

/// Largest per-step mismatch over steps 1–50.
fn worst(stress: bool) -> f64 {
    let mut sim = Simulation::new(case(stress)).expect("sets up");
    assert_eq!(
        sim.volume_mismatch().0,
        0.0,
        "nothing to compare before a step"
    );
    let mut worst = 0.0f64;
    for _ in 0..50 {
        let d = sim.step().expect("steps");
        assert_eq!(d.volume_mismatch, sim.volume_mismatch().0);
        worst = worst.max(d.volume_mismatch);
    }
    let snapshot = sim.snapshot();
    sim.restore(snapshot).expect("restores");
    assert_eq!(
        sim.volume_mismatch().0,
        0.0,
        "nothing to compare after a restore"
    );
    worst
}

#[test]
fn the_limiter_moves_volume_the_pressure_equation_did_not_see() {
    let (free, stopped) = (worst(false), worst(true));
    // Measured: 1.7e-3 without the stress, 1.07e-2 with it.
    assert!(free.is_finite() && stopped.is_finite());
    assert!(
        stopped > 3.0 * free,
        "with the limiter {stopped:.2e}, without {free:.2e}"
    );
}
