//! The service layer's error and its one mapping to `tonic::Status`.

use motion_policy::PolicyError;
use thiserror::Error;
use tonic::{Code, Status};

use crate::storage::StorageError;

/// Everything a request can fail with.
#[derive(Debug, Error)]
pub enum ServiceError {
    /// A request field is missing, malformed or out of range.
    #[error("invalid `{field}`: {reason}")]
    InvalidArgument {
        /// Field path, e.g. `header.dof_names`.
        field: String,
        /// What is wrong.
        reason: String,
    },
    /// The named object does not exist.
    #[error("{kind} `{name}` not found")]
    NotFound {
        /// `demonstration`, `pattern`, `session` or `robot`.
        kind: &'static str,
        /// Its name.
        name: String,
    },
    /// The named object exists already.
    #[error("{kind} `{name}` already exists")]
    AlreadyExists {
        /// `demonstration`.
        kind: &'static str,
        /// Its name.
        name: String,
    },
    /// The request is valid but the current state forbids it (e.g. a
    /// modulation that would drive a joint past its limits).
    #[error("{0}")]
    FailedPrecondition(String),
    /// A configured limit was hit.
    #[error("limit exceeded: {0}")]
    ResourceExhausted(String),
    /// The math rejected the data or parameters.
    #[error(transparent)]
    Policy(#[from] PolicyError),
    /// The database failed.
    #[error(transparent)]
    Storage(#[from] StorageError),
    /// The work was cancelled (client left, server shutting down).
    #[error("cancelled")]
    Cancelled,
    /// A bug or an unexpected failure (detail logged, not sent).
    #[error("internal error: {0}")]
    Internal(String),
}

impl ServiceError {
    /// Shorthand for [`ServiceError::InvalidArgument`].
    pub fn invalid(field: impl Into<String>, reason: impl Into<String>) -> Self {
        Self::InvalidArgument {
            field: field.into(),
            reason: reason.into(),
        }
    }
}

fn policy_code(e: &PolicyError) -> Code {
    match e {
        PolicyError::InvalidParameter { .. }
        | PolicyError::NonFinite { .. }
        | PolicyError::NonIncreasingTime { .. }
        | PolicyError::RaggedRow { .. }
        | PolicyError::DimensionMismatch { .. }
        | PolicyError::TooShort { .. }
        | PolicyError::Aperiodic { .. }
        | PolicyError::InvalidPattern { .. } => Code::InvalidArgument,
        PolicyError::Singular { .. } => Code::FailedPrecondition,
        PolicyError::Cancelled => Code::Cancelled,
    }
}

impl From<ServiceError> for Status {
    fn from(e: ServiceError) -> Self {
        match &e {
            ServiceError::InvalidArgument { .. } => Status::invalid_argument(e.to_string()),
            ServiceError::NotFound { .. } => Status::not_found(e.to_string()),
            ServiceError::AlreadyExists { .. } => Status::already_exists(e.to_string()),
            ServiceError::ResourceExhausted(_) => Status::resource_exhausted(e.to_string()),
            ServiceError::FailedPrecondition(_) => Status::failed_precondition(e.to_string()),
            ServiceError::Policy(p) => Status::new(policy_code(p), p.to_string()),
            ServiceError::Cancelled => Status::cancelled("cancelled"),
            ServiceError::Storage(s) => {
                tracing::error!(error = %s, "storage failure");
                Status::internal("storage failure (see the server log)")
            }
            ServiceError::Internal(detail) => {
                tracing::error!(%detail, "internal error");
                Status::internal("internal error (see the server log)")
            }
        }
    }
}

/// Result of a service operation.
pub type ServiceResult<T> = Result<T, ServiceError>;
