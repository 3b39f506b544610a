//! SQLite storage (sqlx). All SQL of the daemon lives in this module; it
//! takes and returns domain types, never rows.
//!
//! Samples are stored compactly: one little-endian `f64` blob per column
//! (time, then each DOF). Every write is a single transaction, so a failed
//! or interrupted upload, fit or delete leaves nothing behind.

use std::path::Path;
use std::str::FromStr;
use std::time::{SystemTime, UNIX_EPOCH};

use sqlx::SqlitePool;
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};
use thiserror::Error;

/// Storage failures.
#[derive(Debug, Error)]
pub enum StorageError {
    /// The database reported an error.
    #[error("database error: {0}")]
    Database(#[from] sqlx::Error),
    /// A migration failed at start.
    #[error("migration failed: {0}")]
    Migrate(#[from] sqlx::migrate::MigrateError),
    /// A stored row cannot be decoded (corruption or a foreign writer).
    #[error("corrupt row: {0}")]
    Corrupt(String),
}

type Result<T> = std::result::Result<T, StorageError>;

mod access;
mod demos;
mod patterns;
mod robots;
mod sessions;

pub use access::{AuditRecord, NewToken, TokenRecord};
pub use demos::DemoInfo;
pub use patterns::PatternRecord;
pub use robots::{RobotBackend, RobotRecord, StoredJoint};
pub use sessions::{EventRecord, NewSessionRow, SessionRow};

/// The daemon's database.
#[derive(Debug, Clone)]
pub struct Storage {
    pool: SqlitePool,
}

pub(crate) fn now_ms() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as i64)
}

pub(crate) fn encode(v: &[f64]) -> Vec<u8> {
    let mut out = Vec::with_capacity(v.len() * 8);
    for x in v {
        out.extend_from_slice(&x.to_le_bytes());
    }
    out
}

pub(crate) fn decode(b: &[u8]) -> Result<Vec<f64>> {
    if !b.len().is_multiple_of(8) {
        return Err(StorageError::Corrupt(format!(
            "sample blob of {} bytes",
            b.len()
        )));
    }
    Ok(b.chunks_exact(8)
        .map(|c| f64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]))
        .collect())
}

pub(crate) fn json_list(s: &str) -> Result<Vec<String>> {
    serde_json::from_str(s).map_err(|e| StorageError::Corrupt(format!("list column: {e}")))
}

pub(crate) fn to_json(v: &[String]) -> String {
    serde_json::to_string(v).unwrap_or_else(|_| "[]".into())
}

impl Storage {
    /// Opens (creating if missing) the database at `path`, in WAL mode, and
    /// applies the migrations.
    pub async fn open(path: &Path) -> Result<Self> {
        let options = SqliteConnectOptions::from_str("sqlite://")?
            .filename(path)
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            .synchronous(SqliteSynchronous::Normal)
            .foreign_keys(true)
            .busy_timeout(std::time::Duration::from_secs(10));
        let pool = SqlitePoolOptions::new()
            .max_connections(4)
            .connect_with(options)
            .await?;
        sqlx::migrate!("../migrations").run(&pool).await?;
        Ok(Self { pool })
    }

    /// Closes every connection (checkpoints the WAL).
    pub async fn close(&self) {
        self.pool.close().await;
    }

    /// The connection pool (for the storage submodules).
    pub(crate) fn pool(&self) -> &SqlitePool {
        &self.pool
    }
}

/// Milliseconds since the Unix epoch, now.
pub fn unix_ms() -> i64 {
    now_ms()
}
