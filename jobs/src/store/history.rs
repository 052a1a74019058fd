//! What a job logged: its metric rows and its events.

use serde::{Deserialize, Serialize};
use sqlx::Row;

use engine::train::{Metrics, MetricsRow};

use super::{now_ms, Result, Store, EVENT_LOCK, FENCE_LOCK, LIVE_ATTEMPT};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Event {
    pub seq: i64,
    pub at: i64,
    pub kind: String,
    pub detail: serde_json::Value,
}

impl Store {
    pub(super) async fn event(
        &self,
        job_id: &str,
        kind: &str,
        detail: serde_json::Value,
    ) -> Result<()> {
        self.event_in(&self.pool, job_id, kind, detail).await
    }

    /// The same, as part of a transaction (`executor`), which then also holds the row lock.
    pub(super) async fn event_in<'e>(
        &self,
        executor: impl sqlx::Executor<'e, Database = sqlx::Any>,
        job_id: &str,
        kind: &str,
        detail: serde_json::Value,
    ) -> Result<()> {
        let lock = self.pg_lock(EVENT_LOCK);
        sqlx::query(&self.sql(&format!(
            "INSERT INTO events (job_id, at, kind, detail) \
             SELECT id, ?, ?, ? FROM jobs WHERE id = ?{lock}",
        )))
        .bind(now_ms())
        .bind(kind)
        .bind(detail.to_string())
        .bind(job_id)
        .execute(executor)
        .await?;
        Ok(())
    }

    /// Appends metric rows, fenced by `attempt`; `false` when the attempt is stale.
    ///
    /// Each row is one statement that checks the fence and writes: a transaction that read
    /// first and wrote after would fail with SQLITE_BUSY (not wait) whenever another
    /// process wrote in between, which several workers on one file do all the time.
    pub async fn write_metrics(&self, id: &str, attempt: i64, rows: &[Metrics]) -> Result<bool> {
        let lock = self.pg_lock(FENCE_LOCK);
        let sql = self
            .sql(&format!(
                "INSERT INTO metrics (job_id, iteration, env_steps, row) \
                 SELECT id, ?, ?, ? FROM jobs WHERE {LIVE_ATTEMPT}{lock} \
                 ON CONFLICT (job_id, iteration) DO UPDATE SET env_steps = excluded.env_steps, \
                 row = excluded.row",
            ))
            .into_owned();
        for m in rows {
            let row = serde_json::to_string(&MetricsRow::from(m))?;
            let done = sqlx::query(&sql)
                .bind(m.iteration as i64)
                .bind(m.env_steps as i64)
                .bind(row)
                .bind(id)
                .bind(attempt)
                .execute(&self.pool)
                .await?;
            if done.rows_affected() == 0 {
                return Ok(false);
            }
        }
        Ok(true)
    }

    /// Metric rows with `env_steps > after_step`, oldest first.
    pub async fn metrics(&self, id: &str, after_step: i64, limit: i64) -> Result<Vec<MetricsRow>> {
        let rows = sqlx::query(&self.sql(
            "SELECT row FROM metrics WHERE job_id = ? AND env_steps > ? ORDER BY iteration LIMIT ?",
        ))
        .bind(id)
        .bind(after_step)
        .bind(limit)
        .fetch_all(&self.pool)
        .await?;
        rows.iter()
            .map(|r| Ok(serde_json::from_str(&r.try_get::<String, _>("row")?)?))
            .collect()
    }

    /// Events with `seq > after`, oldest first.
    pub async fn events(&self, id: &str, after: i64, limit: i64) -> Result<Vec<Event>> {
        let rows = sqlx::query(&self.sql("SELECT seq, at, kind, detail FROM events WHERE job_id = ? AND seq > ? ORDER BY seq LIMIT ?"))
            .bind(id)
            .bind(after)
            .bind(limit)
            .fetch_all(&self.pool)
            .await?;
        rows.iter()
            .map(|r| {
                Ok(Event {
                    seq: r.try_get("seq")?,
                    at: r.try_get("at")?,
                    kind: r.try_get("kind")?,
                    detail: serde_json::from_str(&r.try_get::<String, _>("detail")?)?,
                })
            })
            .collect()
    }
}
