//! Jobs and their queue: submission, reading, listing, cancellation, and the claim that
//! hands a queued job to a worker.

use serde::{Deserialize, Serialize};
use sqlx::Row;

use engine::spec::JobSpec;

use super::{now_ms, Backend, Result, Store};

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

/// Why a job or an evaluation failed, as its `error.code`; stored by name.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ErrorCode {
    /// The spec does not build a trainer (checked at submission, so rare).
    InvalidSpec,
    /// The job's uploaded model no longer loads.
    InvalidModel,
    /// The job's uploaded model is no longer stored.
    ModelMissing,
    /// The job's estimated memory is above the worker's budget.
    ResourceLimit,
    /// The stored checkpoint does not decode.
    BadCheckpoint,
    /// A loss or a network output became NaN or infinite.
    NonFinite,
    /// Training failed otherwise.
    TrainError,
    /// The checkpoint could not be made or stored.
    CheckpointFailed,
    /// The trained policy could not be compiled to its module.
    ExportFailed,
    /// `max_attempts` attempts in a row ended without storing a checkpoint.
    LeaseExpired,
    /// The job's or evaluation's code panicked on the worker.
    Panicked,
    /// The sandbox refused the module or stopped it (fuel, memory, a trap).
    Sandbox,
    /// The evaluation ran past its wall-time limit.
    WallTimeLimit,
    /// An episode's return, goal achievement or metric was not finite.
    NonFiniteResult,
    /// The evaluation failed otherwise.
    EvaluationFailed,
    /// The evaluation's worker stopped answering too many times.
    WorkerLost,
}

impl ErrorCode {
    /// The codes a job may end with.
    pub const JOBS: [ErrorCode; 11] = [
        ErrorCode::InvalidSpec,
        ErrorCode::InvalidModel,
        ErrorCode::ModelMissing,
        ErrorCode::ResourceLimit,
        ErrorCode::BadCheckpoint,
        ErrorCode::NonFinite,
        ErrorCode::TrainError,
        ErrorCode::CheckpointFailed,
        ErrorCode::ExportFailed,
        ErrorCode::LeaseExpired,
        ErrorCode::Panicked,
    ];
    /// The codes an evaluation may end with.
    pub const EVALUATIONS: [ErrorCode; 6] = [
        ErrorCode::Sandbox,
        ErrorCode::WallTimeLimit,
        ErrorCode::NonFiniteResult,
        ErrorCode::EvaluationFailed,
        ErrorCode::WorkerLost,
        ErrorCode::Panicked,
    ];

    /// The name clients see and the store keeps.
    pub fn as_str(self) -> &'static str {
        match self {
            ErrorCode::InvalidSpec => "invalid_spec",
            ErrorCode::InvalidModel => "invalid_model",
            ErrorCode::ModelMissing => "model_missing",
            ErrorCode::ResourceLimit => "resource_limit",
            ErrorCode::BadCheckpoint => "bad_checkpoint",
            ErrorCode::NonFinite => "non_finite",
            ErrorCode::TrainError => "train_error",
            ErrorCode::CheckpointFailed => "checkpoint_failed",
            ErrorCode::ExportFailed => "export_failed",
            ErrorCode::LeaseExpired => "lease_expired",
            ErrorCode::Panicked => "panicked",
            ErrorCode::Sandbox => "sandbox",
            ErrorCode::WallTimeLimit => "wall_time_limit",
            ErrorCode::NonFiniteResult => "non_finite_result",
            ErrorCode::EvaluationFailed => "evaluation_failed",
            ErrorCode::WorkerLost => "worker_lost",
        }
    }

    /// A stored name back to its code: a name this code does not know is a row it did not
    /// write, reported as unusable JSON.
    pub(super) fn from_stored(name: &str) -> Result<ErrorCode> {
        Ok(serde_json::from_value(serde_json::Value::String(
            name.to_string(),
        ))?)
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct JobError {
    pub code: ErrorCode,
    pub message: String,
}

impl JobError {
    pub fn new(code: ErrorCode, message: impl ToString) -> Self {
        Self {
            code,
            message: message.to_string(),
        }
    }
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
    /// Attempts in a row that may end without storing a checkpoint before the job fails.
    pub max_attempts: i64,
    /// Attempts in a row that ended so (a lease expired before a new checkpoint).
    pub stalled_attempts: i64,
    pub created_at: i64,
    pub started_at: Option<i64>,
    pub finished_at: Option<i64>,
    /// The stored spec, validated when it was submitted, passed through as it is stored:
    /// reading a job does not parse it (`JobSpec` for the engine comes with a [`Claim`]).
    pub spec: Box<serde_json::value::RawValue>,
    pub progress: Option<JobProgress>,
    pub error: Option<JobError>,
    /// The sweep this job is a child of, and its configuration there.
    pub sweep_id: Option<String>,
    pub configuration: Option<i64>,
}

impl Job {
    /// The stored spec, for the engine.
    pub fn job_spec(&self) -> Result<JobSpec> {
        Ok(serde_json::from_str(self.spec.get())?)
    }
}

/// A job a worker now holds, with the attempt number that fences its writes.
#[derive(Clone, Debug)]
pub struct Claim {
    pub id: String,
    pub attempt: i64,
    pub spec: JobSpec,
}

pub(super) const JOB_COLUMNS: &str =
    "seq, id, tenant, status, task, spec, attempt, max_attempts, stalled_attempts, created_at, \
     started_at, finished_at, progress, error_code, error_message, sweep_id, configuration";

pub(super) fn job_from_row(r: &sqlx::any::AnyRow) -> Result<Job> {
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
        stalled_attempts: r.try_get("stalled_attempts")?,
        created_at: r.try_get("created_at")?,
        started_at: r.try_get("started_at")?,
        finished_at: r.try_get("finished_at")?,
        progress: progress.map(|p| serde_json::from_str(&p)).transpose()?,
        error: code
            .map(|code| -> Result<JobError> {
                Ok(JobError::new(
                    ErrorCode::from_stored(&code)?,
                    message.unwrap_or_default(),
                ))
            })
            .transpose()?,
        sweep_id: r.try_get("sweep_id")?,
        configuration: r.try_get("configuration")?,
    })
}

impl Store {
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
        let row = sqlx::query(&self.sql(&format!(
            "INSERT INTO jobs (id, tenant, status, task, spec, max_attempts, created_at, model_id) \
             VALUES (?, ?, 'queued', ?, ?, ?, ?, ?) RETURNING {JOB_COLUMNS}"
        )))
        .bind(id)
        .bind(tenant)
        .bind(&spec.task)
        .bind(serde_json::to_string(spec)?)
        .bind(max_attempts)
        .bind(now)
        .bind(spec.model.as_ref().map(|m| m.id.clone()))
        .fetch_one(&mut *tx)
        .await?;
        sqlx::query(
            &self
                .sql("INSERT INTO events (job_id, at, kind, detail) VALUES (?, ?, 'queued', '{}')"),
        )
        .bind(id)
        .bind(now)
        .execute(&mut *tx)
        .await?;
        tx.commit().await?;
        job_from_row(&row)
    }

    /// A tenant's job; another tenant's job is `None`, as a missing one.
    pub async fn get_job(&self, tenant: &str, id: &str) -> Result<Option<Job>> {
        let row = sqlx::query(&self.sql(&format!(
            "SELECT {JOB_COLUMNS} FROM jobs WHERE id = ? AND tenant = ?"
        )))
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
        let rows = sqlx::query(&self.sql(&format!(
            "SELECT {JOB_COLUMNS} FROM jobs WHERE tenant = ? AND seq < ? \
             AND (? IS NULL OR status = ?) AND (? IS NULL OR task = ?) ORDER BY seq DESC LIMIT ?"
        )))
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
    ///
    /// The change and its events in one transaction, and events only for a change: a
    /// queued job gets `cancel_requested` then `cancelled` (no worker will end it and say
    /// so), a running one `cancel_requested`, and a repeated request nothing.
    pub async fn request_cancel(&self, tenant: &str, id: &str) -> Result<Option<Job>> {
        let now = now_ms();
        let mut tx = self.pool.begin().await?;
        let changed = sqlx::query(&self.sql(
            "UPDATE jobs SET status = CASE status WHEN 'queued' THEN 'cancelled' ELSE 'cancelling' END, \
             finished_at = CASE status WHEN 'queued' THEN ? ELSE finished_at END \
             WHERE id = ? AND tenant = ? AND status IN ('queued', 'running') RETURNING status, attempt",
        ))
        .bind(now)
        .bind(id)
        .bind(tenant)
        .fetch_optional(&mut *tx)
        .await?;
        if let Some(row) = changed {
            self.cancel_events_in(&mut tx, id, &row).await?;
        }
        tx.commit().await?;
        self.get_job(tenant, id).await
    }

    /// The events of a cancellation just made (`row`: the job's new `status` and its
    /// `attempt`), in its transaction: `cancel_requested`, then `cancelled` for a job that
    /// was queued, which no worker will end and report.
    pub(super) async fn cancel_events_in(
        &self,
        conn: &mut sqlx::AnyConnection,
        id: &str,
        row: &sqlx::any::AnyRow,
    ) -> Result<()> {
        self.event_in(&mut *conn, id, "cancel_requested", serde_json::json!({}))
            .await?;
        if row.try_get::<String, _>("status")? == Status::Cancelled.as_str() {
            let attempt: i64 = row.try_get("attempt")?;
            let detail = serde_json::json!({"attempt": attempt});
            self.event_in(&mut *conn, id, "cancelled", detail).await?;
        }
        Ok(())
    }

    /// Takes a runnable queued job with a lease (one statement: atomic). Fair between
    /// tenants: the tenant with the fewest jobs running goes first, then the one whose
    /// last claim is the oldest (a tenant never served first); so one tenant's hundred
    /// queued jobs do not hold back another's one, and with one worker the tenants take
    /// turns. Within the tenant the same between its streams, each sweep one and its lone
    /// jobs together another: the stream served longest ago, then its oldest job.
    ///
    /// A stream's jobs share the first three keys, so they are computed once per stream
    /// (`streams`), not once per queued job, and the queued jobs are then sorted by their
    /// stream's keys and their age. `CROSS JOIN` keeps SQLite's loops in that order (its
    /// planner, 3.46, otherwise ran the grouping once per queued job: 190 ms a claim with
    /// 500 queued); PostgreSQL plans it as any join.
    ///
    /// A tenant at its `running_jobs` quota (its own, else the deployment's, else the
    /// built-in one: the empty tenant's row holds the deployment's) is passed over.
    ///
    /// On PostgreSQL concurrent claims skip each other's rows (`FOR UPDATE SKIP LOCKED`;
    /// the job's status is checked again once its row is locked, and once more by the
    /// update) and number themselves from a sequence; SQLite runs one write at a time.
    pub async fn claim(&self, worker: &str, lease_ms: i64) -> Result<Option<Claim>> {
        let now = now_ms();
        let next_claim = match self.backend {
            Backend::Sqlite => "(SELECT COALESCE(MAX(claimed_seq), 0) + 1 FROM jobs)",
            Backend::Postgres => "nextval('jobs_claimed_seq')",
        };
        let skip_locked = self.pg_lock(" FOR UPDATE OF j SKIP LOCKED");
        let row = sqlx::query(&self.sql(&format!(
            "UPDATE jobs SET status = 'running', attempt = attempt + 1, worker = ?, lease_until = ?, \
             started_at = COALESCE(started_at, ?), claimed_seq = {next_claim} \
             WHERE status = 'queued' AND seq = ( \
               WITH streams AS ( \
                 SELECT q.tenant, q.sweep_id, \
                   (SELECT COUNT(*) FROM jobs r WHERE r.tenant = q.tenant \
                      AND r.status IN ('running', 'cancelling')) AS running, \
                   (SELECT COALESCE(MAX(r.claimed_seq), 0) FROM jobs r \
                      WHERE r.tenant = q.tenant) AS tenant_served, \
                   CASE WHEN q.sweep_id IS NULL \
                     THEN (SELECT COALESCE(MAX(r.claimed_seq), 0) FROM jobs r \
                       WHERE r.tenant = q.tenant AND r.sweep_id IS NULL) \
                     ELSE (SELECT COALESCE(MAX(r.claimed_seq), 0) FROM jobs r \
                       WHERE r.tenant = q.tenant AND r.sweep_id = q.sweep_id) END \
                     AS stream_served, \
                 COALESCE( \
                   (SELECT t.running_jobs FROM tenant_quotas t WHERE t.tenant = q.tenant), \
                   (SELECT t.running_jobs FROM tenant_quotas t WHERE t.tenant = ''), \
                   ?) AS running_quota \
                 FROM jobs q WHERE q.status = 'queued' AND q.not_before <= ? \
                 GROUP BY q.tenant, q.sweep_id) \
               SELECT j.seq FROM streams s CROSS JOIN jobs j \
               WHERE j.tenant = s.tenant AND COALESCE(j.sweep_id, '') = COALESCE(s.sweep_id, '') \
                 AND j.status = 'queued' AND j.not_before <= ? AND s.running < s.running_quota \
               ORDER BY s.running, s.tenant_served, s.stream_served, j.seq \
               LIMIT 1{skip_locked}) \
             RETURNING id, attempt, spec",
        )))
        .bind(worker)
        .bind(now + lease_ms)
        .bind(now)
        .bind(crate::quota::BUILT_IN.running_jobs)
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
}
