//! Preallocated storage indexed by slot: column-oriented by default (one contiguous array per
//! field), or row-oriented ([`Layout::Rows`]: one array of padded row records).
//!
//! Observations, dynamic states, actions and rewards are stored as `f32` (what learners
//! consume); achieved vectors and references as `f64`, so that matching and the recomputed
//! rewards run at the environment's precision (a recomputed reward for an unchanged reference
//! is bit-identical to the environment's, see the crate docs). Every element is an atomic
//! holding the value's bits, which makes the seqlock's racing reads well defined.

use crate::config::Dims;
use crate::error::{BufferError, Result};
use crate::sync::{prefetch_range, zeroed_col, AtomicU32, Col, Ordering};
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
    /// `(n, num_agents, achieved_dim)`: the part of o_i a reference describes (compared with
    /// the first `achieved_dim` components of a reference).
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
            d.joint_achieved(),
            d.joint_ref(),
            d.num_agents * d.act_dim,
        );
        let per_agent = |dim: usize| format!("({n}, {}, {dim})", d.num_agents);
        let floats: [(&'static str, &[f64], usize, String, bool); 10] = [
            ("obs", self.obs, na, per_agent(d.obs_dim), true),
            (
                "achieved",
                self.achieved,
                ro,
                per_agent(d.achieved_dim),
                false,
            ),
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
                per_agent(d.achieved_dim),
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
    let k = data
        .iter()
        .position(|v| v.is_nan() || v.abs() > limit)
        .unwrap_or(0);
    let width = width.max(1);
    Err(BufferError::NonFinite {
        field,
        row: k / width,
        element: k % width,
        value: data[k],
    })
}

/// One row, owned, in storage precision.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    pub obs: Vec<f32>,
    /// `num_agents * achieved_dim`
    pub achieved: Vec<f64>,
    /// `num_agents * ref_dim`
    pub reference: Vec<f64>,
    pub dyn_state: Vec<f32>,
    pub action: Vec<f32>,
    pub reward: Vec<f32>,
    pub next_obs: Vec<f32>,
    /// `num_agents * achieved_dim`
    pub next_achieved: Vec<f64>,
    /// `num_agents * ref_dim`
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
            achieved: vec![0.0; n * d.achieved_dim],
            reference: vec![0.0; n * d.ref_dim],
            dyn_state: vec![0.0; d.dyn_dim],
            action: vec![0.0; n * d.act_dim],
            reward: vec![0.0; n],
            next_obs: vec![0.0; n * d.obs_dim],
            next_achieved: vec![0.0; n * d.achieved_dim],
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
/// lengths are `batch * width` with the widths of [`Dims`] (`achieved`, `next_achieved`:
/// `num_agents * achieved_dim`; `reference`, `next_reference`: `num_agents * ref_dim`). Floats
/// come out as `f32`.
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

const R: Ordering = Ordering::Relaxed;

/// How the fields of rows are laid out in memory.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Layout {
    /// One contiguous array per field (structure of arrays): the default.
    #[default]
    Columns,
    /// One contiguous array of row records (array of structures), each padded to whole 64-byte
    /// lines: a random row is a few adjacent cache lines instead of one line per field, which
    /// makes uniform sampling of large buffers several times faster.
    Rows,
}

impl Layout {
    pub fn parse(s: &str) -> Result<Self> {
        match s.to_ascii_lowercase().as_str() {
            "columns" | "soa" => Ok(Self::Columns),
            "rows" | "aos" => Ok(Self::Rows),
            _ => Err(BufferError::invalid(
                "layout",
                format!("expected \"columns\" or \"rows\", got {s:?}"),
            )),
        }
    }
    pub fn name(self) -> &'static str {
        match self {
            Self::Columns => "columns",
            Self::Rows => "rows",
        }
    }
}

/// Row `i` of a flat `f64` batch of width `w`, as `f32`.
fn f32s(v: &[f64], i: usize, w: usize) -> impl Iterator<Item = f32> + '_ {
    v[i * w..(i + 1) * w].iter().map(|&x| x as f32)
}

/// Element types, stored as one or two 32-bit words.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Ty {
    F32,
    F64,
    U32,
    U64,
}

impl Ty {
    const fn words(self) -> usize {
        match self {
            Ty::F32 | Ty::U32 => 1,
            Ty::F64 | Ty::U64 => 2,
        }
    }
}

/// Where a field lives: element `e` of slot `s` is at word
/// `s * stride + off + e * ty.words()` of array `arr`.
#[derive(Debug, Clone, Copy)]
struct Loc {
    arr: usize,
    stride: usize,
    off: usize,
    n: usize,
    ty: Ty,
}

// field indices
const OBS: usize = 0;
const ACH: usize = 1;
const REF: usize = 2;
const DYN: usize = 3;
const ACT: usize = 4;
const REW: usize = 5;
const NOBS: usize = 6;
const NACH: usize = 7;
const NREF: usize = 8;
const NDYN: usize = 9;
const FLAGS: usize = 10;
const EP: usize = 11;
const STEP: usize = 12;
const REFEP: usize = 13;
const REFSTEP: usize = 14;
const NFIELDS: usize = 15;

/// Buffers at least this large are gathered with software prefetching.
const PREFETCH_ABOVE_BYTES: usize = 16 << 20;

/// The storage of a buffer (all regions), in either [`Layout`]. Every element is an atomic
/// 32-bit word (64-bit values take two), so the seqlock's racing reads are well defined.
pub(crate) struct Store {
    pub d: Dims,
    layout: Layout,
    bytes: usize,
    arrays: Vec<Col<AtomicU32>>,
    loc: [Loc; NFIELDS],
}

impl Store {
    fn field_specs(d: &Dims) -> [(usize, Ty); NFIELDS] {
        let n = d.num_agents;
        [
            (n * d.obs_dim, Ty::F32),
            (n * d.achieved_dim, Ty::F64),
            (n * d.ref_dim, Ty::F64),
            (d.dyn_dim, Ty::F32),
            (n * d.act_dim, Ty::F32),
            (n, Ty::F32),
            (n * d.obs_dim, Ty::F32),
            (n * d.achieved_dim, Ty::F64),
            (n * d.ref_dim, Ty::F64),
            (d.dyn_dim, Ty::F32),
            (1, Ty::U32),
            (1, Ty::U64),
            (1, Ty::U32),
            (1, Ty::U64),
            (1, Ty::U32),
        ]
    }

    /// 32-bit words of one row record in the `Rows` layout (padded to 64-byte lines).
    fn row_words(d: &Dims) -> usize {
        let w: usize = Self::field_specs(d)
            .iter()
            .map(|(n, t)| n * t.words())
            .sum();
        w.div_ceil(16) * 16
    }

    pub fn new(d: Dims, cap: usize, layout: Layout) -> Self {
        let specs = Self::field_specs(&d);
        let mut loc = [Loc {
            arr: 0,
            stride: 0,
            off: 0,
            n: 0,
            ty: Ty::U32,
        }; NFIELDS];
        let arrays = match layout {
            Layout::Columns => {
                for (f, &(n, ty)) in specs.iter().enumerate() {
                    loc[f] = Loc {
                        arr: f,
                        stride: n * ty.words(),
                        off: 0,
                        n,
                        ty,
                    };
                }
                specs
                    .iter()
                    .map(|&(n, ty)| zeroed_col(cap * n * ty.words()))
                    .collect()
            }
            Layout::Rows => {
                let stride = Self::row_words(&d);
                // 64-bit values first (8-byte aligned within the record), then the rest.
                let mut off = 0;
                for pass in [true, false] {
                    for (f, &(n, ty)) in specs.iter().enumerate() {
                        if (ty.words() == 2) == pass {
                            loc[f] = Loc {
                                arr: 0,
                                stride,
                                off,
                                n,
                                ty,
                            };
                            off += n * ty.words();
                        }
                    }
                }
                vec![zeroed_col(cap * stride)]
            }
        };
        let bytes = 4 * arrays.iter().map(|a| a.len()).sum::<usize>();
        Self {
            d,
            layout,
            bytes,
            arrays,
            loc,
        }
    }

    pub fn layout(&self) -> Layout {
        self.layout
    }

    /// Bytes of storage per row (both layouts are within a line of this).
    pub fn bytes_per_row(d: &Dims) -> usize {
        4 * Self::row_words(d)
    }

    #[inline]
    fn words(&self, f: usize, s: usize) -> &[AtomicU32] {
        let l = &self.loc[f];
        let start = s * l.stride + l.off;
        &self.arrays[l.arr][start..start + l.n * l.ty.words()]
    }

    #[inline]
    fn put_f32(&self, f: usize, s: usize, v: impl Iterator<Item = f32>) {
        for (a, x) in self.words(f, s).iter().zip(v) {
            a.store(x.to_bits(), R);
        }
    }
    #[inline]
    fn put_f64(&self, f: usize, s: usize, v: &[f64]) {
        for (a, x) in self.words(f, s).chunks_exact(2).zip(v) {
            let b = x.to_bits();
            a[0].store(b as u32, R);
            a[1].store((b >> 32) as u32, R);
        }
    }
    #[inline]
    fn put_u64(&self, f: usize, s: usize, v: u64) {
        let w = self.words(f, s);
        w[0].store(v as u32, R);
        w[1].store((v >> 32) as u32, R);
    }
    #[inline]
    fn get_f32(&self, f: usize, s: usize, out: &mut [f32]) {
        for (o, a) in out.iter_mut().zip(self.words(f, s)) {
            *o = f32::from_bits(a.load(R));
        }
    }
    #[inline]
    fn get_f64(&self, f: usize, s: usize, out: &mut [f64]) {
        for (o, a) in out.iter_mut().zip(self.words(f, s).chunks_exact(2)) {
            *o = f64::from_bits(a[0].load(R) as u64 | (a[1].load(R) as u64) << 32);
        }
    }
    #[inline]
    fn get_u32(&self, f: usize, s: usize) -> u32 {
        self.words(f, s)[0].load(R)
    }
    #[inline]
    fn get_u64(&self, f: usize, s: usize) -> u64 {
        let w = self.words(f, s);
        w[0].load(R) as u64 | (w[1].load(R) as u64) << 32
    }

    /// Writes row `i` of a validated input batch into `slot` (`reward` holds the `num_agents`
    /// rewards of that row, given or computed).
    pub fn write_input(&self, slot: usize, t: &Transitions<'_>, i: usize, reward: &[f64]) {
        let d = &self.d;
        let n = d.num_agents;
        let (wo, wr, wa, wd) = (n * d.obs_dim, n * d.ref_dim, n * d.act_dim, d.dyn_dim);
        let wh = n * d.achieved_dim;
        self.put_f32(OBS, slot, f32s(t.obs, i, wo));
        self.put_f64(ACH, slot, &t.achieved[i * wh..(i + 1) * wh]);
        self.put_f64(REF, slot, &t.reference[i * wr..(i + 1) * wr]);
        self.put_f32(DYN, slot, f32s(t.dyn_state, i, wd));
        self.put_f32(ACT, slot, f32s(t.action, i, wa));
        self.put_f32(REW, slot, reward.iter().map(|&x| x as f32));
        self.put_f32(NOBS, slot, f32s(t.next_obs, i, wo));
        self.put_f64(NACH, slot, &t.next_achieved[i * wh..(i + 1) * wh]);
        self.put_f64(NREF, slot, &t.next_reference[i * wr..(i + 1) * wr]);
        self.put_f32(NDYN, slot, f32s(t.next_dyn_state, i, wd));
        let flags =
            (t.terminated[i] as u32) * FLAG_TERMINATED + (t.truncated[i] as u32) * FLAG_TRUNCATED;
        self.words(FLAGS, slot)[0].store(flags, R);
        self.put_u64(EP, slot, t.episode[i]);
        self.words(STEP, slot)[0].store(t.step[i] as u32, R);
        self.put_u64(REFEP, slot, t.episode[i]);
        self.words(REFSTEP, slot)[0].store(t.step[i] as u32, R);
    }

    /// Writes an owned row into `slot`.
    pub fn write_row(&self, slot: usize, r: &Row) {
        self.put_f32(OBS, slot, r.obs.iter().copied());
        self.put_f64(ACH, slot, &r.achieved);
        self.put_f64(REF, slot, &r.reference);
        self.put_f32(DYN, slot, r.dyn_state.iter().copied());
        self.put_f32(ACT, slot, r.action.iter().copied());
        self.put_f32(REW, slot, r.reward.iter().copied());
        self.put_f32(NOBS, slot, r.next_obs.iter().copied());
        self.put_f64(NACH, slot, &r.next_achieved);
        self.put_f64(NREF, slot, &r.next_reference);
        self.put_f32(NDYN, slot, r.next_dyn_state.iter().copied());
        self.words(FLAGS, slot)[0].store(r.flags, R);
        self.put_u64(EP, slot, r.episode);
        self.words(STEP, slot)[0].store(r.step, R);
        self.put_u64(REFEP, slot, r.ref_episode);
        self.words(REFSTEP, slot)[0].store(r.ref_step, R);
    }

    /// Copies `slot` into `r` (relaxed loads: validate with the ring afterwards).
    pub fn read_row(&self, slot: usize, r: &mut Row) {
        self.get_f32(OBS, slot, &mut r.obs);
        self.get_f64(ACH, slot, &mut r.achieved);
        self.get_f64(REF, slot, &mut r.reference);
        self.get_f32(DYN, slot, &mut r.dyn_state);
        self.get_f32(ACT, slot, &mut r.action);
        self.get_f32(REW, slot, &mut r.reward);
        self.get_f32(NOBS, slot, &mut r.next_obs);
        self.get_f64(NACH, slot, &mut r.next_achieved);
        self.get_f64(NREF, slot, &mut r.next_reference);
        self.get_f32(NDYN, slot, &mut r.next_dyn_state);
        r.flags = self.get_u32(FLAGS, slot);
        r.episode = self.get_u64(EP, slot);
        r.step = self.get_u32(STEP, slot);
        r.ref_episode = self.get_u64(REFEP, slot);
        r.ref_step = self.get_u32(REFSTEP, slot);
    }

    /// Copies what the index needs of `slot`: episode, step, flags, next_achieved
    /// (`num_agents * achieved_dim`), next_reference (`num_agents * ref_dim`).
    pub fn read_key(
        &self,
        slot: usize,
        next_achieved: &mut [f64],
        next_reference: &mut [f64],
    ) -> (u64, u32, u32) {
        self.get_f64(NACH, slot, next_achieved);
        self.get_f64(NREF, slot, next_reference);
        (
            self.get_u64(EP, slot),
            self.get_u32(STEP, slot),
            self.get_u32(FLAGS, slot),
        )
    }

    /// Prefetches the lines of the requested fields of `slot`.
    #[inline]
    fn prefetch_slot(&self, slot: usize, fields: &[usize]) {
        match self.layout {
            Layout::Rows => {
                let l = &self.loc[0];
                prefetch_range(&self.arrays[0][slot * l.stride..(slot + 1) * l.stride]);
            }
            Layout::Columns => {
                for &f in fields {
                    prefetch_range(self.words(f, slot));
                }
            }
        }
    }

    /// Where field `f` of every slot is: (array, stride, offset) in words.
    #[inline]
    fn plan(&self, f: usize) -> (&[AtomicU32], usize, usize, usize) {
        let l = &self.loc[f];
        (&self.arrays[l.arr], l.stride, l.off, l.n)
    }

    /// Gathers the rows in `slots` into `out` at rows `base + k` (relaxed loads: the caller
    /// validates every row afterwards and regathers the ones that changed). Row by row, with
    /// the row `AHEAD` places on prefetched (in large buffers), so that many cache misses are
    /// in flight at once while each row is copied from lines that just arrived.
    pub fn gather(&self, slots: &[usize], out: &mut SampleOut<'_>, base: usize) {
        const AHEAD: usize = 8;
        struct P<'s, 'o, T> {
            arr: &'s [AtomicU32],
            stride: usize,
            off: usize,
            n: usize,
            out: &'o mut [T],
        }
        let n_agents = self.d.num_agents;
        let need_flags = out.terminated.is_some()
            || out.truncated.is_some()
            || out.assembled.is_some()
            || out.relabelled.is_some();
        let mut fields: Vec<usize> = vec![];
        if self.layout == Layout::Columns {
            for (f, on) in [
                (OBS, out.obs.is_some()),
                (DYN, out.dyn_state.is_some()),
                (ACT, out.action.is_some()),
                (REW, out.reward.is_some()),
                (NOBS, out.next_obs.is_some()),
                (NDYN, out.next_dyn_state.is_some()),
                (ACH, out.achieved.is_some()),
                (REF, out.reference.is_some()),
                (NACH, out.next_achieved.is_some()),
                (NREF, out.next_reference.is_some()),
                (FLAGS, need_flags),
                (EP, out.episode.is_some()),
                (STEP, out.step.is_some()),
                (REFEP, out.ref_episode.is_some()),
                (REFSTEP, out.ref_step.is_some()),
            ] {
                if on {
                    fields.push(f);
                }
            }
        }
        macro_rules! mk {
            ($f:expr, $o:expr) => {{
                let (arr, stride, off, n) = self.plan($f);
                P {
                    arr,
                    stride,
                    off,
                    n,
                    out: $o,
                }
            }};
        }
        let mut f32s: Vec<P<'_, '_, f32>> = Vec::with_capacity(6);
        let mut f64s: Vec<P<'_, '_, f32>> = Vec::with_capacity(4);
        for (f, o) in [
            (OBS, out.obs.as_deref_mut()),
            (DYN, out.dyn_state.as_deref_mut()),
            (ACT, out.action.as_deref_mut()),
            (REW, out.reward.as_deref_mut()),
            (NOBS, out.next_obs.as_deref_mut()),
            (NDYN, out.next_dyn_state.as_deref_mut()),
        ] {
            if let Some(o) = o {
                f32s.push(mk!(f, o));
            }
        }
        for (f, o) in [
            (ACH, out.achieved.as_deref_mut()),
            (REF, out.reference.as_deref_mut()),
            (NACH, out.next_achieved.as_deref_mut()),
            (NREF, out.next_reference.as_deref_mut()),
        ] {
            if let Some(o) = o {
                f64s.push(mk!(f, o));
            }
        }
        let mut i64s: Vec<(P<'_, '_, i64>, bool)> = Vec::with_capacity(4);
        for (f, o) in [
            (EP, out.episode.as_deref_mut()),
            (STEP, out.step.as_deref_mut()),
            (REFEP, out.ref_episode.as_deref_mut()),
            (REFSTEP, out.ref_step.as_deref_mut()),
        ] {
            if let Some(o) = o {
                i64s.push((mk!(f, o), self.loc[f].ty == Ty::U64));
            }
        }
        let (farr, fstride, foff, _) = self.plan(FLAGS);
        let prefetch = self.bytes >= PREFETCH_ABOVE_BYTES;
        if prefetch {
            for &s in slots.iter().take(AHEAD) {
                self.prefetch_slot(s, &fields);
            }
        }
        for (k, &s) in slots.iter().enumerate() {
            if prefetch {
                if let Some(&ahead) = slots.get(k + AHEAD) {
                    self.prefetch_slot(ahead, &fields);
                }
            }
            let i = base + k;
            for p in f32s.iter_mut() {
                let b = s * p.stride + p.off;
                let src = &p.arr[b..b + p.n];
                let dst = &mut p.out[i * p.n..(i + 1) * p.n];
                for (o, a) in dst.iter_mut().zip(src) {
                    *o = f32::from_bits(a.load(R));
                }
            }
            for p in f64s.iter_mut() {
                let b = s * p.stride + p.off;
                let src = &p.arr[b..b + 2 * p.n];
                let dst = &mut p.out[i * p.n..(i + 1) * p.n];
                for (o, a) in dst.iter_mut().zip(src.chunks_exact(2)) {
                    *o = f64::from_bits(a[0].load(R) as u64 | (a[1].load(R) as u64) << 32) as f32;
                }
            }
            if need_flags {
                let fl = farr[s * fstride + foff].load(R);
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
                    for a in 0..n_agents {
                        o[i * n_agents + a] = fl & (1 << (RELABEL_SHIFT + a as u32)) != 0;
                    }
                }
            }
            for (p, wide) in i64s.iter_mut() {
                let b = s * p.stride + p.off;
                let lo = p.arr[b].load(R) as u64;
                p.out[i] = if *wide {
                    (lo | (p.arr[b + 1].load(R) as u64) << 32) as i64
                } else {
                    lo as i64
                };
            }
        }
    }
}

/// Computes the `num_agents` rewards of input row `i` with the task's reward function: agent
/// `k`'s `next_achieved` against the first `achieved_dim` components of its `next_reference`.
pub(crate) fn input_rewards(
    f: &RewardFn,
    d: &Dims,
    t: &Transitions<'_>,
    i: usize,
    out: &mut [f64],
) {
    let (ad, rd) = (d.achieved_dim, d.ref_dim);
    let (ba, br) = (i * d.joint_achieved(), i * d.joint_ref());
    for (k, o) in out.iter_mut().enumerate() {
        *o = f.reward(
            &t.next_achieved[ba + k * ad..ba + (k + 1) * ad],
            &t.next_reference[br + k * rd..br + k * rd + ad],
        );
    }
}
