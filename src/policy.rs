//! `gage policy`: run a downloaded policy module on a task, or compile one from a run
//! directory's checkpoint.

use std::fs;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use engine::evaluation::{EpisodeResult, SamplingMode};
use engine::spec::JobSpec;
use engine::tasks;
use serde::Serialize;
use wasm_policy::{Host, HostConfig, Mode, Policy, Session};

#[derive(clap::Subcommand)]
pub enum PolicyCommand {
    /// Run a policy module in the sandbox on its task; print return and goal achievement.
    Eval {
        /// The module (`policy.wasm`).
        policy: PathBuf,
        /// The task to run (must be the one the module was trained on).
        #[arg(long)]
        task: String,
        #[arg(long, default_value_t = 10)]
        episodes: usize,
        #[command(flatten)]
        sampling: Sampling,
        /// Write the first `--record-episodes` episodes, step by step (observation,
        /// action, reward by term, every body's pose), to this JSON file for a replay.
        #[arg(long)]
        record: Option<PathBuf>,
        #[arg(long, default_value_t = 1, requires = "record")]
        record_episodes: usize,
        /// The robot (MJCF) that a template's module (`--task forward`) was trained on.
        #[arg(long)]
        model: Option<PathBuf>,
    },
    /// Actions of a policy module for a batch of observations, computed in the sandbox.
    Act {
        /// The module (`policy.wasm`).
        policy: PathBuf,
        /// Observations as JSON, one row per state: `[[0.1, 0.0, ...], ...]`.
        #[arg(long)]
        obs: String,
        #[command(flatten)]
        sampling: Sampling,
    },
    /// Compile the policy of a `gage train` run directory's checkpoint.
    Export {
        /// The run directory.
        run: PathBuf,
        /// Where to write the module.
        #[arg(long)]
        out: PathBuf,
    },
}

/// How a module picks actions.
#[derive(clap::Args)]
pub struct Sampling {
    /// Sample with GAGE at the module's floor instead of acting deterministically.
    #[arg(long)]
    pub stochastic: bool,
    /// Seeds the module's sampler (for `eval`: the episodes' initial states, and episode
    /// i's sampler gets seed + i).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Moves the sampling floor to this goal achievement (with --stochastic).
    #[arg(long)]
    pub goal_achievement: Option<f32>,
}

impl Sampling {
    fn evaluation(&self) -> engine::evaluation::Sampling {
        engine::evaluation::Sampling {
            mode: if self.stochastic {
                SamplingMode::Stochastic
            } else {
                SamplingMode::Deterministic
            },
            seed: self.seed,
            goal_achievement: self.goal_achievement,
        }
    }

    fn mode(&self) -> Mode {
        if self.stochastic {
            Mode::Stochastic
        } else {
            Mode::Deterministic
        }
    }

    /// A session of the module at `path`, seeded and at the requested floor.
    fn session(&self, path: &Path) -> Result<(Policy, Session)> {
        let bytes = fs::read(path).with_context(|| format!("reading {}", path.display()))?;
        let policy = Host::new(HostConfig::default())?.load(&bytes)?;
        let mut session = policy.instantiate()?;
        session.seed(self.seed)?;
        if let Some(g) = self.goal_achievement {
            session.set_goal_achievement(g)?;
        }
        Ok((policy, session))
    }
}

#[derive(Serialize)]
struct EvalReport {
    task: String,
    episodes: usize,
    mode: &'static str,
    mean_return: f64,
    mean_goal_achievement: f64,
    per_episode: Vec<EpisodeResult>,
}

pub fn run(cmd: PolicyCommand) -> Result<()> {
    match cmd {
        PolicyCommand::Eval {
            policy,
            task,
            episodes,
            sampling,
            record,
            record_episodes,
            model,
        } => {
            // Held while the module runs: its spec names the model by id.
            let _model = model.as_deref().map(crate::model::load).transpose()?;
            eval(
                policy,
                task,
                episodes,
                sampling,
                record.map(|r| (r, record_episodes)),
            )
        }
        PolicyCommand::Act {
            policy,
            obs,
            sampling,
        } => {
            let rows: Vec<Vec<f32>> =
                serde_json::from_str(&obs).context("--obs must be a JSON array of arrays")?;
            let (_, mut session) = sampling.session(&policy)?;
            let actions = rows
                .iter()
                .map(|o| session.act(o, sampling.mode()))
                .collect::<Result<Vec<_>, _>>()?;
            println!("{}", serde_json::json!({ "actions": actions }));
            Ok(())
        }
        PolicyCommand::Export { run, out } => {
            let (spec, ck) = crate::local::read_run(&run, None)?;
            let exported = engine::export::compile_checkpoint(&spec, &ck, None)?;
            fs::write(&out, &exported.wasm)
                .with_context(|| format!("writing {}", out.display()))?;
            println!("{} ({} bytes)", out.display(), exported.wasm.len());
            Ok(())
        }
    }
}

fn eval(
    path: PathBuf,
    task: String,
    episodes: usize,
    sampling: Sampling,
    record: Option<(PathBuf, usize)>,
) -> Result<()> {
    if episodes == 0 {
        bail!("--episodes must be at least 1");
    }
    let bytes = fs::read(&path).with_context(|| format!("reading {}", path.display()))?;
    let policy = Host::new(HostConfig::default())?.load(&bytes)?;
    let spec = module_spec(&policy, &task)?;
    let recorded = record.as_ref().map_or(0, |(_, n)| *n);
    let unlimited = engine::export::Budget { deadline: None };
    let run = engine::export::run_module(
        &spec,
        &policy,
        episodes,
        &sampling.evaluation(),
        recorded,
        &unlimited,
    )?;
    if let (Some((file, _)), Some(recording)) = (&record, &run.recording) {
        let json = serde_json::to_vec(recording)?;
        fs::write(file, json).with_context(|| format!("writing {}", file.display()))?;
    }
    let (mean_return, mean_goal_achievement) = run.means();
    let report = EvalReport {
        task,
        episodes,
        mode: if sampling.stochastic {
            "stochastic"
        } else {
            "deterministic"
        },
        mean_return,
        mean_goal_achievement,
        per_episode: run.episodes,
    };
    println!("{}", serde_json::to_string_pretty(&report)?);
    Ok(())
}

/// The spec a module is evaluated under: its own (the goal source and the task
/// parameters it was trained with), or for a module without metadata the task's
/// defaults.
fn module_spec(policy: &Policy, task: &str) -> Result<JobSpec> {
    if tasks::info(task).is_none() && !tasks::TEMPLATES.contains(&task) {
        bail!(
            "unknown task `{task}`; the tasks are {}, and the templates {}",
            tasks::names().join(", "),
            tasks::TEMPLATES.join(", ")
        );
    }
    match &policy.metadata {
        Some(m) if m.task != task => {
            bail!("the module was trained on `{}`, not `{task}`", m.task)
        }
        Some(m) => {
            let spec: JobSpec =
                serde_json::from_value(m.spec.clone()).context("the module's spec")?;
            if let Err(p) = spec.task_source() {
                bail!("{p} (a template's module needs --model with the file it was trained on)");
            }
            Ok(spec)
        }
        None => Ok(JobSpec::defaults_for(task)?),
    }
}
