//! The forcing tabulated in the phase (issue 10, 2026-12-21 evening).
//!
//! # What is tabulated
//! For a fixed pattern the forcing of DOF `j` is
//! `f_j = z·A_j(φ) + √E0·B_j(φ)` with
//! `A_j(φ) = Σ_i w_z,ij Ψ̂_i(φ)` and `B_j(φ) = Σ_i w_b,ij Ψ̂_i(φ)`, where
//! `Ψ̂_i = Ψ_i / Σ_l Ψ_l` are the normalised kernels (eq 4): two smooth
//! 2π-periodic functions of the kernel phase alone, fixed once the weights
//! and the bank are. The table splits the circle into `M` equal intervals
//! and stores, per interval, the coefficients of one polynomial of degree
//! `d = TERMS − 1` in the interval's local variable `u ∈ [−1, 1]` for each
//! of `A_j`, `B_j` (interval-major, then the power of `u`, then the DOF:
//! a row of `stride` DOFs per coefficient, as the kernel-major weights).
//! An evaluation is one index computation, the powers `u^k` (shared by
//! every DOF) and, per DOF, `Σ_k (z u^k) a_jk + (√E0 u^k) b_jk` over
//! `TERMS` rows instead of ~16 kernels, by the same accumulation loop as
//! the kernel sum (no FMA, a fixed order: the AVX2 and portable builds
//! give the same bits).
//!
//! # How it is built
//! The forcing is linear in the weights, so the table is built from the
//! normalised kernels' own tables: on each interval each `Ψ̂_i` is
//! interpolated at the `TERMS` Chebyshev nodes (values from
//! [`KernelBank::normalized`], the general path with the library `exp`),
//! converted to powers of `u`, and the DOFs' coefficients are the
//! weighted sums `a_jk = Σ_i w_z,ij c_ik` (likewise `b`).
//!
//! # Accuracy (units: the forcing's, i.e. the DOF's unit per second; for
//! joint DOFs rad/s)
//! With `e_i(φ)` the interpolation error of `Ψ̂_i` and
//! `ε = max_φ Σ_i |e_i(φ)|` (a property of the bank and the table size
//! only), linearity gives for every DOF, phase and state
//!
//! `|f_j,table − f_j| ≤ ε·(|z|·max_i |w_z,ij| + √E0·max_i |w_b,ij|)`
//!
//! plus rounding: the coefficients' sums (`n` kernels) and the `TERMS`
//! term evaluation add a few ulp of the same weight scale (~3e-15 of it at
//! 25 kernels, measured).
//!
//! `ε` is measured at construction on every interval (on a bank exactly
//! on `KernelBank::uniform`'s grid, with `M` a multiple of `n`, on the
//! `M/n` intervals of one kernel spacing: the others repeat them with the
//! kernel indices shifted, and are built from them, which makes the build
//! ~25× cheaper). The interpolation error at Chebyshev nodes is
//! `Σ_{k≥T} c_k (T_k(u) − its alias)`, dominated by `c_T T_T(u)`, whose
//! modulus peaks at the `T + 1` extrema `u = cos(lπ/T)` of `T_T`, where it
//! is sampled (with the common factor `|T_T(u)|`, so is the sum over
//! kernels). The next terms are smaller by the Bernstein-ellipse ratio
//! `ρ`: the normalised kernels are analytic in a strip about half a
//! spacing wide in the complex phase (the denominator `Σ Ψ` has its
//! zeros near `Im φ = ±π/(hΔ)` between two kernels, `Δ = 2π/n`), which
//! for an interval of half-width `π/M` gives `ρ ≈ 2M/(hΔ) = 4πM/(n·hΔ²)`,
//! ≈ 60 at the default bank (`hΔ² = 1.64`) and `M = 200`. The sampled
//! maximum is then within a few percent of the true one (a dense sampling,
//! 200 points per interval, agreed to 1 % in a Python check; 64 points per
//! interval over all 200, to 5 % in the unit test, the rest being the
//! rounding floor of ~2e-15); the build accepts a
//! table only if the sampled `ε ≤ TABLE_TOL = 5e-14`, and the stated bound
//! is `BOUND = 1e-13` (`ε` ≤ `BOUND` with a factor 2 for sampling and
//! rounding), tested against the exact sum at random phases for several
//! banks.
//!
//! Why that is enough: a forcing error `δf` moves a DOF by at most
//! `δf/β` (its equation `ẏ = s(β(y_m − y) + f)` is a stable low-pass of
//! gain `1/β`). At the tick bench's 30-DOF pattern (largest `|w_z|` 38,
//! `|w_b|` 57, `E0 = 0.5`, so `|z| ≤ √(2E0) = 1` on the limit cycle,
//! `β = 3/s`) the bound is 7.8e-12 rad/s of forcing and 2.6e-12 rad of
//! position (the sampled `ε` of 4.1e-14 gives 1.1e-12 rad), against
//! issue 10's 1e-9 rad; the differences to the oracle of
//! `tests/trajectory.rs` stayed at their earlier sizes (1e-14 rad in the
//! ideal and 30-DOF scenarios; `BENCHMARKS.md`): rounding-sized errors of
//! both signs do not add up coherently.
//!
//! # Size
//! The interpolation error falls as `ρ^−T`, and `ρ` grows as
//! `M/(n·hΔ²)`, so the intervals per kernel spacing `q = M/n` start at
//! `⌈Q_PER_WIDTH · hΔ²⌉` (8 for the default bank) and grow by half until
//! the sampled `ε` passes. A bank that would need more than
//! [`MAX_INTERVALS`] intervals, or a table larger than [`MAX_BYTES`] (many
//! DOFs), is not tabulated: the forcing keeps the kernel sum. The default
//! bank's table is `200 × 8` rows of `stride` DOFs × 2 (`w_z`, `w_b`):
//! 100 KiB at 1 DOF (stride 4), 820 KiB at 30 (the kernel sum's weights
//! are 25 rows: 13 KiB at 30). A tick reads the 8 rows of its interval.

use std::f64::consts::{PI, TAU};

use crate::kernels::KernelBank;

/// Polynomial terms per interval (degree `TERMS − 1`).
pub(crate) const TERMS: usize = 8;

/// DOFs per block (the stride is a multiple of it).
const LANES: usize = super::LANES;

/// Largest sampled `ε = max_φ Σ_i |e_i(φ)|` a table is accepted with.
pub(crate) const TABLE_TOL: f64 = 5e-14;

/// The stated (and tested) bound on `ε`, relative to the weight scale
/// (see the module documentation).
#[cfg(test)]
pub(crate) const BOUND: f64 = 1e-13;

/// Starting intervals per kernel spacing per unit of `hΔ²`: at `TERMS = 8`
/// the default bank (`hΔ² = 1.637`) needs 8 (sampled `ε` 4.1e-14; 6
/// gives 4e-13).
const Q_PER_WIDTH: f64 = 4.8;

/// Most intervals a table may have.
pub(crate) const MAX_INTERVALS: usize = 4096;

/// Largest table (both coefficient arrays), bytes.
pub(crate) const MAX_BYTES: usize = 2 << 20;

/// A pattern's forcing as piecewise polynomials in the kernel phase.
#[derive(Clone)]
pub(crate) struct Table {
    /// Number of intervals `M`.
    intervals: usize,
    /// `M/2π`, intervals per rad.
    scale: f64,
    /// DOFs per row (the padded DOF count).
    stride: usize,
    /// `A_j`'s coefficients: `a[(m·TERMS + k)·stride + j]`.
    a: Vec<f64>,
    /// `B_j`'s coefficients, the same layout.
    b: Vec<f64>,
    /// The sampled `ε` of the bank's table.
    epsilon: f64,
}

impl std::fmt::Debug for Table {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Table")
            .field("intervals", &self.intervals)
            .field("stride", &self.stride)
            .field("epsilon", &self.epsilon)
            .finish_non_exhaustive()
    }
}

/// The start of the table's first interval: phase `−π` (rad).
const ORIGIN: f64 = -PI;

impl Table {
    /// The table of the forcing with kernel-major weights `wz`, `wb`
    /// (`[i·stride + j]`) on `bank`, or `None` when the bank needs more
    /// than [`MAX_INTERVALS`] intervals or [`MAX_BYTES`] (see the module
    /// documentation).
    pub(crate) fn build(bank: &KernelBank, wz: &[f64], wb: &[f64], stride: usize) -> Option<Self> {
        let n = bank.len();
        let spacing = TAU / n as f64;
        let h = bank.widths.iter().fold(0.0f64, |a, &b| a.max(b));
        let width = h * spacing * spacing;
        let start = (Q_PER_WIDTH * width).ceil();
        // (Also rejects a NaN start.)
        if start.is_nan() || start > MAX_INTERVALS as f64 {
            return None;
        }
        let mut q = (start as usize).max(1);
        loop {
            let intervals = q.checked_mul(n)?;
            let bytes = intervals * TERMS * stride * 2 * std::mem::size_of::<f64>();
            if intervals > MAX_INTERVALS || bytes > MAX_BYTES {
                return None;
            }
            let table = Self::fit(bank, wz, wb, stride, intervals);
            if table.epsilon <= TABLE_TOL {
                return Some(table);
            }
            q += q.div_ceil(2);
        }
    }

    /// The sampled `ε` (see the module documentation).
    #[cfg(test)]
    pub(crate) fn epsilon(&self) -> f64 {
        self.epsilon
    }

    /// Number of intervals.
    #[cfg(test)]
    pub(crate) fn intervals(&self) -> usize {
        self.intervals
    }

    /// The table with `intervals` intervals, whatever its `ε` (measured
    /// into `epsilon`).
    pub(crate) fn fit(
        bank: &KernelBank,
        wz: &[f64],
        wb: &[f64],
        stride: usize,
        intervals: usize,
    ) -> Self {
        let n = bank.len();
        let width = TAU / intervals as f64;
        let rows = intervals * TERMS * stride;
        let (mut a, mut b) = (vec![0.0; rows], vec![0.0; rows]);
        // Chebyshev nodes and the extrema of T_TERMS on [−1, 1].
        let nodes: [f64; TERMS] =
            std::array::from_fn(|l| ((l as f64 + 0.5) * PI / TERMS as f64).cos());
        let extrema: [f64; TERMS + 1] =
            std::array::from_fn(|l| (l as f64 * PI / TERMS as f64).cos());
        let monomial = chebyshev_monomials();
        // (Scratch: the normalised kernels at each node, their
        // coefficients in powers of u per kernel.)
        let mut values = vec![[0.0f64; TERMS]; n];
        let (mut psi, mut active) = (vec![0.0; n], vec![0; n]);
        let at = |m: usize, u: f64| ORIGIN + (m as f64 + 0.5 * (1.0 + u)) * width;
        // A bank exactly on `KernelBank::uniform`'s grid (centres
        // `−π + 2πi/n`, equal widths) with `M = q·n` repeats every `q`
        // intervals with the kernel indices shifted by one (`Ψ̂_i(φ + Δ) =
        // Ψ̂_{i−1}(φ)`): the kernels are fitted and checked on the first
        // `q` intervals only (the table test checks every interval
        // against the exact sum). Other banks: every interval.
        let grid = bank.widths.iter().all(|&h| h == bank.widths[0])
            && bank
                .centers
                .iter()
                .enumerate()
                .all(|(i, &c)| c == -PI + TAU * i as f64 / n as f64);
        let period = if grid && intervals.is_multiple_of(n) {
            intervals / n
        } else {
            intervals
        };
        let mut fitted = vec![vec![[0.0f64; TERMS]; n]; period];
        let mut epsilon = 0.0f64;
        for (m, coeffs) in fitted.iter_mut().enumerate() {
            for (l, &u) in nodes.iter().enumerate() {
                psi.fill(0.0);
                bank.normalized(at(m, u), &mut psi, &mut active);
                for (v, &p) in values.iter_mut().zip(&psi) {
                    v[l] = p;
                }
            }
            for (c, v) in coeffs.iter_mut().zip(&values) {
                *c = to_powers(v, &monomial);
            }
            // The sampled ε of this interval.
            for &u in &extrema {
                psi.fill(0.0);
                bank.normalized(at(m, u), &mut psi, &mut active);
                let p = powers(u);
                let mut sum = 0.0;
                for (c, &exact) in coeffs.iter().zip(&psi) {
                    let mut v = 0.0;
                    for k in 0..TERMS {
                        v += c[k] * p[k];
                    }
                    sum += (v - exact).abs();
                }
                // (NaN-safe: a NaN sum counts as failing.)
                epsilon = if sum.is_nan() {
                    f64::INFINITY
                } else {
                    epsilon.max(sum)
                };
            }
        }
        for m in 0..intervals {
            // Interval `m = r + s·period` is interval `r` with kernel `i`
            // there playing kernel `i + s` here (`s = 0` without the grid).
            let (r, shift) = (m % period, m / period);
            // The DOFs' coefficients, kernel by kernel in index order.
            let base = m * TERMS * stride;
            for (i, c) in fitted[r].iter().enumerate() {
                if c.iter().all(|&x| x == 0.0) {
                    continue;
                }
                let w = (i + shift) % n;
                let (wz, wb) = (
                    &wz[w * stride..(w + 1) * stride],
                    &wb[w * stride..(w + 1) * stride],
                );
                for (k, &ck) in c.iter().enumerate() {
                    let row = base + k * stride;
                    let (ra, rb) = (&mut a[row..row + stride], &mut b[row..row + stride]);
                    for j in 0..stride {
                        ra[j] += wz[j] * ck;
                        rb[j] += wb[j] * ck;
                    }
                }
            }
        }
        Self {
            intervals,
            scale: intervals as f64 / TAU,
            stride,
            a,
            b,
            epsilon,
        }
    }

    /// The interval of kernel phase `phi` (rad, any value; NaN gives
    /// interval 0 and a NaN `u`) and the local variable `u ∈ [−1, 1]`.
    #[inline(always)]
    fn locate(&self, phi: f64) -> (usize, f64) {
        // φ from atan2 lies in (−π, π], so the offset is in (0, 2π]
        // already; rem_euclid (an fmod) only for other inputs.
        let offset = phi - ORIGIN;
        let offset = if (0.0..=TAU).contains(&offset) {
            offset
        } else {
            offset.rem_euclid(TAU)
        };
        let x = offset * self.scale;
        // (`x ≤ M` up to rounding; the last interval takes `x = M`.)
        let m = (x as usize).min(self.intervals - 1);
        (m, 2.0 * (x - m as f64) - 1.0)
    }

    /// `f_j = z·A_j(φ) + √E0·B_j(φ)` of every DOF into `out` (length
    /// `stride`): per DOF `acc += (z u^k)·a_jk + (√E0 u^k)·b_jk` for
    /// `k = 0, 1, …` (the kernel sum's operation per term), by
    /// `super::accumulate` in blocks of `WIDE` DOFs, or for one block of 4
    /// DOFs (1–4 DOFs) by a loop over the terms with the block's
    /// coefficients in registers (measured 129 → 113 ns a tick at 1 DOF;
    /// at 30 DOFs the wide accumulate's eight independent chains were the
    /// faster: 216 against 244 ns for a 16-wide form of this loop). The
    /// same operations per DOF either way, so the same bits.
    #[inline(always)]
    pub(crate) fn eval<const WIDE: usize>(&self, phi: f64, z: f64, sqrt_e0: f64, out: &mut [f64]) {
        let (m, u) = self.locate(phi);
        self.eval_located::<WIDE>(m, u, z, sqrt_e0, out);
    }

    /// [`eval`](Self::eval) in interval `m` at local variable `u`.
    #[inline(always)]
    fn eval_located<const WIDE: usize>(
        &self,
        m: usize,
        u: f64,
        z: f64,
        sqrt_e0: f64,
        out: &mut [f64],
    ) {
        let p = powers(u);
        let pz: [f64; TERMS] = std::array::from_fn(|k| z * p[k]);
        let pb: [f64; TERMS] = std::array::from_fn(|k| sqrt_e0 * p[k]);
        let rows = m * TERMS * self.stride..(m + 1) * TERMS * self.stride;
        let (Some(a), Some(b)) = (self.a.get(rows.clone()), self.b.get(rows)) else {
            return;
        };
        if let (Ok(a), Ok(b), Ok(out)) = (
            <&[f64; TERMS * LANES]>::try_from(a),
            <&[f64; TERMS * LANES]>::try_from(b),
            <&mut [f64; LANES]>::try_from(&mut *out),
        ) {
            let mut acc = [0.0f64; LANES];
            for k in 0..TERMS {
                for l in 0..LANES {
                    acc[l] += pz[k] * a[k * LANES + l] + pb[k] * b[k * LANES + l];
                }
            }
            *out = acc;
            return;
        }
        let index: [usize; TERMS] = std::array::from_fn(|k| k * self.stride);
        super::accumulate::<WIDE>(&index, &pz, &pb, a, b, 1.0, out);
    }
}

impl Table {
    /// [`eval`](Self::eval) at two states `(φ, z)` into `outs`, the same
    /// bits as two calls. When both phases fall in one interval (a tick's
    /// middle and end, ~0.5 ms apart, mostly do: an interval spans ~5
    /// ticks of 1 ms at 1 Hz), one pass loads each coefficient once for
    /// both sums (30 DOFs: 219 → 191 ns a tick, ideal; the policy takes
    /// two evaluations at one block of DOFs, see `Forcing::eval_pair`).
    #[inline(always)]
    pub(crate) fn eval_pair<const WIDE: usize>(
        &self,
        states: [(f64, f64); 2],
        sqrt_e0: f64,
        outs: [&mut [f64]; 2],
    ) {
        let [out_a, out_b] = outs;
        let (ma, ua) = self.locate(states[0].0);
        let (mb, ub) = self.locate(states[1].0);
        if ma != mb {
            self.eval_located::<WIDE>(ma, ua, states[0].1, sqrt_e0, out_a);
            self.eval_located::<WIDE>(mb, ub, states[1].1, sqrt_e0, out_b);
            return;
        }
        let (pa, pb) = (powers(ua), powers(ub));
        let terms = |p: &[f64; TERMS], z: f64| -> [[f64; TERMS]; 2] {
            [
                std::array::from_fn(|k| z * p[k]),
                std::array::from_fn(|k| sqrt_e0 * p[k]),
            ]
        };
        let (ta, tb) = (terms(&pa, states[0].1), terms(&pb, states[1].1));
        let rows = ma * TERMS * self.stride..(ma + 1) * TERMS * self.stride;
        let (Some(a), Some(b)) = (self.a.get(rows.clone()), self.b.get(rows)) else {
            return;
        };
        let n = out_a.len().min(out_b.len()).min(self.stride);
        let mut j = 0;
        while j + 16 <= n {
            pair_block::<16>(a, b, self.stride, j, [&ta, &tb], [&mut *out_a, &mut *out_b]);
            j += 16;
        }
        while j + LANES <= n {
            pair_block::<LANES>(a, b, self.stride, j, [&ta, &tb], [&mut *out_a, &mut *out_b]);
            j += LANES;
        }
    }
}

/// DOFs `j..j+B` of both sums of [`Table::eval_pair`] from one interval's
/// rows `a`, `b` (`TERMS` rows of `stride`), with `terms[p] = [z u^k,
/// √E0 u^k]` of state `p`: per DOF and state `acc += (z u^k)·a_jk +
/// (√E0 u^k)·b_jk`, terms in order (as `super::accumulate_block`).
// (`k` indexes the rows and both states' terms alike.)
#[allow(clippy::needless_range_loop)]
#[inline(always)]
fn pair_block<const B: usize>(
    a: &[f64],
    b: &[f64],
    stride: usize,
    j: usize,
    terms: [&[[f64; TERMS]; 2]; 2],
    outs: [&mut [f64]; 2],
) {
    let mut acc = [[0.0f64; B]; 2];
    for k in 0..TERMS {
        let start = k * stride + j;
        let (Some(x), Some(y)) = (a.get(start..start + B), b.get(start..start + B)) else {
            continue;
        };
        for p in 0..2 {
            let (pz, pb) = (terms[p][0][k], terms[p][1][k]);
            for l in 0..B {
                acc[p][l] += pz * x[l] + pb * y[l];
            }
        }
    }
    for (out, acc) in outs.into_iter().zip(acc) {
        if let Some(o) = out.get_mut(j..j + B) {
            o.copy_from_slice(&acc);
        }
    }
}

/// `u^k` for `k < TERMS`, each as `u^⌊k/2⌋ · u^⌈k/2⌉` (a fixed order: a
/// chain of ⌈log2 TERMS⌉ products instead of `TERMS − 1`).
#[inline(always)]
fn powers(u: f64) -> [f64; TERMS] {
    let mut p = [1.0f64; TERMS];
    if TERMS > 1 {
        p[1] = u;
    }
    for k in 2..TERMS {
        p[k] = p[k / 2] * p[k - k / 2];
    }
    p
}

/// The coefficients of `T_k(u)` in powers of `u`, `k < TERMS` (integers,
/// exact in f64).
fn chebyshev_monomials() -> [[f64; TERMS]; TERMS] {
    let mut t = [[0.0f64; TERMS]; TERMS];
    t[0][0] = 1.0;
    if TERMS > 1 {
        t[1][1] = 1.0;
    }
    for k in 2..TERMS {
        for p in 0..TERMS {
            let up = if p > 0 { 2.0 * t[k - 1][p - 1] } else { 0.0 };
            t[k][p] = up - t[k - 2][p];
        }
    }
    t
}

/// The interpolating polynomial through `values` at the Chebyshev
/// nodes `cos((l + 1/2)π/T)`, in powers of `u`: its Chebyshev
/// coefficients by the discrete cosine sums, then each `T_k` (`t[k]`)
/// expanded.
fn to_powers(values: &[f64; TERMS], t: &[[f64; TERMS]; TERMS]) -> [f64; TERMS] {
    let mut out = [0.0f64; TERMS];
    for (k, tk) in t.iter().enumerate() {
        let mut c = 0.0;
        for (l, &v) in values.iter().enumerate() {
            // T_k(x_l) = cos(k (l + 1/2) π / T).
            c += v * ((k as f64) * (l as f64 + 0.5) * PI / TERMS as f64).cos();
        }
        c *= 2.0 / TERMS as f64;
        if k == 0 {
            c *= 0.5;
        }
        for (o, &tkp) in out.iter_mut().zip(tk) {
            *o += c * tkp;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::DEFAULT_WIDTH;

    /// Deterministic pseudo-random numbers in `[0, 1)` (a 64-bit LCG).
    struct Lcg(u64);
    impl Lcg {
        fn next(&mut self) -> f64 {
            self.0 = self
                .0
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            (self.0 >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    /// Kernel-major weights for `dofs` DOFs (padded to `stride`) of
    /// magnitude up to `scale`, alternating in sign from kernel to kernel
    /// as ill-conditioned fits do.
    fn weights(n: usize, dofs: usize, stride: usize, scale: f64, rng: &mut Lcg) -> [Vec<f64>; 2] {
        [0, 1].map(|_| {
            let mut w = vec![0.0; n * stride];
            for i in 0..n {
                for j in 0..dofs {
                    let sign = if (i + j) % 2 == 0 { 1.0 } else { -1.0 };
                    w[i * stride + j] = sign * scale * (0.2 + 0.8 * rng.next());
                }
            }
            w
        })
    }

    /// The exact forcing (the general path: library `exp`, no table) of
    /// every DOF.
    fn exact(
        bank: &KernelBank,
        w: &[Vec<f64>; 2],
        stride: usize,
        phi: f64,
        z: f64,
        s: f64,
    ) -> Vec<f64> {
        let n = bank.len();
        let (mut psi, mut active) = (vec![0.0; n], vec![0; n]);
        bank.normalized(phi, &mut psi, &mut active);
        (0..stride)
            .map(|j| {
                (0..n)
                    .map(|i| psi[i] * (z * w[0][i * stride + j] + s * w[1][i * stride + j]))
                    .sum()
            })
            .collect()
    }

    /// The worst `|table − exact| / (|z| max|w_z| + √E0 max|w_b|)` over
    /// DOFs at `samples` random phases (and the interval edges), states
    /// and energies.
    fn worst_relative(
        bank: &KernelBank,
        table: &Table,
        w: &[Vec<f64>; 2],
        dofs: usize,
        samples: usize,
        rng: &mut Lcg,
    ) -> f64 {
        let (n, stride) = (bank.len(), table.stride);
        let scale: Vec<[f64; 2]> = (0..dofs)
            .map(|j| {
                [0, 1].map(|c| {
                    (0..n)
                        .map(|i| w[c][i * stride + j].abs())
                        .fold(0.0, f64::max)
                })
            })
            .collect();
        let mut out = vec![0.0; stride];
        let mut worst = 0.0f64;
        for step in 0..samples {
            let phi = if step < table.intervals {
                // Every interval's start.
                ORIGIN + TAU * step as f64 / table.intervals as f64
            } else {
                -7.0 + 14.0 * rng.next()
            };
            let z = 8.0 * (rng.next() - 0.5);
            let s = 0.1 + 2.0 * rng.next();
            table.eval::<16>(phi, z, s, &mut out);
            let want = exact(bank, w, stride, phi, z, s);
            for j in 0..dofs {
                let bound = z.abs() * scale[j][0] + s * scale[j][1];
                worst = worst.max((out[j] - want[j]).abs() / bound);
            }
            for &o in &out[dofs..] {
                assert_eq!(o, 0.0, "padding stays zero");
            }
        }
        worst
    }

    #[test]
    fn tables_are_within_their_bound_of_the_exact_sum() {
        let mut rng = Lcg(7);
        let mut nonuniform = KernelBank::uniform(25, DEFAULT_WIDTH).expect("bank");
        nonuniform.centers[3] += 0.05;
        nonuniform.centers[17] -= 0.03;
        nonuniform.widths[9] *= 1.5;
        let banks = [
            (KernelBank::uniform(25, DEFAULT_WIDTH).expect("bank"), 200),
            (
                KernelBank::uniform(25, 0.25 * DEFAULT_WIDTH).expect("bank"),
                0,
            ),
            (
                KernelBank::uniform(25, 2.0 * DEFAULT_WIDTH).expect("bank"),
                0,
            ),
            (KernelBank::uniform(10, 1.0).expect("bank"), 0),
            (KernelBank::uniform(7, 0.3).expect("bank"), 0),
            (KernelBank::uniform(50, DEFAULT_WIDTH).expect("bank"), 0),
            (nonuniform, 0),
        ];
        for (bank, intervals) in &banks {
            for (dofs, stride) in [(1, 4), (30, 32)] {
                let w = weights(bank.len(), dofs, stride, 40.0, &mut rng);
                let table = Table::build(bank, &w[0], &w[1], stride).expect("tabulated");
                if *intervals > 0 {
                    assert_eq!(table.intervals(), *intervals);
                }
                assert!(table.epsilon() <= TABLE_TOL);
                let worst = worst_relative(bank, &table, &w, dofs, 20_000, &mut rng);
                println!(
                    "{} kernels, h {:.2}: {} intervals, ε {:.2e}, worst {worst:.2e}",
                    bank.len(),
                    bank.widths[0],
                    table.intervals(),
                    table.epsilon()
                );
                assert!(worst <= BOUND, "{worst:e}");
            }
        }
    }

    /// A table one size too coarse fails the build's check and the
    /// bound, and the check's sampling at the extrema finds the maximum
    /// that a dense sampling finds.
    #[test]
    fn a_coarse_table_is_caught_and_the_sampling_finds_the_maximum() {
        let mut rng = Lcg(11);
        let bank = KernelBank::uniform(25, DEFAULT_WIDTH).expect("bank");
        let w = weights(25, 3, 4, 40.0, &mut rng);
        for intervals in [100, 150, 200] {
            let table = Table::fit(&bank, &w[0], &w[1], 4, intervals);
            // Dense: 64 points per interval, on the kernels themselves.
            let mut dense = 0.0f64;
            let (mut psi, mut active) = (vec![0.0; 25], vec![0; 25]);
            let single: Vec<[Vec<f64>; 2]> = (0..25)
                .map(|i| {
                    let mut e = vec![0.0; 25 * 4];
                    e[i * 4] = 1.0;
                    [e, vec![0.0; 25 * 4]]
                })
                .collect();
            let kernels: Vec<Table> = single
                .iter()
                .map(|w| Table::fit(&bank, &w[0], &w[1], 4, intervals))
                .collect();
            let mut out = vec![0.0; 4];
            for step in 0..64 * intervals {
                let phi = ORIGIN + TAU * (step as f64 + 0.5) / (64 * intervals) as f64;
                bank.normalized(phi, &mut psi, &mut active);
                let mut sum = 0.0;
                for (i, t) in kernels.iter().enumerate() {
                    t.eval::<16>(phi, 1.0, 0.0, &mut out);
                    sum += (out[0] - psi[i]).abs();
                }
                dense = dense.max(sum);
            }
            println!(
                "{intervals} intervals: ε sampled {:.3e}, dense {dense:.3e}",
                table.epsilon
            );
            assert!(table.epsilon >= 0.9 * dense, "{} vs {dense}", table.epsilon);
            assert!(
                table.epsilon <= 1.1 * dense + 1e-15,
                "{} vs {dense}",
                table.epsilon
            );
            if intervals < 200 {
                assert!(table.epsilon > TABLE_TOL);
                let worst = worst_relative(&bank, &table, &w, 3, 20_000, &mut rng);
                assert!(worst > BOUND, "{worst:e}");
            }
        }
    }

    #[test]
    fn banks_too_narrow_for_a_table_keep_the_kernel_sum() {
        let mut rng = Lcg(3);
        for (n, h) in [(3, 5000.0), (25, 40.0 * DEFAULT_WIDTH), (1000, 1e6)] {
            let bank = KernelBank::uniform(n, h).expect("bank");
            let w = weights(n, 1, 4, 1.0, &mut rng);
            assert!(Table::build(&bank, &w[0], &w[1], 4).is_none(), "{n} {h}");
        }
        // Too many DOFs for the size cap at the default bank.
        let bank = KernelBank::uniform(25, DEFAULT_WIDTH).expect("bank");
        let stride = 96;
        let w = weights(25, stride, stride, 1.0, &mut rng);
        assert!(Table::build(&bank, &w[0], &w[1], stride).is_none());
    }

    /// One block of DOFs takes its own loop over the terms; the same
    /// operations as the wide accumulate, so the same bits.
    #[test]
    fn the_one_block_loop_is_the_accumulate_bit_for_bit() {
        let mut rng = Lcg(9);
        let bank = KernelBank::uniform(25, DEFAULT_WIDTH).expect("bank");
        let w = weights(25, 3, 4, 40.0, &mut rng);
        let table = Table::build(&bank, &w[0], &w[1], 4).expect("table");
        let (mut a, mut b) = (vec![0.0; 4], vec![0.0; 4]);
        for _ in 0..5000 {
            let (phi, z, s) = (-7.0 + 14.0 * rng.next(), rng.next() - 0.5, rng.next());
            table.eval::<16>(phi, z, s, &mut a);
            let (m, u) = table.locate(phi);
            let p = powers(u);
            let index: [usize; TERMS] = std::array::from_fn(|k| k * 4);
            let pz: [f64; TERMS] = std::array::from_fn(|k| z * p[k]);
            let pb: [f64; TERMS] = std::array::from_fn(|k| s * p[k]);
            let rows = m * TERMS * 4..(m + 1) * TERMS * 4;
            let (ra, rb) = (&table.a[rows.clone()], &table.b[rows]);
            super::super::accumulate::<16>(&index, &pz, &pb, ra, rb, 1.0, &mut b);
            assert!(a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()));
        }
    }

    /// The fused pair gives the bits of two evaluations (portable and
    /// AVX2), for phases in one interval and in two.
    #[test]
    fn a_table_pair_is_two_evaluations_bit_for_bit() {
        let mut rng = Lcg(13);
        let bank = KernelBank::uniform(25, DEFAULT_WIDTH).expect("bank");
        for stride in [4, 8, 32, 36] {
            let w = weights(25, stride, stride, 40.0, &mut rng);
            let table = Table::build(&bank, &w[0], &w[1], stride).expect("table");
            let mut v = [0, 1, 2, 3].map(|_| vec![0.0; stride]);
            let (mut same, mut apart) = (0, 0);
            for _ in 0..4000 {
                let phi = -7.0 + 14.0 * rng.next();
                // (Within 0.004 rad: mostly the same interval of 0.031.)
                let a = (phi, rng.next() - 0.5);
                let b = (phi + 0.004 * rng.next(), rng.next() - 0.5);
                if table.locate(a.0).0 == table.locate(b.0).0 {
                    same += 1;
                } else {
                    apart += 1;
                }
                for avx2 in [false, true] {
                    let [pa, pb, ea, eb] = &mut v;
                    if avx2 {
                        if !super::super::has_avx2() {
                            continue;
                        }
                        #[allow(unsafe_code)]
                        // SAFETY: AVX2 was detected above.
                        unsafe {
                            super::super::table_pair_avx2(&table, [a, b], 0.9, [pa, pb])
                        };
                    } else {
                        table.eval_pair::<16>([a, b], 0.9, [pa, pb]);
                    }
                    table.eval::<16>(a.0, a.1, 0.9, ea);
                    table.eval::<16>(b.0, b.1, 0.9, eb);
                    for (x, y) in pa.iter().zip(&*ea).chain(pb.iter().zip(&*eb)) {
                        assert_eq!(x.to_bits(), y.to_bits(), "stride {stride}");
                    }
                }
            }
            assert!(same > 1000 && apart > 100, "{same} {apart}");
        }
    }

    #[test]
    fn the_avx2_and_portable_tables_agree_bit_for_bit() {
        if !super::super::has_avx2() {
            println!("skipped: no AVX2 on this host");
            return;
        }
        let mut rng = Lcg(5);
        let bank = KernelBank::uniform(25, DEFAULT_WIDTH).expect("bank");
        for stride in [4, 32] {
            let w = weights(25, stride, stride, 40.0, &mut rng);
            let table = Table::build(&bank, &w[0], &w[1], stride).expect("table");
            let again = Table::build(&bank, &w[0], &w[1], stride).expect("table");
            assert!(
                table
                    .a
                    .iter()
                    .zip(&again.a)
                    .all(|(x, y)| x.to_bits() == y.to_bits())
            );
            let (mut a, mut b) = (vec![0.0; stride], vec![0.0; stride]);
            for step in 0..5000 {
                let phi = if step == 0 {
                    f64::NAN
                } else {
                    -7.0 + 14.0 * rng.next()
                };
                table.eval::<16>(phi, 0.7, 0.9, &mut a);
                #[allow(unsafe_code)]
                // SAFETY: AVX2 was detected above.
                unsafe {
                    super::super::table_avx2(&table, phi, 0.7, 0.9, &mut b)
                };
                for (x, y) in a.iter().zip(&b) {
                    assert_eq!(x.to_bits(), y.to_bits());
                }
            }
        }
    }
}
