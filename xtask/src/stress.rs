//! `cargo xtask stress`: the robustness suite of `cases/stress/` (issue 8).
//! Each case must finish with finite fields and an exact parcel mass balance
//! — or stop early with a diagnostic that names the cause — and its largest
//! θp is reported against close pack.

use std::path::PathBuf;
use std::time::Instant;

use mppic_core::{CaseFile, Simulation};

/// One case's outcome.
pub struct Outcome {
    /// Case name.
    pub name: String,
    /// Steps taken.
    pub steps: u64,
    /// Largest cell θp over the run, and at the end.
    pub max_theta: (f64, f64),
    /// Close pack of the case's stress model (None without one).
    pub close_pack: Option<f64>,
    /// Worst continuity residual.
    pub continuity: f64,
    /// Final mass imbalance relative to the mass in play.
    pub mass_error: f64,
    /// Wall time (s).
    pub seconds: f64,
    /// `None` when it finished; the diagnostic when it stopped.
    pub stopped: Option<String>,
}

impl Outcome {
    /// Mass exact, and either finished with θp ≤ 1 everywhere at the end
    /// and, with a stress model, no more than 5 % above close pack at the
    /// end — or stopped early with a diagnostic that names the cause.
    pub fn pass(&self) -> bool {
        let packed = self.close_pack.is_none_or(|c| self.max_theta.1 <= 1.05 * c);
        let sound = match self.stopped.as_deref() {
            None => self.max_theta.1 <= 1.0 && packed,
            Some(why) => !why.is_empty(),
        };
        self.mass_error <= 1e-12 && sound
    }
}

/// The cases of `cases/stress/`, in name order.
pub fn cases() -> Vec<PathBuf> {
    let dir = crate::verify::shipped("stress");
    let mut v: Vec<PathBuf> = std::fs::read_dir(&dir)
        .map(|r| {
            r.filter_map(|e| e.ok())
                .map(|e| e.path())
                .filter(|p| p.extension().is_some_and(|x| x == "ron"))
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

/// Run one case (its end time capped at `max_end` when given).
pub fn run(path: &std::path::Path, max_end: Option<f64>) -> Outcome {
    let (mut case, text) = CaseFile::read(path).unwrap_or_else(|e| panic!("{e}"));
    case.validate(&text, path).unwrap_or_else(|e| panic!("{e}"));
    if let Some(end) = max_end {
        case.time.end = case.time.end.min(case.time.start + end);
    }
    let close_pack = case.stress.as_ref().map(|s| s.model.close_pack());
    let end = case.time.end;
    let name = case.name.clone();
    let started = Instant::now();
    let mut sim = Simulation::new(case).expect("case sets up");
    let mut max_theta = sim.volume_fraction().max();
    let mut continuity = 0.0f64;
    let mut stopped = None;
    let steps = ((end - sim.time()) / sim.dt()).round() as u64;
    for _ in 0..steps {
        match sim.step() {
            Ok(d) => {
                max_theta = max_theta.max(d.max_volume_fraction);
                continuity = continuity.max(d.continuity_residual);
            }
            Err(e) => {
                stopped = Some(e.to_string());
                break;
            }
        }
    }
    let d = sim.last_diagnostics();
    let scale = d.mass_inside.max(d.mass_in).max(d.mass_out).max(1e-300);
    Outcome {
        name,
        steps: sim.step_count(),
        max_theta: (max_theta, sim.volume_fraction().max()),
        close_pack,
        continuity,
        mass_error: if d.mass_inside == 0.0 && d.mass_in == 0.0 {
            0.0
        } else {
            d.mass_imbalance.abs() / scale
        },
        seconds: started.elapsed().as_secs_f64(),
        stopped,
    }
}

/// Print the table; true when every case passed.
pub fn report(outcomes: &[Outcome]) -> bool {
    println!(
        "\n{:<22} {:>6} {:>10} {:>10} {:>9} {:>11} {:>10} {:>8}  result",
        "case", "steps", "max θp", "end θp", "θp/θcp", "continuity", "mass err", "wall s"
    );
    for o in outcomes {
        let ratio = o
            .close_pack
            .map(|c| format!("{:.3}", o.max_theta.1 / c))
            .unwrap_or_else(|| "—".into());
        println!(
            "{:<22} {:>6} {:>10.4} {:>10.4} {:>9} {:>11.2e} {:>10.1e} {:>8.1}  {}",
            o.name,
            o.steps,
            o.max_theta.0,
            o.max_theta.1,
            ratio,
            o.continuity,
            o.mass_error,
            o.seconds,
            match (&o.stopped, o.pass()) {
                (Some(s), _) => format!("STOPPED: {s}"),
                (None, true) => "PASS".into(),
                (None, false) => "FAIL".into(),
            }
        );
    }
    let failed = outcomes.iter().filter(|o| !o.pass()).count();
    println!("\n{} passed, {} failed", outcomes.len() - failed, failed);
    failed == 0
}
