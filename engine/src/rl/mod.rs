//! Reinforcement learning: networks, PPO, and GAGE. No I/O here.

pub mod adam;
pub mod gage;
pub mod mlp;
pub mod normalizer;
pub mod policy;
pub mod ppo;
pub mod replay;
pub mod sac;
