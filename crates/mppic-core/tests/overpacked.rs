//! Cells that stay overpacked (θp above `OVERPACK_FACTOR` θcp, or ≥ 1) for
//! more than `OVERPACK_STEPS` steps stop the run with a diagnostic naming
//! the cell and the cause, instead of going on with a state the stress
//! model cannot produce (and, past θp = 1, a floored θf). The stress
//! suite's box started at θp = 0.7 > 1.2 θcp = 0.72 in places never gets
//! below that limit.

use std::path::Path;

use mppic_core::{CaseFile, Simulation, SimulationError, OVERPACK_STEPS};

#[test]
fn an_overpacked_cell_stops_the_run_and_says_why() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../cases/stress/overpacked-box.ron");
    let (case, text) = CaseFile::read(&path).expect("reads");
    case.validate(&text, &path).expect("valid");
    let mut sim = Simulation::new(case).expect("sets up");
    let mut steps = 0;
    let err = loop {
        match sim.step() {
            Ok(d) => {
                steps += 1;
                assert_eq!(d.overpacked_steps, steps, "overfilled at every step");
                assert!(
                    steps <= OVERPACK_STEPS,
                    "it stops after {OVERPACK_STEPS} steps"
                );
            }
            Err(e) => break e,
        }
    };
    assert_eq!(
        steps, OVERPACK_STEPS,
        "the stop comes at the step after the limit"
    );
    let SimulationError::Overpacked {
        cell,
        volume_fraction,
        ..
    } = &err
    else {
        panic!("expected Overpacked, got {err}");
    };
    assert!(
        *volume_fraction > sim.overpack_limit() && (sim.overpack_limit() - 0.72).abs() < 1e-12,
        "θp {volume_fraction} against the limit {}",
        sim.overpack_limit()
    );
    let at = sim.grid().cell_index(cell[0], cell[1], cell[2]);
    assert_eq!(sim.volume_fraction().as_slice()[at], *volume_fraction);
    let message = err.to_string();
    for part in [
        "overpacked",
        "1.2 × close pack 0.6 = 0.7200",
        "reduce time.step",
    ] {
        assert!(message.contains(part), "{message}");
    }
}
