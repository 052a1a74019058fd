//! The task catalog under /v1/tasks: the list, one task, and its scene for the replay.

use axum::extract::Path;
use axum::Json;
use engine::tasks;
use serde_json::json;

use crate::Problem;

pub(crate) async fn list_tasks() -> Json<serde_json::Value> {
    let infos: Vec<_> = tasks::names()
        .iter()
        .filter_map(|n| tasks::info(n))
        .collect();
    Json(json!({ "tasks": infos }))
}

pub(crate) async fn task_scene(
    Path(name): Path<String>,
) -> Result<Json<tasks::scene::Scene>, Problem> {
    tasks::scene(&name)
        .map(Json)
        .ok_or_else(|| Problem::not_found("such task"))
}

pub(crate) async fn get_task(Path(name): Path<String>) -> Result<Json<serde_json::Value>, Problem> {
    tasks::info(&name)
        .map(|i| Json(json!(i)))
        .ok_or_else(|| Problem::not_found("such task"))
}
