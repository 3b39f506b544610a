//! The engine's one error enum. Every variant is raised before the RT loop
//! starts or on the async side of a session, never inside a tick (the tick
//! has no error path: it holds, clamps or faults instead).

use thiserror::Error;

/// Engine errors (all raised before or outside the RT loop).
#[derive(Debug, Error, PartialEq)]
pub enum EngineError {
    /// The configuration does not fit the policy or backend.
    #[error("invalid session configuration: {0}")]
    InvalidConfig(String),
    /// The command queue is full (the RT thread is not draining it).
    #[error("command queue full")]
    QueueFull,
    /// The RT thread has ended.
    #[error("session has ended")]
    Ended,
    /// The OS refused to start the thread.
    #[error("cannot start the RT thread: {0}")]
    Spawn(String),
    /// A recording cannot be read or does not fit the session replayed.
    #[error("bad recording: {0}")]
    BadRecord(String),
}
