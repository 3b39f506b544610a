//! The fleet at a glance: every robot the caller may see, with the daemon
//! serving it, its link quality, the sessions on it and its last fault;
//! and every daemon on the database ([`daemons`]).
//!
//! With several daemons on one database, a remote robot is served by the
//! daemon holding its lease (`crate::nodes`): this daemon shows its own
//! link and sessions; for a robot another daemon serves, that daemon and
//! the link figures it last published on the lease (each heartbeat, so up
//! to one heartbeat old, the age of the newest state counted to now); ask
//! that daemon for its sessions. Each up daemon's built-in
//! simulated robot is listed with that daemon; stored simulated robots
//! run on every daemon, so they are shown as served by this one.

use crate::auth::Caller;
use crate::error::ServiceResult;
pub use crate::nodes::DaemonStatus;
use crate::robots::{LinkQuality, RobotKind};
use crate::sessions::SessionView;
use crate::state::AppState;
use crate::storage::{LeaseRecord, unix_ms};

/// The link figures another daemon published on `lease`, aged to now.
fn published_link(lease: &LeaseRecord) -> Option<LinkQuality> {
    let mut q: LinkQuality = serde_json::from_str(&lease.link).ok()?;
    let since = (unix_ms() - lease.link_ms).max(0) as f64 / 1000.0;
    q.last_state_age_s = q.last_state_age_s.map(|a| a + since);
    Some(q)
}

/// One robot as the fleet view shows it.
#[derive(Debug, Clone)]
pub struct RobotStatus {
    /// Name.
    pub name: String,
    /// Simulated (true) or remote.
    pub simulated: bool,
    /// A link is open (remote robots).
    pub connected: bool,
    /// gRPC address of the daemon serving it ('' for a remote robot no
    /// daemon serves).
    pub daemon: String,
    /// Id of that daemon ('' for none).
    pub daemon_id: String,
    /// Link quality (remote robots).
    pub link: Option<LinkQuality>,
    /// The sessions on it (at most one for a remote robot).
    pub sessions: Vec<SessionView>,
    /// Last fault: (ms since the Unix epoch, what).
    pub last_fault: Option<(i64, String)>,
}

/// A snapshot of every robot `caller` may see, in the order of ListRobots.
/// Then the built-in simulated robots of the other daemons that are up.
pub async fn snapshot(state: &AppState, caller: &Caller) -> ServiceResult<Vec<RobotStatus>> {
    let robots = state.robots.list(&state.storage).await?;
    let live = state.sessions.all_live();
    let node = &state.node;
    let leases = node.leases().await?;
    let daemons = node.daemons().await?;
    let address_of = |id: &str| {
        daemons
            .iter()
            .find(|d| d.record.id == id)
            .map(|d| d.record.address.clone())
            .unwrap_or_default()
    };
    let mut out = Vec::with_capacity(robots.len());
    for r in robots.iter().filter(|r| caller.in_scope(&r.name)) {
        let holder = leases.iter().find(|l| l.robot == r.name);
        let (daemon, daemon_id) = match (&r.kind, holder) {
            (RobotKind::Remote(_), Some(l)) if l.daemon_id != node.id() => {
                (address_of(&l.daemon_id), l.daemon_id.clone())
            }
            (RobotKind::Remote(slot), None) if !slot.connected() => (String::new(), String::new()),
            _ => (node.address().to_owned(), node.id().to_owned()),
        };
        let elsewhere = holder.filter(|l| l.daemon_id != node.id());
        let (simulated, link) = match (&r.kind, elsewhere) {
            (RobotKind::Simulated(_), _) => (true, None),
            (RobotKind::Remote(_), Some(l)) => (false, published_link(l)),
            (RobotKind::Remote(slot), None) => (false, Some(slot.quality())),
        };
        let link_fault = match &r.kind {
            RobotKind::Remote(slot) => slot.last_fault(),
            RobotKind::Simulated(_) => None,
        };
        let session_fault = state.sessions.last_fault(&r.name);
        let last_fault = match (link_fault, session_fault) {
            (Some(a), Some(b)) => Some(if a.0 >= b.0 { a } else { b }),
            (a, b) => a.or(b),
        };
        out.push(RobotStatus {
            name: r.name.clone(),
            simulated,
            connected: link.is_some_and(|l| l.connected),
            daemon,
            daemon_id,
            link,
            sessions: live
                .iter()
                .filter(|s| s.drives(&r.name))
                .map(|s| s.view())
                .collect(),
            last_fault,
        });
    }
    for d in daemons.iter().filter(|d| d.up && !d.this) {
        let name = &d.record.sim_robot;
        if name.is_empty() || !caller.in_scope(name) {
            continue;
        }
        out.push(RobotStatus {
            name: name.clone(),
            simulated: true,
            connected: false,
            daemon: d.record.address.clone(),
            daemon_id: d.record.id.clone(),
            link: None,
            sessions: Vec::new(),
            last_fault: None,
        });
    }
    Ok(out)
}

/// Every daemon registered on the database, by id, up or down.
pub async fn daemons(state: &AppState) -> ServiceResult<Vec<DaemonStatus>> {
    state.node.daemons().await
}
