//! Hot paths: one policy tick (1 and 30 DOF, 25 kernels) and fitting
//! 30 DOF × 100 000 samples with each method.
//!
//! Run: `cargo bench -p motion-policy --bench policy`

#![allow(missing_docs)]

use std::f64::consts::TAU;
use std::hint::black_box;

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use motion_policy::{
    Demonstration, FitMethod, FitOptions, Policy, PolicyConfig, PreprocessOptions, fit,
    fit_preprocessed,
};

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

fn tick(c: &mut Criterion) {
    let mut g = c.benchmark_group("tick");
    for dofs in [1usize, 30] {
        let d = demo(dofs, 5000, 1e-3);
        let opts = FitOptions {
            frequency_hz: Some(1.0),
            ..FitOptions::default()
        };
        let pattern = fit(&d, &opts).expect("fit").pattern;
        let mut p = Policy::new(&pattern, &PolicyConfig::default()).expect("policy");
        g.bench_with_input(BenchmarkId::new("ideal", dofs), &dofs, |b, _| {
            b.iter(|| {
                p.step();
                black_box(p.position()[0])
            })
        });
        let config = PolicyConfig {
            alpha_u: 200.0,
            alpha_y: 50.0,
            ..PolicyConfig::default()
        };
        let mut q = Policy::new(&pattern, &config).expect("policy");
        let measured = vec![0.1; dofs];
        g.bench_with_input(BenchmarkId::new("measured", dofs), &dofs, |b, _| {
            b.iter(|| {
                q.step_measured(black_box(&measured)).expect("sizes match");
                black_box(q.position()[0])
            })
        });
    }
    g.finish();
}

fn fitting(c: &mut Criterion) {
    let mut g = c.benchmark_group("fit_30dof_100k");
    g.sample_size(10);
    let d = demo(30, 100_000, 1e-3);
    let pre = d
        .preprocess(&PreprocessOptions::default())
        .expect("preprocess");
    for method in [FitMethod::Batch, FitMethod::Lwr, FitMethod::Rls] {
        let opts = FitOptions {
            method,
            frequency_hz: Some(1.0),
            ..FitOptions::default()
        };
        g.bench_function(
            BenchmarkId::new("regression+report", method.as_str()),
            |b| b.iter(|| fit_preprocessed(&pre, &opts, &mut |_, _| true).expect("fit")),
        );
        let quick = FitOptions {
            evaluate: false,
            ..opts.clone()
        };
        g.bench_function(BenchmarkId::new("regression", method.as_str()), |b| {
            b.iter(|| fit_preprocessed(&pre, &quick, &mut |_, _| true).expect("fit"))
        });
    }
    let opts = FitOptions::default();
    g.bench_function("batch_end_to_end_with_frequency_extraction", |b| {
        b.iter(|| fit(&d, &opts).expect("fit"))
    });
    g.finish();
}

criterion_group!(benches, tick, fitting);
criterion_main!(benches);
