//! Properties of the operator sets (issue 2): partition of unity,
//! non-negativity, 8-node compact support, exact reproduction of linear
//! fields away from walls, and global conservation of the scatter — also in
//! the wall half cells and exactly on faces, edges and corners; and the
//! stencils built a block at a time are those built one at a time.

use glam::DVec3;
use mppic_grid::{Axis, Grid};
use mppic_interp::{
    gather, gather_many, scatter, Interpolator, OperatorSet, StencilBlock, STENCIL_LANES,
};
use proptest::prelude::*;

fn grid_strategy() -> impl Strategy<Value = Grid> {
    (
        1usize..7,
        1usize..7,
        1usize..7,
        0.1f64..2.0,
        0.1f64..2.0,
        0.1f64..2.0,
        -1.0f64..1.0,
    )
        .prop_map(|(nx, ny, nz, hx, hy, hz, o)| {
            Grid::new([nx, ny, nz], [hx, hy, hz], [o, -o, 0.5 * o]).unwrap()
        })
}

/// A position in the box: uniform, or snapped to a face/edge/corner lattice.
fn position_in(grid: &Grid, u: [f64; 3], snap: [bool; 3], lattice: [u32; 3]) -> DVec3 {
    let o = grid.origin();
    let h = grid.spacing();
    let n = grid.cells();
    let mut p = [0.0; 3];
    for a in 0..3 {
        p[a] = if snap[a] {
            // exactly on a face plane (0..=n) or a cell centre plane
            let m = lattice[a] as usize % (2 * n[a] + 1);
            o[a] + 0.5 * m as f64 * h[a]
        } else {
            o[a] + u[a] * n[a] as f64 * h[a]
        };
    }
    DVec3::from_array(p)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn partition_of_unity_nonnegative_compact(grid in grid_strategy(),
        u in prop::array::uniform3(0.0f64..=1.0), snap in prop::array::uniform3(any::<bool>()),
        lattice in prop::array::uniform3(0u32..100)) {
        let interp = Interpolator::new(&grid);
        let p = position_in(&grid, u, snap, lattice);
        let st = interp.stencil(p);
        for set in OperatorSet::ALL {
            let d = set.dims(&grid);
            let mut sum = 0.0;
            let mut count = 0;
            for (n, w) in interp.nodes(set, &st) {
                prop_assert!((0.0..=1.0 + 1e-15).contains(&w), "weight {w}");
                prop_assert!(n < d[0] * d[1] * d[2]);
                // compact: every node within one node spacing of the parcel
                let ijk = [n % d[0], (n / d[0]) % d[1], n / (d[0] * d[1])];
                for a in Axis::ALL {
                    let i = ijk[a.index()];
                    let x = match set {
                        OperatorSet::Face(f) if f == a => grid.face_coordinate(a, i),
                        _ => grid.centre_coordinate(a, i),
                    };
                    let dist = (x - p.to_array()[a.index()]).abs();
                    prop_assert!(w == 0.0 || dist <= grid.h(a) * (1.0 + 1e-12), "node too far: {dist}");
                }
                sum += w;
                count += 1;
            }
            prop_assert_eq!(count, 8);
            prop_assert!((sum - 1.0).abs() < 1e-14, "{:?}: Σ S = {}", set, sum);
        }
    }

    #[test]
    fn linear_fields_reproduced_away_from_walls(grid in grid_strategy(),
        u in prop::array::uniform3(0.0f64..=1.0), coef in prop::array::uniform4(-3.0f64..3.0)) {
        let interp = Interpolator::new(&grid);
        let o = grid.origin();
        let h = grid.spacing();
        let n = grid.cells();
        for set in OperatorSet::ALL {
            // Keep the parcel where every centre-kind axis has two real nodes.
            let mut p = [0.0; 3];
            let mut ok = true;
            for a in 0..3 {
                let face_axis = matches!(set, OperatorSet::Face(f) if f.index() == a);
                if face_axis {
                    p[a] = o[a] + u[a] * n[a] as f64 * h[a];
                } else {
                    if n[a] < 2 { ok = false; }
                    p[a] = o[a] + (0.5 + u[a] * (n[a] as f64 - 1.0)) * h[a];
                }
            }
            if !ok { continue; }
            let f = |x: [f64; 3]| coef[0] + coef[1] * x[0] + coef[2] * x[1] + coef[3] * x[2];
            let d = set.dims(&grid);
            let mut field = vec![0.0; d[0] * d[1] * d[2]];
            for (m, v) in field.iter_mut().enumerate() {
                let ijk = [m % d[0], (m / d[0]) % d[1], m / (d[0] * d[1])];
                let x = [0, 1, 2].map(|a| match set {
                    OperatorSet::Face(fa) if fa.index() == a => grid.face_coordinate(Axis::ALL[a], ijk[a]),
                    _ => grid.centre_coordinate(Axis::ALL[a], ijk[a]),
                });
                *v = f(x);
            }
            let st = interp.stencil(DVec3::from_array(p));
            let got = gather(&interp, set, &st, &field);
            let scale = 1.0 + coef.iter().map(|c| c.abs()).sum::<f64>() * 10.0;
            prop_assert!((got - f(p)).abs() < 1e-12 * scale, "{:?}: {} vs {}", set, got, f(p));
        }
    }

    #[test]
    fn scatter_conserves_volume_globally(grid in grid_strategy(),
        parcels in prop::collection::vec((prop::array::uniform3(0.0f64..=1.0), prop::array::uniform3(any::<bool>()),
                                          prop::array::uniform3(0u32..100), 1e-6f64..1.0), 1..60)) {
        let interp = Interpolator::new(&grid);
        let omega = grid.cell_volume();
        for set in OperatorSet::ALL {
            let d = set.dims(&grid);
            let mut theta = vec![0.0; d[0] * d[1] * d[2]];
            let mut total = 0.0;
            for (u, snap, lat, volume) in &parcels {
                let st = interp.stencil(position_in(&grid, *u, *snap, *lat));
                scatter(&interp, set, &st, &mut theta, volume / omega);
                total += volume;
            }
            let mapped: f64 = theta.iter().sum::<f64>() * omega;
            prop_assert!((mapped - total).abs() <= 1e-13 * total, "{:?}: {} vs {}", set, mapped, total);
            prop_assert!(theta.iter().all(|t| *t >= 0.0));
        }
    }
}

#[test]
fn uniform_parcels_map_to_uniform_cell_fraction_up_to_the_walls() {
    // A regular lattice of parcels, 4 per cell per axis: every cell, wall
    // cells included, must get the same θp (the clamped half-cell operator
    // integrates to the cell volume).
    let grid = Grid::new([5, 3, 4], [0.2, 0.3, 0.25], [0.0; 3]).unwrap();
    let interp = Interpolator::new(&grid);
    let m = 4;
    let volume = 1e-3;
    let mut theta = vec![0.0; grid.cell_count()];
    let n = grid.cells();
    let h = grid.spacing();
    for k in 0..n[2] * m {
        for j in 0..n[1] * m {
            for i in 0..n[0] * m {
                let p = DVec3::new(
                    (i as f64 + 0.5) * h[0] / m as f64,
                    (j as f64 + 0.5) * h[1] / m as f64,
                    (k as f64 + 0.5) * h[2] / m as f64,
                );
                let st = interp.stencil(p);
                scatter(
                    &interp,
                    OperatorSet::Cell,
                    &st,
                    &mut theta,
                    volume / grid.cell_volume(),
                );
            }
        }
    }
    let expect = (m * m * m) as f64 * volume / grid.cell_volume();
    for t in &theta {
        assert!((t - expect).abs() < 1e-12 * expect, "{t} vs {expect}");
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    /// `scatter` and `gather` work on rows of two x-neighbours at once; they
    /// must give bit for bit what the node-by-node definition (Eqs. 17 and
    /// 20 over [`mppic_interp::for_each_node`]) gives, on every set, on
    /// one-cell axes (where the row is one node), on faces, in the wall half
    /// cells and for positions outside the box.
    #[test]
    fn paired_rows_match_the_node_by_node_definition(grid in grid_strategy(),
        u in prop::array::uniform3(-0.2f64..=1.2), snap in prop::array::uniform3(any::<bool>()),
        lattice in prop::array::uniform3(0u32..100), value in -3.0f64..3.0) {
        let interp = Interpolator::new(&grid);
        let p = position_in(&grid, u, snap, lattice);
        let st = interp.stencil(p);
        for set in OperatorSet::ALL {
            let d = set.dims(&grid);
            let len = d[0] * d[1] * d[2];
            let field: Vec<f64> = (0..len).map(|i| 0.3 + 0.17 * (i % 11) as f64 - 0.01 * i as f64).collect();
            let mut by_rows = field.clone();
            scatter(&interp, set, &st, &mut by_rows, value);
            let mut by_nodes = field.clone();
            mppic_interp::for_each_node(&interp, set, &st, |n, w| by_nodes[n] += w * value);
            for (a, b) in by_rows.iter().zip(&by_nodes) {
                prop_assert_eq!(a.to_bits(), b.to_bits(), "{:?}: scatter {} against {}", set, a, b);
            }
            let [sx, sy, sz] = st.axes(set);
            let (nx, nxy) = (d[0], d[0] * d[1]);
            let row = |ky: u32, kz: u32| {
                let base = ky as usize * nx + kz as usize * nxy;
                sx.w_lo * field[base + sx.lo as usize] + sx.w_hi * field[base + sx.hi as usize]
            };
            let by_definition = sz.w_lo * (sy.w_lo * row(sy.lo, sz.lo) + sy.w_hi * row(sy.hi, sz.lo))
                + sz.w_hi * (sy.w_lo * row(sy.lo, sz.hi) + sy.w_hi * row(sy.hi, sz.hi));
            let gathered = gather(&interp, set, &st, &field);
            prop_assert_eq!(gathered.to_bits(), by_definition.to_bits(), "{:?}: gather", set);
            // Several fields through one stencil: each as gathered alone.
            let other: Vec<f64> = field.iter().map(|v| 1.0 / (1.5 + v.abs())).collect();
            let [first, second] = gather_many(&interp, set, &st, [&field, &other]);
            prop_assert_eq!(first.to_bits(), gathered.to_bits(), "{:?}: gather_many", set);
            let alone = gather(&interp, set, &st, &other);
            prop_assert_eq!(second.to_bits(), alone.to_bits(), "{:?}: gather_many", set);
        }
    }
}

/// Openings on every side: a circle (open fractions between 0 and 1 on its
/// rim) on the low sides, a rectangle over the lower part of the high sides.
fn layout_with_openings(grid: &Grid) -> mppic_grid::BoundaryLayout {
    use mppic_grid::{BoundaryKind, BoundaryLayout, Patch, PatchRegion, Side};
    let patches = Side::ALL
        .iter()
        .map(|&side| {
            let [a, b] = side.plane_axes().map(|x| x.index());
            let (lo, hi) = (grid.origin(), grid.upper());
            let mid = |i: usize| 0.5 * (lo[i] + hi[i]);
            let region = if side.is_upper() {
                PatchRegion::Rectangle {
                    min: [lo[a], lo[b]],
                    max: [hi[a], mid(b)],
                }
            } else {
                PatchRegion::Circle {
                    centre: [mid(a), mid(b)],
                    radius: 0.4 * (hi[a] - lo[a]).min(hi[b] - lo[b]),
                }
            };
            Patch {
                name: format!("{side:?}"),
                side,
                region,
                kind: BoundaryKind::PressureOpening { pressure: 0.0 },
            }
        })
        .collect();
    BoundaryLayout::new(grid, patches).unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    /// The weighted flux visit, which skips the multipliers on interior
    /// faces, gives every node exactly the top hat times its multiplier.
    #[test]
    fn weighted_flux_nodes_are_hat_times_multiplier(grid in grid_strategy(),
        u in prop::array::uniform3(0.0f64..=1.0), snap in prop::array::uniform3(any::<bool>()),
        lattice in prop::array::uniform3(0u32..100)) {
        let interp = Interpolator::new(&grid);
        let weights = mppic_interp::FluxWeights::new(&grid, &layout_with_openings(&grid));
        let st = interp.stencil(position_in(&grid, u, snap, lattice));
        for axis in Axis::ALL {
            let w = weights.of(axis);
            let mut plain = Vec::new();
            mppic_interp::for_each_flux_node(&interp, axis, &st, |n, hat| plain.push((n, (w[n] * hat).to_bits())));
            let mut weighted = Vec::new();
            mppic_interp::for_each_weighted_flux_node(&interp, axis, &st, &weights, |n, f| weighted.push((n, f.to_bits())));
            prop_assert_eq!(&plain, &weighted);
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    /// `stencil_block` gives every lane the bits of `stencil`, for blocks of
    /// 1 to STENCIL_LANES parcels in the box, on its faces and centres, and
    /// outside it (clamped the same way).
    #[test]
    fn block_stencils_are_single_stencils(grid in grid_strategy(),
        pts in prop::collection::vec((prop::array::uniform3(-0.2f64..=1.2),
            prop::array::uniform3(any::<bool>()), prop::array::uniform3(0u32..100)), 1..=STENCIL_LANES)) {
        let interp = Interpolator::new(&grid);
        let positions: Vec<DVec3> = pts
            .iter()
            .map(|&(u, snap, lattice)| {
                // Outside the unit range: past the walls, not snapped.
                let inside = u.iter().all(|u| (0.0..=1.0).contains(u));
                position_in(&grid, u, if inside { snap } else { [false; 3] }, lattice)
            })
            .collect();
        let mut block = StencilBlock::default();
        interp.stencil_block(&positions, &mut block);
        for (l, p) in positions.iter().enumerate() {
            let (got, want) = (block.lane(l), interp.stencil(*p));
            prop_assert_eq!(got, want);
            let pairs = got.centre.iter().zip(&want.centre).chain(got.face.iter().zip(&want.face));
            for (a, b) in pairs {
                prop_assert_eq!(a.w_lo.to_bits(), b.w_lo.to_bits());
                prop_assert_eq!(a.w_hi.to_bits(), b.w_hi.to_bits());
            }
        }
        // The spare lanes are the last parcel's.
        let last = interp.stencil(positions[positions.len() - 1]);
        for l in positions.len()..STENCIL_LANES {
            prop_assert_eq!(block.lane(l), last);
        }
    }
}
