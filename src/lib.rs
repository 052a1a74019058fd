//! The `gage` command's library: local training runs, reports, the policy tools, the
//! benchmarks (the engine's and the store's), and the wiring of the service and its workers. `main.rs` parses the
//! command line and dispatches here.

pub mod bench;
pub mod local;
pub mod model;
pub mod policy;
pub mod report;
pub mod service;
pub mod store_bench;
pub mod sweep;
pub mod tenants;
