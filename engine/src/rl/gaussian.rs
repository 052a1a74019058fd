//! PPO's continuous actions: a diagonal Gaussian N(mu(s), diag(sigma^2)) whose sigma is
//! one parameter per action dimension, the same in every state (rsl_rl's `ActorCritic`).
//! Sampling, log-probability, entropy, and their gradients written out by hand.

use rand::Rng;
use rand_distr::{Distribution, StandardNormal};

/// ln(2 pi) / 2
pub const HALF_LN_2PI: f32 = 0.918_938_5;

/// log pi(a|s) per row: sum_j -((a_j - mu_j) / sigma_j)^2 / 2 - ln sigma_j - ln(2 pi) / 2.
pub fn log_prob(mean: &[f32], sigma: &[f32], actions: &[f32], out: &mut [f32]) {
    let a = sigma.len();
    let log_sigma_sum: f32 = sigma.iter().map(|s| s.ln()).sum();
    for ((lp, mu), act) in out.iter_mut().zip(mean.chunks(a)).zip(actions.chunks(a)) {
        let sq: f32 = (0..a)
            .map(|j| {
                let z = (act[j] - mu[j]) / sigma[j];
                z * z
            })
            .sum();
        *lp = -0.5 * sq - log_sigma_sum - a as f32 * HALF_LN_2PI;
    }
}

/// H = sum_j ln sigma_j + (1 + ln 2 pi) / 2, the same in every state.
pub fn entropy(sigma: &[f32]) -> f32 {
    sigma.iter().map(|s| s.ln() + 0.5 + HALF_LN_2PI).sum()
}

/// The backward pass of a loss that depends on each row's log pi(a_b|s_b), with
/// `dlog_prob[b]` = dL/d(log pi_b), and on each row's entropy H_b with dL/dH_b =
/// `dentropy` for every row. Writes dL/dmu into `dmean` (rows) and dL/dsigma into
/// `dsigma`:
/// - d log pi / d mu_j = (a_j - mu_j) / sigma_j^2
/// - d log pi / d sigma_j = ((a_j - mu_j)^2 / sigma_j^2 - 1) / sigma_j
/// - d H / d sigma_j = 1 / sigma_j
pub fn backward(
    mean: &[f32],
    sigma: &[f32],
    actions: &[f32],
    dlog_prob: &[f32],
    dentropy: f32,
    dmean: &mut [f32],
    dsigma: &mut [f32],
) {
    let a = sigma.len();
    let mut sums = vec![0.0f64; a];
    for (((dmu, mu), act), &g) in dmean
        .chunks_mut(a)
        .zip(mean.chunks(a))
        .zip(actions.chunks(a))
        .zip(dlog_prob)
    {
        for j in 0..a {
            let diff = act[j] - mu[j];
            let inv_var = 1.0 / (sigma[j] * sigma[j]);
            dmu[j] = g * diff * inv_var;
            sums[j] += (g * (diff * diff * inv_var - 1.0) / sigma[j]) as f64;
        }
    }
    let rows = dlog_prob.len() as f32;
    for ((ds, s), sum) in dsigma.iter_mut().zip(sigma).zip(sums) {
        *ds = sum as f32 + rows * dentropy / s;
    }
}

/// Draws a ~ N(mu, sigma) per row; writes the actions and their log-probabilities.
pub fn sample(
    mean: &[f32],
    sigma: &[f32],
    rng: &mut impl Rng,
    actions: &mut [f32],
    log_probs: &mut [f32],
) {
    let a = sigma.len();
    let log_sigma_sum: f32 = sigma.iter().map(|s| s.ln()).sum();
    for (row, (act, lp)) in actions.chunks_mut(a).zip(log_probs.iter_mut()).enumerate() {
        let mut sq = 0.0;
        for j in 0..a {
            let eps: f32 = StandardNormal.sample(rng);
            act[j] = mean[row * a + j] + sigma[j] * eps;
            sq += eps * eps;
        }
        *lp = -0.5 * sq - log_sigma_sum - a as f32 * HALF_LN_2PI;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{assert_close, central_difference, random};
    use candle_core::{Device, Tensor, Var, D};
    use rand::SeedableRng;
    use rand_pcg::Pcg64;

    /// L = sum_b w_b log pi_b + c mean_b H_b, the shape of PPO's use of the head.
    fn loss(mean: &[f32], sigma: &[f32], actions: &[f32], w: &[f32], c: f32) -> f64 {
        let mut lp = vec![0.0; w.len()];
        log_prob(mean, sigma, actions, &mut lp);
        lp.iter().zip(w).map(|(l, w)| (l * w) as f64).sum::<f64>() + (c * entropy(sigma)) as f64
    }

    #[test]
    fn gradients_match_candle_autograd_and_finite_differences() -> candle_core::Result<()> {
        let mut rng = Pcg64::seed_from_u64(11);
        let (rows, a) = (37, 3);
        let mean = random(&mut rng, rows * a, 2.0);
        let sigma: Vec<f32> = random(&mut rng, a, 1.0)
            .iter()
            .map(|x| 0.3 + x.abs())
            .collect();
        let actions = random(&mut rng, rows * a, 3.0);
        let w = random(&mut rng, rows, 1.0);
        let c = -0.7;
        let mut dmean = vec![0.0; rows * a];
        let mut dsigma = vec![0.0; a];
        backward(
            &mean,
            &sigma,
            &actions,
            &w,
            c / rows as f32,
            &mut dmean,
            &mut dsigma,
        );

        // candle, as the candle PPO computed the head
        let dev = Device::Cpu;
        let mu = Var::from_slice(&mean, (rows, a), &dev)?;
        let std = Var::from_slice(&sigma, a, &dev)?;
        let act = Tensor::from_slice(&actions, (rows, a), &dev)?;
        let log_std = std.log()?;
        let z = act.sub(&mu)?.broadcast_div(&std)?;
        let lp =
            ((z.sqr()? * -0.5)?.broadcast_sub(&log_std)? - HALF_LN_2PI as f64)?.sum(D::Minus1)?;
        let h = (log_std + (0.5 + HALF_LN_2PI as f64))?.sum_all()?;
        let l = ((lp * Tensor::from_slice(&w, rows, &dev)?)?.sum_all()? + (h * c as f64)?)?;
        let grads = l.backward()?;
        let want_mu = grads
            .get(&mu)
            .expect("mu")
            .flatten_all()?
            .to_vec1::<f32>()?;
        let want_sigma = grads.get(&std).expect("sigma").to_vec1::<f32>()?;
        assert_close("dL/dmu vs candle", &dmean, &want_mu, 1e-5);
        assert_close("dL/dsigma vs candle", &dsigma, &want_sigma, 1e-5);

        for i in [0, 5, rows * a - 1] {
            let fd = central_difference(|m| loss(m, &sigma, &actions, &w, c), &mean, i, 1e-2);
            assert!(
                (dmean[i] as f64 - fd).abs() < 2e-3 * fd.abs().max(1.0),
                "mu[{i}]"
            );
        }
        for (j, &got) in dsigma.iter().enumerate() {
            let fd = central_difference(|s| loss(&mean, s, &actions, &w, c), &sigma, j, 1e-3);
            assert!(
                (got as f64 - fd).abs() < 2e-3 * fd.abs().max(1.0),
                "sigma[{j}]"
            );
        }
        Ok(())
    }

    #[test]
    fn sampled_log_probabilities_match_the_density() {
        let mut rng = Pcg64::seed_from_u64(2);
        let (mean, sigma) = (vec![0.5f32, -1.0, 0.5, -1.0], vec![0.3f32, 2.0]);
        let (mut act, mut lp) = (vec![0.0; 4], vec![0.0; 2]);
        sample(&mean, &sigma, &mut rng, &mut act, &mut lp);
        let mut want = vec![0.0; 2];
        log_prob(&mean, &sigma, &act, &mut want);
        assert_close("log pi", &lp, &want, 1e-5);
    }
}
