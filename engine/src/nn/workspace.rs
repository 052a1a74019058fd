//! How a batch is split over threads, and the buffers that split needs.
//!
//! A batch is cut into chunks of [`CHUNK_ROWS`] rows (the last may be shorter), the same
//! chunks whatever the number of threads. Each chunk is one task on the current rayon
//! pool, with its own buffers; its weight gradients are its own partial sums, and the
//! network's gradient adds them up in chunk order. So one thread and many compute the
//! same operations in the same order and give the same bits.
//!
//! The buffers are allocated when a batch needs more chunks than any before, and reused.

use rayon::prelude::*;

/// Rows per chunk. A chunk's activations, 512 rows of 256 floats being 512 KB, stay in a
/// core's L2 cache between a matrix product and the element-wise pass that follows it.
pub const CHUNK_ROWS: usize = 512;

/// The buffers of one chunk, each for `CHUNK_ROWS` rows.
pub(super) struct Chunk {
    /// The input of each layer: `acts[0]` a copy of the network's input rows, `acts[i]`
    /// the output of layer i - 1. (The last layer writes into the caller's output.)
    pub acts: Vec<Vec<f32>>,
    /// dL/d(output of layer i), becoming dL/d(pre-activation) during the backward pass.
    pub deltas: Vec<Vec<f32>>,
    /// This chunk's part of dL/d(parameters), laid out like the parameters.
    pub grads: Vec<f32>,
}

impl Chunk {
    fn new(sizes: &[usize], param_count: usize) -> Self {
        let buffer = |width: &usize| vec![0.0; CHUNK_ROWS * width];
        Self {
            acts: sizes[..sizes.len() - 1].iter().map(buffer).collect(),
            deltas: sizes[1..].iter().map(buffer).collect(),
            grads: vec![0.0; param_count],
        }
    }
}

/// The chunks of one network, and the batch of its last forward pass.
#[derive(Default)]
pub(super) struct Workspace {
    chunks: Vec<Chunk>,
    /// Rows of the last forward pass's batch; `None` before the first.
    rows: Option<usize>,
}

/// Chunks a batch of `rows` rows is cut into.
fn chunk_count(rows: usize) -> usize {
    rows.div_ceil(CHUNK_ROWS)
}

impl Workspace {
    /// The chunks for a forward pass over `rows` rows, allocating any missing.
    pub fn for_forward(
        &mut self,
        sizes: &[usize],
        param_count: usize,
        rows: usize,
    ) -> &mut [Chunk] {
        let n = chunk_count(rows);
        while self.chunks.len() < n {
            self.chunks.push(Chunk::new(sizes, param_count));
        }
        self.rows = Some(rows);
        &mut self.chunks[..n]
    }

    /// The rows of the last forward pass and its chunks, holding what backward needs.
    pub fn for_backward(&mut self) -> Option<(usize, &mut [Chunk])> {
        let rows = self.rows?;
        Some((rows, &mut self.chunks[..chunk_count(rows)]))
    }
}

/// `out` = the chunks' gradients added up in chunk order, element by element; blocks of
/// elements are spread over the pool's threads, which changes no sum.
pub(super) fn sum_grads(chunks: &[Chunk], out: &mut [f32]) {
    const BLOCK: usize = 4096;
    if let [chunk] = chunks {
        out.copy_from_slice(&chunk.grads);
        return;
    }
    out.par_chunks_mut(BLOCK)
        .enumerate()
        .for_each(|(block, out)| {
            let start = block * BLOCK;
            out.fill(0.0);
            for chunk in chunks {
                let part = &chunk.grads[start..start + out.len()];
                for (o, g) in out.iter_mut().zip(part) {
                    *o += g;
                }
            }
        });
}
