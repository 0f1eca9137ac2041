//! The one error type of the kinematics core.

use thiserror::Error;

/// Everything that can go wrong in `ikmo-kin`. Every variant names the argument at fault,
/// so the Python binding can turn it into a `ValueError` a user can act on.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum KinError {
    /// An array has the wrong rank or size.
    #[error("{arg}: expected {expected}, got {got}")]
    Shape {
        /// Argument name.
        arg: &'static str,
        /// What was expected, in words.
        expected: String,
        /// What was given, in words.
        got: String,
    },
    /// Two arguments disagree on a shared dimension.
    #[error("{arg}: shape {got:?} does not match {other} shape {expected:?}")]
    Mismatch {
        /// Argument name.
        arg: &'static str,
        /// Shape given.
        got: Vec<usize>,
        /// Name of the argument it must match.
        other: &'static str,
        /// Shape it must match.
        expected: Vec<usize>,
    },
    /// A value used by the computation is NaN or infinite.
    #[error("{arg}: non-finite value {value} at index {index:?}")]
    NonFinite {
        /// Argument name.
        arg: &'static str,
        /// Multi-index of the first bad value.
        index: Vec<usize>,
        /// The value.
        value: f64,
    },
    /// A sequence is too short for the operation.
    #[error("{arg}: needs at least {min} frames, got {got}")]
    TooShort {
        /// Argument name.
        arg: &'static str,
        /// Minimum frame count.
        min: usize,
        /// Frames given.
        got: usize,
    },
    /// A skeleton name that ikmo does not know.
    #[error("unknown skeleton {0:?}: expected \"humanml3d\" or \"kit\"")]
    UnknownSkeleton(String),
    /// The input is geometrically degenerate (for example coincident joints).
    #[error("{arg}: {reason}")]
    Degenerate {
        /// Argument name.
        arg: &'static str,
        /// What is degenerate.
        reason: String,
    },
}

/// Result alias of the crate.
pub type Result<T> = std::result::Result<T, KinError>;

/// Fails unless `shape == expected`, naming both arguments.
pub(crate) fn check_same(
    arg: &'static str,
    got: &[usize],
    other: &'static str,
    expected: &[usize],
) -> Result<()> {
    if got == expected {
        Ok(())
    } else {
        Err(KinError::Mismatch {
            arg,
            got: got.to_vec(),
            other,
            expected: expected.to_vec(),
        })
    }
}
