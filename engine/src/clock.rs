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
    /// Robot-paced wait for one tick: blocks until `window.deadline`, but
    /// returns as soon as the [`Pacer`] rule lets a measurement start the
    /// tick (never before `window.earliest`). Returns true when a
    /// measurement started it. Default: a clock that cannot wait on
    /// arrivals sleeps until the deadline (and returns false).
    fn wait_paced(&mut self, window: PaceWindow, arrivals: &mut dyn Arrivals) -> bool {
        let _ = arrivals;
        self.sleep_until(window.deadline);
        false
    }
}

/// When a robot-paced tick may start, times since the clock's origin.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PaceWindow {
    /// The previous tick's deadline (a period before `deadline`).
    pub previous: Duration,
    /// The window opens: no tick starts earlier (`deadline` less
    /// [`SessionConfig::pace_early`](crate::SessionConfig::pace_early) of a
    /// period).
    pub earliest: Duration,
    /// The tick's deadline: it starts then at the latest.
    pub deadline: Duration,
}

/// What a robot-paced wait does next ([`Pacer::step`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PaceStep {
    /// Start the tick now, or at `earliest` if that is still ahead.
    Start,
    /// Wait for an arrival until this time at most, then step again (the
    /// deadline, when nothing else is due).
    Until(Duration),
    /// The deadline has come: the tick is the clock's.
    Deadline,
}

/// The rule of robot-paced ticks, one tick at a time, shared by every
/// clock that paces (so the simulated-time tests run the real rule).
///
/// A measurement waiting in the window starts the tick at once, and one
/// that arrived after the previous deadline but before the window opened
/// starts it when the window opens. A measurement that arrived *before
/// the previous deadline* came while the previous tick's window was open,
/// after that tick had already run: the robot is one state ahead of the
/// tick grid. Starting the tick on it at the window's opening would keep
/// every later state waiting ~a period in the same way (a stable mode:
/// measured as a ~1 ms round trip with every tick paced), so such an
/// *early* measurement only starts the tick if the robot's next state,
/// expected a period after it, has not come by then (plus a tenth of a
/// period); when that state comes first it starts the tick, and the
/// session is locked to the robot again. A robot that only sends after
/// it receives a setpoint still gets its ticks, a period apart.
#[derive(Debug, Clone)]
pub struct Pacer {
    window: PaceWindow,
    /// Measurements counted before `previous`: early for this tick.
    early: usize,
    /// While early measurements wait: the time they may start the tick.
    hold_until: Duration,
}

impl Pacer {
    /// The rule for one tick's window.
    pub fn new(window: PaceWindow) -> Self {
        Self {
            window,
            early: 0,
            hold_until: Duration::ZERO,
        }
    }

    /// The window.
    pub fn window(&self) -> PaceWindow {
        self.window
    }

    /// Given the time and how many measurements wait, what to do. Call it
    /// at each wake-up (an arrival, or the time it last returned).
    pub fn step(&mut self, now: Duration, pending: usize) -> PaceStep {
        let w = self.window;
        if now >= w.deadline {
            return PaceStep::Deadline;
        }
        if now < w.previous {
            if pending > self.early {
                // Arrived about now (the waiter wakes on each arrival).
                let period = w.deadline.saturating_sub(w.previous);
                let expected = now + period;
                self.hold_until = if expected < w.deadline {
                    (expected + period / 10).min(w.deadline)
                } else {
                    Duration::ZERO
                };
                self.early = pending;
            }
            return PaceStep::Until(w.deadline);
        }
        if pending > self.early || (pending > 0 && now >= self.hold_until) {
            return PaceStep::Start;
        }
        if pending > 0 {
            PaceStep::Until(self.hold_until)
        } else {
            PaceStep::Until(w.deadline)
        }
    }
}

/// A backend's news that a measurement arrived, so a tick can start on it
/// instead of at its deadline (robot-paced ticks, see
/// [`SessionConfig::pace_early`](crate::SessionConfig::pace_early)).
/// Called by the RT thread between ticks only.
pub trait Arrivals {
    /// How many measurements wait to be read (0: none). Cheap (a look at
    /// the measurement queue, no system call): the spin before a deadline
    /// calls it in a loop.
    fn pending(&self) -> usize;
    /// Blocks until more than `seen` measurements wait or `timeout` has
    /// passed. Clears the wake-up and counts before it blocks, so an
    /// arrival just before the call is never slept through.
    fn wait(&mut self, timeout: Duration, seen: usize);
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

    /// Blocks on `arrivals` (`poll(2)` on the robot's eventfd) and steps
    /// the [`Pacer`] at each wake-up, until it starts the tick or the last
    /// `spin` before the deadline, which it spins while still stepping.
    /// The window's opening is not a wake-up of its own: a state that
    /// arrives before `earliest` wakes the thread, which then sleeps to
    /// `earliest` and starts the tick; in steady state the thread wakes
    /// once per tick, as without pacing.
    fn wait_paced(&mut self, window: PaceWindow, arrivals: &mut dyn Arrivals) -> bool {
        let start_tick = |clock: &Self| {
            let now = clock.now();
            if window.earliest > now {
                std::thread::sleep(window.earliest - now);
            }
            true
        };
        let mut pacer = Pacer::new(window);
        loop {
            let now = self.now();
            let pending = arrivals.pending();
            let until = match pacer.step(now, pending) {
                PaceStep::Start => return start_tick(self),
                PaceStep::Deadline => return false,
                PaceStep::Until(t) => t,
            };
            let left = window.deadline.saturating_sub(now);
            if left <= self.spin {
                break;
            }
            let timeout = until.min(window.deadline - self.spin).saturating_sub(now);
            arrivals.wait(timeout, pending);
        }
        loop {
            match pacer.step(self.now(), arrivals.pending()) {
                PaceStep::Start => return start_tick(self),
                PaceStep::Deadline => return false,
                PaceStep::Until(_) => std::hint::spin_loop(),
            }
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

    /// In simulated time nothing arrives during a wait: measurements
    /// already waiting when the window opens (after one zero-length
    /// [`Arrivals::wait`], so the signal path runs as in real time) count
    /// as arriving then, and the [`Pacer`] starts the tick on them;
    /// otherwise the wait ends at the deadline. (A test that scripts
    /// arrival times steps the [`Pacer`] itself.)
    fn wait_paced(&mut self, window: PaceWindow, arrivals: &mut dyn Arrivals) -> bool {
        self.sleep_until(window.earliest);
        let mut pacer = Pacer::new(window);
        let pending = arrivals.pending();
        if pending == 0 {
            arrivals.wait(Duration::ZERO, 0);
        }
        if pacer.step(self.now, arrivals.pending()) == PaceStep::Start {
            return true;
        }
        self.sleep_until(window.deadline);
        false
    }
}
