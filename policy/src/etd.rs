//! The exponential integrator of each DOF's transformation system.
//!
//! Over one tick of length `h`, a DOF obeys the linear equation
//! `ẏ = −λ y + g(t)` with `λ = sβ + α_y` constant and `g` (drive and
//! forcing) known at the start, middle and end of the tick. Integrating the
//! stiff part exactly and `g` as the quadratic through those three points
//! gives `y(h) = e^{−λh} y(0) + w0 g(0) + wm g(h/2) + w1 g(h)`, with weights
//! from the `φ` functions of exponential integrators. It reduces to
//! Simpson's rule when `λh → 0` and stays accurate when `λh` is large.

use crate::fastmath::{PHI_SERIES_MAX, exp_nonpos, phi123};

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
    /// Weights for rate `lambda` (1/s, ≥ 0) over a tick of `h` seconds:
    /// the reference evaluation (a divided series), used once per change
    /// of `λ`; [`DofWeights::fill`] is the per-DOF fast one.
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

/// The per-tick inputs of [`step_shared`].
#[derive(Debug, Clone, Copy)]
pub(crate) struct SharedTick {
    /// `1/Σe²` (the total squared error is > 0 when DOFs share).
    pub(crate) inv_e2: f64,
    /// ln of the oscillator's slow-down (≤ 0).
    pub(crate) ln_slowdown: f64,
    /// The tempo factor `s`.
    pub(crate) s: f64,
    /// `β`, 1/s.
    pub(crate) beta: f64,
    /// `α_y`, 1/s.
    pub(crate) alpha_y: f64,
    /// Tick length, seconds.
    pub(crate) h: f64,
}

/// One member block's DOF update when each DOF takes its own share of the
/// perturbation slow-down: DOF `j` with error `e_j = ỹ_j − y_j` takes
/// `s_j = s · slowdown^(1 − e_j²/Σe²)`, `λ_j = s_j β + α_y`, the weights
/// of [`EtdWeights::new`] for `(λ_j, h)`, and advances `y_j`, `ẏ_j`.
///
/// The same result as `EtdWeights::new` per DOF to a few ulp, without a
/// library call, branch or division per DOF (a branch-free `e^x` and one
/// polynomial for the `φ` functions, [`crate::fastmath`]), so the loop
/// runs 4-wide with AVX2. Requires `(s β + α_y) h < 0.5`, which bounds
/// every `λ_j h` since `s_j ≤ s`; the caller takes [`step_shared_exact`]
/// otherwise.
#[allow(clippy::too_many_arguments)]
#[inline]
pub(crate) fn step_shared(
    y: &mut [f64],
    ydot: &mut [f64],
    measured: &[f64],
    ym: &[f64],
    f0: &[f64],
    fm: &[f64],
    f1: &[f64],
    p: SharedTick,
) {
    #[cfg(target_arch = "x86_64")]
    // (`is_x86_feature_detected!` caches the CPU's answer: one atomic load.)
    if crate::forcing::has_avx2() {
        // SAFETY: the CPU reported AVX2 (`is_x86_feature_detected!`).
        #[allow(unsafe_code)]
        unsafe {
            step_shared_avx2(y, ydot, measured, ym, f0, fm, f1, p)
        };
        return;
    }
    step_shared_block(y, ydot, measured, ym, f0, fm, f1, p);
}

/// The loop of [`step_shared`] over equal-length slices (separate `&mut`
/// arguments, so the compiler knows they do not overlap and vectorises).
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn step_shared_block(
    y: &mut [f64],
    ydot: &mut [f64],
    measured: &[f64],
    ym: &[f64],
    f0: &[f64],
    fm: &[f64],
    f1: &[f64],
    p: SharedTick,
) {
    let n = y.len();
    let (ydot, m, ym) = (&mut ydot[..n], &measured[..n], &ym[..n]);
    let (f0, fm, f1) = (&f0[..n], &fm[..n], &f1[..n]);
    let h = p.h;
    for j in 0..n {
        let e = m[j] - y[j];
        let share = (e * e * p.inv_e2).min(1.0);
        let sj = p.s * exp_nonpos(p.ln_slowdown * (1.0 - share));
        let lj = sj * p.beta + p.alpha_y;
        let (decay, p1, p2, p3) = phi123(lj * h);
        let (w0, wm, w1) = (
            h * (p1 - 3.0 * p2 + 4.0 * p3),
            h * (4.0 * p2 - 8.0 * p3),
            h * (-p2 + 4.0 * p3),
        );
        let drive = sj * p.beta * ym[j] + p.alpha_y * m[j];
        let g1 = drive + sj * f1[j];
        let next = decay * y[j] + w0 * (drive + sj * f0[j]) + wm * (drive + sj * fm[j]) + w1 * g1;
        y[j] = next;
        ydot[j] = g1 - lj * next;
    }
}

/// [`step_shared_block`] compiled for AVX2 (4-wide lanes, no FMA: the
/// same bits as the SSE2 build).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[allow(clippy::too_many_arguments)]
fn step_shared_avx2(
    y: &mut [f64],
    ydot: &mut [f64],
    measured: &[f64],
    ym: &[f64],
    f0: &[f64],
    fm: &[f64],
    f1: &[f64],
    p: SharedTick,
) {
    step_shared_block(y, ydot, measured, ym, f0, fm, f1, p);
}

/// [`step_shared`] for any `λ h` (weights by [`EtdWeights::new`] per DOF:
/// the rare stiff case, `(s β + α_y) h ≥ 0.5`).
#[allow(clippy::too_many_arguments)]
pub(crate) fn step_shared_exact(
    y: &mut [f64],
    ydot: &mut [f64],
    measured: &[f64],
    ym: &[f64],
    f0: &[f64],
    fm: &[f64],
    f1: &[f64],
    p: SharedTick,
) {
    for j in 0..y.len() {
        let e = measured[j] - y[j];
        let share = (e * e * p.inv_e2).min(1.0);
        let sj = p.s * (p.ln_slowdown * (1.0 - share)).exp();
        let lj = sj * p.beta + p.alpha_y;
        let w = EtdWeights::new(lj, p.h);
        let drive = sj * p.beta * ym[j] + p.alpha_y * measured[j];
        let g1 = drive + sj * f1[j];
        let next =
            w.decay * y[j] + w.w0 * (drive + sj * f0[j]) + w.wm * (drive + sj * fm[j]) + w.w1 * g1;
        y[j] = next;
        ydot[j] = g1 - lj * next;
    }
}

/// `φ1, φ2, φ3` of the exponential integrators, evaluated at `−x`.
fn phi_functions(x: f64) -> (f64, f64, f64) {
    if x < PHI_SERIES_MAX {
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
