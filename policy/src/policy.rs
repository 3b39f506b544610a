//! The running multi-DOF policy: one oscillator driving one first-order
//! transformation system per DOF (paper eqs 1–5, 7, 8; Fig 4), with smooth
//! online modulation (Fig 8).
//!
//! # Integration
//! Each tick of length `h`:
//! 1. the oscillator is advanced by two classical RK4 half-steps (its
//!    perturbation slow-down `1/(1+α_u‖ỹ−y‖²)` is taken at the tick start);
//! 2. the forcing term is evaluated at the start, middle and end of the tick
//!    (the start value is reused from the previous tick's end when nothing
//!    changed, so a tick costs two kernel evaluations);
//! 3. each DOF's linear equation `ẏ = −λ y + g(t)` is integrated exactly for
//!    its stiff part `λ = sβ + α_y` with `g` interpolated quadratically
//!    through the three points (an exponential integrator that reduces to
//!    Simpson's rule when `λh → 0`, and stays accurate when `λh` is large).
//!
//! The step is allocation-free, branch-light and deterministic: the same
//! pattern, configuration and inputs give bit-identical trajectories.
//!
//! # Tempo modes
//! In the paper's form ([`TempoMode::Paper`]) frequency modulation changes
//! only `k`; since `β` does not scale with `k`, the low-pass filter of eq 3
//! shapes the output differently at another tempo (Fig 8C doubles `k` and
//! multiplies `E0` by 4 to keep the amplitude). In the default
//! [`TempoMode::ShapePreserving`], the transformation system is time-scaled
//! by `s = k/k0` (`ẏ = s(β(y_m−y) + f) + α_y(ỹ−y)`), which on the limit
//! cycle equals scaling `β` by `k/k0` and `E0` by `(k/k0)²`: the output is
//! exactly the learned waveform played faster, at the same amplitude.

use serde::{Deserialize, Serialize};

use crate::error::{PolicyError, Result, check_non_negative, check_positive, check_range};
use crate::kernels::KernelEval;
use crate::oscillator::{OscillatorParams, OscillatorState, cycle_phase_from_kernel_phase};
use crate::pattern::Pattern;
use crate::ramp::Ramp;

/// Smallest and largest tick, seconds (0.1 ms to 20 ms).
pub const DT_RANGE: (f64, f64) = (1e-4, 0.02);

/// At least this many ticks per oscillation period (keeps RK4 accurate).
const MIN_TICKS_PER_PERIOD: f64 = 10.0;

/// Largest `μ · dt` accepted (RK4 on the energy term stays stable and
/// accurate well inside its limit of ≈2.8 for half-steps).
const MAX_MU_DT: f64 = 2.5;

/// How frequency modulation treats the transformation system.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TempoMode {
    /// Time-scale eq 3 by `k/k0`: same waveform, played faster (default).
    #[default]
    ShapePreserving,
    /// The paper's literal form: only `k` changes.
    Paper,
}

/// How the measured position slows the oscillator (eq 7).
///
/// The paper slows only `u̇`; `ż = −k²u − …` keeps running, so the state
/// keeps turning and the energy sags while blocked. Scaling `ż` by the same
/// factor makes the perturbation a pure slow-down of the oscillator's own
/// time: the limit cycle and energy are untouched and the rhythm waits
/// more firmly, which is what a robot user expects from "pause while
/// blocked". On the Fig 3 task (ỹ frozen 1.5–3.0 s, α_u = 200, α_y = 50),
/// between 1.7 and 2.7 s the phase advances at ~7 % of its nominal rate
/// with time scaling and E stays at E0; with the paper's form it advances
/// at ~16 % and E sags to ~0.35. In both, the phase moves on quickly where
/// the planned `y` passes the held value again (the error, hence the
/// slow-down, vanishes there). Time scaling is the default.
///
/// With several DOFs, time scaling also slows each DOF's own dynamics
/// (eq 3) by the part of the slow-down that its error does not explain:
/// a DOF carrying a share `e_j²/Σe²` of the error is slowed by
/// `slowdown^(1 − share)`. The blocked DOF keeps eq 8 as printed (its
/// forcing keeps the error, hence the pause, alive), while the DOFs that
/// follow their setpoints wait on their path; with eq 8 as printed they
/// relax to `y_m + f(φ)/β`, off the pattern by `ẏ/β` (0.5–1.5 rad on a
/// 1 Hz gait, into the joint limits). One DOF: exactly the printed form.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PhaseCoupling {
    /// Scale the whole oscillator's time by `1/(1+α_u‖ỹ−y‖²)` (default).
    #[default]
    TimeScaling,
    /// The paper's eq 7 literally: scale `u̇` only.
    Paper,
}

/// Static configuration of a running policy.
#[derive(Debug, Clone, PartialEq)]
pub struct PolicyConfig {
    /// Tick length, seconds, in [`DT_RANGE`]. Default 1 ms.
    pub dt: f64,
    /// Tempo mode for frequency modulation. Default shape-preserving.
    pub tempo: TempoMode,
    /// How `α_u` slows the oscillator (default time scaling).
    pub phase_coupling: PhaseCoupling,
    /// Phase coupling gain `α_u` of eq 7 (default 0: no coupling).
    pub alpha_u: f64,
    /// Position coupling gain `α_y` of eq 8, 1/s (default 0).
    pub alpha_y: f64,
    /// Cycle phase to start at, rad; default the demonstration's.
    pub initial_phase: Option<f64>,
    /// Position to start from per DOF; default the demonstration's first sample.
    pub initial_position: Option<Vec<f64>>,
}

impl Default for PolicyConfig {
    fn default() -> Self {
        Self {
            dt: 1e-3,
            tempo: TempoMode::default(),
            phase_coupling: PhaseCoupling::default(),
            alpha_u: 0.0,
            alpha_y: 0.0,
            initial_phase: None,
            initial_position: None,
        }
    }
}

/// Effective parameter values at this instant (after ramps).
#[derive(Debug, Clone, PartialEq)]
pub struct EffectiveParams {
    /// Energy `E0`.
    pub e0: f64,
    /// Angular frequency `k`, rad/s.
    pub k: f64,
    /// Baseline per DOF.
    pub midpoint: Vec<f64>,
    /// Phase coupling gain `α_u`.
    pub alpha_u: f64,
    /// Position coupling gain `α_y`, 1/s.
    pub alpha_y: f64,
}

/// A modulation request in user-level terms (each `None` leaves that knob).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Modulation {
    /// Amplitude factor on `y − y_m` (maps to `E0 = A² E0_fit`); in (0, 100].
    pub amplitude_scale: Option<f64>,
    /// Frequency, absolute or relative to the fitted one.
    pub frequency: Option<Frequency>,
    /// Offset added to the fitted midpoint, per DOF (length = DOFs).
    pub midpoint_offset: Option<Vec<f64>>,
    /// New `α_u`.
    pub alpha_u: Option<f64>,
    /// New `α_y`, 1/s.
    pub alpha_y: Option<f64>,
    /// Transition time, seconds (0 = immediate, still continuous in `y`).
    pub ramp: f64,
}

/// A frequency setting.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Frequency {
    /// Absolute frequency, Hz.
    Hz(f64),
    /// Factor on the fitted frequency.
    Scale(f64),
}

/// Precomputed exponential-integrator weights for one `(λ, h)`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct EtdWeights {
    lambda: f64,
    decay: f64,
    w0: f64,
    wm: f64,
    w1: f64,
}

impl EtdWeights {
    fn new(lambda: f64, h: f64) -> Self {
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

/// `φ1, φ2, φ3` of the exponential integrators, evaluated at `−x`.
fn phi_functions(x: f64) -> (f64, f64, f64) {
    if x < 0.5 {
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
    bank: KernelEval,
    /// DOF count rounded up to a multiple of 16: the weight rows and forcing
    /// buffers are padded with zeros so the forcing loop runs only full
    /// 16-wide blocks (four independent vector accumulators).
    stride: usize,
    /// `w_z` weights, kernel-major: `wz[i * stride + j]`.
    wz: Vec<f64>,
    /// Bias weights, kernel-major.
    wb: Vec<f64>,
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

    // Scratch, sized once.
    psi: Vec<f64>,
    active: Vec<usize>,
    f_start: Vec<f64>,
    f_mid: Vec<f64>,
    f_end: Vec<f64>,
    /// `(k, e0)` the cached `f_end` was computed at; `None` = stale.
    f_end_at: Option<(f64, f64)>,
    etd: EtdWeights,
    /// The CPU has AVX2 (detected once; selects the wide forcing loop).
    avx2: bool,
    visited: Visited,
    /// Current midpoint per DOF (mirrors `midpoint` ramps, contiguous for the tick).
    ym: Vec<f64>,
}

impl Policy {
    /// Builds a policy from a validated pattern.
    pub fn new(pattern: &Pattern, config: &PolicyConfig) -> Result<Self> {
        pattern.validate()?;
        let n = pattern.dofs();
        let nk = pattern.kernels.len();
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
        let stride = n.div_ceil(16) * 16;
        let mut wz = vec![0.0; nk * stride];
        let mut wb = vec![0.0; nk * stride];
        for (j, w) in pattern.weights.iter().enumerate() {
            for (i, pair) in w.iter().enumerate() {
                wz[i * stride + j] = pair[0];
                wb[i * stride + j] = pair[1];
            }
        }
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
            bank: KernelEval::new(&pattern.kernels),
            stride,
            wz,
            wb,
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
            psi: vec![0.0; nk],
            active: vec![0; nk],
            f_start: vec![0.0; stride],
            f_mid: vec![0.0; stride],
            f_end: vec![0.0; stride],
            f_end_at: None,
            etd: EtdWeights::new(pattern.beta, config.dt),
            avx2: has_avx2(),
            visited: Visited::new(nk),
            ym: pattern.midpoint.clone(),
        };
        p.ydot = p.velocity_at_rest();
        Ok(p)
    }

    fn velocity_at_rest(&mut self) -> Vec<f64> {
        let (k, e0) = (self.k.value(), self.e0.value());
        let mut f = vec![0.0; self.stride];
        self.forcing(self.osc, k, e0, &mut f);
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
            check_range_open("amplitude_scale", a, 0.0, 100.0)?;
            out.e0 = a * a * self.e0_fit;
        }
        if let Some(f) = m.frequency {
            let k = match f {
                Frequency::Hz(hz) => {
                    check_positive("frequency_hz", hz)?;
                    std::f64::consts::TAU * hz
                }
                Frequency::Scale(s) => {
                    check_range_open("frequency_scale", s, 0.0, 100.0)?;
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

    /// Forcing term `f_j` (eq 4) of every DOF at oscillator state `s`.
    #[inline]
    fn forcing(&mut self, s: OscillatorState, k: f64, e0: f64, out: &mut [f64]) {
        let phi = s.kernel_phase(k);
        let (z, sqrt_e0) = (s.z, e0.sqrt());
        if self.bank.is_uniform() {
            #[cfg(target_arch = "x86_64")]
            if self.avx2 {
                // SAFETY: `avx2` is true only when the CPU reported AVX2 at
                // construction (`is_x86_feature_detected!`).
                #[allow(unsafe_code)]
                unsafe {
                    forcing_avx2(
                        &self.bank,
                        &self.wz,
                        &self.wb,
                        phi,
                        z,
                        sqrt_e0,
                        &mut self.visited,
                        out,
                    )
                };
                return;
            }
            forcing_uniform(
                &self.bank,
                &self.wz,
                &self.wb,
                phi,
                z,
                sqrt_e0,
                &mut self.visited,
                out,
            );
        } else {
            out.fill(0.0);
            let n = out.len();
            let count = self.bank.normalized(phi, &mut self.psi, &mut self.active);
            for &i in &self.active[..count] {
                let (a, b) = (&self.wz[i * n..(i + 1) * n], &self.wb[i * n..(i + 1) * n]);
                axpy2(out, a, b, self.psi[i] * z, self.psi[i] * sqrt_e0);
            }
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
            self.forcing(start, k, e0, &mut buf);
        }
        self.f_start = buf;
        let mut buf = std::mem::take(&mut self.f_mid);
        self.forcing(mid, k, e0, &mut buf);
        self.f_mid = buf;
        let mut buf = std::mem::take(&mut self.f_end);
        self.forcing(end, k, e0, &mut buf);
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

fn has_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// `out += a·x + b·y`, elementwise (the general, non-uniform bank path).
#[inline(always)]
fn axpy2(out: &mut [f64], x: &[f64], y: &[f64], a: f64, b: f64) {
    for ((o, &xv), &yv) in out.iter_mut().zip(x).zip(y) {
        *o += a * xv + b * yv;
    }
}

/// Scratch for one forcing evaluation: the kernels visited (an index may
/// appear twice, once per image) with their `Ψ·z` and `Ψ·√E0`.
#[derive(Debug, Clone)]
struct Visited {
    index: Vec<usize>,
    pz: Vec<f64>,
    pb: Vec<f64>,
}

impl Visited {
    fn new(kernels: usize) -> Self {
        let cap = 2 * kernels + 1;
        Self {
            index: vec![0; cap],
            pz: vec![0.0; cap],
            pb: vec![0.0; cap],
        }
    }
}

/// Forcing of every DOF for a uniform kernel grid. The kernels are listed
/// first (recurrence of [`KernelEval::visit`]), then each block of four
/// DOFs accumulates over them in registers. Each DOF sums its kernels in
/// visit order with plain IEEE operations (no fused multiply-add), so the
/// result is the same bit for bit on SSE2 or AVX2 lanes.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn forcing_uniform(
    bank: &KernelEval,
    wz: &[f64],
    wb: &[f64],
    phi: f64,
    z: f64,
    sqrt_e0: f64,
    visited: &mut Visited,
    out: &mut [f64],
) {
    let n = out.len();
    let mut count = 0usize;
    let sum = bank.visit(phi, visited, |v, i, psi| {
        v.index[count] = i * n;
        v.pz[count] = psi * z;
        v.pb[count] = psi * sqrt_e0;
        count += 1;
    });
    let inv = 1.0 / sum;
    let (index, pz, pb) = (
        &visited.index[..count],
        &visited.pz[..count],
        &visited.pb[..count],
    );
    // Blocks of 16 DOFs keep four independent vector accumulators in
    // flight (the sum over kernels is a dependency chain), then blocks of
    // 4, then single DOFs.
    let mut j = 0;
    while j + 16 <= n {
        accumulate_block::<16>(index, pz, pb, wz, wb, j, inv, out);
        j += 16;
    }
    while j + 4 <= n {
        accumulate_block::<4>(index, pz, pb, wz, wb, j, inv, out);
        j += 4;
    }
    while j < n {
        accumulate_block::<1>(index, pz, pb, wz, wb, j, inv, out);
        j += 1;
    }
}

/// `out[j..j+B] = inv · Σ_e (pz_e · wz[e][j..] + pb_e · wb[e][j..])`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn accumulate_block<const B: usize>(
    index: &[usize],
    pz: &[f64],
    pb: &[f64],
    wz: &[f64],
    wb: &[f64],
    j: usize,
    inv: f64,
    out: &mut [f64],
) {
    let mut acc = [0.0f64; B];
    for ((&base, &a), &b) in index.iter().zip(pz).zip(pb) {
        let start = base + j;
        let (Some(x), Some(y)) = (wz.get(start..start + B), wb.get(start..start + B)) else {
            continue;
        };
        for l in 0..B {
            acc[l] += a * x[l] + b * y[l];
        }
    }
    for (o, v) in out[j..j + B].iter_mut().zip(acc) {
        *o = v * inv;
    }
}

/// [`forcing_uniform`] compiled for AVX2 (4-wide lanes; same results).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[allow(clippy::too_many_arguments)]
fn forcing_avx2(
    bank: &KernelEval,
    wz: &[f64],
    wb: &[f64],
    phi: f64,
    z: f64,
    sqrt_e0: f64,
    visited: &mut Visited,
    out: &mut [f64],
) {
    forcing_uniform(bank, wz, wb, phi, z, sqrt_e0, visited, out);
}

fn check_len(what: &'static str, expected: usize, found: usize) -> Result<()> {
    if expected != found {
        return Err(PolicyError::DimensionMismatch {
            what,
            expected,
            found,
        });
    }
    Ok(())
}

fn check_finite_slice(name: &'static str, v: &[f64]) -> Result<()> {
    match v.iter().find(|x| !x.is_finite()) {
        Some(&value) => Err(PolicyError::InvalidParameter {
            name,
            value,
            reason: "must be finite",
        }),
        None => Ok(()),
    }
}

fn check_range_open(name: &'static str, v: f64, lo: f64, hi: f64) -> Result<f64> {
    if !v.is_finite() || v <= lo || v > hi {
        return Err(PolicyError::InvalidParameter {
            name,
            value: v,
            reason: "must lie in (0, 100]",
        });
    }
    Ok(v)
}

/// Checks that `k` (rad/s) is positive and leaves ≥ 10 ticks per period.
fn check_frequency(k: f64, dt: f64) -> Result<()> {
    check_positive("frequency", k)?;
    if k * dt > std::f64::consts::TAU / MIN_TICKS_PER_PERIOD {
        return Err(PolicyError::InvalidParameter {
            name: "frequency",
            value: k / std::f64::consts::TAU,
            reason: "frequency too high for the tick: at least 10 ticks per period are needed",
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn avx2_and_portable_paths_agree_bit_for_bit() {
        let bank =
            KernelEval::new(&crate::KernelBank::uniform(25, crate::DEFAULT_WIDTH).expect("bank"));
        let n = 30;
        let wz: Vec<f64> = (0..25 * n)
            .map(|i| ((i * 37) % 101) as f64 / 7.0 - 5.0)
            .collect();
        let wb: Vec<f64> = (0..25 * n)
            .map(|i| ((i * 53) % 97) as f64 / 11.0 - 4.0)
            .collect();
        let (mut a, mut b, mut c) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        let mut v = Visited::new(25);
        let (mut psi, mut act) = (vec![0.0; 25], vec![0; 25]);
        for step in 0..500 {
            let phi = -3.2 + step as f64 * 0.013;
            forcing_uniform(&bank, &wz, &wb, phi, 0.7, 0.9, &mut v, &mut a);
            if has_avx2() {
                #[allow(unsafe_code)]
                // SAFETY: AVX2 was detected just above.
                unsafe {
                    forcing_avx2(&bank, &wz, &wb, phi, 0.7, 0.9, &mut v, &mut b)
                };
            } else {
                forcing_uniform(&bank, &wz, &wb, phi, 0.7, 0.9, &mut v, &mut b);
            }
            for (x, y) in a.iter().zip(&b) {
                assert_eq!(x.to_bits(), y.to_bits());
            }
            // And the general path agrees to rounding.
            c.fill(0.0);
            let count = bank.bank().normalized(phi, &mut psi, &mut act);
            for &i in &act[..count] {
                axpy2(
                    &mut c,
                    &wz[i * n..(i + 1) * n],
                    &wb[i * n..(i + 1) * n],
                    psi[i] * 0.7,
                    psi[i] * 0.9,
                );
            }
            for (x, y) in a.iter().zip(&c) {
                assert!((x - y).abs() < 1e-12 * (1.0 + y.abs()), "{x} vs {y}");
            }
        }
    }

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
