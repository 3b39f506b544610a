//! TLS and mutual TLS against the real daemon (`motiond --tls-cert
//! --tls-key [--tls-client-ca]`), with certificates made at test time
//! (tests/pki): `motionctl`, `motion-robot` and the Python client speak
//! it, tokens travel over it, and each kind of mistake (an untrusted
//! server, a missing client certificate, https to a plain daemon) says
//! what it is in one line, never "is it running?".

use std::time::{Duration, Instant};

use motion_server::config::AuthMode;

mod pki;
mod support;
use pki::Pki;
use support::{
    Daemon, Running, arg, bootstrap_token, create_token, motionctl_as, motionctl_cmd, ok,
    python_available, python_roundtrip, refused, robot_cmd, spawn_robot, wait_connected,
};

fn tls_config(db: &std::path::Path, pki: &Pki) -> motion_server::Config {
    let mut config = motion_server::Config::with_database(db.to_path_buf());
    config.tls_cert = Some(pki.server_cert_file.clone());
    config.tls_key = Some(pki.server_key_file.clone());
    config
}

#[test]
fn tokens_travel_over_tls_from_motionctl_motion_robot_and_python() {
    let dir = tempfile::tempdir().expect("tempdir");
    let pki = Pki::new(dir.path());
    let db = dir.path().join("m.db");
    let admin = bootstrap_token(&db, "admin", "root");
    let mut config = tls_config(&db, &pki);
    config.auth = Some(AuthMode::Required);
    let d = Daemon::start_with(config);
    let s = d.url.as_str();
    assert!(s.starts_with("https://"), "{s}");
    let ca = arg(&pki.ca);

    let tls = |token: Option<&str>, args: &[&str]| {
        let mut all = vec!["--ca-cert", ca];
        all.extend_from_slice(args);
        motionctl_as(s, token, &all)
    };
    assert!(ok(&tls(None, &["health"])).contains("SERVING"));
    // The token over TLS; host:port with a CA means https, from the
    // environment, with the options before the verb.
    let addr = s.trim_start_matches("https://");
    let o = motionctl_cmd()
        .args(["--server", addr, "robot", "list"])
        .env("MOTION_TOKEN", &admin)
        .env("MOTION_CA_CERT", ca)
        .output()
        .expect("runs");
    assert!(ok(&o).contains("sim"));
    let e = refused(&tls(None, &["robot", "list"]));
    assert!(
        e.contains("Unauthenticated") && e.contains("--token"),
        "{e}"
    );

    // The wrong CA, or none (the system's roots): a TLS failure that says
    // what to give.
    for o in [
        motionctl_as(
            s,
            Some(&admin),
            &["--ca-cert", arg(&pki.other_ca), "robot", "list"],
        ),
        motionctl_as(s, Some(&admin), &["robot", "list"]),
    ] {
        let e = refused(&o);
        assert!(
            e.contains("TLS handshake") && e.contains("--ca-cert"),
            "{e}"
        );
        assert!(!e.contains("running"), "{e}");
    }

    // The new verbs over TLS: a robot token made by `token create`.
    ok(&tls(
        Some(&admin),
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
    let mut args = vec!["--ca-cert", ca];
    args.extend_from_slice(&["--robot", "arm"]);
    let arm_bot = create_token(s, &admin, "robot", "arm-bot", &args);
    let ops = create_token(s, &admin, "operator", "ops", &["--ca-cert", ca]);

    // motion-robot links over TLS with its robot token.
    let robot = spawn_robot(&[
        "--server",
        s,
        "--ca-cert",
        ca,
        "--robot",
        "arm",
        "--token",
        &arm_bot,
        "--joints",
        "j0,j1",
    ]);
    wait_connected(
        &["--server", s, "--ca-cert", ca, "--token", &admin],
        "arm",
        true,
    );
    drop(robot);
    wait_connected(
        &["--server", s, "--ca-cert", ca, "--token", &admin],
        "arm",
        false,
    );
    // Without a token, or with a token that is not a robot's, it is
    // refused once and exits 1 with the reason; a robot that retried would
    // run until --exit-after and exit 0.
    for (token, code) in [
        (None, "Unauthenticated"),
        (Some(ops.as_str()), "PermissionDenied"),
    ] {
        let started = Instant::now();
        let mut c = robot_cmd();
        c.args([
            "--server",
            s,
            "--ca-cert",
            ca,
            "--robot",
            "arm",
            "--reconnect-after",
            "0.2",
            "--exit-after",
            "4",
        ]);
        if let Some(t) = token {
            c.args(["--token", t]);
        }
        let o = c.output().expect("motion-robot runs");
        let e = refused(&o);
        assert!(e.contains(code), "{e}");
        assert!(started.elapsed() < Duration::from_secs(4), "it retried");
    }

    if python_available("tokens_travel_over_tls_from_motionctl_motion_robot_and_python") {
        let o = python_roundtrip(&["--server", addr, "--token", &ops, "--ca-cert", ca]);
        assert!(
            o.status.success(),
            "stdout: {}\nstderr: {}",
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        );
    }
}

#[test]
fn mutual_tls_needs_the_client_certificate() {
    let dir = tempfile::tempdir().expect("tempdir");
    let pki = Pki::new(dir.path());
    let db = dir.path().join("m.db");
    let mut config = tls_config(&db, &pki);
    config.tls_client_ca = Some(pki.ca.clone());
    let d = Daemon::start_with(config);
    let s = d.url.as_str();
    let (ca, cert, key) = (arg(&pki.ca), arg(&pki.client_cert), arg(&pki.client_key));

    let o = motionctl_as(
        s,
        None,
        &[
            "--ca-cert",
            ca,
            "--client-cert",
            cert,
            "--client-key",
            key,
            "robot",
            "add",
            "arm",
            "--remote",
            "--joint",
            "j0:-1:1:10",
        ],
    );
    ok(&o);
    // Without the certificate: a TLS refusal that says what to give.
    let e = refused(&motionctl_as(s, None, &["--ca-cert", ca, "robot", "list"]));
    assert!(e.contains("client certificate"), "{e}");
    assert!(!e.contains("running"), "{e}");
    // Half an identity is a usage error before any connection.
    let e = refused(&motionctl_as(
        s,
        None,
        &["--ca-cert", ca, "--client-cert", cert, "health"],
    ));
    assert!(e.contains("--client-key is missing"), "{e}");

    // motion-robot with the certificate from the environment links.
    let robot = Running(
        robot_cmd()
            .args(["--server", s, "--robot", "arm"])
            .env("MOTION_CA_CERT", ca)
            .env("MOTION_CLIENT_CERT", cert)
            .env("MOTION_CLIENT_KEY", key)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .expect("motion-robot runs"),
    );
    wait_connected(
        &[
            "--server",
            s,
            "--ca-cert",
            ca,
            "--client-cert",
            cert,
            "--client-key",
            key,
        ],
        "arm",
        true,
    );
    drop(robot);

    if python_available("mutual_tls_needs_the_client_certificate") {
        let addr = s.trim_start_matches("https://");
        let o = python_roundtrip(&[
            "--server",
            addr,
            "--ca-cert",
            ca,
            "--client-cert",
            cert,
            "--client-key",
            key,
        ]);
        assert!(
            o.status.success(),
            "stdout: {}\nstderr: {}",
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        );
        let o = python_roundtrip(&["--server", addr, "--ca-cert", ca]);
        assert!(!o.status.success(), "served without a client certificate");
    }
}

#[test]
fn https_to_a_plain_daemon_says_it_does_not_speak_tls() {
    let dir = tempfile::tempdir().expect("tempdir");
    let d = Daemon::start(&dir.path().join("m.db"));
    let https = d.url.replacen("http://", "https://", 1);
    let e = refused(&motionctl_as(&https, None, &["health"]));
    assert!(
        e.contains("does not speak TLS") && !e.contains("running"),
        "{e}"
    );
    assert!(ok(&motionctl_as(&d.url, None, &["health"])).contains("SERVING"));
}
