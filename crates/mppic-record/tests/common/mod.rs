//! Synthetic recordings shared by the integration tests.
#![allow(dead_code)]

use mppic_record::{Frame, GridInfo, NamedField, ParcelFrame, RunMetadata, StepDiagnostics};

pub fn metadata(cells: [usize; 3]) -> RunMetadata {
    RunMetadata {
        case_name: "synthetic".into(),
        case_text: "// a case file\n(domain: (cells: (4, 3, 2)))\n".into(),
        version: "0.1.0-test".into(),
        threads: 2,
        grid: GridInfo {
            cells,
            spacing: [0.1, 0.2, 0.05],
            origin: [-0.2, 0.0, 1.5],
        },
        started_utc: Some("2025-01-01T00:00:00Z".into()),
    }
}

pub fn diagnostics(step: u64, dt: f64) -> StepDiagnostics {
    let s = step as f64;
    StepDiagnostics {
        step,
        time: s * dt,
        dt,
        parcels: 100 + step,
        mass_inside: 1.0 + 1e-3 * s,
        mass_in: 1e-3 * s,
        mass_out: 0.0,
        max_volume_fraction: 0.3 + 0.01 * s.sin(),
        continuity_residual: 1e-9 / (1.0 + s),
        volume_mismatch: 1e-3 * s.cos().abs(),
        max_velocity: 0.1 * s,
        courant: 0.01 * s,
        pressure_iterations: 10 + step as usize % 7,
        momentum_iterations: [3, 4, 5],
        outer_iterations: 2,
        converged: step % 5 != 3,
        wall_seconds: 1e-3 + 1e-6 * s,
    }
}

/// A frame whose values are easy to predict: field `k` in cell `c` at frame
/// `f` is `k * 1000 + c + f / 8`.
pub fn frame(grid: &GridInfo, f: usize, step: u64, time: f64, parcels: usize) -> Frame {
    let n = grid.cell_count();
    let names = [
        "particle_volume_fraction",
        "pressure",
        "fluid_velocity_x",
        "fluid_velocity_y",
        "fluid_velocity_z",
    ];
    let cell_fields = names
        .iter()
        .enumerate()
        .map(|(k, name)| NamedField {
            name: name.to_string(),
            values: (0..n)
                .map(|c| k as f64 * 1000.0 + c as f64 + f as f64 / 8.0)
                .collect(),
        })
        .collect();
    let p = |i: usize| i as f64 + f as f64 * 0.5;
    Frame {
        step,
        time,
        cell_fields,
        parcels: ParcelFrame {
            position: (0..parcels)
                .map(|i| [p(i) * 0.01, 0.1 + p(i) * 0.001, 1.5 + 1e-3 * (i % 7) as f64])
                .collect(),
            velocity: (0..parcels)
                .map(|i| [0.5 * p(i), -1.0 / (1.0 + p(i)), 3.25])
                .collect(),
            radius: (0..parcels)
                .map(|i| 1e-4 * (1.0 + (i % 3) as f64))
                .collect(),
            count: (0..parcels).map(|i| 1.0e6 + i as f64 / 3.0).collect(),
            species: (0..parcels).map(|i| (i % 2) as u16).collect(),
        },
    }
}
