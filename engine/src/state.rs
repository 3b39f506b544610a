//! The session's lifecycle as the async side sees it (state, why it holds,
//! what fault ended it), and its encoding in one atomic so the RT thread publishes it
//! without a lock and the async side reads a consistent pair.

use std::sync::atomic::{AtomicU32, Ordering};

/// Session lifecycle state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum SessionState {
    /// Soft start in progress (also the blend back after a hold).
    Starting = 0,
    /// Playing the pattern.
    Running = 1,
    /// Holding the last setpoint, phase paused: the link to the robot was
    /// lost, or measurements stopped for the watchdog (see [`HoldCause`]).
    Holding = 2,
    /// Decelerating to a stop.
    Stopping = 3,
    /// Ended normally.
    Stopped = 4,
    /// Ended by a fault (see [`Fault`]): the RT thread panicked (the robot
    /// got no further setpoints), or the policy's state became non-finite
    /// (the robot decelerated to a hold first, as for a `Hold` stop).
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

/// Why a session holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum HoldCause {
    /// The link to the robot ended or failed (reported by the link side):
    /// held at the next tick, without waiting for the watchdog. Event name
    /// `link_lost`.
    LinkLost = 1,
    /// No fresh measurement for longer than the watchdog on an open link
    /// (counted from the later of the last fresh measurement and the link
    /// coming up). Event name `silent`.
    Silent = 2,
    /// This daemon could not renew the robot's lease in time (cut off from
    /// the database, or another daemon took the robot): nothing is sent
    /// until a renewal succeeds. Event name `lease_expired`.
    LeaseExpired = 3,
}

impl HoldCause {
    /// The event name for this cause (`link_lost`, `silent`,
    /// `lease_expired`).
    pub fn as_str(self) -> &'static str {
        match self {
            Self::LinkLost => "link_lost",
            Self::Silent => "silent",
            Self::LeaseExpired => "lease_expired",
        }
    }

    pub(crate) fn from_code(v: u8) -> Option<Self> {
        match v {
            1 => Some(Self::LinkLost),
            2 => Some(Self::Silent),
            3 => Some(Self::LeaseExpired),
            _ => None,
        }
    }
}

/// What ended a session as `Faulted`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Fault {
    /// The RT thread panicked (policy, backend or physics): the loop ended
    /// at once and the robot got no further setpoints; its own watchdog
    /// must hold it.
    Panic = 1,
    /// The policy's state (a position, a velocity or the oscillator) became
    /// non-finite, e.g. from absurd parameters: the policy is no longer
    /// stepped, the setpoint decelerates from the last safe one like a
    /// `Hold` stop, then the session ends.
    NonFinitePolicy = 2,
}

impl Fault {
    /// The name used in events and logs (`panic`, `non_finite_policy`).
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Panic => "panic",
            Self::NonFinitePolicy => "non_finite_policy",
        }
    }

    pub(crate) fn from_code(v: u8) -> Option<Self> {
        match v {
            1 => Some(Self::Panic),
            2 => Some(Self::NonFinitePolicy),
            _ => None,
        }
    }
}

/// A consistent snapshot of what the RT thread reports about its session
/// (one atomic load).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SessionStatus {
    /// Lifecycle state.
    pub state: SessionState,
    /// Why it holds; `Some` exactly when `state` is `Holding`.
    pub hold_cause: Option<HoldCause>,
    /// The fault, from the tick it was detected (the state is `Stopping`
    /// while a `NonFinitePolicy` fault decelerates, then `Faulted`).
    pub fault: Option<Fault>,
}

impl SessionStatus {
    fn encode(self) -> u32 {
        u32::from(self.state as u8)
            | u32::from(self.hold_cause.map_or(0, |c| c as u8)) << 8
            | u32::from(self.fault.map_or(0, |f| f as u8)) << 16
    }

    fn decode(v: u32) -> Self {
        let byte = |shift: u32| (v >> shift) as u8;
        Self {
            state: SessionState::from_code(byte(0)),
            hold_cause: HoldCause::from_code(byte(8)),
            fault: Fault::from_code(byte(16)),
        }
    }
}

/// The status published by the RT thread (relaxed: it is a report, nothing
/// else is ordered by it).
#[derive(Debug, Default)]
pub(crate) struct StatusCell(AtomicU32);

impl StatusCell {
    pub(crate) fn store(&self, status: SessionStatus) {
        self.0.store(status.encode(), Ordering::Relaxed);
    }

    /// Sets the final state, keeping the fault (no hold cause).
    pub(crate) fn end(&self, state: SessionState) {
        let fault = self.load().fault;
        self.store(SessionStatus {
            state,
            hold_cause: None,
            fault,
        });
    }

    /// Ends the session as `Faulted` by `fault`.
    pub(crate) fn fault(&self, fault: Fault) {
        self.store(SessionStatus {
            state: SessionState::Faulted,
            hold_cause: None,
            fault: Some(fault),
        });
    }

    pub(crate) fn load(&self) -> SessionStatus {
        SessionStatus::decode(self.0.load(Ordering::Relaxed))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_status_round_trips_through_its_cell() {
        let cell = StatusCell::default();
        assert_eq!(cell.load().state, SessionState::Starting, "zero: starting");
        for hold_cause in [
            None,
            Some(HoldCause::LinkLost),
            Some(HoldCause::Silent),
            Some(HoldCause::LeaseExpired),
        ] {
            for fault in [None, Some(Fault::Panic), Some(Fault::NonFinitePolicy)] {
                let status = SessionStatus {
                    state: SessionState::Holding,
                    hold_cause,
                    fault,
                };
                cell.store(status);
                assert_eq!(cell.load(), status);
            }
        }
        cell.end(SessionState::Stopped);
        assert_eq!(cell.load().hold_cause, None);
        assert_eq!(cell.load().fault, Some(Fault::NonFinitePolicy), "kept");
        cell.fault(Fault::Panic);
        assert_eq!(cell.load().state, SessionState::Faulted);
        assert_eq!(cell.load().fault, Some(Fault::Panic));
    }
}
