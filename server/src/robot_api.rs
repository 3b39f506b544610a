//! `motion.v1.RobotService`: thin handlers over the robot registry
//! ([`crate::robots`]) and remote robots' links ([`crate::link`]).

use motion_proto::v1::{self, robot_service_server::RobotService};
use tokio::sync::mpsc;
use tokio_stream::wrappers::ReceiverStream;
use tonic::{Request, Response, Status, Streaming};

use crate::auth::caller;
use crate::convert;
use crate::link;
use crate::state::AppState;
use crate::validate;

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
}

type LinkStream = ReceiverStream<Result<v1::LinkResponse, Status>>;

#[tonic::async_trait]
impl RobotService for RobotApi {
    #[tracing::instrument(skip_all, fields(name = %request.get_ref().name))]
    async fn add_robot(
        &self,
        request: Request<v1::AddRobotRequest>,
    ) -> Result<Response<v1::AddRobotResponse>, Status> {
        let caller = caller(&request)?;
        let new = convert::new_robot(request.get_ref())?;
        caller.note(format!("robot {}", new.name), &new.name);
        let def = self.state.robots.add(&self.state.storage, new).await?;
        tracing::info!(robot = %def.name, joints = def.joints.len(), "robot added");
        Ok(Response::new(v1::AddRobotResponse {
            robot: Some((&def).into()),
        }))
    }

    async fn list_robots(
        &self,
        request: Request<v1::ListRobotsRequest>,
    ) -> Result<Response<v1::ListRobotsResponse>, Status> {
        let caller = caller(&request)?;
        let robots = self.state.robots.list(&self.state.storage).await?;
        Ok(Response::new(v1::ListRobotsResponse {
            robots: robots
                .iter()
                .filter(|r| caller.in_scope(&r.name))
                .map(Into::into)
                .collect(),
        }))
    }

    async fn get_robot(
        &self,
        request: Request<v1::GetRobotRequest>,
    ) -> Result<Response<v1::GetRobotResponse>, Status> {
        let caller = caller(&request)?;
        let name = &request.get_ref().name;
        validate::name("name", name)?;
        caller.require_robot(name)?;
        let def = self.state.robots.resolve(&self.state.storage, name).await?;
        Ok(Response::new(v1::GetRobotResponse {
            robot: Some((&def).into()),
        }))
    }

    #[tracing::instrument(skip_all, fields(name = %request.get_ref().name))]
    async fn remove_robot(
        &self,
        request: Request<v1::RemoveRobotRequest>,
    ) -> Result<Response<v1::RemoveRobotResponse>, Status> {
        let caller = caller(&request)?;
        let name = &request.get_ref().name;
        validate::name("name", name)?;
        caller.note(format!("robot {name}"), name);
        self.state.node.refuse_if_elsewhere(name).await?;
        let in_use = self.state.sessions.running_on(name);
        self.state
            .robots
            .remove(&self.state.storage, name, in_use)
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
        let caller = caller(&request)?;
        let mut inbound = request.into_inner();
        let accepted = link::accept(
            &self.state.robots,
            &self.state.storage,
            &self.state.node,
            &caller,
            &mut inbound,
        )
        .await?;
        let (tx, rx) = mpsc::channel(link::OUTBOUND);
        let hello = v1::LinkResponse {
            msg: Some(v1::link_response::Msg::Accepted(v1::LinkAccepted {
                joints: accepted.joints.clone(),
                watchdog_s: self.state.config.link_watchdog_s,
                lease_epoch: accepted.lease.epoch(),
            })),
        };
        if tx.send(Ok(hello)).await.is_err() {
            accepted.slot.close_link();
            return Err(Status::cancelled("robot left during the hello"));
        }
        tracing::info!(robot = %accepted.robot, joints = accepted.joints.len(), "robot linked");
        tokio::spawn(link::run(
            self.state.shutting_down.clone(),
            accepted,
            inbound,
            tx,
        ));
        Ok(Response::new(ReceiverStream::new(rx)))
    }
}
