//! A learned rhythmic pattern: everything needed to play it back.
//!
//! Patterns serialise to JSON with a `format_version`; the same document is
//! written by `motionctl fit`, stored by the daemon and exchanged by its
//! export/import RPCs.

use std::f64::consts::TAU;

use serde::{Deserialize, Serialize};

use crate::error::{PolicyError, Result, check_positive};
use crate::kernels::KernelBank;
use crate::report::{FitMethod, FitReport};

/// Version of the JSON format written by [`Pattern::to_json`].
pub const FORMAT_VERSION: u32 = 1;

/// A fitted multi-DOF rhythmic control policy (paper Fig 4: one oscillator,
/// one transformation system and weight set per DOF).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Pattern {
    /// JSON format version ([`FORMAT_VERSION`]).
    pub format_version: u32,
    /// DOF names, in column order.
    pub dof_names: Vec<String>,
    /// Units of each DOF (e.g. `rad`); informational.
    #[serde(default)]
    pub units: Vec<String>,
    /// Base frequency of the demonstration, Hz; `k0 = 2π · frequency_hz`.
    pub frequency_hz: f64,
    /// Energy `E0` the weights were fitted at (paper default 0.5).
    pub e0: f64,
    /// Oscillator convergence rate `μ` (paper default 20).
    pub mu: f64,
    /// Transformation-system gain `β`, 1/s (paper default 3).
    pub beta: f64,
    /// Baseline `y_m` per DOF, in the DOF's unit.
    pub midpoint: Vec<f64>,
    /// Kernel centres and widths, shared by all DOFs.
    pub kernels: KernelBank,
    /// Weights `w_i = [w_z, w_bias]` per DOF and kernel: `weights[dof][kernel]`.
    pub weights: Vec<Vec<[f64; 2]>>,
    /// Position of each DOF at the start of the demonstration.
    pub initial_position: Vec<f64>,
    /// Cycle phase `θ` (rad) of the demonstration's first sample.
    pub initial_phase: f64,
    /// How the weights were learned.
    pub method: FitMethod,
    /// Quality of the fit, when the pattern came from a fit.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub report: Option<FitReport>,
}

impl Pattern {
    /// Number of DOFs.
    pub fn dofs(&self) -> usize {
        self.dof_names.len()
    }

    /// Base angular frequency `k0 = 2π f`, rad/s.
    pub fn k0(&self) -> f64 {
        TAU * self.frequency_hz
    }

    /// Checks every size and value; run on anything read from outside.
    pub fn validate(&self) -> Result<()> {
        let bad = |reason: String| Err(PolicyError::InvalidPattern { reason });
        if self.format_version != FORMAT_VERSION {
            return bad(format!(
                "unsupported format_version {} (this build reads {FORMAT_VERSION})",
                self.format_version
            ));
        }
        let n = self.dofs();
        if n == 0 {
            return bad("no DOFs".into());
        }
        self.kernels.validate()?;
        check_positive("frequency_hz", self.frequency_hz)?;
        check_positive("e0", self.e0)?;
        check_positive("mu", self.mu)?;
        check_positive("beta", self.beta)?;
        let sized = [
            ("midpoint", self.midpoint.len()),
            ("initial_position", self.initial_position.len()),
            ("weights", self.weights.len()),
        ];
        for (what, len) in sized {
            if len != n {
                return bad(format!("`{what}` has {len} entries for {n} DOFs"));
            }
        }
        if !self.units.is_empty() && self.units.len() != n {
            return bad(format!(
                "`units` has {} entries for {n} DOFs",
                self.units.len()
            ));
        }
        for (j, w) in self.weights.iter().enumerate() {
            if w.len() != self.kernels.len() {
                return bad(format!(
                    "DOF {j} has {} weight pairs for {} kernels",
                    w.len(),
                    self.kernels.len()
                ));
            }
            if w.iter().flatten().any(|v| !v.is_finite()) {
                return bad(format!("DOF {j} has a non-finite weight"));
            }
        }
        if self
            .midpoint
            .iter()
            .chain(&self.initial_position)
            .chain(std::iter::once(&self.initial_phase))
            .any(|v| !v.is_finite())
        {
            return bad("non-finite midpoint, initial position or phase".into());
        }
        Ok(())
    }

    /// Serialises to pretty JSON.
    pub fn to_json(&self) -> String {
        // Serialising plain numbers and strings cannot fail.
        serde_json::to_string_pretty(self).unwrap_or_default()
    }

    /// Parses and validates a JSON document.
    pub fn from_json(text: &str) -> Result<Self> {
        let p: Pattern = serde_json::from_str(text).map_err(|e| PolicyError::InvalidPattern {
            reason: e.to_string(),
        })?;
        p.validate()?;
        Ok(p)
    }
}
