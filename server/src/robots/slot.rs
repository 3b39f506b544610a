//! [`RemoteSlot`]: where a remote robot's network link and the session
//! driving it meet.
//!
//! The session puts the link side of its lock-free queues
//! ([`RemoteLinkEnds`]) in the slot when it starts ([`RemoteSlot::attach`]);
//! whichever connection currently serves the robot moves measurements in
//! ([`RemoteSlot::push_measurement`]) and setpoints out
//! ([`RemoteSlot::take_setpoints`]). A reconnect therefore continues the
//! same session (the engine's watchdog held the robot in between).
//!
//! The rules live here and nowhere else:
//! - one session drives a remote robot at a time ([`RemoteSlot::attach`]
//!   refuses a second one, naming the first);
//! - one link serves it at a time ([`RemoteSlot::open_link`]);
//! - a new link never replays setpoints queued for the old one (they are
//!   discarded when the link opens).
//!
//! The slot's mutex is only taken on the async side and never across an
//! `.await`; the RT thread owns the other ends of the queues.

use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use motion_engine::{LinkSignal, RemoteLinkEnds, Setpoint};
use tokio::sync::watch;

use crate::error::{ServiceError, ServiceResult};
use crate::sync::Locked;

/// The session currently driving a remote robot, as its link sees it.
#[derive(Debug)]
struct Driven {
    session_id: String,
    ends: RemoteLinkEnds,
    /// The epoch of the lease the session took (sent with each setpoint).
    lease_epoch: u64,
}

/// What the slot guards.
#[derive(Debug, Default)]
struct SlotState {
    /// Newest measured positions, rad (a session's soft start begins there).
    pose: Option<Vec<f64>>,
    driven: Option<Driven>,
    /// Sequence number of the newest state taken.
    last_seq: Option<u64>,
    /// When the newest state arrived.
    last_state_at: Option<Instant>,
    /// States counted since `window_start`, for the rate.
    window_start: Option<Instant>,
    window_states: u64,
    /// States per second over the last full window (about 1 s).
    rate_hz: f64,
    /// The link task's last dwell figures: when, and the median and p99
    /// in µs (see [`RemoteSlot::publish_dwell`]).
    dwell: Option<(Instant, f64, f64)>,
}

/// How well a remote robot's link is doing (for the fleet view; the web
/// view's JSON has these fields by name).
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct LinkQuality {
    /// A link is open.
    pub connected: bool,
    /// Joint states received per second over the last second.
    pub states_per_s: f64,
    /// Age of the newest joint state, seconds (`None`: none yet).
    pub last_state_age_s: Option<f64>,
    /// Joint states received since the daemon started.
    pub states: u64,
    /// Sequence numbers skipped by the robot (a gap of 3 counts 2).
    pub sequence_gaps: u64,
    /// States that arrived with an old or repeated sequence number (dropped).
    pub stale_states: u64,
    /// Setpoints dropped: the robot did not take them fast enough.
    pub setpoints_dropped: u64,
    /// The daemon's share of the robot's round trip, µs: from the link
    /// task's receipt of a joint state to its hand-off (to the robot's
    /// stream) of the first setpoint computed from it; median over the
    /// last second (`None`: no session drove the robot then).
    pub dwell_p50_us: Option<f64>,
    /// 99th percentile of the same, µs.
    pub dwell_p99_us: Option<f64>,
}

/// Live state of one remote robot.
#[derive(Debug)]
pub struct RemoteSlot {
    connected: AtomicBool,
    state: Mutex<SlotState>,
    states: AtomicU64,
    gaps: AtomicU64,
    stale: AtomicU64,
    dropped: AtomicU64,
    /// The link's last fault: (ms since the Unix epoch, what).
    fault: Mutex<Option<(i64, String)>>,
    /// Bumped when a session attaches or detaches, so the link task
    /// re-takes the driving session's wake-up signal.
    drivers: watch::Sender<u64>,
}

impl Default for RemoteSlot {
    fn default() -> Self {
        Self {
            connected: AtomicBool::new(false),
            state: Mutex::default(),
            states: AtomicU64::new(0),
            gaps: AtomicU64::new(0),
            stale: AtomicU64::new(0),
            dropped: AtomicU64::new(0),
            fault: Mutex::new(None),
            drivers: watch::Sender::new(0),
        }
    }
}

/// How long a rate window lasts.
const RATE_WINDOW: Duration = Duration::from_secs(1);

impl RemoteSlot {
    /// A link is open.
    pub fn connected(&self) -> bool {
        self.connected.load(Ordering::Acquire)
    }

    /// Opens the robot's link; false when one is open already. Setpoints
    /// queued for a previous link are discarded, so the new link starts
    /// with the session's current output.
    pub fn open_link(&self) -> bool {
        if self
            .connected
            .compare_exchange(false, true, Ordering::AcqRel, Ordering::Acquire)
            .is_err()
        {
            return false;
        }
        let mut s = self.state.locked();
        if let Some(d) = s.driven.as_mut() {
            d.ends.discard_setpoints();
            d.ends.report_link_up();
        }
        s.last_seq = None;
        true
    }

    /// Closes the link (the robot left, the stream broke, or the daemon is
    /// stopping): the driving session holds at its next tick (cause
    /// `link_lost`), not after the watchdog.
    pub fn close_link(&self) {
        self.connected.store(false, Ordering::Release);
        if let Some(d) = self.state.locked().driven.as_ref() {
            d.ends.report_link_lost();
        }
    }

    /// A receiver that changes when the driving session does.
    pub fn drivers(&self) -> watch::Receiver<u64> {
        self.drivers.subscribe()
    }

    /// The driving session's wake-up signal (written by its RT thread after
    /// each setpoint), if it has one.
    pub fn signal(&self) -> Option<std::sync::Arc<LinkSignal>> {
        self.state
            .locked()
            .driven
            .as_ref()
            .and_then(|d| d.ends.signal().cloned())
    }

    /// The driving session's id.
    pub fn session_id(&self) -> Option<String> {
        self.state
            .locked()
            .driven
            .as_ref()
            .map(|d| d.session_id.clone())
    }

    /// Makes `session_id` the robot's driver: its queues' link side moves
    /// into the slot, and its setpoints go out with `lease_epoch` (the
    /// epoch of the lease the session drives under). FAILED_PRECONDITION
    /// naming the current driver when another session drives the robot.
    pub fn attach(
        &self,
        robot: &str,
        session_id: &str,
        ends: RemoteLinkEnds,
        lease_epoch: u64,
    ) -> ServiceResult<()> {
        let mut s = self.state.locked();
        if let Some(d) = &s.driven {
            return Err(ServiceError::FailedPrecondition(format!(
                "robot `{robot}` is driven by session `{}`",
                d.session_id
            )));
        }
        if !self.connected() {
            // The link went away between the start's checks and now.
            ends.report_link_lost();
        }
        s.driven = Some(Driven {
            session_id: session_id.to_owned(),
            ends,
            lease_epoch,
        });
        drop(s);
        self.drivers.send_modify(|g| *g += 1);
        Ok(())
    }

    /// Frees the robot if `session_id` drives it (a session that ended, or
    /// one that failed to start); another session's attachment stays.
    pub fn detach(&self, session_id: &str) {
        let mut s = self.state.locked();
        if s.driven
            .as_ref()
            .is_some_and(|d| d.session_id == session_id)
        {
            s.driven = None;
            drop(s);
            self.drivers.send_modify(|g| *g += 1);
        }
    }

    /// Takes one joint state (positions in rad, already validated against
    /// the joint count): the newest pose for the next session's soft start,
    /// and a measurement for the driving session. A state whose sequence
    /// number is not newer than the last one is dropped (false).
    pub fn push_measurement(&self, seq: u64, position: &[f64]) -> bool {
        let now = Instant::now();
        let mut s = self.state.locked();
        if let Some(last) = s.last_seq {
            if seq <= last {
                self.stale.fetch_add(1, Ordering::Relaxed);
                return false;
            }
            self.gaps.fetch_add(seq - last - 1, Ordering::Relaxed);
        }
        s.last_seq = Some(seq);
        s.last_state_at = Some(now);
        self.states.fetch_add(1, Ordering::Relaxed);
        let start = *s.window_start.get_or_insert(now);
        s.window_states += 1;
        let elapsed = now.duration_since(start);
        if elapsed >= RATE_WINDOW {
            s.rate_hz = s.window_states as f64 / elapsed.as_secs_f64();
            s.window_start = Some(now);
            s.window_states = 0;
        }
        match s.pose.as_mut() {
            Some(p) if p.len() == position.len() => p.copy_from_slice(position),
            _ => s.pose = Some(position.to_vec()),
        }
        if let Some(d) = s.driven.as_mut() {
            d.ends.push_measurement(seq, position);
        }
        true
    }

    /// Hands every queued setpoint of the driving session, oldest first, to
    /// `send` (with the session id and its lease epoch); `send` returns
    /// false when the robot did not take it (counted as dropped). Returns
    /// how many were taken.
    pub fn take_setpoints(
        &self,
        scratch: &mut Setpoint,
        mut send: impl FnMut(&str, u64, &Setpoint) -> bool,
    ) -> usize {
        let mut s = self.state.locked();
        let Some(d) = s.driven.as_mut() else {
            return 0;
        };
        let mut n = 0;
        while d.ends.pop_setpoint(scratch) {
            n += 1;
            if !send(&d.session_id, d.lease_epoch, scratch) {
                self.dropped.fetch_add(1, Ordering::Relaxed);
            }
        }
        n
    }

    /// Publishes the link task's dwell figures of its last window
    /// (median and p99, µs), shown by [`quality`](Self::quality) for two
    /// windows.
    pub fn publish_dwell(&self, p50_us: f64, p99_us: f64) {
        self.state.locked().dwell = Some((Instant::now(), p50_us, p99_us));
    }

    /// The newest measured pose, if any arrived.
    pub fn pose(&self) -> Option<Vec<f64>> {
        self.state.locked().pose.clone()
    }

    /// The newest pose, waiting up to `within` for a robot that has just
    /// linked to send its first state (a client that starts a session
    /// right after the robot shows up as connected would otherwise race
    /// it). Polls every 5 ms; `None` if nothing arrived or the link closed.
    pub async fn first_pose(&self, within: Duration) -> Option<Vec<f64>> {
        let deadline = tokio::time::Instant::now() + within;
        loop {
            if let Some(p) = self.pose() {
                return Some(p);
            }
            if !self.connected() || tokio::time::Instant::now() >= deadline {
                return None;
            }
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
    }

    /// Records a fault of the link (a robot that broke the protocol).
    pub fn note_fault(&self, what: String) {
        *self.fault.locked() = Some((crate::storage::unix_ms(), what));
    }

    /// The link's last fault.
    pub fn last_fault(&self) -> Option<(i64, String)> {
        self.fault.locked().clone()
    }

    /// The link's figures now.
    pub fn quality(&self) -> LinkQuality {
        let s = self.state.locked();
        let rt_dropped = s.driven.as_ref().map_or(0, |d| {
            d.ends.counters().dropped_setpoints.load(Ordering::Relaxed)
        });
        let age = s.last_state_at.map(|t| t.elapsed().as_secs_f64());
        // A robot that went quiet has no rate, whatever the last window said.
        let rate = match age {
            Some(a) if a < 2.0 * RATE_WINDOW.as_secs_f64() => s.rate_hz,
            _ => 0.0,
        };
        let dwell = s
            .dwell
            .filter(|(at, ..)| at.elapsed() < 2 * RATE_WINDOW)
            .map(|(_, p50, p99)| (p50, p99));
        LinkQuality {
            dwell_p50_us: dwell.map(|d| d.0),
            dwell_p99_us: dwell.map(|d| d.1),
            connected: self.connected(),
            states_per_s: rate,
            last_state_age_s: age,
            states: self.states.load(Ordering::Relaxed),
            sequence_gaps: self.gaps.load(Ordering::Relaxed),
            stale_states: self.stale.load(Ordering::Relaxed),
            setpoints_dropped: self.dropped.load(Ordering::Relaxed) + rt_dropped,
        }
    }
}

#[cfg(test)]
mod tests {
    use motion_engine::{Backend, JointLimits, remote_backend};

    use super::*;

    fn limits() -> Vec<JointLimits> {
        vec![JointLimits {
            name: "j".into(),
            lower: -1.0,
            upper: 1.0,
            max_velocity: 5.0,
        }]
    }

    #[test]
    fn one_session_drives_a_remote_robot() {
        let slot = RemoteSlot::default();
        let (_be1, ends1) = remote_backend(limits(), vec![0.0]);
        let (_be2, ends2) = remote_backend(limits(), vec![0.0]);
        slot.attach("arm", "s1", ends1, 1).expect("free");
        let e = slot.attach("arm", "s2", ends2, 1).unwrap_err().to_string();
        assert!(e.contains("driven by session `s1`"), "{e}");
        slot.detach("s2");
        assert_eq!(
            slot.session_id().as_deref(),
            Some("s1"),
            "s2 cannot free s1's robot"
        );
        slot.detach("s1");
        assert_eq!(slot.session_id(), None);
    }

    #[test]
    fn one_link_at_a_time() {
        let slot = RemoteSlot::default();
        assert!(slot.open_link());
        assert!(!slot.open_link(), "a second link is refused");
        slot.close_link();
        assert!(slot.open_link(), "after a close the robot may link again");
    }

    #[test]
    fn a_new_link_discards_setpoints_queued_for_the_old_one() {
        let slot = RemoteSlot::default();
        let (mut be, ends) = remote_backend(limits(), vec![0.0]);
        slot.attach("arm", "s1", ends, 3).expect("free");
        assert!(slot.open_link());
        be.write(0.0, &[0.1], &[0.0]);
        be.write(0.001, &[0.2], &[0.0]);
        slot.close_link();
        // Queued while no link was open: must never reach the next link.
        be.write(0.002, &[0.3], &[0.0]);
        assert!(slot.open_link());
        be.write(0.003, &[0.4], &[0.0]);
        let mut scratch = Setpoint::default();
        let mut got = Vec::new();
        slot.take_setpoints(&mut scratch, |id, epoch, s| {
            got.push((id.to_owned(), epoch, s.position[0]));
            true
        });
        assert_eq!(got, [("s1".to_owned(), 3, 0.4)], "with its lease epoch");
    }

    #[test]
    fn measurements_reach_the_session_in_order_and_old_ones_are_dropped() {
        let slot = RemoteSlot::default();
        let (mut be, ends) = remote_backend(limits(), vec![0.0]);
        slot.attach("arm", "s1", ends, 1).expect("free");
        assert!(slot.push_measurement(1, &[0.5]));
        assert!(slot.push_measurement(4, &[0.6]));
        assert!(!slot.push_measurement(4, &[0.9]), "repeated");
        assert!(!slot.push_measurement(2, &[0.9]), "old");
        let mut m = [0.0];
        assert!(be.read(0.0, &mut m));
        assert_eq!(m, [0.6]);
        assert_eq!(slot.pose(), Some(vec![0.6]));
        let q = slot.quality();
        assert_eq!((q.states, q.sequence_gaps, q.stale_states), (2, 2, 2));
    }

    #[test]
    fn closing_the_link_tells_the_session_at_once_and_a_new_link_clears_it() {
        let slot = RemoteSlot::default();
        assert!(slot.open_link());
        let (_be, ends) = remote_backend(limits(), vec![0.0]);
        slot.attach("arm", "s1", ends, 1).expect("free");
        let up = |slot: &RemoteSlot| {
            slot.state
                .locked()
                .driven
                .as_ref()
                .map(|d| d.ends.is_link_up())
        };
        assert_eq!(up(&slot), Some(true));
        slot.close_link();
        assert_eq!(up(&slot), Some(false), "the RT thread sees the loss");
        assert!(slot.open_link());
        assert_eq!(up(&slot), Some(true));
        let mut generations = slot.drivers();
        generations.mark_unchanged();
        slot.detach("s1");
        assert!(generations.has_changed().expect("sender alive"));
    }

    #[test]
    fn a_robot_that_does_not_take_setpoints_is_counted() {
        let slot = RemoteSlot::default();
        let (mut be, ends) = remote_backend(limits(), vec![0.0]);
        slot.attach("arm", "s1", ends, 1).expect("free");
        for k in 0..3 {
            be.write(f64::from(k) * 1e-3, &[0.0], &[0.0]);
        }
        let mut scratch = Setpoint::default();
        assert_eq!(slot.take_setpoints(&mut scratch, |_, _, _| false), 3);
        assert_eq!(slot.quality().setpoints_dropped, 3);
    }
}
