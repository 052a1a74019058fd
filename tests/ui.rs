//! The web UI in a real browser: the service on a loopback port with an API key, one job
//! trained, one training and a sweep, and tests/browser/ui.mjs driving Debian's Chromium through
//! it (playwright-core, installed by scripts/test). Screenshots land in target/ui/.

use std::process::Command;
use std::time::{Duration, Instant};

use serde_json::{json, Value};

mod app;
mod common;

use app::{request, small_job, App};
use common::require;

/// A module that imports a function: the sandbox refuses it.
const HOSTILE: &[u8] = &[
    0x00, 0x61, 0x73, 0x6d, 0x01, 0x00, 0x00, 0x00, 0x01, 0x04, 0x01, 0x60, 0x00, 0x00, 0x02, 0x0b,
    0x01, 0x03, b'e', b'n', b'v', 0x03, b's', b'p', b'y', 0x00, 0x00,
];

#[tokio::test(flavor = "multi_thread")]
async fn the_web_ui_shows_jobs_live_curves_replays_and_refusals_in_chromium() {
    require("node");
    require("chromium");
    let browser = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/browser");
    assert!(
        std::path::Path::new(browser)
            .join("node_modules/playwright-core")
            .exists(),
        "playwright-core is missing: scripts/test installs it (npm ci in tests/browser)"
    );
    // One worker for the job that trains on, one for the evaluation.
    let app = App::start(2).await;
    let key = app.store.create_key("ui").await.unwrap();
    let auth = format!("Bearer {key}");
    let submit = |path: &'static str, spec: Value| {
        let body = spec.to_string();
        let auth = auth.clone();
        let app = &app;
        async move {
            let r = app
                .send(request(
                    "POST",
                    path,
                    &[("authorization", &auth)],
                    Some(&body),
                ))
                .await;
            assert_eq!(r.status, 201, "{}", r.text());
            r.json()["id"].as_str().unwrap().to_string()
        }
    };
    let succeeded = |id: String| {
        let (app, auth) = (&app, auth.clone());
        async move {
            let deadline = Instant::now() + Duration::from_secs(120);
            loop {
                let path = format!("/v1/jobs/{id}");
                let job = app
                    .send(request("GET", &path, &[("authorization", &auth)], None))
                    .await
                    .json();
                if job["status"] == "succeeded" {
                    break;
                }
                assert!(Instant::now() < deadline, "the job did not train: {job}");
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
        }
    };
    let trained = submit("/v1/jobs", small_job(2048)).await;
    succeeded(trained.clone()).await;
    // A template over an uploaded model (a sled with a mesh pole), trained, so that the
    // replay draws a model's bodies.
    let model = app
        .send(app::upload_model(&app::sled_parts(), Some(&auth)))
        .await;
    assert_eq!(model.status, 201, "{}", model.text());
    let on_model = json!({
        "task": "forward", "model": {"id": model.json()["id"]},
        "task_params": {"episode_length": 60}, "total_steps": 1024, "seed": 2, "num_envs": 4,
        "ppo": {"num_steps_per_env": 128, "actor_hidden": [16, 16], "critic_hidden": [16, 16]}
    });
    let on_model = submit("/v1/jobs", on_model).await;
    succeeded(on_model.clone()).await;
    let mut long = small_job(2_000_000);
    long["seed"] = json!(5);
    let running = submit("/v1/jobs", long).await;
    let grid = json!({"name": "ui", "base": small_job(4096), "grid": {"ppo.lam": [0.9, 0.95]},
                      "seeds": 1});
    let sweep = submit("/v1/sweeps", grid).await;
    let base = app.listen().await;
    let shots = concat!(env!("CARGO_MANIFEST_DIR"), "/target/ui");
    let hostile = app.dir().join("hostile.wasm");
    std::fs::write(&hostile, HOSTILE).unwrap();
    let script = format!("{browser}/ui.mjs");
    let args = [
        script.as_str(),
        &base,
        &key,
        &trained,
        &running,
        &sweep,
        hostile.to_str().unwrap(),
        shots,
        &on_model,
    ]
    .map(String::from);
    let out = tokio::task::spawn_blocking(move || Command::new("node").args(args).output())
        .await
        .unwrap()
        .expect("node runs");
    assert!(
        out.status.success(),
        "the browser test failed (screenshots in {shots}):\n{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}
