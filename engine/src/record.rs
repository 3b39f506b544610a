//! Recording a session for deterministic replay (issue 11).
//!
//! # What is recorded
//! Everything a tick depends on that does not come from the policy itself:
//! the robot's pose read before the first tick (the soft start and the
//! safety filter begin there), and for every *executed* tick its index
//! (missed deadlines skip indices), what [`Backend::read`] returned (the
//! raw measured positions of every backend joint, rad, and whether they
//! were fresh), whether the link was lost, and how many queued commands
//! the tick took. The commands themselves are kept by the handle when it
//! sends them (in queue order), so the RT thread never copies one. The
//! tick's output, the filtered setpoint of every backend joint (rad), is
//! recorded too: it is what a replay compares, bit for bit.
//!
//! # The RT path
//! The RT thread writes one fixed-size entry of `f64` slots per tick into
//! a preallocated [`rtrb`] ring ([`RecordLayout`]: sequence number, tick,
//! flags, measured, setpoint): a copy and a ring write, no allocation. The
//! handle drains it ([`SessionHandle::drain_record`]) into
//! [`RecordChunk`]s that the daemon stores. A full ring drops the entry
//! and counts it ([`SessionStats::record_lost`]); the sequence number then
//! shows the gap and the recording is *incomplete* from there: later
//! entries are discarded, since a replay cannot cross a tick whose inputs
//! are unknown.
//!
//! # Replay
//! [`Replay`] builds the same [`RtLoop`] as a live session around a
//! [`ReplayBackend`] that answers the recorded measurements, pushes each
//! recorded command onto the loop's own command queue just before the tick
//! that took it, and calls the same [`RtLoop::tick`] for every recorded
//! tick index: the live code path, not a re-implementation.
//!
//! [`Backend::read`]: crate::Backend::read
//! [`SessionHandle::drain_record`]: crate::SessionHandle::drain_record
//! [`SessionStats::record_lost`]: crate::SessionStats::record_lost

use std::collections::VecDeque;
use std::sync::Arc;
use std::sync::atomic::Ordering;

use motion_policy::{EffectiveParams, Policy};
use rtrb::{Consumer, Producer, RingBuffer};

use crate::backend::Backend;
use crate::clock::SimulatedClock;
use crate::command::{Command, StopMode};
use crate::config::SessionConfig;
use crate::error::EngineError;
use crate::frame::FrameLayout;
use crate::handle::Shared;
use crate::rt_loop::{Queues, RtLoop};
use crate::safety::JointLimits;

/// Flag: the tick's measurement was fresh.
const FRESH: u64 = 1;
/// Flag: the backend reported its link lost.
const LINK_LOST: u64 = 2;
/// Flag: the entry is the pose read before the first tick.
const POSE: u64 = 4;
/// Flag: the backend reported itself fenced (lease not renewed in time).
const FENCED: u64 = 8;
/// The number of queued commands the tick took sits above this bit.
const COMMANDS_SHIFT: u32 = 8;

/// Default capacity of the record ring, entries (ticks): 4 s at 1 kHz,
/// 2 MB for 29 joints. The daemon drains it every 1–5 ms.
pub const RECORD_CAPACITY: usize = 4096;

/// Version byte of an encoded [`RecordChunk`].
const CHUNK_FORMAT: u8 = 1;

/// The `f64` slots of one record entry for a backend of `joints` joints:
/// `[seq, tick, flags, measured × joints, setpoint × joints]` (integers as
/// their bits).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct RecordLayout {
    joints: usize,
}

impl RecordLayout {
    pub(crate) fn new(joints: usize) -> Self {
        Self { joints }
    }

    pub(crate) fn len(self) -> usize {
        3 + 2 * self.joints
    }
}

/// The RT side of a recording: the ring and one entry being filled.
#[derive(Debug)]
pub(crate) struct RtRecorder {
    ring: Producer<f64>,
    entry: Vec<f64>,
    layout: RecordLayout,
    seq: u64,
    flags: u64,
}

impl RtRecorder {
    /// Not on the RT path: allocates the entry.
    pub(crate) fn new(ring: Producer<f64>, joints: usize) -> Self {
        let layout = RecordLayout::new(joints);
        Self {
            ring,
            entry: vec![0.0; layout.len()],
            layout,
            seq: 0,
            flags: 0,
        }
    }

    /// Starts the entry of a tick.
    pub(crate) fn begin(&mut self) {
        self.flags = 0;
    }

    /// The raw read of this tick (before screening).
    pub(crate) fn measured(&mut self, raw: &[f64], fresh: bool) {
        let m = self.layout.joints;
        self.entry[3..3 + m].copy_from_slice(raw);
        if fresh {
            self.flags |= FRESH;
        }
    }

    /// The link state of this tick.
    pub(crate) fn link_lost(&mut self, lost: bool) {
        if lost {
            self.flags |= LINK_LOST;
        }
    }

    /// The fence state of this tick.
    pub(crate) fn fenced(&mut self, fenced: bool) {
        if fenced {
            self.flags |= FENCED;
        }
    }

    /// One queued command taken by this tick.
    pub(crate) fn command_taken(&mut self) {
        self.flags += 1 << COMMANDS_SHIFT;
    }

    /// The pose read before the first tick (entry 0).
    pub(crate) fn pose(&mut self, pose: &[f64], shared: &Shared) {
        self.flags = POSE;
        self.measured(pose, false);
        self.finish(0, pose, shared);
    }

    /// Ends the entry with the tick's setpoints and writes it; a full ring
    /// drops it and counts it.
    pub(crate) fn finish(&mut self, tick: u64, setpoint: &[f64], shared: &Shared) {
        let m = self.layout.joints;
        self.entry[0] = f64::from_bits(self.seq);
        self.entry[1] = f64::from_bits(tick);
        self.entry[2] = f64::from_bits(self.flags);
        self.entry[3 + m..].copy_from_slice(setpoint);
        self.seq += 1;
        match self.ring.write_chunk_uninit(self.layout.len()) {
            Ok(chunk) => {
                chunk.fill_from_iter(self.entry.iter().copied());
            }
            Err(_) => {
                shared.record_lost.fetch_add(1, Ordering::Relaxed);
            }
        }
    }
}

/// Recorded ticks in columns, as stored: the unit the daemon writes and
/// reads back (one chunk per row). Per tick: the tick index, whether the
/// read was fresh and the link lost, the raw measured position of every
/// backend joint (rad) and the filtered setpoint of every backend joint
/// (rad); plus the queued commands with the tick that took them.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RecordChunk {
    /// Backend joints per tick.
    pub joints: usize,
    /// Executed tick indices, increasing (gaps are missed deadlines).
    pub ticks: Vec<u64>,
    /// Per tick: bit 0 fresh, bit 1 link lost.
    pub flags: Vec<u8>,
    /// Measured positions, tick-major (`ticks.len() × joints`), rad.
    pub measured: Vec<f64>,
    /// Setpoints, tick-major (`ticks.len() × joints`), rad.
    pub setpoints: Vec<f64>,
    /// Queued commands with the tick that took them, in the order taken.
    pub commands: Vec<(u64, Command)>,
}

impl RecordChunk {
    /// An empty chunk for `joints` backend joints.
    pub fn new(joints: usize) -> Self {
        Self {
            joints,
            ..Self::default()
        }
    }

    /// Ticks in the chunk.
    pub fn len(&self) -> usize {
        self.ticks.len()
    }

    /// No ticks.
    pub fn is_empty(&self) -> bool {
        self.ticks.is_empty()
    }

    /// Keeps the first `n` ticks (and the commands those ticks took).
    pub fn truncate(&mut self, n: usize) {
        if n >= self.ticks.len() {
            return;
        }
        let last = n.checked_sub(1).map(|i| self.ticks[i]);
        self.ticks.truncate(n);
        self.flags.truncate(n);
        self.measured.truncate(n * self.joints);
        self.setpoints.truncate(n * self.joints);
        self.commands
            .retain(|(tick, _)| last.is_some_and(|l| *tick <= l));
    }

    /// Tick `i`'s setpoints, rad.
    pub fn setpoint(&self, i: usize) -> &[f64] {
        &self.setpoints[i * self.joints..(i + 1) * self.joints]
    }

    /// Tick `i`'s measured positions, rad.
    pub fn measurement(&self, i: usize) -> &[f64] {
        &self.measured[i * self.joints..(i + 1) * self.joints]
    }

    /// Little-endian bytes: format byte, joints (u32), ticks (u32), the
    /// tick indices (u64 each), the flags (u8 each), measured and setpoints
    /// (f64 each, tick-major), commands (u32 count, then each command).
    /// About `(9 + 16 × joints)` bytes a tick.
    pub fn encode(&self) -> Vec<u8> {
        let n = self.ticks.len();
        let mut out = Vec::with_capacity(9 + n * (9 + 16 * self.joints) + 64);
        out.push(CHUNK_FORMAT);
        out.extend_from_slice(&(self.joints as u32).to_le_bytes());
        out.extend_from_slice(&(n as u32).to_le_bytes());
        for t in &self.ticks {
            out.extend_from_slice(&t.to_le_bytes());
        }
        out.extend_from_slice(&self.flags);
        for v in self.measured.iter().chain(&self.setpoints) {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out.extend_from_slice(&(self.commands.len() as u32).to_le_bytes());
        for (tick, c) in &self.commands {
            out.extend_from_slice(&tick.to_le_bytes());
            encode_command(c, &mut out);
        }
        out
    }

    /// Reads [`encode`](Self::encode)'s bytes back; the error says what is
    /// wrong (truncated, unknown format or command).
    pub fn decode(bytes: &[u8]) -> Result<Self, EngineError> {
        let mut r = Reader { bytes, at: 0 };
        let format = r.u8()?;
        if format != CHUNK_FORMAT {
            return Err(EngineError::BadRecord(format!(
                "chunk format {format}, this daemon reads {CHUNK_FORMAT}"
            )));
        }
        let joints = r.u32()? as usize;
        let n = r.u32()? as usize;
        // Bound what the sizes claim by what is there before allocating.
        let need = n
            .checked_mul(9 + 16 * joints)
            .ok_or_else(|| EngineError::BadRecord("chunk sizes overflow".into()))?;
        if need > bytes.len() {
            return Err(EngineError::BadRecord(format!(
                "chunk claims {n} ticks of {joints} joints in {} bytes",
                bytes.len()
            )));
        }
        let ticks = (0..n).map(|_| r.u64()).collect::<Result<Vec<_>, _>>()?;
        let flags = r.take(n)?.to_vec();
        let measured = (0..n * joints).map(|_| r.f64()).collect::<Result<_, _>>()?;
        let setpoints = (0..n * joints).map(|_| r.f64()).collect::<Result<_, _>>()?;
        let count = r.u32()? as usize;
        let mut commands = Vec::with_capacity(count.min(bytes.len()));
        for _ in 0..count {
            let tick = r.u64()?;
            commands.push((tick, decode_command(&mut r)?));
        }
        if r.at != bytes.len() {
            return Err(EngineError::BadRecord(format!(
                "{} bytes after the chunk",
                bytes.len() - r.at
            )));
        }
        Ok(Self {
            joints,
            ticks,
            flags,
            measured,
            setpoints,
            commands,
        })
    }
}

fn put_f64s(out: &mut Vec<u8>, vs: &[f64]) {
    for v in vs {
        out.extend_from_slice(&v.to_le_bytes());
    }
}

fn encode_command(c: &Command, out: &mut Vec<u8>) {
    match c {
        Command::SetTargets { targets, ramp } => {
            out.push(0);
            put_f64s(
                out,
                &[
                    targets.e0,
                    targets.k,
                    targets.alpha_u,
                    targets.alpha_y,
                    *ramp,
                ],
            );
            out.extend_from_slice(&(targets.midpoint.len() as u32).to_le_bytes());
            put_f64s(out, &targets.midpoint);
        }
        Command::Stop(mode) => {
            out.push(1);
            let (kind, seconds) = match mode {
                StopMode::Hold => (0, 0.0),
                StopMode::EndOfCycle => (1, 0.0),
                StopMode::Decay { seconds } => (2, *seconds),
            };
            out.push(kind);
            put_f64s(out, &[seconds]);
        }
        Command::Block {
            start_in,
            duration,
            mask,
        } => {
            out.push(2);
            put_f64s(out, &[*start_in, *duration]);
            out.extend_from_slice(&(mask.len() as u32).to_le_bytes());
            out.extend(mask.iter().map(|&b| u8::from(b)));
        }
        Command::Push {
            start_in,
            duration,
            link,
            force,
        } => {
            out.push(3);
            put_f64s(out, &[*start_in, *duration]);
            out.extend_from_slice(&(*link as u64).to_le_bytes());
            put_f64s(out, force);
        }
    }
}

fn decode_command(r: &mut Reader<'_>) -> Result<Command, EngineError> {
    Ok(match r.u8()? {
        0 => {
            let (e0, k, alpha_u, alpha_y, ramp) =
                (r.f64()?, r.f64()?, r.f64()?, r.f64()?, r.f64()?);
            let n = r.u32()? as usize;
            let midpoint = (0..n).map(|_| r.f64()).collect::<Result<_, _>>()?;
            Command::SetTargets {
                targets: EffectiveParams {
                    e0,
                    k,
                    midpoint,
                    alpha_u,
                    alpha_y,
                },
                ramp,
            }
        }
        1 => {
            let kind = r.u8()?;
            let seconds = r.f64()?;
            Command::Stop(match kind {
                0 => StopMode::Hold,
                1 => StopMode::EndOfCycle,
                2 => StopMode::Decay { seconds },
                other => {
                    return Err(EngineError::BadRecord(format!("stop mode {other}")));
                }
            })
        }
        2 => {
            let (start_in, duration) = (r.f64()?, r.f64()?);
            let n = r.u32()? as usize;
            let mask = r.take(n)?.iter().map(|&b| b != 0).collect();
            Command::Block {
                start_in,
                duration,
                mask,
            }
        }
        3 => {
            let (start_in, duration) = (r.f64()?, r.f64()?);
            let link = r.u64()? as usize;
            let force = [r.f64()?, r.f64()?, r.f64()?];
            Command::Push {
                start_in,
                duration,
                link,
                force,
            }
        }
        other => return Err(EngineError::BadRecord(format!("command kind {other}"))),
    })
}

/// A bounds-checked little-endian reader.
struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize) -> Result<&'a [u8], EngineError> {
        let end = self
            .at
            .checked_add(n)
            .filter(|&e| e <= self.bytes.len())
            .ok_or_else(|| EngineError::BadRecord("chunk truncated".into()))?;
        let s = &self.bytes[self.at..end];
        self.at = end;
        Ok(s)
    }
    fn u8(&mut self) -> Result<u8, EngineError> {
        Ok(self.take(1)?[0])
    }
    fn u32(&mut self) -> Result<u32, EngineError> {
        let mut b = [0; 4];
        b.copy_from_slice(self.take(4)?);
        Ok(u32::from_le_bytes(b))
    }
    fn u64(&mut self) -> Result<u64, EngineError> {
        let mut b = [0; 8];
        b.copy_from_slice(self.take(8)?);
        Ok(u64::from_le_bytes(b))
    }
    fn f64(&mut self) -> Result<f64, EngineError> {
        Ok(f64::from_bits(self.u64()?))
    }
}

/// The handle's side of a recording: the ring's consumer and the commands
/// sent and not yet taken by a tick.
#[derive(Debug)]
pub(crate) struct Recorder {
    ring: Consumer<f64>,
    layout: RecordLayout,
    entry: Vec<f64>,
    /// Commands pushed onto the queue, oldest first (the RT thread takes
    /// them in this order).
    sent: VecDeque<Command>,
    /// The next entry's sequence number.
    next_seq: u64,
    pose: Option<Vec<f64>>,
    /// An entry was lost: nothing after it is kept.
    incomplete: bool,
}

impl Recorder {
    pub(crate) fn new(ring: Consumer<f64>, joints: usize) -> Self {
        let layout = RecordLayout::new(joints);
        Self {
            ring,
            layout,
            entry: Vec::with_capacity(layout.len()),
            sent: VecDeque::new(),
            next_seq: 0,
            pose: None,
            incomplete: false,
        }
    }

    /// Keeps a copy of a command the queue accepted.
    pub(crate) fn sent(&mut self, c: &Command) {
        if !self.incomplete {
            self.sent.push_back(c.clone());
        }
    }

    pub(crate) fn pose(&self) -> Option<&[f64]> {
        self.pose.as_deref()
    }

    pub(crate) fn incomplete(&self) -> bool {
        self.incomplete
    }

    /// Moves the entries written so far into `out` (whose `joints` must be
    /// this recording's); after a lost entry they are consumed and dropped.
    pub(crate) fn drain(&mut self, out: &mut RecordChunk) {
        let m = self.layout.joints;
        while let Ok(chunk) = self.ring.read_chunk(self.layout.len()) {
            let (a, b) = chunk.as_slices();
            self.entry.clear();
            self.entry.extend_from_slice(a);
            self.entry.extend_from_slice(b);
            chunk.commit_all();
            if self.incomplete {
                continue;
            }
            let e = &self.entry;
            let (seq, tick, flags) = (e[0].to_bits(), e[1].to_bits(), e[2].to_bits());
            if seq != self.next_seq {
                self.incomplete = true;
                self.sent.clear();
                continue;
            }
            self.next_seq += 1;
            if flags & POSE != 0 {
                self.pose = Some(e[3..3 + m].to_vec());
                continue;
            }
            for _ in 0..flags >> COMMANDS_SHIFT {
                if let Some(c) = self.sent.pop_front() {
                    out.commands.push((tick, c));
                }
            }
            out.ticks.push(tick);
            out.flags.push((flags & (FRESH | LINK_LOST | FENCED)) as u8);
            out.measured.extend_from_slice(&e[3..3 + m]);
            out.setpoints.extend_from_slice(&e[3 + m..]);
        }
    }
}

/// Capacity of the replay's command queue: a live tick takes at most the
/// live queue's capacity.
const REPLAY_COMMANDS: usize = 64;

/// A backend that answers what was recorded: set before each tick.
#[derive(Debug)]
pub struct ReplayBackend {
    joints: Vec<JointLimits>,
    measured: Vec<f64>,
    fresh: bool,
    link_lost: bool,
    fenced: bool,
}

impl Backend for ReplayBackend {
    fn joints(&self) -> &[JointLimits] {
        &self.joints
    }
    fn read(&mut self, _t: f64, measured: &mut [f64]) -> bool {
        measured.copy_from_slice(&self.measured);
        self.fresh
    }
    fn write(&mut self, _t: f64, _positions: &[f64], _velocities: &[f64]) {}
    fn block(&mut self, _start: f64, _end: f64, _mask: Vec<bool>) -> Result<(), Vec<bool>> {
        Ok(())
    }
    fn push(&mut self, _start: f64, _end: f64, _link: usize, _force: [f64; 3]) -> bool {
        true
    }
    fn link_lost(&mut self) -> bool {
        self.link_lost
    }
    fn fenced(&mut self) -> bool {
        self.fenced
    }
}

/// Where a replay first left the recording.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReplayDifference {
    /// Tick index.
    pub tick: u64,
    /// Backend joint index.
    pub joint: usize,
    /// The recorded setpoint, rad.
    pub recorded: f64,
    /// The replayed setpoint, rad.
    pub replayed: f64,
}

/// A replay's verdict so far.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ReplayReport {
    /// Ticks replayed and compared.
    pub ticks: u64,
    /// The first setpoint whose bits differ (`None`: all identical).
    pub first_difference: Option<ReplayDifference>,
}

/// Re-runs a recorded session through the live tick, in simulated time.
pub struct Replay {
    rt: RtLoop<ReplayBackend, SimulatedClock>,
    commands: Producer<Command>,
    garbage: Consumer<Command>,
    frames: Consumer<f64>,
    joints: usize,
    report: ReplayReport,
}

impl std::fmt::Debug for Replay {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Replay")
            .field("joints", &self.joints)
            .field("report", &self.report)
            .finish_non_exhaustive()
    }
}

impl Replay {
    /// Sets up the loop as [`spawn`](crate::spawn) did for the recorded
    /// session: the same `policy` (as it was at the start), the backend's
    /// `joints`, the same `config` (its `schedule` included) and the pose
    /// recorded before the first tick.
    pub fn new(
        policy: Policy,
        joints: Vec<JointLimits>,
        mut config: SessionConfig,
        pose: &[f64],
    ) -> Result<Self, EngineError> {
        config.check(policy.dofs(), &joints)?;
        if pose.len() != joints.len() {
            return Err(EngineError::BadRecord(format!(
                "pose of {} joints for a robot of {}",
                pose.len(),
                joints.len()
            )));
        }
        config.record = false;
        config.max_ticks = None;
        let m = joints.len();
        let layout = FrameLayout::of(&policy);
        let (commands, rt_commands) = RingBuffer::new(REPLAY_COMMANDS);
        let (rt_garbage, garbage) = RingBuffer::new(REPLAY_COMMANDS + config.schedule.len());
        let (rt_frames, frames) = RingBuffer::new(layout.len());
        let backend = ReplayBackend {
            joints,
            measured: pose.to_vec(),
            fresh: false,
            link_lost: false,
            fenced: false,
        };
        let queues = Queues {
            commands: rt_commands,
            garbage: rt_garbage,
            frames: rt_frames,
            record: None,
        };
        let rt = RtLoop::new(
            policy,
            backend,
            SimulatedClock::new(),
            config,
            queues,
            Arc::new(Shared::default()),
        );
        Ok(Self {
            rt,
            commands,
            garbage,
            frames,
            joints: m,
            report: ReplayReport::default(),
        })
    }

    /// Replays every tick of `chunk` (in order, after the previous
    /// chunks'), comparing each setpoint's bits with the recorded one;
    /// `on_tick(tick, setpoints)` sees every replayed tick.
    pub fn feed(
        &mut self,
        chunk: &RecordChunk,
        mut on_tick: impl FnMut(u64, &[f64]),
    ) -> Result<(), EngineError> {
        if chunk.joints != self.joints {
            return Err(EngineError::BadRecord(format!(
                "chunk of {} joints for a robot of {}",
                chunk.joints, self.joints
            )));
        }
        let mut commands = chunk.commands.iter().peekable();
        for (i, &tick) in chunk.ticks.iter().enumerate() {
            while let Some((_, c)) = commands.next_if(|(at, _)| *at <= tick) {
                self.commands.push(c.clone()).map_err(|_| {
                    EngineError::BadRecord(format!("too many commands at tick {tick}"))
                })?;
            }
            let b = self.rt.backend_mut();
            b.measured.copy_from_slice(chunk.measurement(i));
            b.fresh = chunk.flags[i] & FRESH as u8 != 0;
            b.link_lost = chunk.flags[i] & LINK_LOST as u8 != 0;
            b.fenced = chunk.flags[i] & FENCED as u8 != 0;
            self.rt.tick(tick);
            while self.garbage.pop().is_ok() {}
            if let Ok(c) = self.frames.read_chunk(self.frames.slots()) {
                c.commit_all();
            }
            let replayed = self.rt.setpoints();
            if self.report.first_difference.is_none()
                && let Some((joint, (&rec, &rep))) = chunk
                    .setpoint(i)
                    .iter()
                    .zip(replayed)
                    .enumerate()
                    .find(|(_, (a, b))| a.to_bits() != b.to_bits())
            {
                self.report.first_difference = Some(ReplayDifference {
                    tick,
                    joint,
                    recorded: rec,
                    replayed: rep,
                });
            }
            self.report.ticks += 1;
            on_tick(tick, replayed);
        }
        Ok(())
    }

    /// The verdict over the ticks fed so far.
    pub fn report(&self) -> ReplayReport {
        self.report
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_chunk_decodes_to_what_was_encoded() {
        let chunk = RecordChunk {
            joints: 2,
            ticks: vec![0, 1, 3],
            flags: vec![1, 0, 3],
            measured: vec![0.1, -0.2, 0.3, f64::NAN, 0.5, 0.6],
            setpoints: vec![1.0, 2.0, 3.0, 4.0, 5.0, -0.0],
            commands: vec![
                (
                    1,
                    Command::SetTargets {
                        targets: EffectiveParams {
                            e0: 1.5,
                            k: 6.0,
                            midpoint: vec![0.1, 0.2],
                            alpha_u: 10.0,
                            alpha_y: 0.0,
                        },
                        ramp: 0.5,
                    },
                ),
                (
                    3,
                    Command::Block {
                        start_in: 0.0,
                        duration: 2.0,
                        mask: vec![true, false],
                    },
                ),
                (
                    3,
                    Command::Push {
                        start_in: 0.1,
                        duration: 0.2,
                        link: 4,
                        force: [1.0, 2.0, 3.0],
                    },
                ),
                (3, Command::Stop(StopMode::Decay { seconds: 2.0 })),
                (3, Command::Stop(StopMode::EndOfCycle)),
            ],
        };
        let bytes = chunk.encode();
        let back = RecordChunk::decode(&bytes).expect("decodes");
        assert_eq!(back.encode(), bytes);
        assert_eq!(back.ticks, chunk.ticks);
        assert_eq!(back.commands, chunk.commands);
        assert!(back.measured[3].is_nan());
        assert_eq!(back.setpoints[5].to_bits(), (-0.0f64).to_bits());
        for cut in [0, 5, bytes.len() - 1] {
            assert!(RecordChunk::decode(&bytes[..cut]).is_err(), "cut at {cut}");
        }
        let mut huge = bytes.clone();
        huge[5..9].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(RecordChunk::decode(&huge).is_err());
    }
}
