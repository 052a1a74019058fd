//! The GAGE engine: job specs, rapier3d tasks, PPO and SAC with GAGE, the training loop,
//! checkpoints and policy export. It does no I/O: callers decide where metrics,
//! checkpoints and policies go (a run directory, a database).

pub mod cost;
pub mod env;
pub mod evaluation;
pub mod export;
pub mod model;
pub mod nn;
pub mod rl;
pub mod spec;
pub mod sweep;
pub mod tasks;
#[cfg(test)]
mod testing;
pub mod train;
mod validate;
