//! The pattern library: immutable versions of named entries.

use motion_policy::Pattern;
use sqlx::Row;

use super::{Result, Storage, StorageError, now_ms, to_json};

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

impl Storage {
    /// Stores `pattern` as the next version of `library`, in one statement.
    pub async fn insert_pattern(
        &self,
        library: &str,
        demonstration: &str,
        parameters_json: &str,
        pattern: &Pattern,
    ) -> Result<PatternRecord> {
        let json = pattern.to_json();
        let created_ms = now_ms();
        // One statement picks the next version and writes it, so it takes
        // the write lock first and waits its turn (busy timeout) behind
        // other writers. A transaction that read the version first and
        // then wrote it had to upgrade a read lock, which SQLite refuses
        // at once with "database is locked" when another writer went
        // first: ten concurrent imports into one library mostly failed.
        let next: i64 = sqlx::query(
            "INSERT INTO patterns (library, version, demonstration, method, frequency_hz, dof_names,
                                   parameters_json, pattern_json, created_ms)
             SELECT ?1, COALESCE(MAX(version), 0) + 1, ?2, ?3, ?4, ?5, ?6, ?7, ?8
               FROM patterns WHERE library = ?1
             RETURNING version",
        )
        .bind(library)
        .bind(demonstration)
        .bind(pattern.method.as_str())
        .bind(pattern.frequency_hz)
        .bind(to_json(&pattern.dof_names))
        .bind(parameters_json)
        .bind(&json)
        .bind(created_ms)
        .fetch_one(self.pool())
        .await?
        .try_get("version")?;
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
        let row = match version {
            Some(v) => sqlx::query(
                "SELECT library, version, demonstration, parameters_json, pattern_json, created_ms
                     FROM patterns WHERE library = ? AND version = ?",
            )
            .bind(library)
            .bind(i64::from(v))
            .fetch_optional(self.pool())
            .await?,
            None => sqlx::query(
                "SELECT library, version, demonstration, parameters_json, pattern_json, created_ms
                     FROM patterns WHERE library = ? ORDER BY version DESC LIMIT 1",
            )
            .bind(library)
            .fetch_optional(self.pool())
            .await?,
        };
        row.map(|r| pattern_record(&r)).transpose()
    }

    /// Pattern versions ordered by (library, version) after `after`.
    pub async fn list_patterns(
        &self,
        after: (&str, u32),
        limit: u32,
        library: &str,
    ) -> Result<Vec<PatternRecord>> {
        let rows = sqlx::query(
            "SELECT library, version, demonstration, parameters_json, pattern_json, created_ms
             FROM patterns
             WHERE (library > ? OR (library = ? AND version > ?)) AND (? = '' OR library = ?)
             ORDER BY library, version LIMIT ?",
        )
        .bind(after.0)
        .bind(after.0)
        .bind(i64::from(after.1))
        .bind(library)
        .bind(library)
        .bind(i64::from(limit))
        .fetch_all(self.pool())
        .await?;
        rows.iter().map(pattern_record).collect()
    }

    /// Deletes one version (`None` = latest) or all; returns how many.
    pub async fn delete_pattern(
        &self,
        library: &str,
        version: Option<u32>,
        all: bool,
    ) -> Result<u32> {
        let r = if all {
            sqlx::query("DELETE FROM patterns WHERE library = ?")
                .bind(library)
                .execute(self.pool())
                .await?
        } else {
            match version {
                Some(v) => {
                    sqlx::query("DELETE FROM patterns WHERE library = ? AND version = ?")
                        .bind(library)
                        .bind(i64::from(v))
                        .execute(self.pool())
                        .await?
                }
                None => {
                    sqlx::query(
                        "DELETE FROM patterns WHERE library = ? AND version =
                           (SELECT MAX(version) FROM patterns WHERE library = ?)",
                    )
                    .bind(library)
                    .bind(library)
                    .execute(self.pool())
                    .await?
                }
            }
        };
        Ok(r.rows_affected() as u32)
    }
}

fn pattern_record(r: &sqlx::sqlite::SqliteRow) -> Result<PatternRecord> {
    let json: String = r.try_get("pattern_json")?;
    let pattern = Pattern::from_json(&json)
        .map_err(|e| StorageError::Corrupt(format!("stored pattern: {e}")))?;
    Ok(PatternRecord {
        library: r.try_get("library")?,
        version: r.try_get::<i64, _>("version")? as u32,
        demonstration: r.try_get("demonstration")?,
        parameters_json: r.try_get("parameters_json")?,
        created_ms: r.try_get("created_ms")?,
        pattern,
    })
}
