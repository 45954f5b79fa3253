//! Overpack relief: a grid-level projection that keeps the parcels' volume
//! fraction under a ceiling just above close pack (issue 9; not in the
//! paper).
//!
//! ## Why
//!
//! The paper holds close pack with Harris–Crighton's stress (Eq. 33) and the
//! limiter of Eqs. (40)–(41), parcel by parcel. Two things let a cell pass
//! close pack all the same (docs/verification.md, sessions 7 and 8):
//!
//! - In the walls' frame (Ūp = 0, the frame that holds problem C's settled
//!   bed) the limiter can only slow a parcel down, never speed it up, so a
//!   dense plug rising through a bubbling bed cannot be pulled apart by its
//!   own stress: u_τ = 0 for every parcel that already moves the way the
//!   stress pushes (Fig. 1's particle C).
//! - Parcels that the limiter stops collect in sheets about one step's
//!   travel thick, and a sheet crossing a cell centre gives that cell its
//!   whole weight (Eq. 17): a corner cell of the bubbling bed went from
//!   θp 0.61 to 0.685 in 20 ms with no parcel coming in.
//!
//! ## What
//!
//! After each step's move, with θp mapped (Eq. 17), the excess of every
//! cell whose parcels move (faster, mass-weighted rms, than one step of
//! free fall) above the ceiling θmax = `ceiling` · θcp,
//!
//! e_i = θp,i − θmax   where θp,i − θmax > `tolerance`, else 0,
//!
//! takes one implicit (backward-Euler) diffusion step on the cells, closed
//! at the box's faces:
//!
//! (1 + κ N_i) e*_i − κ Σ_j e*_j = e_i,
//!
//! over the N_i neighbours j of cell i, with κ = [`DIFFUSION`]. The flux
//! q = κ (e*_i − e*_j) across the face from i to j is volume fraction
//! moved from i to j, so Σ_j q_ij = e_i − e*_i: what a cell gives up, its
//! neighbours receive. Parcels next to the face carry it by moving
//!
//! d = q h / θf   (m, θf the two cells' mean θp, capped at
//! [`MAX_SHIFT`] h),
//!
//! which the coupling loop interpolates to each parcel with the face
//! operators (Eqs. 20, 22) and adds to its position. Velocities are left
//! alone: the relief is a projection of positions, like the position
//! correction of position-based dynamics, not a force. A few passes (θp
//! re-mapped between them) per step.
//!
//! Cells whose parcels rest are left alone. Overpacking is made by moving
//! parcels; a bed at rest (held by friction or the limiter's stops) keeps
//! whatever θp its placement gave it, and moving its parcels would move a
//! bed that rests. Measured on the full still bed of issue 9 (U = 0.1 m/s,
//! seeded at θp 0.58 with cells up to 0.80): relieving every cell,
//! resting or not, before and during the run took one loose column off
//! its friction network in the first steps, and the bed then slid for
//! more than a second (rms speed 1.6e−3 m/s over 1–3 s, limit 1e−3);
//! relieving only moving cells leaves it untouched (the relief acts in
//! none of its steps).
//!
//! OpenFOAM's implicit packing model (MPPICFoam, `PackingModels::Implicit`)
//! does the same with the whole of θp: one backward-Euler step of
//! dα/dt = ∇·(Δt τ′(α)/ρp ∇α) whose flux is applied to the parcels. That
//! moves parcels in any bed with a θp gradient. Here only the excess over
//! the ceiling diffuses.
//!
//! ## The ceiling
//!
//! Just above θcp, inside the ε regime of Eq. (33) where τ is large and
//! smooth, rather than at θcp, where Eq. (33)'s denominator switches to its
//! ε guard and τ jumps by four orders of magnitude between neighbours.
//! Measured on the quick still bed of issue 9 with a relief that also
//! acted on resting cells: a ceiling of 0.98 θcp made the bed creep (rms
//! speed 3.6e−2 m/s at 1 s), 1.0 θcp left many cells at θcp and the bed
//! settled for 0.9 s, 1.05 θcp let it rest from the first step. Hence the
//! default 1.05.

use glam::DVec3;
use mppic_grid::{Axis, FaceFields, Grid};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{in_range, ParticleError};
use crate::parcels::{CellSort, Parcels, Species};

/// κ of the diffusion step (dimensionless, per face): with κ = 1 an
/// isolated overpacked cell inside the box gives up about 6/7 of its
/// excess in one pass, a sixth of it through each face.
pub const DIFFUSION: f64 = 1.0;

/// Jacobi sweeps of the diffusion step (the flux is computed from the
/// swept e*, so what one cell gives another receives whether or not the
/// sweeps have converged; 30 sweeps leave about 1 % of the error at κ = 1).
pub const SWEEPS: usize = 30;

/// The largest displacement of one pass, as a fraction of the cell size
/// along the face normal. It also keeps every parcel inside the box: the
/// displacement is zero on the box's faces and interpolated linearly from
/// them, so a parcel at distance s from a face moves at most `MAX_SHIFT` · s
/// toward it.
pub const MAX_SHIFT: f64 = 0.25;

/// The smallest θf a face's displacement is divided by (dimensionless).
pub const MIN_FACE_FRACTION: f64 = 0.05;

/// The overpack relief of a case (see the [module documentation](self)).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OverpackRelief {
    /// The ceiling θmax as a multiple of the stress model's θcp
    /// (dimensionless, [1, 1.5]; default 1.05).
    #[serde(default = "default_ceiling")]
    pub ceiling: f64,
    /// How far above the ceiling a cell must be to be relieved
    /// (θp, [0, 0.05]; default 0.003): a bed a hair above the ceiling is
    /// left at rest.
    #[serde(default = "default_tolerance")]
    pub tolerance: f64,
    /// Passes per step, θp re-mapped after each (1–20; default 3); they
    /// stop early once no moving cell is above the ceiling. Three passes
    /// take a falling cell from θp 0.9 to the ceiling in about four steps.
    #[serde(default = "default_passes")]
    pub passes: u32,
}

fn default_ceiling() -> f64 {
    1.05
}

fn default_tolerance() -> f64 {
    0.003
}

fn default_passes() -> u32 {
    3
}

impl Default for OverpackRelief {
    fn default() -> Self {
        Self {
            ceiling: default_ceiling(),
            tolerance: default_tolerance(),
            passes: default_passes(),
        }
    }
}

impl OverpackRelief {
    /// Check 1 ≤ ceiling ≤ 1.5, 0 ≤ tolerance ≤ 0.05 and 1 ≤ passes ≤ 20.
    pub fn validate(&self) -> Result<(), ParticleError> {
        in_range(
            "relief.ceiling",
            self.ceiling,
            1.0,
            1.5,
            "1 ≤ ceiling ≤ 1.5 (a multiple of θcp)",
        )?;
        in_range(
            "relief.tolerance",
            self.tolerance,
            0.0,
            0.05,
            "0 ≤ tolerance ≤ 0.05",
        )?;
        in_range(
            "relief.passes",
            f64::from(self.passes),
            1.0,
            20.0,
            "1 ≤ passes ≤ 20",
        )?;
        Ok(())
    }

    /// θmax (dimensionless) for a model with close pack `close_pack`.
    pub fn ceiling_fraction(&self, close_pack: f64) -> f64 {
        self.ceiling * close_pack
    }
}

/// The relief's grid state: the excess, its diffused value and the face
/// displacement, reused every pass.
#[derive(Debug, Clone)]
pub struct ReliefField {
    /// Whether each cell's parcels move (see [`ReliefField::mark_moving`]).
    moving: Vec<bool>,
    excess: Vec<f64>,
    diffused: Vec<f64>,
    sweep: Vec<f64>,
    displacement: FaceFields,
}

impl ReliefField {
    /// Zeroed state for `grid`, every cell counted as moving until
    /// [`ReliefField::mark_moving`] says otherwise.
    pub fn new(grid: &Grid) -> Self {
        let cells = grid.cell_count();
        Self {
            moving: vec![true; cells],
            excess: vec![0.0; cells],
            diffused: vec![0.0; cells],
            sweep: vec![0.0; cells],
            displacement: FaceFields::zeros(grid),
        }
    }

    /// The displacement of the last [`ReliefField::solve`] on each face set
    /// (m; the x component on x-faces and so on), zero on the box's faces.
    pub fn displacement(&self) -> &FaceFields {
        &self.displacement
    }

    /// The excess of the last solve per cell (dimensionless θp).
    pub fn excess(&self) -> &[f64] {
        &self.excess
    }

    /// Which cells hold moving parcels: those whose parcels' mass-weighted
    /// rms speed is above one step of free fall, |g|Δt (friction's test of
    /// a cell at rest, `crate::friction`; with no gravity, any motion).
    /// Only they are relieved: a cell whose parcels all rest is not being
    /// packed, and moving its parcels would move a bed that rests. `sorter`
    /// must hold the sort of `parcels` as they are now.
    pub fn mark_moving(
        &mut self,
        sorter: &CellSort,
        parcels: &Parcels,
        species: &[Species],
        gravity: DVec3,
        dt: f64,
    ) {
        let rest = (gravity.length() * dt).powi(2);
        self.moving
            .par_iter_mut()
            .enumerate()
            .for_each(|(cell, moving)| {
                let (mut energy, mut mass) = (0.0, 0.0);
                for n in sorter.cell_range(cell) {
                    let m = parcels.parcel_mass(n, species);
                    energy += m * parcels.velocity[n].length_squared();
                    mass += m;
                }
                *moving = energy > mass * rest;
            });
    }

    /// One pass's grid part: the excess of `theta` (cell θp, in the grid's
    /// cell order) above `ceiling` (θmax) by more than `tolerance` in the
    /// cells marked moving, its diffusion step and the face displacement.
    /// Returns the number of cells relieved; with none, the displacement is
    /// zero everywhere and nothing else is computed.
    pub fn solve(&mut self, grid: &Grid, theta: &[f64], ceiling: f64, tolerance: f64) -> usize {
        assert_eq!(theta.len(), grid.cell_count(), "θp of another grid");
        let mut relieved = 0;
        for ((e, &t), &moving) in self.excess.iter_mut().zip(theta).zip(&self.moving) {
            let over = t - ceiling;
            *e = if moving && over > tolerance {
                relieved += 1;
                over
            } else {
                0.0
            };
        }
        if relieved == 0 {
            self.displacement.fill(0.0);
            return 0;
        }
        self.diffuse(grid);
        self.face_displacement(grid, theta);
        relieved
    }

    /// Jacobi sweeps of (1 + κ N_i) e*_i − κ Σ_j e*_j = e_i, walls closed.
    fn diffuse(&mut self, grid: &Grid) {
        let n = grid.cells();
        let stride = [1, n[0], n[0] * n[1]];
        self.diffused.copy_from_slice(&self.excess);
        for _ in 0..SWEEPS {
            for k in 0..n[2] {
                for j in 0..n[1] {
                    for i in 0..n[0] {
                        let c = grid.cell_index(i, j, k);
                        let ijk = [i, j, k];
                        let (mut sum, mut faces) = (0.0, 0.0);
                        for a in 0..3 {
                            if ijk[a] > 0 {
                                sum += self.diffused[c - stride[a]];
                                faces += 1.0;
                            }
                            if ijk[a] + 1 < n[a] {
                                sum += self.diffused[c + stride[a]];
                                faces += 1.0;
                            }
                        }
                        self.sweep[c] =
                            (self.excess[c] + DIFFUSION * sum) / (1.0 + DIFFUSION * faces);
                    }
                }
            }
            std::mem::swap(&mut self.diffused, &mut self.sweep);
        }
    }

    /// d = κ (e*_lower − e*_upper) h / θf on every interior face, capped.
    fn face_displacement(&mut self, grid: &Grid, theta: &[f64]) {
        let n = grid.cells();
        let stride = [1, n[0], n[0] * n[1]];
        for axis in Axis::ALL {
            let a = axis.index();
            let h = grid.h(axis);
            let (values, dims) = self.displacement.component_mut(axis);
            for k in 0..dims[2] {
                for j in 0..dims[1] {
                    for i in 0..dims[0] {
                        let f = [i, j, k];
                        let out = &mut values[i + dims[0] * (j + dims[1] * k)];
                        if f[a] == 0 || f[a] >= n[a] {
                            // The box's faces: closed.
                            *out = 0.0;
                            continue;
                        }
                        let upper = grid.cell_index(i, j, k);
                        let lower = upper - stride[a];
                        let flux = DIFFUSION * (self.diffused[lower] - self.diffused[upper]);
                        *out = if flux == 0.0 {
                            0.0
                        } else {
                            let theta_f =
                                (0.5 * (theta[lower] + theta[upper])).max(MIN_FACE_FRACTION);
                            (flux / theta_f).clamp(-MAX_SHIFT, MAX_SHIFT) * h
                        };
                    }
                }
            }
        }
    }

    /// The volume fraction each cell gives up in the last solve,
    /// Σ_j q_ij (dimensionless θp; negative where a cell receives), from
    /// the face fluxes before the displacement cap.
    pub fn given_up(&self, grid: &Grid) -> Vec<f64> {
        let n = grid.cells();
        let stride = [1, n[0], n[0] * n[1]];
        let mut out = vec![0.0; grid.cell_count()];
        for k in 0..n[2] {
            for j in 0..n[1] {
                for i in 0..n[0] {
                    let c = grid.cell_index(i, j, k);
                    let ijk = [i, j, k];
                    for a in 0..3 {
                        if ijk[a] > 0 {
                            out[c] += DIFFUSION * (self.diffused[c] - self.diffused[c - stride[a]]);
                        }
                        if ijk[a] + 1 < n[a] {
                            out[c] += DIFFUSION * (self.diffused[c] - self.diffused[c + stride[a]]);
                        }
                    }
                }
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(n: usize) -> Grid {
        Grid::new([n; 3], [0.01; 3], [0.0; 3]).unwrap()
    }

    fn face_value(field: &FaceFields, axis: Axis, f: [usize; 3]) -> f64 {
        let (values, dims) = field.component(axis);
        values[f[0] + dims[0] * (f[1] + dims[1] * f[2])]
    }

    #[test]
    fn below_the_ceiling_nothing_moves() {
        let g = grid(4);
        let mut relief = ReliefField::new(&g);
        let theta = vec![0.6; g.cell_count()];
        assert_eq!(relief.solve(&g, &theta, 0.63, 0.0), 0);
        for axis in Axis::ALL {
            assert!(relief
                .displacement()
                .component(axis)
                .0
                .iter()
                .all(|&d| d == 0.0));
        }
        // A hair above the ceiling, inside the tolerance: still nothing.
        let theta = vec![0.632; g.cell_count()];
        assert_eq!(relief.solve(&g, &theta, 0.63, 0.003), 0);
    }

    #[test]
    fn one_overpacked_cell_gives_to_its_six_neighbours() {
        let g = grid(5);
        let mut theta = vec![0.5; g.cell_count()];
        let centre = g.cell_index(2, 2, 2);
        theta[centre] = 0.7;
        let mut relief = ReliefField::new(&g);
        assert_eq!(relief.solve(&g, &theta, 0.63, 0.0), 1);
        let d = relief.displacement();
        // Outward through all six faces, the same distance each way.
        let out = face_value(d, Axis::X, [3, 2, 2]);
        assert!(out > 0.0);
        for (axis, lower, upper) in [
            (Axis::X, [2, 2, 2], [3, 2, 2]),
            (Axis::Y, [2, 2, 2], [2, 3, 2]),
            (Axis::Z, [2, 2, 2], [2, 2, 3]),
        ] {
            assert!((face_value(d, axis, upper) - out).abs() < 1e-15);
            assert!((face_value(d, axis, lower) + out).abs() < 1e-15);
        }
        // By hand: the cell's balance gives 6q = e − e*₀ for the flux q per
        // face, and e*₀ = (e + κ Σ e*_j)/(1 + 6κ) ≥ e/7 at κ = 1 (the
        // neighbours' e*_j ≥ 0), so q ≤ e/7 and the face moves at most
        // (e/7) h / θf; the neighbours' e*_j are small, so close to it.
        let e = 0.7 - 0.63;
        let theta_f = 0.6;
        let most = e / 7.0 * 0.01 / theta_f;
        assert!(
            out <= most * (1.0 + 1e-12) && out > 0.8 * most,
            "{out} vs {most}"
        );
        // What the cell gives up, its neighbours receive.
        let given = relief.given_up(&g);
        let total: f64 = given.iter().sum();
        assert!(total.abs() < 1e-15, "{total}");
        assert!(given[centre] > 0.8 * e && given[centre] < e);
    }

    #[test]
    fn the_box_faces_are_closed() {
        let g = grid(3);
        let mut theta = vec![0.0; g.cell_count()];
        theta[g.cell_index(0, 0, 0)] = 0.9;
        let mut relief = ReliefField::new(&g);
        assert_eq!(relief.solve(&g, &theta, 0.6, 0.0), 1);
        let d = relief.displacement();
        for axis in Axis::ALL {
            let (values, dims) = d.component(axis);
            let a = axis.index();
            for k in 0..dims[2] {
                for j in 0..dims[1] {
                    for i in 0..dims[0] {
                        let f = [i, j, k];
                        if f[a] == 0 || f[a] == dims[a] - 1 {
                            assert_eq!(values[i + dims[0] * (j + dims[1] * k)], 0.0);
                        }
                    }
                }
            }
        }
        // The corner cell gives to its three neighbours only; nothing is
        // lost through the walls.
        let total: f64 = relief.given_up(&g).iter().sum();
        assert!(total.abs() < 1e-15);
        assert!(face_value(d, Axis::X, [1, 0, 0]) > 0.0);
    }

    #[test]
    fn one_pass_moves_at_most_a_quarter_cell() {
        let g = Grid::new([2, 1, 1], [0.02, 0.01, 0.01], [0.0; 3]).unwrap();
        // Into an empty neighbour (θf at its floor): the cap holds.
        let theta = [1.0, 0.0];
        let mut relief = ReliefField::new(&g);
        assert_eq!(relief.solve(&g, &theta, 0.6, 0.0), 1);
        let shift = face_value(relief.displacement(), Axis::X, [1, 0, 0]);
        assert_eq!(shift, MAX_SHIFT * 0.02);
    }

    #[test]
    fn only_cells_whose_parcels_move_are_relieved() {
        use crate::parcels::RadiusDistribution;
        let g = Grid::new([2, 1, 1], [0.01; 3], [0.0; 3]).unwrap();
        let species = [Species {
            name: "sand".into(),
            density: 2500.0,
            radius: RadiusDistribution::Single { radius: 2.5e-4 },
        }];
        let (gravity, dt) = (DVec3::new(0.0, 0.0, -10.0), 1e-3);
        // |g|Δt = 0.01 m/s. Cell 0: a parcel at rest and one at 0.012 m/s,
        // the same mass, so the rms speed is 0.0085 m/s: at rest. Cell 1:
        // one parcel at 0.0101 m/s: moving.
        let mut parcels = Parcels::new();
        parcels.push(
            DVec3::new(0.002, 0.005, 0.005),
            DVec3::ZERO,
            2.5e-4,
            10.0,
            0,
        );
        let slow = DVec3::new(0.0, 0.0, -0.012);
        parcels.push(DVec3::new(0.004, 0.005, 0.005), slow, 2.5e-4, 10.0, 0);
        let fast = DVec3::new(0.0101, 0.0, 0.0);
        parcels.push(DVec3::new(0.015, 0.005, 0.005), fast, 2.5e-4, 10.0, 0);
        let mut sort = CellSort::new();
        sort.sort(&g, &mut parcels);
        let mut relief = ReliefField::new(&g);
        relief.mark_moving(&sort, &parcels, &species, gravity, dt);
        // Both cells overpacked: only the moving one is relieved.
        assert_eq!(relief.solve(&g, &[0.8, 0.8], 0.63, 0.0), 1);
        assert_eq!(relief.excess(), &[0.0, 0.8 - 0.63]);
        // With no gravity any motion counts.
        relief.mark_moving(&sort, &parcels, &species, DVec3::ZERO, dt);
        assert_eq!(relief.solve(&g, &[0.8, 0.8], 0.63, 0.0), 2);
    }

    #[test]
    fn validation_names_the_field_and_range() {
        assert!(OverpackRelief::default().validate().is_ok());
        let low = OverpackRelief {
            ceiling: 0.98,
            ..OverpackRelief::default()
        };
        let message = low.validate().unwrap_err().to_string();
        assert!(
            message.contains("relief.ceiling") && message.contains("1 ≤ ceiling"),
            "{message}"
        );
        let many = OverpackRelief {
            passes: 0,
            ..OverpackRelief::default()
        };
        assert!(many
            .validate()
            .unwrap_err()
            .to_string()
            .contains("relief.passes"));
        let nan = OverpackRelief {
            tolerance: f64::NAN,
            ..OverpackRelief::default()
        };
        assert!(nan.validate().is_err());
    }
}
