//! The index of stored real rows and the Experience-Assembling pass.
//!
//! The `Indexer` reads the buffer's rows through `Storage` and nothing else: it does not
//! know the buffer, its threads or its locks. Whoever runs a pass (the background assembler
//! thread or an explicit `assemble()` call) holds the indexer behind a mutex that writers and
//! samplers never touch, and hands it the episodes ended since the last pass.
//!
//! The indexer follows the real ring's tickets in order: each newly committed row is read once
//! (seqlock-checked) and inserted into the grid(s) and into its episode's step table; the entry
//! of the row it overwrote is removed first. So the index always describes exactly the rows up
//! to `next_ticket` (property-tested against a brute-force model), without any quadratic scan.
//! A pass then assembles every ended episode not yet used as a source and appends the segments
//! to the assembled ring.

use crate::config::{Dims, EaConfig, MatchMode};
use crate::index::Grid;
use crate::ring::committed_seq;
use crate::storage::Storage;
use crate::store::{Row, FLAG_ASSEMBLED, FLAG_TERMINATED, FLAG_TRUNCATED, RELABEL_SHIFT};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::collections::{HashMap, VecDeque};
use std::time::Instant;

const NONE: u64 = u64::MAX;

/// What the index knows of one episode.
#[derive(Debug, Clone, Default)]
struct Episode {
    /// `(step, slot)` of its indexed rows, sorted by step.
    rows: VecDeque<(u32, u32)>,
    /// The real-ring ticket from which on the episode counts as ended (`end_episode` records the
    /// head at the call; a terminated/truncated row its own ticket + 1).
    ended_at: Option<u64>,
    /// Whether it has been used as a source trajectory already.
    assembled: bool,
}

/// One episode as the index knows it (for statistics and saved files).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub(crate) struct EpisodeState {
    pub id: u64,
    /// Its indexed rows.
    pub rows: usize,
    /// The real-ring ticket from which on it counts as ended, if it has ended.
    pub ended_at: Option<u64>,
    /// Whether it has been used as a source already.
    pub assembled: bool,
}

impl Episode {
    fn position(&self, step: u32) -> Result<usize, usize> {
        // rows almost always arrive in step order: check the back first
        match self.rows.back() {
            Some(&(s, _)) if s < step => Err(self.rows.len()),
            _ => self.rows.binary_search_by_key(&step, |&(s, _)| s),
        }
    }
}

/// Cumulative assembly statistics.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct AsmStats {
    pub passes: u64,
    pub matches_found: u64,
    pub segments_aborted: u64,
    pub rows_assembled_total: u64,
    pub episodes_assembled: u64,
    pub seconds_total: f64,
    pub last_pass_seconds: f64,
}

/// What one pass did.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PassReport {
    /// Real rows newly indexed.
    pub rows_indexed: u64,
    /// Episodes used as sources in this pass.
    pub episodes: u64,
    /// Matches (segments) assembled.
    pub matches: u64,
    /// Rows written to the assembled region.
    pub rows_assembled: u64,
    /// Segments abandoned because a row they needed was overwritten meanwhile.
    pub segments_aborted: u64,
    /// Wall time of the pass.
    pub seconds: f64,
}

/// A match: the source row `a` (of the episode being assembled), the reference row `b`, the
/// segment length and which agents it relabels.
#[derive(Debug, Clone, Copy)]
struct Match {
    b: u32,
    m: usize,
    agent: Option<usize>,
}

pub(crate) struct Indexer {
    cfg: EaConfig,
    /// `num_agents * achieved_dim`: the width of the key tables (a slot's joint key).
    ja: usize,
    /// `achieved_dim`: one agent's key.
    ad: usize,
    /// `ref_dim`: one agent's reference (the key is its first `ad` components).
    rd: usize,
    n_agents: usize,
    seed: u64,
    /// Next real-ring ticket to index.
    next_ticket: u64,
    slot_ticket: Vec<u64>,
    slot_episode: Vec<u64>,
    slot_step: Vec<u32>,
    /// `next_achieved` of each indexed slot (the query keys), `ja` values a slot.
    keys_ach: Vec<f64>,
    /// The first `achieved_dim` components of each agent's `next_reference` of each indexed
    /// slot (the indexed keys), `ja` values a slot.
    keys_ref: Vec<f64>,
    grids: Vec<Grid>,
    episodes: HashMap<u64, Episode>,
    run_len: Vec<u32>,
    stats: AsmStats,
    scratch_ach: Vec<f64>,
    /// A whole `next_reference` (`num_agents * ref_dim`).
    scratch_ref: Vec<f64>,
    seg_src: Vec<Row>,
    seg_ref: Row,
}

impl Indexer {
    /// An empty index for a real ring of `real_cap` slots.
    pub fn new(cfg: EaConfig, d: &Dims, real_cap: usize, seed: u64) -> Self {
        let ja = d.joint_achieved();
        let grids = if cfg.enabled {
            match cfg.match_mode {
                MatchMode::Joint => vec![Grid::new(ja, cfg.tolerance)],
                MatchMode::PerAgent => (0..d.num_agents)
                    .map(|_| Grid::new(d.achieved_dim, cfg.tolerance))
                    .collect(),
            }
        } else {
            vec![]
        };
        // Without EA the index keeps episode tables only: no key tables.
        let key_slots = if cfg.enabled { real_cap } else { 0 };
        Self {
            cfg,
            ja,
            ad: d.achieved_dim,
            rd: d.ref_dim,
            n_agents: d.num_agents,
            seed,
            next_ticket: 0,
            slot_ticket: vec![NONE; real_cap],
            slot_episode: vec![0; real_cap],
            slot_step: vec![0; real_cap],
            keys_ach: vec![0.0; key_slots * ja],
            keys_ref: vec![0.0; key_slots * ja],
            grids,
            episodes: HashMap::new(),
            run_len: vec![0; real_cap],
            stats: AsmStats::default(),
            scratch_ach: vec![0.0; ja],
            scratch_ref: vec![0.0; d.joint_ref()],
            seg_src: Vec::new(),
            seg_ref: Row::zeros(d),
        }
    }

    /// Indexes every newly committed real row, in ticket order, up to the first one still being
    /// written. Returns the number of rows indexed.
    pub fn catch_up(&mut self, storage: &Storage) -> u64 {
        let ring = &storage.real;
        let head = ring.head();
        let mut indexed = 0;
        while self.next_ticket < head {
            let t = self.next_ticket;
            let slot = ring.slot_of(t);
            let s = ring.seq(slot);
            if s < committed_seq(t) {
                break; // still being written (or not begun): index it next time
            }
            self.evict(slot);
            if s == committed_seq(t) {
                let (ep, step, flags) =
                    storage
                        .store
                        .read_key(slot, &mut self.scratch_ach, &mut self.scratch_ref);
                if ring.read_validate(slot, s) {
                    self.insert(slot, t, ep, step, flags);
                    indexed += 1;
                }
            }
            // s > committed_seq(t): overwritten before we saw it; the newer ticket comes later.
            self.next_ticket += 1;
        }
        indexed
    }

    fn grid_keys(&self, slot: usize) -> impl Iterator<Item = (usize, std::ops::Range<usize>)> + '_ {
        let (ja, ad) = (self.ja, self.ad);
        let per_agent = self.cfg.match_mode == MatchMode::PerAgent;
        (0..self.grids.len()).map(move |g| {
            if per_agent {
                (g, slot * ja + g * ad..slot * ja + (g + 1) * ad)
            } else {
                (g, slot * ja..(slot + 1) * ja)
            }
        })
    }

    fn insert(&mut self, slot: usize, t: u64, ep: u64, step: u32, flags: u32) {
        self.slot_ticket[slot] = t;
        self.slot_episode[slot] = ep;
        self.slot_step[slot] = step;
        if self.cfg.enabled {
            let (ja, ad, rd) = (self.ja, self.ad, self.rd);
            self.keys_ach[slot * ja..(slot + 1) * ja].copy_from_slice(&self.scratch_ach);
            let keys = &mut self.keys_ref[slot * ja..(slot + 1) * ja];
            for (k, key) in keys.chunks_exact_mut(ad).enumerate() {
                key.copy_from_slice(&self.scratch_ref[k * rd..k * rd + ad]);
            }
        }
        let keys: Vec<_> = self.grid_keys(slot).collect();
        for (g, r) in keys {
            let key = &self.keys_ref[r];
            self.grids[g].insert(key, slot as u32);
        }
        let e = self.episodes.entry(ep).or_default();
        let dup = match e.position(step) {
            Ok(i) => {
                let old = e.rows[i].1;
                e.rows[i].1 = slot as u32;
                Some(old as usize)
            }
            Err(i) => {
                e.rows.insert(i, (step, slot as u32));
                None
            }
        };
        if flags & (FLAG_TERMINATED | FLAG_TRUNCATED) != 0 {
            e.ended_at = Some(e.ended_at.map_or(t + 1, |x| x.min(t + 1)));
        }
        if let Some(old) = dup {
            // A repeated (episode, step): the newer row wins the episode's table; the older
            // row stays stored (and sampleable) but is no longer a candidate for assembly.
            self.unindex_keys(old);
            self.slot_ticket[old] = NONE;
        }
    }

    fn unindex_keys(&mut self, slot: usize) {
        let keys: Vec<_> = self.grid_keys(slot).collect();
        for (g, r) in keys {
            let removed = self.grids[g].remove(&self.keys_ref[r], slot as u32);
            debug_assert!(removed, "index lost slot {slot}");
        }
    }

    /// Removes whatever the index holds for `slot` (its row is being overwritten).
    fn evict(&mut self, slot: usize) {
        if self.slot_ticket[slot] == NONE {
            return;
        }
        self.unindex_keys(slot);
        self.slot_ticket[slot] = NONE;
        let ep = self.slot_episode[slot];
        let step = self.slot_step[slot];
        if let Some(e) = self.episodes.get_mut(&ep) {
            if let Ok(i) = e.position(step) {
                if e.rows[i].1 as usize == slot {
                    e.rows.remove(i);
                }
            }
            if e.rows.is_empty() {
                self.episodes.remove(&ep);
            }
        }
    }

    /// Marks episodes as ended (from `end_episode`), as of ticket `at`.
    pub fn mark_ended(&mut self, ep: u64, at: u64) {
        let e = self.episodes.entry(ep).or_default();
        e.ended_at = Some(e.ended_at.map_or(at, |x| x.min(at)));
    }

    /// The cumulative statistics of the passes.
    pub fn stats(&self) -> AsmStats {
        self.stats
    }

    /// The real-ring tickets indexed so far (the next ticket to index).
    pub fn rows_indexed(&self) -> u64 {
        self.next_ticket
    }

    /// How many episodes the index knows.
    pub fn episode_count(&self) -> usize {
        self.episodes.len()
    }

    /// Every episode the index knows, sorted by id.
    pub fn episode_states(&self) -> Vec<EpisodeState> {
        let mut v: Vec<EpisodeState> = self
            .episodes
            .iter()
            .map(|(&id, e)| EpisodeState {
                id,
                rows: e.rows.len(),
                ended_at: e.ended_at,
                assembled: e.assembled,
            })
            .collect();
        v.sort_unstable();
        v
    }

    /// Rebuilds the index of freshly restored storage (a loaded file): indexes the stored real
    /// rows from the oldest ticket still held, then restores the statistics and each episode's
    /// `ended_at` and `assembled` (`ended_at = None`: not ended; an episode without stored rows
    /// is kept with its state).
    pub fn restore(
        &mut self,
        storage: &Storage,
        stats: AsmStats,
        episodes: impl IntoIterator<Item = (u64, Option<u64>, bool)>,
    ) {
        self.next_ticket = storage.real.head().saturating_sub(storage.real_cap as u64);
        self.catch_up(storage);
        self.stats = stats;
        for (id, ended_at, assembled) in episodes {
            let e = self.episodes.entry(id).or_default();
            e.ended_at = ended_at;
            e.assembled = assembled;
        }
    }

    /// Indexes new rows, then marks the episodes that `ended()` returns (`(episode, ticket)`
    /// pairs, as [`Indexer::mark_ended`] takes them; called once, after indexing) as ended, and
    /// assembles every ended episode not yet used as a source.
    pub fn pass(
        &mut self,
        storage: &Storage,
        ended: impl FnOnce() -> Vec<(u64, u64)>,
    ) -> PassReport {
        let t0 = Instant::now();
        let mut rep = PassReport {
            rows_indexed: self.catch_up(storage),
            ..Default::default()
        };
        for (ep, at) in ended() {
            self.mark_ended(ep, at);
        }
        let ready: Vec<u64> = {
            let mut v: Vec<u64> = self
                .episodes
                .iter()
                .filter(|(_, e)| !e.assembled && e.ended_at.is_some_and(|a| a <= self.next_ticket))
                .map(|(&id, _)| id)
                .collect();
            v.sort_unstable();
            v
        };
        if !ready.is_empty() {
            if self.cfg.enabled && storage.asm.is_some() {
                self.compute_run_lengths();
                for &ep in &ready {
                    self.assemble_episode(storage, ep, &mut rep);
                }
            }
            for ep in &ready {
                if let Some(e) = self.episodes.get_mut(ep) {
                    e.assembled = true;
                    if e.rows.is_empty() {
                        self.episodes.remove(ep);
                    }
                }
            }
            rep.episodes = ready.len() as u64;
        }
        rep.seconds = t0.elapsed().as_secs_f64();
        let s = &mut self.stats;
        s.passes += 1;
        s.matches_found += rep.matches;
        s.segments_aborted += rep.segments_aborted;
        s.rows_assembled_total += rep.rows_assembled;
        s.episodes_assembled += rep.episodes;
        s.seconds_total += rep.seconds;
        s.last_pass_seconds = rep.seconds;
        rep
    }

    /// `run_len[slot]`: how many consecutive steps of its episode end at this row.
    fn compute_run_lengths(&mut self) {
        for e in self.episodes.values() {
            let mut prev: Option<(u32, u32)> = None;
            for &(step, slot) in &e.rows {
                let run = match prev {
                    Some((ps, pr)) if ps.checked_add(1) == Some(step) => pr + 1,
                    _ => 1,
                };
                self.run_len[slot as usize] = run;
                prev = Some((step, run));
            }
        }
    }

    /// Calls `f(slot, distance)` for every indexed reference of grid `g` within tolerance of
    /// `key` (the one place the grid is searched and distances are taken).
    fn for_each_within(&self, g: usize, key: &[f64], mut f: impl FnMut(usize, f64)) {
        let cfg = &self.cfg;
        let off = if cfg.match_mode == MatchMode::PerAgent {
            g * self.ad
        } else {
            0
        };
        let (ja, kd) = (self.ja, key.len());
        let Some(grid) = self.grids.get(g) else {
            return;
        };
        grid.for_each_near(key, |b| {
            let bs = b as usize;
            let dist = cfg
                .norm
                .dist(key, &self.keys_ref[bs * ja + off..bs * ja + off + kd]);
            if dist <= cfg.tolerance {
                f(bs, dist);
            }
        });
    }

    /// The best reference row for query `key` in grid `g`: within tolerance, of another
    /// episode, giving a segment of at least `min_segment_len`; smallest `(distance, episode,
    /// step)` first.
    fn best_match(
        &self,
        g: usize,
        key: &[f64],
        exclude: u64,
        p_avail: usize,
    ) -> Option<(u32, usize)> {
        let cap = self.cfg.max_segment_len.unwrap_or(usize::MAX);
        let mut best: Option<(f64, u64, u32, u32, usize)> = None;
        self.for_each_within(g, key, |bs, dist| {
            let ep = self.slot_episode[bs];
            if ep == exclude {
                return;
            }
            let m = p_avail.min(self.run_len[bs] as usize).min(cap);
            if m < self.cfg.min_segment_len {
                return;
            }
            let cand = (dist, ep, self.slot_step[bs], bs as u32, m);
            if best.is_none_or(|x| (cand.0, cand.1, cand.2) < (x.0, x.1, x.2)) {
                best = Some(cand);
            }
        });
        best.map(|(_, _, _, b, m)| (b, m))
    }

    /// The nearest indexed reference within tolerance of `key` in grid `g` (ties: smallest
    /// episode, then step), as `(slot, distance)`.
    pub fn nearest(&self, g: usize, key: &[f64]) -> Option<(u32, f64)> {
        let mut best: Option<(f64, u64, u32, u32)> = None;
        self.for_each_within(g, key, |bs, dist| {
            let c = (dist, self.slot_episode[bs], self.slot_step[bs], bs as u32);
            if best.is_none_or(|x| (c.0, c.1, c.2) < (x.0, x.1, x.2)) {
                best = Some(c);
            }
        });
        best.map(|(d, _, _, b)| (b, d))
    }

    /// Episode and step of an indexed slot.
    pub fn slot_info(&self, slot: u32) -> (u64, u32) {
        (
            self.slot_episode[slot as usize],
            self.slot_step[slot as usize],
        )
    }

    fn assemble_episode(&mut self, storage: &Storage, ep: u64, rep: &mut PassReport) {
        let rows: Vec<(u32, u32)> = match self.episodes.get(&ep) {
            Some(e) if !e.rows.is_empty() => e.rows.iter().copied().collect(),
            _ => return,
        };
        let k_max = self.cfg.matches_per_trajectory;
        if k_max == 0 {
            return;
        }
        let mut order: Vec<usize> = (0..rows.len()).collect();
        order.shuffle(&mut episode_rng(self.seed, ep));
        let (ja, ad) = (self.ja, self.ad);
        let mut found = 0usize;
        'outer: for pos in order {
            let a = rows[pos].1 as usize;
            let p_avail = self.run_len[a] as usize;
            let agents: Vec<Option<usize>> = match self.cfg.match_mode {
                MatchMode::Joint => vec![None],
                MatchMode::PerAgent => (0..self.n_agents).map(Some).collect(),
            };
            for agent in agents {
                if found >= k_max {
                    break 'outer;
                }
                let (g, range) = match agent {
                    None => (0, a * ja..(a + 1) * ja),
                    Some(k) => (k, a * ja + k * ad..a * ja + (k + 1) * ad),
                };
                let key: Vec<f64> = self.keys_ach[range].to_vec();
                if let Some((b, m)) = self.best_match(g, &key, ep, p_avail) {
                    let mt = Match { b, m, agent };
                    match self.emit(storage, &rows, pos, mt) {
                        Some(n) => {
                            found += 1;
                            rep.matches += 1;
                            rep.rows_assembled += n as u64;
                        }
                        None => rep.segments_aborted += 1,
                    }
                }
            }
        }
    }

    /// Reads real `slot` into `row` if it still holds the indexed ticket.
    fn read_checked(&self, storage: &Storage, slot: usize, row: &mut Row) -> bool {
        let t = self.slot_ticket[slot];
        t != NONE && storage.read_real(slot, t, row)
    }

    /// Builds and stores the segment of a match; `None` if a row it needs was overwritten.
    fn emit(
        &mut self,
        storage: &Storage,
        rows_i: &[(u32, u32)],
        pos_a: usize,
        mt: Match,
    ) -> Option<usize> {
        storage.asm.as_ref()?;
        let b = mt.b as usize;
        let ep_j = self.slot_episode[b];
        let rows_j: Vec<(u32, u32)> = {
            let e = self.episodes.get(&ep_j)?;
            let pos_b = e.position(self.slot_step[b]).ok()?;
            e.rows.range(pos_b + 1 - mt.m..=pos_b).copied().collect()
        };
        let m = mt.m;
        let src_slots: Vec<u32> = rows_i[pos_a + 1 - m..=pos_a].iter().map(|r| r.1).collect();
        let d = storage.dims();
        while self.seg_src.len() < m {
            self.seg_src.push(Row::zeros(&d));
        }
        let mut seg_src = std::mem::take(&mut self.seg_src);
        let mut seg_ref = std::mem::replace(&mut self.seg_ref, Row::zeros(&d));
        let reward = self.cfg.reward;
        let (rd, ad) = (self.rd, self.ad);
        let all_mask: u32 = ((1u64 << self.n_agents) - 1) as u32;
        let mut ok = true;
        for t in 0..m {
            let (src, rf) = (src_slots[t] as usize, rows_j[t].1 as usize);
            if !self.read_checked(storage, src, &mut seg_src[t])
                || !self.read_checked(storage, rf, &mut seg_ref)
            {
                ok = false;
                break;
            }
            let row = &mut seg_src[t];
            let agents = match mt.agent {
                None => 0..self.n_agents,
                Some(k) => k..k + 1,
            };
            let mut mask = 0u32;
            for k in agents {
                // the whole reference is relabelled; the reward compares the achieved vector
                // with its first `achieved_dim` components
                let r = k * rd..(k + 1) * rd;
                row.reference[r.clone()].copy_from_slice(&seg_ref.reference[r.clone()]);
                row.next_reference[r.clone()].copy_from_slice(&seg_ref.next_reference[r]);
                row.reward[k] = reward.reward(
                    &row.next_achieved[k * ad..(k + 1) * ad],
                    &row.next_reference[k * rd..k * rd + ad],
                ) as f32;
                mask |= 1 << k;
            }
            if mt.agent.is_none() {
                debug_assert_eq!(mask, all_mask);
            }
            row.flags = (row.flags & (FLAG_TERMINATED | FLAG_TRUNCATED))
                | FLAG_ASSEMBLED
                | (mask << RELABEL_SHIFT);
            row.ref_episode = ep_j;
            row.ref_step = seg_ref.step;
        }
        if ok {
            storage.append_assembled(&seg_src[..m]);
        }
        self.seg_src = seg_src;
        self.seg_ref = seg_ref;
        ok.then_some(m)
    }

    /// Checks that the index describes exactly the rows of tickets
    /// `[next_ticket - real_cap, next_ticket)` that are still stored (single-threaded use).
    pub fn check_consistency(&self, storage: &Storage) -> Result<(), String> {
        let ring = &storage.real;
        let cap = ring.capacity() as u64;
        let lo = self.next_ticket.saturating_sub(cap);
        let mut expected = 0usize;
        let (ja, ad, rd) = (self.ja, self.ad, self.rd);
        let mut ach = vec![0.0; ja];
        let mut rf = vec![0.0; rd * (ja / ad)];
        let mut rf_key = vec![0.0; ja];
        for slot in 0..ring.capacity() {
            let t = self.slot_ticket[slot];
            let s = ring.seq(slot);
            if t == NONE {
                continue;
            }
            if t < lo || t >= self.next_ticket {
                return Err(format!(
                    "slot {slot} indexed with ticket {t} outside [{lo}, {})",
                    self.next_ticket
                ));
            }
            if s != committed_seq(t) {
                return Err(format!(
                    "slot {slot} indexed with ticket {t} but holds seq {s}"
                ));
            }
            let (ep, step, _) = storage.store.read_key(slot, &mut ach, &mut rf);
            if ep != self.slot_episode[slot] || step != self.slot_step[slot] {
                return Err(format!("slot {slot}: episode/step mismatch"));
            }
            for (k, key) in rf_key.chunks_exact_mut(ad).enumerate() {
                key.copy_from_slice(&rf[k * rd..k * rd + ad]);
            }
            if self.cfg.enabled
                && (rf_key != self.keys_ref[slot * ja..(slot + 1) * ja]
                    || ach != self.keys_ach[slot * ja..(slot + 1) * ja])
            {
                return Err(format!("slot {slot}: keys differ from the stored row"));
            }
            for (g, r) in self.grid_keys(slot) {
                if !self.grids[g].contains(&self.keys_ref[r], slot as u32) {
                    return Err(format!("slot {slot} missing from grid {g}"));
                }
            }
            let e = self
                .episodes
                .get(&ep)
                .ok_or(format!("episode {ep} of slot {slot} missing"))?;
            match e.position(step) {
                Ok(i) if e.rows[i].1 as usize == slot => {}
                _ => return Err(format!("slot {slot} missing from episode {ep}")),
            }
            expected += 1;
        }
        for g in &self.grids {
            if g.len() != expected {
                return Err(format!(
                    "grid holds {} items, {} rows indexed",
                    g.len(),
                    expected
                ));
            }
        }
        let in_eps: usize = self.episodes.values().map(|e| e.rows.len()).sum();
        if in_eps != expected {
            return Err(format!(
                "episode tables hold {in_eps} rows, {expected} indexed"
            ));
        }
        Ok(())
    }

    /// The indexed rows: `(slot, ticket, episode, step)`.
    pub fn indexed(&self) -> Vec<(usize, u64, u64, u32)> {
        (0..self.slot_ticket.len())
            .filter(|&s| self.slot_ticket[s] != NONE)
            .map(|s| {
                (
                    s,
                    self.slot_ticket[s],
                    self.slot_episode[s],
                    self.slot_step[s],
                )
            })
            .collect()
    }
}

/// The RNG that orders the candidate times p of source episode `ep` (public so that reference
/// implementations can reproduce the order).
pub fn episode_rng(seed: u64, ep: u64) -> ChaCha8Rng {
    let mut r = ChaCha8Rng::seed_from_u64(seed ^ 0x45_41_5f_6f_72_64_65_72);
    r.set_stream(ep);
    r
}

/// The order in which the `n` rows (sorted by step) of source episode `ep` are tried.
pub fn source_order(seed: u64, ep: u64, n: usize) -> Vec<usize> {
    let mut order: Vec<usize> = (0..n).collect();
    order.shuffle(&mut episode_rng(seed, ep));
    order
}
