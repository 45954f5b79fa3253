//! Checkpoint format: round trip, damage detection, atomic replacement.

use std::path::Path;

use mppic_record::checkpoint::{
    case_hash, checkpoint_path, latest_checkpoint, read_checkpoint, write_checkpoint,
    write_checkpoint_arrays, ArrayData, ArrayRef, Checkpoint, CheckpointError, CheckpointHeader,
};

fn sample(step: u64) -> Checkpoint {
    let mut c = Checkpoint::new(CheckpointHeader {
        step,
        time: 0.1 + 0.2 * step as f64, // not exactly representable: a bit-for-bit test
        rng_state: (0..=255u8).collect(),
        case_hash: case_hash("(domain: ...)"),
        extra: serde_json::json!({"threads": 2}),
    });
    let tricky = vec![
        0.1,
        -0.0,
        f64::MIN_POSITIVE,
        5e-324,
        f64::MAX,
        f64::from_bits(0x7ff8_0000_dead_beef), // NaN with a payload
        f64::INFINITY,
        1.0 / 3.0,
    ];
    c.insert("tricky", ArrayData::F64(tricky));
    c.insert(
        "parcel_position",
        ArrayData::F64((0..3000).map(|i| (i as f64).sqrt() * 1e-3).collect()),
    );
    c.insert(
        "species",
        ArrayData::U16((0..1000).map(|i| (i % 3) as u16).collect()),
    );
    c.insert("ids", ArrayData::U64(vec![u64::MAX, 0, 42]));
    c.insert("empty", ArrayData::F64(Vec::new()));
    c
}

fn bits_equal(a: &Checkpoint, b: &Checkpoint) {
    assert_eq!(a.header.step, b.header.step);
    assert_eq!(a.header.time.to_bits(), b.header.time.to_bits());
    assert_eq!(a.header.rng_state, b.header.rng_state);
    assert_eq!(a.header.case_hash, b.header.case_hash);
    assert_eq!(a.header.extra, b.header.extra);
    assert_eq!(a.arrays.len(), b.arrays.len());
    for (name, x) in &a.arrays {
        let y = &b.arrays[name];
        match (x, y) {
            (ArrayData::F64(x), ArrayData::F64(y)) => {
                let xb: Vec<u64> = x.iter().map(|v| v.to_bits()).collect();
                let yb: Vec<u64> = y.iter().map(|v| v.to_bits()).collect();
                assert_eq!(xb, yb, "{name}");
            }
            _ => assert_eq!(x, y, "{name}"),
        }
    }
}

#[test]
fn round_trip_is_bit_for_bit() {
    let dir = tempfile::tempdir().unwrap();
    let path = checkpoint_path(dir.path(), 120);
    assert!(path.ends_with("checkpoint-0000000120.ckpt"));
    let c = sample(120);
    write_checkpoint(&path, &c).unwrap();
    let back = read_checkpoint(&path).unwrap();
    bits_equal(&c, &back);
    assert_eq!(back.u16("species").unwrap().len(), 1000);
    assert_eq!(back.u64("ids").unwrap(), &[u64::MAX, 0, 42]);
    assert!(back.f64("species").is_none());
    // Writing again gives the same bytes (deterministic format).
    assert_eq!(c.to_bytes().unwrap(), std::fs::read(&path).unwrap());
    // No temporary file is left behind.
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
}

#[test]
fn every_corrupted_byte_is_detected() {
    let c = sample(3);
    let bytes = c.to_bytes().unwrap();
    let p = Path::new("x.ckpt");
    for i in (0..bytes.len()).step_by(7).chain([8, 16, bytes.len() - 1]) {
        let mut b = bytes.clone();
        b[i] ^= 0x10;
        let e = Checkpoint::from_bytes(&b, p).expect_err(&format!("byte {i}"));
        assert!(
            matches!(
                e,
                CheckpointError::Checksum { .. }
                    | CheckpointError::Truncated { .. }
                    | CheckpointError::NotCheckpoint { .. }
            ),
            "byte {i}: {e}"
        );
        assert!(e.to_string().contains("x.ckpt"), "{e}");
    }
}

#[test]
fn a_truncated_file_is_detected() {
    let bytes = sample(3).to_bytes().unwrap();
    let p = Path::new("cut.ckpt");
    for cut in [
        0,
        1,
        7,
        8,
        20,
        31,
        32,
        100,
        bytes.len() / 2,
        bytes.len() - 1,
    ] {
        let e = Checkpoint::from_bytes(&bytes[..cut], p).expect_err(&format!("cut {cut}"));
        assert!(
            matches!(e, CheckpointError::Truncated { .. }),
            "cut {cut}: {e}"
        );
    }
    let e = Checkpoint::from_bytes(&bytes[..100], p).unwrap_err();
    assert!(e.to_string().contains("truncated"), "{e}");
}

#[test]
fn other_files_and_versions_are_refused_clearly() {
    let p = Path::new("c.ckpt");
    assert!(matches!(
        Checkpoint::from_bytes(b"PNG.... not a checkpoint at all", p),
        Err(CheckpointError::NotCheckpoint { .. })
    ));
    // A future version, with a valid checksum.
    let mut b = sample(1).to_bytes().unwrap();
    b[8..12].copy_from_slice(&2u32.to_le_bytes());
    let n = b.len();
    let crc = crc32fast::hash(&b[..n - 12]);
    b[n - 12..n - 8].copy_from_slice(&crc.to_le_bytes());
    let e = Checkpoint::from_bytes(&b, p).unwrap_err();
    assert!(
        matches!(
            e,
            CheckpointError::Version {
                found: 2,
                supported: 1,
                ..
            }
        ),
        "{e}"
    );
    let dir = tempfile::tempdir().unwrap();
    assert!(matches!(
        read_checkpoint(dir.path().join("none.ckpt")),
        Err(CheckpointError::Io { .. })
    ));
}

#[test]
fn a_leftover_temp_file_does_not_shadow_the_last_good_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let good = checkpoint_path(dir.path(), 100);
    write_checkpoint(&good, &sample(100)).unwrap();
    // A crash mid-write of step 200 leaves its temporary file, half written.
    let half = sample(200).to_bytes().unwrap();
    let tmp = dir.path().join(".tmp-checkpoint-0000000200.ckpt-99999");
    std::fs::write(&tmp, &half[..half.len() / 2]).unwrap();
    // And a crash mid-rename cannot happen, but a damaged later file can.
    let damaged = checkpoint_path(dir.path(), 300);
    std::fs::write(&damaged, &half[..half.len() - 3]).unwrap();
    let (path, c) = latest_checkpoint(dir.path()).unwrap().unwrap();
    assert_eq!(path, good);
    bits_equal(&c, &sample(100));
    assert_eq!(read_checkpoint(&good).unwrap().header.step, 100);
    // Overwriting the same checkpoint path replaces it whole.
    write_checkpoint(&good, &sample(101)).unwrap();
    assert_eq!(read_checkpoint(&good).unwrap().header.step, 101);
    let empty = tempfile::tempdir().unwrap();
    assert!(latest_checkpoint(empty.path()).unwrap().is_none());
}

#[test]
fn case_hash_is_stable() {
    assert_eq!(case_hash(""), "fnv1a64:cbf29ce484222325");
    assert_ne!(case_hash("a"), case_hash("b"));
}

/// Borrowed arrays, given in any order and streamed to the file, make the
/// same bytes as the owned checkpoint (arrays in name order; a later array
/// of the same name replaces an earlier one, as `insert` does).
#[test]
fn streamed_arrays_write_the_same_file() {
    let dir = tempfile::tempdir().unwrap();
    let c = sample(7);
    let mut arrays: Vec<(&str, ArrayRef<'_>)> = c
        .arrays
        .iter()
        .rev()
        .map(|(n, a)| (n.as_str(), a.view()))
        .collect();
    let stale = [1.0, 2.0];
    arrays.insert(0, ("tricky", ArrayRef::F64(&stale)));
    let path = dir.path().join("streamed.ckpt");
    write_checkpoint_arrays(&path, &c.header, arrays).unwrap();
    assert_eq!(std::fs::read(&path).unwrap(), c.to_bytes().unwrap());
    bits_equal(&read_checkpoint(&path).unwrap(), &c);
}
