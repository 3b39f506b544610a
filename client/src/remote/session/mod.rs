//! `motionctl session ...`: real-time sessions on the daemon (start,
//! list, show, events, modulate, perturb, stop; `watch` is in [`watch`],
//! the foreground of `start --attached` in [`attached`]).

mod attached;
mod replay;
mod watch;

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand, ValueEnum};
use motion_cli::connect::Service;
use motion_proto::v1;
use motion_proto::v1::session_service_client::SessionServiceClient;

use super::{Ctx, all_pages};
use crate::output::{View, clean, clean_all, num, nums, print_list, print_one};
use crate::remote::pattern::parse_ref;

/// `session stop --mode`.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub(crate) enum StopArg {
    /// Decelerate to a hold now.
    Hold,
    /// Finish the current cycle, then hold.
    EndOfCycle,
    /// Shrink the amplitude to the midpoint over --decay seconds, then hold.
    Decay,
}

/// The modulation knobs of `session start` and `session modulate`; unset
/// ones keep their value (a new session starts from the fitted pattern,
/// with both coupling gains 0).
#[derive(Debug, Clone, Args)]
pub(crate) struct Knobs {
    /// Amplitude factor on y − y_m relative to the fitted pattern, in
    /// (0, 100] (E0 = A² E0_fit)
    #[arg(long, value_name = "A")]
    pub(crate) amplitude_scale: Option<f64>,
    /// Frequency of the rhythm, Hz (instead of --frequency-scale)
    #[arg(long, value_name = "HZ", conflicts_with = "frequency_scale")]
    pub(crate) frequency: Option<f64>,
    /// Factor on the fitted frequency (instead of --frequency)
    #[arg(long, value_name = "F")]
    pub(crate) frequency_scale: Option<f64>,
    /// Offset on the fitted midpoint y_m, rad: one value for every DOF, or
    /// a comma list with one per DOF
    #[arg(
        long,
        value_delimiter = ',',
        allow_hyphen_values = true,
        value_name = "RAD[,RAD..]"
    )]
    pub(crate) midpoint: Vec<f64>,
    /// Phase coupling gain α_u (eq 7): how much a tracking error slows the
    /// phase; 0 turns it off
    #[arg(long, value_name = "GAIN")]
    pub(crate) alpha_u: Option<f64>,
    /// Position coupling gain α_y, 1/s (eq 8): how much the policy state is
    /// pulled towards the measured position; 0 turns it off
    #[arg(long, value_name = "PER_S")]
    pub(crate) alpha_y: Option<f64>,
    /// Transition time from the old values to the new ones, seconds
    #[arg(long, value_name = "SECONDS", default_value_t = 0.5)]
    pub(crate) ramp: f64,
}

impl Knobs {
    /// The modulation with one `--midpoint` value repeated for `dofs`
    /// DOFs.
    pub(crate) fn wire(&self, dofs: usize) -> v1::Modulation {
        let midpoint_offset = match self.midpoint.len() {
            1 => vec![self.midpoint[0]; dofs],
            _ => self.midpoint.clone(),
        };
        v1::Modulation {
            midpoint_offset,
            ..self.wire_as_given()
        }
    }

    /// The modulation with `--midpoint` as given (one value: the daemon
    /// applies it to every DOF).
    pub(crate) fn wire_as_given(&self) -> v1::Modulation {
        let midpoint_offset = self.midpoint.clone();
        v1::Modulation {
            amplitude_scale: self.amplitude_scale,
            frequency_hz: self.frequency,
            frequency_scale: self.frequency_scale,
            midpoint_offset,
            alpha_u: self.alpha_u,
            alpha_y: self.alpha_y,
            ramp_s: self.ramp,
        }
    }
}

/// `motionctl session ...`.
#[derive(Debug, Subcommand)]
pub(crate) enum SessionCmd {
    /// Start playing a pattern on a robot; prints the new session (its id
    /// is s1, s2, ...). It runs until stopped, also without this client;
    /// with --attached it lives only while this client does.
    Start(StartArgs),
    /// Stop a session smoothly.
    Stop {
        /// The session's id (e.g. s1).
        id: String,
        /// How to stop: hold now, at the end of the cycle, or after a decay.
        #[arg(long, value_enum, default_value = "hold")]
        mode: StopArg,
        /// Decay time for `--mode decay`, seconds.
        #[arg(long, value_name = "SECONDS", default_value_t = 1.0)]
        decay: f64,
    },
    /// List sessions, newest first: live ones and those that ended
    /// (stopped, faulted, aborted by a daemon that died), also from
    /// earlier daemon runs; with owner and start time (local).
    List {
        /// Only sessions that have not ended.
        #[arg(long)]
        live: bool,
        /// Only sessions on this robot.
        #[arg(long, value_name = "ROBOT")]
        robot: Option<String>,
    },
    /// Show a session's state, parameters, mapping and tick statistics.
    Show {
        /// The session's id (e.g. s1).
        id: String,
    },
    /// A session's recorded events (start, modulations, perturbations,
    /// holds, stop), oldest first, also of earlier daemon runs: local
    /// time, time since the start, kind, details (`--json`: raw Unix ms).
    Events {
        /// The session's id (e.g. s1).
        id: String,
    },
    /// Watch a session live: one line per sample, or record a CSV and/or
    /// an SVG plot.
    Watch(watch::WatchArgs),
    /// Modulate amplitude, frequency, midpoint or coupling gains; prints
    /// the values the session now heads to.
    Modulate {
        /// The session's id (e.g. s1).
        id: String,
        #[command(flatten)]
        knobs: Knobs,
        /// Accept a limit cycle beyond the joint limits (setpoints are then
        /// clamped); without it such a modulation is refused.
        #[arg(long)]
        allow_clamping: bool,
    },
    /// Perturb a simulated robot: block joints for a time window (paper
    /// Fig 3), or push a link with a force.
    Perturb(PerturbArgs),
    /// Re-run a recorded session in the daemon (simulated time) and check
    /// that every setpoint is bit-identical to the recorded run; exits 1
    /// and says where it first differs otherwise.
    Replay(replay::ReplayArgs),
}

/// `motionctl session start`.
#[derive(Debug, Args)]
pub(crate) struct StartArgs {
    /// The pattern: `NAME` (latest version) or `NAME@V`.
    pattern: String,
    /// The robot to play it on (`motionctl robot list`).
    #[arg(long, default_value = "sim")]
    robot: String,
    /// Which joint a pattern DOF drives (repeatable) [default: the joint
    /// of the DOF's name]
    #[arg(long = "map", value_name = "DOF=JOINT")]
    mapping: Vec<String>,
    /// Tick rate of the real-time thread, Hz (100 to 2000).
    #[arg(long, value_name = "HZ", default_value_t = 1000.0)]
    tick_hz: f64,
    /// Soft start: time to blend from the robot's position onto the
    /// pattern, seconds.
    #[arg(long, value_name = "SECONDS", default_value_t = 1.0)]
    soft_start: f64,
    /// Take over a remote robot driven by another identity's session: it
    /// stops with a hold, its watchers see a `taken_over` event, and the
    /// take-over is audited (operators: robots in their scope; admins: any).
    #[arg(long)]
    take_over: bool,
    /// A dead-man switch: stay in the foreground and keep the session
    /// alive; on Ctrl-C (or SIGTERM) stop it with a hold and exit 0. If
    /// this client dies or its network goes, the daemon stops the session
    /// within --keepalive by itself.
    #[arg(long)]
    attached: bool,
    /// Keep-alive window of --attached, seconds (the daemon accepts 0.05
    /// to 10): beats are sent four times per window.
    #[arg(
        long,
        value_name = "SECONDS",
        default_value_t = 0.5,
        requires = "attached"
    )]
    keepalive: f64,
    /// Record the session for `session replay` (every tick's measurements,
    /// commands and setpoints, ~28 MB a minute for 29 joints at 1 kHz;
    /// sessions on simulated robots are always recorded).
    #[arg(long)]
    record: bool,
    /// Robot-paced ticks on a remote robot, fraction of a tick period (0
    /// to 0.9): a joint state arriving up to this much of a period before
    /// a tick's deadline starts the tick at once, so the setpoint returns
    /// sooner; 0 keeps every tick at its deadline [default: the daemon's
    /// --pace-early, 0.9 unless set]
    #[arg(long, value_name = "FRACTION")]
    pace_early: Option<f64>,
    #[command(flatten)]
    knobs: Knobs,
}

/// `motionctl session perturb`.
#[derive(Debug, Args)]
pub(crate) struct PerturbArgs {
    /// The session's id (e.g. s1).
    id: String,
    /// A joint to block, holding it where it is (repeatable).
    #[arg(long = "joint", required_unless_present = "push")]
    joints: Vec<String>,
    /// A link to push instead (URDF link name, e.g. l_hand).
    #[arg(
        long,
        value_name = "LINK",
        conflicts_with = "joints",
        requires = "force"
    )]
    push: Option<String>,
    /// The force for --push: x,y,z in newtons, world frame (z up).
    #[arg(
        long,
        value_delimiter = ',',
        allow_hyphen_values = true,
        value_name = "X,Y,Z"
    )]
    force: Vec<f64>,
    /// When it starts, seconds from now (0: at once).
    #[arg(long, value_name = "SECONDS", default_value_t = 0.0)]
    start_in: f64,
    /// How long it lasts, seconds.
    #[arg(long, value_name = "SECONDS")]
    duration: f64,
}

pub(crate) fn state_name(s: i32) -> &'static str {
    match v1::SessionState::try_from(s) {
        Ok(v1::SessionState::Starting) => "starting",
        Ok(v1::SessionState::Running) => "running",
        Ok(v1::SessionState::Holding) => "holding",
        Ok(v1::SessionState::Stopping) => "stopping",
        Ok(v1::SessionState::Stopped) => "stopped",
        Ok(v1::SessionState::Faulted) => "faulted",
        Ok(v1::SessionState::Aborted) => "aborted",
        _ => "unknown",
    }
}

impl View for v1::SessionInfo {
    /// Id, state, pattern, robot, rate, phase, tick statistics, owner and
    /// start time (local).
    fn row(&self) -> String {
        let st = self.stats.unwrap_or_default();
        format!(
            "{:<6} {:<9} {}@{:<3} on {:<5} {:>6.0} Hz  phase {:>5.2}  ticks {:>8}  late p99 {:>6.1} µs  missed {}  clamped {}  owner {}  started {}",
            self.id,
            state_name(self.state),
            self.library,
            self.version,
            self.robot,
            self.tick_hz,
            self.phase,
            st.ticks,
            st.lateness_p99_us,
            st.missed,
            st.clamped,
            if self.owner.is_empty() {
                "-"
            } else {
                &self.owner
            },
            local_time(self.started_unix_ms)
        )
    }
    fn json(&self) -> serde_json::Value {
        let st = self.stats.unwrap_or_default();
        serde_json::json!({
            "id": self.id, "state": state_name(self.state), "robot": self.robot,
            "library": self.library, "version": self.version, "tick_hz": self.tick_hz,
            "owner": self.owner, "group": self.group, "keepalive_s": self.keepalive_s,
            "started_unix_ms": self.started_unix_ms, "ended_unix_ms": self.ended_unix_ms,
            "phase": self.phase, "dof_names": self.dof_names, "joints": self.joints,
            "parameters": self.parameters.clone().unwrap_or_default().json(),
            "stats": {"ticks": st.ticks, "missed": st.missed, "clamped": st.clamped,
                      "dropped_samples": st.dropped_samples, "lateness_p50_us": st.lateness_p50_us,
                      "lateness_p99_us": st.lateness_p99_us, "lateness_max_us": st.lateness_max_us,
                      "compute_p99_us": st.compute_p99_us, "realtime": st.realtime,
                      "stale_ticks": st.stale_ticks, "paced_ticks": st.paced_ticks},
        })
    }
}

/// Parameters without arithmetic noise (12 significant digits).
impl View for v1::Parameters {
    fn row(&self) -> String {
        format!(
            "E0 {}  frequency {} Hz  midpoint {} rad  α_u {}  α_y {} 1/s",
            num(self.e0),
            num(self.frequency_hz),
            nums(&self.midpoint),
            num(self.alpha_u),
            num(self.alpha_y)
        )
    }
    fn json(&self) -> serde_json::Value {
        serde_json::json!({
            "e0": clean(self.e0), "frequency_hz": clean(self.frequency_hz),
            "midpoint": clean_all(&self.midpoint), "alpha_u": clean(self.alpha_u),
            "alpha_y": clean(self.alpha_y),
        })
    }
}

/// Local wall-clock time of a Unix time in ms: `2025-06-01 14:03:12.345`.
pub(crate) fn local_time(unix_ms: i64) -> String {
    match jiff::Timestamp::from_millisecond(unix_ms) {
        Ok(ts) => ts
            .to_zoned(jiff::tz::TimeZone::system())
            .strftime("%Y-%m-%d %H:%M:%S%.3f")
            .to_string(),
        Err(_) => format!("{unix_ms} ms"),
    }
}

impl View for v1::SessionEvent {
    /// Local time, kind, details.
    fn row(&self) -> String {
        format!(
            "{}  {:<15} {}",
            local_time(self.unix_ms),
            self.kind,
            self.detail_json
        )
    }
    /// Raw: Unix time in ms, kind, details as JSON.
    fn json(&self) -> serde_json::Value {
        let detail: serde_json::Value =
            serde_json::from_str(&self.detail_json).unwrap_or(serde_json::Value::Null);
        serde_json::json!({"unix_ms": self.unix_ms, "kind": self.kind, "detail": detail})
    }
}

/// An event's details for people: its numbers without float noise
/// (`0.98`, not `0.9799999999999999`); the text as sent when it is not
/// JSON.
fn detail_text(detail_json: &str) -> String {
    fn tidy(v: serde_json::Value) -> serde_json::Value {
        use serde_json::Value;
        match v {
            Value::Number(n) if !(n.is_i64() || n.is_u64()) => n
                .as_f64()
                .map(|f| serde_json::json!(clean(f)))
                .unwrap_or(Value::Number(n)),
            Value::Array(a) => Value::Array(a.into_iter().map(tidy).collect()),
            Value::Object(o) => Value::Object(o.into_iter().map(|(k, v)| (k, tidy(v))).collect()),
            other => other,
        }
    }
    match serde_json::from_str::<serde_json::Value>(detail_json) {
        Ok(v) => tidy(v).to_string(),
        Err(_) => detail_json.to_owned(),
    }
}

pub(crate) async fn client(ctx: &Ctx) -> Result<SessionServiceClient<Service>> {
    Ok(SessionServiceClient::new(ctx.service().await?))
}

/// One session's metadata.
pub(crate) async fn get_info(ctx: &Ctx, id: &str) -> Result<v1::SessionInfo> {
    ctx.call(
        client(ctx)
            .await?
            .get_session(v1::GetSessionRequest { id: id.into() }),
    )
    .await?
    .session
    .context("the server sent no session")
}

/// A session's recorded events, oldest first.
pub(crate) async fn events_of(ctx: &Ctx, id: &str) -> Result<Vec<v1::SessionEvent>> {
    let req = v1::ListSessionEventsRequest { id: id.into() };
    Ok(ctx
        .call(client(ctx).await?.list_session_events(req))
        .await?
        .events)
}

/// Runs a `session` verb.
pub(crate) async fn run(ctx: &Ctx, cmd: &SessionCmd) -> Result<()> {
    match cmd {
        SessionCmd::Start(a) => start(ctx, a).await,
        SessionCmd::Stop { id, mode, decay } => stop(ctx, id, *mode, *decay).await,
        SessionCmd::List { live, robot } => list(ctx, *live, robot.as_deref()).await,
        SessionCmd::Show { id } => show(ctx, id).await,
        SessionCmd::Events { id } => events(ctx, id).await,
        SessionCmd::Watch(a) => watch::run(ctx, a).await,
        SessionCmd::Modulate {
            id,
            knobs,
            allow_clamping,
        } => modulate(ctx, id, knobs, *allow_clamping).await,
        SessionCmd::Perturb(a) => perturb(ctx, a).await,
        SessionCmd::Replay(a) => replay::run(ctx, a).await,
    }
}

/// Every page of the sessions, newest first.
async fn list(ctx: &Ctx, live_only: bool, robot: Option<&str>) -> Result<()> {
    let c = client(ctx).await?;
    let all = all_pages(|page_token, page_size| {
        let mut c = c.clone();
        let req = v1::ListSessionsRequest {
            live_only,
            robot: robot.unwrap_or_default().to_owned(),
            page_size,
            page_token,
        };
        async move {
            let page = ctx.call(c.list_sessions(req)).await?;
            Ok((page.sessions, page.next_page_token))
        }
    })
    .await?;
    print_list(ctx.json, &all);
    Ok(())
}

/// `--map DOF=JOINT` values as the wire's mapping.
pub(crate) fn parse_mapping(mapping: &[String]) -> Result<Vec<v1::DofMapping>> {
    mapping
        .iter()
        .map(|m| {
            let (dof, joint) = m
                .split_once('=')
                .with_context(|| format!("--map `{m}`: expected DOF=JOINT"))?;
            Ok(v1::DofMapping {
                dof: dof.into(),
                joint: joint.into(),
            })
        })
        .collect()
}

fn start_request(a: &StartArgs) -> Result<v1::StartSessionRequest> {
    let mapping = parse_mapping(&a.mapping)?;
    // One --midpoint value is repeated for the mapped DOFs (the server's
    // rule for a single value is the lead's to settle; see issue 8).
    let dofs = if a.knobs.midpoint.len() == 1 {
        mapping.len().max(1)
    } else {
        a.knobs.midpoint.len()
    };
    let keepalive_s = if a.attached {
        if !(a.keepalive.is_finite() && a.keepalive > 0.0) {
            bail!(
                "--keepalive must be a positive number of seconds (the daemon accepts 0.05 to 10)"
            );
        }
        a.keepalive
    } else {
        0.0
    };
    Ok(v1::StartSessionRequest {
        robot: a.robot.clone(),
        pattern: Some(parse_ref(&a.pattern)?),
        mapping,
        tick_hz: a.tick_hz,
        soft_start_s: Some(a.soft_start),
        modulation: Some(a.knobs.wire(dofs)),
        take_over: a.take_over,
        keepalive_s,
        record: a.record,
        pace_early: a.pace_early,
    })
}

async fn start(ctx: &Ctx, a: &StartArgs) -> Result<()> {
    let req = start_request(a)?;
    let s = ctx
        .call(client(ctx).await?.start_session(req))
        .await?
        .session
        .context("no session")?;
    print_one(ctx.json, "", &s);
    if a.attached {
        return attached::keep_alive(ctx, &s, a.keepalive).await;
    }
    Ok(())
}

/// `--mode` on the wire.
pub(crate) fn stop_mode(mode: StopArg) -> v1::StopMode {
    match mode {
        StopArg::Hold => v1::StopMode::Hold,
        StopArg::EndOfCycle => v1::StopMode::EndOfCycle,
        StopArg::Decay => v1::StopMode::Decay,
    }
}

/// Stops a session; returns it as the daemon answered.
pub(crate) async fn stop_session(
    ctx: &Ctx,
    id: &str,
    mode: StopArg,
    decay: f64,
) -> Result<v1::SessionInfo> {
    let req = v1::StopSessionRequest {
        id: id.into(),
        mode: stop_mode(mode) as i32,
        decay_s: decay,
    };
    ctx.call(client(ctx).await?.stop_session(req))
        .await?
        .session
        .context("no session")
}

async fn stop(ctx: &Ctx, id: &str, mode: StopArg, decay: f64) -> Result<()> {
    let s = stop_session(ctx, id, mode, decay).await?;
    print_one(ctx.json, "", &s);
    Ok(())
}

async fn show(ctx: &Ctx, id: &str) -> Result<()> {
    let s = get_info(ctx, id).await?;
    print_one(ctx.json, "", &s);
    if ctx.json {
        return Ok(());
    }
    let p = s.parameters.clone().unwrap_or_default();
    out!(
        "parameters: E0 {}  frequency {} Hz  α_u {}  α_y {} 1/s",
        num(p.e0),
        num(p.frequency_hz),
        num(p.alpha_u),
        num(p.alpha_y)
    );
    for ((d, j), m) in s.dof_names.iter().zip(&s.joints).zip(&p.midpoint) {
        out!("  {d} → {j}  midpoint {} rad", num(*m));
    }
    if !s.owner.is_empty() {
        out!("owner: {}", s.owner);
    }
    if !s.group.is_empty() {
        out!("group: {}", s.group);
    }
    if s.keepalive_s > 0.0 {
        out!(
            "attached: keep-alive window {} s (stops with a hold when its client goes)",
            num(s.keepalive_s)
        );
    }
    out!(
        "started: {}{}",
        local_time(s.started_unix_ms),
        if s.ended_unix_ms != 0 {
            format!("  ended: {}", local_time(s.ended_unix_ms))
        } else {
            String::new()
        }
    );
    let st = s.stats.unwrap_or_default();
    out!(
        "tracking error: max {:.4} rad, rms {:.4} rad; stale ticks {}; paced ticks {}; SCHED_FIFO {}; cpu {}",
        st.tracking_error_max_rad,
        st.tracking_error_rms_rad,
        st.stale_ticks,
        st.paced_ticks,
        st.realtime,
        st.cpu
            .map_or_else(|| "not pinned".to_owned(), |c| c.to_string())
    );
    Ok(())
}

async fn events(ctx: &Ctx, id: &str) -> Result<()> {
    let events = events_of(ctx, id).await?;
    let t0 = events.first().map_or(0, |e| e.unix_ms);
    for e in &events {
        if ctx.json {
            out!("{}", e.json());
        } else {
            out!(
                "{}  {:>+10.3} s  {:<15} {}",
                local_time(e.unix_ms),
                (e.unix_ms - t0) as f64 / 1000.0,
                e.kind,
                detail_text(&e.detail_json)
            );
        }
    }
    Ok(())
}

async fn modulate(ctx: &Ctx, id: &str, knobs: &Knobs, allow_clamping: bool) -> Result<()> {
    let info = get_info(ctx, id).await?;
    let req = v1::ModulateSessionRequest {
        id: id.into(),
        modulation: Some(knobs.wire(info.dof_names.len())),
        allow_clamping,
    };
    let p = ctx
        .call(client(ctx).await?.modulate_session(req))
        .await?
        .parameters
        .context("no parameters")?;
    print_one(ctx.json, "now heading to: ", &p);
    Ok(())
}

/// "now" or "in 2 s".
fn when(start_in: f64) -> String {
    if start_in <= 0.0 {
        "now".into()
    } else {
        format!("in {} s", num(start_in))
    }
}

async fn perturb(ctx: &Ctx, a: &PerturbArgs) -> Result<()> {
    if !a.duration.is_finite() || a.duration <= 0.0 {
        bail!("--duration must be > 0 seconds");
    }
    if !a.start_in.is_finite() || a.start_in < 0.0 {
        bail!("--start-in must be >= 0 seconds");
    }
    if a.push.is_some() && a.force.len() != 3 {
        bail!("--force takes x,y,z in newtons (e.g. --force 0,0,400)");
    }
    let req = v1::PerturbSessionRequest {
        id: a.id.clone(),
        joints: a.joints.clone(),
        start_in_s: a.start_in,
        duration_s: a.duration,
        push_link: a.push.clone().unwrap_or_default(),
        force_n: a.force.clone(),
        ..Default::default()
    };
    ctx.call(client(ctx).await?.perturb_session(req)).await?;
    if ctx.json {
        return Ok(());
    }
    match &a.push {
        Some(link) => out!(
            "pushing {link} with ({}) N {} for {} s",
            a.force
                .iter()
                .map(|f| num(*f))
                .collect::<Vec<_>>()
                .join(", "),
            when(a.start_in),
            num(a.duration)
        ),
        None => out!(
            "blocking {} {} for {} s",
            a.joints.join(", "),
            when(a.start_in),
            num(a.duration)
        ),
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use clap::Parser;

    use super::*;

    #[derive(Debug, Parser)]
    struct Wrap {
        #[command(flatten)]
        a: StartArgs,
    }

    #[test]
    fn pace_early_is_the_daemons_unless_asked() {
        let w = Wrap::try_parse_from(["start", "knee", "--robot", "arm"]).expect("parses");
        assert_eq!(start_request(&w.a).expect("request").pace_early, None);
        let w = Wrap::try_parse_from(["start", "knee", "--pace-early", "0"]).expect("parses");
        assert_eq!(start_request(&w.a).expect("request").pace_early, Some(0.0));
    }

    #[test]
    fn perturbations_start_now_or_in_a_while() {
        assert_eq!(when(0.0), "now");
        assert_eq!(when(2.0), "in 2 s");
        assert_eq!(when(0.30000000000000004), "in 0.3 s");
    }

    #[test]
    fn event_details_print_without_float_noise() {
        assert_eq!(
            detail_text(r#"{"e0":0.9799999999999999,"midpoint":[0.5999999999999927],"n":3}"#),
            r#"{"e0":0.98,"midpoint":[0.6],"n":3}"#
        );
        assert_eq!(detail_text("not json"), "not json");
    }

    #[test]
    fn parameters_print_without_float_noise() {
        let p = v1::Parameters {
            e0: 0.5,
            frequency_hz: 1.5000000000000002,
            midpoint: vec![0.5999999999999927, -0.1],
            alpha_u: 0.0,
            alpha_y: 50.0,
        };
        assert_eq!(
            p.row(),
            "E0 0.5  frequency 1.5 Hz  midpoint [0.6, -0.1] rad  α_u 0  α_y 50 1/s"
        );
        assert_eq!(p.json()["midpoint"][0], 0.6);
    }
}
