//! The actor-critic (rsl_rl `ActorCritic`): an MLP actor with either a Gaussian head with a
//! state-independent sigma parameter, or one categorical per action dimension; an MLP
//! critic; and the empirical observation normalizer, saved together.

use std::ops::Range;

use rand::Rng;

use super::normalizer::Normalizer;
use crate::nn::{load_tensor, Activation, Mlp, NamedTensor, NnError};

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
    actor: Mlp,
    critic: Mlp,
    /// The actor's parameters, then the critic's, then (Gaussian heads) sigma, one per
    /// action dimension (rsl_rl v2.0.0 learns sigma, not log sigma): one buffer, one
    /// optimizer, one gradient norm.
    pub params: Vec<f32>,
    pub normalizer: Option<Normalizer>,
}

impl ActorCritic {
    /// The actor, then the critic, drawn from `rng` layer by layer; sigma at its initial
    /// value.
    pub fn new(shape: PolicyShape, normalize: bool, rng: &mut impl Rng) -> Result<Self, NnError> {
        let sizes = |hidden: &[usize], last: usize| {
            let mut s = vec![shape.obs_dim];
            s.extend_from_slice(hidden);
            s.push(last);
            s
        };
        let out = match shape.head {
            HeadKind::Gaussian => shape.action_dim,
            HeadKind::Categorical { bins } => shape.action_dim * bins,
        };
        let actor = Mlp::new(&sizes(&shape.actor_hidden, out), shape.activation)?;
        let critic = Mlp::new(&sizes(&shape.critic_hidden, 1), shape.activation)?;
        let sigma_len = match shape.head {
            HeadKind::Gaussian => shape.action_dim,
            HeadKind::Categorical { .. } => 0,
        };
        let mut params = vec![0.0; actor.param_count() + critic.param_count() + sigma_len];
        let mut p = Self {
            normalizer: normalize.then(|| Normalizer::new(shape.obs_dim)),
            shape,
            actor,
            critic,
            params: Vec::new(),
        };
        let (a, c, s) = p.ranges();
        p.actor.init(&mut params[a], rng)?;
        p.critic.init(&mut params[c], rng)?;
        params[s].fill(p.shape.init_noise_std);
        p.params = params;
        Ok(p)
    }

    /// Where the actor's, the critic's and sigma's parameters sit in [`ActorCritic::params`].
    fn ranges(&self) -> (Range<usize>, Range<usize>, Range<usize>) {
        let a = self.actor.param_count();
        let c = a + self.critic.param_count();
        let s = match self.shape.head {
            HeadKind::Gaussian => c + self.shape.action_dim,
            HeadKind::Categorical { .. } => c,
        };
        (0..a, a..c, c..s)
    }

    /// Width of the actor's output: the mean, or the logits of every dimension.
    pub fn output_width(&self) -> usize {
        self.actor.outputs()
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

    /// The actor's output (Gaussian mean or logits, `[rows, output_width]`) and V(s)
    /// (`[rows]`) on rows of prepared observations; keeps what [`ActorCritic::backward`]
    /// needs.
    pub fn forward(
        &mut self,
        obs: &[f32],
        output: &mut [f32],
        values: &mut [f32],
    ) -> Result<(), NnError> {
        let (a, c, _) = self.ranges();
        self.actor.forward(&self.params[a], obs, output)?;
        self.critic.forward(&self.params[c], obs, values)
    }

    /// V(s) alone, for bootstrapping (invalidates the critic's half of a pending backward).
    pub fn values(&mut self, obs: &[f32], values: &mut [f32]) -> Result<(), NnError> {
        let (_, c, _) = self.ranges();
        self.critic.forward(&self.params[c], obs, values)
    }

    /// The actor's output from a shared reference (evaluation, export checks).
    pub fn predict(&self, obs: &[f32]) -> Result<Vec<f32>, NnError> {
        let (a, _, _) = self.ranges();
        self.actor.predict(&self.params[a], obs)
    }

    /// From dL/d(actor output), dL/dV and dL/dsigma of the last [`ActorCritic::forward`],
    /// dL/d(parameters) into `grads` (laid out like the parameters).
    pub fn backward(
        &mut self,
        output_grad: &[f32],
        value_grad: &[f32],
        sigma_grad: &[f32],
        grads: &mut [f32],
    ) -> Result<(), NnError> {
        let (a, c, s) = self.ranges();
        self.actor.backward(
            &self.params[a.clone()],
            output_grad,
            Some(&mut grads[a]),
            None,
        )?;
        self.critic.backward(
            &self.params[c.clone()],
            value_grad,
            Some(&mut grads[c]),
            None,
        )?;
        grads[s].copy_from_slice(sigma_grad);
        Ok(())
    }

    /// The current sigma, one per action dimension (empty for categorical heads).
    pub fn sigma(&self) -> &[f32] {
        &self.params[self.ranges().2]
    }

    /// Raises sigma to at least `floor` in place (GAGE's clamp, algorithm 2 line 10).
    pub fn clamp_sigma(&mut self, floor: f32) {
        let s = self.ranges().2;
        for x in &mut self.params[s] {
            *x = x.max(floor);
        }
    }

    /// A buffer laid out like the parameters (the parameters, or an optimizer moment) as
    /// named tensors: `{prefix}actor.{i}.weight` / `.bias`, `{prefix}critic.{i}...`, and
    /// `{prefix}std` for sigma, the names of the candle policy's checkpoints.
    pub fn named(&self, prefix: &str, buf: &[f32]) -> Result<Vec<NamedTensor>, NnError> {
        let (a, c, s) = self.ranges();
        let mut out = self.actor.to_named(&format!("{prefix}actor"), &buf[a])?;
        out.extend(self.critic.to_named(&format!("{prefix}critic"), &buf[c])?);
        if !s.is_empty() {
            out.push(NamedTensor {
                name: format!("{prefix}std"),
                shape: vec![s.len()],
                data: buf[s].to_vec(),
            });
        }
        Ok(out)
    }

    /// Fills `buf` from the tensors [`ActorCritic::named`] names.
    pub fn load_named(
        &self,
        prefix: &str,
        tensors: &[NamedTensor],
        buf: &mut [f32],
    ) -> Result<(), NnError> {
        let (a, c, s) = self.ranges();
        self.actor
            .load_named(&format!("{prefix}actor"), tensors, &mut buf[a])?;
        self.critic
            .load_named(&format!("{prefix}critic"), tensors, &mut buf[c])?;
        if !s.is_empty() {
            let shape = [s.len()];
            load_tensor(tensors, &format!("{prefix}std"), &shape, &mut buf[s])?;
        }
        Ok(())
    }
}
