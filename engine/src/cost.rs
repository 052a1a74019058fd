//! What a job will cost, estimated from its spec before anything runs: the memory it holds
//! at its peak and the work it does. The job system refuses a spec beyond its limits at
//! submission, so that one request cannot exhaust a worker's memory or hold it for days.
//!
//! The estimates are upper bounds of the right order, not predictions: each term is the
//! data the run keeps (f32 unless said), times a factor for the copies the tensor library
//! makes of it while it works.

use serde::Serialize;

use crate::spec::{ActionSpace, Algorithm, Exploration, JobSpec};

/// Bytes of a process that trains nothing yet (the binary, the allocator, a task's
/// catalog): measured peak resident set of a one-environment, one-step run, ~17 MB.
const PROCESS_BYTES: u64 = 32 << 20;
/// Copies of the rollout or a batch that the update holds at once (the stored rows, the
/// tensors built from them, the minibatch gathered from those).
const TENSOR_COPIES: u64 = 3;
/// Per parameter: the weight, its gradient and Adam's two moments.
const PARAMETER_COPIES: u64 = 4;
/// Per activation in a network pass: the pre-activation, the activation and their
/// gradients, all kept until the backward pass is done.
const ACTIVATION_COPIES: u64 = 4;
/// Multiply-adds per parameter per sample of one forward and backward pass (2 forward,
/// 4 backward: input and weight gradients).
const FLOPS_PER_PARAMETER: f64 = 6.0;

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Cost {
    /// Peak memory of the training process, summed over its parts.
    pub memory_bytes: u64,
    /// The parts, each with the spec field that sizes it, largest first.
    pub memory: Vec<MemoryPart>,
    /// Environment steps the run takes (PPO rounds `total_steps` up to whole rollouts).
    pub env_steps: u64,
    /// Floating-point operations of the network updates.
    pub update_flops: f64,
}

/// One part of a run's memory and the spec field that sizes it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct MemoryPart {
    pub field: &'static str,
    pub what: &'static str,
    pub bytes: u64,
}

fn parts(list: Vec<(&'static str, &'static str, u64)>) -> (u64, Vec<MemoryPart>) {
    let mut parts: Vec<MemoryPart> = list
        .into_iter()
        .map(|(field, what, bytes)| MemoryPart { field, what, bytes })
        .collect();
    parts.sort_by_key(|p| std::cmp::Reverse(p.bytes));
    let total = parts
        .iter()
        .fold(PROCESS_BYTES, |sum, p| sum.saturating_add(p.bytes));
    (total, parts)
}

/// Parameters of a dense network `inputs -> hidden -> outputs`.
fn parameters(inputs: usize, hidden: &[usize], outputs: usize) -> u64 {
    let mut sizes = vec![inputs];
    sizes.extend_from_slice(hidden);
    sizes.push(outputs);
    sizes
        .windows(2)
        .map(|w| (w[0] as u64 + 1) * w[1] as u64)
        .sum()
}

/// Activations of one sample through `hidden` and the output.
fn activations(hidden: &[usize], outputs: usize) -> u64 {
    hidden.iter().map(|&h| h as u64).sum::<u64>() + outputs as u64
}

/// The cost of `spec`, or `None` for a task the catalog does not have.
pub fn estimate(spec: &JobSpec) -> Option<Cost> {
    let info = spec.task_info()?;
    let sizes = Sizes {
        od: info.obs_dim() as u64,
        ad: info.action_dim() as u64,
        envs: spec.num_envs as u64 * info.memory_per_env_bytes,
    };
    Some(match spec.algorithm {
        Algorithm::Ppo => ppo(spec, &sizes),
        Algorithm::Sac => sac(spec, &sizes),
    })
}

/// What both estimates start from: the task's observation and action sizes, and the
/// environments' memory.
struct Sizes {
    od: u64,
    ad: u64,
    envs: u64,
}

fn f32s(n: u64) -> u64 {
    n.saturating_mul(4)
}

/// PPO: the rollout storage, the actor and critic (and RND's networks), a minibatch's
/// activations; the rollout's forward passes and the epochs' passes.
fn ppo(spec: &JobSpec, &Sizes { od, ad, envs }: &Sizes) -> Cost {
    let cfg = &spec.ppo;
    let dist = match spec.action_space {
        ActionSpace::Continuous {} => ad,
        ActionSpace::Discrete { bins } => ad * bins as u64,
    };
    // RND's predictor and target, trained and run like the actor.
    let rnd = match &spec.exploration {
        Exploration::Rnd(r) => {
            let (predictor, target) = r.sizes(od as usize);
            let count = |s: &[usize]| parameters(s[0], &s[1..s.len() - 1], s[s.len() - 1]);
            count(&predictor) + count(&target)
        }
        _ => 0,
    };
    let p = parameters(od as usize, &cfg.actor_hidden, dist as usize)
        + parameters(od as usize, &cfg.critic_hidden, 1)
        + rnd;
    let rows = cfg.num_steps_per_env as u64 * spec.num_envs as u64;
    let iterations = spec.total_steps.div_ceil(rows.max(1));
    // Per row: observation, action, distribution (twice for Gaussian: mean and
    // sigma), log-probability, value, reward, done, advantage, return; under RND
    // the raw observation too.
    let raw = if rnd > 0 { od } else { 0 };
    let row = od + ad + 2 * dist + 6 + raw;
    let minibatch = rows / cfg.num_mini_batches.max(1) as u64;
    let act = activations(&cfg.actor_hidden, dist as usize) + activations(&cfg.critic_hidden, 1);
    // A rollout's rows are num_envs x num_steps_per_env: name the larger factor.
    let rows_field = if spec.num_envs >= cfg.num_steps_per_env {
        "num_envs"
    } else {
        "ppo.num_steps_per_env"
    };
    let (memory_bytes, memory) = parts(vec![
        ("num_envs", "environments", envs),
        (
            rows_field,
            "rollout storage",
            f32s(rows.saturating_mul(row)).saturating_mul(TENSOR_COPIES),
        ),
        (
            "ppo.actor_hidden",
            "networks and optimizer state",
            f32s(p) * PARAMETER_COPIES,
        ),
        (
            rows_field,
            "activations of a minibatch",
            f32s(minibatch.saturating_mul(act)).saturating_mul(ACTIVATION_COPIES),
        ),
    ]);
    // The rollout's forward passes, then the epochs' forward and backward passes.
    let samples = iterations as f64 * rows as f64;
    let flops = samples * p as f64 * (2.0 + FLOPS_PER_PARAMETER * cfg.num_learning_epochs as f64);
    Cost {
        memory_bytes,
        memory,
        env_steps: iterations.saturating_mul(rows),
        update_flops: flops,
    }
}

/// SAC: the replay buffer, the actor, critics and targets (and MaxInfoSAC's ensemble), a
/// batch's activations; the updates' passes.
fn sac(spec: &JobSpec, &Sizes { od, ad, envs }: &Sizes) -> Cost {
    let cfg = &spec.sac;
    let actor = parameters(od as usize, &cfg.actor_hidden, 2 * ad as usize);
    let critic = parameters((od + ad) as usize, &cfg.critic_hidden, 1);
    // MaxInfoSAC's ensemble, trained like the critics, and its target policy.
    let ensemble = match &spec.exploration {
        Exploration::Maxinfo(m) => m.parameter_count(od as usize, ad as usize) as u64,
        _ => 0,
    };
    let target_actor = if ensemble > 0 { actor } else { 0 };
    // The actor, two critics and their two targets (targets keep no moments).
    let p = actor + 2 * critic + ensemble;
    let stored = (cfg.replay_size as u64).min(spec.total_steps);
    let transition = 2 * od + ad + 2;
    let batch = cfg.batch_size as u64;
    let act =
        activations(&cfg.actor_hidden, 2 * ad as usize) + 2 * activations(&cfg.critic_hidden, 1);
    let (memory_bytes, memory) = parts(vec![
        ("num_envs", "environments", envs),
        (
            "sac.replay_size",
            "replay buffer",
            f32s(stored.saturating_mul(transition)),
        ),
        (
            "sac.critic_hidden",
            "networks, targets and optimizer state",
            f32s(p) * PARAMETER_COPIES + f32s(2 * critic + target_actor),
        ),
        (
            "sac.batch_size",
            "activations of a batch",
            f32s(batch.saturating_mul(act)).saturating_mul(ACTIVATION_COPIES * TENSOR_COPIES),
        ),
    ]);
    let updates =
        spec.total_steps.saturating_sub(cfg.learning_starts) as f64 * cfg.updates_per_step;
    // Per update and sample: the critics' step (forward and backward of both, the
    // targets' forward), then the actor's through both critics. MaxInfoSAC adds the
    // ensemble's passes: forward on the next states, forward and backward with the
    // actor, forward on the target policy's actions (and that policy's forward),
    // and its own regression step.
    let per_sample = FLOPS_PER_PARAMETER * (2 * critic) as f64
        + 2.0 * (2 * critic) as f64
        + FLOPS_PER_PARAMETER * (actor + 2 * critic) as f64
        + 2.0 * FLOPS_PER_PARAMETER * ensemble as f64
        + 2.0 * (2 * ensemble + target_actor) as f64;
    Cost {
        memory_bytes,
        memory,
        env_steps: spec.total_steps,
        update_flops: updates * batch as f64 * per_sample,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cost(json: &str) -> Cost {
        estimate(&JobSpec::from_json(json).unwrap()).unwrap()
    }

    #[test]
    fn parameters_count_weights_and_biases() {
        // 3 -> 4 -> 2: (3 + 1) 4 + (4 + 1) 2
        assert_eq!(parameters(3, &[4], 2), 26);
        assert_eq!(activations(&[4, 5], 2), 11);
    }

    #[test]
    fn the_examples_are_cheap_and_the_abusive_specs_are_not() {
        let example = cost(
            r#"{"task": "pendulum", "total_steps": 300000, "num_envs": 32,
                "ppo": {"num_steps_per_env": 64, "actor_hidden": [64, 64], "critic_hidden": [64, 64]}}"#,
        );
        assert!(example.memory_bytes < 100 << 20, "{example:?}");
        assert!(example.update_flops < 1e12, "{example:?}");
        // 65536 quadrupeds with four layers of 4096: tens of gigabytes.
        let wide = cost(
            r#"{"task": "ant_beam", "total_steps": 1000000, "num_envs": 65536,
                "ppo": {"actor_hidden": [4096, 4096, 4096, 4096], "critic_hidden": [4096, 4096, 4096, 4096]}}"#,
        );
        assert!(wide.memory_bytes > 16 << 30, "{wide:?}");
        assert_eq!(wide.memory[0].field, "num_envs");
        // One rollout of 1e8 steps per environment, whatever total_steps says.
        let long = cost(
            r#"{"task": "pendulum", "total_steps": 1000, "num_envs": 1024,
                "ppo": {"num_steps_per_env": 100000000}}"#,
        );
        assert_eq!(long.env_steps, 100_000_000 * 1024);
        assert!(long.memory_bytes > 1 << 40, "{long:?}");
        assert_eq!(long.memory[0].field, "ppo.num_steps_per_env");
    }

    #[test]
    fn sac_counts_the_replay_buffer_it_can_fill() {
        let small = cost(r#"{"task": "pendulum", "algorithm": "sac", "total_steps": 20000}"#);
        let big = cost(r#"{"task": "pendulum", "algorithm": "sac", "total_steps": 2000000}"#);
        // Pendulum transitions are 2 x 3 + 1 + 2 floats; the buffer holds up to 1e6.
        let grown = big.memory_bytes - small.memory_bytes;
        assert_eq!(grown, (1_000_000 - 20_000) * 9 * 4);
        assert!(big.update_flops > 90.0 * small.update_flops);
    }

    /// MaxInfoSAC's ensemble (5 x [256, 256] on pendulum: 5 x 68.1k parameters) and its
    /// target policy count in memory, and its passes in the update's work: 3.4 times SAC's
    /// with the same [256, 256] networks (`gage bench --only sac --threads 1`, where the
    /// ensemble's regression cannot overlap, measures 3.1x).
    #[test]
    fn maxinfo_counts_its_ensemble() {
        let spec = |exploration: &str| {
            format!(
                r#"{{"task": "pendulum", "algorithm": "sac", "total_steps": 20000,
                    "exploration": {exploration},
                    "sac": {{"actor_hidden": [256, 256], "critic_hidden": [256, 256]}}}}"#
            )
        };
        let sac = cost(&spec(r#"{"type": "entropy"}"#));
        let maxinfo = cost(&spec(r#"{"type": "maxinfo"}"#));
        let ensemble = 5 * ((5 * 256) + (257 * 256) + (257 * 4)) as u64;
        let actor = ((4 * 256) + (257 * 256) + (257 * 2)) as u64;
        assert_eq!(
            maxinfo.memory_bytes - sac.memory_bytes,
            4 * (ensemble * PARAMETER_COPIES + actor)
        );
        let ratio = maxinfo.update_flops / sac.update_flops;
        assert!((3.2..3.7).contains(&ratio), "{ratio}");
    }
}
