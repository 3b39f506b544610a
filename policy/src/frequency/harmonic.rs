//! Phase-coherent refinement: every DOF is modelled as a line plus a
//! Fourier series of a candidate base frequency `f`, and `f` minimises the
//! total residual. Exact for noiseless periodic data even over one or two
//! periods; on a recording whose tempo changes (a turn, a pause) it is the
//! best *single* phase over the whole record, which is why the caller
//! checks it against the cycle-to-cycle lags before using it.

/// Line plus Fourier series of a candidate base frequency, fitted to every
/// (normalised) DOF.
pub(super) struct HarmonicModel<'a> {
    /// DOFs, each of the same length.
    pub(super) signals: &'a [Vec<f64>],
    /// Sample step, seconds.
    pub(super) dt: f64,
    /// Harmonics in the series (≥ 1).
    pub(super) harmonics: usize,
}

impl HarmonicModel<'_> {
    /// Total energy of the signals (the residual of an empty model).
    pub(super) fn total(&self) -> f64 {
        self.signals
            .iter()
            .map(|s| s.iter().map(|v| v * v).sum::<f64>())
            .sum()
    }

    /// Minimum of the residual within `center ± half_range` (Hz): a grid
    /// finer than the residual's basin (≈ 1/(duration·harmonics)), at most
    /// 64 points, then golden-section search around the best grid point.
    pub(super) fn search(&self, center: f64, half_range: f64, duration: f64) -> (f64, f64) {
        let basin = 1.0 / (duration * self.harmonics as f64);
        let steps = (2.0 * half_range / (0.25 * basin)).ceil().clamp(8.0, 64.0) as usize;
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
    pub(super) fn rss(&self, f: f64) -> f64 {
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
        let total = self.total();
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
