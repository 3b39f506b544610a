//! Demonstrations, patterns and fits on the wire.

use motion_policy::{FitMethod, FitOptions, FitReport, PreprocessOptions};
use motion_proto::v1;

use crate::error::{ServiceError, ServiceResult};
use crate::library::PatternSel;
use crate::storage::{DemoInfo, PatternRecord};
use crate::validate::{self, finite_opt};

impl From<&DemoInfo> for v1::DemonstrationInfo {
    fn from(d: &DemoInfo) -> Self {
        Self {
            name: d.name.clone(),
            dof_names: d.dof_names.clone(),
            units: d.units.clone(),
            tags: d.tags.clone(),
            source: d.source.clone(),
            samples: d.samples,
            duration_s: d.duration_s,
            created_unix_ms: d.created_ms,
        }
    }
}

/// Wire method from the domain's.
pub fn method_to_wire(m: FitMethod) -> v1::FitMethod {
    match m {
        FitMethod::Batch => v1::FitMethod::Batch,
        FitMethod::Lwr => v1::FitMethod::Lwr,
        FitMethod::Rls => v1::FitMethod::Rls,
    }
}

fn report_to_wire(r: &FitReport) -> v1::FitReport {
    v1::FitReport {
        frequency_hz: r.frequency_hz,
        frequency_extracted: r.frequency_extracted,
        periods: r.periods,
        samples: r.samples as u64,
        dofs: r
            .dofs
            .iter()
            .map(|d| v1::DofQuality {
                name: d.name.clone(),
                forcing_nrmse: d.forcing_nrmse,
                trajectory_nrmse: d.trajectory_nrmse,
            })
            .collect(),
        warnings: r.warnings.clone(),
        frequency_analysis: r.frequency_analysis.as_ref().map(analysis_to_wire),
    }
}

fn analysis_to_wire(a: &motion_policy::FrequencyReport) -> v1::FrequencyAnalysis {
    v1::FrequencyAnalysis {
        confidence: a.confidence,
        summary: a.summary(),
        dofs: a
            .dofs
            .iter()
            .map(|d| v1::DofPeriodicity {
                name: d.name.clone(),
                role: d.role.as_str().into(),
                exclusion: d
                    .exclusion
                    .map(|e| e.as_str().to_owned())
                    .unwrap_or_default(),
                score: d.score,
                own_hz: d.own_hz,
                drift: d.drift,
                reason: d.reason.clone(),
            })
            .collect(),
        alternatives: a
            .alternatives
            .iter()
            .map(|c| v1::FrequencyCandidate {
                hz: c.hz,
                score: c.score,
                ratio: c.ratio,
                kind: match c.kind {
                    motion_policy::CandidateKind::Harmonic => "harmonic",
                    motion_policy::CandidateKind::MultiplePeriod => "multiple_period",
                    motion_policy::CandidateKind::Unrelated => "unrelated",
                }
                .into(),
                label: c.label.clone(),
                reason: c.reason.clone(),
            })
            .collect(),
        refinement: a.refinement.as_str().into(),
    }
}

impl From<&PatternRecord> for v1::PatternInfo {
    fn from(p: &PatternRecord) -> Self {
        Self {
            library: p.library.clone(),
            version: p.version,
            demonstration: p.demonstration.clone(),
            method: method_to_wire(p.pattern.method) as i32,
            frequency_hz: p.pattern.frequency_hz,
            dof_names: p.pattern.dof_names.clone(),
            created_unix_ms: p.created_ms,
            report: p.pattern.report.as_ref().map(report_to_wire),
            parameters_json: p.parameters_json.clone(),
        }
    }
}

fn finite(field: &str, v: Option<f64>) -> ServiceResult<Option<f64>> {
    finite_opt(field, v)
}

/// Fit options from the wire parameters (unset = the paper's defaults).
pub fn fit_options(p: &v1::FitParameters) -> ServiceResult<FitOptions> {
    let method = match v1::FitMethod::try_from(p.method) {
        Ok(v1::FitMethod::Unspecified | v1::FitMethod::Batch) => FitMethod::Batch,
        Ok(v1::FitMethod::Lwr) => FitMethod::Lwr,
        Ok(v1::FitMethod::Rls) => FitMethod::Rls,
        Err(_) => {
            return Err(ServiceError::invalid(
                "parameters.method",
                format!("unknown method {} (expected BATCH, LWR or RLS)", p.method),
            ));
        }
    };
    let d = FitOptions::default();
    if p.midpoint.iter().any(|v| !v.is_finite()) {
        return Err(ServiceError::invalid(
            "parameters.midpoint",
            "values must be finite",
        ));
    }
    let kernels = p.kernels.unwrap_or(d.kernels as u32);
    if !(2..=1000).contains(&kernels) {
        return Err(ServiceError::invalid(
            "parameters.kernels",
            format!("{kernels} is outside [2, 1000]"),
        ));
    }
    Ok(FitOptions {
        method,
        frequency_hz: finite("parameters.frequency_hz", p.frequency_hz)?,
        kernels: kernels as usize,
        width: finite("parameters.width", p.width)?,
        mu: finite("parameters.mu", p.mu)?.unwrap_or(d.mu),
        beta: finite("parameters.beta", p.beta)?.unwrap_or(d.beta),
        e0: finite("parameters.e0", p.e0)?.unwrap_or(d.e0),
        midpoint: (!p.midpoint.is_empty()).then(|| p.midpoint.clone()),
        lambda: finite("parameters.lambda", p.lambda)?.unwrap_or(d.lambda),
        frequency_from: if p.frequency_from.is_empty() {
            None
        } else {
            for (i, d) in p.frequency_from.iter().enumerate() {
                validate::label(&format!("parameters.frequency_from[{i}]"), d)?;
            }
            Some(p.frequency_from.clone())
        },
        preprocess: PreprocessOptions {
            dt: None,
            smoothing: finite("parameters.smoothing_s", p.smoothing_s)?.unwrap_or(0.0),
        },
        ..d
    })
}

/// The parameters as the user gave them, as JSON (stored with the pattern).
pub fn parameters_json(p: &v1::FitParameters) -> String {
    let method = v1::FitMethod::try_from(p.method).map_or("unknown", |m| m.as_str_name());
    serde_json::json!({
        "method": method,
        "frequency_hz": p.frequency_hz,
        "kernels": p.kernels,
        "width": p.width,
        "mu": p.mu,
        "beta": p.beta,
        "e0": p.e0,
        "midpoint": p.midpoint,
        "lambda": p.lambda,
        "smoothing_s": p.smoothing_s,
        "frequency_from": p.frequency_from,
    })
    .to_string()
}

/// A pattern reference (INVALID_ARGUMENT `pattern` when missing).
pub fn pattern_sel(r: Option<&v1::PatternRef>, field: &str) -> ServiceResult<PatternSel> {
    let r = r.ok_or_else(|| ServiceError::invalid(field, "missing"))?;
    validate::name(&format!("{field}.library"), &r.library)?;
    Ok(PatternSel {
        library: r.library.clone(),
        version: (r.version != 0).then_some(r.version),
    })
}
