//! `cargo xtask bench`: the coupled step on problems C and B (case 1) at the
//! paper's size, timed per stage, with the peak memory the OS reports.

use std::time::Instant;

use mppic_core::{Simulation, StageTimes};

use crate::verify::load;

/// One benchmarked problem.
pub struct BenchResult {
    /// Problem label.
    pub problem: &'static str,
    /// Steps timed.
    pub steps: u64,
    /// Mean parcels over the timed steps.
    pub parcels: f64,
    /// Cells.
    pub cells: usize,
    /// Stage times summed over the timed steps (s).
    pub stages: StageTimes,
    /// Wall time of the timed steps (s).
    pub wall: f64,
}

fn add(a: &mut StageTimes, b: &StageTimes) {
    a.drag += b.drag;
    a.map_coupling += b.map_coupling;
    a.fluid += b.fluid;
    a.stress += b.stress;
    a.update += b.update;
    a.sort_and_map += b.sort_and_map;
}

/// Run `steps` steps of a shipped case after `warm` untimed ones.
pub fn run(problem: &'static str, file: &str, warm: u64, steps: u64) -> BenchResult {
    let case = load(file);
    let mut sim = Simulation::new(case).expect("case sets up");
    for _ in 0..warm {
        sim.step().expect("step");
    }
    let mut stages = StageTimes::default();
    let mut parcels = 0.0;
    let started = Instant::now();
    for _ in 0..steps {
        let d = sim.step().expect("step");
        add(&mut stages, &d.stages);
        parcels += d.parcels as f64;
    }
    BenchResult {
        problem,
        steps,
        parcels: parcels / steps as f64,
        cells: sim.grid().cell_count(),
        stages,
        wall: started.elapsed().as_secs_f64(),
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
        rayon::current_num_threads(),
        r.steps as f64 / r.wall
    );
    println!(
        "  {:<16} {:>12} {:>16}",
        "stage", "ms per step", "ns/parcel-step"
    );
    for (name, t) in r.stages.named() {
        println!(
            "  {:<16} {:>12.2} {:>16.1}",
            name,
            t / r.steps as f64 * 1e3,
            per(t)
        );
    }
    println!(
        "  {:<16} {:>12.2} {:>16.1}",
        "whole step",
        r.wall / r.steps as f64 * 1e3,
        per(r.wall)
    );
}
