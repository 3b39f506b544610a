//! `motionctl session watch`: a session's samples live, as text lines,
//! JSON lines, a CSV of setpoints and measured positions, and an SVG plot
//! with holds and perturbations shaded.
//!
//! Perturbations are located in session time from their events: an event
//! carries the wall-clock time of the request (ms) and its `start_in_s`
//! and `duration_s`; a sample carries its session time `t` and its tick's
//! wall-clock time, which gives the offset between the two clocks. The
//! session's events recorded before the watch began are read first, so a
//! block requested with `perturb --start-in` just before `watch` is
//! shaded too.

use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use motion_proto::v1;
use tokio_stream::StreamExt;

use super::{client, events_of, get_info, state_name};
use crate::offline::write_new;
use crate::output::View;
use crate::plot::{Panel, Series, Span, render};
use crate::remote::Ctx;

/// Shade of a hold (the session paused: measurements stopped).
const HOLD_COLOR: &str = "#7f7f7f";
/// Shade of a joint block (`perturb --joint`).
const BLOCK_COLOR: &str = "#ff7f0e";
/// Shade of a push (`perturb --push`).
const PUSH_COLOR: &str = "#1f77b4";

/// `motionctl session watch`.
#[derive(Debug, Args)]
pub(crate) struct WatchArgs {
    /// The session's id (e.g. s1).
    id: String,
    /// Samples per second asked of the daemon, Hz (at most 250).
    #[arg(long, value_name = "HZ", default_value_t = 10.0)]
    rate: f64,
    /// Stop after this many seconds [default: until the session ends]
    #[arg(long, value_name = "SECONDS")]
    duration: Option<f64>,
    /// Write a CSV: `t,phase,energy`, then one column per joint with its
    /// setpoint (`<joint>`, rad) and one with its measured position
    /// (`<joint>_measured`, rad); `motionctl plot rollout` plots it.
    #[arg(short, long, value_name = "FILE")]
    output: Option<PathBuf>,
    /// Write an SVG plot: the phase, and per joint the setpoint against the
    /// measured position; holds and perturbations shaded, each in its own
    /// colour, with a legend.
    #[arg(long, value_name = "FILE")]
    plot: Option<PathBuf>,
}

/// A perturbation window in session time, s.
#[derive(Debug, Clone, PartialEq)]
struct Window {
    from: f64,
    to: f64,
    /// Blocked joints; empty for a push.
    joints: Vec<String>,
    /// Pushed link; empty for a block.
    link: String,
}

/// What `watch` keeps of the stream for the CSV and the plot.
struct Trace {
    joints: Vec<String>,
    t: Vec<f64>,
    phase: Vec<f64>,
    setpoint: Vec<Vec<f64>>,
    measured: Vec<Vec<f64>>,
    /// Intervals of session time spent holding, s.
    holds: Vec<(f64, f64)>,
    hold_from: Option<f64>,
    /// Wall clock minus session time, ms (from the first sample).
    offset_ms: Option<f64>,
    /// `perturbed` events, seen before or during the watch.
    perturbations: Vec<v1::SessionEvent>,
}

impl Trace {
    fn new(joints: &[String], earlier: Vec<v1::SessionEvent>) -> Self {
        Self {
            joints: joints.to_vec(),
            t: Vec::new(),
            phase: Vec::new(),
            setpoint: vec![Vec::new(); joints.len()],
            measured: vec![Vec::new(); joints.len()],
            holds: Vec::new(),
            hold_from: None,
            offset_ms: None,
            perturbations: earlier
                .into_iter()
                .filter(|e| e.kind == "perturbed")
                .collect(),
        }
    }

    fn push(&mut self, m: &v1::WatchSessionResponse) {
        if self.offset_ms.is_none() && m.tick_unix_ns != 0 {
            self.offset_ms = Some(m.tick_unix_ns as f64 / 1e6 - m.t * 1e3);
        }
        self.t.push(m.t);
        self.phase.push(m.phase);
        for (j, col) in self.setpoint.iter_mut().enumerate() {
            col.push(m.setpoint.get(j).copied().unwrap_or(f64::NAN));
        }
        for (j, col) in self.measured.iter_mut().enumerate() {
            col.push(m.measured.get(j).copied().unwrap_or(f64::NAN));
        }
        for e in &m.events {
            if e.kind == "perturbed" && !self.perturbations.contains(e) {
                self.perturbations.push(e.clone());
            }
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

    /// Holds, the last one closed at the last sample.
    fn holds(&self) -> Vec<(f64, f64)> {
        let mut holds = self.holds.clone();
        if let (Some(from), Some(&last)) = (self.hold_from, self.t.last()) {
            holds.push((from, last));
        }
        holds
    }

    /// The perturbation windows in session time.
    fn windows(&self) -> Vec<Window> {
        let Some(offset) = self.offset_ms else {
            return Vec::new();
        };
        self.perturbations
            .iter()
            .filter_map(|e| {
                let d: serde_json::Value = serde_json::from_str(&e.detail_json).ok()?;
                let start_in = d["start_in_s"].as_f64().unwrap_or(0.0);
                let duration = d["duration_s"].as_f64()?;
                let from = (e.unix_ms as f64 - offset) / 1e3 + start_in;
                let joints = d["block_joints"]
                    .as_array()
                    .map(|a| {
                        a.iter()
                            .filter_map(|j| j.as_str().map(str::to_owned))
                            .collect()
                    })
                    .unwrap_or_default();
                let link = d["push_link"].as_str().unwrap_or_default().to_owned();
                Some(Window {
                    from,
                    to: from + duration,
                    joints,
                    link,
                })
            })
            .collect()
    }

    /// The CSV: `t,phase,energy,<joints...>,<joints>_measured...`.
    fn csv(&self, energy: &[f64]) -> String {
        let mut out = String::from("t,phase,energy");
        for j in &self.joints {
            let _ = write!(out, ",{j}");
        }
        for j in &self.joints {
            let _ = write!(out, ",{j}_measured");
        }
        out.push('\n');
        for i in 0..self.t.len() {
            let _ = write!(
                out,
                "{:.6},{:.6},{:.6}",
                self.t[i],
                self.phase[i],
                energy.get(i).copied().unwrap_or(f64::NAN)
            );
            for col in self.setpoint.iter().chain(&self.measured) {
                let _ = write!(out, ",{:.6}", col[i]);
            }
            out.push('\n');
        }
        out
    }

    /// Shaded spans of one panel: holds, then the perturbations that
    /// concern it (`joint` None: the phase panel, every perturbation).
    fn spans(&self, joint: Option<&str>) -> Vec<Span> {
        let mut spans: Vec<Span> = self
            .holds()
            .into_iter()
            .map(|(a, b)| Span::labelled(a, b, "holding", HOLD_COLOR))
            .collect();
        let (first, last) = match (self.t.first(), self.t.last()) {
            (Some(a), Some(b)) => (*a, *b),
            _ => return spans,
        };
        for w in self.windows() {
            // Only what the plot shows gets shaded (and a legend entry).
            if w.to < first || w.from > last {
                continue;
            }
            if w.link.is_empty() {
                if joint.is_none_or(|j| w.joints.iter().any(|b| b == j)) {
                    let label = match joint {
                        Some(_) => "blocked".to_owned(),
                        None => format!("blocked: {}", w.joints.join(", ")),
                    };
                    spans.push(Span::labelled(w.from, w.to, label, BLOCK_COLOR));
                }
            } else {
                spans.push(Span::labelled(
                    w.from,
                    w.to,
                    format!("pushed: {}", w.link),
                    PUSH_COLOR,
                ));
            }
        }
        spans
    }

    fn render(&self, title: &str) -> String {
        let mut phase = Panel::new("phase", "t [s]", "phase [rad]").with(Series::new(
            "",
            self.t.clone(),
            self.phase.clone(),
        ));
        phase.spans = self.spans(None);
        let mut panels = vec![phase];
        for (j, name) in self.joints.iter().enumerate() {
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
            p.spans = self.spans(Some(name));
            panels.push(p);
        }
        render(title, &panels, 2)
    }
}

/// One sample as a JSON line.
fn sample_json(m: &v1::WatchSessionResponse) -> serde_json::Value {
    serde_json::json!({
        "t": m.t, "tick": m.tick, "phase": m.phase, "energy": m.energy,
        "state": state_name(m.state), "setpoint": m.setpoint, "measured": m.measured,
        "lost": m.lost, "tick_unix_ns": m.tick_unix_ns,
        "parameters": m.parameters.as_ref().map(View::json),
        "events": m.events.iter().map(View::json).collect::<Vec<_>>(),
    })
}

/// One sample as a text line, after its events.
fn print_sample(m: &v1::WatchSessionResponse) {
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

/// Runs `session watch`.
pub(super) async fn run(ctx: &Ctx, a: &WatchArgs) -> Result<()> {
    let info = get_info(ctx, &a.id).await?;
    let earlier = if a.plot.is_some() {
        events_of(ctx, &a.id).await?
    } else {
        Vec::new()
    };
    let mut trace = Trace::new(&info.joints, earlier);
    let mut energy = Vec::new();
    let req = v1::WatchSessionRequest {
        id: a.id.clone(),
        rate_hz: a.rate,
    };
    let mut stream = ctx.call(client(ctx).await?.watch_session(req)).await?;
    let recording = a.output.is_some() || a.plot.is_some();
    let start = tokio::time::Instant::now();
    while let Some(m) = stream.next().await {
        let m = m.map_err(|e| ctx.status(e))?;
        if recording {
            trace.push(&m);
            energy.push(m.energy);
        }
        if ctx.json {
            out!("{}", sample_json(&m));
        } else if !recording {
            print_sample(&m);
        }
        if a.duration
            .is_some_and(|d| start.elapsed().as_secs_f64() >= d)
        {
            break;
        }
    }
    if let Some(path) = &a.output {
        write_new(path, &trace.csv(&energy))?;
        if !ctx.json {
            out!(
                "written to {} (plot it with `motionctl plot rollout`)",
                path.display()
            );
        }
    }
    if let Some(path) = &a.plot {
        let title = format!(
            "session {}: {}@{} on {}",
            a.id, info.library, info.version, info.robot
        );
        write_new(path, &trace.render(&title))?;
        if !ctx.json {
            out!("plot written to {}", path.display());
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(
        t: f64,
        state: v1::SessionState,
        events: Vec<v1::SessionEvent>,
    ) -> v1::WatchSessionResponse {
        v1::WatchSessionResponse {
            t,
            phase: t,
            state: state as i32,
            setpoint: vec![0.1, 0.2],
            measured: vec![0.3],
            // The session started at 1,000,000 ms on the wall clock.
            tick_unix_ns: ((1_000_000.0 + t * 1e3) * 1e6) as i64,
            events,
            ..Default::default()
        }
    }

    fn block(unix_ms: i64, start_in: f64, joint: &str) -> v1::SessionEvent {
        v1::SessionEvent {
            unix_ms,
            kind: "perturbed".into(),
            detail_json: format!(
                r#"{{"block_joints":["{joint}"],"start_in_s":{start_in},"duration_s":1.5}}"#
            ),
        }
    }

    #[test]
    fn blocks_requested_before_or_during_the_watch_land_in_session_time() {
        let joints = ["a".to_owned(), "b".to_owned()];
        // Requested at session time 1.0 s to start 0.5 s later.
        let mut tr = Trace::new(&joints, vec![block(1_001_000, 0.5, "a")]);
        tr.push(&sample(2.0, v1::SessionState::Running, vec![]));
        // Requested at 2.5 s, at once; seen with the sample at 3.0 s.
        tr.push(&sample(
            3.0,
            v1::SessionState::Holding,
            vec![block(1_002_500, 0.0, "b")],
        ));
        tr.push(&sample(3.5, v1::SessionState::Running, vec![]));
        let w = tr.windows();
        assert_eq!(w.len(), 2, "{w:?}");
        assert!((w[0].from - 1.5).abs() < 1e-6 && (w[0].to - 3.0).abs() < 1e-6);
        assert!((w[1].from - 2.5).abs() < 1e-6, "{w:?}");
        // The phase panel shows the hold and both blocks; a joint panel
        // only its own block.
        let labels = |s: Vec<Span>| s.into_iter().map(|s| s.label).collect::<Vec<_>>();
        assert_eq!(
            labels(tr.spans(None)),
            ["holding", "blocked: a", "blocked: b"]
        );
        assert_eq!(labels(tr.spans(Some("a"))), ["holding", "blocked"]);
        let svg = tr.render("t");
        assert!(
            svg.contains(BLOCK_COLOR) && svg.contains(HOLD_COLOR),
            "{svg}"
        );
    }

    #[test]
    fn the_csv_has_setpoints_then_measured_positions() {
        let joints = ["a".to_owned(), "b".to_owned()];
        let mut tr = Trace::new(&joints, vec![]);
        tr.push(&sample(0.5, v1::SessionState::Running, vec![]));
        let csv = tr.csv(&[0.25]);
        let mut lines = csv.lines();
        assert_eq!(
            lines.next(),
            Some("t,phase,energy,a,b,a_measured,b_measured")
        );
        assert_eq!(
            lines.next(),
            Some("0.500000,0.500000,0.250000,0.100000,0.200000,0.300000,NaN")
        );
    }
}
