//! `gage bench`: throughput of the simulation, of PPO end to end, and of one network
//! training step. Each figure is the median of repeated timed runs in this process; ratios
//! are against a reference measured in the same run, or against the figures the project's
//! issue quotes for PyTorch and Stable-Baselines3 on this machine kind (labelled so).

use std::time::Instant;

use anyhow::Result;
use candle_core::{Device, Tensor};
use candle_nn::VarMap;
use engine::env::VecEnv;
use engine::rl::adam::Adam;
use engine::rl::mlp::{named_vars, Activation, Mlp};
use engine::spec::JobSpec;
use engine::tasks::{self, TaskParams};
use engine::train::Trainer;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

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
pub const GROUPS: &[&str] = &["simulation", "ppo", "sac", "step", "policy"];

pub fn run(seconds: f64, only: Option<&str>) -> Result<()> {
    let threads = rayon::current_num_threads();
    println!("gage bench: {threads} threads, {seconds} s per figure, medians of 5 rounds\n");
    let wanted = |g: &str| only.is_none_or(|o| o == g);
    if let Some(o) = only.filter(|o| !GROUPS.contains(o)) {
        anyhow::bail!("unknown group `{o}`; the groups are {}", GROUPS.join(", "));
    }
    if wanted("simulation") {
        simulation(seconds, threads)?;
    }
    if wanted("ppo") {
        ppo_end_to_end(seconds.max(4.0))?;
    }
    if wanted("sac") {
        sac_end_to_end(seconds.max(4.0))?;
    }
    if wanted("step") {
        training_step(seconds)?;
    }
    if wanted("policy") {
        policy_module(seconds)?;
    }
    Ok(())
}

fn simulation(seconds: f64, threads: usize) -> Result<()> {
    println!("simulation (random actions, auto-reset)");
    println!(
        "  {:<18} {:>14} {:>16} {:>14} {:>9}",
        "task", "ctrl steps/s 1c", "physics steps/s 1c", "ctrl steps/s all", "speed-up"
    );
    for name in tasks::names() {
        let info = tasks::info(name).expect("catalog task");
        let mut rng = Pcg64::seed_from_u64(1);
        // One core: a single environment stepped on this thread.
        let mut one = VecEnv::new(name, &TaskParams::default(), 1, 1, 0).expect("catalog task");
        let mut a = vec![0.0f32; info.action_dim()];
        let single = median_rate(seconds, 5, || {
            for _ in 0..100 {
                a.iter_mut().for_each(|x| *x = rng.random_range(-1.0..1.0));
                one.step(&a);
            }
            100
        });
        let n = 32 * threads;
        let mut many = VecEnv::new(name, &TaskParams::default(), n, 1, 0).expect("catalog task");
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
    }
    println!();
    Ok(())
}

fn ppo_end_to_end(seconds: f64) -> Result<()> {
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
    println!(
        "  vs Stable-Baselines3 PPO on Pendulum-v1, ~1,400 steps/s here (quoted): {:.1}x\n",
        rate / 1400.0
    );
    Ok(())
}

/// SAC with one environment and one update per step after a short warm-up, the setting of
/// the Stable-Baselines3 reference (190 steps/s on Pendulum-v1 here, [64, 64], batch 256).
fn sac_end_to_end(seconds: f64) -> Result<()> {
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
        println!(
            "  {:<18} {:>10} {:>14.0} {:>14.0} {:>9.1}x",
            task,
            format!("[{hidden}, {hidden}]"),
            rate,
            updates / update_seconds.max(1e-9),
            rate / 190.0
        );
    }
    println!();
    Ok(())
}

fn training_step(seconds: f64) -> Result<()> {
    let dev = Device::Cpu;
    let mut rng = Pcg64::seed_from_u64(2);
    let batch = 4096;
    let x: Vec<f32> = (0..batch * 60)
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
    let y: Vec<f32> = (0..batch * 16)
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
    let x = Tensor::from_vec(x, (batch, 60), &dev)?;
    let y = Tensor::from_vec(y, (batch, 16), &dev)?;
    println!("one training step: MLP 60-256-256-16, batch 4096, MSE, Adam");
    let mut elu_ms = 0.0;
    for act in [Activation::Elu, Activation::Relu] {
        let varmap = VarMap::new();
        let mlp = Mlp::new(&varmap, "net", &[60, 256, 256, 16], act, &mut rng, &dev)?;
        let mut opt = Adam::new("adam", named_vars(&varmap), 1e-3)?;
        let mut step = || -> Result<u64> {
            let loss = (mlp.forward(&x)? - &y)?.sqr()?.mean_all()?;
            opt.step_clipped(&loss.backward()?, Some(1.0))?;
            Ok(1)
        };
        step()?;
        let mut failed = None;
        let rate = median_rate(seconds, 5, || match step() {
            Ok(n) => n,
            Err(e) => {
                failed = Some(e);
                1
            }
        });
        if let Some(e) = failed {
            return Err(e);
        }
        let ms = 1000.0 / rate;
        if act == Activation::Elu {
            elu_ms = ms;
            println!(
                "  ELU:  {ms:.1} ms  (PyTorch 2.15 here, quoted: ~13 ms on 2 cores; ratio {:.2}x)",
                ms / 13.0
            );
        } else {
            println!(
                "  ReLU: {ms:.1} ms  (ELU / ReLU in this run: {:.2}x)",
                elu_ms / ms
            );
        }
    }
    Ok(())
}

/// The policy module of a 60-64-64-8 ELU actor with normalization (a PPO policy's shape):
/// its size, the time to generate, compile and instantiate it, and the latency of `act`
/// under wasmtime with fuel against the same network natively, in this process.
fn policy_module(seconds: f64) -> Result<()> {
    use std::hint::black_box;
    use wasm_policy::abi::Metadata;
    use wasm_policy::native::NativeNetwork;
    use wasm_policy::{Dense, Head, Host, HostConfig, Mode, Normalization, PolicyModel};

    let sizes = [60, 64, 64, 8];
    let varmap = VarMap::new();
    let mut rng = Pcg64::seed_from_u64(1);
    let mlp = Mlp::new(
        &varmap,
        "actor",
        &sizes,
        Activation::Elu,
        &mut rng,
        &Device::Cpu,
    )?;
    let vars: std::collections::HashMap<String, Tensor> = named_vars(&varmap)
        .into_iter()
        .map(|(k, v)| (k, v.as_tensor().clone()))
        .collect();
    let layers = (0..sizes.len() - 1)
        .map(|i| -> Result<Dense> {
            Ok(Dense {
                inputs: sizes[i],
                outputs: sizes[i + 1],
                weight: vars[&format!("actor.{i}.weight")]
                    .flatten_all()?
                    .to_vec1()?,
                bias: vars[&format!("actor.{i}.bias")].to_vec1()?,
            })
        })
        .collect::<Result<Vec<_>>>()?;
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
    let mut out = vec![0.0; 8];
    let mut per_call = |mode| {
        1.0 / median_rate(seconds, 5, || {
            for _ in 0..1000 {
                session
                    .act_into(black_box(&obs), mode, &mut out)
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
    let x = Tensor::from_slice(&obs, (1, 60), &Device::Cpu)?;
    let candle_call = 1.0
        / median_rate(seconds, 5, || {
            for _ in 0..100 {
                black_box(mlp.forward(&x).expect("forward"));
            }
            100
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
        "  candle forward of one row: {:.2} us -> wasm/candle {:.2}x\n",
        candle_call * us,
        wasm_det / candle_call
    );
    Ok(())
}
