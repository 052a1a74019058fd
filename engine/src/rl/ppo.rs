//! PPO as rsl_rl v2.0.0 implements it (the version the paper modifies, appendix D.2):
//! GAE, clipped surrogate, clipped value loss, KL-adaptive learning rate, global-norm
//! gradient clipping, epochs x minibatches, advantages normalized over the whole batch.
//!
//! Two deliberate differences from v2.0.0, both toward correctness:
//! - on a time-out, the reward is bootstrapped with V of the *final* observation of the
//!   episode; v2.0.0 uses V of the observation before the last step;
//! - minibatch indices are drawn afresh each epoch; v2.0.0 reuses one permutation.

use rand::seq::SliceRandom;
use rand::Rng;
use serde::{Deserialize, Serialize};

use super::policy::{ActorCritic, HeadKind};
use super::{categorical, gaussian};
use crate::nn::{Activation, Adam, NnError};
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

/// Clipped surrogate (PPO eq. 7), as a loss: L = mean_b max(-A_b r_b, -A_b clip(r_b, 1 - eps,
/// 1 + eps)), r_b = exp(log pi_b - log pi_old,b). Writes dL/d(log pi_b) into `dlog_prob`:
/// -A_b r_b / B where the unclipped term is the larger or r_b is inside the clip range
/// (there both terms are A_b r_b), 0 where the clipped constant wins.
pub fn surrogate_loss(
    log_prob: &[f32],
    old_log_prob: &[f32],
    adv: &[f32],
    clip: f64,
    dlog_prob: &mut [f32],
) -> f64 {
    let n = log_prob.len() as f32;
    let (lo, hi) = (1.0 - clip as f32, 1.0 + clip as f32);
    let mut total = 0.0f64;
    for (((d, &lp), &old), &a) in dlog_prob
        .iter_mut()
        .zip(log_prob)
        .zip(old_log_prob)
        .zip(adv)
    {
        let r = (lp - old).exp();
        let (unclipped, clipped) = (-a * r, -a * r.clamp(lo, hi));
        total += unclipped.max(clipped) as f64;
        let active = (lo..=hi).contains(&r) || unclipped > clipped;
        *d = if active { -a * r / n } else { 0.0 };
    }
    total / n as f64
}

/// Value loss, clipped as rsl_rl's: L = mean_b max((V_b - R_b)^2, (V_old,b + clip(V_b -
/// V_old,b, -eps, eps) - R_b)^2); unclipped: mean_b (V_b - R_b)^2. Writes dL/dV_b into
/// `dvalue`: 2 (V_b - R_b) / B where the unclipped term counts (the clipped one is a
/// constant outside the clip range and equals it inside), else 0.
pub fn value_loss(
    value: &[f32],
    old_value: &[f32],
    returns: &[f32],
    clip: Option<f64>,
    dvalue: &mut [f32],
) -> f64 {
    let n = value.len() as f32;
    let mut total = 0.0f64;
    for (((d, &v), &old), &ret) in dvalue.iter_mut().zip(value).zip(old_value).zip(returns) {
        let unclipped = (v - ret) * (v - ret);
        let counts = match clip {
            Some(eps) => {
                let eps = eps as f32;
                let clipped = old + (v - old).clamp(-eps, eps) - ret;
                total += unclipped.max(clipped * clipped) as f64;
                (v - old).abs() <= eps || unclipped > clipped * clipped
            }
            None => {
                total += unclipped as f64;
                true
            }
        };
        *d = if counts { 2.0 * (v - ret) / n } else { 0.0 };
    }
    total / n as f64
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

/// One minibatch's rows and everything its step computes, allocated once per update.
struct Minibatch {
    obs: Vec<f32>,
    actions: Vec<f32>,
    old_log_prob: Vec<f32>,
    old_value: Vec<f32>,
    advantages: Vec<f32>,
    returns: Vec<f32>,
    old_dist: Vec<f32>,
    old_sigma: Vec<f32>,
    /// The actor's output: Gaussian mean or logits.
    output: Vec<f32>,
    value: Vec<f32>,
    /// Categorical: every dimension's smoothed log-probabilities.
    log_p: Vec<f32>,
    probs: Vec<f32>,
    log_prob: Vec<f32>,
    entropy: Vec<f32>,
    dlog_prob: Vec<f32>,
    dvalue: Vec<f32>,
    doutput: Vec<f32>,
    dsigma: Vec<f32>,
}

impl Minibatch {
    fn new(rows: usize, policy: &ActorCritic) -> Self {
        let s = &policy.shape;
        let out = policy.output_width();
        Self {
            obs: Vec::with_capacity(rows * s.obs_dim),
            actions: Vec::with_capacity(rows * s.action_dim),
            old_log_prob: Vec::with_capacity(rows),
            old_value: Vec::with_capacity(rows),
            advantages: Vec::with_capacity(rows),
            returns: Vec::with_capacity(rows),
            old_dist: Vec::with_capacity(rows * out),
            old_sigma: Vec::with_capacity(rows * s.action_dim),
            output: vec![0.0; rows * out],
            value: vec![0.0; rows],
            log_p: vec![0.0; rows * out],
            probs: vec![0.0; rows * out],
            log_prob: vec![0.0; rows],
            entropy: vec![0.0; rows],
            dlog_prob: vec![0.0; rows],
            dvalue: vec![0.0; rows],
            doutput: vec![0.0; rows * out],
            dsigma: vec![0.0; policy.sigma().len()],
        }
    }

    /// Copies rows `idx` of the rollout in.
    fn gather(&mut self, r: &Rollout, advantages: &[f32], returns: &[f32], idx: &[usize]) {
        let rows = r.log_probs.len();
        let copy = |dst: &mut Vec<f32>, src: &[f32]| {
            let width = src.len() / rows;
            dst.clear();
            for &i in idx {
                dst.extend_from_slice(&src[i * width..(i + 1) * width]);
            }
        };
        copy(&mut self.obs, &r.obs);
        copy(&mut self.actions, &r.actions);
        copy(&mut self.old_log_prob, &r.log_probs);
        copy(&mut self.old_value, &r.values);
        copy(&mut self.advantages, advantages);
        copy(&mut self.returns, returns);
        copy(&mut self.old_dist, &r.dist);
        if !r.sigma.is_empty() {
            copy(&mut self.old_sigma, &r.sigma);
        }
    }
}

/// Epochs x minibatches of PPO on `rollout`; returns mean losses. `advantages` and
/// `returns` are from [`gae`] (advantages already normalized).
#[allow(clippy::too_many_arguments)]
pub fn update(
    policy: &mut ActorCritic,
    opt: &mut Adam,
    cfg: &PpoConfig,
    rollout: &Rollout,
    advantages: &[f32],
    returns: &[f32],
    terms: UpdateTerms,
    rng: &mut impl Rng,
) -> Result<UpdateStats, NnError> {
    let rows = rollout.log_probs.len();
    let mb_size = rows / cfg.num_mini_batches;
    let mut mb = Minibatch::new(mb_size, policy);
    let mut grads = vec![0.0; policy.params.len()];
    let mut stats = UpdateStats::default();
    let mut count = 0.0;
    let mut indices: Vec<usize> = (0..rows).collect();
    for _ in 0..cfg.num_learning_epochs {
        indices.shuffle(rng);
        for idx in indices.chunks(mb_size).take(cfg.num_mini_batches) {
            mb.gather(rollout, advantages, returns, idx);
            let s = step(policy, opt, cfg, &terms, &mut mb, &mut grads)?;
            stats.surrogate_loss += s.surrogate_loss;
            stats.value_loss += s.value_loss;
            stats.entropy += s.entropy;
            stats.logit_loss += s.logit_loss;
            stats.kl += s.kl;
            stats.grad_norm += s.grad_norm;
            stats.sigma_raw += s.sigma_raw;
            stats.sigma_clamp_fraction += s.sigma_clamp_fraction;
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

/// One optimizer step on one minibatch:
/// L = L_surr + c_v L_V - beta mean H (+ alpha mean_b sum z^2, eq. 6),
/// its gradient by hand from the heads back through the networks, Adam after clipping,
/// then sigma's floor.
fn step(
    policy: &mut ActorCritic,
    opt: &mut Adam,
    cfg: &PpoConfig,
    terms: &UpdateTerms,
    mb: &mut Minibatch,
    grads: &mut [f32],
) -> Result<UpdateStats, NnError> {
    let b = mb.value.len();
    policy.forward(&mb.obs, &mut mb.output, &mut mb.value)?;
    // dL/dH_b of -beta mean_b H_b
    let dentropy = -(terms.entropy_coef as f32) / b as f32;
    let (entropy, kl) = match policy.shape.head {
        HeadKind::Gaussian => {
            let sigma = policy.sigma();
            gaussian::log_prob(&mb.output, sigma, &mb.actions, &mut mb.log_prob);
            let kl = gaussian_kl(&mb.old_dist, &mb.old_sigma, &mb.output, sigma);
            (gaussian::entropy(sigma) as f64, kl)
        }
        HeadKind::Categorical { bins } => {
            categorical::evaluate(
                &mb.output,
                bins,
                terms.dz_lb,
                &mb.actions,
                &mut mb.log_p,
                &mut mb.log_prob,
                &mut mb.entropy,
            );
            for (p, l) in mb.probs.iter_mut().zip(&mb.log_p) {
                *p = l.exp();
            }
            let entropy = mb.entropy.iter().map(|&h| h as f64).sum::<f64>() / b as f64;
            (entropy, categorical_kl(&mb.old_dist, &mb.probs, b))
        }
    };
    // KL to the rollout policy drives the adaptive learning rate (before the step).
    if cfg.schedule == Schedule::Adaptive {
        opt.lr = adapt_learning_rate(opt.lr, kl, cfg.desired_kl);
    }
    let surrogate = surrogate_loss(
        &mb.log_prob,
        &mb.old_log_prob,
        &mb.advantages,
        cfg.clip_param,
        &mut mb.dlog_prob,
    );
    let v_loss = value_loss(
        &mb.value,
        &mb.old_value,
        &mb.returns,
        cfg.use_clipped_value_loss.then_some(cfg.clip_param),
        &mut mb.dvalue,
    );
    for d in &mut mb.dvalue {
        *d *= cfg.value_loss_coef as f32;
    }
    let mut logit_loss = 0.0;
    match policy.shape.head {
        HeadKind::Gaussian => gaussian::backward(
            &mb.output,
            policy.sigma(),
            &mb.actions,
            &mb.dlog_prob,
            dentropy,
            &mut mb.doutput,
            &mut mb.dsigma,
        ),
        HeadKind::Categorical { bins } => {
            categorical::backward(
                &mb.output,
                bins,
                terms.dz_lb,
                &mb.actions,
                &mb.log_p,
                &mb.dlog_prob,
                dentropy,
                &mut mb.doutput,
            );
            if terms.logit_l2 > 0.0 {
                // alpha mean_b sum_(d,k) z^2 (eq. 6), gradient 2 alpha z / B
                let alpha = terms.logit_l2 as f32;
                let sq: f64 = mb.output.iter().map(|&z| (z * z) as f64).sum();
                logit_loss = terms.logit_l2 * sq / b as f64;
                for (d, &z) in mb.doutput.iter_mut().zip(&mb.output) {
                    *d += 2.0 * alpha * z / b as f32;
                }
            }
        }
    }
    policy.backward(&mb.doutput, &mb.dvalue, &mb.dsigma, grads)?;
    let grad_norm = opt.step_clipped(&mut policy.params, grads, Some(cfg.max_grad_norm))?;
    let raw = policy.sigma();
    let sigma_raw = raw.iter().map(|&s| s as f64).sum::<f64>() / raw.len().max(1) as f64;
    // GAGE keeps sigma >= sigma_LB after every step; a tiny floor keeps the baselines'
    // sigma positive (rsl_rl would fail on a negative sigma).
    let floor = terms.sigma_lb.unwrap_or(0.0).max(1e-6) as f32;
    let clamped = raw.iter().any(|&s| s < floor);
    policy.clamp_sigma(floor);
    Ok(UpdateStats {
        surrogate_loss: surrogate,
        value_loss: v_loss,
        entropy,
        logit_loss,
        kl,
        grad_norm,
        sigma_raw,
        sigma_clamp_fraction: if clamped { 1.0 } else { 0.0 },
    })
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
        // ratios e^0.5 = 1.6487 (clipped to 1.2), e^-0.5 = 0.6065 (clipped to 0.8), 1.
        let mut d = [0.0; 3];
        let loss = surrogate_loss(&[0.5, -0.5, 0.0], &[0.0; 3], &[1.0, 1.0, -2.0], 0.2, &mut d);
        // -min(A r, A clip r): A=1,r=1.6487 -> -1.2; A=1,r=0.6065 -> -0.6065; A=-2,r=1 -> 2.
        let expected = (-1.2 - 0.606_530_7 + 2.0) / 3.0;
        assert!((loss - expected).abs() < 1e-6, "{loss} vs {expected}");
        // The clipped constant wins in row 0 (no gradient); rows 1 and 2 are A r / 3.
        assert_eq!(d[0], 0.0);
        assert!((d[1] + 0.606_530_7 / 3.0).abs() < 1e-6 && (d[2] - 2.0 / 3.0).abs() < 1e-6);
    }

    #[test]
    fn value_loss_clips_like_rsl_rl() {
        let mut d = [0.0; 2];
        // Row 0: (1-0)^2 = 1 vs clipped (0.2 - 0)^2 = 0.04 -> 1.
        // Row 1: (0-1)^2 = 1 vs clipped (0 - 1)^2 = 1 -> 1.
        let clipped = value_loss(&[1.0, 0.0], &[0.0, 0.0], &[0.0, 1.0], Some(0.2), &mut d);
        assert!((clipped - 1.0).abs() < 1e-6);
        // Row 0: (0.5-1)^2 = 0.25 vs clipped (0.2-1)^2 = 0.64 -> 0.64 (pessimistic).
        let clipped = value_loss(&[0.5, 0.0], &[0.0, 0.0], &[1.0, 0.0], Some(0.2), &mut d);
        assert!((clipped - 0.32).abs() < 1e-6, "{clipped}");
        assert_eq!(d[0], 0.0, "the clipped constant carries no gradient");
        let plain = value_loss(&[0.5, 0.0], &[0.0, 0.0], &[1.0, 0.0], None, &mut d);
        assert!((plain - 0.125).abs() < 1e-6);
        assert!((d[0] + 0.5).abs() < 1e-6);
    }

    /// The candle losses the candle PPO trained with: each loss's gradient with respect to
    /// log pi and V, through autograd, against the hand-written ones, on rows that cover
    /// every branch (inside and outside the clip range, either sign of A).
    #[test]
    fn loss_gradients_match_candle_autograd_and_finite_differences() -> candle_core::Result<()> {
        use crate::testing::{assert_close, central_difference, random};
        use candle_core::{Tensor, Var};
        use rand::SeedableRng;
        let mut rng = rand_pcg::Pcg64::seed_from_u64(8);
        let n = 64;
        let (lp, old, adv) = (
            random(&mut rng, n, 0.5),
            random(&mut rng, n, 0.5),
            random(&mut rng, n, 2.0),
        );
        let (v, old_v, ret) = (
            random(&mut rng, n, 1.0),
            random(&mut rng, n, 1.0),
            random(&mut rng, n, 1.0),
        );
        let dev = Device::Cpu;
        let t = |x: &[f32]| Tensor::from_slice(x, x.len(), &dev);

        let lp_var = Var::from_slice(&lp, n, &dev)?;
        let ratio = (lp_var.as_tensor() - t(&old)?)?.exp()?;
        let neg_adv = t(&adv)?.neg()?;
        let want_surrogate = (&neg_adv * &ratio)?
            .maximum(&(&neg_adv * ratio.clamp(0.8, 1.2)?)?)?
            .mean_all()?;
        let want_dlp = want_surrogate
            .backward()?
            .get(&lp_var)
            .expect("grad")
            .to_vec1::<f32>()?;
        let mut dlp = vec![0.0; n];
        let surrogate = surrogate_loss(&lp, &old, &adv, 0.2, &mut dlp);
        assert!((surrogate - want_surrogate.to_scalar::<f32>()? as f64).abs() < 1e-6);
        assert_close("dL_surr/dlog pi", &dlp, &want_dlp, 1e-5);

        let v_var = Var::from_slice(&v, n, &dev)?;
        let value = v_var.as_tensor();
        let clipped_v = (t(&old_v)? + (value - t(&old_v)?)?.clamp(-0.2, 0.2)?)?;
        let want_value = (value - t(&ret)?)?
            .sqr()?
            .maximum(&(clipped_v - t(&ret)?)?.sqr()?)?
            .mean_all()?;
        let want_dv = want_value
            .backward()?
            .get(&v_var)
            .expect("grad")
            .to_vec1::<f32>()?;
        let mut dv = vec![0.0; n];
        let value_l = value_loss(&v, &old_v, &ret, Some(0.2), &mut dv);
        assert!((value_l - want_value.to_scalar::<f32>()? as f64).abs() < 1e-6);
        assert_close("dL_V/dV", &dv, &want_dv, 1e-5);

        let mut scratch = vec![0.0; n];
        for i in 0..n {
            let fd = central_difference(
                |x| surrogate_loss(x, &old, &adv, 0.2, &mut scratch.clone()),
                &lp,
                i,
                1e-3,
            );
            assert!(
                (dlp[i] as f64 - fd).abs() < 1e-3 * fd.abs().max(0.01),
                "surrogate row {i}"
            );
            let fd = central_difference(
                |x| value_loss(x, &old_v, &ret, Some(0.2), &mut scratch),
                &v,
                i,
                1e-3,
            );
            assert!(
                (dv[i] as f64 - fd).abs() < 1e-3 * fd.abs().max(0.01),
                "value row {i}"
            );
        }
        Ok(())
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
