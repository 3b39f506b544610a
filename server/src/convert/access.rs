//! Tokens, the audit trail and typed durations on the wire.

use motion_proto::v1;

use crate::auth::Role;
use crate::error::{ServiceError, ServiceResult};
use crate::storage::{AuditRecord, TokenRecord};
use crate::validate::{self, in_range};

/// A token to create, validated.
#[derive(Debug, Clone, PartialEq)]
pub struct NewTokenSpec {
    /// Unique name.
    pub name: String,
    /// Role.
    pub role: Role,
    /// Robots it is limited to.
    pub robots: Vec<String>,
    /// Lifetime, s (`None`: never expires).
    pub expires_in_s: Option<f64>,
}

/// Checks a token request: a valid name, a role, robots that fit the role
/// (none for admin, exactly one for robot), a lifetime within 10 years.
pub fn token_spec(
    name: &str,
    role: Option<Role>,
    robots: &[String],
    expires_in_s: f64,
) -> ServiceResult<NewTokenSpec> {
    validate::name("name", name)?;
    let role = role.ok_or_else(|| {
        ServiceError::invalid(
            "role",
            "give ROLE_VIEWER, ROLE_OPERATOR, ROLE_ADMIN or ROLE_ROBOT",
        )
    })?;
    for (i, r) in robots.iter().enumerate() {
        validate::name(&format!("robots[{i}]"), r)?;
    }
    match (role, robots.len()) {
        (Role::Admin, n) if n > 0 => {
            return Err(ServiceError::invalid(
                "robots",
                "an admin token is never limited to robots",
            ));
        }
        (Role::Robot, n) if n != 1 => {
            return Err(ServiceError::invalid(
                "robots",
                format!("a robot token is bound to exactly one robot ({n} given)"),
            ));
        }
        _ => {}
    }
    let expires_in_s = match expires_in_s {
        0.0 => None,
        s => Some(in_range(
            "expires_in_s",
            s,
            1.0,
            crate::auth::MAX_TOKEN_LIFETIME_S,
            "s",
        )?),
    };
    Ok(NewTokenSpec {
        name: name.to_owned(),
        role,
        robots: robots.to_vec(),
        expires_in_s,
    })
}

/// A token to create, from the wire.
pub fn new_token(req: &v1::CreateTokenRequest) -> ServiceResult<NewTokenSpec> {
    let role = match v1::Role::try_from(req.role) {
        Ok(v1::Role::Viewer) => Some(Role::Viewer),
        Ok(v1::Role::Operator) => Some(Role::Operator),
        Ok(v1::Role::Admin) => Some(Role::Admin),
        Ok(v1::Role::Robot) => Some(Role::Robot),
        Ok(v1::Role::Unspecified) | Err(_) => None,
    };
    token_spec(&req.name, role, &req.robots, req.expires_in_s)
}

impl From<&TokenRecord> for v1::TokenInfo {
    fn from(t: &TokenRecord) -> Self {
        let role = match Role::parse(&t.role) {
            Some(Role::Viewer) => v1::Role::Viewer,
            Some(Role::Operator) => v1::Role::Operator,
            Some(Role::Admin) => v1::Role::Admin,
            Some(Role::Robot) => v1::Role::Robot,
            None => v1::Role::Unspecified,
        };
        Self {
            name: t.name.clone(),
            role: role as i32,
            robots: t.robots.clone(),
            created_unix_ms: t.created_ms,
            expires_unix_ms: t.expires_ms.unwrap_or(0),
            revoked_unix_ms: t.revoked_ms.unwrap_or(0),
            last_used_unix_ms: t.last_used_ms.unwrap_or(0),
        }
    }
}

impl From<&AuditRecord> for v1::AuditEntry {
    fn from(e: &AuditRecord) -> Self {
        Self {
            unix_ms: e.unix_ms,
            identity: e.identity.clone(),
            role: e.role.clone(),
            method: e.method.clone(),
            target: e.target.clone(),
            robot: e.robot.clone(),
            code: e.code.clone(),
            detail: e.detail.clone(),
            peer: e.peer.clone(),
        }
    }
}

/// A duration as people type it: `90d`, `12h`, `30m`, `45s`, `2w`, or plain
/// seconds; returns seconds (finite, > 0).
pub fn duration_s(text: &str) -> Result<f64, String> {
    let t = text.trim();
    let (number, unit) = match t.find(|c: char| c.is_ascii_alphabetic()) {
        Some(i) => (&t[..i], &t[i..]),
        None => (t, "s"),
    };
    let scale = match unit {
        "s" => 1.0,
        "m" => 60.0,
        "h" => 3600.0,
        "d" => 86_400.0,
        "w" => 7.0 * 86_400.0,
        other => return Err(format!("unknown unit `{other}` (use s, m, h, d or w)")),
    };
    let v: f64 = number
        .trim()
        .parse()
        .map_err(|_| format!("`{number}` is not a number"))?;
    if !(v.is_finite() && v > 0.0) {
        return Err("must be a positive duration".into());
    }
    Ok(v * scale)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn durations_read_like_people_write_them() {
        assert_eq!(duration_s("90d"), Ok(90.0 * 86_400.0));
        assert_eq!(duration_s("12h"), Ok(43_200.0));
        assert_eq!(duration_s("1.5m"), Ok(90.0));
        assert_eq!(duration_s("3600"), Ok(3600.0));
        assert!(duration_s("5y").unwrap_err().contains("unknown unit"));
        assert!(duration_s("-1h").is_err());
        assert!(duration_s("h").is_err());
    }

    #[test]
    fn token_requests_fit_their_role() {
        assert!(token_spec("ops", Some(Role::Operator), &["arm".into()], 0.0).is_ok());
        let e = token_spec("r", Some(Role::Robot), &[], 0.0)
            .unwrap_err()
            .to_string();
        assert!(e.contains("exactly one robot"), "{e}");
        let e = token_spec("a", Some(Role::Admin), &["arm".into()], 0.0)
            .unwrap_err()
            .to_string();
        assert!(e.contains("never limited"), "{e}");
        assert!(token_spec("x", None, &[], 0.0).is_err());
        assert!(token_spec("bad name", Some(Role::Viewer), &[], 0.0).is_err());
        assert!(token_spec("x", Some(Role::Viewer), &[], f64::NAN).is_err());
    }
}
