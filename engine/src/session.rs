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
//! The loop's own state machine, with the data of each state, is
//! [`Mode`](crate::mode::Mode); a tick is the sequence of named steps of
//! [`RtLoop::tick`].
//!
//! [`SafetyFilter`]: crate::SafetyFilter

use std::sync::Arc;
use std::sync::atomic::Ordering;

use motion_policy::Policy;
use rtrb::RingBuffer;

use crate::backend::Backend;
use crate::clock::Clock;
use crate::config::SessionConfig;
use crate::error::EngineError;
use crate::frame::FrameLayout;
use crate::handle::{SessionHandle, Shared};
use crate::record::{RecordLayout, Recorder};
use crate::rt;
use crate::rt_loop::{Queues, RtLoop};
use crate::state::Fault;

/// Capacity of the command queues.
const COMMANDS: usize = 64;

/// Starts a session on its own named OS thread `motion-rt-<name>`.
pub fn spawn<B: Backend, C: Clock>(
    policy: Policy,
    backend: B,
    mut clock: C,
    config: SessionConfig,
) -> Result<SessionHandle, EngineError> {
    config.check(policy.dofs(), backend.joints())?;
    let layout = FrameLayout::of(&policy);
    let (commands, rt_commands) = RingBuffer::new(COMMANDS);
    let (rt_garbage, garbage) = RingBuffer::new(COMMANDS + config.schedule.len());
    let (rt_frames, frames) = RingBuffer::new(layout.len() * config.frame_capacity.max(1));
    let shared = Arc::new(Shared {
        frame_signal: crate::signal::LinkSignal::new().ok().map(Arc::new),
        ..Shared::default()
    });
    let joints = backend.joints().len();
    let (rt_record, recorder) = if config.record {
        let layout = RecordLayout::new(joints);
        let (p, c) = RingBuffer::new(layout.len() * config.record_capacity.max(1));
        (Some(p), Some(Recorder::new(c, joints)))
    } else {
        (None, None)
    };
    let queues = Queues {
        commands: rt_commands,
        garbage: rt_garbage,
        frames: rt_frames,
        record: rt_record,
    };
    let rt_shared = shared.clone();
    let thread = std::thread::Builder::new()
        .name(format!("motion-rt-{}", config.name))
        .spawn(move || {
            let _fault = FaultGuard(rt_shared.clone());
            let grant = rt::schedule_current(config.realtime, config.cpu);
            if let Some(cpu) = grant.cpu {
                rt_shared.cpu.store(cpu as u64 + 1, Ordering::Relaxed);
            }
            if config.realtime {
                rt_shared.realtime.store(grant.realtime, Ordering::Relaxed);
                clock.realtime_granted(grant.realtime);
            }
            RtLoop::new(policy, backend, clock, config, queues, rt_shared).run();
        })
        .map_err(|e| EngineError::Spawn(e.to_string()))?;
    Ok(SessionHandle::new(
        commands, garbage, frames, layout, shared, thread, recorder,
    ))
}

/// Marks the session `Faulted` if the RT thread unwinds (a panic in the
/// policy, the backend or the physics); a normal end is marked `Stopped`
/// by the loop itself.
struct FaultGuard(Arc<Shared>);

impl Drop for FaultGuard {
    fn drop(&mut self) {
        if std::thread::panicking() {
            self.0.state.fault(Fault::Panic);
        }
    }
}
