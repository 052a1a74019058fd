//! Policy modules end to end: `gage train` writes `policy.wasm`, `gage policy` runs it in
//! wasmtime, and Node.js runs the same file unchanged with bit-identical actions.

use std::path::Path;
use std::process::{Command, Output};

use serde_json::{json, Value};

mod common;
use common::{action_bits, gage, require};

fn succeeded(out: Output) -> Output {
    assert!(
        out.status.success(),
        "gage failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn ok_json(out: Output) -> Value {
    serde_json::from_slice(&succeeded(out).stdout).expect("JSON on stdout")
}

/// A short training run; returns the path of its policy module.
fn trained_module(dir: &Path, spec: Value) -> String {
    let spec_path = dir.join("spec.json");
    std::fs::write(&spec_path, spec.to_string()).unwrap();
    let run = dir.join("run");
    succeeded(gage(&[
        "train",
        spec_path.to_str().unwrap(),
        "--out",
        run.to_str().unwrap(),
        "--quiet",
    ]));
    run.join("policy.wasm").to_str().unwrap().to_string()
}

fn pendulum(discrete: bool) -> Value {
    let mut spec = json!({
        "task": "pendulum",
        "total_steps": 2048,
        "seed": 5,
        "num_envs": 8,
        "ppo": {"num_steps_per_env": 128, "actor_hidden": [64, 64], "critic_hidden": [64, 64]}
    });
    if discrete {
        spec["action_space"] = json!({"type": "discrete", "bins": 11});
    }
    spec
}

/// Observations with exact f32 values (every printed value parses back to itself).
fn observations(rows: usize, dim: usize) -> String {
    let mut x: u32 = 12345;
    let obs: Vec<Vec<f32>> = (0..rows)
        .map(|_| {
            (0..dim)
                .map(|_| {
                    x = x.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                    (x >> 8) as f32 / (1u32 << 24) as f32 * 8.0 - 4.0
                })
                .collect()
        })
        .collect();
    serde_json::to_string(&obs).unwrap()
}

#[test]
fn node_runs_the_module_unchanged_with_bit_identical_actions() {
    require("node");
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/examples/node/run-policy.mjs");
    for discrete in [false, true] {
        let dir = tempfile::tempdir().unwrap();
        let module = trained_module(dir.path(), pendulum(discrete));
        let obs = observations(64, 3);
        for (mode, flag) in [
            ("deterministic", None),
            ("stochastic", Some("--stochastic")),
        ] {
            let mut args = vec!["policy", "act", &module, "--obs", &obs, "--seed", "9"];
            args.extend(flag);
            let wasmtime = ok_json(gage(&args));
            let out = Command::new("node")
                .args([script, &module, &obs, mode, "9"])
                .output()
                .expect("node runs");
            assert!(
                out.status.success(),
                "node failed: {}",
                String::from_utf8_lossy(&out.stderr)
            );
            let node: Value = serde_json::from_slice(&out.stdout).unwrap();
            assert_eq!(node["task"], "pendulum");
            assert_eq!(
                action_bits(&node["actions"]),
                action_bits(&wasmtime["actions"]),
                "discrete {discrete}, {mode}"
            );
        }
    }
}

#[test]
fn policy_eval_runs_a_module_and_refuses_the_wrong_task() {
    let dir = tempfile::tempdir().unwrap();
    let spec = pendulum(false);
    let module = trained_module(dir.path(), spec.clone());
    let eval = |extra: &[&str]| {
        let mut args = vec!["policy", "eval", &module, "--task", "pendulum"];
        args.extend_from_slice(extra);
        ok_json(gage(&args))
    };
    // The module scores what the run's deterministic evaluation of its network scored
    // (10 episodes seeded with the spec's seed), up to f32 rounding.
    let summary: Value = serde_json::from_str(
        &std::fs::read_to_string(Path::new(&module).with_file_name("summary.json")).unwrap(),
    )
    .unwrap();
    let seed = spec["seed"].to_string();
    let det = eval(&["--episodes", "10", "--seed", &seed]);
    for (ours, run) in [
        ("mean_goal_achievement", "deterministic_goal_achievement"),
        ("mean_return", "deterministic_return"),
    ] {
        let (ours, run) = (det[ours].as_f64().unwrap(), summary[run].as_f64().unwrap());
        assert!(
            (ours - run).abs() < 1e-4,
            "{ours} != {run}: {det} {summary}"
        );
    }
    let run = |seed: &str| eval(&["--episodes", "4", "--stochastic", "--seed", seed]);
    assert_eq!(run("3"), run("3"), "the same seed, the same episodes");
    assert_ne!(run("3")["mean_return"], det["mean_return"]);
    let wrong = gage(&["policy", "eval", &module, "--task", "cartpole"]);
    assert!(!wrong.status.success());
    assert!(String::from_utf8_lossy(&wrong.stderr).contains("trained on `pendulum`"));
    let garbage = dir.path().join("garbage.wasm");
    std::fs::write(&garbage, b"\0asm\x01\0\0\0junk").unwrap();
    let bad = gage(&[
        "policy",
        "eval",
        garbage.to_str().unwrap(),
        "--task",
        "pendulum",
    ]);
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("not a valid WebAssembly module"));
}

/// A recorded stochastic episode is reproduced by one instance of the module seeded with
/// the episode's sampler seed and fed the recorded observations in order: what a replay
/// in the browser checks.
#[test]
fn policy_eval_records_episodes_that_replay_bit_for_bit() {
    let dir = tempfile::tempdir().unwrap();
    let module = trained_module(dir.path(), pendulum(false));
    let file = dir.path().join("episodes.json");
    let report = ok_json(gage(&[
        "policy",
        "eval",
        &module,
        "--task",
        "pendulum",
        "--episodes",
        "3",
        "--stochastic",
        "--seed",
        "4",
        "--record",
        file.to_str().unwrap(),
        "--record-episodes",
        "2",
    ]));
    let rec: Value = serde_json::from_slice(&std::fs::read(&file).unwrap()).unwrap();
    assert_eq!(rec["task"], "pendulum");
    assert_eq!(rec["sampling"]["mode"], "stochastic");
    let episodes = rec["episodes"].as_array().unwrap();
    assert_eq!(episodes.len(), 2);
    assert_eq!(report["per_episode"].as_array().unwrap().len(), 3);
    for (i, ep) in episodes.iter().enumerate() {
        assert_eq!(ep["result"], report["per_episode"][i]);
        let steps = ep["steps"].as_array().unwrap();
        assert_eq!(steps.len() as u64, ep["result"]["length"].as_u64().unwrap());
        // The hinge's base and the rod.
        assert_eq!(steps[0]["poses"].as_array().unwrap().len(), 2);
        let obs: Vec<&Value> = steps.iter().map(|s| &s["observation"]).collect();
        let recorded: Vec<&Value> = steps.iter().map(|s| &s["action"]).collect();
        let seed = (4 + i).to_string();
        let replay = ok_json(gage(&[
            "policy",
            "act",
            &module,
            "--obs",
            &serde_json::to_string(&obs).unwrap(),
            "--stochastic",
            "--seed",
            &seed,
        ]));
        assert_eq!(
            action_bits(&replay["actions"]),
            action_bits(&json!(recorded)),
            "episode {i}"
        );
    }
    assert_ne!(
        episodes[0]["steps"][5]["action"], episodes[1]["steps"][5]["action"],
        "each episode has its own sampler"
    );
}
