//! The task's reward and metric (`tracking_task`), for Python callers such as evaluations.

use crate::errors::NativeError;
use numpy::{IntoPyArray, PyArrayDyn, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;
use tracking_task::{RewardFn, RewardKind};

/// Per-agent rewards (...,) of achieved vs reference (..., dim) with the task's reward function.
#[pyfunction]
#[pyo3(signature = (achieved, reference, kind = "l1", scale = 1.0))]
pub fn reward<'py>(
    py: Python<'py>,
    achieved: PyReadonlyArrayDyn<'py, f64>,
    reference: PyReadonlyArrayDyn<'py, f64>,
    kind: &str,
    scale: f64,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let f = RewardFn::new(RewardKind::parse(kind).map_err(NativeError::from)?, scale)
        .map_err(NativeError::from)?;
    let shape = achieved.shape().to_vec();
    if shape.is_empty() {
        return Err(NativeError::Shape("achieved: expected at least 1 dimension".into()).into());
    }
    if reference.shape() != shape.as_slice() {
        return Err(NativeError::Shape(format!(
            "reference: expected shape {:?} to match achieved, got {:?}",
            shape,
            reference.shape()
        ))
        .into());
    }
    let dim = *shape.last().unwrap();
    let a = achieved.as_slice().map_err(PyErr::from)?;
    let r = reference.as_slice().map_err(PyErr::from)?;
    let mut out = vec![0.0; a.len().checked_div(dim).unwrap_or(0)];
    f.rewards_into(a, r, dim, &mut out)
        .map_err(NativeError::from)?;
    out.into_pyarray(py)
        .reshape(shape[..shape.len() - 1].to_vec())
}

/// Per-joint RMSE (joints,) between achieved and reference of shape (steps, joints).
#[pyfunction]
pub fn rmse_per_joint<'py>(
    py: Python<'py>,
    achieved: PyReadonlyArrayDyn<'py, f64>,
    reference: PyReadonlyArrayDyn<'py, f64>,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    if achieved.ndim() != 2 {
        return Err(NativeError::Shape(format!(
            "achieved: expected shape (steps, joints), got {:?}",
            achieved.shape()
        ))
        .into());
    }
    if reference.shape() != achieved.shape() {
        return Err(NativeError::Shape(format!(
            "reference: expected shape {:?} to match achieved, got {:?}",
            achieved.shape(),
            reference.shape()
        ))
        .into());
    }
    let joints = achieved.shape()[1];
    let e = tracking_task::rmse_per_joint(
        achieved.as_slice().map_err(PyErr::from)?,
        reference.as_slice().map_err(PyErr::from)?,
        joints,
    )
    .map_err(NativeError::from)?;
    e.into_pyarray(py).reshape(vec![joints])
}
