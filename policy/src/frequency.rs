//! Automatic extraction of the base frequency (the paper's future work).
//!
//! 1. Each DOF is detrended (least-squares line) and normalised to unit
//!    variance; constant DOFs are ignored. Long recordings are decimated by
//!    block averaging to at most 65 536 samples first.
//! 2. A Hann-windowed, 4× zero-padded power spectrum is summed over DOFs.
//!    The fundamental is the lowest spectral peak holding ≥ 10 % of the
//!    largest peak's power such that the largest peak sits at an integer
//!    multiple of it: a beat whose second harmonic dominates (the paper's
//!    drumming) still yields its true base frequency.
//! 3. The frequency is refined by least squares: every DOF is modelled as a
//!    line plus a Fourier series of up to 6 harmonics of `f`, and `f` is the
//!    minimiser of the total residual (a fine grid around the coarse peak,
//!    then golden-section search). This is exact for noiseless periodic data
//!    even over one or two periods, where spectral peaks and
//!    autocorrelations are biased by the record's edges.
//!
//! The result's `periodicity` is the fraction of the (detrended) variance
//! that the harmonic model at `f` explains: 1 for a perfectly periodic
//! signal, near 0 for noise.

use rustfft::{FftPlanner, num_complex::Complex};

use crate::demo::Preprocessed;
use crate::error::{PolicyError, Result};

const MAX_SAMPLES: usize = 65_536;
const PEAK_FRACTION: f64 = 0.1;

/// A base-frequency estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrequencyEstimate {
    /// Base frequency, Hz.
    pub hz: f64,
    /// Normalised autocorrelation at one period, in [−1, 1].
    pub periodicity: f64,
    /// Number of full periods in the data.
    pub periods: f64,
}

/// Estimates the common base frequency of all DOFs of `demo`.
pub fn estimate_frequency(demo: &Preprocessed) -> Result<FrequencyEstimate> {
    let n_raw = demo.len();
    let factor = n_raw.div_ceil(MAX_SAMPLES).max(1);
    let dt = demo.dt * factor as f64;
    let signals: Vec<Vec<f64>> = demo
        .positions
        .iter()
        .filter_map(|col| normalise(&decimate(col, factor)))
        .collect();
    if signals.is_empty() {
        return Err(PolicyError::Aperiodic {
            reason: "every DOF is constant".into(),
        });
    }
    let n = signals[0].len();
    let duration = n as f64 * dt;
    let coarse = spectral_fundamental(&signals, dt)?;
    if coarse * duration < 1.0 {
        return Err(PolicyError::TooShort {
            reason: format!(
                "{duration:.3} s holds less than one period of the dominant {coarse:.3} Hz rhythm"
            ),
        });
    }
    let refine_factor = n.div_ceil(REFINE_SAMPLES).max(1);
    let coarse_signals: Vec<Vec<f64>> =
        signals.iter().map(|s| decimate(s, refine_factor)).collect();
    let dt_r = dt * refine_factor as f64;
    // Harmonics kept well below the refinement grid's Nyquist frequency.
    let harmonics = ((0.25 / dt_r) / coarse)
        .floor()
        .clamp(1.0, MAX_HARMONICS as f64) as usize;
    let model = HarmonicModel {
        signals: &coarse_signals,
        dt: dt_r,
        harmonics,
    };
    let tss = coarse_signals
        .iter()
        .map(|s| s.iter().map(|v| v * v).sum::<f64>())
        .sum::<f64>();
    // The coarse peak is within a fraction of a spectral bin (1/duration)
    // unless the record is very short; search one bin either side.
    let half_range = (1.0 / duration).max(0.002 * coarse).min(0.45 * coarse);
    let (mut hz, mut rss) = model.search(coarse, half_range, duration);
    // A harmonic model at f/2 fits anything that one at f fits, so prefer a
    // multiple of the estimate when it explains the data just as well
    // (within 2 % of the variance): short or edge-biased records can land
    // the coarse peak near a subharmonic.
    for m in 2..=4 {
        let candidate = m as f64 * hz;
        if candidate > 0.25 / dt_r {
            break;
        }
        // Cheap screen: a true fundamental at m·f would already fit well there.
        if model.rss(candidate) > rss + 0.2 * tss {
            continue;
        }
        let (f, r) = model.search(candidate, (0.5 / duration).min(0.2 * candidate), duration);
        if r <= rss + 0.02 * tss {
            hz = f;
            rss = r;
            break;
        }
    }
    Ok(FrequencyEstimate {
        hz,
        periodicity: (1.0 - rss / tss).clamp(0.0, 1.0),
        periods: duration * hz,
    })
}

/// Samples used by the least-squares refinement (after block averaging).
const REFINE_SAMPLES: usize = 2048;
/// Harmonics in the refinement model.
const MAX_HARMONICS: usize = 6;

/// Line plus Fourier series of a candidate base frequency, fitted to every
/// (normalised, detrended) DOF.
struct HarmonicModel<'a> {
    signals: &'a [Vec<f64>],
    dt: f64,
    harmonics: usize,
}

impl HarmonicModel<'_> {
    /// Minimum of the residual within `center ± half_range` (Hz): a grid
    /// finer than the residual's basin (≈ 1/(duration·harmonics)), then
    /// golden-section search around the best grid point.
    fn search(&self, center: f64, half_range: f64, duration: f64) -> (f64, f64) {
        let basin = 1.0 / (duration * self.harmonics as f64);
        let steps = (2.0 * half_range / (0.25 * basin)).ceil().clamp(8.0, 400.0) as usize;
        let lo = (center - half_range).max(1e-6);
        let step = (center + half_range - lo) / steps as f64;
        let (mut best_f, mut best_rss) = (center, self.rss(center));
        for i in 0..=steps {
            let f = lo + i as f64 * step;
            let r = self.rss(f);
            if r < best_rss {
                best_f = f;
                best_rss = r;
            }
        }
        let f = golden_section(
            |f| self.rss(f),
            (best_f - step).max(1e-6),
            best_f + step,
            1e-9 * best_f,
        );
        let r = self.rss(f);
        if r <= best_rss {
            (f, r)
        } else {
            (best_f, best_rss)
        }
    }

    /// Total residual sum of squares over all DOFs at frequency `f` (Hz).
    fn rss(&self, f: f64) -> f64 {
        let cols = 2 + 2 * self.harmonics;
        let n = self.signals[0].len();
        let dofs = self.signals.len();
        let mut ata = nalgebra::DMatrix::<f64>::zeros(cols, cols);
        let mut atb = nalgebra::DMatrix::<f64>::zeros(cols, dofs);
        let mut row = vec![0.0; cols];
        let mid = 0.5 * (n - 1) as f64;
        for t in 0..n {
            let theta = std::f64::consts::TAU * f * t as f64 * self.dt;
            row[0] = 1.0;
            row[1] = (t as f64 - mid) / mid.max(1.0);
            let (s1, c1) = theta.sin_cos();
            let (mut s, mut c) = (s1, c1);
            for h in 0..self.harmonics {
                row[2 + 2 * h] = c;
                row[3 + 2 * h] = s;
                // Angle addition: (c, s) of (h+2)θ from (h+1)θ.
                let (cn, sn) = (c * c1 - s * s1, s * c1 + c * s1);
                c = cn;
                s = sn;
            }
            for a in 0..cols {
                for b in a..cols {
                    ata[(a, b)] += row[a] * row[b];
                }
                for (d, sig) in self.signals.iter().enumerate() {
                    atb[(a, d)] += row[a] * sig[t];
                }
            }
        }
        for a in 0..cols {
            for b in 0..a {
                ata[(a, b)] = ata[(b, a)];
            }
            ata[(a, a)] += 1e-12 * n as f64;
        }
        let total: f64 = self
            .signals
            .iter()
            .map(|s| s.iter().map(|v| v * v).sum::<f64>())
            .sum();
        match ata.cholesky() {
            Some(ch) => {
                let coef = ch.solve(&atb);
                let explained: f64 = coef.iter().zip(atb.iter()).map(|(c, b)| c * b).sum();
                (total - explained).max(0.0)
            }
            None => total,
        }
    }
}

/// Minimises a unimodal `f` on `[a, b]` to within `tol`.
fn golden_section(f: impl Fn(f64) -> f64, mut a: f64, mut b: f64, tol: f64) -> f64 {
    let g = 0.5 * (5f64.sqrt() - 1.0);
    let mut c = b - g * (b - a);
    let mut d = a + g * (b - a);
    let (mut fc, mut fd) = (f(c), f(d));
    for _ in 0..100 {
        if (b - a).abs() <= tol {
            break;
        }
        if fc < fd {
            b = d;
            d = c;
            fd = fc;
            c = b - g * (b - a);
            fc = f(c);
        } else {
            a = c;
            c = d;
            fc = fd;
            d = a + g * (b - a);
            fd = f(d);
        }
    }
    0.5 * (a + b)
}

fn decimate(x: &[f64], factor: usize) -> Vec<f64> {
    if factor == 1 {
        return x.to_vec();
    }
    x.chunks(factor)
        .map(|c| c.iter().sum::<f64>() / c.len() as f64)
        .collect()
}

/// Removes the least-squares line and scales to unit variance; `None` if constant.
fn normalise(x: &[f64]) -> Option<Vec<f64>> {
    let n = x.len() as f64;
    let tm = (n - 1.0) / 2.0;
    let ym = x.iter().sum::<f64>() / n;
    let (mut sxy, mut sxx) = (0.0, 0.0);
    for (i, &y) in x.iter().enumerate() {
        let dt = i as f64 - tm;
        sxy += dt * (y - ym);
        sxx += dt * dt;
    }
    let slope = sxy / sxx;
    let r: Vec<f64> = x
        .iter()
        .enumerate()
        .map(|(i, &y)| y - ym - slope * (i as f64 - tm))
        .collect();
    let var = r.iter().map(|v| v * v).sum::<f64>() / n;
    let scale = x.iter().fold(0.0f64, |a, v| a.max(v.abs())).max(1e-300);
    if var.sqrt() <= 1e-12 * scale {
        return None;
    }
    let inv = 1.0 / var.sqrt();
    Some(r.into_iter().map(|v| v * inv).collect())
}

/// Coarse fundamental from the summed power spectrum, Hz.
fn spectral_fundamental(signals: &[Vec<f64>], dt: f64) -> Result<f64> {
    let n = signals[0].len();
    let nfft = (4 * n).next_power_of_two();
    let mut planner = FftPlanner::new();
    let fft = planner.plan_fft_forward(nfft);
    let mut power = vec![0.0; nfft / 2 + 1];
    let mut buf = vec![Complex::new(0.0, 0.0); nfft];
    for s in signals {
        for (i, b) in buf.iter_mut().enumerate() {
            *b = if i < n {
                let w = 0.5 - 0.5 * (std::f64::consts::TAU * i as f64 / (n - 1) as f64).cos();
                Complex::new(s[i] * w, 0.0)
            } else {
                Complex::new(0.0, 0.0)
            };
        }
        fft.process(&mut buf);
        for (p, b) in power.iter_mut().zip(&buf) {
            *p += b.norm_sqr();
        }
    }
    let df = 1.0 / (nfft as f64 * dt);
    // Skip the bins below one period over the record (trend leftovers).
    let min_bin = ((1.0 / (n as f64 * dt)) / df).ceil() as usize;
    let peaks: Vec<(f64, f64)> = (min_bin.max(1)..power.len() - 1)
        .filter(|&i| power[i] > power[i - 1] && power[i] >= power[i + 1])
        .map(|i| (interpolate_peak(&power, i) * df, power[i]))
        .collect();
    let &(f_max, p_max) = peaks
        .iter()
        .max_by(|a, b| a.1.total_cmp(&b.1))
        .ok_or_else(|| PolicyError::Aperiodic {
            reason: "the spectrum has no peak".into(),
        })?;
    if p_max <= 0.0 {
        return Err(PolicyError::Aperiodic {
            reason: "the spectrum is flat".into(),
        });
    }
    for &(f, p) in &peaks {
        if p < PEAK_FRACTION * p_max || f > f_max * 1.0001 {
            continue;
        }
        let ratio = f_max / f;
        let harmonic = ratio.round();
        // Harmonic within 3 % or two bins of an integer multiple.
        let tolerance = (0.03 * harmonic).max(2.0 * df / f);
        if harmonic >= 1.0 && (ratio - harmonic).abs() <= tolerance {
            return Ok(f);
        }
    }
    Ok(f_max)
}

/// Parabolic interpolation of log-power around bin `i` (exact for a
/// Gaussian-shaped peak, close for Hann); returns the fractional bin.
fn interpolate_peak(p: &[f64], i: usize) -> f64 {
    let (a, b, c) = (
        p[i - 1].max(1e-300).ln(),
        p[i].max(1e-300).ln(),
        p[i + 1].max(1e-300).ln(),
    );
    let denom = a - 2.0 * b + c;
    if denom.abs() < 1e-300 {
        return i as f64;
    }
    i as f64 + (0.5 * (a - c) / denom).clamp(-0.5, 0.5)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::demo::{Demonstration, PreprocessOptions};
    use std::f64::consts::TAU;

    fn estimate(
        f: impl Fn(f64) -> Vec<f64>,
        dofs: usize,
        dt: f64,
        duration: f64,
    ) -> FrequencyEstimate {
        let times: Vec<f64> = (0..=(duration / dt) as usize)
            .map(|i| i as f64 * dt)
            .collect();
        let rows = times.iter().map(|&t| f(t)).collect();
        let names = (0..dofs).map(|i| format!("d{i}")).collect();
        let demo = Demonstration::new(names, times, rows).expect("valid");
        estimate_frequency(&demo.preprocess(&PreprocessOptions::default()).expect("ok"))
            .expect("periodic")
    }

    #[test]
    fn finds_the_fundamental_of_the_papers_fig2_signal() {
        // sin(2πt) + cos(6πt): the 3 Hz harmonic is as strong as the 1 Hz base.
        let e = estimate(
            |t| vec![(TAU * t).sin() + (3.0 * TAU * t).cos()],
            1,
            1e-3,
            10.0,
        );
        assert!((e.hz - 1.0).abs() < 1e-3, "{e:?}");
        assert!(e.periodicity > 0.999);
    }

    #[test]
    fn finds_a_base_weaker_than_its_second_harmonic() {
        let f0 = 1.37;
        let e = estimate(
            |t| vec![0.4 * (TAU * f0 * t).sin() + (2.0 * TAU * f0 * t + 0.3).sin()],
            1,
            5e-3,
            12.0,
        );
        assert!((e.hz - f0).abs() / f0 < 2e-3, "{e:?}");
    }

    #[test]
    fn multi_dof_with_drift_and_offsets() {
        let f0 = 0.83;
        let e = estimate(
            |t| {
                vec![
                    0.3 + 0.05 * t + (TAU * f0 * t).sin(),
                    -1.0 + 0.5 * (TAU * f0 * t + 1.0).sin().powi(3),
                    2.0,
                ]
            },
            3,
            1e-2,
            20.0,
        );
        assert!((e.hz - f0).abs() / f0 < 5e-3, "{e:?}");
    }

    #[test]
    fn short_records_of_under_two_periods_are_exact() {
        for &(f0, duration) in &[(1.0, 1.5), (1.0, 2.0), (0.7, 2.0), (2.3, 1.1)] {
            let e = estimate(|t| vec![(TAU * f0 * t).sin()], 1, 1e-3, duration);
            assert!(
                (e.hz - f0).abs() / f0 < 1e-4,
                "{f0} Hz over {duration} s: {e:?}"
            );
        }
    }

    #[test]
    fn noisy_signals_stay_within_half_a_percent() {
        let mut state = 7u64;
        let mut noise = move || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 0.6
        };
        let f0 = 0.93;
        let times: Vec<f64> = (0..6000).map(|i| i as f64 * 2e-3).collect();
        let rows = times
            .iter()
            .map(|&t| vec![(TAU * f0 * t).sin() + 0.5 * (2.0 * TAU * f0 * t).sin() + noise()])
            .collect();
        let demo = Demonstration::new(vec!["a".into()], times, rows).expect("ok");
        let e = estimate_frequency(&demo.preprocess(&PreprocessOptions::default()).expect("ok"))
            .expect("periodic");
        assert!((e.hz - f0).abs() / f0 < 5e-3, "{e:?}");
        assert!(e.periodicity < 0.99 && e.periodicity > 0.5, "{e:?}");
    }

    #[test]
    fn constant_data_is_aperiodic() {
        let times: Vec<f64> = (0..100).map(|i| i as f64 * 0.01).collect();
        let demo = Demonstration::new(vec!["a".into()], times, vec![vec![1.0]; 100]).expect("ok");
        let err = estimate_frequency(&demo.preprocess(&PreprocessOptions::default()).expect("ok"));
        assert!(matches!(err, Err(PolicyError::Aperiodic { .. })));
    }
}
