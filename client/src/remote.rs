//! Verbs that talk to `motiond` over gRPC: `demo`, `pattern`, `health`.

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use motion_proto::v1;
use motion_proto::v1::demonstration_service_client::DemonstrationServiceClient;
use motion_proto::v1::pattern_service_client::PatternServiceClient;
use tokio_stream::StreamExt;
use tonic::transport::Channel;

use crate::csv::read_demo;
use crate::offline::{MethodArg, print_quality, write_new};

/// Largest message the CLI sends or accepts, bytes.
const MAX_MESSAGE: usize = 64 * 1024 * 1024;
/// Samples per upload chunk (well under the default 16 MiB message limit
/// even for 256 DOFs).
const UPLOAD_CHUNK_VALUES: usize = 500_000;

/// Connection options shared by the remote verbs.
#[derive(Debug, Clone, Args)]
pub(crate) struct Remote {
    /// Server URL.
    #[arg(
        long,
        global = true,
        env = "MOTION_SERVER",
        default_value = "http://127.0.0.1:50051"
    )]
    pub(crate) server: String,
    /// Print machine-readable JSON instead of tables.
    #[arg(long, global = true)]
    pub(crate) json: bool,
}

impl Remote {
    pub(crate) async fn channel(&self) -> Result<Channel> {
        Channel::from_shared(self.server.clone())
            .with_context(|| format!("--server `{}` is not a URL", self.server))?
            .connect_timeout(Duration::from_secs(5))
            .connect()
            .await
            .with_context(|| format!("cannot reach motiond at {} (is it running?)", self.server))
    }
    async fn demos(&self) -> Result<DemonstrationServiceClient<Channel>> {
        Ok(DemonstrationServiceClient::new(self.channel().await?)
            .max_decoding_message_size(MAX_MESSAGE)
            .max_encoding_message_size(MAX_MESSAGE))
    }
    async fn patterns(&self) -> Result<PatternServiceClient<Channel>> {
        Ok(PatternServiceClient::new(self.channel().await?)
            .max_decoding_message_size(MAX_MESSAGE)
            .max_encoding_message_size(MAX_MESSAGE))
    }
}

/// One line from a gRPC status: `CODE: message`.
pub(crate) fn status(e: tonic::Status) -> anyhow::Error {
    anyhow::anyhow!("{:?}: {}", e.code(), e.message())
}

/// `motionctl demo ...`.
#[derive(Debug, Subcommand)]
pub(crate) enum DemoCmd {
    /// Upload a demonstration CSV (`t,<dof>,...`).
    Upload {
        /// The CSV file.
        file: PathBuf,
        /// Name to store it under.
        #[arg(long)]
        name: String,
        /// Tags (repeatable).
        #[arg(long = "tag")]
        tags: Vec<String>,
        /// Unit of every DOF.
        #[arg(long, default_value = "rad")]
        unit: String,
        /// Source notes.
        #[arg(long, default_value = "")]
        source: String,
    },
    /// List demonstrations.
    List {
        /// Only names starting with this.
        #[arg(long, default_value = "")]
        prefix: String,
        /// Only with this tag.
        #[arg(long, default_value = "")]
        tag: String,
    },
    /// Show one demonstration's metadata.
    Show {
        /// Name.
        name: String,
    },
    /// Delete a demonstration.
    Rm {
        /// Name.
        name: String,
    },
    /// Download a demonstration as CSV.
    Download {
        /// Name.
        name: String,
        /// Output CSV.
        #[arg(short, long)]
        output: PathBuf,
    },
}

fn demo_row(d: &v1::DemonstrationInfo) -> String {
    format!(
        "{:<24} {:>4} DOF {:>9} samples {:>9.2} s  [{}]",
        d.name,
        d.dof_names.len(),
        d.samples,
        d.duration_s,
        d.tags.join(",")
    )
}

fn demo_json(d: &v1::DemonstrationInfo) -> serde_json::Value {
    serde_json::json!({
        "name": d.name, "dof_names": d.dof_names, "units": d.units, "tags": d.tags,
        "source": d.source, "samples": d.samples, "duration_s": d.duration_s,
        "created_unix_ms": d.created_unix_ms,
    })
}

pub(crate) async fn cmd_demo(r: &Remote, cmd: &DemoCmd) -> Result<()> {
    use v1::upload_demonstration_request::Part;
    match cmd {
        DemoCmd::Upload {
            file,
            name,
            tags,
            unit,
            source,
        } => {
            let demo = read_demo(file)?;
            let n = demo.dof_names().len();
            let total = demo.len();
            let per_chunk = (UPLOAD_CHUNK_VALUES / n.max(1)).max(1);
            let mut msgs = vec![v1::UploadDemonstrationRequest {
                part: Some(Part::Header(v1::DemonstrationHeader {
                    name: name.clone(),
                    dof_names: demo.dof_names().to_vec(),
                    units: vec![unit.clone(); n],
                    tags: tags.clone(),
                    source: source.clone(),
                })),
            }];
            let mut start = 0;
            while start < total {
                let end = (start + per_chunk).min(total);
                let mut values = Vec::with_capacity((end - start) * n);
                for i in start..end {
                    values.extend(demo.columns().iter().map(|c| c[i]));
                }
                msgs.push(v1::UploadDemonstrationRequest {
                    part: Some(Part::Chunk(v1::SampleChunk {
                        times: demo.times()[start..end].to_vec(),
                        values,
                    })),
                });
                start = end;
            }
            msgs.push(v1::UploadDemonstrationRequest {
                part: Some(Part::Complete(v1::UploadComplete {
                    total_samples: total as u64,
                })),
            });
            let bar = if r.json {
                ProgressBar::hidden()
            } else {
                ProgressBar::new(total as u64)
            };
            bar.set_style(
                ProgressStyle::with_template("uploading {bar:40} {pos}/{len} samples ({eta})")
                    .unwrap_or_else(|_| ProgressStyle::default_bar()),
            );
            let counter = bar.clone();
            let stream = tokio_stream::iter(msgs).map(move |m| {
                if let Some(Part::Chunk(c)) = &m.part {
                    counter.inc(c.times.len() as u64);
                }
                m
            });
            let info = r
                .demos()
                .await?
                .upload_demonstration(stream)
                .await
                .map_err(status)?
                .into_inner();
            bar.finish_and_clear();
            let info = info.demonstration.context("server sent no metadata")?;
            if r.json {
                out!("{}", demo_json(&info));
            } else {
                out!("stored {}", demo_row(&info));
            }
        }
        DemoCmd::List { prefix, tag } => {
            let mut c = r.demos().await?;
            let mut all = Vec::new();
            let mut token = String::new();
            loop {
                let page = c
                    .list_demonstrations(v1::ListDemonstrationsRequest {
                        page_size: 500,
                        page_token: token,
                        name_prefix: prefix.clone(),
                        tag: tag.clone(),
                    })
                    .await
                    .map_err(status)?
                    .into_inner();
                all.extend(page.demonstrations);
                if page.next_page_token.is_empty() {
                    break;
                }
                token = page.next_page_token;
            }
            if r.json {
                out!(
                    "{}",
                    serde_json::Value::Array(all.iter().map(demo_json).collect())
                );
            } else {
                for d in &all {
                    out!("{}", demo_row(d));
                }
            }
        }
        DemoCmd::Show { name } => {
            let info = get_demo(r, name, false, None).await?;
            if r.json {
                out!("{}", demo_json(&info));
            } else {
                out!("{}", demo_row(&info));
                out!(
                    "DOFs: {}",
                    info.dof_names
                        .iter()
                        .zip(&info.units)
                        .map(|(d, u)| format!("{d} [{u}]"))
                        .collect::<Vec<_>>()
                        .join(", ")
                );
                if !info.source.is_empty() {
                    out!("source: {}", info.source);
                }
            }
        }
        DemoCmd::Rm { name } => {
            r.demos()
                .await?
                .delete_demonstration(v1::DeleteDemonstrationRequest { name: name.clone() })
                .await
                .map_err(status)?;
            if !r.json {
                out!("deleted {name}");
            }
        }
        DemoCmd::Download { name, output } => {
            get_demo(r, name, true, Some(output)).await?;
            if !r.json {
                out!("written to {}", output.display());
            }
        }
    }
    Ok(())
}

async fn get_demo(
    r: &Remote,
    name: &str,
    samples: bool,
    output: Option<&Path>,
) -> Result<v1::DemonstrationInfo> {
    use std::fmt::Write as _;
    use v1::get_demonstration_response::Part;
    let mut s = r
        .demos()
        .await?
        .get_demonstration(v1::GetDemonstrationRequest {
            name: name.into(),
            include_samples: samples,
            chunk_samples: 0,
        })
        .await
        .map_err(status)?
        .into_inner();
    let mut info = None;
    let mut csv = String::new();
    while let Some(m) = s.next().await {
        match m.map_err(status)?.part {
            Some(Part::Info(i)) => {
                csv.push_str("t,");
                csv.push_str(&i.dof_names.join(","));
                csv.push('\n');
                info = Some(i);
            }
            Some(Part::Chunk(c)) => {
                let n = info.as_ref().map_or(1, |i| i.dof_names.len()).max(1);
                for (t, row) in c.times.iter().zip(c.values.chunks(n)) {
                    let _ = write!(csv, "{t}");
                    for v in row {
                        let _ = write!(csv, ",{v}");
                    }
                    csv.push('\n');
                }
            }
            None => {}
        }
    }
    let info = info.context("server sent no metadata")?;
    if let Some(path) = output {
        write_new(path, &csv)?;
    }
    Ok(info)
}

/// `motionctl pattern ...`.
#[derive(Debug, Subcommand)]
pub(crate) enum PatternCmd {
    /// Fit a stored demonstration into a new version of a library entry.
    Fit(RemoteFitArgs),
    /// List pattern versions.
    List {
        /// Only this library entry.
        #[arg(long, default_value = "")]
        library: String,
    },
    /// Show a pattern (`NAME` = latest, `NAME@V` = version V) and its report.
    Show {
        /// `NAME` or `NAME@VERSION`.
        pattern: String,
    },
    /// Delete a version (`NAME@V`), the latest (`NAME`) or all (`--all`).
    Rm {
        /// `NAME` or `NAME@VERSION`.
        pattern: String,
        /// Every version of the entry.
        #[arg(long)]
        all: bool,
    },
    /// Write a pattern's JSON (the offline `fit` format) to a file.
    Export {
        /// `NAME` or `NAME@VERSION`.
        pattern: String,
        /// Output JSON.
        #[arg(short, long)]
        output: PathBuf,
    },
    /// Store a JSON pattern file as the next version of a library entry.
    Import {
        /// Pattern JSON.
        file: PathBuf,
        /// Library entry.
        #[arg(long)]
        name: String,
    },
}

/// `motionctl pattern fit`.
#[derive(Debug, Args)]
pub(crate) struct RemoteFitArgs {
    /// Stored demonstration name.
    pub(crate) demo: String,
    /// Library entry to add the version to.
    #[arg(long)]
    pub(crate) name: String,
    /// Learning method.
    #[arg(long, value_enum, default_value = "batch")]
    pub(crate) method: MethodArg,
    /// Base frequency, Hz (extracted when omitted).
    #[arg(long)]
    pub(crate) frequency: Option<f64>,
    /// Number of kernels N.
    #[arg(long)]
    pub(crate) kernels: Option<u32>,
    /// Kernel width h (1/rad²).
    #[arg(long)]
    pub(crate) width: Option<f64>,
    /// Oscillator convergence rate μ.
    #[arg(long)]
    pub(crate) mu: Option<f64>,
    /// Transformation gain β (1/s).
    #[arg(long)]
    pub(crate) beta: Option<f64>,
    /// Oscillator energy E0.
    #[arg(long)]
    pub(crate) e0: Option<f64>,
    /// Baseline y_m: one value or one per DOF.
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    pub(crate) midpoint: Vec<f64>,
    /// RLS forgetting factor λ.
    #[arg(long)]
    pub(crate) lambda: Option<f64>,
    /// Gaussian smoothing, seconds.
    #[arg(long)]
    pub(crate) smoothing: Option<f64>,
}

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

fn pattern_row(p: &v1::PatternInfo) -> String {
    format!(
        "{:<24} v{:<4} {:<6} {:>9.5} Hz {:>4} DOF  from {}",
        p.library,
        p.version,
        method_name(p.method),
        p.frequency_hz,
        p.dof_names.len(),
        if p.demonstration.is_empty() {
            "(import)"
        } else {
            &p.demonstration
        }
    )
}

fn pattern_json(p: &v1::PatternInfo) -> serde_json::Value {
    let report = p.report.as_ref().map(|r| {
        serde_json::json!({
            "frequency_hz": r.frequency_hz, "frequency_extracted": r.frequency_extracted,
            "periods": r.periods, "samples": r.samples, "warnings": r.warnings,
            "dofs": r.dofs.iter().map(|d| serde_json::json!({
                "name": d.name, "forcing_nrmse": d.forcing_nrmse, "trajectory_nrmse": d.trajectory_nrmse,
            })).collect::<Vec<_>>(),
        })
    });
    serde_json::json!({
        "library": p.library, "version": p.version, "demonstration": p.demonstration,
        "method": method_name(p.method), "frequency_hz": p.frequency_hz, "dof_names": p.dof_names,
        "created_unix_ms": p.created_unix_ms, "report": report,
    })
}

fn print_pattern(p: &v1::PatternInfo) {
    out!("{}", pattern_row(p));
    if let Some(r) = &p.report {
        print_quality(
            r.dofs
                .iter()
                .map(|d| (d.name.as_str(), d.forcing_nrmse, d.trajectory_nrmse)),
            &r.warnings,
        );
    }
}

pub(crate) async fn cmd_pattern(r: &Remote, cmd: &PatternCmd) -> Result<()> {
    match cmd {
        PatternCmd::Fit(a) => {
            let method = match a.method {
                MethodArg::Batch => v1::FitMethod::Batch,
                MethodArg::Lwr => v1::FitMethod::Lwr,
                MethodArg::Rls => v1::FitMethod::Rls,
            };
            let req = v1::FitPatternRequest {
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
                }),
            };
            let mut s = r
                .patterns()
                .await?
                .fit_pattern(req)
                .await
                .map_err(status)?
                .into_inner();
            let bar = if r.json {
                ProgressBar::hidden()
            } else {
                ProgressBar::new(100)
            };
            bar.set_style(
                ProgressStyle::with_template("{msg:>12} {bar:40} {pos}%")
                    .unwrap_or_else(|_| ProgressStyle::default_bar()),
            );
            while let Some(m) = s.next().await {
                match m
                    .map_err(|e| {
                        bar.abandon();
                        status(e)
                    })?
                    .event
                {
                    Some(v1::fit_pattern_response::Event::Progress(p)) => {
                        bar.set_message(p.stage);
                        bar.set_position((p.fraction * 100.0) as u64);
                    }
                    Some(v1::fit_pattern_response::Event::Pattern(p)) => {
                        bar.finish_and_clear();
                        if r.json {
                            out!("{}", pattern_json(&p));
                        } else {
                            print_pattern(&p);
                        }
                        return Ok(());
                    }
                    None => {}
                }
            }
            bail!("the server ended the fit without a result");
        }
        PatternCmd::List { library } => {
            let mut c = r.patterns().await?;
            let mut all = Vec::new();
            let mut token = String::new();
            loop {
                let page = c
                    .list_patterns(v1::ListPatternsRequest {
                        page_size: 500,
                        page_token: token,
                        library: library.clone(),
                    })
                    .await
                    .map_err(status)?
                    .into_inner();
                all.extend(page.patterns);
                if page.next_page_token.is_empty() {
                    break;
                }
                token = page.next_page_token;
            }
            if r.json {
                out!(
                    "{}",
                    serde_json::Value::Array(all.iter().map(pattern_json).collect())
                );
            } else {
                for p in &all {
                    out!("{}", pattern_row(p));
                }
            }
        }
        PatternCmd::Show { pattern } => {
            let got = r
                .patterns()
                .await?
                .get_pattern(v1::GetPatternRequest {
                    pattern: Some(parse_ref(pattern)?),
                })
                .await
                .map_err(status)?
                .into_inner();
            let info = got.pattern.context("server sent no metadata")?;
            if r.json {
                out!("{}", pattern_json(&info));
            } else {
                print_pattern(&info);
            }
        }
        PatternCmd::Rm { pattern, all } => {
            let n = r
                .patterns()
                .await?
                .delete_pattern(v1::DeletePatternRequest {
                    pattern: Some(parse_ref(pattern)?),
                    all_versions: *all,
                })
                .await
                .map_err(status)?
                .into_inner()
                .deleted;
            if !r.json {
                out!("deleted {n} version(s)");
            }
        }
        PatternCmd::Export { pattern, output } => {
            let json = r
                .patterns()
                .await?
                .export_pattern(v1::ExportPatternRequest {
                    pattern: Some(parse_ref(pattern)?),
                })
                .await
                .map_err(status)?
                .into_inner()
                .pattern_json;
            write_new(output, &json)?;
            if !r.json {
                out!("written to {}", output.display());
            }
        }
        PatternCmd::Import { file, name } => {
            let json = std::fs::read_to_string(file)
                .with_context(|| format!("{}: cannot read", file.display()))?;
            let p = r
                .patterns()
                .await?
                .import_pattern(v1::ImportPatternRequest {
                    library: name.clone(),
                    pattern_json: json,
                })
                .await
                .map_err(status)?
                .into_inner()
                .pattern
                .context("server sent no metadata")?;
            if r.json {
                out!("{}", pattern_json(&p));
            } else {
                out!("imported {}", pattern_row(&p));
            }
        }
    }
    Ok(())
}

pub(crate) async fn cmd_health(r: &Remote) -> Result<()> {
    let mut h = tonic_health::pb::health_client::HealthClient::new(r.channel().await?);
    let resp = h
        .check(tonic_health::pb::HealthCheckRequest {
            service: String::new(),
        })
        .await
        .map_err(status)?
        .into_inner();
    let serving =
        resp.status == tonic_health::pb::health_check_response::ServingStatus::Serving as i32;
    if r.json {
        out!(
            "{}",
            serde_json::json!({ "server": r.server, "serving": serving })
        );
    } else {
        out!(
            "{}: {}",
            r.server,
            if serving { "SERVING" } else { "NOT SERVING" }
        );
    }
    if !serving {
        bail!("the server is not serving");
    }
    Ok(())
}
