//! A session's events: recorded in SQLite by a writer task (never on the
//! RT thread, never blocking the actor) and shown to its watchers.
//!
//! Kinds (the `kind` column; details are a JSON object): `started`,
//! `rt` (what the OS granted the RT thread), `modulated`, `perturbed`,
//! `holding` (with its cause), `resumed`, `stop_requested`, `stopping`,
//! and one end: `stopped` or `faulted`, with the final statistics.

use std::sync::Arc;

use motion_engine::SessionStats;
use tokio::sync::{broadcast, mpsc};
use tokio::task::JoinHandle;

use crate::storage::{EventRecord, Storage, unix_ms};
use crate::sync::Locked;

use super::watch::Watched;

/// Most events written in one transaction.
const BATCH: usize = 64;

/// Where a session's events go: the database (in order, batched) and the
/// session's live watchers.
#[derive(Debug)]
pub struct EventLog {
    tx: Option<mpsc::UnboundedSender<EventRecord>>,
    writer: Option<JoinHandle<()>>,
    watchers: Arc<std::sync::Mutex<Option<broadcast::Sender<Watched>>>>,
}

impl EventLog {
    /// Starts the writer task for session row `db_id`.
    pub fn start(
        storage: Storage,
        db_id: i64,
        watchers: Arc<std::sync::Mutex<Option<broadcast::Sender<Watched>>>>,
    ) -> Self {
        let (tx, rx) = mpsc::unbounded_channel();
        let writer = tokio::spawn(write_events(storage, db_id, rx));
        Self {
            tx: Some(tx),
            writer: Some(writer),
            watchers,
        }
    }

    /// Records an event now.
    pub fn record(&self, kind: &str, detail: serde_json::Value) {
        let record = EventRecord {
            unix_ms: unix_ms(),
            kind: kind.into(),
            detail_json: detail.to_string(),
        };
        if let Some(tx) = self.watchers.locked().as_ref() {
            // No watcher is fine; a lagging one loses samples, not events
            // (they ride on the next sample it gets).
            let _ = tx.send(Watched::Event(Arc::new(record.clone())));
        }
        if let Some(tx) = &self.tx {
            let _ = tx.send(record);
        }
    }

    /// Waits until every recorded event is in the database.
    pub async fn flush(mut self) {
        self.tx = None;
        if let Some(w) = self.writer.take() {
            let _ = w.await;
        }
    }
}

/// Writes a session's events in order, batching what piled up.
async fn write_events(storage: Storage, db_id: i64, mut rx: mpsc::UnboundedReceiver<EventRecord>) {
    let mut batch = Vec::new();
    while rx.recv_many(&mut batch, BATCH).await > 0 {
        if let Err(e) = storage.insert_events(db_id, &batch).await {
            tracing::warn!(session = db_id, error = %e, "session events not recorded");
        }
        batch.clear();
    }
}

/// A session's tick statistics as they are shown and stored (the
/// `stats_json` of a session row and the detail of its end event): the
/// same figures for a live session and for one read back from SQLite.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct StatsView {
    /// Ticks executed.
    pub ticks: u64,
    /// Deadlines missed.
    pub missed: u64,
    /// Setpoints the safety filter changed.
    pub clamped: u64,
    /// State frames dropped because nobody drained them.
    pub dropped_frames: u64,
    /// Ticks without a fresh measurement.
    pub stale_ticks: u64,
    /// Ticks started early on a fresh state from the robot (robot-paced).
    pub paced_ticks: u64,
    /// Tick lateness percentiles and maximum, µs.
    pub lateness_p50_us: f64,
    /// 99th percentile lateness, µs.
    pub lateness_p99_us: f64,
    /// Largest lateness, µs.
    pub lateness_max_us: f64,
    /// 99th percentile compute time of a tick, µs.
    pub compute_p99_us: f64,
    /// The RT thread ran with SCHED_FIFO.
    pub realtime: bool,
    /// CPU the RT thread was pinned to.
    pub cpu: Option<usize>,
    /// Largest |measured − previous setpoint| over the driven joints, rad.
    pub tracking_error_max_rad: f64,
    /// RMS of the same, rad.
    pub tracking_error_rms_rad: f64,
    /// Cycle phase at the last tick, rad.
    pub phase: f64,
}

impl From<&SessionStats> for StatsView {
    fn from(s: &SessionStats) -> Self {
        Self {
            ticks: s.ticks,
            missed: s.missed,
            clamped: s.clamped,
            dropped_frames: s.dropped_frames,
            stale_ticks: s.stale_ticks,
            paced_ticks: s.paced_ticks,
            lateness_p50_us: s.lateness.p50_ns as f64 / 1e3,
            lateness_p99_us: s.lateness.p99_ns as f64 / 1e3,
            lateness_max_us: s.lateness.max_ns as f64 / 1e3,
            compute_p99_us: s.compute.p99_ns as f64 / 1e3,
            realtime: s.realtime,
            cpu: s.cpu,
            tracking_error_max_rad: s.tracking_max,
            tracking_error_rms_rad: s.tracking_rms,
            phase: s.phase,
        }
    }
}

impl StatsView {
    /// As a JSON object (never fails: every field is a number or bool).
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::to_value(self).unwrap_or_default()
    }
}
