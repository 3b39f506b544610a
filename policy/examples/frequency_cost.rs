//! Cost of the base-frequency analysis on a 1 000 000-sample, 30-DOF
//! recording (1 kHz, 1000 s, a 1 Hz gait-like rhythm with noise). Prints
//! the median of 7 runs.
//!
//! Run: `cargo run --release -p motion-policy --example frequency_cost`

use std::f64::consts::TAU;
use std::time::Instant;

use motion_policy::{Demonstration, PreprocessOptions, analyze_frequency};

fn main() {
    let (samples, dofs) = (1_000_000usize, 30usize);
    let times: Vec<f64> = (0..samples).map(|i| i as f64 * 1e-3).collect();
    let mut state = 1u64;
    let columns = (0..dofs)
        .map(|j| {
            let o = j as f64 * 0.37;
            times
                .iter()
                .map(|&t| {
                    state = state
                        .wrapping_mul(6364136223846793005)
                        .wrapping_add(1442695040888963407);
                    let noise = (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5;
                    (TAU * t + o).sin() + 0.4 * (3.0 * TAU * t + 2.0 * o).cos() + 0.2 * noise
                })
                .collect()
        })
        .collect();
    let names = (0..dofs).map(|j| format!("j{j}")).collect();
    let demo = Demonstration::from_columns(names, times, columns).expect("valid");
    let pre = demo
        .preprocess(&PreprocessOptions::default())
        .expect("preprocess");
    let mut runs = Vec::new();
    let mut hz = 0.0;
    for _ in 0..7 {
        let start = Instant::now();
        let r = analyze_frequency(&pre, None).expect("periodic");
        runs.push(start.elapsed().as_secs_f64());
        hz = r.hz;
    }
    runs.sort_by(f64::total_cmp);
    println!(
        "analyze_frequency, {samples} samples x {dofs} DOF: median {:.0} ms (min {:.0}, max {:.0}) over 7 runs; {hz:.6} Hz",
        1e3 * runs[3],
        1e3 * runs[0],
        1e3 * runs[6]
    );
}
