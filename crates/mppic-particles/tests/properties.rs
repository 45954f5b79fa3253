//! Property tests: finite updates, walls that hold, exact mass bookkeeping.

use glam::DVec3;
use mppic_grid::{BoundaryKind, BoundaryLayout, Grid, Patch, PatchRegion, Side};
use mppic_particles::drag::{DragInputs, DragLaw, Snider2001Law};
use mppic_particles::friction::Friction;
use mppic_particles::injection::{InjectionSpec, InjectionVelocity, Injector};
use mppic_particles::update::{
    update_velocity, Gathered, MeanFreePath, MeanVelocity, ParcelProperties, StepConstants,
    StressLimiter, StressStage,
};
use mppic_particles::walls::{move_parcel, move_parcels, MoveOutcome, WallReflection};
use mppic_particles::{MassLedger, Parcels, RadiusDistribution, Species};
use proptest::prelude::*;

fn vec3(r: f64) -> impl Strategy<Value = DVec3> {
    (-r..r, -r..r, -r..r).prop_map(|(x, y, z)| DVec3::new(x, y, z))
}

fn mode() -> impl Strategy<Value = MeanVelocity> {
    prop_oneof![
        Just(MeanVelocity::Zero),
        Just(MeanVelocity::LocalMean),
        Just(MeanVelocity::GravityAware)
    ]
}

fn jet_box() -> (Grid, BoundaryLayout) {
    let grid = Grid::from_extent([6, 6, 4], [0.27, 0.27, 0.17], [0.0; 3]).unwrap();
    let layout = BoundaryLayout::new(
        &grid,
        vec![
            Patch {
                name: "tube".into(),
                side: Side::ZMax,
                region: PatchRegion::Circle {
                    centre: [0.135, 0.135],
                    radius: 0.03,
                },
                kind: BoundaryKind::PressureInlet { pressure: 1e4 },
            },
            Patch {
                name: "side".into(),
                side: Side::XMax,
                region: PatchRegion::Rectangle {
                    min: [0.0, 0.0],
                    max: [0.27, 0.1],
                },
                kind: BoundaryKind::PressureOpening { pressure: 0.0 },
            },
        ],
    )
    .unwrap();
    (grid, layout)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn update_is_finite_for_finite_input(
        u in vec3(1e3), uf in vec3(1e3), gp in vec3(1e7), gt in vec3(1e15), mean in vec3(1e3),
        theta in 0.0f64..5.0, drag in 0.0f64..1e7, dt in 1e-9f64..1.0,
        density in 1.0f64..2e4, radius in 1e-7f64..1e-2, gamma in 0.0f64..1.0,
        m in mode(), mfp in any::<bool>(), cp in 0.3f64..0.7, g in vec3(20.0),
        friction in any::<bool>(), mu in 1e-3f64..10.0, load in -1e9f64..1e12,
    ) {
        let stage = StressStage {
            limiter: StressLimiter {
                restitution: gamma,
                mean_velocity: m,
                mean_free_path: mfp.then(MeanFreePath::default),
                reaction: Default::default(),
            },
            close_pack: cp,
            friction: friction.then_some(Friction { coefficient: mu, onset: 0.0, min_load_share: 0.0 }),
        };
        let gathered = Gathered {
            fluid_velocity: uf, pressure_gradient: gp, stress_gradient: gt,
            volume_fraction: theta, mean_velocity: mean, contact_load: load,
        };
        let step = StepConstants { dt, gravity: g };
        let parcel = ParcelProperties { density, radius };
        for stress in [None, Some(&stage)] {
            let v = update_velocity(u, parcel, drag, &gathered, &step, stress);
            prop_assert!(v.is_finite(), "{v}");
        }
    }

    #[test]
    fn drag_is_finite_and_non_negative(
        slip in 0.0f64..1e5, theta_f in -2.0f64..1.0, radius in 1e-7f64..1e-2, density in 1.0f64..2e4,
    ) {
        let law = Snider2001Law { fluid_density: 1.2, fluid_viscosity: 1.8e-5 };
        let d = law.coefficient(&DragInputs { particle_density: density, radius, fluid_fraction: theta_f, slip_speed: slip });
        prop_assert!(d.is_finite() && d >= 0.0);
    }

    #[test]
    fn walls_never_let_a_parcel_out(
        fx in 0.0f64..=1.0, fy in 0.0f64..=1.0, fz in 0.0f64..=1.0,
        v in vec3(1e6), dt in 0.0f64..1.0, e in 0.0f64..=1.0, keep in 0.0f64..=1.0,
    ) {
        let (grid, layout) = jet_box();
        let walls = BoundaryLayout::walls(&grid);
        let ext = grid.extent();
        let x = DVec3::new(fx * ext[0], fy * ext[1], fz * ext[2]);
        let r = WallReflection { normal_restitution: e, tangential_retention: keep };
        let (xn, vn, out) = move_parcel(&grid, &walls, &r, x, v, dt);
        prop_assert_eq!(out, MoveOutcome::Inside);
        prop_assert!(grid.contains(xn) && vn.is_finite(), "{xn} {vn}");
        let (xn, vn, out) = move_parcel(&grid, &layout, &r, x, v, dt);
        prop_assert!(grid.contains(xn) && vn.is_finite(), "{xn} {vn} {out:?}");
    }

}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    #[test]
    fn mass_bookkeeping_is_exact(seed in any::<u64>(), steps in 1usize..20, speed in 0.0f64..50.0) {
        let (grid, layout) = jet_box();
        let species = vec![Species {
            name: "sand".into(), density: 2760.0,
            radius: RadiusDistribution::TruncatedGaussian { mean: 127e-6, std_dev: 25e-6, min: 74e-6, max: 180e-6 },
        }];
        let mut parcels = Parcels::new();
        let mut rng = seed;
        let mut next = || { rng = rng.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407); (rng >> 11) as f64 / (1u64 << 53) as f64 };
        for _ in 0..200 {
            let ext = grid.extent();
            let x = DVec3::new(next() * ext[0], next() * ext[1], next() * ext[2]);
            let v = DVec3::new(next() - 0.5, next() - 0.5, next() - 0.5) * 2.0 * speed;
            parcels.push(x, v, 1e-4 + 1e-4 * next(), 1.0 + 100.0 * next(), 0);
        }
        let mut ledger = MassLedger::new(&parcels, &species);
        let mut inj = Injector::new(&grid, &layout, &species, InjectionSpec {
            patch: 0, species: 0, volume_fraction: 0.3,
            velocity: InjectionVelocity::LocalGas, particles_per_parcel: 1e6, seed,
        }).unwrap();
        let dt = 5e-3;
        for _ in 0..steps {
            let gas = DVec3::new(0.0, 0.0, -speed * next());
            inj.inject(&species, dt, |_| gas, &mut parcels, &mut ledger);
            move_parcels(&grid, &layout, &WallReflection::default(), &mut parcels, &species, dt, &mut ledger);
            ledger.recount(&parcels, &species);
            prop_assert!(ledger.check(1e-12).is_ok(), "{:?}", ledger);
            prop_assert!(parcels.position.iter().all(|x| grid.contains(*x)));
        }
    }
}
