//! End to end through the built binary: `mppic run` on the quickstart case
//! and on a tiny closed box, reading the recording back with the project's
//! reader; `mppic check`; `mppic export --vtk`.

mod common;

use std::path::Path;

use common::{mppic, root, scratch, write, TINY_BOX};
use mppic_core::CaseFile;
use mppic_record::Reader;

/// Checks a finished closed-box recording against its case: metadata,
/// one diagnostics record per step, frames with θp on every cell, parcels of
/// the last frame as in the last diagnostics, and constant parcel mass.
fn check_recording(path: &Path, case: &CaseFile, case_text: &str) {
    let reader = Reader::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert!(reader.is_complete(), "the recording was not closed cleanly");
    let meta = reader.metadata().expect("run metadata");
    assert_eq!(meta.case_name, case.name);
    assert_eq!(
        meta.case_text, case_text,
        "the metadata holds the case file"
    );
    assert_eq!(meta.grid.cells, case.domain.cells);

    let steps = ((case.time.end - case.time.start) / case.time.step).round() as usize;
    let diags = reader.diagnostics();
    assert_eq!(diags.len(), steps, "one diagnostics record per step");
    for (i, d) in diags.iter().enumerate() {
        assert_eq!(d.step, i as u64 + 1, "diagnostics in step order");
        assert!(d.max_volume_fraction.is_finite() && d.max_volume_fraction <= 1.0);
        assert!(d.continuity_residual.is_finite());
    }
    let m0 = diags[0].mass_inside;
    assert!(m0 > 0.0, "parcel mass inside the box");
    for d in diags {
        assert!(
            (d.mass_inside - m0).abs() <= 1e-12 * m0,
            "step {}: mass inside {} changed from {m0} in a closed box",
            d.step,
            d.mass_inside
        );
        assert_eq!(
            (d.mass_in, d.mass_out),
            (0.0, 0.0),
            "nothing enters or leaves"
        );
    }

    let frames = reader.frames();
    assert!(frames.len() >= 2, "at least the initial and a later frame");
    assert_eq!(frames[0].step, 0, "frame 0 is the initial state");
    assert!(
        frames.windows(2).all(|w| w[1].time > w[0].time),
        "frame times increase"
    );
    let cells: usize = case.domain.cells.iter().product();
    for info in &frames {
        let frame = reader.read_frame(info.index).expect("frame");
        let theta = frame
            .field("particle_volume_fraction")
            .expect("θp in every frame");
        assert_eq!(theta.len(), cells, "θp has nx·ny·nz values");
        assert!(theta
            .iter()
            .all(|t| t.is_finite() && (0.0..=1.0).contains(t)));
    }
    let last = reader.read_frame(frames.len() - 1).expect("last frame");
    let last_diag = diags.last().expect("diagnostics");
    assert_eq!(
        last.step, last_diag.step,
        "the last frame is at the last step"
    );
    assert_eq!(
        last.parcels.len() as u64,
        last_diag.parcels,
        "parcels in the last frame = parcels of the last diagnostics"
    );
    last.parcels
        .check_lengths()
        .expect("parcel arrays of one length");
}

#[test]
fn quickstart_runs_and_reads_back() {
    let out = scratch("quickstart");
    let case_path = root().join("cases/quickstart.ron");
    let run = mppic(&[
        "run",
        case_path.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--threads",
        "2",
    ]);
    assert_eq!(
        run.code,
        Some(0),
        "stdout:\n{}\nstderr:\n{}",
        run.stdout,
        run.stderr
    );
    assert!(run.stdout.contains("200 steps"), "summary: {}", run.stdout);
    assert!(run.stdout.contains("recording:"), "summary: {}", run.stdout);
    let (case, text) = CaseFile::load(&case_path).expect("quickstart.ron");
    check_recording(&out.join("quickstart.mcap"), &case, &text);
    let reader = Reader::open(out.join("quickstart.mcap")).unwrap();
    assert_eq!(reader.read_frame(0).unwrap().parcels.len(), 6000);
    assert_eq!(reader.diagnostics().last().unwrap().parcels, 6000);
}

#[test]
fn tiny_closed_box_runs_and_reads_back() {
    let dir = scratch("tiny-box");
    let case_path = write(&dir, "tiny-box.ron", TINY_BOX);
    let out = dir.join("out");
    let run = mppic(&[
        "run",
        case_path.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--threads",
        "1",
    ]);
    assert_eq!(
        run.code,
        Some(0),
        "stdout:\n{}\nstderr:\n{}",
        run.stdout,
        run.stderr
    );
    let (case, text) = CaseFile::load(&case_path).expect("tiny box");
    assert_eq!(text, TINY_BOX);
    check_recording(&out.join("tiny-box.mcap"), &case, &text);
    let reader = Reader::open(out.join("tiny-box.mcap")).unwrap();
    // interval 0.005 s = 5 steps of 1 ms: frames at steps 0, 5, 10.
    let steps: Vec<u64> = reader.frames().iter().map(|f| f.step).collect();
    assert_eq!(steps, [0, 5, 10]);
    assert_eq!(reader.diagnostics().last().unwrap().parcels, 300);
}

#[test]
fn end_override_shortens_the_run() {
    let dir = scratch("end-override");
    let case_path = write(&dir, "tiny-box.ron", TINY_BOX);
    let out = dir.join("out");
    let run = mppic(&[
        "run",
        case_path.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--end",
        "0.004",
        "--threads",
        "1",
    ]);
    assert_eq!(run.code, Some(0), "stderr:\n{}", run.stderr);
    let reader = Reader::open(out.join("tiny-box.mcap")).unwrap();
    assert_eq!(reader.diagnostics().len(), 4);
}

#[test]
fn check_prints_cells_and_parcels() {
    let case_path = root().join("cases/quickstart.ron");
    let run = mppic(&["check", case_path.to_str().unwrap()]);
    assert_eq!(run.code, Some(0), "stderr:\n{}", run.stderr);
    let line = |key: &str| {
        run.stdout
            .lines()
            .find(|l| l.starts_with(key))
            .unwrap_or_else(|| panic!("no `{key}` line in:\n{}", run.stdout))
            .to_string()
    };
    assert!(line("cells").contains("[5, 5, 10] = 250"), "{}", run.stdout);
    assert!(line("parcels").contains("6000"), "{}", run.stdout);
    assert!(
        line("region 0").contains("particles/parcel"),
        "{}",
        run.stdout
    );
    assert!(line("steps").contains("200"), "{}", run.stdout);

    // Problem A: a lattice of 52,000 parcels on 50 × 5 × 5 cells.
    let case_path = root().join("cases/sedimentation-1d.ron");
    let run = mppic(&["check", case_path.to_str().unwrap()]);
    assert_eq!(run.code, Some(0), "stderr:\n{}", run.stderr);
    assert!(run.stdout.contains("= 1250"), "{}", run.stdout);
    // The lattice rounds the 52,000 parcels of the table to whole cells.
    let parcels: usize = run
        .stdout
        .lines()
        .find_map(|l| l.strip_prefix("parcels"))
        .and_then(|n| n.trim().parse().ok())
        .unwrap_or_else(|| panic!("no parcel count in:\n{}", run.stdout));
    assert!((50_000..=55_000).contains(&parcels), "{}", run.stdout);
}

#[test]
fn export_writes_vtk_files() {
    let dir = scratch("export");
    let case_path = write(&dir, "tiny-box.ron", TINY_BOX);
    let out = dir.join("out");
    let run = mppic(&[
        "run",
        case_path.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--threads",
        "1",
    ]);
    assert_eq!(run.code, Some(0), "stderr:\n{}", run.stderr);
    let recording = out.join("tiny-box.mcap");
    let vtk = dir.join("vtk");
    let run = mppic(&[
        "export",
        recording.to_str().unwrap(),
        "--vtk",
        vtk.to_str().unwrap(),
    ]);
    assert_eq!(run.code, Some(0), "stderr:\n{}", run.stderr);
    let frames = Reader::open(&recording).unwrap().frames();
    for (pvd, stem, ext) in [
        ("fields.pvd", "fields", "vtr"),
        ("parcels.pvd", "parcels", "vtp"),
    ] {
        let collection = std::fs::read_to_string(vtk.join(pvd)).expect(pvd);
        assert!(collection.contains("type=\"Collection\""));
        assert_eq!(collection.matches("<DataSet ").count(), frames.len());
        for f in &frames {
            let file = format!("{stem}_{:06}.{ext}", f.index);
            assert!(
                collection.contains(&format!("file=\"{file}\"")),
                "{pvd}: {file}"
            );
            assert!(
                collection.contains(&format!("timestep=\"{:?}\"", f.time)),
                "{pvd}: time {}",
                f.time
            );
            let body = std::fs::read_to_string(vtk.join(&file)).expect(&file);
            assert!(body.contains("<VTKFile "), "{file} is VTK XML");
        }
    }
    let fields = std::fs::read_to_string(vtk.join("fields_000000.vtr")).unwrap();
    assert!(fields.contains("RectilinearGrid") && fields.contains("particle_volume_fraction"));
    let parcels = std::fs::read_to_string(vtk.join("parcels_000000.vtp")).unwrap();
    assert!(parcels.contains("PolyData") && parcels.contains("NumberOfPoints=\"300\""));
}

#[test]
fn export_rejects_a_missing_or_foreign_file() {
    let dir = scratch("export-bad");
    let vtk = dir.join("vtk");
    let missing = dir.join("no-such-run.mcap");
    let run = mppic(&[
        "export",
        missing.to_str().unwrap(),
        "--vtk",
        vtk.to_str().unwrap(),
    ]);
    assert_eq!(run.code, Some(2), "stderr:\n{}", run.stderr);
    assert!(run.stderr.contains("no-such-run.mcap"), "{}", run.stderr);

    let foreign = write(&dir, "notes.mcap", TINY_BOX);
    let run = mppic(&[
        "export",
        foreign.to_str().unwrap(),
        "--vtk",
        vtk.to_str().unwrap(),
    ]);
    assert_eq!(run.code, Some(2), "stderr:\n{}", run.stderr);
    assert!(run.stderr.contains("notes.mcap"), "{}", run.stderr);
    assert!(run.stderr.contains("not an MCAP file"), "{}", run.stderr);
    assert!(!run.stderr.contains("panicked"), "{}", run.stderr);
}
