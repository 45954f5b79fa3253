//! A two-thread team for the passes of one solve on a grid too small for
//! rayon's fork and join.
//!
//! A pass over a 9,000-cell level takes a few microseconds; handing half of
//! it to a rayon worker that has gone to sleep costs about as much as it
//! saves (measured in sessions 13 and 14, `docs/performance.md`). A [`Team`]
//! is the calling thread and one helper taken from the rayon pool for the
//! whole solve, which spins between passes instead of sleeping, so handing
//! it half a pass costs a cache line's trip between the cores (about
//! 450 ns for an empty pass on the build machine).
//!
//! Spinning only pays while each thread has a core. A thread that waits
//! past a short spin sleeps (the helper after about 250 µs without work,
//! the caller after 16 µs on the helper's half), and when the helper has
//! missed eight jobs in a row, or kept the caller waiting a millisecond,
//! the system has put it aside for another runnable thread: the team then
//! stops sharing passes for the rest of its body, and the helper sleeps.
//!
//! The callers split each pass at a fixed place (half the planes, or the
//! reduction chunk boundary nearest half the cells), and each half computes
//! its cells and its chunks' partial sums exactly as the one-thread pass
//! does: the results do not depend on whether the helper took its half or
//! the caller ran both, nor on the thread count.

use std::panic::{self, AssertUnwindSafe};
use std::ptr;
use std::sync::atomic::{AtomicBool, AtomicPtr, AtomicU32, Ordering};
use std::sync::OnceLock;
use std::thread::{self, Thread};
use std::time::{Duration, Instant};

/// Work posted to the helper: a type-erased closure on the poster's stack
/// (see [`Team::join`]).
struct Job {
    /// Runs the closure behind `data` once.
    run: unsafe fn(*mut ()),
    /// The poster's [`Slot`].
    data: *mut (),
    /// Set by the helper when it has run the job (its last access to it).
    done: AtomicBool,
}

/// A closure and, once run, its result or panic.
struct Slot<B, R> {
    work: Option<B>,
    result: Option<thread::Result<R>>,
}

/// [`Job::run`] for a [`Slot`] of `B`.
///
/// # Safety
/// `data` must point to a live `Slot<B, R>` whose closure has not run, and
/// nothing else may access it until this returns.
unsafe fn run_slot<B: FnOnce() -> R, R>(data: *mut ()) {
    // SAFETY: the caller's contract.
    let slot = unsafe { &mut *data.cast::<Slot<B, R>>() };
    let work = slot.work.take().expect("a posted job runs once");
    slot.result = Some(panic::catch_unwind(AssertUnwindSafe(work)));
}

/// Spin-loop rounds (about 16 ns each on the build machine) that a team's
/// caller waits for the helper's half before it sleeps: 16 µs, several
/// times a pass's half.
const CALLER_SPINS: u32 = 1 << 10;

/// Spin-loop rounds the helper waits idle for the next pass before it
/// sleeps: about 250 µs, longer than the serial stretches between the
/// passes of a solve.
const HELPER_SPINS: u32 = 1 << 14;

/// The longest sleep of a waiting team thread: a wake-up that could be
/// missed costs at most this.
const NAP: Duration = Duration::from_micros(200);

/// A caller's wait for the helper's half past its spinning longer than
/// this (fifty times a pass's half on the largest grids a team takes)
/// means the helper was put aside by the system's scheduler...
const STARVED: Duration = Duration::from_millis(1);

/// ... and so do this many jobs in a row that the helper did not take
/// before the caller had done its own half. Either way the team stops
/// sharing passes for the rest of its body, and the helper sleeps, so that
/// a third busy thread (another program) shares the cores with the caller
/// alone. Under such a thread, C's fluid stage on two threads took
/// 28.5–35.4 ms per step on a team that kept sharing, against 17.0–21.0 on
/// one thread's passes with rayon's idle worker asleep; without one, the
/// helper takes all but about 0.5 % of the jobs.
const MISSED_IN_A_ROW: u32 = 8;

/// One thread of a team as the other sees it when it waits: a spin while
/// the wait is short, then sleep, so that with more runnable threads than
/// cores (another program, or a recorder's compressor beside the solver's
/// two threads) the waiting thread gives its core to the one it waits for
/// instead of spinning against it.
struct Sleeper {
    /// The thread, once known: the caller's from the start of the body,
    /// the helper's from its arrival.
    thread: OnceLock<Thread>,
    /// Set while it sleeps or is about to.
    asleep: AtomicBool,
}

impl Sleeper {
    fn new() -> Self {
        Self {
            thread: OnceLock::new(),
            asleep: AtomicBool::new(false),
        }
    }

    /// Waits on this (the current) thread until `ready()`: `spins` rounds
    /// of spinning, then naps, each announced in `asleep` before `ready` is
    /// checked again, so that a [`Sleeper::wake`] after the condition was
    /// made true cannot be missed. Returns how long it waited past the
    /// spinning (zero if it never napped).
    fn wait_until(&self, spins: u32, ready: impl Fn() -> bool) -> Duration {
        for _ in 0..spins {
            if ready() {
                return Duration::ZERO;
            }
            std::hint::spin_loop();
        }
        self.thread.get_or_init(thread::current);
        let napping = Instant::now();
        while !ready() {
            self.asleep.store(true, Ordering::SeqCst);
            if !ready() {
                thread::park_timeout(NAP);
            }
            self.asleep.store(false, Ordering::SeqCst);
        }
        napping.elapsed()
    }

    /// Wakes the thread if it sleeps (call it after making its condition
    /// true, with a `SeqCst` store).
    fn wake(&self) {
        if self.asleep.load(Ordering::SeqCst) {
            if let Some(thread) = self.thread.get() {
                thread.unpark();
            }
        }
    }
}

/// The calling thread and one spinning helper (see the module docs). Made
/// by [`with_team`].
pub(crate) struct Team {
    /// The job waiting for the helper, or null. Only a poster that found
    /// it null posts; the poster takes its job back if the helper has not.
    posted: AtomicPtr<Job>,
    /// Set when the team's body has returned: the helper leaves.
    finished: AtomicBool,
    /// The thread running the team's body, the only one that posts jobs
    /// and so the only one that waits for the helper's halves.
    caller: Sleeper,
    /// The helper, which waits for posted jobs.
    helper: Sleeper,
    /// Set once a wait for the helper's half took longer than [`STARVED`]
    /// or the helper missed [`MISSED_IN_A_ROW`] jobs: from then on the
    /// team's joins run both halves here, and the helper sleeps.
    starved: AtomicBool,
    /// Jobs in a row the caller took back (the helper did not get to them).
    missed: AtomicU32,
}

impl Team {
    /// Runs `a` here and `b` on the helper when it is free (else here,
    /// after `a`), and returns both results; panics in either are resumed
    /// here once both have ended.
    pub(crate) fn join<A, B, RA, RB>(&self, a: A, b: B) -> (RA, RB)
    where
        A: FnOnce() -> RA,
        B: FnOnce() -> RB + Send,
        RB: Send,
    {
        let mut slot = Slot {
            work: Some(b),
            result: None,
        };
        let job = Job {
            run: run_slot::<B, RB>,
            data: (&raw mut slot).cast(),
            done: AtomicBool::new(false),
        };
        let job_ptr = (&raw const job).cast_mut();
        // A join inside a posted job (or inside `a` while the outer job
        // waits) finds the slot taken and runs its `b` here instead; so
        // does every join once the helper has been found starved, and
        // every join on the helper itself (nobody else takes jobs), so
        // that only the caller posts.
        let on_helper = self
            .helper
            .thread
            .get()
            .is_some_and(|helper| helper.id() == thread::current().id());
        let posted = !on_helper
            && !self.starved.load(Ordering::Relaxed)
            && self
                .posted
                .compare_exchange(ptr::null_mut(), job_ptr, Ordering::SeqCst, Ordering::SeqCst)
                .is_ok();
        if posted {
            self.helper.wake();
        }
        // `a` may panic; `slot` must outlive the helper's use of it.
        let result_a = panic::catch_unwind(AssertUnwindSafe(a));
        let taken_back = posted
            && self
                .posted
                .compare_exchange(job_ptr, ptr::null_mut(), Ordering::SeqCst, Ordering::SeqCst)
                .is_ok();
        // Misses count once the helper has arrived (a rayon worker may take
        // tens of microseconds to wake for it); only the caller posts, so
        // only it counts them.
        if posted && self.helper.thread.get().is_some() {
            let missed = if taken_back {
                self.missed.load(Ordering::Relaxed) + 1
            } else {
                0
            };
            self.missed.store(missed, Ordering::Relaxed);
            if missed >= MISSED_IN_A_ROW {
                self.starve();
            }
        }
        if !posted || taken_back {
            // SAFETY: the job was never taken (or never posted), so this
            // thread alone owns `slot`, whose closure has not run.
            unsafe { (job.run)(job.data) };
        } else {
            // The helper took it: it touches `job` last when it sets `done`.
            let napped = self
                .caller
                .wait_until(CALLER_SPINS, || job.done.load(Ordering::SeqCst));
            if napped > STARVED {
                // The helper lost its core mid-job (more runnable threads
                // than cores): sharing each pass would now wait on the
                // system's scheduler, so this team's passes stay here.
                self.starve();
            }
        }
        let result_b = slot.result.take().expect("the job has run");
        match (result_a, result_b) {
            (Ok(a), Ok(b)) => (a, b),
            (Err(p), _) | (_, Err(p)) => panic::resume_unwind(p),
        }
    }

    /// Runs the two halves of a split pass, `first` over `first_len` cells
    /// and `second` over `second_len`: the longer here and the shorter on
    /// the helper, which starts it a hand-over later (a split at a fixed
    /// reduction chunk is seldom even).
    pub(crate) fn halves<A, B>(&self, first_len: usize, second_len: usize, first: A, second: B)
    where
        A: FnOnce() + Send,
        B: FnOnce() + Send,
    {
        if first_len >= second_len {
            self.join(first, second);
        } else {
            self.join(second, first);
        }
    }

    /// Stops the sharing of passes (see [`Team::starved`]).
    fn starve(&self) {
        self.starved.store(true, Ordering::SeqCst);
    }

    /// The helper's loop: takes and runs posted jobs until the body ends.
    fn help(&self) {
        // Run on the caller's own thread (rayon runs a join's second job
        // there when nobody stole it: after the body, or inside it if the
        // body waited on some rayon work of its own), the helper would
        // wait for the end of the body it is part of; it leaves at once,
        // and the body's halves all run on the caller.
        let here = thread::current();
        if self
            .caller
            .thread
            .get()
            .is_some_and(|caller| caller.id() == here.id())
        {
            return;
        }
        self.helper.thread.get_or_init(|| here);
        loop {
            let job = self.posted.load(Ordering::SeqCst);
            if !job.is_null() {
                let took = self
                    .posted
                    .compare_exchange(job, ptr::null_mut(), Ordering::SeqCst, Ordering::SeqCst)
                    .is_ok();
                if took {
                    // SAFETY: taking the job off `posted` makes this thread
                    // its only runner; its poster waits for `done` before
                    // its stack frame (holding the job and its slot) ends,
                    // and this thread does not touch the job after that.
                    unsafe {
                        ((*job).run)((*job).data);
                        (*job).done.store(true, Ordering::SeqCst);
                    }
                    self.caller.wake();
                }
                continue;
            }
            if self.finished.load(Ordering::SeqCst) {
                return;
            }
            // A starved team posts nothing more: sleep until the end.
            let spins = if self.starved.load(Ordering::SeqCst) {
                0
            } else {
                HELPER_SPINS
            };
            self.helper.wait_until(spins, || {
                !self.posted.load(Ordering::SeqCst).is_null()
                    || self.finished.load(Ordering::SeqCst)
            });
        }
    }
}

/// Runs `body` with a [`Team`] of this thread and one rayon worker, which
/// spins while `body` runs (if no worker is free, or the team stops
/// sharing, `body`'s halves all run here, with the same results). Call it
/// only where the pool has two or more threads, and where nothing else
/// needs that worker meanwhile; `body` should not wait on rayon work of
/// its own, which would find the helper's worker busy (it stays correct:
/// see [`Team::help`]).
pub(crate) fn with_team<R: Send>(body: impl FnOnce(&Team) -> R + Send) -> R {
    let team = Team {
        posted: AtomicPtr::new(ptr::null_mut()),
        finished: AtomicBool::new(false),
        caller: Sleeper::new(),
        helper: Sleeper::new(),
        starved: AtomicBool::new(false),
        missed: AtomicU32::new(0),
    };
    let (result, ()) = rayon::join(
        || {
            team.caller.thread.get_or_init(thread::current);
            let result = panic::catch_unwind(AssertUnwindSafe(|| body(&team)));
            team.finished.store(true, Ordering::SeqCst);
            team.helper.wake();
            result
        },
        || team.help(),
    );
    result.unwrap_or_else(|p| panic::resume_unwind(p))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::{Duration, Instant};

    fn pool(threads: usize) -> rayon::ThreadPool {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
    }

    #[test]
    fn join_returns_both_results_on_one_and_two_threads() {
        for threads in [1, 2] {
            let sums = pool(threads).install(|| {
                with_team(|team| {
                    let mut v: Vec<u64> = (0..1000).collect();
                    let mut sums = Vec::new();
                    for round in 0..200u64 {
                        let (lo, hi) = v.split_at_mut(400);
                        let (a, b) = team.join(
                            || {
                                lo.iter_mut()
                                    .map(|x| std::mem::replace(x, *x + round))
                                    .sum::<u64>()
                            },
                            || {
                                hi.iter_mut()
                                    .map(|x| std::mem::replace(x, *x + 1))
                                    .sum::<u64>()
                            },
                        );
                        sums.push((a, b));
                    }
                    (sums, v)
                })
            });
            let (sums, v) = sums;
            // Hand sums: after r rounds, lo[i] = i + Σ_{s<r} s, hi[i] = i + r.
            for (r, &(a, b)) in sums.iter().enumerate() {
                let r = r as u64;
                assert_eq!(
                    a,
                    (0..400).sum::<u64>() + 400 * (r * r.saturating_sub(1) / 2)
                );
                assert_eq!(b, (400..1000).sum::<u64>() + 600 * r);
            }
            assert_eq!(v[999], 999 + 200);
            assert_eq!(v[0], 200 * 199 / 2);
        }
    }

    #[test]
    fn the_helper_takes_work_on_two_threads() {
        let here = thread::current().id();
        let started = Instant::now();
        let elsewhere = pool(2).install(|| {
            // A fresh team per try (one that has missed jobs stops posting).
            while started.elapsed() < Duration::from_secs(20) {
                let ran = AtomicBool::new(false);
                let moved = with_team(|team| {
                    let here = thread::current().id();
                    let ((), there) = team.join(
                        // Give the helper up to 5 ms to wake and take `b`.
                        || {
                            let t = Instant::now();
                            while !ran.load(Ordering::SeqCst)
                                && t.elapsed() < Duration::from_millis(5)
                            {
                                std::hint::spin_loop();
                            }
                        },
                        || {
                            ran.store(true, Ordering::SeqCst);
                            thread::current().id()
                        },
                    );
                    there != here
                });
                if moved {
                    return true;
                }
            }
            false
        });
        assert!(elsewhere, "no job ran on the helper in 20 s");
        assert_eq!(thread::current().id(), here);
    }

    /// Jobs the helper never gets to (a caller whose halves end before the
    /// helper can take them) stop the sharing once the helper has arrived:
    /// the rest run here, every one once.
    #[test]
    fn a_team_whose_helper_misses_jobs_stops_posting() {
        let count = std::sync::atomic::AtomicUsize::new(0);
        let started = Instant::now();
        let starved = pool(2).install(|| {
            with_team(|team| {
                while started.elapsed() < Duration::from_secs(20) {
                    team.join(
                        || count.fetch_add(1, Ordering::Relaxed),
                        || count.fetch_add(1, Ordering::Relaxed),
                    );
                    if team.starved.load(Ordering::Relaxed) {
                        break;
                    }
                }
                for _ in 0..100 {
                    team.join(
                        || count.fetch_add(1, Ordering::Relaxed),
                        || count.fetch_add(1, Ordering::Relaxed),
                    );
                }
                team.starved.load(Ordering::Relaxed)
            })
        });
        // Whether or not the helper kept up, every closure ran once.
        let n = count.into_inner();
        assert_eq!(n % 2, 0);
        assert!(n >= 200);
        // The caller's one-instruction halves end before the helper, a
        // core away, can take the job: eight in a row come in microseconds.
        assert!(starved, "the team never stopped posting in 20 s");
    }

    /// A body that waits on rayon work of its own may run the helper's job
    /// on its own thread; that must not wait for the body's end.
    #[test]
    fn a_body_that_uses_rayon_itself_ends() {
        use rayon::prelude::*;
        for threads in [1, 2] {
            let sum = pool(threads).install(|| {
                with_team(|team| {
                    let mut total = 0u64;
                    for round in 0..50u64 {
                        let s: u64 = (0..10_000u64).into_par_iter().map(|i| i + round).sum();
                        let (a, b) = team.join(|| s, || round);
                        total += a + b;
                    }
                    total
                })
            });
            let want: u64 = (0..50u64)
                .map(|r| (0..10_000u64).sum::<u64>() + 10_000 * r + r)
                .sum();
            assert_eq!(sum, want, "{threads} threads");
        }
    }

    #[test]
    fn halves_runs_both_halves_whichever_is_longer() {
        for (first_len, second_len) in [(3, 5), (5, 3), (4, 4)] {
            let (mut first, mut second) = (0, 0);
            pool(2).install(|| {
                with_team(|team| team.halves(first_len, second_len, || first += 1, || second += 1))
            });
            assert_eq!((first, second), (1, 1));
        }
    }

    #[test]
    fn nested_joins_run_every_closure_once() {
        let count = std::sync::atomic::AtomicUsize::new(0);
        let bump = || count.fetch_add(1, Ordering::Relaxed);
        pool(2).install(|| {
            with_team(|team| {
                for _ in 0..100 {
                    team.join(
                        || team.join(bump, bump),
                        || team.join(bump, || team.join(bump, bump)),
                    );
                }
            })
        });
        assert_eq!(count.into_inner(), 500);
    }

    #[test]
    fn a_panic_in_either_half_reaches_the_caller() {
        for (in_a, threads) in [(true, 1), (true, 2), (false, 1), (false, 2)] {
            let caught = pool(threads).install(|| {
                panic::catch_unwind(AssertUnwindSafe(|| {
                    with_team(|team| {
                        team.join(
                            || assert!(!in_a, "planted in a"),
                            || assert!(in_a, "planted in b"),
                        )
                    })
                }))
            });
            let message = caught.expect_err("the panic comes through");
            let text = message
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| message.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_default();
            assert_eq!(text, if in_a { "planted in a" } else { "planted in b" });
        }
    }
}
