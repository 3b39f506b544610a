//! What a base-frequency estimate reports: the estimate, every DOF's
//! part in it, and the runner-up candidates.

use serde::{Deserialize, Serialize};

/// A base-frequency estimate (the short form of [`FrequencyReport`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrequencyEstimate {
    /// Base frequency, Hz.
    pub hz: f64,
    /// Pooled normalised square difference periodicity of the used DOFs at
    /// one period, in [0, 1]: 1 when every cycle repeats exactly.
    pub periodicity: f64,
    /// Number of full periods in the data.
    pub periods: f64,
    /// Confidence in the estimate, in [0, 1] (see [`FrequencyReport::confidence`]).
    pub confidence: f64,
}

/// What the estimate did with a DOF.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DofRole {
    /// Used as recorded (line removed, unit variance).
    Used,
    /// Mostly drift: used after removing a moving average over one period.
    Detrended,
    /// Not used; [`DofPeriodicity::exclusion`] says why.
    Excluded,
}

impl DofRole {
    /// Name used in reports and on the wire.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Used => "used",
            Self::Detrended => "detrended",
            Self::Excluded => "excluded",
        }
    }
}

/// Why a DOF was left out of the estimate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Exclusion {
    /// Not named in `frequency_from`.
    NotSelected,
    /// No variation at all.
    Constant,
    /// Mostly drift, and what is left after detrending does not repeat.
    Trend,
    /// No lag repeats it (its best periodicity is below [`MIN_SCORE`]).
    NoiseOnly,
    /// It repeats, but not at the joint period (score below [`MIN_SCORE`]).
    LowScore,
}

impl Exclusion {
    /// Name used in reports and on the wire.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::NotSelected => "not_selected",
            Self::Constant => "constant",
            Self::Trend => "trend",
            Self::NoiseOnly => "noise_only",
            Self::LowScore => "low_score",
        }
    }
}

/// One DOF's periodicity and role in the estimate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DofPeriodicity {
    /// DOF name.
    pub name: String,
    /// Used, detrended or excluded.
    pub role: DofRole,
    /// Why it was excluded (`None` when used or detrended).
    pub exclusion: Option<Exclusion>,
    /// Periodicity at the joint period (normalised square difference
    /// function `r`, in [−1, 1]; of the detrended signal when detrended):
    /// 1 = repeats exactly, 0 = unrelated, −1 = inverted.
    pub score: f64,
    /// The DOF's own base frequency, Hz (`None` when no lag repeats it).
    pub own_hz: Option<f64>,
    /// Periodicity at its own period, in [−1, 1] (0 when it has none).
    pub own_score: f64,
    /// Fraction of its variance slower than the joint period, in [0, 1].
    pub drift: f64,
    /// What was seen and done, in words.
    pub reason: String,
}

/// How a candidate relates to the estimate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CandidateKind {
    /// An integer multiple of the estimate (a period that is a fraction of
    /// the chosen one): a harmonic, e.g. the step frequency of a gait.
    Harmonic,
    /// An integer fraction of the estimate (a period of several cycles).
    MultiplePeriod,
    /// Not harmonically related: another rhythm.
    Unrelated,
}

/// A frequency the estimate considered and did not choose.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrequencyCandidate {
    /// Frequency, Hz.
    pub hz: f64,
    /// Pooled periodicity at its period, in [−1, 1].
    pub score: f64,
    /// `hz` divided by the estimate (2 for the second harmonic, 1/3 for a
    /// period of three cycles).
    pub ratio: f64,
    /// How it relates to the estimate.
    pub kind: CandidateKind,
    /// Short label, e.g. `2nd harmonic: step frequency in a gait`.
    pub label: String,
    /// Why it was not chosen, in words.
    pub reason: String,
}

/// Which refinement gave the reported value.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Refinement {
    /// Phase-coherent least squares of a harmonic model over the record.
    LeastSquares,
    /// Cycle-to-cycle lags (the record's tempo changes).
    CycleLags,
    /// Summed power spectrum (no lag repeats the data).
    Spectrum,
}

impl Refinement {
    /// Name used in reports and on the wire.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::LeastSquares => "least_squares",
            Self::CycleLags => "cycle_lags",
            Self::Spectrum => "spectrum",
        }
    }
}

/// The full base-frequency analysis: the estimate, each DOF's periodicity
/// and role, and the candidates that were considered.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrequencyReport {
    /// Base frequency, Hz.
    pub hz: f64,
    /// Confidence in [0, 1]: the pooled periodicity times the score-weighted
    /// share of used DOFs whose own period is the joint one or an integer
    /// fraction of it (within 3 %). Below ~0.3 give the frequency or choose
    /// the DOFs.
    pub confidence: f64,
    /// Pooled periodicity of the used DOFs at one period, in [0, 1].
    pub periodicity: f64,
    /// Full periods in the data at `hz`.
    pub periods: f64,
    /// Which refinement gave `hz`.
    pub refinement: Refinement,
    /// Phase-coherent least-squares value, Hz (`None` without refinement).
    pub coherent_hz: Option<f64>,
    /// Cycle-to-cycle value, Hz (`None` from the spectrum).
    pub cycle_hz: Option<f64>,
    /// Every DOF of the demonstration, in order.
    pub dofs: Vec<DofPeriodicity>,
    /// Runner-up candidates, best first (at most 5).
    pub alternatives: Vec<FrequencyCandidate>,
}

impl FrequencyReport {
    /// The short form.
    pub fn estimate(&self) -> FrequencyEstimate {
        FrequencyEstimate {
            hz: self.hz,
            periodicity: self.periodicity,
            periods: self.periods,
            confidence: self.confidence,
        }
    }

    /// One line, e.g. `0.970 Hz (confidence 0.81); also considered 1.940 Hz
    /// (2nd harmonic: step frequency in a gait)`.
    pub fn summary(&self) -> String {
        let mut s = format!("{:.3} Hz (confidence {:.2})", self.hz, self.confidence);
        if !self.alternatives.is_empty() {
            let alts: Vec<String> = self
                .alternatives
                .iter()
                .map(|a| format!("{:.3} Hz ({})", a.hz, a.label))
                .collect();
            s.push_str("; also considered ");
            s.push_str(&alts.join(", "));
        }
        s
    }
}
