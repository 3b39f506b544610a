//! The offline CLI verbs, run as a user would: the real binary on real files.

use std::path::Path;
use std::process::{Command, Output};

fn motionctl(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_motionctl"))
        .args(args)
        .output()
        .expect("motionctl runs")
}

fn examples() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../examples"))
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn fit_rollout_and_plot_round_trip() {
    let dir = tempfile::tempdir().expect("tempdir");
    let pattern = dir.path().join("p.json");
    let demo = examples().join("fig2.csv");
    let o = motionctl(&[
        "fit",
        demo.to_str().expect("utf8"),
        "-o",
        pattern.to_str().expect("utf8"),
        "--midpoint",
        "-1",
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).expect("json report");
    let hz = report["frequency_hz"].as_f64().expect("frequency");
    assert!((hz - 1.0).abs() < 1e-3, "{hz}");
    assert!(
        report["dofs"][0]["trajectory_nrmse"]
            .as_f64()
            .expect("nrmse")
            < 1e-3
    );

    let out = dir.path().join("r.csv");
    let o = motionctl(&[
        "rollout",
        pattern.to_str().expect("utf8"),
        "-o",
        out.to_str().expect("utf8"),
        "--duration",
        "3",
        "--amplitude-scale",
        "2",
        "--freeze",
        "1.5:2.0",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = std::fs::read_to_string(&out).expect("csv");
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("t,phase,energy,y"));
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|v| v.parse().expect("number")).collect())
        .collect();
    assert_eq!(rows.len(), 3001);
    // Amplitude × 2 around y_m = −1: the first period spans about 2 × 3.7.
    let first: Vec<f64> = rows[..1000].iter().map(|r| r[3]).collect();
    let span = first.iter().cloned().fold(f64::NEG_INFINITY, f64::max)
        - first.iter().cloned().fold(f64::INFINITY, f64::min);
    assert!((span / 3.71 - 2.0).abs() < 0.05, "span {span}");
    // E0 × 4 = 2.
    assert!((rows[500][2] - 2.0).abs() < 1e-3);

    let svg = dir.path().join("fit.svg");
    let o = motionctl(&[
        "plot",
        "fit",
        demo.to_str().expect("utf8"),
        pattern.to_str().expect("utf8"),
        "-o",
        svg.to_str().expect("utf8"),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        std::fs::read_to_string(&svg)
            .expect("svg")
            .starts_with("<svg")
    );
    let svg2 = dir.path().join("r.svg");
    let o = motionctl(&[
        "plot",
        "rollout",
        out.to_str().expect("utf8"),
        "-o",
        svg2.to_str().expect("utf8"),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
}

#[test]
fn bad_input_gets_one_clear_line_and_a_failure_exit() {
    let dir = tempfile::tempdir().expect("tempdir");
    let bad = dir.path().join("bad.csv");
    std::fs::write(&bad, "t,hip,knee\n0,0.1,0.2\n0.01,0.2,oops\n").expect("write");
    let out = dir.path().join("p.json");
    let o = motionctl(&[
        "fit",
        bad.to_str().expect("utf8"),
        "-o",
        out.to_str().expect("utf8"),
    ]);
    assert!(!o.status.success());
    let e = stderr(&o);
    assert_eq!(e.lines().count(), 1, "{e}");
    assert!(
        e.contains("bad.csv:3: column `knee`: `oops` is not a number"),
        "{e}"
    );
    assert!(!out.exists(), "no output on failure");

    // Too short for one period of the given frequency.
    std::fs::write(&bad, "t,a\n0,0\n0.1,1\n0.2,0\n0.3,-1\n0.4,0\n").expect("write");
    let o = motionctl(&[
        "fit",
        bad.to_str().expect("utf8"),
        "-o",
        out.to_str().expect("utf8"),
        "--frequency",
        "0.5",
    ]);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("at least one full period"),
        "{}",
        stderr(&o)
    );

    // A corrupt pattern file.
    std::fs::write(&out, "{\"format_version\": 7}").expect("write");
    let r = dir.path().join("r.csv");
    let o = motionctl(&[
        "rollout",
        out.to_str().expect("utf8"),
        "-o",
        r.to_str().expect("utf8"),
        "--duration",
        "1",
    ]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("not a valid pattern"), "{}", stderr(&o));
    assert!(!r.exists());

    // Missing file.
    let o = motionctl(&["fit", "/nonexistent.csv", "-o", out.to_str().expect("utf8")]);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("/nonexistent.csv: cannot read"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn walking_example_fits_within_one_percent_with_smoothing() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("w.json");
    let demo = examples().join("walking.csv");
    let o = motionctl(&[
        "fit",
        demo.to_str().expect("utf8"),
        "-o",
        out.to_str().expect("utf8"),
        "--smoothing",
        "0.02",
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).expect("json");
    assert!((report["frequency_hz"].as_f64().expect("hz") - 0.9).abs() / 0.9 < 5e-3);
    for d in report["dofs"].as_array().expect("dofs") {
        assert!(d["trajectory_nrmse"].as_f64().expect("nrmse") < 0.01, "{d}");
    }
}

#[test]
fn a_closed_stdout_pipe_ends_quietly_instead_of_panicking() {
    // `motionctl fit ... | head -0`: the reader is gone before the first
    // line is written, so every write fails with EPIPE.
    let (reader, writer) = std::io::pipe().expect("pipe");
    drop(reader);
    let dir = tempfile::tempdir().expect("tempdir");
    let pattern = dir.path().join("p.json");
    let demo = examples().join("fig2.csv");
    let o = Command::new(env!("CARGO_BIN_EXE_motionctl"))
        .args([
            "fit",
            demo.to_str().expect("utf8"),
            "-o",
            pattern.to_str().expect("utf8"),
        ])
        .stdout(writer)
        .output()
        .expect("motionctl runs");
    let err = stderr(&o);
    assert!(o.status.success(), "status {:?}: {err}", o.status);
    assert!(!err.contains("panicked"), "{err}");
    assert!(pattern.exists(), "the pattern is still written");
}

#[test]
fn offline_verbs_take_no_server_options() {
    let o = motionctl(&["--server", "127.0.0.1:50051", "figures", "--out", "x"]);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("`figures` works offline"),
        "{}",
        stderr(&o)
    );
    let o = motionctl(&[
        "rollout",
        "p.json",
        "-o",
        "r.csv",
        "--duration",
        "1",
        "--server",
        "h:1",
    ]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("--server"), "{}", stderr(&o));
    // Their help does not offer them; the server verbs' does.
    let help = |args: &[&str]| String::from_utf8_lossy(&motionctl(args).stdout).into_owned();
    assert!(!help(&["fit", "--help"]).contains("--server"));
    assert!(help(&["fit", "--help"]).contains("--json"));
    assert!(!help(&["rollout", "--help"]).contains("--json"));
    assert!(help(&["session", "watch", "--help"]).contains("--server"));
    assert!(help(&["session", "watch", "--help"]).contains("_measured"));
    // The tool's help names both halves.
    let top = help(&["--help"]);
    for word in [
        "Offline verbs",
        "Server verbs",
        "motion-robot",
        "MOTION_SERVER",
    ] {
        assert!(top.contains(word), "no `{word}` in motionctl --help");
    }
}
