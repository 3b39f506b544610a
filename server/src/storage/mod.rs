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
    /// The database has migrations applied that this binary does not know:
    /// a newer motiond wrote it. Running on it could misread or damage
    /// what the newer schema added, so the daemon refuses to start.
    #[error(
        "the database was written by a newer motiond: it has schema migration(s) {} that this motiond (schema version {known_latest}) does not know; run that newer motiond (or later) on it, or restore a backup made with this version",
        unknown.iter().map(|(v, d)| format!("{v} ({d})")).collect::<Vec<_>>().join(", ")
    )]
    NewerSchema {
        /// The unknown applied migrations: (version, description).
        unknown: Vec<(i64, String)>,
        /// The newest migration this binary has.
        known_latest: i64,
    },
    /// A stored row cannot be decoded (corruption or a foreign writer).
    #[error("corrupt row: {0}")]
    Corrupt(String),
    /// The database opens but cannot be written: another process holds
    /// its write lock (another `motiond` on the same file?) or the file or
    /// its directory is read-only.
    #[error("cannot write to it: {0}")]
    Unwritable(String),
}

impl StorageError {
    /// The write failed because the database reached its size limit
    /// (`--database-max-mb`) or the disk is full (SQLite's `SQLITE_FULL`,
    /// result code 13): the transaction was rolled back whole.
    pub fn is_full(&self) -> bool {
        const SQLITE_FULL: i32 = 13;
        match self {
            StorageError::Database(sqlx::Error::Database(e)) => e
                .code()
                .and_then(|c| c.parse::<i32>().ok())
                .is_some_and(|c| c & 0xff == SQLITE_FULL),
            _ => false,
        }
    }
}

type Result<T> = std::result::Result<T, StorageError>;

mod access;
mod demos;
mod patterns;
mod records;
mod robots;
mod sessions;

pub use access::{AuditRecord, NewToken, TokenRecord};
pub use demos::DemoInfo;
pub use patterns::PatternRecord;
pub use records::{RecordHeader, RecordInfo};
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
    /// applies the migrations; no size limit.
    pub async fn open(path: &Path) -> Result<Self> {
        Self::open_limited(path, None).await
    }

    /// [`Storage::open`] with the database's size capped at `max_bytes`
    /// (SQLite's `max_page_count` on every connection, rounded down to
    /// whole pages): a write past it fails as a full disk does
    /// ([`StorageError::is_full`]).
    pub async fn open_limited(path: &Path, max_bytes: Option<u64>) -> Result<Self> {
        let options = SqliteConnectOptions::from_str("sqlite://")?
            .filename(path)
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            .synchronous(SqliteSynchronous::Normal)
            .foreign_keys(true)
            .busy_timeout(std::time::Duration::from_secs(10));
        let pool = SqlitePoolOptions::new()
            .max_connections(4)
            .after_connect(move |conn, _| {
                Box::pin(async move {
                    if let Some(max) = max_bytes {
                        let page: i64 = sqlx::query_scalar("PRAGMA page_size")
                            .fetch_one(&mut *conn)
                            .await?;
                        let pages = (max / page.max(512) as u64).max(1);
                        // An integer we computed: nothing to inject.
                        let sql = format!("PRAGMA max_page_count = {pages}");
                        sqlx::query(sqlx::AssertSqlSafe(sql))
                            .execute(&mut *conn)
                            .await?;
                    }
                    Ok(())
                })
            })
            .connect_with(options)
            .await?;
        let migrator = sqlx::migrate!("../migrations");
        if let Err(e) = refuse_newer_schema(&pool, &migrator).await {
            pool.close().await;
            return Err(e);
        }
        migrator.run(&pool).await?;
        Ok(Self { pool })
    }

    /// Closes every connection (checkpoints the WAL).
    pub async fn close(&self) {
        self.pool.close().await;
    }

    /// Writes a consistent copy of the whole database to `path` (which
    /// must not exist) with `VACUUM INTO`, while other connections keep
    /// reading and writing: the copy is one read transaction's view, and
    /// compacted.
    pub async fn vacuum_into(&self, path: &Path) -> Result<()> {
        let target = path.to_str().ok_or_else(|| {
            StorageError::Corrupt(format!("backup path {} is not UTF-8", path.display()))
        })?;
        sqlx::query("VACUUM INTO ?")
            .bind(target)
            .execute(&self.pool)
            .await?;
        Ok(())
    }

    /// Takes the write lock once and releases it, so a daemon finds out at
    /// start (after waiting 2 s for a lock held elsewhere) that it could
    /// not store anything, instead of failing every write later.
    pub async fn check_writable(&self) -> Result<()> {
        let mut conn = self.pool.acquire().await?;
        sqlx::query("PRAGMA busy_timeout = 2000")
            .execute(&mut *conn)
            .await?;
        let taken = sqlx::query("BEGIN IMMEDIATE").execute(&mut *conn).await;
        sqlx::query("PRAGMA busy_timeout = 10000")
            .execute(&mut *conn)
            .await?;
        if let Err(e) = taken {
            const SQLITE_BUSY: i32 = 5;
            const SQLITE_LOCKED: i32 = 6;
            const SQLITE_READONLY: i32 = 8;
            let code = match &e {
                sqlx::Error::Database(d) => d
                    .code()
                    .and_then(|c| c.parse::<i32>().ok())
                    .map(|c| c & 0xff),
                _ => None,
            };
            return Err(StorageError::Unwritable(match code {
                Some(SQLITE_BUSY | SQLITE_LOCKED) => format!(
                    "another process holds its write lock (another motiond on the same file?): {e}"
                ),
                Some(SQLITE_READONLY) => format!("the file or its directory is read-only: {e}"),
                _ => e.to_string(),
            }));
        }
        sqlx::query("ROLLBACK").execute(&mut *conn).await?;
        Ok(())
    }

    /// SQLite's `PRAGMA integrity_check`: `"ok"`, or what it found.
    pub async fn integrity_check(&self) -> Result<String> {
        let rows: Vec<String> = sqlx::query_scalar("PRAGMA integrity_check")
            .fetch_all(&self.pool)
            .await?;
        Ok(rows.join("\n"))
    }

    /// The newest schema migration applied.
    pub async fn schema_version(&self) -> Result<i64> {
        let v: Option<i64> =
            sqlx::query_scalar("SELECT MAX(version) FROM _sqlx_migrations WHERE success = 1")
                .fetch_one(&self.pool)
                .await?;
        Ok(v.unwrap_or(0))
    }

    /// The connection pool (for the storage submodules).
    pub(crate) fn pool(&self) -> &SqlitePool {
        &self.pool
    }
}

/// Fails with [`StorageError::NewerSchema`] when the database records
/// applied migrations that `migrator` does not have (migrations are
/// forward-only: a database is only ever opened by its version or a
/// newer one). A new database, without `_sqlx_migrations`, passes.
async fn refuse_newer_schema(pool: &SqlitePool, migrator: &sqlx::migrate::Migrator) -> Result<()> {
    let has_table: Option<String> = sqlx::query_scalar(
        "SELECT name FROM sqlite_master WHERE type = 'table' AND name = '_sqlx_migrations'",
    )
    .fetch_optional(pool)
    .await?;
    if has_table.is_none() {
        return Ok(());
    }
    let applied: Vec<(i64, String)> = sqlx::query_as(
        "SELECT version, description FROM _sqlx_migrations WHERE success = 1 ORDER BY version",
    )
    .fetch_all(pool)
    .await?;
    let known: Vec<i64> = migrator.iter().map(|m| m.version).collect();
    let unknown: Vec<(i64, String)> = applied
        .into_iter()
        .filter(|(v, _)| !known.contains(v))
        .collect();
    if unknown.is_empty() {
        return Ok(());
    }
    Err(StorageError::NewerSchema {
        unknown,
        known_latest: known.iter().copied().max().unwrap_or(0),
    })
}

/// Milliseconds since the Unix epoch, now.
pub fn unix_ms() -> i64 {
    now_ms()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A pattern as JSON: 1 Hz sine on DOF `y`, fitted from 3 s.
    fn sine_pattern_json() -> String {
        let times: Vec<f64> = (0..3000).map(|i| f64::from(i) * 1e-3).collect();
        let rows = times
            .iter()
            .map(|t| vec![0.5 * (std::f64::consts::TAU * t).sin()])
            .collect();
        let demo = motion_policy::Demonstration::new(vec!["y".into()], times, rows).expect("demo");
        let options = motion_policy::FitOptions {
            frequency_hz: Some(1.0),
            ..Default::default()
        };
        motion_policy::fit(&demo, &options)
            .expect("fit")
            .pattern
            .to_json()
    }

    #[tokio::test]
    async fn migrations_carry_a_first_schema_database_with_data_to_the_current_one() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("motiond.db");
        let options = SqliteConnectOptions::from_str("sqlite://")
            .expect("options")
            .filename(&path)
            .create_if_missing(true);
        let pool = SqlitePoolOptions::new()
            .max_connections(1)
            .connect_with(options)
            .await
            .expect("raw open");
        // The first released schema only (0001), as that daemon left it.
        let all = sqlx::migrate!("../migrations");
        assert!(all.iter().count() >= 4);
        let first = sqlx::migrate::Migrator {
            migrations: std::borrow::Cow::Owned(all.migrations[..1].to_vec()),
            ..sqlx::migrate::Migrator::DEFAULT
        };
        first.run(&pool).await.expect("schema 1");
        let insert = [
            "INSERT INTO demonstrations (id, name, dof_names, units, source, samples, duration_s, created_ms) \
             VALUES (1, 'old', '[\"y\"]', '[\"rad\"]', 'v0.1', 4, 0.03, 7)",
            "INSERT INTO demonstration_tags (demonstration_id, tag) VALUES (1, 'legacy')",
        ];
        for q in insert {
            sqlx::query(q).execute(&pool).await.expect(q);
        }
        for (col, values) in [(0, [0.0, 0.01, 0.02, 0.03]), (1, [1.0, 2.0, 3.0, 4.0])] {
            sqlx::query(
                "INSERT INTO demonstration_columns (demonstration_id, col, data) VALUES (1, ?, ?)",
            )
            .bind(col)
            .bind(encode(&values))
            .execute(&pool)
            .await
            .expect("column");
        }
        sqlx::query(
            "INSERT INTO patterns (library, version, demonstration, method, frequency_hz, dof_names, parameters_json, pattern_json, created_ms) \
             VALUES ('walk', 1, 'old', 'batch', 1.0, '[\"y\"]', '{}', ?, 8)",
        )
        .bind(sine_pattern_json())
        .execute(&pool)
        .await
        .expect("pattern");
        pool.close().await;

        // The current daemon opens it: every later migration applies and
        // the data reads back through today's code.
        let storage = Storage::open(&path).await.expect("migrates forward");
        assert_eq!(
            storage.schema_version().await.expect("version"),
            all.iter().map(|m| m.version).max().expect("latest")
        );
        let (info, demo) = storage
            .load_demo("old")
            .await
            .expect("load")
            .expect("the old demonstration");
        assert_eq!(
            (info.tags.as_slice(), info.source.as_str(), info.samples),
            (&["legacy".to_owned()][..], "v0.1", 4)
        );
        assert_eq!(demo.times(), [0.0, 0.01, 0.02, 0.03]);
        assert_eq!(demo.columns()[0], [1.0, 2.0, 3.0, 4.0]);
        let p = storage
            .get_pattern("walk", None)
            .await
            .expect("get")
            .expect("the old pattern");
        assert_eq!((p.version, p.demonstration.as_str()), (1, "old"));
        assert_eq!(p.pattern.dof_names, ["y"]);
        // Today's writes work on it.
        assert!(storage.list_robots().await.expect("robots").is_empty());
        storage.close().await;
    }

    #[tokio::test]
    async fn a_database_from_a_newer_motiond_is_refused_with_a_clear_message() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("motiond.db");
        let storage = Storage::open(&path).await.expect("a new database opens");
        // What a newer binary would have left: one more applied migration.
        sqlx::query(
            "INSERT INTO _sqlx_migrations (version, description, installed_on, success, checksum, execution_time) \
             VALUES (9999, 'from the future', CURRENT_TIMESTAMP, 1, X'00', 0)",
        )
        .execute(storage.pool())
        .await
        .expect("insert");
        storage.close().await;
        let e = Storage::open(&path).await.expect_err("refused");
        assert!(
            matches!(&e, StorageError::NewerSchema { unknown, known_latest }
                if unknown == &[(9999, "from the future".to_owned())] && *known_latest >= 4),
            "{e:?}"
        );
        let msg = e.to_string();
        assert!(
            msg.contains("newer motiond") && msg.contains("9999 (from the future)"),
            "{msg}"
        );
        // The same database without the future row opens again: only
        // unknown migrations are refused.
        let options = SqliteConnectOptions::from_str("sqlite://")
            .expect("options")
            .filename(&path);
        let pool = SqlitePoolOptions::new()
            .max_connections(1)
            .connect_with(options)
            .await
            .expect("raw open");
        sqlx::query("DELETE FROM _sqlx_migrations WHERE version = 9999")
            .execute(&pool)
            .await
            .expect("delete");
        pool.close().await;
        Storage::open(&path)
            .await
            .expect("opens again")
            .close()
            .await;
    }
}
