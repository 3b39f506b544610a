//! Tokens and the audit trail.

use sqlx::Row;

use super::{Result, Storage, StorageError, json_list, now_ms, to_json};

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

const TOKEN_COLUMNS: &str =
    "id, name, role, robots, secret_hash, created_ms, expires_ms, revoked_ms, last_used_ms";

fn token(r: &sqlx::sqlite::SqliteRow) -> Result<TokenRecord> {
    Ok(TokenRecord {
        id: r.try_get("id")?,
        name: r.try_get("name")?,
        role: r.try_get("role")?,
        robots: json_list(r.try_get("robots")?)?,
        secret_hash: r.try_get("secret_hash")?,
        created_ms: r.try_get("created_ms")?,
        expires_ms: r.try_get("expires_ms")?,
        revoked_ms: r.try_get("revoked_ms")?,
        last_used_ms: r.try_get("last_used_ms")?,
    })
}

impl Storage {
    /// Stores a new token; `None` when the name is taken.
    pub async fn insert_token(&self, t: &NewToken<'_>) -> Result<Option<TokenRecord>> {
        let created_ms = now_ms();
        let r = sqlx::query(
            "INSERT INTO tokens (name, role, robots, secret_hash, created_ms, expires_ms)
             VALUES (?, ?, ?, ?, ?, ?) ON CONFLICT(name) DO NOTHING",
        )
        .bind(t.name)
        .bind(t.role)
        .bind(to_json(t.robots))
        .bind(t.secret_hash)
        .bind(created_ms)
        .bind(t.expires_ms)
        .execute(self.pool())
        .await?;
        if r.rows_affected() == 0 {
            return Ok(None);
        }
        Ok(Some(TokenRecord {
            id: r.last_insert_rowid(),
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
        let q = format!("SELECT {TOKEN_COLUMNS} FROM tokens WHERE id = ?");
        let row = sqlx::query(sqlx::AssertSqlSafe(q))
            .bind(id)
            .fetch_optional(self.pool())
            .await?;
        row.as_ref().map(token).transpose()
    }

    /// Every token by name (active ones only unless `inactive`).
    pub async fn list_tokens(&self, inactive: bool) -> Result<Vec<TokenRecord>> {
        let q = format!(
            "SELECT {TOKEN_COLUMNS} FROM tokens
             WHERE ? = 1 OR (revoked_ms IS NULL AND (expires_ms IS NULL OR expires_ms > ?))
             ORDER BY name"
        );
        let rows = sqlx::query(sqlx::AssertSqlSafe(q))
            .bind(i64::from(inactive))
            .bind(now_ms())
            .fetch_all(self.pool())
            .await?;
        rows.iter().map(token).collect()
    }

    /// Revokes a token by name (idempotent); `None` when there is none.
    pub async fn revoke_token(&self, name: &str) -> Result<Option<TokenRecord>> {
        sqlx::query("UPDATE tokens SET revoked_ms = ? WHERE name = ? AND revoked_ms IS NULL")
            .bind(now_ms())
            .bind(name)
            .execute(self.pool())
            .await?;
        let q = format!("SELECT {TOKEN_COLUMNS} FROM tokens WHERE name = ?");
        let row = sqlx::query(sqlx::AssertSqlSafe(q))
            .bind(name)
            .fetch_optional(self.pool())
            .await?;
        row.as_ref().map(token).transpose()
    }

    /// Notes a token's use.
    pub async fn touch_token(&self, id: i64, at_ms: i64) -> Result<()> {
        sqlx::query("UPDATE tokens SET last_used_ms = ? WHERE id = ?")
            .bind(at_ms)
            .bind(id)
            .execute(self.pool())
            .await?;
        Ok(())
    }

    /// Appends audit entries, in one transaction.
    pub async fn insert_audit(&self, entries: &[AuditRecord]) -> Result<()> {
        let mut tx = self.pool().begin().await?;
        for e in entries {
            sqlx::query(
                "INSERT INTO audit (unix_ms, identity, role, method, target, robot, code, detail, peer)
                 VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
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
        let rows = sqlx::query(
            "SELECT id, unix_ms, identity, role, method, target, robot, code, detail, peer FROM audit
             WHERE id < ? AND (? = '' OR robot = ?) AND unix_ms >= ?
             ORDER BY id DESC LIMIT ?",
        )
        .bind(before.unwrap_or(i64::MAX))
        .bind(robot)
        .bind(robot)
        .bind(since_ms)
        .bind(i64::from(limit))
        .fetch_all(self.pool())
        .await?;
        rows.iter()
            .map(|r| {
                Ok((
                    r.try_get("id")?,
                    AuditRecord {
                        unix_ms: r.try_get("unix_ms")?,
                        identity: r.try_get("identity")?,
                        role: r.try_get("role")?,
                        method: r.try_get("method")?,
                        target: r.try_get("target")?,
                        robot: r.try_get("robot")?,
                        code: r.try_get("code")?,
                        detail: r.try_get("detail")?,
                        peer: r.try_get("peer")?,
                    },
                ))
            })
            .collect::<Result<Vec<_>>>()
            .map_err(|e: StorageError| e)
    }
}
