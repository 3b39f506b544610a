//! A remote robot as a backend: two lock-free queues between the RT thread
//! and the async task that serves the robot's network link.
//!
//! Measurements come in through one single-producer queue, setpoints go out
//! through another; the RT side ([`RemoteBackend`]) never blocks: it takes
//! the newest complete measurement (older ones are skipped) and drops a
//! setpoint when the link side is not draining (counted). The link side
//! ([`RemoteLinkEnds`]) is owned by whichever network connection currently
//! serves the robot: on a reconnect the new connection takes the same ends,
//! so the session survives a dropped link.
//!
//! The link side says when its link ends or fails
//! ([`RemoteLinkEnds::report_link_lost`]) and when a new one is up
//! ([`RemoteLinkEnds::report_link_up`]); the state crosses to the RT thread
//! in one atomic (an epoch: odd while lost, bumped on every change), so the
//! session holds at its next tick instead of after the watchdog, and a loss
//! and reconnect between two ticks still hold for one tick. The session
//! resumes (through the soft-start blend) at the first fresh measurement of
//! the new link.
//!
//! After each setpoint it writes, the RT side wakes the link side through
//! the pair's [`LinkSignal`] (an `eventfd` on Linux), so the link task
//! forwards it at once instead of at its next poll; the signal belongs to
//! the pair, so a reconnecting link keeps using it.
//!
//! The other way, each measurement the link side pushes wakes the RT thread
//! through a second signal of the pair, so a robot-paced session starts its
//! tick on the robot's state ([`Arrivals`], see
//! [`SessionConfig::pace_early`](crate::SessionConfig::pace_early)) instead
//! of at its next deadline.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use rtrb::{Consumer, Producer, RingBuffer};

use crate::backend::Backend;
use crate::clock::Arrivals;
use crate::fence::LeaseFence;
use crate::safety::JointLimits;
use crate::signal::LinkSignal;

/// Measurements the queue holds (at 1 kHz: 64 ms of backlog).
pub const MEASUREMENT_SLOTS: usize = 64;
/// Setpoints the queue holds.
pub const SETPOINT_SLOTS: usize = 256;

/// Counters shared by both ends.
#[derive(Debug, Default)]
pub struct RemoteCounters {
    /// Measurements taken by the RT thread.
    pub measurements: AtomicU64,
    /// Measurements dropped because the queue was full.
    pub dropped_measurements: AtomicU64,
    /// Setpoints dropped because the link did not drain them.
    pub dropped_setpoints: AtomicU64,
    /// Setpoints not sent because the lease fence was closed.
    pub fenced_setpoints: AtomicU64,
}

/// What both ends share.
#[derive(Debug, Default)]
struct Shared {
    counters: RemoteCounters,
    /// Link epoch: odd while the link is lost; +1 on every change.
    link: AtomicU64,
    /// This daemon's right to drive the robot (unset: unfenced, one
    /// daemon). Set once, before the RT thread starts.
    fence: std::sync::OnceLock<Arc<LeaseFence>>,
}

impl Shared {
    fn fence_closed(&self) -> bool {
        self.fence.get().is_some_and(|f| !f.is_open())
    }
}

/// The pair's wake-up, when the platform has one.
type Signal = Option<Arc<LinkSignal>>;

/// The RT thread's side.
#[derive(Debug)]
pub struct RemoteBackend {
    joints: Vec<JointLimits>,
    measurements: Consumer<f64>,
    setpoints: Producer<f64>,
    latest: Vec<f64>,
    /// Sequence number of the newest measurement taken (0 = none yet).
    seq: u64,
    tick: u64,
    /// The link epoch seen at the previous tick.
    seen_link: u64,
    /// The fence as this tick's [`Backend::fenced`] saw it: `write` follows
    /// the same decision as the hold (one clock read per tick).
    fenced_now: bool,
    shared: Arc<Shared>,
    signal: Signal,
    /// Notified by the link side after each measurement it queues.
    arrival: Signal,
}

/// One setpoint as the link side reads it.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Setpoint {
    /// Tick index.
    pub tick: u64,
    /// Session time, seconds.
    pub t: f64,
    /// Sequence number of the newest measurement the tick had used.
    pub measurement_seq: u64,
    /// Positions, rad.
    pub position: Vec<f64>,
    /// Velocities, rad/s.
    pub velocity: Vec<f64>,
}

/// The network side: owned by the task serving the robot's current link.
#[derive(Debug)]
pub struct RemoteLinkEnds {
    joints: usize,
    measurements: Producer<f64>,
    setpoints: Consumer<f64>,
    shared: Arc<Shared>,
    signal: Signal,
    arrival: Signal,
}

/// Both sides of a remote robot whose last known pose is `initial` (rad;
/// the soft start begins there). The link starts up. The pair gets a
/// [`LinkSignal`] each way when the platform has them and file descriptors
/// are free (see [`RemoteLinkEnds::signal`]; without the arrival signal
/// the session keeps its deadlines).
pub fn remote_backend(
    joints: Vec<JointLimits>,
    initial: Vec<f64>,
) -> (RemoteBackend, RemoteLinkEnds) {
    let m = joints.len();
    let (mp, mc) = RingBuffer::new((1 + m) * MEASUREMENT_SLOTS);
    let (sp, sc) = RingBuffer::new((3 + 2 * m) * SETPOINT_SLOTS);
    let shared = Arc::new(Shared::default());
    let signal = LinkSignal::new().ok().map(Arc::new);
    let arrival = LinkSignal::new().ok().map(Arc::new);
    let mut latest = initial;
    latest.resize(m, 0.0);
    (
        RemoteBackend {
            joints,
            measurements: mc,
            setpoints: sp,
            latest,
            seq: 0,
            tick: 0,
            seen_link: 0,
            fenced_now: false,
            shared: shared.clone(),
            signal: signal.clone(),
            arrival: arrival.clone(),
        },
        RemoteLinkEnds {
            joints: m,
            measurements: mp,
            setpoints: sc,
            shared,
            signal,
            arrival,
        },
    )
}

impl RemoteBackend {
    /// Drives the robot only while `fence` is open: past it the session
    /// holds (cause `lease_expired`), no setpoint is queued, and the link
    /// side discards what was queued before instead of sending it (see
    /// [`LeaseFence`]). Call before the session starts; a second call
    /// changes nothing.
    pub fn fence_with(&mut self, fence: Arc<LeaseFence>) {
        let _ = self.shared.fence.set(fence);
    }
}

/// The robot's states pace the session's ticks: a state the link side
/// queued is waiting in the measurement ring, and its arrival signal (an
/// eventfd) wakes the RT thread blocked in `poll(2)` between ticks.
impl Arrivals for RemoteBackend {
    fn pending(&self) -> usize {
        self.measurements.slots() / (1 + self.joints.len())
    }

    fn wait(&mut self, timeout: std::time::Duration, seen: usize) {
        let Some(arrival) = &self.arrival else {
            std::thread::sleep(timeout);
            return;
        };
        arrival.drain();
        if self.pending() > seen {
            return;
        }
        // An error (EINTR, or none left to report) only ends this wait
        // early: the caller checks the queue and the clock again.
        let _ = arrival.wait(timeout);
    }
}

impl Backend for RemoteBackend {
    fn arrivals(&mut self) -> Option<&mut dyn Arrivals> {
        if self.arrival.is_some() {
            Some(self)
        } else {
            None
        }
    }

    fn joints(&self) -> &[JointLimits] {
        &self.joints
    }

    fn fenced(&mut self) -> bool {
        self.fenced_now = self.shared.fence_closed();
        self.fenced_now
    }

    fn link_lost(&mut self) -> bool {
        let epoch = self.shared.link.load(Ordering::Acquire);
        let lost = epoch & 1 == 1 || epoch != self.seen_link;
        self.seen_link = epoch;
        lost
    }

    fn read(&mut self, _t: f64, measured: &mut [f64]) -> bool {
        let stride = 1 + self.joints.len();
        let mut fresh = false;
        while self.measurements.slots() >= stride {
            let Ok(chunk) = self.measurements.read_chunk(stride) else {
                break;
            };
            let (a, b) = chunk.as_slices();
            let seq = if a.is_empty() { b[0] } else { a[0] } as u64;
            for (i, v) in a.iter().chain(b).skip(1).enumerate() {
                self.latest[i] = *v;
            }
            chunk.commit_all();
            self.seq = seq;
            fresh = true;
            self.shared
                .counters
                .measurements
                .fetch_add(1, Ordering::Relaxed);
        }
        measured.copy_from_slice(&self.latest);
        fresh
    }

    fn write(&mut self, t: f64, positions: &[f64], velocities: &[f64]) {
        let stride = 3 + 2 * self.joints.len();
        let tick = self.tick;
        self.tick += 1;
        if self.fenced_now {
            // Not ours to drive: the robot's own timeout holds it.
            self.shared
                .counters
                .fenced_setpoints
                .fetch_add(1, Ordering::Relaxed);
            return;
        }
        let Ok(mut chunk) = self.setpoints.write_chunk(stride) else {
            self.shared
                .counters
                .dropped_setpoints
                .fetch_add(1, Ordering::Relaxed);
            return;
        };
        let (a, b) = chunk.as_mut_slices();
        let head = [tick as f64, t, self.seq as f64];
        let values = head.iter().chain(positions).chain(velocities);
        for (slot, v) in a.iter_mut().chain(b.iter_mut()).zip(values) {
            *slot = *v;
        }
        chunk.commit_all();
        if let Some(signal) = &self.signal {
            signal.notify();
        }
    }
}

impl RemoteLinkEnds {
    /// Joints per record.
    pub fn joints(&self) -> usize {
        self.joints
    }

    /// Queues one measurement (`positions.len()` must equal the joint
    /// count; the caller validates). False when the queue is full (the RT
    /// thread is not taking them; counted).
    pub fn push_measurement(&mut self, seq: u64, positions: &[f64]) -> bool {
        let stride = 1 + self.joints;
        if positions.len() != self.joints {
            return false;
        }
        let Ok(mut chunk) = self.measurements.write_chunk(stride) else {
            self.shared
                .counters
                .dropped_measurements
                .fetch_add(1, Ordering::Relaxed);
            return false;
        };
        let (a, b) = chunk.as_mut_slices();
        let head = [seq as f64];
        for (slot, v) in a
            .iter_mut()
            .chain(b.iter_mut())
            .zip(head.iter().chain(positions))
        {
            *slot = *v;
        }
        chunk.commit_all();
        if let Some(arrival) = &self.arrival {
            arrival.notify();
        }
        true
    }

    /// Takes the oldest queued setpoint into `out`; false when none, and
    /// false (the queue discarded, counted as fenced) while the lease
    /// fence is closed: setpoints queued before the fence closed must not
    /// reach a robot another daemon may be driving by the time a stalled
    /// link task gets to them.
    pub fn pop_setpoint(&mut self, out: &mut Setpoint) -> bool {
        if self.shared.fence_closed() {
            let n = self.discard_setpoints();
            self.shared
                .counters
                .fenced_setpoints
                .fetch_add(n as u64, Ordering::Relaxed);
            return false;
        }
        let m = self.joints;
        let stride = 3 + 2 * m;
        let Ok(chunk) = self.setpoints.read_chunk(stride) else {
            return false;
        };
        let (a, b) = chunk.as_slices();
        let mut it = a.iter().chain(b).copied();
        let mut next = || it.next().unwrap_or(f64::NAN);
        out.tick = next() as u64;
        out.t = next();
        out.measurement_seq = next() as u64;
        out.position.clear();
        out.velocity.clear();
        for _ in 0..m {
            out.position.push(next());
        }
        for _ in 0..m {
            out.velocity.push(next());
        }
        chunk.commit_all();
        true
    }

    /// Drops every queued setpoint (a new link must not replay old ones);
    /// returns how many.
    pub fn discard_setpoints(&mut self) -> usize {
        let stride = 3 + 2 * self.joints;
        let n = self.setpoints.slots() / stride;
        if let Ok(chunk) = self.setpoints.read_chunk(n * stride) {
            chunk.commit_all();
        }
        n
    }

    /// The wake-up the RT thread notifies after each setpoint it queues:
    /// await it (e.g. `tokio::io::unix::AsyncFd` on a clone of the `Arc`),
    /// [`LinkSignal::drain`] it, then [`pop_setpoint`](Self::pop_setpoint)
    /// until empty. `None` off Linux or when no file descriptor was free:
    /// then poll the setpoint ring.
    pub fn signal(&self) -> Option<&Arc<LinkSignal>> {
        self.signal.as_ref()
    }

    /// The shared counters.
    pub fn counters(&self) -> &RemoteCounters {
        &self.shared.counters
    }

    /// Tells the session that the robot's link ended or failed (stream
    /// closed, reset, error): it holds at its next tick, with the cause
    /// [`HoldCause::LinkLost`](crate::HoldCause::LinkLost). Idempotent;
    /// lock-free (one atomic), callable from any thread.
    pub fn report_link_lost(&self) {
        self.change_link(1);
    }

    /// Tells the session that a new link serves the robot (after
    /// [`discard_setpoints`](Self::discard_setpoints)): it resumes, through
    /// the soft-start blend, at the first fresh measurement pushed from now
    /// on. Idempotent; lock-free.
    pub fn report_link_up(&self) {
        self.change_link(0);
    }

    /// False between [`report_link_lost`](Self::report_link_lost) and the
    /// next [`report_link_up`](Self::report_link_up).
    pub fn is_link_up(&self) -> bool {
        self.shared.link.load(Ordering::Acquire) & 1 == 0
    }

    /// Moves the epoch to the next value with parity `parity` (no change
    /// when it already has it).
    fn change_link(&self, parity: u64) {
        let _ = self
            .shared
            .link
            .fetch_update(Ordering::AcqRel, Ordering::Acquire, |e| {
                (e & 1 != parity).then_some(e + 1)
            });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn limits(n: usize) -> Vec<JointLimits> {
        (0..n)
            .map(|i| JointLimits {
                name: format!("j{i}"),
                lower: -1.0,
                upper: 1.0,
                max_velocity: 5.0,
            })
            .collect()
    }

    #[test]
    fn newest_measurement_wins_and_staleness_is_reported() {
        let (mut be, mut link) = remote_backend(limits(2), vec![0.1, 0.2]);
        let mut m = [0.0; 2];
        assert!(!be.read(0.0, &mut m));
        assert_eq!(m, [0.1, 0.2], "the initial pose until a measurement");
        assert!(link.push_measurement(1, &[0.3, 0.4]));
        assert!(link.push_measurement(2, &[0.5, 0.6]));
        assert!(be.read(0.001, &mut m));
        assert_eq!(m, [0.5, 0.6]);
        assert!(!be.read(0.002, &mut m), "nothing new");
        assert_eq!(m, [0.5, 0.6]);
        assert!(!link.push_measurement(3, &[1.0]), "wrong length refused");
    }

    #[test]
    fn setpoints_carry_tick_time_and_the_measurement_used() {
        let (mut be, mut link) = remote_backend(limits(2), vec![0.0; 2]);
        link.push_measurement(7, &[0.0, 0.0]);
        let mut m = [0.0; 2];
        be.read(0.0, &mut m);
        be.write(0.0, &[0.1, 0.2], &[1.0, 2.0]);
        be.write(0.001, &[0.3, 0.4], &[3.0, 4.0]);
        let mut s = Setpoint::default();
        assert!(link.pop_setpoint(&mut s));
        assert_eq!((s.tick, s.t, s.measurement_seq), (0, 0.0, 7));
        assert_eq!(
            (s.position.as_slice(), s.velocity.as_slice()),
            (&[0.1, 0.2][..], &[1.0, 2.0][..])
        );
        assert!(link.pop_setpoint(&mut s));
        assert_eq!(s.tick, 1);
        assert!(!link.pop_setpoint(&mut s));
    }

    #[test]
    fn a_closed_fence_sends_nothing_and_an_open_one_everything() {
        let (mut be, mut link) = remote_backend(limits(1), vec![0.0]);
        let fence = Arc::new(LeaseFence::until(
            std::time::Instant::now() + std::time::Duration::from_secs(3600),
        ));
        be.fence_with(fence.clone());
        assert!(!be.fenced());
        be.write(0.0, &[0.1], &[0.0]);
        let mut s = Setpoint::default();
        assert!(link.pop_setpoint(&mut s));
        assert_eq!(s.position, [0.1]);
        be.write(0.001, &[0.2], &[0.0]);
        fence.close();
        assert!(be.fenced());
        be.write(0.002, &[0.3], &[0.0]);
        assert!(
            !link.pop_setpoint(&mut s),
            "queued before the fence closed: discarded, not sent"
        );
        assert_eq!(link.counters().fenced_setpoints.load(Ordering::Relaxed), 2);
        fence.renew(std::time::Instant::now() + std::time::Duration::from_secs(3600));
        assert!(!be.fenced());
        be.write(0.003, &[0.4], &[0.0]);
        assert!(link.pop_setpoint(&mut s));
        assert_eq!((s.tick, s.position.as_slice()), (3, &[0.4][..]));
    }

    #[test]
    fn a_lost_link_is_seen_at_the_next_call_and_a_quick_reconnect_too() {
        let (mut be, link) = remote_backend(limits(1), vec![0.0]);
        assert!(link.is_link_up());
        assert!(!be.link_lost(), "starts up");
        link.report_link_lost();
        link.report_link_lost();
        assert!(!link.is_link_up());
        assert!(be.link_lost());
        assert!(be.link_lost(), "still lost");
        link.report_link_up();
        assert!(link.is_link_up());
        assert!(
            be.link_lost(),
            "the change since the last tick still counts once"
        );
        assert!(!be.link_lost());
        // Lost and back between two ticks: one tick sees the loss.
        link.report_link_lost();
        link.report_link_up();
        assert!(be.link_lost());
        assert!(!be.link_lost());
    }

    #[cfg(target_os = "linux")]
    #[test]
    fn each_setpoint_written_wakes_the_link_side() {
        let (mut be, mut link) = remote_backend(limits(1), vec![0.0]);
        let signal = link.signal().expect("eventfd on Linux").clone();
        assert_eq!(signal.drain(), 0);
        be.write(0.0, &[0.1], &[0.0]);
        be.write(0.001, &[0.2], &[0.0]);
        assert!(signal.wait(std::time::Duration::ZERO).expect("poll"));
        assert_eq!(signal.drain(), 2, "one notify per setpoint");
        let mut s = Setpoint::default();
        assert!(link.pop_setpoint(&mut s) && link.pop_setpoint(&mut s));
        assert!(!signal.wait(std::time::Duration::ZERO).expect("poll"));
    }

    #[test]
    fn a_full_queue_drops_and_counts_instead_of_blocking() {
        let (mut be, mut link) = remote_backend(limits(3), vec![0.0; 3]);
        for k in 0..SETPOINT_SLOTS + 10 {
            be.write(k as f64, &[0.0; 3], &[0.0; 3]);
        }
        assert_eq!(
            link.counters().dropped_setpoints.load(Ordering::Relaxed),
            10
        );
        assert_eq!(link.discard_setpoints(), SETPOINT_SLOTS);
        let mut s = Setpoint::default();
        assert!(!link.pop_setpoint(&mut s));
        for k in 0..MEASUREMENT_SLOTS + 3 {
            link.push_measurement(k as u64, &[0.0; 3]);
        }
        assert_eq!(
            link.counters().dropped_measurements.load(Ordering::Relaxed),
            3
        );
    }
}
