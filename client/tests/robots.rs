//! Robots through the CLI and a remote robot played by the example program
//! `motion-robot`, against a real daemon on 127.0.0.1:0: the session drives
//! it over the network, holds when it goes silent or drops the link, and
//! resumes without a jump when it comes back.

use std::io::Write;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use motion_proto::v1;
use motion_proto::v1::session_service_client::SessionServiceClient;
use tokio_stream::StreamExt;

mod support;
use support::{Daemon, motionctl, ok};

fn robot(server: &str, args: &[&str]) -> Child {
    Command::new(env!("CARGO_BIN_EXE_motion-robot"))
        .arg("--server")
        .arg(server)
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("motion-robot runs")
}

fn connected(server: &str, name: &str) -> bool {
    let out = ok(&motionctl(server, &["robot", "show", name, "--json"]));
    let v: serde_json::Value = serde_json::from_str(&out).expect("json");
    v["connected"].as_bool().expect("connected")
}

fn wait_connected(server: &str, name: &str, want: bool) {
    for _ in 0..100 {
        if connected(server, name) == want {
            return;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    panic!("robot `{name}` connected != {want}");
}

/// A 2-DOF demonstration `t,j0,j1` (1 Hz), fitted into library `swing`.
fn fit_swing(dir: &Path, server: &str) {
    let csv = dir.join("swing.csv");
    let mut f = std::fs::File::create(&csv).expect("csv");
    writeln!(f, "t,j0,j1").expect("write");
    for i in 0..600 {
        let t = i as f64 / 100.0;
        let w = std::f64::consts::TAU * t;
        writeln!(f, "{t},{},{}", 0.3 * w.sin(), 0.2 * w.cos() + 0.1).expect("write");
    }
    drop(f);
    ok(&motionctl(
        server,
        &[
            "demo",
            "upload",
            csv.to_str().expect("utf8"),
            "--name",
            "swing",
        ],
    ));
    ok(&motionctl(
        server,
        &["pattern", "fit", "swing", "--name", "swing"],
    ));
}

#[test]
fn robots_are_added_listed_shown_and_removed() {
    let dir = tempfile::tempdir().expect("tempdir");
    let d = Daemon::start(&dir.path().join("m.db"));
    let s = d.url.as_str();
    let urdf = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../sim/assets/motion_humanoid.urdf"
    );
    let out = ok(&motionctl(
        s,
        &["robot", "add", "twin", "--urdf", urdf, "--json"],
    ));
    let v: serde_json::Value = serde_json::from_str(&out).expect("json");
    assert_eq!(v["backend"], "simulated");
    assert_eq!(v["joints"].as_array().expect("joints").len(), 29);
    ok(&motionctl(
        s,
        &[
            "robot",
            "add",
            "arm",
            "--remote",
            "--joint",
            "j0:-1:1:10",
            "--joint",
            "j1:-1:1:10:5",
        ],
    ));
    let list = ok(&motionctl(s, &["robot", "list"]));
    let names: Vec<&str> = list
        .lines()
        .filter_map(|l| l.split_whitespace().next())
        .collect();
    assert_eq!(
        names,
        ["sim", "arm", "twin"],
        "built-in first, then by name:\n{list}"
    );
    // Errors: duplicate, the built-in, bad joints, unknown.
    let e = motionctl(
        s,
        &["robot", "add", "arm", "--remote", "--joint", "j:-1:1:1"],
    );
    assert!(String::from_utf8_lossy(&e.stderr).contains("AlreadyExists"));
    let e = motionctl(s, &["robot", "rm", "sim"]);
    assert!(String::from_utf8_lossy(&e.stderr).contains("FailedPrecondition"));
    let e = motionctl(
        s,
        &["robot", "add", "bad", "--remote", "--joint", "j:1:-1:1"],
    );
    assert!(String::from_utf8_lossy(&e.stderr).contains("lower < upper"));
    let e = motionctl(s, &["robot", "show", "nope"]);
    assert!(String::from_utf8_lossy(&e.stderr).contains("NotFound"));
    ok(&motionctl(s, &["robot", "rm", "twin"]));
    let list = ok(&motionctl(s, &["robot", "list"]));
    assert!(!list.contains("twin"));
    // Stored: a restart keeps them.
    drop(d);
    let d = Daemon::start(&dir.path().join("m.db"));
    let show = ok(&motionctl(&d.url, &["robot", "show", "arm"]));
    assert!(
        show.contains("j1") && show.contains("not connected"),
        "{show}"
    );
}

#[test]
fn a_remote_robot_session_holds_on_silence_and_link_loss_and_resumes() {
    let dir = tempfile::tempdir().expect("tempdir");
    let d = Daemon::start(&dir.path().join("m.db"));
    let s = d.url.clone();
    fit_swing(dir.path(), &s);
    ok(&motionctl(
        &s,
        &[
            "robot",
            "add",
            "arm",
            "--remote",
            "--joint",
            "j0:-1:1:10",
            "--joint",
            "j1:-1:1:10",
        ],
    ));
    // No link yet: a session is refused with the reason.
    let rt = tokio::runtime::Runtime::new().expect("runtime");
    let mut sc = rt.block_on(async {
        SessionServiceClient::connect(s.clone())
            .await
            .expect("connect")
    });
    let start = v1::StartSessionRequest {
        record: false,
        robot: "arm".into(),
        pattern: Some(v1::PatternRef {
            library: "swing".into(),
            version: 0,
        }),
        tick_hz: 1000.0,
        soft_start_s: Some(0.5),
        ..Default::default()
    };
    let e = rt.block_on(sc.start_session(start.clone())).unwrap_err();
    assert_eq!(e.code(), tonic::Code::FailedPrecondition);
    assert!(e.message().contains("not connected"), "{}", e.message());

    // The robot connects, goes silent 2.0-2.6 s after connecting (link
    // open), and exits at 4.0 s (link lost).
    let mut first = robot(
        &s,
        &[
            "--robot",
            "arm",
            "--silent-at",
            "2.0",
            "--silent-for",
            "0.6",
            "--exit-after",
            "4.0",
        ],
    );
    wait_connected(&s, "arm", true);
    let info = rt
        .block_on(sc.start_session(start.clone()))
        .expect("start")
        .into_inner()
        .session
        .expect("info");
    let id = info.id.clone();
    let mut watch = rt
        .block_on(sc.watch_session(v1::WatchSessionRequest {
            id: id.clone(),
            rate_hz: 100.0,
        }))
        .expect("watch")
        .into_inner();
    let mut samples: Vec<v1::WatchSessionResponse> = Vec::new();
    let collect = |watch: &mut tonic::Streaming<v1::WatchSessionResponse>,
                   samples: &mut Vec<v1::WatchSessionResponse>,
                   secs: f64| {
        rt.block_on(async {
            let deadline = tokio::time::Instant::now() + Duration::from_secs_f64(secs);
            while let Ok(Some(m)) = tokio::time::timeout_at(deadline, watch.next()).await {
                samples.push(m.expect("sample"));
            }
        });
    };
    // Through the first robot's exit.
    let out = first.wait_with_output().expect("robot exits");
    assert!(out.status.success());
    let report = String::from_utf8_lossy(&out.stdout).into_owned();
    eprintln!("{report}");
    assert!(report.contains("round trip"), "{report}");
    collect(&mut watch, &mut samples, 0.5);
    assert!(!connected(&s, "arm"), "the link closed with the robot");
    // A new robot process reconnects where the old one stood.
    let last = samples.last().expect("samples");
    let pose = last
        .measured
        .iter()
        .map(|v| format!("{v}"))
        .collect::<Vec<_>>()
        .join(",");
    first = robot(
        &s,
        &["--robot", "arm", "--exit-after", "2.5", "--initial", &pose],
    );
    collect(&mut watch, &mut samples, 2.0);
    let _ = first.wait();
    rt.block_on(sc.stop_session(v1::StopSessionRequest {
        id: id.clone(),
        mode: v1::StopMode::Hold as i32,
        decay_s: 0.0,
    }))
    .expect("stop");

    let holding = v1::SessionState::Holding as i32;
    let held: Vec<&v1::WatchSessionResponse> =
        samples.iter().filter(|m| m.state == holding).collect();
    assert!(!held.is_empty(), "the watchdog held the robot");
    // Two separate holds: the silent window and the lost link.
    let episodes = samples
        .windows(2)
        .filter(|w| w[0].state != holding && w[1].state == holding)
        .count();
    assert!(episodes >= 2, "silence and link loss each hold: {episodes}");
    // While holding, the setpoint stands still and the phase pauses.
    for w in held.windows(2) {
        if w[1].tick - w[0].tick < 20 {
            assert!((w[1].phase - w[0].phase).abs() < 1e-9, "phase paused");
            for (a, b) in w[0].setpoint.iter().zip(&w[1].setpoint) {
                assert!((a - b).abs() < 1e-9, "setpoint held");
            }
        }
    }
    // No jump anywhere, holds and resumes included. Every setpoint passes
    // the safety filter's rate limit, so the step bound below holds by
    // construction; what shows a jump is the filter having had to clamp
    // one: the robot got what the planner produced.
    let stats = rt
        .block_on(sc.get_session(v1::GetSessionRequest { id: id.clone() }))
        .expect("get")
        .into_inner()
        .session
        .and_then(|s| s.stats)
        .expect("stats");
    assert_eq!(stats.clamped, 0, "no setpoint clamped: {stats:?}");
    // (Consecutive samples are 10 ms apart, every joint's limit 10 rad/s.)
    for w in samples.windows(2) {
        let dt = w[1].t - w[0].t;
        for (a, b) in w[0].setpoint.iter().zip(&w[1].setpoint) {
            assert!(
                (b - a).abs() <= 10.0 * dt + 1e-9,
                "jump {a} -> {b} in {dt} s"
            );
        }
    }
    // It resumed and played after the reconnect.
    let last_t = samples.last().expect("samples").t;
    let tail: Vec<&v1::WatchSessionResponse> =
        samples.iter().filter(|m| m.t > last_t - 0.8).collect();
    assert!(
        tail.iter().all(|m| m.state != holding),
        "running again at the end"
    );
    let span = tail.iter().map(|m| m.setpoint[0]).fold(f64::MIN, f64::max)
        - tail.iter().map(|m| m.setpoint[0]).fold(f64::MAX, f64::min);
    assert!(
        span > 0.2,
        "the pattern plays after the reconnect: span {span}"
    );
    // The robot tracks: the measured positions follow the setpoints.
    let err = tail
        .iter()
        .map(|m| (m.measured[0] - m.setpoint[0]).abs())
        .fold(0.0, f64::max);
    assert!(err < 0.1, "tracking error {err} rad");

    // The events were recorded in SQLite.
    std::thread::sleep(Duration::from_millis(300));
    let events = rt
        .block_on(sc.list_session_events(v1::ListSessionEventsRequest { id: id.clone() }))
        .expect("events")
        .into_inner()
        .events;
    let kinds: Vec<&str> = events.iter().map(|e| e.kind.as_str()).collect();
    for k in ["started", "holding", "resumed", "stop_requested"] {
        assert!(kinds.contains(&k), "{k} missing in {kinds:?}");
    }
    assert!(
        kinds.iter().filter(|k| **k == "holding").count() >= 2,
        "{kinds:?}"
    );
}

#[test]
fn a_start_waits_briefly_for_a_just_linked_robot_and_names_a_silent_one() {
    let dir = tempfile::tempdir().expect("tempdir");
    let d = Daemon::start(&dir.path().join("m.db"));
    let s = d.url.clone();
    fit_swing(dir.path(), &s);
    ok(&motionctl(
        &s,
        &[
            "robot",
            "add",
            "arm",
            "--remote",
            "--joint",
            "j0:-1:1:10",
            "--joint",
            "j1:-1:1:10",
        ],
    ));
    // Linked but silent for its first 3 s: the start waits 1 s, then says why.
    let mut quiet = robot(
        &s,
        &[
            "--robot",
            "arm",
            "--silent-at",
            "0",
            "--silent-for",
            "3",
            "--exit-after",
            "3.5",
        ],
    );
    wait_connected(&s, "arm", true);
    let started = std::time::Instant::now();
    let o = motionctl(&s, &["session", "start", "swing", "--robot", "arm"]);
    let waited = started.elapsed();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(
        err.contains("FailedPrecondition") && err.contains("within 1 s of linking"),
        "{err}"
    );
    assert!(
        waited >= Duration::from_millis(950),
        "refused after {waited:?}, not after the 1 s wait"
    );
    let _ = quiet.wait();
    // A robot that reports at once is started right after it links.
    let mut talky = robot(&s, &["--robot", "arm", "--exit-after", "2"]);
    wait_connected(&s, "arm", true);
    let out = ok(&motionctl(
        &s,
        &["session", "start", "swing", "--robot", "arm", "--json"],
    ));
    let v: serde_json::Value = serde_json::from_str(&out).expect("json");
    assert_eq!(v["robot"], "arm");
    let _ = talky.wait();
}
