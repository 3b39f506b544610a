//! systemd's service notifications (`sd_notify(3)`), for `Type=notify`
//! units: `READY=1` once the daemon serves, `WATCHDOG=1` every half of
//! `WatchdogSec` from the async runtime (a wedged runtime stops pinging
//! and systemd restarts it), `STOPPING=1` when a stop begins. Without
//! `NOTIFY_SOCKET` in the environment (not started by systemd; tests in
//! process) nothing is sent.
//!
//! The protocol is one datagram of `KEY=VALUE` lines to the Unix socket
//! named by `NOTIFY_SOCKET` (a path, or `@name` for an abstract socket).

use std::io;
use std::os::unix::net::{SocketAddr, UnixDatagram};
use std::time::Duration;

/// A connection to systemd's notification socket.
#[derive(Debug)]
pub struct Notifier {
    socket: UnixDatagram,
}

impl Notifier {
    /// The socket `NOTIFY_SOCKET` names; `None` without it (logged when
    /// it is set but unusable).
    pub fn from_env() -> Option<Self> {
        let path = std::env::var_os("NOTIFY_SOCKET")?;
        match Self::connect(&path) {
            Ok(n) => Some(n),
            Err(e) => {
                tracing::warn!(socket = ?path, error = %e, "NOTIFY_SOCKET is set but unusable: systemd is not told when motiond is ready");
                None
            }
        }
    }

    /// Connects to the notification socket at `path` (`@name`: abstract).
    pub fn connect(path: &std::ffi::OsStr) -> io::Result<Self> {
        use std::os::unix::ffi::OsStrExt;
        let bytes = path.as_bytes();
        let addr = match bytes.strip_prefix(b"@") {
            #[cfg(target_os = "linux")]
            Some(name) => {
                use std::os::linux::net::SocketAddrExt;
                SocketAddr::from_abstract_name(name)?
            }
            #[cfg(not(target_os = "linux"))]
            Some(_) => {
                return Err(io::Error::new(
                    io::ErrorKind::Unsupported,
                    "abstract sockets need Linux",
                ));
            }
            None => SocketAddr::from_pathname(path)?,
        };
        let socket = UnixDatagram::unbound()?;
        socket.connect_addr(&addr)?;
        // A datagram to systemd never waits in practice; never block the
        // runtime if it would.
        socket.set_nonblocking(true)?;
        Ok(Self { socket })
    }

    /// Sends one notification (`READY=1`, ...); a failure is logged.
    pub fn send(&self, state: &str) {
        if let Err(e) = self.socket.send(state.as_bytes()) {
            tracing::warn!(error = %e, state, "systemd notification not sent");
        }
    }
}

/// The watchdog period systemd asks this process for (`WATCHDOG_USEC`,
/// when `WATCHDOG_PID` is absent or names this process).
pub fn watchdog_period() -> Option<Duration> {
    let usec: u64 = std::env::var("WATCHDOG_USEC").ok()?.parse().ok()?;
    if let Ok(pid) = std::env::var("WATCHDOG_PID")
        && pid.parse::<u32>().ok()? != std::process::id()
    {
        return None;
    }
    (usec > 0).then(|| Duration::from_micros(usec))
}

/// Pings the watchdog every half `period` from the runtime until the
/// task is dropped.
pub fn spawn_watchdog(
    notifier: std::sync::Arc<Notifier>,
    period: Duration,
) -> tokio::task::JoinHandle<()> {
    tokio::spawn(async move {
        let mut every = tokio::time::interval(period / 2);
        loop {
            every.tick().await;
            notifier.send("WATCHDOG=1");
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn notifications_reach_a_path_socket_as_datagrams() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("notify.sock");
        let systemd = UnixDatagram::bind(&path).expect("bind");
        let n = Notifier::connect(path.as_os_str()).expect("connect");
        n.send("READY=1\nSTATUS=serving");
        let mut buf = [0u8; 64];
        let len = systemd.recv(&mut buf).expect("recv");
        assert_eq!(&buf[..len], b"READY=1\nSTATUS=serving");
        assert!(Notifier::connect(std::ffi::OsStr::new("/nonexistent/sock")).is_err());
    }
}
