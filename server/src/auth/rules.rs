//! The access table: every RPC of the daemon, the role it needs and
//! whether it changes something (and is therefore audited). A method
//! missing here is refused (fail closed); a test checks that every method
//! of every served service has a row.

/// What a call needs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Need {
    /// Nothing: health checks and reflection (probes, discovery).
    Open,
    /// A viewer, operator or admin token.
    Viewer,
    /// An operator or admin token.
    Operator,
    /// An admin token.
    Admin,
    /// A robot token (bound to the robot it links as) or an admin token.
    Link,
}

/// One row of the table.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Rule {
    /// What the call needs.
    pub need: Need,
    /// It changes something: audited.
    pub audited: bool,
}

const fn r(need: Need, audited: bool) -> Rule {
    Rule { need, audited }
}

use Need::{Admin, Link, Operator, Viewer};

/// Every `motion.v1` method: (service, method, rule).
const RULES: &[(&str, &str, Rule)] = &[
    (
        "DemonstrationService",
        "UploadDemonstration",
        r(Operator, true),
    ),
    ("DemonstrationService", "GetDemonstration", r(Viewer, false)),
    (
        "DemonstrationService",
        "ListDemonstrations",
        r(Viewer, false),
    ),
    (
        "DemonstrationService",
        "DeleteDemonstration",
        r(Operator, true),
    ),
    ("PatternService", "FitPattern", r(Operator, true)),
    ("PatternService", "GetPattern", r(Viewer, false)),
    ("PatternService", "ListPatterns", r(Viewer, false)),
    ("PatternService", "DeletePattern", r(Operator, true)),
    ("PatternService", "ExportPattern", r(Viewer, false)),
    ("PatternService", "ImportPattern", r(Operator, true)),
    ("RobotService", "AddRobot", r(Admin, true)),
    ("RobotService", "ListRobots", r(Viewer, false)),
    ("RobotService", "GetRobot", r(Viewer, false)),
    ("RobotService", "RemoveRobot", r(Admin, true)),
    ("RobotService", "Link", r(Link, true)),
    ("SessionService", "StartSession", r(Operator, true)),
    ("SessionService", "StopSession", r(Operator, true)),
    ("SessionService", "GetSession", r(Viewer, false)),
    ("SessionService", "ListSessions", r(Viewer, false)),
    ("SessionService", "WatchSession", r(Viewer, false)),
    ("SessionService", "ReplaySession", r(Operator, false)),
    ("SessionService", "ModulateSession", r(Operator, true)),
    ("SessionService", "PerturbSession", r(Operator, true)),
    ("SessionService", "FeedMeasurements", r(Operator, true)),
    ("SessionService", "ListSessionEvents", r(Viewer, false)),
    ("SessionService", "KeepSessionAlive", r(Operator, false)),
    ("FleetService", "GetFleet", r(Viewer, false)),
    ("FleetService", "WatchFleet", r(Viewer, false)),
    ("GroupService", "StartGroup", r(Operator, true)),
    ("GroupService", "GetGroup", r(Viewer, false)),
    ("GroupService", "ListGroups", r(Viewer, false)),
    ("GroupService", "ModulateGroup", r(Operator, true)),
    ("GroupService", "StopGroup", r(Operator, true)),
    ("TokenService", "CreateToken", r(Admin, true)),
    ("TokenService", "ListTokens", r(Admin, false)),
    ("TokenService", "RevokeToken", r(Admin, true)),
    ("AuditService", "ListAudit", r(Admin, false)),
    ("AdminService", "Backup", r(Admin, true)),
];

/// Every `motion.v1` method: (service, method, rule).
pub fn rules() -> &'static [(&'static str, &'static str, Rule)] {
    RULES
}

/// The rule for a request path `/package.Service/Method`; `None` for a
/// method nobody listed (refused).
pub fn rule(path: &str) -> Option<Rule> {
    let (service, method) = path.strip_prefix('/')?.split_once('/')?;
    if service.starts_with("grpc.health.") || service.starts_with("grpc.reflection.") {
        return Some(r(Need::Open, false));
    }
    let service = service.strip_prefix("motion.v1.")?;
    rules()
        .iter()
        .find(|(s, m, _)| *s == service && *m == method)
        .map(|(_, _, rule)| *rule)
}

#[cfg(test)]
mod tests {
    use prost::Message;

    use super::*;

    #[test]
    fn every_served_method_has_exactly_one_rule() {
        let fds = prost_types::FileDescriptorSet::decode(motion_proto::FILE_DESCRIPTOR_SET)
            .expect("descriptor set");
        let mut n = 0;
        for file in &fds.file {
            for service in &file.service {
                for method in &service.method {
                    let path = format!("/{}.{}/{}", file.package(), service.name(), method.name());
                    assert!(rule(&path).is_some(), "no access rule for {path}");
                    n += 1;
                }
            }
        }
        assert!(n >= 30, "{n} methods");
        let mut seen = std::collections::HashSet::new();
        for (s, m, _) in rules() {
            assert!(seen.insert((s, m)), "{s}/{m} listed twice");
        }
    }

    #[test]
    fn unknown_methods_are_refused_and_probes_are_open() {
        assert_eq!(rule("/motion.v1.SessionService/Nope"), None);
        assert_eq!(rule("/other.v1.X/Y"), None);
        assert_eq!(rule("garbage"), None);
        assert_eq!(
            rule("/grpc.health.v1.Health/Check").map(|r| r.need),
            Some(Need::Open)
        );
        assert_eq!(
            rule("/grpc.reflection.v1.ServerReflection/ServerReflectionInfo").map(|r| r.need),
            Some(Need::Open)
        );
        assert_eq!(
            rule("/motion.v1.RobotService/Link"),
            Some(Rule {
                need: Need::Link,
                audited: true
            })
        );
    }
}
