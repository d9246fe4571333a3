//! The spatial index over stored references: a uniform hash grid whose cell side is the
//! matching tolerance.
//!
//! Every norm used for matching (L1, L2, L∞) bounds each coordinate difference by the
//! distance, so all points within `tolerance` of a query lie in the `3^d` cells around the
//! query's cell; those candidates are then tested exactly. Insertion and removal are O(1)
//! (a hash look-up and a `swap_remove` in a small cell), which suits a ring buffer that
//! overwrites its oldest rows continuously: no rebuild, no rebalancing.

use crate::config::MAX_MATCH_DIM;
use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};

/// A small multiplicative hasher for cell coordinates (FxHash's mixing).
#[derive(Default, Clone, Copy)]
pub(crate) struct CellHasher(u64);

impl Hasher for CellHasher {
    #[inline]
    fn write(&mut self, bytes: &[u8]) {
        for chunk in bytes.chunks(8) {
            let mut b = [0u8; 8];
            b[..chunk.len()].copy_from_slice(chunk);
            self.write_u64(u64::from_le_bytes(b));
        }
    }
    #[inline]
    fn write_u64(&mut self, v: u64) {
        self.0 = (self.0.rotate_left(5) ^ v).wrapping_mul(0x51_7c_c1_b7_27_22_0a_95);
    }
    #[inline]
    fn write_i32(&mut self, v: i32) {
        self.write_u64(v as u32 as u64);
    }
    #[inline]
    fn finish(&self) -> u64 {
        self.0
    }
}

type Cell = [i32; MAX_MATCH_DIM];

/// A hash grid over `dim`-dimensional keys holding `u32` items.
#[derive(Debug, Clone)]
pub(crate) struct Grid {
    dim: usize,
    inv_cell: f64,
    cells: HashMap<Cell, Vec<u32>, BuildHasherDefault<CellHasher>>,
    len: usize,
}

impl Grid {
    /// A grid over keys of `dim <= MAX_MATCH_DIM` with cells of side `cell > 0`.
    pub fn new(dim: usize, cell: f64) -> Self {
        assert!((1..=MAX_MATCH_DIM).contains(&dim) && cell > 0.0);
        Self {
            dim,
            inv_cell: 1.0 / cell,
            cells: HashMap::default(),
            len: 0,
        }
    }

    #[inline]
    fn cell_of(&self, key: &[f64]) -> Cell {
        let mut c = [0i32; MAX_MATCH_DIM];
        for (ci, &k) in c.iter_mut().zip(&key[..self.dim]) {
            // Saturating and monotone: neighbours stay neighbours even when clamped.
            *ci = (k * self.inv_cell)
                .floor()
                .clamp(i32::MIN as f64 + 1.0, i32::MAX as f64 - 1.0) as i32;
        }
        c
    }

    /// Number of items.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Adds `item` at `key`.
    pub fn insert(&mut self, key: &[f64], item: u32) {
        let c = self.cell_of(key);
        self.cells.entry(c).or_default().push(item);
        self.len += 1;
    }

    /// Removes `item` stored at `key`; false if it was not there.
    pub fn remove(&mut self, key: &[f64], item: u32) -> bool {
        let c = self.cell_of(key);
        if let Some(v) = self.cells.get_mut(&c) {
            if let Some(i) = v.iter().position(|&x| x == item) {
                v.swap_remove(i);
                if v.is_empty() {
                    self.cells.remove(&c);
                }
                self.len -= 1;
                return true;
            }
        }
        false
    }

    /// Calls `f` for every item in the `3^dim` cells around `key`'s cell: a superset of the
    /// items within one cell side of `key` in any of the matching norms.
    pub fn for_each_near(&self, key: &[f64], mut f: impl FnMut(u32)) {
        let center = self.cell_of(key);
        let mut off = [-1i32; MAX_MATCH_DIM];
        loop {
            let mut c = center;
            for d in 0..self.dim {
                c[d] = center[d].saturating_add(off[d]);
            }
            if let Some(v) = self.cells.get(&c) {
                for &it in v {
                    f(it);
                }
            }
            // odometer over {-1, 0, 1}^dim
            let mut d = 0;
            loop {
                if d == self.dim {
                    return;
                }
                off[d] += 1;
                if off[d] <= 1 {
                    break;
                }
                off[d] = -1;
                d += 1;
            }
        }
    }

    /// Whether `item` is in the cell of `key`.
    pub fn contains(&self, key: &[f64], item: u32) -> bool {
        self.cells
            .get(&self.cell_of(key))
            .is_some_and(|v| v.contains(&item))
    }
}

#[cfg(all(test, not(loom)))]
mod tests {
    use super::*;

    #[test]
    fn near_finds_every_point_within_one_cell() {
        let mut g = Grid::new(2, 0.1);
        let pts: Vec<[f64; 2]> = (0..400)
            .map(|i| {
                [
                    ((i * 37) % 101) as f64 * 0.013 - 0.6,
                    ((i * 53) % 97) as f64 * 0.011 - 0.5,
                ]
            })
            .collect();
        for (i, p) in pts.iter().enumerate() {
            g.insert(p, i as u32);
        }
        let q = [0.05, -0.02];
        let mut near = vec![];
        g.for_each_near(&q, |i| near.push(i));
        for (i, p) in pts.iter().enumerate() {
            let linf = (p[0] - q[0]).abs().max((p[1] - q[1]).abs());
            if linf <= 0.1 {
                assert!(near.contains(&(i as u32)), "missed point {i}");
            }
        }
        assert!(g.remove(&pts[3], 3));
        assert!(!g.remove(&pts[3], 3));
        assert_eq!(g.len(), 399);
    }
}
