//! Trained policies as self-contained WebAssembly modules with GAGE sampling inside.
//!
//! [`codegen::compile`] turns a [`model::PolicyModel`] into a module that imports nothing
//! (ABI in [`abi`]); [`host::Host`] runs such modules, ours or anyone's, in a wasmtime
//! sandbox with fuel and memory limits.

pub mod abi;
pub mod codegen;
pub mod host;
pub mod model;
pub mod native;

pub use abi::Metadata;
pub use codegen::{compile, CompileError};
pub use host::{Host, HostConfig, HostError, Mode, Policy, Session};
pub use model::{Activation, Dense, Head, Normalization, PolicyModel, Smoothing};
