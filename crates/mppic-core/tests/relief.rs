//! Overpack relief (`stress.relief`, issue 9): a falling bed's overpacked
//! cells are relieved, parcels never leave the box or get lost, a bed at
//! rest is left bit for bit as it is, a relieved bed below minimum
//! fluidization still comes to rest, and a run gives the same bits on one
//! and two threads.

mod common;

use glam::DVec3;
use mppic_core::{CaseFile, Simulation};
use proptest::prelude::*;

const FRICTION: &str = "friction: Some(Friction(coefficient: 0.5, onset: 0.3)),";

/// The shipped bed's relief: ceiling 1.05 θcp = 0.63, tolerance 0.003.
const RELIEF: &str = "relief: Some(OverpackRelief(ceiling: 1.05, tolerance: 0.003, passes: 3)),";

/// θmax + tolerance of [`RELIEF`] for θcp 0.6.
const RELIEVED: f64 = 1.05 * 0.6 + 0.003;

/// `common::stress("ForceChain")` with `extra` entries added.
fn stress(extra: &str) -> String {
    common::stress("ForceChain").replace("predictor: true,", &format!("predictor: true,\n{extra}"))
}

/// The resting bed of `common` (closed 4 × 4 × 20 box, 1 cm cells) with
/// `parcels` parcels seeded at random (`seed`) at `volume_fraction`, lifted
/// to 0.08–0.18 m when `falling` (it then falls onto the floor), and the
/// given stress entry.
fn bed(stress: &str, parcels: usize, seed: u64, volume_fraction: f64, falling: bool) -> CaseFile {
    let mut text = common::bed_text(stress, "")
        .replace("parcels: 8000", &format!("parcels: {parcels}"))
        .replace("seed: 3", &format!("seed: {seed}"))
        .replace(
            "volume_fraction: 0.58",
            &format!("volume_fraction: {volume_fraction}"),
        );
    if falling {
        let placed = "min: (0, 0, 0), max: (0.04, 0.04, 0.10)";
        assert!(text.contains(placed));
        text = text.replace(placed, "min: (0, 0, 0.08), max: (0.04, 0.04, 0.18)");
    }
    common::parse(&text, "relief-bed.ron")
}

fn inside(sim: &Simulation) -> bool {
    let lo = DVec3::from_array(sim.grid().origin());
    let hi = DVec3::from_array(sim.grid().upper());
    sim.parcels()
        .position
        .iter()
        .all(|x| x.cmpge(lo).all() && x.cmple(hi).all())
}

/// Steps of the falling bed (2000 parcels, about 12 per cell, so random
/// placement leaves cells up to θp 0.9): the largest cell θp after each
/// step from the sixth on, and the simulation. From the second step every
/// cell's parcels fall faster than one step of free fall, so all are
/// relieved; three passes a step take the largest cell 0.906 → 0.719 →
/// 0.664 → 0.643 → 0.635 → 0.633 over steps 1–6 (measured).
fn fall(relief: &str, steps: usize, seed: u64) -> (Vec<f64>, Simulation) {
    let mut sim = Simulation::new(bed(&stress(relief), 2000, seed, 0.58, true)).expect("sets up");
    let mut largest = Vec::new();
    for step in 1..=steps {
        sim.step().expect("steps");
        if step >= 6 {
            largest.push(sim.volume_fraction().max());
        }
    }
    (largest, sim)
}

#[test]
fn a_falling_bed_is_kept_under_the_ceiling() {
    let (plain, plain_sim) = fall("", 30, 3);
    let (relieved, sim) = fall(RELIEF, 30, 3);
    let most = |v: &[f64]| v.iter().copied().fold(0.0, f64::max);
    eprintln!(
        "largest cell θp, steps 6–30: {:.4} without relief, {:.4} with",
        most(&plain),
        most(&relieved)
    );
    assert!(most(&plain) > 0.7, "the test needs overpacked cells");
    assert!(
        most(&relieved) <= RELIEVED,
        "{} above {RELIEVED}",
        most(&relieved)
    );
    // Nothing lost, nothing outside: the same parcels, the same mapped
    // volume (Eq. 17's folded weights sum to one inside the box).
    assert_eq!(sim.parcels().len(), plain_sim.parcels().len());
    assert!(inside(&sim));
    let (a, b) = (
        plain_sim.volume_fraction().sum(),
        sim.volume_fraction().sum(),
    );
    assert!((a - b).abs() <= 1e-12 * a, "{a} against {b}");
}

#[test]
fn a_resting_bed_is_left_alone() {
    // The closed-box bed at rest on its floor (friction holds it): its
    // seeded cells reach θp 0.7 and more, but nothing there moves, so the
    // relief does nothing and the run keeps its bits.
    let extra = format!("{FRICTION}\n{RELIEF}");
    let mut plain = Simulation::new(bed(&stress(FRICTION), 8000, 3, 0.58, false)).expect("sets up");
    let mut relieved =
        Simulation::new(bed(&stress(&extra), 8000, 3, 0.58, false)).expect("sets up");
    assert!(plain.volume_fraction().max() > RELIEVED);
    for _ in 0..100 {
        let d = relieved.step().expect("steps");
        assert_eq!(d.relieved_cells, 0);
        plain.step().expect("steps");
    }
    assert!(plain.parcels() == relieved.parcels());
}

#[test]
fn a_relieved_bed_below_minimum_fluidization_comes_to_rest() {
    // The friction test's gas bed (air at 0.1 m/s through the floor), with
    // the relief as the fluidized-bed case has it.
    let boundaries = r#"boundaries: [
        Patch(name: "distributor", side: ZMin, kind: VelocityInlet(superficial_velocity: 0.1)),
        Patch(name: "top", side: ZMax, kind: PressureOpening(pressure: 0.0)),
    ],"#;
    let text = common::bed_text(&stress(&format!("{FRICTION}\n{RELIEF}")), boundaries);
    let case = common::parse(&text, "relieved-gas-bed.ron");
    let (rms, _, _) = common::settle(case, 300, 200, DVec3::length);
    eprintln!("relieved bed at U = 0.1: rms {rms:.3e} m/s");
    assert!(rms < 1e-4, "{rms:.2e} m/s");
}

/// 30 steps of the falling bed on `threads` threads: the parcels and the
/// cells relieved over the run.
fn run(threads: usize) -> (mppic_particles::Parcels, usize) {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("thread pool");
    pool.install(|| {
        let mut sim = Simulation::new(bed(&stress(RELIEF), 2000, 5, 0.58, true)).expect("sets up");
        let mut relieved = 0;
        for _ in 0..30 {
            relieved += sim.step().expect("steps").relieved_cells;
        }
        (sim.parcels().clone(), relieved)
    })
}

#[test]
fn the_same_bits_on_one_and_two_threads() {
    let (one, relieved) = run(1);
    // The relief acted during the run (a run it never touched proves
    // nothing about it).
    assert!(relieved > 0, "no cell was relieved");
    let (two, _) = run(2);
    assert!(one == two, "parcels differ with 2 threads");
}

#[test]
fn a_ceiling_below_close_pack_is_refused_with_its_place() {
    let low = "relief: Some(OverpackRelief(ceiling: 0.98)),";
    let text = common::bed_text(&stress(low), "");
    let path = std::path::Path::new("low-ceiling.ron");
    let parsed = CaseFile::parse(&text, path).expect("parses");
    let message = parsed
        .validate(&text, path)
        .expect_err("a ceiling below θcp is refused")
        .to_string();
    let line = text
        .lines()
        .position(|l| l.contains("OverpackRelief"))
        .expect("the entry")
        + 1;
    assert!(
        message.contains("low-ceiling.ron")
            && message.contains(&format!(":{line}"))
            && message.contains("relief.ceiling")
            && message.contains("1 ≤ ceiling ≤ 1.5"),
        "{message}"
    );
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(12))]

    /// Whatever the placement, the relief keeps every parcel in the box and
    /// the mapped volume as it was, and the falling bed's moving cells end
    /// each step under the ceiling.
    #[test]
    fn relief_keeps_parcels_in_the_box(seed in 0u64..1000, volume_fraction in 0.3f64..0.6, parcels in 1500usize..3000) {
        let case = |relief: &str| bed(&stress(relief), parcels, seed, volume_fraction, true);
        let mut plain = Simulation::new(case("")).expect("sets up");
        let mut sim = Simulation::new(case(RELIEF)).expect("sets up");
        for _ in 0..10 {
            // A placement that fills a cell past θp = 1 stops the run at its
            // first step, by design and before the relief can act (nothing
            // moves yet); such a draw says nothing about the relief.
            prop_assume!(plain.step().is_ok());
            sim.step().expect("steps");
        }
        prop_assert_eq!(sim.parcels().len(), plain.parcels().len());
        prop_assert!(inside(&sim));
        let (a, b) = (plain.volume_fraction().sum(), sim.volume_fraction().sum());
        prop_assert!((a - b).abs() <= 1e-12 * a);
        prop_assert!(sim.volume_fraction().max() <= RELIEVED, "{}", sim.volume_fraction().max());
    }
}
