//! Robot models for the unit tests: the sled fixture the service's tests upload too, and
//! loading a set of files as the service does (written to a directory, default limits).

use std::sync::Arc;

use crate::model::{cache, Model, ModelError, ModelFiles, ModelLimits};

/// A sled on a slide along x with a hinged pole on top (a mesh), a motor on each, on a
/// floor.
pub const SLED: &str = include_str!("../../../tests/fixtures/sled.xml");
pub const POLE_OBJ: &str = include_str!("../../../tests/fixtures/meshes/pole.obj");

/// The sled's description `xml` (the fixture, or a variant of it) with its pole mesh.
pub fn sled_files(xml: &str) -> ModelFiles {
    let files = [("sled.xml", xml), ("meshes/pole.obj", POLE_OBJ)]
        .map(|(p, t)| (p.to_string(), t.as_bytes().to_vec()));
    ModelFiles::new("sled.xml", files.into()).unwrap()
}

/// `files` checked and loaded under the default limits.
pub fn load(files: &ModelFiles) -> Result<Model, ModelError> {
    load_within(files, &ModelLimits::default())
}

/// `files` checked and loaded under `limits`.
pub fn load_within(files: &ModelFiles, limits: &ModelLimits) -> Result<Model, ModelError> {
    let dir = tempfile::tempdir().unwrap();
    files.write_to(dir.path()).unwrap();
    Model::load(files, dir.path(), limits)
}

/// `files` loaded and kept in the model cache, as job specs name it.
pub fn loaded(files: &ModelFiles) -> Arc<Model> {
    cache::insert(load(files).unwrap())
}
