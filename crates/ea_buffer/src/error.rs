//! The errors of the buffer. Every variant names the argument or field concerned.

use thiserror::Error;

/// Everything that can go wrong with a buffer operation. Nothing is stored when an `add` fails.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum BufferError {
    /// An input array has the wrong length / shape.
    #[error("{field}: expected shape {expected}, got {got}")]
    Shape {
        field: &'static str,
        expected: String,
        got: String,
    },
    /// An input value is NaN or infinite (or too large for float32).
    #[error(
        "{field}: non-finite value at row {row}, element {element} ({value}); nothing was stored"
    )]
    NonFinite {
        field: &'static str,
        row: usize,
        element: usize,
        value: f64,
    },
    /// A constructor argument or option is out of range.
    #[error("{what}: {message}")]
    InvalidValue { what: &'static str, message: String },
    /// The buffer holds fewer rows than a request needs.
    #[error("cannot sample {requested} {}rows: the buffer holds {available}{}", kind(what), if *available == 0 { "" } else { " (sampling without replacement)" })]
    Empty {
        what: &'static str,
        requested: usize,
        available: usize,
    },
    /// An operation that the buffer's state does not allow (e.g. starting the assembler twice).
    #[error("{0}")]
    State(String),
    /// A saved file that is truncated, corrupted, or not a buffer file.
    #[error("{path}: {message}")]
    Corrupt { path: String, message: String },
    /// Reading or writing a file failed.
    #[error("{path}: {message}")]
    Io { path: String, message: String },
}

fn kind(what: &str) -> String {
    if what.is_empty() {
        String::new()
    } else {
        format!("{what} ")
    }
}

impl BufferError {
    pub(crate) fn invalid(what: &'static str, message: impl Into<String>) -> Self {
        Self::InvalidValue {
            what,
            message: message.into(),
        }
    }
}

/// Result of buffer operations.
pub type Result<T> = std::result::Result<T, BufferError>;
