//! `cargo xtask bench --case FILE --instructions`: the instructions the
//! timed steps execute, counted by callgrind (valgrind), per stage and per
//! parcel-step. On a shared machine the timings of one binary swing by
//! tens of per cent within minutes, and some hosts give no hardware
//! counters; an instruction count does not depend on what else runs, so
//! two builds can be compared with one run each (the particle stages are
//! bound by the instructions they issue, `docs/performance.md`, session
//! 29). It is not a time: memory stalls, which it does not see, still
//! count on a loaded machine.

use std::collections::HashMap;
use std::path::Path;
use std::process::{Command, ExitCode};

use mppic_core::CaseFile;

/// The function callgrind counts in: one timed step of the bench
/// (`bench::timed_step`), so that set-up, restore and warm-up steps are
/// left out.
const TIMED_STEP: &str = "xtask::bench::timed_step";

/// The stages of [`mppic_core::StageTimes`] by the functions that do their
/// work, each named by a stem and the copies it has: a particle stage has
/// one copy per instruction set (`widest_instructions!`), of which a run
/// calls one.
const STAGES: [(&str, &[&str]); 5] = [
    (
        "drag + map to faces",
        &[
            "mppic_core::simulation::Simulation::drag_and_map_",
            "mppic_core::simulation::Simulation::map_mean_velocity_",
        ],
    ),
    (
        "fluid solve",
        &["mppic_fluid::solver::FluidSolver::step_packed"],
    ),
    (
        "stress",
        &["mppic_core::simulation::Simulation::compute_stress_"],
    ),
    (
        "update + move",
        &["mppic_core::simulation::Simulation::update_parcels_"],
    ),
    (
        "sort + map θp",
        &["mppic_core::simulation::Simulation::sort_and_map_"],
    ),
];

/// The suffixes of a particle stage's copies.
const COPIES: [&str; 3] = ["avx512", "avx2", "portable"];

/// Whether `name` is a function of `stem`: the stem itself (a stem that
/// names one function) or one of its copies.
fn is_stage_function(name: &str, stem: &str) -> bool {
    if stem.ends_with('_') {
        name.strip_prefix(stem)
            .is_some_and(|copy| COPIES.contains(&copy))
    } else {
        name == stem
    }
}

/// Inclusive instruction counts per function of a callgrind output file:
/// each function's own instructions plus those of the calls it made. Only
/// what the file needs is read: the function names (with callgrind's name
/// compression, `fn=(id) name` once and `fn=(id)` after, shared with
/// `cfn=`) and cost lines: a function's own, and after each `calls=` line
/// the inclusive cost of that call. A function that calls itself would count its inner calls
/// twice; none of the stages does.
pub fn inclusive_costs(text: &str) -> Result<HashMap<String, u64>, String> {
    let mut names: HashMap<String, String> = HashMap::new();
    let mut inclusive: HashMap<String, u64> = HashMap::new();
    let mut positions = 1;
    let mut current: Option<String> = None;
    // `fn=(id) name`, `fn=(id)` or `fn=name` to the name.
    let mut name_of = |spec: &str| -> String {
        let spec = spec.trim();
        if let Some(rest) = spec.strip_prefix('(') {
            if let Some((id, name)) = rest.split_once(')') {
                let name = name.trim();
                if name.is_empty() {
                    return names.get(id).cloned().unwrap_or_else(|| format!("({id})"));
                }
                names.insert(id.to_string(), name.to_string());
                return name.to_string();
            }
        }
        spec.to_string()
    };
    for (n, line) in text.lines().enumerate() {
        if let Some(p) = line.strip_prefix("positions:") {
            positions = p.split_whitespace().count().max(1);
        } else if let Some(spec) = line.strip_prefix("fn=") {
            current = Some(name_of(spec));
        } else if let Some(spec) = line.strip_prefix("cfn=") {
            // Registers the callee's name for later `fn=(id)` lines.
            name_of(spec);
        } else if line.starts_with(|c: char| c.is_ascii_digit() || "+-*".contains(c)) {
            let cost = line
                .split_whitespace()
                .nth(positions)
                .map_or(Ok(0), str::parse::<u64>)
                .map_err(|e| format!("callgrind output, line {}: {e}", n + 1))?;
            // Costs before any `fn=` belong to no function.
            // A cost line is the function's own cost or, after a `calls=`
            // line, the inclusive cost of that call: both count.
            if let Some(f) = &current {
                *inclusive.entry(f.clone()).or_insert(0) += cost;
            }
        }
    }
    Ok(inclusive)
}

/// valgrind on this machine, or a message saying how to get it.
fn ensure_valgrind() -> Result<(), String> {
    let have = || {
        Command::new("valgrind")
            .arg("--version")
            .output()
            .is_ok_and(|o| o.status.success())
    };
    crate::debian::ensure_package("valgrind", "valgrind (callgrind)", have)
}

/// Run this xtask's `bench --case` under callgrind on one thread, counting
/// only the timed steps, and print the instructions per stage.
pub fn count(case: &Path, from: Option<&Path>, warm: u64, steps: u64) -> ExitCode {
    // The case read and validated here first, so that a bad file is its
    // own message rather than one in valgrind's output.
    if let Err(e) = CaseFile::read(case).and_then(|(c, text)| c.validate(&text, case)) {
        eprintln!("{e}");
        return ExitCode::FAILURE;
    }
    if let Err(e) = ensure_valgrind() {
        eprintln!("error: {e}");
        return ExitCode::FAILURE;
    }
    let exe = match std::env::current_exe() {
        Ok(exe) => exe,
        Err(e) => {
            eprintln!("error: this program's path: {e}");
            return ExitCode::FAILURE;
        }
    };
    let out = std::env::temp_dir().join(format!("mppic-callgrind-{}.out", std::process::id()));
    let mut command = Command::new("valgrind");
    command
        .arg("--tool=callgrind")
        .arg(format!("--callgrind-out-file={}", out.display()))
        .arg(format!("--toggle-collect={TIMED_STEP}"))
        .arg(exe)
        .args(["bench", "--threads", "1", "--case"])
        .arg(case)
        .args(["--warm", &warm.to_string(), "--steps", &steps.to_string()]);
    if let Some(from) = from {
        command.arg("--from").arg(from);
    }
    eprintln!("counting under callgrind (about 50 times slower than a bench) …");
    let output = match command.output() {
        Ok(o) => o,
        Err(e) => {
            eprintln!("error: valgrind: {e}");
            return ExitCode::FAILURE;
        }
    };
    let stdout = String::from_utf8_lossy(&output.stdout);
    if !output.status.success() {
        // The bench's own messages, without valgrind's (`==pid==` lines).
        let stderr = String::from_utf8_lossy(&output.stderr);
        let own: Vec<&str> = stderr.lines().filter(|l| !l.starts_with("==")).collect();
        eprintln!(
            "error: the bench under callgrind failed:\n{stdout}{}",
            own.join("\n")
        );
        return ExitCode::FAILURE;
    }
    let text = std::fs::read_to_string(&out);
    let _ = std::fs::remove_file(&out);
    let costs = match text
        .map_err(|e| e.to_string())
        .and_then(|t| inclusive_costs(&t))
    {
        Ok(c) => c,
        Err(e) => {
            eprintln!("error: {}: {e}", out.display());
            return ExitCode::FAILURE;
        }
    };
    // The bench's own first line says what ran (case, steps, parcels,
    // cells); its rate under callgrind means nothing.
    if let Some(head) = stdout.lines().find(|l| l.contains(" steps, ")) {
        let what = head
            .find(" cells, ")
            .map_or(head, |i| &head[..i + " cells".len()]);
        println!("{what}, counted by callgrind on 1 thread");
    }
    let parcels = parcels_of(&stdout).unwrap_or(0.0);
    match report(&costs, steps, parcels) {
        Some(table) => {
            print!("{table}");
            ExitCode::SUCCESS
        }
        None => {
            eprintln!("error: callgrind counted nothing in {TIMED_STEP}");
            ExitCode::FAILURE
        }
    }
}

/// The mean parcel count from the bench's first line (`…, N parcels, …`).
fn parcels_of(bench_output: &str) -> Option<f64> {
    let line = bench_output.lines().find(|l| l.contains(" parcels, "))?;
    let before = line.split(" parcels, ").next()?;
    before.rsplit(", ").next()?.trim().parse().ok()
}

/// The table of instructions per stage: per parcel-step and per step, for
/// `steps` timed steps of `parcels` parcels; `None` when nothing was
/// counted in the timed steps.
pub fn report(costs: &HashMap<String, u64>, steps: u64, parcels: f64) -> Option<String> {
    let whole = *costs.get(TIMED_STEP)?;
    if whole == 0 {
        return None;
    }
    let per_step = |count: u64| count as f64 / steps.max(1) as f64;
    let per_parcel_step = |count: u64| per_step(count) / parcels.max(1.0);
    let mut out = String::from("  instructions (callgrind)  per parcel-step  per step (10⁶)\n");
    let mut staged = 0;
    for (stage, stems) in STAGES {
        let count: u64 = costs
            .iter()
            .filter(|(name, _)| stems.iter().any(|stem| is_stage_function(name, stem)))
            .map(|(_, &c)| c)
            .sum();
        staged += count;
        out += &format!(
            "  {stage:<26} {:>14.0} {:>15.1}\n",
            per_parcel_step(count),
            per_step(count) / 1e6
        );
    }
    let rest = whole.saturating_sub(staged);
    out += &format!(
        "  {:<26} {:>14.0} {:>15.1}\n",
        "rest of the step",
        per_parcel_step(rest),
        per_step(rest) / 1e6
    );
    out += &format!(
        "  {:<26} {:>14.0} {:>15.1}\n",
        "whole step",
        per_parcel_step(whole),
        per_step(whole) / 1e6
    );
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A callgrind file by hand: `timed_step` costs 5 itself and calls
    /// the AVX2 drag and map (100 inclusive) and the fluid step (40) once
    /// each, the second time through compressed names; the drag and map's
    /// own 60 and its call to a closure (40) are its inclusive 100.
    const SAMPLE: &str = "\
version: 1
positions: line
events: Ir
fl=(1) bench.rs
fn=(1) xtask::bench::timed_step
10 2
cfl=(2) simulation.rs
cfn=(2) mppic_core::simulation::Simulation::drag_and_map_avx2
calls=1 700
11 100
+1 3
cfn=(3) mppic_fluid::solver::FluidSolver::step_packed
calls=1 50
12 40
fl=(2)
fn=(2)
700 60
cfn=(4) mppic_core::simulation::Simulation::drag_and_map_avx2::{{closure}}
calls=8 710
701 40
fn=(4)
710 40
fn=(3)
50 40
";

    #[test]
    fn inclusive_costs_add_the_calls_to_the_functions_own() {
        let costs = inclusive_costs(SAMPLE).unwrap();
        assert_eq!(costs[TIMED_STEP], 145);
        assert_eq!(
            costs["mppic_core::simulation::Simulation::drag_and_map_avx2"],
            100
        );
        assert_eq!(
            costs["mppic_core::simulation::Simulation::drag_and_map_avx2::{{closure}}"],
            40
        );
        assert_eq!(costs["mppic_fluid::solver::FluidSolver::step_packed"], 40);
    }

    #[test]
    fn the_report_counts_each_stage_once_per_parcel_step() {
        let costs = inclusive_costs(SAMPLE).unwrap();
        // One step of 5 parcels: 145 / 5 = 29 instructions a parcel-step,
        // the drag and map 100 / 5 = 20 (its closure not counted again),
        // the fluid 8, the rest (timed_step's own 5) 1.
        let table = report(&costs, 1, 5.0).unwrap();
        let row = |stage: &str| {
            let line = table
                .lines()
                .find(|l| l.trim_start().starts_with(stage))
                .unwrap();
            let fields: Vec<&str> = line.split_whitespace().collect();
            fields[fields.len() - 2].parse::<f64>().unwrap()
        };
        assert_eq!(row("drag + map to faces"), 20.0);
        assert_eq!(row("fluid solve"), 8.0);
        assert_eq!(row("stress"), 0.0);
        assert_eq!(row("rest of the step"), 1.0);
        assert_eq!(row("whole step"), 29.0);
        // Nothing counted: no table.
        assert!(report(&HashMap::new(), 1, 5.0).is_none());
    }

    #[test]
    fn stage_functions_are_the_stems_copies_only() {
        let stem = "mppic_core::simulation::Simulation::drag_and_map_";
        assert!(is_stage_function(
            "mppic_core::simulation::Simulation::drag_and_map_avx2",
            stem
        ));
        assert!(is_stage_function(
            "mppic_core::simulation::Simulation::drag_and_map_portable",
            stem
        ));
        assert!(!is_stage_function(
            "mppic_core::simulation::Simulation::drag_and_map_with",
            stem
        ));
        assert!(!is_stage_function(
            "mppic_core::simulation::Simulation::drag_and_map_avx2::{{closure}}",
            stem
        ));
        let fluid = "mppic_fluid::solver::FluidSolver::step_packed";
        assert!(is_stage_function(fluid, fluid));
        assert!(!is_stage_function(
            "mppic_fluid::solver::FluidSolver::step_with",
            fluid
        ));
    }

    #[test]
    fn the_parcel_count_comes_from_the_bench_line() {
        let line = "cases/x.ron (x after 1 untimed steps): 2 steps, 162057 parcels, 9000 cells, 1 threads, 0.50 steps/s";
        assert_eq!(parcels_of(line), Some(162057.0));
        assert_eq!(parcels_of("no such line"), None);
    }
}
