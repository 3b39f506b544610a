//! `motionctl token ...`: API tokens (`TokenService`, admin only): create
//! one (its secret is printed once, alone on the last line of standard
//! output, so scripts take it with `tail -1`), list them (never a
//! secret), revoke one.

use anyhow::{Context, Result};
use clap::{Subcommand, ValueEnum};
use motion_proto::v1;
use motion_proto::v1::token_service_client::TokenServiceClient;

use super::Ctx;
use super::session::local_time;
use super::when::duration_s;
use crate::output::{View, print_list, print_one};

/// `token create --role`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub(crate) enum RoleArg {
    /// Read, list, watch, events, fleet.
    Viewer,
    /// Viewer plus demonstrations, patterns, fits, sessions, groups and
    /// tracker feeds.
    Operator,
    /// Everything: robots, tokens, audit, take-over of any session.
    Admin,
    /// Bound to one robot (one --robot): may only open that robot's link
    /// (`motion-robot --token`).
    Robot,
}

impl RoleArg {
    fn wire(self) -> v1::Role {
        match self {
            Self::Viewer => v1::Role::Viewer,
            Self::Operator => v1::Role::Operator,
            Self::Admin => v1::Role::Admin,
            Self::Robot => v1::Role::Robot,
        }
    }
}

/// `motionctl token ...`.
#[derive(Debug, Subcommand)]
pub(crate) enum TokenCmd {
    /// Create a token. Prints what was created, then the token alone on
    /// the last line of standard output (it is shown once: `tail -1` in
    /// scripts); with --json one object whose `secret` is the token.
    Create {
        /// What the token may do.
        #[arg(long, value_enum)]
        role: RoleArg,
        /// Unique name (1-128 of A-Z a-z 0-9 . _ -): the identity that
        /// sessions and the audit trail show.
        #[arg(long)]
        name: String,
        /// Limit a viewer or operator token to this robot (repeatable);
        /// a robot token names exactly one [default: every robot]
        #[arg(long = "robot", value_name = "ROBOT")]
        robots: Vec<String>,
        /// Lifetime: a number with s, m, h, d or w (`90d`, `12h`, `30m`,
        /// `45s`, `2w`) or plain seconds [default: never expires]
        #[arg(long, value_name = "DURATION")]
        expires: Option<String>,
    },
    /// List the active tokens by name (never their secrets).
    List {
        /// Include revoked and expired tokens.
        #[arg(long)]
        all: bool,
    },
    /// Revoke a token: its next call fails with Unauthenticated.
    Revoke {
        /// The token's name.
        name: String,
    },
}

fn role_name(r: i32) -> &'static str {
    match v1::Role::try_from(r) {
        Ok(v1::Role::Viewer) => "viewer",
        Ok(v1::Role::Operator) => "operator",
        Ok(v1::Role::Admin) => "admin",
        Ok(v1::Role::Robot) => "robot",
        _ => "unknown",
    }
}

/// A time for people, `-` for 0 (never).
fn when_or_dash(unix_ms: i64) -> String {
    if unix_ms == 0 {
        "-".to_owned()
    } else {
        local_time(unix_ms)
    }
}

/// ms since the epoch, `null` for 0 (never).
fn ms_or_null(unix_ms: i64) -> serde_json::Value {
    if unix_ms == 0 {
        serde_json::Value::Null
    } else {
        serde_json::json!(unix_ms)
    }
}

impl View for v1::TokenInfo {
    fn row(&self) -> String {
        let status = if self.revoked_unix_ms != 0 {
            format!("revoked {}", local_time(self.revoked_unix_ms))
        } else if self.expires_unix_ms != 0 && self.expires_unix_ms <= super::when::now_ms() {
            "expired".to_owned()
        } else {
            "active".to_owned()
        };
        format!(
            "{:<20} {:<8} {:<16} created {}  expires {}  last used {}  {}",
            self.name,
            role_name(self.role),
            if self.robots.is_empty() {
                "all robots".to_owned()
            } else {
                self.robots.join(",")
            },
            local_time(self.created_unix_ms),
            if self.expires_unix_ms == 0 {
                "never".to_owned()
            } else {
                local_time(self.expires_unix_ms)
            },
            when_or_dash(self.last_used_unix_ms),
            status
        )
    }
    fn json(&self) -> serde_json::Value {
        serde_json::json!({
            "name": self.name, "role": role_name(self.role), "robots": self.robots,
            "created_unix_ms": self.created_unix_ms,
            "expires_unix_ms": ms_or_null(self.expires_unix_ms),
            "revoked_unix_ms": ms_or_null(self.revoked_unix_ms),
            "last_used_unix_ms": ms_or_null(self.last_used_unix_ms),
        })
    }
}

/// The create request, checked before any call.
fn create_request(
    role: RoleArg,
    name: &str,
    robots: &[String],
    expires: Option<&str>,
) -> Result<v1::CreateTokenRequest> {
    let expires_in_s = match expires {
        None => 0.0,
        Some(d) => duration_s(d).context("--expires")?,
    };
    Ok(v1::CreateTokenRequest {
        name: name.to_owned(),
        role: role.wire() as i32,
        robots: robots.to_vec(),
        expires_in_s,
    })
}

/// Runs a `token` verb.
pub(crate) async fn run(ctx: &Ctx, cmd: &TokenCmd) -> Result<()> {
    let mut c = TokenServiceClient::new(ctx.service().await?);
    match cmd {
        TokenCmd::Create {
            role,
            name,
            robots,
            expires,
        } => {
            let req = create_request(*role, name, robots, expires.as_deref())?;
            let created = ctx.call(c.create_token(req)).await?;
            let info = created.token.context("the server sent no token")?;
            if ctx.json {
                let mut v = info.json();
                v["secret"] = serde_json::json!(created.secret);
                out!("{v}");
            } else {
                out!("created {}", info.row());
                out!("the token is shown once; it is the next line:");
                out!("{}", created.secret);
            }
            Ok(())
        }
        TokenCmd::List { all } => {
            let req = v1::ListTokensRequest {
                include_inactive: *all,
            };
            let list = ctx.call(c.list_tokens(req)).await?;
            print_list(ctx.json, &list.tokens);
            Ok(())
        }
        TokenCmd::Revoke { name } => {
            let req = v1::RevokeTokenRequest { name: name.clone() };
            let info = ctx
                .call(c.revoke_token(req))
                .await?
                .token
                .context("the server sent no token")?;
            print_one(ctx.json, "revoked ", &info);
            Ok(())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_create_request_carries_role_robots_and_lifetime() {
        let r = create_request(RoleArg::Robot, "arm-bot", &["arm".into()], Some("90d"))
            .expect("request");
        assert_eq!(r.role, v1::Role::Robot as i32);
        assert_eq!(r.robots, ["arm"]);
        assert_eq!(r.expires_in_s, 90.0 * 86_400.0);
        let r = create_request(RoleArg::Viewer, "v", &[], None).expect("request");
        assert_eq!((r.role, r.expires_in_s), (v1::Role::Viewer as i32, 0.0));
        let e = create_request(RoleArg::Admin, "a", &[], Some("soon")).expect_err("bad");
        assert!(format!("{e:#}").contains("--expires"), "{e:#}");
    }

    #[test]
    fn a_listed_token_shows_no_secret_and_its_status() {
        let t = v1::TokenInfo {
            name: "ops".into(),
            role: v1::Role::Operator as i32,
            robots: vec!["arm".into(), "leg".into()],
            created_unix_ms: 1_750_000_000_000,
            expires_unix_ms: 0,
            revoked_unix_ms: 1_750_000_100_000,
            last_used_unix_ms: 0,
        };
        let row = t.row();
        assert!(row.contains("ops") && row.contains("operator") && row.contains("arm,leg"));
        assert!(
            row.contains("expires never") && row.contains("revoked"),
            "{row}"
        );
        let v = t.json();
        assert!(v["expires_unix_ms"].is_null() && v.get("secret").is_none());
        assert_eq!(v["revoked_unix_ms"], 1_750_000_100_000_i64);
    }
}
