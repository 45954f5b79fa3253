//! Coulomb friction in a packed bed that rests on a boundary (issue 9).
//!
//! The paper's particle stress (Eq. 33) is a normal stress of θp alone:
//! a packed region is held only where ∇τ points against the net force, so a
//! bed at rest must settle into the one θp profile whose gradient carries
//! its weight, and the discreteness of the parcels keeps breaking that
//! profile. A bed of sand below minimum fluidization then never comes to
//! rest: a tenth of its parcels fall for a step wherever the gathered ∇τ
//! does not point up and are stopped the step after (an rms speed of
//! 2e−3 m/s in the still bed of issue 9, docs/verification.md). A real
//! packed bed is held by friction at its contacts, whatever its θp profile.
//!
//! [`Friction`] adds that friction where a bed rests on the boundary and
//! its contacts carry a real share of its weight, and only there, so that
//! it cannot hold a bed that the gas lifts or stirs (MFiX's finding: a cure
//! for overpacking that froze fluidized beds). Column by column along
//! gravity, each step:
//!
//! 1. **The resting network.** From the floor up, the cells that are at
//!    rest (their parcels' mass-weighted rms speed is below one step of free
//!    fall, |g|Δt) and packed (θp ≥ `onset`); the top cell may be loose (a
//!    bed's surface layer). The first cell that is neither ends it: a slug
//!    falling through a bubbling bed, or one carried on fluidized emulsion,
//!    does not rest on the floor.
//! 2. **The load.** A cell is pressed by the non-stress forces on its
//!    parcels (gravity, pressure gradient and drag: Σ m (ũp − uⁿ)/Δt along
//!    gravity, ũp of Eq. 38). The contact pressure σ (Pa) of a network cell
//!    is the pressing force of the network cells above it and half of its
//!    own, per unit area, never below zero: small at the surface, rising
//!    with depth as in a column of sand. A cell lifted by the gas adds a
//!    negative press.
//! 3. **A real share.** Friction acts where σ is at least `min_load_share`
//!    of the weight it stands for (the same cells' m|g| per area): a bed the
//!    gas carries to within that share, near minimum fluidization, is left
//!    to the gas.
//!
//! A particle pressed by σ on its projected area π r² can take a friction
//! force of up to μ σ π r², so friction can change its velocity relative to
//! the boundary it rests on (at rest) by up to
//!
//! Δu_max = Δt · (3/4) μ σ / (ρp r) / (1 + Δt D)
//!
//! per step ([`friction_capacity`]; the 1/(1 + ΔtD) as in Eq. 39, since
//! implicit drag takes up part of any impulse within the step). The update
//! applies it to ũp before the limiter ([`apply_friction`]): slower motion
//! is stopped (static friction), faster motion slowed by Δu_max (sliding).

use glam::DVec3;
use mppic_grid::Grid;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{in_range, ParticleError};
use crate::lanes::{Real, V3};
use crate::parcels::{CellSort, Parcels, Species};

/// Coulomb friction at the contacts of a packed bed resting on a boundary
/// (see the [module documentation](self)).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Friction {
    /// The friction coefficient μ = tan φ (dimensionless, (0, 10]; dry sand
    /// about 0.5–0.7).
    pub coefficient: f64,
    /// The θp from which a cell counts as packed, so that it can pass its
    /// load on down a column (dimensionless, [0, θcp)).
    pub onset: f64,
    /// The smallest share of the weight above a cell (and half its own)
    /// that its contacts must carry for friction to act there
    /// (dimensionless, [0, 1); default 0.1): a bed the gas carries to
    /// within a tenth of its weight, near minimum fluidization, is left to
    /// the gas.
    #[serde(default = "default_load_share")]
    pub min_load_share: f64,
}

fn default_load_share() -> f64 {
    0.1
}

impl Friction {
    /// Check 0 < μ ≤ 10 and 0 ≤ onset < `close_pack`.
    pub fn validate(&self, close_pack: f64) -> Result<(), ParticleError> {
        in_range(
            "friction.coefficient",
            self.coefficient,
            1e-12,
            10.0,
            "0 < μ ≤ 10",
        )?;
        in_range(
            "friction.onset",
            self.onset,
            0.0,
            (close_pack - 1e-9).max(0.0),
            "0 ≤ onset < θcp",
        )?;
        in_range(
            "friction.min_load_share",
            self.min_load_share,
            0.0,
            1.0 - 1e-9,
            "0 ≤ share < 1",
        )?;
        Ok(())
    }
}

/// The largest velocity change friction can make in one step (m/s):
/// Δt (3/4) μ σ / (ρp r) / (1 + Δt D), for contact pressure `load` σ (Pa),
/// particle density ρp (kg/m³), radius r (m) and drag coefficient D (1/s).
/// Zero for σ ≤ 0; finite for any finite input.
#[inline]
pub fn friction_capacity(
    coefficient: f64,
    load: f64,
    density: f64,
    radius: f64,
    drag: f64,
    dt: f64,
) -> f64 {
    friction_capacity_of(coefficient, load, density, radius, drag, dt)
}

/// [`friction_capacity`] for one parcel or a block in lanes.
#[inline(always)]
pub(crate) fn friction_capacity_of<T: Real>(
    coefficient: f64,
    load: T,
    density: T,
    radius: T,
    drag: T,
    dt: f64,
) -> T {
    let (zero, dt) = (T::splat(0.0), T::splat(dt));
    let implicit = T::splat(1.0) / (T::splat(1.0) + (drag * dt).clamp(zero, T::splat(1e300)));
    let capacity = dt * implicit * T::splat(0.75) * T::splat(coefficient) * load
        / (density * radius).max(T::splat(f64::MIN_POSITIVE));
    // NaN and non-positive loads hold nothing.
    let holds_nothing = load.is_nan() | load.le(zero);
    T::select(holds_nothing, zero, capacity.min(T::splat(f64::MAX)))
}

/// ũp after friction (m/s), in the frame of the boundary the bed rests on
/// (at rest): unchanged for `capacity` 0, zero when |ũp| ≤ `capacity`,
/// otherwise shortened by `capacity` along itself.
#[inline]
pub fn apply_friction(u_tilde: DVec3, capacity: f64) -> DVec3 {
    apply_friction_of(u_tilde.into(), capacity).into()
}

/// [`apply_friction`] for one parcel or a block in lanes.
#[inline(always)]
pub(crate) fn apply_friction_of<T: Real>(u_tilde: V3<T>, capacity: T) -> V3<T> {
    let zero = T::splat(0.0);
    let speed = u_tilde.length();
    let shortened = u_tilde.scale(T::splat(1.0) - capacity / speed);
    let slowed = V3::select(speed.le(capacity), V3::zero(), shortened);
    V3::select(capacity.is_nan() | capacity.le(zero), u_tilde, slowed)
}

/// The contact pressure σ per cell (Pa) that [`Friction`] reads: steps 1–3
/// of the [module documentation](self), measured at the start of each step
/// from the parcels sorted by cell and their ũp. Buffers are kept between
/// steps.
#[derive(Debug, Clone, Default)]
pub struct ContactLoad {
    /// σ per cell (Pa), zero where the cell is not grounded.
    load: Vec<f64>,
    /// Σ m (ũp − uⁿ)·ĝ / Δt per cell (N): the pressing force.
    press: Vec<f64>,
    /// Σ m |g| per cell (N).
    weight: Vec<f64>,
    /// Whether the cell's parcels are at rest.
    resting: Vec<bool>,
}

impl ContactLoad {
    /// Empty buffers (sized by the first [`measure`](Self::measure)).
    pub fn new() -> Self {
        Self::default()
    }

    /// σ per cell (Pa), in the grid's cell order.
    pub fn as_slice(&self) -> &[f64] {
        &self.load
    }

    /// σ of `cell` (Pa).
    #[inline]
    pub fn at(&self, cell: usize) -> f64 {
        self.load[cell]
    }

    /// Measure σ for this step. `sorter` must hold the sort of `parcels`
    /// as they are now; `drag_velocity` is each parcel's ũp (Eq. 38);
    /// `volume_fraction` is θp per cell. Gravity picks the column axis (the
    /// axis it mostly points along) and the floor (the side it points to);
    /// with no gravity nothing is pressed and σ is zero everywhere.
    #[allow(clippy::too_many_arguments)]
    pub fn measure(
        &mut self,
        grid: &Grid,
        sorter: &CellSort,
        parcels: &Parcels,
        species: &[Species],
        drag_velocity: &[DVec3],
        volume_fraction: &[f64],
        gravity: DVec3,
        dt: f64,
        onset: f64,
        min_load_share: f64,
    ) {
        let cells = grid.cell_count();
        self.load.clear();
        self.load.resize(cells, 0.0);
        self.press.resize(cells, 0.0);
        self.weight.resize(cells, 0.0);
        self.resting.resize(cells, false);
        let g = gravity.length();
        if g.is_nan() || g <= 0.0 || dt.is_nan() || dt <= 0.0 {
            return;
        }
        let down = gravity / g;
        // 1. The pressing force and the weight of each cell, summed in
        // sorted order.
        self.press
            .par_iter_mut()
            .zip(self.weight.par_iter_mut())
            .zip(self.resting.par_iter_mut())
            .enumerate()
            .for_each(|(cell, ((press, weight), resting))| {
                let (mut p, mut w, mut e) = (0.0, 0.0, 0.0);
                for n in sorter.cell_range(cell) {
                    let m = parcels.parcel_mass(n, species);
                    let u = parcels.velocity[n];
                    p += m * (drag_velocity[n] - u).dot(down);
                    w += m;
                    e += m * u.length_squared();
                }
                *press = p / dt;
                *weight = w * g;
                // At rest: its parcels move slower (mass-weighted rms) than
                // one step of free fall.
                *resting = e <= w * (g * dt).powi(2);
            });
        // 2–3. Column by column along gravity.
        let axis = (0..3)
            .max_by(|&a, &b| gravity[a].abs().total_cmp(&gravity[b].abs()))
            .unwrap_or(2);
        let toward_lower = gravity[axis] < 0.0;
        let (b, c) = ((axis + 1) % 3, (axis + 2) % 3);
        let n = grid.cells();
        let h = grid.spacing();
        let area = h[b] * h[c];
        let column = n[axis];
        let mut ijk = [0usize; 3];
        for i in 0..n[b] {
            for j in 0..n[c] {
                ijk[b] = i;
                ijk[c] = j;
                // s = 0 is the floor cell of the column.
                let mut cell = |s: usize| {
                    ijk[axis] = if toward_lower { s } else { column - 1 - s };
                    grid.cell_index(ijk[0], ijk[1], ijk[2])
                };
                // The resting contact network: cells at rest and packed
                // from the floor up (the top one may be loose); the first
                // that is not ends it.
                let mut chain = 0;
                let mut below_packed = true;
                while chain < column {
                    let q = cell(chain);
                    let packed = volume_fraction[q] >= onset;
                    let above_packed =
                        chain + 1 < column && volume_fraction[cell(chain + 1)] >= onset;
                    if !self.resting[q] || !(packed || (below_packed && !above_packed)) {
                        break;
                    }
                    below_packed = packed;
                    chain += 1;
                }
                // From the top of the network down: what presses above the
                // cell and half of its own, against the weight of the same.
                let (mut press, mut weight) = (0.0f64, 0.0f64);
                for s in (0..chain).rev() {
                    let q = cell(s);
                    let load = (press + 0.5 * self.press[q]).max(0.0) / area;
                    let carried = (weight + 0.5 * self.weight[q]) / area;
                    if load > 0.0 && load >= min_load_share * carried {
                        self.load[q] = load;
                    }
                    press = (press + self.press[q]).max(0.0);
                    weight += self.weight[q];
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn capacity_is_the_coulomb_bound_on_the_projected_area() {
        // μ σ π r² over (4/3) π r³ ρp, times Δt, over 1 + ΔtD.
        let (mu, sigma, rho, r, d, dt) = (0.5, 100.0, 2500.0, 250e-6, 10.0, 1e-3);
        let force = mu * sigma * std::f64::consts::PI * r * r;
        let mass = 4.0 / 3.0 * std::f64::consts::PI * r.powi(3) * rho;
        let expected = force / mass * dt / (1.0 + d * dt);
        let got = friction_capacity(mu, sigma, rho, r, d, dt);
        assert!(
            (got - expected).abs() <= 1e-14 * expected,
            "{got} {expected}"
        );
        assert_eq!(friction_capacity(mu, 0.0, rho, r, d, dt), 0.0);
        assert_eq!(friction_capacity(mu, -5.0, rho, r, d, dt), 0.0);
        assert_eq!(friction_capacity(mu, f64::NAN, rho, r, d, dt), 0.0);
        assert!(friction_capacity(mu, 1e300, rho, 1e-300, 0.0, 1.0).is_finite());
    }

    #[test]
    fn friction_stops_slow_motion_and_slows_fast_motion() {
        let u = DVec3::new(3.0, 0.0, -4.0);
        assert_eq!(apply_friction(u, 0.0), u);
        assert_eq!(apply_friction(u, 5.0), DVec3::ZERO);
        assert_eq!(apply_friction(u, 6.0), DVec3::ZERO);
        let slowed = apply_friction(u, 2.0);
        assert!(
            (slowed - DVec3::new(1.8, 0.0, -2.4)).length() < 1e-15,
            "{slowed}"
        );
    }

    /// A 1 × 1 × 6 column of 1 cm cells, one parcel of mass m per cell
    /// with a non-zero `pressed`, moving at `speed` (m/s, down) and pressed
    /// down by a = `pressed` (ũp − uⁿ = −a Δt ẑ; a < 0 lifts it); θp per
    /// cell as given; `min_load_share` 0.1. Returns σ and the pressure
    /// m|g|/A of one cell's weight.
    fn column(theta: [f64; 6], pressed: [f64; 6], speed: [f64; 6]) -> (ContactLoad, f64) {
        let grid = Grid::from_extent([1, 1, 6], [0.01, 0.01, 0.06], [0.0; 3]).unwrap();
        let species = [Species {
            name: "sand".into(),
            density: 2500.0,
            radius: crate::RadiusDistribution::Single { radius: 1e-3 },
        }];
        let (dt, count) = (1e-3, 10.0);
        let mut parcels = Parcels::with_capacity(6);
        let mut tilde = Vec::new();
        // Pushed top first, so that the sort has work to do.
        for k in (0..6).rev() {
            if pressed[k] != 0.0 {
                let x = DVec3::new(0.005, 0.005, 0.01 * k as f64 + 0.005);
                parcels.push(x, DVec3::new(0.0, 0.0, -speed[k]), 1e-3, count, 0);
            }
        }
        let mut sorter = CellSort::new();
        sorter.sort(&grid, &mut parcels);
        for n in 0..parcels.len() {
            let k = (parcels.position[n].z / 0.01) as usize;
            tilde.push(parcels.velocity[n] - DVec3::new(0.0, 0.0, pressed[k] * dt));
        }
        let mut load = ContactLoad::new();
        let gravity = DVec3::new(0.0, 0.0, -9.81);
        load.measure(
            &grid, &sorter, &parcels, &species, &tilde, &theta, gravity, dt, 0.4, 0.1,
        );
        let mass = parcels.parcel_mass(0, &species);
        (load, mass * 9.81 / 1e-4)
    }

    #[test]
    fn a_resting_column_carries_its_pressing_weight_down_to_the_floor() {
        // Three packed cells and a loose surface cell, empty above, each
        // pressed by half its weight (a = g/2): σ = (k + 1/2) × W/2.
        let half = 9.81 / 2.0;
        let (load, w) = column(
            [0.58, 0.58, 0.58, 0.2, 0.0, 0.0],
            [half, half, half, half, 0.0, 0.0],
            [0.0; 6],
        );
        let expected = [1.75 * w, 1.25 * w, 0.75 * w, 0.25 * w, 0.0, 0.0];
        for (k, e) in expected.iter().enumerate() {
            assert!(
                (load.at(k) - e).abs() <= 1e-12 * w,
                "cell {k}: {} vs {e}",
                load.at(k)
            );
        }
        // A cell the gas lifts by a quarter of its weight takes that off
        // the load below it; the network it sits in still rests.
        let (load, w) = column(
            [0.58, 0.58, 0.58, 0.58, 0.0, 0.0],
            [half, -9.81 / 4.0, half, half, 0.0, 0.0],
            [0.0; 6],
        );
        assert!(
            (load.at(1) - 0.875 * w).abs() <= 1e-12 * w,
            "{}",
            load.at(1)
        );
        assert!((load.at(0) - 1.0 * w).abs() <= 1e-12 * w, "{}", load.at(0));
    }

    #[test]
    fn a_gap_a_moving_cell_or_a_carried_bed_holds_nothing_above_it() {
        let half = 9.81 / 2.0;
        // A loose cell with a packed one above is a gap, not a surface: only
        // the floor cell rests on the floor, with only its own press.
        let (load, w) = column(
            [0.58, 0.2, 0.58, 0.58, 0.0, 0.0],
            [half, half, half, half, 0.0, 0.0],
            [0.0; 6],
        );
        assert!((load.at(0) - 0.25 * w).abs() <= 1e-12 * w, "{}", load.at(0));
        assert!(
            load.as_slice()[1..].iter().all(|&s| s == 0.0),
            "{:?}",
            load.as_slice()
        );
        // A cell moving faster than one step of free fall (9.81e-3 m/s) is
        // not at rest: the network ends below it.
        let (load, _) = column([0.58; 6], [half; 6], [0.0, 0.0, 0.02, 0.0, 0.0, 0.0]);
        assert!(
            load.at(0) > 0.0 && load.at(1) > 0.0,
            "{:?}",
            load.as_slice()
        );
        assert!(
            load.as_slice()[2..].iter().all(|&s| s == 0.0),
            "{:?}",
            load.as_slice()
        );
        // ... but one slower than that is.
        let (load, _) = column([0.58; 6], [half; 6], [0.0, 0.0, 0.009, 0.0, 0.0, 0.0]);
        assert!(
            load.as_slice().iter().all(|&s| s > 0.0),
            "{:?}",
            load.as_slice()
        );
        // Gas carrying 95 % of the weight: σ is 5 % of it, under the 10 %
        // share, and friction is left out.
        let (load, _) = column([0.58; 6], [0.05 * 9.81; 6], [0.0; 6]);
        assert!(
            load.as_slice().iter().all(|&s| s == 0.0),
            "{:?}",
            load.as_slice()
        );
        // No gravity: nothing is pressed.
        let grid = Grid::from_extent([1, 1, 2], [0.01, 0.01, 0.02], [0.0; 3]).unwrap();
        let mut load = ContactLoad::new();
        let parcels = Parcels::with_capacity(0);
        let mut sorter = CellSort::new();
        let mut empty = parcels.clone();
        sorter.sort(&grid, &mut empty);
        load.measure(
            &grid,
            &sorter,
            &parcels,
            &[],
            &[],
            &[0.6, 0.6],
            DVec3::ZERO,
            1e-3,
            0.4,
            0.1,
        );
        assert_eq!(load.as_slice(), &[0.0, 0.0]);
    }

    #[test]
    fn validation_names_the_field_and_range() {
        let ok = Friction {
            coefficient: 0.5,
            onset: 0.4,
            min_load_share: 0.1,
        };
        assert!(ok.validate(0.6).is_ok());
        let bad = [
            (Friction { onset: 0.6, ..ok }, "friction.onset"),
            (
                Friction {
                    coefficient: 0.0,
                    ..ok
                },
                "friction.coefficient",
            ),
            (
                Friction {
                    min_load_share: 1.0,
                    ..ok
                },
                "friction.min_load_share",
            ),
        ];
        for (friction, field) in bad {
            let e = friction.validate(0.6).unwrap_err();
            assert!(e.to_string().contains(field), "{e}");
        }
    }
}
