//! One training run: the algorithm's loop, metrics, checkpoints. No I/O: the caller
//! decides where metrics and checkpoints go.

mod ppo;
mod sac;

use std::collections::VecDeque;

use candle_core::Tensor;
use serde::{Deserialize, Serialize};

use crate::env::{Episode, VecEnv};
use crate::rl::gage::GoalTracker;
use crate::spec::{Algorithm, GoalSource, JobSpec};
use crate::tasks::TaskInfo;

pub use ppo::PpoRun;
pub use sac::SacRun;

#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error("unknown task `{0}`")]
    UnknownTask(String),
    #[error("tensor operation failed: {0}")]
    Tensor(#[from] candle_core::Error),
    #[error("the loss became non-finite at iteration {0}")]
    NonFinite(u64),
    #[error("checkpoint is unusable: {0}")]
    Checkpoint(String),
    #[error("policy export failed: {0}")]
    Export(String),
}

/// How many finished episodes the reported return and goal achievement average over:
/// PPO keeps rsl_rl's 100 (`rewbuffer`); SAC, which usually steps one environment and
/// finishes far fewer episodes per logged row, averages over the last 10.
pub const PPO_EPISODE_WINDOW: usize = 100;
pub const SAC_EPISODE_WINDOW: usize = 10;

/// Everything logged once per iteration (PPO) or per `log_every` steps (SAC).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Metrics {
    pub iteration: u64,
    pub env_steps: u64,
    /// Mean return of the recent finished episodes (NaN before the first); see
    /// [`PPO_EPISODE_WINDOW`].
    pub episode_return: f64,
    /// Mean per-episode goal achievement of the recent finished episodes.
    pub goal_achievement: f64,
    pub episodes: u64,
    /// GAGE's tracked goal achievement.
    pub g: f64,
    /// The algorithm's own columns, in a fixed order per algorithm.
    pub values: Vec<(String, f64)>,
    /// The task's episode metrics (e.g. `gym_return`), last-100 means.
    pub task_metrics: Vec<(String, f64)>,
    pub steps_per_second: f64,
    pub collection_seconds: f64,
    pub update_seconds: f64,
}

impl Metrics {
    /// Columns that depend on wall-clock time, excluded from reproducibility checks.
    pub const WALL_CLOCK: &'static [&'static str] = &[
        "steps_per_second",
        "collection_seconds",
        "update_seconds",
        "updates_per_second",
    ];

    /// (name, value) in a fixed order: the CSV layout.
    pub fn columns(&self) -> Vec<(String, f64)> {
        let mut c: Vec<(String, f64)> = vec![
            ("iteration".into(), self.iteration as f64),
            ("env_steps".into(), self.env_steps as f64),
            ("episode_return".into(), self.episode_return),
            ("goal_achievement".into(), self.goal_achievement),
            ("episodes".into(), self.episodes as f64),
            ("g".into(), self.g),
        ];
        c.extend(self.values.iter().cloned());
        c.extend(self.task_metrics.iter().cloned());
        c.push(("steps_per_second".into(), self.steps_per_second));
        c.push(("collection_seconds".into(), self.collection_seconds));
        c.push(("update_seconds".into(), self.update_seconds));
        c
    }

    /// An algorithm column by name.
    pub fn get(&self, name: &str) -> Option<f64> {
        self.values.iter().find(|(k, _)| k == name).map(|(_, v)| *v)
    }
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct RecentEpisode {
    pub ret: f64,
    pub goal_achievement: f64,
    pub metrics: Vec<f64>,
}

/// Where a run is, shared by all algorithms: counters, g, and the recent episodes.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Progress {
    pub iteration: u64,
    pub env_steps: u64,
    pub episodes: u64,
    pub tracker: GoalTracker,
    pub recent: VecDeque<RecentEpisode>,
    pub window: usize,
}

impl Progress {
    fn new(lambda: f64, window: usize) -> Self {
        Self {
            iteration: 0,
            env_steps: 0,
            episodes: 0,
            tracker: GoalTracker::new(lambda),
            recent: VecDeque::with_capacity(window),
            window,
        }
    }

    /// Logs a finished episode; returns its goal achievement g_e under `source`.
    fn record(&mut self, e: &Episode, source: &GoalSource) -> f64 {
        let g_e = episode_goal(e, source);
        if self.recent.len() >= self.window {
            self.recent.pop_front();
        }
        self.recent.push_back(RecentEpisode {
            ret: e.ret as f64,
            goal_achievement: g_e,
            metrics: e.metrics.iter().map(|&m| m as f64).collect(),
        });
        self.episodes += 1;
        g_e
    }

    fn mean(&self, f: impl Fn(&RecentEpisode) -> f64) -> f64 {
        if self.recent.is_empty() {
            f64::NAN
        } else {
            self.recent.iter().map(f).sum::<f64>() / self.recent.len() as f64
        }
    }

    /// The metrics row for the current state plus the algorithm's columns.
    fn metrics(&self, info: &TaskInfo, values: Vec<(String, f64)>, timing: Timing) -> Metrics {
        Metrics {
            iteration: self.iteration,
            env_steps: self.env_steps,
            episode_return: self.mean(|e| e.ret),
            goal_achievement: self.mean(|e| e.goal_achievement),
            episodes: self.episodes,
            g: self.tracker.g,
            values,
            task_metrics: info
                .episode_metrics
                .iter()
                .enumerate()
                .map(|(i, name)| (name.clone(), self.mean(|e| e.metrics[i])))
                .collect(),
            steps_per_second: timing.steps as f64 / timing.total_seconds,
            collection_seconds: timing.collection_seconds,
            update_seconds: timing.update_seconds,
        }
    }
}

struct Timing {
    steps: u64,
    total_seconds: f64,
    collection_seconds: f64,
    update_seconds: f64,
}

/// g_e of one episode: goal terms over their maximum, or return over G_hat (paper 4.1).
pub fn episode_goal(e: &Episode, source: &GoalSource) -> f64 {
    match source {
        GoalSource::GoalTerms => e.goal_achievement as f64,
        GoalSource::TargetReturn { g_hat } => e.ret as f64 / g_hat,
    }
}

/// The training state besides the tensors, for checkpoints.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct TrainState {
    pub progress: Progress,
    /// Optimizer counters and learning rates, by name.
    pub optimizers: Vec<OptimizerState>,
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct OptimizerState {
    pub name: String,
    pub step: u64,
    pub learning_rate: f64,
}

/// A checkpoint: safetensors bytes (networks, normalizer, optimizer moments) and state.
pub struct Checkpoint {
    pub weights: Vec<u8>,
    pub state: TrainState,
}

fn serialize(tensors: &[(String, Tensor)]) -> Result<Vec<u8>, TrainError> {
    safetensors::tensor::serialize(tensors.iter().map(|(k, t)| (k.as_str(), t)), None)
        .map_err(|e| TrainError::Checkpoint(e.to_string()))
}

/// A training run of either algorithm.
pub enum Trainer {
    Ppo(Box<PpoRun>),
    Sac(Box<SacRun>),
}

impl Trainer {
    pub fn new(spec: &JobSpec) -> Result<Self, TrainError> {
        Ok(match spec.algorithm {
            Algorithm::Ppo => Trainer::Ppo(Box::new(PpoRun::new(spec, 0)?)),
            Algorithm::Sac => Trainer::Sac(Box::new(SacRun::new(spec, 0)?)),
        })
    }

    /// Continues from a checkpoint. Environments start fresh episodes (seeded apart from
    /// the original run's), so the episodes in flight at the checkpoint are lost; SAC
    /// also starts with an empty replay buffer.
    pub fn resume(spec: &JobSpec, ck: &Checkpoint) -> Result<Self, TrainError> {
        Ok(match spec.algorithm {
            Algorithm::Ppo => Trainer::Ppo(Box::new(PpoRun::resume(spec, ck)?)),
            Algorithm::Sac => Trainer::Sac(Box::new(SacRun::resume(spec, ck)?)),
        })
    }

    pub fn iterate(&mut self) -> Result<Metrics, TrainError> {
        match self {
            Trainer::Ppo(r) => r.iterate(),
            Trainer::Sac(r) => r.iterate(),
        }
    }

    pub fn checkpoint(&self) -> Result<Checkpoint, TrainError> {
        match self {
            Trainer::Ppo(r) => r.checkpoint(),
            Trainer::Sac(r) => r.checkpoint(),
        }
    }

    fn progress(&self) -> &Progress {
        match self {
            Trainer::Ppo(r) => &r.progress,
            Trainer::Sac(r) => &r.progress,
        }
    }

    pub fn spec(&self) -> &JobSpec {
        match self {
            Trainer::Ppo(r) => &r.spec,
            Trainer::Sac(r) => &r.spec,
        }
    }

    pub fn env_steps(&self) -> u64 {
        self.progress().env_steps
    }
    pub fn iteration(&self) -> u64 {
        self.progress().iteration
    }
    pub fn g(&self) -> f64 {
        self.progress().tracker.g
    }
    pub fn done(&self) -> bool {
        self.env_steps() >= self.spec().total_steps
    }

    /// The deterministic policy's actions in policy units (rows of observations).
    pub fn deterministic_actions(&self, obs: &[f32]) -> Result<Vec<f32>, TrainError> {
        match self {
            Trainer::Ppo(r) => r.deterministic_actions(obs),
            Trainer::Sac(r) => r.deterministic_actions(obs),
        }
    }

    /// The policy as a WebAssembly module (wasm-policy), at the current weights and g.
    pub fn export(&self, job_id: Option<&str>) -> Result<crate::export::Exported, TrainError> {
        crate::export::compile_checkpoint(self.spec(), &self.checkpoint()?, job_id)
            .map_err(|e| TrainError::Export(e.to_string()))
    }

    /// Mean return and goal achievement of the deterministic policy (mean action, or most
    /// probable bin) over `episodes` fresh episodes.
    pub fn evaluate(&self, episodes: usize, seed: u64) -> Result<(f64, f64), TrainError> {
        evaluate_with(self.spec(), episodes, seed, |obs| {
            self.deterministic_actions(obs)
        })
    }
}

/// Mean return and goal achievement over `episodes` fresh episodes of `spec`'s task, one
/// per environment, with `act` mapping a batch of observations (one row per environment)
/// to actions in policy units.
pub fn evaluate_with<E: From<TrainError>>(
    spec: &JobSpec,
    episodes: usize,
    seed: u64,
    mut act: impl FnMut(&[f32]) -> Result<Vec<f32>, E>,
) -> Result<(f64, f64), E> {
    let mut env = VecEnv::new(&spec.task, &spec.task_params, episodes, seed, u64::MAX)
        .ok_or_else(|| TrainError::UnknownTask(spec.task.clone()))?;
    let mut done: Vec<Option<Episode>> = vec![None; episodes];
    while done.iter().any(|d| d.is_none()) {
        let step = env.step(&act(env.obs())?);
        // `finished` lists the ended episodes in environment order.
        let mut finished = step.finished.iter();
        for (i, slot) in done.iter_mut().enumerate() {
            if step.terminated[i] || step.truncated[i] {
                let e = finished.next().cloned();
                if slot.is_none() {
                    *slot = e;
                }
            }
        }
    }
    let eps: Vec<Episode> = done.into_iter().flatten().collect();
    let source = spec.goal_source();
    let n = eps.len() as f64;
    let ret = eps.iter().map(|e| e.ret as f64).sum::<f64>() / n;
    let ge = eps.iter().map(|e| episode_goal(e, &source)).sum::<f64>() / n;
    Ok((ret, ge))
}
