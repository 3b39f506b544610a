//! The canonical limit-cycle oscillator (paper eqs 1, 2 and 7).
//!
//! ```text
//! ż = −(μ/E0)(E − E0) z − k² u          E = z²/2 + k² u²/2
//! u̇ = z / (1 + α_u (ỹ − y)²)
//! ```
//!
//! The limit cycle is `E = E0`: `u = A sin θ`, `z = A k cos θ` with
//! `A = √(2 E0) / k`, so the amplitude of `z` is `√(2 E0)` whatever `k`.
//! The paper's phase `φ = atan2(z, k u) = π/2 − θ` *decreases* at `k` rad/s;
//! the product reports the increasing cycle phase `θ = π/2 − φ ∈ [0, 2π)`
//! (zero where `u` crosses zero upwards) and uses `φ` only to place kernels.

use std::f64::consts::{FRAC_PI_2, PI, TAU};

/// Oscillator state `(u, z)` (dimensionless position and its rate, 1/s).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OscillatorState {
    /// Position-like state `u`.
    pub u: f64,
    /// Velocity-like state `z = u̇` (without perturbation), 1/s.
    pub z: f64,
}

impl OscillatorState {
    /// The point of the limit cycle of `(e0, k)` at cycle phase `theta` (rad).
    pub fn on_limit_cycle(theta: f64, e0: f64, k: f64) -> Self {
        let amp = (2.0 * e0).sqrt();
        Self {
            u: amp / k * theta.sin(),
            z: amp * theta.cos(),
        }
    }

    /// The state rotated by `δ` in the `(k·u, z)` plane, given as
    /// `(cos δ, sin δ)`, at angular frequency `k` (rad/s): cycle phase
    /// `θ + δ`, the same energy. On the limit cycle it is the state `δ/k`
    /// seconds later; a phase-locked group's members are rotations of
    /// one oscillator.
    #[inline]
    pub fn rotated(&self, (cos, sin): (f64, f64), k: f64) -> Self {
        Self {
            u: self.u * cos + self.z / k * sin,
            z: self.z * cos - k * self.u * sin,
        }
    }

    /// Energy `E = z²/2 + k² u²/2`.
    #[inline]
    pub fn energy(&self, k: f64) -> f64 {
        0.5 * self.z * self.z + 0.5 * k * k * self.u * self.u
    }

    /// The paper's kernel phase `φ = atan2(z, k u)` in `(−π, π]`.
    #[inline]
    pub fn kernel_phase(&self, k: f64) -> f64 {
        self.z.atan2(k * self.u)
    }

    /// Increasing cycle phase `θ = π/2 − φ` wrapped to `[0, 2π)`, rad.
    #[inline]
    pub fn cycle_phase(&self, k: f64) -> f64 {
        cycle_phase_from_kernel_phase(self.kernel_phase(k))
    }
}

/// Largest `|tan Δ|` (Δ = the angle between the two states, rad) that
/// [`kernel_phase_from`] takes by its series; larger steps (≥ 0.0997 rad:
/// at least ~31 half-steps per radian, i.e. only for ticks near the
/// 10-per-period limit) use the library `atan2`.
const TRACK_MAX_TAN: f64 = 0.1;

/// `(−1)^n/(2n+1)`, `n = 0..=7`: `atan t = t Σ c_n t^{2n}`.
const ATAN_COEFFS: [f64; 8] = [
    1.0,
    -1.0 / 3.0,
    1.0 / 5.0,
    -1.0 / 7.0,
    1.0 / 9.0,
    -1.0 / 11.0,
    1.0 / 13.0,
    -1.0 / 15.0,
];

/// The kernel phase `φ_b = atan2(z_b, k u_b)` (rad, in `(−π, π]`) of the
/// state `b`, from the phase `phi_a` of a nearby state `a` at the same
/// `k` (rad/s): `φ_a` plus the angle `Δ` from `a` to `b` in the
/// `(k·u, z)` plane, `Δ = atan(t)` with `t = (a × b)/(a · b)`, by its
/// series (8 terms: truncation < 6e-18·|t| for `|t| ≤ 0.1`). No
/// assumption about the limit cycle: any two states whose angle is
/// small. Falls back to `atan2` of `b` when `|t| > 0.1`, `a · b ≤ 0` or
/// the inputs are not finite.
///
/// Error against `atan2` of `b`: the error of `phi_a`, plus at most
/// ~1.5e-15 rad (the two products of the cross product round to half an
/// ulp of `|a||b|` each, i.e. `Δ` to ≈ 4.4e-16 rad; the series and the
/// sum `φ_a + Δ` add an ulp of `φ`). The tick chains at most
/// `PHASE_RESYNC_TICKS` of these before it takes `atan2` again, so
/// its phases stay within ~2e-12 rad of `atan2`'s (tested below and, for
/// the trajectory, in `tests/trajectory.rs`).
#[inline]
pub(crate) fn kernel_phase_from(a: OscillatorState, phi_a: f64, b: OscillatorState, k: f64) -> f64 {
    let (xa, xb) = (k * a.u, k * b.u);
    let cross = xa * b.z - a.z * xb;
    let dot = xa * xb + a.z * b.z;
    let t = cross / dot;
    if !(dot > 0.0 && t.abs() <= TRACK_MAX_TAN && phi_a.is_finite()) {
        return b.kernel_phase(k);
    }
    let w = t * t;
    let c = &ATAN_COEFFS;
    // Estrin in t²: three levels instead of a chain of seven.
    let w2 = w * w;
    let w4 = w2 * w2;
    let p = ((c[0] + c[1] * w) + (c[2] + c[3] * w) * w2)
        + ((c[4] + c[5] * w) + (c[6] + c[7] * w) * w2) * w4;
    let phi = phi_a + t * p;
    if phi > PI {
        phi - TAU
    } else if phi <= -PI {
        phi + TAU
    } else {
        phi
    }
}

/// Converts the paper's `φ` into the increasing cycle phase `θ ∈ [0, 2π)`.
#[inline]
pub fn cycle_phase_from_kernel_phase(phi: f64) -> f64 {
    let theta = (FRAC_PI_2 - phi).rem_euclid(TAU);
    // rem_euclid can return TAU itself for tiny negative inputs.
    if theta >= TAU { 0.0 } else { theta }
}

/// Converts a cycle phase `θ` into the paper's kernel phase `φ = π/2 − θ`.
#[inline]
pub fn kernel_phase_from_cycle_phase(theta: f64) -> f64 {
    FRAC_PI_2 - theta
}

/// Parameters of one oscillator evaluation, constant over an integration step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OscillatorParams {
    /// Target energy `E0` (> 0); sets the amplitude.
    pub e0: f64,
    /// Angular frequency `k`, rad/s.
    pub k: f64,
    /// Convergence rate `μ` to the limit cycle (paper default 20).
    pub mu: f64,
    /// Slow-down factor `c = 1/(1 + α_u (ỹ−y)²)` on `u̇` (1 without perturbation).
    pub slowdown: f64,
    /// When true, `c` also scales `ż`, so the whole oscillator runs at
    /// speed `c` and its phase truly pauses (see
    /// [`PhaseCoupling`](crate::PhaseCoupling)); when false, only `u̇` as in eq 7.
    pub scale_z: bool,
}

impl OscillatorParams {
    /// The right-hand side; `SLOWED = false` leaves out the products by
    /// `slowdown`, which are exact when it is 1 (`x · 1.0 = x`), so both
    /// forms give the same bits there.
    #[inline(always)]
    fn derivative<const SLOWED: bool>(&self, s: OscillatorState) -> OscillatorState {
        let e = s.energy(self.k);
        let zdot = -(self.mu / self.e0) * (e - self.e0) * s.z - self.k * self.k * s.u;
        if !SLOWED {
            return OscillatorState { u: s.z, z: zdot };
        }
        OscillatorState {
            u: s.z * self.slowdown,
            z: if self.scale_z {
                zdot * self.slowdown
            } else {
                zdot
            },
        }
    }

    #[inline(always)]
    fn rk4_with<const SLOWED: bool>(&self, s: OscillatorState, h: f64) -> OscillatorState {
        let add = |a: OscillatorState, b: OscillatorState, c: f64| OscillatorState {
            u: a.u + c * b.u,
            z: a.z + c * b.z,
        };
        let k1 = self.derivative::<SLOWED>(s);
        let k2 = self.derivative::<SLOWED>(add(s, k1, 0.5 * h));
        let k3 = self.derivative::<SLOWED>(add(s, k2, 0.5 * h));
        let k4 = self.derivative::<SLOWED>(add(s, k3, h));
        OscillatorState {
            u: s.u + h / 6.0 * (k1.u + 2.0 * k2.u + 2.0 * k3.u + k4.u),
            z: s.z + h / 6.0 * (k1.z + 2.0 * k2.z + 2.0 * k3.z + k4.z),
        }
    }

    /// One classical fourth-order Runge–Kutta step of length `h` seconds.
    #[inline]
    pub fn rk4(&self, s: OscillatorState, h: f64) -> OscillatorState {
        self.rk4_with::<true>(s, h)
    }

    /// Two RK4 steps of `h/2` seconds each for the time-scaled oscillator
    /// (`scale_z`, or no perturbation): the states at the middle and the
    /// end of a tick of `h` seconds, with a shorter chain of dependent
    /// operations than [`half_steps`](Self::half_steps).
    ///
    /// With both rates scaled by `c = slowdown`, an RK4 step of `h/2` is
    /// the unscaled one of `c·h/2` (exactly, in real arithmetic), so `c`
    /// enters once. Each stage's next state is written
    /// `z + τ ż = (z − τk²u) + (−τ(μ/E0) z)(E − E0)`, whose two factors
    /// are computed beside the energy: 6 dependent operations per stage
    /// instead of 9–10. The same RK4 in real arithmetic; the roundings
    /// differ (a few ulp per step, phase-neutral), which
    /// `tests/trajectory.rs` measures against the oracle (within 1e-9
    /// rad over 100 periods).
    #[inline]
    pub(crate) fn half_steps_scaled(
        &self,
        s: OscillatorState,
        h: f64,
    ) -> (OscillatorState, OscillatorState) {
        debug_assert!(self.scale_z || self.slowdown == 1.0);
        let step = self.slowdown * (0.5 * h);
        let m = self.mu / self.e0;
        let (k2, half_k2) = (self.k * self.k, 0.5 * self.k * self.k);
        let e0 = self.e0;
        // ż at a stage's (u, z), and the next stage's state
        // s + τ·(u̇, ż) from the step's start s.
        let stage = |s: OscillatorState, u: f64, z: f64, tau: f64| {
            let excess = (0.5 * z * z + half_k2 * u * u) - e0;
            let zdot = (-m * z) * excess - k2 * u;
            let next_z = (s.z - tau * k2 * u) + (-tau * m * z) * excess;
            (zdot, s.u + tau * z, next_z)
        };
        let rk4 = |s: OscillatorState| {
            let (half, sixth) = (0.5 * step, step / 6.0);
            let (a, u2, z2) = stage(s, s.u, s.z, half);
            let (b, u3, z3) = stage(s, u2, z2, half);
            let (c, u4, z4) = stage(s, u3, z3, step);
            let excess = (0.5 * z4 * z4 + half_k2 * u4 * u4) - e0;
            let d = (-m * z4) * excess - k2 * u4;
            OscillatorState {
                u: s.u + sixth * ((s.z + 2.0 * z2) + (2.0 * z3 + z4)),
                z: s.z + sixth * ((a + 2.0 * b) + (2.0 * c + d)),
            }
        };
        let mid = rk4(s);
        (mid, rk4(mid))
    }

    /// Two RK4 steps of `h/2` seconds each: the states at the middle and
    /// the end of a tick of `h` seconds. The same bits as two calls of
    /// [`rk4`](Self::rk4); without perturbation (`slowdown == 1`) the
    /// eight exact products by the slow-down are left out of the
    /// serially dependent stages.
    #[inline]
    pub(crate) fn half_steps(
        &self,
        s: OscillatorState,
        h: f64,
    ) -> (OscillatorState, OscillatorState) {
        if self.slowdown == 1.0 {
            let mid = self.rk4_with::<false>(s, 0.5 * h);
            (mid, self.rk4_with::<false>(mid, 0.5 * h))
        } else {
            let mid = self.rk4_with::<true>(s, 0.5 * h);
            (mid, self.rk4_with::<true>(mid, 0.5 * h))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn limit_cycle_point_has_target_energy_and_phase() {
        for &theta in &[0.0, 0.3, 1.0, 3.0, 5.5] {
            let s = OscillatorState::on_limit_cycle(theta, 0.5, TAU);
            assert!((s.energy(TAU) - 0.5).abs() < 1e-12);
            assert!((s.cycle_phase(TAU) - theta).abs() < 1e-12, "theta {theta}");
        }
    }

    #[test]
    fn a_rotation_advances_the_cycle_phase_and_keeps_the_energy() {
        let k = 3.0;
        // On and off the limit cycle.
        for s in [
            OscillatorState::on_limit_cycle(0.7, 0.4, k),
            OscillatorState { u: 0.05, z: -1.3 },
        ] {
            for &d in &[0.25, 1.0, 3.0, -2.0] {
                let r = s.rotated((f64::cos(d), f64::sin(d)), k);
                assert!((r.energy(k) - s.energy(k)).abs() < 1e-12, "{d}");
                let ahead = (r.cycle_phase(k) - s.cycle_phase(k) - d).rem_euclid(TAU);
                assert!(ahead.min(TAU - ahead) < 1e-12, "{d}: {ahead}");
            }
        }
    }

    #[test]
    fn half_steps_are_two_rk4_steps_bit_for_bit() {
        for (slowdown, scale_z) in [(1.0, true), (1.0, false), (0.3, true), (0.3, false)] {
            let p = OscillatorParams {
                e0: 0.5,
                k: 7.0,
                mu: 20.0,
                slowdown,
                scale_z,
            };
            let mut s = OscillatorState { u: 0.11, z: -0.7 };
            for _ in 0..1000 {
                let (mid, end) = p.half_steps(s, 0.003);
                let m = p.rk4(s, 0.0015);
                assert_eq!(mid, m);
                assert_eq!(end, p.rk4(m, 0.0015));
                s = end;
            }
        }
    }

    #[test]
    fn scaled_half_steps_are_rk4_up_to_rounding() {
        // Slowed (time scaling) and not, off the cycle, 1 and 10 ms.
        for (slowdown, h) in [(1.0, 1e-3), (0.37, 1e-3), (1.0, 1e-2), (0.05, 1e-2)] {
            let p = OscillatorParams {
                e0: 0.5,
                k: TAU,
                mu: 20.0,
                slowdown,
                scale_z: true,
            };
            let start = OscillatorState { u: 0.3, z: -0.2 };
            let (mut a, mut b) = (start, start);
            let mut worst = 0.0f64;
            for _ in 0..2000 {
                a = p.half_steps(a, h).1;
                b = p.half_steps_scaled(b, h).1;
                worst = worst.max((a.u - b.u).abs()).max((a.z - b.z).abs());
            }
            assert!(worst < 1e-13, "slowdown {slowdown}, h {h}: {worst:e}");
            assert!(a != start && a.energy(TAU) > 0.4, "it moved: {a:?}");
        }
    }

    #[test]
    fn tracked_phase_matches_atan2() {
        // A chain of 2048 half-steps (two resync periods) of a state off
        // the cycle and slowed, at three tick lengths; the last one
        // (20 ms at 4 Hz, |t| ≈ 0.25) takes the atan2 fallback.
        for &(h, k, expect_fallback) in &[
            (1e-3, TAU, false),
            (1e-2, TAU, false),
            (0.02, 4.0 * TAU, true),
        ] {
            let p = OscillatorParams {
                e0: 0.5,
                k,
                mu: 20.0,
                slowdown: 0.8,
                scale_z: false,
            };
            // 40 % above the cycle's energy.
            let mut s = OscillatorState::on_limit_cycle(0.4, 0.7, k);
            let mut phi = s.kernel_phase(k);
            let mut worst = 0.0f64;
            for _ in 0..2048 {
                let next = p.rk4(s, 0.5 * h);
                phi = kernel_phase_from(s, phi, next, k);
                let d = (phi - next.kernel_phase(k)).abs();
                worst = worst.max(d.min(TAU - d));
                assert!(phi > -PI && phi <= PI, "{phi}");
                s = next;
            }
            assert!(worst < 2e-12, "h {h}: worst {worst:e}");
            if expect_fallback {
                assert_eq!(worst, 0.0, "h {h}: the fallback is atan2 itself");
            }
        }
        // Degenerate inputs take atan2.
        let a = OscillatorState { u: 0.0, z: 0.0 };
        let b = OscillatorState { u: 0.1, z: 0.2 };
        assert_eq!(kernel_phase_from(a, 0.3, b, 2.0), b.kernel_phase(2.0));
        assert_eq!(kernel_phase_from(b, f64::NAN, b, 2.0), b.kernel_phase(2.0));
    }

    #[test]
    fn rk4_keeps_period_on_the_limit_cycle() {
        // 10 periods of 1 Hz. RK4's phase error per step is ≈ (kh)⁵/120, so
        // 20 ms steps lose ≈ 1e-4 rad over 500 steps (a semi-implicit Euler
        // step is off by ~1 % of a period here); the energy term's
        // stiffness μh shows as a small ripple of E around E0.
        let p = OscillatorParams {
            e0: 0.5,
            k: TAU,
            mu: 20.0,
            slowdown: 1.0,
            scale_z: false,
        };
        for &(h, phase_tol, energy_tol) in &[(0.02, 2e-4, 5e-4), (0.001, 1e-9, 1e-8)] {
            let mut s = OscillatorState::on_limit_cycle(0.0, 0.5, TAU);
            let steps = (10.0 / h) as usize;
            for _ in 0..steps {
                s = p.rk4(s, h);
            }
            let theta = s.cycle_phase(TAU);
            let err = theta.min(TAU - theta);
            assert!(err < phase_tol, "h {h}: phase error {err}");
            let e = (s.energy(TAU) - 0.5).abs();
            assert!(e < energy_tol, "h {h}: energy error {e}");
        }
    }
}
