//! `cargo xtask bench`: the coupled step on problems C and B (case 1) at the
//! paper's size, timed per stage, with the peak memory the OS reports.

use std::time::Instant;

use mppic_core::{CaseFile, Simulation, SimulationError, StageTimes, StepDiagnostics};

use crate::verify::load;

/// One benchmarked problem.
pub struct BenchResult {
    /// Problem label.
    pub problem: String,
    /// Steps timed.
    pub steps: u64,
    /// Mean parcels over the timed steps.
    pub parcels: f64,
    /// Cells.
    pub cells: usize,
    /// Stage times summed over the timed steps (s).
    pub stages: StageTimes,
    /// Each stage's median over the timed steps (s per step), in the
    /// order of [`StageTimes::named`].
    pub median_stages: [f64; 5],
    /// Wall time of the timed steps (s).
    pub wall: f64,
    /// The median step's wall time (s): on a shared machine steady where
    /// the mean takes in every stall.
    pub median_step: f64,
    /// Worker threads it ran on.
    pub threads: usize,
    /// Mean outer, momentum (x, y, z) and pressure iterations per step.
    pub iterations: Iterations,
}

/// Mean fluid iterations per timed step.
#[derive(Debug, Clone, Copy, Default)]
pub struct Iterations {
    /// Outer (momentum–pressure) iterations.
    pub outer: f64,
    /// Momentum iterations of each component, all outer iterations together.
    pub momentum: [f64; 3],
    /// Pressure iterations, all corrections together.
    pub pressure: f64,
}

fn add(a: &mut StageTimes, b: &StageTimes) {
    a.drag_and_map += b.drag_and_map;
    a.fluid += b.fluid;
    a.stress += b.stress;
    a.update += b.update;
    a.sort_and_map += b.sort_and_map;
}

/// Run `steps` steps of a shipped case after `warm` untimed ones.
pub fn run(problem: &str, file: &str, warm: u64, steps: u64) -> BenchResult {
    run_case(problem, load(file), |_| Ok(()), warm, steps).unwrap_or_else(|e| panic!("{e}"))
}

/// Run `steps` steps of `case` (at least one) after `restore` (which may
/// set the state from a checkpoint) and `warm` untimed steps; a case that
/// does not set up, a state that does not restore or a step that fails is an
/// error message.
pub fn run_case(
    problem: &str,
    case: CaseFile,
    restore: impl FnOnce(&mut Simulation) -> Result<(), String>,
    warm: u64,
    steps: u64,
) -> Result<BenchResult, String> {
    let steps = steps.max(1);
    let mut sim = Simulation::new(case).map_err(|e| format!("{problem}: {e}"))?;
    restore(&mut sim).map_err(|e| format!("{problem}: {e}"))?;
    let step = |sim: &mut Simulation| sim.step().map_err(|e| format!("{problem}: {e}"));
    for _ in 0..warm {
        step(&mut sim)?;
    }
    let mut stages = StageTimes::default();
    let mut each_step = Vec::with_capacity(steps as usize);
    let mut parcels = 0.0;
    let mut iterations = Iterations::default();
    let started = Instant::now();
    for _ in 0..steps {
        let d = timed_step(&mut sim).map_err(|e| format!("{problem}: {e}"))?;
        add(&mut stages, &d.stages);
        each_step.push((d.stages.named().map(|(_, t)| t), d.wall_seconds));
        parcels += d.parcels as f64;
        iterations.outer += d.outer_iterations as f64;
        for (m, &i) in iterations.momentum.iter_mut().zip(&d.momentum_iterations) {
            *m += i as f64;
        }
        iterations.pressure += d.pressure_iterations as f64;
    }
    let per_step = 1.0 / steps as f64;
    iterations.outer *= per_step;
    iterations.momentum = iterations.momentum.map(|m| m * per_step);
    iterations.pressure *= per_step;
    let wall = started.elapsed().as_secs_f64();
    let median_stages =
        std::array::from_fn(|i| median(each_step.iter().map(|(stages, _)| stages[i])));
    Ok(BenchResult {
        problem: problem.to_string(),
        steps,
        parcels: parcels * per_step,
        cells: sim.grid().cell_count(),
        stages,
        median_stages,
        wall,
        median_step: median(each_step.iter().map(|&(_, step)| step)),
        threads: rayon::current_num_threads(),
        iterations,
    })
}

/// One timed step: its own function, never inlined, so that
/// `bench --instructions` can count in it alone (`crate::instructions`).
#[inline(never)]
pub fn timed_step(sim: &mut Simulation) -> Result<StepDiagnostics, SimulationError> {
    sim.step()
}

/// The median of `values` (the mean of the middle two of an even count).
fn median(values: impl Iterator<Item = f64>) -> f64 {
    let mut v: Vec<f64> = values.collect();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    match n {
        0 => f64::NAN,
        _ if n % 2 == 1 => v[n / 2],
        _ => 0.5 * (v[n / 2 - 1] + v[n / 2]),
    }
}

/// Peak resident memory of this process (bytes), from /proc/self/status.
pub fn peak_memory() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

/// Print the table of one result.
pub fn print(r: &BenchResult) {
    let per = |s: f64| s / (r.steps as f64 * r.parcels) * 1e9;
    println!(
        "\n{}: {} steps, {:.0} parcels, {} cells, {} threads, {:.2} steps/s",
        r.problem,
        r.steps,
        r.parcels,
        r.cells,
        r.threads,
        r.steps as f64 / r.wall
    );
    println!(
        "  {:<16} {:>12} {:>16} {:>10}",
        "stage", "ms per step", "ns/parcel-step", "median ms"
    );
    for ((name, t), m) in r.stages.named().into_iter().zip(r.median_stages) {
        println!(
            "  {:<16} {:>12.2} {:>16.1} {:>10.2}",
            name,
            t / r.steps as f64 * 1e3,
            per(t),
            m * 1e3
        );
    }
    println!(
        "  {:<16} {:>12.2} {:>16.1} {:>10.2}",
        "whole step",
        r.wall / r.steps as f64 * 1e3,
        per(r.wall),
        r.median_step * 1e3
    );
    let it = &r.iterations;
    println!(
        "  fluid iterations per step: outer {:.2}, momentum {:.1} / {:.1} / {:.1}, pressure {:.1}",
        it.outer, it.momentum[0], it.momentum[1], it.momentum[2], it.pressure
    );
}

/// Problem C on one thread and in MPPICFoam (one core) for the same 50
/// steps, and the ratios per parcel-step; `all` is our run on every thread.
/// False (with the reason printed) when MPPICFoam could not be run.
pub fn against_openfoam(all: &BenchResult) -> bool {
    let file = "gravity-settling.ron";
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("thread pool")
        .install(|| run("problem C (162,057 parcels), 1 thread", file, 5, all.steps));
    print(&one);
    let dir = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../target/bench-openfoam")
        .join(file.trim_end_matches(".ron"));
    let foam = match crate::openfoam::run(&load(file), all.steps, &dir) {
        Ok(f) => f,
        Err(e) => {
            eprintln!("--vs-openfoam: {e}");
            return false;
        }
    };
    let ns = |seconds_per_step: f64, parcels: f64| seconds_per_step / parcels * 1e9;
    let foam_ns = ns(foam.seconds_per_step, foam.parcels as f64);
    let one_ns = ns(one.wall / one.steps as f64, one.parcels);
    let all_ns = ns(all.wall / all.steps as f64, all.parcels);
    println!(
        "\nMPPICFoam (OpenFOAM v1912, 1 core, case in {}): {} steps, {} parcels",
        foam.dir.display(),
        foam.steps,
        foam.parcels
    );
    println!(
        "  {:<28} {:>12} {:>16} {:>12}",
        "", "ms per step", "ns/parcel-step", "MPPICFoam ÷"
    );
    for (name, v) in [
        ("MPPICFoam, 1 core", foam_ns),
        ("mppic, 1 thread", one_ns),
        (&*format!("mppic, {} threads", all.threads), all_ns),
    ] {
        println!(
            "  {:<28} {:>12.1} {:>16.0} {:>12.1}",
            name,
            v * foam.parcels as f64 * 1e-6,
            v,
            foam_ns / v
        );
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A short bench of the quick-start case: the counts are the run's, the
    /// stages fit inside the wall time, and the fluid iterated.
    #[test]
    fn a_case_bench_counts_what_it_ran() {
        let r = run("quick-start", "quickstart.ron", 2, 6);
        assert_eq!(r.steps, 6);
        assert_eq!(r.parcels, 6000.0);
        assert_eq!(r.cells, 250);
        let staged: f64 = r.stages.named().iter().map(|(_, t)| t).sum();
        assert!(
            staged > 0.0 && staged <= r.wall,
            "{staged} s of {} s",
            r.wall
        );
        // Each stage's median is at most its sum over the steps, and the
        // median step at most the wall time.
        for ((_, sum), median) in r.stages.named().into_iter().zip(r.median_stages) {
            assert!((0.0..=sum).contains(&median), "{median} s of {sum} s");
        }
        assert!(r.median_step > 0.0 && r.median_step <= r.wall);
        assert!(r.iterations.outer >= 1.0);
        assert!(r.iterations.pressure >= r.iterations.outer);
        assert!(r.iterations.momentum.iter().all(|&m| m >= 1.0));
    }

    #[test]
    fn median_of_odd_and_even_counts() {
        assert_eq!(median([3.0, 1.0, 2.0].into_iter()), 2.0);
        assert_eq!(median([4.0, 1.0, 3.0, 2.0].into_iter()), 2.5);
        assert!(median(std::iter::empty()).is_nan());
    }

    /// A bench from a checkpoint starts from the checkpoint's state, and
    /// one that does not restore is an error naming the problem.
    #[test]
    fn a_bench_from_a_checkpoint_starts_there() {
        let text = std::fs::read_to_string(crate::verify::shipped("quickstart.ron"))
            .expect("the quick-start case");
        let dir = tempfile::tempdir().expect("a temporary folder");
        let mut sim = Simulation::new(load("quickstart.ron")).expect("sets up");
        for _ in 0..3 {
            sim.step().expect("a step");
        }
        let checkpoint = mppic::checkpoint::write(&sim, &text, dir.path()).expect("written");
        let mut restored_at = None;
        let r = run_case(
            "restored",
            load("quickstart.ron"),
            |sim| {
                mppic::checkpoint::restore(sim, &text, &checkpoint).map_err(|e| e.to_string())?;
                restored_at = Some((sim.step_count(), sim.time()));
                Ok(())
            },
            1,
            2,
        )
        .expect("runs");
        assert_eq!(restored_at, Some((3, sim.time())));
        assert_eq!(r.steps, 2);
        let e = run_case(
            "broken",
            load("quickstart.ron"),
            |_| Err("no such checkpoint".into()),
            0,
            1,
        )
        .err()
        .expect("an error");
        assert_eq!(e, "broken: no such checkpoint");
    }

    /// A case that does not set up is an error naming the problem.
    #[test]
    fn a_case_that_does_not_set_up_is_an_error() {
        let mut case = load("quickstart.ron");
        case.time.step = -1.0;
        let e = run_case("broken", case, |_| Ok(()), 0, 1)
            .err()
            .expect("an error");
        assert!(e.starts_with("broken: "), "{e}");
    }
}
