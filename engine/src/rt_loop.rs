//! The RT loop: one session's ticks on its own thread, as a short sequence
//! of named steps (see [`RtLoop::tick`]). The timing contract and the
//! states are described in [`session`](crate::session); the state machine
//! itself is [`Mode`].

use std::iter::Peekable;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

use motion_policy::Policy;
use rtrb::{Consumer, Producer};

use crate::backend::Backend;
use crate::clock::{Clock, PaceWindow};
use crate::command::Command;
use crate::config::SessionConfig;
use crate::frame::{FrameLayout, FrameSource};
use crate::handle::Shared;
use crate::mode::{Blend, Mode, RESUME_BLEND, STOPPED_SPEED, StopStep, plan_deceleration};
use crate::record::RtRecorder;
use crate::safety::{JointLimits, SafetyFilter};
use crate::state::{Fault, HoldCause, SessionState, SessionStatus};

/// The RT side of a session's queues.
pub(crate) struct Queues {
    /// Commands from the handle.
    pub(crate) commands: Consumer<Command>,
    /// Consumed commands, back to the handle to be freed there.
    pub(crate) garbage: Producer<Command>,
    /// Frame records to the handle.
    pub(crate) frames: Producer<f64>,
    /// Record entries to the handle (a recorded session).
    pub(crate) record: Option<Producer<f64>>,
}

/// Working buffers, allocated once before the first tick. Per backend
/// joint unless said otherwise.
struct Buffers {
    /// Measured positions as read, rad.
    joint_meas: Vec<f64>,
    /// Measured positions per pattern DOF, rad.
    measured: Vec<f64>,
    /// The plan of this tick before the safety filter: positions (rad) and
    /// velocities (rad/s).
    desired: Vec<f64>,
    desired_v: Vec<f64>,
    /// The filtered output of the last tick: positions (rad) and velocities
    /// (rad/s).
    out_pos: Vec<f64>,
    out_vel: Vec<f64>,
    /// Where the blend in progress started, rad.
    blend_from: Vec<f64>,
    /// A hold stop's setpoint speed (rad/s) and its decay factor per tick.
    hold_vel: Vec<f64>,
    hold_decay: Vec<f64>,
    /// Joint ranges `(lower, upper)`, rad.
    bounds: Vec<(f64, f64)>,
    /// Plausible measurement ranges `(lower, upper)`, rad.
    plausible: Vec<(f64, f64)>,
    /// The joint's measurement this tick was finite and plausible.
    joint_ok: Vec<bool>,
    /// One frame record.
    record: Vec<f64>,
}

/// What a tick's measurements and the link said.
#[derive(Debug, Clone, Copy)]
struct Input {
    /// A fresh, finite measurement arrived this tick.
    fresh: bool,
    /// Nothing fresh for longer than the watchdog since the later of the
    /// last fresh measurement and the link coming up.
    silent: bool,
    /// The backend reports its link lost (or lost and back since the last
    /// tick).
    link_lost: bool,
    /// The backend may not drive the robot: its lease is not known to be
    /// held ([`Backend::fenced`]).
    fenced: bool,
    /// A fresh measurement arrived since the link last came up, this tick
    /// or earlier: the measured positions hold it (zero-order hold).
    measured: bool,
}

/// A mode change that starts from this tick's output, applied after the
/// write.
#[derive(Debug, Clone, Copy, PartialEq)]
enum After {
    Nothing,
    Decelerate,
}

/// Tracking error accumulators over fresh ticks and driven joints, rad.
#[derive(Debug, Default)]
struct Tracking {
    max: f64,
    sum_sq: f64,
    samples: u64,
}

/// One session's loop state, owned by its RT thread.
pub(crate) struct RtLoop<B, C> {
    policy: Policy,
    backend: B,
    clock: C,
    config: SessionConfig,
    schedule: Peekable<std::vec::IntoIter<(u64, Command)>>,
    queues: Queues,
    shared: Arc<Shared>,
    safety: SafetyFilter,
    mode: Mode,
    buf: Buffers,
    layout: FrameLayout,
    /// The recording's RT side (a recorded session).
    recorder: Option<RtRecorder>,
    tracking: Tracking,
    /// Session time of the last fresh measurement, seconds.
    last_fresh: f64,
    /// Session time the link last came back up, seconds (0: never lost).
    link_up_at: f64,
    /// The link was lost at the previous tick.
    link_was_lost: bool,
    /// A fresh measurement arrived since the link last came up.
    have_measurement: bool,
    /// What faulted the session (it then decelerates and ends `Faulted`).
    fault: Option<Fault>,
    /// Tick length, seconds and nanoseconds.
    dt: f64,
    dt_ns: u64,
    /// How early a robot-paced tick may start, nanoseconds (0: never).
    pace_early_ns: u64,
    /// When the tick now running started on the clock, seconds.
    started: f64,
}

impl<B: Backend, C: Clock> RtLoop<B, C> {
    /// Allocates the loop's buffers and reads the robot's pose (the soft
    /// start begins there). Not a tick: may allocate.
    pub(crate) fn new(
        policy: Policy,
        mut backend: B,
        clock: C,
        mut config: SessionConfig,
        mut queues: Queues,
        shared: Arc<Shared>,
    ) -> Self {
        let dt = policy.dt();
        let (n, m) = (policy.dofs(), backend.joints().len());
        let limits = backend.joints().to_vec();
        let bounds = limits.iter().map(|l| (l.lower, l.upper)).collect();
        let plausible = limits.iter().map(JointLimits::plausible_range).collect();
        let mut joint_meas = vec![0.0; m];
        backend.read(0.0, &mut joint_meas);
        let mut recorder = queues.record.take().map(|r| RtRecorder::new(r, m));
        if let Some(r) = &mut recorder {
            r.pose(&joint_meas, &shared);
        }
        let safety = SafetyFilter::new(limits, &joint_meas, dt);
        let last = safety.last().to_vec();
        let layout = FrameLayout::of(&policy);
        let buf = Buffers {
            joint_meas,
            measured: vec![0.0; n],
            desired: last.clone(),
            desired_v: vec![0.0; m],
            out_pos: last.clone(),
            out_vel: vec![0.0; m],
            blend_from: last,
            hold_vel: vec![0.0; m],
            hold_decay: vec![0.0; m],
            bounds,
            plausible,
            joint_ok: vec![true; m],
            record: vec![0.0; layout.len()],
        };
        let schedule = std::mem::take(&mut config.schedule).into_iter().peekable();
        let mode = Mode::start(config.soft_start);
        shared.state.store(mode.status());
        let pace_early_ns = (config.pace_early * dt * 1e9).round() as u64;
        Self {
            policy,
            backend,
            clock,
            config,
            schedule,
            queues,
            shared,
            safety,
            mode,
            buf,
            layout,
            recorder,
            tracking: Tracking::default(),
            last_fresh: 0.0,
            link_up_at: 0.0,
            link_was_lost: false,
            have_measurement: false,
            fault: None,
            dt,
            dt_ns: (dt * 1e9).round() as u64,
            pace_early_ns,
            started: 0.0,
        }
    }

    /// Ticks at absolute deadlines until stopped, aborted or `max_ticks`.
    pub(crate) fn run(mut self) {
        let mut k = 0;
        while let Some((tick, started)) = self.wait_for_tick(k) {
            self.started = started.as_secs_f64();
            self.tick(tick);
            let spent = self.clock.now().saturating_sub(started).as_nanos() as u64;
            self.shared.compute.record(spent);
            k = tick + 1;
            let done = self.mode == Mode::Stopped
                || self.shared.abort.load(Ordering::Relaxed)
                || self.config.max_ticks.is_some_and(|max| k >= max);
            if done {
                break;
            }
        }
        self.shared.state.end(if self.fault.is_some() {
            SessionState::Faulted
        } else {
            SessionState::Stopped
        });
    }

    /// Sleeps until tick `k`'s deadline, or (robot-paced) until a fresh
    /// measurement arrives within `pace_early` of a period before it, and
    /// records the lateness. A wake-up a period or more late counts the
    /// missed deadlines and moves on to the current one; returns that tick
    /// and when it started, or `None` when the stall ran past the last tick
    /// (no tick runs then).
    fn wait_for_tick(&mut self, k: u64) -> Option<(u64, Duration)> {
        let deadline = Duration::from_nanos(k * self.dt_ns);
        let early = Duration::from_nanos(self.pace_early_ns);
        let paced = match self.backend.arrivals() {
            Some(arrivals) if !early.is_zero() => {
                // Never closer than `dt − early` to the previous tick's
                // start, even when that tick ran late.
                let dt = Duration::from_nanos(self.dt_ns);
                let after_last = Duration::from_secs_f64(self.started) + dt.saturating_sub(early);
                let window = PaceWindow {
                    previous: deadline.saturating_sub(dt),
                    earliest: deadline.saturating_sub(early).max(after_last).min(deadline),
                    deadline,
                };
                self.clock.wait_paced(window, arrivals)
            }
            _ => {
                self.clock.sleep_until(deadline);
                false
            }
        };
        if paced {
            self.shared.paced.fetch_add(1, Ordering::Relaxed);
        }
        let started = self.clock.now();
        let late = started.saturating_sub(deadline).as_nanos() as u64;
        self.shared.lateness.record(late);
        if late < self.dt_ns {
            return Some((k, started));
        }
        let missed = late / self.dt_ns;
        if let Some(max) = self.config.max_ticks
            && k + missed >= max
        {
            // Those deadlines are missed and no tick runs (ticks + missed = max).
            self.shared.missed.fetch_add(max - k, Ordering::Relaxed);
            return None;
        }
        self.shared.missed.fetch_add(missed, Ordering::Relaxed);
        Some((k + missed, started))
    }

    /// One tick: take commands, read measurements, plan by mode, filter and
    /// write, publish. Allocation-, lock- and log-free.
    pub(crate) fn tick(&mut self, k: u64) {
        let t = k as f64 * self.dt;
        if let Some(r) = &mut self.recorder {
            r.begin();
        }
        self.take_commands(k, t);
        let input = self.read_measurements(t);
        let after = self.plan(t, input);
        self.filter_and_write(t);
        if after == After::Decelerate {
            self.enter_deceleration();
        }
        self.publish(t, k);
        if let Some(r) = &mut self.recorder {
            r.finish(k, &self.buf.out_pos, &self.shared);
        }
    }

    /// The backend (a replay sets its inputs before each tick).
    pub(crate) fn backend_mut(&mut self) -> &mut B {
        &mut self.backend
    }

    /// The filtered setpoints of the last tick, rad per backend joint.
    pub(crate) fn setpoints(&self) -> &[f64] {
        &self.buf.out_pos
    }

    /// Applies the commands scheduled up to tick `k`, then the queued ones;
    /// each goes back to the handle to be freed there.
    fn take_commands(&mut self, k: u64, t: f64) {
        while self.schedule.peek().is_some_and(|(at, _)| *at <= k) {
            if let Some((_, mut c)) = self.schedule.next() {
                self.apply(&mut c, t);
                let _ = self.queues.garbage.push(c);
            }
        }
        while let Ok(mut c) = self.queues.commands.pop() {
            if let Some(r) = &mut self.recorder {
                r.command_taken();
            }
            self.apply(&mut c, t);
            let _ = self.queues.garbage.push(c);
        }
    }

    fn apply(&mut self, c: &mut Command, t: f64) {
        match c {
            Command::Block {
                start_in,
                duration,
                mask,
            } => {
                let taken = std::mem::take(mask);
                let (start, end) = (t + *start_in, t + *start_in + *duration);
                if let Err(back) = self.backend.block(start, end, taken) {
                    // Refused: hand the mask back so it is freed off-thread.
                    *mask = back;
                }
            }
            Command::Push {
                start_in,
                duration,
                link,
                force,
            } => {
                let start = t + *start_in;
                let _ = self.backend.push(start, start + *duration, *link, *force);
            }
            Command::SetTargets { targets, ramp } => {
                // Rejected targets were validated off-thread; a failure
                // here leaves the parameters as they were.
                let _ = self.policy.set_targets(targets, *ramp);
            }
            Command::Stop(stop) => match self.mode.on_stop(*stop, t, self.policy.phase()) {
                StopStep::Keep => {}
                StopStep::Become(mode) => self.mode = mode,
                StopStep::Decelerate => self.enter_deceleration(),
            },
        }
    }

    /// Asks the backend about its link, reads it and screens what it read.
    fn read_measurements(&mut self, t: f64) -> Input {
        let link_lost = self.check_link(t);
        let fenced = self.backend.fenced();
        let fresh = self.backend.read(t, &mut self.buf.joint_meas);
        if let Some(r) = &mut self.recorder {
            r.measured(&self.buf.joint_meas, fresh);
            r.link_lost(link_lost);
            r.fenced(fenced);
        }
        let fresh = self.screen_measurements() && fresh;
        if fresh {
            self.last_fresh = t;
            self.have_measurement = true;
            self.track();
        } else {
            self.shared.stale.fetch_add(1, Ordering::Relaxed);
        }
        let b = &mut self.buf;
        for (mj, &j) in b.measured.iter_mut().zip(&self.config.mapping) {
            *mj = b.joint_meas[j];
        }
        Input {
            fresh,
            silent: t - self.last_fresh.max(self.link_up_at) > self.config.watchdog,
            link_lost,
            fenced,
            measured: self.have_measurement && !link_lost,
        }
    }

    /// The backend's link state at this tick; notes when it came back up.
    fn check_link(&mut self, t: f64) -> bool {
        let lost = self.backend.link_lost();
        if lost {
            // The held measurement is the old link's.
            self.have_measurement = false;
        }
        if self.link_was_lost && !lost {
            self.link_up_at = t;
        }
        self.link_was_lost = lost;
        lost
    }

    /// Replaces every measurement that must not reach the policy by the
    /// last safe setpoint (so the coupling sees no error there). A
    /// non-finite one makes the tick stale (the record is corrupt); a
    /// finite one outside its joint's plausible range
    /// ([`JointLimits::plausible_range`]) is counted and is not fresh for
    /// that joint. Returns false when the tick cannot count as fresh: a
    /// non-finite value, or no driven joint left.
    fn screen_measurements(&mut self) -> bool {
        let b = &mut self.buf;
        let (mut finite, mut implausible) = (true, 0);
        for (((m, ok), &q), &(lo, hi)) in b
            .joint_meas
            .iter_mut()
            .zip(&mut b.joint_ok)
            .zip(self.safety.last())
            .zip(&b.plausible)
        {
            *ok = m.is_finite() && *m >= lo && *m <= hi;
            if !*ok {
                finite &= m.is_finite();
                implausible += u64::from(m.is_finite());
                *m = q;
            }
        }
        if implausible > 0 {
            self.shared
                .implausible
                .fetch_add(implausible, Ordering::Relaxed);
        }
        finite && self.config.mapping.iter().any(|&j| b.joint_ok[j])
    }

    /// Tracking error |measured − previous setpoint| over the driven joints
    /// whose measurement was good.
    fn track(&mut self) {
        let (b, tr) = (&self.buf, &mut self.tracking);
        for &j in &self.config.mapping {
            if b.joint_ok[j] {
                let e = b.joint_meas[j] - self.safety.last()[j];
                tr.max = tr.max.max(e.abs());
                tr.sum_sq += e * e;
                tr.samples += 1;
            }
        }
    }

    /// Plans this tick's desired setpoints by mode, switching modes on link
    /// loss, the watchdog and their end.
    fn plan(&mut self, t: f64, input: Input) -> After {
        match self.mode {
            Mode::Decelerating => {
                self.coast();
                After::Nothing
            }
            Mode::Stopped => {
                self.hold();
                After::Nothing
            }
            Mode::Holding(_) if input.fresh && !input.link_lost && !input.fenced => {
                // Back from a hold: blend from where we held.
                self.buf.blend_from.copy_from_slice(self.safety.last());
                self.mode = Mode::Blending(Blend::new(RESUME_BLEND));
                self.play(t, input)
            }
            Mode::Holding(cause) => {
                self.mode = Mode::Holding(hold_cause(input).unwrap_or(cause));
                self.hold();
                After::Nothing
            }
            _ => match hold_cause(input) {
                Some(cause) => {
                    // A finishing stop ends where it is held.
                    self.mode = if self.mode.is_finishing() {
                        Mode::Stopped
                    } else {
                        Mode::Holding(cause)
                    };
                    self.hold();
                    After::Nothing
                }
                None => self.play(t, input),
            },
        }
    }

    /// Steps the policy and plans the pattern's setpoints (scaled by a
    /// decaying stop, blended while a blend is in progress).
    fn play(&mut self, t: f64, input: Input) -> After {
        debug_assert!(self.mode.is_playing());
        // No coupling while blending onto the pattern (soft start, resume
        // after a hold): the robot is off the plan on purpose there, and
        // eq 7 would read that as a block and stall the rhythm until the
        // blend ends.
        let blending = self.mode.blend_mut().is_some();
        // A tick without a fresh measurement couples with the last one
        // (at most the watchdog old, or the session holds): stepping it
        // uncoupled would run the phase at full speed on every tick whose
        // state came late, and a group is fresh only on the ticks where
        // every member delivered, so a block on one member of a group
        // with a remote member barely slowed it (measured: 0.5-0.8 of
        // the free rate instead of ~0.1).
        let couple = self.config.coupling && input.measured && !blending;
        if !(couple && self.policy.step_measured(&self.buf.measured).is_ok()) {
            self.policy.step();
        }
        if !self.policy_is_finite() {
            return self.fail(Fault::NonFinitePolicy);
        }
        let b = &mut self.buf;
        let (y, yd, ym) = (
            self.policy.position(),
            self.policy.velocity(),
            self.policy.midpoint(),
        );
        // A decaying stop scales y − y_m down to zero in output space
        // (shrinking E0 to ~0 instead would make the oscillator stiff).
        let (a, a_rate) = self.mode.amplitude(t);
        for (j, &joint) in self.config.mapping.iter().enumerate() {
            b.desired[joint] = ym[j] + a * (y[j] - ym[j]);
            b.desired_v[joint] = a * yd[j] + a_rate * (y[j] - ym[j]);
        }
        if let Some(blend) = self.mode.blend_mut() {
            let s = blend.advance(self.dt);
            for ((d, v), &f) in b
                .desired
                .iter_mut()
                .zip(&mut b.desired_v)
                .zip(&b.blend_from)
            {
                *d = f + s * (*d - f);
                *v *= s;
            }
            if s >= 1.0 {
                self.mode.end_blend();
            }
        }
        if self.mode.finish_reached(t, self.policy.phase()) {
            After::Decelerate
        } else {
            After::Nothing
        }
    }

    /// Every position, velocity and oscillator state of the policy is finite.
    fn policy_is_finite(&self) -> bool {
        let osc = self.policy.oscillator();
        osc.u.is_finite()
            && osc.z.is_finite()
            && self
                .policy
                .position()
                .iter()
                .chain(self.policy.velocity())
                .all(|v| v.is_finite())
    }

    /// A fault: the policy is not stepped again; the setpoint decelerates
    /// from the last safe one like a hold stop, then the session ends
    /// `Faulted`.
    fn fail(&mut self, fault: Fault) -> After {
        self.fault = Some(fault);
        self.enter_deceleration();
        self.coast();
        After::Nothing
    }

    /// The status to publish: the mode's, with the fault; a faulted
    /// session's end reads `Faulted`.
    fn status(&self) -> SessionStatus {
        let mut status = self.mode.status();
        status.fault = self.fault;
        if self.fault.is_some() && status.state == SessionState::Stopped {
            status.state = SessionState::Faulted;
        }
        status
    }

    /// Holds the last safe setpoint at zero speed.
    fn hold(&mut self) {
        self.buf.desired.copy_from_slice(self.safety.last());
        self.buf.desired_v.fill(0.0);
    }

    /// Starts a hold stop from the last output's position and speed.
    fn enter_deceleration(&mut self) {
        let b = &mut self.buf;
        b.hold_vel.copy_from_slice(&b.out_vel);
        plan_deceleration(
            &b.hold_vel,
            self.safety.last(),
            &b.bounds,
            self.dt,
            &mut b.hold_decay,
        );
        self.mode = Mode::Decelerating;
    }

    /// One tick of a hold stop: the speed decays, the setpoint coasts; the
    /// session stops once every joint stands still.
    fn coast(&mut self) {
        let b = &mut self.buf;
        let mut moving = false;
        for (((d, v), &q), &decay) in b
            .desired
            .iter_mut()
            .zip(&mut b.hold_vel)
            .zip(self.safety.last())
            .zip(&b.hold_decay)
        {
            *v *= decay;
            *d = q + *v * self.dt;
            moving |= v.abs() > STOPPED_SPEED;
        }
        b.desired_v.copy_from_slice(&b.hold_vel);
        if !moving {
            self.mode = Mode::Stopped;
        }
    }

    /// Every setpoint goes through the safety filter, then to the robot.
    fn filter_and_write(&mut self, t: f64) {
        let b = &mut self.buf;
        self.safety
            .apply(&b.desired, &b.desired_v, &mut b.out_pos, &mut b.out_vel);
        self.backend.write(t, &b.out_pos, &b.out_vel);
    }

    /// Publishes a frame every `frame_every` ticks (dropped and counted when
    /// the handle is behind) and the statistics.
    fn publish(&mut self, t: f64, k: u64) {
        let status = self.status();
        if k.is_multiple_of(u64::from(self.config.frame_every.max(1))) {
            let src = FrameSource {
                t,
                started: self.started,
                tick: k,
                status,
                policy: &self.policy,
                measured: &self.buf.measured,
                setpoint: &self.buf.out_pos,
                mapping: &self.config.mapping,
            };
            self.layout.encode(&src, &mut self.buf.record);
            match self.queues.frames.write_chunk_uninit(self.layout.len()) {
                Ok(chunk) => {
                    chunk.fill_from_iter(self.buf.record.iter().copied());
                    // One non-blocking write(2), only while someone watches.
                    if let Some(signal) = &self.shared.frame_signal
                        && self.shared.wake_on_frames.load(Ordering::Relaxed)
                    {
                        signal.notify();
                    }
                }
                Err(_) => {
                    self.shared.dropped.fetch_add(1, Ordering::Relaxed);
                }
            }
        }
        let s = &self.shared;
        s.clamped.store(self.safety.clamped(), Ordering::Relaxed);
        let phase = self.policy.phase();
        if phase.is_finite() {
            s.phase.store(phase.to_bits(), Ordering::Relaxed);
        }
        s.state.store(status);
        s.ticks.fetch_add(1, Ordering::Relaxed);
        let tr = &self.tracking;
        s.tracking_max.store(tr.max.to_bits(), Ordering::Relaxed);
        if tr.samples > 0 {
            let rms = (tr.sum_sq / tr.samples as f64).sqrt();
            s.tracking_rms.store(rms.to_bits(), Ordering::Relaxed);
        }
    }
}

/// Why this tick must hold, if it must: an expired lease first (nothing
/// may be sent), then a lost link (it is known at once), then silence past
/// the watchdog.
fn hold_cause(input: Input) -> Option<HoldCause> {
    if input.fenced {
        Some(HoldCause::LeaseExpired)
    } else if input.link_lost {
        Some(HoldCause::LinkLost)
    } else if input.silent {
        Some(HoldCause::Silent)
    } else {
        None
    }
}
