//! MaxInfoSAC (Sukhija et al., "MaxInfoRL", 2025) with the behaviour of the authors'
//! Stable-Baselines3 code, the implementation the GAGE paper compares against (its
//! section 4.1 starts SAC-GAGE from it).
//!
//! An ensemble of K dynamics models f_k(s, a) -> (s' - s, r), each trained by regression
//! on the replay buffer's transitions (inputs and targets normalized by running
//! statistics), measures how much a transition would teach about the dynamics by how
//! much its members disagree. With sigma_j^2(s, a) the variance over the members of
//! output j, the information gain is
//!
//!   I(s, a) = mean over the output groups G of mean_{j in G} log(1 + sigma_j^2 / eps)
//!
//! (groups: the state change, and the reward; eps = 1e-6, the code's aleatoric floor on
//! normalized outputs). I is standardized by its running mean and sd (I_n) and enters
//! the soft value beside the entropy, with a temperature beta of its own:
//!
//!   y    = r + gamma (1 - d) (min_k Q'_k(s', a') - alpha log pi(a'|s') + c beta I_n(s', a'))
//!   L_pi = mean(alpha log pi(a|s) - c beta I_n(s, a) - min_k Q_k(s, a)),   a ~ pi(.|s)
//!
//! where c is the task's reward scale: MaxInfoRL's control suite pays rewards of order 1
//! per step, the catalog's tasks pay theirs times the control dt (as RND's weight is
//! scaled here), so a bonus in the reference's proportion to the reward needs c. Without
//! it pendulum's bonus (O(1) per step against rewards of at most 0.05) drowns the task.
//!
//! so the twin critics learn the value of extrinsic reward plus information, and the
//! actor's gradient reaches I through the sampled action. beta is tuned so that the
//! policy's actions stay as informative as those of a Polyak-averaged target policy pi'
//! (the code's automatic trade-off): L_beta = log beta mean(I_n(s, a) - I_n(s, a°)),
//! a ~ pi, a° ~ pi'. alpha keeps SAC-v2's tuning towards the target entropy.
//!
//! Defaults: the paper's table 5 where it gives them (ensemble and information-gain
//! temperature learning rates 5e-4), the authors' code for the rest (5 members, two ReLU
//! layers of 256 each, beta starting at 1, rewards learned, I standardized).

use rand::Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::normalizer::{self, Normalizer};
use super::replay::{side_by_side, Batch};
use crate::nn::{Activation, Adam, Mlp, NamedTensor, NnError, PARALLEL_WORK};
use crate::validate::Checks;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MaxInfoParams {
    /// Members of the dynamics ensemble (at least 2: I is a variance over them).
    pub ensemble_size: usize,
    /// Hidden layers of each member, ReLU.
    pub ensemble_hidden: Vec<usize>,
    /// The ensemble's Adam learning rate (table 5: 5e-4).
    pub learning_rate: f64,
    /// Learning rate of log beta (table 5: 5e-4).
    pub temperature_lr: f64,
    /// beta before any tuning.
    pub initial_temperature: f64,
    /// A fixed beta instead of the automatic trade-off.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub temperature: Option<f64>,
    /// Predict the reward besides the state change, and count its disagreement.
    pub learn_rewards: bool,
    /// Standardize I by its running mean and sd.
    pub normalize_info_gain: bool,
}

impl Default for MaxInfoParams {
    fn default() -> Self {
        Self {
            ensemble_size: 5,
            ensemble_hidden: vec![256, 256],
            learning_rate: 5e-4,
            temperature_lr: 5e-4,
            initial_temperature: 1.0,
            temperature: None,
            learn_rewards: true,
            normalize_info_gain: true,
        }
    }
}

impl MaxInfoParams {
    /// Field-level problems, as (field under `exploration`, reason).
    pub fn problems(&self) -> Vec<(String, String)> {
        let mut c = Checks::default();
        c.require(
            (2..=32).contains(&self.ensemble_size),
            "ensemble_size",
            "must be in 2..=32 (the information gain is a variance over the members)",
        );
        c.layers("ensemble_hidden", &self.ensemble_hidden);
        c.positive("learning_rate", self.learning_rate);
        c.positive("temperature_lr", self.temperature_lr);
        c.positive("initial_temperature", self.initial_temperature);
        if let Some(beta) = self.temperature {
            c.non_negative("temperature", beta);
        }
        c.problems
    }

    /// Outputs of a member: the state change, then the reward when learned.
    fn outputs(&self, obs_dim: usize) -> usize {
        obs_dim + self.learn_rewards as usize
    }

    /// The parameters of the whole ensemble, for the cost estimate.
    pub fn parameter_count(&self, obs_dim: usize, action_dim: usize) -> usize {
        let mut sizes = vec![obs_dim + action_dim];
        sizes.extend_from_slice(&self.ensemble_hidden);
        sizes.push(self.outputs(obs_dim));
        let member: usize = sizes.windows(2).map(|w| (w[0] + 1) * w[1]).sum();
        self.ensemble_size * member
    }
}

/// The code's aleatoric floor: I = log(eps + sigma^2) - log(eps) on normalized outputs.
const ALEATORIC_VAR: f32 = 1e-6;

/// K networks of one shape, their parameters in one buffer (member k's at [k n, (k + 1)
/// n)), run side by side. Each keeps what its backward pass needs.
struct Members {
    nets: Vec<Mlp>,
    /// Inputs and outputs of one member.
    inputs: usize,
    outputs: usize,
}

impl Members {
    /// Each member's outputs on `x` under `params`.
    fn forward(&mut self, params: &[f32], x: &[f32]) -> Result<Vec<Vec<f32>>, NnError> {
        let rows = x.len() / self.inputs;
        let n = params.len() / self.nets.len();
        let mut outs = vec![vec![0.0; rows * self.outputs]; self.nets.len()];
        let jobs: Vec<_> = self
            .nets
            .iter_mut()
            .zip(params.chunks(n))
            .zip(outs.iter_mut())
            .collect();
        each(rows * params.len(), jobs, |((m, p), y)| m.forward(p, x, y))?;
        Ok(outs)
    }

    /// Backward through each member's last forward pass from dL/d(outputs[k]): parameter
    /// gradients into `grads` when given (laid out like the parameters), and dL/d(input)
    /// summed over the members when `inputs` (else an empty vector).
    fn backward(
        &mut self,
        params: &[f32],
        douts: &[Vec<f32>],
        grads: Option<&mut [f32]>,
        inputs: bool,
    ) -> Result<Vec<f32>, NnError> {
        let k = self.nets.len();
        let n = params.len() / k;
        let rows = douts[0].len() / self.outputs;
        let width = if inputs { rows * self.inputs } else { 0 };
        let mut dxs = vec![vec![0.0; width]; k];
        let grads: Vec<Option<&mut [f32]>> = match grads {
            Some(g) => g.chunks_mut(n).map(Some).collect(),
            None => (0..k).map(|_| None).collect(),
        };
        let jobs: Vec<_> = self
            .nets
            .iter_mut()
            .zip(params.chunks(n))
            .zip(douts)
            .zip(grads)
            .zip(dxs.iter_mut())
            .collect();
        each(rows * params.len(), jobs, |((((m, p), dy), g), dx)| {
            m.backward(p, dy, g, inputs.then_some(dx.as_mut_slice()))
        })?;
        let mut sum = vec![0.0; width];
        for dx in &dxs {
            for (s, d) in sum.iter_mut().zip(dx) {
                *s += d;
            }
        }
        Ok(sum)
    }
}

/// The ensemble, its optimizer and normalizers, the information-gain temperature and the
/// target policy's parameters.
pub struct MaxInfo {
    pub params: MaxInfoParams,
    /// The task's reward scale, c above.
    reward_scale: f64,
    obs_dim: usize,
    action_dim: usize,
    /// The members for the bonus passes and for the regression step: two sets of
    /// workspaces over the same parameters, so that the two can run at once.
    scorer: Members,
    learner: Members,
    pub ensemble_params: Vec<f32>,
    grads: Vec<f32>,
    pub opt: Adam,
    /// Running statistics of the members' inputs (s, a) and targets (s' - s, r).
    pub input_norm: Normalizer,
    pub output_norm: Normalizer,
    /// Running statistics of I, for I_n.
    pub info_norm: Normalizer,
    /// log beta, tuned unless `params.temperature` fixes beta.
    pub log_beta: f32,
    pub beta_opt: Adam,
    /// pi', laid out like the actor's parameters; only [`MaxInfo::follow_actor`] writes it.
    pub target_actor: Vec<f32>,
    /// The weight of each output in I and in the loss: 1 / (groups x group size).
    output_weights: Vec<f32>,
}

/// What the policy's actions looked like to the ensemble in one actor step.
#[derive(Clone, Debug, Default)]
pub struct PolicyInfo {
    /// I(s, a) per row, raw.
    pub info_gain: Vec<f32>,
    /// c beta I_n(s, a) per row: the bonus the actor maximized.
    pub bonus: Vec<f32>,
    /// Mean over rows and outputs of the members' sd (normalized outputs).
    pub disagreement: f64,
}

/// The bonus passes' view of a [`MaxInfo`]: its scoring members, and read-only the
/// parameters, statistics and temperature, borrowed apart from the regression step.
pub struct Scoring<'a> {
    members: &'a mut Members,
    params: &'a [f32],
    input_norm: &'a Normalizer,
    info_norm: &'a Normalizer,
    output_weights: &'a [f32],
    /// c beta.
    weight: f32,
    normalize_info_gain: bool,
    obs_dim: usize,
    action_dim: usize,
    /// pi''s parameters.
    pub target_actor: &'a [f32],
}

/// The regression step's view of a [`MaxInfo`]: its learning members and gradient
/// buffer, and read-only the parameters.
pub struct Regression<'a> {
    members: &'a mut Members,
    params: &'a [f32],
    grads: &'a mut [f32],
    output_weights: &'a [f32],
}

impl MaxInfo {
    /// An ensemble for `obs_dim` observations and `action_dim` actions of a task whose
    /// rewards are scaled by `reward_scale`, initialized from `rng` (torch's Linear
    /// initialization, member after member); pi' starts as a copy of the actor.
    pub fn new(
        params: &MaxInfoParams,
        obs_dim: usize,
        action_dim: usize,
        reward_scale: f64,
        actor_params: &[f32],
        rng: &mut impl Rng,
    ) -> Result<Self, NnError> {
        let outputs = params.outputs(obs_dim);
        let mut sizes = vec![obs_dim + action_dim];
        sizes.extend_from_slice(&params.ensemble_hidden);
        sizes.push(outputs);
        let members = || -> Result<Members, NnError> {
            Ok(Members {
                nets: (0..params.ensemble_size)
                    .map(|_| Mlp::new(&sizes, Activation::Relu))
                    .collect::<Result<Vec<_>, _>>()?,
                inputs: obs_dim + action_dim,
                outputs,
            })
        };
        let (scorer, learner) = (members()?, members()?);
        let n = scorer.nets.first().map_or(0, Mlp::param_count);
        let mut ensemble_params = vec![0.0; n * scorer.nets.len()];
        for (m, p) in scorer.nets.iter().zip(ensemble_params.chunks_mut(n.max(1))) {
            m.init(p, rng)?;
        }
        let groups = 1 + params.learn_rewards as usize;
        let mut output_weights = vec![1.0 / (groups * obs_dim) as f32; obs_dim];
        if params.learn_rewards {
            output_weights.push(1.0 / groups as f32);
        }
        Ok(Self {
            reward_scale,
            obs_dim,
            action_dim,
            scorer,
            learner,
            grads: vec![0.0; ensemble_params.len()],
            opt: Adam::new(ensemble_params.len(), params.learning_rate),
            ensemble_params,
            input_norm: Normalizer::new(obs_dim + action_dim),
            output_norm: Normalizer::new(outputs),
            info_norm: Normalizer::new(1),
            log_beta: params.initial_temperature.ln() as f32,
            beta_opt: Adam::new(1, params.temperature_lr),
            target_actor: actor_params.to_vec(),
            output_weights,
            params: params.clone(),
        })
    }

    /// beta now.
    pub fn beta(&self) -> f64 {
        self.params
            .temperature
            .unwrap_or_else(|| (self.log_beta as f64).exp())
    }

    /// The bonus passes' view.
    pub fn scoring(&mut self) -> Scoring<'_> {
        self.split().0
    }

    /// The bonus passes' and the regression step's views, borrowed apart.
    pub fn split(&mut self) -> (Scoring<'_>, Regression<'_>) {
        let weight = (self.reward_scale * self.beta()) as f32;
        (
            Scoring {
                members: &mut self.scorer,
                params: &self.ensemble_params,
                input_norm: &self.input_norm,
                info_norm: &self.info_norm,
                output_weights: &self.output_weights,
                weight,
                normalize_info_gain: self.params.normalize_info_gain,
                obs_dim: self.obs_dim,
                action_dim: self.action_dim,
                target_actor: &self.target_actor,
            },
            Regression {
                members: &mut self.learner,
                params: &self.ensemble_params,
                grads: &mut self.grads,
                output_weights: &self.output_weights,
            },
        )
    }

    /// dI_n / dI.
    fn standardize_slope(info_norm: &Normalizer, normalize: bool) -> f32 {
        if normalize {
            (1.0 / (info_norm.var[0].sqrt() + normalizer::EPS)) as f32
        } else {
            1.0
        }
    }

    /// The automatic trade-off, from the information gains of the policy's and of the
    /// target policy's actions on the same states: folds both into I's statistics, then
    /// one Adam step on log beta along dL_beta/dlog beta = mean(I_n(s, a) - I_n(s, a°)).
    pub fn trade_off(&mut self, policy: &[f32], target: &[f32]) -> Result<(), NnError> {
        let normalize = self.params.normalize_info_gain;
        if normalize {
            self.info_norm.update(policy);
            self.info_norm.update(target);
        }
        if self.params.temperature.is_some() {
            return Ok(());
        }
        let mean = |v: &[f32]| v.iter().map(|&x| x as f64).sum::<f64>() / v.len().max(1) as f64;
        let slope = Self::standardize_slope(&self.info_norm, normalize) as f64;
        let grad = [((mean(policy) - mean(target)) * slope) as f32];
        let mut param = [self.log_beta];
        self.beta_opt.step_clipped(&mut param, &grad, None)?;
        self.log_beta = param[0];
        Ok(())
    }

    /// One regression step of every member on a batch of transitions: the statistics
    /// take in the batch, then one Adam step on [`Regression::gradient`]'s loss. Returns
    /// the loss.
    pub fn train(&mut self, batch: &Batch) -> Result<f64, NnError> {
        let (x, y) = self.regression_data(batch);
        let loss = self.split().1.gradient(&x, &y)?;
        self.step()?;
        Ok(loss)
    }

    /// The members' normalized inputs (s, a) and targets (s' - s, r) of a batch, after
    /// folding the batch into their statistics (the code updates them first thing in
    /// each training round).
    pub fn regression_data(&mut self, batch: &Batch) -> (Vec<f32>, Vec<f32>) {
        let (od, ad) = (self.obs_dim, self.action_dim);
        let raw = side_by_side(&batch.obs, od, &batch.actions, ad);
        self.input_norm.update(&raw);
        let mut x = raw.clone();
        self.input_norm.apply(&raw, &mut x);
        let mut labels = Vec::with_capacity(batch.rewards.len() * self.output_weights.len());
        for ((s, s_next), r) in batch
            .obs
            .chunks(od)
            .zip(batch.next_obs.chunks(od))
            .zip(&batch.rewards)
        {
            labels.extend(s_next.iter().zip(s).map(|(n, s)| n - s));
            if self.params.learn_rewards {
                labels.push(*r);
            }
        }
        self.output_norm.update(&labels);
        let mut y = labels.clone();
        self.output_norm.apply(&labels, &mut y);
        (x, y)
    }

    /// One Adam step of the members along the gradient [`Regression::gradient`] left.
    pub fn step(&mut self) -> Result<(), NnError> {
        self.opt
            .step_clipped(&mut self.ensemble_params, &self.grads, None)?;
        Ok(())
    }

    /// pi' <- tau pi + (1 - tau) pi', with the critics' targets.
    pub fn follow_actor(&mut self, actor: &[f32], tau: f64) {
        let tau = tau as f32;
        for (t, &a) in self.target_actor.iter_mut().zip(actor) {
            *t = a * tau + *t * (1.0 - tau);
        }
    }

    /// The members (`maxinfo.ensemble.{k}.*`), their Adam moments (`maxinfo.adam.m.*`,
    /// `.v.*`), log beta and its moments, for checkpoints.
    pub fn named(&self) -> Result<Vec<NamedTensor>, NnError> {
        let (m, v) = self.opt.moments();
        let (bm, bv) = self.beta_opt.moments();
        let mut t = Vec::new();
        for (prefix, buf) in [
            ("maxinfo.ensemble", &self.ensemble_params[..]),
            ("maxinfo.adam.m.ensemble", m),
            ("maxinfo.adam.v.ensemble", v),
        ] {
            let n = buf.len() / self.scorer.nets.len();
            for (k, (net, b)) in self.scorer.nets.iter().zip(buf.chunks(n)).enumerate() {
                t.extend(net.to_named(&format!("{prefix}.{k}"), b)?);
            }
        }
        for (name, value) in [
            ("maxinfo.log_beta", self.log_beta),
            ("maxinfo.adam.m.log_beta", bm[0]),
            ("maxinfo.adam.v.log_beta", bv[0]),
        ] {
            t.push(NamedTensor {
                name: name.into(),
                shape: vec![1],
                data: vec![value],
            });
        }
        Ok(t)
    }

    /// Reads back what [`MaxInfo::named`] wrote.
    pub fn load_named(&mut self, tensors: &[NamedTensor]) -> Result<(), NnError> {
        let n = self.ensemble_params.len() / self.scorer.nets.len();
        let (m, v) = self.opt.moments_mut();
        for (prefix, buf) in [
            ("maxinfo.ensemble", &mut self.ensemble_params[..]),
            ("maxinfo.adam.m.ensemble", m),
            ("maxinfo.adam.v.ensemble", v),
        ] {
            for (k, (net, b)) in self.scorer.nets.iter().zip(buf.chunks_mut(n)).enumerate() {
                net.load_named(&format!("{prefix}.{k}"), tensors, b)?;
            }
        }
        let (bm, bv) = self.beta_opt.moments_mut();
        let one = |name: &str, out: &mut [f32]| crate::nn::load_tensor(tensors, name, &[1], out);
        let mut beta = [0.0];
        one("maxinfo.log_beta", &mut beta)?;
        self.log_beta = beta[0];
        one("maxinfo.adam.m.log_beta", bm)?;
        one("maxinfo.adam.v.log_beta", bv)
    }
}

impl Scoring<'_> {
    /// The members' inputs: (s, a) side by side, normalized.
    fn inputs(&self, obs: &[f32], actions: &[f32]) -> Vec<f32> {
        let raw = side_by_side(obs, self.obs_dim, actions, self.action_dim);
        let mut x = raw.clone();
        self.input_norm.apply(&raw, &mut x);
        x
    }

    /// I_n of raw information gains: standardized when asked.
    fn standardize(&self, raw: &[f32]) -> Vec<f32> {
        let mut out = raw.to_vec();
        if self.normalize_info_gain {
            self.info_norm.apply(raw, &mut out);
        }
        out
    }

    /// I(s, a) per row, raw.
    pub fn info_gain(&mut self, obs: &[f32], actions: &[f32]) -> Result<Vec<f32>, NnError> {
        let x = self.inputs(obs, actions);
        let outs = self.members.forward(self.params, &x)?;
        Ok(Spread::new(&outs).info_gain(self.output_weights))
    }

    /// c beta I_n(s, a) per row: the bonus in the critics' target.
    pub fn bonus(&mut self, obs: &[f32], actions: &[f32]) -> Result<Vec<f32>, NnError> {
        let raw = self.info_gain(obs, actions)?;
        let w = self.weight;
        Ok(self.standardize(&raw).iter().map(|i| w * i).collect())
    }

    /// The bonus c beta I_n(s, a) of the actor's actions, and `dbonus` x its gradient in
    /// the actions added into `daction` (through the members and the input
    /// normalization).
    pub fn actor_bonus(
        &mut self,
        obs: &[f32],
        actions: &[f32],
        dbonus: f32,
        daction: &mut [f32],
    ) -> Result<PolicyInfo, NnError> {
        let (od, ad) = (self.obs_dim, self.action_dim);
        let x = self.inputs(obs, actions);
        let outs = self.members.forward(self.params, &x)?;
        let spread = Spread::new(&outs);
        let raw = spread.info_gain(self.output_weights);
        let slope = MaxInfo::standardize_slope(self.info_norm, self.normalize_info_gain);
        let d_info = vec![dbonus * self.weight * slope; raw.len()];
        let douts = spread.info_gain_grad(self.output_weights, &d_info);
        let dx = self.members.backward(self.params, &douts, None, true)?;
        // x = (s - mean) / (sd + EPS): da = dx / (sd + EPS) on the action columns.
        let slopes: Vec<f32> = (0..ad)
            .map(|j| (1.0 / (self.input_norm.var[od + j].sqrt() + normalizer::EPS)) as f32)
            .collect();
        for (da, row) in daction.chunks_mut(ad).zip(dx.chunks(od + ad)) {
            for j in 0..ad {
                da[j] += row[od + j] * slopes[j];
            }
        }
        let w = self.weight;
        let bonus = self.standardize(&raw).iter().map(|i| w * i).collect();
        Ok(PolicyInfo {
            disagreement: spread.mean_sd(),
            info_gain: raw,
            bonus,
        })
    }
}

impl Regression<'_> {
    /// L = mean over the output groups of the mean squared error over rows, outputs and
    /// members, sum_{k,i,j} w_j (mu_kij - y_ij)^2 / (rows K), on normalized inputs `x`
    /// and targets `y`; its gradient into the gradient buffer. Returns L.
    pub fn gradient(&mut self, x: &[f32], y: &[f32]) -> Result<f64, NnError> {
        let d = self.output_weights.len();
        let outs = self.members.forward(self.params, x)?;
        let n = (outs.len() * y.len() / d) as f32;
        let mut loss = 0.0f64;
        // dL/dmu_kij = 2 w_j (mu_kij - y_ij) / (rows K)
        let douts: Vec<Vec<f32>> = outs
            .iter()
            .map(|out| {
                out.iter()
                    .zip(y)
                    .enumerate()
                    .map(|(idx, (&mu, &t))| {
                        let (w, e) = (self.output_weights[idx % d], mu - t);
                        loss += (w * e * e / n) as f64;
                        2.0 * w * e / n
                    })
                    .collect()
            })
            .collect();
        self.members
            .backward(self.params, &douts, Some(self.grads), false)?;
        Ok(loss)
    }
}

/// Runs `f` over the jobs on the rayon pool when there is enough work (see
/// [`PARALLEL_WORK`]), else in order; each job's arithmetic is the same either way.
fn each<T: Send>(
    work: usize,
    jobs: Vec<T>,
    f: impl Fn(T) -> Result<(), NnError> + Send + Sync,
) -> Result<(), NnError> {
    if work >= PARALLEL_WORK {
        jobs.into_par_iter().try_for_each(f)
    } else {
        jobs.into_iter().try_for_each(f)
    }
}

/// The members' outputs (`outs[k]`: rows x D) with, for every entry, the mean over the
/// members and the unbiased variance over them (the code's `std` over the ensemble axis,
/// squared): what the information gain, its gradient and the disagreement all read,
/// computed once.
struct Spread<'a> {
    outs: &'a [Vec<f32>],
    mean: Vec<f32>,
    var: Vec<f32>,
}

impl<'a> Spread<'a> {
    fn new(outs: &'a [Vec<f32>]) -> Self {
        let k = outs.len() as f32;
        let (mean, var) = (0..outs[0].len())
            .map(|idx| {
                let mean = outs.iter().map(|o| o[idx]).sum::<f32>() / k;
                let var = outs.iter().map(|o| (o[idx] - mean).powi(2)).sum::<f32>() / (k - 1.0);
                (mean, var)
            })
            .unzip();
        Self { outs, mean, var }
    }

    /// I per row: sum_j w_j log(1 + sigma_j^2 / eps), with w_j the output's weight (its
    /// group's mean, then the mean over groups).
    fn info_gain(&self, weights: &[f32]) -> Vec<f32> {
        self.var
            .chunks(weights.len())
            .map(|row| {
                row.iter()
                    .zip(weights)
                    .map(|(v, w)| w * (v / ALEATORIC_VAR).ln_1p())
                    .sum()
            })
            .collect()
    }

    /// dL/d(outs[k]) from dL/dI per row: dI/dmu_kj = w_j 2 (mu_kj - mean_j) / ((K - 1)
    /// (eps + sigma_j^2)).
    fn info_gain_grad(&self, weights: &[f32], d_info: &[f32]) -> Vec<Vec<f32>> {
        let d = weights.len();
        let k = self.outs.len() as f32;
        let c: Vec<f32> = (0..self.var.len())
            .map(|idx| {
                let (row, j) = (idx / d, idx % d);
                d_info[row] * weights[j] * 2.0 / ((k - 1.0) * (ALEATORIC_VAR + self.var[idx]))
            })
            .collect();
        self.outs
            .iter()
            .map(|out| {
                out.iter()
                    .zip(&self.mean)
                    .zip(&c)
                    .map(|((o, m), c)| c * (o - m))
                    .collect()
            })
            .collect()
    }

    /// The members' sd, averaged over rows and outputs.
    fn mean_sd(&self) -> f64 {
        let sum: f64 = self.var.iter().map(|v| v.sqrt() as f64).sum();
        sum / self.var.len().max(1) as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::central_difference;
    use rand::SeedableRng;
    use rand_pcg::Pcg64;

    fn small() -> MaxInfoParams {
        MaxInfoParams {
            ensemble_hidden: vec![32, 32],
            ..MaxInfoParams::default()
        }
    }

    /// Transitions of a smooth system, s' = s + 0.1 (sin s_0 + a, s_0 a), r = s_0 - a^2,
    /// with states and actions drawn around `centre`.
    fn transitions(rng: &mut Pcg64, rows: usize, centre: f32) -> Batch {
        let mut b = Batch {
            obs: Vec::new(),
            actions: Vec::new(),
            rewards: Vec::new(),
            next_obs: Vec::new(),
            terminated: vec![0.0; rows],
        };
        for _ in 0..rows {
            let s = [
                centre + rng.random_range(-0.5..0.5),
                centre + rng.random_range(-0.5..0.5),
            ];
            let a: f32 = rng.random_range(-0.5..0.5);
            b.obs.extend(s);
            b.actions.push(a);
            b.next_obs
                .extend([s[0] + 0.1 * (s[0].sin() + a), s[1] + 0.1 * s[0] * a]);
            b.rewards.push(s[0] - a * a);
        }
        b
    }

    fn mean(v: &[f32]) -> f32 {
        v.iter().sum::<f32>() / v.len() as f32
    }

    /// The signal MaxInfoSAC rests on: where the members have been trained, they agree
    /// (the information gain falls), and where they have no data they still disagree.
    #[test]
    fn the_disagreement_falls_where_the_members_have_data() {
        let mut rng = Pcg64::seed_from_u64(11);
        let mut mi = MaxInfo::new(&small(), 2, 1, 1.0, &[], &mut rng).unwrap();
        let seen = transitions(&mut rng, 256, 0.0);
        let unseen = transitions(&mut rng, 256, 3.0);
        mi.train(&seen).unwrap();
        let before = mean(&mi.scoring().info_gain(&seen.obs, &seen.actions).unwrap());
        let mut last = f64::INFINITY;
        for _ in 0..1500 {
            last = mi.train(&transitions(&mut rng, 64, 0.0)).unwrap();
        }
        let after = mean(&mi.scoring().info_gain(&seen.obs, &seen.actions).unwrap());
        let elsewhere = mean(
            &mi.scoring()
                .info_gain(&unseen.obs, &unseen.actions)
                .unwrap(),
        );
        // I is a log-variance: a fall of 3 is a variance 20 times smaller.
        assert!(after < before - 3.0, "seen: {before} -> {after}");
        assert!(elsewhere > after + 3.0, "unseen {elsewhere}, seen {after}");
        assert!(last < 0.05, "final regression loss {last}");
    }

    /// The gradient of sum_i c_i I(s_i, a_i) in the actions, through the variance over
    /// the members, the members and the input normalization, against central differences.
    #[test]
    fn the_bonus_gradient_in_the_action_matches_central_differences() {
        let mut rng = Pcg64::seed_from_u64(4);
        let params = MaxInfoParams {
            ensemble_size: 3,
            ensemble_hidden: vec![8],
            ..MaxInfoParams::default()
        };
        let mut mi = MaxInfo::new(&params, 2, 1, 1.0, &[], &mut rng).unwrap();
        let b = transitions(&mut rng, 5, 0.0);
        // Statistics away from the identity, so the normalizations' slopes count.
        mi.train(&b).unwrap();
        mi.trade_off(&[1.0, 4.0, 2.0], &[0.5, 3.0]).unwrap();
        let bonus_sum = |mi: &mut MaxInfo, a: &[f32]| -> f64 {
            mi.scoring()
                .bonus(&b.obs, a)
                .unwrap()
                .iter()
                .map(|&x| x as f64)
                .sum()
        };
        let mut daction = vec![0.0; 5];
        let info = mi
            .scoring()
            .actor_bonus(&b.obs, &b.actions, 1.0, &mut daction)
            .unwrap();
        assert_eq!(info.bonus, mi.scoring().bonus(&b.obs, &b.actions).unwrap());
        for (i, &analytic) in daction.iter().enumerate() {
            let fd = central_difference(|a| bonus_sum(&mut mi, a), &b.actions, i, 1e-3);
            assert!(
                (analytic as f64 - fd).abs() < 5e-3 * fd.abs().max(0.1),
                "action {i}: {analytic} vs {fd}"
            );
        }
    }

    /// I and its gradient in the members' outputs against candle's autograd on the
    /// code's expressions: the unbiased variance over the ensemble axis, log(eps + var)
    /// - log(eps), the mean over each group's outputs, the mean over the groups.
    #[test]
    fn the_information_gain_matches_candle_autograd() -> candle_core::Result<()> {
        use candle_core::{Device, Tensor, Var, D};
        let mut rng = Pcg64::seed_from_u64(6);
        let (k, rows, od) = (5, 7, 3);
        let outs: Vec<Vec<f32>> = (0..k)
            .map(|_| crate::testing::random(&mut rng, rows * (od + 1), 0.5))
            .collect();
        let weights = [1.0 / 6.0, 1.0 / 6.0, 1.0 / 6.0, 0.5];
        let d_info = crate::testing::random(&mut rng, rows, 1.0);
        let spread = Spread::new(&outs);
        let got = spread.info_gain(&weights);
        let grads = spread.info_gain_grad(&weights, &d_info);
        let dev = Device::Cpu;
        let flat: Vec<f32> = outs.concat();
        let x = Var::from_slice(&flat, (k, rows, od + 1), &dev)?;
        let mean = x.mean_keepdim(0)?;
        let var = (x.broadcast_sub(&mean)?.sqr()?.sum(0)? / (k as f64 - 1.0))?;
        let gain = ((var + ALEATORIC_VAR as f64)?.log()? - (ALEATORIC_VAR as f64).ln())?;
        let state = gain.narrow(D::Minus1, 0, od)?.mean(D::Minus1)?;
        let reward = gain.narrow(D::Minus1, od, 1)?.squeeze(D::Minus1)?;
        let want = ((state + reward)? * 0.5)?;
        crate::testing::assert_close("I vs candle", &got, &want.to_vec1()?, 1e-4);
        let loss = (want * Tensor::from_slice(&d_info, rows, &dev)?)?.sum_all()?;
        let want_grads = loss.backward()?.get(&x).expect("grad").flatten_all()?;
        crate::testing::assert_close(
            "dI/d(outputs) vs candle",
            &grads.concat(),
            &want_grads.to_vec1()?,
            1e-4,
        );
        Ok(())
    }

    /// The regression loss's gradient in the members' parameters, against central
    /// differences.
    #[test]
    fn the_regression_gradient_matches_central_differences() {
        let mut rng = Pcg64::seed_from_u64(8);
        let params = MaxInfoParams {
            ensemble_size: 2,
            ensemble_hidden: vec![6],
            ..MaxInfoParams::default()
        };
        let mut mi = MaxInfo::new(&params, 2, 1, 1.0, &[], &mut rng).unwrap();
        let (x, y) = mi.regression_data(&transitions(&mut rng, 7, 0.5));
        mi.split().1.gradient(&x, &y).unwrap();
        let (start, analytic) = (mi.ensemble_params.clone(), mi.grads.clone());
        for i in (0..start.len()).step_by(5) {
            let fd = central_difference(
                |p| {
                    mi.ensemble_params = p.to_vec();
                    mi.split().1.gradient(&x, &y).unwrap()
                },
                &start,
                i,
                1e-3,
            );
            assert!(
                (analytic[i] as f64 - fd).abs() < 1e-2 * fd.abs().max(0.05),
                "parameter {i}: {} vs {fd}",
                analytic[i]
            );
        }
    }

    /// beta rises when the policy's actions are less informative than the target
    /// policy's, falls when they are more, and stays put when fixed.
    #[test]
    fn the_trade_off_moves_beta_against_the_information_gap() {
        for (policy, target, direction) in [
            ([1.0, 1.0], [2.0, 2.0], 1.0),
            ([3.0, 3.0], [2.0, 2.0], -1.0),
        ] {
            let mut rng = Pcg64::seed_from_u64(2);
            let mut mi = MaxInfo::new(&small(), 2, 1, 1.0, &[], &mut rng).unwrap();
            mi.beta_opt.lr = 0.1;
            assert_eq!(mi.log_beta, 0.0);
            mi.trade_off(&policy, &target).unwrap();
            assert!(
                (mi.log_beta - 0.1 * direction).abs() < 1e-5,
                "{}",
                mi.log_beta
            );
        }
        let fixed = MaxInfoParams {
            temperature: Some(0.3),
            ..small()
        };
        let mut mi = MaxInfo::new(&fixed, 2, 1, 1.0, &[], &mut Pcg64::seed_from_u64(2)).unwrap();
        mi.trade_off(&[1.0], &[5.0]).unwrap();
        assert_eq!(mi.beta(), 0.3);
    }

    #[test]
    fn bad_parameters_are_named() {
        let p = MaxInfoParams {
            ensemble_size: 1,
            ensemble_hidden: vec![],
            temperature: Some(-1.0),
            ..MaxInfoParams::default()
        };
        let fields: Vec<String> = p.problems().into_iter().map(|(f, _)| f).collect();
        assert_eq!(fields, ["ensemble_size", "ensemble_hidden", "temperature"]);
        assert!(MaxInfoParams::default().problems().is_empty());
    }
}
