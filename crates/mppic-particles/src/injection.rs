//! Feeding parcels through an inlet patch (problem D's blow tube).
//!
//! Per step, each open face of the patch admits the particle volume
//! θp · u_n · A_open · Δt, with u_n the inward normal speed of the feed
//! velocity at the face (a fixed value, or the local gas velocity the
//! caller supplies) and A_open = open fraction × face area. The volume is
//! carried over between steps and emitted in parcels of the target
//! particles per parcel n with radii drawn from the species distribution,
//! so the long-run feed is exact. Each parcel is placed uniformly in the
//! volume swept through the open part of a face in the step (a face chosen
//! in proportion to its admitted volume; in-plane inside the patch region,
//! depth uniform in [0, u_n Δt] inward), moving at the feed velocity. Its
//! mass is counted as inflow.

use glam::DVec3;
use mppic_grid::{BoundaryLayout, Grid, PatchId, PatchRegion, Side};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::error::{in_range, positive, ParticleError};
use crate::ledger::MassLedger;
use crate::openings::region_contains;
use crate::parcels::{particle_volume, Parcels, Species};

/// The velocity parcels are fed at.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum InjectionVelocity {
    /// A fixed velocity (m/s).
    Fixed {
        /// The velocity (m/s).
        velocity: [f64; 3],
    },
    /// The local gas velocity at each face, supplied by the caller.
    ///
    /// The fed particles bring the gas speed with them for nothing: a
    /// momentum influx ρp θp u_n² per unit open area that no pressure pays.
    /// Where the feed is heavy that is not small: problem D's ρp θp = 828
    /// kg/m³ at 25 m/s brings 5·10⁵ Pa, fifty times its 10 kPa blow tube,
    /// the drag hands it to the gas, the faster gas feeds faster parcels,
    /// and the tube's gas ran away to hundreds of m/s.
    LocalGas,
    /// Fed at the volume rate of [`InjectionVelocity::LocalGas`] (θp times
    /// the local gas speed into the box), but entering at rest: the gas
    /// accelerates the fed particles through the implicit drag (Eq. 28)
    /// and pays their momentum, as the length of a real blow tube would.
    /// With it the mixture leaves problem D's tube at 6–7 m/s, near the
    /// 4.9 m/s that 10 kPa can give a mixture of density 829 kg/m³
    /// (√(2Δp/ρ_mix)), instead of running away.
    EntrainedByGas,
}

/// An inlet feed, as a case file gives it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InjectionSpec {
    /// The patch fed through (index into the boundary layout's patches).
    pub patch: PatchId,
    /// Species index of the fed particles.
    pub species: u16,
    /// Particle volume fraction of the feed θp (dimensionless, in (0, 1)).
    pub volume_fraction: f64,
    /// Feed velocity.
    pub velocity: InjectionVelocity,
    /// Target particles per parcel n (dimensionless, > 0).
    pub particles_per_parcel: f64,
    /// Seed of the placement and radius draws.
    pub seed: u64,
}

/// One open face of the patch.
#[derive(Debug, Clone, Copy)]
struct InletFace {
    /// In-plane lower corner and upper corner of the face ∩ patch bounds (m).
    lo: [f64; 2],
    hi: [f64; 2],
    /// Face centre (m), handed to the gas-velocity callback.
    centre: DVec3,
    /// Open area (m²).
    open_area: f64,
}

/// Rejection tries for a point in a circle patch before falling back to the
/// point of the face closest to the circle centre.
const MAX_TRIES: usize = 64;

/// The step-to-step state of an [`Injector`] (see [`Injector::state`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InjectorState {
    /// Admitted particle volume not yet a whole parcel (m³), as bits.
    pub carry: f64,
    /// Radius of the next parcel (m).
    pub next_radius: f64,
    /// The generator's seed.
    pub seed: [u8; 32],
    /// The generator's stream.
    pub stream: u64,
    /// The generator's position in its stream (32-bit words).
    pub word_pos: u128,
}

/// A running inlet feed: the spec, its RNG and reusable per-face buffers.
#[derive(Debug, Clone)]
pub struct Injector {
    spec: InjectionSpec,
    side: Side,
    region: PatchRegion,
    faces: Vec<InletFace>,
    /// Per face this step: cumulative admitted volume (m³).
    cumulative: Vec<f64>,
    /// Per face this step: feed velocity (m/s).
    face_velocity: Vec<DVec3>,
    carry: f64,
    next_radius: f64,
    rng: ChaCha8Rng,
    depth_limit: f64,
}

impl Injector {
    /// Set up a feed through `spec.patch` of `layout`.
    pub fn new(
        grid: &Grid,
        layout: &BoundaryLayout,
        species: &[Species],
        spec: InjectionSpec,
    ) -> Result<Self, ParticleError> {
        in_range(
            "injection.volume_fraction",
            spec.volume_fraction,
            0.0,
            1.0,
            "0 ≤ θp ≤ 1",
        )?;
        positive("injection.particles_per_parcel", spec.particles_per_parcel)?;
        let sp = species
            .get(spec.species as usize)
            .ok_or(ParticleError::UnknownSpecies {
                index: spec.species as usize,
                count: species.len(),
            })?;
        sp.validate()?;
        if let InjectionVelocity::Fixed { velocity } = spec.velocity {
            for v in velocity {
                in_range("injection.velocity", v, -1e300, 1e300, "a finite velocity")?;
            }
        }
        let patch =
            layout
                .patches()
                .get(spec.patch as usize)
                .ok_or(ParticleError::BadInjectionPatch {
                    patch: spec.patch as usize,
                    reason: "no such patch",
                })?;
        let (side, region) = (patch.side, patch.region);
        let [a, b] = side.plane_axes();
        let (na, nb, faces) = layout.side_faces(side);
        let (ha, hb) = (grid.h(a), grid.h(b));
        let o = grid.origin();
        let layer = grid.face_coordinate(side.axis(), side.face_layer(grid));
        let mut inlet = Vec::new();
        for ib in 0..nb {
            for ia in 0..na {
                let f = faces[ia + na * ib];
                if f.patch != Some(spec.patch) {
                    continue;
                }
                let mut lo = [o[a.index()] + ia as f64 * ha, o[b.index()] + ib as f64 * hb];
                let mut hi = [lo[0] + ha, lo[1] + hb];
                let mut centre = [0.0; 3];
                centre[a.index()] = lo[0] + 0.5 * ha;
                centre[b.index()] = lo[1] + 0.5 * hb;
                centre[side.axis().index()] = layer;
                let bounds = match region {
                    PatchRegion::Whole => None,
                    PatchRegion::Rectangle { min, max } => Some((min, max)),
                    PatchRegion::Circle { centre, radius } => Some((
                        [centre[0] - radius, centre[1] - radius],
                        [centre[0] + radius, centre[1] + radius],
                    )),
                };
                if let Some((min, max)) = bounds {
                    for c in 0..2 {
                        lo[c] = lo[c].max(min[c]);
                        hi[c] = hi[c].min(max[c]).max(lo[c]);
                    }
                }
                inlet.push(InletFace {
                    lo,
                    hi,
                    centre: DVec3::from_array(centre),
                    open_area: f.open_fraction * ha * hb,
                });
            }
        }
        if inlet.is_empty() {
            return Err(ParticleError::BadInjectionPatch {
                patch: spec.patch as usize,
                reason: "it opens no boundary face",
            });
        }
        let mut rng = ChaCha8Rng::seed_from_u64(spec.seed);
        let next_radius = sp.radius.sample(&mut rng);
        let n = inlet.len();
        Ok(Self {
            spec,
            side,
            region,
            faces: inlet,
            cumulative: vec![0.0; n],
            face_velocity: vec![DVec3::ZERO; n],
            carry: 0.0,
            next_radius,
            rng,
            depth_limit: 0.999 * grid.extent()[side.axis().index()],
        })
    }

    /// The spec this feed runs.
    pub fn spec(&self) -> &InjectionSpec {
        &self.spec
    }

    /// Particle volume admitted but not yet emitted as a parcel (m³).
    pub fn carried_volume(&self) -> f64 {
        self.carry
    }

    /// What the feed carries from step to step (for checkpoints): the
    /// admitted volume not yet a whole parcel, the next parcel's radius and
    /// the generator's position.
    pub fn state(&self) -> InjectorState {
        InjectorState {
            carry: self.carry,
            next_radius: self.next_radius,
            seed: self.rng.get_seed(),
            stream: self.rng.get_stream(),
            word_pos: self.rng.get_word_pos(),
        }
    }

    /// Continue from a saved [`InjectorState`]: the next steps feed exactly
    /// the parcels the saved feed would have fed.
    pub fn restore(&mut self, state: &InjectorState) {
        self.carry = state.carry;
        self.next_radius = state.next_radius;
        let mut rng = ChaCha8Rng::from_seed(state.seed);
        rng.set_stream(state.stream);
        rng.set_word_pos(state.word_pos);
        self.rng = rng;
    }

    /// Feed one step of length `dt` (s): append the new parcels to `parcels`
    /// and their mass to `ledger.inflow`; returns how many were added.
    /// `gas_velocity(face centre)` is called once per open face when the
    /// feed velocity is [`InjectionVelocity::LocalGas`] or
    /// [`InjectionVelocity::EntrainedByGas`] (never otherwise).
    pub fn inject(
        &mut self,
        species: &[Species],
        dt: f64,
        mut gas_velocity: impl FnMut(DVec3) -> DVec3,
        parcels: &mut Parcels,
        ledger: &mut MassLedger,
    ) -> usize {
        let axis = self.side.axis().index();
        let inward = -self.side.outward_sign();
        let mut total = 0.0;
        for (f, face) in self.faces.iter().enumerate() {
            let u = match self.spec.velocity {
                InjectionVelocity::Fixed { velocity } => DVec3::from_array(velocity),
                InjectionVelocity::LocalGas | InjectionVelocity::EntrainedByGas => {
                    gas_velocity(face.centre)
                }
            };
            let un = u.to_array()[axis] * inward;
            let admitted = if un > 0.0 && un.is_finite() && dt > 0.0 {
                self.spec.volume_fraction * un * face.open_area * dt
            } else {
                0.0
            };
            total += admitted;
            self.cumulative[f] = total;
            self.face_velocity[f] = u;
        }
        let feeding = total > 0.0;
        if !feeding {
            return 0;
        }
        self.carry += total;
        let sp = &species[self.spec.species as usize];
        let n = self.spec.particles_per_parcel;
        let mut added = 0;
        while self.carry >= n * particle_volume(self.next_radius) {
            let r = self.next_radius;
            self.carry -= n * particle_volume(r);
            let pick = self.rng.random::<f64>() * total;
            let f = self
                .cumulative
                .partition_point(|&c| c <= pick)
                .min(self.faces.len() - 1);
            let u = self.face_velocity[f];
            let un = u.to_array()[axis] * inward;
            let depth = (self.rng.random::<f64>() * un * dt).min(self.depth_limit);
            let [pa, pb] = self.point_in_face(f);
            let mut x = self.faces[f].centre.to_array();
            let [a, b] = self.side.plane_axes();
            x[a.index()] = pa;
            x[b.index()] = pb;
            x[axis] += inward * depth;
            let velocity = match self.spec.velocity {
                InjectionVelocity::EntrainedByGas => DVec3::ZERO,
                _ => u,
            };
            parcels.push(DVec3::from_array(x), velocity, r, n, self.spec.species);
            ledger.inflow += n * sp.density * particle_volume(r);
            added += 1;
            self.next_radius = sp.radius.sample(&mut self.rng);
        }
        added
    }

    /// A uniform point in the open part of face `f` (in-plane coordinates).
    fn point_in_face(&mut self, f: usize) -> [f64; 2] {
        let face = self.faces[f];
        let draw = |rng: &mut ChaCha8Rng| {
            [
                face.lo[0] + rng.random::<f64>() * (face.hi[0] - face.lo[0]),
                face.lo[1] + rng.random::<f64>() * (face.hi[1] - face.lo[1]),
            ]
        };
        match self.region {
            PatchRegion::Whole | PatchRegion::Rectangle { .. } => draw(&mut self.rng),
            PatchRegion::Circle { centre, .. } => {
                for _ in 0..MAX_TRIES {
                    let p = draw(&mut self.rng);
                    if region_contains(&self.region, p) {
                        return p;
                    }
                }
                [
                    centre[0].clamp(face.lo[0], face.hi[0]),
                    centre[1].clamp(face.lo[1], face.hi[1]),
                ]
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::parcels::RadiusDistribution;
    use mppic_grid::{BoundaryKind, Patch};

    fn jet() -> (Grid, BoundaryLayout, Vec<Species>) {
        let grid = Grid::from_extent([24, 24, 14], [0.27, 0.27, 0.17], [0.0; 3]).unwrap();
        let layout = BoundaryLayout::new(
            &grid,
            vec![Patch {
                name: "tube".into(),
                side: Side::ZMax,
                region: PatchRegion::Circle {
                    centre: [0.135, 0.135],
                    radius: 0.0075,
                },
                kind: BoundaryKind::PressureInlet { pressure: 1e4 },
            }],
        )
        .unwrap();
        let species = vec![Species {
            name: "sand".into(),
            density: 2760.0,
            radius: RadiusDistribution::TruncatedGaussian {
                mean: 127e-6,
                std_dev: 25e-6,
                min: 74e-6,
                max: 180e-6,
            },
        }];
        (grid, layout, species)
    }

    #[test]
    fn feed_volume_is_exact_and_parcels_land_in_the_tube() {
        let (grid, layout, species) = jet();
        let spec = InjectionSpec {
            patch: 0,
            species: 0,
            volume_fraction: 0.3,
            velocity: InjectionVelocity::Fixed {
                velocity: [0.0, 0.0, -5.0],
            },
            particles_per_parcel: 50.0,
            seed: 3,
        };
        let mut inj = Injector::new(&grid, &layout, &species, spec).unwrap();
        let mut parcels = Parcels::new();
        let mut ledger = MassLedger::new(&parcels, &species);
        let dt = 5e-5;
        let steps = 400;
        for _ in 0..steps {
            inj.inject(&species, dt, |_| DVec3::ZERO, &mut parcels, &mut ledger);
        }
        let area = std::f64::consts::PI * 0.0075f64.powi(2);
        let expected = 0.3 * 5.0 * area * dt * steps as f64;
        let fed = parcels.total_volume() + inj.carried_volume();
        assert!((fed / expected - 1.0).abs() < 1e-9, "{fed} vs {expected}");
        ledger.recount(&parcels, &species);
        ledger.check(1e-12).unwrap();
        for (i, x) in parcels.position.iter().enumerate() {
            let (dx, dy) = (x.x - 0.135, x.y - 0.135);
            assert!(
                dx * dx + dy * dy <= 0.0075f64.powi(2) * (1.0 + 1e-12),
                "{x}"
            );
            assert!(x.z <= 0.17 && x.z >= 0.17 - 5.0 * dt - 1e-15);
            assert!((74e-6..=180e-6).contains(&parcels.radius[i]));
        }
        // Same seed, same parcels.
        let mut again = Injector::new(&grid, &layout, &species, spec).unwrap();
        let mut p2 = Parcels::new();
        for _ in 0..steps {
            again.inject(&species, dt, |_| DVec3::ZERO, &mut p2, &mut ledger);
        }
        assert_eq!(parcels, p2);
    }

    #[test]
    fn local_gas_flowing_out_feeds_nothing() {
        let (grid, layout, species) = jet();
        let spec = InjectionSpec {
            patch: 0,
            species: 0,
            volume_fraction: 0.3,
            velocity: InjectionVelocity::LocalGas,
            particles_per_parcel: 1.0,
            seed: 0,
        };
        let mut inj = Injector::new(&grid, &layout, &species, spec).unwrap();
        let mut parcels = Parcels::new();
        let mut ledger = MassLedger::default();
        let added = inj.inject(
            &species,
            1e-3,
            |_| DVec3::new(0.0, 0.0, 2.0),
            &mut parcels,
            &mut ledger,
        );
        assert_eq!(added, 0);
        let added = inj.inject(
            &species,
            1e-3,
            |_| DVec3::new(0.0, 0.0, -25.0),
            &mut parcels,
            &mut ledger,
        );
        assert!(added > 0);
        assert!(parcels.velocity.iter().all(|v| v.z == -25.0));
    }

    #[test]
    fn entrained_feed_admits_the_local_gas_rate_at_rest() {
        // The same seed, steps and gas: the same parcels in the same
        // places as LocalGas (the volume admitted is θp u_n A Δt either
        // way, and the depth is drawn over u_n Δt), but every one at rest.
        let (grid, layout, species) = jet();
        let feed = |velocity| {
            let spec = InjectionSpec {
                patch: 0,
                species: 0,
                volume_fraction: 0.3,
                velocity,
                particles_per_parcel: 1.0,
                seed: 5,
            };
            let mut inj = Injector::new(&grid, &layout, &species, spec).unwrap();
            let mut parcels = Parcels::new();
            let mut ledger = MassLedger::default();
            for _ in 0..20 {
                inj.inject(
                    &species,
                    1e-4,
                    |_| DVec3::new(0.0, 0.0, -25.0),
                    &mut parcels,
                    &mut ledger,
                );
            }
            (parcels, ledger)
        };
        let (gas, gas_ledger) = feed(InjectionVelocity::LocalGas);
        let (rest, rest_ledger) = feed(InjectionVelocity::EntrainedByGas);
        assert!(gas.len() > 10, "{}", gas.len());
        assert_eq!(gas.position, rest.position);
        assert_eq!(gas.radius, rest.radius);
        assert_eq!(gas_ledger.inflow, rest_ledger.inflow);
        assert!(rest.velocity.iter().all(|v| *v == DVec3::ZERO));
        // The parcels lie in the slab the gas sweeps in a step, 2.5 mm.
        let top = grid.upper()[2];
        assert!(rest
            .position
            .iter()
            .all(|x| x.z <= top && x.z >= top - 25.0 * 1e-4));
    }
}
