//! VTK export checked by VTK itself: exports a synthetic recording and runs
//! `vtk_check.py` (python3 with the `vtk` module, Debian's `python3-vtk9`),
//! which opens every file with VTK's XML readers. Skipped, with a message,
//! when no python3 with `vtk` is found (set `MPPIC_PYTHON` to choose one).

mod common;

use std::path::Path;
use std::process::Command;

use mppic_record::{export_vtk, Reader, Recorder};
use serde_json::json;

/// The first interpreter that can `import vtk`.
fn python_with_vtk() -> Option<String> {
    let mut candidates = Vec::new();
    if let Ok(p) = std::env::var("MPPIC_PYTHON") {
        candidates.push(p);
    }
    candidates.extend(["python3".to_string(), "/usr/bin/python3".to_string()]);
    candidates.into_iter().find(|py| {
        Command::new(py)
            .args(["-c", "import vtk"])
            .output()
            .map(|o| o.status.success())
            .unwrap_or(false)
    })
}

#[test]
fn vtk_reads_the_exported_files() {
    let Some(python) = python_with_vtk() else {
        println!(
            "SKIPPED vtk_reads_the_exported_files: no python3 with the `vtk` module \
             (install with `apt-get install -y python3-vtk9`, or set MPPIC_PYTHON)"
        );
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let mcap = dir.path().join("run.mcap");
    let cells = [4, 3, 2];
    let meta = common::metadata(cells);
    let mut rec = Recorder::create(&mcap, &meta).unwrap();
    let times = [0.0, 0.125, 0.25, 1.0 / 3.0];
    let parcels = [5, 0, 7, 1];
    let mut frames = Vec::new();
    for (f, (&t, &n)) in times.iter().zip(&parcels).enumerate() {
        let fr = common::frame(&meta.grid, f, 10 * f as u64, t, n);
        rec.write_frame(&fr).unwrap();
        frames.push(fr);
    }
    rec.finish().unwrap();

    let out = dir.path().join("vtk");
    let reader = Reader::open(&mcap).unwrap();
    let export = export_vtk(&reader, &out).unwrap();
    assert_eq!(export.field_files.len(), 4);
    assert_eq!(export.parcel_files.len(), 4);

    let expected = json!({
        "cells": cells,
        "origin": meta.grid.origin,
        "spacing": meta.grid.spacing,
        "times": times,
        "frames": frames.iter().map(|f| json!({
            "fields": f.cell_fields.iter().map(|c| (c.name.clone(), json!(c.values)))
                .collect::<serde_json::Map<_, _>>(),
            "position": f.parcels.position,
            "velocity": f.parcels.velocity,
            "radius": f.parcels.radius,
            "count": f.parcels.count,
            "species": f.parcels.species,
        })).collect::<Vec<_>>(),
    });
    let expected_path = dir.path().join("expected.json");
    std::fs::write(&expected_path, expected.to_string()).unwrap();

    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/vtk_check.py");
    let output = Command::new(&python)
        .arg(&script)
        .arg(&out)
        .arg(&expected_path)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&output.stdout);
    let stderr = String::from_utf8_lossy(&output.stderr);
    println!("{stdout}");
    assert!(
        output.status.success(),
        "{python} {} failed:\n{stdout}\n{stderr}",
        script.display()
    );
    assert!(stdout.contains("VTK CHECK OK"), "{stdout}");
    if std::env::var_os("MPPIC_KEEP_VTK").is_some() {
        println!("kept {}", dir.keep().display());
    }
}
