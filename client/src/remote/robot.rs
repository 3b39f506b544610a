//! `motionctl robot ...`: the daemon's robots (the built-in simulated
//! humanoid, stored simulated robots from URDFs, and remote robots that
//! connect with `motion-robot` or a program of your own).

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand};
use motion_cli::connect::Service;
use motion_proto::v1;
use motion_proto::v1::robot_service_client::RobotServiceClient;

use super::{Ctx, MAX_MESSAGE};
use crate::output::{View, print_list, print_one};

/// `motionctl robot ...`.
#[derive(Debug, Subcommand)]
pub(crate) enum RobotCmd {
    /// Register a robot: a simulated humanoid from a URDF, or a remote
    /// robot (`--remote`) with joints from a URDF or `--joint`.
    Add(AddArgs),
    /// List robots: the built-in one first, then by name.
    List,
    /// Show one robot with its joints and limits.
    Show {
        /// The robot's name.
        name: String,
    },
    /// Remove a stored robot (not the built-in one, not while a session
    /// drives it).
    Rm {
        /// The robot's name.
        name: String,
    },
}

/// `motionctl robot add`.
#[derive(Debug, Args)]
pub(crate) struct AddArgs {
    /// The robot's name (unique).
    name: String,
    /// URDF file: the model of a simulated robot, or a remote robot's
    /// joints and limits.
    #[arg(long, value_name = "FILE")]
    urdf: Option<PathBuf>,
    /// A remote robot: it connects itself, with `motion-robot` or your own
    /// program (`motion.v1.RobotService/Link`).
    #[arg(long)]
    remote: bool,
    /// A remote robot's joint: `name:lower:upper:max_velocity[:max_effort]`
    /// in rad, rad, rad/s, N·m (repeatable; instead of --urdf).
    #[arg(long = "joint", value_name = "SPEC")]
    joints: Vec<String>,
}

fn parse_joint(spec: &str) -> Result<v1::Joint> {
    let parts: Vec<&str> = spec.split(':').collect();
    if !(4..=5).contains(&parts.len()) {
        bail!("--joint `{spec}`: expected name:lower:upper:max_velocity[:max_effort]");
    }
    let num = |i: usize, what: &str| -> Result<f64> {
        parts[i]
            .parse::<f64>()
            .with_context(|| format!("--joint `{spec}`: {what} `{}` is not a number", parts[i]))
    };
    Ok(v1::Joint {
        name: parts[0].to_owned(),
        lower: num(1, "lower")?,
        upper: num(2, "upper")?,
        max_velocity: num(3, "max_velocity")?,
        max_effort: if parts.len() == 5 {
            num(4, "max_effort")?
        } else {
            0.0
        },
    })
}

fn backend_name(b: i32) -> &'static str {
    match v1::BackendKind::try_from(b) {
        Ok(v1::BackendKind::Simulated) => "simulated",
        Ok(v1::BackendKind::Remote) => "remote",
        _ => "unknown",
    }
}

impl View for v1::Robot {
    fn row(&self) -> String {
        let link = match v1::BackendKind::try_from(self.backend) {
            Ok(v1::BackendKind::Remote) if self.connected => "connected",
            Ok(v1::BackendKind::Remote) => "not connected",
            _ => "",
        };
        format!(
            "{:<16} {:<9} {:>3} joints  {:<12}{}{}",
            self.name,
            backend_name(self.backend),
            self.joints.len(),
            link,
            if self.builtin { " (built-in)" } else { "" },
            if self.session_id.is_empty() {
                String::new()
            } else {
                format!("  driven by {}", self.session_id)
            }
        )
    }
    fn json(&self) -> serde_json::Value {
        serde_json::json!({
            "name": self.name,
            "backend": backend_name(self.backend),
            "model": self.model,
            "builtin": self.builtin,
            "connected": self.connected,
            "session_id": self.session_id,
            "created_ms": self.created_ms,
            "warnings": self.warnings,
            "joints": self.joints.iter().map(View::json).collect::<Vec<_>>(),
        })
    }
}

impl View for v1::Joint {
    fn row(&self) -> String {
        format!(
            "{:<20} {:>8.3} {:>8.3} {:>10.2} {:>9.1}",
            self.name, self.lower, self.upper, self.max_velocity, self.max_effort
        )
    }
    fn json(&self) -> serde_json::Value {
        serde_json::json!({
            "name": self.name, "lower": self.lower, "upper": self.upper,
            "max_velocity": self.max_velocity, "max_effort": self.max_effort,
        })
    }
}

async fn client(ctx: &Ctx) -> Result<RobotServiceClient<Service>> {
    Ok(RobotServiceClient::new(ctx.service().await?)
        .max_decoding_message_size(MAX_MESSAGE)
        .max_encoding_message_size(MAX_MESSAGE))
}

/// Runs a `robot` verb.
pub(crate) async fn run(ctx: &Ctx, cmd: &RobotCmd) -> Result<()> {
    match cmd {
        RobotCmd::Add(a) => add(ctx, a).await,
        RobotCmd::List => {
            let list = ctx
                .call(client(ctx).await?.list_robots(v1::ListRobotsRequest {}))
                .await?;
            print_list(ctx.json, &list.robots);
            Ok(())
        }
        RobotCmd::Show { name } => show(ctx, name).await,
        RobotCmd::Rm { name } => {
            ctx.call(
                client(ctx)
                    .await?
                    .remove_robot(v1::RemoveRobotRequest { name: name.clone() }),
            )
            .await?;
            if !ctx.json {
                out!("removed {name}");
            }
            Ok(())
        }
    }
}

fn add_request(a: &AddArgs) -> Result<v1::AddRobotRequest> {
    if !a.remote && a.urdf.is_none() {
        bail!("give --urdf for a simulated robot, or --remote with --joint/--urdf");
    }
    if !a.remote && !a.joints.is_empty() {
        bail!("--joint is for remote robots (add --remote)");
    }
    let urdf = match &a.urdf {
        Some(p) => {
            std::fs::read_to_string(p).with_context(|| format!("cannot read {}", p.display()))?
        }
        None => String::new(),
    };
    let joints = a
        .joints
        .iter()
        .map(|s| parse_joint(s))
        .collect::<Result<Vec<_>>>()?;
    let backend = if a.remote {
        v1::BackendKind::Remote
    } else {
        v1::BackendKind::Simulated
    };
    Ok(v1::AddRobotRequest {
        name: a.name.clone(),
        backend: backend as i32,
        urdf,
        joints,
    })
}

async fn add(ctx: &Ctx, a: &AddArgs) -> Result<()> {
    let req = add_request(a)?;
    let robot = ctx
        .call(client(ctx).await?.add_robot(req))
        .await?
        .robot
        .context("empty answer")?;
    print_one(ctx.json, "added ", &robot);
    if !ctx.json {
        for w in &robot.warnings {
            out!("warning: {w}");
        }
    }
    Ok(())
}

async fn show(ctx: &Ctx, name: &str) -> Result<()> {
    let req = v1::GetRobotRequest { name: name.into() };
    let robot = ctx
        .call(client(ctx).await?.get_robot(req))
        .await?
        .robot
        .context("empty answer")?;
    print_one(ctx.json, "", &robot);
    if !ctx.json {
        if !robot.model.is_empty() {
            out!("model: {}", robot.model);
        }
        out!(
            "{:<20} {:>8} {:>8} {:>10} {:>9}",
            "joint",
            "lower",
            "upper",
            "vmax",
            "effort"
        );
        for j in &robot.joints {
            out!("{}", j.row());
        }
        out!("(rad, rad, rad/s, N·m)");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn joint_specs() {
        let j = parse_joint("knee:-0.1:2.4:8").expect("parses");
        assert_eq!(
            (j.lower, j.upper, j.max_velocity, j.max_effort),
            (-0.1, 2.4, 8.0, 0.0)
        );
        assert_eq!(parse_joint("k:0:1:2:30").expect("parses").max_effort, 30.0);
        assert!(parse_joint("k:0:1").is_err());
        assert!(parse_joint("k:a:1:2").is_err());
    }
}
