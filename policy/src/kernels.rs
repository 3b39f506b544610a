//! Periodic Gaussian kernels in the oscillator's phase (paper eq 5).
//!
//! `Ψ_i(φ) = exp(−h_i (φ − c_i)² / 2)`, made periodic as the paper's
//! footnote asks: the distance is taken on the circle and the nearest
//! `±2π` copy is added, which equals the three-copy sum to machine
//! precision for any width (the third copy is at least `3π` away).
//!
//! Kernels whose value is below `e^-40 ≈ 4e-18` of the largest one are
//! skipped: they change the normalised activations by less than one part in
//! 10^16, and skipping them lets one tick touch ~15 of the default 25
//! kernels. Fitting and playback use the same evaluation, so the weights are
//! consistent with it.

use std::f64::consts::{PI, TAU};

use serde::{Deserialize, Serialize};

use crate::error::{PolicyError, Result, check_positive};

/// Kernels below `exp(-CUTOFF)` relative to the largest are treated as zero.
const CUTOFF: f64 = 40.0;

/// Default kernel count, from the paper (Fig 2).
pub const DEFAULT_KERNELS: usize = 25;

/// Default width `h_i = 1/σ_i` with the paper's `σ_i = 0.0386` (read as a
/// variance in rad²: with 25 kernels 0.251 rad apart, neighbours then overlap
/// at 41 % of their peak, whereas σ = 0.0386 rad as a standard deviation would
/// leave gaps between kernels).
pub const DEFAULT_WIDTH: f64 = 1.0 / 0.0386;

/// Centres and widths of the periodic kernels.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct KernelBank {
    /// Centres `c_i` in the paper's phase `φ`, rad, in `(−π, π]`.
    pub centers: Vec<f64>,
    /// Widths `h_i`, 1/rad².
    pub widths: Vec<f64>,
}

impl KernelBank {
    /// `n` kernels equally spaced over one period, `c_i = −π + 2π i / n`,
    /// all of width `h`.
    ///
    /// The paper spaces its centres from `−π` to `π` inclusive; on the
    /// circle those two coincide, which would give two identical kernels and
    /// a rank-deficient fit, so the product spaces them `2π/n` apart.
    pub fn uniform(n: usize, h: f64) -> Result<Self> {
        if !(2..=1000).contains(&n) {
            return Err(PolicyError::InvalidParameter {
                name: "kernels",
                value: n as f64,
                reason: "kernel count must lie in [2, 1000]",
            });
        }
        check_positive("width", h)?;
        let centers = (0..n).map(|i| -PI + TAU * i as f64 / n as f64).collect();
        Ok(Self {
            centers,
            widths: vec![h; n],
        })
    }

    /// Checks sizes and values (for banks read from files or the network).
    pub fn validate(&self) -> Result<()> {
        if self.centers.len() != self.widths.len() {
            return Err(PolicyError::DimensionMismatch {
                what: "kernel widths",
                expected: self.centers.len(),
                found: self.widths.len(),
            });
        }
        if !(2..=1000).contains(&self.centers.len()) {
            return Err(PolicyError::InvalidParameter {
                name: "kernels",
                value: self.centers.len() as f64,
                reason: "kernel count must lie in [2, 1000]",
            });
        }
        for (&c, &h) in self.centers.iter().zip(&self.widths) {
            if !c.is_finite() {
                return Err(PolicyError::InvalidParameter {
                    name: "center",
                    value: c,
                    reason: "must be finite",
                });
            }
            check_positive("width", h)?;
        }
        Ok(())
    }

    /// Number of kernels.
    pub fn len(&self) -> usize {
        self.centers.len()
    }

    /// True when the bank has no kernels (never for a validated bank).
    pub fn is_empty(&self) -> bool {
        self.centers.is_empty()
    }

    /// Normalised activations `Ψ_i / Σ Ψ` at phase `phi` into `out`
    /// (length [`len`](Self::len)); zero for kernels past the cutoff.
    /// Writes the indices of the non-zero kernels to the front of `active`
    /// (length [`len`](Self::len)) and returns their count. Allocation-free.
    pub fn normalized(&self, phi: f64, out: &mut [f64], active: &mut [usize]) -> usize {
        debug_assert_eq!(out.len(), self.len());
        debug_assert_eq!(active.len(), self.len());
        // First pass: exponents (as h d² / 2) and their minimum.
        let mut min_x = f64::INFINITY;
        for (i, (&c, &h)) in self.centers.iter().zip(&self.widths).enumerate() {
            let (x_near, _) = exponents(phi, c, h);
            out[i] = x_near;
            min_x = min_x.min(x_near);
        }
        // Second pass: exponentiate relative to the largest kernel, which
        // also keeps very narrow kernels from underflowing to 0/0.
        let mut sum = 0.0;
        let mut n_active = 0;
        for (i, (&c, &h)) in self.centers.iter().zip(&self.widths).enumerate() {
            let x_near = out[i];
            let mut v = 0.0;
            if x_near - min_x < CUTOFF {
                v = (min_x - x_near).exp();
                let (_, x_copy) = exponents(phi, c, h);
                if x_copy - min_x < CUTOFF {
                    v += (min_x - x_copy).exp();
                }
            }
            out[i] = v;
            if v > 0.0 {
                active[n_active] = i;
                n_active += 1;
            }
            sum += v;
        }
        let inv = 1.0 / sum;
        for &i in &active[..n_active] {
            out[i] *= inv;
        }
        n_active
    }

    /// Raw (unnormalised) activations `Ψ_i(φ)` into `out`, as used by the
    /// per-kernel regressions (eq 10 divides by `Ψ_i`).
    pub fn raw(&self, phi: f64, out: &mut [f64]) {
        debug_assert_eq!(out.len(), self.len());
        for (o, (&c, &h)) in out.iter_mut().zip(self.centers.iter().zip(&self.widths)) {
            let (x_near, x_copy) = exponents(phi, c, h);
            *o = (-x_near).exp() + (-x_copy).exp();
        }
    }
}

/// Exponents `h d²/2` of the nearest image of the centre and of the next one
/// (on the other side of the circle).
#[inline]
fn exponents(phi: f64, c: f64, h: f64) -> (f64, f64) {
    let d = wrap_pi(phi - c).abs();
    let far = TAU - d;
    (0.5 * h * d * d, 0.5 * h * far * far)
}

/// Wraps an angle to `[−π, π)`.
#[inline]
pub(crate) fn wrap_pi(x: f64) -> f64 {
    (x + PI).rem_euclid(TAU) - PI
}

#[cfg(test)]
mod tests {
    use super::*;

    fn three_copy_normalized(bank: &KernelBank, phi: f64) -> Vec<f64> {
        let raw: Vec<f64> = bank
            .centers
            .iter()
            .zip(&bank.widths)
            .map(|(&c, &h)| {
                [-TAU, 0.0, TAU]
                    .iter()
                    .map(|o| (-0.5 * h * (phi - (c + o)).powi(2)).exp())
                    .sum()
            })
            .collect();
        let s: f64 = raw.iter().sum();
        raw.iter().map(|r| r / s).collect()
    }

    #[test]
    fn normalized_matches_the_papers_three_copy_sum() {
        for &h in &[DEFAULT_WIDTH, 2.0, 400.0] {
            let bank = KernelBank::uniform(25, h).expect("valid bank");
            let mut out = vec![0.0; 25];
            let mut active = vec![0; 25];
            for step in 0..200 {
                let phi = -PI + TAU * step as f64 / 200.0;
                let n = bank.normalized(phi, &mut out, &mut active);
                assert!(n >= 1);
                let reference = three_copy_normalized(&bank, phi);
                for (a, b) in out.iter().zip(&reference) {
                    assert!((a - b).abs() < 1e-13, "h {h} phi {phi}: {a} vs {b}");
                }
                assert!((out.iter().sum::<f64>() - 1.0).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn kernels_are_periodic_over_two_pi() {
        let bank = KernelBank::uniform(25, DEFAULT_WIDTH).expect("valid bank");
        let (mut a, mut b) = (vec![0.0; 25], vec![0.0; 25]);
        let mut act = vec![0; 25];
        bank.normalized(3.1, &mut a, &mut act);
        bank.normalized(3.1 - TAU, &mut b, &mut act);
        for (x, y) in a.iter().zip(&b) {
            assert!((x - y).abs() < 1e-13);
        }
    }

    #[test]
    fn default_bank_touches_few_kernels() {
        let bank = KernelBank::uniform(25, DEFAULT_WIDTH).expect("valid bank");
        let mut out = vec![0.0; 25];
        let mut active = vec![0; 25];
        let n = bank.normalized(0.1, &mut out, &mut active);
        assert!(n < 20, "{n} active kernels");
    }

    #[test]
    fn rejects_bad_banks() {
        assert!(KernelBank::uniform(1, 1.0).is_err());
        assert!(KernelBank::uniform(10, -1.0).is_err());
        assert!(KernelBank::uniform(10, f64::NAN).is_err());
        let bad = KernelBank {
            centers: vec![0.0, 1.0],
            widths: vec![1.0],
        };
        assert!(bad.validate().is_err());
    }
}
