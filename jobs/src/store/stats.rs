//! Queue figures for the Prometheus endpoint, across tenants.

use sqlx::Row;

use super::{now_ms, Result, Store};

/// Queue figures for monitoring.
pub struct QueueStats {
    pub by_status: Vec<(String, i64)>,
    pub oldest_queued_seconds: f64,
    pub started_jobs: i64,
    /// Sum over started jobs of the time from submission to first claim.
    pub queue_wait_seconds_sum: f64,
    /// The least time left on any running job's lease: negative means a worker stopped
    /// heartbeating and the reaper will requeue its job.
    pub min_lease_remaining_seconds: Option<f64>,
}

impl Store {
    /// Figures for the Prometheus endpoint, across tenants.
    pub async fn queue_stats(&self) -> Result<QueueStats> {
        let now = now_ms();
        let rows = sqlx::query(&self.sql("SELECT status, COUNT(*) AS n FROM jobs GROUP BY status"))
            .fetch_all(&self.pool)
            .await?;
        let mut by_status = Vec::new();
        for r in rows {
            by_status.push((r.try_get::<String, _>("status")?, r.try_get::<i64, _>("n")?));
        }
        let r = sqlx::query(&self.sql(
            "SELECT (SELECT MIN(created_at) FROM jobs WHERE status = 'queued') AS oldest, \
             (SELECT COUNT(*) FROM jobs WHERE started_at IS NOT NULL) AS started, \
             (SELECT CAST(COALESCE(SUM(started_at - created_at), 0) AS BIGINT) FROM jobs WHERE started_at IS NOT NULL) AS waited, \
             (SELECT MIN(lease_until) FROM jobs WHERE status IN ('running', 'cancelling')) AS lease",
        ))
        .fetch_one(&self.pool)
        .await?;
        let oldest: Option<i64> = r.try_get("oldest")?;
        let lease: Option<i64> = r.try_get("lease")?;
        Ok(QueueStats {
            by_status,
            oldest_queued_seconds: oldest.map_or(0.0, |t| (now - t) as f64 / 1000.0),
            started_jobs: r.try_get("started")?,
            queue_wait_seconds_sum: r.try_get::<i64, _>("waited")? as f64 / 1000.0,
            min_lease_remaining_seconds: lease.map(|t| (t - now) as f64 / 1000.0),
        })
    }
}
