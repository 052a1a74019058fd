//! What needs real processes: `gage worker` processes killed, stopped and sharing one
//! SQLite file with the API in the test process; `gage serve` stopped with SIGTERM and
//! asked to listen on a public address; a database locked by another process; the
//! Python client generated from openapi.yaml; schemathesis against a served API.

use std::collections::HashMap;
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use jobs::store::{Job, Status};
use rand::Rng;
use serde_json::{json, Value};

mod app;
mod common;

use app::{small_job, App, CHECKPOINT_EVERY, LEASE};
use common::{gage, require, sse_events};

/// A child process, killed when the test ends however it ends.
struct Proc(Child);

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// `gage <command> --database <the app's> <runner flags>`, without output.
fn spawn_gage(command: &[&str], app: &App) -> Proc {
    let child = Command::new(env!("CARGO_BIN_EXE_gage"))
        .args(["--threads", "2"])
        .args(command)
        .args(["--database", &app.database()])
        .args(["--lease-seconds", &LEASE.as_secs().to_string()])
        .args(["--checkpoint-every", &CHECKPOINT_EVERY.to_string()])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("gage starts");
    Proc(child)
}

fn worker_process(app: &App) -> Proc {
    spawn_gage(&["worker"], app)
}

fn signal(p: &Proc, sig: &str) {
    let ok = Command::new("kill")
        .args([sig, &p.0.id().to_string()])
        .status()
        .unwrap()
        .success();
    assert!(ok, "kill {sig}");
}

/// Runs a command off the async runtime, which goes on serving while it runs.
async fn output(mut command: Command) -> Output {
    tokio::task::spawn_blocking(move || command.output().expect("the command runs"))
        .await
        .unwrap()
}

fn succeeded(job: &Job) -> bool {
    job.status == Status::Succeeded
}

#[tokio::test(flavor = "multi_thread")]
async fn a_killed_worker_loses_only_the_work_since_its_checkpoint() {
    let app = App::start(0).await;
    // 12 iterations of 1024 steps; checkpoints every 2.
    let id = app.submit(&small_job(12 * 1024)).await;
    let mut first = worker_process(&app);
    app.wait_for_rows(&id, 5, 120).await;
    first.0.kill().unwrap(); // SIGKILL
    first.0.wait().unwrap();
    let _second = worker_process(&app);
    let job = app.wait_for(&id, succeeded, 180).await;
    assert_eq!(job.attempt, 2);
    assert_eq!(
        app.iterations(&id).await,
        (1..=12).collect::<Vec<u64>>(),
        "gap-free, duplicate-free"
    );
    let kinds = app.event_kinds(&id).await;
    assert!(
        kinds.iter().any(|k| k == "requeued") && kinds.iter().any(|k| k == "resumed"),
        "{kinds:?}"
    );
}

#[tokio::test(flavor = "multi_thread")]
async fn a_stopped_worker_past_its_lease_writes_nothing_more() {
    let app = App::start(0).await;
    let id = app.submit(&small_job(16 * 1024)).await;
    let first = worker_process(&app);
    app.wait_for_rows(&id, 3, 120).await;
    signal(&first, "-STOP");
    let _second = worker_process(&app);
    app.wait_for(&id, |j| j.attempt == 2, 60).await;
    signal(&first, "-CONT");
    let job = app.wait_for(&id, succeeded, 180).await;
    assert_eq!(job.attempt, 2);
    assert_eq!(app.iterations(&id).await, (1..=16).collect::<Vec<u64>>());
    // Only the second attempt finished the job.
    let finishes: Vec<_> = app
        .events(&id)
        .await
        .into_iter()
        .filter(|e| e.kind == "succeeded")
        .map(|e| e.detail["attempt"].clone())
        .collect();
    assert_eq!(finishes, [json!(2)]);
}

#[tokio::test(flavor = "multi_thread")]
async fn several_workers_run_a_burst_of_jobs_exactly_once() {
    let app = App::start(0).await;
    let _workers: Vec<Proc> = (0..3).map(|_| worker_process(&app)).collect();
    // Four clients submit four jobs each, at once.
    let app = &app;
    let burst = move || async move {
        let mut ids = Vec::new();
        for _ in 0..4 {
            ids.push(app.submit(&small_job(1024)).await);
        }
        ids
    };
    let (a, b, c, d) = tokio::join!(burst(), burst(), burst(), burst());
    let ids = [a, b, c, d].concat();
    assert_eq!(ids.len(), 16);
    for id in &ids {
        let job = app.wait_for(id, succeeded, 180).await;
        assert_eq!(job.attempt, 1, "{job:?}");
        let kinds = app.event_kinds(id).await;
        let runs = kinds.iter().filter(|k| *k == "running").count();
        assert_eq!(runs, 1, "job {id} ran {runs} times");
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn sigterm_checkpoints_running_jobs_and_requeues_them() {
    let app = App::start(0).await;
    let id = app.submit(&small_job(10_000_000)).await;
    let mut server = spawn_gage(
        &["serve", "--listen", "127.0.0.1:0", "--workers", "1"],
        &app,
    );
    app.wait_for_rows(&id, 3, 120).await;
    signal(&server, "-TERM");
    let exit = server.0.wait().unwrap();
    assert!(exit.success(), "{exit:?}");
    let job = app.job(&id).await;
    assert_eq!(job.status, Status::Queued, "{job:?}");
    let events = app.events(&id).await;
    let last = events.last().unwrap();
    assert_eq!(
        (last.kind.as_str(), &last.detail["reason"]),
        ("requeued", &json!("shutdown"))
    );
}

#[tokio::test]
async fn a_server_without_keys_refuses_a_public_address() {
    let dir = tempfile::tempdir().unwrap();
    let database = jobs::scratch::database(dir.path()).await.unwrap();
    let serve = [
        "serve",
        "--listen",
        "0.0.0.0:0",
        "--workers",
        "0",
        "--database",
        &database,
    ];
    let refused = gage(&serve);
    assert!(!refused.status.success());
    assert!(String::from_utf8_lossy(&refused.stderr).contains("without API keys"));
    // With a key, made by `gage keys create`, it listens there.
    let created = gage(&["keys", "create", "--tenant", "a", "--database", &database]);
    assert!(
        created.status.success(),
        "{}",
        String::from_utf8_lossy(&created.stderr)
    );
    let key = String::from_utf8(created.stdout).unwrap();
    assert!(key.trim().starts_with("gage_"), "{key}");
    let (_server, host) = serve_process(&database, "0.0.0.0:0");
    assert!(host.starts_with("0.0.0.0:"), "{host}");
}

#[tokio::test(flavor = "multi_thread")]
async fn a_database_locked_past_the_busy_timeout_does_not_stop_a_worker() {
    require("python3");
    assert!(
        !jobs::scratch::on_postgres(),
        "SQLite's own test (it locks the SQLite file): run it without {}",
        jobs::scratch::ENV
    );
    let app = App::start(0).await;
    let mut worker = worker_process(&app);
    // The worker is up once it has run a job.
    let id = app.submit(&small_job(1024)).await;
    app.wait_for(&id, succeeded, 60).await;
    // Another process holds the write lock for longer than the 10 s busy timeout: the
    // worker's next writes fail with "database is locked".
    let lock = "import sqlite3, sys, time\n\
                c = sqlite3.connect(sys.argv[1], isolation_level=None)\n\
                c.execute('BEGIN EXCLUSIVE')\n\
                time.sleep(12)\n\
                c.execute('COMMIT')\n";
    let mut python = Command::new("python3");
    python.args(["-c", lock]).arg(app.dir().join("gage.db"));
    let locked = output(python).await;
    assert!(
        locked.status.success(),
        "{}",
        String::from_utf8_lossy(&locked.stderr)
    );
    assert!(worker.0.try_wait().unwrap().is_none(), "the worker exited");
    let id = app.submit(&small_job(1024)).await;
    app.wait_for(&id, succeeded, 60).await;
}

/// The virtual environment with openapi-python-client that scripts/test makes.
fn python_venv() -> PathBuf {
    let venv = Path::new(env!("CARGO_MANIFEST_DIR")).join("target/py-venv");
    assert!(
        venv.join("bin/openapi-python-client").exists(),
        "{} has no openapi-python-client: run scripts/test, which makes it",
        venv.display()
    );
    venv
}

#[tokio::test(flavor = "multi_thread")]
async fn a_client_generated_from_openapi_yaml_submits_and_reads_a_job_and_a_sweep() {
    let venv = python_venv();
    let app = App::start(0).await;
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let generated = app.dir().join("client");
    let mut generate = Command::new(venv.join("bin/openapi-python-client"));
    generate
        .args(["generate", "--path"])
        .arg(root.join("openapi.yaml"))
        .arg("--output-path")
        .arg(&generated);
    let out = output(generate).await;
    assert!(
        out.status.success(),
        "generation failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let url = app.listen().await;
    let mut client = Command::new(venv.join("bin/python"));
    client
        .arg(root.join("tests/python/client_roundtrip.py"))
        .arg(&url)
        .env("PYTHONPATH", &generated);
    let out = output(client).await;
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.starts_with("ok "), "{stdout}");
}

/// The project's Python client (`clients/python`) against a served API with a worker: its
/// quickstart trains a job and waits on its event stream, runs the policy under the
/// wasmtime package with actions equal to the server's `act` bit for bit, shows a refused
/// spec's field errors, pages through the jobs and runs a sweep; then its pytest file
/// checks errors, pages, evaluations, models and the policy's ABI on the same server.
#[tokio::test(flavor = "multi_thread")]
async fn the_python_client_runs_its_quickstart_and_its_tests_against_a_live_server() {
    let python = python_venv().join("bin/python");
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let client = root.join("clients/python");
    // scripts/test installs the client into the venv, which brings its dependencies.
    let mut installed = Command::new(&python);
    installed.args([
        "-c",
        "import gage_client, httpx, tqdm, wasmtime, pandas, pytest",
    ]);
    let out = output(installed).await;
    assert!(
        out.status.success(),
        "target/py-venv lacks the Python client or its dependencies: run scripts/test, \
         which installs clients/python into it: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let app = App::start(1).await;
    let url = app.listen().await;
    // The checkout's source goes first on the path: the copy installed by an earlier
    // scripts/test may be older than the code under test. Nothing is written into the
    // tree (no bytecode, no pytest cache).
    let python_in_tree = || {
        let mut command = Command::new(&python);
        command
            .current_dir(&client)
            .env("PYTHONPATH", client.join("src"))
            .env("PYTHONDONTWRITEBYTECODE", "1");
        command
    };
    let mut quickstart = python_in_tree();
    quickstart
        .arg(client.join("examples/quickstart.py"))
        .arg(&url);
    let out = output(quickstart).await;
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.lines().last().is_some_and(|l| l.starts_with("ok ")),
        "{stdout}"
    );
    // Without GAGE_URL the pytest file fails rather than skips: given it, its tests run.
    let mut pytest = python_in_tree();
    pytest
        .args(["-m", "pytest", "-q", "-p", "no:cacheprovider", "tests"])
        .env("GAGE_URL", &url);
    let out = output(pytest).await;
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success() && stdout.contains(" passed"),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// schemathesis (in `target/py-venv`, which scripts/test makes) against a real `gage
/// serve`: every check and every phase (its configuration, tests/schemathesis/, says
/// what it leaves out and why), first without keys, then with one; any failure fails.
#[tokio::test(flavor = "multi_thread")]
async fn the_api_holds_its_contract_under_schemathesis() {
    let st = python_venv().join("bin/st");
    assert!(
        st.exists(),
        "{} is missing: run scripts/test, which installs schemathesis",
        st.display()
    );
    let app = App::start(0).await;
    let (_server, host) = serve_process(&app.database(), "127.0.0.1:0");
    let url = format!("http://{host}");
    let database = app.database();
    let config = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/schemathesis/schemathesis.toml");
    let fuzz = |extra: &[&str]| {
        let out = Command::new(&st)
            .arg("--config-file")
            .arg(&config)
            .args(["run", &format!("{url}/openapi.yaml"), "--checks", "all"])
            .args([
                "--max-examples",
                "30",
                "--seed",
                "1",
                "--request-timeout",
                "10",
            ])
            .args(extra)
            .output()
            .expect("schemathesis runs");
        let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
        assert!(
            out.status.success(),
            "{stdout}{}",
            String::from_utf8_lossy(&out.stderr)
        );
        // The summary marks each phase: passed, failed or skipped.
        assert!(
            stdout.contains("✅ Stateful"),
            "the stateful phase ran and passed: {stdout}"
        );
    };
    fuzz(&[]);
    let created = gage(&[
        "keys",
        "create",
        "--tenant",
        "fuzz",
        "--database",
        &database,
    ]);
    let key = String::from_utf8(created.stdout)
        .unwrap()
        .trim()
        .to_string();
    // The server re-asks whether any key exists at most once a second: asked until it
    // refuses an anonymous request, for at most 10 s.
    let anonymous_status = || {
        let mut anonymous = std::net::TcpStream::connect(&host).unwrap();
        write!(
            anonymous,
            "GET /v1/jobs HTTP/1.1\r\nHost: {host}\r\nConnection: close\r\n\r\n"
        )
        .unwrap();
        let mut status = String::new();
        BufReader::new(anonymous).read_line(&mut status).unwrap();
        status
    };
    let deadline = std::time::Instant::now() + Duration::from_secs(10);
    loop {
        let status = anonymous_status();
        if status.starts_with("HTTP/1.1 401") {
            break;
        }
        assert!(
            std::time::Instant::now() < deadline,
            "keys are not in force after 10 s: {status}"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    fuzz(&["--header", &format!("Authorization: Bearer {key}")]);
}

/// The SSE events a job's stream delivers over a plain HTTP/1.0 connection (so the body
/// is the stream itself, not chunks of it), from after `last_event_id`, until `enough`
/// holds of them or the server ends the stream.
fn read_stream(
    host: &str,
    job: &str,
    last_event_id: Option<i64>,
    enough: impl Fn(&[(Option<i64>, String, String)]) -> bool,
) -> Vec<(Option<i64>, String, String)> {
    let mut conn = std::net::TcpStream::connect(host).expect("the server listens");
    let resume = last_event_id.map_or(String::new(), |id| format!("Last-Event-ID: {id}\r\n"));
    write!(
        conn,
        "GET /v1/jobs/{job}/events/stream HTTP/1.0\r\nHost: {host}\r\n{resume}\r\n"
    )
    .unwrap();
    let mut reader = BufReader::new(conn);
    let mut line = String::new();
    reader.read_line(&mut line).unwrap();
    assert!(
        line.starts_with("HTTP/1.0 200") || line.starts_with("HTTP/1.1 200"),
        "{line}"
    );
    // The headers end at the first empty line.
    while reader.read_line(&mut line).unwrap() > 0 && !line.ends_with("\r\n\r\n") {}
    let mut body = String::new();
    loop {
        line.clear();
        if reader.read_line(&mut line).unwrap() == 0 {
            return sse_events(&body);
        }
        body.push_str(&line);
        if line == "\n" && enough(&sse_events(&body)) {
            return sse_events(&body);
        }
    }
}

/// `gage serve --workers 0` on `database` at `listen`; returns it and the address it
/// says it listens on.
fn serve_process(database: &str, listen: &str) -> (Proc, String) {
    serve_process_with(database, listen, &[], "http")
}

/// The same with further flags, announcing itself under `scheme`.
fn serve_process_with(
    database: &str,
    listen: &str,
    flags: &[&str],
    scheme: &str,
) -> (Proc, String) {
    let mut server = Proc(
        Command::new(env!("CARGO_BIN_EXE_gage"))
            .args(["serve", "--listen", listen, "--workers", "0"])
            .args(["--database", database])
            .args(flags)
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let mut line = String::new();
    BufReader::new(server.0.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let host = line
        .trim()
        .strip_prefix(&format!("listening on {scheme}://"))
        .unwrap_or_else(|| panic!("{line:?}"))
        .to_string();
    (server, host)
}

/// `gage serve --tls-cert --tls-key` with a certificate signed by a CA the test makes
/// (rcgen): a client that trusts the CA and checks the name (curl) gets `/healthz` over
/// HTTP/2; a client that does not trust it refuses the server; plain HTTP to the port
/// gets no answer.
#[test]
fn the_server_speaks_https_and_http2_with_the_certificate_it_is_given() {
    common::require("curl");
    let dir = tempfile::tempdir().unwrap();
    // Distinct names: a certificate whose subject is its issuer's reads as self-signed.
    let named = |sans: Vec<String>, name: &str| {
        let mut p = rcgen::CertificateParams::new(sans).unwrap();
        p.distinguished_name = rcgen::DistinguishedName::new();
        p.distinguished_name.push(rcgen::DnType::CommonName, name);
        p
    };
    let mut ca_params = named(Vec::new(), "gage test CA");
    ca_params.is_ca = rcgen::IsCa::Ca(rcgen::BasicConstraints::Unconstrained);
    let ca_key = rcgen::KeyPair::generate().unwrap();
    let ca = ca_params.self_signed(&ca_key).unwrap();
    let key = rcgen::KeyPair::generate().unwrap();
    let cert = named(vec!["localhost".to_string()], "localhost")
        .signed_by(&key, &ca, &ca_key)
        .unwrap();
    let path = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
    std::fs::write(path("ca.pem"), ca.pem()).unwrap();
    std::fs::write(path("cert.pem"), cert.pem()).unwrap();
    std::fs::write(path("key.pem"), key.serialize_pem()).unwrap();
    let database = format!("sqlite://{}", path("gage.db"));
    let tls = [
        "--tls-cert",
        &path("cert.pem"),
        "--tls-key",
        &path("key.pem"),
    ];
    let (_server, host) = serve_process_with(&database, "127.0.0.1:0", &tls, "https");
    let port = host.rsplit(':').next().unwrap().to_string();
    // The certificate names localhost: curl is sent there, resolved to the server.
    let resolve = format!("localhost:{port}:127.0.0.1");
    let curl = |args: &[&str]| {
        Command::new("curl")
            .args(["-sS", "--max-time", "10", "--resolve", &resolve])
            .args(args)
            .output()
            .unwrap()
    };
    let url = format!("https://localhost:{port}/healthz");
    let trusted = curl(&[
        "--cacert",
        &path("ca.pem"),
        "--http2",
        "-w",
        "\n%{http_version}",
        &url,
    ]);
    let out = String::from_utf8_lossy(&trusted.stdout);
    assert!(
        trusted.status.success(),
        "{out}{}",
        String::from_utf8_lossy(&trusted.stderr)
    );
    assert_eq!(
        out.lines().collect::<Vec<_>>(),
        [r#"{"status":"ok"}"#, "2"],
        "{out}"
    );
    let untrusted = curl(&[&url]);
    assert_eq!(
        untrusted.status.code(),
        Some(60),
        "curl must refuse a certificate it cannot verify: {}",
        String::from_utf8_lossy(&untrusted.stderr)
    );
    let plain = curl(&[
        "-w",
        "%{http_code}",
        &format!("http://localhost:{port}/healthz"),
    ]);
    assert!(
        !String::from_utf8_lossy(&plain.stdout).contains("200"),
        "plain HTTP is not served"
    );
}

/// The API server stops (SIGTERM) and starts again while a worker process trains: the
/// worker goes on with the same attempt, and an SSE client that reconnects with
/// `Last-Event-ID` gets every state change once, in order, across the two connections.
#[tokio::test(flavor = "multi_thread")]
async fn a_server_restart_mid_job_loses_no_training_and_no_event() {
    let app = App::start(0).await;
    let _worker = worker_process(&app);
    // Long enough (a few seconds here) to be running after the restart on a fast machine.
    let id = app.submit(&small_job(300 * 1024)).await;
    let (server, host) = serve_process(&app.database(), "127.0.0.1:0");
    let (h, j) = (host.clone(), id.clone());
    let running = |ev: &[(Option<i64>, String, String)]| ev.iter().any(|e| e.1 == "progress");
    let first = tokio::task::spawn_blocking(move || read_stream(&h, &j, None, running))
        .await
        .unwrap();
    signal(&server, "-TERM");
    drop(server);
    assert_eq!(
        app.job(&id).await.status,
        Status::Running,
        "training went on"
    );
    let (_server, again) = serve_process(&app.database(), &host);
    assert_eq!(again, host);
    let last = first.iter().filter_map(|e| e.0).max();
    let (h, j) = (host.clone(), id.clone());
    let done = |ev: &[(Option<i64>, String, String)]| ev.iter().any(|e| e.1 == "done");
    let rest = tokio::task::spawn_blocking(move || read_stream(&h, &j, last, done))
        .await
        .unwrap();
    let job = app.wait_for(&id, succeeded, 120).await;
    let stored: Vec<i64> = app.events(&id).await.iter().map(|e| e.seq).collect();
    let seen: Vec<i64> = first.iter().chain(&rest).filter_map(|e| e.0).collect();
    assert_eq!(seen, stored, "every state change once, in order");
    assert_eq!(
        job.attempt, 1,
        "the worker kept its lease through the restart"
    );
}

/// The worker process named in the job's latest `running` event, with that attempt.
async fn holder(app: &App, id: &str) -> Option<(String, i64)> {
    let events = app.events(id).await;
    let running = events.iter().rev().find(|e| e.kind == "running")?;
    let worker = running.detail["worker"].as_str()?.to_string();
    Some((worker, running.detail["attempt"].as_i64()?))
}

/// The iteration of the job's stored checkpoint (0 before the first).
async fn checkpoint_iteration(app: &App, id: &str) -> u64 {
    app.store
        .checkpoint(server::OPEN_TENANT, id)
        .await
        .unwrap()
        .map_or(0, |ck| ck.iteration())
}

/// A preemptible fleet: 20 SIGKILLs of randomly chosen workers while 5 jobs train on 3
/// worker processes, many more kills than `max_attempts` (3). Each kill lands on a worker
/// whose attempt has stored a checkpoint newer than the one it resumed from, as when
/// machines live longer than a checkpoint interval. Every job must succeed, with each
/// metric row stored once and its policy's sha256 equal to the ETag it is served with.
#[tokio::test(flavor = "multi_thread")]
async fn jobs_succeed_through_twenty_kills_of_their_workers() {
    const ITERATIONS: u64 = 60;
    let app = App::start(0).await;
    let mut ids = Vec::new();
    for _ in 0..5 {
        ids.push(app.submit(&small_job(ITERATIONS * 1024)).await);
    }
    let mut workers: Vec<Proc> = (0..3).map(|_| worker_process(&app)).collect();
    let mut rng = rand_pcg::Pcg64::new(20, 0);
    let mut kills = 0;
    let mut first_seen = HashMap::new();
    let deadline = Instant::now() + Duration::from_secs(600);
    while kills < 20 {
        assert!(
            Instant::now() < deadline,
            "only {kills} kills in 10 minutes"
        );
        let victim = rng.random_range(0..workers.len());
        let name = format!("worker-{}-0", workers[victim].0.id());
        let mut progressed = false;
        for id in &ids {
            let job = app.job(id).await;
            if job.status != Status::Running {
                continue;
            }
            // The newest "running" event is the live attempt's only once it is written.
            if let Some((worker, attempt)) = holder(&app, id).await.filter(|h| h.1 == job.attempt) {
                // Progress is a checkpoint newer than the one stored when this attempt
                // was first seen: only the live attempt can write one. (Its "resumed"
                // event is not the baseline: it follows the "running" event, so in the
                // gap between them an attempt that has stored nothing looked as if it
                // had, and a kill there ended an attempt without a checkpoint.)
                let now = checkpoint_iteration(&app, id).await;
                let base = *first_seen.entry((id.clone(), attempt)).or_insert(now);
                progressed |= worker == name && now > base;
            }
        }
        if !progressed {
            let mut all_done = true;
            for id in &ids {
                all_done &= app.job(id).await.status.is_final();
            }
            // On a machine fast enough to finish them before the twentieth kill, more
            // jobs keep the workers busy: every job is checked the same way below.
            if all_done {
                for _ in 0..5 {
                    ids.push(app.submit(&small_job(ITERATIONS * 1024)).await);
                }
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
            continue;
        }
        workers[victim].0.kill().unwrap(); // SIGKILL
        workers[victim].0.wait().unwrap();
        workers[victim] = worker_process(&app);
        kills += 1;
    }
    let mut attempts = 0;
    for id in &ids {
        let job = app.wait_for(id, succeeded, 600).await;
        assert_eq!(
            app.iterations(id).await,
            (1..=ITERATIONS).collect::<Vec<u64>>(),
            "job {id}: every metric row once"
        );
        let download = app.get(&format!("/v1/jobs/{id}/policy.wasm")).await;
        assert_eq!(download.status, 200);
        let sha = jobs::store::sha256_hex(&download.body);
        assert_eq!(download.header("etag"), format!("\"{sha}\""), "job {id}");
        attempts += job.attempt;
    }
    assert!(
        attempts >= ids.len() as i64 + 20,
        "every kill ended an attempt: {attempts} attempts over {} jobs",
        ids.len()
    );
}

/// A job whose worker dies before its first checkpoint every time (a crash loop) fails
/// once `max_attempts` attempts in a row ended so, with that reason.
#[tokio::test(flavor = "multi_thread")]
async fn a_job_killed_before_every_checkpoint_fails_after_max_attempts() {
    let app = App::start(0).await;
    // Iterations of 16k steps, so that the kill lands well before the first checkpoint.
    let mut spec = small_job(20 * 16384);
    spec["ppo"]["num_steps_per_env"] = json!(2048);
    spec["max_attempts"] = json!(2);
    let id = app.submit(&spec).await;
    for attempt in 1..=2 {
        let mut w = worker_process(&app);
        app.wait_for(
            &id,
            |j| j.attempt == attempt && j.status == Status::Running,
            60,
        )
        .await;
        w.0.kill().unwrap();
        w.0.wait().unwrap();
        assert_eq!(
            checkpoint_iteration(&app, &id).await,
            0,
            "killed before a checkpoint"
        );
    }
    // The next worker's reaper finds the second dead attempt and ends the job.
    let _reaper = worker_process(&app);
    let job = app.wait_for(&id, |j| j.status.is_final(), 60).await;
    assert_eq!(
        (job.status, job.attempt, job.stalled_attempts),
        (Status::Failed, 2, 2)
    );
    let error = job.error.unwrap();
    assert_eq!(error.code, jobs::store::ErrorCode::LeaseExpired);
    assert!(
        error
            .message
            .starts_with("2 attempts in a row ended without storing a checkpoint"),
        "{}",
        error.message
    );
}

/// One HTTP/1.0 request to `host` (the body, if any, as JSON); the status and the body.
fn http(host: &str, method: &str, path: &str, body: Option<&Value>) -> (u16, Value) {
    let mut conn = std::net::TcpStream::connect(host).expect("the server listens");
    let body = body.map_or(String::new(), |b| b.to_string());
    write!(
        conn,
        "{method} {path} HTTP/1.0\r\nHost: {host}\r\nContent-Type: application/json\r\n\
         Content-Length: {}\r\n\r\n{body}",
        body.len()
    )
    .unwrap();
    let mut reply = String::new();
    std::io::Read::read_to_string(&mut conn, &mut reply).unwrap();
    let status = reply[9..12].parse().unwrap();
    let body = reply.split_once("\r\n\r\n").map_or("", |(_, b)| b);
    (status, serde_json::from_str(body).unwrap_or(Value::Null))
}

/// Many machines, as processes that share nothing but the database URL: two API servers
/// and three worker processes. Jobs submitted to either server run once each on some
/// worker, and either server reports every job the same.
#[tokio::test(flavor = "multi_thread")]
async fn two_api_servers_and_three_workers_share_only_the_database() {
    let app = App::start(0).await;
    let (_a, host_a) = serve_process(&app.database(), "127.0.0.1:0");
    let (_b, host_b) = serve_process(&app.database(), "127.0.0.1:0");
    let _workers: Vec<Proc> = (0..3).map(|_| worker_process(&app)).collect();
    let mut ids = Vec::new();
    for i in 0..6 {
        let host = [&host_a, &host_b][i % 2];
        // Jobs of a few seconds each, so that no one worker can take them all.
        let (status, job) = http(host, "POST", "/v1/jobs", Some(&small_job(40 * 1024)));
        assert_eq!(status, 201, "{job}");
        ids.push(job["id"].as_str().unwrap().to_string());
    }
    let mut workers = std::collections::BTreeSet::new();
    for id in &ids {
        let job = app.wait_for(id, succeeded, 180).await;
        assert_eq!(job.attempt, 1, "job {id} ran once");
        assert_eq!(app.iterations(id).await, (1..=40).collect::<Vec<u64>>());
        let (worker, _) = holder(&app, id).await.unwrap();
        workers.insert(worker);
        let from_a = http(&host_a, "GET", &format!("/v1/jobs/{id}"), None);
        let from_b = http(&host_b, "GET", &format!("/v1/jobs/{id}"), None);
        assert_eq!(from_a.0, 200);
        assert_eq!(from_a, from_b, "both servers report job {id} the same");
        assert_eq!(from_a.1["status"], json!("succeeded"));
    }
    assert!(
        workers.len() >= 2,
        "the jobs spread over workers: {workers:?}"
    );
}

/// PostgreSQL stops and starts again (a fast restart, as a failover or an upgrade does)
/// while a job trains: the worker and the API server reconnect by themselves, the worker
/// goes on with the same attempt, the job succeeds, and no metric row or event is lost or
/// stored twice. It restarts the cluster every other test uses, so it runs on its own. Run by `scripts/test`
/// on its throw-away cluster, which this test restarts (`scripts/pg-scratch`).
#[tokio::test(flavor = "multi_thread")]
#[ignore = "PostgreSQL only: scripts/test runs it with GAGE_TEST_DATABASE set"]
async fn a_postgres_restart_mid_job_loses_no_job_and_no_metric_row() {
    let server = std::env::var(jobs::scratch::ENV)
        .unwrap_or_else(|_| panic!("{} names the PostgreSQL server", jobs::scratch::ENV));
    let cluster = server
        .split_once("host=")
        .map(|(_, dir)| dir.split('&').next().unwrap().to_string())
        .expect("a scripts/pg-scratch cluster, reached on its socket directory");
    const ITERATIONS: u64 = 80;
    let app = App::start(0).await;
    let (_api, host) = serve_process(&app.database(), "127.0.0.1:0");
    let _worker = worker_process(&app);
    let (status, job) = http(
        &host,
        "POST",
        "/v1/jobs",
        Some(&small_job(ITERATIONS * 1024)),
    );
    assert_eq!(status, 201, "{job}");
    let id = job["id"].as_str().unwrap().to_string();
    // Restart once the job is under way with a checkpoint, and well before it ends.
    let deadline = Instant::now() + Duration::from_secs(120);
    while checkpoint_iteration(&app, &id).await < 4 {
        assert!(Instant::now() < deadline, "no checkpoint in 2 minutes");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let restart = Command::new(concat!(env!("CARGO_MANIFEST_DIR"), "/scripts/pg-scratch"))
        .args(["restart", &cluster])
        .status()
        .unwrap();
    assert!(restart.success(), "pg-scratch restart");
    assert!(
        app.iterations(&id).await.len() < ITERATIONS as usize,
        "the job was still training at the restart: give it more work"
    );
    let job = app.wait_for(&id, succeeded, 300).await;
    assert_eq!(
        app.iterations(&id).await,
        (1..=ITERATIONS).collect::<Vec<u64>>(),
        "every metric row once"
    );
    let events = app.events(&id).await;
    let kinds: Vec<&str> = events.iter().map(|e| e.kind.as_str()).collect();
    let count = |k: &str| kinds.iter().filter(|&&x| x == k).count();
    assert_eq!(count("queued"), 1, "{kinds:?}");
    assert_eq!(count("succeeded"), 1, "{kinds:?}");
    assert_eq!(job.attempt, 1, "the worker rode out the restart: {kinds:?}");
    // The API server reconnected too.
    let (status, seen) = http(&host, "GET", &format!("/v1/jobs/{id}"), None);
    assert_eq!((status, &seen["status"]), (200, &json!("succeeded")));
}

/// `gage backup` while a job trains: the copy holds every job that had finished whole
/// (its status, every metric row, its policy), and the one in flight as a consistent
/// prefix of its rows. On PostgreSQL the command refuses and names PostgreSQL's tools.
#[tokio::test(flavor = "multi_thread")]
async fn a_backup_of_a_live_store_holds_every_finished_job_whole() {
    let app = App::start(1).await;
    let file = app.dir().join("copy.db");
    let backup = || {
        gage(&[
            "backup",
            "--database",
            &app.database(),
            file.to_str().unwrap(),
        ])
    };
    if app.database().starts_with("postgres") {
        let out = backup();
        let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
        assert!(!out.status.success());
        assert!(stderr.contains("pg_dump"), "{stderr}");
        return;
    }
    let done = app.submit(&small_job(8 * 1024)).await;
    app.wait_for(&done, succeeded, 300).await;
    let running = app.submit(&small_job(60 * 1024)).await;
    app.wait_for_rows(&running, 2, 300).await;
    let out = backup();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(!backup().status.success(), "a backup overwrote a file");

    let copy = jobs::store::Store::open(&format!("sqlite://{}", file.display()))
        .await
        .unwrap();
    let tenant = server::OPEN_TENANT;
    let job = copy.get_job(tenant, &done).await.unwrap().expect("the job");
    assert_eq!(job.status, Status::Succeeded);
    let rows = |store: jobs::store::Store, id: String| async move {
        store
            .metrics(&id, -1, 10_000)
            .await
            .unwrap()
            .iter()
            .map(|r| r.get("iteration").unwrap() as u64)
            .collect::<Vec<u64>>()
    };
    assert_eq!(
        rows(copy.clone(), done.clone()).await,
        (1..=8).collect::<Vec<_>>()
    );
    let policy = copy
        .policy(tenant, &done)
        .await
        .unwrap()
        .expect("its policy");
    assert_eq!(
        policy.sha256,
        jobs::store::sha256_hex(&policy.wasm),
        "the module whole"
    );
    let live = app.get(&format!("/v1/jobs/{done}/policy.wasm")).await;
    assert_eq!(live.body, policy.wasm);
    // The job in flight: a prefix of its rows, with no gap, that the live job went past.
    let prefix = rows(copy.clone(), running.clone()).await;
    assert!(prefix.len() >= 2, "{prefix:?}");
    assert_eq!(prefix, (1..=prefix.len() as u64).collect::<Vec<_>>());
    app.wait_for(&running, succeeded, 300).await;
    assert_eq!(
        app.iterations(&running).await,
        (1..=60).collect::<Vec<u64>>()
    );
}

/// What a trickling client gets from `--request-timeout-seconds 2`: headers sent a byte
/// every 100 ms (a request that would take minutes) lose their connection, and a body
/// trickled after whole headers gets a 408, each within a few seconds; meanwhile the
/// server answers others, and nothing is stored.
#[test]
fn a_client_trickling_its_request_is_cut_off() {
    let dir = tempfile::tempdir().unwrap();
    let database = format!("sqlite://{}", dir.path().join("gage.db").display());
    let flags = ["--request-timeout-seconds", "2"];
    let (_server, host) = serve_process_with(&database, "127.0.0.1:0", &flags, "http");
    let padding = "a".repeat(2000);
    let headers = format!(
        "POST /v1/models HTTP/1.1\r\nhost: {host}\r\nx-padding: {padding}\r\n\
         content-type: multipart/form-data; boundary=b\r\ncontent-length: 2000\r\n\r\n"
    );
    let (took, answer) = trickle(&host, b"P", headers.as_bytes()[1..].to_vec());
    assert!(
        took >= Duration::from_millis(1500) && took < Duration::from_secs(8),
        "headers: {took:?} {answer:?}"
    );
    assert!(
        answer.is_empty() || answer.starts_with("HTTP/1.1 408"),
        "{answer:?}"
    );

    let busy = std::thread::spawn({
        let (host, headers) = (host.clone(), headers.clone());
        move || trickle(&host, headers.as_bytes(), b"--b\r\n".repeat(400))
    });
    std::thread::sleep(Duration::from_millis(500));
    let health = http_get(&host, "/healthz");
    assert!(health.starts_with("HTTP/1.1 200"), "{health}");
    let (took, answer) = busy.join().unwrap();
    assert!(
        took >= Duration::from_millis(1500) && took < Duration::from_secs(8),
        "body: {took:?} {answer:?}"
    );
    assert!(answer.starts_with("HTTP/1.1 408"), "{answer:?}");
    let models = http_get(&host, "/v1/models");
    assert!(models.contains(r#""models":[]"#), "{models}");
}

/// Sends `whole` to `host` at once, then trickles `trickled` a byte every 100 ms;
/// returns how long the server took to answer or close, and what it sent.
fn trickle(host: &str, whole: &[u8], trickled: Vec<u8>) -> (Duration, String) {
    use std::io::Read;
    let mut stream = std::net::TcpStream::connect(host).unwrap();
    stream
        .set_read_timeout(Some(Duration::from_secs(30)))
        .unwrap();
    stream.write_all(whole).unwrap();
    let started = Instant::now();
    let mut writer = stream.try_clone().unwrap();
    let slow = std::thread::spawn(move || {
        for byte in trickled {
            std::thread::sleep(Duration::from_millis(100));
            if writer.write_all(&[byte]).is_err() {
                return;
            }
        }
    });
    let mut answer = Vec::new();
    let mut buf = [0u8; 4096];
    // Until the server closes, or its answer's head is in.
    while let Ok(n @ 1..) = stream.read(&mut buf) {
        answer.extend_from_slice(&buf[..n]);
        if answer.windows(4).any(|w| w == b"\r\n\r\n") {
            break;
        }
    }
    let took = started.elapsed();
    let _ = stream.shutdown(std::net::Shutdown::Both);
    let _ = slow.join();
    (took, String::from_utf8_lossy(&answer).to_string())
}

/// A plain GET over a fresh connection: the whole reply as text.
fn http_get(host: &str, path: &str) -> String {
    use std::io::Read;
    let mut stream = std::net::TcpStream::connect(host).unwrap();
    let request = format!("GET {path} HTTP/1.1\r\nhost: {host}\r\nconnection: close\r\n\r\n");
    stream.write_all(request.as_bytes()).unwrap();
    let mut reply = String::new();
    stream.read_to_string(&mut reply).unwrap();
    reply
}
