//! Leases: a worker's heartbeat, and the ends of an attempt (finished, handed back,
//! expired and requeued or failed).

use sqlx::Row;

use super::{now_ms, ErrorCode, JobError, JobProgress, Result, Status, Store, LIVE_ATTEMPT};

/// What a heartbeat tells the worker to do.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Beat {
    Continue,
    /// Cancellation was requested: stop and report `cancelled`.
    Cancel,
    /// The lease is gone (another attempt holds the job): stop and write nothing more.
    Lost,
}

impl Store {
    /// Renews the lease, fenced by `attempt`, and records `progress` when given.
    pub async fn heartbeat(
        &self,
        id: &str,
        attempt: i64,
        lease_ms: i64,
        progress: Option<&JobProgress>,
    ) -> Result<Beat> {
        let progress = progress.map(serde_json::to_string).transpose()?;
        let row = sqlx::query(&self.sql(&format!(
            "UPDATE jobs SET lease_until = ?, progress = COALESCE(?, progress) \
             WHERE {LIVE_ATTEMPT} RETURNING status",
        )))
        .bind(now_ms() + lease_ms)
        .bind(progress)
        .bind(id)
        .bind(attempt)
        .fetch_optional(&self.pool)
        .await?;
        Ok(match row {
            None => Beat::Lost,
            Some(r) if r.try_get::<String, _>("status")? == "cancelling" => Beat::Cancel,
            Some(_) => Beat::Continue,
        })
    }

    /// Ends the attempt's job with a final status, fenced by `attempt`.
    pub async fn finish(
        &self,
        id: &str,
        attempt: i64,
        status: Status,
        error: Option<&JobError>,
    ) -> Result<bool> {
        // The state and its event in one transaction: a worker that repeats this call after
        // a lost connection finds either both or neither.
        let mut tx = self.pool.begin().await?;
        let done = sqlx::query(&self.sql(&format!(
            "UPDATE jobs SET status = ?, finished_at = ?, lease_until = NULL, error_code = ?, error_message = ? \
             WHERE {LIVE_ATTEMPT}",
        )))
        .bind(status.as_str())
        .bind(now_ms())
        .bind(error.map(|e| e.code.as_str()))
        .bind(error.map(|e| e.message.as_str()))
        .bind(id)
        .bind(attempt)
        .execute(&mut *tx)
        .await?;
        let ok = done.rows_affected() == 1;
        if ok {
            let detail = match error {
                Some(e) => {
                    serde_json::json!({"attempt": attempt, "code": e.code, "message": e.message})
                }
                None => serde_json::json!({"attempt": attempt}),
            };
            self.event_in(&mut *tx, id, status.as_str(), detail).await?;
        }
        tx.commit().await?;
        Ok(ok)
    }

    /// Hands a running job back to the queue at once (graceful shutdown).
    pub async fn release(&self, id: &str, attempt: i64) -> Result<bool> {
        let done = sqlx::query(&self.sql(
            "UPDATE jobs SET status = 'queued', lease_until = NULL, worker = NULL \
             WHERE id = ? AND attempt = ? AND status = 'running'",
        ))
        .bind(id)
        .bind(attempt)
        .execute(&self.pool)
        .await?;
        let ok = done.rows_affected() == 1;
        if ok {
            self.event(
                id,
                "requeued",
                serde_json::json!({"attempt": attempt, "reason": "shutdown"}),
            )
            .await?;
        }
        Ok(ok)
    }

    /// Requeues jobs whose lease expired (with a backoff that grows with the attempts in
    /// a row that stored no checkpoint), or fails them once `max_attempts` attempts in a
    /// row died that way, keeping the reason. Returns how many jobs it touched.
    pub async fn reap(&self, backoff_ms: i64) -> Result<u64> {
        let now = now_ms();
        let expired = sqlx::query(&self.sql(
            "SELECT id, attempt, max_attempts, stalled_attempts, status FROM jobs \
             WHERE status IN ('running', 'cancelling') AND lease_until < ?",
        ))
        .bind(now)
        .fetch_all(&self.pool)
        .await?;
        let mut touched = 0;
        for r in expired {
            let id: String = r.try_get("id")?;
            let attempt: i64 = r.try_get("attempt")?;
            let max: i64 = r.try_get("max_attempts")?;
            let stalled = r.try_get::<i64, _>("stalled_attempts")? + 1;
            let status: String = r.try_get("status")?;
            let (next, code) = if status == "cancelling" {
                ("cancelled", None)
            } else if stalled >= max {
                ("failed", Some(ErrorCode::LeaseExpired.as_str()))
            } else {
                ("queued", None)
            };
            let message = code.map(|_| {
                format!(
                    "{stalled} attempts in a row ended without storing a checkpoint \
                     (the worker stopped renewing its lease each time)"
                )
            });
            let done = sqlx::query(&self.sql(&format!(
                "UPDATE jobs SET status = ?, lease_until = NULL, worker = NULL, not_before = ?, \
                 stalled_attempts = ?, error_code = ?, error_message = ?, \
                 finished_at = CASE WHEN ? = 'queued' THEN NULL ELSE ? END \
                 WHERE {LIVE_ATTEMPT} AND lease_until < ?",
            )))
            .bind(next)
            .bind(now + backoff_ms * stalled)
            .bind(stalled)
            .bind(code)
            .bind(message)
            .bind(next)
            .bind(now)
            .bind(&id)
            .bind(attempt)
            .bind(now)
            .execute(&self.pool)
            .await?;
            if done.rows_affected() == 1 {
                touched += 1;
                let kind = if next == "queued" { "requeued" } else { next };
                self.event(
                    &id,
                    kind,
                    serde_json::json!({"attempt": attempt, "reason": "lease_expired", "stalled_attempts": stalled}),
                )
                .await?;
            }
        }
        Ok(touched)
    }
}
