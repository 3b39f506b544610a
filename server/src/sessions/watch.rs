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
