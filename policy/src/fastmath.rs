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
//! `[-708, 0]`; [`phi123`] within 1e-15 absolute (a few ulp) of the divided series on
//! `[0, 0.5)`.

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
