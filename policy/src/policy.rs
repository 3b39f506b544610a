//! The running multi-DOF policy: one oscillator driving one first-order
//! transformation system per DOF (paper eqs 1–5, 7, 8; Fig 4), with smooth
//! online modulation (Fig 8).
//!
//! # Integration
//! Each tick of length `h`:
//! 1. the oscillator is advanced by two classical RK4 half-steps (its
//!    perturbation slow-down `1/(1+α_u‖ỹ−y‖²)` is taken at the tick start);
//! 2. the forcing term ([`crate::forcing`]) is evaluated at the start,
//!    middle and end of the tick (the start value is reused from the
//!    previous tick's end when nothing changed, so a tick costs two kernel
//!    evaluations);
//! 3. each DOF's linear equation `ẏ = −λ y + g(t)` is integrated exactly for
//!    its stiff part `λ = sβ + α_y` with `g` interpolated quadratically
//!    through the three points ([`crate::etd`]).
//!
//! The step is allocation-free, branch-light and deterministic: the same
//! pattern, configuration and inputs give bit-identical trajectories.
//! Configuration, tempo modes and modulation are in [`crate::config`].

use crate::config::{
    DT_RANGE, EffectiveParams, Frequency, MAX_MU_DT, Modulation, PhaseCoupling, PolicyConfig,
    TempoMode, check_frequency,
};
use crate::error::{
    PolicyError, Result, check_finite_slice, check_len, check_non_negative, check_positive,
    check_range, check_scale,
};
use crate::etd::EtdWeights;
use crate::forcing::Forcing;
use crate::oscillator::{OscillatorParams, OscillatorState, cycle_phase_from_kernel_phase};
use crate::pattern::Pattern;
use crate::ramp::Ramp;

/// A pattern being played: state, parameters and scratch buffers.
#[derive(Debug, Clone)]
pub struct Policy {
    n: usize,
    dt: f64,
    k0: f64,
    e0_fit: f64,
    mu: f64,
    beta: f64,
    tempo: TempoMode,
    phase_coupling: PhaseCoupling,
    /// The weights and the kernel evaluation (eq 4).
    forcing: Forcing,
    midpoint_fit: Vec<f64>,

    t: f64,
    ticks: u64,
    osc: OscillatorState,
    y: Vec<f64>,
    ydot: Vec<f64>,

    e0: Ramp,
    k: Ramp,
    midpoint: Vec<Ramp>,
    alpha_u: Ramp,
    alpha_y: Ramp,

    // Scratch, sized once (length `forcing.stride()`).
    f_start: Vec<f64>,
    f_mid: Vec<f64>,
    f_end: Vec<f64>,
    /// `(k, e0)` the cached `f_end` was computed at; `None` = stale.
    f_end_at: Option<(f64, f64)>,
    etd: EtdWeights,
    /// Current midpoint per DOF (mirrors `midpoint` ramps, contiguous for the tick).
    ym: Vec<f64>,
}

impl Policy {
    /// Builds a policy from a validated pattern.
    pub fn new(pattern: &Pattern, config: &PolicyConfig) -> Result<Self> {
        pattern.validate()?;
        let n = pattern.dofs();
        check_range("dt", config.dt, DT_RANGE.0, DT_RANGE.1)?;
        check_non_negative("alpha_u", config.alpha_u)?;
        check_non_negative("alpha_y", config.alpha_y)?;
        let k0 = pattern.k0();
        check_frequency(k0, config.dt)?;
        if pattern.mu * config.dt > MAX_MU_DT {
            return Err(PolicyError::InvalidParameter {
                name: "mu",
                value: pattern.mu,
                reason: "mu * dt must be <= 2.5 for a stable oscillator step",
            });
        }
        let forcing = Forcing::new(pattern);
        let stride = forcing.stride();
        let theta = config.initial_phase.unwrap_or(pattern.initial_phase);
        if !theta.is_finite() {
            return Err(PolicyError::InvalidParameter {
                name: "initial_phase",
                value: theta,
                reason: "must be finite",
            });
        }
        let y0 = match &config.initial_position {
            Some(y) => {
                check_len("initial position", n, y.len())?;
                check_finite_slice("initial_position", y)?;
                y.clone()
            }
            None => pattern.initial_position.clone(),
        };
        let mut p = Self {
            n,
            dt: config.dt,
            k0,
            e0_fit: pattern.e0,
            mu: pattern.mu,
            beta: pattern.beta,
            tempo: config.tempo,
            phase_coupling: config.phase_coupling,
            forcing,
            midpoint_fit: pattern.midpoint.clone(),
            t: 0.0,
            ticks: 0,
            osc: OscillatorState::on_limit_cycle(theta, pattern.e0, k0),
            y: y0,
            ydot: vec![0.0; n],
            e0: Ramp::new(pattern.e0),
            k: Ramp::new(k0),
            midpoint: pattern.midpoint.iter().map(|&m| Ramp::new(m)).collect(),
            alpha_u: Ramp::new(config.alpha_u),
            alpha_y: Ramp::new(config.alpha_y),
            f_start: vec![0.0; stride],
            f_mid: vec![0.0; stride],
            f_end: vec![0.0; stride],
            f_end_at: None,
            etd: EtdWeights::new(pattern.beta, config.dt),
            ym: pattern.midpoint.clone(),
        };
        p.ydot = p.velocity_at_rest();
        Ok(p)
    }

    fn velocity_at_rest(&mut self) -> Vec<f64> {
        let (k, e0) = (self.k.value(), self.e0.value());
        let mut f = vec![0.0; self.forcing.stride()];
        self.forcing.eval(self.osc, k, e0, &mut f);
        let s = self.tempo_factor(k);
        (0..self.n)
            .map(|j| s * (self.beta * (self.midpoint[j].value() - self.y[j]) + f[j]))
            .collect()
    }

    /// Number of DOFs.
    pub fn dofs(&self) -> usize {
        self.n
    }
    /// Tick length, seconds.
    pub fn dt(&self) -> f64 {
        self.dt
    }
    /// Time since start, seconds (ticks × dt).
    pub fn time(&self) -> f64 {
        self.t
    }
    /// Ticks taken since start.
    pub fn ticks(&self) -> u64 {
        self.ticks
    }
    /// Desired positions `y` per DOF.
    pub fn position(&self) -> &[f64] {
        &self.y
    }
    /// Desired velocities `ẏ` per DOF (unit/s), at the end of the last tick.
    pub fn velocity(&self) -> &[f64] {
        &self.ydot
    }
    /// Oscillator state.
    pub fn oscillator(&self) -> OscillatorState {
        self.osc
    }
    /// Oscillator energy `E`.
    pub fn energy(&self) -> f64 {
        self.osc.energy(self.k.value())
    }
    /// Increasing cycle phase `θ ∈ [0, 2π)`, rad.
    pub fn phase(&self) -> f64 {
        cycle_phase_from_kernel_phase(self.osc.kernel_phase(self.k.value()))
    }
    /// Fitted base frequency `k0`, rad/s.
    pub fn base_k(&self) -> f64 {
        self.k0
    }
    /// Fitted energy `E0`.
    pub fn base_e0(&self) -> f64 {
        self.e0_fit
    }
    /// Fitted midpoint per DOF.
    pub fn base_midpoint(&self) -> &[f64] {
        &self.midpoint_fit
    }
    /// Tempo mode.
    pub fn tempo(&self) -> TempoMode {
        self.tempo
    }
    /// True while any parameter is still ramping.
    pub fn is_ramping(&self) -> bool {
        self.e0.is_moving()
            || self.k.is_moving()
            || self.alpha_u.is_moving()
            || self.alpha_y.is_moving()
            || self.midpoint.iter().any(Ramp::is_moving)
    }

    /// Current (mid-ramp) `E0`, `k` (rad/s), `α_u`, `α_y` (1/s), without
    /// allocating; the current midpoint is [`Policy::midpoint`].
    pub fn effective_scalars(&self) -> [f64; 4] {
        [
            self.e0.value(),
            self.k.value(),
            self.alpha_u.value(),
            self.alpha_y.value(),
        ]
    }

    /// Current effective parameters (allocates: not for the tick path).
    pub fn effective(&self) -> EffectiveParams {
        EffectiveParams {
            e0: self.e0.value(),
            k: self.k.value(),
            midpoint: self.midpoint.iter().map(Ramp::value).collect(),
            alpha_u: self.alpha_u.value(),
            alpha_y: self.alpha_y.value(),
        }
    }

    /// The parameters the ramps are heading to (allocates).
    pub fn targets(&self) -> EffectiveParams {
        EffectiveParams {
            e0: self.e0.target(),
            k: self.k.target(),
            midpoint: self.midpoint.iter().map(Ramp::target).collect(),
            alpha_u: self.alpha_u.target(),
            alpha_y: self.alpha_y.target(),
        }
    }

    /// Resolves a user-level modulation into parameter targets without
    /// applying it (so callers can check limits first).
    pub fn resolve(&self, m: &Modulation) -> Result<EffectiveParams> {
        check_non_negative("ramp", m.ramp)?;
        let mut out = self.targets();
        if let Some(a) = m.amplitude_scale {
            check_scale("amplitude_scale", a)?;
            out.e0 = a * a * self.e0_fit;
        }
        if let Some(f) = m.frequency {
            let k = match f {
                Frequency::Hz(hz) => {
                    check_positive("frequency_hz", hz)?;
                    std::f64::consts::TAU * hz
                }
                Frequency::Scale(s) => {
                    check_scale("frequency_scale", s)?;
                    s * self.k0
                }
            };
            check_frequency(k, self.dt)?;
            out.k = k;
        }
        if let Some(off) = &m.midpoint_offset {
            check_len("midpoint offset", self.n, off.len())?;
            check_finite_slice("midpoint_offset", off)?;
            for (j, o) in off.iter().enumerate() {
                out.midpoint[j] = self.midpoint_fit[j] + o;
            }
        }
        if let Some(a) = m.alpha_u {
            out.alpha_u = check_non_negative("alpha_u", a)?;
        }
        if let Some(a) = m.alpha_y {
            out.alpha_y = check_non_negative("alpha_y", a)?;
        }
        Ok(out)
    }

    /// Applies a user-level modulation; returns the targets now in force.
    pub fn modulate(&mut self, m: &Modulation) -> Result<EffectiveParams> {
        let targets = self.resolve(m)?;
        self.set_targets(&targets, m.ramp)?;
        Ok(targets)
    }

    /// Sets raw parameter targets (`E0`, `k`, `y_m`, gains) with one ramp time.
    pub fn set_targets(&mut self, p: &EffectiveParams, ramp: f64) -> Result<()> {
        check_non_negative("ramp", ramp)?;
        check_positive("e0", p.e0)?;
        check_frequency(p.k, self.dt)?;
        check_len("midpoint", self.n, p.midpoint.len())?;
        check_finite_slice("midpoint", &p.midpoint)?;
        check_non_negative("alpha_u", p.alpha_u)?;
        check_non_negative("alpha_y", p.alpha_y)?;
        let set = |r: &mut Ramp, v: f64| {
            if v != r.target() {
                r.set(v, ramp);
            }
        };
        set(&mut self.e0, p.e0);
        set(&mut self.k, p.k);
        for (r, &v) in self.midpoint.iter_mut().zip(&p.midpoint) {
            set(r, v);
        }
        set(&mut self.alpha_u, p.alpha_u);
        set(&mut self.alpha_y, p.alpha_y);
        for (ym, r) in self.ym.iter_mut().zip(&self.midpoint) {
            *ym = r.value();
        }
        Ok(())
    }

    /// Current (ramped) midpoint `y_m` per DOF.
    pub fn midpoint(&self) -> &[f64] {
        &self.ym
    }

    /// Restarts at cycle phase `theta` (on the current limit cycle) and
    /// position `y0`; time and tick count go back to zero.
    pub fn reset(&mut self, theta: f64, y0: &[f64]) -> Result<()> {
        check_len("initial position", self.n, y0.len())?;
        check_finite_slice("initial_position", y0)?;
        if !theta.is_finite() {
            return Err(PolicyError::InvalidParameter {
                name: "initial_phase",
                value: theta,
                reason: "must be finite",
            });
        }
        self.osc = OscillatorState::on_limit_cycle(theta, self.e0.value(), self.k.value());
        self.y.copy_from_slice(y0);
        self.t = 0.0;
        self.ticks = 0;
        self.f_end_at = None;
        self.ydot = self.velocity_at_rest();
        Ok(())
    }

    #[inline]
    fn tempo_factor(&self, k: f64) -> f64 {
        match self.tempo {
            TempoMode::ShapePreserving => k / self.k0,
            TempoMode::Paper => 1.0,
        }
    }

    /// Advances one tick with ideal tracking (no perturbation coupling).
    #[inline]
    pub fn step(&mut self) {
        self.step_inner(None);
    }

    /// Advances one tick with the measured positions `ỹ` (one per DOF)
    /// feeding the coupling terms of eqs 7–8. Non-finite measurements are
    /// the caller's to reject; they are checked in debug builds only.
    #[inline]
    pub fn step_measured(&mut self, measured: &[f64]) -> Result<()> {
        check_len("measured positions", self.n, measured.len())?;
        debug_assert!(measured.iter().all(|v| v.is_finite()));
        self.step_inner(Some(measured));
        Ok(())
    }

    fn step_inner(&mut self, measured: Option<&[f64]>) {
        let h = self.dt;
        let (k, e0) = (self.k.value(), self.e0.value());
        let s = self.tempo_factor(k);
        let (alpha_u, alpha_y) = (self.alpha_u.value(), self.alpha_y.value());

        let (slowdown, e2) = match measured {
            Some(m) if alpha_u > 0.0 => {
                let e2: f64 = m.iter().zip(&self.y).map(|(a, b)| (a - b) * (a - b)).sum();
                (1.0 / (1.0 + alpha_u * e2), e2)
            }
            _ => (1.0, 0.0),
        };
        let osc_params = OscillatorParams {
            e0,
            k,
            mu: self.mu,
            slowdown,
            scale_z: self.phase_coupling == PhaseCoupling::TimeScaling,
        };
        let start = self.osc;
        let mid = osc_params.rk4(start, 0.5 * h);
        let end = osc_params.rk4(mid, 0.5 * h);

        // Forcing at the tick start: reuse the previous end when valid.
        let mut buf = std::mem::take(&mut self.f_start);
        if self.f_end_at == Some((k, e0)) {
            std::mem::swap(&mut buf, &mut self.f_end);
        } else {
            self.forcing.eval(start, k, e0, &mut buf);
        }
        self.f_start = buf;
        let mut buf = std::mem::take(&mut self.f_mid);
        self.forcing.eval(mid, k, e0, &mut buf);
        self.f_mid = buf;
        let mut buf = std::mem::take(&mut self.f_end);
        self.forcing.eval(end, k, e0, &mut buf);
        self.f_end = buf;
        self.f_end_at = Some((k, e0));

        let coupled_y = if measured.is_some() { alpha_y } else { 0.0 };
        let lambda = s * self.beta + coupled_y;
        if self.etd.lambda != lambda {
            self.etd = EtdWeights::new(lambda, h);
        }
        let w = self.etd;
        let sb = s * self.beta;
        let (f0, fm, f1) = (&self.f_start, &self.f_mid, &self.f_end);
        let rows = self.y.iter_mut().zip(self.ydot.iter_mut()).zip(&self.ym);
        // DOFs that share the slow-down: see `PhaseCoupling::TimeScaling`.
        let shared = self.phase_coupling == PhaseCoupling::TimeScaling && slowdown < 1.0;
        let beta = self.beta;
        match measured {
            Some(m) => {
                for (j, ((y, yd), &ym)) in rows.enumerate() {
                    // A DOF's share of the error decides how much of the
                    // oscillator's slow-down its own dynamics take: none for
                    // the DOF(s) carrying the perturbation (eq 8 as printed),
                    // all of it for DOFs that track, so they wait on their
                    // path. With one DOF its share is 1: eq 8 exactly.
                    let (sj, wj, lj) = if shared {
                        let ej = m[j] - *y;
                        let share = (ej * ej / e2).min(1.0);
                        let sj = s * slowdown.powf(1.0 - share);
                        if sj == s {
                            (s, w, lambda)
                        } else {
                            let lj = sj * beta + coupled_y;
                            (sj, EtdWeights::new(lj, h), lj)
                        }
                    } else {
                        (s, w, lambda)
                    };
                    let drive = sj * beta * ym + coupled_y * m[j];
                    let g1 = drive + sj * f1[j];
                    let next = wj.decay * *y
                        + wj.w0 * (drive + sj * f0[j])
                        + wj.wm * (drive + sj * fm[j])
                        + wj.w1 * g1;
                    *y = next;
                    *yd = g1 - lj * next;
                }
            }
            None => {
                for (j, ((y, yd), &ym)) in rows.enumerate() {
                    let drive = sb * ym;
                    let g1 = drive + s * f1[j];
                    let next = w.decay * *y
                        + w.w0 * (drive + s * f0[j])
                        + w.wm * (drive + s * fm[j])
                        + w.w1 * g1;
                    *y = next;
                    *yd = g1 - lambda * next;
                }
            }
        }
        self.osc = end;
        self.ticks += 1;
        self.t = self.ticks as f64 * h;

        self.e0.advance(h);
        self.k.advance(h);
        self.alpha_u.advance(h);
        self.alpha_y.advance(h);
        for (r, ym) in self.midpoint.iter_mut().zip(&mut self.ym) {
            if r.is_moving() {
                r.advance(h);
                *ym = r.value();
            }
        }
    }
}
