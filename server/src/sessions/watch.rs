//! Watch fan-out: the actor publishes every state frame and event of a
//! session on one `broadcast` channel; each watcher gets its own task
//! that thins the frames to the watcher's rate and buffers up to
//! [`WATCH_BUFFER`] samples. A watcher that does not read loses samples
//! (counted in the next sample it gets), never slows the actor, another
//! watcher or the RT thread, and its task ends with the session.

use std::sync::Arc;

use motion_engine::Frame;
use tokio::sync::{broadcast, mpsc};

use crate::storage::EventRecord;

/// Samples buffered per watcher before it loses them (~1 s at the full
/// frame rate).
pub const WATCH_BUFFER: usize = 256;

/// What the actor publishes: state frames and, between them, events.
#[derive(Debug, Clone)]
pub enum Watched {
    /// A state frame of the RT thread.
    Frame(Arc<Frame>),
    /// A session event.
    Event(Arc<EventRecord>),
}

/// One sample as a watcher receives it.
#[derive(Debug, Clone)]
pub struct WatchSample {
    /// The frame.
    pub frame: Arc<Frame>,
    /// Samples this watcher lost so far (it did not read fast enough).
    pub lost: u64,
    /// Events since the previous sample this watcher got.
    pub events: Vec<Arc<EventRecord>>,
    /// Wall-clock time of the frame's tick, ns since the Unix epoch.
    pub tick_unix_ns: i64,
    /// When the tick really started on the server's wall clock, ns since
    /// the Unix epoch.
    pub started_unix_ns: i64,
}

/// Starts a watcher of `rx` at `rate_hz` (validated by the caller: in
/// (0, frame rate]); `origin_unix_ns` is the wall-clock time of tick 0.
pub(super) fn spawn_watcher(
    mut rx: broadcast::Receiver<Watched>,
    rate_hz: f64,
    origin_unix_ns: i64,
) -> mpsc::Receiver<WatchSample> {
    let (tx, out) = mpsc::channel(WATCH_BUFFER);
    tokio::spawn(async move {
        let period = 1.0 / rate_hz;
        let mut next_t = f64::NEG_INFINITY;
        let mut lost = 0u64;
        let mut events = Vec::new();
        loop {
            match rx.recv().await {
                Ok(Watched::Event(e)) => events.push(e),
                Ok(Watched::Frame(f)) => {
                    if f.t + 1e-9 < next_t {
                        continue;
                    }
                    next_t = f.t + period;
                    let sample = WatchSample {
                        tick_unix_ns: origin_unix_ns.saturating_add((f.t * 1e9).round() as i64),
                        started_unix_ns: origin_unix_ns
                            .saturating_add((f.started * 1e9).round() as i64),
                        frame: f,
                        lost,
                        events: std::mem::take(&mut events),
                    };
                    match tx.try_send(sample) {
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
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use motion_engine::SessionState;
    use motion_policy::EffectiveParams;

    fn frame(tick: u64) -> Watched {
        Watched::Frame(Arc::new(Frame {
            t: tick as f64 * 1e-3,
            started: tick as f64 * 1e-3,
            tick,
            phase: 0.0,
            energy: 0.0,
            state: SessionState::Running,
            hold_cause: None,
            fault: None,
            y: vec![0.0],
            ydot: vec![0.0],
            measured: vec![0.0],
            setpoint: vec![0.0],
            params: EffectiveParams {
                e0: 0.5,
                k: std::f64::consts::TAU,
                midpoint: vec![0.0],
                alpha_u: 0.0,
                alpha_y: 0.0,
            },
            member_phases: vec![0.0],
        }))
    }

    #[tokio::test]
    async fn a_watcher_that_does_not_read_loses_samples_and_is_told_how_many() {
        let (tx, rx) = broadcast::channel(4096);
        let mut out = spawn_watcher(rx, 1000.0, 0);
        let extra = 100;
        for k in 0..(WATCH_BUFFER + extra) as u64 {
            tx.send(frame(k)).unwrap();
        }
        // Let the watcher task take every frame while nobody reads.
        while !tx.is_empty() {
            tokio::task::yield_now().await;
        }
        let mut got = Vec::new();
        while let Ok(s) = out.try_recv() {
            got.push(s);
        }
        assert_eq!(got.len(), WATCH_BUFFER, "the buffer holds, no more");
        assert!(got.iter().all(|s| s.lost == 0));
        // The next sample after the drops says how many were lost.
        tx.send(frame(10_000)).unwrap();
        let next = out.recv().await.unwrap();
        assert_eq!(next.frame.tick, 10_000);
        assert_eq!(next.lost, extra as u64);
    }
}
