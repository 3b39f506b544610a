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

/// Most windows in which early measurements start the tick at once after
/// holds that the robot's next state did not end (1 s at 1 kHz). The
/// pause doubles with each failed hold in a row (1, 2, 4, … windows) and
/// a hold that works resets it: a robot on a clock of its own that
/// jitters once is held again soon, and one that is not (it answers each
/// setpoint, or sends in pairs) is held about once a second.
pub const HOLDS_OFF_WINDOWS: u32 = 1000;

/// The rule of robot-paced ticks, kept by a pacing clock from tick to
/// tick (the monotonic clock, and the scripted robot clock of the
/// simulated-time tests, so they run the same rule).
///
/// A measurement waiting in the window starts the tick at once, and one
/// that arrived after the previous deadline but before the window opened
/// starts it when the window opens. A measurement that arrived *before
/// the previous deadline* came while the previous tick's window was open,
/// after that tick had already run: the robot is one state ahead of the
/// tick grid. Starting the tick on it at the window's opening would keep
/// every later state waiting ~a period in the same way (a stable mode:
/// measured as a ~1 ms round trip with every tick paced), so such an
/// *early* measurement is *held*: it starts the tick only if the robot's
/// next state, expected a period after it, has not come a tenth of a
/// period after that (or at the deadline). When that state comes first it
/// starts the tick, and the session is locked to the robot again. When it
/// does not, the robot may not be on a clock of its own (it answers each
/// setpoint, or sends in pairs): for a while (doubling with each failed
/// hold in a row, up to [`HOLDS_OFF_WINDOWS`]) early measurements start
/// the tick when the window opens, as a plain pending one does.
#[derive(Debug, Clone)]
pub struct Pacer {
    window: PaceWindow,
    /// Measurements counted before `previous`: early for this tick.
    early: usize,
    /// While early measurements are held: when they may start the tick
    /// (`ZERO`: not held).
    hold_until: Duration,
    /// Windows left in which early measurements are not held.
    holds_off: u32,
    /// Failed holds in a row.
    failed: u32,
}

impl Default for Pacer {
    fn default() -> Self {
        Self::new()
    }
}

impl Pacer {
    /// A rule with no window yet (call [`begin`](Self::begin)).
    pub fn new() -> Self {
        Self {
            window: PaceWindow {
                previous: Duration::ZERO,
                earliest: Duration::ZERO,
                deadline: Duration::ZERO,
            },
            early: 0,
            hold_until: Duration::ZERO,
            holds_off: 0,
            failed: 0,
        }
    }

    /// A hold ended without the robot's next state: pause holding.
    fn hold_failed(&mut self) {
        self.holds_off = 1u32
            .checked_shl(self.failed)
            .unwrap_or(u32::MAX)
            .min(HOLDS_OFF_WINDOWS);
        self.failed = self.failed.saturating_add(1);
    }

    /// Starts one tick's wait.
    pub fn begin(&mut self, window: PaceWindow) {
        self.window = window;
        self.early = 0;
        self.hold_until = Duration::ZERO;
        self.holds_off = self.holds_off.saturating_sub(1);
    }

    /// Given the time and how many measurements wait, what to do. Call it
    /// at each wake-up (an arrival, or the time it last returned).
    pub fn step(&mut self, now: Duration, pending: usize) -> PaceStep {
        let w = self.window;
        if now >= w.deadline {
            if self.hold_until > Duration::ZERO && pending > 0 {
                // Held to the deadline and the robot's next state never came.
                self.hold_failed();
            }
            return PaceStep::Deadline;
        }
        if now < w.previous {
            if pending > self.early {
                // Arrived about now (the waiter wakes on each arrival).
                let period = w.deadline.saturating_sub(w.previous);
                let expected = now + period;
                if self.holds_off == 0 && expected < w.deadline {
                    self.hold_until = (expected + period / 10).min(w.deadline);
                }
                self.early = pending;
            }
            return PaceStep::Until(if self.early > 0 {
                // Wake when the previous deadline passes, to apply the hold.
                w.previous.max(self.hold_until)
            } else {
                w.deadline
            });
        }
        if pending > self.early {
            if self.hold_until > Duration::ZERO {
                // The robot's next state ended the hold: it is on its clock.
                self.failed = 0;
            }
            return PaceStep::Start;
        }
        if pending > 0 {
            if now < self.hold_until {
                return PaceStep::Until(self.hold_until);
            }
            if self.hold_until > Duration::ZERO {
                self.hold_failed();
            }
            return PaceStep::Start;
        }
        PaceStep::Until(w.deadline)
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
    pacer: Pacer,
}

impl MonotonicClock {
    /// A clock starting now, spinning the last 50 µs of each wait.
    pub fn new() -> Self {
        Self {
            origin: Instant::now(),
            spin: Duration::from_micros(50),
            pacer: Pacer::new(),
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
        self.pacer.begin(window);
        loop {
            let now = self.now();
            let pending = arrivals.pending();
            let until = match self.pacer.step(now, pending) {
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
            let (now, pending) = (self.now(), arrivals.pending());
            match self.pacer.step(now, pending) {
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
    /// as arriving then, so none is early and the [`Pacer`] starts the
    /// tick on them; otherwise the wait ends at the deadline. (A test that
    /// scripts arrival times steps a [`Pacer`] itself.)
    fn wait_paced(&mut self, window: PaceWindow, arrivals: &mut dyn Arrivals) -> bool {
        self.sleep_until(window.earliest);
        let mut pacer = Pacer::new();
        pacer.begin(window);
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
