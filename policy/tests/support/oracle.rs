//! The policy tick as it was at commit 6b53bd5 (before the module split and
//! the tick-speed work), written out plainly from the crate's public
//! pieces: the oracle that `tests/trajectory.rs` compares the optimised
//! [`Policy`](motion_policy::Policy) with, tick by tick.
//!
//! Same arithmetic in the same order as that commit's `Policy::step_inner`
//! (two RK4 half-steps, forcing at start/middle/end summed per DOF in
//! kernel-visit order (kernel order on other banks), the exponential integrator with `φ1..φ3` from a
//! series below `x = 0.5`, the per-DOF `slowdown^(1 − e_j²/Σe²)` with
//! `powf`), so it reproduced that commit bit for bit; it is slow on
//! purpose (no caching, no SIMD). One rule added since (2026-12-20): at
//! the start of a tick whose `k` or `E0` differs from the previous tick's,
//! the oscillator state follows the modulation (`u ×= √(E0'/E0)·k/k'`,
//! `z ×= √(E0'/E0)`), as `Policy` does. Since 2026-12-21 the oracle also
//! restates the RK4 step, `atan2` phase and kernel recurrence (with the
//! library `exp`) itself instead of calling the crate's, so that the
//! crate's faster versions of those are compared with, not against
//! themselves.
#![allow(dead_code, unreachable_pub, missing_docs)]

use std::f64::consts::{PI, TAU};

use motion_policy::{
    KernelEval, OscillatorParams, OscillatorState, Pattern, PhaseCoupling, PolicyConfig, Ramp,
    TempoMode, cycle_phase_from_kernel_phase,
};

/// `OscillatorParams::rk4` as of 2026-12-20: one classical RK4 step of
/// eqs 1, 2, 7.
fn rk4(p: &OscillatorParams, s: OscillatorState, h: f64) -> OscillatorState {
    let derivative = |s: OscillatorState| {
        let e = 0.5 * s.z * s.z + 0.5 * p.k * p.k * s.u * s.u;
        let zdot = -(p.mu / p.e0) * (e - p.e0) * s.z - p.k * p.k * s.u;
        OscillatorState {
            u: s.z * p.slowdown,
            z: if p.scale_z { zdot * p.slowdown } else { zdot },
        }
    };
    let add = |a: OscillatorState, b: OscillatorState, c: f64| OscillatorState {
        u: a.u + c * b.u,
        z: a.z + c * b.z,
    };
    let k1 = derivative(s);
    let k2 = derivative(add(s, k1, 0.5 * h));
    let k3 = derivative(add(s, k2, 0.5 * h));
    let k4 = derivative(add(s, k3, h));
    OscillatorState {
        u: s.u + h / 6.0 * (k1.u + 2.0 * k2.u + 2.0 * k3.u + k4.u),
        z: s.z + h / 6.0 * (k1.z + 2.0 * k2.z + 2.0 * k3.z + k4.z),
    }
}

/// The paper's kernel phase `φ = atan2(z, k u)` (library `atan2`).
fn kernel_phase(s: OscillatorState, k: f64) -> f64 {
    s.z.atan2(k * s.u)
}

/// `KernelEval::visit` as of 2026-12-20 for the default uniform grid of
/// `n` kernels of width `h` (centre 0 at `−π`): every kernel above
/// `e^-40` of the nearest, in the recurrence's visit order, with the
/// library `exp`. Returns `(index, Ψ)` pairs relative to the nearest.
fn visit_uniform(phi: f64, n: usize, h: f64) -> Vec<(usize, f64)> {
    const CUTOFF: f64 = 40.0;
    let floor = (-CUTOFF).exp();
    let spacing = TAU / n as f64;
    let q = (-h * spacing * spacing).exp();
    let c0 = -PI;
    let offset = phi - c0;
    let offset = if (0.0..=TAU).contains(&offset) {
        offset
    } else {
        offset.rem_euclid(TAU)
    };
    let x = offset / spacing;
    let mut i0 = x.round() as usize;
    let delta = (x - i0 as f64) * spacing;
    while i0 >= n {
        i0 -= n;
    }
    let hd = h * spacing;
    let up_ratio0 = (hd * delta - 0.5 * hd * spacing).exp();
    let down_ratio0 = if up_ratio0 > 1e-150 {
        q / up_ratio0
    } else {
        (-hd * delta - 0.5 * hd * spacing).exp()
    };
    let (mut up_value, mut up_ratio, mut up_i) = (1.0, up_ratio0, i0);
    let (mut down_value, mut down_ratio) = (down_ratio0, down_ratio0 * q);
    let mut down_i = if i0 == 0 { n - 1 } else { i0 - 1 };
    let mut out = Vec::new();
    let (mut up_live, mut down_live) = (true, true);
    for step in 0..n {
        if up_live {
            if up_value < floor {
                up_live = false;
            } else {
                out.push((up_i, up_value));
                up_value *= up_ratio;
                up_ratio *= q;
                up_i = if up_i + 1 == n { 0 } else { up_i + 1 };
            }
        }
        if down_live && step + 1 < n {
            if down_value < floor {
                down_live = false;
            } else {
                out.push((down_i, down_value));
                down_value *= down_ratio;
                down_ratio *= q;
                down_i = if down_i == 0 { n - 1 } else { down_i - 1 };
            }
        }
        if !up_live && !down_live {
            break;
        }
    }
    let far = 2.0 * PI * h * (PI - delta.abs());
    if far < CUTOFF {
        out.push((i0, (-far).exp()));
    }
    out
}

#[derive(Debug, Clone, Copy)]
struct Etd {
    decay: f64,
    w0: f64,
    wm: f64,
    w1: f64,
}

fn phi_functions(x: f64) -> (f64, f64, f64) {
    if x < 0.5 {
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

impl Etd {
    fn new(lambda: f64, h: f64) -> Self {
        let x = lambda * h;
        let (p1, p2, p3) = phi_functions(x);
        Self {
            decay: (-x).exp(),
            w0: h * (p1 - 3.0 * p2 + 4.0 * p3),
            wm: h * (4.0 * p2 - 8.0 * p3),
            w1: h * (-p2 + 4.0 * p3),
        }
    }
}

/// The reference policy (one oscillator, `n` DOFs).
#[derive(Debug, Clone)]
pub struct Oracle {
    n: usize,
    dt: f64,
    k0: f64,
    mu: f64,
    beta: f64,
    tempo: TempoMode,
    coupling: PhaseCoupling,
    bank: KernelEval,
    /// `wz[i][j]`, `wb[i][j]`: kernel-major.
    wz: Vec<Vec<f64>>,
    wb: Vec<Vec<f64>>,
    pub osc: OscillatorState,
    /// `(k, E0)` of the oscillator's last step.
    osc_at: (f64, f64),
    pub y: Vec<f64>,
    pub ydot: Vec<f64>,
    e0: Ramp,
    k: Ramp,
    midpoint: Vec<Ramp>,
    alpha_u: Ramp,
    alpha_y: Ramp,
    pub ticks: u64,
}

impl Oracle {
    pub fn new(pattern: &Pattern, config: &PolicyConfig) -> Self {
        let n = pattern.dofs();
        let nk = pattern.kernels.len();
        let wz = (0..nk)
            .map(|i| (0..n).map(|j| pattern.weights[j][i][0]).collect())
            .collect();
        let wb = (0..nk)
            .map(|i| (0..n).map(|j| pattern.weights[j][i][1]).collect())
            .collect();
        let k0 = pattern.k0();
        let theta = config.initial_phase.unwrap_or(pattern.initial_phase);
        let y0 = config
            .initial_position
            .clone()
            .unwrap_or_else(|| pattern.initial_position.clone());
        let bank = KernelEval::new(&pattern.kernels);
        let mut o = Self {
            n,
            dt: config.dt,
            k0,
            mu: pattern.mu,
            beta: pattern.beta,
            tempo: config.tempo,
            coupling: config.phase_coupling,
            bank,
            wz,
            wb,
            osc: OscillatorState::on_limit_cycle(theta, pattern.e0, k0),
            osc_at: (k0, pattern.e0),
            y: y0,
            ydot: vec![0.0; n],
            e0: Ramp::new(pattern.e0),
            k: Ramp::new(k0),
            midpoint: pattern.midpoint.iter().map(|&m| Ramp::new(m)).collect(),
            alpha_u: Ramp::new(config.alpha_u),
            alpha_y: Ramp::new(config.alpha_y),
            ticks: 0,
        };
        o.ydot = o.velocity_at_rest();
        o
    }

    fn tempo_factor(&self, k: f64) -> f64 {
        match self.tempo {
            TempoMode::ShapePreserving => k / self.k0,
            TempoMode::Paper => 1.0,
        }
    }

    fn velocity_at_rest(&self) -> Vec<f64> {
        let (k, e0) = (self.k.value(), self.e0.value());
        let f = self.forcing(self.osc, k, e0);
        let s = self.tempo_factor(k);
        (0..self.n)
            .map(|j| s * (self.beta * (self.midpoint[j].value() - self.y[j]) + f[j]))
            .collect()
    }

    /// Eq 4 for every DOF: on a uniform grid summed per DOF in kernel-visit
    /// order, otherwise over the normalised activations in kernel order.
    pub fn forcing(&self, s: OscillatorState, k: f64, e0: f64) -> Vec<f64> {
        let phi = kernel_phase(s, k);
        let (z, sqrt_e0) = (s.z, e0.sqrt());
        if !self.bank.is_uniform() {
            let nk = self.bank.bank().len();
            let (mut psi, mut active) = (vec![0.0; nk], vec![0usize; nk]);
            let count = self.bank.normalized(phi, &mut psi, &mut active);
            let mut out = vec![0.0; self.n];
            for &i in &active[..count] {
                let (a, b) = (psi[i] * z, psi[i] * sqrt_e0);
                for (j, o) in out.iter_mut().enumerate() {
                    *o += a * self.wz[i][j] + b * self.wb[i][j];
                }
            }
            return out;
        }
        let bank = self.bank.bank();
        // (A uniform grid as `KernelBank::uniform` makes it.)
        assert_eq!(bank.centers[0], -PI, "the oracle's grid starts at −π");
        let mut sum = 0.0;
        let visited: Vec<(usize, f64, f64)> = visit_uniform(phi, bank.len(), bank.widths[0])
            .into_iter()
            .map(|(i, psi)| {
                sum += psi;
                (i, psi * z, psi * sqrt_e0)
            })
            .collect();
        let inv = 1.0 / sum;
        (0..self.n)
            .map(|j| {
                let mut acc = 0.0;
                for &(i, a, b) in &visited {
                    acc += a * self.wz[i][j] + b * self.wb[i][j];
                }
                acc * inv
            })
            .collect()
    }

    /// `Policy::set_targets` (validation left to the policy under test).
    pub fn set_targets(
        &mut self,
        e0: f64,
        k: f64,
        midpoint: &[f64],
        alpha_u: f64,
        alpha_y: f64,
        ramp: f64,
    ) {
        let set = |r: &mut Ramp, v: f64| {
            if v != r.target() {
                r.set(v, ramp);
            }
        };
        set(&mut self.e0, e0);
        set(&mut self.k, k);
        for (r, &v) in self.midpoint.iter_mut().zip(midpoint) {
            set(r, v);
        }
        set(&mut self.alpha_u, alpha_u);
        set(&mut self.alpha_y, alpha_y);
    }

    /// `Policy::reset`.
    pub fn reset(&mut self, theta: f64, y0: &[f64]) {
        self.osc = OscillatorState::on_limit_cycle(theta, self.e0.value(), self.k.value());
        self.osc_at = (self.k.value(), self.e0.value());
        self.y.copy_from_slice(y0);
        self.ticks = 0;
        self.ydot = self.velocity_at_rest();
    }

    pub fn phase(&self) -> f64 {
        cycle_phase_from_kernel_phase(kernel_phase(self.osc, self.k.value()))
    }

    pub fn energy(&self) -> f64 {
        self.osc.energy(self.k.value())
    }

    pub fn midpoint(&self) -> Vec<f64> {
        self.midpoint.iter().map(Ramp::value).collect()
    }

    /// One tick; `measured` feeds eqs 7–8 as `Policy::step_measured`.
    pub fn step(&mut self, measured: Option<&[f64]>) {
        let h = self.dt;
        let (k, e0) = (self.k.value(), self.e0.value());
        if self.osc_at != (k, e0) {
            let (k_old, e0_old) = self.osc_at;
            let r = (e0 / e0_old).sqrt();
            self.osc.u *= r * (k_old / k);
            self.osc.z *= r;
            self.osc_at = (k, e0);
        }
        let s = self.tempo_factor(k);
        let (alpha_u, alpha_y) = (self.alpha_u.value(), self.alpha_y.value());
        let (slowdown, e2) = match measured {
            Some(m) if alpha_u > 0.0 => {
                let e2: f64 = m.iter().zip(&self.y).map(|(a, b)| (a - b) * (a - b)).sum();
                (1.0 / (1.0 + alpha_u * e2), e2)
            }
            _ => (1.0, 0.0),
        };
        let p = OscillatorParams {
            e0,
            k,
            mu: self.mu,
            slowdown,
            scale_z: self.coupling == PhaseCoupling::TimeScaling,
        };
        let start = self.osc;
        let mid = rk4(&p, start, 0.5 * h);
        let end = rk4(&p, mid, 0.5 * h);
        let f0 = self.forcing(start, k, e0);
        let fm = self.forcing(mid, k, e0);
        let f1 = self.forcing(end, k, e0);

        let coupled_y = if measured.is_some() { alpha_y } else { 0.0 };
        let lambda = s * self.beta + coupled_y;
        let w = Etd::new(lambda, h);
        let shared = self.coupling == PhaseCoupling::TimeScaling && slowdown < 1.0;
        let beta = self.beta;
        for j in 0..self.n {
            let ym = self.midpoint[j].value();
            let y = self.y[j];
            let (sj, wj, lj) = match measured {
                Some(m) if shared => {
                    let ej = m[j] - y;
                    let share = (ej * ej / e2).min(1.0);
                    let sj = s * slowdown.powf(1.0 - share);
                    if sj == s {
                        (s, w, lambda)
                    } else {
                        let lj = sj * beta + coupled_y;
                        (sj, Etd::new(lj, h), lj)
                    }
                }
                _ => (s, w, lambda),
            };
            let drive = match measured {
                Some(m) => sj * beta * ym + coupled_y * m[j],
                None => s * beta * ym,
            };
            let g1 = drive + sj * f1[j];
            let next = wj.decay * y
                + wj.w0 * (drive + sj * f0[j])
                + wj.wm * (drive + sj * fm[j])
                + wj.w1 * g1;
            self.y[j] = next;
            self.ydot[j] = g1 - lj * next;
        }
        self.osc = end;
        self.ticks += 1;
        self.e0.advance(h);
        self.k.advance(h);
        self.alpha_u.advance(h);
        self.alpha_y.advance(h);
        for r in &mut self.midpoint {
            r.advance(h);
        }
    }
}
