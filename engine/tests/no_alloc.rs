//! The RT loop does not allocate inside a tick. The shared counting
//! allocator of `motion-testkit` counts heap operations made inside a
//! counting window, which the test backend opens and closes on the RT thread
//! itself (at fixed ticks, so every step of the ticks in between is
//! covered). A window that never opened would count nothing and prove
//! nothing, so each test also checks that the window opened once and saw
//! the ticks it should, and a control test injects an allocation inside a
//! tick and sees it counted.

mod support;

use std::f64::consts::TAU;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use motion_engine::*;
use motion_policy::{Demonstration, FitOptions, Frequency, Modulation, Policy, PolicyConfig, fit};
use motion_testkit::CountingAllocator;
use support::{FakeLoopbackRobot, LinkScript, tick_of};

#[global_allocator]
static ALLOC: CountingAllocator = CountingAllocator::new();

/// The counters are process-wide: tests that read them run one at a time.
static SERIAL: Mutex<()> = Mutex::new(());

/// The window opens at the read of this tick...
const OPEN_AT: u64 = 100;
/// ...and closes at the write of this one.
const CLOSE_AT: u64 = 3400;
/// The robot is silent (watchdog hold, then resume) in this window, s.
const SILENT: std::ops::Range<f64> = 1.6..1.9;
/// A remote robot's lease fence is closed from the first of these ticks
/// until the second (a `lease_expired` hold, then resume).
const FENCED: (u64, u64) = (2600, 2700);

/// A test probe around a robot: opens and closes the counting window on
/// the RT thread, counts the ticks it saw inside it, goes silent for a
/// while, and can allocate inside one tick (the positive control).
struct FakeWindowProbe {
    inner: Box<dyn Backend>,
    inject_at: Option<u64>,
    ticks_in_window: Arc<AtomicU64>,
    /// Ticks that saw the link lost.
    lost_ticks: Arc<AtomicU64>,
    /// The remote robot's lease fence, closed and renewed on the RT thread.
    fence: Arc<LeaseFence>,
    /// Ticks that saw the backend fenced.
    fenced_ticks: Arc<AtomicU64>,
    /// Ticks so far (one `fenced` call each).
    tick: u64,
}

impl Backend for FakeWindowProbe {
    fn joints(&self) -> &[JointLimits] {
        self.inner.joints()
    }
    fn read(&mut self, t: f64, m: &mut [f64]) -> bool {
        let k = tick_of(t);
        if k == OPEN_AT && t > 0.0 {
            ALLOC.open_window();
        }
        if (OPEN_AT..=CLOSE_AT).contains(&k) {
            self.ticks_in_window.fetch_add(1, Ordering::Relaxed);
        }
        if self.inject_at == Some(k) {
            std::hint::black_box(vec![k; 4]);
        }
        self.inner.read(t, m) && !SILENT.contains(&t)
    }
    fn write(&mut self, t: f64, p: &[f64], v: &[f64]) {
        self.inner.write(t, p, v);
        if tick_of(t) == CLOSE_AT {
            ALLOC.close_window();
        }
    }
    fn block(&mut self, start: f64, end: f64, mask: Vec<bool>) -> Result<(), Vec<bool>> {
        self.inner.block(start, end, mask)
    }
    fn link_lost(&mut self) -> bool {
        let lost = self.inner.link_lost();
        if lost {
            self.lost_ticks.fetch_add(1, Ordering::Relaxed);
        }
        lost
    }
    fn arrivals(&mut self) -> Option<&mut dyn Arrivals> {
        self.inner.arrivals()
    }
    fn fenced(&mut self) -> bool {
        if self.tick == FENCED.0 {
            self.fence.close();
        }
        if self.tick == FENCED.1 {
            self.fence
                .renew(std::time::Instant::now() + std::time::Duration::from_secs(3600));
        }
        self.tick += 1;
        let fenced = self.inner.fenced();
        if fenced {
            self.fenced_ticks.fetch_add(1, Ordering::Relaxed);
        }
        fenced
    }
}

/// The robots a counted session can drive.
#[derive(Debug, Clone, Copy)]
enum Robot {
    /// A kinematic robot.
    Kinematic,
    /// A remote robot (the loopback double) whose link is lost inside the
    /// window and comes back.
    Remote,
    /// A group: that remote robot and a kinematic one, one DOF on each.
    Group,
}

/// What one counted session saw.
struct Counted {
    allocations: u64,
    windows: u64,
    ticks_in_window: u64,
    lost_ticks: u64,
    /// Link-signal notifications the link side drained (remote robot).
    notified: u64,
    /// Waits of the RT thread on the remote robot's arrivals.
    arrival_waits: u64,
    /// Ticks that saw the remote robot fenced.
    fenced_ticks: u64,
    stats: SessionStats,
    frames: usize,
    /// Ticks recorded (and drained) before the record ring first filled.
    recorded: usize,
}

fn policy() -> Policy {
    let times: Vec<f64> = (0..=4000).map(|i| i as f64 * 1e-3).collect();
    let rows = times
        .iter()
        .map(|&t| vec![(TAU * t).sin(), (TAU * t).cos()])
        .collect();
    let demo = Demonstration::new(vec!["a".into(), "b".into()], times, rows).expect("demo");
    let opts = FitOptions {
        frequency_hz: Some(1.0),
        ..FitOptions::default()
    };
    let pattern = fit(&demo, &opts).expect("fit").pattern;
    let config = PolicyConfig {
        alpha_u: 10.0,
        alpha_y: 5.0,
        ..PolicyConfig::default()
    };
    Policy::new(&pattern, &config).expect("policy")
}

/// One session through a soft start, a modulation, a block, a watchdog
/// hold and resume (and for a remote robot a link loss and a new link) and
/// `stop`, counted between ticks `OPEN_AT` and `CLOSE_AT`.
fn counted_session(robot: Robot, stop: StopMode, inject_at: Option<u64>) -> Counted {
    let recorded_joints = joints_of(robot);
    let policy = policy();
    let targets = policy
        .resolve(&Modulation {
            amplitude_scale: Some(0.8),
            frequency: Some(Frequency::Scale(1.3)),
            midpoint_offset: Some(vec![0.1, -0.1]),
            ramp: 0.5,
            ..Modulation::default()
        })
        .expect("targets");
    let joints: Vec<JointLimits> = (0..3)
        .map(|i| JointLimits {
            name: format!("j{i}"),
            lower: -2.0,
            upper: 2.0,
            max_velocity: 20.0,
        })
        .collect();
    let script = LinkScript {
        lost: Some((2200, 2400)),
        ..LinkScript::default()
    };
    let mut remote = FakeLoopbackRobot::new(joints.clone(), vec![0.0; 3], script);
    let fence = Arc::new(LeaseFence::until(
        std::time::Instant::now() + std::time::Duration::from_secs(3600),
    ));
    remote.fence_with(fence.clone());
    let notified = remote.notified();
    let arrival_waits = remote.arrival_waits();
    let kinematic = KinematicRobot::new(joints, vec![0.0; 3]);
    let (inner, mapping, mask): (Box<dyn Backend>, _, _) = match robot {
        Robot::Kinematic => (Box::new(kinematic), vec![0, 2], vec![true, false, false]),
        Robot::Remote => (Box::new(remote), vec![0, 2], vec![true, false, false]),
        Robot::Group => {
            let member = |backend: Box<dyn Backend>| GroupMember { backend, links: 0 };
            let group =
                MultiBackend::new(vec![member(Box::new(remote)), member(Box::new(kinematic))])
                    .expect("group");
            let mut mask = vec![false; 6];
            mask[0] = true;
            mask[3] = true;
            (Box::new(group), vec![0, 5], mask)
        }
    };
    let block = Command::Block {
        start_in: 0.1,
        duration: 0.2,
        mask,
    };
    let config = SessionConfig {
        mapping,
        soft_start: 0.5,
        frame_every: 1,
        frame_capacity: 100,
        max_ticks: Some(4000),
        // Recorded (issue 11), with a ring that fills at tick 2998 (entry 0
        // is the pose), so both the record path and the full-ring path run
        // inside the window.
        record: true,
        record_capacity: 3000,
        schedule: vec![
            (1000, Command::SetTargets { targets, ramp: 0.5 }),
            (1200, block),
            (3000, Command::Stop(stop)),
        ],
        ..SessionConfig::default()
    };
    let ticks_in_window = Arc::new(AtomicU64::new(0));
    let lost_ticks = Arc::new(AtomicU64::new(0));
    let fenced_ticks = Arc::new(AtomicU64::new(0));
    let robot = FakeWindowProbe {
        inner,
        inject_at,
        ticks_in_window: ticks_in_window.clone(),
        lost_ticks: lost_ticks.clone(),
        fence,
        fenced_ticks: fenced_ticks.clone(),
        tick: 0,
    };
    let (in_windows, windows) = (ALLOC.in_windows(), ALLOC.windows());
    let mut handle = spawn(policy, robot, SimulatedClock::new(), config).expect("spawn");
    // Nobody drains frames: the watcher queue fills and frames are dropped
    // (counted), which must not allocate either; nor does the recording,
    // which is drained only at the end.
    while !handle.is_finished() {
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
    let mut record = RecordChunk::new(recorded_joints);
    handle.drain_record(&mut record);
    let stats = handle.stats();
    let mut frames = Vec::new();
    handle.drain_frames(&mut frames);
    handle.join();
    Counted {
        allocations: ALLOC.in_windows() - in_windows,
        windows: ALLOC.windows() - windows,
        ticks_in_window: ticks_in_window.load(Ordering::Relaxed),
        lost_ticks: lost_ticks.load(Ordering::Relaxed),
        notified: notified.load(Ordering::Relaxed),
        arrival_waits: arrival_waits.load(Ordering::Relaxed),
        fenced_ticks: fenced_ticks.load(Ordering::Relaxed),
        stats,
        frames: frames.len(),
        recorded: record.len(),
    }
}

/// Backend joints of a counted robot.
fn joints_of(robot: Robot) -> usize {
    match robot {
        Robot::Kinematic | Robot::Remote => 3,
        Robot::Group => 6,
    }
}

#[test]
fn the_rt_loop_allocates_nothing_in_steady_state() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    for (robot, stop) in [
        (Robot::Kinematic, StopMode::Hold),
        (Robot::Kinematic, StopMode::EndOfCycle),
        (Robot::Kinematic, StopMode::Decay { seconds: 0.5 }),
        (Robot::Remote, StopMode::Hold),
        (Robot::Group, StopMode::Decay { seconds: 0.5 }),
    ] {
        let c = counted_session(robot, stop, None);
        assert_eq!(c.windows, 1, "{stop:?}: the window opened once");
        assert_eq!(
            c.ticks_in_window,
            CLOSE_AT - OPEN_AT + 1,
            "{stop:?}: the window saw every tick it spans"
        );
        assert_eq!(c.frames, 100, "the first frames, then the full queue");
        assert!(c.stats.dropped_frames > 0, "the slow watcher path ran");
        assert!(c.stats.stale_ticks >= 200, "the watchdog hold ran");
        assert_eq!(c.recorded, 2999, "the record path ran");
        assert!(c.stats.record_lost > 0, "the full record ring path ran");
        if let Robot::Remote | Robot::Group = robot {
            // Down after tick 2200 until tick 2400 wrote, plus the tick
            // that sees the new link's epoch.
            assert_eq!(c.lost_ticks, 201, "the link-loss hold ran");
            assert_eq!(
                c.fenced_ticks,
                FENCED.1 - FENCED.0,
                "the lease-fence hold ran"
            );
            assert_eq!(
                c.notified,
                c.stats.ticks - c.fenced_ticks,
                "the link signal was notified after every setpoint (none is queued while fenced)"
            );
        }
        if let Robot::Remote = robot {
            // Every wait before a tick went through the robot's arrivals
            // (the eventfd drain and poll), ticks and missed deadlines
            // alike: the robot pushes its state inside the tick.
            assert!(
                c.arrival_waits >= CLOSE_AT - OPEN_AT,
                "the robot-pacing wait ran between ticks: {}",
                c.arrival_waits
            );
        }
        assert_eq!(
            c.allocations, 0,
            "{stop:?}: allocations on the RT thread inside ticks {OPEN_AT}..={CLOSE_AT}"
        );
    }
}

#[test]
fn an_allocation_inside_a_tick_is_counted() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let c = counted_session(Robot::Kinematic, StopMode::Hold, Some(2000));
    assert_eq!(c.windows, 1);
    assert!(
        c.allocations >= 1,
        "the injected allocation at tick 2000 was counted: {}",
        c.allocations
    );
    let outside = counted_session(Robot::Kinematic, StopMode::Hold, Some(OPEN_AT - 50));
    assert_eq!(outside.allocations, 0, "one before the window is not");
}
