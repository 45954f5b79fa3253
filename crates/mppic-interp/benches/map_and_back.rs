//! Map and back for 10⁶ parcels on a 64³ grid (issue 2's benchmark), and
//! at the sizes of problems C (162,057 parcels, 15 × 15 × 40 cells) and B
//! case 1 (530,000 parcels, 40 × 40 × 80 cells) with the parcels spread
//! uniformly over the box: scatter of particle volume to cells plus one
//! momentum weight to each of the three face sets, and gather of the three
//! face velocities and the cell volume fraction. Sorted by cell (coloured,
//! deterministic parallel) and unsorted (sequential scatter), on one thread
//! and on all threads. `stencils_problem_c`: the stencils alone of problem
//! C's sorted parcels, one parcel at a time and in blocks of
//! `STENCIL_LANES` (`Interpolator::stencil_block`).

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use glam::DVec3;
use mppic_grid::{Axis, Grid};
use mppic_interp::coloured::Target;
use mppic_interp::{
    gather, scatter, ColouredScatter, Interpolator, OperatorSet, ParcelStencil, StencilBlock,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

/// One benchmark size: parcels in a box of `cells`.
struct Size {
    name: &'static str,
    parcels: usize,
    cells: [usize; 3],
    extent: [f64; 3],
}

const SIZES: [Size; 3] = [
    Size {
        name: "map_and_back_1e6_parcels_64cubed",
        parcels: 1_000_000,
        cells: [64; 3],
        extent: [1.0; 3],
    },
    Size {
        name: "map_and_back_problem_c",
        parcels: 162_057,
        cells: [15, 15, 40],
        extent: [0.138, 0.138, 0.30],
    },
    Size {
        name: "map_and_back_problem_b1",
        parcels: 530_000,
        cells: [40, 40, 80],
        extent: [0.1, 0.1, 0.2],
    },
];

struct Setup {
    interp: Interpolator,
    positions: Vec<DVec3>,
    volume: Vec<f64>,
    layer_offsets: Vec<usize>,
    cell: Vec<f64>,
    faces: [Vec<f64>; 3],
    velocity: [Vec<f64>; 3],
    out: Vec<[f64; 4]>,
}

fn setup(size: &Size, sorted: bool) -> Setup {
    let grid = Grid::from_extent(size.cells, size.extent, [0.0; 3]).unwrap();
    let interp = Interpolator::new(&grid);
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let extent = DVec3::from(size.extent);
    let mut positions: Vec<DVec3> = (0..size.parcels)
        .map(|_| DVec3::new(rng.random(), rng.random(), rng.random()) * extent)
        .collect();
    let layers = size.cells[2];
    let mut layer_offsets = vec![0; layers + 1];
    if sorted {
        positions.sort_by_key(|p| interp.cell_index(*p));
        for p in &positions {
            layer_offsets[interp.stencil(*p).cell[2] as usize + 1] += 1;
        }
        for k in 0..layers {
            layer_offsets[k + 1] += layer_offsets[k];
        }
    }
    let face_len = |a: Axis| {
        let d = interp.dims(OperatorSet::Face(a));
        d[0] * d[1] * d[2]
    };
    Setup {
        volume: vec![1e-9; size.parcels],
        cell: vec![0.0; grid.cell_count()],
        faces: Axis::ALL.map(|a| vec![0.0; face_len(a)]),
        velocity: Axis::ALL.map(|a| vec![0.1; face_len(a)]),
        out: vec![[0.0; 4]; size.parcels],
        positions,
        layer_offsets,
        interp,
    }
}

fn map_and_back_sequential(s: &mut Setup) {
    let Setup {
        interp,
        positions,
        volume,
        cell,
        faces,
        ..
    } = s;
    for (p, v) in positions.iter().zip(volume.iter()) {
        let st = interp.stencil(*p);
        scatter(interp, OperatorSet::Cell, &st, cell, *v);
        for a in Axis::ALL {
            scatter(interp, OperatorSet::Face(a), &st, &mut faces[a.index()], *v);
        }
    }
    let (cell, velocity) = (&s.cell, &s.velocity);
    for (p, out) in s.positions.iter().zip(s.out.iter_mut()) {
        let st = interp.stencil(*p);
        *out = [
            gather(interp, OperatorSet::Face(Axis::X), &st, &velocity[0]),
            gather(interp, OperatorSet::Face(Axis::Y), &st, &velocity[1]),
            gather(interp, OperatorSet::Face(Axis::Z), &st, &velocity[2]),
            gather(interp, OperatorSet::Cell, &st, cell),
        ];
    }
}

fn map_and_back_coloured(s: &mut Setup) {
    let interp = &s.interp;
    let positions = &s.positions;
    let volume = &s.volume;
    let [fx, fy, fz] = &mut s.faces;
    let targets = [
        Target::new(&mut s.cell, interp, OperatorSet::Cell),
        Target::new(fx, interp, OperatorSet::Face(Axis::X)),
        Target::new(fy, interp, OperatorSet::Face(Axis::Y)),
        Target::new(fz, interp, OperatorSet::Face(Axis::Z)),
    ];
    ColouredScatter::run(&s.layer_offsets, targets, |_, range, sink| {
        for n in range {
            let st = interp.stencil(positions[n]);
            sink.scatter(0, interp, OperatorSet::Cell, &st, volume[n]);
            for a in Axis::ALL {
                sink.scatter(1 + a.index(), interp, OperatorSet::Face(a), &st, volume[n]);
            }
        }
    });
    let (cell, velocity) = (&s.cell, &s.velocity);
    s.out
        .par_chunks_mut(4096)
        .zip(positions.par_chunks(4096))
        .for_each(|(out, pos)| {
            for (o, p) in out.iter_mut().zip(pos) {
                let st = interp.stencil(*p);
                *o = [
                    gather(interp, OperatorSet::Face(Axis::X), &st, &velocity[0]),
                    gather(interp, OperatorSet::Face(Axis::Y), &st, &velocity[1]),
                    gather(interp, OperatorSet::Face(Axis::Z), &st, &velocity[2]),
                    gather(interp, OperatorSet::Cell, &st, cell),
                ];
            }
        });
}

fn bench(c: &mut Criterion) {
    let threads = rayon::current_num_threads();
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    for size in &SIZES {
        let mut group = c.benchmark_group(size.name);
        group.throughput(Throughput::Elements(size.parcels as u64));
        group.sample_size(10);
        let mut unsorted = setup(size, false);
        group.bench_function("unsorted/sequential", |b| {
            b.iter(|| map_and_back_sequential(black_box(&mut unsorted)))
        });
        let mut sorted = setup(size, true);
        group.bench_function("sorted/sequential", |b| {
            b.iter(|| map_and_back_sequential(black_box(&mut sorted)))
        });
        group.bench_function("sorted/coloured/1-thread", |b| {
            b.iter(|| one.install(|| map_and_back_coloured(black_box(&mut sorted))))
        });
        group.bench_function(format!("sorted/coloured/{threads}-threads"), |b| {
            b.iter(|| map_and_back_coloured(black_box(&mut sorted)))
        });
        group.finish();
    }
}

/// A sum over a stencil's parts, so that none of it is left uncomputed.
fn digest(st: &ParcelStencil) -> f64 {
    let mut sum = 0.0;
    for a in 0..3 {
        let (c, f) = (st.centre[a], st.face[a]);
        sum += c.w_lo + c.w_hi + f.w_lo + f.w_hi;
        sum += (c.lo + c.hi + f.lo + f.hi + st.nearest_face[a] + st.cell[a]) as f64;
    }
    sum
}

fn stencils(c: &mut Criterion) {
    let size = &SIZES[1];
    let s = setup(size, true);
    let mut group = c.benchmark_group("stencils_problem_c");
    group.throughput(Throughput::Elements(size.parcels as u64));
    group.sample_size(20);
    group.bench_function("one_at_a_time", |b| {
        b.iter(|| {
            let p = black_box(&s.positions);
            p.iter().map(|p| digest(&s.interp.stencil(*p))).sum::<f64>()
        })
    });
    group.bench_function("blocks", |b| {
        b.iter(|| {
            let mut sum = 0.0;
            let mut block = StencilBlock::default();
            for chunk in black_box(&s.positions).chunks(mppic_interp::STENCIL_LANES) {
                s.interp.stencil_block(chunk, &mut block);
                for l in 0..chunk.len() {
                    sum += digest(&block.lane(l));
                }
            }
            sum
        })
    });
    group.finish();
}

criterion_group!(benches, bench, stencils);
criterion_main!(benches);
