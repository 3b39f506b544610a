//! Online backups: a consistent copy of the database made while the
//! daemon serves (`VACUUM INTO` a temporary file beside the database),
//! opened and unlinked at once, so nothing is left behind whatever happens
//! to the stream (or the daemon) afterwards; the caller streams the open
//! file. SQLite only: a PostgreSQL database is backed up with `pg_dump`.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use crate::error::{ServiceError, ServiceResult};
use crate::storage::{Database, NO_PG_BACKUP, Storage, StorageError};

/// A finished copy, open and already unlinked.
#[derive(Debug)]
pub struct Snapshot {
    /// The copy (no name on disk any more).
    pub file: tokio::fs::File,
    /// Its size, bytes.
    pub size_bytes: u64,
    /// Newest schema migration in it.
    pub schema_version: i64,
}

/// Distinguishes the temporary files of concurrent backups.
static NEXT: AtomicU64 = AtomicU64::new(0);

/// Where the copy of `database` is made: a hidden file in its directory
/// (same filesystem and free space as the database; writable under the
/// systemd unit's `StateDirectory`).
fn temp_path(database: &Path) -> PathBuf {
    let dir = match database.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let name = database
        .file_name()
        .map_or_else(|| "motiond.db".into(), |n| n.to_string_lossy().into_owned());
    dir.join(format!(
        ".{name}.backup-{}-{}.tmp",
        std::process::id(),
        NEXT.fetch_add(1, Ordering::Relaxed)
    ))
}

/// Copies the database at `database` (served by `storage`) and returns
/// the open copy. A PostgreSQL database is refused
/// ([`crate::storage::StorageError::Unsupported`]: FAILED_PRECONDITION,
/// saying to use `pg_dump`).
pub async fn snapshot(storage: &Storage, database: &Database) -> ServiceResult<Snapshot> {
    let Some(database) = database.sqlite_path() else {
        return Err(StorageError::Unsupported(NO_PG_BACKUP).into());
    };
    let path = temp_path(database);
    let io = |what: &str, e: std::io::Error| {
        ServiceError::Internal(format!("backup {what} {}: {e}", path.display()))
    };
    let schema_version = storage.schema_version().await?;
    if let Err(e) = storage.vacuum_into(&path).await {
        let _ = tokio::fs::remove_file(&path).await;
        return Err(e.into());
    }
    let opened = tokio::fs::File::open(&path).await;
    // Unlinked at once: the open file keeps its data until it is dropped.
    let removed = tokio::fs::remove_file(&path).await;
    let file = opened.map_err(|e| io("open", e))?;
    removed.map_err(|e| io("remove", e))?;
    let size_bytes = file.metadata().await.map_err(|e| io("stat", e))?.len();
    Ok(Snapshot {
        file,
        size_bytes,
        schema_version,
    })
}
