//! `motion.v1.TokenService` and `motion.v1.AuditService` (admin only; the
//! auth layer checks the role).

use std::sync::Arc;

use motion_proto::v1::{
    self, audit_service_server::AuditService, token_service_server::TokenService,
};
use tonic::{Request, Response, Status};

use crate::auth::{Auth, caller};
use crate::convert;
use crate::error::ServiceError;
use crate::paging::{Page, page_size};
use crate::state::AppState;
use crate::validate;

/// The token and audit services.
#[derive(Debug, Clone)]
pub struct AccessApi {
    state: AppState,
    auth: Arc<Auth>,
}

impl AccessApi {
    /// The services over `state` and `auth`.
    pub fn new(state: AppState, auth: Arc<Auth>) -> Self {
        Self { state, auth }
    }
}

#[tonic::async_trait]
impl TokenService for AccessApi {
    #[tracing::instrument(skip_all, fields(name = %request.get_ref().name))]
    async fn create_token(
        &self,
        request: Request<v1::CreateTokenRequest>,
    ) -> Result<Response<v1::CreateTokenResponse>, Status> {
        let caller = caller(&request)?;
        let new = convert::new_token(request.get_ref())?;
        caller.note(format!("token {}", new.name), "");
        for r in &new.robots {
            self.state.robots.resolve(&self.state.storage, r).await?;
        }
        let (record, secret) = self
            .auth
            .tokens
            .create(&new.name, new.role, &new.robots, new.expires_in_s)
            .await?;
        tracing::info!(token = %record.name, role = %record.role, by = %caller.identity, "token created");
        Ok(Response::new(v1::CreateTokenResponse {
            token: Some((&record).into()),
            secret,
        }))
    }

    async fn list_tokens(
        &self,
        request: Request<v1::ListTokensRequest>,
    ) -> Result<Response<v1::ListTokensResponse>, Status> {
        let tokens = self
            .auth
            .tokens
            .list(request.get_ref().include_inactive)
            .await?;
        Ok(Response::new(v1::ListTokensResponse {
            tokens: tokens.iter().map(Into::into).collect(),
        }))
    }

    #[tracing::instrument(skip_all, fields(name = %request.get_ref().name))]
    async fn revoke_token(
        &self,
        request: Request<v1::RevokeTokenRequest>,
    ) -> Result<Response<v1::RevokeTokenResponse>, Status> {
        let caller = caller(&request)?;
        let name = &request.get_ref().name;
        validate::name("name", name)?;
        caller.note(format!("token {name}"), "");
        let record = self.auth.tokens.revoke(name).await?;
        tracing::info!(token = %record.name, by = %caller.identity, "token revoked");
        Ok(Response::new(v1::RevokeTokenResponse {
            token: Some((&record).into()),
        }))
    }
}

#[tonic::async_trait]
impl AuditService for AccessApi {
    async fn list_audit(
        &self,
        request: Request<v1::ListAuditRequest>,
    ) -> Result<Response<v1::ListAuditResponse>, Status> {
        let req = request.into_inner();
        if !req.robot.is_empty() {
            validate::name("robot", &req.robot)?;
        }
        let before = match req.page_token.as_str() {
            "" => None,
            t => Some(t.parse::<i64>().map_err(|_| {
                ServiceError::invalid("page_token", "not a token from a previous page")
            })?),
        };
        let size = page_size(req.page_size);
        let rows = self
            .state
            .storage
            .list_audit(before, size + 1, &req.robot, req.since_unix_ms)
            .await
            .map_err(ServiceError::from)?;
        let page = Page::of(rows, size, |(id, _)| id.to_string());
        Ok(Response::new(v1::ListAuditResponse {
            entries: page.items.iter().map(|(_, e)| e.into()).collect(),
            next_page_token: page.next_token,
        }))
    }
}
