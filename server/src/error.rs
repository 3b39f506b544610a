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
    /// Another daemon of the fleet serves the robot or session: the
    /// client should ask it (its address also goes in the
    /// `motion-served-by` trailer).
    #[error("{what} is served by daemon `{daemon}` at {address}{note}; send the request there")]
    ServedElsewhere {
        /// What was asked for (`robot `arm``, `session `s3``).
        what: String,
        /// The serving daemon's id.
        daemon: String,
        /// Its gRPC address.
        address: String,
        /// More to say (e.g. that groups stay within one daemon), with
        /// its leading separator; empty for nothing.
        note: &'static str,
    },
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
    /// What a failed client stream means, the one rule of every streaming
    /// handler: a message that did not decode (INVALID_ARGUMENT from
    /// `motion_proto::codec`) is the client's mistake, a message past the
    /// size limit (OUT_OF_RANGE from tonic) a limit hit; anything else is
    /// the client or its connection gone. (Uploads answered CANCELLED to a
    /// malformed chunk, found by `tests/fuzz_rpc.rs`.)
    pub fn stream(status: &Status) -> Self {
        match status.code() {
            Code::InvalidArgument => Self::invalid("stream", status.message()),
            Code::OutOfRange | Code::ResourceExhausted => {
                Self::ResourceExhausted(status.message().to_owned())
            }
            _ => Self::Cancelled,
        }
    }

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

/// Longest status message sent, bytes. A message is a header of the
/// response: one that echoed a 70 kB request field broke the client's
/// HTTP/2 connection (over its 16 KiB header limit), failing every other
/// call on it (found by `tests/fuzz_rpc.rs`).
pub const MAX_STATUS_MESSAGE: usize = 1024;

/// `status` with its message cut to [`MAX_STATUS_MESSAGE`] bytes (at a
/// character boundary, marked as cut).
fn bounded(status: Status) -> Status {
    let m = status.message();
    if m.len() <= MAX_STATUS_MESSAGE {
        return status;
    }
    let mut end = MAX_STATUS_MESSAGE;
    while !m.is_char_boundary(end) {
        end -= 1;
    }
    // (The metadata, e.g. `motion-served-by`, is kept.)
    Status::with_metadata(
        status.code(),
        format!("{}... ({} bytes, cut)", &m[..end], m.len()),
        status.metadata().clone(),
    )
}

impl From<ServiceError> for Status {
    fn from(e: ServiceError) -> Self {
        bounded(status_of(e))
    }
}

/// The one mapping (its messages bounded by [`bounded`]).
fn status_of(e: ServiceError) -> Status {
    match &e {
        ServiceError::InvalidArgument { .. } => Status::invalid_argument(e.to_string()),
        ServiceError::NotFound { .. } => Status::not_found(e.to_string()),
        ServiceError::AlreadyExists { .. } => Status::already_exists(e.to_string()),
        ServiceError::ResourceExhausted(_) => Status::resource_exhausted(e.to_string()),
        ServiceError::FailedPrecondition(_) => Status::failed_precondition(e.to_string()),
        ServiceError::ServedElsewhere {
            daemon, address, ..
        } => {
            let mut status = Status::failed_precondition(e.to_string());
            for (key, value) in [
                (crate::nodes::SERVED_BY_KEY, address),
                (crate::nodes::SERVED_BY_ID_KEY, daemon),
            ] {
                if let Ok(v) = value.parse() {
                    status.metadata_mut().insert(key, v);
                }
            }
            status
        }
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
        ServiceError::Storage(s @ StorageError::Unsupported(_)) => {
            Status::failed_precondition(s.to_string())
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

/// Result of a service operation.
pub type ServiceResult<T> = Result<T, ServiceError>;
