//! Which boundary crossings let a parcel out.
//!
//! A parcel leaves through a face whose patch kind lets parcels out
//! ([`BoundaryKind::lets_parcels_out`]: pressure openings and pressure
//! inlets) when the point where its path crosses the face lies in the open
//! part of that face. The open part is the patch region itself, tested
//! exactly (a circle against the circle, a rectangle against the
//! rectangle), not a probability from the face's open fraction, so a
//! parcel hitting the flange beside a blow tube always reflects. Velocity
//! inlets and walls reflect parcels (a distributor plate).
//!
//! [`BoundaryKind::lets_parcels_out`]: mppic_grid::BoundaryKind::lets_parcels_out

use glam::DVec3;
use mppic_grid::{BoundaryLayout, Grid, PatchId, PatchRegion, Side};

/// Whether the in-plane point `(a, b)` (m, the side's
/// [`Side::plane_axes`] coordinates) lies in `region` (closed set).
#[inline]
pub fn region_contains(region: &PatchRegion, point: [f64; 2]) -> bool {
    match *region {
        PatchRegion::Whole => true,
        PatchRegion::Rectangle { min, max } => {
            point[0] >= min[0] && point[0] <= max[0] && point[1] >= min[1] && point[1] <= max[1]
        }
        PatchRegion::Circle { centre, radius } => {
            let (da, db) = (point[0] - centre[0], point[1] - centre[1]);
            da * da + db * db <= radius * radius
        }
    }
}

/// The in-plane face indices of the point `p` on `side` (nearest face for a
/// point past the side's edge).
#[inline]
pub fn face_indices(grid: &Grid, side: Side, p: DVec3) -> [usize; 2] {
    let o = grid.origin();
    let pa = p.to_array();
    side.plane_axes().map(|axis| {
        let a = axis.index();
        let s = (pa[a] - o[a]) / grid.h(axis);
        (s.max(0.0) as usize).min(grid.n(axis) - 1)
    })
}

/// The patch through which a parcel crossing `side` at `crossing` leaves,
/// or `None` when the crossing point is wall (or a velocity inlet).
#[inline]
pub fn exit_patch(
    grid: &Grid,
    layout: &BoundaryLayout,
    side: Side,
    crossing: DVec3,
) -> Option<PatchId> {
    let [ia, ib] = face_indices(grid, side, crossing);
    let id = layout.face(side, ia, ib).patch?;
    let patch = &layout.patches()[id as usize];
    if !patch.kind.lets_parcels_out() {
        return None;
    }
    let pa = crossing.to_array();
    let [a, b] = side.plane_axes();
    region_contains(&patch.region, [pa[a.index()], pa[b.index()]]).then_some(id)
}

#[cfg(test)]
mod tests {
    use super::*;
    use mppic_grid::{BoundaryKind, Patch};

    #[test]
    fn tube_opens_only_inside_the_circle() {
        let grid = Grid::from_extent([24, 24, 14], [0.27, 0.27, 0.17], [0.0; 3]).unwrap();
        let layout = BoundaryLayout::new(
            &grid,
            vec![
                Patch {
                    name: "tube".into(),
                    side: Side::ZMax,
                    region: PatchRegion::Circle {
                        centre: [0.135, 0.135],
                        radius: 0.0075,
                    },
                    kind: BoundaryKind::PressureInlet { pressure: 1e4 },
                },
                Patch {
                    name: "plate".into(),
                    side: Side::ZMin,
                    region: PatchRegion::Whole,
                    kind: BoundaryKind::VelocityInlet {
                        superficial_velocity: 0.0,
                    },
                },
            ],
        )
        .unwrap();
        let top = 0.17;
        assert_eq!(
            exit_patch(&grid, &layout, Side::ZMax, DVec3::new(0.135, 0.135, top)),
            Some(0)
        );
        assert_eq!(
            exit_patch(&grid, &layout, Side::ZMax, DVec3::new(0.1405, 0.135, top)),
            Some(0)
        );
        // In an open-fraction face but outside the circle: the flange.
        assert_eq!(
            exit_patch(&grid, &layout, Side::ZMax, DVec3::new(0.1424, 0.1424, top)),
            None
        );
        assert_eq!(
            exit_patch(&grid, &layout, Side::ZMax, DVec3::new(0.01, 0.01, top)),
            None
        );
        // Velocity inlets reflect parcels.
        assert_eq!(
            exit_patch(&grid, &layout, Side::ZMin, DVec3::new(0.1, 0.1, 0.0)),
            None
        );
    }
}
