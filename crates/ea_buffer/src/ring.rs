//! The slot protocol: an atomic write cursor plus one sequence number per slot (a seqlock).
//!
//! A ring of `cap` slots hands out *tickets* `0, 1, 2, ...` from an atomic cursor (`fetch_add`);
//! ticket `t` lives in slot `t % cap`. Each slot has a sequence number `seq`:
//!
//! | `seq`        | meaning                                  |
//! |--------------|------------------------------------------|
//! | `0`          | never written                            |
//! | `2t + 1`     | ticket `t` is being written (odd)        |
//! | `2t + 2`     | ticket `t` is committed (even, non-zero) |
//!
//! **Writer of ticket `t`** ([`SlotRing::begin_write`] / [`SlotRing::end_write`]): waits until the
//! slot holds the committed previous ticket `t - cap` (or is empty when `t < cap`), then moves
//! `seq` to `2t + 1` with a compare-exchange (Acquire, so its data writes come after the previous
//! owner's), issues a Release fence, writes the row's data with relaxed atomic stores, and
//! publishes `2t + 2` with a Release store. Two writers whose tickets map to the same slot (the
//! ring lapped during a write) are thereby serialised; writers of different slots never wait.
//!
//! **Reader** ([`SlotRing::read_begin`] / [`SlotRing::read_validate`]): loads `s1 = seq`
//! (Acquire), rejects an empty or odd slot, copies the row with relaxed atomic loads, issues an
//! Acquire fence, and loads `seq` again: the copy is a committed row, whole, iff the second load
//! equals `s1`. (If any load of the copy saw a store of a later writer, that writer's Release
//! fence synchronises with the reader's Acquire fence, so the second load sees its odd `seq`.)
//!
//! The data is stored in atomics (`AtomicU32` / `AtomicU64` holding the bits of `f32` / `f64`),
//! so a racing read is well defined and simply rejected, never undefined behaviour; relaxed
//! atomic loads and stores compile to plain moves on x86-64 and AArch64.

use crate::sync::{fence, prefetch_range, spin, zeroed_col, AtomicU64, Col, Ordering, Padded};

/// The committed sequence number of ticket `t`.
#[inline]
pub const fn committed_seq(t: u64) -> u64 {
    2 * t + 2
}

/// A ring of slots with a write cursor and per-slot sequence numbers (no data: the columns live
/// in the store and are indexed by the slot this ring returns).
#[derive(Debug)]
pub struct SlotRing {
    cap: u64,
    /// The next ticket to hand out.
    head: Padded<AtomicU64>,
    /// How many tickets have been committed (for `len`).
    committed: Padded<AtomicU64>,
    seq: Col<AtomicU64>,
}

impl SlotRing {
    /// A ring of `cap >= 1` empty slots.
    pub fn new(cap: usize) -> Self {
        assert!(cap >= 1, "a ring needs at least one slot");
        Self {
            cap: cap as u64,
            head: Padded(AtomicU64::new(0)),
            committed: Padded(AtomicU64::new(0)),
            seq: zeroed_col(cap),
        }
    }

    /// Number of slots.
    #[inline]
    pub fn capacity(&self) -> usize {
        self.cap as usize
    }

    /// Claims `n` consecutive tickets and returns the first.
    #[inline]
    pub fn claim(&self, n: u64) -> u64 {
        self.head.fetch_add(n, Ordering::AcqRel)
    }

    /// The next ticket that will be handed out (every ticket below it is claimed).
    #[inline]
    pub fn head(&self) -> u64 {
        self.head.load(Ordering::Acquire)
    }

    /// How many tickets have been committed so far.
    #[inline]
    pub fn committed(&self) -> u64 {
        self.committed.load(Ordering::Acquire)
    }

    /// Rows currently held: committed tickets, at most the capacity.
    #[inline]
    pub fn len(&self) -> usize {
        self.committed().min(self.cap) as usize
    }

    /// Whether no row was ever committed.
    #[inline]
    pub fn is_empty(&self) -> bool {
        self.committed() == 0
    }

    /// Slots that may hold a row: `min(head, cap)`.
    #[inline]
    pub fn filled_slots(&self) -> usize {
        self.head().min(self.cap) as usize
    }

    /// The slot of ticket `t`.
    #[inline]
    pub fn slot_of(&self, t: u64) -> usize {
        (t % self.cap) as usize
    }

    /// Waits until the slot of ticket `t` may be written, marks it as being written and returns
    /// the slot. Data stores after this call are ordered after the mark.
    pub fn begin_write(&self, t: u64) -> usize {
        let slot = self.slot_of(t);
        let prev = if t >= self.cap {
            committed_seq(t - self.cap)
        } else {
            0
        };
        let mut round = 0;
        while self.seq[slot]
            .compare_exchange_weak(prev, 2 * t + 1, Ordering::Acquire, Ordering::Relaxed)
            .is_err()
        {
            spin(&mut round);
        }
        fence(Ordering::Release);
        slot
    }

    /// Publishes ticket `t` in `slot` (after its data stores).
    #[inline]
    pub fn end_write(&self, slot: usize, t: u64) {
        self.seq[slot].store(committed_seq(t), Ordering::Release);
    }

    /// Counts `n` more committed tickets (call after their `end_write`).
    #[inline]
    pub fn add_committed(&self, n: u64) {
        self.committed.fetch_add(n, Ordering::AcqRel);
    }

    /// Starts a read of `slot`: `Some(seq)` if it holds a committed row.
    #[inline]
    pub fn read_begin(&self, slot: usize) -> Option<u64> {
        let s = self.seq[slot].load(Ordering::Acquire);
        if s == 0 || s & 1 == 1 {
            None
        } else {
            Some(s)
        }
    }

    /// Ends a read started with `read_begin` that returned `s`: true iff the copy is whole.
    #[inline]
    pub fn read_validate(&self, slot: usize, s: u64) -> bool {
        fence(Ordering::Acquire);
        self.seq[slot].load(Ordering::Relaxed) == s
    }

    /// Prefetches the cache line of a slot's sequence number.
    #[inline]
    pub fn prefetch_seq(&self, slot: usize) {
        prefetch_range(&self.seq[slot..slot + 1]);
    }

    /// The raw sequence number of a slot, relaxed (after an Acquire fence: batched validation).
    #[inline]
    pub fn seq_relaxed(&self, slot: usize) -> u64 {
        self.seq[slot].load(Ordering::Relaxed)
    }

    /// The raw sequence number of a slot (Acquire).
    #[inline]
    pub fn seq(&self, slot: usize) -> u64 {
        self.seq[slot].load(Ordering::Acquire)
    }

    /// The ticket a committed sequence number stands for.
    #[inline]
    pub fn ticket_of_seq(s: u64) -> u64 {
        debug_assert!(s >= 2 && s.is_multiple_of(2));
        s / 2 - 1
    }

    /// The ticket that slot `slot` holds once tickets `0..head` are all committed: the largest
    /// `t < head` with `t % cap == slot` (`slot < min(head, cap)`).
    #[inline]
    pub fn last_ticket_of_slot(&self, slot: usize, head: u64) -> u64 {
        head - 1 - ((head - 1 - slot as u64) % self.cap)
    }

    /// Restores a ring from saved state: every slot below `min(head, cap)` holds, committed, the
    /// last ticket of that slot before `head`. Only for a ring nobody else uses yet.
    pub(crate) fn restore(&self, head: u64) {
        let filled = head.min(self.cap) as usize;
        for slot in 0..filled {
            let t = self.last_ticket_of_slot(slot, head);
            self.seq[slot].store(committed_seq(t), Ordering::Release);
        }
        self.head.store(head, Ordering::Release);
        self.committed.store(head, Ordering::Release);
    }
}
