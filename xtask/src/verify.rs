//! `cargo xtask verify`: the paper's problems (BENCHMARKS.md) run from the
//! shipped case files, each metric computed as BENCHMARKS.md defines it.

use std::path::PathBuf;
use std::time::Instant;

use mppic_core::{CaseFile, Simulation};
use mppic_grid::BoundaryKind;

use crate::{metrics, plots};

/// One line of the report.
#[derive(Debug, Clone)]
pub struct Row {
    /// Problem label.
    pub problem: String,
    /// What is checked.
    pub check: String,
    /// The measured value, formatted.
    pub measured: String,
    /// The tolerance, formatted.
    pub tolerance: String,
    /// Run time of the problem (s).
    pub seconds: f64,
    /// Whether it passed.
    pub pass: bool,
    /// The check's error against its reference, where it has one (what
    /// `--sweep` plots against run time).
    pub error: Option<f64>,
}

/// How big a run: the paper's size, the reduced quick set, or one level of
/// the resolution sweep.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Size {
    /// The paper's size.
    Full,
    /// Reduced grids, parcels and times (CI).
    Quick,
    /// Level 0 (coarsest) to [`SWEEP_LEVELS`] − 1 (the paper's grid) of
    /// `--sweep`: grid and parcel count scaled together.
    Sweep(usize),
}

/// Levels of `--sweep`.
pub const SWEEP_LEVELS: usize = 3;

impl Size {
    /// The suffix of labels and picture names.
    fn suffix(self) -> String {
        match self {
            Size::Full => String::new(),
            Size::Quick => " (quick)".into(),
            Size::Sweep(l) => format!(" (sweep {l})"),
        }
    }

    /// The suffix of picture file names.
    fn file_suffix(self) -> String {
        match self {
            Size::Full => String::new(),
            Size::Quick => "-quick".into(),
            Size::Sweep(l) => format!("-sweep{l}"),
        }
    }
}

/// `cells` scaled to sweep level `level` (of [`SWEEP_LEVELS`]), each axis by
/// the same factor: 0.5, 0.75, 1 of the paper's count (at least 2).
pub fn sweep_cells(cells: [usize; 3], level: usize) -> [usize; 3] {
    let factor = 0.5 + 0.5 * level as f64 / (SWEEP_LEVELS - 1) as f64;
    cells.map(|n| ((n as f64 * factor).round() as usize).max(2))
}

/// Problem A's cells at sweep level `level`: refined along x only (it must
/// stay one-dimensional), with an even count so that the mixture's lower
/// edge at x = 0.5 m lies on a cell face (the lattice placement needs it).
pub fn problem_a_sweep_cells(paper: [usize; 3], level: usize) -> [usize; 3] {
    let nx = sweep_cells(paper, level)[0];
    [nx + nx % 2, paper[1], paper[2]]
}

/// `parcels` scaled like the cell count from `from` to `to`.
fn scaled_parcels(parcels: usize, from: [usize; 3], to: [usize; 3]) -> usize {
    let count = |c: [usize; 3]| (c[0] * c[1] * c[2]) as f64;
    (parcels as f64 * count(to) / count(from)).round() as usize
}

/// Where the pictures go: `$MPPIC_VERIFY_OUT`, else `target/verify`.
pub fn out_dir() -> PathBuf {
    std::env::var_os("MPPIC_VERIFY_OUT")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../target/verify"))
}

/// The path of the shipped case file `name` (in `cases/`).
pub fn shipped(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../cases")
        .join(name)
}

/// Read a shipped case.
pub fn load(name: &str) -> CaseFile {
    let path = shipped(name);
    let (case, text) = CaseFile::read(&path).unwrap_or_else(|e| panic!("{e}"));
    case.validate(&text, &path)
        .unwrap_or_else(|e| panic!("{e}"));
    case
}

fn row(
    problem: &str,
    check: &str,
    measured: String,
    tolerance: &str,
    seconds: f64,
    pass: bool,
) -> Row {
    Row {
        problem: problem.into(),
        check: check.into(),
        measured,
        tolerance: tolerance.into(),
        seconds,
        pass,
        error: None,
    }
}

impl Row {
    /// The one row of a problem whose run panicked: a failure, with the
    /// panic's message.
    pub fn panicked(p: &crate::jobs::Panicked) -> Self {
        row(
            &p.name,
            "the run finishes",
            format!("panicked: {}", p.message),
            "finishes",
            0.0,
            false,
        )
    }

    /// This row with its error against the reference.
    fn with_error(mut self, error: f64) -> Self {
        self.error = Some(error);
        self
    }
}

/// Step `sim` to `end`, calling `observe` after every step; stops on the
/// first error and reports it.
fn run_to(sim: &mut Simulation, end: f64, mut observe: impl FnMut(&Simulation)) -> Outcome {
    let steps = ((end - sim.time()) / sim.dt()).round() as u64;
    let mut outcome = Outcome::default();
    for _ in 0..steps {
        if !outcome.step(sim) {
            break;
        }
        observe(sim);
    }
    outcome
}

/// How a verify run went: stopped or not, and how many of its steps' fluid
/// solves stopped at the outer-iteration cap.
#[derive(Debug)]
struct Outcome {
    result: Result<(), String>,
    steps: usize,
    capped: usize,
}

impl Default for Outcome {
    fn default() -> Self {
        Self {
            result: Ok(()),
            steps: 0,
            capped: 0,
        }
    }
}

impl Outcome {
    /// One step of `sim`, counted; false once it has failed.
    fn step(&mut self, sim: &mut Simulation) -> bool {
        match sim.step() {
            Ok(d) => {
                self.steps += 1;
                self.capped += usize::from(!d.converged);
                true
            }
            Err(e) => {
                self.result = Err(e.to_string());
                false
            }
        }
    }
}

fn near(t: f64, mark: f64, dt: f64) -> bool {
    (t - mark).abs() < 0.5 * dt
}

fn profile(sim: &Simulation, axis: usize) -> (Vec<f64>, Vec<f64>) {
    let g = sim.grid();
    let p = metrics::plane_average(sim.volume_fraction().as_slice(), g.cells(), axis);
    let z = metrics::centres(g.cells()[axis], g.spacing()[axis], g.origin()[axis]);
    (p, z)
}

fn finite_and_mass(
    label: &str,
    sim: &Simulation,
    outcome: &Outcome,
    seconds: f64,
    rows: &mut Vec<Row>,
) {
    let d = sim.last_diagnostics();
    let scale = d.mass_inside.max(d.mass_in).max(1e-300);
    let ok = outcome.result.is_ok() && (d.mass_imbalance.abs() <= 1e-12 * scale);
    let measured = match &outcome.result {
        Ok(()) => format!(
            "finite; mass imbalance {:.1e} of {:.3e} kg",
            d.mass_imbalance, d.mass_inside
        ),
        Err(e) => format!("stopped: {e}"),
    };
    rows.push(row(
        label,
        "finite fields, exact parcel mass",
        measured,
        "no NaN/Inf; |imbalance| ≤ 1e-12 × mass",
        seconds,
        ok,
    ));
    rows.push(row(
        label,
        "fluid steps stopped at the outer-iteration cap",
        format!("{} of {}", outcome.capped, outcome.steps),
        "reported",
        seconds,
        true,
    ));
}

/// Problem A: one-dimensional layered sedimentation.
pub fn problem_a(size: Size) -> Vec<Row> {
    let mut case = load("sedimentation-1d.ron");
    let times: Vec<f64> = match size {
        Size::Full => vec![1.0, 2.0, 3.0, 4.0],
        Size::Quick => {
            case.initial[0].parcels = 13_000;
            if let mppic_particles::placement::PlacementPattern::LatticeOf { per_cell } =
                &mut case.initial[0].placement
            {
                // A quarter of the sheets: 21 × 625 = 13,125 parcels.
                *per_cell = [21, 1, 1];
            }
            vec![1.0, 2.0]
        }
        Size::Sweep(level) => {
            // Sheets per cell kept: parcels follow the x cell count.
            let cells = problem_a_sweep_cells(case.domain.cells, level);
            case.domain.cells = cells;
            case.initial[0].parcels =
                scaled_parcels(case.initial[0].parcels, [50, 1, 1], [cells[0], 1, 1]);
            vec![1.0, 2.0, 3.0, 4.0]
        }
    };
    let label = &format!("A{}", size.suffix());
    let end = *times.last().unwrap();
    let started = Instant::now();
    let mut sim = Simulation::new(case).expect("problem A sets up");
    let reference = metrics::DriftFlux::problem_a();
    let mut errors = Vec::new();
    let mut shocks = Vec::new();
    let mut pictures: Vec<(f64, Vec<(f64, f64)>)> = Vec::new();
    let mut spread = 0.0f64;
    let outcome = run_to(&mut sim, end, |sim| {
        let g = sim.grid();
        let [nx, ny, nz] = g.cells();
        let theta = sim.volume_fraction().as_slice();
        for i in 0..nx {
            let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
            for k in 0..nz {
                for j in 0..ny {
                    let v = theta[i + nx * (j + ny * k)];
                    lo = lo.min(v);
                    hi = hi.max(v);
                }
            }
            spread = spread.max(hi - lo);
        }
        if let Some(&t) = times.iter().find(|&&t| near(sim.time(), t, sim.dt())) {
            let (p, x) = profile(sim, 0);
            let f = metrics::piecewise_linear(&p, &x);
            errors.push((
                t,
                metrics::relative_l1(&f, |x| reference.theta(x, t), 0.0, 1.0, 20_000),
            ));
            shocks.push((
                t,
                metrics::crossing_from_above(&p, &x, 0.1),
                reference.shock(t),
            ));
            pictures.push((t, x.iter().copied().zip(p.iter().copied()).collect()));
        }
    });
    let seconds = started.elapsed().as_secs_f64();
    let mut curves = Vec::new();
    for (i, (t, points)) in pictures.iter().enumerate() {
        curves.push(plots::Curve {
            label: format!("mppic, t = {t} s"),
            points: points.clone(),
            line: false,
            colour: i,
        });
        let exact = (0..=1000)
            .map(|j| j as f64 / 1000.0)
            .map(|x| (x, reference.theta(x, *t)))
            .collect();
        curves.push(plots::Curve {
            label: format!("drift flux, t = {t} s"),
            points: exact,
            line: true,
            colour: i,
        });
    }
    plots::lines(
        &out_dir().join(format!("A{}-profiles.png", size.file_suffix())),
        "Problem A: y–z averaged θp(x) against the analytic drift-flux solution (Fig. 2)",
        "x (m, up)",
        "θp",
        (0.0, 1.0),
        (0.0, 0.3),
        &curves,
    );
    let mut rows = Vec::new();
    for (t, e) in &errors {
        rows.push(
            row(
                label,
                &format!("relative L1 error at t = {t} s"),
                format!("{e:.4}"),
                "≤ 0.08",
                seconds,
                *e <= 0.08,
            )
            .with_error(*e),
        );
    }
    for (t, got, want) in &shocks {
        let (measured, pass) = match got {
            Some(x) => (
                format!("{x:.4} m (ref {want:.4})"),
                (x - want).abs() <= 0.03,
            ),
            None => ("no crossing of 0.1".to_string(), false),
        };
        rows.push(row(
            label,
            &format!("top shock at t = {t} s"),
            measured,
            "within 0.03 m",
            seconds,
            pass,
        ));
    }
    if errors.len() < times.len() {
        rows.push(row(
            label,
            "reached every comparison time",
            format!("{} of {}", errors.len(), times.len()),
            "all",
            seconds,
            false,
        ));
    }
    rows.push(row(
        label,
        &format!("one-dimensional to {end} s"),
        format!("max y–z spread {spread:.2e}"),
        "≤ 0.01",
        seconds,
        spread <= 0.01,
    ));
    finite_and_mass(label, &sim, &outcome, seconds, &mut rows);
    rows
}

/// Problem B: Rayleigh–Taylor mixing, one Atwood number.
pub fn problem_b(file: &str, atwood: f64, size: Size) -> Vec<Row> {
    let mut case = load(file);
    let label = match size {
        Size::Full => format!("B A={atwood:.4}"),
        Size::Quick => {
            case.domain.cells = [20, 20, 40];
            case.initial[0].parcels = 66_250;
            format!("B A={atwood:.4} (quick)")
        }
        Size::Sweep(level) => {
            let cells = sweep_cells(case.domain.cells, level);
            case.initial[0].parcels =
                scaled_parcels(case.initial[0].parcels, case.domain.cells, cells);
            case.domain.cells = cells;
            format!("B A={atwood:.4}{}", size.suffix())
        }
    };
    let g = -case.gravity[2];
    let end = case.time.end;
    let started = Instant::now();
    let mut sim = Simulation::new(case).expect("problem B sets up");
    let cell = sim.grid().spacing()[2];
    let half_height = 0.5 * sim.grid().extent()[2];
    let (mut times, mut widths) = (Vec::new(), Vec::new());
    let (mut connected_times, mut connected) = (Vec::new(), Vec::new());
    let mut stop = false;
    let dt = sim.dt();
    let steps = ((end - sim.time()) / dt).round() as u64;
    let mut outcome = Outcome::default();
    for _ in 0..steps {
        if stop || !outcome.step(&mut sim) {
            break;
        }
        let (p, z) = profile(&sim, 2);
        if std::env::var_os("XTASK_TRACE").is_some() && sim.step_count().is_multiple_of(10) {
            let c: Vec<String> = p.iter().map(|v| format!("{:.2}", v / 0.2)).collect();
            eprintln!(
                "t={:.3} h={:?} c={}",
                sim.time(),
                metrics::mixing_half_width(&p, &z, 0.2),
                c.join(" ")
            );
        }
        let connected_h = metrics::connected_half_width(&p, &z, 0.2);
        if let Some(h) = connected_h {
            connected_times.push(sim.time());
            connected.push(h);
        }
        let h = metrics::mixing_half_width(&p, &z, 0.2);
        if let Some(h) = h {
            times.push(sim.time());
            widths.push(h);
        }
        // Past the top of both fit windows the layer feels the walls: stop
        // there. (Until session 25 the runs went on to 75 % of the half
        // height: 11–14 % more steps, the costliest, and at the paper's size
        // every fit took the same samples with either stop, no half width
        // coming back into its window once out of it.)
        stop = metrics::past_fit_windows([connected_h, h], half_height);
    }
    let seconds = started.elapsed().as_secs_f64();
    let t_end = times.last().copied().unwrap_or(end);
    let reference = |alpha: f64| {
        (0..=100)
            .map(|i| t_end * i as f64 / 100.0)
            .map(|t| (t, alpha * atwood * g * t * t))
            .collect()
    };
    plots::lines(
        &out_dir().join(format!("B-{atwood:.4}{}-width.png", size.file_suffix())),
        &format!("Problem B, A = {atwood:.4}: mixing half width against α A g t² (Fig. 5)"),
        "t (s)",
        "h (m)",
        (0.0, t_end),
        (0.0, half_height),
        &[
            plots::Curve {
                label: "mppic".into(),
                points: times.iter().copied().zip(widths.iter().copied()).collect(),
                line: true,
                colour: 0,
            },
            plots::Curve {
                label: "mppic, zone connected to the interface".into(),
                points: connected_times
                    .iter()
                    .copied()
                    .zip(connected.iter().copied())
                    .collect(),
                line: true,
                colour: 3,
            },
            plots::Curve {
                label: "α = 0.05".into(),
                points: reference(0.05),
                line: true,
                colour: 1,
            },
            plots::Curve {
                label: "α = 0.07".into(),
                points: reference(0.07),
                line: true,
                colour: 2,
            },
        ],
    );
    let mut rows = Vec::new();
    match metrics::fit_alpha(&times, &widths, atwood, g, cell, half_height) {
        Some((alpha, r2, n)) => {
            // Error: the distance from the measured band 0.05–0.07.
            let error = (0.05 - alpha).max(alpha - 0.07).max(0.0);
            rows.push(
                row(
                    &label,
                    "fitted α",
                    format!("{alpha:.4} ({n} samples)"),
                    "0.03 ≤ α ≤ 0.10",
                    seconds,
                    (0.03..=0.10).contains(&alpha),
                )
                .with_error(error),
            );
            rows.push(row(
                &label,
                "√h straight over the window",
                format!("R² = {r2:.4}"),
                "R² ≥ 0.95",
                seconds,
                r2 >= 0.95,
            ));
        }
        None => {
            let hmax = widths.iter().cloned().fold(0.0, f64::max);
            rows.push(row(
                &label,
                "fitted α",
                format!("no fit window (h max {hmax:.4} m)"),
                "0.03 ≤ α ≤ 0.10",
                seconds,
                false,
            ));
        }
    }
    // Reported, not checked: the same fit over the zone connected to the
    // interface, which a thinned layer under the lid does not extend.
    rows.push(row(
        &label,
        "α of the zone connected to the interface",
        match metrics::fit_alpha(&connected_times, &connected, atwood, g, cell, half_height) {
            Some((alpha, r2, n)) => format!("{alpha:.4} (R² {r2:.3}, {n} samples)"),
            None => "no fit window".into(),
        },
        "reported",
        seconds,
        true,
    ));
    finite_and_mass(&label, &sim, &outcome, seconds, &mut rows);
    rows
}

/// Problem C: gravity-dominated sedimentation to close pack.
pub fn problem_c(size: Size) -> Vec<Row> {
    let mut case = load("gravity-settling.ron");
    match size {
        Size::Full => {}
        Size::Quick => {
            case.initial[0].parcels = 40_000;
            case.time.end = 0.6;
        }
        Size::Sweep(level) => {
            let cells = sweep_cells(case.domain.cells, level);
            case.initial[0].parcels =
                scaled_parcels(case.initial[0].parcels, case.domain.cells, cells);
            case.domain.cells = cells;
            case.time.end = 0.3;
        }
    }
    let label = &format!("C{}", size.suffix());
    let end = case.time.end;
    let started = Instant::now();
    let mut sim = Simulation::new(case).expect("problem C sets up");
    let (mut i010, mut i015, mut top030, mut top_end) = (None, None, None, None);
    let (mut max_cell, mut max_plane) = (0.0f64, 0.0f64);
    let marks = [0.0, 0.05, 0.1, 0.15, 0.2, 0.3, end];
    let mut pictures: Vec<(f64, Vec<(f64, f64)>)> = Vec::new();
    {
        let (p, z) = profile(&sim, 2);
        pictures.push((0.0, z.iter().copied().zip(p.iter().copied()).collect()));
    }
    let outcome = run_to(&mut sim, end, |sim| {
        let t = sim.time();
        let (p, z) = profile(sim, 2);
        if near(t, 0.1, sim.dt()) {
            i010 = metrics::crossing_from_above(&p, &z, 0.15);
        }
        if near(t, 0.15, sim.dt()) {
            i015 = metrics::crossing_from_above(&p, &z, 0.15);
        }
        if near(t, 0.3, sim.dt()) {
            top030 = metrics::crossing_from_above(&p, &z, 0.3);
        }
        if t > 0.3 + 0.5 * sim.dt() {
            max_cell = max_cell.max(sim.volume_fraction().max());
            max_plane = max_plane.max(p.iter().cloned().fold(0.0, f64::max));
        }
        top_end = metrics::crossing_from_above(&p, &z, 0.3);
        if marks.iter().skip(1).any(|&m| near(t, m, sim.dt())) {
            pictures.push((t, z.iter().copied().zip(p.iter().copied()).collect()));
        }
    });
    let seconds = started.elapsed().as_secs_f64();
    let curves: Vec<plots::Curve> = pictures
        .iter()
        .enumerate()
        .map(|(i, (t, pts))| plots::Curve {
            label: format!("t = {t} s"),
            points: pts.iter().map(|&(z, p)| (p, z)).collect(),
            line: true,
            colour: i,
        })
        .collect();
    plots::lines(
        &out_dir().join(format!("C{}-profiles.png", size.file_suffix())),
        "Problem C: plane-averaged θp(z) while settling to close pack (Fig. 6)",
        "θp",
        "z (m)",
        (0.0, 0.7),
        (0.0, 0.3),
        &curves,
    );
    let g = sim.grid();
    let (nx, ny, nz) = (g.cells()[0], g.cells()[1], g.cells()[2]);
    let dz = g.spacing()[2];
    let below: Vec<f64> = (0..nz)
        .filter(|k| (*k as f64 + 0.5) * dz < 0.14)
        .flat_map(|k| (0..nx * ny).map(move |c| c + k * nx * ny))
        .map(|c| sim.volume_fraction()[c])
        .collect();
    let mean_below = below.iter().sum::<f64>() / below.len().max(1) as f64;
    let mut rows = Vec::new();
    let opt = |v: Option<f64>| {
        v.map(|v| format!("{v:.4} m"))
            .unwrap_or_else(|| "none".into())
    };
    let within = |v: Option<f64>, r: f64, tol: f64| v.is_some_and(|v| (v - r).abs() <= tol);
    let miss = |v: Option<f64>, r: f64| v.map_or(f64::INFINITY, |v| (v - r).abs());
    for (t, got, reference, free_fall) in [(0.10, i010, 0.2576, 0.251), (0.15, i015, 0.2131, 0.190)]
    {
        rows.push(
            row(
                label,
                &format!("interface at {t:.2} s (ref {reference}; free fall {free_fall:.3})"),
                opt(got),
                &format!("within 0.01 m of {reference}"),
                seconds,
                within(got, reference, 0.01),
            )
            .with_error(miss(got, reference)),
        );
    }
    rows.push(row(
        label,
        "bed top at 0.3 s",
        opt(top030),
        "0.15 ± 0.01 m",
        seconds,
        within(top030, 0.15, 0.01),
    ));
    rows.push(row(
        label,
        &format!("bed top at {end} s"),
        opt(top_end),
        "0.15 ± 0.01 m",
        seconds,
        within(top_end, 0.15, 0.01),
    ));
    let moved = match (top030, top_end) {
        (Some(a), Some(b)) => Some((a - b).abs()),
        _ => None,
    };
    rows.push(row(
        label,
        &format!("bed top moves, 0.3 s to {end} s"),
        moved.map(|m| format!("{m:.4} m")).unwrap_or("n/a".into()),
        "≤ 0.005 m",
        seconds,
        moved.is_some_and(|m| m <= 0.005),
    ));
    rows.push(row(
        label,
        "largest cell θp after 0.3 s",
        format!("{max_cell:.4}"),
        "≤ 0.66",
        seconds,
        max_cell <= 0.66,
    ));
    rows.push(row(
        label,
        "largest plane-averaged θp after 0.3 s",
        format!("{max_plane:.4}"),
        "≤ 0.63",
        seconds,
        max_plane <= 0.63,
    ));
    rows.push(row(
        label,
        &format!("mean θp below 0.14 m at {end} s"),
        format!("{mean_below:.4}"),
        "reported",
        seconds,
        true,
    ));
    finite_and_mass(label, &sim, &outcome, seconds, &mut rows);
    rows
}

/// Problem D: a particle jet onto a plate.
pub fn problem_d(size: Size) -> Vec<Row> {
    let mut case = load("particle-jet.ron");
    if size == Size::Quick {
        case.time.end = 0.1;
    }
    let label = &format!("D{}", size.suffix());
    let end = case.time.end;
    let close_pack = 0.5;
    let started = Instant::now();
    let mut sim = Simulation::new(case).expect("problem D sets up");
    // Bottom-layer cells whose centres lie within 1.5 cm of the jet axis.
    let g = sim.grid().clone();
    let [nx, ny, _] = g.cells();
    let h = g.spacing();
    let under: Vec<usize> = (0..ny)
        .flat_map(|j| (0..nx).map(move |i| (i, j)))
        .filter(|&(i, j)| {
            let (x, y) = (
                (i as f64 + 0.5) * h[0] - 0.135,
                (j as f64 + 0.5) * h[1] - 0.135,
            );
            (x * x + y * y).sqrt() <= 0.015
        })
        .map(|(i, j)| i + nx * j)
        .collect();
    let tube_speed = |sim: &Simulation| {
        let layout = sim.boundary();
        let (na, _, faces) = layout.side_faces(mppic_grid::Side::ZMax);
        let v = sim.fluid().velocity.z.as_slice();
        let top = g.cells()[2] * na * g.cells()[1];
        let (mut sum, mut area) = (0.0, 0.0);
        for (n, f) in faces.iter().enumerate() {
            if matches!(layout.kind_of(*f), BoundaryKind::PressureInlet { .. }) {
                sum += -v[top + n] * f.open_fraction;
                area += f.open_fraction;
            }
        }
        if area > 0.0 {
            sum / area
        } else {
            0.0
        }
    };
    // The under-jet series: its maximum must reach 0.9 θcp and stay below
    // 1.05 θcp (BENCHMARKS.md), so one maximum serves both checks.
    let mut peak = 0.0f64;
    let mut series = Vec::new();
    let mut speed = 0.0;
    let outcome = run_to(&mut sim, end, |sim| {
        let theta = sim.volume_fraction().as_slice();
        let mean = under.iter().map(|&c| theta[c]).sum::<f64>() / under.len() as f64;
        peak = peak.max(mean);
        series.push((sim.time(), mean));
        speed = tube_speed(sim);
        if std::env::var_os("XTASK_TRACE").is_some() && sim.step_count() % 100 == 0 {
            let d = sim.last_diagnostics();
            let g = sim.grid();
            let [nx, ny, nz] = g.cells();
            let col: Vec<String> = (0..nz)
                .map(|k| format!("{:.2}", sim.volume_fraction()[11 + nx * (11 + ny * k)]))
                .collect();
            let w = sim.fluid().velocity.z.as_slice();
            let wc: Vec<String> = (0..=nz)
                .map(|k| format!("{:.1}", w[11 + nx * (11 + ny * k)]))
                .collect();
            eprintln!("   axis θp(z) [{}]  w(z) [{}]", col.join(" "), wc.join(" "));
            eprintln!("D t={:.4} tube={speed:.3} m/s under={mean:.4} parcels={} maxθ={:.3} umax={:.2} p_iter={} outer={} conv={}", sim.time(), d.parcels, d.max_volume_fraction, d.max_fluid_velocity, d.pressure_iterations, d.outer_iterations, d.converged);
        }
    });
    let seconds = started.elapsed().as_secs_f64();
    plots::lines(
        &out_dir().join(format!("D{}-under-jet.png", size.file_suffix())),
        "Problem D: θp at the wall under the jet (Fig. 9)",
        "t (s)",
        "θp, bottom cells within 1.5 cm of the axis",
        (0.0, end),
        (0.0, 0.6),
        &[
            plots::Curve {
                label: "mppic".into(),
                points: series.clone(),
                line: true,
                colour: 0,
            },
            plots::Curve {
                label: "0.9 θcp".into(),
                points: vec![(0.0, 0.45), (end, 0.45)],
                line: true,
                colour: 1,
            },
            plots::Curve {
                label: "1.05 θcp".into(),
                points: vec![(0.0, 0.525), (end, 0.525)],
                line: true,
                colour: 2,
            },
        ],
    );
    let mut rows = Vec::new();
    rows.push(row(
        label,
        "under-jet θp reaches",
        format!("{peak:.4}"),
        "≥ 0.45 (0.9 θcp)",
        seconds,
        peak >= 0.9 * close_pack,
    ));
    rows.push(row(
        label,
        "under-jet θp never exceeds",
        format!("{peak:.4}"),
        "≤ 0.525 (1.05 θcp)",
        seconds,
        peak <= 1.05 * close_pack,
    ));
    rows.push(row(
        label,
        // At the end, or where the run stopped.
        &format!("parcels in the box at {:.4} s", sim.time().min(end)),
        format!("{} (paper: 70,797 at 0.8 s)", sim.parcels().len()),
        "reported",
        seconds,
        true,
    ));
    rows.push(row(
        label,
        "gas speed in the tube",
        format!("{speed:.2} m/s (paper: about 25)"),
        "reported",
        seconds,
        true,
    ));
    finite_and_mass(label, &sim, &outcome, seconds, &mut rows);
    rows
}

/// Print the table; true when everything passed.
pub fn report(rows: &[Row], size: Size) -> bool {
    println!();
    if size == Size::Quick {
        println!("Quick set: reduced parcels/grids/times (see each label); every check is held to the full-size tolerance of BENCHMARKS.md.");
    }
    // Columns at least as wide as their longest entry, so no row runs over.
    let widest = |min: usize, f: fn(&Row) -> &str| {
        rows.iter()
            .map(|r| f(r).chars().count())
            .fold(min, usize::max)
    };
    let w = [
        widest(14, |r| &r.problem),
        widest(52, |r| &r.check),
        widest(36, |r| &r.measured),
        widest(40, |r| &r.tolerance),
        9,
    ];
    println!(
        "{:<w0$} {:<w1$} {:<w2$} {:<w3$} {:>w4$}  result",
        "problem",
        "check",
        "measured",
        "tolerance",
        "run (s)",
        w0 = w[0],
        w1 = w[1],
        w2 = w[2],
        w3 = w[3],
        w4 = w[4]
    );
    for r in rows {
        println!(
            "{:<w0$} {:<w1$} {:<w2$} {:<w3$} {:>w4$.1}  {}",
            r.problem,
            r.check,
            r.measured,
            r.tolerance,
            r.seconds,
            if r.pass { "PASS" } else { "FAIL" },
            w0 = w[0],
            w1 = w[1],
            w2 = w[2],
            w3 = w[3],
            w4 = w[4]
        );
    }
    let failed = rows.iter().filter(|r| !r.pass).count();
    println!("\n{} passed, {} failed", rows.len() - failed, failed);
    failed == 0
}

/// One fluidized-bed run's time series and averages (issue 9).
pub struct BedRun {
    /// (t, Δp − ρf g z_plane) (s, Pa): the pressure drop that carries the bed.
    pressure_drop: Vec<(f64, f64)>,
    /// Time-averaged pressure drop over the window (Pa).
    mean_drop: f64,
    /// Time-averaged drag-law drop of the bed as it lies (Pa): the fixed-bed
    /// drop of each cell layer below the plane at its plane-averaged θp.
    mean_drag_law_drop: f64,
    /// Time-averaged rms parcel speed over the window (m/s).
    mean_rms_speed: f64,
    /// Time-averaged bed height, twice the mass-weighted mean parcel height (m).
    mean_height: f64,
    /// Largest cell θp after 0.5 s.
    max_after: f64,
    /// Where and when it was: the cell (i, j, k) and the time (s).
    max_at: ([usize; 3], f64),
    /// The averaging window, as the check labels print it ("1–3 s").
    window: String,
    /// Steps in which the overpack relief found a cell above its ceiling,
    /// and the most cells it found in one step.
    relieved: (usize, usize),
    /// Buoyant weight per area at the end, m g (1 − ρf/ρp) / A (Pa).
    buoyant_weight: f64,
    outcome: Outcome,
    seconds: f64,
    sim: Simulation,
}

/// The plane above the bed where the fluidized bed's pressure drop is read (m).
const BED_PLANE: f64 = 0.40;

/// One run of the fluidized bed at inlet superficial velocity
/// `superficial_velocity` (m/s); [`bed_rows`] checks a still and a bubbling
/// run together.
pub fn run_bed(superficial_velocity: f64, size: Size) -> BedRun {
    let mut case = load("fluidized-bed.ron");
    for p in &mut case.boundaries {
        if let BoundaryKind::VelocityInlet {
            superficial_velocity: u,
        } = &mut p.kind
        {
            *u = superficial_velocity;
        }
    }
    let (end, window_start) = match size {
        Size::Full | Size::Sweep(_) => (3.0, 1.0),
        Size::Quick => {
            // An 8 × 8 column of the same 1 cm cells and parcel density.
            case.domain.cells = [8, 8, 50];
            case.domain.size = [0.08, 0.08, 0.50];
            case.initial[0].max = [0.08, 0.08, 0.15];
            case.initial[0].parcels = 28_444;
            // The still bed is steady by 0.5 s. The bubbling column slugs
            // (Δp swings ±1000 Pa with a period of about 0.35 s), and its
            // 1-s averages scatter by ±3 % of the weight: it keeps the full
            // run's 3 s and 1–3 s window, so that the 5 % check measures
            // the bed and not the window.
            if superficial_velocity < 0.175 {
                (1.0, 0.5)
            } else {
                (3.0, 1.0)
            }
        }
    };
    case.time.end = end;
    let rho_f = case.fluid.density;
    let rho_p = case.species[0].density;
    let g = -case.gravity[2];
    let started = Instant::now();
    let mut sim = Simulation::new(case).expect("the fluidized bed sets up");
    let grid = sim.grid().clone();
    let [nx, ny, nz] = grid.cells();
    let h = grid.spacing();
    let area = (nx as f64 * h[0]) * (ny as f64 * h[1]);
    let plane = ((BED_PLANE / h[2]) as usize).min(nz - 1);
    let z_plane = (plane as f64 + 0.5) * h[2];
    let mut series = Vec::new();
    let (mut sum_drop, mut sum_rms, mut sum_height, mut max_after) = (0.0, 0.0, 0.0, 0.0f64);
    let mut sum_law = 0.0;
    let mut max_at = ([0; 3], 0.0);
    let mut samples = 0usize;
    let mut relieved = (0, 0);
    let outcome = run_to(&mut sim, end, |sim| {
        let t = sim.time();
        let d = sim.last_diagnostics();
        if d.relieved_cells > 0 {
            relieved.0 += 1;
            relieved.1 = relieved.1.max(d.relieved_cells);
        }
        let p = metrics::plane_average(sim.fluid().pressure.as_slice(), grid.cells(), 2);
        // The inlet face pressure, extrapolated from the two lowest centres.
        let inlet = p[0] + 0.5 * (p[0] - p[1]);
        let drop = inlet - p[plane] - rho_f * g * z_plane;
        series.push((t, drop));
        if t > 0.5 {
            let (cell, value) = metrics::largest_cell(sim.volume_fraction().as_slice());
            if value > max_after {
                max_after = value;
                max_at = (grid.cell_ijk(cell), t);
            }
        }
        if t >= window_start - 0.5 * sim.dt() {
            let parcels = sim.parcels();
            let n = parcels.len().max(1) as f64;
            let rms = (parcels
                .velocity
                .iter()
                .map(|u| u.length_squared())
                .sum::<f64>()
                / n)
                .sqrt();
            let (mut mz, mut m) = (0.0, 0.0);
            for i in 0..parcels.len() {
                let w = parcels.count[i] * parcels.radius[i].powi(3);
                mz += w * parcels.position[i].z;
                m += w;
            }
            // The drag law across the bed as it lies: layer by layer, with
            // each layer's plane-averaged θp, below the measuring plane.
            let theta = metrics::plane_average(sim.volume_fraction().as_slice(), grid.cells(), 2);
            sum_law += theta[..plane]
                .iter()
                .map(|&t| fixed_bed_drop(sim, superficial_velocity, t, h[2]))
                .sum::<f64>();
            sum_drop += drop;
            sum_rms += rms;
            sum_height += if m > 0.0 { 2.0 * mz / m } else { 0.0 };
            samples += 1;
        }
    });
    let s = samples.max(1) as f64;
    BedRun {
        pressure_drop: series,
        mean_drop: sum_drop / s,
        mean_drag_law_drop: sum_law / s,
        mean_rms_speed: sum_rms / s,
        mean_height: sum_height / s,
        max_after,
        max_at,
        window: format!("{window_start}–{end} s"),
        relieved,
        buoyant_weight: sim.last_diagnostics().mass_inside * g * (1.0 - rho_f / rho_p) / area,
        outcome,
        seconds: started.elapsed().as_secs_f64(),
        sim,
    }
}

/// The drag law's pressure drop across a fixed bed (Pa): from the gas
/// momentum balance with the particles at rest, −θf dp/dz = θp ρp D u_f
/// with u_f = U/θf (gas head left out, as in the measured drop).
fn fixed_bed_drop(sim: &Simulation, superficial_velocity: f64, theta_p: f64, height: f64) -> f64 {
    use mppic_particles::{DragInputs, DragLaw};
    let case = sim.case();
    let law = mppic_particles::drag::Snider2001Law {
        fluid_density: case.fluid.density,
        fluid_viscosity: case.fluid.viscosity,
    };
    let theta_f = 1.0 - theta_p;
    let u_f = superficial_velocity / theta_f;
    let rho_p = case.species[0].density;
    let d = law.coefficient(&DragInputs {
        particle_density: rho_p,
        radius: sim.parcels().radius.first().copied().unwrap_or(0.0),
        fluid_fraction: theta_f,
        slip_speed: u_f,
    });
    height * theta_p * rho_p * d * u_f / theta_f
}

/// The inlet velocities of the fluidized bed's two runs (m/s): packed and
/// still, and bubbling.
pub const BED_VELOCITIES: [f64; 2] = [0.10, 0.60];

/// The checks of the fluidized bed of issue 9 at U = 0.10 m/s (packed,
/// still) and U = 0.60 m/s (bubbling), from its two runs ([`run_bed`] at
/// [`BED_VELOCITIES`]), which `cargo xtask verify` runs side by side.
pub fn bed_rows(still: BedRun, bubbling: BedRun, size: Size) -> Vec<Row> {
    let quick = size == Size::Quick;
    let label = |u: f64| {
        if quick {
            format!("bed {u:.2} (quick)")
        } else {
            format!("bed {u:.2}")
        }
    };
    let mut rows = Vec::new();
    plots::lines(
        &out_dir().join(if quick {
            "bed-quick-pressure-drop.png"
        } else {
            "bed-pressure-drop.png"
        }),
        "Fluidized bed: pressure drop inlet → z = 0.4 m, less the gas head",
        "t (s)",
        "Δp (Pa)",
        (0.0, bubbling.pressure_drop.last().map_or(1.0, |p| p.0)),
        (0.0, 1.6 * bubbling.buoyant_weight),
        &[
            plots::Curve {
                label: "U = 0.60 m/s".into(),
                points: bubbling.pressure_drop.clone(),
                line: true,
                colour: 0,
            },
            plots::Curve {
                label: "U = 0.10 m/s".into(),
                points: still.pressure_drop.clone(),
                line: true,
                colour: 1,
            },
            plots::Curve {
                label: "buoyant weight / area".into(),
                points: vec![
                    (0.0, bubbling.buoyant_weight),
                    (
                        bubbling.pressure_drop.last().map_or(1.0, |p| p.0),
                        bubbling.buoyant_weight,
                    ),
                ],
                line: true,
                colour: 2,
            },
        ],
    );
    // Below minimum fluidization: packed and still.
    let l = label(0.10);
    let loose = fixed_bed_drop(&still.sim, 0.10, 0.58, 0.15);
    let reference = still.mean_drag_law_drop;
    rows.push(row(
        &l,
        &format!("rms parcel speed, mean over {}", still.window),
        format!("{:.2e} m/s", still.mean_rms_speed),
        "< 1e-3 m/s",
        still.seconds,
        still.mean_rms_speed < 1e-3,
    ));
    rows.push(row(
        &l,
        "pressure drop below the buoyant weight",
        format!(
            "{:.0} Pa (weight {:.0} Pa)",
            still.mean_drop, still.buoyant_weight
        ),
        "Δp < m g (1 − ρf/ρp) / A",
        still.seconds,
        still.mean_drop < still.buoyant_weight,
    ));
    // The drag law is held to the bed as it lies (held by friction near its
    // seeded θp 0.58; without friction it settles toward close pack); the
    // seeded value is shown.
    let error = (still.mean_drop - reference).abs() / reference;
    rows.push(row(
        &l,
        "pressure drop against the drag law, bed as it lies",
        format!(
            "{:.0} Pa vs {reference:.0} Pa ({:.1} %)",
            still.mean_drop,
            100.0 * error
        ),
        "within 10 %",
        still.seconds,
        error <= 0.10,
    ));
    rows.push(row(
        &l,
        "drag law for the seeded bed (θp 0.58, 0.15 m)",
        format!(
            "{loose:.0} Pa ({:+.1} % from the measured)",
            100.0 * (loose - still.mean_drop) / still.mean_drop
        ),
        "reported",
        still.seconds,
        true,
    ));
    finite_and_mass(&l, &still.sim, &still.outcome, still.seconds, &mut rows);
    bed_activity(&l, &still, &mut rows);
    // Three times minimum fluidization: bubbling.
    let l = label(0.60);
    let window = &bubbling.window;
    rows.push(row(
        &l,
        &format!("rms parcel speed, mean over {window}"),
        format!("{:.3} m/s", bubbling.mean_rms_speed),
        "> 0.05 m/s",
        bubbling.seconds,
        bubbling.mean_rms_speed > 0.05,
    ));
    rows.push(row(
        &l,
        &format!("mean bed height over {window}"),
        format!("{:.4} m", bubbling.mean_height),
        "> 0.15 m (packed)",
        bubbling.seconds,
        bubbling.mean_height > 0.15,
    ));
    let error = (bubbling.mean_drop - bubbling.buoyant_weight).abs() / bubbling.buoyant_weight;
    rows.push(row(
        &l,
        &format!("pressure drop over {window} against the weight"),
        format!(
            "{:.0} Pa vs {:.0} Pa ({:.1} %)",
            bubbling.mean_drop,
            bubbling.buoyant_weight,
            100.0 * error
        ),
        "within 5 %",
        bubbling.seconds,
        error <= 0.05,
    ));
    rows.push(row(
        &l,
        "largest cell θp after 0.5 s",
        format!(
            "{:.4} (cell {:?}, t = {:.3} s)",
            bubbling.max_after, bubbling.max_at.0, bubbling.max_at.1
        ),
        "≤ 0.66 (1.10 θcp)",
        bubbling.seconds,
        bubbling.max_after <= 0.66,
    ));
    finite_and_mass(
        &l,
        &bubbling.sim,
        &bubbling.outcome,
        bubbling.seconds,
        &mut rows,
    );
    bed_activity(&l, &bubbling, &mut rows);
    rows
}

/// A reported row: how often the overpack relief acted.
fn bed_activity(label: &str, run: &BedRun, rows: &mut Vec<Row>) {
    rows.push(row(
        label,
        "overpack relief: steps it acted in, most cells in a step",
        format!(
            "{} of {} steps, at most {} cells",
            run.relieved.0, run.outcome.steps, run.relieved.1
        ),
        "reported",
        run.seconds,
        true,
    ));
}
