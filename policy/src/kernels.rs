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
use crate::fastmath::exp_nonpos;

/// Kernels below `exp(-CUTOFF)` relative to the largest are treated as zero.
const CUTOFF: f64 = 40.0;

/// `exp(-CUTOFF)`.
const FLOOR: f64 = 4.248354255291589e-18;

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

/// A kernel bank prepared for fast evaluation.
///
/// For the usual bank (equal widths, equally spaced centres) the
/// activations follow a recurrence: with `δ` the distance to the nearest
/// centre and `Δ` the spacing, `Ψ(δ − (m+1)Δ) = Ψ(δ − mΔ) · r_m` with
/// `r_{m+1} = r_m · e^{−hΔ²}`, so one evaluation costs two exponentials
/// instead of one per kernel (the policy's playback takes branch-free
/// ones, within 4 ulp of `f64::exp`: `fastmath::exp_nonpos`; both forms
/// agree with the general path to 1e-12, tested below). Images on both
/// sides of the circle are summed, as in [`KernelBank::normalized`].
/// Other banks use the general path.
#[derive(Debug, Clone, PartialEq)]
pub struct KernelEval {
    bank: KernelBank,
    grid: Option<Grid>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Grid {
    c0: f64,
    spacing: f64,
    h: f64,
    /// `e^{−hΔ²}`.
    q: f64,
    /// `1/Δ`, 1/rad.
    inv_spacing: f64,
    /// Recurrence steps per side that can reach the floor (see
    /// [`KernelEval::visit_fixed`]); 0 when the fixed-count visit does
    /// not serve this grid.
    steps: usize,
}

/// Most recurrence steps per side [`KernelEval::visit_fixed`] serves.
const FIXED_STEPS_MAX: usize = 12;

/// Most kernels [`KernelEval::visit_fixed`] emits: both sides' steps and
/// the nearest kernel's far image.
pub(crate) const FIXED_CAP: usize = 2 * FIXED_STEPS_MAX + 1;

/// The recurrence steps per side after which every kernel of a uniform
/// grid (`n` kernels of width `h`, 1/rad², spacing `spacing`, rad) is
/// below the floor, whatever the phase: 0 when more than
/// [`FIXED_STEPS_MAX`] or more than `n − 1` would be needed.
///
/// Step `m` upwards meets the kernel at distance `mΔ − δ` from the phase,
/// with value (relative to the nearest) `e^{−h((mΔ−δ)² − δ²)/2}`, largest
/// at `δ = Δ/2`: `e^{−h m(m−1) Δ²/2}`; downwards (distance `(m+1)Δ + δ`)
/// it is at most `e^{−h m(m+1) Δ²/2}`, smaller. So every step `m ≥ K`
/// is below `e^{−CUTOFF}` when `h K(K−1) Δ²/2 ≥ CUTOFF + 1` (the 1 is a
/// margin of a factor e over the recurrence's rounding, ~1e-15).
fn fixed_steps(n: usize, h: f64, spacing: f64) -> usize {
    let a = 0.5 * h * spacing * spacing;
    (1..=FIXED_STEPS_MAX.min(n.saturating_sub(1)))
        .find(|&k| a * (k * (k - 1)) as f64 >= CUTOFF + 1.0)
        .unwrap_or(0)
}

impl KernelEval {
    /// Prepares `bank` (which must be valid).
    pub fn new(bank: &KernelBank) -> Self {
        let n = bank.len();
        let spacing = TAU / n as f64;
        let h = bank.widths[0];
        let c0 = bank.centers[0];
        let uniform = bank.widths.iter().all(|&w| w == h)
            && bank
                .centers
                .iter()
                .enumerate()
                .all(|(i, &c)| (wrap_pi(c - c0 - i as f64 * spacing)).abs() < 1e-12);
        Self {
            bank: bank.clone(),
            grid: uniform.then(|| Grid {
                c0,
                spacing,
                h,
                q: (-h * spacing * spacing).exp(),
                inv_spacing: 1.0 / spacing,
                steps: fixed_steps(n, h, spacing),
            }),
        }
    }

    /// The bank.
    pub fn bank(&self) -> &KernelBank {
        &self.bank
    }

    /// Normalised activations, as [`KernelBank::normalized`]. Allocation-free.
    #[inline]
    pub fn normalized(&self, phi: f64, out: &mut [f64], active: &mut [usize]) -> usize {
        if self.grid.is_none() {
            return self.bank.normalized(phi, out, active);
        }
        out.fill(0.0);
        let sum = self.visit(phi, out, |out, i, v| out[i] += v);
        let inv = 1.0 / sum;
        let mut count = 0;
        for (k, o) in out.iter_mut().enumerate() {
            if *o > 0.0 {
                *o *= inv;
                active[count] = k;
                count += 1;
            }
        }
        count
    }

    /// Calls `f(ctx, i, Ψ_i)` for every kernel (an index may come twice,
    /// once per image) with activations relative to the nearest kernel,
    /// and returns their sum; the normalised activation is `Ψ_i / sum`.
    /// Only for uniform grids ([`is_uniform`](Self::is_uniform)); others
    /// must use [`normalized`](Self::normalized). Allocation-free.
    ///
    /// This (and [`normalized`](Self::normalized), which the fit uses)
    /// keeps the library `exp` and the division: the least-squares fit is
    /// ill-conditioned enough that the fast recurrence's few-ulp
    /// activations moved fitted weights by up to 3e-6 of the largest
    /// (measured, 2026-12-21), so fitting keeps its bits and only the
    /// policy's playback (`crate::forcing`) takes the fast form.
    #[inline(always)]
    pub fn visit<C: ?Sized>(
        &self,
        phi: f64,
        ctx: &mut C,
        f: impl FnMut(&mut C, usize, f64),
    ) -> f64 {
        self.visit_with::<true, C>(phi, ctx, f)
    }

    /// [`visit`](Self::visit) with the library `exp` when `LIBRARY_EXP`
    /// (the recurrence's bits as before 2026-12-21: the fit, and the
    /// policy under [`PhaseCoupling::Paper`](crate::PhaseCoupling::Paper)),
    /// else the branch-free one without division (the policy's playback
    /// under time scaling).
    #[inline(always)]
    pub(crate) fn visit_with<const LIBRARY_EXP: bool, C: ?Sized>(
        &self,
        phi: f64,
        ctx: &mut C,
        mut f: impl FnMut(&mut C, usize, f64),
    ) -> f64 {
        // Both exponents of the recurrence are ≤ 0 (|δ| ≤ Δ/2, up to a
        // rounding of 1e-16 that `exp_nonpos` takes too), and so is the
        // far image's: the branch-free exponential serves them, within
        // 4 ulp of the library's (tested in `fastmath`).
        let exp = |a: f64| if LIBRARY_EXP { a.exp() } else { exp_nonpos(a) };
        let Some(g) = self.grid else {
            unreachable_general();
            return 0.0;
        };
        let n = self.bank.len();
        // φ from atan2 lies in (−π, π], so φ − c0 is usually in [0, 2π]
        // already; rem_euclid (an fmod) only for other inputs.
        let offset = phi - g.c0;
        let offset = if (0.0..=TAU).contains(&offset) {
            offset
        } else {
            offset.rem_euclid(TAU)
        };
        // (The fast path multiplies by 1/Δ: no division on the chain; it
        // may round a tie the other way, which moves i0 by one and δ to
        // the other ±Δ/2: the same kernels and values.)
        let x = if LIBRARY_EXP {
            offset / g.spacing
        } else {
            offset * g.inv_spacing
        };
        let mut i0 = x.round() as usize;
        let delta = (x - i0 as f64) * g.spacing;
        while i0 >= n {
            i0 -= n;
        }
        let floor = FLOOR;
        // Kernels i0, i0+1, … (upwards, distances δ, δ−Δ, …) and i0−1,
        // i0−2, … (downwards, δ+Δ, δ+2Δ, …), advanced together so the two
        // multiplication chains overlap. Each kernel but i0 is met once
        // each way, i.e. at its two nearest images.
        let hd = g.h * g.spacing;
        let up_ratio0 = exp(hd * delta - 0.5 * hd * g.spacing);
        // e^{−hΔδ − hΔ²/2} = q / e^{hΔδ − hΔ²/2}; the fast path takes its
        // own exponential instead, beside the first (no division after
        // it; both within 4 ulp).
        let down_ratio0 = if !LIBRARY_EXP {
            exp(-hd * delta - 0.5 * hd * g.spacing)
        } else if up_ratio0 > 1e-150 {
            g.q / up_ratio0
        } else {
            exp(-hd * delta - 0.5 * hd * g.spacing)
        };
        let (mut up_value, mut up_ratio, mut up_i) = (1.0, up_ratio0, i0);
        let (mut down_value, mut down_ratio) = (down_ratio0, down_ratio0 * g.q);
        let mut down_i = if i0 == 0 { n - 1 } else { i0 - 1 };
        let mut sum = 0.0;
        let (mut up_live, mut down_live) = (true, true);
        for step in 0..n {
            if up_live {
                if up_value < floor {
                    up_live = false;
                } else {
                    f(ctx, up_i, up_value);
                    sum += up_value;
                    up_value *= up_ratio;
                    up_ratio *= g.q;
                    up_i = if up_i + 1 == n { 0 } else { up_i + 1 };
                }
            }
            if down_live && step + 1 < n {
                if down_value < floor {
                    down_live = false;
                } else {
                    f(ctx, down_i, down_value);
                    sum += down_value;
                    down_value *= down_ratio;
                    down_ratio *= g.q;
                    down_i = if down_i == 0 { n - 1 } else { down_i - 1 };
                }
            }
            if !up_live && !down_live {
                break;
            }
        }
        // The nearest kernel's second image, on the far side of the circle
        // (relative value e^{−h((2π−|δ|)² − δ²)/2} = e^{−2πh(π−|δ|)}).
        let far = 2.0 * std::f64::consts::PI * g.h * (std::f64::consts::PI - delta.abs());
        if far < CUTOFF {
            let v = exp(-far);
            f(ctx, i0, v);
            sum += v;
        }
        sum
    }

    /// True when the fast recurrence applies (equal widths, uniform spacing).
    pub fn is_uniform(&self) -> bool {
        self.grid.is_some()
    }

    /// The playback's visit (`visit_with::<false, _>`) without a
    /// data-dependent branch: calls `f(i, Ψ_i, live)` for a fixed number
    /// of candidates per grid, in the same interleaved order as the loop
    /// of [`visit_with`](Self::visit_with) (up 0, down 0, up 1, down 1, …,
    /// then the far image), with `live` false for the candidates that
    /// loop would not emit (below the floor); returns the same sum, bit
    /// for bit (a dead candidate adds `+0.0`). The caller keeps the live
    /// ones by advancing its write position by `live`, so the emitted
    /// sequence is that of [`visit_with`](Self::visit_with) exactly.
    ///
    /// Why it is the same sequence: along each side the values never
    /// increase after the first step (each step multiplies by a ratio
    /// `r_0 q^m < 1`), so the loop's "stop at the first value below the
    /// floor" keeps exactly the values at or above it, and
    /// [`fixed_steps`] bounds the steps that can reach it. Returns `None`
    /// when the grid is not uniform or needs more steps than
    /// [`FIXED_STEPS_MAX`] (then use [`visit_with`](Self::visit_with)).
    #[inline(always)]
    pub(crate) fn visit_fixed(&self, phi: f64, mut f: impl FnMut(usize, f64, bool)) -> Option<f64> {
        let g = self.grid?;
        if g.steps == 0 {
            return None;
        }
        let n = self.bank.len();
        // The index arithmetic of `visit_with::<false, _>`, unchanged.
        let offset = phi - g.c0;
        let offset = if (0.0..=TAU).contains(&offset) {
            offset
        } else {
            offset.rem_euclid(TAU)
        };
        let x = offset * g.inv_spacing;
        let mut i0 = x.round() as usize;
        let delta = (x - i0 as f64) * g.spacing;
        // (`offset ≤ 2π` gives `x ≤ n` up to rounding: one subtraction.)
        if i0 >= n {
            i0 -= n;
            if i0 >= n {
                i0 %= n;
            }
        }
        let hd = g.h * g.spacing;
        let up_ratio0 = exp_nonpos(hd * delta - 0.5 * hd * g.spacing);
        let down_ratio0 = exp_nonpos(-hd * delta - 0.5 * hd * g.spacing);
        let (mut up_value, mut up_ratio) = (1.0, up_ratio0);
        let (mut down_value, mut down_ratio) = (down_ratio0, down_ratio0 * g.q);
        let mut sum = 0.0;
        // `steps ≤ n − 1`: up indices stay below 2n, down ones above −n.
        for m in 0..g.steps {
            let up_i = if i0 + m >= n { i0 + m - n } else { i0 + m };
            // (As the loop's `< FLOOR` test: NaN stays live.)
            let live = up_value >= FLOOR || up_value.is_nan();
            f(up_i, up_value, live);
            sum += if live { up_value } else { 0.0 };
            up_value *= up_ratio;
            up_ratio *= g.q;
            let down_i = if i0 > m { i0 - 1 - m } else { i0 + n - 1 - m };
            let live = down_value >= FLOOR || down_value.is_nan();
            f(down_i, down_value, live);
            sum += if live { down_value } else { 0.0 };
            down_value *= down_ratio;
            down_ratio *= g.q;
        }
        let far = 2.0 * std::f64::consts::PI * g.h * (std::f64::consts::PI - delta.abs());
        if far < CUTOFF {
            let v = exp_nonpos(-far);
            f(i0, v, true);
            sum += v;
        }
        Some(sum)
    }

    /// [`visit_fixed`](Self::visit_fixed) at `P` phases in lockstep:
    /// `f(p, i, Ψ_i, live)` for phase `p`, each phase's calls in the
    /// order of its own visit, and each phase's sum. Every phase takes the
    /// operations of the one-phase visit, so the same bits; interleaved,
    /// their dependency chains (index, exponentials, recurrence) overlap,
    /// where two calls one after the other mostly ran one after the
    /// other.
    #[inline(always)]
    pub(crate) fn visit_fixed_n<const P: usize>(
        &self,
        phi: [f64; P],
        mut f: impl FnMut(usize, usize, f64, bool),
    ) -> Option<[f64; P]> {
        let g = self.grid?;
        if g.steps == 0 {
            return None;
        }
        let n = self.bank.len();
        let (mut i0, mut delta) = ([0usize; P], [0.0f64; P]);
        for p in 0..P {
            // The index arithmetic of `visit_with::<false, _>`, unchanged.
            let offset = phi[p] - g.c0;
            let offset = if (0.0..=TAU).contains(&offset) {
                offset
            } else {
                offset.rem_euclid(TAU)
            };
            let x = offset * g.inv_spacing;
            let mut i = x.round() as usize;
            delta[p] = (x - i as f64) * g.spacing;
            // (`offset ≤ 2π` gives `x ≤ n` up to rounding: one subtraction.)
            if i >= n {
                i -= n;
                if i >= n {
                    i %= n;
                }
            }
            i0[p] = i;
        }
        let hd = g.h * g.spacing;
        let (mut up_ratio, mut down_value) = ([0.0f64; P], [0.0f64; P]);
        // (Loops, not `array::map`, whose closure was left out of line.)
        for p in 0..P {
            up_ratio[p] = exp_nonpos(hd * delta[p] - 0.5 * hd * g.spacing);
            down_value[p] = exp_nonpos(-hd * delta[p] - 0.5 * hd * g.spacing);
        }
        let mut down_ratio = [0.0f64; P];
        for p in 0..P {
            down_ratio[p] = down_value[p] * g.q;
        }
        let mut up_value = [1.0f64; P];
        let mut sum = [0.0f64; P];
        // One phase's step `m`, with `p` a literal below, so that every
        // array index is a constant and the state stays in registers.
        macro_rules! step {
            ($p:literal, $m:ident) => {{
                // (`% P`: in range for the P = 1 copy too; a constant.)
                let (p, m) = ($p % P, $m);
                let i = i0[p];
                let up_i = if i + m >= n { i + m - n } else { i + m };
                // (As the loop's `< FLOOR` test: NaN stays live.)
                let live = up_value[p] >= FLOOR || up_value[p].is_nan();
                f(p, up_i, up_value[p], live);
                sum[p] += if live { up_value[p] } else { 0.0 };
                up_value[p] *= up_ratio[p];
                up_ratio[p] *= g.q;
                let down_i = if i > m { i - 1 - m } else { i + n - 1 - m };
                let live = down_value[p] >= FLOOR || down_value[p].is_nan();
                f(p, down_i, down_value[p], live);
                sum[p] += if live { down_value[p] } else { 0.0 };
                down_value[p] *= down_ratio[p];
                down_ratio[p] *= g.q;
            }};
        }
        // `steps ≤ n − 1`: up indices stay below 2n, down ones above −n.
        const { assert!(P == 1 || P == 2, "one or two phases") };
        for m in 0..g.steps {
            step!(0, m);
            if P == 2 {
                step!(1, m);
            }
        }
        for p in 0..P {
            let far = 2.0 * std::f64::consts::PI * g.h * (std::f64::consts::PI - delta[p].abs());
            if far < CUTOFF {
                let v = exp_nonpos(-far);
                f(p, i0[p], v, true);
                sum[p] += v;
            }
        }
        Some(sum)
    }
}

#[inline(never)]
#[cold]
fn unreachable_general() {
    debug_assert!(
        false,
        "KernelEval::visit needs a uniform grid; check is_uniform()"
    );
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
    fn fast_evaluation_matches_the_general_one() {
        for &(n, h) in &[
            (25, DEFAULT_WIDTH),
            (25, 4.0 * DEFAULT_WIDTH),
            (10, 1.0),
            (50, 400.0),
            (7, 0.3),
        ] {
            let bank = KernelBank::uniform(n, h).expect("valid bank");
            let fast = KernelEval::new(&bank);
            assert!(fast.grid.is_some());
            let (mut a, mut b) = (vec![0.0; n], vec![0.0; n]);
            let (mut ia, mut ib) = (vec![0; n], vec![0; n]);
            for step in 0..1000 {
                let phi = -7.0 + 14.0 * step as f64 / 1000.0;
                bank.normalized(phi, &mut a, &mut ia);
                fast.normalized(phi, &mut b, &mut ib);
                for (x, y) in a.iter().zip(&b) {
                    assert!((x - y).abs() < 1e-12, "n {n} h {h} phi {phi}: {x} vs {y}");
                }
            }
        }
        // The playback's form (branch-free exp, no division) too.
        for &(n, h) in &[(25, DEFAULT_WIDTH), (25, 4.0 * DEFAULT_WIDTH), (7, 0.3)] {
            let bank = KernelBank::uniform(n, h).expect("valid bank");
            let fast = KernelEval::new(&bank);
            let (mut a, mut b) = (vec![0.0; n], vec![0.0; n]);
            let mut ia = vec![0; n];
            for step in 0..1000 {
                let phi = -PI + TAU * step as f64 / 1000.0;
                bank.normalized(phi, &mut a, &mut ia);
                b.fill(0.0);
                let sum = fast.visit_with::<false, _>(phi, &mut b, |b, i, v| b[i] += v);
                for (x, y) in a.iter().zip(&b) {
                    let y = y / sum;
                    assert!((x - y).abs() < 1e-12, "n {n} h {h} phi {phi}: {x} vs {y}");
                }
            }
        }
        // A bank that is not a uniform grid takes the general path.
        let mut bank = KernelBank::uniform(10, 5.0).expect("valid bank");
        bank.widths[3] = 6.0;
        assert!(KernelEval::new(&bank).grid.is_none());
    }

    #[test]
    fn the_fixed_visit_emits_the_loops_sequence_bit_for_bit() {
        let mut served = 0;
        for &(n, h) in &[
            (25, DEFAULT_WIDTH),
            (25, 4.0 * DEFAULT_WIDTH),
            (25, 0.25 * DEFAULT_WIDTH),
            (10, 1.0),
            (50, 400.0),
            (7, 0.3),
            (100, DEFAULT_WIDTH),
            (3, 5000.0),
        ] {
            let fast = KernelEval::new(&KernelBank::uniform(n, h).expect("valid bank"));
            let steps = fast.grid.expect("uniform").steps;
            for step in 0..20_000 {
                // Dense over the circle, exact centres and midpoints
                // between them, outside (−π, π], and a NaN.
                let phi = match step {
                    0 => f64::NAN,
                    1..=200 => fast.bank.centers[step % n] + (step % 3) as f64 * PI / n as f64,
                    _ => -7.0 + 14.0 * step as f64 / 20_000.0,
                };
                let mut looped = Vec::new();
                let sum = fast.visit_with::<false, _>(phi, &mut looped, |l, i, v| l.push((i, v)));
                let mut fixed = Vec::new();
                let got = fast.visit_fixed(phi, |i, v, live| {
                    if live {
                        fixed.push((i, v));
                    }
                });
                let Some(got) = got else {
                    assert_eq!(steps, 0, "n {n} h {h}");
                    continue;
                };
                served += 1;
                // The two-phase visit, at this phase and one 0.01 rad on.
                let mut pair: [Vec<(usize, f64)>; 2] = [Vec::new(), Vec::new()];
                let sums = fast
                    .visit_fixed_n([phi, phi + 0.01], |p, i, v, live| {
                        if live {
                            pair[p].push((i, v));
                        }
                    })
                    .expect("served");
                let mut second = Vec::new();
                let sum2 = fast.visit_with::<false, _>(phi + 0.01, &mut second, |l, i, v| {
                    l.push((i, v));
                });
                if phi.is_nan() {
                    assert!(sums[0].is_nan() && sums[1].is_nan());
                } else {
                    assert_eq!(sums.map(f64::to_bits), [sum.to_bits(), sum2.to_bits()]);
                    for (got, want) in pair.iter().zip([&looped, &second]) {
                        assert_eq!(got.len(), want.len(), "phi {phi}");
                        for (a, b) in got.iter().zip(want) {
                            assert_eq!((a.0, a.1.to_bits()), (b.0, b.1.to_bits()), "phi {phi}");
                        }
                    }
                }
                if phi.is_nan() {
                    // (The loop emits every step of NaN; both sums are NaN.)
                    assert!(got.is_nan() && sum.is_nan());
                    continue;
                }
                assert_eq!(got.to_bits(), sum.to_bits(), "n {n} h {h} phi {phi}");
                assert_eq!(fixed.len(), looped.len(), "n {n} h {h} phi {phi}");
                for (a, b) in fixed.iter().zip(&looped) {
                    assert_eq!((a.0, a.1.to_bits()), (b.0, b.1.to_bits()), "phi {phi}");
                }
            }
        }
        assert!(served > 50_000, "{served}");
        // The default bank is served, in 8 steps per side.
        let default = KernelEval::new(&KernelBank::uniform(25, DEFAULT_WIDTH).expect("bank"));
        assert_eq!(default.grid.expect("uniform").steps, 8);
    }

    #[test]
    fn floor_is_exp_of_minus_cutoff() {
        assert_eq!(FLOOR, (-CUTOFF).exp());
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
