//! The running multi-DOF policy: one oscillator driving one first-order
//! transformation system per DOF (paper eqs 1–5, 7, 8; Fig 4), with smooth
//! online modulation (Fig 8), and its phase-locked groups: one pattern
//! played by several members at phase offsets, on one time base.
//!
//! # Groups
//! [`Policy::group`] plays a pattern of `n` DOFs on `M` members; DOF
//! `m·n + j` is member `m`'s DOF `j`. One oscillator (the reference, at
//! offset 0) is integrated, as in the paper's Fig 4, and gives the group
//! phase ([`Policy::phase`]); member `m`'s oscillator state is the
//! reference rotated by `δ_m = 2π·offset_m` in the `(k·u, z)` plane
//! (`θ_m = θ + δ_m`, same energy), so the phase differences are the
//! offsets by construction, through every modulation transient.
//! Separate oscillators per member would not stay locked: the paper's
//! energy term acts on `z` alone, so away from the limit cycle (while an
//! amplitude or frequency change converges) the phase speed depends on
//! the phase, and members at different phases drift apart by a few
//! hundredths of a cycle per modulation, for good (the phase is neutral).
//! [`Policy::member_phase`] and [`Policy::phase_error_cycles`] are
//! measured on the rotated states. The perturbation coupling is the
//! group's: `‖ỹ−y‖²` sums over every DOF of every member, so one blocked
//! member slows every oscillator by the same factor (the group waits with
//! it and resumes together), and each DOF's share `e_j²/Σe²` of the
//! slow-down is taken against the group's sum. A member at offset 0 is
//! the reference itself (copied, not rotated), so [`Policy::new`], the
//! one-member group at offset 0, is the single policy bit for bit.
//!
//! # Integration
//! Each tick of length `h`:
//! 1. the oscillator is advanced by two classical RK4 half-steps (its
//!    perturbation slow-down `1/(1+α_u‖ỹ−y‖²)` is taken at the tick start);
//! 2. the forcing term ([`crate::forcing`]) is evaluated at the start,
//!    middle and end of the tick (the start value is reused from the
//!    previous tick's end when nothing changed, so a tick costs two
//!    evaluations), at kernel phases that follow the start's by the angle
//!    between the states (a division and a short series instead of an
//!    `atan2` each; `atan2` again every 1024 ticks and after a reset or a
//!    change of `k` or `E0`; under [`PhaseCoupling::Paper`] `atan2`
//!    throughout, see `exact_forcing`);
//!    (the middle and end together, `Forcing::eval_pair`, the same bits
//!    as two). Under time scaling they read the pattern's forcing table,
//!    built here at construction (once per policy, shared by a group's
//!    warm-ups), within 1e-13 of the weight scale of the kernel sum
//!    (`forcing::table`; above 4 DOFs per member the middle and end share
//!    one pass when they fall in one interval); banks too narrow for a
//!    table, and the literal coupling, sum the kernels (for 1–4 DOFs per
//!    member both in one interleaved pass);
//! 3. each DOF's linear equation `ẏ = −λ y + g(t)` is integrated exactly for
//!    its stiff part `λ = sβ + α_y` with `g` interpolated quadratically
//!    through the three points ([`crate::etd`]). Under the coupling each
//!    DOF takes its own `λ_j` (its share of the slow-down); its per-DOF
//!    weights need only the tick's start, so with at most 4 DOFs they
//!    are computed right after step 1's RK4 (`etd::shared_weights`) to
//!    overlap its latency, and with more in one loop after step 2
//!    (`etd::step_shared`).
//!
//! The step is allocation-free, branch-light and deterministic: the same
//! pattern, configuration and inputs give bit-identical trajectories.
//! Configuration, tempo modes and modulation are in [`crate::config`].

use std::f64::consts::TAU;
use std::ops::Range;

use crate::config::{
    DT_RANGE, EffectiveParams, Frequency, MAX_MU_DT, Modulation, PhaseCoupling, PolicyConfig,
    TempoMode, check_frequency,
};
use crate::error::{
    PolicyError, Result, check_finite_slice, check_len, check_non_negative, check_positive,
    check_range, check_scale,
};
use crate::etd::{
    EtdWeights, SharedConsts, SharedScratch, SharedTick, shared_update, shared_weights,
    step_shared, step_shared_exact,
};
use crate::fastmath::{EXP2_MIN, PHI_SERIES_MAX};
use crate::forcing::Forcing;
use crate::oscillator::{
    OscillatorParams, OscillatorState, cycle_phase_from_kernel_phase, kernel_phase_from,
};
use crate::pattern::Pattern;
use crate::ramp::Ramp;

/// A pattern being played: state, parameters and scratch buffers.
#[derive(Debug, Clone)]
pub struct Policy {
    /// DOFs of all members (`members × pattern DOFs`).
    n: usize,
    /// DOFs of the pattern, i.e. of one member.
    pattern_dofs: usize,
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
    /// Phase offset of each member, cycles in `[0, 1)`.
    offsets: Vec<f64>,
    /// Each member's rotation of the reference: `(cos δ_m, sin δ_m)` with
    /// `δ_m = 2π·offset_m`, `None` at offset 0 (the reference itself).
    rotations: Vec<Option<(f64, f64)>>,
    /// `δ_m = 2π·offset_m`, rad: member `m`'s kernel phase is the
    /// reference's minus `δ_m`.
    deltas: Vec<f64>,
    /// The reference's kernel phase `φ` at the end of the last tick (rad)
    /// and how many ticks it has been tracked since the last `atan2`
    /// (0: none to track from); see [`Policy::kernel_phases`].
    phase_end: (f64, u32),
    /// The group's one integrated oscillator (offset 0).
    reference: OscillatorState,
    /// `(k, E0)` the oscillator state was last stepped at; see
    /// [`Policy::follow_modulation`].
    osc_at: (f64, f64),
    y: Vec<f64>,
    ydot: Vec<f64>,

    e0: Ramp,
    k: Ramp,
    midpoint: Vec<Ramp>,
    /// True while some midpoint ramp may be moving (set with the
    /// targets, cleared by the tick that finds none moving), so that a
    /// tick does not test every DOF's ramp when none moves.
    midpoint_moving: bool,
    alpha_u: Ramp,
    alpha_y: Ramp,

    // Scratch, sized once: one block of `forcing.stride()` per member.
    f_start: Vec<f64>,
    f_mid: Vec<f64>,
    f_end: Vec<f64>,
    /// `(k, e0)` the cached `f_end` was computed at; `None` = stale.
    f_end_at: Option<(f64, f64)>,
    etd: EtdWeights,
    /// The shared-slow-down step's constants (`etd::step_shared`), for
    /// the last `(s, β, α_y, h)` it ran at.
    shared: SharedConsts,
    /// Its per-DOF weights for the current tick (all DOFs).
    shared_scratch: SharedScratch,
    /// Current midpoint per DOF (mirrors `midpoint` ramps, contiguous for the tick).
    ym: Vec<f64>,
}

impl Policy {
    /// Builds a policy from a validated pattern: the one-member group at
    /// offset 0 (see [`Policy::group`]).
    pub fn new(pattern: &Pattern, config: &PolicyConfig) -> Result<Self> {
        Self::group(pattern, &[0.0], config)
    }

    /// Builds a phase-locked group: `pattern` played by
    /// `offsets_cycles.len()` members (1 to [`MAX_GROUP_MEMBERS`]) with
    /// phase offsets in cycles (any finite value, wrapped into `[0, 1)`).
    ///
    /// DOF order is member-major: DOF `m · pattern.dofs() + j` is member
    /// `m`'s DOF `j`, so [`dofs`](Self::dofs) is `members × pattern.dofs()`
    /// and every per-DOF slice (positions, measurements, midpoints) has
    /// that length. Member `m`'s oscillator starts on the limit cycle at
    /// cycle phase `θ0 + 2π·offset_m` (`θ0` = `config.initial_phase` or the
    /// pattern's); its positions start where the one-member policy with
    /// the same configuration is after `offset_m` periods of the base
    /// frequency (ideal tracking), so every member starts on the pattern
    /// at its own phase. `config.initial_position`, when given, has
    /// `pattern.dofs()` entries and is that one-member policy's start; use
    /// [`reset`](Self::reset) to place each member explicitly.
    pub fn group(pattern: &Pattern, offsets_cycles: &[f64], config: &PolicyConfig) -> Result<Self> {
        pattern.validate()?;
        let pn = pattern.dofs();
        check_range("dt", config.dt, DT_RANGE.0, DT_RANGE.1)?;
        check_non_negative("alpha_u", config.alpha_u)?;
        check_non_negative("alpha_y", config.alpha_y)?;
        check_frequency(pattern.k0(), config.dt)?;
        if pattern.mu * config.dt > MAX_MU_DT {
            return Err(PolicyError::InvalidParameter {
                name: "mu",
                value: pattern.mu,
                reason: "mu * dt must be <= 2.5 for a stable oscillator step",
            });
        }
        let offsets = check_offsets(offsets_cycles)?;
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
                check_len("initial position", pn, y.len())?;
                check_finite_slice("initial_position", y)?;
                y.clone()
            }
            None => pattern.initial_position.clone(),
        };
        // (One forcing, and so one table, for the policy and every
        // member's warm-up.)
        let forcing = Forcing::new(pattern, exact_forcing(config.phase_coupling));
        let mut p = Self::build(pattern, config, config.dt, theta, &offsets, &forcing);
        for (m, &offset) in offsets.iter().enumerate() {
            let start = if offset == 0.0 {
                y0.clone()
            } else {
                Self::warm_up(pattern, config, theta, &y0, offset, &forcing)
            };
            p.y[m * pn..(m + 1) * pn].copy_from_slice(&start);
        }
        p.ydot = p.velocity_at_rest();
        Ok(p)
    }

    /// The policy's state at time 0 with every member's positions at
    /// zero and `forcing` (the pattern's, for `config`'s coupling); inputs
    /// are checked by the callers.
    fn build(
        pattern: &Pattern,
        config: &PolicyConfig,
        dt: f64,
        theta: f64,
        offsets: &[f64],
        forcing: &Forcing,
    ) -> Self {
        let pn = pattern.dofs();
        let members = offsets.len();
        let n = members * pn;
        let k0 = pattern.k0();
        let forcing = forcing.clone();
        let blocks = members * forcing.stride();
        let midpoint_fit: Vec<f64> = (0..n).map(|d| pattern.midpoint[d % pn]).collect();
        Self {
            n,
            pattern_dofs: pn,
            dt,
            k0,
            e0_fit: pattern.e0,
            mu: pattern.mu,
            beta: pattern.beta,
            tempo: config.tempo,
            phase_coupling: config.phase_coupling,
            forcing,
            t: 0.0,
            ticks: 0,
            rotations: offsets.iter().map(|&o| rotation(o)).collect(),
            deltas: offsets.iter().map(|&o| TAU * o).collect(),
            phase_end: (0.0, 0),
            offsets: offsets.to_vec(),
            reference: OscillatorState::on_limit_cycle(theta, pattern.e0, k0),
            osc_at: (k0, pattern.e0),
            y: vec![0.0; n],
            ydot: vec![0.0; n],
            e0: Ramp::new(pattern.e0),
            k: Ramp::new(k0),
            midpoint: midpoint_fit.iter().map(|&m| Ramp::new(m)).collect(),
            midpoint_moving: false,
            alpha_u: Ramp::new(config.alpha_u),
            alpha_y: Ramp::new(config.alpha_y),
            f_start: vec![0.0; blocks],
            f_mid: vec![0.0; blocks],
            f_end: vec![0.0; blocks],
            f_end_at: None,
            etd: EtdWeights::new(pattern.beta, dt),
            shared: SharedConsts::new(1.0, pattern.beta, config.alpha_y, dt),
            shared_scratch: SharedScratch::new(n),
            ym: midpoint_fit.clone(),
            midpoint_fit,
        }
    }

    /// Positions of the one-member policy (start `theta`, `y0`) after
    /// `offset` periods of the base frequency, ideal tracking: ticks no
    /// longer than `config.dt` that end exactly at that time.
    fn warm_up(
        pattern: &Pattern,
        config: &PolicyConfig,
        theta: f64,
        y0: &[f64],
        offset: f64,
        forcing: &Forcing,
    ) -> Vec<f64> {
        let duration = offset / pattern.frequency_hz;
        // (The factor keeps a rounding excess from adding a tick.)
        let ticks = (duration / config.dt * (1.0 - 1e-12)).ceil().max(1.0);
        let mut single = Self::build(pattern, config, duration / ticks, theta, &[0.0], forcing);
        single.y.copy_from_slice(y0);
        for _ in 0..ticks as u64 {
            single.step();
        }
        single.y
    }

    /// `ẏ` of every DOF for the current state, as if the last tick ended here.
    fn velocity_at_rest(&mut self) -> Vec<f64> {
        let (k, e0) = (self.k.value(), self.e0.value());
        let stride = self.forcing.stride();
        let mut f = vec![0.0; stride];
        let s = self.tempo_factor(k);
        let mut ydot = vec![0.0; self.n];
        for (m, block) in ydot.chunks_mut(self.pattern_dofs).enumerate() {
            self.forcing.eval(self.member_state(m, k), k, e0, &mut f);
            for (j, v) in block.iter_mut().enumerate() {
                let d = m * self.pattern_dofs + j;
                *v = s * (self.beta * (self.midpoint[d].value() - self.y[d]) + f[j]);
            }
        }
        ydot
    }

    /// Number of DOFs: members × the pattern's DOFs.
    pub fn dofs(&self) -> usize {
        self.n
    }
    /// Number of members (1 for [`Policy::new`]).
    pub fn members(&self) -> usize {
        self.offsets.len()
    }
    /// DOFs of one member (the pattern's DOF count).
    pub fn pattern_dofs(&self) -> usize {
        self.pattern_dofs
    }
    /// The DOF indices of member `m` (empty when `m ≥ members()`).
    pub fn member_dofs(&self, m: usize) -> Range<usize> {
        let m = m.min(self.members());
        m * self.pattern_dofs..(m + 1).min(self.members()) * self.pattern_dofs
    }
    /// Member `m`'s phase offset, cycles in `[0, 1)` (NaN when
    /// `m ≥ members()`).
    pub fn member_offset(&self, m: usize) -> f64 {
        self.offsets.get(m).copied().unwrap_or(f64::NAN)
    }
    /// Member `m`'s increasing cycle phase `θ_m ∈ [0, 2π)`, rad, measured
    /// on its oscillator state, the reference rotated by its offset (NaN
    /// when `m ≥ members()`).
    pub fn member_phase(&self, m: usize) -> f64 {
        if m >= self.members() {
            return f64::NAN;
        }
        let k = self.k.value();
        self.member_state(m, k).cycle_phase(k)
    }

    /// Member `m`'s oscillator state (`m < members()`): the reference
    /// rotated by `2π·offset_m` at angular frequency `k`, rad/s.
    #[inline]
    fn member_state(&self, m: usize, k: f64) -> OscillatorState {
        at_member(self.rotations[m], self.reference, k)
    }
    /// How far member `m` is from its place in the group, cycles:
    /// `(θ_m − θ)/2π − offset_m` wrapped to `(−0.5, 0.5]`, with `θ` the
    /// group phase (NaN when `m ≥ members()`).
    pub fn phase_error_cycles(&self, m: usize) -> f64 {
        let d = (self.member_phase(m) - self.phase()) / TAU - self.member_offset(m);
        let e = d.rem_euclid(1.0);
        if e > 0.5 { e - 1.0 } else { e }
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
    /// Oscillator state (of a group: its reference oscillator).
    pub fn oscillator(&self) -> OscillatorState {
        self.reference
    }
    /// Oscillator energy `E` (of a group: of its reference oscillator).
    pub fn energy(&self) -> f64 {
        self.reference.energy(self.k.value())
    }
    /// Increasing cycle phase `θ ∈ [0, 2π)`, rad (of a group: the group
    /// phase, on its reference oscillator).
    pub fn phase(&self) -> f64 {
        cycle_phase_from_kernel_phase(self.reference.kernel_phase(self.k.value()))
    }
    /// Fitted base frequency `k0`, rad/s.
    pub fn base_k(&self) -> f64 {
        self.k0
    }
    /// Fitted energy `E0`.
    pub fn base_e0(&self) -> f64 {
        self.e0_fit
    }
    /// Fitted midpoint per DOF (every member's block is the pattern's).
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
    /// applying it (so callers can check limits first). In a group it acts
    /// on every member: `midpoint_offset` has one value per DOF
    /// ([`dofs`](Self::dofs)) or one per pattern DOF
    /// ([`pattern_dofs`](Self::pattern_dofs)), applied to every member's
    /// block.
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
            // One value per DOF, or (in a group) one per pattern DOF for
            // every member's block.
            if off.len() != self.pattern_dofs {
                check_len("midpoint offset", self.n, off.len())?;
            }
            check_finite_slice("midpoint_offset", off)?;
            for (d, mid) in out.midpoint.iter_mut().enumerate() {
                *mid = self.midpoint_fit[d] + off[d % off.len()];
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

    /// Applies a user-level modulation (to every member from this tick on);
    /// returns the targets now in force.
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
        self.midpoint_moving = self.midpoint.iter().any(Ramp::is_moving);
        for (ym, r) in self.ym.iter_mut().zip(&self.midpoint) {
            *ym = r.value();
        }
        Ok(())
    }

    /// Current (ramped) midpoint `y_m` per DOF.
    pub fn midpoint(&self) -> &[f64] {
        &self.ym
    }

    /// Restarts at cycle phase `theta` (rad, on the current limit cycle) and
    /// positions `y0` (one per DOF); time and tick count go back to zero. In
    /// a group `theta` is the group phase and member `m` restarts at
    /// `theta + 2π·offset_m`.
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
        let (e0, k) = (self.e0.value(), self.k.value());
        self.reference = OscillatorState::on_limit_cycle(theta, e0, k);
        self.osc_at = (k, e0);
        self.y.copy_from_slice(y0);
        self.t = 0.0;
        self.ticks = 0;
        self.f_end_at = None;
        self.phase_end = (0.0, 0);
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

    /// Carries the oscillator state along a change of `k` or `E0` since
    /// its last step: `u` scaled by `k_old/k_new` and `(u, z)` by
    /// `√(E0_new/E0_old)`, which keeps its phase and its energy relative to
    /// the limit cycle (`E/E0`). Modulation then moves the limit cycle and
    /// the state with it, with no transient: left to the energy term
    /// alone, a state far from the new cycle converges at a phase-dependent
    /// speed (the term acts on `z` only), which shifted the phase, and an
    /// amplitude cut of 1000× left `E/E0` ≈ 10⁶, where the term is stiff
    /// (it diverged) and overdamped (it barely converged).
    #[inline]
    fn follow_modulation(&mut self, k: f64, e0: f64) {
        let (k_old, e0_old) = self.osc_at;
        if (k_old, e0_old) == (k, e0) {
            return;
        }
        let r = (e0 / e0_old).sqrt();
        self.reference.u *= r * (k_old / k);
        self.reference.z *= r;
        self.osc_at = (k, e0);
    }

    /// The reference's kernel phases `φ = atan2(z, k u)` (rad) at the
    /// tick's start, middle and end, for the kernels. The start is the
    /// last tick's end when that is still the state's phase (no reset, no
    /// change of `k` or `E0`, whose state scaling keeps the angle only up
    /// to rounding) and was tracked fewer than [`PHASE_RESYNC_TICKS`]
    /// ticks; otherwise `atan2`. The middle and the end follow from the
    /// start by the angle between the states
    /// ([`kernel_phase_from`]: a division and a short series instead of
    /// two `atan2`, each within ~1.5e-15 rad of its `atan2`). Bound: at
    /// most [`PHASE_RESYNC_TICKS`] such steps chain, so the phases stay
    /// within ~2e-12 rad of `atan2`'s; measured against the oracle in
    /// `tests/trajectory.rs`.
    #[inline]
    fn kernel_phases(
        &mut self,
        fresh_start: bool,
        start: OscillatorState,
        mid: OscillatorState,
        end: OscillatorState,
        k: f64,
    ) -> [f64; 3] {
        if exact_forcing(self.phase_coupling) {
            return [start, mid, end].map(|s| s.kernel_phase(k));
        }
        let (last, age) = self.phase_end;
        let (phi0, age) = if fresh_start || age == 0 || age >= PHASE_RESYNC_TICKS {
            (start.kernel_phase(k), 1)
        } else {
            (last, age + 1)
        };
        let phi_mid = kernel_phase_from(start, phi0, mid, k);
        let phi_end = kernel_phase_from(start, phi0, end, k);
        self.phase_end = (phi_end, age);
        [phi0, phi_mid, phi_end]
    }

    /// The first half of the coupled step's fast form
    /// (`etd::shared_weights`) into the scratch, when `fast` and measured.
    #[inline]
    fn shared_weights(&mut self, fast: bool, measured: Option<&[f64]>, tick: SharedTick) {
        let (true, Some(m)) = (fast, measured) else {
            return;
        };
        self.update_shared_consts(tick);
        shared_weights(
            &self.y,
            m,
            &self.ym,
            tick,
            &self.shared,
            &mut self.shared_scratch,
        );
    }

    /// [`SharedConsts`] for this tick's `(s, β, α_y, h)` (recomputed only
    /// when one changed).
    #[inline]
    fn update_shared_consts(&mut self, tick: SharedTick) {
        let SharedTick {
            s,
            beta,
            alpha_y,
            h,
            ..
        } = tick;
        if !self.shared.is_for(s, beta, alpha_y, h) {
            self.shared = SharedConsts::new(s, beta, alpha_y, h);
        }
    }

    fn step_inner(&mut self, measured: Option<&[f64]>) {
        let h = self.dt;
        let (k, e0) = (self.k.value(), self.e0.value());
        self.follow_modulation(k, e0);
        let s = self.tempo_factor(k);
        let (alpha_u, alpha_y) = (self.alpha_u.value(), self.alpha_y.value());

        let (slowdown, e2) = match measured {
            Some(m) if alpha_u > 0.0 => {
                let e2 = squared_error(m, &self.y);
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
        // Every member's oscillator, with the forcing at the tick start
        // (reused from the previous end when valid), middle and end.
        let stride = self.forcing.stride();
        let fresh_start = self.f_end_at != Some((k, e0));
        if !fresh_start {
            std::mem::swap(&mut self.f_start, &mut self.f_end);
        }
        let start = self.reference;
        // The time-scaled oscillator takes the shorter-latency RK4 (the
        // same RK4 up to rounding); the literal coupling keeps the
        // recording's bits (`exact_forcing`).
        let (mid, end) = if exact_forcing(self.phase_coupling) {
            osc_params.half_steps(start, h)
        } else {
            osc_params.half_steps_scaled(start, h)
        };
        // The DOFs' part of the coupled step that needs only the tick's
        // start (`etd::shared_weights`: the per-DOF slow-down and
        // weights), here, so that it runs while the RK4 above does.
        let coupled_y = if measured.is_some() { alpha_y } else { 0.0 };
        let lambda = s * self.beta + coupled_y;
        // DOFs that share the slow-down: see `PhaseCoupling::TimeScaling`.
        let shared = self.phase_coupling == PhaseCoupling::TimeScaling && slowdown < 1.0;
        // `slowdown^(1 − share) = 2^{(1 − share) log₂ slowdown}`: the
        // logarithm once per tick (clamped there, NaN kept), a branch-free
        // power of 2 per DOF.
        let log2_slowdown = if shared {
            let l = slowdown.log2();
            if l < EXP2_MIN { EXP2_MIN } else { l }
        } else {
            0.0
        };
        let tick = SharedTick {
            inv_e2: 1.0 / e2,
            log2_slowdown,
            s,
            beta: self.beta,
            alpha_y: coupled_y,
            h,
        };
        let fast_shared = shared && lambda * h < PHI_SERIES_MAX;
        // (Only for a few DOFs: with 30 the split into two loops through
        // memory measured 3–8 % slower than one loop after the forcing.)
        let early = self.n <= EARLY_WEIGHTS_MAX_DOFS;
        if early {
            self.shared_weights(fast_shared, measured, tick);
        }
        let phases = self.kernel_phases(fresh_start, start, mid, end, k);
        let sqrt_e0 = e0.sqrt();
        let exact = exact_forcing(self.phase_coupling);
        for (m, (rot, &delta)) in self.rotations.iter().zip(&self.deltas).enumerate() {
            let block = m * stride..(m + 1) * stride;
            let at = |s| at_member(*rot, s, k);
            // (Under the literal coupling each member's phase is its own
            // rotated state's `atan2`, as recorded.)
            let phi = |p: f64, s: OscillatorState| {
                if exact {
                    at(s).kernel_phase(k)
                } else {
                    member_kernel_phase(p, delta)
                }
            };
            if fresh_start {
                self.forcing.eval_at(
                    phi(phases[0], start),
                    at(start).z,
                    sqrt_e0,
                    &mut self.f_start[block.clone()],
                );
            }
            // (Both at once: the same bits as two evaluations.)
            self.forcing.eval_pair(
                (phi(phases[1], mid), at(mid).z),
                (phi(phases[2], end), at(end).z),
                sqrt_e0,
                &mut self.f_mid[block.clone()],
                &mut self.f_end[block],
            );
        }
        self.reference = end;
        self.f_end_at = Some((k, e0));

        if fast_shared && !early {
            self.update_shared_consts(tick);
        }
        if self.etd.lambda != lambda {
            self.etd = EtdWeights::new(lambda, h);
        }
        let w = self.etd;
        let sb = s * self.beta;
        let beta = self.beta;
        let pn = self.pattern_dofs;
        for (m, (y, ydot)) in self
            .y
            .chunks_mut(pn)
            .zip(self.ydot.chunks_mut(pn))
            .enumerate()
        {
            let f = m * stride..m * stride + pn;
            let (f0, fm, f1) = (
                &self.f_start[f.clone()],
                &self.f_mid[f.clone()],
                &self.f_end[f],
            );
            let ym = &self.ym[m * pn..(m + 1) * pn];
            match measured {
                Some(measured) => {
                    let ms = &measured[m * pn..(m + 1) * pn];
                    if shared {
                        // A DOF's share of the error decides how much of the
                        // oscillator's slow-down its own dynamics take: none for
                        // the DOF(s) carrying the perturbation (eq 8 as printed),
                        // all of it for DOFs that track, so they wait on their
                        // path. With one DOF its share is 1: eq 8 exactly.
                        // (`etd::shared_weights` above: branch-free, 4-wide.)
                        if fast_shared && early {
                            let scratch = &self.shared_scratch;
                            shared_update(y, ydot, f0, fm, f1, scratch, m * pn);
                        } else if fast_shared {
                            let c = &self.shared;
                            step_shared(y, ydot, ms, ym, f0, fm, f1, tick, c);
                        } else {
                            step_shared_exact(y, ydot, ms, ym, f0, fm, f1, tick);
                        }
                    } else {
                        let rows = y.iter_mut().zip(ydot.iter_mut()).zip(ym);
                        for (j, ((y, yd), &ym)) in rows.enumerate() {
                            let drive = s * beta * ym + coupled_y * ms[j];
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
                None => {
                    // Equal-length slices, indexed: the compiler drops the
                    // bounds checks and vectorises (same operations per
                    // DOF, so the same bits as a scalar loop).
                    let n = y.len();
                    let (ydot, ym) = (&mut ydot[..n], &ym[..n]);
                    let (f0, fm, f1) = (&f0[..n], &fm[..n], &f1[..n]);
                    for j in 0..n {
                        let drive = sb * ym[j];
                        let g1 = drive + s * f1[j];
                        let next = w.decay * y[j]
                            + w.w0 * (drive + s * f0[j])
                            + w.wm * (drive + s * fm[j])
                            + w.w1 * g1;
                        y[j] = next;
                        ydot[j] = g1 - lambda * next;
                    }
                }
            }
        }
        self.ticks += 1;
        self.t = self.ticks as f64 * h;

        self.e0.advance(h);
        self.k.advance(h);
        self.alpha_u.advance(h);
        self.alpha_y.advance(h);
        if self.midpoint_moving {
            let mut moving = false;
            for (r, ym) in self.midpoint.iter_mut().zip(&mut self.ym) {
                if r.is_moving() {
                    r.advance(h);
                    *ym = r.value();
                    moving |= r.is_moving();
                }
            }
            self.midpoint_moving = moving;
        }
    }
}

/// True when the forcing keeps its bits as before the tick-speed work
/// of 2026-12-21 (kernel phases by `atan2`, kernels with the library
/// `exp`): under [`PhaseCoupling::Paper`]. Its perturbed dynamics amplify
/// an ulp: on `tests/trajectory.rs`'s Fig 3 input (a tracking error
/// `ỹ − y` of 0.02 rad at 7 rad/s from 10 s), a 1e-15 rad difference in
/// `y` (the faster forcing's rounding) grew to 1e-8 rad of phase between
/// 11 and 16 s before it decayed, ten times issue 10's bound, whereas
/// the same input under [`PhaseCoupling::TimeScaling`] stays within
/// 1e-12 rad. So the literal coupling keeps the recording's bits and
/// the default one takes the faster forcing.
#[inline]
fn exact_forcing(coupling: PhaseCoupling) -> bool {
    coupling == PhaseCoupling::Paper
}

/// `Σ (ỹ_j − y_j)²` over equal-length slices, in four interleaved partial
/// sums (DOF `j` into sum `j mod 4`, added as `(s0 + s1) + (s2 + s3)`):
/// the tick's oscillator waits on this sum, and one chain of 30 dependent
/// additions was ~100 cycles of it. A fixed order, so deterministic; it
/// rounds differently from the sequential sum (by an ulp or so of `Σe²`).
#[inline]
fn squared_error(measured: &[f64], y: &[f64]) -> f64 {
    let n = measured.len().min(y.len());
    let (m, y) = (&measured[..n], &y[..n]);
    let mut acc = [0.0f64; 4];
    let blocks = n / 4 * 4;
    for j in (0..blocks).step_by(4) {
        for l in 0..4 {
            let e = m[j + l] - y[j + l];
            acc[l] += e * e;
        }
    }
    for j in blocks..n {
        let e = m[j] - y[j];
        acc[j - blocks] += e * e;
    }
    (acc[0] + acc[1]) + (acc[2] + acc[3])
}

/// Most DOFs (all members) for which the tick computes the coupled step's
/// per-DOF weights right after the oscillator's RK4, to overlap with its
/// latency (1 DOF: 226 → 208 ns measured), rather than in one loop with
/// the update after the forcing (`etd::step_shared`).
const EARLY_WEIGHTS_MAX_DOFS: usize = 4;

/// Ticks the kernel phase is tracked by rotation before it is taken from
/// `atan2` again (see `Policy::kernel_phases`): bounds the tracked
/// phase's drift to ~1.5e-15 rad per tick × 1024 ≈ 2e-12 rad, for a cost
/// of one `atan2` per second at 1 kHz.
const PHASE_RESYNC_TICKS: u32 = 1024;

/// Member kernel phase `φ − δ` (rad) from the reference's `φ ∈ (−π, π]`
/// and the member's `δ ∈ [0, 2π)`, wrapped into `(−π, π]`. At `δ = 0`
/// exactly `φ`.
#[inline]
fn member_kernel_phase(phi: f64, delta: f64) -> f64 {
    let p = phi - delta;
    if p <= -std::f64::consts::PI {
        p + TAU
    } else {
        p
    }
}

/// Most members a group may have.
pub const MAX_GROUP_MEMBERS: usize = 64;

/// Checks a group's offsets (1 to [`MAX_GROUP_MEMBERS`], finite) and wraps
/// them into `[0, 1)` cycles.
fn check_offsets(offsets: &[f64]) -> Result<Vec<f64>> {
    if offsets.is_empty() || offsets.len() > MAX_GROUP_MEMBERS {
        return Err(PolicyError::InvalidParameter {
            name: "members",
            value: offsets.len() as f64,
            reason: "a group has 1 to 64 members",
        });
    }
    offsets
        .iter()
        .map(|&o| {
            if !o.is_finite() {
                return Err(PolicyError::InvalidParameter {
                    name: "offset",
                    value: o,
                    reason: "must be finite (cycles)",
                });
            }
            let w = o.rem_euclid(1.0);
            // rem_euclid gives 1.0 itself for tiny negative inputs.
            Ok(if w >= 1.0 { 0.0 } else { w })
        })
        .collect()
}

/// A member's oscillator state from the reference's state `s`: `s`
/// itself at offset 0, else `s` rotated by the member's `rotation`.
#[inline]
fn at_member(rotation: Option<(f64, f64)>, s: OscillatorState, k: f64) -> OscillatorState {
    match rotation {
        None => s,
        Some(r) => s.rotated(r, k),
    }
}

/// The rotation `(cos δ, sin δ)`, `δ = 2π·offset`, of a member at
/// `offset` cycles; `None` at offset 0, whose member is the reference.
fn rotation(offset: f64) -> Option<(f64, f64)> {
    if offset == 0.0 {
        None
    } else {
        let (s, c) = (TAU * offset).sin_cos();
        Some((c, s))
    }
}
