//! A two-thread team for the passes of one solve on a grid too small for
//! rayon's fork and join.
//!
//! A pass over a 9,000-cell level takes a few microseconds; handing half of
//! it to a rayon worker that has gone to sleep costs about as much as it
//! saves (measured in sessions 13 and 14, `docs/performance.md`). A [`Team`]
//! is the calling thread and one helper taken from the rayon pool for the
//! whole solve, which spins between passes instead of sleeping, so handing
//! it half a pass costs a cache line's trip between the cores.
//!
//! The callers split each pass at a fixed place (half the planes, or the
//! reduction chunk boundary nearest half the cells), and each half computes
//! its cells and its chunks' partial sums exactly as the one-thread pass
//! does: the results do not depend on whether the helper took its half or
//! the caller ran both, nor on the thread count.

use std::panic::{self, AssertUnwindSafe};
use std::ptr;
use std::sync::atomic::{AtomicBool, AtomicPtr, Ordering};
use std::thread;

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

/// The calling thread and one spinning helper (see the module docs). Made
/// by [`with_team`].
pub(crate) struct Team {
    /// The job waiting for the helper, or null. Only a poster that found
    /// it null posts; the poster takes its job back if the helper has not.
    posted: AtomicPtr<Job>,
    /// Set when the team's body has returned: the helper leaves.
    finished: AtomicBool,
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
        // waits) finds the slot taken and runs its `b` here instead.
        let posted = self
            .posted
            .compare_exchange(
                ptr::null_mut(),
                job_ptr,
                Ordering::AcqRel,
                Ordering::Acquire,
            )
            .is_ok();
        // `a` may panic; `slot` must outlive the helper's use of it.
        let result_a = panic::catch_unwind(AssertUnwindSafe(a));
        let taken_back = posted
            && self
                .posted
                .compare_exchange(
                    job_ptr,
                    ptr::null_mut(),
                    Ordering::AcqRel,
                    Ordering::Acquire,
                )
                .is_ok();
        if !posted || taken_back {
            // SAFETY: the job was never taken (or never posted), so this
            // thread alone owns `slot`, whose closure has not run.
            unsafe { (job.run)(job.data) };
        } else {
            // The helper took it: it touches `job` last when it sets `done`.
            while !job.done.load(Ordering::Acquire) {
                std::hint::spin_loop();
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

    /// The helper's loop: takes and runs posted jobs until the body ends.
    fn help(&self) {
        loop {
            let job = self.posted.load(Ordering::Acquire);
            if !job.is_null() {
                let took = self
                    .posted
                    .compare_exchange(job, ptr::null_mut(), Ordering::AcqRel, Ordering::Acquire)
                    .is_ok();
                if took {
                    // SAFETY: taking the job off `posted` makes this thread
                    // its only runner; its poster waits for `done` before
                    // its stack frame (holding the job and its slot) ends,
                    // and this thread does not touch the job after that.
                    unsafe {
                        ((*job).run)((*job).data);
                        (*job).done.store(true, Ordering::Release);
                    }
                }
                continue;
            }
            if self.finished.load(Ordering::Acquire) {
                return;
            }
            std::hint::spin_loop();
        }
    }
}

/// Runs `body` with a [`Team`] of this thread and one rayon worker, which
/// spins while `body` runs (if no worker is free, `body`'s halves all run
/// here, with the same results). Call it only where the pool has two or
/// more threads, and where nothing else needs that worker meanwhile.
pub(crate) fn with_team<R: Send>(body: impl FnOnce(&Team) -> R + Send) -> R {
    let team = Team {
        posted: AtomicPtr::new(ptr::null_mut()),
        finished: AtomicBool::new(false),
    };
    let (result, ()) = rayon::join(
        || {
            let result = panic::catch_unwind(AssertUnwindSafe(|| body(&team)));
            team.finished.store(true, Ordering::Release);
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
            with_team(|team| {
                let here = thread::current().id();
                while started.elapsed() < Duration::from_secs(20) {
                    let ((), there) = team.join(
                        || {
                            std::hint::black_box((0..2000).sum::<u64>());
                        },
                        || thread::current().id(),
                    );
                    if there != here {
                        return true;
                    }
                }
                false
            })
        });
        assert!(elsewhere, "no job ran on the helper in 20 s");
        assert_eq!(thread::current().id(), here);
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
