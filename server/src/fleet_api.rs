//! `motion.v1.FleetService`: the fleet snapshot and its watch stream.

use std::time::Duration;

use motion_proto::v1::{self, fleet_service_server::FleetService};
use tokio_stream::wrappers::ReceiverStream;
use tonic::{Request, Response, Status};

use crate::auth::caller;
use crate::fleet;
use crate::state::AppState;
use crate::storage::unix_ms;
use crate::validate;

/// Fastest fleet watch, snapshots per second.
pub const MAX_FLEET_HZ: f64 = 10.0;

/// The fleet service.
#[derive(Debug, Clone)]
pub struct FleetApi {
    state: AppState,
}

impl FleetApi {
    /// A service over `state`.
    pub fn new(state: AppState) -> Self {
        Self { state }
    }
}

type FleetStream = ReceiverStream<Result<v1::WatchFleetResponse, Status>>;

#[tonic::async_trait]
impl FleetService for FleetApi {
    async fn get_fleet(
        &self,
        request: Request<v1::GetFleetRequest>,
    ) -> Result<Response<v1::GetFleetResponse>, Status> {
        let caller = caller(&request)?;
        let robots = fleet::snapshot(&self.state, &caller).await?;
        let daemons = fleet::daemons(&self.state).await?;
        Ok(Response::new(v1::GetFleetResponse {
            robots: robots.iter().map(Into::into).collect(),
            unix_ms: unix_ms(),
            daemons: daemons.iter().map(Into::into).collect(),
        }))
    }

    type WatchFleetStream = FleetStream;

    async fn watch_fleet(
        &self,
        request: Request<v1::WatchFleetRequest>,
    ) -> Result<Response<FleetStream>, Status> {
        let caller = caller(&request)?;
        let rate = validate::rate_hz("rate_hz", request.get_ref().rate_hz, 1.0, MAX_FLEET_HZ)?;
        let (tx, rx) = tokio::sync::mpsc::channel(2);
        let state = self.state.clone();
        tokio::spawn(async move {
            let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / rate));
            tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
            loop {
                tokio::select! {
                    _ = tick.tick() => {}
                    () = tx.closed() => return,
                }
                let msg = match (
                    fleet::snapshot(&state, &caller).await,
                    fleet::daemons(&state).await,
                ) {
                    (Ok(robots), Ok(daemons)) => Ok(v1::WatchFleetResponse {
                        robots: robots.iter().map(Into::into).collect(),
                        unix_ms: unix_ms(),
                        daemons: daemons.iter().map(Into::into).collect(),
                    }),
                    (Err(e), _) | (_, Err(e)) => Err(Status::from(e)),
                };
                // A watcher that does not read skips snapshots, never
                // blocks this task for long.
                match tx.try_send(msg) {
                    Ok(()) | Err(tokio::sync::mpsc::error::TrySendError::Full(_)) => {}
                    Err(tokio::sync::mpsc::error::TrySendError::Closed(_)) => return,
                }
            }
        });
        Ok(Response::new(ReceiverStream::new(rx)))
    }
}
