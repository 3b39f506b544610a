//! The pattern library: immutable versions of named entries.

use super::{Engine, Result, Storage, StorageError, now_ms, to_json, with_pool};
use motion_policy::Pattern;

/// A stored pattern version.
#[derive(Debug, Clone, PartialEq)]
pub struct PatternRecord {
    /// Library entry.
    pub library: String,
    /// Version, from 1.
    pub version: u32,
    /// Demonstration it came from (empty for imports).
    pub demonstration: String,
    /// Parameters as given, JSON.
    pub parameters_json: String,
    /// Creation time, ms since the Unix epoch.
    pub created_ms: i64,
    /// The pattern.
    pub pattern: Pattern,
}

/// A pattern row.
#[derive(sqlx::FromRow)]
struct PatternRow {
    library: String,
    version: i64,
    demonstration: String,
    parameters_json: String,
    pattern_json: String,
    created_ms: i64,
}

/// Takes the next version of library `$1` and writes it, in one
/// statement.
const INSERT_NEXT_VERSION: &str =
    "INSERT INTO patterns (library, version, demonstration, method, frequency_hz, dof_names,
                               parameters_json, pattern_json, created_ms)
         SELECT $1, COALESCE(MAX(version), 0) + 1, $2, $3, $4, $5, $6, $7, $8
           FROM patterns WHERE library = $1
         RETURNING version";

/// First key of the PostgreSQL advisory locks that serialise version
/// numbering per library (the second is a hash of the library's name):
/// "motv" in ASCII, so it is unlikely to meet another application's
/// two-key locks on a shared server.
const PG_VERSION_LOCK: i32 = 0x6d6f_7476;

impl Storage {
    /// Stores `pattern` as the next version of `library`, in one
    /// transaction (one statement on SQLite).
    ///
    /// Concurrent writers to one library all succeed, each with its own
    /// version. SQLite: one statement picks the next version and writes
    /// it, so it takes the write lock first and waits its turn (busy
    /// timeout) behind other writers (a transaction that read the version
    /// first and then wrote it had to upgrade a read lock, which SQLite
    /// refuses at once with "database is locked" when another writer went
    /// first: ten concurrent imports into one library mostly failed).
    /// PostgreSQL: under READ COMMITTED the same statement lets two
    /// writers read the same `MAX(version)`, and the second breaks
    /// `UNIQUE (library, version)` (seen in the ten-importer test without
    /// the lock); a transaction-scoped advisory lock on the library makes
    /// them take turns (other libraries are not held up, and the lock goes
    /// with the commit, the rollback or the connection).
    pub async fn insert_pattern(
        &self,
        library: &str,
        demonstration: &str,
        parameters_json: &str,
        pattern: &Pattern,
    ) -> Result<PatternRecord> {
        let json = pattern.to_json();
        let created_ms = now_ms();
        let dof_names = to_json(&pattern.dof_names);
        let next: i64 = with_pool!(self, pool => {
            let insert = || {
                sqlx::query_scalar(INSERT_NEXT_VERSION)
                    .bind(library)
                    .bind(demonstration)
                    .bind(pattern.method.as_str())
                    .bind(pattern.frequency_hz)
                    .bind(&dof_names)
                    .bind(parameters_json)
                    .bind(&json)
                    .bind(created_ms)
            };
            if self.engine() == Engine::Postgres {
                let mut tx = pool.begin().await?;
                sqlx::query("SELECT pg_advisory_xact_lock($1, hashtext($2))::text")
                    .bind(PG_VERSION_LOCK)
                    .bind(library)
                    .execute(&mut *tx)
                    .await?;
                let next = insert().fetch_one(&mut *tx).await?;
                tx.commit().await?;
                next
            } else {
                insert().fetch_one(pool).await?
            }
        });
        Ok(PatternRecord {
            library: library.into(),
            version: next as u32,
            demonstration: demonstration.into(),
            parameters_json: parameters_json.into(),
            created_ms,
            pattern: pattern.clone(),
        })
    }

    /// One version (`None` = latest) of a library entry.
    pub async fn get_pattern(
        &self,
        library: &str,
        version: Option<u32>,
    ) -> Result<Option<PatternRecord>> {
        let row: Option<PatternRow> = with_pool!(self, pool => {
            match version {
                Some(v) => sqlx::query_as(
                    "SELECT library, version, demonstration, parameters_json, pattern_json, created_ms
                         FROM patterns WHERE library = $1 AND version = $2",
                )
                .bind(library)
                .bind(i64::from(v))
                .fetch_optional(pool)
                .await?,
                None => sqlx::query_as(
                    "SELECT library, version, demonstration, parameters_json, pattern_json, created_ms
                         FROM patterns WHERE library = $1 ORDER BY version DESC LIMIT 1",
                )
                .bind(library)
                .fetch_optional(pool)
                .await?,
            }
        });
        row.map(pattern_record).transpose()
    }

    /// Pattern versions ordered by (library, version) after `after`.
    pub async fn list_patterns(
        &self,
        after: (&str, u32),
        limit: u32,
        library: &str,
    ) -> Result<Vec<PatternRecord>> {
        let rows: Vec<PatternRow> = with_pool!(self, pool => {
            sqlx::query_as(
                "SELECT library, version, demonstration, parameters_json, pattern_json, created_ms
                 FROM patterns
                 WHERE (library > $1 OR (library = $1 AND version > $2)) AND ($3 = '' OR library = $3)
                 ORDER BY library, version LIMIT $4",
            )
            .bind(after.0)
            .bind(i64::from(after.1))
            .bind(library)
            .bind(i64::from(limit))
            .fetch_all(pool)
            .await?
        });
        rows.into_iter().map(pattern_record).collect()
    }

    /// Deletes one version (`None` = latest) or all, in one statement;
    /// returns how many.
    pub async fn delete_pattern(
        &self,
        library: &str,
        version: Option<u32>,
        all: bool,
    ) -> Result<u32> {
        let n = with_pool!(self, pool => {
            if all {
                sqlx::query("DELETE FROM patterns WHERE library = $1")
                    .bind(library)
                    .execute(pool)
                    .await?
                    .rows_affected()
            } else {
                match version {
                    Some(v) => sqlx::query("DELETE FROM patterns WHERE library = $1 AND version = $2")
                        .bind(library)
                        .bind(i64::from(v))
                        .execute(pool)
                        .await?
                        .rows_affected(),
                    None => sqlx::query(
                        "DELETE FROM patterns WHERE library = $1 AND version =
                           (SELECT MAX(version) FROM patterns WHERE library = $1)",
                    )
                    .bind(library)
                    .execute(pool)
                    .await?
                    .rows_affected(),
                }
            }
        });
        Ok(n as u32)
    }
}

fn pattern_record(r: PatternRow) -> Result<PatternRecord> {
    let pattern = Pattern::from_json(&r.pattern_json)
        .map_err(|e| StorageError::Corrupt(format!("stored pattern: {e}")))?;
    Ok(PatternRecord {
        library: r.library,
        version: r.version as u32,
        demonstration: r.demonstration,
        parameters_json: r.parameters_json,
        created_ms: r.created_ms,
        pattern,
    })
}
