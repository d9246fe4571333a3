//! The rows a buffer holds: two slot rings (real rows, assembled rows) over one preallocated
//! [`Store`].
//!
//! The store is indexed by slot: slots `0..real_cap` belong to the real ring and slots
//! `real_cap..capacity` to the assembled ring (absent when assembly is disabled). Each ring
//! hands out its own tickets and overwrites its own oldest rows, so assembled rows never evict
//! real ones. Everything here is lock-free: a row is written under its slot's sequence number
//! ([`SlotRing::begin_write`] / [`SlotRing::end_write`]) and read whole or not at all
//! ([`SlotRing::read_begin`] / [`SlotRing::read_validate`]).
//!
//! This module knows nothing of the index, of assembly passes or of the threads that run
//! them: the assembly pass reads real rows and appends assembled rows through it, and the
//! buffer adds and samples rows through it (`tests/structure.rs` keeps it that way).

use crate::config::Dims;
use crate::ring::{committed_seq, SlotRing};
use crate::store::{Layout, Row, Store};
use crate::sync::spin;

/// The two rings and the store behind them.
pub(crate) struct Storage {
    /// Slots in total (real and assembled).
    pub capacity: usize,
    /// Slots of the real ring; the assembled ring has `capacity - real_cap`.
    pub real_cap: usize,
    /// The ring of real rows (store slots `0..real_cap`).
    pub real: SlotRing,
    /// The ring of assembled rows (store slots `real_cap..capacity`), `None` without assembly.
    pub asm: Option<SlotRing>,
    /// The rows' data.
    pub store: Store,
}

impl Storage {
    /// Empty storage of `capacity` slots of which `real_cap` hold real rows (arguments already
    /// validated by the buffer).
    pub fn new(d: Dims, capacity: usize, real_cap: usize, layout: Layout) -> Self {
        let asm_cap = capacity - real_cap;
        Self {
            capacity,
            real_cap,
            real: SlotRing::new(real_cap),
            asm: (asm_cap > 0).then(|| SlotRing::new(asm_cap)),
            store: Store::new(d, capacity, layout),
        }
    }

    /// The dimensions of a row.
    pub fn dims(&self) -> Dims {
        self.store.d
    }

    /// The ring of one region (`assembled` must only be true when that ring exists).
    pub fn ring(&self, assembled: bool) -> &SlotRing {
        if assembled {
            self.asm.as_ref().expect("assembled ring")
        } else {
            &self.real
        }
    }

    /// The store slot of slot `i` of a region.
    pub fn store_slot(&self, assembled: bool, i: usize) -> usize {
        if assembled {
            self.real_cap + i
        } else {
            i
        }
    }

    /// Rows of a region held now.
    pub fn len(&self, assembled: bool) -> usize {
        if assembled {
            self.asm.as_ref().map_or(0, |r| r.len())
        } else {
            self.real.len()
        }
    }

    /// Reads the real row of `slot` into `row` if the slot still holds, committed, the row of
    /// ticket `ticket`; false if it was overwritten (or is being written) meanwhile.
    pub fn read_real(&self, slot: usize, ticket: u64, row: &mut Row) -> bool {
        let s = self.real.seq(slot);
        if s != committed_seq(ticket) {
            return false;
        }
        self.store.read_row(slot, row);
        self.real.read_validate(slot, s)
    }

    /// Appends `rows` to the assembled ring as consecutive tickets (overwriting its oldest
    /// rows). Returns false, storing nothing, when there is no assembled ring.
    pub fn append_assembled(&self, rows: &[Row]) -> bool {
        let Some(asm) = self.asm.as_ref() else {
            return false;
        };
        let first = asm.claim(rows.len() as u64);
        for (t, row) in rows.iter().enumerate() {
            let tk = first + t as u64;
            let slot = asm.begin_write(tk);
            self.store.write_row(self.real_cap + slot, row);
            asm.end_write(slot, tk);
        }
        asm.add_committed(rows.len() as u64);
        true
    }

    /// Calls `f(ticket, row)` for every row of a region in slot order, each read whole (waiting
    /// for rows being written).
    pub fn for_each_row(&self, assembled: bool, row: &mut Row, mut f: impl FnMut(u64, &Row)) {
        if assembled && self.asm.is_none() {
            return;
        }
        let ring = self.ring(assembled);
        for i in 0..ring.filled_slots() {
            let mut round = 0;
            let t = loop {
                if let Some(s) = ring.read_begin(i) {
                    self.store.read_row(self.store_slot(assembled, i), row);
                    if ring.read_validate(i, s) {
                        break SlotRing::ticket_of_seq(s);
                    }
                }
                spin(&mut round);
            };
            f(t, row);
        }
    }
}
