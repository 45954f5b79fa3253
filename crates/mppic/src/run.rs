//! `mppic run`: step a case to its end time with a progress bar, then print
//! a summary.

use std::path::PathBuf;
use std::time::Instant;

use indicatif::{ProgressBar, ProgressStyle};
use mppic_core::{Simulation, SimulationError, StepDiagnostics};

/// Options of one run.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Output folder.
    pub out: PathBuf,
    /// End time override (s).
    pub end: Option<f64>,
    /// Show a progress bar.
    pub progress: bool,
}

/// What a finished (or stopped) run reports.
#[derive(Debug, Clone, Default)]
pub struct RunSummary {
    /// Steps taken.
    pub steps: u64,
    /// Wall time (s).
    pub wall_seconds: f64,
    /// Parcel-steps per second.
    pub parcel_steps_per_second: f64,
    /// Largest cell θp over the run.
    pub max_volume_fraction: f64,
    /// Worst continuity residual over the run.
    pub worst_continuity: f64,
    /// Largest per-step volume mismatch (θp per step; see
    /// `mppic_core::Simulation::volume_mismatch`).
    pub worst_volume_mismatch: f64,
    /// Final mass imbalance (kg).
    pub mass_imbalance: f64,
    /// Final diagnostics.
    pub last: StepDiagnostics,
    /// Steps whose fluid solve did not converge.
    pub unconverged_steps: u64,
}

/// How a run ended.
#[derive(Debug)]
pub enum RunEnd {
    /// It reached its end time.
    Finished,
    /// It was interrupted (SIGINT/SIGTERM) after a complete step.
    Interrupted,
    /// A step failed (non-finite value, solver failure).
    Failed(SimulationError),
}

/// Run `sim` to `end` (s), calling `each_step` after every step; stops
/// early when `each_step` breaks or `interrupted` becomes true.
pub fn run_case(
    mut sim: Simulation,
    end: f64,
    progress: bool,
    interrupted: &std::sync::atomic::AtomicBool,
    mut each_step: impl FnMut(&Simulation, &StepDiagnostics) -> std::ops::ControlFlow<()>,
) -> (Simulation, RunSummary, RunEnd) {
    let options = RunOptions {
        out: PathBuf::new(),
        end: Some(end),
        progress,
    };
    let end = options.end.unwrap_or(end);
    let steps_total = sim.step_count() + ((end - sim.time()) / sim.dt()).round().max(0.0) as u64;
    let bar = if options.progress {
        let bar = ProgressBar::new(steps_total);
        bar.set_style(
            ProgressStyle::with_template(
                "{elapsed_precise} [{bar:30}] {pos}/{len} steps  {msg}  ETA {eta}",
            )
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        bar
    } else {
        ProgressBar::hidden()
    };
    let started = Instant::now();
    let mut summary = RunSummary::default();
    let mut parcel_steps = 0.0;
    let mut how = RunEnd::Finished;
    while sim.step_count() < steps_total {
        if interrupted.load(std::sync::atomic::Ordering::SeqCst) {
            how = RunEnd::Interrupted;
            break;
        }
        let diag = match sim.step() {
            Ok(d) => d,
            Err(e) => {
                // The failed step's own state (an overfilled cell, say) is
                // in the last diagnostics: the summary reports it too.
                summary.max_volume_fraction = summary
                    .max_volume_fraction
                    .max(sim.last_diagnostics().max_volume_fraction);
                how = RunEnd::Failed(e);
                break;
            }
        };
        parcel_steps += diag.parcels as f64;
        summary.max_volume_fraction = summary.max_volume_fraction.max(diag.max_volume_fraction);
        summary.worst_continuity = summary.worst_continuity.max(diag.continuity_residual);
        summary.worst_volume_mismatch = summary.worst_volume_mismatch.max(diag.volume_mismatch);
        if !diag.converged {
            summary.unconverged_steps += 1;
            if summary.unconverged_steps == 1 {
                let warning = format!(
                    "warning: step {} (t = {:.6} s): the fluid solve did not reach its tolerance \
                     ({} outer, {} pressure iterations; continuity residual {:.2e}); \
                     later ones are counted in the summary and recorded per step. Where \
                     fast gas couples neighbouring faces strongly (a bubbling bed), \
                     `solver: Solver(velocity_correction: NeighbourCorrector)` converges \
                     in far fewer outer iterations",
                    diag.step,
                    diag.time,
                    diag.outer_iterations,
                    diag.pressure_iterations,
                    diag.continuity_residual
                );
                // A hidden bar (output not a terminal, as in a log) drops
                // its println: the warning must reach the log all the same.
                if bar.is_hidden() {
                    eprintln!("{warning}");
                } else {
                    bar.println(warning);
                }
            }
        }
        let elapsed = started.elapsed().as_secs_f64();
        bar.set_position(sim.step_count());
        bar.set_message(format!(
            "t = {:.4} s  {:.1} steps/s  {} parcels  θp max {:.3}",
            diag.time,
            sim.step_count() as f64 / elapsed.max(1e-9),
            diag.parcels,
            diag.max_volume_fraction
        ));
        if each_step(&sim, &diag).is_break() {
            break;
        }
    }
    bar.finish_and_clear();
    summary.steps = sim.step_count();
    summary.wall_seconds = started.elapsed().as_secs_f64();
    summary.parcel_steps_per_second = parcel_steps / summary.wall_seconds.max(1e-12);
    summary.last = *sim.last_diagnostics();
    summary.mass_imbalance = summary.last.mass_imbalance;
    (sim, summary, how)
}
