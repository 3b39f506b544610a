//! Demonstrations: metadata rows and one sample blob per column.

use motion_policy::Demonstration;
use sqlx::Row;

use super::{Result, Storage, StorageError, decode, encode, json_list, now_ms, to_json};

/// Metadata of a stored demonstration.
#[derive(Debug, Clone, PartialEq)]
pub struct DemoInfo {
    /// Unique name.
    pub name: String,
    /// DOF names.
    pub dof_names: Vec<String>,
    /// DOF units.
    pub units: Vec<String>,
    /// Tags, sorted.
    pub tags: Vec<String>,
    /// Source notes.
    pub source: String,
    /// Samples.
    pub samples: u64,
    /// Duration, seconds.
    pub duration_s: f64,
    /// Creation time, ms since the Unix epoch.
    pub created_ms: i64,
}

impl Storage {
    /// Stores a validated demonstration under a new name, in one
    /// transaction. Returns `None` when the name is taken.
    pub async fn insert_demo(
        &self,
        name: &str,
        units: &[String],
        tags: &[String],
        source: &str,
        demo: &Demonstration,
    ) -> Result<Option<DemoInfo>> {
        let mut tx = self.pool().begin().await?;
        let created_ms = now_ms();
        let inserted = sqlx::query(
            "INSERT INTO demonstrations (name, dof_names, units, source, samples, duration_s, created_ms)
             VALUES (?, ?, ?, ?, ?, ?, ?) ON CONFLICT(name) DO NOTHING",
        )
        .bind(name)
        .bind(to_json(demo.dof_names()))
        .bind(to_json(units))
        .bind(source)
        .bind(demo.len() as i64)
        .bind(demo.duration())
        .bind(created_ms)
        .execute(&mut *tx)
        .await?;
        if inserted.rows_affected() == 0 {
            return Ok(None);
        }
        let id = inserted.last_insert_rowid();
        let mut tags: Vec<String> = tags.to_vec();
        tags.sort();
        tags.dedup();
        for t in &tags {
            sqlx::query("INSERT INTO demonstration_tags (demonstration_id, tag) VALUES (?, ?)")
                .bind(id)
                .bind(t)
                .execute(&mut *tx)
                .await?;
        }
        let columns = std::iter::once(demo.times()).chain(demo.columns().iter().map(Vec::as_slice));
        for (col, data) in (-1i64..).zip(columns) {
            sqlx::query(
                "INSERT INTO demonstration_columns (demonstration_id, col, data) VALUES (?, ?, ?)",
            )
            .bind(id)
            .bind(col)
            .bind(encode(data))
            .execute(&mut *tx)
            .await?;
        }
        tx.commit().await?;
        Ok(Some(DemoInfo {
            name: name.into(),
            dof_names: demo.dof_names().to_vec(),
            units: units.to_vec(),
            tags,
            source: source.into(),
            samples: demo.len() as u64,
            duration_s: demo.duration(),
            created_ms,
        }))
    }

    async fn demo_row(&self, name: &str) -> Result<Option<(i64, DemoInfo)>> {
        let row = sqlx::query(
            "SELECT d.id, d.name, d.dof_names, d.units, d.source, d.samples, d.duration_s, d.created_ms,
                    (SELECT json_group_array(tag) FROM (SELECT tag FROM demonstration_tags t
                        WHERE t.demonstration_id = d.id ORDER BY tag)) AS tags
             FROM demonstrations d WHERE d.name = ?",
        )
        .bind(name)
        .fetch_optional(self.pool())
        .await?;
        row.map(|r| Ok((r.try_get::<i64, _>("id")?, demo_info(&r)?)))
            .transpose()
    }

    /// Metadata of one demonstration.
    pub async fn demo_info(&self, name: &str) -> Result<Option<DemoInfo>> {
        Ok(self.demo_row(name).await?.map(|(_, info)| info))
    }

    /// Metadata and samples of one demonstration.
    pub async fn load_demo(&self, name: &str) -> Result<Option<(DemoInfo, Demonstration)>> {
        let Some((id, info)) = self.demo_row(name).await? else {
            return Ok(None);
        };
        let rows = sqlx::query(
            "SELECT col, data FROM demonstration_columns WHERE demonstration_id = ? ORDER BY col",
        )
        .bind(id)
        .fetch_all(self.pool())
        .await?;
        let mut columns = Vec::with_capacity(rows.len());
        for r in rows {
            columns.push(decode(r.try_get::<&[u8], _>("data")?)?);
        }
        if columns.len() != info.dof_names.len() + 1 {
            return Err(StorageError::Corrupt(format!(
                "demonstration `{name}` has {} columns",
                columns.len()
            )));
        }
        let times = columns.remove(0);
        let demo = Demonstration::from_columns(info.dof_names.clone(), times, columns)
            .map_err(|e| StorageError::Corrupt(format!("demonstration `{name}`: {e}")))?;
        Ok(Some((info, demo)))
    }

    /// Demonstrations by name after `after`, at most `limit`.
    pub async fn list_demos(
        &self,
        after: &str,
        limit: u32,
        prefix: &str,
        tag: &str,
    ) -> Result<Vec<DemoInfo>> {
        let rows = sqlx::query(
            "SELECT d.id, d.name, d.dof_names, d.units, d.source, d.samples, d.duration_s, d.created_ms,
                    (SELECT json_group_array(tag) FROM (SELECT tag FROM demonstration_tags t
                        WHERE t.demonstration_id = d.id ORDER BY tag)) AS tags
             FROM demonstrations d
             WHERE d.name > ? AND substr(d.name, 1, length(?)) = ?
               AND (? = '' OR EXISTS (SELECT 1 FROM demonstration_tags t WHERE t.demonstration_id = d.id AND t.tag = ?))
             ORDER BY d.name LIMIT ?",
        )
        .bind(after)
        .bind(prefix)
        .bind(prefix)
        .bind(tag)
        .bind(tag)
        .bind(i64::from(limit))
        .fetch_all(self.pool())
        .await?;
        rows.iter().map(demo_info).collect()
    }

    /// Deletes a demonstration; false when it did not exist.
    pub async fn delete_demo(&self, name: &str) -> Result<bool> {
        let r = sqlx::query("DELETE FROM demonstrations WHERE name = ?")
            .bind(name)
            .execute(self.pool())
            .await?;
        Ok(r.rows_affected() > 0)
    }
}

fn demo_info(r: &sqlx::sqlite::SqliteRow) -> Result<DemoInfo> {
    let tags: String = r.try_get("tags")?;
    Ok(DemoInfo {
        name: r.try_get("name")?,
        dof_names: json_list(r.try_get("dof_names")?)?,
        units: json_list(r.try_get("units")?)?,
        tags: json_list(&tags)?,
        source: r.try_get("source")?,
        samples: r.try_get::<i64, _>("samples")? as u64,
        duration_s: r.try_get("duration_s")?,
        created_ms: r.try_get("created_ms")?,
    })
}
