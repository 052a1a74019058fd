//! SAC-v2 (Haarnoja et al. 2018b) and SAC-GAGE (paper algorithm 1).
//!
//! A tanh-squashed Gaussian actor with a state-dependent sigma head, twin Q critics with
//! Polyak-averaged targets, and an automatically tuned temperature. Under GAGE the
//! temperature is 0 everywhere, sigma is floored at sigma_LB in every forward pass, and an
//! L2 penalty keeps the actor's pre-tanh mean small. Under MaxInfoSAC an information-gain
//! bonus joins the entropy term (see `maxinfo`). Each update step is a plain function
//! over a batch; the gradients are written out by hand (see `squashed`) and run through
//! `nn`'s kernels.

use rand::Rng;
use serde::{Deserialize, Serialize};

use super::maxinfo::{MaxInfo, PolicyInfo, Scoring};
use super::replay::{side_by_side, Batch};
use super::squashed::Sample;
use crate::nn::{Activation, Adam, Mlp, NamedTensor, NnError, PARALLEL_WORK};
use crate::validate::Checks;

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
    /// Global gradient-norm clip; table 5: none for SAC, 1.0 for SAC-GAGE when absent.
    /// 0 turns it off for either (a matched comparison of the two).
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
        match self.max_grad_norm {
            Some(n) => Some(n).filter(|&n| n > 0.0),
            None => gage.then_some(1.0),
        }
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
            c.non_negative("max_grad_norm", n);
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

/// The networks of SAC: the actor, the twin critics and their targets, each set in one
/// flat buffer (one optimizer each), and log alpha.
pub struct SacNets {
    pub obs_dim: usize,
    pub action_dim: usize,
    actor: Mlp,
    pub actor_params: Vec<f32>,
    q1: Mlp,
    q2: Mlp,
    /// Q1's parameters, then Q2's.
    pub critic_params: Vec<f32>,
    /// The targets, laid out like `critic_params`; only [`soft_update`] writes them.
    pub target_params: Vec<f32>,
    /// The gradient buffers of the actor and of the critics, laid out like their
    /// parameters and kept across updates (a [512, 512] critic pair's is 2 MB; the
    /// backward passes overwrite it).
    actor_grads: Vec<f32>,
    critic_grads: Vec<f32>,
    /// log alpha, tuned by gradient descent (SAC-v2).
    pub log_alpha: f32,
}

impl SacNets {
    /// The actor, then Q1, then Q2, drawn from `rng`; the targets start as copies of the
    /// critics (algorithm 1, line 1).
    pub fn new(
        obs_dim: usize,
        action_dim: usize,
        cfg: &SacConfig,
        rng: &mut impl Rng,
    ) -> Result<Self, NnError> {
        let sizes = |input: usize, hidden: &[usize], out: usize| {
            let mut s = vec![input];
            s.extend_from_slice(hidden);
            s.push(out);
            s
        };
        let actor = Mlp::new(
            &sizes(obs_dim, &cfg.actor_hidden, 2 * action_dim),
            cfg.activation,
        )?;
        let q_sizes = sizes(obs_dim + action_dim, &cfg.critic_hidden, 1);
        let q1 = Mlp::new(&q_sizes, cfg.activation)?;
        let q2 = Mlp::new(&q_sizes, cfg.activation)?;
        let mut actor_params = vec![0.0; actor.param_count()];
        actor.init(&mut actor_params, rng)?;
        let q = q1.param_count();
        let mut critic_params = vec![0.0; 2 * q];
        q1.init(&mut critic_params[..q], rng)?;
        q2.init(&mut critic_params[q..], rng)?;
        Ok(Self {
            obs_dim,
            action_dim,
            actor,
            actor_grads: vec![0.0; actor_params.len()],
            actor_params,
            q1,
            q2,
            target_params: critic_params.clone(),
            critic_grads: vec![0.0; critic_params.len()],
            critic_params,
            log_alpha: cfg.initial_temperature.ln() as f32,
        })
    }

    pub fn temperature(&self) -> f64 {
        (self.log_alpha as f64).exp()
    }

    /// The actor's reparameterized samples on rows of observations, at the sigma floor
    /// `sigma_lb` (0: none); keeps what the actor's backward pass needs.
    pub fn sample(
        &mut self,
        obs: &[f32],
        sigma_lb: f64,
        rng: &mut impl Rng,
    ) -> Result<Sample, NnError> {
        let rows = obs.len() / self.obs_dim;
        let mut out = vec![0.0; rows * 2 * self.action_dim];
        self.actor.forward(&self.actor_params, obs, &mut out)?;
        Ok(Sample::draw(&out, self.action_dim, sigma_lb, rng))
    }

    /// Samples of the actor under other parameters laid out like its own (MaxInfoSAC's
    /// target policy), without the sigma floor; keeps nothing for a backward pass.
    pub fn sample_with(
        &self,
        params: &[f32],
        obs: &[f32],
        rng: &mut impl Rng,
    ) -> Result<Sample, NnError> {
        let out = self.actor.predict(params, obs)?;
        Ok(Sample::draw(&out, self.action_dim, 0.0, rng))
    }

    /// The actor's output (pre-tanh mean, then raw log sigma) from a shared reference.
    pub fn predict(&self, obs: &[f32]) -> Result<Vec<f32>, NnError> {
        self.actor.predict(&self.actor_params, obs)
    }

    /// Q1(s, a) and Q2(s, a), each [B], under the targets' parameters when `target`, else
    /// the critics'; keeps what the critics' backward passes need.
    fn q(
        &mut self,
        target: bool,
        obs: &[f32],
        action: &[f32],
    ) -> Result<(Vec<f32>, Vec<f32>), NnError> {
        let rows = obs.len() / self.obs_dim;
        let x = side_by_side(obs, self.obs_dim, action, self.action_dim);
        let params = if target {
            &self.target_params
        } else {
            &self.critic_params
        };
        let (p1, p2) = params.split_at(self.q1.param_count());
        let (mut q1, mut q2) = (vec![0.0; rows], vec![0.0; rows]);
        let (net1, net2) = (&mut self.q1, &mut self.q2);
        let (r1, r2) = both(
            rows * p1.len(),
            || net1.forward(p1, &x, &mut q1),
            || net2.forward(p2, &x, &mut q2),
        );
        r1?;
        r2?;
        Ok((q1, q2))
    }

    /// The online critics' Q1(s, a), Q2(s, a).
    pub fn critics(
        &mut self,
        obs: &[f32],
        action: &[f32],
    ) -> Result<(Vec<f32>, Vec<f32>), NnError> {
        self.q(false, obs, action)
    }

    /// Backward through both critics' last forward pass (online parameters) from dL/dQ1
    /// and dL/dQ2: their parameter gradients into `grads` (laid out like
    /// `critic_params`) and/or dL/d(action) summed over both into `daction`.
    fn critics_backward(
        &mut self,
        dq1: &[f32],
        dq2: &[f32],
        grads: Option<&mut [f32]>,
        daction: Option<&mut [f32]>,
    ) -> Result<(), NnError> {
        let (od, ad) = (self.obs_dim, self.action_dim);
        let q = self.q1.param_count();
        let (p1, p2) = self.critic_params.split_at(q);
        let (g1, g2) = match grads {
            Some(g) => {
                let (a, b) = g.split_at_mut(q);
                (Some(a), Some(b))
            }
            None => (None, None),
        };
        let work = dq1.len() * q;
        let (net1, net2) = (&mut self.q1, &mut self.q2);
        let Some(daction) = daction else {
            let (r1, r2) = both(
                work,
                || net1.backward(p1, dq1, g1, None),
                || net2.backward(p2, dq2, g2, None),
            );
            return r1.and(r2);
        };
        let width = od + ad;
        let (mut dx1, mut dx2) = (vec![0.0; dq1.len() * width], vec![0.0; dq1.len() * width]);
        let (r1, r2) = both(
            work,
            || net1.backward(p1, dq1, g1, Some(&mut dx1)),
            || net2.backward(p2, dq2, g2, Some(&mut dx2)),
        );
        r1?;
        r2?;
        for ((d, x1), x2) in daction
            .chunks_mut(ad)
            .zip(dx1.chunks(width))
            .zip(dx2.chunks(width))
        {
            for j in 0..ad {
                d[j] = x1[od + j] + x2[od + j];
            }
        }
        Ok(())
    }

    /// The actor's parameters (or a buffer laid out like them) as `{prefix}actor.{i}...`.
    pub fn actor_named(&self, prefix: &str, buf: &[f32]) -> Result<Vec<NamedTensor>, NnError> {
        self.actor.to_named(&format!("{prefix}actor"), buf)
    }

    pub fn load_actor(
        &self,
        prefix: &str,
        tensors: &[NamedTensor],
        buf: &mut [f32],
    ) -> Result<(), NnError> {
        self.actor
            .load_named(&format!("{prefix}actor"), tensors, buf)
    }

    /// A buffer laid out like the critics' as `{prefix}q1.{i}...` and `{prefix}q2.{i}...`.
    pub fn critic_named(&self, prefix: &str, buf: &[f32]) -> Result<Vec<NamedTensor>, NnError> {
        let (b1, b2) = buf.split_at(self.q1.param_count());
        let mut out = self.q1.to_named(&format!("{prefix}q1"), b1)?;
        out.extend(self.q2.to_named(&format!("{prefix}q2"), b2)?);
        Ok(out)
    }

    pub fn load_critic(
        &self,
        prefix: &str,
        tensors: &[NamedTensor],
        buf: &mut [f32],
    ) -> Result<(), NnError> {
        let (b1, b2) = buf.split_at_mut(self.q1.param_count());
        self.q1.load_named(&format!("{prefix}q1"), tensors, b1)?;
        self.q2.load_named(&format!("{prefix}q2"), tensors, b2)
    }
}

/// Runs the twin critics' passes side by side on the rayon pool when there is enough work
/// (`work`: rows x parameters, see [`PARALLEL_WORK`]), else one after the other.
fn both<A: Send, B: Send>(
    work: usize,
    a: impl FnOnce() -> A + Send,
    b: impl FnOnce() -> B + Send,
) -> (A, B) {
    if work >= PARALLEL_WORK {
        rayon::join(a, b)
    } else {
        (a(), b())
    }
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

/// The optimizers of SAC, each over one of the buffers.
pub struct SacOptimizers {
    pub actor: Adam,
    pub critic: Adam,
    pub temperature: Adam,
}

impl SacOptimizers {
    pub fn new(nets: &SacNets, cfg: &SacConfig, gage: bool) -> Self {
        Self {
            actor: Adam::new(nets.actor_params.len(), cfg.actor_lr),
            critic: Adam::new(nets.critic_params.len(), cfg.critic_lr(gage)),
            temperature: Adam::new(1, cfg.temperature_lr),
        }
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
    /// MaxInfoSAC's terms (zero without it).
    pub info: InfoStats,
}

/// Means of one MaxInfoSAC update's terms.
#[derive(Clone, Debug, Default)]
pub struct InfoStats {
    /// c beta I_n(s, a) of the actor's actions.
    pub intrinsic_reward: f64,
    /// I(s, a) of the actor's actions, raw.
    pub info_gain: f64,
    /// The members' sd on the actor's actions.
    pub disagreement: f64,
    pub ensemble_loss: f64,
}

fn alpha(nets: &SacNets, terms: &SacTerms) -> f64 {
    if terms.use_temperature {
        nets.temperature()
    } else {
        0.0
    }
}

/// Critic step (algorithm 1, lines 11-17): y = r + gamma (1 - d) (min Q'(s', a') -
/// alpha log pi(a'|s') [+ beta I_n(s', a') under MaxInfoSAC]), L_Q = mean((Q_1(s, a) -
/// y)^2) + mean((Q_2(s, a) - y)^2), so dL/dQ_j = 2 (Q_j - y) / B. Returns the loss and
/// the mean Q.
pub fn critic_step(
    nets: &mut SacNets,
    opt: &mut Adam,
    cfg: &SacConfig,
    batch: &Batch,
    terms: &SacTerms,
    maxinfo: Option<&mut Scoring>,
    rng: &mut impl Rng,
) -> Result<(f64, f64), NnError> {
    let b = batch.rewards.len();
    let alpha = alpha(nets, terms) as f32;
    let next = nets.sample(&batch.next_obs, terms.sigma_lb, rng)?;
    let (t1, t2) = nets.q(true, &batch.next_obs, &next.action)?;
    let bonus = match maxinfo {
        Some(mi) => mi.bonus(&batch.next_obs, &next.action)?,
        None => vec![0.0; b],
    };
    let gamma = cfg.gamma as f32;
    let y: Vec<f32> = (0..b)
        .map(|i| {
            let mut next_v = t1[i].min(t2[i]) + bonus[i];
            if cfg.backup_entropy && alpha != 0.0 {
                next_v -= alpha * next.log_prob[i];
            }
            batch.rewards[i] + (1.0 - batch.terminated[i]) * next_v * gamma
        })
        .collect();
    let (q1, q2) = nets.critics(&batch.obs, &batch.actions)?;
    let n = b as f32;
    let (mut loss, mut q_sum) = (0.0f64, 0.0f64);
    let (mut dq1, mut dq2) = (vec![0.0; b], vec![0.0; b]);
    for i in 0..b {
        let (e1, e2) = (q1[i] - y[i], q2[i] - y[i]);
        loss += ((e1 * e1 + e2 * e2) / n) as f64;
        q_sum += ((q1[i] + q2[i]) * 0.5) as f64;
        dq1[i] = 2.0 * e1 / n;
        dq2[i] = 2.0 * e2 / n;
    }
    let mut grads = std::mem::take(&mut nets.critic_grads);
    nets.critics_backward(&dq1, &dq2, Some(&mut grads), None)?;
    opt.step_clipped(&mut nets.critic_params, &grads, terms.max_grad_norm)?;
    nets.critic_grads = grads;
    Ok((loss, q_sum / b as f64))
}

/// What the actor's loss reports besides its gradient.
pub struct ActorOutcome {
    pub loss: f64,
    /// log pi(a|s) of the sampled actions, for the temperature.
    pub log_prob: Vec<f32>,
    pub sigma_mean: f64,
    /// Under MaxInfoSAC, what the ensemble made of the sampled actions.
    pub info: Option<PolicyInfo>,
}

/// The actor's loss on a batch (lines 18-21): L_pi = mean(alpha log pi(a|s) - min_k
/// Q_k(s, a)) with reparameterized a, plus alpha_mean mean_b sum_j mu_j^2 under GAGE,
/// minus mean(beta I_n(s, a)) under MaxInfoSAC; dL_pi/d(actor parameters) into `grads`.
/// The min passes its gradient to the smaller critic (half to each on a tie, as autograd
/// does).
pub fn actor_gradient(
    nets: &mut SacNets,
    batch: &Batch,
    terms: &SacTerms,
    maxinfo: Option<&mut Scoring>,
    rng: &mut impl Rng,
    grads: &mut [f32],
) -> Result<ActorOutcome, NnError> {
    let b = batch.rewards.len();
    let ad = nets.action_dim;
    let n = b as f32;
    let alpha = alpha(nets, terms) as f32;
    let s = nets.sample(&batch.obs, terms.sigma_lb, rng)?;
    let (q1, q2) = nets.critics(&batch.obs, &s.action)?;
    let mut loss = 0.0f64;
    let (mut dq1, mut dq2) = (vec![0.0; b], vec![0.0; b]);
    for i in 0..b {
        loss += ((alpha * s.log_prob[i] - q1[i].min(q2[i])) / n) as f64;
        (dq1[i], dq2[i]) = match q1[i].partial_cmp(&q2[i]) {
            Some(std::cmp::Ordering::Less) => (-1.0 / n, 0.0),
            Some(std::cmp::Ordering::Greater) => (0.0, -1.0 / n),
            _ => (-0.5 / n, -0.5 / n),
        };
    }
    let mut daction = vec![0.0; b * ad];
    nets.critics_backward(&dq1, &dq2, None, Some(&mut daction))?;
    let info = match maxinfo {
        Some(mi) => {
            let info = mi.actor_bonus(&batch.obs, &s.action, -1.0 / n, &mut daction)?;
            loss -= info.bonus.iter().map(|&x| x as f64).sum::<f64>() / b as f64;
            Some(info)
        }
        None => None,
    };
    let dlog_prob = vec![alpha / n; b];
    let mut dout = vec![0.0; b * 2 * ad];
    s.backward(&dlog_prob, &daction, &mut dout);
    if terms.alpha_mean > 0.0 {
        let c = terms.alpha_mean as f32;
        let sq: f64 = s.mean.iter().map(|&m| (m * m) as f64).sum();
        loss += terms.alpha_mean * sq / b as f64;
        for (row, mu) in dout.chunks_mut(2 * ad).zip(s.mean.chunks(ad)) {
            for j in 0..ad {
                row[j] += 2.0 * c * mu[j] / n;
            }
        }
    }
    nets.actor
        .backward(&nets.actor_params, &dout, Some(grads), None)?;
    let sigma_mean = s.sigma.iter().map(|&x| x as f64).sum::<f64>() / s.sigma.len() as f64;
    Ok(ActorOutcome {
        loss,
        log_prob: s.log_prob,
        sigma_mean,
        info,
    })
}

/// Actor step: [`actor_gradient`], then Adam on the actor alone (the gradient reached the
/// critics' and the ensemble's inputs, never their parameters).
pub fn actor_step(
    nets: &mut SacNets,
    opt: &mut Adam,
    batch: &Batch,
    terms: &SacTerms,
    maxinfo: Option<&mut Scoring>,
    rng: &mut impl Rng,
) -> Result<ActorOutcome, NnError> {
    let mut grads = std::mem::take(&mut nets.actor_grads);
    let out = actor_gradient(nets, batch, terms, maxinfo, rng, &mut grads)?;
    opt.step_clipped(&mut nets.actor_params, &grads, terms.max_grad_norm)?;
    nets.actor_grads = grads;
    Ok(out)
}

/// Temperature step (lines 22-24) on log alpha: L = -log_alpha (mean log pi + H_target),
/// whose gradient is -(mean log pi + H_target).
pub fn temperature_step(
    nets: &mut SacNets,
    opt: &mut Adam,
    log_prob: &[f32],
    target_entropy: f64,
) -> Result<(), NnError> {
    let mean = log_prob.iter().map(|&l| l as f64).sum::<f64>() / log_prob.len() as f64;
    let grad = [-(mean + target_entropy) as f32];
    let mut param = [nets.log_alpha];
    opt.step_clipped(&mut param, &grad, None)?;
    nets.log_alpha = param[0];
    Ok(())
}

/// Polyak averaging of the targets (line 25): theta' <- tau theta + (1 - tau) theta'.
pub fn soft_update(nets: &mut SacNets, tau: f64) {
    let tau = tau as f32;
    for (t, &o) in nets.target_params.iter_mut().zip(&nets.critic_params) {
        *t = o * tau + *t * (1.0 - tau);
    }
}

/// One full SAC update on a batch: critics, actor, temperature (baseline only), targets.
/// Under MaxInfoSAC the ensemble's statistics take in the batch first (as the code does),
/// its regression gradient is computed on the other core while the SAC steps and the
/// target policy's information gain read the ensemble as it was, and then come its Adam
/// step, the information-gain trade-off and the target policy's Polyak step. The
/// regression step draws no random numbers, so the stream the SAC steps draw from does
/// not depend on which thread runs what.
pub fn update(
    nets: &mut SacNets,
    opts: &mut SacOptimizers,
    cfg: &SacConfig,
    batch: &Batch,
    terms: &SacTerms,
    maxinfo: Option<&mut MaxInfo>,
    rng: &mut (impl Rng + Send),
) -> Result<SacStats, NnError> {
    let Some(mi) = maxinfo else {
        return Ok(sac_steps(nets, opts, cfg, batch, terms, None, rng)?.0);
    };
    let (x, y) = mi.regression_data(batch);
    let (mut scoring, mut regression) = mi.split();
    let (steps, loss) = rayon::join(
        || -> Result<_, NnError> {
            let (stats, policy) =
                sac_steps(nets, opts, cfg, batch, terms, Some(&mut scoring), rng)?;
            let target = nets.sample_with(scoring.target_actor, &batch.obs, rng)?;
            let target_info = scoring.info_gain(&batch.obs, &target.action)?;
            Ok((stats, policy, target_info))
        },
        || regression.gradient(&x, &y),
    );
    let (mut stats, policy, target_info) = steps?;
    mi.step()?;
    mi.trade_off(&policy.info_gain, &target_info)?;
    mi.follow_actor(&nets.actor_params, cfg.tau);
    stats.info = InfoStats {
        intrinsic_reward: mean(&policy.bonus),
        info_gain: mean(&policy.info_gain),
        disagreement: policy.disagreement,
        ensemble_loss: loss?,
    };
    Ok(stats)
}

/// SAC's own steps on a batch: critics, actor, temperature (baseline only), targets; with
/// MaxInfoSAC's bonus when given, whose view of the actor's actions it also returns.
fn sac_steps(
    nets: &mut SacNets,
    opts: &mut SacOptimizers,
    cfg: &SacConfig,
    batch: &Batch,
    terms: &SacTerms,
    mut maxinfo: Option<&mut Scoring>,
    rng: &mut impl Rng,
) -> Result<(SacStats, PolicyInfo), NnError> {
    let (critic_loss, mean_q) = critic_step(
        nets,
        &mut opts.critic,
        cfg,
        batch,
        terms,
        maxinfo.as_deref_mut(),
        rng,
    )?;
    let actor = actor_step(nets, &mut opts.actor, batch, terms, maxinfo, rng)?;
    if terms.use_temperature && terms.tune_temperature {
        temperature_step(
            nets,
            &mut opts.temperature,
            &actor.log_prob,
            terms.target_entropy,
        )?;
    }
    soft_update(nets, cfg.tau);
    let stats = SacStats {
        critic_loss,
        actor_loss: actor.loss,
        temperature: alpha(nets, terms),
        mean_q,
        entropy: -mean(&actor.log_prob),
        sigma_mean: actor.sigma_mean,
        info: InfoStats::default(),
    };
    Ok((stats, actor.info.unwrap_or_default()))
}

fn mean(v: &[f32]) -> f64 {
    v.iter().map(|&x| x as f64).sum::<f64>() / v.len().max(1) as f64
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::central_difference;
    use rand::SeedableRng;
    use rand_pcg::Pcg64;

    #[test]
    fn clipping_follows_table_5_and_zero_turns_it_off() {
        let c = SacConfig::default();
        assert_eq!(
            (c.max_grad_norm(false), c.max_grad_norm(true)),
            (None, Some(1.0))
        );
        let off = SacConfig {
            max_grad_norm: Some(0.0),
            ..SacConfig::default()
        };
        assert_eq!(off.max_grad_norm(true), None);
        let set = SacConfig {
            max_grad_norm: Some(0.5),
            ..SacConfig::default()
        };
        assert_eq!(set.max_grad_norm(false), Some(0.5));
        assert!(off.problems().is_empty());
    }

    fn small() -> SacConfig {
        SacConfig {
            actor_hidden: vec![16],
            critic_hidden: vec![16],
            activation: Activation::Tanh,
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

    fn baseline_terms() -> SacTerms {
        SacTerms {
            sigma_lb: 0.0,
            use_temperature: true,
            tune_temperature: true,
            alpha_mean: 0.0,
            target_entropy: -1.0,
            max_grad_norm: None,
        }
    }

    #[test]
    fn targets_move_only_by_polyak_averaging() {
        let mut rng = Pcg64::seed_from_u64(1);
        let cfg = small();
        let mut nets = SacNets::new(3, 1, &cfg, &mut rng).unwrap();
        let mut opts = SacOptimizers::new(&nets, &cfg, false);
        assert_eq!(nets.critic_params, nets.target_params);
        let terms = baseline_terms();
        let before = nets.target_params.clone();
        let b = batch(&mut rng, 32);
        critic_step(
            &mut nets,
            &mut opts.critic,
            &cfg,
            &b,
            &terms,
            None,
            &mut rng,
        )
        .unwrap();
        actor_step(&mut nets, &mut opts.actor, &b, &terms, None, &mut rng).unwrap();
        assert_eq!(
            nets.target_params, before,
            "only the soft update writes targets"
        );
        let online = nets.critic_params.clone();
        assert_ne!(online, before, "the critic step moved the online critics");
        soft_update(&mut nets, 0.005);
        for ((t, o), b) in nets.target_params.iter().zip(&online).zip(&before) {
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
            let mut rng = Pcg64::seed_from_u64(5);
            let mut nets = SacNets::new(3, 1, &cfg, &mut rng).unwrap();
            nets.log_alpha = log_alpha;
            let mut opts = SacOptimizers::new(&nets, &cfg, true);
            let mut sigmas = Vec::new();
            for _ in 0..5 {
                let b = batch(&mut rng, 64);
                let s = update(&mut nets, &mut opts, &cfg, &b, &terms, None, &mut rng).unwrap();
                let sample = nets.sample(&b.obs, terms.sigma_lb, &mut rng).unwrap();
                sigmas.extend(sample.sigma);
                assert_eq!(s.temperature, 0.0);
            }
            (nets.actor_params, nets.critic_params, sigmas)
        };
        let (a1, c1, s1) = run(0.0);
        let (a2, c2, _) = run(9.0);
        assert!(s1.iter().all(|&s| s >= 0.7 - 1e-6), "sigma under the floor");
        assert_eq!(a1, a2);
        assert_eq!(c1, c2);
    }

    /// The whole actor loss, through the squashed head, both critics' input gradients and
    /// their minimum, the GAGE floor and the mean penalty, and MaxInfoSAC's bonus through
    /// the ensemble, against difference quotients in the actor's parameters (the noise
    /// fixed by reseeding).
    #[test]
    fn actor_gradient_matches_finite_differences() {
        let cfg = small();
        let gage = SacTerms {
            sigma_lb: 0.5,
            use_temperature: false,
            alpha_mean: 0.3,
            ..baseline_terms()
        };
        for (terms, with_maxinfo) in [
            (baseline_terms(), false),
            (gage, false),
            (baseline_terms(), true),
        ] {
            let mut rng = Pcg64::seed_from_u64(9);
            let mut nets = SacNets::new(3, 2, &cfg, &mut rng).unwrap();
            nets.log_alpha = 0.4f32.ln();
            let b = Batch {
                actions: vec![0.0; 2 * 24],
                ..batch(&mut rng, 24)
            };
            let mut maxinfo = with_maxinfo.then(|| {
                let params = crate::rl::maxinfo::MaxInfoParams {
                    ensemble_size: 3,
                    ensemble_hidden: vec![8],
                    initial_temperature: 0.7,
                    ..Default::default()
                };
                let mut mi =
                    MaxInfo::new(&params, 3, 2, 0.5, &nets.actor_params, &mut rng).unwrap();
                // Trained statistics, so the normalizations' slopes count.
                let moved = Batch {
                    actions: b.obs.iter().step_by(3).flat_map(|&x| [x, -x]).collect(),
                    ..batch(&mut rng, 24)
                };
                mi.train(&moved).unwrap();
                mi.trade_off(&[3.0, 5.0, 4.0], &[4.5, 2.0]).unwrap();
                mi
            });
            let mut scoring = maxinfo.as_mut().map(MaxInfo::scoring);
            let mut grads = vec![0.0; nets.actor_params.len()];
            actor_gradient(
                &mut nets,
                &b,
                &terms,
                scoring.as_mut(),
                &mut Pcg64::seed_from_u64(3),
                &mut grads,
            )
            .unwrap();
            let params = nets.actor_params.clone();
            let mut loss = |p: &[f32]| {
                nets.actor_params = p.to_vec();
                let mut g = vec![0.0; p.len()];
                let rng = &mut Pcg64::seed_from_u64(3);
                actor_gradient(&mut nets, &b, &terms, scoring.as_mut(), rng, &mut g)
                    .unwrap()
                    .loss
            };
            for i in (0..params.len()).step_by(7) {
                let fd = central_difference(&mut loss, &params, i, 3e-3);
                assert!(
                    (grads[i] as f64 - fd).abs() < 5e-3 * fd.abs().max(0.05),
                    "floor {}, maxinfo {with_maxinfo}: param {i}: {} vs {fd}",
                    terms.sigma_lb,
                    grads[i]
                );
            }
        }
    }

    /// L = -log alpha (mean log pi + H_target): an entropy estimate -mean log pi above the
    /// target lowers alpha, one below raises it, by lr on Adam's first step.
    #[test]
    fn temperature_moves_towards_the_target_entropy() {
        let cfg = small();
        for (log_probs, target, direction) in [([0.0, 1.0], -1.0, -1.0), ([2.0, 2.0], 0.0, 1.0)] {
            let mut nets = SacNets::new(3, 1, &cfg, &mut Pcg64::seed_from_u64(2)).unwrap();
            assert_eq!(nets.log_alpha, 0.0);
            let mut opt = Adam::new(1, 0.1);
            temperature_step(&mut nets, &mut opt, &log_probs, target).unwrap();
            assert!(
                (nets.log_alpha - 0.1 * direction).abs() < 1e-5,
                "{}",
                nets.log_alpha
            );
        }
    }
}
