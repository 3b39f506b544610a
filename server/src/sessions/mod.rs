//! Sessions: a pattern playing on a robot, each an engine RT thread plus
//! one async actor that owns it.
//!
//! | file | what |
//! |---|---|
//! | `mod.rs` | [`Sessions`]: the registry of live sessions, history from SQLite |
//! | `start.rs` | [`StartSpec`] → backend, policy, RT thread, actor |
//! | `session.rs` | [`Session`]: modulate, perturb, stop, watch, feed |
//! | `actor.rs` | the per-session task: controls, frames, snapshot, end |
//! | `envelope.rs` | [`Envelope`], [`check_limits`]: the new limit cycle against the joint limits |
//! | `events.rs` | [`EventLog`]: events to SQLite and to watchers; [`StatsView`] |
//! | `watch.rs` | the watch fan-out with per-watcher buffers |
//! | `replay.rs` | recording a session's ticks to SQLite; [`Sessions::replay`] |
//!
//! Live sessions are in memory; a session that ended leaves the registry
//! (its row, final statistics and events stay in SQLite and stay readable
//! through [`Sessions::view`] and [`Sessions::list`]), so the registry does
//! not grow with the daemon's uptime.

mod actor;
mod envelope;
mod events;
mod replay;
mod session;
mod start;
mod watch;

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use motion_engine::{SessionState, StopMode};

pub use envelope::{Envelope, check_limits};
pub use events::{EventLog, StatsView};
pub use replay::{ReplayItem, ReplayJob, ReplayOutcome, ReplayStart};
pub use session::{
    FIRST_BEAT_S, FRAME_HZ, Feed, MemberView, Perturbation, Session, SessionView, ViewState,
    wrap_half,
};
pub use start::{MAX_MEMBERS, MAX_TICK_SHARE, MemberSpec, StartSpec, map_dofs};
pub use watch::{WATCH_BUFFER, WatchSample};

use crate::error::{ServiceError, ServiceResult};
use crate::nodes::Node;
use crate::paging::Page;
use crate::storage::{EventRecord, SessionRow, Storage};
use crate::sync::Locked;

/// Daemon settings the sessions use.
#[derive(Debug, Clone, PartialEq)]
pub struct SessionSettings {
    /// Hold a session when no fresh measurement arrived for this long, s.
    pub watchdog_s: f64,
    /// CPUs to pin RT threads to, round robin (empty: not pinned).
    pub rt_cpus: Vec<usize>,
    /// Share of each RT CPU the sessions may use together, (0, 1].
    pub rt_load_limit: f64,
    /// CPUs the RT threads run on (`rt_cpus`, or every usable CPU).
    pub rt_cpu_count: usize,
    /// Longest stretch of a session its recording keeps, s (the rest is
    /// counted as lost: its replay says incomplete).
    pub record_max_s: f64,
    /// Robot-paced ticks of remote single-robot sessions, fraction of a
    /// period in [0, 0.9] (`--pace-early`; 0: off), unless the start asks
    /// for its own.
    pub pace_early: f64,
}

/// Which sessions a listing shows.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SessionFilter {
    /// Only sessions that have not ended.
    pub live_only: bool,
    /// Only sessions on this robot (empty: all).
    pub robot: String,
}

/// What the sessions on one robot did since the daemon started: the sum
/// of the final statistics of the sessions that ended and the current
/// ones of the live sessions (for the metrics; a group's tick counts for
/// each of its members).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RobotTotals {
    /// Sessions started on it that have ended (this run).
    pub ended_sessions: u64,
    /// Ticks executed.
    pub ticks: u64,
    /// Deadlines missed.
    pub missed: u64,
    /// Setpoints the safety filter changed.
    pub clamped: u64,
    /// Ticks without a fresh measurement.
    pub stale_ticks: u64,
    /// State frames dropped because nobody drained them.
    pub dropped_frames: u64,
}

impl RobotTotals {
    fn add(&mut self, s: &StatsView) {
        self.ticks += s.ticks;
        self.missed += s.missed;
        self.clamped += s.clamped;
        self.stale_ticks += s.stale_ticks;
        self.dropped_frames += s.dropped_frames;
    }
}

/// Per-robot totals of the sessions that ended, shared with the actors.
pub(crate) type EndedTotals = Arc<Mutex<std::collections::HashMap<String, RobotTotals>>>;

/// All sessions of the daemon.
#[derive(Debug)]
pub struct Sessions {
    live: Arc<Mutex<BTreeMap<String, Arc<Session>>>>,
    /// Last fault per robot: (ms since the Unix epoch, what).
    faults: Arc<Mutex<std::collections::HashMap<String, (i64, String)>>>,
    /// Final statistics of the sessions that ended, summed per robot.
    ended: EndedTotals,
    storage: Storage,
    settings: SessionSettings,
    /// Round-robin position in `rt_cpus`.
    next_cpu: AtomicUsize,
    /// CPU share reserved by the live sessions (sum of tick cost / period).
    load: Arc<Mutex<f64>>,
    /// This daemon in the fleet (its id on session rows, robot leases).
    node: Arc<Node>,
}

/// The row id of a session id `s<id>`.
pub fn row_id(id: &str) -> Option<i64> {
    id.strip_prefix('s')?.parse().ok().filter(|n| *n > 0)
}

impl Sessions {
    /// No sessions yet.
    pub fn new(storage: Storage, settings: SessionSettings, node: Arc<Node>) -> Self {
        Self {
            live: Arc::default(),
            faults: Arc::default(),
            ended: Arc::default(),
            storage,
            settings,
            next_cpu: AtomicUsize::new(0),
            load: Arc::default(),
            node,
        }
    }

    fn next_cpu(&self) -> Option<usize> {
        let cpus = &self.settings.rt_cpus;
        (!cpus.is_empty()).then(|| cpus[self.next_cpu.fetch_add(1, Ordering::Relaxed) % cpus.len()])
    }

    fn not_found(id: &str) -> ServiceError {
        ServiceError::NotFound {
            kind: "session",
            name: id.into(),
        }
    }

    /// A live session; FAILED_PRECONDITION for one that has ended,
    /// NOT_FOUND for an unknown id.
    pub async fn live(&self, id: &str) -> ServiceResult<Arc<Session>> {
        if let Some(s) = self.live.locked().get(id).cloned() {
            return Ok(s);
        }
        self.refuse_elsewhere(id).await?;
        match self.history(id).await? {
            Some(v) => Err(ServiceError::FailedPrecondition(format!(
                "session `{id}` has ended ({})",
                match v.state {
                    ViewState::Aborted => "aborted",
                    ViewState::Engine(SessionState::Faulted) => "faulted",
                    ViewState::Engine(_) => "stopped",
                }
            ))),
            None => Err(Self::not_found(id)),
        }
    }

    /// [`ServiceError::ServedElsewhere`] when session `id` is not live here
    /// but its row has no end and names another daemon that is up: it runs
    /// there (a session is never driven from two places).
    async fn refuse_elsewhere(&self, id: &str) -> ServiceResult<()> {
        let Some(row) = row_id(id) else {
            return Ok(());
        };
        let Some(r) = self.storage.get_session(row).await? else {
            return Ok(());
        };
        if r.ended_ms.is_none()
            && !r.daemon.is_empty()
            && r.daemon != self.node.id()
            && self.node.is_up(&r.daemon).await?
        {
            return Err(self
                .node
                .served_by(format!("session `{id}`"), &r.daemon)
                .await);
        }
        Ok(())
    }

    /// An ended session read back from SQLite.
    async fn history(&self, id: &str) -> ServiceResult<Option<SessionView>> {
        let Some(row) = row_id(id) else {
            return Ok(None);
        };
        Ok(self
            .storage
            .get_session(row)
            .await?
            .map(|r| view_of_row(&r, self.node.id())))
    }

    /// A session, live or ended.
    pub async fn view(&self, id: &str) -> ServiceResult<SessionView> {
        if let Some(s) = self.live.locked().get(id).cloned() {
            return Ok(s.view());
        }
        self.refuse_elsewhere(id).await?;
        self.history(id).await?.ok_or_else(|| Self::not_found(id))
    }

    /// Sessions newest first, live ones with their current snapshot;
    /// `before` is the page token (a row id) of the previous page.
    pub async fn list(
        &self,
        filter: &SessionFilter,
        before: Option<i64>,
        size: u32,
    ) -> ServiceResult<Page<SessionView>> {
        let rows = self
            .storage
            .list_sessions(before, size + 1, filter.live_only, &filter.robot)
            .await?;
        let live = self.live.locked().clone();
        let views: Vec<(i64, SessionView)> = rows
            .iter()
            .map(|r| {
                let id = format!("s{}", r.db_id);
                let v = match live.get(&id) {
                    Some(s) => s.view(),
                    None => view_of_row(r, self.node.id()),
                };
                (r.db_id, v)
            })
            .collect();
        Ok(Page::of(views, size, |(db_id, _)| db_id.to_string()).map(|(_, v)| v))
    }

    /// A session's events, oldest first (live or ended).
    pub async fn events(&self, id: &str) -> ServiceResult<Vec<EventRecord>> {
        let row = row_id(id).ok_or_else(|| Self::not_found(id))?;
        if !self.storage.session_exists(row).await? {
            return Err(Self::not_found(id));
        }
        Ok(self.storage.list_events(row).await?)
    }

    /// Every live session.
    pub fn all_live(&self) -> Vec<Arc<Session>> {
        self.live.locked().values().cloned().collect()
    }

    /// The last fault of a session on `robot`: (ms since the Unix epoch,
    /// what).
    pub fn last_fault(&self, robot: &str) -> Option<(i64, String)> {
        self.faults.locked().get(robot).cloned()
    }

    /// Per robot, what its sessions did since the daemon started (ended
    /// ones' final statistics plus the live ones' current statistics).
    /// An ended session's share moves from live to ended after it left
    /// the registry, so a reader may briefly see less, never twice.
    pub fn robot_totals(&self) -> std::collections::HashMap<String, RobotTotals> {
        let mut totals = self.ended.locked().clone();
        for s in self.all_live() {
            let stats = s.view().stats;
            for robot in s.robots() {
                totals.entry(robot.to_owned()).or_default().add(&stats);
            }
        }
        totals
    }

    /// Whether a live session drives `robot`.
    pub fn running_on(&self, robot: &str) -> bool {
        self.live
            .locked()
            .values()
            .any(|s| s.drives(robot) && s.is_live())
    }

    /// The live session of group `name`.
    pub fn group(&self, name: &str) -> Option<Arc<Session>> {
        self.live
            .locked()
            .values()
            .find(|s| s.group() == name)
            .cloned()
    }

    /// Every live group's session, by name.
    pub fn groups(&self) -> Vec<Arc<Session>> {
        let mut g: Vec<Arc<Session>> = self
            .live
            .locked()
            .values()
            .filter(|s| !s.group().is_empty())
            .cloned()
            .collect();
        g.sort_by(|a, b| a.group().cmp(b.group()));
        g
    }

    /// Stops every live session with a hold and waits up to `timeout` for
    /// them to end (and leave the registry).
    pub async fn shutdown(&self, timeout: Duration) {
        let sessions: Vec<Arc<Session>> = self.live.locked().values().cloned().collect();
        for s in &sessions {
            let _ = s.stop(StopMode::Hold).await;
        }
        let deadline = tokio::time::Instant::now() + timeout;
        while !self.live.locked().is_empty() && tokio::time::Instant::now() < deadline {
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
    }
}

/// An ended (or, after a crash, aborted) session as stored; `here` is
/// this daemon's id. A row without an end that another daemon runs is
/// shown as running (what the database knows: ask that daemon, the
/// view's `daemon`, for its live state; a dead daemon's rows are marked
/// aborted within a heartbeat after its timeout).
fn view_of_row(r: &SessionRow, here: &str) -> SessionView {
    let state = match r.final_state.as_deref() {
        None if !r.daemon.is_empty() && r.daemon != here => {
            ViewState::Engine(SessionState::Running)
        }
        Some("aborted") => ViewState::Aborted,
        Some("faulted") => ViewState::Engine(SessionState::Faulted),
        Some(_) => ViewState::Engine(SessionState::Stopped),
        // A row without an end that is not live: the daemon is ending it
        // right now; its end follows.
        None => ViewState::Engine(SessionState::Stopping),
    };
    let stats = r
        .stats_json
        .as_deref()
        .and_then(|j| serde_json::from_str::<StatsView>(j).ok())
        .unwrap_or_default();
    SessionView {
        id: format!("s{}", r.db_id),
        robot: r.robot.clone(),
        library: r.library.clone(),
        version: r.version,
        tick_hz: r.tick_hz,
        state,
        params: None,
        stats,
        dof_names: r.dof_names.clone(),
        joints: r.joints.clone(),
        started_ms: r.started_ms,
        ended_ms: r.ended_ms,
        owner: r.owner.clone(),
        group: r.group.clone(),
        keepalive_s: None,
        members: Vec::new(),
        tick: 0,
        daemon: r.daemon.clone(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn session_ids_are_positive_row_ids() {
        assert_eq!(row_id("s12"), Some(12));
        for bad in ["12", "s", "s-1", "s0", "sx", "S1", ""] {
            assert_eq!(row_id(bad), None, "{bad}");
        }
    }

    #[test]
    fn a_stored_row_reads_back_with_its_final_statistics() {
        let row = SessionRow {
            db_id: 7,
            robot: "sim".into(),
            library: "walk".into(),
            version: 2,
            tick_hz: 1000.0,
            started_ms: 10,
            ended_ms: Some(20),
            final_state: Some("aborted".into()),
            stats_json: Some(
                r#"{"ticks": 42, "missed": 1, "tracking_error_max_rad": 0.25}"#.into(),
            ),
            dof_names: vec!["a".into()],
            joints: vec!["l_knee".into()],
            owner: "alice".into(),
            group: String::new(),
            daemon: "a".into(),
        };
        let v = view_of_row(&row, "a");
        assert_eq!((v.id.as_str(), v.state), ("s7", ViewState::Aborted));
        assert_eq!((v.stats.ticks, v.stats.missed), (42, 1));
        assert_eq!(v.stats.tracking_error_max_rad, 0.25);
        let unreadable = SessionRow {
            stats_json: Some("{not json".into()),
            final_state: Some("stopped".into()),
            ..row
        };
        let v = view_of_row(&unreadable, "a");
        assert_eq!(
            v.stats,
            StatsView::default(),
            "one bad row never breaks a listing"
        );
        assert_eq!(v.state, ViewState::Engine(SessionState::Stopped));
    }
}
