//! Storage on SQLite (the embedded default) or PostgreSQL (sqlx). All SQL
//! of the daemon lives in this module; it takes and returns domain types,
//! never rows.
//!
//! One set of queries serves both engines: they are written once with
//! `$N` placeholders (which sqlx's SQLite driver reads as `?N`) in SQL both
//! engines speak, and [`with_pool!`] runs the same code on whichever pool
//! is open. Where the engines differ (an aggregate, a string search, the
//! version lock of a pattern insert, PRAGMAs, backups, the write check)
//! the code branches on [`Engine`] in one place each.
//!
//! Samples are stored compactly: one little-endian `f64` blob per column
//! (time, then each DOF; `BLOB` on SQLite, `bytea` on PostgreSQL). Every
//! write is a single transaction, so a failed or interrupted upload, fit
//! or delete leaves nothing behind.

use std::path::Path;
use std::str::FromStr;
use std::time::{SystemTime, UNIX_EPOCH};

use sqlx::SqlitePool;
use sqlx::postgres::{PgConnectOptions, PgPool, PgPoolOptions};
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
    /// its write lock (another `motiond` on the same file?), the file or
    /// its directory is read-only, or the PostgreSQL server is a read-only
    /// standby.
    #[error("cannot write to it: {0}")]
    Unwritable(String),
    /// What was asked is done another way on this engine (e.g. an online
    /// backup of a PostgreSQL database: `pg_dump`).
    #[error("{0}")]
    Unsupported(&'static str),
}

/// Why `AdminService.Backup` refuses a PostgreSQL database.
pub(crate) const NO_PG_BACKUP: &str = "online backups through motiond are for SQLite databases; this daemon stores its data in PostgreSQL: back it up with the server's tools (pg_dump -Fc, or continuous archiving), which copy every daemon's shared data at once";

/// SQLSTATE `53100` (`disk_full`): PostgreSQL could not extend a file.
const PG_DISK_FULL: &str = "53100";

impl StorageError {
    /// The write failed because the database reached its size limit
    /// (`--database-max-mb`) or the disk is full (SQLite's `SQLITE_FULL`,
    /// result code 13; PostgreSQL's SQLSTATE 53100 `disk_full`): the
    /// transaction was rolled back whole.
    pub fn is_full(&self) -> bool {
        const SQLITE_FULL: i32 = 13;
        match self {
            StorageError::Database(sqlx::Error::Database(e)) => {
                let code = e.code();
                let code = code.as_deref();
                if e.try_downcast_ref::<sqlx::postgres::PgDatabaseError>()
                    .is_some()
                {
                    return code == Some(PG_DISK_FULL);
                }
                code.and_then(|c| c.parse::<i32>().ok())
                    .is_some_and(|c| c & 0xff == SQLITE_FULL)
            }
            _ => false,
        }
    }
}

type Result<T> = std::result::Result<T, StorageError>;

mod access;
mod demos;
#[cfg(test)]
mod engine_tests;
mod location;
mod nodes;
mod patterns;
mod records;
mod robots;
mod sessions;

pub use access::{AuditRecord, NewToken, TokenRecord};
pub use demos::DemoInfo;
pub use location::{BadDatabaseUrl, Database};
pub use nodes::{DaemonRecord, LeaseRecord, LeaseTaken};
pub use patterns::PatternRecord;
pub use records::{RecordHeader, RecordInfo};
pub use robots::{RobotBackend, RobotRecord, StoredJoint};
pub use sessions::{EventRecord, NewSessionRow, SessionRow};

/// The engine behind a [`Storage`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Engine {
    /// SQLite, embedded (one machine).
    Sqlite,
    /// A PostgreSQL server (shared by several daemons).
    Postgres,
}

impl Engine {
    /// The SQL for this engine: `sqlite` or `postgres` (for the few
    /// statements the engines spell differently).
    pub(crate) fn pick(self, sqlite: &'static str, postgres: &'static str) -> &'static str {
        match self {
            Engine::Sqlite => sqlite,
            Engine::Postgres => postgres,
        }
    }
}

/// The open pool, one per engine.
#[derive(Debug, Clone)]
enum Pool {
    Sqlite(SqlitePool),
    Postgres(PgPool),
}

/// Runs `$body` with `$pool` bound to whichever pool `$storage` holds
/// (`&SqlitePool` or `&PgPool`): the same code, compiled once per engine,
/// so each query is written once. The body must give the same type on
/// both (convert query results inside it).
macro_rules! with_pool {
    ($storage:expr, $pool:ident => $body:expr) => {
        match $storage.pool() {
            $crate::storage::PoolRef::Sqlite($pool) => $body,
            $crate::storage::PoolRef::Postgres($pool) => $body,
        }
    };
}
pub(crate) use with_pool;

/// A borrowed pool, for [`with_pool!`].
#[doc(hidden)]
pub(crate) enum PoolRef<'a> {
    Sqlite(&'a SqlitePool),
    Postgres(&'a PgPool),
}

/// The daemon's database.
#[derive(Debug, Clone)]
pub struct Storage {
    pool: Pool,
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

/// The SQLite migrations (`migrations/sqlite/`), embedded.
pub(crate) fn sqlite_migrator() -> sqlx::migrate::Migrator {
    sqlx::migrate!("../migrations/sqlite")
}

/// The PostgreSQL migrations (`migrations/postgres/`), embedded: the same
/// versions and schema as SQLite's, in PostgreSQL's types.
pub(crate) fn postgres_migrator() -> sqlx::migrate::Migrator {
    sqlx::migrate!("../migrations/postgres")
}

impl Storage {
    /// Opens `database` and applies the migrations: a SQLite file
    /// (created if missing, capped at `max_bytes` if given) or a
    /// PostgreSQL server (`max_bytes` must be `None`: PostgreSQL is
    /// capped by its own quotas and disk).
    pub async fn connect(database: &Database, max_bytes: Option<u64>) -> Result<Self> {
        match database {
            Database::Sqlite(path) => Self::open_limited(path, max_bytes).await,
            Database::Postgres(url) => Self::open_postgres(url).await,
        }
    }

    /// Opens (creating if missing) the SQLite database at `path`, in WAL
    /// mode, and applies the migrations; no size limit.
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
        let storage = Self {
            pool: Pool::Sqlite(pool),
        };
        storage.migrate(&sqlite_migrator()).await?;
        Ok(storage)
    }

    /// Connects to the PostgreSQL server at `url` (8 connections: several
    /// daemons share the server, and its default allows 100) and applies
    /// the migrations (sqlx holds an advisory lock while it does, so
    /// daemons starting together migrate one after the other).
    pub async fn open_postgres(url: &str) -> Result<Self> {
        let options = PgConnectOptions::from_str(url)?.application_name("motiond");
        let pool = PgPoolOptions::new()
            .max_connections(8)
            .acquire_timeout(std::time::Duration::from_secs(10))
            .connect_with(options)
            .await?;
        let storage = Self {
            pool: Pool::Postgres(pool),
        };
        storage.migrate(&postgres_migrator()).await?;
        Ok(storage)
    }

    /// Refuses a newer schema, then applies `migrator`; closes the pool on
    /// failure.
    async fn migrate(&self, migrator: &sqlx::migrate::Migrator) -> Result<()> {
        let result = async {
            self.refuse_newer_schema(migrator).await?;
            match &self.pool {
                Pool::Sqlite(p) => migrator.run(p).await?,
                Pool::Postgres(p) => migrator.run(p).await?,
            }
            Ok(())
        }
        .await;
        if result.is_err() {
            self.close().await;
        }
        result
    }

    /// The engine this storage runs on.
    pub fn engine(&self) -> Engine {
        match &self.pool {
            Pool::Sqlite(_) => Engine::Sqlite,
            Pool::Postgres(_) => Engine::Postgres,
        }
    }

    /// Closes every connection (on SQLite, checkpoints the WAL).
    pub async fn close(&self) {
        match &self.pool {
            Pool::Sqlite(p) => p.close().await,
            Pool::Postgres(p) => p.close().await,
        }
    }

    /// Writes a consistent copy of the whole SQLite database to `path`
    /// (which must not exist) with `VACUUM INTO`, while other connections
    /// keep reading and writing: the copy is one read transaction's view,
    /// and compacted. On PostgreSQL: [`StorageError::Unsupported`] (a
    /// server-side copy is `pg_dump`'s job, and the file would land on the
    /// database server, not beside the daemon).
    pub async fn vacuum_into(&self, path: &Path) -> Result<()> {
        let pool = match &self.pool {
            Pool::Sqlite(p) => p,
            Pool::Postgres(_) => {
                return Err(StorageError::Unsupported(NO_PG_BACKUP));
            }
        };
        let target = path.to_str().ok_or_else(|| {
            StorageError::Corrupt(format!("backup path {} is not UTF-8", path.display()))
        })?;
        sqlx::query("VACUUM INTO ?")
            .bind(target)
            .execute(pool)
            .await?;
        Ok(())
    }

    /// Finds out at start whether the daemon could store anything, instead
    /// of failing every write later. SQLite: takes the write lock once and
    /// releases it (after waiting 2 s for a lock held elsewhere).
    /// PostgreSQL: refuses a read-only server (a hot standby, or
    /// `default_transaction_read_only`); several daemons writing to one
    /// server at once is the point, so nothing is locked.
    pub async fn check_writable(&self) -> Result<()> {
        let pool = match &self.pool {
            Pool::Sqlite(p) => p,
            Pool::Postgres(p) => {
                let read_only: String = sqlx::query_scalar("SHOW transaction_read_only")
                    .fetch_one(p)
                    .await?;
                if read_only == "on" {
                    return Err(StorageError::Unwritable(
                        "the PostgreSQL server only accepts read-only transactions (a standby, or default_transaction_read_only = on): point --database at the primary".into(),
                    ));
                }
                return Ok(());
            }
        };
        let mut conn = pool.acquire().await?;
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

    /// SQLite's `PRAGMA integrity_check`: `"ok"`, or what it found. On
    /// PostgreSQL (which checksums and recovers its own pages) `"ok"` once
    /// a query answers.
    pub async fn integrity_check(&self) -> Result<String> {
        match &self.pool {
            Pool::Sqlite(p) => {
                let rows: Vec<String> = sqlx::query_scalar("PRAGMA integrity_check")
                    .fetch_all(p)
                    .await?;
                Ok(rows.join("\n"))
            }
            Pool::Postgres(p) => {
                sqlx::query("SELECT 1").execute(p).await?;
                Ok("ok".into())
            }
        }
    }

    /// The newest schema migration applied.
    pub async fn schema_version(&self) -> Result<i64> {
        let v: Option<i64> = with_pool!(self, pool => {
            sqlx::query_scalar("SELECT MAX(version) FROM _sqlx_migrations WHERE success")
                .fetch_one(pool)
                .await?
        });
        Ok(v.unwrap_or(0))
    }

    /// The pool, for [`with_pool!`] in the storage submodules.
    pub(crate) fn pool(&self) -> PoolRef<'_> {
        match &self.pool {
            Pool::Sqlite(p) => PoolRef::Sqlite(p),
            Pool::Postgres(p) => PoolRef::Postgres(p),
        }
    }

    /// Fails with [`StorageError::NewerSchema`] when the database records
    /// applied migrations that `migrator` does not have (migrations are
    /// forward-only: a database is only ever opened by its version or a
    /// newer one). A new database, without `_sqlx_migrations`, passes.
    async fn refuse_newer_schema(&self, migrator: &sqlx::migrate::Migrator) -> Result<()> {
        let has_table: Option<String> = with_pool!(self, pool => {
            sqlx::query_scalar(self.engine().pick(
                "SELECT name FROM sqlite_master WHERE type = 'table' AND name = '_sqlx_migrations'",
                "SELECT to_regclass('_sqlx_migrations')::text",
            ))
            .fetch_optional(pool)
            .await?
            .flatten()
        });
        if has_table.is_none() {
            return Ok(());
        }
        let applied: Vec<(i64, String)> = with_pool!(self, pool => {
            sqlx::query_as(
                "SELECT version, description FROM _sqlx_migrations WHERE success ORDER BY version",
            )
            .fetch_all(pool)
            .await?
        });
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
}

/// Milliseconds since the Unix epoch, now.
pub fn unix_ms() -> i64 {
    now_ms()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A pattern as JSON: 1 Hz sine on DOF `y`, fitted from 3 s.
    pub(super) fn sine_pattern_json() -> String {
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
        let all = sqlite_migrator();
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
        .execute(match storage.pool() {
            PoolRef::Sqlite(p) => p,
            PoolRef::Postgres(_) => unreachable!("a SQLite file"),
        })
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
