//! Sessions on a real OS thread, in simulated time unless stated.

mod support;

use std::f64::consts::TAU;

use motion_engine::*;
use motion_policy::{Demonstration, FitOptions, Frequency, Modulation, fit};
use support::{FakeFlakyRobot, config, joints, pattern, policy, run};

#[test]
fn same_pattern_and_commands_give_bit_identical_sessions() {
    let p = pattern();
    let go = || {
        let p0 = policy(&p, 0.0, 0.0);
        let mut targets = p0.targets();
        targets.k *= 1.5;
        targets.e0 *= 1.44;
        let mut c = config(6000);
        c.soft_start = 0.5;
        c.schedule = vec![
            (2000, Command::SetTargets { targets, ramp: 0.3 }),
            (5000, Command::Stop(StopMode::Hold)),
        ];
        let robot = KinematicRobot::new(joints(3, 50.0), vec![0.3, 0.0, -0.2]);
        run(spawn(p0, robot, SimulatedClock::new(), c).expect("spawn"))
    };
    let (a, sa) = go();
    let (b, sb) = go();
    assert_eq!(a.len(), b.len());
    assert!(a.len() > 5000);
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(x.tick, y.tick);
        for (u, v) in x.setpoint.iter().zip(&y.setpoint) {
            assert_eq!(u.to_bits(), v.to_bits());
        }
    }
    assert_eq!(sa.ticks, sb.ticks);
    assert_eq!(sa.missed, 0, "simulated time never misses");
}

/// Phase rate (of the free 1 Hz rate) before, during and after the paper's
/// Fig 3 block (1.5 s from 1.5 s) of the Fig 2 pattern played on `robot`
/// wrapped by `wrap`; checks the measured position really was held.
fn fig3_rates<B: Backend>(wrap: impl FnOnce(KinematicRobot) -> B) -> (f64, f64, f64) {
    // The paper's Fig 2 pattern at its own scale (the coupling α_u (ỹ−y)²
    // is not scale-invariant, so the paper's gains go with its amplitudes).
    let times: Vec<f64> = (0..=8000).map(|i| i as f64 * 1e-3).collect();
    let rows = times
        .iter()
        .map(|&t| vec![(TAU * t).sin() + (3.0 * TAU * t).cos()])
        .collect();
    let demo = Demonstration::new(vec!["y".into()], times, rows).expect("demo");
    let opts = FitOptions {
        frequency_hz: Some(1.0),
        midpoint: Some(vec![-1.0]),
        ..FitOptions::default()
    };
    let p = fit(&demo, &opts).expect("fit").pattern;
    let wide = vec![JointLimits {
        name: "y".into(),
        lower: -5.0,
        upper: 5.0,
        max_velocity: 100.0,
    }];
    let robot = wrap(KinematicRobot::new(wide, vec![p.initial_position[0]]));
    let mut c = config(8000);
    c.mapping = vec![0];
    c.schedule = vec![(
        0,
        Command::Block {
            start_in: 1.5,
            duration: 1.5,
            mask: vec![true],
        },
    )];
    let (frames, _) =
        run(spawn(policy(&p, 200.0, 50.0), robot, SimulatedClock::new(), c).expect("spawn"));
    let advance = |a: usize, b: usize| {
        let mut total = 0.0;
        for w in frames[a..b].windows(2) {
            let mut d = w[1].phase - w[0].phase;
            if d < -std::f64::consts::PI {
                d += TAU;
            }
            total += d;
        }
        total / (TAU * (b - a) as f64 * 1e-3)
    };
    // The measured position really was held.
    let held = frames[1600].measured.clone();
    assert!(frames[1600..2990].iter().all(|f| f.measured == held));
    (advance(500, 1400), advance(1700, 2700), advance(3500, 7900))
}

#[test]
fn fig3_blocked_joints_pause_the_phase_through_the_engine() {
    let (before, during, after) = fig3_rates(|r| r);
    assert!(before > 0.98, "{before}");
    assert!(during < 0.15, "phase must stall while blocked: {during}");
    assert!(after > 0.98, "{after}");
}

/// Fault injection: a robot whose state is fresh on one tick in `every`
/// only (a remote robot whose states arrive out of step with the ticks,
/// or a group waiting for its slowest member); the positions it reports
/// in between are its last ones, as a remote backend's are.
struct FakeSparseRobot {
    inner: KinematicRobot,
    every: u64,
    reads: u64,
}

impl Backend for FakeSparseRobot {
    fn joints(&self) -> &[JointLimits] {
        self.inner.joints()
    }
    fn read(&mut self, t: f64, measured: &mut [f64]) -> bool {
        self.reads += 1;
        if self.reads % self.every == 1 || self.every == 1 {
            self.inner.read(t, measured)
        } else {
            false
        }
    }
    fn write(&mut self, t: f64, p: &[f64], v: &[f64]) {
        self.inner.write(t, p, v);
    }
    fn block(&mut self, start: f64, end: f64, mask: Vec<bool>) -> Result<(), Vec<bool>> {
        self.inner.block(start, end, mask)
    }
}

#[test]
fn ticks_between_fresh_states_keep_the_coupling_with_the_last_state() {
    // Fresh on one tick in three: the two ticks between couple with the
    // last state (zero-order hold), so the block stalls the phase as when
    // every tick is fresh; stepped uncoupled they would run it at about
    // 2/3 of its free rate.
    let (before, during, after) = fig3_rates(|inner| FakeSparseRobot {
        inner,
        every: 3,
        reads: 0,
    });
    // Free, the held state lags the setpoint by up to two ticks, which
    // eq 7 reads as a small tracking error (this pattern reaches ≈ 20
    // rad/s): measured ≈ 0.95 of the free rate.
    assert!(before > 0.9, "{before}");
    assert!(during < 0.15, "phase must stall while blocked: {during}");
    assert!(after > 0.9, "{after}");
}

#[test]
fn soft_start_leaves_the_current_pose_smoothly() {
    let p = pattern();
    // Above the pattern's peak speed (≈ 7.5 rad/s on DOF b).
    let vmax = 10.0;
    let robot = KinematicRobot::new(joints(3, vmax), vec![1.0, 0.0, -1.0]);
    let mut c = config(3000);
    c.soft_start = 1.0;
    let (frames, stats) =
        run(spawn(policy(&p, 0.0, 0.0), robot, SimulatedClock::new(), c).expect("spawn"));
    assert!(
        (frames[0].setpoint[0] - 1.0).abs() < 0.01,
        "{:?}",
        frames[0].setpoint
    );
    assert!((frames[0].setpoint[1] + 1.0).abs() < 0.01);
    for w in frames.windows(2) {
        for (a, b) in w[0].setpoint.iter().zip(&w[1].setpoint) {
            assert!((b - a).abs() <= vmax * 1e-3 + 1e-12);
        }
    }
    let last = frames.last().expect("frames");
    assert_eq!(last.state, SessionState::Running);
    for (s, y) in last.setpoint.iter().zip(&last.y) {
        assert!((s - y).abs() < 1e-9, "on the pattern after the soft start");
    }
    assert_eq!(stats.clamped, 0, "the blend itself respects the limits");
}

#[test]
fn coupling_does_not_stall_the_rhythm_during_a_soft_start() {
    // The robot starts 1 rad away from the pattern and is blended onto it
    // over 1 s; with the Fig 3 gains that offset would read as a block.
    let p = pattern();
    let robot = KinematicRobot::new(joints(3, 10.0), vec![1.0, 0.0, -1.0]);
    let mut c = config(1200);
    c.soft_start = 1.0;
    let (frames, _) =
        run(spawn(policy(&p, 800.0, 50.0), robot, SimulatedClock::new(), c).expect("spawn"));
    // Phase advanced over the blend, unwrapped, as a fraction of 2π rad/s.
    let blend: Vec<&Frame> = frames.iter().filter(|f| f.t <= 1.0).collect();
    let mut advance = 0.0;
    for w in blend.windows(2) {
        let mut d = w[1].phase - w[0].phase;
        if d < -std::f64::consts::PI {
            d += TAU;
        }
        advance += d;
    }
    let rate = advance / (TAU * (blend[blend.len() - 1].t - blend[0].t));
    assert!(
        rate > 0.95,
        "the phase ran at {rate} of its rate during the soft start"
    );
}

#[test]
fn every_stop_mode_ends_smoothly() {
    let p = pattern();
    for mode in [
        StopMode::Hold,
        StopMode::EndOfCycle,
        StopMode::Decay { seconds: 1.0 },
    ] {
        let vmax = 10.0;
        let robot = KinematicRobot::new(joints(3, vmax), vec![0.0; 3]);
        let mut c = config(20_000);
        c.schedule = vec![(1500, Command::Stop(mode))];
        let (frames, stats) =
            run(spawn(policy(&p, 0.0, 0.0), robot, SimulatedClock::new(), c).expect("spawn"));
        let last = frames.last().expect("frames");
        assert_eq!(last.state, SessionState::Stopped, "{mode:?}");
        // The rate check below passes by construction (every setpoint is
        // rate-limited); what proves the stop is smooth is that nothing
        // needed limiting (clamped) and the speed check further down.
        // The start (no soft start) steps onto the pattern: 0.3 rad at
        // 10 rad/s is 30 clamped ticks of DOF b, and nothing else.
        assert_eq!(stats.clamped, 30, "{mode:?}: only the start was clamped");
        assert!(last.tick < 19_000, "{mode:?} must end the session");
        let mut max_dv: f64 = 0.0;
        for w in frames.windows(2) {
            for (a, b) in w[0].setpoint.iter().zip(&w[1].setpoint) {
                assert!((b - a).abs() <= vmax * 1e-3 + 1e-12, "{mode:?}");
                max_dv = max_dv.max((b - a).abs());
            }
        }
        // No velocity step at the stop: the setpoint's speed carries over
        // and then decays (the largest change of per-tick speed is bounded
        // like the pattern's own acceleration).
        let at = frames
            .iter()
            .position(|f| f.tick == 1500)
            .expect("tick 1500");
        let end = (at + 200).min(frames.len());
        let speeds: Vec<(u64, Vec<f64>)> = frames[at - 202..end]
            .windows(2)
            .map(|w| {
                let v = w[1]
                    .setpoint
                    .iter()
                    .zip(&w[0].setpoint)
                    .map(|(b, a)| (b - a) / 1e-3)
                    .collect();
                (w[1].tick, v)
            })
            .collect();
        for w in speeds.windows(2) {
            for (v1, v0) in w[1].1.iter().zip(&w[0].1) {
                assert!(
                    (v1 - v0).abs() < 0.5,
                    "{mode:?}: speed step {v0} -> {v1} rad/s at tick {}",
                    w[1].0
                );
            }
        }
        let stopped_at = last.tick as f64 * 1e-3;
        match mode {
            // The cycle ends at 2 s; the deceleration (τ = 50 ms) takes ~0.5 s more.
            StopMode::EndOfCycle => assert!((2.0..2.7).contains(&stopped_at), "{stopped_at}"),
            StopMode::Decay { .. } => {
                assert!(stopped_at >= 2.5, "{stopped_at}");
                let near_end = &frames[frames.len() - 10];
                for (s, m) in near_end.setpoint.iter().zip(&p.midpoint) {
                    assert!((s - m).abs() < 0.01, "decayed to the midpoint: {s} vs {m}");
                }
            }
            StopMode::Hold => assert!(stopped_at < 2.2, "{stopped_at}"),
        }
    }
}

#[test]
fn a_silent_robot_trips_the_watchdog_to_hold_and_resumes_without_a_jump() {
    let p = pattern();
    // Far above the pattern's peak speed (≈ 7.5 rad/s on DOF b) and the
    // resume blend's: the safety filter has nothing to do, so a jump would
    // show in the setpoints (and be counted as clamped) instead of being
    // smoothed into a legal-looking ramp by the rate limit.
    let vmax = 20.0;
    let robot = FakeFlakyRobot {
        inner: KinematicRobot::new(joints(3, vmax), vec![0.0; 3]),
    };
    // A soft start, so the start does not step onto the pattern either.
    let mut c = config(4000);
    c.soft_start = 0.5;
    let (frames, stats) =
        run(spawn(policy(&p, 0.0, 0.0), robot, SimulatedClock::new(), c).expect("spawn"));
    assert_eq!(
        frames[1050].state,
        SessionState::Running,
        "within the 100 ms watchdog"
    );
    assert_eq!(frames[1500].state, SessionState::Holding);
    let phase_held = frames[1200].phase;
    assert!(
        frames[1200..1990].iter().all(|f| f.phase == phase_held),
        "the phase pauses"
    );
    assert!(
        frames[1200..1990]
            .iter()
            .all(|f| f.setpoint == frames[1200].setpoint),
        "the setpoint holds"
    );
    assert_eq!(frames[3000].state, SessionState::Running, "resumed");
    assert_eq!(
        stats.clamped, 0,
        "no setpoint clamped: the robot got what the planner produced"
    );
    // No jump in the planner's output: its steps stay within the pattern's
    // speed plus the blend's (≤ 12 rad/s), well inside the 20 rad/s limit a
    // jump would have been rate-limited to.
    let resume = frames
        .iter()
        .position(|f| f.t >= 2.0 && f.state == SessionState::Starting)
        .expect("resume blend");
    assert_eq!(
        frames[resume].tick, 2000,
        "resumed at the first fresh state"
    );
    for w in frames.windows(2) {
        for (a, b) in w[0].setpoint.iter().zip(&w[1].setpoint) {
            assert!(
                (b - a).abs() <= 12.0 * 1e-3,
                "step of {} rad at tick {}",
                b - a,
                w[1].tick
            );
        }
    }
    // Nor a speed step: the held setpoint (speed 0) speeds up onto the
    // pattern over the blend (the pattern's own acceleration is ≤ 0.12
    // rad/s per tick; a resume without the blend steps by up to 7.5).
    let speed = |i: usize, j: usize| (frames[i].setpoint[j] - frames[i - 1].setpoint[j]) / 1e-3;
    for i in resume - 5..resume + 600 {
        for j in 0..2 {
            let dv = speed(i + 1, j) - speed(i, j);
            assert!(
                dv.abs() < 0.5,
                "speed step {dv} rad/s at tick {}",
                frames[i + 1].tick
            );
        }
    }
    assert!(stats.stale_ticks >= 999);
}

#[test]
fn runs_on_a_named_thread_with_the_real_clock() {
    struct FakeNameProbe {
        inner: KinematicRobot,
        name: std::sync::Arc<std::sync::Mutex<String>>,
    }
    impl Backend for FakeNameProbe {
        fn joints(&self) -> &[JointLimits] {
            self.inner.joints()
        }
        fn read(&mut self, t: f64, m: &mut [f64]) -> bool {
            if t == 0.0 {
                // Test probe only (a lock in a backend is not allowed in production).
                if let Ok(mut n) = self.name.lock() {
                    *n = std::thread::current().name().unwrap_or("").to_string();
                }
            }
            self.inner.read(t, m)
        }
        fn write(&mut self, t: f64, p: &[f64], v: &[f64]) {
            self.inner.write(t, p, v);
        }
    }
    let p = pattern();
    let name = std::sync::Arc::new(std::sync::Mutex::new(String::new()));
    let robot = FakeNameProbe {
        inner: KinematicRobot::new(joints(3, 50.0), vec![0.0; 3]),
        name: name.clone(),
    };
    let mut c = config(200);
    c.name = "probe".into();
    let (frames, stats) =
        run(spawn(policy(&p, 0.0, 0.0), robot, MonotonicClock::new(), c).expect("spawn"));
    assert_eq!(
        name.lock().map(|n| n.clone()).unwrap_or_default(),
        "motion-rt-probe"
    );
    assert_eq!(stats.ticks + stats.missed, 200);
    assert!(!frames.is_empty());
    assert!(stats.lateness.count > 0 && stats.compute.count > 0);
}

/// A robot that notes whether anything used it (a started RT thread
/// would read it at its first tick).
struct FakeTouchedRobot {
    inner: KinematicRobot,
    touched: std::sync::Arc<std::sync::atomic::AtomicBool>,
}

impl Backend for FakeTouchedRobot {
    fn joints(&self) -> &[JointLimits] {
        self.inner.joints()
    }
    fn read(&mut self, t: f64, m: &mut [f64]) -> bool {
        self.touched
            .store(true, std::sync::atomic::Ordering::SeqCst);
        self.inner.read(t, m)
    }
    fn write(&mut self, t: f64, p: &[f64], v: &[f64]) {
        self.touched
            .store(true, std::sync::atomic::Ordering::SeqCst);
        self.inner.write(t, p, v);
    }
}

#[test]
fn bad_configurations_are_refused_before_the_thread_starts() {
    let p = pattern();
    // The two pattern DOFs onto the robot's three joints.
    for (mapping, says) in [
        (vec![0], "mapping has 1 entries for 2 pattern DOFs"),
        (vec![0, 3], "mapping names joint 3; the robot has 3"),
        (vec![1, 1], "two DOFs map onto the same joint"),
    ] {
        let touched = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let robot = FakeTouchedRobot {
            inner: KinematicRobot::new(joints(3, 5.0), vec![0.0; 3]),
            touched: touched.clone(),
        };
        let mut c = config(10);
        c.mapping = mapping.clone();
        match spawn(policy(&p, 0.0, 0.0), robot, SimulatedClock::new(), c) {
            Err(EngineError::InvalidConfig(m)) => assert!(m.contains(says), "{mapping:?}: {m}"),
            Err(e) => panic!("{mapping:?}: {e}"),
            Ok(_) => panic!("{mapping:?} was accepted"),
        }
        assert!(
            !touched.load(std::sync::atomic::Ordering::SeqCst),
            "{mapping:?}: the robot was used"
        );
    }
    // The control: a good mapping runs and uses the robot.
    let touched = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let robot = FakeTouchedRobot {
        inner: KinematicRobot::new(joints(3, 5.0), vec![0.0; 3]),
        touched: touched.clone(),
    };
    run(spawn(
        policy(&p, 0.0, 0.0),
        robot,
        SimulatedClock::new(),
        config(10),
    )
    .expect("spawn"));
    assert!(touched.load(std::sync::atomic::Ordering::SeqCst));
}

mod limits {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig { cases: 12, ..ProptestConfig::default() })]
        #[test]
        fn limits_hold_under_random_modulations(
            mods in proptest::collection::vec((0.2f64..3.0, 0.3f64..4.0, -1.0f64..1.0, 0.0f64..0.5), 1..5),
        ) {
            let p = pattern();
            let mut base = policy(&p, 0.0, 0.0);
            let vmax = 4.0;
            let mut schedule = Vec::new();
            for (i, (amp, freq, mid, ramp)) in mods.iter().enumerate() {
                let m = Modulation {
                    amplitude_scale: Some(*amp),
                    frequency: Some(Frequency::Scale(*freq)),
                    midpoint_offset: Some(vec![*mid, -*mid]),
                    ramp: *ramp,
                    ..Modulation::default()
                };
                let targets = base.resolve(&m).expect("valid modulation");
                base.set_targets(&targets, 0.0).expect("set");
                schedule.push((500 * i as u64 + 100, Command::SetTargets { targets, ramp: *ramp }));
            }
            let robot = KinematicRobot::new(joints(3, vmax), vec![0.0; 3]);
            let mut c = config(3000);
            c.schedule = schedule;
            let (frames, _) = run(spawn(policy(&p, 0.0, 0.0), robot, SimulatedClock::new(), c).expect("spawn"));
            // Some instant (ramp 0) jumps drive the policy's state
            // non-finite (a policy finding, kept in the regression file);
            // the engine then faults, decelerates and ends early, and the
            // limits must hold through that too.
            let last = frames.last().expect("frames");
            if last.fault.is_some() {
                prop_assert_eq!(last.fault, Some(Fault::NonFinitePolicy));
                prop_assert_eq!(last.state, SessionState::Faulted);
            } else {
                prop_assert!(frames.len() > 2900);
            }
            for w in frames.windows(2) {
                for (a, b) in w[0].setpoint.iter().zip(&w[1].setpoint) {
                    prop_assert!(b.is_finite());
                    prop_assert!((-1.2..=1.2).contains(b));
                    prop_assert!((b - a).abs() <= vmax * 1e-3 + 1e-12);
                }
            }
        }
    }
}

/// A fake robot that reports NaN for one joint between 1 and 1.05 s.
struct FakeNanRobot {
    inner: KinematicRobot,
}

impl Backend for FakeNanRobot {
    fn joints(&self) -> &[JointLimits] {
        self.inner.joints()
    }
    fn read(&mut self, t: f64, measured: &mut [f64]) -> bool {
        let fresh = self.inner.read(t, measured);
        if (1.0..1.05).contains(&t) {
            measured[0] = f64::NAN;
        }
        fresh
    }
    fn write(&mut self, t: f64, positions: &[f64], velocities: &[f64]) {
        self.inner.write(t, positions, velocities);
    }
}

#[test]
fn non_finite_measurements_never_reach_the_policy() {
    let p = pattern();
    let robot = FakeNanRobot {
        inner: KinematicRobot::new(joints(3, 50.0), vec![0.0; 3]),
    };
    let (frames, stats) = run(spawn(
        policy(&p, 200.0, 50.0),
        robot,
        SimulatedClock::new(),
        config(3000),
    )
    .expect("spawn"));
    assert!(frames.iter().all(|f| {
        f.y.iter()
            .chain(&f.setpoint)
            .chain(&f.measured)
            .all(|v| v.is_finite())
    }));
    assert!(stats.stale_ticks >= 50, "{}", stats.stale_ticks);
    assert_eq!(frames.last().expect("frames").state, SessionState::Running);
}

/// A test double: simulated time in which the tick at `stall_at` wakes
/// `stall` late (the OS or the VM took the CPU away).
struct StallingClock {
    inner: SimulatedClock,
    stall_at: std::time::Duration,
    stall: std::time::Duration,
    stalled: bool,
}

impl Clock for StallingClock {
    fn now(&self) -> std::time::Duration {
        self.inner.now()
    }
    fn sleep_until(&mut self, deadline: std::time::Duration) {
        self.inner.sleep_until(deadline);
        if !self.stalled && deadline >= self.stall_at {
            self.stalled = true;
            let late = self.inner.now() + self.stall;
            self.inner.sleep_until(late);
        }
    }
}

#[test]
fn a_stall_counts_missed_deadlines_without_catching_up_or_overrunning_the_end() {
    let p = pattern();
    let ms = std::time::Duration::from_millis;
    let us = std::time::Duration::from_micros;
    for (stall_at, stall, missed) in [
        // 7.5 periods late at tick 50: deadlines 50..=56 missed, tick 57 runs.
        (ms(50), us(7_500), 7),
        // 7.5 periods late at tick 97 of 100: the stall outlasts the
        // session; the three last deadlines are missed and no tick runs.
        (ms(97), us(7_500), 3),
    ] {
        let clock = StallingClock {
            inner: SimulatedClock::new(),
            stall_at,
            stall,
            stalled: false,
        };
        let robot = KinematicRobot::new(joints(3, 50.0), vec![0.0; 3]);
        let (frames, stats) =
            run(spawn(policy(&p, 0.0, 0.0), robot, clock, config(100)).expect("spawn"));
        assert_eq!(stats.missed, missed, "stall at {stall_at:?}");
        assert_eq!(stats.ticks + stats.missed, 100, "stall at {stall_at:?}");
        // No catch-up burst: tick indices only move forward, skipping the
        // missed deadlines.
        assert!(frames.windows(2).all(|w| w[1].tick > w[0].tick));
        assert!(frames.iter().all(|f| f.tick < 100));
        assert!(stats.lateness.max_ns >= 7_000_000);
    }
}

/// Fault injection: a backend that panics in its 50th write (a stand-in for
/// a physics engine or driver bug).
struct PanickingBackend {
    inner: KinematicRobot,
    writes: u32,
}

impl Backend for PanickingBackend {
    fn joints(&self) -> &[JointLimits] {
        self.inner.joints()
    }
    fn read(&mut self, t: f64, m: &mut [f64]) -> bool {
        self.inner.read(t, m)
    }
    fn write(&mut self, t: f64, p: &[f64], v: &[f64]) {
        self.writes += 1;
        assert!(self.writes < 50, "injected backend fault");
        self.inner.write(t, p, v);
    }
}

#[test]
fn a_panic_on_the_rt_thread_ends_the_session_as_faulted() {
    let p = pattern();
    let finish = |handle: SessionHandle| {
        while !handle.is_finished() {
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
        let end = (handle.state(), handle.stats().ticks);
        handle.join();
        end
    };
    let robot = PanickingBackend {
        inner: KinematicRobot::new(joints(3, 50.0), vec![0.0; 3]),
        writes: 0,
    };
    let faulted = spawn(
        policy(&p, 0.0, 0.0),
        robot,
        SimulatedClock::new(),
        config(1000),
    );
    let (state, ticks) = finish(faulted.expect("spawn"));
    assert_eq!(state, SessionState::Faulted);
    assert_eq!(ticks, 49, "ticks completed before the fault");
    // A normal end is `Stopped`.
    let robot = KinematicRobot::new(joints(3, 50.0), vec![0.0; 3]);
    let normal = spawn(
        policy(&p, 0.0, 0.0),
        robot,
        SimulatedClock::new(),
        config(100),
    );
    assert_eq!(finish(normal.expect("spawn")), (SessionState::Stopped, 100));
}

#[test]
fn a_non_finite_policy_state_decelerates_like_a_hold_stop_then_faults() {
    let p = pattern();
    let base = policy(&p, 0.0, 0.0);
    // Finite but absurd: an energy near f64::MAX overflows the oscillator
    // at the next step (its state is scaled to the new limit cycle, whose
    // energy z²/2 + k²u²/2 is then past the largest double).
    let mut targets = base.targets();
    targets.e0 = 1e308;
    let mut shadow = policy(&p, 0.0, 0.0);
    shadow
        .set_targets(&targets, 0.0)
        .expect("accepted by the policy");
    shadow.step();
    assert!(
        !shadow.position()[0].is_finite() || !shadow.oscillator().u.is_finite(),
        "precondition: these targets drive the policy's state non-finite"
    );
    let vmax = 10.0;
    let robot = KinematicRobot::new(joints(3, vmax), vec![0.0; 3]);
    let mut c = config(5000);
    c.schedule = vec![(1000, Command::SetTargets { targets, ramp: 0.0 })];
    let mut handle = spawn(base, robot, SimulatedClock::new(), c).expect("spawn");
    let mut frames = Vec::new();
    while !handle.is_finished() {
        handle.drain_frames(&mut frames);
        std::thread::sleep(std::time::Duration::from_millis(1));
    }
    handle.drain_frames(&mut frames);
    assert_eq!(handle.fault(), Some(Fault::NonFinitePolicy));
    assert_eq!(handle.state(), SessionState::Faulted);
    assert!(handle.stats().phase.is_finite(), "the last finite phase");
    handle.join();
    assert!(frames[..1000].iter().all(|f| f.fault.is_none()));
    assert!(
        frames[..1000]
            .iter()
            .all(|f| f.state == SessionState::Running)
    );
    assert_eq!(
        frames[1000].fault,
        Some(Fault::NonFinitePolicy),
        "detected at once"
    );
    assert_eq!(frames[1000].state, SessionState::Stopping);
    let last = frames.last().expect("frames");
    assert_eq!(
        (last.state, last.fault),
        (SessionState::Faulted, Some(Fault::NonFinitePolicy))
    );
    assert!(
        last.tick < 2000,
        "the fault ended the session: {}",
        last.tick
    );
    assert!(
        frames
            .iter()
            .all(|f| f.setpoint.iter().all(|v| v.is_finite()))
    );
    // A hold stop from the last safe setpoint: the speed carries over and
    // decays (no step), the setpoint coasts about v·τ.
    let speed = |i: usize, j: usize| (frames[i].setpoint[j] - frames[i - 1].setpoint[j]) / 1e-3;
    for j in 0..2 {
        let v = speed(999, j);
        for i in 1000..frames.len() {
            assert!(
                (speed(i, j) - speed(i - 1, j)).abs() < 0.5,
                "speed step at {i}"
            );
        }
        let coast = last.setpoint[j] - frames[999].setpoint[j];
        assert!(
            (coast - v * 0.05).abs() < 0.01 + 0.1 * v.abs() * 0.05,
            "{coast} vs {v}·τ"
        );
    }
}

/// A fake robot whose joint 0 reads 100 rad (a broken encoder, degrees for
/// radians) between 1 and 1.5 s.
struct FakeAbsurdRobot {
    inner: KinematicRobot,
}

impl Backend for FakeAbsurdRobot {
    fn joints(&self) -> &[JointLimits] {
        self.inner.joints()
    }
    fn read(&mut self, t: f64, measured: &mut [f64]) -> bool {
        let fresh = self.inner.read(t, measured);
        if (1.0..1.5).contains(&t) {
            measured[0] = 100.0;
        }
        fresh
    }
    fn write(&mut self, t: f64, positions: &[f64], velocities: &[f64]) {
        self.inner.write(t, positions, velocities);
    }
}

#[test]
fn measurements_far_outside_a_joints_range_are_counted_and_kept_out_of_the_coupling() {
    let p = pattern();
    let robot = FakeAbsurdRobot {
        inner: KinematicRobot::new(joints(3, 50.0), vec![0.0; 3]),
    };
    // The Fig 3 gains: a 100 rad error fed to eq 7 would stall the phase.
    let (frames, stats) = run(spawn(
        policy(&p, 200.0, 50.0),
        robot,
        SimulatedClock::new(),
        config(2000),
    )
    .expect("spawn"));
    assert_eq!(stats.implausible, 500, "one joint for 500 ticks");
    assert_eq!(stats.stale_ticks, 0, "the other driven joint was fresh");
    let rate = |a: usize, b: usize| {
        let mut total = 0.0;
        for w in frames[a..b].windows(2) {
            let mut d = w[1].phase - w[0].phase;
            if d < -std::f64::consts::PI {
                d += TAU;
            }
            total += d;
        }
        total / (TAU * (b - a - 1) as f64 * 1e-3)
    };
    let during = rate(1000, 1500);
    assert!(during > 0.98, "the phase kept its rate: {during}");
    assert!(
        frames[1000..1500]
            .iter()
            .all(|f| f.measured[0].abs() <= 1.2)
    );
}

#[test]
fn invalid_joint_limits_are_refused_before_the_thread_starts() {
    let p = pattern();
    for (lower, upper, max_velocity) in [(f64::NAN, 1.0, 5.0), (1.0, -1.0, 5.0), (-1.0, 1.0, 0.0)] {
        let mut limits = joints(3, 5.0);
        limits[1] = JointLimits {
            name: "bad".into(),
            lower,
            upper,
            max_velocity,
        };
        let robot = KinematicRobot::new(limits, vec![0.0; 3]);
        match spawn(
            policy(&p, 0.0, 0.0),
            robot,
            SimulatedClock::new(),
            config(10),
        ) {
            Err(EngineError::InvalidConfig(why)) => assert!(why.contains("`bad`"), "{why}"),
            other => panic!("expected a refusal, got {:?}", other.map(|_| ())),
        }
    }
}

/// Real time: the frame wake-up is notified after published frames only
/// while it is on (someone watches), so an unwatched session makes no
/// system call per frame.
#[cfg(target_os = "linux")]
#[test]
fn published_frames_wake_the_watcher_side_only_while_asked() {
    use std::time::Duration;
    let p = pattern();
    let robot = KinematicRobot::new(joints(3, 50.0), vec![0.0; 3]);
    let mut c = config(3000);
    c.frame_every = 1;
    let mut handle = spawn(policy(&p, 0.0, 0.0), robot, MonotonicClock::new(), c).expect("spawn");
    let signal = handle.frame_signal().expect("an eventfd on Linux").clone();
    let mut frames = Vec::new();
    std::thread::sleep(Duration::from_millis(50));
    assert_eq!(signal.drain(), 0, "off: nothing notified");
    handle.wake_on_frames(true);
    assert!(
        signal.wait(Duration::from_secs(5)).expect("poll"),
        "on: a published frame wakes the waiter"
    );
    std::thread::sleep(Duration::from_millis(20));
    let notified = signal.drain();
    handle.drain_frames(&mut frames);
    assert!(notified >= 5, "one notification per frame: {notified}");
    handle.wake_on_frames(false);
    std::thread::sleep(Duration::from_millis(5));
    signal.drain();
    std::thread::sleep(Duration::from_millis(50));
    assert_eq!(signal.drain(), 0, "off again: nothing notified");
    handle.send(Command::Stop(StopMode::Hold)).expect("stop");
    let _ = run(handle);
}
