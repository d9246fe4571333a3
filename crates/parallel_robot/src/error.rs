//! The one error type of the robot interface.
//!
//! Every robot crate that implements the interface returns these errors from the interface's
//! methods, so that the layers above it (the bindings, the environments) handle one error type
//! whatever the robot. Like the Agile Eye's `SimError`, every variant names the argument or the
//! robot-file key it is about, so that a user reads what to fix.

use thiserror::Error;

/// Errors of a robot's description, kinematics, dynamics and simulation.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum RobotError {
    /// An array has the wrong length or shape.
    #[error("{arg}: expected shape {expected}, got {got}")]
    Shape {
        arg: String,
        expected: String,
        got: String,
    },
    /// An input holds NaN or infinity.
    #[error("{arg}: non-finite value (NaN or inf) at flat index {index}")]
    NonFinite { arg: String, index: usize },
    /// A configuration on (or numerically at) a singularity of the robot, where the quantity
    /// asked for is undefined. `measure` is the robot's singularity measure there.
    #[error("{arg}: item {index} is singular (singularity measure {measure:.3e})")]
    Singular {
        arg: String,
        index: usize,
        measure: f64,
    },
    /// A matrix that must be a rotation and is not one within `tolerance` (the largest entry
    /// of `R^T R - I`, or `|det R - 1|`). `index` is the item's in the array given.
    #[error("{arg}: item {index} is not a rotation matrix (deviation {deviation:.3e} > {tolerance:.1e})")]
    NotARotation {
        arg: String,
        index: usize,
        deviation: f64,
        tolerance: f64,
    },
    /// A pose the robot cannot reach (inverse kinematics has no real solution).
    #[error("{arg}: item {index} is outside the reachable workspace: {msg}")]
    Unreachable {
        arg: String,
        index: usize,
        msg: String,
    },
    /// A value outside its allowed range, or an invalid option.
    #[error("{arg}: {msg}")]
    InvalidValue { arg: String, msg: String },
    /// A robot-file problem (missing key, unknown key, bad value), named as `section.key`.
    #[error("robot description: key {key:?}: {msg}")]
    Config { key: String, msg: String },
    /// A file could not be read.
    #[error("{path}: {msg}")]
    Io { path: String, msg: String },
}

/// Shorthand for results of the robot interface.
pub type RobotResult<T> = Result<T, RobotError>;

impl RobotError {
    /// An [`RobotError::InvalidValue`] naming `arg`.
    /// The error with the item it is about set to `index`, where it names one: a check of one
    /// item ([`crate::TaskSpace::from_flat`]) reports item 0, and a caller reading an array of
    /// them says which.
    pub fn at_item(self, index: usize) -> Self {
        match self {
            Self::NotARotation {
                arg,
                deviation,
                tolerance,
                ..
            } => Self::NotARotation {
                arg,
                index,
                deviation,
                tolerance,
            },
            Self::Singular { arg, measure, .. } => Self::Singular {
                arg,
                index,
                measure,
            },
            Self::Unreachable { arg, msg, .. } => Self::Unreachable { arg, index, msg },
            other => other,
        }
    }

    pub fn invalid(arg: impl Into<String>, msg: impl Into<String>) -> Self {
        Self::InvalidValue {
            arg: arg.into(),
            msg: msg.into(),
        }
    }
}

/// Checks that every value of `values` is finite; names `arg` and the first bad index.
pub fn check_finite(arg: &str, values: &[f64]) -> RobotResult<()> {
    match values.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(index) => Err(RobotError::NonFinite {
            arg: arg.to_string(),
            index,
        }),
    }
}

/// Checks that `values` holds exactly `len` finite values (one item of a robot's coordinates).
pub fn check_len(arg: &str, values: &[f64], len: usize) -> RobotResult<()> {
    if values.len() != len {
        return Err(RobotError::Shape {
            arg: arg.to_string(),
            expected: format!("({len},)"),
            got: format!("{} values", values.len()),
        });
    }
    check_finite(arg, values)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn checks_name_the_argument_and_the_index() {
        assert_eq!(
            check_len("q", &[0.0, f64::NAN, 1.0], 3),
            Err(RobotError::NonFinite {
                arg: "q".into(),
                index: 1
            })
        );
        match check_len("tau", &[0.0; 2], 3) {
            Err(RobotError::Shape { arg, expected, .. }) => {
                assert_eq!((arg.as_str(), expected.as_str()), ("tau", "(3,)"))
            }
            other => panic!("{other:?}"),
        }
        assert!(check_len("q", &[0.0; 3], 3).is_ok());
    }
}
