//! Injected clocks: the RT loop asks a [`Clock`] for the time and to wait
//! for an absolute deadline, so tests run sessions in simulated time,
//! deterministically and as fast as the CPU allows.

use std::time::{Duration, Instant};

/// Monotonic time since the session started, and absolute waits.
pub trait Clock: Send + 'static {
    /// Time since the clock's origin.
    fn now(&self) -> Duration;
    /// Blocks until `deadline` (since the origin); returns at once if past.
    fn sleep_until(&mut self, deadline: Duration);
    /// Told once at thread start whether real-time scheduling was granted
    /// (a clock may then rely on precise OS wake-ups instead of spinning).
    fn realtime_granted(&mut self, _granted: bool) {}
}

/// Wall-clock time (`Instant`), sleeping with the OS and spinning the last
/// `spin` of each wait for precision (50 µs, or 5 µs under real-time
/// scheduling).
#[derive(Debug, Clone)]
pub struct MonotonicClock {
    origin: Instant,
    spin: Duration,
}

impl MonotonicClock {
    /// A clock starting now, spinning the last 50 µs of each wait.
    pub fn new() -> Self {
        Self {
            origin: Instant::now(),
            spin: Duration::from_micros(50),
        }
    }
}

impl MonotonicClock {
    /// The instant time zero refers to (the session's tick 0 deadline).
    pub fn origin(&self) -> Instant {
        self.origin
    }
}

impl Default for MonotonicClock {
    fn default() -> Self {
        Self::new()
    }
}

impl Clock for MonotonicClock {
    fn now(&self) -> Duration {
        self.origin.elapsed()
    }

    /// Under `SCHED_FIFO` timer wake-ups have no slack: spin only 5 µs, so
    /// many sessions do not burn a core between them.
    fn realtime_granted(&mut self, granted: bool) {
        if granted {
            self.spin = Duration::from_micros(5);
        }
    }

    fn sleep_until(&mut self, deadline: Duration) {
        let now = self.now();
        if deadline <= now {
            return;
        }
        let wait = deadline - now;
        if wait > self.spin {
            std::thread::sleep(wait - self.spin);
        }
        while self.now() < deadline {
            std::hint::spin_loop();
        }
    }
}

/// Simulated time (a test double): waiting jumps straight to the deadline,
/// and every tick's computation takes exactly `compute` of simulated time.
#[derive(Debug, Clone, Default)]
pub struct SimulatedClock {
    now: Duration,
}

impl SimulatedClock {
    /// A simulated clock at zero.
    pub fn new() -> Self {
        Self::default()
    }
}

impl Clock for SimulatedClock {
    fn now(&self) -> Duration {
        self.now
    }

    fn sleep_until(&mut self, deadline: Duration) {
        if deadline > self.now {
            self.now = deadline;
        }
    }
}
