//! The offline verbs: `fit`, `rollout`, `plot`. No server needed: they
//! read and write files and use the policy library directly.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand, ValueEnum};
use motion_policy::{
    FitMethod, FitOptions, Freeze, Frequency, Modulation, Pattern, PhaseCoupling, Policy,
    PolicyConfig, PreprocessOptions, TempoMode, fit, rollout,
};

use crate::csv::{read_demo, read_table, rollout_csv};
use crate::plot::{Panel, Series, render};

/// Learning method flag.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub(crate) enum MethodArg {
    /// Global batch least squares (faer).
    Batch,
    /// Per-kernel locally weighted regression (batch).
    Lwr,
    /// Incremental LWR: recursive least squares with forgetting.
    Rls,
}

impl From<MethodArg> for FitMethod {
    fn from(m: MethodArg) -> Self {
        match m {
            MethodArg::Batch => FitMethod::Batch,
            MethodArg::Lwr => FitMethod::Lwr,
            MethodArg::Rls => FitMethod::Rls,
        }
    }
}

/// `motionctl fit`.
#[derive(Debug, Args)]
pub(crate) struct FitArgs {
    /// Demonstration CSV: header `t,<dof1>,...`, time in seconds, one row
    /// per sample.
    pub(crate) demo: PathBuf,
    /// The pattern JSON file to write.
    #[arg(short, long, value_name = "FILE")]
    pub(crate) output: PathBuf,
    /// Learning method: batch least squares, locally weighted regression,
    /// or recursive least squares.
    #[arg(long, value_enum, default_value = "batch")]
    pub(crate) method: MethodArg,
    /// Base frequency, Hz [default: extracted from the data]
    #[arg(long, value_name = "HZ")]
    pub(crate) frequency: Option<f64>,
    /// Number of kernels N per DOF.
    #[arg(long, value_name = "N", default_value_t = 25)]
    pub(crate) kernels: usize,
    /// Kernel width h, 1/rad² [default: from N and the method]
    #[arg(long, value_name = "H")]
    pub(crate) width: Option<f64>,
    /// Oscillator convergence rate μ, 1/s.
    #[arg(long, default_value_t = 20.0)]
    pub(crate) mu: f64,
    /// Transformation gain β, 1/s.
    #[arg(long, default_value_t = 3.0)]
    pub(crate) beta: f64,
    /// Oscillator energy E0 (sets the amplitude scale).
    #[arg(long, default_value_t = 0.5)]
    pub(crate) e0: f64,
    /// Baseline y_m: one value for every DOF or a comma list with one per
    /// DOF, in the DOFs' units [default: each DOF's mean]
    #[arg(
        long,
        value_delimiter = ',',
        allow_hyphen_values = true,
        value_name = "Y[,Y..]"
    )]
    pub(crate) midpoint: Option<Vec<f64>>,
    /// RLS forgetting factor λ in (0, 1] (`--method rls`).
    #[arg(long, default_value_t = 0.9995)]
    pub(crate) lambda: f64,
    /// Gaussian smoothing of noisy recordings: standard deviation, seconds
    /// (0: none).
    #[arg(long, value_name = "SECONDS", default_value_t = 0.0)]
    pub(crate) smoothing: f64,
    /// Resample onto this time step, seconds [default: the median step]
    #[arg(long, value_name = "SECONDS")]
    pub(crate) resample: Option<f64>,
    /// Extract the base frequency from these DOFs only (comma-separated
    /// names) [default: every periodic DOF]
    #[arg(
        long = "frequency-from",
        value_name = "DOF[,DOF..]",
        value_delimiter = ','
    )]
    pub(crate) frequency_from: Vec<String>,
    /// Print the fit report as JSON instead of a table.
    #[arg(long)]
    pub(crate) json: bool,
}

impl FitArgs {
    pub(crate) fn options(&self) -> FitOptions {
        FitOptions {
            method: self.method.into(),
            frequency_hz: self.frequency,
            frequency_from: (!self.frequency_from.is_empty()).then(|| self.frequency_from.clone()),
            kernels: self.kernels,
            width: self.width,
            mu: self.mu,
            beta: self.beta,
            e0: self.e0,
            midpoint: self.midpoint.clone(),
            lambda: self.lambda,
            preprocess: PreprocessOptions {
                dt: self.resample,
                smoothing: self.smoothing,
            },
            ..FitOptions::default()
        }
    }
}

pub(crate) fn cmd_fit(a: &FitArgs) -> Result<()> {
    let demo = read_demo(&a.demo)?;
    let fitted =
        fit(&demo, &a.options()).with_context(|| format!("{}: fit failed", a.demo.display()))?;
    write_new(&a.output, &fitted.pattern.to_json())?;
    if a.json {
        // The report as the policy library serialises it, with the
        // analysis's one-line summary (a method there, a field here, as
        // in the daemon's FitReport).
        let mut report = serde_json::to_value(&fitted.report)?;
        if let (Some(f), Some(obj)) = (
            &fitted.report.frequency_analysis,
            report
                .get_mut("frequency_analysis")
                .and_then(|v| v.as_object_mut()),
        ) {
            obj.insert("summary".into(), serde_json::json!(f.summary()));
        }
        out!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print_report(&fitted.report);
        out!("pattern written to {}", a.output.display());
    }
    Ok(())
}

pub(crate) fn print_report(r: &motion_policy::FitReport) {
    out!(
        "method {}  frequency {:.5} Hz ({})  periods {:.1}  samples {} at {:.4} s{}",
        r.method.as_str(),
        r.frequency_hz,
        if r.frequency_extracted {
            "extracted"
        } else {
            "given"
        },
        r.periods,
        r.samples,
        r.dt,
        r.periodicity
            .map(|p| format!("  periodicity {p:.3}"))
            .unwrap_or_default()
    );
    if let Some(f) = &r.frequency_analysis {
        for line in frequency_lines(
            &f.summary(),
            f.dofs.iter().map(|d| DofPart {
                name: &d.name,
                role: d.role.as_str(),
                exclusion: d.exclusion.map_or("", |e| e.as_str()),
                reason: &d.reason,
            }),
        ) {
            out!("{line}");
        }
    }
    print_quality(
        r.dofs
            .iter()
            .map(|d| (d.name.as_str(), d.forcing_nrmse, d.trajectory_nrmse)),
        &r.warnings,
    );
}

/// One DOF's part in the base-frequency estimate, as `fit` and `pattern
/// fit` print it.
pub(crate) struct DofPart<'a> {
    /// DOF name.
    pub(crate) name: &'a str,
    /// `used`, `detrended` or `excluded`.
    pub(crate) role: &'a str,
    /// Why it was excluded (`constant`, `not_selected`, ...; empty when
    /// used or detrended).
    pub(crate) exclusion: &'a str,
    /// What was seen and done, in words.
    pub(crate) reason: &'a str,
}

/// The frequency analysis for people: the summary line, then one line
/// per DOF that was excluded or detrended, with its reason (DOFs used as
/// recorded need no line).
pub(crate) fn frequency_lines<'a>(
    summary: &str,
    dofs: impl Iterator<Item = DofPart<'a>>,
) -> Vec<String> {
    let mut lines = vec![format!("base frequency: {summary}")];
    for d in dofs.filter(|d| d.role != "used") {
        let role = if d.exclusion.is_empty() {
            d.role.to_owned()
        } else {
            format!("{} ({})", d.role, d.exclusion)
        };
        lines.push(format!("  {} {role}: {}", d.name, d.reason));
    }
    lines
}

/// The per-DOF fit-quality table and the warnings, as printed by `fit`,
/// `pattern fit` and `pattern show`.
pub(crate) fn print_quality<'a>(
    rows: impl Iterator<Item = (&'a str, f64, f64)> + Clone,
    warnings: &[String],
) {
    let w = rows
        .clone()
        .map(|(name, _, _)| name.len())
        .max()
        .unwrap_or(3)
        .max(3);
    out!(
        "{:<w$}  {:>14}  {:>17}",
        "dof",
        "forcing NRMSE",
        "trajectory NRMSE"
    );
    for (name, forcing, trajectory) in rows {
        out!(
            "{name:<w$}  {:>13.4}%  {:>16.4}%",
            100.0 * forcing,
            100.0 * trajectory
        );
    }
    for warning in warnings {
        out!("warning: {warning}");
    }
}

/// `motionctl rollout`.
#[derive(Debug, Args)]
pub(crate) struct RolloutArgs {
    /// Pattern JSON (from `motionctl fit` or `pattern export`).
    pub(crate) pattern: PathBuf,
    /// The CSV file to write: `t,phase,energy,<dofs...>`.
    #[arg(short, long, value_name = "FILE")]
    pub(crate) output: PathBuf,
    /// Length of the rollout, seconds.
    #[arg(long, value_name = "SECONDS")]
    pub(crate) duration: f64,
    /// Time step, seconds (0.0001 to 0.02).
    #[arg(long, value_name = "SECONDS", default_value_t = 0.001)]
    pub(crate) dt: f64,
    /// Amplitude factor on y − y_m (E0 × A²) [default: 1]
    #[arg(long, value_name = "A")]
    pub(crate) amplitude_scale: Option<f64>,
    /// Factor on the fitted frequency [default: 1]
    #[arg(long, value_name = "F", conflicts_with = "frequency")]
    pub(crate) frequency_scale: Option<f64>,
    /// Frequency, Hz (instead of --frequency-scale) [default: the fitted one]
    #[arg(long, value_name = "HZ")]
    pub(crate) frequency: Option<f64>,
    /// Offset added to the fitted midpoint y_m, in the DOFs' units: one
    /// value for every DOF or one per DOF [default: 0]
    #[arg(
        long,
        value_delimiter = ',',
        allow_hyphen_values = true,
        value_name = "Y[,Y..]"
    )]
    pub(crate) midpoint: Option<Vec<f64>>,
    /// Use the paper's literal tempo (only k changes) instead of shape-preserving.
    #[arg(long)]
    pub(crate) paper_tempo: bool,
    /// Use the paper's literal phase coupling (eq 7 slows u̇ only).
    #[arg(long)]
    pub(crate) paper_coupling: bool,
    /// Block the actual position between START and END, seconds (paper
    /// Fig 3).
    #[arg(long, value_name = "START:END")]
    pub(crate) freeze: Option<String>,
    /// Phase coupling gain α_u (eq 7) [default: 200 with --freeze, else 0]
    #[arg(long, value_name = "GAIN")]
    pub(crate) alpha_u: Option<f64>,
    /// Position coupling gain α_y, 1/s (eq 8) [default: 50 with --freeze,
    /// else 0]
    #[arg(long, value_name = "PER_S")]
    pub(crate) alpha_y: Option<f64>,
}

pub(crate) fn read_pattern(path: &Path) -> Result<Pattern> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("{}: cannot read", path.display()))?;
    Pattern::from_json(&text).with_context(|| format!("{}: not a valid pattern", path.display()))
}

fn parse_freeze(s: &str) -> Result<Freeze> {
    let (a, b) = s
        .split_once(':')
        .with_context(|| format!("--freeze `{s}`: expected START:END in seconds"))?;
    let start: f64 = a
        .trim()
        .parse()
        .with_context(|| format!("--freeze: `{a}` is not a number"))?;
    let end: f64 = b
        .trim()
        .parse()
        .with_context(|| format!("--freeze: `{b}` is not a number"))?;
    if !(start.is_finite() && end.is_finite() && start >= 0.0 && end > start) {
        bail!("--freeze {s}: need 0 <= START < END");
    }
    Ok(Freeze { start, end })
}

pub(crate) fn cmd_rollout(a: &RolloutArgs) -> Result<()> {
    let pattern = read_pattern(&a.pattern)?;
    let freeze = a.freeze.as_deref().map(parse_freeze).transpose()?;
    let default_gain = |paper: f64| if freeze.is_some() { paper } else { 0.0 };
    let config = PolicyConfig {
        dt: a.dt,
        tempo: if a.paper_tempo {
            TempoMode::Paper
        } else {
            TempoMode::ShapePreserving
        },
        phase_coupling: if a.paper_coupling {
            PhaseCoupling::Paper
        } else {
            PhaseCoupling::TimeScaling
        },
        alpha_u: a.alpha_u.unwrap_or(default_gain(200.0)),
        alpha_y: a.alpha_y.unwrap_or(default_gain(50.0)),
        ..PolicyConfig::default()
    };
    let mut policy = Policy::new(&pattern, &config)?;
    let n = pattern.dofs();
    let offsets = match &a.midpoint {
        None => None,
        Some(v) if v.len() == 1 => Some(vec![v[0]; n]),
        Some(v) if v.len() == n => Some(v.clone()),
        Some(v) => bail!(
            "--midpoint: {} values for {n} DOFs (give one, or one per DOF)",
            v.len()
        ),
    };
    let m = Modulation {
        amplitude_scale: a.amplitude_scale,
        frequency: a
            .frequency
            .map(Frequency::Hz)
            .or(a.frequency_scale.map(Frequency::Scale)),
        midpoint_offset: offsets.clone(),
        ..Modulation::default()
    };
    policy.modulate(&m)?;
    // Start on the modulated limit cycle, at the correspondingly scaled and
    // shifted initial position, so the rollout has no start-up transient.
    let scale = a.amplitude_scale.unwrap_or(1.0);
    let y0: Vec<f64> = (0..n)
        .map(|j| {
            let ym = pattern.midpoint[j];
            ym + scale * (pattern.initial_position[j] - ym) + offsets.as_ref().map_or(0.0, |o| o[j])
        })
        .collect();
    policy.reset(pattern.initial_phase, &y0)?;
    let r = rollout(&mut policy, a.duration, freeze, &[])?;
    write_new(&a.output, &rollout_csv(&pattern.dof_names, &r))?;
    out!("{} rows written to {}", r.len(), a.output.display());
    Ok(())
}

/// `motionctl plot`.
#[derive(Debug, Subcommand)]
pub(crate) enum PlotCmd {
    /// A demonstration against its fitted pattern's rollout, one panel per
    /// DOF.
    Fit {
        /// The demonstration CSV.
        demo: PathBuf,
        /// The pattern JSON fitted from it.
        pattern: PathBuf,
        /// The SVG file to write.
        #[arg(short, long, value_name = "FILE")]
        output: PathBuf,
    },
    /// A CSV from `motionctl rollout` or `session watch -o`: the phase and
    /// one panel per DOF (setpoint against `<dof>_measured` when present).
    Rollout {
        /// The CSV file (`t,phase,energy,<dofs...>`).
        csv: PathBuf,
        /// The SVG file to write.
        #[arg(short, long, value_name = "FILE")]
        output: PathBuf,
    },
}

pub(crate) fn cmd_plot(cmd: &PlotCmd) -> Result<()> {
    match cmd {
        PlotCmd::Fit {
            demo,
            pattern,
            output,
        } => {
            let demo = read_demo(demo)?;
            let pattern = read_pattern(pattern)?;
            let dt = demo
                .median_step()
                .clamp(1e-4, 0.02)
                .min(0.1 / pattern.frequency_hz);
            let config = PolicyConfig {
                dt,
                ..PolicyConfig::default()
            };
            let mut policy = Policy::new(&pattern, &config)?;
            let r = rollout(&mut policy, demo.duration(), None, &[])?;
            let t0 = demo.times()[0];
            let times: Vec<f64> = demo.times().iter().map(|t| t - t0).collect();
            let panels: Vec<Panel> = (0..pattern.dofs())
                .map(|j| {
                    let name = pattern.dof_names[j].as_str();
                    Panel::new(name, "t [s]", name)
                        .with(
                            Series::new("demonstration", times.clone(), demo.column(j).to_vec())
                                .color("#444"),
                        )
                        .with(
                            Series::new("pattern", r.t.clone(), r.dof(j))
                                .color("#d62728")
                                .dashed(),
                        )
                })
                .collect();
            let title = format!(
                "{} pattern at {:.4} Hz vs demonstration",
                pattern.method.as_str(),
                pattern.frequency_hz
            );
            write_new(output, &render(&title, &panels, 2.min(panels.len())))?;
            out!("plot written to {}", output.display());
        }
        PlotCmd::Rollout { csv, output } => {
            let table = read_table(csv)?;
            if table.names.len() < 4 || table.names[0] != "t" {
                bail!(
                    "{}: expected a header `t,phase,energy,<dofs...>`",
                    csv.display()
                );
            }
            let t = table.columns[0].clone();
            let mut panels = vec![Panel::new("phase", "t [s]", "θ [rad]").with(Series::new(
                "",
                t.clone(),
                table.columns[1].clone(),
            ))];
            // A `<dof>_measured` column (from `session watch -o`) is drawn
            // in its DOF's panel, dashed, against the setpoint.
            let column = |n: &str| table.names.iter().position(|c| c == n);
            for (name, col) in table.names.iter().zip(&table.columns).skip(3) {
                if name
                    .strip_suffix("_measured")
                    .is_some_and(|d| column(d).is_some())
                {
                    continue;
                }
                let mut p = Panel::new(name.as_str(), "t [s]", name);
                match column(&format!("{name}_measured")) {
                    Some(m) => {
                        p = p
                            .with(Series::new("setpoint", t.clone(), col.clone()).color("#d62728"))
                            .with(
                                Series::new("measured", t.clone(), table.columns[m].clone())
                                    .color("#444")
                                    .dashed(),
                            );
                    }
                    None => p = p.with(Series::new("", t.clone(), col.clone())),
                }
                panels.push(p);
            }
            write_new(output, &render(&csv.display().to_string(), &panels, 2))?;
            out!("plot written to {}", output.display());
        }
    }
    Ok(())
}

/// Writes `text` to `path` through a temporary file and a rename, so a
/// failure never leaves a half-written output.
pub(crate) fn write_new(path: &Path, text: &str) -> Result<()> {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let tmp = dir.join(format!(
        ".{}.tmp{}",
        path.file_name().and_then(|n| n.to_str()).unwrap_or("out"),
        std::process::id()
    ));
    std::fs::write(&tmp, text).with_context(|| format!("{}: cannot write", path.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("{}: cannot write", path.display()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_frequency_analysis_names_each_dof_left_out_or_detrended() {
        let part = |name, role, exclusion, reason| DofPart {
            name,
            role,
            exclusion,
            reason,
        };
        let lines = frequency_lines(
            "0.970 Hz (confidence 0.81)",
            [
                part("hip", "used", "", "repeats"),
                part("pelvis", "detrended", "", "mostly drift"),
                part("wrist", "excluded", "constant", "no variation"),
            ]
            .into_iter(),
        );
        assert_eq!(
            lines,
            [
                "base frequency: 0.970 Hz (confidence 0.81)",
                "  pelvis detrended: mostly drift",
                "  wrist excluded (constant): no variation",
            ]
        );
    }
}
