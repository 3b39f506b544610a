//! The service layer's error and its one mapping to `tonic::Status`.

use motion_engine::EngineError;
use motion_policy::PolicyError;
use motion_sim::SimError;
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
        /// `demonstration`, `pattern`, `session`, `robot`, `token`, `group`.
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
    /// The RT engine refused a session or could not run it.
    #[error(transparent)]
    Engine(#[from] EngineError),
    /// The simulator cannot build or run a robot model.
    #[error("simulator: {0}")]
    Sim(#[from] SimError),
    /// No valid credentials (missing, malformed, unknown, revoked or
    /// expired token).
    #[error("{0}")]
    Unauthenticated(String),
    /// Valid credentials without the role or robot the call needs.
    #[error("{0}")]
    PermissionDenied(String),
    /// The work was cancelled (client left, server shutting down).
    #[error("cancelled")]
    Cancelled,
    /// A client stream stalled past its idle timeout and was ended.
    #[error("{0}")]
    IdleTimeout(String),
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

fn engine_code(e: &EngineError) -> Code {
    match e {
        // A session config the service built is wrong: a bug.
        EngineError::InvalidConfig(_) => Code::Internal,
        EngineError::QueueFull => Code::Unavailable,
        EngineError::Ended => Code::FailedPrecondition,
        EngineError::Spawn(_) => Code::ResourceExhausted,
        // A stored recording that cannot be read back.
        EngineError::BadRecord(_) => Code::DataLoss,
    }
}

fn sim_code(e: &SimError) -> Code {
    match e {
        SimError::Parse(_) | SimError::Model(_) | SimError::Value { .. } => Code::InvalidArgument,
        SimError::TooLarge { .. } => Code::ResourceExhausted,
        SimError::Unstable { .. } => Code::FailedPrecondition,
        SimError::Options(_) => Code::Internal,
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
            ServiceError::Engine(en) => match engine_code(en) {
                Code::Internal => {
                    tracing::error!(error = %en, "engine refused a session configuration");
                    Status::internal("internal error (see the server log)")
                }
                code => Status::new(code, e.to_string()),
            },
            ServiceError::Sim(sim) => match sim_code(sim) {
                Code::Internal => {
                    tracing::error!(error = %sim, "simulator options");
                    Status::internal("internal error (see the server log)")
                }
                code => Status::new(code, e.to_string()),
            },
            ServiceError::Unauthenticated(_) => Status::unauthenticated(e.to_string()),
            ServiceError::PermissionDenied(_) => Status::permission_denied(e.to_string()),
            ServiceError::Cancelled => Status::cancelled("cancelled"),
            ServiceError::IdleTimeout(_) => Status::deadline_exceeded(e.to_string()),
            ServiceError::Storage(s) if s.is_full() => {
                tracing::warn!(error = %s, "database full: a write was refused");
                Status::resource_exhausted(
                    "the database is full (its --database-max-mb limit or the disk): nothing was stored; delete demonstrations or patterns, or give it more room",
                )
            }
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
