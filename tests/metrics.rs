//! `/metrics`: a real daemon with its metrics listener on 127.0.0.1:0,
//! scraped over HTTP while a session runs on a linked (fake) remote robot
//! and after it ended; the text is parsed strictly (below) and checked
//! against what the API said (GetSession's statistics, the calls this test
//! made and their codes, the fit and the upload).
//!
//! One test in this binary: the metrics recorder is process-wide.

use std::collections::{BTreeMap, HashMap};
use std::net::SocketAddr;
use std::time::{Duration, Instant};

use motion_proto::v1;
use motion_tests::*;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio_stream::StreamExt;
use tonic::Code;

/// One sample line of the text format.
#[derive(Debug, Clone, PartialEq)]
struct Sample {
    name: String,
    labels: BTreeMap<String, String>,
    value: f64,
}

/// The parsed exposition: every sample, and the declared type of each
/// family.
#[derive(Debug, Default)]
struct Exposition {
    samples: Vec<Sample>,
    types: HashMap<String, String>,
}

fn is_name(s: &str) -> bool {
    let mut chars = s.chars();
    chars
        .next()
        .is_some_and(|c| c.is_ascii_alphabetic() || c == '_' || c == ':')
        && chars.all(|c| c.is_ascii_alphanumeric() || c == '_' || c == ':')
}

fn parse_value(s: &str) -> Option<f64> {
    match s {
        "+Inf" => Some(f64::INFINITY),
        "-Inf" => Some(f64::NEG_INFINITY),
        "NaN" => Some(f64::NAN),
        _ => s.parse().ok(),
    }
}

/// The family a sample belongs to: its own name, or for a histogram or
/// summary the name without `_bucket`, `_sum` or `_count`.
fn family<'a>(name: &'a str, types: &HashMap<String, String>) -> Option<&'a str> {
    if types.contains_key(name) {
        return Some(name);
    }
    ["_bucket", "_sum", "_count"]
        .iter()
        .filter_map(|suffix| name.strip_suffix(suffix))
        .find(|base| {
            types
                .get(*base)
                .is_some_and(|t| t == "histogram" || t == "summary")
        })
}

/// Parses the Prometheus text format (0.0.4) strictly: `# HELP` and
/// `# TYPE` lines, samples `name{label="value",...} value`, escapes in
/// label values, every sample of a family declared by a `TYPE` line before
/// it; panics naming the line otherwise.
fn parse(text: &str) -> Exposition {
    let mut out = Exposition::default();
    for (i, line) in text.lines().enumerate() {
        let fail = |why: &str| -> ! { panic!("line {}: {why}: {line:?}", i + 1) };
        if line.is_empty() {
            continue;
        }
        if let Some(rest) = line.strip_prefix("# ") {
            let mut parts = rest.splitn(3, ' ');
            match (parts.next(), parts.next(), parts.next()) {
                (Some("TYPE"), Some(name), Some(kind)) => {
                    if !is_name(name) {
                        fail("bad metric name");
                    }
                    if !["counter", "gauge", "histogram", "summary", "untyped"].contains(&kind) {
                        fail("unknown type");
                    }
                    if out.types.insert(name.into(), kind.into()).is_some() {
                        fail("family typed twice");
                    }
                }
                (Some("HELP"), Some(name), _) if is_name(name) => {}
                _ => fail("a comment that is neither HELP nor TYPE"),
            }
            continue;
        }
        let (name, rest) = match line.find(['{', ' ']) {
            Some(at) => line.split_at(at),
            None => fail("no value"),
        };
        if !is_name(name) {
            fail("bad metric name");
        }
        let mut labels = BTreeMap::new();
        let mut rest = rest;
        if let Some(mut l) = rest.strip_prefix('{') {
            loop {
                if let Some(after) = l.strip_prefix('}') {
                    rest = after;
                    break;
                }
                let eq = l.find('=').unwrap_or_else(|| fail("label without ="));
                let key = &l[..eq];
                if !is_name(key) || key.contains(':') {
                    fail("bad label name");
                }
                let mut chars = l[eq + 1..].char_indices();
                if chars.next().map(|c| c.1) != Some('"') {
                    fail("label value not quoted");
                }
                let mut value = String::new();
                let end = loop {
                    match chars.next() {
                        Some((_, '\\')) => match chars.next() {
                            Some((_, 'n')) => value.push('\n'),
                            Some((_, c @ ('\\' | '"'))) => value.push(c),
                            _ => fail("bad escape"),
                        },
                        Some((j, '"')) => break eq + 1 + j + 1,
                        Some((_, c)) => value.push(c),
                        None => fail("unterminated label value"),
                    }
                };
                if labels.insert(key.to_owned(), value).is_some() {
                    fail("label given twice");
                }
                l = &l[end..];
                l = l.strip_prefix(',').unwrap_or(l);
            }
        }
        let mut fields = rest
            .strip_prefix(' ')
            .unwrap_or_else(|| fail("no space before the value"))
            .split(' ');
        let value = fields
            .next()
            .and_then(parse_value)
            .unwrap_or_else(|| fail("bad value"));
        if let Some(ts) = fields.next()
            && ts.parse::<i64>().is_err()
        {
            fail("bad timestamp");
        }
        if fields.next().is_some() {
            fail("trailing fields");
        }
        if family(name, &out.types).is_none() {
            fail("sample before its TYPE line");
        }
        out.samples.push(Sample {
            name: name.into(),
            labels,
            value,
        });
    }
    out
}

impl Exposition {
    /// The value of the sample `name` with exactly these labels.
    fn get(&self, name: &str, labels: &[(&str, &str)]) -> Option<f64> {
        let want: BTreeMap<String, String> = labels
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect();
        let found: Vec<&Sample> = self
            .samples
            .iter()
            .filter(|s| s.name == name && s.labels == want)
            .collect();
        assert!(found.len() <= 1, "{name} {labels:?} appears twice");
        found.first().map(|s| s.value)
    }

    fn value(&self, name: &str, labels: &[(&str, &str)]) -> f64 {
        self.get(name, labels)
            .unwrap_or_else(|| panic!("no sample {name} {labels:?}"))
    }

    /// Checks a histogram's buckets: cumulative, `+Inf` equal to its
    /// count; returns the count.
    fn histogram_count(&self, name: &str, labels: &[(&str, &str)]) -> f64 {
        assert_eq!(self.types.get(name).map(String::as_str), Some("histogram"));
        let mut buckets: Vec<(f64, f64)> = self
            .samples
            .iter()
            .filter(|s| {
                s.name == format!("{name}_bucket")
                    && labels
                        .iter()
                        .all(|(k, v)| s.labels.get(*k).map(String::as_str) == Some(*v))
                    && s.labels.len() == labels.len() + 1
            })
            .map(|s| (parse_value(&s.labels["le"]).expect("le"), s.value))
            .collect();
        buckets.sort_by(|a, b| a.0.total_cmp(&b.0));
        assert!(buckets.len() > 2, "{name} {labels:?}: buckets {buckets:?}");
        assert!(
            buckets.windows(2).all(|w| w[0].1 <= w[1].1),
            "{name}: buckets are cumulative: {buckets:?}"
        );
        let count = self.value(&format!("{name}_count"), labels);
        let last = buckets.last().expect("buckets");
        assert_eq!(*last, (f64::INFINITY, count), "{name}: +Inf bucket");
        count
    }
}

/// `GET /metrics` over plain HTTP/1.1; the body, after checking the
/// status and content type.
async fn scrape(addr: SocketAddr) -> Exposition {
    let mut s = tokio::net::TcpStream::connect(addr).await.expect("connect");
    s.write_all(b"GET /metrics HTTP/1.1\r\nHost: motiond\r\nConnection: close\r\n\r\n")
        .await
        .expect("send");
    let mut raw = String::new();
    s.read_to_string(&mut raw).await.expect("read");
    let (head, body) = raw.split_once("\r\n\r\n").expect("a head and a body");
    assert!(head.starts_with("HTTP/1.1 200"), "{head}");
    assert!(
        head.to_ascii_lowercase()
            .contains("content-type: text/plain; version=0.0.4"),
        "{head}"
    );
    parse(body)
}

/// Calls GetSession and counts the answers it got, by code.
struct Sessions {
    client: v1::session_service_client::SessionServiceClient<tonic::transport::Channel>,
    ok: u64,
}

impl Sessions {
    async fn get(&mut self, id: &str) -> v1::SessionInfo {
        let s = self
            .client
            .get_session(v1::GetSessionRequest { id: id.into() })
            .await
            .expect("get session")
            .into_inner()
            .session
            .expect("session");
        self.ok += 1;
        s
    }

    async fn wait(&mut self, id: &str, want: v1::SessionState) -> v1::SessionInfo {
        let start = Instant::now();
        loop {
            let s = self.get(id).await;
            if s.state == want as i32 {
                return s;
            }
            assert!(
                start.elapsed() < Duration::from_secs(10),
                "{id} never {want:?}"
            );
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
    }
}

const SESSION_SERVICE: &str = "motion.v1.SessionService";

fn handled<'a>(service: &'a str, method: &'a str, code: &'a str) -> [(&'a str, &'a str); 3] {
    [
        ("grpc_service", service),
        ("grpc_method", method),
        ("grpc_code", code),
    ]
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn metrics_match_the_api_while_a_session_runs_and_after_it_ended() {
    let (_dir, db) = temp_db();
    let d = Daemon::start_with_metrics(motion_server::Config::with_database(db.clone())).await;
    let addr = d.metrics.expect("metrics listener");
    let first = scrape(addr).await;
    assert_eq!(first.value("motion_sessions", &[("state", "running")]), 0.0);
    assert_eq!(first.types["motion_sessions"], "gauge");

    // An upload and a fit.
    let values = upload_messages("walk", &["y"], 4001, 2.5e-3, 1000, fig2);
    d.demos()
        .await
        .upload_demonstration(tokio_stream::iter(values))
        .await
        .expect("upload");
    let mut fit = d
        .patterns()
        .await
        .fit_pattern(v1::FitPatternRequest {
            demonstration: "walk".into(),
            library: "walk".into(),
            parameters: Some(v1::FitParameters {
                frequency_hz: Some(1.0),
                ..Default::default()
            }),
        })
        .await
        .expect("fit")
        .into_inner();
    while let Some(m) = fit.next().await {
        m.expect("fit progress");
    }

    // A session on a linked remote robot.
    d.add_robot(remote_knee_robot("arm")).await;
    d.import("knee", knee_pattern_json()).await;
    let robot = d.link_knee_robot("arm").await;
    let mut sc = Sessions {
        client: v1::session_service_client::SessionServiceClient::new(d.channel().await),
        ok: 0,
    };
    let id = sc
        .client
        .start_session(v1::StartSessionRequest {
            robot: "arm".into(),
            pattern: Some(v1::PatternRef {
                library: "knee".into(),
                version: 0,
            }),
            soft_start_s: Some(0.1),
            ..Default::default()
        })
        .await
        .expect("start")
        .into_inner()
        .session
        .expect("session")
        .id;
    sc.wait(&id, v1::SessionState::Running).await;
    tokio::time::sleep(Duration::from_millis(300)).await;

    // While it runs: the scrape lies between two GetSession answers.
    let before = sc.get(&id).await.stats.expect("stats");
    let m = scrape(addr).await;
    let after = sc.get(&id).await.stats.expect("stats");
    let arm = [("robot", "arm")];
    let ticks = m.value("motion_robot_ticks_total", &arm);
    assert!(
        before.ticks as f64 <= ticks && ticks <= after.ticks as f64,
        "{} <= {ticks} <= {}",
        before.ticks,
        after.ticks
    );
    assert!(ticks > 100.0, "{ticks} ticks in 0.3 s at 1 kHz");
    assert_eq!(m.types["motion_robot_ticks_total"], "counter");
    assert_eq!(m.value("motion_sessions", &[("state", "running")]), 1.0);
    assert_eq!(m.value("motion_robot_live_sessions", &arm), 1.0);
    let p99 = m.value(
        "motion_robot_tick_lateness_seconds",
        &[("robot", "arm"), ("quantile", "0.99")],
    );
    assert!(
        p99 > 0.0 && p99 <= after.lateness_p99_us.max(before.lateness_p99_us) * 1e-6 + 0.05,
        "lateness p99 {p99} s (GetSession: {} µs)",
        after.lateness_p99_us
    );
    assert!(m.value("motion_robot_tick_compute_p99_seconds", &arm) > 0.0);
    assert_eq!(m.value("motion_link_connected", &arm), 1.0);
    assert!(m.value("motion_link_states_received_total", &arm) > 100.0);
    assert_eq!(m.value("motion_link_sequence_gaps_total", &arm), 0.0);
    assert!(m.get("motion_link_setpoints_dropped_total", &arm).is_some());
    // The built-in simulator has its series too, all zero.
    assert_eq!(
        m.value("motion_robot_ticks_total", &[("robot", "sim")]),
        0.0
    );

    // One NOT_FOUND.
    let e = sc
        .client
        .get_session(v1::GetSessionRequest { id: "s999".into() })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::NotFound);

    // After the end: the totals are the final statistics exactly.
    sc.client
        .stop_session(v1::StopSessionRequest {
            id: id.clone(),
            mode: v1::StopMode::Hold as i32,
            ..Default::default()
        })
        .await
        .expect("stop");
    let ended = sc.wait(&id, v1::SessionState::Stopped).await;
    let fin = ended.stats.expect("final stats");
    // The session leaves the registry after its end is stored: wait for
    // it to count as ended.
    let start = Instant::now();
    let m = loop {
        let m = scrape(addr).await;
        if m.value("motion_robot_sessions_ended_total", &arm) == 1.0 {
            break m;
        }
        assert!(start.elapsed() < Duration::from_secs(5), "never ended");
        tokio::time::sleep(Duration::from_millis(20)).await;
    };
    assert_eq!(m.value("motion_robot_ticks_total", &arm), fin.ticks as f64);
    assert_eq!(
        m.value("motion_robot_missed_ticks_total", &arm),
        fin.missed as f64
    );
    assert_eq!(
        m.value("motion_robot_clamped_setpoints_total", &arm),
        fin.clamped as f64
    );
    assert_eq!(
        m.value("motion_robot_stale_measurements_total", &arm),
        fin.stale_ticks as f64
    );
    assert_eq!(m.value("motion_sessions", &[("state", "running")]), 0.0);
    assert_eq!(m.value("motion_robot_live_sessions", &arm), 0.0);

    // Every call this test made, with its code.
    assert_eq!(
        m.value(
            "grpc_server_handled_total",
            &handled(SESSION_SERVICE, "GetSession", "NOT_FOUND")
        ),
        1.0
    );
    assert_eq!(
        m.value(
            "grpc_server_handled_total",
            &handled(SESSION_SERVICE, "GetSession", "OK")
        ),
        sc.ok as f64
    );
    let get = [
        ("grpc_service", SESSION_SERVICE),
        ("grpc_method", "GetSession"),
    ];
    assert_eq!(
        m.histogram_count("grpc_server_handling_seconds", &get),
        sc.ok as f64 + 1.0
    );
    for (service, method) in [
        (SESSION_SERVICE, "StartSession"),
        (SESSION_SERVICE, "StopSession"),
        ("motion.v1.PatternService", "FitPattern"),
        ("motion.v1.PatternService", "ImportPattern"),
        ("motion.v1.DemonstrationService", "UploadDemonstration"),
        ("motion.v1.RobotService", "AddRobot"),
    ] {
        assert_eq!(
            m.value("grpc_server_handled_total", &handled(service, method, "OK")),
            1.0,
            "{service}/{method}"
        );
    }
    assert_eq!(
        m.get(
            "grpc_server_handled_total",
            &handled(SESSION_SERVICE, "StartSession", "NOT_FOUND")
        ),
        None
    );

    // The fit and the upload.
    let batch_ok = [("method", "batch"), ("result", "ok")];
    assert_eq!(m.value("motion_fits_total", &batch_ok), 1.0);
    assert_eq!(
        m.histogram_count("motion_fit_duration_seconds", &[("method", "batch")]),
        1.0
    );
    assert_eq!(m.value("motion_uploads_total", &[("result", "ok")]), 1.0);
    assert_eq!(
        m.value("motion_upload_bytes_total", &[]),
        (4001 * 2 * 8) as f64
    );

    // Anything but GET /metrics is refused.
    let mut s = tokio::net::TcpStream::connect(addr).await.expect("connect");
    s.write_all(b"GET / HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n")
        .await
        .expect("send");
    let mut raw = String::new();
    s.read_to_string(&mut raw).await.expect("read");
    assert!(raw.starts_with("HTTP/1.1 404"), "{raw}");

    drop(robot);
    d.stop().await;
}

#[test]
fn the_parser_refuses_what_prometheus_would() {
    let ok = "# HELP a_total x\n# TYPE a_total counter\na_total{k=\"v \\\"q\\\"\"} 3\n";
    assert_eq!(parse(ok).value("a_total", &[("k", "v \"q\"")]), 3.0);
    for bad in [
        "a 1\n",                                  // no TYPE
        "# TYPE a gauge\na{k=v} 1\n",             // unquoted
        "# TYPE a gauge\na 1 2 3\n",              // trailing
        "# TYPE a gauge\na x\n",                  // value
        "# TYPE a gauge\n# TYPE a gauge\n",       // twice
        "# TYPE a gauge\na{k=\"1\",k=\"2\"} 1\n", // label twice
    ] {
        assert!(
            std::panic::catch_unwind(|| parse(bad)).is_err(),
            "accepted {bad:?}"
        );
    }
}
