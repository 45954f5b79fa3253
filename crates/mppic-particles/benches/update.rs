//! The fused per-parcel update (drag, stress split, limiter, move with
//! walls) for 10⁶ parcels, structure of arrays against array of structures.
//! Gathered values are synthetic: read from a small cell table indexed by a
//! parcel's cell, standing in for the interpolation the coupling loop fuses.

use criterion::{criterion_group, criterion_main, BatchSize, Criterion, Throughput};
use glam::DVec3;
use mppic_grid::{BoundaryLayout, Grid};
use mppic_particles::drag::{DragInputs, DragLaw, Snider2001Law};
use mppic_particles::parcels::cell_index_of;
use mppic_particles::update::{
    update_velocity, Gathered, MeanVelocity, ParcelProperties, StepConstants, StressLimiter,
    StressStage,
};
use mppic_particles::walls::{move_parcel, WallReflection};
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
        },
        walls: WallReflection::default(),
    };
    (s, parcels)
}

#[inline(always)]
fn one(s: &Setup, x: DVec3, u: DVec3, radius: f64) -> (DVec3, DVec3) {
    let g = &s.table[cell_index_of(&s.grid, x)];
    let d = s.law.coefficient(&DragInputs {
        particle_density: 2500.0,
        radius,
        fluid_fraction: 1.0 - g.volume_fraction,
        slip_speed: (g.fluid_velocity - u).length(),
    });
    let un = update_velocity(
        u,
        ParcelProperties {
            density: 2500.0,
            radius,
        },
        d,
        g,
        &s.step,
        Some(&s.stage),
    );
    let (xn, vn, _) = move_parcel(&s.grid, &s.layout, &s.walls, x, un, s.step.dt);
    (xn, vn)
}

fn soa(s: &Setup, p: &mut Parcels) {
    for i in 0..p.len() {
        let (x, v) = one(s, p.position[i], p.velocity[i], p.radius[i]);
        p.position[i] = x;
        p.velocity[i] = v;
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
            for i in 0..x.len() {
                let (xn, vn) = one(s, x[i], v[i], r[i]);
                x[i] = xn;
                v[i] = vn;
            }
        });
}

fn aos(s: &Setup, p: &mut [ParcelAos]) {
    for q in p.iter_mut() {
        let (x, v) = one(s, q.position, q.velocity, q.radius);
        q.position = x;
        q.velocity = v;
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
            for i in 0..N {
                let gv = &s.table[cell_index_of(&s.grid, parcels.position[i])];
                acc += s.law.coefficient(&DragInputs {
                    particle_density: 2500.0,
                    radius: parcels.radius[i],
                    fluid_fraction: 1.0 - gv.volume_fraction,
                    slip_speed: (gv.fluid_velocity - parcels.velocity[i]).length(),
                });
            }
            black_box(acc)
        })
    });
    g.bench_function("velocity_update", |b| {
        b.iter(|| {
            let mut acc = DVec3::ZERO;
            for i in 0..N {
                let gv = &s.table[cell_index_of(&s.grid, parcels.position[i])];
                let parcel = ParcelProperties {
                    density: 2500.0,
                    radius: parcels.radius[i],
                };
                acc += update_velocity(
                    parcels.velocity[i],
                    parcel,
                    10.0,
                    gv,
                    &s.step,
                    Some(&s.stage),
                );
            }
            black_box(acc)
        })
    });
    g.bench_function("move_walls", |b| {
        b.iter(|| {
            let mut acc = DVec3::ZERO;
            for i in 0..N {
                let (x, _, _) = move_parcel(
                    &s.grid,
                    &s.layout,
                    &s.walls,
                    parcels.position[i],
                    parcels.velocity[i],
                    s.step.dt,
                );
                acc += x;
            }
            black_box(acc)
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
