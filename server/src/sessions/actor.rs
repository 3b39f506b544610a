//! The per-session actor: one async task that owns the RT thread's
//! [`SessionHandle`]. It takes the session's control messages one at a
//! time (so a modulation is resolved against the parameters in force),
//! drains state frames to the watchers, keeps the snapshot Get/List
//! answer from, records the session's events, and, when the RT thread
//! ends, records the end, frees the robot and leaves the registry.

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use motion_engine::{Command, JointLimits, SessionHandle, SessionState, StopMode};
use motion_policy::{EffectiveParams, Modulation, Pattern, Policy};
use tokio::sync::{mpsc, oneshot};

use crate::error::{ServiceError, ServiceResult};
use crate::robots::RemoteSlot;
use crate::storage::Storage;
use crate::sync::Locked;

use super::envelope::{Envelope, check_limits};
use super::events::{EventLog, StatsView};
use super::session::Session;
use super::watch::Watched;

/// A request to the actor, with the channel for its answer.
#[derive(Debug)]
pub(super) enum Control {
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
    /// Another identity takes the robot over: stop with a hold.
    TakeOver {
        by: String,
        reply: oneshot::Sender<ServiceResult<()>>,
    },
}

/// Everything the actor task owns.
pub(super) struct Actor {
    pub(super) session: Arc<Session>,
    pub(super) handle: SessionHandle,
    /// A copy of the policy, off the RT thread, to resolve modulations
    /// against the parameters in force.
    pub(super) shadow: Policy,
    pub(super) pattern: Pattern,
    pub(super) envelope: Envelope,
    pub(super) limits: Vec<JointLimits>,
    pub(super) mapping: Vec<usize>,
    pub(super) controls: mpsc::Receiver<Control>,
    pub(super) events: EventLog,
    pub(super) storage: Storage,
    /// The remote robots' slots, freed when the session ends.
    pub(super) remotes: Vec<Arc<RemoteSlot>>,
    /// The leases of its remote robots (this daemon serves them while
    /// the session runs), released when the actor ends.
    pub(super) _leases: Vec<crate::nodes::LeaseGuard>,
    /// The recording (a recorded session).
    pub(super) record: Option<super::replay::RecordSink>,
    /// Its CPU share, given back when the actor ends.
    pub(super) _load: super::start::Load,
    /// CPU requested for the RT thread.
    pub(super) pinned_to: Option<usize>,
    /// The registry to leave at the end.
    pub(super) registry: Arc<Mutex<BTreeMap<String, Arc<Session>>>>,
    /// Last faults per robot (for the fleet view).
    pub(super) faults: Arc<Mutex<std::collections::HashMap<String, (i64, String)>>>,
    /// Per-robot totals of ended sessions, added to once it left the
    /// registry.
    pub(super) ended: super::EndedTotals,
    /// The dead-man switch fired (the stop is on its way).
    pub(super) released: bool,
}

impl Actor {
    pub(super) async fn run(mut self) {
        let mut frames = Vec::with_capacity(64);
        let mut last_state = self.handle.state();
        let mut reported = false;
        // While someone watches, the RT thread wakes this task after each
        // frame it publishes (an eventfd), so frames reach watchers at
        // once; without the signal they are polled every 1 ms. Otherwise
        // 5 ms is enough for the snapshot and the events.
        let frame_fd = self
            .handle
            .frame_signal()
            .cloned()
            .and_then(crate::link::watch_signal);
        let mut waking = false;
        loop {
            let watched = self
                .session
                .watchers
                .locked()
                .as_ref()
                .map_or(0, tokio::sync::broadcast::Sender::receiver_count)
                > 0;
            let woken = watched && frame_fd.is_some();
            if woken != waking {
                self.handle.wake_on_frames(woken);
                waking = woken;
            }
            let period = Duration::from_millis(if watched && !woken { 1 } else { 5 });
            tokio::select! {
                c = self.controls.recv() => {
                    if let Some(c) = c {
                        self.control(c);
                    }
                }
                () = tokio::time::sleep(period) => {}
                Some(()) = async {
                    match &frame_fd {
                        Some(fd) if woken => fd.readable().await.map(|mut g| g.clear_ready()).ok(),
                        _ => std::future::pending().await,
                    }
                } => {
                    if let Some(s) = self.handle.frame_signal() {
                        s.drain();
                    }
                }
            }
            self.publish(&mut frames);
            if let Some(r) = &mut self.record {
                r.drain(&mut self.handle, false);
            }
            let finished = self.handle.is_finished();
            let state = match (finished, self.handle.state()) {
                (_, SessionState::Faulted) => SessionState::Faulted,
                (true, _) => SessionState::Stopped,
                (false, s) => s,
            };
            self.check_keepalive();
            if !reported && self.handle.stats().ticks > 0 {
                reported = true;
                self.report_rt_grant();
            }
            if state != last_state {
                self.transition(last_state, state);
                last_state = state;
            }
            {
                let mut s = self.session.snapshot.locked();
                // After a stop request the RT thread may not have taken
                // the command yet: the session is stopping all the same.
                // The end state is shown by `finish`, once the end is
                // recorded: a client that sees a session ended finds its
                // end event, statistics and recording stored.
                if !finished {
                    s.state = match state {
                        SessionState::Starting | SessionState::Running | SessionState::Holding
                            if s.stopping =>
                        {
                            SessionState::Stopping
                        }
                        // The RT thread has ended, its thread not quite.
                        SessionState::Stopped | SessionState::Faulted => SessionState::Stopping,
                        other => other,
                    };
                }
                s.stats = StatsView::from(&self.handle.stats());
            }
            if finished {
                break;
            }
        }
        self.finish().await;
    }

    /// An attached session whose client is gone or silent stops with a
    /// hold (once).
    fn check_keepalive(&mut self) {
        use super::session::KeepAliveState;
        let Some(k) = &self.session.keepalive else {
            return;
        };
        if self.released {
            return;
        }
        let reason = match *k.state.locked() {
            KeepAliveState::Gone => "the attached client's stream ended",
            KeepAliveState::Until(t) if std::time::Instant::now() > t => {
                "no beat from the attached client within its keep-alive window"
            }
            KeepAliveState::Until(_) => return,
        };
        self.released = true;
        self.events.record(
            "client_lost",
            serde_json::json!({"reason": reason, "keepalive_s": k.window.as_secs_f64()}),
        );
        tracing::warn!(session = %self.session.id, reason, "attached session released: stopping with a hold");
        // An RT thread that ended already needs no stop.
        let _ = self.stop(StopMode::Hold);
    }

    fn stop(&mut self, mode: StopMode) -> ServiceResult<()> {
        self.events.record(
            "stop_requested",
            serde_json::json!({"mode": format!("{mode:?}")}),
        );
        let r = self.send(Command::Stop(mode));
        if r.is_ok() {
            let mut s = self.session.snapshot.locked();
            s.stopping = true;
            if s.state != SessionState::Stopped && s.state != SessionState::Faulted {
                s.state = SessionState::Stopping;
            }
        }
        r
    }

    /// Moves the RT thread's frames to the watchers.
    fn publish(&mut self, frames: &mut Vec<motion_engine::Frame>) {
        self.handle.drain_frames(frames);
        if let Some(f) = frames.last() {
            let mut s = self.session.snapshot.locked();
            s.member_phases.clone_from(&f.member_phases);
            s.frame_phase = f.phase;
            s.tick = f.tick;
        }
        if let Some(tx) = self.session.watchers.locked().as_ref() {
            for f in frames.drain(..) {
                // No receivers is fine; lagging receivers lose samples.
                let _ = tx.send(Watched::Frame(Arc::new(f)));
            }
        }
        frames.clear();
    }

    /// What the OS granted the RT thread, once (the thread itself never
    /// logs).
    fn report_rt_grant(&self) {
        let s = self.handle.stats();
        let id = &self.session.id;
        if s.realtime {
            tracing::info!(session = %id, cpu = ?s.cpu, "RT thread runs with SCHED_FIFO");
        } else {
            tracing::warn!(session = %id, cpu = ?s.cpu, "RT thread has no real-time priority (needs CAP_SYS_NICE or an rtprio limit): expect more lateness");
        }
        if let Some(want) = self.pinned_to
            && s.cpu != Some(want)
        {
            tracing::warn!(session = %id, cpu = want, "RT thread could not be pinned");
        }
        self.events.record(
            "rt",
            serde_json::json!({"sched_fifo": s.realtime, "cpu": s.cpu}),
        );
    }

    /// Events for a change of the engine's state.
    fn transition(&self, from: SessionState, to: SessionState) {
        let stats = self.handle.stats();
        match (from, to) {
            (_, SessionState::Holding) => {
                let cause = self.handle.hold_cause();
                let reason = match cause {
                    Some(motion_engine::HoldCause::LinkLost) => "the robot's link ended or broke",
                    Some(motion_engine::HoldCause::LeaseExpired) => {
                        "this daemon could not renew its lease on the robot in time (database unreachable, or another daemon took the robot); nothing is sent until it does"
                    }
                    _ => "no fresh measurement within the watchdog",
                };
                self.events.record(
                    "holding",
                    serde_json::json!({
                        "cause": cause.map_or("silent", motion_engine::HoldCause::as_str),
                        "reason": reason,
                        "stale_ticks": stats.stale_ticks,
                    }),
                );
            }
            (SessionState::Holding, _) => self.events.record("resumed", serde_json::json!({})),
            (_, SessionState::Stopping) => self.events.record("stopping", serde_json::json!({})),
            _ => {}
        }
    }

    /// The RT thread ended: record the end, free the robot, leave the
    /// registry (the history stays readable from SQLite).
    async fn finish(mut self) {
        self.controls.close();
        *self.session.watchers.locked() = None;
        for slot in &self.remotes {
            slot.detach(&self.session.id);
        }
        let stats = self.handle.stats();
        let end = if self.handle.state() == SessionState::Faulted {
            let fault = self
                .handle
                .fault()
                .map_or("unknown", motion_engine::Fault::as_str);
            tracing::error!(session = %self.session.id, ticks = stats.ticks, fault, "session faulted: the RT thread stopped the robot and ended");
            let what = (
                crate::storage::unix_ms(),
                format!("session `{}` faulted ({fault})", self.session.id),
            );
            let mut faults = self.faults.locked();
            for robot in self.session.robots() {
                faults.insert(robot.to_owned(), what.clone());
            }
            "faulted"
        } else {
            "stopped"
        };
        let view = StatsView::from(&stats);
        let mut detail = view.to_json();
        if let (Some(fault), Some(obj)) = (self.handle.fault(), detail.as_object_mut()) {
            obj.insert("fault".into(), fault.as_str().into());
        }
        self.events.record(end, detail);
        // Stored before the end is: a session seen ended can be replayed.
        if let Some(r) = self.record.take() {
            r.finish(&mut self.handle).await;
        }
        if let Err(e) = self
            .storage
            .end_session(self.session.db_id, end, &view.to_json().to_string())
            .await
        {
            tracing::warn!(session = %self.session.id, error = %e, "session end not recorded");
        }
        self.events.flush().await;
        self.session.snapshot.locked().state = if end == "faulted" {
            SessionState::Faulted
        } else {
            SessionState::Stopped
        };
        self.registry.locked().remove(&self.session.id);
        // After leaving the registry: a reader of the totals may miss this
        // session for a moment, but never counts it twice.
        let mut ended = self.ended.locked();
        for robot in self.session.robots() {
            let t = ended.entry(robot.to_owned()).or_default();
            t.ended_sessions += 1;
            t.add(&view);
        }
        drop(ended);
        tracing::info!(session = %self.session.id, ticks = stats.ticks, end, "session ended");
    }

    fn control(&mut self, c: Control) {
        match c {
            Control::Modulate {
                modulation,
                allow_clamping,
                reply,
            } => {
                let _ = reply.send(self.modulate(&modulation, allow_clamping));
            }
            Control::Stop { mode, reply } => {
                let _ = reply.send(self.stop(mode));
            }
            Control::TakeOver { by, reply } => {
                self.events
                    .record("taken_over", serde_json::json!({"by": by}));
                tracing::warn!(session = %self.session.id, by = %by, "session taken over: stopping with a hold");
                let _ = reply.send(self.stop(StopMode::Hold));
            }
            Control::Push {
                link,
                force,
                start_in,
                duration,
                reply,
            } => {
                self.events.record(
                    "perturbed",
                    serde_json::json!({
                        "push_link": self.session.links.get(link),
                        "force_n": force,
                        "start_in_s": start_in,
                        "duration_s": duration,
                    }),
                );
                let _ = reply.send(self.send(Command::Push {
                    start_in,
                    duration,
                    link,
                    force,
                }));
            }
            Control::Block {
                mask,
                start_in,
                duration,
                reply,
            } => {
                let joints: Vec<&String> = self
                    .session
                    .robot_joints
                    .iter()
                    .zip(&mask)
                    .filter_map(|(j, m)| m.then_some(j))
                    .collect();
                self.events.record(
                    "perturbed",
                    serde_json::json!({"block_joints": joints, "start_in_s": start_in, "duration_s": duration}),
                );
                let _ = reply.send(self.send(Command::Block {
                    start_in,
                    duration,
                    mask,
                }));
            }
        }
    }

    fn send(&mut self, command: Command) -> ServiceResult<()> {
        self.handle
            .send(command)
            .map_err(|e| ServiceError::FailedPrecondition(e.to_string()))
    }

    /// Resolves a modulation on the shadow policy, checks its limit cycle
    /// and sends the new targets; a refused one leaves everything as it was.
    fn modulate(
        &mut self,
        modulation: &Modulation,
        allow_clamping: bool,
    ) -> ServiceResult<EffectiveParams> {
        let targets = self.shadow.resolve(modulation)?;
        if !allow_clamping {
            check_limits(
                &targets,
                self.pattern.e0,
                self.pattern.k0(),
                &self.envelope,
                &self.limits,
                &self.mapping,
            )?;
        }
        self.send(Command::SetTargets {
            targets: targets.clone(),
            ramp: modulation.ramp,
        })?;
        self.shadow.set_targets(&targets, 0.0)?;
        self.session.snapshot.locked().targets = targets.clone();
        self.events.record(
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
    }
}
