//! `motionctl admin ...`: operating the daemon (`AdminService`, admin
//! only). `backup FILE` receives an online copy of the daemon's SQLite
//! database and writes it atomically: into a temporary file beside FILE,
//! checked (size and SHA-256 from the daemon), synced, then renamed over
//! FILE, so FILE is either the old file or the whole new copy.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Subcommand;
use motion_proto::v1;
use motion_proto::v1::admin_service_client::AdminServiceClient;
use sha2::{Digest, Sha256};

use super::{Ctx, MAX_MESSAGE};

/// `motionctl admin ...`.
#[derive(Debug, Subcommand)]
pub(crate) enum AdminCmd {
    /// Copy the daemon's database to FILE while it keeps serving (a
    /// consistent snapshot; restore by starting motiond on it with
    /// --database). FILE is replaced atomically.
    Backup {
        /// Where to write the copy.
        file: PathBuf,
    },
}

/// Runs an `admin` verb.
pub(crate) async fn run(ctx: &Ctx, cmd: &AdminCmd) -> Result<()> {
    match cmd {
        AdminCmd::Backup { file } => backup(ctx, file).await,
    }
}

/// The temporary file beside `file` that becomes it.
fn partial(file: &Path) -> PathBuf {
    let name = file
        .file_name()
        .map_or_else(|| "backup".into(), |n| n.to_string_lossy().into_owned());
    file.with_file_name(format!(".{name}.partial-{}", std::process::id()))
}

async fn backup(ctx: &Ctx, file: &Path) -> Result<()> {
    use v1::backup_response::Part;
    let mut client = AdminServiceClient::new(ctx.service().await?)
        .max_decoding_message_size(MAX_MESSAGE)
        .max_encoding_message_size(MAX_MESSAGE);
    let mut stream = ctx
        .call(client.backup(v1::BackupRequest { chunk_bytes: 0 }))
        .await?;
    let tmp = partial(file);
    let mut out =
        std::fs::File::create(&tmp).with_context(|| format!("cannot create {}", tmp.display()))?;
    // Removed unless it became FILE.
    struct Cleanup<'a>(&'a Path, bool);
    impl Drop for Cleanup<'_> {
        fn drop(&mut self) {
            if !self.1 {
                let _ = std::fs::remove_file(self.0);
            }
        }
    }
    let mut cleanup = Cleanup(&tmp, false);
    let mut info = None;
    let mut hash = Sha256::new();
    let mut written = 0u64;
    let complete = loop {
        let msg = stream.message().await.map_err(|s| ctx.status(s))?;
        match msg.and_then(|m| m.part) {
            Some(Part::Info(i)) => info = Some(i),
            Some(Part::Chunk(bytes)) => {
                out.write_all(&bytes)
                    .with_context(|| format!("cannot write {}", tmp.display()))?;
                hash.update(&bytes);
                written += bytes.len() as u64;
            }
            Some(Part::Complete(c)) => break c,
            None => bail!("the backup stream ended before its completion; nothing was written"),
        }
    };
    let info = info.context("the backup stream sent no info")?;
    let sha256: String = hash.finalize().iter().map(|b| format!("{b:02x}")).collect();
    if written != complete.size_bytes || written != info.size_bytes || sha256 != complete.sha256 {
        bail!(
            "the backup does not check out ({written} bytes received, {} announced, {} sent; SHA-256 {sha256} vs {}); nothing was written",
            info.size_bytes,
            complete.size_bytes,
            complete.sha256
        );
    }
    out.sync_all()
        .with_context(|| format!("cannot sync {}", tmp.display()))?;
    drop(out);
    std::fs::rename(&tmp, file)
        .with_context(|| format!("cannot rename {} to {}", tmp.display(), file.display()))?;
    cleanup.1 = true;
    if ctx.json {
        out!(
            "{}",
            serde_json::json!({
                "file": file.display().to_string(),
                "size_bytes": written,
                "schema_version": info.schema_version,
                "created_unix_ms": info.created_unix_ms,
                "sha256": sha256,
            })
        );
    } else {
        out!(
            "backup of {} written to {}: {written} bytes, schema version {}, SHA-256 {sha256}",
            ctx.url(),
            file.display(),
            info.schema_version
        );
    }
    Ok(())
}
