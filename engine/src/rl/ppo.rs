//! PPO as rsl_rl v2.0.0 implements it (the version the paper modifies, appendix D.2):
//! GAE, clipped surrogate, clipped value loss, KL-adaptive learning rate, global-norm
//! gradient clipping, epochs x minibatches, advantages normalized over the whole batch.
//!
//! Two deliberate differences from v2.0.0, both toward correctness:
//! - on a time-out, the reward is bootstrapped with V of the *final* observation of the
//!   episode; v2.0.0 uses V of the observation before the last step;
//! - minibatch indices are drawn afresh each epoch; v2.0.0 reuses one permutation.

use candle_core::{Result, Tensor};
use rand::seq::SliceRandom;
use rand::Rng;
use serde::{Deserialize, Serialize};

use super::adam::Adam;
use super::mlp::Activation;
use super::policy::{ActorCritic, HeadKind};
use crate::validate::Checks;

/// PPO hyper-parameters; defaults are the paper's table 4 (rsl_rl PPO).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PpoConfig {
    /// Rollout length per environment and iteration.
    pub num_steps_per_env: usize,
    pub num_learning_epochs: usize,
    pub num_mini_batches: usize,
    /// epsilon of the clipped surrogate and of the clipped value loss.
    pub clip_param: f64,
    pub gamma: f64,
    /// GAE lambda.
    pub lam: f64,
    pub value_loss_coef: f64,
    pub use_clipped_value_loss: bool,
    pub learning_rate: f64,
    pub schedule: Schedule,
    /// Target KL of the adaptive schedule.
    pub desired_kl: f64,
    /// Global gradient-norm clip.
    pub max_grad_norm: f64,
    pub actor_hidden: Vec<usize>,
    pub critic_hidden: Vec<usize>,
    pub activation: Activation,
    /// Initial sigma of a Gaussian policy.
    pub init_noise_std: f64,
    /// Normalize observations with running statistics stored in the policy.
    pub empirical_normalization: bool,
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Schedule {
    #[default]
    Adaptive,
    Fixed,
}

impl Default for PpoConfig {
    fn default() -> Self {
        Self {
            num_steps_per_env: 24,
            num_learning_epochs: 5,
            num_mini_batches: 4,
            clip_param: 0.2,
            gamma: 0.99,
            lam: 0.95,
            value_loss_coef: 1.0,
            use_clipped_value_loss: true,
            learning_rate: 5e-4,
            schedule: Schedule::Adaptive,
            desired_kl: 0.01,
            max_grad_norm: 1.0,
            actor_hidden: vec![400, 200, 400],
            critic_hidden: vec![400, 200, 100],
            activation: Activation::Elu,
            init_noise_std: 1.0,
            empirical_normalization: false,
        }
    }
}

impl PpoConfig {
    /// Field-level problems, as (field, reason).
    pub fn problems(&self, num_envs: usize) -> Vec<(String, String)> {
        let mut c = Checks::default();
        c.positive("learning_rate", self.learning_rate);
        c.positive("clip_param", self.clip_param);
        c.positive("desired_kl", self.desired_kl);
        c.positive("max_grad_norm", self.max_grad_norm);
        c.positive("init_noise_std", self.init_noise_std);
        c.non_negative("value_loss_coef", self.value_loss_coef);
        c.unit_interval("gamma", self.gamma);
        c.unit_interval("lam", self.lam);
        c.at_least_one("num_steps_per_env", self.num_steps_per_env);
        c.at_least_one("num_learning_epochs", self.num_learning_epochs);
        c.at_least_one("num_mini_batches", self.num_mini_batches);
        c.require(
            self.num_mini_batches <= self.num_steps_per_env * num_envs,
            "num_mini_batches",
            "must not exceed num_envs * num_steps_per_env",
        );
        c.layers("actor_hidden", &self.actor_hidden);
        c.layers("critic_hidden", &self.critic_hidden);
        c.problems
    }
}

/// Generalized advantage estimation (Schulman et al. 2016), rsl_rl's `compute_returns`.
///
/// Inputs are time-major `[T, N]`: `dones[t]` ends the episode after step t (time-out
/// rewards already carry their bootstrap). Returns (advantages, returns).
pub fn gae(
    rewards: &[f32],
    values: &[f32],
    dones: &[bool],
    last_values: &[f32],
    gamma: f32,
    lam: f32,
) -> (Vec<f32>, Vec<f32>) {
    let n = last_values.len();
    let t_len = rewards.len() / n;
    let mut adv = vec![0.0; rewards.len()];
    let mut ret = vec![0.0; rewards.len()];
    for (env, &last) in last_values.iter().enumerate() {
        let mut running = 0.0;
        for t in (0..t_len).rev() {
            let i = t * n + env;
            let next_value = if t + 1 == t_len { last } else { values[i + n] };
            let not_done = if dones[i] { 0.0 } else { 1.0 };
            // delta_t = r_t + gamma V(s_t+1) - V(s_t)
            let delta = rewards[i] + not_done * gamma * next_value - values[i];
            // A_t = delta_t + gamma lambda A_t+1
            running = delta + not_done * gamma * lam * running;
            adv[i] = running;
            ret[i] = running + values[i];
        }
    }
    (adv, ret)
}

/// (x - mean) / (std + 1e-8) over the whole batch, std with Bessel's correction as torch.
pub fn normalize_advantages(adv: &mut [f32]) {
    let n = adv.len() as f64;
    let mean = adv.iter().map(|&a| a as f64).sum::<f64>() / n;
    let var = adv.iter().map(|&a| (a as f64 - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0);
    let std = var.sqrt();
    for a in adv.iter_mut() {
        *a = ((*a as f64 - mean) / (std + 1e-8)) as f32;
    }
}

/// Clipped surrogate (PPO eq. 7), as a loss: mean(max(-A r, -A clip(r, 1-eps, 1+eps))),
/// r = exp(log pi - log pi_old).
pub fn surrogate_loss(
    log_prob: &Tensor,
    old_log_prob: &Tensor,
    adv: &Tensor,
    clip: f64,
) -> Result<Tensor> {
    let ratio = (log_prob - old_log_prob)?.exp()?;
    let neg_adv = adv.neg()?;
    let surrogate = (&neg_adv * &ratio)?;
    let clipped = (&neg_adv * ratio.clamp(1.0 - clip, 1.0 + clip)?)?;
    surrogate.maximum(&clipped)?.mean_all()
}

/// Value loss; clipped: mean(max((V - R)^2, (V_old + clip(V - V_old, -eps, eps) - R)^2)).
pub fn value_loss(
    value: &Tensor,
    old_value: &Tensor,
    returns: &Tensor,
    clip: Option<f64>,
) -> Result<Tensor> {
    let unclipped = (value - returns)?.sqr()?;
    match clip {
        Some(eps) => {
            let v_clipped = (old_value + (value - old_value)?.clamp(-eps, eps)?)?;
            let clipped = (v_clipped - returns)?.sqr()?;
            unclipped.maximum(&clipped)?.mean_all()
        }
        None => unclipped.mean_all(),
    }
}

/// rsl_rl's adaptive schedule: shrink lr by 1.5 when KL > 2 KL*, grow it when KL < KL*/2.
pub fn adapt_learning_rate(lr: f64, kl: f64, desired_kl: f64) -> f64 {
    if kl > desired_kl * 2.0 {
        (lr / 1.5).max(1e-5)
    } else if kl < desired_kl / 2.0 && kl > 0.0 {
        (lr * 1.5).min(1e-2)
    } else {
        lr
    }
}

/// Mean over rows of KL(N(mu_old, s_old) || N(mu, s)), summed over action dimensions.
pub fn gaussian_kl(mu_old: &[f32], s_old: &[f32], mu: &[f32], s: &[f32]) -> f64 {
    let a = s.len();
    let rows = mu.len() / a;
    let mut total = 0.0f64;
    for r in 0..rows {
        for j in 0..a {
            let (m0, s0, m1, s1) = (
                mu_old[r * a + j] as f64,
                s_old[r * a + j] as f64,
                mu[r * a + j] as f64,
                s[j] as f64,
            );
            total += (s1 / s0 + 1e-5).ln() + (s0 * s0 + (m0 - m1).powi(2)) / (2.0 * s1 * s1) - 0.5;
        }
    }
    total / rows as f64
}

/// Mean over rows of KL(p_old || p), summed over action dimensions.
pub fn categorical_kl(p_old: &[f32], p: &[f32], rows: usize) -> f64 {
    let total: f64 = p_old
        .iter()
        .zip(p)
        .map(|(&a, &b)| {
            let (a, b) = (a as f64, (b as f64).max(1e-12));
            if a > 0.0 {
                a * (a / b).ln()
            } else {
                0.0
            }
        })
        .sum();
    total / rows as f64
}

/// One iteration's collected experience, time-major `[T, N]` rows.
pub struct Rollout {
    /// Observations as the network saw them (normalized).
    pub obs: Vec<f32>,
    /// Raw Gaussian samples, or bin indices.
    pub actions: Vec<f32>,
    pub log_probs: Vec<f32>,
    pub values: Vec<f32>,
    /// Rewards, with gamma V(final obs) added on time-outs.
    pub rewards: Vec<f32>,
    pub dones: Vec<bool>,
    /// Gaussian: the mean; categorical: the smoothed probabilities (for the KL).
    pub dist: Vec<f32>,
    /// Gaussian: sigma per row and dimension.
    pub sigma: Vec<f32>,
}

impl Rollout {
    pub fn with_capacity(rows: usize) -> Self {
        Self {
            obs: Vec::with_capacity(rows),
            actions: Vec::new(),
            log_probs: Vec::new(),
            values: Vec::new(),
            rewards: Vec::new(),
            dones: Vec::new(),
            dist: Vec::new(),
            sigma: Vec::new(),
        }
    }
}

/// Exploration terms of the update.
#[derive(Clone, Copy, Debug)]
pub struct UpdateTerms {
    /// beta of the entropy bonus (0 under GAGE).
    pub entropy_coef: f64,
    /// delta_z,LB for action smoothing, categorical heads under GAGE.
    pub dz_lb: Option<f64>,
    /// alpha of the logit L2 penalty (eq. 6).
    pub logit_l2: f64,
    /// sigma_LB to clamp sigma to after every step (Gaussian heads under GAGE).
    pub sigma_lb: Option<f64>,
}

/// Means over the minibatch steps of one update.
#[derive(Clone, Debug, Default)]
pub struct UpdateStats {
    pub surrogate_loss: f64,
    pub value_loss: f64,
    pub entropy: f64,
    pub logit_loss: f64,
    pub kl: f64,
    pub grad_norm: f64,
    /// Mean of the sigma parameter right after each optimizer step, before any clamp.
    pub sigma_raw: f64,
    /// Share of optimizer steps after which the clamp raised some sigma.
    pub sigma_clamp_fraction: f64,
}

/// Epochs x minibatches of PPO on `rollout`; returns mean losses. `advantages` and
/// `returns` are from [`gae`] (advantages already normalized).
#[allow(clippy::too_many_arguments)]
pub fn update(
    policy: &ActorCritic,
    opt: &mut Adam,
    cfg: &PpoConfig,
    rollout: &Rollout,
    advantages: &[f32],
    returns: &[f32],
    terms: UpdateTerms,
    rng: &mut impl Rng,
) -> Result<UpdateStats> {
    let rows = rollout.log_probs.len();
    let obs_dim = policy.shape.obs_dim;
    let act_dim = policy.shape.action_dim;
    let dist_width = rollout.dist.len() / rows;
    let mb_size = rows / cfg.num_mini_batches;
    let dev = policy.device().clone();
    let mut stats = UpdateStats::default();
    let mut count = 0.0;
    let mut indices: Vec<usize> = (0..rows).collect();
    let gather = |src: &[f32], width: usize, idx: &[usize]| -> Vec<f32> {
        let mut out = Vec::with_capacity(idx.len() * width);
        for &i in idx {
            out.extend_from_slice(&src[i * width..(i + 1) * width]);
        }
        out
    };
    for _ in 0..cfg.num_learning_epochs {
        indices.shuffle(rng);
        for mb in indices.chunks(mb_size).take(cfg.num_mini_batches) {
            let b = mb.len();
            let obs = Tensor::from_vec(gather(&rollout.obs, obs_dim, mb), (b, obs_dim), &dev)?;
            let actions =
                Tensor::from_vec(gather(&rollout.actions, act_dim, mb), (b, act_dim), &dev)?;
            let old_lp = Tensor::from_vec(gather(&rollout.log_probs, 1, mb), b, &dev)?;
            let old_v = Tensor::from_vec(gather(&rollout.values, 1, mb), b, &dev)?;
            let adv = Tensor::from_vec(gather(advantages, 1, mb), b, &dev)?;
            let ret = Tensor::from_vec(gather(returns, 1, mb), b, &dev)?;

            let ev = policy.evaluate(&obs, &actions, terms.dz_lb)?;

            // KL to the rollout policy drives the adaptive learning rate (before the step).
            let old_dist = gather(&rollout.dist, dist_width, mb);
            let kl = match policy.shape.head {
                HeadKind::Gaussian => {
                    let mu = ev.dist.flatten_all()?.to_vec1::<f32>()?;
                    let old_sigma = gather(&rollout.sigma, act_dim, mb);
                    gaussian_kl(&old_dist, &old_sigma, &mu, &policy.sigma()?)
                }
                HeadKind::Categorical { .. } => {
                    categorical_kl(&old_dist, &ev.dist.flatten_all()?.to_vec1::<f32>()?, b)
                }
            };
            if cfg.schedule == Schedule::Adaptive {
                opt.lr = adapt_learning_rate(opt.lr, kl, cfg.desired_kl);
            }

            let surrogate = surrogate_loss(&ev.log_prob, &old_lp, &adv, cfg.clip_param)?;
            let v_loss = value_loss(
                &ev.value,
                &old_v,
                &ret,
                cfg.use_clipped_value_loss.then_some(cfg.clip_param),
            )?;
            let entropy = ev.entropy.mean_all()?;
            // L = L_surr + c_v L_V - beta H (+ alpha E||z||^2, eq. 6)
            let mut loss = ((&surrogate + (&v_loss * cfg.value_loss_coef)?)?
                - (&entropy * terms.entropy_coef)?)?;
            let mut logit_loss = 0.0;
            if let (Some(z), true) = (&ev.logits, terms.logit_l2 > 0.0) {
                let l = (z
                    .sqr()?
                    .sum(candle_core::D::Minus1)?
                    .sum(candle_core::D::Minus1)?
                    .mean_all()?
                    * terms.logit_l2)?;
                logit_loss = l.to_scalar::<f32>()? as f64;
                loss = (loss + l)?;
            }
            let grads = loss.backward()?;
            let norm = opt.step_clipped(&grads, Some(cfg.max_grad_norm))?;
            let raw = policy.sigma()?;
            stats.sigma_raw += raw.iter().map(|&s| s as f64).sum::<f64>() / raw.len().max(1) as f64;
            // GAGE keeps sigma >= sigma_LB after every step; a tiny floor keeps the
            // baselines' sigma positive (rsl_rl would fail on a negative sigma).
            let floor = terms.sigma_lb.unwrap_or(0.0).max(1e-6) as f32;
            if raw.iter().any(|&s| s < floor) {
                stats.sigma_clamp_fraction += 1.0;
            }
            policy.clamp_sigma(floor)?;

            stats.surrogate_loss += surrogate.to_scalar::<f32>()? as f64;
            stats.value_loss += v_loss.to_scalar::<f32>()? as f64;
            stats.entropy += entropy.to_scalar::<f32>()? as f64;
            stats.logit_loss += logit_loss;
            stats.kl += kl;
            stats.grad_norm += norm;
            count += 1.0;
        }
    }
    stats.surrogate_loss /= count;
    stats.value_loss /= count;
    stats.entropy /= count;
    stats.logit_loss /= count;
    stats.kl /= count;
    stats.grad_norm /= count;
    stats.sigma_raw /= count;
    stats.sigma_clamp_fraction /= count;
    Ok(stats)
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    #[test]
    fn gae_matches_a_hand_computed_two_env_batch() {
        // T = 3, N = 2, gamma = 0.5, lambda = 0.5. Env 0 ends after t = 1.
        let rewards = [1.0, 0.0, 2.0, 1.0, 3.0, 1.0];
        let values = [0.5, 1.0, 1.0, 2.0, 2.0, 1.0];
        let dones = [false, false, true, false, false, false];
        let last = [4.0, 2.0];
        let (adv, ret) = gae(&rewards, &values, &dones, &last, 0.5, 0.5);
        // env 0: t2: d = 3 + .5*4 - 2 = 3, A = 3
        //        t1: done, d = 2 - 1 = 1, A = 1
        //        t0: d = 1 + .5*1 - .5 = 1, A = 1 + .25*1 = 1.25
        // env 1: t2: d = 1 + .5*2 - 1 = 1, A = 1
        //        t1: d = 1 + .5*1 - 2 = -0.5, A = -0.5 + .25 = -0.25
        //        t0: d = 0 + .5*2 - 1 = 0, A = 0 - 0.0625 = -0.0625
        let expected_adv = [1.25, -0.0625, 1.0, -0.25, 3.0, 1.0];
        for (a, e) in adv.iter().zip(expected_adv) {
            assert!((a - e).abs() < 1e-6, "{adv:?}");
        }
        for i in 0..6 {
            assert!((ret[i] - (adv[i] + values[i])).abs() < 1e-6);
        }
    }

    #[test]
    fn surrogate_loss_matches_hand_computation() {
        let dev = Device::Cpu;
        let t = |v: &[f32]| Tensor::from_slice(v, v.len(), &dev).unwrap();
        // ratios e^0.5 = 1.6487 (clipped to 1.2), e^-0.5 = 0.6065 (clipped to 0.8), 1.
        let lp = t(&[0.5, -0.5, 0.0]);
        let old = t(&[0.0, 0.0, 0.0]);
        let adv = t(&[1.0, 1.0, -2.0]);
        let loss = surrogate_loss(&lp, &old, &adv, 0.2)
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        // -min(A r, A clip r): A=1,r=1.6487 -> -1.2; A=1,r=0.6065 -> -0.6065; A=-2,r=1 -> 2.
        let expected = (-1.2 - 0.606_530_7 + 2.0) / 3.0;
        assert!((loss - expected).abs() < 1e-5, "{loss} vs {expected}");
    }

    #[test]
    fn value_loss_clips_like_rsl_rl() {
        let dev = Device::Cpu;
        let t = |v: &[f32]| Tensor::from_slice(v, v.len(), &dev).unwrap();
        let value = t(&[1.0, 0.0]);
        let old = t(&[0.0, 0.0]);
        let ret = t(&[0.0, 1.0]);
        // Row 0: (1-0)^2 = 1 vs clipped (0.2 - 0)^2 = 0.04 -> 1.
        // Row 1: (0-1)^2 = 1 vs clipped (0 - 1)^2 = 1 -> 1.
        let clipped = value_loss(&value, &old, &ret, Some(0.2))
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        assert!((clipped - 1.0).abs() < 1e-6);
        let value = t(&[0.5, 0.0]);
        let ret = t(&[1.0, 0.0]);
        // Row 0: (0.5-1)^2 = 0.25 vs clipped (0.2-1)^2 = 0.64 -> 0.64 (pessimistic).
        let clipped = value_loss(&value, &old, &ret, Some(0.2))
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        assert!((clipped - 0.32).abs() < 1e-6, "{clipped}");
        let plain = value_loss(&value, &old, &ret, None)
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        assert!((plain - 0.125).abs() < 1e-6);
    }

    #[test]
    fn adaptive_schedule_moves_by_one_and_a_half() {
        assert!((adapt_learning_rate(1e-3, 0.05, 0.01) - 1e-3 / 1.5).abs() < 1e-12);
        assert!((adapt_learning_rate(1e-3, 0.001, 0.01) - 1.5e-3).abs() < 1e-12);
        assert_eq!(adapt_learning_rate(1e-3, 0.01, 0.01), 1e-3);
        assert_eq!(adapt_learning_rate(1e-5, 1.0, 0.01), 1e-5);
    }

    #[test]
    fn gaussian_kl_is_zero_for_equal_and_known_for_shifted() {
        assert!(gaussian_kl(&[0.0], &[1.0], &[0.0], &[1.0]).abs() < 1e-4);
        // KL(N(0,1) || N(1,1)) = 0.5
        assert!((gaussian_kl(&[0.0], &[1.0], &[1.0], &[1.0]) - 0.5).abs() < 1e-4);
    }
}
