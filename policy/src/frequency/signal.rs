//! Conditioning of one DOF before its periodicity is measured: block
//! averaging (decimation), removal of a least-squares line, and removal of a
//! moving average over one period (the detrending of drift-dominated DOFs).

/// Block average of `factor` consecutive samples (the last block may be
/// shorter). Keeps the rhythm's band when `factor · dt` is well below its
/// period; `factor == 1` copies.
pub(super) fn decimate(x: &[f64], factor: usize) -> Vec<f64> {
    if factor <= 1 {
        return x.to_vec();
    }
    x.chunks(factor)
        .map(|c| c.iter().sum::<f64>() / c.len() as f64)
        .collect()
}

/// Removes the least-squares line and scales to unit variance; `None` when
/// the remainder is constant (relative to the signal's magnitude).
pub(super) fn normalise(x: &[f64]) -> Option<Vec<f64>> {
    let n = x.len() as f64;
    if x.len() < 2 {
        return None;
    }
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
    unit_variance(r, x)
}

/// Scales a zero-mean `r` to unit variance; `None` when it is constant
/// relative to the magnitude of `reference`.
fn unit_variance(r: Vec<f64>, reference: &[f64]) -> Option<Vec<f64>> {
    let n = r.len() as f64;
    let var = r.iter().map(|v| v * v).sum::<f64>() / n;
    let scale = reference
        .iter()
        .fold(0.0f64, |a, v| a.max(v.abs()))
        .max(1e-300);
    if var.is_nan() || var.sqrt() <= 1e-12 * scale {
        return None;
    }
    let inv = 1.0 / var.sqrt();
    Some(r.into_iter().map(|v| v * inv).collect())
}

/// `x` minus its moving average over exactly `period` samples (fractional
/// windows by linear interpolation of the running sum), normalised to unit
/// variance. A one-period average cancels every harmonic of the period, so
/// the rhythm passes unchanged while anything slower (a walk's forward
/// progress, a turn) is removed. Near the ends the window slides inwards
/// instead of shrinking. Returns the result and the fraction of `x`'s
/// variance that was removed (0 = nothing slower than the period, 1 = all
/// drift); `None` when nothing is left.
pub(super) fn remove_moving_average(x: &[f64], period: f64) -> Option<(Vec<f64>, f64)> {
    let n = x.len();
    if period < 1.0 || period > n as f64 - 1.0 {
        return None;
    }
    let mut prefix = Vec::with_capacity(n + 1);
    prefix.push(0.0);
    let mut acc = 0.0;
    for &v in x {
        acc += v;
        prefix.push(acc);
    }
    // Running sum at a fractional sample index u in [0, n].
    let at = |u: f64| -> f64 {
        let i = (u.floor() as usize).min(n - 1);
        prefix[i] + (u - i as f64) * x[i]
    };
    let mean = acc / n as f64;
    let total: f64 = x.iter().map(|v| (v - mean).powi(2)).sum();
    let last_start = n as f64 - period;
    let r: Vec<f64> = (0..n)
        .map(|t| {
            let s = (t as f64 + 0.5 - 0.5 * period).clamp(0.0, last_start);
            x[t] - (at(s + period) - at(s)) / period
        })
        .collect();
    let rm = r.iter().sum::<f64>() / n as f64;
    let r: Vec<f64> = r.into_iter().map(|v| v - rm).collect();
    let kept: f64 = r.iter().map(|v| v * v).sum();
    let removed = if total > 0.0 {
        (1.0 - kept / total).clamp(0.0, 1.0)
    } else {
        0.0
    };
    unit_variance(r, x).map(|y| (y, removed))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::TAU;

    #[test]
    fn a_one_period_moving_average_keeps_the_rhythm_and_removes_the_drift() {
        let period = 37.3;
        let rhythm: Vec<f64> = (0..2000)
            .map(|t| (TAU * t as f64 / period).sin() + 0.3 * (2.0 * TAU * t as f64 / period).cos())
            .collect();
        // A walk: forward progress of 50 units, then back (a turn).
        let x: Vec<f64> = rhythm
            .iter()
            .enumerate()
            .map(|(t, r)| r + 50.0 * (1.0 - (t as f64 / 1000.0 - 1.0).abs()))
            .collect();
        let (y, removed) = remove_moving_average(&x, period).expect("rhythm left");
        assert!(removed > 0.99, "{removed}");
        let reference = normalise(&rhythm).expect("not constant");
        // Away from the turn's corner and the ends, the rhythm is unchanged.
        let err = (100..900)
            .chain(1100..1900)
            .map(|t| (y[t] - reference[t]).abs())
            .fold(0.0, f64::max);
        assert!(err < 0.05, "{err}");
    }

    #[test]
    fn constant_and_linear_signals_normalise_to_none() {
        assert!(normalise(&[2.0; 50]).is_none());
        let line: Vec<f64> = (0..50).map(|t| 1.0 + 0.5 * t as f64).collect();
        assert!(normalise(&line).is_none());
    }
}
