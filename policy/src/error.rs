//! The error type of the policy library.
//!
//! Every fallible entry point returns [`PolicyError`]. Variants carry the
//! offending field and value so that the layers above (CLI, gRPC service) can
//! report *what* was wrong without parsing strings.

use thiserror::Error;

/// Everything that can go wrong when building, fitting or running a policy.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum PolicyError {
    /// A scalar parameter is non-finite or out of its documented range.
    #[error("invalid parameter `{name}` = {value}: {reason}")]
    InvalidParameter {
        /// Parameter name as documented (e.g. `mu`, `dt`, `lambda`).
        name: &'static str,
        /// The rejected value.
        value: f64,
        /// Human-readable constraint that was violated.
        reason: &'static str,
    },
    /// A sample of a demonstration is NaN or infinite.
    #[error("non-finite value {value} at row {row}, column `{column}`")]
    NonFinite {
        /// Zero-based sample index.
        row: usize,
        /// Column name (`t` or a DOF name).
        column: String,
        /// The offending value.
        value: f64,
    },
    /// Sample times do not strictly increase.
    #[error("time does not strictly increase at row {row}: t = {t} after {previous}")]
    NonIncreasingTime {
        /// Zero-based index of the sample whose time is not larger than its predecessor's.
        row: usize,
        /// Time of that row, seconds.
        t: f64,
        /// Time of the previous row, seconds.
        previous: f64,
    },
    /// A sample row has the wrong number of values.
    #[error("row {row} has {found} values, expected {expected}")]
    RaggedRow {
        /// Zero-based sample index.
        row: usize,
        /// Number of DOF values expected (one per DOF).
        expected: usize,
        /// Number found.
        found: usize,
    },
    /// Two collections that must agree in size do not.
    #[error("dimension mismatch for {what}: expected {expected}, found {found}")]
    DimensionMismatch {
        /// What was being compared (e.g. `measured positions`).
        what: &'static str,
        /// Expected length.
        expected: usize,
        /// Actual length.
        found: usize,
    },
    /// The demonstration is too short for what was asked.
    #[error("demonstration too short: {reason}")]
    TooShort {
        /// Why (e.g. "1.2 s covers 0.6 periods of 0.5 Hz; at least one full period is needed").
        reason: String,
    },
    /// No dominant rhythm could be found in the data.
    #[error("could not extract a base frequency: {reason}")]
    Aperiodic {
        /// What the estimator saw.
        reason: String,
    },
    /// The least-squares problem could not be solved (degenerate features).
    #[error("fit failed: {reason}")]
    Singular {
        /// Detail from the solver.
        reason: String,
    },
    /// The caller cancelled a long operation through its progress callback.
    #[error("cancelled")]
    Cancelled,
    /// A serialized pattern could not be read.
    #[error("invalid pattern: {reason}")]
    InvalidPattern {
        /// What was wrong (parse error, unsupported format version, inconsistent sizes).
        reason: String,
    },
}

/// Shorthand for results of this crate.
pub type Result<T, E = PolicyError> = std::result::Result<T, E>;

/// Checks that `value` is finite and inside `[min, max]`.
pub(crate) fn check_range(name: &'static str, value: f64, min: f64, max: f64) -> Result<f64> {
    if !value.is_finite() {
        return Err(PolicyError::InvalidParameter {
            name,
            value,
            reason: "must be finite",
        });
    }
    if value < min || value > max {
        return Err(PolicyError::InvalidParameter {
            name,
            value,
            reason: range_reason(min, max),
        });
    }
    Ok(value)
}

/// Checks that `value` is finite and strictly positive.
pub(crate) fn check_positive(name: &'static str, value: f64) -> Result<f64> {
    if !value.is_finite() || value <= 0.0 {
        return Err(PolicyError::InvalidParameter {
            name,
            value,
            reason: "must be finite and > 0",
        });
    }
    Ok(value)
}

/// Checks that `value` is finite and not negative.
pub(crate) fn check_non_negative(name: &'static str, value: f64) -> Result<f64> {
    if !value.is_finite() || value < 0.0 {
        return Err(PolicyError::InvalidParameter {
            name,
            value,
            reason: "must be finite and >= 0",
        });
    }
    Ok(value)
}

fn range_reason(min: f64, max: f64) -> &'static str {
    // The reasons are static strings so that the error stays allocation-free;
    // the handful of ranges used in the crate are listed here.
    match (min, max) {
        (0.0, 1.0) => "must lie in [0, 1]",
        (1e-4, 0.02) => "must lie in [0.1 ms, 20 ms]",
        _ => "out of range",
    }
}

/// Checks that a slice has the `expected` length.
pub(crate) fn check_len(what: &'static str, expected: usize, found: usize) -> Result<()> {
    if expected != found {
        return Err(PolicyError::DimensionMismatch {
            what,
            expected,
            found,
        });
    }
    Ok(())
}

/// Checks that every value of `v` is finite.
pub(crate) fn check_finite_slice(name: &'static str, v: &[f64]) -> Result<()> {
    match v.iter().find(|x| !x.is_finite()) {
        Some(&value) => Err(PolicyError::InvalidParameter {
            name,
            value,
            reason: "must be finite",
        }),
        None => Ok(()),
    }
}

/// Checks that a scale factor is finite and in `(0, 100]`.
pub(crate) fn check_scale(name: &'static str, v: f64) -> Result<f64> {
    if !v.is_finite() || v <= 0.0 || v > 100.0 {
        return Err(PolicyError::InvalidParameter {
            name,
            value: v,
            reason: "must lie in (0, 100]",
        });
    }
    Ok(v)
}
