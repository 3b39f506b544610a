//! `motionctl pattern ...`: the daemon's pattern library (fit a stored
//! demonstration with a progress bar, list, show, export, import, delete).

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use motion_cli::connect::Service;
use motion_proto::v1;
use motion_proto::v1::pattern_service_client::PatternServiceClient;
use tokio_stream::StreamExt;

use super::{Ctx, MAX_MESSAGE, all_pages};
use crate::offline::{DofPart, MethodArg, frequency_lines, print_quality, write_new};
use crate::output::{View, clean, print_list, print_one};

/// `motionctl pattern ...`.
#[derive(Debug, Subcommand)]
pub(crate) enum PatternCmd {
    /// Fit a stored demonstration into the next version of a library entry.
    Fit(FitArgs),
    /// List pattern versions, by library entry then version.
    List {
        /// Only this library entry (default: all).
        #[arg(long, default_value = "")]
        library: String,
    },
    /// Show a pattern and its fit report.
    Show {
        /// `NAME` (the latest version) or `NAME@V` (version V).
        pattern: String,
    },
    /// Delete a version (`NAME@V`), the latest (`NAME`), or every version
    /// (`NAME --all`).
    Rm {
        /// `NAME` (the latest version) or `NAME@V` (version V).
        pattern: String,
        /// Delete every version of the entry.
        #[arg(long)]
        all: bool,
    },
    /// Write a pattern's JSON (the offline `fit` format) to a file.
    Export {
        /// `NAME` (the latest version) or `NAME@V` (version V).
        pattern: String,
        /// The JSON file to write.
        #[arg(short, long, value_name = "FILE")]
        output: PathBuf,
    },
    /// Store a pattern JSON file (from `motionctl fit` or `export`) as the
    /// next version of a library entry.
    Import {
        /// The pattern JSON file.
        file: PathBuf,
        /// The library entry to add it to.
        #[arg(long)]
        name: String,
    },
}

/// `motionctl pattern fit`: the offline `fit`'s options; unset ones take
/// the daemon's defaults (those of `motionctl fit`).
#[derive(Debug, Args)]
pub(crate) struct FitArgs {
    /// The stored demonstration's name.
    demo: String,
    /// The library entry to add the new version to.
    #[arg(long)]
    name: String,
    /// Learning method: batch least squares, locally weighted regression,
    /// or recursive least squares.
    #[arg(long, value_enum, default_value = "batch")]
    method: MethodArg,
    /// Base frequency, Hz [default: extracted from the data]
    #[arg(long, value_name = "HZ")]
    frequency: Option<f64>,
    /// Number of kernels N per DOF [default: 25]
    #[arg(long, value_name = "N")]
    kernels: Option<u32>,
    /// Kernel width h, 1/rad² [default: from N and the method]
    #[arg(long, value_name = "H")]
    width: Option<f64>,
    /// Oscillator convergence rate μ, 1/s [default: 20]
    #[arg(long)]
    mu: Option<f64>,
    /// Transformation gain β, 1/s [default: 3]
    #[arg(long)]
    beta: Option<f64>,
    /// Oscillator energy E0 (sets the amplitude scale) [default: 0.5]
    #[arg(long)]
    e0: Option<f64>,
    /// Baseline y_m: one value for every DOF or a comma list with one per
    /// DOF, in the DOFs' units [default: each DOF's mean]
    #[arg(
        long,
        value_delimiter = ',',
        allow_hyphen_values = true,
        value_name = "Y[,Y..]"
    )]
    midpoint: Vec<f64>,
    /// RLS forgetting factor λ in (0, 1] (`--method rls`) [default: 0.9995]
    #[arg(long)]
    lambda: Option<f64>,
    /// Gaussian smoothing of noisy recordings: standard deviation, seconds
    /// [default: 0, none]
    #[arg(long, value_name = "SECONDS")]
    smoothing: Option<f64>,
    /// Extract the base frequency from these DOFs only (comma-separated
    /// names) [default: every periodic DOF]
    #[arg(
        long = "frequency-from",
        value_name = "DOF[,DOF..]",
        value_delimiter = ','
    )]
    frequency_from: Vec<String>,
}

/// Parses `NAME` (latest) or `NAME@V` (version V ≥ 1).
pub(crate) fn parse_ref(s: &str) -> Result<v1::PatternRef> {
    match s.rsplit_once('@') {
        Some((lib, v)) => {
            let version: u32 = v
                .parse()
                .with_context(|| format!("`{s}`: version `{v}` is not a number"))?;
            if version == 0 {
                bail!("`{s}`: versions start at 1 (omit @V for the latest)");
            }
            Ok(v1::PatternRef {
                library: lib.into(),
                version,
            })
        }
        None => Ok(v1::PatternRef {
            library: s.into(),
            version: 0,
        }),
    }
}

fn method_name(m: i32) -> &'static str {
    match v1::FitMethod::try_from(m) {
        Ok(v1::FitMethod::Lwr) => "lwr",
        Ok(v1::FitMethod::Rls) => "rls",
        _ => "batch",
    }
}

impl View for v1::PatternInfo {
    fn row(&self) -> String {
        format!(
            "{:<24} v{:<4} {:<6} {:>9.5} Hz {:>4} DOF  from {}",
            self.library,
            self.version,
            method_name(self.method),
            self.frequency_hz,
            self.dof_names.len(),
            if self.demonstration.is_empty() {
                "(import)"
            } else {
                &self.demonstration
            }
        )
    }
    fn json(&self) -> serde_json::Value {
        let report = self.report.as_ref().map(|r| {
            serde_json::json!({
                "frequency_hz": r.frequency_hz, "frequency_extracted": r.frequency_extracted,
                "periods": r.periods, "samples": r.samples, "warnings": r.warnings,
                "frequency_analysis": r.frequency_analysis.as_ref().map(analysis_json),
                "dofs": r.dofs.iter().map(|d| serde_json::json!({
                    "name": d.name, "forcing_nrmse": d.forcing_nrmse,
                    "trajectory_nrmse": d.trajectory_nrmse,
                })).collect::<Vec<_>>(),
            })
        });
        serde_json::json!({
            "library": self.library, "version": self.version,
            "demonstration": self.demonstration, "method": method_name(self.method),
            "frequency_hz": self.frequency_hz, "dof_names": self.dof_names,
            "created_unix_ms": self.created_unix_ms, "report": report,
        })
    }
}

/// The frequency analysis as JSON, the names of the proto's fields.
fn analysis_json(f: &v1::FrequencyAnalysis) -> serde_json::Value {
    serde_json::json!({
        "confidence": f.confidence,
        "summary": f.summary,
        "refinement": f.refinement,
        "dofs": f.dofs.iter().map(|d| serde_json::json!({
            "name": d.name, "role": d.role, "exclusion": d.exclusion, "score": d.score,
            "own_hz": d.own_hz, "drift": d.drift, "reason": d.reason,
        })).collect::<Vec<_>>(),
        "alternatives": f.alternatives.iter().map(|a| serde_json::json!({
            "hz": a.hz, "score": a.score, "ratio": a.ratio, "kind": a.kind,
            "label": a.label, "reason": a.reason,
        })).collect::<Vec<_>>(),
    })
}

/// A pattern's row, then its frequency analysis (summary, excluded and
/// detrended DOFs), per-DOF quality table and warnings.
fn print_pattern(json: bool, prefix: &str, p: &v1::PatternInfo) {
    print_one(json, prefix, p);
    if let (false, Some(r)) = (json, &p.report) {
        if let Some(f) = &r.frequency_analysis {
            for line in frequency_lines(
                &f.summary,
                f.dofs.iter().map(|d| DofPart {
                    name: &d.name,
                    role: &d.role,
                    exclusion: &d.exclusion,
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
}

async fn client(ctx: &Ctx) -> Result<PatternServiceClient<Service>> {
    Ok(PatternServiceClient::new(ctx.service().await?)
        .max_decoding_message_size(MAX_MESSAGE)
        .max_encoding_message_size(MAX_MESSAGE))
}

/// Runs a `pattern` verb.
pub(crate) async fn run(ctx: &Ctx, cmd: &PatternCmd) -> Result<()> {
    match cmd {
        PatternCmd::Fit(a) => fit(ctx, a).await,
        PatternCmd::List { library } => list(ctx, library).await,
        PatternCmd::Show { pattern } => {
            let req = v1::GetPatternRequest {
                pattern: Some(parse_ref(pattern)?),
            };
            let got = ctx.call(client(ctx).await?.get_pattern(req)).await?;
            let info = got.pattern.context("server sent no metadata")?;
            print_pattern(ctx.json, "", &info);
            Ok(())
        }
        PatternCmd::Rm { pattern, all } => {
            let req = v1::DeletePatternRequest {
                pattern: Some(parse_ref(pattern)?),
                all_versions: *all,
            };
            let n = ctx
                .call(client(ctx).await?.delete_pattern(req))
                .await?
                .deleted;
            if ctx.json {
                out!("{}", serde_json::json!({ "deleted": n }));
            } else {
                out!("deleted {n} version(s)");
            }
            Ok(())
        }
        PatternCmd::Export { pattern, output } => {
            let req = v1::ExportPatternRequest {
                pattern: Some(parse_ref(pattern)?),
            };
            let json = ctx
                .call(client(ctx).await?.export_pattern(req))
                .await?
                .pattern_json;
            write_new(output, &json)?;
            if !ctx.json {
                out!("written to {}", output.display());
            }
            Ok(())
        }
        PatternCmd::Import { file, name } => {
            let json = std::fs::read_to_string(file)
                .with_context(|| format!("{}: cannot read", file.display()))?;
            let req = v1::ImportPatternRequest {
                library: name.clone(),
                pattern_json: json,
            };
            let p = ctx
                .call(client(ctx).await?.import_pattern(req))
                .await?
                .pattern
                .context("server sent no metadata")?;
            print_one(ctx.json, "imported ", &p);
            Ok(())
        }
    }
}

fn fit_request(a: &FitArgs) -> v1::FitPatternRequest {
    let method = match a.method {
        MethodArg::Batch => v1::FitMethod::Batch,
        MethodArg::Lwr => v1::FitMethod::Lwr,
        MethodArg::Rls => v1::FitMethod::Rls,
    };
    v1::FitPatternRequest {
        demonstration: a.demo.clone(),
        library: a.name.clone(),
        parameters: Some(v1::FitParameters {
            method: method as i32,
            frequency_hz: a.frequency,
            kernels: a.kernels,
            width: a.width,
            mu: a.mu,
            beta: a.beta,
            e0: a.e0,
            midpoint: a.midpoint.clone(),
            lambda: a.lambda,
            smoothing_s: a.smoothing,
            frequency_from: a.frequency_from.clone(),
        }),
    }
}

async fn fit(ctx: &Ctx, a: &FitArgs) -> Result<()> {
    use v1::fit_pattern_response::Event;
    let mut c = client(ctx).await?;
    let mut s = ctx.call(c.fit_pattern(fit_request(a))).await?;
    let bar = if ctx.json {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(100)
    };
    bar.set_style(
        ProgressStyle::with_template("{msg:>12} {bar:40} {pos}%")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    while let Some(m) = s.next().await {
        let m = m.map_err(|e| {
            bar.abandon();
            ctx.status(e)
        })?;
        match m.event {
            Some(Event::Progress(p)) => {
                bar.set_message(p.stage);
                bar.set_position((clean(p.fraction) * 100.0) as u64);
            }
            Some(Event::Pattern(p)) => {
                bar.finish_and_clear();
                print_pattern(ctx.json, "", &p);
                return Ok(());
            }
            None => {}
        }
    }
    bar.abandon();
    bail!("the server ended the fit of `{}` without a result", a.demo);
}

async fn list(ctx: &Ctx, library: &str) -> Result<()> {
    let c = client(ctx).await?;
    let all = all_pages(|page_token, page_size| {
        let mut c = c.clone();
        let req = v1::ListPatternsRequest {
            page_size,
            page_token,
            library: library.to_owned(),
        };
        async move {
            let page = ctx.call(c.list_patterns(req)).await?;
            Ok((page.patterns, page.next_page_token))
        }
    })
    .await?;
    print_list(ctx.json, &all);
    Ok(())
}
