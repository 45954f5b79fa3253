//! Initial parcel placement in a box region at a target volume fraction.
//!
//! The particles per parcel follow from the target: n = θp V_region /
//! (N ⟨V_particle⟩), with N the realised parcel count and ⟨V⟩ the mean
//! particle volume of the species' radius distribution (exact for a single
//! size), so every parcel carries the same number of particles and the
//! particle-number size distribution is the species' one.
//!
//! - [`PlacementPattern::UniformRandom`]: N seeded uniform positions
//!   (problems B and C). At N/cells parcels per cell the cell counts are
//!   Poisson: at 30 per cell a bed seeded at θp 0.58 has cells from 0.4 to
//!   0.8, a spread real sand (10⁶–10⁷ grains per cubic centimetre) never has.
//! - [`PlacementPattern::StratifiedRandom`]: seeded uniform positions within
//!   each cell the region covers, each cell holding its share of N by overlap
//!   volume (largest-remainder rounding), so every cell starts at the target
//!   θp to within one parcel (the fluidized bed).
//! - [`PlacementPattern::Lattice`]: the same m_x × m_y × m_z lattice in
//!   every cell of a cell-aligned region, so every y–z column (indeed every
//!   cell) holds parcels at identical relative positions and problem A stays
//!   exactly one-dimensional. The per-cell count is near N / cells, so the
//!   realised N may differ from the request (problem A: 52,000 requested in
//!   625 cells, 83.2 per cell; the per-cell count is chosen within 3 % so
//!   the lattice is near isotropic); the report says so.

use glam::DVec3;
use mppic_grid::{Axis, Grid};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::error::{in_range, ParticleError};
use crate::parcels::{cell_index_of, particle_volume, Parcels, Species};

/// An axis-aligned box (m).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoxRegion {
    /// Lower corner (m).
    pub min: [f64; 3],
    /// Upper corner (m).
    pub max: [f64; 3],
}

impl BoxRegion {
    /// Volume (m³).
    pub fn volume(&self) -> f64 {
        (0..3).map(|a| self.max[a] - self.min[a]).product()
    }
}

/// How positions are laid out.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum PlacementPattern {
    /// Seeded uniform random positions.
    UniformRandom {
        /// RNG seed (ChaCha8).
        seed: u64,
    },
    /// Seeded uniform random positions inside each cell the region covers,
    /// the parcel count split over those cells by overlap volume (largest
    /// remainder, ties to the lower cell index), so each cell starts at the
    /// target θp within one parcel while positions stay random.
    StratifiedRandom {
        /// RNG seed (ChaCha8).
        seed: u64,
    },
    /// The same regular lattice in every cell of a cell-aligned region;
    /// radii (for a size distribution) are drawn once per lattice site with
    /// seed 0 and repeated in every cell. The sites per cell are chosen
    /// for about `parcel_count / cells` parcels, as isotropic as possible.
    Lattice,
    /// The same regular lattice with `per_cell` sites along x, y, z in every
    /// cell (the parcel count follows and `parcel_count` is ignored): for
    /// problem A, many sheets along gravity and one site per cell across it
    /// keep the mapped θp exactly one-dimensional and resolve the fan.
    LatticeOf {
        /// Sites per cell along x, y, z (each ≥ 1).
        per_cell: [usize; 3],
    },
}

fn zero3() -> [f64; 3] {
    [0.0; 3]
}

/// One placement, as a case file gives it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Placement {
    /// The region filled.
    pub region: BoxRegion,
    /// Target particle volume fraction θp in the region (in (0, 1)).
    pub volume_fraction: f64,
    /// Requested number of parcels.
    pub parcel_count: usize,
    /// Species index.
    pub species: u16,
    /// Initial velocity (m/s), default at rest.
    #[serde(default = "zero3")]
    pub velocity: [f64; 3],
    /// Position pattern.
    pub pattern: PlacementPattern,
}

/// What a placement produced.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlacementReport {
    /// Parcels added.
    pub parcels: usize,
    /// Particles per parcel n.
    pub particles_per_parcel: f64,
    /// Lattice sites per cell along x, y, z (`None` for random placement).
    pub lattice: Option<[usize; 3]>,
    /// Added particle volume / region volume.
    pub region_volume_fraction: f64,
    /// Nearest-cell θp over the cells whose centre lies in the region: mean.
    pub cell_mean: f64,
    /// … smallest.
    pub cell_min: f64,
    /// … largest.
    pub cell_max: f64,
}

/// Add the parcels of `placement` to `parcels` and report the realised θp.
pub fn place(
    grid: &Grid,
    species: &[Species],
    placement: &Placement,
    parcels: &mut Parcels,
) -> Result<PlacementReport, ParticleError> {
    let region = placement.region;
    let bad = |reason| ParticleError::BadRegion {
        min: region.min,
        max: region.max,
        reason,
    };
    let (lo, hi) = (grid.origin(), grid.upper());
    for a in 0..3 {
        let tol = 1e-9 * (hi[a] - lo[a]);
        if !(region.min[a].is_finite()
            && region.max[a].is_finite()
            && region.max[a] > region.min[a])
        {
            return Err(bad(
                "the upper corner must exceed the lower one along every axis",
            ));
        }
        if region.min[a] < lo[a] - tol || region.max[a] > hi[a] + tol {
            return Err(bad("the region leaves the grid"));
        }
    }
    in_range(
        "placement.volume_fraction",
        placement.volume_fraction,
        1e-300,
        1.0,
        "0 < θp ≤ 1",
    )?;
    if placement.parcel_count == 0 {
        return Err(ParticleError::BadValue {
            field: "placement.parcel_count",
            value: 0.0,
            expected: "at least 1",
        });
    }
    let sp = species
        .get(placement.species as usize)
        .ok_or(ParticleError::UnknownSpecies {
            index: placement.species as usize,
            count: species.len(),
        })?;
    sp.validate()?;
    let velocity = DVec3::from_array(placement.velocity);
    let start = parcels.len();
    let mut lattice = None;
    let realised;
    match placement.pattern {
        PlacementPattern::UniformRandom { seed } | PlacementPattern::StratifiedRandom { seed } => {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            realised = placement.parcel_count;
            parcels.reserve_exact(realised);
            // Uniform random is the stratified draw with one box, the region.
            let boxes = match placement.pattern {
                PlacementPattern::StratifiedRandom { .. } => {
                    stratified_counts(grid, &region, realised)
                }
                _ => vec![(region.min, region.max, realised)],
            };
            for (box_min, box_max, count) in boxes {
                for _ in 0..count {
                    let mut x = [0.0; 3];
                    for (a, xa) in x.iter_mut().enumerate() {
                        *xa = rng.random_range(box_min[a]..box_max[a]);
                    }
                    let r = sp.radius.sample(&mut rng);
                    parcels.push(DVec3::from_array(x), velocity, r, 0.0, placement.species);
                }
            }
        }
        PlacementPattern::Lattice | PlacementPattern::LatticeOf { .. } => {
            let mut first = [0usize; 3];
            let mut cells = [0usize; 3];
            for axis in Axis::ALL {
                let a = axis.index();
                let h = grid.h(axis);
                let s0 = (region.min[a] - lo[a]) / h;
                let s1 = (region.max[a] - lo[a]) / h;
                if (s0 - s0.round()).abs() > 1e-9 || (s1 - s1.round()).abs() > 1e-9 {
                    return Err(ParticleError::LatticeNotAligned {
                        axis: axis.name(),
                        min: region.min[a],
                        max: region.max[a],
                        h,
                    });
                }
                first[a] = s0.round() as usize;
                cells[a] = (s1.round() - s0.round()) as usize;
            }
            let cell_count: usize = cells.iter().product();
            let ideal = placement.parcel_count as f64 / cell_count as f64;
            let m = match placement.pattern {
                PlacementPattern::LatticeOf { per_cell } => per_cell.map(|m| m.max(1)),
                _ => lattice_for(ideal, grid.spacing()),
            };
            let per_cell = m.iter().product::<usize>();
            lattice = Some(m);
            let mut rng = ChaCha8Rng::seed_from_u64(0);
            let radii: Vec<f64> = (0..per_cell).map(|_| sp.radius.sample(&mut rng)).collect();
            realised = per_cell * cell_count;
            parcels.reserve_exact(realised);
            let hh = grid.spacing();
            for k in 0..cells[2] {
                for j in 0..cells[1] {
                    for i in 0..cells[0] {
                        let c = [first[0] + i, first[1] + j, first[2] + k];
                        let mut site = 0;
                        for qz in 0..m[2] {
                            for qy in 0..m[1] {
                                for qx in 0..m[0] {
                                    let q = [qx, qy, qz];
                                    let mut x = [0.0; 3];
                                    for a in 0..3 {
                                        x[a] = lo[a]
                                            + (c[a] as f64 + (q[a] as f64 + 0.5) / m[a] as f64)
                                                * hh[a];
                                    }
                                    parcels.push(
                                        DVec3::from_array(x),
                                        velocity,
                                        radii[site],
                                        0.0,
                                        placement.species,
                                    );
                                    site += 1;
                                }
                            }
                        }
                    }
                }
            }
        }
    }
    let n = placement.volume_fraction * region.volume()
        / (realised as f64 * sp.radius.mean_particle_volume());
    for c in &mut parcels.count[start..] {
        *c = n;
    }
    // Nearest-cell θp over the cells whose centre is in the region.
    let mut theta = vec![0.0; grid.cell_count()];
    let mut added = 0.0;
    for i in start..parcels.len() {
        let v = n * particle_volume(parcels.radius[i]);
        theta[cell_index_of(grid, parcels.position[i])] += v;
        added += v;
    }
    let vc = grid.cell_volume();
    let (mut sum, mut min, mut max, mut count) = (0.0, f64::INFINITY, 0.0f64, 0usize);
    for (c, t) in theta.iter().enumerate() {
        let [i, j, k] = grid.cell_ijk(c);
        let x = grid.cell_centre(i, j, k).to_array();
        if (0..3).all(|a| x[a] > region.min[a] && x[a] < region.max[a]) {
            let t = t / vc;
            sum += t;
            min = min.min(t);
            max = max.max(t);
            count += 1;
        }
    }
    let (mean, min) = if count > 0 {
        (sum / count as f64, min)
    } else {
        (0.0, 0.0)
    };
    Ok(PlacementReport {
        parcels: realised,
        particles_per_parcel: n,
        lattice,
        region_volume_fraction: added / region.volume(),
        cell_mean: mean,
        cell_min: min,
        cell_max: max,
    })
}

/// The cells `region` overlaps, each as (overlap min, overlap max, parcels):
/// `total` parcels split by overlap volume with largest-remainder rounding
/// (ties to the lower cell index, so the split is deterministic). Cells whose
/// overlap has no volume are left out.
fn stratified_counts(
    grid: &Grid,
    region: &BoxRegion,
    total: usize,
) -> Vec<([f64; 3], [f64; 3], usize)> {
    let (lo, h, n) = (grid.origin(), grid.spacing(), grid.cells());
    // Each axis's cells as overlap intervals with the region (empty ones out).
    let spans: Vec<Vec<(f64, f64)>> = (0..3)
        .map(|a| {
            (0..n[a])
                .map(|i| {
                    let c0 = lo[a] + i as f64 * h[a];
                    (c0.max(region.min[a]), (c0 + h[a]).min(region.max[a]))
                })
                .filter(|s| s.1 > s.0)
                .collect()
        })
        .collect();
    let mut boxes = Vec::new();
    for z in &spans[2] {
        for y in &spans[1] {
            for x in &spans[0] {
                boxes.push(([x.0, y.0, z.0], [x.1, y.1, z.1]));
            }
        }
    }
    let volume = region.volume();
    let shares: Vec<f64> = boxes
        .iter()
        .map(|(a, b)| total as f64 * (0..3).map(|d| b[d] - a[d]).product::<f64>() / volume)
        .collect();
    let mut counts: Vec<usize> = shares.iter().map(|s| s.floor() as usize).collect();
    let left = total.saturating_sub(counts.iter().sum());
    let mut order: Vec<usize> = (0..boxes.len()).collect();
    // Largest remainder first; the stable sort keeps ties in cell order.
    order.sort_by(|&p, &q| {
        (shares[q] - shares[q].floor()).total_cmp(&(shares[p] - shares[p].floor()))
    });
    for &c in order.iter().take(left) {
        counts[c] += 1;
    }
    boxes
        .into_iter()
        .zip(counts)
        .map(|((a, b), c)| (a, b, c))
        .collect()
}

/// The per-cell lattice for about `ideal` parcels per cell: over the counts
/// within 3 % of `ideal` (at least the nearest integer), the factorisation
/// m_x m_y m_z whose spacings h_a/m_a are closest to isotropic; ties go to
/// the count nearest `ideal`.
fn lattice_for(ideal: f64, h: [f64; 3]) -> [usize; 3] {
    let lo = ((ideal * 0.97).ceil() as usize)
        .max(1)
        .min(ideal.round().max(1.0) as usize);
    let hi = ((ideal * 1.03).floor() as usize).max(ideal.round().max(1.0) as usize);
    let mut best = ([1, 1, 1], f64::INFINITY);
    for p in lo..=hi {
        let (m, score) = lattice_factors(p, h);
        let score = score + 1e-6 * (p as f64 - ideal).abs();
        if score < best.1 {
            best = (m, score);
        }
    }
    best.0
}

/// The factorisation p = m_x m_y m_z whose lattice spacings h_a/m_a are
/// closest to isotropic (least Σ ln²(spacing/mean spacing)), and its score.
fn lattice_factors(p: usize, h: [f64; 3]) -> ([usize; 3], f64) {
    let mut best = ([p, 1, 1], f64::INFINITY);
    for mx in (1..=p).filter(|d| p.is_multiple_of(*d)) {
        let rest = p / mx;
        for my in (1..=rest).filter(|d| rest.is_multiple_of(*d)) {
            let mz = rest / my;
            let s = [h[0] / mx as f64, h[1] / my as f64, h[2] / mz as f64];
            let g = (s[0] * s[1] * s[2]).cbrt();
            let score: f64 = s.iter().map(|x| (x / g).ln().powi(2)).sum();
            if score < best.1 {
                best = ([mx, my, mz], score);
            }
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::parcels::RadiusDistribution;

    fn sand(r: f64, rho: f64) -> Vec<Species> {
        vec![Species {
            name: "p".into(),
            density: rho,
            radius: RadiusDistribution::Single { radius: r },
        }]
    }

    #[test]
    fn problem_a_lattice_is_one_dimensional() {
        let grid = Grid::from_extent([50, 5, 5], [1.0, 0.5, 0.5], [0.0; 3]).unwrap();
        let species = sand(1e-3, 1000.0);
        let mut parcels = Parcels::new();
        let report = place(
            &grid,
            &species,
            &Placement {
                region: BoxRegion {
                    min: [0.5, 0.0, 0.0],
                    max: [1.0, 0.5, 0.5],
                },
                volume_fraction: 0.2,
                parcel_count: 52_000,
                species: 0,
                velocity: [0.0; 3],
                pattern: PlacementPattern::Lattice,
            },
            &mut parcels,
        )
        .unwrap();
        let per_cell = report.lattice.unwrap().iter().product::<usize>();
        assert_eq!(report.parcels, 625 * per_cell);
        assert!(
            (report.parcels as f64 / 52_000.0 - 1.0).abs() < 0.03,
            "{report:?}"
        );
        assert!((report.region_volume_fraction - 0.2).abs() < 1e-12);
        assert!((report.cell_min - 0.2).abs() < 1e-12 && (report.cell_max - 0.2).abs() < 1e-12);
        // ≈115 particles per parcel at the paper's 52,000.
        let n = 0.2 * 0.125 / (report.parcels as f64 * particle_volume(1e-3));
        assert!((report.particles_per_parcel - n).abs() < 1e-9 * n);
        assert!((report.particles_per_parcel - 115.0).abs() < 4.0);
        // Every y–z column holds the same relative positions.
        let rel = |x: DVec3| {
            let [i, j, k] = grid.cell_of(x).unwrap();
            (x - grid.cell_centre(i, j, k), i)
        };
        let reference: Vec<_> = parcels
            .position
            .iter()
            .filter(|x| grid.cell_of(**x).unwrap()[1..] == [0, 0])
            .map(|x| rel(*x))
            .collect();
        for (j, k) in [(1, 0), (4, 4), (2, 3)] {
            let other: Vec<_> = parcels
                .position
                .iter()
                .filter(|x| grid.cell_of(**x).unwrap()[1..] == [j, k])
                .map(|x| rel(*x))
                .collect();
            assert_eq!(other.len(), reference.len());
            for (a, b) in reference.iter().zip(&other) {
                assert_eq!(a.1, b.1);
                assert!((a.0 - b.0).abs().max_element() < 1e-14);
            }
        }
    }

    #[test]
    fn problem_c_random_placement_is_seeded() {
        let grid = Grid::from_extent([15, 15, 40], [0.138, 0.138, 0.30], [0.0; 3]).unwrap();
        let species = sand(3e-4, 2500.0);
        let spec = Placement {
            region: BoxRegion {
                min: [0.0; 3],
                max: [0.138, 0.138, 0.30],
            },
            volume_fraction: 0.3,
            parcel_count: 162_057,
            species: 0,
            velocity: [0.0; 3],
            pattern: PlacementPattern::UniformRandom { seed: 11 },
        };
        let mut a = Parcels::new();
        let report = place(&grid, &species, &spec, &mut a).unwrap();
        let mut b = Parcels::new();
        place(&grid, &species, &spec, &mut b).unwrap();
        assert_eq!(a, b);
        assert_eq!(report.parcels, 162_057);
        assert!(
            (report.particles_per_parcel - 93.51).abs() < 0.01,
            "{}",
            report.particles_per_parcel
        );
        assert!((report.cell_mean - 0.3).abs() < 1e-9);
        // About 18 parcels per cell: Poisson spread (FORMULATION.md: 0.165–0.487).
        assert!(
            report.cell_min > 0.05 && report.cell_max < 0.7,
            "{report:?}"
        );
    }

    #[test]
    fn stratified_placement_fills_every_cell_alike() {
        // The fluidized bed: 15 × 15 × 15 cells of the region, 100,000
        // parcels, 29.63 per cell: every cell holds 29 or 30 (θp within
        // one parcel, 1/30 ≈ 3.4 %, of the target), against a Poisson
        // spread of ±18 % per cell for UniformRandom.
        let grid = Grid::from_extent([15, 15, 50], [0.15, 0.15, 0.50], [0.0; 3]).unwrap();
        let species = sand(2.5e-4, 2500.0);
        let spec = |pattern| Placement {
            region: BoxRegion {
                min: [0.0; 3],
                max: [0.15, 0.15, 0.15],
            },
            volume_fraction: 0.58,
            parcel_count: 100_000,
            species: 0,
            velocity: [0.0; 3],
            pattern,
        };
        let mut a = Parcels::new();
        let report = place(
            &grid,
            &species,
            &spec(PlacementPattern::StratifiedRandom { seed: 9 }),
            &mut a,
        )
        .unwrap();
        assert_eq!(report.parcels, 100_000);
        let per_parcel = 0.58 * 0.15 * 0.15 * 0.15 / 100_000.0 / grid.cell_volume();
        assert!((report.cell_mean - 0.58).abs() < 1e-9, "{report:?}");
        assert!(
            (report.cell_min - 29.0 * per_parcel).abs() < 1e-9
                && (report.cell_max - 30.0 * per_parcel).abs() < 1e-9,
            "{report:?}"
        );
        let mut b = Parcels::new();
        let random = place(
            &grid,
            &species,
            &spec(PlacementPattern::UniformRandom { seed: 9 }),
            &mut b,
        )
        .unwrap();
        assert!(random.cell_max - random.cell_min > 0.2, "{random:?}");
        // Same seed, same parcels.
        let mut c = Parcels::new();
        place(
            &grid,
            &species,
            &spec(PlacementPattern::StratifiedRandom { seed: 9 }),
            &mut c,
        )
        .unwrap();
        assert_eq!(a, c);
    }

    #[test]
    fn stratified_counts_follow_overlap_volume() {
        // A region ending half way through the last cell along x: that cell
        // gets half a share; the total is exact.
        let grid = Grid::from_extent([4, 1, 1], [4.0, 1.0, 1.0], [0.0; 3]).unwrap();
        let region = BoxRegion {
            min: [0.0; 3],
            max: [3.5, 1.0, 1.0],
        };
        let counts: Vec<usize> = stratified_counts(&grid, &region, 7)
            .iter()
            .map(|c| c.2)
            .collect();
        assert_eq!(counts, vec![2, 2, 2, 1]);
        let boxes = stratified_counts(&grid, &region, 7);
        assert_eq!(boxes[3].0, [3.0, 0.0, 0.0]);
        assert_eq!(boxes[3].1, [3.5, 1.0, 1.0]);
        // 10 over 3.5 cells: shares 2.857 × 3 and 1.429; floors 2,2,2,1 and
        // the three largest remainders (0.857 each) take the 3 left.
        let counts: Vec<usize> = stratified_counts(&grid, &region, 10)
            .iter()
            .map(|c| c.2)
            .collect();
        assert_eq!(counts, vec![3, 3, 3, 1]);
    }

    #[test]
    fn misaligned_lattice_is_rejected() {
        let grid = Grid::from_extent([10, 1, 1], [1.0; 3], [0.0; 3]).unwrap();
        let err = place(
            &grid,
            &sand(1e-3, 1000.0),
            &Placement {
                region: BoxRegion {
                    min: [0.05, 0.0, 0.0],
                    max: [1.0, 1.0, 1.0],
                },
                volume_fraction: 0.2,
                parcel_count: 100,
                species: 0,
                velocity: [0.0; 3],
                pattern: PlacementPattern::Lattice,
            },
            &mut Parcels::new(),
        )
        .unwrap_err();
        assert!(
            matches!(err, ParticleError::LatticeNotAligned { axis: "x", .. }),
            "{err}"
        );
    }
}
