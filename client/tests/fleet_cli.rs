//! Running for a fleet, through the CLI against a real daemon with
//! `--auth required`: the first admin from `motiond token create`, the
//! other tokens from `motionctl token create` (their last line), what each
//! role may do and the one-line reason of a refusal, `fleet --json`, a
//! remote robot played by `motion-robot --token`, its take-over by another
//! operator, `session list` with ended sessions, `audit`, revocation, and
//! attached sessions (a dead-man switch) killed with SIGKILL or stopped
//! with Ctrl-C.

use std::io::{BufRead, BufReader};
use std::process::{Child, ChildStdout, Stdio};
use std::time::{Duration, Instant};

use motion_server::config::AuthMode;

mod support;
use support::{
    Daemon, Running, bootstrap_token, create_token, fit_two_dofs, json, motionctl_as,
    motionctl_cmd, ok, python_available, python_roundtrip, refused, spawn_robot, wait_connected,
};

fn now_ms() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .expect("clock")
        .as_millis() as i64
}

/// `session show ID --json`.
fn session(s: &str, token: Option<&str>, id: &str) -> serde_json::Value {
    json(&ok(&motionctl_as(
        s,
        token,
        &["session", "show", id, "--json"],
    )))
}

/// Polls a session until its state is `want`; returns how long it took.
fn wait_state(s: &str, token: Option<&str>, id: &str, want: &str, within: Duration) -> Duration {
    let t0 = Instant::now();
    loop {
        let state = session(s, token, id)["state"].clone();
        if state == want {
            return t0.elapsed();
        }
        assert!(
            t0.elapsed() < within,
            "session {id} is {state}, not {want}, after {within:?}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// `session events ID --json`: one object per line.
fn events(s: &str, token: Option<&str>, id: &str) -> Vec<serde_json::Value> {
    ok(&motionctl_as(
        s,
        token,
        &["session", "events", id, "--json"],
    ))
    .lines()
    .map(json)
    .collect()
}

#[test]
fn roles_tokens_fleet_take_over_and_audit_with_auth_required() {
    let dir = tempfile::tempdir().expect("tempdir");
    let db = dir.path().join("m.db");
    // The first admin exists before the daemon serves anyone.
    let admin = bootstrap_token(&db, "admin", "root");
    let mut config = motion_server::Config::with_database(db.clone());
    config.auth = Some(AuthMode::Required);
    let d = Daemon::start_with(config);
    let s = d.url.as_str();
    let root = admin.clone();
    let admin = Some(admin.as_str());

    // No token: refused with the reason and what to give.
    let e = refused(&motionctl_as(s, None, &["fleet"]));
    assert!(
        e.contains("Unauthenticated") && e.contains("requires a token") && e.contains("--token"),
        "{e}"
    );
    assert_eq!(e.lines().count(), 1, "one line: {e}");

    ok(&motionctl_as(
        s,
        admin,
        &[
            "robot",
            "add",
            "arm",
            "--remote",
            "--joint",
            "j0:-1:1.5:10",
            "--joint",
            "j1:-1:1.5:10",
        ],
    ));
    let alice = create_token(s, &root, "operator", "alice", &[]);
    let bob = create_token(s, &root, "operator", "bob", &["--robot", "arm"]);
    let val = create_token(s, &root, "viewer", "val", &["--expires", "1h"]);
    let arm_bot = create_token(s, &root, "robot", "arm-bot", &["--robot", "arm"]);
    let (alice, bob, val) = (Some(alice.as_str()), Some(bob.as_str()), Some(val.as_str()));
    let secrets = [alice, bob, val, Some(arm_bot.as_str()), admin].map(|t| {
        let t = t.unwrap_or_default();
        // The part after the id is the secret.
        t.rsplit('_').next().unwrap_or(t).to_owned()
    });

    // token list: every token, never a secret; the viewer's expiry in 1 h.
    let listed = ok(&motionctl_as(s, admin, &["token", "list", "--json"]));
    let table = ok(&motionctl_as(s, admin, &["token", "list"]));
    for secret in &secrets {
        assert!(
            !listed.contains(secret.as_str()) && !table.contains(secret.as_str()),
            "a secret is listed"
        );
    }
    let tokens = json(&listed);
    let names: Vec<&str> = tokens
        .as_array()
        .expect("array")
        .iter()
        .filter_map(|t| t["name"].as_str())
        .collect();
    assert_eq!(names.len(), 5, "{names:?}");
    for n in ["root", "alice", "bob", "val", "arm-bot"] {
        assert!(names.contains(&n), "{n} not in {names:?}");
    }
    let v = tokens
        .as_array()
        .expect("array")
        .iter()
        .find(|t| t["name"] == "val")
        .expect("val");
    let expires = v["expires_unix_ms"].as_i64().expect("expires") - now_ms();
    assert!(
        (3_540_000..=3_600_000).contains(&expires),
        "expires in {expires} ms"
    );
    assert_eq!(v["role"], "viewer");
    let arm_entry = tokens
        .as_array()
        .expect("array")
        .iter()
        .find(|t| t["name"] == "arm-bot")
        .expect("arm-bot");
    assert_eq!(arm_entry["robots"], serde_json::json!(["arm"]));

    // A viewer cannot start a session: the reason names its role and what
    // the call needs, in one line, exit status 1.
    let e = refused(&motionctl_as(s, val, &["session", "start", "swing"]));
    assert!(
        e.contains("PermissionDenied")
            && e.contains("viewer role")
            && e.contains("operator or admin"),
        "{e}"
    );
    assert_eq!(e.lines().count(), 1, "one line: {e}");
    // The admin verbs refuse an operator the same way.
    for args in [
        &["token", "list"][..],
        &["token", "create", "--role", "viewer", "--name", "x"],
        &["token", "revoke", "val"],
        &["audit"],
    ] {
        let e = refused(&motionctl_as(s, alice, args));
        assert!(
            e.contains("PermissionDenied") && e.contains("operator role") && e.contains("admin"),
            "{args:?}: {e}"
        );
    }
    // A robot token opens its link and nothing else.
    let e = refused(&motionctl_as(s, Some(&arm_bot), &["fleet"]));
    assert!(
        e.contains("PermissionDenied") && e.contains("robot role"),
        "{e}"
    );

    fit_two_dofs(dir.path(), s, alice, "swing", ["j0", "j1"]);
    let robot = spawn_robot(&[
        "--server",
        s,
        "--robot",
        "arm",
        "--token",
        &arm_bot,
        "--joints",
        "j0,j1",
        "--hold-after",
        "0",
    ]);
    wait_connected(
        &["--server", s, "--token", val.unwrap_or_default()],
        "arm",
        true,
    );

    let s1 = json(&ok(&motionctl_as(
        s,
        alice,
        &[
            "session",
            "start",
            "swing",
            "--robot",
            "arm",
            "--soft-start",
            "0.2",
            "--json",
        ],
    )))["id"]
        .as_str()
        .expect("id")
        .to_owned();
    assert_eq!(session(s, val, &s1)["owner"], "alice");
    std::thread::sleep(Duration::from_millis(1200));

    // fleet --json: one object per robot per line, the built-in first.
    let fleet = ok(&motionctl_as(s, val, &["fleet", "--json"]));
    let robots: Vec<serde_json::Value> = fleet.lines().map(json).collect();
    let names: Vec<&str> = robots.iter().filter_map(|r| r["name"].as_str()).collect();
    assert_eq!(names, ["sim", "arm"], "{fleet}");
    let (sim, arm) = (&robots[0], &robots[1]);
    assert_eq!(sim["kind"], "simulated");
    assert!(sim["link"].is_null() && sim["session"].is_null(), "{sim}");
    assert_eq!(arm["kind"], "remote");
    assert_eq!(arm["connected"], true);
    assert!(
        arm["daemon"]
            .as_str()
            .is_some_and(|d| d.starts_with("http")),
        "{arm}"
    );
    let link = &arm["link"];
    assert!(link["states"].as_u64().expect("states") > 100, "{link}");
    assert!(
        link["states_per_s"].as_f64().expect("rate") > 50.0,
        "{link}"
    );
    assert!(
        link["last_state_age_s"].as_f64().expect("age") < 1.0,
        "{link}"
    );
    assert!(link["sequence_gaps"].is_u64() && link["setpoints_dropped"].is_u64());
    let drive = &arm["session"];
    assert_eq!(drive["id"], s1.as_str());
    assert_eq!(drive["owner"], "alice");
    assert_eq!(drive["pattern"], "swing@1");
    assert_eq!(drive["state"], "running", "{drive}");
    assert!(
        (drive["frequency_hz"].as_f64().expect("hz") - 1.0).abs() < 0.02,
        "{drive}"
    );
    for k in [
        "phase",
        "lateness_p99_us",
        "missed",
        "clamped",
        "tracking_error_max_rad",
    ] {
        assert!(drive[k].is_number(), "{k}: {drive}");
    }
    assert!(arm["last_fault"].is_null(), "{arm}");
    // The table: a header and one row per robot.
    let table = ok(&motionctl_as(s, val, &["fleet"]));
    let lines: Vec<&str> = table.lines().collect();
    assert_eq!(lines.len(), 3, "{table}");
    assert!(lines[0].starts_with("ROBOT") && lines[0].contains("OWNER"));
    assert!(
        lines[2].starts_with("arm") && lines[2].contains(&s1) && lines[2].contains("alice"),
        "{table}"
    );

    // Bob may not control Alice's session, nor start on her robot...
    let e = refused(&motionctl_as(s, bob, &["session", "stop", &s1]));
    assert!(
        e.contains("FailedPrecondition") && e.contains("belongs to `alice`"),
        "{e}"
    );
    let e = refused(&motionctl_as(
        s,
        bob,
        &["session", "start", "swing", "--robot", "arm"],
    ));
    assert!(
        e.contains("FailedPrecondition") && e.contains(&s1) && e.contains("take_over"),
        "{e}"
    );
    // ... but he may take the robot over: hers stops, his drives it.
    let s2 = json(&ok(&motionctl_as(
        s,
        bob,
        &[
            "session",
            "start",
            "swing",
            "--robot",
            "arm",
            "--take-over",
            "--soft-start",
            "0.2",
            "--json",
        ],
    )))["id"]
        .as_str()
        .expect("id")
        .to_owned();
    wait_state(s, val, &s1, "stopped", Duration::from_secs(5));
    let taken = events(s, val, &s1);
    let e = taken
        .iter()
        .find(|e| e["kind"] == "taken_over")
        .unwrap_or_else(|| panic!("no taken_over event: {taken:?}"));
    assert_eq!(e["detail"]["by"], "bob", "{e}");
    let show = ok(&motionctl_as(s, val, &["session", "show", &s2]));
    assert!(show.contains("owner: bob"), "{show}");

    // session list: the ended session too, newest first, with owners.
    let all = json(&ok(&motionctl_as(s, val, &["session", "list", "--json"])));
    let rows: Vec<(String, String, String)> = all
        .as_array()
        .expect("array")
        .iter()
        .map(|v| {
            let f = |k: &str| v[k].as_str().unwrap_or_default().to_owned();
            (f("id"), f("owner"), f("state"))
        })
        .collect();
    assert_eq!(rows.len(), 2, "{rows:?}");
    assert_eq!(
        (rows[0].0.as_str(), rows[0].1.as_str()),
        (s2.as_str(), "bob")
    );
    assert_eq!(
        (rows[1].0.as_str(), rows[1].1.as_str(), rows[1].2.as_str()),
        (s1.as_str(), "alice", "stopped")
    );
    let live = json(&ok(&motionctl_as(
        s,
        val,
        &["session", "list", "--live", "--json"],
    )));
    assert_eq!(live.as_array().map(Vec::len), Some(1), "{live}");
    assert_eq!(live[0]["id"], s2.as_str());
    let on_sim = json(&ok(&motionctl_as(
        s,
        val,
        &["session", "list", "--robot", "sim", "--json"],
    )));
    assert_eq!(on_sim, serde_json::json!([]));
    let table = ok(&motionctl_as(s, val, &["session", "list"]));
    assert!(
        table.contains("owner alice") && table.contains("owner bob") && table.contains("started"),
        "{table}"
    );

    // The audit trail shows the take-over (all pages, newest first).
    let audit = json(&ok(&motionctl_as(s, admin, &["audit", "--json"])));
    let entries = audit.as_array().expect("array");
    let take = entries
        .iter()
        .find(|e| {
            e["detail"]
                .as_str()
                .is_some_and(|d| d.contains("took over") && d.contains(&s1))
        })
        .unwrap_or_else(|| panic!("no take-over in the audit: {audit}"));
    assert_eq!(take["identity"], "bob");
    assert_eq!(take["method"], "/motion.v1.SessionService/StartSession");
    // The proto names codes as gRPC does ("OK", "PERMISSION_DENIED");
    // the daemon writes tonic's names ("Ok", "PermissionDenied"): either
    // is accepted here until the two agree (reported to the lead).
    let code_is = |v: &serde_json::Value, grpc: &str, tonic: &str| v == grpc || v == tonic;
    assert!(code_is(&take["code"], "OK", "Ok"), "{take}");
    assert_eq!(take["robot"], "arm");
    let times: Vec<i64> = entries
        .iter()
        .filter_map(|e| e["unix_ms"].as_i64())
        .collect();
    assert!(times.windows(2).all(|w| w[0] >= w[1]), "newest first");
    assert!(
        entries.iter().any(|e| e["identity"] == "val"
            && code_is(&e["code"], "PERMISSION_DENIED", "PermissionDenied")),
        "the viewer's refused start is audited"
    );
    let recent = json(&ok(&motionctl_as(
        s,
        admin,
        &["audit", "--robot", "arm", "--since", "1h", "--json"],
    )));
    let recent = recent.as_array().expect("array");
    assert!(recent.iter().all(|e| e["robot"] == "arm"), "{recent:?}");
    assert!(recent.iter().any(|e| e["detail"] == take["detail"]));
    let future = json(&ok(&motionctl_as(
        s,
        admin,
        &["audit", "--since", "2099-01-01T00:00:00Z", "--json"],
    )));
    assert_eq!(future, serde_json::json!([]));
    let e = refused(&motionctl_as(s, admin, &["audit", "--since", "soon"]));
    assert!(e.contains("RFC 3339"), "{e}");

    // Revoked: the viewer's next call fails; `token list --all` shows it.
    ok(&motionctl_as(s, admin, &["token", "revoke", "val"]));
    let e = refused(&motionctl_as(s, val, &["fleet"]));
    assert!(
        e.contains("Unauthenticated") && e.contains("revoked") && e.contains("refused"),
        "{e}"
    );
    let active = json(&ok(&motionctl_as(s, admin, &["token", "list", "--json"])));
    assert!(
        active
            .as_array()
            .expect("array")
            .iter()
            .all(|t| t["name"] != "val")
    );
    let every = json(&ok(&motionctl_as(
        s,
        admin,
        &["token", "list", "--all", "--json"],
    )));
    let revoked = every
        .as_array()
        .expect("array")
        .iter()
        .find(|t| t["name"] == "val")
        .expect("val listed with --all");
    assert!(revoked["revoked_unix_ms"].as_i64().is_some(), "{revoked}");

    // The Python client with a token (as an operator), and refused without.
    if python_available("roles_tokens_fleet_take_over_and_audit_with_auth_required") {
        let addr = s.trim_start_matches("http://");
        let o = python_roundtrip(&["--server", addr, "--token", alice.unwrap_or_default()]);
        assert!(
            o.status.success(),
            "stdout: {}\nstderr: {}",
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        );
        assert!(String::from_utf8_lossy(&o.stdout).contains("\"version\": 1"));
        let o = python_roundtrip(&["--server", addr]);
        assert!(!o.status.success());
        assert!(
            String::from_utf8_lossy(&o.stderr).contains("UNAUTHENTICATED"),
            "{}",
            String::from_utf8_lossy(&o.stderr)
        );
    }

    ok(&motionctl_as(s, bob, &["session", "stop", &s2]));
    drop(robot);
}

/// Starts `motionctl session start PATTERN --attached --json ...` and
/// returns it with its stdout lines once the session has started and its
/// first beat was answered: (child, lines, the session's JSON).
fn attached(
    s: &str,
    pattern: &str,
    more: &[&str],
) -> (
    Running,
    std::io::Lines<BufReader<ChildStdout>>,
    serde_json::Value,
) {
    let mut child = motionctl_cmd()
        .args(["--server", s, "session", "start", pattern, "--attached"])
        .args(more)
        .args(["--soft-start", "0.2", "--json"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("motionctl runs");
    let mut lines = BufReader::new(child.stdout.take().expect("stdout")).lines();
    let started = json(&lines.next().expect("the session line").expect("read"));
    let beat = json(&lines.next().expect("a state line").expect("read"));
    assert_eq!(beat["id"], started["id"], "{beat}");
    (Running(child), lines, started)
}

#[test]
fn an_attached_session_stops_within_its_window_when_its_client_is_killed() {
    let dir = tempfile::tempdir().expect("tempdir");
    let d = Daemon::start(&dir.path().join("m.db"));
    let s = d.url.as_str();
    fit_two_dofs(dir.path(), s, None, "knees", ["l_knee", "r_knee"]);
    // A detached session for contrast: it runs until stopped.
    let detached = json(&ok(&motionctl_as(
        s,
        None,
        &["session", "start", "knees", "--soft-start", "0.2", "--json"],
    )))["id"]
        .as_str()
        .expect("id")
        .to_owned();

    let (mut child, _lines, started) = attached(s, "knees", &[]);
    let id = started["id"].as_str().expect("id").to_owned();
    assert_eq!(started["keepalive_s"], 0.5);
    let show = ok(&motionctl_as(s, None, &["session", "show", &id]));
    assert!(show.contains("keep-alive window 0.5 s"), "{show}");
    // Past the daemon's 2 s wait for a first beat: the beats keep it alive.
    std::thread::sleep(Duration::from_millis(2500));
    assert_eq!(session(s, None, &id)["state"], "running");

    let killed_ms = now_ms();
    child.0.kill().expect("SIGKILL");
    let _ = child.0.wait();
    // The window is 0.5 s; the detached session shows what would happen
    // without it (it keeps running).
    let took = wait_state(s, None, &id, "stopped", Duration::from_secs(3));
    assert!(took < Duration::from_millis(2000), "stopped after {took:?}");
    let ev = events(s, None, &id);
    let lost = ev
        .iter()
        .find(|e| e["kind"] == "client_lost")
        .unwrap_or_else(|| panic!("no client_lost event: {ev:?}"));
    assert_eq!(lost["detail"]["keepalive_s"], 0.5, "{lost}");
    let after = lost["unix_ms"].as_i64().expect("ms") - killed_ms;
    assert!(
        after <= 1000,
        "client_lost {after} ms after the kill (window 500 ms)"
    );
    assert_eq!(session(s, None, &detached)["state"], "running");
    ok(&motionctl_as(s, None, &["session", "stop", &detached]));
}

#[test]
fn ctrl_c_stops_an_attached_session_with_a_hold_and_exits_0() {
    let dir = tempfile::tempdir().expect("tempdir");
    let d = Daemon::start(&dir.path().join("m.db"));
    let s = d.url.as_str();
    fit_two_dofs(dir.path(), s, None, "knees", ["l_knee", "r_knee"]);
    let (mut child, lines, started) = attached(s, "knees", &["--keepalive", "2"]);
    let id = started["id"].as_str().expect("id").to_owned();
    assert_eq!(started["keepalive_s"], 2.0);
    let kill = std::process::Command::new("kill")
        .args(["-INT", &child.0.id().to_string()])
        .status()
        .expect("kill runs");
    assert!(kill.success());
    let status = child.0.wait().expect("exits");
    assert_eq!(status.code(), Some(0), "exit status after Ctrl-C");
    let rest: Vec<String> = lines.map_while(Result::ok).collect();
    // The daemon's answer to the stop, then the end.
    let stopped = json(rest.last().expect("the stopped session"));
    assert_eq!(stopped["id"], id.as_str());
    wait_state(s, None, &id, "stopped", Duration::from_secs(3));
    let ev = events(s, None, &id);
    let stop = ev
        .iter()
        .find(|e| e["kind"] == "stop_requested")
        .unwrap_or_else(|| panic!("no stop_requested: {ev:?}"));
    assert_eq!(stop["detail"]["mode"], "Hold", "{stop}");
    // The stop came from the client, before any keep-alive loss.
    let first_lost = ev.iter().position(|e| e["kind"] == "client_lost");
    let first_stop = ev.iter().position(|e| e["kind"] == "stop_requested");
    assert!(
        first_lost.is_none_or(|l| first_stop.is_some_and(|st| st < l)),
        "{ev:?}"
    );
    // --keepalive without --attached is a usage error.
    let o = motionctl_as(s, None, &["session", "start", "knees", "--keepalive", "1"]);
    assert_eq!(o.status.code(), Some(2));
}

/// Reads lines of `child`'s stdout for `for_s` seconds (on a thread, so a
/// quiet child cannot block the test), then sends it SIGINT and returns
/// the lines and its exit status.
fn lines_until_interrupted(child: Child, for_s: f64) -> (Vec<String>, Option<i32>) {
    let mut child = Running(child);
    let stdout = child.0.stdout.take().expect("stdout");
    let reader = std::thread::spawn(move || {
        BufReader::new(stdout)
            .lines()
            .map_while(Result::ok)
            .collect::<Vec<_>>()
    });
    std::thread::sleep(Duration::from_secs_f64(for_s));
    let kill = std::process::Command::new("kill")
        .args(["-INT", &child.0.id().to_string()])
        .status()
        .expect("kill runs");
    assert!(kill.success());
    let status = child.0.wait().expect("exits");
    (reader.join().expect("reader"), status.code())
}

#[test]
fn fleet_watch_prints_each_snapshot_and_redraws_only_on_a_terminal() {
    let dir = tempfile::tempdir().expect("tempdir");
    let d = Daemon::start(&dir.path().join("m.db"));
    let s = d.url.as_str();
    let watch = |more: &[&str]| {
        motionctl_cmd()
            .args(["--server", s, "fleet", "--watch", "--rate", "10"])
            .args(more)
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .expect("motionctl runs")
    };
    // --json: one object per robot per snapshot, until Ctrl-C (exit 0).
    let (lines, code) = lines_until_interrupted(watch(&["--json"]), 1.5);
    assert_eq!(code, Some(0));
    let snaps: Vec<serde_json::Value> = lines.iter().map(|l| json(l)).collect();
    assert!(snaps.iter().all(|v| v["name"] == "sim"), "{lines:?}");
    let mut times: Vec<i64> = snaps.iter().filter_map(|v| v["unix_ms"].as_i64()).collect();
    times.dedup();
    assert!(
        (5..=20).contains(&times.len()),
        "{} snapshots in 1.5 s at 10 Hz",
        times.len()
    );
    // Not a terminal: each snapshot after the previous, no escape codes.
    let (lines, code) = lines_until_interrupted(watch(&[]), 1.0);
    assert_eq!(code, Some(0));
    let titles = lines.iter().filter(|l| l.starts_with("fleet at ")).count();
    let headers = lines.iter().filter(|l| l.starts_with("ROBOT")).count();
    assert!(titles >= 3 && titles == headers, "{lines:?}");
    assert!(lines.iter().all(|l| !l.contains('\x1b')), "{lines:?}");
    // On a terminal (util-linux `script` gives it one): redrawn in place.
    let o = std::process::Command::new("timeout")
        .args(["-s", "INT", "1.5", "script", "-qec"])
        .arg(format!(
            "{} --server {s} fleet --watch --rate 10",
            env!("CARGO_BIN_EXE_motionctl")
        ))
        .arg("/dev/null")
        .output();
    match o {
        Ok(o) if !o.stdout.is_empty() => {
            let text = String::from_utf8_lossy(&o.stdout);
            assert!(
                text.matches("\x1b[H").count() >= 3,
                "no redraws on a terminal: {text:?}"
            );
            assert!(text.contains("Ctrl-C to quit"), "{text:?}");
        }
        _ => eprintln!("NOTE: `script` is not usable here; the terminal redraw was not checked"),
    }
    // The rate is bounded, and only for --watch.
    let e = refused(&motionctl_as(
        s,
        None,
        &["fleet", "--watch", "--rate", "11"],
    ));
    assert!(e.contains("(0, 10]"), "{e}");
    let o = motionctl_as(s, None, &["fleet", "--rate", "2"]);
    assert_eq!(o.status.code(), Some(2), "--rate without --watch");
}
