//! Adam (Kingma & Ba 2015, as torch.optim.Adam with weight decay 0) with global-norm
//! gradient clipping.
//!
//! candle-nn's `AdamW` keeps its moments private, so a checkpoint could not carry them
//! and a resumed run would restart Adam cold; this one exposes its state by name.

use std::collections::HashMap;

use candle_core::backprop::GradStore;
use candle_core::{Result, Tensor, Var};

/// The moments live in plain vectors: for the small networks of RL, one loop over the
/// parameters is far cheaper than a dozen tensor ops (each with its own allocation) per
/// variable.
pub struct Adam {
    /// Prefix of this optimizer's entries in a checkpoint.
    name: String,
    vars: Vec<(String, Var)>,
    m: Vec<Vec<f32>>,
    v: Vec<Vec<f32>>,
    pub step: u64,
    pub lr: f64,
    beta1: f32,
    beta2: f32,
    eps: f32,
}

impl Adam {
    pub fn new(name: &str, vars: Vec<(String, Var)>, lr: f64) -> Result<Self> {
        let m: Vec<Vec<f32>> = vars
            .iter()
            .map(|(_, v)| vec![0.0; v.elem_count()])
            .collect();
        let v = m.clone();
        Ok(Self {
            name: name.to_string(),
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

    pub fn name(&self) -> &str {
        &self.name
    }

    fn gradients(&self, grads: &GradStore) -> Result<Vec<Option<Vec<f32>>>> {
        self.vars
            .iter()
            .map(|(_, var)| {
                grads
                    .get(var.as_tensor())
                    .map(|g| g.flatten_all()?.to_vec1::<f32>())
                    .transpose()
            })
            .collect()
    }

    /// One Adam step after scaling the gradients so their global norm is at most
    /// `max_norm` (torch's `clip_grad_norm_`, eps 1e-6). Returns the norm before clipping.
    pub fn step_clipped(&mut self, grads: &GradStore, max_norm: Option<f64>) -> Result<f64> {
        let gradients = self.gradients(grads)?;
        let norm = global_norm(&gradients);
        let scale = match max_norm {
            Some(max) if norm > max => (max / (norm + 1e-6)) as f32,
            _ => 1.0,
        };
        self.step += 1;
        let t = self.step as i32;
        let bc1 = 1.0 - self.beta1.powi(t);
        let bc2 = 1.0 - self.beta2.powi(t);
        let lr = self.lr as f32;
        let (b1, b2, eps) = (self.beta1, self.beta2, self.eps);
        for (i, g) in gradients.iter().enumerate() {
            let Some(g) = g else {
                continue;
            };
            let var = &self.vars[i].1;
            let mut theta = var.flatten_all()?.to_vec1::<f32>()?;
            for (((p, m), v), &g) in theta
                .iter_mut()
                .zip(self.m[i].iter_mut())
                .zip(self.v[i].iter_mut())
                .zip(g)
            {
                let g = g * scale;
                // m <- b1 m + (1 - b1) g ; v <- b2 v + (1 - b2) g^2
                *m = b1 * *m + (1.0 - b1) * g;
                *v = b2 * *v + (1.0 - b2) * g * g;
                // theta <- theta - lr * m_hat / (sqrt(v_hat) + eps)
                *p -= lr * (*m / bc1) / ((*v / bc2).sqrt() + eps);
            }
            var.set(&Tensor::from_vec(theta, var.shape(), var.device())?)?;
        }
        Ok(norm)
    }

    /// The moments by variable name, for checkpoints (`<optimizer>.m.<var>`, `.v.<var>`).
    pub fn state(&self) -> Result<Vec<(String, Tensor)>> {
        let mut out = Vec::with_capacity(2 * self.vars.len());
        for (i, (name, var)) in self.vars.iter().enumerate() {
            let as_tensor = |x: &[f32]| Tensor::from_slice(x, var.shape(), var.device());
            out.push((format!("{}.m.{name}", self.name), as_tensor(&self.m[i])?));
            out.push((format!("{}.v.{name}", self.name), as_tensor(&self.v[i])?));
        }
        Ok(out)
    }

    /// Restores moments saved by [`Adam::state`]; names not in `saved` keep zeros.
    pub fn load_state(&mut self, saved: &HashMap<String, Tensor>, step: u64) -> Result<()> {
        for (i, (name, _)) in self.vars.iter().enumerate() {
            if let Some(m) = saved.get(&format!("{}.m.{name}", self.name)) {
                self.m[i] = m.flatten_all()?.to_vec1::<f32>()?;
            }
            if let Some(v) = saved.get(&format!("{}.v.{name}", self.name)) {
                self.v[i] = v.flatten_all()?.to_vec1::<f32>()?;
            }
        }
        self.step = step;
        Ok(())
    }
}

fn global_norm(gradients: &[Option<Vec<f32>>]) -> f64 {
    gradients
        .iter()
        .flatten()
        .flat_map(|g| g.iter())
        .map(|&x| (x as f64) * (x as f64))
        .sum::<f64>()
        .sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    #[test]
    fn first_step_moves_each_weight_by_lr_against_its_gradient_sign() {
        let x = Var::from_slice(&[1.0f32, -2.0], 2, &Device::Cpu).unwrap();
        let mut opt = Adam::new("adam", vec![("x".into(), x.clone())], 0.1).unwrap();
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
    fn clipping_scales_the_gradient_that_enters_the_moments() {
        let x = Var::from_slice(&[0.0f32], 1, &Device::Cpu).unwrap();
        let mut opt = Adam::new("adam", vec![("x".into(), x.clone())], 0.1).unwrap();
        let step = |opt: &mut Adam, slope: f64| {
            let loss = (x.as_tensor() * slope).unwrap().sum_all().unwrap();
            opt.step_clipped(&loss.backward().unwrap(), Some(1.0))
                .unwrap()
        };
        assert!((step(&mut opt, 100.0) - 100.0).abs() < 1e-4);
        step(&mut opt, 0.5);
        // By hand: g1 = 1 (clipped from 100), g2 = 0.5 (unclipped).
        let (m1, v1) = (0.1, 0.001);
        let (m2, v2) = (0.9 * m1 + 0.1 * 0.5, 0.999 * v1 + 0.001 * 0.25);
        let u1 = 1.0;
        let u2 = (m2 / (1.0 - 0.81)) / ((v2 / (1.0 - 0.998001f64)).sqrt() + 1e-8);
        let expected = -0.1 * (u1 + u2);
        let got = x.as_tensor().to_vec1::<f32>().unwrap()[0] as f64;
        assert!((got - expected).abs() < 1e-5, "{got} vs {expected}");
    }
}
