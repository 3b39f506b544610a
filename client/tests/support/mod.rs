//! What the CLI's integration tests share: a real daemon on 127.0.0.1:0
//! and the real `motionctl` binary.

use std::path::Path;
use std::process::{Command, Output};

/// Runs motiond (in-process, on its own runtime thread) until dropped.
pub(crate) struct Daemon {
    pub(crate) url: String,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Daemon {
    pub(crate) fn start(db: &Path) -> Self {
        let config = motion_server::Config::with_database(db.to_path_buf());
        let (tx, rx) = tokio::sync::oneshot::channel::<()>();
        let (addr_tx, addr_rx) = std::sync::mpsc::channel();
        let thread = std::thread::spawn(move || {
            let rt = tokio::runtime::Runtime::new().expect("runtime");
            rt.block_on(async move {
                let listener = tokio::net::TcpListener::bind("127.0.0.1:0")
                    .await
                    .expect("bind");
                addr_tx
                    .send(listener.local_addr().expect("addr"))
                    .expect("send addr");
                motion_server::serve(config, listener, async {
                    let _ = rx.await;
                })
                .await
                .expect("serve");
            });
        });
        let addr = addr_rx.recv().expect("daemon started");
        Self {
            url: format!("http://{addr}"),
            stop: Some(tx),
            thread: Some(thread),
        }
    }
}

impl Drop for Daemon {
    fn drop(&mut self) {
        if let Some(s) = self.stop.take() {
            let _ = s.send(());
        }
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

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
