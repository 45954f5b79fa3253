//! The face-node sums the particles hand the fluid (Eqs. 47–50; see
//! `docs/interfaces.md`), in two layouts that the solver reads alike:
//! [`Coupling`], one field per sum, and [`PackedCoupling`], the sums of a
//! node side by side as a parcel scatter accumulates them.

use mppic_grid::{Axis, Field, Grid, Location, XFace, YFace, ZFace};

use crate::FluidError;

/// The seven sums' names, in [`FaceCoupling`]'s field order, which is also
/// [`PackedCoupling`]'s order within a node (the four hat sums, then the
/// three flux sums); errors name a sum by these.
const SUM_NAMES: [&str; 7] = [
    "drag",
    "pressure_volume",
    "source",
    "particle_volume",
    "flux_drag",
    "flux_pressure",
    "flux_explicit",
];

/// The face-node sums of one face set from the particles (integrated over
/// the node's control volume, see `docs/interfaces.md`). All zero = no
/// particles.
#[derive(Debug, Clone, PartialEq)]
pub struct FaceCoupling<L: Location> {
    /// B = Σ S n m D/(1+DΔt) (kg/s): implicit drag, on the diagonal (Eq. 50).
    pub drag: Field<L>,
    /// G = Σ S n V/(1+DΔt) (m³): the part of the particle volume whose
    /// pressure force the fluid does not feel (Eq. 48, fourth term).
    pub pressure_volume: Field<L>,
    /// Σ = Σ S n m D (u + Δt g)/(1+DΔt) (N): explicit source (Eq. 48).
    pub source: Field<L>,
    /// P = Σ S n V (m³): particle volume in the control volume.
    pub particle_volume: Field<L>,
    /// Σ W n V DΔt/(1+DΔt) (m³): particle flux response to u_f.
    pub flux_drag: Field<L>,
    /// Σ W n V Δt/(ρp(1+DΔt)) (m⁶ s/kg): particle flux response to ∇p.
    pub flux_pressure: Field<L>,
    /// Σ W n V (u + Δt g)/(1+DΔt) (m⁴/s): explicit particle flux.
    pub flux_explicit: Field<L>,
}

impl<L: Location> FaceCoupling<L> {
    /// All sums zero (no particles).
    pub fn zeros(grid: &Grid) -> Self {
        Self {
            drag: Field::zeros(grid),
            pressure_volume: Field::zeros(grid),
            source: Field::zeros(grid),
            particle_volume: Field::zeros(grid),
            flux_drag: Field::zeros(grid),
            flux_pressure: Field::zeros(grid),
            flux_explicit: Field::zeros(grid),
        }
    }

    /// Set every sum to zero (keeps the allocations).
    pub fn clear(&mut self) {
        for f in [
            &mut self.drag,
            &mut self.pressure_volume,
            &mut self.source,
            &mut self.particle_volume,
            &mut self.flux_drag,
            &mut self.flux_pressure,
            &mut self.flux_explicit,
        ] {
            f.fill(0.0);
        }
    }

    pub(crate) fn view(&self) -> CouplingView<'_> {
        fn one<L: Location>(f: &Field<L>) -> Strided<'_> {
            Strided::new(f.as_slice(), 0, 1)
        }
        CouplingView {
            drag: one(&self.drag),
            pressure_volume: one(&self.pressure_volume),
            source: one(&self.source),
            particle_volume: one(&self.particle_volume),
            flux_drag: one(&self.flux_drag),
            flux_pressure: one(&self.flux_pressure),
            flux_explicit: one(&self.flux_explicit),
        }
    }

    pub(crate) fn check(&self, name: &'static str, dims: [usize; 3]) -> Result<(), FluidError> {
        let fields = [
            &self.drag,
            &self.pressure_volume,
            &self.source,
            &self.particle_volume,
            &self.flux_drag,
            &self.flux_pressure,
            &self.flux_explicit,
        ];
        for (field, f) in SUM_NAMES.into_iter().zip(fields) {
            if f.dims() != dims {
                return Err(FluidError::Shape {
                    what: name,
                    expected: dims,
                    got: f.dims(),
                });
            }
            if let Some(at) = f.first_non_finite() {
                return Err(FluidError::NonFinite {
                    what: name,
                    field,
                    at,
                });
            }
        }
        Ok(())
    }
}

/// Value `i` of one sum is `data[i · stride]`: a field of its own
/// (stride 1) or one column of node rows ([`PackedCoupling`]).
#[derive(Clone, Copy)]
pub(crate) struct Strided<'a> {
    data: &'a [f64],
    stride: usize,
}

impl<'a> Strided<'a> {
    fn new(values: &'a [f64], column: usize, stride: usize) -> Self {
        Self {
            data: &values[column.min(values.len())..],
            stride,
        }
    }

    /// The sum at node `i`.
    #[inline(always)]
    pub fn at(&self, i: usize) -> f64 {
        self.data[i * self.stride]
    }

    /// The sums at nodes `first..first + len` in order (as many as there
    /// are), without indexing each.
    #[inline(always)]
    pub fn run(&self, first: usize, len: usize) -> impl Iterator<Item = f64> + 'a {
        let data: &'a [f64] = self.data;
        // Node `first + t` at `t · stride` of the run's values, which end at
        // its last node's value: `len` chunks, each led by its node's sum.
        let run = match len {
            0 => &data[..0],
            _ => &data[first * self.stride..(first + len - 1) * self.stride + 1],
        };
        run.chunks(self.stride).map(|c| c[0])
    }
}

/// One face set's seven sums as the solver reads them, whichever layout
/// holds them.
#[derive(Clone, Copy)]
pub(crate) struct CouplingView<'a> {
    pub drag: Strided<'a>,
    pub pressure_volume: Strided<'a>,
    pub source: Strided<'a>,
    pub particle_volume: Strided<'a>,
    pub flux_drag: Strided<'a>,
    pub flux_pressure: Strided<'a>,
    pub flux_explicit: Strided<'a>,
}

/// The particle sums of all three face sets.
#[derive(Debug, Clone, PartialEq)]
pub struct Coupling {
    /// x-face sums.
    pub x: FaceCoupling<XFace>,
    /// y-face sums.
    pub y: FaceCoupling<YFace>,
    /// z-face sums.
    pub z: FaceCoupling<ZFace>,
}

impl Coupling {
    /// No particles.
    pub fn zeros(grid: &Grid) -> Self {
        Self {
            x: FaceCoupling::zeros(grid),
            y: FaceCoupling::zeros(grid),
            z: FaceCoupling::zeros(grid),
        }
    }

    /// Set every sum to zero.
    pub fn clear(&mut self) {
        self.x.clear();
        self.y.clear();
        self.z.clear();
    }
}

/// The sums of [`Coupling`] stored node by node: per face set, the four
/// "hat" sums of a node in one row, B, G, Σ, P (the order of
/// [`FaceCoupling`]'s `drag`, `pressure_volume`, `source`,
/// `particle_volume`), and its three flux sums in another, `flux_drag`,
/// `flux_pressure`, `flux_explicit`. A parcel adds to all seven of a node
/// at once, so a scatter that accumulates this layout touches one cache
/// line per node, and [`crate::FluidSolver::step_packed`] reads it where
/// it lies: no second copy of 21 values per face node (22 MB on problem
/// B's 40 × 40 × 80 grid).
#[derive(Debug, Clone, PartialEq)]
pub struct PackedCoupling {
    dims: [[usize; 3]; 3],
    hat: [Vec<f64>; 3],
    flux: [Vec<f64>; 3],
}

impl PackedCoupling {
    /// Hat sums per node (B, G, Σ, P).
    pub const HAT: usize = 4;
    /// Flux sums per node.
    pub const FLUX: usize = 3;

    /// All sums zero (no particles).
    pub fn zeros(grid: &Grid) -> Self {
        let dims = [XFace::dims(grid), YFace::dims(grid), ZFace::dims(grid)];
        let nodes = |a: usize| dims[a].iter().product::<usize>();
        Self {
            dims,
            hat: std::array::from_fn(|a| vec![0.0; Self::HAT * nodes(a)]),
            flux: std::array::from_fn(|a| vec![0.0; Self::FLUX * nodes(a)]),
        }
    }

    /// Node counts of the face set of `axis`.
    pub fn dims(&self, axis: Axis) -> [usize; 3] {
        self.dims[axis.index()]
    }

    /// Set every sum to zero (keeps the allocations).
    pub fn clear(&mut self) {
        for v in self.hat.iter_mut().chain(self.flux.iter_mut()) {
            v.fill(0.0);
        }
    }

    /// The hat rows of all three face sets, then their flux rows, to
    /// accumulate into: node `n` of set `a` owns `hat[a][4n..4n + 4]` and
    /// `flux[a][3n..3n + 3]`.
    pub fn rows_mut(&mut self) -> ([&mut [f64]; 3], [&mut [f64]; 3]) {
        let [hx, hy, hz] = &mut self.hat;
        let [fx, fy, fz] = &mut self.flux;
        ([hx, hy, hz], [fx, fy, fz])
    }

    /// The hat rows of the face set of `axis` (see [`Self::rows_mut`]).
    pub fn hat(&self, axis: Axis) -> &[f64] {
        &self.hat[axis.index()]
    }

    /// The flux rows of the face set of `axis` (see [`Self::rows_mut`]).
    pub fn flux(&self, axis: Axis) -> &[f64] {
        &self.flux[axis.index()]
    }

    /// The same sums, one field per sum.
    pub fn unpack(&self, grid: &Grid) -> Coupling {
        let mut c = Coupling::zeros(grid);
        unpack_set(&mut c.x, &self.hat[0], &self.flux[0]);
        unpack_set(&mut c.y, &self.hat[1], &self.flux[1]);
        unpack_set(&mut c.z, &self.hat[2], &self.flux[2]);
        c
    }

    pub(crate) fn view(&self, axis: usize) -> CouplingView<'_> {
        let (hat, flux) = (&self.hat[axis], &self.flux[axis]);
        let h = |q| Strided::new(hat, q, Self::HAT);
        let f = |q| Strided::new(flux, q, Self::FLUX);
        CouplingView {
            drag: h(0),
            pressure_volume: h(1),
            source: h(2),
            particle_volume: h(3),
            flux_drag: f(0),
            flux_pressure: f(1),
            flux_explicit: f(2),
        }
    }

    pub(crate) fn check(
        &self,
        axis: usize,
        name: &'static str,
        dims: [usize; 3],
    ) -> Result<(), FluidError> {
        if self.dims[axis] != dims {
            return Err(FluidError::Shape {
                what: name,
                expected: dims,
                got: self.dims[axis],
            });
        }
        let (hat_names, flux_names) = SUM_NAMES.split_at(Self::HAT);
        let rows: [(&[f64], &[&'static str]); 2] =
            [(&self.hat[axis], hat_names), (&self.flux[axis], flux_names)];
        for (values, names) in rows {
            if let Some(j) = mppic_grid::first_non_finite(values) {
                let (node, q) = (j / names.len(), j % names.len());
                let [nx, ny, _] = dims;
                return Err(FluidError::NonFinite {
                    what: name,
                    field: names[q],
                    at: [node % nx, (node / nx) % ny, node / (nx * ny)],
                });
            }
        }
        Ok(())
    }
}

impl From<&Coupling> for PackedCoupling {
    /// The same sums, node by node.
    fn from(c: &Coupling) -> Self {
        fn pack<L: Location>(c: &FaceCoupling<L>) -> (Vec<f64>, Vec<f64>) {
            let n = c.drag.len();
            let mut hat = Vec::with_capacity(PackedCoupling::HAT * n);
            let mut flux = Vec::with_capacity(PackedCoupling::FLUX * n);
            for i in 0..n {
                hat.extend([
                    c.drag[i],
                    c.pressure_volume[i],
                    c.source[i],
                    c.particle_volume[i],
                ]);
                flux.extend([c.flux_drag[i], c.flux_pressure[i], c.flux_explicit[i]]);
            }
            (hat, flux)
        }
        let (hx, fx) = pack(&c.x);
        let (hy, fy) = pack(&c.y);
        let (hz, fz) = pack(&c.z);
        Self {
            dims: [c.x.drag.dims(), c.y.drag.dims(), c.z.drag.dims()],
            hat: [hx, hy, hz],
            flux: [fx, fy, fz],
        }
    }
}

fn unpack_set<L: Location>(c: &mut FaceCoupling<L>, hat: &[f64], flux: &[f64]) {
    for (n, h) in hat.chunks_exact(PackedCoupling::HAT).enumerate() {
        c.drag[n] = h[0];
        c.pressure_volume[n] = h[1];
        c.source[n] = h[2];
        c.particle_volume[n] = h[3];
    }
    for (n, f) in flux.chunks_exact(PackedCoupling::FLUX).enumerate() {
        c.flux_drag[n] = f[0];
        c.flux_pressure[n] = f[1];
        c.flux_explicit[n] = f[2];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A run of a packed column is the column's values node by node, the
    /// last node's included (its row ends past the column's last value).
    #[test]
    fn a_run_reads_what_at_reads() {
        let nodes = 5;
        let values: Vec<f64> = (0..3 * nodes).map(|v| v as f64).collect();
        for column in 0..3 {
            let sums = Strided::new(&values, column, 3);
            for first in 0..nodes {
                for len in 0..=nodes - first {
                    let run: Vec<f64> = sums.run(first, len).collect();
                    let at: Vec<f64> = (first..first + len).map(|i| sums.at(i)).collect();
                    assert_eq!(run, at, "column {column}, nodes {first}+{len}");
                }
            }
        }
    }
}
