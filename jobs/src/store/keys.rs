//! API keys: created for a tenant (optionally expiring), stored only as their SHA-256,
//! listed by an id (the hash's first 12 hex digits, which does not reveal the key) with
//! their last use, revoked or rotated by it.

use sqlx::Row;

use super::{now_ms, sha256_hex, Result, Store};

/// Hex digits of a key's hash that name it in lists: 48 bits, unique among any number
/// of keys a service will hold.
pub const KEY_ID_DIGITS: usize = 12;

/// A key as `gage keys list` shows it: never the key itself.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct KeyInfo {
    pub id: String,
    pub tenant: String,
    /// Milliseconds since the Unix epoch.
    pub created_at: i64,
    pub revoked_at: Option<i64>,
    pub expires_at: Option<i64>,
    /// The last request made with it, to within [`LAST_USE_RESOLUTION_MS`].
    pub last_used_at: Option<i64>,
}

/// How stale a key's recorded last use may be: it is written at most this often, so a
/// busy key costs one write a minute, not one per request.
pub const LAST_USE_RESOLUTION_MS: i64 = 60_000;

impl Store {
    /// Creates an API key for `tenant`; returns the key, which is stored only as a hash.
    pub async fn create_key(&self, tenant: &str) -> Result<String> {
        self.create_expiring_key(tenant, None).await
    }

    /// The same, refused from `expires_at` (milliseconds since the epoch) on.
    pub async fn create_expiring_key(
        &self,
        tenant: &str,
        expires_at: Option<i64>,
    ) -> Result<String> {
        use rand::RngCore;
        let mut bytes = [0u8; 24];
        rand::rng().fill_bytes(&mut bytes);
        let key = format!("gage_{}", hex::encode(bytes));
        sqlx::query(&self.sql(
            "INSERT INTO api_keys (hash, tenant, created_at, expires_at) VALUES (?, ?, ?, ?)",
        ))
        .bind(sha256_hex(key.as_bytes()))
        .bind(tenant)
        .bind(now_ms())
        .bind(expires_at)
        .execute(&self.pool)
        .await?;
        Ok(key)
    }

    pub async fn has_keys(&self) -> Result<bool> {
        Ok(sqlx::query(&self.sql("SELECT 1 FROM api_keys LIMIT 1"))
            .fetch_optional(&self.pool)
            .await?
            .is_some())
    }

    /// Every key, revoked ones too, oldest first.
    pub async fn list_keys(&self) -> Result<Vec<KeyInfo>> {
        let rows = sqlx::query(&self.sql(
            "SELECT hash, tenant, created_at, revoked_at, expires_at, last_used_at FROM api_keys \
             ORDER BY created_at, hash",
        ))
        .fetch_all(&self.pool)
        .await?;
        rows.iter()
            .map(|r| {
                let hash: String = r.try_get("hash")?;
                Ok(KeyInfo {
                    id: hash[..KEY_ID_DIGITS.min(hash.len())].to_string(),
                    tenant: r.try_get("tenant")?,
                    created_at: r.try_get("created_at")?,
                    revoked_at: r.try_get("revoked_at")?,
                    expires_at: r.try_get("expires_at")?,
                    last_used_at: r.try_get("last_used_at")?,
                })
            })
            .collect()
    }

    /// Revokes the one unrevoked key whose id is `id`: requests with it are refused from
    /// the next one on, on every server of the database. Returns whether a key was
    /// revoked (false for an unknown or already revoked id).
    pub async fn revoke_key(&self, id: &str) -> Result<bool> {
        if id.len() != KEY_ID_DIGITS || !id.bytes().all(|b| b.is_ascii_hexdigit()) {
            return Ok(false);
        }
        let done = sqlx::query(&self.sql(
            "UPDATE api_keys SET revoked_at = ? WHERE substr(hash, 1, 12) = ? AND revoked_at IS NULL",
        ))
        .bind(now_ms())
        .bind(id.to_ascii_lowercase())
        .execute(&self.pool)
        .await?;
        Ok(done.rows_affected() > 0)
    }

    /// Replaces the unrevoked key `id` with a new key of the same tenant and expiry:
    /// returns the new key, or `None` for an unknown or revoked id. The old key is
    /// revoked at once, or with `grace_ms` expires that much later (if it would not
    /// expire sooner), so that clients can move to the new one meanwhile.
    pub async fn rotate_key(&self, id: &str, grace_ms: i64) -> Result<Option<String>> {
        let Some(old) = self
            .list_keys()
            .await?
            .into_iter()
            .find(|k| k.id == id.to_ascii_lowercase() && k.revoked_at.is_none())
        else {
            return Ok(None);
        };
        let key = self
            .create_expiring_key(&old.tenant, old.expires_at)
            .await?;
        if grace_ms <= 0 {
            self.revoke_key(id).await?;
        } else {
            let until = now_ms().saturating_add(grace_ms);
            sqlx::query(&self.sql(
                "UPDATE api_keys SET expires_at = ? WHERE substr(hash, 1, 12) = ? \
                 AND (expires_at IS NULL OR expires_at > ?)",
            ))
            .bind(until)
            .bind(&old.id)
            .bind(until)
            .execute(&self.pool)
            .await?;
        }
        Ok(Some(key))
    }

    /// The tenant a key belongs to, or `None` for an unknown, revoked or expired key.
    pub async fn tenant_for_key(&self, key: &str) -> Result<Option<String>> {
        self.tenant_for_key_hash(&sha256_hex(key.as_bytes())).await
    }

    /// The same by the key's hash (what a server keeps of a key it has seen), noting the
    /// key's use when the recorded one is older than [`LAST_USE_RESOLUTION_MS`].
    pub async fn tenant_for_key_hash(&self, hash: &str) -> Result<Option<String>> {
        let now = now_ms();
        let row = sqlx::query(&self.sql(
            "SELECT tenant, last_used_at FROM api_keys WHERE hash = ? AND revoked_at IS NULL \
             AND (expires_at IS NULL OR expires_at > ?)",
        ))
        .bind(hash)
        .bind(now)
        .fetch_optional(&self.pool)
        .await?;
        let Some(row) = row else {
            return Ok(None);
        };
        let last: Option<i64> = row.try_get("last_used_at")?;
        if last.is_none_or(|t| now - t >= LAST_USE_RESOLUTION_MS) {
            sqlx::query(&self.sql("UPDATE api_keys SET last_used_at = ? WHERE hash = ?"))
                .bind(now)
                .bind(hash)
                .execute(&self.pool)
                .await?;
        }
        Ok(Some(row.try_get("tenant")?))
    }
}
