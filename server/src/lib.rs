//! The HTTP API under /v1: jobs, their metrics, events and curves, sweeps, evaluations,
//! models, the task catalog, health; and the web UI at `/`.

mod auth;
mod curves;
mod encoding;
mod evaluations;
mod models;
mod nul;
mod policy;
mod problem;
mod prometheus;
mod rate;
mod stream;
mod sweeps;
mod ui;

use std::time::Duration;

use axum::extract::rejection::{BytesRejection, QueryRejection};
use axum::extract::{DefaultBodyLimit, Path, Query, State};
use axum::http::{header, HeaderMap, StatusCode};
use axum::middleware::{from_fn, from_fn_with_state, map_response};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use engine::spec::JobSpec;
use engine::train::MetricsRow;
use jobs::limits::Limits;
use jobs::quota::Quota;
use jobs::store::{sha256_hex, Job, Reservation, Status, Store};
use serde::Deserialize;
use serde_json::json;
use tower_http::limit::RequestBodyLimitLayer;
use tower_http::timeout::TimeoutLayer;

use auth::Tenant;
use engine::tasks;

pub use auth::OPEN_TENANT;
pub use problem::Problem;

/// Largest accepted request body.
pub const BODY_LIMIT: usize = 1 << 20;

#[derive(Clone)]
pub struct AppState {
    pub store: Store,
    pub limits: Limits,
    pub requests: prometheus::RequestCounts,
    pub sandbox: policy::Sandbox,
    pub keys: auth::KeyCheck,
    pub rate: rate::RateLimits,
}

impl AppState {
    pub fn new(store: Store, limits: Limits) -> Result<Self, wasm_policy::HostError> {
        let rate = rate::RateLimits::new(limits.rate_limit);
        Ok(Self {
            store,
            limits,
            requests: prometheus::RequestCounts::default(),
            sandbox: policy::Sandbox::new()?,
            keys: auth::KeyCheck::default(),
            rate,
        })
    }
}

pub fn router(state: AppState) -> Router {
    Router::new()
        .route("/v1/jobs", post(create_job).get(list_jobs))
        .route("/v1/jobs/{id}", get(get_job))
        .route("/v1/jobs/{id}/cancel", post(cancel_job))
        .route("/v1/jobs/{id}/metrics", get(job_metrics))
        .route("/v1/jobs/{id}/events", get(job_events))
        .route("/v1/jobs/{id}/policy.wasm", get(policy::download))
        .route("/v1/jobs/{id}/policy", get(policy::describe))
        .route("/v1/jobs/{id}/act", post(policy::act))
        .route("/v1/jobs/{id}/curves.svg", get(curves::job))
        .route("/v1/sweeps", post(sweeps::create).get(sweeps::list))
        .route("/v1/sweeps/{id}", get(sweeps::get))
        .route("/v1/sweeps/{id}/cancel", post(sweeps::cancel))
        .route("/v1/sweeps/{id}/summary.csv", get(sweeps::summary_csv))
        .route("/v1/sweeps/{id}/curves.svg", get(curves::sweep))
        .route("/v1/limits", get(limits))
        .route("/v1/usage", get(usage))
        .route("/v1/tasks", get(list_tasks))
        .route("/v1/tasks/{name}", get(get_task))
        .route("/v1/tasks/{name}/scene", get(task_scene))
        .route("/v1/models/{id}", get(models::get).delete(models::delete))
        .route("/v1/models/{id}/scene", get(models::scene))
        .route("/v1/evaluations/{id}", get(evaluations::get))
        .route("/v1/evaluations/{id}/module.wasm", get(evaluations::module))
        .route(
            "/v1/evaluations/{id}/recording",
            get(evaluations::recording),
        )
        .route("/", get(ui::index))
        .route("/ui/{file}", get(ui::asset))
        .route("/healthz", get(|| async { Json(json!({"status": "ok"})) }))
        .route("/readyz", get(ready))
        .route("/metrics", get(prometheus::render))
        .route("/openapi.yaml", get(openapi))
        .fallback(|| async { Problem::not_found("such route") })
        // Refuses an over-long Content-Length before reading the body.
        .layer(RequestBodyLimitLayer::new(BODY_LIMIT))
        // An uploaded module may be larger than any JSON body.
        .merge(
            Router::new()
                .route(
                    "/v1/evaluations",
                    post(evaluations::create).get(evaluations::list),
                )
                .layer(DefaultBodyLimit::max(state.limits.max_module_bytes))
                .layer(RequestBodyLimitLayer::new(state.limits.max_module_bytes)),
        )
        // A model's files may be larger than any JSON body.
        .merge({
            let limit = state.limits.model.max_bytes as usize + models::MULTIPART_SLACK;
            Router::new()
                .route("/v1/models", post(models::create).get(models::list))
                .layer(DefaultBodyLimit::max(limit))
                .layer(RequestBodyLimitLayer::new(limit))
        })
        .layer(TimeoutLayer::with_status_code(
            StatusCode::REQUEST_TIMEOUT,
            Duration::from_secs(state.limits.request_timeout_seconds),
        ))
        // The event stream is long-lived: it is added after the timeout layer.
        .route(
            "/v1/jobs/{id}/events/stream",
            get(stream::job_events_stream),
        )
        .layer(from_fn(nul::refuse_nul))
        .layer(from_fn(encoding::refuse_encoded_bodies))
        .layer(map_response(problem::bare_errors_as_problems))
        .layer(from_fn_with_state(
            state.clone(),
            prometheus::count_requests,
        ))
        .with_state(state)
}

/// The committed API contract, served as it is in the repository.
pub const OPENAPI: &str = include_str!("../../openapi.yaml");

async fn openapi() -> Response {
    ([(header::CONTENT_TYPE, "application/yaml")], OPENAPI).into_response()
}

async fn ready(State(s): State<AppState>) -> Response {
    match s.store.ping().await {
        Ok(()) => Json(json!({"status": "ready"})).into_response(),
        Err(e) => Problem::from(e).into_response(),
    }
}

/// The tenant's job, or a 404 (also for another tenant's job).
async fn tenant_job(store: &Store, tenant: &str, id: &str) -> Result<Job, Problem> {
    store
        .get_job(tenant, id)
        .await?
        .ok_or_else(|| Problem::not_found("such job"))
}

/// The request body as JSON text: a body over the limit, another content type or bytes
/// that are not UTF-8 are refused.
fn json_text<'a>(
    headers: &HeaderMap,
    body: &'a Result<axum::body::Bytes, BytesRejection>,
) -> Result<&'a str, Problem> {
    let body = body.as_ref().map_err(|e| {
        Problem::new(
            e.status(),
            "body-rejected",
            "The request body was rejected",
            format!("{} (the limit is {BODY_LIMIT} bytes)", e.body_text()),
        )
    })?;
    if let Some(ct) = headers.get(header::CONTENT_TYPE) {
        if !ct.to_str().unwrap_or("").starts_with("application/json") {
            return Err(Problem::new(
                StatusCode::UNSUPPORTED_MEDIA_TYPE,
                "unsupported-media-type",
                "Unsupported media type",
                "send the body as application/json",
            ));
        }
    }
    std::str::from_utf8(body).map_err(|_| Problem::invalid("the body is not UTF-8", vec![]))
}

/// What an `Idempotency-Key` lets a creation do.
enum Idempotent {
    /// Go ahead (with the key reserved, if there is one).
    Create(Option<String>),
    /// The same request already created this resource.
    Replay(String),
}

/// Reserves the request's `Idempotency-Key` for `request_hash`.
async fn reserve_key(
    s: &AppState,
    tenant: &str,
    headers: &HeaderMap,
    request_hash: &str,
) -> Result<Idempotent, Problem> {
    let Some(key) = idempotency_key(headers)? else {
        return Ok(Idempotent::Create(None));
    };
    match s
        .store
        .reserve_idempotency(tenant, &key, request_hash)
        .await?
    {
        Reservation::New => Ok(Idempotent::Create(Some(key))),
        Reservation::InFlight => Err(Problem::new(
            StatusCode::CONFLICT,
            "idempotency-in-flight",
            "The same request is in progress",
            "a request with this Idempotency-Key is being handled; retry shortly",
        )),
        Reservation::OtherRequest => Err(bad_query(
            "Idempotency-Key",
            "already used with a different request",
        )),
        Reservation::Done(id) => Ok(Idempotent::Replay(id)),
    }
}

/// Refuses `more` new jobs past the tenant's `queued_jobs` quota, or while it is at its
/// `stored_bytes` quota, freeing the reserved key so that the client's retry is not
/// refused as in flight.
async fn admit_jobs(
    s: &AppState,
    tenant: &str,
    more: usize,
    key: Option<&str>,
) -> Result<(), Problem> {
    let quotas = s.store.quotas(tenant).await?;
    let usage = s.store.usage(tenant).await?;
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

/// Frees the reserved key of a creation that failed, then passes its error on.
async fn abandon_on_error<T>(
    s: &AppState,
    tenant: &str,
    key: Option<&str>,
    r: Result<T, jobs::store::StoreError>,
) -> Result<T, Problem> {
    if r.is_err() {
        if let Some(key) = key {
            // Free the key so that the client's retry is not refused as in flight.
            let _ = s.store.abandon_idempotency(tenant, key).await;
        }
    }
    Ok(r?)
}

async fn create_job(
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

/// Loads the tenant's models that a job spec or sweep file names (`model.id`, a sweep's
/// `base.model.id` and `grid["model.id"]`), so that it validates against them; they stay
/// loaded while the returned handles live. A model the tenant does not have is a 422
/// at `model.id`.
async fn load_named_models(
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

/// `GET /v1/limits`: what this server admits of one request.
async fn limits(State(s): State<AppState>, Tenant(_): Tenant) -> Json<Limits> {
    Json(s.limits.clone())
}

/// `GET /v1/usage`: the tenant's quotas in force and what it uses of each.
async fn usage(
    State(s): State<AppState>,
    Tenant(tenant): Tenant,
) -> Result<Json<serde_json::Value>, Problem> {
    let quotas = s.store.quotas(&tenant).await?;
    let usage = s.store.usage(&tenant).await?;
    Ok(Json(
        json!({"tenant": tenant, "quotas": quotas, "usage": usage}),
    ))
}

fn created(job: &Job) -> Response {
    (
        StatusCode::CREATED,
        [(header::LOCATION, format!("/v1/jobs/{}", job.id))],
        Json(job),
    )
        .into_response()
}

fn idempotency_key(headers: &HeaderMap) -> Result<Option<String>, Problem> {
    let Some(v) = headers.get("idempotency-key") else {
        return Ok(None);
    };
    match v.to_str() {
        Ok(k) if !k.is_empty() && k.len() <= 255 => Ok(Some(k.to_string())),
        _ => Err(bad_query(
            "Idempotency-Key",
            "must be 1 to 255 visible ASCII characters",
        )),
    }
}

async fn get_job(
    State(s): State<AppState>,
    Tenant(tenant): Tenant,
    Path(id): Path<String>,
) -> Result<Json<Job>, Problem> {
    Ok(Json(tenant_job(&s.store, &tenant, &id).await?))
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ListQuery {
    after: Option<String>,
    limit: Option<i64>,
    status: Option<String>,
    task: Option<String>,
}

fn bad_query(field: &str, message: &str) -> Problem {
    Problem::invalid(
        format!("{field}: {message}"),
        vec![engine::spec::Problem {
            field: field.into(),
            message: message.into(),
        }],
    )
}

fn query<T>(q: Result<Query<T>, QueryRejection>) -> Result<T, Problem> {
    q.map(|Query(q)| q)
        .map_err(|e| Problem::invalid(e.body_text(), vec![]))
}

/// Cursors are opaque to clients: `c` + the last item's sequence number in hex, at most
/// 15 digits (the schema's pattern `^c[0-9a-f]{1,15}$`).
fn decode_cursor(c: &str) -> Option<i64> {
    c.strip_prefix('c')
        .filter(|h| {
            (1..=15).contains(&h.len())
                && h.bytes()
                    .all(|b| b.is_ascii_hexdigit() && !b.is_ascii_uppercase())
        })
        .and_then(|h| i64::from_str_radix(h, 16).ok())
}

async fn list_jobs(
    State(s): State<AppState>,
    Tenant(tenant): Tenant,
    q: Result<Query<ListQuery>, QueryRejection>,
) -> Result<Json<Page<Job>>, Problem> {
    let q = query(q)?;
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

/// The query of a list without filters.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct PageQuery {
    after: Option<String>,
    limit: Option<i64>,
}

/// A page asked for by `after` (a cursor) and `limit` (1..=100, 20 by default).
struct PageRequest {
    /// The `seq` the page starts below.
    before: Option<i64>,
    limit: i64,
}

impl PageRequest {
    fn new(after: Option<&str>, limit: Option<i64>) -> Result<Self, Problem> {
        let limit = limit.unwrap_or(20);
        if !(1..=100).contains(&limit) {
            return Err(bad_query("limit", "must be in 1..=100"));
        }
        let before = match after {
            Some(c) => Some(
                decode_cursor(c)
                    .ok_or_else(|| bad_query("after", "not a cursor this server issued"))?,
            ),
            None => None,
        };
        Ok(Self { before, limit })
    }

    /// Items fetched with `limit + 1` as the page, listed under `name`, with whether more
    /// follow and the cursor of the next page.
    fn page<T>(&self, name: &'static str, mut items: Vec<T>, seq: impl Fn(&T) -> i64) -> Page<T> {
        let has_more = items.len() as i64 > self.limit;
        items.truncate(self.limit as usize);
        let next_cursor = if has_more {
            items.last().map(|i| format!("c{:x}", seq(i)))
        } else {
            None
        };
        Page {
            name,
            items,
            has_more,
            next_cursor,
        }
    }
}

/// One page of a list (`GET /v1/jobs`, `/v1/sweeps`, `/v1/evaluations`, `/v1/models`):
/// `{<name>: [...], "has_more": ..., "next_cursor": ...}`.
pub(crate) struct Page<T> {
    name: &'static str,
    items: Vec<T>,
    has_more: bool,
    next_cursor: Option<String>,
}

impl<T> Page<T> {
    /// The same page with `items` in place of its own (each made from one of them).
    fn with_items<U>(self, items: Vec<U>) -> Page<U> {
        Page {
            name: self.name,
            items,
            has_more: self.has_more,
            next_cursor: self.next_cursor,
        }
    }
}

impl<T: serde::Serialize> serde::Serialize for Page<T> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeMap;
        let mut map = s.serialize_map(Some(3))?;
        map.serialize_entry(self.name, &self.items)?;
        map.serialize_entry("has_more", &self.has_more)?;
        map.serialize_entry("next_cursor", &self.next_cursor)?;
        map.end()
    }
}

async fn cancel_job(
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
struct MetricsPage {
    metrics: Vec<MetricsRow>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct MetricsQuery {
    after_step: Option<i64>,
    limit: Option<i64>,
    format: Option<String>,
}

async fn job_metrics(
    State(s): State<AppState>,
    Tenant(tenant): Tenant,
    Path(id): Path<String>,
    q: Result<Query<MetricsQuery>, QueryRejection>,
) -> Result<Response, Problem> {
    let q = query(q)?;
    tenant_job(&s.store, &tenant, &id).await?;
    let limit = q.limit.unwrap_or(1000);
    if !(1..=10_000).contains(&limit) {
        return Err(bad_query("limit", "must be in 1..=10000"));
    }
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
struct EventsQuery {
    after: Option<i64>,
    limit: Option<i64>,
}

async fn job_events(
    State(s): State<AppState>,
    Tenant(tenant): Tenant,
    Path(id): Path<String>,
    q: Result<Query<EventsQuery>, QueryRejection>,
) -> Result<Json<serde_json::Value>, Problem> {
    let q = query(q)?;
    tenant_job(&s.store, &tenant, &id).await?;
    let limit = q.limit.unwrap_or(100);
    if !(1..=1000).contains(&limit) {
        return Err(bad_query("limit", "must be in 1..=1000"));
    }
    let after = q.after.unwrap_or(0);
    if after < 0 {
        return Err(bad_query("after", "must be >= 0"));
    }
    let events = s.store.events(&id, after, limit).await?;
    Ok(Json(json!({ "events": events })))
}

async fn list_tasks() -> Json<serde_json::Value> {
    let infos: Vec<_> = tasks::names()
        .iter()
        .filter_map(|n| tasks::info(n))
        .collect();
    Json(json!({ "tasks": infos }))
}

async fn task_scene(Path(name): Path<String>) -> Result<Json<tasks::scene::Scene>, Problem> {
    tasks::scene(&name)
        .map(Json)
        .ok_or_else(|| Problem::not_found("such task"))
}

async fn get_task(Path(name): Path<String>) -> Result<Json<serde_json::Value>, Problem> {
    tasks::info(&name)
        .map(|i| Json(json!(i)))
        .ok_or_else(|| Problem::not_found("such task"))
}
