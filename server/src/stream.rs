//! `GET /v1/jobs/{id}/events/stream`: server-sent events of a job's state changes (with
//! their event number as the SSE id, so `Last-Event-ID` resumes after it) and of its
//! progress, ending with a `done` event once the job has finished, or with an
//! `unauthorized` event once its key is revoked or expires.

use std::convert::Infallible;
use std::time::{Duration, Instant};

use axum::extract::{Path, State};
use axum::http::HeaderMap;
use axum::response::sse::{Event, KeepAlive, Sse};
use futures_util::stream::{self, Stream};
use jobs::store::{JobProgress, Store, Subscription};

use crate::auth::Tenant;
use crate::{AppState, Problem};

/// How often the stream looks for news in the store; on PostgreSQL the job's notifications
/// end the wait early (see `Subscription::wait`).
const POLL: Duration = Duration::from_millis(250);

/// How often an open stream asks again whether its key is still valid: a revoked or
/// expired key's stream ends within this (plus a poll), on every server of the store.
const KEY_RECHECK: Duration = Duration::from_secs(1);

struct Cursor {
    store: Store,
    news: Subscription,
    tenant: String,
    /// The hash of the key the stream was opened with (none on a key-less server), and
    /// when it was last found valid.
    key: Option<(String, Instant)>,
    id: String,
    after: i64,
    progress: Option<JobProgress>,
    pending: Vec<Event>,
    finished: bool,
}

impl Cursor {
    /// Whether the stream's key is still valid, asked of the store once a [`KEY_RECHECK`].
    async fn key_valid(&mut self) -> bool {
        let Some((hash, checked)) = &mut self.key else {
            return true;
        };
        if checked.elapsed() < KEY_RECHECK {
            return true;
        }
        *checked = Instant::now();
        matches!(self.store.tenant_for_key_hash(hash).await, Ok(Some(t)) if t == self.tenant)
    }

    /// Loads the next batch of SSE events; `false` once the stream is over.
    async fn refill(&mut self) -> bool {
        loop {
            if !self.key_valid().await {
                // The response began as a 200: the stream can only say so and end.
                self.pending
                    .push(
                        Event::default().event("unauthorized").data(
                            serde_json::json!({"detail": "the API key was revoked or expired"})
                                .to_string(),
                        ),
                    );
                self.finished = true;
                return true;
            }
            let events = match self.store.events(&self.id, self.after, 100).await {
                Ok(e) => e,
                Err(_) => return false,
            };
            for e in &events {
                self.after = e.seq;
                self.pending.push(
                    Event::default()
                        .id(e.seq.to_string())
                        .event(e.kind.clone())
                        .data(serde_json::json!({"at": e.at, "detail": e.detail}).to_string()),
                );
            }
            let job = match self.store.get_job(&self.tenant, &self.id).await {
                Ok(Some(j)) => j,
                _ => return false,
            };
            if job.progress != self.progress {
                self.progress = job.progress.clone();
                if let Some(p) = &job.progress {
                    self.pending.push(
                        Event::default()
                            .event("progress")
                            .data(serde_json::json!(p).to_string()),
                    );
                }
            }
            // All events up to the final state are out once a poll finds no new ones.
            if job.status.is_final() && events.is_empty() {
                self.pending.push(
                    Event::default()
                        .event("done")
                        .data(serde_json::json!({"status": job.status}).to_string()),
                );
                self.finished = true;
            }
            if !self.pending.is_empty() {
                self.pending.reverse();
                return true;
            }
            self.news.wait(POLL).await;
        }
    }
}

pub async fn job_events_stream(
    State(s): State<AppState>,
    Tenant(tenant): Tenant,
    Path(id): Path<String>,
    headers: HeaderMap,
) -> Result<Sse<impl Stream<Item = Result<Event, Infallible>>>, Problem> {
    crate::job_routes::tenant_job(&s.store, &tenant, &id).await?;
    // A key-less server ignores any key sent, so there is none to check again.
    let key = match s.keys.any(&s.store).await? {
        true => crate::auth::key_hash(&headers).map(|h| (h, Instant::now())),
        false => None,
    };
    let after = headers
        .get("last-event-id")
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.trim().parse::<i64>().ok())
        .unwrap_or(0);
    let cursor = Cursor {
        news: s.store.subscribe_job(&id),
        store: s.store.clone(),
        tenant,
        key,
        id,
        after,
        progress: None,
        pending: Vec::new(),
        finished: false,
    };
    let events = stream::unfold(cursor, |mut c| async move {
        if c.pending.is_empty() && (c.finished || !c.refill().await) {
            return None;
        }
        let e = c.pending.pop()?;
        Some((Ok(e), c))
    });
    Ok(Sse::new(events).keep_alive(KeepAlive::default()))
}
