//! Jobs under /v1/jobs: submission (validated, held to the limits and the tenant's
//! quotas, idempotent), one job, the list, cancellation, metrics and events.

use axum::extract::rejection::BytesRejection;
use axum::extract::{Path, State};
use axum::http::{header, HeaderMap, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::Json;
use engine::spec::{Algorithm, JobSpec};
use engine::train::MetricsRow;
use jobs::quota::Quota;
use jobs::store::{sha256_hex, Job, Status, Store};
use serde::Deserialize;
use serde_json::{json, Value};

use crate::auth::Tenant;
use crate::idempotency::{abandon_on_error, reserve_key, Idempotent};
use crate::page::{self, Page, PageRequest};
use crate::params::Params;
use crate::{bad_query, json_text, models, AppState, Problem};

/// The tenant's job, or a 404 (also for another tenant's job).
pub(crate) async fn tenant_job(store: &Store, tenant: &str, id: &str) -> Result<Job, Problem> {
    store
        .get_job(tenant, id)
        .await?
        .ok_or_else(|| Problem::not_found("such job"))
}

/// Refuses `more` new jobs past the tenant's `queued_jobs` quota, or while it is at its
/// `stored_bytes` quota, freeing the reserved key so that the client's retry is not
/// refused as in flight.
pub(crate) async fn admit_jobs(
    s: &AppState,
    tenant: &str,
    more: usize,
    key: Option<&str>,
) -> Result<(), Problem> {
    let (quotas, usage) = s.store.quota_standing(tenant).await?;
    let more = i64::try_from(more).unwrap_or(i64::MAX);
    let admitted = quotas
        .admit(&usage, Quota::QueuedJobs, more)
        .and_then(|()| quotas.admit(&usage, Quota::StoredBytes, 0));
    if let Err(exceeded) = admitted {
        if let Some(key) = key {
            s.store.abandon_idempotency(tenant, key).await?;
        }
        return Err(exceeded.into());
    }
    Ok(())
}

pub(crate) async fn create_job(
    State(s): State<AppState>,
    Tenant(tenant): Tenant,
    headers: HeaderMap,
    body: Result<axum::body::Bytes, BytesRejection>,
) -> Result<Response, Problem> {
    let text = json_text(&headers, &body)?;
    let _models = load_named_models(&s, &tenant, text).await?;
    let spec = JobSpec::from_json(text)?;
    s.limits.admit(&spec).map_err(Problem::fields)?;
    let key = match reserve_key(&s, &tenant, &headers, &sha256_hex(text.as_bytes())).await? {
        Idempotent::Create(key) => key,
        Idempotent::Replay(id) => return Ok(created(&tenant_job(&s.store, &tenant, &id).await?)),
    };
    admit_jobs(&s, &tenant, 1, key.as_deref()).await?;
    let id = uuid::Uuid::new_v4().to_string();
    let max_attempts = spec
        .max_attempts
        .map_or(s.limits.default_max_attempts, i64::from);
    let made = s.store.create_job(&tenant, &id, &spec, max_attempts).await;
    let job = abandon_on_error(&s, &tenant, key.as_deref(), made).await?;
    if let Some(key) = &key {
        s.store.complete_idempotency(&tenant, key, &id).await?;
    }
    Ok(created(&job))
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct DefaultsQuery {
    task: String,
    #[serde(default)]
    algorithm: Algorithm,
    model: Option<String>,
}

/// `GET /v1/jobs/defaults`: the spec a new job starts from, every field at its default,
/// for the web UI's form and for users who would rather edit than write one. It reads no
/// tenant's data (a model is named, not loaded), so it needs no key.
pub(crate) async fn defaults(Params(q): Params<DefaultsQuery>) -> Result<Json<Value>, Problem> {
    let spec = JobSpec::template(&q.task, q.algorithm, q.model.as_deref())?;
    Ok(Json(spec.editable()))
}

/// Loads the tenant's models that a job spec or sweep file names (`model.id`, a sweep's
/// `base.model.id` and `grid["model.id"]`), so that it validates against them; they stay
/// loaded while the returned handles live. A model the tenant does not have is a 422
/// at `model.id`.
pub(crate) async fn load_named_models(
    s: &AppState,
    tenant: &str,
    text: &str,
) -> Result<Vec<std::sync::Arc<engine::model::Model>>, Problem> {
    let Ok(value) = serde_json::from_str::<serde_json::Value>(text) else {
        return Ok(Vec::new());
    };
    // Each id with the field that names it, for the 422 of a model the tenant lacks.
    let mut ids: Vec<(&str, &str)> = Vec::new();
    for (spec, field) in [(&value, "model.id"), (&value["base"], "base.model.id")] {
        if let Some(id) = spec["model"]["id"].as_str() {
            ids.push((id, field));
        }
    }
    if let Some(values) = value["grid"]["model.id"].as_array() {
        ids.extend(
            values
                .iter()
                .filter_map(|v| v.as_str())
                .map(|id| (id, "grid.model.id")),
        );
    }
    ids.sort_unstable();
    ids.dedup_by_key(|(id, _)| *id);
    let mut loaded = Vec::with_capacity(ids.len());
    for (id, field) in ids {
        let model = models::tenant_model(&s.store, &s.limits.model, tenant, id)
            .await
            .map_err(|p| {
                if p.errors.is_empty() {
                    return p;
                }
                let named = p.errors.into_iter().map(|e| engine::spec::Problem {
                    field: field.into(),
                    message: e.message,
                });
                Problem::fields(named.collect())
            })?;
        loaded.push(model);
    }
    Ok(loaded)
}

pub(crate) fn created(job: &Job) -> Response {
    (
        StatusCode::CREATED,
        [(header::LOCATION, format!("/v1/jobs/{}", job.id))],
        Json(job),
    )
        .into_response()
}

pub(crate) async fn get_job(
    State(s): State<AppState>,
    Tenant(tenant): Tenant,
    Path(id): Path<String>,
) -> Result<Json<Job>, Problem> {
    Ok(Json(tenant_job(&s.store, &tenant, &id).await?))
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct ListQuery {
    after: Option<String>,
    limit: Option<i64>,
    status: Option<String>,
    task: Option<String>,
}

pub(crate) async fn list_jobs(
    State(s): State<AppState>,
    Tenant(tenant): Tenant,
    Params(q): Params<ListQuery>,
) -> Result<Json<Page<Job>>, Problem> {
    let page = PageRequest::new(q.after.as_deref(), q.limit)?;
    let status = match &q.status {
        Some(st) => Some(Status::parse(st).ok_or_else(|| bad_query("status", "unknown status"))?),
        None => None,
    };
    let jobs = s
        .store
        .list_jobs(
            &tenant,
            page.before,
            page.limit + 1,
            status,
            q.task.as_deref(),
        )
        .await?;
    Ok(Json(page.page("jobs", jobs, |j| j.seq)))
}

pub(crate) async fn cancel_job(
    State(s): State<AppState>,
    Tenant(tenant): Tenant,
    Path(id): Path<String>,
) -> Result<Response, Problem> {
    let before = tenant_job(&s.store, &tenant, &id).await?;
    if before.status.is_final() {
        return Err(Problem::new(
            StatusCode::CONFLICT,
            "job-finished",
            "The job has already finished",
            format!("job {id} is {}", before.status.as_str()),
        ));
    }
    let job = s
        .store
        .request_cancel(&tenant, &id)
        .await?
        .ok_or_else(|| Problem::not_found("such job"))?;
    Ok((StatusCode::ACCEPTED, Json(job)).into_response())
}

/// `GET /v1/jobs/{id}/metrics` as JSON. A struct, not `json!`: a `serde_json::Value`
/// would sort each row's columns by name.
#[derive(serde::Serialize)]
pub(crate) struct MetricsPage {
    metrics: Vec<MetricsRow>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct MetricsQuery {
    after_step: Option<i64>,
    limit: Option<i64>,
    format: Option<String>,
}

pub(crate) async fn job_metrics(
    State(s): State<AppState>,
    Tenant(tenant): Tenant,
    Path(id): Path<String>,
    Params(q): Params<MetricsQuery>,
) -> Result<Response, Problem> {
    tenant_job(&s.store, &tenant, &id).await?;
    let limit = page::limit(q.limit, 1000, 10_000)?;
    let after_step = q.after_step.unwrap_or(-1);
    if after_step < -1 {
        return Err(bad_query("after_step", "must be >= -1"));
    }
    let rows = s.store.metrics(&id, after_step, limit).await?;
    match q.format.as_deref() {
        None | Some("json") => Ok(Json(MetricsPage { metrics: rows }).into_response()),
        Some("csv") => Ok((
            [(header::CONTENT_TYPE, "text/csv")],
            MetricsRow::to_csv(&rows),
        )
            .into_response()),
        Some(_) => Err(bad_query("format", "must be json or csv")),
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct EventsQuery {
    after: Option<i64>,
    limit: Option<i64>,
}

pub(crate) async fn job_events(
    State(s): State<AppState>,
    Tenant(tenant): Tenant,
    Path(id): Path<String>,
    Params(q): Params<EventsQuery>,
) -> Result<Json<serde_json::Value>, Problem> {
    tenant_job(&s.store, &tenant, &id).await?;
    let limit = page::limit(q.limit, 100, 1000)?;
    let after = q.after.unwrap_or(0);
    if after < 0 {
        return Err(bad_query("after", "must be >= 0"));
    }
    let events = s.store.events(&id, after, limit).await?;
    Ok(Json(json!({ "events": events })))
}
