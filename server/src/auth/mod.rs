//! Access control: who calls (API tokens with roles, optionally limited
//! to named robots), what each RPC needs, and the audit trail.
//!
//! | file | what |
//! |---|---|
//! | `rules.rs` | the one table: every RPC's required role and whether it is audited |
//! | `tokens.rs` | [`Tokens`]: create, verify (constant time), revoke, list |
//! | `layer.rs` | the tower layer that authenticates every call and audits changes |
//! | `audit.rs` | [`AuditLog`]: entries to SQLite, batched, off the request path |
//!
//! Every call carries a [`Caller`] in its request extensions once the layer
//! let it through: handlers check what only they know (the robot a call
//! concerns, a session's owner) with [`Caller::require_robot`] and
//! [`Caller::require_control`]. With `--auth off` every caller is
//! `anonymous` with the admin role: the daemon trusts its network (the
//! default on a loopback address only).

mod audit;
mod layer;
mod rules;
mod tokens;

use std::sync::{Arc, Mutex};

pub use audit::AuditLog;
pub use layer::{Auth, AuthLayer, AuthMode, authorize, code_name};
pub use rules::{Need, Rule, rule, rules};
pub use tokens::{MAX_LIFETIME_S as MAX_TOKEN_LIFETIME_S, TOKEN_PREFIX, Tokens};

use crate::error::{ServiceError, ServiceResult};
use crate::sync::Locked;

/// What a token may do (see `motion.v1.Role`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Role {
    /// Read, list, watch, events, fleet.
    Viewer,
    /// Viewer plus demonstrations, patterns, fits, sessions, groups, feeds.
    Operator,
    /// Everything.
    Admin,
    /// Only its own robot's `RobotService.Link`.
    Robot,
}

impl Role {
    /// The stored and shown name.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Viewer => "viewer",
            Self::Operator => "operator",
            Self::Admin => "admin",
            Self::Robot => "robot",
        }
    }

    /// Parses a stored or typed name.
    pub fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "viewer" => Self::Viewer,
            "operator" => Self::Operator,
            "admin" => Self::Admin,
            "robot" => Self::Robot,
            _ => return None,
        })
    }

    /// Whether this role may call an RPC that needs `need`.
    pub fn satisfies(self, need: Need) -> bool {
        match need {
            Need::Open => true,
            Need::Link => matches!(self, Self::Robot | Self::Admin),
            Need::Viewer => matches!(self, Self::Viewer | Self::Operator | Self::Admin),
            Need::Operator => matches!(self, Self::Operator | Self::Admin),
            Need::Admin => self == Self::Admin,
        }
    }
}

/// What the handler noted for the audit entry of its call.
#[derive(Debug, Default, Clone)]
pub(crate) struct AuditNote {
    pub(crate) target: String,
    pub(crate) robot: String,
    pub(crate) detail: String,
}

/// Identity of an authenticated call (in its request extensions).
#[derive(Debug, Clone)]
pub struct Caller {
    /// Token name, or `anonymous` with auth off.
    pub identity: String,
    /// Role.
    pub role: Role,
    /// Robots the token is limited to (empty: all).
    pub robots: Vec<String>,
    /// The client's address.
    pub peer: String,
    pub(crate) note: Arc<Mutex<AuditNote>>,
}

/// The identity of every caller when auth is off.
pub const ANONYMOUS: &str = "anonymous";

impl Caller {
    /// A caller with auth off: `anonymous`, admin, every robot.
    pub fn anonymous(peer: String) -> Self {
        Self {
            identity: ANONYMOUS.into(),
            role: Role::Admin,
            robots: Vec::new(),
            peer,
            note: Arc::default(),
        }
    }

    /// A caller of a verified token.
    pub fn token(identity: String, role: Role, robots: Vec<String>, peer: String) -> Self {
        Self {
            identity,
            role,
            robots,
            peer,
            note: Arc::default(),
        }
    }

    /// Whether the caller may see or act on `robot`.
    pub fn in_scope(&self, robot: &str) -> bool {
        self.robots.is_empty() || self.robots.iter().any(|r| r == robot)
    }

    /// PERMISSION_DENIED naming the robot when it is outside the token's
    /// robots.
    pub fn require_robot(&self, robot: &str) -> ServiceResult<()> {
        if self.in_scope(robot) {
            return Ok(());
        }
        Err(ServiceError::PermissionDenied(format!(
            "token `{}` is limited to robot(s) {}; `{robot}` is not one of them",
            self.identity,
            self.robots.join(", ")
        )))
    }

    /// Only a session's owner (or an admin) may control it: anyone else
    /// gets FAILED_PRECONDITION naming the owner.
    pub fn require_control(&self, session: &str, owner: &str) -> ServiceResult<()> {
        if self.identity == owner || self.role == Role::Admin {
            return Ok(());
        }
        Err(ServiceError::FailedPrecondition(format!(
            "session `{session}` belongs to `{owner}`; only its owner or an admin may control it (start with take_over to take the robot over)"
        )))
    }

    /// Notes what the call acts on, for its audit entry.
    pub fn note(&self, target: impl Into<String>, robot: &str) {
        let mut n = self.note.locked();
        n.target = target.into();
        n.robot = robot.into();
    }

    /// Adds detail to the call's audit entry.
    pub fn note_detail(&self, detail: impl Into<String>) {
        self.note.locked().detail = detail.into();
    }
}

/// The caller of a request the auth layer let through (INTERNAL if the
/// layer is missing: a wiring bug, never a client's fault).
pub fn caller<T>(request: &tonic::Request<T>) -> ServiceResult<Caller> {
    request
        .extensions()
        .get::<Caller>()
        .cloned()
        .ok_or_else(|| {
            ServiceError::Internal("no caller on the request (auth layer missing)".into())
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn roles_satisfy_what_they_include() {
        use Need::*;
        let table = [
            (Role::Viewer, [true, true, false, false, false]),
            (Role::Operator, [true, true, true, false, false]),
            (Role::Admin, [true, true, true, true, true]),
            (Role::Robot, [true, false, false, false, true]),
        ];
        for (role, expect) in table {
            for (need, want) in [Open, Viewer, Operator, Admin, Link]
                .into_iter()
                .zip(expect)
            {
                assert_eq!(role.satisfies(need), want, "{role:?} for {need:?}");
            }
            assert_eq!(Role::parse(role.as_str()), Some(role));
        }
        assert_eq!(Role::parse("root"), None);
    }

    #[test]
    fn scope_and_ownership() {
        let c = Caller::token(
            "alice".into(),
            Role::Operator,
            vec!["arm".into()],
            "p".into(),
        );
        assert!(c.require_robot("arm").is_ok());
        let e = c.require_robot("leg").unwrap_err().to_string();
        assert!(e.contains("`leg`") && e.contains("arm"), "{e}");
        assert!(c.require_control("s1", "alice").is_ok());
        let e = c.require_control("s1", "bob").unwrap_err().to_string();
        assert!(e.contains("belongs to `bob`"), "{e}");
        let admin = Caller::token("root".into(), Role::Admin, vec![], "p".into());
        assert!(admin.require_control("s1", "bob").is_ok());
        assert!(admin.require_robot("anything").is_ok());
    }
}
