//! Deterministic replay (issue 11): a recorded session replayed through the
//! live tick gives the same setpoints bit for bit, also when the live run
//! missed deadlines (skipped tick indices) and took commands from the
//! queue at ticks only the RT thread knew; a tampered recording is caught
//! at the tampered tick; a lost entry makes the recording incomplete.

mod support;

use std::time::{Duration, Instant};

use motion_engine::*;
use motion_policy::{Modulation, Policy};
use support::{joints, pattern, policy};

/// A test double: the real clock, except that the ticks at `stalls` wake
/// 4.5 ms late (the OS took the CPU away), so the session misses
/// deadlines and skips those tick indices.
struct FakeStallingClock {
    inner: MonotonicClock,
    stalls: Vec<Duration>,
}

impl Clock for FakeStallingClock {
    fn now(&self) -> Duration {
        self.inner.now()
    }
    fn sleep_until(&mut self, deadline: Duration) {
        self.inner.sleep_until(deadline);
        if let Some(i) = self.stalls.iter().position(|&s| deadline >= s) {
            self.stalls.remove(i);
            let late = self.inner.now() + Duration::from_micros(4_500);
            self.inner.sleep_until(late);
        }
    }
}

/// The session's policy as it was at the start (a fresh copy each call).
fn start_policy() -> Policy {
    policy(&pattern(), 200.0, 50.0)
}

fn session_config() -> SessionConfig {
    SessionConfig {
        mapping: vec![0, 2],
        soft_start: 0.2,
        frame_every: 4,
        max_ticks: Some(4000),
        record: true,
        // A scheduled command as well as queued ones.
        schedule: vec![(
            150,
            Command::Push {
                start_in: 0.0,
                duration: 0.1,
                link: 0,
                force: [1.0, 0.0, 0.0],
            },
        )],
        ..SessionConfig::default()
    }
}

/// Records a Fig 3-style session on the real clock: modulated at 0.4 s,
/// joint 0 blocked from 0.8 s for 0.8 s, stopped (hold) at 2.0 s; it
/// stalls at 0.3, 1.0 and 1.7 s. Returns the recording, its pose and the
/// session's statistics.
fn record_session() -> (RecordChunk, Vec<f64>, SessionStats) {
    let robot = KinematicRobot::new(joints(3, 50.0), vec![0.0; 3]);
    let clock = FakeStallingClock {
        inner: MonotonicClock::new(),
        stalls: [300, 1000, 1700].map(Duration::from_millis).to_vec(),
    };
    let mut handle = spawn(start_policy(), robot, clock, session_config()).expect("spawn");
    let shadow = start_policy();
    let targets = shadow
        .resolve(&Modulation {
            amplitude_scale: Some(1.3),
            ..Modulation::default()
        })
        .expect("resolve");
    let mut chunk = RecordChunk::new(3);
    let started = Instant::now();
    let mut script = vec![
        (0.4, Command::SetTargets { targets, ramp: 0.3 }),
        (
            0.8,
            Command::Block {
                start_in: 0.0,
                duration: 0.8,
                mask: vec![true, false, false],
            },
        ),
        (2.0, Command::Stop(StopMode::Hold)),
    ]
    .into_iter()
    .peekable();
    while !handle.is_finished() {
        if let Some((_, c)) = script.next_if(|(at, _)| started.elapsed().as_secs_f64() >= *at) {
            handle.send(c).expect("send");
        }
        handle.drain_record(&mut chunk);
        std::thread::sleep(Duration::from_millis(2));
    }
    handle.drain_record(&mut chunk);
    assert!(!handle.record_incomplete());
    let pose = handle.record_pose().expect("pose recorded").to_vec();
    let stats = handle.stats();
    handle.join();
    (chunk, pose, stats)
}

fn replay(chunk: &RecordChunk, pose: &[f64]) -> (ReplayReport, Vec<(u64, Vec<f64>)>) {
    let mut r =
        Replay::new(start_policy(), joints(3, 50.0), session_config(), pose).expect("replay");
    let mut rows = Vec::new();
    r.feed(chunk, |tick, sp| rows.push((tick, sp.to_vec())))
        .expect("feed");
    (r.report(), rows)
}

#[test]
fn a_recorded_session_with_missed_ticks_replays_bit_identically_and_tampering_is_caught() {
    let (chunk, pose, stats) = record_session();
    // The run did what the test is about: commands at ticks the RT thread
    // chose, skipped deadlines, the stop reached.
    assert_eq!(chunk.len() as u64, stats.ticks);
    assert!(stats.missed >= 3, "missed {}", stats.missed);
    let skipped = chunk.ticks.windows(2).filter(|w| w[1] > w[0] + 1).count();
    assert!(skipped >= 3, "{skipped} gaps in the tick indices");
    assert_eq!(chunk.commands.len(), 3, "{:?}", chunk.commands);
    assert_eq!(stats.record_lost, 0);

    // Through storage's encoding, as the daemon does.
    let chunk = RecordChunk::decode(&chunk.encode()).expect("decode");
    let (report, rows) = replay(&chunk, &pose);
    assert_eq!(report.first_difference, None);
    assert_eq!(report.ticks, stats.ticks);
    assert_eq!(rows.len(), chunk.len());
    assert!(rows.iter().zip(&chunk.ticks).all(|((t, _), k)| t == k));

    // Tamper one measurement of the blocked joint, mid-block (coupled).
    let i = chunk
        .ticks
        .iter()
        .position(|&k| k >= 1200)
        .expect("tick 1200");
    let mut bad = chunk.clone();
    bad.measured[i * 3] += 1e-3;
    let d = replay(&bad, &pose)
        .0
        .first_difference
        .expect("a tampered measurement must show");
    assert_eq!(d.tick, chunk.ticks[i]);

    // Tamper one recorded setpoint: the difference is there, with both values.
    let mut bad = chunk.clone();
    let j = 2;
    bad.setpoints[i * 3 + j] = f64::from_bits(bad.setpoints[i * 3 + j].to_bits() ^ 1);
    let (report, _) = replay(&bad, &pose);
    let d = report
        .first_difference
        .expect("a tampered setpoint must show");
    assert_eq!((d.tick, d.joint), (chunk.ticks[i], j));
    assert_eq!(d.recorded.to_bits(), bad.setpoints[i * 3 + j].to_bits());
    assert_eq!(d.replayed.to_bits(), chunk.setpoints[i * 3 + j].to_bits());
    assert_eq!(report.ticks, stats.ticks, "the replay runs to the end");

    // A modulation taken one tick later is caught (a block
    // acts on the robot, whose measurements are what was recorded).
    let mut bad = chunk.clone();
    let at = bad.commands[0].0;
    let next = chunk.ticks[chunk.ticks.iter().position(|&k| k == at).expect("tick") + 1];
    bad.commands[0].0 = next;
    let d = replay(&bad, &pose)
        .0
        .first_difference
        .expect("a moved command must show");
    // (A ramp's first tick moves the parameters by nothing; the next one shows.)
    assert!(
        (at..=next).contains(&d.tick),
        "{} not in {at}..={next}",
        d.tick
    );
}

#[test]
fn a_full_record_ring_makes_the_recording_incomplete() {
    let robot = KinematicRobot::new(joints(3, 50.0), vec![0.0; 3]);
    let config = SessionConfig {
        record_capacity: 16,
        max_ticks: Some(200),
        ..session_config()
    };
    let mut handle = spawn(start_policy(), robot, SimulatedClock::new(), config).expect("spawn");
    while !handle.is_finished() {
        std::thread::sleep(Duration::from_millis(1));
    }
    let mut chunk = RecordChunk::new(3);
    handle.drain_record(&mut chunk);
    let stats = handle.stats();
    assert!(stats.record_lost > 0);
    assert!(handle.record_incomplete());
    // What was kept ends before the first lost entry (the pose is entry 0).
    assert_eq!(chunk.len(), 15);
    assert_eq!(chunk.ticks, (0..15).collect::<Vec<_>>());
    // The kept prefix still replays identically.
    let pose = handle.record_pose().expect("pose").to_vec();
    let (report, _) = replay(&chunk, &pose);
    assert_eq!(report.first_difference, None);
    assert_eq!(report.ticks, 15);
}

/// A kinematic robot whose lease fence closes for a stretch of ticks (a
/// test double for a daemon that could not renew its lease).
struct FakeFencedRobot {
    inner: KinematicRobot,
    closed: std::ops::Range<u64>,
    tick: u64,
}

impl Backend for FakeFencedRobot {
    fn joints(&self) -> &[JointLimits] {
        self.inner.joints()
    }
    fn read(&mut self, t: f64, measured: &mut [f64]) -> bool {
        self.inner.read(t, measured)
    }
    fn write(&mut self, t: f64, positions: &[f64], velocities: &[f64]) {
        self.inner.write(t, positions, velocities);
    }
    fn fenced(&mut self) -> bool {
        let fenced = self.closed.contains(&self.tick);
        self.tick += 1;
        fenced
    }
}

#[test]
fn a_fenced_stretch_is_recorded_and_replays_bit_identically() {
    let robot = FakeFencedRobot {
        inner: KinematicRobot::new(joints(3, 50.0), vec![0.0; 3]),
        closed: 800..1000,
        tick: 0,
    };
    let config = SessionConfig {
        max_ticks: Some(2000),
        schedule: Vec::new(),
        ..session_config()
    };
    let mut handle =
        spawn(start_policy(), robot, SimulatedClock::new(), config.clone()).expect("spawn");
    let mut chunk = RecordChunk::new(3);
    while !handle.is_finished() {
        handle.drain_record(&mut chunk);
        std::thread::sleep(Duration::from_millis(1));
    }
    handle.drain_record(&mut chunk);
    let pose = handle.record_pose().expect("pose").to_vec();
    handle.join();
    let chunk = RecordChunk::decode(&chunk.encode()).expect("decode");
    // The fence flag (8) is on exactly the fenced ticks.
    let fenced: Vec<u64> = chunk
        .ticks
        .iter()
        .zip(&chunk.flags)
        .filter(|(_, f)| **f & 8 != 0)
        .map(|(k, _)| *k)
        .collect();
    assert_eq!(fenced, (800..1000).collect::<Vec<_>>());
    let replay = |chunk: &RecordChunk| {
        let mut r =
            Replay::new(start_policy(), joints(3, 50.0), config.clone(), &pose).expect("replay");
        r.feed(chunk, |_, _| {}).expect("feed");
        r.report()
    };
    let report = replay(&chunk);
    assert_eq!(report.first_difference, None, "identical with the fence");
    assert_eq!(report.ticks, 2000);
    // Without the flag at the first fenced tick, the replay plays on where
    // the session held: the flag is what the replay needs.
    let mut bad = chunk.clone();
    let i = chunk
        .ticks
        .iter()
        .position(|&k| k == 800)
        .expect("tick 800");
    bad.flags[i] &= !8;
    let d = replay(&bad)
        .first_difference
        .expect("a dropped fence flag must show");
    assert_eq!(d.tick, 800);
}
