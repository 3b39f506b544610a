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
mod command;
mod config;
mod cost;
mod error;
mod fence;
mod frame;
mod handle;
mod mode;
mod multi;
mod probe;
mod record;
mod remote;
mod rt;
mod rt_loop;
mod safety;
mod session;
mod signal;
mod state;
mod stats;
mod tracker;

pub use backend::{Backend, KinematicRobot, MAX_BLOCKS};
pub use clock::{
    Arrivals, Clock, HOLDS_OFF_WINDOWS, MonotonicClock, PaceStep, PaceWindow, Pacer, SimulatedClock,
};
pub use command::{Command, StopMode};
pub use config::{MAX_PACE_EARLY, SessionConfig};
pub use cost::{MAX_COST_TICKS, TickCost, measure_tick_cost};
pub use error::EngineError;
pub use fence::LeaseFence;
pub use frame::Frame;
pub use handle::{SessionHandle, SessionStats};
pub use multi::{GroupMember, MultiBackend};
pub use probe::{ProbeReport, probe_jitter};
pub use record::{
    RECORD_CAPACITY, RecordChunk, Replay, ReplayBackend, ReplayDifference, ReplayReport,
};
pub use remote::{
    MEASUREMENT_SLOTS, RemoteBackend, RemoteCounters, RemoteLinkEnds, SETPOINT_SLOTS, Setpoint,
    remote_backend,
};
pub use rt::{RT_PRIORITY, usable_cpus};
pub use safety::{JointLimits, PLAUSIBLE_MARGIN_FRACTION, PLAUSIBLE_MARGIN_MIN, SafetyFilter};
pub use session::spawn;
pub use signal::LinkSignal;
pub use state::{Fault, HoldCause, SessionState, SessionStatus};
pub use stats::{Histogram, Summary};
pub use tracker::{TRACKER_SLOTS, Tracked, TrackerFeed, tracked};
