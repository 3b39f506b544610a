//! `motionctl audit`: the daemon's audit trail (`AuditService.ListAudit`,
//! admin only), newest first, every page: who did what to which target,
//! when, with which answer; take-overs and failed token uses included.

use anyhow::Result;
use clap::Args;
use motion_proto::v1;
use motion_proto::v1::audit_service_client::AuditServiceClient;

use super::session::local_time;
use super::when::{now_ms, since_unix_ms};
use super::{Ctx, ServerArgs, all_pages};
use crate::output::{View, print_list};

/// `motionctl audit`.
#[derive(Debug, Args)]
pub(crate) struct AuditArgs {
    #[command(flatten)]
    pub(crate) opts: ServerArgs,
    /// Only entries about this robot [default: all]
    #[arg(long, value_name = "ROBOT")]
    robot: Option<String>,
    /// Only entries since then: a duration ago (`1h`, `30m`, `2d`) or a
    /// time (RFC 3339, e.g. `2025-06-01T14:00:00Z`; without an offset: local
    /// time) [default: all]
    #[arg(long, value_name = "WHEN")]
    since: Option<String>,
}

/// `/motion.v1.SessionService/StartSession` → `SessionService/StartSession`.
fn short_method(m: &str) -> &str {
    m.strip_prefix("/motion.v1.")
        .or_else(|| m.strip_prefix('/'))
        .unwrap_or(m)
}

impl View for v1::AuditEntry {
    fn row(&self) -> String {
        let who = if self.role.is_empty() {
            self.identity.clone()
        } else {
            format!("{} ({})", self.identity, self.role)
        };
        let mut row = format!(
            "{}  {:<22} {:<36} {:<20} {:<18}",
            local_time(self.unix_ms),
            who,
            short_method(&self.method),
            if self.target.is_empty() {
                "-"
            } else {
                &self.target
            },
            self.code
        );
        if !self.detail.is_empty() {
            row.push(' ');
            row.push_str(&self.detail);
        }
        row.push_str("  from ");
        row.push_str(&self.peer);
        row
    }
    fn json(&self) -> serde_json::Value {
        serde_json::json!({
            "unix_ms": self.unix_ms, "identity": self.identity, "role": self.role,
            "method": self.method, "target": self.target, "robot": self.robot,
            "code": self.code, "detail": self.detail, "peer": self.peer,
        })
    }
}

/// The first page's request, checked before any call.
fn request(a: &AuditArgs, now_ms: i64) -> Result<v1::ListAuditRequest> {
    Ok(v1::ListAuditRequest {
        robot: a.robot.clone().unwrap_or_default(),
        since_unix_ms: match &a.since {
            None => 0,
            Some(t) => since_unix_ms(t, now_ms)?,
        },
        page_size: 0,
        page_token: String::new(),
    })
}

/// Runs `audit`.
pub(crate) async fn run(ctx: &Ctx, a: &AuditArgs) -> Result<()> {
    let first = request(a, now_ms())?;
    let c = AuditServiceClient::new(ctx.service().await?);
    let all = all_pages(|page_token, page_size| {
        let mut c = c.clone();
        let req = v1::ListAuditRequest {
            page_size,
            page_token,
            ..first.clone()
        };
        async move {
            let page = ctx.call(c.list_audit(req)).await?;
            Ok((page.entries, page.next_page_token))
        }
    })
    .await?;
    print_list(ctx.json, &all);
    Ok(())
}

#[cfg(test)]
mod tests {
    use clap::Parser;

    use super::*;

    #[derive(Debug, Parser)]
    struct Wrap {
        #[command(flatten)]
        a: AuditArgs,
    }

    #[test]
    fn since_and_robot_make_the_query() {
        let w = Wrap::try_parse_from(["audit", "--robot", "arm", "--since", "1h", "--json"])
            .expect("parses");
        let r = request(&w.a, 10_000_000).expect("request");
        assert_eq!(r.robot, "arm");
        assert_eq!(r.since_unix_ms, 10_000_000 - 3_600_000);
        assert!(w.a.opts.json);
        let w = Wrap::try_parse_from(["audit", "--since", "last tuesday"]).expect("parses");
        assert!(request(&w.a, 0).is_err());
        let w = Wrap::try_parse_from(["audit"]).expect("parses");
        let r = request(&w.a, 5).expect("request");
        assert_eq!((r.robot.as_str(), r.since_unix_ms), ("", 0));
    }

    #[test]
    fn an_entry_reads_in_one_line() {
        let e = v1::AuditEntry {
            unix_ms: 1_750_000_000_000,
            identity: "bob".into(),
            role: "operator".into(),
            method: "/motion.v1.SessionService/StartSession".into(),
            target: "session s3".into(),
            robot: "arm".into(),
            code: "OK".into(),
            detail: "took over s2 from alice".into(),
            peer: "127.0.0.1:4000".into(),
        };
        let row = e.row();
        for part in [
            "bob (operator)",
            "SessionService/StartSession",
            "session s3",
            "OK",
            "took over s2",
            "127.0.0.1:4000",
        ] {
            assert!(row.contains(part), "{part}: {row}");
        }
        assert!(!row.contains("motion.v1."), "{row}");
        assert_eq!(e.json()["method"], "/motion.v1.SessionService/StartSession");
    }
}
