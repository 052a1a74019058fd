//! The service inside the test process: the router on a temporary SQLite store, embedded
//! workers on the same store, requests without a socket, and waits on a job's state.
// Each test crate that includes this module uses a part of it.
#![allow(dead_code)]

use std::future::IntoFuture;
use std::path::Path;
use std::sync::Once;
use std::time::{Duration, Instant};

use axum::body::Body;
use axum::http::{HeaderMap, Request};
use axum::Router;
use engine::train::MetricsRow;
use jobs::limits::Limits;
use jobs::store::{Event, Job, Store};
use serde_json::{json, Value};
use tokio::sync::watch;
use tower::ServiceExt;
use worker::RunnerConfig;

/// The lease of every worker in the tests, embedded or a process: short, so that a lost
/// worker's job is taken over within seconds.
pub const LEASE: Duration = Duration::from_secs(2);
/// Iterations between checkpoints, so that a job of a few iterations has several.
pub const CHECKPOINT_EVERY: u64 = 2;

pub struct App {
    pub store: Store,
    router: Router,
    stop: watch::Sender<bool>,
    /// The embedded workers' tasks, for waiting until they have stopped.
    workers: std::sync::Mutex<Vec<tokio::task::JoinHandle<()>>>,
    dir: tempfile::TempDir,
    database: String,
}

impl App {
    /// A new store with the router on it and `workers` embedded workers.
    pub async fn start(workers: usize) -> App {
        Self::start_with(workers, Limits::default()).await
    }

    /// The same, with the server held to `limits`.
    pub async fn start_with(workers: usize, limits: Limits) -> App {
        size_thread_pools();
        let dir = tempfile::tempdir().unwrap();
        // SQLite in `dir`, or a fresh PostgreSQL database when the run names a server.
        let database = jobs::scratch::database(dir.path()).await.unwrap();
        let store = Store::open(&database).await.unwrap();
        let state = server::AppState::new(store.clone(), limits).unwrap();
        let (stop, shutdown) = watch::channel(false);
        let mut handles = Vec::new();
        for i in 0..workers {
            let cfg = RunnerConfig {
                name: format!("embedded-{i}"),
                lease: LEASE,
                checkpoint_every: CHECKPOINT_EVERY,
                ..RunnerConfig::default()
            };
            handles.push(tokio::spawn(worker::run(
                store.clone(),
                cfg,
                shutdown.clone(),
            )));
        }
        App {
            store,
            router: server::router(state),
            stop,
            workers: std::sync::Mutex::new(handles),
            dir,
            database,
        }
    }

    /// The test's scratch directory (which holds the database when it is SQLite).
    pub fn dir(&self) -> &Path {
        self.dir.path()
    }

    /// The database URL, for `gage` processes on the same store.
    pub fn database(&self) -> String {
        self.database.clone()
    }

    pub async fn send(&self, req: Request<Body>) -> Reply {
        let resp = self.router.clone().oneshot(req).await.unwrap();
        let status = resp.status().as_u16();
        let headers = resp.headers().clone();
        let body = axum::body::to_bytes(resp.into_body(), usize::MAX)
            .await
            .unwrap();
        Reply {
            status,
            headers,
            body: body.to_vec(),
        }
    }

    pub async fn get(&self, path: &str) -> Reply {
        self.send(request("GET", path, &[], None)).await
    }

    pub async fn post(&self, path: &str, body: &Value) -> Reply {
        self.send(request("POST", path, &[], Some(&body.to_string())))
            .await
    }

    pub async fn cancel(&self, id: &str) -> Reply {
        let path = format!("/v1/jobs/{id}/cancel");
        self.send(request("POST", &path, &[], None)).await
    }

    /// Serves the router on an ephemeral loopback port, for a client in another process;
    /// returns the base URL.
    pub async fn listen(&self) -> String {
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let url = format!("http://{}", listener.local_addr().unwrap());
        tokio::spawn(axum::serve(listener, self.router.clone()).into_future());
        url
    }

    /// Submits a job through the API; returns its id.
    pub async fn submit(&self, spec: &Value) -> String {
        let reply = self.post("/v1/jobs", spec).await;
        assert_eq!(reply.status, 201, "{}", reply.text());
        reply.json()["id"].as_str().unwrap().to_string()
    }

    /// The same with an API key.
    pub async fn submit_as(&self, spec: &Value, key: &str) -> String {
        let auth = format!("Bearer {key}");
        let body = spec.to_string();
        let reply = self
            .send(request(
                "POST",
                "/v1/jobs",
                &[("authorization", &auth)],
                Some(&body),
            ))
            .await;
        assert_eq!(reply.status, 201, "{}", reply.text());
        reply.json()["id"].as_str().unwrap().to_string()
    }

    /// The job as the store has it (the tests run without keys: one open tenant).
    pub async fn job(&self, id: &str) -> Job {
        self.store
            .get_job(server::OPEN_TENANT, id)
            .await
            .unwrap()
            .unwrap_or_else(|| panic!("no job {id}"))
    }

    /// Polls the job until `done` holds of it, failing after `secs` seconds.
    pub async fn wait_for(&self, id: &str, done: impl Fn(&Job) -> bool, secs: u64) -> Job {
        let deadline = Instant::now() + Duration::from_secs(secs);
        loop {
            let job = self.job(id).await;
            if done(&job) {
                return job;
            }
            assert!(Instant::now() < deadline, "timed out; job: {job:?}");
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    }

    /// Polls until the job has logged at least `n` metric rows.
    pub async fn wait_for_rows(&self, id: &str, n: usize, secs: u64) {
        let deadline = Instant::now() + Duration::from_secs(secs);
        while self.metric_rows(id).await.len() < n {
            assert!(
                Instant::now() < deadline,
                "no progress: {:?}",
                self.job(id).await
            );
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    }

    pub async fn metric_rows(&self, id: &str) -> Vec<MetricsRow> {
        self.store.metrics(id, -1, 10_000).await.unwrap()
    }

    /// The `iteration` column of the job's metric rows.
    pub async fn iterations(&self, id: &str) -> Vec<u64> {
        self.metric_rows(id)
            .await
            .iter()
            .map(|r| r.get("iteration").unwrap() as u64)
            .collect()
    }

    pub async fn events(&self, id: &str) -> Vec<Event> {
        self.store.events(id, 0, 1000).await.unwrap()
    }

    /// Tells the embedded workers to stop and waits until they have (they finish what
    /// they hold first), for at most a minute.
    pub async fn stop_workers(&self) {
        let _ = self.stop.send(true);
        let handles = std::mem::take(&mut *self.workers.lock().unwrap());
        for h in handles {
            tokio::time::timeout(Duration::from_secs(60), h)
                .await
                .expect("a worker stops within a minute")
                .expect("a worker's task ends without a panic");
        }
    }

    pub async fn event_kinds(&self, id: &str) -> Vec<String> {
        self.events(id).await.into_iter().map(|e| e.kind).collect()
    }
}

impl Drop for App {
    /// Embedded workers pause their jobs and stop.
    fn drop(&mut self) {
        let _ = self.stop.send(true);
    }
}

// Embedded workers train in this process: the allocator `gage` trains with.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// Sizes the thread pool of this process as `gage --threads 2` does, before anything in it
/// trains: two threads step the environments and run the networks' batches.
fn size_thread_pools() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build_global()
            .expect("nothing used rayon before the first App");
    });
}

/// A response, read whole.
pub struct Reply {
    pub status: u16,
    pub headers: HeaderMap,
    pub body: Vec<u8>,
}

impl Reply {
    pub fn text(&self) -> &str {
        std::str::from_utf8(&self.body).unwrap()
    }

    pub fn json(&self) -> Value {
        serde_json::from_slice(&self.body)
            .unwrap_or_else(|e| panic!("{e}: {} {}", self.status, self.text()))
    }

    /// A header's value, empty when absent.
    pub fn header(&self, name: &str) -> &str {
        self.headers.get(name).map_or("", |v| v.to_str().unwrap())
    }

    pub fn content_type(&self) -> &str {
        self.header("content-type")
    }
}

/// A request; a body is sent as JSON.
pub fn request(
    method: &str,
    path: &str,
    headers: &[(&str, &str)],
    body: Option<&str>,
) -> Request<Body> {
    let mut r = Request::builder().method(method).uri(path);
    if body.is_some() {
        r = r.header("content-type", "application/json");
    }
    for (k, v) in headers {
        r = r.header(*k, *v);
    }
    r.body(body.map_or_else(Body::empty, |b| Body::from(b.to_string())))
        .unwrap()
}

/// A pendulum job of 1024 env steps per iteration.
pub fn small_job(total_steps: u64) -> Value {
    json!({
        "task": "pendulum",
        "total_steps": total_steps,
        "seed": 4,
        "num_envs": 8,
        "ppo": {"num_steps_per_env": 128, "actor_hidden": [32, 32], "critic_hidden": [32, 32]}
    })
}

/// A sled on a slide along x with a hinged pole on top (a mesh), a motor on each, on a
/// floor: `tests/fixtures/sled.xml` and the mesh it names.
pub const SLED: &str = include_str!("../fixtures/sled.xml");
pub const POLE_OBJ: &str = include_str!("../fixtures/meshes/pole.obj");

const BOUNDARY: &str = "gage-test-boundary-7f3a";

/// A multipart/form-data upload to `POST /v1/models` of `parts`: (part name, filename,
/// content).
pub fn upload_model(parts: &[(&str, &str, Vec<u8>)], auth: Option<&str>) -> Request<Body> {
    let mut body = Vec::new();
    for (name, filename, content) in parts {
        body.extend_from_slice(
            format!(
                "--{BOUNDARY}\r\ncontent-disposition: form-data; name=\"{name}\"; filename=\"{filename}\"\r\ncontent-type: application/octet-stream\r\n\r\n"
            )
            .as_bytes(),
        );
        body.extend_from_slice(content);
        body.extend_from_slice(b"\r\n");
    }
    body.extend_from_slice(format!("--{BOUNDARY}--\r\n").as_bytes());
    let mut r = Request::builder().method("POST").uri("/v1/models").header(
        "content-type",
        format!("multipart/form-data; boundary={BOUNDARY}"),
    );
    if let Some(a) = auth {
        r = r.header("authorization", a);
    }
    r.body(Body::from(body)).unwrap()
}

/// The sled's description and its mesh, as an upload's parts.
pub fn sled_parts() -> Vec<(&'static str, &'static str, Vec<u8>)> {
    vec![
        ("model", "sled.xml", SLED.as_bytes().to_vec()),
        ("file", "meshes/pole.obj", POLE_OBJ.as_bytes().to_vec()),
    ]
}
