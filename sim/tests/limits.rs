//! Joint limits hold on the simulated robot (issue 16): under targets at
//! and past the limits, strong pushes, blocks, and a session's hold near
//! a limit, every joint angle stays inside its URDF range plus
//! `LIMIT_TOLERANCE` (1e-5 rad). Each test also checks that the joints
//! were really driven onto their limits, so a test that never got there
//! cannot pass.

#[allow(dead_code)] // each test binary uses a different subset
mod support;

use motion_engine::{Backend, Command, JointLimits, StopMode};
use motion_sim::{HumanoidModel, HumanoidSim, LIMIT_TOLERANCE, SimOptions};
use support::{fixture, index, pattern_for, play_with};

const DT: f64 = 1e-3;

/// The range each joint covered over a run, rad.
struct Span {
    min: Vec<f64>,
    max: Vec<f64>,
}

impl Span {
    fn new(n: usize) -> Self {
        Self {
            min: vec![f64::INFINITY; n],
            max: vec![f64::NEG_INFINITY; n],
        }
    }

    fn add(&mut self, angles: &[f64]) {
        for (k, &a) in angles.iter().enumerate() {
            assert!(a.is_finite(), "joint {k} is {a}");
            self.min[k] = self.min[k].min(a);
            self.max[k] = self.max[k].max(a);
        }
    }

    /// Every joint inside its range (plus the tolerance); returns how many
    /// came within `near` rad of a limit.
    fn check(&self, limits: &[JointLimits], near: f64) -> usize {
        let mut touched = 0;
        for (k, l) in limits.iter().enumerate() {
            assert!(
                self.min[k] >= l.lower - LIMIT_TOLERANCE
                    && self.max[k] <= l.upper + LIMIT_TOLERANCE,
                "{} went [{}, {}] outside its range [{}, {}] (+{LIMIT_TOLERANCE} rad)",
                l.name,
                self.min[k],
                self.max[k],
                l.lower,
                l.upper
            );
            if self.max[k] > l.upper - near || self.min[k] < l.lower + near {
                touched += 1;
            }
        }
        touched
    }
}

/// Targets every joint at `beyond` rad past one limit, then the other
/// (the simulator clamps targets into the range, so the motors press on
/// the limits), while pushing hands, feet and the head hard, with the
/// knees and elbows blocked for part of the time.
fn press(model: &HumanoidModel, options: &SimOptions, beyond: f64) -> Span {
    let mut sim = HumanoidSim::new(model, options, DT).expect("sim");
    let limits = sim.joints().to_vec();
    let n = limits.len();
    let mut mask = vec![false; n];
    for name in ["l_knee", "r_knee", "l_elbow", "r_elbow"] {
        mask[index(model, name)] = true;
    }
    sim.block(1.2, 1.8, mask).expect("block");
    let link = |name: &str| HumanoidSim::link_index(model, name).expect(name);
    // 2 kN on a hand for 0.1 s (the daemon accepts up to 10 kN).
    let pushes = [
        (0.3, "l_hand", [0.0, 2000.0, 0.0]),
        (0.6, "r_hand", [0.0, -2000.0, 500.0]),
        (0.9, "l_foot", [1500.0, 0.0, 0.0]),
        (1.3, "r_shank", [-2000.0, 0.0, 0.0]),
        (1.5, "l_hand", [0.0, 0.0, -10_000.0]),
        (2.2, "head", [800.0, 800.0, 0.0]),
        (2.6, "r_foot", [0.0, 0.0, 2000.0]),
    ];
    for (start, name, force) in pushes {
        assert!(sim.push(start, start + 0.1, link(name), force));
    }
    let mut span = Span::new(n);
    let mut angles = vec![0.0; n];
    let (mut pos, vel) = (vec![0.0; n], vec![0.0; n]);
    for k in 0..3000 {
        let t = k as f64 * DT;
        sim.read(t, &mut angles);
        span.add(&angles);
        for (j, l) in limits.iter().enumerate() {
            pos[j] = if t < 1.0 {
                l.upper + beyond
            } else if t < 2.0 {
                l.lower - beyond
            } else {
                // Back and forth across the whole range at 2 Hz.
                if ((t * 4.0) as u64).is_multiple_of(2) {
                    l.upper + beyond
                } else {
                    l.lower - beyond
                }
            };
        }
        sim.write(t, &pos, &vel);
    }
    span
}

#[test]
fn limits_hold_under_targets_past_them_pushes_and_blocks() {
    let model = HumanoidModel::default_humanoid();
    let span = press(&model, &SimOptions::default(), 1.0);
    let touched = span.check(&model.joint_limits(), 0.01);
    // The motors pressed every joint onto a limit.
    assert_eq!(touched, model.joints().len(), "joints that reached a limit");
}

#[test]
fn limits_hold_with_soft_motors_that_the_pushes_overpower() {
    // Weak, slow motors: the pushes and gravity throw the limbs against
    // their stops, where only the limits hold them.
    let model = HumanoidModel::default_humanoid();
    let soft = SimOptions {
        stiffness: 100.0,
        damping: 5.0,
        ..SimOptions::default()
    };
    let span = press(&model, &soft, 0.0);
    let touched = span.check(&model.joint_limits(), 0.01);
    assert!(touched > 20, "only {touched} joints reached a limit");
}

#[test]
fn limits_hold_on_light_fingers_and_mimic_joints_pushed_hard() {
    // The gripper's 10–50 g fingers: the fixture where a push once
    // overshot a fingertip's limit by 0.135 rad.
    let model = HumanoidModel::from_urdf(&fixture("gripper_arm.urdf")).expect("gripper");
    let mut sim = HumanoidSim::new(&model, &SimOptions::default(), DT).expect("sim");
    let limits = sim.joints().to_vec();
    let n = limits.len();
    for (k, name) in [
        "left_tip",
        "right_finger",
        "left_finger",
        "finger_driver_link",
    ]
    .iter()
    .enumerate()
    {
        let link = HumanoidSim::link_index(&model, name).expect(name);
        let t = 0.2 + 0.3 * k as f64;
        assert!(sim.push(t, t + 0.05, link, [0.0, 40.0, -40.0]));
        assert!(sim.push(t + 0.1, t + 0.15, link, [0.0, -40.0, 40.0]));
    }
    let mimics = model.mimic_joints().to_vec();
    let mut span = Span::new(n);
    let mut mimic_span = Span::new(mimics.len());
    let (mut angles, mut mimic) = (vec![0.0; n], vec![0.0; mimics.len()]);
    let driver = index(&model, "finger_driver");
    let mut pos = vec![0.0; n];
    for k in 0..1500 {
        let t = k as f64 * DT;
        sim.read(t, &mut angles);
        sim.mimic_angles(&mut mimic);
        span.add(&angles);
        mimic_span.add(&mimic);
        // The driver at its upper limit: every finger presses on a limit.
        pos[driver] = 1.0;
        sim.write(t, &pos, &vec![0.0; n]);
    }
    span.check(&limits, 0.01);
    let mimic_limits: Vec<JointLimits> = mimics
        .iter()
        .map(|m| JointLimits {
            name: m.name.clone(),
            lower: m.lower,
            upper: m.upper,
            max_velocity: m.max_velocity,
        })
        .collect();
    let touched = mimic_span.check(&mimic_limits, 0.01);
    assert_eq!(touched, mimics.len(), "mimic joints that reached a limit");
}

#[test]
fn a_session_held_near_a_limit_stays_inside_it_while_pushed() {
    // A knee pattern peaking 0.05 rad under the knee's upper limit
    // (2.4 rad); a 1.5 kN push on the foot from 1.5 s, which overpowers
    // the hip, and a hold stop at 1.6 s (the session ends once held); in a
    // second run a block of the knee near its peak, pushed while blocked.
    // `play_with` checks every joint against its range at every tick.
    let model = HumanoidModel::default_humanoid();
    let knee = index(&model, "l_knee");
    let upper = model.joints()[knee].limits.upper;
    let pattern = pattern_for(&model, &[(knee, upper - 0.55, 0.5)]);
    let foot = HumanoidSim::link_index(&model, "l_foot").expect("foot");
    let push = Command::Push {
        start_in: 0.0,
        duration: 0.5,
        link: foot,
        force: [1500.0, 0.0, 0.0],
    };
    let hip = index(&model, "l_hip_pitch");
    let hip_lower = model.joints()[hip].limits.lower;
    // The knee held within 0.06 rad of its upper limit, and the push
    // pressed the hip onto its lower limit.
    let pressed = |seen: &support::Seen| {
        let (knee_gap, hip_gap) = (upper - seen.max[knee], seen.min[hip] - hip_lower);
        assert!(
            knee_gap < 0.06 && hip_gap < 0.01,
            "knee {knee_gap} rad from its upper limit, hip {hip_gap} rad from its lower"
        );
    };
    let (frames, held) = play_with(
        &model,
        &pattern,
        vec![knee],
        3.0,
        vec![(1500, push.clone()), (1600, Command::Stop(StopMode::Hold))],
    );
    assert!(
        held.ticks > 1900,
        "{} ticks: the hold was too short",
        held.ticks
    );
    assert!(
        frames
            .iter()
            .any(|f| f.state == motion_engine::SessionState::Stopping)
    );
    pressed(&held);
    // Blocked near the peak, pushed while blocked.
    let mut mask = vec![false; model.joints().len()];
    mask[knee] = true;
    let (_, blocked) = play_with(
        &model,
        &pattern,
        vec![knee],
        3.0,
        vec![
            (
                1500,
                Command::Block {
                    start_in: 0.0,
                    duration: 1.0,
                    mask,
                },
            ),
            (1700, push),
        ],
    );
    pressed(&blocked);
}
