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
    /// Robot-paced wait: blocks until `deadline`, but returns as soon as
    /// `arrivals` has a fresh measurement at or after `earliest` (a
    /// measurement already waiting at `earliest` returns at once). Returns
    /// true when an arrival ended the wait. Default: a clock that cannot
    /// wait on arrivals sleeps until `deadline` (and returns false).
    fn wait_paced(
        &mut self,
        earliest: Duration,
        deadline: Duration,
        arrivals: &mut dyn Arrivals,
    ) -> bool {
        let _ = (earliest, arrivals);
        self.sleep_until(deadline);
        false
    }
}

/// A backend's news that a measurement arrived, so a tick can start on it
/// instead of at its deadline (robot-paced ticks, see
/// [`SessionConfig::pace_early`](crate::SessionConfig::pace_early)).
/// Called by the RT thread between ticks only.
pub trait Arrivals {
    /// True when a fresh measurement is waiting to be read. Cheap (a look
    /// at the measurement queue, no system call): the spin before a
    /// deadline calls it in a loop.
    fn pending(&self) -> bool;
    /// Blocks until a measurement may be waiting or `timeout` has passed.
    /// Clears the wake-up and checks [`pending`](Self::pending) before it
    /// blocks, so an arrival just before the call is never slept through.
    fn wait(&mut self, timeout: Duration);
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

    /// Blocks on `arrivals` (`poll(2)` on the robot's eventfd) from now
    /// until one is pending or the last `spin` before `deadline`, which it
    /// spins while still checking for an arrival. The window's opening is
    /// not a wake-up of its own: a state that arrives before `earliest`
    /// (a robot sending in a burst) wakes the thread, which then sleeps to
    /// `earliest` and starts the tick; in steady state the thread wakes
    /// once per tick, as without pacing.
    fn wait_paced(
        &mut self,
        earliest: Duration,
        deadline: Duration,
        arrivals: &mut dyn Arrivals,
    ) -> bool {
        let start_tick = |clock: &Self| {
            let now = clock.now();
            if earliest > now {
                std::thread::sleep(earliest - now);
            }
            true
        };
        loop {
            // A tick already late is the clock's, whatever is waiting.
            let now = self.now();
            if now >= deadline {
                return false;
            }
            if arrivals.pending() {
                return start_tick(self);
            }
            let left = deadline - now;
            if left <= self.spin {
                break;
            }
            arrivals.wait(left - self.spin);
        }
        while self.now() < deadline {
            if arrivals.pending() {
                return start_tick(self);
            }
            std::hint::spin_loop();
        }
        false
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

    /// In simulated time nothing arrives during a wait: a measurement
    /// already waiting at `earliest` (after one zero-length
    /// [`Arrivals::wait`], so the signal path runs as in real time) starts
    /// the tick there; otherwise the wait ends at `deadline`.
    fn wait_paced(
        &mut self,
        earliest: Duration,
        deadline: Duration,
        arrivals: &mut dyn Arrivals,
    ) -> bool {
        self.sleep_until(earliest);
        if !arrivals.pending() {
            arrivals.wait(Duration::ZERO);
        }
        if arrivals.pending() {
            return true;
        }
        self.sleep_until(deadline);
        false
    }
}
