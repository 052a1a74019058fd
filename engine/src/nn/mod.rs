//! Dense networks on the CPU without a tensor library: the forward pass of an MLP that keeps
//! what its backward pass needs, the backward pass with weight and input gradients each
//! optional, and Adam over one flat parameter buffer.
//!
//! Parameters live in one `&[f32]` per network, layer after layer, each layer its weight
//! `[out, in]` row-major then its bias `[out]` (torch's and candle's `Linear`), so several
//! networks can share one buffer and one optimizer, and checkpoints keep their tensors.
//! Gradients use the same layout.
//!
//! - `activation`: ELU, tanh and ReLU with a polynomial exp, fused with the bias add
//! - `matmul`: the matrix products (the `gemm` crate, on the calling thread)
//! - `dense`: one layer, forward and backward on a block of rows
//! - `mlp`: the network: layers, batch split in chunks over the rayon pool, named tensors
//! - `workspace`: the per-chunk buffers, reused across steps, and the ordered gradient sum
//! - `adam`: Adam with global-norm clipping, fused over the flat buffer
//! - `simd`: runs the element-wise loops compiled for the widest vector unit present

pub mod activation;
pub mod adam;
mod dense;
pub mod matmul;
pub mod mlp;
mod simd;
mod workspace;

pub use activation::Activation;
pub use adam::Adam;
pub use mlp::{load_tensor, Mlp, NamedTensor};
pub use workspace::CHUNK_ROWS;

/// Work (rows x parameters) above which independent networks' passes (twin critics,
/// ensemble members) run side by side on the rayon pool: [64, 64] critics on a batch of
/// 256 (about 1.2M) stay sequential, since the hand-off would cost more than the work;
/// [256, 256] and up (17M and more) split. Each network's arithmetic is the same either
/// way, so the bits are too.
pub const PARALLEL_WORK: usize = 1 << 22;

/// What the network calls reject: lengths and names that do not fit the network.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum NnError {
    #[error("an MLP needs at least an input and an output size, all above zero; got {0:?}")]
    Sizes(Vec<usize>),
    #[error("{what}: expected {expected} values, got {got}")]
    Length {
        what: &'static str,
        expected: usize,
        got: usize,
    },
    #[error("{what}: {got} values are not whole rows of {width}")]
    Rows {
        what: &'static str,
        width: usize,
        got: usize,
    },
    #[error("backward before any forward pass")]
    NoForward,
    #[error("tensor `{0}` is missing")]
    MissingTensor(String),
    #[error("tensor `{name}`: expected shape {expected:?}, got {got:?} with {len} values")]
    TensorShape {
        name: String,
        expected: Vec<usize>,
        got: Vec<usize>,
        len: usize,
    },
}

/// `Ok` when `got == expected`.
fn check_len(what: &'static str, expected: usize, got: usize) -> Result<(), NnError> {
    if got == expected {
        Ok(())
    } else {
        Err(NnError::Length {
            what,
            expected,
            got,
        })
    }
}
