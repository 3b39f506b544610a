//! Load-robust tick timing for A/B comparisons on a shared host: each case
//! runs `ROUNDS` batches of `BATCH` ticks and prints the minimum and the
//! median of the per-tick batch means (the minimum is the least-disturbed
//! batch; steal time only ever adds). The cases are the tick bench's
//! (`benches/policy.rs`: the same pattern and configurations) plus a
//! two coupled cases with small errors as from a real servo: `tracking`
//! (measured = position ± 0.5 mrad, Σe² ≈ 4e-6 rad² at 30 DOF) and `lag`
//! (measured = the last tick's position: errors up to ~1.4e-2 rad).
//!
//! Run: `cargo run --release -p motion-policy --example tick_min [-- ROUNDS]`

use std::f64::consts::TAU;
use std::hint::black_box;
use std::time::Instant;

use motion_policy::{Demonstration, FitOptions, Policy, PolicyConfig, fit};

const BATCH: usize = 1000;

fn demo(dofs: usize, samples: usize, dt: f64) -> Demonstration {
    let times: Vec<f64> = (0..samples).map(|i| i as f64 * dt).collect();
    let columns = (0..dofs)
        .map(|j| {
            let o = j as f64 * 0.37;
            times
                .iter()
                .map(|&t| (TAU * t + o).sin() + 0.4 * (3.0 * TAU * t + 2.0 * o).cos())
                .collect()
        })
        .collect();
    let names = (0..dofs).map(|j| format!("j{j}")).collect();
    Demonstration::from_columns(names, times, columns).expect("valid demo")
}

fn report(name: &str, mut means: Vec<f64>, check: f64) {
    if means.is_empty() {
        return;
    }
    means.sort_by(f64::total_cmp);
    println!(
        "{name:<14} min {:8.1} ns  median {:8.1} ns  (check {check:.17e})",
        means[0],
        means[means.len() / 2]
    );
}

fn main() {
    let rounds: usize = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(300);
    // An optional second argument runs only the cases whose name contains it
    // (for `perf record`).
    let only = std::env::args().nth(2).unwrap_or_default();
    for dofs in [1usize, 30] {
        let run = |case: &str| format!("{case}/{dofs}").contains(&only);
        if !["ideal", "measured", "tracking", "lag"]
            .iter()
            .any(|c| run(c))
        {
            continue;
        }
        let d = demo(dofs, 5000, 1e-3);
        let opts = FitOptions {
            frequency_hz: Some(1.0),
            ..FitOptions::default()
        };
        let pattern = fit(&d, &opts).expect("fit").pattern;
        let coupled = PolicyConfig {
            alpha_u: 200.0,
            alpha_y: 50.0,
            ..PolicyConfig::default()
        };
        let mut ideal = Policy::new(&pattern, &PolicyConfig::default()).expect("policy");
        let mut measured = Policy::new(&pattern, &coupled).expect("policy");
        let mut tracking = Policy::new(&pattern, &coupled).expect("policy");
        let mut lag = Policy::new(&pattern, &coupled).expect("policy");
        let constant = vec![0.1; dofs];
        let mut last = lag.position().to_vec();
        let mut servo = vec![0.0; dofs];
        // ±0.5 mrad, a different phase per DOF, ~2 Hz (a table, so that
        // the harness adds no `sin` per DOF).
        let noise: Vec<Vec<f64>> = (0..500)
            .map(|i| {
                (0..dofs)
                    .map(|j| 5e-4 * (j as f64 * 0.7 + i as f64 * TAU / 500.0).sin())
                    .collect()
            })
            .collect();
        let mut tick = 0usize;
        let (mut a, mut b, mut c, mut e) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        // Interleaved per round, so that a load spike hits all cases alike.
        for _ in 0..rounds {
            if run("ideal") {
                let t = Instant::now();
                for _ in 0..BATCH {
                    ideal.step();
                    black_box(ideal.position()[0]);
                }
                a.push(t.elapsed().as_nanos() as f64 / BATCH as f64);
            }
            if run("measured") {
                let t = Instant::now();
                for _ in 0..BATCH {
                    measured
                        .step_measured(black_box(&constant))
                        .expect("sizes match");
                    black_box(measured.position()[0]);
                }
                b.push(t.elapsed().as_nanos() as f64 / BATCH as f64);
            }
            if run("tracking") {
                let t = Instant::now();
                for _ in 0..BATCH {
                    tick = if tick + 1 == noise.len() { 0 } else { tick + 1 };
                    let y = tracking.position();
                    for ((m, &y), &n) in servo.iter_mut().zip(y).zip(&noise[tick]) {
                        *m = y + n;
                    }
                    tracking.step_measured(black_box(&servo)).expect("sizes");
                }
                c.push(t.elapsed().as_nanos() as f64 / BATCH as f64);
            }
            if run("lag") {
                let t = Instant::now();
                for _ in 0..BATCH {
                    lag.step_measured(black_box(&last)).expect("sizes");
                    last.copy_from_slice(lag.position());
                }
                e.push(t.elapsed().as_nanos() as f64 / BATCH as f64);
            }
        }
        report(&format!("ideal/{dofs}"), a, ideal.position()[0]);
        report(&format!("measured/{dofs}"), b, measured.position()[0]);
        report(&format!("tracking/{dofs}"), c, tracking.position()[0]);
        report(&format!("lag/{dofs}"), e, lag.position()[0]);
    }
}
