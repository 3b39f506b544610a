//! Branch-free elementary functions for the per-DOF part of a tick.
//!
//! The per-DOF slow-down of the perturbation coupling
//! (`slowdown^(1 − share)`, see [`crate::PhaseCoupling::TimeScaling`]) and
//! the exponential-integrator weights it implies were computed with
//! `powf`, `exp` and a series with a division per term for every DOF on
//! every tick: 8–9× the cost of a tick without feedback at 30 DOF. Here
//! they are plain multiply-add sequences without branches or library
//! calls, so a loop over DOFs compiles to straight-line (vectorisable)
//! code. They are deterministic: no fused multiply-add is used (Rust
//! never contracts `a * b + c`), so the SSE2 and AVX2 builds give the same
//! bits.
//!
//! Accuracy (tested): [`exp_nonpos`] within 4 ulp of `f64::exp` on
//! `[-708, 0]`; [`scaled_exp2`] within 4 ulp of `s·f64::exp2` on
//! `[-1000, 0]` and [`scaled_exp2_short`] on its short range; [`phi123`]
//! within 1e-15 absolute (a few ulp) of the divided series on `[0, 0.5)`,
//! and [`Phi3Local`] (the per-tick short expansion of `φ3`) within 2e-16
//! of it over its interval.

/// `ln 2` split so that `n · LN2_HI` is exact for `|n| ≤ 1100`
/// (≈ 0.693147180369, its low 21 mantissa bits zero).
const LN2_HI: f64 = f64::from_bits(0x3FE6_2E42_FEE0_0000);
/// The rest of `ln 2` (≈ 1.9082149e-10).
const LN2_LO: f64 = f64::from_bits(0x3DEA_39EF_3579_3C76);
const INV_LN2: f64 = std::f64::consts::LOG2_E;
/// `1.5 · 2^52`: adding and subtracting it rounds a double of magnitude
/// below `2^51` to the nearest integer (ties to even) without a call.
const ROUND_MAGIC: f64 = 6_755_399_441_055_744.0;

/// `1/m!` for `m = 0..=13`: Taylor coefficients of `e^r`.
const EXP_COEFFS: [f64; 14] = [
    1.0,
    1.0,
    1.0 / 2.0,
    1.0 / 6.0,
    1.0 / 24.0,
    1.0 / 120.0,
    1.0 / 720.0,
    1.0 / 5_040.0,
    1.0 / 40_320.0,
    1.0 / 362_880.0,
    1.0 / 3_628_800.0,
    1.0 / 39_916_800.0,
    1.0 / 479_001_600.0,
    1.0 / 6_227_020_800.0,
];

/// `e^a` for `a ≤ 0` (arguments below −708 give `e^-708` ≈ 3.3e-308,
/// i.e. zero for every use here; NaN stays NaN).
///
/// `a = n ln 2 + r` with `|r| ≤ ln 2 / 2`, `e^r` by its Taylor polynomial
/// of degree 13 (truncation < 5e-18 relative), times `2^n` built from its
/// bits.
#[inline(always)]
pub(crate) fn exp_nonpos(a: f64) -> f64 {
    // (A comparison, not `max`, so that NaN stays NaN.)
    let a = if a < -708.0 { -708.0 } else { a };
    let t = a * INV_LN2 + ROUND_MAGIC;
    let n = t - ROUND_MAGIC;
    let r = (a - n * LN2_HI) - n * LN2_LO;
    let p = poly13(&EXP_COEFFS, r);
    // `t`'s bits are those of `1.5·2^52` plus `n`; shifted into the
    // exponent field (the constant's own bits fall off the top) they give
    // `2^n`, n ∈ [−1022, 0], in integer lanes (no float-to-int
    // conversion, which would keep the loop scalar).
    let scale = f64::from_bits(t.to_bits().wrapping_add(1023) << 52);
    p * scale
}

/// `Σ c_m x^m` for `m = 0..=13` by Estrin's scheme: four levels of
/// independent multiply-adds instead of Horner's chain of 13, so the
/// latency per DOF is short and neighbouring DOFs overlap.
#[inline(always)]
fn poly13(c: &[f64; 14], x: f64) -> f64 {
    let x2 = x * x;
    let x4 = x2 * x2;
    let x8 = x4 * x4;
    let q0 = c[0] + c[1] * x;
    let q1 = c[2] + c[3] * x;
    let q2 = c[4] + c[5] * x;
    let q3 = c[6] + c[7] * x;
    let q4 = c[8] + c[9] * x;
    let q5 = c[10] + c[11] * x;
    let q6 = c[12] + c[13] * x;
    let s0 = q0 + q1 * x2;
    let s1 = q2 + q3 * x2;
    let s2 = q4 + q5 * x2;
    let u0 = s0 + s1 * x4;
    let u1 = s2 + q6 * x4;
    u0 + u1 * x8
}

/// `1/(m+3)!` for `m = 0..=13`: the series of `φ3(z) = Σ z^m/(m+3)!`.
const PHI3_COEFFS: [f64; 14] = [
    1.0 / 6.0,
    1.0 / 24.0,
    1.0 / 120.0,
    1.0 / 720.0,
    1.0 / 5_040.0,
    1.0 / 40_320.0,
    1.0 / 362_880.0,
    1.0 / 3_628_800.0,
    1.0 / 39_916_800.0,
    1.0 / 479_001_600.0,
    1.0 / 6_227_020_800.0,
    1.0 / 87_178_291_200.0,
    1.0 / 1_307_674_368_000.0,
    1.0 / 20_922_789_888_000.0,
];

/// The largest `x` [`phi123`] serves; above it the closed forms are
/// accurate and used instead.
pub(crate) const PHI_SERIES_MAX: f64 = 0.5;

/// `(e^{−x}, φ1(−x), φ2(−x), φ3(−x))` for `0 ≤ x < 0.5`.
///
/// `φ3` by its series (the 14 terms leave < 2e-19), then the recurrence
/// `φ_k(z) = 1/k! + z φ_{k+1}(z)` for `φ2`, `φ1` and `e^z = 1 + z φ1(z)`:
/// one polynomial, no division, no `exp`.
#[inline(always)]
pub(crate) fn phi123(x: f64) -> (f64, f64, f64, f64) {
    let z = -x;
    let p3 = poly13(&PHI3_COEFFS, z);
    let p2 = 0.5 + z * p3;
    let p1 = 1.0 + z * p2;
    let decay = 1.0 + z * p1;
    (decay, p1, p2, p3)
}

/// Degree-11 near-minimax (Chebyshev) polynomial of `2^r` on
/// `|r| ≤ 1/2`: truncation 3.2e-18 relative; evaluated by [`poly11`] it
/// is within 4e-16 relative of `2^r` (measured over 200 001 points, as
/// good as [`exp_nonpos`]'s degree-13 Taylor series of `e^r`).
const EXP2_COEFFS: [f64; 12] = [
    1.0,
    // (The fit's linear coefficient rounds to `ln 2` itself.)
    std::f64::consts::LN_2,
    0.240_226_506_959_101_58,
    0.055_504_108_664_821_625,
    0.009_618_129_107_587_256,
    0.001_333_355_814_640_647,
    0.000_154_035_304_637_243_53,
    1.525_273_384_155_677_3e-5,
    1.321_543_253_591_237_5e-6,
    1.017_805_708_773_394_1e-7,
    7.074_194_297_288_521e-9,
    4.455_817_908_336_064_5e-10,
];

/// The Taylor series of `2^y = e^{y ln 2}` to degree 7, coefficients
/// `(ln 2)^m/m!`: truncation below `(|y| ln 2)^8/8!`, i.e. < 4e-18
/// relative for `|y| ≤` [`EXP2_SHORT_MAX`].
const EXP2_TAYLOR7: [f64; 8] = {
    let ln2 = std::f64::consts::LN_2;
    let mut c = [1.0; 8];
    let mut m = 1;
    while m < 8 {
        c[m] = c[m - 1] * ln2 / m as f64;
        m += 1;
    }
    c
};

/// Largest `|y|` that [`scaled_exp2_short`] serves: `(y ln 2)` ≤ 0.025,
/// truncation ≤ 0.025⁸/8! = 3.8e-18 relative.
pub(crate) const EXP2_SHORT_MAX: f64 = 0.025 / std::f64::consts::LN_2;

/// Lowest exponent [`scaled_exp2`] takes (`2^-1000` ≈ 9e-302: zero for
/// every use here); the caller clamps once per tick.
pub(crate) const EXP2_MIN: f64 = -1000.0;

/// Per-tick coefficients of `s·2^y`: [`EXP2_COEFFS`] and
/// [`EXP2_TAYLOR7`] each times `s` (so that the per-DOF product by `s`
/// is folded into the polynomial).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct ScaledExp2 {
    full: [f64; 12],
    short: [f64; 8],
}

impl ScaledExp2 {
    pub(crate) fn new(s: f64) -> Self {
        Self {
            full: EXP2_COEFFS.map(|c| c * s),
            short: EXP2_TAYLOR7.map(|c| c * s),
        }
    }
}

/// `s·2^y` for `EXP2_MIN ≤ y ≤ 0` (NaN stays NaN), branch-free: `y = n + r`
/// with `n` the nearest integer and `|r| ≤ 1/2`, the subtraction `y − n`
/// exact (Sterbenz), `s·2^r` by [`poly11`], times `2^n` built from its
/// bits. Against [`exp_nonpos`] of `y ln 2`: no multiplication by
/// `1/ln 2` and no two-part reduction (an exact one instead), no clamp
/// per call, and 11 degrees instead of 13, at the same accuracy.
#[inline(always)]
pub(crate) fn scaled_exp2(c: &ScaledExp2, y: f64) -> f64 {
    let t = y + ROUND_MAGIC;
    let n = t - ROUND_MAGIC;
    let r = y - n;
    let p = poly11(&c.full, r);
    // `2^n`, n ∈ [−1000, 0], from `t`'s bits as in `exp_nonpos`.
    let scale = f64::from_bits(t.to_bits().wrapping_add(1023) << 52);
    p * scale
}

/// `s·2^y` for `|y| ≤` [`EXP2_SHORT_MAX`] by its Taylor polynomial of
/// degree 7 (no range reduction).
#[inline(always)]
pub(crate) fn scaled_exp2_short(c: &ScaledExp2, y: f64) -> f64 {
    let c = &c.short;
    let y2 = y * y;
    let y4 = y2 * y2;
    let s0 = (c[0] + c[1] * y) + (c[2] + c[3] * y) * y2;
    let s1 = (c[4] + c[5] * y) + (c[6] + c[7] * y) * y2;
    s0 + s1 * y4
}

/// `Σ c_m x^m` for `m = 0..=11` by Estrin's scheme (as [`poly13`]).
#[inline(always)]
fn poly11(c: &[f64; 12], x: f64) -> f64 {
    let x2 = x * x;
    let x4 = x2 * x2;
    let x8 = x4 * x4;
    let q0 = c[0] + c[1] * x;
    let q1 = c[2] + c[3] * x;
    let q2 = c[4] + c[5] * x;
    let q3 = c[6] + c[7] * x;
    let q4 = c[8] + c[9] * x;
    let q5 = c[10] + c[11] * x;
    let s0 = q0 + q1 * x2;
    let s1 = q2 + q3 * x2;
    let s2 = q4 + q5 * x2;
    (s0 + s1 * x4) + s2 * x8
}

/// Terms of the series of each Taylor coefficient in [`Phi3Local::new`].
const PHI3_LOCAL_TERMS: usize = 18;

/// `A[m][j] = C(m+j, m)/(m+j+3)! = 1/(m! j! (m+j+1)(m+j+2)(m+j+3))`:
/// the `m`-th Taylor coefficient of `φ3` about `z0` is
/// `Σ_j A[m][j] z0^j` (differentiate `φ3(z) = Σ_n z^n/(n+3)!` `m` times).
const PHI3_LOCAL_SERIES: [[f64; PHI3_LOCAL_TERMS]; 7] = {
    let mut a = [[0.0; PHI3_LOCAL_TERMS]; 7];
    let mut m = 0;
    while m < 7 {
        let mut j = 0;
        while j < PHI3_LOCAL_TERMS {
            let mut d = ((m + j + 1) * (m + j + 2) * (m + j + 3)) as f64;
            let mut i = 2;
            while i <= m {
                d *= i as f64;
                i += 1;
            }
            let mut i = 2;
            while i <= j {
                d *= i as f64;
                i += 1;
            }
            a[m][j] = 1.0 / d;
            j += 1;
        }
        m += 1;
    }
    a
};

/// `φ3(−x)` near a centre: its Taylor polynomial about `−x_c` in
/// `d = x_c − x`, for the `x` of one tick's DOFs, which lie in an
/// interval `[x_c − ρ, x_c + ρ]` known once per tick (see
/// [`crate::etd::SharedConsts`]). Degree 4 when `ρ ≤` [`PHI3_LOCAL4_MAX`],
/// 6 when `ρ ≤` [`PHI3_LOCAL6_MAX`]; [`phi123`] otherwise.
///
/// Truncation: the coefficients are `φ3^{(m)}(−x_c)/m! ≤ 1/(m+3)!` (every
/// derivative of `φ3` is positive and increasing, and `x_c ≥ 0`), so
/// degree `D` leaves at most `ρ^{D+1}/(D+4)!·1/(1−ρ)`: ≤ 2e-18 at the two
/// bounds, below a tenth of an ulp of `φ3 ≈ 1/6`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Phi3Local {
    /// Taylor coefficients of `φ3` about `−x_c` (degree 6; the degree-4
    /// evaluation uses the first five).
    pub(crate) c: [f64; 7],
}

/// Largest half-width `ρ` of the interval the degree-4 form serves:
/// `ρ⁵/8!/(1−ρ)` ≤ 2e-18.
pub(crate) const PHI3_LOCAL4_MAX: f64 = 0.0024;
/// Largest half-width `ρ` of the interval the degree-6 form serves:
/// `ρ⁷/10!/(1−ρ)` ≤ 2e-18.
pub(crate) const PHI3_LOCAL6_MAX: f64 = 0.025;

impl Phi3Local {
    /// The expansion about `x_c ∈ [0, 0.5]` (the coefficients' series in
    /// `x_c`, 18 terms, converge to < 1e-19 relative there).
    pub(crate) fn new(xc: f64) -> Self {
        let z0 = -xc;
        let c = PHI3_LOCAL_SERIES.map(|a| a.iter().rev().fold(0.0, |acc, &t| t + z0 * acc));
        Self { c }
    }

    /// `φ3(−x)` for `d = x_c − x`, degree `D` (4 or 6) by Estrin's scheme.
    #[inline(always)]
    pub(crate) fn eval<const D: usize>(&self, d: f64) -> f64 {
        let c = &self.c;
        let d2 = d * d;
        let low = (c[0] + c[1] * d) + (c[2] + c[3] * d) * d2;
        if D == 4 {
            low + c[4] * (d2 * d2)
        } else {
            low + ((c[4] + c[5] * d) + c[6] * d2) * (d2 * d2)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ulps(a: f64, b: f64) -> u64 {
        (a.to_bits() as i64 - b.to_bits() as i64).unsigned_abs()
    }

    #[test]
    fn exp_nonpos_is_within_a_few_ulp_of_the_library_exp() {
        let mut worst = 0;
        let mut a = 0.0f64;
        // Dense near zero (where the policy's exponents live), then out to
        // the clamp.
        while a > -708.0 {
            worst = worst.max(ulps(exp_nonpos(a), a.exp()));
            a -= if a > -2.0 { 1.3e-4 } else { 0.0171 };
        }
        for a in [-0.0, -1e-300, -1e-17, -0.5 * std::f64::consts::LN_2, -700.0] {
            worst = worst.max(ulps(exp_nonpos(a), a.exp()));
        }
        assert!(worst <= 4, "worst {worst} ulp");
        assert_eq!(exp_nonpos(0.0), 1.0);
        assert_eq!(exp_nonpos(-0.0), 1.0);
        assert!(exp_nonpos(f64::NAN).is_nan());
        assert!(exp_nonpos(-1e6) < 1e-307 && exp_nonpos(-1e6) >= 0.0);
    }

    /// `φ_k(−x)` by its series with every term divided out (the
    /// reference: slow, accurate to a few ulp for x < 1).
    fn phi_reference(k: usize, x: f64) -> f64 {
        let mut term = 1.0;
        for j in 1..=k {
            term /= j as f64;
        }
        let mut sum = 0.0;
        for m in 0..30 {
            sum += term;
            term *= -x / (m + k + 1) as f64;
        }
        sum
    }

    #[test]
    fn scaled_exp2_is_within_a_few_ulp_of_the_library_exp2() {
        for s in [1.0, 0.77, 1.3] {
            let c = ScaledExp2::new(s);
            let mut worst = 0;
            let mut y = 0.0f64;
            while y > EXP2_MIN {
                worst = worst.max(ulps(scaled_exp2(&c, y), s * y.exp2()));
                y -= if y > -3.0 { 1.7e-4 } else { 0.0231 };
            }
            for y in [-0.0, -1e-300, -0.5, -1.5, -999.5, EXP2_MIN] {
                worst = worst.max(ulps(scaled_exp2(&c, y), s * y.exp2()));
            }
            assert!(worst <= 4, "s {s}: worst {worst} ulp");
            let mut worst = 0;
            let mut y = 0.0f64;
            while y >= -EXP2_SHORT_MAX {
                worst = worst.max(ulps(scaled_exp2_short(&c, y), s * y.exp2()));
                y -= 3.1e-6;
            }
            assert!(worst <= 4, "s {s}: short form worst {worst} ulp");
        }
        let c = ScaledExp2::new(1.0);
        assert_eq!(scaled_exp2(&c, 0.0), 1.0);
        assert_eq!(scaled_exp2_short(&c, 0.0), 1.0);
        assert!(scaled_exp2(&c, f64::NAN).is_nan());
    }

    #[test]
    fn the_local_phi3_matches_the_series_over_its_interval() {
        // Centres across [0, 0.5), each at the half-width bound of its
        // degree, against the divided series.
        for (degree, rho) in [(4, PHI3_LOCAL4_MAX), (6, PHI3_LOCAL6_MAX)] {
            for xc in [0.0, 0.0015, 0.0515, 0.2, 0.47] {
                let local = Phi3Local::new(xc);
                let mut worst = 0.0f64;
                for i in 0..=2000 {
                    let x = (xc - rho + 2.0 * rho * i as f64 / 2000.0).max(0.0);
                    let v = if degree == 4 {
                        local.eval::<4>(xc - x)
                    } else {
                        local.eval::<6>(xc - x)
                    };
                    worst = worst.max((v - phi_reference(3, x)).abs());
                }
                println!("degree {degree}, x_c {xc}: worst {worst:e}");
                // (A few ulp of φ3 ≈ 1/6, ulp 2.8e-17: the rounding of the
                // evaluation and of the reference; the truncation is ≤ 2e-18.)
                assert!(worst < 2e-16, "degree {degree}, x_c {xc}: {worst:e}");
            }
        }
    }

    #[test]
    fn phi123_matches_the_series_and_the_exponential() {
        let mut worst = 0.0f64;
        let mut x = 0.0;
        while x < PHI_SERIES_MAX {
            let s = phi123(x);
            worst = worst
                .max((s.0 - (-x).exp()).abs())
                .max((s.1 - phi_reference(1, x)).abs())
                .max((s.2 - phi_reference(2, x)).abs())
                .max((s.3 - phi_reference(3, x)).abs());
            x += 1.7e-4;
        }
        assert!(worst < 1e-15, "worst {worst}");
        assert_eq!(phi123(0.0), (1.0, 1.0, 0.5, 1.0 / 6.0));
    }
}
