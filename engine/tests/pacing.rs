//! Robot-paced ticks (issue 10): a session on a remote robot starts its
//! tick on the robot's state, so the setpoint computed from a state leaves
//! at once whatever the phase between the robot's clock and the session's;
//! on silence it keeps its own deadlines.
//!
//! In simulated time a test clock plays the robot: it delivers states at
//! scripted instants (a fixed phase against the session's deadlines) and
//! stamps when each tick starts, so the round trip of every state is exact
//! (a tick costs no simulated time). One test runs in real time: a real
//! RT thread, the monotonic clock and the eventfd wake-up, with a robot on
//! its own OS thread.

mod support;

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use motion_engine::*;
use support::{config, joints, pattern, policy, run};

/// A tick at 1 kHz, nanoseconds.
const T_NS: u64 = 1_000_000;

/// What the robot clock saw: per tick, its start and the newest state it
/// used (`measurement_seq`).
#[derive(Debug, Default, Clone)]
struct Seen {
    /// `(tick, measurement_seq, start)`, in tick order.
    ticks: Vec<(u64, u64, Duration)>,
}

/// Simulated time with a scripted robot (a test double): state `s`
/// (1, 2, ...) arrives at `(s − 1) · period + phase`, except in the silent
/// window; setpoints are collected at every wait.
struct FakeRobotClock {
    now: Duration,
    ends: RemoteLinkEnds,
    period: Duration,
    phase: Duration,
    silent: std::ops::Range<Duration>,
    /// Departures from the steady schedule.
    schedule: Schedule,
    /// The engine's pacing rule, kept from tick to tick as the monotonic
    /// clock keeps it.
    pacer: Pacer,
    /// The next state's sequence number.
    next: u64,
    /// When the tick now running started.
    started: Duration,
    setpoint: Setpoint,
    seen: Arc<Mutex<Seen>>,
}

impl FakeRobotClock {
    fn arrival(&self, seq: u64) -> Duration {
        scheduled_arrival(self.period, self.phase, self.schedule, seq)
    }

    /// Delivers every state due by `t`; true when one was pushed.
    fn deliver_until(&mut self, t: Duration) -> bool {
        let mut pushed = false;
        while self.arrival(self.next) <= t {
            if !self.silent.contains(&self.arrival(self.next)) {
                self.ends.push_measurement(self.next, &[0.0; 3]);
                pushed = true;
            }
            self.next += 1;
        }
        pushed
    }

    /// Takes the setpoints of the tick that just ran.
    fn collect(&mut self) {
        while self.ends.pop_setpoint(&mut self.setpoint) {
            let mut seen = self.seen.lock().expect("seen");
            let entry = (
                self.setpoint.tick,
                self.setpoint.measurement_seq,
                self.started,
            );
            seen.ticks.push(entry);
        }
    }
}

impl Clock for FakeRobotClock {
    fn now(&self) -> Duration {
        self.now
    }

    fn sleep_until(&mut self, deadline: Duration) {
        self.collect();
        self.now = self.now.max(deadline);
        self.deliver_until(self.now);
        self.started = self.now;
    }

    /// Steps the engine's [`Pacer`] (the rule the real clock runs) at
    /// every scripted arrival and at every time it asks to be woken.
    fn wait_paced(&mut self, window: PaceWindow, arrivals: &mut dyn Arrivals) -> bool {
        self.collect();
        self.deliver_until(self.now);
        self.pacer.begin(window);
        loop {
            match self.pacer.step(self.now, arrivals.pending()) {
                PaceStep::Start => {
                    self.now = self.now.max(window.earliest);
                    self.deliver_until(self.now);
                    self.started = self.now;
                    return true;
                }
                PaceStep::Deadline => {
                    self.deliver_until(self.now);
                    self.started = self.now;
                    return false;
                }
                PaceStep::Until(t) => {
                    let next = self.arrival(self.next);
                    if next <= t {
                        self.now = self.now.max(next);
                        self.deliver_until(next);
                    } else {
                        self.now = t;
                    }
                }
            }
        }
    }
}

/// How a scripted robot departs from one state a period.
#[derive(Debug, Clone, Copy)]
enum Schedule {
    /// One state a period.
    Steady,
    /// An extra state `e` sent at `at`; the states after it keep their
    /// times, numbered one up.
    Extra(u64, Duration),
    /// States in pairs, `gap` apart, one pair every two periods (a robot
    /// whose sends are coalesced).
    Pairs(Duration),
}

/// When state `seq` arrives: `(seq − 1) · period + phase`, changed by the
/// schedule.
fn scheduled_arrival(period: Duration, phase: Duration, schedule: Schedule, seq: u64) -> Duration {
    let on_schedule = |n: u64| period * (n - 1) as u32 + phase;
    match schedule {
        Schedule::Steady => on_schedule(seq),
        Schedule::Extra(e, at) if seq == e => at,
        Schedule::Extra(e, _) if seq > e => on_schedule(seq - 1),
        Schedule::Extra(..) => on_schedule(seq),
        Schedule::Pairs(gap) => {
            let pair = (seq - 1) / 2;
            period * (2 * pair) as u32
                + phase
                + if seq.is_multiple_of(2) {
                    gap
                } else {
                    Duration::ZERO
                }
        }
    }
}

/// One simulated-time session of `ticks` at 1 kHz on a remote robot whose
/// states arrive `phase` after each deadline, with pacing `pace_early`.
fn paced_session(
    phase_ns: u64,
    pace_early: f64,
    silent: std::ops::Range<Duration>,
    ticks: u64,
) -> (Seen, Vec<Frame>, SessionStats, FakeRobotTiming) {
    paced_session_with(phase_ns, pace_early, silent, Schedule::Steady, ticks)
}

/// [`paced_session`] on another schedule.
fn paced_session_with(
    phase_ns: u64,
    pace_early: f64,
    silent: std::ops::Range<Duration>,
    schedule: Schedule,
    ticks: u64,
) -> (Seen, Vec<Frame>, SessionStats, FakeRobotTiming) {
    let p = pattern();
    let (backend, ends) = remote_backend(joints(3, 50.0), vec![0.0; 3]);
    let seen = Arc::new(Mutex::new(Seen::default()));
    let clock = FakeRobotClock {
        now: Duration::ZERO,
        ends,
        period: Duration::from_nanos(T_NS),
        phase: Duration::from_nanos(phase_ns),
        silent,
        schedule,
        pacer: Pacer::new(),
        next: 1,
        started: Duration::ZERO,
        setpoint: Setpoint::default(),
        seen: seen.clone(),
    };
    let timing = FakeRobotTiming {
        period: clock.period,
        phase: clock.phase,
        schedule,
    };
    let mut c = config(ticks);
    c.pace_early = pace_early;
    let (frames, stats) = run(spawn(policy(&p, 0.0, 0.0), backend, clock, c).expect("spawn"));
    let seen = seen.lock().expect("seen").clone();
    (seen, frames, stats, timing)
}

/// The robot's schedule, to compute arrivals after the run.
struct FakeRobotTiming {
    period: Duration,
    phase: Duration,
    schedule: Schedule,
}

impl FakeRobotTiming {
    fn arrival(&self, seq: u64) -> Duration {
        scheduled_arrival(self.period, self.phase, self.schedule, seq)
    }
}

/// Each state's round trip: from its arrival to the start of the first
/// tick that used it (states no tick used are left out).
fn round_trips(seen: &Seen, timing: &FakeRobotTiming) -> Vec<Duration> {
    let mut last = 0;
    let mut trips = Vec::new();
    for &(_, seq, start) in &seen.ticks {
        if seq != last && seq != 0 {
            trips.push(start - timing.arrival(seq));
            last = seq;
        }
    }
    trips
}

#[test]
fn a_paced_tick_starts_on_the_robots_state_whatever_the_phase() {
    let ticks = 2000;
    for phase_pct in [0, 3, 10, 25, 50, 75, 97] {
        let phase_ns = T_NS * phase_pct / 100;
        let (seen, frames, stats, timing) = paced_session(
            phase_ns,
            MAX_PACE_EARLY,
            Duration::MAX..Duration::MAX,
            ticks,
        );
        assert_eq!(
            stats.ticks, ticks,
            "phase {phase_pct} %: no tick added or lost"
        );
        assert_eq!(frames.len() as u64, ticks);
        let trips = round_trips(&seen, &timing);
        assert!(
            trips.len() as u64 >= ticks - 2,
            "phase {phase_pct} %: {}",
            trips.len()
        );
        // Never later than the window's opening after the state (a state
        // that arrives less than a tenth of a period after a tick waits
        // for the next window to open).
        let bound = Duration::from_nanos(T_NS / 10);
        let worst = trips.iter().max().copied().unwrap_or_default();
        assert!(
            worst <= bound,
            "phase {phase_pct} %: worst round trip {worst:?}"
        );
        if phase_pct >= 10 {
            assert!(
                trips.iter().skip(1).all(|d| d.is_zero()),
                "phase {phase_pct} %: the tick starts on the state itself"
            );
        }
        // Ticks keep their order and spacing: each starts within its
        // window and at least a tenth of a period after the previous one.
        for w in seen.ticks.windows(2) {
            let (k, _, start) = w[1];
            let deadline = Duration::from_nanos(k * T_NS);
            assert!(start <= deadline, "tick {k} started after its deadline");
            assert!(
                start + Duration::from_nanos(T_NS * 9 / 10) >= deadline,
                "tick {k} started before its window"
            );
            assert!(
                start - w[0].2 >= Duration::from_nanos(T_NS / 10),
                "ticks {} and {k} closer than a tenth of a period",
                w[0].0
            );
        }
        if phase_pct == 0 {
            // A state on the deadline itself meets the clock's tick there.
            assert_eq!(stats.paced_ticks, 0, "phase 0 %");
        } else {
            assert!(
                stats.paced_ticks >= ticks - 2,
                "phase {phase_pct} %: {} paced",
                stats.paced_ticks
            );
        }
        assert_eq!(
            stats.lateness.max_ns, 0,
            "a tick in simulated time is never late"
        );
    }
}

/// One state sent early (two in one window, as a robot's jitter or a
/// burst makes them) must not leave the session a state ahead of the
/// robot: starting each tick at its window's opening on the state that
/// came during the previous window would keep every later state waiting
/// most of a period (the ~1 ms mode the sessions bench measured). The
/// early state only starts a tick if the next one does not come a period
/// after it; here it does, the session locks to the robot again, and from
/// then on every tick starts on its state.
#[test]
fn a_state_sent_early_does_not_leave_the_ticks_a_state_ahead() {
    let ticks = 1000;
    // States arrive a quarter period after each deadline; an extra one
    // (number 500) comes half a period after state 499: after the tick on
    // state 499 and before that tick's deadline.
    let phase_ns = T_NS / 4;
    let at = Duration::from_nanos(498 * T_NS + phase_ns + T_NS / 2);
    let (seen, frames, stats, timing) = paced_session_with(
        phase_ns,
        MAX_PACE_EARLY,
        Duration::MAX..Duration::MAX,
        Schedule::Extra(500, at),
        ticks,
    );
    assert_eq!(stats.ticks, ticks, "no tick added or lost");
    assert_eq!(frames.len() as u64, ticks);
    let trips: Vec<(u64, Duration)> = {
        let mut last = 0;
        let mut v = Vec::new();
        for &(_, seq, start) in &seen.ticks {
            if seq != last && seq != 0 {
                v.push((seq, start - timing.arrival(seq)));
                last = seq;
            }
        }
        v
    };
    let late: Vec<_> = trips
        .iter()
        .filter(|(seq, d)| *seq > 500 && !d.is_zero())
        .collect();
    assert!(
        late.is_empty(),
        "after the early state every tick starts on its own state; these waited: {:?} (of {})",
        &late[..late.len().min(5)],
        late.len()
    );
    // The early state itself never waits longer than until the next
    // state's arrival, and the ticks stay in their windows.
    for w in seen.ticks.windows(2) {
        let (k, _, start) = w[1];
        let deadline = Duration::from_nanos(k * T_NS);
        assert!(start <= deadline, "tick {k} started after its deadline");
        assert!(
            start - w[0].2 >= Duration::from_nanos(T_NS / 10),
            "ticks {} and {k} closer than a tenth of a period",
            w[0].0
        );
    }
}

/// A robot whose states come in pairs (0.2 period apart, a pair every two
/// periods) is not on a clock of its own: the second state of a pair is
/// early for the next tick, and the robot's next state does not come a
/// period after it. Each failed hold (its tick starts when the hold ends,
/// 1.1 periods after the state) doubles the pause before the next one, up
/// to HOLDS_OFF_WINDOWS; meanwhile the second state starts the next tick
/// when its window opens, as a plain pending state does (0.65 period),
/// instead of being held every other tick.
#[test]
fn a_robot_sending_in_pairs_is_held_rarely_not_every_tick() {
    let ticks = 2000;
    let phase_ns = T_NS / 4;
    let (seen, frames, stats, timing) = paced_session_with(
        phase_ns,
        MAX_PACE_EARLY,
        Duration::MAX..Duration::MAX,
        Schedule::Pairs(Duration::from_nanos(T_NS / 5)),
        ticks,
    );
    assert_eq!(stats.ticks, ticks, "no tick added or lost");
    assert_eq!(frames.len() as u64, ticks);
    let trips = round_trips(&seen, &timing);
    assert!(trips.len() as u64 >= ticks - 2, "{}", trips.len());
    let held = trips
        .iter()
        .filter(|d| **d > Duration::from_nanos(T_NS * 7 / 10))
        .count();
    // Holds after pauses of 1, 2, 4, … windows, then one every
    // HOLDS_OFF_WINDOWS: 11 to reach the longest pause, then one a pause.
    let most = 11 + ticks as usize / HOLDS_OFF_WINDOWS as usize;
    assert!(
        held <= most,
        "{held} states held past 0.7 period (at most {most}); trips {:?}",
        &trips[..trips.len().min(8)]
    );
    assert!(
        trips
            .iter()
            .all(|d| *d <= Duration::from_nanos(T_NS * 11 / 10)),
        "a held state starts its tick when the hold ends, at the latest"
    );
    for w in seen.ticks.windows(2) {
        let (k, _, start) = w[1];
        assert!(start <= Duration::from_nanos(k * T_NS), "tick {k} late");
        assert!(
            start - w[0].2 >= Duration::from_nanos(T_NS / 10),
            "ticks {} and {k} closer than a tenth of a period",
            w[0].0
        );
    }
}

#[test]
fn without_pacing_a_state_waits_for_the_next_deadline() {
    // The control: the same robot, pacing off. A state that arrives a
    // quarter period after a deadline waits three quarters for the next.
    let (seen, _, stats, timing) = paced_session(T_NS / 4, 0.0, Duration::MAX..Duration::MAX, 500);
    let trips = round_trips(&seen, &timing);
    assert!(trips.len() >= 498);
    assert!(
        trips
            .iter()
            .all(|d| *d == Duration::from_nanos(T_NS * 3 / 4)),
        "{:?}",
        &trips[..5]
    );
    assert_eq!(stats.paced_ticks, 0);
}

#[test]
fn on_silence_the_ticks_keep_their_deadlines_and_the_watchdog_holds() {
    let silent = Duration::from_millis(1000)..Duration::from_millis(1400);
    let (seen, frames, stats, _) = paced_session(T_NS / 2, MAX_PACE_EARLY, silent, 2500);
    assert_eq!(stats.ticks, 2500);
    // The last state before the silence came at 999.5 ms and started tick
    // 1000; from tick 1001 to the first state after it (1400.5 ms, tick
    // 1401) every tick starts at its own deadline.
    for &(k, _, start) in &seen.ticks {
        if (1001..=1400).contains(&k) {
            assert_eq!(start, Duration::from_nanos(k * T_NS), "tick {k}");
        }
    }
    // The watchdog (0.1 s) holds after the last fresh state, not before.
    assert!(
        frames[1000..1100]
            .iter()
            .all(|f| f.state != SessionState::Holding)
    );
    assert_eq!(frames[1101].hold_cause, Some(HoldCause::Silent));
    assert!(
        frames[1450..]
            .iter()
            .any(|f| f.state == SessionState::Running || f.state == SessionState::Starting),
        "resumed after the silence"
    );
}

#[test]
fn paced_sessions_are_deterministic() {
    let a = paced_session(T_NS / 3, MAX_PACE_EARLY, Duration::MAX..Duration::MAX, 1500);
    let b = paced_session(T_NS / 3, MAX_PACE_EARLY, Duration::MAX..Duration::MAX, 1500);
    assert_eq!(
        a.0.ticks, b.0.ticks,
        "same ticks, same states used, same starts"
    );
    let bits = |f: &[Frame]| -> Vec<u64> {
        f.iter()
            .flat_map(|f| f.setpoint.iter().map(|v| v.to_bits()))
            .collect()
    };
    assert_eq!(bits(&a.1), bits(&b.1), "bit-identical setpoints");
}

#[test]
fn pace_early_outside_its_range_is_refused() {
    let p = pattern();
    for bad in [-0.1, 0.95, f64::NAN, f64::INFINITY] {
        let (backend, _ends) = remote_backend(joints(3, 50.0), vec![0.0; 3]);
        let mut c = config(10);
        c.pace_early = bad;
        let err = spawn(policy(&p, 0.0, 0.0), backend, SimulatedClock::new(), c)
            .err()
            .unwrap_or_else(|| panic!("pace_early {bad} accepted"));
        assert!(err.to_string().contains("pace_early"), "{err}");
    }
}

/// Real time: a robot on its own OS thread sends a state 3 ms after each
/// of the session's 20 ms deadlines and waits for the setpoint computed
/// from it. Paced, the tick starts on the state (the round trip is the RT
/// thread's wake-up, well under a millisecond on an idle host); unpaced it
/// waits the 17 ms to the next deadline. A state 1 ms after a deadline
/// comes before the next tick's window opens (2 ms after it): that tick
/// waits for its window, not for its deadline. The bounds leave room for
/// a loaded host: the medians are judged, 8 ms against 12 ms.
#[test]
fn in_real_time_the_state_wakes_the_tick() {
    // `extra`: right after the answer to state 10 the robot sends one
    // more (two states in one window); the later states keep their times.
    let median = |pace_early: f64, after_ms: u64, extra: bool| -> Duration {
        let p = pattern();
        let dt = 0.02;
        let policy = motion_policy::Policy::new(
            &p,
            &motion_policy::PolicyConfig {
                dt,
                alpha_u: 0.0,
                alpha_y: 0.0,
                ..motion_policy::PolicyConfig::default()
            },
        )
        .expect("policy");
        let (backend, mut ends) = remote_backend(joints(3, 50.0), vec![0.0; 3]);
        let clock = MonotonicClock::new();
        let origin = clock.origin();
        let states = 40u64;
        let mut c = config(states + 2);
        c.pace_early = pace_early;
        let handle = spawn(policy, backend, clock, c).expect("spawn");
        let robot = std::thread::spawn(move || {
            let signal = ends.signal().expect("eventfd on Linux").clone();
            let mut sp = Setpoint::default();
            let mut trips = Vec::new();
            for i in 1..=states {
                let seq = if extra && i > 10 { i + 1 } else { i };
                let at = origin + Duration::from_millis(20 * i + after_ms);
                std::thread::sleep(at.saturating_duration_since(Instant::now()));
                let sent = Instant::now();
                ends.push_measurement(seq, &[0.0; 3]);
                let give_up = sent + Duration::from_millis(200);
                'wait: while Instant::now() < give_up {
                    signal.drain();
                    while ends.pop_setpoint(&mut sp) {
                        if sp.measurement_seq == seq {
                            trips.push(sent.elapsed());
                            break 'wait;
                        }
                    }
                    let _ = signal.wait(Duration::from_millis(5));
                }
                if extra && i == 10 {
                    ends.push_measurement(11, &[0.0; 3]);
                }
            }
            trips
        });
        let mut trips = robot.join().expect("robot thread");
        let (_, stats) = run(handle);
        assert!(
            trips.len() as u64 >= states - 2,
            "{} of {states} answered",
            trips.len()
        );
        if pace_early > 0.0 {
            assert!(stats.paced_ticks > 0, "some ticks were paced");
        }
        trips.sort();
        trips[trips.len() / 2]
    };
    let paced = median(MAX_PACE_EARLY, 3, false);
    assert!(
        paced < Duration::from_millis(8),
        "paced median round trip {paced:?}"
    );
    // Two states in one window do not leave the ticks a state ahead (which
    // would make every later state wait ~19 ms here).
    let after_extra = median(MAX_PACE_EARLY, 3, true);
    assert!(
        after_extra < Duration::from_millis(8),
        "paced median round trip after an extra state {after_extra:?}"
    );
    let unpaced = median(0.0, 3, false);
    assert!(
        unpaced > Duration::from_millis(12),
        "unpaced median round trip {unpaced:?}"
    );
    let before_window = median(MAX_PACE_EARLY, 1, false);
    assert!(
        before_window >= Duration::from_micros(900) && before_window < Duration::from_millis(8),
        "a state before the window waits for the window: {before_window:?}"
    );
    println!(
        "20 ms ticks: round trip median {paced:?} paced, {after_extra:?} paced after an extra state, {unpaced:?} unpaced (state 3 ms after a deadline); {before_window:?} for a state 1 ms after it"
    );
}
