//! `motion.v1.SessionService`: sessions on the built-in simulated robot.
//!
//! Each session is an engine RT thread plus one async actor task that owns
//! its [`SessionHandle`]: it forwards commands, drains state frames into a
//! broadcast channel for watchers (a lagging watcher loses samples, never
//! slows the RT thread), and keeps a snapshot for Get/List. Modulations are
//! resolved here, off the RT thread, and checked against the joint limits
//! on the new limit cycle before they are sent.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use motion_engine::{
    Command, Frame, JointLimits, KinematicRobot, MonotonicClock, SessionConfig, SessionHandle,
    SessionState, SessionStats, StopMode, spawn,
};
use motion_policy::{
    EffectiveParams, Frequency, Modulation, Pattern, Policy, PolicyConfig, rollout,
};
use motion_proto::v1::{self, session_service_server::SessionService};
use tokio::sync::{broadcast, mpsc, oneshot};
use tokio_stream::wrappers::ReceiverStream;
use tonic::{Request, Response, Status};

use crate::error::{ServiceError, ServiceResult};
use crate::sim::{SIM_ROBOT, sim_joints};
use crate::state::AppState;
use crate::validate;

/// Engine frames per second published to watchers (the RT thread's rate).
const FRAME_HZ: f64 = 250.0;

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
    control: mpsc::Sender<Control>,
    /// Taken (set to `None`) when the session ends, which ends every watch.
    samples: Mutex<Option<broadcast::Sender<Arc<Frame>>>>,
    snapshot: Mutex<Snapshot>,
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
}

/// All sessions of the daemon.
#[derive(Debug, Default)]
pub struct Sessions {
    map: Mutex<BTreeMap<String, Arc<SessionEntry>>>,
    next: AtomicU64,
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
            }),
            dof_names: self.dof_names.clone(),
            joints: self.joints.clone(),
        }
    }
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
}

impl Actor {
    async fn run(mut self) {
        let mut tick = tokio::time::interval(Duration::from_millis(5));
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
        let mut frames = Vec::with_capacity(64);
        loop {
            tokio::select! {
                c = self.controls.recv() => {
                    if let Some(c) = c {
                        self.control(c);
                    }
                }
                _ = tick.tick() => {}
            }
            self.handle.drain_frames(&mut frames);
            if let Ok(guard) = self.entry.samples.lock()
                && let Some(tx) = guard.as_ref()
            {
                for f in frames.drain(..) {
                    // No receivers is fine; lagging receivers lose samples.
                    let _ = tx.send(Arc::new(f));
                }
            }
            frames.clear();
            let finished = self.handle.is_finished();
            if let Ok(mut s) = self.entry.snapshot.lock() {
                s.state = if finished {
                    SessionState::Stopped
                } else {
                    self.handle.state()
                };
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
        tracing::info!(session = %self.entry.id, ticks = self.handle.stats().ticks, "session ended");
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
                    Ok(targets)
                })();
                let _ = reply.send(result);
            }
            Control::Stop { mode, reply } => {
                let r = self
                    .handle
                    .send(Command::Stop(mode))
                    .map_err(|e| ServiceError::FailedPrecondition(e.to_string()));
                let _ = reply.send(r);
            }
            Control::Block {
                mask,
                start_in,
                duration,
                reply,
            } => {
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
        if req.robot != SIM_ROBOT {
            return Err(ServiceError::NotFound {
                kind: "robot",
                name: req.robot,
            });
        }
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
        let limits = sim_joints();
        let mapping: Vec<usize> = if req.mapping.is_empty() {
            pattern
                .dof_names
                .iter()
                .map(|d| {
                    limits.iter().position(|l| &l.name == d).ok_or_else(|| {
                        ServiceError::invalid(
                            "mapping",
                            format!("no joint named `{d}`; give an explicit mapping"),
                        )
                    })
                })
                .collect::<ServiceResult<_>>()?
        } else {
            if req.mapping.len() != pattern.dofs() {
                return Err(ServiceError::invalid(
                    "mapping",
                    format!(
                        "{} entries for {} pattern DOFs",
                        req.mapping.len(),
                        pattern.dofs()
                    ),
                ));
            }
            pattern
                .dof_names
                .iter()
                .map(|d| {
                    let m = req.mapping.iter().find(|m| &m.dof == d).ok_or_else(|| {
                        ServiceError::invalid("mapping", format!("pattern DOF `{d}` is not mapped"))
                    })?;
                    limits
                        .iter()
                        .position(|l| l.name == m.joint)
                        .ok_or_else(|| {
                            ServiceError::invalid(
                                "mapping",
                                format!("robot `sim` has no joint `{}`", m.joint),
                            )
                        })
                })
                .collect::<ServiceResult<_>>()?
        };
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

        let n = self.state.sessions.next.fetch_add(1, Ordering::Relaxed) + 1;
        let id = format!("s{n}");
        let frame_every = (tick_hz / FRAME_HZ).round().max(1.0) as u32;
        // The simulated robot starts with every joint at 0 rad (in range).
        let home = limits
            .iter()
            .map(|l| 0.0f64.clamp(l.lower, l.upper))
            .collect();
        let robot = KinematicRobot::new(limits.clone(), home);
        let session_config = SessionConfig {
            name: id.clone(),
            mapping: mapping.clone(),
            soft_start,
            frame_every,
            realtime: true,
            ..SessionConfig::default()
        };
        let handle = spawn(policy, robot, MonotonicClock::new(), session_config)
            .map_err(|e| ServiceError::Internal(e.to_string()))?;
        let (control, controls) = mpsc::channel(16);
        let (samples, _) = broadcast::channel(256);
        let entry = Arc::new(SessionEntry {
            id: id.clone(),
            robot: SIM_ROBOT.into(),
            library: record.library.clone(),
            version: record.version,
            tick_hz,
            dof_names: pattern.dof_names.clone(),
            joints: mapping.iter().map(|&j| limits[j].name.clone()).collect(),
            control,
            samples: Mutex::new(Some(samples)),
            snapshot: Mutex::new(Snapshot {
                state: handle.state(),
                stats: handle.stats(),
                targets,
            }),
        });
        self.state
            .sessions
            .map
            .lock()
            .map_err(|_| ServiceError::Internal("session map poisoned".into()))?
            .insert(id.clone(), entry.clone());
        let actor = Actor {
            entry: entry.clone(),
            handle,
            shadow,
            pattern,
            envelope,
            limits,
            mapping,
            controls,
        };
        tokio::spawn(actor.run());
        tracing::info!(session = %id, library = %record.library, version = record.version, tick_hz, "session started");
        Ok(entry.info())
    }
}

type WatchStream = ReceiverStream<Result<v1::WatchSessionResponse, Status>>;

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
        let (tx, out) = mpsc::channel(64);
        tokio::spawn(async move {
            let period = 1.0 / rate;
            let mut next_t = f64::NEG_INFINITY;
            let mut lost = 0u64;
            loop {
                match rx.recv().await {
                    Ok(f) => {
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
                        };
                        if tx.send(Ok(msg)).await.is_err() {
                            return; // the watcher left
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
        let joints = sim_joints();
        let mut mask = vec![false; joints.len()];
        if req.joints.is_empty() {
            return Err(ServiceError::invalid("joints", "name at least one joint").into());
        }
        for name in &req.joints {
            let i = joints.iter().position(|j| &j.name == name).ok_or_else(|| {
                ServiceError::invalid("joints", format!("robot `sim` has no joint `{name}`"))
            })?;
            mask[i] = true;
        }
        let (start_in, duration) = (req.start_in_s, req.duration_s);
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
