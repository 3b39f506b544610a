//! Test doubles and helpers shared by the engine's integration tests (a
//! 2-DOF pattern, joints, session runner; robots that fail on purpose).
// Each test crate uses its own subset.
#![allow(dead_code)]

use std::f64::consts::TAU;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use motion_engine::{
    Arrivals, Backend, Frame, JointLimits, KinematicRobot, RemoteBackend, RemoteLinkEnds,
    SessionConfig, SessionHandle, SessionStats, Setpoint, remote_backend,
};
use motion_policy::{Demonstration, FitOptions, Pattern, Policy, PolicyConfig, fit};

/// A 2-DOF 1 Hz pattern (DOF 1 is the paper's Fig 2 signal).
pub(crate) fn pattern() -> Pattern {
    let times: Vec<f64> = (0..=8000).map(|i| i as f64 * 1e-3).collect();
    let rows = times
        .iter()
        .map(|&t| {
            vec![
                0.5 * (TAU * t).sin(),
                0.3 * ((TAU * t).sin() + (3.0 * TAU * t).cos()),
            ]
        })
        .collect();
    let demo = Demonstration::new(vec!["a".into(), "b".into()], times, rows).expect("demo");
    let opts = FitOptions {
        frequency_hz: Some(1.0),
        ..FitOptions::default()
    };
    fit(&demo, &opts).expect("fit").pattern
}

pub(crate) fn joints(m: usize, vmax: f64) -> Vec<JointLimits> {
    (0..m)
        .map(|i| JointLimits {
            name: format!("j{i}"),
            lower: -1.2,
            upper: 1.2,
            max_velocity: vmax,
        })
        .collect()
}

pub(crate) fn policy(p: &Pattern, alpha_u: f64, alpha_y: f64) -> Policy {
    Policy::new(
        p,
        &PolicyConfig {
            alpha_u,
            alpha_y,
            ..PolicyConfig::default()
        },
    )
    .expect("policy")
}

pub(crate) fn run(handle: SessionHandle) -> (Vec<Frame>, SessionStats) {
    let mut handle = handle;
    let mut frames = Vec::new();
    while !handle.is_finished() {
        handle.drain_frames(&mut frames);
        std::thread::sleep(std::time::Duration::from_millis(1));
    }
    handle.drain_frames(&mut frames);
    let stats = handle.stats();
    handle.join();
    (frames, stats)
}

pub(crate) fn config(ticks: u64) -> SessionConfig {
    SessionConfig {
        mapping: vec![0, 2],
        soft_start: 0.0,
        frame_every: 1,
        frame_capacity: 20_000,
        max_ticks: Some(ticks),
        ..SessionConfig::default()
    }
}

/// A fake robot whose link goes silent between 1 and 2 s (fault injection).
pub(crate) struct FakeFlakyRobot {
    pub(crate) inner: KinematicRobot,
}

impl Backend for FakeFlakyRobot {
    fn joints(&self) -> &[JointLimits] {
        self.inner.joints()
    }
    fn read(&mut self, t: f64, measured: &mut [f64]) -> bool {
        let fresh = self.inner.read(t, measured);
        fresh && !(1.0..2.0).contains(&t)
    }
    fn write(&mut self, t: f64, positions: &[f64], velocities: &[f64]) {
        self.inner.write(t, positions, velocities);
    }
}

/// Tick index of session time `t` at 1 kHz.
pub(crate) fn tick_of(t: f64) -> u64 {
    (t * 1e3).round() as u64
}

/// When a [`FakeLoopbackRobot`]'s link misbehaves, in ticks at 1 kHz.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct LinkScript {
    /// `(from, to)`: the link side reports the link lost after tick `from`
    /// has written (the daemon saw the stream end then), sends nothing
    /// while it is down, and reports a new link up after tick `to` has
    /// written (discarding the setpoints queued meanwhile).
    pub(crate) lost: Option<(u64, u64)>,
    /// `[from, to)`: no state is sent on the open link (silence).
    pub(crate) silent: Option<(u64, u64)>,
}

/// A remote robot and the daemon's link task played on the RT thread (a
/// test double, so it keeps up with simulated time): the session drives a
/// real [`RemoteBackend`]; each tick the double forwards the queued
/// setpoints to a kinematic robot and sends its pose back as a joint state,
/// as the link would, misbehaving as its [`LinkScript`] says.
pub(crate) struct FakeLoopbackRobot {
    backend: RemoteBackend,
    ends: RemoteLinkEnds,
    robot: KinematicRobot,
    script: LinkScript,
    setpoint: Setpoint,
    pose: Vec<f64>,
    seq: u64,
    /// Notifications of the pair's link signal the link side drained.
    notified: Arc<AtomicU64>,
    /// Waits of the RT thread on the robot's arrivals (robot pacing).
    arrival_waits: Arc<AtomicU64>,
}

impl FakeLoopbackRobot {
    /// A robot with `joints`, at `initial` (rad).
    pub(crate) fn new(joints: Vec<JointLimits>, initial: Vec<f64>, script: LinkScript) -> Self {
        let m = joints.len();
        let (backend, ends) = remote_backend(joints.clone(), initial.clone());
        Self {
            backend,
            ends,
            robot: KinematicRobot::new(joints, initial),
            script,
            setpoint: Setpoint {
                position: Vec::with_capacity(m),
                velocity: Vec::with_capacity(m),
                ..Setpoint::default()
            },
            pose: vec![0.0; m],
            seq: 0,
            notified: Arc::new(AtomicU64::new(0)),
            arrival_waits: Arc::new(AtomicU64::new(0)),
        }
    }

    /// Drives the robot only while `fence` is open (the real backend's
    /// [`RemoteBackend::fence_with`]).
    pub(crate) fn fence_with(&mut self, fence: Arc<motion_engine::LeaseFence>) {
        self.backend.fence_with(fence);
    }

    /// The count of the RT thread's waits on this robot's arrivals so far
    /// (the robot-pacing path between ticks).
    pub(crate) fn arrival_waits(&self) -> Arc<AtomicU64> {
        self.arrival_waits.clone()
    }

    /// The count of link-signal notifications drained by the link side so
    /// far (it drains after every tick while the link is up, before taking
    /// the setpoints, as the daemon does).
    pub(crate) fn notified(&self) -> Arc<AtomicU64> {
        self.notified.clone()
    }

    fn link_down_at(&self, k: u64) -> bool {
        self.script
            .lost
            .is_some_and(|(from, to)| k > from && k <= to)
    }

    fn silent_at(&self, k: u64) -> bool {
        self.script
            .silent
            .is_some_and(|(from, to)| (from..to).contains(&k))
    }
}

impl Backend for FakeLoopbackRobot {
    fn joints(&self) -> &[JointLimits] {
        self.backend.joints()
    }

    fn read(&mut self, t: f64, measured: &mut [f64]) -> bool {
        let k = tick_of(t);
        if t > 0.0 && !self.link_down_at(k) && !self.silent_at(k) {
            self.robot.read(t, &mut self.pose);
            self.seq += 1;
            self.ends.push_measurement(self.seq, &self.pose);
        }
        self.backend.read(t, measured)
    }

    fn write(&mut self, t: f64, positions: &[f64], velocities: &[f64]) {
        self.backend.write(t, positions, velocities);
        let k = tick_of(t);
        if !self.link_down_at(k) {
            if let Some(signal) = self.ends.signal() {
                self.notified.fetch_add(signal.drain(), Ordering::Relaxed);
            }
            while self.ends.pop_setpoint(&mut self.setpoint) {
                self.robot
                    .write(t, &self.setpoint.position, &self.setpoint.velocity);
            }
        }
        match self.script.lost {
            Some((from, _)) if k == from => self.ends.report_link_lost(),
            Some((_, to)) if k == to => {
                self.ends.discard_setpoints();
                self.ends.report_link_up();
            }
            _ => {}
        }
    }

    fn link_lost(&mut self) -> bool {
        self.backend.link_lost()
    }

    fn fenced(&mut self) -> bool {
        self.backend.fenced()
    }

    fn arrivals(&mut self) -> Option<&mut dyn Arrivals> {
        Some(self)
    }
}

/// The real backend's arrivals, with the waits counted.
impl Arrivals for FakeLoopbackRobot {
    fn pending(&self) -> usize {
        self.backend.pending()
    }

    fn wait(&mut self, timeout: std::time::Duration, seen: usize) {
        self.arrival_waits.fetch_add(1, Ordering::Relaxed);
        self.backend.wait(timeout, seen);
    }
}
