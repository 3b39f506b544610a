#![allow(missing_docs)]
use motion_policy::*;
use std::f64::consts::TAU;
fn main() {
    for (dur, f0, dt) in [
        (2.0, 1.0, 1e-3),
        (1.5, 1.0, 1e-3),
        (3.0, 1.0, 1e-3),
        (2.0, 1.3, 1e-3),
        (10.0, 1.0, 1e-3),
        (2.0, 0.7, 1e-2),
    ] {
        let times: Vec<f64> = (0..(dur / dt) as usize).map(|i| i as f64 * dt).collect();
        let rows = times.iter().map(|&t| vec![(TAU * f0 * t).sin()]).collect();
        let demo = Demonstration::new(vec!["y".into()], times, rows).unwrap();
        let e = estimate_frequency(&demo.preprocess(&Default::default()).unwrap());
        println!("dur {dur} f0 {f0}: {:?}", e);
    }
}
