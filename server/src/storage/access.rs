//! Tokens and the audit trail.

use super::{Result, Storage, json_list, now_ms, to_json, with_pool};

/// A stored token (its secret is never stored, only its SHA-256).
#[derive(Debug, Clone, PartialEq)]
pub struct TokenRecord {
    /// Row id (part of the token string).
    pub id: i64,
    /// Unique name.
    pub name: String,
    /// `viewer`, `operator`, `admin` or `robot`.
    pub role: String,
    /// Robots it is limited to (empty: all).
    pub robots: Vec<String>,
    /// SHA-256 of the secret.
    pub secret_hash: Vec<u8>,
    /// Creation, ms since the Unix epoch.
    pub created_ms: i64,
    /// Expiry, ms since the Unix epoch.
    pub expires_ms: Option<i64>,
    /// Revocation, ms since the Unix epoch.
    pub revoked_ms: Option<i64>,
    /// Last successful use, ms since the Unix epoch.
    pub last_used_ms: Option<i64>,
}

/// A token to store.
#[derive(Debug, Clone, Copy)]
pub struct NewToken<'a> {
    /// Unique name.
    pub name: &'a str,
    /// Role name.
    pub role: &'a str,
    /// Robots it is limited to.
    pub robots: &'a [String],
    /// SHA-256 of the secret.
    pub secret_hash: &'a [u8],
    /// Expiry, ms since the Unix epoch.
    pub expires_ms: Option<i64>,
}

/// One audit entry.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct AuditRecord {
    /// Time, ms since the Unix epoch.
    pub unix_ms: i64,
    /// Token name, `anonymous`, or `-`.
    pub identity: String,
    /// Role name (empty if none).
    pub role: String,
    /// Full gRPC method.
    pub method: String,
    /// What it acted on.
    pub target: String,
    /// Robot concerned (empty if none).
    pub robot: String,
    /// gRPC code name.
    pub code: String,
    /// More detail.
    pub detail: String,
    /// Client address.
    pub peer: String,
}

/// `SELECT` of every token column, then `$tail` (a literal, so the SQL
/// stays static).
macro_rules! select_tokens {
    ($tail:literal) => {
        concat!(
            "SELECT id, name, role, robots, secret_hash, created_ms, expires_ms, revoked_ms, last_used_ms FROM tokens ",
            $tail
        )
    };
}

/// A token row as stored.
#[derive(sqlx::FromRow)]
struct StoredToken {
    id: i64,
    name: String,
    role: String,
    robots: String,
    secret_hash: Vec<u8>,
    created_ms: i64,
    expires_ms: Option<i64>,
    revoked_ms: Option<i64>,
    last_used_ms: Option<i64>,
}

fn token(r: StoredToken) -> Result<TokenRecord> {
    Ok(TokenRecord {
        id: r.id,
        name: r.name,
        role: r.role,
        robots: json_list(&r.robots)?,
        secret_hash: r.secret_hash,
        created_ms: r.created_ms,
        expires_ms: r.expires_ms,
        revoked_ms: r.revoked_ms,
        last_used_ms: r.last_used_ms,
    })
}

/// An audit row as stored.
#[derive(sqlx::FromRow)]
struct StoredAudit {
    id: i64,
    unix_ms: i64,
    identity: String,
    role: String,
    method: String,
    target: String,
    robot: String,
    code: String,
    detail: String,
    peer: String,
}

impl Storage {
    /// Stores a new token; `None` when the name is taken.
    pub async fn insert_token(&self, t: &NewToken<'_>) -> Result<Option<TokenRecord>> {
        let created_ms = now_ms();
        let id: Option<i64> = with_pool!(self, pool => {
            sqlx::query_scalar(
                "INSERT INTO tokens (name, role, robots, secret_hash, created_ms, expires_ms)
                 VALUES ($1, $2, $3, $4, $5, $6) ON CONFLICT(name) DO NOTHING RETURNING id",
            )
            .bind(t.name)
            .bind(t.role)
            .bind(to_json(t.robots))
            .bind(t.secret_hash)
            .bind(created_ms)
            .bind(t.expires_ms)
            .fetch_optional(pool)
            .await?
        });
        Ok(id.map(|id| TokenRecord {
            id,
            name: t.name.into(),
            role: t.role.into(),
            robots: t.robots.to_vec(),
            secret_hash: t.secret_hash.to_vec(),
            created_ms,
            expires_ms: t.expires_ms,
            revoked_ms: None,
            last_used_ms: None,
        }))
    }

    /// The token with row id `id`.
    pub async fn token_by_id(&self, id: i64) -> Result<Option<TokenRecord>> {
        let row: Option<StoredToken> = with_pool!(self, pool => {
            sqlx::query_as(select_tokens!("WHERE id = $1"))
                .bind(id)
                .fetch_optional(pool)
                .await?
        });
        row.map(token).transpose()
    }

    /// Every token by name (active ones only unless `inactive`).
    pub async fn list_tokens(&self, inactive: bool) -> Result<Vec<TokenRecord>> {
        let rows: Vec<StoredToken> = with_pool!(self, pool => {
            sqlx::query_as(select_tokens!(
                "WHERE $1 = 1 OR (revoked_ms IS NULL AND (expires_ms IS NULL OR expires_ms > $2))
                 ORDER BY name"
            ))
            .bind(i64::from(inactive))
            .bind(now_ms())
            .fetch_all(pool)
            .await?
        });
        rows.into_iter().map(token).collect()
    }

    /// Revokes a token by name (idempotent); `None` when there is none.
    pub async fn revoke_token(&self, name: &str) -> Result<Option<TokenRecord>> {
        let row: Option<StoredToken> = with_pool!(self, pool => {
            sqlx::query("UPDATE tokens SET revoked_ms = $1 WHERE name = $2 AND revoked_ms IS NULL")
                .bind(now_ms())
                .bind(name)
                .execute(pool)
                .await?;
            sqlx::query_as(select_tokens!("WHERE name = $1"))
                .bind(name)
                .fetch_optional(pool)
                .await?
        });
        row.map(token).transpose()
    }

    /// Notes a token's use.
    pub async fn touch_token(&self, id: i64, at_ms: i64) -> Result<()> {
        with_pool!(self, pool => {
            sqlx::query("UPDATE tokens SET last_used_ms = $1 WHERE id = $2")
                .bind(at_ms)
                .bind(id)
                .execute(pool)
                .await?;
        });
        Ok(())
    }

    /// Appends audit entries, in one transaction.
    pub async fn insert_audit(&self, entries: &[AuditRecord]) -> Result<()> {
        with_pool!(self, pool => {
            let mut tx = pool.begin().await?;
            for e in entries {
                sqlx::query(
                    "INSERT INTO audit (unix_ms, identity, role, method, target, robot, code, detail, peer)
                     VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9)",
                )
                .bind(e.unix_ms)
                .bind(&e.identity)
                .bind(&e.role)
                .bind(&e.method)
                .bind(&e.target)
                .bind(&e.robot)
                .bind(&e.code)
                .bind(&e.detail)
                .bind(&e.peer)
                .execute(&mut *tx)
                .await?;
            }
            tx.commit().await?;
        });
        Ok(())
    }

    /// Audit entries newest first, before row `before` (a page token), at
    /// most `limit`, about `robot` unless empty, at or after `since_ms`.
    pub async fn list_audit(
        &self,
        before: Option<i64>,
        limit: u32,
        robot: &str,
        since_ms: i64,
    ) -> Result<Vec<(i64, AuditRecord)>> {
        let rows: Vec<StoredAudit> = with_pool!(self, pool => {
            sqlx::query_as(
                "SELECT id, unix_ms, identity, role, method, target, robot, code, detail, peer FROM audit
                 WHERE id < $1 AND ($2 = '' OR robot = $2) AND unix_ms >= $3
                 ORDER BY id DESC LIMIT $4",
            )
            .bind(before.unwrap_or(i64::MAX))
            .bind(robot)
            .bind(since_ms)
            .bind(i64::from(limit))
            .fetch_all(pool)
            .await?
        });
        Ok(rows
            .into_iter()
            .map(|r| {
                (
                    r.id,
                    AuditRecord {
                        unix_ms: r.unix_ms,
                        identity: r.identity,
                        role: r.role,
                        method: r.method,
                        target: r.target,
                        robot: r.robot,
                        code: r.code,
                        detail: r.detail,
                        peer: r.peer,
                    },
                )
            })
            .collect())
    }
}
