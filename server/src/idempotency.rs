//! `Idempotency-Key`: a creation retried with the same key and body returns what the first
//! made; with another body it is a 422; while the first is in progress, a 409.

use axum::http::{HeaderMap, StatusCode};
use jobs::store::Reservation;

use crate::{bad_query, AppState, Problem};

/// What an `Idempotency-Key` lets a creation do.
pub(crate) enum Idempotent {
    /// Go ahead (with the key reserved, if there is one).
    Create(Option<String>),
    /// The same request already created this resource.
    Replay(String),
}

/// Reserves the request's `Idempotency-Key` for `request_hash`.
pub(crate) async fn reserve_key(
    s: &AppState,
    tenant: &str,
    headers: &HeaderMap,
    request_hash: &str,
) -> Result<Idempotent, Problem> {
    let Some(key) = idempotency_key(headers)? else {
        return Ok(Idempotent::Create(None));
    };
    match s
        .store
        .reserve_idempotency(tenant, &key, request_hash)
        .await?
    {
        Reservation::New => Ok(Idempotent::Create(Some(key))),
        Reservation::InFlight => Err(Problem::new(
            StatusCode::CONFLICT,
            "idempotency-in-flight",
            "The same request is in progress",
            "a request with this Idempotency-Key is being handled; retry shortly",
        )),
        Reservation::OtherRequest => Err(bad_query(
            "Idempotency-Key",
            "already used with a different request",
        )),
        Reservation::Done(id) => Ok(Idempotent::Replay(id)),
    }
}

/// Frees the reserved key of a creation that failed, then passes its error on.
pub(crate) async fn abandon_on_error<T>(
    s: &AppState,
    tenant: &str,
    key: Option<&str>,
    r: Result<T, jobs::store::StoreError>,
) -> Result<T, Problem> {
    if r.is_err() {
        if let Some(key) = key {
            // Free the key so that the client's retry is not refused as in flight.
            let _ = s.store.abandon_idempotency(tenant, key).await;
        }
    }
    Ok(r?)
}

pub(crate) fn idempotency_key(headers: &HeaderMap) -> Result<Option<String>, Problem> {
    let Some(v) = headers.get("idempotency-key") else {
        return Ok(None);
    };
    match v.to_str() {
        Ok(k) if !k.is_empty() && k.len() <= 255 => Ok(Some(k.to_string())),
        _ => Err(bad_query(
            "Idempotency-Key",
            "must be 1 to 255 visible ASCII characters",
        )),
    }
}
