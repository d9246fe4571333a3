//! The learners' fused network passes (`ensemble_mlp`) for `masac.agents.native_mlp`.

use crate::errors::{enter_native, NativeError};
use ensemble_mlp::{Keep, Kernel, MlpShape, ParamGrads, Workspace};
use numpy::{PyReadonlyArrayDyn, PyReadwriteArrayDyn};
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

/// The kernel the fused passes run on here: `"amx"` (Intel AMX tiles) or `"portable"`.
#[pyfunction]
pub fn ensemble_mlp_kernel() -> &'static str {
    Kernel::detect().name()
}

/// The buffers of an ensemble MLP's fused passes at one shape (members, batch, layer widths),
/// and the passes themselves; see the `ensemble_mlp` crate for the arithmetic and layouts.
#[pyclass(name = "EnsembleMlpWorkspace", module = "masac._native")]
pub struct PyEnsembleMlp {
    ws: Workspace,
}

#[pymethods]
impl PyEnsembleMlp {
    #[new]
    #[pyo3(signature = (members, batch, dims, kernel = None))]
    fn new(members: usize, batch: usize, dims: Vec<usize>, kernel: Option<&str>) -> PyResult<Self> {
        let kernel = match kernel {
            None => Kernel::detect(),
            Some("portable") => Kernel::Portable,
            Some("amx") if Kernel::detect() == Kernel::Amx => Kernel::Amx,
            Some("amx") => {
                return Err(NativeError::Value(
                    "kernel: 'amx' asked for, but this CPU or OS offers no AMX tiles".into(),
                )
                .into())
            }
            Some(other) => {
                return Err(NativeError::Value(format!(
                    "kernel: expected 'amx' or 'portable', got {other:?}"
                ))
                .into())
            }
        };
        let shape = MlpShape::new(members, batch, dims).map_err(NativeError::from)?;
        Ok(PyEnsembleMlp {
            ws: Workspace::new(shape, kernel),
        })
    }

    /// `"amx"` or `"portable"`.
    #[getter]
    fn kernel(&self) -> &'static str {
        self.ws.kernel().name()
    }

    /// (members, batch, dims)
    #[getter]
    fn shape(&self) -> (usize, usize, Vec<usize>) {
        let s = self.ws.shape();
        (s.members, s.batch, s.dims.clone())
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
        enter_native(py, || {
            ws.forward(
                x,
                inputs,
                &w,
                &b,
                out,
                Keep {
                    param_grad,
                    input_grad,
                },
            )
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
            ws.backward(d_out, gx, grads).map_err(NativeError::from)
        })
    }
}
