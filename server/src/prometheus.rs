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

use jobs::store::Status;

use crate::{AppState, Problem};

/// Request counts by route template, then status code. Nested so that counting a request
/// on a route seen before allocates nothing.
#[derive(Clone, Default)]
pub struct RequestCounts(Arc<Mutex<BTreeMap<String, BTreeMap<u16, u64>>>>);

pub async fn count_requests(State(s): State<AppState>, req: Request, next: Next) -> Response {
    let route = req.extensions().get::<MatchedPath>().cloned();
    let resp = next.run(req).await;
    let route = route.as_ref().map_or("unmatched", |p| p.as_str());
    let mut counts = s.requests.0.lock().unwrap_or_else(|p| p.into_inner());
    let status = resp.status().as_u16();
    match counts.get_mut(route) {
        Some(by_status) => *by_status.entry(status).or_default() += 1,
        None => {
            counts.insert(route.to_string(), BTreeMap::from([(status, 1)]));
        }
    }
    resp
}

/// One metric family: its HELP and TYPE lines, then `name{labels} value` per sample.
fn family(out: &mut String, name: &str, kind: &str, help: &str, samples: &[(String, f64)]) {
    let _ = writeln!(out, "# HELP {name} {help}");
    let _ = writeln!(out, "# TYPE {name} {kind}");
    for (suffix, value) in samples {
        let _ = writeln!(out, "{name}{suffix} {value}");
    }
}

pub async fn render(State(s): State<AppState>) -> Result<Response, Problem> {
    let q = s.store.queue_stats().await?;
    let requests: Vec<(String, f64)> = s
        .requests
        .0
        .lock()
        .unwrap_or_else(|p| p.into_inner())
        .iter()
        .flat_map(|(route, by_status)| {
            by_status.iter().map(move |(status, n)| {
                (
                    format!("{{route=\"{route}\",status=\"{status}\"}}"),
                    *n as f64,
                )
            })
        })
        .collect();
    let jobs: Vec<(String, f64)> = Status::ALL
        .iter()
        .map(|st| {
            let n = q
                .by_status
                .iter()
                .find(|(name, _)| name == st.as_str())
                .map_or(0, |(_, n)| *n);
            (format!("{{status=\"{}\"}}", st.as_str()), n as f64)
        })
        .collect();
    let mut out = String::new();
    family(
        &mut out,
        "gage_http_requests_total",
        "counter",
        "HTTP requests by route and status.",
        &requests,
    );
    family(&mut out, "gage_jobs", "gauge", "Jobs by state.", &jobs);
    family(
        &mut out,
        "gage_queue_oldest_wait_seconds",
        "gauge",
        "Age of the oldest queued job.",
        &[(String::new(), q.oldest_queued_seconds)],
    );
    family(
        &mut out,
        "gage_queue_wait_seconds",
        "summary",
        "Submission to first claim, over started jobs.",
        &[
            ("_sum".into(), q.queue_wait_seconds_sum),
            ("_count".into(), q.started_jobs as f64),
        ],
    );
    let lease: Vec<(String, f64)> = q
        .min_lease_remaining_seconds
        .map(|v| (String::new(), v))
        .into_iter()
        .collect();
    family(
        &mut out,
        "gage_worker_lease_min_remaining_seconds",
        "gauge",
        "Least lease time left on a running job (negative: a worker stopped heartbeating).",
        &lease,
    );
    let rate: Vec<(String, f64)> = s
        .limits
        .rate_limit
        .map(|l| {
            vec![
                ("{bound=\"rate\"}".into(), l.requests_per_second as f64),
                ("{bound=\"burst\"}".into(), l.burst as f64),
            ]
        })
        .unwrap_or_default();
    family(
        &mut out,
        "gage_rate_limit_requests",
        "gauge",
        "Each API key's request allowance: per second (rate) and at once (burst); absent without a limit. Refused requests count as status 429 in gage_http_requests_total.",
        &rate,
    );
    Ok(([(header::CONTENT_TYPE, "text/plain; version=0.0.4")], out).into_response())
}
