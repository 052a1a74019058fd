//! The job store on SQLite: jobs and their queue, metrics, events and checkpoints.
//!
//! Many processes share one database file: WAL, a busy timeout, short write transactions,
//! and every write a worker makes is fenced by its attempt number, so a worker whose lease
//! was taken over changes nothing.

use std::str::FromStr;
use std::time::Duration;

use serde::{Deserialize, Serialize};
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};
use sqlx::{Row, SqlitePool};

use crate::spec::JobSpec;

#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("database error: {0}")]
    Db(#[from] sqlx::Error),
    #[error("migration failed: {0}")]
    Migrate(#[from] sqlx::migrate::MigrateError),
    #[error("stored JSON is invalid: {0}")]
    Json(#[from] serde_json::Error),
}

pub type Result<T> = std::result::Result<T, StoreError>;

/// Milliseconds since the Unix epoch.
pub fn now_ms() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_millis() as i64)
        .unwrap_or(0)
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Status {
    Queued,
    Running,
    Cancelling,
    Succeeded,
    Failed,
    Cancelled,
}

impl Status {
    pub const ALL: [Status; 6] = [
        Status::Queued,
        Status::Running,
        Status::Cancelling,
        Status::Succeeded,
        Status::Failed,
        Status::Cancelled,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            Status::Queued => "queued",
            Status::Running => "running",
            Status::Cancelling => "cancelling",
            Status::Succeeded => "succeeded",
            Status::Failed => "failed",
            Status::Cancelled => "cancelled",
        }
    }

    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|st| st.as_str() == s)
    }

    pub fn is_final(self) -> bool {
        matches!(self, Status::Succeeded | Status::Failed | Status::Cancelled)
    }
}

/// Training progress as the API shows it.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct JobProgress {
    pub env_steps: u64,
    pub total_steps: u64,
    pub episode_return: Option<f64>,
    pub goal_achievement: Option<f64>,
    pub g: Option<f64>,
    pub sigma: Option<f64>,
    pub steps_per_second: Option<f64>,
    pub eta_seconds: Option<f64>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct JobError {
    pub code: String,
    pub message: String,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Job {
    pub id: String,
    #[serde(skip)]
    pub seq: i64,
    #[serde(skip)]
    pub tenant: String,
    pub status: Status,
    pub task: String,
    pub attempt: i64,
    pub max_attempts: i64,
    pub created_at: i64,
    pub started_at: Option<i64>,
    pub finished_at: Option<i64>,
    /// The stored spec, validated when it was submitted, passed through as it is stored:
    /// reading a job does not parse it (`JobSpec` for the engine comes with a [`Claim`]).
    pub spec: Box<serde_json::value::RawValue>,
    pub progress: Option<JobProgress>,
    pub error: Option<JobError>,
}

/// A job a worker now holds, with the attempt number that fences its writes.
#[derive(Clone, Debug)]
pub struct Claim {
    pub id: String,
    pub attempt: i64,
    pub spec: JobSpec,
}

/// What a heartbeat tells the worker to do.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Beat {
    Continue,
    /// Cancellation was requested: stop and report `cancelled`.
    Cancel,
    /// The lease is gone (another attempt holds the job): stop and write nothing more.
    Lost,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Event {
    pub seq: i64,
    pub at: i64,
    pub kind: String,
    pub detail: serde_json::Value,
}

/// A stored checkpoint.
pub struct StoredCheckpoint {
    pub iteration: i64,
    pub weights: Vec<u8>,
    pub state: String,
}

fn checkpoint_row(r: &sqlx::sqlite::SqliteRow) -> Result<StoredCheckpoint> {
    Ok(StoredCheckpoint {
        iteration: r.try_get("iteration")?,
        weights: r.try_get("weights")?,
        state: r.try_get("state")?,
    })
}

/// A compiled policy module with its sha256 and metadata (JSON).
pub struct StoredPolicy {
    pub sha256: String,
    pub wasm: Vec<u8>,
    pub metadata: String,
    pub created_at: i64,
}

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

/// What an `Idempotency-Key` already stands for.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Reservation {
    /// First use: go ahead and create the job.
    New,
    /// The same request is being handled right now.
    InFlight,
    /// The key was used for a different request.
    OtherRequest,
    /// The same request created this job.
    Done(String),
}

pub fn sha256_hex(data: &[u8]) -> String {
    use sha2::Digest;
    hex::encode(sha2::Sha256::digest(data))
}

#[derive(Clone)]
pub struct Store {
    pool: SqlitePool,
}

const JOB_COLUMNS: &str =
    "seq, id, tenant, status, task, spec, attempt, max_attempts, created_at, \
     started_at, finished_at, progress, error_code, error_message";

fn job_from_row(r: &sqlx::sqlite::SqliteRow) -> Result<Job> {
    let status: String = r.try_get("status")?;
    let progress: Option<String> = r.try_get("progress")?;
    let code: Option<String> = r.try_get("error_code")?;
    let message: Option<String> = r.try_get("error_message")?;
    Ok(Job {
        seq: r.try_get("seq")?,
        id: r.try_get("id")?,
        tenant: r.try_get("tenant")?,
        status: Status::parse(&status).unwrap_or(Status::Failed),
        task: r.try_get("task")?,
        spec: serde_json::value::RawValue::from_string(r.try_get("spec")?)?,
        attempt: r.try_get("attempt")?,
        max_attempts: r.try_get("max_attempts")?,
        created_at: r.try_get("created_at")?,
        started_at: r.try_get("started_at")?,
        finished_at: r.try_get("finished_at")?,
        progress: progress.map(|p| serde_json::from_str(&p)).transpose()?,
        error: code.map(|code| JobError {
            code,
            message: message.unwrap_or_default(),
        }),
    })
}

impl Store {
    /// Opens (creating if needed) the database and brings its schema up to date.
    pub async fn open(url: &str) -> Result<Self> {
        let options = SqliteConnectOptions::from_str(url)?
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            .synchronous(SqliteSynchronous::Normal)
            .busy_timeout(Duration::from_secs(10))
            .foreign_keys(true);
        let pool = SqlitePoolOptions::new()
            .max_connections(8)
            .connect_with(options)
            .await?;
        sqlx::migrate!("../migrations").run(&pool).await?;
        Ok(Self { pool })
    }

    pub async fn ping(&self) -> Result<()> {
        sqlx::query("SELECT 1").execute(&self.pool).await?;
        Ok(())
    }

    async fn event(&self, job_id: &str, kind: &str, detail: serde_json::Value) -> Result<()> {
        sqlx::query("INSERT INTO events (job_id, at, kind, detail) VALUES (?, ?, ?, ?)")
            .bind(job_id)
            .bind(now_ms())
            .bind(kind)
            .bind(detail.to_string())
            .execute(&self.pool)
            .await?;
        Ok(())
    }

    pub async fn create_job(
        &self,
        tenant: &str,
        id: &str,
        spec: &JobSpec,
        max_attempts: i64,
    ) -> Result<Job> {
        let now = now_ms();
        // The job and its first event commit together, so no worker can log `running` first.
        let mut tx = self.pool.begin().await?;
        let row = sqlx::query(&format!(
            "INSERT INTO jobs (id, tenant, status, task, spec, max_attempts, created_at) \
             VALUES (?, ?, 'queued', ?, ?, ?, ?) RETURNING {JOB_COLUMNS}"
        ))
        .bind(id)
        .bind(tenant)
        .bind(&spec.task)
        .bind(serde_json::to_string(spec)?)
        .bind(max_attempts)
        .bind(now)
        .fetch_one(&mut *tx)
        .await?;
        sqlx::query("INSERT INTO events (job_id, at, kind, detail) VALUES (?, ?, 'queued', '{}')")
            .bind(id)
            .bind(now)
            .execute(&mut *tx)
            .await?;
        tx.commit().await?;
        job_from_row(&row)
    }

    /// A tenant's job; another tenant's job is `None`, as a missing one.
    pub async fn get_job(&self, tenant: &str, id: &str) -> Result<Option<Job>> {
        let row = sqlx::query(&format!(
            "SELECT {JOB_COLUMNS} FROM jobs WHERE id = ? AND tenant = ?"
        ))
        .bind(id)
        .bind(tenant)
        .fetch_optional(&self.pool)
        .await?;
        row.as_ref().map(job_from_row).transpose()
    }

    /// Newest first; `before` is the `seq` of the last job of the previous page.
    pub async fn list_jobs(
        &self,
        tenant: &str,
        before: Option<i64>,
        limit: i64,
        status: Option<Status>,
        task: Option<&str>,
    ) -> Result<Vec<Job>> {
        let rows = sqlx::query(&format!(
            "SELECT {JOB_COLUMNS} FROM jobs WHERE tenant = ? AND seq < ? \
             AND (? IS NULL OR status = ?) AND (? IS NULL OR task = ?) ORDER BY seq DESC LIMIT ?"
        ))
        .bind(tenant)
        .bind(before.unwrap_or(i64::MAX))
        .bind(status.map(Status::as_str))
        .bind(status.map(Status::as_str))
        .bind(task)
        .bind(task)
        .bind(limit)
        .fetch_all(&self.pool)
        .await?;
        rows.iter().map(job_from_row).collect()
    }

    /// Requests cancellation. A queued job is cancelled at once; a running one is marked
    /// `cancelling` for its worker to honour. Returns the job as it now is, or `None`.
    pub async fn request_cancel(&self, tenant: &str, id: &str) -> Result<Option<Job>> {
        let now = now_ms();
        sqlx::query(
            "UPDATE jobs SET status = CASE status WHEN 'queued' THEN 'cancelled' ELSE 'cancelling' END, \
             finished_at = CASE status WHEN 'queued' THEN ? ELSE finished_at END \
             WHERE id = ? AND tenant = ? AND status IN ('queued', 'running')",
        )
        .bind(now)
        .bind(id)
        .bind(tenant)
        .execute(&self.pool)
        .await?;
        let job = self.get_job(tenant, id).await?;
        if let Some(j) = &job {
            if matches!(j.status, Status::Cancelling | Status::Cancelled) {
                self.event(id, "cancel_requested", serde_json::json!({}))
                    .await?;
            }
        }
        Ok(job)
    }

    /// Takes the oldest runnable queued job with a lease (one statement: atomic).
    pub async fn claim(&self, worker: &str, lease_ms: i64) -> Result<Option<Claim>> {
        let now = now_ms();
        let row = sqlx::query(
            "UPDATE jobs SET status = 'running', attempt = attempt + 1, worker = ?, lease_until = ?, \
             started_at = COALESCE(started_at, ?) \
             WHERE seq = (SELECT seq FROM jobs WHERE status = 'queued' AND not_before <= ? ORDER BY seq LIMIT 1) \
             RETURNING id, attempt, spec",
        )
        .bind(worker)
        .bind(now + lease_ms)
        .bind(now)
        .bind(now)
        .fetch_optional(&self.pool)
        .await?;
        let Some(row) = row else {
            return Ok(None);
        };
        let claim = Claim {
            id: row.try_get("id")?,
            attempt: row.try_get("attempt")?,
            spec: serde_json::from_str(&row.try_get::<String, _>("spec")?)?,
        };
        self.event(
            &claim.id,
            "running",
            serde_json::json!({"attempt": claim.attempt, "worker": worker}),
        )
        .await?;
        Ok(Some(claim))
    }

    /// Renews the lease, fenced by `attempt`, and records `progress` when given.
    pub async fn heartbeat(
        &self,
        id: &str,
        attempt: i64,
        lease_ms: i64,
        progress: Option<&JobProgress>,
    ) -> Result<Beat> {
        let progress = progress.map(serde_json::to_string).transpose()?;
        let row = sqlx::query(
            "UPDATE jobs SET lease_until = ?, progress = COALESCE(?, progress) \
             WHERE id = ? AND attempt = ? AND status IN ('running', 'cancelling') RETURNING status",
        )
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

    /// Appends metric rows, fenced by `attempt`; `false` when the attempt is stale.
    ///
    /// Each row is one statement that checks the fence and writes: a transaction that read
    /// first and wrote after would fail with SQLITE_BUSY (not wait) whenever another
    /// process wrote in between, which several workers on one file do all the time.
    pub async fn write_metrics(
        &self,
        id: &str,
        attempt: i64,
        rows: &[(u64, u64, String)],
    ) -> Result<bool> {
        for (iteration, env_steps, row) in rows {
            let done = sqlx::query(
                "INSERT OR REPLACE INTO metrics (job_id, iteration, env_steps, row) \
                 SELECT id, ?, ?, ? FROM jobs \
                 WHERE id = ? AND attempt = ? AND status IN ('running', 'cancelling')",
            )
            .bind(*iteration as i64)
            .bind(*env_steps as i64)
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

    /// Stores the checkpoint, fenced by `attempt`; `false` when the attempt is stale.
    pub async fn save_checkpoint(
        &self,
        id: &str,
        attempt: i64,
        iteration: u64,
        weights: &[u8],
        state: &str,
    ) -> Result<bool> {
        let done = sqlx::query(
            "INSERT OR REPLACE INTO checkpoints (job_id, iteration, weights, state) \
             SELECT id, ?, ?, ? FROM jobs WHERE id = ? AND attempt = ? AND status IN ('running', 'cancelling')",
        )
        .bind(iteration as i64)
        .bind(weights)
        .bind(state)
        .bind(id)
        .bind(attempt)
        .execute(&self.pool)
        .await?;
        Ok(done.rows_affected() == 1)
    }

    /// Stores the job's compiled policy, fenced by `attempt`; `false` when the attempt is
    /// stale. A later attempt's policy replaces an earlier one.
    pub async fn save_policy(
        &self,
        id: &str,
        attempt: i64,
        wasm: &[u8],
        metadata: &str,
    ) -> Result<bool> {
        let done = sqlx::query(
            "INSERT OR REPLACE INTO policies (job_id, sha256, wasm, metadata, created_at) \
             SELECT id, ?, ?, ?, ? FROM jobs WHERE id = ? AND attempt = ? AND status IN ('running', 'cancelling')",
        )
        .bind(sha256_hex(wasm))
        .bind(wasm)
        .bind(metadata)
        .bind(now_ms())
        .bind(id)
        .bind(attempt)
        .execute(&self.pool)
        .await?;
        Ok(done.rows_affected() == 1)
    }

    /// The tenant's job's compiled policy, if it has one.
    pub async fn policy(&self, tenant: &str, id: &str) -> Result<Option<StoredPolicy>> {
        let row = sqlx::query(
            "SELECT p.sha256, p.wasm, p.metadata, p.created_at FROM policies p \
             JOIN jobs j ON j.id = p.job_id WHERE p.job_id = ? AND j.tenant = ?",
        )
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
            }),
            None => None,
        })
    }

    /// The tenant's job's latest checkpoint, read only.
    pub async fn checkpoint(&self, tenant: &str, id: &str) -> Result<Option<StoredCheckpoint>> {
        let row = sqlx::query(
            "SELECT c.iteration, c.weights, c.state FROM checkpoints c \
             JOIN jobs j ON j.id = c.job_id WHERE c.job_id = ? AND j.tenant = ?",
        )
        .bind(id)
        .bind(tenant)
        .fetch_optional(&self.pool)
        .await?;
        row.as_ref().map(checkpoint_row).transpose()
    }

    /// The job's checkpoint; metric rows past it (written by a dead attempt) are dropped,
    /// so the history the resumed attempt extends has no gaps or repeats.
    pub async fn resume_point(&self, id: &str, attempt: i64) -> Result<Option<StoredCheckpoint>> {
        let row = sqlx::query("SELECT iteration, weights, state FROM checkpoints WHERE job_id = ?")
            .bind(id)
            .fetch_optional(&self.pool)
            .await?;
        let ck = row.as_ref().map(checkpoint_row).transpose()?;
        let keep = ck.as_ref().map_or(0, |c| c.iteration);
        sqlx::query(
            "DELETE FROM metrics WHERE job_id = ? AND iteration > ? \
             AND EXISTS (SELECT 1 FROM jobs WHERE id = ? AND attempt = ?)",
        )
        .bind(id)
        .bind(keep)
        .bind(id)
        .bind(attempt)
        .execute(&self.pool)
        .await?;
        if let Some(c) = &ck {
            self.event(
                id,
                "resumed",
                serde_json::json!({"attempt": attempt, "iteration": c.iteration}),
            )
            .await?;
        }
        Ok(ck)
    }

    /// Ends the attempt's job with a final status, fenced by `attempt`.
    pub async fn finish(
        &self,
        id: &str,
        attempt: i64,
        status: Status,
        error: Option<&JobError>,
    ) -> Result<bool> {
        let done = sqlx::query(
            "UPDATE jobs SET status = ?, finished_at = ?, lease_until = NULL, error_code = ?, error_message = ? \
             WHERE id = ? AND attempt = ? AND status IN ('running', 'cancelling')",
        )
        .bind(status.as_str())
        .bind(now_ms())
        .bind(error.map(|e| e.code.as_str()))
        .bind(error.map(|e| e.message.as_str()))
        .bind(id)
        .bind(attempt)
        .execute(&self.pool)
        .await?;
        let ok = done.rows_affected() == 1;
        if ok {
            let detail = match error {
                Some(e) => {
                    serde_json::json!({"attempt": attempt, "code": e.code, "message": e.message})
                }
                None => serde_json::json!({"attempt": attempt}),
            };
            self.event(id, status.as_str(), detail).await?;
        }
        Ok(ok)
    }

    /// Hands a running job back to the queue at once (graceful shutdown).
    pub async fn release(&self, id: &str, attempt: i64) -> Result<bool> {
        let done = sqlx::query(
            "UPDATE jobs SET status = 'queued', lease_until = NULL, worker = NULL \
             WHERE id = ? AND attempt = ? AND status = 'running'",
        )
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

    /// Requeues jobs whose lease expired (with backoff), or fails them after
    /// `max_attempts`, keeping the reason. Returns how many jobs it touched.
    pub async fn reap(&self, backoff_ms: i64) -> Result<u64> {
        let now = now_ms();
        let expired = sqlx::query(
            "SELECT id, attempt, max_attempts, status FROM jobs \
             WHERE status IN ('running', 'cancelling') AND lease_until < ?",
        )
        .bind(now)
        .fetch_all(&self.pool)
        .await?;
        let mut touched = 0;
        for r in expired {
            let id: String = r.try_get("id")?;
            let attempt: i64 = r.try_get("attempt")?;
            let max: i64 = r.try_get("max_attempts")?;
            let status: String = r.try_get("status")?;
            let (next, code) = if status == "cancelling" {
                ("cancelled", None)
            } else if attempt >= max {
                ("failed", Some("lease_expired"))
            } else {
                ("queued", None)
            };
            let done = sqlx::query(
                "UPDATE jobs SET status = ?, lease_until = NULL, worker = NULL, not_before = ?, \
                 error_code = ?, error_message = ?, finished_at = CASE WHEN ? = 'queued' THEN NULL ELSE ? END \
                 WHERE id = ? AND attempt = ? AND status IN ('running', 'cancelling') AND lease_until < ?",
            )
            .bind(next)
            .bind(now + backoff_ms * attempt)
            .bind(code)
            .bind(code.map(|_| format!("the worker stopped renewing its lease {max} times")))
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
                    serde_json::json!({"attempt": attempt, "reason": "lease_expired"}),
                )
                .await?;
            }
        }
        Ok(touched)
    }

    /// Creates an API key for `tenant`; returns the key, which is stored only as a hash.
    pub async fn create_key(&self, tenant: &str) -> Result<String> {
        use rand::RngCore;
        let mut bytes = [0u8; 24];
        rand::rng().fill_bytes(&mut bytes);
        let key = format!("gage_{}", hex::encode(bytes));
        sqlx::query("INSERT INTO api_keys (hash, tenant, created_at) VALUES (?, ?, ?)")
            .bind(sha256_hex(key.as_bytes()))
            .bind(tenant)
            .bind(now_ms())
            .execute(&self.pool)
            .await?;
        Ok(key)
    }

    pub async fn has_keys(&self) -> Result<bool> {
        Ok(sqlx::query("SELECT 1 FROM api_keys LIMIT 1")
            .fetch_optional(&self.pool)
            .await?
            .is_some())
    }

    /// The tenant a key belongs to, or `None` for an unknown key.
    pub async fn tenant_for_key(&self, key: &str) -> Result<Option<String>> {
        let row = sqlx::query("SELECT tenant FROM api_keys WHERE hash = ?")
            .bind(sha256_hex(key.as_bytes()))
            .fetch_optional(&self.pool)
            .await?;
        Ok(row.map(|r| r.try_get("tenant")).transpose()?)
    }

    /// Reserves an idempotency key for a request (by its hash) before the job exists.
    pub async fn reserve_idempotency(
        &self,
        tenant: &str,
        key: &str,
        request_hash: &str,
    ) -> Result<Reservation> {
        let inserted = sqlx::query(
            "INSERT INTO idempotency (tenant, key, request_hash, created_at) VALUES (?, ?, ?, ?) \
             ON CONFLICT (tenant, key) DO NOTHING",
        )
        .bind(tenant)
        .bind(key)
        .bind(request_hash)
        .bind(now_ms())
        .execute(&self.pool)
        .await?;
        if inserted.rows_affected() == 1 {
            return Ok(Reservation::New);
        }
        let row = sqlx::query(
            "SELECT request_hash, job_id FROM idempotency WHERE tenant = ? AND key = ?",
        )
        .bind(tenant)
        .bind(key)
        .fetch_one(&self.pool)
        .await?;
        let hash: String = row.try_get("request_hash")?;
        let job: Option<String> = row.try_get("job_id")?;
        Ok(match (hash == request_hash, job) {
            (false, _) => Reservation::OtherRequest,
            (true, None) => Reservation::InFlight,
            (true, Some(id)) => Reservation::Done(id),
        })
    }

    /// Links a reserved idempotency key to the job it created.
    pub async fn complete_idempotency(&self, tenant: &str, key: &str, job_id: &str) -> Result<()> {
        sqlx::query("UPDATE idempotency SET job_id = ? WHERE tenant = ? AND key = ?")
            .bind(job_id)
            .bind(tenant)
            .bind(key)
            .execute(&self.pool)
            .await?;
        Ok(())
    }

    /// Frees a reservation whose request failed, so the client may retry with the key.
    pub async fn abandon_idempotency(&self, tenant: &str, key: &str) -> Result<()> {
        sqlx::query("DELETE FROM idempotency WHERE tenant = ? AND key = ? AND job_id IS NULL")
            .bind(tenant)
            .bind(key)
            .execute(&self.pool)
            .await?;
        Ok(())
    }

    /// Figures for the Prometheus endpoint, across tenants.
    pub async fn queue_stats(&self) -> Result<QueueStats> {
        let now = now_ms();
        let rows = sqlx::query("SELECT status, COUNT(*) AS n FROM jobs GROUP BY status")
            .fetch_all(&self.pool)
            .await?;
        let mut by_status = Vec::new();
        for r in rows {
            by_status.push((r.try_get::<String, _>("status")?, r.try_get::<i64, _>("n")?));
        }
        let r = sqlx::query(
            "SELECT (SELECT MIN(created_at) FROM jobs WHERE status = 'queued') AS oldest, \
             (SELECT COUNT(*) FROM jobs WHERE started_at IS NOT NULL) AS started, \
             (SELECT COALESCE(SUM(started_at - created_at), 0) FROM jobs WHERE started_at IS NOT NULL) AS waited, \
             (SELECT MIN(lease_until) FROM jobs WHERE status IN ('running', 'cancelling')) AS lease",
        )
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

    /// Metric rows (JSON objects) with `env_steps > after_step`, oldest first.
    pub async fn metrics(
        &self,
        id: &str,
        after_step: i64,
        limit: i64,
    ) -> Result<Vec<serde_json::Value>> {
        let rows = sqlx::query(
            "SELECT row FROM metrics WHERE job_id = ? AND env_steps > ? ORDER BY iteration LIMIT ?",
        )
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
        let rows = sqlx::query("SELECT seq, at, kind, detail FROM events WHERE job_id = ? AND seq > ? ORDER BY seq LIMIT ?")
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

#[cfg(test)]
mod tests {
    use super::*;

    async fn temp_store(dir: &std::path::Path) -> Store {
        Store::open(&format!("sqlite://{}", dir.join("t.db").display()))
            .await
            .unwrap()
    }

    #[tokio::test]
    async fn a_concurrent_duplicate_is_in_flight_until_completed() {
        let dir = tempfile::tempdir().unwrap();
        let store = temp_store(dir.path()).await;
        let reserve = |t: &'static str, h: &'static str| store.reserve_idempotency(t, "k", h);
        assert_eq!(reserve("t", "h1").await.unwrap(), Reservation::New);
        assert_eq!(reserve("t", "h1").await.unwrap(), Reservation::InFlight);
        assert_eq!(reserve("t", "h2").await.unwrap(), Reservation::OtherRequest);
        // Another tenant's key of the same name is its own.
        assert_eq!(reserve("u", "h2").await.unwrap(), Reservation::New);
        let spec = JobSpec::from_json(r#"{"task": "pendulum", "total_steps": 10}"#).unwrap();
        store.create_job("t", "j1", &spec, 3).await.unwrap();
        store.complete_idempotency("t", "k", "j1").await.unwrap();
        assert_eq!(
            store.reserve_idempotency("t", "k", "h1").await.unwrap(),
            Reservation::Done("j1".into())
        );
    }

    #[tokio::test]
    async fn stale_attempts_write_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let store = temp_store(dir.path()).await;
        let spec = JobSpec::from_json(r#"{"task": "pendulum", "total_steps": 10}"#).unwrap();
        store.create_job("t", "j", &spec, 3).await.unwrap();
        let first = store.claim("w1", -1).await.unwrap().unwrap(); // lease already expired
        assert_eq!(store.reap(0).await.unwrap(), 1);
        let second = store.claim("w2", 60_000).await.unwrap().unwrap();
        assert_eq!((first.attempt, second.attempt), (1, 2));
        let p = JobProgress::default();
        assert_eq!(
            store.heartbeat("j", 1, 1000, Some(&p)).await.unwrap(),
            Beat::Lost
        );
        assert!(!store
            .write_metrics("j", 1, &[(1, 10, "{}".into())])
            .await
            .unwrap());
        assert!(!store.save_checkpoint("j", 1, 1, b"w", "{}").await.unwrap());
        assert!(!store.finish("j", 1, Status::Succeeded, None).await.unwrap());
        assert_eq!(
            store.heartbeat("j", 2, 1000, Some(&p)).await.unwrap(),
            Beat::Continue
        );
        assert!(store.finish("j", 2, Status::Succeeded, None).await.unwrap());
    }
}
