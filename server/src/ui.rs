//! The web UI at `/`: a page and its scripts, built into the binary (no files or build
//! step at run time). The scripts are plain ES modules; three.js comes as one bundle made
//! from npm at pinned versions by `scripts/vendor-three.sh` and committed.

use axum::extract::Path;
use axum::http::header;
use axum::response::{IntoResponse, Response};

use crate::Problem;

/// Every asset under `/ui/`, with its content type.
const ASSETS: &[(&str, &str, &[u8])] = &[
    ("app.js", "text/javascript", include_bytes!("../ui/app.js")),
    (
        "chart.js",
        "text/javascript",
        include_bytes!("../ui/chart.js"),
    ),
    (
        "form.js",
        "text/javascript",
        include_bytes!("../ui/form.js"),
    ),
    (
        "html.js",
        "text/javascript",
        include_bytes!("../ui/html.js"),
    ),
    (
        "replay.js",
        "text/javascript",
        include_bytes!("../ui/replay.js"),
    ),
    (
        "three.bundle.js",
        "text/javascript",
        include_bytes!("../ui/three.bundle.js"),
    ),
    ("style.css", "text/css", include_bytes!("../ui/style.css")),
];

fn served(content_type: &'static str, body: &'static [u8]) -> Response {
    (
        [
            (header::CONTENT_TYPE, content_type),
            // A new binary may serve new scripts under the same names: revalidate.
            (header::CACHE_CONTROL, "no-cache"),
        ],
        body,
    )
        .into_response()
}

/// `GET /`
pub async fn index() -> Response {
    served(
        "text/html; charset=utf-8",
        include_bytes!("../ui/index.html"),
    )
}

/// `GET /ui/{file}`
pub async fn asset(Path(file): Path<String>) -> Result<Response, Problem> {
    ASSETS
        .iter()
        .find(|(name, ..)| *name == file)
        .map(|(_, content_type, body)| served(content_type, body))
        .ok_or_else(|| Problem::not_found("such file"))
}
