//! The one error type of the simulator crate.
//!
//! Every variant names the argument (or robot-file key) it is about, so that the Python
//! bindings can raise an exception whose message tells the user what to fix. The bindings map
//! each variant to one class of the `masac.errors` tree.

use thiserror::Error;

/// Errors of kinematics, robot description and simulation.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum SimError {
    /// An array has the wrong shape.
    #[error("{arg}: expected shape {expected}, got {got}")]
    Shape {
        arg: String,
        expected: String,
        got: String,
    },
    /// An input holds NaN or infinity.
    #[error("{arg}: non-finite value (NaN or inf) at flat index {index}")]
    NonFinite { arg: String, index: usize },
    /// A matrix that must be a rotation is not one within tolerance.
    #[error("{arg}: item {index} is not a rotation matrix (|R^T R - I| or det deviates by {deviation:.3e} > {tolerance:.1e})")]
    NotARotation {
        arg: String,
        index: usize,
        deviation: f64,
        tolerance: f64,
    },
    /// An orientation on (or numerically at) a singular curve of the robot.
    #[error(
        "{arg}: item {index} is singular (|det A| = {det:.3e}); the Jacobian is undefined there"
    )]
    Singular { arg: String, index: usize, det: f64 },
    /// A value outside its allowed range, or an invalid option.
    #[error("{arg}: {msg}")]
    InvalidValue { arg: String, msg: String },
    /// A robot file or configuration problem (missing key, unknown key, bad value).
    #[error("robot description: key {key:?}: {msg}")]
    Config { key: String, msg: String },
    /// A file could not be read.
    #[error("{path}: {msg}")]
    Io { path: String, msg: String },
}

/// Shorthand for results of this crate.
pub type SimResult<T> = Result<T, SimError>;

impl SimError {
    pub(crate) fn invalid(arg: impl Into<String>, msg: impl Into<String>) -> Self {
        Self::InvalidValue {
            arg: arg.into(),
            msg: msg.into(),
        }
    }
}

/// Checks that every value of `values` is finite; names `arg` and the first bad index.
pub fn check_finite(arg: &str, values: &[f64]) -> SimResult<()> {
    match values.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(index) => Err(SimError::NonFinite {
            arg: arg.to_string(),
            index,
        }),
    }
}

/// Checks that `values` holds a whole number of items of `item` values each.
pub fn check_items(arg: &str, values: &[f64], item: usize, item_shape: &str) -> SimResult<usize> {
    if !values.len().is_multiple_of(item) {
        return Err(SimError::Shape {
            arg: arg.to_string(),
            expected: format!("(..., {item_shape})"),
            got: format!("{} values", values.len()),
        });
    }
    Ok(values.len() / item)
}
