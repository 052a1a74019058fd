//! Bearer API keys. Each key belongs to a tenant; every job is the tenant's alone. With no
//! keys in the database the server has one open tenant (it only starts like that on a
//! loopback address).

use axum::extract::FromRequestParts;
use axum::http::header::AUTHORIZATION;
use axum::http::request::Parts;
use axum::http::StatusCode;

use crate::{AppState, Problem};

/// The tenant of a key-less server.
pub const OPEN_TENANT: &str = "default";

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

impl FromRequestParts<AppState> for Tenant {
    type Rejection = Problem;

    async fn from_request_parts(parts: &mut Parts, state: &AppState) -> Result<Self, Problem> {
        if !state.store.has_keys().await? {
            return Ok(Tenant(OPEN_TENANT.to_string()));
        }
        let key = parts
            .headers
            .get(AUTHORIZATION)
            .and_then(|v| v.to_str().ok())
            .and_then(|v| v.strip_prefix("Bearer "))
            .ok_or_else(|| unauthorized("send an API key as `Authorization: Bearer <key>`"))?;
        match state.store.tenant_for_key(key.trim()).await? {
            Some(tenant) => Ok(Tenant(tenant)),
            None => Err(unauthorized("unknown API key")),
        }
    }
}
