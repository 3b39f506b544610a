//! Demonstrations: metadata rows and one sample blob per column.

use super::{Result, Storage, StorageError, decode, encode, json_list, now_ms, to_json, with_pool};
use motion_policy::Demonstration;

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

/// A demonstration's metadata row (`tags` is a JSON array).
#[derive(sqlx::FromRow)]
struct DemoRow {
    id: i64,
    name: String,
    dof_names: String,
    units: String,
    source: String,
    samples: i64,
    duration_s: f64,
    created_ms: i64,
    tags: String,
}

/// The metadata columns and sorted tags of `demonstrations d`: `tags` is a
/// JSON array, aggregated the way each engine spells it.
macro_rules! select_demo {
    ($tail:literal) => {
        (
            concat!(
                "SELECT d.id, d.name, d.dof_names, d.units, d.source, d.samples, d.duration_s, d.created_ms,
                        (SELECT json_group_array(tag) FROM (SELECT tag FROM demonstration_tags t
                            WHERE t.demonstration_id = d.id ORDER BY tag)) AS tags
                 FROM demonstrations d ",
                $tail
            ),
            concat!(
                "SELECT d.id, d.name, d.dof_names, d.units, d.source, d.samples, d.duration_s, d.created_ms,
                        COALESCE((SELECT json_agg(tag ORDER BY tag) FROM demonstration_tags t
                            WHERE t.demonstration_id = d.id), '[]')::text AS tags
                 FROM demonstrations d ",
                $tail
            ),
        )
    };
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
        let created_ms = now_ms();
        let mut tags: Vec<String> = tags.to_vec();
        tags.sort();
        tags.dedup();
        let stored = with_pool!(self, pool => {
            let mut tx = pool.begin().await?;
            let id: Option<i64> = sqlx::query_scalar(
                "INSERT INTO demonstrations (name, dof_names, units, source, samples, duration_s, created_ms)
                 VALUES ($1, $2, $3, $4, $5, $6, $7) ON CONFLICT(name) DO NOTHING RETURNING id",
            )
            .bind(name)
            .bind(to_json(demo.dof_names()))
            .bind(to_json(units))
            .bind(source)
            .bind(demo.len() as i64)
            .bind(demo.duration())
            .bind(created_ms)
            .fetch_optional(&mut *tx)
            .await?;
            match id {
                None => false,
                Some(id) => {
                    for t in &tags {
                        sqlx::query(
                            "INSERT INTO demonstration_tags (demonstration_id, tag) VALUES ($1, $2)",
                        )
                        .bind(id)
                        .bind(t)
                        .execute(&mut *tx)
                        .await?;
                    }
                    let columns = std::iter::once(demo.times())
                        .chain(demo.columns().iter().map(Vec::as_slice));
                    for (col, data) in (-1i64..).zip(columns) {
                        sqlx::query(
                            "INSERT INTO demonstration_columns (demonstration_id, col, data) VALUES ($1, $2, $3)",
                        )
                        .bind(id)
                        .bind(col)
                        .bind(encode(data))
                        .execute(&mut *tx)
                        .await?;
                    }
                    tx.commit().await?;
                    true
                }
            }
        });
        Ok(stored.then(|| DemoInfo {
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
        let (sqlite, postgres) = select_demo!("WHERE d.name = $1");
        let row: Option<DemoRow> = with_pool!(self, pool => {
            sqlx::query_as(self.engine().pick(sqlite, postgres))
                .bind(name)
                .fetch_optional(pool)
                .await?
        });
        row.map(|r| Ok((r.id, demo_info(r)?))).transpose()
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
        let blobs: Vec<Vec<u8>> = with_pool!(self, pool => {
            sqlx::query_scalar(
                "SELECT data FROM demonstration_columns WHERE demonstration_id = $1 ORDER BY col",
            )
            .bind(id)
            .fetch_all(pool)
            .await?
        });
        let mut columns = Vec::with_capacity(blobs.len());
        for b in &blobs {
            columns.push(decode(b)?);
        }
        drop(blobs);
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
        let (sqlite, postgres) = select_demo!(
            "WHERE d.name > $1 AND substr(d.name, 1, length($2)) = $2
               AND ($3 = '' OR EXISTS (SELECT 1 FROM demonstration_tags t WHERE t.demonstration_id = d.id AND t.tag = $3))
             ORDER BY d.name LIMIT $4"
        );
        let rows: Vec<DemoRow> = with_pool!(self, pool => {
            sqlx::query_as(self.engine().pick(sqlite, postgres))
                .bind(after)
                .bind(prefix)
                .bind(tag)
                .bind(i64::from(limit))
                .fetch_all(pool)
                .await?
        });
        rows.into_iter().map(demo_info).collect()
    }

    /// Deletes a demonstration (its tags and columns with it, by cascade,
    /// in the one statement's transaction); false when it did not exist.
    pub async fn delete_demo(&self, name: &str) -> Result<bool> {
        let n = with_pool!(self, pool => {
            sqlx::query("DELETE FROM demonstrations WHERE name = $1")
                .bind(name)
                .execute(pool)
                .await?
                .rows_affected()
        });
        Ok(n > 0)
    }
}

fn demo_info(r: DemoRow) -> Result<DemoInfo> {
    Ok(DemoInfo {
        name: r.name,
        dof_names: json_list(&r.dof_names)?,
        units: json_list(&r.units)?,
        tags: json_list(&r.tags)?,
        source: r.source,
        samples: r.samples as u64,
        duration_s: r.duration_s,
        created_ms: r.created_ms,
    })
}
