//! Sessions on remote robots and groups: link loss, silence, resume, and
//! several robots in one session. Simulated time unless stated.

mod support;

use std::f64::consts::TAU;

use motion_engine::*;
use support::{FakeFlakyRobot, config, joints, pattern, policy, run};

/// A session on a remote robot played by the loopback double, with joint
/// speeds far above the pattern's so nothing is clamped.
fn remote_session(script: support::LinkScript, ticks: u64) -> (Vec<Frame>, SessionStats) {
    let p = pattern();
    let robot = support::FakeLoopbackRobot::new(joints(3, 50.0), vec![0.0; 3], script);
    let mut c = config(ticks);
    c.soft_start = 0.2;
    run(spawn(policy(&p, 0.0, 0.0), robot, SimulatedClock::new(), c).expect("spawn"))
}

fn holding(f: &Frame) -> Option<HoldCause> {
    assert_eq!(
        f.hold_cause.is_some(),
        f.state == SessionState::Holding,
        "{f:?}"
    );
    f.hold_cause
}

#[test]
fn a_lost_link_holds_at_the_next_tick_and_a_new_link_resumes_through_the_blend() {
    let script = support::LinkScript {
        lost: Some((1000, 1500)),
        ..Default::default()
    };
    let (frames, stats) = remote_session(script, 3000);
    assert_eq!(frames.len(), 3000);
    assert_eq!(frames[1000].state, SessionState::Running, "before the loss");
    // Reported after tick 1000 wrote: tick 1001 holds, 99 ticks before the
    // watchdog could have.
    assert_eq!(holding(&frames[1001]), Some(HoldCause::LinkLost));
    assert!(
        frames[1001..=1500]
            .iter()
            .all(|f| holding(f) == Some(HoldCause::LinkLost)),
        "a lost link stays the cause, however long it is down"
    );
    let phase = frames[1001].phase;
    assert!(
        frames[1001..=1500].iter().all(|f| f.phase == phase),
        "phase paused"
    );
    let resumed = frames[1501..]
        .iter()
        .position(|f| f.state != SessionState::Holding)
        .expect("resumed")
        + 1501;
    assert!(
        resumed <= 1502,
        "first fresh state of the new link: {resumed}"
    );
    assert_eq!(
        frames[resumed].state,
        SessionState::Starting,
        "through the blend"
    );
    assert_eq!(frames[resumed + 600].state, SessionState::Running);
    assert_eq!(stats.clamped, 0, "the blend needs no clamping");
}

#[test]
fn silence_on_an_open_link_holds_after_the_watchdog_not_before() {
    let script = support::LinkScript {
        silent: Some((1000, 1400)),
        ..Default::default()
    };
    let (frames, _) = remote_session(script, 2500);
    // The last state came at tick 999; the watchdog is 0.1 s.
    assert!(
        frames[1000..1100].iter().all(|f| holding(f).is_none()),
        "within the watchdog"
    );
    assert_eq!(holding(&frames[1100]), Some(HoldCause::Silent));
    assert!(
        frames[1100..1400]
            .iter()
            .all(|f| holding(f) == Some(HoldCause::Silent))
    );
    assert_eq!(
        frames[1400].state,
        SessionState::Starting,
        "states again: resumed"
    );
}

#[test]
fn a_new_link_that_sends_nothing_turns_the_hold_silent_after_the_watchdog() {
    // Down from 1000 to 1200, then up but silent until 1600.
    let script = support::LinkScript {
        lost: Some((1000, 1200)),
        silent: Some((1201, 1600)),
    };
    let (frames, _) = remote_session(script, 2500);
    assert!(
        frames[1001..1300]
            .iter()
            .all(|f| holding(f) == Some(HoldCause::LinkLost))
    );
    // Silence is counted from the link coming up (tick 1201), not from the
    // last state before the loss.
    assert!(
        frames[1302..1600]
            .iter()
            .all(|f| holding(f) == Some(HoldCause::Silent))
    );
    assert_eq!(frames[1600].state, SessionState::Starting);
}

/// The daemon's link side for a real-clock test: echoes each setpoint back
/// as the robot's state (a robot that tracks perfectly).
struct FakeEchoLink {
    ends: RemoteLinkEnds,
    setpoint: Setpoint,
    seq: u64,
    echoing: bool,
}

impl FakeEchoLink {
    fn serve(&mut self) {
        while self.echoing && self.ends.pop_setpoint(&mut self.setpoint) {
            self.seq += 1;
            self.ends
                .push_measurement(self.seq, &self.setpoint.position);
        }
    }

    /// Serves the link until `done` holds (at most 20 s: a generous bound
    /// that only a broken session reaches).
    fn serve_until(
        &mut self,
        handle: &SessionHandle,
        what: &str,
        done: impl Fn(&SessionHandle) -> bool,
    ) {
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(20);
        while !done(handle) {
            assert!(
                std::time::Instant::now() < deadline,
                "timed out waiting for {what}"
            );
            self.serve();
            std::thread::sleep(std::time::Duration::from_micros(500));
        }
    }
}

#[test]
fn a_lost_link_holds_within_two_ticks_with_the_real_clock() {
    let p = pattern();
    let (be, ends) = remote_backend(joints(3, 50.0), vec![0.0; 3]);
    let mut c = config(60_000);
    c.soft_start = 0.05;
    // Silence can never hold this test: only the link loss can.
    c.watchdog = 5.0;
    let handle = spawn(policy(&p, 0.0, 0.0), be, MonotonicClock::new(), c).expect("spawn");
    let mut link = FakeEchoLink {
        ends,
        setpoint: Setpoint::default(),
        seq: 0,
        echoing: true,
    };
    link.serve_until(&handle, "running", |h| {
        h.state() == SessionState::Running && h.stats().ticks > 300
    });
    let before = handle.stats().ticks;
    link.ends.report_link_lost();
    let after = handle.stats().ticks;
    assert!(!link.ends.is_link_up());
    link.echoing = false;
    link.serve_until(&handle, "the hold", |h| {
        h.hold_cause() == Some(HoldCause::LinkLost)
    });
    assert_eq!(handle.status().state, SessionState::Holding);
    link.ends.discard_setpoints();
    link.ends.report_link_up();
    link.echoing = true;
    link.serve_until(&handle, "the resume", |h| {
        h.state() == SessionState::Running
    });
    assert_eq!(handle.hold_cause(), None);
    let mut handle = handle;
    handle.send(Command::Stop(StopMode::Hold)).expect("stop");
    let (frames, stats) = run(handle);
    assert_eq!(stats.dropped_frames, 0, "one frame per executed tick");
    // Frame i is the i-th executed tick; `after` ticks had ended when the
    // loss was reported, so tick `after` may have missed it, and tick
    // `after + 1` cannot have.
    let first = frames
        .iter()
        .position(|f| f.state == SessionState::Holding)
        .expect("held");
    assert!(
        (before as usize..=after as usize + 1).contains(&first),
        "held at executed tick {first}; the loss came after {before}..{after}"
    );
    assert_eq!(frames[first].hold_cause, Some(HoldCause::LinkLost));
}

#[test]
fn an_expired_lease_holds_by_itself_sends_nothing_and_a_renewal_resumes() {
    use std::sync::Arc;
    use std::sync::atomic::Ordering;
    use std::time::{Duration, Instant};
    let p = pattern();
    let (mut be, ends) = remote_backend(joints(3, 50.0), vec![0.0; 3]);
    // Nobody renews it: the RT thread must notice the deadline on its own.
    let deadline = Instant::now() + Duration::from_millis(400);
    let fence = Arc::new(LeaseFence::until(deadline));
    be.fence_with(fence.clone());
    let mut c = config(60_000);
    c.soft_start = 0.05;
    c.watchdog = 5.0;
    let handle = spawn(policy(&p, 0.0, 0.0), be, MonotonicClock::new(), c).expect("spawn");
    let mut link = FakeEchoLink {
        ends,
        setpoint: Setpoint::default(),
        seq: 0,
        echoing: true,
    };
    link.serve_until(&handle, "running", |h| {
        h.state() == SessionState::Running || Instant::now() >= deadline
    });
    link.serve_until(&handle, "the fence", |h| {
        h.hold_cause() == Some(HoldCause::LeaseExpired)
    });
    assert!(Instant::now() >= deadline, "not before the deadline");
    // Nothing reaches the robot while fenced, though the RT thread keeps
    // ticking (and withholding: counted).
    let fenced = |l: &FakeEchoLink| l.ends.counters().fenced_setpoints.load(Ordering::Relaxed);
    let fenced_before = fenced(&link);
    let waiting = Instant::now();
    while fenced(&link) < fenced_before + 20 {
        assert!(
            waiting.elapsed() < Duration::from_secs(20),
            "the RT thread stopped ticking"
        );
        assert!(
            !link.ends.pop_setpoint(&mut link.setpoint),
            "a setpoint reached the link while the lease was expired"
        );
        std::thread::sleep(Duration::from_millis(1));
    }
    assert_eq!(handle.hold_cause(), Some(HoldCause::LeaseExpired));
    // The same lease renewed (nobody else took it): the hold's setpoints
    // flow again, the echo makes them fresh states, and the session resumes.
    fence.renew(Instant::now() + Duration::from_secs(3600));
    link.serve_until(&handle, "the resume", |h| {
        h.state() == SessionState::Running
    });
    let mut handle = handle;
    handle.send(Command::Stop(StopMode::Hold)).expect("stop");
    let (frames, _) = run(handle);
    let first = frames
        .iter()
        .position(|f| f.state == SessionState::Holding)
        .expect("held");
    assert_eq!(frames[first].hold_cause, Some(HoldCause::LeaseExpired));
}

#[test]
fn a_group_waits_for_a_blocked_member_and_holds_for_a_silent_one() {
    let p = pattern();
    // DOF a on member 0's joint 1, DOF b on member 1's joint 0.
    let members = || {
        vec![
            GroupMember {
                backend: Box::new(KinematicRobot::new(joints(2, 50.0), vec![0.0; 2])),
                links: 0,
            },
            GroupMember {
                backend: Box::new(FakeFlakyRobot {
                    inner: KinematicRobot::new(joints(2, 50.0), vec![0.0; 2]),
                }),
                links: 0,
            },
        ]
    };
    let group = MultiBackend::new(members()).expect("group");
    let ranges = group.joint_ranges();
    assert_eq!(ranges, [0..2, 2..4]);
    let mut c = config(4000);
    c.mapping = vec![ranges[0].start + 1, ranges[1].start];
    // Fig 3 through the group: block member 0's driven joint from 2.2 s.
    let mut mask = vec![false; 4];
    mask[ranges[0].start + 1] = true;
    c.schedule = vec![(
        2200,
        Command::Block {
            start_in: 0.0,
            duration: 1.0,
            mask,
        },
    )];
    let (frames, stats) =
        run(spawn(policy(&p, 2000.0, 50.0), group, SimulatedClock::new(), c).expect("spawn"));
    // Member 1 is silent from 1 to 2 s: the whole group holds.
    assert_eq!(holding(&frames[1050]), None);
    assert_eq!(holding(&frames[1101]), Some(HoldCause::Silent));
    assert!(stats.stale_ticks >= 999);
    assert_eq!(
        frames[2100].state,
        SessionState::Starting,
        "resumed together"
    );
    // Blocking one member's joint stalls the rhythm both members play.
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
    assert!(rate(3400, 3990) > 0.9, "{}", rate(3400, 3990));
    let blocked = rate(2500, 3100);
    assert!(
        blocked < 0.2,
        "the group waits for its blocked member: {blocked}"
    );
    let held = frames[2300].measured[0];
    assert!(
        frames[2300..3100].iter().all(|f| f.measured[0] == held),
        "the block reached member 0's joint"
    );
}
