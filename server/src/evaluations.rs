//! `/v1/evaluations`: a policy module (a job's, or uploaded) run on fresh episodes of a
//! task by a worker, in the sandbox, with per-episode results and optionally recorded
//! episodes for a replay. The module is checked here, when it is submitted: one the
//! sandbox refuses, or whose sizes or metadata do not fit the task, is a 422 with the
//! reason, and never reaches a worker.

use axum::body::Bytes;
use axum::extract::rejection::BytesRejection;
use axum::extract::{Path, State};
use axum::http::{header, HeaderMap, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::Json;
use engine::evaluation::{Sampling, SamplingMode};
use engine::spec::Problem as FieldProblem;
use engine::tasks::{self, TaskParams};
use jobs::store::{EvaluationRecord, EvaluationRequest, ModuleSource, Status};
use serde::Deserialize;

use crate::auth::Tenant;
use crate::page::{Page, PageQuery, PageRequest};
use crate::params::Params;
use crate::policy::stored_policy;
use crate::{bad_query, AppState, Problem, BODY_LIMIT};
use jobs::quota::Quota;

/// The largest seed: the largest integer a JSON number carries exactly into JavaScript,
/// where a replay seeds the module again.
const MAX_SEED: u64 = (1 << 53) - 1;

/// What a request may say, beside the module; every field optional but `job_id` (in a
/// JSON body) and `task` (for an uploaded module without metadata).
#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct Asked {
    /// JSON bodies only: the job whose policy runs.
    job_id: Option<String>,
    /// JSON bodies only: `final` (default) or `checkpoint`.
    source: Option<ModuleSource>,
    task: Option<String>,
    episodes: Option<usize>,
    seed: Option<u64>,
    mode: Option<SamplingMode>,
    goal_achievement: Option<f32>,
    /// In a JSON body an object; in the query string of an upload, that object as JSON.
    task_params: Option<serde_json::Value>,
    record: Option<usize>,
}

fn field(field: &str, message: impl Into<String>) -> FieldProblem {
    FieldProblem {
        field: field.into(),
        message: message.into(),
    }
}

/// The job an evaluated module came from.
struct FromJob {
    id: String,
    source: ModuleSource,
    task: String,
}

/// The request, every default filled in, and the spec its episodes run under; or every
/// problem with it, each naming its field.
async fn admit(
    s: &AppState,
    tenant: &str,
    asked: Asked,
    wasm: &[u8],
    job: Option<FromJob>,
) -> Result<(EvaluationRequest, engine::spec::JobSpec), Problem> {
    let limits = &s.limits;
    let mut problems = Vec::new();
    let episodes = asked.episodes.unwrap_or(10);
    if !(1..=limits.max_evaluation_episodes).contains(&episodes) {
        problems.push(field(
            "episodes",
            format!("must be in 1..={}", limits.max_evaluation_episodes),
        ));
    }
    let record = asked.record.unwrap_or(0);
    let most = limits.max_recorded_episodes.min(episodes);
    if record > most {
        problems.push(field(
            "record",
            format!(
                "must be at most {most} (the episodes asked for, and this server's limit of {})",
                limits.max_recorded_episodes
            ),
        ));
    }
    if let Some(g) = asked.goal_achievement {
        if !(0.0..=1.0).contains(&g) {
            problems.push(field("goal_achievement", "must be in [0, 1]"));
        }
    }
    let seed = asked.seed.unwrap_or(0);
    if seed > MAX_SEED {
        problems.push(field(
            "seed",
            format!("must be at most {MAX_SEED}, so that a browser reads it exactly"),
        ));
    }
    let task_params: Option<TaskParams> = match asked.task_params {
        Some(v) => match serde_json::from_value(v) {
            Ok(p) => Some(p),
            Err(e) => {
                problems.push(field("task_params", e.to_string()));
                None
            }
        },
        None => None,
    };
    // Compiling a module (up to the module limit) is CPU work: off the async threads.
    let (sandbox, bytes) = (s.sandbox.clone(), wasm.to_vec());
    let policy = tokio::task::spawn_blocking(move || sandbox.check(&bytes))
        .await
        .map_err(|e| Problem::internal(e.to_string()))?
        .map_err(|e| Problem::fields(vec![field("module", e.to_string())]))?;
    let (job_id, source, job_task) = match job {
        Some(j) => (Some(j.id), j.source, Some(j.task)),
        None => (None, ModuleSource::Upload, None),
    };
    let metadata_task = policy.metadata.as_ref().map(|m| m.task.clone());
    let Some(task) = asked.task.or(job_task).or(metadata_task) else {
        problems.push(field(
            "task",
            "required: the module's metadata does not name its task",
        ));
        return Err(Problem::fields(problems));
    };
    // A module trained on a model names the model in its spec: the tenant's, loaded, so
    // that the spec validates and the episodes can be built.
    let model_id = policy
        .metadata
        .as_ref()
        .and_then(|m| m.spec["model"]["id"].as_str().map(str::to_string));
    let _model = match model_id {
        Some(id) => Some(
            crate::models::tenant_model(&s.store, &limits.model, tenant, &id)
                .await
                .map_err(|_| {
                    Problem::fields(vec![field(
                        "module",
                        format!("the module was trained on model `{id}`, which this tenant does not have"),
                    )])
                })?,
        ),
        None => None,
    };
    if tasks::info(&task).is_none() && !tasks::TEMPLATES.contains(&task.as_str()) {
        problems.push(field(
            "task",
            format!(
                "unknown task `{task}`; the tasks are {}",
                tasks::names().join(", ")
            ),
        ));
    }
    if !problems.is_empty() {
        return Err(Problem::fields(problems));
    }
    let spec = jobs::evaluation::spec_for(policy.metadata.as_ref(), &task, task_params)
        .map_err(Problem::fields)?;
    let info = spec.task_info().ok_or_else(|| {
        Problem::fields(vec![field(
            "task",
            format!("`{task}` needs the model it is a template over"),
        )])
    })?;
    let length = spec
        .task_params
        .episode_length
        .unwrap_or(info.default_episode_length);
    if record * length > limits.max_recorded_steps {
        return Err(Problem::fields(vec![field(
            "task_params.episode_length",
            format!(
                "{record} recorded episodes of {length} steps pass this server's limit of {} \
                 recorded steps",
                limits.max_recorded_steps
            ),
        )]));
    }
    let (checked, task_name) = (policy.clone(), task.clone());
    tokio::task::spawn_blocking(move || engine::export::fits(&checked, &task_name, &info))
        .await
        .map_err(|e| Problem::internal(e.to_string()))?
        .map_err(|e| Problem::fields(vec![field("module", e.to_string())]))?;
    let request = EvaluationRequest {
        task,
        episodes,
        record,
        sampling: Sampling {
            mode: asked.mode.unwrap_or_default(),
            seed,
            goal_achievement: asked.goal_achievement,
        },
        task_params: spec.task_params.clone(),
        job_id,
        source,
        wall_seconds: limits.evaluation_wall_seconds,
        model_id: spec.model.as_ref().map(|m| m.id.clone()),
    };
    Ok((request, spec))
}

/// The body as a module (`application/wasm`) or as JSON naming a job.
enum Body<'a> {
    Module(&'a [u8]),
    Json(&'a str),
}

fn body<'a>(
    s: &AppState,
    headers: &HeaderMap,
    body: &'a Result<Bytes, BytesRejection>,
) -> Result<Body<'a>, Problem> {
    let bytes = body.as_ref().map_err(|e| {
        Problem::new(
            e.status(),
            "body-rejected",
            "The request body was rejected",
            format!(
                "{} (a module may be up to {} bytes)",
                e.body_text(),
                s.limits.max_module_bytes
            ),
        )
    })?;
    let ct = headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .unwrap_or("application/json");
    if ct.starts_with("application/wasm") {
        return Ok(Body::Module(bytes));
    }
    if !ct.starts_with("application/json") {
        return Err(Problem::new(
            StatusCode::UNSUPPORTED_MEDIA_TYPE,
            "unsupported-media-type",
            "Unsupported media type",
            "send a job's evaluation as application/json, or a module as application/wasm",
        ));
    }
    if bytes.len() > BODY_LIMIT {
        return Err(Problem::new(
            StatusCode::PAYLOAD_TOO_LARGE,
            "body-rejected",
            "The request body was rejected",
            format!("a JSON body may be up to {BODY_LIMIT} bytes"),
        ));
    }
    std::str::from_utf8(bytes)
        .map(Body::Json)
        .map_err(|_| Problem::invalid("the body is not UTF-8", vec![]))
}

fn parse_json(text: &str) -> Result<Asked, Problem> {
    let de = &mut serde_json::Deserializer::from_str(text);
    serde_path_to_error::deserialize(de).map_err(|e| {
        let path = e.path().to_string();
        let path = if path == "." { String::new() } else { path };
        Problem::fields(vec![field(&path, e.into_inner().to_string())])
    })
}

/// `POST /v1/evaluations`
pub async fn create(
    State(s): State<AppState>,
    Tenant(tenant): Tenant,
    headers: HeaderMap,
    Params(q): Params<Asked>,
    raw: Result<Bytes, BytesRejection>,
) -> Result<Response, Problem> {
    // Before any module is compiled.
    let (quotas, usage) = s.store.quota_standing(&tenant).await?;
    quotas.admit(&usage, Quota::Evaluations, 1)?;
    let (asked, wasm, job) = match body(&s, &headers, &raw)? {
        Body::Module(wasm) => {
            let mut asked = q;
            if asked.job_id.is_some() || asked.source.is_some() {
                return Err(bad_query(
                    "job_id",
                    "an uploaded module is evaluated by itself: name a job in a JSON body instead",
                ));
            }
            // The query string carries task_params as JSON text.
            if let Some(serde_json::Value::String(t)) = &asked.task_params {
                asked.task_params = Some(
                    serde_json::from_str(t)
                        .map_err(|e| bad_query("task_params", &format!("not JSON: {e}")))?,
                );
            }
            (asked, wasm.to_vec(), None)
        }
        Body::Json(text) => {
            if !q.is_empty() {
                return Err(bad_query(
                    "query",
                    "with a JSON body, every parameter goes in the body",
                ));
            }
            let asked = parse_json(text)?;
            let Some(id) = asked.job_id.clone() else {
                return Err(Problem::fields(vec![field(
                    "job_id",
                    "required (or upload a module as application/wasm)",
                )]));
            };
            let source = asked.source.unwrap_or(ModuleSource::Final);
            let source_name = match source {
                ModuleSource::Final => "final",
                ModuleSource::Checkpoint => "checkpoint",
                ModuleSource::Upload => {
                    return Err(Problem::fields(vec![field(
                        "source",
                        "must be final or checkpoint",
                    )]))
                }
            };
            let job = crate::job_routes::tenant_job(&s.store, &tenant, &id).await?;
            let p = stored_policy(&s, &tenant, &id, Some(source_name)).await?;
            let from = FromJob {
                id,
                source,
                task: job.task,
            };
            (asked, p.wasm, Some(from))
        }
    };
    // The evaluation keeps its own copy of the module (and later its recording).
    let module_bytes = i64::try_from(wasm.len()).unwrap_or(i64::MAX);
    quotas.admit(&usage, Quota::StoredBytes, module_bytes)?;
    let (request, spec) = admit(&s, &tenant, asked, &wasm, job).await?;
    let id = uuid::Uuid::new_v4().to_string();
    let made = s
        .store
        .create_evaluation(&tenant, &id, &request, &spec, &wasm)
        .await?;
    Ok((
        StatusCode::CREATED,
        [(header::LOCATION, format!("/v1/evaluations/{id}"))],
        Json(made),
    )
        .into_response())
}

impl Asked {
    fn is_empty(&self) -> bool {
        self.job_id.is_none()
            && self.source.is_none()
            && self.task.is_none()
            && self.episodes.is_none()
            && self.seed.is_none()
            && self.mode.is_none()
            && self.goal_achievement.is_none()
            && self.task_params.is_none()
            && self.record.is_none()
    }
}

async fn tenant_evaluation(
    s: &AppState,
    tenant: &str,
    id: &str,
) -> Result<EvaluationRecord, Problem> {
    s.store
        .evaluation(tenant, id)
        .await?
        .ok_or_else(|| Problem::not_found("such evaluation"))
}

/// `GET /v1/evaluations/{id}`
pub async fn get(
    State(s): State<AppState>,
    Tenant(tenant): Tenant,
    Path(id): Path<String>,
) -> Result<Json<EvaluationRecord>, Problem> {
    Ok(Json(tenant_evaluation(&s, &tenant, &id).await?))
}

/// `GET /v1/evaluations`
pub async fn list(
    State(s): State<AppState>,
    Tenant(tenant): Tenant,
    Params(q): Params<PageQuery>,
) -> Result<Json<Page<EvaluationRecord>>, Problem> {
    let page = PageRequest::new(q.after.as_deref(), q.limit)?;
    let rows = s
        .store
        .list_evaluations(&tenant, page.before, page.limit + 1)
        .await?;
    Ok(Json(page.page("evaluations", rows, |e| e.seq)))
}

/// `GET /v1/evaluations/{id}/module.wasm`: the module the evaluation runs, which a replay
/// runs again in the browser.
pub async fn module(
    State(s): State<AppState>,
    Tenant(tenant): Tenant,
    Path(id): Path<String>,
) -> Result<Response, Problem> {
    let wasm = s
        .store
        .evaluation_module(&tenant, &id)
        .await?
        .ok_or_else(|| Problem::not_found("such evaluation"))?;
    Ok(([(header::CONTENT_TYPE, "application/wasm")], wasm).into_response())
}

/// `GET /v1/evaluations/{id}/recording`: the recorded episodes, as
/// `gage policy eval --record` writes them.
pub async fn recording(
    State(s): State<AppState>,
    Tenant(tenant): Tenant,
    Path(id): Path<String>,
) -> Result<Response, Problem> {
    let e = tenant_evaluation(&s, &tenant, &id).await?;
    if e.request.record == 0 {
        return Err(Problem::not_found("recording: the evaluation records none"));
    }
    if !e.status.is_final() {
        return Err(Problem::new(
            StatusCode::CONFLICT,
            "recording-not-ready",
            "The evaluation has not finished",
            format!("evaluation {id} is {}", e.status.as_str()),
        ));
    }
    if e.status != Status::Succeeded {
        return Err(Problem::not_found("recording: the evaluation failed"));
    }
    let bytes = s
        .store
        .recording(&tenant, &id)
        .await?
        .ok_or_else(|| Problem::not_found("such recording"))?;
    Ok(([(header::CONTENT_TYPE, "application/json")], bytes).into_response())
}
