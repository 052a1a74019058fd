//! A trained policy, from its checkpoint, as a WebAssembly module (wasm-policy).
//!
//! Works from the checkpoint's tensors rather than live networks, so the same code
//! exports a finished job, any stored checkpoint, or a local run directory.

use thiserror::Error;
use wasm_policy::abi::{self, Component, Floor, Metadata};
use wasm_policy::{
    Dense, Head, Host, HostConfig, Mode, Normalization, Policy, PolicyModel, Session, Smoothing,
};

use crate::evaluation::{run_episodes, Evaluated, Sampling, SamplingMode};
use crate::nn::Activation;
use crate::rl::gage;
use crate::rl::normalizer;
use crate::rl::squashed::{LOG_STD_MAX, LOG_STD_MIN};
use crate::spec::{ActionSpace, Algorithm, Exploration, JobSpec};
use crate::tasks::{self, TaskInfo};
use crate::train::{Checkpoint, Tensors, TrainError};

#[derive(Debug, Error)]
pub enum ExportError {
    #[error("unknown task `{0}`")]
    UnknownTask(String),
    #[error("the checkpoint lacks `{0}`")]
    Missing(String),
    #[error("checkpoint: {0}")]
    Checkpoint(#[from] TrainError),
    #[error(transparent)]
    Compile(#[from] wasm_policy::CompileError),
    #[error("spec: {0}")]
    Spec(#[from] serde_json::Error),
    #[error("sandbox: {0}")]
    Host(#[from] wasm_policy::HostError),
    #[error("{0}")]
    Mismatch(String),
    #[error("the evaluation ran past its wall-time limit")]
    OutOfTime,
}

/// A compiled policy module and what its `gage.policy` section says.
pub struct Exported {
    pub wasm: Vec<u8>,
    pub metadata: Metadata,
}

/// Compiles the policy of `ck`, trained from `spec`.
pub fn compile_checkpoint(
    spec: &JobSpec,
    ck: &Checkpoint,
    job_id: Option<&str>,
) -> Result<Exported, ExportError> {
    let info = spec
        .task_info()
        .ok_or_else(|| ExportError::UnknownTask(spec.task.clone()))?;
    let tensors = Tensors::decode(&ck.weights)?;
    // A control schedule's module samples at the floor its run ended on: the position
    // that schedule gives, in the place of g (`abi::Floor::g`).
    let progress = &ck.state.progress;
    let g = spec.floor_position(progress.tracker.g, progress.env_steps);
    let model = policy_model(spec, &info, &tensors, g)?;
    let metadata = metadata(spec, &info, g, job_id)?;
    let wasm = wasm_policy::compile(&model, &metadata)?;
    Ok(Exported { wasm, metadata })
}

/// How long an evaluation of a module may take: a worker's wall-time limit.
pub struct Budget {
    pub deadline: Option<std::time::Instant>,
}

/// A policy module on `episodes` fresh episodes of `spec`'s task (initial states seeded by
/// `sampling.seed`), the first `record` episodes recorded with the module's own actions:
/// each episode's result, and the recording.
///
/// Every episode has its own instance of the module, its sampler seeded with
/// `sampling.seed + i` for episode `i`: a recorded stochastic episode is then reproduced
/// by one instance fed its observations in order, as a replay in a browser does.
pub fn run_module(
    spec: &JobSpec,
    policy: &Policy,
    episodes: usize,
    sampling: &Sampling,
    record: usize,
    budget: &Budget,
) -> Result<Evaluated, ExportError> {
    let info = spec
        .task_info()
        .ok_or_else(|| ExportError::UnknownTask(spec.task.clone()))?;
    fits(policy, &spec.task, &info)?;
    let mut sessions = (0..episodes)
        .map(|i| {
            let mut session = policy.instantiate()?;
            session.seed(sampling.seed.wrapping_add(i as u64))?;
            if let Some(g) = sampling.goal_achievement {
                session.set_goal_achievement(g)?;
            }
            Ok(session)
        })
        .collect::<Result<Vec<Session>, ExportError>>()?;
    let bounds = info.all_action_bounds();
    let mode = match sampling.mode {
        SamplingMode::Deterministic => Mode::Deterministic,
        SamplingMode::Stochastic => Mode::Stochastic,
    };
    let mut action = vec![0.0; info.action_dim()];
    let mut run = run_episodes(
        spec,
        episodes,
        sampling.seed,
        record,
        |obs, shown| -> Result<Vec<f32>, ExportError> {
            let mut out = Vec::with_capacity(obs.len() / info.obs_dim() * bounds.len());
            for (i, (row, session)) in obs.chunks(info.obs_dim()).zip(&mut sessions).enumerate() {
                // Before every call: each may take its whole fuel budget, and a step calls
                // every episode's instance.
                if budget
                    .deadline
                    .is_some_and(|d| std::time::Instant::now() > d)
                {
                    return Err(ExportError::OutOfTime);
                }
                session.act_into(row, mode, &mut action)?;
                if let Some(s) = shown.get_mut(i) {
                    s.clone_from(&action);
                }
                // The module acts in task units; the environments take policy units.
                out.extend(
                    action
                        .iter()
                        .zip(&bounds)
                        .map(|(&a, &b)| tasks::to_policy_units(a, b)),
                );
            }
            Ok(out)
        },
    )?;
    if let Some(r) = &mut run.recording {
        r.sampling = Some(sampling.clone());
    }
    Ok(run)
}

/// Refuses a module whose observation and action sizes are not those of `task`, whose
/// catalog entry is `info` (or that does not instantiate).
pub fn fits(policy: &Policy, task: &str, info: &TaskInfo) -> Result<(), ExportError> {
    let session = policy.instantiate()?;
    if session.obs_dim() != info.obs_dim() || session.action_dim() != info.action_dim() {
        return Err(ExportError::Mismatch(format!(
            "the module takes {} observations and gives {} actions; `{task}` has {} and {}",
            session.obs_dim(),
            session.action_dim(),
            info.obs_dim(),
            info.action_dim()
        )));
    }
    Ok(())
}

/// Mean return and goal achievement of the module `wasm` acting deterministically, in a
/// sandbox of its own, on the episodes every sweep child is judged on.
pub fn evaluate_final(spec: &JobSpec, wasm: &[u8]) -> Result<(f64, f64), ExportError> {
    use crate::sweep::summary::{EVAL_EPISODES, EVAL_SEED};
    let policy = Host::new(HostConfig::default())?.load(wasm)?;
    let sampling = Sampling {
        mode: SamplingMode::Deterministic,
        seed: EVAL_SEED,
        goal_achievement: None,
    };
    let unlimited = Budget { deadline: None };
    Ok(run_module(spec, &policy, EVAL_EPISODES, &sampling, 0, &unlimited)?.means())
}

fn values(tensors: &Tensors, name: &str) -> Result<Vec<f32>, ExportError> {
    tensors
        .get(name)
        .map(|t| t.data.clone())
        .ok_or_else(|| ExportError::Missing(name.into()))
}

fn values_f64(tensors: &Tensors, name: &str) -> Result<Vec<f64>, ExportError> {
    tensors
        .get_f64(name)
        .map(<[f64]>::to_vec)
        .ok_or_else(|| ExportError::Missing(name.into()))
}

/// The actor network `actor.0 .. actor.n` as dense layers.
fn actor_layers(tensors: &Tensors) -> Result<Vec<Dense>, ExportError> {
    let mut layers = Vec::new();
    while let Some(w) = tensors.get(&format!("actor.{}.weight", layers.len())) {
        let i = layers.len();
        let &[outputs, inputs] = w.shape.as_slice() else {
            return Err(ExportError::Missing(format!(
                "actor.{i}.weight as a matrix"
            )));
        };
        layers.push(Dense {
            inputs,
            outputs,
            weight: w.data.clone(),
            bias: values(tensors, &format!("actor.{i}.bias"))?,
        });
    }
    if layers.is_empty() {
        return Err(ExportError::Missing("actor.0.weight".into()));
    }
    Ok(layers)
}

fn sigma0(spec: &JobSpec) -> f32 {
    match &spec.exploration {
        Exploration::Gage(p) => p.sigma0(spec.algorithm) as f32,
        _ => 0.0,
    }
}

/// The compiler's view of a checkpoint's actor.
pub fn policy_model(
    spec: &JobSpec,
    info: &TaskInfo,
    tensors: &Tensors,
    g: f64,
) -> Result<PolicyModel, ExportError> {
    let (activation, head, normalization) = match spec.algorithm {
        Algorithm::Ppo => {
            let head = match spec.action_space {
                ActionSpace::Continuous {} => Head::Gaussian {
                    sigma: values(tensors, "std")?,
                    sigma0: sigma0(spec),
                },
                ActionSpace::Discrete { bins } => Head::Categorical {
                    bins,
                    smoothing: match &spec.exploration {
                        Exploration::Gage(p) => Some(Smoothing {
                            delta_z0: p.delta_z0 as f32,
                            delta_z1: p.delta_z1 as f32,
                        }),
                        _ => None,
                    },
                },
            };
            let normalization = if spec.ppo.empirical_normalization {
                let mean = values_f64(tensors, "obs_norm.mean")?;
                let var = values_f64(tensors, "obs_norm.var")?;
                Some(Normalization {
                    mean,
                    // as in Normalizer::apply
                    denom: var.iter().map(|v| v.sqrt() + normalizer::EPS).collect(),
                })
            } else {
                None
            };
            (spec.ppo.activation, head, normalization)
        }
        Algorithm::Sac => (
            spec.sac.activation,
            Head::Squashed {
                sigma0: sigma0(spec),
                log_std_min: LOG_STD_MIN,
                log_std_max: LOG_STD_MAX,
            },
            None,
        ),
    };
    Ok(PolicyModel {
        obs_dim: info.obs_dim(),
        action_dim: info.action_dim(),
        normalization,
        layers: actor_layers(tensors)?,
        activation: match activation {
            Activation::Elu => wasm_policy::Activation::Elu,
            Activation::Relu => wasm_policy::Activation::Relu,
            Activation::Tanh => wasm_policy::Activation::Tanh,
        },
        head,
        action_bounds: info.all_action_bounds(),
        g: g as f32,
    })
}

/// The `gage.policy` section: task, spec, components with bounds, the floor at export.
pub fn metadata(
    spec: &JobSpec,
    info: &TaskInfo,
    g: f64,
    job_id: Option<&str>,
) -> Result<Metadata, ExportError> {
    let components = |c: &[tasks::Component]| {
        c.iter()
            .map(|c| Component {
                name: c.name.clone(),
                low: c.low,
                high: c.high,
            })
            .collect()
    };
    let mut floor = Floor {
        g: g as f32,
        sigma_lb: None,
        delta_z_lb: None,
        min_probability: None,
    };
    match (&spec.exploration, &spec.action_space) {
        (Exploration::Gage(p), ActionSpace::Continuous {}) => {
            floor.sigma_lb = Some(gage::sigma_lb(p.sigma0(spec.algorithm), g) as f32);
        }
        (Exploration::Gage(p), ActionSpace::Discrete { bins }) => {
            let dz = gage::delta_z_lb(p.delta_z0, p.delta_z1, g);
            floor.delta_z_lb = Some(dz as f32);
            floor.min_probability = Some(gage::min_probability_floor(dz, *bins) as f32);
        }
        _ => {}
    }
    Ok(Metadata {
        abi_version: abi::ABI_VERSION,
        task: spec.task.clone(),
        algorithm: serde_json::to_value(spec.algorithm)?
            .as_str()
            .unwrap_or_default()
            .to_string(),
        action_space: serde_json::to_value(&spec.action_space)?,
        spec: serde_json::to_value(spec)?,
        observations: components(&info.observations),
        actions: components(&info.actions),
        floor,
        job_id: job_id.map(str::to_string),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::train::Trainer;
    use rand::{Rng, SeedableRng};
    use wasm_policy::{Host, HostConfig, Mode};

    fn trainer(spec: &str) -> Trainer {
        Trainer::new(&JobSpec::from_json(spec).expect("valid spec")).expect("trainer")
    }

    /// Module actions against the engine policy's, on random observations.
    fn assert_module_matches_engine(mut t: Trainer, iterations: usize) {
        for _ in 0..iterations {
            t.iterate().expect("iteration");
        }
        let spec = t.spec().clone();
        let info = tasks::info(&spec.task).unwrap();
        let exported = compile_checkpoint(&spec, &t.checkpoint().unwrap(), None).unwrap();
        let host = Host::new(HostConfig::default()).unwrap();
        let mut s = host.load(&exported.wasm).unwrap().instantiate().unwrap();
        let mut rng = rand_pcg::Pcg64::seed_from_u64(3);
        let n = 256;
        let obs: Vec<f32> = (0..n * info.obs_dim())
            .map(|_| rng.random_range(-3.0..3.0))
            .collect();
        let native = t.deterministic_actions(&obs).unwrap();
        let ad = info.action_dim();
        for (row, o) in obs.chunks(info.obs_dim()).enumerate() {
            let got = s.act(o, Mode::Deterministic).unwrap();
            for j in 0..ad {
                let (lo, hi) = info.action_bounds(j);
                let want = tasks::to_task_units(native[row * ad + j], (lo, hi));
                // in policy units, where 1e-5 means the same thing on every task
                let diff = 2.0 * (got[j] - want).abs() / (hi - lo);
                assert!(diff <= 1e-5, "{}: {got:?} vs {want} ({diff})", spec.task);
            }
        }
    }

    #[test]
    fn continuous_ppo_module_matches_the_engine_policy() {
        assert_module_matches_engine(
            trainer(r#"{"task": "pendulum", "num_envs": 8, "total_steps": 1000, "seed": 1}"#),
            2,
        );
    }

    #[test]
    fn discrete_ppo_module_matches_the_engine_policy() {
        assert_module_matches_engine(
            trainer(
                r#"{"task": "cartpole", "num_envs": 8, "total_steps": 1000, "seed": 2,
                    "action_space": {"type": "discrete", "bins": 11}}"#,
            ),
            2,
        );
    }

    #[test]
    fn sac_module_matches_the_engine_policy() {
        assert_module_matches_engine(
            trainer(
                r#"{"task": "pendulum", "algorithm": "sac", "num_envs": 2, "total_steps": 1000,
                    "seed": 3, "sac": {"actor_hidden": [64, 64], "critic_hidden": [64, 64]}}"#,
            ),
            0,
        );
    }
}
