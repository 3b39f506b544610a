//! The session's lifecycle as the async side sees it, and its encoding in
//! one atomic so the RT thread publishes it without a lock.

use std::sync::atomic::{AtomicU8, Ordering};

/// Session lifecycle state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum SessionState {
    /// Soft start in progress (also the blend back after a hold).
    Starting = 0,
    /// Playing the pattern.
    Running = 1,
    /// Holding because measurements stopped (watchdog).
    Holding = 2,
    /// Decelerating to a stop.
    Stopping = 3,
    /// Ended normally.
    Stopped = 4,
    /// Ended by a fault: the RT thread panicked (policy, backend or physics);
    /// the robot got no further setpoints.
    Faulted = 5,
}

impl SessionState {
    /// The state whose code is `v` (unknown codes read as `Faulted`).
    pub(crate) fn from_code(v: u8) -> Self {
        match v {
            0 => Self::Starting,
            1 => Self::Running,
            2 => Self::Holding,
            3 => Self::Stopping,
            4 => Self::Stopped,
            _ => Self::Faulted,
        }
    }
}

/// The state published by the RT thread (relaxed: it is a report, nothing
/// else is ordered by it).
#[derive(Debug, Default)]
pub(crate) struct StatusCell(AtomicU8);

impl StatusCell {
    pub(crate) fn store(&self, state: SessionState) {
        self.0.store(state as u8, Ordering::Relaxed);
    }

    pub(crate) fn load(&self) -> SessionState {
        SessionState::from_code(self.0.load(Ordering::Relaxed))
    }
}
