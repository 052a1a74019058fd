//! Evaluations: a policy module queued for a worker to run on fresh episodes of a task,
//! and what it gave.
//!
//! A claim holds a lease of the evaluation's wall-time limit plus the worker's lease. An
//! evaluation whose lease ran out (its worker died) is claimed again, and after
//! [`MAX_EVALUATION_ATTEMPTS`] such claims it fails: a module that kills its worker
//! every time must not take the fleet down one worker after another.

use engine::evaluation::{EpisodeResult, Recording, Sampling};
use engine::spec::JobSpec;
use engine::tasks::TaskParams;
use serde::{Deserialize, Serialize};
use sqlx::Row;

use super::{now_ms, ErrorCode, JobError, Result, Status, Store};

/// Claims an evaluation may take before it fails as having lost its worker every time.
pub const MAX_EVALUATION_ATTEMPTS: i64 = 3;

/// Where the module of an evaluation came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ModuleSource {
    /// The job's final policy.
    Final,
    /// Compiled from the job's latest checkpoint when the evaluation was submitted.
    Checkpoint,
    /// Uploaded with the request.
    Upload,
}

/// An evaluation as it was admitted, every default filled in.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvaluationRequest {
    pub task: String,
    pub episodes: usize,
    /// The first `record` episodes are recorded step by step.
    pub record: usize,
    #[serde(flatten)]
    pub sampling: Sampling,
    pub task_params: TaskParams,
    pub job_id: Option<String>,
    pub source: ModuleSource,
    /// The wall-time limit of one attempt.
    pub wall_seconds: u64,
    /// The model a template task is over (its scene is the model's).
    #[serde(default)]
    pub model_id: Option<String>,
}

/// What an evaluation gave.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvaluationResult {
    pub mean_return: f64,
    pub mean_goal_achievement: f64,
    pub episodes: Vec<EpisodeResult>,
}

/// An evaluation as the API shows it.
#[derive(Clone, Debug, Serialize)]
pub struct EvaluationRecord {
    pub id: String,
    #[serde(skip)]
    pub seq: i64,
    pub status: Status,
    #[serde(flatten)]
    pub request: EvaluationRequest,
    /// The module's sha256.
    pub sha256: String,
    pub attempt: i64,
    pub created_at: i64,
    pub started_at: Option<i64>,
    pub finished_at: Option<i64>,
    pub result: Option<EvaluationResult>,
    /// Whether recorded episodes are stored (`GET /v1/evaluations/{id}/recording`).
    pub recorded: bool,
    pub error: Option<JobError>,
}

/// An evaluation a worker now holds, with the attempt number that fences its writes.
pub struct EvaluationClaim {
    pub id: String,
    /// Whose evaluation it is: a model the module was trained on is that tenant's.
    pub tenant: String,
    pub attempt: i64,
    pub request: EvaluationRequest,
    pub spec: JobSpec,
    pub wasm: Vec<u8>,
}

const COLUMNS: &str = "seq, id, status, request, sha256, attempt, created_at, started_at, \
     finished_at, result, CASE WHEN recording IS NULL THEN 0 ELSE 1 END AS recorded, \
     error_code, error_message";

fn from_row(r: &sqlx::any::AnyRow) -> Result<EvaluationRecord> {
    let status: String = r.try_get("status")?;
    let result: Option<String> = r.try_get("result")?;
    let code: Option<String> = r.try_get("error_code")?;
    Ok(EvaluationRecord {
        seq: r.try_get("seq")?,
        id: r.try_get("id")?,
        status: Status::parse(&status).unwrap_or(Status::Failed),
        request: serde_json::from_str(&r.try_get::<String, _>("request")?)?,
        sha256: r.try_get("sha256")?,
        attempt: r.try_get("attempt")?,
        created_at: r.try_get("created_at")?,
        started_at: r.try_get("started_at")?,
        finished_at: r.try_get("finished_at")?,
        result: result.map(|t| serde_json::from_str(&t)).transpose()?,
        // An integer on both backends (a comparison would be a bool on PostgreSQL only).
        recorded: r.try_get::<i64, _>("recorded")? != 0,
        error: code
            .map(|code| -> Result<JobError> {
                let message: Option<String> = r.try_get("error_message")?;
                Ok(JobError::new(
                    ErrorCode::from_stored(&code)?,
                    message.unwrap_or_default(),
                ))
            })
            .transpose()?,
    })
}

/// The fence of a worker's write: the evaluation is still this attempt's and running.
const LIVE: &str = "id = ? AND attempt = ? AND status = 'running'";

impl Store {
    pub async fn create_evaluation(
        &self,
        tenant: &str,
        id: &str,
        request: &EvaluationRequest,
        spec: &JobSpec,
        wasm: &[u8],
    ) -> Result<EvaluationRecord> {
        sqlx::query(&self.sql(
            "INSERT INTO evaluations (id, tenant, status, request, spec, wasm, sha256, wall_ms, \
             created_at) VALUES (?, ?, 'queued', ?, ?, ?, ?, ?, ?)",
        ))
        .bind(id)
        .bind(tenant)
        .bind(serde_json::to_string(request)?)
        .bind(serde_json::to_string(spec)?)
        .bind(wasm)
        .bind(super::sha256_hex(wasm))
        .bind(request.wall_seconds as i64 * 1000)
        .bind(now_ms())
        .execute(&self.pool)
        .await?;
        let made = self.evaluation(tenant, id).await?;
        made.ok_or_else(|| sqlx::Error::RowNotFound.into())
    }

    /// The tenant's evaluation; `None` also for another tenant's.
    pub async fn evaluation(&self, tenant: &str, id: &str) -> Result<Option<EvaluationRecord>> {
        let row = self.tenant_row("evaluations", COLUMNS, tenant, id).await?;
        row.as_ref().map(from_row).transpose()
    }

    /// The tenant's evaluations, newest first, below `before` (a `seq`).
    pub async fn list_evaluations(
        &self,
        tenant: &str,
        before: Option<i64>,
        limit: i64,
    ) -> Result<Vec<EvaluationRecord>> {
        let rows = self
            .tenant_page("evaluations", COLUMNS, tenant, before, limit)
            .await?;
        rows.iter().map(from_row).collect()
    }

    /// The tenant's evaluation's recorded episodes (JSON), if it stored any.
    pub async fn recording(&self, tenant: &str, id: &str) -> Result<Option<Vec<u8>>> {
        let row = sqlx::query(&self.sql(
            "SELECT recording FROM evaluations WHERE id = ? AND tenant = ? \
             AND recording IS NOT NULL",
        ))
        .bind(id)
        .bind(tenant)
        .fetch_optional(&self.pool)
        .await?;
        Ok(row.map(|r| r.try_get("recording")).transpose()?)
    }

    /// The module the tenant's evaluation runs.
    pub async fn evaluation_module(&self, tenant: &str, id: &str) -> Result<Option<Vec<u8>>> {
        let row =
            sqlx::query(&self.sql("SELECT wasm FROM evaluations WHERE id = ? AND tenant = ?"))
                .bind(id)
                .bind(tenant)
                .fetch_optional(&self.pool)
                .await?;
        Ok(row.map(|r| r.try_get("wasm")).transpose()?)
    }

    /// Hands the oldest waiting evaluation to `worker`: a queued one, or one whose lease
    /// ran out. One that has lost its worker [`MAX_EVALUATION_ATTEMPTS`] times fails.
    pub async fn claim_evaluation(
        &self,
        worker: &str,
        lease_ms: i64,
    ) -> Result<Option<EvaluationClaim>> {
        let now = now_ms();
        sqlx::query(&self.sql(
            "UPDATE evaluations SET status = 'failed', finished_at = ?, \
             error_code = ?, error_message = ? \
             WHERE status = 'running' AND lease_until < ? AND attempt >= ?",
        ))
        .bind(now)
        .bind(ErrorCode::WorkerLost.as_str())
        .bind(format!(
            "the evaluation's worker stopped answering {MAX_EVALUATION_ATTEMPTS} times"
        ))
        .bind(now)
        .bind(MAX_EVALUATION_ATTEMPTS)
        .execute(&self.pool)
        .await?;
        let skip_locked = self.pg_lock(" FOR UPDATE OF evaluations SKIP LOCKED");
        let row = sqlx::query(&self.sql(&format!(
            "UPDATE evaluations SET status = 'running', attempt = attempt + 1, worker = ?, \
             lease_until = ? + wall_ms + ?, started_at = COALESCE(started_at, ?) \
             WHERE seq = (SELECT seq FROM evaluations WHERE status = 'queued' \
               OR (status = 'running' AND lease_until < ?) ORDER BY seq LIMIT 1{skip_locked}) \
             RETURNING id, tenant, attempt, request, spec, wasm",
        )))
        .bind(worker)
        .bind(now)
        .bind(lease_ms)
        .bind(now)
        .bind(now)
        .fetch_optional(&self.pool)
        .await?;
        let Some(row) = row else {
            return Ok(None);
        };
        Ok(Some(EvaluationClaim {
            id: row.try_get("id")?,
            tenant: row.try_get("tenant")?,
            attempt: row.try_get("attempt")?,
            request: serde_json::from_str(&row.try_get::<String, _>("request")?)?,
            spec: serde_json::from_str(&row.try_get::<String, _>("spec")?)?,
            wasm: row.try_get("wasm")?,
        }))
    }

    /// Stores what the attempt gave and ends the evaluation, fenced by `attempt`; `false`
    /// when the attempt is stale.
    pub async fn finish_evaluation(
        &self,
        id: &str,
        attempt: i64,
        outcome: std::result::Result<(EvaluationResult, Option<Recording>), JobError>,
    ) -> Result<bool> {
        let (status, result, recording, error) = match outcome {
            Ok((result, recording)) => (
                Status::Succeeded,
                Some(serde_json::to_string(&result)?),
                recording.map(|r| serde_json::to_vec(&r)).transpose()?,
                None,
            ),
            Err(e) => (Status::Failed, None, None, Some(e)),
        };
        let done = sqlx::query(&self.sql(&format!(
            "UPDATE evaluations SET status = ?, finished_at = ?, result = ?, recording = ?, \
             error_code = ?, error_message = ?, lease_until = NULL WHERE {LIVE}"
        )))
        .bind(status.as_str())
        .bind(now_ms())
        .bind(result)
        .bind(recording)
        .bind(error.as_ref().map(|e| e.code.as_str()))
        .bind(error.map(|e| e.message))
        .bind(id)
        .bind(attempt)
        .execute(&self.pool)
        .await?;
        Ok(done.rows_affected() == 1)
    }
}
