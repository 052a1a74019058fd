//! Sweeps over HTTP, in the test process: a sweep runs to the end on an embedded worker
//! and its summary is the statistics of its children's own metrics, the same as the local
//! `gage sweep` of the same file; bad sweeps are 422s naming the entry; cancel reaches
//! every child; another tenant's sweep is a 404.

use std::time::{Duration, Instant};

use engine::sweep::stats::{bootstrap_interval, final_value, mean, sd};
use jobs::store::Status;
use serde_json::{json, Value};

mod app;
mod common;

use app::{request, App};

/// Two configurations x two seeds of a short cartpole run, with a success rule, further
/// metrics and a steps-to rule. The second floor (sigma0 2.0) binds from the start, the
/// first (0.5) not: they differ.
fn cartpole_sweep() -> Value {
    json!({
        "name": "cartpole sigma0",
        "base": {
            "task": "cartpole",
            "total_steps": 2048,
            "num_envs": 8,
            "exploration": {"type": "gage"},
            "ppo": {"num_steps_per_env": 64, "actor_hidden": [16], "critic_hidden": [16]}
        },
        "grid": {"exploration.sigma0": [0.5, 2.0]},
        "seeds": [1, 2],
        "success": {"metric": "goal_achievement", "at_least": 0.05},
        "metrics": [{"name": "sigma_mean"}, {"name": "sigma_clamp_fraction", "over": "run"}],
        "steps_to": [{"metric": "goal_achievement", "at_least": "c0"}]
    })
}

async fn wait_for_sweep(app: &App, id: &str, done: impl Fn(&Value) -> bool, secs: u64) -> Value {
    let deadline = Instant::now() + Duration::from_secs(secs);
    loop {
        let sweep = app.get(&format!("/v1/sweeps/{id}")).await.json();
        if done(&sweep) {
            return sweep;
        }
        assert!(Instant::now() < deadline, "timed out: {sweep}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

fn number(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

#[tokio::test(flavor = "multi_thread")]
async fn a_sweep_summarizes_its_children_as_gage_sweep_does_locally() {
    let app = App::start(1).await;
    let body = cartpole_sweep().to_string();
    let key = [("idempotency-key", "sweep-1")];
    let created = app
        .send(request("POST", "/v1/sweeps", &key, Some(&body)))
        .await;
    assert_eq!(created.status, 201, "{}", created.text());
    let id = created.json()["id"].as_str().unwrap().to_string();
    assert_eq!(created.header("location"), format!("/v1/sweeps/{id}"));
    assert_eq!(created.json()["children"]["total"], 4);
    let replay = app
        .send(request("POST", "/v1/sweeps", &key, Some(&body)))
        .await;
    assert_eq!(
        (replay.status, replay.json()["id"].as_str()),
        (201, Some(id.as_str()))
    );
    let jobs = app.get("/v1/jobs").await.json();
    assert_eq!(
        jobs["jobs"].as_array().unwrap().len(),
        4,
        "the replay made none"
    );

    let sweep = wait_for_sweep(&app, &id, |s| s["status"] == "succeeded", 300).await;
    let listed = app.get("/v1/sweeps").await.json();
    assert_eq!(listed["sweeps"][0]["id"], id.as_str());
    assert_eq!(listed["sweeps"][0]["children"]["succeeded"], 4);

    // The summary, recomputed here from each child's own metric rows and policy module.
    for conf in sweep["configurations"].as_array().unwrap() {
        let mut goals = Vec::new();
        let mut policy_returns = Vec::new();
        for child in conf["jobs"].as_array().unwrap() {
            let job = child["id"].as_str().unwrap();
            let column: Vec<f64> = app
                .metric_rows(job)
                .await
                .iter()
                .map(|r| r.get("goal_achievement").unwrap_or(f64::NAN))
                .collect();
            goals.push(final_value(&column));
            let wasm = app.get(&format!("/v1/jobs/{job}/policy.wasm")).await.body;
            let spec = app.job(job).await.job_spec().unwrap();
            let (ret, _) = engine::export::evaluate_final(&spec, &wasm).unwrap();
            policy_returns.push(ret);
            let described = app.get(&format!("/v1/jobs/{job}/policy")).await.json();
            assert_eq!(number(&described["evaluation"]["mean_return"]), ret);
        }
        goals.sort_by(f64::total_cmp);
        policy_returns.sort_by(f64::total_cmp);
        let metric = |name: &str| {
            conf["metrics"]
                .as_array()
                .unwrap()
                .iter()
                .find(|m| m["metric"] == name)
                .unwrap_or_else(|| panic!("no {name} in {conf}"))
                .clone()
        };
        let goal = metric("goal_achievement");
        assert_eq!(goal["seeds"], 2);
        assert_eq!(number(&goal["mean"]), mean(&goals));
        assert_eq!(number(&goal["sd"]), sd(&goals));
        let (lo, hi) = bootstrap_interval(&goals);
        assert_eq!(
            (number(&goal["ci_low"]), number(&goal["ci_high"])),
            (lo, hi)
        );
        assert_eq!(
            number(&metric("policy_return")["mean"]),
            mean(&policy_returns)
        );
        let met = goals.iter().filter(|g| **g >= 0.05).count() as f64 / 2.0;
        assert_eq!(number(&conf["success_fraction"]), met);
        let is_c0 = conf["configuration"] == 0;
        assert_eq!(goal["p_vs_c0"].is_null(), is_c0, "{goal}");
        assert_eq!(metric("sigma_clamp_fraction (run mean)")["seeds"], 2);
        // Steps to configuration 0's mean final goal achievement.
        let c0_goal = &sweep["configurations"][0]["metrics"][1];
        let steps = &conf["steps_to"][0];
        assert_eq!(steps["threshold"], c0_goal["mean"]);
        assert_eq!(steps["seeds"], 2);
    }

    let csv = app.get(&format!("/v1/sweeps/{id}/summary.csv")).await;
    assert_eq!((csv.status, csv.content_type()), (200, "text/csv"));
    let curves = app.get(&format!("/v1/sweeps/{id}/curves.svg")).await;
    assert_eq!(
        (curves.status, curves.content_type()),
        (200, "image/svg+xml")
    );
    assert!(
        curves.text().contains("exploration.sigma0 = 2.0"),
        "a configuration's label"
    );
    let unknown = app
        .get(&format!("/v1/sweeps/{id}/curves.svg?metric=nope"))
        .await;
    assert_eq!(unknown.status, 422);
    assert_eq!(unknown.json()["errors"][0]["field"], "metric");
    let child = sweep["configurations"][0]["jobs"][0]["id"]
        .as_str()
        .unwrap();
    let job_curves = app.get(&format!("/v1/jobs/{child}/curves.svg")).await;
    assert_eq!(job_curves.status, 200);
    assert!(job_curves.text().contains("floor sigma_LB"));

    // The same file, run locally: the same summary, to the last digit.
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("sweep.json");
    std::fs::write(&file, &body).unwrap();
    let out = dir.path().join("out");
    let local = common::gage_sweep(&file, &out, &[]);
    assert!(
        local.status.success(),
        "{}",
        String::from_utf8_lossy(&local.stderr)
    );
    let local_csv = std::fs::read_to_string(out.join("summary.csv")).unwrap();
    assert_eq!(local_csv, csv.text());
    // The local steps_to.csv: the service's steps-to summary, row for row.
    let local_steps = std::fs::read_to_string(out.join("steps_to.csv")).unwrap();
    let rows: Vec<Vec<&str>> = local_steps
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    assert_eq!(rows.len(), 2, "{local_steps}");
    for (conf, row) in sweep["configurations"]
        .as_array()
        .unwrap()
        .iter()
        .zip(&rows)
    {
        let steps = &conf["steps_to"][0];
        let cell = |i: usize| row[i].parse::<f64>().ok();
        assert_eq!(row[0], format!("c{}", conf["configuration"]));
        assert_eq!(cell(2), steps["threshold"].as_f64());
        assert_eq!((cell(3), cell(4)), (Some(2.0), steps["reached"].as_f64()));
        assert_eq!(cell(5), steps["median"].as_f64());
    }
    let local_curves = std::fs::read_to_string(out.join("curves_goal_achievement.svg")).unwrap();
    assert!(
        local_curves == curves.text(),
        "the local and the service curves differ"
    );
}

#[tokio::test(flavor = "multi_thread")]
async fn bad_sweeps_are_422s_naming_the_entry_and_store_nothing() {
    let app = App::start(0).await;
    let with = |path: &str, value: Value| {
        let mut s = cartpole_sweep();
        s[path] = value;
        s
    };
    let mut too_many = with("grid", json!({"ppo.lam": vec![0.9; 26]}));
    too_many["seeds"] = json!(20);
    let cases = [
        (
            with("grid", json!({"ppo..lam": [0.9]})),
            "grid.ppo..lam",
            "",
        ),
        (
            with("grid", json!({"exploration.sigma0": [0.5, -1.0]})),
            "grid.exploration.sigma0",
            "configuration 1",
        ),
        (
            with("grid", json!({"total_steps": [2048, 1_000_000_000_000u64]})),
            "grid.total_steps",
            "limit",
        ),
        (with("seeds", json!([3, 3])), "seeds", "differ"),
        (too_many, "grid", "at most 500"),
    ];
    for (sweep, field, says) in cases {
        let reply = app.post("/v1/sweeps", &sweep).await;
        assert_eq!(reply.status, 422, "{sweep}: {}", reply.text());
        let error = &reply.json()["errors"][0];
        assert_eq!(error["field"], field, "{}", reply.text());
        assert!(error["message"].as_str().unwrap().contains(says), "{error}");
    }
    let not_json = app
        .send(request("POST", "/v1/sweeps", &[], Some("{\"name\": ")))
        .await;
    assert_eq!(not_json.status, 422);
    assert_eq!(app.get("/v1/sweeps").await.json()["sweeps"], json!([]));
    assert_eq!(app.get("/v1/jobs").await.json()["jobs"], json!([]));
}

#[tokio::test(flavor = "multi_thread")]
async fn cancelling_a_sweep_stops_every_child() {
    let app = App::start(1).await;
    let mut sweep = cartpole_sweep();
    sweep["base"]["total_steps"] = json!(50_000_000);
    sweep["seeds"] = json!(2);
    let created = app.post("/v1/sweeps", &sweep).await;
    assert_eq!(created.status, 201, "{}", created.text());
    let id = created.json()["id"].as_str().unwrap().to_string();
    wait_for_sweep(&app, &id, |s| s["children"]["running"] == 1, 60).await;
    let cancel = format!("/v1/sweeps/{id}/cancel");
    let reply = app.send(request("POST", &cancel, &[], None)).await;
    assert_eq!(reply.status, 202, "{}", reply.text());
    let done = wait_for_sweep(&app, &id, |s| s["status"] == "cancelled", 60).await;
    assert_eq!(done["children"]["cancelled"], 4, "{done}");
    for conf in done["configurations"].as_array().unwrap() {
        for child in conf["jobs"].as_array().unwrap() {
            let job = app.job(child["id"].as_str().unwrap()).await;
            assert_eq!(job.status, Status::Cancelled);
            // A running child ends through its worker, a queued one at the request: each
            // history ends the same way, once.
            let events = app.get(&format!("/v1/jobs/{}/events", job.id)).await.json();
            let kinds: Vec<&str> = events["events"]
                .as_array()
                .unwrap()
                .iter()
                .map(|e| e["kind"].as_str().unwrap())
                .collect();
            assert_eq!(kinds.last(), Some(&"cancelled"), "{kinds:?}");
            let count = |k: &str| kinds.iter().filter(|x| **x == k).count();
            assert_eq!((count("cancel_requested"), count("cancelled")), (1, 1));
        }
    }
    let again = app.send(request("POST", &cancel, &[], None)).await;
    assert_eq!(again.status, 409);
}

#[tokio::test(flavor = "multi_thread")]
async fn another_tenants_sweep_is_a_404() {
    let app = App::start(0).await;
    let a = format!("Bearer {}", app.store.create_key("a").await.unwrap());
    let b = format!("Bearer {}", app.store.create_key("b").await.unwrap());
    let body = cartpole_sweep().to_string();
    let created = app
        .send(request(
            "POST",
            "/v1/sweeps",
            &[("authorization", &a)],
            Some(&body),
        ))
        .await;
    assert_eq!(created.status, 201, "{}", created.text());
    let id = created.json()["id"].as_str().unwrap().to_string();
    let as_tenant = |method: &str, path: &str, auth: &str| {
        app.send(request(method, path, &[("authorization", auth)], None))
    };
    for (method, path) in [
        ("GET", format!("/v1/sweeps/{id}")),
        ("GET", format!("/v1/sweeps/{id}/summary.csv")),
        ("GET", format!("/v1/sweeps/{id}/curves.svg")),
        ("POST", format!("/v1/sweeps/{id}/cancel")),
    ] {
        assert_eq!(
            as_tenant(method, &path, &b).await.status,
            404,
            "b reached {path}"
        );
    }
    let list_b = as_tenant("GET", "/v1/sweeps", &b).await.json();
    assert_eq!(list_b["sweeps"], json!([]));
    let list_a = as_tenant("GET", "/v1/sweeps", &a).await.json();
    assert_eq!(list_a["sweeps"][0]["id"], id.as_str());
    let reply = as_tenant("GET", &format!("/v1/sweeps/{id}"), &a).await;
    assert_eq!(reply.status, 200);
    assert_eq!(reply.json()["status"], "queued");
}
