//! `motionctl session ...`: real-time sessions on the daemon.

use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand, ValueEnum};
use motion_proto::v1;
use motion_proto::v1::session_service_client::SessionServiceClient;
use tokio_stream::StreamExt;
use tonic::transport::Channel;

use crate::offline::write_new;
use crate::plot::{Panel, Series, render};
use crate::remote::{Remote, status};

/// Stop mode flag.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub(crate) enum StopArg {
    /// Decelerate to a hold now.
    Hold,
    /// Finish the current cycle, then hold.
    EndOfCycle,
    /// Shrink the amplitude to the midpoint over --decay seconds.
    Decay,
}

/// User-level modulation knobs.
#[derive(Debug, Clone, Args)]
pub(crate) struct Knobs {
    /// Amplitude factor on y − y_m.
    #[arg(long)]
    pub(crate) amplitude_scale: Option<f64>,
    /// Absolute frequency, Hz.
    #[arg(long, conflicts_with = "frequency_scale")]
    pub(crate) frequency: Option<f64>,
    /// Factor on the fitted frequency.
    #[arg(long)]
    pub(crate) frequency_scale: Option<f64>,
    /// Midpoint offset per DOF (one value for all, or one per DOF), rad.
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    pub(crate) midpoint: Vec<f64>,
    /// Phase coupling gain α_u.
    #[arg(long)]
    pub(crate) alpha_u: Option<f64>,
    /// Position coupling gain α_y, 1/s.
    #[arg(long)]
    pub(crate) alpha_y: Option<f64>,
    /// Transition time, seconds.
    #[arg(long, default_value_t = 0.5)]
    pub(crate) ramp: f64,
}

impl Knobs {
    fn wire(&self, dofs: usize) -> v1::Modulation {
        let midpoint_offset = match self.midpoint.len() {
            1 => vec![self.midpoint[0]; dofs],
            _ => self.midpoint.clone(),
        };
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
    /// Start playing a pattern (`NAME` or `NAME@V`) on a robot.
    Start {
        /// Pattern.
        pattern: String,
        /// Robot.
        #[arg(long, default_value = "sim")]
        robot: String,
        /// DOF=JOINT pairs; default: DOFs drive the joints of the same name.
        #[arg(long = "map", value_name = "DOF=JOINT")]
        mapping: Vec<String>,
        /// Tick rate, Hz.
        #[arg(long, default_value_t = 1000.0)]
        tick_hz: f64,
        /// Soft-start time, seconds.
        #[arg(long, default_value_t = 1.0)]
        soft_start: f64,
        #[command(flatten)]
        knobs: Knobs,
    },
    /// Stop a session smoothly.
    Stop {
        /// Session id.
        id: String,
        /// How.
        #[arg(long, value_enum, default_value = "hold")]
        mode: StopArg,
        /// Decay time for `--mode decay`, seconds.
        #[arg(long, default_value_t = 1.0)]
        decay: f64,
    },
    /// List sessions.
    List,
    /// Show a session's state, parameters and tick statistics.
    Show {
        /// Session id.
        id: String,
    },
    /// A session's recorded events (also of earlier daemon runs).
    Events {
        /// Session id.
        id: String,
    },
    /// Watch a session live; optionally record a CSV.
    Watch {
        /// Session id.
        id: String,
        /// Samples per second.
        #[arg(long, default_value_t = 10.0)]
        rate: f64,
        /// Stop after this many seconds (default: until the session ends).
        #[arg(long)]
        duration: Option<f64>,
        /// Write `t,phase,energy,<setpoints...>` to this CSV.
        #[arg(short, long)]
        output: Option<PathBuf>,
        /// Write an SVG plot: the phase, and per joint the setpoint against
        /// the measured position, with holds shaded.
        #[arg(long)]
        plot: Option<PathBuf>,
    },
    /// Modulate amplitude, frequency, midpoint or gains.
    Modulate {
        /// Session id.
        id: String,
        #[command(flatten)]
        knobs: Knobs,
        /// Allow a limit cycle beyond joint limits (setpoints are clamped).
        #[arg(long)]
        allow_clamping: bool,
    },
    /// Perturb a simulated robot: block joints for a time window (paper
    /// Fig 3), or push a link with a force.
    Perturb {
        /// Session id.
        id: String,
        /// Joints to block (repeatable).
        #[arg(long = "joint", required_unless_present = "push")]
        joints: Vec<String>,
        /// Link to push instead (URDF link name, e.g. l_hand).
        #[arg(long, conflicts_with = "joints", requires = "force")]
        push: Option<String>,
        /// Force for --push: x,y,z in newtons, world frame (z up).
        #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
        force: Vec<f64>,
        /// Start, seconds from now.
        #[arg(long, default_value_t = 0.0)]
        start_in: f64,
        /// Duration, seconds.
        #[arg(long)]
        duration: f64,
    },
}

/// What `watch --plot` keeps of the stream.
struct Trace {
    t: Vec<f64>,
    phase: Vec<f64>,
    setpoint: Vec<Vec<f64>>,
    measured: Vec<Vec<f64>>,
    /// Intervals of session time spent holding, s.
    holds: Vec<(f64, f64)>,
    hold_from: Option<f64>,
}

impl Trace {
    fn new(joints: usize) -> Self {
        Self {
            t: Vec::new(),
            phase: Vec::new(),
            setpoint: vec![Vec::new(); joints],
            measured: vec![Vec::new(); joints],
            holds: Vec::new(),
            hold_from: None,
        }
    }

    fn push(&mut self, m: &v1::WatchSessionResponse) {
        self.t.push(m.t);
        self.phase.push(m.phase);
        for (j, col) in self.setpoint.iter_mut().enumerate() {
            col.push(m.setpoint.get(j).copied().unwrap_or(f64::NAN));
        }
        for (j, col) in self.measured.iter_mut().enumerate() {
            col.push(m.measured.get(j).copied().unwrap_or(f64::NAN));
        }
        let holding = m.state == v1::SessionState::Holding as i32;
        match (holding, self.hold_from) {
            (true, None) => self.hold_from = Some(m.t),
            (false, Some(from)) => {
                self.holds.push((from, m.t));
                self.hold_from = None;
            }
            _ => {}
        }
    }

    fn render(&self, title: &str, joints: &[String]) -> String {
        let mut holds = self.holds.clone();
        if let (Some(from), Some(&last)) = (self.hold_from, self.t.last()) {
            holds.push((from, last));
        }
        let mut phase = Panel::new("phase (shaded: holding)", "t [s]", "phase [rad]")
            .with(Series::new("", self.t.clone(), self.phase.clone()));
        phase.spans = holds.clone();
        let mut panels = vec![phase];
        for (j, name) in joints.iter().enumerate() {
            let mut p = Panel::new(name.as_str(), "t [s]", "[rad]")
                .with(
                    Series::new("setpoint", self.t.clone(), self.setpoint[j].clone())
                        .color("#d62728"),
                )
                .with(
                    Series::new("measured", self.t.clone(), self.measured[j].clone())
                        .color("#444")
                        .dashed(),
                );
            p.spans = holds.clone();
            panels.push(p);
        }
        render(title, &panels, 2)
    }
}

fn state_name(s: i32) -> &'static str {
    match v1::SessionState::try_from(s) {
        Ok(v1::SessionState::Starting) => "starting",
        Ok(v1::SessionState::Running) => "running",
        Ok(v1::SessionState::Holding) => "holding",
        Ok(v1::SessionState::Stopping) => "stopping",
        Ok(v1::SessionState::Stopped) => "stopped",
        Ok(v1::SessionState::Faulted) => "faulted",
        _ => "unknown",
    }
}

fn row(s: &v1::SessionInfo) -> String {
    let st = s.stats.unwrap_or_default();
    format!(
        "{:<6} {:<9} {}@{:<3} on {:<5} {:>6.0} Hz  phase {:>5.2}  ticks {:>8}  late p99 {:>6.1} µs  missed {}  clamped {}",
        s.id,
        state_name(s.state),
        s.library,
        s.version,
        s.robot,
        s.tick_hz,
        s.phase,
        st.ticks,
        st.lateness_p99_us,
        st.missed,
        st.clamped
    )
}

fn json(s: &v1::SessionInfo) -> serde_json::Value {
    let st = s.stats.unwrap_or_default();
    let p = s.parameters.clone().unwrap_or_default();
    serde_json::json!({
        "id": s.id, "state": state_name(s.state), "robot": s.robot, "library": s.library,
        "version": s.version, "tick_hz": s.tick_hz, "phase": s.phase, "dof_names": s.dof_names,
        "joints": s.joints,
        "parameters": {"e0": p.e0, "frequency_hz": p.frequency_hz, "midpoint": p.midpoint,
                        "alpha_u": p.alpha_u, "alpha_y": p.alpha_y},
        "stats": {"ticks": st.ticks, "missed": st.missed, "clamped": st.clamped,
                  "dropped_samples": st.dropped_samples, "lateness_p50_us": st.lateness_p50_us,
                  "lateness_p99_us": st.lateness_p99_us, "lateness_max_us": st.lateness_max_us,
                  "compute_p99_us": st.compute_p99_us, "realtime": st.realtime},
    })
}

/// One session's metadata.
async fn get_info(c: &mut SessionServiceClient<Channel>, id: &str) -> Result<v1::SessionInfo> {
    c.get_session(v1::GetSessionRequest { id: id.into() })
        .await
        .map_err(status)?
        .into_inner()
        .session
        .context("the server sent no session")
}

pub(crate) async fn cmd_session(r: &Remote, cmd: &SessionCmd) -> Result<()> {
    let mut c = SessionServiceClient::new(r.channel().await?);
    let print = |s: &v1::SessionInfo| {
        if r.json {
            out!("{}", json(s));
        } else {
            out!("{}", row(s));
        }
    };
    match cmd {
        SessionCmd::Start {
            pattern,
            robot,
            mapping,
            tick_hz,
            soft_start,
            knobs,
        } => {
            let pref = crate::remote::parse_ref(pattern)?;
            let mapping = mapping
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
                .collect::<Result<Vec<_>>>()?;
            // The midpoint knob needs the DOF count; one value is broadcast server-side-free here.
            let dofs = if knobs.midpoint.len() == 1 {
                mapping.len().max(1)
            } else {
                knobs.midpoint.len()
            };
            let req = v1::StartSessionRequest {
                robot: robot.clone(),
                pattern: Some(pref),
                mapping,
                tick_hz: *tick_hz,
                soft_start_s: Some(*soft_start),
                modulation: Some(knobs.wire(dofs)),
                ..Default::default()
            };
            let s = c
                .start_session(req)
                .await
                .map_err(status)?
                .into_inner()
                .session
                .context("no session")?;
            print(&s);
        }
        SessionCmd::Stop { id, mode, decay } => {
            let mode = match mode {
                StopArg::Hold => v1::StopMode::Hold,
                StopArg::EndOfCycle => v1::StopMode::EndOfCycle,
                StopArg::Decay => v1::StopMode::Decay,
            };
            let s = c
                .stop_session(v1::StopSessionRequest {
                    id: id.clone(),
                    mode: mode as i32,
                    decay_s: *decay,
                })
                .await
                .map_err(status)?
                .into_inner()
                .session
                .context("no session")?;
            print(&s);
        }
        SessionCmd::List => {
            let list = c
                .list_sessions(v1::ListSessionsRequest::default())
                .await
                .map_err(status)?
                .into_inner();
            if r.json {
                out!(
                    "{}",
                    serde_json::Value::Array(list.sessions.iter().map(json).collect())
                );
            } else {
                for s in &list.sessions {
                    out!("{}", row(s));
                }
            }
        }
        SessionCmd::Show { id } => {
            let s = get_info(&mut c, id).await?;
            print(&s);
            if !r.json {
                let p = s.parameters.unwrap_or_default();
                out!(
                    "parameters: E0 {:.4}  frequency {:.4} Hz  α_u {}  α_y {}",
                    p.e0,
                    p.frequency_hz,
                    p.alpha_u,
                    p.alpha_y
                );
                for ((d, j), m) in s.dof_names.iter().zip(&s.joints).zip(&p.midpoint) {
                    out!("  {d} → {j}  midpoint {m:.4} rad");
                }
                let st = s.stats.unwrap_or_default();
                out!(
                    "tracking error: max {:.4} rad, rms {:.4} rad; stale ticks {}; SCHED_FIFO {}; cpu {}",
                    st.tracking_error_max_rad,
                    st.tracking_error_rms_rad,
                    st.stale_ticks,
                    st.realtime,
                    st.cpu
                        .map_or_else(|| "not pinned".to_owned(), |c| c.to_string())
                );
            }
        }
        SessionCmd::Events { id } => {
            let events = c
                .list_session_events(v1::ListSessionEventsRequest { id: id.clone() })
                .await
                .map_err(status)?
                .into_inner()
                .events;
            for e in &events {
                if r.json {
                    let detail: serde_json::Value =
                        serde_json::from_str(&e.detail_json).unwrap_or(serde_json::Value::Null);
                    out!(
                        "{}",
                        serde_json::json!({"unix_ms": e.unix_ms, "kind": e.kind, "detail": detail})
                    );
                } else {
                    out!("{:>15}  {:<15} {}", e.unix_ms, e.kind, e.detail_json);
                }
            }
        }
        SessionCmd::Watch {
            id,
            rate,
            duration,
            output,
            plot,
        } => {
            let info = get_info(&mut c, id).await?;
            let mut trace = Trace::new(info.joints.len());
            let mut stream = c
                .watch_session(v1::WatchSessionRequest {
                    id: id.clone(),
                    rate_hz: *rate,
                })
                .await
                .map_err(status)?
                .into_inner();
            let mut csv = format!("t,phase,energy,{}\n", info.joints.join(","));
            let start = tokio::time::Instant::now();
            while let Some(m) = stream.next().await {
                let m = m.map_err(status)?;
                let _ = write!(csv, "{:.6},{:.6},{:.6}", m.t, m.phase, m.energy);
                for v in &m.setpoint {
                    let _ = write!(csv, ",{v:.6}");
                }
                csv.push('\n');
                if plot.is_some() {
                    trace.push(&m);
                }
                if r.json {
                    let events: Vec<_> = m.events.iter().map(|e| serde_json::json!({"unix_ms": e.unix_ms, "kind": e.kind, "detail": serde_json::from_str::<serde_json::Value>(&e.detail_json).unwrap_or(serde_json::Value::Null)})).collect();
                    let params = m.parameters.as_ref().map(|p| serde_json::json!({"e0": p.e0, "frequency_hz": p.frequency_hz, "midpoint": p.midpoint, "alpha_u": p.alpha_u, "alpha_y": p.alpha_y}));
                    out!(
                        "{}",
                        serde_json::json!({"t": m.t, "phase": m.phase, "state": state_name(m.state), "setpoint": m.setpoint, "lost": m.lost, "parameters": params, "events": events})
                    );
                } else if output.is_none() && plot.is_none() {
                    for e in &m.events {
                        out!("event {:<15} {}", e.kind, e.detail_json);
                    }
                    let sp: Vec<String> = m.setpoint.iter().map(|v| format!("{v:+.3}")).collect();
                    let hz = m.parameters.as_ref().map_or(f64::NAN, |p| p.frequency_hz);
                    out!(
                        "t {:>8.3} s  {:<9} phase {:>5.2}  {:>6.3} Hz  setpoints [{}]",
                        m.t,
                        state_name(m.state),
                        m.phase,
                        hz,
                        sp.join(" ")
                    );
                }
                if duration.is_some_and(|d| start.elapsed().as_secs_f64() >= d) {
                    break;
                }
            }
            if let Some(path) = output {
                write_new(path, &csv)?;
                if !r.json {
                    out!(
                        "written to {} (plot it with `motionctl plot rollout`)",
                        path.display()
                    );
                }
            }
            if let Some(path) = plot {
                let title = format!(
                    "session {id}: {}@{} on {}",
                    info.library, info.version, info.robot
                );
                write_new(path, &trace.render(&title, &info.joints))?;
                if !r.json {
                    out!("plot written to {}", path.display());
                }
            }
        }
        SessionCmd::Modulate {
            id,
            knobs,
            allow_clamping,
        } => {
            let info = get_info(&mut c, id).await?;
            let req = v1::ModulateSessionRequest {
                id: id.clone(),
                modulation: Some(knobs.wire(info.dof_names.len())),
                allow_clamping: *allow_clamping,
            };
            let p = c
                .modulate_session(req)
                .await
                .map_err(status)?
                .into_inner()
                .parameters
                .context("no parameters")?;
            if r.json {
                out!(
                    "{}",
                    serde_json::json!({"e0": p.e0, "frequency_hz": p.frequency_hz, "midpoint": p.midpoint, "alpha_u": p.alpha_u, "alpha_y": p.alpha_y})
                );
            } else {
                out!(
                    "now heading to: E0 {:.4}  frequency {:.4} Hz  midpoint {:?}  α_u {}  α_y {}",
                    p.e0,
                    p.frequency_hz,
                    p.midpoint,
                    p.alpha_u,
                    p.alpha_y
                );
            }
        }
        SessionCmd::Perturb {
            id,
            joints,
            push,
            force,
            start_in,
            duration,
        } => {
            if !duration.is_finite() || *duration <= 0.0 {
                bail!("--duration must be > 0 seconds");
            }
            if push.is_some() && force.len() != 3 {
                bail!("--force takes x,y,z in newtons (e.g. --force 0,0,400)");
            }
            c.perturb_session(v1::PerturbSessionRequest {
                id: id.clone(),
                joints: joints.clone(),
                start_in_s: *start_in,
                duration_s: *duration,
                push_link: push.clone().unwrap_or_default(),
                force_n: force.clone(),
                ..Default::default()
            })
            .await
            .map_err(status)?;
            if !r.json {
                match push {
                    Some(link) => out!(
                        "pushing {link} with ({}) N in {start_in} s for {duration} s",
                        force
                            .iter()
                            .map(|f| format!("{f}"))
                            .collect::<Vec<_>>()
                            .join(", ")
                    ),
                    None => out!(
                        "blocking {} in {start_in} s for {duration} s",
                        joints.join(", ")
                    ),
                }
            }
        }
    }
    Ok(())
}
