//! Access control from the client side: `motionctl` and `motion-robot`
//! send `authorization: Bearer <token>` on every call, speak TLS
//! (`https://`, `--ca-cert`) and mutual TLS (`--client-cert`,
//! `--client-key`), and a refused call prints its reason and exits
//! non-zero. The daemon does not check tokens yet, so these run against
//! a fake server (tests/fake) with certificates made here.

use std::process::{Command, Output};

mod fake;
use fake::{Fake, Options, Pki};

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
fn the_token_travels_over_tls_and_a_refusal_exits_non_zero_with_its_reason() {
    let dir = tempfile::tempdir().expect("tempdir");
    let pki = Pki::new(dir.path());
    let server = Fake::start(Options {
        tls: Some((pki.server_cert.clone(), pki.server_key.clone())),
        token: Some(TOKEN.into()),
        ..Options::default()
    });
    let https = server.url(true);

    // https with the CA and the token: served, and the token arrived.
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
    assert!(stdout(&o).contains("SERVING"), "{}", stdout(&o));
    assert_eq!(
        server
            .seen
            .lock()
            .expect("lock")
            .authorization
            .last()
            .map(String::as_str),
        Some("Bearer s3cret-t0ken")
    );

    // The same from the environment, with host:port (TLS implied by the CA)
    // and the options before the verb.
    let addr = server.addr.to_string();
    let o = motionctl(
        &["--server", &addr, "health"],
        &[("MOTION_TOKEN", TOKEN), ("MOTION_CA_CERT", path(&pki.ca))],
    );
    assert!(o.status.success(), "{}", stderr(&o));

    // No token: refused, the server's reason and what to do, status 1.
    let o = motionctl(
        &["health", "--server", &https, "--ca-cert", path(&pki.ca)],
        &[],
    );
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(
        e.contains("Unauthenticated")
            && e.contains("missing or unknown token")
            && e.contains("--token"),
        "{e}"
    );
    assert_eq!(e.lines().count(), 1, "one line: {e}");
    // A wrong token: refused too.
    let o = motionctl(
        &[
            "health",
            "--server",
            &https,
            "--ca-cert",
            path(&pki.ca),
            "--token",
            "nope",
        ],
        &[],
    );
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("the token was refused"),
        "{}",
        stderr(&o)
    );

    // The wrong CA: a TLS failure that says so, not "is it running?".
    let o = motionctl(
        &[
            "health",
            "--server",
            &https,
            "--ca-cert",
            path(&pki.other_ca),
            "--token",
            TOKEN,
        ],
        &[],
    );
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(
        e.contains("TLS handshake") && e.contains("--ca-cert"),
        "{e}"
    );
    assert!(!e.contains("running"), "{e}");

    // motion-robot: the same token over TLS links; without it, it is
    // refused once (no retry) and exits 1 with the reason.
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
    assert_eq!(
        server.seen.lock().expect("lock").states.len(),
        1,
        "linked once"
    );
    let calls = server.seen.lock().expect("lock").authorization.len();
    let started = std::time::Instant::now();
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
            // A robot that retried would end here, with status 0.
            "--exit-after",
            "4",
        ],
        &[],
    );
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("Unauthenticated"), "{}", stderr(&o));
    assert!(started.elapsed() < std::time::Duration::from_secs(5));
    assert_eq!(
        server.seen.lock().expect("lock").authorization.len(),
        calls + 1,
        "refused once, not retried"
    );
}

#[test]
fn mutual_tls_needs_the_client_certificate() {
    let dir = tempfile::tempdir().expect("tempdir");
    let pki = Pki::new(dir.path());
    let server = Fake::start(Options {
        tls: Some((pki.server_cert.clone(), pki.server_key.clone())),
        client_ca: Some(pki.ca_pem.clone()),
        ..Options::default()
    });
    let https = server.url(true);
    let o = motionctl(
        &[
            "health",
            "--server",
            &https,
            "--ca-cert",
            path(&pki.ca),
            "--client-cert",
            path(&pki.client_cert),
            "--client-key",
            path(&pki.client_key),
        ],
        &[],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    // Also from the environment, for motion-robot.
    let o = robot(
        &["--server", &https, "--robot", "arm", "--exit-after", "0.3"],
        &[
            ("MOTION_CA_CERT", path(&pki.ca)),
            ("MOTION_CLIENT_CERT", path(&pki.client_cert)),
            ("MOTION_CLIENT_KEY", path(&pki.client_key)),
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(server.seen.lock().expect("lock").states.len(), 1, "linked");

    let o = motionctl(
        &["health", "--server", &https, "--ca-cert", path(&pki.ca)],
        &[],
    );
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(e.contains("client certificate"), "{e}");
    assert!(!e.contains("running"), "{e}");
    // Half an identity is a usage error before any connection.
    let o = motionctl(
        &[
            "health",
            "--server",
            &https,
            "--client-cert",
            path(&pki.client_cert),
        ],
        &[],
    );
    assert!(
        stderr(&o).contains("--client-key is missing"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn https_to_a_plain_server_says_it_does_not_speak_tls() {
    let server = Fake::start(Options::default());
    let o = motionctl(&["health", "--server", &server.url(true)], &[]);
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(
        e.contains("does not speak TLS") && !e.contains("running"),
        "{e}"
    );
    // And plain http to it works, with no token sent.
    let o = motionctl(&["health", "--server", &server.url(false)], &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        server
            .seen
            .lock()
            .expect("lock")
            .authorization
            .last()
            .map(String::as_str),
        Some("")
    );
}
