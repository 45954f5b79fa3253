//! What a run records: the MCAP file of `mppic-record`, fed from the
//! simulation (metadata, per-step diagnostics, frames at the output
//! interval).

use std::path::{Path, PathBuf};

use mppic_core::{Simulation, StepDiagnostics};
use mppic_grid::Axis;
use mppic_record::{Frame, GridInfo, NamedField, ParcelFrame, RecordError, Recorder, RunMetadata};

/// Names of the cell fields in every frame.
pub const FIELD_NAMES: [&str; 6] = [
    "particle_volume_fraction",
    "pressure",
    "fluid_velocity_x",
    "fluid_velocity_y",
    "fluid_velocity_z",
    "particle_stress",
];

/// Writes a run's recording and decides when a frame is due.
pub struct Output {
    recorder: Recorder,
    interval: f64,
    next_frame: f64,
    parcels: bool,
    frames: usize,
}

impl Output {
    /// Create `out/<case name>.mcap` (`out/<case name>-from-step-<n>.mcap`
    /// for a run continued from a checkpoint) and write the metadata and the
    /// first frame.
    pub fn create(out: &Path, sim: &Simulation, case_text: &str) -> Result<Self, RecordError> {
        std::fs::create_dir_all(out).map_err(|e| RecordError::Io {
            path: out.to_path_buf(),
            source: e,
        })?;
        let name = if sim.step_count() == 0 {
            sim.case().name.clone()
        } else {
            format!("{}-from-step-{}", sim.case().name, sim.step_count())
        };
        let path = recording_path(out, &name);
        let g = sim.grid();
        let meta = RunMetadata {
            case_name: sim.case().name.clone(),
            case_text: case_text.to_string(),
            version: env!("CARGO_PKG_VERSION").to_string(),
            threads: rayon::current_num_threads(),
            grid: GridInfo {
                cells: g.cells(),
                spacing: g.spacing(),
                origin: g.origin(),
            },
            started_utc: None,
        };
        let recorder = Recorder::create(&path, &meta)?;
        let mut output = Self {
            recorder,
            interval: sim.case().output.interval,
            next_frame: sim.time(),
            parcels: sim.case().output.parcels,
            frames: 0,
        };
        output.frame(sim)?;
        Ok(output)
    }

    /// Record one step's diagnostics, and a frame when one is due.
    pub fn step(&mut self, sim: &Simulation, d: &StepDiagnostics) -> Result<(), RecordError> {
        self.recorder.write_diagnostics(&to_record(d))?;
        if sim.time() + 1e-9 * sim.dt() >= self.next_frame {
            self.frame(sim)?;
        }
        Ok(())
    }

    /// Write a frame now (also used for the last frame of a stopped run).
    pub fn frame(&mut self, sim: &Simulation) -> Result<(), RecordError> {
        self.recorder.write_frame(&frame_of(sim, self.parcels))?;
        self.frames += 1;
        while self.next_frame <= sim.time() + 1e-9 * sim.dt() {
            self.next_frame += self.interval;
        }
        Ok(())
    }

    /// Frames written so far.
    pub fn frames(&self) -> usize {
        self.frames
    }

    /// Close the file (summary and index).
    pub fn finish(self) -> Result<PathBuf, RecordError> {
        Ok(self.recorder.finish()?.path)
    }
}

/// The recording's path for a case.
pub fn recording_path(out: &Path, case_name: &str) -> PathBuf {
    out.join(format!("{case_name}.mcap"))
}

/// The recorder's diagnostics record of a step.
pub fn to_record(d: &StepDiagnostics) -> mppic_record::StepDiagnostics {
    mppic_record::StepDiagnostics {
        step: d.step,
        time: d.time,
        dt: d.dt,
        parcels: d.parcels as u64,
        mass_inside: d.mass_inside,
        mass_in: d.mass_in,
        mass_out: d.mass_out,
        max_volume_fraction: d.max_volume_fraction,
        continuity_residual: d.continuity_residual,
        volume_mismatch: d.volume_mismatch,
        max_velocity: d.max_fluid_velocity.max(d.max_parcel_velocity),
        courant: d.courant,
        pressure_iterations: d.pressure_iterations,
        momentum_iterations: d.momentum_iterations,
        outer_iterations: d.outer_iterations,
        converged: d.converged,
        wall_seconds: d.wall_seconds,
    }
}

/// The frame of the simulation's current state: θp, p, the fluid velocity
/// averaged to cell centres, τ (zero without a stress model), and parcels.
pub fn frame_of(sim: &Simulation, with_parcels: bool) -> Frame {
    let g = sim.grid();
    let [nx, ny, nz] = g.cells();
    let fluid = sim.fluid();
    let centre = |axis: Axis| {
        let (v, d) = fluid.velocity.component(axis);
        let s = [1, d[0], d[0] * d[1]][axis.index()];
        let mut out = Vec::with_capacity(nx * ny * nz);
        for k in 0..nz {
            for j in 0..ny {
                for i in 0..nx {
                    let n = i + d[0] * (j + d[1] * k);
                    out.push(0.5 * (v[n] + v[n + s]));
                }
            }
        }
        out
    };
    let stress = sim
        .stress()
        .map(|t| t.as_slice().to_vec())
        .unwrap_or_else(|| vec![0.0; nx * ny * nz]);
    let values = [
        sim.volume_fraction().as_slice().to_vec(),
        fluid.pressure.as_slice().to_vec(),
        centre(Axis::X),
        centre(Axis::Y),
        centre(Axis::Z),
        stress,
    ];
    let cell_fields = FIELD_NAMES
        .iter()
        .zip(values)
        .map(|(name, values)| NamedField {
            name: name.to_string(),
            values,
        })
        .collect();
    let p = sim.parcels();
    let parcels = if with_parcels {
        ParcelFrame {
            position: p.position.iter().map(|x| x.to_array()).collect(),
            velocity: p.velocity.iter().map(|x| x.to_array()).collect(),
            radius: p.radius.clone(),
            count: p.count.clone(),
            species: p.species.clone(),
        }
    } else {
        ParcelFrame::default()
    };
    Frame {
        step: sim.step_count(),
        time: sim.time(),
        cell_fields,
        parcels,
    }
}
