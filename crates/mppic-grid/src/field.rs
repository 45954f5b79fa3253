//! Fields whose grid location is part of their type.
//!
//! A [`Field<L>`] stores one `f64` per node of location `L`: cell centres
//! ([`Cell`]) or the faces normal to one axis ([`XFace`], [`YFace`],
//! [`ZFace`]). Storage is linear with x fastest; [`Field::strides`] gives the
//! linear steps along x, y and z.

use std::marker::PhantomData;
use std::ops::{Index, IndexMut};

use crate::geometry::{Axis, Grid};

/// A grid location: which nodes a field lives on.
pub trait Location: Copy + Send + Sync + 'static {
    /// Short name for messages and output (`"cell"`, `"x-face"`, …).
    const NAME: &'static str;
    /// The face axis, or `None` for cell centres.
    const FACE_AXIS: Option<Axis>;

    /// Node counts along x, y, z for this location on `grid`.
    #[inline]
    fn dims(grid: &Grid) -> [usize; 3] {
        let mut d = grid.cells();
        if let Some(axis) = Self::FACE_AXIS {
            d[axis.index()] += 1;
        }
        d
    }
}

/// Cell centres: scalars (θp, p, τ).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Cell;
/// Faces normal to x: the x-momentum nodes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct XFace;
/// Faces normal to y: the y-momentum nodes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct YFace;
/// Faces normal to z: the z-momentum nodes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ZFace;

impl Location for Cell {
    const NAME: &'static str = "cell";
    const FACE_AXIS: Option<Axis> = None;
}
impl Location for XFace {
    const NAME: &'static str = "x-face";
    const FACE_AXIS: Option<Axis> = Some(Axis::X);
}
impl Location for YFace {
    const NAME: &'static str = "y-face";
    const FACE_AXIS: Option<Axis> = Some(Axis::Y);
}
impl Location for ZFace {
    const NAME: &'static str = "z-face";
    const FACE_AXIS: Option<Axis> = Some(Axis::Z);
}

/// One `f64` per node of location `L`.
#[derive(Debug, Clone, PartialEq)]
pub struct Field<L: Location> {
    dims: [usize; 3],
    values: Vec<f64>,
    location: PhantomData<L>,
}

/// A scalar at cell centres.
pub type CellField = Field<Cell>;
/// A value on x-faces.
pub type XFaceField = Field<XFace>;
/// A value on y-faces.
pub type YFaceField = Field<YFace>;
/// A value on z-faces.
pub type ZFaceField = Field<ZFace>;

impl<L: Location> Field<L> {
    /// A field of zeros on `grid`.
    pub fn zeros(grid: &Grid) -> Self {
        Self::filled(grid, 0.0)
    }

    /// A field with every node set to `value`.
    pub fn filled(grid: &Grid, value: f64) -> Self {
        let dims = L::dims(grid);
        Self {
            dims,
            values: vec![value; dims.iter().product()],
            location: PhantomData,
        }
    }

    /// A field whose node `(i, j, k)` holds `f(i, j, k)`.
    pub fn from_fn(grid: &Grid, mut f: impl FnMut(usize, usize, usize) -> f64) -> Self {
        let dims = L::dims(grid);
        let mut values = Vec::with_capacity(dims.iter().product());
        for k in 0..dims[2] {
            for j in 0..dims[1] {
                for i in 0..dims[0] {
                    values.push(f(i, j, k));
                }
            }
        }
        Self {
            dims,
            values,
            location: PhantomData,
        }
    }

    /// Node counts along x, y, z.
    #[inline]
    pub fn dims(&self) -> [usize; 3] {
        self.dims
    }

    /// Linear steps along x, y, z: `[1, nx, nx·ny]`.
    #[inline]
    pub fn strides(&self) -> [usize; 3] {
        [1, self.dims[0], self.dims[0] * self.dims[1]]
    }

    /// Number of nodes.
    #[inline]
    pub fn len(&self) -> usize {
        self.values.len()
    }

    /// Whether the field has no nodes (never, on a valid grid).
    #[inline]
    pub fn is_empty(&self) -> bool {
        self.values.is_empty()
    }

    /// Linear index of node `(i, j, k)`.
    #[inline]
    pub fn index_of(&self, i: usize, j: usize, k: usize) -> usize {
        debug_assert!(i < self.dims[0] && j < self.dims[1] && k < self.dims[2]);
        i + self.dims[0] * (j + self.dims[1] * k)
    }

    /// `(i, j, k)` of a linear node index.
    #[inline]
    pub fn ijk_of(&self, index: usize) -> [usize; 3] {
        [
            index % self.dims[0],
            (index / self.dims[0]) % self.dims[1],
            index / (self.dims[0] * self.dims[1]),
        ]
    }

    /// Value at node `(i, j, k)`.
    #[inline]
    pub fn at(&self, i: usize, j: usize, k: usize) -> f64 {
        self.values[self.index_of(i, j, k)]
    }

    /// Mutable value at node `(i, j, k)`.
    #[inline]
    pub fn at_mut(&mut self, i: usize, j: usize, k: usize) -> &mut f64 {
        let index = self.index_of(i, j, k);
        &mut self.values[index]
    }

    /// The values, x fastest.
    #[inline]
    pub fn as_slice(&self) -> &[f64] {
        &self.values
    }

    /// The values, mutable, x fastest.
    #[inline]
    pub fn as_mut_slice(&mut self) -> &mut [f64] {
        &mut self.values
    }

    /// Set every node to `value` (keeps the allocation).
    pub fn fill(&mut self, value: f64) {
        self.values.fill(value);
    }

    /// Copy the values of `other` (same location and dims) into `self`.
    pub fn copy_from(&mut self, other: &Self) {
        assert_eq!(self.dims, other.dims, "fields on different grids");
        self.values.copy_from_slice(&other.values);
    }

    /// Largest value (NaN-propagating: a NaN anywhere gives NaN).
    pub fn max(&self) -> f64 {
        self.values.iter().fold(f64::NEG_INFINITY, |m, &v| {
            if v.is_nan() || m.is_nan() {
                f64::NAN
            } else {
                m.max(v)
            }
        })
    }

    /// Smallest value (NaN-propagating).
    pub fn min(&self) -> f64 {
        self.values.iter().fold(f64::INFINITY, |m, &v| {
            if v.is_nan() || m.is_nan() {
                f64::NAN
            } else {
                m.min(v)
            }
        })
    }

    /// Sum of all values.
    pub fn sum(&self) -> f64 {
        self.values.iter().sum()
    }

    /// The first node holding a non-finite value, as `(i, j, k)`.
    pub fn first_non_finite(&self) -> Option<[usize; 3]> {
        first_non_finite(&self.values).map(|index| self.ijk_of(index))
    }
}

/// Values tested for finiteness at a time by [`first_non_finite`].
const FINITE_BLOCK: usize = 512;

/// The index of the first value of `values` that is NaN or infinite.
///
/// Blocks of values are tested whole, with no early exit inside a block, so
/// that the test compiles to vector instructions (a search that stops at
/// the first bad value runs one value at a time); only a block that holds a
/// bad value is searched value by value. Per-step checks run this over
/// every field and coupling sum (2.75 million values on problem B).
pub fn first_non_finite(values: &[f64]) -> Option<usize> {
    let bad = |block: &[f64]| block.iter().fold(false, |bad, v| bad | !v.is_finite());
    let block = values.chunks(FINITE_BLOCK).position(bad)?;
    let start = block * FINITE_BLOCK;
    values[start..]
        .iter()
        .position(|v| !v.is_finite())
        .map(|i| start + i)
}

impl<L: Location> Index<usize> for Field<L> {
    type Output = f64;
    #[inline]
    fn index(&self, index: usize) -> &f64 {
        &self.values[index]
    }
}

impl<L: Location> IndexMut<usize> for Field<L> {
    #[inline]
    fn index_mut(&mut self, index: usize) -> &mut f64 {
        &mut self.values[index]
    }
}

/// One value per face of each of the three face sets: a staggered vector
/// (velocity, pressure gradient, momentum sums).
#[derive(Debug, Clone, PartialEq)]
pub struct FaceFields {
    /// The x-component on x-faces.
    pub x: XFaceField,
    /// The y-component on y-faces.
    pub y: YFaceField,
    /// The z-component on z-faces.
    pub z: ZFaceField,
}

impl FaceFields {
    /// Zeros on every face set.
    pub fn zeros(grid: &Grid) -> Self {
        Self {
            x: XFaceField::zeros(grid),
            y: YFaceField::zeros(grid),
            z: ZFaceField::zeros(grid),
        }
    }

    /// The values of the face set normal to `axis`, with its dims.
    #[inline]
    pub fn component(&self, axis: Axis) -> (&[f64], [usize; 3]) {
        match axis {
            Axis::X => (self.x.as_slice(), self.x.dims()),
            Axis::Y => (self.y.as_slice(), self.y.dims()),
            Axis::Z => (self.z.as_slice(), self.z.dims()),
        }
    }

    /// The mutable values of the face set normal to `axis`, with its dims.
    #[inline]
    pub fn component_mut(&mut self, axis: Axis) -> (&mut [f64], [usize; 3]) {
        match axis {
            Axis::X => {
                let d = self.x.dims();
                (self.x.as_mut_slice(), d)
            }
            Axis::Y => {
                let d = self.y.dims();
                (self.y.as_mut_slice(), d)
            }
            Axis::Z => {
                let d = self.z.dims();
                (self.z.as_mut_slice(), d)
            }
        }
    }

    /// Set every face of every set to `value`.
    pub fn fill(&mut self, value: f64) {
        self.x.fill(value);
        self.y.fill(value);
        self.z.fill(value);
    }

    /// Copy all three sets from `other`.
    pub fn copy_from(&mut self, other: &Self) {
        self.x.copy_from(&other.x);
        self.y.copy_from(&other.y);
        self.z.copy_from(&other.z);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dims_follow_location() {
        let grid = Grid::new([3, 4, 5], [1.0; 3], [0.0; 3]).unwrap();
        assert_eq!(CellField::zeros(&grid).dims(), [3, 4, 5]);
        assert_eq!(XFaceField::zeros(&grid).dims(), [4, 4, 5]);
        assert_eq!(YFaceField::zeros(&grid).dims(), [3, 5, 5]);
        assert_eq!(ZFaceField::zeros(&grid).dims(), [3, 4, 6]);
    }

    #[test]
    fn index_round_trip_and_strides() {
        let grid = Grid::new([3, 4, 5], [1.0; 3], [0.0; 3]).unwrap();
        let f = YFaceField::from_fn(&grid, |i, j, k| (i + 10 * j + 100 * k) as f64);
        let s = f.strides();
        for k in 0..5 {
            for j in 0..5 {
                for i in 0..3 {
                    let n = f.index_of(i, j, k);
                    assert_eq!(f.ijk_of(n), [i, j, k]);
                    assert_eq!(f[n], (i + 10 * j + 100 * k) as f64);
                    assert_eq!(n, i * s[0] + j * s[1] + k * s[2]);
                }
            }
        }
    }

    #[test]
    fn non_finite_is_found_and_max_propagates_nan() {
        let grid = Grid::new([2, 2, 2], [1.0; 3], [0.0; 3]).unwrap();
        let mut f = CellField::filled(&grid, 1.0);
        assert_eq!(f.first_non_finite(), None);
        *f.at_mut(1, 0, 1) = f64::NAN;
        assert_eq!(f.first_non_finite(), Some([1, 0, 1]));
        assert!(f.max().is_nan());
    }

    /// The blocked search names the first bad value wherever it lies
    /// (first, last, either side of a block's edge, in a short last block),
    /// whichever kind it is, with later bad values after it; and none in a
    /// finite or an empty slice.
    #[test]
    fn first_non_finite_is_the_first_bad_value() {
        assert_eq!(first_non_finite(&[]), None);
        for len in [1, 7, FINITE_BLOCK, FINITE_BLOCK + 1, 3 * FINITE_BLOCK + 5] {
            let finite: Vec<f64> = (0..len).map(|i| i as f64 * 0.5 - 3.0).collect();
            assert_eq!(first_non_finite(&finite), None, "len {len}");
            let places = [
                0,
                len / 2,
                len - 1,
                FINITE_BLOCK - 1,
                FINITE_BLOCK,
                2 * FINITE_BLOCK + 3,
            ];
            for &at in places.iter().filter(|&&at| at < len) {
                for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
                    let mut v = finite.clone();
                    v[at] = bad;
                    if at + 1 < len {
                        v[len - 1] = f64::NAN;
                    }
                    assert_eq!(first_non_finite(&v), Some(at), "len {len}, at {at}, {bad}");
                }
            }
        }
    }
}
