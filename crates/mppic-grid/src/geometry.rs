//! Grid geometry: cell counts, spacing, origin, node positions.

use glam::DVec3;
use serde::{Deserialize, Serialize};

/// A Cartesian axis. `X = 0`, `Y = 1`, `Z = 2` when used as an index.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Axis {
    /// The x axis.
    X,
    /// The y axis.
    Y,
    /// The z axis.
    Z,
}

impl Axis {
    /// All three axes in order.
    pub const ALL: [Axis; 3] = [Axis::X, Axis::Y, Axis::Z];

    /// The axis as an array index (0, 1, 2).
    #[inline]
    pub const fn index(self) -> usize {
        self as usize
    }

    /// The two other axes, in increasing order.
    #[inline]
    pub const fn others(self) -> [Axis; 2] {
        match self {
            Axis::X => [Axis::Y, Axis::Z],
            Axis::Y => [Axis::X, Axis::Z],
            Axis::Z => [Axis::X, Axis::Y],
        }
    }

    /// Lower-case name, for messages.
    pub const fn name(self) -> &'static str {
        match self {
            Axis::X => "x",
            Axis::Y => "y",
            Axis::Z => "z",
        }
    }
}

/// Why a grid could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GridError {
    /// A cell count was zero.
    #[error("the number of cells along {axis} must be at least 1 (got 0)")]
    ZeroCells {
        /// The offending axis name.
        axis: &'static str,
    },
    /// A cell size was not a positive finite number.
    #[error("the cell size along {axis} must be positive and finite (got {value})")]
    BadSpacing {
        /// The offending axis name.
        axis: &'static str,
        /// The value given.
        value: f64,
    },
    /// The origin was not finite.
    #[error("the grid origin must be finite (got {value:?})")]
    BadOrigin {
        /// The value given.
        value: [f64; 3],
    },
    /// Too many nodes for 32-bit node indices.
    #[error("{nodes} nodes exceed the supported maximum of {max}")]
    TooLarge {
        /// Nodes requested (largest face set).
        nodes: usize,
        /// The maximum supported.
        max: usize,
    },
}

/// A uniform Cartesian block of `cells[0] × cells[1] × cells[2]` cells.
///
/// Cell `(i, j, k)` spans `origin + [i, i+1)·dx` etc. Cell centres are at
/// `origin + (i + ½)·dx`; x-faces at `origin + i·dx`, `i = 0..=nx`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "GridParts", into = "GridParts")]
pub struct Grid {
    cells: [usize; 3],
    spacing: [f64; 3],
    origin: [f64; 3],
    /// 1/spacing (1/m), so that locating a position multiplies instead of
    /// dividing; derived, never serialised.
    inverse_spacing: [f64; 3],
}

/// What a [`Grid`] is serialised as; deserialising goes through
/// [`Grid::new`], so a stored grid is validated like a built one.
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct GridParts {
    cells: [usize; 3],
    spacing: [f64; 3],
    origin: [f64; 3],
}

impl TryFrom<GridParts> for Grid {
    type Error = GridError;
    fn try_from(p: GridParts) -> Result<Self, GridError> {
        Grid::new(p.cells, p.spacing, p.origin)
    }
}

impl From<Grid> for GridParts {
    fn from(g: Grid) -> Self {
        GridParts {
            cells: g.cells,
            spacing: g.spacing,
            origin: g.origin,
        }
    }
}

impl Grid {
    /// The largest node count of any location (keeps indices in `u32`).
    pub const MAX_NODES: usize = u32::MAX as usize;

    /// A grid with the given cell counts, cell sizes (m) and origin (m).
    pub fn new(cells: [usize; 3], spacing: [f64; 3], origin: [f64; 3]) -> Result<Self, GridError> {
        for axis in Axis::ALL {
            let a = axis.index();
            if cells[a] == 0 {
                return Err(GridError::ZeroCells { axis: axis.name() });
            }
            if !(spacing[a].is_finite() && spacing[a] > 0.0) {
                return Err(GridError::BadSpacing {
                    axis: axis.name(),
                    value: spacing[a],
                });
            }
        }
        if origin.iter().any(|o| !o.is_finite()) {
            return Err(GridError::BadOrigin { value: origin });
        }
        let nodes = (0..3)
            .map(|a| {
                let mut c = cells;
                c[a] += 1;
                c.iter().product::<usize>()
            })
            .max()
            .unwrap_or(0);
        if nodes > Self::MAX_NODES {
            return Err(GridError::TooLarge {
                nodes,
                max: Self::MAX_NODES,
            });
        }
        Ok(Self {
            cells,
            spacing,
            origin,
            inverse_spacing: spacing.map(|h| 1.0 / h),
        })
    }

    /// A grid covering the box `[origin, origin + extent]` with `cells` cells.
    pub fn from_extent(
        cells: [usize; 3],
        extent: [f64; 3],
        origin: [f64; 3],
    ) -> Result<Self, GridError> {
        let mut spacing = [0.0; 3];
        for a in 0..3 {
            spacing[a] = if cells[a] == 0 {
                f64::NAN
            } else {
                extent[a] / cells[a] as f64
            };
        }
        if let Some(a) = (0..3).find(|&a| cells[a] == 0) {
            return Err(GridError::ZeroCells {
                axis: Axis::ALL[a].name(),
            });
        }
        Self::new(cells, spacing, origin)
    }

    /// Cell counts `[nx, ny, nz]`.
    #[inline]
    pub fn cells(&self) -> [usize; 3] {
        self.cells
    }

    /// Cell count along one axis.
    #[inline]
    pub fn n(&self, axis: Axis) -> usize {
        self.cells[axis.index()]
    }

    /// Total number of cells.
    #[inline]
    pub fn cell_count(&self) -> usize {
        self.cells.iter().product()
    }

    /// Cell sizes `[dx, dy, dz]` (m).
    #[inline]
    pub fn spacing(&self) -> [f64; 3] {
        self.spacing
    }

    /// 1/spacing per axis (1/m), the factor that takes a distance to cell
    /// units (the same value the interpolation's axis maps hold).
    #[inline]
    pub fn inverse_spacing(&self) -> [f64; 3] {
        self.inverse_spacing
    }

    /// Cell size along one axis (m).
    #[inline]
    pub fn h(&self, axis: Axis) -> f64 {
        self.spacing[axis.index()]
    }

    /// The lower corner of the block (m).
    #[inline]
    pub fn origin(&self) -> [f64; 3] {
        self.origin
    }

    /// The upper corner of the block (m).
    #[inline]
    pub fn upper(&self) -> [f64; 3] {
        let mut u = self.origin;
        for (a, value) in u.iter_mut().enumerate() {
            *value += self.spacing[a] * self.cells[a] as f64;
        }
        u
    }

    /// The size of the block (m).
    pub fn extent(&self) -> [f64; 3] {
        let mut e = [0.0; 3];
        for (a, value) in e.iter_mut().enumerate() {
            *value = self.spacing[a] * self.cells[a] as f64;
        }
        e
    }

    /// Volume of one cell (m³).
    #[inline]
    pub fn cell_volume(&self) -> f64 {
        self.spacing[0] * self.spacing[1] * self.spacing[2]
    }

    /// Area of one face normal to `axis` (m²).
    #[inline]
    pub fn face_area(&self, axis: Axis) -> f64 {
        let [b, c] = axis.others();
        self.spacing[b.index()] * self.spacing[c.index()]
    }

    /// Linear index of cell `(i, j, k)`.
    #[inline]
    pub fn cell_index(&self, i: usize, j: usize, k: usize) -> usize {
        i + self.cells[0] * (j + self.cells[1] * k)
    }

    /// `(i, j, k)` of a linear cell index.
    #[inline]
    pub fn cell_ijk(&self, index: usize) -> [usize; 3] {
        let nx = self.cells[0];
        let ny = self.cells[1];
        [index % nx, (index / nx) % ny, index / (nx * ny)]
    }

    /// The linear index of the cell next to `[i, j, k]` along `axis`, on
    /// its upper side when `upper`, else its lower side; `None` past the box.
    #[inline]
    pub fn neighbour(&self, ijk: [usize; 3], axis: Axis, upper: bool) -> Option<usize> {
        let a = axis.index();
        let mut ijk = ijk;
        ijk[a] = if upper {
            Some(ijk[a] + 1).filter(|&i| i < self.cells[a])?
        } else {
            ijk[a].checked_sub(1)?
        };
        Some(self.cell_index(ijk[0], ijk[1], ijk[2]))
    }

    /// Centre of cell `(i, j, k)` (m).
    #[inline]
    pub fn cell_centre(&self, i: usize, j: usize, k: usize) -> DVec3 {
        DVec3::new(
            self.origin[0] + (i as f64 + 0.5) * self.spacing[0],
            self.origin[1] + (j as f64 + 0.5) * self.spacing[1],
            self.origin[2] + (k as f64 + 0.5) * self.spacing[2],
        )
    }

    /// Position along `axis` of cell-centre node `i` (m).
    #[inline]
    pub fn centre_coordinate(&self, axis: Axis, i: usize) -> f64 {
        let a = axis.index();
        self.origin[a] + (i as f64 + 0.5) * self.spacing[a]
    }

    /// Position along `axis` of face node `i` (m), `i = 0..=n`.
    #[inline]
    pub fn face_coordinate(&self, axis: Axis, i: usize) -> f64 {
        let a = axis.index();
        self.origin[a] + i as f64 * self.spacing[a]
    }

    /// The cell containing `p`, or `None` when `p` is outside the closed box.
    /// A point on the upper boundary belongs to the last cell.
    pub fn cell_of(&self, p: DVec3) -> Option<[usize; 3]> {
        let mut ijk = [0usize; 3];
        let pa = p.to_array();
        for a in 0..3 {
            let s = (pa[a] - self.origin[a]) / self.spacing[a];
            if !(s >= 0.0 && s <= self.cells[a] as f64) {
                return None;
            }
            ijk[a] = (s as usize).min(self.cells[a] - 1);
        }
        Some(ijk)
    }

    /// Whether `p` lies in the closed box.
    pub fn contains(&self, p: DVec3) -> bool {
        self.cell_of(p).is_some()
    }
}
