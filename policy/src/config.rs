//! Configuration and modulation of a running policy: the static
//! [`PolicyConfig`] (tick, tempo and coupling modes, gains, start state),
//! the user-level [`Modulation`] and the raw [`EffectiveParams`] it resolves
//! to, and the limits every one of them is checked against.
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

use crate::error::{PolicyError, Result, check_positive};

/// Smallest and largest tick, seconds (0.1 ms to 20 ms).
pub const DT_RANGE: (f64, f64) = (1e-4, 0.02);

/// At least this many ticks per oscillation period (keeps RK4 accurate).
const MIN_TICKS_PER_PERIOD: f64 = 10.0;

/// Largest `μ · dt` accepted (RK4 on the energy term stays stable and
/// accurate well inside its limit of ≈2.8 for half-steps).
pub(crate) const MAX_MU_DT: f64 = 2.5;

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
    /// Position to start from per pattern DOF; default the demonstration's
    /// first sample. (A group's members start from where this start leads
    /// at their phase: see [`Policy::group`](crate::Policy::group).)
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
    /// Offset added to the fitted midpoint, in each DOF's unit: one per DOF
    /// (length [`Policy::dofs`](crate::Policy::dofs)), or, for a group, one
    /// per pattern DOF applied to every member's block (length
    /// [`Policy::pattern_dofs`](crate::Policy::pattern_dofs)).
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

/// Checks that `k` (rad/s) is positive and leaves ≥ 10 ticks per period.
pub(crate) fn check_frequency(k: f64, dt: f64) -> Result<()> {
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
