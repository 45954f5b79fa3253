//! Parcels that leave through an opening are removed, step by step, and
//! their mass is booked as the outflow: none is left outside the box, none
//! inside is lost.

mod common;

use mppic_core::{CaseFile, Simulation};

/// The sand of `common::resting_bed` seeded dilute (θp 0.05, 8,000 parcels:
/// four of `update_parcels`' chunks) in the lower half of its 4 × 4 × 20
/// box, falling through a 0 Pa floor opening, so that it leaves a few
/// parcels at a time over many steps.
fn falling_out() -> CaseFile {
    let floor = r#"boundaries: [
        Patch(name: "floor", side: ZMin, kind: PressureOpening(pressure: 0.0)),
    ],"#;
    let packed = common::bed_text("", floor);
    let dilute = packed.replace("volume_fraction: 0.58", "volume_fraction: 0.05");
    assert_ne!(dilute, packed, "the bed's text took the dilute seeding");
    common::parse(&dilute, "falling-out.ron")
}

#[test]
fn parcels_that_leave_are_removed_and_booked() {
    let mut sim = Simulation::new(falling_out()).expect("sets up");
    let initial = sim.parcels().len();
    let initial_mass = sim.last_diagnostics().mass_inside;
    let size = sim.grid().extent();
    let (mut left, mut steps_with_leavers, mut fewest) = (0, 0, usize::MAX);
    for _ in 0..150 {
        let d = sim.step().expect("steps");
        left += d.left;
        if d.left > 0 {
            steps_with_leavers += 1;
            fewest = fewest.min(d.left);
        }
        let p = sim.parcels();
        assert_eq!(p.len(), initial - left, "step {}: parcels kept", d.step);
        // A parcel that reaches the floor leaves at its crossing point
        // (z = 0): one still there was not removed.
        if let Some(n) = (0..p.len()).find(|&n| {
            let x = p.position[n].to_array();
            (0..3).any(|a| !(0.0..=size[a]).contains(&x[a])) || x[2] <= 0.0
        }) {
            panic!(
                "step {}: parcel {n} at {:?} left the box but was kept",
                d.step, p.position[n]
            );
        }
        assert!(
            d.mass_imbalance.abs() <= 1e-12 * initial_mass,
            "step {}: mass imbalance {:e} of {initial_mass:e} kg",
            d.step,
            d.mass_imbalance
        );
    }
    let d = sim.last_diagnostics();
    eprintln!(
        "{left} of {initial} parcels left in {steps_with_leavers} steps, fewest {fewest} in a step"
    );
    // Measured: all 8,000 left, in 147 of the 150 steps, one in the fewest.
    assert!(left > initial / 10, "only {left} of {initial} parcels left");
    assert!(
        steps_with_leavers > 20,
        "they left in {steps_with_leavers} steps"
    );
    assert!(fewest <= 3, "steps with a few leavers: fewest {fewest}");
    let booked = d.mass_out;
    let lost = initial_mass - d.mass_inside;
    assert!(
        (booked - lost).abs() <= 1e-12 * initial_mass,
        "outflow {booked:e} kg against {lost:e} kg gone from the box"
    );
}
