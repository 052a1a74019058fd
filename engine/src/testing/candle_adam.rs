//! The candle Adam (Kingma & Ba 2015, as torch.optim.Adam with weight decay 0, with
//! global-norm gradient clipping) the engine trained with before `nn`: `nn::Adam`'s tests
//! check the flat optimizer against it.

use candle_core::backprop::GradStore;
use candle_core::{Result, Tensor, Var};

/// The moments live in plain vectors: for the small networks of RL, one loop over the
/// parameters is far cheaper than a dozen tensor ops (each with its own allocation) per
/// variable.
pub struct Adam {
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
    pub fn new(vars: Vec<(String, Var)>, lr: f64) -> Result<Self> {
        let m: Vec<Vec<f32>> = vars
            .iter()
            .map(|(_, v)| vec![0.0; v.elem_count()])
            .collect();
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
