//! `/v1/models`: a tenant's robot descriptions (MJCF, with the files they name), checked
//! by loading them when they are uploaded and stored content-addressed. A job trains on
//! one through a template (`task: forward` with `model.id`).
//!
//! Upload: one `multipart/form-data` request; the part named `model` is the description
//! and each part named `file` is a file it names, every part's filename being its path
//! relative to the description (`curl -F model=@ant.xml -F 'file=@meshes/leg.stl;filename=meshes/leg.stl'`).

use std::collections::BTreeMap;
use std::sync::Arc;

use axum::extract::multipart::{Multipart, MultipartRejection};
use axum::extract::{Path, State};
use axum::http::{header, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::Json;
use engine::model::{Model, ModelError, ModelFiles, ModelLimits};
use engine::spec::Problem as FieldProblem;
use jobs::quota::Quota;
use jobs::store::{Deleted, ModelRecord, Store};

use crate::auth::Tenant;
use crate::page::{Page, PageQuery, PageRequest};
use crate::params::Params;
use crate::{AppState, Problem};

fn field(field: &str, message: impl Into<String>) -> FieldProblem {
    FieldProblem {
        field: field.into(),
        message: message.into(),
    }
}

/// A model that does not check: a 422 naming the part at fault (`model`, the
/// description, or `file`, one it names) with the loader's reason.
fn refused(e: ModelError) -> Problem {
    let part = match e {
        ModelError::Path { .. } | ModelError::Missing { .. } => "file",
        _ => "model",
    };
    Problem::fields(vec![field(part, e.to_string())])
}

/// A multipart body that could not be read: past the body limit (a client that sent no
/// `Content-Length` is stopped only while streaming) a 413, otherwise a 400, the framing
/// being the client's.
fn body_problem(e: &axum::extract::multipart::MultipartError, limit: u64) -> Problem {
    let mut source: Option<&(dyn std::error::Error + 'static)> = Some(e);
    let mut too_large = e.status() == StatusCode::PAYLOAD_TOO_LARGE;
    while let Some(err) = source {
        too_large |= err.to_string().contains("length limit exceeded");
        source = err.source();
    }
    if too_large {
        return Problem::new(
            StatusCode::PAYLOAD_TOO_LARGE,
            "payload-too-large",
            "The request body is too large",
            format!("a model's files are limited to {limit} bytes"),
        );
    }
    Problem::new(
        StatusCode::BAD_REQUEST,
        "body-rejected",
        "The request body was rejected",
        e.body_text(),
    )
}

/// The bytes multipart framing may add to the files' own: part headers and boundaries.
pub const MULTIPART_SLACK: usize = 1 << 16;

/// Loads `files` off the async threads.
pub async fn load(files: ModelFiles, limits: ModelLimits) -> Result<Arc<Model>, Problem> {
    tokio::task::spawn_blocking(move || jobs::model::load(&files, &limits))
        .await
        .map_err(|e| Problem::internal(e.to_string()))?
        .map_err(refused)
}

/// The tenant's model `id`, loaded: what a job spec naming it validates against. Another
/// tenant's model, or none, is a 422 at `model.id`.
pub async fn tenant_model(
    store: &Store,
    limits: &ModelLimits,
    tenant: &str,
    id: &str,
) -> Result<Arc<Model>, Problem> {
    // Checked before the database sees it: PostgreSQL's text cannot hold every string.
    if !engine::model::files::is_id(id) {
        return Err(Problem::fields(vec![field(
            "model.id",
            "not a model id (64 lowercase hex digits)",
        )]));
    }
    let Some(files) = store.model_files(tenant, id).await? else {
        return Err(Problem::fields(vec![field(
            "model.id",
            format!("no model `{id}`: upload it with POST /v1/models"),
        )]));
    };
    load(files, limits.clone()).await
}

pub async fn create(
    State(s): State<AppState>,
    Tenant(tenant): Tenant,
    multipart: Result<Multipart, MultipartRejection>,
) -> Result<Response, Problem> {
    let mut multipart = multipart.map_err(|e| {
        Problem::new(
            StatusCode::UNSUPPORTED_MEDIA_TYPE,
            "unsupported-media-type",
            "Unsupported media type",
            format!("send the model as multipart/form-data: {}", e.body_text()),
        )
    })?;
    let mut main = None;
    let mut files = BTreeMap::new();
    let limit = s.limits.model.max_bytes;
    let bad_body = |e: axum::extract::multipart::MultipartError| body_problem(&e, limit);
    while let Some(part) = multipart.next_field().await.map_err(bad_body)? {
        let name = part.name().unwrap_or_default().to_string();
        if name != "model" && name != "file" {
            return Err(Problem::fields(vec![field(
                &name,
                "unknown part: send the description as `model` and what it names as `file`",
            )]));
        }
        let Some(path) = part.file_name().map(str::to_string) else {
            return Err(Problem::fields(vec![field(
                &name,
                "a part needs a filename: its path relative to the description",
            )]));
        };
        let bytes = part.bytes().await.map_err(bad_body)?;
        if name == "model" && main.replace(path.clone()).is_some() {
            return Err(Problem::fields(vec![field(
                "model",
                "send one description",
            )]));
        }
        if files.insert(path.clone(), bytes.to_vec()).is_some() {
            return Err(Problem::fields(vec![field(
                "file",
                format!("{path} is sent twice"),
            )]));
        }
    }
    let Some(main) = main else {
        return Err(Problem::fields(vec![field(
            "model",
            "required: the description (MJCF) as a part named `model`",
        )]));
    };
    let files = ModelFiles::new(&main, files).map_err(refused)?;
    // A model the tenant already stores (the same files) adds nothing.
    if s.store.get_model(&tenant, &files.id()).await?.is_none() {
        let (quotas, usage) = s.store.quota_standing(&tenant).await?;
        quotas.admit(&usage, Quota::Models, 1)?;
        let bytes = i64::try_from(files.total_bytes()).unwrap_or(i64::MAX);
        quotas.admit(&usage, Quota::StoredBytes, bytes)?;
    }
    let model = load(files.clone(), s.limits.model.clone()).await?;
    let (record, new) = s
        .store
        .create_model(&tenant, &files, model.summary())
        .await?;
    let status = if new {
        StatusCode::CREATED
    } else {
        StatusCode::OK
    };
    Ok((
        status,
        [(header::LOCATION, format!("/v1/models/{}", record.id))],
        Json(record),
    )
        .into_response())
}

/// One page of `GET /v1/models`.
pub async fn list(
    State(s): State<AppState>,
    Tenant(tenant): Tenant,
    Params(q): Params<PageQuery>,
) -> Result<Json<Page<ModelRecord>>, Problem> {
    let page = PageRequest::new(q.after.as_deref(), q.limit)?;
    let models = s
        .store
        .list_models(&tenant, page.before, page.limit + 1)
        .await?;
    Ok(Json(page.page("models", models, |m| m.seq)))
}

pub async fn get(
    State(s): State<AppState>,
    Tenant(tenant): Tenant,
    Path(id): Path<String>,
) -> Result<Json<ModelRecord>, Problem> {
    s.store
        .get_model(&tenant, &id)
        .await?
        .map(Json)
        .ok_or_else(|| Problem::not_found("such model"))
}

/// `GET /v1/models/{id}/scene`: the model's bodies as the replay draws them, at the
/// built pose.
pub async fn scene(
    State(s): State<AppState>,
    Tenant(tenant): Tenant,
    Path(id): Path<String>,
) -> Result<Json<engine::tasks::scene::Scene>, Problem> {
    let Some(files) = s.store.model_files(&tenant, &id).await? else {
        return Err(Problem::not_found("such model"));
    };
    let model = load(files, s.limits.model.clone()).await?;
    let source = engine::tasks::TaskSource::forward(model, Default::default());
    let task = source.make();
    Ok(Json(engine::tasks::scene::describe(
        "forward",
        task.as_ref(),
    )))
}

pub async fn delete(
    State(s): State<AppState>,
    Tenant(tenant): Tenant,
    Path(id): Path<String>,
) -> Result<Response, Problem> {
    match s.store.delete_model(&tenant, &id).await? {
        Deleted::Deleted => Ok(StatusCode::NO_CONTENT.into_response()),
        Deleted::NotFound => Err(Problem::not_found("such model")),
        Deleted::InUse(n) => Err(Problem::new(
            StatusCode::CONFLICT,
            "model-in-use",
            "The model is in use",
            format!("{n} jobs train on this model; it stays while they exist"),
        )),
    }
}
