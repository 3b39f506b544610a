//! The pattern document's record of how it was learned: the
//! [`FitMethod`] and the [`FitReport`] (with one [`DofReport`] per DOF)
//! stored inside a [`Pattern`](crate::Pattern) and written by the fit.

use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::error::{PolicyError, Result};
use crate::frequency::FrequencyReport;

/// Learning method.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FitMethod {
    /// Global batch least squares (faer).
    #[default]
    Batch,
    /// Per-kernel batch locally weighted regression.
    Lwr,
    /// Incremental LWR: per-kernel recursive least squares with forgetting.
    Rls,
}

impl FitMethod {
    /// Name used in files, flags and the API.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Batch => "batch",
            Self::Lwr => "lwr",
            Self::Rls => "rls",
        }
    }
}

impl FromStr for FitMethod {
    type Err = PolicyError;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "batch" => Ok(Self::Batch),
            "lwr" => Ok(Self::Lwr),
            "rls" => Ok(Self::Rls),
            _ => Err(PolicyError::InvalidPattern {
                reason: format!("unknown method `{s}` (expected batch, lwr or rls)"),
            }),
        }
    }
}

/// Per-DOF fit quality.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DofReport {
    /// DOF name.
    pub name: String,
    /// RMSE of the learned forcing term against eq 9's target, over the
    /// target's range.
    pub forcing_nrmse: f64,
    /// RMSE of a rollout from the demo's start against the demo, over the
    /// demo's range.
    pub trajectory_nrmse: f64,
}

/// What a fit found and how well it reproduces the demonstration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FitReport {
    /// Method used.
    pub method: FitMethod,
    /// Base frequency, Hz.
    pub frequency_hz: f64,
    /// Whether the frequency was extracted (true) or given.
    pub frequency_extracted: bool,
    /// Normalised autocorrelation at one period (1 = perfectly periodic).
    pub periodicity: Option<f64>,
    /// Full periods covered by the demonstration.
    pub periods: f64,
    /// Samples used (after resampling).
    pub samples: usize,
    /// Uniform sample step, seconds.
    pub dt: f64,
    /// Per-DOF quality (empty when the fit ran with `evaluate: false`).
    pub dofs: Vec<DofReport>,
    /// Human-readable warnings (few periods, poor fit, aperiodic data).
    pub warnings: Vec<String>,
    /// The frequency extraction's analysis: confidence, each DOF's
    /// periodicity and role, runner-up candidates (`None` when the
    /// frequency was given, and in patterns saved before it existed).
    #[serde(default)]
    pub frequency_analysis: Option<FrequencyReport>,
}
