//! Grid geometry against hand-computed values.
use glam::DVec3;
use mppic_grid::{Axis, Grid, GridError};

#[test]
fn problem_c_grid_geometry() {
    let grid = Grid::from_extent([15, 15, 40], [0.138, 0.138, 0.30], [0.0; 3]).unwrap();
    assert!((grid.h(Axis::Z) - 0.0075).abs() < 1e-15);
    assert!((grid.cell_volume() - 0.0092 * 0.0092 * 0.0075).abs() < 1e-18);
    assert!((grid.face_area(Axis::Z) - 0.0092 * 0.0092).abs() < 1e-18);
    assert_eq!(grid.cell_count(), 9000);
    assert_eq!(
        grid.cell_of(DVec3::new(0.138, 0.138, 0.30)),
        Some([14, 14, 39])
    );
    assert_eq!(grid.cell_of(DVec3::new(0.0, 0.0, 0.0)), Some([0, 0, 0]));
    assert_eq!(grid.cell_of(DVec3::new(-1e-12, 0.0, 0.0)), None);
    let c = grid.cell_centre(1, 2, 3);
    assert!((c - DVec3::new(1.5 * 0.0092, 2.5 * 0.0092, 3.5 * 0.0075)).length() < 1e-15);
}

#[test]
fn bad_grids_name_the_axis() {
    assert_eq!(
        Grid::new([1, 0, 1], [1.0; 3], [0.0; 3]).unwrap_err(),
        GridError::ZeroCells { axis: "y" }
    );
    let err = Grid::new([1, 1, 1], [1.0, 1.0, -2.0], [0.0; 3]).unwrap_err();
    assert!(err.to_string().contains("along z"), "{err}");
}

#[test]
fn neighbours_stop_at_the_box() {
    let g = Grid::new([3, 4, 5], [1.0; 3], [0.0; 3]).unwrap();
    assert_eq!(
        g.neighbour([1, 2, 3], Axis::X, true),
        Some(g.cell_index(2, 2, 3))
    );
    assert_eq!(
        g.neighbour([1, 2, 3], Axis::Z, false),
        Some(g.cell_index(1, 2, 2))
    );
    assert_eq!(g.neighbour([2, 0, 0], Axis::X, true), None);
    assert_eq!(g.neighbour([2, 0, 0], Axis::Y, false), None);
    assert_eq!(g.neighbour([0, 3, 4], Axis::Z, true), None);
}

/// A grid written out and read back is the same grid, with the derived
/// 1/spacing rebuilt; a stored grid with a bad spacing is refused on
/// reading, as `Grid::new` refuses it.
#[test]
fn serialised_grid_round_trips_and_is_validated_on_reading() {
    let grid = Grid::from_extent([15, 15, 40], [0.138, 0.138, 0.30], [0.0, 0.0, -0.1]).unwrap();
    let text = ron::to_string(&grid).unwrap();
    assert!(
        !text.contains("inverse"),
        "derived data is not stored: {text}"
    );
    let back: Grid = ron::from_str(&text).unwrap();
    assert_eq!(back, grid);
    assert_eq!(back.inverse_spacing(), grid.spacing().map(|h| 1.0 / h));
    let bad = "(cells: (2, 2, 2), spacing: (0.1, -0.1, 0.1), origin: (0.0, 0.0, 0.0))";
    let err = ron::from_str::<Grid>(bad).unwrap_err().to_string();
    assert!(err.contains("cell size along y"), "{err}");
}
