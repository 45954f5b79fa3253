//! Boundary patches on the six sides of the box.
//!
//! Every side is a wall unless a [`Patch`] opens part of it. A patch is a
//! region of one side ([`PatchRegion`]: the whole side, a rectangle, or a
//! circle) with a [`BoundaryKind`]. Each boundary face records which patch
//! covers it and its open fraction (the exact overlap area of the patch with
//! the face, divided by the face area); the rest of the face is wall.

use serde::{Deserialize, Serialize};

use crate::geometry::{Axis, Grid};
use crate::overlap::{disc_rectangle_overlap, rectangle_overlap};

/// One of the six sides of the box.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Side {
    /// The side at the lowest x.
    XMin,
    /// The side at the highest x.
    XMax,
    /// The side at the lowest y.
    YMin,
    /// The side at the highest y.
    YMax,
    /// The side at the lowest z.
    ZMin,
    /// The side at the highest z.
    ZMax,
}

impl Side {
    /// All six sides, in index order.
    pub const ALL: [Side; 6] = [
        Side::XMin,
        Side::XMax,
        Side::YMin,
        Side::YMax,
        Side::ZMin,
        Side::ZMax,
    ];

    /// Index 0..6 (the order of [`Side::ALL`]).
    #[inline]
    pub const fn index(self) -> usize {
        self as usize
    }

    /// The axis normal to the side.
    #[inline]
    pub const fn axis(self) -> Axis {
        match self {
            Side::XMin | Side::XMax => Axis::X,
            Side::YMin | Side::YMax => Axis::Y,
            Side::ZMin | Side::ZMax => Axis::Z,
        }
    }

    /// Whether the side is at the upper end of its axis.
    #[inline]
    pub const fn is_upper(self) -> bool {
        matches!(self, Side::XMax | Side::YMax | Side::ZMax)
    }

    /// The two in-plane axes, in increasing order: the coordinates of a
    /// patch region on this side are along these.
    #[inline]
    pub const fn plane_axes(self) -> [Axis; 2] {
        self.axis().others()
    }

    /// The outward unit normal's sign along [`Side::axis`]: −1 or +1.
    #[inline]
    pub const fn outward_sign(self) -> f64 {
        if self.is_upper() {
            1.0
        } else {
            -1.0
        }
    }

    /// A name for messages (`"x-min"`, …).
    pub const fn name(self) -> &'static str {
        match self {
            Side::XMin => "x-min",
            Side::XMax => "x-max",
            Side::YMin => "y-min",
            Side::YMax => "y-max",
            Side::ZMin => "z-min",
            Side::ZMax => "z-max",
        }
    }

    /// The face-node index along [`Side::axis`] of this side's faces.
    #[inline]
    pub fn face_layer(self, grid: &Grid) -> usize {
        if self.is_upper() {
            grid.n(self.axis())
        } else {
            0
        }
    }
}

/// What the fluid and the particles meet on a boundary face.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum BoundaryKind {
    /// No penetration for fluid; parcels reflect.
    Wall,
    /// A fixed static pressure (Pa, gauge): fluid enters or leaves freely,
    /// parcels leave.
    PressureOpening {
        /// Pressure on the face (Pa).
        pressure: f64,
    },
    /// A fixed pressure (Pa) through which fluid is driven in and particles
    /// may be fed (problem D's blow tube).
    PressureInlet {
        /// Pressure on the face (Pa).
        pressure: f64,
    },
    /// Fluid enters at a given superficial velocity U = θf·uf (m/s, into the
    /// box); parcels see a wall (a distributor plate).
    VelocityInlet {
        /// Superficial velocity into the box (m/s).
        superficial_velocity: f64,
    },
}

impl BoundaryKind {
    /// Whether fluid can pass (anything but a wall).
    #[inline]
    pub fn is_open(&self) -> bool {
        !matches!(self, BoundaryKind::Wall)
    }

    /// The fixed pressure, for pressure openings and inlets.
    #[inline]
    pub fn pressure(&self) -> Option<f64> {
        match *self {
            BoundaryKind::PressureOpening { pressure }
            | BoundaryKind::PressureInlet { pressure } => Some(pressure),
            _ => None,
        }
    }

    /// Whether parcels may leave through the face.
    #[inline]
    pub fn lets_parcels_out(&self) -> bool {
        matches!(
            self,
            BoundaryKind::PressureOpening { .. } | BoundaryKind::PressureInlet { .. }
        )
    }
}

/// The part of a side a patch covers, in the side's in-plane coordinates
/// (m; for a z-side these are (x, y), for an x-side (y, z), for a y-side
/// (x, z)).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum PatchRegion {
    /// The whole side.
    Whole,
    /// An axis-aligned rectangle `[min, max]`.
    Rectangle {
        /// Lower corner (m).
        min: [f64; 2],
        /// Upper corner (m).
        max: [f64; 2],
    },
    /// A disc.
    Circle {
        /// Centre (m).
        centre: [f64; 2],
        /// Radius (m).
        radius: f64,
    },
}

/// A region of one side with a boundary kind.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Patch {
    /// A name for messages and output.
    pub name: String,
    /// The side it lies on.
    pub side: Side,
    /// The part of the side it covers.
    pub region: PatchRegion,
    /// What the fluid and parcels meet there.
    pub kind: BoundaryKind,
}

/// Index of a patch in [`BoundaryLayout::patches`].
pub type PatchId = u16;

/// One boundary face: the patch that opens it (if any) and which fraction of
/// its area is open. The rest is wall.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoundaryFace {
    /// The opening patch, or `None` for a wall face.
    pub patch: Option<PatchId>,
    /// Open area / face area, in [0, 1]; 0 for a wall face.
    pub open_fraction: f64,
}

impl BoundaryFace {
    /// A wall face.
    pub const WALL: BoundaryFace = BoundaryFace {
        patch: None,
        open_fraction: 0.0,
    };
}

/// Why a set of patches could not be laid on a grid.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PatchError {
    /// A region is not inside its side.
    #[error("patch `{patch}` on side {side}: {reason}")]
    OutsideSide {
        /// Patch name.
        patch: String,
        /// Side name.
        side: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// Two opening patches cover the same boundary face.
    #[error(
        "patches `{first}` and `{second}` both cover boundary face ({a}, {b}) of side {side}; \
         patches may not overlap or share a face"
    )]
    Overlap {
        /// The first patch's name.
        first: String,
        /// The second patch's name.
        second: String,
        /// Side name.
        side: &'static str,
        /// Face index along the first in-plane axis.
        a: usize,
        /// Face index along the second in-plane axis.
        b: usize,
    },
    /// A patch value is out of range.
    #[error("patch `{patch}`: {reason}")]
    BadValue {
        /// Patch name.
        patch: String,
        /// What is wrong.
        reason: String,
    },
    /// Too many patches for a [`PatchId`].
    #[error("at most {max} patches are supported (got {count})")]
    TooMany {
        /// Patches given.
        count: usize,
        /// The maximum.
        max: usize,
    },
}

/// Open fractions below this are treated as wall (round-off of the overlap).
const MIN_OPEN_FRACTION: f64 = 1e-12;

/// The boundary faces of all six sides, each with its patch and open fraction.
#[derive(Debug, Clone, PartialEq)]
pub struct BoundaryLayout {
    patches: Vec<Patch>,
    /// Per side: in-plane face counts and faces, first in-plane axis fastest.
    sides: [(usize, usize, Vec<BoundaryFace>); 6],
}

impl BoundaryLayout {
    /// Every side a wall.
    pub fn walls(grid: &Grid) -> Self {
        Self::new(grid, Vec::new()).expect("no patches cannot fail")
    }

    /// Lay `patches` on `grid`. Wall patches are accepted (they change
    /// nothing); opening patches may not overlap one another.
    pub fn new(grid: &Grid, patches: Vec<Patch>) -> Result<Self, PatchError> {
        if patches.len() >= PatchId::MAX as usize {
            return Err(PatchError::TooMany {
                count: patches.len(),
                max: PatchId::MAX as usize - 1,
            });
        }
        let sides = Side::ALL.map(|side| {
            let [a, b] = side.plane_axes();
            let (na, nb) = (grid.n(a), grid.n(b));
            (na, nb, vec![BoundaryFace::WALL; na * nb])
        });
        let mut layout = Self { patches, sides };
        for id in 0..layout.patches.len() {
            layout.lay(grid, id)?;
        }
        Ok(layout)
    }

    fn lay(&mut self, grid: &Grid, id: usize) -> Result<(), PatchError> {
        let patch = self.patches[id].clone();
        validate_kind(&patch)?;
        let side = patch.side;
        let [axis_a, axis_b] = side.plane_axes();
        let lo = grid.origin();
        let hi = grid.upper();
        let (amin, amax) = (lo[axis_a.index()], hi[axis_a.index()]);
        let (bmin, bmax) = (lo[axis_b.index()], hi[axis_b.index()]);
        let outside = |reason: String| PatchError::OutsideSide {
            patch: patch.name.clone(),
            side: side.name(),
            reason,
        };
        let tol = 1e-9 * (amax - amin).max(bmax - bmin);
        match patch.region {
            PatchRegion::Whole => {}
            PatchRegion::Rectangle { min, max } => {
                if !(min.iter().chain(max.iter()).all(|v| v.is_finite())) {
                    return Err(outside("rectangle corners must be finite".into()));
                }
                if !(max[0] > min[0] && max[1] > min[1]) {
                    return Err(outside(format!(
                        "rectangle max {max:?} must exceed min {min:?} along both axes"
                    )));
                }
                if min[0] < amin - tol
                    || max[0] > amax + tol
                    || min[1] < bmin - tol
                    || max[1] > bmax + tol
                {
                    return Err(outside(format!(
                        "rectangle {min:?}–{max:?} leaves the side, which spans {}∈[{amin}, {amax}], {}∈[{bmin}, {bmax}]",
                        axis_a.name(),
                        axis_b.name()
                    )));
                }
            }
            PatchRegion::Circle { centre, radius } => {
                if !(radius.is_finite() && radius > 0.0 && centre.iter().all(|v| v.is_finite())) {
                    return Err(outside(format!(
                        "circle needs a finite centre and a positive radius (got centre {centre:?}, radius {radius})"
                    )));
                }
                if centre[0] - radius < amin - tol
                    || centre[0] + radius > amax + tol
                    || centre[1] - radius < bmin - tol
                    || centre[1] + radius > bmax + tol
                {
                    return Err(outside(format!(
                        "circle at {centre:?} of radius {radius} leaves the side, which spans {}∈[{amin}, {amax}], {}∈[{bmin}, {bmax}]",
                        axis_a.name(),
                        axis_b.name()
                    )));
                }
            }
        }
        if !patch.kind.is_open() {
            return Ok(());
        }
        let (ha, hb) = (grid.h(axis_a), grid.h(axis_b));
        let area = ha * hb;
        let (na, _nb, faces) = &mut self.sides[side.index()];
        let na = *na;
        for (n, face) in faces.iter_mut().enumerate() {
            let (ia, ib) = (n % na, n / na);
            let (a0, b0) = (amin + ia as f64 * ha, bmin + ib as f64 * hb);
            let covered = match patch.region {
                PatchRegion::Whole => area,
                PatchRegion::Rectangle { min, max } => {
                    rectangle_overlap([a0, a0 + ha, b0, b0 + hb], [min[0], max[0], min[1], max[1]])
                }
                PatchRegion::Circle { centre, radius } => {
                    disc_rectangle_overlap(centre[0], centre[1], radius, a0, a0 + ha, b0, b0 + hb)
                }
            };
            let fraction = (covered / area).min(1.0);
            if fraction < MIN_OPEN_FRACTION {
                continue;
            }
            if let Some(other) = face.patch {
                return Err(PatchError::Overlap {
                    first: self.patches[other as usize].name.clone(),
                    second: patch.name.clone(),
                    side: side.name(),
                    a: ia,
                    b: ib,
                });
            }
            *face = BoundaryFace {
                patch: Some(id as PatchId),
                open_fraction: fraction,
            };
        }
        Ok(())
    }

    /// The patches, in the order given.
    pub fn patches(&self) -> &[Patch] {
        &self.patches
    }

    /// The face at in-plane indices `(a, b)` of `side`.
    #[inline]
    pub fn face(&self, side: Side, a: usize, b: usize) -> BoundaryFace {
        let (na, _, faces) = &self.sides[side.index()];
        faces[a + na * b]
    }

    /// All faces of `side`, first in-plane axis fastest, with the counts.
    #[inline]
    pub fn side_faces(&self, side: Side) -> (usize, usize, &[BoundaryFace]) {
        let (na, nb, faces) = &self.sides[side.index()];
        (*na, *nb, faces)
    }

    /// The kind of a boundary face's open part (wall when none).
    #[inline]
    pub fn kind_of(&self, face: BoundaryFace) -> BoundaryKind {
        match face.patch {
            Some(id) => self.patches[id as usize].kind,
            None => BoundaryKind::Wall,
        }
    }

    /// Whether any face of any side is open.
    pub fn has_openings(&self) -> bool {
        self.sides
            .iter()
            .any(|(_, _, faces)| faces.iter().any(|f| f.patch.is_some()))
    }

    /// Whether any open face fixes the pressure (so the pressure level is
    /// set by the boundary and need not be pinned).
    pub fn fixes_pressure(&self) -> bool {
        self.sides.iter().any(|(_, _, faces)| {
            faces
                .iter()
                .any(|f| f.patch.is_some() && self.kind_of(*f).pressure().is_some())
        })
    }

    /// Total open area of a patch (m²): Σ open fraction × face area.
    pub fn open_area(&self, grid: &Grid, id: PatchId) -> f64 {
        let side = self.patches[id as usize].side;
        let area = grid.face_area(side.axis());
        let (_, _, faces) = &self.sides[side.index()];
        faces
            .iter()
            .filter(|f| f.patch == Some(id))
            .map(|f| f.open_fraction * area)
            .sum()
    }
}

fn validate_kind(patch: &Patch) -> Result<(), PatchError> {
    let bad = |reason: String| PatchError::BadValue {
        patch: patch.name.clone(),
        reason,
    };
    match patch.kind {
        BoundaryKind::Wall => Ok(()),
        BoundaryKind::PressureOpening { pressure } | BoundaryKind::PressureInlet { pressure } => {
            if pressure.is_finite() {
                Ok(())
            } else {
                Err(bad(format!("pressure must be finite (got {pressure})")))
            }
        }
        BoundaryKind::VelocityInlet {
            superficial_velocity,
        } => {
            if superficial_velocity.is_finite() && superficial_velocity >= 0.0 {
                Ok(())
            } else {
                Err(bad(format!(
                    "superficial velocity must be finite and ≥ 0 m/s into the box (got {superficial_velocity})"
                )))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn jet_grid() -> Grid {
        Grid::from_extent([24, 24, 14], [0.27, 0.27, 0.17], [0.0; 3]).unwrap()
    }

    #[test]
    fn blow_tube_open_area_is_the_tube_area() {
        let grid = jet_grid();
        let tube = Patch {
            name: "blow tube".into(),
            side: Side::ZMax,
            region: PatchRegion::Circle {
                centre: [0.135, 0.135],
                radius: 0.0075,
            },
            kind: BoundaryKind::PressureInlet { pressure: 1e4 },
        };
        let layout = BoundaryLayout::new(&grid, vec![tube]).unwrap();
        let area = layout.open_area(&grid, 0);
        assert!((area - PI * 0.0075f64.powi(2)).abs() < 1e-15);
        // The tube (1.5 cm) is centred on a grid node of 1.125 cm cells: it
        // opens 4 faces fully in part and 12 at their edges.
        let (_, _, faces) = layout.side_faces(Side::ZMax);
        let open = faces.iter().filter(|f| f.patch.is_some()).count();
        assert!(open >= 4, "{open} open faces");
        assert!(faces.iter().all(|f| f.open_fraction <= 1.0));
    }

    #[test]
    fn overlapping_patches_are_rejected() {
        let grid = jet_grid();
        let p = |name: &str, region| Patch {
            name: name.into(),
            side: Side::XMin,
            region,
            kind: BoundaryKind::PressureOpening { pressure: 0.0 },
        };
        let err = BoundaryLayout::new(
            &grid,
            vec![
                p("a", PatchRegion::Whole),
                p(
                    "b",
                    PatchRegion::Rectangle {
                        min: [0.0, 0.0],
                        max: [0.05, 0.05],
                    },
                ),
            ],
        )
        .unwrap_err();
        assert!(matches!(err, PatchError::Overlap { .. }), "{err}");
    }

    #[test]
    fn region_outside_side_is_rejected_with_the_span() {
        let grid = jet_grid();
        let err = BoundaryLayout::new(
            &grid,
            vec![Patch {
                name: "tube".into(),
                side: Side::ZMax,
                region: PatchRegion::Circle {
                    centre: [0.27, 0.1],
                    radius: 0.01,
                },
                kind: BoundaryKind::PressureInlet { pressure: 1e4 },
            }],
        )
        .unwrap_err();
        let text = err.to_string();
        assert!(
            text.contains("leaves the side") && text.contains("tube"),
            "{text}"
        );
    }

    #[test]
    fn walls_everywhere_by_default() {
        let grid = jet_grid();
        let layout = BoundaryLayout::walls(&grid);
        assert!(!layout.has_openings());
        assert!(!layout.fixes_pressure());
        assert_eq!(layout.face(Side::YMax, 3, 4), BoundaryFace::WALL);
    }

    #[test]
    fn rectangle_partial_faces_have_exact_fractions() {
        let grid = Grid::new([4, 4, 4], [1.0; 3], [0.0; 3]).unwrap();
        let layout = BoundaryLayout::new(
            &grid,
            vec![Patch {
                name: "slot".into(),
                side: Side::YMin,
                region: PatchRegion::Rectangle {
                    min: [0.5, 1.0],
                    max: [2.0, 1.25],
                },
                kind: BoundaryKind::VelocityInlet {
                    superficial_velocity: 0.1,
                },
            }],
        )
        .unwrap();
        assert!((layout.face(Side::YMin, 0, 1).open_fraction - 0.125).abs() < 1e-15);
        assert!((layout.face(Side::YMin, 1, 1).open_fraction - 0.25).abs() < 1e-15);
        assert_eq!(layout.face(Side::YMin, 2, 1), BoundaryFace::WALL);
        assert!((layout.open_area(&grid, 0) - 1.5 * 0.25).abs() < 1e-15);
    }
}
