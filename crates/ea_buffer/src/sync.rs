//! The atomics of the slot protocol, swapped for loom's when the crate is built with
//! `RUSTFLAGS="--cfg loom"` so that the model tests in `tests/loom.rs` explore every interleaving.

#[cfg(loom)]
pub(crate) use loom::sync::atomic::{fence, AtomicU32, AtomicU64, Ordering};
#[cfg(not(loom))]
pub(crate) use std::sync::atomic::{fence, AtomicU32, AtomicU64, Ordering};

/// One step of a wait loop: a CPU hint first, then yielding the thread (under loom: yielding, so
/// that the model checker can schedule the thread being waited for).
#[inline]
pub(crate) fn spin(round: &mut u32) {
    #[cfg(loom)]
    {
        let _ = round;
        loom::thread::yield_now();
    }
    #[cfg(not(loom))]
    {
        if *round < 64 {
            std::hint::spin_loop();
        } else {
            std::thread::yield_now();
        }
        *round = round.saturating_add(1);
    }
}

/// A value alone on its cache lines (two 64-byte lines, as adjacent-line prefetchers pair them).
#[repr(align(128))]
#[derive(Debug)]
pub(crate) struct Padded<T>(pub T);

impl<T> std::ops::Deref for Padded<T> {
    type Target = T;
    fn deref(&self) -> &T {
        &self.0
    }
}
