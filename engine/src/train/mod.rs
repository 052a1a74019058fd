//! Training: a run of either algorithm ([`Trainer`]), the one loop that drives it
//! ([`run()`]), what it logs and what it checkpoints. No I/O: a [`Sink`] decides where
//! metrics and checkpoints go.

mod checkpoint;
mod metrics;
mod ppo;
mod progress;
mod run;
mod sac;

use crate::spec::{Algorithm, JobSpec};

pub use checkpoint::{Checkpoint, OptimizerState, Tensors, TrainState};
pub use metrics::{Metrics, MetricsRow};
pub use ppo::PpoRun;
use progress::Timing;
pub use progress::{episode_goal, Progress, RecentEpisode};
pub use run::{run, Next, Outcome, RunError, Sink};
pub use sac::SacRun;

#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// The spec's task cannot be made (`field: message`).
    #[error("{0}")]
    Task(String),
    #[error("network: {0}")]
    Nn(#[from] crate::nn::NnError),
    #[error("the loss became non-finite at iteration {0}")]
    NonFinite(u64),
    #[error("checkpoint is unusable: {0}")]
    Checkpoint(String),
}

/// How many finished episodes the reported return and goal achievement average over:
/// PPO keeps rsl_rl's 100 (`rewbuffer`); SAC, which usually steps one environment and
/// finishes far fewer episodes per logged row, averages over the last 10.
pub const PPO_EPISODE_WINDOW: usize = 100;
pub const SAC_EPISODE_WINDOW: usize = 10;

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

    /// Mean return and goal achievement of the deterministic policy (mean action, or most
    /// probable bin) over `episodes` fresh episodes.
    pub fn evaluate(&self, episodes: usize, seed: u64) -> Result<(f64, f64), TrainError> {
        crate::evaluation::evaluate_with(self.spec(), episodes, seed, |obs| {
            self.deterministic_actions(obs)
        })
    }
}
