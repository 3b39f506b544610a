//! Time-domain periodicity: the normalised square difference function.
//!
//! For a DOF `x` and a lag of `τ` samples, with `d[t] = x[t+τ] − x[t]`
//! over the overlapping samples and `d̄` its mean,
//! `r(τ) = 1 − Σ (d[t] − d̄)² / Σ (x[t]² + x[t+τ]²)`:
//! one minus the average square difference between the signal and itself
//! one lag later, relative to their energy (the normalised square
//! difference function of McLeod & Wyvill, with the mean difference
//! removed so that a linear drift — or the line that conditioning removed
//! from a record of a non-integer number of periods — does not count as a
//! difference). `r` lies in [−1, 1]: 1 when every sample repeats exactly
//! after `τ`, about 0 for unrelated samples, −1 when the signal is
//! inverted (the mediolateral sway of a walk half a stride later). Unlike
//! a spectrum it is not biased by the record's edges, and unlike a plain
//! autocorrelation it is not tapered by the shrinking overlap, so a record
//! of 1.5 periods still peaks at exactly one period.
//!
//! Several DOFs pool their sums (each DOF normalised to unit variance
//! first, then weighted), which is the joint evidence of the estimate.
//! The cross sums come from one FFT per pair of DOFs (the two real signals
//! share a complex transform), the energies from running sums: O(n log n)
//! per DOF.

use rustfft::{FftPlanner, num_complex::Complex};

/// Cross and energy sums of one DOF for every lag.
pub(super) struct Lags {
    /// `Σ_t x[t] x[t+τ]` for τ = 0..n.
    cross: Vec<f64>,
    /// Running energy: `energy[k] = Σ_{t<k} x[t]²`, k = 0..=n.
    energy: Vec<f64>,
    /// Running sum: `sum[k] = Σ_{t<k} x[t]`, k = 0..=n.
    sum: Vec<f64>,
}

impl Lags {
    /// Samples in the DOF.
    pub(super) fn len(&self) -> usize {
        self.cross.len()
    }

    /// `(Σ (d − d̄)², Σ (x[t]² + x[t+τ]²))` over the overlap at lag `tau`
    /// (`tau < n`).
    fn terms(&self, tau: usize) -> (f64, f64) {
        let n = self.len();
        let m = (n - tau) as f64;
        let (lo, hi) = (self.energy[n - tau], self.energy[n] - self.energy[tau]);
        let mean = ((self.sum[n] - self.sum[tau]) - self.sum[n - tau]) / m;
        let diff = (lo + hi - 2.0 * self.cross[tau] - m * mean * mean).max(0.0);
        (diff, lo + hi)
    }

    /// `r(τ)` at integer lag `tau` (0 for lags without overlap).
    pub(super) fn at(&self, tau: usize) -> f64 {
        if tau >= self.len() {
            return 0.0;
        }
        let (diff, den) = self.terms(tau);
        if den > 0.0 {
            (1.0 - diff / den).min(1.0)
        } else {
            0.0
        }
    }
}

/// The cross and energy sums of every signal (all of the same length).
pub(super) fn lags_of(signals: &[&[f64]]) -> Vec<Lags> {
    let Some(first) = signals.first() else {
        return Vec::new();
    };
    let n = first.len();
    let nfft = (2 * n).next_power_of_two();
    let mut planner = FftPlanner::<f64>::new();
    let forward = planner.plan_fft_forward(nfft);
    let inverse = planner.plan_fft_inverse(nfft);
    let mut buf = vec![Complex::new(0.0, 0.0); nfft];
    let mut spec = vec![Complex::new(0.0, 0.0); nfft];
    let mut out = Vec::with_capacity(signals.len());
    for pair in signals.chunks(2) {
        let a = pair[0];
        let b = pair.get(1).copied();
        for (i, z) in buf.iter_mut().enumerate() {
            *z = Complex::new(
                a.get(i).copied().unwrap_or(0.0),
                b.and_then(|b| b.get(i).copied()).unwrap_or(0.0),
            );
        }
        forward.process(&mut buf);
        // Separate the two spectra: |A|² and |B|² from Z[k] and Z[N−k],
        // then transform |A|² + i|B|² back in one go.
        for k in 0..nfft {
            let zk = buf[k];
            let zn = buf[(nfft - k) % nfft].conj();
            let pa = 0.25 * (zk + zn).norm_sqr();
            let pb = 0.25 * (zk - zn).norm_sqr();
            spec[k] = Complex::new(pa, pb);
        }
        inverse.process(&mut spec);
        let scale = 1.0 / nfft as f64;
        let mut push = |x: &[f64], part: fn(&Complex<f64>) -> f64| {
            let cross = spec[..n].iter().map(|c| part(c) * scale).collect();
            let mut energy = Vec::with_capacity(n + 1);
            let mut sum = Vec::with_capacity(n + 1);
            energy.push(0.0);
            sum.push(0.0);
            let (mut e, mut s) = (0.0, 0.0);
            for v in x {
                e += v * v;
                s += v;
                energy.push(e);
                sum.push(s);
            }
            out.push(Lags { cross, energy, sum });
        };
        push(a, |c| c.re);
        if let Some(b) = b {
            push(b, |c| c.im);
        }
    }
    out
}

/// A weighted pool of DOFs: `R(τ) = 1 − Σ w·diff(τ) / Σ w·energy(τ)`.
pub(super) struct Pool<'a> {
    members: Vec<(&'a Lags, f64)>,
    n: usize,
}

impl<'a> Pool<'a> {
    /// Pools `members` (lags, weight ≥ 0); all of the same length.
    pub(super) fn new(members: Vec<(&'a Lags, f64)>) -> Self {
        let n = members.first().map_or(0, |(l, _)| l.len());
        Self { members, n }
    }

    /// Samples per DOF.
    pub(super) fn len(&self) -> usize {
        self.n
    }

    /// `R(τ)` at integer lag `tau`.
    pub(super) fn at(&self, tau: usize) -> f64 {
        if tau >= self.n {
            return 0.0;
        }
        let (mut num, mut den) = (0.0, 0.0);
        for (l, w) in &self.members {
            let (d, e) = l.terms(tau);
            num += w * d;
            den += w * e;
        }
        if den > 0.0 {
            (1.0 - num / den).min(1.0)
        } else {
            0.0
        }
    }

    /// The whole curve for lags 0..n.
    pub(super) fn curve(&self) -> Vec<f64> {
        (0..self.n).map(|t| self.at(t)).collect()
    }
}

/// Anything that gives `r` at an integer lag.
pub(super) trait Periodicity {
    /// `r(τ)`, in [−1, 1].
    fn r(&self, tau: usize) -> f64;
    /// Number of lags (samples).
    fn lags(&self) -> usize;

    /// The highest `r` at a lag within `lag ± half_width` samples, refined
    /// by a parabola through the best integer lag and its neighbours:
    /// `(lag, r)`, or `None` when the window holds no lag. The search
    /// window tolerates tempo drift between the cycles being compared.
    fn best_near(&self, lag: f64, half_width: f64) -> Option<(f64, f64)> {
        let max_lag = self.lags().saturating_sub(2);
        let lo = (lag - half_width).ceil().max(1.0) as usize;
        let hi = ((lag + half_width).floor().max(0.0) as usize).min(max_lag);
        if lo > hi {
            return None;
        }
        let (mut best, mut best_r) = (lo, self.r(lo));
        for t in lo + 1..=hi {
            let v = self.r(t);
            if v > best_r {
                best = t;
                best_r = v;
            }
        }
        Some(refine(best, |t| self.r(t)))
    }
}

impl Periodicity for Lags {
    fn r(&self, tau: usize) -> f64 {
        self.at(tau)
    }
    fn lags(&self) -> usize {
        self.len()
    }
}

impl Periodicity for Pool<'_> {
    fn r(&self, tau: usize) -> f64 {
        self.at(tau)
    }
    fn lags(&self) -> usize {
        self.len()
    }
}

impl Periodicity for [f64] {
    fn r(&self, tau: usize) -> f64 {
        self.get(tau).copied().unwrap_or(0.0)
    }
    fn lags(&self) -> usize {
        self.len()
    }
}

/// Parabolic refinement of a maximum at integer lag `t`.
fn refine(t: usize, r: impl Fn(usize) -> f64) -> (f64, f64) {
    if t == 0 {
        return (0.0, r(0));
    }
    let (a, b, c) = (r(t - 1), r(t), r(t + 1));
    let denom = a - 2.0 * b + c;
    if denom >= 0.0 || b < a || b < c {
        return (t as f64, b);
    }
    let d = (0.5 * (a - c) / denom).clamp(-0.5, 0.5);
    (t as f64 + d, b - 0.25 * (a - c) * d)
}

/// The key maxima of a periodicity curve: in each stretch where `r` is
/// positive after its first zero crossing, the highest point (McLeod &
/// Wyvill's "key maxima"), at lags ≤ `max_lag`. Small ripples of noise
/// inside one lobe do not count as separate peaks.
pub(super) fn key_maxima(curve: &[f64], max_lag: usize) -> Vec<(f64, f64)> {
    let n = curve.len().min(max_lag + 1);
    let Some(start) = (1..n).find(|&t| curve[t] < 0.0) else {
        return Vec::new();
    };
    let mut out = Vec::new();
    let mut t = start;
    while t < n {
        while t < n && curve[t] <= 0.0 {
            t += 1;
        }
        let mut best: Option<usize> = None;
        while t < n && curve[t] > 0.0 {
            if best.is_none_or(|b| curve[t] > curve[b]) {
                best = Some(t);
            }
            t += 1;
        }
        // A lobe cut by the end of the admissible range has no maximum
        // inside unless it already turned down.
        if let Some(b) = best {
            let closed = t < n || b + 1 < t;
            if closed && b + 1 < curve.len() {
                out.push(refine(b, |i| curve.get(i).copied().unwrap_or(0.0)));
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::TAU;

    fn direct(x: &[f64], tau: usize) -> f64 {
        let m = x.len() - tau;
        let d: Vec<f64> = (0..m).map(|t| x[t + tau] - x[t]).collect();
        let mean = d.iter().sum::<f64>() / m as f64;
        let diff: f64 = d.iter().map(|v| (v - mean).powi(2)).sum();
        let energy: f64 = (0..m).map(|t| x[t] * x[t] + x[t + tau] * x[t + tau]).sum();
        1.0 - diff / energy
    }

    #[test]
    fn fft_sums_match_the_direct_definition_for_pairs_and_odd_counts() {
        let a: Vec<f64> = (0..301)
            .map(|t| (0.07 * t as f64).sin() + 0.01 * t as f64)
            .collect();
        let b: Vec<f64> = (0..301).map(|t| (0.19 * t as f64).cos().powi(3)).collect();
        let c: Vec<f64> = (0..301).map(|t| ((t * 7919) % 13) as f64 - 6.0).collect();
        let lags = lags_of(&[&a, &b, &c]);
        for (l, x) in lags.iter().zip([&a, &b, &c]) {
            for tau in [0, 1, 17, 150, 299] {
                assert!((l.at(tau) - direct(x, tau)).abs() < 1e-9, "lag {tau}");
            }
        }
    }

    #[test]
    fn a_drifting_record_of_one_and_a_half_periods_peaks_at_exactly_one_period() {
        let period = 1000.0;
        let x: Vec<f64> = (0..1501)
            .map(|t| (TAU * t as f64 / period).sin() + 2e-3 * t as f64)
            .collect();
        let x = crate::frequency::signal::normalise(&x).expect("not constant");
        let lags = lags_of(&[&x]);
        let curve: Vec<f64> = (0..x.len()).map(|t| lags[0].at(t)).collect();
        let peaks = key_maxima(&curve, 1450);
        assert_eq!(peaks.len(), 1, "{peaks:?}");
        assert!((peaks[0].0 - period).abs() < 0.05, "{peaks:?}");
        assert!(peaks[0].1 > 0.9999);
    }
}
