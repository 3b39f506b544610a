//! `motionctl robot ...`: the daemon's robots.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Subcommand;
use motion_proto::v1;
use motion_proto::v1::robot_service_client::RobotServiceClient;

use crate::remote::{Remote, status};

/// `motionctl robot ...`.
#[derive(Debug, Subcommand)]
pub(crate) enum RobotCmd {
    /// Register a robot: a simulated humanoid from a URDF, or a remote
    /// robot (`--remote`) with joints from a URDF or `--joint`.
    Add {
        /// Robot name.
        name: String,
        /// URDF file.
        #[arg(long)]
        urdf: Option<PathBuf>,
        /// A remote robot (connects with `motion-robot` or your own program).
        #[arg(long)]
        remote: bool,
        /// A remote robot's joint: `name:lower:upper:max_velocity[:max_effort]`
        /// in rad, rad/s, N·m (repeatable).
        #[arg(long = "joint")]
        joints: Vec<String>,
    },
    /// List robots.
    List,
    /// Show one robot with its joints.
    Show {
        /// Robot name.
        name: String,
    },
    /// Remove a stored robot.
    Rm {
        /// Robot name.
        name: String,
    },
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

fn robot_json(r: &v1::Robot) -> serde_json::Value {
    serde_json::json!({
        "name": r.name,
        "backend": backend_name(r.backend),
        "model": r.model,
        "builtin": r.builtin,
        "connected": r.connected,
        "session_id": r.session_id,
        "created_ms": r.created_ms,
        "warnings": r.warnings,
        "joints": r.joints.iter().map(|j| serde_json::json!({
            "name": j.name, "lower": j.lower, "upper": j.upper,
            "max_velocity": j.max_velocity, "max_effort": j.max_effort,
        })).collect::<Vec<_>>(),
    })
}

fn row(r: &v1::Robot) -> String {
    let link = match v1::BackendKind::try_from(r.backend) {
        Ok(v1::BackendKind::Remote) if r.connected => "connected",
        Ok(v1::BackendKind::Remote) => "not connected",
        _ => "",
    };
    format!(
        "{:<16} {:<9} {:>3} joints  {:<12}{}{}",
        r.name,
        backend_name(r.backend),
        r.joints.len(),
        link,
        if r.builtin { " (built-in)" } else { "" },
        if r.session_id.is_empty() {
            String::new()
        } else {
            format!("  driven by {}", r.session_id)
        }
    )
}

/// Runs a `robot` verb.
pub(crate) async fn cmd_robot(r: &Remote, cmd: &RobotCmd) -> Result<()> {
    let mut c = RobotServiceClient::new(r.channel().await?)
        .max_decoding_message_size(64 * 1024 * 1024)
        .max_encoding_message_size(64 * 1024 * 1024);
    match cmd {
        RobotCmd::Add {
            name,
            urdf,
            remote,
            joints,
        } => {
            let urdf_text = match urdf {
                Some(p) => std::fs::read_to_string(p)
                    .with_context(|| format!("cannot read {}", p.display()))?,
                None => String::new(),
            };
            if !remote && urdf.is_none() {
                bail!("give --urdf for a simulated robot, or --remote with --joint/--urdf");
            }
            if !remote && !joints.is_empty() {
                bail!("--joint is for remote robots (add --remote)");
            }
            let joints = joints
                .iter()
                .map(|s| parse_joint(s))
                .collect::<Result<Vec<_>>>()?;
            let backend = if *remote {
                v1::BackendKind::Remote
            } else {
                v1::BackendKind::Simulated
            };
            let robot = c
                .add_robot(v1::AddRobotRequest {
                    name: name.clone(),
                    backend: backend as i32,
                    urdf: urdf_text,
                    joints,
                })
                .await
                .map_err(status)?
                .into_inner()
                .robot
                .context("empty answer")?;
            if r.json {
                out!("{}", robot_json(&robot));
            } else {
                out!("added {}", row(&robot));
                for w in &robot.warnings {
                    out!("warning: {w}");
                }
            }
        }
        RobotCmd::List => {
            let list = c
                .list_robots(v1::ListRobotsRequest {})
                .await
                .map_err(status)?
                .into_inner();
            if r.json {
                let v: Vec<_> = list.robots.iter().map(robot_json).collect();
                out!("{}", serde_json::Value::Array(v));
            } else {
                for robot in &list.robots {
                    out!("{}", row(robot));
                }
            }
        }
        RobotCmd::Show { name } => {
            let robot = c
                .get_robot(v1::GetRobotRequest { name: name.clone() })
                .await
                .map_err(status)?
                .into_inner()
                .robot
                .context("empty answer")?;
            if r.json {
                out!("{}", robot_json(&robot));
            } else {
                out!("{}", row(&robot));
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
                    out!(
                        "{:<20} {:>8.3} {:>8.3} {:>10.2} {:>9.1}",
                        j.name,
                        j.lower,
                        j.upper,
                        j.max_velocity,
                        j.max_effort
                    );
                }
                out!("(rad, rad, rad/s, N·m)");
            }
        }
        RobotCmd::Rm { name } => {
            c.remove_robot(v1::RemoveRobotRequest { name: name.clone() })
                .await
                .map_err(status)?;
            if !r.json {
                out!("removed {name}");
            }
        }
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
