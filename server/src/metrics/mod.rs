//! Prometheus metrics (`--metrics-listen ADDR`, off by default): the
//! `metrics` facade with `metrics-exporter-prometheus`'s recorder, served
//! as Prometheus text at `/metrics` by our own small HTTP listener
//! ([`serve_metrics`]).
//!
//! | file | what |
//! |---|---|
//! | `mod.rs` | the recorder ([`install`]), every metric's name, unit and help text, the fit and upload counters |
//! | `grpc.rs` | [`GrpcMetricsLayer`]: `grpc_server_handled_total` and `grpc_server_handling_seconds` for every call |
//! | `listener.rs` | [`serve_metrics`]: the listener; at each scrape, the gauges and counters read from the sessions, robots and links |
//!
//! Label sets are bounded: gRPC labels name only methods the daemon
//! serves (anything else is `unknown`), robot labels only registered
//! robots, session states and fit methods are fixed sets.
//!
//! The RT threads are untouched: session statistics are the atomics the
//! engine already keeps, read through each session's snapshot (refreshed
//! by its actor every 1–5 ms) when `/metrics` is scraped, on the scraping
//! task. Counters that come from those statistics are set with
//! `absolute`, which only ever raises them (`fetch_max`), so they never go
//! backwards between scrapes.
//!
//! The recorder is process-wide (the facade has one global recorder):
//! several daemons in one process (tests) share it.

mod grpc;
mod listener;

use std::sync::OnceLock;
use std::time::Duration;

use metrics::{Unit, describe_counter, describe_gauge, describe_histogram};
use metrics_exporter_prometheus::{Matcher, PrometheusBuilder, PrometheusHandle};

pub use grpc::{GrpcMetrics, GrpcMetricsLayer};
pub use listener::{metrics_answer, serve_metrics};

/// Calls handled, by `grpc_service` (full name, e.g.
/// `motion.v1.SessionService`), `grpc_method` and `grpc_code` (canonical
/// name, e.g. `NOT_FOUND`). A stream counts once, when it ends.
pub const GRPC_HANDLED: &str = "grpc_server_handled_total";
/// Time from a call's arrival to the end of its answer (the last message
/// and status of a stream), seconds; by `grpc_service` and `grpc_method`.
pub const GRPC_HANDLING: &str = "grpc_server_handling_seconds";
/// Live sessions by `state` (`starting`, `running`, `holding`,
/// `stopping`); gauge.
pub const SESSIONS: &str = "motion_sessions";
/// Ticks executed on a robot since the daemon started (every session on
/// it, ended and live), by `robot`.
pub const ROBOT_TICKS: &str = "motion_robot_ticks_total";
/// Tick deadlines missed on a robot (a tick late by a period or more), by
/// `robot`.
pub const ROBOT_MISSED: &str = "motion_robot_missed_ticks_total";
/// Setpoints the safety filter changed (range or rate limit), by `robot`.
pub const ROBOT_CLAMPED: &str = "motion_robot_clamped_setpoints_total";
/// Ticks without a fresh measurement, by `robot`.
pub const ROBOT_STALE: &str = "motion_robot_stale_measurements_total";
/// State frames dropped because nobody drained them, by `robot`.
pub const ROBOT_DROPPED_FRAMES: &str = "motion_robot_dropped_frames_total";
/// Sessions on a robot that have ended since the daemon started, by
/// `robot`.
pub const ROBOT_SESSIONS_ENDED: &str = "motion_robot_sessions_ended_total";
/// Live sessions driving a robot, by `robot`; gauge.
pub const ROBOT_LIVE_SESSIONS: &str = "motion_robot_live_sessions";
/// Tick start lateness of the live session(s) on a robot, seconds, by
/// `robot` and `quantile` (`0.5`, `0.99`, `1` = max; the largest over its
/// live sessions, 0 when none runs). Since the session started.
pub const ROBOT_LATENESS: &str = "motion_robot_tick_lateness_seconds";
/// Compute time of one tick, 99th percentile, of the live session(s) on a
/// robot, seconds (0 when none runs), by `robot`.
pub const ROBOT_COMPUTE_P99: &str = "motion_robot_tick_compute_p99_seconds";
/// Largest |measured − previous setpoint| of the live session(s) on a
/// robot, radians, by `robot`.
pub const ROBOT_TRACKING_MAX: &str = "motion_robot_tracking_error_max_radians";
/// A remote robot's link is open (1) or not (0), by `robot`.
pub const LINK_CONNECTED: &str = "motion_link_connected";
/// Joint states received from a remote robot since the daemon started, by
/// `robot`.
pub const LINK_STATES: &str = "motion_link_states_received_total";
/// Sequence numbers a remote robot skipped (a gap of 3 counts 2), by
/// `robot`.
pub const LINK_GAPS: &str = "motion_link_sequence_gaps_total";
/// Joint states dropped for an old or repeated sequence number, by
/// `robot`.
pub const LINK_STALE: &str = "motion_link_stale_states_total";
/// Setpoints dropped because the robot did not take them fast enough, by
/// `robot`.
pub const LINK_DROPPED: &str = "motion_link_setpoints_dropped_total";
/// Joint states per second over the last second, by `robot`; gauge.
pub const LINK_RATE: &str = "motion_link_states_per_second";
/// The daemon's share of a remote robot's round trip (a joint state's
/// receipt to the hand-off of the first setpoint computed from it) over
/// the last second, seconds, by `robot` and `quantile` (`0.5`, `0.99`);
/// gauge, NaN while no session drives the robot.
pub const LINK_DWELL: &str = "motion_link_dwell_seconds";
/// Fits finished, by `method` (`batch`, `lwr`, `rls`) and `result` (`ok`,
/// `error`, `cancelled`).
pub const FITS: &str = "motion_fits_total";
/// Duration of a fit, from the start of the computation to the stored
/// pattern (or the failure), seconds, by `method`.
pub const FIT_DURATION: &str = "motion_fit_duration_seconds";
/// Demonstration uploads answered, by `result` (`ok`, `error`).
pub const UPLOADS: &str = "motion_uploads_total";
/// Sample data stored by uploads: 8 bytes per value (time and every DOF
/// of every sample), bytes.
pub const UPLOAD_BYTES: &str = "motion_upload_bytes_total";

/// Histogram buckets of call durations, seconds (0.5 ms to 60 s; streams
/// such as watches and links last as long as they are open).
const GRPC_BUCKETS: &[f64] = &[
    0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 60.0,
];
/// Histogram buckets of fit durations, seconds.
const FIT_BUCKETS: &[f64] = &[0.01, 0.05, 0.1, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0, 60.0, 300.0];

static HANDLE: OnceLock<PrometheusHandle> = OnceLock::new();

/// The Prometheus recorder, installed as the process's global recorder on
/// the first call (later calls return the same handle). When another
/// recorder was installed first, the handle renders nothing but our
/// descriptions (logged).
pub fn install() -> PrometheusHandle {
    HANDLE
        .get_or_init(|| {
            let builder = PrometheusBuilder::new()
                .set_buckets_for_metric(Matcher::Full(GRPC_HANDLING.into()), GRPC_BUCKETS)
                .and_then(|b| {
                    b.set_buckets_for_metric(Matcher::Full(FIT_DURATION.into()), FIT_BUCKETS)
                });
            let recorder = match builder {
                Ok(b) => b.build_recorder(),
                // Only an empty bucket list fails; ours are constants.
                Err(e) => {
                    tracing::warn!(error = %e, "metrics buckets refused; histograms render as summaries");
                    PrometheusBuilder::new().build_recorder()
                }
            };
            let handle = recorder.handle();
            if let Err(e) = metrics::set_global_recorder(recorder) {
                tracing::warn!(error = %e, "another metrics recorder is installed: /metrics stays empty");
            }
            describe();
            handle
        })
        .clone()
}

/// Keeps the recorder's histograms drained (its upkeep) every `period`
/// until the runtime ends; scrapes also run it.
pub(crate) fn spawn_upkeep(
    handle: PrometheusHandle,
    period: Duration,
) -> tokio::task::JoinHandle<()> {
    tokio::spawn(async move {
        let mut every = tokio::time::interval(period);
        loop {
            every.tick().await;
            handle.run_upkeep();
        }
    })
}

fn describe() {
    describe_counter!(
        GRPC_HANDLED,
        "gRPC calls handled, by service, method and code (a stream counts when it ends)"
    );
    describe_histogram!(
        GRPC_HANDLING,
        Unit::Seconds,
        "time from a call's arrival to the end of its answer"
    );
    describe_gauge!(SESSIONS, "live sessions by state");
    describe_counter!(
        ROBOT_TICKS,
        "ticks executed on the robot since the daemon started"
    );
    describe_counter!(ROBOT_MISSED, "tick deadlines missed on the robot");
    describe_counter!(
        ROBOT_CLAMPED,
        "setpoints changed by the safety filter (range or rate limits)"
    );
    describe_counter!(ROBOT_STALE, "ticks without a fresh measurement");
    describe_counter!(
        ROBOT_DROPPED_FRAMES,
        "state frames dropped because nobody drained them"
    );
    describe_counter!(
        ROBOT_SESSIONS_ENDED,
        "sessions on the robot that ended since the daemon started"
    );
    describe_gauge!(ROBOT_LIVE_SESSIONS, "live sessions driving the robot");
    describe_gauge!(
        ROBOT_LATENESS,
        Unit::Seconds,
        "tick start lateness of the robot's live sessions (quantile 1 = max; 0 with none)"
    );
    describe_gauge!(
        ROBOT_COMPUTE_P99,
        Unit::Seconds,
        "99th percentile compute time of one tick of the robot's live sessions"
    );
    describe_gauge!(
        ROBOT_TRACKING_MAX,
        "largest |measured - previous setpoint| of the robot's live sessions, rad"
    );
    describe_gauge!(LINK_CONNECTED, "a remote robot's link is open");
    describe_counter!(LINK_STATES, "joint states received from the remote robot");
    describe_counter!(LINK_GAPS, "sequence numbers the remote robot skipped");
    describe_counter!(
        LINK_STALE,
        "joint states dropped for an old or repeated sequence number"
    );
    describe_counter!(
        LINK_DROPPED,
        "setpoints dropped because the robot did not take them fast enough"
    );
    describe_gauge!(LINK_RATE, "joint states per second over the last second");
    describe_gauge!(
        LINK_DWELL,
        Unit::Seconds,
        "a joint state's receipt to the hand-off of the first setpoint computed from it, over the last second"
    );
    describe_counter!(FITS, "fits finished, by method and result");
    describe_histogram!(
        FIT_DURATION,
        Unit::Seconds,
        "duration of a fit, computation to stored pattern"
    );
    describe_counter!(UPLOADS, "demonstration uploads answered, by result");
    describe_counter!(
        UPLOAD_BYTES,
        Unit::Bytes,
        "sample data stored by uploads (8 bytes per value)"
    );
}

/// How a fit ended, as the `result` label says it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FitResult {
    /// A pattern was stored.
    Ok,
    /// The fit or the store failed.
    Error,
    /// The client left or the daemon stopped.
    Cancelled,
}

impl FitResult {
    fn as_str(self) -> &'static str {
        match self {
            Self::Ok => "ok",
            Self::Error => "error",
            Self::Cancelled => "cancelled",
        }
    }
}

/// Records one finished fit of `method` that took `seconds`.
pub fn fit_finished(method: motion_policy::FitMethod, result: FitResult, seconds: f64) {
    metrics::counter!(FITS, "method" => method.as_str(), "result" => result.as_str()).increment(1);
    metrics::histogram!(FIT_DURATION, "method" => method.as_str()).record(seconds);
}

/// Records one answered upload; `stored_values` is the number of values
/// stored (samples × (1 + DOFs)), 0 for a refused one.
pub fn upload_answered(ok: bool, stored_values: u64) {
    metrics::counter!(UPLOADS, "result" => if ok { "ok" } else { "error" }).increment(1);
    if ok {
        metrics::counter!(UPLOAD_BYTES).increment(stored_values * 8);
    }
}
