//! `save` / `load`: a versioned binary file with a header, the rows, the episode state and a
//! checksummed footer, written atomically.
//!
//! Layout (all little-endian):
//!
//! ```text
//! payload:
//!   magic "MASACEAB" | version u32 (= 2) | storage layout u32 (0 columns, 1 rows)
//!   dims: num_agents, obs_dim, ref_dim, dyn_dim, act_dim, achieved_dim (u64 each)
//!   capacity, capacity_real, seed (u64)
//!   config: enabled u8, tolerance f64, norm u8, match_mode u8, matches_per_trajectory u64,
//!           max_segment_len u64 (u64::MAX = none), min_segment_len u64, max_assembled_share f64,
//!           batch_assembled_fraction f64 (NaN = none), reward kind u8, reward scale f64
//!   counters: sample_calls, rows_added (u64)
//!   assembly stats: passes, matches_found, segments_aborted, rows_assembled_total,
//!                   episodes_assembled (u64), seconds_total, last_pass_seconds (f64)
//!   2 rings (real, then assembled): head u64, rows u64, then `rows` records in slot order
//!   episodes: count u64, then (id u64, ended_at u64 (u64::MAX = none), assembled u8)
//! footer (24 bytes): payload length u64 | XXH64(payload, seed 0) u64 | "MEAB_END"
//! ```
//!
//! A row record is its fields in storage precision in the order of [`Row`] (`achieved` and
//! `next_achieved` with `num_agents * achieved_dim` values). Version 1 files (before
//! `achieved_dim` existed) are read too: they have no `achieved_dim` field, which is then
//! `ref_dim`, and are otherwise identical. `save` writes to
//! a temporary file in the same directory, syncs it, renames it over `path` and syncs the
//! directory, so a crash at any point leaves either the old file or the new one.

use crate::assemble::AsmStats;
use crate::buffer::{Buffer, Shared};
use crate::config::{Dims, EaConfig, MatchMode, Norm};
use crate::error::{BufferError, Result};
use crate::store::{Layout, Row};
use std::io::Write;
use std::path::Path;
use tracking_task::{RewardFn, RewardKind};

const MAGIC: &[u8; 8] = b"MASACEAB";
const END: &[u8; 8] = b"MEAB_END";
/// The current format version (2: `achieved_dim` in the header).
pub const FORMAT_VERSION: u32 = 2;
/// The oldest version `load` reads (1: no `achieved_dim`, which is `ref_dim`).
pub const OLDEST_FORMAT_VERSION: u32 = 1;
const FOOTER: usize = 24;

/// XXH64 (Yann Collet's xxHash, 64-bit), one shot.
pub fn xxh64(data: &[u8], seed: u64) -> u64 {
    const P1: u64 = 0x9E37_79B1_85EB_CA87;
    const P2: u64 = 0xC2B2_AE3D_27D4_EB4F;
    const P3: u64 = 0x1656_67B1_9E37_79F9;
    const P4: u64 = 0x85EB_CA77_C2B2_AE63;
    const P5: u64 = 0x27D4_EB2F_1656_67C5;
    #[inline]
    fn round(acc: u64, v: u64) -> u64 {
        acc.wrapping_add(v.wrapping_mul(P2))
            .rotate_left(31)
            .wrapping_mul(P1)
    }
    #[inline]
    fn merge(acc: u64, v: u64) -> u64 {
        (acc ^ round(0, v)).wrapping_mul(P1).wrapping_add(P4)
    }
    let rd64 = |b: &[u8]| u64::from_le_bytes(b[..8].try_into().unwrap());
    let rd32 = |b: &[u8]| u32::from_le_bytes(b[..4].try_into().unwrap()) as u64;
    let len = data.len();
    let mut p = data;
    let mut h = if len >= 32 {
        let mut v = [
            seed.wrapping_add(P1).wrapping_add(P2),
            seed.wrapping_add(P2),
            seed,
            seed.wrapping_sub(P1),
        ];
        while p.len() >= 32 {
            for (i, vi) in v.iter_mut().enumerate() {
                *vi = round(*vi, rd64(&p[i * 8..]));
            }
            p = &p[32..];
        }
        let mut h = v[0]
            .rotate_left(1)
            .wrapping_add(v[1].rotate_left(7))
            .wrapping_add(v[2].rotate_left(12))
            .wrapping_add(v[3].rotate_left(18));
        for vi in v {
            h = merge(h, vi);
        }
        h
    } else {
        seed.wrapping_add(P5)
    };
    h = h.wrapping_add(len as u64);
    while p.len() >= 8 {
        h ^= round(0, rd64(p));
        h = h.rotate_left(27).wrapping_mul(P1).wrapping_add(P4);
        p = &p[8..];
    }
    if p.len() >= 4 {
        h ^= rd32(p).wrapping_mul(P1);
        h = h.rotate_left(23).wrapping_mul(P2).wrapping_add(P3);
        p = &p[4..];
    }
    for &b in p {
        h ^= (b as u64).wrapping_mul(P5);
        h = h.rotate_left(11).wrapping_mul(P1);
    }
    h ^= h >> 33;
    h = h.wrapping_mul(P2);
    h ^= h >> 29;
    h = h.wrapping_mul(P3);
    h ^ (h >> 32)
}

struct W(Vec<u8>);
impl W {
    fn u8(&mut self, v: u8) {
        self.0.push(v);
    }
    fn u32(&mut self, v: u32) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn u64(&mut self, v: u64) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn f64(&mut self, v: f64) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn f32s(&mut self, v: &[f32]) {
        for x in v {
            self.0.extend_from_slice(&x.to_le_bytes());
        }
    }
    fn f64s(&mut self, v: &[f64]) {
        for x in v {
            self.0.extend_from_slice(&x.to_le_bytes());
        }
    }
    fn row(&mut self, r: &Row) {
        self.f32s(&r.obs);
        self.f64s(&r.achieved);
        self.f64s(&r.reference);
        self.f32s(&r.dyn_state);
        self.f32s(&r.action);
        self.f32s(&r.reward);
        self.f32s(&r.next_obs);
        self.f64s(&r.next_achieved);
        self.f64s(&r.next_reference);
        self.f32s(&r.next_dyn_state);
        self.u32(r.flags);
        self.u64(r.episode);
        self.u32(r.step);
        self.u64(r.ref_episode);
        self.u32(r.ref_step);
    }
}

struct Rd<'a> {
    b: &'a [u8],
    pos: usize,
    path: &'a str,
}
impl<'a> Rd<'a> {
    fn corrupt(&self, msg: impl Into<String>) -> BufferError {
        BufferError::Corrupt {
            path: self.path.to_string(),
            message: msg.into(),
        }
    }
    fn take(&mut self, n: usize) -> Result<&'a [u8]> {
        if self.b.len() - self.pos < n {
            return Err(self.corrupt("unexpected end of data (inconsistent header)"));
        }
        let s = &self.b[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }
    fn u8(&mut self) -> Result<u8> {
        Ok(self.take(1)?[0])
    }
    fn u32(&mut self) -> Result<u32> {
        Ok(u32::from_le_bytes(self.take(4)?.try_into().unwrap()))
    }
    fn u64(&mut self) -> Result<u64> {
        Ok(u64::from_le_bytes(self.take(8)?.try_into().unwrap()))
    }
    fn f64(&mut self) -> Result<f64> {
        Ok(f64::from_le_bytes(self.take(8)?.try_into().unwrap()))
    }
    fn usize(&mut self, what: &str, max: u64) -> Result<usize> {
        let v = self.u64()?;
        if v > max {
            return Err(self.corrupt(format!("{what} = {v} is out of range")));
        }
        Ok(v as usize)
    }
    fn f32s(&mut self, v: &mut [f32]) -> Result<()> {
        let b = self.take(4 * v.len())?;
        for (x, c) in v.iter_mut().zip(b.chunks_exact(4)) {
            *x = f32::from_le_bytes(c.try_into().unwrap());
        }
        Ok(())
    }
    fn f64s(&mut self, v: &mut [f64]) -> Result<()> {
        let b = self.take(8 * v.len())?;
        for (x, c) in v.iter_mut().zip(b.chunks_exact(8)) {
            *x = f64::from_le_bytes(c.try_into().unwrap());
        }
        Ok(())
    }
    fn row(&mut self, r: &mut Row) -> Result<()> {
        self.f32s(&mut r.obs)?;
        self.f64s(&mut r.achieved)?;
        self.f64s(&mut r.reference)?;
        self.f32s(&mut r.dyn_state)?;
        self.f32s(&mut r.action)?;
        self.f32s(&mut r.reward)?;
        self.f32s(&mut r.next_obs)?;
        self.f64s(&mut r.next_achieved)?;
        self.f64s(&mut r.next_reference)?;
        self.f32s(&mut r.next_dyn_state)?;
        r.flags = self.u32()?;
        r.episode = self.u64()?;
        r.step = self.u32()?;
        r.ref_episode = self.u64()?;
        r.ref_step = self.u32()?;
        Ok(())
    }
}

fn io_err(path: &Path, e: std::io::Error) -> BufferError {
    BufferError::Io {
        path: path.display().to_string(),
        message: e.to_string(),
    }
}

impl Buffer {
    /// Writes the buffer to `path` atomically (see the module docs). Pauses assembly (takes the
    /// index lock) for the duration; concurrent writers may go on, and the file then holds a
    /// consistent set of whole rows (rows overwritten while saving may be missing). For an exact
    /// round trip, save while no writer runs.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        let path = path.as_ref();
        let bytes = self.encode();
        let dir = path
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        let name = path
            .file_name()
            .ok_or_else(|| BufferError::Io {
                path: path.display().to_string(),
                message: "not a file path".into(),
            })?
            .to_string_lossy()
            .to_string();
        let tmp = dir.join(format!(
            ".{name}.tmp-{}-{}",
            std::process::id(),
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_nanos())
        ));
        let write = || -> std::io::Result<()> {
            let mut f = std::fs::File::create(&tmp)?;
            f.write_all(&bytes)?;
            f.sync_all()?;
            drop(f);
            std::fs::rename(&tmp, path)?;
            if let Ok(d) = std::fs::File::open(dir) {
                let _ = d.sync_all();
            }
            Ok(())
        };
        write().map_err(|e| {
            let _ = std::fs::remove_file(&tmp);
            io_err(path, e)
        })
    }

    /// The file contents `save` writes.
    pub fn encode(&self) -> Vec<u8> {
        let sh = self.shared();
        let st = &sh.storage;
        let mut ix = sh.lock_indexer();
        ix.catch_up(st);
        for (ep, at) in sh.take_ended() {
            ix.mark_ended(ep, at);
        }
        let d = st.dims();
        let cfg = sh.cfg;
        let mut w = W(Vec::with_capacity(
            256 + st.capacity * crate::store::Store::bytes_per_row(&d),
        ));
        w.0.extend_from_slice(MAGIC);
        w.u32(FORMAT_VERSION);
        w.u32(match self.layout() {
            Layout::Columns => 0,
            Layout::Rows => 1,
        });
        for v in [
            d.num_agents,
            d.obs_dim,
            d.ref_dim,
            d.dyn_dim,
            d.act_dim,
            d.achieved_dim,
            st.capacity,
            st.real_cap,
        ] {
            w.u64(v as u64);
        }
        w.u64(sh.seed);
        w.u8(cfg.enabled as u8);
        w.f64(cfg.tolerance);
        w.u8(match cfg.norm {
            Norm::L1 => 1,
            Norm::L2 => 2,
            Norm::Linf => 3,
        });
        w.u8(match cfg.match_mode {
            MatchMode::Joint => 0,
            MatchMode::PerAgent => 1,
        });
        w.u64(cfg.matches_per_trajectory as u64);
        w.u64(cfg.max_segment_len.map_or(u64::MAX, |m| m as u64));
        w.u64(cfg.min_segment_len as u64);
        w.f64(cfg.max_assembled_share);
        w.f64(cfg.batch_assembled_fraction.unwrap_or(f64::NAN));
        w.u8(match cfg.reward.kind {
            RewardKind::L1 => 1,
            RewardKind::L2 => 2,
        });
        w.f64(cfg.reward.scale);
        w.u64(sh.sample_calls.load(std::sync::atomic::Ordering::Relaxed));
        w.u64(sh.rows_added.load(std::sync::atomic::Ordering::Relaxed));
        let s = ix.stats();
        for v in [
            s.passes,
            s.matches_found,
            s.segments_aborted,
            s.rows_assembled_total,
            s.episodes_assembled,
        ] {
            w.u64(v);
        }
        w.f64(s.seconds_total);
        w.f64(s.last_pass_seconds);
        let mut row = Row::zeros(&d);
        for assembled in [false, true] {
            let ring_cap = if assembled {
                st.capacity - st.real_cap
            } else {
                st.real_cap
            };
            let mut part = W(Vec::new());
            let mut n = 0u64;
            let mut max_ticket = None::<u64>;
            st.for_each_row(assembled, &mut row, |t, r| {
                part.row(r);
                n += 1;
                max_ticket = Some(max_ticket.map_or(t, |m: u64| m.max(t)));
            });
            // Quiescent: the tickets are exactly those of `head`. Under concurrent writers a
            // partly filled ring is renumbered as its first lap (restore normalises tickets).
            let head = if (n as usize) < ring_cap {
                n
            } else {
                max_ticket.map_or(0, |m| m + 1)
            };
            w.u64(head);
            w.u64(n);
            w.0.extend_from_slice(&part.0);
        }
        let eps = ix.episode_states();
        w.u64(eps.len() as u64);
        for e in eps {
            w.u64(e.id);
            w.u64(e.ended_at.unwrap_or(u64::MAX));
            w.u8(e.assembled as u8);
        }
        drop(ix);
        let len = w.0.len() as u64;
        let h = xxh64(&w.0, 0);
        w.u64(len);
        w.u64(h);
        w.0.extend_from_slice(END);
        w.0
    }

    /// Reads a buffer saved by [`Buffer::save`]. A truncated, corrupted or foreign file is a
    /// [`BufferError::Corrupt`] error.
    pub fn load(path: impl AsRef<Path>) -> Result<Buffer> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|e| io_err(path, e))?;
        Self::decode(&bytes, &path.display().to_string())
    }

    /// Decodes file contents (`path` only names the source in errors).
    pub fn decode(b: &[u8], path: &str) -> Result<Buffer> {
        let corrupt = |m: String| BufferError::Corrupt {
            path: path.to_string(),
            message: m,
        };
        if b.len() < MAGIC.len() || &b[..8] != MAGIC {
            return Err(corrupt("not a masac replay-buffer file (bad magic)".into()));
        }
        if b.len() < 16 + FOOTER {
            return Err(corrupt(format!("truncated ({} bytes)", b.len())));
        }
        let version = u32::from_le_bytes(b[8..12].try_into().unwrap());
        if !(OLDEST_FORMAT_VERSION..=FORMAT_VERSION).contains(&version) {
            return Err(corrupt(format!(
                "format version {version} is not supported (this build reads versions {OLDEST_FORMAT_VERSION} to {FORMAT_VERSION})"
            )));
        }
        let foot = &b[b.len() - FOOTER..];
        if &foot[16..] != END {
            return Err(corrupt(format!(
                "truncated or corrupted: no end marker ({} bytes)",
                b.len()
            )));
        }
        let plen = u64::from_le_bytes(foot[..8].try_into().unwrap());
        if plen != (b.len() - FOOTER) as u64 {
            return Err(corrupt(format!(
                "truncated or corrupted: payload of {} bytes, header says {plen}",
                b.len() - FOOTER
            )));
        }
        let payload = &b[..b.len() - FOOTER];
        let want = u64::from_le_bytes(foot[8..16].try_into().unwrap());
        let got = xxh64(payload, 0);
        if want != got {
            return Err(corrupt(format!("checksum mismatch (stored {want:016x}, computed {got:016x}): the file is corrupted")));
        }
        let layout = match u32::from_le_bytes(b[12..16].try_into().unwrap()) {
            0 => Layout::Columns,
            1 => Layout::Rows,
            x => return Err(corrupt(format!("unknown storage layout code {x}"))),
        };
        let mut r = Rd {
            b: payload,
            pos: 16,
            path,
        };
        let big = 1u64 << 32;
        let num_agents = r.usize("num_agents", big)?;
        let obs_dim = r.usize("obs_dim", big)?;
        let ref_dim = r.usize("ref_dim", big)?;
        let dyn_dim = r.usize("dyn_dim", big)?;
        let act_dim = r.usize("act_dim", big)?;
        let achieved_dim = if version >= 2 {
            r.usize("achieved_dim", big)?
        } else {
            ref_dim
        };
        let d = Dims {
            num_agents,
            obs_dim,
            ref_dim,
            achieved_dim,
            dyn_dim,
            act_dim,
        };
        let capacity = r.usize("capacity", big)?;
        let real_cap = r.usize("capacity_real", big)?;
        let seed = r.u64()?;
        let enabled = r.u8()? != 0;
        let tolerance = r.f64()?;
        let norm = match r.u8()? {
            1 => Norm::L1,
            2 => Norm::L2,
            3 => Norm::Linf,
            x => return Err(r.corrupt(format!("unknown norm code {x}"))),
        };
        let match_mode = match r.u8()? {
            0 => MatchMode::Joint,
            1 => MatchMode::PerAgent,
            x => return Err(r.corrupt(format!("unknown match mode code {x}"))),
        };
        let k = r.u64()? as usize;
        let max_seg = r.u64()?;
        let min_seg = r.u64()? as usize;
        let share = r.f64()?;
        let frac = r.f64()?;
        let kind = match r.u8()? {
            1 => RewardKind::L1,
            2 => RewardKind::L2,
            x => return Err(r.corrupt(format!("unknown reward kind code {x}"))),
        };
        let scale = r.f64()?;
        let cfg = EaConfig {
            enabled,
            tolerance,
            norm,
            match_mode,
            matches_per_trajectory: k,
            max_segment_len: (max_seg != u64::MAX).then_some(max_seg as usize),
            min_segment_len: min_seg,
            max_assembled_share: share,
            batch_assembled_fraction: (!frac.is_nan()).then_some(frac),
            reward: RewardFn { kind, scale },
        };
        let check = Buffer::with_layout(capacity, d, cfg, seed, layout)
            .map_err(|e| r.corrupt(format!("invalid header: {e}")))?;
        if check.capacity_real() != real_cap {
            return Err(r.corrupt("capacity split does not match the configuration"));
        }
        let sh = check.shared();
        let st = &sh.storage;
        sh.sample_calls
            .store(r.u64()?, std::sync::atomic::Ordering::Relaxed);
        sh.rows_added
            .store(r.u64()?, std::sync::atomic::Ordering::Relaxed);
        let stats = AsmStats {
            passes: r.u64()?,
            matches_found: r.u64()?,
            segments_aborted: r.u64()?,
            rows_assembled_total: r.u64()?,
            episodes_assembled: r.u64()?,
            seconds_total: r.f64()?,
            last_pass_seconds: r.f64()?,
        };
        let mut row = Row::zeros(&d);
        for assembled in [false, true] {
            let head = r.u64()?;
            let n = r.usize("rows", capacity as u64)?;
            let ring = if assembled {
                st.asm.as_ref()
            } else {
                Some(&st.real)
            };
            let ring_cap = ring.map_or(0, |x| x.capacity());
            if n != (head.min(ring_cap as u64)) as usize {
                return Err(r.corrupt(format!("ring holds {n} rows but its head is {head}")));
            }
            let Some(ring) = ring else { continue };
            for slot in 0..n {
                r.row(&mut row)?;
                st.store.write_row(st.store_slot(assembled, slot), &row);
            }
            ring.restore(head);
        }
        let ne = r.usize("episodes", 1 << 40)?;
        let mut eps = Vec::with_capacity(ne.min(1 << 20));
        for _ in 0..ne {
            let id = r.u64()?;
            let ended = r.u64()?;
            let asm = r.u8()? != 0;
            eps.push((id, ended, asm));
        }
        if r.pos != payload.len() {
            return Err(r.corrupt(format!("{} trailing bytes", payload.len() - r.pos)));
        }
        sh.lock_indexer().restore(
            st,
            stats,
            eps.into_iter()
                .map(|(id, ended, asm)| (id, (ended != u64::MAX).then_some(ended), asm)),
        );
        Ok(check)
    }
}

#[allow(dead_code)]
fn _assert_send_sync() {
    fn f<T: Send + Sync>() {}
    f::<Buffer>();
    f::<Shared>();
}

#[cfg(all(test, not(loom)))]
mod tests {
    use super::xxh64;

    #[test]
    fn xxh64_known_vectors() {
        assert_eq!(xxh64(b"", 0), 0xEF46_DB37_51D8_E999);
        assert_eq!(xxh64(b"a", 0), 0xD24E_C4F1_A98C_6E5B);
        assert_eq!(xxh64(b"abc", 0), 0x44BC_2CF5_AD77_0999);
    }
}
