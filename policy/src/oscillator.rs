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

use std::f64::consts::{FRAC_PI_2, TAU};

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
    #[inline]
    fn derivative(&self, s: OscillatorState) -> OscillatorState {
        let e = s.energy(self.k);
        let zdot = -(self.mu / self.e0) * (e - self.e0) * s.z - self.k * self.k * s.u;
        OscillatorState {
            u: s.z * self.slowdown,
            z: if self.scale_z {
                zdot * self.slowdown
            } else {
                zdot
            },
        }
    }

    /// One classical fourth-order Runge–Kutta step of length `h` seconds.
    #[inline]
    pub fn rk4(&self, s: OscillatorState, h: f64) -> OscillatorState {
        let add = |a: OscillatorState, b: OscillatorState, c: f64| OscillatorState {
            u: a.u + c * b.u,
            z: a.z + c * b.z,
        };
        let k1 = self.derivative(s);
        let k2 = self.derivative(add(s, k1, 0.5 * h));
        let k3 = self.derivative(add(s, k2, 0.5 * h));
        let k4 = self.derivative(add(s, k3, h));
        OscillatorState {
            u: s.u + h / 6.0 * (k1.u + 2.0 * k2.u + 2.0 * k3.u + k4.u),
            z: s.z + h / 6.0 * (k1.z + 2.0 * k2.z + 2.0 * k3.z + k4.z),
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
