//! The web view's JSON: the fleet snapshot ([`crate::fleet::RobotStatus`]
//! and the [`SessionView`]s in it) and watch samples ([`WatchSample`]),
//! shaped for the page. Units are in the names (`_ms` since the Unix
//! epoch, `_s`, `_hz`, `_us`, `_rad`, `_cycles`); positions are rad, as
//! the robot's joints; a value that is not finite (a phase before the
//! first frame) is `null`.

use std::collections::BTreeMap;

use serde::Serialize;
use serde_json::Value;

use crate::auth::Caller;
use crate::fleet::RobotStatus;
use crate::robots::LinkQuality;
use crate::sessions::{MemberView, SessionView, StatsView, ViewState, WatchSample};
use crate::storage::EventRecord;

/// `GET /api/fleet`: every robot the caller may see, and the groups
/// playing on them.
#[derive(Debug, Serialize)]
pub(super) struct Fleet<'a> {
    /// When the snapshot was taken, ms since the Unix epoch.
    unix_ms: i64,
    /// Who asked (`anonymous` with auth off) and their role.
    caller: CallerJson<'a>,
    /// The robots, in the order of ListRobots.
    robots: Vec<Robot<'a>>,
    /// The phase-locked groups among the robots' sessions, by name.
    groups: Vec<Group<'a>>,
}

/// Who asked.
#[derive(Debug, Serialize)]
pub(super) struct CallerJson<'a> {
    /// Token name.
    identity: &'a str,
    /// `viewer`, `operator`, `admin`.
    role: &'static str,
}

/// One robot.
#[derive(Debug, Serialize)]
pub(super) struct Robot<'a> {
    /// Name.
    name: &'a str,
    /// `simulated` or `remote`.
    kind: &'static str,
    /// A link is open (remote robots).
    connected: bool,
    /// gRPC address of the daemon serving it ('' for none).
    daemon: &'a str,
    /// Id of the daemon serving it ('' for none).
    daemon_id: &'a str,
    /// Link quality (remote robots), `null` for simulated ones.
    link: Option<&'a LinkQuality>,
    /// Its live sessions.
    sessions: Vec<Session<'a>>,
    /// Its last fault.
    last_fault: Option<Fault<'a>>,
}

/// A fault.
#[derive(Debug, Serialize)]
pub(super) struct Fault<'a> {
    /// When, ms since the Unix epoch.
    unix_ms: i64,
    /// What.
    what: &'a str,
}

/// One session, as Get/List show it.
#[derive(Debug, Serialize)]
pub(super) struct Session<'a> {
    /// `s<row id>`.
    id: &'a str,
    /// Robot (a group's members joined by commas).
    robot: &'a str,
    /// Pattern library entry.
    library: &'a str,
    /// Pattern version.
    version: u32,
    /// Tick rate, Hz.
    tick_hz: f64,
    /// `starting`, `running`, `holding`, `stopping`, ...
    state: &'static str,
    /// Identity that started it.
    owner: &'a str,
    /// Group (empty: none).
    group: &'a str,
    /// Start, ms since the Unix epoch.
    started_ms: i64,
    /// Keep-alive window of an attached session, s (`null`: not attached).
    keepalive_s: Option<f64>,
    /// Pattern DOF names, in the order of a sample's `setpoint`.
    dof_names: &'a [String],
    /// Robot joint each DOF drives.
    joints: &'a [String],
    /// Tick statistics.
    stats: &'a StatsView,
    /// Parameters in force.
    params: Option<Params<'a>>,
    /// Its robots with their phases at one tick.
    members: Vec<Member<'a>>,
}

/// Parameters in force.
#[derive(Debug, Serialize)]
pub(super) struct Params<'a> {
    /// Energy `E0`.
    e0: f64,
    /// Frequency, Hz.
    frequency_hz: f64,
    /// Baseline per DOF, rad.
    midpoint: &'a [f64],
    /// Phase coupling gain α_u, 1/rad².
    alpha_u: f64,
    /// Position coupling gain α_y, 1/s.
    alpha_y: f64,
}

/// One robot of a session.
#[derive(Debug, Serialize)]
pub(super) struct Member<'a> {
    /// Robot.
    robot: &'a str,
    /// Phase offset, cycles.
    offset_cycles: f64,
    /// Cycle phase, rad.
    phase: f64,
    /// Member phase − group phase − offset, cycles in (−0.5, 0.5].
    phase_error_cycles: f64,
}

/// A phase-locked group.
#[derive(Debug, Serialize)]
pub(super) struct Group<'a> {
    /// Name.
    name: &'a str,
    /// Its session.
    session_id: &'a str,
    /// The session's state.
    state: &'static str,
    /// Group phase, rad.
    phase: f64,
    /// Members with their phases.
    members: Vec<Member<'a>>,
}

impl<'a> From<&'a MemberView> for Member<'a> {
    fn from(m: &'a MemberView) -> Self {
        Self {
            robot: &m.robot,
            offset_cycles: m.offset_cycles,
            phase: m.phase,
            phase_error_cycles: m.phase_error_cycles,
        }
    }
}

impl<'a> From<&'a SessionView> for Session<'a> {
    fn from(v: &'a SessionView) -> Self {
        Self {
            id: &v.id,
            robot: &v.robot,
            library: &v.library,
            version: v.version,
            tick_hz: v.tick_hz,
            state: v.state.as_str(),
            owner: &v.owner,
            group: &v.group,
            started_ms: v.started_ms,
            keepalive_s: v.keepalive_s,
            dof_names: &v.dof_names,
            joints: &v.joints,
            stats: &v.stats,
            params: v.params.as_ref().map(|p| Params {
                e0: p.e0,
                frequency_hz: p.k / std::f64::consts::TAU,
                midpoint: &p.midpoint,
                alpha_u: p.alpha_u,
                alpha_y: p.alpha_y,
            }),
            members: v.members.iter().map(Into::into).collect(),
        }
    }
}

impl<'a> From<&'a RobotStatus> for Robot<'a> {
    fn from(r: &'a RobotStatus) -> Self {
        Self {
            name: &r.name,
            kind: if r.simulated { "simulated" } else { "remote" },
            connected: r.connected,
            daemon: &r.daemon,
            daemon_id: &r.daemon_id,
            link: r.link.as_ref(),
            sessions: r.sessions.iter().map(Into::into).collect(),
            last_fault: r.last_fault.as_ref().map(|(unix_ms, what)| Fault {
                unix_ms: *unix_ms,
                what,
            }),
        }
    }
}

/// The fleet answer for `robots` (from [`crate::fleet::snapshot`]); the
/// groups are the group sessions among them, each once.
pub(super) fn fleet<'a>(robots: &'a [RobotStatus], caller: &'a Caller, unix_ms: i64) -> Fleet<'a> {
    let mut groups = BTreeMap::new();
    for s in robots.iter().flat_map(|r| &r.sessions) {
        if !s.group.is_empty() {
            groups.entry(s.group.as_str()).or_insert_with(|| Group {
                name: &s.group,
                session_id: &s.id,
                state: s.state.as_str(),
                phase: s.stats.phase,
                members: s.members.iter().map(Into::into).collect(),
            });
        }
    }
    Fleet {
        unix_ms,
        caller: CallerJson {
            identity: &caller.identity,
            role: caller.role.as_str(),
        },
        robots: robots.iter().map(Into::into).collect(),
        groups: groups.into_values().collect(),
    }
}

/// One sample of a session's watch (an SSE `sample` event's data).
#[derive(Debug, Serialize)]
pub(super) struct Sample<'a> {
    /// Session time, s since tick 0.
    t: f64,
    /// Tick number.
    tick: u64,
    /// Wall-clock time of the tick, ns since the Unix epoch.
    tick_unix_ns: i64,
    /// Cycle phase (the group phase), rad in [0, 2π).
    phase: f64,
    /// Oscillator energy.
    energy: f64,
    /// The session's state at this tick.
    state: &'static str,
    /// Why it holds (`link_lost`, `silent`, `lease_expired`), `null` otherwise.
    hold_cause: Option<&'static str>,
    /// Setpoint of each DOF, rad (the order of the session's `dof_names`).
    setpoint: &'a [f64],
    /// Measured position of each DOF, rad.
    measured: &'a [f64],
    /// Each member's phase, rad (groups).
    member_phases: &'a [f64],
    /// Samples this watcher lost so far (it read too slowly).
    lost: u64,
    /// Events since the previous sample.
    events: Vec<Event<'a>>,
}

/// A session event.
#[derive(Debug, Serialize)]
pub(super) struct Event<'a> {
    /// When, ms since the Unix epoch.
    unix_ms: i64,
    /// Kind (`started`, `modulated`, `holding`, ...).
    kind: &'a str,
    /// Its details (an object).
    detail: Value,
}

impl<'a> From<&'a EventRecord> for Event<'a> {
    fn from(e: &'a EventRecord) -> Self {
        Self {
            unix_ms: e.unix_ms,
            kind: &e.kind,
            detail: serde_json::from_str(&e.detail_json)
                .unwrap_or_else(|_| Value::String(e.detail_json.clone())),
        }
    }
}

impl<'a> From<&'a WatchSample> for Sample<'a> {
    fn from(s: &'a WatchSample) -> Self {
        let f = &s.frame;
        Self {
            t: f.t,
            tick: f.tick,
            tick_unix_ns: s.tick_unix_ns,
            phase: f.phase,
            energy: f.energy,
            state: ViewState::Engine(f.state).as_str(),
            hold_cause: f.hold_cause.map(|c| c.as_str()),
            setpoint: &f.setpoint,
            measured: &f.measured,
            member_phases: &f.member_phases,
            lost: s.lost,
            events: s.events.iter().map(|e| e.as_ref().into()).collect(),
        }
    }
}
