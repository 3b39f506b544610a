//! Recording sessions and replaying them (issue 11).
//!
//! **Recording**: the actor drains the RT thread's record ring with the
//! frames (every 1–5 ms) into a [`RecordChunk`] and hands each full chunk
//! (about one second of ticks) to a writer task, which stores it in one
//! transaction (`storage/records.rs`); nothing of it runs on or waits for
//! the RT thread. The header (pattern version from the session row; the
//! starting parameters, joints, mapping, soft start, watchdog and the pose
//! read before the first tick) is written with the first chunk. The end
//! (lost ticks, `finished`) is written before the session's end is, so a
//! client that sees the session ended can replay it.
//!
//! **Replay**: [`Sessions::replay`] rebuilds the session's policy exactly
//! as the start did (`Policy::new`/`group` with the recorded parameters),
//! then feeds the stored chunks one at a time to [`motion_engine::Replay`]
//! on the blocking pool (≈1 s of ticks per call, so the work is bounded and
//! a client that leaves stops it at the next chunk).

use std::time::Duration;

use motion_engine::{
    RecordChunk, Replay, ReplayReport, SessionConfig, SessionHandle, SessionState,
};
use motion_policy::{Policy, PolicyConfig};
use tokio::sync::mpsc;
use tokio::task::JoinHandle;

use crate::error::{ServiceError, ServiceResult};
use crate::library::{self, PatternSel};
use crate::storage::{RecordHeader, Storage};
use crate::sync::Locked;

use super::{Sessions, row_id};

/// How long a replay waits for an ended session's recording to be stored.
const FINISH_WAIT: Duration = Duration::from_secs(5);

/// Ticks per stored chunk (1 s at 1 kHz; ~473 KB for 29 joints).
const CHUNK_TICKS: usize = 1000;

/// What the writer task stores.
#[derive(Debug)]
enum Write {
    Header(RecordHeader),
    Chunk(u64, RecordChunk),
    Finish { lost: u64 },
}

/// The actor's side of a recording.
#[derive(Debug)]
pub(super) struct RecordSink {
    buf: RecordChunk,
    /// The header, until the pose is known and it is sent.
    header: Option<RecordHeader>,
    seq: u64,
    /// Most ticks kept (`--record-max-s` × tick rate): a recording keeps
    /// the session's beginning and counts the rest as lost, so a replay of
    /// a longer session says incomplete instead of filling the disk
    /// (≈ 28 MB a minute for the 29-joint humanoid at 1 kHz).
    max_ticks: u64,
    /// Ticks kept so far.
    kept: u64,
    /// Ticks drained past `max_ticks` and dropped.
    cut: u64,
    tx: mpsc::UnboundedSender<Write>,
    writer: JoinHandle<()>,
}

impl RecordSink {
    /// Starts the writer task for session row `db_id`; `header.pose` is
    /// filled from the recording.
    /// `max_ticks` bounds what is stored (see [`RecordSink::max_ticks`]).
    pub(super) fn start(
        storage: Storage,
        db_id: i64,
        id: String,
        header: RecordHeader,
        max_ticks: u64,
    ) -> Self {
        let (tx, rx) = mpsc::unbounded_channel();
        let joints = header.joints.len();
        Self {
            buf: RecordChunk::new(joints),
            header: Some(header),
            seq: 0,
            max_ticks,
            kept: 0,
            cut: 0,
            tx,
            writer: tokio::spawn(write_record(storage, db_id, id, rx)),
        }
    }

    /// Moves what the RT thread recorded into the current chunk and hands
    /// full chunks (all of it when `all`) to the writer.
    pub(super) fn drain(&mut self, handle: &mut SessionHandle, all: bool) {
        let before = self.buf.len() as u64;
        handle.drain_record(&mut self.buf);
        let room = self.max_ticks.saturating_sub(self.kept);
        let drained = self.buf.len() as u64 - before;
        if drained > room {
            self.buf.truncate((before + room) as usize);
            self.cut += drained - room;
        }
        self.kept += drained.min(room);
        if let (Some(pose), Some(mut h)) = (handle.record_pose(), self.header.take()) {
            h.pose = pose.to_vec();
            let _ = self.tx.send(Write::Header(h));
        }
        if self.header.is_none() && (self.buf.len() >= CHUNK_TICKS || (all && !self.buf.is_empty()))
        {
            let next = RecordChunk::new(self.buf.joints);
            let chunk = std::mem::replace(&mut self.buf, next);
            let _ = self.tx.send(Write::Chunk(self.seq, chunk));
            self.seq += 1;
        }
    }

    /// The session ended: stores the rest and the end, and waits for it.
    pub(super) async fn finish(mut self, handle: &mut SessionHandle) {
        self.drain(handle, true);
        let lost = handle.stats().record_lost + self.cut;
        let _ = self.tx.send(Write::Finish { lost });
        drop(self.tx);
        let _ = self.writer.await;
    }
}

async fn write_record(
    storage: Storage,
    db_id: i64,
    id: String,
    mut rx: mpsc::UnboundedReceiver<Write>,
) {
    let mut failed = false;
    while let Some(w) = rx.recv().await {
        if failed {
            continue;
        }
        let r = match &w {
            Write::Header(h) => storage.insert_record(db_id, h).await,
            Write::Chunk(seq, c) => storage.insert_record_chunk(db_id, *seq, c).await,
            Write::Finish { lost } => storage.finish_record(db_id, *lost).await,
        };
        if let Err(e) = r {
            // The recording stays unfinished (replays say incomplete).
            tracing::warn!(session = %id, error = %e, "recording not stored; it stays incomplete");
            failed = true;
        }
    }
}

/// A replay's header: every backend joint and the size.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplayStart {
    /// The session's robot label (`a,b` for a group).
    pub robot: String,
    /// Backend joint names.
    pub joints: Vec<String>,
    /// Tick rate, Hz.
    pub tick_hz: f64,
    /// Ticks the recording holds.
    pub recorded_ticks: u64,
}

/// What a replay streams: replayed ticks (if asked) then the result.
#[derive(Debug, Clone, PartialEq)]
pub enum ReplayItem {
    /// Replayed tick indices and setpoints (rad, tick-major).
    Rows {
        /// Tick indices.
        ticks: Vec<u64>,
        /// Setpoints, rad, `ticks × joints`.
        setpoints: Vec<f64>,
    },
    /// The verdict (last).
    Done(ReplayOutcome),
}

/// A replay's verdict.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplayOutcome {
    /// What the engine compared.
    pub report: ReplayReport,
    /// Ticks the recording holds.
    pub recorded_ticks: u64,
    /// Ticks lost by the live session's record ring.
    pub lost_ticks: u64,
    /// Lost ticks, or the recording never finished.
    pub incomplete: bool,
}

impl ReplayOutcome {
    /// Identical only when complete, every recorded tick was compared and
    /// none differed.
    pub fn identical(&self) -> bool {
        !self.incomplete
            && self.report.first_difference.is_none()
            && self.report.ticks == self.recorded_ticks
    }
}

impl Sessions {
    /// Checks that session `id` can be replayed and sets the replay up:
    /// NOT_FOUND for an unknown session, FAILED_PRECONDITION for one not
    /// recorded or still running. The returned job streams [`ReplayItem`]s.
    pub async fn replay(&self, id: &str) -> ServiceResult<(ReplayStart, ReplayJob)> {
        let not_found = || ServiceError::NotFound {
            kind: "session",
            name: id.into(),
        };
        let db_id = row_id(id).ok_or_else(not_found)?;
        let row = self
            .storage
            .get_session(db_id)
            .await?
            .ok_or_else(not_found)?;
        // A session whose RT thread ended is Stopped before its actor has
        // stored the rest of the recording: wait for that (bounded).
        let deadline = tokio::time::Instant::now() + FINISH_WAIT;
        let info = loop {
            let info = self.storage.get_record(db_id).await?.ok_or_else(|| {
                ServiceError::FailedPrecondition(format!(
                    "session `{id}` was not recorded (start it with record)"
                ))
            })?;
            let live = self.live.locked().get(id).cloned();
            let Some(session) = live.filter(|_| !info.finished) else {
                break info;
            };
            let ended = matches!(
                session.snapshot.locked().state,
                SessionState::Stopped | SessionState::Faulted
            );
            if !ended || tokio::time::Instant::now() >= deadline {
                return Err(ServiceError::FailedPrecondition(format!(
                    "session `{id}` is still running: replay it once it has ended"
                )));
            }
            tokio::time::sleep(Duration::from_millis(10)).await;
        };
        let pattern = library::resolve(
            &self.storage,
            &PatternSel {
                library: row.library.clone(),
                version: Some(row.version),
            },
        )
        .await?
        .pattern;
        let h = info.header;
        let config = PolicyConfig {
            dt: 1.0 / row.tick_hz,
            ..PolicyConfig::default()
        };
        let mut policy = if h.offsets.len() == 1 {
            Policy::new(&pattern, &config)?
        } else {
            Policy::group(&pattern, &h.offsets, &config)?
        };
        policy.set_targets(&h.targets, 0.0)?;
        let session_config = SessionConfig {
            name: format!("replay-{id}"),
            mapping: h.mapping.clone(),
            soft_start: h.soft_start_s,
            watchdog: h.watchdog_s,
            ..SessionConfig::default()
        };
        let start = ReplayStart {
            robot: row.robot.clone(),
            joints: h.joints.iter().map(|j| j.name.clone()).collect(),
            tick_hz: row.tick_hz,
            recorded_ticks: info.ticks,
        };
        let replay = Replay::new(policy, h.joints, session_config, &h.pose)?;
        Ok((
            start,
            ReplayJob {
                storage: self.storage.clone(),
                db_id,
                replay,
                recorded_ticks: info.ticks,
                lost_ticks: info.lost_ticks,
                incomplete: info.lost_ticks > 0 || !info.finished,
            },
        ))
    }
}

/// A replay set up and ready to run.
#[derive(Debug)]
pub struct ReplayJob {
    storage: Storage,
    db_id: i64,
    replay: Replay,
    recorded_ticks: u64,
    lost_ticks: u64,
    incomplete: bool,
}

impl ReplayJob {
    /// Runs the replay chunk by chunk on the blocking pool, sending the
    /// replayed rows when `rows` (and the verdict last) to `out`; ends
    /// early, with `Ok`, when `out` is closed (the client left).
    pub async fn run(self, rows: bool, out: mpsc::Sender<ServiceResult<ReplayItem>>) {
        let Self {
            storage,
            db_id,
            mut replay,
            recorded_ticks,
            lost_ticks,
            incomplete,
        } = self;
        let mut seq = 0;
        loop {
            let chunk = match storage.get_record_chunk(db_id, seq).await {
                Ok(Some(c)) => c,
                Ok(None) => break,
                Err(e) => {
                    let _ = out.send(Err(e.into())).await;
                    return;
                }
            };
            seq += 1;
            let fed = tokio::task::spawn_blocking(move || {
                let mut ticks = Vec::new();
                let mut setpoints = Vec::new();
                let r = replay.feed(&chunk, |k, sp| {
                    if rows {
                        ticks.push(k);
                        setpoints.extend_from_slice(sp);
                    }
                });
                (replay, r, ticks, setpoints)
            })
            .await;
            let (back, r, ticks, setpoints) = match fed {
                Ok(v) => v,
                Err(e) => {
                    let _ = out
                        .send(Err(ServiceError::Internal(format!("replay: {e}"))))
                        .await;
                    return;
                }
            };
            replay = back;
            if let Err(e) = r {
                let _ = out.send(Err(e.into())).await;
                return;
            }
            if rows
                && out
                    .send(Ok(ReplayItem::Rows { ticks, setpoints }))
                    .await
                    .is_err()
            {
                return;
            }
            if out.is_closed() {
                return;
            }
        }
        let outcome = ReplayOutcome {
            report: replay.report(),
            recorded_ticks,
            lost_ticks,
            incomplete,
        };
        let _ = out.send(Ok(ReplayItem::Done(outcome))).await;
    }
}
