//! `gage bench`: throughput of the simulation, of PPO end to end, and of one network
//! training step. Each figure is the median of repeated timed runs in this process; ratios
//! are against a reference measured in the same run: our own (the simulation alone, the
//! matrix products alone) or a peer's (PyTorch, Stable-Baselines3, MuJoCo) run by its
//! script under `bench/` from its venv, when that is installed; a peer that is not
//! installed gives no ratio.
//!
//! With `--json`, each figure is also printed as one JSON object on its own line (the
//! table's lines never start with `{`): a stable `name`, `value` and `unit`, and where
//! the figure has one, `reference` (the name of the figure it is compared with) and
//! `ratio` (value / the reference's value).

use std::cell::RefCell;
use std::collections::HashSet;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use anyhow::{Context, Result};
use engine::env::VecEnv;
use engine::nn::matmul::{matmul, Matrix};
use engine::nn::Activation;
use engine::nn::{self, NamedTensor, CHUNK_ROWS};
use engine::spec::JobSpec;
use engine::tasks::model_robot::ModelRobot;
use engine::tasks::robots::Robot;
use engine::tasks::{self, TaskParams, TaskSource};
use engine::train::Trainer;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;
use rayon::prelude::*;
use serde_json::{json, Value};

/// Where the figures go besides the table.
pub struct Figures {
    json: bool,
    /// The figures printed so far, so that a ratio's reference is always among them.
    listed: RefCell<HashSet<String>>,
}

impl Figures {
    /// A figure without a reference.
    fn plain(&self, name: &str, value: f64, unit: &str) {
        if self.json && self.listed.borrow_mut().insert(name.to_string()) {
            println!("{}", json!({"name": name, "value": value, "unit": unit}));
        }
    }

    /// A figure compared with `reference`, another figure's name and value in the same
    /// unit, which is listed first unless it already was.
    fn compared(&self, name: &str, value: f64, unit: &str, reference: (&str, f64)) {
        let (reference, of) = reference;
        self.plain(reference, of, unit);
        if self.json && self.listed.borrow_mut().insert(name.to_string()) {
            let line = json!({"name": name, "value": value, "unit": unit,
                              "reference": reference, "ratio": value / of});
            println!("{line}");
        }
    }
}

/// Runs `f` repeatedly for about `seconds`, in `rounds` timed rounds; returns the median
/// rate (work units per second) of the rounds.
fn median_rate(seconds: f64, rounds: usize, mut f: impl FnMut() -> u64) -> f64 {
    let mut rates = Vec::with_capacity(rounds);
    for _ in 0..rounds {
        let start = Instant::now();
        let mut work = 0;
        while start.elapsed().as_secs_f64() < seconds / rounds as f64 {
            work += f();
        }
        rates.push(work as f64 / start.elapsed().as_secs_f64());
    }
    rates.sort_by(f64::total_cmp);
    rates[rounds / 2]
}

/// The benchmark groups, in the order they run.
pub const GROUPS: &[&str] = &["simulation", "ppo", "sac", "step", "policy", "models"];

pub fn run(seconds: f64, only: Option<&str>, json: bool) -> Result<()> {
    let out = Figures {
        json,
        listed: RefCell::default(),
    };
    let threads = rayon::current_num_threads();
    println!("gage bench: {threads} threads, {seconds} s per figure, medians of 5 rounds");
    // The kernels, and so the figures, differ by CPU kind: every table names its CPU.
    println!("CPU: {}\n", cpu_kind());
    let wanted = |g: &str| only.is_none_or(|o| o == g);
    if let Some(o) = only.filter(|o| !GROUPS.contains(o)) {
        anyhow::bail!("unknown group `{o}`; the groups are {}", GROUPS.join(", "));
    }
    if wanted("simulation") {
        simulation(seconds, threads, &out)?;
    }
    if wanted("ppo") {
        ppo_end_to_end(seconds.max(4.0), &out)?;
        rnd_cost(seconds.max(4.0), &out)?;
        time_to_solve(&out)?;
        ppo_locomotion(seconds.max(4.0), &out)?;
    }
    if wanted("sac") {
        sac_end_to_end(seconds.max(4.0), &out)?;
        maxinfo_cost(seconds.max(4.0), &out)?;
    }
    if wanted("step") {
        training_step(seconds, &out)?;
    }
    if wanted("policy") {
        policy_module(seconds, &out)?;
    }
    if wanted("models") {
        models_against_mujoco(seconds, &out)?;
    }
    Ok(())
}

/// The CPU's model name (Linux's /proc/cpuinfo) and its widest vector extension.
fn cpu_kind() -> String {
    let model = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|info| {
            let line = info.lines().find(|l| l.starts_with("model name"))?;
            Some(line.split_once(':')?.1.trim().to_string())
        })
        .unwrap_or_else(|| "unknown model".to_string());
    format!("{model}, {}", vector_extension())
}

#[cfg(target_arch = "x86_64")]
fn vector_extension() -> &'static str {
    if std::arch::is_x86_feature_detected!("avx512f") {
        "AVX-512"
    } else if std::arch::is_x86_feature_detected!("avx2") {
        "AVX2, no AVX-512"
    } else {
        "neither AVX2 nor AVX-512"
    }
}

#[cfg(not(target_arch = "x86_64"))]
fn vector_extension() -> &'static str {
    "no x86-64 vector extensions"
}

/// This process's CPU time in seconds (all threads).
fn cpu_seconds() -> f64 {
    let mut t = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `t` is a valid timespec for the call to write.
    unsafe { libc::clock_gettime(libc::CLOCK_PROCESS_CPUTIME_ID, &mut t) };
    t.tv_sec as f64 + t.tv_nsec as f64 * 1e-9
}

/// The robots `models_against_mujoco` steps besides the catalog's own, by the Python
/// package that holds the file and its directory there: gymnasium's quadruped, planar
/// runner and heaviest, and dm_control's quadruped (tendon servos, coupled legs, an
/// ellipsoid torso).
const MUJOCO_MODELS: &[(&str, &str, &str)] = &[
    ("gymnasium", "envs/mujoco/assets", "ant.xml"),
    ("gymnasium", "envs/mujoco/assets", "half_cheetah.xml"),
    ("gymnasium", "envs/mujoco/assets", "humanoid.xml"),
    ("dm_control", "suite", "quadruped.xml"),
];

/// Physics steps per CPU-second of gymnasium's and dm_control's MJCF files in rapier (as
/// the `forward` template builds them: multibody joints, one thread) and in MuJoCo, from
/// the same files with the same time step, in this run: MuJoCo through
/// `bench/mujoco_step.py` in the test venv (`target/py-venv`, which scripts/test makes
/// with mujoco, gymnasium and dm-control).
fn models_against_mujoco(seconds: f64, out: &Figures) -> Result<()> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let python = root.join("target/py-venv/bin/python");
    if !python.exists() {
        println!(
            "models: {} is missing (scripts/test makes it with mujoco and gymnasium); skipped\n",
            python.display()
        );
        return Ok(());
    }
    let mut files = Vec::new();
    for (package, dir, file) in MUJOCO_MODELS {
        let code = format!(
            "import {package}, os; print(os.path.join(os.path.dirname({package}.__file__), '{dir}'))"
        );
        let found = Command::new(&python)
            .args(["-c", &code])
            .output()
            .with_context(|| format!("finding {package}'s models"))?;
        let dir = std::path::PathBuf::from(String::from_utf8_lossy(&found.stdout).trim());
        files.push(dir.join(file));
    }
    let scratch = std::env::temp_dir().join(format!("gage-bench-{}", std::process::id()));
    std::fs::create_dir_all(&scratch)?;
    files.extend(catalog_robots_on_a_floor(&scratch)?);
    let mut args = vec!["--seconds".to_string(), seconds.to_string()];
    args.extend(files.iter().map(|f| f.display().to_string()));
    let mujoco = ScriptFigures::run(&python, "mujoco_step.py", &args)?;
    let version = mujoco.version("mujoco");
    println!("physics steps per CPU-second, zero control, one thread: rapier (multibody joints) against MuJoCo {version}");
    println!(
        "{:<20} {:>12} {:>12} {:>8}",
        "model", "rapier", "MuJoCo", "ratio"
    );
    for path in &files {
        let stem = path
            .file_stem()
            .and_then(|s| s.to_str())
            .context("a model file's name")?;
        let ours = physics_steps_per_cpu_second(path, seconds)?;
        let name = format!("physics.mujoco.{stem}");
        let theirs = mujoco.value(&name)?;
        println!(
            "{stem:<20} {ours:>12.0} {theirs:>12.0} {:>7.2}x",
            ours / theirs
        );
        out.plain(&name, theirs, "steps/cpu-s");
        out.compared(
            &format!("physics.rapier.{stem}"),
            ours,
            "steps/cpu-s",
            (&name, theirs),
        );
    }
    println!();
    std::fs::remove_dir_all(&scratch)?;
    Ok(())
}

/// The catalog's robots (their files are in `engine/robots/`) standing on a floor, written
/// under `dir` as `catalog_<robot>.xml` for both engines to step.
fn catalog_robots_on_a_floor(dir: &Path) -> Result<Vec<PathBuf>> {
    [Robot::Quadruped, Robot::Biped, Robot::Cheetah]
        .into_iter()
        .map(|robot| {
            let path = dir.join(format!("catalog_{}", robot.file().0));
            std::fs::write(&path, robot.on_a_floor())?;
            Ok(path)
        })
        .collect()
}

/// Steps the model whose description is `file` with zero control on this thread, as the
/// `forward` template builds and drives it (its servos holding their zero targets, its
/// tendons' drives and activation filters stepped), for about `seconds` of CPU time, and
/// returns the physics steps per CPU-second.
pub fn physics_steps_per_cpu_second(file: &Path, seconds: f64) -> Result<f64> {
    let model = crate::model::load(file)?;
    let mut robot = ModelRobot::new(&model, None);
    robot.drive(&vec![0.0; model.summary().actuators.len()]);
    let start = cpu_seconds();
    let mut steps = 0u64;
    while cpu_seconds() - start < seconds {
        robot.step(100);
        steps += 100;
    }
    Ok(steps as f64 / (cpu_seconds() - start))
}

fn simulation(seconds: f64, threads: usize, out: &Figures) -> Result<()> {
    println!("simulation (random actions, auto-reset)");
    println!(
        "  {:<18} {:>14} {:>16} {:>14} {:>9}",
        "task", "ctrl steps/s 1c", "physics steps/s 1c", "ctrl steps/s all", "speed-up"
    );
    for name in tasks::names() {
        let info = tasks::info(name).expect("catalog task");
        let mut rng = Pcg64::seed_from_u64(1);
        // One core: a single environment stepped on this thread.
        let source = TaskSource::catalog(name).expect("catalog task");
        let mut one = VecEnv::new(&source, &TaskParams::default(), 1, 1, 0);
        let mut a = vec![0.0f32; info.action_dim()];
        let single = median_rate(seconds, 5, || {
            for _ in 0..100 {
                a.iter_mut().for_each(|x| *x = rng.random_range(-1.0..1.0));
                one.step(&a);
            }
            100
        });
        let n = 32 * threads;
        let mut many = VecEnv::new(&source, &TaskParams::default(), n, 1, 0);
        let mut a = vec![0.0f32; n * info.action_dim()];
        let all = median_rate(seconds, 5, || {
            a.iter_mut().for_each(|x| *x = rng.random_range(-1.0..1.0));
            many.step(&a);
            n as u64
        });
        println!(
            "  {:<18} {:>14.0} {:>16.0} {:>14.0} {:>8.2}x",
            name,
            single,
            single * info.physics_substeps as f64,
            all,
            all / single
        );
        let one_core = format!("simulation.{name}.ctrl_steps_per_s.1_core");
        out.plain(&one_core, single, "steps/s");
        out.plain(
            &format!("simulation.{name}.physics_steps_per_s.1_core"),
            single * info.physics_substeps as f64,
            "steps/s",
        );
        out.compared(
            &format!("simulation.{name}.ctrl_steps_per_s.all_cores"),
            all,
            "steps/s",
            (&one_core, single),
        );
    }
    println!();
    Ok(())
}

fn ppo_end_to_end(seconds: f64, out: &Figures) -> Result<()> {
    let spec = JobSpec::from_json(
        r#"{"task": "pendulum", "total_steps": 100000000, "num_envs": 32, "seed": 1,
            "ppo": {"num_steps_per_env": 64, "actor_hidden": [64, 64], "critic_hidden": [64, 64]}}"#,
    )?;
    let mut t = Trainer::new(&spec)?;
    let (mut steps, mut sim, mut upd) = (0u64, 0.0, 0.0);
    let start = Instant::now();
    while start.elapsed().as_secs_f64() < seconds {
        let m = t.iterate()?;
        steps += 32 * 64;
        sim += m.collection_seconds;
        upd += m.update_seconds;
    }
    let wall = start.elapsed().as_secs_f64();
    let rate = steps as f64 / wall;
    println!("PPO-GAGE end to end, pendulum, [64, 64], 32 envs x 64 steps");
    println!(
        "  {:.0} env steps/s; rollout (simulation + acting) {:.0} %, update {:.0} %",
        rate,
        100.0 * sim / wall,
        100.0 * upd / wall
    );
    let name = "ppo.pendulum.env_steps_per_s";
    match sb3_figures("ppo", seconds)? {
        Some(sb3) => {
            let peer = "sb3.ppo.pendulum.env_steps_per_s";
            let theirs = sb3.value(peer)?;
            println!(
                "  Stable-Baselines3 {} PPO on gymnasium's Pendulum-v1, the same sizes: {:.0} env \
                 steps/s; ours {:.1}x\n",
                sb3.version("stable_baselines3"),
                theirs,
                rate / theirs
            );
            out.compared(name, rate, "steps/s", (peer, theirs));
        }
        None => {
            println!("  {SB3_MISSING}\n");
            out.plain(name, rate, "steps/s");
        }
    }
    out.plain("ppo.pendulum.rollout_share", 100.0 * sim / wall, "%");
    out.plain("ppo.pendulum.update_share", 100.0 * upd / wall, "%");
    Ok(())
}

/// Mean update time and whole-iteration time, in ms per iteration, of trainers that
/// differ only in their exploration, iterating in turn in this process for about
/// `seconds` after each has taken `warm_up` environment steps.
fn paired_iterations<const N: usize>(
    seconds: f64,
    warm_up: u64,
    specs: [JobSpec; N],
) -> Result<[(f64, f64); N]> {
    let mut runs = specs
        .iter()
        .map(|s| Ok((Trainer::new(s)?, 0.0, 0.0, 0u32)))
        .collect::<Result<Vec<_>>>()?;
    for (t, ..) in &mut runs {
        while t.env_steps() < warm_up {
            t.iterate()?;
        }
    }
    let start = Instant::now();
    while start.elapsed().as_secs_f64() < seconds {
        for (t, update, total, n) in &mut runs {
            let m = t.iterate()?;
            *update += m.update_seconds;
            *total += m.collection_seconds + m.update_seconds;
            *n += 1;
        }
    }
    Ok(std::array::from_fn(|i| {
        let (_, update, total, n) = &runs[i];
        (1e3 * update / *n as f64, 1e3 * total / *n as f64)
    }))
}

/// Plain PPO (no exploration term) against PPO with RND (whose update also trains the
/// predictor, and whose rollout scores every step), on the same pendulum spec.
fn rnd_cost(seconds: f64, out: &Figures) -> Result<()> {
    let spec = |exploration: &str| {
        JobSpec::from_json(&format!(
            r#"{{"task": "pendulum", "total_steps": 100000000, "num_envs": 32, "seed": 1,
                "exploration": {exploration},
                "ppo": {{"num_steps_per_env": 64, "actor_hidden": [64, 64],
                         "critic_hidden": [64, 64]}}}}"#
        ))
    };
    let [(plain_update, plain_total), (rnd_update, rnd_total)] = paired_iterations(
        seconds,
        0,
        [spec(r#"{"type": "none"}"#)?, spec(r#"{"type": "rnd"}"#)?],
    )?;
    println!("PPO-RND against plain PPO, pendulum, [64, 64], 32 envs x 64 steps");
    println!(
        "  update {rnd_update:.2} ms vs {plain_update:.2} ms ({:.2}x); iteration {rnd_total:.2} ms \
         vs {plain_total:.2} ms ({:.2}x); target <= 1.5x\n",
        rnd_update / plain_update,
        rnd_total / plain_total
    );
    let reference = ("ppo.plain.update_ms", plain_update);
    out.compared("ppo.rnd.update_ms", rnd_update, "ms", reference);
    let reference = ("ppo.plain.iteration_ms", plain_total);
    out.compared("ppo.rnd.iteration_ms", rnd_total, "ms", reference);
    Ok(())
}

/// SAC-v2 (tuned temperature) against MaxInfoSAC with its default ensemble (5 members of
/// [256, 256]), both with MaxInfoRL's [256, 256] actor and critics, on pendulum: the cost
/// of one update (batch 256), the ensemble's passes and regression step included.
fn maxinfo_cost(seconds: f64, out: &Figures) -> Result<()> {
    const UPDATES: f64 = 64.0;
    let spec = |exploration: &str| {
        JobSpec::from_json(&format!(
            r#"{{"task": "pendulum", "algorithm": "sac", "total_steps": 100000000,
                "num_envs": 1, "seed": 1, "exploration": {exploration},
                "sac": {{"actor_hidden": [256, 256], "critic_hidden": [256, 256],
                        "learning_starts": 256, "log_every": {UPDATES}}}}}"#
        ))
    };
    let [(sac, _), (maxinfo, _)] = paired_iterations(
        seconds,
        256,
        [
            spec(r#"{"type": "entropy"}"#)?,
            spec(r#"{"type": "maxinfo"}"#)?,
        ],
    )?;
    let (sac, maxinfo) = (sac / UPDATES, maxinfo / UPDATES);
    println!(
        "MaxInfoSAC (5 x [256, 256] ensemble) against SAC-v2, pendulum, [256, 256], batch 256"
    );
    println!(
        "  update {maxinfo:.2} ms vs {sac:.2} ms ({:.2}x); target <= 3x\n",
        maxinfo / sac
    );
    let reference = ("sac.entropy.update_ms", sac);
    out.compared("sac.maxinfo.update_ms", maxinfo, "ms", reference);
    Ok(())
}

/// Wall-clock seconds until `examples/pendulum-ppo-gage.json` solves pendulum: the mean
/// `gym_return` (Gymnasium's reward scale) of the last 100 episodes reaches -200.
fn time_to_solve(out: &Figures) -> Result<()> {
    let spec = JobSpec::from_json(include_str!("../examples/pendulum-ppo-gage.json"))?;
    let mut t = Trainer::new(&spec)?;
    let start = Instant::now();
    let solved = loop {
        let m = t.iterate()?;
        let gym = m
            .task_metrics
            .iter()
            .find(|(k, _)| k == "gym_return")
            .map_or(f64::NAN, |(_, v)| *v);
        if gym >= -200.0 && m.episodes >= 100 {
            break Some((start.elapsed().as_secs_f64(), t.env_steps()));
        }
        if t.done() {
            break None;
        }
    };
    match solved {
        Some((seconds, steps)) => {
            println!(
                "  time to solve examples/pendulum-ppo-gage.json (last-100 mean gym_return >= -200): \
                 {seconds:.1} s, {steps} env steps (target: <= 10 s)\n"
            );
            out.plain("ppo.pendulum.time_to_solve", seconds, "s");
            out.plain("ppo.pendulum.steps_to_solve", steps as f64, "steps");
        }
        None => println!(
            "  examples/pendulum-ppo-gage.json did not solve pendulum within its {} steps\n",
            spec.total_steps
        ),
    }
    Ok(())
}

/// PPO-GAGE on the locomotion tasks against simulation alone, both with 32 environments on
/// all cores: the share of the simulation's rate that training keeps. The networks and
/// normalization of the local-optima experiment ([128, 128], running statistics).
fn ppo_locomotion(seconds: f64, out: &Figures) -> Result<()> {
    println!("PPO-GAGE on the locomotion tasks, 32 envs, [128, 128], 24 steps per env");
    println!(
        "  {:<18} {:>16} {:>14} {:>12} {:>9}",
        "task", "simulation steps/s", "PPO steps/s", "PPO / sim", "update"
    );
    let n = 32;
    for task in [
        "ant_beam",
        "ant_ball_pole",
        "biped_tightrope",
        "ant_dribble",
        "cheetah_flip",
    ] {
        let info = tasks::info(task).context("a catalog task")?;
        let source = TaskSource::catalog(task).context("a catalog task")?;
        let mut env = VecEnv::new(&source, &TaskParams::default(), n, 1, 0);
        let mut rng = Pcg64::seed_from_u64(1);
        let mut a = vec![0.0f32; n * info.action_dim()];
        let sim = median_rate(seconds, 5, || {
            a.iter_mut().for_each(|x| *x = rng.random_range(-1.0..1.0));
            env.step(&a);
            n as u64
        });
        let spec = JobSpec::from_json(&format!(
            r#"{{"task": "{task}", "total_steps": 100000000, "num_envs": {n}, "seed": 1,
                "exploration": {{"type": "gage", "sigma0": 0.5}},
                "ppo": {{"actor_hidden": [128, 128], "critic_hidden": [128, 128],
                        "empirical_normalization": true}}}}"#
        ))?;
        let mut t = Trainer::new(&spec)?;
        let (mut steps, mut upd) = (0u64, 0.0);
        let start = Instant::now();
        while start.elapsed().as_secs_f64() < seconds {
            let m = t.iterate()?;
            steps = m.env_steps;
            upd += m.update_seconds;
        }
        let wall = start.elapsed().as_secs_f64();
        let rate = steps as f64 / wall;
        println!(
            "  {:<18} {:>16.0} {:>14.0} {:>11.0} % {:>7.0} %",
            task,
            sim,
            rate,
            100.0 * rate / sim,
            100.0 * upd / wall
        );
        let sim_name = format!("ppo.{task}.simulation_steps_per_s");
        out.plain(&sim_name, sim, "steps/s");
        out.compared(
            &format!("ppo.{task}.env_steps_per_s"),
            rate,
            "steps/s",
            (&sim_name, sim),
        );
    }
    println!("  (target: PPO >= 90 % of the simulation's rate)\n");
    Ok(())
}

/// SAC with one environment and one update per step after a short warm-up, beside
/// Stable-Baselines3 in the same setting on gymnasium's Pendulum-v1 when it is installed.
fn sac_end_to_end(seconds: f64, out: &Figures) -> Result<()> {
    let sb3 = sac_peer(seconds, out)?;
    println!("SAC-GAGE end to end, 1 env, batch 256, 1 update per env step");
    println!(
        "  {:<18} {:>10} {:>14} {:>14} {:>10}",
        "task", "network", "env steps/s", "updates/s", "vs SB3"
    );
    for (task, hidden) in [
        ("pendulum", 64),
        ("cartpole_swingup", 64),
        ("pendulum", 512),
    ] {
        let spec = JobSpec::from_json(&format!(
            r#"{{"task": "{task}", "algorithm": "sac", "total_steps": 100000000, "num_envs": 1,
                "sac": {{"actor_hidden": [{hidden}, {hidden}], "critic_hidden": [{hidden}, {hidden}],
                        "learning_starts": 256, "log_every": 64}}}}"#
        ))?;
        let mut t = Trainer::new(&spec)?;
        while t.env_steps() < 256 {
            t.iterate()?;
        }
        let (mut steps, mut updates, mut update_seconds) = (0u64, 0.0, 0.0);
        let start = Instant::now();
        while start.elapsed().as_secs_f64() < seconds {
            let m = t.iterate()?;
            steps += 64;
            updates += m.get("updates").unwrap_or(0.0);
            update_seconds += m.update_seconds;
        }
        let rate = steps as f64 / start.elapsed().as_secs_f64();
        let updates_per_s = updates / update_seconds.max(1e-9);
        let name = format!("sac.{task}.{hidden}x{hidden}");
        let steps_name = format!("{name}.env_steps_per_s");
        // SB3 ran the pendulum only: the swing-up has no gymnasium twin.
        let peer = sb3
            .iter()
            .flatten()
            .find(|p| p.task == task && p.hidden == hidden);
        let ratio = match peer {
            Some(p) => {
                out.compared(&steps_name, rate, "steps/s", (&p.name, p.steps_per_s));
                format!("{:.1}x", rate / p.steps_per_s)
            }
            None => {
                out.plain(&steps_name, rate, "steps/s");
                String::new()
            }
        };
        println!(
            "  {:<18} {:>10} {:>14.0} {:>14.0} {:>10}",
            task,
            format!("[{hidden}, {hidden}]"),
            rate,
            updates_per_s,
            ratio
        );
        out.plain(&format!("{name}.updates_per_s"), updates_per_s, "updates/s");
    }
    println!();
    Ok(())
}

/// A peer's rate on one task and network width, under its figure's name.
struct PeerRate {
    task: &'static str,
    hidden: usize,
    name: String,
    steps_per_s: f64,
}

/// Stable-Baselines3's SAC rates, printed and listed as figures; `None`, said so, when it
/// is not installed.
fn sac_peer(seconds: f64, out: &Figures) -> Result<Option<Vec<PeerRate>>> {
    let Some(sb3) = sb3_figures("sac", seconds)? else {
        println!("SAC: {SB3_MISSING}");
        return Ok(None);
    };
    println!(
        "Stable-Baselines3 {} SAC on gymnasium's Pendulum-v1, the same sizes and schedule",
        sb3.version("stable_baselines3")
    );
    let mut rates = Vec::new();
    for hidden in [64, 512] {
        let name = format!("sb3.sac.pendulum.{hidden}x{hidden}.env_steps_per_s");
        let rate = sb3.value(&name)?;
        println!("  [{hidden}, {hidden}]: {rate:.0} env steps/s");
        out.plain(&name, rate, "steps/s");
        rates.push(PeerRate {
            task: "pendulum",
            hidden,
            name,
            steps_per_s: rate,
        });
    }
    Ok(Some(rates))
}

const SB3_MISSING: &str = "Stable-Baselines3: not installed, so no ratio; bench/torch-venv.sh \
                           puts it in target/torch-venv";

/// Stable-Baselines3's figures for `algorithm` from `bench/sb3_rate.py`, run by
/// `target/torch-venv/bin/python`; `None` when that venv or SB3 in it is missing.
fn sb3_figures(algorithm: &str, seconds: f64) -> Result<Option<ScriptFigures>> {
    let python = Path::new(env!("CARGO_MANIFEST_DIR")).join("target/torch-venv/bin/python");
    let installed = python.exists()
        && Command::new(&python)
            .args(["-c", "import stable_baselines3"])
            .output()
            .is_ok_and(|o| o.status.success());
    if !installed {
        return Ok(None);
    }
    let args = [
        algorithm.to_string(),
        "--seconds".to_string(),
        seconds.to_string(),
    ];
    ScriptFigures::run(&python, "sb3_rate.py", &args).map(Some)
}

/// The network and batch of the training-step figures: MLP 60-256-256-16 ELU, batch 4096,
/// MSE loss, Adam (lr 1e-3) with the gradients clipped to norm 1.
const STEP_SIZES: [usize; 4] = [60, 256, 256, 16];
const STEP_BATCH: usize = 4096;

/// The median time of `step` over about `seconds`, in ms, after one untimed step.
fn median_ms(seconds: f64, mut step: impl FnMut() -> Result<()>) -> Result<f64> {
    step()?;
    let mut failed = None;
    let rate = median_rate(seconds, 5, || {
        if let Err(e) = step() {
            failed.get_or_insert(e);
        }
        1
    });
    match failed {
        Some(e) => Err(e),
        None => Ok(1000.0 / rate),
    }
}

fn thread_pool(threads: usize) -> Result<rayon::ThreadPool> {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .with_context(|| format!("a pool of {threads} threads"))
}

/// One training step: `engine::nn` on one and two threads, the matrix products of the
/// step alone, and PyTorch when
/// `bench/torch-venv.sh` has installed it. All start from the same weights and data.
fn training_step(seconds: f64, out: &Figures) -> Result<()> {
    let mut rng = Pcg64::seed_from_u64(2);
    let (inputs, outputs) = (STEP_SIZES[0], STEP_SIZES[3]);
    let x: Vec<f32> = (0..STEP_BATCH * inputs)
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
    let y: Vec<f32> = (0..STEP_BATCH * outputs)
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
    let net = nn::Mlp::new(&STEP_SIZES, Activation::Elu)?;
    let mut params = vec![0.0; net.param_count()];
    net.init(&mut params, &mut rng)?;
    let initial = net.to_named("net", &params)?;

    let kernels = |threads| thread_pool(threads)?.install(|| nn_step_ms(seconds, &initial, &x, &y));
    let (nn_1, nn_2) = (kernels(1)?, kernels(2)?);
    let products = |threads| thread_pool(threads)?.install(|| matmul_only_ms(seconds, &x));
    let (mm_1, mm_2) = (products(1)?, products(2)?);

    println!("one training step: MLP 60-256-256-16 ELU, batch 4096, MSE loss, Adam with clipping");
    println!("  {:<38} {:>10} {:>10}", "", "1 thread", "2 threads");
    let row = |label: &str, one: f64, two: f64| {
        println!("  {label:<38} {one:>7.2} ms {two:>7.2} ms");
    };
    row("engine::nn", nn_1, nn_2);
    row("its matrix products alone (gemm)", mm_1, mm_2);
    println!(
        "  {:<38} {:>9.2}x {:>9.2}x  (target: <= 1.5x, and <= 15 ms, on 2 threads)",
        "engine::nn / matrix products",
        nn_1 / mm_1,
        nn_2 / mm_2
    );
    let name = |threads: usize| match threads {
        1 => "1_thread".to_string(),
        n => format!("{n}_threads"),
    };
    for (threads, nn_ms, mm_ms) in [(1, nn_1, mm_1), (2, nn_2, mm_2)] {
        let reference = format!("step.matmul_only.{}", name(threads));
        out.plain(&reference, mm_ms, "ms");
        out.compared(
            &format!("step.nn.{}", name(threads)),
            nn_ms,
            "ms",
            (&reference, mm_ms),
        );
    }

    match torch_step_ms(seconds)? {
        Some((version, torch_1, torch_2)) => {
            row(&format!("PyTorch {version} (CPU)"), torch_1, torch_2);
            println!(
                "  {:<38} {:>9.2}x {:>9.2}x",
                "engine::nn / PyTorch",
                nn_1 / torch_1,
                nn_2 / torch_2
            );
            for (threads, nn_ms, torch_ms) in [(1, nn_1, torch_1), (2, nn_2, torch_2)] {
                let nn_name = format!("step.nn.{}", name(threads));
                let torch_name = format!("step.torch.{}", name(threads));
                out.compared(&torch_name, torch_ms, "ms", (&nn_name, nn_ms));
            }
        }
        None => println!(
            "  PyTorch: not installed; bench/torch-venv.sh makes target/torch-venv (PyPI's wheel \
             with its CUDA packages, about 5 GB)"
        ),
    }
    println!();
    Ok(())
}

/// The step with `engine::nn` on the current rayon pool, from the candle network's weights.
fn nn_step_ms(seconds: f64, initial: &[NamedTensor], x: &[f32], y: &[f32]) -> Result<f64> {
    let mut net = nn::Mlp::new(&STEP_SIZES, Activation::Elu)?;
    let mut params = vec![0.0; net.param_count()];
    net.load_named("net", initial, &mut params)?;
    let mut adam = nn::Adam::new(params.len(), 1e-3);
    let mut out = vec![0.0; y.len()];
    let mut dy = vec![0.0; y.len()];
    let mut grads = vec![0.0; params.len()];
    median_ms(seconds, || {
        net.forward(&params, x, &mut out)?;
        // L = mean((out - y)^2), dL/d(out) = 2 (out - y) / n
        let n = out.len() as f32;
        for ((d, o), t) in dy.iter_mut().zip(&out).zip(y) {
            *d = 2.0 * (o - t) / n;
        }
        net.backward(&params, &dy, Some(&mut grads), None)?;
        adam.step_clipped(&mut params, &grads, Some(1.0))?;
        Ok(())
    })
}

/// The matrix products of `engine::nn`'s step alone, as plain gemm calls with its shapes
/// and its split of the batch over the current pool: per chunk, forward x W^T for each
/// layer; backward dL/dz^T x for each layer and dL/dz W for all but the first.
fn matmul_only_ms(seconds: f64, x: &[f32]) -> Result<f64> {
    let layers: Vec<(usize, usize)> = STEP_SIZES.windows(2).map(|w| (w[0], w[1])).collect();
    let weights: Vec<Vec<f32>> = layers.iter().map(|&(i, o)| vec![0.01; i * o]).collect();
    let buffers = |widths: &[usize], value: f32| -> Vec<Vec<f32>> {
        widths.iter().map(|w| vec![value; CHUNK_ROWS * w]).collect()
    };
    struct Chunk {
        /// Each layer's output, and dL/d(output).
        outs: Vec<Vec<f32>>,
        deltas: Vec<Vec<f32>>,
        grads: Vec<Vec<f32>>,
    }
    let mut chunks: Vec<Chunk> = (0..STEP_BATCH.div_ceil(CHUNK_ROWS))
        .map(|_| Chunk {
            outs: buffers(&STEP_SIZES[1..], 0.0),
            deltas: buffers(&STEP_SIZES[1..], 1e-3),
            grads: layers.iter().map(|&(i, o)| vec![0.0; i * o]).collect(),
        })
        .collect();
    let rows_of = |x: &[f32]| x.len() / STEP_SIZES[0];
    median_ms(seconds, || {
        chunks
            .par_iter_mut()
            .zip(x.par_chunks(CHUNK_ROWS * STEP_SIZES[0]))
            .for_each(|(c, x)| {
                let rows = rows_of(x);
                for (l, &(i, o)) in layers.iter().enumerate() {
                    let (done, rest) = c.outs.split_at_mut(l);
                    let input = if l == 0 { x } else { &done[l - 1][..rows * i] };
                    let w = Matrix::new(&weights[l], o, i).t();
                    matmul(&mut rest[0][..rows * o], Matrix::new(input, rows, i), w);
                }
            });
        chunks
            .par_iter_mut()
            .zip(x.par_chunks(CHUNK_ROWS * STEP_SIZES[0]))
            .for_each(|(c, x)| {
                let rows = rows_of(x);
                for (l, &(i, o)) in layers.iter().enumerate().rev() {
                    let input = if l == 0 {
                        x
                    } else {
                        &c.outs[l - 1][..rows * i]
                    };
                    let (below, from_here) = c.deltas.split_at_mut(l);
                    let dz = Matrix::new(&from_here[0][..rows * o], rows, o);
                    matmul(&mut c.grads[l], dz.t(), Matrix::new(input, rows, i));
                    if let Some(dx) = below.last_mut() {
                        matmul(&mut dx[..rows * i], dz, Matrix::new(&weights[l], o, i));
                    }
                }
            });
        Ok(())
    })
}

/// PyTorch's time for the same step on 1 and 2 threads, from `bench/torch_step.py` run by
/// `target/torch-venv/bin/python`; `None` when that is not installed.
fn torch_step_ms(seconds: f64) -> Result<Option<(String, f64, f64)>> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let python = root.join("target/torch-venv/bin/python");
    if !python.exists() {
        return Ok(None);
    }
    let torch = ScriptFigures::run(
        &python,
        "torch_step.py",
        &["--seconds".to_string(), seconds.to_string()],
    )?;
    Ok(Some((
        torch.version("torch"),
        torch.value("step.torch.1_thread")?,
        torch.value("step.torch.2_threads")?,
    )))
}

/// The figures a peer's script under `bench/` prints, one JSON object a line with `name`
/// and `value` (the first line also names the peer's version).
struct ScriptFigures {
    script: &'static str,
    lines: Vec<Value>,
}

impl ScriptFigures {
    /// Runs `bench/<script>` with `python` and `args`.
    fn run(python: &Path, script: &'static str, args: &[String]) -> Result<Self> {
        let root = Path::new(env!("CARGO_MANIFEST_DIR"));
        let run = Command::new(python)
            .arg(root.join("bench").join(script))
            .args(args)
            .output()
            .with_context(|| format!("running bench/{script} with {}", python.display()))?;
        if !run.status.success() {
            anyhow::bail!(
                "bench/{script} failed: {}",
                String::from_utf8_lossy(&run.stderr)
            );
        }
        let lines = String::from_utf8_lossy(&run.stdout)
            .lines()
            .map(serde_json::from_str)
            .collect::<Result<_, _>>()
            .with_context(|| format!("bench/{script}'s output"))?;
        Ok(Self { script, lines })
    }

    fn value(&self, name: &str) -> Result<f64> {
        self.lines
            .iter()
            .find(|l| l["name"] == name)
            .and_then(|l| l["value"].as_f64())
            .with_context(|| format!("{name} missing from bench/{}'s output", self.script))
    }

    /// The version the first line gives under `key`.
    fn version(&self, key: &str) -> String {
        self.lines
            .first()
            .and_then(|l| l[key].as_str())
            .unwrap_or("?")
            .to_string()
    }
}

/// The policy module of a 60-64-64-8 ELU actor with normalization (a PPO policy's shape):
/// its size, the time to generate, compile and instantiate it, and the latency of `act`
/// under wasmtime with fuel against the same network natively, in this process.
fn policy_module(seconds: f64, out: &Figures) -> Result<()> {
    use std::hint::black_box;
    use wasm_policy::abi::Metadata;
    use wasm_policy::native::NativeNetwork;
    use wasm_policy::{Dense, Head, Host, HostConfig, Mode, Normalization, PolicyModel};

    let sizes = [60, 64, 64, 8];
    let mut rng = Pcg64::seed_from_u64(1);
    let mut mlp = nn::Mlp::new(&sizes, Activation::Elu)?;
    let mut params = vec![0.0; mlp.param_count()];
    mlp.init(&mut params, &mut rng)?;
    let named = mlp.to_named("actor", &params)?;
    let layers = (0..sizes.len() - 1)
        .map(|i| Dense {
            inputs: sizes[i],
            outputs: sizes[i + 1],
            weight: named[2 * i].data.clone(),
            bias: named[2 * i + 1].data.clone(),
        })
        .collect();
    let model = PolicyModel {
        obs_dim: 60,
        action_dim: 8,
        normalization: Some(Normalization {
            mean: vec![0.1; 60],
            denom: vec![1.5; 60],
        }),
        layers,
        activation: wasm_policy::Activation::Elu,
        head: Head::Gaussian {
            sigma: vec![0.3; 8],
            sigma0: 0.5,
        },
        action_bounds: vec![(-1.0, 1.0); 8],
        g: 0.0,
    };
    let metadata = Metadata::bare("bench", "ppo", 0.0);
    let t = Instant::now();
    let wasm = wasm_policy::compile(&model, &metadata)?;
    let generate = t.elapsed().as_secs_f64();
    let host = Host::new(HostConfig::default())?;
    let t = Instant::now();
    let policy = host.load(&wasm)?;
    let load = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let mut session = policy.instantiate()?;
    let instantiate = t.elapsed().as_secs_f64();

    let obs: Vec<f32> = (0..60).map(|_| rng.random_range(-2.0..2.0)).collect();
    let mut action = vec![0.0; 8];
    let mut per_call = |mode| {
        1.0 / median_rate(seconds, 5, || {
            for _ in 0..1000 {
                session
                    .act_into(black_box(&obs), mode, &mut action)
                    .expect("the benchmark module acts");
            }
            1000
        })
    };
    let wasm_det = per_call(Mode::Deterministic);
    let wasm_sto = per_call(Mode::Stochastic);
    let mut native = NativeNetwork::new(&model);
    let native_call = 1.0
        / median_rate(seconds, 5, || {
            for _ in 0..1000 {
                black_box(native.forward(black_box(&obs)));
            }
            1000
        });
    let mut one_row = vec![0.0; 8];
    let engine_call = 1.0
        / median_rate(seconds, 5, || {
            for _ in 0..1000 {
                mlp.forward(&params, black_box(&obs), &mut one_row)
                    .expect("the benchmark network's sizes fit");
                black_box(&one_row);
            }
            1000
        });
    let us = 1e6;
    println!("policy module, 60-64-64-8 ELU with normalization, Gaussian head");
    println!(
        "  module {:.1} KB; generate {:.2} ms, compile + check {:.2} ms, instantiate {:.3} ms (target: compile + instantiate < 20 ms)",
        wasm.len() as f64 / 1024.0,
        generate * 1e3,
        load * 1e3,
        instantiate * 1e3
    );
    println!(
        "  act under wasmtime with fuel: deterministic {:.2} us, stochastic {:.2} us per call",
        wasm_det * us,
        wasm_sto * us
    );
    println!(
        "  native forward, same kernel order in Rust: {:.2} us -> wasm/native {:.2}x (target <= 2x)",
        native_call * us,
        wasm_det / native_call
    );
    println!(
        "  engine::nn forward of one row (the training kernels): {:.2} us -> wasm/engine {:.2}x\n",
        engine_call * us,
        wasm_det / engine_call
    );
    out.plain("policy.module_size", wasm.len() as f64 / 1024.0, "KB");
    out.plain("policy.generate", generate * 1e3, "ms");
    out.plain("policy.compile_and_check", load * 1e3, "ms");
    out.plain("policy.instantiate", instantiate * 1e3, "ms");
    let native = ("policy.native_forward", native_call * us);
    out.compared("policy.act_deterministic", wasm_det * us, "us", native);
    out.plain("policy.act_stochastic", wasm_sto * us, "us");
    out.plain(native.0, native.1, "us");
    out.plain("policy.engine_forward", engine_call * us, "us");
    Ok(())
}
