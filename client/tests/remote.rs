//! The server verbs of `motionctl` against a real daemon on 127.0.0.1:0.

use std::process::Command;

mod support;
use support::{Daemon, motionctl, motionctl_cmd, ok};

#[test]
fn upload_fit_show_export_import_download_through_the_cli() {
    let dir = tempfile::tempdir().expect("tempdir");
    let d = Daemon::start(&dir.path().join("m.db"));
    let s = d.url.as_str();
    let walking = concat!(env!("CARGO_MANIFEST_DIR"), "/../examples/walking.csv");

    assert!(ok(&motionctl(s, &["health"])).contains("SERVING"));
    let out = ok(&motionctl(
        s,
        &[
            "demo", "upload", walking, "--name", "walk", "--tag", "gait", "--json",
        ],
    ));
    let info: serde_json::Value = serde_json::from_str(&out).expect("json");
    assert_eq!(info["samples"], 3998);
    assert_eq!(info["tags"][0], "gait");

    let out = ok(&motionctl(
        s,
        &[
            "pattern",
            "fit",
            "walk",
            "--name",
            "gait",
            "--smoothing",
            "0.02",
            "--json",
        ],
    ));
    let p: serde_json::Value = serde_json::from_str(&out).expect("json");
    assert_eq!(p["version"], 1);
    assert!((p["frequency_hz"].as_f64().expect("hz") - 0.9).abs() < 0.005);
    for dof in p["report"]["dofs"].as_array().expect("dofs") {
        assert!(dof["trajectory_nrmse"].as_f64().expect("nrmse") < 0.01);
    }

    let exported = dir.path().join("gait.json");
    ok(&motionctl(
        s,
        &[
            "pattern",
            "export",
            "gait@1",
            "-o",
            exported.to_str().expect("utf8"),
        ],
    ));
    // The exported file is the offline format: it plays offline.
    let csv = dir.path().join("r.csv");
    let o = Command::new(env!("CARGO_BIN_EXE_motionctl"))
        .args([
            "rollout",
            exported.to_str().expect("utf8"),
            "-o",
            csv.to_str().expect("utf8"),
            "--duration",
            "2",
        ])
        .output()
        .expect("runs");
    ok(&o);
    let out = ok(&motionctl(
        s,
        &[
            "pattern",
            "import",
            exported.to_str().expect("utf8"),
            "--name",
            "gait",
            "--json",
        ],
    ));
    let p: serde_json::Value = serde_json::from_str(&out).expect("json");
    assert_eq!(p["version"], 2);
    let listed = ok(&motionctl(s, &["pattern", "list"]));
    assert_eq!(listed.lines().count(), 2, "{listed}");

    let back = dir.path().join("back.csv");
    ok(&motionctl(
        s,
        &[
            "demo",
            "download",
            "walk",
            "-o",
            back.to_str().expect("utf8"),
        ],
    ));
    let original = std::fs::read_to_string(walking).expect("read");
    let downloaded = std::fs::read_to_string(&back).expect("read");
    let parse = |t: &str| -> Vec<Vec<f64>> {
        t.lines()
            .skip(1)
            .map(|l| l.split(',').map(|v| v.parse().expect("number")).collect())
            .collect()
    };
    assert_eq!(parse(&original), parse(&downloaded));

    // Errors: one line with the gRPC code, non-zero exit.
    let o = motionctl(s, &["demo", "upload", walking, "--name", "walk"]);
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("AlreadyExists"), "{e}");
    let o = motionctl(s, &["pattern", "show", "missing"]);
    assert!(String::from_utf8_lossy(&o.stderr).contains("NotFound"));
    // host:port is taken as http://host:port.
    let bare = s.trim_start_matches("http://");
    assert!(ok(&motionctl(bare, &["health"])).contains("SERVING"));
    // Nothing listens: unreachable, each cause said once.
    let o = motionctl("http://127.0.0.1:9", &["health"]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("cannot reach motiond") && e.contains("is it running?"),
        "{e}"
    );
    assert!(!e.contains("tcp connect error: tcp connect error"), "{e}");
    // A bad address is not an unreachable server.
    let o = motionctl("ftp://127.0.0.1:9", &["health"]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(
        e.contains("not a server address") && !e.contains("running"),
        "{e}"
    );

    ok(&motionctl(s, &["pattern", "rm", "gait", "--all"]));
    ok(&motionctl(s, &["demo", "rm", "walk"]));
    assert_eq!(ok(&motionctl(s, &["demo", "list"])).trim(), "");
}

#[test]
fn session_verbs_start_watch_modulate_and_stop() {
    let dir = tempfile::tempdir().expect("tempdir");
    let d = Daemon::start(&dir.path().join("m.db"));
    let s = d.url.as_str();
    let demo = dir.path().join("knees.csv");
    let mut csv = String::from("t,l_knee,r_knee\n");
    for i in 0..=6000 {
        let t = i as f64 * 1e-3;
        let w = std::f64::consts::TAU * t;
        csv.push_str(&format!(
            "{t},{},{}\n",
            0.6 + 0.4 * w.sin(),
            0.6 - 0.4 * w.sin()
        ));
    }
    std::fs::write(&demo, csv).expect("write");
    ok(&motionctl(
        s,
        &[
            "demo",
            "upload",
            demo.to_str().expect("utf8"),
            "--name",
            "knees",
        ],
    ));
    ok(&motionctl(
        s,
        &["pattern", "fit", "knees", "--name", "knees"],
    ));
    let started: serde_json::Value = serde_json::from_str(&ok(&motionctl(
        s,
        &["session", "start", "knees", "--soft-start", "0.2", "--json"],
    )))
    .expect("json");
    let id = started["id"].as_str().expect("id").to_string();
    assert_eq!(started["joints"], serde_json::json!(["l_knee", "r_knee"]));
    let out = dir.path().join("watch.csv");
    let svg = dir.path().join("watch.svg");
    ok(&motionctl(
        s,
        &[
            "session",
            "watch",
            &id,
            "--rate",
            "100",
            "--duration",
            "1",
            "-o",
            out.to_str().expect("utf8"),
            "--plot",
            svg.to_str().expect("utf8"),
        ],
    ));
    let text = std::fs::read_to_string(&out).expect("csv");
    assert!(
        text.starts_with("t,phase,energy,l_knee,r_knee,l_knee_measured,r_knee_measured\n"),
        "{text}"
    );
    assert!(text.lines().count() > 50);
    // The measured positions are the robot's, not copies of the setpoints.
    let row: Vec<f64> = text
        .lines()
        .last()
        .expect("rows")
        .split(',')
        .map(|v| v.parse().expect("number"))
        .collect();
    assert!(row[5].is_finite() && row[5] != row[3], "{row:?}");
    let plot = std::fs::read_to_string(&svg).expect("svg");
    assert!(plot.starts_with("<svg") && plot.trim_end().ends_with("</svg>"));
    for label in ["phase", "l_knee", "r_knee", "setpoint", "measured"] {
        assert!(plot.contains(label), "no `{label}` in the plot");
    }
    assert!(
        plot.contains("<polyline") || plot.contains("<path"),
        "no lines drawn"
    );
    // JSON lines carry the parameters in force.
    let lines = ok(&motionctl(
        s,
        &[
            "session",
            "watch",
            &id,
            "--rate",
            "50",
            "--duration",
            "0.3",
            "--json",
        ],
    ));
    let mut n = 0;
    for line in lines.lines() {
        let v: serde_json::Value = serde_json::from_str(line).expect("a JSON line");
        let hz = v["parameters"]["frequency_hz"].as_f64().expect("frequency");
        assert!((hz - 1.0).abs() < 0.01, "{line}");
        assert!(v["events"].is_array(), "{line}");
        n += 1;
    }
    assert!(n >= 5, "{n} samples");
    // A modulation made while a JSON watch runs shows up in that watch:
    // once, as a `modulated` event in the `events` of a sample, followed
    // by samples whose parameters head for the new frequency.
    let watch = motionctl_cmd()
        .arg("--server")
        .arg(s)
        .args([
            "session",
            "watch",
            &id,
            "--rate",
            "50",
            "--duration",
            "1.2",
            "--json",
        ])
        .stdout(std::process::Stdio::piped())
        .spawn()
        .expect("watch runs");
    std::thread::sleep(std::time::Duration::from_millis(400));
    let m: serde_json::Value = serde_json::from_str(&ok(&motionctl(
        s,
        &[
            "session",
            "modulate",
            &id,
            "--frequency",
            "1.5",
            "--ramp",
            "0.2",
            "--json",
        ],
    )))
    .expect("json");
    assert!((m["frequency_hz"].as_f64().expect("hz") - 1.5).abs() < 1e-9);
    let watched = ok(&watch.wait_with_output().expect("watch ends"));
    let samples: Vec<serde_json::Value> = watched
        .lines()
        .map(|l| serde_json::from_str(l).expect("a JSON line"))
        .collect();
    let with_event: Vec<usize> = samples
        .iter()
        .enumerate()
        .filter(|(_, v)| {
            v["events"]
                .as_array()
                .expect("events")
                .iter()
                .any(|e| e["kind"] == "modulated")
        })
        .map(|(i, _)| i)
        .collect();
    assert_eq!(with_event.len(), 1, "one `modulated` event: {watched}");
    let after = &samples[with_event[0]..];
    let last_hz = after.last().expect("samples after")["parameters"]["frequency_hz"]
        .as_f64()
        .expect("hz");
    assert!(
        (last_hz - 1.5).abs() < 1e-6,
        "the watch plays on at the new frequency: {last_hz}"
    );
    // Text answers without float noise; a perturbation starting at once
    // says "now".
    let text = ok(&motionctl(
        s,
        &[
            "session",
            "modulate",
            &id,
            "--midpoint",
            "0.1",
            "--ramp",
            "0.2",
        ],
    ));
    assert!(text.starts_with("now heading to: E0 "), "{text}");
    assert!(
        !text.contains("9999") && !text.contains("0000"),
        "noise: {text}"
    );
    let text = ok(&motionctl(
        s,
        &[
            "session",
            "perturb",
            &id,
            "--joint",
            "l_knee",
            "--duration",
            "0.3",
        ],
    ));
    assert_eq!(text.trim(), "blocking l_knee now for 0.3 s");
    std::thread::sleep(std::time::Duration::from_millis(500));
    // A block requested before the watch, starting during it, is shaded
    // in the plot with its own legend entry.
    let text = ok(&motionctl(
        s,
        &[
            "session",
            "perturb",
            &id,
            "--joint",
            "r_knee",
            "--start-in",
            "0.4",
            "--duration",
            "0.3",
        ],
    ));
    assert_eq!(text.trim(), "blocking r_knee in 0.4 s for 0.3 s");
    let blocked = dir.path().join("blocked.svg");
    ok(&motionctl(
        s,
        &[
            "session",
            "watch",
            &id,
            "--rate",
            "100",
            "--duration",
            "1.2",
            "--plot",
            blocked.to_str().expect("utf8"),
        ],
    ));
    let plot = std::fs::read_to_string(&blocked).expect("svg");
    assert!(plot.contains(">blocked: r_knee<"), "no block legend");
    assert!(
        !plot.contains(">blocked: l_knee<"),
        "the earlier block is over"
    );
    assert!(
        plot.contains(r##"fill="#ff7f0e" fill-opacity="0.18""##),
        "no block shading"
    );
    // Events: local time, then time since the start; raw in --json.
    let events = ok(&motionctl(s, &["session", "events", &id]));
    let first = events.lines().next().expect("events");
    assert!(
        first.starts_with("20") && first.contains("+0.000 s  started"),
        "{first}"
    );
    assert!(events.contains("perturbed"), "{events}");
    let raw = ok(&motionctl(s, &["session", "events", &id, "--json"]));
    let v: serde_json::Value =
        serde_json::from_str(raw.lines().next().expect("line")).expect("json");
    assert!(
        v["unix_ms"].as_i64().expect("unix ms") > 1_600_000_000_000,
        "{v}"
    );
    let o = motionctl(s, &["session", "modulate", &id, "--amplitude-scale", "5"]);
    assert!(String::from_utf8_lossy(&o.stderr).contains("FailedPrecondition"));
    ok(&motionctl(s, &["session", "stop", &id, "--mode", "hold"]));
    let mut stopped = false;
    for _ in 0..100 {
        let shown: serde_json::Value =
            serde_json::from_str(&ok(&motionctl(s, &["session", "show", &id, "--json"])))
                .expect("json");
        if shown["state"] == "stopped" {
            stopped = true;
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    assert!(stopped);
}

/// Both fits, offline and on the daemon, print the frequency analysis: the
/// summary line, then one line per DOF left out of the estimate (or
/// detrended) with its reason; `--json` carries it; `--frequency-from`
/// chooses the DOFs end to end.
#[test]
fn fit_reports_name_the_dofs_left_out_of_the_frequency_estimate() {
    let dir = tempfile::tempdir().expect("tempdir");
    let csv = dir.path().join("three.csv");
    let mut text = String::from("t,a,b,c\n");
    for i in 0..=600 {
        let t = i as f64 / 100.0;
        let w = std::f64::consts::TAU * t;
        text.push_str(&format!(
            "{t},{},{},0.3\n",
            w.sin(),
            0.5 * w.cos() + 0.2 * (2.0 * w).sin()
        ));
    }
    std::fs::write(&csv, text).expect("write");
    let csv = csv.to_str().expect("utf8");
    let offline = |args: &[&str]| {
        let o = Command::new(env!("CARGO_BIN_EXE_motionctl"))
            .arg("fit")
            .arg(csv)
            .args(args)
            .output()
            .expect("runs");
        ok(&o)
    };
    let out = dir.path().join("p.json");
    let out = out.to_str().expect("utf8");

    let text = offline(&["-o", out]);
    assert!(
        text.contains("base frequency: 1.000 Hz (confidence"),
        "{text}"
    );
    assert!(text.contains("\n  c excluded (constant): "), "{text}");
    assert!(!text.contains("  a "), "a used DOF gets no line: {text}");
    let text = offline(&["-o", out, "--frequency-from", "a"]);
    assert!(text.contains("\n  b excluded (not_selected): "), "{text}");
    let report: serde_json::Value =
        serde_json::from_str(&offline(&["-o", out, "--frequency-from", "a", "--json"]))
            .expect("json");
    let fa = &report["frequency_analysis"];
    assert!(
        fa["summary"].as_str().is_some_and(|s| s.contains("Hz")),
        "{fa}"
    );
    let b = fa["dofs"]
        .as_array()
        .expect("dofs")
        .iter()
        .find(|d| d["name"] == "b")
        .expect("b");
    assert_eq!(b["exclusion"], "not_selected", "{b}");

    let d = Daemon::start(&dir.path().join("m.db"));
    let s = d.url.as_str();
    ok(&motionctl(s, &["demo", "upload", csv, "--name", "three"]));
    let text = ok(&motionctl(
        s,
        &["pattern", "fit", "three", "--name", "three"],
    ));
    assert!(text.contains("base frequency: 1.000 Hz"), "{text}");
    assert!(text.contains("\n  c excluded (constant): "), "{text}");
    assert!(!text.contains("  b excluded"), "{text}");
    let text = ok(&motionctl(
        s,
        &[
            "pattern",
            "fit",
            "three",
            "--name",
            "three",
            "--frequency-from",
            "a",
        ],
    ));
    assert!(text.contains("base frequency: 1.000 Hz"), "{text}");
    assert!(text.contains("\n  b excluded (not_selected): "), "{text}");
    let shown = ok(&motionctl(s, &["pattern", "show", "three"]));
    assert!(shown.contains("b excluded (not_selected)"), "{shown}");
    let p: serde_json::Value =
        serde_json::from_str(&ok(&motionctl(s, &["pattern", "show", "three", "--json"])))
            .expect("json");
    let fa = &p["report"]["frequency_analysis"];
    let roles: Vec<(&str, &str)> = fa["dofs"]
        .as_array()
        .expect("dofs")
        .iter()
        .map(|d| {
            (
                d["name"].as_str().unwrap_or_default(),
                d["exclusion"].as_str().unwrap_or_default(),
            )
        })
        .collect();
    assert_eq!(
        roles,
        [("a", ""), ("b", "not_selected"), ("c", "not_selected")],
        "{fa}"
    );
    assert!(
        fa["summary"]
            .as_str()
            .is_some_and(|s| s.starts_with("1.000 Hz"))
    );
    // A DOF the demonstration does not have is refused, by name.
    let o = motionctl(
        s,
        &[
            "pattern",
            "fit",
            "three",
            "--name",
            "three",
            "--frequency-from",
            "z",
        ],
    );
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("InvalidArgument") && e.contains("`z`"), "{e}");
}
