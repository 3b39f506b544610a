//! The rapier humanoid as a backend: it tracks setpoints under gravity,
//! blocks hold, pushes deflect, and runs are deterministic.

use motion_engine::Backend;
use motion_sim::{HumanoidModel, HumanoidSim, SimOptions};

const DT: f64 = 1e-3;

fn joint(model: &HumanoidModel, name: &str) -> usize {
    model
        .joints()
        .iter()
        .position(|j| j.limits.name == name)
        .expect("joint")
}

/// Drives every joint along a 1 Hz sine inside its range for `seconds`;
/// returns the worst tracking error after the first 0.5 s and the trace
/// of `watch`.
fn drive(
    sim: &mut HumanoidSim,
    seconds: f64,
    amplitude: f64,
    watch: usize,
) -> (f64, Vec<(f64, f64)>) {
    let limits = sim.joints().to_vec();
    let n = limits.len();
    let mut measured = vec![0.0; n];
    let mut pos = vec![0.0; n];
    let mut vel = vec![0.0; n];
    let mut worst = 0.0f64;
    let mut trace = Vec::new();
    let ticks = (seconds / DT).round() as usize;
    for k in 0..ticks {
        let t = k as f64 * DT;
        sim.read(t, &mut measured);
        assert!(measured.iter().all(|m| m.is_finite()), "NaN at {t}");
        if t > 0.5 {
            for j in 0..n {
                worst = worst.max((measured[j] - pos[j]).abs());
            }
        }
        trace.push((t, measured[watch]));
        let w = std::f64::consts::TAU;
        for (j, l) in limits.iter().enumerate() {
            let a = amplitude.min(0.4 * (l.upper - l.lower));
            // Keep the whole sine 0.05 rad inside the range.
            let mid = 0.0f64.clamp(l.lower + a + 0.05, l.upper - a - 0.05);
            // Ramp in over 0.3 s so the start is smooth.
            let s = (t / 0.3).min(1.0);
            pos[j] = s * (mid + a * (w * t).sin());
            vel[j] = s * a * w * (w * t).cos();
        }
        sim.write(t, &pos, &vel);
    }
    (worst, trace)
}

#[test]
fn tracks_a_sine_on_every_joint_under_gravity() {
    let model = HumanoidModel::default_humanoid();
    let mut sim = HumanoidSim::new(&model, &SimOptions::default(), DT).expect("sim");
    let (worst, _) = drive(&mut sim, 3.0, 0.3, 0);
    assert!(worst < 0.05, "worst tracking error {worst} rad");
}

#[test]
fn gravity_sags_a_soft_arm_held_out_sideways() {
    // The physics is real: with soft motors an arm held out at 1.4 rad of
    // shoulder roll sags under gravity, and does not without it.
    let model = HumanoidModel::default_humanoid();
    let roll = joint(&model, "l_shoulder_roll");
    let settle = |gravity: f64| {
        let opts = SimOptions {
            stiffness: 400.0,
            damping: 40.0,
            gravity,
            ..SimOptions::default()
        };
        let mut sim = HumanoidSim::new(&model, &opts, DT).expect("sim");
        let n = sim.joints().len();
        let mut target = vec![0.0; n];
        let mut m = vec![0.0; n];
        for k in 0..3000 {
            let t = k as f64 * DT;
            target[roll] = 1.4 * (t / 1.0).min(1.0);
            sim.write(t, &target, &vec![0.0; n]);
        }
        sim.read(3.0, &mut m);
        1.4 - m[roll]
    };
    let (with, without) = (settle(9.81), settle(0.0));
    assert!(without.abs() < 0.005, "sag without gravity {without}");
    assert!(with > 0.02, "sag with gravity {with}");
}

#[test]
fn a_block_holds_the_joint_and_releases_it() {
    let model = HumanoidModel::default_humanoid();
    let mut sim = HumanoidSim::new(&model, &SimOptions::default(), DT).expect("sim");
    let knee = joint(&model, "l_knee");
    let mut mask = vec![false; sim.joints().len()];
    mask[knee] = true;
    sim.block(1.0, 2.0, mask).expect("block accepted");
    let (_, trace) = drive(&mut sim, 3.0, 0.3, knee);
    let at = |t: f64| trace[(t / DT) as usize].1;
    let held = at(1.05);
    for t in [1.2, 1.5, 1.9] {
        assert!(
            (at(t) - held).abs() < 0.01,
            "knee moved while blocked at {t}: {} vs {held}",
            at(t)
        );
    }
    let span = |a: f64, b: f64| {
        let v: Vec<f64> = trace
            .iter()
            .filter(|(t, _)| *t >= a && *t < b)
            .map(|p| p.1)
            .collect();
        v.iter().cloned().fold(f64::MIN, f64::max) - v.iter().cloned().fold(f64::MAX, f64::min)
    };
    assert!(
        span(2.1, 3.0) > 0.3,
        "knee did not resume: span {}",
        span(2.1, 3.0)
    );
}

#[test]
fn a_push_deflects_a_link_and_it_recovers() {
    let model = HumanoidModel::default_humanoid();
    let mut sim = HumanoidSim::new(&model, &SimOptions::default(), DT).expect("sim");
    let n = sim.joints().len();
    let hand = HumanoidSim::link_index(&model, "l_hand").expect("link");
    let roll = joint(&model, "l_shoulder_roll");
    // 300 N at ~0.6 m asks ~180 N·m of an 80 N·m shoulder: the motor
    // saturates and the arm gives way.
    assert!(sim.push(0.2, 0.4, hand, [0.0, 300.0, 0.0]));
    let mut m = vec![0.0; n];
    let mut worst = 0.0f64;
    for k in 0..3000 {
        let t = k as f64 * DT;
        sim.read(t, &mut m);
        if (0.2..0.5).contains(&t) {
            worst = worst.max(m[roll].abs());
        }
        // The saturated motor swings the arm back, settling within ~1.5 s.
        if t > 2.5 {
            assert!(m[roll].abs() < 0.01, "no recovery at {t}: {}", m[roll]);
        }
        sim.write(t, &vec![0.0; n], &vec![0.0; n]);
    }
    assert!(
        worst > 0.3,
        "the push did not move the shoulder ({worst} rad)"
    );
    assert!(
        !sim.push(0.0, 1.0, model.links().len(), [0.0; 3]),
        "bad link accepted"
    );
}

#[test]
fn runs_are_bit_identical_in_every_joint_angle_and_velocity() {
    // Two runs with a block and a push: every joint's angle and velocity
    // at every tick, bit for bit (not one joint of 29).
    let model = HumanoidModel::default_humanoid();
    let knee = joint(&model, "l_knee");
    let hand = HumanoidSim::link_index(&model, "r_hand").expect("link");
    let run = || {
        let mut sim = HumanoidSim::new(&model, &SimOptions::default(), DT).expect("sim");
        let n = sim.joints().len();
        let mut mask = vec![false; n];
        mask[knee] = true;
        sim.block(0.3, 0.6, mask).expect("block");
        assert!(sim.push(0.4, 0.5, hand, [0.0, -200.0, 50.0]));
        let limits = sim.joints().to_vec();
        let (mut angles, mut speeds) = (vec![0.0; n], vec![0.0; n]);
        let (mut pos, mut vel) = (vec![0.0; n], vec![0.0; n]);
        let mut trace = Vec::with_capacity(1000 * 2 * n);
        for k in 0..1000 {
            let t = k as f64 * DT;
            sim.read(t, &mut angles);
            sim.velocities(&mut speeds);
            trace.extend(angles.iter().chain(&speeds).map(|v| v.to_bits()));
            let w = std::f64::consts::TAU;
            for (j, l) in limits.iter().enumerate() {
                let a = 0.3f64.min(0.4 * (l.upper - l.lower));
                let mid = 0.0f64.clamp(l.lower + a + 0.05, l.upper - a - 0.05);
                let s = (t / 0.3).min(1.0);
                pos[j] = s * (mid + a * (w * t + j as f64).sin());
                vel[j] = s * a * w * (w * t + j as f64).cos();
            }
            sim.write(t, &pos, &vel);
        }
        trace
    };
    let (a, b) = (run(), run());
    assert_eq!(a.len(), 1000 * 2 * 29);
    // The velocities are real (a positive control: not all zero).
    assert!(a.iter().any(|&v| f64::from_bits(v).abs() > 0.5));
    if let Some(i) = a.iter().zip(&b).position(|(x, y)| x != y) {
        let (tick, k) = (i / 58, i % 58);
        let what = if k < 29 { "angle" } else { "velocity" };
        panic!(
            "tick {tick}: {what} of joint {} differs: {} vs {}",
            model.joints()[k % 29].limits.name,
            f64::from_bits(a[i]),
            f64::from_bits(b[i])
        );
    }
}

#[test]
fn bad_options_are_refused() {
    let model = HumanoidModel::default_humanoid();
    for opts in [
        SimOptions {
            substeps: 0,
            ..SimOptions::default()
        },
        SimOptions {
            stiffness: f64::NAN,
            ..SimOptions::default()
        },
    ] {
        assert!(HumanoidSim::new(&model, &opts, DT).is_err());
    }
    assert!(HumanoidSim::new(&model, &SimOptions::default(), 0.0).is_err());
}
