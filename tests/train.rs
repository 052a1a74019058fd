//! `gage train` end to end: the real binary, real physics, real autograd.
//!
//! Learning tests use a fixed seed and thread count, so each outcome is reproducible; the
//! specs choose small networks and env counts so each run takes well under a minute.

use std::path::Path;

use serde_json::{json, Value};

mod common;
use common::{gage, without_wall_clock};

fn train(spec: &Value, dir: &Path) -> Value {
    let spec_path = dir.join("spec-in.json");
    std::fs::write(&spec_path, spec.to_string()).unwrap();
    let out = gage(&[
        "train",
        spec_path.to_str().unwrap(),
        "--out",
        dir.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(
        out.status.success(),
        "gage train failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    summary(dir)
}

fn summary(dir: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap()
}

fn small(task: &str, total_steps: u64, num_envs: usize, steps_per_env: usize) -> Value {
    json!({
        "task": task,
        "total_steps": total_steps,
        "seed": 1,
        "num_envs": num_envs,
        "ppo": {
            "num_steps_per_env": steps_per_env,
            "actor_hidden": [64, 64],
            "critic_hidden": [64, 64]
        }
    })
}

/// metrics.csv without the wall-clock columns, header first.
fn metric_rows(dir: &Path) -> Vec<Vec<String>> {
    without_wall_clock(&std::fs::read_to_string(dir.join("metrics.csv")).unwrap())
}

fn column(dir: &Path, name: &str) -> Vec<f64> {
    let text = std::fs::read_to_string(dir.join("metrics.csv")).unwrap();
    let mut lines = text.lines();
    let idx = lines
        .next()
        .unwrap()
        .split(',')
        .position(|h| h == name)
        .unwrap_or_else(|| panic!("no column {name}"));
    lines
        .map(|l| l.split(',').nth(idx).unwrap().parse().unwrap_or(f64::NAN))
        .collect()
}

/// The seeds each learning test trains: seed 1, or the comma-separated list in
/// `GAGE_LEARNING_SEEDS`. Each threshold is set below the worst of seeds 1-5 with a
/// margin (the figures beside each test, from `GAGE_LEARNING_SEEDS=1,2,3,4,5 cargo test
/// --test train -- --nocapture --test-threads 1`), so that it holds on any CPU kind: the
/// AVX-512 and AVX2 kernels sum in different orders, so trajectories part after a while.
/// A run reproduces bit for bit on the same CPU kind and thread count only.
fn learning_seeds() -> Vec<u64> {
    match std::env::var("GAGE_LEARNING_SEEDS") {
        Ok(list) => list
            .split(',')
            .map(|s| {
                s.trim()
                    .parse()
                    .expect("GAGE_LEARNING_SEEDS: seeds, comma-separated")
            })
            .collect(),
        Err(_) => vec![1],
    }
}

/// Trains `spec` once per learning seed, each in its own directory, handing `check` the
/// seed, the summary and the directory; prints what `check` returns (the figures its
/// thresholds are about) before it asserts anything else, so that a calibration run
/// shows every seed's figures.
fn for_each_seed(test: &str, spec: &Value, check: impl Fn(u64, &Value, &Path)) {
    for seed in learning_seeds() {
        let dir = tempfile::tempdir().unwrap();
        let mut spec = spec.clone();
        spec["seed"] = json!(seed);
        let s = train(&spec, dir.path());
        eprintln!("{test} seed {seed}: {s}");
        check(seed, &s, dir.path());
    }
}

/// Asserts that the run's summary has `metric` at or above `threshold`, naming the seed.
fn at_least(seed: u64, s: &Value, metric: &str, threshold: f64) {
    let value = s[metric].as_f64().unwrap();
    assert!(
        value >= threshold,
        "seed {seed}: {metric} {value} < {threshold}"
    );
}

/// Asserts that a cartpole run balances (last-100 mean return >= 475) and that its
/// exported module, run by `gage policy eval` in the sandbox, balances as well.
fn balances_with_its_module(seed: u64, s: &Value, dir: &Path) {
    let module = module_return(dir, "cartpole");
    eprintln!("  seed {seed}: the module's mean return {module}");
    at_least(seed, s, "final_episode_return", 475.0);
    assert!(
        module >= 475.0,
        "seed {seed}: the module's mean return {module} < 475"
    );
}

// Seeds 1-5 on an AMD EPYC (family 25, AVX2): last-100 return 500 and the module's 500
// on every seed.
#[test]
fn ppo_gage_balances_cartpole_continuous() {
    for_each_seed(
        "ppo_gage_cartpole",
        &small("cartpole", 240_000, 16, 128),
        |seed, s, dir| {
            balances_with_its_module(seed, s, dir);
            let sigma = column(dir, "sigma_mean");
            let g = column(dir, "g");
            assert!(g.iter().all(|g| (0.0..=1.0).contains(g)));
            assert!(
                sigma.last().unwrap() < &sigma[0],
                "seed {seed}: sigma falls as the goal is reached"
            );
        },
    );
}

/// The mean return of a run directory's `policy.wasm` over 20 episodes, run by `gage
/// policy eval` in the sandbox.
fn module_return(dir: &Path, task: &str) -> f64 {
    module_eval(dir, task)["mean_return"].as_f64().unwrap()
}

fn module_goal_achievement(dir: &Path, task: &str) -> f64 {
    module_eval(dir, task)["mean_goal_achievement"]
        .as_f64()
        .unwrap()
}

/// `gage policy eval` of a run directory's `policy.wasm` over 20 episodes, in the sandbox.
fn module_eval(dir: &Path, task: &str) -> Value {
    let module = dir.join("policy.wasm");
    let out = gage(&[
        "policy",
        "eval",
        module.to_str().unwrap(),
        "--task",
        task,
        "--episodes",
        "20",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

/// PPO with RND (table 4: extrinsic 2, intrinsic 1, normalized) learns cartpole too, and
/// its novelty bonus fades as the states it visits become familiar.
///
/// Seeds 1-5 on an AMD EPYC (family 25, AVX2): last-100 return 500 at 320k steps on every
/// seed; seed 4 holds 500 at 164k, dips to 450 at 225k and is back at 500 from 287k, so
/// the budget is 320k rather than the 240k where the other four already hold 500.
#[test]
fn ppo_rnd_balances_cartpole() {
    let mut spec = small("cartpole", 320_000, 16, 128);
    spec["exploration"] = json!({"type": "rnd"});
    // The module carries the policy alone, and balances as well.
    for_each_seed("ppo_rnd_cartpole", &spec, |seed, s, dir| {
        balances_with_its_module(seed, s, dir);
        let bonus = column(dir, "intrinsic_reward");
        assert!(
            bonus.last().unwrap() * 100.0 < bonus[0],
            "seed {seed}: the bonus fades: {} -> {}",
            bonus[0],
            bonus.last().unwrap()
        );
        let loss = column(dir, "predictor_loss");
        assert!(loss.last().unwrap() < &loss[0], "seed {seed}: {loss:?}");
    });
}

// Seeds 1-5 on an AMD EPYC (family 25, AVX2): last-100 return 500 on every seed.
#[test]
fn ppo_gage_balances_cartpole_discrete() {
    let mut spec = small("cartpole", 480_000, 16, 128);
    spec["action_space"] = json!({"type": "discrete", "bins": 11});
    for_each_seed("ppo_gage_cartpole_discrete", &spec, |seed, s, dir| {
        at_least(seed, s, "final_episode_return", 475.0);
        // The floor of paper 3.3 held for every action the rollouts took.
        let min_p = column(dir, "min_action_prob");
        let floor = column(dir, "min_action_prob_floor");
        for (p, f) in min_p.iter().zip(&floor) {
            assert!(
                p >= &(f * 0.999),
                "seed {seed}: min action probability {p} under the floor {f}"
            );
        }
    });
}

// Seeds 1-5 on an AMD EPYC (family 25, AVX2): goal achievement 0.855-0.906 in training,
// 0.865-0.929 deterministically.
#[test]
fn ppo_gage_swings_up_pendulum() {
    for_each_seed(
        "ppo_gage_pendulum",
        &small("pendulum", 200_000, 32, 64),
        |seed, s, _| {
            at_least(seed, s, "final_goal_achievement", 0.8);
            at_least(seed, s, "deterministic_goal_achievement", 0.8);
        },
    );
}

fn small_sac(task: &str, total_steps: u64) -> Value {
    json!({
        "task": task,
        "algorithm": "sac",
        "total_steps": total_steps,
        "seed": 1,
        "num_envs": 1,
        "sac": {
            "actor_hidden": [64, 64],
            "critic_hidden": [64, 64],
            "learning_starts": 1000,
            "log_every": 1000
        }
    })
}

// Seeds 1-5 on an AMD EPYC (family 25, AVX2): goal achievement 0.864-0.917 over the last
// 10 episodes, 0.883-0.919 deterministically.
#[test]
fn sac_gage_swings_up_pendulum() {
    for_each_seed(
        "sac_gage_pendulum",
        &small_sac("pendulum", 12_000),
        |seed, s, dir| {
            // Over the last 10 episodes.
            at_least(seed, s, "final_goal_achievement", 0.8);
            // GAGE ran: no temperature, and sigma_LB fell as g rose (the first row comes
            // 1000 steps in, by when g has risen on some seeds: 0.81 on seed 2).
            assert!(column(dir, "temperature").iter().all(|&t| t == 0.0));
            let lb = column(dir, "sigma_lb");
            let (first, last) = (lb[0], lb[lb.len() - 1]);
            assert!(last < 0.3 && first - last > 0.5, "seed {seed}: {lb:?}");
        },
    );
}

/// MaxInfoSAC (5 members, the code's defaults but for the members' width, small for a
/// small task) swings pendulum up: its information-gain bonus is traded off and its
/// ensemble learns the dynamics, and the exported module, which carries the actor alone,
/// swings up as well.
///
/// Seeds 1-5 on an AMD EPYC (family 25, AVX2), at 24k steps: goal achievement 0.909-0.946
/// over the last 10 episodes, 0.900-0.928 deterministically. The last 10 episodes are
/// noisy on the way (0.69-0.70 at 16k steps on seeds 2 and 3, 0.70 at 20k on seed 4),
/// hence 24k steps and the looser training threshold.
#[test]
fn maxinfo_sac_swings_up_pendulum() {
    let mut spec = small_sac("pendulum", 24_000);
    spec["exploration"] = json!({"type": "maxinfo", "ensemble_hidden": [32, 32]});
    for_each_seed("maxinfo_sac_pendulum", &spec, |seed, s, dir| {
        let module = module_goal_achievement(dir, "pendulum");
        eprintln!("  seed {seed}: the module's goal achievement {module}");
        at_least(seed, s, "final_goal_achievement", 0.8);
        at_least(seed, s, "deterministic_goal_achievement", 0.85);
        let beta = column(dir, "intrinsic_weight");
        assert!(
            beta.last().unwrap() < &0.8,
            "seed {seed}: beta was traded off: {beta:?}"
        );
        let loss = column(dir, "ensemble_loss");
        assert!(
            loss.last().unwrap() * 10.0 < loss[0],
            "seed {seed}: {loss:?}"
        );
        assert!(
            module >= 0.85,
            "seed {seed}: the module's goal achievement {module} < 0.85"
        );
    });
}

#[test]
fn same_spec_seed_and_threads_give_identical_metrics() {
    let a = tempfile::tempdir().unwrap();
    let b = tempfile::tempdir().unwrap();
    for task in ["pendulum", "cartpole"] {
        let mut spec = small(task, 4096, 8, 128);
        if task == "cartpole" {
            spec["action_space"] = json!({"type": "discrete"});
        }
        train(&spec, a.path());
        train(&spec, b.path());
        let (ra, rb) = (metric_rows(a.path()), metric_rows(b.path()));
        assert_eq!(ra.len(), 1 + 4, "a header and four iterations");
        assert_eq!(ra, rb, "{task}: metrics differ between identical runs");
    }
    let mut sac = small_sac("pendulum", 1600);
    sac["sac"]["learning_starts"] = json!(400);
    sac["sac"]["log_every"] = json!(400);
    // MaxInfoSAC computes its ensemble's gradient on another thread.
    let mut maxinfo = sac.clone();
    maxinfo["exploration"] = json!({"type": "maxinfo", "ensemble_hidden": [32, 32]});
    for (name, spec) in [("sac", sac), ("maxinfo", maxinfo)] {
        train(&spec, a.path());
        train(&spec, b.path());
        assert_eq!(metric_rows(a.path()).len(), 1 + 4);
        assert_eq!(
            metric_rows(a.path()),
            metric_rows(b.path()),
            "{name}: metrics differ"
        );
    }
}

/// Trains `spec` for `iterations` (checkpointing every `every`), then resumes to the end.
fn stop_and_resume(spec: &Value, dir: &Path, iterations: &str, every: &str) {
    let spec_path = dir.join("in.json");
    std::fs::write(&spec_path, spec.to_string()).unwrap();
    let d = dir.to_str().unwrap();
    let p = spec_path.to_str().unwrap();
    let first = gage(&[
        "train",
        p,
        "--out",
        d,
        "--quiet",
        "--max-iterations",
        iterations,
        "--checkpoint-every",
        every,
    ]);
    assert!(
        first.status.success(),
        "{}",
        String::from_utf8_lossy(&first.stderr)
    );
    // The last checkpoint is written at the stop.
    let state: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("checkpoint/state.json")).unwrap())
            .unwrap();
    assert_eq!(state["progress"]["iteration"].to_string(), iterations);
    let resumed = gage(&["train", "--resume", d, "--quiet"]);
    assert!(
        resumed.status.success(),
        "{}",
        String::from_utf8_lossy(&resumed.stderr)
    );
}

#[test]
fn a_resumed_run_continues_without_gaps_or_repeats() {
    let dir = tempfile::tempdir().unwrap();
    stop_and_resume(&small("pendulum", 8 * 1024, 8, 128), dir.path(), "5", "3");
    let its = column(dir.path(), "iteration");
    assert_eq!(its, (1..=8).map(|i| i as f64).collect::<Vec<_>>());
    let steps = column(dir.path(), "env_steps");
    assert_eq!(*steps.last().unwrap(), 8.0 * 1024.0);
    assert_eq!(summary(dir.path())["env_steps"], 8 * 1024);
}

#[test]
fn a_resumed_sac_run_continues_from_its_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let mut spec = small_sac("pendulum", 1500);
    spec["sac"]["learning_starts"] = json!(200);
    spec["sac"]["log_every"] = json!(300);
    stop_and_resume(&spec, dir.path(), "2", "10");
    assert_eq!(column(dir.path(), "iteration"), [1.0, 2.0, 3.0, 4.0, 5.0]);
    // The replay buffer is not saved: the resumed run refills it with its policy and
    // updates again once it holds a batch (256), so iteration 3 has fewer updates.
    let updates = column(dir.path(), "updates");
    assert_eq!(updates[1], 300.0);
    assert!(updates[2] > 0.0 && updates[2] < 300.0, "{updates:?}");
    assert_eq!(updates[3], 300.0);
}

#[test]
fn bad_specs_fail_with_the_field_named() {
    let dir = tempfile::tempdir().unwrap();
    let cases = [
        (json!({"task": "nope", "total_steps": 10}), "task"),
        (
            json!({"task": "pendulum", "total_steps": 10, "colour": 1}),
            "colour",
        ),
        (
            json!({"task": "pendulum", "total_steps": 10, "exploration": {"type": "gage", "sigma0": 0}}),
            "exploration.sigma0",
        ),
        (
            json!({"task": "pendulum", "total_steps": 10, "exploration": {"type": "gage", "sigma0": -0.5}}),
            "exploration.sigma0",
        ),
        (
            json!({"task": "cartpole", "total_steps": 10, "action_space": {"type": "discrete", "bins": 1}}),
            "action_space.bins",
        ),
        (json!({"task": "pendulum", "total_steps": 0}), "total_steps"),
        (
            json!({"task": "pendulum", "total_steps": -3}),
            "total_steps",
        ),
    ];
    for (spec, field) in cases {
        let path = dir.path().join("bad.json");
        std::fs::write(&path, spec.to_string()).unwrap();
        let out = gage(&[
            "train",
            path.to_str().unwrap(),
            "--out",
            dir.path().join("o").to_str().unwrap(),
        ]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{spec} was accepted");
        assert!(
            err.contains(&format!("{field}:")),
            "{spec}: error does not name `{field}`: {err}"
        );
        assert!(!err.contains("panicked"), "{err}");
    }
}

/// `gage bench --json`: every ratio's reference is a figure measured in the same run and
/// listed beside it, never a number quoted from elsewhere; the table names the CPU.
#[test]
fn bench_lists_every_ratios_reference_beside_it() {
    let out = gage(&["bench", "--only", "step", "--seconds", "0.5", "--json"]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.lines().any(|l| l.starts_with("CPU: ")), "{stdout}");
    let figures: Vec<Value> = stdout
        .lines()
        .filter(|l| l.starts_with('{'))
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let ratios: Vec<&Value> = figures
        .iter()
        .filter(|f| f.get("ratio").is_some())
        .collect();
    assert!(ratios.len() >= 2, "{stdout}");
    for ratio in ratios {
        let reference = figures
            .iter()
            .find(|f| f["name"] == ratio["reference"])
            .unwrap_or_else(|| panic!("{ratio}: its reference is not listed"));
        let expected = ratio["value"].as_f64().unwrap() / reference["value"].as_f64().unwrap();
        assert!(
            (ratio["ratio"].as_f64().unwrap() - expected).abs() < 1e-9 * expected,
            "{ratio}"
        );
    }
}

#[test]
fn tasks_lists_the_catalog() {
    let out = gage(&["tasks", "--json"]);
    assert!(out.status.success());
    let catalog: Value = serde_json::from_slice(&out.stdout).unwrap();
    let names: Vec<&str> = catalog
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t["name"].as_str().unwrap())
        .collect();
    assert_eq!(
        names,
        [
            "cartpole",
            "cartpole_swingup",
            "pendulum",
            "mountain_car",
            "decoy",
            "ant_beam",
            "ant_ball_pole",
            "biped_tightrope",
            "ant_dribble",
            "cheetah_flip"
        ]
    );
    // By name, so that a task added to the catalog moves no index here.
    let task = |name: &str| -> &Value {
        let tasks = catalog.as_array().unwrap();
        tasks.iter().find(|t| t["name"] == name).unwrap()
    };
    let pendulum = task("pendulum");
    assert_eq!(pendulum["observations"].as_array().unwrap().len(), 3);
    assert_eq!(pendulum["reward_terms"][0]["kind"], "goal");
    let car = task("mountain_car");
    assert_eq!(car["reward_terms"][0]["name"], "flag");
    assert_eq!(car["reward_terms"][0]["kind"], "goal");
    let decoy = task("decoy");
    assert_eq!(decoy["reward_terms"][0]["name"], "goal");
    assert_eq!(decoy["reward_terms"][1]["kind"], "auxiliary");
    // The locomotion tasks: table 1's terms, one goal term paying at most 1 per step.
    let locomotion = [
        "ant_beam",
        "ant_ball_pole",
        "biped_tightrope",
        "ant_dribble",
        "cheetah_flip",
    ];
    for name in locomotion {
        let terms = task(name)["reward_terms"].as_array().unwrap();
        let goals: Vec<&Value> = terms.iter().filter(|t| t["kind"] == "goal").collect();
        assert_eq!(goals.len(), 1, "{name}");
        assert_eq!(goals[0]["max_per_step"], 1.0);
        assert!(terms.iter().any(|t| t["name"] == "alive"), "{name}");
    }
    let beam = task("ant_beam");
    assert_eq!(beam["actions"].as_array().unwrap().len(), 12);
    assert_eq!(beam["reward_terms"][0]["weight"], 1.0);
}

#[test]
fn report_summarizes_runs_into_a_table_and_plots() {
    let runs = tempfile::tempdir().unwrap();
    for (config, exploration) in [
        ("ppo_entropy", json!({"type": "entropy", "coef": 0.01})),
        ("ppo_gage", json!({"type": "gage", "sigma0": 0.5})),
    ] {
        for seed in [1, 2] {
            let dir = runs
                .path()
                .join("cheetah_flip")
                .join(config)
                .join(format!("seed{seed}"));
            std::fs::create_dir_all(&dir).unwrap();
            let mut spec = small("cheetah_flip", 4 * 16 * 3, 4, 16);
            spec["seed"] = json!(seed);
            spec["exploration"] = exploration.clone();
            // No penalty terms: the auxiliary return is alive plus orientation, at least
            // the 0.16 that alive pays over 8 steps, more than half of what standing still
            // earns (0.24); and 8 steps are far too few to spin the cheetah up. So the
            // vanilla runs show the trap whatever their actions.
            spec["task_params"] = json!({
                "episode_length": 8,
                "weights": {"action_l2": 0, "energy": 0, "joint_limits": 0}
            });
            train(&spec, &dir);
        }
    }
    let out_dir = runs.path().join("results");
    let out = gage(&[
        "report",
        runs.path().to_str().unwrap(),
        "--out",
        out_dir.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let table = std::fs::read_to_string(out_dir.join("summary.md")).unwrap();
    let rows: Vec<&str> = table
        .lines()
        .filter(|l| l.starts_with("| cheetah_flip"))
        .collect();
    assert_eq!(rows.len(), 2, "{table}");
    assert!(rows[0].contains("| ppo_entropy | 2 | 192 |"), "{}", rows[0]);
    // Standing still for 8 steps, as the trap's yardstick: (alive 1 + orientation 0.5) x dt.
    assert!(rows[0].contains("(0.24)"), "{}", rows[0]);
    // The trap is judged on the vanilla row only.
    assert!(rows[0].ends_with("| shown |"), "{}", rows[0]);
    assert!(rows[1].ends_with("|  |"), "{}", rows[1]);
    let svg = std::fs::read_to_string(out_dir.join("cheetah_flip.svg")).unwrap();
    for label in [
        "episode return",
        "goal achievement",
        "mean sigma",
        "ppo_gage",
        "ppo_gage: sigma_LB",
    ] {
        assert!(svg.contains(label), "{label} missing from the plot");
    }
    assert!(
        !svg.contains("ppo_entropy: sigma_LB"),
        "the entropy baseline has no floor to draw"
    );
}

/// `gage sweep`: 2 configurations x 2 seeds of short cartpole runs. The summary's means,
/// sds and intervals are those of the children's own metrics; a second invocation finds
/// every child done and trains nothing; the report's plot is there.
#[test]
fn a_local_sweep_summarizes_its_children_and_resumes() {
    use engine::sweep::stats::{bootstrap_interval, final_value, mean, sd};
    let dir = tempfile::tempdir().unwrap();
    let sweep = json!({
        "name": "clip",
        "base": small("cartpole", 4096, 4, 128),
        "grid": {"ppo.clip_param": [0.2, 0.1]},
        "seeds": 2,
        "success": {"metric": "episode_return", "at_least": 20.0}
    });
    let file = dir.path().join("sweep.json");
    std::fs::write(&file, sweep.to_string()).unwrap();
    let out = dir.path().join("out");
    let run = || {
        gage(&[
            "sweep",
            file.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--parallel",
            "2",
        ])
    };
    let first = run();
    assert!(
        first.status.success(),
        "{}",
        String::from_utf8_lossy(&first.stderr)
    );
    assert!(String::from_utf8_lossy(&first.stdout).contains("4 to train"));

    let summary = std::fs::read_to_string(out.join("summary.csv")).unwrap();
    let rows: Vec<Vec<String>> = summary
        .lines()
        .skip(1)
        .map(|l| {
            // the quoted `values` cell holds no comma here
            l.split(',')
                .map(|c| c.trim_matches('"').to_string())
                .collect()
        })
        .collect();
    // episode_return, goal_achievement, then the policy module's return and goal
    // achievement, each for c0 and c1
    assert_eq!(rows.len(), 8, "{summary}");
    for row in rows.iter().filter(|r| !r[2].starts_with("policy_")) {
        let (conf, metric) = (&row[0], &row[2]);
        let finals: Vec<f64> = [1, 2]
            .iter()
            .map(|seed| {
                let d = out.join(format!("runs/cartpole/{conf}/seed{seed}"));
                final_value(&column(&d, metric))
            })
            .collect();
        let num = |i: usize| row[i].parse::<f64>().unwrap();
        assert_eq!(num(3), 2.0);
        assert!((num(4) - mean(&finals)).abs() < 1e-9, "{row:?}");
        assert!((num(5) - sd(&finals)).abs() < 1e-9, "{row:?}");
        let (lo, hi) = bootstrap_interval(&finals);
        assert!(
            (num(6) - lo).abs() < 1e-9 && (num(7) - hi).abs() < 1e-9,
            "{row:?}"
        );
        let fraction = num(8);
        assert!((0.0..=1.0).contains(&fraction), "{row:?}");
    }
    // The modules really ran: deterministically these short runs already balance well
    // past the ~9 steps an unbalanced pole lasts (55-420 here).
    for row in rows.iter().filter(|r| r[2] == "policy_return") {
        assert!(row[4].parse::<f64>().unwrap() > 20.0, "{row:?}");
    }
    assert!(out.join("report/cartpole.svg").exists());
    let pairs = std::fs::read_to_string(out.join("pairwise.csv")).unwrap();
    assert!(pairs.contains("\ngoal_achievement,c0,c1,2,2,"), "{pairs}");
    assert!(std::fs::read_to_string(out.join("summary.md"))
        .unwrap()
        .contains("ppo.clip_param = 0.1"));

    let again = run();
    assert!(
        again.status.success(),
        "{}",
        String::from_utf8_lossy(&again.stderr)
    );
    assert!(String::from_utf8_lossy(&again.stdout).contains("0 to train"));
    assert_eq!(
        std::fs::read_to_string(out.join("summary.csv")).unwrap(),
        summary
    );
}

/// `gage holm` over the committed tables of the controls campaign's first four files:
/// one family of all their hypotheses, in their order, where each adjusted p is at least
/// what its file's own smaller family gave and the smallest p is multiplied by the whole
/// family's size.
#[test]
fn holm_adjusts_finished_sweeps_tables_as_one_family() {
    let results = Path::new(env!("CARGO_MANIFEST_DIR")).join("experiments/controls/results");
    let tables: Vec<std::path::PathBuf> = [
        "mountain_car_floors",
        "mountain_car_fixed_lr",
        "mountain_car_sac_matched",
        "pendulum_sac_matched",
    ]
    .iter()
    .map(|stem| results.join(stem).join("hypotheses.csv"))
    .collect();
    let dir = tempfile::tempdir().unwrap();
    let mut args = vec!["holm".to_string()];
    args.extend(tables.iter().map(|t| t.to_str().unwrap().to_string()));
    args.extend([
        "--out".to_string(),
        dir.path().to_str().unwrap().to_string(),
    ]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let run = gage(&args);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );

    // (p, Holm p) per row: the last two cells, after the quoted names.
    let ps = |text: &str| -> Vec<(f64, f64)> {
        text.lines()
            .skip(1)
            .map(|l| {
                let mut cells = l.rsplit(',');
                let holm = cells.next().unwrap().parse().unwrap();
                (cells.next().unwrap().parse().unwrap(), holm)
            })
            .collect()
    };
    let own: Vec<(f64, f64)> = tables
        .iter()
        .flat_map(|t| ps(&std::fs::read_to_string(t).unwrap()))
        .collect();
    let family = ps(&std::fs::read_to_string(dir.path().join("hypotheses.csv")).unwrap());
    assert_eq!(family.len(), own.len());
    assert!(own.len() > 40, "the four files hold 44 hypotheses");
    for ((p, holm), (own_p, own_holm)) in family.iter().zip(&own) {
        assert_eq!(p, own_p, "the same hypotheses in the same order");
        assert!(
            holm >= own_holm && *holm <= 1.0,
            "{holm} against {own_holm}"
        );
    }
    let smallest = family.iter().map(|(p, _)| *p).fold(f64::INFINITY, f64::min);
    let adjusted = family.iter().find(|(p, _)| *p == smallest).unwrap().1;
    assert!((adjusted - (own.len() as f64 * smallest).min(1.0)).abs() < 1e-15);
    let md = std::fs::read_to_string(dir.path().join("hypotheses.md")).unwrap();
    assert!(md.contains(&format!("all {} of them", own.len())), "{md}");
}

/// The sweep files of an experiment directory, expanded (every child a valid job), by
/// file name.
fn experiment_sweeps(dir: &str) -> Vec<engine::sweep::Expansion> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join(dir);
    let mut paths: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|entry| entry.unwrap().path())
        .collect();
    paths.sort();
    let mut out = Vec::new();
    for path in paths {
        // Beside the files: `results/`, what `gage sweep` made of them.
        if path.extension().is_none_or(|x| x != "json") {
            continue;
        }
        let sweep = engine::sweep::SweepSpec::from_json(&std::fs::read_to_string(&path).unwrap())
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        out.push(
            sweep
                .expand()
                .unwrap_or_else(|e| panic!("{}: {e}", path.display())),
        );
    }
    out
}

/// The sweep files under experiments/ expand: every child is a valid job.
#[test]
fn the_experiment_sweep_files_expand() {
    let local_optima = experiment_sweeps("experiments/local_optima");
    assert_eq!(local_optima.len(), 5);
    for e in &local_optima {
        // vanilla PPO (entropy 0.01), PPO-GAGE, table 2's tuned entropy: 3 seeds each
        assert_eq!((e.configurations.len(), e.children.len()), (3, 9));
    }
    let traps = experiment_sweeps("experiments/traps");
    let sizes: Vec<(usize, usize)> = traps
        .iter()
        .map(|e| (e.configurations.len(), e.children.len()))
        .collect();
    // By file name, 10 seeds each. decoy_ppo and mountain_car_ppo: entropy 0.01, none,
    // GAGE at sigma0 0.5 and 1, four more entropy coefficients, RND.
    // mountain_car_discrete_ppo (11 bins): entropy 0.01, GAGE, four more coefficients,
    // GAGE at delta_z0 -1 (added after the others had run).
    // decoy_sac, mountain_car_sac and pendulum_sac: SAC-v2, SAC-GAGE, MaxInfoSAC;
    // mountain_car_sac also SAC-GAGE at sigma0 2 (added after the first three had run).
    assert_eq!(
        sizes,
        [(9, 90), (3, 30), (7, 70), (9, 90), (4, 40), (3, 30)]
    );
    // Locomotion at 5M steps: ant_dribble and cheetah_flip, entropy 0.01 against GAGE,
    // 5 seeds each.
    let locomotion = experiment_sweeps("experiments/locomotion");
    let sizes: Vec<(usize, usize)> = locomotion
        .iter()
        .map(|e| (e.configurations.len(), e.children.len()))
        .collect();
    assert_eq!(sizes, [(2, 10), (2, 10)]);
    // Figure 3, by file name: cartpole_swingup at five control weights, then pendulum at
    // six torque weights; entropy 0.01, GAGE and the tuned entropy coefficient, 10 seeds
    // each. The tuning grid (entropy 0.01 and four more coefficients) runs at one weight
    // per task, 0.02 on the normalized action (cartpole 0.02, pendulum 0.005).
    let figure3 = experiment_sweeps("experiments/traps/figure3");
    let sizes: Vec<(usize, usize)> = figure3
        .iter()
        .map(|e| (e.configurations.len(), e.children.len()))
        .collect();
    let (tuning, tuned) = ((6, 60), (3, 30));
    assert_eq!(
        sizes,
        [
            tuned, tuned, tuning, tuned, tuned, // cartpole_swingup 0.005 ... 0.2
            tuning, tuned, tuned, tuned, tuned, tuned, // pendulum 0.005 ... 0.64
        ]
    );
}

#[test]
fn a_template_over_a_model_file_trains_and_its_module_runs_on_that_model() {
    let dir = tempfile::tempdir().unwrap();
    let fixtures = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures");
    let model = fixtures.join("sled.xml");
    let model = model.to_str().unwrap();
    let inspected = gage(&["model", "inspect", model, "--json"]);
    assert!(
        inspected.status.success(),
        "{}",
        String::from_utf8_lossy(&inspected.stderr)
    );
    let summary: Value = serde_json::from_slice(&inspected.stdout).unwrap();
    assert_eq!(summary["dof"], 2);
    // The spec leaves out the model's id: --model fills it in.
    let spec = json!({"task": "forward", "model": {"forward": {"frame_skip": 2}},
        "task_params": {"episode_length": 40}, "total_steps": 1024, "seed": 1, "num_envs": 4,
        "ppo": {"num_steps_per_env": 128, "actor_hidden": [16, 16], "critic_hidden": [16, 16]}});
    let spec_path = dir.path().join("spec.json");
    std::fs::write(&spec_path, spec.to_string()).unwrap();
    let out = dir.path().join("run");
    let trained = gage(&[
        "train",
        spec_path.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--model",
        model,
        "--quiet",
    ]);
    assert!(
        trained.status.success(),
        "{}",
        String::from_utf8_lossy(&trained.stderr)
    );
    let written: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("spec.json")).unwrap()).unwrap();
    assert_eq!(written["model"]["id"], summary["id"]);
    let module = out.join("policy.wasm");
    let eval = |extra: &[&str]| {
        let mut args = vec![
            "policy",
            "eval",
            module.to_str().unwrap(),
            "--task",
            "forward",
        ];
        args.extend_from_slice(extra);
        gage(&args)
    };
    let ran = eval(&["--episodes", "2", "--model", model]);
    assert!(
        ran.status.success(),
        "{}",
        String::from_utf8_lossy(&ran.stderr)
    );
    let report: Value = serde_json::from_slice(&ran.stdout).unwrap();
    assert_eq!(report["per_episode"][0]["length"], 40);
    let without = eval(&["--episodes", "1"]);
    assert!(!without.status.success());
    assert!(String::from_utf8_lossy(&without.stderr).contains("--model"));
}

/// A sweep file pins its model by id; `gage sweep --model FILE` trains every child on
/// that file and summarizes them; without the file the sweep is refused before any child
/// trains.
#[test]
fn a_sweep_over_a_model_trains_every_child_on_the_file_its_id_names() {
    let dir = tempfile::tempdir().unwrap();
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/sled.xml");
    let model = model.to_str().unwrap();
    let inspected = gage(&["model", "inspect", model, "--json"]);
    let id = serde_json::from_slice::<Value>(&inspected.stdout).unwrap()["id"].clone();
    let sweep = json!({"name": "sled", "seeds": 1,
        "base": {"task": "forward", "model": {"id": id, "forward": {"frame_skip": 2}},
            "task_params": {"episode_length": 40}, "total_steps": 512, "num_envs": 4,
            "ppo": {"num_steps_per_env": 64, "actor_hidden": [8], "critic_hidden": [8]}},
        "grid": {"exploration": [{"type": "gage"}, {"type": "gage", "floor": "constant"}]},
        "hypotheses": [{"name": "the floors differ", "metric": "episode_return",
                        "configuration": 1, "against": 0}]});
    let file = dir.path().join("sled.json");
    std::fs::write(&file, sweep.to_string()).unwrap();
    let out = dir.path().join("out");
    let run = |extra: &[&str]| common::gage_sweep(&file, &out, extra);
    let refused = run(&[]);
    assert!(!refused.status.success());
    assert!(
        String::from_utf8_lossy(&refused.stderr).contains("model"),
        "{}",
        String::from_utf8_lossy(&refused.stderr)
    );
    assert!(!out.join("runs").exists(), "nothing trained");
    let ran = run(&["--model", model]);
    assert!(
        ran.status.success(),
        "{}",
        String::from_utf8_lossy(&ran.stderr)
    );
    for c in ["c0", "c1"] {
        let spec: Value = serde_json::from_str(
            &std::fs::read_to_string(out.join(format!("runs/forward/{c}/seed1/spec.json")))
                .unwrap(),
        )
        .unwrap();
        assert_eq!(spec["model"]["id"], id);
    }
    let summary = std::fs::read_to_string(out.join("summary.csv")).unwrap();
    assert_eq!(summary.lines().count(), 1 + 2 * 4, "{summary}");
    let tested = std::fs::read_to_string(out.join("hypotheses.csv")).unwrap();
    assert!(
        tested.contains("sled,\"the floors differ\",episode_return,c1,c0,1,1,"),
        "{tested}"
    );
}
