//! # motion-policy
//!
//! Rhythmic control policies after Ijspeert, Nakanishi & Schaal, *Learning
//! Rhythmic Movements by Demonstration using Nonlinear Oscillators*: a
//! limit-cycle oscillator whose phase anchors periodic Gaussian kernels; a
//! learned forcing term drives a first-order system per DOF; weights are
//! learned by least squares or locally weighted regression; coupling to the
//! measured position pauses the rhythm under perturbation; amplitude,
//! frequency and midpoint change online.
//!
//! This crate is pure math: no IO, no async, no allocation in
//! [`Policy::step`]. Units: seconds, radians, Hz, and the DOF's own unit
//! (usually rad) for positions.
//!
//! # Example
//! ```
//! use motion_policy::{Demonstration, FitOptions, Policy, PolicyConfig, fit};
//!
//! // Two seconds of a 1 Hz movement sampled at 1 kHz.
//! let t: Vec<f64> = (0..2000).map(|i| i as f64 * 1e-3).collect();
//! let y: Vec<Vec<f64>> = t
//!     .iter()
//!     .map(|&t| vec![(std::f64::consts::TAU * t).sin()])
//!     .collect();
//! let demo = Demonstration::new(vec!["elbow".into()], t, y).unwrap();
//! let fitted = fit(&demo, &FitOptions::default()).unwrap();
//! assert!((fitted.pattern.frequency_hz - 1.0).abs() < 0.005);
//!
//! let mut policy = Policy::new(&fitted.pattern, &PolicyConfig::default()).unwrap();
//! for _ in 0..1000 {
//!     policy.step();
//! }
//! assert!(policy.position()[0].abs() < 0.05); // back to sin(2π·1 s) = 0
//! ```

mod config;
mod demo;
mod error;
mod etd;
mod fastmath;
mod fit;
mod forcing;
mod frequency;
mod kernels;
mod oscillator;
mod pattern;
mod policy;
mod ramp;
mod report;
mod rls;
mod rollout;

pub use config::{
    DT_RANGE, EffectiveParams, Frequency, Modulation, PhaseCoupling, PolicyConfig, TempoMode,
};
pub use demo::{Demonstration, PreprocessOptions, Preprocessed};
pub use error::{PolicyError, Result};
pub use fit::{FitOptions, Fitted, fit, fit_preprocessed, fit_with_progress};
pub use frequency::{
    COHERENCE_CYCLES, CandidateKind, DofPeriodicity, DofRole, Exclusion, FrequencyCandidate,
    FrequencyEstimate, FrequencyReport, MAX_DRIFT, MIN_SCORE, PERIOD_RATIO, PERIOD_SLACK,
    Refinement, analyze_frequency, check_frequency_from, estimate_frequency,
};
pub use kernels::{DEFAULT_KERNELS, DEFAULT_WIDTH, KernelBank, KernelEval};
pub use oscillator::{
    OscillatorParams, OscillatorState, cycle_phase_from_kernel_phase, kernel_phase_from_cycle_phase,
};
pub use pattern::{FORMAT_VERSION, Pattern};
pub use policy::{MAX_GROUP_MEMBERS, Policy};
pub use ramp::Ramp;
pub use report::{DofReport, FitMethod, FitReport};
pub use rls::IncrementalLwr;
pub use rollout::{Freeze, Rollout, RolloutSample, rollout, rollout_blocking};
