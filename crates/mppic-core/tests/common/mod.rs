//! Cases shared by the integration tests.

#![allow(dead_code)] // each test binary uses part of this

use std::path::Path;

use glam::DVec3;
use mppic_core::{CaseFile, Simulation};

/// Parse and validate a case written in a test.
pub fn parse(text: &str, name: &str) -> CaseFile {
    let path = Path::new(name);
    let case = CaseFile::parse(text, path).expect("parses");
    case.validate(text, path).expect("valid");
    case
}

/// Harris–Crighton stress (Ps 10 Pa, β 3, θcp 0.6) with the walls'-frame
/// limiter and the given `reaction`, as a case file's `stress:` entry.
pub fn stress(reaction: &str) -> String {
    format!(
        r#"stress: Some(Stress(
        model: HarrisCrighton((solid_pressure: 10.0, exponent: 3.0, close_pack: 0.6, epsilon: 1.0e-7)),
        limiter: StressLimiter(restitution: 0.0, mean_velocity: Zero, reaction: {reaction}),
        predictor: true,
    )),"#
    )
}

/// A bed of 250 µm sand seeded at θp 0.58 in the lower half of a closed
/// 4 × 4 × 20 box (1 cm cells) under gravity, paper drag, 8000 parcels;
/// `stress` is the case's `stress:` entry ([`stress`]) or "" for none.
pub fn resting_bed(stress: &str) -> CaseFile {
    parse(&bed_text(stress, ""), "resting-bed.ron")
}

/// The text of [`resting_bed`]'s case, with `boundaries` (a case file's
/// `boundaries: [...],` entry, or "" for a closed box) added.
pub fn bed_text(stress: &str, boundaries: &str) -> String {
    format!(
        r#"Case(
    name: "resting-bed",
    description: "a packed bed on the floor of a box",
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
    {boundaries}
    walls: WallReflection(normal_restitution: 0.0, tangential_retention: 1.0),
    time: Time(step: 0.001, end: 1.0),
)"#
    )
}

/// Run `case` for `steps` steps and measure over the steps from `from` on:
/// (rms over parcels and steps of `speed` of each parcel velocity (m/s), the
/// walls' mean force on the parcels along z (N), the weight at the end (N),
/// for g = 9.81 m/s²).
pub fn settle(
    case: CaseFile,
    steps: usize,
    from: usize,
    speed: fn(DVec3) -> f64,
) -> (f64, f64, f64) {
    let mut sim = Simulation::new(case).expect("sets up");
    let (mut sum_sq, mut samples, mut walls) = (0.0, 0usize, 0.0);
    for step in 0..steps {
        let d = sim.step().expect("steps");
        if step >= from {
            let p = sim.parcels();
            sum_sq += p.velocity.iter().map(|&u| speed(u).powi(2)).sum::<f64>() / p.len() as f64;
            samples += 1;
            walls += d.particle_forces.walls.z;
        }
    }
    let weight = sim.last_diagnostics().mass_inside * 9.81;
    (
        (sum_sq / samples as f64).sqrt(),
        walls / samples as f64,
        weight,
    )
}
