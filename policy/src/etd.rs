//! The exponential integrator of each DOF's transformation system.
//!
//! Over one tick of length `h`, a DOF obeys the linear equation
//! `ẏ = −λ y + g(t)` with `λ = sβ + α_y` constant and `g` (drive and
//! forcing) known at the start, middle and end of the tick. Integrating the
//! stiff part exactly and `g` as the quadratic through those three points
//! gives `y(h) = e^{−λh} y(0) + w0 g(0) + wm g(h/2) + w1 g(h)`, with weights
//! from the `φ` functions of exponential integrators. It reduces to
//! Simpson's rule when `λh → 0` and stays accurate when `λh` is large.

use crate::fastmath::{
    EXP2_SHORT_MAX, PHI_SERIES_MAX, PHI3_LOCAL4_MAX, PHI3_LOCAL6_MAX, Phi3Local, ScaledExp2,
    phi123, scaled_exp2, scaled_exp2_short,
};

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
    /// of `λ`; [`dof_weights`] is the per-DOF fast one.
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
    /// `log₂` of the oscillator's slow-down, clamped to
    /// [`EXP2_MIN`](crate::fastmath::EXP2_MIN) (≤ 0; NaN stays NaN).
    pub(crate) log2_slowdown: f64,
    /// The tempo factor `s`.
    pub(crate) s: f64,
    /// `β`, 1/s.
    pub(crate) beta: f64,
    /// `α_y`, 1/s.
    pub(crate) alpha_y: f64,
    /// Tick length, seconds.
    pub(crate) h: f64,
}

/// The constants of [`step_shared`] for one `(s, β, α_y, h)`, computed
/// when one of them changes (not per tick).
///
/// Every DOF's `λ_j h = (s_j β + α_y) h` with `s_j = s·slowdown^(1−share)
/// ∈ (0, s]` lies in `[α_y h, α_y h + sβh]`, whatever the errors: so the
/// weights' `φ3(−λ_j h)` can come from its Taylor polynomial about the
/// centre `x_c = α_y h + sβh/2` of that interval, of degree 4 or 6 by its
/// half-width `ρ = sβh/2` ([`Phi3Local`]: truncation ≤ 2e-18, a tenth of
/// an ulp) instead of the degree-13 series about 0. At the defaults
/// (`β = 3`/s, 1 kHz) `ρ = 0.0015`: degree 4.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct SharedConsts {
    /// `(s, β, α_y, h)` these are for.
    key: (f64, f64, f64, f64),
    /// `x_c`, the interval's centre (dimensionless).
    xc: f64,
    /// 4 or 6 (the degree of [`Phi3Local`]) or 0 (`ρ` too large:
    /// [`phi123`]).
    degree: usize,
    phi: Phi3Local,
    /// `s·2^y`'s coefficients.
    exp2: ScaledExp2,
}

impl SharedConsts {
    pub(crate) fn new(s: f64, beta: f64, alpha_y: f64, h: f64) -> Self {
        let (a, b) = (alpha_y * h, s * beta * h);
        let xc = a + 0.5 * b;
        // (A margin for `s_j`, a few ulp above `s` at most.)
        let rho = 0.5 * b * (1.0 + 1e-12);
        let degree = if xc.is_nan() || xc >= PHI_SERIES_MAX {
            0
        } else if rho <= PHI3_LOCAL4_MAX {
            4
        } else if rho <= PHI3_LOCAL6_MAX {
            6
        } else {
            0
        };
        Self {
            key: (s, beta, alpha_y, h),
            xc,
            degree,
            phi: Phi3Local::new(xc.clamp(0.0, PHI_SERIES_MAX)),
            exp2: ScaledExp2::new(s),
        }
    }

    /// True when these are for `(s, β, α_y, h)`.
    pub(crate) fn is_for(&self, s: f64, beta: f64, alpha_y: f64, h: f64) -> bool {
        self.key == (s, beta, alpha_y, h)
    }
}

/// Per-DOF values of the shared-slow-down step that do not depend on the
/// tick's forcing: computed by [`shared_weights`] before the oscillator's
/// step and the forcing are (they need only the positions, measurements
/// and `Σe²` at the tick's start), used by [`shared_update`] after.
/// Sized once (no allocation per tick).
#[derive(Debug, Clone)]
pub(crate) struct SharedScratch {
    /// `s_j` (dimensionless).
    sj: Vec<f64>,
    /// `λ_j = s_j β + α_y`, 1/s.
    lj: Vec<f64>,
    /// `e^{−λ_j h}`.
    decay: Vec<f64>,
    /// The weights of `g(0)`, `g(h/2)`, `g(h)`, seconds.
    w0: Vec<f64>,
    wm: Vec<f64>,
    w1: Vec<f64>,
    /// `s_j β y_m + α_y ỹ`, the drive without the forcing, unit/s.
    drive: Vec<f64>,
}

impl SharedScratch {
    pub(crate) fn new(n: usize) -> Self {
        let v = || vec![0.0; n];
        Self {
            sj: v(),
            lj: v(),
            decay: v(),
            w0: v(),
            wm: v(),
            w1: v(),
            drive: v(),
        }
    }
}

/// The monomorphised loop `$f::<SHORT, D>` for a tick's exp form
/// (`short`) and `φ3` expansion degree (4, 6, or 0 for the series), as a
/// `$block` function pointer: one loop per combination, chosen per tick.
macro_rules! pick {
    ($f:ident as $block:ty, $short:expr, $degree:expr) => {
        match ($short, $degree) {
            (true, 4) => $f::<true, 4> as $block,
            (true, 6) => $f::<true, 6>,
            (true, _) => $f::<true, 0>,
            (false, 4) => $f::<false, 4>,
            (false, 6) => $f::<false, 6>,
            (false, _) => $f::<false, 0>,
        }
    };
}

/// The first half of the step when each DOF takes its own share of the
/// perturbation slow-down: DOF `j` with error `e_j = ỹ_j − y_j` takes
/// `s_j = s · slowdown^(1 − e_j²/Σe²)`, `λ_j = s_j β + α_y` and the
/// weights of [`EtdWeights::new`] for `(λ_j, h)`, into `w` (all DOFs of
/// all members at once). [`shared_update`] then advances `y_j`, `ẏ_j`
/// once the forcing is known. Split so that this part, which needs only
/// the tick's start, runs while the oscillator's latency-bound RK4 does
/// (the tick calls it right after the RK4): the same operations, so the
/// same bits as one loop.
///
/// The same result as `EtdWeights::new` per DOF to a few ulp, without a
/// library call, branch or division per DOF, so the loop runs 4-wide
/// with AVX2: `s_j = s·2^{(1−share) log₂ slowdown}` by a branch-free
/// `2^y` ([`scaled_exp2`]; by its short Taylor polynomial
/// [`scaled_exp2_short`] when `|log₂ slowdown| ≤` [`EXP2_SHORT_MAX`], the
/// small errors of real tracking), and `φ3(−λ_j h)` by the short
/// expansion of [`SharedConsts`] (or [`phi123`]), then `φ2`, `φ1` and
/// `e^{−λ_j h}` by the recurrence `φ_k(z) = 1/k! + z φ_{k+1}(z)`.
/// Requires `(s β + α_y) h < 0.5`, which bounds every `λ_j h` since
/// `s_j ≤ s`; the caller takes [`step_shared_exact`] otherwise. `c` must
/// be for this tick's `(s, β, α_y, h)`.
#[inline]
pub(crate) fn shared_weights(
    y: &[f64],
    measured: &[f64],
    ym: &[f64],
    p: SharedTick,
    c: &SharedConsts,
    w: &mut SharedScratch,
) {
    debug_assert!(c.is_for(p.s, p.beta, p.alpha_y, p.h));
    let short = p.log2_slowdown >= -EXP2_SHORT_MAX;
    type Block = fn(&[f64], &[f64], &[f64], SharedTick, &SharedConsts, &mut SharedScratch);
    #[cfg(target_arch = "x86_64")]
    // (`is_x86_feature_detected!` caches the CPU's answer: one atomic load.)
    if crate::forcing::has_avx2() {
        let wide = pick!(weights_avx2 as Block, short, c.degree);
        wide(y, measured, ym, p, c, w);
        return;
    }
    let portable = pick!(weights_block as Block, short, c.degree);
    portable(y, measured, ym, p, c, w);
}

/// The loop of [`shared_weights`] over equal-length slices (the compiler
/// vectorises it), with `s·2^y` by the short polynomial when `SHORT` and
/// `φ3` by the local expansion of degree `D` (0: [`phi123`]).
#[inline(always)]
fn weights_block<const SHORT: bool, const D: usize>(
    y: &[f64],
    measured: &[f64],
    ym: &[f64],
    p: SharedTick,
    c: &SharedConsts,
    w: &mut SharedScratch,
) {
    let n = y.len();
    let w = (
        &mut w.sj[..n],
        &mut w.lj[..n],
        &mut w.decay[..n],
        &mut w.w0[..n],
        &mut w.wm[..n],
        &mut w.w1[..n],
        &mut w.drive[..n],
    );
    weights_rows::<SHORT, D>(
        y,
        &measured[..n],
        &ym[..n],
        p,
        c,
        w.0,
        w.1,
        w.2,
        w.3,
        w.4,
        w.5,
        w.6,
    );
}

/// [`weights_block`]'s loop, each output a separate `&mut` argument (so
/// the compiler knows they do not overlap and vectorises without alias
/// checks).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn weights_rows<const SHORT: bool, const D: usize>(
    y: &[f64],
    m: &[f64],
    ym: &[f64],
    p: SharedTick,
    c: &SharedConsts,
    sjs: &mut [f64],
    ljs: &mut [f64],
    decays: &mut [f64],
    w0s: &mut [f64],
    wms: &mut [f64],
    w1s: &mut [f64],
    drives: &mut [f64],
) {
    let n = y.len();
    let (m, ym) = (&m[..n], &ym[..n]);
    let (sjs, ljs, decays) = (&mut sjs[..n], &mut ljs[..n], &mut decays[..n]);
    let (w0s, wms, w1s, drives) = (
        &mut w0s[..n],
        &mut wms[..n],
        &mut w1s[..n],
        &mut drives[..n],
    );
    for j in 0..n {
        let d = dof_weights::<SHORT, D>(m[j], y[j], ym[j], p, c);
        sjs[j] = d.sj;
        ljs[j] = d.lj;
        decays[j] = d.decay;
        w0s[j] = d.w0;
        wms[j] = d.wm;
        w1s[j] = d.w1;
        drives[j] = d.drive;
    }
}

/// One DOF's values of [`SharedScratch`].
#[derive(Clone, Copy)]
struct DofWeights {
    sj: f64,
    lj: f64,
    decay: f64,
    w0: f64,
    wm: f64,
    w1: f64,
    drive: f64,
}

/// The per-DOF part of the shared step for measurement `m`, position `y`
/// and midpoint `ym` (see [`shared_weights`]), with `s·2^y` by the short
/// polynomial when `SHORT` and `φ3` by the local expansion of degree `D`
/// (0: [`phi123`]).
#[inline(always)]
fn dof_weights<const SHORT: bool, const D: usize>(
    m: f64,
    y: f64,
    ym: f64,
    p: SharedTick,
    c: &SharedConsts,
) -> DofWeights {
    let h = p.h;
    let e = m - y;
    let share = (e * e * p.inv_e2).min(1.0);
    // `y ∈ [log₂ slowdown, 0]`, so within `scaled_exp2`'s range.
    let exponent = p.log2_slowdown * (1.0 - share);
    let sj = if SHORT {
        scaled_exp2_short(&c.exp2, exponent)
    } else {
        scaled_exp2(&c.exp2, exponent)
    };
    let lj = sj * p.beta + p.alpha_y;
    let x = lj * h;
    let (decay, p1, p2, p3) = if D == 0 {
        phi123(x)
    } else {
        let z = -x;
        let p3 = c.phi.eval::<D>(c.xc - x);
        let p2 = 0.5 + z * p3;
        let p1 = 1.0 + z * p2;
        (1.0 + z * p1, p1, p2, p3)
    };
    DofWeights {
        sj,
        lj,
        decay,
        w0: h * (p1 - 3.0 * p2 + 4.0 * p3),
        wm: h * (4.0 * p2 - 8.0 * p3),
        w1: h * (-p2 + 4.0 * p3),
        drive: sj * p.beta * ym + p.alpha_y * m,
    }
}

/// [`weights_block`] compiled for AVX2 (4-wide lanes, no FMA: the same
/// bits as the SSE2 build).
#[cfg(target_arch = "x86_64")]
fn weights_avx2<const SHORT: bool, const D: usize>(
    y: &[f64],
    measured: &[f64],
    ym: &[f64],
    p: SharedTick,
    c: &SharedConsts,
    w: &mut SharedScratch,
) {
    #[target_feature(enable = "avx2")]
    fn wide<const SHORT: bool, const D: usize>(
        y: &[f64],
        measured: &[f64],
        ym: &[f64],
        p: SharedTick,
        c: &SharedConsts,
        w: &mut SharedScratch,
    ) {
        weights_block::<SHORT, D>(y, measured, ym, p, c, w);
    }
    // SAFETY: only called after `has_avx2()` (`is_x86_feature_detected!`)
    // returned true.
    #[allow(unsafe_code)]
    unsafe {
        wide::<SHORT, D>(y, measured, ym, p, c, w)
    };
}

/// The second half of the shared step, for one member's block of DOFs
/// starting at DOF `first` of `w`: `y_j ← e^{−λ_j h} y_j + w0 g(0) +
/// wm g(h/2) + w1 g(h)` with `g = drive + s_j f`, and `ẏ_j = g(h) − λ_j y_j`.
#[inline]
pub(crate) fn shared_update(
    y: &mut [f64],
    ydot: &mut [f64],
    f0: &[f64],
    fm: &[f64],
    f1: &[f64],
    w: &SharedScratch,
    first: usize,
) {
    #[cfg(target_arch = "x86_64")]
    if crate::forcing::has_avx2() {
        #[target_feature(enable = "avx2")]
        fn wide(
            y: &mut [f64],
            ydot: &mut [f64],
            f0: &[f64],
            fm: &[f64],
            f1: &[f64],
            w: &SharedScratch,
            first: usize,
        ) {
            update_block(y, ydot, f0, fm, f1, w, first);
        }
        // SAFETY: the CPU reported AVX2 (`is_x86_feature_detected!`).
        #[allow(unsafe_code)]
        unsafe {
            wide(y, ydot, f0, fm, f1, w, first)
        };
        return;
    }
    update_block(y, ydot, f0, fm, f1, w, first);
}

/// The loop of [`shared_update`] (4-wide with AVX2, no FMA: the same bits
/// as SSE2).
#[inline(always)]
fn update_block(
    y: &mut [f64],
    ydot: &mut [f64],
    f0: &[f64],
    fm: &[f64],
    f1: &[f64],
    w: &SharedScratch,
    first: usize,
) {
    let n = y.len();
    let ydot = &mut ydot[..n];
    let (f0, fm, f1) = (&f0[..n], &fm[..n], &f1[..n]);
    let r = first..first + n;
    let (sj, lj, decay) = (&w.sj[r.clone()], &w.lj[r.clone()], &w.decay[r.clone()]);
    let (w0, wm, w1, drive) = (
        &w.w0[r.clone()],
        &w.wm[r.clone()],
        &w.w1[r.clone()],
        &w.drive[r],
    );
    for j in 0..n {
        let g1 = drive[j] + sj[j] * f1[j];
        let next = decay[j] * y[j]
            + w0[j] * (drive[j] + sj[j] * f0[j])
            + wm[j] * (drive[j] + sj[j] * fm[j])
            + w1[j] * g1;
        y[j] = next;
        ydot[j] = g1 - lj[j] * next;
    }
}

/// One member block's DOF update when each DOF takes its own share of the
/// perturbation slow-down, in one loop after the forcing (the tick's form
/// for more than `EARLY_WEIGHTS_MAX_DOFS` DOFs; fewer take
/// [`shared_weights`] early and [`shared_update`]: the same per-DOF
/// operations, [`dof_weights`], so the same bits): DOF `j` with error `e_j = ỹ_j − y_j` takes
/// `s_j = s · slowdown^(1 − e_j²/Σe²)`, `λ_j = s_j β + α_y`, the weights
/// of [`EtdWeights::new`] for `(λ_j, h)`, and advances `y_j`, `ẏ_j`.
///
/// The same result as `EtdWeights::new` per DOF to a few ulp, without a
/// library call, branch or division per DOF, so the loop runs 4-wide
/// with AVX2: `s_j = s·2^{(1−share) log₂ slowdown}` by a branch-free
/// `2^y` ([`scaled_exp2`]; by its short Taylor polynomial
/// [`scaled_exp2_short`] when `|log₂ slowdown| ≤` [`EXP2_SHORT_MAX`], the
/// small errors of real tracking), and `φ3(−λ_j h)` by the short
/// expansion of [`SharedConsts`] (or [`phi123`]), then `φ2`, `φ1` and
/// `e^{−λ_j h}` by the recurrence `φ_k(z) = 1/k! + z φ_{k+1}(z)`.
/// Requires `(s β + α_y) h < 0.5`, which bounds every `λ_j h` since
/// `s_j ≤ s`; the caller takes [`step_shared_exact`] otherwise. `c` must
/// be for this tick's `(s, β, α_y, h)`.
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
    c: &SharedConsts,
) {
    debug_assert!(c.is_for(p.s, p.beta, p.alpha_y, p.h));
    let short = p.log2_slowdown >= -EXP2_SHORT_MAX;
    type Block = fn(
        &mut [f64],
        &mut [f64],
        &[f64],
        &[f64],
        &[f64],
        &[f64],
        &[f64],
        SharedTick,
        &SharedConsts,
    );
    #[cfg(target_arch = "x86_64")]
    // (`is_x86_feature_detected!` caches the CPU's answer: one atomic load.)
    if crate::forcing::has_avx2() {
        let wide = pick!(step_shared_avx2 as Block, short, c.degree);
        wide(y, ydot, measured, ym, f0, fm, f1, p, c);
        return;
    }
    let portable = pick!(step_shared_block as Block, short, c.degree);
    portable(y, ydot, measured, ym, f0, fm, f1, p, c);
}

/// The loop of [`step_shared`] over equal-length slices (separate `&mut`
/// arguments, so the compiler knows they do not overlap and vectorises),
/// with `s·2^y` by the short polynomial when `SHORT` and `φ3` by the local
/// expansion of degree `D` (0: [`phi123`]).
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn step_shared_block<const SHORT: bool, const D: usize>(
    y: &mut [f64],
    ydot: &mut [f64],
    measured: &[f64],
    ym: &[f64],
    f0: &[f64],
    fm: &[f64],
    f1: &[f64],
    p: SharedTick,
    c: &SharedConsts,
) {
    // The DOFs past the last multiple of 4 first, then the rest (a
    // multiple of 4: the vectorised loop without a scalar tail): the
    // scalar DOFs' latency-bound chains then overlap the vector loop
    // instead of ending the tick. DOFs are independent, so the order
    // changes no bit.
    let n = y.len();
    let v = n / 4 * 4;
    let (y, y_tail) = y.split_at_mut(v);
    let (ydot, ydot_tail) = ydot[..n].split_at_mut(v);
    let (m, m_tail) = measured[..n].split_at(v);
    let (ym, ym_tail) = ym[..n].split_at(v);
    let (f0, f0_tail) = f0[..n].split_at(v);
    let (fm, fm_tail) = fm[..n].split_at(v);
    let (f1, f1_tail) = f1[..n].split_at(v);
    shared_rows::<SHORT, D>(
        y_tail, ydot_tail, m_tail, ym_tail, f0_tail, fm_tail, f1_tail, p, c,
    );
    shared_rows::<SHORT, D>(y, ydot, m, ym, f0, fm, f1, p, c);
}

/// [`step_shared_block`]'s loop over equal-length slices.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn shared_rows<const SHORT: bool, const D: usize>(
    y: &mut [f64],
    ydot: &mut [f64],
    m: &[f64],
    ym: &[f64],
    f0: &[f64],
    fm: &[f64],
    f1: &[f64],
    p: SharedTick,
    c: &SharedConsts,
) {
    let n = y.len();
    let (ydot, m, ym) = (&mut ydot[..n], &m[..n], &ym[..n]);
    let (f0, fm, f1) = (&f0[..n], &fm[..n], &f1[..n]);
    for j in 0..n {
        let d = dof_weights::<SHORT, D>(m[j], y[j], ym[j], p, c);
        let g1 = d.drive + d.sj * f1[j];
        let next = d.decay * y[j]
            + d.w0 * (d.drive + d.sj * f0[j])
            + d.wm * (d.drive + d.sj * fm[j])
            + d.w1 * g1;
        y[j] = next;
        ydot[j] = g1 - d.lj * next;
    }
}

/// [`step_shared_block`] compiled for AVX2 (4-wide lanes, no FMA: the
/// same bits as the SSE2 build).
#[cfg(target_arch = "x86_64")]
#[allow(clippy::too_many_arguments)]
fn step_shared_avx2<const SHORT: bool, const D: usize>(
    y: &mut [f64],
    ydot: &mut [f64],
    measured: &[f64],
    ym: &[f64],
    f0: &[f64],
    fm: &[f64],
    f1: &[f64],
    p: SharedTick,
    c: &SharedConsts,
) {
    #[target_feature(enable = "avx2")]
    #[allow(clippy::too_many_arguments)]
    fn wide<const SHORT: bool, const D: usize>(
        y: &mut [f64],
        ydot: &mut [f64],
        measured: &[f64],
        ym: &[f64],
        f0: &[f64],
        fm: &[f64],
        f1: &[f64],
        p: SharedTick,
        c: &SharedConsts,
    ) {
        step_shared_block::<SHORT, D>(y, ydot, measured, ym, f0, fm, f1, p, c);
    }
    // SAFETY: only called after `has_avx2()` (`is_x86_feature_detected!`)
    // returned true.
    #[allow(unsafe_code)]
    unsafe {
        wide::<SHORT, D>(y, ydot, measured, ym, f0, fm, f1, p, c)
    };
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
        let sj = p.s * (p.log2_slowdown * (1.0 - share)).exp2();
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

    /// Inputs for `n` DOFs: positions, measurements with errors of
    /// `scale`, midpoints and forcing samples.
    fn inputs(n: usize, scale: f64) -> [Vec<f64>; 7] {
        let v = |k: f64| {
            (0..n)
                .map(|j| ((j as f64 + 1.0) * k).sin())
                .collect::<Vec<_>>()
        };
        let y = v(0.37);
        let m = y.iter().zip(v(1.3)).map(|(a, b)| a + scale * b).collect();
        [y, v(0.9), m, v(2.1), v(0.41), v(0.43), v(0.45)]
    }

    /// One step of every fast variant against `step_shared_exact`, and
    /// (with AVX2) the AVX2 build against the portable one bit for bit.
    #[test]
    fn the_fast_shared_step_matches_the_exact_one() {
        // (s, β, α_y, h, error scale): degree 4 / 6 / 0, full and short
        // `2^y`, and the bench's large errors.
        let cases = [
            (1.0, 3.0, 50.0, 1e-3, 0.3, 4, false),
            (1.0, 3.0, 50.0, 1e-3, 1e-4, 4, true),
            (1.3, 3.0, 20.0, 1e-2, 0.3, 6, false),
            (1.3, 3.0, 20.0, 1e-2, 1e-4, 6, true),
            (1.0, 3.0, 20.0, 2e-2, 0.3, 0, false),
            (1.0, 3.0, 20.0, 2e-2, 1e-4, 0, true),
        ];
        for (s, beta, alpha_y, h, scale, degree, short) in cases {
            let c = SharedConsts::new(s, beta, alpha_y, h);
            assert_eq!(c.degree, degree, "{s} {beta} {alpha_y} {h}");
            for n in [1, 3, 4, 30] {
                let [y0, yd0, m, ym, f0, fm, f1] = inputs(n, scale);
                let e2: f64 = m.iter().zip(&y0).map(|(a, b)| (a - b) * (a - b)).sum();
                let slowdown = 1.0 / (1.0 + 200.0 * e2);
                let p = SharedTick {
                    inv_e2: 1.0 / e2,
                    log2_slowdown: slowdown.log2(),
                    s,
                    beta,
                    alpha_y,
                    h,
                };
                assert_eq!(p.log2_slowdown >= -EXP2_SHORT_MAX, short, "{n}");
                let (mut y, mut yd) = (y0.clone(), yd0.clone());
                step_shared(&mut y, &mut yd, &m, &ym, &f0, &fm, &f1, p, &c);
                let (mut ye, mut yde) = (y0.clone(), yd0.clone());
                step_shared_exact(&mut ye, &mut yde, &m, &ym, &f0, &fm, &f1, p);
                for j in 0..n {
                    assert!((y[j] - ye[j]).abs() < 1e-15, "{j}: {} vs {}", y[j], ye[j]);
                    assert!(
                        (yd[j] - yde[j]).abs() < 1e-12,
                        "{j}: {} vs {}",
                        yd[j],
                        yde[j]
                    );
                }
                #[cfg(target_arch = "x86_64")]
                if crate::forcing::has_avx2() {
                    let (mut wa, mut wp) = (SharedScratch::new(n), SharedScratch::new(n));
                    macro_rules! both {
                        ($s:literal, $d:literal) => {{
                            weights_avx2::<$s, $d>(&y0, &m, &ym, p, &c, &mut wa);
                            weights_block::<$s, $d>(&y0, &m, &ym, p, &c, &mut wp);
                        }};
                    }
                    match (p.log2_slowdown >= -EXP2_SHORT_MAX, degree) {
                        (true, 4) => both!(true, 4),
                        (true, 6) => both!(true, 6),
                        (true, _) => both!(true, 0),
                        (false, 4) => both!(false, 4),
                        (false, 6) => both!(false, 6),
                        (false, _) => both!(false, 0),
                    }
                    let (mut ya, mut yda) = (y0.clone(), yd0.clone());
                    shared_update(&mut ya, &mut yda, &f0, &fm, &f1, &wa, 0);
                    for (a, b) in [
                        (&wa.sj, &wp.sj),
                        (&wa.lj, &wp.lj),
                        (&wa.decay, &wp.decay),
                        (&wa.w0, &wp.w0),
                        (&wa.wm, &wp.wm),
                        (&wa.w1, &wp.w1),
                        (&wa.drive, &wp.drive),
                    ] {
                        for (x, y) in a.iter().zip(b.iter()) {
                            assert_eq!(x.to_bits(), y.to_bits());
                        }
                    }
                    for j in 0..n {
                        assert_eq!(ya[j].to_bits(), y[j].to_bits());
                        assert_eq!(yda[j].to_bits(), yd[j].to_bits());
                    }
                }
            }
        }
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
