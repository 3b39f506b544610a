//! The `/metrics` listener: HTTP/1.1 on its own socket (`--metrics-listen`),
//! `GET /metrics` answers the Prometheus text format (version 0.0.4);
//! anything else 404 (405 for another method on `/metrics`).
//!
//! Each scrape first reads the daemon's state — live sessions by state,
//! per robot the totals of its sessions and the live ones' tick figures,
//! per remote robot its link quality — into the recorder, then renders.
//! That reading happens on the scraping task, off every RT thread, from
//! the snapshots and atomics the sessions and links already keep.

use std::collections::HashMap;

use http::{HeaderValue, Method, StatusCode};
use metrics_exporter_prometheus::PrometheusHandle;
use tokio::net::TcpListener;

use motion_engine::SessionState;

use super::*;
use crate::httpd;
use crate::robots::RobotKind;
use crate::sessions::ViewState;
use crate::state::AppState;

/// Session states a live session can be in (the `state` label of
/// [`SESSIONS`]).
const LIVE_STATES: &[&str] = &["starting", "running", "holding", "stopping"];

/// Serves `/metrics` on `listener` until the task is dropped or aborted
/// (the shared HTTP server of [`crate::httpd`]).
pub async fn serve_metrics(listener: TcpListener, state: AppState, handle: PrometheusHandle) {
    httpd::serve(listener, "metrics", move |req, _peer| {
        let (state, handle) = (state.clone(), handle.clone());
        async move {
            if req.uri().path() != "/metrics" {
                return httpd::text(
                    StatusCode::NOT_FOUND,
                    "not found; metrics are at /metrics\n",
                );
            }
            metrics_answer(&req, &state, &handle).await
        }
    })
    .await;
}

/// The answer to a request for `/metrics`, on the metrics listener and on
/// the web listener alike: GET (or HEAD) renders the Prometheus text
/// after reading the daemon's state; any other method is 405.
pub async fn metrics_answer<B>(
    req: &http::Request<B>,
    state: &AppState,
    handle: &PrometheusHandle,
) -> httpd::Response {
    if req.method() != Method::GET && req.method() != Method::HEAD {
        let mut r = httpd::text(StatusCode::METHOD_NOT_ALLOWED, "GET /metrics\n");
        r.headers_mut()
            .insert(http::header::ALLOW, HeaderValue::from_static("GET, HEAD"));
        return r;
    }
    refresh(state).await;
    handle.run_upkeep();
    httpd::reply(
        StatusCode::OK,
        "text/plain; version=0.0.4; charset=utf-8",
        handle.render(),
    )
}

/// Reads sessions, robots and links into the recorder.
async fn refresh(state: &AppState) {
    let live = state.sessions.all_live();
    let mut by_state: HashMap<&'static str, u64> = HashMap::new();
    // Per robot: (live sessions, lateness p50, p99, max, compute p99 s,
    // tracking max rad), the largest over its live sessions.
    let mut figures: HashMap<String, (u64, [f64; 5])> = HashMap::new();
    for s in &live {
        let view = s.view();
        let name = match view.state {
            ViewState::Engine(SessionState::Starting) => "starting",
            ViewState::Engine(SessionState::Running) => "running",
            ViewState::Engine(SessionState::Holding) => "holding",
            ViewState::Engine(SessionState::Stopping) => "stopping",
            // Ended, about to leave the registry.
            ViewState::Engine(SessionState::Stopped | SessionState::Faulted)
            | ViewState::Aborted => continue,
        };
        *by_state.entry(name).or_default() += 1;
        let st = &view.stats;
        let now = [
            st.lateness_p50_us / 1e6,
            st.lateness_p99_us / 1e6,
            st.lateness_max_us / 1e6,
            st.compute_p99_us / 1e6,
            st.tracking_error_max_rad,
        ];
        for robot in s.robots() {
            let f = figures.entry(robot.to_owned()).or_default();
            f.0 += 1;
            for (a, b) in f.1.iter_mut().zip(now) {
                if b > *a {
                    *a = b;
                }
            }
        }
    }
    for st in LIVE_STATES {
        metrics::gauge!(SESSIONS, "state" => *st)
            .set(by_state.get(st).copied().unwrap_or(0) as f64);
    }
    let totals = state.sessions.robot_totals();
    let robots = match state.robots.list(&state.storage).await {
        Ok(r) => r,
        Err(e) => {
            tracing::warn!(error = %e, "metrics: cannot list robots");
            return;
        }
    };
    for r in robots {
        let name = r.name;
        let t = totals.get(&name).copied().unwrap_or_default();
        let label = || [("robot", name.clone())];
        metrics::counter!(ROBOT_TICKS, &label()).absolute(t.ticks);
        metrics::counter!(ROBOT_MISSED, &label()).absolute(t.missed);
        metrics::counter!(ROBOT_CLAMPED, &label()).absolute(t.clamped);
        metrics::counter!(ROBOT_STALE, &label()).absolute(t.stale_ticks);
        metrics::counter!(ROBOT_DROPPED_FRAMES, &label()).absolute(t.dropped_frames);
        metrics::counter!(ROBOT_SESSIONS_ENDED, &label()).absolute(t.ended_sessions);
        let (n, f) = figures.get(&name).copied().unwrap_or_default();
        metrics::gauge!(ROBOT_LIVE_SESSIONS, &label()).set(n as f64);
        for (q, v) in [("0.5", f[0]), ("0.99", f[1]), ("1", f[2])] {
            metrics::gauge!(ROBOT_LATENESS, "robot" => name.clone(), "quantile" => q).set(v);
        }
        metrics::gauge!(ROBOT_COMPUTE_P99, &label()).set(f[3]);
        metrics::gauge!(ROBOT_TRACKING_MAX, &label()).set(f[4]);
        if let RobotKind::Remote(slot) = &r.kind {
            let q = slot.quality();
            metrics::gauge!(LINK_CONNECTED, &label()).set(if q.connected { 1.0 } else { 0.0 });
            metrics::gauge!(LINK_RATE, &label()).set(q.states_per_s);
            metrics::counter!(LINK_STATES, &label()).absolute(q.states);
            metrics::counter!(LINK_GAPS, &label()).absolute(q.sequence_gaps);
            metrics::counter!(LINK_STALE, &label()).absolute(q.stale_states);
            metrics::counter!(LINK_DROPPED, &label()).absolute(q.setpoints_dropped);
            for (quantile, v) in [("0.5", q.dwell_p50_us), ("0.99", q.dwell_p99_us)] {
                metrics::gauge!(LINK_DWELL, "robot" => name.clone(), "quantile" => quantile)
                    .set(v.map_or(f64::NAN, |us| us * 1e-6));
            }
        }
    }
}
