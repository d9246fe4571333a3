//! Errors across the boundary, converted in one place.
//!
//! The Python exception classes live in `masac/errors.py` (so that a `ShapeError` can be both a
//! `MasacError` and a `ValueError`); this module maps every Rust error variant to one of them by
//! name, and [`enter_native`] runs long calls with the GIL released, turning Rust errors and
//! (should one ever happen) panics into those exceptions.

use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::PyType;

/// Every error the bindings can raise, by the class of `masac.errors` it maps to.
#[derive(Debug)]
pub enum NativeError {
    Sim(agile_eye_sim::SimError),
    /// An error of the robot interface (`parallel_robot`), whatever the robot.
    Robot(parallel_robot::RobotError),
    /// A replay-buffer error (`masac.buffer`).
    Buffer(ea_buffer::BufferError),
    Task(tracking_task::TaskError),
    /// A wrong-shaped array (raised by the bindings' own checks).
    Shape(String),
    /// An invalid option or value.
    Value(String),
    /// A panic inside Rust: a bug, reported rather than crashing the interpreter.
    Internal(String),
    /// An error that is already a Python exception.
    Python(PyErr),
}

impl From<agile_eye_sim::SimError> for NativeError {
    fn from(e: agile_eye_sim::SimError) -> Self {
        Self::Sim(e)
    }
}
impl From<parallel_robot::RobotError> for NativeError {
    fn from(e: parallel_robot::RobotError) -> Self {
        Self::Robot(e)
    }
}
impl From<tracking_task::TaskError> for NativeError {
    fn from(e: tracking_task::TaskError) -> Self {
        Self::Task(e)
    }
}
impl From<ea_buffer::BufferError> for NativeError {
    fn from(e: ea_buffer::BufferError) -> Self {
        Self::Buffer(e)
    }
}
impl From<PyErr> for NativeError {
    fn from(e: PyErr) -> Self {
        Self::Python(e)
    }
}

/// The Python class name of `masac.errors` for an error, and its message.
fn class_and_message(e: &NativeError) -> (&'static str, String) {
    use agile_eye_sim::SimError as S;
    match e {
        NativeError::Sim(s) => {
            let class = match s {
                S::Shape { .. } => "ShapeError",
                S::NonFinite { .. } => "NonFiniteError",
                S::NotARotation { .. } => "NotARotationError",
                S::Singular { .. } => "SingularityError",
                S::InvalidValue { .. } => "InvalidValueError",
                S::Config { .. } => "ConfigError",
                S::Io { .. } => "MasacIOError",
            };
            (class, s.to_string())
        }
        NativeError::Robot(r) => {
            use parallel_robot::RobotError as R;
            let class = match r {
                R::Shape { .. } => "ShapeError",
                R::NonFinite { .. } => "NonFiniteError",
                R::NotARotation { .. } => "NotARotationError",
                R::Singular { .. } => "SingularityError",
                R::Unreachable { .. } | R::InvalidValue { .. } => "InvalidValueError",
                R::Config { .. } => "ConfigError",
                R::Io { .. } => "MasacIOError",
            };
            (class, r.to_string())
        }
        NativeError::Task(t) => ("InvalidValueError", t.to_string()),
        NativeError::Buffer(b) => {
            use ea_buffer::BufferError as B;
            let class = match b {
                B::Shape { .. } => "ShapeError",
                B::NonFinite { .. } => "NonFiniteError",
                B::InvalidValue { .. } => "InvalidValueError",
                B::Empty { .. } => "EmptyBufferError",
                B::State(_) => "BufferError",
                B::Corrupt { .. } => "CorruptFileError",
                B::Io { .. } => "MasacIOError",
            };
            (class, b.to_string())
        }
        NativeError::Shape(m) => ("ShapeError", m.clone()),
        NativeError::Value(m) => ("InvalidValueError", m.clone()),
        NativeError::Internal(m) => ("InternalError", m.clone()),
        NativeError::Python(_) => unreachable!("handled by the caller"),
    }
}

static ERRORS_MODULE: PyOnceLock<Py<PyModule>> = PyOnceLock::new();

impl From<NativeError> for PyErr {
    fn from(e: NativeError) -> PyErr {
        if let NativeError::Python(err) = e {
            return err;
        }
        let (class, msg) = class_and_message(&e);
        Python::attach(|py| {
            let module =
                ERRORS_MODULE.get_or_try_init(py, || py.import("masac.errors").map(|m| m.unbind()));
            let cls = module.and_then(|m| {
                m.bind(py)
                    .getattr(class)
                    .and_then(|c| c.cast_into::<PyType>().map_err(PyErr::from))
            });
            match cls {
                Ok(cls) => PyErr::from_type(cls, msg),
                // The package is broken if its error module is missing: say so, with the message.
                Err(_) => pyo3::exceptions::PyRuntimeError::new_err(format!("{class}: {msg}")),
            }
        })
    }
}

/// Result type of binding functions.
pub type NativeResult<T> = Result<T, NativeError>;

/// Runs `f` with the GIL released, converting a panic into `masac.errors.InternalError`.
pub fn enter_native<T, F>(py: Python<'_>, f: F) -> PyResult<T>
where
    F: FnOnce() -> NativeResult<T> + Send,
    T: Send,
{
    let out = py.detach(|| {
        std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)).unwrap_or_else(|p| {
            let msg = p
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| p.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".to_string());
            Err(NativeError::Internal(format!(
                "internal error in masac's Rust core (please report): {msg}"
            )))
        })
    });
    out.map_err(PyErr::from)
}

/// Splits an array shape into its leading (batch) part, checking that it ends in `trailing`.
pub fn leading_shape(arg: &str, shape: &[usize], trailing: &[usize]) -> NativeResult<Vec<usize>> {
    let k = trailing.len();
    if shape.len() < k || &shape[shape.len() - k..] != trailing {
        let t: Vec<String> = trailing.iter().map(|d| d.to_string()).collect();
        return Err(NativeError::Shape(format!(
            "{arg}: expected shape (..., {}), got {:?}",
            t.join(", "),
            shape
        )));
    }
    Ok(shape[..shape.len() - k].to_vec())
}
