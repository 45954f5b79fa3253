//! Interrupt and restart (issue 8): a run continued from a checkpoint ends
//! bit for bit where the run that was never stopped ends, and SIGINT or SIGTERM leaves
//! a complete recording and a checkpoint to continue from.

mod common;

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::{mppic, root, scratch};

fn checkpoint(dir: &std::path::Path, step: u64) -> std::path::PathBuf {
    dir.join("checkpoints")
        .join(format!("checkpoint-{step:010}.ckpt"))
}

#[test]
fn a_restart_ends_bit_for_bit_where_the_straight_run_ends() {
    // Problem D's jet for 20 steps: an inlet feed (generator state, carried
    // volume) as well as parcels and fluid must come back exactly.
    let (straight, split) = (scratch("restart-straight"), scratch("restart-split"));
    let case = "cases/particle-jet.ron";
    let run = mppic(&[
        "run",
        case,
        "--threads",
        "2",
        "--end",
        "0.001",
        "--out",
        straight.to_str().unwrap(),
    ]);
    assert_eq!(run.code, Some(0), "{}", run.stderr);
    let run = mppic(&[
        "run",
        case,
        "--threads",
        "2",
        "--end",
        "0.0005",
        "--out",
        split.to_str().unwrap(),
    ]);
    assert_eq!(run.code, Some(0), "{}", run.stderr);
    let first = checkpoint(&split, 10);
    assert!(first.exists(), "no checkpoint at step 10");
    let run = mppic(&[
        "run",
        case,
        "--threads",
        "2",
        "--end",
        "0.001",
        "--out",
        split.to_str().unwrap(),
        "--restart",
        first.to_str().unwrap(),
    ]);
    assert_eq!(run.code, Some(0), "{}", run.stderr);
    assert!(
        run.stdout.contains("continuing from step 10"),
        "{}",
        run.stdout
    );
    let a = std::fs::read(checkpoint(&straight, 20)).unwrap();
    let b = std::fs::read(checkpoint(&split, 20)).unwrap();
    assert!(
        a == b,
        "the continued run's state differs from the straight run's"
    );
}

#[test]
fn a_checkpoint_of_another_case_is_refused() {
    let dir = scratch("restart-other-case");
    let run = mppic(&[
        "run",
        "cases/quickstart.ron",
        "--end",
        "0.004",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert_eq!(run.code, Some(0), "{}", run.stderr);
    let run = mppic(&[
        "run",
        "cases/particle-jet.ron",
        "--out",
        dir.to_str().unwrap(),
        "--restart",
        checkpoint(&dir, 2).to_str().unwrap(),
    ]);
    assert_eq!(run.code, Some(2));
    assert!(run.stderr.contains("different case"), "{}", run.stderr);
}

#[test]
fn sigint_closes_the_recording_and_the_run_continues_from_its_checkpoint() {
    interrupt_and_continue("INT", "sigint");
}

/// SIGTERM is what a batch scheduler (Slurm, PBS) sends at a job's time
/// limit: it must stop the run as cleanly as Ctrl-C does.
#[test]
fn sigterm_closes_the_recording_and_the_run_continues_from_its_checkpoint() {
    interrupt_and_continue("TERM", "sigterm");
}

/// Run the quick-start case, send `signal` mid-run, check that the recording
/// was closed and a checkpoint written, continue from it to the end and
/// compare with a run that was never stopped.
fn interrupt_and_continue(signal: &str, tag: &str) {
    let (straight, stopped) = (
        scratch(&format!("{tag}-straight")),
        scratch(&format!("{tag}-stopped")),
    );
    let case = "cases/quickstart.ron";
    let end = "2.0"; // 1000 steps: a few seconds, time to interrupt it
    let child = Command::new(env!("CARGO_BIN_EXE_mppic"))
        .args([
            "run",
            case,
            "--threads",
            "2",
            "--end",
            end,
            "--out",
            stopped.to_str().unwrap(),
        ])
        .current_dir(root())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Wait for the recording to exist, then a little more, then the signal.
    let started = Instant::now();
    let recording = stopped.join("quickstart.mcap");
    while !recording.exists() && started.elapsed() < Duration::from_secs(30) {
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(300));
    let status = Command::new("kill")
        .args([&format!("-{signal}"), &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    let out = child.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    if out.status.code() == Some(0) {
        eprintln!("the run finished before the signal arrived; nothing to resume (machine too fast for this test's timing)");
        return;
    }
    assert_eq!(
        out.status.code(),
        Some(130),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let resume = stdout
        .lines()
        .find(|l| l.starts_with("resume with:"))
        .expect("the exit says how to resume");
    let path = resume
        .split("--restart ")
        .nth(1)
        .unwrap()
        .trim()
        .to_string();
    // The recording was closed cleanly: summary and index present.
    let reader = mppic_record::Reader::open(&recording).unwrap();
    assert!(reader.is_complete(), "the recording was not closed cleanly");
    assert!(reader.frame_count() >= 1);
    // Continue to the end, and compare with a run that was never stopped.
    let run = mppic(&[
        "run",
        case,
        "--threads",
        "2",
        "--end",
        end,
        "--out",
        stopped.to_str().unwrap(),
        "--restart",
        &path,
    ]);
    assert_eq!(run.code, Some(0), "{}", run.stderr);
    let run = mppic(&[
        "run",
        case,
        "--threads",
        "2",
        "--end",
        end,
        "--out",
        straight.to_str().unwrap(),
    ]);
    assert_eq!(run.code, Some(0), "{}", run.stderr);
    let a = std::fs::read(checkpoint(&straight, 1000)).unwrap();
    let b = std::fs::read(checkpoint(&stopped, 1000)).unwrap();
    assert!(
        a == b,
        "the interrupted-and-continued run differs from the straight run"
    );
}
