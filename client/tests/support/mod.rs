//! What the CLI's integration tests share: the workspace's daemon harness
//! (`motion_tests`) and the real `motionctl` binary.

use std::process::{Command, Output};

/// The workspace's one daemon harness, on its own runtime thread.
pub(crate) use motion_tests::BlockingDaemon as Daemon;

/// Runs `motionctl --server SERVER ARGS...`.
pub(crate) fn motionctl(server: &str, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_motionctl"))
        .arg("--server")
        .arg(server)
        .args(args)
        .output()
        .expect("motionctl runs")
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
