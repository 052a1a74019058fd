//! `Idempotency-Key` reservations for creating a job or a sweep.

use sqlx::Row;

use super::{now_ms, Result, Store};

/// What an `Idempotency-Key` already stands for.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Reservation {
    /// First use: go ahead and create the job.
    New,
    /// The same request is being handled right now.
    InFlight,
    /// The key was used for a different request.
    OtherRequest,
    /// The same request created this job (or sweep).
    Done(String),
}

impl Store {
    /// Reserves an idempotency key for a request (by its hash) before the job exists.
    pub async fn reserve_idempotency(
        &self,
        tenant: &str,
        key: &str,
        request_hash: &str,
    ) -> Result<Reservation> {
        let inserted = sqlx::query(&self.sql(
            "INSERT INTO idempotency (tenant, key, request_hash, created_at) VALUES (?, ?, ?, ?) \
             ON CONFLICT (tenant, key) DO NOTHING",
        ))
        .bind(tenant)
        .bind(key)
        .bind(request_hash)
        .bind(now_ms())
        .execute(&self.pool)
        .await?;
        if inserted.rows_affected() == 1 {
            return Ok(Reservation::New);
        }
        let row = sqlx::query(&self.sql(
            "SELECT request_hash, COALESCE(job_id, sweep_id) AS created FROM idempotency \
             WHERE tenant = ? AND key = ?",
        ))
        .bind(tenant)
        .bind(key)
        .fetch_one(&self.pool)
        .await?;
        let hash: String = row.try_get("request_hash")?;
        let job: Option<String> = row.try_get("created")?;
        Ok(match (hash == request_hash, job) {
            (false, _) => Reservation::OtherRequest,
            (true, None) => Reservation::InFlight,
            (true, Some(id)) => Reservation::Done(id),
        })
    }

    /// Links a reserved idempotency key to the job it created.
    pub async fn complete_idempotency(&self, tenant: &str, key: &str, job_id: &str) -> Result<()> {
        sqlx::query(&self.sql("UPDATE idempotency SET job_id = ? WHERE tenant = ? AND key = ?"))
            .bind(job_id)
            .bind(tenant)
            .bind(key)
            .execute(&self.pool)
            .await?;
        Ok(())
    }

    /// Frees a reservation whose request failed, so the client may retry with the key.
    pub async fn abandon_idempotency(&self, tenant: &str, key: &str) -> Result<()> {
        sqlx::query(&self.sql(
            "DELETE FROM idempotency WHERE tenant = ? AND key = ? AND job_id IS NULL \
             AND sweep_id IS NULL",
        ))
        .bind(tenant)
        .bind(key)
        .execute(&self.pool)
        .await?;
        Ok(())
    }
}
