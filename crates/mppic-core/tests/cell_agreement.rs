//! The particle side's cell lookup (`cell_index_of`, used by the cell sort
//! that colours the scatter, and by contact loads and reactions) must name
//! the same cell as the interpolation's stencil for every position, faces
//! included: a parcel sorted into layer k whose stencil sits in layer k + 1
//! would reach a layer its colour does not own.

use glam::DVec3;
use mppic_grid::Grid;
use mppic_interp::Interpolator;
use mppic_particles::parcels::cell_index_of;
use proptest::prelude::*;

fn grid(cells: [usize; 3], spacing: [f64; 3], origin: [f64; 3]) -> Grid {
    Grid::new(cells, spacing, origin).unwrap()
}

proptest! {
    /// Random positions in and around the box, and positions exactly on
    /// faces (where dividing by h and multiplying by 1/h can round apart).
    #[test]
    fn sort_cell_is_stencil_cell(
        cells in prop::array::uniform3(1usize..50),
        spacing in prop::array::uniform3(1e-4f64..0.5),
        origin in prop::array::uniform3(-1.0f64..1.0),
        unit in prop::array::uniform3(-0.2f64..1.2),
        face in prop::array::uniform3(0usize..51),
        on_face in prop::array::uniform3(any::<bool>()),
    ) {
        let g = grid(cells, spacing, origin);
        let interp = Interpolator::new(&g);
        let mut p = [0.0; 3];
        for a in 0..3 {
            p[a] = if on_face[a] {
                origin[a] + face[a].min(cells[a]) as f64 * spacing[a]
            } else {
                origin[a] + unit[a] * cells[a] as f64 * spacing[a]
            };
        }
        let p = DVec3::from_array(p);
        prop_assert_eq!(cell_index_of(&g, p), interp.cell_index(p), "at {}", p);
    }
}

/// Every face of a grid whose spacing is not a power of two (0.138/15 m,
/// problem C's), one position per face, and non-finite positions.
#[test]
fn faces_of_problem_c_grid_agree() {
    let g = Grid::from_extent([15, 15, 40], [0.138, 0.138, 0.30], [0.0; 3]).unwrap();
    let interp = Interpolator::new(&g);
    let h = g.spacing();
    for k in 0..=40 {
        for i in 0..=15 {
            let p = DVec3::new(i as f64 * h[0], 0.5 * h[1], k as f64 * h[2]);
            assert_eq!(cell_index_of(&g, p), interp.cell_index(p), "at {p}");
        }
    }
    for p in [
        DVec3::NAN,
        DVec3::new(f64::INFINITY, 0.01, f64::NEG_INFINITY),
        DVec3::splat(-1e300),
    ] {
        assert_eq!(cell_index_of(&g, p), interp.cell_index(p), "at {p}");
    }
}
