//! The fused per-parcel update (drag, stress split, limiter, move with
//! walls) for 10⁶ parcels, structure of arrays against array of structures.
//! Gathered values are synthetic: read from a small cell table indexed by a
//! parcel's cell, standing in for the interpolation the coupling loop fuses.
//! The drag law and the split velocity update take the parcels eight at a
//! time in SIMD lanes (`DragLaw::coefficients`, `update_block`), as the
//! simulation's passes do.

use criterion::{criterion_group, criterion_main, BatchSize, Criterion, Throughput};
use glam::DVec3;
use mppic_grid::{BoundaryLayout, Grid};
use mppic_particles::drag::{DragInputs, DragLaw, Snider2001Law, DRAG_LANES};
use mppic_particles::parcels::cell_index_of;
use mppic_particles::simd::LaneKind;
use mppic_particles::update::{
    update_block, BlockLanes, Gathered, MeanVelocity, ParcelProperties, StepConstants,
    StressLimiter, StressStage,
};
use mppic_particles::walls::{move_block, MoveOutcome, WallReflection};
use mppic_particles::Parcels;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::hint::black_box;

const N: usize = 1_000_000;

#[derive(Clone, Copy)]
struct ParcelAos {
    position: DVec3,
    velocity: DVec3,
    radius: f64,
    #[allow(dead_code)]
    count: f64,
    #[allow(dead_code)]
    species: u16,
}

struct Setup {
    grid: Grid,
    layout: BoundaryLayout,
    table: Vec<Gathered>,
    law: Snider2001Law,
    step: StepConstants,
    stage: StressStage,
    walls: WallReflection,
}

fn setup() -> (Setup, Parcels) {
    let grid = Grid::from_extent([15, 15, 40], [0.138, 0.138, 0.30], [0.0; 3]).unwrap();
    let layout = BoundaryLayout::walls(&grid);
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let table = (0..grid.cell_count())
        .map(|_| Gathered {
            fluid_velocity: DVec3::new(0.0, 0.0, rng.random_range(-0.5..0.5)),
            pressure_gradient: DVec3::new(0.0, 0.0, rng.random_range(-20.0..0.0)),
            stress_gradient: DVec3::new(0.0, 0.0, rng.random_range(-1e4..1e2)),
            volume_fraction: rng.random_range(0.1..0.65),
            mean_velocity: DVec3::new(0.0, 0.0, rng.random_range(-0.2..0.0)),
            contact_load: 0.0,
        })
        .collect();
    let mut parcels = Parcels::with_capacity(N);
    for _ in 0..N {
        let x = DVec3::new(
            rng.random_range(0.0..0.138),
            rng.random_range(0.0..0.138),
            rng.random_range(0.0..0.3),
        );
        let v = DVec3::new(
            rng.random_range(-0.1..0.1),
            rng.random_range(-0.1..0.1),
            rng.random_range(-1.0..0.1),
        );
        parcels.push(x, v, 3e-4, 94.0, 0);
    }
    let mut sort = mppic_particles::CellSort::new();
    sort.sort(&grid, &mut parcels);
    let s = Setup {
        grid,
        layout,
        table,
        law: Snider2001Law {
            fluid_density: 1.093,
            fluid_viscosity: 1.95e-5,
        },
        step: StepConstants {
            dt: 0.002,
            gravity: DVec3::new(0.0, 0.0, -9.8),
        },
        stage: StressStage {
            limiter: StressLimiter {
                restitution: 0.0,
                mean_velocity: MeanVelocity::GravityAware,
                mean_free_path: None,
                reaction: Default::default(),
            },
            close_pack: 0.6,
            friction: None,
        },
        walls: WallReflection::default(),
    };
    (s, parcels)
}

/// The drag inputs of one parcel, read from its cell's synthetic gather.
#[inline(always)]
fn drag_inputs(g: &Gathered, u: DVec3, radius: f64) -> DragInputs {
    DragInputs {
        particle_density: 2500.0,
        radius,
        fluid_fraction: 1.0 - g.volume_fraction,
        slip_speed: (g.fluid_velocity - u).length(),
    }
}

/// Up to `DRAG_LANES` parcels, as the simulation takes them (a short block
/// repeats its last parcel): one gather each, the drag law and the split
/// velocity update once for the block in SIMD lanes, then each parcel's
/// move and walls.
#[inline(always)]
fn block(s: &Setup, x: &mut [DVec3], u: &mut [DVec3], radius: &[f64]) {
    let last = x.len() - 1;
    // Filled in place (arrays built by `from_fn` are moved by `memcpy`).
    let mut gathered = [Gathered::default(); DRAG_LANES];
    let mut velocity = [DVec3::ZERO; DRAG_LANES];
    let mut parcels = [ParcelProperties {
        density: 2500.0,
        radius: 0.0,
    }; DRAG_LANES];
    let mut inputs = [DragInputs::default(); DRAG_LANES];
    for l in 0..DRAG_LANES {
        let k = l.min(last);
        gathered[l] = s.table[cell_index_of(&s.grid, x[k])];
        velocity[l] = u[k];
        parcels[l].radius = radius[k];
        inputs[l] = drag_inputs(&gathered[l], velocity[l], radius[k]);
    }
    let drag = s.law.coefficients(&inputs);
    let split = update_block(
        BlockLanes::for_code(LaneKind::Portable),
        &velocity,
        &parcels,
        &drag,
        &gathered,
        &s.step,
        Some(&s.stage),
    );
    for k in 0..x.len() {
        u[k] = split[k].velocity;
    }
    let mut outcome = [MoveOutcome::Inside; DRAG_LANES];
    let n = x.len();
    move_block(
        &s.grid,
        &s.layout,
        &s.walls,
        x,
        u,
        &mut outcome[..n],
        s.step.dt,
    );
}

fn soa(s: &Setup, p: &mut Parcels) {
    for ((x, v), r) in p
        .position
        .chunks_mut(DRAG_LANES)
        .zip(p.velocity.chunks_mut(DRAG_LANES))
        .zip(p.radius.chunks(DRAG_LANES))
    {
        block(s, x, v, r);
    }
}

/// SoA on all threads: chunks of 4096 parcels.
fn soa_parallel(s: &Setup, p: &mut Parcels) {
    use rayon::prelude::*;
    const CHUNK: usize = 4096;
    p.position
        .par_chunks_mut(CHUNK)
        .zip(p.velocity.par_chunks_mut(CHUNK))
        .zip(p.radius.par_chunks(CHUNK))
        .for_each(|((x, v), r)| {
            for ((x, v), r) in x
                .chunks_mut(DRAG_LANES)
                .zip(v.chunks_mut(DRAG_LANES))
                .zip(r.chunks(DRAG_LANES))
            {
                block(s, x, v, r);
            }
        });
}

/// AoS: each block's fields are read out of the parcel structs, run through
/// the same `block` as SoA, and written back.
fn aos(s: &Setup, p: &mut [ParcelAos]) {
    for q in p.chunks_mut(DRAG_LANES) {
        let n = q.len();
        let mut x = [DVec3::ZERO; DRAG_LANES];
        let mut u = [DVec3::ZERO; DRAG_LANES];
        let mut r = [0.0; DRAG_LANES];
        for (k, parcel) in q.iter().enumerate() {
            (x[k], u[k], r[k]) = (parcel.position, parcel.velocity, parcel.radius);
        }
        block(s, &mut x[..n], &mut u[..n], &r[..n]);
        for (k, parcel) in q.iter_mut().enumerate() {
            (parcel.position, parcel.velocity) = (x[k], u[k]);
        }
    }
}

fn bench(c: &mut Criterion) {
    let (s, parcels) = setup();
    let aos_parcels: Vec<ParcelAos> = (0..N)
        .map(|i| ParcelAos {
            position: parcels.position[i],
            velocity: parcels.velocity[i],
            radius: parcels.radius[i],
            count: parcels.count[i],
            species: parcels.species[i],
        })
        .collect();
    let mut g = c.benchmark_group("update_1e6");
    g.throughput(Throughput::Elements(N as u64));
    g.sample_size(10);
    g.bench_function("soa", |b| {
        b.iter_batched_ref(
            || parcels.clone(),
            |p| soa(&s, black_box(p)),
            BatchSize::LargeInput,
        )
    });
    g.bench_function("soa_all_threads", |b| {
        b.iter_batched_ref(
            || parcels.clone(),
            |p| soa_parallel(&s, black_box(p)),
            BatchSize::LargeInput,
        )
    });
    g.bench_function("aos", |b| {
        b.iter_batched_ref(
            || aos_parcels.clone(),
            |p| aos(&s, black_box(p)),
            BatchSize::LargeInput,
        )
    });
    g.finish();

    // Where the time goes (SoA): the drag law alone, the velocity update
    // alone (fixed D), the move with walls alone.
    let mut g = c.benchmark_group("parts_1e6");
    g.throughput(Throughput::Elements(N as u64));
    g.sample_size(10);
    g.bench_function("drag_law", |b| {
        b.iter(|| {
            let mut acc = 0.0;
            for first in (0..N).step_by(DRAG_LANES) {
                let inputs: [DragInputs; DRAG_LANES] = std::array::from_fn(|l| {
                    let i = (first + l).min(N - 1);
                    let g = &s.table[cell_index_of(&s.grid, parcels.position[i])];
                    drag_inputs(g, parcels.velocity[i], parcels.radius[i])
                });
                acc += s.law.coefficients(&inputs).iter().sum::<f64>();
            }
            black_box(acc)
        })
    });
    g.bench_function("velocity_update", |b| {
        b.iter(|| {
            let mut acc = DVec3::ZERO;
            for first in (0..N).step_by(DRAG_LANES) {
                let i = |l: usize| (first + l).min(N - 1);
                let gathered: [Gathered; DRAG_LANES] = std::array::from_fn(|l| {
                    s.table[cell_index_of(&s.grid, parcels.position[i(l)])]
                });
                let velocity: [DVec3; DRAG_LANES] = std::array::from_fn(|l| parcels.velocity[i(l)]);
                let props: [ParcelProperties; DRAG_LANES] =
                    std::array::from_fn(|l| ParcelProperties {
                        density: 2500.0,
                        radius: parcels.radius[i(l)],
                    });
                let split = update_block(
                    BlockLanes::for_code(LaneKind::Portable),
                    &velocity,
                    &props,
                    &[10.0; DRAG_LANES],
                    &gathered,
                    &s.step,
                    Some(&s.stage),
                );
                acc += split.iter().map(|p| p.velocity).sum::<DVec3>();
            }
            black_box(acc)
        })
    });
    g.bench_function("move_walls", |b| {
        b.iter(|| {
            let mut acc = DVec3::ZERO;
            for first in (0..N).step_by(DRAG_LANES) {
                let i = |l: usize| (first + l).min(N - 1);
                let mut position: [DVec3; DRAG_LANES] =
                    std::array::from_fn(|l| parcels.position[i(l)]);
                let mut velocity: [DVec3; DRAG_LANES] =
                    std::array::from_fn(|l| parcels.velocity[i(l)]);
                let mut outcome = [MoveOutcome::Inside; DRAG_LANES];
                move_block(
                    &s.grid,
                    &s.layout,
                    &s.walls,
                    &mut position,
                    &mut velocity,
                    &mut outcome,
                    s.step.dt,
                );
                acc += position.iter().sum::<DVec3>();
            }
            black_box(acc)
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
