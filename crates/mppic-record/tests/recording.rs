//! Recorder and reader: round trips, cut-off files, crashes.

mod common;

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use mppic_record::{
    schema, Frame, ReadMode, Reader, RecordError, Recorder, RecorderOptions, StepDiagnostics,
};

const CELLS: [usize; 3] = [4, 3, 2];

/// Writes `frames` frames with 3 diagnostics steps between each.
fn write_run(path: &Path, frames: usize, parcels: usize) -> (Vec<StepDiagnostics>, Vec<Frame>) {
    let meta = common::metadata(CELLS);
    let mut rec = Recorder::create(path, &meta).unwrap();
    let (mut diags, mut written) = (Vec::new(), Vec::new());
    let dt = 1e-3;
    let mut step = 0;
    for f in 0..frames {
        for _ in 0..3 {
            step += 1;
            let d = common::diagnostics(step, dt);
            rec.write_diagnostics(&d).unwrap();
            diags.push(d);
        }
        let fr = common::frame(&meta.grid, f, step, step as f64 * dt, parcels + f);
        rec.write_frame(&fr).unwrap();
        written.push(fr);
    }
    let summary = rec.finish().unwrap();
    assert_eq!(summary.frames, frames as u64);
    assert_eq!(summary.diagnostics, diags.len() as u64);
    (diags, written)
}

fn check_all(r: &Reader, diags: &[StepDiagnostics], frames: &[Frame]) {
    assert_eq!(r.metadata(), Some(&common::metadata(CELLS)));
    assert_eq!(r.diagnostics(), diags);
    assert_eq!(r.frame_count(), frames.len());
    for (i, (info, f)) in r.frames().iter().zip(frames).enumerate() {
        assert_eq!(info.index, i);
        assert_eq!(info.step, f.step);
        assert_eq!(info.time.to_bits(), f.time.to_bits());
        assert_eq!(&r.read_frame(i).unwrap(), f);
    }
}

#[test]
fn complete_file_round_trips_through_summary_and_streaming() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    let (diags, frames) = write_run(&path, 5, 20);

    let r = Reader::open(&path).unwrap();
    assert_eq!(r.mode(), ReadMode::Summary);
    assert!(r.is_complete());
    assert!(r.truncation().is_none());
    check_all(&r, &diags, &frames);

    let s = Reader::open_streaming(&path).unwrap();
    assert_eq!(s.mode(), ReadMode::Streaming);
    assert!(s.is_complete());
    assert!(s.truncation().is_none());
    check_all(&s, &diags, &frames);

    assert!(matches!(
        r.read_frame(5),
        Err(RecordError::FrameIndex { index: 5, count: 5 })
    ));
}

#[test]
fn the_standard_mcap_reader_sees_topics_schemas_and_metadata() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    let (diags, frames) = write_run(&path, 3, 4);
    let bytes = std::fs::read(&path).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let stats = summary.stats.as_ref().unwrap();
    assert_eq!(
        stats.message_count,
        1 + diags.len() as u64 + 2 * frames.len() as u64
    );
    let mut topics: Vec<_> = summary
        .channels
        .values()
        .map(|c| {
            let s = c.schema.as_ref().unwrap();
            assert_eq!(c.message_encoding, "json");
            assert_eq!(s.encoding, "jsonschema");
            let _: serde_json::Value = serde_json::from_slice(&s.data).unwrap();
            c.topic.clone()
        })
        .collect();
    topics.sort();
    assert_eq!(
        topics,
        ["/diagnostics", "/frame/fields", "/frame/parcels", "/run"]
    );
    assert_eq!(summary.metadata_indexes.len(), 1);
    assert_eq!(summary.metadata_indexes[0].name, "mppic.run");
    // Every message is plain JSON.
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
        assert!(v.is_object());
    }
}

/// Every key the code writes is declared in the schema, and the other way round.
#[test]
fn schemas_declare_exactly_the_keys_written() {
    fn keys(v: &serde_json::Value) -> Vec<String> {
        let mut k: Vec<_> = v.as_object().unwrap().keys().cloned().collect();
        k.sort();
        k
    }
    let meta = common::metadata(CELLS);
    let d = common::diagnostics(1, 0.1);
    let f = common::frame(&meta.grid, 0, 1, 0.1, 2);
    let props = |s: serde_json::Value| s["properties"].clone();
    assert_eq!(
        keys(&serde_json::to_value(&meta).unwrap()),
        keys(&props(schema::run_schema()))
    );
    assert_eq!(
        keys(&serde_json::to_value(&d).unwrap()),
        keys(&props(schema::diagnostics_schema()))
    );
    let fields = mppic_record::FieldsMessage {
        step: 1,
        time: 0.1,
        cells: CELLS,
        fields: f.cell_fields.clone(),
    };
    assert_eq!(
        keys(&serde_json::to_value(&fields).unwrap()),
        keys(&props(schema::fields_schema()))
    );
    let parcels = mppic_record::ParcelsMessage {
        step: 1,
        time: 0.1,
        parcels: f.parcels.clone(),
    };
    let pv = serde_json::to_value(&parcels).unwrap();
    let ps = props(schema::parcels_schema());
    assert_eq!(keys(&pv), keys(&ps));
    assert_eq!(keys(&pv["parcels"]), keys(&ps["parcels"]["properties"]));
}

#[test]
fn cut_off_files_read_up_to_the_last_complete_chunk() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    let (diags, frames) = write_run(&path, 6, 10);
    let full = std::fs::read(&path).unwrap();
    let mut last_frames = 0;
    let (mut first_with_metadata, mut first_with_frame) = (None, None);
    let mut cuts: Vec<usize> = (0..full.len()).step_by(97).collect();
    cuts.extend([1, 7, 8, 9, 16, 17, full.len() - 1, full.len() - 8]);
    cuts.sort();
    for cut in cuts {
        let r = Reader::from_bytes(full[..cut].to_vec())
            .unwrap_or_else(|e| panic!("cut at {cut} of {}: {e}", full.len()));
        assert!(!r.is_complete(), "cut at {cut}");
        assert_eq!(r.mode(), ReadMode::Streaming);
        let n = r.frame_count();
        assert!(n >= last_frames, "frames went down at cut {cut}");
        if n > 0 && first_with_frame.is_none() {
            first_with_frame = Some(cut);
        }
        last_frames = n;
        // What is there is exactly what was written.
        assert_eq!(r.diagnostics(), &diags[..r.diagnostics().len()]);
        for (i, f) in frames.iter().enumerate().take(n) {
            assert_eq!(&r.read_frame(i).unwrap(), f, "cut {cut} frame {i}");
        }
        if let Some(m) = r.metadata() {
            assert_eq!(m, &common::metadata(CELLS));
        }
        // The metadata, written with the header, stays readable once it is.
        match (r.metadata().is_some(), first_with_metadata) {
            (true, None) => first_with_metadata = Some(cut),
            (false, Some(first)) => panic!("metadata lost at cut {cut} (there from {first})"),
            _ => {}
        }
        if let Some(t) = r.truncation() {
            assert!(t.valid_bytes <= cut as u64);
            assert_eq!(t.file_bytes, cut as u64);
        }
    }
    // The whole data section minus the summary still gives every frame.
    assert_eq!(last_frames, frames.len());
    // And the header (with the metadata) comes before the first frame.
    let first = first_with_metadata.expect("the metadata is read from a cut file");
    let framed = first_with_frame.expect("a cut file holds a frame");
    assert!(
        first <= framed,
        "metadata from byte {first}, a frame from {framed}"
    );
}

#[test]
fn dropping_the_recorder_finishes_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    let meta = common::metadata(CELLS);
    {
        let mut rec = Recorder::create(&path, &meta).unwrap();
        rec.write_diagnostics(&common::diagnostics(1, 0.5)).unwrap();
        rec.write_frame(&common::frame(&meta.grid, 0, 1, 0.5, 3))
            .unwrap();
        rec.write_diagnostics(&common::diagnostics(2, 0.5)).unwrap();
    }
    let r = Reader::open(&path).unwrap();
    assert!(r.is_complete());
    assert_eq!(r.mode(), ReadMode::Summary);
    assert_eq!(r.diagnostics().len(), 2);
    assert_eq!(r.frame_count(), 1);
}

#[test]
fn non_finite_values_are_recorded_and_read_back() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    let meta = common::metadata(CELLS);
    let mut rec = Recorder::create(&path, &meta).unwrap();
    let mut d = common::diagnostics(7, 0.1);
    d.max_velocity = f64::NAN;
    d.courant = f64::INFINITY;
    d.continuity_residual = f64::NEG_INFINITY;
    rec.write_diagnostics(&d).unwrap();
    let mut f = common::frame(&meta.grid, 0, 7, 0.7, 2);
    f.cell_fields[1].values[5] = f64::NAN;
    f.parcels.velocity[1][2] = f64::INFINITY;
    rec.write_frame(&f).unwrap();
    rec.finish().unwrap();
    let r = Reader::open(&path).unwrap();
    let back = &r.diagnostics()[0];
    assert!(back.max_velocity.is_nan());
    assert_eq!(back.courant, f64::INFINITY);
    assert_eq!(back.continuity_residual, f64::NEG_INFINITY);
    let g = r.read_frame(0).unwrap();
    assert!(g.cell_fields[1].values[5].is_nan());
    assert_eq!(g.parcels.velocity[1][2], f64::INFINITY);
    assert_eq!(g.cell_fields[0], f.cell_fields[0]);
}

#[test]
fn bad_frames_are_refused_with_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    let meta = common::metadata(CELLS);
    let mut rec = Recorder::create(&path, &meta).unwrap();
    let mut f = common::frame(&meta.grid, 0, 1, 0.1, 3);
    f.cell_fields[2].values.pop();
    let e = rec.write_frame(&f).unwrap_err();
    assert!(e.to_string().contains("fluid_velocity_x"), "{e}");
    let mut f = common::frame(&meta.grid, 0, 1, 0.1, 3);
    f.parcels.radius.push(1.0);
    let e = rec.write_frame(&f).unwrap_err();
    assert!(e.to_string().contains("radius"), "{e}");
    rec.finish().unwrap();
    assert_eq!(Reader::open(&path).unwrap().frame_count(), 0);
}

#[test]
fn files_that_are_not_recordings_are_errors() {
    assert!(matches!(
        Reader::from_bytes(b"hello world, not mcap".to_vec()),
        Err(RecordError::NotMcap)
    ));
    let dir = tempfile::tempdir().unwrap();
    assert!(matches!(
        Reader::open(dir.path().join("missing.mcap")),
        Err(RecordError::Io { .. })
    ));
    // Garbage after a valid start is an error, not a panic.
    let path = dir.path().join("run.mcap");
    write_run(&path, 2, 3);
    let mut bytes = std::fs::read(&path).unwrap();
    let n = bytes.len();
    for b in &mut bytes[200..n / 2] {
        *b ^= 0x5a;
    }
    let _ = Reader::from_bytes(bytes);
}

const CHILD_ENV: &str = "MPPIC_RECORD_CRASH_CHILD";

/// Child half of `a_killed_writer_leaves_a_readable_file`: records until killed.
#[test]
fn crash_child() {
    let Ok(path) = std::env::var(CHILD_ENV) else {
        return;
    };
    let meta = common::metadata(CELLS);
    let options = RecorderOptions {
        flush_interval: Some(Duration::ZERO),
        ..RecorderOptions::default()
    };
    let mut rec = Recorder::create_with_options(&path, &meta, options).unwrap();
    for step in 1.. {
        rec.write_diagnostics(&common::diagnostics(step, 1e-3))
            .unwrap();
        if step % 2 == 0 {
            let f = common::frame(&meta.grid, step as usize / 2, step, step as f64 * 1e-3, 50);
            rec.write_frame(&f).unwrap();
        }
        std::thread::sleep(Duration::from_millis(2));
    }
}

#[test]
fn a_killed_writer_leaves_a_readable_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("killed.mcap");
    let mut child = Command::new(std::env::current_exe().unwrap())
        .args(["--exact", "crash_child", "--nocapture", "--test-threads=1"])
        .env(CHILD_ENV, &path)
        .spawn()
        .unwrap();
    let start = Instant::now();
    loop {
        std::thread::sleep(Duration::from_millis(50));
        let frames = Reader::open(&path).map(|r| r.frame_count()).unwrap_or(0);
        if frames >= 10 || start.elapsed() > Duration::from_secs(30) {
            break;
        }
    }
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    let r = Reader::open(&path).unwrap();
    assert!(!r.is_complete());
    assert!(r.truncation().is_some());
    assert!(r.frame_count() >= 10, "{} frames", r.frame_count());
    assert_eq!(r.metadata(), Some(&common::metadata(CELLS)));
    let d = r.diagnostics();
    for (i, d) in d.iter().enumerate() {
        assert_eq!(d, &common::diagnostics(i as u64 + 1, 1e-3));
    }
    let meta = common::metadata(CELLS);
    for info in r.frames() {
        let f = r.read_frame(info.index).unwrap();
        let s = info.step;
        assert_eq!(
            f,
            common::frame(&meta.grid, s as usize / 2, s, s as f64 * 1e-3, 50)
        );
    }
}

/// Size and speed on a paper-sized frame (100×100×1 cells, 5 fields, 100 000
/// parcels). Run with `cargo test -p mppic-record --test recording -- --ignored --nocapture`.
#[test]
#[ignore]
fn measure_size_and_speed() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("big.mcap");
    let cells = [100, 100, 1];
    let meta = common::metadata(cells);
    let frames = 5;
    let t = Instant::now();
    let mut rec = Recorder::create(&path, &meta).unwrap();
    for f in 0..frames {
        let mut fr = common::frame(&meta.grid, f, f as u64, f as f64 * 0.01, 100_000);
        // Realistic-looking (non-repeating) values.
        for field in &mut fr.cell_fields {
            for (i, v) in field.values.iter_mut().enumerate() {
                *v = (i as f64 * 0.37 + f as f64).sin() * 1.234_567;
            }
        }
        let mut x = 0x9e37_79b9_7f4a_7c15_u64 ^ f as u64;
        let mut rnd = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x >> 11) as f64 / (1u64 << 53) as f64
        };
        for p in fr
            .parcels
            .position
            .iter_mut()
            .chain(&mut fr.parcels.velocity)
        {
            *p = [rnd(), rnd(), rnd()];
        }
        for r in &mut fr.parcels.radius {
            *r = 1e-4 * (1.0 + rnd());
        }
        rec.write_frame(&fr).unwrap();
    }
    let s = rec.finish().unwrap();
    let write = t.elapsed();
    let t = Instant::now();
    let r = Reader::open(&path).unwrap();
    let open = t.elapsed();
    let t = Instant::now();
    for i in 0..r.frame_count() {
        r.read_frame(i).unwrap();
    }
    let read = t.elapsed();
    let t = Instant::now();
    mppic_record::export_vtk(&r, dir.path().join("vtk")).unwrap();
    let vtk = t.elapsed();
    let values_per_frame = 5 * 10_000 + 9 * 100_000;
    println!(
        "{frames} frames, {} bytes ({:.2} bytes/value); write {:.3} s/frame, open {:.3} s, read {:.3} s/frame, vtk {:.3} s/frame",
        s.bytes,
        s.bytes as f64 / (frames * values_per_frame) as f64,
        write.as_secs_f64() / frames as f64,
        open.as_secs_f64(),
        read.as_secs_f64() / frames as f64,
        vtk.as_secs_f64() / frames as f64,
    );
}
