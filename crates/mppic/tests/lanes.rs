//! The lanes and instructions picked at run time (the drag law on AVX2 or
//! AVX-512 lanes and the particle stages compiled for x86-64-v3 or v4, as
//! `MPPIC_SIMD` or the CPU says) give the same bits as the portable ones:
//! a run's checkpoint is byte for byte the same whichever the process
//! uses. On a CPU without AVX2 every run takes the portable lanes and the
//! test compares them with themselves.

mod common;

use std::process::Command;

use common::{root, scratch};

/// The checkpoint of the quick-start case after 40 steps (Snider drag,
/// Harris–Crighton stress, the predictor) with `MPPIC_SIMD=lanes`.
fn checkpoint_with(lanes: &str) -> Vec<u8> {
    let out = scratch(&format!("lanes-{lanes}"));
    let run = Command::new(env!("CARGO_BIN_EXE_mppic"))
        .args([
            "run",
            "cases/quickstart.ron",
            "--threads",
            "2",
            "--end",
            "0.08",
            "--out",
            out.to_str().unwrap(),
        ])
        .env("MPPIC_SIMD", lanes)
        .current_dir(root())
        .output()
        .expect("start the mppic binary");
    assert!(
        run.status.success(),
        "MPPIC_SIMD={lanes}: {}",
        String::from_utf8_lossy(&run.stderr)
    );
    std::fs::read(out.join("checkpoints").join("checkpoint-0000000040.ckpt"))
        .expect("a checkpoint at step 40")
}

#[test]
fn every_kind_of_lanes_gives_the_same_checkpoint() {
    let portable = checkpoint_with("portable");
    for lanes in ["avx2", "avx512"] {
        assert!(
            checkpoint_with(lanes) == portable,
            "MPPIC_SIMD={lanes} differs from the portable lanes"
        );
    }
}
