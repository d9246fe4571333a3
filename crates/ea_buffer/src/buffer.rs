//! The buffer: construction, `add`, `end_episode`, `sample`, assembly passes and the background
//! assembler.
//!
//! The pieces it puts together depend on each other one way only: the rows live in
//! `crate::storage` (two slot rings over one store), the index and the assembly pass in
//! [`crate::assemble`] (which reads and appends rows through the storage), and this module owns
//! both, the lock around the index, the list of episodes ended since the last pass and the
//! background thread.

use crate::assemble::{AsmStats, Indexer, PassReport};
use crate::config::{check_fraction, Dims, EaConfig, MatchMode, MAX_MATCH_DIM};
use crate::error::{BufferError, Result};
use crate::storage::Storage;
use crate::store::{input_rewards, Layout, Row, SampleOut, Store, Transitions};
use crate::sync::{fence, spin, Ordering};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::collections::HashSet;
use std::sync::atomic::{AtomicBool, AtomicU64};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::Duration;

/// Everything the threads share.
pub(crate) struct Shared {
    pub cfg: EaConfig,
    pub seed: u64,
    /// The rows (lock-free).
    pub storage: Storage,
    /// The index of the real rows; only assembly passes, `find_matches`, statistics and `save`
    /// take this lock.
    indexer: Mutex<Indexer>,
    /// `(episode, real-ring head)` of every `end_episode` call not yet handed to a pass.
    ended: Mutex<Vec<(u64, u64)>>,
    /// Wakes the background assembler (waiting on `ended`): an episode ended, or it must stop.
    wake: Condvar,
    pub sample_calls: AtomicU64,
    pub rows_added: AtomicU64,
    stop: AtomicBool,
    assembler_error: Mutex<Option<String>>,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    // A panic while holding a lock is a bug that the caller reports; the data is plain.
    m.lock().unwrap_or_else(|e| e.into_inner())
}

impl Shared {
    pub(crate) fn lock_indexer(&self) -> MutexGuard<'_, Indexer> {
        lock(&self.indexer)
    }

    /// Takes the episodes ended since the last call.
    pub(crate) fn take_ended(&self) -> Vec<(u64, u64)> {
        std::mem::take(&mut *lock(&self.ended))
    }

    /// One assembly pass (waiting for a running one).
    fn pass(&self) -> PassReport {
        self.lock_indexer()
            .pass(&self.storage, || self.take_ended())
    }
}

/// A snapshot of the buffer's counters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stats {
    /// Real rows held now.
    pub rows_real: u64,
    /// Assembled rows held now.
    pub rows_assembled: u64,
    /// Real rows added since creation (including overwritten ones).
    pub rows_added_total: u64,
    pub capacity: u64,
    pub capacity_real: u64,
    pub capacity_assembled: u64,
    /// Real rows the index has caught up with (tickets).
    pub rows_indexed: u64,
    /// Episodes the index currently knows.
    pub episodes_indexed: u64,
    pub asm: AsmStats,
    /// Whether the background assembler runs.
    pub assembler_running: bool,
}

/// The multi-agent replay buffer with Experience Assembling. All methods take `&self` and may be
/// called from any number of threads at once.
pub struct Buffer {
    sh: Arc<Shared>,
    worker: Mutex<Option<JoinHandle<()>>>,
}

impl std::fmt::Debug for Buffer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Buffer")
            .field("dims", &self.dims())
            .field("capacity", &self.capacity())
            .field("len", &self.len())
            .finish()
    }
}

impl Drop for Buffer {
    fn drop(&mut self) {
        let _ = self.stop_assembler();
    }
}

impl Buffer {
    /// A buffer of `capacity` rows in total. With assembly enabled,
    /// `floor(capacity * max_assembled_share)` of them form the assembled region (its own
    /// ring) and the rest hold real rows.
    pub fn new(capacity: usize, dims: Dims, cfg: EaConfig, seed: u64) -> Result<Self> {
        Self::with_layout(capacity, dims, cfg, seed, Layout::Columns)
    }

    /// Like [`Buffer::new`], with a storage [`Layout`].
    pub fn with_layout(
        capacity: usize,
        dims: Dims,
        cfg: EaConfig,
        seed: u64,
        layout: Layout,
    ) -> Result<Self> {
        dims.validate()?;
        cfg.validate()?;
        if capacity == 0 || capacity > u32::MAX as usize {
            return Err(BufferError::invalid(
                "capacity",
                format!("must be in 1..=2^32-1, got {capacity}"),
            ));
        }
        let asm_cap = if cfg.enabled {
            (capacity as f64 * cfg.max_assembled_share).floor() as usize
        } else {
            0
        };
        if cfg.enabled && (asm_cap == 0 || asm_cap == capacity) {
            return Err(BufferError::invalid(
                "max_assembled_share",
                format!(
                    "capacity {capacity} x share {} leaves no room for the {} region",
                    cfg.max_assembled_share,
                    if asm_cap == 0 { "assembled" } else { "real" }
                ),
            ));
        }
        if cfg.enabled && cfg.key_dim(&dims) > MAX_MATCH_DIM {
            // The key is the achieved vector: name the dimension the caller set.
            let what = if dims.achieved_dim == dims.ref_dim {
                "ref_dim"
            } else {
                "achieved_dim"
            };
            return Err(BufferError::invalid(
                what,
                format!(
                    "the grid index supports matching keys of at most {MAX_MATCH_DIM} dimensions, got {} ({}num_agents x achieved_dim; use match_mode=\"per_agent\" or fewer achieved dimensions)",
                    cfg.key_dim(&dims),
                    if cfg.match_mode == MatchMode::Joint { "" } else { "not " },
                ),
            ));
        }
        let real_cap = capacity - asm_cap;
        let bytes = Store::bytes_per_row(&dims) as u128 * capacity as u128;
        if bytes > (1u128 << 40) {
            return Err(BufferError::invalid(
                "capacity",
                format!("{capacity} rows would need {bytes} bytes"),
            ));
        }
        // Storage, sequence numbers and (with EA) the index's per-row tables.
        let index_bytes = if cfg.enabled {
            24 + 16 * dims.joint_achieved()
        } else {
            0
        };
        let need = bytes + 8 * capacity as u128 + (index_bytes * real_cap) as u128;
        if let Some(avail) = available_memory() {
            if need > avail as u128 {
                return Err(BufferError::invalid(
                    "capacity",
                    format!(
                        "{capacity} rows need about {:.1} GiB; only {:.1} GiB of memory is available",
                        need as f64 / (1u64 << 30) as f64,
                        avail as f64 / (1u64 << 30) as f64
                    ),
                ));
            }
        }
        let sh = Shared::build(dims, cfg, seed, capacity, real_cap, layout);
        Ok(Self {
            sh: Arc::new(sh),
            worker: Mutex::new(None),
        })
    }

    pub(crate) fn shared(&self) -> &Shared {
        &self.sh
    }

    pub fn dims(&self) -> Dims {
        self.sh.storage.dims()
    }
    pub fn config(&self) -> EaConfig {
        self.sh.cfg
    }
    pub fn seed(&self) -> u64 {
        self.sh.seed
    }
    pub fn capacity(&self) -> usize {
        self.sh.storage.capacity
    }
    pub fn layout(&self) -> Layout {
        self.sh.storage.store.layout()
    }
    /// Slots for real rows.
    pub fn capacity_real(&self) -> usize {
        self.sh.storage.real_cap
    }
    /// Slots for assembled rows.
    pub fn capacity_assembled(&self) -> usize {
        self.sh.storage.capacity - self.sh.storage.real_cap
    }

    /// Rows held now (real and assembled).
    pub fn len(&self) -> usize {
        self.len_real() + self.len_assembled()
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    pub fn len_real(&self) -> usize {
        self.sh.storage.len(false)
    }
    pub fn len_assembled(&self) -> usize {
        self.sh.storage.len(true)
    }

    /// Adds a batch of transitions, validated as a whole first (on error nothing is stored).
    /// Returns the ticket of the first row. Lock-free: the batch claims consecutive tickets
    /// with one atomic add and writes each row under its slot's sequence number.
    pub fn add(&self, t: &Transitions<'_>) -> Result<u64> {
        let sh = &*self.sh;
        let (d, ring, store) = (sh.storage.dims(), &sh.storage.real, &sh.storage.store);
        let n = t.validate(&d)?;
        if n == 0 {
            return Ok(ring.head());
        }
        let first = ring.claim(n as u64);
        let na = d.num_agents;
        let mut rew = vec![0.0f64; na];
        for i in 0..n {
            match t.reward {
                Some(r) => rew.copy_from_slice(&r[i * na..(i + 1) * na]),
                None => input_rewards(&sh.cfg.reward, &d, t, i, &mut rew),
            }
            let tk = first + i as u64;
            let slot = ring.begin_write(tk);
            store.write_input(slot, t, i, &rew);
            ring.end_write(slot, tk);
        }
        ring.add_committed(n as u64);
        sh.rows_added
            .fetch_add(n as u64, std::sync::atomic::Ordering::Relaxed);
        Ok(first)
    }

    /// Marks episodes as ended: they become sources for the next assembly pass. (A row with
    /// `terminated` or `truncated` set ends its episode too.)
    pub fn end_episode(&self, episodes: &[u64]) {
        let at = self.sh.storage.real.head();
        lock(&self.sh.ended).extend(episodes.iter().map(|&e| (e, at)));
        self.sh.wake.notify_all();
    }

    /// Runs one assembly pass now (indexing new rows first). Waits for a running pass.
    pub fn assemble(&self) -> PassReport {
        self.sh.pass()
    }

    /// Brings the index up to date without assembling.
    pub fn index_now(&self) -> u64 {
        self.sh.lock_indexer().catch_up(&self.sh.storage)
    }

    /// Starts the background assembler: it indexes new rows and assembles newly ended episodes
    /// every `interval` (sooner when `end_episode` is called).
    pub fn start_assembler(&self, interval: Duration) -> Result<()> {
        let mut w = lock(&self.worker);
        if w.is_some() {
            return Err(BufferError::State(
                "the assembler is already running".into(),
            ));
        }
        self.sh
            .stop
            .store(false, std::sync::atomic::Ordering::SeqCst);
        *lock(&self.sh.assembler_error) = None;
        let sh = Arc::clone(&self.sh);
        let handle = std::thread::Builder::new()
            .name("ea-assembler".into())
            .spawn(move || {
                let run = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| loop {
                    if sh.stop.load(std::sync::atomic::Ordering::SeqCst) {
                        break;
                    }
                    sh.pass();
                    // `stop` and the ended list are checked under the lock that `end_episode`
                    // and `stop_assembler` take before notifying: no wake-up is lost.
                    let ended = lock(&sh.ended);
                    if sh.stop.load(std::sync::atomic::Ordering::SeqCst) {
                        break;
                    }
                    if ended.is_empty() {
                        let _ = sh.wake.wait_timeout(ended, interval);
                    }
                }));
                if let Err(p) = run {
                    let msg = p
                        .downcast_ref::<&str>()
                        .map(|s| s.to_string())
                        .or_else(|| p.downcast_ref::<String>().cloned())
                        .unwrap_or_else(|| "unknown panic".into());
                    *lock(&sh.assembler_error) = Some(msg);
                }
            })
            .map_err(|e| BufferError::State(format!("cannot start the assembler thread: {e}")))?;
        *w = Some(handle);
        Ok(())
    }

    /// Stops the background assembler (waiting for its pass to finish). Returns whether it was
    /// running; an error if it had crashed.
    pub fn stop_assembler(&self) -> Result<bool> {
        let h = lock(&self.worker).take();
        let Some(h) = h else { return Ok(false) };
        self.sh
            .stop
            .store(true, std::sync::atomic::Ordering::SeqCst);
        {
            let _g = lock(&self.sh.ended);
            self.sh.wake.notify_all();
        }
        let _ = h.join();
        if let Some(msg) = lock(&self.sh.assembler_error).take() {
            return Err(BufferError::State(format!(
                "the assembler thread crashed: {msg}"
            )));
        }
        Ok(true)
    }

    /// Whether the background assembler runs.
    pub fn assembler_running(&self) -> bool {
        lock(&self.worker).is_some()
    }

    /// The counters.
    pub fn stats(&self) -> Stats {
        let sh = &*self.sh;
        let (asm, rows_indexed, episodes_indexed) = {
            let ix = sh.lock_indexer();
            (ix.stats(), ix.rows_indexed(), ix.episode_count() as u64)
        };
        Stats {
            rows_real: self.len_real() as u64,
            rows_assembled: self.len_assembled() as u64,
            rows_added_total: sh.rows_added.load(std::sync::atomic::Ordering::Relaxed),
            capacity: self.capacity() as u64,
            capacity_real: self.capacity_real() as u64,
            capacity_assembled: self.capacity_assembled() as u64,
            rows_indexed,
            episodes_indexed,
            asm,
            assembler_running: self.assembler_running(),
        }
    }

    /// Samples `batch` rows into `out` (every field given must have `batch * width` elements).
    ///
    /// `assembled_fraction` (or the configured `batch_assembled_fraction` when `None`) asks for
    /// `round(fraction * batch)` assembled rows and the rest real; with neither, rows are drawn
    /// uniformly over everything stored. With replacement, a fraction that cannot be met
    /// because no assembled row exists yet gives an all-real batch; without replacement, asking
    /// for more rows (of a kind) than stored is an [`BufferError::Empty`] error.
    ///
    /// Every returned row is whole: it was copied between two equal, even reads of its slot's
    /// sequence number; rows being overwritten during the copy are drawn again.
    pub fn sample(
        &self,
        batch: usize,
        assembled_fraction: Option<f64>,
        replace: bool,
        out: &mut SampleOut<'_>,
    ) -> Result<()> {
        let sh = &*self.sh;
        let st = &sh.storage;
        check_out(&st.dims(), batch, out)?;
        if let Some(f) = assembled_fraction {
            check_fraction("assembled_fraction", f)?;
        }
        let n_r = self.len_real();
        let n_a = self.len_assembled();
        if n_r + n_a == 0 || (!replace && batch > n_r + n_a) {
            return Err(BufferError::Empty {
                what: "",
                requested: batch,
                available: n_r + n_a,
            });
        }
        if batch == 0 {
            return Ok(());
        }
        let call = sh
            .sample_calls
            .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let mut rng = ChaCha8Rng::seed_from_u64(sh.seed);
        rng.set_stream(call);
        let frac = assembled_fraction.or(if sh.cfg.enabled {
            sh.cfg.batch_assembled_fraction
        } else {
            None
        });
        // Which region each output row comes from, and its index there.
        let fr = st.real.filled_slots();
        let fa = st.asm.as_ref().map_or(0, |r| r.filled_slots());
        let mut picks: Vec<(bool, usize)> = Vec::with_capacity(batch);
        match frac {
            Some(f) => {
                let mut k_a = (f * batch as f64).round() as usize;
                if replace {
                    if n_a == 0 {
                        k_a = 0;
                    }
                    if n_r == 0 {
                        k_a = batch;
                    }
                    for i in 0..batch {
                        let a = i < k_a;
                        let n = if a { fa } else { fr };
                        picks.push((a, rng.random_range(0..n)));
                    }
                } else {
                    if k_a > n_a {
                        return Err(BufferError::Empty {
                            what: "assembled",
                            requested: k_a,
                            available: n_a,
                        });
                    }
                    if batch - k_a > n_r {
                        return Err(BufferError::Empty {
                            what: "real",
                            requested: batch - k_a,
                            available: n_r,
                        });
                    }
                    picks.extend(distinct(&mut rng, fa, k_a).into_iter().map(|i| (true, i)));
                    picks.extend(
                        distinct(&mut rng, fr, batch - k_a)
                            .into_iter()
                            .map(|i| (false, i)),
                    );
                }
            }
            None => {
                let total = fr + fa;
                let draws = if replace {
                    (0..batch).map(|_| rng.random_range(0..total)).collect()
                } else {
                    distinct(&mut rng, total, batch)
                };
                picks.extend(draws.into_iter().map(|u| {
                    if u < fr {
                        (false, u)
                    } else {
                        (true, u - fr)
                    }
                }));
            }
        }
        // Phase 0: prefetch the sequence numbers of every pick.
        let mut slots: Vec<usize> = picks.iter().map(|&(a, i)| st.store_slot(a, i)).collect();
        for &(a, i) in &picks {
            st.ring(a).prefetch_seq(i);
        }
        // Phase 1: a committed sequence number for every pick (redrawing in-flight slots when
        // sampling with replacement, waiting for them without).
        let mut seqs = vec![0u64; batch];
        for (k, pick) in picks.iter_mut().enumerate() {
            let mut round = 0;
            loop {
                if let Some(s) = st.ring(pick.0).read_begin(pick.1) {
                    seqs[k] = s;
                    break;
                }
                if replace {
                    let n = if pick.0 { fa } else { fr };
                    pick.1 = rng.random_range(0..n);
                }
                spin(&mut round);
            }
            slots[k] = st.store_slot(pick.0, pick.1);
        }
        // Phase 2: gather row by row, prefetching ahead.
        st.store.gather(&slots, out, 0);
        // Phase 3: validate all at once; redo the rows that changed under us, one by one.
        fence(Ordering::Acquire);
        for k in 0..batch {
            let (a, i) = picks[k];
            if st.ring(a).seq_relaxed(i) == seqs[k] {
                continue;
            }
            let mut round = 0;
            loop {
                let (a, i) = picks[k];
                if let Some(s) = st.ring(a).read_begin(i) {
                    st.store.gather(&[st.store_slot(a, i)], out, k);
                    if st.ring(a).read_validate(i, s) {
                        break;
                    }
                }
                if replace {
                    let n = if a { fa } else { fr };
                    picks[k].1 = rng.random_range(0..n);
                }
                spin(&mut round);
            }
        }
        Ok(())
    }

    /// For each query (a joint achieved vector of `num_agents * achieved_dim` values, or one
    /// agent's `achieved_dim` values with `agent = Some(k)` in per-agent mode), the stored real
    /// row whose `next_reference` (its agents' first `achieved_dim` components) is nearest
    /// within the tolerance (ties: smallest episode, then step), through the index (brought up to date first). Writes `found`, `episode`, `step`
    /// and `distance` per query (`-1` / NaN when none).
    #[allow(clippy::too_many_arguments)]
    pub fn find_matches(
        &self,
        queries: &[f64],
        agent: Option<usize>,
        found: &mut [bool],
        episode: &mut [i64],
        step: &mut [i64],
        distance: &mut [f64],
    ) -> Result<()> {
        let sh = &*self.sh;
        let d = sh.storage.dims();
        if !sh.cfg.enabled {
            return Err(BufferError::State(
                "assembly is disabled: the buffer keeps no reference index".into(),
            ));
        }
        let (g, kd) = match (sh.cfg.match_mode, agent) {
            (MatchMode::Joint, None) => (0, d.joint_achieved()),
            (MatchMode::PerAgent, Some(k)) if k < d.num_agents => (k, d.achieved_dim),
            (MatchMode::Joint, Some(_)) => {
                return Err(BufferError::invalid(
                    "agent",
                    "must be None in joint match mode",
                ))
            }
            _ => {
                return Err(BufferError::invalid(
                    "agent",
                    format!("per-agent match mode needs an agent in 0..{}", d.num_agents),
                ))
            }
        };
        let q = found.len();
        if queries.len() != q * kd || episode.len() != q || step.len() != q || distance.len() != q {
            return Err(BufferError::Shape {
                field: "achieved",
                expected: format!("({q}, {kd}) values"),
                got: format!("{} values", queries.len()),
            });
        }
        if let Some(k) = queries.iter().position(|v| !v.is_finite()) {
            return Err(BufferError::NonFinite {
                field: "achieved",
                row: k / kd.max(1),
                element: k % kd.max(1),
                value: queries[k],
            });
        }
        let mut ix = sh.lock_indexer();
        ix.catch_up(&sh.storage);
        for i in 0..q {
            match ix.nearest(g, &queries[i * kd..(i + 1) * kd]) {
                Some((slot, d)) => {
                    let (e, s) = ix.slot_info(slot);
                    found[i] = true;
                    episode[i] = e as i64;
                    step[i] = s as i64;
                    distance[i] = d;
                }
                None => {
                    found[i] = false;
                    episode[i] = -1;
                    step[i] = -1;
                    distance[i] = f64::NAN;
                }
            }
        }
        Ok(())
    }

    /// Every stored row with its region and ticket, in slot order (consistent rows; waits for
    /// rows being written). For tests and exports.
    pub fn snapshot(&self) -> Vec<(bool, u64, Row)> {
        let mut v = Vec::new();
        let mut row = Row::zeros(&self.dims());
        for assembled in [false, true] {
            self.sh.storage.for_each_row(assembled, &mut row, |t, r| {
                v.push((assembled, t, r.clone()))
            });
        }
        v
    }

    /// Checks the index against the stored rows (single-threaded: no concurrent writers).
    pub fn check_index(&self) -> std::result::Result<(), String> {
        self.sh.lock_indexer().check_consistency(&self.sh.storage)
    }

    /// The indexed real rows `(slot, ticket, episode, step)` (tests).
    pub fn indexed_rows(&self) -> Vec<(usize, u64, u64, u32)> {
        self.sh.lock_indexer().indexed()
    }

    /// Episodes the index knows: `(id, number of rows, ended, assembled)` sorted by id.
    pub fn episodes(&self) -> Vec<(u64, usize, bool, bool)> {
        let states = self.sh.lock_indexer().episode_states();
        states
            .into_iter()
            .map(|e| (e.id, e.rows, e.ended_at.is_some(), e.assembled))
            .collect()
    }
}

/// `MemAvailable` of `/proc/meminfo` (Linux), in bytes: allocating more would fail or swap.
fn available_memory() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}

/// `k` distinct values of `0..n` (Floyd's algorithm), in random order.
fn distinct(rng: &mut ChaCha8Rng, n: usize, k: usize) -> Vec<usize> {
    debug_assert!(k <= n);
    if k == 0 {
        return vec![];
    }
    if k * 4 >= n {
        let mut all: Vec<usize> = (0..n).collect();
        for i in 0..k {
            let j = rng.random_range(i..n);
            all.swap(i, j);
        }
        all.truncate(k);
        return all;
    }
    let mut set = HashSet::with_capacity(k * 2);
    let mut v = Vec::with_capacity(k);
    for j in n - k..n {
        let t = rng.random_range(0..=j);
        let x = if set.insert(t) {
            t
        } else {
            set.insert(j);
            j
        };
        v.push(x);
    }
    // Floyd's order is biased toward the end: shuffle.
    for i in (1..v.len()).rev() {
        let j = rng.random_range(0..=i);
        v.swap(i, j);
    }
    v
}

fn check_out(d: &Dims, batch: usize, out: &SampleOut<'_>) -> Result<()> {
    let n = d.num_agents;
    let f = |field: &'static str, len: Option<usize>, w: usize| -> Result<()> {
        match len {
            Some(l) if l != batch * w => Err(BufferError::Shape {
                field,
                expected: format!("{} values ({batch} x {w})", batch * w),
                got: format!("{l} values"),
            }),
            _ => Ok(()),
        }
    };
    f("obs", out.obs.as_ref().map(|s| s.len()), n * d.obs_dim)?;
    f(
        "achieved",
        out.achieved.as_ref().map(|s| s.len()),
        n * d.achieved_dim,
    )?;
    f(
        "reference",
        out.reference.as_ref().map(|s| s.len()),
        n * d.ref_dim,
    )?;
    f(
        "dyn_state",
        out.dyn_state.as_ref().map(|s| s.len()),
        d.dyn_dim,
    )?;
    f(
        "action",
        out.action.as_ref().map(|s| s.len()),
        n * d.act_dim,
    )?;
    f("reward", out.reward.as_ref().map(|s| s.len()), n)?;
    f(
        "next_obs",
        out.next_obs.as_ref().map(|s| s.len()),
        n * d.obs_dim,
    )?;
    f(
        "next_achieved",
        out.next_achieved.as_ref().map(|s| s.len()),
        n * d.achieved_dim,
    )?;
    f(
        "next_reference",
        out.next_reference.as_ref().map(|s| s.len()),
        n * d.ref_dim,
    )?;
    f(
        "next_dyn_state",
        out.next_dyn_state.as_ref().map(|s| s.len()),
        d.dyn_dim,
    )?;
    f("terminated", out.terminated.as_ref().map(|s| s.len()), 1)?;
    f("truncated", out.truncated.as_ref().map(|s| s.len()), 1)?;
    f("assembled", out.assembled.as_ref().map(|s| s.len()), 1)?;
    f("relabelled", out.relabelled.as_ref().map(|s| s.len()), n)?;
    f("episode", out.episode.as_ref().map(|s| s.len()), 1)?;
    f("step", out.step.as_ref().map(|s| s.len()), 1)?;
    f("ref_episode", out.ref_episode.as_ref().map(|s| s.len()), 1)?;
    f("ref_step", out.ref_step.as_ref().map(|s| s.len()), 1)?;
    Ok(())
}

impl Shared {
    /// The shared state of an empty buffer (arguments already validated).
    pub(crate) fn build(
        d: Dims,
        cfg: EaConfig,
        seed: u64,
        capacity: usize,
        real_cap: usize,
        layout: Layout,
    ) -> Self {
        Shared {
            cfg,
            seed,
            storage: Storage::new(d, capacity, real_cap, layout),
            indexer: Mutex::new(Indexer::new(cfg, &d, real_cap, seed)),
            ended: Mutex::new(Vec::new()),
            wake: Condvar::new(),
            sample_calls: AtomicU64::new(0),
            rows_added: AtomicU64::new(0),
            stop: AtomicBool::new(false),
            assembler_error: Mutex::new(None),
        }
    }
}
