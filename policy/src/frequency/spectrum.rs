//! The spectral fallback: when no lag repeats the pooled DOFs (noise, or a
//! record too short for a time-domain peak), the fundamental is read from
//! the summed power spectrum, as the first version of the estimator did.

use rustfft::{FftPlanner, num_complex::Complex};

/// Fraction of the largest peak's power a lower peak needs to be taken as
/// the fundamental of which the largest is a harmonic.
const PEAK_FRACTION: f64 = 0.1;

/// Coarse fundamental from the Hann-windowed, 4× zero-padded power
/// spectrum summed over `signals` (sample step `dt`, seconds), Hz: the
/// lowest peak holding ≥ 10 % of the largest peak's power such that the
/// largest sits at an integer multiple of it. Skips the bins below one
/// period over the record (trend leftovers). `None` for a flat spectrum.
pub(super) fn spectral_fundamental(signals: &[&[f64]], dt: f64) -> Option<f64> {
    let n = signals.first()?.len();
    if n < 4 {
        return None;
    }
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
    let min_bin = ((1.0 / (n as f64 * dt)) / df).ceil() as usize;
    let peaks: Vec<(f64, f64)> = (min_bin.max(1)..power.len() - 1)
        .filter(|&i| power[i] > power[i - 1] && power[i] >= power[i + 1])
        .map(|i| (interpolate_peak(&power, i) * df, power[i]))
        .collect();
    let &(f_max, p_max) = peaks.iter().max_by(|a, b| a.1.total_cmp(&b.1))?;
    if p_max <= 0.0 {
        return None;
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
            return Some(f);
        }
    }
    Some(f_max)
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
