//! `Simulation::volume_mismatch`: how far each step's change of the mapped
//! θp departs from the particle flux its pressure equation assumed (the
//! drag-only velocity u* of Eq. 28). A bed packed on the floor of a closed
//! box: the limiter stops parcels the pressure equation let fall, so the
//! mismatch is far larger with the particle stress than without it (where
//! only the walls and the difference between the top-hat flux and the
//! trilinear map remain). Zero before the first step and after a restore.

use std::path::Path;

use mppic_core::{CaseFile, Simulation};

fn case(stress: bool) -> CaseFile {
    let stress = if stress {
        r#"stress: Some(Stress(
        model: HarrisCrighton((solid_pressure: 10.0, exponent: 3.0, close_pack: 0.6, epsilon: 1.0e-7)),
        limiter: StressLimiter(restitution: 0.0, mean_velocity: Zero),
        predictor: true,
    )),"#
    } else {
        ""
    };
    let text = format!(
        r#"Case(
    name: "packed-bed",
    description: "a packed bed on the floor of a closed box",
    domain: Domain(cells: (4, 4, 20), size: (0.04, 0.04, 0.20)),
    gravity: (0.0, 0.0, -9.81),
    fluid: Fluid(density: 1.2, viscosity: 1.8e-5),
    species: [Species(name: "sand", density: 2500.0, radius: Single(radius: 2.5e-4))],
    initial: [
        Region(species: "sand", min: (0, 0, 0), max: (0.04, 0.04, 0.10), volume_fraction: 0.58,
               parcels: 8000, placement: UniformRandom(seed: 3)),
    ],
    drag: Snider2001,
    {stress}
    walls: WallReflection(normal_restitution: 0.0, tangential_retention: 1.0),
    time: Time(step: 0.001, end: 1.0),
)"#
    );
    let path = Path::new("packed-bed.ron");
    let case = CaseFile::parse(&text, path).expect("parses");
    case.validate(&text, path).expect("valid");
    case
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
