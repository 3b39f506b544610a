//! One session: a named OS thread that ticks a policy against a backend at
//! absolute deadlines.
//!
//! # Timing contract
//! Tick `k` starts at `k · dt` on the session's clock. A tick that starts
//! late by a whole period or more counts the missed deadlines and realigns
//! to the next one (it does not run bursts to catch up); the policy always
//! advances by one `dt` per executed tick. Inside a tick nothing allocates,
//! locks, awaits, logs or touches storage: commands arrive on a lock-free
//! queue (consumed commands go back on a second queue so their memory is
//! freed off the RT thread), state frames leave on a third, and statistics
//! are relaxed atomics.
//!
//! # States
//! `Starting` (soft start: the setpoint blends from the robot's pose onto
//! the pattern) → `Running` → `Holding` (no fresh measurement within the
//! watchdog: the setpoint holds and the phase pauses; on return the
//! setpoint blends back onto the pattern) → `Stopping` (decelerating to a
//! hold) → `Stopped`. Every setpoint goes through the [`SafetyFilter`].

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU8, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use motion_policy::{EffectiveParams, Policy};
use rtrb::{Consumer, Producer, RingBuffer};
use thiserror::Error;

use crate::backend::Backend;
use crate::clock::Clock;
use crate::safety::SafetyFilter;
use crate::stats::{Histogram, Summary};

/// Capacity of the command queues.
const COMMANDS: usize = 64;
/// Time constant of the deceleration to a hold, seconds.
const HOLD_TAU: f64 = 0.05;
/// Blend time back onto the pattern after a hold, seconds.
const RESUME_BLEND: f64 = 0.5;

/// Engine errors (all raised before or outside the RT loop).
#[derive(Debug, Error, PartialEq)]
pub enum EngineError {
    /// The configuration does not fit the policy or backend.
    #[error("invalid session configuration: {0}")]
    InvalidConfig(String),
    /// The command queue is full (the RT thread is not draining it).
    #[error("command queue full")]
    QueueFull,
    /// The RT thread has ended.
    #[error("session has ended")]
    Ended,
    /// The OS refused to start the thread.
    #[error("cannot start the RT thread: {0}")]
    Spawn(String),
}

/// How to stop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StopMode {
    /// Decelerate to a hold now.
    Hold,
    /// Finish the current cycle (phase back to 0), then hold.
    EndOfCycle,
    /// Shrink the amplitude to the midpoint over `seconds`, then hold.
    Decay {
        /// Decay time, seconds.
        seconds: f64,
    },
}

/// A command to a running session.
#[derive(Debug, Clone, PartialEq)]
pub enum Command {
    /// New parameter targets (resolved off the RT thread), with a ramp time.
    SetTargets {
        /// Targets for `E0`, `k`, `y_m`, `α_u`, `α_y`.
        targets: EffectiveParams,
        /// Ramp, seconds.
        ramp: f64,
    },
    /// Stop.
    Stop(StopMode),
    /// Block robot joints (mask over the backend's joints) from `start_in`
    /// to `start_in + duration` seconds after the tick that receives it.
    Block {
        /// Delay, seconds.
        start_in: f64,
        /// Duration, seconds.
        duration: f64,
        /// One flag per backend joint.
        mask: Vec<bool>,
    },
    /// Push a robot link with a constant external force (N, world frame)
    /// from `start_in` to `start_in + duration` seconds after the tick that
    /// receives it (simulated robots only).
    Push {
        /// Delay, seconds.
        start_in: f64,
        /// Duration, seconds.
        duration: f64,
        /// Backend link index.
        link: usize,
        /// Force, newtons.
        force: [f64; 3],
    },
}

/// Session lifecycle state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum SessionState {
    /// Soft start in progress.
    Starting = 0,
    /// Playing the pattern.
    Running = 1,
    /// Holding because measurements stopped (watchdog).
    Holding = 2,
    /// Decelerating to a stop.
    Stopping = 3,
    /// Ended normally.
    Stopped = 4,
    /// Ended by a fault: the RT thread panicked (policy, backend or physics);
    /// the robot got no further setpoints.
    Faulted = 5,
}

impl SessionState {
    fn from_u8(v: u8) -> Self {
        match v {
            0 => Self::Starting,
            1 => Self::Running,
            2 => Self::Holding,
            3 => Self::Stopping,
            4 => Self::Stopped,
            _ => Self::Faulted,
        }
    }
}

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
    /// [`RT_PRIORITY`]) when the thread starts; whether it was granted is in
    /// [`SessionStats::realtime`]. Off by default: a simulated-time session
    /// runs flat out and must not hold a real-time priority.
    pub realtime: bool,
    /// Pin the RT thread to this CPU (Linux; `None`: let the scheduler
    /// place it). Whether it worked is in [`SessionStats::cpu`].
    pub cpu: Option<usize>,
}

/// `SCHED_FIFO` priority requested for RT threads (1–99): above ordinary
/// threads, below the kernel's own real-time work.
pub const RT_PRIORITY: u8 = 40;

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
        }
    }
}

/// One published state frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Session time, seconds.
    pub t: f64,
    /// Tick index.
    pub tick: u64,
    /// Cycle phase θ, rad.
    pub phase: f64,
    /// Oscillator energy.
    pub energy: f64,
    /// Session state.
    pub state: SessionState,
    /// Policy positions per pattern DOF.
    pub y: Vec<f64>,
    /// Policy velocities per pattern DOF.
    pub ydot: Vec<f64>,
    /// Measured positions per pattern DOF.
    pub measured: Vec<f64>,
    /// Safe setpoints sent, per pattern DOF.
    pub setpoint: Vec<f64>,
    /// The parameters in force at this tick (mid-ramp values).
    pub params: EffectiveParams,
}

/// Counters and histograms of a session.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SessionStats {
    /// Ticks executed.
    pub ticks: u64,
    /// Deadlines missed (late by a period or more).
    pub missed: u64,
    /// Joint setpoints clamped by the safety filter.
    pub clamped: u64,
    /// State frames dropped because the watcher side was slow.
    pub dropped_frames: u64,
    /// Ticks without a fresh measurement.
    pub stale_ticks: u64,
    /// Start lateness.
    pub lateness: Summary,
    /// Compute time per tick.
    pub compute: Summary,
    /// Phase at the last tick, rad.
    pub phase: f64,
    /// The RT thread runs with real-time scheduling.
    pub realtime: bool,
    /// CPU the RT thread is pinned to (`None`: not pinned, or pinning
    /// was refused).
    pub cpu: Option<usize>,
    /// Largest |measured − previous setpoint| over the driven joints, on
    /// fresh measurements, rad.
    pub tracking_max: f64,
    /// Root mean square of that error over the session, rad.
    pub tracking_rms: f64,
}

#[derive(Debug, Default)]
struct Shared {
    /// Pinned CPU + 1 (0 = not pinned).
    cpu: AtomicU64,
    tracking_max: AtomicU64,
    tracking_rms: AtomicU64,
    state: AtomicU8,
    ticks: AtomicU64,
    missed: AtomicU64,
    clamped: AtomicU64,
    dropped: AtomicU64,
    stale: AtomicU64,
    phase: AtomicU64,
    lateness: Histogram,
    compute: Histogram,
    abort: AtomicBool,
    realtime: AtomicBool,
}

/// The async side's handle on a session.
#[derive(Debug)]
pub struct SessionHandle {
    commands: Producer<Command>,
    garbage: Consumer<Command>,
    frames: Consumer<f64>,
    frame_len: usize,
    dofs: usize,
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
}

impl SessionHandle {
    /// Queues a command for the next tick (never blocks).
    pub fn send(&mut self, command: Command) -> Result<(), EngineError> {
        while self.garbage.pop().is_ok() {}
        if self.is_finished() {
            return Err(EngineError::Ended);
        }
        self.commands
            .push(command)
            .map_err(|_| EngineError::QueueFull)
    }

    /// Moves the frames published so far into `out`.
    pub fn drain_frames(&mut self, out: &mut Vec<Frame>) {
        let n = self.dofs;
        while let Ok(chunk) = self.frames.read_chunk(self.frame_len) {
            let (a, b) = chunk.as_slices();
            let v: Vec<f64> = a.iter().chain(b).copied().collect();
            chunk.commit_all();
            out.push(Frame {
                t: v[0],
                tick: v[1] as u64,
                phase: v[2],
                energy: v[3],
                state: SessionState::from_u8(v[4] as u8),
                y: v[5..5 + n].to_vec(),
                ydot: v[5 + n..5 + 2 * n].to_vec(),
                measured: v[5 + 2 * n..5 + 3 * n].to_vec(),
                setpoint: v[5 + 3 * n..5 + 4 * n].to_vec(),
                params: EffectiveParams {
                    e0: v[5 + 4 * n],
                    k: v[6 + 4 * n],
                    alpha_u: v[7 + 4 * n],
                    alpha_y: v[8 + 4 * n],
                    midpoint: v[9 + 4 * n..9 + 5 * n].to_vec(),
                },
            });
        }
    }

    /// Current state.
    pub fn state(&self) -> SessionState {
        SessionState::from_u8(self.shared.state.load(Ordering::Relaxed))
    }

    /// Current statistics.
    pub fn stats(&self) -> SessionStats {
        let s = &self.shared;
        SessionStats {
            ticks: s.ticks.load(Ordering::Relaxed),
            missed: s.missed.load(Ordering::Relaxed),
            clamped: s.clamped.load(Ordering::Relaxed),
            dropped_frames: s.dropped.load(Ordering::Relaxed),
            stale_ticks: s.stale.load(Ordering::Relaxed),
            tracking_max: f64::from_bits(s.tracking_max.load(Ordering::Relaxed)),
            tracking_rms: f64::from_bits(s.tracking_rms.load(Ordering::Relaxed)),
            lateness: s.lateness.summary(),
            compute: s.compute.summary(),
            phase: f64::from_bits(s.phase.load(Ordering::Relaxed)),
            realtime: s.realtime.load(Ordering::Relaxed),
            cpu: s
                .cpu
                .load(Ordering::Relaxed)
                .checked_sub(1)
                .map(|c| c as usize),
        }
    }

    /// True once the RT thread has ended.
    pub fn is_finished(&self) -> bool {
        self.thread.as_ref().is_none_or(JoinHandle::is_finished)
    }

    /// Ends the loop at the next tick without a smooth stop (for shutdown
    /// after a stop command timed out), and waits for the thread.
    pub fn abort(mut self) {
        self.shared.abort.store(true, Ordering::Relaxed);
        self.join_thread();
    }

    /// Waits for the RT thread to end (after a stop or `max_ticks`).
    pub fn join(mut self) {
        self.join_thread();
    }

    fn join_thread(&mut self) {
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for SessionHandle {
    fn drop(&mut self) {
        self.shared.abort.store(true, Ordering::Relaxed);
        self.join_thread();
    }
}

/// f64 values per frame in the ring: t, tick, phase, energy, state; y, ẏ,
/// ỹ, setpoint per DOF; E0, k, α_u, α_y; midpoint per DOF.
fn frame_len(dofs: usize) -> usize {
    9 + 5 * dofs
}

/// Starts a session on its own named OS thread.
pub fn spawn<B: Backend, C: Clock>(
    policy: Policy,
    backend: B,
    clock: C,
    config: SessionConfig,
) -> Result<SessionHandle, EngineError> {
    let n = policy.dofs();
    let m = backend.joints().len();
    if config.mapping.len() != n {
        return Err(EngineError::InvalidConfig(format!(
            "mapping has {} entries for {n} pattern DOFs",
            config.mapping.len()
        )));
    }
    if let Some(&bad) = config.mapping.iter().find(|&&j| j >= m) {
        return Err(EngineError::InvalidConfig(format!(
            "mapping names joint {bad}; the robot has {m}"
        )));
    }
    let mut sorted = config.mapping.clone();
    sorted.sort_unstable();
    if sorted.windows(2).any(|w| w[0] == w[1]) {
        return Err(EngineError::InvalidConfig(
            "two DOFs map onto the same joint".into(),
        ));
    }
    for (what, v) in [
        ("soft_start", config.soft_start),
        ("watchdog", config.watchdog),
    ] {
        if !v.is_finite() || v < 0.0 {
            return Err(EngineError::InvalidConfig(format!(
                "{what} = {v} must be finite and >= 0"
            )));
        }
    }
    let frame_len = frame_len(n);
    let (commands, rt_commands) = RingBuffer::new(COMMANDS);
    let (rt_garbage, garbage) = RingBuffer::new(COMMANDS + config.schedule.len());
    let (rt_frames, frames) = RingBuffer::new(frame_len * config.frame_capacity.max(1));
    let shared = Arc::new(Shared::default());
    let rt = RtLoop {
        policy,
        backend,
        clock,
        config,
        commands: rt_commands,
        garbage: rt_garbage,
        frames: rt_frames,
        shared: shared.clone(),
    };
    let name = format!("motion-rt-{}", rt.config.name);
    let thread = std::thread::Builder::new()
        .name(name)
        .spawn(move || rt.run())
        .map_err(|e| EngineError::Spawn(e.to_string()))?;
    Ok(SessionHandle {
        commands,
        garbage,
        frames,
        frame_len,
        dofs: n,
        shared,
        thread: Some(thread),
    })
}

struct RtLoop<B, C> {
    policy: Policy,
    backend: B,
    clock: C,
    config: SessionConfig,
    commands: Consumer<Command>,
    garbage: Producer<Command>,
    frames: Producer<f64>,
    shared: Arc<Shared>,
}

/// Stop progress inside the loop.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Stopping {
    No,
    EndOfCycle,
    Decay { start: f64, seconds: f64 },
    Decelerate,
}

fn smoothstep(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

/// Tries `SCHED_FIFO` for the calling thread; true when granted.
#[cfg(target_os = "linux")]
pub(crate) fn request_realtime() -> bool {
    use thread_priority::{
        RealtimeThreadSchedulePolicy, ThreadPriority, ThreadPriorityValue, ThreadSchedulePolicy,
        set_thread_priority_and_policy, thread_native_id,
    };
    let Ok(value) = ThreadPriorityValue::try_from(RT_PRIORITY) else {
        return false;
    };
    set_thread_priority_and_policy(
        thread_native_id(),
        ThreadPriority::Crossplatform(value),
        ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo),
    )
    .is_ok()
}

#[cfg(not(target_os = "linux"))]
pub(crate) fn request_realtime() -> bool {
    false
}

/// CPUs this process may run on (and so pin RT threads to), ascending.
pub fn usable_cpus() -> Vec<usize> {
    let mut ids: Vec<usize> = core_affinity::get_core_ids()
        .unwrap_or_default()
        .into_iter()
        .map(|c| c.id)
        .collect();
    ids.sort_unstable();
    ids
}

/// Pins the calling thread to `cpu`; true when the OS accepted it.
pub(crate) fn pin_to(cpu: usize) -> bool {
    core_affinity::get_core_ids().is_some_and(|ids| ids.iter().any(|c| c.id == cpu))
        && core_affinity::set_for_current(core_affinity::CoreId { id: cpu })
}

/// Per-joint velocity decay factors per tick for a hold stop: the speed
/// decays with τ = [`HOLD_TAU`], so the setpoint coasts `v·τ`, or faster
/// where that coast would pass the joint's limit (then it coasts 90 % of
/// the room left). Allocation-free.
fn plan_deceleration(
    velocity: &[f64],
    position: &[f64],
    bounds: &[(f64, f64)],
    dt: f64,
    decay: &mut [f64],
) {
    for (((out, &v), &q), &(lower, upper)) in
        decay.iter_mut().zip(velocity).zip(position).zip(bounds)
    {
        let room = if v > 0.0 { upper - q } else { q - lower }.max(0.0);
        let tau = if v.abs() * HOLD_TAU > 0.9 * room {
            (0.9 * room / v.abs()).max(dt)
        } else {
            HOLD_TAU
        };
        *out = (-dt / tau).exp();
    }
}

/// Marks the session `Faulted` if the RT thread unwinds (a panic in the
/// policy, the backend or the physics); a normal end is marked `Stopped`
/// by the loop itself.
struct FaultGuard(Arc<Shared>);

impl Drop for FaultGuard {
    fn drop(&mut self) {
        if std::thread::panicking() {
            self.0
                .state
                .store(SessionState::Faulted as u8, Ordering::Relaxed);
        }
    }
}

impl<B: Backend, C: Clock> RtLoop<B, C> {
    fn run(mut self) {
        let _fault = FaultGuard(self.shared.clone());
        if let Some(cpu) = self.config.cpu
            && pin_to(cpu)
        {
            self.shared.cpu.store(cpu as u64 + 1, Ordering::Relaxed);
        }
        if self.config.realtime {
            let granted = request_realtime();
            self.shared.realtime.store(granted, Ordering::Relaxed);
            self.clock.realtime_granted(granted);
        }
        let dt = self.policy.dt();
        let dt_ns = (dt * 1e9).round() as u64;
        let n = self.policy.dofs();
        let m = self.backend.joints().len();
        let limits = self.backend.joints().to_vec();
        let bounds: Vec<(f64, f64)> = limits.iter().map(|l| (l.lower, l.upper)).collect();
        let mut hold_decay = vec![0.0; m];
        let mut joint_meas = vec![0.0; m];
        self.backend.read(0.0, &mut joint_meas);
        let mut safety = SafetyFilter::new(limits, &joint_meas, dt);
        let mut desired = safety.last().to_vec();
        let mut desired_v = vec![0.0; m];
        let mut out_pos = safety.last().to_vec();
        let mut out_vel = vec![0.0; m];
        let mut measured = vec![0.0; n];
        let mut blend_from = safety.last().to_vec();
        let mut blend = (0.0, self.config.soft_start);
        let mut state = if self.config.soft_start > 0.0 {
            SessionState::Starting
        } else {
            SessionState::Running
        };
        let mut stopping = Stopping::No;
        let mut hold_vel = vec![0.0; m];
        let mut last_fresh = 0.0;
        let mut prev_phase = self.policy.phase();
        let mut schedule = std::mem::take(&mut self.config.schedule)
            .into_iter()
            .peekable();
        let mapping = self.config.mapping.clone();
        let mut k: u64 = 0;
        let (mut track_max, mut track_sq, mut track_n) = (0.0f64, 0.0f64, 0u64);
        self.shared.state.store(state as u8, Ordering::Relaxed);

        loop {
            let deadline = Duration::from_nanos(k * dt_ns);
            self.clock.sleep_until(deadline);
            let started = self.clock.now();
            let late = started.saturating_sub(deadline).as_nanos() as u64;
            self.shared.lateness.record(late);
            if late >= dt_ns {
                let missed = late / dt_ns;
                if let Some(max) = self.config.max_ticks
                    && k + missed >= max
                {
                    // The stall ran past the last deadline: those deadlines
                    // are missed and no tick runs (ticks + missed = max).
                    self.shared.missed.fetch_add(max - k, Ordering::Relaxed);
                    break;
                }
                self.shared.missed.fetch_add(missed, Ordering::Relaxed);
                k += missed;
            }
            let t = k as f64 * dt;

            // Commands: scheduled ones at their tick, then queued ones.
            let was_decelerating = stopping == Stopping::Decelerate;
            while schedule.peek().is_some_and(|(at, _)| *at <= k) {
                if let Some((_, mut c)) = schedule.next() {
                    self.apply(&mut c, &mut stopping, t);
                    let _ = self.garbage.push(c);
                }
            }
            while let Ok(mut c) = self.commands.pop() {
                self.apply(&mut c, &mut stopping, t);
                // Freed by the handle, not here.
                let _ = self.garbage.push(c);
            }
            if !was_decelerating && stopping == Stopping::Decelerate {
                // A hold stop: coast from the current speed.
                hold_vel.copy_from_slice(&out_vel);
                plan_deceleration(&hold_vel, safety.last(), &bounds, dt, &mut hold_decay);
            }

            let mut fresh = self.backend.read(t, &mut joint_meas);
            // A non-finite measurement never reaches the policy: the tick
            // counts as stale and the last safe setpoint stands in for it.
            for (m, &q) in joint_meas.iter_mut().zip(safety.last()) {
                if !m.is_finite() {
                    *m = q;
                    fresh = false;
                }
            }
            if fresh {
                last_fresh = t;
                for &j in &mapping {
                    let e = joint_meas[j] - safety.last()[j];
                    track_max = track_max.max(e.abs());
                    track_sq += e * e;
                }
                track_n += mapping.len() as u64;
            } else {
                self.shared.stale.fetch_add(1, Ordering::Relaxed);
            }
            for (mj, &j) in measured.iter_mut().zip(&mapping) {
                *mj = joint_meas[j];
            }
            let stale = t - last_fresh > self.config.watchdog;

            if stopping == Stopping::Decelerate {
                state = SessionState::Stopping;
                let mut moving = false;
                for (((d, v), &q), &decay) in desired
                    .iter_mut()
                    .zip(hold_vel.iter_mut())
                    .zip(safety.last())
                    .zip(&hold_decay)
                {
                    *v *= decay;
                    *d = q + *v * dt;
                    moving |= v.abs() > 1e-4;
                }
                desired_v.copy_from_slice(&hold_vel);
                if !moving {
                    state = SessionState::Stopped;
                }
            } else if stale {
                if state != SessionState::Holding {
                    state = SessionState::Holding;
                }
                desired.copy_from_slice(safety.last());
                desired_v.fill(0.0);
            } else {
                if state == SessionState::Holding {
                    // Back from a hold: blend from where we held.
                    blend_from.copy_from_slice(safety.last());
                    blend = (0.0, RESUME_BLEND);
                    state = SessionState::Starting;
                }
                // No coupling while blending onto the pattern (soft start,
                // resume after a hold): the robot is off the plan on
                // purpose there, and eq 7 would read that as a block and
                // stall the rhythm until the blend ends.
                let couple = self.config.coupling && fresh && state != SessionState::Starting;
                let stepped = if couple {
                    self.policy.step_measured(&measured).is_ok()
                } else {
                    false
                };
                if !stepped {
                    self.policy.step();
                }
                let y = self.policy.position();
                let yd = self.policy.velocity();
                let ym = self.policy.midpoint();
                // A decaying stop scales y − y_m down to zero in output
                // space (shrinking E0 to ~0 instead would make the
                // oscillator stiff); `a` and its rate are smooth.
                let (a, a_rate) = match stopping {
                    Stopping::Decay { start, seconds } if seconds > 0.0 => {
                        let x = ((t - start) / seconds).clamp(0.0, 1.0);
                        (1.0 - smoothstep(x), -6.0 * x * (1.0 - x) / seconds)
                    }
                    Stopping::Decay { .. } => (0.0, 0.0),
                    _ => (1.0, 0.0),
                };
                for (j, &joint) in mapping.iter().enumerate() {
                    desired[joint] = ym[j] + a * (y[j] - ym[j]);
                    desired_v[joint] = a * yd[j] + a_rate * (y[j] - ym[j]);
                }
                if state == SessionState::Starting {
                    blend.0 += dt;
                    let s = if blend.1 > 0.0 {
                        smoothstep(blend.0 / blend.1)
                    } else {
                        1.0
                    };
                    for ((d, v), &f) in desired
                        .iter_mut()
                        .zip(desired_v.iter_mut())
                        .zip(&blend_from)
                    {
                        *d = f + s * (*d - f);
                        *v *= s;
                    }
                    if s >= 1.0 {
                        state = SessionState::Running;
                    }
                }
                let phase = self.policy.phase();
                match stopping {
                    Stopping::EndOfCycle if phase < prev_phase => stopping = Stopping::Decelerate,
                    Stopping::Decay { start, seconds } if t >= start + seconds => {
                        stopping = Stopping::Decelerate
                    }
                    _ => {}
                }
                if stopping == Stopping::Decelerate {
                    hold_vel.copy_from_slice(&out_vel);
                    plan_deceleration(&hold_vel, safety.last(), &bounds, dt, &mut hold_decay);
                }
                if stopping != Stopping::No && state != SessionState::Starting {
                    state = SessionState::Stopping;
                }
                prev_phase = phase;
            }

            safety.apply(&desired, &desired_v, &mut out_pos, &mut out_vel);
            self.backend.write(t, &out_pos, &out_vel);

            if k.is_multiple_of(u64::from(self.config.frame_every.max(1))) {
                self.publish(t, k, state, &measured, &out_pos, &mapping);
            }
            self.shared
                .clamped
                .store(safety.clamped(), Ordering::Relaxed);
            self.shared
                .phase
                .store(self.policy.phase().to_bits(), Ordering::Relaxed);
            self.shared.state.store(state as u8, Ordering::Relaxed);
            self.shared.ticks.fetch_add(1, Ordering::Relaxed);
            self.shared
                .tracking_max
                .store(track_max.to_bits(), Ordering::Relaxed);
            if track_n > 0 {
                let rms = (track_sq / track_n as f64).sqrt();
                self.shared
                    .tracking_rms
                    .store(rms.to_bits(), Ordering::Relaxed);
            }
            let spent = self.clock.now().saturating_sub(started).as_nanos() as u64;
            self.shared.compute.record(spent);

            k += 1;
            let done = state == SessionState::Stopped
                || self.shared.abort.load(Ordering::Relaxed)
                || self.config.max_ticks.is_some_and(|max| k >= max);
            if done {
                break;
            }
        }
        self.shared
            .state
            .store(SessionState::Stopped as u8, Ordering::Relaxed);
    }

    fn apply(&mut self, c: &mut Command, stopping: &mut Stopping, t: f64) {
        match c {
            Command::Block {
                start_in,
                duration,
                mask,
            } => {
                let taken = std::mem::take(mask);
                if let Err(back) =
                    self.backend
                        .block(t + *start_in, t + *start_in + *duration, taken)
                {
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
            Command::Stop(mode) => match mode {
                StopMode::Hold => *stopping = Stopping::Decelerate,
                StopMode::EndOfCycle => *stopping = Stopping::EndOfCycle,
                StopMode::Decay { seconds } => {
                    let seconds = if seconds.is_finite() {
                        seconds.max(0.0)
                    } else {
                        0.0
                    };
                    *stopping = Stopping::Decay { start: t, seconds };
                }
            },
        }
    }

    fn publish(
        &mut self,
        t: f64,
        k: u64,
        state: SessionState,
        measured: &[f64],
        out: &[f64],
        mapping: &[usize],
    ) {
        let n = measured.len();
        let len = frame_len(n);
        let Ok(chunk) = self.frames.write_chunk_uninit(len) else {
            self.shared.dropped.fetch_add(1, Ordering::Relaxed);
            return;
        };
        let head = [
            t,
            k as f64,
            self.policy.phase(),
            self.policy.energy(),
            f64::from(state as u8),
        ];
        let values = head
            .into_iter()
            .chain(self.policy.position().iter().copied())
            .chain(self.policy.velocity().iter().copied())
            .chain(measured.iter().copied())
            .chain(mapping.iter().map(|&j| out[j]))
            .chain(self.policy.effective_scalars())
            .chain(self.policy.midpoint().iter().copied());
        chunk.fill_from_iter(values);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Where the coast of a hold stop ends, from `q` at speed `v`.
    fn coast(q: f64, v: f64, decay: f64, dt: f64) -> f64 {
        let (mut q, mut v) = (q, v);
        for _ in 0..10_000 {
            v *= decay;
            q += v * dt;
        }
        q
    }

    #[test]
    fn a_hold_stop_coasts_tau_or_stops_short_of_the_limit() {
        let dt = 1e-3;
        let bounds = [(-1.0, 1.0); 3];
        // Free: coasts v·τ. Near the upper limit, moving up: stops inside.
        // Near the lower limit but moving away: free.
        let (q, v) = ([0.0, 0.9, -0.95], [2.0, 3.0, 2.0]);
        let mut decay = [0.0; 3];
        plan_deceleration(&v, &q, &bounds, dt, &mut decay);
        let free = coast(q[0], v[0], decay[0], dt) - q[0];
        assert!((free - 2.0 * HOLD_TAU).abs() < 0.01, "{free}");
        let end = coast(q[1], v[1], decay[1], dt);
        assert!(end < 1.0 && end > 0.95, "stops inside the limit: {end}");
        assert_eq!(decay[2], decay[0]);
    }
}
