//! `motion.v1.SessionService`: thin handlers over [`crate::sessions`]
//! (validate and convert the request, call the domain, convert back).

use std::pin::Pin;
use std::sync::Arc;

use motion_proto::v1::{self, session_service_server::SessionService};
use tokio_stream::{Stream, StreamExt, wrappers::ReceiverStream};
use tonic::{Request, Response, Status, Streaming};

use crate::auth::{Caller, caller};
use crate::convert;
use crate::error::{ServiceError, ServiceResult};
use crate::paging::page_size;
use crate::sessions::{FRAME_HZ, Session, SessionFilter};
use crate::state::AppState;
use crate::validate;

/// The session service.
#[derive(Debug, Clone)]
pub struct SessionApi {
    state: AppState,
}

impl SessionApi {
    /// A service over `state`.
    pub fn new(state: AppState) -> Self {
        Self { state }
    }

    /// The live session `id`, if `caller` may control it: its robot in
    /// the token's scope, and the caller its owner (or an admin).
    async fn controlled(&self, caller: &Caller, id: &str) -> ServiceResult<Arc<Session>> {
        let session = self.state.sessions.live(id).await?;
        caller.note(format!("session {id}"), session.robot());
        for robot in session.robots() {
            caller.require_robot(robot)?;
        }
        caller.require_control(id, session.owner())?;
        Ok(session)
    }

    /// Serves one external-measurement feed: the first message names the
    /// session and joints, every message may carry positions.
    async fn feed(
        &self,
        caller: &Caller,
        mut inbound: Streaming<v1::FeedMeasurementsRequest>,
    ) -> ServiceResult<v1::FeedMeasurementsResponse> {
        let first = inbound
            .message()
            .await
            .map_err(|e| ServiceError::stream(&e))?
            .ok_or_else(|| ServiceError::invalid("id", "empty stream"))?;
        let session = self.controlled(caller, &first.id).await?;
        let mut feed = session.open_feed(&first.joints)?;
        let mut message = Some(first);
        while let Some(m) = message {
            if !m.position.is_empty() {
                validate::tracker_positions(&m.position, feed.joints())?;
                feed.push(&m.position);
            }
            message = inbound
                .message()
                .await
                .map_err(|e| ServiceError::stream(&e))?;
            if message
                .as_ref()
                .is_some_and(|m| !m.id.is_empty() || !m.joints.is_empty())
            {
                return Err(ServiceError::invalid(
                    "id",
                    "only the first message names the session and joints",
                ));
            }
        }
        let (accepted, dropped) = feed.counts();
        Ok(v1::FeedMeasurementsResponse { accepted, dropped })
    }
}

/// Every robot of a session label (`a` or, for a group, `a,b`) must be in
/// the caller's scope.
fn require_robots(caller: &Caller, label: &str) -> ServiceResult<()> {
    label.split(',').try_for_each(|r| caller.require_robot(r))
}

type WatchStream = Pin<Box<dyn Stream<Item = Result<v1::WatchSessionResponse, Status>> + Send>>;
type AliveStream = ReceiverStream<Result<v1::KeepSessionAliveResponse, Status>>;
type ReplayStream = ReceiverStream<Result<v1::ReplaySessionResponse, Status>>;
/// Replay messages buffered for a client (each ≤ ~1 s of ticks: 232 KB
/// for 29 joints, well under gRPC's 4 MB message limit).
const REPLAY_BUFFER: usize = 4;

#[tonic::async_trait]
impl SessionService for SessionApi {
    #[tracing::instrument(skip_all)]
    async fn start_session(
        &self,
        request: Request<v1::StartSessionRequest>,
    ) -> Result<Response<v1::StartSessionResponse>, Status> {
        let caller = caller(&request)?;
        let spec = convert::start_spec(request.get_ref(), &caller.identity)?;
        for m in &spec.members {
            caller.note(format!("robot {}", m.robot), &m.robot);
            caller.require_robot(&m.robot)?;
        }
        let (view, took_over) = self.state.sessions.start(&self.state.robots, spec).await?;
        caller.note(format!("session {}", view.id), &view.robot);
        if !took_over.is_empty() {
            caller.note_detail(format!("took over {}", took_over.join(", ")));
        }
        Ok(Response::new(v1::StartSessionResponse {
            session: Some((&view).into()),
        }))
    }

    #[tracing::instrument(skip_all, fields(id = %request.get_ref().id))]
    async fn stop_session(
        &self,
        request: Request<v1::StopSessionRequest>,
    ) -> Result<Response<v1::StopSessionResponse>, Status> {
        let caller = caller(&request)?;
        let req = request.into_inner();
        let mode = convert::stop_mode(req.mode, req.decay_s)?;
        let view = self.controlled(&caller, &req.id).await?.stop(mode).await?;
        Ok(Response::new(v1::StopSessionResponse {
            session: Some((&view).into()),
        }))
    }

    async fn get_session(
        &self,
        request: Request<v1::GetSessionRequest>,
    ) -> Result<Response<v1::GetSessionResponse>, Status> {
        let caller = caller(&request)?;
        let view = self.state.sessions.view(&request.get_ref().id).await?;
        require_robots(&caller, &view.robot)?;
        Ok(Response::new(v1::GetSessionResponse {
            session: Some((&view).into()),
        }))
    }

    async fn list_sessions(
        &self,
        request: Request<v1::ListSessionsRequest>,
    ) -> Result<Response<v1::ListSessionsResponse>, Status> {
        let caller = caller(&request)?;
        let req = request.into_inner();
        if !req.robot.is_empty() {
            validate::name("robot", &req.robot)?;
            caller.require_robot(&req.robot)?;
        }
        let before = match req.page_token.as_str() {
            "" => None,
            t => Some(t.parse::<i64>().map_err(|_| {
                ServiceError::invalid("page_token", "not a token from a previous page")
            })?),
        };
        let filter = SessionFilter {
            live_only: req.live_only,
            robot: req.robot,
        };
        let page = self
            .state
            .sessions
            .list(&filter, before, page_size(req.page_size))
            .await?;
        Ok(Response::new(v1::ListSessionsResponse {
            sessions: page
                .items
                .iter()
                .filter(|v| v.robot.split(',').all(|r| caller.in_scope(r)))
                .map(Into::into)
                .collect(),
            next_page_token: page.next_token,
        }))
    }

    type WatchSessionStream = WatchStream;
    type ReplaySessionStream = ReplayStream;

    #[tracing::instrument(skip_all, fields(id = %request.get_ref().session_id))]
    async fn replay_session(
        &self,
        request: Request<v1::ReplaySessionRequest>,
    ) -> Result<Response<ReplayStream>, Status> {
        let caller = caller(&request)?;
        let req = request.into_inner();
        validate::label("session_id", &req.session_id)?;
        let (start, job) = self.state.sessions.replay(&req.session_id).await?;
        caller.note(format!("session {}", req.session_id), &start.robot);
        require_robots(&caller, &start.robot)?;
        let (tx, rx) = tokio::sync::mpsc::channel(REPLAY_BUFFER);
        let (items, mut results) = tokio::sync::mpsc::channel(REPLAY_BUFFER);
        tokio::spawn(job.run(req.include_trajectory, items));
        tokio::spawn(async move {
            if tx.send(Ok(convert::replay_header(&start))).await.is_err() {
                return;
            }
            while let Some(item) = results.recv().await {
                let msg = item
                    .map(|i| convert::replay_item(i, &start))
                    .map_err(Status::from);
                if tx.send(msg).await.is_err() {
                    return;
                }
            }
        });
        Ok(Response::new(ReceiverStream::new(rx)))
    }

    #[tracing::instrument(skip_all, fields(id = %request.get_ref().id))]
    async fn watch_session(
        &self,
        request: Request<v1::WatchSessionRequest>,
    ) -> Result<Response<WatchStream>, Status> {
        let caller = caller(&request)?;
        let req = request.into_inner();
        let rate = validate::rate_hz("rate_hz", req.rate_hz, 50.0, FRAME_HZ)?;
        let session = self.state.sessions.live(&req.id).await?;
        require_robots(&caller, session.robot())?;
        let rx = session.watch(rate)?;
        let stream = ReceiverStream::new(rx).map(|s| Ok((&s).into()));
        Ok(Response::new(Box::pin(stream)))
    }

    #[tracing::instrument(skip_all, fields(id = %request.get_ref().id))]
    async fn modulate_session(
        &self,
        request: Request<v1::ModulateSessionRequest>,
    ) -> Result<Response<v1::ModulateSessionResponse>, Status> {
        let caller = caller(&request)?;
        let req = request.into_inner();
        let modulation = convert::modulation(&req.modulation.unwrap_or_default())?;
        let session = self.controlled(&caller, &req.id).await?;
        let targets = session.modulate(modulation, req.allow_clamping).await?;
        Ok(Response::new(v1::ModulateSessionResponse {
            parameters: Some(convert::params_to_wire(&targets)),
        }))
    }

    #[tracing::instrument(skip_all, fields(id = %request.get_ref().id))]
    async fn perturb_session(
        &self,
        request: Request<v1::PerturbSessionRequest>,
    ) -> Result<Response<v1::PerturbSessionResponse>, Status> {
        let caller = caller(&request)?;
        let req = request.into_inner();
        let perturbation = convert::perturbation(&req)?;
        let session = self.controlled(&caller, &req.id).await?;
        session.perturb(perturbation).await?;
        Ok(Response::new(v1::PerturbSessionResponse {}))
    }

    #[tracing::instrument(skip_all)]
    async fn feed_measurements(
        &self,
        request: Request<Streaming<v1::FeedMeasurementsRequest>>,
    ) -> Result<Response<v1::FeedMeasurementsResponse>, Status> {
        let caller = caller(&request)?;
        Ok(Response::new(
            self.feed(&caller, request.into_inner()).await?,
        ))
    }

    async fn list_session_events(
        &self,
        request: Request<v1::ListSessionEventsRequest>,
    ) -> Result<Response<v1::ListSessionEventsResponse>, Status> {
        let caller = caller(&request)?;
        let id = &request.get_ref().id;
        require_robots(&caller, &self.state.sessions.view(id).await?.robot)?;
        let events = self.state.sessions.events(id).await?;
        Ok(Response::new(v1::ListSessionEventsResponse {
            events: events.iter().map(Into::into).collect(),
        }))
    }

    type KeepSessionAliveStream = AliveStream;

    #[tracing::instrument(skip_all)]
    async fn keep_session_alive(
        &self,
        request: Request<Streaming<v1::KeepSessionAliveRequest>>,
    ) -> Result<Response<AliveStream>, Status> {
        let caller = caller(&request)?;
        let mut inbound = request.into_inner();
        let first = inbound
            .message()
            .await
            .map_err(|e| ServiceError::stream(&e))?
            .ok_or_else(|| ServiceError::invalid("id", "empty stream"))?;
        let session = self.controlled(&caller, &first.id).await?;
        let state = session.beat()?;
        let (tx, rx) = tokio::sync::mpsc::channel(4);
        let answer = move |state, phase| v1::KeepSessionAliveResponse {
            state: convert::state_to_wire(crate::sessions::ViewState::Engine(state)) as i32,
            phase,
        };
        let _ = tx.try_send(Ok(answer(state, session.view().stats.phase)));
        tokio::spawn(async move {
            // Every beat pushes the deadline; the end of the stream (the
            // client left, was killed, or its connection broke) stops the
            // session at once.
            loop {
                match inbound.message().await {
                    Ok(Some(m)) if m.id == session.id() => match session.beat() {
                        Ok(state) => {
                            let _ = tx.try_send(Ok(answer(state, session.view().stats.phase)));
                        }
                        Err(e) => {
                            let _ = tx.try_send(Err(e.into()));
                            break;
                        }
                    },
                    Ok(Some(_)) => {
                        let _ = tx.try_send(Err(ServiceError::invalid(
                            "id",
                            "every beat names the same session",
                        )
                        .into()));
                        break;
                    }
                    Ok(None) | Err(_) => break,
                }
            }
            session.client_gone();
        });
        Ok(Response::new(ReceiverStream::new(rx)))
    }
}
