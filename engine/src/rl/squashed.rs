//! SAC's actions: a tanh-squashed Gaussian, a = tanh(u), u = mu + sigma eps, with the
//! actor's output holding mu and log sigma per action dimension. Log sigma is clamped to
//! [LOG_STD_MIN, LOG_STD_MAX]; under GAGE sigma = max(sigma_LB, exp(log sigma))
//! (algorithm 1, lines 6, 11, 16). Sampling by reparameterization, the log-probability
//! with the tanh correction, and the gradient of both, written out by hand.

use rand::Rng;
use rand_distr::{Distribution, StandardNormal};

/// ln(2 pi) / 2
const HALF_LN_2PI: f32 = 0.918_938_5;
/// Bounds of the log-sigma head, as in SB3 and most SAC implementations.
pub const LOG_STD_MIN: f32 = -20.0;
pub const LOG_STD_MAX: f32 = 2.0;

/// sigma from the head's raw log sigma: max(sigma_LB, exp(clamp(l))); `sigma_lb` <= 0
/// means no floor.
pub fn sigma(raw_log_std: f32, sigma_lb: f32) -> f32 {
    let s = raw_log_std.clamp(LOG_STD_MIN, LOG_STD_MAX).exp();
    if sigma_lb > 0.0 {
        s.max(sigma_lb)
    } else {
        s
    }
}

/// A batch of reparameterized samples and what their backward pass needs.
#[derive(Clone, Debug, Default)]
pub struct Sample {
    pub action_dim: usize,
    pub sigma_lb: f32,
    /// mu, sigma, eps, u = mu + sigma eps, a = tanh(u): `[rows, action_dim]` each.
    pub mean: Vec<f32>,
    pub sigma: Vec<f32>,
    pub eps: Vec<f32>,
    pub u: Vec<f32>,
    pub action: Vec<f32>,
    /// The head's log sigma before the clamp.
    pub raw_log_std: Vec<f32>,
    /// log pi(a|s) with the tanh correction, per row.
    pub log_prob: Vec<f32>,
}

impl Sample {
    /// Draws a = tanh(mu + sigma eps), eps ~ N(0, I), for each row of the actor's output
    /// (`[rows, 2 action_dim]`: mu, then log sigma).
    pub fn draw(output: &[f32], action_dim: usize, sigma_lb: f64, rng: &mut impl Rng) -> Self {
        let a = action_dim;
        let rows = output.len() / (2 * a);
        let mut s = Self {
            action_dim: a,
            sigma_lb: sigma_lb as f32,
            ..Self::default()
        };
        for row in output.chunks(2 * a) {
            let (mu, raw) = row.split_at(a);
            s.mean.extend_from_slice(mu);
            s.raw_log_std.extend_from_slice(raw);
            s.sigma.extend(raw.iter().map(|&l| sigma(l, s.sigma_lb)));
        }
        s.eps = (0..rows * a).map(|_| StandardNormal.sample(rng)).collect();
        s.u = (0..rows * a)
            .map(|i| s.mean[i] + s.sigma[i] * s.eps[i])
            .collect();
        s.action = s.u.iter().map(|u| u.tanh()).collect();
        s.log_prob = (0..rows)
            .map(|r| {
                (r * a..(r + 1) * a)
                    .map(|i| log_prob_term(s.u[i], s.eps[i], s.sigma[i]))
                    .sum()
            })
            .collect();
        s
    }

    /// The backward pass of a loss of the rows' log pi and actions, given dL/d(log pi_b)
    /// per row and dL/da: dL/d(actor output) into `output_grad` (`[rows, 2 action_dim]`).
    /// With u = mu + sigma eps (eps fixed) and log pi = sum_j [-eps_j^2 / 2 - ln sigma_j
    /// - ln(2 pi) / 2 - ln(1 - tanh(u_j)^2)]:
    /// - d log pi / d u_j = 2 tanh(u_j), the tanh correction's derivative
    /// - d a_j / d u_j = 1 - tanh(u_j)^2
    /// - dL/dmu_j = dL/du_j, dL/dsigma_j = dL/du_j eps_j - dL/d(log pi) / sigma_j
    /// - dL/d(log sigma) = dL/dsigma sigma where neither the floor (the max) nor the clamp
    ///   holds sigma, 0 where one does.
    pub fn backward(&self, dlog_prob: &[f32], daction: &[f32], output_grad: &mut [f32]) {
        let a = self.action_dim;
        for (r, (row, &dlp)) in output_grad.chunks_mut(2 * a).zip(dlog_prob).enumerate() {
            let (dmu, draw) = row.split_at_mut(a);
            for j in 0..a {
                let i = r * a + j;
                let t = self.action[i];
                let du = dlp * 2.0 * t + daction[i] * (1.0 - t * t);
                dmu[j] = du;
                let dsigma = du * self.eps[i] - dlp / self.sigma[i];
                let raw = self.raw_log_std[i];
                let unfloored = raw.clamp(LOG_STD_MIN, LOG_STD_MAX).exp();
                let free = (LOG_STD_MIN..=LOG_STD_MAX).contains(&raw)
                    && (self.sigma_lb <= 0.0 || unfloored > self.sigma_lb);
                draw[j] = if free { dsigma * unfloored } else { 0.0 };
            }
        }
    }
}

/// One dimension of log pi(a|s) for a = tanh(u), u = mu + sigma eps:
/// log N(u; mu, sigma) - log(1 - tanh(u)^2), the correction written as
/// 2 (ln 2 - u - softplus(-2u)) for numerical stability.
fn log_prob_term(u: f32, eps: f32, sigma: f32) -> f32 {
    let gauss = -0.5 * eps * eps - sigma.ln() - HALF_LN_2PI;
    let x = -2.0 * u;
    // softplus(x) = max(x, 0) + ln(1 + e^-|x|)
    let softplus = x.max(0.0) + (-x.abs()).exp().ln_1p();
    gauss - 2.0 * (std::f32::consts::LN_2 - u - softplus)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{assert_close, central_difference, random};
    use candle_core::{Device, Tensor, Var, D};
    use rand::SeedableRng;
    use rand_pcg::Pcg64;

    /// The tanh correction against a numerical density: p_a(a) = p_u(u) / |d tanh(u)/du|,
    /// with the derivative taken by central differences.
    #[test]
    fn log_prob_matches_a_numerical_reference() {
        for (mu, sigma, eps) in [
            (0.3f64, 0.5f64, 1.2f64),
            (-2.0, 1.5, -0.7),
            (4.0, 0.2, 2.5),
            (0.0, 1.0, 0.0),
        ] {
            let u = mu + sigma * eps;
            let h = 1e-5;
            let dtanh = ((u + h).tanh() - (u - h).tanh()) / (2.0 * h);
            let log_pu = -0.5 * eps * eps - sigma.ln() - HALF_LN_2PI as f64;
            let reference = log_pu - dtanh.ln();
            let got = log_prob_term(u as f32, eps as f32, sigma as f32) as f64;
            assert!(
                (got - reference).abs() < 1e-3 * reference.abs().max(1.0),
                "u {u}: {got} vs {reference}"
            );
        }
    }

    /// L = sum_b w_b log pi_b + sum_(b,j) c_bj a_bj for the same noise.
    fn loss(output: &[f32], a: usize, lb: f64, eps: &[f32], w: &[f32], c: &[f32]) -> f64 {
        let mut s = Sample::draw(output, a, lb, &mut Pcg64::seed_from_u64(0));
        s.eps = eps.to_vec();
        // Recompute from the fixed noise.
        for (i, &e) in eps.iter().enumerate() {
            s.u[i] = s.mean[i] + s.sigma[i] * e;
            s.action[i] = s.u[i].tanh();
        }
        let lp: f64 = (0..w.len())
            .map(|r| {
                let l: f32 = (r * a..(r + 1) * a)
                    .map(|i| log_prob_term(s.u[i], eps[i], s.sigma[i]))
                    .sum();
                (w[r] * l) as f64
            })
            .sum();
        lp + s
            .action
            .iter()
            .zip(c)
            .map(|(x, c)| (x * c) as f64)
            .sum::<f64>()
    }

    /// The same distribution written in candle's autograd (actor_dist, sample,
    /// squashed_log_prob), the reference the hand-written gradients are checked against.
    fn candle_grad(
        output: &[f32],
        (rows, a): (usize, usize),
        lb: f64,
        eps: &[f32],
        w: &[f32],
        c: &[f32],
    ) -> candle_core::Result<Vec<f32>> {
        let dev = Device::Cpu;
        let out = Var::from_slice(output, (rows, 2 * a), &dev)?;
        let mean = out.narrow(D::Minus1, 0, a)?;
        let log_std = out
            .narrow(D::Minus1, a, a)?
            .clamp(LOG_STD_MIN as f64, LOG_STD_MAX as f64)?;
        let mut sigma = log_std.exp()?;
        if lb > 0.0 {
            sigma = sigma.maximum(lb)?;
        }
        let eps = Tensor::from_slice(eps, (rows, a), &dev)?;
        let u = (&mean + (&sigma * &eps)?)?;
        let gauss = ((eps.sqr()? * -0.5)? - sigma.log()?)? - HALF_LN_2PI as f64;
        let m2u = (&u * -2.0)?;
        let softplus = (m2u.relu()? + ((m2u.abs()?.neg()?.exp()? + 1.0)?.log()?))?;
        let log_det = (((u.neg()? + std::f64::consts::LN_2)? - softplus)? * 2.0)?;
        let lp = (gauss? - log_det)?.sum(D::Minus1)?;
        let l = ((lp * Tensor::from_slice(w, rows, &dev)?)?.sum_all()?
            + (u.tanh()? * Tensor::from_slice(c, (rows, a), &dev)?)?.sum_all()?)?;
        l.backward()?
            .get(&out)
            .expect("grad")
            .flatten_all()?
            .to_vec1()
    }

    #[test]
    fn gradients_match_candle_autograd_and_finite_differences() -> candle_core::Result<()> {
        let mut rng = Pcg64::seed_from_u64(21);
        let (rows, a) = (29, 2);
        for lb in [0.0, 0.6] {
            let mut output = random(&mut rng, rows * 2 * a, 1.5);
            // Some log sigmas beyond the clamp, where no gradient flows.
            output[a] = 2.5;
            output[3 * a + 1] = -21.0;
            let w = random(&mut rng, rows, 1.0);
            let c = random(&mut rng, rows * a, 1.0);
            let mut s = Sample::draw(&output, a, lb, &mut rng);
            let eps = s.eps.clone();
            let mut grad = vec![0.0; output.len()];
            s.backward(&w, &c, &mut grad);
            let want = candle_grad(&output, (rows, a), lb, &eps, &w, &c)?;
            assert_close(
                &format!("floor {lb}: dL/d(output) vs candle"),
                &grad,
                &want,
                1e-5,
            );
            s.sigma_lb = lb as f32;
            for i in 0..output.len() {
                // Skip finite differences across the floor's or the clamp's kink.
                let near_kink = i % (2 * a) >= a && {
                    let raw = output[i];
                    let sig = raw.clamp(LOG_STD_MIN, LOG_STD_MAX).exp();
                    (sig - lb as f32).abs() < 3e-2 || (raw - LOG_STD_MAX).abs() < 3e-2
                };
                if near_kink {
                    continue;
                }
                let fd = central_difference(|o| loss(o, a, lb, &eps, &w, &c), &output, i, 1e-2);
                assert!(
                    (grad[i] as f64 - fd).abs() < 2e-3 * fd.abs().max(0.1),
                    "floor {lb}, output[{i}]: {} vs {fd}",
                    grad[i]
                );
            }
        }
        Ok(())
    }
}
