//! Column-oriented, preallocated storage: one contiguous array per field, indexed by slot.
//!
//! Observations, dynamic states, actions and rewards are stored as `f32` (what learners
//! consume); achieved vectors and references as `f64`, so that matching and the recomputed
//! rewards run at the environment's precision (a recomputed reward for an unchanged reference
//! is bit-identical to the environment's, see the crate docs). Every element is an atomic
//! holding the value's bits, which makes the seqlock's racing reads well defined.

use crate::config::Dims;
use crate::error::{BufferError, Result};
use crate::sync::{zeroed_col, AtomicU32, AtomicU64, Col, Ordering};
use tracking_task::RewardFn;

pub(crate) const FLAG_TERMINATED: u32 = 1;
pub(crate) const FLAG_TRUNCATED: u32 = 2;
pub(crate) const FLAG_ASSEMBLED: u32 = 4;
/// Bits `8 + k`: agent k's reference was relabelled.
pub(crate) const RELABEL_SHIFT: u32 = 8;

/// A batch of `n` transitions to add, as flat row-major slices (`n` is the length of
/// `terminated`). Float fields are `f64`; they are validated (shape, finite, float32 range)
/// before anything is written.
#[derive(Debug, Clone, Copy)]
pub struct Transitions<'a> {
    /// `(n, num_agents, obs_dim)`
    pub obs: &'a [f64],
    /// `(n, num_agents, ref_dim)`: the part of o_i a reference describes.
    pub achieved: &'a [f64],
    /// `(n, num_agents, ref_dim)`: s_ref_i.
    pub reference: &'a [f64],
    /// `(n, dyn_dim)`: s_d.
    pub dyn_state: &'a [f64],
    /// `(n, num_agents, act_dim)`
    pub action: &'a [f64],
    /// `(n, num_agents)`; `None`: computed by the buffer's reward function from
    /// `next_achieved` and `next_reference`.
    pub reward: Option<&'a [f64]>,
    pub next_obs: &'a [f64],
    pub next_achieved: &'a [f64],
    pub next_reference: &'a [f64],
    pub next_dyn_state: &'a [f64],
    /// `(n,)`
    pub terminated: &'a [bool],
    /// `(n,)`
    pub truncated: &'a [bool],
    /// `(n,)` episode ids (below 2^63).
    pub episode: &'a [u64],
    /// `(n,)` step indices within the episode (below 2^32).
    pub step: &'a [u64],
}

impl Transitions<'_> {
    /// Number of rows.
    pub fn len(&self) -> usize {
        self.terminated.len()
    }
    /// Whether the batch is empty.
    pub fn is_empty(&self) -> bool {
        self.terminated.is_empty()
    }

    /// Checks every length and value; returns the number of rows.
    pub fn validate(&self, d: &Dims) -> Result<usize> {
        let n = self.len();
        let (na, ro, rr, ra) = (
            d.num_agents * d.obs_dim,
            d.joint_ref(),
            d.joint_ref(),
            d.num_agents * d.act_dim,
        );
        let per_agent = |dim: usize| format!("({n}, {}, {dim})", d.num_agents);
        let floats: [(&'static str, &[f64], usize, String, bool); 10] = [
            ("obs", self.obs, na, per_agent(d.obs_dim), true),
            ("achieved", self.achieved, ro, per_agent(d.ref_dim), false),
            ("reference", self.reference, rr, per_agent(d.ref_dim), false),
            (
                "dyn_state",
                self.dyn_state,
                d.dyn_dim,
                format!("({n}, {})", d.dyn_dim),
                true,
            ),
            ("action", self.action, ra, per_agent(d.act_dim), true),
            ("next_obs", self.next_obs, na, per_agent(d.obs_dim), true),
            (
                "next_achieved",
                self.next_achieved,
                ro,
                per_agent(d.ref_dim),
                false,
            ),
            (
                "next_reference",
                self.next_reference,
                rr,
                per_agent(d.ref_dim),
                false,
            ),
            (
                "next_dyn_state",
                self.next_dyn_state,
                d.dyn_dim,
                format!("({n}, {})", d.dyn_dim),
                true,
            ),
            (
                "reward",
                self.reward.unwrap_or(&[]),
                d.num_agents,
                format!("({n}, {})", d.num_agents),
                true,
            ),
        ];
        for (field, data, width, shape, is_f32) in floats {
            if field == "reward" && self.reward.is_none() {
                continue;
            }
            if data.len() != n * width {
                return Err(BufferError::Shape {
                    field,
                    expected: shape,
                    got: format!("{} values", data.len()),
                });
            }
            check_finite(field, data, width, is_f32)?;
        }
        for (field, len) in [
            ("truncated", self.truncated.len()),
            ("episode", self.episode.len()),
            ("step", self.step.len()),
        ] {
            if len != n {
                return Err(BufferError::Shape {
                    field,
                    expected: format!("({n},)"),
                    got: format!("{len} values"),
                });
            }
        }
        if let Some((i, &e)) = self
            .episode
            .iter()
            .enumerate()
            .find(|(_, &e)| e > i64::MAX as u64)
        {
            return Err(BufferError::invalid(
                "episode",
                format!("row {i}: id {e} is not below 2^63"),
            ));
        }
        if let Some((i, &s)) = self
            .step
            .iter()
            .enumerate()
            .find(|(_, &s)| s > u32::MAX as u64)
        {
            return Err(BufferError::invalid(
                "step",
                format!("row {i}: step {s} is not below 2^32"),
            ));
        }
        Ok(n)
    }
}

fn check_finite(field: &'static str, data: &[f64], width: usize, is_f32: bool) -> Result<()> {
    let limit = if is_f32 { f32::MAX as f64 } else { f64::MAX };
    // A fast pass first: almost every batch is clean.
    if data.iter().all(|v| v.abs() <= limit) {
        return Ok(());
    }
    let k = data.iter().position(|v| !(v.abs() <= limit)).unwrap_or(0);
    Err(BufferError::NonFinite {
        field,
        row: if width == 0 { 0 } else { k / width },
        element: if width == 0 { 0 } else { k % width },
        value: data[k],
    })
}

/// One row, owned, in storage precision.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    pub obs: Vec<f32>,
    pub achieved: Vec<f64>,
    pub reference: Vec<f64>,
    pub dyn_state: Vec<f32>,
    pub action: Vec<f32>,
    pub reward: Vec<f32>,
    pub next_obs: Vec<f32>,
    pub next_achieved: Vec<f64>,
    pub next_reference: Vec<f64>,
    pub next_dyn_state: Vec<f32>,
    /// Bit 0 terminated, bit 1 truncated, bit 2 assembled, bits `8 + k` agent k relabelled.
    pub flags: u32,
    pub episode: u64,
    pub step: u32,
    /// The episode whose reference the relabelled agents carry (the row's own if real).
    pub ref_episode: u64,
    /// The step of that reference row.
    pub ref_step: u32,
}

impl Row {
    /// A zeroed row of the given dimensions.
    pub fn zeros(d: &Dims) -> Self {
        let n = d.num_agents;
        Self {
            obs: vec![0.0; n * d.obs_dim],
            achieved: vec![0.0; n * d.ref_dim],
            reference: vec![0.0; n * d.ref_dim],
            dyn_state: vec![0.0; d.dyn_dim],
            action: vec![0.0; n * d.act_dim],
            reward: vec![0.0; n],
            next_obs: vec![0.0; n * d.obs_dim],
            next_achieved: vec![0.0; n * d.ref_dim],
            next_reference: vec![0.0; n * d.ref_dim],
            next_dyn_state: vec![0.0; d.dyn_dim],
            flags: 0,
            episode: 0,
            step: 0,
            ref_episode: 0,
            ref_step: 0,
        }
    }
    pub fn terminated(&self) -> bool {
        self.flags & FLAG_TERMINATED != 0
    }
    pub fn truncated(&self) -> bool {
        self.flags & FLAG_TRUNCATED != 0
    }
    pub fn assembled(&self) -> bool {
        self.flags & FLAG_ASSEMBLED != 0
    }
    /// Whether agent `k`'s reference was relabelled.
    pub fn relabelled(&self, k: usize) -> bool {
        self.flags & (1 << (RELABEL_SHIFT + k as u32)) != 0
    }
}

/// Where sampled rows go: each field is optional (only the requested ones are gathered);
/// lengths are `batch * width` with the widths of [`Dims`]. Floats come out as `f32`.
#[derive(Debug, Default)]
pub struct SampleOut<'a> {
    pub obs: Option<&'a mut [f32]>,
    pub achieved: Option<&'a mut [f32]>,
    pub reference: Option<&'a mut [f32]>,
    pub dyn_state: Option<&'a mut [f32]>,
    pub action: Option<&'a mut [f32]>,
    pub reward: Option<&'a mut [f32]>,
    pub next_obs: Option<&'a mut [f32]>,
    pub next_achieved: Option<&'a mut [f32]>,
    pub next_reference: Option<&'a mut [f32]>,
    pub next_dyn_state: Option<&'a mut [f32]>,
    pub terminated: Option<&'a mut [bool]>,
    pub truncated: Option<&'a mut [bool]>,
    pub assembled: Option<&'a mut [bool]>,
    /// `(batch, num_agents)`
    pub relabelled: Option<&'a mut [bool]>,
    pub episode: Option<&'a mut [i64]>,
    pub step: Option<&'a mut [i64]>,
    pub ref_episode: Option<&'a mut [i64]>,
    pub ref_step: Option<&'a mut [i64]>,
}

fn atomics32(n: usize) -> Col<AtomicU32> {
    zeroed_col(n)
}
fn atomics64(n: usize) -> Col<AtomicU64> {
    zeroed_col(n)
}

const R: Ordering = Ordering::Relaxed;

#[inline]
fn st32(col: &[AtomicU32], off: usize, src: impl Iterator<Item = f32>) {
    for (a, v) in col[off..].iter().zip(src) {
        a.store(v.to_bits(), R);
    }
}
#[inline]
fn st64(col: &[AtomicU64], off: usize, src: &[f64]) {
    for (a, v) in col[off..off + src.len()].iter().zip(src) {
        a.store(v.to_bits(), R);
    }
}
#[inline]
fn ld32(col: &[AtomicU32], off: usize, dst: &mut [f32]) {
    let n = dst.len();
    for (d, a) in dst.iter_mut().zip(&col[off..off + n]) {
        *d = f32::from_bits(a.load(R));
    }
}
#[inline]
fn ld64(col: &[AtomicU64], off: usize, dst: &mut [f64]) {
    let n = dst.len();
    for (d, a) in dst.iter_mut().zip(&col[off..off + n]) {
        *d = f64::from_bits(a.load(R));
    }
}

/// The columns of a buffer (all regions).
/// Buffers at least this large are gathered with software prefetching.
const PREFETCH_ABOVE_BYTES: usize = 16 << 20;

pub(crate) struct Store {
    pub d: Dims,
    bytes: usize,
    obs: Col<AtomicU32>,
    achieved: Col<AtomicU64>,
    reference: Col<AtomicU64>,
    dyn_state: Col<AtomicU32>,
    action: Col<AtomicU32>,
    reward: Col<AtomicU32>,
    next_obs: Col<AtomicU32>,
    next_achieved: Col<AtomicU64>,
    next_reference: Col<AtomicU64>,
    next_dyn_state: Col<AtomicU32>,
    flags: Col<AtomicU32>,
    episode: Col<AtomicU64>,
    step: Col<AtomicU32>,
    ref_episode: Col<AtomicU64>,
    ref_step: Col<AtomicU32>,
}

impl Store {
    pub fn new(d: Dims, cap: usize) -> Self {
        let n = d.num_agents;
        Self {
            d,
            bytes: Self::bytes_per_row(&d) * cap,
            obs: atomics32(cap * n * d.obs_dim),
            achieved: atomics64(cap * n * d.ref_dim),
            reference: atomics64(cap * n * d.ref_dim),
            dyn_state: atomics32(cap * d.dyn_dim),
            action: atomics32(cap * n * d.act_dim),
            reward: atomics32(cap * n),
            next_obs: atomics32(cap * n * d.obs_dim),
            next_achieved: atomics64(cap * n * d.ref_dim),
            next_reference: atomics64(cap * n * d.ref_dim),
            next_dyn_state: atomics32(cap * d.dyn_dim),
            flags: atomics32(cap),
            episode: atomics64(cap),
            step: atomics32(cap),
            ref_episode: atomics64(cap),
            ref_step: atomics32(cap),
        }
    }

    /// Bytes of storage per row.
    pub fn bytes_per_row(d: &Dims) -> usize {
        let n = d.num_agents;
        4 * (2 * n * d.obs_dim + 2 * d.dyn_dim + n * d.act_dim + n)
            + 8 * 4 * n * d.ref_dim
            + 4 * 3
            + 8 * 2
    }

    /// Writes row `i` of a validated input batch into `slot` (`reward` holds the `num_agents`
    /// rewards of that row, given or computed).
    pub fn write_input(&self, slot: usize, t: &Transitions<'_>, i: usize, reward: &[f64]) {
        let d = &self.d;
        let n = d.num_agents;
        let (wo, wr, wa) = (n * d.obs_dim, n * d.ref_dim, n * d.act_dim);
        st32(
            &self.obs,
            slot * wo,
            t.obs[i * wo..(i + 1) * wo].iter().map(|&v| v as f32),
        );
        st64(&self.achieved, slot * wr, &t.achieved[i * wr..(i + 1) * wr]);
        st64(
            &self.reference,
            slot * wr,
            &t.reference[i * wr..(i + 1) * wr],
        );
        st32(
            &self.dyn_state,
            slot * d.dyn_dim,
            t.dyn_state[i * d.dyn_dim..(i + 1) * d.dyn_dim]
                .iter()
                .map(|&v| v as f32),
        );
        st32(
            &self.action,
            slot * wa,
            t.action[i * wa..(i + 1) * wa].iter().map(|&v| v as f32),
        );
        st32(&self.reward, slot * n, reward.iter().map(|&v| v as f32));
        st32(
            &self.next_obs,
            slot * wo,
            t.next_obs[i * wo..(i + 1) * wo].iter().map(|&v| v as f32),
        );
        st64(
            &self.next_achieved,
            slot * wr,
            &t.next_achieved[i * wr..(i + 1) * wr],
        );
        st64(
            &self.next_reference,
            slot * wr,
            &t.next_reference[i * wr..(i + 1) * wr],
        );
        st32(
            &self.next_dyn_state,
            slot * d.dyn_dim,
            t.next_dyn_state[i * d.dyn_dim..(i + 1) * d.dyn_dim]
                .iter()
                .map(|&v| v as f32),
        );
        let flags =
            (t.terminated[i] as u32) * FLAG_TERMINATED + (t.truncated[i] as u32) * FLAG_TRUNCATED;
        self.flags[slot].store(flags, R);
        self.episode[slot].store(t.episode[i], R);
        self.step[slot].store(t.step[i] as u32, R);
        self.ref_episode[slot].store(t.episode[i], R);
        self.ref_step[slot].store(t.step[i] as u32, R);
    }

    /// Writes an owned row into `slot`.
    pub fn write_row(&self, slot: usize, r: &Row) {
        let d = &self.d;
        let n = d.num_agents;
        let (wo, wr, wa) = (n * d.obs_dim, n * d.ref_dim, n * d.act_dim);
        st32(&self.obs, slot * wo, r.obs.iter().copied());
        st64(&self.achieved, slot * wr, &r.achieved);
        st64(&self.reference, slot * wr, &r.reference);
        st32(
            &self.dyn_state,
            slot * d.dyn_dim,
            r.dyn_state.iter().copied(),
        );
        st32(&self.action, slot * wa, r.action.iter().copied());
        st32(&self.reward, slot * n, r.reward.iter().copied());
        st32(&self.next_obs, slot * wo, r.next_obs.iter().copied());
        st64(&self.next_achieved, slot * wr, &r.next_achieved);
        st64(&self.next_reference, slot * wr, &r.next_reference);
        st32(
            &self.next_dyn_state,
            slot * d.dyn_dim,
            r.next_dyn_state.iter().copied(),
        );
        self.flags[slot].store(r.flags, R);
        self.episode[slot].store(r.episode, R);
        self.step[slot].store(r.step, R);
        self.ref_episode[slot].store(r.ref_episode, R);
        self.ref_step[slot].store(r.ref_step, R);
    }

    /// Copies `slot` into `r` (relaxed loads: validate with the ring afterwards).
    pub fn read_row(&self, slot: usize, r: &mut Row) {
        let d = &self.d;
        let n = d.num_agents;
        let (wo, wr, wa) = (n * d.obs_dim, n * d.ref_dim, n * d.act_dim);
        ld32(&self.obs, slot * wo, &mut r.obs);
        ld64(&self.achieved, slot * wr, &mut r.achieved);
        ld64(&self.reference, slot * wr, &mut r.reference);
        ld32(&self.dyn_state, slot * d.dyn_dim, &mut r.dyn_state);
        ld32(&self.action, slot * wa, &mut r.action);
        ld32(&self.reward, slot * n, &mut r.reward);
        ld32(&self.next_obs, slot * wo, &mut r.next_obs);
        ld64(&self.next_achieved, slot * wr, &mut r.next_achieved);
        ld64(&self.next_reference, slot * wr, &mut r.next_reference);
        ld32(
            &self.next_dyn_state,
            slot * d.dyn_dim,
            &mut r.next_dyn_state,
        );
        r.flags = self.flags[slot].load(R);
        r.episode = self.episode[slot].load(R);
        r.step = self.step[slot].load(R);
        r.ref_episode = self.ref_episode[slot].load(R);
        r.ref_step = self.ref_step[slot].load(R);
    }

    /// Copies what the index needs of `slot`: episode, step, flags, next_achieved, next_reference.
    pub fn read_key(
        &self,
        slot: usize,
        next_achieved: &mut [f64],
        next_reference: &mut [f64],
    ) -> (u64, u32, u32) {
        let wr = self.d.joint_ref();
        ld64(&self.next_achieved, slot * wr, next_achieved);
        ld64(&self.next_reference, slot * wr, next_reference);
        (
            self.episode[slot].load(R),
            self.step[slot].load(R),
            self.flags[slot].load(R),
        )
    }

    /// Gathers the rows in `slots` into `out` at rows `base + k` (relaxed loads: the caller
    /// validates every row afterwards and regathers the ones that changed). Row by row, with
    /// the fields of the row `AHEAD` places on prefetched, so that many cache misses are in
    /// flight at once while each row is copied from lines that just arrived.
    pub fn gather(&self, slots: &[usize], out: &mut SampleOut<'_>, base: usize) {
        const AHEAD: usize = 8;
        let d = &self.d;
        let n = d.num_agents;
        struct F32<'s, 'o> {
            col: &'s [AtomicU32],
            w: usize,
            out: &'o mut [f32],
        }
        struct F64<'s, 'o> {
            col: &'s [AtomicU64],
            w: usize,
            out: &'o mut [f32],
        }
        let mut f32s: Vec<F32<'_, '_>> = Vec::with_capacity(6);
        let mut f64s: Vec<F64<'_, '_>> = Vec::with_capacity(4);
        macro_rules! add32 {
            ($field:ident, $w:expr) => {
                if let Some(o) = out.$field.as_deref_mut() {
                    f32s.push(F32 {
                        col: &self.$field,
                        w: $w,
                        out: o,
                    });
                }
            };
        }
        macro_rules! add64 {
            ($field:ident, $w:expr) => {
                if let Some(o) = out.$field.as_deref_mut() {
                    f64s.push(F64 {
                        col: &self.$field,
                        w: $w,
                        out: o,
                    });
                }
            };
        }
        add32!(obs, n * d.obs_dim);
        add32!(dyn_state, d.dyn_dim);
        add32!(action, n * d.act_dim);
        add32!(reward, n);
        add32!(next_obs, n * d.obs_dim);
        add32!(next_dyn_state, d.dyn_dim);
        add64!(achieved, n * d.ref_dim);
        add64!(reference, n * d.ref_dim);
        add64!(next_achieved, n * d.ref_dim);
        add64!(next_reference, n * d.ref_dim);
        let need_flags = out.terminated.is_some()
            || out.truncated.is_some()
            || out.assembled.is_some()
            || out.relabelled.is_some();
        let ints: [(
            Option<&mut [i64]>,
            Option<&[AtomicU64]>,
            Option<&[AtomicU32]>,
        ); 4] = [
            (out.episode.as_deref_mut(), Some(&self.episode), None),
            (out.step.as_deref_mut(), None, Some(&self.step)),
            (
                out.ref_episode.as_deref_mut(),
                Some(&self.ref_episode),
                None,
            ),
            (out.ref_step.as_deref_mut(), None, Some(&self.ref_step)),
        ];
        let mut ints: Vec<_> = ints.into_iter().filter(|x| x.0.is_some()).collect();
        let prefetch_row = |s: usize,
                            f32s: &[F32<'_, '_>],
                            f64s: &[F64<'_, '_>],
                            ints: &[(
            Option<&mut [i64]>,
            Option<&[AtomicU64]>,
            Option<&[AtomicU32]>,
        )]| {
            for f in f32s {
                prefetch_range(&f.col[s * f.w..(s + 1) * f.w]);
            }
            for f in f64s {
                prefetch_range(&f.col[s * f.w..(s + 1) * f.w]);
            }
            if need_flags {
                prefetch_range(&self.flags[s..s + 1]);
            }
            for (_, c64, c32) in ints {
                if let Some(c) = c64 {
                    prefetch_range(&c[s..s + 1]);
                }
                if let Some(c) = c32 {
                    prefetch_range(&c[s..s + 1]);
                }
            }
        };
        // Small buffers live in the caches, where prefetching only costs instructions.
        let prefetch = self.bytes >= PREFETCH_ABOVE_BYTES;
        if prefetch {
            for &s in slots.iter().take(AHEAD) {
                prefetch_row(s, &f32s, &f64s, &ints);
            }
        }
        for (k, &s) in slots.iter().enumerate() {
            if prefetch {
                if let Some(&ahead) = slots.get(k + AHEAD) {
                    prefetch_row(ahead, &f32s, &f64s, &ints);
                }
            }
            let i = base + k;
            for f in f32s.iter_mut() {
                let w = f.w;
                for (o, a) in f.out[i * w..(i + 1) * w]
                    .iter_mut()
                    .zip(&f.col[s * w..(s + 1) * w])
                {
                    *o = f32::from_bits(a.load(R));
                }
            }
            for f in f64s.iter_mut() {
                let w = f.w;
                for (o, a) in f.out[i * w..(i + 1) * w]
                    .iter_mut()
                    .zip(&f.col[s * w..(s + 1) * w])
                {
                    *o = f64::from_bits(a.load(R)) as f32;
                }
            }
            if need_flags {
                let fl = self.flags[s].load(R);
                if let Some(o) = out.terminated.as_deref_mut() {
                    o[i] = fl & FLAG_TERMINATED != 0;
                }
                if let Some(o) = out.truncated.as_deref_mut() {
                    o[i] = fl & FLAG_TRUNCATED != 0;
                }
                if let Some(o) = out.assembled.as_deref_mut() {
                    o[i] = fl & FLAG_ASSEMBLED != 0;
                }
                if let Some(o) = out.relabelled.as_deref_mut() {
                    for a in 0..n {
                        o[i * n + a] = fl & (1 << (RELABEL_SHIFT + a as u32)) != 0;
                    }
                }
            }
            for (o, c64, c32) in ints.iter_mut() {
                let o = o.as_deref_mut().unwrap();
                o[i] = match (c64, c32) {
                    (Some(c), _) => c[s].load(R) as i64,
                    (_, Some(c)) => c[s].load(R) as i64,
                    _ => unreachable!(),
                };
            }
        }
    }
}

/// Prefetches the cache lines of `items` (a no-op off x86-64).
#[inline(always)]
pub(crate) fn prefetch_range<T>(items: &[T]) {
    #[cfg(all(target_arch = "x86_64", not(loom)))]
    {
        use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
        if items.is_empty() {
            return;
        }
        let first = items.as_ptr() as usize;
        let last = first + std::mem::size_of_val(items) - 1;
        let mut line = first & !63;
        while line <= last {
            // SAFETY: prefetching is a hint and never faults; the lines belong to `items`.
            unsafe { _mm_prefetch::<_MM_HINT_T0>(line as *const i8) };
            line += 64;
        }
    }
    #[cfg(not(all(target_arch = "x86_64", not(loom))))]
    let _ = items;
}

/// Computes the `num_agents` rewards of input row `i` with the task's reward function.
pub(crate) fn input_rewards(
    f: &RewardFn,
    d: &Dims,
    t: &Transitions<'_>,
    i: usize,
    out: &mut [f64],
) {
    let w = d.ref_dim;
    let base = i * d.joint_ref();
    for (k, o) in out.iter_mut().enumerate() {
        let s = base + k * w..base + (k + 1) * w;
        *o = f.reward(&t.next_achieved[s.clone()], &t.next_reference[s]);
    }
}
