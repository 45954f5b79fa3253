//! Parcels: clouds of identical particles, stored as named arrays (Sec. IV.A).
//!
//! A parcel κ carries `n_κ` particles of one species, all with the same
//! radius r_κ, velocity u_κ and position x_κ (paper Sec. IV.A). The number
//! `n_κ` and the particle mass are constant in time. The store is a
//! structure of arrays ([`Parcels`]); the `update` benchmark measures it
//! against an array of structures (see the crate docs for the numbers).
//!
//! [`CellSort`] keeps parcels sorted by cell (x fastest, then y, then z, as
//! [`Grid::cell_index`]) with a stable counting sort into reusable scratch,
//! so the parcels of one cell, and of one z-layer of cells, are contiguous.

use std::f64::consts::PI;
use std::ops::Range;

use glam::DVec3;
use mppic_grid::Grid;
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{positive, ParticleError};

/// Volume of one spherical particle of radius `radius` (m → m³):
/// V = 4/3 π r³, the inverse of Eq. (32).
#[inline]
pub fn particle_volume(radius: f64) -> f64 {
    (4.0 / 3.0) * PI * radius * radius * radius
}

/// Radius of a sphere of volume `volume` (m³ → m), Eq. (32):
/// r = (3V / 4π)^(1/3).
#[inline]
pub fn radius_from_volume(volume: f64) -> f64 {
    (3.0 * volume / (4.0 * PI)).cbrt()
}

/// The distribution of particle radii of a species (m).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum RadiusDistribution {
    /// Every particle has the same radius (m).
    Single {
        /// Particle radius (m).
        radius: f64,
    },
    /// A Gaussian in radius truncated to `[min, max]` (m); problem D feeds
    /// 74–180 µm about the mean. Sampled by rejection.
    TruncatedGaussian {
        /// Mean of the untruncated Gaussian (m).
        mean: f64,
        /// Standard deviation of the untruncated Gaussian (m).
        std_dev: f64,
        /// Smallest radius (m).
        min: f64,
        /// Largest radius (m).
        max: f64,
    },
}

/// Rejection tries before a truncated Gaussian falls back to a uniform draw
/// in `[min, max]` (only reached when the window lies far in a tail).
const MAX_REJECTION_TRIES: usize = 1000;

impl RadiusDistribution {
    /// Check the parameters: radii positive and finite, `min < max`,
    /// `std_dev > 0`.
    pub fn validate(&self) -> Result<(), ParticleError> {
        match *self {
            RadiusDistribution::Single { radius } => {
                positive("radius", radius)?;
            }
            RadiusDistribution::TruncatedGaussian {
                mean,
                std_dev,
                min,
                max,
            } => {
                positive("radius.mean", mean)?;
                positive("radius.std_dev", std_dev)?;
                positive("radius.min", min)?;
                positive("radius.max", max)?;
                if max <= min {
                    return Err(ParticleError::BadValue {
                        field: "radius.max",
                        value: max,
                        expected: "a value above radius.min",
                    });
                }
            }
        }
        Ok(())
    }

    /// Draw one particle radius (m).
    pub fn sample<R: Rng + ?Sized>(&self, rng: &mut R) -> f64 {
        match *self {
            RadiusDistribution::Single { radius } => radius,
            RadiusDistribution::TruncatedGaussian {
                mean,
                std_dev,
                min,
                max,
            } => {
                for _ in 0..MAX_REJECTION_TRIES {
                    let z: f64 = StandardNormal.sample(rng);
                    let r = mean + std_dev * z;
                    if (min..=max).contains(&r) {
                        return r;
                    }
                }
                rng.random_range(min..=max)
            }
        }
    }

    /// The expected particle volume ⟨4/3 π r³⟩ (m³), exact for a single
    /// radius and by composite Simpson quadrature (2000 intervals) of the
    /// truncated density otherwise.
    pub fn mean_particle_volume(&self) -> f64 {
        match *self {
            RadiusDistribution::Single { radius } => particle_volume(radius),
            RadiusDistribution::TruncatedGaussian {
                mean,
                std_dev,
                min,
                max,
            } => {
                let n = 2000;
                let h = (max - min) / n as f64;
                let (mut weight, mut moment) = (0.0, 0.0);
                for i in 0..=n {
                    let r = min + i as f64 * h;
                    let s = if i == 0 || i == n {
                        1.0
                    } else if i % 2 == 1 {
                        4.0
                    } else {
                        2.0
                    };
                    let z = (r - mean) / std_dev;
                    let pdf = (-0.5 * z * z).exp();
                    weight += s * pdf;
                    moment += s * pdf * particle_volume(r);
                }
                if weight > 0.0 {
                    moment / weight
                } else {
                    // The window is so far in a tail that the density
                    // underflows: the sampler falls back to uniform.
                    let (lo, hi) = (min, max);
                    PI / 3.0 * (hi.powi(4) - lo.powi(4)) / (hi - lo)
                }
            }
        }
    }

    /// The smallest and largest radius the distribution can produce (m).
    pub fn bounds(&self) -> (f64, f64) {
        match *self {
            RadiusDistribution::Single { radius } => (radius, radius),
            RadiusDistribution::TruncatedGaussian { min, max, .. } => (min, max),
        }
    }
}

/// A particle species: material density and size distribution.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Species {
    /// A name for messages and output.
    pub name: String,
    /// Material density of one particle ρp (kg/m³).
    pub density: f64,
    /// Distribution of particle radii (m).
    pub radius: RadiusDistribution,
}

impl Species {
    /// Check the density and the radius distribution.
    pub fn validate(&self) -> Result<(), ParticleError> {
        positive("species.density", self.density)?;
        self.radius.validate()
    }
}

/// The parcels of a run, as a structure of arrays. All arrays have the same
/// length; parcel κ is index κ in each.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Parcels {
    /// Position x_κ (m).
    pub position: Vec<DVec3>,
    /// Velocity u_κ (m/s).
    pub velocity: Vec<DVec3>,
    /// Particle radius r_κ (m), Eq. (32).
    pub radius: Vec<f64>,
    /// Particles per parcel n_κ (dimensionless, need not be an integer).
    pub count: Vec<f64>,
    /// Species index into the species table.
    pub species: Vec<u16>,
}

impl Parcels {
    /// No parcels.
    pub fn new() -> Self {
        Self::default()
    }

    /// No parcels, with room for `capacity` without reallocating.
    pub fn with_capacity(capacity: usize) -> Self {
        Self {
            position: Vec::with_capacity(capacity),
            velocity: Vec::with_capacity(capacity),
            radius: Vec::with_capacity(capacity),
            count: Vec::with_capacity(capacity),
            species: Vec::with_capacity(capacity),
        }
    }

    /// Room for exactly `additional` more parcels in every array (placement
    /// knows its count: growing by doubling would leave up to twice the
    /// memory the parcels need).
    pub fn reserve_exact(&mut self, additional: usize) {
        self.position.reserve_exact(additional);
        self.velocity.reserve_exact(additional);
        self.radius.reserve_exact(additional);
        self.count.reserve_exact(additional);
        self.species.reserve_exact(additional);
    }

    /// Number of parcels.
    #[inline]
    pub fn len(&self) -> usize {
        self.position.len()
    }

    /// Whether there are no parcels.
    #[inline]
    pub fn is_empty(&self) -> bool {
        self.position.is_empty()
    }

    /// Append one parcel.
    #[inline]
    pub fn push(
        &mut self,
        position: DVec3,
        velocity: DVec3,
        radius: f64,
        count: f64,
        species: u16,
    ) {
        self.position.push(position);
        self.velocity.push(velocity);
        self.radius.push(radius);
        self.count.push(count);
        self.species.push(species);
    }

    /// Remove parcel `index`, moving the last parcel into its place (O(1);
    /// the order changes, so sort again before the scatter).
    #[inline]
    pub fn swap_remove(&mut self, index: usize) {
        self.position.swap_remove(index);
        self.velocity.swap_remove(index);
        self.radius.swap_remove(index);
        self.count.swap_remove(index);
        self.species.swap_remove(index);
    }

    /// Remove every parcel, keeping the capacity.
    pub fn clear(&mut self) {
        self.position.clear();
        self.velocity.clear();
        self.radius.clear();
        self.count.clear();
        self.species.clear();
    }

    /// Volume of one particle of parcel `index` (m³), V = 4/3 π r³.
    #[inline]
    pub fn particle_volume(&self, index: usize) -> f64 {
        particle_volume(self.radius[index])
    }

    /// Particle volume carried by parcel `index`, n·V (m³).
    #[inline]
    pub fn parcel_volume(&self, index: usize) -> f64 {
        self.count[index] * self.particle_volume(index)
    }

    /// Mass of one particle of parcel `index` (kg), ρp V.
    #[inline]
    pub fn particle_mass(&self, index: usize, species: &[Species]) -> f64 {
        species[self.species[index] as usize].density * self.particle_volume(index)
    }

    /// Mass carried by parcel `index`, n ρp V (kg).
    #[inline]
    pub fn parcel_mass(&self, index: usize, species: &[Species]) -> f64 {
        self.count[index] * self.particle_mass(index, species)
    }

    /// Total particle mass of all parcels (kg), summed in parcel order.
    pub fn total_mass(&self, species: &[Species]) -> f64 {
        (0..self.len()).map(|i| self.parcel_mass(i, species)).sum()
    }

    /// Total particle volume of all parcels (m³).
    pub fn total_volume(&self) -> f64 {
        (0..self.len()).map(|i| self.parcel_volume(i)).sum()
    }

    /// Check every species index against a table of `species_count`.
    pub fn check_species(&self, species_count: usize) -> Result<(), ParticleError> {
        match self.species.iter().find(|&&s| s as usize >= species_count) {
            Some(&s) => Err(ParticleError::UnknownSpecies {
                index: s as usize,
                count: species_count,
            }),
            None => Ok(()),
        }
    }
}

/// Linear index of the cell holding `p` (x fastest), nearest cell for a point
/// outside the box (and cell 0 for a non-finite point), so every parcel has a
/// cell even before the wall pass has run.
#[inline]
pub fn cell_index_of(grid: &Grid, p: DVec3) -> usize {
    let o = grid.origin();
    let inverse_h = grid.inverse_spacing();
    let n = grid.cells();
    let pa = p.to_array();
    let mut ijk = [0usize; 3];
    for a in 0..3 {
        // The interpolation's own arithmetic (`mppic_interp::AxisMap`),
        // so that the sort's cell of a parcel is always its stencil's cell,
        // even on a face: cell units by multiplying with 1/h, `max` first so
        // that NaN gives 0, truncated (floor, once negatives are clamped,
        // without a libm call on baseline x86-64; `as u32` saturates and
        // converts in fewer instructions than `as usize`),
        // the upper boundary given to the last cell. The interpolation also
        // clamps to n before truncating, which changes no cell.
        let s = ((pa[a] - o[a]) * inverse_h[a]).max(0.0);
        ijk[a] = (s as u32 as usize).min(n[a] - 1);
    }
    grid.cell_index(ijk[0], ijk[1], ijk[2])
}

/// A stable counting sort of parcels by cell, with reusable scratch.
///
/// After [`CellSort::sort`], the parcels of cell `c` are the index range
/// `cell_offsets[c]..cell_offsets[c + 1]`, and because z is the slowest cell
/// index, those of z-layer `k` are one contiguous range too
/// ([`CellSort::layer_range`]); the scatter colours layers `k mod 3` for a
/// deterministic parallel accumulation. The sort allocates only when the
/// parcel count or the grid grows.
#[derive(Debug, Clone, Default)]
pub struct CellSort {
    cell_offsets: Vec<usize>,
    cell_of_parcel: Vec<u32>,
    /// Per block of parcels, the parcels of each cell in the block, then
    /// the next free sorted slot of each cell for the block (u32: at most
    /// 2³² parcels); `blocks × cells` long.
    cursor: Vec<u32>,
    /// For each sorted slot, the parcel that goes there.
    source: Vec<u32>,
    /// One array of each element type, reused for every parcel array of
    /// that type in turn (so the sort holds one vector array, not a second
    /// copy of every parcel: 34 B per parcel instead of 66).
    scratch_vectors: Vec<DVec3>,
    scratch_scalars: Vec<f64>,
    scratch_species: Vec<u16>,
    /// Per [`PERMUTE_BLOCK`] of sorted slots, whether any of its slots takes
    /// another parcel than the one already there.
    moved_blocks: Vec<bool>,
}

/// Sorted slots per block of [`permute`]'s test for slots that keep their
/// parcel.
const PERMUTE_BLOCK: usize = 512;

/// `from[t] = old from[source[t]]` for every slot, through `into` (the
/// scratch array of the type). Where most blocks of slots take new parcels
/// (`every`, from [`mark_moved_blocks`]), every slot is read into `into` and the
/// two arrays are swapped (`into` then holds the old order, free for the
/// next array of the same type). Where most keep theirs, as in a bed at
/// rest whose parcels only jitter across cell faces, only the moved blocks
/// are read into `into` and copied back. Either way every slot ends with
/// the same value.
fn permute<T: Copy + Default + Send + Sync>(
    from: &mut Vec<T>,
    into: &mut Vec<T>,
    source: &[u32],
    moved: &[bool],
    every: bool,
) {
    into.resize(from.len(), T::default());
    let blocks_per_chunk = SORT_CHUNK / PERMUTE_BLOCK;
    let old = &*from;
    into.par_chunks_mut(SORT_CHUNK)
        .zip(source.par_chunks(SORT_CHUNK))
        .zip(moved.par_chunks(blocks_per_chunk))
        .for_each(|((out, slots), flags)| {
            let blocks = out
                .chunks_mut(PERMUTE_BLOCK)
                .zip(slots.chunks(PERMUTE_BLOCK));
            for ((out, slots), _) in blocks.zip(flags).filter(|(_, &m)| every || m) {
                for (o, &i) in out.iter_mut().zip(slots) {
                    *o = old[i as usize];
                }
            }
        });
    if every {
        std::mem::swap(from, into);
        return;
    }
    from.par_chunks_mut(SORT_CHUNK)
        .zip(into.par_chunks(SORT_CHUNK))
        .zip(moved.par_chunks(blocks_per_chunk))
        .for_each(|((values, new), flags)| {
            let blocks = values
                .chunks_mut(PERMUTE_BLOCK)
                .zip(new.chunks(PERMUTE_BLOCK));
            for ((values, new), _) in blocks.zip(flags).filter(|(_, &m)| m) {
                values.copy_from_slice(new);
            }
        });
}

/// For every [`PERMUTE_BLOCK`] of sorted slots, whether one of them takes a
/// parcel other than the one in it (`source[t] ≠ t`); returns whether more
/// than half the blocks do (then [`permute`] reads every slot).
fn mark_moved_blocks(source: &[u32], moved: &mut Vec<bool>) -> bool {
    moved.resize(source.len().div_ceil(PERMUTE_BLOCK), false);
    moved
        .par_chunks_mut(SORT_CHUNK / PERMUTE_BLOCK)
        .zip(source.par_chunks(SORT_CHUNK))
        .enumerate()
        .for_each(|(c, (flags, slots))| {
            for (b, (flag, block)) in flags
                .iter_mut()
                .zip(slots.chunks(PERMUTE_BLOCK))
                .enumerate()
            {
                let first = (c * SORT_CHUNK + b * PERMUTE_BLOCK) as u32;
                *flag = block.iter().zip(first..).any(|(&s, t)| s != t);
            }
        });
    2 * moved.iter().filter(|&&m| m).count() > moved.len()
}

/// Parcels per chunk of the sort's parallel passes.
const SORT_CHUNK: usize = 4096;

/// The fewest parcels per block of [`CellSort::place`]'s parallel count.
const PLACE_BLOCK_MIN: usize = 1 << 15;

/// The sorted-slot array shared by [`CellSort::place`]'s blocks, each of
/// which writes slots no other block writes.
#[derive(Clone, Copy)]
struct SlotWriter(*mut u32);

// SAFETY: the blocks write disjoint slots (see `CellSort::place`).
unsafe impl Send for SlotWriter {}
unsafe impl Sync for SlotWriter {}

impl SlotWriter {
    /// Write `value` into slot `slot`.
    ///
    /// # Safety
    /// `slot` must lie inside the array, and no other thread may access it
    /// meanwhile.
    #[inline]
    unsafe fn write(self, slot: usize, value: u32) {
        unsafe { *self.0.add(slot) = value }
    }
}

impl CellSort {
    /// An empty sorter; buffers grow on first use.
    pub fn new() -> Self {
        Self::default()
    }

    crate::widest_instructions! {
        /// Reorder every array of `parcels` by cell index, keeping the order of
        /// parcels within a cell (stable), and record the cell offsets.
        ///
        /// The cells are found and the arrays moved in parallel (each sorted
        /// slot gathers its parcel, so the threads never write the same place);
        /// the counts and each parcel's slot are found in blocks of parcels, in
        /// parallel on long arrays (`CellSort::place`). The order is the same
        /// for any thread count. Parcels whose cells are already in order (a
        /// bed at rest) are not moved; only the offsets are renewed. Where
        /// fewer than half the blocks of slots take new parcels (a settled
        /// bed whose parcels jitter across cell faces), only those blocks are
        /// rewritten (`permute`).
        pub fn sort(&mut self, grid: &Grid, parcels: &mut Parcels) [sort_avx512, sort_avx2, sort_portable] {
            let cells = grid.cell_count();
            let len = parcels.len();
            assert!(u32::try_from(len).is_ok(), "at most 2³² parcels per sorter");
            // `place` writes every offset.
            self.cell_offsets.resize(cells + 1, 0);
            self.cell_of_parcel.resize(len, 0);
            self.cell_of_parcel
                .par_chunks_mut(SORT_CHUNK)
                .zip(parcels.position.par_chunks(SORT_CHUNK))
                .for_each(|(out, position)| {
                    for (c, &p) in out.iter_mut().zip(position) {
                        *c = cell_index_of(grid, p) as u32;
                    }
                });
            // A stable sort of cells already in order moves no parcel: only
            // the offsets may change (parcels that crossed into the next cell
            // without passing another parcel). A bed at rest mostly takes this
            // way: no parcel has crossed a cell face since the last sort.
            if self
                .cell_of_parcel
                .par_windows(2)
                .all(|pair| pair[0] <= pair[1])
            {
                self.offsets_of_sorted(cells);
                return;
            }
            self.place(cells);
            let every = mark_moved_blocks(&self.source, &mut self.moved_blocks);
            let (source, moved) = (&self.source, &self.moved_blocks);
            permute(&mut parcels.position, &mut self.scratch_vectors, source, moved, every);
            permute(&mut parcels.velocity, &mut self.scratch_vectors, source, moved, every);
            permute(&mut parcels.radius, &mut self.scratch_scalars, source, moved, every);
            permute(&mut parcels.count, &mut self.scratch_scalars, source, moved, every);
            permute(&mut parcels.species, &mut self.scratch_species, source, moved, every);
        }
    }

    /// The cell offsets of parcels whose `cell_of_parcel` is already in
    /// order: each cell starts at its first parcel of that cell or a later
    /// one (a binary search per cell, in parallel chunks of cells).
    fn offsets_of_sorted(&mut self, cells: usize) {
        let of_parcel = &self.cell_of_parcel;
        self.cell_offsets
            .par_chunks_mut(SORT_CHUNK)
            .enumerate()
            .for_each(|(chunk, out)| {
                for (i, offset) in out.iter_mut().enumerate() {
                    let cell = (chunk * SORT_CHUNK + i) as u32;
                    *offset = of_parcel.partition_point(|&c| c < cell);
                }
            });
        debug_assert_eq!(self.cell_offsets[cells], of_parcel.len());
    }

    /// The stable counting sort of the parcels by `cell_of_parcel`: the
    /// cell offsets, and for every sorted slot the parcel that goes there
    /// (`source`). The parcels are counted and placed in contiguous blocks,
    /// in parallel on long arrays: block `b`'s parcels of a cell go after
    /// those of blocks `0..b`, so every slot is the one-block sort's
    /// whatever the block count.
    fn place(&mut self, cells: usize) {
        let len = self.cell_of_parcel.len();
        let threads = rayon::current_num_threads();
        let blocks = if threads > 1 {
            threads.min(len / PLACE_BLOCK_MIN).max(1)
        } else {
            1
        };
        let block_len = len.div_ceil(blocks).max(1);
        self.cursor.clear();
        self.cursor.resize(blocks * cells, 0);
        let of_parcel = &self.cell_of_parcel;
        self.cursor
            .par_chunks_mut(cells)
            .zip(of_parcel.par_chunks(block_len))
            .for_each(|(count, block)| {
                for &c in block {
                    count[c as usize] += 1;
                }
            });
        // Each block's count of a cell becomes its first slot in the cell.
        let mut start = 0usize;
        for c in 0..cells {
            self.cell_offsets[c] = start;
            for b in 0..blocks {
                let here = &mut self.cursor[b * cells + c];
                let n = *here as usize;
                *here = start as u32;
                start += n;
            }
        }
        self.cell_offsets[cells] = start;
        self.source.resize(len, 0);
        let slots = SlotWriter(self.source.as_mut_ptr());
        self.cursor
            .par_chunks_mut(cells)
            .zip(of_parcel.par_chunks(block_len))
            .enumerate()
            .for_each(|(b, (cursor, block))| {
                let first = b * block_len;
                for (i, &c) in block.iter().enumerate() {
                    let d = cursor[c as usize];
                    cursor[c as usize] += 1;
                    // SAFETY: `d < len` (the slots of all blocks count the
                    // `len` parcels once each), and no two parcels of any
                    // blocks get the same slot, so each slot of `source` is
                    // written by one thread once.
                    unsafe { slots.write(d as usize, (first + i) as u32) };
                }
            });
    }

    /// Offsets into the sorted parcels, length cells + 1: cell `c` holds
    /// `cell_offsets[c]..cell_offsets[c + 1]`. Empty before the first sort.
    #[inline]
    pub fn cell_offsets(&self) -> &[usize] {
        &self.cell_offsets
    }

    /// The sorted parcel range of linear cell `cell`.
    #[inline]
    pub fn cell_range(&self, cell: usize) -> Range<usize> {
        self.cell_offsets[cell]..self.cell_offsets[cell + 1]
    }

    /// The sorted parcel range of all cells in z-layer `k`.
    #[inline]
    pub fn layer_range(&self, grid: &Grid, k: usize) -> Range<usize> {
        let per_layer = grid.n(mppic_grid::Axis::X) * grid.n(mppic_grid::Axis::Y);
        self.cell_offsets[k * per_layer]..self.cell_offsets[(k + 1) * per_layer]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn volume_and_radius_are_inverse() {
        let r = 3e-4;
        assert!((radius_from_volume(particle_volume(r)) - r).abs() < 1e-18);
        assert!((particle_volume(1.0) - 4.18879020478639).abs() < 1e-12);
    }

    #[test]
    fn truncated_gaussian_stays_in_window_and_is_seeded() {
        let d = RadiusDistribution::TruncatedGaussian {
            mean: 127e-6,
            std_dev: 25e-6,
            min: 74e-6,
            max: 180e-6,
        };
        d.validate().unwrap();
        let mut a = ChaCha8Rng::seed_from_u64(7);
        let mut b = ChaCha8Rng::seed_from_u64(7);
        let mut mean_v = 0.0;
        let n = 20_000;
        for _ in 0..n {
            let r = d.sample(&mut a);
            assert!((74e-6..=180e-6).contains(&r));
            assert_eq!(r, d.sample(&mut b));
            mean_v += particle_volume(r) / n as f64;
        }
        let exact = d.mean_particle_volume();
        assert!((mean_v / exact - 1.0).abs() < 0.02, "{mean_v} vs {exact}");
    }

    /// `len` parcels at uniform random places of `grid` (unit cells from
    /// the origin), parcel `i` with velocity (i, i, i) and radius i, so that
    /// a sort's moves can be traced.
    fn scattered_parcels(grid: &Grid, len: usize, seed: u64) -> Parcels {
        let n = grid.cells().map(|c| c as f64);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut parcels = Parcels::new();
        for i in 0..len {
            let p = DVec3::new(
                rng.random_range(0.0..n[0]),
                rng.random_range(0.0..n[1]),
                rng.random_range(0.0..n[2]),
            );
            parcels.push(p, DVec3::splat(i as f64), i as f64, 1.0, 0);
        }
        parcels
    }

    #[test]
    fn sort_groups_cells_and_layers() {
        let grid = Grid::new([3, 2, 4], [1.0; 3], [0.0; 3]).unwrap();
        let mut parcels = scattered_parcels(&grid, 200, 1);
        // A parcel outside the box goes to the nearest cell.
        parcels.push(
            DVec3::new(-1.0, 5.0, 9.0),
            DVec3::splat(999.0),
            999.0,
            1.0,
            0,
        );
        let mut sort = CellSort::new();
        sort.sort(&grid, &mut parcels);
        assert_eq!(sort.cell_offsets().len(), grid.cell_count() + 1);
        assert_eq!(*sort.cell_offsets().last().unwrap(), 201);
        for c in 0..grid.cell_count() {
            let r = sort.cell_range(c);
            for i in r.clone() {
                assert_eq!(cell_index_of(&grid, parcels.position[i]), c);
                // Arrays moved together.
                assert_eq!(parcels.velocity[i].x, parcels.radius[i]);
            }
            // Stable: original order (radius = original index) kept.
            assert!(parcels.radius[r.clone()].windows(2).all(|w| w[0] < w[1]));
        }
        for k in 0..4 {
            for i in sort.layer_range(&grid, k) {
                let c = cell_index_of(&grid, parcels.position[i]);
                assert_eq!(grid.cell_ijk(c)[2], k);
            }
        }
        // Sorting again changes nothing.
        let before = parcels.clone();
        sort.sort(&grid, &mut parcels);
        assert_eq!(before, parcels);
    }

    #[test]
    fn cells_already_in_order_keep_the_parcels_and_renew_the_offsets() {
        // More cells than parcels, so that many cells are empty.
        let grid = Grid::new([4, 3, 5], [1.0; 3], [0.0; 3]).unwrap();
        let mut parcels = scattered_parcels(&grid, 40, 5);
        let mut sort = CellSort::new();
        sort.sort(&grid, &mut parcels);
        // The last parcel of every other occupied cell moves to the centre
        // of the next cell: the cells stay in order, their counts change.
        let cells = grid.cell_count();
        let mut moved = 0;
        for c in (0..cells - 1).step_by(2) {
            let r = sort.cell_range(c);
            if !r.is_empty() {
                let [i, j, k] = grid.cell_ijk(c + 1);
                parcels.position[r.end - 1] = DVec3::new(i as f64, j as f64, k as f64) + 0.5;
                moved += 1;
            }
        }
        assert!(moved > 5, "the test moves parcels across cells");
        let before = parcels.clone();
        sort.sort(&grid, &mut parcels);
        assert_eq!(before, parcels, "no parcel moves in the arrays");
        let mut expected = vec![0usize; cells + 1];
        for &p in &parcels.position {
            expected[cell_index_of(&grid, p) + 1] += 1;
        }
        for c in 0..cells {
            expected[c + 1] += expected[c];
        }
        assert_eq!(sort.cell_offsets(), &expected[..]);
    }

    #[test]
    fn a_few_parcels_out_of_order_move_by_blocks_as_in_a_full_sort() {
        // Twenty blocks of slots, sorted; then a few parcels near the end
        // cross into the next cell, as in a bed at rest, so that only the
        // last blocks' slots change.
        let grid = Grid::new([6, 5, 8], [1.0; 3], [0.0; 3]).unwrap();
        let mut parcels = scattered_parcels(&grid, 20 * PERMUTE_BLOCK, 7);
        for (i, kind) in parcels.species.iter_mut().enumerate() {
            *kind = (i % 5) as u16;
        }
        let mut sort = CellSort::new();
        sort.sort(&grid, &mut parcels);
        let cells = grid.cell_count();
        for c in [cells - 9, cells - 6, cells - 3] {
            let r = sort.cell_range(c);
            let [i, j, k] = grid.cell_ijk(c + 1);
            parcels.position[r.start] = DVec3::new(i as f64, j as f64, k as f64) + 0.25;
        }
        // What a stable sort by cell gives.
        let mut order: Vec<usize> = (0..parcels.len()).collect();
        order.sort_by_key(|&n| cell_index_of(&grid, parcels.position[n]));
        let expected = Parcels {
            position: order.iter().map(|&n| parcels.position[n]).collect(),
            velocity: order.iter().map(|&n| parcels.velocity[n]).collect(),
            radius: order.iter().map(|&n| parcels.radius[n]).collect(),
            count: order.iter().map(|&n| parcels.count[n]).collect(),
            species: order.iter().map(|&n| parcels.species[n]).collect(),
        };
        sort.sort(&grid, &mut parcels);
        let moved = sort.moved_blocks.iter().filter(|&&m| m).count();
        assert!(
            (1..sort.moved_blocks.len() / 2).contains(&moved),
            "the blocks' way is taken: {moved} of {} blocks moved",
            sort.moved_blocks.len()
        );
        assert_eq!(parcels, expected);
    }

    #[test]
    fn a_block_with_one_new_slot_is_marked_and_permuted() {
        // Slots 10·B − 1 and 10·B swap parcels: the block ending at the
        // first and the block starting at the second each have one new
        // slot.
        let len = 20 * PERMUTE_BLOCK + 7;
        let edge = 10 * PERMUTE_BLOCK;
        let mut source: Vec<u32> = (0..len as u32).collect();
        source.swap(edge - 1, edge);
        let mut moved = Vec::new();
        assert!(
            !mark_moved_blocks(&source, &mut moved),
            "2 of 21 blocks moved"
        );
        let marked: Vec<usize> = (0..moved.len()).filter(|&b| moved[b]).collect();
        assert_eq!(marked, [9, 10]);
        let mut values: Vec<f64> = (0..len).map(|i| i as f64).collect();
        let mut scratch = vec![-1.0; 3];
        permute(&mut values, &mut scratch, &source, &moved, false);
        let expected: Vec<f64> = source.iter().map(|&s| s as f64).collect();
        assert_eq!(values, expected);
        // The same through the way that reads every slot.
        let mut values: Vec<f64> = (0..len).map(|i| i as f64).collect();
        permute(&mut values, &mut scratch, &source, &moved, true);
        assert_eq!(values, expected);
    }

    #[test]
    fn sort_in_blocks_is_the_one_block_sort() {
        // Enough parcels for three blocks of the parallel count on three
        // threads, each parcel's original index in its radius.
        let grid = Grid::new([7, 5, 6], [1.0; 3], [0.0; 3]).unwrap();
        let mut parcels = scattered_parcels(&grid, 3 * PLACE_BLOCK_MIN + 1234, 3);
        for (i, kind) in parcels.species.iter_mut().enumerate() {
            *kind = (i % 3) as u16;
        }
        let sorted_on = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| {
                let mut p = parcels.clone();
                let mut sort = CellSort::new();
                sort.sort(&grid, &mut p);
                (p, sort.cell_offsets().to_vec())
            })
        };
        let (one, offsets) = sorted_on(1);
        for c in 0..grid.cell_count() {
            let r = offsets[c]..offsets[c + 1];
            assert!(r
                .clone()
                .all(|i| cell_index_of(&grid, one.position[i]) == c));
            assert!(one.radius[r].windows(2).all(|w| w[0] < w[1]), "stable");
        }
        for threads in [2, 3] {
            assert_eq!(
                sorted_on(threads),
                (one.clone(), offsets.clone()),
                "{threads} threads"
            );
        }
    }
}
