//! Evaluations' calls that the server and the worker share: the spec an evaluation's
//! episodes run under (checked at submission), and the run itself (on a worker).

use std::time::{Duration, Instant};

use engine::evaluation::Recording;
use engine::export::{self, Budget, ExportError};
use engine::spec::{JobSpec, Problem};
use engine::tasks::TaskParams;
use wasm_policy::{Host, HostConfig, Metadata};

use crate::store::{ErrorCode, EvaluationClaim, EvaluationResult, JobError};

fn problem(field: &str, message: String) -> Vec<Problem> {
    vec![Problem {
        field: field.into(),
        message,
    }]
}

/// The spec an evaluation of a module with `metadata` runs under on `task`: the spec the
/// module was trained from (its goal source and task parameters), else the task's
/// defaults; `task_params`, when given, replace the spec's. Every problem names the
/// request's field.
pub fn spec_for(
    metadata: Option<&Metadata>,
    task: &str,
    task_params: Option<TaskParams>,
) -> Result<JobSpec, Vec<Problem>> {
    let trained = metadata.filter(|m| m.spec != serde_json::json!({}));
    let mut spec = match trained {
        Some(m) if m.task != task => {
            return Err(problem(
                "task",
                format!("the module was trained on `{}`, not `{task}`", m.task),
            ))
        }
        Some(m) => {
            let spec = serde_json::from_value::<JobSpec>(m.spec.clone()).map_err(|e| {
                problem(
                    "module",
                    format!("the module's gage.policy spec is not a job spec: {e}"),
                )
            })?;
            if spec.task != m.task {
                return Err(problem(
                    "module",
                    format!(
                        "the module's metadata names `{}` and its spec `{}`",
                        m.task, spec.task
                    ),
                ));
            }
            spec
        }
        None => JobSpec::defaults_for(task).map_err(|e| e.problems)?,
    };
    if let Some(params) = task_params {
        spec.task_params = params;
    }
    spec.validate().map_err(|e| {
        e.problems
            .into_iter()
            .map(|p| Problem {
                field: if p.field.starts_with("task_params") || p.field == "task" {
                    p.field
                } else {
                    format!("module.spec.{}", p.field)
                },
                message: p.message,
            })
            .collect::<Vec<_>>()
    })?;
    Ok(spec)
}

/// Runs a claimed evaluation in the sandbox within its wall-time limit. CPU work: call
/// it off the async threads.
pub fn run(claim: &EvaluationClaim) -> Result<(EvaluationResult, Option<Recording>), JobError> {
    let r = &claim.request;
    let sandbox = |e| JobError::new(ErrorCode::Sandbox, e);
    let policy = Host::new(HostConfig::default())
        .and_then(|h| h.load(&claim.wasm))
        .map_err(sandbox)?;
    let budget = Budget {
        deadline: Some(Instant::now() + Duration::from_secs(r.wall_seconds)),
    };
    let run = export::run_module(
        &claim.spec,
        &policy,
        r.episodes,
        &r.sampling,
        r.record,
        &budget,
    )
    .map_err(|e| match e {
        ExportError::OutOfTime => JobError::new(
            ErrorCode::WallTimeLimit,
            format!("the evaluation ran past its limit of {} s", r.wall_seconds),
        ),
        ExportError::Host(e) => sandbox(e),
        e => JobError::new(ErrorCode::EvaluationFailed, e),
    })?;
    // JSON has no infinities or NaN: a result with one would be stored as null and fail
    // every later read. Huge reward weights or a module's huge actions get there.
    let finite = |e: &engine::evaluation::EpisodeResult| {
        e.ret.is_finite()
            && e.goal_achievement.is_finite()
            && e.metrics.values().all(|m| m.is_finite())
    };
    if let Some(i) = run.episodes.iter().position(|e| !finite(e)) {
        return Err(JobError::new(
            ErrorCode::NonFiniteResult,
            format!("episode {i}'s return, goal achievement or a metric is not finite"),
        ));
    }
    let (mean_return, mean_goal_achievement) = run.means();
    let result = EvaluationResult {
        mean_return,
        mean_goal_achievement,
        episodes: run.episodes,
    };
    Ok((result, run.recording))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_module_is_evaluated_under_its_own_spec_on_its_own_task() {
        let mut m = Metadata::bare("pendulum", "ppo", 0.0);
        assert_eq!(
            spec_for(Some(&m), "pendulum", None).unwrap(),
            JobSpec::defaults_for("pendulum").unwrap(),
            "a bare module: the task's defaults"
        );
        m.spec = serde_json::json!({"task": "pendulum", "total_steps": 9, "seed": 3});
        assert_eq!(spec_for(Some(&m), "pendulum", None).unwrap().seed, 3);
        let wrong = spec_for(Some(&m), "cartpole", None).unwrap_err();
        assert_eq!(wrong[0].field, "task");
        m.spec = serde_json::json!({"task": "cartpole", "total_steps": 9});
        let split = spec_for(Some(&m), "pendulum", None).unwrap_err();
        assert_eq!(split[0].field, "module");
        assert!(split[0]
            .message
            .contains("`pendulum` and its spec `cartpole`"));
        let mut weights = std::collections::BTreeMap::new();
        weights.insert("nope".to_string(), 1.0);
        let params = TaskParams {
            weights,
            ..TaskParams::default()
        };
        let unknown = spec_for(None, "pendulum", Some(params)).unwrap_err();
        assert!(unknown[0].field.starts_with("task_params"), "{unknown:?}");
    }
}
