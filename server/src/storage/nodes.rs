//! Several daemons on one database: the daemon registry (who is up, at
//! which address) and the robot leases (which daemon serves a robot).
//!
//! Portable SQL only (`ON CONFLICT … DO UPDATE`, `RETURNING`, `$n`
//! parameters whose first uses are in order, integer ms times), so the
//! same statements run on SQLite and PostgreSQL. Every time is ms since
//! the Unix epoch in the clock of the daemon that writes it.

use super::{Result, Storage, with_pool};

/// A daemon as registered.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DaemonRecord {
    /// Stable id (`--daemon-id`, or generated at start).
    pub id: String,
    /// The gRPC address clients use to reach it.
    pub address: String,
    /// Its `motiond` version.
    pub version: String,
    /// Name of its built-in simulated robot ('' for none).
    pub sim_robot: String,
    /// When it started, ms since the Unix epoch.
    pub started_ms: i64,
    /// Its newest heartbeat, ms since the Unix epoch (its clock).
    pub heartbeat_ms: i64,
    /// When it stopped gracefully (`None`: running, or killed).
    pub stopped_ms: Option<i64>,
}

impl DaemonRecord {
    /// Up at `now_ms`: not stopped, and a heartbeat within `timeout_ms`.
    pub fn is_up(&self, now_ms: i64, timeout_ms: i64) -> bool {
        self.stopped_ms.is_none() && now_ms - self.heartbeat_ms <= timeout_ms
    }
}

/// A robot's lease row.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LeaseRecord {
    /// Robot name.
    pub robot: String,
    /// The holder ('' when released).
    pub daemon_id: String,
    /// Fencing epoch: grows by one with every new holder.
    pub epoch: i64,
    /// When the holder took it, ms since the Unix epoch.
    pub acquired_ms: i64,
    /// When it expires unless renewed, ms since the Unix epoch (the
    /// holder's clock).
    pub expires_ms: i64,
    /// The robot's link figures as the holder last published them (JSON;
    /// '' for none yet), at `link_ms`.
    pub link: String,
    /// When the holder measured `link`, ms since the Unix epoch (its
    /// clock; 0 for never).
    pub link_ms: i64,
}

impl LeaseRecord {
    /// Held (by anyone) at `now_ms`.
    pub fn is_held(&self, now_ms: i64) -> bool {
        !self.daemon_id.is_empty() && self.expires_ms >= now_ms
    }
}

/// What [`Storage::acquire_lease`] got.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum LeaseTaken {
    /// This daemon holds the lease, at this fencing epoch.
    Held(i64),
    /// Another daemon holds it and it has not expired.
    Elsewhere(LeaseRecord),
}

/// `SELECT` of every daemon column, then `$tail` (a literal, so the SQL
/// stays static).
macro_rules! select_daemons {
    ($tail:literal) => {
        concat!(
            "SELECT id, address, version, sim_robot, started_ms, heartbeat_ms, stopped_ms FROM daemons ",
            $tail
        )
    };
}
/// `SELECT` of every lease column, then `$tail`.
macro_rules! select_leases {
    ($tail:literal) => {
        concat!(
            "SELECT robot, daemon_id, epoch, acquired_ms, expires_ms, link, link_ms FROM robot_leases ",
            $tail
        )
    };
}
const SELECT_DAEMON_BY_ID: &str = select_daemons!("WHERE id = $1");
const SELECT_DAEMONS_BY_ID_ORDER: &str = select_daemons!("ORDER BY id");
const SELECT_LEASE_BY_ROBOT: &str = select_leases!("WHERE robot = $1");
const SELECT_LEASES_BY_ROBOT_ORDER: &str = select_leases!("ORDER BY robot");

/// A daemon row as stored.
#[derive(sqlx::FromRow)]
struct DaemonRow {
    id: String,
    address: String,
    version: String,
    sim_robot: String,
    started_ms: i64,
    heartbeat_ms: i64,
    stopped_ms: Option<i64>,
}

impl From<DaemonRow> for DaemonRecord {
    fn from(r: DaemonRow) -> Self {
        Self {
            id: r.id,
            address: r.address,
            version: r.version,
            sim_robot: r.sim_robot,
            started_ms: r.started_ms,
            heartbeat_ms: r.heartbeat_ms,
            stopped_ms: r.stopped_ms,
        }
    }
}

/// A lease row as stored.
#[derive(sqlx::FromRow)]
struct LeaseRow {
    robot: String,
    daemon_id: String,
    epoch: i64,
    acquired_ms: i64,
    expires_ms: i64,
    link: String,
    link_ms: i64,
}

impl From<LeaseRow> for LeaseRecord {
    fn from(r: LeaseRow) -> Self {
        Self {
            robot: r.robot,
            daemon_id: r.daemon_id,
            epoch: r.epoch,
            acquired_ms: r.acquired_ms,
            expires_ms: r.expires_ms,
            link: r.link,
            link_ms: r.link_ms,
        }
    }
}

impl Storage {
    /// Registers daemon `d` (its heartbeat = its start) unless a daemon
    /// with the same id is up (a heartbeat within `timeout_ms` of
    /// `d.started_ms`, not stopped): then nothing changes and that
    /// daemon's row is returned. A registration releases the leases a
    /// previous run of the same id left (that run is down).
    pub async fn register_daemon(
        &self,
        d: &DaemonRecord,
        timeout_ms: i64,
    ) -> Result<Option<DaemonRecord>> {
        with_pool!(self, pool => {
            let mut tx = pool.begin().await?;
            let r = sqlx::query(
                "INSERT INTO daemons (id, address, version, sim_robot, started_ms, heartbeat_ms, stopped_ms)
                 VALUES ($1, $2, $3, $4, $5, $5, NULL)
                 ON CONFLICT (id) DO UPDATE SET
                    address = excluded.address, version = excluded.version,
                    sim_robot = excluded.sim_robot, started_ms = excluded.started_ms,
                    heartbeat_ms = excluded.heartbeat_ms, stopped_ms = NULL
                 WHERE daemons.stopped_ms IS NOT NULL OR daemons.heartbeat_ms < $6",
            )
            .bind(&d.id)
            .bind(&d.address)
            .bind(&d.version)
            .bind(&d.sim_robot)
            .bind(d.started_ms)
            .bind(d.started_ms - timeout_ms)
            .execute(&mut *tx)
            .await?;
            if r.rows_affected() == 0 {
                let row: Option<DaemonRow> = sqlx::query_as(SELECT_DAEMON_BY_ID)
                    .bind(&d.id)
                    .fetch_optional(&mut *tx)
                    .await?;
                tx.rollback().await?;
                return Ok(row.map(DaemonRecord::from));
            }
            sqlx::query("UPDATE robot_leases SET daemon_id = '', expires_ms = 0 WHERE daemon_id = $1")
                .bind(&d.id)
                .execute(&mut *tx)
                .await?;
            tx.commit().await?;
            Ok(None)
        })
    }

    /// One heartbeat of daemon `id` at `now_ms`, in one transaction: its
    /// row's heartbeat, every lease it holds renewed until
    /// `lease_until_ms`, and the link figures `links` (robot, JSON)
    /// published on the leases it still holds. Returns the robots whose
    /// leases it still holds.
    pub async fn heartbeat(
        &self,
        id: &str,
        now_ms: i64,
        lease_until_ms: i64,
        links: &[(String, String)],
    ) -> Result<Vec<String>> {
        with_pool!(self, pool => {
            let mut tx = pool.begin().await?;
            sqlx::query("UPDATE daemons SET heartbeat_ms = $1 WHERE id = $2")
                .bind(now_ms)
                .bind(id)
                .execute(&mut *tx)
                .await?;
            let robots: Vec<String> = sqlx::query_scalar(
                "UPDATE robot_leases SET expires_ms = $1 WHERE daemon_id = $2 RETURNING robot",
            )
            .bind(lease_until_ms)
            .bind(id)
            .fetch_all(&mut *tx)
            .await?;
            for (robot, link) in links.iter().filter(|(r, _)| robots.contains(r)) {
                sqlx::query(
                    "UPDATE robot_leases SET link = $1, link_ms = $2 WHERE robot = $3 AND daemon_id = $4",
                )
                .bind(link)
                .bind(now_ms)
                .bind(robot)
                .bind(id)
                .execute(&mut *tx)
                .await?;
            }
            tx.commit().await?;
            Ok(robots)
        })
    }

    /// Marks daemon `id` stopped at `now_ms` and releases its leases (a
    /// graceful stop), in one transaction.
    pub async fn stop_daemon(&self, id: &str, now_ms: i64) -> Result<()> {
        with_pool!(self, pool => {
            let mut tx = pool.begin().await?;
            sqlx::query("UPDATE daemons SET stopped_ms = $1 WHERE id = $2")
                .bind(now_ms)
                .bind(id)
                .execute(&mut *tx)
                .await?;
            sqlx::query(
                "UPDATE robot_leases SET daemon_id = '', expires_ms = 0 WHERE daemon_id = $1",
            )
            .bind(id)
            .execute(&mut *tx)
            .await?;
            tx.commit().await?;
            Ok(())
        })
    }

    /// Every registered daemon, by id.
    pub async fn list_daemons(&self) -> Result<Vec<DaemonRecord>> {
        let rows: Vec<DaemonRow> = with_pool!(self, pool => {
            sqlx::query_as(SELECT_DAEMONS_BY_ID_ORDER).fetch_all(pool).await?
        });
        Ok(rows.into_iter().map(DaemonRecord::from).collect())
    }

    /// One daemon.
    pub async fn get_daemon(&self, id: &str) -> Result<Option<DaemonRecord>> {
        let row: Option<DaemonRow> = with_pool!(self, pool => {
            sqlx::query_as(SELECT_DAEMON_BY_ID)
                .bind(id)
                .fetch_optional(pool)
                .await?
        });
        Ok(row.map(DaemonRecord::from))
    }

    /// Takes `robot`'s lease for daemon `id` until `expires_ms`, in one
    /// statement: when it is free (never taken, released, or expired at
    /// `now_ms`), or already this daemon's (then renewed, same epoch). A
    /// new holder gets the previous epoch + 1.
    pub async fn acquire_lease(
        &self,
        robot: &str,
        id: &str,
        now_ms: i64,
        expires_ms: i64,
    ) -> Result<LeaseTaken> {
        // A lease released between the refused upsert and the read is
        // tried again (twice at most: a third race is a busy robot).
        for _ in 0..3 {
            let epoch: Option<i64> = with_pool!(self, pool => {
                sqlx::query_scalar(
                    "INSERT INTO robot_leases (robot, daemon_id, epoch, acquired_ms, expires_ms)
                     VALUES ($1, $2, 1, $3, $4)
                     ON CONFLICT (robot) DO UPDATE SET
                        epoch = CASE WHEN robot_leases.daemon_id = excluded.daemon_id
                                     THEN robot_leases.epoch ELSE robot_leases.epoch + 1 END,
                        acquired_ms = CASE WHEN robot_leases.daemon_id = excluded.daemon_id
                                     THEN robot_leases.acquired_ms ELSE excluded.acquired_ms END,
                        daemon_id = excluded.daemon_id,
                        expires_ms = excluded.expires_ms
                     WHERE robot_leases.daemon_id = excluded.daemon_id
                        OR robot_leases.daemon_id = ''
                        OR robot_leases.expires_ms < excluded.acquired_ms
                     RETURNING epoch",
                )
                .bind(robot)
                .bind(id)
                .bind(now_ms)
                .bind(expires_ms)
                .fetch_optional(pool)
                .await?
            });
            if let Some(epoch) = epoch {
                return Ok(LeaseTaken::Held(epoch));
            }
            if let Some(l) = self.get_lease(robot).await?
                && l.is_held(now_ms)
                && l.daemon_id != id
            {
                return Ok(LeaseTaken::Elsewhere(l));
            }
        }
        Err(super::StorageError::Corrupt(format!(
            "the lease of robot `{robot}` changed hands three times while taking it"
        )))
    }

    /// Releases `robot`'s lease if daemon `id` holds it (the epoch stays,
    /// so the next holder's is higher).
    pub async fn release_lease(&self, robot: &str, id: &str) -> Result<bool> {
        let n = with_pool!(self, pool => {
            sqlx::query(
                "UPDATE robot_leases SET daemon_id = '', expires_ms = 0 WHERE robot = $1 AND daemon_id = $2",
            )
            .bind(robot)
            .bind(id)
            .execute(pool)
            .await?
            .rows_affected()
        });
        Ok(n > 0)
    }

    /// One robot's lease row.
    pub async fn get_lease(&self, robot: &str) -> Result<Option<LeaseRecord>> {
        let row: Option<LeaseRow> = with_pool!(self, pool => {
            sqlx::query_as(SELECT_LEASE_BY_ROBOT)
                .bind(robot)
                .fetch_optional(pool)
                .await?
        });
        Ok(row.map(LeaseRecord::from))
    }

    /// Every lease row, by robot.
    pub async fn list_leases(&self) -> Result<Vec<LeaseRecord>> {
        let rows: Vec<LeaseRow> = with_pool!(self, pool => {
            sqlx::query_as(SELECT_LEASES_BY_ROBOT_ORDER).fetch_all(pool).await?
        });
        Ok(rows.into_iter().map(LeaseRecord::from).collect())
    }

    /// Marks as `aborted` the sessions left without an end by daemon `id`
    /// (a previous run of it), by sessions from before 0006 (no daemon),
    /// and by daemons that are down at `now_ms` (stopped, or no heartbeat
    /// within `timeout_ms`: killed); returns how many.
    pub async fn abort_orphaned_sessions(
        &self,
        id: &str,
        now_ms: i64,
        timeout_ms: i64,
    ) -> Result<u64> {
        Ok(with_pool!(self, pool => {
            sqlx::query(
                "UPDATE sessions SET ended_ms = $1, final_state = 'aborted'
                 WHERE ended_ms IS NULL AND (daemon_id = $2 OR daemon_id = ''
                    OR daemon_id NOT IN (SELECT id FROM daemons
                                         WHERE stopped_ms IS NULL AND heartbeat_ms >= $3))",
            )
            .bind(now_ms)
            .bind(id)
            .bind(now_ms - timeout_ms)
            .execute(pool)
            .await?
            .rows_affected()
        }))
    }
}

/// Scenarios run on both engines by `engine_tests`.
#[cfg(test)]
pub(super) mod tests {
    use super::*;

    fn daemon(id: &str, at: i64) -> DaemonRecord {
        DaemonRecord {
            id: id.into(),
            address: format!("http://{id}:50051"),
            version: "0.1.0".into(),
            sim_robot: String::new(),
            started_ms: at,
            heartbeat_ms: at,
            stopped_ms: None,
        }
    }

    pub(in crate::storage) async fn a_lease_is_exclusive_until_it_expires_and_each_new_holder_gets_a_higher_epoch(
        s: Storage,
    ) {
        for id in ["a", "b"] {
            assert_eq!(
                s.register_daemon(&daemon(id, 1000), 5000)
                    .await
                    .expect("reg"),
                None
            );
        }
        assert_eq!(
            s.acquire_lease("arm", "a", 1000, 6000).await.expect("a"),
            LeaseTaken::Held(1)
        );
        // A renewal by the holder keeps its epoch.
        assert_eq!(
            s.acquire_lease("arm", "a", 2000, 7000).await.expect("a"),
            LeaseTaken::Held(1)
        );
        // B is refused until the lease expires (7000 ms), never before.
        for now in [2000, 6999, 7000] {
            match s
                .acquire_lease("arm", "b", now, now + 5000)
                .await
                .expect("b")
            {
                LeaseTaken::Elsewhere(l) => assert_eq!((l.daemon_id.as_str(), l.epoch), ("a", 1)),
                other => panic!("at {now}: {other:?}"),
            }
        }
        assert_eq!(
            s.acquire_lease("arm", "b", 7001, 12000).await.expect("b"),
            LeaseTaken::Held(2)
        );
        // A's renewals no longer reach it; B's release frees it at once.
        let links = [("arm".to_owned(), r#"{"connected":true}"#.to_owned())];
        assert!(
            s.heartbeat("a", 7002, 12002, &links)
                .await
                .expect("hb")
                .is_empty()
        );
        let l = s.get_lease("arm").await.expect("get").expect("row");
        assert_eq!((l.link.as_str(), l.link_ms), ("", 0), "not A's to publish");
        assert_eq!(
            s.heartbeat("b", 7002, 12002, &links).await.expect("hb"),
            ["arm"]
        );
        let l = s.get_lease("arm").await.expect("get").expect("row");
        assert_eq!((l.link.as_str(), l.link_ms), (links[0].1.as_str(), 7002));
        assert!(!s.release_lease("arm", "a").await.expect("release"));
        assert!(s.release_lease("arm", "b").await.expect("release"));
        assert_eq!(
            s.acquire_lease("arm", "a", 7003, 12003).await.expect("a"),
            LeaseTaken::Held(3)
        );
        s.close().await;
    }

    pub(in crate::storage) async fn an_id_in_use_by_a_live_daemon_is_refused_and_a_stopped_one_is_taken_again(
        s: Storage,
    ) {
        assert_eq!(
            s.register_daemon(&daemon("a", 1000), 5000)
                .await
                .expect("reg"),
            None
        );
        s.acquire_lease("arm", "a", 1000, 6000)
            .await
            .expect("lease");
        let live = s
            .register_daemon(&daemon("a", 3000), 5000)
            .await
            .expect("reg");
        assert_eq!(live.map(|d| d.started_ms), Some(1000));
        // Killed: after the timeout the id registers again, and the old
        // run's leases are released.
        assert_eq!(
            s.register_daemon(&daemon("a", 6001), 5000)
                .await
                .expect("reg"),
            None
        );
        assert_eq!(
            s.get_lease("arm").await.expect("get").map(|l| l.daemon_id),
            Some(String::new())
        );
        s.stop_daemon("a", 6002).await.expect("stop");
        let d = s.get_daemon("a").await.expect("get").expect("row");
        assert!(!d.is_up(6003, 5000));
        assert_eq!(
            s.register_daemon(&daemon("a", 6004), 5000)
                .await
                .expect("reg"),
            None
        );
        assert!(s.list_daemons().await.expect("list")[0].is_up(6005, 5000));
        s.close().await;
    }
}
