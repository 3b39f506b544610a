//! API tokens: `mt_<id>_<secret>`, the secret 32 random bytes from the
//! OS (256 bits) in hex. Only the SHA-256 of the secret is stored; a
//! presented secret is hashed and compared in constant time. A verified
//! token is cached for [`CACHE_TTL`] so a call does not cost a database
//! read; a revocation on this daemon evicts it at once (another daemon
//! sharing the database sees it within the TTL).

use std::collections::HashMap;
use std::sync::Mutex;
use std::time::{Duration, Instant};

use sha2::{Digest, Sha256};
use subtle::ConstantTimeEq;

use crate::error::{ServiceError, ServiceResult};
use crate::storage::{NewToken, Storage, TokenRecord, unix_ms};
use crate::sync::Locked;

use super::Role;

/// Every token starts with this.
pub const TOKEN_PREFIX: &str = "mt_";
/// How long a verified token is trusted without reading the database.
pub(super) const CACHE_TTL: Duration = Duration::from_secs(1);
/// A token's last use is written at most this often.
const TOUCH_EVERY_MS: i64 = 60_000;
/// Longest lifetime a token may be given (10 years), seconds.
pub const MAX_LIFETIME_S: f64 = 10.0 * 365.25 * 86_400.0;

/// The daemon's tokens.
#[derive(Debug)]
pub struct Tokens {
    storage: Storage,
    cache: Mutex<HashMap<i64, (TokenRecord, Instant)>>,
}

fn hash(secret: &str) -> [u8; 32] {
    Sha256::digest(secret.as_bytes()).into()
}

fn fresh_secret() -> ServiceResult<String> {
    let mut bytes = [0u8; 32];
    getrandom::fill(&mut bytes)
        .map_err(|e| ServiceError::Internal(format!("no OS randomness for a token: {e}")))?;
    Ok(bytes.iter().map(|b| format!("{b:02x}")).collect())
}

/// Splits `mt_<id>_<secret>`.
fn parse(token: &str) -> Option<(i64, &str)> {
    let (id, secret) = token.strip_prefix(TOKEN_PREFIX)?.split_once('_')?;
    let id = id.parse().ok().filter(|i| *i > 0)?;
    (secret.len() == 64 && secret.bytes().all(|b| b.is_ascii_hexdigit())).then_some((id, secret))
}

impl Tokens {
    /// Tokens stored in `storage`.
    pub fn new(storage: Storage) -> Self {
        Self {
            storage,
            cache: Mutex::new(HashMap::new()),
        }
    }

    /// Creates a token (validated: name, role and robots checked by the
    /// caller); returns it with its full token string, shown once.
    pub async fn create(
        &self,
        name: &str,
        role: Role,
        robots: &[String],
        expires_in_s: Option<f64>,
    ) -> ServiceResult<(TokenRecord, String)> {
        let secret = fresh_secret()?;
        let expires_ms = expires_in_s.map(|s| unix_ms().saturating_add((s * 1e3).round() as i64));
        let record = self
            .storage
            .insert_token(&NewToken {
                name,
                role: role.as_str(),
                robots,
                secret_hash: &hash(&secret),
                expires_ms,
            })
            .await?
            .ok_or_else(|| ServiceError::AlreadyExists {
                kind: "token",
                name: name.into(),
            })?;
        let token = format!("{TOKEN_PREFIX}{}_{secret}", record.id);
        Ok((record, token))
    }

    /// The active token a client presented, or why it is refused (the
    /// reason goes to the client: it never says more than the client
    /// already knows).
    pub async fn verify(&self, presented: &str) -> Result<TokenRecord, String> {
        let (id, secret) = parse(presented)
            .ok_or_else(|| "malformed token (expected mt_<id>_<secret>)".to_owned())?;
        let cached = self
            .cache
            .locked()
            .get(&id)
            .filter(|(_, at)| at.elapsed() < CACHE_TTL)
            .map(|(r, _)| r.clone());
        let record = match cached {
            Some(r) => r,
            None => {
                let r = self
                    .storage
                    .token_by_id(id)
                    .await
                    .map_err(|e| {
                        tracing::error!(error = %e, "token lookup failed");
                        "token could not be checked (see the server log)".to_owned()
                    })?
                    .ok_or_else(|| "unknown token".to_owned())?;
                self.cache.locked().insert(id, (r.clone(), Instant::now()));
                r
            }
        };
        let presented_hash = hash(secret);
        if !bool::from(presented_hash.ct_eq(record.secret_hash.as_slice())) {
            return Err("unknown token".into());
        }
        let now = unix_ms();
        if record.revoked_ms.is_some() {
            return Err(format!("token `{}` was revoked", record.name));
        }
        if record.expires_ms.is_some_and(|e| e <= now) {
            return Err(format!("token `{}` has expired", record.name));
        }
        if record.last_used_ms.is_none_or(|t| now - t > TOUCH_EVERY_MS) {
            if let Some((r, _)) = self.cache.locked().get_mut(&id) {
                r.last_used_ms = Some(now);
            }
            let storage = self.storage.clone();
            tokio::spawn(async move {
                let _ = storage.touch_token(id, now).await;
            });
        }
        Ok(record)
    }

    /// Every token by name (active only unless `inactive`).
    pub async fn list(&self, inactive: bool) -> ServiceResult<Vec<TokenRecord>> {
        Ok(self.storage.list_tokens(inactive).await?)
    }

    /// Revokes a token by name; its next call fails.
    pub async fn revoke(&self, name: &str) -> ServiceResult<TokenRecord> {
        let r = self
            .storage
            .revoke_token(name)
            .await?
            .ok_or_else(|| ServiceError::NotFound {
                kind: "token",
                name: name.into(),
            })?;
        self.cache.locked().remove(&r.id);
        Ok(r)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tokens_parse_only_in_their_own_shape() {
        let secret = "ab".repeat(32);
        assert_eq!(
            parse(&format!("mt_12_{secret}")),
            Some((12, secret.as_str()))
        );
        for bad in [
            String::new(),
            format!("mt_0_{secret}"),
            format!("mt_x_{secret}"),
            format!("xx_12_{secret}"),
            "mt_12_abc".to_owned(),
            format!("mt_12_{}", "zz".repeat(32)),
        ] {
            assert_eq!(parse(&bad), None, "{bad}");
        }
    }

    #[test]
    fn secrets_are_random_and_long() {
        let a = fresh_secret().expect("randomness");
        let b = fresh_secret().expect("randomness");
        assert_eq!(a.len(), 64, "256 bits in hex");
        assert_ne!(a, b);
        assert_ne!(hash(&a), hash(&b));
    }
}
