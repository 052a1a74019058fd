//! API keys: created for a tenant, stored only as their SHA-256, listed by an id (the
//! hash's first 12 hex digits, which does not reveal the key) and revoked by it.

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
}

impl Store {
    /// Creates an API key for `tenant`; returns the key, which is stored only as a hash.
    pub async fn create_key(&self, tenant: &str) -> Result<String> {
        use rand::RngCore;
        let mut bytes = [0u8; 24];
        rand::rng().fill_bytes(&mut bytes);
        let key = format!("gage_{}", hex::encode(bytes));
        sqlx::query(&self.sql("INSERT INTO api_keys (hash, tenant, created_at) VALUES (?, ?, ?)"))
            .bind(sha256_hex(key.as_bytes()))
            .bind(tenant)
            .bind(now_ms())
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
            "SELECT hash, tenant, created_at, revoked_at FROM api_keys ORDER BY created_at, hash",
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

    /// The tenant a key belongs to, or `None` for an unknown or revoked key.
    pub async fn tenant_for_key(&self, key: &str) -> Result<Option<String>> {
        let row = sqlx::query(
            &self.sql("SELECT tenant FROM api_keys WHERE hash = ? AND revoked_at IS NULL"),
        )
        .bind(sha256_hex(key.as_bytes()))
        .fetch_optional(&self.pool)
        .await?;
        Ok(row.map(|r| r.try_get("tenant")).transpose()?)
    }
}
