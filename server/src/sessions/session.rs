//! [`Session`]: one running session as the service sees it, and the
//! operations on it (modulate, perturb, stop, watch, feed). Each method
//! checks what only the session knows (joint names, links, whether it is
//! stopping) and hands the rest to the session's actor, which owns the RT
//! thread's handle.

use std::ops::Range;
use std::sync::{Arc, Mutex};

use motion_engine::{SessionState, StopMode, TrackerFeed};
use motion_policy::{EffectiveParams, Modulation};
use tokio::sync::{broadcast, mpsc, oneshot};

use crate::error::{ServiceError, ServiceResult};
use crate::sync::Locked;

use super::actor::Control;
use super::events::StatsView;
use super::watch::{WatchSample, Watched, spawn_watcher};

/// Engine frames per second published to watchers (the RT thread's rate).
pub const FRAME_HZ: f64 = 250.0;

/// A session's lifecycle state as shown to clients: the engine's states
/// while it runs, and `Aborted` for a session a previous daemon run left
/// without an end.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ViewState {
    /// The engine's state.
    Engine(SessionState),
    /// Left running by a daemon that died; marked at the next start.
    Aborted,
}

impl ViewState {
    /// The state's name as shown: `starting`, `running`, `holding`,
    /// `stopping`, `stopped`, `faulted` or `aborted`.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Engine(SessionState::Starting) => "starting",
            Self::Engine(SessionState::Running) => "running",
            Self::Engine(SessionState::Holding) => "holding",
            Self::Engine(SessionState::Stopping) => "stopping",
            Self::Engine(SessionState::Stopped) => "stopped",
            Self::Engine(SessionState::Faulted) => "faulted",
            Self::Aborted => "aborted",
        }
    }
}

/// What Get/List answer for a session, live or read back from SQLite.
#[derive(Debug, Clone, PartialEq)]
pub struct SessionView {
    /// `s<row id>`.
    pub id: String,
    /// Robot it drives.
    pub robot: String,
    /// Pattern library entry and version.
    pub library: String,
    /// Pattern version.
    pub version: u32,
    /// Tick rate, Hz.
    pub tick_hz: f64,
    /// Lifecycle state.
    pub state: ViewState,
    /// Parameter targets in force (live sessions only).
    pub params: Option<EffectiveParams>,
    /// Tick statistics (final ones for an ended session).
    pub stats: StatsView,
    /// Pattern DOF names.
    pub dof_names: Vec<String>,
    /// Robot joint each DOF drives.
    pub joints: Vec<String>,
    /// Start time, ms since the Unix epoch.
    pub started_ms: i64,
    /// End time, ms since the Unix epoch (`None` while running).
    pub ended_ms: Option<i64>,
    /// Identity that started it.
    pub owner: String,
    /// Group it plays for (empty: none).
    pub group: String,
    /// Keep-alive window of an attached session, s (`None`: not attached).
    pub keepalive_s: Option<f64>,
    /// The robots it drives, with their phases at one tick (live sessions;
    /// one member for a single-robot session).
    pub members: Vec<MemberView>,
    /// Tick at which the member phases were taken.
    pub tick: u64,
    /// Id of the daemon that runs it ('' for sessions before daemon ids).
    pub daemon: String,
}

/// One robot of a session, as shown.
#[derive(Debug, Clone, PartialEq)]
pub struct MemberView {
    /// Robot name.
    pub robot: String,
    /// Phase offset, cycles.
    pub offset_cycles: f64,
    /// Its own cycle phase, rad (NaN before the first frame).
    pub phase: f64,
    /// Member phase − group phase − offset, cycles in (−0.5, 0.5].
    pub phase_error_cycles: f64,
    /// Joint each pattern DOF drives on this robot.
    pub joints: Vec<String>,
}

/// `x` wrapped to (−0.5, 0.5].
pub fn wrap_half(x: f64) -> f64 {
    let w = x - x.round();
    if w <= -0.5 { w + 1.0 } else { w }
}

/// One robot of a running session.
#[derive(Debug, Clone)]
pub(super) struct Member {
    pub(super) robot: String,
    pub(super) offset_cycles: f64,
    pub(super) simulated: bool,
    /// Its joints among the session's backend joints.
    pub(super) joint_range: Range<usize>,
    /// Its links among the session's backend links (simulated robots).
    pub(super) link_range: Range<usize>,
    /// Joint each pattern DOF drives (the robot's own names).
    pub(super) joints: Vec<String>,
}

/// A perturbation of a simulated robot, by name (resolved by the session).
#[derive(Debug, Clone, PartialEq)]
pub enum Perturbation {
    /// Hold these joints where they are (the paper's Fig 3).
    Block {
        /// The group member whose joints they are (`None`: the session's
        /// only robot).
        robot: Option<String>,
        /// Robot joint names.
        joints: Vec<String>,
        /// Delay from now, s.
        start_in_s: f64,
        /// Duration, s.
        duration_s: f64,
    },
    /// Push a link with a constant world-frame force.
    Push {
        /// The group member whose link it is (`None`: the only robot).
        robot: Option<String>,
        /// Link name.
        link: String,
        /// Force, N (x, y, z; z up).
        force_n: [f64; 3],
        /// Delay from now, s.
        start_in_s: f64,
        /// Duration, s.
        duration_s: f64,
    },
}

/// The part of a session the actor keeps current for Get/List.
#[derive(Debug, Clone)]
pub(super) struct Snapshot {
    pub(super) state: SessionState,
    pub(super) stats: StatsView,
    pub(super) targets: EffectiveParams,
    /// A stop was requested: no more modulations or perturbations.
    pub(super) stopping: bool,
    /// Each member's phase in the latest frame, rad.
    pub(super) member_phases: Vec<f64>,
    /// The group phase in the same frame, rad.
    pub(super) frame_phase: f64,
    /// The latest frame's tick.
    pub(super) tick: u64,
}

/// One running session.
#[derive(Debug)]
pub struct Session {
    pub(super) id: String,
    /// Id of the daemon running it (this one).
    pub(super) daemon: String,
    pub(super) db_id: i64,
    pub(super) robot: String,
    pub(super) library: String,
    pub(super) version: u32,
    pub(super) tick_hz: f64,
    pub(super) dof_names: Vec<String>,
    /// DOFs of the pattern (a group has members × this many).
    pub(super) pattern_dofs: usize,
    pub(super) joints: Vec<String>,
    /// Every joint of the robot, in backend order (for perturbations).
    pub(super) robot_joints: Vec<String>,
    /// Links of the simulated members (for pushes), in backend order.
    pub(super) links: Vec<String>,
    /// The robots, in backend order.
    pub(super) members: Vec<Member>,
    pub(super) started_ms: i64,
    /// Wall-clock time of tick 0, ns since the Unix epoch.
    pub(super) origin_unix_ns: i64,
    pub(super) control: mpsc::Sender<Control>,
    /// The external-measurement feed's end; taken while a feed is open.
    pub(super) tracker: Mutex<Option<TrackerFeed>>,
    /// Taken (set to `None`) when the session ends, which ends every watch.
    pub(super) watchers: Arc<Mutex<Option<broadcast::Sender<Watched>>>>,
    pub(super) snapshot: Mutex<Snapshot>,
    pub(super) owner: String,
    pub(super) group: String,
    /// Keep-alive of an attached session.
    pub(super) keepalive: Option<KeepAlive>,
}

/// The dead-man switch of an attached session: the client's beats push
/// the deadline; the actor stops the session with a hold when it passes
/// or when the client's stream ends.
#[derive(Debug)]
pub(super) struct KeepAlive {
    pub(super) window: std::time::Duration,
    pub(super) state: Mutex<KeepAliveState>,
}

/// Where an attached session's client is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum KeepAliveState {
    /// Beating; the session stops if no beat arrives before this.
    Until(std::time::Instant),
    /// The client's stream ended.
    Gone,
}

/// How long the first beat of an attached session may take, s (the
/// client starts its stream right after the start answers).
pub const FIRST_BEAT_S: f64 = 2.0;

impl Session {
    /// Identity that started it.
    pub fn owner(&self) -> &str {
        &self.owner
    }

    /// A beat from the attached client: the session lives for another
    /// keep-alive window. FAILED_PRECONDITION for a session that is not
    /// attached.
    pub fn beat(&self) -> ServiceResult<SessionState> {
        let k = self.keepalive.as_ref().ok_or_else(|| {
            ServiceError::FailedPrecondition(format!(
                "session `{}` is not attached (start it with keepalive_s > 0)",
                self.id
            ))
        })?;
        let mut st = k.state.locked();
        if *st == KeepAliveState::Gone {
            return Err(ServiceError::FailedPrecondition(format!(
                "session `{}` lost its client and is stopping",
                self.id
            )));
        }
        *st = KeepAliveState::Until(std::time::Instant::now() + k.window);
        Ok(self.snapshot.locked().state)
    }

    /// The attached client's stream ended: the session stops now.
    pub fn client_gone(&self) {
        if let Some(k) = &self.keepalive {
            *k.state.locked() = KeepAliveState::Gone;
        }
    }

    /// `s<row id>`.
    pub fn id(&self) -> &str {
        &self.id
    }

    /// The robot it drives (for a group: the members' names, joined by
    /// commas).
    pub fn robot(&self) -> &str {
        &self.robot
    }

    /// The robots it drives.
    pub fn robots(&self) -> impl Iterator<Item = &str> {
        self.members.iter().map(|m| m.robot.as_str())
    }

    /// Whether it drives `robot`.
    pub fn drives(&self, robot: &str) -> bool {
        self.robots().any(|r| r == robot)
    }

    /// The group it plays for (empty: a single-robot session).
    pub fn group(&self) -> &str {
        &self.group
    }

    /// Whether the session has not ended yet.
    pub fn is_live(&self) -> bool {
        !self.control.is_closed()
    }

    /// Get/List's answer now.
    pub fn view(&self) -> SessionView {
        let snap = self.snapshot.locked().clone();
        SessionView {
            id: self.id.clone(),
            robot: self.robot.clone(),
            library: self.library.clone(),
            version: self.version,
            tick_hz: self.tick_hz,
            state: ViewState::Engine(snap.state),
            params: Some(snap.targets),
            stats: snap.stats,
            dof_names: self.dof_names.clone(),
            joints: self.joints.clone(),
            started_ms: self.started_ms,
            ended_ms: None,
            owner: self.owner.clone(),
            group: self.group.clone(),
            keepalive_s: self.keepalive.as_ref().map(|k| k.window.as_secs_f64()),
            members: self
                .members
                .iter()
                .enumerate()
                .map(|(i, m)| {
                    let phase = snap.member_phases.get(i).copied().unwrap_or(f64::NAN);
                    MemberView {
                        robot: m.robot.clone(),
                        offset_cycles: m.offset_cycles,
                        phase,
                        phase_error_cycles: wrap_half(
                            (phase - snap.frame_phase) / std::f64::consts::TAU - m.offset_cycles,
                        ),
                        joints: m.joints.clone(),
                    }
                })
                .collect(),
            tick: snap.tick,
            daemon: self.daemon.clone(),
        }
    }

    fn refuse_if_stopping(&self, what: &str) -> ServiceResult<()> {
        if self.snapshot.locked().stopping {
            return Err(ServiceError::FailedPrecondition(format!(
                "session `{}` is stopping (a stop was requested); it takes no more {what}",
                self.id
            )));
        }
        Ok(())
    }

    /// Sends a control message built around a reply channel and waits for
    /// the actor's answer; a session that has ended answers
    /// FAILED_PRECONDITION.
    async fn request<T>(
        &self,
        make: impl FnOnce(oneshot::Sender<ServiceResult<T>>) -> Control,
    ) -> ServiceResult<T> {
        let ended = || ServiceError::FailedPrecondition(format!("session `{}` has ended", self.id));
        let (tx, rx) = oneshot::channel();
        self.control.send(make(tx)).await.map_err(|_| ended())?;
        rx.await.map_err(|_| ended())?
    }

    /// Changes amplitude, frequency, midpoint or coupling, checked against
    /// the joint limits on the new limit cycle unless `allow_clamping`.
    /// A midpoint offset with one value applies to every DOF. Returns the
    /// targets now in force.
    pub async fn modulate(
        &self,
        mut modulation: Modulation,
        allow_clamping: bool,
    ) -> ServiceResult<EffectiveParams> {
        self.refuse_if_stopping("modulations")?;
        let dofs = self.pattern_dofs;
        if let Some(m) = &mut modulation.midpoint_offset
            && m.len() == 1
            && dofs > 1
        {
            *m = vec![m[0]; dofs];
        }
        self.request(|reply| Control::Modulate {
            modulation,
            allow_clamping,
            reply,
        })
        .await
    }

    /// Blocks joints or pushes a link of a simulated robot.
    pub async fn perturb(&self, p: Perturbation) -> ServiceResult<()> {
        self.refuse_if_stopping("perturbations")?;
        let robot = match &p {
            Perturbation::Push { robot, .. } | Perturbation::Block { robot, .. } => robot.clone(),
        };
        let member = self.member(robot.as_deref())?;
        if !member.simulated {
            return Err(ServiceError::FailedPrecondition(format!(
                "robot `{}` of session `{}` is remote; perturbations apply to simulated robots (a remote robot's own measurements already feed the policy)",
                member.robot, self.id
            )));
        }
        let group = !self.group.is_empty();
        let qualify = |name: &str| {
            if group {
                format!("{}:{name}", member.robot)
            } else {
                name.to_owned()
            }
        };
        match p {
            Perturbation::Push {
                link,
                force_n,
                start_in_s,
                duration_s,
                ..
            } => {
                let wanted = qualify(&link);
                let index = self.links[member.link_range.clone()]
                    .iter()
                    .position(|l| *l == wanted)
                    .map(|i| member.link_range.start + i)
                    .ok_or_else(|| {
                        ServiceError::invalid(
                            "push_link",
                            format!("robot `{}` has no link `{link}`", member.robot),
                        )
                    })?;
                self.request(|reply| Control::Push {
                    link: index,
                    force: force_n,
                    start_in: start_in_s,
                    duration: duration_s,
                    reply,
                })
                .await
            }
            Perturbation::Block {
                joints,
                start_in_s,
                duration_s,
                ..
            } => {
                let mut mask = vec![false; self.robot_joints.len()];
                for name in &joints {
                    let i = self.joint_index(&qualify(name))?;
                    if !member.joint_range.contains(&i) {
                        return Err(ServiceError::invalid(
                            "joints",
                            format!("robot `{}` has no joint `{name}`", member.robot),
                        ));
                    }
                    mask[i] = true;
                }
                self.request(|reply| Control::Block {
                    mask,
                    start_in: start_in_s,
                    duration: duration_s,
                    reply,
                })
                .await
            }
        }
    }

    /// Requests a stop; answers with the session as it is now (`stopping`,
    /// or `stopped` if it ended meanwhile).
    pub async fn stop(&self, mode: StopMode) -> ServiceResult<SessionView> {
        self.request(|reply| Control::Stop { mode, reply }).await?;
        Ok(self.view())
    }

    /// Stops the session because `by` takes its robot over (an event for
    /// its watchers, then a hold).
    pub async fn take_over(&self, by: &str) -> ServiceResult<()> {
        let by = by.to_owned();
        self.request(|reply| Control::TakeOver { by, reply }).await
    }

    /// A new watcher at `rate_hz` (validated: in (0, [`FRAME_HZ`]]).
    pub fn watch(&self, rate_hz: f64) -> ServiceResult<mpsc::Receiver<WatchSample>> {
        let rx = self
            .watchers
            .locked()
            .as_ref()
            .map(broadcast::Sender::subscribe)
            .ok_or_else(|| {
                ServiceError::FailedPrecondition(format!("session `{}` has ended", self.id))
            })?;
        Ok(spawn_watcher(rx, rate_hz, self.origin_unix_ns))
    }

    /// Opens the session's external-measurement feed for `joints` (robot
    /// joint names, each once). One feed at a time: FAILED_PRECONDITION
    /// while another is open. The feed goes back when the [`Feed`] drops.
    pub fn open_feed(self: &Arc<Self>, joints: &[String]) -> ServiceResult<Feed> {
        if joints.is_empty() {
            return Err(ServiceError::invalid("joints", "name at least one joint"));
        }
        let mut index = Vec::with_capacity(joints.len());
        for name in joints {
            let i = self.joint_index(name)?;
            if index.contains(&i) {
                return Err(ServiceError::invalid("joints", format!("`{name}` repeats")));
            }
            index.push(i);
        }
        let feed = self.tracker.locked().take().ok_or_else(|| {
            ServiceError::FailedPrecondition(format!(
                "session `{}` already has a measurement feed open",
                self.id
            ))
        })?;
        Ok(Feed {
            session: self.clone(),
            record: vec![f64::NAN; self.robot_joints.len()],
            index,
            feed: Some(feed),
            accepted: 0,
            dropped: 0,
        })
    }

    /// The member a perturbation names (`None`: the only one).
    fn member(&self, robot: Option<&str>) -> ServiceResult<&Member> {
        match robot {
            None if self.members.len() == 1 => Ok(&self.members[0]),
            None => Err(ServiceError::invalid(
                "robot",
                format!(
                    "session `{}` drives a group ({}); name the member robot",
                    self.id, self.robot
                ),
            )),
            Some(r) => self.members.iter().find(|m| m.robot == r).ok_or_else(|| {
                ServiceError::invalid(
                    "robot",
                    format!("session `{}` does not drive robot `{r}`", self.id),
                )
            }),
        }
    }

    /// Index of a robot joint by name (INVALID_ARGUMENT `joints` if absent).
    fn joint_index(&self, name: &str) -> ServiceResult<usize> {
        self.robot_joints
            .iter()
            .position(|j| j == name)
            .ok_or_else(|| {
                ServiceError::invalid(
                    "joints",
                    format!("robot `{}` has no joint `{name}`", self.robot),
                )
            })
    }
}

/// An open external-measurement feed of a session (see
/// [`Session::open_feed`]).
#[derive(Debug)]
pub struct Feed {
    session: Arc<Session>,
    index: Vec<usize>,
    record: Vec<f64>,
    feed: Option<TrackerFeed>,
    accepted: u64,
    dropped: u64,
}

impl Feed {
    /// The joints this feed names, in order.
    pub fn joints(&self) -> usize {
        self.index.len()
    }

    /// Queues positions (rad, one per named joint, already validated: the
    /// right count, no infinities; NaN = that joint is not tracked in this
    /// sample, so the robot's own reading is used). Newest wins; true when
    /// accepted.
    pub fn push(&mut self, position: &[f64]) -> bool {
        for (&i, &v) in self.index.iter().zip(position) {
            self.record[i] = v;
        }
        let ok = self.feed.as_mut().is_some_and(|f| f.push(&self.record));
        if ok {
            self.accepted += 1;
        } else {
            self.dropped += 1;
        }
        ok
    }

    /// Samples accepted and dropped so far.
    pub fn counts(&self) -> (u64, u64) {
        (self.accepted, self.dropped)
    }
}

impl Drop for Feed {
    fn drop(&mut self) {
        // The feed's end goes back for the next tracker.
        if let Some(f) = self.feed.take() {
            *self.session.tracker.locked() = Some(f);
        }
    }
}
