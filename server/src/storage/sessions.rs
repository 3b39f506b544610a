//! Session rows and their events.

use super::{Result, Storage, json_list, now_ms, to_json, with_pool};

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

/// A session row as stored.
#[derive(sqlx::FromRow)]
struct StoredSession {
    id: i64,
    robot: String,
    library: String,
    version: i64,
    tick_hz: f64,
    started_ms: i64,
    ended_ms: Option<i64>,
    final_state: Option<String>,
    stats_json: Option<String>,
    dof_names: String,
    joints: String,
    owner: String,
    group_name: String,
    daemon_id: String,
}

fn session_row(r: StoredSession) -> SessionRow {
    SessionRow {
        db_id: r.id,
        robot: r.robot,
        library: r.library,
        version: r.version as u32,
        tick_hz: r.tick_hz,
        started_ms: r.started_ms,
        ended_ms: r.ended_ms,
        final_state: r.final_state,
        stats_json: r.stats_json,
        // One unreadable list never breaks a listing.
        dof_names: json_list(&r.dof_names).unwrap_or_default(),
        joints: json_list(&r.joints).unwrap_or_default(),
        owner: r.owner,
        group: r.group_name,
        daemon: r.daemon_id,
    }
}

/// A stored event.
#[derive(sqlx::FromRow)]
struct StoredEvent {
    unix_ms: i64,
    kind: String,
    detail_json: String,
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
        Ok(with_pool!(self, pool => {
            sqlx::query_scalar(
                "INSERT INTO sessions (robot, library, version, tick_hz, started_ms, dof_names, joints, owner, group_name, daemon_id)
                 VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10) RETURNING id",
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
            .fetch_one(pool)
            .await?
        }))
    }

    /// One session row.
    pub async fn get_session(&self, id: i64) -> Result<Option<SessionRow>> {
        let row: Option<StoredSession> = with_pool!(self, pool => {
            sqlx::query_as(select_sessions!("WHERE id = $1"))
                .bind(id)
                .fetch_optional(pool)
                .await?
        });
        Ok(row.map(session_row))
    }

    /// Session rows newest first, before row `before` (a page token), at
    /// most `limit`; only unfinished ones with `live_only`; only those
    /// whose robot list (`a,b` for a group) names `robot` unless it is
    /// empty.
    pub async fn list_sessions(
        &self,
        before: Option<i64>,
        limit: u32,
        live_only: bool,
        robot: &str,
    ) -> Result<Vec<SessionRow>> {
        let sql = self.engine().pick(
            select_sessions!(
                "WHERE id < $1 AND ($2 = 0 OR ended_ms IS NULL)
                   AND ($3 = '' OR instr(',' || robot || ',', ',' || $3 || ',') > 0)
                 ORDER BY id DESC LIMIT $4"
            ),
            select_sessions!(
                "WHERE id < $1 AND ($2 = 0 OR ended_ms IS NULL)
                   AND ($3 = '' OR strpos(',' || robot || ',', ',' || $3 || ',') > 0)
                 ORDER BY id DESC LIMIT $4"
            ),
        );
        let rows: Vec<StoredSession> = with_pool!(self, pool => {
            sqlx::query_as(sql)
                .bind(before.unwrap_or(i64::MAX))
                .bind(i64::from(live_only))
                .bind(robot)
                .bind(i64::from(limit))
                .fetch_all(pool)
                .await?
        });
        Ok(rows.into_iter().map(session_row).collect())
    }

    /// Records how a session ended.
    pub async fn end_session(&self, id: i64, final_state: &str, stats_json: &str) -> Result<()> {
        with_pool!(self, pool => {
            sqlx::query(
                "UPDATE sessions SET ended_ms = $1, final_state = $2, stats_json = $3 WHERE id = $4",
            )
            .bind(now_ms())
            .bind(final_state)
            .bind(stats_json)
            .bind(id)
            .execute(pool)
            .await?;
        });
        Ok(())
    }

    /// Whether a session row exists.
    pub async fn session_exists(&self, id: i64) -> Result<bool> {
        let found: Option<i64> = with_pool!(self, pool => {
            sqlx::query_scalar("SELECT id FROM sessions WHERE id = $1")
                .bind(id)
                .fetch_optional(pool)
                .await?
        });
        Ok(found.is_some())
    }

    /// Appends events to a session, in one transaction.
    pub async fn insert_events(&self, session: i64, events: &[EventRecord]) -> Result<()> {
        with_pool!(self, pool => {
            let mut tx = pool.begin().await?;
            for e in events {
                sqlx::query(
                    "INSERT INTO session_events (session_id, unix_ms, kind, detail_json) VALUES ($1, $2, $3, $4)",
                )
                .bind(session)
                .bind(e.unix_ms)
                .bind(&e.kind)
                .bind(&e.detail_json)
                .execute(&mut *tx)
                .await?;
            }
            tx.commit().await?;
        });
        Ok(())
    }

    /// A session's events, oldest first.
    pub async fn list_events(&self, session: i64) -> Result<Vec<EventRecord>> {
        let rows: Vec<StoredEvent> = with_pool!(self, pool => {
            sqlx::query_as(
                "SELECT unix_ms, kind, detail_json FROM session_events WHERE session_id = $1 ORDER BY id",
            )
            .bind(session)
            .fetch_all(pool)
            .await?
        });
        Ok(rows
            .into_iter()
            .map(|r| EventRecord {
                unix_ms: r.unix_ms,
                kind: r.kind,
                detail_json: r.detail_json,
            })
            .collect())
    }
}
