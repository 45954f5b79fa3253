//! The `mppic` command line.
//!
//! - `mppic run case.ron [--out DIR] [--threads N] [--end T]`
//! - `mppic check case.ron`
//! - `mppic export run.mcap --vtk DIR`
//!
//! Exit codes: 0 success, 2 bad input, 1 a run that stopped on a diagnostic,
//! 130 an interrupted run.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use mppic::output::Output;
use mppic::run::{run_case, RunEnd};
use mppic_core::CaseFile;

#[derive(Parser)]
#[command(
    name = "mppic",
    version,
    about = "MP-PIC dense particle-flow solver (Snider 2001)"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a case to its end time.
    Run {
        /// The case file (RON).
        case: PathBuf,
        /// Output folder (default: runs/<case name>).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Worker threads (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
        /// End time override (s).
        #[arg(long)]
        end: Option<f64>,
        /// Continue from this checkpoint (written by an earlier run of the
        /// same case file); the result is bit for bit that of the run that
        /// was never stopped, with the same thread count.
        #[arg(long)]
        restart: Option<PathBuf>,
    },
    /// Validate a case and print what a run would do.
    Check {
        /// The case file (RON).
        case: PathBuf,
    },
    /// Convert a recording to VTK files that ParaView opens.
    Export {
        /// The recording (`.mcap`, as `mppic run` writes it).
        recording: PathBuf,
        /// Write VTK XML files to this folder: a `.vtr` rectilinear grid of
        /// the cell fields and a `.vtp` of the parcels per frame, and
        /// `fields.pvd` / `parcels.pvd` collections over time.
        #[arg(long, value_name = "DIR")]
        vtk: PathBuf,
    },
}

fn load(path: &Path) -> Result<(CaseFile, String), ExitCode> {
    CaseFile::load(path).map_err(|e| {
        eprintln!("error: {e}");
        ExitCode::from(2)
    })
}

/// `mppic export`: read the recording (a cut-off one up to its last complete
/// record) and write the VTK files.
fn export(recording: &Path, dir: &Path) -> ExitCode {
    let reader = match mppic_record::Reader::open(recording) {
        Ok(r) => r,
        Err(e) => {
            eprintln!(
                "error: {}: cannot read the recording: {e}",
                recording.display()
            );
            return ExitCode::from(2);
        }
    };
    if let Some(t) = reader.truncation() {
        eprintln!(
            "warning: {} is cut off after {} of {} bytes ({}); exporting what it holds",
            recording.display(),
            t.valid_bytes,
            t.file_bytes,
            t.reason
        );
    }
    match mppic_record::export_vtk(&reader, dir) {
        Ok(x) => {
            println!(
                "{} frames from {} to {}: {} and {}",
                x.field_files.len(),
                recording.display(),
                dir.display(),
                x.fields_pvd.display(),
                x.parcels_pvd.display()
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!(
                "error: exporting {} to {}: {e}",
                recording.display(),
                dir.display()
            );
            ExitCode::from(2)
        }
    }
}

/// Bytes the step loop holds per parcel and per cell, from the arrays it
/// keeps: per parcel its arrays, the sort's one scratch array per element
/// type, its keys and slots, the drag coefficient and the move outcome; per
/// cell the fluid state, the 21 face-node sums, θp, the three momentum face
/// sets, the pressure system and its multigrid, the stress fields when a
/// model is set. An estimate, not a measurement: `cargo xtask bench`
/// reports the peak from the OS (186.8 MB above the bare process on problem
/// B case 1 when this gives 179.6).
fn memory_per_item(sim: &mppic_core::Simulation) -> (usize, usize) {
    // position, velocity (2 × 24), radius, count (2 × 8), species (2).
    let parcel_arrays = 24 + 24 + 8 + 8 + 2;
    let sort = 24 + 8 + 2 + 4 + 4; // scratch per type; cell key, source slot
    let per_parcel = parcel_arrays + sort + 8 + 4; // drag, move outcome
                                                   // Face fields are counted once per cell per face set.
    let fluid = 3 * 8 + 3 * 8 + 8 + 3 * 8; // velocity, ∇p, pressure; face fluxes
    let coupling = 21 * 8;
    let volume_fraction = 2 * 8; // θp and θp before the step
                                 // Per face: matrix values (7 × 8), row pointer, row mask, kind, adjacent
                                 // cells (2 × 4), seven per-step arrays, six BiCGSTAB vectors.
    let momentum = 3 * (7 * 8 + 4 + 1 + 1 + 8 + 7 * 8 + 6 * 8);
    // Operator (4 × 8), CG vectors (4 × 8), divergence, particle divergence,
    // correction (3 × 8), the multigrid's finest level (1/diag, residual)
    // and its coarser levels (about 1/8 of the fine cost each, summed).
    let pressure = 4 * 8 + 4 * 8 + 3 * 8 + 2 * 8 + 16;
    let stress = if sim.case().stress.is_some() {
        8 + 3 * 8 + 8 + 6 * 8
    } else {
        0
    };
    (
        per_parcel,
        fluid + coupling + volume_fraction + momentum + pressure + stress,
    )
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Command::Export { recording, vtk } => export(&recording, &vtk),
        Command::Check { case: path } => {
            let (case, _) = match load(&path) {
                Ok(c) => c,
                Err(code) => return code,
            };
            let sim = match mppic_core::Simulation::new(case) {
                Ok(s) => s,
                Err(e) => {
                    eprintln!("error: {}: {e}", path.display());
                    return ExitCode::from(2);
                }
            };
            let g = sim.grid();
            println!("case        {}", sim.case().name);
            println!("cells       {:?} = {}", g.cells(), g.cell_count());
            println!("parcels     {}", sim.parcels().len());
            for (i, r) in sim.placement().iter().enumerate() {
                println!(
                    "region {i}    {} parcels, {:.2} particles/parcel, θp cell mean {:.4} (min {:.4}, max {:.4})",
                    r.parcels, r.particles_per_parcel, r.cell_mean, r.cell_min, r.cell_max
                );
            }
            println!("θp mapped   max {:.4}", sim.volume_fraction().max());
            let (per_parcel, per_cell) = memory_per_item(&sim);
            let parcels = sim.parcels().len() as f64;
            let cells = g.cell_count() as f64;
            println!(
                "memory      about {:.1} MB ({per_parcel} B per parcel × {} parcels + {per_cell} B per cell × {} cells)",
                (per_parcel as f64 * parcels + per_cell as f64 * cells) / 1e6,
                sim.parcels().len(),
                g.cell_count()
            );
            let steps = ((sim.case().time.end - sim.time()) / sim.dt()).round();
            println!(
                "steps       {steps} of {} s to {} s",
                sim.dt(),
                sim.case().time.end
            );
            ExitCode::SUCCESS
        }
        Command::Run {
            case,
            out,
            threads,
            end,
            restart,
        } => {
            // The whole run goes on the pool's own threads: each parallel
            // loop of the step then starts on a worker, instead of waking the
            // pool from this thread and sleeping until it is done (the
            // kernel's wake-ups were 6 % of a one-thread problem B run).
            let pool = match threads {
                Some(0) => None,
                Some(n) => rayon::ThreadPoolBuilder::new().num_threads(n).build().ok(),
                None => rayon::ThreadPoolBuilder::new().build().ok(),
            };
            let Some(pool) = pool else {
                eprintln!(
                    "error: --threads {}: cannot start that many threads (give at least 1)",
                    threads.unwrap_or(0)
                );
                return ExitCode::from(2);
            };
            pool.install(|| run_command(&case, out, end, restart))
        }
    }
}

/// `mppic run`, on the calling thread's rayon pool.
fn run_command(
    case: &Path,
    out: Option<PathBuf>,
    end: Option<f64>,
    restart: Option<PathBuf>,
) -> ExitCode {
    let (case_file, text) = match load(case) {
        Ok(c) => c,
        Err(code) => return code,
    };
    let end_time = end.unwrap_or(case_file.time.end);
    if !(end_time.is_finite() && end_time > case_file.time.start) {
        eprintln!(
            "error: --end {end_time} must be after the case's start time {} s",
            case_file.time.start
        );
        return ExitCode::from(2);
    }
    let out = out.unwrap_or_else(|| PathBuf::from("runs").join(&case_file.name));
    let checkpoint_every = case_file.output.checkpoint_every;
    let mut sim = match mppic_core::Simulation::new(case_file) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {}: {e}", case.display());
            return ExitCode::from(2);
        }
    };
    if let Some(path) = &restart {
        if let Err(e) = mppic::checkpoint::restore(&mut sim, &text, path) {
            eprintln!("error: --restart {e}");
            return ExitCode::from(2);
        }
        println!(
            "continuing from step {} (t = {} s) of {}",
            sim.step_count(),
            sim.time(),
            path.display()
        );
    }
    let checkpoints = out.join("checkpoints");
    let mut output = match Output::create(&out, &sim, &text) {
        Ok(o) => o,
        Err(e) => {
            eprintln!("error: output folder {}: {e}", out.display());
            return ExitCode::from(2);
        }
    };
    let interrupted = Arc::new(AtomicBool::new(false));
    {
        let flag = interrupted.clone();
        // SIGINT and SIGTERM: finish the step, close the recording.
        let _ = ctrlc::set_handler(move || flag.store(true, Ordering::SeqCst));
    }
    let mut write_error = None;
    let mut checkpoint_error = None;
    let (sim, s, how) = run_case(sim, end_time, true, &interrupted, |sim, d| {
        if let Err(e) = output.step(sim, d) {
            write_error = Some(e);
            return std::ops::ControlFlow::Break(());
        }
        if checkpoint_every.is_some_and(|k| sim.step_count() % k as u64 == 0) {
            if let Err(e) = mppic::checkpoint::write(sim, &text, &checkpoints) {
                checkpoint_error = Some(e.to_string());
                return std::ops::ControlFlow::Break(());
            }
        }
        std::ops::ControlFlow::Continue(())
    });
    if let Some(e) = checkpoint_error {
        eprintln!("stopped: cannot write a checkpoint: {e}");
        return ExitCode::from(1);
    }
    // A last checkpoint of the state the run ended in (finished,
    // interrupted or stopped), so it can always be continued.
    let last_checkpoint = match mppic::checkpoint::write(&sim, &text, &checkpoints) {
        Ok(p) => Some(p),
        Err(e) => {
            eprintln!("warning: could not write the last checkpoint: {e}");
            None
        }
    };
    if let Some(e) = write_error {
        eprintln!("stopped: cannot write the recording: {e}");
        return ExitCode::from(1);
    }
    if !matches!(how, RunEnd::Finished) {
        // The last frame shows the state the run stopped in.
        if let Err(e) = output.frame(&sim) {
            eprintln!("warning: could not write the last frame: {e}");
        }
    }
    let frames = output.frames();
    let path = match output.finish() {
        Ok(p) => p,
        Err(e) => {
            eprintln!("error: closing the recording: {e}");
            return ExitCode::from(1);
        }
    };
    println!(
        "{} steps in {:.2} s ({:.3e} parcel-steps/s, {:.0} ns per parcel-step); {} parcels; mass imbalance {:.3e} kg; largest θp {:.4}; worst continuity residual {:.3e}; worst volume mismatch {:.2e}; {} unconverged steps",
        s.steps,
        s.wall_seconds,
        s.parcel_steps_per_second,
        1e9 / s.parcel_steps_per_second.max(1e-300),
        s.last.parcels,
        s.mass_imbalance,
        s.max_volume_fraction,
        s.worst_continuity,
        s.worst_volume_mismatch,
        s.unconverged_steps
    );
    println!("recording: {} ({frames} frames)", path.display());
    match how {
        RunEnd::Finished => ExitCode::SUCCESS,
        RunEnd::Interrupted => {
            println!(
                "interrupted at t = {:.6} s (step {}); the recording is complete up to there",
                sim.time(),
                sim.step_count()
            );
            if let Some(p) = &last_checkpoint {
                println!(
                    "resume with: mppic run {} --out {} --restart {}",
                    case.display(),
                    out.display(),
                    p.display()
                );
            }
            ExitCode::from(130)
        }
        RunEnd::Failed(e) => {
            eprintln!("stopped: {e}");
            ExitCode::from(1)
        }
    }
}
