//! `motionctl fleet`: every robot at a glance (`FleetService.GetFleet`),
//! or live (`--watch`, `FleetService.WatchFleet`): kind, link, the daemon
//! serving it, link quality, the session driving it and its last fault.
//!
//! Table: one row per robot, its first session on the same row; a
//! simulated robot running several sessions lists the others on rows of
//! their own under it. With `--watch` on a terminal the table is redrawn
//! in place (cursor home, each line cleared, the rest of the screen
//! cleared) like `top`; when standard output is not a terminal (a file, a
//! pipe) each snapshot is printed after the previous one, without escape
//! codes. `--json`: one object per robot per line, for every snapshot.

use std::io::IsTerminal as _;

use anyhow::{Result, bail};
use clap::Args;
use motion_proto::v1;
use motion_proto::v1::fleet_service_client::FleetServiceClient;
use tokio_stream::StreamExt;

use super::session::{local_time, state_name};
use super::{Ctx, ServerArgs};
use crate::output::{View, clean, num};

/// Fastest `--watch --rate`, snapshots per second (the daemon's bound).
pub(crate) const MAX_RATE_HZ: f64 = 10.0;

/// `motionctl fleet`.
#[derive(Debug, Args)]
pub(crate) struct FleetArgs {
    #[command(flatten)]
    pub(crate) opts: ServerArgs,
    /// Redraw the fleet in place until Ctrl-C (with --json: one line per
    /// robot per snapshot)
    #[arg(long)]
    watch: bool,
    /// Snapshots per second with --watch, Hz, in (0, 10]
    #[arg(long, value_name = "HZ", default_value_t = 1.0, requires = "watch")]
    rate: f64,
}

fn kind_name(k: i32) -> &'static str {
    match v1::BackendKind::try_from(k) {
        Ok(v1::BackendKind::Simulated) => "simulated",
        Ok(v1::BackendKind::Remote) => "remote",
        _ => "unknown",
    }
}

/// The column titles of [`RobotStatus`](v1::RobotStatus)'s rows.
pub(crate) fn header() -> String {
    format!(
        "{:<14} {:<9} {:<5} {:<22} {:>8} {:>7} {:>5} {:>6}  {:<6} {:<12} {:<16} {:<9} {:>5} {:>7} {:>9} {:>6} {:>7} {:>8}  {}",
        "ROBOT",
        "KIND",
        "LINK",
        "DAEMON",
        "STATES/S",
        "AGE s",
        "GAPS",
        "DROP",
        "SESS",
        "OWNER",
        "PATTERN",
        "STATE",
        "PHASE",
        "HZ",
        "P99 µs",
        "MISSED",
        "CLAMPED",
        "TRACK rad",
        "LAST FAULT"
    )
}

/// The session part of a row (blank columns without a session).
fn session_cols(s: Option<&v1::FleetSession>) -> String {
    match s {
        None => format!(
            "{:<6} {:<12} {:<16} {:<9} {:>5} {:>7} {:>9} {:>6} {:>7} {:>8}",
            "-", "", "", "", "", "", "", "", "", ""
        ),
        Some(s) => format!(
            "{:<6} {:<12} {:<16} {:<9} {:>5.2} {:>7} {:>9.1} {:>6} {:>7} {:>8.4}",
            s.id,
            s.owner,
            format!("{}@{}", s.library, s.version),
            state_name(s.state),
            s.phase,
            num(s.frequency_hz),
            s.lateness_p99_us,
            s.missed,
            s.clamped,
            s.tracking_error_max_rad
        ),
    }
}

fn session_json(s: &v1::FleetSession) -> serde_json::Value {
    serde_json::json!({
        "id": s.id, "owner": s.owner, "library": s.library, "version": s.version,
        "pattern": format!("{}@{}", s.library, s.version),
        "state": state_name(s.state), "phase": s.phase,
        "frequency_hz": clean(s.frequency_hz), "lateness_p99_us": s.lateness_p99_us,
        "missed": s.missed, "clamped": s.clamped,
        "tracking_error_max_rad": s.tracking_error_max_rad, "group": s.group,
    })
}

impl View for v1::RobotStatus {
    /// The robot and its first session; further sessions of a simulated
    /// robot follow on rows of their own (see [`rows`]).
    fn row(&self) -> String {
        let remote = self.kind == v1::BackendKind::Remote as i32;
        let link = if !remote {
            "-"
        } else if self.connected {
            "up"
        } else {
            "down"
        };
        let (rate, age, gaps, dropped) = match (&self.link, remote) {
            (Some(l), true) => (
                format!("{:.0}", l.states_per_s),
                l.last_state_age_s
                    .map_or_else(|| "-".to_owned(), |a| format!("{a:.3}")),
                l.sequence_gaps.to_string(),
                l.setpoints_dropped.to_string(),
            ),
            _ => ("-".into(), "-".into(), "-".into(), "-".into()),
        };
        let fault = if self.last_fault.is_empty() {
            "-".to_owned()
        } else {
            format!(
                "{} ({})",
                self.last_fault,
                local_time(self.last_fault_unix_ms)
            )
        };
        format!(
            "{:<14} {:<9} {:<5} {:<22} {:>8} {:>7} {:>5} {:>6}  {}  {}",
            self.name,
            kind_name(self.kind),
            link,
            self.daemon,
            rate,
            age,
            gaps,
            dropped,
            session_cols(self.sessions.first()),
            fault
        )
    }

    /// The robot with its link (`null` for a simulated robot), every
    /// session on it, `session` (the first, or `null`) and the last fault.
    fn json(&self) -> serde_json::Value {
        let link = self.link.as_ref().map(|l| {
            serde_json::json!({
                "states_per_s": l.states_per_s, "last_state_age_s": l.last_state_age_s,
                "states": l.states, "sequence_gaps": l.sequence_gaps,
                "stale_states": l.stale_states, "setpoints_dropped": l.setpoints_dropped,
                "dwell_p50_us": l.dwell_p50_us, "dwell_p99_us": l.dwell_p99_us,
            })
        });
        serde_json::json!({
            "name": self.name,
            "kind": kind_name(self.kind),
            "connected": self.connected,
            "daemon": self.daemon,
            "daemon_id": self.daemon_id,
            "link": link,
            "session": self.sessions.first().map(session_json),
            "sessions": self.sessions.iter().map(session_json).collect::<Vec<_>>(),
            "last_fault": (!self.last_fault.is_empty()).then_some(&self.last_fault),
            "last_fault_unix_ms": (self.last_fault_unix_ms != 0).then_some(self.last_fault_unix_ms),
        })
    }
}

/// Every line of a robot in the table: its row, then one row per further
/// session (simulated robots), indented under it.
pub(crate) fn rows(r: &v1::RobotStatus) -> Vec<String> {
    let mut lines = vec![r.row()];
    for s in r.sessions.iter().skip(1) {
        lines.push(format!(
            "{:<14} {:<9} {:<5} {:<22} {:>8} {:>7} {:>5} {:>6}  {}",
            "",
            "",
            "",
            "",
            "",
            "",
            "",
            "",
            session_cols(Some(s))
        ));
    }
    lines
}

/// The lines of one snapshot: one JSON object per robot (with the
/// snapshot's time), or the table with its header.
fn snapshot_lines(json: bool, robots: &[v1::RobotStatus], unix_ms: i64) -> Vec<String> {
    if json {
        return robots
            .iter()
            .map(|r| {
                let mut v = r.json();
                v["unix_ms"] = serde_json::json!(unix_ms);
                v.to_string()
            })
            .collect();
    }
    let mut lines = vec![header()];
    lines.extend(robots.iter().flat_map(rows));
    lines
}

/// The daemons section of the table: when more than one daemon is up
/// (several daemons on one database), a blank line, a header and one row
/// per daemon that is up or went down without stopping (killed: its
/// robots stay leased until their leases expire); nothing otherwise, so a
/// single daemon's table is as it always was. Daemons that stopped
/// cleanly are left out (they are in `GetFleet`'s answer).
pub(crate) fn daemon_lines(daemons: &[v1::DaemonStatus]) -> Vec<String> {
    if daemons.iter().filter(|d| d.up).count() < 2 {
        return Vec::new();
    }
    let mut lines = vec![
        String::new(),
        format!(
            "{:<20} {:<26} {:<5} {:>8} {:<10} {:<14} {}",
            "DAEMON ID", "ADDRESS", "UP", "BEAT s", "VERSION", "SIM ROBOT", "STARTED"
        ),
    ];
    for d in daemons {
        if !d.up && d.heartbeat_age_s > 3600.0 {
            continue;
        }
        lines.push(format!(
            "{:<20} {:<26} {:<5} {:>8.1} {:<10} {:<14} {}{}",
            d.id,
            d.address,
            if d.up { "up" } else { "down" },
            d.heartbeat_age_s,
            d.version,
            if d.sim_robot.is_empty() {
                "-"
            } else {
                &d.sim_robot
            },
            local_time(d.started_unix_ms),
            if d.answering { "  (answering)" } else { "" }
        ));
    }
    lines
}

/// Distinct sessions over the robots (a group's session drives several).
fn sessions_in(robots: &[v1::RobotStatus]) -> usize {
    robots
        .iter()
        .flat_map(|r| r.sessions.iter().map(|s| s.id.as_str()))
        .collect::<std::collections::HashSet<_>>()
        .len()
}

/// Checks `--rate`: finite, in (0, 10] snapshots per second.
fn check_rate(rate: f64) -> Result<()> {
    if !(rate.is_finite() && rate > 0.0 && rate <= MAX_RATE_HZ) {
        bail!(
            "--rate {}: snapshots per second must lie in (0, {MAX_RATE_HZ}]",
            num(rate)
        );
    }
    Ok(())
}

/// Runs `fleet`.
pub(crate) async fn run(ctx: &Ctx, a: &FleetArgs) -> Result<()> {
    if a.watch {
        check_rate(a.rate)?;
        return watch(ctx, a.rate).await;
    }
    let mut c = FleetServiceClient::new(ctx.service().await?);
    let f = ctx.call(c.get_fleet(v1::GetFleetRequest {})).await?;
    for line in snapshot_lines(ctx.json, &f.robots, f.unix_ms) {
        out!("{line}");
    }
    if !ctx.json {
        for line in daemon_lines(&f.daemons) {
            out!("{line}");
        }
    }
    Ok(())
}

/// Cursor home: the top left of the screen.
const HOME: &str = "\x1b[H";
/// Clear from the cursor to the end of the line.
const CLEAR_LINE: &str = "\x1b[K";
/// Clear from the cursor to the end of the screen.
const CLEAR_BELOW: &str = "\x1b[J";

/// One redraw of the screen: home, each line cleared to its end, the rest
/// of the screen cleared (no flicker from a full clear).
fn redraw(title: &str, lines: &[String]) -> String {
    let mut s = String::from(HOME);
    for l in std::iter::once(title).chain(lines.iter().map(String::as_str)) {
        s.push_str(l);
        s.push_str(CLEAR_LINE);
        s.push('\n');
    }
    s.push_str(CLEAR_BELOW);
    s
}

async fn watch(ctx: &Ctx, rate: f64) -> Result<()> {
    let mut c = FleetServiceClient::new(ctx.service().await?);
    let mut stream = ctx
        .call(c.watch_fleet(v1::WatchFleetRequest { rate_hz: rate }))
        .await?;
    let terminal = std::io::stdout().is_terminal() && !ctx.json;
    let stop = crate::remote::interrupted();
    tokio::pin!(stop);
    loop {
        let msg = tokio::select! {
            m = stream.next() => m,
            () = &mut stop => return Ok(()),
        };
        let Some(msg) = msg else {
            bail!("the daemon ended the fleet watch");
        };
        let snap = msg.map_err(|s| ctx.status(s))?;
        let mut lines = snapshot_lines(ctx.json, &snap.robots, snap.unix_ms);
        if !ctx.json {
            lines.extend(daemon_lines(&snap.daemons));
        }
        let title = format!(
            "fleet at {}: {} robot(s), {} session(s){}",
            local_time(snap.unix_ms),
            snap.robots.len(),
            sessions_in(&snap.robots),
            if terminal { "  (Ctrl-C to quit)" } else { "" }
        );
        if terminal {
            // One write per frame: the screen changes all at once.
            out!("{}", redraw(&title, &lines));
        } else {
            if !ctx.json {
                out!("{title}");
            }
            for line in lines {
                out!("{line}");
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn arm() -> v1::RobotStatus {
        v1::RobotStatus {
            name: "arm".into(),
            kind: v1::BackendKind::Remote as i32,
            connected: true,
            daemon: "http://10.0.0.2:50051".into(),
            link: Some(v1::LinkStatus {
                states_per_s: 1000.0,
                last_state_age_s: Some(0.0012),
                states: 5000,
                sequence_gaps: 3,
                stale_states: 0,
                setpoints_dropped: 7,
                dwell_p50_us: Some(61.0),
                dwell_p99_us: None,
            }),
            sessions: vec![v1::FleetSession {
                id: "s4".into(),
                owner: "alice".into(),
                library: "walk".into(),
                version: 2,
                state: v1::SessionState::Running as i32,
                phase: 1.25,
                frequency_hz: 0.9000000000000001,
                lateness_p99_us: 42.5,
                missed: 1,
                clamped: 2,
                tracking_error_max_rad: 0.0123,
                group: String::new(),
            }],
            last_fault: String::new(),
            last_fault_unix_ms: 0,
            daemon_id: "d-a".into(),
        }
    }

    #[test]
    fn daemons_are_listed_only_when_several_are_up() {
        let d = |id: &str, up: bool, age: f64| v1::DaemonStatus {
            id: id.into(),
            address: format!("http://{id}:50051"),
            version: "0.1.0".into(),
            up,
            heartbeat_age_s: age,
            started_unix_ms: 1_750_000_000_000,
            answering: id == "a",
            sim_robot: String::new(),
        };
        assert!(daemon_lines(&[d("a", true, 0.2), d("old", false, 9000.0)]).is_empty());
        let lines = daemon_lines(&[d("a", true, 0.2), d("b", true, 0.5), d("k", false, 7.0)]);
        assert_eq!(lines.len(), 5, "{lines:?}");
        assert!(lines[0].is_empty() && lines[1].starts_with("DAEMON ID"));
        assert!(lines[2].contains("http://a:50051") && lines[2].contains("(answering)"));
        assert!(
            lines[4].starts_with("k ") && lines[4].contains("down"),
            "{}",
            lines[4]
        );
        assert_eq!(arm().json()["daemon_id"], "d-a");
    }

    #[test]
    fn a_robot_row_carries_its_link_and_session() {
        let r = arm();
        let row = r.row();
        for part in [
            "arm", "remote", "up", "10.0.0.2", "1000", "0.001", " 3 ", " 7 ", "s4", "alice",
            "walk@2", "running", "1.25", "0.9", "42.5", "0.0123",
        ] {
            assert!(row.contains(part), "{part} missing: {row}");
        }
        // Columns line up with the header.
        assert_eq!(header().find("SESS"), row.find("s4"), "{}\n{row}", header());
        let v = r.json();
        assert_eq!(v["kind"], "remote");
        assert_eq!(v["link"]["sequence_gaps"], 3);
        assert_eq!(v["link"]["setpoints_dropped"], 7);
        assert_eq!(v["link"]["dwell_p50_us"], 61.0);
        assert!(v["link"]["dwell_p99_us"].is_null());
        assert_eq!(v["session"]["owner"], "alice");
        assert_eq!(v["session"]["pattern"], "walk@2");
        assert_eq!(v["session"]["frequency_hz"], 0.9);
        assert!(v["last_fault"].is_null());
    }

    #[test]
    fn a_simulated_robot_lists_each_session_under_it() {
        let mut r = arm();
        r.kind = v1::BackendKind::Simulated as i32;
        r.link = None;
        r.connected = false;
        let mut second = r.sessions[0].clone();
        second.id = "s9".into();
        r.sessions.push(second);
        r.last_fault = "session s2 faulted".into();
        r.last_fault_unix_ms = 1_750_000_000_000;
        let lines = rows(&r);
        assert_eq!(lines.len(), 2, "{lines:?}");
        assert!(lines[0].contains("simulated") && lines[0].contains("s4"));
        assert!(lines[0].contains("session s2 faulted"));
        assert!(lines[1].trim_start().starts_with("s9"), "{}", lines[1]);
        let v = r.json();
        assert!(v["link"].is_null());
        assert_eq!(v["sessions"].as_array().map(Vec::len), Some(2));
        assert_eq!(v["last_fault"], "session s2 faulted");
        // JSON: one object per robot, nothing else.
        let l = snapshot_lines(true, &[arm(), r], 5);
        assert_eq!(l.len(), 2);
        for line in &l {
            let v: serde_json::Value = serde_json::from_str(line).expect("json");
            assert_eq!(v["unix_ms"], 5);
        }
        assert_eq!(snapshot_lines(false, &[arm()], 5).len(), 2, "header + row");
        // A group's session on two robots counts once.
        assert_eq!(sessions_in(&[arm(), arm()]), 1);
    }

    #[test]
    fn the_watch_rate_is_bounded_and_a_redraw_starts_at_home() {
        assert!(check_rate(1.0).is_ok() && check_rate(10.0).is_ok());
        for bad in [0.0, -1.0, 10.5, f64::NAN, f64::INFINITY] {
            assert!(check_rate(bad).is_err(), "{bad}");
        }
        let frame = redraw("t", &["a".into(), "b".into()]);
        assert!(frame.starts_with(HOME) && frame.ends_with(CLEAR_BELOW));
        assert_eq!(frame.matches(CLEAR_LINE).count(), 3);
    }
}
