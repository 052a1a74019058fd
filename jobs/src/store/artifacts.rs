//! What a job produces: its latest checkpoint (typed, decoded here once) and its
//! compiled policy.

use serde::{Deserialize, Serialize};
use sqlx::any::AnyRow;
use sqlx::Row;

use engine::train::Checkpoint;

use super::{now_ms, Result, Store, StoreError, FENCE_LOCK, LIVE_ATTEMPT};

/// A compiled policy module with its sha256 and metadata (JSON), and for a job's final
/// policy its deterministic evaluation.
pub struct StoredPolicy {
    pub sha256: String,
    pub wasm: Vec<u8>,
    pub metadata: String,
    pub created_at: i64,
    pub evaluation: Option<Evaluation>,
}

/// A policy module run deterministically in the sandbox on fixed episodes.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    pub episodes: usize,
    pub seed: u64,
    pub mean_return: f64,
    pub mean_goal_achievement: f64,
}

fn checkpoint_row(r: &AnyRow) -> Result<Checkpoint> {
    let weights: Vec<u8> = r.try_get("weights")?;
    let state: String = r.try_get("state")?;
    Checkpoint::decode(weights, &state).map_err(StoreError::BadCheckpoint)
}

fn evaluation(r: &AnyRow) -> Result<Option<Evaluation>> {
    let text: Option<String> = r.try_get("evaluation")?;
    Ok(text.map(|t| serde_json::from_str(&t)).transpose()?)
}

impl Store {
    /// Stores the checkpoint, fenced by `attempt`; `false` when the attempt is stale.
    pub async fn save_checkpoint(&self, id: &str, attempt: i64, ck: &Checkpoint) -> Result<bool> {
        let state = ck.state_json().map_err(StoreError::BadCheckpoint)?;
        let lock = self.pg_lock(FENCE_LOCK);
        let done = sqlx::query(&self.sql(&format!(
            "INSERT INTO checkpoints (job_id, iteration, weights, state) \
             SELECT id, ?, ?, ? FROM jobs WHERE {LIVE_ATTEMPT}{lock} \
             ON CONFLICT (job_id) DO UPDATE SET iteration = excluded.iteration, \
             weights = excluded.weights, state = excluded.state",
        )))
        .bind(ck.iteration() as i64)
        .bind(&ck.weights)
        .bind(state)
        .bind(id)
        .bind(attempt)
        .execute(&self.pool)
        .await?;
        if done.rows_affected() == 0 {
            return Ok(false);
        }
        // This attempt made progress: it does not count towards `max_attempts`.
        sqlx::query(&self.sql(&format!(
            "UPDATE jobs SET stalled_attempts = 0 WHERE {LIVE_ATTEMPT}"
        )))
        .bind(id)
        .bind(attempt)
        .execute(&self.pool)
        .await?;
        Ok(true)
    }

    /// The tenant's job's latest checkpoint, read only.
    pub async fn checkpoint(&self, tenant: &str, id: &str) -> Result<Option<Checkpoint>> {
        let row = sqlx::query(&self.sql(
            "SELECT c.weights, c.state FROM checkpoints c \
             JOIN jobs j ON j.id = c.job_id WHERE c.job_id = ? AND j.tenant = ?",
        ))
        .bind(id)
        .bind(tenant)
        .fetch_optional(&self.pool)
        .await?;
        row.as_ref().map(checkpoint_row).transpose()
    }

    /// The job's checkpoint; metric rows past it (written by a dead attempt) are dropped,
    /// so the history the resumed attempt extends has no gaps or repeats.
    pub async fn resume_point(&self, id: &str, attempt: i64) -> Result<Option<Checkpoint>> {
        let row = sqlx::query(
            &self.sql("SELECT iteration, weights, state FROM checkpoints WHERE job_id = ?"),
        )
        .bind(id)
        .fetch_optional(&self.pool)
        .await?;
        let keep: i64 = match &row {
            Some(r) => r.try_get("iteration")?,
            None => 0,
        };
        let lock = self.pg_lock(FENCE_LOCK);
        sqlx::query(&self.sql(&format!(
            "DELETE FROM metrics WHERE job_id = ? AND iteration > ? \
             AND EXISTS (SELECT 1 FROM jobs WHERE {LIVE_ATTEMPT}{lock})",
        )))
        .bind(id)
        .bind(keep)
        .bind(id)
        .bind(attempt)
        .execute(&self.pool)
        .await?;
        if row.is_some() {
            self.event(
                id,
                "resumed",
                serde_json::json!({"attempt": attempt, "iteration": keep}),
            )
            .await?;
        }
        row.as_ref().map(checkpoint_row).transpose()
    }

    /// Stores the job's compiled policy, fenced by `attempt`; `false` when the attempt is
    /// stale. A later attempt's policy replaces an earlier one.
    pub async fn save_policy(&self, id: &str, attempt: i64, p: &StoredPolicy) -> Result<bool> {
        let lock = self.pg_lock(FENCE_LOCK);
        let done = sqlx::query(&self.sql(&format!(
            "INSERT INTO policies (job_id, sha256, wasm, metadata, created_at, evaluation) \
             SELECT id, ?, ?, ?, ?, ? FROM jobs WHERE {LIVE_ATTEMPT}{lock} \
             ON CONFLICT (job_id) DO UPDATE SET sha256 = excluded.sha256, wasm = excluded.wasm, \
             metadata = excluded.metadata, created_at = excluded.created_at, \
             evaluation = excluded.evaluation",
        )))
        .bind(&p.sha256)
        .bind(&p.wasm)
        .bind(&p.metadata)
        .bind(now_ms())
        .bind(
            p.evaluation
                .map(|e| serde_json::to_string(&e))
                .transpose()?,
        )
        .bind(id)
        .bind(attempt)
        .execute(&self.pool)
        .await?;
        Ok(done.rows_affected() == 1)
    }

    /// The tenant's job's compiled policy, if it has one.
    pub async fn policy(&self, tenant: &str, id: &str) -> Result<Option<StoredPolicy>> {
        let row = sqlx::query(&self.sql(
            "SELECT p.sha256, p.wasm, p.metadata, p.created_at, p.evaluation FROM policies p \
             JOIN jobs j ON j.id = p.job_id WHERE p.job_id = ? AND j.tenant = ?",
        ))
        .bind(id)
        .bind(tenant)
        .fetch_optional(&self.pool)
        .await?;
        Ok(match row {
            Some(r) => Some(StoredPolicy {
                sha256: r.try_get("sha256")?,
                wasm: r.try_get("wasm")?,
                metadata: r.try_get("metadata")?,
                created_at: r.try_get("created_at")?,
                evaluation: evaluation(&r)?,
            }),
            None => None,
        })
    }

    /// The evaluations of a sweep's children's final policies, by job id.
    pub async fn sweep_evaluations(&self, sweep_id: &str) -> Result<Vec<(String, Evaluation)>> {
        let rows = sqlx::query(&self.sql(
            "SELECT p.job_id, p.evaluation FROM policies p JOIN jobs j ON j.id = p.job_id \
             WHERE j.sweep_id = ? AND p.evaluation IS NOT NULL",
        ))
        .bind(sweep_id)
        .fetch_all(&self.pool)
        .await?;
        rows.iter()
            .filter_map(|r| match (r.try_get("job_id"), evaluation(r)) {
                (Ok(id), Ok(Some(e))) => Some(Ok((id, e))),
                (Err(e), _) => Some(Err(e.into())),
                (_, Err(e)) => Some(Err(e)),
                (Ok(_), Ok(None)) => None,
            })
            .collect()
    }
}
