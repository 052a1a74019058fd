//! Errors as `application/problem+json` (RFC 9457) with a stable `type`.

use axum::http::{header, StatusCode};
use axum::response::{IntoResponse, Response};
use engine::spec::Problem as FieldProblem;
use jobs::quota::Exceeded;
use jobs::store::StoreError;
use serde_json::json;

#[derive(Debug)]
pub struct Problem {
    pub status: StatusCode,
    /// Stable identifier, e.g. `invalid-spec`; the `type` is `/problems/{kind}`.
    pub kind: &'static str,
    pub title: &'static str,
    pub detail: String,
    pub errors: Vec<FieldProblem>,
    /// Seconds for a `Retry-After` header.
    pub retry_after: Option<u64>,
    /// The tenant's quota that refused the request, shown in the body (boxed: most
    /// problems have none, and every handler's `Result` carries the size).
    pub quota: Option<Box<Exceeded>>,
}

impl Problem {
    pub fn new(
        status: StatusCode,
        kind: &'static str,
        title: &'static str,
        detail: impl Into<String>,
    ) -> Self {
        Self {
            status,
            kind,
            title,
            detail: detail.into(),
            errors: Vec::new(),
            retry_after: None,
            quota: None,
        }
    }

    pub fn retry_after(self, seconds: u64) -> Self {
        Self {
            retry_after: Some(seconds),
            ..self
        }
    }

    pub fn not_found(what: &str) -> Self {
        Self::new(
            StatusCode::NOT_FOUND,
            "not-found",
            "Not found",
            format!("no {what}"),
        )
    }

    /// A failure of the server's own making; the detail is logged and shown.
    pub fn internal(detail: impl Into<String>) -> Self {
        let detail = detail.into();
        tracing::error!(%detail, "internal error");
        Self::new(
            StatusCode::INTERNAL_SERVER_ERROR,
            "internal",
            "The server failed",
            detail,
        )
    }

    pub fn invalid(detail: impl Into<String>, errors: Vec<FieldProblem>) -> Self {
        Self {
            errors,
            ..Self::new(
                StatusCode::UNPROCESSABLE_ENTITY,
                "invalid-request",
                "The request is invalid",
                detail,
            )
        }
    }
}

/// A job spec or sweep file that does not parse or validate: a 422 listing every field.
impl Problem {
    /// A 422 for several bad fields, its detail `field: message; ...`.
    pub fn fields(problems: Vec<FieldProblem>) -> Self {
        let detail = problems
            .iter()
            .map(|p| format!("{}: {}", p.field, p.message))
            .collect::<Vec<_>>()
            .join("; ");
        Problem::invalid(detail, problems)
    }
}

impl From<engine::spec::SpecError> for Problem {
    fn from(e: engine::spec::SpecError) -> Self {
        Problem::fields(e.problems)
    }
}

/// Seconds a client is told to wait when the database is out of reach or busy.
const STORE_RETRY_SECONDS: u64 = 1;

/// A store failure that may pass (the database out of reach or busy) is a 503 with
/// `Retry-After`; any other would fail the same way again, so it is a 500 that says what
/// failed, without the database's own words (they may quote the statement).
impl From<StoreError> for Problem {
    fn from(e: StoreError) -> Self {
        if e.is_transient() {
            tracing::warn!(error = %e, "store unavailable");
            return Problem::new(
                StatusCode::SERVICE_UNAVAILABLE,
                "store-unavailable",
                "The job store is unavailable",
                "the database could not complete the request; retry later",
            )
            .retry_after(STORE_RETRY_SECONDS);
        }
        match e {
            StoreError::Db(_) | StoreError::Url(_) | StoreError::Migrate(_) => {
                tracing::error!(error = %e, "store failure");
                Problem::new(
                    StatusCode::INTERNAL_SERVER_ERROR,
                    "internal",
                    "The server failed",
                    "the database refused the request",
                )
            }
            e => Problem::internal(e.to_string()),
        }
    }
}

/// A quota that frees itself as work finishes is a 429 with `Retry-After`; one that only
/// deleting frees (models, stored bytes) a 403. The body names the quota, its limit, the
/// tenant's usage and what the request would have added.
impl From<Exceeded> for Problem {
    fn from(e: Exceeded) -> Self {
        let retry_after = e.quota.retry_after_seconds();
        let (status, next) = match retry_after {
            Some(_) => (
                StatusCode::TOO_MANY_REQUESTS,
                "retry when some have finished",
            ),
            None => (
                StatusCode::FORBIDDEN,
                "delete something first, or ask for a larger quota",
            ),
        };
        Self {
            retry_after,
            quota: Some(Box::new(e)),
            ..Self::new(
                status,
                "quota-exceeded",
                "A quota is exceeded",
                format!("{e}; {next}"),
            )
        }
    }
}

impl IntoResponse for Problem {
    fn into_response(self) -> Response {
        let mut body = json!({
            "type": format!("/problems/{}", self.kind),
            "title": self.title,
            "status": self.status.as_u16(),
            "detail": self.detail,
        });
        if !self.errors.is_empty() {
            body["errors"] = json!(self.errors);
        }
        if let Some(e) = self.quota {
            body["quota"] = json!(e.quota.name());
            body["limit"] = json!(e.limit);
            body["usage"] = json!(e.usage);
            body["requested"] = json!(e.adding);
        }
        let mut resp = (
            self.status,
            [(header::CONTENT_TYPE, "application/problem+json")],
            body.to_string(),
        )
            .into_response();
        if let Some(seconds) = self.retry_after {
            resp.headers_mut()
                .insert(header::RETRY_AFTER, header::HeaderValue::from(seconds));
        }
        resp
    }
}

/// Error responses made by layers (body limit, timeout) carry no problem document; give
/// them one, so that every error a client sees has the same shape.
pub async fn bare_errors_as_problems(resp: Response) -> Response {
    let status = resp.status();
    let is_problem = resp
        .headers()
        .get(header::CONTENT_TYPE)
        .is_some_and(|v| v.as_bytes().starts_with(b"application/problem+json"));
    if !(status.is_client_error() || status.is_server_error()) || is_problem {
        return resp;
    }
    let (kind, title, detail) = match status {
        StatusCode::PAYLOAD_TOO_LARGE => (
            "payload-too-large",
            "The request body is too large",
            "request bodies are limited to 1 MiB",
        ),
        StatusCode::REQUEST_TIMEOUT => (
            "request-timeout",
            "The request took too long",
            "the request did not complete within this server's time limit \
             (request_timeout_seconds in GET /v1/limits)",
        ),
        StatusCode::METHOD_NOT_ALLOWED => (
            "method-not-allowed",
            "Method not allowed",
            "this route does not take that method",
        ),
        _ => ("http-error", "The request failed", "see the status code"),
    };
    Problem::new(status, kind, title, detail).into_response()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_a_store_failure_that_may_pass_is_a_retry_later() {
        let lost = Problem::from(StoreError::Db(sqlx::Error::PoolTimedOut));
        assert_eq!(lost.status, StatusCode::SERVICE_UNAVAILABLE);
        assert_eq!(lost.retry_after, Some(STORE_RETRY_SECONDS));
        let corrupt = Problem::from(StoreError::BadModel("mesh.stl is gone".into()));
        assert_eq!(corrupt.status, StatusCode::INTERNAL_SERVER_ERROR);
        assert!(
            corrupt.detail.contains("mesh.stl is gone"),
            "{}",
            corrupt.detail
        );
        assert_eq!(corrupt.retry_after, None);
        let refused = Problem::from(StoreError::Db(sqlx::Error::RowNotFound));
        assert_eq!(refused.status, StatusCode::INTERNAL_SERVER_ERROR);
        assert_eq!(refused.detail, "the database refused the request");
    }
}
