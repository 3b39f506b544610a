//! A session's static settings and their checks against the policy and the
//! backend, done by [`spawn`](crate::spawn) before the thread starts.

use crate::command::Command;
use crate::error::EngineError;
use crate::safety::JointLimits;

/// Static settings of a session.
#[derive(Debug, Clone)]
pub struct SessionConfig {
    /// Used in the thread name `motion-rt-<name>`.
    pub name: String,
    /// Pattern DOF `j` drives backend joint `mapping[j]`.
    pub mapping: Vec<usize>,
    /// Soft-start blend time, seconds (default 1).
    pub soft_start: f64,
    /// Hold when no fresh measurement arrives for this long, seconds (default 0.1).
    pub watchdog: f64,
    /// Feed measured positions into the policy (eqs 7–8).
    pub coupling: bool,
    /// Publish a state frame every this many ticks (default 10).
    pub frame_every: u32,
    /// Frames buffered for the async side before new ones are dropped.
    pub frame_capacity: usize,
    /// End after this many ticks (simulations and tests).
    pub max_ticks: Option<u64>,
    /// Commands applied at exact ticks (deterministic replays and tests).
    pub schedule: Vec<(u64, Command)>,
    /// Ask the OS for real-time scheduling (Linux `SCHED_FIFO`, priority
    /// [`RT_PRIORITY`](crate::RT_PRIORITY)) when the thread starts; whether it was granted is in
    /// [`SessionStats::realtime`](crate::SessionStats::realtime). Off by
    /// default: a simulated-time session runs flat out and must not hold a
    /// real-time priority.
    pub realtime: bool,
    /// Pin the RT thread to this CPU (Linux; `None`: let the scheduler
    /// place it). Whether it worked is in
    /// [`SessionStats::cpu`](crate::SessionStats::cpu).
    pub cpu: Option<usize>,
    /// Record every tick for deterministic replay ([`RecordChunk`](crate::RecordChunk);
    /// drained with [`SessionHandle::drain_record`](crate::SessionHandle::drain_record)).
    pub record: bool,
    /// Record entries (ticks) buffered for the async side before new ones
    /// are lost (which makes the recording incomplete); default
    /// [`RECORD_CAPACITY`](crate::RECORD_CAPACITY).
    pub record_capacity: usize,
    /// Robot-paced ticks: a tick may start up to this fraction of a period
    /// before its deadline, as soon as a fresh measurement arrives from a
    /// backend that reports arrivals ([`Backend::arrivals`](crate::Backend::arrivals):
    /// remote robots). Then the setpoint computed from a robot's state
    /// leaves within the RT thread's wake-up time of the state's arrival,
    /// whatever the phase between the robot's clock and the session's, as
    /// a robot that paces its controller expects (libfranka's loop runs on
    /// the robot's packets). Without an arrival a tick starts at its
    /// deadline, so the session's rate and its watchdog are unchanged, and
    /// two ticks are never closer than `(1 − pace_early)` of a period.
    /// Range 0–[`MAX_PACE_EARLY`]; 0 turns pacing off; default 0.9.
    pub pace_early: f64,
}

/// Largest [`SessionConfig::pace_early`]: ticks stay at least a tenth of a
/// period apart, so a robot that sends in bursts cannot run a session's
/// ticks back to back.
pub const MAX_PACE_EARLY: f64 = 0.9;

impl Default for SessionConfig {
    fn default() -> Self {
        Self {
            name: "session".into(),
            mapping: Vec::new(),
            soft_start: 1.0,
            watchdog: 0.1,
            coupling: true,
            frame_every: 10,
            frame_capacity: 4096,
            max_ticks: None,
            schedule: Vec::new(),
            realtime: false,
            cpu: None,
            record: false,
            record_capacity: crate::record::RECORD_CAPACITY,
            pace_early: MAX_PACE_EARLY,
        }
    }
}

impl SessionConfig {
    /// Checks the settings against a policy of `dofs` DOFs and a backend's
    /// `joints` (whose limits must be valid too).
    pub(crate) fn check(&self, dofs: usize, joints: &[JointLimits]) -> Result<(), EngineError> {
        check_mapping(&self.mapping, dofs, joints.len())?;
        for j in joints {
            j.check().map_err(EngineError::InvalidConfig)?;
        }
        for (what, v) in [("soft_start", self.soft_start), ("watchdog", self.watchdog)] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(EngineError::InvalidConfig(format!(
                    "{what} = {v} must be finite and >= 0"
                )));
            }
        }
        if !(self.pace_early.is_finite() && (0.0..=MAX_PACE_EARLY).contains(&self.pace_early)) {
            return Err(EngineError::InvalidConfig(format!(
                "pace_early = {} must be within 0..={MAX_PACE_EARLY} of a period",
                self.pace_early
            )));
        }
        Ok(())
    }
}

/// Checks that `mapping` sends each of `dofs` DOFs to its own joint among
/// `joints`.
pub(crate) fn check_mapping(
    mapping: &[usize],
    dofs: usize,
    joints: usize,
) -> Result<(), EngineError> {
    if mapping.len() != dofs {
        return Err(EngineError::InvalidConfig(format!(
            "mapping has {} entries for {dofs} pattern DOFs",
            mapping.len()
        )));
    }
    if let Some(&bad) = mapping.iter().find(|&&j| j >= joints) {
        return Err(EngineError::InvalidConfig(format!(
            "mapping names joint {bad}; the robot has {joints}"
        )));
    }
    let mut sorted = mapping.to_vec();
    sorted.sort_unstable();
    if sorted.windows(2).any(|w| w[0] == w[1]) {
        return Err(EngineError::InvalidConfig(
            "two DOFs map onto the same joint".into(),
        ));
    }
    Ok(())
}
