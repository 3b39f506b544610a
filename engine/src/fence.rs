//! Self-fencing of a remote robot's session: the RT thread stops driving a
//! robot the moment this daemon can no longer prove it holds the robot's
//! lease, whatever the async side is doing.
//!
//! Several daemons share one database and a remote robot is driven by the
//! daemon whose lease row names it (see `ARCHITECTURE.md`, "Several
//! daemons"). Another daemon may take the robot once the lease has expired
//! in the database. A daemon cut off from the database (network partition,
//! database down, its runtime stalled) cannot renew, so it must stop on its
//! own before that: a [`LeaseFence`] holds the monotonic instant until which
//! the last successful renewal is good, the daemon's heartbeat moves it on,
//! and the RT thread compares it with the clock at every tick. Past it the
//! session holds (cause `lease_expired`) and no setpoint is queued towards
//! the robot; a later renewal of the same lease (nobody else took it: the
//! epoch did not change) lets the session resume through its blend.
//!
//! The check is one atomic load and one `Instant::now()` (`clock_gettime`
//! through the vDSO: no system call, no lock, no allocation). It reads the
//! real monotonic clock, not the session's injected one: a lease is a
//! promise in real time.

use std::sync::OnceLock;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

/// The process-wide origin of fence times.
static ORIGIN: OnceLock<Instant> = OnceLock::new();

/// `at` as nanoseconds since [`ORIGIN`] (0 before it, saturating).
fn ns_since_origin(at: Instant) -> u64 {
    let origin = *ORIGIN.get_or_init(Instant::now);
    at.saturating_duration_since(origin)
        .as_nanos()
        .try_into()
        .unwrap_or(u64::MAX)
}

/// Until when this daemon may drive one robot (shared by the daemon's
/// lease bookkeeping and the RT thread driving the robot).
#[derive(Debug)]
pub struct LeaseFence {
    /// Nanoseconds since [`ORIGIN`]; driving is allowed strictly before.
    until_ns: AtomicU64,
}

impl LeaseFence {
    /// A fence open until `until`.
    pub fn until(until: Instant) -> Self {
        Self {
            until_ns: AtomicU64::new(ns_since_origin(until)),
        }
    }

    /// Moves the deadline to `until` (a renewal). Never moves it back: a
    /// renewal that was started earlier but finished later proves less.
    pub fn renew(&self, until: Instant) {
        self.until_ns
            .fetch_max(ns_since_origin(until), Ordering::AcqRel);
    }

    /// Closes the fence now (the lease is known lost to another daemon).
    pub fn close(&self) {
        self.until_ns.store(0, Ordering::Release);
    }

    /// True while driving is allowed at `now`.
    pub fn is_open_at(&self, now: Instant) -> bool {
        ns_since_origin(now) < self.until_ns.load(Ordering::Acquire)
    }

    /// True while driving is allowed now (the RT thread's check).
    pub fn is_open(&self) -> bool {
        self.is_open_at(Instant::now())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn open_until_the_deadline_then_closed() {
        let t0 = Instant::now();
        let f = LeaseFence::until(t0 + Duration::from_millis(100));
        assert!(f.is_open_at(t0));
        assert!(f.is_open_at(t0 + Duration::from_millis(99)));
        assert!(!f.is_open_at(t0 + Duration::from_millis(100)));
        f.renew(t0 + Duration::from_millis(200));
        assert!(f.is_open_at(t0 + Duration::from_millis(150)));
    }

    #[test]
    fn renewals_never_move_it_back_and_close_wins() {
        let t0 = Instant::now();
        let f = LeaseFence::until(t0 + Duration::from_millis(200));
        f.renew(t0 + Duration::from_millis(50));
        assert!(f.is_open_at(t0 + Duration::from_millis(150)));
        f.close();
        assert!(!f.is_open_at(t0));
        assert!(!f.is_open());
        f.renew(t0 + Duration::from_secs(3600));
        assert!(f.is_open());
    }
}
