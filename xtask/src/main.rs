//! Project tasks.
//!
//! - `cargo xtask verify [--quick | --sweep] [--only A,B,C,D,bed]`: the paper's problems
//!   against their references (BENCHMARKS.md); exits non-zero on a failure.

mod bench;
mod debian;
mod instructions;
mod jobs;
mod metrics;
mod openfoam;
mod plots;
mod stress;
mod sweep;
mod verify;

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use mppic_core::CaseFile;
use verify::Size;

#[derive(Parser)]
#[command(name = "xtask")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run the paper's problems and check their tolerances.
    Verify {
        /// The reduced set (minutes on 2 cores; what CI runs).
        #[arg(long)]
        quick: bool,
        /// Only these problems (comma separated: A, B, C, D, bed).
        #[arg(long, value_delimiter = ',')]
        only: Vec<String>,
        /// Run A, B (case 1) and C at three resolutions each (grid and
        /// parcels together) and write error against run time, per problem,
        /// as CSV and PNG.
        #[arg(long, conflicts_with = "quick")]
        sweep: bool,
        /// Runs side by side (default: one per core), the cores shared among
        /// them, the last to start on all of them; 1 runs the problems one
        /// after the other on every core. Each run gives the same bits for
        /// any thread count, so the report is the same; only the run times
        /// differ. Not used by `--sweep`, whose run times are what it
        /// measures.
        #[arg(long)]
        jobs: Option<usize>,
    },
    /// Run the robustness suite of cases/stress/.
    Stress {
        /// Cap every case at 0.05 s of simulated time (what CI runs).
        #[arg(long)]
        quick: bool,
        /// Cases side by side (default: one per core), as for `verify`.
        #[arg(long)]
        jobs: Option<usize>,
    },
    /// Time the coupled step per stage on problems C and B (case 1), or on
    /// any case file with `--case`.
    Bench {
        /// Worker threads (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
        /// Time this case file instead of problems C and B.
        #[arg(long, conflicts_with = "vs_openfoam")]
        case: Option<PathBuf>,
        /// With `--case`: untimed steps first (to time a later phase).
        #[arg(long, default_value_t = 5, requires = "case")]
        warm: u64,
        /// With `--case`: start from this checkpoint, written by `mppic run`
        /// of the same case file (to time a late phase without running up to
        /// it each time); `--warm` steps are still run from there.
        #[arg(long, requires = "case")]
        from: Option<PathBuf>,
        /// With `--case`: timed steps (at least 1).
        #[arg(long, default_value_t = 50, requires = "case",
              value_parser = clap::value_parser!(u64).range(1..))]
        steps: u64,
        /// With `--case`: count the timed steps' instructions under
        /// callgrind (valgrind; installed from Debian if missing and run as
        /// root) on one thread instead of timing them, per stage and per
        /// parcel-step: a measure that does not move with the machine's
        /// load. About 50 times slower: use few steps (`--warm 0 --steps 2`).
        #[arg(long, requires = "case")]
        instructions: bool,
        /// Also run problem C in OpenFOAM's MPPICFoam (one core) for the same
        /// steps and print the ratio (installs the Debian package if missing
        /// and run as root).
        #[arg(long)]
        vs_openfoam: bool,
    },
    /// Run any case file and print its plane-averaged θp along an axis.
    Profile {
        /// The case file.
        case: std::path::PathBuf,
        /// End time (s).
        #[arg(long)]
        end: f64,
        /// Print every this many steps.
        #[arg(long, default_value_t = 25)]
        every: u64,
        /// Axis (0, 1, 2).
        #[arg(long, default_value_t = 2)]
        axis: usize,
    },
}

fn main() -> ExitCode {
    match Cli::parse().command {
        Command::Stress { quick, jobs } => {
            let cases = stress::cases();
            let runs: Vec<_> = cases
                .iter()
                .map(|p| {
                    let name = p.file_stem().map_or_else(
                        || p.display().to_string(),
                        |s| s.to_string_lossy().into_owned(),
                    );
                    jobs::Job::new(name, 1.0, move || stress::run(p, quick.then_some(0.05)))
                })
                .collect();
            let layout = jobs::Layout::new(jobs, runs.len());
            let mut panicked = Vec::new();
            let outcomes: Vec<_> = jobs::run_all("stress", runs, layout)
                .into_iter()
                .filter_map(|r| r.map_err(|p| panicked.push(p)).ok())
                .collect();
            let passed = stress::report(&outcomes);
            for p in &panicked {
                println!("{}: the run panicked: {}", p.name, p.message);
            }
            if passed && panicked.is_empty() {
                ExitCode::SUCCESS
            } else {
                ExitCode::FAILURE
            }
        }
        Command::Bench {
            case: Some(case),
            warm,
            from,
            steps,
            instructions: true,
            ..
        } => instructions::count(&case, from.as_deref(), warm, steps),
        Command::Bench {
            threads,
            case: Some(case),
            warm,
            from,
            steps,
            ..
        } => on_pool(threads, || bench_case(&case, from.as_deref(), warm, steps)),
        Command::Bench {
            threads,
            vs_openfoam,
            ..
        } => on_pool(threads, || bench_command(vs_openfoam)),
        Command::Profile {
            case,
            end,
            every,
            axis,
        } => {
            let (case, text) = mppic_core::CaseFile::read(&case).unwrap_or_else(|e| panic!("{e}"));
            let path = std::path::PathBuf::from("case");
            case.validate(&text, &path)
                .unwrap_or_else(|e| panic!("{e}"));
            let mut sim = mppic_core::Simulation::new(case).expect("sets up");
            while sim.time() < end - 0.5 * sim.dt() {
                let d = sim.step().expect("step");
                if sim.step_count().is_multiple_of(every) {
                    let g = sim.grid();
                    let p =
                        metrics::plane_average(sim.volume_fraction().as_slice(), g.cells(), axis);
                    let s: Vec<String> = p.iter().map(|v| format!("{v:.3}")).collect();
                    let st: Vec<String> = d
                        .stages
                        .named()
                        .iter()
                        .map(|(n, t)| format!("{n} {:.1}ms", t * 1e3))
                        .collect();
                    let v = &sim.parcels().velocity;
                    let rms = (v.iter().map(|u| u.length_squared()).sum::<f64>()
                        / v.len().max(1) as f64)
                        .sqrt();
                    let pp =
                        metrics::plane_average(sim.fluid().pressure.as_slice(), g.cells(), axis);
                    let f = d.particle_forces;
                    println!(
                        "t={:.4} max={:.4} rms_u={rms:.2e} F[fluid {:.3} stress {:.3} walls {:.3} weight {:.3}] p_first={:.1} p_last={:.1} [{}]  ({})",
                        d.time,
                        d.max_volume_fraction,
                        f.fluid[axis],
                        f.stress[axis],
                        f.walls[axis],
                        d.mass_inside * sim.case().gravity[axis],
                        pp[0],
                        pp[pp.len() - 1],
                        s.join(" "),
                        st.join(", ")
                    );
                }
            }
            ExitCode::SUCCESS
        }
        Command::Verify {
            sweep: true, only, ..
        } => {
            let want = |p: &str| only.is_empty() || only.iter().any(|o| o.eq_ignore_ascii_case(p));
            on_pool(None, || sweep::run(&want));
            ExitCode::SUCCESS
        }
        Command::Verify {
            quick, only, jobs, ..
        } => {
            let size = if quick { Size::Quick } else { Size::Full };
            let want = |p: &str| only.is_empty() || only.iter().any(|o| o.eq_ignore_ascii_case(p));
            // Costs: single-thread run times (s) at each size with the other
            // core busy (full: session 20's verify, A's from session 10, as
            // session 20 ran A on two threads; quick: session 10); they only
            // decide the starting order (the longest first).
            let cost = |full: f64, quick: f64| if size == Size::Full { full } else { quick };
            let mut runs: Vec<jobs::Job<'_, Part>> = Vec::new();
            if want("A") {
                runs.push(jobs::Job::new("A", cost(73.0, 13.0), move || {
                    Part::Rows(verify::problem_a(size))
                }));
            }
            if want("B") {
                let cases: &[(&str, f64, f64)] = match size {
                    Size::Quick | Size::Sweep(_) => &[("rayleigh-taylor-a0.47.ron", 0.4737, 8.0)],
                    Size::Full => &[
                        ("rayleigh-taylor-a0.47.ron", 0.4737, 69.0),
                        ("rayleigh-taylor-a0.29.ron", 0.2857, 87.0),
                        ("rayleigh-taylor-a0.17.ron", 0.1667, 107.0),
                        ("rayleigh-taylor-a0.5.ron", 0.5, 186.0),
                    ],
                };
                for &(file, atwood, seconds) in cases {
                    runs.push(jobs::Job::new(
                        format!("B (A = {atwood})"),
                        seconds,
                        move || Part::Rows(verify::problem_b(file, atwood, size)),
                    ));
                }
            }
            if want("C") {
                runs.push(jobs::Job::new("C", cost(245.0, 10.0), move || {
                    Part::Rows(verify::problem_c(size))
                }));
            }
            if want("D") {
                runs.push(jobs::Job::new("D", cost(95.0, 15.0), move || {
                    Part::Rows(verify::problem_d(size))
                }));
            }
            if want("bed") {
                // Its still and bubbling runs side by side, checked together.
                let [still, bubbling] = verify::BED_VELOCITIES;
                for (u, seconds) in [(still, cost(121.0, 15.0)), (bubbling, cost(217.0, 52.0))] {
                    runs.push(jobs::Job::new(format!("bed {u:.2}"), seconds, move || {
                        Part::Bed(Box::new(verify::run_bed(u, size)))
                    }));
                }
            }
            let layout = jobs::Layout::new(jobs, runs.len());
            let started = std::time::Instant::now();
            let mut rows: Vec<verify::Row> = Vec::new();
            let mut beds = Vec::new();
            for result in jobs::run_all("verify", runs, layout) {
                match result {
                    Ok(Part::Rows(r)) => rows.extend(r),
                    Ok(Part::Bed(run)) => beds.push(*run),
                    Err(p) => rows.push(verify::Row::panicked(&p)),
                }
            }
            // Both bed runs, in BED_VELOCITIES order (none if one panicked).
            if let Ok([still, bubbling]) = <[verify::BedRun; 2]>::try_from(beds) {
                rows.extend(verify::bed_rows(still, bubbling, size));
            }
            let passed = verify::report(&rows, size);
            println!(
                "wall time {:.0} s: {} run{} at a time on {} thread{} each{} (each row's run time is its own run's)",
                started.elapsed().as_secs_f64(),
                layout.workers,
                if layout.workers == 1 { "" } else { "s" },
                layout.threads,
                if layout.threads == 1 { "" } else { "s" },
                if layout.last_threads() > layout.threads {
                    format!(", the last to start on {}", layout.last_threads())
                } else {
                    String::new()
                }
            );
            if passed {
                ExitCode::SUCCESS
            } else {
                ExitCode::FAILURE
            }
        }
    }
}

/// `f` on a rayon pool of `threads` workers (default: one per core), run
/// from one of its own threads: each parallel loop of a step then starts on
/// a worker instead of waking the pool from outside (as `mppic run` does).
fn on_pool<T: Send>(threads: Option<usize>, f: impl FnOnce() -> T + Send) -> T {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads.unwrap_or(0))
        .build()
        .expect("thread pool")
        .install(f)
}

/// `cargo xtask bench --case FILE`: one case file, read and validated as
/// `mppic run` does, restored from the checkpoint `from` if given, and
/// timed per stage after `warm` steps.
fn bench_case(path: &Path, from: Option<&Path>, warm: u64, steps: u64) -> ExitCode {
    let (case, text) = match CaseFile::read(path).and_then(|(case, text)| {
        case.validate(&text, path)?;
        Ok((case, text))
    }) {
        Ok(read) => read,
        Err(e) => {
            eprintln!("{e}");
            return ExitCode::FAILURE;
        }
    };
    let start = from.map_or_else(String::new, |c| format!(" from {}", c.display()));
    let label = format!(
        "{} ({}{start} after {warm} untimed steps)",
        path.display(),
        case.name
    );
    let restore = |sim: &mut mppic_core::Simulation| match from {
        Some(checkpoint) => {
            mppic::checkpoint::restore(sim, &text, checkpoint).map_err(|e| e.to_string())
        }
        None => Ok(()),
    };
    match bench::run_case(&label, case, restore, warm, steps) {
        Ok(r) => {
            bench::print(&r);
            if let Some(peak) = bench::peak_memory() {
                println!("\npeak resident memory {:.1} MB", peak as f64 / 1e6);
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

/// `cargo xtask bench`, on the calling thread's pool.
fn bench_command(vs_openfoam: bool) -> ExitCode {
    let c = bench::run("problem C (162,057 parcels)", "gravity-settling.ron", 5, 50);
    bench::print(&c);
    if vs_openfoam && !bench::against_openfoam(&c) {
        return ExitCode::FAILURE;
    }
    let b = bench::run(
        "problem B case 1 (530,000 parcels)",
        "rayleigh-taylor-a0.47.ron",
        2,
        20,
    );
    bench::print(&b);
    if let Some(peak) = bench::peak_memory() {
        println!(
            "\npeak resident memory {:.1} MB ({:.0} B per problem-B parcel if all of it were theirs)",
            peak as f64 / 1e6,
            peak as f64 / b.parcels
        );
    }
    ExitCode::SUCCESS
}

/// What one verify job gives: a problem's rows, or one run of the fluidized
/// bed, whose two runs are checked together once both are done.
enum Part {
    /// A problem's rows.
    Rows(Vec<verify::Row>),
    /// One fluidized-bed run (boxed: it holds the simulation).
    Bed(Box<verify::BedRun>),
}
