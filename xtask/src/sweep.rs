//! `cargo xtask verify --sweep`: problems A, B (case 1) and C at three
//! resolutions each (grid and parcel count scaled together), so a user can
//! read off the resolution that buys the accuracy they need. Per problem it
//! writes `sweep-<P>.csv` and `sweep-<P>.png` (log10 error against log10 run
//! time) beside the verification pictures.

use std::fmt::Write as _;

use crate::plots;
use crate::verify::{self, out_dir, Row, Size, SWEEP_LEVELS};

/// One point of a sweep.
struct Point {
    level: usize,
    cells: [usize; 3],
    seconds: f64,
    /// The largest error of the problem's checks that have one.
    error: f64,
    pass: bool,
}

fn point(level: usize, cells: [usize; 3], rows: &[Row]) -> Point {
    Point {
        level,
        cells,
        seconds: rows.first().map_or(0.0, |r| r.seconds),
        error: rows.iter().filter_map(|r| r.error).fold(0.0, f64::max),
        pass: rows.iter().all(|r| r.pass),
    }
}

/// What each problem's error means (for the CSV header and the plot).
fn error_name(problem: &str) -> &'static str {
    match problem {
        "A" => "largest relative L1 error, t = 1-4 s",
        "B" => "distance of fitted alpha from 0.05-0.07",
        _ => "largest interface miss at 0.10/0.15 s (m)",
    }
}

/// Run the sweep for the problems `want` accepts.
pub fn run(want: &dyn Fn(&str) -> bool) {
    let problems: [(&str, &str); 3] = [
        ("A", "sedimentation-1d.ron"),
        ("B", "rayleigh-taylor-a0.47.ron"),
        ("C", "gravity-settling.ron"),
    ];
    let mut summary = String::new();
    for (name, file) in problems {
        if !want(name) {
            continue;
        }
        let paper = verify::load(file).domain.cells;
        let points: Vec<Point> = (0..SWEEP_LEVELS)
            .map(|level| {
                let size = Size::Sweep(level);
                let (cells, rows) = match name {
                    "A" => (
                        verify::problem_a_sweep_cells(paper, level),
                        verify::problem_a(size),
                    ),
                    "B" => (
                        verify::sweep_cells(paper, level),
                        verify::problem_b(file, 0.4737, size),
                    ),
                    _ => (verify::sweep_cells(paper, level), verify::problem_c(size)),
                };
                verify::report(&rows, size);
                let p = point(level, cells, &rows);
                println!(
                    "{name} sweep {level}: {:?} cells, {:.1} s, error {:.3e}, checks {}",
                    p.cells,
                    p.seconds,
                    p.error,
                    if p.pass { "pass" } else { "FAIL" }
                );
                p
            })
            .collect();
        let mut csv = format!(
            "problem,level,cells_x,cells_y,cells_z,run_seconds,error,all_checks_pass\n# error: {}\n",
            error_name(name)
        );
        for p in &points {
            let _ = writeln!(
                csv,
                "{name},{},{},{},{},{:.3},{:.6e},{}",
                p.level, p.cells[0], p.cells[1], p.cells[2], p.seconds, p.error, p.pass
            );
        }
        let dir = out_dir();
        let path = dir.join(format!("sweep-{name}.csv"));
        match std::fs::create_dir_all(&dir).and_then(|_| std::fs::write(&path, &csv)) {
            Ok(()) => println!("table: {}", path.display()),
            Err(e) => eprintln!("warning: could not write {}: {e}", path.display()),
        }
        // Log–log on linear axes: an error of 0 (B inside its band) sits at 1e−6.
        let log = |v: f64| v.max(1e-6).log10();
        let xy: Vec<(f64, f64)> = points
            .iter()
            .map(|p| (log(p.seconds), log(p.error)))
            .collect();
        let (x0, x1) = bounds(xy.iter().map(|p| p.0));
        let (y0, y1) = bounds(xy.iter().map(|p| p.1));
        plots::lines(
            &dir.join(format!("sweep-{name}.png")),
            &format!("Problem {name}: error against run time over {SWEEP_LEVELS} resolutions"),
            "log10 run time (s)",
            &format!("log10 {}", error_name(name)),
            (x0, x1),
            (y0, y1),
            &[
                plots::Curve {
                    label: "mppic".into(),
                    points: xy.clone(),
                    line: true,
                    colour: 0,
                },
                // Each resolution's run as a marker, so the three points
                // read apart from the lines between them.
                plots::Curve {
                    label: format!("one run each: {}", resolutions(&points)),
                    points: xy,
                    line: false,
                    colour: 0,
                },
            ],
        );
        summary.push_str(&csv);
    }
    println!("\n{summary}");
}

/// The runs' cell counts, coarsest first ("26 × 5 × 5, 38 × 5 × 5, …").
fn resolutions(points: &[Point]) -> String {
    let cells: Vec<String> = points
        .iter()
        .map(|p| format!("{} × {} × {}", p.cells[0], p.cells[1], p.cells[2]))
        .collect();
    cells.join(", ")
}

/// A padded range around `values`.
fn bounds(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
        (a.min(v), b.max(v))
    });
    let pad = ((hi - lo) * 0.1).max(0.1);
    (lo - pad, hi + pad)
}
