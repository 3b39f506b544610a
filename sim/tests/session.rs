//! A simulated-time session on the rapier humanoid is deterministic: the
//! same pattern, commands and model give the same trajectory bit for bit,
//! physics included, and the robot follows the pattern.

use motion_engine::{
    Command, Frame, SessionConfig, SessionHandle, SimulatedClock, StopMode, spawn,
};
use motion_policy::{Demonstration, FitOptions, Policy, PolicyConfig, fit};
use motion_sim::{HumanoidModel, HumanoidSim, SimOptions};

fn run(mut handle: SessionHandle) -> Vec<Frame> {
    let mut frames = Vec::new();
    while !handle.is_finished() {
        handle.drain_frames(&mut frames);
        std::thread::sleep(std::time::Duration::from_millis(1));
    }
    handle.drain_frames(&mut frames);
    handle.join();
    frames
}

#[test]
fn a_simulated_time_session_with_physics_is_bit_identical_and_tracks() {
    let times: Vec<f64> = (0..400).map(|i| i as f64 / 100.0).collect();
    let rows = times
        .iter()
        .map(|&t| {
            let w = std::f64::consts::TAU * t;
            vec![0.6 + 0.3 * w.sin(), 0.4 * w.cos()]
        })
        .collect();
    let demo =
        Demonstration::new(vec!["l_knee".into(), "l_hip_pitch".into()], times, rows).expect("demo");
    let pattern = fit(&demo, &FitOptions::default()).expect("fit").pattern;
    let model = HumanoidModel::default_humanoid();
    let joint = |n: &str| {
        model
            .joints()
            .iter()
            .position(|j| j.limits.name == n)
            .expect("joint")
    };
    let mapping = vec![joint("l_knee"), joint("l_hip_pitch")];
    let go = || {
        let policy = Policy::new(
            &pattern,
            &PolicyConfig {
                alpha_u: 50.0,
                alpha_y: 10.0,
                ..PolicyConfig::default()
            },
        )
        .expect("policy");
        let mut targets = policy.targets();
        targets.k *= 1.3;
        let sim = HumanoidSim::new(&model, &SimOptions::default(), policy.dt()).expect("sim");
        let config = SessionConfig {
            mapping: mapping.clone(),
            soft_start: 0.5,
            frame_every: 1,
            frame_capacity: 10_000,
            max_ticks: Some(4000),
            schedule: vec![
                (1500, Command::SetTargets { targets, ramp: 0.3 }),
                (3500, Command::Stop(StopMode::Hold)),
            ],
            ..SessionConfig::default()
        };
        run(spawn(policy, sim, SimulatedClock::new(), config).expect("spawn"))
    };
    let (a, b) = (go(), go());
    assert_eq!(a.len(), b.len());
    assert!(a.len() > 3500, "{} frames", a.len());
    for (x, y) in a.iter().zip(&b) {
        for (u, v) in x
            .setpoint
            .iter()
            .chain(&x.measured)
            .zip(y.setpoint.iter().chain(&y.measured))
        {
            assert_eq!(u.to_bits(), v.to_bits(), "tick {}", x.tick);
        }
    }
    // The physics follows the setpoints (one tick behind).
    let worst = a
        .windows(2)
        .skip(600)
        .map(|w| (w[1].measured[0] - w[0].setpoint[0]).abs())
        .fold(0.0, f64::max);
    assert!(worst < 0.02, "knee tracking error {worst} rad");
}
