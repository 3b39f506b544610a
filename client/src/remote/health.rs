//! `motionctl health`: asks the daemon's `grpc.health.v1.Health` service
//! whether it serves (exit status 0 only when it does).

use anyhow::{Result, bail};
use tonic_health::pb::health_check_response::ServingStatus;
use tonic_health::pb::health_client::HealthClient;

use super::Ctx;

/// Runs `health`.
pub(crate) async fn run(ctx: &Ctx) -> Result<()> {
    let mut h = HealthClient::new(ctx.service().await?);
    let resp = ctx
        .call(h.check(tonic_health::pb::HealthCheckRequest {
            service: String::new(),
        }))
        .await?;
    let serving = resp.status == ServingStatus::Serving as i32;
    if ctx.json {
        out!(
            "{}",
            serde_json::json!({ "server": ctx.url(), "serving": serving })
        );
    } else {
        out!(
            "{}: {}",
            ctx.url(),
            if serving { "SERVING" } else { "NOT SERVING" }
        );
    }
    if !serving {
        bail!("the server is not serving");
    }
    Ok(())
}
