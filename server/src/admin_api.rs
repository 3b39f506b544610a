//! `motion.v1.AdminService` (admin only; the auth layer checks the role):
//! online backups of the database, streamed to the client.

use motion_proto::v1::{self, admin_service_server::AdminService};
use sha2::{Digest, Sha256};
use tokio::io::AsyncReadExt;
use tokio_stream::wrappers::ReceiverStream;
use tonic::{Request, Response, Status};

use crate::auth::caller;
use crate::error::ServiceError;
use crate::state::AppState;

/// Default chunk of a backup stream, bytes.
pub const DEFAULT_CHUNK: usize = 1 << 20;
/// Largest chunk a client may ask for, bytes (well under the default
/// 16 MiB message limit).
pub const MAX_CHUNK: usize = 4 << 20;

/// The admin service.
#[derive(Debug, Clone)]
pub struct AdminApi {
    state: AppState,
}

impl AdminApi {
    /// The service over `state`.
    pub fn new(state: AppState) -> Self {
        Self { state }
    }
}

type BackupStream = ReceiverStream<Result<v1::BackupResponse, Status>>;

fn part(p: v1::backup_response::Part) -> Result<v1::BackupResponse, Status> {
    Ok(v1::BackupResponse { part: Some(p) })
}

#[tonic::async_trait]
impl AdminService for AdminApi {
    type BackupStream = BackupStream;

    #[tracing::instrument(skip_all)]
    async fn backup(
        &self,
        request: Request<v1::BackupRequest>,
    ) -> Result<Response<BackupStream>, Status> {
        let caller = caller(&request)?;
        let chunk = match request.get_ref().chunk_bytes as usize {
            0 => DEFAULT_CHUNK,
            c if c <= MAX_CHUNK => c,
            c => {
                return Err(ServiceError::invalid(
                    "chunk_bytes",
                    format!("= {c}; at most {MAX_CHUNK}"),
                )
                .into());
            }
        };
        caller.note("database", "");
        let started = std::time::Instant::now();
        let mut snap =
            crate::backup::snapshot(&self.state.storage, &self.state.config.database).await?;
        tracing::info!(bytes = snap.size_bytes, schema = snap.schema_version, took_ms = started.elapsed().as_millis() as u64, by = %caller.identity, "backup copy made");
        let (tx, rx) = tokio::sync::mpsc::channel(4);
        tokio::spawn(async move {
            use v1::backup_response::Part;
            let info = v1::BackupInfo {
                size_bytes: snap.size_bytes,
                schema_version: snap.schema_version,
                created_unix_ms: crate::storage::unix_ms(),
            };
            if tx.send(part(Part::Info(info))).await.is_err() {
                return;
            }
            let mut hash = Sha256::new();
            let mut sent = 0u64;
            loop {
                let mut buf = vec![0u8; chunk];
                let mut filled = 0;
                // Fill the chunk (a read may return less).
                while filled < chunk {
                    match snap.file.read(&mut buf[filled..]).await {
                        Ok(0) => break,
                        Ok(n) => filled += n,
                        Err(e) => {
                            tracing::error!(error = %e, "backup: reading the copy failed");
                            let _ = tx.send(Err(Status::internal("backup read failed"))).await;
                            return;
                        }
                    }
                }
                if filled == 0 {
                    break;
                }
                buf.truncate(filled);
                hash.update(&buf);
                sent += filled as u64;
                // A failed send means the client left; the copy goes with
                // the file handle.
                if tx.send(part(Part::Chunk(buf))).await.is_err() {
                    return;
                }
            }
            let sha256 = hash
                .finalize()
                .iter()
                .map(|b| format!("{b:02x}"))
                .collect::<String>();
            let _ = tx
                .send(part(Part::Complete(v1::BackupComplete {
                    size_bytes: sent,
                    sha256,
                })))
                .await;
        });
        Ok(Response::new(ReceiverStream::new(rx)))
    }
}
