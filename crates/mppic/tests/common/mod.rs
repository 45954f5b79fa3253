//! Helpers shared by the command-line tests: run the built binary, fresh
//! scratch folders, a tiny case.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The workspace root (shipped cases are under `cases/`).
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// A fresh, empty scratch folder for one test.
pub fn scratch(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join("mppic-cli")
        .join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("create the scratch folder");
    dir
}

/// What one run of the binary did.
pub struct Run {
    /// Exit code (None when killed by a signal).
    pub code: Option<i32>,
    /// Standard output.
    pub stdout: String,
    /// Standard error.
    pub stderr: String,
}

impl From<Output> for Run {
    fn from(o: Output) -> Self {
        Self {
            code: o.status.code(),
            stdout: String::from_utf8_lossy(&o.stdout).into_owned(),
            stderr: String::from_utf8_lossy(&o.stderr).into_owned(),
        }
    }
}

/// Run `mppic ARGS` (one worker thread unless the args say otherwise) and
/// wait for it.
pub fn mppic(args: &[&str]) -> Run {
    Command::new(env!("CARGO_BIN_EXE_mppic"))
        .args(args)
        .current_dir(root())
        .output()
        .expect("start the mppic binary")
        .into()
}

/// A closed 4 × 4 × 4 box with 300 parcels of sand falling onto its floor,
/// 10 steps: runs in milliseconds. The line layout is what the bad-input
/// tests count on (`name` is on line 3).
pub const TINY_BOX: &str = r#"// A tiny closed box for the command-line tests.
Case(
    name: "tiny-box",
    domain: Domain(cells: (4, 4, 4), size: (0.04, 0.04, 0.04)),
    gravity: (0.0, 0.0, -9.8),
    fluid: Fluid(density: 1.2, viscosity: 1.8e-5),
    species: [
        Species(name: "sand", density: 2500.0, radius: Single(radius: 300.0e-6)),
    ],
    initial: [
        Region(species: "sand", min: (0.0, 0.0, 0.02), max: (0.04, 0.04, 0.04), volume_fraction: 0.2, parcels: 300, placement: UniformRandom(seed: 3)),
    ],
    drag: Snider2001,
    stress: Some(Stress(
        model: HarrisCrighton((solid_pressure: 10.0, exponent: 3.0, close_pack: 0.6, epsilon: 1.0e-7)),
        limiter: StressLimiter(restitution: 0.0, mean_velocity: Zero),
    )),
    walls: WallReflection(normal_restitution: 0.0, tangential_retention: 1.0),
    time: Time(step: 0.001, end: 0.01),
    output: Output(interval: 0.005),
)
"#;

/// Write `text` to `dir/name` and return the path.
pub fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, text).expect("write the case file");
    path
}

/// The 1-based line of the first occurrence of `needle` in `text`.
pub fn line_of(text: &str, needle: &str) -> usize {
    let at = text
        .find(needle)
        .unwrap_or_else(|| panic!("`{needle}` not in the case text"));
    text[..at].matches('\n').count() + 1
}
