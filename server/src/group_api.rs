//! `motion.v1.GroupService`: thin handlers over phase-locked groups, which
//! are sessions with several members ([`crate::sessions`]).

use std::sync::Arc;

use motion_proto::v1::{self, group_service_server::GroupService};
use tonic::{Request, Response, Status};

use crate::auth::{Caller, caller};
use crate::convert;
use crate::error::{ServiceError, ServiceResult};
use crate::sessions::Session;
use crate::state::AppState;
use crate::validate;

/// The group service.
#[derive(Debug, Clone)]
pub struct GroupApi {
    state: AppState,
}

impl GroupApi {
    /// A service over `state`.
    pub fn new(state: AppState) -> Self {
        Self { state }
    }

    /// The running group `name`, if the caller may see every member.
    fn seen(&self, caller: &Caller, name: &str) -> ServiceResult<Arc<Session>> {
        validate::name("name", name)?;
        let session = self
            .state
            .sessions
            .group(name)
            .ok_or_else(|| ServiceError::NotFound {
                kind: "group",
                name: name.into(),
            })?;
        caller.note(format!("group {name} ({})", session.id()), session.robot());
        for robot in session.robots() {
            caller.require_robot(robot)?;
        }
        Ok(session)
    }

    /// The running group `name`, if the caller may also control it.
    fn controlled(&self, caller: &Caller, name: &str) -> ServiceResult<Arc<Session>> {
        let session = self.seen(caller, name)?;
        caller.require_control(session.id(), session.owner())?;
        Ok(session)
    }
}

#[tonic::async_trait]
impl GroupService for GroupApi {
    #[tracing::instrument(skip_all, fields(name = %request.get_ref().name))]
    async fn start_group(
        &self,
        request: Request<v1::StartGroupRequest>,
    ) -> Result<Response<v1::StartGroupResponse>, Status> {
        let caller = caller(&request)?;
        let spec = convert::group_spec(request.get_ref(), &caller.identity)?;
        let robots: Vec<String> = spec.members.iter().map(|m| m.robot.clone()).collect();
        caller.note(
            format!("group {}", request.get_ref().name),
            &robots.join(","),
        );
        for r in &robots {
            caller.require_robot(r)?;
        }
        let (view, took_over) = self.state.sessions.start(&self.state.robots, spec).await?;
        if !took_over.is_empty() {
            caller.note_detail(format!("took over {}", took_over.join(", ")));
        }
        Ok(Response::new(v1::StartGroupResponse {
            group: Some((&view).into()),
        }))
    }

    async fn get_group(
        &self,
        request: Request<v1::GetGroupRequest>,
    ) -> Result<Response<v1::GetGroupResponse>, Status> {
        let caller = caller(&request)?;
        let session = self.seen(&caller, &request.get_ref().name)?;
        Ok(Response::new(v1::GetGroupResponse {
            group: Some((&session.view()).into()),
        }))
    }

    async fn list_groups(
        &self,
        request: Request<v1::ListGroupsRequest>,
    ) -> Result<Response<v1::ListGroupsResponse>, Status> {
        let caller = caller(&request)?;
        let groups = self
            .state
            .sessions
            .groups()
            .iter()
            .filter(|s| s.robots().all(|r| caller.in_scope(r)))
            .map(|s| (&s.view()).into())
            .collect();
        Ok(Response::new(v1::ListGroupsResponse { groups }))
    }

    #[tracing::instrument(skip_all, fields(name = %request.get_ref().name))]
    async fn modulate_group(
        &self,
        request: Request<v1::ModulateGroupRequest>,
    ) -> Result<Response<v1::ModulateGroupResponse>, Status> {
        let caller = caller(&request)?;
        let req = request.into_inner();
        let modulation = convert::modulation(&req.modulation.unwrap_or_default())?;
        let session = self.controlled(&caller, &req.name)?;
        let targets = session.modulate(modulation, req.allow_clamping).await?;
        Ok(Response::new(v1::ModulateGroupResponse {
            parameters: Some(convert::params_to_wire(&targets)),
        }))
    }

    #[tracing::instrument(skip_all, fields(name = %request.get_ref().name))]
    async fn stop_group(
        &self,
        request: Request<v1::StopGroupRequest>,
    ) -> Result<Response<v1::StopGroupResponse>, Status> {
        let caller = caller(&request)?;
        let req = request.into_inner();
        let mode = convert::stop_mode(req.mode, req.decay_s)?;
        let session = self.controlled(&caller, &req.name)?;
        let view = session.stop(mode).await?;
        Ok(Response::new(v1::StopGroupResponse {
            group: Some((&view).into()),
        }))
    }
}
