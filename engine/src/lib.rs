//! # motion-engine
//!
//! The real-time half of a session: a named OS thread per session that
//! ticks a [`Policy`](motion_policy::Policy) against a robot [`Backend`] at
//! absolute deadlines of an injected [`Clock`], with soft start, watchdog
//! hold, smooth stops and per-joint safety limits. No async runtime, no
//! storage, no logging inside a tick; the async side talks to it through
//! lock-free queues ([`SessionHandle`]).

mod backend;
mod clock;
mod probe;
mod remote;
mod safety;
mod session;
mod stats;
mod tracker;

pub use backend::{Backend, KinematicRobot, MAX_BLOCKS};
pub use clock::{Clock, MonotonicClock, SimulatedClock};
pub use probe::{ProbeReport, probe_jitter};
pub use remote::{
    MEASUREMENT_SLOTS, RemoteBackend, RemoteCounters, RemoteLinkEnds, SETPOINT_SLOTS, Setpoint,
    remote_backend,
};
pub use safety::{JointLimits, SafetyFilter};
pub use session::{
    Command, EngineError, Frame, RT_PRIORITY, SessionConfig, SessionHandle, SessionState,
    SessionStats, StopMode, spawn, usable_cpus,
};
pub use stats::{Histogram, Summary};
pub use tracker::{TRACKER_SLOTS, Tracked, TrackerFeed, tracked};
