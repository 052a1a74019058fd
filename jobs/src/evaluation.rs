//! Evaluations' calls that the server and the worker share: the spec an evaluation's
//! episodes run under (checked at submission), and the run itself (on a worker).

use std::time::{Duration, Instant};

use engine::evaluation::Recording;
use engine::export::{self, Budget, ExportError};
use engine::spec::{JobSpec, Problem};
use engine::tasks::TaskParams;
use wasm_policy::{Host, HostConfig, Metadata};

use crate::store::{EvaluationClaim, EvaluationResult, JobError};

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
        Some(m) => serde_json::from_value::<JobSpec>(m.spec.clone()).map_err(|e| {
            problem(
                "module",
                format!("the module's gage.policy spec is not a job spec: {e}"),
            )
        })?,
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

fn failed(code: &str, e: impl ToString) -> JobError {
    JobError {
        code: code.into(),
        message: e.to_string(),
    }
}

/// Runs a claimed evaluation in the sandbox within its wall-time limit. CPU work: call
/// it off the async threads.
pub fn run(claim: &EvaluationClaim) -> Result<(EvaluationResult, Option<Recording>), JobError> {
    let r = &claim.request;
    let sandbox = |e| failed("sandbox", e);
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
        ExportError::OutOfTime => failed(
            "wall_time_limit",
            format!("the evaluation ran past its limit of {} s", r.wall_seconds),
        ),
        ExportError::Host(e) => sandbox(e),
        e => failed("evaluation_failed", e),
    })?;
    let (mean_return, mean_goal_achievement) = run.means();
    let result = EvaluationResult {
        mean_return,
        mean_goal_achievement,
        episodes: run.episodes,
    };
    Ok((result, run.recording))
}
