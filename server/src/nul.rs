//! The NUL character, refused at the edge. PostgreSQL's text cannot hold it (SQLite's
//! can), so a NUL that reached the store would be a 503 on one backend and a 404 on the
//! other; here it gets the same answer on both. In the path it names nothing (404); in
//! the query string it is a 422 naming the parameter. JSON bodies reach the store as JSON
//! text, where serde_json writes a NUL as `\u0000`; the one body field stored as plain
//! text, a sweep's name, is refused by the sweep's validation.

use axum::extract::Request;
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use engine::spec::Problem as FieldProblem;

use crate::Problem;

pub async fn refuse_nul(req: Request, next: Next) -> Response {
    let uri = req.uri();
    if uri.path().contains("%00") {
        return Problem::not_found("such resource").into_response();
    }
    if let Some(query) = uri.query().filter(|q| q.contains("%00")) {
        let pairs: Vec<(String, String)> = serde_urlencoded::from_str(query).unwrap_or_default();
        let fields: Vec<FieldProblem> = pairs
            .into_iter()
            .filter(|(name, value)| name.contains('\0') || value.contains('\0'))
            .map(|(name, _)| FieldProblem {
                field: name.replace('\0', "\\u0000"),
                message: "must not contain the NUL character".into(),
            })
            .collect();
        if !fields.is_empty() {
            return Problem::fields(fields).into_response();
        }
    }
    next.run(req).await
}
