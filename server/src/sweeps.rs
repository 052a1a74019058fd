//! `/v1/sweeps`: a grid of job specs x seeds submitted as one resource, read back with
//! per-configuration statistics over its children (`engine::sweep::summary`, the same
//! code as the local `gage sweep`), as JSON and as CSV.

use std::collections::HashMap;

use axum::extract::rejection::BytesRejection;
use axum::extract::{Path, State};
use axum::http::{header, HeaderMap, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::Json;
use engine::sweep::summary::{self, ConfigurationSummary, Outcome};
use engine::sweep::{Expansion, SweepSpec};
use engine::train::MetricsRow;
use jobs::store::{sha256_hex, ChildCounts, Job, JobProgress, NewChild, Status, Store, Sweep};
use serde::Serialize;

use crate::auth::Tenant;
use crate::idempotency::{abandon_on_error, reserve_key, Idempotent};
use crate::job_routes::admit_jobs;
use crate::page::{Page, PageQuery, PageRequest};
use crate::params::Params;
use crate::{json_text, AppState, Problem};

/// Metric rows read per child: more than any job logs (a row per iteration).
pub(crate) const MAX_ROWS: i64 = 1_000_000;

/// The tenant's sweep, or a 404 (also for another tenant's sweep).
pub(crate) async fn tenant_sweep(store: &Store, tenant: &str, id: &str) -> Result<Sweep, Problem> {
    store
        .get_sweep(tenant, id)
        .await?
        .ok_or_else(|| Problem::not_found("such sweep"))
}

/// A stored sweep's file and expansion. It was validated when it was submitted; a
/// sweep this server can no longer expand is the server's problem, not the client's.
pub(crate) fn expansion(sweep: &Sweep) -> Result<(SweepSpec, Expansion), Problem> {
    let spec = SweepSpec::from_json(sweep.spec.get())
        .map_err(|e| Problem::internal(format!("stored sweep {}: {e}", sweep.id)))?;
    let e = spec
        .expand()
        .map_err(|e| Problem::internal(format!("stored sweep {}: {e}", sweep.id)))?;
    Ok((spec, e))
}

pub async fn create(
    State(s): State<AppState>,
    Tenant(tenant): Tenant,
    headers: HeaderMap,
    body: Result<axum::body::Bytes, BytesRejection>,
) -> Result<Response, Problem> {
    let text = json_text(&headers, &body)?;
    let _models = crate::job_routes::load_named_models(&s, &tenant, text).await?;
    let spec = SweepSpec::from_json(text)?;
    let e = spec.expand()?;
    // Every child within this server's limits, each problem under the grid entry (or the
    // base field) that sizes it.
    let mut problems: Vec<engine::spec::Problem> = Vec::new();
    // A configuration's seeds cost the same: its first child stands for them all.
    for seeds in e
        .children
        .chunk_by(|a, b| a.configuration == b.configuration)
    {
        if let Err(ps) = s.limits.admit(&seeds[0].spec) {
            let conf = &e.configurations[seeds[0].configuration];
            problems.extend(ps.into_iter().map(|p| spec.attribute(conf, p)));
        }
    }
    problems.dedup();
    if !problems.is_empty() {
        return Err(Problem::fields(problems));
    }
    // The route is part of the hash: a key used for a job is not replayed as a sweep.
    let hash = sha256_hex(format!("POST /v1/sweeps\n{text}").as_bytes());
    let key = match reserve_key(&s, &tenant, &headers, &hash).await? {
        Idempotent::Create(key) => key,
        Idempotent::Replay(id) => {
            let sweep = tenant_sweep(&s.store, &tenant, &id).await?;
            return Ok(created(view(&s.store, sweep).await?));
        }
    };
    admit_jobs(&s, &tenant, e.children.len(), key.as_deref()).await?;
    let children: Vec<NewChild> = e
        .children
        .iter()
        .map(|c| NewChild {
            id: uuid::Uuid::new_v4().to_string(),
            configuration: c.configuration,
            spec: c.spec.clone(),
            max_attempts: c
                .spec
                .max_attempts
                .map_or(s.limits.default_max_attempts, i64::from),
        })
        .collect();
    let id = uuid::Uuid::new_v4().to_string();
    let made = s
        .store
        .create_sweep(&tenant, &id, &spec.name, text, &children, key.as_deref())
        .await;
    let sweep = abandon_on_error(&s, &tenant, key.as_deref(), made).await?;
    Ok(created(view(&s.store, sweep).await?))
}

fn created(v: SweepView) -> Response {
    (
        StatusCode::CREATED,
        [(header::LOCATION, format!("/v1/sweeps/{}", v.id))],
        Json(v),
    )
        .into_response()
}

/// A child as a sweep shows it.
#[derive(Serialize)]
struct ChildView {
    id: String,
    seed: u64,
    status: Status,
    progress: Option<JobProgress>,
}

/// A configuration: its summary and its children.
#[derive(Serialize)]
struct ConfigurationView {
    #[serde(flatten)]
    summary: ConfigurationSummary,
    jobs: Vec<ChildView>,
}

#[derive(Serialize)]
pub struct SweepView {
    id: String,
    name: String,
    status: Status,
    created_at: i64,
    children: ChildCounts,
    /// How the final values are defined, and the statistics over seeds.
    definitions: &'static str,
    configurations: Vec<ConfigurationView>,
    spec: Box<serde_json::value::RawValue>,
}

/// A child's logged column: a value per row, NaN where a row has none; `None` when no
/// row has the column.
pub(crate) fn column(rows: &[MetricsRow], name: &str) -> Option<Vec<f64>> {
    rows.iter().any(|r| r.names().any(|n| n == name)).then(|| {
        rows.iter()
            .map(|r| r.get(name).unwrap_or(f64::NAN))
            .collect()
    })
}

/// The children's metric rows, in the order of `children`.
pub(crate) async fn rows_of(
    store: &Store,
    children: &[Job],
) -> Result<Vec<Vec<MetricsRow>>, Problem> {
    let mut all = Vec::with_capacity(children.len());
    for c in children {
        all.push(store.metrics(&c.id, -1, MAX_ROWS).await?);
    }
    Ok(all)
}

/// The sweep with its children and its summary over the children that succeeded.
async fn view(store: &Store, sweep: Sweep) -> Result<SweepView, Problem> {
    let (spec, e) = expansion(&sweep)?;
    let children = store.sweep_children(&sweep.id).await?;
    let evaluations: HashMap<String, _> = store
        .sweep_evaluations(&sweep.id)
        .await?
        .into_iter()
        .collect();
    let succeeded: Vec<Job> = children
        .iter()
        .filter(|j| j.status == Status::Succeeded)
        .cloned()
        .collect();
    let mut outcomes = Vec::with_capacity(succeeded.len());
    for (job, rows) in succeeded.iter().zip(rows_of(store, &succeeded).await?) {
        let policy = evaluations.get(&job.id).map_or((f64::NAN, f64::NAN), |v| {
            (v.mean_return, v.mean_goal_achievement)
        });
        let outcome = Outcome::new(&spec, configuration_of(job)?, |m| column(&rows, m), policy)
            .map_err(|m| Problem::internal(format!("job {}: {m}", job.id)))?;
        outcomes.push(outcome);
    }
    let mut jobs_of: Vec<Vec<ChildView>> =
        (0..e.configurations.len()).map(|_| Vec::new()).collect();
    for j in &children {
        let seed = j.job_spec()?.seed;
        if let Some(list) = jobs_of.get_mut(configuration_of(j)?) {
            list.push(ChildView {
                id: j.id.clone(),
                seed,
                status: j.status,
                progress: j.progress.clone(),
            });
        }
    }
    let counts = ChildCounts::of(&children);
    // 10,000 bootstrap resamples per configuration and metric: off the async threads.
    let summaries = tokio::task::spawn_blocking(move || summary::summarize(&spec, &e, &outcomes))
        .await
        .map_err(|err| Problem::internal(format!("summarizing sweep {}: {err}", sweep.id)))?;
    Ok(SweepView {
        id: sweep.id,
        name: sweep.name,
        status: counts.status(),
        created_at: sweep.created_at,
        children: counts,
        definitions: summary::DEFINITIONS,
        configurations: summaries
            .into_iter()
            .zip(jobs_of)
            .map(|(summary, jobs)| ConfigurationView { summary, jobs })
            .collect(),
        spec: sweep.spec,
    })
}

fn configuration_of(j: &Job) -> Result<usize, Problem> {
    j.configuration
        .and_then(|c| usize::try_from(c).ok())
        .ok_or_else(|| Problem::internal(format!("job {} has no configuration", j.id)))
}

pub async fn get(
    State(s): State<AppState>,
    Tenant(tenant): Tenant,
    Path(id): Path<String>,
) -> Result<Json<SweepView>, Problem> {
    let sweep = tenant_sweep(&s.store, &tenant, &id).await?;
    Ok(Json(view(&s.store, sweep).await?))
}

/// A sweep in a list: no summary, only its children's states.
#[derive(Serialize)]
pub(crate) struct SweepItem {
    id: String,
    name: String,
    status: Status,
    created_at: i64,
    children: ChildCounts,
}

pub async fn list(
    State(s): State<AppState>,
    Tenant(tenant): Tenant,
    Params(q): Params<PageQuery>,
) -> Result<Json<Page<SweepItem>>, Problem> {
    let page = PageRequest::new(q.after.as_deref(), q.limit)?;
    let sweeps = s
        .store
        .list_sweeps(&tenant, page.before, page.limit + 1)
        .await?;
    let page = page.page("sweeps", sweeps, |w| w.seq);
    let mut items = Vec::with_capacity(page.items.len());
    for w in &page.items {
        let counts = ChildCounts::of(&s.store.sweep_children(&w.id).await?);
        items.push(SweepItem {
            id: w.id.clone(),
            name: w.name.clone(),
            status: counts.status(),
            created_at: w.created_at,
            children: counts,
        });
    }
    Ok(Json(page.with_items(items)))
}

pub async fn cancel(
    State(s): State<AppState>,
    Tenant(tenant): Tenant,
    Path(id): Path<String>,
) -> Result<Response, Problem> {
    let sweep = tenant_sweep(&s.store, &tenant, &id).await?;
    let reached = s.store.cancel_sweep(&tenant, &id).await?;
    let v = view(&s.store, sweep).await?;
    if reached == 0 && v.status.is_final() {
        return Err(Problem::new(
            StatusCode::CONFLICT,
            "sweep-finished",
            "The sweep has already finished",
            format!("sweep {id} is {}", v.status.as_str()),
        ));
    }
    Ok((StatusCode::ACCEPTED, Json(v)).into_response())
}

pub async fn summary_csv(
    State(s): State<AppState>,
    Tenant(tenant): Tenant,
    Path(id): Path<String>,
) -> Result<Response, Problem> {
    let sweep = tenant_sweep(&s.store, &tenant, &id).await?;
    let v = view(&s.store, sweep).await?;
    let summaries: Vec<ConfigurationSummary> =
        v.configurations.into_iter().map(|c| c.summary).collect();
    Ok((
        [(header::CONTENT_TYPE, "text/csv")],
        summary::to_csv(&summaries),
    )
        .into_response())
}
