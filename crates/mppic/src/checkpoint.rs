//! Checkpoints of a run: a [`Snapshot`] of the simulation stored as the
//! named arrays of `mppic_record::checkpoint` (written atomically), and read
//! back to continue bit for bit.

use std::path::{Path, PathBuf};

use glam::DVec3;
use mppic_core::{Simulation, Snapshot};
use mppic_grid::{CellField, FaceFields, Field, Location};
use mppic_particles::injection::InjectorState;
use mppic_particles::Parcels;
use mppic_record::checkpoint::{
    case_hash, checkpoint_path, read_checkpoint, write_checkpoint_arrays, ArrayRef, Checkpoint,
    CheckpointError, CheckpointHeader,
};

/// Why a checkpoint could not be used.
#[derive(Debug, thiserror::Error)]
pub enum RestartError {
    /// The file could not be read or is damaged.
    #[error(transparent)]
    File(#[from] CheckpointError),
    /// It was written for a different case file.
    #[error("{path}: the checkpoint was written for a different case (case hash {found}, this case {expected})")]
    OtherCase {
        /// The checkpoint.
        path: PathBuf,
        /// Its case hash.
        found: String,
        /// This case's hash.
        expected: String,
    },
    /// An array is missing or has the wrong length.
    #[error("{path}: array `{name}` is missing or has the wrong length")]
    Array {
        /// The checkpoint.
        path: PathBuf,
        /// The array.
        name: String,
    },
    /// The simulation refused the state.
    #[error("{path}: {message}")]
    Restore {
        /// The checkpoint.
        path: PathBuf,
        /// Why.
        message: String,
    },
}

/// Vectors as their components, x0 y0 z0 x1 …, borrowed (`DVec3` is three
/// `f64` with no padding).
fn components(v: &[DVec3]) -> &[f64] {
    bytemuck::cast_slice(v)
}

/// The simulation's present state as the named arrays of a checkpoint: the
/// large ones borrowed from the simulation, the few small ones (mass
/// ledger, inlet feeds) held here.
struct StateArrays<'a> {
    sim: &'a Simulation,
    ledger: [f64; 4],
    injector_f64: Vec<f64>,
    injector_u64: Vec<u64>,
}

impl<'a> StateArrays<'a> {
    fn new(sim: &'a Simulation) -> Self {
        let l = sim.ledger();
        let mut injector_f64 = Vec::new();
        let mut injector_u64 = Vec::new();
        for i in sim.injector_states() {
            injector_f64.extend([i.carry, i.next_radius]);
            injector_u64.extend(
                i.seed
                    .chunks_exact(8)
                    .map(|b| u64::from_le_bytes(b.try_into().expect("8 bytes"))),
            );
            injector_u64.extend([i.stream, i.word_pos as u64, (i.word_pos >> 64) as u64]);
        }
        Self {
            sim,
            ledger: [l.inside, l.inflow, l.outflow, l.initial],
            injector_f64,
            injector_u64,
        }
    }

    fn header(&self, case_text: &str) -> CheckpointHeader {
        CheckpointHeader {
            step: self.sim.step_count(),
            time: self.sim.time(),
            rng_state: Vec::new(),
            case_hash: case_hash(case_text),
            extra: serde_json::json!({
                "parcels": self.sim.parcels().len(),
                "injectors": self.injector_f64.len() / 2,
            }),
        }
    }

    fn arrays(&self) -> Vec<(String, ArrayRef<'_>)> {
        let p = self.sim.parcels();
        let fluid = self.sim.fluid();
        let mut a = vec![
            (
                "parcel_position".into(),
                ArrayRef::F64(components(&p.position)),
            ),
            (
                "parcel_velocity".into(),
                ArrayRef::F64(components(&p.velocity)),
            ),
            ("parcel_radius".into(), ArrayRef::F64(&p.radius)),
            ("parcel_count".into(), ArrayRef::F64(&p.count)),
            ("parcel_species".into(), ArrayRef::U16(&p.species)),
            ("pressure".into(), ArrayRef::F64(fluid.pressure.as_slice())),
            ("mass_ledger".into(), ArrayRef::F64(&self.ledger)),
            ("injector_f64".into(), ArrayRef::F64(&self.injector_f64)),
            ("injector_u64".into(), ArrayRef::U64(&self.injector_u64)),
        ];
        for (prefix, f) in [
            ("fluid_velocity", &fluid.velocity),
            ("pressure_gradient", &fluid.pressure_gradient),
        ] {
            a.push((format!("{prefix}_x"), ArrayRef::F64(f.x.as_slice())));
            a.push((format!("{prefix}_y"), ArrayRef::F64(f.y.as_slice())));
            a.push((format!("{prefix}_z"), ArrayRef::F64(f.z.as_slice())));
        }
        a
    }
}

/// The checkpoint of the simulation's present state, for the case
/// `case_text` (an owned copy; [`write()`] streams the state instead).
pub fn to_checkpoint(sim: &Simulation, case_text: &str) -> Checkpoint {
    let state = StateArrays::new(sim);
    let mut c = Checkpoint::new(state.header(case_text));
    for (name, array) in state.arrays() {
        c.insert(name, array.to_data());
    }
    c
}

/// Write the present state to `dir/checkpoint-<step>.ckpt` atomically,
/// streaming the arrays from the simulation (no copy of the state).
pub fn write(sim: &Simulation, case_text: &str, dir: &Path) -> Result<PathBuf, CheckpointError> {
    std::fs::create_dir_all(dir).map_err(|source| CheckpointError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let path = checkpoint_path(dir, sim.step_count());
    let state = StateArrays::new(sim);
    let arrays = state.arrays();
    write_checkpoint_arrays(
        &path,
        &state.header(case_text),
        arrays.iter().map(|(name, array)| (name.as_str(), *array)),
    )?;
    Ok(path)
}

/// Restore `sim` (set up from the same case) from the checkpoint at `path`.
pub fn restore(sim: &mut Simulation, case_text: &str, path: &Path) -> Result<(), RestartError> {
    let c = read_checkpoint(path)?;
    let expected = case_hash(case_text);
    if c.header.case_hash != expected {
        return Err(RestartError::OtherCase {
            path: path.to_path_buf(),
            found: c.header.case_hash.clone(),
            expected,
        });
    }
    let missing = |name: &str| RestartError::Array {
        path: path.to_path_buf(),
        name: name.to_string(),
    };
    let f64s = |name: &str| c.f64(name).ok_or_else(|| missing(name));
    let position = f64s("parcel_position")?;
    let n = position.len() / 3;
    let velocity = f64s("parcel_velocity")?;
    let radius = f64s("parcel_radius")?;
    let count = f64s("parcel_count")?;
    let species = c
        .u16("parcel_species")
        .ok_or_else(|| missing("parcel_species"))?;
    if position.len() != 3 * n
        || velocity.len() != 3 * n
        || radius.len() != n
        || count.len() != n
        || species.len() != n
    {
        return Err(missing("parcel_*"));
    }
    let mut parcels = Parcels::with_capacity(n);
    for i in 0..n {
        let v3 = |a: &[f64]| DVec3::new(a[3 * i], a[3 * i + 1], a[3 * i + 2]);
        parcels.push(v3(position), v3(velocity), radius[i], count[i], species[i]);
    }
    let mut fluid = sim.fluid().clone();
    let fill = |field: &mut [f64], name: &str| -> Result<(), RestartError> {
        let v = c.f64(name).ok_or_else(|| missing(name))?;
        if v.len() != field.len() {
            return Err(missing(name));
        }
        field.copy_from_slice(v);
        Ok(())
    };
    fill_faces(&mut fluid.velocity, "fluid_velocity", &fill)?;
    fill_faces(&mut fluid.pressure_gradient, "pressure_gradient", &fill)?;
    fill_cells(&mut fluid.pressure, "pressure", &fill)?;
    let ledger_values = f64s("mass_ledger")?;
    if ledger_values.len() != 4 {
        return Err(missing("mass_ledger"));
    }
    let mut ledger = *sim.ledger();
    ledger.inside = ledger_values[0];
    ledger.inflow = ledger_values[1];
    ledger.outflow = ledger_values[2];
    ledger.initial = ledger_values[3];
    let inj_f = f64s("injector_f64")?;
    let inj_u = c
        .u64("injector_u64")
        .ok_or_else(|| missing("injector_u64"))?;
    let feeds = inj_f.len() / 2;
    if inj_f.len() != 2 * feeds || inj_u.len() != 7 * feeds {
        return Err(missing("injector_*"));
    }
    let injectors = (0..feeds)
        .map(|k| {
            let u = &inj_u[7 * k..7 * k + 7];
            let mut seed = [0u8; 32];
            for (j, word) in u[..4].iter().enumerate() {
                seed[8 * j..8 * j + 8].copy_from_slice(&word.to_le_bytes());
            }
            InjectorState {
                carry: inj_f[2 * k],
                next_radius: inj_f[2 * k + 1],
                seed,
                stream: u[4],
                word_pos: u[5] as u128 | ((u[6] as u128) << 64),
            }
        })
        .collect();
    let snapshot = Snapshot {
        step: c.header.step,
        time: c.header.time,
        parcels,
        fluid,
        ledger,
        injectors,
    };
    sim.restore(snapshot).map_err(|e| RestartError::Restore {
        path: path.to_path_buf(),
        message: e.to_string(),
    })
}

fn fill_faces(
    f: &mut FaceFields,
    prefix: &str,
    fill: &impl Fn(&mut [f64], &str) -> Result<(), RestartError>,
) -> Result<(), RestartError> {
    fill_field(&mut f.x, &format!("{prefix}_x"), fill)?;
    fill_field(&mut f.y, &format!("{prefix}_y"), fill)?;
    fill_field(&mut f.z, &format!("{prefix}_z"), fill)
}

fn fill_cells(
    f: &mut CellField,
    name: &str,
    fill: &impl Fn(&mut [f64], &str) -> Result<(), RestartError>,
) -> Result<(), RestartError> {
    fill_field(f, name, fill)
}

fn fill_field<L: Location>(
    f: &mut Field<L>,
    name: &str,
    fill: &impl Fn(&mut [f64], &str) -> Result<(), RestartError>,
) -> Result<(), RestartError> {
    fill(f.as_mut_slice(), name)
}
