//! The HTTP API in the test process: requests go to the router, on a temporary SQLite
//! store, without a socket; jobs that must train do so on embedded workers.

use engine::train::{Metrics, MetricsRow};
use jobs::limits::{Limits, RateLimit};
use jobs::store::Status;
use serde::Deserialize;
use serde_json::{json, Value};
use wasm_policy::{Host, HostConfig, Mode};

mod app;
mod common;
mod openapi;

use app::{request, small_job, App};
use common::{action_bits, sse_events, without_wall_clock};
use openapi::Document;

fn succeeded(job: &jobs::store::Job) -> bool {
    job.status == Status::Succeeded
}

/// The `kind` of each event a JSON list of events holds.
fn kinds(events: &Value) -> Vec<&str> {
    events["events"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["kind"].as_str().unwrap())
        .collect()
}

fn sorted_keys(object: &Value) -> Vec<String> {
    let mut keys: Vec<String> = object.as_object().unwrap().keys().cloned().collect();
    keys.sort();
    keys
}

/// The `id` of each job a page of jobs holds.
fn page_ids(page: &Value) -> Vec<&str> {
    page["jobs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|j| j["id"].as_str().unwrap())
        .collect()
}

#[tokio::test(flavor = "multi_thread")]
async fn a_job_runs_to_success_with_complete_metrics_and_events() {
    let app = App::start(1).await;
    let id = app.submit(&small_job(4096)).await;
    app.wait_for(&id, succeeded, 120).await;
    let job = app.get(&format!("/v1/jobs/{id}")).await.json();
    assert_eq!(job["progress"]["env_steps"], 4096);
    let metrics = app.get(&format!("/v1/jobs/{id}/metrics")).await;
    assert_eq!(metrics.status, 200);
    let iterations: Vec<f64> = metrics.json()["metrics"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["iteration"].as_f64().unwrap())
        .collect();
    assert_eq!(iterations, [1.0, 2.0, 3.0, 4.0]);
    let events = app.get(&format!("/v1/jobs/{id}/events")).await.json();
    assert_eq!(kinds(&events), ["queued", "running", "succeeded"]);
    let csv = app.get(&format!("/v1/jobs/{id}/metrics?format=csv")).await;
    assert_eq!(csv.status, 200);
    assert!(csv.content_type().starts_with("text/csv"));
    assert_eq!(csv.text().lines().count(), 5);
    let list = app.get("/v1/jobs?status=succeeded").await.json();
    assert_eq!(list["jobs"][0]["id"], id.as_str());
}

#[tokio::test(flavor = "multi_thread")]
async fn the_job_defaults_are_a_spec_that_submits_as_it_is() {
    let app = App::start(0).await;
    let sac = app
        .get("/v1/jobs/defaults?task=pendulum&algorithm=sac")
        .await;
    assert_eq!(sac.status, 200, "{}", sac.text());
    let spec = sac.json();
    assert_eq!(spec["algorithm"], "sac");
    assert_eq!(spec["task"], "pendulum");
    assert!(spec["sac"]["batch_size"].is_u64(), "{spec}");
    assert!(
        spec.get("ppo").is_none(),
        "the unused section is left out: {spec}"
    );
    let id = app.submit(&spec).await;
    let job = app.get(&format!("/v1/jobs/{id}")).await.json();
    assert_eq!(job["spec"]["sac"], spec["sac"]);

    let ppo = app.get("/v1/jobs/defaults?task=cartpole").await.json();
    assert_eq!(ppo["algorithm"], "ppo");
    assert!(ppo["ppo"]["learning_rate"].is_f64(), "{ppo}");
    app.submit(&ppo).await;

    let unknown = app.get("/v1/jobs/defaults?task=nope").await;
    assert_eq!(unknown.status, 422);
    assert_eq!(unknown.json()["errors"][0]["field"], "task");
    let no_task = app.get("/v1/jobs/defaults").await;
    assert_eq!(no_task.status, 422);
    assert!(no_task.json()["detail"].as_str().unwrap().contains("task"));
}

#[tokio::test(flavor = "multi_thread")]
async fn the_service_and_gage_train_give_the_same_metrics() {
    let app = App::start(1).await;
    let spec = small_job(3072);
    let id = app.submit(&spec).await;
    app.wait_for(&id, succeeded, 120).await;

    let dir = tempfile::tempdir().unwrap();
    let spec_path = dir.path().join("spec.json");
    std::fs::write(&spec_path, spec.to_string()).unwrap();
    let out = dir.path().join("local");
    let args = gage::local::TrainArgs {
        spec: Some(spec_path),
        out: Some(out.clone()),
        resume: None,
        checkpoint_every: 10,
        max_iterations: None,
        quiet: true,
        model: None,
    };
    tokio::task::spawn_blocking(move || gage::local::train(args))
        .await
        .unwrap()
        .unwrap();
    let local = std::fs::read_to_string(out.join("metrics.csv")).unwrap();

    // The served CSV is the local file, cell for cell, but for the wall clock.
    let served = app.get(&format!("/v1/jobs/{id}/metrics?format=csv")).await;
    assert_eq!(
        without_wall_clock(served.text()),
        without_wall_clock(&local)
    );

    // JSON rows name their columns in the file's order, with the same values.
    #[derive(Deserialize)]
    struct Page {
        metrics: Vec<MetricsRow>,
    }
    let page: Page =
        serde_json::from_slice(&app.get(&format!("/v1/jobs/{id}/metrics")).await.body).unwrap();
    let mut lines = local.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let cells: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(page.metrics.len(), cells.len());
    for (row, cells) in page.metrics.iter().zip(&cells) {
        assert_eq!(row.names().collect::<Vec<_>>(), header);
        for (name, cell) in header.iter().zip(cells) {
            if Metrics::WALL_CLOCK.contains(name) {
                continue;
            }
            assert_eq!(row.get(name), cell.parse::<f64>().ok(), "column {name}");
        }
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn a_cancelled_job_ends_cancelled() {
    let app = App::start(1).await;
    let id = app.submit(&small_job(10_000_000)).await;
    app.wait_for(
        &id,
        |j| j.status == Status::Running && j.progress.is_some(),
        60,
    )
    .await;
    assert_eq!(app.cancel(&id).await.status, 202);
    app.wait_for(&id, |j| j.status == Status::Cancelled, 20)
        .await;
    let again = app.cancel(&id).await;
    assert_eq!(again.status, 409, "{}", again.text());
    assert_eq!(again.content_type(), "application/problem+json");
    let events = app.get(&format!("/v1/jobs/{id}/events")).await.json();
    assert_eq!(
        kinds(&events),
        ["queued", "running", "cancel_requested", "cancelled"]
    );
    // A queued job is cancelled at once, and its history says so as a worker's would.
    let idle = App::start(0).await;
    let queued = idle.submit(&small_job(1000)).await;
    let cancelled = idle.cancel(&queued).await;
    assert_eq!(cancelled.status, 202);
    assert_eq!(cancelled.json()["status"], "cancelled");
    assert_eq!(idle.cancel(&queued).await.status, 409);
    let events = idle.get(&format!("/v1/jobs/{queued}/events")).await.json();
    assert_eq!(kinds(&events), ["queued", "cancel_requested", "cancelled"]);
}

/// A NUL character, which PostgreSQL's text cannot hold, gets the same answer on both
/// backends, never a 503: a 404 in a path, a 422 naming the query parameter or the field.
#[tokio::test(flavor = "multi_thread")]
async fn a_nul_character_is_refused_the_same_on_every_backend() {
    let app = App::start(0).await;
    for path in [
        "/v1/jobs/%00",
        "/v1/sweeps/a%00b",
        "/v1/evaluations/%00/recording",
    ] {
        let reply = app.get(path).await;
        assert_eq!(reply.status, 404, "{path}: {}", reply.text());
    }
    let reply = app.get("/v1/jobs?task=pend%00ulum").await;
    assert_eq!(reply.status, 422, "{}", reply.text());
    assert_eq!(reply.json()["errors"][0]["field"], json!("task"));
    let sweep = json!({"name": "a\u{0}b", "base": {"task": "pendulum", "total_steps": 1024},
                       "grid": {}, "seeds": [1]});
    let reply = app.post("/v1/sweeps", &sweep).await;
    assert_eq!(reply.status, 422, "{}", reply.text());
    assert_eq!(reply.json()["errors"][0]["field"], json!("name"));
}

#[tokio::test(flavor = "multi_thread")]
async fn bad_input_gets_a_problem_naming_it_never_a_500() {
    let app = App::start(0).await;
    let cases: Vec<(String, u16, &str)> = vec![
        (json!({"task": "nope", "total_steps": 5}).to_string(), 422, "task"),
        (json!({"task": "pendulum", "total_steps": 5, "colour": 1}).to_string(), 422, "colour"),
        (json!({"task": "pendulum", "total_steps": "five"}).to_string(), 422, "total_steps"),
        (json!({"task": "pendulum", "total_steps": -5}).to_string(), 422, "total_steps"),
        (
            json!({"task": "pendulum", "total_steps": 5, "exploration": {"type": "gage", "sigma0": -1}}).to_string(),
            422,
            "exploration.sigma0",
        ),
        ("{\"task\": ".to_string(), 422, ""),
        (json!({"task": "pendulum", "total_steps": 5, "max_attempts": 0}).to_string(), 422, "max_attempts"),
        // Costly specs are refused before anything is stored, naming what sizes the cost.
        (
            json!({"task": "ant_beam", "total_steps": 1000000, "num_envs": 65536,
                   "ppo": {"actor_hidden": [4096, 4096, 4096, 4096], "critic_hidden": [4096, 4096, 4096, 4096]}})
            .to_string(),
            422,
            "num_envs",
        ),
        (
            json!({"task": "pendulum", "total_steps": 1000, "ppo": {"num_steps_per_env": 100000000}}).to_string(),
            422,
            "ppo.num_steps_per_env",
        ),
    ];
    for (body, want, field) in cases {
        let reply = app
            .send(request("POST", "/v1/jobs", &[], Some(&body)))
            .await;
        let problem = reply.json();
        assert_eq!(reply.status, want, "{body}: {problem}");
        assert_eq!(reply.content_type(), "application/problem+json", "{body}");
        assert!(problem["type"].as_str().unwrap().starts_with("/problems/"));
        if !field.is_empty() {
            let fields: Vec<&str> = problem["errors"]
                .as_array()
                .unwrap_or_else(|| panic!("{problem}"))
                .iter()
                .map(|e| e["field"].as_str().unwrap())
                .collect();
            assert!(fields.contains(&field), "{body}: {fields:?}");
        }
    }
    // A 10 MB body is refused from its Content-Length alone: none is sent here.
    let length = (10 << 20).to_string();
    let headers = [
        ("content-type", "application/json"),
        ("content-length", length.as_str()),
    ];
    let huge = app.send(request("POST", "/v1/jobs", &headers, None)).await;
    assert_eq!(
        (huge.status, huge.content_type()),
        (413, "application/problem+json")
    );
    let missing = app.get("/v1/jobs/no-such-job").await;
    assert_eq!(
        (missing.status, missing.content_type()),
        (404, "application/problem+json")
    );
    let tampered = app.get("/v1/jobs?after=tampered").await;
    assert_eq!(tampered.status, 422, "{}", tampered.text());
    assert_eq!(app.get("/v1/jobs?limit=1000").await.status, 422);
    assert_eq!(app.get("/v1/jobs?limit=abc").await.status, 422);
    assert_eq!(app.get("/v1/tasks/nope").await.status, 404);
}

#[tokio::test(flavor = "multi_thread")]
async fn list_pages_newest_first_with_a_cursor() {
    let app = App::start(0).await;
    let mut ids = Vec::new();
    for _ in 0..5 {
        ids.push(app.submit(&small_job(1000)).await);
    }
    let page1 = app.get("/v1/jobs?limit=2").await.json();
    assert_eq!(page1["has_more"], true);
    assert_eq!(page_ids(&page1), [ids[4].as_str(), ids[3].as_str()]);
    let cursor = page1["next_cursor"].as_str().unwrap();
    let page2 = app
        .get(&format!("/v1/jobs?limit=3&after={cursor}"))
        .await
        .json();
    assert_eq!(
        page_ids(&page2),
        [ids[2].as_str(), ids[1].as_str(), ids[0].as_str()]
    );
    assert_eq!(page2["has_more"], false);
    assert_eq!(app.get("/readyz").await.status, 200);
    let tasks = app.get("/v1/tasks").await.json();
    let names: Vec<&str> = tasks["tasks"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t["name"].as_str().unwrap())
        .collect();
    // The endpoint serves the engine's catalog (tests/train.rs pins the catalog itself).
    assert_eq!(names, engine::tasks::names());
    let prometheus = app.get("/metrics").await;
    assert_eq!(prometheus.status, 200);
    let text = prometheus.text();
    assert!(text.contains("gage_jobs{status=\"queued\"} 5"), "{text}");
    assert!(
        text.contains("gage_http_requests_total{route=\"/v1/jobs\",status=\"201\"} 5"),
        "{text}"
    );
}

#[tokio::test(flavor = "multi_thread")]
async fn tenants_see_only_their_own_jobs() {
    let app = App::start(0).await;
    let key_a = app.store.create_key("a").await.unwrap();
    let key_b = app.store.create_key("b").await.unwrap();
    assert!(key_a.starts_with("gage_") && key_a != key_b);
    let (a, b) = (format!("Bearer {key_a}"), format!("Bearer {key_b}"));
    let id = app.submit_as(&small_job(1000), &key_a).await;
    let id = id.as_str();
    let as_tenant = |method: &str, path: &str, auth: &str| {
        app.send(request(method, path, &[("authorization", auth)], None))
    };
    for path in [
        format!("/v1/jobs/{id}"),
        format!("/v1/jobs/{id}/metrics"),
        format!("/v1/jobs/{id}/events"),
    ] {
        let status = as_tenant("GET", &path, &b).await.status;
        assert_eq!(status, 404, "tenant b reached {path}");
        let status = as_tenant("GET", &path, &a).await.status;
        assert_eq!(status, 200, "tenant a could not reach {path}");
    }
    // The policy resources too: not found for b, not ready (the job has not run) for a.
    for path in [
        format!("/v1/jobs/{id}/policy"),
        format!("/v1/jobs/{id}/policy.wasm"),
    ] {
        let status = as_tenant("GET", &path, &b).await.status;
        assert_eq!(status, 404, "tenant b reached {path}");
        assert_eq!(as_tenant("GET", &path, &a).await.status, 409, "{path}");
    }
    let act = format!("/v1/jobs/{id}/act");
    assert_eq!(as_tenant("POST", &act, &b).await.status, 404);
    let cancel = format!("/v1/jobs/{id}/cancel");
    assert_eq!(as_tenant("POST", &cancel, &b).await.status, 404);
    let list_b = as_tenant("GET", "/v1/jobs", &b).await.json();
    assert_eq!(list_b["jobs"].as_array().unwrap().len(), 0);
    let anonymous = app.get(&format!("/v1/jobs/{id}")).await;
    assert_eq!(
        (anonymous.status, anonymous.content_type()),
        (401, "application/problem+json")
    );
    let wrong = as_tenant("GET", &format!("/v1/jobs/{id}"), "Bearer gage_wrong").await;
    assert_eq!(wrong.status, 401);
    assert_eq!(as_tenant("POST", &cancel, &a).await.status, 202);
}

#[tokio::test(flavor = "multi_thread")]
async fn an_idempotency_key_replays_the_original_job() {
    let app = App::start(0).await;
    let spec = small_job(1000).to_string();
    let key = [("idempotency-key", "job-1")];
    let first = app
        .send(request("POST", "/v1/jobs", &key, Some(&spec)))
        .await;
    let replay = app
        .send(request("POST", "/v1/jobs", &key, Some(&spec)))
        .await;
    assert_eq!((first.status, replay.status), (201, 201));
    assert_eq!(first.json()["id"], replay.json()["id"]);
    let other = small_job(2000).to_string();
    let refused = app
        .send(request("POST", "/v1/jobs", &key, Some(&other)))
        .await;
    assert_eq!(refused.status, 422, "{}", refused.text());
    assert_eq!(refused.json()["errors"][0]["field"], "Idempotency-Key");
    let list = app.get("/v1/jobs").await.json();
    assert_eq!(list["jobs"].as_array().unwrap().len(), 1);
}

#[tokio::test(flavor = "multi_thread")]
async fn the_event_stream_reports_progress_and_ends_with_done_and_resumes() {
    let app = App::start(1).await;
    let id = app.submit(&small_job(4096)).await;
    let stream = format!("/v1/jobs/{id}/events/stream");
    // The body is read to its end, which the stream reaches once the job has finished.
    let reply = app.get(&stream).await;
    assert_eq!(reply.status, 200);
    assert!(
        reply.content_type().starts_with("text/event-stream"),
        "{}",
        reply.content_type()
    );
    let events = sse_events(reply.text());
    let kinds: Vec<&str> = events.iter().map(|(_, k, _)| k.as_str()).collect();
    let states: Vec<&str> = kinds.iter().copied().filter(|k| *k != "progress").collect();
    assert_eq!(
        states,
        ["queued", "running", "succeeded", "done"],
        "{kinds:?}"
    );
    assert!(kinds.contains(&"progress"));
    // Resuming after the first event replays nothing up to it.
    let first = events[0].0.unwrap().to_string();
    let again = app
        .send(request("GET", &stream, &[("last-event-id", &first)], None))
        .await;
    let resumed: Vec<String> = sse_events(again.text())
        .into_iter()
        .filter(|(_, k, _)| k != "progress")
        .map(|(_, k, _)| k)
        .collect();
    assert_eq!(resumed, ["running", "succeeded", "done"]);
    // Another tenant's (here: a missing) job has no stream.
    assert_eq!(app.get("/v1/jobs/nope/events/stream").await.status, 404);
}

#[tokio::test(flavor = "multi_thread")]
async fn the_served_openapi_document_matches_the_code() {
    let app = App::start(0).await;
    let served = app.get("/openapi.yaml").await;
    assert_eq!(served.status, 200);
    assert_eq!(
        served.text(),
        openapi::COMMITTED,
        "the served document is the committed one"
    );
    let doc = Document::committed();

    // Every documented operation is routed, and answers with one of its documented
    // statuses (a cancelled job, so that its stream ends and its policy is not ready).
    let id = app.submit(&small_job(1000)).await;
    assert_eq!(app.cancel(&id).await.status, 202);
    let ops = doc.operations();
    assert!(ops.len() >= 16, "{} operations", ops.len());
    for (method, path, op) in ops {
        let concrete = path.replace("{id}", &id).replace("{name}", "pendulum");
        let body = match (method, path) {
            ("POST", "/v1/jobs") => Some(small_job(10).to_string()),
            ("POST", "/v1/jobs/{id}/act") => Some(r#"{"observations": [[0, 0, 0]]}"#.into()),
            ("POST", "/v1/sweeps") => Some(tiny_sweep().to_string()),
            _ => None,
        };
        let reply = app
            .send(request(method, &concrete, &[], body.as_deref()))
            .await;
        let status = reply.status;
        let fallback = status == 404 && reply.text().contains("no such route");
        assert!(
            !fallback && status != 405 && status < 500,
            "{method} {path} is documented but not routed: {status} {}",
            reply.text()
        );
        assert!(
            op.documents(status),
            "{method} {path} answered {status}, which openapi.yaml does not document"
        );
    }

    // The JobSpec schema lists exactly the fields the spec type (de)serializes.
    let spec: Value = serde_json::to_value(
        engine::spec::JobSpec::from_json(
            r#"{"task": "pendulum", "total_steps": 1, "goal": {"source": "goal_terms"},
                "task_params": {"episode_length": 5}, "max_attempts": 3}"#,
        )
        .unwrap(),
    )
    .unwrap();
    // `model` is left out of a catalog task's spec.
    let mut keys = sorted_keys(&spec);
    keys.push("model".into());
    keys.sort();
    assert_eq!(doc.properties("JobSpec"), keys);
    // The task names the validator accepts are the schema's enum: the catalog, then the
    // templates.
    let tasks: Vec<&str> = engine::tasks::names()
        .iter()
        .chain(engine::tasks::TEMPLATES)
        .copied()
        .collect();
    assert_eq!(doc.property_enum("JobSpec", "task"), tasks);
    let job = app.get(&format!("/v1/jobs/{id}")).await.json();
    assert_eq!(doc.properties("Job"), sorted_keys(&job));
    // The codes a failed job or evaluation may carry are the schemas' enums.
    let names = |codes: &[jobs::store::ErrorCode]| -> Vec<String> {
        codes.iter().map(|c| c.as_str().to_string()).collect()
    };
    let job_codes = doc.nested_enum("Job", &["error", "code"]);
    assert_eq!(job_codes, names(&jobs::store::ErrorCode::JOBS));
    let evaluation_codes = doc.nested_enum("Evaluation", &["error", "code"]);
    assert_eq!(
        evaluation_codes,
        names(&jobs::store::ErrorCode::EVALUATIONS)
    );
    let limits = app.get("/v1/limits").await.json();
    assert_eq!(doc.properties("Limits"), sorted_keys(&limits));
    let sweep = app.post("/v1/sweeps", &tiny_sweep()).await.json();
    assert_eq!(doc.properties("Sweep"), sorted_keys(&sweep));
    assert_eq!(
        doc.properties("Configuration"),
        sorted_keys(&sweep["configurations"][0])
    );
    assert_eq!(
        doc.properties("MetricSummary"),
        sorted_keys(&sweep["configurations"][0]["metrics"][0])
    );
    assert_eq!(
        doc.properties("StepsToSummary"),
        sorted_keys(&sweep["configurations"][0]["steps_to"][0])
    );
    assert_eq!(doc.properties("SweepSpec"), sorted_keys(&tiny_sweep()));
}

/// A sweep of two children with every field set.
fn tiny_sweep() -> Value {
    json!({"name": "t", "base": small_job(10), "grid": {"ppo.lam": [0.9, 0.95]}, "seeds": 1,
           "success": {"metric": "goal_achievement", "at_least": 0.5},
           "policy_success": {"metric": "policy_goal_achievement", "at_least": 0.5},
           "metrics": [{"name": "sigma_mean", "over": "final"}],
           "steps_to": [{"metric": "episode_return", "at_least": "c0"}],
           "hypotheses": [{"name": "lam matters", "metric": "goal_achievement",
                           "configuration": 1, "against": 0}]})
}

/// Past its queued-jobs quota (the deployment's, or its own) a tenant gets a 429 with
/// Retry-After naming the quota, its limit and its usage; at its stored-bytes quota a
/// 403; another tenant is not held back; `GET /v1/usage` shows the quotas in force and
/// what the tenant uses.
#[tokio::test(flavor = "multi_thread")]
async fn a_tenant_past_its_quotas_is_refused_naming_the_quota() {
    use jobs::quota::Overrides;
    use jobs::store::QuotaScope;
    let app = App::start(0).await;
    let a = app.store.create_key("a").await.unwrap();
    let b = app.store.create_key("b").await.unwrap();
    let queued = |n: i64| Overrides {
        queued_jobs: Some(n),
        ..Default::default()
    };
    let store = &app.store;
    store
        .set_quotas(QuotaScope::Deployment, &queued(2))
        .await
        .unwrap();
    store
        .set_quotas(QuotaScope::Tenant("b"), &queued(3))
        .await
        .unwrap();
    let post = |key: &str| {
        let auth = format!("Bearer {key}");
        let body = small_job(1000).to_string();
        request("POST", "/v1/jobs", &[("authorization", &auth)], Some(&body))
    };
    for _ in 0..2 {
        assert_eq!(app.send(post(&a)).await.status, 201);
    }
    let refused = app.send(post(&a)).await;
    assert_eq!(refused.status, 429, "{}", refused.text());
    assert_eq!(refused.header("retry-after"), "30");
    let problem = refused.json();
    assert_eq!(problem["type"], "/problems/quota-exceeded");
    assert_eq!(
        (&problem["quota"], &problem["limit"], &problem["usage"]),
        (&json!("queued_jobs"), &json!(2), &json!(2))
    );
    for _ in 0..3 {
        assert_eq!(app.send(post(&b)).await.status, 201, "b's own quota");
    }
    assert_eq!(app.send(post(&b)).await.status, 429);

    let usage = |key: &str| {
        let auth = format!("Bearer {key}");
        app.send(request(
            "GET",
            "/v1/usage",
            &[("authorization", &auth)],
            None,
        ))
    };
    let shown = usage(&a).await.json();
    assert_eq!(shown["tenant"], "a");
    assert_eq!(shown["quotas"]["queued_jobs"], 2);
    assert_eq!(shown["usage"]["queued_jobs"], 2);
    assert_eq!(shown["usage"]["stored_bytes"], 0);
    assert_eq!(usage(&b).await.json()["quotas"]["queued_jobs"], 3);

    let full = Overrides {
        queued_jobs: Some(10),
        stored_bytes: Some(0),
        ..Default::default()
    };
    store
        .set_quotas(QuotaScope::Tenant("a"), &full)
        .await
        .unwrap();
    let refused = app.send(post(&a)).await;
    assert_eq!(refused.status, 403, "{}", refused.text());
    assert_eq!(refused.json()["quota"], "stored_bytes");
    assert_eq!(
        refused.header("retry-after"),
        "",
        "deleting frees it, not waiting"
    );
}

/// With a rate limit each key has its own bucket: past its burst a 429 with Retry-After
/// and the limit named, while another key and the unauthenticated routes pass; the
/// bucket refills at the rate; /v1/limits and /metrics show the limit.
#[tokio::test(flavor = "multi_thread")]
async fn a_key_past_its_rate_limit_is_told_to_retry_and_others_are_not() {
    let limits = Limits {
        rate_limit: Some(RateLimit {
            requests_per_second: 5,
            burst: 3,
        }),
        ..Limits::default()
    };
    let app = App::start_with(0, limits).await;
    let a = format!("Bearer {}", app.store.create_key("a").await.unwrap());
    let b = format!("Bearer {}", app.store.create_key("b").await.unwrap());
    let get = |auth: &str, path: &str| request("GET", path, &[("authorization", auth)], None);
    for _ in 0..3 {
        assert_eq!(app.send(get(&a, "/v1/jobs")).await.status, 200);
    }
    let refused = app.send(get(&a, "/v1/jobs")).await;
    assert_eq!(refused.status, 429, "{}", refused.text());
    assert_eq!(refused.header("retry-after"), "1");
    assert_eq!(refused.json()["type"], "/problems/rate-limited");
    assert!(refused.json()["detail"]
        .as_str()
        .unwrap()
        .contains("5 requests a second, 3 at once"));
    let shown = app.send(get(&b, "/v1/limits")).await;
    assert_eq!(shown.status, 200, "another key has its own bucket");
    assert_eq!(
        shown.json()["rate_limit"],
        json!({"requests_per_second": 5, "burst": 3})
    );
    for path in ["/healthz", "/readyz", "/openapi.yaml"] {
        for _ in 0..10 {
            assert_eq!(app.get(path).await.status, 200, "{path} is never limited");
        }
    }
    let metrics = app.get("/metrics").await;
    let metrics = metrics.text();
    assert!(
        metrics.contains("gage_rate_limit_requests{bound=\"rate\"} 5"),
        "{metrics}"
    );
    assert!(metrics.contains("status=\"429\""), "the refusal is counted");
    // One request's worth refills in 200 ms at 5 a second: wait for it, bounded.
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(5);
    loop {
        if app.send(get(&a, "/v1/jobs")).await.status == 200 {
            break;
        }
        assert!(
            std::time::Instant::now() < deadline,
            "the bucket never refilled"
        );
        tokio::time::sleep(std::time::Duration::from_millis(50)).await;
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn a_succeeded_job_serves_its_policy_module_and_acts_in_the_sandbox() {
    let app = App::start(1).await;
    let id = app.submit(&small_job(2048)).await;
    app.wait_for(&id, succeeded, 120).await;

    let wasm_path = format!("/v1/jobs/{id}/policy.wasm");
    let download = app.get(&wasm_path).await;
    assert_eq!(download.status, 200);
    assert_eq!(download.content_type(), "application/wasm");
    assert!(download
        .header("content-disposition")
        .starts_with("attachment; filename="));
    let wasm = download.body.clone();
    assert!(wasm.starts_with(b"\0asm"));
    let etag = download.header("etag");
    let cached = app
        .send(request("GET", &wasm_path, &[("if-none-match", etag)], None))
        .await;
    assert_eq!((cached.status, cached.body.len()), (304, 0));

    let described = app.get(&format!("/v1/jobs/{id}/policy")).await;
    assert_eq!(described.status, 200, "{}", described.text());
    let meta = described.json();
    assert_eq!(format!("\"{}\"", meta["sha256"].as_str().unwrap()), etag);
    assert_eq!(meta["size_bytes"], wasm.len());
    assert_eq!(meta["metadata"]["task"], "pendulum");
    assert_eq!(meta["metadata"]["action_space"]["type"], "continuous");
    assert_eq!(meta["metadata"]["job_id"], id.as_str());
    assert_eq!(meta["metadata"]["abi_version"], 1);
    assert_eq!(
        sorted_keys(&meta),
        Document::committed().properties("PolicyInfo"),
        "PolicyInfo in openapi.yaml"
    );

    // The service's actions are the downloaded module's, run here in wasmtime.
    let obs = [[1.0, 0.0, 0.5], [0.0, -1.0, -2.0], [0.6, 0.8, 7.5]];
    let (app, act_path) = (&app, &format!("/v1/jobs/{id}/act"));
    let act = move |body: Value| async move { app.post(act_path, &body).await };
    let served = act(json!({"observations": obs})).await;
    assert_eq!(served.status, 200, "{}", served.text());
    let mut session = Host::new(HostConfig::default())
        .unwrap()
        .load(&wasm)
        .unwrap()
        .instantiate()
        .unwrap();
    let local: Vec<Vec<f32>> = obs
        .iter()
        .map(|o| session.act(o, Mode::Deterministic).unwrap())
        .collect();
    assert_eq!(
        action_bits(&served.json()["actions"]),
        action_bits(&json!(local))
    );

    let stochastic = move |seed: u64| async move {
        let reply = act(json!({"observations": obs, "mode": "stochastic", "seed": seed})).await;
        assert_eq!(reply.status, 200, "{}", reply.text());
        reply.json()["actions"].clone()
    };
    assert_eq!(stochastic(3).await, stochastic(3).await);
    assert_ne!(stochastic(3).await, stochastic(4).await);

    // Bad requests name the field.
    let ragged = act(json!({"observations": [[1.0, 0.0, 0.5], [1.0]]})).await;
    assert_eq!(
        (ragged.status, ragged.content_type()),
        (422, "application/problem+json"),
        "{}",
        ragged.text()
    );
    assert_eq!(ragged.json()["errors"][0]["field"], "observations[1]");
    let beyond = act(json!({"observations": obs, "goal_achievement": 2.0})).await;
    assert_eq!(beyond.status, 422);
    assert_eq!(beyond.json()["errors"][0]["field"], "goal_achievement");
    // Any u64 seeds the sampler; past it is refused while parsing.
    let largest = act(json!({"observations": obs, "mode": "stochastic", "seed": u64::MAX}));
    assert_eq!(largest.await.status, 200);
    let past = r#"{"observations": [[1.0, 0.0, 0.5]], "seed": 18446744073709551616}"#;
    let past = app.send(request("POST", act_path, &[], Some(past))).await;
    assert_eq!(past.status, 422, "{}", past.text());
    assert!(
        past.json()["detail"].as_str().unwrap().contains("seed"),
        "{}",
        past.text()
    );
    let huge = act(json!({"observations": [[1.0, 0.0, 0.5], [1e39, 0.0, 0.0]]})).await;
    assert_eq!(
        (huge.status, huge.content_type()),
        (422, "application/problem+json"),
        "{}",
        huge.text()
    );
    // JSON cannot carry NaN or infinity, and a number beyond f32 is refused while parsing.
    let detail = huge.json()["detail"].as_str().unwrap().to_string();
    assert!(detail.contains("observations[1][0]"), "{detail}");
    assert_eq!(act(json!({"observations": []})).await.status, 422);
    let greedy = act(json!({"observations": obs, "mode": "greedy"})).await;
    assert_eq!(greedy.status, 422);

    // Any checkpoint compiles on request.
    let compiled = app.get(&format!("{wasm_path}?source=checkpoint")).await;
    assert_eq!(compiled.status, 200);
    assert_eq!(compiled.content_type(), "application/wasm");
    assert!(compiled.body.starts_with(b"\0asm"));
    let latest = app.get(&format!("{wasm_path}?source=latest")).await;
    assert_eq!(
        (latest.status, latest.json()["errors"][0]["field"].as_str()),
        (422, Some("source"))
    );
    let missing = "/v1/jobs/00000000-0000-0000-0000-000000000000/policy.wasm";
    assert_eq!(app.get(missing).await.status, 404);
}

#[tokio::test(flavor = "multi_thread")]
async fn an_iteration_longer_than_the_lease_keeps_it() {
    // SAC logs once per 2000 env steps here: the job's one iteration (1744 updates)
    // takes several 2 s leases. A second worker reaps expired leases, so a lease renewed
    // only between iterations would be taken over.
    let app = App::start(2).await;
    let spec = json!({
        "task": "pendulum",
        "algorithm": "sac",
        "total_steps": 2000,
        "seed": 3,
        "num_envs": 1,
        "sac": {"actor_hidden": [64, 64], "critic_hidden": [64, 64],
                "learning_starts": 256, "log_every": 2000}
    });
    let id = app.submit(&spec).await;
    let job = app.wait_for(&id, succeeded, 180).await;
    assert_eq!(
        app.event_kinds(&id).await,
        ["queued", "running", "succeeded"],
        "{job:?}"
    );
    assert_eq!(job.attempt, 1);
}

/// The status of `GET /v1/jobs` with `auth` as the authorization header, if any.
async fn list_jobs_status(app: &App, auth: Option<String>) -> u16 {
    let headers: Vec<(&str, &str)> = auth
        .as_deref()
        .map(|a| ("authorization", a))
        .into_iter()
        .collect();
    app.send(request("GET", "/v1/jobs", &headers, None))
        .await
        .status
}

#[tokio::test(flavor = "multi_thread")]
async fn a_revoked_key_is_refused_and_revoking_the_last_never_opens_the_server() {
    let app = App::start(0).await;
    let key_a = app.store.create_key("a").await.unwrap();
    let key_b = app.store.create_key("b").await.unwrap();
    let bearer = |k: &str| Some(format!("Bearer {k}"));
    let get = |auth: Option<String>| list_jobs_status(&app, auth);
    assert_eq!(get(bearer(&key_a)).await, 200);
    let listed = app.store.list_keys().await.unwrap();
    assert_eq!(listed.len(), 2);
    let ids: Vec<&str> = listed.iter().map(|k| k.id.as_str()).collect();
    // An id names a key without revealing it.
    for (k, key) in listed.iter().zip([&key_a, &key_b]) {
        assert_eq!(k.id.len(), jobs::store::KEY_ID_DIGITS);
        assert!(!key.contains(&k.id), "the id is not a piece of the key");
    }
    let id_a = listed
        .iter()
        .find(|k| k.tenant == "a")
        .map(|k| k.id.clone())
        .unwrap();
    assert!(app.store.revoke_key(&id_a).await.unwrap());
    assert!(!app.store.revoke_key(&id_a).await.unwrap(), "revoked once");
    assert!(!app.store.revoke_key("zz").await.unwrap(), "not an id");
    assert_eq!(get(bearer(&key_a)).await, 401, "the revoked key");
    assert_eq!(get(bearer(&key_b)).await, 200, "the other tenant's key");
    let id_b = ids.iter().find(|i| **i != id_a).unwrap().to_string();
    assert!(app.store.revoke_key(&id_b).await.unwrap());
    // Every key revoked: still a server with keys, not an open one.
    assert_eq!(get(None).await, 401, "anonymous after the last revocation");
    assert_eq!(get(bearer(&key_b)).await, 401);
    let listed = app.store.list_keys().await.unwrap();
    assert!(listed.iter().all(|k| k.revoked_at.is_some()), "{listed:?}");
}

/// A key's life after creation: its use is recorded, it expires, it is rotated (at once,
/// or with a grace period during which both keys work), and the new key is the same
/// tenant's.
#[tokio::test(flavor = "multi_thread")]
async fn keys_expire_rotate_and_record_their_last_use() {
    let app = App::start(0).await;
    let bearer = |k: &str| Some(format!("Bearer {k}"));
    let get = |auth: Option<String>| list_jobs_status(&app, auth);
    let soon = jobs::store::now_ms() + 400;
    let brief = app
        .store
        .create_expiring_key("a", Some(soon))
        .await
        .unwrap();
    let key = app.store.create_key("a").await.unwrap();
    let id_of = |keys: &[jobs::store::KeyInfo], expiring: bool| {
        keys.iter()
            .find(|k| k.expires_at.is_some() == expiring && k.revoked_at.is_none())
            .map(|k| k.id.clone())
            .unwrap()
    };
    let listed = app.store.list_keys().await.unwrap();
    assert!(listed.iter().all(|k| k.last_used_at.is_none()));
    assert_eq!(get(bearer(&brief)).await, 200);
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(10);
    while get(bearer(&brief)).await == 200 {
        assert!(
            std::time::Instant::now() < deadline,
            "the key never expired"
        );
        tokio::time::sleep(std::time::Duration::from_millis(50)).await;
    }
    assert!(jobs::store::now_ms() >= soon, "refused only once expired");
    assert_eq!(get(bearer(&brief)).await, 401);
    let listed = app.store.list_keys().await.unwrap();
    assert!(
        listed.iter().any(|k| k.last_used_at.is_some()),
        "{listed:?}"
    );
    // Rotation at once: the old key is refused, the new one sees the tenant's jobs.
    let id = app.submit_as(&small_job(1000), &key).await;
    let id_key = id_of(&listed, false);
    let rotated = app.store.rotate_key(&id_key, 0).await.unwrap().unwrap();
    assert_eq!(get(bearer(&key)).await, 401);
    let seen = app
        .send(request(
            "GET",
            &format!("/v1/jobs/{id}"),
            &[("authorization", &format!("Bearer {rotated}"))],
            None,
        ))
        .await;
    assert_eq!(seen.status, 200, "the new key is the same tenant's");
    assert_eq!(app.store.rotate_key(&id_key, 0).await.unwrap(), None);
    // With a grace period both keys work, and the old one now expires.
    let listed = app.store.list_keys().await.unwrap();
    let id_rotated = id_of(&listed, false);
    let next = app
        .store
        .rotate_key(&id_rotated, 60_000)
        .await
        .unwrap()
        .unwrap();
    assert_eq!(get(bearer(&rotated)).await, 200, "within its grace");
    assert_eq!(get(bearer(&next)).await, 200);
    let old = app.store.list_keys().await.unwrap();
    let old = old.iter().find(|k| k.id == id_rotated).unwrap();
    assert!(old.expires_at.is_some_and(|t| t > jobs::store::now_ms()));
}

/// An event stream open with a key ends, with an `unauthorized` event, once the key is
/// revoked: within the stream's one-second recheck.
#[tokio::test(flavor = "multi_thread")]
async fn an_open_event_stream_ends_when_its_key_is_revoked() {
    let app = App::start(0).await;
    let key = app.store.create_key("a").await.unwrap();
    // No worker: the job stays queued and its stream would stay open for good.
    let id = app.submit_as(&small_job(1000), &key).await;
    let id_key = app.store.list_keys().await.unwrap()[0].id.clone();
    let store = app.store.clone();
    let revoke = tokio::spawn(async move {
        tokio::time::sleep(std::time::Duration::from_millis(300)).await;
        store.revoke_key(&id_key).await.unwrap()
    });
    let auth = format!("Bearer {key}");
    let stream = app.send(request(
        "GET",
        &format!("/v1/jobs/{id}/events/stream"),
        &[("authorization", &auth)],
        None,
    ));
    let reply = tokio::time::timeout(std::time::Duration::from_secs(20), stream)
        .await
        .expect("the stream ended after the revocation");
    assert!(revoke.await.unwrap());
    assert_eq!(reply.status, 200);
    let kinds: Vec<String> = sse_events(reply.text())
        .into_iter()
        .map(|(_, k, _)| k)
        .collect();
    assert_eq!(kinds, ["queued", "unauthorized"], "{kinds:?}");
}
