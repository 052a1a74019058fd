//! Adam over one flat parameter buffer, with global-norm gradient clipping: the semantics
//! of the candle Adam the engine trained with before (torch's `Adam` with weight decay 0 after `clip_grad_norm_`), as
//! one pass over the buffer for the norm and one fused pass for the update.

use super::simd::vectorized;
use super::{check_len, NnError};

pub struct Adam {
    /// First and second moments, one per parameter.
    m: Vec<f32>,
    v: Vec<f32>,
    pub step: u64,
    pub lr: f64,
    beta1: f32,
    beta2: f32,
    eps: f32,
}

impl Adam {
    /// For a buffer of `len` parameters, with torch's defaults (betas 0.9 and 0.999,
    /// eps 1e-8).
    pub fn new(len: usize, lr: f64) -> Self {
        Self {
            m: vec![0.0; len],
            v: vec![0.0; len],
            step: 0,
            lr,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
        }
    }

    /// The first and second moments, laid out like the parameters (for checkpoints).
    pub fn moments(&self) -> (&[f32], &[f32]) {
        (&self.m, &self.v)
    }

    pub fn moments_mut(&mut self) -> (&mut [f32], &mut [f32]) {
        (&mut self.m, &mut self.v)
    }

    /// One Adam step of `params` along `grads` after scaling the gradients so that their
    /// global norm is at most `max_norm` (torch's `clip_grad_norm_`: by max / (norm + 1e-6)
    /// when norm > max). Returns the norm before clipping.
    pub fn step_clipped(
        &mut self,
        params: &mut [f32],
        grads: &[f32],
        max_norm: Option<f64>,
    ) -> Result<f64, NnError> {
        check_len("parameters", self.m.len(), params.len())?;
        check_len("gradients", self.m.len(), grads.len())?;
        let norm = global_norm(grads);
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
        let (m, v) = (&mut self.m, &mut self.v);
        vectorized(|| {
            for (((p, m), v), &g) in params
                .iter_mut()
                .zip(m.iter_mut())
                .zip(v.iter_mut())
                .zip(grads)
            {
                let g = g * scale;
                // m <- b1 m + (1 - b1) g ; v <- b2 v + (1 - b2) g^2
                *m = b1 * *m + (1.0 - b1) * g;
                *v = b2 * *v + (1.0 - b2) * g * g;
                // theta <- theta - lr m_hat / (sqrt(v_hat) + eps), with the bias-corrected
                // moments m_hat = m / (1 - b1^t), v_hat = v / (1 - b2^t)
                *p -= lr * (*m / bc1) / ((*v / bc2).sqrt() + eps);
            }
        });
        Ok(norm)
    }
}

/// sqrt(sum g^2), accumulated in f64 in 8 interleaved partial sums (so that the loop
/// vectorizes; a fixed order, so the same bits every time).
fn global_norm(grads: &[f32]) -> f64 {
    vectorized(|| {
        let mut sums = [0.0f64; 8];
        let blocks = grads.chunks_exact(8);
        let tail: f64 = blocks
            .remainder()
            .iter()
            .map(|&g| g as f64 * g as f64)
            .sum();
        for block in blocks {
            for (s, &g) in sums.iter_mut().zip(block) {
                *s += g as f64 * g as f64;
            }
        }
        (sums.iter().sum::<f64>() + tail).sqrt()
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::candle_adam as reference;
    use candle_core::{Device, Tensor, Var};
    use rand::{Rng, SeedableRng};
    use rand_pcg::Pcg64;

    /// The same gradients through the candle Adam (on candle variables) and through the
    /// flat one, with and without clipping taking effect.
    #[test]
    fn matches_the_candle_adam_with_clipping() -> candle_core::Result<()> {
        let mut rng = Pcg64::seed_from_u64(3);
        let shapes: [&[usize]; 3] = [&[7, 5], &[7], &[3, 7]];
        let mut flat: Vec<f32> = Vec::new();
        let mut vars = Vec::new();
        for (i, shape) in shapes.iter().enumerate() {
            let n: usize = shape.iter().product();
            let data: Vec<f32> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
            flat.extend(&data);
            // Names sort in buffer order, the order of the reference's variables.
            let var = Var::from_tensor(&Tensor::from_vec(data, *shape, &Device::Cpu)?)?;
            vars.push((format!("p{i}"), var));
        }
        let mut want = reference::Adam::new(vars.clone(), 0.01)?;
        let mut adam = Adam::new(flat.len(), 0.01);
        // Gradient norms of about 6 and about 0.6: clipped at 1, then not.
        for (step, size) in [1.0f32, 1.0, 0.1, 0.1, 1.0].into_iter().enumerate() {
            let grads: Vec<f32> = (0..flat.len())
                .map(|_| rng.random_range(-size..size))
                .collect();
            // L = sum_i <p_i, g_i> has gradient g_i.
            let mut loss = Tensor::zeros((), candle_core::DType::F32, &Device::Cpu)?;
            let mut offset = 0;
            for (_, var) in &vars {
                let n = var.elem_count();
                let g = Tensor::from_slice(&grads[offset..offset + n], var.shape(), &Device::Cpu)?;
                loss = (loss + (var.as_tensor() * g)?.sum_all()?)?;
                offset += n;
            }
            let want_norm = want.step_clipped(&loss.backward()?, Some(1.0))?;
            let norm = adam
                .step_clipped(&mut flat, &grads, Some(1.0))
                .expect("lengths");
            assert!(
                (norm - want_norm).abs() < 1e-9 * want_norm,
                "step {step}: norm"
            );
            let mut offset = 0;
            for (name, var) in &vars {
                let want = var.flatten_all()?.to_vec1::<f32>()?;
                for (i, w) in want.iter().enumerate() {
                    let got = flat[offset + i];
                    assert!(
                        (got - w).abs() <= 1e-6,
                        "step {step}, {name}[{i}]: {got} vs {w}"
                    );
                }
                offset += want.len();
            }
        }
        Ok(())
    }

    #[test]
    fn first_step_moves_each_weight_by_lr_against_its_gradient_sign() {
        let mut params = [1.0f32, -2.0];
        let mut adam = Adam::new(2, 0.1);
        // L = 3 sum(x^2): gradient 6x; the bias-corrected first step is lr sign(g).
        let norm = adam.step_clipped(&mut params, &[6.0, -12.0], None).unwrap();
        assert!((norm - (36.0f64 + 144.0).sqrt()).abs() < 1e-9);
        assert!(
            (params[0] - 0.9).abs() < 1e-6 && (params[1] + 1.9).abs() < 1e-6,
            "{params:?}"
        );
    }

    #[test]
    fn clipping_scales_the_gradient_that_enters_the_moments() {
        let mut params = [0.0f32];
        let mut adam = Adam::new(1, 0.1);
        assert_eq!(
            adam.step_clipped(&mut params, &[100.0], Some(1.0)).unwrap(),
            100.0
        );
        adam.step_clipped(&mut params, &[0.5], Some(1.0)).unwrap();
        // By hand: g1 = 1 (clipped from 100), g2 = 0.5 (unclipped).
        let (m1, v1) = (0.1, 0.001);
        let (m2, v2) = (0.9 * m1 + 0.1 * 0.5, 0.999 * v1 + 0.001 * 0.25);
        let u1 = 1.0;
        let u2 = (m2 / (1.0 - 0.81)) / ((v2 / (1.0 - 0.998001f64)).sqrt() + 1e-8);
        let expected = -0.1 * (u1 + u2);
        assert!(
            (params[0] as f64 - expected).abs() < 1e-5,
            "{} vs {expected}",
            params[0]
        );
    }

    #[test]
    fn wrong_lengths_are_errors() {
        let mut adam = Adam::new(3, 0.1);
        assert!(adam.step_clipped(&mut [0.0; 3], &[0.0; 2], None).is_err());
        assert!(adam.step_clipped(&mut [0.0; 4], &[0.0; 4], None).is_err());
        assert_eq!(adam.step, 0);
    }
}
