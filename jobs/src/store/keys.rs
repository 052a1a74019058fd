//! API keys: created for a tenant, stored only as their SHA-256.

use sqlx::Row;

use super::{now_ms, sha256_hex, Result, Store};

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

    /// The tenant a key belongs to, or `None` for an unknown key.
    pub async fn tenant_for_key(&self, key: &str) -> Result<Option<String>> {
        let row = sqlx::query(&self.sql("SELECT tenant FROM api_keys WHERE hash = ?"))
            .bind(sha256_hex(key.as_bytes()))
            .fetch_optional(&self.pool)
            .await?;
        Ok(row.map(|r| r.try_get("tenant")).transpose()?)
    }
}
