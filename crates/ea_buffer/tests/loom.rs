//! Model checks of the slot protocol (`ea_buffer::ring`) with loom: every interleaving (up to
//! a preemption bound) of writers and readers on a tiny ring. Each row is two data words
//! `(x, 2x)`; a reader that validates a copy must hold a whole row written by one writer.
//!
//! Run: `RUSTFLAGS="--cfg loom" cargo test --release -p ea_buffer --test loom`
#![cfg(loom)]

use ea_buffer::ring::SlotRing;
use loom::sync::atomic::{AtomicU64, Ordering};
use loom::sync::Arc;
use loom::thread;

struct Ring {
    ring: SlotRing,
    data: Vec<[AtomicU64; 2]>,
}

impl Ring {
    fn new(cap: usize) -> Self {
        Self {
            ring: SlotRing::new(cap),
            data: (0..cap)
                .map(|_| [AtomicU64::new(0), AtomicU64::new(0)])
                .collect(),
        }
    }
    /// Writes `n` rows; row of ticket t holds (t + 1, 2 (t + 1)).
    fn write(&self, n: u64) {
        let first = self.ring.claim(n);
        for t in first..first + n {
            let slot = self.ring.begin_write(t);
            self.data[slot][0].store(t + 1, Ordering::Relaxed);
            self.data[slot][1].store(2 * (t + 1), Ordering::Relaxed);
            self.ring.end_write(slot, t);
        }
        self.ring.add_committed(n);
    }
    /// One read attempt of `slot`: Some(ticket) if the copy validated (and then checks it).
    fn read(&self, slot: usize) -> Option<u64> {
        let s = self.ring.read_begin(slot)?;
        let a = self.data[slot][0].load(Ordering::Relaxed);
        let b = self.data[slot][1].load(Ordering::Relaxed);
        if !self.ring.read_validate(slot, s) {
            return None;
        }
        let t = SlotRing::ticket_of_seq(s);
        assert_eq!(
            (a, b),
            (t + 1, 2 * (t + 1)),
            "torn or stale row accepted for ticket {t}"
        );
        assert_eq!(self.ring.slot_of(t), slot);
        Some(t)
    }
}

fn model(f: impl Fn() + Sync + Send + 'static) {
    let mut b = loom::model::Builder::new();
    b.preemption_bound = Some(3);
    b.check(f);
}

#[test]
fn reader_never_accepts_a_torn_row_while_one_writer_laps() {
    model(|| {
        let r = Arc::new(Ring::new(1));
        let w = {
            let r = r.clone();
            thread::spawn(move || r.write(2))
        };
        let got = r.read(0);
        assert!(got.is_none_or(|t| t <= 1));
        w.join().unwrap();
        assert_eq!(r.read(0), Some(1));
        assert_eq!(r.ring.committed(), 2);
    });
}

#[test]
fn two_writers_lapping_one_slot_are_serialised() {
    model(|| {
        let r = Arc::new(Ring::new(1));
        let ws: Vec<_> = (0..2)
            .map(|_| {
                let r = r.clone();
                thread::spawn(move || r.write(1))
            })
            .collect();
        let got = r.read(0);
        assert!(got.is_none_or(|t| t <= 1));
        for w in ws {
            w.join().unwrap();
        }
        // the later ticket wins the slot, whole
        assert_eq!(r.read(0), Some(1));
        assert_eq!(r.ring.head(), 2);
    });
}

#[test]
fn batch_writers_and_a_reader_on_two_slots() {
    model(|| {
        let r = Arc::new(Ring::new(2));
        let w1 = {
            let r = r.clone();
            thread::spawn(move || r.write(2))
        };
        let w2 = {
            let r = r.clone();
            thread::spawn(move || r.write(1))
        };
        for slot in 0..2 {
            if let Some(t) = r.read(slot) {
                assert!(t <= 2);
            }
        }
        w1.join().unwrap();
        w2.join().unwrap();
        // tickets 0..3 over 2 slots: slot 0 holds ticket 2, slot 1 ticket 1
        assert_eq!(r.read(0), Some(2));
        assert_eq!(r.read(1), Some(1));
        assert_eq!(r.ring.len(), 2);
    });
}
