//! Coulomb friction in a resting bed (`stress.friction`, issue 9): a bed
//! that rests on its floor comes to rest and hands its weight to the floor,
//! while a bed that the gas lifts is not held.

mod common;

use glam::DVec3;
use mppic_core::{CaseFile, Simulation};

const FRICTION: &str = "friction: Some(Friction(coefficient: 0.5, onset: 0.3)),";

/// The stress entry of `common::stress("ForceChain")`, with `extra` added.
fn stress(extra: &str) -> String {
    common::stress("ForceChain").replace("predictor: true,", &format!("predictor: true,\n{extra}"))
}

/// The 4 × 4 × 20 box of `common::resting_bed` with air entering through
/// the floor at `inlet` m/s and a 0 Pa opening at the top.
fn gas_bed(stress: &str, inlet: f64) -> CaseFile {
    let boundaries = format!(
        r#"boundaries: [
        Patch(name: "distributor", side: ZMin, kind: VelocityInlet(superficial_velocity: {inlet})),
        Patch(name: "top", side: ZMax, kind: PressureOpening(pressure: 0.0)),
    ],"#
    );
    common::parse(&common::bed_text(stress, &boundaries), "gas-bed.ron")
}

/// (rms parcel speed over steps 200–300 (m/s), the walls' mean force on
/// the parcels along z over those steps (N), the bed's weight (N)).
fn rest(case: CaseFile) -> (f64, f64, f64) {
    common::settle(case, 300, 200, DVec3::length)
}

#[test]
fn a_bed_below_minimum_fluidization_comes_to_rest() {
    // Measured: rms 2.7e-3 m/s without friction (gas at 0.1 m/s), 0 with.
    let (moving, _, _) = rest(gas_bed(&stress(""), 0.1));
    let (resting, walls, weight) = rest(gas_bed(&stress(FRICTION), 0.1));
    eprintln!("U = 0.1: rms {moving:.3e} m/s without friction, {resting:.3e} with");
    assert!(
        moving > 1e-3,
        "without friction the bed creeps: {moving:.2e} m/s"
    );
    assert!(
        resting < 1e-4,
        "friction holds it: {resting:.2e} m/s against {moving:.2e}"
    );
    // The gas carries part of the weight; the floor (through friction and
    // the limiter's chains) the rest, and never more than all of it.
    assert!(
        walls > 0.1 * weight && walls < weight,
        "{walls:.3} of {weight:.3} N"
    );
}

#[test]
fn a_closed_box_bed_rests_on_its_floor() {
    let (resting, walls, weight) = rest(common::resting_bed(&stress(FRICTION)));
    assert!(resting < 1e-4, "{resting:.2e} m/s");
    // Less the share DΔt/(1 + DΔt) that the implicit drag of Eq. (38)
    // books with the fluid before friction acts (measured: 2.206 of 2.276 N).
    assert!(
        walls > 0.95 * weight && walls < weight,
        "the floor carries the weight: {walls:.4} of {weight:.4} N"
    );
}

#[test]
fn friction_does_not_hold_a_bed_the_gas_lifts() {
    // At 0.6 m/s (about 3 U_mf) the gas lifts the bed: its mass centre
    // rises by 0.2 s with friction as without.
    let height = |sim: &Simulation| {
        let p = sim.parcels();
        p.position.iter().map(|x| x.z).sum::<f64>() / p.len() as f64
    };
    for extra in ["", FRICTION] {
        let mut sim = Simulation::new(gas_bed(&stress(extra), 0.6)).expect("sets up");
        let start = height(&sim);
        for _ in 0..200 {
            sim.step().expect("steps");
        }
        let now = height(&sim);
        assert!(
            now > start + 0.01,
            "friction `{extra}`: {start:.4} → {now:.4} m"
        );
    }
}

#[test]
fn friction_leaves_a_bed_just_above_minimum_fluidization_to_the_gas() {
    // At 0.25 m/s (above U_mf = 0.226 m/s at θp 0.55) the gas carries the
    // bed: friction must not freeze its lower half onto the distributor.
    // Measured: rms 2.08e-2 m/s in the lower half without friction, 2.10e-2
    // with.
    let lower_rms = |extra: &str| {
        let mut sim = Simulation::new(gas_bed(&stress(extra), 0.25)).expect("sets up");
        let (mut sum_sq, mut count) = (0.0, 0usize);
        for step in 0..300 {
            sim.step().expect("steps");
            if step >= 200 {
                let p = sim.parcels();
                for (x, u) in p.position.iter().zip(&p.velocity) {
                    if x.z < 0.05 {
                        sum_sq += u.length_squared();
                        count += 1;
                    }
                }
            }
        }
        (sum_sq / count.max(1) as f64).sqrt()
    };
    let (free, with) = (lower_rms(""), lower_rms(FRICTION));
    eprintln!("U = 0.25, lower half: rms {free:.3e} without friction, {with:.3e} with");
    assert!(with > 0.5 * free, "{with:.2e} against {free:.2e} m/s");
}

#[test]
fn friction_needs_the_predictor() {
    let stress = common::stress("ForceChain").replace(
        "predictor: true,",
        &format!("predictor: false,\n{FRICTION}"),
    );
    let text = common::bed_text(&stress, "");
    let path = std::path::Path::new("no-predictor.ron");
    let parsed = CaseFile::parse(&text, path).expect("parses");
    let err = parsed
        .validate(&text, path)
        .expect_err("friction without the predictor is refused");
    let message = err.to_string();
    assert!(
        message.contains("friction") && message.contains("predictor"),
        "{message}"
    );
}
