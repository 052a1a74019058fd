//! What the compiler needs to know about a trained policy: plain numbers, no tensors, so
//! this crate does not depend on the training engine (the engine depends on it).

use thiserror::Error;

/// The hidden layers' activation (the output layer has none).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Activation {
    Elu,
    Relu,
    Tanh,
}

/// One fully connected layer: `y = W x + b`, `W` row-major `[outputs][inputs]` as in
/// PyTorch and candle.
#[derive(Clone, Debug, PartialEq)]
pub struct Dense {
    pub inputs: usize,
    pub outputs: usize,
    pub weight: Vec<f32>,
    pub bias: Vec<f32>,
}

/// Empirical observation normalization: `(x - mean) / denom`, computed in f64 as the
/// engine does, so the module sees the same network inputs bit for bit.
#[derive(Clone, Debug, PartialEq)]
pub struct Normalization {
    pub mean: Vec<f64>,
    /// sqrt(var) + eps
    pub denom: Vec<f64>,
}

/// How the network's output becomes an action in policy units ([-1, 1]).
#[derive(Clone, Debug, PartialEq)]
pub enum Head {
    /// PPO: the output is the mean; sampling uses max(sigma, sigma0 (1 - g)) (eq. 2, the
    /// clamp of algorithm 2), then clips to [-1, 1].
    Gaussian { sigma: Vec<f32>, sigma0: f32 },
    /// SAC: the output is [mean, log sigma]; sigma = max(exp(clamp(log sigma)), sigma_LB)
    /// (algorithm 1), the action tanh(mean + sigma eps).
    Squashed {
        sigma0: f32,
        log_std_min: f32,
        log_std_max: f32,
    },
    /// One categorical of `bins` logits per action dimension. With `smoothing` the sample
    /// comes from algorithm 3 at delta_z,LB = (delta_z1 - delta_z0) g + delta_z0 (eq. 5).
    Categorical {
        bins: usize,
        smoothing: Option<Smoothing>,
    },
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Smoothing {
    pub delta_z0: f32,
    pub delta_z1: f32,
}

/// A policy ready to compile.
#[derive(Clone, Debug, PartialEq)]
pub struct PolicyModel {
    pub obs_dim: usize,
    pub action_dim: usize,
    pub normalization: Option<Normalization>,
    pub layers: Vec<Dense>,
    pub activation: Activation,
    pub head: Head,
    /// Per action dimension, the task's (low, high): policy units map linearly onto them.
    pub action_bounds: Vec<(f32, f32)>,
    /// Goal achievement at export: sets the floor until the host changes it.
    pub g: f32,
}

#[derive(Debug, Error, PartialEq)]
pub enum ModelError {
    #[error("the policy has no layers")]
    NoLayers,
    #[error("layer {layer}: {what}")]
    Layer { layer: usize, what: String },
    #[error("{0}")]
    Shape(String),
}

impl PolicyModel {
    /// Network outputs the head reads.
    pub fn head_outputs(&self) -> usize {
        match &self.head {
            Head::Gaussian { .. } => self.action_dim,
            Head::Squashed { .. } => 2 * self.action_dim,
            Head::Categorical { bins, .. } => self.action_dim * bins,
        }
    }

    /// Checks that the sizes fit together, so the compiler can index without checks.
    pub fn check(&self) -> Result<(), ModelError> {
        let shape = |s: String| Err(ModelError::Shape(s));
        if self.layers.is_empty() {
            return Err(ModelError::NoLayers);
        }
        if self.obs_dim == 0 || self.action_dim == 0 {
            return shape("obs_dim and action_dim must be at least 1".into());
        }
        let mut width = self.obs_dim;
        for (i, l) in self.layers.iter().enumerate() {
            let bad = |what: String| Err(ModelError::Layer { layer: i, what });
            if l.inputs != width {
                return bad(format!(
                    "takes {} inputs, the previous gives {width}",
                    l.inputs
                ));
            }
            if l.outputs == 0 || l.weight.len() != l.inputs * l.outputs {
                return bad(format!("weight has {} values", l.weight.len()));
            }
            if l.bias.len() != l.outputs {
                return bad(format!("bias has {} values", l.bias.len()));
            }
            if l.weight.iter().chain(&l.bias).any(|v| !v.is_finite()) {
                return bad("non-finite weight".into());
            }
            width = l.outputs;
        }
        if width != self.head_outputs() {
            return shape(format!(
                "the network gives {width} outputs, the head reads {}",
                self.head_outputs()
            ));
        }
        if let Some(n) = &self.normalization {
            if n.mean.len() != self.obs_dim || n.denom.len() != self.obs_dim {
                return shape("normalization does not match obs_dim".into());
            }
        }
        if let Head::Gaussian { sigma, .. } = &self.head {
            if sigma.len() != self.action_dim {
                return shape("sigma does not match action_dim".into());
            }
        }
        if let Head::Categorical { bins, .. } = &self.head {
            if *bins < 2 {
                return shape("a categorical needs at least 2 bins".into());
            }
        }
        if self.action_bounds.len() != self.action_dim {
            return shape("action_bounds does not match action_dim".into());
        }
        // A NaN here would pass through the module's min/max and make every action NaN.
        let mut scalars: Vec<f64> = vec![self.g as f64];
        scalars.extend(
            self.action_bounds
                .iter()
                .flat_map(|&(lo, hi)| [lo as f64, hi as f64]),
        );
        match &self.head {
            Head::Gaussian { sigma, sigma0 } => {
                scalars.push(*sigma0 as f64);
                scalars.extend(sigma.iter().map(|&v| v as f64));
            }
            Head::Squashed { sigma0, .. } => scalars.push(*sigma0 as f64),
            Head::Categorical { smoothing, .. } => scalars.extend(
                smoothing
                    .iter()
                    .flat_map(|s| [s.delta_z0 as f64, s.delta_z1 as f64]),
            ),
        }
        if let Some(n) = &self.normalization {
            scalars.extend(n.mean.iter().chain(&n.denom));
        }
        if scalars.iter().any(|v| !v.is_finite()) {
            return shape("g, sigma, bounds, smoothing and normalization must be finite".into());
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn one_layer(g: f32, sigma: f32) -> PolicyModel {
        PolicyModel {
            obs_dim: 1,
            action_dim: 1,
            normalization: None,
            layers: vec![Dense {
                inputs: 1,
                outputs: 1,
                weight: vec![1.0],
                bias: vec![0.0],
            }],
            activation: Activation::Relu,
            head: Head::Gaussian {
                sigma: vec![sigma],
                sigma0: 0.5,
            },
            action_bounds: vec![(-1.0, 1.0)],
            g,
        }
    }

    #[test]
    fn non_finite_parameters_are_refused() {
        assert_eq!(one_layer(0.5, 0.3).check(), Ok(()));
        for m in [one_layer(f32::NAN, 0.3), one_layer(0.5, f32::INFINITY)] {
            assert!(matches!(m.check(), Err(ModelError::Shape(_))), "{m:?}");
        }
    }
}
