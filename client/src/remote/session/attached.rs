//! The foreground of `motionctl session start --attached`: a dead-man
//! switch. The client opens `SessionService.KeepSessionAlive` and sends a
//! beat (the session id) four times per keep-alive window; the daemon
//! answers each with the session's state, which is printed when it changes
//! and every [`STATUS_EVERY`]. Ctrl-C (or SIGTERM) stops the session with
//! a hold and exits 0. If this process dies (even by SIGKILL) its stream
//! ends and the daemon stops the session at once; if its beats stop
//! reaching the daemon (a network gone), the daemon stops it when the
//! window runs out. Either way the robot does not keep moving for an
//! operator who is not there.

use std::time::Duration;

use anyhow::{Result, bail};
use motion_proto::v1;
use tokio::time::Instant;
use tokio_stream::StreamExt;
use tokio_stream::wrappers::ReceiverStream;

use super::{StopArg, client, events_of, state_name, stop_session};
use crate::output::{View, num};
use crate::remote::{Ctx, interrupted};

/// How often the state line is printed while nothing changes: 5 s.
const STATUS_EVERY: Duration = Duration::from_secs(5);

/// Beats sent per keep-alive window: 4, so three may be lost or late
/// before the daemon gives up on the client.
const BEATS_PER_WINDOW: f64 = 4.0;

/// How long without any answer before the client gives up: 5 s plus two
/// windows (the daemon has stopped the session by then by itself).
fn answer_timeout(keepalive_s: f64) -> Duration {
    Duration::from_secs_f64(5.0 + 2.0 * keepalive_s)
}

/// The interval between beats for a window of `keepalive_s` seconds.
pub(super) fn beat_every(keepalive_s: f64) -> Duration {
    Duration::from_secs_f64(keepalive_s / BEATS_PER_WINDOW)
}

/// One state line: `s3 running  phase 1.23 rad  (attached, window 0.5 s:
/// Ctrl-C stops it)`, or its JSON.
fn state_line(json: bool, id: &str, a: &v1::KeepSessionAliveResponse, window: f64) -> String {
    if json {
        serde_json::json!({"id": id, "state": state_name(a.state), "phase": a.phase}).to_string()
    } else {
        format!(
            "{id} {}  phase {:.2} rad  (attached, window {} s: Ctrl-C stops it)",
            state_name(a.state),
            a.phase,
            num(window)
        )
    }
}

/// Whether a state is an end (no more beats needed).
fn ended(state: i32) -> bool {
    [
        v1::SessionState::Stopped,
        v1::SessionState::Faulted,
        v1::SessionState::Aborted,
    ]
    .iter()
    .any(|s| *s as i32 == state)
}

/// Keeps `session` alive until Ctrl-C (stops it with a hold, `Ok`), the
/// session's end (`Ok` when it stopped, an error when it faulted or was
/// taken over), or a broken stream (an error; the daemon stops the
/// session by itself).
pub(super) async fn keep_alive(ctx: &Ctx, session: &v1::SessionInfo, window: f64) -> Result<()> {
    let id = session.id.clone();
    let (tx, rx) = tokio::sync::mpsc::channel(4);
    let beat_id = id.clone();
    let every = beat_every(window);
    let beats = tokio::spawn(async move {
        let mut tick = tokio::time::interval(every);
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        loop {
            tick.tick().await;
            let beat = v1::KeepSessionAliveRequest {
                id: beat_id.clone(),
            };
            if tx.send(beat).await.is_err() {
                return;
            }
        }
    });
    let result = run(ctx, &id, window, ReceiverStream::new(rx)).await;
    beats.abort();
    result
}

async fn run(
    ctx: &Ctx,
    id: &str,
    window: f64,
    beats: ReceiverStream<v1::KeepSessionAliveRequest>,
) -> Result<()> {
    let stop = interrupted();
    tokio::pin!(stop);
    let mut c = client(ctx).await?;
    let opened = tokio::select! {
        r = c.keep_session_alive(beats) => r,
        () = &mut stop => return stop_now(ctx, id).await,
    };
    let mut answers = match opened {
        Ok(r) => r.into_inner(),
        Err(status) => {
            // Without a keep-alive the daemon would stop the session after
            // its first-beat wait; stop it now and say why.
            let why = ctx.status(status);
            let _ = stop_session(ctx, id, StopArg::Hold, 1.0).await;
            return Err(why.context(format!(
                "cannot keep session {id} alive (it was stopped with a hold)"
            )));
        }
    };
    let timeout = answer_timeout(window);
    let mut last_answer = Instant::now();
    let mut last_line: Option<(i32, Instant)> = None;
    loop {
        let answer = tokio::select! {
            m = answers.next() => m,
            () = &mut stop => return stop_now(ctx, id).await,
            () = tokio::time::sleep_until(last_answer + timeout) => {
                bail!(
                    "no answer from the daemon for {} s: it stops session {id} by itself within its {} s window",
                    num(timeout.as_secs_f64()),
                    num(window)
                );
            }
        };
        let a = match answer {
            Some(Ok(a)) => a,
            Some(Err(status)) => {
                return Err(ctx
                    .status(status)
                    .context(format!("keep-alive of session {id}")));
            }
            None => bail!(
                "the daemon ended the keep-alive of session {id}; it stops the session by itself"
            ),
        };
        last_answer = Instant::now();
        let due = match last_line {
            None => true,
            Some((state, at)) => state != a.state || at.elapsed() >= STATUS_EVERY,
        };
        if due {
            out!("{}", state_line(ctx.json, id, &a, window));
            last_line = Some((a.state, Instant::now()));
        }
        if ended(a.state) {
            return ended_by_itself(ctx, id, a.state).await;
        }
    }
}

/// Ctrl-C: stop with a hold, print the answer, exit 0.
async fn stop_now(ctx: &Ctx, id: &str) -> Result<()> {
    let s = stop_session(ctx, id, StopArg::Hold, 1.0).await?;
    if ctx.json {
        out!("{}", s.json());
    } else {
        out!("interrupted: stopping {id} with a hold");
        out!("{}", s.row());
    }
    Ok(())
}

/// The session ended without this client: say how (a take-over names who).
async fn ended_by_itself(ctx: &Ctx, id: &str, state: i32) -> Result<()> {
    let events = events_of(ctx, id).await.unwrap_or_default();
    if let Some(e) = events.iter().rev().find(|e| e.kind == "taken_over") {
        let by = serde_json::from_str::<serde_json::Value>(&e.detail_json)
            .ok()
            .and_then(|v| v["by"].as_str().map(str::to_owned))
            .unwrap_or_else(|| "another client".to_owned());
        bail!("session {id} was taken over by `{by}` and stopped with a hold");
    }
    if state == v1::SessionState::Stopped as i32 {
        if !ctx.json {
            out!("session {id} stopped");
        }
        return Ok(());
    }
    bail!("session {id} ended: {}", state_name(state));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn beats_come_four_times_per_window() {
        assert_eq!(beat_every(0.5), Duration::from_millis(125));
        assert_eq!(beat_every(10.0), Duration::from_millis(2500));
        assert!(answer_timeout(0.5) > Duration::from_secs(5));
    }

    #[test]
    fn state_lines_say_how_to_stop() {
        let a = v1::KeepSessionAliveResponse {
            state: v1::SessionState::Running as i32,
            phase: 1.234,
        };
        let l = state_line(false, "s3", &a, 0.5);
        assert!(l.starts_with("s3 running  phase 1.23 rad"), "{l}");
        assert!(l.contains("Ctrl-C"), "{l}");
        let v: serde_json::Value =
            serde_json::from_str(&state_line(true, "s3", &a, 0.5)).expect("json");
        assert_eq!(v["state"], "running");
        assert!(ended(v1::SessionState::Stopped as i32));
        assert!(ended(v1::SessionState::Aborted as i32));
        assert!(!ended(v1::SessionState::Stopping as i32));
    }
}
