//! # mppic-grid
//!
//! The Eulerian side of the multiphase particle-in-cell (MP-PIC) method of
//! Snider (2001, J. Comput. Phys. 170, 523–549): a uniform Cartesian box of
//! `nx × ny × nz` cells with the staggered layout of the paper's Secs. IV–V.
//!
//! - Scalars (volume fraction θ, pressure p, particle stress τ) live at cell
//!   centres: [`CellField`].
//! - The three momentum components live on the faces normal to their axis:
//!   [`XFaceField`], [`YFaceField`], [`ZFaceField`]. The location is part of
//!   the type, so a cell field cannot be passed where a face field is meant.
//! - Every boundary face belongs to a side ([`Side`]) and carries a
//!   [`BoundaryKind`] and an open fraction (overlap area / face area), so a
//!   circular blow tube narrower than a cell is represented honestly
//!   ([`boundary`]).
//!
//! Indexing is linear with `x` fastest: `index = i + nx·(j + ny·k)` for a
//! field whose node counts are `(nx, ny, nz)`; [`Field::strides`] gives the
//! strides so hot loops can step without recomputing indices.
//!
//! The grid is one block. Domain decomposition (MPI) will give each rank a
//! block with its own origin and, later, halo layers; nothing here is global.
//!
//! ```
//! use mppic_grid::{Grid, CellField, XFaceField};
//! let grid = Grid::new([4, 3, 2], [1.0, 0.5, 0.5], [0.0; 3]).unwrap();
//! let theta: CellField = CellField::zeros(&grid);
//! let u: XFaceField = XFaceField::zeros(&grid);
//! assert_eq!(theta.len(), 4 * 3 * 2);
//! assert_eq!(u.len(), 5 * 3 * 2);
//! assert!((grid.cell_volume() - 1.0 * 0.5 * 0.5).abs() < 1e-15);
//! ```

pub mod boundary;
pub mod field;
pub mod geometry;
pub mod overlap;

pub use boundary::{
    BoundaryFace, BoundaryKind, BoundaryLayout, Patch, PatchError, PatchId, PatchRegion, Side,
};
pub use field::{
    first_non_finite, Cell, CellField, FaceFields, Field, Location, XFace, XFaceField, YFace,
    YFaceField, ZFace, ZFaceField,
};
pub use geometry::{Axis, Grid, GridError};
