//! Serving one remote robot's `RobotService.Link` stream: the hello, then
//! joint states in and setpoints out through the robot's [`RemoteSlot`].
//!
//! Setpoints are forwarded the moment the RT thread signals them (see
//! [`run`]); a robot too slow to take them loses setpoints (counted in its
//! link quality). When the stream ends or breaks, the driving session is
//! told at once and holds at its next tick.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use motion_engine::Setpoint;
use motion_proto::v1;
use tokio::sync::mpsc;
use tonic::{Status, Streaming};

use crate::auth::{Caller, Role};
use crate::convert::setpoint_to_wire;
use crate::error::{ServiceError, ServiceResult};
use crate::nodes::{LeaseGuard, Node};
use crate::robots::{RemoteSlot, RobotKind, Robots};
use crate::storage::Storage;
use crate::validate;

/// How long a new link may take to send its hello.
pub const HELLO_TIMEOUT: Duration = Duration::from_secs(5);
/// How often the link polls for setpoints when the RT thread has no
/// wake-up signal (tokio's timer resolution).
const FORWARD_PERIOD: Duration = Duration::from_millis(1);
/// Setpoints buffered towards a slow robot before newer ones are dropped.
pub const OUTBOUND: usize = 512;

/// An accepted link: the robot, its slot and its joints.
#[derive(Debug)]
pub struct Accepted {
    /// Robot name.
    pub robot: String,
    /// Its live slot (the link is open on it).
    pub slot: Arc<RemoteSlot>,
    /// Joint names, in the robot's order.
    pub joints: Vec<String>,
    /// This daemon's hold on the robot's lease while the link is open.
    pub lease: LeaseGuard,
}

/// Reads and checks the hello: the robot must be a stored remote robot,
/// the hello must name its joints in order, no other daemon may serve it
/// (its lease: [`ServiceError::ServedElsewhere`] names that daemon) and no
/// other link may be open.
pub async fn accept(
    robots: &Robots,
    storage: &Storage,
    node: &Arc<Node>,
    caller: &Caller,
    inbound: &mut Streaming<v1::LinkRequest>,
) -> ServiceResult<Accepted> {
    let first = tokio::time::timeout(HELLO_TIMEOUT, inbound.message())
        .await
        .map_err(|_| ServiceError::invalid("hello", "no hello within 5 s"))?
        .map_err(|e| ServiceError::stream(&e))?;
    let Some(v1::LinkRequest {
        msg: Some(v1::link_request::Msg::Hello(hello)),
    }) = first
    else {
        return Err(ServiceError::invalid(
            "hello",
            "the first message of a link must be a hello",
        ));
    };
    validate::name("hello.robot", &hello.robot)?;
    caller.note(format!("robot {}", hello.robot), &hello.robot);
    if caller.role == Role::Robot && !caller.robots.contains(&hello.robot) {
        return Err(ServiceError::PermissionDenied(format!(
            "token `{}` is bound to robot `{}`; it cannot link as `{}`",
            caller.identity,
            caller.robots.join(", "),
            hello.robot
        )));
    }
    let def = robots.resolve(storage, &hello.robot).await?;
    let RobotKind::Remote(slot) = &def.kind else {
        return Err(ServiceError::FailedPrecondition(format!(
            "robot `{}` is simulated; only remote robots link",
            def.name
        )));
    };
    let expected: Vec<String> = def.joints.iter().map(|j| j.name.clone()).collect();
    // An empty list means "the registered ones" (a robot token may not
    // read its robot's definition; LinkAccepted names them).
    if !hello.joints.is_empty() && hello.joints != expected {
        return Err(ServiceError::invalid(
            "hello.joints",
            format!(
                "robot `{}` has joints [{}]; the hello named [{}]",
                def.name,
                expected.join(", "),
                hello.joints.join(", ")
            ),
        ));
    }
    let lease = node.hold(&def.name).await?;
    if !slot.open_link() {
        return Err(ServiceError::FailedPrecondition(format!(
            "robot `{}` already has a link open",
            def.name
        )));
    }
    Ok(Accepted {
        robot: def.name,
        slot: slot.clone(),
        joints: expected,
        lease,
    })
}

/// Registers a session's wake-up signal with the async runtime's reactor
/// (read interest only); `None` if the reactor refuses it (the link then
/// polls). Used for a remote robot's setpoint signal here and for a
/// session's frame signal by its actor.
///
/// The daemon's one `unsafe` block: tokio asks the caller to promise that
/// the file descriptor stays open and the same for the `AsyncFd`'s life.
/// It does: the `AsyncFd` owns an `Arc` of the signal, whose `OwnedFd` is
/// closed only when the last `Arc` drops, and `as_raw_fd` always returns
/// that fd.
#[allow(unsafe_code)]
pub(crate) fn watch_signal(
    signal: Arc<motion_engine::LinkSignal>,
) -> Option<tokio::io::unix::AsyncFd<Arc<motion_engine::LinkSignal>>> {
    // SAFETY: see the function's documentation.
    unsafe {
        tokio::io::unix::AsyncFd::register_with_interest(signal, tokio::io::Interest::READABLE)
    }
    .ok()
}

/// States remembered for the dwell: more than a robot can send between
/// two ticks, however bursty.
const DWELL_STATES: usize = 64;
/// Dwell samples kept per window (one per tick at 1 kHz for one second).
const DWELL_SAMPLES: usize = 1024;
/// How often the dwell figures are published, about.
const DWELL_WINDOW: Duration = Duration::from_secs(1);

/// The daemon's share of the round trip, measured where the link task
/// sees both ends: the receipt of a joint state and the hand-off of the
/// first setpoint computed from it (`Setpoint::measurement_seq`). Its
/// median and p99 over about a second go to the slot's link quality.
/// Everything here is the tokio side; the RT thread is not involved.
struct Dwell {
    /// `(seq, received)` of recent states, oldest first.
    states: std::collections::VecDeque<(u64, Instant)>,
    /// Dwell samples of this window, µs.
    samples: Vec<f64>,
    window_start: Instant,
}

impl Dwell {
    fn new() -> Self {
        Self {
            states: std::collections::VecDeque::with_capacity(DWELL_STATES),
            samples: Vec::with_capacity(DWELL_SAMPLES),
            window_start: Instant::now(),
        }
    }

    /// A state was taken at `at`.
    fn received(&mut self, seq: u64, at: Instant) {
        if self.states.len() == DWELL_STATES {
            self.states.pop_front();
        }
        self.states.push_back((seq, at));
    }

    /// A setpoint computed from state `seq` was handed to the stream at
    /// `at`: the first for that state is a sample.
    fn handed_off(&mut self, seq: u64, at: Instant) {
        while let Some(&(q, received)) = self.states.front() {
            if q > seq {
                break;
            }
            self.states.pop_front();
            if q == seq && self.samples.len() < DWELL_SAMPLES {
                self.samples
                    .push(at.saturating_duration_since(received).as_secs_f64() * 1e6);
            }
        }
    }

    /// Publishes the window's median and p99 once it is over.
    fn publish(&mut self, slot: &RemoteSlot, now: Instant) {
        if now.saturating_duration_since(self.window_start) < DWELL_WINDOW {
            return;
        }
        self.window_start = now;
        if self.samples.is_empty() {
            return;
        }
        self.samples.sort_by(f64::total_cmp);
        let at = |q: f64| self.samples[((self.samples.len() - 1) as f64 * q).round() as usize];
        slot.publish_dwell(at(0.5), at(0.99));
        self.samples.clear();
    }
}

/// What woke the link task.
enum Wake {
    /// A message (or the end) of the robot's stream.
    Inbound(Result<Option<v1::LinkRequest>, Status>),
    /// Setpoints may be waiting (the RT thread's signal, or the poll).
    Setpoints,
    /// The driving session changed: re-take its signal.
    Driver,
    /// The robot's side of the stream is gone.
    Closed,
}

/// Serves an accepted link until the robot or the daemon ends it.
///
/// Setpoints go out as soon as the driving session's RT thread signals
/// them (its `LinkSignal`, an eventfd awaited with `AsyncFd`); without a
/// signal (not Linux, or no fd left) the ring is polled every
/// [`FORWARD_PERIOD`]. The signal is drained *before* the ring is read, so
/// a setpoint written meanwhile leaves it readable and is never missed.
pub async fn run(
    shutting_down: Arc<AtomicBool>,
    link: Accepted,
    mut inbound: Streaming<v1::LinkRequest>,
    out: mpsc::Sender<Result<v1::LinkResponse, Status>>,
) {
    let Accepted {
        robot,
        slot,
        joints,
        lease,
    } = link;
    let joints = joints.len();
    let mut drivers = slot.drivers();
    let mut poll = tokio::time::interval(FORWARD_PERIOD);
    poll.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut scratch = Setpoint::default();
    let mut dwell = Dwell::new();
    let reason = 'link: loop {
        drivers.mark_unchanged();
        let signal = slot.signal();
        let fd = signal.as_ref().and_then(|s| watch_signal(s.clone()));
        loop {
            if shutting_down.load(Ordering::Relaxed) {
                break 'link "daemon shutting down";
            }
            let wake = tokio::select! {
                msg = inbound.message() => Wake::Inbound(msg),
                ready = async {
                    match &fd {
                        Some(fd) => fd.readable().await.map(|mut g| g.clear_ready()).ok(),
                        None => {
                            poll.tick().await;
                            Some(())
                        }
                    }
                } => match ready {
                    Some(()) => Wake::Setpoints,
                    None => Wake::Driver,
                },
                changed = drivers.changed() => match changed {
                    Ok(()) => Wake::Driver,
                    Err(_) => Wake::Closed,
                },
                () = out.closed() => Wake::Closed,
            };
            match wake {
                Wake::Inbound(Ok(Some(v1::LinkRequest {
                    msg: Some(v1::link_request::Msg::State(s)),
                }))) => {
                    if let Err(e) = validate::joint_state(&s, joints) {
                        slot.note_fault(format!("link ended: {e}"));
                        let _ = out.send(Err(e.into())).await;
                        break 'link "invalid state";
                    }
                    if slot.push_measurement(s.seq, &s.position) {
                        dwell.received(s.seq, Instant::now());
                    }
                }
                Wake::Inbound(Ok(Some(_))) => {
                    let e = ServiceError::invalid("msg", "after the hello, send only joint states");
                    slot.note_fault(format!("link ended: {e}"));
                    let _ = out.send(Err(e.into())).await;
                    break 'link "protocol error";
                }
                Wake::Inbound(Ok(None)) => break 'link "robot closed the link",
                Wake::Inbound(Err(e)) => {
                    // A malformed message is answered; a broken stream
                    // has nobody to answer.
                    let e = ServiceError::stream(&e);
                    if !matches!(e, ServiceError::Cancelled) {
                        slot.note_fault(format!("link ended: {e}"));
                        let _ = out.send(Err(e.into())).await;
                    }
                    break 'link "link broken";
                }
                Wake::Setpoints => {
                    if let Some(s) = &signal {
                        s.drain();
                    }
                    slot.take_setpoints(&mut scratch, |session, epoch, s| {
                        let sent = out
                            .try_send(Ok(setpoint_to_wire(session, epoch, s)))
                            .is_ok();
                        if sent {
                            dwell.handed_off(s.measurement_seq, Instant::now());
                        }
                        sent
                    });
                    dwell.publish(&slot, Instant::now());
                }
                Wake::Driver => continue 'link,
                Wake::Closed => break 'link "robot went away",
            }
        }
    };
    slot.close_link();
    // The lease goes with the link, unless a session here still drives
    // the robot (it holds the lease too, and the robot may come back).
    drop(lease);
    let q = slot.quality();
    tracing::info!(%robot, reason, dropped_setpoints = q.setpoints_dropped, "robot link closed");
}
