//! The fleet at a glance: every robot the caller may see, with its link
//! quality, the sessions on it and its last fault.

use crate::auth::Caller;
use crate::error::ServiceResult;
use crate::robots::{LinkQuality, RobotKind};
use crate::sessions::SessionView;
use crate::state::AppState;

/// One robot as the fleet view shows it.
#[derive(Debug, Clone)]
pub struct RobotStatus {
    /// Name.
    pub name: String,
    /// Simulated (true) or remote.
    pub simulated: bool,
    /// A link is open (remote robots).
    pub connected: bool,
    /// gRPC address of the daemon serving it.
    pub daemon: String,
    /// Link quality (remote robots).
    pub link: Option<LinkQuality>,
    /// The sessions on it (at most one for a remote robot).
    pub sessions: Vec<SessionView>,
    /// Last fault: (ms since the Unix epoch, what).
    pub last_fault: Option<(i64, String)>,
}

/// A snapshot of every robot `caller` may see, in the order of ListRobots.
pub async fn snapshot(state: &AppState, caller: &Caller) -> ServiceResult<Vec<RobotStatus>> {
    let robots = state.robots.list(&state.storage).await?;
    let live = state.sessions.all_live();
    let daemon = state.config.advertised();
    let mut out = Vec::with_capacity(robots.len());
    for r in robots.iter().filter(|r| caller.in_scope(&r.name)) {
        let (simulated, link) = match &r.kind {
            RobotKind::Simulated(_) => (true, None),
            RobotKind::Remote(slot) => (false, Some(slot.quality())),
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
            daemon: daemon.clone(),
            link,
            sessions: live
                .iter()
                .filter(|s| s.drives(&r.name))
                .map(|s| s.view())
                .collect(),
            last_fault,
        });
    }
    Ok(out)
}
