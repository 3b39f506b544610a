//! Serving one remote robot's `RobotService.Link` stream: the hello, then
//! joint states in and setpoints out through the robot's [`RemoteSlot`].
//!
//! Setpoints are forwarded every [`FORWARD_PERIOD`] (tokio's timer
//! resolution; it sets the loopback round trip at ~1.2–2 ms, see
//! BENCHMARKS.md). A robot too slow to take them loses setpoints
//! (counted in its link quality).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use motion_engine::Setpoint;
use motion_proto::v1;
use tokio::sync::mpsc;
use tonic::{Status, Streaming};

use crate::auth::{Caller, Role};
use crate::convert::setpoint_to_wire;
use crate::error::{ServiceError, ServiceResult};
use crate::robots::{RemoteSlot, RobotKind, Robots};
use crate::storage::Storage;
use crate::validate;

/// How long a new link may take to send its hello.
pub const HELLO_TIMEOUT: Duration = Duration::from_secs(5);
/// How often the link forwards queued setpoints to the robot.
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
}

/// Reads and checks the hello: the robot must be a stored remote robot,
/// the hello must name its joints in order, and no other link may be open.
pub async fn accept(
    robots: &Robots,
    storage: &Storage,
    caller: &Caller,
    inbound: &mut Streaming<v1::LinkRequest>,
) -> ServiceResult<Accepted> {
    let first = tokio::time::timeout(HELLO_TIMEOUT, inbound.message())
        .await
        .map_err(|_| ServiceError::invalid("hello", "no hello within 5 s"))?
        .map_err(|e| ServiceError::invalid("hello", e.message().to_owned()))?;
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
    if caller.role == Role::Robot && !caller.robots.iter().any(|r| *r == hello.robot) {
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
    if hello.joints != expected {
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
    })
}

/// Serves an accepted link until the robot or the daemon ends it.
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
    } = link;
    let joints = joints.len();
    let mut forward = tokio::time::interval(FORWARD_PERIOD);
    forward.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut scratch = Setpoint::default();
    let reason = loop {
        tokio::select! {
            msg = inbound.message() => match msg {
                Ok(Some(v1::LinkRequest { msg: Some(v1::link_request::Msg::State(s)) })) => {
                    if let Err(e) = validate::joint_state(&s, joints) {
                        slot.note_fault(format!("link ended: {e}"));
                        let _ = out.send(Err(e.into())).await;
                        break "invalid state";
                    }
                    slot.push_measurement(s.seq, &s.position);
                }
                Ok(Some(_)) => {
                    let e = ServiceError::invalid("msg", "after the hello, send only joint states");
                    let _ = out.send(Err(e.into())).await;
                    break "protocol error";
                }
                Ok(None) => break "robot closed the link",
                Err(_) => break "link broken",
            },
            _ = forward.tick() => {
                if shutting_down.load(Ordering::Relaxed) {
                    break "daemon shutting down";
                }
                slot.take_setpoints(&mut scratch, |session, s| {
                    out.try_send(Ok(setpoint_to_wire(session, s))).is_ok()
                });
            }
            () = out.closed() => break "robot went away",
        }
    };
    slot.close_link();
    let q = slot.quality();
    tracing::info!(%robot, reason, dropped_setpoints = q.setpoints_dropped, "robot link closed");
}
