//! A step that leaves a cell filled with particles (θp ≥ 1, no room left
//! for the fluid) stops the run with a diagnostic naming the cell and the
//! cause, instead of going on with a floored θf. The stress suite's box
//! started at θp = 0.7 > θcp = 0.6 everywhere has cells above 1 from its
//! random seeding on.

use std::path::Path;

use mppic_core::{CaseFile, Simulation, SimulationError};

#[test]
fn an_overfilled_cell_stops_the_run_and_says_why() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../cases/stress/overpacked-box.ron");
    let (case, text) = CaseFile::read(&path).expect("reads");
    case.validate(&text, &path).expect("valid");
    let mut sim = Simulation::new(case).expect("sets up");
    let err = sim
        .step()
        .expect_err("the first step leaves a cell above θp = 1");
    let SimulationError::Overfilled {
        cell,
        volume_fraction,
        ..
    } = &err
    else {
        panic!("expected Overfilled, got {err}");
    };
    assert!(*volume_fraction >= 1.0, "θp {volume_fraction}");
    let at = sim.grid().cell_index(cell[0], cell[1], cell[2]);
    assert_eq!(sim.volume_fraction().as_slice()[at], *volume_fraction);
    assert_eq!(
        sim.volume_fraction().max(),
        *volume_fraction,
        "the fullest cell is named"
    );
    let message = err.to_string();
    for part in ["overfilled", "θf ≤ 0", "close pack 0.6", "reduce time.step"] {
        assert!(message.contains(part), "{message}");
    }
}
