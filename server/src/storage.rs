//! SQLite storage (sqlx). All SQL of the daemon lives in this module; it
//! takes and returns domain types, never rows.
//!
//! Samples are stored compactly: one little-endian `f64` blob per column
//! (time, then each DOF). Every write is a single transaction, so a failed
//! or interrupted upload, fit or delete leaves nothing behind.

use std::path::Path;
use std::str::FromStr;
use std::time::{SystemTime, UNIX_EPOCH};

use motion_policy::{Demonstration, Pattern};
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};
use sqlx::{Row, SqlitePool};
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

/// The daemon's database.
#[derive(Debug, Clone)]
pub struct Storage {
    pool: SqlitePool,
}

fn now_ms() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as i64)
}

fn encode(v: &[f64]) -> Vec<u8> {
    let mut out = Vec::with_capacity(v.len() * 8);
    for x in v {
        out.extend_from_slice(&x.to_le_bytes());
    }
    out
}

fn decode(b: &[u8]) -> Result<Vec<f64>> {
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

fn json_list(s: &str) -> Result<Vec<String>> {
    serde_json::from_str(s).map_err(|e| StorageError::Corrupt(format!("list column: {e}")))
}

fn to_json(v: &[String]) -> String {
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
        let mut tx = self.pool.begin().await?;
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
        .fetch_optional(&self.pool)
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
        .fetch_all(&self.pool)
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
        .fetch_all(&self.pool)
        .await?;
        rows.iter().map(demo_info).collect()
    }

    /// Deletes a demonstration; false when it did not exist.
    pub async fn delete_demo(&self, name: &str) -> Result<bool> {
        let r = sqlx::query("DELETE FROM demonstrations WHERE name = ?")
            .bind(name)
            .execute(&self.pool)
            .await?;
        Ok(r.rows_affected() > 0)
    }

    /// Stores `pattern` as the next version of `library`, in one transaction.
    pub async fn insert_pattern(
        &self,
        library: &str,
        demonstration: &str,
        parameters_json: &str,
        pattern: &Pattern,
    ) -> Result<PatternRecord> {
        let json = pattern.to_json();
        // Two writers racing for the same next version: the UNIQUE
        // constraint rejects one, which retries.
        for attempt in 0..5 {
            let mut tx = self.pool.begin().await?;
            let next: i64 = sqlx::query(
                "SELECT COALESCE(MAX(version), 0) + 1 AS v FROM patterns WHERE library = ?",
            )
            .bind(library)
            .fetch_one(&mut *tx)
            .await?
            .try_get("v")?;
            let created_ms = now_ms();
            let r = sqlx::query(
                "INSERT INTO patterns (library, version, demonstration, method, frequency_hz, dof_names,
                                       parameters_json, pattern_json, created_ms)
                 VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
            )
            .bind(library)
            .bind(next)
            .bind(demonstration)
            .bind(pattern.method.as_str())
            .bind(pattern.frequency_hz)
            .bind(to_json(&pattern.dof_names))
            .bind(parameters_json)
            .bind(&json)
            .bind(created_ms)
            .execute(&mut *tx)
            .await;
            match r {
                Ok(_) => {
                    tx.commit().await?;
                    return Ok(PatternRecord {
                        library: library.into(),
                        version: next as u32,
                        demonstration: demonstration.into(),
                        parameters_json: parameters_json.into(),
                        created_ms,
                        pattern: pattern.clone(),
                    });
                }
                Err(sqlx::Error::Database(e)) if e.is_unique_violation() && attempt < 4 => continue,
                Err(e) => return Err(e.into()),
            }
        }
        Err(StorageError::Corrupt(
            "could not allocate a pattern version".into(),
        ))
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
            .fetch_optional(&self.pool)
            .await?,
            None => sqlx::query(
                "SELECT library, version, demonstration, parameters_json, pattern_json, created_ms
                     FROM patterns WHERE library = ? ORDER BY version DESC LIMIT 1",
            )
            .bind(library)
            .fetch_optional(&self.pool)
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
        .fetch_all(&self.pool)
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
                .execute(&self.pool)
                .await?
        } else {
            match version {
                Some(v) => {
                    sqlx::query("DELETE FROM patterns WHERE library = ? AND version = ?")
                        .bind(library)
                        .bind(i64::from(v))
                        .execute(&self.pool)
                        .await?
                }
                None => {
                    sqlx::query(
                        "DELETE FROM patterns WHERE library = ? AND version =
                           (SELECT MAX(version) FROM patterns WHERE library = ?)",
                    )
                    .bind(library)
                    .bind(library)
                    .execute(&self.pool)
                    .await?
                }
            }
        };
        Ok(r.rows_affected() as u32)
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

/// Where a stored robot's setpoints go.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RobotBackend {
    /// A rapier humanoid built from the stored URDF.
    Simulated,
    /// A robot connecting over `RobotService.Link`.
    Remote,
}

impl RobotBackend {
    fn as_str(self) -> &'static str {
        match self {
            Self::Simulated => "simulated",
            Self::Remote => "remote",
        }
    }
}

/// One joint as stored (radians, rad/s, N·m).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct StoredJoint {
    /// Name.
    pub name: String,
    /// Lower limit, rad.
    pub lower: f64,
    /// Upper limit, rad.
    pub upper: f64,
    /// Velocity limit, rad/s.
    pub max_velocity: f64,
    /// Effort limit, N·m (0 = not given).
    pub max_effort: f64,
}

/// A stored robot.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotRecord {
    /// Unique name.
    pub name: String,
    /// Backend.
    pub backend: RobotBackend,
    /// URDF document, when given.
    pub urdf: Option<String>,
    /// Joints, in the backend's order.
    pub joints: Vec<StoredJoint>,
    /// Creation time, ms since the Unix epoch.
    pub created_ms: i64,
}

/// One recorded session event.
#[derive(Debug, Clone, PartialEq)]
pub struct EventRecord {
    /// Wall-clock time, ms since the Unix epoch.
    pub unix_ms: i64,
    /// Kind (`started`, `modulated`, ...).
    pub kind: String,
    /// Details, a JSON object.
    pub detail_json: String,
}

fn robot_record(r: &sqlx::sqlite::SqliteRow) -> Result<RobotRecord> {
    let backend = match r.try_get::<String, _>("backend")?.as_str() {
        "simulated" => RobotBackend::Simulated,
        "remote" => RobotBackend::Remote,
        other => return Err(StorageError::Corrupt(format!("robot backend `{other}`"))),
    };
    let joints: String = r.try_get("joints")?;
    Ok(RobotRecord {
        name: r.try_get("name")?,
        backend,
        urdf: r.try_get("urdf")?,
        joints: serde_json::from_str(&joints)
            .map_err(|e| StorageError::Corrupt(format!("robot joints: {e}")))?,
        created_ms: r.try_get("created_ms")?,
    })
}

impl Storage {
    /// Stores a validated robot; `None` when the name is taken.
    pub async fn insert_robot(
        &self,
        name: &str,
        backend: RobotBackend,
        urdf: Option<&str>,
        joints: &[StoredJoint],
    ) -> Result<Option<RobotRecord>> {
        let created_ms = now_ms();
        let joints_json = serde_json::to_string(joints)
            .map_err(|e| StorageError::Corrupt(format!("robot joints: {e}")))?;
        let r = sqlx::query(
            "INSERT INTO robots (name, backend, urdf, joints, created_ms) VALUES (?, ?, ?, ?, ?)
             ON CONFLICT(name) DO NOTHING",
        )
        .bind(name)
        .bind(backend.as_str())
        .bind(urdf)
        .bind(joints_json)
        .bind(created_ms)
        .execute(&self.pool)
        .await?;
        Ok((r.rows_affected() > 0).then(|| RobotRecord {
            name: name.into(),
            backend,
            urdf: urdf.map(str::to_owned),
            joints: joints.to_vec(),
            created_ms,
        }))
    }

    /// One robot.
    pub async fn get_robot(&self, name: &str) -> Result<Option<RobotRecord>> {
        let row = sqlx::query(
            "SELECT name, backend, urdf, joints, created_ms FROM robots WHERE name = ?",
        )
        .bind(name)
        .fetch_optional(&self.pool)
        .await?;
        row.as_ref().map(robot_record).transpose()
    }

    /// Every stored robot, by name.
    pub async fn list_robots(&self) -> Result<Vec<RobotRecord>> {
        let rows =
            sqlx::query("SELECT name, backend, urdf, joints, created_ms FROM robots ORDER BY name")
                .fetch_all(&self.pool)
                .await?;
        rows.iter().map(robot_record).collect()
    }

    /// Deletes a robot; false when it did not exist.
    pub async fn delete_robot(&self, name: &str) -> Result<bool> {
        let r = sqlx::query("DELETE FROM robots WHERE name = ?")
            .bind(name)
            .execute(&self.pool)
            .await?;
        Ok(r.rows_affected() > 0)
    }

    /// Records a session start; returns its numeric id.
    pub async fn insert_session(
        &self,
        robot: &str,
        library: &str,
        version: u32,
        tick_hz: f64,
    ) -> Result<i64> {
        let r = sqlx::query(
            "INSERT INTO sessions (robot, library, version, tick_hz, started_ms) VALUES (?, ?, ?, ?, ?)",
        )
        .bind(robot)
        .bind(library)
        .bind(i64::from(version))
        .bind(tick_hz)
        .bind(now_ms())
        .execute(&self.pool)
        .await?;
        Ok(r.last_insert_rowid())
    }

    /// Records how a session ended.
    pub async fn end_session(&self, id: i64, final_state: &str, stats_json: &str) -> Result<()> {
        sqlx::query(
            "UPDATE sessions SET ended_ms = ?, final_state = ?, stats_json = ? WHERE id = ?",
        )
        .bind(now_ms())
        .bind(final_state)
        .bind(stats_json)
        .bind(id)
        .execute(&self.pool)
        .await?;
        Ok(())
    }

    /// Marks sessions left without an end by a previous run (a crash or a
    /// kill) as `aborted`; returns how many.
    pub async fn abort_unfinished_sessions(&self) -> Result<u64> {
        let r = sqlx::query(
            "UPDATE sessions SET ended_ms = ?, final_state = 'aborted' WHERE ended_ms IS NULL",
        )
        .bind(now_ms())
        .execute(&self.pool)
        .await?;
        Ok(r.rows_affected())
    }

    /// Whether a session row exists.
    pub async fn session_exists(&self, id: i64) -> Result<bool> {
        let row = sqlx::query("SELECT 1 FROM sessions WHERE id = ?")
            .bind(id)
            .fetch_optional(&self.pool)
            .await?;
        Ok(row.is_some())
    }

    /// Appends events to a session, in one transaction.
    pub async fn insert_events(&self, session: i64, events: &[EventRecord]) -> Result<()> {
        let mut tx = self.pool.begin().await?;
        for e in events {
            sqlx::query(
                "INSERT INTO session_events (session_id, unix_ms, kind, detail_json) VALUES (?, ?, ?, ?)",
            )
            .bind(session)
            .bind(e.unix_ms)
            .bind(&e.kind)
            .bind(&e.detail_json)
            .execute(&mut *tx)
            .await?;
        }
        tx.commit().await?;
        Ok(())
    }

    /// A session's events, oldest first.
    pub async fn list_events(&self, session: i64) -> Result<Vec<EventRecord>> {
        let rows = sqlx::query(
            "SELECT unix_ms, kind, detail_json FROM session_events WHERE session_id = ? ORDER BY id",
        )
        .bind(session)
        .fetch_all(&self.pool)
        .await?;
        rows.iter()
            .map(|r| {
                Ok(EventRecord {
                    unix_ms: r.try_get("unix_ms")?,
                    kind: r.try_get("kind")?,
                    detail_json: r.try_get("detail_json")?,
                })
            })
            .collect()
    }
}

/// Milliseconds since the Unix epoch, now.
pub fn unix_ms() -> i64 {
    now_ms()
}
