//! `motionctl demo ...`: demonstrations stored on the daemon (upload in
//! chunks with a progress bar, list, show, download as CSV, delete).

use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use motion_cli::connect::Service;
use motion_proto::v1;
use motion_proto::v1::demonstration_service_client::DemonstrationServiceClient;
use tokio_stream::StreamExt;

use super::{Ctx, MAX_MESSAGE, all_pages};
use crate::csv::read_demo;
use crate::offline::write_new;
use crate::output::{View, print_list, print_one};

/// Values (samples × DOFs) per upload chunk: 500,000 doubles, 4 MB, well
/// under the daemon's default 16 MiB message limit even for 256 DOFs.
const UPLOAD_CHUNK_VALUES: usize = 500_000;

/// `motionctl demo ...`.
#[derive(Debug, Subcommand)]
pub(crate) enum DemoCmd {
    /// Upload a demonstration CSV (header `t,<dof>,...`, time in seconds).
    Upload(UploadArgs),
    /// List the stored demonstrations, by name.
    List(ListArgs),
    /// Show one demonstration's metadata: DOFs, units, samples, duration.
    Show {
        /// The demonstration's name.
        name: String,
    },
    /// Delete a demonstration (patterns fitted from it stay).
    Rm {
        /// The demonstration's name.
        name: String,
    },
    /// Download a demonstration as CSV (the upload format).
    Download {
        /// The demonstration's name.
        name: String,
        /// The CSV file to write.
        #[arg(short, long, value_name = "FILE")]
        output: PathBuf,
    },
}

/// `motionctl demo upload`.
#[derive(Debug, Args)]
pub(crate) struct UploadArgs {
    /// The CSV file: header `t,<dof1>,<dof2>,...`, one row per sample.
    file: PathBuf,
    /// The name to store it under (unique).
    #[arg(long)]
    name: String,
    /// A tag to find it by (repeatable).
    #[arg(long = "tag", value_name = "TAG")]
    tags: Vec<String>,
    /// The unit of every DOF, as metadata (e.g. rad, m).
    #[arg(long, default_value = "rad")]
    unit: String,
    /// Free-text notes on where the recording comes from.
    #[arg(long, default_value = "")]
    source: String,
}

/// `motionctl demo list`.
#[derive(Debug, Args)]
pub(crate) struct ListArgs {
    /// Only names starting with this (default: all).
    #[arg(long, default_value = "")]
    prefix: String,
    /// Only demonstrations with this tag (default: any).
    #[arg(long, default_value = "")]
    tag: String,
}

impl View for v1::DemonstrationInfo {
    fn row(&self) -> String {
        format!(
            "{:<24} {:>4} DOF {:>9} samples {:>9.2} s  [{}]",
            self.name,
            self.dof_names.len(),
            self.samples,
            self.duration_s,
            self.tags.join(",")
        )
    }
    fn json(&self) -> serde_json::Value {
        serde_json::json!({
            "name": self.name, "dof_names": self.dof_names, "units": self.units,
            "tags": self.tags, "source": self.source, "samples": self.samples,
            "duration_s": self.duration_s, "created_unix_ms": self.created_unix_ms,
        })
    }
}

async fn client(ctx: &Ctx) -> Result<DemonstrationServiceClient<Service>> {
    Ok(DemonstrationServiceClient::new(ctx.service().await?)
        .max_decoding_message_size(MAX_MESSAGE)
        .max_encoding_message_size(MAX_MESSAGE))
}

/// Runs a `demo` verb.
pub(crate) async fn run(ctx: &Ctx, cmd: &DemoCmd) -> Result<()> {
    match cmd {
        DemoCmd::Upload(a) => upload(ctx, a).await,
        DemoCmd::List(a) => list(ctx, a).await,
        DemoCmd::Show { name } => show(ctx, name).await,
        DemoCmd::Rm { name } => {
            ctx.call(
                client(ctx)
                    .await?
                    .delete_demonstration(v1::DeleteDemonstrationRequest { name: name.clone() }),
            )
            .await?;
            if !ctx.json {
                out!("deleted {name}");
            }
            Ok(())
        }
        DemoCmd::Download { name, output } => {
            let (_, csv) = fetch(ctx, name, true).await?;
            write_new(output, &csv)?;
            if !ctx.json {
                out!("written to {}", output.display());
            }
            Ok(())
        }
    }
}

/// The upload stream: a header, chunks of samples, a completion.
fn upload_messages(a: &UploadArgs) -> Result<Vec<v1::UploadDemonstrationRequest>> {
    use v1::upload_demonstration_request::Part;
    let demo = read_demo(&a.file)?;
    let n = demo.dof_names().len();
    let total = demo.len();
    let per_chunk = (UPLOAD_CHUNK_VALUES / n.max(1)).max(1);
    let mut msgs = vec![v1::UploadDemonstrationRequest {
        part: Some(Part::Header(v1::DemonstrationHeader {
            name: a.name.clone(),
            dof_names: demo.dof_names().to_vec(),
            units: vec![a.unit.clone(); n],
            tags: a.tags.clone(),
            source: a.source.clone(),
        })),
    }];
    for start in (0..total).step_by(per_chunk) {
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
    }
    msgs.push(v1::UploadDemonstrationRequest {
        part: Some(Part::Complete(v1::UploadComplete {
            total_samples: total as u64,
        })),
    });
    Ok(msgs)
}

async fn upload(ctx: &Ctx, a: &UploadArgs) -> Result<()> {
    use v1::upload_demonstration_request::Part;
    let msgs = upload_messages(a)?;
    let total: u64 = msgs
        .iter()
        .map(|m| match &m.part {
            Some(Part::Chunk(c)) => c.times.len() as u64,
            _ => 0,
        })
        .sum();
    let bar = if ctx.json {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(total)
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
    let mut c = client(ctx).await?;
    let answer = ctx.call(c.upload_demonstration(stream)).await;
    bar.finish_and_clear();
    let info = answer?.demonstration.context("server sent no metadata")?;
    print_one(ctx.json, "stored ", &info);
    Ok(())
}

async fn list(ctx: &Ctx, a: &ListArgs) -> Result<()> {
    let c = client(ctx).await?;
    let all = all_pages(|page_token, page_size| {
        let mut c = c.clone();
        let req = v1::ListDemonstrationsRequest {
            page_size,
            page_token,
            name_prefix: a.prefix.clone(),
            tag: a.tag.clone(),
        };
        async move {
            let page = ctx.call(c.list_demonstrations(req)).await?;
            Ok((page.demonstrations, page.next_page_token))
        }
    })
    .await?;
    print_list(ctx.json, &all);
    Ok(())
}

async fn show(ctx: &Ctx, name: &str) -> Result<()> {
    let (info, _) = fetch(ctx, name, false).await?;
    print_one(ctx.json, "", &info);
    if !ctx.json {
        let dofs: Vec<String> = info
            .dof_names
            .iter()
            .zip(&info.units)
            .map(|(d, u)| format!("{d} [{u}]"))
            .collect();
        out!("DOFs: {}", dofs.join(", "));
        if !info.source.is_empty() {
            out!("source: {}", info.source);
        }
    }
    Ok(())
}

/// A demonstration's metadata and, with `samples`, its CSV text.
async fn fetch(ctx: &Ctx, name: &str, samples: bool) -> Result<(v1::DemonstrationInfo, String)> {
    use v1::get_demonstration_response::Part;
    let mut c = client(ctx).await?;
    let mut s = ctx
        .call(c.get_demonstration(v1::GetDemonstrationRequest {
            name: name.into(),
            include_samples: samples,
            chunk_samples: 0,
        }))
        .await?;
    let mut info = None;
    let mut csv = String::new();
    while let Some(m) = s.next().await {
        match m.map_err(|e| ctx.status(e))?.part {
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
    Ok((info, csv))
}
