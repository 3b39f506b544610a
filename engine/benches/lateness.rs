//! Tick lateness of concurrent 1 kHz sessions on this machine's real clock,
//! each on its own RT thread against a kinematic robot (no network, no
//! physics: the engine's own floor). Prints p50/p99/max; not a timed test.
//!
//! Run: `cargo bench -p motion-engine --bench lateness`
//! (`LATENESS_SECONDS` sets the run length, default 10.)

#![allow(missing_docs)]

use std::f64::consts::TAU;
use std::time::Duration;

use motion_engine::*;
use motion_policy::{Demonstration, FitOptions, Policy, PolicyConfig, fit};

fn main() {
    let seconds: u64 = std::env::var("LATENESS_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(10);
    let times: Vec<f64> = (0..=4000).map(|i| i as f64 * 1e-3).collect();
    let dofs = 6;
    let columns = (0..dofs)
        .map(|j| {
            times
                .iter()
                .map(|&t| 0.4 * (TAU * t + j as f64).sin())
                .collect()
        })
        .collect();
    let names = (0..dofs).map(|j| format!("j{j}")).collect();
    let demo = Demonstration::from_columns(names, times, columns).expect("demo");
    let pattern = fit(
        &demo,
        &FitOptions {
            frequency_hz: Some(1.0),
            ..FitOptions::default()
        },
    )
    .expect("fit")
    .pattern;
    println!(
        "{} s per run, 1 kHz, {dofs}-DOF pattern, kinematic robot, {} CPUs",
        seconds,
        std::thread::available_parallelism().map_or(0, |n| n.get())
    );
    let floor = probe_jitter(
        Duration::from_millis(1),
        Duration::from_secs(seconds),
        std::env::var("LATENESS_NO_RT").is_err(),
        None,
    )
    .expect("probe");
    println!(
        "platform floor (one idle tick thread, no sessions): lateness p50 {} µs, p99 {} µs, max {} µs; missed {} deadlines; SCHED_FIFO {}",
        floor.lateness.p50_ns / 1000,
        floor.lateness.p99_ns / 1000,
        floor.lateness.max_ns / 1000,
        floor.missed,
        floor.realtime
    );
    for sessions in [1usize, 10, 20] {
        let handles: Vec<SessionHandle> = (0..sessions)
            .map(|i| {
                let joints = (0..dofs)
                    .map(|j| JointLimits {
                        name: format!("j{j}"),
                        lower: -2.0,
                        upper: 2.0,
                        max_velocity: 20.0,
                    })
                    .collect();
                let config = SessionConfig {
                    name: format!("bench{i}"),
                    mapping: (0..dofs).collect(),
                    soft_start: 0.2,
                    frame_every: 10,
                    max_ticks: Some(seconds * 1000),
                    realtime: std::env::var("LATENESS_NO_RT").is_err(),
                    ..SessionConfig::default()
                };
                let policy = Policy::new(&pattern, &PolicyConfig::default()).expect("policy");
                spawn(
                    policy,
                    KinematicRobot::new(joints, vec![0.0; dofs]),
                    MonotonicClock::new(),
                    config,
                )
                .expect("spawn")
            })
            .collect();
        let mut frames = Vec::new();
        let mut handles = handles;
        while handles.iter().any(|h| !h.is_finished()) {
            for h in &mut handles {
                h.drain_frames(&mut frames);
            }
            frames.clear();
            std::thread::sleep(Duration::from_millis(20));
        }
        let stats: Vec<SessionStats> = handles.iter().map(SessionHandle::stats).collect();
        let worst_p99 = stats.iter().map(|s| s.lateness.p99_ns).max().unwrap_or(0);
        let median_p50 = {
            let mut v: Vec<u64> = stats.iter().map(|s| s.lateness.p50_ns).collect();
            v.sort_unstable();
            v[v.len() / 2]
        };
        let max = stats.iter().map(|s| s.lateness.max_ns).max().unwrap_or(0);
        let missed: u64 = stats.iter().map(|s| s.missed).sum();
        let rt = stats.iter().filter(|s| s.realtime).count();
        let compute_p99 = stats.iter().map(|s| s.compute.p99_ns).max().unwrap_or(0);
        println!(
            "{sessions:>2} sessions: lateness p50 {:>4} µs (median over sessions), p99 {:>5} µs (worst session), max {:>6} µs; compute p99 {:>3} µs; missed ticks {missed}; SCHED_FIFO {rt}/{sessions}",
            median_p50 / 1000,
            worst_p99 / 1000,
            max / 1000,
            compute_p99 / 1000
        );
        for h in handles {
            h.join();
        }
    }
}
