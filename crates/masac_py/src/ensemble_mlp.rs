//! The learners' fused network passes (`ensemble_mlp`) for `masac.agents.native_mlp`.

use crate::errors::{enter_native, NativeError};
use ensemble_mlp::{
    AdamSlots, Batch, Hyper, Keep, Kernel, MlpShape, Operand, ParamGrads, Params, SacShape,
    SacUpdate, Workspace,
};
use numpy::{PyArrayDyn, PyArrayMethods, PyReadonlyArrayDyn, PyReadwriteArrayDyn};
use pyo3::prelude::*;

impl From<ensemble_mlp::MlpError> for NativeError {
    fn from(e: ensemble_mlp::MlpError) -> Self {
        NativeError::Shape(e.to_string())
    }
}

fn contiguous<'a>(arg: &str, a: &'a PyReadonlyArrayDyn<'_, f32>) -> Result<&'a [f32], NativeError> {
    a.as_slice()
        .map_err(|_| NativeError::Shape(format!("{arg}: expected a C-contiguous float32 array")))
}

fn contiguous_mut<'a>(
    arg: &str,
    a: &'a mut PyReadwriteArrayDyn<'_, f32>,
) -> Result<&'a mut [f32], NativeError> {
    a.as_slice_mut().map_err(|_| {
        NativeError::Shape(format!(
            "{arg}: expected a C-contiguous writable float32 array"
        ))
    })
}

/// The kernel named `name`, or when `None` the one [`Kernel::from_env`] gives (the fastest
/// this CPU runs, unless `MASAC_SIMD` names another), as a clear error where it cannot run.
fn kernel_named(arg: &str, name: Option<&str>) -> Result<Kernel, NativeError> {
    match name {
        Some(name) => Kernel::by_name(name).map_err(|e| NativeError::Value(format!("{arg}: {e}"))),
        None => Kernel::from_env()
            .map_err(|e| NativeError::Value(format!("{}: {e}", ensemble_mlp::KERNEL_ENV))),
    }
}

/// The products' operands, `"bf16"` or `"fp32"` (see `ensemble_mlp::operand`).
#[derive(Clone, Copy, PartialEq, Eq)]
enum Operands {
    Bf16,
    Fp32,
}

impl Operands {
    fn parse(name: &str) -> Result<Operands, NativeError> {
        match name {
            "bf16" => Ok(Operands::Bf16),
            "fp32" => Ok(Operands::Fp32),
            other => Err(NativeError::Value(format!(
                "operands: expected 'bf16' or 'fp32', got {other:?}"
            ))),
        }
    }

    /// The kernel products of these operands run on when `kernel` is asked for.
    fn kernel_for(self, kernel: Kernel) -> Kernel {
        match self {
            Operands::Bf16 => <u16 as Operand>::kernel_for(kernel),
            Operands::Fp32 => <f32 as Operand>::kernel_for(kernel),
        }
    }
}

/// The kernel the fused passes on `operands` (`"bf16"` or `"fp32"`) run on here: `"amx"`
/// (Intel AMX tiles), `"avx512-bf16"` (AVX512-BF16 dot products), `"avx512"` or `"avx2"`
/// (float32 FMA microkernels), or `"portable"`; float32 operands run on an FMA kernel. The
/// `MASAC_SIMD` environment variable, when set, names the one to use.
#[pyfunction]
#[pyo3(signature = (operands = "bf16"))]
pub fn ensemble_mlp_kernel(operands: &str) -> PyResult<&'static str> {
    let operands = Operands::parse(operands)?;
    Ok(operands.kernel_for(kernel_named("kernel", None)?).name())
}

/// Every kernel this CPU and OS can run for `operands`, the fastest first (`"portable"` last).
#[pyfunction]
#[pyo3(signature = (operands = "bf16"))]
pub fn ensemble_mlp_kernels(operands: &str) -> PyResult<Vec<&'static str>> {
    let operands = Operands::parse(operands)?;
    let mut names: Vec<&'static str> = Vec::new();
    for k in Kernel::available() {
        let name = operands.kernel_for(k).name();
        if !names.contains(&name) {
            names.push(name);
        }
    }
    Ok(names)
}

/// One ensemble's buffers, for either kind of operands.
enum AnyWorkspace {
    Bf16(Workspace<u16>),
    Fp32(Workspace<f32>),
}

/// `$body` with `$ws` bound to the workspace, whichever its operands.
macro_rules! with_workspace {
    ($any:expr, $ws:ident => $body:expr) => {
        match $any {
            AnyWorkspace::Bf16($ws) => $body,
            AnyWorkspace::Fp32($ws) => $body,
        }
    };
}

/// One learner's update, for either kind of operands.
enum AnyUpdate {
    Bf16(SacUpdate<u16>),
    Fp32(SacUpdate<f32>),
}

/// `$body` with `$u` bound to the update, whichever its operands.
macro_rules! with_update {
    ($any:expr, $u:ident => $body:expr) => {
        match $any {
            AnyUpdate::Bf16($u) => $body,
            AnyUpdate::Fp32($u) => $body,
        }
    };
}

/// The buffers of an ensemble MLP's fused passes at one shape (members, batch, layer widths),
/// and the passes themselves; see the `ensemble_mlp` crate for the arithmetic and layouts.
#[pyclass(name = "EnsembleMlpWorkspace", module = "masac._native")]
pub struct PyEnsembleMlp {
    ws: AnyWorkspace,
}

#[pymethods]
impl PyEnsembleMlp {
    #[new]
    #[pyo3(signature = (members, batch, dims, kernel = None, layer_norm = false, operands = "bf16"))]
    fn new(
        members: usize,
        batch: usize,
        dims: Vec<usize>,
        kernel: Option<&str>,
        layer_norm: bool,
        operands: &str,
    ) -> PyResult<Self> {
        let operands = Operands::parse(operands)?;
        let kernel = kernel_named("kernel", kernel)?;
        let shape = MlpShape::new(members, batch, dims)
            .map_err(NativeError::from)?
            .with_layer_norm(layer_norm);
        let ws = match operands {
            Operands::Bf16 => AnyWorkspace::Bf16(Workspace::with_operands(shape, kernel)),
            Operands::Fp32 => AnyWorkspace::Fp32(Workspace::with_operands(shape, kernel)),
        };
        Ok(PyEnsembleMlp { ws })
    }

    /// `"amx"`, `"avx512-bf16"`, `"avx512"`, `"avx2"` or `"portable"`.
    #[getter]
    fn kernel(&self) -> &'static str {
        with_workspace!(&self.ws, ws => ws.kernel().name())
    }

    /// `"bf16"` or `"fp32"`: the products' operands.
    #[getter]
    fn operands(&self) -> &'static str {
        with_workspace!(&self.ws, ws => ws.operands())
    }

    /// (members, batch, dims)
    #[getter]
    fn shape(&self) -> (usize, usize, Vec<usize>) {
        let s = with_workspace!(&self.ws, ws => ws.shape().clone());
        (s.members, s.batch, s.dims)
    }

    /// Writes the outputs into `out` from `x` (`inputs` of them, member `m` reading input
    /// `m % inputs`); keeps what the gradients named by `param_grad` and `input_grad` need.
    #[allow(clippy::too_many_arguments)]
    #[pyo3(signature = (x, weights, biases, out, inputs, param_grad, input_grad))]
    fn forward(
        &mut self,
        py: Python<'_>,
        x: PyReadonlyArrayDyn<'_, f32>,
        weights: Vec<PyReadonlyArrayDyn<'_, f32>>,
        biases: Vec<PyReadonlyArrayDyn<'_, f32>>,
        mut out: PyReadwriteArrayDyn<'_, f32>,
        inputs: usize,
        param_grad: bool,
        input_grad: bool,
    ) -> PyResult<()> {
        let x = contiguous("x", &x)?;
        let w = weights
            .iter()
            .enumerate()
            .map(|(l, a)| contiguous(&format!("weights[{l}]"), a))
            .collect::<Result<Vec<_>, _>>()?;
        let b = biases
            .iter()
            .enumerate()
            .map(|(l, a)| contiguous(&format!("biases[{l}]"), a))
            .collect::<Result<Vec<_>, _>>()?;
        let out = contiguous_mut("out", &mut out)?;
        let ws = &mut self.ws;
        let keep = Keep {
            param_grad,
            input_grad,
        };
        enter_native(py, || {
            with_workspace!(ws, ws => ws.forward(x, inputs, &w, &b, out, keep))
                .map_err(NativeError::from)
        })
    }

    /// Writes the gradients asked for (each an array, or None) for the output gradient `d_out`.
    #[pyo3(signature = (d_out, grad_x = None, grad_weights = None, grad_biases = None))]
    fn backward(
        &mut self,
        py: Python<'_>,
        d_out: PyReadonlyArrayDyn<'_, f32>,
        mut grad_x: Option<PyReadwriteArrayDyn<'_, f32>>,
        mut grad_weights: Option<Vec<PyReadwriteArrayDyn<'_, f32>>>,
        mut grad_biases: Option<Vec<PyReadwriteArrayDyn<'_, f32>>>,
    ) -> PyResult<()> {
        let d_out = contiguous("d_out", &d_out)?;
        let gx = match grad_x.as_mut() {
            Some(a) => Some(contiguous_mut("grad_x", a)?),
            None => None,
        };
        let grads = match (grad_weights.as_mut(), grad_biases.as_mut()) {
            (Some(w), Some(b)) => Some(ParamGrads {
                weights: w
                    .iter_mut()
                    .enumerate()
                    .map(|(l, a)| contiguous_mut(&format!("grad_weights[{l}]"), a))
                    .collect::<Result<Vec<_>, _>>()?,
                biases: b
                    .iter_mut()
                    .enumerate()
                    .map(|(l, a)| contiguous_mut(&format!("grad_biases[{l}]"), a))
                    .collect::<Result<Vec<_>, _>>()?,
            }),
            (None, None) => None,
            _ => {
                return Err(NativeError::Value(
                    "grad_weights, grad_biases: pass both or neither".into(),
                )
                .into())
            }
        };
        let ws = &mut self.ws;
        enter_native(py, || {
            with_workspace!(ws, ws => ws.backward(d_out, gx, grads)).map_err(NativeError::from)
        })
    }
}

/// One optimiser's state arrays: per parameter `exp_avg`, `exp_avg_sq` and the 1-element step.
type AdamArrays = (
    Vec<Py<PyArrayDyn<f32>>>,
    Vec<Py<PyArrayDyn<f32>>>,
    Vec<Py<PyArrayDyn<f32>>>,
);

/// A learner's whole gradient step in one native call (`ensemble_mlp::sac`), on the arrays
/// of its torch tensors (parameters, target critics, temperatures, Adam's states), which it
/// updates in place. The arrays are held, not copied: they must stay the learner's tensors.
#[pyclass(name = "SacUpdate", module = "masac._native")]
pub struct PySacUpdate {
    update: AnyUpdate,
    hyper: Hyper,
    actor: Vec<Py<PyArrayDyn<f32>>>,
    critic: Vec<Py<PyArrayDyn<f32>>>,
    target: Vec<Py<PyArrayDyn<f32>>>,
    log_alpha: Py<PyArrayDyn<f32>>,
    adam: [AdamArrays; 3],
}

fn slices<'py>(
    py: Python<'py>,
    what: &str,
    arrays: &'py [Py<PyArrayDyn<f32>>],
) -> Result<Vec<&'py mut [f32]>, NativeError> {
    arrays
        .iter()
        .enumerate()
        .map(|(k, a)| {
            // SAFETY: the arrays are distinct (checked at construction) and kept alive by
            // `self`; nothing else writes them during the step (the learner's own tensors)
            unsafe { a.bind(py).as_slice_mut() }.map_err(|_| {
                NativeError::Shape(format!(
                    "{what}[{k}]: expected a C-contiguous float32 array"
                ))
            })
        })
        .collect()
}

#[pymethods]
impl PySacUpdate {
    #[new]
    #[allow(clippy::too_many_arguments)]
    #[pyo3(signature = (agents, obs, act, batch, actor_hidden, critic_hidden, prior, actor, critic, target, log_alpha, actor_adam, critic_adam, alpha_adam, lr, betas, eps, tau, target_entropy, autotune_alpha, critic_layer_norm = false, kernel = None, threads = 1, operands = "bf16"))]
    fn new(
        py: Python<'_>,
        agents: usize,
        obs: usize,
        act: usize,
        batch: usize,
        actor_hidden: Vec<usize>,
        critic_hidden: Vec<usize>,
        prior: Option<PyReadonlyArrayDyn<'_, f32>>,
        actor: Vec<Py<PyArrayDyn<f32>>>,
        critic: Vec<Py<PyArrayDyn<f32>>>,
        target: Vec<Py<PyArrayDyn<f32>>>,
        log_alpha: Py<PyArrayDyn<f32>>,
        actor_adam: AdamArrays,
        critic_adam: AdamArrays,
        alpha_adam: AdamArrays,
        lr: f64,
        betas: (f64, f64),
        eps: f64,
        tau: f32,
        target_entropy: f32,
        autotune_alpha: bool,
        critic_layer_norm: bool,
        kernel: Option<&str>,
        threads: usize,
        operands: &str,
    ) -> PyResult<Self> {
        let operands = Operands::parse(operands)?;
        let prior = match prior {
            Some(p) => Some(contiguous("prior", &p)?.to_vec()),
            None => None,
        };
        let shape = SacShape {
            agents,
            obs,
            act,
            batch,
            actor_hidden,
            critic_hidden,
            critic_layer_norm,
        };
        let kernel = kernel_named("kernel", kernel)?;
        let mut update = match operands {
            Operands::Bf16 => AnyUpdate::Bf16(
                SacUpdate::with_operands(shape, prior, kernel).map_err(NativeError::from)?,
            ),
            Operands::Fp32 => AnyUpdate::Fp32(
                SacUpdate::with_operands(shape, prior, kernel).map_err(NativeError::from)?,
            ),
        };
        with_update!(&mut update, u => u.set_threads(threads))
            .map_err(|e| NativeError::Value(e.to_string()))?;
        // every array is written in place: no two may share memory
        let mut seen = std::collections::HashSet::new();
        let all = actor
            .iter()
            .chain(&critic)
            .chain(&target)
            .chain(std::iter::once(&log_alpha));
        let states = [&actor_adam, &critic_adam, &alpha_adam]
            .into_iter()
            .flat_map(|(m, v, s)| m.iter().chain(v).chain(s));
        for a in all.chain(states) {
            let ptr = a.bind(py).data() as usize;
            if !seen.insert(ptr) {
                return Err(NativeError::Value(
                    "parameters and optimiser states must be distinct arrays".into(),
                )
                .into());
            }
        }
        Ok(PySacUpdate {
            update,
            hyper: Hyper {
                lr,
                beta1: betas.0,
                beta2: betas.1,
                eps,
                tau,
                target_entropy,
                autotune_alpha,
            },
            actor,
            critic,
            target,
            log_alpha,
            adam: [actor_adam, critic_adam, alpha_adam],
        })
    }

    /// The kernel the step runs on (see `ensemble_mlp_kernel`).
    #[getter]
    fn kernel(&self) -> &'static str {
        with_update!(&self.update, u => u.kernel().name())
    }

    /// `"bf16"` or `"fp32"`: the products' operands.
    #[getter]
    fn operands(&self) -> &'static str {
        with_update!(&self.update, u => u.operands())
    }

    /// The threads the step spreads the networks' members over (the caller's and helpers of its own).
    #[getter]
    fn threads(&self) -> usize {
        with_update!(&self.update, u => u.threads())
    }

    /// Seconds the steps so far spent in the networks' passes, the Adam steps, the Polyak
    /// averaging and in all (the element-wise work between the passes is the rest), and the
    /// number of steps.
    fn times<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, pyo3::types::PyDict>> {
        let t = with_update!(&self.update, u => u.times());
        let d = pyo3::types::PyDict::new(py);
        d.set_item("passes", t.passes)?;
        d.set_item("adam", t.adam)?;
        d.set_item("polyak", t.polyak)?;
        d.set_item("total", t.total)?;
        d.set_item("steps", t.steps)?;
        Ok(d)
    }

    /// One step on a batch; returns (critic loss, actor loss, mean Q, mean temperature).
    fn step(
        &mut self,
        py: Python<'_>,
        inputs: PyReadonlyArrayDyn<'_, f32>,
        action: PyReadonlyArrayDyn<'_, f32>,
        reward: PyReadonlyArrayDyn<'_, f32>,
        discount: PyReadonlyArrayDyn<'_, f32>,
        noise: PyReadonlyArrayDyn<'_, f32>,
    ) -> PyResult<(f64, f64, f64, f64)> {
        let batch = Batch {
            inputs: contiguous("inputs", &inputs)?,
            action: contiguous("action", &action)?,
            reward: contiguous("reward", &reward)?,
            discount: contiguous("discount", &discount)?,
            noise: contiguous("noise", &noise)?,
        };
        let slots = |k: usize, what: &str| -> Result<AdamSlots<'_>, NativeError> {
            let (m, v, s) = &self.adam[k];
            Ok(AdamSlots {
                exp_avg: slices(py, &format!("{what}.exp_avg"), m)?,
                exp_avg_sq: slices(py, &format!("{what}.exp_avg_sq"), v)?,
                step: slices(py, &format!("{what}.step"), s)?,
            })
        };
        let mut params = Params {
            actor: slices(py, "actor", &self.actor)?,
            critic: slices(py, "critic", &self.critic)?,
            target: slices(py, "target", &self.target)?,
            // SAFETY: as in `slices`
            log_alpha: unsafe { self.log_alpha.bind(py).as_slice_mut() }.map_err(|_| {
                NativeError::Shape("log_alpha: expected a C-contiguous float32 array".into())
            })?,
            actor_adam: slots(0, "actor_adam")?,
            critic_adam: slots(1, "critic_adam")?,
            alpha_adam: slots(2, "alpha_adam")?,
        };
        let (update, hyper) = (&mut self.update, self.hyper);
        let stats = enter_native(py, || {
            with_update!(update, u => u.step(&mut params, &batch, &hyper))
                .map_err(NativeError::from)
        })?;
        Ok((
            stats.critic_loss,
            stats.actor_loss,
            stats.q_mean,
            stats.alpha_mean,
        ))
    }
}
