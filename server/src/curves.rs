//! Learning curves as SVG: a sweep's metric per configuration (the mean over its
//! children with a one-sd band, as the paper's figures) and a job's own curves.

use axum::extract::{Path, State};
use axum::http::header;
use axum::response::{IntoResponse, Response};
use engine::train::MetricsRow;
use serde::Deserialize;

use crate::auth::Tenant;
use crate::job_routes::tenant_job;
use crate::params::Params;
use crate::sweeps::{column, expansion, rows_of, tenant_sweep, MAX_ROWS};
use crate::{bad_query, AppState, Problem};

/// `(env steps, value)` per logged row of one column.
fn curve(rows: &[MetricsRow], name: &str) -> Vec<(f64, f64)> {
    rows.iter()
        .map(|r| {
            (
                r.get("env_steps").unwrap_or(f64::NAN),
                r.get(name).unwrap_or(f64::NAN),
            )
        })
        .collect()
}

fn svg_response(svg: Result<String, charts::ChartError>) -> Result<Response, Problem> {
    let svg = svg.map_err(|e| Problem::internal(e.to_string()))?;
    Ok(([(header::CONTENT_TYPE, "image/svg+xml")], svg).into_response())
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CurvesQuery {
    metric: Option<String>,
}

/// One metric against env steps: per configuration, the mean over its children that
/// have logged rows, with a one-sd band.
pub async fn sweep(
    State(s): State<AppState>,
    Tenant(tenant): Tenant,
    Path(id): Path<String>,
    Params(q): Params<CurvesQuery>,
) -> Result<Response, Problem> {
    let metric = q.metric.as_deref().unwrap_or("goal_achievement");
    let sweep = tenant_sweep(&s.store, &tenant, &id).await?;
    let (_, e) = expansion(&sweep)?;
    let children = s.store.sweep_children(&id).await?;
    let rows = rows_of(&s.store, &children).await?;
    let logged = rows.iter().flatten().next();
    if let Some(row) = logged {
        if !rows
            .iter()
            .flatten()
            .any(|r| r.names().any(|n| n == metric))
        {
            let known: Vec<&str> = row.names().collect();
            return Err(bad_query(
                "metric",
                &format!("no child logs it; they log {}", known.join(", ")),
            ));
        }
    }
    let configurations: Vec<charts::Configuration> = e
        .configurations
        .iter()
        .map(|c| {
            let runs = children
                .iter()
                .zip(&rows)
                .filter(|(j, r)| j.configuration == Some(c.index as i64) && !r.is_empty())
                .map(|(_, r)| curve(r, metric))
                .collect();
            (c.label(), runs)
        })
        .collect();
    svg_response(charts::sweep_svg(&sweep.name, metric, &configurations))
}

/// A job's curves: return, goal achievement, g, and sigma with its floor (a policy
/// without sigma leaves that panel out).
pub async fn job(
    State(s): State<AppState>,
    Tenant(tenant): Tenant,
    Path(id): Path<String>,
) -> Result<Response, Problem> {
    let job = tenant_job(&s.store, &tenant, &id).await?;
    let rows = s.store.metrics(&id, -1, MAX_ROWS).await?;
    let line = |label: &str, name: &str| charts::Series {
        label: label.into(),
        points: curve(&rows, name)
            .into_iter()
            .filter(|p| p.1.is_finite())
            .map(|(x, y)| (x, y, 0.0))
            .collect(),
    };
    let mut panels = vec![
        charts::Panel {
            y_label: "episode return".into(),
            series: vec![line("episode return", "episode_return")],
        },
        charts::Panel {
            y_label: "goal achievement".into(),
            series: vec![line("goal achievement", "goal_achievement")],
        },
        charts::Panel {
            y_label: "g".into(),
            series: vec![line("g", "g")],
        },
    ];
    if column(&rows, "sigma_mean").is_some() {
        panels.push(charts::Panel {
            y_label: "sigma".into(),
            series: vec![
                line("mean sigma", "sigma_mean"),
                line("floor sigma_LB", "sigma_lb"),
            ],
        });
    }
    svg_response(charts::svg(&format!("{} ({})", job.task, job.id), &panels))
}
