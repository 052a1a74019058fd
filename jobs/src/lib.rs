//! The job system around the engine: the store that owns every table and every fenced
//! write, and the job-level calls that the server and the worker share.

pub mod evaluation;
pub mod limits;
pub mod model;
pub mod policy;
pub mod quota;
pub mod scratch;
pub mod store;
