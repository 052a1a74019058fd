//! The policy network in plain Rust, summing in the generated kernel's order (bias, then
//! each input in turn): the reference the module is tested against and the native
//! baseline of the benchmark. The input-major loops let the compiler vectorize over
//! outputs, as the module does with f32x4.

use crate::model::{Activation, PolicyModel};

pub struct NativeNetwork {
    model: PolicyModel,
    /// Per layer, the weights transposed to [inputs][outputs].
    transposed: Vec<Vec<f32>>,
    buffers: [Vec<f32>; 2],
}

impl NativeNetwork {
    pub fn new(model: &PolicyModel) -> Self {
        let transposed = model
            .layers
            .iter()
            .map(|l| {
                let mut t = vec![0.0; l.weight.len()];
                for o in 0..l.outputs {
                    for i in 0..l.inputs {
                        t[i * l.outputs + o] = l.weight[o * l.inputs + i];
                    }
                }
                t
            })
            .collect();
        let widest = model
            .layers
            .iter()
            .map(|l| l.outputs)
            .chain([model.obs_dim])
            .max()
            .unwrap_or(0);
        Self {
            model: model.clone(),
            transposed,
            buffers: [vec![0.0; widest], vec![0.0; widest]],
        }
    }

    /// The network's outputs (what the head reads) for one raw observation.
    pub fn forward(&mut self, obs: &[f32]) -> &[f32] {
        let m = &self.model;
        let [a, b] = &mut self.buffers;
        let (mut x, mut y) = (a, b);
        match &m.normalization {
            Some(n) => {
                for (i, &v) in obs.iter().enumerate() {
                    x[i] = ((v as f64 - n.mean[i]) / n.denom[i]) as f32;
                }
            }
            None => x[..obs.len()].copy_from_slice(obs),
        }
        let last = m.layers.len() - 1;
        for (k, (l, t)) in m.layers.iter().zip(&self.transposed).enumerate() {
            let out = &mut y[..l.outputs];
            out.copy_from_slice(&l.bias);
            for (i, &xi) in x[..l.inputs].iter().enumerate() {
                for (o, &w) in out.iter_mut().zip(&t[i * l.outputs..(i + 1) * l.outputs]) {
                    *o += xi * w;
                }
            }
            if k < last {
                for v in out.iter_mut() {
                    *v = match m.activation {
                        Activation::Relu => v.max(0.0),
                        Activation::Elu if *v < 0.0 => v.exp() - 1.0,
                        Activation::Elu => *v,
                        Activation::Tanh => v.tanh(),
                    };
                }
            }
            std::mem::swap(&mut x, &mut y);
        }
        &x[..m.layers[last].outputs]
    }
}
