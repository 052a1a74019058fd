//! Bearer API keys. Each key belongs to a tenant; every job is the tenant's alone. With no
//! keys in the database the server has one open tenant (it only starts like that on a
//! loopback address).

use std::sync::atomic::{AtomicBool, AtomicI64, Ordering};
use std::sync::Arc;

use axum::extract::FromRequestParts;
use axum::http::header::AUTHORIZATION;
use axum::http::request::Parts;
use axum::http::{HeaderMap, StatusCode};

use jobs::store::{now_ms, sha256_hex, Store, StoreError};

use crate::{AppState, Problem};

/// The tenant of a key-less server.
pub const OPEN_TENANT: &str = "default";

/// Whether any API key exists, without a query on most requests. Keys are never deleted,
/// so once one is seen the answer is kept for good; "none yet" is asked again at most
/// once a second, so a key made with `gage keys create` while the server runs takes
/// effect within a second.
#[derive(Clone, Default)]
pub struct KeyCheck(Arc<(AtomicBool, AtomicI64)>);

impl KeyCheck {
    const RECHECK_MS: i64 = 1000;

    pub(crate) async fn any(&self, store: &Store) -> Result<bool, StoreError> {
        let (seen, checked_at) = &*self.0;
        if seen.load(Ordering::Relaxed) {
            return Ok(true);
        }
        let now = now_ms();
        if now - checked_at.load(Ordering::Relaxed) < Self::RECHECK_MS {
            return Ok(false);
        }
        let any = store.has_keys().await?;
        seen.store(any, Ordering::Relaxed);
        checked_at.store(now, Ordering::Relaxed);
        Ok(any)
    }
}

/// The authenticated tenant of a request.
pub struct Tenant(pub String);

fn unauthorized(detail: &str) -> Problem {
    Problem::new(
        StatusCode::UNAUTHORIZED,
        "unauthorized",
        "Unauthorized",
        detail,
    )
}

/// The bearer key of a request, if it sends one.
fn bearer(headers: &HeaderMap) -> Option<&str> {
    headers
        .get(AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.strip_prefix("Bearer "))
        .map(str::trim)
}

/// The hash of the request's key, as the store keeps keys: what a long-lived response
/// (the event stream) checks again while it runs.
pub fn key_hash(headers: &HeaderMap) -> Option<String> {
    bearer(headers).map(|k| sha256_hex(k.as_bytes()))
}

impl FromRequestParts<AppState> for Tenant {
    type Rejection = Problem;

    async fn from_request_parts(parts: &mut Parts, state: &AppState) -> Result<Self, Problem> {
        if !state.keys.any(&state.store).await? {
            state.rate.admit(OPEN_TENANT)?;
            return Ok(Tenant(OPEN_TENANT.to_string()));
        }
        let hash = key_hash(&parts.headers)
            .ok_or_else(|| unauthorized("send an API key as `Authorization: Bearer <key>`"))?;
        match state.store.tenant_for_key_hash(&hash).await? {
            Some(tenant) => {
                // Buckets by the key's hash, as the store knows it: the key itself is
                // kept nowhere.
                state.rate.admit(&hash)?;
                Ok(Tenant(tenant))
            }
            None => Err(unauthorized("unknown, revoked or expired API key")),
        }
    }
}
