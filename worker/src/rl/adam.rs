//! Adam (Kingma & Ba 2015, as torch.optim.Adam with weight decay 0) with global-norm
//! gradient clipping.
//!
//! candle-nn's `AdamW` keeps its moments private, so a checkpoint could not carry them
//! and a resumed run would restart Adam cold; this one exposes its state by name.

use std::collections::HashMap;

use candle_core::backprop::GradStore;
use candle_core::{Result, Tensor, Var};

pub struct Adam {
    vars: Vec<(String, Var)>,
    m: Vec<Tensor>,
    v: Vec<Tensor>,
    pub step: u64,
    pub lr: f64,
    beta1: f64,
    beta2: f64,
    eps: f64,
}

impl Adam {
    pub fn new(vars: Vec<(String, Var)>, lr: f64) -> Result<Self> {
        let m = vars
            .iter()
            .map(|(_, v)| v.as_tensor().zeros_like())
            .collect::<Result<Vec<_>>>()?;
        let v = m.clone();
        Ok(Self {
            vars,
            m,
            v,
            step: 0,
            lr,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
        })
    }

    /// Global L2 norm of the gradients of all variables (missing gradients count as 0).
    pub fn grad_norm(&self, grads: &GradStore) -> Result<f64> {
        let mut sq = 0.0f64;
        for (_, var) in &self.vars {
            if let Some(g) = grads.get(var.as_tensor()) {
                sq += g.sqr()?.sum_all()?.to_scalar::<f32>()? as f64;
            }
        }
        Ok(sq.sqrt())
    }

    /// One Adam step after scaling the gradients so their global norm is at most
    /// `max_norm` (torch's `clip_grad_norm_`, eps 1e-6). Returns the norm before clipping.
    pub fn step_clipped(&mut self, grads: &GradStore, max_norm: Option<f64>) -> Result<f64> {
        let norm = self.grad_norm(grads)?;
        let scale = match max_norm {
            Some(max) if norm > max => max / (norm + 1e-6),
            _ => 1.0,
        };
        self.step += 1;
        let t = self.step as i32;
        let bc1 = 1.0 - self.beta1.powi(t);
        let bc2 = 1.0 - self.beta2.powi(t);
        for (i, (_, var)) in self.vars.iter().enumerate() {
            let Some(g) = grads.get(var.as_tensor()) else {
                continue;
            };
            let g = if scale != 1.0 {
                g.affine(scale, 0.0)?
            } else {
                g.clone()
            };
            // m <- b1 m + (1 - b1) g ; v <- b2 v + (1 - b2) g^2
            self.m[i] = ((&self.m[i] * self.beta1)? + (&g * (1.0 - self.beta1))?)?;
            self.v[i] = ((&self.v[i] * self.beta2)? + (g.sqr()? * (1.0 - self.beta2))?)?;
            // theta <- theta - lr * m_hat / (sqrt(v_hat) + eps)
            let denom = ((&self.v[i] / bc2)?.sqrt()? + self.eps)?;
            let update = ((&self.m[i] / bc1)? / denom)?;
            var.set(&(var.as_tensor() - (update * self.lr)?)?)?;
        }
        Ok(norm)
    }

    /// The moments by variable name, for checkpoints (`adam.m.<name>`, `adam.v.<name>`).
    pub fn state(&self) -> Vec<(String, Tensor)> {
        let mut out = Vec::with_capacity(2 * self.vars.len());
        for (i, (name, _)) in self.vars.iter().enumerate() {
            out.push((format!("adam.m.{name}"), self.m[i].clone()));
            out.push((format!("adam.v.{name}"), self.v[i].clone()));
        }
        out
    }

    /// Restores moments saved by [`Adam::state`]; names not in `saved` keep zeros.
    pub fn load_state(&mut self, saved: &HashMap<String, Tensor>, step: u64) {
        for (i, (name, _)) in self.vars.iter().enumerate() {
            if let Some(m) = saved.get(&format!("adam.m.{name}")) {
                self.m[i] = m.clone();
            }
            if let Some(v) = saved.get(&format!("adam.v.{name}")) {
                self.v[i] = v.clone();
            }
        }
        self.step = step;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    #[test]
    fn first_step_moves_each_weight_by_lr_against_its_gradient_sign() {
        let x = Var::from_slice(&[1.0f32, -2.0], 2, &Device::Cpu).unwrap();
        let mut opt = Adam::new(vec![("x".into(), x.clone())], 0.1).unwrap();
        // loss = sum(x^2 * 3): gradient 6x; bias-corrected first step is lr * sign(g).
        let loss = (x.as_tensor().sqr().unwrap() * 3.0)
            .unwrap()
            .sum_all()
            .unwrap();
        let grads = loss.backward().unwrap();
        let norm = opt.step_clipped(&grads, None).unwrap();
        assert!((norm - (36.0f64 + 144.0).sqrt()).abs() < 1e-4);
        let after = x.as_tensor().to_vec1::<f32>().unwrap();
        assert!(
            (after[0] - 0.9).abs() < 1e-5 && (after[1] + 1.9).abs() < 1e-5,
            "{after:?}"
        );
    }

    #[test]
    fn grad_norm_is_the_global_l2_norm() {
        let x = Var::from_slice(&[3.0f32, 4.0], 2, &Device::Cpu).unwrap();
        let opt = Adam::new(vec![("x".into(), x.clone())], 0.1).unwrap();
        let grads = x.as_tensor().sum_all().unwrap().backward().unwrap();
        assert!((opt.grad_norm(&grads).unwrap() - 2f64.sqrt()).abs() < 1e-6);
    }
}
