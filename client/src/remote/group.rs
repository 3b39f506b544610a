//! `motionctl group ...`: phase-locked groups (`GroupService`): one
//! pattern on several robots with one time base and one rhythm, each
//! member at its own phase offset in cycles (0.5 = anti-phase). A group
//! runs as one session; modulating or stopping the group acts on every
//! member from the same tick.

use std::collections::HashSet;

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand};
use motion_proto::v1;
use motion_proto::v1::group_service_client::GroupServiceClient;

use super::Ctx;
use super::pattern::parse_ref;
use super::session::{Knobs, StopArg, parse_mapping, state_name, stop_mode};
use crate::output::{View, clean, num, print_list, print_one};

/// `motionctl group ...`.
#[derive(Debug, Subcommand)]
pub(crate) enum GroupCmd {
    /// Start a pattern on several robots, phase-locked: each member at
    /// the group phase plus its offset. Prints the group.
    Start(StartArgs),
    /// List the running groups.
    List,
    /// Show a group: its session, state, phase, and per member its
    /// session, offset, phase and phase error (--json: `robot`,
    /// `session_id`, `offset` (cycles), `phase` (rad),
    /// `phase_error_cycles` per member).
    Show {
        /// The group's name.
        name: String,
    },
    /// Modulate every member from the same tick; prints the values the
    /// group now heads to.
    Modulate {
        /// The group's name.
        name: String,
        #[command(flatten)]
        knobs: Knobs,
        /// Accept a limit cycle beyond a member's joint limits (setpoints
        /// are then clamped); without it such a modulation is refused.
        #[arg(long)]
        allow_clamping: bool,
    },
    /// Stop every member smoothly.
    Stop {
        /// The group's name.
        name: String,
        /// How to stop: hold now, at the end of the cycle, or after a decay.
        #[arg(long, value_enum, default_value = "hold")]
        mode: StopArg,
        /// Decay time for `--mode decay`, seconds.
        #[arg(long, value_name = "SECONDS", default_value_t = 1.0)]
        decay: f64,
    },
}

/// `motionctl group start`.
#[derive(Debug, Args)]
pub(crate) struct StartArgs {
    /// The group's name (unique among running groups).
    name: String,
    /// The pattern every member plays: `NAME` (latest version) or `NAME@V`.
    pattern: String,
    /// A member: `ROBOT` (offset 0) or `ROBOT:OFFSET` with the phase
    /// offset in cycles, in [0, 1) (0.5 = anti-phase); repeat for each
    /// robot, each once.
    #[arg(long = "member", value_name = "ROBOT[:OFFSET]", required = true)]
    members: Vec<String>,
    /// Which joint of a member a pattern DOF drives: `ROBOT:DOF=JOINT`
    /// (repeatable) [default: the joint of the DOF's name]
    #[arg(long = "map", value_name = "ROBOT:DOF=JOINT")]
    mapping: Vec<String>,
    /// Tick rate of the group's real-time thread, Hz (100 to 2000).
    #[arg(long, value_name = "HZ", default_value_t = 1000.0)]
    tick_hz: f64,
    /// Soft start: time to blend from each robot's position onto the
    /// pattern, seconds.
    #[arg(long, value_name = "SECONDS", default_value_t = 1.0)]
    soft_start: f64,
    /// Take over remote members driven by other sessions (they stop with
    /// a hold; audited).
    #[arg(long)]
    take_over: bool,
    #[command(flatten)]
    knobs: Knobs,
}

/// `ROBOT` or `ROBOT:OFFSET` (cycles, finite).
fn parse_member(spec: &str) -> Result<(String, f64)> {
    let (robot, offset) = match spec.split_once(':') {
        None => (spec, 0.0),
        Some((robot, o)) => {
            let offset: f64 = o.trim().parse().with_context(|| {
                format!("--member `{spec}`: offset `{o}` is not a number of cycles")
            })?;
            (robot, offset)
        }
    };
    if robot.trim().is_empty() {
        bail!("--member `{spec}`: expected ROBOT or ROBOT:OFFSET");
    }
    if !offset.is_finite() {
        bail!("--member `{spec}`: the offset must be a finite number of cycles in [0, 1)");
    }
    Ok((robot.trim().to_owned(), offset))
}

/// The members of `group start`, each with its share of the `--map`s.
fn members(specs: &[String], maps: &[String]) -> Result<Vec<v1::GroupMemberSpec>> {
    let mut out: Vec<v1::GroupMemberSpec> = Vec::with_capacity(specs.len());
    let mut seen = HashSet::new();
    for spec in specs {
        let (robot, offset_cycles) = parse_member(spec)?;
        if !seen.insert(robot.clone()) {
            bail!("--member: robot `{robot}` is given twice (each robot joins once)");
        }
        out.push(v1::GroupMemberSpec {
            robot,
            offset_cycles,
            mapping: Vec::new(),
        });
    }
    for m in maps {
        let Some((robot, dof_joint)) = m.split_once(':') else {
            bail!("--map `{m}`: expected ROBOT:DOF=JOINT");
        };
        let Some(member) = out.iter_mut().find(|s| s.robot == robot) else {
            bail!("--map `{m}`: `{robot}` is not a --member of the group");
        };
        member.mapping.extend(
            parse_mapping(std::slice::from_ref(&dof_joint.to_owned()))
                .with_context(|| format!("--map `{m}`: expected ROBOT:DOF=JOINT"))?,
        );
    }
    Ok(out)
}

fn start_request(a: &StartArgs) -> Result<v1::StartGroupRequest> {
    let members = members(&a.members, &a.mapping)?;
    Ok(v1::StartGroupRequest {
        name: a.name.clone(),
        pattern: Some(parse_ref(&a.pattern)?),
        members,
        tick_hz: a.tick_hz,
        soft_start_s: Some(a.soft_start),
        // One --midpoint value is the server's "same offset for every
        // DOF" (see `Modulation.midpoint_offset`).
        modulation: Some(a.knobs.wire_as_given()),
        take_over: a.take_over,
        keepalive_s: 0.0,
    })
}

/// One member as `group show --json` gives it.
fn member_json(m: &v1::GroupMember) -> serde_json::Value {
    serde_json::json!({
        "robot": m.robot,
        "session_id": m.session_id,
        "offset": clean(m.offset_cycles),
        "phase": m.phase,
        "phase_error_cycles": m.phase_error_cycles,
        "joints": m.joints,
    })
}

impl View for v1::GroupInfo {
    fn row(&self) -> String {
        format!(
            "{:<16} {:<6} {:<9} {}@{:<3} {} member(s): {}  phase {:.2}  owner {}",
            self.name,
            self.session_id,
            state_name(self.state),
            self.library,
            self.version,
            self.members.len(),
            self.members
                .iter()
                .map(|m| format!("{}:{}", m.robot, num(m.offset_cycles)))
                .collect::<Vec<_>>()
                .join(" "),
            self.phase,
            self.owner
        )
    }
    fn json(&self) -> serde_json::Value {
        serde_json::json!({
            "name": self.name, "session_id": self.session_id,
            "state": state_name(self.state), "phase": self.phase,
            "library": self.library, "version": self.version, "owner": self.owner,
            "tick": self.tick,
            "parameters": self.parameters.clone().unwrap_or_default().json(),
            "members": self.members.iter().map(member_json).collect::<Vec<_>>(),
        })
    }
}

async fn get(ctx: &Ctx, name: &str) -> Result<v1::GroupInfo> {
    let mut c = GroupServiceClient::new(ctx.service().await?);
    let req = v1::GetGroupRequest { name: name.into() };
    ctx.call(c.get_group(req))
        .await?
        .group
        .context("the server sent no group")
}

/// Runs a `group` verb.
pub(crate) async fn run(ctx: &Ctx, cmd: &GroupCmd) -> Result<()> {
    match cmd {
        GroupCmd::Start(a) => {
            let req = start_request(a)?;
            let mut c = GroupServiceClient::new(ctx.service().await?);
            let g = ctx
                .call(c.start_group(req))
                .await?
                .group
                .context("the server sent no group")?;
            print_one(ctx.json, "started ", &g);
            Ok(())
        }
        GroupCmd::List => {
            let mut c = GroupServiceClient::new(ctx.service().await?);
            let list = ctx.call(c.list_groups(v1::ListGroupsRequest {})).await?;
            print_list(ctx.json, &list.groups);
            Ok(())
        }
        GroupCmd::Show { name } => {
            let g = get(ctx, name).await?;
            print_one(ctx.json, "", &g);
            if !ctx.json {
                out!(
                    "{:<16} {:<6} {:>8} {:>9} {:>14}",
                    "robot",
                    "session",
                    "offset",
                    "phase",
                    "phase error"
                );
                for m in &g.members {
                    out!(
                        "{:<16} {:<6} {:>8} {:>9.4} {:>14.6}",
                        m.robot,
                        m.session_id,
                        num(m.offset_cycles),
                        m.phase,
                        m.phase_error_cycles
                    );
                }
                out!(
                    "(offset and phase error in cycles, phase in rad, at tick {})",
                    g.tick
                );
            }
            Ok(())
        }
        GroupCmd::Modulate {
            name,
            knobs,
            allow_clamping,
        } => {
            let req = v1::ModulateGroupRequest {
                name: name.clone(),
                modulation: Some(knobs.wire_as_given()),
                allow_clamping: *allow_clamping,
            };
            let mut c = GroupServiceClient::new(ctx.service().await?);
            let p = ctx
                .call(c.modulate_group(req))
                .await?
                .parameters
                .context("the server sent no parameters")?;
            print_one(ctx.json, "now heading to: ", &p);
            Ok(())
        }
        GroupCmd::Stop { name, mode, decay } => {
            let req = v1::StopGroupRequest {
                name: name.clone(),
                mode: stop_mode(*mode) as i32,
                decay_s: *decay,
            };
            let mut c = GroupServiceClient::new(ctx.service().await?);
            let g = ctx
                .call(c.stop_group(req))
                .await?
                .group
                .context("the server sent no group")?;
            print_one(ctx.json, "", &g);
            Ok(())
        }
    }
}

#[cfg(test)]
mod tests {
    use clap::Parser;

    use super::*;

    #[derive(Debug, Parser)]
    struct Wrap {
        #[command(subcommand)]
        cmd: GroupCmd,
    }

    fn start(args: &[&str]) -> Result<v1::StartGroupRequest> {
        let mut argv = vec!["group", "start"];
        argv.extend_from_slice(args);
        match Wrap::try_parse_from(argv)?.cmd {
            GroupCmd::Start(a) => start_request(&a),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn members_offsets_and_maps_make_the_request() {
        let r = start(&[
            "pair",
            "walk@2",
            "--member",
            "left",
            "--member",
            "right:0.5",
            "--map",
            "right:hip=r_hip",
            "--map",
            "left:hip=l_hip",
            "--map",
            "right:knee=r_knee",
            "--tick-hz",
            "500",
            "--soft-start",
            "2",
            "--take-over",
            "--frequency",
            "1.2",
        ])
        .expect("request");
        assert_eq!(r.name, "pair");
        let p = r.pattern.expect("pattern");
        assert_eq!((p.library.as_str(), p.version), ("walk", 2));
        assert_eq!(r.members.len(), 2);
        assert_eq!(
            (r.members[0].robot.as_str(), r.members[0].offset_cycles),
            ("left", 0.0)
        );
        assert_eq!(
            (r.members[1].robot.as_str(), r.members[1].offset_cycles),
            ("right", 0.5)
        );
        let maps = |i: usize| -> Vec<(String, String)> {
            r.members[i]
                .mapping
                .iter()
                .map(|m| (m.dof.clone(), m.joint.clone()))
                .collect()
        };
        assert_eq!(maps(0), [("hip".into(), "l_hip".into())]);
        assert_eq!(
            maps(1),
            [
                ("hip".into(), "r_hip".into()),
                ("knee".into(), "r_knee".into())
            ]
        );
        assert_eq!((r.tick_hz, r.soft_start_s), (500.0, Some(2.0)));
        assert!(r.take_over);
        assert_eq!(r.keepalive_s, 0.0);
        assert_eq!(r.modulation.and_then(|m| m.frequency_hz), Some(1.2));
    }

    #[test]
    fn bad_members_and_maps_are_refused_before_any_call() {
        for (args, why) in [
            (vec!["g", "p"], "--member"),
            (vec!["g", "p", "--member", "a:half"], "not a number"),
            (vec!["g", "p", "--member", ":0.5"], "ROBOT or ROBOT:OFFSET"),
            (vec!["g", "p", "--member", "a:inf"], "finite"),
            (
                vec!["g", "p", "--member", "a", "--member", "a:0.5"],
                "twice",
            ),
            (
                vec!["g", "p", "--member", "a", "--map", "b:x=y"],
                "not a --member",
            ),
            (
                vec!["g", "p", "--member", "a", "--map", "x=y"],
                "ROBOT:DOF=JOINT",
            ),
            (
                vec!["g", "p", "--member", "a", "--map", "a:xy"],
                "ROBOT:DOF=JOINT",
            ),
            (vec!["g", "p@0", "--member", "a"], "versions start at 1"),
        ] {
            let e = start(&args).expect_err(why);
            assert!(format!("{e:#}").contains(why), "{args:?}: {e:#}");
        }
    }

    #[test]
    fn show_json_gives_each_member_under_the_agreed_keys() {
        let g = v1::GroupInfo {
            name: "pair".into(),
            session_id: "s7".into(),
            state: v1::SessionState::Running as i32,
            members: vec![v1::GroupMember {
                robot: "right".into(),
                session_id: "s7".into(),
                offset_cycles: 0.5,
                phase: 3.2,
                phase_error_cycles: -0.0004,
                joints: vec!["r_hip".into()],
            }],
            ..Default::default()
        };
        let v = g.json();
        let m = &v["members"][0];
        let mut keys: Vec<&str> = m
            .as_object()
            .expect("object")
            .keys()
            .map(String::as_str)
            .collect();
        keys.sort_unstable();
        assert_eq!(
            keys,
            [
                "joints",
                "offset",
                "phase",
                "phase_error_cycles",
                "robot",
                "session_id"
            ]
        );
        assert_eq!(m["offset"], 0.5);
        assert_eq!(m["phase_error_cycles"], -0.0004);
        assert!(g.row().contains("right:0.5"), "{}", g.row());
        // The other verbs parse too.
        for argv in [
            vec!["group", "list"],
            vec!["group", "show", "pair"],
            vec!["group", "modulate", "pair", "--amplitude-scale", "1.2"],
            vec!["group", "stop", "pair", "--mode", "decay", "--decay", "2"],
        ] {
            Wrap::try_parse_from(&argv).expect("parses");
        }
    }
}
