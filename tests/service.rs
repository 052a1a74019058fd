//! The service end to end: the real `gage` binary on port 0, a temporary SQLite file,
//! real HTTP.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use engine::train::Metrics;
use serde_json::{json, Value};

mod common;
use common::action_bits;

struct Proc(Child);

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn db_url(dir: &Path) -> String {
    format!("sqlite://{}", dir.join("gage.db").display())
}

/// Starts `gage serve` and returns it with its base URL.
fn serve(dir: &Path, workers: usize) -> (Proc, String) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_gage"))
        .args([
            "--threads",
            "2",
            "serve",
            "--listen",
            "127.0.0.1:0",
            "--database",
        ])
        .arg(db_url(dir))
        .args([
            "--workers",
            &workers.to_string(),
            "--lease-seconds",
            "2",
            "--checkpoint-every",
            "2",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("gage serve starts");
    let stdout = child.stdout.take().unwrap();
    let mut line = String::new();
    BufReader::new(stdout).read_line(&mut line).unwrap();
    let url = line
        .trim()
        .strip_prefix("listening on ")
        .unwrap_or_else(|| panic!("unexpected first line: {line:?}"))
        .to_string();
    (Proc(child), url)
}

fn worker_process(dir: &Path) -> Proc {
    Proc(
        Command::new(env!("CARGO_BIN_EXE_gage"))
            .args(["--threads", "2", "worker", "--database"])
            .arg(db_url(dir))
            .args(["--lease-seconds", "2", "--checkpoint-every", "2"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("gage worker starts"),
    )
}

fn agent() -> ureq::Agent {
    ureq::Agent::config_builder()
        .http_status_as_error(false)
        .build()
        .into()
}

/// (status, content type, body as JSON or a string)
fn call(method: &str, url: &str, body: Option<&str>) -> (u16, String, Value) {
    call_with(method, url, body, &[])
}

/// `call` with extra request headers.
fn call_with(
    method: &str,
    url: &str,
    body: Option<&str>,
    headers: &[(&str, &str)],
) -> (u16, String, Value) {
    let a = agent();
    let mut resp = match (method, body) {
        ("GET", _) => {
            let mut r = a.get(url);
            for (k, v) in headers {
                r = r.header(*k, *v);
            }
            r.call()
        }
        ("POST", body) => {
            let mut r = a.post(url).header("content-type", "application/json");
            for (k, v) in headers {
                r = r.header(*k, *v);
            }
            match body {
                Some(b) => r.send(b.as_bytes()),
                None => r.send_empty(),
            }
        }
        _ => unreachable!(),
    }
    .expect("the server answers");
    let status = resp.status().as_u16();
    let ct = resp
        .headers()
        .get("content-type")
        .and_then(|v| v.to_str().ok())
        .unwrap_or("")
        .to_string();
    let text = resp
        .body_mut()
        .with_config()
        .limit(50 << 20)
        .read_to_string()
        .unwrap_or_default();
    let body = serde_json::from_str(&text).unwrap_or(Value::String(text));
    (status, ct, body)
}

/// Sends only the head of a POST announcing `length` bytes and reads the answer: a server
/// may refuse a body from its length alone, and a client sending it all would then fail
/// with a broken pipe instead of seeing the response.
fn raw_post_headers(url: &str, path: &str, length: usize) -> (u16, String) {
    use std::io::{Read, Write};
    let addr = url.strip_prefix("http://").unwrap();
    let mut s = std::net::TcpStream::connect(addr).unwrap();
    write!(
        s,
        "POST {path} HTTP/1.1\r\nHost: {addr}\r\nContent-Type: application/json\r\n\
         Content-Length: {length}\r\nConnection: close\r\n\r\n"
    )
    .unwrap();
    let mut resp = String::new();
    let _ = s.read_to_string(&mut resp);
    let status = resp
        .split(' ')
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or(0);
    let ct = resp
        .lines()
        .find_map(|l| {
            l.to_ascii_lowercase()
                .strip_prefix("content-type: ")
                .map(str::to_string)
        })
        .unwrap_or_default();
    (status, ct)
}

fn small_job(total_steps: u64) -> Value {
    json!({
        "task": "pendulum",
        "total_steps": total_steps,
        "seed": 4,
        "num_envs": 8,
        "ppo": {"num_steps_per_env": 128, "actor_hidden": [32, 32], "critic_hidden": [32, 32]}
    })
}

fn submit(url: &str, spec: &Value) -> String {
    let (status, _, job) = call("POST", &format!("{url}/v1/jobs"), Some(&spec.to_string()));
    assert_eq!(status, 201, "{job}");
    job["id"].as_str().unwrap().to_string()
}

fn wait_for(url: &str, id: &str, done: impl Fn(&Value) -> bool, secs: u64) -> Value {
    let start = Instant::now();
    loop {
        let (_, _, job) = call("GET", &format!("{url}/v1/jobs/{id}"), None);
        if done(&job) {
            return job;
        }
        assert!(
            start.elapsed() < Duration::from_secs(secs),
            "timed out; job: {job}"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

fn metric_rows(url: &str, id: &str) -> Vec<Value> {
    let (status, _, body) = call("GET", &format!("{url}/v1/jobs/{id}/metrics"), None);
    assert_eq!(status, 200);
    body["metrics"].as_array().unwrap().clone()
}

fn iterations(rows: &[Value]) -> Vec<u64> {
    rows.iter()
        .map(|r| r["iteration"].as_f64().unwrap() as u64)
        .collect()
}

#[test]
fn a_job_runs_to_success_with_complete_metrics_and_events() {
    let dir = tempfile::tempdir().unwrap();
    let (_server, url) = serve(dir.path(), 1);
    let id = submit(&url, &small_job(4096));
    let job = wait_for(&url, &id, |j| j["status"] == "succeeded", 120);
    assert_eq!(job["progress"]["env_steps"], 4096);
    let rows = metric_rows(&url, &id);
    assert_eq!(iterations(&rows), [1, 2, 3, 4]);
    let (_, _, events) = call("GET", &format!("{url}/v1/jobs/{id}/events"), None);
    let kinds: Vec<&str> = events["events"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["kind"].as_str().unwrap())
        .collect();
    assert_eq!(kinds, ["queued", "running", "succeeded"]);
    let (status, ct, csv) = call(
        "GET",
        &format!("{url}/v1/jobs/{id}/metrics?format=csv"),
        None,
    );
    assert_eq!(status, 200);
    assert!(ct.starts_with("text/csv"));
    assert_eq!(csv.as_str().unwrap().lines().count(), 5);
    let (_, _, list) = call("GET", &format!("{url}/v1/jobs?status=succeeded"), None);
    assert_eq!(list["jobs"][0]["id"], id.as_str());
}

#[test]
fn the_service_and_gage_train_give_the_same_metrics() {
    let dir = tempfile::tempdir().unwrap();
    let spec = small_job(3072);
    let (_server, url) = serve(dir.path(), 1);
    let id = submit(&url, &spec);
    wait_for(&url, &id, |j| j["status"] == "succeeded", 120);
    let rows = metric_rows(&url, &id);

    let spec_path = dir.path().join("spec.json");
    std::fs::write(&spec_path, spec.to_string()).unwrap();
    let out = dir.path().join("local");
    let status = Command::new(env!("CARGO_BIN_EXE_gage"))
        .args(["--threads", "2", "train"])
        .arg(&spec_path)
        .arg("--out")
        .arg(&out)
        .arg("--quiet")
        .status()
        .unwrap();
    assert!(status.success());
    let csv = std::fs::read_to_string(out.join("metrics.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let local: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(local.len(), rows.len());
    for (row, cells) in rows.iter().zip(&local) {
        for (name, cell) in header.iter().zip(cells) {
            if Metrics::WALL_CLOCK.contains(name) {
                continue;
            }
            let served = row[*name].as_f64();
            let local = cell.parse::<f64>().ok();
            assert_eq!(served, local, "column {name}");
        }
    }
}

#[test]
fn a_killed_worker_loses_only_the_work_since_its_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let (_server, url) = serve(dir.path(), 0);
    // 12 iterations of 1024 steps; checkpoints every 2.
    let id = submit(&url, &small_job(12 * 1024));
    let mut first = worker_process(dir.path());
    let start = Instant::now();
    while metric_rows(&url, &id).len() < 5 {
        assert!(start.elapsed() < Duration::from_secs(120), "no progress");
        std::thread::sleep(Duration::from_millis(50));
    }
    first.0.kill().unwrap(); // SIGKILL
    first.0.wait().unwrap();
    let _second = worker_process(dir.path());
    let job = wait_for(&url, &id, |j| j["status"] == "succeeded", 180);
    assert_eq!(job["attempt"], 2);
    let rows = metric_rows(&url, &id);
    assert_eq!(
        iterations(&rows),
        (1..=12).collect::<Vec<u64>>(),
        "gap-free, duplicate-free"
    );
    let (_, _, events) = call("GET", &format!("{url}/v1/jobs/{id}/events"), None);
    let kinds: Vec<&str> = events["events"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["kind"].as_str().unwrap())
        .collect();
    assert!(
        kinds.contains(&"requeued") && kinds.contains(&"resumed"),
        "{kinds:?}"
    );
}

#[test]
fn a_cancelled_job_ends_cancelled() {
    let dir = tempfile::tempdir().unwrap();
    let (_server, url) = serve(dir.path(), 1);
    let id = submit(&url, &small_job(10_000_000));
    wait_for(
        &url,
        &id,
        |j| j["status"] == "running" && !j["progress"].is_null(),
        60,
    );
    let (status, _, _) = call("POST", &format!("{url}/v1/jobs/{id}/cancel"), None);
    assert_eq!(status, 202);
    wait_for(&url, &id, |j| j["status"] == "cancelled", 20);
    let (status, ct, body) = call("POST", &format!("{url}/v1/jobs/{id}/cancel"), None);
    assert_eq!(status, 409, "{body}");
    assert_eq!(ct, "application/problem+json");
    // A queued job is cancelled at once.
    let dir0 = tempfile::tempdir().unwrap();
    let (_server0, url0) = serve(dir0.path(), 0);
    let q = submit(&url0, &small_job(1000));
    let (status, _, job) = call("POST", &format!("{url0}/v1/jobs/{q}/cancel"), None);
    assert_eq!(status, 202);
    assert_eq!(job["status"], "cancelled");
}

#[test]
fn bad_input_gets_a_problem_naming_it_never_a_500() {
    let dir = tempfile::tempdir().unwrap();
    let (_server, url) = serve(dir.path(), 0);
    let jobs = format!("{url}/v1/jobs");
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
    ];
    for (body, want, field) in cases {
        let (status, ct, problem) = call("POST", &jobs, Some(&body));
        assert_eq!(status, want, "{body}: {problem}");
        assert_eq!(ct, "application/problem+json", "{body}");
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
    // A 10 MB body is refused from its Content-Length, before it is read.
    let (status, ct) = raw_post_headers(&url, "/v1/jobs", 10 << 20);
    assert_eq!((status, ct.as_str()), (413, "application/problem+json"));
    let (status, ct, _) = call("GET", &format!("{url}/v1/jobs/no-such-job"), None);
    assert_eq!((status, ct.as_str()), (404, "application/problem+json"));
    let (status, _, p) = call("GET", &format!("{url}/v1/jobs?after=tampered"), None);
    assert_eq!(status, 422, "{p}");
    let (status, _, _) = call("GET", &format!("{url}/v1/jobs?limit=1000"), None);
    assert_eq!(status, 422);
    let (status, _, _) = call("GET", &format!("{url}/v1/jobs?limit=abc"), None);
    assert_eq!(status, 422);
    let (status, _, _) = call("GET", &format!("{url}/v1/tasks/nope"), None);
    assert_eq!(status, 404);
}

#[test]
fn list_pages_newest_first_with_a_cursor() {
    let dir = tempfile::tempdir().unwrap();
    let (_server, url) = serve(dir.path(), 0);
    let ids: Vec<String> = (0..5).map(|_| submit(&url, &small_job(1000))).collect();
    let (_, _, page1) = call("GET", &format!("{url}/v1/jobs?limit=2"), None);
    assert_eq!(page1["has_more"], true);
    let got: Vec<&str> = page1["jobs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|j| j["id"].as_str().unwrap())
        .collect();
    assert_eq!(got, [ids[4].as_str(), ids[3].as_str()]);
    let cursor = page1["next_cursor"].as_str().unwrap();
    let (_, _, page2) = call(
        "GET",
        &format!("{url}/v1/jobs?limit=3&after={cursor}"),
        None,
    );
    let got: Vec<&str> = page2["jobs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|j| j["id"].as_str().unwrap())
        .collect();
    assert_eq!(got, [ids[2].as_str(), ids[1].as_str(), ids[0].as_str()]);
    assert_eq!(page2["has_more"], false);
    let (status, _, _) = call("GET", &format!("{url}/readyz"), None);
    assert_eq!(status, 200);
    let (_, _, tasks) = call("GET", &format!("{url}/v1/tasks"), None);
    let names: Vec<&str> = tasks["tasks"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t["name"].as_str().unwrap())
        .collect();
    // The endpoint serves the engine's catalog (tests/train.rs pins the catalog itself).
    assert_eq!(names, engine::tasks::names());
    let (status, _, text) = call("GET", &format!("{url}/metrics"), None);
    assert_eq!(status, 200);
    let text = text.as_str().unwrap();
    assert!(text.contains("gage_jobs{status=\"queued\"} 5"), "{text}");
    assert!(
        text.contains("gage_http_requests_total{route=\"/v1/jobs\",status=\"201\"} 5"),
        "{text}"
    );
}

fn signal(p: &Proc, sig: &str) {
    let ok = Command::new("kill")
        .args([sig, &p.0.id().to_string()])
        .status()
        .unwrap()
        .success();
    assert!(ok, "kill {sig}");
}

fn event_kinds(url: &str, id: &str) -> Vec<(String, Value)> {
    let (_, _, events) = call("GET", &format!("{url}/v1/jobs/{id}/events"), None);
    events["events"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| (e["kind"].as_str().unwrap().to_string(), e["detail"].clone()))
        .collect()
}

#[test]
fn a_stopped_worker_past_its_lease_writes_nothing_more() {
    let dir = tempfile::tempdir().unwrap();
    let (_server, url) = serve(dir.path(), 0);
    let id = submit(&url, &small_job(16 * 1024));
    let first = worker_process(dir.path());
    let start = Instant::now();
    while metric_rows(&url, &id).len() < 3 {
        assert!(start.elapsed() < Duration::from_secs(120), "no progress");
        std::thread::sleep(Duration::from_millis(50));
    }
    signal(&first, "-STOP");
    let _second = worker_process(dir.path());
    wait_for(&url, &id, |j| j["attempt"] == 2, 60);
    signal(&first, "-CONT");
    let job = wait_for(&url, &id, |j| j["status"] == "succeeded", 180);
    assert_eq!(job["attempt"], 2);
    assert_eq!(
        iterations(&metric_rows(&url, &id)),
        (1..=16).collect::<Vec<u64>>()
    );
    // Only the second attempt finished the job.
    let finishes: Vec<Value> = event_kinds(&url, &id)
        .into_iter()
        .filter(|(k, _)| k == "succeeded")
        .map(|(_, d)| d["attempt"].clone())
        .collect();
    assert_eq!(finishes, [json!(2)]);
}

#[test]
fn several_workers_run_a_burst_of_jobs_exactly_once() {
    let dir = tempfile::tempdir().unwrap();
    let (_server, url) = serve(dir.path(), 0);
    let _workers: Vec<Proc> = (0..3).map(|_| worker_process(dir.path())).collect();
    let ids: Vec<String> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..4)
            .map(|_| {
                s.spawn(|| {
                    (0..4)
                        .map(|_| submit(&url, &small_job(1024)))
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        handles
            .into_iter()
            .flat_map(|h| h.join().unwrap())
            .collect()
    });
    assert_eq!(ids.len(), 16);
    for id in &ids {
        let job = wait_for(&url, id, |j| j["status"] == "succeeded", 180);
        assert_eq!(job["attempt"], 1, "{job}");
        let runs = event_kinds(&url, id)
            .iter()
            .filter(|(k, _)| k == "running")
            .count();
        assert_eq!(runs, 1, "job {id} ran {runs} times");
    }
}

fn create_key(dir: &Path, tenant: &str) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_gage"))
        .args(["keys", "create", "--tenant", tenant, "--database"])
        .arg(db_url(dir))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap().trim().to_string()
}

#[test]
fn tenants_see_only_their_own_jobs() {
    let dir = tempfile::tempdir().unwrap();
    let key_a = create_key(dir.path(), "a");
    let key_b = create_key(dir.path(), "b");
    assert!(key_a.starts_with("gage_") && key_a != key_b);
    let (_server, url) = serve(dir.path(), 0);
    let auth = |k: &str| format!("Bearer {k}");
    let (a, b) = (auth(&key_a), auth(&key_b));
    let spec = small_job(1000).to_string();
    let (status, _, job) = call_with(
        "POST",
        &format!("{url}/v1/jobs"),
        Some(&spec),
        &[("authorization", &a)],
    );
    assert_eq!(status, 201, "{job}");
    let id = job["id"].as_str().unwrap();
    let as_tenant = |method: &str, path: &str, auth: &str| {
        call_with(
            method,
            &format!("{url}{path}"),
            None,
            &[("authorization", auth)],
        )
    };
    for path in [
        format!("/v1/jobs/{id}"),
        format!("/v1/jobs/{id}/metrics"),
        format!("/v1/jobs/{id}/events"),
    ] {
        assert_eq!(
            as_tenant("GET", &path, &b).0,
            404,
            "tenant b reached {path}"
        );
        assert_eq!(
            as_tenant("GET", &path, &a).0,
            200,
            "tenant a could not reach {path}"
        );
    }
    // The policy resources too: not found for b, not ready (the job has not run) for a.
    for path in [
        format!("/v1/jobs/{id}/policy"),
        format!("/v1/jobs/{id}/policy.wasm"),
    ] {
        assert_eq!(
            as_tenant("GET", &path, &b).0,
            404,
            "tenant b reached {path}"
        );
        assert_eq!(as_tenant("GET", &path, &a).0, 409, "{path}");
    }
    assert_eq!(as_tenant("POST", &format!("/v1/jobs/{id}/act"), &b).0, 404);
    let cancel = format!("/v1/jobs/{id}/cancel");
    assert_eq!(as_tenant("POST", &cancel, &b).0, 404);
    let (_, _, list_b) = as_tenant("GET", "/v1/jobs", &b);
    assert_eq!(list_b["jobs"].as_array().unwrap().len(), 0);
    let (status, ct, _) = call("GET", &format!("{url}/v1/jobs/{id}"), None);
    assert_eq!((status, ct.as_str()), (401, "application/problem+json"));
    assert_eq!(
        as_tenant("GET", &format!("/v1/jobs/{id}"), "Bearer gage_wrong").0,
        401
    );
    assert_eq!(as_tenant("POST", &cancel, &a).0, 202);
}

#[test]
fn a_server_without_keys_refuses_a_public_address() {
    let dir = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_gage"))
        .args([
            "serve",
            "--listen",
            "0.0.0.0:0",
            "--workers",
            "0",
            "--database",
        ])
        .arg(db_url(dir.path()))
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("without API keys"));
}

#[test]
fn an_idempotency_key_replays_the_original_job() {
    let dir = tempfile::tempdir().unwrap();
    let (_server, url) = serve(dir.path(), 0);
    let jobs = format!("{url}/v1/jobs");
    let spec = small_job(1000).to_string();
    let key = [("idempotency-key", "job-1")];
    let (s1, _, j1) = call_with("POST", &jobs, Some(&spec), &key);
    let (s2, _, j2) = call_with("POST", &jobs, Some(&spec), &key);
    assert_eq!((s1, s2), (201, 201));
    assert_eq!(j1["id"], j2["id"]);
    let other = small_job(2000).to_string();
    let (s3, _, p) = call_with("POST", &jobs, Some(&other), &key);
    assert_eq!(s3, 422, "{p}");
    assert_eq!(p["errors"][0]["field"], "Idempotency-Key");
    let (_, _, list) = call("GET", &jobs, None);
    assert_eq!(list["jobs"].as_array().unwrap().len(), 1);
}

/// (id, event, data) of each event in an SSE body.
fn sse_events(body: &str) -> Vec<(Option<i64>, String, String)> {
    body.split("\n\n")
        .filter(|block| !block.trim().is_empty())
        .filter_map(|block| {
            let (mut id, mut event, mut data) = (None, None, String::new());
            for line in block.lines() {
                if let Some(v) = line
                    .strip_prefix("id: ")
                    .or_else(|| line.strip_prefix("id:"))
                {
                    id = v.trim().parse().ok();
                } else if let Some(v) = line
                    .strip_prefix("event: ")
                    .or_else(|| line.strip_prefix("event:"))
                {
                    event = Some(v.trim().to_string());
                } else if let Some(v) = line
                    .strip_prefix("data: ")
                    .or_else(|| line.strip_prefix("data:"))
                {
                    data.push_str(v);
                }
            }
            event.map(|e| (id, e, data))
        })
        .collect()
}

#[test]
fn the_event_stream_reports_progress_and_ends_with_done_and_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let (_server, url) = serve(dir.path(), 1);
    let id = submit(&url, &small_job(4096));
    let stream = format!("{url}/v1/jobs/{id}/events/stream");
    let (status, ct, body) = call("GET", &stream, None);
    assert_eq!(status, 200);
    assert!(ct.starts_with("text/event-stream"), "{ct}");
    let events = sse_events(body.as_str().unwrap());
    let kinds: Vec<&str> = events.iter().map(|(_, k, _)| k.as_str()).collect();
    let states: Vec<&str> = kinds.iter().copied().filter(|k| *k != "progress").collect();
    assert_eq!(
        states,
        ["queued", "running", "succeeded", "done"],
        "{kinds:?}"
    );
    assert!(kinds.contains(&"progress"));
    // Resuming after the first event replays nothing up to it.
    let first = events[0].0.unwrap();
    let (_, _, again) = call_with(
        "GET",
        &stream,
        None,
        &[("last-event-id", &first.to_string())],
    );
    let resumed: Vec<String> = sse_events(again.as_str().unwrap())
        .into_iter()
        .filter(|(_, k, _)| k != "progress")
        .map(|(_, k, _)| k)
        .collect();
    assert_eq!(resumed, ["running", "succeeded", "done"]);
    // Another tenant's (here: a missing) job has no stream.
    let (status, _, _) = call("GET", &format!("{url}/v1/jobs/nope/events/stream"), None);
    assert_eq!(status, 404);
}

#[test]
fn sigterm_checkpoints_running_jobs_and_requeues_them() {
    let dir = tempfile::tempdir().unwrap();
    let (mut server, url) = serve(dir.path(), 1);
    let id = submit(&url, &small_job(10_000_000));
    let start = Instant::now();
    while metric_rows(&url, &id).len() < 3 {
        assert!(start.elapsed() < Duration::from_secs(120), "no progress");
        std::thread::sleep(Duration::from_millis(50));
    }
    signal(&server, "-TERM");
    let exit = server.0.wait().unwrap();
    assert!(exit.success(), "{exit:?}");
    let (_again, url) = serve(dir.path(), 0);
    let (_, _, job) = call("GET", &format!("{url}/v1/jobs/{id}"), None);
    assert_eq!(job["status"], "queued", "{job}");
    let events = event_kinds(&url, &id);
    let (kind, detail) = events.last().unwrap();
    assert_eq!(
        (kind.as_str(), &detail["reason"]),
        ("requeued", &json!("shutdown"))
    );
}

/// (method, path) of every operation in openapi.yaml: paths sit at two spaces under
/// `paths:`, their methods at four.
fn documented_operations(doc: &str) -> Vec<(String, String)> {
    let mut ops = Vec::new();
    let mut in_paths = false;
    let mut path = String::new();
    for line in doc.lines() {
        if !line.starts_with(' ') {
            in_paths = line == "paths:";
            continue;
        }
        if !in_paths {
            continue;
        }
        if let Some(p) = line.strip_prefix("  /") {
            path = format!("/{}", p.trim_end_matches(':'));
        } else if let Some(m) = line.strip_prefix("    ") {
            let m = m.trim_end_matches(':');
            if ["get", "post", "put", "delete", "patch"].contains(&m) {
                ops.push((m.to_uppercase(), path.clone()));
            }
        }
    }
    ops
}

/// Property names of a schema under `components/schemas` (six-space `properties:`,
/// eight-space names).
fn schema_properties(doc: &str, schema: &str) -> Vec<String> {
    let start = doc
        .find(&format!("\n    {schema}:\n"))
        .unwrap_or_else(|| panic!("no schema {schema}"));
    let mut names = Vec::new();
    let mut in_props = false;
    for line in doc[start + 1..].lines().skip(1) {
        if !line.starts_with("      ") {
            break;
        }
        if line == "      properties:" {
            in_props = true;
        } else if in_props {
            if let Some(rest) = line.strip_prefix("        ") {
                if !rest.starts_with(' ') {
                    names.push(rest.split(':').next().unwrap().to_string());
                }
            } else {
                in_props = false;
            }
        }
    }
    names
}

#[test]
fn the_served_openapi_document_matches_the_code() {
    let committed =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/openapi.yaml")).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let (_server, url) = serve(dir.path(), 0);
    let (status, _, served) = call("GET", &format!("{url}/openapi.yaml"), None);
    assert_eq!(status, 200);
    assert_eq!(
        served.as_str().unwrap(),
        committed,
        "the served document is the committed one"
    );

    // Every documented operation is routed (a cancelled job, so that its stream ends).
    let id = submit(&url, &small_job(1000));
    call("POST", &format!("{url}/v1/jobs/{id}/cancel"), None);
    let ops = documented_operations(&committed);
    assert!(ops.len() >= 16, "{ops:?}");
    for (method, path) in &ops {
        let concrete = path.replace("{id}", &id).replace("{name}", "pendulum");
        let body = match (method.as_str(), path.as_str()) {
            ("POST", "/v1/jobs") => Some(small_job(10).to_string()),
            ("POST", "/v1/jobs/{id}/act") => Some(r#"{"observations": [[0, 0, 0]]}"#.into()),
            _ => None,
        };
        let (status, _, resp) = call(method, &format!("{url}{concrete}"), body.as_deref());
        let fallback = status == 404 && resp["detail"] == "no such route";
        assert!(
            !fallback && status != 405,
            "{method} {path} is documented but not routed: {status}"
        );
    }

    // The JobSpec schema lists exactly the fields the spec type (de)serializes.
    let spec: Value = serde_json::to_value(
        engine::spec::JobSpec::from_json(
            r#"{"task": "pendulum", "total_steps": 1, "goal": {"source": "goal_terms"},
                "task_params": {"episode_length": 5}}"#,
        )
        .unwrap(),
    )
    .unwrap();
    let mut fields: Vec<String> = spec.as_object().unwrap().keys().cloned().collect();
    let mut documented = schema_properties(&committed, "JobSpec");
    fields.sort();
    documented.sort();
    assert_eq!(documented, fields);
    let (_, _, job) = call("GET", &format!("{url}/v1/jobs/{id}"), None);
    let mut job_fields: Vec<String> = job.as_object().unwrap().keys().cloned().collect();
    let mut job_documented = schema_properties(&committed, "Job");
    job_fields.sort();
    job_documented.sort();
    assert_eq!(job_documented, job_fields);
}

/// A virtual environment with openapi-python-client (made on first use), or `None`
/// where Python is missing.
fn python_venv() -> Option<std::path::PathBuf> {
    let venv = Path::new(env!("CARGO_MANIFEST_DIR")).join("target/py-venv");
    let generator = venv.join("bin/openapi-python-client");
    if generator.exists() {
        return Some(venv);
    }
    if Command::new("python3").arg("--version").output().is_err() {
        return None;
    }
    let ok = Command::new("python3")
        .arg("-m")
        .arg("venv")
        .arg(&venv)
        .status()
        .unwrap()
        .success();
    assert!(ok, "python3 -m venv failed");
    let ok = Command::new(venv.join("bin/pip"))
        .args(["install", "--quiet", "openapi-python-client"])
        .status()
        .unwrap()
        .success();
    assert!(ok, "pip install openapi-python-client failed");
    Some(venv)
}

#[test]
fn a_client_generated_from_openapi_yaml_submits_and_reads_a_job() {
    let Some(venv) = python_venv() else {
        assert!(std::env::var_os("CI").is_none(), "CI must have Python");
        eprintln!("SKIPPED: python3 is not installed, so the generated client cannot run");
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let generated = dir.path().join("client");
    let root = env!("CARGO_MANIFEST_DIR");
    let out = Command::new(venv.join("bin/openapi-python-client"))
        .args(["generate", "--path"])
        .arg(Path::new(root).join("openapi.yaml"))
        .arg("--output-path")
        .arg(&generated)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "generation failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let (_server, url) = serve(dir.path(), 0);
    let out = Command::new(venv.join("bin/python"))
        .arg(Path::new(root).join("tests/python/client_roundtrip.py"))
        .arg(&url)
        .env("PYTHONPATH", &generated)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.starts_with("ok "), "{stdout}");
}

/// (status, headers, body bytes) of a GET.
fn get_bytes(url: &str, headers: &[(&str, &str)]) -> (u16, ureq::http::HeaderMap, Vec<u8>) {
    let mut r = agent().get(url);
    for (k, v) in headers {
        r = r.header(*k, *v);
    }
    let mut resp = r.call().expect("the server answers");
    let body = resp
        .body_mut()
        .with_config()
        .limit(50 << 20)
        .read_to_vec()
        .unwrap_or_default();
    (resp.status().as_u16(), resp.headers().clone(), body)
}

fn header(h: &ureq::http::HeaderMap, name: &str) -> String {
    h.get(name)
        .and_then(|v| v.to_str().ok())
        .unwrap_or("")
        .to_string()
}

#[test]
fn a_succeeded_job_serves_its_policy_module_and_acts_in_the_sandbox() {
    let dir = tempfile::tempdir().unwrap();
    let (_server, url) = serve(dir.path(), 1);
    let id = submit(&url, &small_job(2048));
    wait_for(&url, &id, |j| j["status"] == "succeeded", 120);

    let wasm_url = format!("{url}/v1/jobs/{id}/policy.wasm");
    let (status, h, wasm) = get_bytes(&wasm_url, &[]);
    assert_eq!(status, 200);
    assert_eq!(header(&h, "content-type"), "application/wasm");
    assert!(header(&h, "content-disposition").starts_with("attachment; filename="));
    assert!(wasm.starts_with(b"\0asm"));
    let etag = header(&h, "etag");
    let (status, _, body) = get_bytes(&wasm_url, &[("if-none-match", &etag)]);
    assert_eq!((status, body.len()), (304, 0));

    let (status, _, meta) = call("GET", &format!("{url}/v1/jobs/{id}/policy"), None);
    assert_eq!(status, 200, "{meta}");
    assert_eq!(format!("\"{}\"", meta["sha256"].as_str().unwrap()), etag);
    assert_eq!(meta["size_bytes"], wasm.len());
    assert_eq!(meta["metadata"]["task"], "pendulum");
    assert_eq!(meta["metadata"]["action_space"]["type"], "continuous");
    assert_eq!(meta["metadata"]["job_id"], id.as_str());
    assert_eq!(meta["metadata"]["abi_version"], 1);
    let openapi =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/openapi.yaml")).unwrap();
    let mut keys: Vec<String> = meta.as_object().unwrap().keys().cloned().collect();
    let mut documented = schema_properties(&openapi, "PolicyInfo");
    keys.sort();
    documented.sort();
    assert_eq!(keys, documented, "PolicyInfo in openapi.yaml");

    // The service's actions are the downloaded module's, run locally.
    let file = dir.path().join("policy.wasm");
    std::fs::write(&file, &wasm).unwrap();
    let obs = json!([[1.0, 0.0, 0.5], [0.0, -1.0, -2.0], [0.6, 0.8, 7.5]]);
    let act = |body: Value| {
        call(
            "POST",
            &format!("{url}/v1/jobs/{id}/act"),
            Some(&body.to_string()),
        )
    };
    let (status, _, served) = act(json!({"observations": obs}));
    assert_eq!(status, 200, "{served}");
    let local = Command::new(env!("CARGO_BIN_EXE_gage"))
        .args(["policy", "act"])
        .arg(&file)
        .args(["--obs", &obs.to_string()])
        .output()
        .unwrap();
    assert!(
        local.status.success(),
        "{}",
        String::from_utf8_lossy(&local.stderr)
    );
    let local: Value = serde_json::from_slice(&local.stdout).unwrap();
    assert_eq!(
        action_bits(&served["actions"]),
        action_bits(&local["actions"])
    );

    let stochastic = |seed: u64| {
        let (status, _, v) = act(json!({"observations": obs, "mode": "stochastic", "seed": seed}));
        assert_eq!(status, 200, "{v}");
        v["actions"].clone()
    };
    assert_eq!(stochastic(3), stochastic(3));
    assert_ne!(stochastic(3), stochastic(4));

    // Bad requests name the field.
    let (status, ct, p) = act(json!({"observations": [[1.0, 0.0, 0.5], [1.0]]}));
    assert_eq!(
        (status, ct.as_str()),
        (422, "application/problem+json"),
        "{p}"
    );
    assert_eq!(p["errors"][0]["field"], "observations[1]");
    let (status, _, p) = act(json!({"observations": obs, "goal_achievement": 2.0}));
    assert_eq!(status, 422);
    assert_eq!(p["errors"][0]["field"], "goal_achievement");
    let (status, ct, p) = act(json!({"observations": [[1.0, 0.0, 0.5], [1e39, 0.0, 0.0]]}));
    assert_eq!(
        (status, ct.as_str()),
        (422, "application/problem+json"),
        "{p}"
    );
    // JSON cannot carry NaN or infinity, and a number beyond f32 is refused while parsing.
    assert!(
        p["detail"].as_str().unwrap().contains("observations[1][0]"),
        "{p}"
    );
    let (status, _, _) = act(json!({"observations": []}));
    assert_eq!(status, 422);
    let (status, _, _) = act(json!({"observations": obs, "mode": "greedy"}));
    assert_eq!(status, 422);

    // Any checkpoint compiles on request.
    let (status, h, ck) = get_bytes(&format!("{wasm_url}?source=checkpoint"), &[]);
    assert_eq!(status, 200);
    assert_eq!(header(&h, "content-type"), "application/wasm");
    assert!(ck.starts_with(b"\0asm"));
    let (status, _, p) = call("GET", &format!("{wasm_url}?source=latest"), None);
    assert_eq!(
        (status, p["errors"][0]["field"].as_str()),
        (422, Some("source"))
    );
    let missing = format!("{url}/v1/jobs/00000000-0000-0000-0000-000000000000/policy.wasm");
    assert_eq!(get_bytes(&missing, &[]).0, 404);
}

#[test]
fn an_iteration_longer_than_the_lease_keeps_it() {
    // SAC logs once per 2000 env steps here: each iteration takes several 2 s leases. A
    // second worker reaps expired leases, so a lease renewed only between iterations
    // would be taken over.
    let dir = tempfile::tempdir().unwrap();
    let (_server, url) = serve(dir.path(), 2);
    let spec = json!({
        "task": "pendulum",
        "algorithm": "sac",
        "total_steps": 4000,
        "seed": 3,
        "num_envs": 1,
        "sac": {"actor_hidden": [64, 64], "critic_hidden": [64, 64],
                "learning_starts": 1000, "log_every": 2000}
    });
    let id = submit(&url, &spec);
    let job = wait_for(&url, &id, |j| j["status"] == "succeeded", 180);
    let kinds: Vec<String> = event_kinds(&url, &id).into_iter().map(|(k, _)| k).collect();
    assert_eq!(kinds, ["queued", "running", "succeeded"], "{job}");
    assert_eq!(job["attempt"], 1);
}

#[test]
fn a_database_locked_past_the_busy_timeout_does_not_stop_a_worker() {
    if Command::new("python3").arg("--version").output().is_err() {
        assert!(std::env::var_os("CI").is_none(), "CI must have python3");
        eprintln!("SKIPPED: python3 is not installed here");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let (_server, url) = serve(dir.path(), 0);
    let mut worker = worker_process(dir.path());
    std::thread::sleep(Duration::from_millis(500));
    // Another process holds the write lock for longer than the 10 s busy timeout: the
    // worker's next writes fail with "database is locked".
    let lock = "import sqlite3, sys, time\n\
                c = sqlite3.connect(sys.argv[1], isolation_level=None)\n\
                c.execute('BEGIN EXCLUSIVE')\n\
                time.sleep(12)\n\
                c.execute('COMMIT')\n";
    let status = Command::new("python3")
        .args(["-c", lock])
        .arg(dir.path().join("gage.db"))
        .status()
        .unwrap();
    assert!(status.success());
    assert!(worker.0.try_wait().unwrap().is_none(), "the worker exited");
    let id = submit(&url, &small_job(1024));
    wait_for(&url, &id, |j| j["status"] == "succeeded", 60);
}
