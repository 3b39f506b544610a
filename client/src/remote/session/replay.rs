//! `motionctl session replay ID [-o FILE.csv]`: re-runs a recorded session
//! in the daemon (simulated time, the engine's own tick) and says whether
//! every setpoint is bit-identical to the recorded run, or where it first
//! differs. Exits 1 when it differs or the recording is incomplete, so it
//! serves as a regression check. The CSV has `time_s` (tick / tick rate)
//! then one column per robot joint, setpoints in rad, printed so that they
//! read back to the same bits.

use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;
use motion_proto::v1::{self, replay_session_response::Item};

use super::client;
use crate::offline::write_new;
use crate::output::num;
use crate::remote::Ctx;

/// `motionctl session replay`.
#[derive(Debug, Args)]
pub(crate) struct ReplayArgs {
    /// The session's id (e.g. s1); it must have been recorded (`session
    /// start --record`, or any session on a simulated robot) and ended.
    id: String,
    /// Write the replayed trajectory as CSV: `time_s`, then each joint's
    /// setpoint in rad.
    #[arg(short = 'o', long = "output", value_name = "FILE.csv")]
    output: Option<PathBuf>,
}

pub(crate) async fn run(ctx: &Ctx, a: &ReplayArgs) -> Result<()> {
    let req = v1::ReplaySessionRequest {
        session_id: a.id.clone(),
        include_trajectory: a.output.is_some(),
    };
    let mut stream = ctx.call(client(ctx).await?.replay_session(req)).await?;
    let mut header: Option<v1::ReplayHeader> = None;
    let mut csv = String::new();
    let mut result = None;
    while let Some(msg) = stream.message().await.map_err(|s| ctx.status(s))? {
        match msg.item {
            Some(Item::Header(h)) => {
                csv.push_str("time_s");
                for j in &h.joints {
                    let _ = write!(csv, ",{j}");
                }
                csv.push('\n');
                header = Some(h);
            }
            Some(Item::Trajectory(t)) => {
                let h = header.as_ref().context("trajectory before the header")?;
                let n = h.joints.len().max(1);
                for (tick, row) in t.ticks.iter().zip(t.setpoints_rad.chunks(n)) {
                    let _ = write!(csv, "{}", *tick as f64 / h.tick_hz);
                    for v in row {
                        let _ = write!(csv, ",{v}");
                    }
                    csv.push('\n');
                }
            }
            Some(Item::Result(r)) => result = Some(r),
            None => {}
        }
    }
    let r = result.context("the replay ended without a result")?;
    if let Some(path) = &a.output {
        write_new(path, &csv)?;
    }
    if ctx.json {
        let d = r.first_difference.as_ref();
        out!(
            "{}",
            serde_json::json!({
                "session_id": a.id,
                "identical": r.identical,
                "ticks_compared": r.ticks_compared,
                "recorded_ticks": r.recorded_ticks,
                "incomplete": r.incomplete,
                "lost_ticks": r.lost_ticks,
                "first_difference": d.map(|d| serde_json::json!({
                    "tick": d.tick, "time_s": d.time_s, "joint": d.joint,
                    "recorded_rad": d.recorded_rad, "replayed_rad": d.replayed_rad,
                })),
            })
        );
    } else if r.identical {
        out!(
            "{}: identical: {} ticks replayed, every setpoint bit-identical to the recorded run",
            a.id,
            r.ticks_compared
        );
    }
    if let Some(path) = &a.output
        && !ctx.json
    {
        out!("trajectory written to {}", path.display());
    }
    if let Some(d) = &r.first_difference {
        bail!(
            "{}: differs from the recorded run at tick {} (t = {} s), joint {}: recorded {} rad, replayed {} rad ({} ticks compared)",
            a.id,
            d.tick,
            num(d.time_s),
            d.joint,
            d.recorded_rad,
            d.replayed_rad,
            r.ticks_compared
        );
    }
    if r.incomplete {
        bail!(
            "{}: the recording is incomplete ({} ticks lost, or the daemon stopped before it ended): {} recorded ticks replayed identically, but the run cannot be called identical",
            a.id,
            r.lost_ticks,
            r.ticks_compared
        );
    }
    if !r.identical {
        bail!(
            "{}: only {} of {} recorded ticks were compared",
            a.id,
            r.ticks_compared,
            r.recorded_ticks
        );
    }
    Ok(())
}
