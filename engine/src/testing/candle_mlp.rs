//! The candle MLP the engine trained with before `nn`: `nn`'s tests check their forward
//! and backward passes against it and its autograd.

use candle_core::{Device, Result, Tensor, Var};
use candle_nn::{Linear, Module, VarMap};
use rand::Rng;

pub use crate::nn::Activation;

fn activate(activation: Activation, x: &Tensor) -> Result<Tensor> {
    match activation {
        Activation::Elu => x.elu(1.0),
        Activation::Relu => x.relu(),
        Activation::Tanh => x.tanh(),
    }
}

/// Linear layers with an activation between them and none after the last.
pub struct Mlp {
    layers: Vec<Linear>,
    activation: Activation,
}

impl Mlp {
    /// Creates the layers as variables `{prefix}.{i}.weight` / `.bias` in `varmap`, drawn
    /// from PyTorch's default `nn.Linear` initialization, U(-1/sqrt(fan_in), 1/sqrt(fan_in)),
    /// which rsl_rl keeps. The draw uses `rng`, so a seed fixes the network.
    pub fn new(
        varmap: &VarMap,
        prefix: &str,
        sizes: &[usize],
        activation: Activation,
        rng: &mut impl Rng,
        device: &Device,
    ) -> Result<Self> {
        let mut layers = Vec::with_capacity(sizes.len() - 1);
        for (i, w) in sizes.windows(2).enumerate() {
            let (fan_in, fan_out) = (w[0], w[1]);
            let bound = 1.0 / (fan_in as f32).sqrt();
            let mut draw = |n: usize, shape: &[usize], name: String| -> Result<Tensor> {
                let data: Vec<f32> = (0..n).map(|_| rng.random_range(-bound..bound)).collect();
                let var = Var::from_tensor(&Tensor::from_vec(data, shape, device)?)?;
                let t = var.as_tensor().clone();
                insert(varmap, name, var);
                Ok(t)
            };
            let weight = draw(
                fan_in * fan_out,
                &[fan_out, fan_in],
                format!("{prefix}.{i}.weight"),
            )?;
            let bias = draw(fan_out, &[fan_out], format!("{prefix}.{i}.bias"))?;
            layers.push(Linear::new(weight, Some(bias)));
        }
        Ok(Self { layers, activation })
    }

    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let mut h = x.clone();
        let last = self.layers.len() - 1;
        for (i, layer) in self.layers.iter().enumerate() {
            h = layer.forward(&h)?;
            if i < last {
                h = activate(self.activation, &h)?;
            }
        }
        Ok(h)
    }
}

/// Adds a variable under `name` (VarMap has no public insert of an existing Var).
pub fn insert(varmap: &VarMap, name: String, var: Var) {
    varmap
        .data()
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
        .insert(name, var);
}

/// All variables sorted by name: `VarMap::all_vars` has no stable order
/// (it iterates a hash map).
pub fn named_vars(varmap: &VarMap) -> Vec<(String, Var)> {
    let data = varmap
        .data()
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner());
    let mut vars: Vec<(String, Var)> = data.iter().map(|(k, v)| (k.clone(), v.clone())).collect();
    vars.sort_by(|a, b| a.0.cmp(&b.0));
    vars
}
