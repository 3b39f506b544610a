//! The async side's handle on a session, and the atomics it shares with the
//! RT thread. Everything here runs off the RT thread; what the RT thread
//! writes into [`Shared`] is relaxed atomics (reports, not synchronisation).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;

use rtrb::{Consumer, Producer};

use crate::command::Command;
use crate::error::EngineError;
use crate::frame::{Frame, FrameLayout};
use crate::record::{RecordChunk, Recorder};
use crate::signal::LinkSignal;
use crate::state::{Fault, HoldCause, SessionState, SessionStatus, StatusCell};
use crate::stats::{Histogram, Summary};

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
    /// Joint measurements discarded as implausible: finite but outside the
    /// joint's range by more than the plausibility margin
    /// ([`JointLimits::plausible_range`](crate::JointLimits::plausible_range)),
    /// counted per joint and tick.
    pub implausible: u64,
    /// Ticks started early by a fresh measurement from the robot
    /// (robot-paced, [`SessionConfig::pace_early`](crate::SessionConfig::pace_early));
    /// the others started at their deadline.
    pub paced_ticks: u64,
    /// Start lateness against the tick's deadline (a paced tick starts
    /// early: it counts as 0).
    pub lateness: Summary,
    /// Compute time per tick.
    pub compute: Summary,
    /// Phase at the last tick with a finite policy state, rad.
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
    /// Record entries (ticks) lost because the recording's ring was full
    /// (the recording is incomplete from the first).
    pub record_lost: u64,
}

/// What the RT thread reports and the handle reads.
#[derive(Debug, Default)]
pub(crate) struct Shared {
    /// Pinned CPU + 1 (0 = not pinned).
    pub(crate) cpu: AtomicU64,
    pub(crate) tracking_max: AtomicU64,
    pub(crate) tracking_rms: AtomicU64,
    pub(crate) state: StatusCell,
    pub(crate) ticks: AtomicU64,
    pub(crate) missed: AtomicU64,
    pub(crate) clamped: AtomicU64,
    pub(crate) dropped: AtomicU64,
    pub(crate) stale: AtomicU64,
    pub(crate) paced: AtomicU64,
    pub(crate) implausible: AtomicU64,
    pub(crate) record_lost: AtomicU64,
    pub(crate) phase: AtomicU64,
    pub(crate) lateness: Histogram,
    pub(crate) compute: Histogram,
    /// Set by the handle: end at the next tick.
    pub(crate) abort: AtomicBool,
    pub(crate) realtime: AtomicBool,
    /// Notified after each frame the RT thread publishes while
    /// `wake_on_frames` is set (someone watches), so the async side takes
    /// frames at once instead of at its next poll.
    pub(crate) frame_signal: Option<Arc<LinkSignal>>,
    pub(crate) wake_on_frames: AtomicBool,
}

/// The async side's handle on a session.
#[derive(Debug)]
pub struct SessionHandle {
    commands: Producer<Command>,
    garbage: Consumer<Command>,
    frames: Consumer<f64>,
    layout: FrameLayout,
    /// One frame record, reused by `drain_frames`.
    record: Vec<f64>,
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
    recorder: Option<Recorder>,
}

impl SessionHandle {
    pub(crate) fn new(
        commands: Producer<Command>,
        garbage: Consumer<Command>,
        frames: Consumer<f64>,
        layout: FrameLayout,
        shared: Arc<Shared>,
        thread: JoinHandle<()>,
        recorder: Option<Recorder>,
    ) -> Self {
        Self {
            commands,
            garbage,
            frames,
            layout,
            record: Vec::with_capacity(layout.len()),
            shared,
            thread: Some(thread),
            recorder,
        }
    }

    /// Queues a command for the next tick (never blocks).
    pub fn send(&mut self, command: Command) -> Result<(), EngineError> {
        while self.garbage.pop().is_ok() {}
        if self.is_finished() {
            return Err(EngineError::Ended);
        }
        let copy = self.recorder.as_ref().map(|_| command.clone());
        self.commands
            .push(command)
            .map_err(|_| EngineError::QueueFull)?;
        if let (Some(r), Some(c)) = (&mut self.recorder, copy) {
            r.sent(&c);
        }
        Ok(())
    }

    /// Moves the ticks recorded so far into `out` (a recorded session;
    /// nothing otherwise). `out.joints` must be the backend's joint count.
    pub fn drain_record(&mut self, out: &mut RecordChunk) {
        if let Some(r) = &mut self.recorder {
            r.drain(out);
        }
    }

    /// The robot's pose read before the first tick, rad per backend joint
    /// (`None` until drained once, or when not recorded).
    pub fn record_pose(&self) -> Option<&[f64]> {
        self.recorder.as_ref().and_then(Recorder::pose)
    }

    /// An entry of the recording was lost (the ring was full): what was
    /// drained ends before it.
    pub fn record_incomplete(&self) -> bool {
        self.recorder.as_ref().is_some_and(Recorder::incomplete)
            || self.shared.record_lost.load(Ordering::Relaxed) > 0
    }

    /// The wake-up the RT thread notifies after each frame it publishes
    /// while [`wake_on_frames`](Self::wake_on_frames) is on: await it
    /// (`tokio::io::unix::AsyncFd`), [`LinkSignal::drain`] it, then
    /// [`drain_frames`](Self::drain_frames). `None` off Linux or when no
    /// file descriptor was free: then poll.
    pub fn frame_signal(&self) -> Option<&Arc<LinkSignal>> {
        self.shared.frame_signal.as_ref()
    }

    /// Turns the frame wake-up on (someone watches the session) or off
    /// (nobody does: the RT thread then makes no system call per frame).
    /// Off at the start.
    pub fn wake_on_frames(&self, on: bool) {
        self.shared.wake_on_frames.store(on, Ordering::Relaxed);
    }

    /// Moves the frames published so far into `out`.
    pub fn drain_frames(&mut self, out: &mut Vec<Frame>) {
        while let Ok(chunk) = self.frames.read_chunk(self.layout.len()) {
            let (a, b) = chunk.as_slices();
            self.record.clear();
            self.record.extend_from_slice(a);
            self.record.extend_from_slice(b);
            chunk.commit_all();
            out.push(self.layout.decode(&self.record));
        }
    }

    /// Current state.
    pub fn state(&self) -> SessionState {
        self.shared.state.load().state
    }

    /// Why the session holds: `Some` while its state is `Holding`
    /// (lock-free; for the state and the cause from the same instant use
    /// [`status`](Self::status)).
    pub fn hold_cause(&self) -> Option<HoldCause> {
        self.shared.state.load().hold_cause
    }

    /// What faulted the session, from the tick it was detected (lock-free).
    pub fn fault(&self) -> Option<Fault> {
        self.shared.state.load().fault
    }

    /// State, hold cause and fault from one atomic load.
    pub fn status(&self) -> SessionStatus {
        self.shared.state.load()
    }

    /// Current statistics.
    pub fn stats(&self) -> SessionStats {
        let s = &self.shared;
        let f = |a: &AtomicU64| f64::from_bits(a.load(Ordering::Relaxed));
        SessionStats {
            ticks: s.ticks.load(Ordering::Relaxed),
            missed: s.missed.load(Ordering::Relaxed),
            clamped: s.clamped.load(Ordering::Relaxed),
            dropped_frames: s.dropped.load(Ordering::Relaxed),
            stale_ticks: s.stale.load(Ordering::Relaxed),
            paced_ticks: s.paced.load(Ordering::Relaxed),
            implausible: s.implausible.load(Ordering::Relaxed),
            record_lost: s.record_lost.load(Ordering::Relaxed),
            tracking_max: f(&s.tracking_max),
            tracking_rms: f(&s.tracking_rms),
            lateness: s.lateness.summary(),
            compute: s.compute.summary(),
            phase: f(&s.phase),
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
