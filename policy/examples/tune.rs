#![allow(missing_docs)]
use motion_policy::*;
use std::f64::consts::TAU;
fn target(t: f64) -> f64 {
    (TAU * t).sin() + (3.0 * TAU * t).cos()
}
fn main() {
    let times: Vec<f64> = (0..=10000).map(|i| i as f64 * 1e-3).collect();
    let rows = times.iter().map(|&t| vec![target(t)]).collect();
    let demo = Demonstration::new(vec!["y".into()], times, rows).unwrap();
    for method in [FitMethod::Batch, FitMethod::Lwr, FitMethod::Rls] {
        for (n, hs) in [(25, 1.0)] {
            for lambda in [0.999, 0.9995, 1.0] {
                if method != FitMethod::Rls && lambda != 0.9995 {
                    continue;
                }
                let opts = FitOptions {
                    method,
                    frequency_hz: Some(1.0),
                    midpoint: Some(vec![-1.0]),
                    kernels: n,
                    width: Some(DEFAULT_WIDTH * (n as f64 / 25.0).powi(2) * hs),
                    lambda,
                    ..Default::default()
                };
                let f = fit(&demo, &opts).unwrap();
                let mut p = Policy::new(&f.pattern, &PolicyConfig::default()).unwrap();
                let r = rollout(&mut p, 10.0, None, &[]).unwrap();
                let y = r.dof(0);
                let mse: f64 = (9000..=10000)
                    .map(|i| (y[i] - target(i as f64 * 1e-3)).powi(2))
                    .sum::<f64>()
                    / 1001.0;
                println!(
                    "{:?} n={n} hscale={hs} lambda={lambda} nrmse={:.5} forcing={:.5}",
                    method,
                    mse.sqrt() / 3.7,
                    f.report.dofs[0].forcing_nrmse
                );
            }
        }
    }
    // Fig 3 phase
    let opts = FitOptions {
        frequency_hz: Some(1.0),
        midpoint: Some(vec![-1.0]),
        ..Default::default()
    };
    let f = fit(&demo, &opts).unwrap();
    let cfg = PolicyConfig {
        alpha_u: 200.0,
        alpha_y: 50.0,
        ..Default::default()
    };
    let mut p = Policy::new(&f.pattern, &cfg).unwrap();
    let r = rollout(
        &mut p,
        5.0,
        Some(Freeze {
            start: 1.5,
            end: 3.0,
        }),
        &[],
    )
    .unwrap();
    for i in (1400..3600).step_by(100) {
        let s = r.sample(i);
        println!(
            "t={:.2} phase={:.3} y={:.3} m={:?} E={:.3}",
            s.t,
            s.phase,
            s.y[0],
            s.measured.map(|m| m[0]),
            s.energy
        );
    }
}
