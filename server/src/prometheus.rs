//! `GET /metrics` in Prometheus's text format: requests by route and status, jobs by
//! state, queue wait, and worker heartbeats (lease time left). Written by hand: it is a
//! few counters and gauges, and a metrics crate would add a registry for no gain.

use std::collections::BTreeMap;
use std::fmt::Write;
use std::sync::{Arc, Mutex};

use axum::extract::{MatchedPath, Request, State};
use axum::http::header;
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};

use crate::{AppState, Problem};

/// Request counts by (route template, status code).
#[derive(Clone, Default)]
pub struct RequestCounts(Arc<Mutex<BTreeMap<(String, u16), u64>>>);

pub async fn count_requests(State(s): State<AppState>, req: Request, next: Next) -> Response {
    let route = req
        .extensions()
        .get::<MatchedPath>()
        .map_or("unmatched".to_string(), |p| p.as_str().to_string());
    let resp = next.run(req).await;
    let mut counts = s.requests.0.lock().unwrap_or_else(|p| p.into_inner());
    *counts.entry((route, resp.status().as_u16())).or_default() += 1;
    resp
}

pub async fn render(State(s): State<AppState>) -> Result<Response, Problem> {
    let q = s.store.queue_stats().await?;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "# HELP gage_http_requests_total HTTP requests by route and status."
    );
    let _ = writeln!(out, "# TYPE gage_http_requests_total counter");
    for ((route, status), n) in s
        .requests
        .0
        .lock()
        .unwrap_or_else(|p| p.into_inner())
        .iter()
    {
        let _ = writeln!(
            out,
            "gage_http_requests_total{{route=\"{route}\",status=\"{status}\"}} {n}"
        );
    }
    let _ = writeln!(out, "# HELP gage_jobs Jobs by state.");
    let _ = writeln!(out, "# TYPE gage_jobs gauge");
    for status in [
        "queued",
        "running",
        "cancelling",
        "succeeded",
        "failed",
        "cancelled",
    ] {
        let n = q
            .by_status
            .iter()
            .find(|(s, _)| s == status)
            .map_or(0, |(_, n)| *n);
        let _ = writeln!(out, "gage_jobs{{status=\"{status}\"}} {n}");
    }
    let _ = writeln!(
        out,
        "# HELP gage_queue_oldest_wait_seconds Age of the oldest queued job."
    );
    let _ = writeln!(out, "# TYPE gage_queue_oldest_wait_seconds gauge");
    let _ = writeln!(
        out,
        "gage_queue_oldest_wait_seconds {}",
        q.oldest_queued_seconds
    );
    let _ = writeln!(
        out,
        "# HELP gage_queue_wait_seconds Submission to first claim, over started jobs."
    );
    let _ = writeln!(out, "# TYPE gage_queue_wait_seconds summary");
    let _ = writeln!(
        out,
        "gage_queue_wait_seconds_sum {}",
        q.queue_wait_seconds_sum
    );
    let _ = writeln!(out, "gage_queue_wait_seconds_count {}", q.started_jobs);
    let _ = writeln!(
        out,
        "# HELP gage_worker_lease_min_remaining_seconds Least lease time left on a running job (negative: a worker stopped heartbeating)."
    );
    let _ = writeln!(out, "# TYPE gage_worker_lease_min_remaining_seconds gauge");
    if let Some(v) = q.min_lease_remaining_seconds {
        let _ = writeln!(out, "gage_worker_lease_min_remaining_seconds {v}");
    }
    Ok(([(header::CONTENT_TYPE, "text/plain; version=0.0.4")], out).into_response())
}
