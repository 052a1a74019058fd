//! The models loaded in this process, by id. A model is named by its content, so an id
//! always means the same model and sharing one parse between jobs, evaluations and
//! every environment copy changes nothing but the cost. Entries are weak: a model lives
//! while something that was built from it does, and is parsed again after that.

use std::collections::HashMap;
use std::sync::{Arc, Mutex, OnceLock, Weak};

use super::Model;

fn entries() -> &'static Mutex<HashMap<String, Weak<Model>>> {
    static ENTRIES: OnceLock<Mutex<HashMap<String, Weak<Model>>>> = OnceLock::new();
    ENTRIES.get_or_init(Default::default)
}

/// The loaded model `id`, while something holds it.
pub fn get(id: &str) -> Option<Arc<Model>> {
    let map = entries().lock().unwrap_or_else(|p| p.into_inner());
    map.get(id).and_then(Weak::upgrade)
}

/// Makes `model` the one [`get`] returns for its id, and hands it back shared.
pub fn insert(model: Model) -> Arc<Model> {
    let mut map = entries().lock().unwrap_or_else(|p| p.into_inner());
    map.retain(|_, w| w.strong_count() > 0);
    if let Some(existing) = map.get(model.id()).and_then(Weak::upgrade) {
        return existing;
    }
    let model = Arc::new(model);
    map.insert(model.id().to_string(), Arc::downgrade(&model));
    model
}
