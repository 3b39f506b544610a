//! What only a fake server can show of the client side of access
//! control (tests/fake records every call): the exact `authorization:
//! Bearer <token>` header that `motionctl` and `motion-robot` send, from a
//! flag or `MOTION_TOKEN`, and that `motion-robot` makes exactly one call
//! when it is refused (no retry). Everything the real daemon can show
//! (tokens, roles, TLS, mutual TLS, the wording of each refusal) is tested
//! against it in `fleet_cli.rs` and `tls.rs`.

use std::process::{Command, Output};

mod fake;
mod pki;
use fake::{Fake, Options};
use pki::Pki;

const TOKEN: &str = "s3cret-t0ken";

fn motionctl(args: &[&str], env: &[(&str, &str)]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_motionctl"))
        .args(args)
        .env_remove("MOTION_SERVER")
        .env_remove("MOTION_TOKEN")
        .env_remove("MOTION_CA_CERT")
        .env_remove("MOTION_CLIENT_CERT")
        .env_remove("MOTION_CLIENT_KEY")
        .envs(env.iter().copied())
        .output()
        .expect("motionctl runs")
}

fn robot(args: &[&str], env: &[(&str, &str)]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_motion-robot"))
        .args(args)
        .env_remove("MOTION_TOKEN")
        .envs(env.iter().copied())
        .output()
        .expect("motion-robot runs")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn path(p: &std::path::Path) -> &str {
    p.to_str().expect("utf8")
}

#[test]
fn the_bearer_header_is_sent_as_given_and_a_refused_robot_calls_once() {
    let dir = tempfile::tempdir().expect("tempdir");
    let pki = Pki::new(dir.path());
    let server = Fake::start(Options {
        tls: Some((pki.server_cert.clone(), pki.server_key.clone())),
        token: Some(TOKEN.into()),
        ..Options::default()
    });
    let https = server.url(true);
    let last_header = || {
        server
            .seen
            .lock()
            .expect("lock")
            .authorization
            .last()
            .cloned()
    };

    // From the flag, and from MOTION_TOKEN with the options before the verb.
    let o = motionctl(
        &[
            "health",
            "--server",
            &https,
            "--ca-cert",
            path(&pki.ca),
            "--token",
            TOKEN,
        ],
        &[],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(last_header().as_deref(), Some("Bearer s3cret-t0ken"));
    let addr = server.addr.to_string();
    let o = motionctl(
        &["--server", &addr, "health"],
        &[("MOTION_TOKEN", TOKEN), ("MOTION_CA_CERT", path(&pki.ca))],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(last_header().as_deref(), Some("Bearer s3cret-t0ken"));
    // Without a token no header at all.
    let o = motionctl(
        &["health", "--server", &https, "--ca-cert", path(&pki.ca)],
        &[],
    );
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert_eq!(last_header().as_deref(), Some(""));

    // motion-robot: linked with the token from the environment...
    let o = robot(
        &[
            "--server",
            &https,
            "--ca-cert",
            path(&pki.ca),
            "--robot",
            "arm",
            "--exit-after",
            "0.5",
        ],
        &[("MOTION_TOKEN", TOKEN)],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stdout(&o).contains("round trip state -> setpoint: median"),
        "{}",
        stdout(&o)
    );
    assert_eq!(last_header().as_deref(), Some("Bearer s3cret-t0ken"));
    // ... and without it refused by exactly one call, not retried.
    let calls = server.seen.lock().expect("lock").authorization.len();
    let o = robot(
        &[
            "--server",
            &https,
            "--ca-cert",
            path(&pki.ca),
            "--robot",
            "arm",
            "--reconnect-after",
            "0.2",
            "--exit-after",
            "4",
        ],
        &[],
    );
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("Unauthenticated"), "{}", stderr(&o));
    assert_eq!(
        server.seen.lock().expect("lock").authorization.len(),
        calls + 1,
        "refused once, not retried"
    );
}
