//! Particle normal stress τ (Pa) and its gradient on the grid, Sec. IV.C.
//!
//! The stress is an isotropic continuum pressure of the particle phase,
//! computed at cell centres from the mapped θp and differenced onto the
//! three face sets; the coupling loop interpolates the face gradients to
//! parcels for Eq. (39). A case that names no stress model holds `None`
//! (`Option<StressModel>`) and skips this whole stage.

use glam::DVec3;
use mppic_grid::{Axis, CellField, FaceFields, Grid};
use serde::{Deserialize, Serialize};

use crate::error::{in_range, positive, ParticleError};
use crate::parcels::{CellSort, Parcels, Species};

/// Snider's guard ε of Eq. (33), "on the order of 10⁻⁷".
pub const DEFAULT_EPSILON: f64 = 1e-7;

fn default_epsilon() -> f64 {
    DEFAULT_EPSILON
}

/// The guarded close-pack distance of Eq. (33), max[θcp − θp, ε(1 − θp)],
/// floored at ε² so that past θp = 1 (where ε(1 − θp) ≤ 0 would make τ
/// negative or infinite) the stress stays positive, finite and increasing.
#[inline]
fn guarded_gap(gap: f64, theta: f64, epsilon: f64) -> f64 {
    gap.max(epsilon * (1.0 - theta)).max(epsilon * epsilon)
}

/// Harris & Crighton (1994) as extended by Snider, Eq. (33):
///
/// τ = Ps θp^β / max[θcp − θp, ε(1 − θp)]   (Pa).
///
/// The denominator is further floored at ε² (see the module source) so an
/// overpacked cell with θp ≥ 1 still gets a finite, positive stress.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HarrisCrighton {
    /// The pressure constant Ps (Pa).
    pub solid_pressure: f64,
    /// The exponent β (Auzerais et al. recommend 2 ≤ β ≤ 5; must be ≥ 1).
    pub exponent: f64,
    /// The close-pack volume fraction θcp (dimensionless, in (0, 1)).
    pub close_pack: f64,
    /// The guard ε of the denominator (default 1e-7).
    #[serde(default = "default_epsilon")]
    pub epsilon: f64,
}

/// Check 0 < θcp < 1 and 0 < ε < 1, shared by both stress models.
fn validate_close_pack(close_pack: f64, epsilon: f64) -> Result<(), ParticleError> {
    in_range(
        "stress.close_pack",
        close_pack,
        1e-6,
        1.0 - 1e-6,
        "0 < θcp < 1",
    )?;
    in_range("stress.epsilon", epsilon, 1e-300, 1.0 - 1e-12, "0 < ε < 1")?;
    Ok(())
}

impl HarrisCrighton {
    /// Check Ps > 0, β ≥ 1, 0 < θcp < 1, 0 < ε < 1.
    pub fn validate(&self) -> Result<(), ParticleError> {
        positive("stress.solid_pressure", self.solid_pressure)?;
        in_range("stress.exponent", self.exponent, 1.0, 1e3, "β ≥ 1")?;
        validate_close_pack(self.close_pack, self.epsilon)
    }

    /// τ(θp) of Eq. (33) (Pa). Negative θp is read as 0.
    #[inline]
    pub fn stress(&self, theta_p: f64) -> f64 {
        let t = theta_p.max(0.0);
        let gap = guarded_gap(self.close_pack - t, t, self.epsilon);
        self.solid_pressure * t.powf(self.exponent) / gap
    }

    /// dτ/dθp of Eq. (33) (Pa), on whichever branch of the max is active:
    /// Ps[β θ^(β−1)/g + θ^β/(g²)·(−dg/dθ)], with g = θcp − θ (dg/dθ = −1) or
    /// g = ε(1 − θ) (dg/dθ = −ε), and dg/dθ = 0 on the ε² floor.
    pub fn derivative(&self, theta_p: f64) -> f64 {
        let t = theta_p.max(0.0);
        let (eps, cp) = (self.epsilon, self.close_pack);
        let (gap, dgap) = if cp - t >= eps * (1.0 - t) && cp - t >= eps * eps {
            (cp - t, -1.0)
        } else if eps * (1.0 - t) >= eps * eps {
            (eps * (1.0 - t), -eps)
        } else {
            (eps * eps, 0.0)
        };
        let b = self.exponent;
        self.solid_pressure * (b * t.powf(b - 1.0) / gap - t.powf(b) * dgap / (gap * gap))
    }
}

/// Lun et al. (1984) kinetic-theory normal stress, Eqs. (34)–(36):
///
/// τ = [θp ρ̄p + θp² ρ̄p (1 + e) g0] Θ   (Pa),
/// g0 = 3/5 [1 − (θp/θcp)^(1/3)]⁻¹,
///
/// with Θ = ⟨C²⟩/3 the granular temperature (m²/s²) and ρ̄p the average
/// particle density of the cell, both from [`CellStatistics`]. The bracket
/// of g0 is guarded as Eq. (33)'s denominator is: max[·, ε(1 − θp), ε²].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Lun {
    /// The particle restitution coefficient e of Eq. (34) (in [0, 1]).
    pub restitution: f64,
    /// The close-pack volume fraction θcp (dimensionless, in (0, 1)).
    pub close_pack: f64,
    /// The guard ε of g0's bracket (default 1e-7).
    #[serde(default = "default_epsilon")]
    pub epsilon: f64,
}

impl Lun {
    /// Check 0 ≤ e ≤ 1, 0 < θcp < 1, 0 < ε < 1.
    pub fn validate(&self) -> Result<(), ParticleError> {
        in_range(
            "stress.restitution",
            self.restitution,
            0.0,
            1.0,
            "0 ≤ e ≤ 1",
        )?;
        validate_close_pack(self.close_pack, self.epsilon)
    }

    /// The radial distribution function g0(θp), Eq. (36), guarded.
    #[inline]
    pub fn radial_distribution(&self, theta_p: f64) -> f64 {
        let t = theta_p.max(0.0);
        let gap = guarded_gap(1.0 - (t / self.close_pack).cbrt(), t, self.epsilon);
        0.6 / gap
    }

    /// τ of Eq. (34) (Pa) from θp, the mean particle density ρ̄p (kg/m³) and
    /// the granular temperature Θ (m²/s²).
    #[inline]
    pub fn stress(&self, theta_p: f64, mean_density: f64, granular_temperature: f64) -> f64 {
        let t = theta_p.max(0.0);
        let g0 = self.radial_distribution(t);
        (t * mean_density + t * t * mean_density * (1.0 + self.restitution) * g0)
            * granular_temperature.max(0.0)
    }
}

/// The particle normal stress model a case file names.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum StressModel {
    /// Eq. (33).
    HarrisCrighton(HarrisCrighton),
    /// Eqs. (34)–(36).
    Lun(Lun),
}

impl StressModel {
    /// Check the model's parameters.
    pub fn validate(&self) -> Result<(), ParticleError> {
        match self {
            StressModel::HarrisCrighton(m) => m.validate(),
            StressModel::Lun(m) => m.validate(),
        }
    }

    /// The close-pack volume fraction θcp of the model.
    pub fn close_pack(&self) -> f64 {
        match self {
            StressModel::HarrisCrighton(m) => m.close_pack,
            StressModel::Lun(m) => m.close_pack,
        }
    }

    /// Whether the model needs [`CellStatistics`] (granular temperature).
    pub fn needs_statistics(&self) -> bool {
        matches!(self, StressModel::Lun(_))
    }
}

/// Per-cell parcel statistics: mass, mass-averaged velocity, average particle
/// density and granular temperature Θ = ⟨C²⟩/3 (Eq. 35), from parcels sorted
/// by cell. Buffers are reused between steps.
#[derive(Debug, Clone, Default)]
pub struct CellStatistics {
    /// Particle mass in the cell Σ n m (kg).
    pub mass: Vec<f64>,
    /// Mass-averaged parcel velocity Σ n m u / Σ n m (m/s); zero in empty cells.
    pub mean_velocity: Vec<DVec3>,
    /// Average particle density Σ n m / Σ n V (kg/m³); zero in empty cells.
    pub mean_density: Vec<f64>,
    /// Granular temperature Θ = ⟨|u − ū|²⟩/3, mass-weighted (m²/s²).
    pub granular_temperature: Vec<f64>,
}

impl CellStatistics {
    /// Empty statistics; buffers grow on first use.
    pub fn new() -> Self {
        Self::default()
    }

    /// Accumulate over the cells of `grid` from `parcels`, which `sort` has
    /// just sorted (nearest-cell assignment; two passes per cell, so the
    /// spread is computed about the exact cell mean).
    pub fn accumulate(
        &mut self,
        grid: &Grid,
        parcels: &Parcels,
        species: &[Species],
        sort: &CellSort,
    ) {
        let cells = grid.cell_count();
        for v in [
            &mut self.mass,
            &mut self.mean_density,
            &mut self.granular_temperature,
        ] {
            v.clear();
            v.resize(cells, 0.0);
        }
        self.mean_velocity.clear();
        self.mean_velocity.resize(cells, DVec3::ZERO);
        if sort.cell_offsets().len() != cells + 1 {
            return;
        }
        for c in 0..cells {
            let range = sort.cell_range(c);
            if range.is_empty() {
                continue;
            }
            let (mut m, mut vol, mut mu) = (0.0, 0.0, DVec3::ZERO);
            for i in range.clone() {
                let mi = parcels.parcel_mass(i, species);
                m += mi;
                vol += parcels.parcel_volume(i);
                mu += mi * parcels.velocity[i];
            }
            if m <= 0.0 {
                continue;
            }
            let mean = mu / m;
            let mut spread = 0.0;
            for i in range {
                spread +=
                    parcels.parcel_mass(i, species) * (parcels.velocity[i] - mean).length_squared();
            }
            self.mass[c] = m;
            self.mean_velocity[c] = mean;
            self.mean_density[c] = if vol > 0.0 { m / vol } else { 0.0 };
            self.granular_temperature[c] = spread / (3.0 * m);
        }
    }
}

/// Fill `tau` (Pa) with the model's stress of the cell volume fractions
/// `theta_p`. The Lun model reads `statistics` and fails without it.
pub fn fill_stress(
    model: &StressModel,
    theta_p: &CellField,
    statistics: Option<&CellStatistics>,
    tau: &mut CellField,
) -> Result<(), ParticleError> {
    match model {
        StressModel::HarrisCrighton(m) => {
            for (t, &th) in tau.as_mut_slice().iter_mut().zip(theta_p.as_slice()) {
                *t = m.stress(th);
            }
        }
        StressModel::Lun(m) => {
            let s = statistics.ok_or(ParticleError::MissingStatistics)?;
            if s.mass.len() != theta_p.len() {
                return Err(ParticleError::MissingStatistics);
            }
            for (c, (t, &th)) in tau
                .as_mut_slice()
                .iter_mut()
                .zip(theta_p.as_slice())
                .enumerate()
            {
                *t = m.stress(th, s.mean_density[c], s.granular_temperature[c]);
            }
        }
    }
    Ok(())
}

/// The stress gradient ∂τ/∂x_a on the faces normal to each axis a (Pa/m).
///
/// Interior faces: (τ_R − τ_L)/h_a. Boundary faces (walls and openings
/// alike) copy the first interior face (constant extrapolation of the
/// gradient), so a parcel in the half cell next to a wall is still
/// supported by the bed's stress; with one cell along an axis there is no
/// interior face and the gradient is zero.
pub fn stress_gradient(grid: &Grid, tau: &CellField, gradient: &mut FaceFields) {
    let n = grid.cells();
    let tau = tau.as_slice();
    for axis in Axis::ALL {
        let a = axis.index();
        let h = grid.h(axis);
        let (values, dims) = gradient.component_mut(axis);
        let cell_stride = [1, n[0], n[0] * n[1]][a];
        for k in 0..dims[2] {
            for j in 0..dims[1] {
                for i in 0..dims[0] {
                    let f = [i, j, k];
                    // The face's index along `a`, moved off the boundary.
                    let ia = f[a].clamp(1, n[a].max(2) - 1);
                    let mut cell = f;
                    cell[a] = ia;
                    let value = if n[a] < 2 {
                        0.0
                    } else {
                        let r = grid.cell_index(cell[0], cell[1], cell[2]);
                        (tau[r] - tau[r - cell_stride]) / h
                    };
                    values[i + dims[0] * (j + dims[1] * k)] = value;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hc() -> HarrisCrighton {
        HarrisCrighton {
            solid_pressure: 10.0,
            exponent: 2.0,
            close_pack: 0.6,
            epsilon: 1e-7,
        }
    }

    #[test]
    fn harris_crighton_hand_values() {
        let m = hc();
        m.validate().unwrap();
        // θ = 0.5: 10·0.25/0.1 = 25 Pa; dτ/dθ = 10(2·0.5/0.1 + 0.25/0.01) = 350.
        assert!((m.stress(0.5) - 25.0).abs() < 1e-12);
        assert!((m.derivative(0.5) - 350.0).abs() < 1e-9);
        // θ = 0.59: 10·0.3481/0.01 = 348.1; dτ/dθ = 10(1.18/0.01 + 0.3481/1e-4) = 35 990.
        assert!((m.stress(0.59) - 348.1).abs() < 1e-9);
        assert!((m.derivative(0.59) - 35_990.0).abs() < 1e-8);
        // θ = 0.61: the ε branch, g = 1e-7·0.39 = 3.9e-8:
        // τ = 10·0.3721/3.9e-8 = 9.541 0256e7; dτ/dθ = 10(1.22/g + 0.3721·1e-7/g²).
        let g = 1e-7 * 0.39;
        assert!((m.stress(0.61) / (3.721 / g) - 1.0).abs() < 1e-12);
        let d = 10.0 * (1.22 / g + 0.3721 * 1e-7 / (g * g));
        assert!((m.derivative(0.61) / d - 1.0).abs() < 1e-12);
    }

    #[test]
    fn harris_crighton_derivative_matches_difference() {
        let m = hc();
        for th in [0.05, 0.3, 0.55, 0.599, 0.62, 0.9] {
            let h = 1e-7 * th;
            let fd = (m.stress(th + h) - m.stress(th - h)) / (2.0 * h);
            assert!(
                (fd / m.derivative(th) - 1.0).abs() < 1e-4,
                "θ {th}: {fd} vs {}",
                m.derivative(th)
            );
        }
    }

    #[test]
    fn overpacked_stress_is_finite_positive_increasing() {
        let m = hc();
        let mut last = 0.0;
        for th in [0.6, 0.8, 0.999_999_99, 1.0, 1.5, 3.7, 12.0] {
            let t = m.stress(th);
            assert!(t.is_finite() && t > 0.0 && t >= last, "θ {th}: {t}");
            assert!(m.derivative(th).is_finite());
            last = t;
        }
    }

    #[test]
    fn lun_limits() {
        let m = Lun {
            restitution: 0.9,
            close_pack: 0.6,
            epsilon: 1e-7,
        };
        // Dilute: τ → θ ρ Θ (ideal gas of particles).
        let t = m.stress(1e-6, 2500.0, 0.01);
        assert!((t / (1e-6 * 2500.0 * 0.01) - 1.0).abs() < 1e-4);
        // g0 at θ = θcp/8: 3/5 / (1 − 1/2) = 1.2.
        assert!((m.radial_distribution(0.075) - 1.2).abs() < 1e-12);
        assert!(m.stress(5.0, 2500.0, 1.0).is_finite());
    }

    #[test]
    fn gradient_on_faces_with_wall_extrapolation() {
        let grid = Grid::new([4, 3, 2], [0.5, 1.0, 2.0], [0.0; 3]).unwrap();
        // τ = 3x + 2y² + z: x-gradient 3 everywhere; y one-sided differences.
        let tau = CellField::from_fn(&grid, |i, j, k| {
            let c = grid.cell_centre(i, j, k);
            3.0 * c.x + 2.0 * c.y * c.y + c.z
        });
        let mut g = FaceFields::zeros(&grid);
        stress_gradient(&grid, &tau, &mut g);
        assert!(g.x.as_slice().iter().all(|v| (v - 3.0).abs() < 1e-12));
        // y-faces: interior j = 1 between centres 0.5 and 1.5: 2(2.25 − 0.25)/1 = 4.
        assert!((g.y.at(2, 1, 1) - 4.0).abs() < 1e-12);
        assert!(
            (g.y.at(2, 0, 1) - 4.0).abs() < 1e-12,
            "wall copies first interior"
        );
        assert!((g.y.at(2, 3, 1) - g.y.at(2, 2, 1)).abs() < 1e-12);
        assert!(g.z.as_slice().iter().all(|v| (v - 1.0).abs() < 1e-12));
    }

    #[test]
    fn statistics_give_mean_and_granular_temperature() {
        let grid = Grid::new([2, 1, 1], [1.0; 3], [0.0; 3]).unwrap();
        let species = vec![Species {
            name: "s".into(),
            density: 1000.0,
            radius: crate::parcels::RadiusDistribution::Single { radius: 1e-3 },
        }];
        let mut p = Parcels::new();
        p.push(
            DVec3::new(0.5, 0.5, 0.5),
            DVec3::new(1.0, 0.0, 0.0),
            1e-3,
            1.0,
            0,
        );
        p.push(
            DVec3::new(0.5, 0.5, 0.5),
            DVec3::new(-1.0, 0.0, 0.0),
            1e-3,
            1.0,
            0,
        );
        p.push(
            DVec3::new(1.5, 0.5, 0.5),
            DVec3::new(0.0, 2.0, 0.0),
            1e-3,
            3.0,
            0,
        );
        let mut sort = CellSort::new();
        sort.sort(&grid, &mut p);
        let mut s = CellStatistics::new();
        s.accumulate(&grid, &p, &species, &sort);
        assert!(s.mean_velocity[0].length() < 1e-15);
        assert!((s.granular_temperature[0] - 1.0 / 3.0).abs() < 1e-15);
        assert_eq!(s.granular_temperature[1], 0.0);
        assert_eq!(s.mean_velocity[1], DVec3::new(0.0, 2.0, 0.0));
        assert!((s.mean_density[1] - 1000.0).abs() < 1e-9);
        let theta = CellField::filled(&grid, 0.3);
        let mut tau = CellField::zeros(&grid);
        let lun = StressModel::Lun(Lun {
            restitution: 0.9,
            close_pack: 0.6,
            epsilon: 1e-7,
        });
        assert_eq!(
            fill_stress(&lun, &theta, None, &mut tau),
            Err(ParticleError::MissingStatistics)
        );
        fill_stress(&lun, &theta, Some(&s), &mut tau).unwrap();
        assert!(tau.at(0, 0, 0) > 0.0 && tau.at(1, 0, 0) == 0.0);
    }
}
