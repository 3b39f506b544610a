//! The files in `deploy/` against the real binary: the systemd unit
//! passes `systemd-analyze verify` (where it is installed), and `motiond`
//! speaks the unit's `Type=notify` protocol: `READY=1` once it serves,
//! watchdog pings at half the period systemd gives, `STOPPING=1` on
//! SIGTERM, then a clean exit.
#![allow(clippy::unwrap_used)]

use std::os::unix::net::UnixDatagram;
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

fn deploy() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy")
}

/// The shipped unit.
fn unit() -> String {
    std::fs::read_to_string(deploy().join("motiond.service")).unwrap()
}

#[test]
fn the_unit_sets_what_a_months_long_deployment_needs() {
    let unit = unit();
    for key in [
        "Type=notify",
        "WatchdogSec=",
        "User=motion",
        "StateDirectory=motion",
        "Restart=on-failure",
        "LimitRTPRIO=",
        "LimitMEMLOCK=",
    ] {
        assert!(
            unit.lines().any(|l| l.starts_with(key)),
            "the unit sets {key}"
        );
    }
}

#[test]
#[cfg_attr(
    not(have_systemd_analyze),
    ignore = "systemd-analyze is not installed (Debian package systemd)"
)]
fn the_unit_passes_systemd_analyze_verify() {
    // verify checks that ExecStart's binary exists: point it at this
    // build and at the shipped configuration.
    let unit = unit()
        .replace("/usr/local/bin/motiond", env!("CARGO_BIN_EXE_motiond"))
        .replace(
            "/etc/motion/motiond.toml",
            deploy().join("motiond.toml").to_str().unwrap(),
        );
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("motiond.service");
    std::fs::write(&path, unit).unwrap();
    let o = Command::new("systemd-analyze")
        .arg("verify")
        .arg(&path)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "systemd-analyze verify: {stderr}");
    assert!(stderr.trim().is_empty(), "warnings: {stderr}");
}

/// The next notification within `within`.
fn next(socket: &UnixDatagram, within: Duration) -> String {
    socket.set_read_timeout(Some(within)).unwrap();
    let mut buf = [0u8; 512];
    let n = socket.recv(&mut buf).expect("a notification in time");
    String::from_utf8_lossy(&buf[..n]).into_owned()
}

#[test]
fn motiond_notifies_ready_pings_the_watchdog_and_says_when_it_stops() {
    let dir = tempfile::tempdir().unwrap();
    let sock = dir.path().join("notify.sock");
    let systemd = UnixDatagram::bind(&sock).unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_motiond"))
        .args(["--listen", "127.0.0.1:0", "--database"])
        .arg(dir.path().join("m.db"))
        .env("NOTIFY_SOCKET", &sock)
        .env("WATCHDOG_USEC", "200000")
        .env_remove("WATCHDOG_PID")
        .env_remove("MOTION_CONFIG")
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let ready = next(&systemd, Duration::from_secs(30));
    assert!(ready.starts_with("READY=1\n"), "{ready}");
    assert!(
        ready.contains("STATUS=serving gRPC on 127.0.0.1:"),
        "{ready}"
    );
    // Pings every 0.1 s for a 0.2 s watchdog.
    let start = Instant::now();
    for _ in 0..5 {
        assert_eq!(next(&systemd, Duration::from_secs(2)), "WATCHDOG=1");
    }
    let took = start.elapsed();
    assert!(
        took >= Duration::from_millis(350) && took < Duration::from_secs(2),
        "5 pings in {took:?}"
    );
    let kill = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(kill.success());
    let stopping = loop {
        let n = next(&systemd, Duration::from_secs(5));
        if n != "WATCHDOG=1" {
            break n;
        }
    };
    assert!(stopping.starts_with("STOPPING=1"), "{stopping}");
    let status = child.wait().unwrap();
    assert!(status.success(), "{status}");
}
