//! Numerical contracts of the integrator: accuracy over the supported tick
//! range, no period drift, determinism.

mod support;

use std::f64::consts::TAU;

use motion_policy::{Policy, PolicyConfig, rollout};
use support::*;

#[test]
fn no_period_drift_over_a_hundred_cycles_at_100_hz_and_1_khz() {
    let pattern = fig2_pattern();
    for &dt in &[1e-3, 1e-2] {
        let config = PolicyConfig {
            dt,
            ..PolicyConfig::default()
        };
        let mut p = Policy::new(&pattern, &config).expect("policy");
        let steps = (100.0 / dt).round() as usize;
        for _ in 0..steps {
            p.step();
        }
        let theta = p.phase();
        let err = theta.min(TAU - theta);
        // 100 periods: a 0.1 % period error would be 0.63 rad.
        assert!(err < 1e-5, "dt {dt}: phase error {err} rad");
    }
}

#[test]
fn every_supported_tick_reproduces_the_reference_trajectory() {
    let pattern = fig2_pattern();
    let reference = {
        let config = PolicyConfig {
            dt: 1e-4,
            ..PolicyConfig::default()
        };
        let mut p = Policy::new(&pattern, &config).expect("policy");
        rollout(&mut p, 3.0, None, &[]).expect("rollout")
    };
    for &dt in &[2e-4, 1e-3, 5e-3, 1e-2, 2e-2] {
        let config = PolicyConfig {
            dt,
            ..PolicyConfig::default()
        };
        let mut p = Policy::new(&pattern, &config).expect("policy");
        let r = rollout(&mut p, 3.0, None, &[]).expect("rollout");
        let stride = (dt / 1e-4).round() as usize;
        let mut worst: f64 = 0.0;
        for (i, y) in r.dof(0).iter().enumerate() {
            worst = worst.max((y - reference.dof(0)[i * stride]).abs());
        }
        // Relative to the range (~3.7) of the pattern.
        assert!(worst / 3.7 < 5e-3, "dt {dt}: max error {worst}");
    }
}

#[test]
fn same_pattern_and_inputs_give_bit_identical_trajectories() {
    let pattern = fig2_pattern();
    let config = PolicyConfig {
        alpha_u: 200.0,
        alpha_y: 50.0,
        ..PolicyConfig::default()
    };
    let run = || {
        let mut p = Policy::new(&pattern, &config).expect("policy");
        let freeze = motion_policy::Freeze {
            start: 0.5,
            end: 1.0,
        };
        rollout(&mut p, 2.0, Some(freeze), &[]).expect("rollout")
    };
    let (a, b) = (run(), run());
    assert_eq!(a.y.len(), b.y.len());
    for (x, y) in a.y.iter().zip(&b.y) {
        assert_eq!(x.to_bits(), y.to_bits());
    }
}

#[test]
fn invalid_configurations_are_rejected_not_run() {
    let pattern = fig2_pattern();
    for dt in [0.0, -1e-3, 5e-5, 0.05, f64::NAN] {
        let c = PolicyConfig {
            dt,
            ..PolicyConfig::default()
        };
        assert!(Policy::new(&pattern, &c).is_err(), "dt {dt}");
    }
    let c = PolicyConfig {
        alpha_u: -1.0,
        ..PolicyConfig::default()
    };
    assert!(Policy::new(&pattern, &c).is_err());
    let mut p = Policy::new(&pattern, &PolicyConfig::default()).expect("policy");
    assert!(p.step_measured(&[0.0, 1.0]).is_err());
    let m = motion_policy::Modulation {
        frequency: Some(motion_policy::Frequency::Hz(200.0)),
        ..Default::default()
    };
    assert!(
        p.modulate(&m).is_err(),
        "200 Hz at 1 kHz is under 10 ticks a period"
    );
}

#[test]
fn an_extreme_amplitude_cut_in_one_tick_stays_finite_and_converges() {
    // Found by the API fuzz run: amplitude × 0.00117 over a 2.7 ms ramp
    // made E/E0 ≈ 10⁶, the energy term's damping (μ/E0)(E − E0) ≈ 10⁷ 1/s,
    // and the explicit step diverged to NaN (the session faulted). The
    // oscillator now follows the change (`E/E0` stays 1).
    let pattern = fig2_pattern();
    for (scale, ramp) in [(1e-3, 0.0), (1.17e-3, 0.0027), (1e-3, 0.001), (10.0, 0.0)] {
        let mut p = Policy::new(&pattern, &PolicyConfig::default()).expect("policy");
        for _ in 0..300 {
            p.step();
        }
        p.modulate(&motion_policy::Modulation {
            amplitude_scale: Some(scale),
            ramp,
            ..Default::default()
        })
        .expect("modulate");
        for _ in 0..3000 {
            p.step();
            assert!(
                p.energy().is_finite() && p.position().iter().all(|y| y.is_finite()),
                "×{scale} over {ramp} s: not finite at t = {}",
                p.time()
            );
        }
        let e0 = p.effective().e0;
        assert!(
            (p.energy() / e0 - 1.0).abs() < 1e-3,
            "×{scale}: on the new limit cycle 3 s later, E/E0 = {}",
            p.energy() / e0
        );
    }
}

#[test]
fn a_modulation_reaches_its_amplitude_and_frequency() {
    // ×2 amplitude and ×2 frequency over a 0.3 s ramp: two seconds later
    // the span of each DOF is twice what it was and the phase runs at 2×.
    let pattern = fig2_pattern();
    let mut p = Policy::new(&pattern, &PolicyConfig::default()).expect("policy");
    let span_over = |p: &mut Policy, ticks: usize| {
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        let mut advance = 0.0;
        let mut last = p.phase();
        for _ in 0..ticks {
            p.step();
            lo = lo.min(p.position()[0]);
            hi = hi.max(p.position()[0]);
            advance += (p.phase() - last).rem_euclid(TAU);
            last = p.phase();
        }
        (hi - lo, advance / TAU / (ticks as f64 * p.dt()))
    };
    let (base, f0) = span_over(&mut p, 3000);
    p.modulate(&motion_policy::Modulation {
        amplitude_scale: Some(2.0),
        frequency: Some(motion_policy::Frequency::Scale(2.0)),
        ramp: 0.3,
        ..Default::default()
    })
    .expect("modulate");
    span_over(&mut p, 2000);
    let (after, f1) = span_over(&mut p, 2000);
    assert!(
        (after / base - 2.0).abs() < 0.01,
        "amplitude ×{}",
        after / base
    );
    assert!((f1 / f0 - 2.0).abs() < 1e-3, "frequency ×{}", f1 / f0);
}
