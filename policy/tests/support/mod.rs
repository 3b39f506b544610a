//! Helpers shared by the policy's integration tests.
#![allow(dead_code, unreachable_pub, missing_docs)]

use motion_policy::{Demonstration, FitMethod, FitOptions, Fitted, Pattern, fit};
use std::f64::consts::TAU;

/// The paper's Fig 2 target, `sin(2πt) + cos(6πt)`.
pub fn fig2_target(t: f64) -> f64 {
    (TAU * t).sin() + (3.0 * TAU * t).cos()
}

/// A uniformly sampled demonstration of `f` (one value per DOF).
pub fn demo(names: &[&str], dt: f64, duration: f64, f: impl Fn(f64) -> Vec<f64>) -> Demonstration {
    let count = (duration / dt).round() as usize + 1;
    let times: Vec<f64> = (0..count).map(|i| i as f64 * dt).collect();
    let rows = times.iter().map(|&t| f(t)).collect();
    Demonstration::new(names.iter().map(|s| s.to_string()).collect(), times, rows)
        .expect("valid demo")
}

/// Fits the Fig 2 task with the paper's parameters (k = 2π, E0 = 0.5, y_m = −1).
pub fn fig2_fit(method: FitMethod, extracted: bool) -> Fitted {
    let d = demo(&["y"], 1e-3, 10.0, |t| vec![fig2_target(t)]);
    let opts = FitOptions {
        method,
        frequency_hz: if extracted { None } else { Some(1.0) },
        midpoint: Some(vec![-1.0]),
        ..FitOptions::default()
    };
    fit(&d, &opts).expect("fit succeeds")
}

pub fn fig2_pattern() -> Pattern {
    fig2_fit(FitMethod::Batch, false).pattern
}

/// RMSE of `a` against `b`, over the range of `b`.
pub fn nrmse(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    let mse = a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum::<f64>() / a.len() as f64;
    let (lo, hi) = b
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &v| {
            (l.min(v), h.max(v))
        });
    mse.sqrt() / (hi - lo)
}

/// Peak-to-peak of a slice.
pub fn span(v: &[f64]) -> f64 {
    let (lo, hi) = v
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &x| {
            (l.min(x), h.max(x))
        });
    hi - lo
}
