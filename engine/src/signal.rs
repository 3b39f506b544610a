//! A wake-up from the RT thread to a remote robot's link task, so a
//! setpoint is forwarded as soon as it is written instead of at the link
//! side's next poll.
//!
//! On Linux a [`LinkSignal`] is an `eventfd(2)` created with
//! `EFD_NONBLOCK | EFD_CLOEXEC`. The RT side's [`notify`](LinkSignal::notify)
//! is one `write(2)` of 1 to it: a system call that never blocks (the fd is
//! non-blocking), allocates nothing and takes no user-space lock. The link
//! side waits for the fd to become readable — with
//! `tokio::io::unix::AsyncFd` in the daemon (the type is [`AsFd`] and
//! [`AsRawFd`]), or [`wait`](LinkSignal::wait) (`poll(2)`) on a plain
//! thread — then [`drain`](LinkSignal::drain)s it (one non-blocking
//! `read(2)` that resets the counter) *before* taking the setpoints, so a
//! setpoint written meanwhile leaves the fd readable again and is never
//! missed:
//!
//! ```text
//! loop {
//!     let mut ready = async_fd.readable().await?;
//!     signal.drain();
//!     ready.clear_ready();
//!     while ends.pop_setpoint(&mut sp) { send(sp) }
//! }
//! ```
//!
//! Elsewhere [`LinkSignal::new`] fails with `Unsupported` and the link side
//! polls the setpoint ring as before
//! ([`RemoteLinkEnds::signal`](crate::RemoteLinkEnds::signal) is `None`).

use std::io;
use std::time::Duration;

#[cfg(target_os = "linux")]
use std::os::fd::{AsFd, AsRawFd, BorrowedFd, OwnedFd, RawFd};

/// The RT thread's wake-up for a link task (see the module docs).
#[derive(Debug)]
pub struct LinkSignal {
    #[cfg(target_os = "linux")]
    fd: OwnedFd,
}

#[cfg(target_os = "linux")]
impl LinkSignal {
    /// A signal with nothing pending. Fails only when the process is out
    /// of file descriptors (or memory).
    pub fn new() -> io::Result<Self> {
        use rustix::event::{EventfdFlags, eventfd};
        let fd = eventfd(0, EventfdFlags::NONBLOCK | EventfdFlags::CLOEXEC)?;
        Ok(Self { fd })
    }

    /// Wakes the waiter: one non-blocking `write(2)` of 1. Safe on the RT
    /// thread (no allocation, no lock, never blocks). A counter at its
    /// maximum (`EAGAIN`) is already readable, so that error is ignored; so
    /// is any other, as a lost wake-up only costs the link side its next
    /// poll, never the RT thread.
    pub fn notify(&self) {
        let _ = rustix::io::write(&self.fd, &1u64.to_ne_bytes());
    }

    /// Takes the notifications since the last drain (0: none) and makes the
    /// fd unreadable until the next [`notify`](Self::notify). Never blocks.
    pub fn drain(&self) -> u64 {
        let mut count = [0u8; 8];
        match rustix::io::read(&self.fd, &mut count[..]) {
            Ok(8) => u64::from_ne_bytes(count),
            _ => 0,
        }
    }

    /// Blocks the calling thread (never the RT thread) until a notification
    /// is pending or `timeout` passes (`poll(2)`); true when one is
    /// pending. Does not drain.
    pub fn wait(&self, timeout: Duration) -> io::Result<bool> {
        use rustix::event::{PollFd, PollFlags, Timespec, poll};
        let timeout = Timespec {
            tv_sec: i64::try_from(timeout.as_secs()).unwrap_or(i64::MAX),
            tv_nsec: i64::from(timeout.subsec_nanos()),
        };
        let mut fds = [PollFd::new(&self.fd, PollFlags::IN)];
        match poll(&mut fds, Some(&timeout)) {
            Ok(n) => Ok(n > 0 && fds[0].revents().contains(PollFlags::IN)),
            Err(rustix::io::Errno::INTR) => Ok(false),
            Err(e) => Err(e.into()),
        }
    }
}

#[cfg(target_os = "linux")]
impl AsFd for LinkSignal {
    fn as_fd(&self) -> BorrowedFd<'_> {
        self.fd.as_fd()
    }
}

#[cfg(target_os = "linux")]
impl AsRawFd for LinkSignal {
    fn as_raw_fd(&self) -> RawFd {
        self.fd.as_raw_fd()
    }
}

/// Without `eventfd(2)` there is no signal: the link side polls.
#[cfg(not(target_os = "linux"))]
impl LinkSignal {
    /// Always `Unsupported` on this platform.
    pub fn new() -> io::Result<Self> {
        Err(io::Error::new(
            io::ErrorKind::Unsupported,
            "no eventfd on this platform: poll the setpoint ring",
        ))
    }

    /// Never called (no signal can be made here).
    pub fn notify(&self) {}

    /// Never called (no signal can be made here).
    pub fn drain(&self) -> u64 {
        0
    }

    /// Never called (no signal can be made here).
    pub fn wait(&self, _timeout: Duration) -> io::Result<bool> {
        Ok(false)
    }
}

#[cfg(all(test, target_os = "linux"))]
mod tests {
    use super::*;
    use std::sync::Arc;

    #[test]
    fn a_notify_wakes_a_thread_waiting_in_poll() {
        let signal = Arc::new(LinkSignal::new().expect("eventfd"));
        assert!(
            !signal.wait(Duration::from_millis(20)).expect("poll"),
            "nothing pending: the wait times out"
        );
        assert_eq!(signal.drain(), 0);
        let (started_tx, started_rx) = std::sync::mpsc::channel();
        let waiter = {
            let signal = signal.clone();
            std::thread::spawn(move || {
                let _ = started_tx.send(());
                // Generous: only a missing wake-up reaches it.
                let woke = signal.wait(Duration::from_secs(30)).expect("poll");
                (woke, signal.drain())
            })
        };
        started_rx.recv().expect("waiter started");
        signal.notify();
        signal.notify();
        let (woke, drained) = waiter.join().expect("waiter");
        assert!(woke, "the notify woke the waiter");
        // The waiter may have drained between the two notifies.
        assert!((1..=2).contains(&drained), "{drained}");
        let later = signal.drain();
        assert_eq!(drained + later, 2, "every notify counted once");
        assert!(
            !signal.wait(Duration::ZERO).expect("poll"),
            "drained: not readable"
        );
    }
}
