//! Property tests: finite updates, walls that hold, exact mass bookkeeping.

use glam::DVec3;
use mppic_grid::{BoundaryKind, BoundaryLayout, Grid, Patch, PatchRegion, Side};
use mppic_particles::drag::DRAG_LANES;
use mppic_particles::drag::{DragInputs, DragLaw, Snider2001Law};
use mppic_particles::friction::Friction;
use mppic_particles::injection::{InjectionSpec, InjectionVelocity, Injector};
use mppic_particles::simd::{lane_kind, LaneKind};
use mppic_particles::update::{
    split_block, split_from_drag_velocity, update_block, update_velocity, update_velocity_split,
    BlockLanes, Gathered, MeanFreePath, MeanVelocity, ParcelProperties, SplitVelocity,
    StepConstants, StressLimiter, StressStage,
};
use mppic_particles::walls::{move_block, move_parcel, move_parcels, MoveOutcome, WallReflection};
use mppic_particles::{MassLedger, Parcels, RadiusDistribution, Species};
use proptest::prelude::*;

fn vec3(r: f64) -> impl Strategy<Value = DVec3> {
    (-r..r, -r..r, -r..r).prop_map(|(x, y, z)| DVec3::new(x, y, z))
}

/// A value in (−r, r), or often one of the values where branches meet:
/// ±0, or ±1 (so that equal values meet in a min or max).
fn edgy(r: f64) -> impl Strategy<Value = f64> {
    prop_oneof![
        3 => -r..r,
        1 => Just(0.0),
        1 => Just(-0.0),
        1 => Just(1.0),
        1 => Just(-1.0),
    ]
}

fn edgy_vec3(r: f64) -> impl Strategy<Value = DVec3> {
    (edgy(r), edgy(r), edgy(r)).prop_map(|(x, y, z)| DVec3::new(x, y, z))
}

/// One parcel's inputs to the update: velocity, properties, D, gathered.
fn parcel_inputs() -> impl Strategy<Value = (DVec3, ParcelProperties, f64, Gathered)> {
    (
        edgy_vec3(10.0),
        (1.0f64..2e4, 1e-6f64..1e-3),
        prop_oneof![Just(0.0), 0.0f64..1e6],
        (
            edgy_vec3(10.0),
            edgy_vec3(1e4),
            edgy_vec3(1e6),
            edgy_vec3(10.0),
        ),
        (
            prop_oneof![Just(0.6), 0.0f64..0.7],
            prop_oneof![Just(0.0), -10.0f64..1e3],
        ),
    )
        .prop_map(
            |(u, (density, radius), drag, (uf, gp, gt, mean), (theta, load))| {
                let gathered = Gathered {
                    fluid_velocity: uf,
                    pressure_gradient: gp,
                    stress_gradient: gt,
                    volume_fraction: theta,
                    mean_velocity: mean,
                    contact_load: load,
                };
                (u, ParcelProperties { density, radius }, drag, gathered)
            },
        )
}

fn same_bits(a: &SplitVelocity, b: &SplitVelocity) -> bool {
    let bits = |s: &SplitVelocity| {
        [s.drag_velocity, s.velocity, s.contact, s.friction].map(|v| v.to_array().map(f64::to_bits))
    };
    bits(a) == bits(b)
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

    /// Eight parcels in SIMD lanes give each parcel the bits of its own
    /// scalar update, whatever the other lanes hold, with every stage
    /// option and at the values where the limiter's branches meet.
    #[test]
    fn lanes_are_the_scalar_update_bit_for_bit(
        block in proptest::collection::vec(parcel_inputs(), DRAG_LANES),
        gamma in prop_oneof![Just(0.0), 0.0f64..1.0], m in mode(), mfp in any::<bool>(),
        friction in any::<bool>(), stressed in any::<bool>(), g in edgy_vec3(20.0),
    ) {
        let stage = StressStage {
            limiter: StressLimiter {
                restitution: gamma,
                mean_velocity: m,
                mean_free_path: mfp.then(MeanFreePath::default),
                reaction: Default::default(),
            },
            close_pack: 0.6,
            friction: friction.then_some(Friction { coefficient: 0.5, onset: 0.0, min_load_share: 0.0 }),
        };
        let stress = stressed.then_some(&stage);
        let step = StepConstants { dt: 2e-3, gravity: g };
        let velocity: [DVec3; DRAG_LANES] = std::array::from_fn(|l| block[l].0);
        let parcels: [ParcelProperties; DRAG_LANES] = std::array::from_fn(|l| block[l].1);
        let drag: [f64; DRAG_LANES] = std::array::from_fn(|l| block[l].2);
        let gathered: [Gathered; DRAG_LANES] = std::array::from_fn(|l| block[l].3);
        // The portable lanes and the widest this CPU gives the update.
        for instructions in [LaneKind::Portable, lane_kind()] {
            let lanes = BlockLanes::for_code(instructions);
            let full = update_block(lanes, &velocity, &parcels, &drag, &gathered, &step, stress);
            let tilde = full.map(|s| s.drag_velocity);
            let split = split_block(lanes, &tilde, &parcels, &drag, &gathered, &step, stress);
            for l in 0..DRAG_LANES {
                let one = update_velocity_split(velocity[l], parcels[l], drag[l], &gathered[l], &step, stress);
                prop_assert!(same_bits(&full[l], &one), "{lanes:?}, lane {l}: {:?} against {:?}", full[l], one);
                let from = split_from_drag_velocity(tilde[l], parcels[l], drag[l], &gathered[l], &step, stress);
                prop_assert!(same_bits(&split[l], &from), "{lanes:?}, lane {l}: {:?} against {:?}", split[l], from);
            }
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

    /// Eight moves in lanes are each the bits of the parcel's own move:
    /// inside the box, onto a face, through walls and out of openings.
    #[test]
    fn move_block_is_move_parcel_bit_for_bit(
        at in proptest::collection::vec((edgy(1.0), edgy(1.0), edgy(1.0)), DRAG_LANES),
        speed in proptest::collection::vec(edgy_vec3(50.0), DRAG_LANES),
        dt in prop_oneof![Just(0.0), 1e-4f64..0.05],
    ) {
        let (grid, layout) = jet_box();
        let ext = grid.extent();
        // Fractions of the box in [−1, 1] folded to [0, 1], ends included.
        let position: [DVec3; DRAG_LANES] = std::array::from_fn(|l| {
            let (fx, fy, fz) = at[l];
            DVec3::new(fx.abs() * ext[0], fy.abs() * ext[1], fz.abs() * ext[2])
        });
        let velocity: [DVec3; DRAG_LANES] = std::array::from_fn(|l| speed[l]);
        let r = WallReflection { normal_restitution: 0.5, tangential_retention: 0.9 };
        for n in [DRAG_LANES, 1 + at.len() % DRAG_LANES] {
            let (mut x, mut v) = (position, velocity);
            let mut out = [MoveOutcome::Inside; DRAG_LANES];
            move_block(&grid, &layout, &r, &mut x[..n], &mut v[..n], &mut out[..n], dt);
            for l in 0..n {
                let (x1, v1, out1) = move_parcel(&grid, &layout, &r, position[l], velocity[l], dt);
                let bits = |a: DVec3| a.to_array().map(f64::to_bits);
                prop_assert_eq!(bits(x[l]), bits(x1), "lane {} of {}", l, n);
                prop_assert_eq!(bits(v[l]), bits(v1), "lane {} of {}", l, n);
                prop_assert_eq!(out[l], out1, "lane {} of {}", l, n);
            }
        }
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
