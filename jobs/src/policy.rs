//! A job's policy module compiled from one of its checkpoints: the one call that the
//! worker (the final policy) and the server (`?source=checkpoint`) both make; and the
//! final policy's deterministic evaluation, which the worker stores beside it.

use engine::export::{self, ExportError};
use engine::spec::JobSpec;
use engine::train::Checkpoint;

use engine::sweep::summary::{EVAL_EPISODES, EVAL_SEED};

use crate::store::{now_ms, sha256_hex, Evaluation, StoredPolicy};

/// Compiles `ck`'s policy with its sha256 and metadata, as the store keeps policies.
/// CPU work of a few milliseconds: call it off the async threads.
pub fn compile(spec: &JobSpec, ck: &Checkpoint, job_id: &str) -> Result<StoredPolicy, ExportError> {
    let exported = export::compile_checkpoint(spec, ck, Some(job_id))?;
    Ok(StoredPolicy {
        sha256: sha256_hex(&exported.wasm),
        metadata: serde_json::to_string(&exported.metadata)?,
        wasm: exported.wasm,
        created_at: now_ms(),
        evaluation: None,
    })
}

/// The module's deterministic evaluation on the episodes every sweep child is judged on
/// (`engine::sweep::summary`). CPU work of well under a second on the small tasks: call
/// it off the async threads.
pub fn evaluate(spec: &JobSpec, wasm: &[u8]) -> Result<Evaluation, ExportError> {
    let (mean_return, mean_goal_achievement) = export::evaluate_final(spec, wasm)?;
    Ok(Evaluation {
        episodes: EVAL_EPISODES,
        seed: EVAL_SEED,
        mean_return,
        mean_goal_achievement,
    })
}
