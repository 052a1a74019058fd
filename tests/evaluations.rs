//! Evaluations over HTTP, in the test process: a job's policy or an uploaded module run by
//! an embedded worker in the sandbox, with per-episode results and recorded episodes; bad
//! requests and hostile modules refused at submission with the field and the reason.

use std::time::{Duration, Instant};

use axum::body::Body;
use axum::http::Request;
use jobs::limits::Limits;
use jobs::store::Status;
use serde_json::{json, Value};

mod app;
mod common;
mod openapi;

use app::{request, small_job, App};
use common::action_bits;
use openapi::Document;

fn sorted_keys(object: &Value) -> Vec<String> {
    let mut keys: Vec<String> = object.as_object().unwrap().keys().cloned().collect();
    keys.sort();
    keys
}

/// A module that imports a function: valid WebAssembly the sandbox must refuse.
const IMPORTS_A_FUNCTION: &[u8] = &[
    0x00, 0x61, 0x73, 0x6d, 0x01, 0x00, 0x00, 0x00, // magic, version
    0x01, 0x04, 0x01, 0x60, 0x00, 0x00, // one type: func [] -> []
    0x02, 0x0b, 0x01, 0x03, b'e', b'n', b'v', 0x03, b's', b'p', b'y', 0x00, 0x00, // env::spy
];

/// `json` as a query-string value.
fn encoded(json: &str) -> String {
    json.bytes()
        .map(|b| match b {
            b'{' | b'}' | b'"' | b':' | b',' => format!("%{b:02X}"),
            _ => (b as char).to_string(),
        })
        .collect()
}

fn upload(path: &str, wasm: &[u8]) -> Request<Body> {
    Request::builder()
        .method("POST")
        .uri(path)
        .header("content-type", "application/wasm")
        .body(Body::from(wasm.to_vec()))
        .unwrap()
}

async fn trained_job(app: &App) -> String {
    let id = app.submit(&small_job(2048)).await;
    app.wait_for(&id, |j| j.status == Status::Succeeded, 120)
        .await;
    id
}

/// Submits an evaluation and polls it until it has finished.
async fn finished(app: &App, reply: app::Reply) -> Value {
    assert_eq!(reply.status, 201, "{}", reply.text());
    let location = reply.header("location").to_string();
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        let e = app.get(&location).await.json();
        if e["status"] == "succeeded" || e["status"] == "failed" {
            return e;
        }
        assert!(Instant::now() < deadline, "still {e}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// Uploads `wasm` to `path` and polls the evaluation until it has finished.
async fn uploaded(app: &App, path: &str, wasm: &[u8]) -> Value {
    finished(app, app.send(upload(path, wasm)).await).await
}

fn field_of(reply: &app::Reply) -> String {
    assert_eq!(reply.status, 422, "{}", reply.text());
    reply.json()["errors"][0]["field"]
        .as_str()
        .unwrap()
        .to_string()
}

#[tokio::test(flavor = "multi_thread")]
async fn a_jobs_policy_is_evaluated_on_a_worker_with_recorded_episodes_that_replay() {
    let app = App::start(1).await;
    let job = trained_job(&app).await;
    // The stored policy's own evaluation, reproduced by asking for its episodes.
    let stored = app.get(&format!("/v1/jobs/{job}/policy")).await.json();
    let same = json!({
        "job_id": job,
        "episodes": stored["evaluation"]["episodes"],
        "seed": stored["evaluation"]["seed"],
    });
    let e = finished(&app, app.post("/v1/evaluations", &same).await).await;
    assert_eq!(e["status"], "succeeded", "{e}");
    assert_eq!(e["task"], "pendulum");
    assert_eq!(e["source"], "final");
    assert_eq!(
        e["result"]["mean_return"],
        stored["evaluation"]["mean_return"]
    );
    assert_eq!(e["recorded"], false);

    let asked = json!({
        "job_id": job, "episodes": 3, "seed": 2, "mode": "stochastic", "record": 2
    });
    let e = finished(&app, app.post("/v1/evaluations", &asked).await).await;
    assert_eq!(e["status"], "succeeded", "{e}");
    let episodes = e["result"]["episodes"].as_array().unwrap();
    assert_eq!(episodes.len(), 3);
    let mean = episodes
        .iter()
        .map(|x| x["return"].as_f64().unwrap())
        .sum::<f64>()
        / 3.0;
    assert!((mean - e["result"]["mean_return"].as_f64().unwrap()).abs() < 1e-9);
    let rec = app
        .get(&format!(
            "/v1/evaluations/{}/recording",
            e["id"].as_str().unwrap()
        ))
        .await;
    assert_eq!(rec.status, 200);
    assert!(rec.content_type().starts_with("application/json"));
    let rec = rec.json();
    assert_eq!(rec["episodes"].as_array().unwrap().len(), 2);
    let scene = app.get("/v1/tasks/pendulum/scene").await.json();
    for (i, ep) in rec["episodes"].as_array().unwrap().iter().enumerate() {
        assert_eq!(ep["result"], episodes[i]);
        let steps = ep["steps"].as_array().unwrap();
        assert_eq!(steps.len() as u64, ep["result"]["length"].as_u64().unwrap());
        assert_eq!(
            steps[0]["poses"].as_array().unwrap().len(),
            scene["bodies"].as_array().unwrap().len()
        );
        // The job's act endpoint, seeded as episode i's sampler, on the recorded
        // observations: the recorded actions, bit for bit.
        let obs: Vec<&Value> = steps.iter().map(|s| &s["observation"]).collect();
        let act = json!({"observations": obs, "mode": "stochastic", "seed": 2 + i});
        let acted = app.post(&format!("/v1/jobs/{job}/act"), &act).await.json();
        let recorded: Vec<&Value> = steps.iter().map(|s| &s["action"]).collect();
        assert_eq!(
            action_bits(&acted["actions"]),
            action_bits(&json!(recorded)),
            "episode {i}"
        );
    }
    let module = app
        .get(&format!(
            "/v1/evaluations/{}/module.wasm",
            e["id"].as_str().unwrap()
        ))
        .await;
    let policy = app.get(&format!("/v1/jobs/{job}/policy.wasm")).await;
    assert_eq!(module.body, policy.body, "the job's final policy");
    let list = app.get("/v1/evaluations?limit=1").await.json();
    assert_eq!(list["evaluations"][0]["id"], e["id"]);
    assert_eq!(list["has_more"], true);

    // openapi.yaml lists exactly the fields the API answers with.
    let doc = Document::committed();
    for (schema, value) in [
        ("Evaluation", &e),
        ("EpisodeResult", &episodes[0]),
        ("Recording", &rec),
        ("RecordedStep", &rec["episodes"][0]["steps"][0]),
        ("Scene", &scene),
    ] {
        assert_eq!(doc.properties(schema), sorted_keys(value), "{schema}");
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn an_uploaded_module_is_evaluated_and_a_refused_one_says_why() {
    let app = App::start(1).await;
    let job = trained_job(&app).await;
    let wasm = app.get(&format!("/v1/jobs/{job}/policy.wasm")).await.body;
    let e = uploaded(&app, "/v1/evaluations?episodes=2&record=1", &wasm).await;
    assert_eq!(e["status"], "succeeded", "{e}");
    assert_eq!(e["source"], "upload");
    assert_eq!(e["task"], "pendulum", "from the module's metadata");
    assert_eq!(e["job_id"], Value::Null);

    // Other reward weights: the energy term costs nothing, so the return rises.
    let params = encoded(r#"{"weights":{"torque":0}}"#);
    let e2 = uploaded(
        &app,
        &format!("/v1/evaluations?episodes=2&task_params={params}"),
        &wasm,
    )
    .await;
    assert_eq!(e2["task_params"]["weights"]["torque"], 0.0, "{e2}");
    assert!(
        e2["result"]["mean_return"].as_f64().unwrap()
            > e["result"]["mean_return"].as_f64().unwrap()
    );

    // Larger than axum's default body limit of 2 MB, within the server's module limit.
    let mut large = b"\0asm\x01\0\0\0".to_vec();
    large.resize(3 << 20, 0);
    for (module, reason) in [
        (IMPORTS_A_FUNCTION, "imports `env::spy`"),
        (
            &b"\0asm\x01\0\0\0junk"[..],
            "not a valid WebAssembly module",
        ),
        (&large[..], "not a valid WebAssembly module"),
    ] {
        let refused = app
            .send(upload("/v1/evaluations?task=pendulum", module))
            .await;
        assert_eq!(field_of(&refused), "module");
        assert!(refused.text().contains(reason), "{}", refused.text());
    }
    let wrong_task = app
        .send(upload("/v1/evaluations?task=cartpole", &wasm))
        .await;
    assert_eq!(field_of(&wrong_task), "task");
    assert!(wrong_task.text().contains("trained on `pendulum`"));
    // A return that overflows fails the evaluation, rather than storing what JSON cannot
    // hold.
    let overflow = encoded(r#"{"weights":{"torque":3e38}}"#);
    let e3 = uploaded(
        &app,
        &format!("/v1/evaluations?episodes=1&task_params={overflow}"),
        &wasm,
    )
    .await;
    assert_eq!(e3["status"], "failed", "{e3}");
    assert_eq!(e3["error"]["code"], "non_finite_result");
    // A recording past the server's step limit, and a seed a browser cannot read exactly.
    let long = encoded(r#"{"episode_length":5000}"#);
    let too_long = app
        .send(upload(
            &format!("/v1/evaluations?episodes=5&record=5&task_params={long}"),
            &wasm,
        ))
        .await;
    assert_eq!(field_of(&too_long), "task_params.episode_length");
    let seed = app
        .send(upload("/v1/evaluations?seed=9007199254740992", &wasm))
        .await;
    assert_eq!(field_of(&seed), "seed");
    let unknown_weight = app
        .send(upload(
            &format!(
                "/v1/evaluations?task_params={}",
                encoded(r#"{"weights":{"nope":1}}"#)
            ),
            &wasm,
        ))
        .await;
    assert!(field_of(&unknown_weight).starts_with("task_params"));
}

#[tokio::test(flavor = "multi_thread")]
async fn bad_requests_name_their_field() {
    let app = App::start(0).await;
    let cases = [
        (json!({"episodes": 2}), "job_id"),
        (json!({"job_id": "x", "episodes": "two"}), "episodes"),
        (json!({"job_id": "x", "frames": 2}), "frames"),
        (json!({"job_id": "x", "mode": "greedy"}), "mode"),
    ];
    for (body, field) in cases {
        let reply = app.post("/v1/evaluations", &body).await;
        assert_eq!(field_of(&reply), field, "{body}");
    }
    assert_eq!(
        app.post("/v1/evaluations", &json!({"job_id": "nope"}))
            .await
            .status,
        404
    );
    // A job not yet trained has no final policy.
    let job = app.submit(&small_job(1024)).await;
    let early = app.post("/v1/evaluations", &json!({"job_id": job})).await;
    assert_eq!(early.status, 409, "{}", early.text());
}

#[tokio::test(flavor = "multi_thread")]
async fn tenants_see_only_their_own_evaluations() {
    let app = App::start(1).await;
    let key_a = app.store.create_key("a").await.unwrap();
    let key_b = app.store.create_key("b").await.unwrap();
    let (a, b) = (format!("Bearer {key_a}"), format!("Bearer {key_b}"));
    let send = |method: &str, path: &str, auth: &str, body: Option<Value>| {
        let body = body.map(|b| b.to_string());
        app.send(request(
            method,
            path,
            &[("authorization", auth)],
            body.as_deref(),
        ))
    };
    let job = send("POST", "/v1/jobs", &a, Some(small_job(1024)))
        .await
        .json();
    let job = job["id"].as_str().unwrap().to_string();
    let deadline = Instant::now() + Duration::from_secs(120);
    while send("GET", &format!("/v1/jobs/{job}"), &a, None)
        .await
        .json()["status"]
        != "succeeded"
    {
        assert!(Instant::now() < deadline, "the job did not train");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let asked = json!({"job_id": job, "episodes": 1, "record": 1});
    let theirs = send("POST", "/v1/evaluations", &b, Some(asked.clone())).await;
    assert_eq!(
        theirs.status,
        404,
        "another tenant's job: {}",
        theirs.text()
    );
    let made = send("POST", "/v1/evaluations", &a, Some(asked)).await;
    assert_eq!(made.status, 201, "{}", made.text());
    let id = made.json()["id"].as_str().unwrap().to_string();
    for path in [
        format!("/v1/evaluations/{id}"),
        format!("/v1/evaluations/{id}/recording"),
        format!("/v1/evaluations/{id}/module.wasm"),
    ] {
        assert_eq!(send("GET", &path, &b, None).await.status, 404, "{path}");
    }
    let list = send("GET", "/v1/evaluations", &b, None).await.json();
    assert_eq!(list["evaluations"], json!([]));
    let list = send("GET", "/v1/evaluations", &a, None).await.json();
    assert_eq!(list["evaluations"][0]["id"], id.as_str());
}

#[tokio::test(flavor = "multi_thread")]
async fn an_evaluation_past_its_wall_time_fails_with_the_reason() {
    let limits = Limits {
        evaluation_wall_seconds: 0,
        max_module_bytes: 1000,
        ..Limits::default()
    };
    let app = App::start_with(1, limits).await;
    let one = jobs::quota::Overrides {
        evaluations: Some(1),
        ..Default::default()
    };
    let deployment = jobs::store::QuotaScope::Deployment;
    app.store.set_quotas(deployment, &one).await.unwrap();
    let job = trained_job(&app).await;
    let e = finished(
        &app,
        app.post("/v1/evaluations", &json!({"job_id": job})).await,
    )
    .await;
    assert_eq!(e["status"], "failed");
    assert_eq!(e["error"]["code"], "wall_time_limit");
    assert_eq!(e["result"], Value::Null);
    let too_big = app
        .send(upload("/v1/evaluations?task=pendulum", &[0; 1001]))
        .await;
    assert_eq!(too_big.status, 413, "{}", too_big.text());
    // One at a time: a second while the first waits is told to retry.
    // Once they have stopped, none is left to take the next evaluation.
    app.stop_workers().await;
    let asked = json!({"job_id": job, "source": "checkpoint"});
    let stored = || async { app.get("/v1/usage").await.json()["usage"]["stored_bytes"].clone() };
    let before = stored().await.as_i64().unwrap();
    let first = app.post("/v1/evaluations", &asked).await;
    assert_eq!(first.status, 201, "{}", first.text());
    assert_eq!(first.json()["source"], "checkpoint");
    let module = app
        .get(&format!(
            "/v1/evaluations/{}/module.wasm",
            first.json()["id"].as_str().unwrap()
        ))
        .await;
    let after = stored().await.as_i64().unwrap();
    assert_eq!(
        after - before,
        module.body.len() as i64,
        "its copy of the module"
    );
    let second = app.post("/v1/evaluations", &asked).await;
    assert_eq!(second.status, 429, "{}", second.text());
    assert_eq!(second.header("retry-after"), "5");
    assert_eq!(second.json()["quota"], "evaluations");
}

#[tokio::test(flavor = "multi_thread")]
async fn every_task_has_a_scene() {
    let app = App::start(0).await;
    let tasks = app.get("/v1/tasks").await.json();
    for t in tasks["tasks"].as_array().unwrap() {
        let name = t["name"].as_str().unwrap();
        let scene = app.get(&format!("/v1/tasks/{name}/scene")).await;
        assert_eq!(scene.status, 200, "{name}");
        let scene = scene.json();
        assert_eq!(scene["task"], name);
        assert!(scene["bodies"]
            .as_array()
            .unwrap()
            .iter()
            .any(|b| !b["parts"].as_array().unwrap().is_empty()));
    }
    assert_eq!(app.get("/v1/tasks/nope/scene").await.status, 404);
}
