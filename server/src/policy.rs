//! A job's trained policy: the module (`policy.wasm`), its metadata, and actions computed
//! by the module in the wasmtime sandbox (`act`).

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use axum::extract::rejection::JsonRejection;
use axum::extract::{Path, State};
use axum::http::{header, HeaderMap, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::Json;
use jobs::store::StoredPolicy;
use serde::Deserialize;
use serde_json::json;
use wasm_policy::{Host, HostConfig, Mode, Policy};

use crate::auth::Tenant;
use crate::job_routes::tenant_job;
use crate::params::Params;
use crate::{bad_query, AppState, Problem};

/// Observations per `act` request.
pub const MAX_ACT_BATCH: usize = 4096;
/// Compiled modules kept, by sha256.
const CACHE: usize = 64;

/// The sandbox and the modules it has compiled.
#[derive(Clone)]
pub struct Sandbox {
    host: Host,
    compiled: Arc<Mutex<HashMap<String, Policy>>>,
}

impl Sandbox {
    pub fn new() -> Result<Self, wasm_policy::HostError> {
        Ok(Self {
            host: Host::new(HostConfig::default())?,
            compiled: Arc::default(),
        })
    }

    /// Checks and compiles a module that is not stored (an upload).
    pub fn check(&self, wasm: &[u8]) -> Result<Policy, wasm_policy::HostError> {
        self.host.load(wasm)
    }

    /// The checked, compiled module for `p`, compiling at most once per sha256.
    fn load(&self, p: &StoredPolicy) -> Result<Policy, Problem> {
        let cached = self
            .compiled
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
            .get(&p.sha256)
            .cloned();
        if let Some(policy) = cached {
            return Ok(policy);
        }
        let policy = self
            .host
            .load(&p.wasm)
            .map_err(|e| Problem::internal(format!("the stored policy does not load: {e}")))?;
        let mut map = self
            .compiled
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner());
        if map.len() >= CACHE {
            map.clear();
        }
        map.insert(p.sha256.clone(), policy.clone());
        Ok(policy)
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolicyQuery {
    /// `final` (default): the policy stored when the job succeeded; `checkpoint`: compiled
    /// now from the job's latest checkpoint.
    source: Option<String>,
}

/// The policy a request asks for.
pub(crate) async fn stored_policy(
    s: &AppState,
    tenant: &str,
    id: &str,
    source: Option<&str>,
) -> Result<StoredPolicy, Problem> {
    let job = tenant_job(&s.store, tenant, id).await?;
    match source {
        None | Some("final") => s.store.policy(tenant, id).await?.ok_or_else(|| {
            Problem::new(
                StatusCode::CONFLICT,
                "policy-not-ready",
                "The job has no final policy yet",
                format!(
                    "job {id} is {}; its policy is compiled when it succeeds \
                     (?source=checkpoint compiles the latest checkpoint)",
                    job.status.as_str()
                ),
            )
        }),
        Some("checkpoint") => {
            let ck = s.store.checkpoint(tenant, id).await?.ok_or_else(|| {
                Problem::new(
                    StatusCode::CONFLICT,
                    "no-checkpoint",
                    "The job has no checkpoint yet",
                    format!("job {id} has not written a checkpoint"),
                )
            })?;
            let spec = job.job_spec()?;
            let id = id.to_string();
            tokio::task::spawn_blocking(move || jobs::policy::compile(&spec, &ck, &id))
                .await
                .map_err(|e| Problem::internal(e.to_string()))?
                .map_err(|e| Problem::internal(format!("compiling the checkpoint: {e}")))
        }
        Some(_) => Err(bad_query("source", "must be final or checkpoint")),
    }
}

/// `GET /v1/jobs/{id}/policy.wasm`
pub async fn download(
    State(s): State<AppState>,
    Tenant(tenant): Tenant,
    Path(id): Path<String>,
    headers: HeaderMap,
    Params(q): Params<PolicyQuery>,
) -> Result<Response, Problem> {
    let p = stored_policy(&s, &tenant, &id, q.source.as_deref()).await?;
    let etag = format!("\"{}\"", p.sha256);
    let matches = headers
        .get(header::IF_NONE_MATCH)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.split(',').any(|t| t.trim() == etag || t.trim() == "*"));
    if matches {
        return Ok((StatusCode::NOT_MODIFIED, [(header::ETAG, etag)]).into_response());
    }
    Ok((
        [
            (header::CONTENT_TYPE, "application/wasm".to_string()),
            (header::ETAG, etag),
            (
                header::CONTENT_DISPOSITION,
                format!("attachment; filename=\"policy-{id}.wasm\""),
            ),
        ],
        p.wasm,
    )
        .into_response())
}

/// `GET /v1/jobs/{id}/policy`
pub async fn describe(
    State(s): State<AppState>,
    Tenant(tenant): Tenant,
    Path(id): Path<String>,
    Params(q): Params<PolicyQuery>,
) -> Result<Json<serde_json::Value>, Problem> {
    let p = stored_policy(&s, &tenant, &id, q.source.as_deref()).await?;
    let metadata: serde_json::Value = serde_json::from_str(&p.metadata)
        .map_err(|e| Problem::internal(format!("stored metadata: {e}")))?;
    Ok(Json(json!({
        "job_id": id,
        "sha256": p.sha256,
        "size_bytes": p.wasm.len(),
        "created_at": p.created_at,
        "metadata": metadata,
        "evaluation": p.evaluation,
    })))
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActRequest {
    /// Raw observations, one row per state.
    observations: Vec<Vec<f32>>,
    #[serde(default)]
    mode: ActMode,
    /// Seeds the module's sampler (stochastic mode): any u64, passed to the module's
    /// `seed(i64)` bit for bit, as the Python client's local `Policy` does.
    #[serde(default)]
    seed: u64,
    /// Moves the sampling floor to this goal achievement.
    goal_achievement: Option<f32>,
}

#[derive(Clone, Copy, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
enum ActMode {
    #[default]
    Deterministic,
    Stochastic,
}

/// `POST /v1/jobs/{id}/act`
pub async fn act(
    State(s): State<AppState>,
    Tenant(tenant): Tenant,
    Path(id): Path<String>,
    body: Result<Json<ActRequest>, JsonRejection>,
) -> Result<Json<serde_json::Value>, Problem> {
    // Another tenant's job is a 404 whatever the body says.
    let p = stored_policy(&s, &tenant, &id, None).await?;
    let Json(req) = body.map_err(|e| Problem::invalid(e.body_text(), vec![]))?;
    if req.observations.is_empty() || req.observations.len() > MAX_ACT_BATCH {
        return Err(bad_query(
            "observations",
            &format!("must hold 1 to {MAX_ACT_BATCH} rows"),
        ));
    }
    if let Some(g) = req.goal_achievement {
        if !(0.0..=1.0).contains(&g) {
            return Err(bad_query("goal_achievement", "must be in [0, 1]"));
        }
    }
    let mode = match req.mode {
        ActMode::Deterministic => Mode::Deterministic,
        ActMode::Stochastic => Mode::Stochastic,
    };
    let sha = p.sha256.clone();
    let sandbox = s.sandbox.clone();
    // Compiling (first use of a module) and running are CPU work: off the async threads.
    let actions = tokio::task::spawn_blocking(move || -> Result<Vec<Vec<f32>>, Problem> {
        let host_error = |e: wasm_policy::HostError| Problem::internal(format!("sandbox: {e}"));
        let mut session = sandbox.load(&p)?.instantiate().map_err(host_error)?;
        let dim = session.obs_dim();
        if let Some(i) = req.observations.iter().position(|o| o.len() != dim) {
            return Err(bad_query(
                &format!("observations[{i}]"),
                &format!("must hold {dim} values"),
            ));
        }
        session.seed(req.seed).map_err(host_error)?;
        if let Some(g) = req.goal_achievement {
            session.set_goal_achievement(g).map_err(host_error)?;
        }
        req.observations
            .iter()
            .map(|o| session.act(o, mode).map_err(host_error))
            .collect()
    })
    .await
    .map_err(|e| Problem::internal(e.to_string()))??;
    Ok(Json(json!({ "actions": actions, "sha256": sha })))
}
