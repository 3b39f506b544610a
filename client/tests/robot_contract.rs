//! The robot's side of the link contract, shown by `motion-robot`
//! against a scripted fake daemon (tests/fake): it holds its current
//! position when setpoints stop for `--hold-after` and at once when the
//! link is lost, follows again when setpoints return, links again after a
//! loss, and keeps its exit line.

use std::process::Command;

mod fake;
use fake::{Fake, Options, Step};

/// Largest change of joint 0 over the states in `[from, to]` s.
fn span(states: &[(f64, Vec<f64>)], from: f64, to: f64) -> f64 {
    let v: Vec<f64> = states
        .iter()
        .filter(|(t, _)| *t >= from && *t <= to)
        .map(|(_, p)| p[0])
        .collect();
    assert!(v.len() > 20, "{} states in [{from}, {to}] s", v.len());
    v.iter().copied().fold(f64::MIN, f64::max) - v.iter().copied().fold(f64::MAX, f64::min)
}

fn at(states: &[(f64, Vec<f64>)], t: f64) -> f64 {
    states
        .iter()
        .min_by(|a, b| (a.0 - t).abs().total_cmp(&(b.0 - t).abs()))
        .map(|(_, p)| p[0])
        .expect("states")
}

/// Runs `motion-robot` as `arm` against `server` with a slow servo
/// (`--lag-s 0.5`, so a robot that did not hold would keep moving for
/// seconds) and a 0.1 s hold timeout, plus `more` arguments.
fn motion_robot(server: &Fake, more: &[&str]) -> std::process::Output {
    let addr = server.addr.to_string();
    let mut args = vec![
        "--server",
        addr.as_str(),
        "--robot",
        "arm",
        "--lag-s",
        "0.5",
        "--hold-after",
        "0.1",
    ];
    args.extend_from_slice(more);
    Command::new(env!("CARGO_BIN_EXE_motion-robot"))
        .args(args)
        .env_remove("MOTION_TOKEN")
        .output()
        .expect("motion-robot runs")
}

#[test]
fn motion_robot_holds_when_setpoints_stop_and_when_the_link_drops_then_links_again() {
    // Link 1: setpoints towards 0.8 rad for 0.4 s, none for 0.6 s (link
    // open), setpoints again for 0.3 s, then the link drops. Link 2: quiet.
    let server = Fake::start(Options {
        links: vec![vec![
            Step::Setpoints(vec![0.8, -0.8], 0.4),
            Step::Quiet(0.6),
            Step::Setpoints(vec![0.8, -0.8], 0.3),
            Step::Drop,
        ]],
        ..Options::default()
    });
    let out = motion_robot(
        &server,
        &["--reconnect-after", "0.3", "--exit-after", "2.5"],
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stderr}");
    assert!(
        stdout.contains("round trip state -> setpoint: median ") && stdout.contains(" us, p99 "),
        "{stdout}"
    );
    let seen = server.seen.lock().expect("lock");
    assert_eq!(
        seen.states.len(),
        2,
        "linked again after the drop: {stderr}"
    );
    let first = &seen.states[0];

    // Following: it moves while setpoints come.
    assert!(span(first, 0.05, 0.4) > 0.2, "it follows");
    // Setpoints stop at 0.4 s: still moving for up to 0.1 s, then held
    // still (a robot that kept going would move ~0.25 rad more by 1.0 s).
    let held = span(first, 0.55, 0.95);
    assert!(
        held < 1e-9,
        "held still after the timeout: moved {held} rad"
    );
    let p_held = at(first, 0.75);
    assert!(
        p_held < 0.6,
        "held where it was ({p_held}), not at the setpoint"
    );
    // Setpoints again from 1.0 s: it follows again.
    assert!(at(first, 1.25) - p_held > 0.05, "follows again");
    assert!(
        stderr.contains("holding the current position: no setpoint for 0.1 s"),
        "{stderr}"
    );

    // The link drops at 1.3 s while the target is still far: it holds at
    // once, so it reconnects where it stood.
    let (_, last) = first.last().expect("states");
    let (_, again) = seen.states[1].first().expect("states on the new link");
    assert!(last[0] < 0.75, "the target was still ahead: {}", last[0]);
    assert!(
        (again[0] - last[0]).abs() < 0.01,
        "held through the reconnect: {} -> {}",
        last[0],
        again[0]
    );
    assert!(
        span(&seen.states[1], 0.0, 0.8) < 1e-9,
        "still holding on the new link"
    );
    assert!(stderr.contains("link lost"), "{stderr}");
}

#[test]
fn motion_robot_ignores_setpoints_of_an_older_lease() {
    // Setpoints towards 0.8 rad under lease epoch 2, then towards -0.8 rad
    // under epoch 1 (a daemon that lost the robot and has not noticed),
    // then epoch 2 again.
    let server = Fake::start(Options {
        links: vec![vec![
            Step::SetpointsOfLease(vec![0.8, -0.8], 0.3, 2),
            Step::SetpointsOfLease(vec![-0.8, 0.8], 0.5, 1),
            Step::SetpointsOfLease(vec![0.8, -0.8], 0.3, 2),
        ]],
        ..Options::default()
    });
    let out = motion_robot(&server, &["--exit-after", "1.3"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let seen = server.seen.lock().expect("lock");
    let states = &seen.states[0];
    let p_before = at(states, 0.3);
    assert!(p_before > 0.1, "followed epoch 2 first: {p_before}");
    // Through the stale stretch it never moves towards -0.8: it goes on
    // towards 0.8 until its hold timeout, then holds.
    let lowest = states
        .iter()
        .filter(|(t, _)| (0.3..=0.8).contains(t))
        .map(|(_, p)| p[0])
        .fold(f64::MAX, f64::min);
    assert!(
        lowest >= p_before - 1e-9,
        "moved towards the stale setpoints: {p_before} -> {lowest}"
    );
    assert!(
        span(states, 0.5, 0.8) < 1e-9,
        "held while only stale setpoints came"
    );
    assert!(
        at(states, 1.05) - at(states, 0.8) > 0.02,
        "follows epoch 2 again"
    );
    assert!(
        stderr.contains("ignoring setpoints of lease epoch 1 (epoch 2 seen"),
        "{stderr}"
    );
    assert!(
        stderr.contains("ignored ") && stderr.contains("older lease epoch than 2"),
        "{stderr}"
    );
}
