//! Session rows and their events.

use sqlx::Row;

use super::{Result, Storage, json_list, now_ms, to_json};

/// `SELECT` of every session column, then `$tail` (a literal, so the SQL
/// stays static).
macro_rules! select_sessions {
    ($tail:literal) => {
        concat!(
            "SELECT id, robot, library, version, tick_hz, started_ms, ended_ms,
                    final_state, stats_json, dof_names, joints, owner, group_name, daemon_id FROM sessions ",
            $tail
        )
    };
}

/// A session to record at its start.
#[derive(Debug, Clone, Copy)]
pub struct NewSessionRow<'a> {
    /// Robot name.
    pub robot: &'a str,
    /// Pattern library entry.
    pub library: &'a str,
    /// Pattern version.
    pub version: u32,
    /// Tick rate, Hz.
    pub tick_hz: f64,
    /// Pattern DOF names.
    pub dof_names: &'a [String],
    /// Robot joint of each DOF.
    pub joints: &'a [String],
    /// Identity that started it.
    pub owner: &'a str,
    /// Group it plays for ('' for none).
    pub group: &'a str,
    /// Id of the daemon that runs it.
    pub daemon: &'a str,
}

/// A stored session.
#[derive(Debug, Clone, PartialEq)]
pub struct SessionRow {
    /// Row id (the session id is `s<db_id>`).
    pub db_id: i64,
    /// Robot name.
    pub robot: String,
    /// Pattern library entry.
    pub library: String,
    /// Pattern version.
    pub version: u32,
    /// Tick rate, Hz.
    pub tick_hz: f64,
    /// Start, ms since the Unix epoch.
    pub started_ms: i64,
    /// End, ms since the Unix epoch (`None` while running).
    pub ended_ms: Option<i64>,
    /// `stopped`, `faulted` or `aborted` once ended.
    pub final_state: Option<String>,
    /// Final statistics, a JSON object.
    pub stats_json: Option<String>,
    /// Pattern DOF names.
    pub dof_names: Vec<String>,
    /// Robot joint of each DOF.
    pub joints: Vec<String>,
    /// Identity that started it ('' for sessions before owners existed).
    pub owner: String,
    /// Group it played for ('' for none).
    pub group: String,
    /// Id of the daemon that ran it ('' for sessions before daemon ids).
    pub daemon: String,
}

fn session_row(r: &sqlx::sqlite::SqliteRow) -> Result<SessionRow> {
    Ok(SessionRow {
        db_id: r.try_get("id")?,
        robot: r.try_get("robot")?,
        library: r.try_get("library")?,
        version: r.try_get::<i64, _>("version")? as u32,
        tick_hz: r.try_get("tick_hz")?,
        started_ms: r.try_get("started_ms")?,
        ended_ms: r.try_get("ended_ms")?,
        final_state: r.try_get("final_state")?,
        stats_json: r.try_get("stats_json")?,
        // One unreadable list never breaks a listing.
        dof_names: json_list(r.try_get("dof_names")?).unwrap_or_default(),
        joints: json_list(r.try_get("joints")?).unwrap_or_default(),
        owner: r.try_get("owner")?,
        group: r.try_get("group_name")?,
        daemon: r.try_get("daemon_id")?,
    })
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

impl Storage {
    /// Records a session start; returns its numeric id.
    pub async fn insert_session(&self, row: &NewSessionRow<'_>) -> Result<i64> {
        let r = sqlx::query(
            "INSERT INTO sessions (robot, library, version, tick_hz, started_ms, dof_names, joints, owner, group_name, daemon_id)
             VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
        )
        .bind(row.robot)
        .bind(row.library)
        .bind(i64::from(row.version))
        .bind(row.tick_hz)
        .bind(now_ms())
        .bind(to_json(row.dof_names))
        .bind(to_json(row.joints))
        .bind(row.owner)
        .bind(row.group)
        .bind(row.daemon)
        .execute(self.pool())
        .await?;
        Ok(r.last_insert_rowid())
    }

    /// One session row.
    pub async fn get_session(&self, id: i64) -> Result<Option<SessionRow>> {
        let row = sqlx::query(select_sessions!("WHERE id = ?"))
            .bind(id)
            .fetch_optional(self.pool())
            .await?;
        row.as_ref().map(session_row).transpose()
    }

    /// Session rows newest first, before row `before` (a page token), at
    /// most `limit`; only unfinished ones with `live_only`; only on `robot`
    /// unless it is empty.
    pub async fn list_sessions(
        &self,
        before: Option<i64>,
        limit: u32,
        live_only: bool,
        robot: &str,
    ) -> Result<Vec<SessionRow>> {
        let rows = sqlx::query(select_sessions!(
            "WHERE id < ? AND (? = 0 OR ended_ms IS NULL)
               AND (? = '' OR instr(',' || robot || ',', ',' || ? || ',') > 0)
             ORDER BY id DESC LIMIT ?"
        ))
        .bind(before.unwrap_or(i64::MAX))
        .bind(i64::from(live_only))
        .bind(robot)
        .bind(robot)
        .bind(i64::from(limit))
        .fetch_all(self.pool())
        .await?;
        rows.iter().map(session_row).collect()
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
        .execute(self.pool())
        .await?;
        Ok(())
    }

    /// Whether a session row exists.
    pub async fn session_exists(&self, id: i64) -> Result<bool> {
        let row = sqlx::query("SELECT 1 FROM sessions WHERE id = ?")
            .bind(id)
            .fetch_optional(self.pool())
            .await?;
        Ok(row.is_some())
    }

    /// Appends events to a session, in one transaction.
    pub async fn insert_events(&self, session: i64, events: &[EventRecord]) -> Result<()> {
        let mut tx = self.pool().begin().await?;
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
        .fetch_all(self.pool())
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
