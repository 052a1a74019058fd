//! The GAGE domain: job specs, rapier3d tasks, PPO with GAGE, and the training loop.

pub mod env;
pub mod export;
pub mod rl;
pub mod runner;
pub mod spec;
pub mod store;
pub mod tasks;
pub mod train;
mod validate;
