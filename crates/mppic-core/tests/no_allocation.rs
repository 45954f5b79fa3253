//! The step loop allocates nothing once its buffers have grown: every
//! stage reuses the simulation's own vectors (issue 7). Counted with a
//! global allocator that tallies every allocation of the process, so this
//! binary holds one test alone (a second, running beside it, would be
//! counted too), which steps each simulation inside its own thread pool
//! (run from outside a pool, rayon's job queue allocates as it goes;
//! `mppic run` and the xtask step inside theirs).

use std::alloc::{GlobalAlloc, Layout, System};
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};

use mppic_core::{CaseFile, Simulation};

/// The system allocator, counting allocations and reallocations.
struct Counting;

/// Allocations and reallocations so far, by every thread.
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: every call is passed on to the system allocator unchanged.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// A shipped case, read and validated as `mppic run` reads it.
fn shipped(name: &str) -> CaseFile {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../cases")
        .join(name);
    CaseFile::load(&path).unwrap_or_else(|e| panic!("{e}")).0
}

/// Allocations made by `steps` steps of `case` on `threads` threads, after
/// `warm` steps that let every buffer reach its size.
fn allocations(case: &CaseFile, threads: usize, warm: usize, steps: usize) -> usize {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("thread pool");
    pool.install(|| {
        let setup = ALLOCATIONS.load(Ordering::Relaxed);
        let mut sim = Simulation::new(case.clone()).expect("sets up");
        // The counter is live: the set-up allocates every field and parcel.
        assert!(ALLOCATIONS.load(Ordering::Relaxed) > setup);
        for _ in 0..warm {
            sim.step().expect("steps");
        }
        let before = ALLOCATIONS.load(Ordering::Relaxed);
        for _ in 0..steps {
            sim.step().expect("steps");
        }
        ALLOCATIONS.load(Ordering::Relaxed) - before
    })
}

#[test]
fn steps_allocate_nothing_once_grown() {
    closed_boxes_step_without_allocating();
    the_bed_steps_without_allocating_once_grown();
}

fn closed_boxes_step_without_allocating() {
    // The quick start (stress, the predictor) and a coarse problem C, on one
    // thread and on two; problem B's law and no stress, coarsened, and on a
    // grid large enough for the fluid's parallel passes.
    let quick = shipped("quickstart.ron");
    let mut settling = shipped("gravity-settling.ron");
    settling.domain.cells = [8, 8, 20];
    settling.initial[0].parcels = 20_000;
    let mut mixing = shipped("rayleigh-taylor-a0.47.ron");
    mixing.domain.cells = [10, 10, 20];
    for region in &mut mixing.initial {
        region.parcels /= 64;
    }
    // A grid of 32,768 cells, the fluid crate's `PAR_MIN`: its passes (the
    // divergences' plane groups, the pressure assembly's planes) run as
    // rayon's jobs.
    let mut large = shipped("rayleigh-taylor-a0.47.ron");
    large.domain.cells = [32, 32, 32];
    for region in &mut large.initial {
        // B's four parcels per cell.
        region.parcels /= 4;
    }
    let cases = [
        ("quickstart", &quick),
        ("C", &settling),
        ("B", &mixing),
        ("B on 32 × 32 × 32", &large),
    ];
    for (name, case) in cases {
        for threads in [1, 2] {
            let n = allocations(case, threads, 5, 10);
            assert_eq!(
                n, 0,
                "{name} on {threads} threads: {n} allocations in 10 steps"
            );
        }
    }
}

/// The bubbling bed, coarsened: a gas inlet and outlet, force chains and
/// friction. Some of its buffers grow in its first steps (a probe saw two
/// reallocations, at steps 28 and 54) and then keep their size. A case
/// with an inlet of parcels (D) grows its buffers as the parcel count
/// grows (48 allocations in 200 steps after 20, in bursts): not asserted
/// here.
fn the_bed_steps_without_allocating_once_grown() {
    let mut bed = shipped("fluidized-bed.ron");
    bed.domain.cells = [6, 6, 20];
    for region in &mut bed.initial {
        region.parcels /= 8;
    }
    for threads in [1, 2] {
        let n = allocations(&bed, threads, 100, 200);
        assert_eq!(
            n, 0,
            "the bed on {threads} threads: {n} allocations in 200 steps"
        );
    }
}
