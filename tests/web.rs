//! The web view (`--http-listen`) of a real daemon on 127.0.0.1:0, over
//! plain HTTP/1.1 from this test: the fleet JSON, a session's watch as
//! Server-Sent Events (ticks increase, the rate is bounded, the stream
//! ends with the session), access with auth on, bounded streams, bad
//! paths and methods, `/metrics` as the metrics listener answers it, and
//! the page itself in headless Chromium (`web/browser_test.py`).

use std::net::SocketAddr;
use std::time::{Duration, Instant};

use motion_proto::v1;
use motion_tests::*;
use serde_json::Value;
use tokio::io::{AsyncBufReadExt, AsyncReadExt, AsyncWriteExt, BufReader};
use tokio::net::TcpStream;
use tonic::metadata::MetadataValue;

/// One whole answer (the request said `Connection: close`).
#[derive(Debug)]
struct Answer {
    status: u16,
    head: String,
    body: String,
}

impl Answer {
    /// A header's value (names are case-insensitive).
    fn header(&self, name: &str) -> Option<&str> {
        self.head.lines().skip(1).find_map(|l| {
            let (k, v) = l.split_once(':')?;
            k.eq_ignore_ascii_case(name).then(|| v.trim())
        })
    }

    fn json(&self) -> Value {
        serde_json::from_str(&self.body)
            .unwrap_or_else(|e| panic!("not JSON ({e}): {} {}", self.head, self.body))
    }
}

fn request_text(method: &str, path: &str, token: Option<&str>) -> String {
    let auth = token.map_or(String::new(), |t| format!("Authorization: Bearer {t}\r\n"));
    format!("{method} {path} HTTP/1.1\r\nHost: motiond\r\n{auth}Connection: close\r\n\r\n")
}

/// Sends one request and reads the whole answer (bodies that are not
/// streams have a Content-Length).
async fn request(addr: SocketAddr, method: &str, path: &str, token: Option<&str>) -> Answer {
    let mut s = TcpStream::connect(addr).await.expect("connect");
    s.write_all(request_text(method, path, token).as_bytes())
        .await
        .expect("send");
    let mut raw = Vec::new();
    tokio::time::timeout(Duration::from_secs(10), s.read_to_end(&mut raw))
        .await
        .expect("an answer within 10 s")
        .expect("read");
    let raw = String::from_utf8(raw).expect("utf8");
    let (head, body) = raw.split_once("\r\n\r\n").expect("a head and a body");
    let status = head
        .split(' ')
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or_else(|| panic!("status line: {head}"));
    Answer {
        status,
        head: head.to_owned(),
        body: body.to_owned(),
    }
}

async fn get(addr: SocketAddr, path: &str, token: Option<&str>) -> Answer {
    request(addr, "GET", path, token).await
}

/// A Server-Sent Events stream (HTTP/1.1, chunked).
struct Sse {
    reader: BufReader<TcpStream>,
    pending: String,
}

impl Sse {
    /// Opens `path`; panics unless the answer is a 200 event stream.
    async fn open(addr: SocketAddr, path: &str, token: Option<&str>) -> Self {
        let mut s = TcpStream::connect(addr).await.expect("connect");
        s.write_all(request_text("GET", path, token).as_bytes())
            .await
            .expect("send");
        let mut reader = BufReader::new(s);
        let mut head = String::new();
        loop {
            let mut line = String::new();
            reader.read_line(&mut line).await.expect("head");
            if line == "\r\n" || line.is_empty() {
                break;
            }
            head.push_str(&line);
        }
        assert!(head.starts_with("HTTP/1.1 200"), "{head}");
        let lower = head.to_ascii_lowercase();
        assert!(lower.contains("content-type: text/event-stream"), "{head}");
        assert!(lower.contains("transfer-encoding: chunked"), "{head}");
        Self {
            reader,
            pending: String::new(),
        }
    }

    /// The next event (name, data), or `None` when the stream ended.
    async fn next(&mut self) -> Option<(String, Value)> {
        loop {
            if let Some(at) = self.pending.find("\n\n") {
                let block: String = self.pending.drain(..at + 2).collect();
                let mut name = String::from("message");
                let mut data = String::new();
                for line in block.lines() {
                    if let Some(n) = line.strip_prefix("event: ") {
                        name = n.to_owned();
                    } else if let Some(d) = line.strip_prefix("data: ") {
                        data.push_str(d);
                    }
                }
                let data = serde_json::from_str(&data).expect("JSON data");
                return Some((name, data));
            }
            let mut size = String::new();
            let n = tokio::time::timeout(Duration::from_secs(10), self.reader.read_line(&mut size))
                .await
                .expect("a chunk within 10 s")
                .expect("read");
            let size = usize::from_str_radix(size.trim(), 16).unwrap_or(0);
            if n == 0 || size == 0 {
                return None;
            }
            let mut chunk = vec![0; size + 2];
            self.reader.read_exact(&mut chunk).await.expect("chunk");
            chunk.truncate(size);
            self.pending
                .push_str(std::str::from_utf8(&chunk).expect("utf8"));
        }
    }

    /// The next event named `want`, skipping others.
    async fn expect(&mut self, want: &str) -> Value {
        loop {
            match self.next().await {
                Some((name, data)) if name == want => return data,
                Some(_) => {}
                None => panic!("the stream ended before a `{want}` event"),
            }
        }
    }
}

fn with_token<T>(msg: T, token: Option<&str>) -> tonic::Request<T> {
    let mut r = tonic::Request::new(msg);
    if let Some(t) = token {
        r.metadata_mut().insert(
            "authorization",
            MetadataValue::try_from(format!("Bearer {t}")).expect("header value"),
        );
    }
    r
}

/// Imports the knee pattern and starts it on `sim`; returns the session
/// id once it runs.
async fn knee_session(d: &Daemon, token: Option<&str>) -> String {
    sim_session(d, "knee", knee_pattern_json(), token).await
}

/// A 1 Hz walk of both legs on the humanoid (hips and knees, the legs in
/// antiphase), fitted from 3 s of samples, as JSON.
fn legs_pattern_json() -> String {
    use std::f64::consts::{PI, TAU};
    let dofs = ["l_hip_pitch", "l_knee", "r_hip_pitch", "r_knee"];
    let times: Vec<f64> = (0..3000).map(|i| i as f64 * 1e-3).collect();
    let rows = times
        .iter()
        .map(|t| {
            let th = TAU * t;
            vec![
                -0.3 + 0.35 * th.sin(),
                0.7 + 0.4 * (th - 1.0).sin(),
                -0.3 + 0.35 * (th + PI).sin(),
                0.7 + 0.4 * (th + PI - 1.0).sin(),
            ]
        })
        .collect();
    let demo = motion_policy::Demonstration::new(dofs.map(String::from).to_vec(), times, rows)
        .expect("demo");
    let options = motion_policy::FitOptions {
        frequency_hz: Some(1.0),
        ..Default::default()
    };
    motion_policy::fit(&demo, &options)
        .expect("fit")
        .pattern
        .to_json()
}

/// Imports `pattern_json` as `library` and starts it on `sim`; returns the
/// session id once it runs.
async fn sim_session(
    d: &Daemon,
    library: &str,
    pattern_json: String,
    token: Option<&str>,
) -> String {
    let channel = d.channel().await;
    v1::pattern_service_client::PatternServiceClient::new(channel.clone())
        .import_pattern(with_token(
            v1::ImportPatternRequest {
                library: library.into(),
                pattern_json,
            },
            token,
        ))
        .await
        .expect("import");
    let mut sc = v1::session_service_client::SessionServiceClient::new(channel);
    let id = sc
        .start_session(with_token(
            v1::StartSessionRequest {
                record: false,
                robot: "sim".into(),
                pattern: Some(v1::PatternRef {
                    library: library.into(),
                    version: 0,
                }),
                soft_start_s: Some(0.1),
                ..Default::default()
            },
            token,
        ))
        .await
        .expect("start")
        .into_inner()
        .session
        .expect("session")
        .id;
    let start = Instant::now();
    loop {
        let s = sc
            .get_session(with_token(v1::GetSessionRequest { id: id.clone() }, token))
            .await
            .expect("get")
            .into_inner()
            .session
            .expect("session");
        if s.state == v1::SessionState::Running as i32 {
            return id;
        }
        assert!(start.elapsed() < Duration::from_secs(10), "{id} never ran");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

async fn stop_session(d: &Daemon, id: &str, token: Option<&str>) {
    v1::session_service_client::SessionServiceClient::new(d.channel().await)
        .stop_session(with_token(
            v1::StopSessionRequest {
                id: id.into(),
                ..Default::default()
            },
            token,
        ))
        .await
        .expect("stop");
}

fn config(db: &std::path::Path) -> motion_server::Config {
    motion_server::Config::with_database(db.to_path_buf())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_fleet_json_lists_the_robots_and_their_sessions() {
    let (_dir, db) = temp_db();
    let d = Daemon::start_with_http(config(&db), false).await;
    let http = d.http.expect("web listener");
    d.add_robot(remote_knee_robot("arm")).await;
    let id = knee_session(&d, None).await;

    let a = get(http, "/api/fleet", None).await;
    assert_eq!(a.status, 200, "{}", a.body);
    assert_eq!(a.header("content-type"), Some("application/json"));
    let fleet = a.json();
    let names: Vec<&str> = fleet["robots"]
        .as_array()
        .expect("robots")
        .iter()
        .map(|r| r["name"].as_str().expect("name"))
        .collect();
    assert_eq!(names, ["sim", "arm"], "ListRobots order");
    assert_eq!(fleet["caller"]["identity"], "anonymous", "auth is off");
    let sim = &fleet["robots"][0];
    assert_eq!(sim["kind"], "simulated");
    assert_eq!(sim["link"], Value::Null);
    let s = &sim["sessions"][0];
    assert_eq!(s["id"], id.as_str());
    assert_eq!(s["library"], "knee");
    assert_eq!(s["state"], "running");
    assert_eq!(s["dof_names"], serde_json::json!(["l_knee"]));
    assert!(s["stats"]["ticks"].as_u64().expect("ticks") > 0, "{s}");
    assert!(s["params"]["frequency_hz"].as_f64().expect("Hz") > 0.0);
    let arm = &fleet["robots"][1];
    assert_eq!(arm["kind"], "remote");
    assert_eq!(arm["connected"], false);
    assert_eq!(arm["link"]["states"], 0);
    assert_eq!(arm["sessions"], serde_json::json!([]));
    assert_eq!(fleet["groups"], serde_json::json!([]));

    // The same snapshot as FleetService.GetFleet (the same function).
    let grpc = v1::fleet_service_client::FleetServiceClient::new(d.channel().await)
        .get_fleet(v1::GetFleetRequest::default())
        .await
        .expect("get fleet")
        .into_inner();
    let grpc_names: Vec<String> = grpc.robots.iter().map(|r| r.name.clone()).collect();
    assert_eq!(grpc_names, names);
    assert_eq!(grpc.robots[0].sessions[0].id, id);
    d.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_group_is_listed_once_with_its_members_and_streams_their_phases() {
    let (_dir, db) = temp_db();
    let d = Daemon::start_with_http(config(&db), false).await;
    let http = d.http.expect("web listener");
    d.add_robot(sim_robot("sim2")).await;
    d.import("knee", knee_pattern_json()).await;
    let member = |robot: &str, offset_cycles| v1::GroupMemberSpec {
        robot: robot.into(),
        offset_cycles,
        mapping: vec![],
    };
    let group = v1::group_service_client::GroupServiceClient::new(d.channel().await)
        .start_group(v1::StartGroupRequest {
            name: "pair".into(),
            pattern: Some(v1::PatternRef {
                library: "knee".into(),
                version: 0,
            }),
            members: vec![member("sim", 0.0), member("sim2", 0.5)],
            soft_start_s: Some(0.1),
            ..Default::default()
        })
        .await
        .expect("start group")
        .into_inner()
        .group
        .expect("group");
    let fleet = get(http, "/api/fleet", None).await.json();
    let groups = fleet["groups"].as_array().expect("groups");
    assert_eq!(
        groups.len(),
        1,
        "one group, though two robots play it: {fleet}"
    );
    let g = &groups[0];
    assert_eq!(g["name"], "pair");
    assert_eq!(g["session_id"], group.session_id.as_str());
    let members: Vec<(&str, f64)> = g["members"]
        .as_array()
        .expect("members")
        .iter()
        .map(|m| {
            (
                m["robot"].as_str().expect("robot"),
                m["offset_cycles"].as_f64().expect("offset"),
            )
        })
        .collect();
    assert_eq!(members, [("sim", 0.0), ("sim2", 0.5)]);
    for robot in &fleet["robots"].as_array().expect("robots")[..2] {
        assert_eq!(robot["sessions"][0]["group"], "pair", "{robot}");
    }
    let mut sse = Sse::open(
        http,
        &format!("/api/sessions/{}/watch", group.session_id),
        None,
    )
    .await;
    sse.expect("open").await;
    let s = sse.expect("sample").await;
    assert_eq!(
        s["member_phases"].as_array().expect("phases").len(),
        2,
        "{s}"
    );
    assert_eq!(s["setpoint"].as_array().expect("setpoint").len(), 2, "{s}");
    d.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_watch_streams_samples_with_increasing_ticks_at_a_bounded_rate_until_the_session_ends() {
    let (_dir, db) = temp_db();
    let d = Daemon::start_with_http(config(&db), false).await;
    let http = d.http.expect("web listener");
    let id = knee_session(&d, None).await;

    let mut sse = Sse::open(http, &format!("/api/sessions/{id}/watch?rate_hz=50"), None).await;
    let open = sse.expect("open").await;
    assert_eq!(open["session"]["id"], id.as_str());
    assert_eq!(open["session"]["joints"], serde_json::json!(["l_knee"]));
    assert_eq!(open["rate_hz"], 50.0);
    let start = Instant::now();
    let mut ticks = Vec::new();
    let mut times = Vec::new();
    while start.elapsed() < Duration::from_secs(2) {
        let s = sse.expect("sample").await;
        assert_eq!(s["setpoint"].as_array().expect("setpoint").len(), 1);
        assert_eq!(s["measured"].as_array().expect("measured").len(), 1);
        let phase = s["phase"].as_f64().expect("phase");
        assert!((0.0..std::f64::consts::TAU).contains(&phase), "{s}");
        ticks.push(s["tick"].as_u64().expect("tick"));
        times.push(s["t"].as_f64().expect("t"));
    }
    assert!(ticks.len() >= 20, "{} samples in 2 s", ticks.len());
    assert!(
        ticks.windows(2).all(|w| w[1] > w[0]),
        "ticks increase: {ticks:?}"
    );
    // ≤ 50 a second in session time (a backlog may arrive faster).
    let span = times.last().expect("t") - times[0];
    let rate = (times.len() - 1) as f64 / span;
    assert!(rate <= 50.5, "{rate} samples/s over {span} s");
    assert!(
        times.windows(2).all(|w| w[1] - w[0] >= 0.02 - 1e-6),
        "at most one sample per 20 ms of session time"
    );

    // The stream ends when the session does, with its final state.
    stop_session(&d, &id, None).await;
    let end = tokio::time::timeout(Duration::from_secs(10), sse.expect("end"))
        .await
        .expect("the stream ends within 10 s");
    assert_eq!(end["session"], id.as_str());
    assert!(
        ["stopped", "stopping"].contains(&end["state"].as_str().expect("state")),
        "{end}"
    );
    assert!(sse.next().await.is_none(), "nothing after `end`");
    d.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn with_auth_on_the_api_needs_a_viewer_token() {
    let (_dir, db) = temp_db();
    let admin = create_token(&db, "root", "admin", &[]).await;
    let viewer = create_token(&db, "wall", "viewer", &[]).await;
    let robot = create_token(&db, "arm-robot", "robot", &["arm"]).await;
    let arm_viewer = create_token(&db, "arm-only", "viewer", &["arm"]).await;
    let mut c = config(&db);
    c.auth = Some(motion_server::auth::AuthMode::Required);
    let d = Daemon::start_with_http(c, false).await;
    let http = d.http.expect("web listener");
    v1::robot_service_client::RobotServiceClient::new(d.channel().await)
        .add_robot(with_token(remote_knee_robot("arm"), Some(&admin)))
        .await
        .expect("add arm");
    let id = knee_session(&d, Some(&admin)).await;
    let watch = format!("/api/sessions/{id}/watch");

    for path in ["/api/fleet", watch.as_str(), "/api/sessions/s999/watch"] {
        let a = get(http, path, None).await;
        assert_eq!(a.status, 401, "{path}: {}", a.body);
        assert!(a.json()["error"].as_str().expect("error").contains("token"));
        assert_eq!(
            a.header("www-authenticate"),
            Some("Bearer realm=\"motiond\"")
        );
        let a = get(http, path, Some("mt_1_0000")).await;
        assert_eq!(a.status, 401, "a bad token, {path}: {}", a.body);
        // A robot token's role is below viewer.
        let a = get(http, path, Some(&robot)).await;
        assert_eq!(a.status, 403, "{path}: {}", a.body);
        assert!(
            a.json()["error"]
                .as_str()
                .expect("error")
                .contains("robot role"),
            "{}",
            a.body
        );
    }
    let a = get(http, "/api/fleet", Some(&viewer)).await;
    assert_eq!(a.status, 200, "{}", a.body);
    assert_eq!(a.json()["caller"]["identity"], "wall");
    assert_eq!(a.json()["robots"].as_array().expect("robots").len(), 2);
    let mut sse = Sse::open(http, &watch, Some(&viewer)).await;
    assert_eq!(sse.expect("open").await["session"]["id"], id.as_str());
    sse.expect("sample").await;
    // Past authentication, an unknown session is 404.
    let a = get(http, "/api/sessions/s999/watch", Some(&viewer)).await;
    assert_eq!(a.status, 404, "{}", a.body);
    // A token limited to `arm` sees only `arm`, and may not watch `sim`.
    let a = get(http, "/api/fleet", Some(&arm_viewer)).await;
    let robots = a.json()["robots"].clone();
    assert_eq!(robots.as_array().expect("robots").len(), 1, "{robots}");
    assert_eq!(robots[0]["name"], "arm");
    let a = get(http, &watch, Some(&arm_viewer)).await;
    assert_eq!(a.status, 403, "{}", a.body);
    assert!(a.body.contains("`sim`"), "{}", a.body);
    // The page holds no data and is open; /metrics is open, as on the
    // metrics listener.
    assert_eq!(get(http, "/", None).await.status, 200);
    assert_eq!(get(http, "/app.js", None).await.status, 200);
    let m = get(http, "/metrics", None).await;
    assert_eq!(m.status, 200, "{}", m.body);
    d.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_paths_methods_and_rates_are_refused_without_harm() {
    let (_dir, db) = temp_db();
    let d = Daemon::start_with_http(config(&db), false).await;
    let http = d.http.expect("web listener");
    for path in [
        "/nope",
        "/api",
        "/api/nope",
        "/api/fleet/",
        "/api/sessions/x/watch",
        "/api/sessions//watch",
        "/api/sessions/s1/watch/more",
        "/../etc/passwd",
        "/api/sessions/s999/watch",
    ] {
        let a = get(http, path, None).await;
        assert_eq!(a.status, 404, "{path}: {}", a.body);
        assert_eq!(a.header("content-type"), Some("application/json"), "{path}");
        assert_eq!(a.json()["status"], 404, "{path}");
    }
    for (method, path, allow) in [
        ("POST", "/api/fleet", "GET"),
        ("DELETE", "/api/sessions/s1/watch", "GET"),
        ("PUT", "/", "GET, HEAD"),
        ("POST", "/metrics", "GET, HEAD"),
    ] {
        let a = request(http, method, path, None).await;
        assert_eq!(a.status, 405, "{method} {path}: {}", a.body);
        assert_eq!(a.header("allow"), Some(allow), "{method} {path}");
    }
    for rate in ["0", "51", "1000", "-3", "x", "NaN"] {
        let a = get(
            http,
            &format!("/api/sessions/s1/watch?rate_hz={rate}"),
            None,
        )
        .await;
        assert_eq!(a.status, 400, "rate {rate}: {}", a.body);
        assert!(
            a.json()["error"]
                .as_str()
                .expect("error")
                .contains("rate_hz")
        );
    }
    // An ended session cannot be watched: 409 (it exists; it is over).
    let id = knee_session(&d, None).await;
    stop_session(&d, &id, None).await;
    let start = Instant::now();
    loop {
        let a = get(http, &format!("/api/sessions/{id}/watch"), None).await;
        if a.status == 409 {
            assert!(a.body.contains("ended"), "{}", a.body);
            break;
        }
        assert!(start.elapsed() < Duration::from_secs(10), "{}", a.body);
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    // Garbage on the socket does not hurt the listener.
    let mut s = TcpStream::connect(http).await.expect("connect");
    s.write_all(b"\x00\x01garbage\r\n\r\n").await.expect("send");
    let mut sink = Vec::new();
    let _ = tokio::time::timeout(Duration::from_secs(5), s.read_to_end(&mut sink)).await;
    // The page and its files are served, with their types.
    let page = get(http, "/", None).await;
    assert_eq!(page.status, 200);
    assert_eq!(
        page.header("content-type"),
        Some("text/html; charset=utf-8")
    );
    assert!(
        page.header("content-security-policy")
            .is_some_and(|c| c.contains("default-src 'self'"))
    );
    assert!(page.body.contains("<script src=\"app.js\">"));
    let js = get(http, "/app.js", None).await;
    assert_eq!(
        js.header("content-type"),
        Some("text/javascript; charset=utf-8")
    );
    assert_eq!(request(http, "HEAD", "/style.css", None).await.status, 200);
    d.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn watch_streams_are_limited_per_listener() {
    let (_dir, db) = temp_db();
    let d = Daemon::start_with_http(config(&db), false).await;
    let http = d.http.expect("web listener");
    let id = knee_session(&d, None).await;
    let path = format!("/api/sessions/{id}/watch?rate_hz=2");
    let mut open = Vec::new();
    for _ in 0..motion_server::web::MAX_STREAMS {
        let mut s = Sse::open(http, &path, None).await;
        s.expect("open").await;
        open.push(s);
    }
    let a = get(http, &path, None).await;
    assert_eq!(a.status, 503, "{}", a.body);
    assert!(a.json()["error"].as_str().expect("error").contains("32"));
    // A client that leaves gives its stream back.
    drop(open.pop());
    let start = Instant::now();
    loop {
        let mut s = TcpStream::connect(http).await.expect("connect");
        s.write_all(request_text("GET", &path, None).as_bytes())
            .await
            .expect("send");
        let mut first = [0u8; 12];
        s.read_exact(&mut first).await.expect("status line");
        if &first == b"HTTP/1.1 200" {
            break;
        }
        assert!(
            start.elapsed() < Duration::from_secs(10),
            "the stream was not given back"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    drop(open);
    d.stop().await;
}

/// The `# TYPE` lines of a Prometheus text answer.
fn families(text: &str) -> Vec<String> {
    let mut f: Vec<String> = text
        .lines()
        .filter(|l| l.starts_with("# TYPE "))
        .map(str::to_owned)
        .collect();
    f.sort();
    f
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn metrics_on_the_web_listener_answer_as_on_the_metrics_listener() {
    let (_dir, db) = temp_db();
    let d = Daemon::start_with_http(config(&db), true).await;
    let (http, metrics) = (d.http.expect("web"), d.metrics.expect("metrics"));
    let id = knee_session(&d, None).await;
    let (w, m) = (
        get(http, "/metrics", None).await,
        get(metrics, "/metrics", None).await,
    );
    assert_eq!((w.status, m.status), (200, 200));
    assert_eq!(w.header("content-type"), m.header("content-type"));
    assert_eq!(
        w.header("content-type"),
        Some("text/plain; version=0.0.4; charset=utf-8")
    );
    assert_eq!(families(&w.body), families(&m.body));
    assert!(
        w.body.contains("motion_sessions{state=\"running\"}"),
        "{}",
        w.body
    );
    for (method, want) in [("HEAD", 200), ("POST", 405), ("DELETE", 405)] {
        let (w, m) = (
            request(http, method, "/metrics", None).await,
            request(metrics, method, "/metrics", None).await,
        );
        assert_eq!((w.status, m.status), (want, want), "{method}");
        assert_eq!(w.body, m.body, "{method}");
    }
    stop_session(&d, &id, None).await;
    d.stop().await;
}

/// The page in a real browser: `web/browser_test.py` drives headless
/// Chromium over the DevTools protocol against this daemon, checks that
/// the robots are shown and the live plot advances, and takes a
/// screenshot (`docs/figures/web_view.png` with
/// `MOTION_UPDATE_FIGURES=1`, else beside the test's temporary files).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[cfg_attr(
    not(have_chromium),
    ignore = "needs chromium and python3 with websockets: apt-get install chromium && pip install -r tests/web/requirements.txt (MOTION_REQUIRE_CHROMIUM=1 makes this an error)"
)]
async fn the_page_shows_the_fleet_and_a_live_plot_in_headless_chromium() {
    let (dir, db) = temp_db();
    let admin = create_token(&db, "root", "admin", &[]).await;
    let viewer = create_token(&db, "wall", "viewer", &[]).await;
    let mut c = config(&db);
    c.auth = Some(motion_server::auth::AuthMode::Required);
    let d = Daemon::start_with_http(c, false).await;
    let http = d.http.expect("web listener");
    v1::robot_service_client::RobotServiceClient::new(d.channel().await)
        .add_robot(with_token(remote_knee_robot("arm"), Some(&admin)))
        .await
        .expect("add arm");
    let id = sim_session(&d, "legs", legs_pattern_json(), Some(&admin)).await;
    let manifest = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let shot = if std::env::var("MOTION_UPDATE_FIGURES").as_deref() == Ok("1") {
        manifest.join("../docs/figures/web_view.png")
    } else {
        dir.path().join("web_view.png")
    };
    let out = tokio::process::Command::new("python3")
        .arg(manifest.join("web/browser_test.py"))
        .args(["--url", &format!("http://{http}/")])
        .args(["--session", &id])
        .args(["--robots", "sim,arm"])
        .args(["--joints", "4"])
        .args(["--token", &viewer])
        .arg("--screenshot")
        .arg(&shot)
        .kill_on_drop(true)
        .output();
    let out = tokio::time::timeout(Duration::from_secs(120), out)
        .await
        .expect("the browser test ends within 120 s")
        .expect("python3 runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "browser test failed:\n{stdout}\n{stderr}"
    );
    println!("{stdout}");
    let png = std::fs::read(&shot).expect("the screenshot");
    assert!(
        png.starts_with(b"\x89PNG\r\n\x1a\n") && png.len() > 10_000,
        "{} bytes",
        png.len()
    );
    stop_session(&d, &id, Some(&admin)).await;
    d.stop().await;
}
