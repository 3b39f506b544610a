//! Helpers shared by the simulator's integration tests: fixtures, a spy
//! backend that records every joint of a session (not only the mapped
//! ones that frames carry), a pattern maker and a simulated-time session
//! runner that checks every joint stayed finite and inside its range.

use std::sync::{Arc, Mutex};

use motion_engine::{Backend, Command, Frame, JointLimits, SessionConfig, SimulatedClock, spawn};
use motion_policy::{Demonstration, FitOptions, Policy, PolicyConfig, fit};
use motion_sim::{HumanoidModel, HumanoidSim, LIMIT_TOLERANCE, SimOptions};

pub(crate) fn fixture(name: &str) -> String {
    let path = format!("{}/tests/urdf/{name}", env!("CARGO_MANIFEST_DIR"));
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"))
}

pub(crate) fn load(name: &str) -> HumanoidModel {
    HumanoidModel::from_urdf(&fixture(name)).unwrap_or_else(|e| panic!("{name}: {e}"))
}

pub(crate) fn index(model: &HumanoidModel, name: &str) -> usize {
    model
        .joints()
        .iter()
        .position(|j| j.limits.name == name)
        .unwrap_or_else(|| panic!("no driven joint {name}"))
}

/// What the spy saw of every joint, driven and mimic, over a session.
#[derive(Debug, Default)]
pub(crate) struct Seen {
    pub(crate) ticks: usize,
    pub(crate) min: Vec<f64>,
    pub(crate) max: Vec<f64>,
    pub(crate) mimic_min: Vec<f64>,
    pub(crate) mimic_max: Vec<f64>,
    /// Largest |mimic − (multiplier · master + offset)| after the first
    /// 0.2 s, for mimics whose target is not clamped, rad.
    pub(crate) mimic_error: f64,
    pub(crate) nonfinite: Option<String>,
}

/// A backend spy around the simulator: records every joint's angle
/// (not only the mapped ones that frames carry) at each read.
struct SpyBackend {
    sim: HumanoidSim,
    model: HumanoidModel,
    mimic: Vec<f64>,
    seen: Arc<Mutex<Seen>>,
}

impl Backend for SpyBackend {
    fn joints(&self) -> &[JointLimits] {
        self.sim.joints()
    }

    fn read(&mut self, t: f64, measured: &mut [f64]) -> bool {
        let fresh = self.sim.read(t, measured);
        self.sim.mimic_angles(&mut self.mimic);
        let mut s = self.seen.lock().expect("seen");
        s.ticks += 1;
        let names = self.model.joints().iter().map(|j| j.limits.name.as_str());
        let mimic_names = self.model.mimic_joints().iter().map(|m| m.name.as_str());
        for (name, v) in names
            .chain(mimic_names)
            .zip(measured.iter().chain(&self.mimic))
        {
            if !v.is_finite() && s.nonfinite.is_none() {
                s.nonfinite = Some(format!("{name} = {v} at {t} s"));
            }
        }
        for (k, &v) in measured.iter().enumerate() {
            s.min[k] = s.min[k].min(v);
            s.max[k] = s.max[k].max(v);
        }
        for (k, (&v, m)) in self.mimic.iter().zip(self.model.mimic_joints()).enumerate() {
            s.mimic_min[k] = s.mimic_min[k].min(v);
            s.mimic_max[k] = s.mimic_max[k].max(v);
            let want = m.multiplier * measured[m.master] + m.offset;
            if t > 0.2 && (m.lower..=m.upper).contains(&want) {
                s.mimic_error = s.mimic_error.max((v - want).abs());
            }
        }
        fresh
    }

    fn write(&mut self, t: f64, positions: &[f64], velocities: &[f64]) {
        self.sim.write(t, positions, velocities);
    }

    fn block(&mut self, start: f64, end: f64, mask: Vec<bool>) -> Result<(), Vec<bool>> {
        self.sim.block(start, end, mask)
    }

    fn push(&mut self, start: f64, end: f64, link: usize, force: [f64; 3]) -> bool {
        self.sim.push(start, end, link, force)
    }
}

/// A 1 Hz pattern for the driven joints `joints`, each swinging `amp`
/// rad (at most 30% of its range) about `mid` (clamped inside its range).
pub(crate) fn pattern_for(
    model: &HumanoidModel,
    joints: &[(usize, f64, f64)],
) -> motion_policy::Pattern {
    let times: Vec<f64> = (0..400).map(|i| i as f64 / 100.0).collect();
    let limits: Vec<&JointLimits> = joints
        .iter()
        .map(|&(k, _, _)| &model.joints()[k].limits)
        .collect();
    let rows = times
        .iter()
        .map(|&t| {
            let w = std::f64::consts::TAU * t;
            joints
                .iter()
                .zip(&limits)
                .enumerate()
                .map(|(i, (&(_, mid, amp), l))| {
                    let a = amp.min(0.3 * (l.upper - l.lower));
                    let mid = mid.clamp(l.lower + a + 0.05, l.upper - a - 0.05);
                    mid + a * (w + i as f64).sin()
                })
                .collect()
        })
        .collect();
    let names = limits.iter().map(|l| l.name.clone()).collect();
    let demo = Demonstration::new(names, times, rows).expect("demo");
    fit(&demo, &FitOptions::default()).expect("fit").pattern
}

/// Plays `pattern` on `model` for `seconds` of simulated time; returns the
/// frames and what the spy saw, after checking every joint stayed finite
/// and inside its range (plus [`LIMIT_TOLERANCE`]).
pub(crate) fn play(
    model: &HumanoidModel,
    pattern: &motion_policy::Pattern,
    mapping: Vec<usize>,
    seconds: f64,
) -> (Vec<Frame>, Seen) {
    play_with(model, pattern, mapping, seconds, Vec::new())
}

/// [`play`] with commands applied at exact ticks (blocks, pushes, stops).
pub(crate) fn play_with(
    model: &HumanoidModel,
    pattern: &motion_policy::Pattern,
    mapping: Vec<usize>,
    seconds: f64,
    schedule: Vec<(u64, Command)>,
) -> (Vec<Frame>, Seen) {
    let policy = Policy::new(pattern, &PolicyConfig::default()).expect("policy");
    let ticks = (seconds / policy.dt()).round() as u64;
    let stops = schedule.iter().any(|(_, c)| matches!(c, Command::Stop(_)));
    let sim = HumanoidSim::new(model, &SimOptions::default(), policy.dt()).expect("sim");
    let n = model.joints().len();
    let m = model.mimic_joints().len();
    let seen = Arc::new(Mutex::new(Seen {
        min: vec![f64::INFINITY; n],
        max: vec![f64::NEG_INFINITY; n],
        mimic_min: vec![f64::INFINITY; m],
        mimic_max: vec![f64::NEG_INFINITY; m],
        ..Seen::default()
    }));
    let spy = SpyBackend {
        sim,
        model: model.clone(),
        mimic: vec![0.0; m],
        seen: seen.clone(),
    };
    let config = SessionConfig {
        mapping,
        soft_start: 0.3,
        frame_every: 1,
        frame_capacity: 10_000,
        max_ticks: Some(ticks),
        schedule,
        ..SessionConfig::default()
    };
    let mut handle = spawn(policy, spy, SimulatedClock::new(), config).expect("spawn");
    let mut frames = Vec::new();
    while !handle.is_finished() {
        handle.drain_frames(&mut frames);
        std::thread::sleep(std::time::Duration::from_millis(1));
    }
    handle.drain_frames(&mut frames);
    handle.join();
    let seen = Arc::try_unwrap(seen)
        .expect("the session ended")
        .into_inner()
        .expect("seen");
    // A stop ends the session early; otherwise it runs every tick.
    assert!(
        seen.ticks as u64 >= ticks || stops,
        "{}: {} ticks of {ticks}",
        model.name(),
        seen.ticks
    );
    assert_eq!(seen.nonfinite, None, "{}", model.name());
    for (k, j) in model.joints().iter().enumerate() {
        let l = &j.limits;
        assert!(
            seen.min[k] >= l.lower - LIMIT_TOLERANCE && seen.max[k] <= l.upper + LIMIT_TOLERANCE,
            "{}: {} went [{}, {}] outside [{}, {}]",
            model.name(),
            l.name,
            seen.min[k],
            seen.max[k],
            l.lower,
            l.upper
        );
    }
    for (k, mj) in model.mimic_joints().iter().enumerate() {
        assert!(
            seen.mimic_min[k] >= mj.lower - LIMIT_TOLERANCE
                && seen.mimic_max[k] <= mj.upper + LIMIT_TOLERANCE,
            "{}: mimic {} went [{}, {}] outside [{}, {}]",
            model.name(),
            mj.name,
            seen.mimic_min[k],
            seen.mimic_max[k],
            mj.lower,
            mj.upper
        );
    }
    assert!(
        frames.len() as u64 >= ticks - 1 || stops,
        "{} frames",
        frames.len()
    );
    (frames, seen)
}

/// Worst |measured − previous setpoint| of pattern DOF `dof` after `from` s.
pub(crate) fn tracking_error(frames: &[Frame], dof: usize, from: f64) -> f64 {
    frames
        .windows(2)
        .filter(|w| w[0].t >= from)
        .map(|w| (w[1].measured[dof] - w[0].setpoint[dof]).abs())
        .fold(0.0, f64::max)
}
