//! The threads the passes spread an ensemble's members over: the caller's own and helper
//! threads that belong to one [`Threads`] (never the process's global pool).
//!
//! An update hands out a dozen small pieces of work in a row (each network's pass, each Adam
//! step), a few hundred microseconds each, with short serial stretches between them. A pool
//! whose workers fall asleep between pieces, and whose caller blocks while they work, pays
//! a thread wake-up (a futex and, under a hypervisor, an inter-processor interrupt: tens of
//! microseconds) per worker and piece, more than a second core saves at these sizes. Here
//! the caller works on the first share itself, and the helpers keep spinning for [`SPIN`]
//! after a piece before they sleep, so that within an update nobody is woken; the caller
//! waits for the helpers spinning as long, then asleep (on a busy machine a helper may have
//! lost its core, and a spinning caller would only take more of it).

use std::cell::UnsafeCell;
use std::panic::{catch_unwind, resume_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

use crate::mlp::MlpError;

/// How long an idle helper waits for the next piece of work spinning before it sleeps (and the
/// caller for the helpers), unless [`SPIN_ENV`] says otherwise: longer than the serial
/// stretches inside one update, shorter than the gap between two updates (Python drawing the
/// next batch), so that it does not compete with the caller's thread there. On a machine whose
/// cores are all taken by other work, spinning only delays the thread that has lost its core:
/// there a few microseconds (`MASAC_SPIN_US=5`) did better.
pub const SPIN: Duration = Duration::from_micros(50);

/// The environment variable that sets [`SPIN`] in microseconds, read once.
pub const SPIN_ENV: &str = "MASAC_SPIN_US";

/// The threads a [`crate::Workspace`] spreads an ensemble's members over: one (the caller's),
/// or the caller's and `count - 1` helpers of this value's own, shared by its clones. Items
/// are split into contiguous runs, one per thread, the first run the caller's; each member's
/// arithmetic is the same on any thread, and what several members add up (an input's
/// gradient) is summed afterwards in member order, so that every thread count gives the same
/// bits. A call made while another thread's call holds the helpers runs on its caller alone
/// (the same bits again).
#[derive(Clone, Default)]
pub struct Threads(Option<Arc<Team>>);

impl Threads {
    /// `threads` threads (1: the caller's alone, no helpers).
    pub fn new(threads: usize) -> Result<Threads, MlpError> {
        if threads == 0 {
            return Err(MlpError::Shape(
                "threads: expected a positive count, got 0".into(),
            ));
        }
        if threads == 1 {
            return Ok(Threads(None));
        }
        Team::new(threads - 1)
            .map(|t| Threads(Some(Arc::new(t))))
            .map_err(|e| MlpError::Shape(format!("threads: no {threads} threads ({e})")))
    }

    /// How many threads (the caller's included).
    pub fn count(&self) -> usize {
        self.0.as_ref().map_or(1, |t| t.helpers.len() + 1)
    }

    /// `f` on every item, the items split into contiguous runs, one per thread (the first on
    /// the calling thread), each run with a scratch of its own (`scratch` holds at least
    /// [`Threads::count`]).
    pub(crate) fn run<T: Send, S: Send>(
        &self,
        items: Vec<T>,
        scratch: &mut [S],
        f: impl Fn(T, &mut S) + Sync,
    ) {
        let team = match &self.0 {
            Some(team) if items.len() > 1 => team,
            _ => return serial(items, &mut scratch[0], &f),
        };
        let Some(_held) = team.hold() else {
            return serial(items, &mut scratch[0], &f);
        };
        let per = items.len().div_ceil(self.count());
        let mut items = items.into_iter();
        let runs: Vec<Run<'_, T, S>> = scratch[..self.count()]
            .iter_mut()
            .map(|s| Mutex::new(Some((items.by_ref().take(per).collect(), s))))
            .collect();
        let task = |k: usize| {
            let taken = runs[k].lock().map(|mut r| r.take());
            if let Ok(Some((run, s))) = taken {
                serial(run, s, &f);
            }
        };
        team.broadcast(&task);
    }
}

fn spin() -> Duration {
    static SPIN_FOR: std::sync::OnceLock<Duration> = std::sync::OnceLock::new();
    *SPIN_FOR.get_or_init(|| {
        std::env::var(SPIN_ENV)
            .ok()
            .and_then(|v| v.parse().ok())
            .map_or(SPIN, Duration::from_micros)
    })
}

fn serial<T, S>(items: Vec<T>, s: &mut S, f: &impl Fn(T, &mut S)) {
    for item in items {
        f(item, s);
    }
}

/// One thread's items and scratch, taken by the thread.
type Run<'s, T, S> = Mutex<Option<(Vec<T>, &'s mut S)>>;

/// A piece of work for every thread: called with the thread's index (the caller's is 0).
type Task<'a> = dyn Fn(usize) + Sync + 'a;

/// The helpers and what they share with the caller.
struct Team {
    shared: Arc<Shared>,
    helpers: Vec<std::thread::JoinHandle<()>>,
    /// a caller is handing out work (the helpers serve one at a time)
    held: AtomicBool,
}

struct Shared {
    /// bumped once per piece of work (and once to stop)
    epoch: AtomicU64,
    /// the piece of the current epoch: written by the caller before it bumps `epoch`, read by
    /// the helpers after they see it, valid until `pending` is back to zero
    task: UnsafeCell<Option<*const Task<'static>>>,
    /// helpers yet to finish the current piece
    pending: AtomicUsize,
    panicked: AtomicBool,
    stop: AtomicBool,
    /// helpers asleep (or about to be) on `wake`
    sleepers: AtomicUsize,
    /// the caller asleep (or about to be) on `done` (0 or 1)
    caller_sleeps: AtomicUsize,
    lock: Mutex<()>,
    wake: Condvar,
    done: Condvar,
}

// SAFETY: `task` is written only by the caller holding the team while no helper reads it
// (between pieces) and read by helpers only during a piece (see `Team::broadcast`); the task
// it points to is `Sync`
unsafe impl Sync for Shared {}
unsafe impl Send for Shared {}

/// Releases the team when the handing out ends (a panic included).
struct Held<'a>(&'a AtomicBool);

impl Drop for Held<'_> {
    fn drop(&mut self) {
        self.0.store(false, Ordering::Release);
    }
}

impl Team {
    fn new(helpers: usize) -> std::io::Result<Team> {
        let shared = Arc::new(Shared {
            epoch: AtomicU64::new(0),
            task: UnsafeCell::new(None),
            pending: AtomicUsize::new(0),
            panicked: AtomicBool::new(false),
            stop: AtomicBool::new(false),
            sleepers: AtomicUsize::new(0),
            caller_sleeps: AtomicUsize::new(0),
            lock: Mutex::new(()),
            wake: Condvar::new(),
            done: Condvar::new(),
        });
        let mut team = Team {
            shared: shared.clone(),
            helpers: Vec::with_capacity(helpers),
            held: AtomicBool::new(false),
        };
        for k in 1..=helpers {
            let shared = shared.clone();
            let handle = std::thread::Builder::new()
                .name(format!("ensemble_mlp-{k}"))
                .spawn(move || helper(&shared, k))?;
            team.helpers.push(handle); // on an error, dropping `team` stops those started
        }
        Ok(team)
    }

    fn hold(&self) -> Option<Held<'_>> {
        self.held
            .compare_exchange(false, true, Ordering::Acquire, Ordering::Relaxed)
            .is_ok()
            .then(|| Held(&self.held))
    }

    /// Runs `task(k)` on helper `k` (1..) and `task(0)` on the caller, returning when all
    /// are done (a panic in any is resumed here, after all are done). The caller holds the
    /// team.
    fn broadcast(&self, task: &Task<'_>) {
        let s = &*self.shared;
        // SAFETY: the lifetime is erased for the helpers, which stop using the pointer before
        // `pending` reaches zero, and this function does not return (nor unwind) before that
        let task_ptr: *const Task<'static> = unsafe { std::mem::transmute(task) };
        // SAFETY: no helper reads `task` between pieces (see `Shared`)
        unsafe { *s.task.get() = Some(task_ptr) };
        s.panicked.store(false, Ordering::Relaxed);
        s.pending.store(self.helpers.len(), Ordering::Relaxed);
        s.epoch.fetch_add(1, Ordering::SeqCst);
        if s.sleepers.load(Ordering::SeqCst) > 0 {
            let _guard = s.lock.lock().unwrap_or_else(|e| e.into_inner());
            s.wake.notify_all();
        }
        let mine = catch_unwind(AssertUnwindSafe(|| task(0)));
        wait_for(
            s,
            || s.pending.load(Ordering::SeqCst) == 0,
            &s.caller_sleeps,
            &s.done,
        );
        // SAFETY: every helper is done with the piece
        unsafe { *s.task.get() = None };
        if let Err(payload) = mine {
            resume_unwind(payload);
        }
        if s.panicked.load(Ordering::Acquire) {
            panic!("ensemble_mlp: a helper thread panicked");
        }
    }
}

impl Drop for Team {
    fn drop(&mut self) {
        let s = &*self.shared;
        s.stop.store(true, Ordering::SeqCst);
        s.epoch.fetch_add(1, Ordering::SeqCst);
        {
            let _guard = s.lock.lock().unwrap_or_else(|e| e.into_inner());
            s.wake.notify_all();
        }
        for h in self.helpers.drain(..) {
            let _ = h.join();
        }
    }
}

/// Returns once `ready()`: spinning for [`SPIN`] at most, then asleep on `cv`, counted in
/// `asleep` (whoever makes `ready` true checks `asleep` after and wakes `cv` under the lock).
fn wait_for(s: &Shared, ready: impl Fn() -> bool, asleep: &AtomicUsize, cv: &Condvar) {
    let started = Instant::now();
    let mut spins = 0u32;
    while !ready() {
        std::hint::spin_loop();
        spins += 1;
        if spins.is_multiple_of(256) && started.elapsed() > spin() {
            let mut guard = s.lock.lock().unwrap_or_else(|e| e.into_inner());
            asleep.fetch_add(1, Ordering::SeqCst);
            while !ready() {
                guard = cv.wait(guard).unwrap_or_else(|e| e.into_inner());
            }
            asleep.fetch_sub(1, Ordering::SeqCst);
        }
    }
}

/// Helper `k`'s loop: wait for a piece (spinning for [`SPIN`], then asleep), run its share.
fn helper(s: &Shared, k: usize) {
    let mut seen = 0u64;
    loop {
        wait_for(
            s,
            || s.epoch.load(Ordering::SeqCst) != seen,
            &s.sleepers,
            &s.wake,
        );
        seen = s.epoch.load(Ordering::Acquire);
        if s.stop.load(Ordering::Acquire) {
            return;
        }
        // SAFETY: set before the epoch was bumped, kept until `pending` is zero (see `Shared`)
        let task = unsafe { (*s.task.get()).expect("a piece of work with the epoch") };
        // SAFETY: the caller keeps the task alive until every helper has finished it
        let result = catch_unwind(AssertUnwindSafe(|| unsafe { (*task)(k) }));
        if result.is_err() {
            s.panicked.store(true, Ordering::Release);
        }
        if s.pending.fetch_sub(1, Ordering::SeqCst) == 1
            && s.caller_sleeps.load(Ordering::SeqCst) > 0
        {
            let _guard = s.lock.lock().unwrap_or_else(|e| e.into_inner());
            s.done.notify_one();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_item_runs_once_in_contiguous_runs_per_thread() {
        for threads in [1, 2, 3, 5] {
            let t = Threads::new(threads).unwrap();
            assert_eq!(t.count(), threads);
            for items in [0usize, 1, 2, 7, 64] {
                // each scratch records the items its run saw, in order
                let mut seen: Vec<Vec<usize>> = vec![Vec::new(); threads];
                t.run((0..items).collect(), &mut seen, |i, s| s.push(i));
                let all: Vec<usize> = seen.iter().flatten().copied().collect();
                assert_eq!(all, (0..items).collect::<Vec<_>>(), "{threads} threads");
                let per = items.div_ceil(threads).max(1);
                for run in seen.iter().filter(|r| !r.is_empty()) {
                    assert!(run.len() <= per);
                }
            }
        }
    }

    #[test]
    fn helpers_and_caller_work_after_sleeping_and_a_panic_reaches_the_caller() {
        let t = Threads::new(2).unwrap();
        let mut sums = vec![0usize; 2];
        std::thread::sleep(spin() * 5 + SPIN); // the helper is asleep by now
        t.run((1..=10).collect(), &mut sums, |i, s| *s += i);
        assert_eq!(sums, vec![15, 40]);
        // the caller waits asleep for a slow helper
        let mut seen = vec![Vec::new(); 2];
        t.run(vec![0, 1], &mut seen, |i, s: &mut Vec<usize>| {
            if i == 1 {
                std::thread::sleep(spin() * 20 + SPIN);
            }
            s.push(i);
        });
        assert_eq!(seen, vec![vec![0], vec![1]]);
        let caught = catch_unwind(AssertUnwindSafe(|| {
            let mut none = vec![(); 2];
            t.run(vec![0, 1], &mut none, |i, _| {
                assert_eq!(i, 0, "the helper's item")
            });
        }));
        assert!(caught.is_err());
        // the team is usable after the panic
        let mut sums = vec![0usize; 2];
        t.run(vec![1, 2, 3, 4], &mut sums, |i, s| *s += i);
        assert_eq!(sums, vec![3, 7]);
    }

    #[test]
    fn a_call_while_the_helpers_are_held_runs_on_its_caller() {
        let t = Threads::new(2).unwrap();
        let inner = t.clone();
        let mut outer = vec![Vec::new(); 2];
        t.run(vec![0, 1], &mut outer, |i, s: &mut Vec<usize>| {
            let mut sums = vec![0usize; 2];
            inner.run(vec![1, 2, 3], &mut sums, |v, s| *s += v);
            assert_eq!(sums, vec![6, 0], "item {i}: the nested call ran serially");
            s.push(i);
        });
        assert_eq!(outer, vec![vec![0], vec![1]]);
    }
}
