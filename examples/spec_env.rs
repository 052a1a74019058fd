//! A job spec's environment over standard input and output, one copy, for running another
//! RL library on exactly the task `gage train` trains: the same physics, observations,
//! weighted reward, episode length and resets (`experiments/hopper/sb3_rapier.py` runs
//! Stable-Baselines3 on it through a gymnasium wrapper).
//!
//! `cargo run --release --example spec_env -- SPEC.json [MODEL_FILE]`, then one command per
//! line, each answered by one line of numbers:
//! - `dims`: answers the observation's and the action's sizes.
//! - `reset SEED`: a fresh environment seeded with SEED; answers the observation.
//! - `step A1 .. An` (policy units, each in [-1, 1]): answers the reward, whether the task
//!   terminated (0 or 1), whether the episode timed out (0 or 1), the observation the step
//!   ended on, then the one the next step starts from: a fresh episode's first after
//!   either flag, otherwise the same one again.

use std::io::{BufRead, Write};
use std::path::Path;

use anyhow::{bail, Context, Result};
use engine::env::VecEnv;

fn main() -> Result<()> {
    let mut args = std::env::args().skip(1);
    let spec_path = args
        .next()
        .context("usage: spec_env SPEC.json [MODEL_FILE]")?;
    // Held while the environment runs: the spec names its model by the loaded one's id.
    let model = args
        .next()
        .map(|f| gage::model::load(Path::new(&f)))
        .transpose()?;
    let spec = gage::local::read_spec(Path::new(&spec_path), model.as_ref().map(|m| m.id()))?;
    let source = spec
        .task_source()
        .map_err(|p| anyhow::anyhow!("{}: {}", p.field, p.message))?;
    let make = |seed| VecEnv::new(&source, &spec.task_params, 1, seed, 0);
    let mut env = make(spec.seed);
    let action_dim = env.info().action_dim();
    let mut out = std::io::BufWriter::new(std::io::stdout().lock());
    let row = |v: &[f32]| v.iter().map(f32::to_string).collect::<Vec<_>>().join(" ");
    for line in std::io::stdin().lock().lines() {
        let line = line?;
        let mut words = line.split_whitespace();
        match words.next() {
            Some("dims") => writeln!(out, "{} {action_dim}", env.info().obs_dim())?,
            Some("reset") => {
                let seed = words.next().context("reset needs a seed")?.parse()?;
                env = make(seed);
                writeln!(out, "{}", row(env.obs()))?;
            }
            Some("step") => {
                let action = words.map(str::parse).collect::<Result<Vec<f32>, _>>()?;
                if action.len() != action_dim {
                    bail!("step needs {action_dim} numbers, got {}", action.len());
                }
                env.step(&action);
                let step = env.last_step();
                let next = row(env.obs());
                let last = if step.terminated[0] || step.truncated[0] {
                    row(&step.final_obs)
                } else {
                    next.clone()
                };
                writeln!(
                    out,
                    "{} {} {} {last} {next}",
                    step.rewards[0], step.terminated[0] as u8, step.truncated[0] as u8,
                )?;
            }
            Some(other) => bail!("unknown command `{other}`: dims, reset or step"),
            None => continue,
        }
        out.flush()?;
    }
    Ok(())
}
