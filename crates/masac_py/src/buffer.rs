//! `masac._native.EABuffer`: the Experience-Assembling replay buffer (`ea_buffer`).
//!
//! The Python wrapper (`masac/buffer.py`) converts user input (single rows get a batch axis;
//! floats become C-contiguous float64, flags bool, ids int64); this module checks shapes, naming
//! the field and the expected shape, and the core checks values. Samples are fresh arrays
//! (float32 for every float field) allocated here and filled with the GIL released.

use crate::errors::{enter_native, NativeError, NativeResult};
use ea_buffer::{
    Buffer, Dims, EaConfig, Layout, MatchMode, Norm, RewardFn, RewardKind, SampleOut, Transitions,
};
use numpy::{IntoPyArray, PyArrayDyn, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;
use std::time::Duration;

/// Every key `sample` can return, in order; the last three only when asked for.
pub const ALL_KEYS: [&str; 18] = [
    "obs",
    "achieved",
    "ref",
    "dyn",
    "action",
    "reward",
    "next_obs",
    "next_achieved",
    "next_ref",
    "next_dyn",
    "terminated",
    "truncated",
    "episode",
    "step",
    "assembled",
    "relabelled",
    "ref_episode",
    "ref_step",
];
const DEFAULT_KEYS: usize = 15;

#[derive(Clone, Copy, PartialEq)]
enum Kind {
    F32,
    Bool,
    I64,
}

/// The trailing shape and element kind of a sample key.
fn key_spec(d: &Dims, key: &str) -> Option<(Vec<usize>, Kind)> {
    let n = d.num_agents;
    Some(match key {
        "obs" | "next_obs" => (vec![n, d.obs_dim], Kind::F32),
        "achieved" | "next_achieved" => (vec![n, d.achieved_dim], Kind::F32),
        "ref" | "next_ref" => (vec![n, d.ref_dim], Kind::F32),
        "dyn" | "next_dyn" => (vec![d.dyn_dim], Kind::F32),
        "action" => (vec![n, d.act_dim], Kind::F32),
        "reward" => (vec![n], Kind::F32),
        "terminated" | "truncated" | "assembled" => (vec![], Kind::Bool),
        "relabelled" => (vec![n], Kind::Bool),
        "episode" | "step" | "ref_episode" | "ref_step" => (vec![], Kind::I64),
        _ => return None,
    })
}

fn fmt_shape(s: &[usize]) -> String {
    match s.len() {
        1 => format!("({},)", s[0]),
        _ => format!(
            "({})",
            s.iter()
                .map(|x| x.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }
}

/// Checks that `a` has shape `(batch, *trailing)` and returns its data.
fn field<'a, T: numpy::Element>(
    name: &str,
    a: &'a PyReadonlyArrayDyn<'_, T>,
    batch: usize,
    trailing: &[usize],
) -> NativeResult<&'a [T]> {
    let mut want = vec![batch];
    want.extend_from_slice(trailing);
    if a.shape() != want.as_slice() {
        return Err(NativeError::Shape(format!(
            "{name}: expected shape {}, got {}",
            fmt_shape(&want),
            fmt_shape(a.shape())
        )));
    }
    a.as_slice()
        .map_err(|_| NativeError::Shape(format!("{name}: array must be C-contiguous")))
}

fn nonneg(name: &str, v: &[i64]) -> NativeResult<Vec<u64>> {
    v.iter()
        .enumerate()
        .map(|(i, &x)| {
            u64::try_from(x).map_err(|_| {
                NativeError::Value(format!("{name}: row {i}: must be non-negative, got {x}"))
            })
        })
        .collect()
}

enum SliceMut<'a> {
    F(&'a mut [f32]),
    B(&'a mut [bool]),
    I(&'a mut [i64]),
}

/// A fresh, uninitialised array of `shape` and its data as one mutable slice.
///
/// # Safety
/// The caller must fill the slice completely before Python can see the array, and must not
/// create a second slice of the same array.
unsafe fn fresh_array<'py, T: numpy::Element>(
    py: Python<'py>,
    shape: Vec<usize>,
) -> (Bound<'py, PyArrayDyn<T>>, &'py mut [T]) {
    let a = PyArrayDyn::<T>::new(py, shape, false);
    let slice = std::slice::from_raw_parts_mut(a.data(), a.len());
    (a, slice)
}

/// Puts a slice into the field of `out` that `key` names (the kind matches `key_spec`).
fn assign<'a>(out: &mut SampleOut<'a>, key: &str, s: SliceMut<'a>) {
    match (key, s) {
        ("obs", SliceMut::F(s)) => out.obs = Some(s),
        ("achieved", SliceMut::F(s)) => out.achieved = Some(s),
        ("ref", SliceMut::F(s)) => out.reference = Some(s),
        ("dyn", SliceMut::F(s)) => out.dyn_state = Some(s),
        ("action", SliceMut::F(s)) => out.action = Some(s),
        ("reward", SliceMut::F(s)) => out.reward = Some(s),
        ("next_obs", SliceMut::F(s)) => out.next_obs = Some(s),
        ("next_achieved", SliceMut::F(s)) => out.next_achieved = Some(s),
        ("next_ref", SliceMut::F(s)) => out.next_reference = Some(s),
        ("next_dyn", SliceMut::F(s)) => out.next_dyn_state = Some(s),
        ("terminated", SliceMut::B(s)) => out.terminated = Some(s),
        ("truncated", SliceMut::B(s)) => out.truncated = Some(s),
        ("assembled", SliceMut::B(s)) => out.assembled = Some(s),
        ("relabelled", SliceMut::B(s)) => out.relabelled = Some(s),
        ("episode", SliceMut::I(s)) => out.episode = Some(s),
        ("step", SliceMut::I(s)) => out.step = Some(s),
        ("ref_episode", SliceMut::I(s)) => out.ref_episode = Some(s),
        ("ref_step", SliceMut::I(s)) => out.ref_step = Some(s),
        _ => unreachable!("key_spec and assign disagree on {key:?}"),
    }
}

/// The Experience-Assembling replay buffer (see `masac.buffer.EABuffer`).
#[pyclass(name = "EABuffer", module = "masac._native", frozen)]
pub struct PyEABuffer {
    inner: Buffer,
}

impl PyEABuffer {
    fn dims(&self) -> Dims {
        self.inner.dims()
    }

    /// Fills `arrays` (checked shapes and dtypes) with a sample.
    fn fill(
        &self,
        py: Python<'_>,
        batch: usize,
        assembled_fraction: Option<f64>,
        replace: bool,
        arrays: &[(String, Bound<'_, PyAny>, Kind)],
    ) -> PyResult<()> {
        let d = self.dims();
        let mut f32s: Vec<(&str, &mut [f32])> = vec![];
        let mut bools: Vec<(&str, &mut [bool])> = vec![];
        let mut ints: Vec<(&str, &mut [i64])> = vec![];
        for (k, arr, kind) in arrays {
            let (trailing, want_kind) = key_spec(&d, k).ok_or_else(|| {
                NativeError::Value(format!(
                    "out: unknown key {k:?}; known keys: {}",
                    ALL_KEYS.join(", ")
                ))
            })?;
            debug_assert!(*kind == want_kind);
            let mut shape = vec![batch];
            shape.extend(trailing);
            let dtype_err = |want: &str| {
                NativeError::Shape(format!(
                    "out[{k:?}]: expected a C-contiguous writable {want} array of shape {}",
                    fmt_shape(&shape)
                ))
            };
            macro_rules! slice_of {
                ($t:ty, $name:expr) => {{
                    let a = arr.cast::<PyArrayDyn<$t>>().map_err(|_| dtype_err($name))?;
                    if a.shape() != shape.as_slice() || !a.is_c_contiguous() {
                        return Err(dtype_err($name).into());
                    }
                    a.try_readwrite().map_err(|_| dtype_err($name))?;
                    // SAFETY: checked contiguous and writable; we hold the only borrow for
                    // the duration of the fill (the GIL is released, but the array object is
                    // kept alive by `arrays`, and numpy's borrow checker saw no other borrow).
                    unsafe { a.as_slice_mut().map_err(|_| dtype_err($name))? }
                }};
            }
            match want_kind {
                Kind::F32 => f32s.push((k.as_str(), slice_of!(f32, "float32"))),
                Kind::Bool => bools.push((k.as_str(), slice_of!(bool, "bool"))),
                Kind::I64 => ints.push((k.as_str(), slice_of!(i64, "int64"))),
            }
        }
        let mut out = SampleOut::default();
        for (k, s) in f32s {
            assign(&mut out, k, SliceMut::F(s));
        }
        for (k, s) in bools {
            assign(&mut out, k, SliceMut::B(s));
        }
        for (k, s) in ints {
            assign(&mut out, k, SliceMut::I(s));
        }
        let inner = &self.inner;
        enter_native(py, move || {
            inner.sample(batch, assembled_fraction, replace, &mut out)?;
            Ok(())
        })
    }
}

#[pymethods]
impl PyEABuffer {
    #[new]
    #[pyo3(signature = (capacity, num_agents, obs_dim, ref_dim, dyn_dim, act_dim, *, enabled = true,
        tolerance = 0.01, norm = "l2", match_mode = "joint", matches_per_trajectory = 4,
        max_segment_len = None, min_segment_len = 1, max_assembled_share = 0.5,
        batch_assembled_fraction = None, reward = "l1", reward_scale = 1.0, seed = 0,
        layout = "columns", achieved_dim = None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        capacity: usize,
        num_agents: usize,
        obs_dim: usize,
        ref_dim: usize,
        dyn_dim: usize,
        act_dim: usize,
        enabled: bool,
        tolerance: f64,
        norm: &str,
        match_mode: &str,
        matches_per_trajectory: usize,
        max_segment_len: Option<usize>,
        min_segment_len: usize,
        max_assembled_share: f64,
        batch_assembled_fraction: Option<f64>,
        reward: &str,
        reward_scale: f64,
        seed: u64,
        layout: &str,
        achieved_dim: Option<usize>,
    ) -> PyResult<Self> {
        let layout = Layout::parse(layout).map_err(NativeError::from)?;
        let cfg = EaConfig {
            enabled,
            tolerance,
            norm: Norm::parse(norm).map_err(NativeError::from)?,
            match_mode: MatchMode::parse(match_mode).map_err(NativeError::from)?,
            matches_per_trajectory,
            max_segment_len,
            min_segment_len,
            max_assembled_share,
            batch_assembled_fraction,
            reward: RewardKind::parse(reward)
                .and_then(|k| RewardFn::new(k, reward_scale))
                .map_err(NativeError::from)?,
        };
        let dims = Dims {
            num_agents,
            obs_dim,
            ref_dim,
            achieved_dim: achieved_dim.unwrap_or(ref_dim),
            dyn_dim,
            act_dim,
        };
        let inner = enter_native(py, || {
            Ok(Buffer::with_layout(capacity, dims, cfg, seed, layout)?)
        })?;
        Ok(Self { inner })
    }

    /// Adds a batch (every array has the leading batch axis). Returns the first row's ticket.
    #[pyo3(signature = (obs, achieved, reference, dyn_state, action, reward, next_obs,
        next_achieved, next_reference, next_dyn_state, terminated, truncated, episode, step))]
    #[allow(clippy::too_many_arguments)]
    fn add(
        &self,
        py: Python<'_>,
        obs: PyReadonlyArrayDyn<'_, f64>,
        achieved: PyReadonlyArrayDyn<'_, f64>,
        reference: PyReadonlyArrayDyn<'_, f64>,
        dyn_state: PyReadonlyArrayDyn<'_, f64>,
        action: PyReadonlyArrayDyn<'_, f64>,
        reward: Option<PyReadonlyArrayDyn<'_, f64>>,
        next_obs: PyReadonlyArrayDyn<'_, f64>,
        next_achieved: PyReadonlyArrayDyn<'_, f64>,
        next_reference: PyReadonlyArrayDyn<'_, f64>,
        next_dyn_state: PyReadonlyArrayDyn<'_, f64>,
        terminated: PyReadonlyArrayDyn<'_, bool>,
        truncated: PyReadonlyArrayDyn<'_, bool>,
        episode: PyReadonlyArrayDyn<'_, i64>,
        step: PyReadonlyArrayDyn<'_, i64>,
    ) -> PyResult<u64> {
        let d = self.dims();
        let n = d.num_agents;
        let b = match obs.shape() {
            [b, ..] => *b,
            [] => {
                return Err(NativeError::Shape(format!(
                    "obs: expected shape (batch, {n}, {}), got ()",
                    d.obs_dim
                ))
                .into())
            }
        };
        let ep = nonneg("episode", field("episode", &episode, b, &[])?)?;
        let st = nonneg("step", field("step", &step, b, &[])?)?;
        let reward_s = match &reward {
            Some(r) => Some(field("reward", r, b, &[n])?),
            None => None,
        };
        let t = Transitions {
            obs: field("obs", &obs, b, &[n, d.obs_dim])?,
            achieved: field("achieved", &achieved, b, &[n, d.achieved_dim])?,
            reference: field("ref", &reference, b, &[n, d.ref_dim])?,
            dyn_state: field("dyn", &dyn_state, b, &[d.dyn_dim])?,
            action: field("action", &action, b, &[n, d.act_dim])?,
            reward: reward_s,
            next_obs: field("next_obs", &next_obs, b, &[n, d.obs_dim])?,
            next_achieved: field("next_achieved", &next_achieved, b, &[n, d.achieved_dim])?,
            next_reference: field("next_ref", &next_reference, b, &[n, d.ref_dim])?,
            next_dyn_state: field("next_dyn", &next_dyn_state, b, &[d.dyn_dim])?,
            terminated: field("terminated", &terminated, b, &[])?,
            truncated: field("truncated", &truncated, b, &[])?,
            episode: &ep,
            step: &st,
        };
        let inner = &self.inner;
        enter_native(py, move || Ok(inner.add(&t)?))
    }

    /// Marks episodes as ended (they become sources of the next assembly pass).
    fn end_episode(&self, episodes: Vec<i64>) -> PyResult<()> {
        let ids = nonneg("episode", &episodes)?;
        self.inner.end_episode(&ids);
        Ok(())
    }

    /// Runs one assembly pass now; returns what it did.
    fn assemble<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let inner = &self.inner;
        let r = enter_native(py, move || Ok(inner.assemble()))?;
        let d = PyDict::new(py);
        d.set_item("rows_indexed", r.rows_indexed)?;
        d.set_item("episodes", r.episodes)?;
        d.set_item("matches", r.matches)?;
        d.set_item("rows_assembled", r.rows_assembled)?;
        d.set_item("segments_aborted", r.segments_aborted)?;
        d.set_item("seconds", r.seconds)?;
        Ok(d)
    }

    /// Starts the background assembler thread (a pass every `interval` seconds, sooner after
    /// `end_episode`).
    #[pyo3(signature = (interval = 0.01))]
    fn start_assembler(&self, interval: f64) -> PyResult<()> {
        if !(interval.is_finite() && interval > 0.0 && interval < 3600.0) {
            return Err(NativeError::Value(format!(
                "interval: must be in (0, 3600) seconds, got {interval}"
            ))
            .into());
        }
        Ok(self
            .inner
            .start_assembler(Duration::from_secs_f64(interval))
            .map_err(NativeError::from)?)
    }

    /// Stops the background assembler; returns whether it was running.
    fn stop_assembler(&self, py: Python<'_>) -> PyResult<bool> {
        let inner = &self.inner;
        enter_native(py, move || Ok(inner.stop_assembler()?))
    }

    /// A sample of `batch_size` rows as a dict of fresh arrays.
    #[pyo3(signature = (batch_size, assembled_fraction = None, replace = true, keys = None))]
    fn sample<'py>(
        &self,
        py: Python<'py>,
        batch_size: usize,
        assembled_fraction: Option<f64>,
        replace: bool,
        keys: Option<Vec<String>>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let d = self.dims();
        // A batch larger than any buffer could hold is a mistake, not a reason to exhaust memory.
        if batch_size > (1 << 28) {
            return Err(NativeError::Value(format!(
                "batch_size: must be at most 2^28, got {batch_size}"
            ))
            .into());
        }
        let keys: Vec<&str> = match &keys {
            Some(v) => v.iter().map(|s| s.as_str()).collect(),
            None => ALL_KEYS[..DEFAULT_KEYS].to_vec(),
        };
        let dict = PyDict::new(py);
        let mut out = SampleOut::default();
        for (i, &k) in keys.iter().enumerate() {
            let (trailing, kind) = key_spec(&d, k).ok_or_else(|| {
                NativeError::Value(format!(
                    "keys: unknown key {k:?}; known keys: {}",
                    ALL_KEYS.join(", ")
                ))
            })?;
            if keys[..i].contains(&k) {
                return Err(NativeError::Value(format!("keys: {k:?} given twice")).into());
            }
            let mut shape = Vec::with_capacity(3);
            shape.push(batch_size);
            shape.extend_from_slice(&trailing);
            // SAFETY: fresh arrays, owned by `dict` until we return: the slices stay valid,
            // nothing else sees the arrays before `sample` has filled them completely (on an
            // error they are dropped unseen), and each slice is given to exactly one field.
            unsafe {
                match kind {
                    Kind::F32 => {
                        let (a, slice) = fresh_array::<f32>(py, shape);
                        assign(&mut out, k, SliceMut::F(slice));
                        dict.set_item(k, a)?;
                    }
                    Kind::Bool => {
                        let (a, slice) = fresh_array::<bool>(py, shape);
                        assign(&mut out, k, SliceMut::B(slice));
                        dict.set_item(k, a)?;
                    }
                    Kind::I64 => {
                        let (a, slice) = fresh_array::<i64>(py, shape);
                        assign(&mut out, k, SliceMut::I(slice));
                        dict.set_item(k, a)?;
                    }
                }
            }
        }
        let inner = &self.inner;
        enter_native(py, move || {
            inner.sample(batch_size, assembled_fraction, replace, &mut out)?;
            Ok(())
        })?;
        Ok(dict)
    }

    /// Fills the arrays of `out` (a dict key -> array of the right shape and dtype) with a
    /// sample whose batch size is their leading dimension. Returns the batch size.
    #[pyo3(signature = (out, assembled_fraction = None, replace = true))]
    fn sample_into(
        &self,
        py: Python<'_>,
        out: &Bound<'_, PyDict>,
        assembled_fraction: Option<f64>,
        replace: bool,
    ) -> PyResult<usize> {
        let d = self.dims();
        let mut arrays = vec![];
        let mut batch: Option<usize> = None;
        for (k, v) in out.iter() {
            let k: String = k
                .extract()
                .map_err(|_| NativeError::Value("out: keys must be str".into()))?;
            let (_, kind) = key_spec(&d, &k).ok_or_else(|| {
                NativeError::Value(format!(
                    "out: unknown key {k:?}; known keys: {}",
                    ALL_KEYS.join(", ")
                ))
            })?;
            let arr = v
                .cast::<numpy::PyUntypedArray>()
                .map_err(|_| NativeError::Shape(format!("out[{k:?}]: expected a numpy array")))?;
            let b = arr.shape().first().copied().ok_or_else(|| {
                NativeError::Shape(format!("out[{k:?}]: expected a leading batch axis"))
            })?;
            if *batch.get_or_insert(b) != b {
                return Err(NativeError::Shape(format!(
                    "out[{k:?}]: batch size {b} differs from the other arrays' {}",
                    batch.unwrap()
                ))
                .into());
            }
            arrays.push((k, v.clone(), kind));
        }
        let Some(batch) = batch else {
            return Err(NativeError::Value("out: no arrays given".into()).into());
        };
        self.fill(py, batch, assembled_fraction, replace, &arrays)?;
        Ok(batch)
    }

    /// For each query, the stored reference nearest within the tolerance: a dict of `found`
    /// (Q,) bool, `episode`, `step` (Q,) int64 and `distance` (Q,) float64. `achieved` is
    /// (Q, num_agents, achieved_dim) in joint mode, (Q, achieved_dim) with `agent` in per-agent
    /// mode; it is compared with the first `achieved_dim` components of each reference.
    #[pyo3(signature = (achieved, agent = None))]
    fn find_matches<'py>(
        &self,
        py: Python<'py>,
        achieved: PyReadonlyArrayDyn<'py, f64>,
        agent: Option<usize>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let d = self.dims();
        let trailing: Vec<usize> = if agent.is_some() {
            vec![d.achieved_dim]
        } else {
            vec![d.num_agents, d.achieved_dim]
        };
        let q = achieved.shape().first().copied().unwrap_or(0);
        let data = field("achieved", &achieved, q, &trailing)?;
        let mut found = vec![false; q];
        let mut ep = vec![0i64; q];
        let mut st = vec![0i64; q];
        let mut dist = vec![0f64; q];
        let inner = &self.inner;
        let (f, e, s, di) = enter_native(py, move || {
            inner.find_matches(data, agent, &mut found, &mut ep, &mut st, &mut dist)?;
            Ok((found, ep, st, dist))
        })?;
        let out = PyDict::new(py);
        out.set_item("found", f.into_pyarray(py))?;
        out.set_item("episode", e.into_pyarray(py))?;
        out.set_item("step", s.into_pyarray(py))?;
        out.set_item("distance", di.into_pyarray(py))?;
        Ok(out)
    }

    fn __len__(&self) -> usize {
        self.inner.len()
    }

    /// Counters of the buffer and of assembly.
    fn stats<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let s = self.inner.stats();
        let d = PyDict::new(py);
        d.set_item("rows_real", s.rows_real)?;
        d.set_item("rows_assembled", s.rows_assembled)?;
        d.set_item("rows", s.rows_real + s.rows_assembled)?;
        d.set_item("rows_added_total", s.rows_added_total)?;
        d.set_item("capacity", s.capacity)?;
        d.set_item("capacity_real", s.capacity_real)?;
        d.set_item("capacity_assembled", s.capacity_assembled)?;
        d.set_item("rows_indexed", s.rows_indexed)?;
        d.set_item("episodes_indexed", s.episodes_indexed)?;
        d.set_item("episodes_assembled", s.asm.episodes_assembled)?;
        d.set_item("matches_found", s.asm.matches_found)?;
        d.set_item("segments_aborted", s.asm.segments_aborted)?;
        d.set_item("rows_assembled_total", s.asm.rows_assembled_total)?;
        d.set_item("assembly_passes", s.asm.passes)?;
        d.set_item("assembly_seconds", s.asm.seconds_total)?;
        d.set_item("last_pass_seconds", s.asm.last_pass_seconds)?;
        d.set_item("assembler_running", s.assembler_running)?;
        d.set_item("achieved_dim", self.dims().achieved_dim)?;
        Ok(d)
    }

    /// The construction arguments (dimensions, EA configuration, seed).
    fn config<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = self.dims();
        let c = self.inner.config();
        let out = PyDict::new(py);
        out.set_item("capacity", self.inner.capacity())?;
        out.set_item("num_agents", d.num_agents)?;
        out.set_item("obs_dim", d.obs_dim)?;
        out.set_item("ref_dim", d.ref_dim)?;
        out.set_item("achieved_dim", d.achieved_dim)?;
        out.set_item("dyn_dim", d.dyn_dim)?;
        out.set_item("act_dim", d.act_dim)?;
        out.set_item("seed", self.inner.seed())?;
        out.set_item("layout", self.inner.layout().name())?;
        out.set_item("enabled", c.enabled)?;
        out.set_item("tolerance", c.tolerance)?;
        out.set_item("norm", c.norm.name())?;
        out.set_item("match_mode", c.match_mode.name())?;
        out.set_item("matches_per_trajectory", c.matches_per_trajectory)?;
        out.set_item("max_segment_len", c.max_segment_len)?;
        out.set_item("min_segment_len", c.min_segment_len)?;
        out.set_item("max_assembled_share", c.max_assembled_share)?;
        out.set_item("batch_assembled_fraction", c.batch_assembled_fraction)?;
        out.set_item("reward", c.reward.kind.name())?;
        out.set_item("reward_scale", c.reward.scale)?;
        Ok(out)
    }

    /// Writes the buffer to `path` atomically (temporary file, then rename).
    fn save(&self, py: Python<'_>, path: PathBuf) -> PyResult<()> {
        let inner = &self.inner;
        enter_native(py, move || Ok(inner.save(&path)?))
    }

    /// Reads a buffer written by `save`.
    #[staticmethod]
    fn load(py: Python<'_>, path: PathBuf) -> PyResult<Self> {
        let inner = enter_native(py, move || Ok(Buffer::load(&path)?))?;
        Ok(Self { inner })
    }

    /// Checks the assembler's index against the stored rows (for tests; no concurrent writers).
    fn check_index(&self, py: Python<'_>) -> PyResult<()> {
        let inner = &self.inner;
        enter_native(py, move || {
            inner
                .check_index()
                .map_err(|m| NativeError::Internal(format!("index inconsistent: {m}")))
        })
    }
}
