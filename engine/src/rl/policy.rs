//! The actor-critic (rsl_rl `ActorCritic`): an MLP actor with either a Gaussian head with a
//! state-independent sigma parameter, or one categorical per action dimension; an MLP
//! critic; and the empirical observation normalizer, saved together.

use std::collections::HashMap;

use candle_core::{DType, Device, Result, Tensor, Var, D};
use candle_nn::VarMap;
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};

use super::gage;
use super::mlp::{insert, named_vars, Activation, Mlp};
use super::normalizer::Normalizer;

/// ln(2 pi) / 2
const HALF_LN_2PI: f32 = 0.918_938_5;

/// What the actor's output parameterizes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum HeadKind {
    Gaussian,
    Categorical { bins: usize },
}

/// The network sizes and initial sigma of a policy.
#[derive(Clone, Debug)]
pub struct PolicyShape {
    pub obs_dim: usize,
    pub action_dim: usize,
    pub head: HeadKind,
    pub actor_hidden: Vec<usize>,
    pub critic_hidden: Vec<usize>,
    pub activation: Activation,
    pub init_noise_std: f32,
}

pub struct ActorCritic {
    pub shape: PolicyShape,
    pub varmap: VarMap,
    actor: Mlp,
    critic: Mlp,
    /// The sigma parameter of a Gaussian head (rsl_rl v2.0.0 learns sigma, not log sigma).
    pub std: Option<Var>,
    pub normalizer: Option<Normalizer>,
    device: Device,
}

/// A batch evaluated under the current parameters, with gradients.
pub struct Evaluation {
    /// log pi(a|s), shape [B].
    pub log_prob: Tensor,
    /// Entropy of the (smoothed) distribution, shape [B].
    pub entropy: Tensor,
    /// V(s), shape [B].
    pub value: Tensor,
    /// Gaussian: the mean [B, A]; categorical: the smoothed probabilities [B, A, K].
    pub dist: Tensor,
    /// Categorical: the raw logits [B, A, K] (for the eq. 6 penalty).
    pub logits: Option<Tensor>,
}

impl ActorCritic {
    pub fn new(shape: PolicyShape, normalize: bool, rng: &mut impl Rng) -> Result<Self> {
        let device = Device::Cpu;
        let varmap = VarMap::new();
        let out = match shape.head {
            HeadKind::Gaussian => shape.action_dim,
            HeadKind::Categorical { bins } => shape.action_dim * bins,
        };
        let sizes = |hidden: &[usize], last: usize| {
            let mut s = vec![shape.obs_dim];
            s.extend_from_slice(hidden);
            s.push(last);
            s
        };
        let actor = Mlp::new(
            &varmap,
            "actor",
            &sizes(&shape.actor_hidden, out),
            shape.activation,
            rng,
            &device,
        )?;
        let critic = Mlp::new(
            &varmap,
            "critic",
            &sizes(&shape.critic_hidden, 1),
            shape.activation,
            rng,
            &device,
        )?;
        let std = match shape.head {
            HeadKind::Gaussian => {
                let v = Var::from_tensor(&Tensor::full(
                    shape.init_noise_std,
                    shape.action_dim,
                    &device,
                )?)?;
                insert(&varmap, "std".into(), v.clone());
                Some(v)
            }
            HeadKind::Categorical { .. } => None,
        };
        let normalizer = normalize.then(|| Normalizer::new(shape.obs_dim));
        Ok(Self {
            shape,
            varmap,
            actor,
            critic,
            std,
            normalizer,
            device,
        })
    }

    pub fn device(&self) -> &Device {
        &self.device
    }

    /// Observations as the networks see them (normalized when normalization is on).
    pub fn prepare(&self, obs: &[f32]) -> Vec<f32> {
        match &self.normalizer {
            Some(n) => {
                let mut out = vec![0.0; obs.len()];
                n.apply(obs, &mut out);
                out
            }
            None => obs.to_vec(),
        }
    }

    pub fn batch(&self, rows: &[f32]) -> Result<Tensor> {
        let b = rows.len() / self.shape.obs_dim;
        Tensor::from_slice(rows, (b, self.shape.obs_dim), &self.device)
    }

    /// The actor's output: Gaussian mean [B, A] or logits [B, A*K].
    pub fn actor_output(&self, obs: &Tensor) -> Result<Tensor> {
        self.actor.forward(obs)
    }

    /// V(s), shape [B].
    pub fn value(&self, obs: &Tensor) -> Result<Tensor> {
        self.critic.forward(obs)?.squeeze(D::Minus1)
    }

    /// The current sigma, one per action dimension.
    pub fn sigma(&self) -> Result<Vec<f32>> {
        match &self.std {
            Some(s) => s.as_tensor().to_vec1::<f32>(),
            None => Ok(vec![]),
        }
    }

    /// Raises sigma to at least `floor` in place (GAGE's clamp, algorithm 2 line 10).
    pub fn clamp_sigma(&self, floor: f32) -> Result<()> {
        if let Some(s) = &self.std {
            s.set(&s.as_tensor().maximum(floor)?)?;
        }
        Ok(())
    }

    /// log-probability, entropy and value of `actions` under the current parameters.
    /// `actions` is [B, A]: raw Gaussian samples, or bin indices (as f32) per dimension.
    /// `dz_lb` turns on action smoothing (algorithm 3) for categorical heads.
    pub fn evaluate(
        &self,
        obs: &Tensor,
        actions: &Tensor,
        dz_lb: Option<f64>,
    ) -> Result<Evaluation> {
        let out = self.actor_output(obs)?;
        let value = self.value(obs)?;
        match self.shape.head {
            HeadKind::Gaussian => {
                let std = self
                    .std
                    .as_ref()
                    .expect("a Gaussian head has a sigma parameter")
                    .as_tensor();
                let log_std = std.log()?;
                // log N(a; mu, sigma) = -((a - mu) / sigma)^2 / 2 - ln sigma - ln(2 pi) / 2
                let z = actions.sub(&out)?.broadcast_div(std)?;
                let log_prob = ((z.sqr()? * -0.5)?.broadcast_sub(&log_std)? - HALF_LN_2PI as f64)?
                    .sum(D::Minus1)?;
                // H = sum(ln sigma + (1 + ln 2 pi) / 2), the same for every state.
                let entropy = (log_std + (0.5 + HALF_LN_2PI as f64))?.sum_all()?;
                let entropy = entropy.broadcast_as(log_prob.shape())?.contiguous()?;
                Ok(Evaluation {
                    log_prob,
                    entropy,
                    value,
                    dist: out,
                    logits: None,
                })
            }
            HeadKind::Categorical { bins } => {
                let b = out.dim(0)?;
                let logits = out.reshape((b, self.shape.action_dim, bins))?;
                let scaled = match dz_lb {
                    Some(dz) => {
                        // tau = max(1, delta_z) / |delta_z,LB| (alg. 3): see gage::smoothing_temperature.
                        let range =
                            (logits.max_keepdim(D::Minus1)? - logits.min_keepdim(D::Minus1)?)?;
                        let tau = (range.maximum(1.0)? / dz.abs())?;
                        logits.broadcast_div(&tau)?
                    }
                    None => logits.clone(),
                };
                let log_p = candle_nn::ops::log_softmax(&scaled, D::Minus1)?;
                let p = log_p.exp()?;
                let idx = actions.to_dtype(DType::U32)?.unsqueeze(D::Minus1)?;
                let log_prob = log_p
                    .gather(&idx, D::Minus1)?
                    .squeeze(D::Minus1)?
                    .sum(D::Minus1)?;
                let entropy = (p.mul(&log_p)?.sum(D::Minus1)?.sum(D::Minus1)? * -1.0)?;
                Ok(Evaluation {
                    log_prob,
                    entropy,
                    value,
                    dist: p,
                    logits: Some(logits),
                })
            }
        }
    }

    /// Everything to save: weights, sigma, normalizer statistics.
    pub fn tensors(&self) -> Result<Vec<(String, Tensor)>> {
        let mut out: Vec<(String, Tensor)> = named_vars(&self.varmap)
            .into_iter()
            .map(|(k, v)| (k, v.as_tensor().clone()))
            .collect();
        if let Some(n) = &self.normalizer {
            out.push((
                "obs_norm.mean".into(),
                Tensor::new(n.mean.as_slice(), &self.device)?,
            ));
            out.push((
                "obs_norm.var".into(),
                Tensor::new(n.var.as_slice(), &self.device)?,
            ));
            out.push((
                "obs_norm.count".into(),
                Tensor::new(&[n.count as f64], &self.device)?,
            ));
        }
        Ok(out)
    }

    /// Loads what [`ActorCritic::tensors`] saved; every variable must be present.
    pub fn load(&mut self, saved: &HashMap<String, Tensor>) -> Result<()> {
        for (name, var) in named_vars(&self.varmap) {
            let t = saved
                .get(&name)
                .ok_or_else(|| candle_core::Error::Msg(format!("checkpoint lacks `{name}`")))?;
            var.set(t)?;
        }
        if let Some(n) = &mut self.normalizer {
            let get = |k: &str| -> Result<Vec<f64>> {
                saved
                    .get(k)
                    .ok_or_else(|| candle_core::Error::Msg(format!("checkpoint lacks `{k}`")))?
                    .to_vec1::<f64>()
            };
            n.mean = get("obs_norm.mean")?;
            n.var = get("obs_norm.var")?;
            n.count = get("obs_norm.count")?.first().copied().unwrap_or(0.0) as u64;
        }
        Ok(())
    }
}

/// Draws a ~ N(mu, sigma) per row; returns the actions and their log-probabilities.
pub fn sample_gaussian(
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

/// Per row and action dimension, smooths the logits (when `dz_lb` is set) and draws a bin.
/// Writes the bin indices, the log-probabilities, and the probabilities used.
pub fn sample_categorical(
    logits: &[f32],
    bins: usize,
    dz_lb: Option<f64>,
    rng: &mut impl Rng,
    actions: &mut [f32],
    log_probs: &mut [f32],
    probs: &mut [f32],
) {
    let dims = actions.len() / log_probs.len();
    let mut z = vec![0.0f64; bins];
    let mut p = vec![0.0f64; bins];
    for (row, lp) in log_probs.iter_mut().enumerate() {
        let mut total = 0.0f64;
        for d in 0..dims {
            let off = (row * dims + d) * bins;
            for (zi, &l) in z.iter_mut().zip(&logits[off..off + bins]) {
                *zi = l as f64;
            }
            match dz_lb {
                Some(dz) => gage::smoothed_probabilities(&z, dz, &mut p),
                None => gage::softmax(&z, &mut p),
            }
            let u: f64 = rng.random();
            let mut acc = 0.0;
            let mut k = bins - 1;
            for (i, &pi) in p.iter().enumerate() {
                acc += pi;
                if u < acc {
                    k = i;
                    break;
                }
            }
            actions[row * dims + d] = k as f32;
            total += p[k].ln();
            for (dst, &pi) in probs[off..off + bins].iter_mut().zip(&p) {
                *dst = pi as f32;
            }
        }
        *lp = total as f32;
    }
}

/// The most probable bin per action dimension (the deterministic policy).
pub fn argmax_bins(logits: &[f32], bins: usize, out: &mut [f32]) {
    for (o, chunk) in out.iter_mut().zip(logits.chunks(bins)) {
        let mut best = 0;
        for (i, &v) in chunk.iter().enumerate() {
            if v > chunk[best] {
                best = i;
            }
        }
        *o = best as f32;
    }
}

/// Bin index to the policy's normalized action in [-1, 1] (evenly spaced bins).
pub fn bin_value(k: f32, bins: usize) -> f32 {
    -1.0 + 2.0 * k / (bins as f32 - 1.0)
}
