//! The paper's own examples (Figs 1, 2, 3, 8) and the invariances of
//! section 2.2, checked against the library.

mod support;

use std::f64::consts::TAU;

use motion_policy::{
    FitMethod, Freeze, Frequency, Modulation, OscillatorParams, OscillatorState, PhaseCoupling,
    Policy, PolicyConfig, TempoMode, rollout,
};
use support::*;

#[test]
fn fig1_energy_converges_to_e0_from_any_start_but_the_origin() {
    let p = OscillatorParams {
        e0: 0.5,
        k: TAU,
        mu: 10.0,
        slowdown: 1.0,
        scale_z: false,
    };
    for &u in &[-0.5, -0.1, -0.01, 0.0, 0.02, 0.3] {
        for &z in &[-4.0, -0.5, 0.0, 0.05, 1.0, 6.0] {
            if u == 0.0 && z == 0.0 {
                continue;
            }
            let mut s = OscillatorState { u, z };
            let mut gap = (s.energy(TAU) - 0.5).abs();
            for step in 0..20_000 {
                s = p.rk4(s, 1e-3);
                let g = (s.energy(TAU) - 0.5).abs();
                // V̇ ≤ 0 (eq 6): the gap to E0 never grows (beyond the
                // integrator's rounding once it is below 1e-9).
                assert!(
                    g <= gap * (1.0 + 1e-9) + 1e-10,
                    "u {u} z {z} step {step}: {g} > {gap}"
                );
                gap = g;
            }
            assert!(gap < 1e-6, "u {u} z {z}: E − E0 = {gap}");
        }
    }
    // The origin is an equilibrium.
    let s = p.rk4(OscillatorState { u: 0.0, z: 0.0 }, 1e-3);
    assert_eq!((s.u, s.z), (0.0, 0.0));
}

/// Last of ten rollout periods against the target.
fn fig2_last_period_nrmse(method: FitMethod) -> f64 {
    let pattern = fig2_fit(method, false).pattern;
    let mut p = Policy::new(&pattern, &PolicyConfig::default()).expect("policy");
    let r = rollout(&mut p, 10.0, None, &[]).expect("rollout");
    let y = r.dof(0);
    let last: Vec<f64> = y[9000..=10000].to_vec();
    let target: Vec<f64> = (9000..=10000)
        .map(|i| fig2_target(i as f64 * 1e-3))
        .collect();
    nrmse(&last, &target)
}

#[test]
fn fig2_batch_least_squares_is_within_1e_3() {
    let e = fig2_last_period_nrmse(FitMethod::Batch);
    assert!(e <= 1e-3, "NRMSE {e}");
}

#[test]
fn fig2_per_kernel_lwr_is_within_one_percent() {
    let e = fig2_last_period_nrmse(FitMethod::Lwr);
    assert!(e <= 1e-2, "NRMSE {e}");
}

#[test]
fn fig2_rls_is_within_one_percent() {
    let e = fig2_last_period_nrmse(FitMethod::Rls);
    assert!(e <= 1e-2, "NRMSE {e}");
}

#[test]
fn fig2_with_extracted_frequency_matches_the_given_one() {
    let f = fig2_fit(FitMethod::Batch, true);
    assert!(
        (f.report.frequency_hz - 1.0).abs() < 5e-3 * 1.0,
        "{}",
        f.report.frequency_hz
    );
    assert!(f.report.frequency_extracted);
    assert!(f.report.dofs[0].trajectory_nrmse < 5e-3, "{:?}", f.report);
    assert!(f.report.warnings.is_empty(), "{:?}", f.report.warnings);
}

/// Runs the Fig 3 experiment; returns the perturbed and free rollouts.
fn fig3_run(coupling: PhaseCoupling) -> (motion_policy::Rollout, motion_policy::Rollout) {
    let pattern = fig2_pattern();
    let config = PolicyConfig {
        alpha_u: 200.0,
        alpha_y: 50.0,
        phase_coupling: coupling,
        ..PolicyConfig::default()
    };
    let freeze = Freeze {
        start: 1.5,
        end: 3.0,
    };
    let mut p = Policy::new(&pattern, &config).expect("policy");
    let r = rollout(&mut p, 8.0, Some(freeze), &[]).expect("rollout");
    let mut q = Policy::new(&pattern, &config).expect("policy");
    let free = rollout(&mut q, 8.0, None, &[]).expect("rollout");
    (r, free)
}

/// Unwrapped phase advance between rows `a` and `b` (1 ms apart), as a
/// fraction of the nominal 2π rad/s.
fn phase_rate(r: &motion_policy::Rollout, a: usize, b: usize) -> f64 {
    let mut total = 0.0;
    for i in a..b {
        let mut d = r.phase[i + 1] - r.phase[i];
        if d < -std::f64::consts::PI {
            d += TAU;
        }
        total += d;
    }
    total / (TAU * (b - a) as f64 * 1e-3)
}

#[test]
fn fig3_a_frozen_position_halts_the_phase_and_it_resumes() {
    let (r, free) = fig3_run(PhaseCoupling::TimeScaling);
    assert!(
        phase_rate(&r, 500, 1400) > 0.99,
        "before: {}",
        phase_rate(&r, 500, 1400)
    );
    // Held while the plan is far from the frozen value (it slips on where
    // the planned y crosses ỹ again, as eq 7 implies).
    let during = phase_rate(&r, 1700, 2700);
    assert!(
        during < 0.1,
        "the phase must nearly halt while blocked: {during}"
    );
    // Time scaling leaves the oscillator on its limit cycle.
    assert!(r.energy[1500..3000].iter().all(|e| (e - 0.5).abs() < 1e-3));
    assert!(phase_rate(&r, 3500, 7900) > 0.99);

    // y stays close to the held ỹ (within 10 % of the pattern's range).
    let range = span(&free.dof(0));
    for i in 1600..3000 {
        let s = r.sample(i);
        let held = s.measured.expect("frozen")[0];
        assert!(
            (s.y[0] - held).abs() < 0.1 * range,
            "t {}: {} vs {held}",
            s.t,
            s.y[0]
        );
    }

    // Afterwards the pattern continues, delayed by the time the phase lost
    // during the block (modulo the 1 s period): compare with the
    // unperturbed run shifted by that lag.
    let lost = 1.5 - phase_rate(&r, 1500, 3000) * 1.5;
    let expected = (lost.rem_euclid(1.0) * 1000.0).round() as i64;
    let lag_phase = (free.phase[6000] - r.phase[6000]).rem_euclid(TAU);
    let lag = (lag_phase / TAU * 1000.0).round() as usize;
    assert!(
        (lag as i64 - expected).abs() <= 30,
        "delay {lag} ms, expected {expected}"
    );
    assert!(lag > 100, "the block must delay the pattern: {lag} ms");
    let pert: Vec<f64> = r.dof(0)[5000..7000].to_vec();
    let shifted: Vec<f64> = free.dof(0)[5000 - lag..7000 - lag].to_vec();
    assert!(nrmse(&pert, &shifted) < 0.01, "{}", nrmse(&pert, &shifted));
}

#[test]
fn fig3_papers_literal_coupling_slows_but_slips_through_the_block() {
    // Eq 7 slows only u̇: the phase slows markedly but keeps moving (the
    // reason time scaling is the default). Documented in `PhaseCoupling`.
    let (r, _) = fig3_run(PhaseCoupling::Paper);
    let during = phase_rate(&r, 1700, 2700);
    assert!(during < 0.3, "still slowed: {during}");
    assert!(during > 0.1, "but less than with time scaling: {during}");
    // ż keeps running, so the energy sags below E0 during the block.
    let lowest = r.energy[1500..3000]
        .iter()
        .copied()
        .fold(f64::INFINITY, f64::min);
    assert!(lowest < 0.45, "{lowest}");
    assert!(phase_rate(&r, 3500, 7900) > 0.99);
}

fn fig8_run(m: Modulation, tempo: TempoMode) -> (Vec<f64>, Vec<f64>) {
    let pattern = fig2_pattern();
    let config = PolicyConfig {
        tempo,
        ..PolicyConfig::default()
    };
    let mut p = Policy::new(&pattern, &config).expect("policy");
    let back = Modulation {
        amplitude_scale: Some(1.0),
        frequency: Some(Frequency::Scale(1.0)),
        midpoint_offset: Some(vec![0.0]),
        ramp: 0.1,
        ..Modulation::default()
    };
    let r = rollout(&mut p, 10.0, None, &[(3.0, m), (7.0, back)]).expect("rollout");
    let mut q = Policy::new(&pattern, &config).expect("policy");
    let base = rollout(&mut q, 10.0, None, &[]).expect("rollout");
    (r.dof(0), base.dof(0))
}

/// Smallest NRMSE of `y` against `reference` shifted by up to ±`max` rows.
fn best_shift_nrmse(y: &[f64], reference: &[f64], a: usize, b: usize, max: usize) -> f64 {
    (0..=2 * max)
        .map(|k| nrmse(&y[a..b], &reference[a + k - max..b + k - max]))
        .fold(f64::INFINITY, f64::min)
}

#[test]
fn fig8b_amplitude_doubles_with_four_times_e0() {
    let m = Modulation {
        amplitude_scale: Some(2.0),
        ramp: 0.1,
        ..Modulation::default()
    };
    let (y, base) = fig8_run(m, TempoMode::ShapePreserving);
    // E0 × 4 doubles y − y_m. The energy transient shifts the phase a
    // little (the μ term acts on z only), so compare up to a time shift.
    let lifted: Vec<f64> = base.iter().map(|v| -1.0 + 2.0 * (v + 1.0)).collect();
    // (1 ms shift steps bound the match at ~2e-3; a wrong amplitude gives > 0.1.)
    let e = best_shift_nrmse(&y, &lifted, 5000, 7000, 300);
    assert!(e < 5e-3, "{e}");
    // And back to the original shape after 7 s.
    let e = best_shift_nrmse(&y, &base, 8500, 9600, 300);
    assert!(e < 5e-3, "{e}");
    assert!((span(&y[5000..7000]) / span(&base[5000..7000]) - 2.0).abs() < 0.01);
    // No jumps: the largest change per 1 ms tick stays below the peak
    // speed of the doubled pattern (≈ 2 × 25 unit/s → 0.05 per tick).
    let max_step = y
        .windows(2)
        .map(|w| (w[1] - w[0]).abs())
        .fold(0.0, f64::max);
    assert!(max_step < 0.06, "{max_step}");
}

#[test]
fn fig8c_shape_preserving_tempo_plays_the_same_waveform_faster() {
    let m = Modulation {
        frequency: Some(Frequency::Scale(2.0)),
        ramp: 0.0,
        ..Modulation::default()
    };
    let (y, _) = fig8_run(m, TempoMode::ShapePreserving);
    // Between 4 and 7 s y(t) is the target at twice the speed, up to a phase.
    let window = &y[4000..7000];
    let best = (0..500)
        .map(|shift| {
            let target: Vec<f64> = (4000..7000)
                .map(|i| fig2_target(2.0 * (i as f64 * 1e-3) + shift as f64 * 1e-3))
                .collect();
            nrmse(window, &target)
        })
        .fold(f64::INFINITY, f64::min);
    assert!(best < 5e-3, "{best}");
}

#[test]
fn fig8c_papers_literal_tempo_changes_the_shape() {
    // Paper form: k × 2 with E0 × 4 keeps the amplitude but not the shape,
    // because β does not scale with k.
    let m = Modulation {
        frequency: Some(Frequency::Scale(2.0)),
        amplitude_scale: Some(2.0),
        ramp: 0.0,
        ..Modulation::default()
    };
    let (y, _) = fig8_run(m, TempoMode::Paper);
    let window = &y[4000..7000];
    let best = (0..500)
        .map(|shift| {
            let target: Vec<f64> = (4000..7000)
                .map(|i| fig2_target(2.0 * (i as f64 * 1e-3) + shift as f64 * 1e-3))
                .collect();
            nrmse(window, &target)
        })
        .fold(f64::INFINITY, f64::min);
    assert!(
        best > 0.02,
        "the paper's form should distort the waveform: {best}"
    );
    // It does run at twice the frequency: count upward zero crossings of y − y_m.
    let crossings = window
        .windows(2)
        .filter(|w| w[0] < -1.0 && w[1] >= -1.0)
        .count();
    assert!((5..=7).contains(&crossings), "{crossings} crossings in 3 s");
}

#[test]
fn fig8d_midpoint_shift_moves_the_baseline() {
    let m = Modulation {
        midpoint_offset: Some(vec![1.0]),
        ramp: 0.2,
        ..Modulation::default()
    };
    let (y, base) = fig8_run(m, TempoMode::ShapePreserving);
    let shifted: Vec<f64> = base[5000..7000].iter().map(|v| v + 1.0).collect();
    assert!(nrmse(&y[5000..7000], &shifted) < 1e-3);
}

#[test]
fn spatial_invariance_e0_times_c_scales_y_minus_ym_by_sqrt_c() {
    let pattern = fig2_pattern();
    let mut a = Policy::new(&pattern, &PolicyConfig::default()).expect("policy");
    let mut b = Policy::new(&pattern, &PolicyConfig::default()).expect("policy");
    let c: f64 = 9.0;
    b.modulate(&Modulation {
        amplitude_scale: Some(c.sqrt()),
        ..Modulation::default()
    })
    .expect("modulate");
    let ym = -1.0;
    let y0 = pattern.initial_position[0];
    b.reset(0.0, &[ym + c.sqrt() * (y0 - ym)]).expect("reset");
    for _ in 0..5000 {
        a.step();
        b.step();
        let lhs = b.position()[0] - ym;
        let rhs = c.sqrt() * (a.position()[0] - ym);
        assert!((lhs - rhs).abs() < 1e-9, "{lhs} vs {rhs}");
    }
}

#[test]
fn multi_dof_phase_relations_survive_tempo_changes() {
    let offsets = [0.0, 1.3, 2.9];
    let d = demo(&["a", "b", "c"], 2e-3, 8.0, |t| {
        offsets
            .iter()
            .map(|o| (TAU * 0.8 * t + o).sin() + 0.3 * (2.0 * TAU * 0.8 * t + 2.0 * o).cos())
            .collect()
    });
    let fitted = motion_policy::fit(&d, &motion_policy::FitOptions::default()).expect("fit");
    assert!((fitted.report.frequency_hz - 0.8).abs() < 0.004);
    let config = PolicyConfig {
        dt: 2e-3,
        ..PolicyConfig::default()
    };
    let mut p = Policy::new(&fitted.pattern, &config).expect("policy");
    p.modulate(&Modulation {
        frequency: Some(Frequency::Scale(1.5)),
        ..Modulation::default()
    })
    .expect("modulate");
    let r = rollout(&mut p, 6.0, None, &[]).expect("rollout");
    // Every DOF is its demo played 1.5× faster, with one common time warp.
    for (j, o) in offsets.iter().enumerate() {
        let y: Vec<f64> = r.dof(j)[500..].to_vec();
        let target: Vec<f64> = (500..r.len())
            .map(|i| {
                let t = 1.5 * 0.8 * (i as f64 * 2e-3);
                (TAU * t + o).sin() + 0.3 * (2.0 * TAU * t + 2.0 * o).cos()
            })
            .collect();
        let e = nrmse(&y, &target);
        assert!(e < 1e-2, "DOF {j}: {e}");
    }
}

/// One DOF blocked, the other tracking its setpoint (ideal servo): the
/// phase pauses and returns `(phase rate while blocked, DOF b's excursion
/// beyond its free range, DOF b's span while blocked)`.
fn block_one_of_two(coupling: PhaseCoupling) -> (f64, f64, f64) {
    let d = demo(&["a", "b"], 1e-3, 8.0, |t| {
        vec![
            (TAU * t).sin() + 0.3 * (2.0 * TAU * t).cos(),
            0.8 * (TAU * t + 1.3).sin(),
        ]
    });
    let opts = motion_policy::FitOptions {
        frequency_hz: Some(1.0),
        ..motion_policy::FitOptions::default()
    };
    let pattern = motion_policy::fit(&d, &opts).expect("fit").pattern;
    let config = PolicyConfig {
        alpha_u: 200.0,
        alpha_y: 50.0,
        phase_coupling: coupling,
        ..PolicyConfig::default()
    };
    let mut p = Policy::new(&pattern, &config).expect("policy");
    let (mut phase, mut b) = (Vec::new(), Vec::new());
    let mut held = 0.0;
    for i in 0..6000 {
        let t = i as f64 * 1e-3;
        let y = p.position().to_vec();
        if (t - 1.5).abs() < 1e-9 {
            held = y[0];
        }
        let a = if (1.5..3.0).contains(&t) { held } else { y[0] };
        p.step_measured(&[a, y[1]]).expect("step");
        phase.push(p.phase());
        b.push(p.position()[1]);
    }
    let mut advance = 0.0;
    for i in 1700..2700 {
        let mut d = phase[i + 1] - phase[i];
        if d < -std::f64::consts::PI {
            d += TAU;
        }
        advance += d;
    }
    let (lo, hi) = b[..1500]
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &v| {
            (l.min(v), h.max(v))
        });
    let excursion = b.iter().map(|&v| (lo - v).max(v - hi)).fold(0.0, f64::max);
    let during = &b[1700..2700];
    let span = during.iter().cloned().fold(f64::NEG_INFINITY, f64::max)
        - during.iter().cloned().fold(f64::INFINITY, f64::min);
    (advance / TAU, excursion, span)
}

#[test]
fn a_blocked_dof_pauses_the_others_on_their_path() {
    let (rate, excursion, span) = block_one_of_two(PhaseCoupling::TimeScaling);
    // Measured: rate 0.11, excursion 0.004 rad, span 0.19 rad (the phase
    // creeps at 11 %, so b creeps along its path); eq 3 unscaled gave
    // excursion 0.34 rad and span 0.93 rad.
    assert!(rate < 0.15, "the phase must nearly halt: {rate}");
    assert!(excursion < 0.02, "DOF b left its range by {excursion} rad");
    assert!(span < 0.3, "DOF b must wait, it moved over {span} rad");
    // Eq 8 as printed lets the tracking DOF relax to y_m + f/β instead.
    let (_, excursion, span) = block_one_of_two(PhaseCoupling::Paper);
    assert!(excursion > 0.1 || span > 0.3, "{excursion} {span}");
}
