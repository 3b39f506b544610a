//! What the CLI's integration tests share: the workspace's daemon harness
//! (`motion_tests`), the real `motionctl`, `motion-robot` and `motiond`
//! binaries, and the small readers of their output.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::OnceLock;
use std::time::Duration;

/// The workspace's one daemon harness, on its own runtime thread.
pub(crate) use motion_tests::BlockingDaemon as Daemon;

/// The connection variables, removed from every child so the machine's
/// environment cannot change a test.
const CONNECTION_ENV: [&str; 5] = [
    "MOTION_SERVER",
    "MOTION_TOKEN",
    "MOTION_CA_CERT",
    "MOTION_CLIENT_CERT",
    "MOTION_CLIENT_KEY",
];

/// `motionctl` with a clean connection environment.
pub(crate) fn motionctl_cmd() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_motionctl"));
    for k in CONNECTION_ENV {
        c.env_remove(k);
    }
    c
}

/// Runs `motionctl --server SERVER ARGS...`.
pub(crate) fn motionctl(server: &str, args: &[&str]) -> Output {
    motionctl_cmd()
        .arg("--server")
        .arg(server)
        .args(args)
        .output()
        .expect("motionctl runs")
}

/// Runs `motionctl --server SERVER [--token T] ARGS...`.
pub(crate) fn motionctl_as(server: &str, token: Option<&str>, args: &[&str]) -> Output {
    let mut c = motionctl_cmd();
    c.arg("--server").arg(server);
    if let Some(t) = token {
        c.arg("--token").arg(t);
    }
    c.args(args).output().expect("motionctl runs")
}

/// `motion-robot` with a clean connection environment.
pub(crate) fn robot_cmd() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_motion-robot"));
    for k in CONNECTION_ENV {
        c.env_remove(k);
    }
    c
}

/// A child process that is killed and reaped when dropped, so a failing
/// test leaves nothing running.
pub(crate) struct Running(pub(crate) Child);

impl Drop for Running {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Starts `motion-robot ARGS...` in the background (stdout and stderr
/// discarded); killed when the guard drops.
pub(crate) fn spawn_robot(args: &[&str]) -> Running {
    Running(
        robot_cmd()
            .args(args)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("motion-robot runs"),
    )
}

/// Asserts success and returns stdout.
pub(crate) fn ok(o: &Output) -> String {
    assert!(
        o.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// Asserts exit status 1 and returns stderr.
pub(crate) fn refused(o: &Output) -> String {
    let e = String::from_utf8_lossy(&o.stderr).into_owned();
    assert_eq!(
        o.status.code(),
        Some(1),
        "stdout: {}\nstderr: {e}",
        String::from_utf8_lossy(&o.stdout)
    );
    e
}

/// The one JSON value of `text`.
pub(crate) fn json(text: &str) -> serde_json::Value {
    serde_json::from_str(text).unwrap_or_else(|e| panic!("not JSON ({e}): {text}"))
}

/// The last line of `text`, as `tail -1` gives it.
pub(crate) fn last_line(text: &str) -> String {
    text.lines().last().unwrap_or_default().to_owned()
}

/// `path` as a str argument.
pub(crate) fn arg(p: &Path) -> &str {
    p.to_str().expect("utf8 path")
}

/// The daemon binary, `motiond`, beside `motionctl` in the target
/// directory; built once per test binary (`cargo build -p motion-server
/// --bin motiond`, a no-op when it is up to date: a dev-dependency's
/// binary is not built by `cargo test` itself).
pub(crate) fn motiond() -> &'static Path {
    static BIN: OnceLock<PathBuf> = OnceLock::new();
    BIN.get_or_init(|| {
        let motionctl = Path::new(env!("CARGO_BIN_EXE_motionctl"));
        let profile_dir = motionctl.parent().expect("profile directory");
        let target_dir = profile_dir.parent().expect("target directory");
        let release = profile_dir.file_name().is_some_and(|n| n == "release");
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".to_owned());
        let mut build = Command::new(cargo);
        build
            .args(["build", "-q", "-p", "motion-server", "--bin", "motiond"])
            // The workspace's manifest by its plain path: a path with `..`
            // in it makes cargo fingerprint the path crates anew, and
            // rebuild them on each alternation with other builds.
            .arg("--manifest-path")
            .arg(
                Path::new(env!("CARGO_MANIFEST_DIR"))
                    .parent()
                    .expect("workspace root")
                    .join("Cargo.toml"),
            )
            .arg("--target-dir")
            .arg(target_dir);
        if release {
            build.arg("--release");
        }
        let o = build.output().expect("cargo runs");
        assert!(
            o.status.success(),
            "cargo build -p motion-server --bin motiond failed: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        let bin = profile_dir.join(format!("motiond{}", std::env::consts::EXE_SUFFIX));
        assert!(bin.exists(), "{} missing after the build", bin.display());
        bin
    })
}

/// `motiond token create --database DB --role ROLE --name NAME`: the
/// daemon's offline bootstrap; returns the token (its last line).
pub(crate) fn bootstrap_token(db: &Path, role: &str, name: &str) -> String {
    let o = Command::new(motiond())
        .args(["token", "create", "--database"])
        .arg(db)
        .args(["--role", role, "--name", name])
        .env_remove("MOTION_CONFIG")
        .output()
        .expect("motiond runs");
    let out = ok(&o);
    let token = last_line(&out);
    assert!(
        token.starts_with("mt_") && !token.contains(' '),
        "the last line is the token alone: {out}"
    );
    token
}

/// `motionctl token create ...` as `admin`; returns the token from the
/// last line of standard output (as a script's `tail -1`).
pub(crate) fn create_token(
    server: &str,
    admin: &str,
    role: &str,
    name: &str,
    more: &[&str],
) -> String {
    let mut args = vec!["token", "create", "--role", role, "--name", name];
    args.extend_from_slice(more);
    let out = ok(&motionctl_as(server, Some(admin), &args));
    let token = last_line(&out);
    assert!(
        token.starts_with("mt_") && !token.contains(char::is_whitespace),
        "the last line is the token alone: {out}"
    );
    token
}

/// Waits (up to 10 s) until `robot show NAME --json` says `connected ==
/// want`; `conn` are the connection options.
pub(crate) fn wait_connected(conn: &[&str], name: &str, want: bool) {
    for _ in 0..200 {
        let mut args = conn.to_vec();
        args.extend_from_slice(&["robot", "show", name, "--json"]);
        let o = motionctl_cmd().args(&args).output().expect("runs");
        if o.status.success() && json(&String::from_utf8_lossy(&o.stdout))["connected"] == want {
            return;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    panic!("robot `{name}` connected != {want}");
}

/// Writes a demonstration CSV `t,<a>,<b>` (1 Hz, 6 s) and fits it on the
/// daemon into library `name` (upload and fit as `token`).
pub(crate) fn fit_two_dofs(
    dir: &Path,
    server: &str,
    token: Option<&str>,
    name: &str,
    dofs: [&str; 2],
) {
    let csv = dir.join(format!("{name}.csv"));
    let mut text = format!("t,{},{}\n", dofs[0], dofs[1]);
    for i in 0..600 {
        let t = i as f64 / 100.0;
        let w = std::f64::consts::TAU * t;
        text.push_str(&format!(
            "{t},{},{}\n",
            0.6 + 0.3 * w.sin(),
            0.6 - 0.3 * w.sin()
        ));
    }
    std::fs::write(&csv, text).expect("write csv");
    ok(&motionctl_as(
        server,
        token,
        &["demo", "upload", arg(&csv), "--name", name],
    ));
    ok(&motionctl_as(
        server,
        token,
        &["pattern", "fit", name, "--name", name],
    ));
}

/// Whether the Python client can run here (grpcio and grpcio-tools);
/// without them the caller skips its Python part and says so, unless
/// `MOTION_REQUIRE_PYTHON=1` (as in CI), which fails instead.
pub(crate) fn python_available(test: &str) -> bool {
    let have = Command::new("python3")
        .args(["-c", "import grpc, grpc_tools"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .map(|s| s.success())
        .unwrap_or(false);
    if !have {
        assert!(
            std::env::var("MOTION_REQUIRE_PYTHON").as_deref() != Ok("1"),
            "grpcio / grpcio-tools are not installed (pip install -r client/python/requirements.txt)"
        );
        eprintln!("SKIPPED the Python part of {test}: grpcio not installed");
    }
    have
}

/// Runs `client/python/roundtrip.py ARGS...`.
pub(crate) fn python_roundtrip(args: &[&str]) -> Output {
    Command::new("python3")
        .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/python/roundtrip.py"))
        .args(args)
        .env_remove("MOTION_TOKEN")
        .env_remove("MOTION_CA_CERT")
        .env_remove("MOTION_CLIENT_CERT")
        .env_remove("MOTION_CLIENT_KEY")
        .output()
        .expect("python3 runs")
}
