//! Several daemons on one database: this daemon's registration and
//! heartbeat, and the robot leases that keep a remote robot served by one
//! daemon at a time (see `ARCHITECTURE.md`, "Several daemons").
//!
//! A [`Node`] is this daemon as the others see it: a row in `daemons`
//! refreshed every heartbeat, and a lease row per remote robot it serves.
//! Whatever serves a robot here (its link, a session driving it) holds a
//! [`LeaseGuard`]; the first guard takes the lease in the database (one
//! statement: free, expired or already ours), the heartbeat renews every
//! lease this daemon holds, and the last guard to drop releases it. A
//! daemon that is killed renews nothing: its leases expire after the
//! daemons' timeout, and not before.
//!
//! A daemon that is alive but cut off from the database fences itself:
//! each held robot has a [`LeaseFence`], opened until
//! [`fence_window`](Node::fence_window) after the start of the last
//! database call that took or renewed its lease. The RT thread driving the
//! robot checks it at every tick and holds (cause `lease_expired`, nothing
//! sent) once it has run out, before any other daemon can see the lease as
//! expired; a later renewal of the same lease reopens it.

use std::collections::HashMap;
use std::sync::Arc;
use std::time::{Duration, Instant};

use motion_engine::LeaseFence;

use crate::error::{ServiceError, ServiceResult};
use crate::storage::{DaemonRecord, LeaseRecord, LeaseTaken, Storage, unix_ms};

/// The metadata key (response trailer) naming the gRPC address of the
/// daemon that serves a robot or session, on refusals that say another
/// daemon serves it; clients redirect there.
pub const SERVED_BY_KEY: &str = "motion-served-by";
/// The metadata key with that daemon's id.
pub const SERVED_BY_ID_KEY: &str = "motion-served-by-id";

/// How this daemon takes part in the fleet.
#[derive(Debug, Clone, PartialEq)]
pub struct NodeSettings {
    /// This daemon's id.
    pub id: String,
    /// The gRPC address clients use for it.
    pub address: String,
    /// Its built-in simulated robot ('' for none).
    pub sim_robot: String,
    /// Time between heartbeats.
    pub heartbeat: Duration,
    /// A daemon without a heartbeat for this long is down; a lease not
    /// renewed for this long expires.
    pub timeout: Duration,
}

/// This daemon in the fleet (cheap to share: `Arc<Node>`).
#[derive(Debug)]
pub struct Node {
    settings: NodeSettings,
    storage: Storage,
    /// Robot → local holders (links and sessions) and its fence. The async
    /// mutex is held across the database call that takes, renews or
    /// releases a lease, so those never interleave for one robot (a lease
    /// taken while a heartbeat is in flight is not mistaken for a lost one).
    held: tokio::sync::Mutex<HashMap<String, Held>>,
}

/// One robot this daemon serves.
#[derive(Debug)]
struct Held {
    /// Local holders.
    count: usize,
    /// Until when its RT thread may drive it.
    fence: Arc<LeaseFence>,
    /// A heartbeat found the lease taken by another daemon: the fence is
    /// closed for good, and the next hold asks the database again.
    lost: bool,
    /// The lease's epoch in the database (the fencing token setpoints
    /// carry: it grows with every daemon that takes the robot).
    epoch: u64,
}

/// A daemon as the fleet view shows it.
#[derive(Debug, Clone, PartialEq)]
pub struct DaemonStatus {
    /// Its registration.
    pub record: DaemonRecord,
    /// Up: not stopped, heartbeat within the timeout.
    pub up: bool,
    /// Age of its newest heartbeat, s (this daemon's clock).
    pub heartbeat_age_s: f64,
    /// It is the daemon answering.
    pub this: bool,
}

impl Node {
    /// Registers this daemon (see [`Storage::register_daemon`]); refused
    /// with FAILED_PRECONDITION when a daemon with the same id is up.
    pub async fn register(storage: Storage, settings: NodeSettings) -> ServiceResult<Arc<Self>> {
        let now = unix_ms();
        let record = DaemonRecord {
            id: settings.id.clone(),
            address: settings.address.clone(),
            version: env!("CARGO_PKG_VERSION").to_owned(),
            sim_robot: settings.sim_robot.clone(),
            started_ms: now,
            heartbeat_ms: now,
            stopped_ms: None,
        };
        let timeout_ms = settings.timeout.as_millis() as i64;
        if let Some(other) = storage.register_daemon(&record, timeout_ms).await? {
            return Err(ServiceError::FailedPrecondition(format!(
                "daemon id `{}` is in use by a running daemon at {} (heartbeat {} ms ago); give this one another --daemon-id, or wait {} s after that one died",
                other.id,
                other.address,
                now - other.heartbeat_ms,
                settings.timeout.as_secs_f64()
            )));
        }
        Ok(Arc::new(Self {
            settings,
            storage,
            held: tokio::sync::Mutex::default(),
        }))
    }

    /// This daemon's id.
    pub fn id(&self) -> &str {
        &self.settings.id
    }

    /// The address clients use for this daemon.
    pub fn address(&self) -> &str {
        &self.settings.address
    }

    fn timeout_ms(&self) -> i64 {
        self.settings.timeout.as_millis() as i64
    }

    /// How long a take or renewal lets this daemon drive a robot, counted
    /// from the start of the database call: three quarters of the timeout.
    /// The quarter left covers the call's own latency as seen by the others
    /// and clock skew between the daemons' hosts (the others judge expiry
    /// by their wall clock against `expires_ms`); hosts must be in sync to
    /// well within it (NTP: milliseconds; the default timeout 5 s leaves
    /// 1.25 s).
    pub fn fence_window(&self) -> Duration {
        self.settings.timeout.mul_f64(0.75)
    }

    /// The fence of `robot` and its lease's epoch while this daemon holds
    /// its lease.
    pub async fn lease(&self, robot: &str) -> Option<(Arc<LeaseFence>, u64)> {
        self.held
            .lock()
            .await
            .get(robot)
            .map(|h| (h.fence.clone(), h.epoch))
    }

    /// Serves `robot` here: takes its lease unless this daemon holds it
    /// already. [`ServiceError::ServedElsewhere`] when another daemon
    /// holds it and it has not expired.
    pub async fn hold(self: &Arc<Self>, robot: &str) -> ServiceResult<LeaseGuard> {
        let mut held = self.held.lock().await;
        let epoch = if let Some(h) = held.get_mut(robot)
            && !h.lost
        {
            h.count += 1;
            h.epoch
        } else {
            let started = Instant::now();
            let now = unix_ms();
            let epoch = match self
                .storage
                .acquire_lease(robot, self.id(), now, now + self.timeout_ms())
                .await?
            {
                LeaseTaken::Held(epoch) => {
                    tracing::info!(%robot, epoch, "robot lease taken");
                    // Epochs start at 1 and only grow.
                    u64::try_from(epoch).unwrap_or_default()
                }
                LeaseTaken::Elsewhere(lease) => {
                    drop(held);
                    return Err(self.elsewhere(format!("robot `{robot}`"), &lease).await);
                }
            };
            // A lease lost earlier and taken again: a new fence (the old
            // sessions keep the closed one), the old holders still count.
            let fence = Arc::new(LeaseFence::until(started + self.fence_window()));
            let count = held.get(robot).map_or(0, |h| h.count) + 1;
            held.insert(
                robot.to_owned(),
                Held {
                    count,
                    fence,
                    lost: false,
                    epoch,
                },
            );
            epoch
        };
        Ok(LeaseGuard {
            node: self.clone(),
            robot: robot.to_owned(),
            epoch,
        })
    }

    /// The refusal for `what`, served by the holder of `lease`.
    async fn elsewhere(&self, what: String, lease: &LeaseRecord) -> ServiceError {
        self.served_by(what, &lease.daemon_id).await
    }

    /// The refusal for `what`, served by daemon `daemon_id` (its address
    /// read from the registry).
    pub async fn served_by(&self, what: String, daemon_id: &str) -> ServiceError {
        let address = match self.storage.get_daemon(daemon_id).await {
            Ok(Some(d)) => d.address,
            Ok(None) => String::new(),
            Err(e) => {
                tracing::warn!(error = %e, "cannot read the daemon registry");
                String::new()
            }
        };
        ServiceError::ServedElsewhere {
            what,
            daemon: daemon_id.to_owned(),
            address,
            note: "",
        }
    }

    /// [`ServiceError::ServedElsewhere`] when another daemon holds
    /// `robot`'s lease (for what must not happen under another daemon's
    /// feet, such as removing the robot).
    pub async fn refuse_if_elsewhere(&self, robot: &str) -> ServiceResult<()> {
        match self.storage.get_lease(robot).await? {
            Some(l) if l.is_held(unix_ms()) && l.daemon_id != self.id() => {
                Err(self.elsewhere(format!("robot `{robot}`"), &l).await)
            }
            _ => Ok(()),
        }
    }

    /// Whether daemon `id` is up now (another daemon's sessions left
    /// without an end are live only while it is).
    pub async fn is_up(&self, id: &str) -> ServiceResult<bool> {
        Ok(self
            .storage
            .get_daemon(id)
            .await?
            .is_some_and(|d| d.is_up(unix_ms(), self.timeout_ms())))
    }

    /// Every lease held now, by any daemon.
    pub async fn leases(&self) -> ServiceResult<Vec<LeaseRecord>> {
        let now = unix_ms();
        Ok(self
            .storage
            .list_leases()
            .await?
            .into_iter()
            .filter(|l| l.is_held(now))
            .collect())
    }

    /// Every registered daemon, with whether it is up.
    pub async fn daemons(&self) -> ServiceResult<Vec<DaemonStatus>> {
        let now = unix_ms();
        Ok(self
            .storage
            .list_daemons()
            .await?
            .into_iter()
            .map(|d| DaemonStatus {
                up: d.is_up(now, self.timeout_ms()),
                heartbeat_age_s: (now - d.heartbeat_ms).max(0) as f64 / 1000.0,
                this: d.id == self.settings.id,
                record: d,
            })
            .collect())
    }

    /// Marks the sessions of down daemons `aborted`; `at_start`, also the
    /// ones an earlier run of this daemon's id left without an end (never
    /// later: those are this run's own).
    pub async fn abort_orphaned_sessions(&self, at_start: bool) -> ServiceResult<u64> {
        // '' names no daemon beyond the pre-0006 rows, which go anyway.
        let earlier_run = if at_start { self.id() } else { "" };
        Ok(self
            .storage
            .abort_orphaned_sessions(earlier_run, unix_ms(), self.timeout_ms())
            .await?)
    }

    /// One heartbeat: this daemon's row and its leases renewed, and their
    /// fences moved on. A lease this daemon holds that the database no
    /// longer gives it (the heartbeat came later than the timeout and
    /// another daemon took the robot) has its fence closed at once and is
    /// logged as an error. A failed heartbeat renews nothing: the fences
    /// run out by themselves.
    ///
    /// `links` (robot, JSON of its link figures) are published on the
    /// leases this daemon still holds, so every daemon's fleet view shows
    /// them.
    ///
    /// The call is bounded by the fence window: a database that drops
    /// packets silently would otherwise keep the lease map locked (and
    /// every take and release waiting) until TCP gives up.
    pub async fn beat(&self, links: &[(String, String)]) -> ServiceResult<()> {
        let mut held = self.held.lock().await;
        let started = Instant::now();
        let now = unix_ms();
        let renewed = tokio::time::timeout(
            self.fence_window(),
            self.storage
                .heartbeat(self.id(), now, now + self.timeout_ms(), links),
        )
        .await
        .map_err(|_| {
            ServiceError::Internal(format!(
                "the heartbeat took longer than the fence window ({} s)",
                self.fence_window().as_secs_f64()
            ))
        })??;
        let until = started + self.fence_window();
        for (robot, h) in held.iter_mut() {
            if renewed.contains(robot) {
                h.fence.renew(until);
            } else if !h.lost {
                h.lost = true;
                h.fence.close();
                tracing::error!(%robot, "robot lease lost: another daemon took it after a late heartbeat; its session holds");
            }
        }
        Ok(())
    }

    /// Beats every heartbeat period until the task is aborted, publishing
    /// what `links` returns then (see [`beat`](Self::beat)); also sweeps
    /// the sessions of daemons that went down.
    pub fn spawn_heartbeat(
        self: &Arc<Self>,
        links: impl Fn() -> Vec<(String, String)> + Send + 'static,
    ) -> AbortOnDrop {
        let node = self.clone();
        AbortOnDrop(tokio::spawn(async move {
            let mut every = tokio::time::interval(node.settings.heartbeat);
            every.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
            loop {
                every.tick().await;
                if let Err(e) = node.beat(&links()).await {
                    tracing::warn!(error = %e, "heartbeat failed");
                }
                match node.abort_orphaned_sessions(false).await {
                    Ok(0) => {}
                    Ok(n) => tracing::warn!(
                        sessions = n,
                        "sessions of a daemon that went down: marked aborted"
                    ),
                    Err(e) => tracing::warn!(error = %e, "cannot mark orphaned sessions"),
                }
            }
        }))
    }

    /// A graceful stop: this daemon marked stopped, its leases released.
    pub async fn stop(&self) {
        if let Err(e) = self.storage.stop_daemon(self.id(), unix_ms()).await {
            tracing::warn!(error = %e, "cannot mark this daemon stopped");
        }
    }

    async fn release(&self, robot: String) {
        let mut held = self.held.lock().await;
        if let Some(h) = held.get_mut(&robot)
            && h.count > 1
        {
            h.count -= 1;
            return;
        }
        if let Some(h) = held.remove(&robot) {
            // Nothing here drives it any more; closed all the same.
            h.fence.close();
        }
        match self.storage.release_lease(&robot, self.id()).await {
            Ok(_) => tracing::info!(%robot, "robot lease released"),
            Err(e) => {
                tracing::warn!(%robot, error = %e, "cannot release a robot lease (it expires)")
            }
        }
    }
}

/// A local hold on a robot's lease; the last one dropped releases it (in a
/// task; without a runtime, as when the daemon is torn down, the lease
/// simply expires).
#[derive(Debug)]
pub struct LeaseGuard {
    node: Arc<Node>,
    robot: String,
    epoch: u64,
}

impl LeaseGuard {
    /// The lease's epoch when this hold was taken (the fencing token
    /// setpoints carry).
    pub fn epoch(&self) -> u64 {
        self.epoch
    }
}

impl Drop for LeaseGuard {
    fn drop(&mut self) {
        if let Ok(rt) = tokio::runtime::Handle::try_current() {
            let (node, robot) = (self.node.clone(), std::mem::take(&mut self.robot));
            rt.spawn(async move { node.release(robot).await });
        }
    }
}

/// A task aborted when this drops (the heartbeat stops with `serve`,
/// however it ends).
#[derive(Debug)]
pub struct AbortOnDrop(tokio::task::JoinHandle<()>);

impl Drop for AbortOnDrop {
    fn drop(&mut self) {
        self.0.abort();
    }
}

/// A generated daemon id: `d-` and 12 hex digits from the OS's random
/// source.
pub fn generated_id() -> String {
    let mut bytes = [0u8; 6];
    if getrandom::fill(&mut bytes).is_err() {
        let t = unix_ms().to_le_bytes();
        bytes.copy_from_slice(&t[..6]);
    }
    let hex: String = bytes.iter().map(|b| format!("{b:02x}")).collect();
    format!("d-{hex}")
}

#[cfg(test)]
mod tests {
    use super::*;

    async fn node(storage: &Storage, id: &str) -> Arc<Node> {
        Node::register(
            storage.clone(),
            NodeSettings {
                id: id.into(),
                address: format!("http://{id}"),
                sim_robot: String::new(),
                heartbeat: Duration::from_millis(100),
                timeout: Duration::from_millis(400),
            },
        )
        .await
        .expect("register")
    }

    #[tokio::test]
    async fn a_lease_lost_to_another_daemon_closes_the_fence_and_the_next_hold_asks_again() {
        let dir = tempfile::tempdir().expect("tempdir");
        let storage = Storage::open(&dir.path().join("n.db")).await.expect("open");
        let a = node(&storage, "a").await;
        let guard = a.hold("arm").await.expect("a takes arm");
        let (fence, _) = a.lease("arm").await.expect("a fence");
        assert!(fence.is_open());
        a.beat(&[]).await.expect("beat");
        assert!(fence.is_open(), "renewed");
        // B takes the row behind A's back, as after a late heartbeat: at
        // B's time (10 s on), A's lease has expired in the database.
        let later = unix_ms() + 10_000;
        assert_eq!(
            storage
                .acquire_lease("arm", "b", later, later + 60_000)
                .await
                .expect("b"),
            LeaseTaken::Held(2)
        );
        a.beat(&[]).await.expect("beat");
        assert!(!fence.is_open(), "lost: closed at A's next heartbeat");
        // A's next hold asks the database, which names B.
        match a.hold("arm").await {
            Err(ServiceError::ServedElsewhere { daemon, .. }) => assert_eq!(daemon, "b"),
            other => panic!("{other:?}"),
        }
        // Once B lets go, A takes it again with a new fence (the old one
        // stays closed for the sessions that had it).
        assert!(storage.release_lease("arm", "b").await.expect("release"));
        let again = a.hold("arm").await.expect("a takes arm again");
        let (renewed, _) = a.lease("arm").await.expect("fence");
        assert!(renewed.is_open() && !fence.is_open());
        assert!(!Arc::ptr_eq(&renewed, &fence));
        drop((guard, again));
    }
}
