//! What this service admits of one request: ceilings on a job's estimated memory and work
//! (refused at submission, naming the field that sizes the excess), on evaluations and
//! uploads, and the default retry budget. What a tenant may hold in all is its quotas
//! ([`crate::quota`]).

use engine::cost::{self, Cost};
use engine::model::ModelLimits;
use engine::spec::{JobSpec, Problem};
use serde::Serialize;

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Limits {
    /// Estimated peak memory of one job. 8 GiB lets two jobs train at once on a 24 GB
    /// machine with room for the system.
    pub max_job_memory_bytes: u64,
    /// Environment steps of one job (PPO counts whole rollouts).
    pub max_job_env_steps: u64,
    /// Floating-point operations of one job's network updates: 1e16 is about two days of
    /// this 2-core machine's updates at ~50 GFLOP/s.
    pub max_job_update_flops: f64,
    /// Attempts in a row that may die before storing a checkpoint, unless a spec says.
    pub default_max_attempts: i64,
    /// Episodes one evaluation may run (each in its own module instance).
    pub max_evaluation_episodes: usize,
    /// Episodes one evaluation may record: a recorded locomotion episode of 1,000 steps
    /// is about 1.5 MB of JSON.
    pub max_recorded_episodes: usize,
    /// Largest policy module an evaluation may upload: a module of the paper's
    /// [512, 512] networks is about 1.2 MB.
    pub max_module_bytes: usize,
    /// Wall-time limit of one evaluation attempt on a worker.
    pub evaluation_wall_seconds: u64,
    /// Steps one evaluation may record (recorded episodes times their length): a worker
    /// holds the recording in memory, about 1.5 KB of JSON per locomotion step.
    pub max_recorded_steps: usize,
    /// What one uploaded model may hold (files' bytes, bodies, degrees of freedom, mesh
    /// triangles).
    pub model: ModelLimits,
    /// Wall time of one request, its headers and body included (the event stream is
    /// exempt once its headers are read): a client that trickles its bytes is cut off
    /// past it, with a 408 once its headers are in.
    pub request_timeout_seconds: u64,
    /// Requests each API key may make (a key-less server's requests share one
    /// allowance); more is a 429 with `Retry-After`. `None`: no limit, what a server of
    /// one user's wants.
    pub rate_limit: Option<RateLimit>,
}

/// A token bucket per key: `burst` requests at once, refilled at `requests_per_second`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct RateLimit {
    pub requests_per_second: u32,
    pub burst: u32,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            max_job_memory_bytes: 8 << 30,
            max_job_env_steps: 1_000_000_000,
            max_job_update_flops: 1e16,
            default_max_attempts: crate::store::DEFAULT_MAX_ATTEMPTS,
            max_evaluation_episodes: 100,
            max_recorded_episodes: 5,
            max_module_bytes: 16 << 20,
            evaluation_wall_seconds: 120,
            max_recorded_steps: 20_000,
            model: ModelLimits::default(),
            request_timeout_seconds: 30,
            rate_limit: None,
        }
    }
}

fn gib(bytes: u64) -> String {
    format!("{:.1} GiB", bytes as f64 / (1u64 << 30) as f64)
}

impl Limits {
    /// The spec's cost, or every limit it exceeds, each named by the field that sizes it.
    pub fn admit(&self, spec: &JobSpec) -> Result<Cost, Vec<Problem>> {
        let Some(cost) = cost::estimate(spec) else {
            return Err(vec![Problem {
                field: "task".into(),
                message: format!("unknown task `{}`", spec.task),
            }]);
        };
        // A rollout longer than `total_steps` is what sizes the work, whatever that says.
        let steps_field = if cost.env_steps > spec.total_steps {
            "ppo.num_steps_per_env"
        } else {
            "total_steps"
        };
        let mut problems = Vec::new();
        if cost.memory_bytes > self.max_job_memory_bytes {
            let largest = &cost.memory[0];
            problems.push(Problem {
                field: largest.field.into(),
                message: format!(
                    "the job would need about {} of memory ({} of it {}), above this \
                     server's limit of {} per job",
                    gib(cost.memory_bytes),
                    gib(largest.bytes),
                    largest.what,
                    gib(self.max_job_memory_bytes),
                ),
            });
        }
        if cost.env_steps > self.max_job_env_steps {
            problems.push(Problem {
                field: steps_field.into(),
                message: format!(
                    "the job would take {} environment steps, above this server's limit of {}",
                    cost.env_steps, self.max_job_env_steps
                ),
            });
        }
        if cost.update_flops > self.max_job_update_flops {
            problems.push(Problem {
                field: steps_field.into(),
                message: format!(
                    "the job's network updates would take about {:.1e} floating-point \
                     operations, above this server's limit of {:.1e}",
                    cost.update_flops, self.max_job_update_flops
                ),
            });
        }
        if problems.is_empty() {
            Ok(cost)
        } else {
            Err(problems)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(json: &str) -> JobSpec {
        JobSpec::from_json(json).unwrap()
    }

    #[test]
    fn the_examples_pass_and_costly_specs_are_refused_naming_the_field() {
        let limits = Limits::default();
        for example in [
            "cartpole-ppo-gage",
            "pendulum-sac-gage",
            "cartpole_swingup-ppo-gage",
        ] {
            let path = format!("{}/../examples/{example}.json", env!("CARGO_MANIFEST_DIR"));
            let text = std::fs::read_to_string(path).unwrap();
            assert!(limits.admit(&spec(&text)).is_ok(), "{example}");
        }
        let wide = limits
            .admit(&spec(
                r#"{"task": "ant_beam", "total_steps": 1000000, "num_envs": 65536,
                    "ppo": {"actor_hidden": [4096, 4096, 4096, 4096],
                            "critic_hidden": [4096, 4096, 4096, 4096]}}"#,
            ))
            .unwrap_err();
        assert_eq!(wide[0].field, "num_envs");
        assert!(
            wide[0].message.contains("limit of 8.0 GiB"),
            "{}",
            wide[0].message
        );
        let long = limits
            .admit(&spec(
                r#"{"task": "pendulum", "total_steps": 1000, "num_envs": 1024,
                    "ppo": {"num_steps_per_env": 100000000}}"#,
            ))
            .unwrap_err();
        let fields: Vec<&str> = long.iter().map(|p| p.field.as_str()).collect();
        assert_eq!(fields, ["ppo.num_steps_per_env"; 3]);
    }
}
