//! A job's policy module compiled from one of its checkpoints: the one call that the
//! worker (the final policy) and the server (`?source=checkpoint`) both make.

use engine::export::{self, ExportError};
use engine::spec::JobSpec;
use engine::train::Checkpoint;

use crate::store::{now_ms, sha256_hex, StoredPolicy};

/// Compiles `ck`'s policy with its sha256 and metadata, as the store keeps policies.
/// CPU work of a few milliseconds: call it off the async threads.
pub fn compile(spec: &JobSpec, ck: &Checkpoint, job_id: &str) -> Result<StoredPolicy, ExportError> {
    let exported = export::compile_checkpoint(spec, ck, Some(job_id))?;
    Ok(StoredPolicy {
        sha256: sha256_hex(&exported.wasm),
        metadata: serde_json::to_string(&exported.metadata)?,
        wasm: exported.wasm,
        created_at: now_ms(),
    })
}
