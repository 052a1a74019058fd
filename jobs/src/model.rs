//! A stored model made ready for the engine: its files written to a private directory
//! (the loaders read includes and meshes from disk), parsed once, and kept in the
//! engine's cache while the returned handle lives, so that the job specs naming it
//! validate and train.

use std::sync::mpsc;
use std::sync::Arc;
use std::time::Duration;

use engine::model::{cache, Model, ModelError, ModelFiles, ModelLimits};

/// How long loading a model may take. The limits on bytes, bodies and triangles bound
/// it already; this bounds what they miss.
pub const LOAD_TIMEOUT: Duration = Duration::from_secs(20);

/// `files` checked and parsed within [`LOAD_TIMEOUT`], or the loaded model of the same id.
pub fn load(files: &ModelFiles, limits: &ModelLimits) -> Result<Arc<Model>, ModelError> {
    if let Some(loaded) = cache::get(&files.id()) {
        return Ok(loaded);
    }
    let (files, limits) = (files.clone(), limits.clone());
    let (tx, rx) = mpsc::channel();
    // A thread of its own, so that a loader stuck on a pathological file holds up no
    // request and no training: past the timeout its result is dropped.
    std::thread::spawn(move || {
        let _ = tx.send(load_now(&files, &limits));
    });
    rx.recv_timeout(LOAD_TIMEOUT).unwrap_or_else(|_| {
        Err(ModelError::Load(format!(
            "loading took over {LOAD_TIMEOUT:?}"
        )))
    })
}

fn load_now(files: &ModelFiles, limits: &ModelLimits) -> Result<Arc<Model>, ModelError> {
    let io = |e: std::io::Error| ModelError::Load(format!("writing the files to load them: {e}"));
    let dir = tempfile::tempdir().map_err(io)?;
    files.write_to(dir.path()).map_err(io)?;
    Ok(cache::insert(Model::load(files, dir.path(), limits)?))
}
