//! Physical-range checks of a parsed case, before anything runs.

use std::path::Path;

use mppic_grid::{BoundaryKind, Grid, PatchRegion};
use mppic_particles::placement::PlacementPattern;
use mppic_particles::{DragModel, FluidProperties, RadiusDistribution, StressModel};

use crate::case::{CaseError, CaseFile, FeedVelocity};

/// One failed check: the field path (with list indices) and the message.
struct Problem {
    path: Vec<Segment>,
    message: String,
}

#[derive(Clone)]
enum Segment {
    Key(&'static str),
    Index(usize),
}

fn key(k: &'static str) -> Segment {
    Segment::Key(k)
}

fn path_text(path: &[Segment]) -> String {
    let mut s = String::new();
    for seg in path {
        match seg {
            Segment::Key(k) => {
                if !s.is_empty() {
                    s.push('.');
                }
                s.push_str(k);
            }
            Segment::Index(i) => s.push_str(&format!("[{i}]")),
        }
    }
    s
}

/// Check a value lies in a range; the message states the range and unit.
fn in_range(
    path: Vec<Segment>,
    value: f64,
    lo: f64,
    hi: f64,
    lo_open: bool,
    hi_open: bool,
    unit: &str,
) -> Result<(), Problem> {
    let ok = value.is_finite()
        && (if lo_open { value > lo } else { value >= lo })
        && (if hi_open { value < hi } else { value <= hi });
    if ok {
        return Ok(());
    }
    let l = if lo_open { "(" } else { "[" };
    let r = if hi_open { ")" } else { "]" };
    let unit = if unit.is_empty() {
        String::new()
    } else {
        format!(" {unit}")
    };
    Err(Problem {
        path,
        message: format!(
            "must be in {l}{}, {}{r}{unit}, got {}",
            num(lo),
            num(hi),
            num(value)
        ),
    })
}

/// A number as a reader writes it: plain for moderate magnitudes
/// (`0.6`, `100000`), scientific otherwise (`1e-300`, `1e9`).
fn num(x: f64) -> String {
    let a = x.abs();
    if x == 0.0 || !x.is_finite() || (1e-3..1e6).contains(&a) {
        format!("{x}")
    } else {
        format!("{x:e}")
    }
}

/// Check a dimensionless fraction lies in the closed range [0, 1].
fn fraction(path: Vec<Segment>, value: f64) -> Result<(), Problem> {
    in_range(path, value, 0.0, 1.0, false, false, "")
}

impl CaseFile {
    /// Check every value against its physical range. `text` is the file's
    /// text (to find the line of a bad value) and `file` its path.
    pub fn validate(&self, text: &str, file: &Path) -> Result<(), CaseError> {
        self.check().map_err(|p| {
            let line = locate(text, &p.path);
            CaseError {
                file: file.to_path_buf(),
                line,
                column: None,
                field: Some(path_text(&p.path)),
                message: p.message,
            }
        })
    }

    fn check(&self) -> Result<(), Problem> {
        if self.name.trim().is_empty() {
            return Err(Problem {
                path: vec![key("name")],
                message: "must not be empty".into(),
            });
        }
        // The recording is `<out>/<name>.mcap`: the name must be a plain file name.
        if self.name.contains(['/', '\\'])
            || self.name.chars().any(char::is_control)
            || self.name.starts_with('.')
        {
            return Err(Problem {
                path: vec![key("name")],
                message: format!(
                    "must be a plain file name (no `/`, `\\`, control characters or leading `.`), got {:?}",
                    self.name
                ),
            });
        }
        let d = &self.domain;
        for a in 0..3 {
            if d.cells[a] == 0 || d.cells[a] > 4096 {
                return Err(Problem {
                    path: vec![key("domain"), key("cells")],
                    message: format!("each cell count must be in [1, 4096], got {:?}", d.cells),
                });
            }
            in_range(
                vec![key("domain"), key("size")],
                d.size[a],
                0.0,
                1e4,
                true,
                false,
                "m",
            )?;
            in_range(
                vec![key("domain"), key("origin")],
                d.origin[a],
                -1e6,
                1e6,
                false,
                false,
                "m",
            )?;
            in_range(
                vec![key("gravity")],
                self.gravity[a],
                -1e3,
                1e3,
                false,
                false,
                "m/s²",
            )?;
        }
        let cells: usize = d.cells.iter().product();
        if cells > 50_000_000 {
            return Err(Problem {
                path: vec![key("domain"), key("cells")],
                message: format!("{cells} cells exceed the supported 5e7"),
            });
        }
        in_range(
            vec![key("fluid"), key("density")],
            self.fluid.density,
            0.0,
            1e5,
            true,
            false,
            "kg/m³",
        )?;
        in_range(
            vec![key("fluid"), key("viscosity")],
            self.fluid.viscosity,
            0.0,
            1e3,
            false,
            false,
            "kg/(m s)",
        )?;
        match self.drag {
            DragModel::Snider2001 | DragModel::HinderedStokes => {
                in_range(
                    vec![key("fluid"), key("viscosity")],
                    self.fluid.viscosity,
                    0.0,
                    1e3,
                    true,
                    false,
                    "kg/(m s) (the drag model divides by it)",
                )?;
            }
            DragModel::Constant { coefficient } => {
                in_range(
                    vec![key("drag")],
                    coefficient,
                    0.0,
                    1e12,
                    false,
                    false,
                    "1/s",
                )?;
            }
        }
        let fluid = FluidProperties {
            density: self.fluid.density,
            viscosity: self.fluid.viscosity,
        };
        self.drag.validate(&fluid).map_err(|e| Problem {
            path: vec![key("drag")],
            message: e.to_string(),
        })?;
        if self.species.len() > u16::MAX as usize {
            return Err(Problem {
                path: vec![key("species")],
                message: "too many species".into(),
            });
        }
        for (i, s) in self.species.iter().enumerate() {
            let p = |k| vec![key("species"), Segment::Index(i), key(k)];
            if s.name.trim().is_empty() {
                return Err(Problem {
                    path: p("name"),
                    message: "must not be empty".into(),
                });
            }
            if self.species[..i].iter().any(|o| o.name == s.name) {
                return Err(Problem {
                    path: p("name"),
                    message: format!("species `{}` is defined twice", s.name),
                });
            }
            in_range(p("density"), s.density, 0.0, 1e5, true, false, "kg/m³")?;
            match s.radius {
                RadiusDistribution::Single { radius } => {
                    in_range(p("radius"), radius, 0.0, 0.1, true, false, "m")?
                }
                RadiusDistribution::TruncatedGaussian {
                    mean,
                    std_dev,
                    min,
                    max,
                } => {
                    in_range(p("radius"), min, 0.0, 0.1, true, false, "m (min)")?;
                    in_range(
                        p("radius"),
                        max,
                        min,
                        0.1,
                        true,
                        false,
                        "m (max, above min)",
                    )?;
                    in_range(p("radius"), mean, 0.0, 0.1, true, false, "m (mean)")?;
                    in_range(p("radius"), std_dev, 0.0, 0.1, true, false, "m (std_dev)")?;
                }
            }
            s.validate().map_err(|e| Problem {
                path: p("radius"),
                message: e.to_string(),
            })?;
        }
        let species_names = || {
            self.species
                .iter()
                .map(|s| format!("`{}`", s.name))
                .collect::<Vec<_>>()
                .join(", ")
        };
        let lo = d.origin;
        let hi = [0, 1, 2].map(|a| d.origin[a] + d.size[a]);
        for (i, r) in self.initial.iter().enumerate() {
            let p = |k| vec![key("initial"), Segment::Index(i), key(k)];
            if !self.species.iter().any(|s| s.name == r.species) {
                return Err(Problem {
                    path: p("species"),
                    message: format!(
                        "unknown species `{}`; defined: {}",
                        r.species,
                        species_names()
                    ),
                });
            }
            for a in 0..3 {
                let tol = 1e-9 * d.size[a];
                if !(r.min[a].is_finite() && r.max[a].is_finite())
                    || r.min[a] < lo[a] - tol
                    || r.max[a] > hi[a] + tol
                {
                    return Err(Problem {
                        path: p(if r.min[a] < lo[a] - tol || !r.min[a].is_finite() {
                            "min"
                        } else {
                            "max"
                        }),
                        message: format!(
                            "the region [{:?}, {:?}] leaves the domain [{lo:?}, {hi:?}] m",
                            r.min, r.max
                        ),
                    });
                }
                if r.max[a] <= r.min[a] {
                    return Err(Problem {
                        path: p("max"),
                        message: format!(
                            "max {:?} must exceed min {:?} along every axis",
                            r.max, r.min
                        ),
                    });
                }
                in_range(p("velocity"), r.velocity[a], -1e4, 1e4, false, false, "m/s")?;
            }
            in_range(
                p("volume_fraction"),
                r.volume_fraction,
                0.0,
                1.0,
                true,
                true,
                "",
            )?;
            if r.parcels == 0 || r.parcels > 100_000_000 {
                return Err(Problem {
                    path: p("parcels"),
                    message: format!(
                        "must be in [1, 1e8] (leave the region out for none), got {}",
                        r.parcels
                    ),
                });
            }
            if let PlacementPattern::LatticeOf { per_cell } = r.placement {
                if per_cell.iter().any(|&m| m == 0 || m > 10_000)
                    || per_cell.iter().product::<usize>() > 1_000_000
                {
                    return Err(Problem {
                        path: p("placement"),
                        message: format!("per_cell sites must each be in [1, 10000] (at most 1e6 per cell), got {per_cell:?}"),
                    });
                }
            }
            if matches!(
                r.placement,
                PlacementPattern::Lattice | PlacementPattern::LatticeOf { .. }
            ) {
                for a in 0..3 {
                    let h = d.size[a] / d.cells[a] as f64;
                    let s0 = (r.min[a] - lo[a]) / h;
                    let s1 = (r.max[a] - lo[a]) / h;
                    if (s0 - s0.round()).abs() > 1e-9 || (s1 - s1.round()).abs() > 1e-9 {
                        return Err(Problem {
                            path: p("placement"),
                            message: format!(
                                "a Lattice region must start and end on cell faces; along {} it spans {}–{} m on cells of {} m (use UniformRandom or align min/max)",
                                ["x", "y", "z"][a],
                                num(r.min[a]),
                                num(r.max[a]),
                                num(h)
                            ),
                        });
                    }
                }
            }
        }
        if let Some(stress) = &self.stress {
            let p = |k: &'static str| vec![key("stress"), key("model"), key(k)];
            match stress.model {
                StressModel::HarrisCrighton(h) => {
                    in_range(
                        p("solid_pressure"),
                        h.solid_pressure,
                        0.0,
                        1e9,
                        true,
                        false,
                        "Pa",
                    )?;
                    in_range(p("exponent"), h.exponent, 1.0, 10.0, false, false, "")?;
                    in_range(p("close_pack"), h.close_pack, 0.0, 1.0, true, true, "")?;
                    in_range(p("epsilon"), h.epsilon, 0.0, 0.1, true, false, "")?;
                }
                StressModel::Lun(l) => {
                    in_range(p("close_pack"), l.close_pack, 0.0, 1.0, true, true, "")?;
                    in_range(p("restitution"), l.restitution, 0.0, 1.0, false, false, "")?;
                    in_range(p("epsilon"), l.epsilon, 0.0, 0.1, true, false, "")?;
                }
            }
            // The model's own checks (tighter bounds such as θcp in [1e-6, 1 − 1e-6]).
            stress.model.validate().map_err(|e| Problem {
                path: vec![key("stress"), key("model")],
                message: e.to_string(),
            })?;
            let l = |k: &'static str| vec![key("stress"), key("limiter"), key(k)];
            fraction(l("restitution"), stress.limiter.restitution)?;
            if let Some(f) = stress.limiter.mean_free_path {
                in_range(
                    l("mean_free_path"),
                    f.factor,
                    0.0,
                    100.0,
                    true,
                    false,
                    "(factor f)",
                )?;
            }
            stress.limiter.validate().map_err(|e| Problem {
                path: vec![key("stress"), key("limiter")],
                message: e.to_string(),
            })?;
            if let Some(f) = stress.friction {
                let path = vec![key("stress"), key("friction")];
                f.validate(stress.model.close_pack()).map_err(|e| Problem {
                    path: path.clone(),
                    message: e.to_string(),
                })?;
                if !stress.predictor {
                    return Err(Problem {
                        path,
                        message: "friction needs `predictor: true`: it reads each parcel's \
                                  drag velocity (Eq. 38), which the predictor computes"
                            .to_string(),
                    });
                }
            }
            if let Some(r) = stress.relief {
                r.validate().map_err(|e| Problem {
                    path: vec![key("stress"), key("relief")],
                    message: e.to_string(),
                })?;
            }
        }
        for (i, b) in self.boundaries.iter().enumerate() {
            let p = |k| vec![key("boundaries"), Segment::Index(i), key(k)];
            if self.boundaries[..i].iter().any(|o| o.name == b.name) {
                return Err(Problem {
                    path: p("name"),
                    message: format!("patch `{}` is defined twice", b.name),
                });
            }
            match b.kind {
                BoundaryKind::PressureOpening { pressure }
                | BoundaryKind::PressureInlet { pressure } => {
                    in_range(p("kind"), pressure, -1e8, 1e8, false, false, "Pa")?
                }
                BoundaryKind::VelocityInlet {
                    superficial_velocity,
                } => in_range(
                    p("kind"),
                    superficial_velocity,
                    0.0,
                    1e3,
                    false,
                    false,
                    "m/s into the box",
                )?,
                BoundaryKind::Wall => {}
            }
            if let PatchRegion::Circle { radius, .. } = b.region {
                in_range(p("region"), radius, 0.0, 1e4, true, false, "m")?;
            }
        }
        let has_velocity_inlet = self
            .boundaries
            .iter()
            .any(|b| matches!(b.kind, BoundaryKind::VelocityInlet { .. }));
        let has_pressure = self.boundaries.iter().any(|b| b.kind.pressure().is_some());
        if has_velocity_inlet && !has_pressure {
            return Err(Problem {
                path: vec![key("boundaries")],
                message:
                    "a velocity inlet needs a pressure opening somewhere for the fluid to leave"
                        .into(),
            });
        }
        for (i, inj) in self.injection.iter().enumerate() {
            let p = |k| vec![key("injection"), Segment::Index(i), key(k)];
            match self.boundaries.iter().find(|b| b.name == inj.patch) {
                None => {
                    let names = self
                        .boundaries
                        .iter()
                        .map(|b| format!("`{}`", b.name))
                        .collect::<Vec<_>>()
                        .join(", ");
                    return Err(Problem {
                        path: p("patch"),
                        message: format!("unknown patch `{}`; defined: {names}", inj.patch),
                    });
                }
                Some(b) if !matches!(b.kind, BoundaryKind::PressureInlet { .. }) => {
                    return Err(Problem { path: p("patch"), message: format!("patch `{}` is not a PressureInlet; parcels are fed only through inlets", inj.patch) });
                }
                Some(_) => {}
            }
            if !self.species.iter().any(|s| s.name == inj.species) {
                return Err(Problem {
                    path: p("species"),
                    message: format!(
                        "unknown species `{}`; defined: {}",
                        inj.species,
                        species_names()
                    ),
                });
            }
            in_range(
                p("volume_fraction"),
                inj.volume_fraction,
                0.0,
                1.0,
                true,
                true,
                "",
            )?;
            in_range(
                p("particles_per_parcel"),
                inj.particles_per_parcel,
                0.0,
                1e15,
                true,
                false,
                "",
            )?;
            if let FeedVelocity::Fixed(v) = inj.velocity {
                in_range(p("velocity"), v, 0.0, 1e4, false, false, "m/s into the box")?;
            }
        }
        fraction(
            vec![key("walls"), key("normal_restitution")],
            self.walls.normal_restitution,
        )?;
        fraction(
            vec![key("walls"), key("tangential_retention")],
            self.walls.tangential_retention,
        )?;
        in_range(
            vec![key("time"), key("step")],
            self.time.step,
            0.0,
            10.0,
            true,
            false,
            "s",
        )?;
        in_range(
            vec![key("time"), key("start")],
            self.time.start,
            -1e9,
            1e9,
            false,
            false,
            "s",
        )?;
        if !(self.time.end.is_finite() && self.time.end > self.time.start) {
            return Err(Problem {
                path: vec![key("time"), key("end")],
                message: format!(
                    "must be after time.start ({} s), got {}",
                    self.time.start, self.time.end
                ),
            });
        }
        if (self.time.end - self.time.start) / self.time.step > 1e9 {
            return Err(Problem {
                path: vec![key("time"), key("step")],
                message: "more than 1e9 steps to the end time".into(),
            });
        }
        let s = &self.solver;
        fraction(
            vec![key("solver"), key("convection_blend")],
            s.convection_blend,
        )?;
        for (k, t) in [("momentum", s.momentum), ("pressure", s.pressure)] {
            in_range(
                vec![key("solver"), key(k)],
                t.relative,
                0.0,
                1.0,
                false,
                true,
                "(relative tolerance)",
            )?;
            in_range(
                vec![key("solver"), key(k)],
                t.absolute,
                0.0,
                1e10,
                false,
                false,
                "(absolute tolerance)",
            )?;
            if t.max_iterations == 0 {
                return Err(Problem {
                    path: vec![key("solver"), key(k)],
                    message: "max_iterations must be at least 1".into(),
                });
            }
        }
        if s.outer_iterations == 0 {
            return Err(Problem {
                path: vec![key("solver"), key("outer_iterations")],
                message: "must be at least 1".into(),
            });
        }
        in_range(
            vec![key("solver"), key("outer_tolerance")],
            s.outer_tolerance,
            0.0,
            1e3,
            true,
            false,
            "(dimensionless)",
        )?;
        // The outer residual is the momentum solves' own measure: each
        // solve stops at its tolerance, so the outer iterations cannot get
        // below it: 19 of B1's first 20 steps ran to the cap (session 10).
        if s.momentum.relative >= s.outer_tolerance {
            return Err(Problem {
                path: vec![key("solver"), key("momentum")],
                message: format!(
                    "relative tolerance {:e} must be below solver.outer_tolerance ({:e}): the outer residual is measured as the momentum solves' and cannot fall below what each solve leaves",
                    s.momentum.relative, s.outer_tolerance
                ),
            });
        }
        in_range(
            vec![key("output"), key("interval")],
            self.output.interval,
            0.0,
            1e9,
            true,
            false,
            "s",
        )?;
        if self.output.checkpoint_every == Some(0) {
            return Err(Problem {
                path: vec![key("output"), key("checkpoint_every")],
                message: "must be at least 1 step".into(),
            });
        }
        // Patches: lay them on the grid to catch regions outside a side and overlaps.
        let grid = Grid::from_extent(d.cells, d.size, d.origin).map_err(|e| Problem {
            path: vec![key("domain")],
            message: e.to_string(),
        })?;
        mppic_grid::BoundaryLayout::new(&grid, self.patches()).map_err(|e| {
            let index = match &e {
                mppic_grid::PatchError::OutsideSide { patch, .. }
                | mppic_grid::PatchError::BadValue { patch, .. } => {
                    self.boundaries.iter().position(|b| &b.name == patch)
                }
                mppic_grid::PatchError::Overlap { second, .. } => {
                    self.boundaries.iter().position(|b| &b.name == second)
                }
                _ => None,
            };
            let mut path = vec![key("boundaries")];
            if let Some(i) = index {
                path.push(Segment::Index(i));
                path.push(key("region"));
            }
            Problem {
                path,
                message: e.to_string(),
            }
        })?;
        Ok(())
    }

    /// The boundary patches as the grid crate takes them.
    pub fn patches(&self) -> Vec<mppic_grid::Patch> {
        self.boundaries
            .iter()
            .map(|b| mppic_grid::Patch {
                name: b.name.clone(),
                side: b.side,
                region: b.region,
                kind: b.kind,
            })
            .collect()
    }
}

/// Blank out `//` and `/* */` comments, keeping byte offsets.
fn strip_comments(text: &str) -> Vec<u8> {
    let mut out = text.as_bytes().to_vec();
    let b = text.as_bytes();
    let mut i = 0;
    let mut in_str = false;
    while i < b.len() {
        if in_str {
            if b[i] == b'\\' {
                i += 2;
                continue;
            }
            if b[i] == b'"' {
                in_str = false;
            }
            i += 1;
        } else if b[i] == b'"' {
            in_str = true;
            i += 1;
        } else if b[i] == b'/' && i + 1 < b.len() && b[i + 1] == b'/' {
            while i < b.len() && b[i] != b'\n' {
                out[i] = b' ';
                i += 1;
            }
        } else if b[i] == b'/' && i + 1 < b.len() && b[i + 1] == b'*' {
            while i < b.len() && !(b[i] == b'*' && i + 1 < b.len() && b[i + 1] == b'/') {
                if b[i] != b'\n' {
                    out[i] = b' ';
                }
                i += 1;
            }
            if i + 1 < b.len() {
                out[i] = b' ';
                out[i + 1] = b' ';
                i += 2;
            }
        } else {
            i += 1;
        }
    }
    out
}

/// Find the `key:` occurrence at or after `from` (as a whole word).
fn find_key(text: &[u8], key: &str, from: usize) -> Option<usize> {
    let k = key.as_bytes();
    let mut i = from;
    while i + k.len() <= text.len() {
        if &text[i..i + k.len()] == k
            && (i == 0 || !(text[i - 1].is_ascii_alphanumeric() || text[i - 1] == b'_'))
        {
            let mut j = i + k.len();
            while j < text.len() && (text[j] == b' ' || text[j] == b'\t') {
                j += 1;
            }
            if j < text.len() && text[j] == b':' {
                return Some(i);
            }
        }
        i += 1;
    }
    None
}

/// The 1-based line of a field path in the case text, as well as can be
/// found: each key is searched after the previous one; a list index skips
/// that many occurrences of the next key.
fn locate(text: &str, path: &[Segment]) -> Option<usize> {
    let clean = strip_comments(text);
    let mut pos = 0usize;
    let mut skip = 0usize;
    let mut found = None;
    for seg in path {
        match seg {
            Segment::Index(i) => skip = *i,
            Segment::Key(k) => {
                let mut at = find_key(&clean, k, pos)?;
                for _ in 0..skip {
                    at = find_key(&clean, k, at + 1)?;
                }
                skip = 0;
                pos = at;
                found = Some(at);
            }
        }
    }
    found.map(|at| text[..at].matches('\n').count() + 1)
}

impl CaseFile {
    /// Read, parse and validate a case file: what `mppic run` and
    /// `mppic check` do first. A parse error is given the field path it lies
    /// in (see [`CaseError::with_field_from`]).
    pub fn load(path: &Path) -> Result<(Self, String), CaseError> {
        let text = std::fs::read_to_string(path).map_err(|e| CaseError {
            file: path.to_path_buf(),
            line: None,
            column: None,
            field: None,
            message: format!("cannot read the case file: {e}"),
        })?;
        let case = Self::parse(&text, path).map_err(|e| e.with_field_from(&text))?;
        case.validate(&text, path)?;
        Ok((case, text))
    }
}

impl CaseError {
    /// Fill in [`CaseError::field`] of a parse error from its line and
    /// column: the path of keys (and list indices) enclosing that position
    /// in `text`, e.g. `domain.cells` for a wrong type in the cell counts.
    pub fn with_field_from(mut self, text: &str) -> Self {
        if self.field.is_none() {
            if let (Some(line), Some(col)) = (self.line, self.column) {
                self.field = field_at(text, line, col);
            }
        }
        self
    }
}

/// The field path enclosing 1-based `line` and `col` (characters) of `text`.
fn field_at(text: &str, line: usize, col: usize) -> Option<String> {
    // Byte offset of the position.
    let mut offset = 0usize;
    for _ in 1..line {
        offset += text.get(offset..)?.find('\n')? + 1;
    }
    let rest = &text[offset..];
    offset += rest
        .char_indices()
        .nth(col.saturating_sub(1))
        .map_or(rest.len(), |(i, _)| i);
    let clean = strip_comments(text);
    let b = &clean[..offset.min(clean.len())];

    /// One open bracket: the path segment it adds, whether it is a `[` list
    /// (and its element index), and the key last seen directly inside it.
    struct Frame {
        segment: Option<String>,
        list: bool,
        index: usize,
        key: Option<String>,
    }
    let mut stack = vec![Frame {
        segment: None,
        list: false,
        index: 0,
        key: None,
    }];
    let mut i = 0;
    while i < b.len() {
        let c = b[i];
        if c == b'"' {
            i += 1;
            while i < b.len() && b[i] != b'"' {
                i += if b[i] == b'\\' { 2 } else { 1 };
            }
            i += 1;
        } else if c.is_ascii_alphabetic() || c == b'_' {
            let start = i;
            while i < b.len() && (b[i].is_ascii_alphanumeric() || b[i] == b'_') {
                i += 1;
            }
            let mut j = i;
            while j < b.len() && b[j].is_ascii_whitespace() {
                j += 1;
            }
            if j < b.len() && b[j] == b':' && b.get(j + 1) != Some(&b':') {
                let word = String::from_utf8_lossy(&b[start..i]).into_owned();
                if let Some(top) = stack.last_mut() {
                    top.key = Some(word);
                }
                i = j + 1;
            }
        } else if c.is_ascii_digit() || c == b'.' || c == b'-' || c == b'+' {
            while i < b.len() && (b[i].is_ascii_alphanumeric() || b"._+-".contains(&b[i])) {
                i += 1;
            }
        } else if c == b'(' || c == b'[' || c == b'{' {
            let top = stack.last();
            let segment = top.and_then(|t| {
                t.key
                    .clone()
                    .or_else(|| t.list.then(|| format!("[{}]", t.index)))
            });
            stack.push(Frame {
                segment,
                list: c == b'[',
                index: 0,
                key: None,
            });
            i += 1;
        } else if c == b')' || c == b']' || c == b'}' {
            if stack.len() > 1 {
                stack.pop();
            }
            i += 1;
        } else if c == b',' {
            if let Some(top) = stack.last_mut() {
                top.key = None;
                top.index += 1;
            }
            i += 1;
        } else {
            i += 1;
        }
    }
    let mut path = String::new();
    let segments = stack
        .iter()
        .filter_map(|f| f.segment.as_deref())
        .chain(stack.last().and_then(|f| f.key.as_deref()));
    for seg in segments {
        if !path.is_empty() && !seg.starts_with('[') {
            path.push('.');
        }
        path.push_str(seg);
    }
    (!path.is_empty()).then_some(path)
}
