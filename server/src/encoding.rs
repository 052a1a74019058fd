//! Request bodies are read as sent: a `Content-Encoding` other than `identity` is a 415
//! before any of the body is read. Nothing here decompresses, so a compression bomb
//! (a small gzip body that inflates to gigabytes) is refused at the cost of its headers,
//! and the body limits hold for what is stored.

use axum::extract::Request;
use axum::http::{header, StatusCode};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};

use crate::Problem;

pub async fn refuse_encoded_bodies(req: Request, next: Next) -> Response {
    let encodings = req.headers().get_all(header::CONTENT_ENCODING);
    let encoded = encodings.iter().any(|v| {
        v.to_str().map_or(true, |v| {
            v.split(',')
                .any(|e| !e.trim().is_empty() && !e.trim().eq_ignore_ascii_case("identity"))
        })
    });
    if encoded {
        return Problem::new(
            StatusCode::UNSUPPORTED_MEDIA_TYPE,
            "unsupported-content-encoding",
            "The body's encoding is not accepted",
            "request bodies are read as sent: send them without Content-Encoding",
        )
        .into_response();
    }
    next.run(req).await
}
