//! One dense layer, y = f(x W^T + b), on a block of rows: its place in the flat parameter
//! buffer, its forward pass and its backward pass.

use std::ops::Range;

use super::activation::{activation_backward, bias_activation, Activation};
use super::matmul::{matmul, Matrix};

/// A layer's sizes and where its parameters sit: the weight `[outputs, inputs]` row-major
/// at `offset`, then the bias `[outputs]`.
#[derive(Clone, Copy, Debug)]
pub(super) struct Dense {
    pub inputs: usize,
    pub outputs: usize,
    pub offset: usize,
    /// `None` for the identity (the output layer).
    pub activation: Option<Activation>,
}

impl Dense {
    pub fn weight_range(&self) -> Range<usize> {
        self.offset..self.offset + self.outputs * self.inputs
    }

    pub fn bias_range(&self) -> Range<usize> {
        let start = self.offset + self.outputs * self.inputs;
        start..start + self.outputs
    }

    /// The layer's weight and bias together: where its gradient goes, too.
    pub fn range(&self) -> Range<usize> {
        self.offset..self.bias_range().end
    }

    /// y = f(x W^T + b) for the rows of `x` (`[rows, inputs]`) into `y` (`[rows, outputs]`).
    pub fn forward(&self, params: &[f32], x: &[f32], y: &mut [f32]) {
        let rows = x.len() / self.inputs;
        let w = Matrix::new(&params[self.weight_range()], self.outputs, self.inputs);
        matmul(y, Matrix::new(x, rows, self.inputs), w.t());
        bias_activation(y, &params[self.bias_range()], self.activation);
    }

    /// Backward through the layer for the rows of `x`, the layer's input, and `y`, its
    /// output (not read for the identity). `delta` holds dL/dy and becomes dL/dz (z the
    /// pre-activation). With z = x W^T + b:
    /// - `grads` (this layer's range of the gradient buffer), when given, becomes
    ///   dL/dW = dL/dz^T x and dL/db = the column sums of dL/dz;
    /// - `dx`, when given, becomes dL/dx = dL/dz W.
    pub fn backward(
        &self,
        params: &[f32],
        x: &[f32],
        y: &[f32],
        delta: &mut [f32],
        grads: Option<&mut [f32]>,
        dx: Option<&mut [f32]>,
    ) {
        let rows = delta.len() / self.outputs;
        let (dw, db) = match grads {
            Some(g) => {
                let (dw, db) = g.split_at_mut(self.outputs * self.inputs);
                (Some(dw), Some(db))
            }
            None => (None, None),
        };
        activation_backward(delta, y, self.activation, db);
        let dz = Matrix::new(delta, rows, self.outputs);
        if let Some(dw) = dw {
            matmul(dw, dz.t(), Matrix::new(x, rows, self.inputs));
        }
        if let Some(dx) = dx {
            let w = Matrix::new(&params[self.weight_range()], self.outputs, self.inputs);
            matmul(dx, dz, w);
        }
    }
}
