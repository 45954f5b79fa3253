//! Independent runs side by side: the verify problems and the stress cases
//! are separate simulations, and every simulation gives the same bits for
//! any thread count (`mppic-core/tests/thread_count.rs`), so running two of
//! them at once on one thread each gives the same report as running them
//! one after the other on two threads, in less time: one simulation on two
//! threads reaches 1.5–1.6× of one thread here, two simulations reach 2×.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

/// One independent run: a name for the progress lines, a rough cost (any
/// unit; the costliest start first, so the last to start are short) and the
/// work itself.
pub struct Job<'a, T> {
    /// Shown when the job starts and ends.
    pub name: String,
    /// Expected run time relative to the other jobs (e.g. seconds).
    pub cost: f64,
    /// The run.
    pub run: Box<dyn FnOnce() -> T + Send + 'a>,
}

impl<'a, T> Job<'a, T> {
    /// A job named `name` of expected cost `cost`.
    pub fn new(name: impl Into<String>, cost: f64, run: impl FnOnce() -> T + Send + 'a) -> Self {
        Self {
            name: name.into(),
            cost,
            run: Box::new(run),
        }
    }
}

/// How many jobs run at once, and on how many threads each.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Layout {
    /// Jobs running at once.
    pub workers: usize,
    /// Worker threads of each job.
    pub threads: usize,
}

impl Layout {
    /// `workers` jobs at once (default: one per core, at most `jobs`), the
    /// cores shared evenly among them (at least one thread each).
    pub fn new(workers: Option<usize>, jobs: usize) -> Self {
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        let workers = workers.unwrap_or(cores).clamp(1, jobs.max(1));
        Self {
            workers,
            threads: (cores / workers).max(1),
        }
    }

    /// Worker threads of the last job to start: every thread of the layout.
    /// When it starts no job is left for the other workers, whose cores
    /// would sit idle as they finish; with the whole layout's threads it
    /// takes them up (sharing them until the others end). The same bits on
    /// any thread count, so the same report.
    pub fn last_threads(&self) -> usize {
        self.workers * self.threads
    }
}

/// A job that panicked: its name and the panic's message.
#[derive(Debug, Clone, PartialEq)]
pub struct Panicked {
    /// The job's name.
    pub name: String,
    /// What it panicked with.
    pub message: String,
}

/// Run `jobs` as `layout` says and return their results in the order given;
/// the last to start runs on [`Layout::last_threads`].
/// Progress goes to stderr: a line when each job starts and when it ends. A
/// job that panics is reported as [`Panicked`] (its message was printed when
/// it happened) and the others go on.
pub fn run_all<T: Send>(
    label: &str,
    jobs: Vec<Job<'_, T>>,
    layout: Layout,
) -> Vec<Result<T, Panicked>> {
    let total = jobs.len();
    let mut order: Vec<usize> = (0..total).collect();
    order.sort_by(|&a, &b| jobs[b].cost.total_cmp(&jobs[a].cost));
    let slots: Vec<Mutex<Option<Job<'_, T>>>> =
        jobs.into_iter().map(|j| Mutex::new(Some(j))).collect();
    let results: Vec<Mutex<Option<Result<T, Panicked>>>> =
        (0..total).map(|_| Mutex::new(None)).collect();
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let started = Instant::now();
    eprintln!(
        "{label}: {total} runs, {} at a time on {} thread{} each",
        layout.workers,
        layout.threads,
        if layout.threads == 1 { "" } else { "s" }
    );
    std::thread::scope(|scope| {
        for _ in 0..layout.workers {
            scope.spawn(|| {
                let pool = rayon::ThreadPoolBuilder::new()
                    .num_threads(layout.threads)
                    .build()
                    .expect("a thread pool for the job");
                loop {
                    let k = next.fetch_add(1, Ordering::SeqCst);
                    let Some(&index) = order.get(k) else {
                        break;
                    };
                    let job = slots[index]
                        .lock()
                        .expect("job slot")
                        .take()
                        .expect("each job runs once");
                    let last = k + 1 == total && layout.last_threads() > layout.threads;
                    let last_pool = last.then(|| {
                        rayon::ThreadPoolBuilder::new()
                            .num_threads(layout.last_threads())
                            .build()
                            .expect("a thread pool for the last job")
                    });
                    eprintln!(
                        "{label}: start {}{} ({:.0} s in)",
                        job.name,
                        if last {
                            format!(" on {} threads, the last", layout.last_threads())
                        } else {
                            String::new()
                        },
                        started.elapsed().as_secs_f64()
                    );
                    let t = Instant::now();
                    let run = job.run;
                    let out = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                        last_pool.as_ref().unwrap_or(&pool).install(run)
                    }))
                    .map_err(|payload| Panicked {
                        name: job.name.clone(),
                        message: panic_message(payload.as_ref()),
                    });
                    let finished = done.fetch_add(1, Ordering::SeqCst) + 1;
                    eprintln!(
                        "{label}: [{finished}/{total}] {} {} in {:.1} s ({:.0} s in)",
                        job.name,
                        if out.is_ok() { "done" } else { "PANICKED" },
                        t.elapsed().as_secs_f64(),
                        started.elapsed().as_secs_f64()
                    );
                    *results[index].lock().expect("result slot") = Some(out);
                }
            });
        }
    });
    results
        .into_iter()
        .map(|r| r.into_inner().expect("result slot").expect("every job ran"))
        .collect()
}

/// The text of a panic's payload (`panic!` with a message gives a `String`
/// or a `&str`).
fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    payload
        .downcast_ref::<String>()
        .cloned()
        .or_else(|| payload.downcast_ref::<&str>().map(|s| s.to_string()))
        .unwrap_or_else(|| "a panic without a message".into())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn results_come_back_in_the_order_given_whatever_order_they_ran() {
        let jobs: Vec<Job<'_, (usize, usize)>> = (0..7)
            .map(|k| {
                Job::new(format!("job {k}"), (k % 3) as f64, move || {
                    (k, rayon::current_num_threads())
                })
            })
            .collect();
        let layout = Layout {
            workers: 3,
            threads: 2,
        };
        let out: Vec<_> = run_all("test", jobs, layout)
            .into_iter()
            .map(|r| r.expect("no job panics"))
            .collect();
        assert_eq!(
            out.iter().map(|r| r.0).collect::<Vec<_>>(),
            (0..7).collect::<Vec<_>>()
        );
        // Each job ran inside its worker's pool, but the last to start (the
        // cheapest, given last: job 6) on every thread of the layout.
        for (k, threads) in &out {
            let want = if *k == 6 { 6 } else { 2 };
            assert_eq!(*threads, want, "job {k}: {out:?}");
        }
    }

    #[test]
    fn a_panicking_job_is_reported_by_name_and_the_others_finish() {
        let jobs: Vec<Job<'_, usize>> = (0..4)
            .map(|k| {
                Job::new(format!("job {k}"), 1.0, move || {
                    if k == 1 {
                        panic!("case {k} would not load");
                    }
                    k * 10
                })
            })
            .collect();
        let layout = Layout {
            workers: 2,
            threads: 1,
        };
        let out = run_all("test", jobs, layout);
        assert_eq!(out[0], Ok(0));
        assert_eq!(
            out[1],
            Err(Panicked {
                name: "job 1".into(),
                message: "case 1 would not load".into()
            })
        );
        assert_eq!(out[2], Ok(20));
        assert_eq!(out[3], Ok(30));
    }

    #[test]
    fn the_layout_shares_the_cores_and_never_asks_for_more_workers_than_jobs() {
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        let l = Layout::new(Some(1), 9);
        assert_eq!(
            l,
            Layout {
                workers: 1,
                threads: cores
            }
        );
        let l = Layout::new(Some(50), 3);
        assert_eq!(l.workers, 3);
        assert_eq!(l.threads, (cores / 3).max(1));
        let l = Layout::new(None, 9);
        assert_eq!(l.workers, cores.min(9));
        assert!(l.workers * l.threads <= cores.max(l.workers));
    }
}
