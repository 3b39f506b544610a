//! The exponential integrator of each DOF's transformation system.
//!
//! Over one tick of length `h`, a DOF obeys the linear equation
//! `ẏ = −λ y + g(t)` with `λ = sβ + α_y` constant and `g` (drive and
//! forcing) known at the start, middle and end of the tick. Integrating the
//! stiff part exactly and `g` as the quadratic through those three points
//! gives `y(h) = e^{−λh} y(0) + w0 g(0) + wm g(h/2) + w1 g(h)`, with weights
//! from the `φ` functions of exponential integrators. It reduces to
//! Simpson's rule when `λh → 0` and stays accurate when `λh` is large.

/// Precomputed exponential-integrator weights for one `(λ, h)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct EtdWeights {
    /// `λ`, 1/s.
    pub(crate) lambda: f64,
    /// `e^{−λh}`.
    pub(crate) decay: f64,
    /// Weight of `g(0)`, seconds.
    pub(crate) w0: f64,
    /// Weight of `g(h/2)`, seconds.
    pub(crate) wm: f64,
    /// Weight of `g(h)`, seconds.
    pub(crate) w1: f64,
}

impl EtdWeights {
    /// Weights for rate `lambda` (1/s) over a tick of `h` seconds.
    pub(crate) fn new(lambda: f64, h: f64) -> Self {
        let x = lambda * h;
        let (p1, p2, p3) = phi_functions(x);
        Self {
            lambda,
            decay: (-x).exp(),
            w0: h * (p1 - 3.0 * p2 + 4.0 * p3),
            wm: h * (4.0 * p2 - 8.0 * p3),
            w1: h * (-p2 + 4.0 * p3),
        }
    }
}

/// `φ1, φ2, φ3` of the exponential integrators, evaluated at `−x`.
fn phi_functions(x: f64) -> (f64, f64, f64) {
    if x < 0.5 {
        // Series Σ (−x)^m / (m+k)!, converged to < 1e-17 in 18 terms.
        let mut p = [0.0f64; 3];
        for (k, pk) in p.iter_mut().enumerate() {
            let mut term = 1.0;
            for j in 1..=(k + 1) {
                term /= j as f64;
            }
            let mut sum = 0.0;
            for m in 0..18 {
                sum += term;
                term *= -x / (m + k + 2) as f64;
            }
            *pk = sum;
        }
        (p[0], p[1], p[2])
    } else {
        let e = (-x).exp();
        let p1 = (1.0 - e) / x;
        let p2 = (x - 1.0 + e) / (x * x);
        let p3 = (1.0 - x + 0.5 * x * x - e) / (x * x * x);
        (p1, p2, p3)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn phi_functions_are_continuous_across_the_series_switch() {
        let below = phi_functions(0.5 - 1e-12);
        let above = phi_functions(0.5 + 1e-12);
        assert!((below.0 - above.0).abs() < 1e-11);
        assert!((below.1 - above.1).abs() < 1e-11);
        assert!((below.2 - above.2).abs() < 1e-11);
        let zero = phi_functions(0.0);
        assert_eq!(zero, (1.0, 0.5, 1.0 / 6.0));
    }

    #[test]
    fn etd_integrates_a_quadratic_input_exactly() {
        // y' = -λ y + (1 + 2t + 3t²) from y(0)=0.2 over h: compare with a
        // fine RK4 reference.
        for &lambda in &[0.0, 3.0, 50.0, 2000.0] {
            let h = 0.02;
            let w = EtdWeights::new(lambda, h);
            let g = |t: f64| 1.0 + 2.0 * t + 3.0 * t * t;
            let y = w.decay * 0.2 + w.w0 * g(0.0) + w.wm * g(h / 2.0) + w.w1 * g(h);
            let mut r = 0.2;
            let steps = 20000;
            let dh = h / steps as f64;
            for s in 0..steps {
                let t = s as f64 * dh;
                let f = |t: f64, y: f64| -lambda * y + g(t);
                let k1 = f(t, r);
                let k2 = f(t + dh / 2.0, r + dh / 2.0 * k1);
                let k3 = f(t + dh / 2.0, r + dh / 2.0 * k2);
                let k4 = f(t + dh, r + dh * k3);
                r += dh / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
            }
            assert!((y - r).abs() < 1e-12, "λ {lambda}: {y} vs {r}");
        }
    }
}
