//! The HTTP API under /v1: jobs, their metrics, events and curves, sweeps, evaluations,
//! models, the task catalog, health; and the web UI at `/`.

mod auth;
mod curves;
mod encoding;
mod evaluations;
mod idempotency;
mod job_routes;
mod models;
mod nul;
mod page;
mod params;
mod policy;
mod problem;
mod prometheus;
mod rate;
mod stream;
mod sweeps;
mod tasks;
mod ui;

use std::time::Duration;

use axum::extract::rejection::BytesRejection;
use axum::extract::{DefaultBodyLimit, State};
use axum::http::{header, HeaderMap, StatusCode};
use axum::middleware::{from_fn, from_fn_with_state, map_response};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use jobs::limits::Limits;
use jobs::store::Store;
use serde_json::json;
use tower_http::limit::RequestBodyLimitLayer;
use tower_http::timeout::TimeoutLayer;

use auth::Tenant;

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
        .route(
            "/v1/jobs",
            post(job_routes::create_job).get(job_routes::list_jobs),
        )
        .route("/v1/jobs/defaults", get(job_routes::defaults))
        .route("/v1/jobs/{id}", get(job_routes::get_job))
        .route("/v1/jobs/{id}/cancel", post(job_routes::cancel_job))
        .route("/v1/jobs/{id}/metrics", get(job_routes::job_metrics))
        .route("/v1/jobs/{id}/events", get(job_routes::job_events))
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
        .route("/v1/tasks", get(tasks::list_tasks))
        .route("/v1/tasks/{name}", get(tasks::get_task))
        .route("/v1/tasks/{name}/scene", get(tasks::task_scene))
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

/// `GET /v1/limits`: what this server admits of one request.
async fn limits(State(s): State<AppState>, Tenant(_): Tenant) -> Json<Limits> {
    Json(s.limits.clone())
}

/// `GET /v1/usage`: the tenant's quotas in force and what it uses of each.
async fn usage(
    State(s): State<AppState>,
    Tenant(tenant): Tenant,
) -> Result<Json<serde_json::Value>, Problem> {
    let (quotas, usage) = s.store.quota_standing(&tenant).await?;
    Ok(Json(
        json!({"tenant": tenant, "quotas": quotas, "usage": usage}),
    ))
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
