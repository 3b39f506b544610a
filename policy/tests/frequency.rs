//! The base frequency on synthetic signals that reproduce each failure
//! class of real recordings: a dominant second harmonic (the step of a
//! stride), stride-to-stride variability with a three-stride near-repeat,
//! drift, noise-only DOFs, irregular timestamps, and a tempo change that
//! biases a phase-coherent fit.

use std::f64::consts::TAU;

use motion_policy::{
    CandidateKind, Demonstration, DofRole, Exclusion, FitOptions, FitReport, FrequencyReport,
    PolicyError, PreprocessOptions, Refinement, analyze_frequency, fit,
};

/// A small deterministic generator (uniform in [−0.5, 0.5), and Gaussian).
struct Rng(u64);

impl Rng {
    fn uniform(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    }
    fn gauss(&mut self) -> f64 {
        (0..12).map(|_| self.uniform()).sum()
    }
}

fn demo(names: &[&str], times: Vec<f64>, rows: Vec<Vec<f64>>) -> Demonstration {
    Demonstration::new(names.iter().map(|s| s.to_string()).collect(), times, rows).expect("valid")
}

fn analyse(d: &Demonstration, from: Option<&[String]>) -> FrequencyReport {
    analyze_frequency(
        &d.preprocess(&PreprocessOptions::default())
            .expect("preprocess"),
        from,
    )
    .expect("periodic")
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b
}

/// Joint angles of one leg at stride phase `p` (cycles), radians.
fn leg(p: f64) -> [f64; 2] {
    let w = TAU * p;
    [
        0.35 * w.cos() + 0.05 * (2.0 * w + 0.4).cos(),
        0.55 + 0.45 * (2.0 * w - 0.9).cos() * (0.6 + 0.4 * (w - 1.2).cos()) + 0.1 * w.sin(),
    ]
}

/// A gait whose stride `i` lasts `durations[i]` seconds and has amplitude
/// `gains[i]`, sampled at `rate` Hz: left and right hip and knee.
fn gait(durations: &[f64], gains: &[f64], rate: f64, noise: f64, seed: u64) -> Demonstration {
    let mut rng = Rng(seed);
    let total: f64 = durations.iter().sum();
    let mut times = Vec::new();
    let mut rows = Vec::new();
    let (mut stride, mut start) = (0usize, 0.0);
    let mut t = 0.0;
    while t < total {
        while stride + 1 < durations.len() && t >= start + durations[stride] {
            start += durations[stride];
            stride += 1;
        }
        let p = stride as f64 + (t - start) / durations[stride];
        let g = gains[stride];
        let (l, r) = (leg(p), leg(p + 0.5));
        rows.push(
            [l[0], l[1], r[0], r[1]]
                .iter()
                .map(|v| g * v + noise * rng.gauss())
                .collect(),
        );
        times.push(t);
        t += 1.0 / rate;
    }
    demo(&["l_hip", "l_knee", "r_hip", "r_knee"], times, rows)
}

#[test]
fn a_stride_whose_two_steps_are_alike_but_not_identical_gives_the_stride() {
    // Trunk accelerometer at 0.97 Hz strides: vertical and anteroposterior
    // see a pulse per step (the right step 15 % weaker), the mediolateral
    // sway changes sign from one step to the next. The strongest line of
    // the spectrum is the step frequency, 1.94 Hz.
    let f = 0.97;
    let mut rng = Rng(3);
    let times: Vec<f64> = (0..(20.0 * 100.0) as usize)
        .map(|i| i as f64 / 100.0)
        .collect();
    let rows = times
        .iter()
        .map(|&t| {
            let w = TAU * f * t;
            let step = (2.0 * w).cos() + 0.35 * (4.0 * w + 0.5).cos();
            let asym = 0.15 * w.cos() + 0.05 * (3.0 * w).sin();
            vec![
                9.81 + step + asym + 0.2 * rng.gauss(),
                0.3 * w.sin() + 0.05 * (3.0 * w).sin() + 0.1 * rng.gauss(),
                0.6 * (2.0 * w + 1.0).sin() + 0.1 * asym + 0.2 * rng.gauss(),
            ]
        })
        .collect();
    let d = demo(&["acc_v", "acc_ml", "acc_ap"], times, rows);
    let r = analyse(&d, None);
    assert!(rel(r.hz, f) < 2e-3, "{}", r.summary());
    let step = r
        .alternatives
        .iter()
        .find(|a| a.kind == CandidateKind::Harmonic && (a.ratio - 2.0).abs() < 0.05)
        .unwrap_or_else(|| panic!("the step frequency is named: {r:#?}"));
    assert!(step.reason.contains("`acc_ml`"), "{}", step.reason);
    // The documented limit: the step-alike channels alone give the step.
    let from = ["acc_v".to_string(), "acc_ap".to_string()];
    let alone = analyse(&d, Some(&from));
    assert!(rel(alone.hz, 2.0 * f) < 2e-3, "{}", alone.summary());
}

#[test]
fn a_dominant_second_harmonic_on_one_dof_does_not_double_the_frequency() {
    // 0.4 sin + sin(2·): the fundamental holds 14 % of the variance.
    let f = 1.37;
    let times: Vec<f64> = (0..2400).map(|i| i as f64 * 5e-3).collect();
    let rows = times
        .iter()
        .map(|&t| vec![0.4 * (TAU * f * t).sin() + (2.0 * TAU * f * t + 0.3).sin()])
        .collect();
    let r = analyse(&demo(&["a"], times, rows), None);
    assert!(rel(r.hz, f) < 1e-4, "{}", r.summary());
    assert_eq!(r.refinement, Refinement::LeastSquares);
}

#[test]
fn a_brisk_walk_whose_strides_nearly_repeat_every_three_gives_one_stride() {
    // 12 strides at 1.24 Hz over ~10 s; durations and amplitudes vary by
    // 1 % and 2 % at random plus a pattern of three strides (±1.5 %,
    // ±3 %), so a three-stride period fits a little better than one.
    let f = 1.24;
    let mut rng = Rng(11);
    let pattern_d = [1.015, 0.985, 1.0];
    let pattern_g = [1.03, 0.97, 1.0];
    let durations: Vec<f64> = (0..12)
        .map(|i| pattern_d[i % 3] / f * (1.0 + 0.01 * rng.gauss()))
        .collect();
    let gains: Vec<f64> = (0..12)
        .map(|i| pattern_g[i % 3] * (1.0 + 0.02 * rng.gauss()))
        .collect();
    let d = gait(&durations, &gains, 100.0, 0.01, 5);
    let reference = 12.0 / durations.iter().sum::<f64>();
    let r = analyse(&d, None);
    assert!(rel(r.hz, reference) < 0.01, "{}", r.summary());
    // The rule did replace a longer period: three strides repeat better.
    let three = r
        .alternatives
        .iter()
        .find(|a| a.kind == CandidateKind::MultiplePeriod)
        .unwrap_or_else(|| panic!("the three-stride period is named: {r:#?}"));
    let cycles = 1.0 / three.ratio;
    assert!(
        (cycles - cycles.round()).abs() < 0.05 && (cycles.round() as usize).is_multiple_of(3),
        "{three:?}"
    );
    assert!(
        three.score > r.periodicity,
        "{three:?} vs {}",
        r.periodicity
    );
}

#[test]
fn forward_progress_with_a_turn_or_a_linear_drift_does_not_pull_the_estimate_to_zero() {
    // Foot markers of an overground walk, 0.92 Hz, 30 s at 100 Hz: forward
    // position grows by 1.4 m per stride (a staircase: still in stance,
    // fast in swing) out and, after a turn halfway, back; another DOF
    // drifts linearly by 5 units over the record; height is periodic.
    let f = 0.92;
    let mut rng = Rng(21);
    let times: Vec<f64> = (0..3000).map(|i| i as f64 / 100.0).collect();
    let staircase = |p: f64| {
        let swing = ((p.fract() - 0.6) / 0.4).clamp(0.0, 1.0);
        let smooth = swing * swing * (3.0 - 2.0 * swing);
        (p.floor() + smooth, swing)
    };
    let turn = f * 15.0;
    let rows = times
        .iter()
        .map(|&t| {
            let p = f * t;
            let (steps, swing) = staircase(p);
            let forward = if p < turn {
                1.4 * steps
            } else {
                1.4 * (2.0 * staircase(turn).0 - steps)
            };
            let height = 0.1 * (0.5 - 0.5 * (TAU * swing).cos());
            vec![
                forward + 0.002 * rng.gauss(),
                height + 0.002 * rng.gauss(),
                5.0 * t / 30.0 + 0.1 * (TAU * p + 0.4).sin() + 0.01 * rng.gauss(),
            ]
        })
        .collect();
    let d = demo(&["toe_x", "toe_z", "hip_drift"], times, rows);
    let r = analyse(&d, None);
    assert!(rel(r.hz, f) < 2e-3, "{}", r.summary());
    let x = &r.dofs[0];
    assert!(x.drift > 0.9, "{x:?}");
    assert_eq!(x.role, DofRole::Detrended, "{x:?}");
    // The linear drift is removed with the line: the DOF is used as is.
    assert_eq!(r.dofs[2].role, DofRole::Used, "{:?}", r.dofs[2]);
    // Alone, each still gives the stride.
    for name in ["toe_x", "hip_drift"] {
        let alone = analyse(&d, Some(&[name.to_string()]));
        assert!(rel(alone.hz, f) < 5e-3, "{name}: {}", alone.summary());
    }
}

#[test]
fn noise_only_dofs_are_named_and_left_out() {
    let f = 0.83;
    let mut rng = Rng(8);
    let times: Vec<f64> = (0..4000).map(|i| i as f64 / 200.0).collect();
    let rows = times
        .iter()
        .map(|&t| {
            let w = TAU * f * t;
            vec![
                w.sin() + 0.1 * rng.gauss(),
                rng.gauss(),
                (w + 1.0).sin().powi(3) + 0.1 * rng.gauss(),
                rng.gauss(),
                rng.gauss(),
            ]
        })
        .collect();
    let d = demo(&["a", "noise1", "b", "noise2", "noise3"], times, rows);
    let r = analyse(&d, None);
    assert!(rel(r.hz, f) < 2e-3, "{}", r.summary());
    for dof in &r.dofs {
        if dof.name.starts_with("noise") {
            assert_eq!(dof.exclusion, Some(Exclusion::NoiseOnly), "{dof:?}");
            assert!(dof.reason.contains("noise only"), "{dof:?}");
        } else {
            assert_eq!(dof.role, DofRole::Used, "{dof:?}");
        }
    }
    assert!(r.periodicity > 0.9, "{}", r.summary());
}

#[test]
fn irregular_timestamps_with_jitter_and_dropped_samples_are_exact() {
    // 100 Hz with ±30 % timestamp jitter and every 37th sample dropped.
    let f = 1.13;
    let mut rng = Rng(2);
    let mut times = Vec::new();
    let mut rows = Vec::new();
    for i in 0..2000 {
        if i % 37 == 36 {
            continue;
        }
        let t = (i as f64 + 0.3 * rng.uniform()) / 100.0;
        let w = TAU * f * t;
        times.push(t);
        rows.push(vec![w.sin() + 0.3 * (2.0 * w).cos(), (w - 0.7).cos()]);
    }
    let r = analyse(&demo(&["a", "b"], times, rows), None);
    assert!(rel(r.hz, f) < 2e-3, "{}", r.summary());
}

/// A 39-s walk of 29 strides at 0.921 Hz that stops for `pause` seconds
/// halfway and resumes at another phase (a turn), 100 Hz.
fn walk_with_pause(pause: f64) -> (Demonstration, f64) {
    let f = 0.921;
    let half = 14.5 / f;
    let durations = vec![1.0 / f; 29];
    let gains = vec![1.0; 29];
    let walk = gait(&durations, &gains, 100.0, 0.01, 9);
    let (times, cols) = (walk.times(), walk.columns());
    let mut out_t = Vec::new();
    let mut out_c = vec![Vec::new(); cols.len()];
    for (i, &t) in times.iter().enumerate() {
        let shifted = if t < half { t } else { t + pause };
        if t >= half && out_t.last().is_some_and(|&l: &f64| l < half) {
            // Standing still through the pause.
            let mut s = half;
            while s < half + pause {
                out_t.push(s);
                for (c, col) in out_c.iter_mut().zip(cols) {
                    c.push(col[i - 1]);
                }
                s += 0.01;
            }
        }
        out_t.push(shifted);
        for (c, col) in out_c.iter_mut().zip(cols) {
            c.push(col[i]);
        }
    }
    let names = walk.dof_names().to_vec();
    (
        Demonstration::from_columns(names, out_t, out_c).expect("valid"),
        f,
    )
}

#[test]
fn a_29_stride_walk_is_within_0_2_percent_and_a_stop_does_not_bias_it_like_one_phase_would() {
    let (steady, f) = walk_with_pause(0.0);
    let r = analyse(&steady, None);
    assert!(rel(r.hz, f) < 2e-3, "{}", r.summary());
    assert_eq!(r.refinement, Refinement::LeastSquares, "{r:#?}");
    // A 2.3-s stop halfway resumes at another phase: one phase over the
    // whole record is a compromise; the cycle-to-cycle lags are not.
    let (paused, f) = walk_with_pause(2.3);
    let r = analyse(&paused, None);
    // The stop still biases the lags a little (0.3 %), the coherent fit
    // more (0.6 %).
    let coherent = r.coherent_hz.expect("least squares ran");
    eprintln!("paused: {} (coherent {coherent:.4} Hz)", r.summary());
    assert!(rel(coherent, f) > rel(r.hz, f) + 1e-3, "{}", r.summary());
    assert!(rel(r.hz, f) < 4e-3, "{}", r.summary());
    assert_eq!(r.refinement, Refinement::CycleLags, "{r:#?}");
}

#[test]
fn frequency_from_names_an_unknown_dof_in_the_error_and_selects_through_fit() {
    let (d, f) = walk_with_pause(0.0);
    let opts = FitOptions {
        frequency_from: Some(vec!["l_knee".into(), "l_kne".into()]),
        evaluate: false,
        ..FitOptions::default()
    };
    let err = fit(&d, &opts).expect_err("unknown DOF");
    assert!(matches!(err, PolicyError::Aperiodic { .. }), "{err}");
    assert!(err.to_string().contains("`l_kne`"), "{err}");
    // Given frequency: still validated.
    let given = FitOptions {
        frequency_hz: Some(f),
        ..opts.clone()
    };
    assert!(fit(&d, &given).is_err());
    let opts = FitOptions {
        frequency_from: Some(vec!["l_knee".into()]),
        ..opts
    };
    let fitted = fit(&d, &opts).expect("fit");
    let analysis = fitted
        .report
        .frequency_analysis
        .as_ref()
        .expect("extracted");
    assert!(rel(fitted.report.frequency_hz, f) < 2e-3);
    for dof in &analysis.dofs {
        let expected = if dof.name == "l_knee" {
            None
        } else {
            Some(Exclusion::NotSelected)
        };
        assert_eq!(dof.exclusion, expected, "{dof:?}");
    }
    assert_eq!(
        fitted
            .pattern
            .report
            .as_ref()
            .map(|r| &r.frequency_analysis),
        Some(&fitted.report.frequency_analysis)
    );
}

#[test]
fn a_fit_report_saved_before_the_analysis_existed_still_loads() {
    let (d, _) = walk_with_pause(0.0);
    let opts = FitOptions {
        evaluate: false,
        ..FitOptions::default()
    };
    let report = fit(&d, &opts).expect("fit").report;
    let mut json = serde_json::to_value(&report).expect("serialise");
    let object = json.as_object_mut().expect("object");
    assert!(object.remove("frequency_analysis").is_some());
    let old: FitReport = serde_json::from_value(json).expect("old JSON loads");
    assert_eq!(old.frequency_analysis, None);
    let back: FitReport =
        serde_json::from_str(&serde_json::to_string(&report).expect("json")).expect("round trip");
    let (a, b) = (
        back.frequency_analysis.expect("kept"),
        report.frequency_analysis.expect("extracted"),
    );
    assert!((a.hz - b.hz).abs() < 1e-12 && a.dofs.len() == b.dofs.len());
    assert_eq!(a.summary(), b.summary());
}

#[test]
fn a_linear_ramp_is_refused_with_what_is_wrong() {
    let times: Vec<f64> = (0..=2000).map(|i| f64::from(i) * 1e-3).collect();
    let rows = times.iter().map(|&t| vec![0.5 * t, 0.2]).collect();
    let d = demo(&["ramp", "still"], times, rows);
    let e = fit(&d, &FitOptions::default()).unwrap_err();
    assert!(matches!(e, PolicyError::Aperiodic { .. }), "{e:?}");
    let msg = e.to_string();
    assert!(
        msg.contains("no periodic component found") && msg.contains("at least one period"),
        "{msg}"
    );
}
