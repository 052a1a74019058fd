//! `/v1/models` in-process: uploads checked by loading them, content-addressed and per
//! tenant; bad models refused with the part, file and line at fault; a job that trains a
//! template over an uploaded model, from submission to its policy module; and a model in
//! use that cannot be deleted.

use serde_json::{json, Value};

mod app;
mod common;

use app::{sled_parts, upload_model, App, Reply, SLED};

async fn upload_sled(app: &App) -> Reply {
    app.send(upload_model(&sled_parts(), None)).await
}

/// The job of `spec`, submitted and waited on until it succeeded.
async fn trained(app: &App, spec: &Value) -> String {
    let job = app.submit(spec).await;
    let done = app.wait_for(&job, |j| j.status.is_final(), 120).await;
    assert_eq!(
        done.status,
        jobs::store::Status::Succeeded,
        "{:?}",
        done.error
    );
    job
}

/// The field of a 422's first error.
fn field(reply: &Reply) -> String {
    assert_eq!(reply.status, 422, "{}", reply.text());
    reply.json()["errors"][0]["field"]
        .as_str()
        .unwrap()
        .to_string()
}

#[tokio::test]
async fn an_uploaded_model_is_checked_summarized_and_stored_by_its_content() {
    let app = App::start(0).await;
    let made = upload_sled(&app).await;
    assert_eq!(made.status, 201, "{}", made.text());
    let model = made.json();
    let id = model["id"].as_str().unwrap().to_string();
    assert_eq!(id.len(), 64);
    assert_eq!(made.header("location"), format!("/v1/models/{id}"));
    assert_eq!(model["main"], "sled.xml");
    assert_eq!(model["files"], json!(["meshes/pole.obj", "sled.xml"]));
    let s = &model["summary"];
    assert_eq!(s["dof"], 2);
    assert_eq!(s["timestep"], 0.01);
    assert!(
        (s["total_mass"].as_f64().unwrap() - 2.5).abs() < 1e-5,
        "{s}"
    );
    assert_eq!(s["actuators"][0]["name"], "push");
    assert_eq!(s["joints"][1]["range"], json!([-0.5, 0.5]));

    // The same files again: the stored model, not a second one.
    let again = upload_sled(&app).await;
    assert_eq!(again.status, 200, "{}", again.text());
    assert_eq!(again.json()["id"], id.as_str());
    let list = app.get("/v1/models").await.json();
    assert_eq!(list["models"].as_array().unwrap().len(), 1);
    assert_eq!(
        app.get(&format!("/v1/models/{id}")).await.json()["id"],
        id.as_str()
    );

    // The scene a replay draws: the floor, the sled's box and the pole's mesh, z up.
    let scene = app.get(&format!("/v1/models/{id}/scene")).await.json();
    assert_eq!(scene["up"], json!([0.0, 0.0, 1.0]));
    let types: Vec<&str> = scene["bodies"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|b| b["parts"].as_array().unwrap())
        .map(|p| p["shape"]["type"].as_str().unwrap())
        .collect();
    for t in ["half_space", "cuboid", "mesh"] {
        assert!(types.contains(&t), "{types:?}");
    }
}

#[tokio::test]
async fn another_tenants_model_is_not_found() {
    let app = App::start(0).await;
    let a = format!("Bearer {}", app.store.create_key("a").await.unwrap());
    let b = format!("Bearer {}", app.store.create_key("b").await.unwrap());
    let made = app.send(upload_model(&sled_parts(), Some(&a))).await;
    assert_eq!(made.status, 201, "{}", made.text());
    let id = made.json()["id"].as_str().unwrap().to_string();
    let get = |auth: String, path: String| {
        app.send(app::request(
            "GET",
            &path,
            &[("authorization", &auth)],
            None,
        ))
    };
    assert_eq!(get(a.clone(), format!("/v1/models/{id}")).await.status, 200);
    assert_eq!(get(b.clone(), format!("/v1/models/{id}")).await.status, 404);
    assert_eq!(
        get(b.clone(), format!("/v1/models/{id}/scene"))
            .await
            .status,
        404
    );
    let list = get(b.clone(), "/v1/models".into()).await.json();
    assert!(list["models"].as_array().unwrap().is_empty());
    // Tenant b may not train on a's model: it is no model of b's.
    let spec = json!({"task": "forward", "model": {"id": id}, "total_steps": 1000});
    let submitted = app
        .send(app::request(
            "POST",
            "/v1/jobs",
            &[("authorization", &b)],
            Some(&spec.to_string()),
        ))
        .await;
    assert_eq!(field(&submitted), "model.id");
}

#[tokio::test]
async fn bad_models_are_refused_naming_the_part_and_the_line() {
    let app = App::start(0).await;
    let one =
        |xml: &'static str| upload_model(&[("model", "robot.xml", xml.as_bytes().to_vec())], None);

    let malformed = app
        .send(one("<mujoco>\n<worldbody>\n<body>\n</mujoco>"))
        .await;
    assert_eq!(field(&malformed), "model");
    assert!(
        malformed.text().contains("robot.xml") && malformed.text().contains("4:"),
        "{}",
        malformed.text()
    );

    // The mesh the description names is not in the upload.
    let missing = app
        .send(upload_model(
            &[("model", "sled.xml", SLED.as_bytes().to_vec())],
            None,
        ))
        .await;
    assert_eq!(field(&missing), "file");
    assert!(
        missing.text().contains("meshes/pole.obj"),
        "{}",
        missing.text()
    );

    let outside = app
        .send(one(
            r#"<mujoco><include file="../../etc/passwd"/></mujoco>"#,
        ))
        .await;
    assert_eq!(field(&outside), "file");
    let escaping_part = app
        .send(upload_model(
            &[
                ("model", "robot.xml", b"<mujoco/>".to_vec()),
                ("file", "../x.stl", b"solid".to_vec()),
            ],
            None,
        ))
        .await;
    assert_eq!(field(&escaping_part), "file");

    let bomb = app
        .send(one(
            r#"<?xml version="1.0"?><!DOCTYPE b [<!ENTITY a "aaaaaaaaaa"><!ENTITY b "&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;">]><mujoco model="&b;"/>"#,
        ))
        .await;
    assert_eq!(field(&bomb), "model");

    let no_actuators = app
        .send(one(
            r#"<mujoco><worldbody><body><joint type="hinge"/><geom type="sphere" size="0.1" mass="1"/></body></worldbody></mujoco>"#,
        ))
        .await;
    assert_eq!(field(&no_actuators), "model");
    assert!(
        no_actuators.text().contains("no actuators"),
        "{}",
        no_actuators.text()
    );

    let nan = app
        .send(one(
            r#"<mujoco><worldbody><body><joint name="j" type="hinge"/><geom type="sphere" size="0.1" mass="nan"/></body></worldbody><actuator><motor joint="j" ctrlrange="-1 1"/></actuator></mujoco>"#,
        ))
        .await;
    assert_eq!(field(&nan), "model");
    assert!(nan.text().contains("mass"), "{}", nan.text());

    let many = format!(
        "<mujoco><worldbody>{}</worldbody></mujoco>",
        "<body><geom type=\"sphere\" size=\"0.1\"/></body>".repeat(10_000)
    );
    let many = app
        .send(upload_model(
            &[("model", "robot.xml", many.into_bytes())],
            None,
        ))
        .await;
    assert_eq!(field(&many), "model");
    assert!(many.text().contains("bodies"), "{}", many.text());

    let mut stl = vec![0u8; 84];
    stl[80..84].copy_from_slice(&3_000_000u32.to_le_bytes());
    let huge_mesh = app
        .send(upload_model(
            &[
                (
                    "model",
                    "robot.xml",
                    br#"<mujoco><asset><mesh file="big.stl"/></asset></mujoco>"#.to_vec(),
                ),
                ("file", "big.stl", stl),
            ],
            None,
        ))
        .await;
    assert_eq!(field(&huge_mesh), "model");
    assert!(
        huge_mesh.text().contains("triangles"),
        "{}",
        huge_mesh.text()
    );

    // Past the byte limit: refused by its Content-Length before it is read, and while it
    // streams when it has none.
    let big = vec![b' '; (17 << 20) + 1];
    let mut sized = upload_model(&[("model", "robot.xml", big.clone())], None);
    let length = axum::body::HttpBody::size_hint(sized.body())
        .exact()
        .unwrap();
    sized.headers_mut().insert("content-length", length.into());
    let too_big = app.send(sized).await;
    assert_eq!(too_big.status, 413, "{}", too_big.text());
    let too_big = app
        .send(upload_model(&[("model", "robot.xml", big.clone())], None))
        .await;
    assert_eq!(too_big.status, 413, "{}", too_big.text());

    let not_multipart = app
        .send(app::request("POST", "/v1/models", &[], Some("{}")))
        .await;
    assert_eq!(not_multipart.status, 415, "{}", not_multipart.text());

    // Nothing was stored.
    let list = app.get("/v1/models").await.json();
    assert!(list["models"].as_array().unwrap().is_empty(), "{list}");
}

#[tokio::test]
async fn a_urdf_robot_uploads_with_its_package_meshes_and_trains() {
    let app = App::start(1).await;
    let urdf = include_str!("fixtures/walker.urdf").as_bytes().to_vec();
    let mesh = app::POLE_OBJ.as_bytes().to_vec();
    // Without the mesh its package:// name resolves to, nothing is stored.
    let lacking = app
        .send(upload_model(
            &[("model", "walker.urdf", urdf.clone())],
            None,
        ))
        .await;
    assert_eq!(lacking.status, 422, "{}", lacking.text());
    assert!(
        lacking.text().contains("meshes/pole.obj"),
        "{}",
        lacking.text()
    );
    let made = app
        .send(upload_model(
            &[
                ("model", "walker.urdf", urdf),
                ("file", "meshes/pole.obj", mesh),
            ],
            None,
        ))
        .await;
    assert_eq!(made.status, 201, "{}", made.text());
    let model = made.json();
    let s = &model["summary"];
    assert_eq!(s["format"], "urdf");
    assert_eq!(s["dof"], 7, "{s}");
    assert_eq!(s["actuators"][0]["ctrl_range"], json!([-5.0, 5.0]));
    let spec = json!({
        "task": "forward",
        "model": {"id": model["id"]},
        "task_params": {"episode_length": 40},
        "total_steps": 512,
        "num_envs": 4,
        "ppo": {"num_steps_per_env": 64, "actor_hidden": [16, 16], "critic_hidden": [16, 16]}
    });
    trained(&app, &spec).await;
}

#[tokio::test]
async fn velocity_tracking_over_an_uploaded_model_checks_its_section_and_trains() {
    let app = App::start(1).await;
    let id = upload_sled(&app).await.json()["id"]
        .as_str()
        .unwrap()
        .to_string();
    let spec = json!({
        "task": "velocity_tracking",
        "model": {"id": id, "velocity_tracking": {"lin_vel_x": [0.0, 0.5], "stiffness": 40.0}},
        "task_params": {"episode_length": 40},
        "total_steps": 512,
        "seed": 5,
        "num_envs": 4,
        "ppo": {"num_steps_per_env": 64, "actor_hidden": [16, 16], "critic_hidden": [16, 16]}
    });
    let mut bad = spec.clone();
    bad["model"]["velocity_tracking"]["stiffness"] = json!(0.0);
    assert_eq!(
        field(&app.post("/v1/jobs", &bad).await),
        "model.velocity_tracking.stiffness"
    );
    // The other template's section would be ignored: refused instead.
    let mut other = spec.clone();
    other["model"]["forward"] = json!({"frame_skip": 2});
    assert_eq!(field(&app.post("/v1/jobs", &other).await), "model.forward");
    let mut weights = spec.clone();
    weights["task_params"]["weights"] = json!({"healthy": 1.0});
    assert_eq!(
        field(&app.post("/v1/jobs", &weights).await),
        "task_params.weights.healthy"
    );

    let job = trained(&app, &spec).await;
    let policy = app.get(&format!("/v1/jobs/{job}/policy")).await.json();
    let metadata: &Value = &policy["metadata"];
    assert_eq!(metadata["task"], "velocity_tracking");
    assert_eq!(metadata["spec"]["model"]["id"], id.as_str());
    // The base's 12 (velocities, gravity, command), the hinge's position and velocity,
    // the two previous actions.
    assert_eq!(metadata["observations"].as_array().unwrap().len(), 16);
    assert_eq!(metadata["actions"][0]["name"], "push_target");
}

#[tokio::test]
async fn a_job_trains_a_template_over_an_uploaded_model_to_its_policy() {
    let app = App::start(1).await;
    let id = upload_sled(&app).await.json()["id"]
        .as_str()
        .unwrap()
        .to_string();
    let spec = json!({
        "task": "forward",
        "model": {"id": id, "forward": {"frame_skip": 2, "target_speed": 0.5}},
        "task_params": {"episode_length": 50},
        "total_steps": 1024,
        "seed": 3,
        "num_envs": 4,
        "ppo": {"num_steps_per_env": 128, "actor_hidden": [16, 16], "critic_hidden": [16, 16]}
    });
    // A weight the template has no term for names its field.
    let mut wrong = spec.clone();
    wrong["task_params"]["weights"] = json!({"torque": 1.0});
    assert_eq!(
        field(&app.post("/v1/jobs", &wrong).await),
        "task_params.weights.torque"
    );
    let mut backwards = spec.clone();
    backwards["model"]["forward"]["contact_force_range"] = json!([1.0, -1.0]);
    assert_eq!(
        field(&app.post("/v1/jobs", &backwards).await),
        "model.forward.contact_force_range"
    );
    let mut unknown = spec.clone();
    unknown["model"]["id"] = json!("0".repeat(64));
    assert_eq!(field(&app.post("/v1/jobs", &unknown).await), "model.id");
    // Not even an id, with a NUL that PostgreSQL's text cannot hold: refused before any
    // query, the same on both stores.
    unknown["model"]["id"] = json!("x\u{0}y");
    assert_eq!(field(&app.post("/v1/jobs", &unknown).await), "model.id");
    let sweep = json!({"name": "bad", "base": unknown, "grid": {"seed": [1]}, "seeds": 1});
    assert_eq!(
        field(&app.post("/v1/sweeps", &sweep).await),
        "base.model.id"
    );

    let job = trained(&app, &spec).await;
    let policy = app.get(&format!("/v1/jobs/{job}/policy")).await.json();
    let metadata: &Value = &policy["metadata"];
    assert_eq!(metadata["task"], "forward");
    assert_eq!(metadata["spec"]["model"]["id"], id.as_str());
    assert_eq!(metadata["observations"].as_array().unwrap().len(), 3);

    // The policy on fresh episodes of the model, one recorded: the recording's poses
    // line up with the model's scene.
    let asked = json!({"job_id": job, "episodes": 2, "record": 1});
    let reply = app.post("/v1/evaluations", &asked).await;
    assert_eq!(reply.status, 201, "{}", reply.text());
    let location = reply.header("location").to_string();
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(60);
    let evaluation = loop {
        let e = app.get(&location).await.json();
        if e["status"] == "succeeded" || e["status"] == "failed" {
            break e;
        }
        assert!(std::time::Instant::now() < deadline, "still {e}");
        tokio::time::sleep(std::time::Duration::from_millis(50)).await;
    };
    assert_eq!(evaluation["status"], "succeeded", "{evaluation}");
    assert_eq!(evaluation["model_id"], id.as_str());
    assert_eq!(evaluation["result"]["episodes"][0]["length"], 50);
    let recording = app.get(&format!("{location}/recording")).await.json();
    let scene = app.get(&format!("/v1/models/{id}/scene")).await.json();
    let poses = &recording["episodes"][0]["steps"][0]["poses"];
    assert_eq!(
        poses.as_array().unwrap().len(),
        scene["bodies"].as_array().unwrap().len()
    );

    // The model trains a job: it stays.
    let delete = app
        .send(app::request(
            "DELETE",
            &format!("/v1/models/{id}"),
            &[],
            None,
        ))
        .await;
    assert_eq!(delete.status, 409, "{}", delete.text());
}

#[tokio::test]
async fn an_unused_model_is_deleted() {
    let app = App::start(0).await;
    let id = upload_sled(&app).await.json()["id"]
        .as_str()
        .unwrap()
        .to_string();
    let path = format!("/v1/models/{id}");
    assert_eq!(
        app.send(app::request("DELETE", &path, &[], None))
            .await
            .status,
        204
    );
    assert_eq!(app.get(&path).await.status, 404);
    assert_eq!(
        app.send(app::request("DELETE", &path, &[], None))
            .await
            .status,
        404
    );
}

/// Past the models quota an upload of new files is a 403 naming it (the same files again
/// add nothing and pass); a deletion frees it; past the stored-bytes quota an upload is a
/// 403 too, and usage counts the model's bytes.
#[tokio::test]
async fn uploads_past_a_quota_are_refused_until_a_model_is_deleted() {
    use jobs::quota::Overrides;
    use jobs::store::QuotaScope;
    let app = App::start(0).await;
    let one = Overrides {
        models: Some(1),
        ..Default::default()
    };
    let deployment = QuotaScope::Deployment;
    app.store.set_quotas(deployment, &one).await.unwrap();
    let made = upload_sled(&app).await;
    assert_eq!(made.status, 201, "{}", made.text());
    let id = made.json()["id"].as_str().unwrap().to_string();
    let bytes = (SLED.len() + app::POLE_OBJ.len()) as i64;
    let usage = app.get("/v1/usage").await.json()["usage"].clone();
    assert_eq!(
        (usage["models"].clone(), usage["stored_bytes"].clone()),
        (json!(1), json!(bytes))
    );

    // Another model: the same sled with a comment, so other files.
    let mut other = app::sled_parts();
    other[0].2.extend_from_slice(b"<!-- another -->\n");
    let refused = app.send(upload_model(&other, None)).await;
    assert_eq!(refused.status, 403, "{}", refused.text());
    let problem = refused.json();
    assert_eq!(problem["type"], "/problems/quota-exceeded");
    assert_eq!(
        (problem["quota"].clone(), problem["limit"].clone()),
        (json!("models"), json!(1))
    );
    assert_eq!(
        upload_sled(&app).await.status,
        200,
        "the stored files again"
    );

    let path = format!("/v1/models/{id}");
    let deleted = app.send(app::request("DELETE", &path, &[], None)).await;
    assert_eq!(deleted.status, 204);
    let tight = Overrides {
        stored_bytes: Some(bytes),
        ..Default::default()
    };
    app.store.set_quotas(deployment, &tight).await.unwrap();
    let refused = app.send(upload_model(&other, None)).await;
    assert_eq!(refused.status, 403, "{}", refused.text());
    assert_eq!(refused.json()["quota"], "stored_bytes");
    assert_eq!(refused.json()["requested"], bytes + 17);
    assert_eq!(
        upload_sled(&app).await.status,
        201,
        "exactly the quota fits"
    );
}

/// A model whose physics step takes longer than the limit (here 0 µs, which no step
/// meets) is refused with a 422 on `model` that names the limit, and nothing is stored;
/// `GET /v1/limits` shows it; under the default limit the same files upload.
#[tokio::test]
async fn a_model_stepping_past_the_time_limit_is_refused() {
    let mut limits = jobs::limits::Limits::default();
    limits.model.max_step_micros = 0;
    let app = App::start_with(0, limits).await;
    assert_eq!(
        app.get("/v1/limits").await.json()["model"]["max_step_micros"],
        0
    );
    let refused = upload_sled(&app).await;
    assert_eq!(field(&refused), "model");
    let message = refused.json()["errors"][0]["message"].to_string();
    assert!(
        message.contains("physics step takes") && message.contains("limit of 0 µs"),
        "{message}"
    );
    assert_eq!(app.get("/v1/models").await.json()["models"], json!([]));

    let app = App::start(0).await;
    assert_eq!(
        app.get("/v1/limits").await.json()["model"]["max_step_micros"],
        10_000
    );
    assert_eq!(upload_sled(&app).await.status, 201);
}

/// A compression bomb, 256 MiB of a model gzipped to a few hundred KiB and sent with
/// `Content-Encoding: gzip`, is refused (415) without being inflated, and stores
/// nothing; the same upload sent as is still works.
#[tokio::test]
async fn a_gzipped_upload_is_refused_without_being_inflated() {
    use std::io::Write;
    common::require("gzip");
    let mut parts = sled_parts();
    parts[0].2.resize(256 << 20, b' ');
    let plain = upload_model(&parts, None);
    let (head, body) = plain.into_parts();
    let body = axum::body::to_bytes(body, usize::MAX).await.unwrap();
    let mut gzip = std::process::Command::new("gzip")
        .args(["-9", "-c"])
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdin = gzip.stdin.take().unwrap();
    let writer = std::thread::spawn(move || stdin.write_all(&body).unwrap());
    let bomb = gzip.wait_with_output().unwrap().stdout;
    writer.join().unwrap();
    assert!(bomb.len() < 1 << 20, "{} bytes", bomb.len());
    let mut request = axum::http::Request::from_parts(head, axum::body::Body::from(bomb));
    request
        .headers_mut()
        .insert("content-encoding", "gzip".parse().unwrap());
    let app = App::start(0).await;
    let started = std::time::Instant::now();
    let refused = app.send(request).await;
    assert_eq!(refused.status, 415, "{}", refused.text());
    assert_eq!(
        refused.json()["type"],
        "/problems/unsupported-content-encoding"
    );
    assert!(started.elapsed().as_secs() < 5, "{:?}", started.elapsed());
    let usage = app.get("/v1/usage").await.json()["usage"].clone();
    assert_eq!(
        (usage["models"].clone(), usage["stored_bytes"].clone()),
        (json!(0), json!(0))
    );
    assert_eq!(upload_sled(&app).await.status, 201);
}
