//! Two-way fork/join for the trainer's hot loop: `join(a, b)` runs `a` on the caller's thread and
//! `b` on one persistent worker thread, and returns when both are done.
//!
//! Why not rayon or a spawned thread: one update makes a few dozen joins of 20–300 µs each, so
//! the hand-off must cost microseconds. The worker spins briefly between jobs and parks after
//! [`IDLE_BEFORE_PARK`] without one (e.g. while the evaluator runs the simulator), so an idle
//! trainer uses no CPU. A sequential `Pair` runs `a` then `b`: callers split their work the same
//! way either way, which is what makes results bit-identical for 1 and 2 threads.
use std::cell::UnsafeCell;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering::*};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// How long the worker spins for the next job before it parks.
const IDLE_BEFORE_PARK: Duration = Duration::from_micros(300);

/// Runs pairs of closures, on two threads or (sequentially) on one.
pub struct Pair {
    worker: Option<Worker>,
}

struct Worker {
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
}

/// A lifetime-erased job; `join` keeps the closure alive until the worker reports it done.
#[derive(Clone, Copy)]
struct Job(*mut (dyn FnMut() + Send));
// SAFETY: the closure behind the pointer is `Send`, and only one thread touches it at a time.
unsafe impl Send for Job {}

struct Shared {
    /// Bumped by the caller to post a job; the worker runs one job per increment.
    posted: AtomicU64,
    /// The last job number the worker finished.
    finished: AtomicU64,
    job: UnsafeCell<Option<Job>>,
    panicked: AtomicBool,
    sleeping: AtomicBool,
    quit: AtomicBool,
}
// SAFETY: `job` is written by the caller only while the worker waits for `posted` to move, and
// read by the worker only after it has (Acquire/Release on `posted`).
unsafe impl Sync for Shared {}

impl Pair {
    /// `threads <= 1`: sequential; otherwise one extra worker thread.
    pub fn new(threads: usize) -> Self {
        if threads <= 1 {
            return Pair { worker: None };
        }
        let shared = Arc::new(Shared {
            posted: AtomicU64::new(0),
            finished: AtomicU64::new(0),
            job: UnsafeCell::new(None),
            panicked: AtomicBool::new(false),
            sleeping: AtomicBool::new(false),
            quit: AtomicBool::new(false),
        });
        let s = shared.clone();
        let thread = std::thread::Builder::new()
            .name("cassette-train".into())
            .spawn(move || worker_loop(&s))
            .expect("spawning the trainer's worker thread");
        Pair { worker: Some(Worker { shared, thread: Some(thread) }) }
    }

    pub fn threads(&self) -> usize {
        if self.worker.is_some() { 2 } else { 1 }
    }

    /// Runs `a` here and `b` on the worker (or `a` then `b`), and returns both results.
    /// `&mut self`: joins on one `Pair` can never overlap (not from two threads, not nested inside
    /// `a` or `b`), which the worker's one job slot relies on; the borrow checker holds that.
    pub fn join<RA, RB: Send>(&mut self, a: impl FnOnce() -> RA, b: impl FnOnce() -> RB + Send) -> (RA, RB) {
        let Some(w) = &self.worker else {
            let ra = a();
            return (ra, b());
        };
        let (mut b, mut rb) = (Some(b), None);
        let mut job = || rb = Some((b.take().expect("job runs once"))());
        let job: &mut (dyn FnMut() + Send) = &mut job;
        // SAFETY: erases the closure's lifetime; `Wait` below blocks (also when `a` panics) until
        // the worker has finished with it, so it never outlives this frame.
        let job: *mut (dyn FnMut() + Send + 'static) = unsafe { std::mem::transmute(job) };
        let number = w.post(Job(job));
        let wait = Wait { shared: &w.shared, number };
        let ra = a();
        drop(wait);
        if w.shared.panicked.swap(false, AcqRel) {
            panic!("the trainer's worker thread panicked");
        }
        (ra, rb.expect("the worker ran the job"))
    }
}

impl Worker {
    fn post(&self, job: Job) -> u64 {
        let s = &self.shared;
        // SAFETY: the worker has finished every earlier job (joins never overlap) and reads
        // `job` only after it sees the increment below.
        unsafe { *s.job.get() = Some(job) };
        let number = s.posted.fetch_add(1, SeqCst) + 1;
        // Pairs with the worker's `sleeping` store then `posted` load: one of us sees the other.
        if s.sleeping.load(SeqCst) {
            self.thread.as_ref().expect("worker alive").thread().unpark();
        }
        number
    }
}

/// Blocks until the worker finished job `number`.
struct Wait<'a> {
    shared: &'a Shared,
    number: u64,
}

impl Drop for Wait<'_> {
    fn drop(&mut self) {
        let mut spins = 0u32;
        while self.shared.finished.load(Acquire) < self.number {
            spins += 1;
            if spins < 2_000 {
                std::hint::spin_loop();
            } else {
                std::thread::yield_now(); // the worker may be descheduled on a loaded box
            }
        }
    }
}

fn worker_loop(s: &Shared) {
    let mut done = 0u64;
    loop {
        let mut idle_since: Option<Instant> = None;
        let mut spins = 0u32;
        while s.posted.load(Acquire) == done {
            if s.quit.load(Acquire) {
                return;
            }
            spins += 1;
            if !spins.is_multiple_of(64) {
                std::hint::spin_loop();
                continue;
            }
            let since = *idle_since.get_or_insert_with(Instant::now);
            if since.elapsed() > IDLE_BEFORE_PARK {
                s.sleeping.store(true, SeqCst);
                if s.posted.load(SeqCst) == done && !s.quit.load(SeqCst) {
                    std::thread::park();
                }
                s.sleeping.store(false, SeqCst);
                idle_since = None;
            }
        }
        // SAFETY: the caller wrote `job` before bumping `posted` (Acquire above) and keeps the
        // closure alive until `finished` reaches this job's number.
        let Job(job) = unsafe { (*s.job.get()).expect("posted job") };
        if catch_unwind(AssertUnwindSafe(|| unsafe { (*job)() })).is_err() {
            s.panicked.store(true, Release);
        }
        done += 1;
        s.finished.store(done, Release);
    }
}

impl Drop for Pair {
    fn drop(&mut self) {
        if let Some(w) = &mut self.worker {
            w.shared.quit.store(true, SeqCst);
            if let Some(t) = w.thread.take() {
                t.thread().unpark();
                let _ = t.join();
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn join_runs_both_sides_and_returns_their_results() {
        for threads in [1, 2] {
            let mut pair = Pair::new(threads);
            let mut data = vec![0u64; 1000];
            for round in 0..200u64 {
                let (lo, hi) = data.split_at_mut(500);
                let (a, b) = pair.join(
                    || {
                        lo.iter_mut()
                            .map(|x| {
                                *x += round;
                                *x
                            })
                            .sum::<u64>()
                    },
                    || {
                        hi.iter_mut()
                            .map(|x| {
                                *x += 2 * round;
                                *x
                            })
                            .sum::<u64>()
                    },
                );
                assert_eq!((a, b), (500 * (0..=round).sum::<u64>(), 1000 * (0..=round).sum::<u64>()));
            }
            // After a long idle gap the worker has parked; the next join must wake it.
            std::thread::sleep(IDLE_BEFORE_PARK * 3);
            assert_eq!(pair.join(|| 1, || 2), (1, 2));
        }
    }

    #[test]
    fn a_panic_on_the_worker_reaches_the_caller() {
        let mut pair = Pair::new(2);
        let r = catch_unwind(AssertUnwindSafe(|| pair.join(|| 1, || -> i32 { panic!("boom") })));
        assert!(r.is_err());
        assert_eq!(pair.join(|| 3, || 4), (3, 4), "usable after a panic");
    }
}
