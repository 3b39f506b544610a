//! `motion.v1.SessionService`: sessions on simulated and remote robots.
//!
//! Each session is an engine RT thread plus one async actor task that owns
//! its [`SessionHandle`]: it forwards commands, drains state frames into a
//! broadcast channel for watchers (a lagging watcher loses samples, never
//! slows the RT thread), keeps a snapshot for Get/List, and records the
//! session's events in SQLite through a writer task (never on the RT
//! thread). Modulations are resolved here, off the RT thread, and checked
//! against the joint limits on the new limit cycle before they are sent.
//!
//! Backends: a simulated robot gets its own rapier world per session
//! ([`HumanoidSim`], stepped inside the RT thread); a remote robot must be
//! linked ([`crate::robot_api`]) and is driven by one session at a time.

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use motion_engine::{
    Backend, Command, Frame, JointLimits, MonotonicClock, SessionConfig, SessionHandle,
    SessionState, SessionStats, StopMode, TrackerFeed, remote_backend, spawn, tracked,
};
use motion_policy::{
    EffectiveParams, Frequency, Modulation, Pattern, Policy, PolicyConfig, rollout,
};
use motion_proto::v1::{self, session_service_server::SessionService};
use motion_sim::{HumanoidSim, SimOptions};
use tokio::sync::{broadcast, mpsc, oneshot};
use tokio_stream::wrappers::ReceiverStream;
use tonic::{Request, Response, Status};

use crate::error::{ServiceError, ServiceResult};
use crate::robots::{Driven, RemoteSlot, RobotKind};
use crate::state::AppState;
use crate::storage::{EventRecord, Storage, unix_ms};
use crate::validate;

/// Largest push accepted, newtons.
const MAX_PUSH_N: f64 = 10_000.0;

/// Engine frames per second published to watchers (the RT thread's rate).
const FRAME_HZ: f64 = 250.0;
/// How long a start waits for a just-linked remote robot's first state.
const FIRST_STATE_WAIT: Duration = Duration::from_secs(1);
/// Samples buffered per watcher before it loses them (1 s at `FRAME_HZ`).
const WATCH_BUFFER: usize = 256;

/// What the actor needs to answer and check requests.
#[derive(Debug, Clone)]
struct Snapshot {
    state: SessionState,
    stats: SessionStats,
    targets: EffectiveParams,
}

/// A session as the service sees it.
#[derive(Debug)]
pub struct SessionEntry {
    id: String,
    robot: String,
    library: String,
    version: u32,
    tick_hz: f64,
    dof_names: Vec<String>,
    joints: Vec<String>,
    /// Every joint of the robot, in backend order (for perturbations).
    robot_joints: Vec<String>,
    /// Links of a simulated robot (for pushes); empty for remote robots.
    links: Vec<String>,
    simulated: bool,
    /// The external-measurement feed's end; taken while a feed stream is open.
    tracker: Mutex<Option<TrackerFeed>>,
    /// Row id in `sessions`.
    db_id: i64,
    /// Wall-clock time of tick 0, ns since the Unix epoch.
    origin_unix_ns: i64,
    control: mpsc::Sender<Control>,
    /// Taken (set to `None`) when the session ends, which ends every watch.
    samples: Mutex<Option<broadcast::Sender<Watched>>>,
    snapshot: Mutex<Snapshot>,
}

/// What watchers receive: state frames and, between them, events.
#[derive(Debug, Clone)]
enum Watched {
    Frame(Arc<Frame>),
    Event(Arc<EventRecord>),
}

#[derive(Debug)]
enum Control {
    Modulate {
        modulation: Modulation,
        allow_clamping: bool,
        reply: oneshot::Sender<ServiceResult<EffectiveParams>>,
    },
    Stop {
        mode: StopMode,
        reply: oneshot::Sender<ServiceResult<()>>,
    },
    Block {
        mask: Vec<bool>,
        start_in: f64,
        duration: f64,
        reply: oneshot::Sender<ServiceResult<()>>,
    },
    Push {
        link: usize,
        force: [f64; 3],
        start_in: f64,
        duration: f64,
        reply: oneshot::Sender<ServiceResult<()>>,
    },
}

/// All sessions of the daemon.
#[derive(Debug, Default)]
pub struct Sessions {
    map: Mutex<BTreeMap<String, Arc<SessionEntry>>>,
    /// Round-robin position in `--rt-cpus`.
    next_cpu: std::sync::atomic::AtomicUsize,
}

impl Sessions {
    fn get(&self, id: &str) -> ServiceResult<Arc<SessionEntry>> {
        let map = self
            .map
            .lock()
            .map_err(|_| ServiceError::Internal("session map poisoned".into()))?;
        map.get(id).cloned().ok_or(ServiceError::NotFound {
            kind: "session",
            name: id.into(),
        })
    }

    /// Whether a session that has not ended drives `robot`.
    pub fn running_on(&self, robot: &str) -> bool {
        self.map.lock().is_ok_and(|m| {
            m.values()
                .any(|e| e.robot == robot && !e.control.is_closed())
        })
    }

    /// Stops every running session with a hold and waits up to `timeout`.
    pub async fn shutdown(&self, timeout: Duration) {
        let entries: Vec<Arc<SessionEntry>> = match self.map.lock() {
            Ok(m) => m.values().cloned().collect(),
            Err(_) => return,
        };
        for e in &entries {
            let (tx, _rx) = oneshot::channel();
            let _ = e
                .control
                .send(Control::Stop {
                    mode: StopMode::Hold,
                    reply: tx,
                })
                .await;
        }
        let deadline = tokio::time::Instant::now() + timeout;
        for e in &entries {
            while !e.control.is_closed() && tokio::time::Instant::now() < deadline {
                tokio::time::sleep(Duration::from_millis(10)).await;
            }
        }
    }
}

/// Per-DOF envelope of the fitted pattern over one period (from an offline
/// rollout): `y − y_m` range and peak speed, used to predict the limit
/// cycle of a modulation.
#[derive(Debug, Clone)]
struct Envelope {
    lo: Vec<f64>,
    hi: Vec<f64>,
    speed: Vec<f64>,
}

fn envelope(pattern: &Pattern) -> ServiceResult<Envelope> {
    let dt = (0.02f64).min(0.05 / pattern.frequency_hz).max(1e-4);
    let mut p = Policy::new(
        pattern,
        &PolicyConfig {
            dt,
            ..PolicyConfig::default()
        },
    )?;
    let period = 1.0 / pattern.frequency_hz;
    let r = rollout(&mut p, 3.0 * period, None, &[])?;
    let n = pattern.dofs();
    let first = r.len() / 3;
    let mut env = Envelope {
        lo: vec![f64::INFINITY; n],
        hi: vec![f64::NEG_INFINITY; n],
        speed: vec![0.0; n],
    };
    for i in first..r.len() {
        let s = r.sample(i);
        for j in 0..n {
            let off = s.y[j] - pattern.midpoint[j];
            env.lo[j] = env.lo[j].min(off);
            env.hi[j] = env.hi[j].max(off);
            env.speed[j] = env.speed[j].max(s.ydot[j].abs());
        }
    }
    Ok(env)
}

/// Refuses targets whose limit cycle leaves a joint's range or speed.
fn check_limits(
    targets: &EffectiveParams,
    pattern: &Pattern,
    env: &Envelope,
    limits: &[JointLimits],
    mapping: &[usize],
) -> ServiceResult<()> {
    let amp = (targets.e0 / pattern.e0).sqrt();
    let tempo = targets.k / pattern.k0();
    for (j, &joint) in mapping.iter().enumerate() {
        let l = &limits[joint];
        let (lo, hi) = (
            targets.midpoint[j] + amp * env.lo[j],
            targets.midpoint[j] + amp * env.hi[j],
        );
        if lo < l.lower || hi > l.upper {
            return Err(ServiceError::FailedPrecondition(format!(
                "joint `{}`: the new limit cycle spans [{lo:.3}, {hi:.3}] rad, outside its limits [{:.3}, {:.3}] rad",
                l.name, l.lower, l.upper
            )));
        }
        let speed = amp * tempo * env.speed[j];
        if speed > l.max_velocity {
            return Err(ServiceError::FailedPrecondition(format!(
                "joint `{}`: the new limit cycle reaches {speed:.3} rad/s, above its limit {:.3} rad/s",
                l.name, l.max_velocity
            )));
        }
    }
    Ok(())
}

fn modulation_from_wire(m: &v1::Modulation) -> ServiceResult<Modulation> {
    let finite = |field: &str, v: Option<f64>| match v {
        Some(x) if !x.is_finite() => {
            Err(ServiceError::invalid(field, format!("{x} is not finite")))
        }
        other => Ok(other),
    };
    let frequency = match (
        finite("modulation.frequency_hz", m.frequency_hz)?,
        finite("modulation.frequency_scale", m.frequency_scale)?,
    ) {
        (Some(hz), _) => Some(Frequency::Hz(hz)),
        (None, Some(s)) => Some(Frequency::Scale(s)),
        (None, None) => None,
    };
    if !m.ramp_s.is_finite() || m.ramp_s < 0.0 {
        return Err(ServiceError::invalid(
            "modulation.ramp_s",
            "must be finite and >= 0",
        ));
    }
    Ok(Modulation {
        amplitude_scale: finite("modulation.amplitude_scale", m.amplitude_scale)?,
        frequency,
        midpoint_offset: (!m.midpoint_offset.is_empty()).then(|| m.midpoint_offset.clone()),
        alpha_u: finite("modulation.alpha_u", m.alpha_u)?,
        alpha_y: finite("modulation.alpha_y", m.alpha_y)?,
        ramp: m.ramp_s,
    })
}

fn state_to_wire(s: SessionState) -> v1::SessionState {
    match s {
        SessionState::Starting => v1::SessionState::Starting,
        SessionState::Running => v1::SessionState::Running,
        SessionState::Holding => v1::SessionState::Holding,
        SessionState::Stopping => v1::SessionState::Stopping,
        SessionState::Stopped => v1::SessionState::Stopped,
        SessionState::Faulted => v1::SessionState::Faulted,
    }
}

fn event_to_wire(e: &EventRecord) -> v1::SessionEvent {
    v1::SessionEvent {
        unix_ms: e.unix_ms,
        kind: e.kind.clone(),
        detail_json: e.detail_json.clone(),
    }
}

fn params_to_wire(p: &EffectiveParams) -> v1::Parameters {
    v1::Parameters {
        e0: p.e0,
        frequency_hz: p.k / std::f64::consts::TAU,
        midpoint: p.midpoint.clone(),
        alpha_u: p.alpha_u,
        alpha_y: p.alpha_y,
    }
}

impl SessionEntry {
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

    fn info(&self) -> v1::SessionInfo {
        let snap = match self.snapshot.lock() {
            Ok(s) => s.clone(),
            Err(p) => p.into_inner().clone(),
        };
        let s = snap.stats;
        v1::SessionInfo {
            id: self.id.clone(),
            robot: self.robot.clone(),
            library: self.library.clone(),
            version: self.version,
            state: state_to_wire(snap.state) as i32,
            phase: s.phase,
            tick_hz: self.tick_hz,
            parameters: Some(params_to_wire(&snap.targets)),
            stats: Some(v1::TickStats {
                ticks: s.ticks,
                missed: s.missed,
                clamped: s.clamped,
                dropped_samples: s.dropped_frames,
                lateness_p50_us: s.lateness.p50_ns as f64 / 1e3,
                lateness_p99_us: s.lateness.p99_ns as f64 / 1e3,
                lateness_max_us: s.lateness.max_ns as f64 / 1e3,
                compute_p99_us: s.compute.p99_ns as f64 / 1e3,
                realtime: s.realtime,
                stale_ticks: s.stale_ticks,
                tracking_error_max_rad: s.tracking_max,
                tracking_error_rms_rad: s.tracking_rms,
                cpu: s.cpu.map(|c| c as u32),
            }),
            dof_names: self.dof_names.clone(),
            joints: self.joints.clone(),
        }
    }
}

/// Writes a session's events in order, batching what piled up.
async fn write_events(storage: Storage, db_id: i64, mut rx: mpsc::UnboundedReceiver<EventRecord>) {
    let mut batch = Vec::new();
    while rx.recv_many(&mut batch, 64).await > 0 {
        if let Err(e) = storage.insert_events(db_id, &batch).await {
            tracing::warn!(session = db_id, error = %e, "session events not recorded");
        }
        batch.clear();
    }
}

fn stats_json(s: &SessionStats) -> serde_json::Value {
    serde_json::json!({
        "ticks": s.ticks,
        "missed": s.missed,
        "clamped": s.clamped,
        "dropped_frames": s.dropped_frames,
        "stale_ticks": s.stale_ticks,
        "lateness_p99_us": s.lateness.p99_ns as f64 / 1e3,
        "lateness_max_us": s.lateness.max_ns as f64 / 1e3,
        "tracking_error_max_rad": s.tracking_max,
        "tracking_error_rms_rad": s.tracking_rms,
        "realtime": s.realtime,
    })
}

/// Everything the actor task owns.
struct Actor {
    entry: Arc<SessionEntry>,
    handle: SessionHandle,
    shadow: Policy,
    pattern: Pattern,
    envelope: Envelope,
    limits: Vec<JointLimits>,
    mapping: Vec<usize>,
    controls: mpsc::Receiver<Control>,
    events: mpsc::UnboundedSender<EventRecord>,
    storage: Storage,
    /// The remote robot's slot, released when the session ends.
    remote: Option<Arc<RemoteSlot>>,
    /// CPU requested for the RT thread.
    pinned_to: Option<usize>,
}

impl Actor {
    fn event(&self, kind: &str, detail: serde_json::Value) {
        let record = EventRecord {
            unix_ms: unix_ms(),
            kind: kind.into(),
            detail_json: detail.to_string(),
        };
        if let Ok(guard) = self.entry.samples.lock()
            && let Some(tx) = guard.as_ref()
        {
            let _ = tx.send(Watched::Event(Arc::new(record.clone())));
        }
        let _ = self.events.send(record);
    }

    async fn run(mut self) {
        let mut frames = Vec::with_capacity(64);
        let mut last_state = self.handle.state();
        let mut reported = false;
        loop {
            // Frames reach watchers within ~1 ms while someone watches;
            // otherwise 5 ms is enough for the snapshot and the events.
            let watched = self
                .entry
                .samples
                .lock()
                .ok()
                .and_then(|g| g.as_ref().map(broadcast::Sender::receiver_count))
                .unwrap_or(0)
                > 0;
            let period = Duration::from_millis(if watched { 1 } else { 5 });
            tokio::select! {
                c = self.controls.recv() => {
                    if let Some(c) = c {
                        self.control(c);
                    }
                }
                () = tokio::time::sleep(period) => {}
            }
            self.handle.drain_frames(&mut frames);
            if let Ok(guard) = self.entry.samples.lock()
                && let Some(tx) = guard.as_ref()
            {
                for f in frames.drain(..) {
                    // No receivers is fine; lagging receivers lose samples.
                    let _ = tx.send(Watched::Frame(Arc::new(f)));
                }
            }
            frames.clear();
            let finished = self.handle.is_finished();
            let state = match (finished, self.handle.state()) {
                (_, SessionState::Faulted) => SessionState::Faulted,
                (true, _) => SessionState::Stopped,
                (false, s) => s,
            };
            if !reported && self.handle.stats().ticks > 0 {
                // What the OS granted the RT thread, once (the thread itself
                // never logs).
                reported = true;
                let s = self.handle.stats();
                if s.realtime {
                    tracing::info!(session = %self.entry.id, cpu = ?s.cpu, "RT thread runs with SCHED_FIFO");
                } else {
                    tracing::warn!(session = %self.entry.id, cpu = ?s.cpu, "RT thread has no real-time priority (needs CAP_SYS_NICE or an rtprio limit): expect more lateness");
                }
                if let Some(want) = self.pinned_to
                    && s.cpu != Some(want)
                {
                    tracing::warn!(session = %self.entry.id, cpu = want, "RT thread could not be pinned");
                }
                self.event(
                    "rt",
                    serde_json::json!({"sched_fifo": s.realtime, "cpu": s.cpu}),
                );
            }
            if state != last_state {
                let stats = self.handle.stats();
                match (last_state, state) {
                    (_, SessionState::Holding) => self.event(
                        "holding",
                        serde_json::json!({"reason": "no fresh measurement within the watchdog", "stale_ticks": stats.stale_ticks}),
                    ),
                    (SessionState::Holding, _) => self.event("resumed", serde_json::json!({})),
                    (_, SessionState::Stopping) => self.event("stopping", serde_json::json!({})),
                    _ => {}
                }
                last_state = state;
            }
            if let Ok(mut s) = self.entry.snapshot.lock() {
                s.state = state;
                s.stats = self.handle.stats();
            }
            if finished {
                break;
            }
        }
        self.controls.close();
        if let Ok(mut guard) = self.entry.samples.lock() {
            *guard = None;
        }
        if let Some(slot) = &self.remote
            && let Ok(mut d) = slot.driven.lock()
            && d.as_ref().is_some_and(|d| d.session_id == self.entry.id)
        {
            *d = None;
        }
        let stats = self.handle.stats();
        let end = if self.handle.state() == SessionState::Faulted {
            tracing::error!(session = %self.entry.id, ticks = stats.ticks, "the RT thread failed (panicked): session faulted, no more setpoints");
            "faulted"
        } else {
            "stopped"
        };
        self.event(end, stats_json(&stats));
        if let Err(e) = self
            .storage
            .end_session(self.entry.db_id, end, &stats_json(&stats).to_string())
            .await
        {
            tracing::warn!(session = %self.entry.id, error = %e, "session end not recorded");
        }
        tracing::info!(session = %self.entry.id, ticks = stats.ticks, end, "session ended");
    }

    fn control(&mut self, c: Control) {
        match c {
            Control::Modulate {
                modulation,
                allow_clamping,
                reply,
            } => {
                let result = (|| {
                    let targets = self.shadow.resolve(&modulation)?;
                    if !allow_clamping {
                        check_limits(
                            &targets,
                            &self.pattern,
                            &self.envelope,
                            &self.limits,
                            &self.mapping,
                        )?;
                    }
                    self.shadow.set_targets(&targets, 0.0)?;
                    self.handle
                        .send(Command::SetTargets {
                            targets: targets.clone(),
                            ramp: modulation.ramp,
                        })
                        .map_err(|e| ServiceError::FailedPrecondition(e.to_string()))?;
                    if let Ok(mut s) = self.entry.snapshot.lock() {
                        s.targets = targets.clone();
                    }
                    self.event(
                        "modulated",
                        serde_json::json!({
                            "e0": targets.e0,
                            "frequency_hz": targets.k / std::f64::consts::TAU,
                            "midpoint": targets.midpoint,
                            "alpha_u": targets.alpha_u,
                            "alpha_y": targets.alpha_y,
                            "ramp_s": modulation.ramp,
                            "allow_clamping": allow_clamping,
                        }),
                    );
                    Ok(targets)
                })();
                let _ = reply.send(result);
            }
            Control::Stop { mode, reply } => {
                self.event(
                    "stop_requested",
                    serde_json::json!({"mode": format!("{mode:?}")}),
                );
                let r = self
                    .handle
                    .send(Command::Stop(mode))
                    .map_err(|e| ServiceError::FailedPrecondition(e.to_string()));
                let _ = reply.send(r);
            }
            Control::Push {
                link,
                force,
                start_in,
                duration,
                reply,
            } => {
                self.event(
                    "perturbed",
                    serde_json::json!({
                        "push_link": self.entry.links.get(link),
                        "force_n": force,
                        "start_in_s": start_in,
                        "duration_s": duration,
                    }),
                );
                let r = self
                    .handle
                    .send(Command::Push {
                        start_in,
                        duration,
                        link,
                        force,
                    })
                    .map_err(|e| ServiceError::FailedPrecondition(e.to_string()));
                let _ = reply.send(r);
            }
            Control::Block {
                mask,
                start_in,
                duration,
                reply,
            } => {
                let joints: Vec<&String> = self
                    .entry
                    .robot_joints
                    .iter()
                    .zip(&mask)
                    .filter(|(_, m)| **m)
                    .map(|(j, _)| j)
                    .collect();
                self.event(
                    "perturbed",
                    serde_json::json!({"block_joints": joints, "start_in_s": start_in, "duration_s": duration}),
                );
                let r = self
                    .handle
                    .send(Command::Block {
                        start_in,
                        duration,
                        mask,
                    })
                    .map_err(|e| ServiceError::FailedPrecondition(e.to_string()));
                let _ = reply.send(r);
            }
        }
    }
}

/// The session service.
#[derive(Debug, Clone)]
pub struct SessionApi {
    state: AppState,
}

impl SessionApi {
    /// A service over `state`.
    pub fn new(state: AppState) -> Self {
        Self { state }
    }

    async fn start(&self, req: v1::StartSessionRequest) -> ServiceResult<v1::SessionInfo> {
        validate::name("robot", &req.robot)?;
        let robot = self
            .state
            .robots
            .resolve(&self.state.storage, &req.robot)
            .await?;
        let r = req
            .pattern
            .ok_or_else(|| ServiceError::invalid("pattern", "missing"))?;
        validate::name("pattern.library", &r.library)?;
        let version = (r.version != 0).then_some(r.version);
        let record = self
            .state
            .storage
            .get_pattern(&r.library, version)
            .await?
            .ok_or(ServiceError::NotFound {
                kind: "pattern",
                name: r.library.clone(),
            })?;
        let pattern = record.pattern;
        let tick_hz = if req.tick_hz == 0.0 {
            1000.0
        } else {
            req.tick_hz
        };
        if !(100.0..=2000.0).contains(&tick_hz) {
            return Err(ServiceError::invalid(
                "tick_hz",
                format!("{tick_hz} Hz is outside [100, 2000]"),
            ));
        }
        let limits = robot.limits();
        let mapping = map_dofs(&pattern, &req.mapping, &limits, &robot.name)?;
        let soft_start = req.soft_start_s.unwrap_or(1.0);
        if !soft_start.is_finite() || !(0.0..=30.0).contains(&soft_start) {
            return Err(ServiceError::invalid(
                "soft_start_s",
                "must lie in [0, 30] s",
            ));
        }
        let config = PolicyConfig {
            dt: 1.0 / tick_hz,
            ..PolicyConfig::default()
        };
        let mut policy = Policy::new(&pattern, &config)?;
        let mut shadow = policy.clone();
        let envelope = envelope(&pattern)?;
        let modulation = modulation_from_wire(&req.modulation.unwrap_or_default())?;
        let targets = shadow.resolve(&modulation)?;
        check_limits(&targets, &pattern, &envelope, &limits, &mapping)?;
        shadow.set_targets(&targets, 0.0)?;
        policy.set_targets(&targets, 0.0)?;

        // The backend. A remote robot must be linked, have reported a pose
        // (the soft start begins there) and be free.
        let (backend, remote, links, simulated): (Box<dyn Backend>, _, Vec<String>, bool) =
            match &robot.kind {
                RobotKind::Simulated(model) => {
                    let sim = HumanoidSim::new(model, &SimOptions::default(), 1.0 / tick_hz)
                        .map_err(|e| ServiceError::Internal(format!("simulator: {e}")))?;
                    (Box::new(sim), None, model.links().to_vec(), true)
                }
                RobotKind::Remote(slot) => {
                    if !slot.connected() {
                        return Err(ServiceError::FailedPrecondition(format!(
                            "robot `{}` is not connected (no RobotService.Link open)",
                            robot.name
                        )));
                    }
                    if let Some(other) = slot.session_id() {
                        return Err(ServiceError::FailedPrecondition(format!(
                            "robot `{}` is driven by session `{other}`",
                            robot.name
                        )));
                    }
                    let pose = slot.first_pose(FIRST_STATE_WAIT).await.ok_or_else(|| {
                        ServiceError::FailedPrecondition(format!(
                            "robot `{}` has not reported a joint state within {} s of linking",
                            robot.name,
                            FIRST_STATE_WAIT.as_secs_f64()
                        ))
                    })?;
                    let (be, ends) = remote_backend(limits.clone(), pose);
                    (Box::new(be), Some((slot.clone(), ends)), Vec::new(), false)
                }
            };
        let db_id = self
            .state
            .storage
            .insert_session(&robot.name, &record.library, record.version, tick_hz)
            .await?;
        let id = format!("s{db_id}");
        let remote = if let Some((slot, ends)) = remote {
            let mut driven = slot
                .driven
                .lock()
                .map_err(|_| ServiceError::Internal("robot slot poisoned".into()))?;
            if let Some(d) = driven.as_ref() {
                return Err(ServiceError::FailedPrecondition(format!(
                    "robot `{}` is driven by session `{}`",
                    robot.name, d.session_id
                )));
            }
            *driven = Some(Driven {
                session_id: id.clone(),
                ends,
                fresh_link: true,
            });
            drop(driven);
            Some(slot)
        } else {
            None
        };
        // Every session accepts external measurements (FeedMeasurements).
        let (backend, tracker) = tracked(backend, self.state.config.link_watchdog_s);
        let frame_every = (tick_hz / FRAME_HZ).round().max(1.0) as u32;
        let session_config = SessionConfig {
            name: id.clone(),
            mapping: mapping.clone(),
            soft_start,
            frame_every,
            realtime: true,
            watchdog: self.state.config.link_watchdog_s,
            cpu: {
                let cpus = &self.state.config.rt_cpus;
                (!cpus.is_empty()).then(|| {
                    let i = self
                        .state
                        .sessions
                        .next_cpu
                        .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    cpus[i % cpus.len()]
                })
            },
            ..SessionConfig::default()
        };
        let pinned_to = session_config.cpu;
        let clock = MonotonicClock::new();
        let origin_unix_ns = unix_ns_at(clock.origin());
        let handle = match spawn(policy, backend, clock, session_config) {
            Ok(h) => h,
            Err(e) => {
                if let Some(slot) = &remote
                    && let Ok(mut d) = slot.driven.lock()
                {
                    *d = None;
                }
                return Err(ServiceError::Internal(e.to_string()));
            }
        };
        let (control, controls) = mpsc::channel(16);
        let (samples, _) = broadcast::channel(256);
        let entry = Arc::new(SessionEntry {
            id: id.clone(),
            robot: robot.name.clone(),
            library: record.library.clone(),
            version: record.version,
            tick_hz,
            dof_names: pattern.dof_names.clone(),
            joints: mapping.iter().map(|&j| limits[j].name.clone()).collect(),
            robot_joints: limits.iter().map(|l| l.name.clone()).collect(),
            links,
            simulated,
            tracker: Mutex::new(Some(tracker)),
            db_id,
            origin_unix_ns,
            control,
            samples: Mutex::new(Some(samples)),
            snapshot: Mutex::new(Snapshot {
                state: handle.state(),
                stats: handle.stats(),
                targets: targets.clone(),
            }),
        });
        self.state
            .sessions
            .map
            .lock()
            .map_err(|_| ServiceError::Internal("session map poisoned".into()))?
            .insert(id.clone(), entry.clone());
        let (events, events_rx) = mpsc::unbounded_channel();
        tokio::spawn(write_events(self.state.storage.clone(), db_id, events_rx));
        let actor = Actor {
            entry: entry.clone(),
            handle,
            shadow,
            pattern,
            envelope,
            limits,
            mapping,
            controls,
            events,
            storage: self.state.storage.clone(),
            remote,
            pinned_to,
        };
        actor.event(
            "started",
            serde_json::json!({
                "robot": robot.name,
                "library": record.library,
                "version": record.version,
                "tick_hz": tick_hz,
                "soft_start_s": soft_start,
                "dofs": entry.dof_names,
                "joints": entry.joints,
                "e0": targets.e0,
                "frequency_hz": targets.k / std::f64::consts::TAU,
            }),
        );
        tokio::spawn(actor.run());
        tracing::info!(session = %id, robot = %robot.name, library = %record.library, version = record.version, tick_hz, "session started");
        Ok(entry.info())
    }
}

/// Maps pattern DOFs onto robot joints: explicitly, or by equal names.
fn map_dofs(
    pattern: &Pattern,
    mapping: &[v1::DofMapping],
    limits: &[JointLimits],
    robot: &str,
) -> ServiceResult<Vec<usize>> {
    let joint = |name: &str| limits.iter().position(|l| l.name == name);
    let out: Vec<usize> = if mapping.is_empty() {
        pattern
            .dof_names
            .iter()
            .map(|d| {
                joint(d).ok_or_else(|| {
                    ServiceError::invalid(
                        "mapping",
                        format!(
                            "robot `{robot}` has no joint named `{d}`; give an explicit mapping"
                        ),
                    )
                })
            })
            .collect::<ServiceResult<_>>()?
    } else {
        if mapping.len() != pattern.dofs() {
            return Err(ServiceError::invalid(
                "mapping",
                format!(
                    "{} entries for {} pattern DOFs",
                    mapping.len(),
                    pattern.dofs()
                ),
            ));
        }
        pattern
            .dof_names
            .iter()
            .map(|d| {
                let m = mapping.iter().find(|m| &m.dof == d).ok_or_else(|| {
                    ServiceError::invalid("mapping", format!("pattern DOF `{d}` is not mapped"))
                })?;
                joint(&m.joint).ok_or_else(|| {
                    ServiceError::invalid(
                        "mapping",
                        format!("robot `{robot}` has no joint `{}`", m.joint),
                    )
                })
            })
            .collect::<ServiceResult<_>>()?
    };
    let mut sorted = out.clone();
    sorted.sort_unstable();
    if let Some(w) = sorted.windows(2).find(|w| w[0] == w[1]) {
        return Err(ServiceError::invalid(
            "mapping",
            format!("two DOFs drive joint `{}`", limits[w[0]].name),
        ));
    }
    Ok(out)
}

type WatchStream = ReceiverStream<Result<v1::WatchSessionResponse, Status>>;

impl SessionApi {
    /// Serves one external-measurement feed (see `FeedMeasurements`).
    async fn feed(
        &self,
        mut inbound: tonic::Streaming<v1::FeedMeasurementsRequest>,
    ) -> ServiceResult<v1::FeedMeasurementsResponse> {
        let first = inbound
            .message()
            .await
            .map_err(|e| ServiceError::invalid("stream", e.message().to_owned()))?
            .ok_or_else(|| ServiceError::invalid("id", "empty stream"))?;
        let entry = self.state.sessions.get(&first.id)?;
        if first.joints.is_empty() {
            return Err(ServiceError::invalid("joints", "name at least one joint"));
        }
        let mut index = Vec::with_capacity(first.joints.len());
        for name in &first.joints {
            let i = entry.joint_index(name)?;
            if index.contains(&i) {
                return Err(ServiceError::invalid("joints", format!("`{name}` repeats")));
            }
            index.push(i);
        }
        let mut feed = entry
            .tracker
            .lock()
            .map_err(|_| ServiceError::Internal("tracker slot poisoned".into()))?
            .take()
            .ok_or_else(|| {
                ServiceError::FailedPrecondition(format!(
                    "session `{}` already has a measurement feed open",
                    entry.id
                ))
            })?;
        let mut record = vec![f64::NAN; entry.robot_joints.len()];
        let (mut accepted, mut dropped) = (0u64, 0u64);
        let mut apply = |position: &[f64], feed: &mut TrackerFeed| -> ServiceResult<()> {
            if position.is_empty() {
                return Ok(());
            }
            if position.len() != index.len() {
                return Err(ServiceError::invalid(
                    "position",
                    format!("{} values for {} joints", position.len(), index.len()),
                ));
            }
            if position.iter().any(|v| !v.is_finite()) {
                return Err(ServiceError::invalid("position", "values must be finite"));
            }
            for (&i, &v) in index.iter().zip(position) {
                record[i] = v;
            }
            if feed.push(&record) {
                accepted += 1;
            } else {
                dropped += 1;
            }
            Ok(())
        };
        let mut result = apply(&first.position, &mut feed);
        while result.is_ok() {
            match inbound.message().await {
                Ok(Some(m)) => {
                    if !m.id.is_empty() || !m.joints.is_empty() {
                        result = Err(ServiceError::invalid(
                            "id",
                            "only the first message names the session and joints",
                        ));
                    } else {
                        result = apply(&m.position, &mut feed);
                    }
                }
                Ok(None) => break,
                Err(e) => {
                    result = Err(ServiceError::invalid("stream", e.message().to_owned()));
                }
            }
        }
        // The feed's end goes back for the next tracker.
        if let Ok(mut slot) = entry.tracker.lock() {
            *slot = Some(feed);
        }
        result?;
        Ok(v1::FeedMeasurementsResponse { accepted, dropped })
    }
}

#[tonic::async_trait]
impl SessionService for SessionApi {
    #[tracing::instrument(skip_all)]
    async fn start_session(
        &self,
        request: Request<v1::StartSessionRequest>,
    ) -> Result<Response<v1::StartSessionResponse>, Status> {
        let info = self.start(request.into_inner()).await?;
        Ok(Response::new(v1::StartSessionResponse {
            session: Some(info),
        }))
    }

    #[tracing::instrument(skip_all, fields(id = %request.get_ref().id))]
    async fn stop_session(
        &self,
        request: Request<v1::StopSessionRequest>,
    ) -> Result<Response<v1::StopSessionResponse>, Status> {
        let req = request.into_inner();
        let entry = self.state.sessions.get(&req.id)?;
        let mode = match v1::StopMode::try_from(req.mode) {
            Ok(v1::StopMode::Unspecified | v1::StopMode::Hold) => StopMode::Hold,
            Ok(v1::StopMode::EndOfCycle) => StopMode::EndOfCycle,
            Ok(v1::StopMode::Decay) => {
                if !req.decay_s.is_finite() || !(0.0..=60.0).contains(&req.decay_s) {
                    return Err(ServiceError::invalid("decay_s", "must lie in [0, 60] s").into());
                }
                StopMode::Decay {
                    seconds: req.decay_s,
                }
            }
            Err(_) => {
                return Err(ServiceError::invalid(
                    "mode",
                    format!("unknown stop mode {}", req.mode),
                )
                .into());
            }
        };
        entry.request(|reply| Control::Stop { mode, reply }).await?;
        Ok(Response::new(v1::StopSessionResponse {
            session: Some(entry.info()),
        }))
    }

    async fn get_session(
        &self,
        request: Request<v1::GetSessionRequest>,
    ) -> Result<Response<v1::GetSessionResponse>, Status> {
        let entry = self.state.sessions.get(&request.into_inner().id)?;
        Ok(Response::new(v1::GetSessionResponse {
            session: Some(entry.info()),
        }))
    }

    async fn list_sessions(
        &self,
        _request: Request<v1::ListSessionsRequest>,
    ) -> Result<Response<v1::ListSessionsResponse>, Status> {
        let entries: Vec<Arc<SessionEntry>> = self
            .state
            .sessions
            .map
            .lock()
            .map_err(|_| ServiceError::Internal("session map poisoned".into()))?
            .values()
            .cloned()
            .collect();
        Ok(Response::new(v1::ListSessionsResponse {
            sessions: entries.iter().map(|e| e.info()).collect(),
        }))
    }

    type WatchSessionStream = WatchStream;

    #[tracing::instrument(skip_all, fields(id = %request.get_ref().id))]
    async fn watch_session(
        &self,
        request: Request<v1::WatchSessionRequest>,
    ) -> Result<Response<WatchStream>, Status> {
        let req = request.into_inner();
        let entry = self.state.sessions.get(&req.id)?;
        let rate = if req.rate_hz == 0.0 {
            50.0
        } else {
            req.rate_hz
        };
        if !rate.is_finite() || rate <= 0.0 || rate > FRAME_HZ {
            return Err(
                ServiceError::invalid("rate_hz", format!("must lie in (0, {FRAME_HZ}]")).into(),
            );
        }
        let subscribed = entry
            .samples
            .lock()
            .ok()
            .and_then(|g| g.as_ref().map(broadcast::Sender::subscribe));
        let Some(mut rx) = subscribed else {
            return Err(ServiceError::FailedPrecondition(format!(
                "session `{}` has ended",
                req.id
            ))
            .into());
        };
        // ~1 s of samples at the full frame rate; beyond that a watcher
        // that does not read loses samples (counted) and this task never
        // waits, so it ends as soon as the session does.
        let (tx, out) = mpsc::channel(WATCH_BUFFER);
        let origin_unix_ns = entry.origin_unix_ns;
        tokio::spawn(async move {
            let period = 1.0 / rate;
            let mut next_t = f64::NEG_INFINITY;
            let mut lost = 0u64;
            let mut events = Vec::new();
            loop {
                match rx.recv().await {
                    Ok(Watched::Event(e)) => events.push(event_to_wire(&e)),
                    Ok(Watched::Frame(f)) => {
                        if f.t + 1e-9 < next_t {
                            continue;
                        }
                        next_t = f.t + period;
                        let msg = v1::WatchSessionResponse {
                            t: f.t,
                            tick: f.tick,
                            phase: f.phase,
                            energy: f.energy,
                            state: state_to_wire(f.state) as i32,
                            y: f.y.clone(),
                            ydot: f.ydot.clone(),
                            measured: f.measured.clone(),
                            setpoint: f.setpoint.clone(),
                            lost,
                            tick_unix_ns: origin_unix_ns.saturating_add((f.t * 1e9).round() as i64),
                            parameters: Some(params_to_wire(&f.params)),
                            events: std::mem::take(&mut events),
                        };
                        match tx.try_send(Ok(msg)) {
                            Ok(()) => {}
                            Err(mpsc::error::TrySendError::Full(_)) => lost += 1,
                            Err(mpsc::error::TrySendError::Closed(_)) => return, // the watcher left
                        }
                    }
                    Err(broadcast::error::RecvError::Lagged(n)) => lost += n,
                    Err(broadcast::error::RecvError::Closed) => return,
                }
            }
        });
        Ok(Response::new(ReceiverStream::new(out)))
    }

    #[tracing::instrument(skip_all, fields(id = %request.get_ref().id))]
    async fn modulate_session(
        &self,
        request: Request<v1::ModulateSessionRequest>,
    ) -> Result<Response<v1::ModulateSessionResponse>, Status> {
        let req = request.into_inner();
        let entry = self.state.sessions.get(&req.id)?;
        let modulation = modulation_from_wire(&req.modulation.unwrap_or_default())?;
        let allow_clamping = req.allow_clamping;
        let targets = entry
            .request(|reply| Control::Modulate {
                modulation,
                allow_clamping,
                reply,
            })
            .await?;
        Ok(Response::new(v1::ModulateSessionResponse {
            parameters: Some(params_to_wire(&targets)),
        }))
    }

    #[tracing::instrument(skip_all)]
    async fn feed_measurements(
        &self,
        request: Request<tonic::Streaming<v1::FeedMeasurementsRequest>>,
    ) -> Result<Response<v1::FeedMeasurementsResponse>, Status> {
        let summary = self.feed(request.into_inner()).await?;
        Ok(Response::new(summary))
    }

    async fn list_session_events(
        &self,
        request: Request<v1::ListSessionEventsRequest>,
    ) -> Result<Response<v1::ListSessionEventsResponse>, Status> {
        let id = request.into_inner().id;
        let not_found = || ServiceError::NotFound {
            kind: "session",
            name: id.clone(),
        };
        let db_id: i64 = id
            .strip_prefix('s')
            .and_then(|n| n.parse().ok())
            .ok_or_else(not_found)?;
        if !self
            .state
            .storage
            .session_exists(db_id)
            .await
            .map_err(ServiceError::from)?
        {
            return Err(not_found().into());
        }
        let events = self
            .state
            .storage
            .list_events(db_id)
            .await
            .map_err(ServiceError::from)?;
        Ok(Response::new(v1::ListSessionEventsResponse {
            events: events.into_iter().map(|e| event_to_wire(&e)).collect(),
        }))
    }

    #[tracing::instrument(skip_all, fields(id = %request.get_ref().id))]
    async fn perturb_session(
        &self,
        request: Request<v1::PerturbSessionRequest>,
    ) -> Result<Response<v1::PerturbSessionResponse>, Status> {
        let req = request.into_inner();
        let entry = self.state.sessions.get(&req.id)?;
        for (field, v) in [
            ("start_in_s", req.start_in_s),
            ("duration_s", req.duration_s),
        ] {
            if !v.is_finite() || !(0.0..=600.0).contains(&v) {
                return Err(ServiceError::invalid(field, "must lie in [0, 600] s").into());
            }
        }
        if !entry.simulated {
            return Err(ServiceError::FailedPrecondition(format!(
                "session `{}` drives a remote robot; perturbations apply to simulated robots (a remote robot's own measurements already feed the policy)",
                req.id
            ))
            .into());
        }
        let (start_in, duration) = (req.start_in_s, req.duration_s);
        if !req.push_link.is_empty() {
            if !req.joints.is_empty() {
                return Err(ServiceError::invalid(
                    "joints",
                    "give either joints to block or a link to push, not both",
                )
                .into());
            }
            let link = entry
                .links
                .iter()
                .position(|l| *l == req.push_link)
                .ok_or_else(|| {
                    ServiceError::invalid(
                        "push_link",
                        format!("robot `{}` has no link `{}`", entry.robot, req.push_link),
                    )
                })?;
            let force: [f64; 3] = req.force_n.as_slice().try_into().map_err(|_| {
                ServiceError::invalid(
                    "force_n",
                    format!("{} values; give x, y, z in newtons", req.force_n.len()),
                )
            })?;
            if force.iter().any(|f| !f.is_finite() || f.abs() > MAX_PUSH_N) {
                return Err(ServiceError::invalid(
                    "force_n",
                    format!("each component must be finite and within ±{MAX_PUSH_N} N"),
                )
                .into());
            }
            entry
                .request(|reply| Control::Push {
                    link,
                    force,
                    start_in,
                    duration,
                    reply,
                })
                .await?;
            return Ok(Response::new(v1::PerturbSessionResponse {}));
        }
        if !req.force_n.is_empty() {
            return Err(ServiceError::invalid("force_n", "only with push_link").into());
        }
        let mut mask = vec![false; entry.robot_joints.len()];
        if req.joints.is_empty() {
            return Err(ServiceError::invalid(
                "joints",
                "name at least one joint to block (or a push_link)",
            )
            .into());
        }
        for name in &req.joints {
            let i = entry.joint_index(name)?;
            mask[i] = true;
        }
        entry
            .request(|reply| Control::Block {
                mask,
                start_in,
                duration,
                reply,
            })
            .await?;
        Ok(Response::new(v1::PerturbSessionResponse {}))
    }
}

/// `at` (an instant in the past or now) on the wall clock, ns since the
/// Unix epoch.
fn unix_ns_at(at: std::time::Instant) -> i64 {
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap_or_default();
    now.saturating_sub(at.elapsed()).as_nanos() as i64
}
