//! Reinforcement learning: networks, PPO, and GAGE. No I/O here.

pub mod categorical;
pub mod gage;
pub mod gaussian;
pub mod maxinfo;
pub mod normalizer;
pub mod policy;
pub mod ppo;
pub mod replay;
pub mod rnd;
pub mod sac;
pub mod squashed;
