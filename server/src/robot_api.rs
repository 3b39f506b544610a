//! `motion.v1.RobotService`: the robot registry and remote robots' links.

use std::sync::Arc;
use std::time::Duration;

use motion_engine::Setpoint;
use motion_proto::v1::{self, robot_service_server::RobotService};
use tokio::sync::mpsc;
use tokio_stream::wrappers::ReceiverStream;
use tonic::{Request, Response, Status, Streaming};

use crate::error::{ServiceError, ServiceResult};
use crate::robots::{RemoteSlot, RobotKind};
use crate::state::AppState;

/// How long a new link may take to send its hello.
const HELLO_TIMEOUT: Duration = Duration::from_secs(5);
/// How often the link forwards queued setpoints to the robot. tokio's
/// timer has a 1 ms resolution; this bounds the added latency.
const FORWARD_PERIOD: Duration = Duration::from_millis(1);
/// Setpoints buffered towards a slow robot before newer ones are dropped.
const OUTBOUND: usize = 512;

/// The robot service.
#[derive(Debug, Clone)]
pub struct RobotApi {
    state: AppState,
}

impl RobotApi {
    /// A service over `state`.
    pub fn new(state: AppState) -> Self {
        Self { state }
    }

    /// Reads and checks the hello; returns the slot, the joint count and
    /// the message to answer with.
    async fn accept(
        &self,
        inbound: &mut Streaming<v1::LinkRequest>,
    ) -> ServiceResult<(Arc<RemoteSlot>, String, usize)> {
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
        let def = self
            .state
            .robots
            .resolve(&self.state.storage, &hello.robot)
            .await?;
        let RobotKind::Remote(slot) = &def.kind else {
            return Err(ServiceError::FailedPrecondition(format!(
                "robot `{}` is simulated; only remote robots link",
                def.name
            )));
        };
        let expected: Vec<&str> = def.joints.iter().map(|j| j.name.as_str()).collect();
        if hello
            .joints
            .iter()
            .map(String::as_str)
            .ne(expected.iter().copied())
        {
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
        if !slot.claim() {
            return Err(ServiceError::FailedPrecondition(format!(
                "robot `{}` already has a link open",
                def.name
            )));
        }
        Ok((slot.clone(), def.name, expected.len()))
    }
}

/// Checks one joint state against the joint count.
fn check_state(s: &v1::JointState, joints: usize) -> ServiceResult<()> {
    if s.position.len() != joints {
        return Err(ServiceError::invalid(
            "state.position",
            format!("{} values for {joints} joints", s.position.len()),
        ));
    }
    if !s.velocity.is_empty() && s.velocity.len() != joints {
        return Err(ServiceError::invalid(
            "state.velocity",
            format!("{} values for {joints} joints (or none)", s.velocity.len()),
        ));
    }
    if let Some(i) = s
        .position
        .iter()
        .chain(&s.velocity)
        .position(|v| !v.is_finite())
    {
        return Err(ServiceError::invalid(
            "state",
            format!("value {i} is not finite"),
        ));
    }
    Ok(())
}

/// Serves one accepted link until the robot or the daemon ends it.
async fn run_link(
    shutting_down: Arc<std::sync::atomic::AtomicBool>,
    robot: String,
    slot: Arc<RemoteSlot>,
    joints: usize,
    mut inbound: Streaming<v1::LinkRequest>,
    out: mpsc::Sender<Result<v1::LinkResponse, Status>>,
) {
    if let Ok(mut d) = slot.driven.lock()
        && let Some(d) = d.as_mut()
    {
        d.fresh_link = true;
    }
    let mut forward = tokio::time::interval(FORWARD_PERIOD);
    forward.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut last_seq = None;
    let mut setpoint = Setpoint::default();
    let mut dropped = 0u64;
    let reason = loop {
        tokio::select! {
            msg = inbound.message() => match msg {
                Ok(Some(v1::LinkRequest { msg: Some(v1::link_request::Msg::State(s)) })) => {
                    if let Err(e) = check_state(&s, joints) {
                        let _ = out.send(Err(e.into())).await;
                        break "invalid state";
                    }
                    if last_seq.is_some_and(|l| s.seq <= l) {
                        continue; // old or repeated: dropped
                    }
                    last_seq = Some(s.seq);
                    slot.set_pose(&s.position);
                    if let Ok(mut d) = slot.driven.lock()
                        && let Some(d) = d.as_mut()
                    {
                        d.ends.push_measurement(s.seq, &s.position);
                    }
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
                if shutting_down.load(std::sync::atomic::Ordering::Relaxed) {
                    break "daemon shutting down";
                }
                let Ok(mut guard) = slot.driven.lock() else { break "poisoned" };
                let Some(d) = guard.as_mut() else { continue };
                if d.fresh_link {
                    // A new link never replays what was queued for the old one.
                    d.ends.discard_setpoints();
                    d.fresh_link = false;
                }
                while d.ends.pop_setpoint(&mut setpoint) {
                    let msg = v1::LinkResponse {
                        msg: Some(v1::link_response::Msg::Setpoint(v1::Setpoint {
                            session_id: d.session_id.clone(),
                            tick: setpoint.tick,
                            t: setpoint.t,
                            measurement_seq: setpoint.measurement_seq,
                            position: setpoint.position.clone(),
                            velocity: setpoint.velocity.clone(),
                        })),
                    };
                    match out.try_send(Ok(msg)) {
                        Ok(()) => {}
                        Err(mpsc::error::TrySendError::Full(_)) => dropped += 1,
                        Err(mpsc::error::TrySendError::Closed(_)) => break,
                    }
                }
            }
            () = out.closed() => break "robot went away",
        }
    };
    slot.release();
    tracing::info!(%robot, reason, dropped_setpoints = dropped, "robot link closed");
}

type LinkStream = ReceiverStream<Result<v1::LinkResponse, Status>>;

#[tonic::async_trait]
impl RobotService for RobotApi {
    #[tracing::instrument(skip_all, fields(name = %request.get_ref().name))]
    async fn add_robot(
        &self,
        request: Request<v1::AddRobotRequest>,
    ) -> Result<Response<v1::AddRobotResponse>, Status> {
        let def = self
            .state
            .robots
            .add(&self.state.storage, request.into_inner())
            .await?;
        tracing::info!(robot = %def.name, joints = def.joints.len(), "robot added");
        Ok(Response::new(v1::AddRobotResponse {
            robot: Some(def.to_wire()),
        }))
    }

    async fn list_robots(
        &self,
        _request: Request<v1::ListRobotsRequest>,
    ) -> Result<Response<v1::ListRobotsResponse>, Status> {
        let robots = self.state.robots.list(&self.state.storage).await?;
        Ok(Response::new(v1::ListRobotsResponse {
            robots: robots.iter().map(|r| r.to_wire()).collect(),
        }))
    }

    async fn get_robot(
        &self,
        request: Request<v1::GetRobotRequest>,
    ) -> Result<Response<v1::GetRobotResponse>, Status> {
        let name = request.into_inner().name;
        let def = self
            .state
            .robots
            .resolve(&self.state.storage, &name)
            .await?;
        Ok(Response::new(v1::GetRobotResponse {
            robot: Some(def.to_wire()),
        }))
    }

    #[tracing::instrument(skip_all, fields(name = %request.get_ref().name))]
    async fn remove_robot(
        &self,
        request: Request<v1::RemoveRobotRequest>,
    ) -> Result<Response<v1::RemoveRobotResponse>, Status> {
        let name = request.into_inner().name;
        let in_use = self.state.sessions.running_on(&name);
        self.state
            .robots
            .remove(&self.state.storage, &name, in_use)
            .await?;
        tracing::info!(robot = %name, "robot removed");
        Ok(Response::new(v1::RemoveRobotResponse {}))
    }

    type LinkStream = LinkStream;

    #[tracing::instrument(skip_all)]
    async fn link(
        &self,
        request: Request<Streaming<v1::LinkRequest>>,
    ) -> Result<Response<LinkStream>, Status> {
        let mut inbound = request.into_inner();
        let (slot, robot, joints) = self.accept(&mut inbound).await?;
        let (tx, rx) = mpsc::channel(OUTBOUND);
        let names = self
            .state
            .robots
            .resolve(&self.state.storage, &robot)
            .await
            .map(|d| d.joints.iter().map(|j| j.name.clone()).collect())
            .unwrap_or_default();
        let accepted = v1::LinkResponse {
            msg: Some(v1::link_response::Msg::Accepted(v1::LinkAccepted {
                joints: names,
                watchdog_s: self.state.config.link_watchdog_s,
            })),
        };
        if tx.send(Ok(accepted)).await.is_err() {
            slot.release();
            return Err(Status::cancelled("robot left during the hello"));
        }
        tracing::info!(%robot, joints, "robot linked");
        tokio::spawn(run_link(
            self.state.shutting_down.clone(),
            robot,
            slot,
            joints,
            inbound,
            tx,
        ));
        Ok(Response::new(ReceiverStream::new(rx)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn states_are_checked() {
        let ok = v1::JointState {
            seq: 1,
            time_s: 0.0,
            position: vec![0.0, 1.0],
            velocity: vec![],
        };
        assert!(check_state(&ok, 2).is_ok());
        let short = v1::JointState {
            position: vec![0.0],
            ..ok.clone()
        };
        assert!(check_state(&short, 2).is_err());
        let nan = v1::JointState {
            velocity: vec![0.0, f64::NAN],
            ..ok.clone()
        };
        let e = check_state(&nan, 2).unwrap_err();
        assert!(e.to_string().contains("not finite"), "{e}");
    }
}
