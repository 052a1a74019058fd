//! SAC-v2 (Haarnoja et al. 2018b) and SAC-GAGE (paper algorithm 1).
//!
//! A tanh-squashed Gaussian actor with a state-dependent sigma head, twin Q critics with
//! Polyak-averaged targets, and an automatically tuned temperature. Under GAGE the
//! temperature is 0 everywhere, sigma is floored at sigma_LB in every forward pass, and an
//! L2 penalty keeps the actor's pre-tanh mean small. Each update step is a plain function
//! over a batch.

use candle_core::{Device, Result, Tensor, Var, D};
use candle_nn::VarMap;
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use super::adam::Adam;
use super::mlp::{insert, named_vars, Activation, Mlp};
use super::replay::Batch;
use crate::validate::Checks;

/// ln(2 pi) / 2
const HALF_LN_2PI: f64 = 0.918_938_533_204_672_8;
/// Bounds of the log-sigma head, as in SB3 and most SAC implementations.
pub const LOG_STD_MIN: f64 = -20.0;
pub const LOG_STD_MAX: f64 = 2.0;

/// SAC hyper-parameters; defaults are the paper's table 5 where it gives them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SacConfig {
    pub actor_hidden: Vec<usize>,
    pub critic_hidden: Vec<usize>,
    pub activation: Activation,
    pub gamma: f64,
    /// Polyak factor of the target critics (target update period 1).
    pub tau: f64,
    pub actor_lr: f64,
    /// Critic learning rate; table 5: 5e-4 for SAC, 1e-4 for SAC-GAGE.
    pub critic_lr: Option<f64>,
    pub temperature_lr: f64,
    pub initial_temperature: f64,
    /// Target entropy of the temperature tuning; -dim(A) when absent.
    pub target_entropy: Option<f64>,
    /// Subtract alpha log pi in the Bellman target.
    pub backup_entropy: bool,
    /// Global gradient-norm clip; table 5: none for SAC, 1.0 for SAC-GAGE.
    pub max_grad_norm: Option<f64>,
    pub batch_size: usize,
    /// Environment steps of uniformly random actions before learning starts.
    pub learning_starts: u64,
    /// Gradient updates per environment step (summed over parallel environments).
    pub updates_per_step: f64,
    pub replay_size: usize,
    /// Environment steps per logged metrics row.
    pub log_every: u64,
}

impl Default for SacConfig {
    fn default() -> Self {
        Self {
            actor_hidden: vec![512, 512],
            critic_hidden: vec![512, 512],
            activation: Activation::Relu,
            gamma: 0.99,
            tau: 0.005,
            actor_lr: 5e-4,
            critic_lr: None,
            temperature_lr: 5e-4,
            initial_temperature: 1.0,
            target_entropy: None,
            backup_entropy: true,
            max_grad_norm: None,
            batch_size: 256,
            learning_starts: 5000,
            updates_per_step: 1.0,
            replay_size: 1_000_000,
            log_every: 1000,
        }
    }
}

impl SacConfig {
    pub fn critic_lr(&self, gage: bool) -> f64 {
        self.critic_lr.unwrap_or(if gage { 1e-4 } else { 5e-4 })
    }

    pub fn max_grad_norm(&self, gage: bool) -> Option<f64> {
        self.max_grad_norm.or(gage.then_some(1.0))
    }

    /// Field-level problems, as (field, reason).
    pub fn problems(&self) -> Vec<(String, String)> {
        let mut c = Checks::default();
        c.positive("actor_lr", self.actor_lr);
        c.positive("temperature_lr", self.temperature_lr);
        c.positive("initial_temperature", self.initial_temperature);
        c.positive("updates_per_step", self.updates_per_step);
        if let Some(lr) = self.critic_lr {
            c.positive("critic_lr", lr);
        }
        if let Some(n) = self.max_grad_norm {
            c.positive("max_grad_norm", n);
        }
        c.unit_interval("gamma", self.gamma);
        c.unit_interval("tau", self.tau);
        c.at_least_one("batch_size", self.batch_size);
        c.at_least_one("replay_size", self.replay_size);
        c.at_least_one("log_every", self.log_every as usize);
        c.layers("actor_hidden", &self.actor_hidden);
        c.layers("critic_hidden", &self.critic_hidden);
        c.problems
    }
}

/// The networks of SAC. Targets live in their own VarMap so that nothing but
/// [`soft_update`] writes them.
pub struct SacNets {
    pub obs_dim: usize,
    pub action_dim: usize,
    pub actor_vars: VarMap,
    pub critic_vars: VarMap,
    pub target_vars: VarMap,
    actor: Mlp,
    q1: Mlp,
    q2: Mlp,
    q1_target: Mlp,
    q2_target: Mlp,
    /// log alpha, tuned by gradient descent (SAC-v2).
    pub log_alpha: Var,
    device: Device,
}

/// What the actor does on a batch: pre-tanh mean and (floored) sigma, and a sample.
pub struct ActorSample {
    pub mean: Tensor,
    pub sigma: Tensor,
    /// a = tanh(mu + sigma eps)
    pub action: Tensor,
    /// log pi(a|s) with the tanh correction, shape [B].
    pub log_prob: Tensor,
}

impl SacNets {
    pub fn new(
        obs_dim: usize,
        action_dim: usize,
        cfg: &SacConfig,
        rng: &mut impl Rng,
    ) -> Result<Self> {
        let device = Device::Cpu;
        let sizes = |input: usize, hidden: &[usize], out: usize| {
            let mut s = vec![input];
            s.extend_from_slice(hidden);
            s.push(out);
            s
        };
        let actor_vars = VarMap::new();
        let actor = Mlp::new(
            &actor_vars,
            "actor",
            &sizes(obs_dim, &cfg.actor_hidden, 2 * action_dim),
            cfg.activation,
            rng,
            &device,
        )?;
        let critic_vars = VarMap::new();
        let q_sizes = sizes(obs_dim + action_dim, &cfg.critic_hidden, 1);
        let q1 = Mlp::new(&critic_vars, "q1", &q_sizes, cfg.activation, rng, &device)?;
        let q2 = Mlp::new(&critic_vars, "q2", &q_sizes, cfg.activation, rng, &device)?;
        // Targets start as copies of the critics (algorithm 1, line 1).
        let target_vars = VarMap::new();
        let q1_target = Mlp::new(&target_vars, "q1", &q_sizes, cfg.activation, rng, &device)?;
        let q2_target = Mlp::new(&target_vars, "q2", &q_sizes, cfg.activation, rng, &device)?;
        copy_vars(&critic_vars, &target_vars)?;
        let log_alpha = Var::from_tensor(&Tensor::new(
            &[cfg.initial_temperature.ln() as f32],
            &device,
        )?)?;
        insert(&actor_vars, "log_alpha".into(), log_alpha.clone());
        Ok(Self {
            obs_dim,
            action_dim,
            actor_vars,
            critic_vars,
            target_vars,
            actor,
            q1,
            q2,
            q1_target,
            q2_target,
            log_alpha,
            device,
        })
    }

    pub fn device(&self) -> &Device {
        &self.device
    }

    pub fn batch(&self, rows: &[f32], width: usize) -> Result<Tensor> {
        Tensor::from_slice(rows, (rows.len() / width, width), &self.device)
    }

    pub fn temperature(&self) -> Result<f64> {
        Ok(self.log_alpha.as_tensor().exp()?.to_vec1::<f32>()?[0] as f64)
    }

    /// Pre-tanh mean and sigma, sigma = max(sigma_LB, sigma_phi(s)) (algorithm 1, lines 6,
    /// 11, 16).
    pub fn actor_dist(&self, obs: &Tensor, sigma_lb: f64) -> Result<(Tensor, Tensor)> {
        let out = self.actor.forward(obs)?;
        let a = self.action_dim;
        let mean = out.narrow(D::Minus1, 0, a)?;
        let log_std = out
            .narrow(D::Minus1, a, a)?
            .clamp(LOG_STD_MIN, LOG_STD_MAX)?;
        let mut sigma = log_std.exp()?;
        if sigma_lb > 0.0 {
            sigma = sigma.maximum(sigma_lb)?;
        }
        Ok((mean, sigma))
    }

    /// Reparameterized sample a = tanh(mu + sigma eps) with its log-probability.
    pub fn sample(&self, obs: &Tensor, sigma_lb: f64, rng: &mut impl Rng) -> Result<ActorSample> {
        let (mean, sigma) = self.actor_dist(obs, sigma_lb)?;
        let eps = normal_like(&mean, rng)?;
        let u = (&mean + (&sigma * &eps)?)?;
        let log_prob = squashed_log_prob(&u, &eps, &sigma)?;
        Ok(ActorSample {
            action: u.tanh()?,
            mean,
            sigma,
            log_prob,
        })
    }

    fn q(&self, nets: (&Mlp, &Mlp), obs: &Tensor, action: &Tensor) -> Result<(Tensor, Tensor)> {
        let x = Tensor::cat(&[obs, action], D::Minus1)?;
        Ok((
            nets.0.forward(&x)?.squeeze(D::Minus1)?,
            nets.1.forward(&x)?.squeeze(D::Minus1)?,
        ))
    }

    /// The online critics' Q1(s, a), Q2(s, a), each [B].
    pub fn critics(&self, obs: &Tensor, action: &Tensor) -> Result<(Tensor, Tensor)> {
        self.q((&self.q1, &self.q2), obs, action)
    }

    fn targets(&self, obs: &Tensor, action: &Tensor) -> Result<(Tensor, Tensor)> {
        self.q((&self.q1_target, &self.q2_target), obs, action)
    }
}

/// Standard normal noise shaped like `t`, drawn from `rng` (so a seed fixes it).
fn normal_like(t: &Tensor, rng: &mut impl Rng) -> Result<Tensor> {
    let data: Vec<f32> = (0..t.elem_count())
        .map(|_| StandardNormal.sample(rng))
        .collect();
    Tensor::from_vec(data, t.shape(), t.device())
}

/// log pi(a|s) for a = tanh(u), u = mu + sigma eps:
/// sum_j [log N(u_j; mu_j, sigma_j) - log(1 - tanh(u_j)^2)], with the correction written
/// as 2 (ln 2 - u - softplus(-2u)) for numerical stability. Shape [B].
pub fn squashed_log_prob(u: &Tensor, eps: &Tensor, sigma: &Tensor) -> Result<Tensor> {
    let gauss = ((eps.sqr()? * -0.5)? - sigma.log()?)? - HALF_LN_2PI;
    let m2u = (u * -2.0)?;
    // softplus(x) = max(x, 0) + ln(1 + e^-|x|)
    let softplus = (m2u.relu()? + ((m2u.abs()?.neg()?.exp()? + 1.0)?.log()?))?;
    let log_det = (((u.neg()? + std::f64::consts::LN_2)? - softplus)? * 2.0)?;
    (gauss? - log_det)?.sum(D::Minus1)
}

/// Exploration terms of one update.
#[derive(Clone, Copy, Debug)]
pub struct SacTerms {
    /// sigma_LB under GAGE (0 for the baseline).
    pub sigma_lb: f64,
    /// Use the temperature alpha (false under GAGE: it is 0 in every loss).
    pub use_temperature: bool,
    /// Tune alpha towards the target entropy (SAC-v2); false for a fixed temperature.
    pub tune_temperature: bool,
    /// L2 penalty on the actor's pre-tanh mean (GAGE's alpha_mean, 0 for the baseline).
    pub alpha_mean: f64,
    pub target_entropy: f64,
    pub max_grad_norm: Option<f64>,
}

/// The optimizers of SAC.
pub struct SacOptimizers {
    pub actor: Adam,
    pub critic: Adam,
    pub temperature: Adam,
}

impl SacOptimizers {
    pub fn new(nets: &SacNets, cfg: &SacConfig, gage: bool) -> Result<Self> {
        let actor_vars = named_vars(&nets.actor_vars)
            .into_iter()
            .filter(|(n, _)| n != "log_alpha")
            .collect();
        Ok(Self {
            actor: Adam::new("adam_actor", actor_vars, cfg.actor_lr)?,
            critic: Adam::new(
                "adam_critic",
                named_vars(&nets.critic_vars),
                cfg.critic_lr(gage),
            )?,
            temperature: Adam::new(
                "adam_temperature",
                vec![("log_alpha".into(), nets.log_alpha.clone())],
                cfg.temperature_lr,
            )?,
        })
    }
}

/// Means of one update step.
#[derive(Clone, Debug, Default)]
pub struct SacStats {
    pub critic_loss: f64,
    pub actor_loss: f64,
    pub temperature: f64,
    pub mean_q: f64,
    /// -E[log pi], the policy's entropy estimate.
    pub entropy: f64,
    pub sigma_mean: f64,
}

fn alpha(nets: &SacNets, terms: &SacTerms) -> Result<f64> {
    if terms.use_temperature {
        nets.temperature()
    } else {
        Ok(0.0)
    }
}

/// Critic step (algorithm 1, lines 11-17): y = r + gamma (1 - d) (min Q'(s', a') -
/// alpha log pi(a'|s')), L_Q = mean((Q_j(s, a) - y)^2) for both critics.
pub fn critic_step(
    nets: &SacNets,
    opt: &mut Adam,
    cfg: &SacConfig,
    batch: &Batch,
    terms: &SacTerms,
    rng: &mut impl Rng,
) -> Result<(f64, f64)> {
    let (od, ad) = (nets.obs_dim, nets.action_dim);
    let obs = nets.batch(&batch.obs, od)?;
    let actions = nets.batch(&batch.actions, ad)?;
    let next_obs = nets.batch(&batch.next_obs, od)?;
    let b = batch.rewards.len();
    let rewards = Tensor::from_slice(&batch.rewards, b, nets.device())?;
    let not_done = (Tensor::from_slice(&batch.terminated, b, nets.device())?.neg()? + 1.0)?;
    let alpha = alpha(nets, terms)?;
    let next = nets.sample(&next_obs, terms.sigma_lb, rng)?;
    let (t1, t2) = nets.targets(&next_obs, &next.action)?;
    let mut next_v = t1.minimum(&t2)?;
    if cfg.backup_entropy && alpha != 0.0 {
        next_v = (next_v - (&next.log_prob * alpha)?)?;
    }
    let y = (rewards + (not_done * next_v)?.affine(cfg.gamma, 0.0)?)?.detach();
    let (q1, q2) = nets.critics(&obs, &actions)?;
    let loss = ((&q1 - &y)?.sqr()?.mean_all()? + (&q2 - &y)?.sqr()?.mean_all()?)?;
    opt.step_clipped(&loss.backward()?, terms.max_grad_norm)?;
    let mean_q = ((q1 + q2)? * 0.5)?.mean_all()?.to_scalar::<f32>()? as f64;
    Ok((loss.to_scalar::<f32>()? as f64, mean_q))
}

/// Actor step (lines 18-21): L_pi = mean(alpha log pi(a|s) - min_k Q_k(s, a)) with
/// reparameterized a, plus alpha_mean mean(mu^2) under GAGE. Returns the loss, the
/// log-probabilities (detached, for the temperature) and the mean sigma.
pub fn actor_step(
    nets: &SacNets,
    opt: &mut Adam,
    batch: &Batch,
    terms: &SacTerms,
    rng: &mut impl Rng,
) -> Result<(f64, Tensor, f64)> {
    let obs = nets.batch(&batch.obs, nets.obs_dim)?;
    let alpha = alpha(nets, terms)?;
    let s = nets.sample(&obs, terms.sigma_lb, rng)?;
    let (q1, q2) = nets.critics(&obs, &s.action)?;
    let q = q1.minimum(&q2)?;
    let mut loss = ((&s.log_prob * alpha)? - q)?.mean_all()?;
    if terms.alpha_mean > 0.0 {
        let penalty = (s.mean.sqr()?.sum(D::Minus1)?.mean_all()? * terms.alpha_mean)?;
        loss = (loss + penalty)?;
    }
    // The backward pass also reaches the critics; only the actor's optimizer steps.
    opt.step_clipped(&loss.backward()?, terms.max_grad_norm)?;
    let sigma_mean = s.sigma.mean_all()?.to_scalar::<f32>()? as f64;
    Ok((
        loss.to_scalar::<f32>()? as f64,
        s.log_prob.detach(),
        sigma_mean,
    ))
}

/// Temperature step (lines 22-24) on log alpha: L = -log_alpha mean(log pi + H_target).
pub fn temperature_step(
    nets: &SacNets,
    opt: &mut Adam,
    log_prob: &Tensor,
    target_entropy: f64,
) -> Result<()> {
    let gap = (log_prob.mean_all()? + target_entropy)?.detach();
    let loss = (nets.log_alpha.as_tensor() * gap.neg()?.unsqueeze(0)?)?.sum_all()?;
    opt.step_clipped(&loss.backward()?, None)?;
    Ok(())
}

/// Polyak averaging of the targets (line 25): theta' <- tau theta + (1 - tau) theta'.
pub fn soft_update(nets: &SacNets, tau: f64) -> Result<()> {
    let online = named_vars(&nets.critic_vars);
    for (name, target) in named_vars(&nets.target_vars) {
        if let Some((_, src)) = online.iter().find(|(n, _)| *n == name) {
            let mixed = ((src.as_tensor() * tau)? + (target.as_tensor() * (1.0 - tau))?)?;
            target.set(&mixed)?;
        }
    }
    Ok(())
}

fn copy_vars(from: &VarMap, to: &VarMap) -> Result<()> {
    let src = named_vars(from);
    for (name, dst) in named_vars(to) {
        if let Some((_, s)) = src.iter().find(|(n, _)| *n == name) {
            dst.set(&s.as_tensor().copy()?)?;
        }
    }
    Ok(())
}

/// One full SAC update on a batch: critics, actor, temperature (baseline only), targets.
pub fn update(
    nets: &SacNets,
    opts: &mut SacOptimizers,
    cfg: &SacConfig,
    batch: &Batch,
    terms: &SacTerms,
    rng: &mut impl Rng,
) -> Result<SacStats> {
    let (critic_loss, mean_q) = critic_step(nets, &mut opts.critic, cfg, batch, terms, rng)?;
    let (actor_loss, log_prob, sigma_mean) = actor_step(nets, &mut opts.actor, batch, terms, rng)?;
    if terms.use_temperature && terms.tune_temperature {
        temperature_step(nets, &mut opts.temperature, &log_prob, terms.target_entropy)?;
    }
    soft_update(nets, cfg.tau)?;
    Ok(SacStats {
        critic_loss,
        actor_loss,
        temperature: alpha(nets, terms)?,
        mean_q,
        entropy: -(log_prob.mean_all()?.to_scalar::<f32>()? as f64),
        sigma_mean,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn small() -> SacConfig {
        SacConfig {
            actor_hidden: vec![16],
            critic_hidden: vec![16],
            ..SacConfig::default()
        }
    }

    fn batch(rng: &mut impl Rng, b: usize) -> Batch {
        let mut v =
            |n: usize| -> Vec<f32> { (0..n).map(|_| rng.random_range(-1.0..1.0)).collect() };
        Batch {
            obs: v(b * 3),
            actions: v(b),
            rewards: v(b),
            next_obs: v(b * 3),
            terminated: (0..b).map(|i| (i % 7 == 0) as u8 as f32).collect(),
        }
    }

    fn flat(map: &VarMap) -> Vec<f32> {
        named_vars(map)
            .iter()
            .flat_map(|(_, v)| {
                v.as_tensor()
                    .flatten_all()
                    .unwrap()
                    .to_vec1::<f32>()
                    .unwrap()
            })
            .collect()
    }

    #[test]
    fn targets_move_only_by_polyak_averaging() {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(1);
        let cfg = small();
        let nets = SacNets::new(3, 1, &cfg, &mut rng).unwrap();
        let mut opts = SacOptimizers::new(&nets, &cfg, false).unwrap();
        assert_eq!(flat(&nets.critic_vars), flat(&nets.target_vars));
        let terms = SacTerms {
            sigma_lb: 0.0,
            use_temperature: true,
            tune_temperature: true,
            alpha_mean: 0.0,
            target_entropy: -1.0,
            max_grad_norm: None,
        };
        let before = flat(&nets.target_vars);
        let b = batch(&mut rng, 32);
        critic_step(&nets, &mut opts.critic, &cfg, &b, &terms, &mut rng).unwrap();
        actor_step(&nets, &mut opts.actor, &b, &terms, &mut rng).unwrap();
        assert_eq!(
            flat(&nets.target_vars),
            before,
            "only the soft update writes targets"
        );
        let online = flat(&nets.critic_vars);
        assert_ne!(online, before, "the critic step moved the online critics");
        soft_update(&nets, 0.005).unwrap();
        for ((t, o), b) in flat(&nets.target_vars).iter().zip(&online).zip(&before) {
            let expected = 0.005 * o + 0.995 * b;
            assert!((t - expected).abs() < 1e-6, "{t} vs {expected}");
        }
    }

    #[test]
    fn gage_floors_sigma_and_never_uses_the_temperature() {
        let cfg = small();
        let terms = SacTerms {
            sigma_lb: 0.7,
            use_temperature: false,
            tune_temperature: false,
            alpha_mean: 0.01,
            target_entropy: -1.0,
            max_grad_norm: Some(1.0),
        };
        // Two identical runs but for the temperature: if any loss used it, they would differ.
        let run = |log_alpha: f32| {
            let mut rng = rand_pcg::Pcg64::seed_from_u64(5);
            let nets = SacNets::new(3, 1, &cfg, &mut rng).unwrap();
            nets.log_alpha
                .set(&Tensor::new(&[log_alpha], &Device::Cpu).unwrap())
                .unwrap();
            let mut opts = SacOptimizers::new(&nets, &cfg, true).unwrap();
            let mut sigmas = Vec::new();
            for _ in 0..5 {
                let b = batch(&mut rng, 64);
                let s = update(&nets, &mut opts, &cfg, &b, &terms, &mut rng).unwrap();
                let obs = nets.batch(&b.obs, 3).unwrap();
                let (_, sigma) = nets.actor_dist(&obs, terms.sigma_lb).unwrap();
                sigmas.extend(sigma.flatten_all().unwrap().to_vec1::<f32>().unwrap());
                assert_eq!(s.temperature, 0.0);
            }
            (flat(&nets.actor_vars), flat(&nets.critic_vars), sigmas)
        };
        let (a1, c1, s1) = run(0.0);
        let (a2, c2, _) = run(9.0);
        assert!(s1.iter().all(|&s| s >= 0.7 - 1e-6), "sigma under the floor");
        // The log_alpha entry itself differs; everything else must match exactly.
        let strip = |v: Vec<f32>| {
            v.into_iter()
                .filter(|x| *x != 0.0 && *x != 9.0)
                .collect::<Vec<_>>()
        };
        assert_eq!(strip(a1), strip(a2));
        assert_eq!(c1, c2);
    }

    /// The tanh correction against a numerical density: p_a(a) = p_u(u) / |d tanh(u)/du|,
    /// with the derivative taken by central differences.
    #[test]
    fn squashed_log_prob_matches_a_numerical_reference() {
        let dev = Device::Cpu;
        for (mu, sigma, eps) in [
            (0.3f64, 0.5f64, 1.2f64),
            (-2.0, 1.5, -0.7),
            (4.0, 0.2, 2.5),
            (0.0, 1.0, 0.0),
        ] {
            let u = mu + sigma * eps;
            let h = 1e-5;
            let dtanh = ((u + h).tanh() - (u - h).tanh()) / (2.0 * h);
            let log_pu = -0.5 * eps * eps - sigma.ln() - HALF_LN_2PI;
            let reference = log_pu - dtanh.ln();
            let t = |x: f64| Tensor::new(&[[x as f32]], &dev).unwrap();
            let got = squashed_log_prob(&t(u), &t(eps), &t(sigma))
                .unwrap()
                .to_vec1::<f32>()
                .unwrap()[0] as f64;
            assert!(
                (got - reference).abs() < 1e-3 * reference.abs().max(1.0),
                "u {u}: {got} vs {reference}"
            );
        }
    }
}
