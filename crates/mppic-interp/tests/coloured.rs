//! The coloured parallel scatter gives the same bits for any thread count,
//! and agrees with the sequential scatter to round-off.

use glam::DVec3;
use mppic_grid::{Axis, Grid};
use mppic_interp::coloured::Target;
use mppic_interp::{scatter, ColouredScatter, Interpolator, OperatorSet};
use rand::{Rng, SeedableRng};

fn run(
    threads: usize,
    interp: &Interpolator,
    pos: &[DVec3],
    offsets: &[usize],
) -> (Vec<f64>, Vec<f64>) {
    let dc = interp.dims(OperatorSet::Cell);
    let dz = interp.dims(OperatorSet::Face(Axis::Z));
    let mut cell = vec![0.0; dc.iter().product()];
    let mut zf = vec![0.0; dz.iter().product()];
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.install(|| {
        let targets = [
            Target::new(&mut cell, interp, OperatorSet::Cell),
            Target::new(&mut zf, interp, OperatorSet::Face(Axis::Z)),
        ];
        ColouredScatter::run(offsets, targets, |_, range, sink| {
            for n in range {
                let st = interp.stencil(pos[n]);
                sink.scatter(0, interp, OperatorSet::Cell, &st, 0.1 + n as f64 * 1e-3);
                sink.scatter(
                    1,
                    interp,
                    OperatorSet::Face(Axis::Z),
                    &st,
                    1.0 / (1.0 + n as f64),
                );
            }
        });
    });
    (cell, zf)
}

/// `count` random parcels in the box, sorted by cell, with the parcel
/// offsets of each z-layer (what the coloured scatter takes).
fn sorted_parcels(
    grid: &Grid,
    interp: &Interpolator,
    count: usize,
    seed: u64,
) -> (Vec<DVec3>, Vec<usize>) {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let ext = grid.extent();
    let mut pos: Vec<DVec3> = (0..count)
        .map(|_| {
            DVec3::new(
                rng.random::<f64>() * ext[0],
                rng.random::<f64>() * ext[1],
                rng.random::<f64>() * ext[2],
            )
        })
        .collect();
    pos.sort_by_key(|p| interp.cell_index(*p));
    let mut offsets = vec![0usize; grid.n(Axis::Z) + 1];
    for p in &pos {
        offsets[interp.stencil(*p).cell[2] as usize + 1] += 1;
    }
    for k in 0..grid.n(Axis::Z) {
        offsets[k + 1] += offsets[k];
    }
    (pos, offsets)
}

#[test]
fn bitwise_independent_of_thread_count() {
    let grid = Grid::new([7, 5, 11], [0.1, 0.2, 0.1], [0.0; 3]).unwrap();
    let interp = Interpolator::new(&grid);
    let (pos, offsets) = sorted_parcels(&grid, &interp, 20_000, 3);
    let one = run(1, &interp, &pos, &offsets);
    for threads in [2, 3, 4] {
        let many = run(threads, &interp, &pos, &offsets);
        assert!(one
            .0
            .iter()
            .zip(&many.0)
            .all(|(a, b)| a.to_bits() == b.to_bits()));
        assert!(one
            .1
            .iter()
            .zip(&many.1)
            .all(|(a, b)| a.to_bits() == b.to_bits()));
    }
    let mut seq = vec![0.0; grid.cell_count()];
    for (n, p) in pos.iter().enumerate() {
        scatter(
            &interp,
            OperatorSet::Cell,
            &interp.stencil(*p),
            &mut seq,
            0.1 + n as f64 * 1e-3,
        );
    }
    for (a, b) in seq.iter().zip(&one.0) {
        assert!((a - b).abs() < 1e-12 * a.abs().max(1.0));
    }
}

#[test]
#[should_panic(expected = "not grouped by cell layer")]
fn parcels_in_the_wrong_layer_are_caught() {
    let grid = Grid::new([2, 2, 9], [1.0; 3], [0.0; 3]).unwrap();
    let interp = Interpolator::new(&grid);
    let mut cell = vec![0.0; grid.cell_count()];
    // One parcel in layer 8 claimed to be in layer 0.
    let pos = [DVec3::new(0.5, 0.5, 8.5)];
    let mut offsets = vec![1usize; 10];
    offsets[0] = 0;
    ColouredScatter::run(
        &offsets,
        [Target::new(&mut cell, &interp, OperatorSet::Cell)],
        |_, range, sink| {
            for n in range {
                sink.scatter(0, &interp, OperatorSet::Cell, &interp.stencil(pos[n]), 1.0);
            }
        },
    );
}

#[test]
fn interleaved_scatter_matches_separate_targets() {
    let grid = Grid::new([5, 4, 7], [0.1, 0.2, 0.1], [0.0; 3]).unwrap();
    let interp = Interpolator::new(&grid);
    let layout = mppic_grid::BoundaryLayout::walls(&grid);
    let weights = mppic_interp::FluxWeights::new(&grid, &layout);
    let (pos, offsets) = sorted_parcels(&grid, &interp, 3000, 11);
    let set = OperatorSet::Face(Axis::Y);
    let len: usize = interp.dims(set).iter().product();
    let (mut a, mut b, mut flux) = (vec![0.0; len], vec![0.0; len], vec![0.0; len]);
    let (mut ab, mut fl) = (vec![0.0; 2 * len], vec![0.0; len]);
    ColouredScatter::run(
        &offsets,
        [
            Target::new(&mut a, &interp, set),
            Target::new(&mut b, &interp, set),
            Target::new(&mut flux, &interp, set),
            Target::interleaved(&mut ab, &interp, set, 2),
            Target::interleaved(&mut fl, &interp, set, 1),
        ],
        |_, range, sink| {
            for n in range {
                let st = interp.stencil(pos[n]);
                let (x, y) = (1.0 + n as f64, 0.5 / (1.0 + n as f64));
                sink.scatter(0, &interp, set, &st, x);
                sink.scatter(1, &interp, set, &st, y);
                sink.scatter_flux(2, &interp, Axis::Y, &st, &weights, x);
                sink.scatter_many(3, &interp, set, &st, [x, y]);
                sink.scatter_flux_many(4, &interp, Axis::Y, &st, &weights, [x]);
            }
        },
    );
    for n in 0..len {
        assert_eq!(a[n].to_bits(), ab[2 * n].to_bits());
        assert_eq!(b[n].to_bits(), ab[2 * n + 1].to_bits());
        assert_eq!(flux[n].to_bits(), fl[n].to_bits());
    }
}

/// Each layer writes, into its own slots, the parcel's index and its layer,
/// while scattering: every slot is written once, by the layer its parcel is
/// in, on any thread count, and the scatter is the same bits as `run`'s.
#[test]
fn each_layer_gets_the_slots_of_its_own_parcels() {
    let grid = Grid::new([6, 5, 9], [0.1, 0.2, 0.1], [0.0; 3]).unwrap();
    let interp = Interpolator::new(&grid);
    let (pos, offsets) = sorted_parcels(&grid, &interp, 5000, 17);
    let (plain, _) = run(1, &interp, &pos, &offsets);
    for threads in [1, 2, 3] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let mut slots = vec![(usize::MAX, usize::MAX); pos.len()];
        let mut cell = vec![0.0; grid.cell_count()];
        pool.install(|| {
            let targets = [Target::new(&mut cell, &interp, OperatorSet::Cell)];
            ColouredScatter::run_with_slots(
                &offsets,
                targets,
                &mut slots,
                |k, range, mine, sink| {
                    assert_eq!(mine.len(), range.len());
                    for (slot, n) in mine.iter_mut().zip(range) {
                        assert_eq!(*slot, (usize::MAX, usize::MAX), "a slot written twice");
                        *slot = (n, k);
                        let st = interp.stencil(pos[n]);
                        sink.scatter(0, &interp, OperatorSet::Cell, &st, 0.1 + n as f64 * 1e-3);
                    }
                },
            );
        });
        for (n, &(written, layer)) in slots.iter().enumerate() {
            assert_eq!(written, n, "slot {n} written by parcel {written}");
            assert_eq!(layer, interp.stencil(pos[n]).cell[2] as usize);
        }
        assert!(cell
            .iter()
            .zip(&plain)
            .all(|(a, b)| a.to_bits() == b.to_bits()));
    }
}

/// `run_with_slots` on a 2 × 2 × 3 grid with `offsets` and `slots` parcel
/// slots, doing nothing per layer.
fn with_slots(offsets: &[usize], slots: usize) {
    let grid = Grid::new([2, 2, 3], [1.0; 3], [0.0; 3]).unwrap();
    let interp = Interpolator::new(&grid);
    let mut cell = vec![0.0; grid.cell_count()];
    let mut slots = vec![0.0; slots];
    ColouredScatter::run_with_slots(
        offsets,
        [Target::new(&mut cell, &interp, OperatorSet::Cell)],
        &mut slots,
        |_, _, _, _| {},
    );
}

#[test]
fn offsets_that_fit_the_slots_are_taken() {
    with_slots(&[0, 1, 2, 4], 4);
    with_slots(&[0, 0, 0, 0], 0);
}

#[test]
#[should_panic(expected = "layer offsets must not decrease")]
fn slots_past_the_parcels_are_refused() {
    // Four layer ends for three parcel slots.
    with_slots(&[0, 1, 2, 4], 3);
}

#[test]
#[should_panic(expected = "layer offsets must not decrease")]
fn decreasing_offsets_are_refused() {
    with_slots(&[0, 3, 2, 4], 4);
}

/// A target marked `zeroed` and filled with junk gives the same bits as one
/// filled with zeros beforehand, on every layer count (the first colour's
/// windows end one or two node layers short of the top, or reach it), for
/// cell, z-face and interleaved targets, with empty layers, on one and on
/// three threads; with no layers at all it is zeroed whole.
#[test]
fn zeroed_targets_start_from_zero() {
    for nz in 1..=8 {
        let grid = Grid::new([4, 3, nz], [0.1, 0.2, 0.1], [0.0; 3]).unwrap();
        let interp = Interpolator::new(&grid);
        let (mut pos, _) = sorted_parcels(&grid, &interp, 400, 5 + nz as u64);
        // No parcels in layer 1: its window is still zeroed.
        pos.retain(|p| interp.stencil(*p).cell[2] != 1);
        let mut offsets = vec![0usize; nz + 1];
        for p in &pos {
            offsets[interp.stencil(*p).cell[2] as usize + 1] += 1;
        }
        for k in 0..nz {
            offsets[k + 1] += offsets[k];
        }
        let zset = OperatorSet::Face(Axis::Z);
        let cells: usize = interp.dims(OperatorSet::Cell).iter().product();
        let zfaces: usize = interp.dims(zset).iter().product();
        let sums = |threads: usize, junk: Option<f64>| {
            let fill = junk.unwrap_or(0.0);
            let (mut cell, mut zf, mut packed) = (
                vec![fill; cells],
                vec![fill; zfaces],
                vec![fill; 3 * zfaces],
            );
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| {
                let mut targets = [
                    Target::new(&mut cell, &interp, OperatorSet::Cell),
                    Target::new(&mut zf, &interp, zset),
                    Target::interleaved(&mut packed, &interp, zset, 3),
                ];
                if junk.is_some() {
                    targets = targets.map(Target::zeroed);
                }
                ColouredScatter::run(&offsets, targets, |_, range, sink| {
                    for n in range {
                        let st = interp.stencil(pos[n]);
                        let v = 0.3 + n as f64 * 1e-2;
                        sink.scatter(0, &interp, OperatorSet::Cell, &st, v);
                        sink.scatter(1, &interp, zset, &st, 1.0 / v);
                        sink.scatter_many(2, &interp, zset, &st, [v, 2.0 * v, -v]);
                    }
                });
            });
            [cell, zf, packed]
        };
        let reference = sums(1, None);
        assert!(reference[0].iter().any(|&v| v != 0.0));
        for threads in [1, 3] {
            for junk in [f64::NAN, 7.5] {
                let zeroed = sums(threads, Some(junk));
                for (r, z) in reference.iter().zip(&zeroed) {
                    assert_eq!(r.len(), z.len());
                    for (a, b) in r.iter().zip(z) {
                        assert_eq!(a.to_bits(), b.to_bits(), "nz {nz}, {threads} threads");
                    }
                }
            }
        }
    }
    // No layers: nothing scatters, the whole target is zeroed.
    let grid = Grid::new([2, 2, 2], [1.0; 3], [0.0; 3]).unwrap();
    let interp = Interpolator::new(&grid);
    let mut cell = vec![f64::NAN; grid.cell_count()];
    ColouredScatter::run(
        &[0],
        [Target::new(&mut cell, &interp, OperatorSet::Cell).zeroed()],
        |_, _, _| {},
    );
    assert!(cell.iter().all(|&v| v.to_bits() == 0));
}
