//! Random Network Distillation (Burda et al., 2019) with PPO, with the behaviour of
//! rsl_rl's `RandomNetworkDistillation`: a fixed, randomly initialized target network
//! f and a predictor f^ trained to match it on the states the agent visits (the
//! rollout's observations s_t, with PPO's epochs and minibatches, normalized by the
//! statistics at training time, as rsl_rl's update does). The intrinsic reward of a step
//! is the prediction error ||f(s') - f^(s')|| on the observation the step leaves (for an
//! episode that ended, the next one's first, as in rsl_rl), divided by a running sd of
//! its discounted sum (the reward normalization of Pathak et al.'s large-scale study),
//! times a weight (optionally scheduled) and the task's reward scale (rsl_rl scales its
//! weight by the control dt, as IsaacLab does its rewards). PPO then learns from
//! `extrinsic_coef r + r_int`.
//!
//! Defaults: the paper's table 4 for what it gives (intrinsic coefficient 1, extrinsic
//! coefficient 2, intrinsic reward normalization on), rsl_rl's for the rest (predictor
//! and target with one hidden layer as wide as the state, ELU, one output, Adam at 1e-3,
//! no state normalization, constant weight).

use rand::seq::SliceRandom;
use rand::Rng;
use serde::{Deserialize, Serialize};

use super::normalizer::Normalizer;
use crate::nn::{Activation, Adam, Mlp, NamedTensor, NnError};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RndParams {
    /// Weight of the intrinsic reward (table 4: 1), times the task's reward scale.
    #[serde(default = "one")]
    pub weight: f64,
    /// Factor on the task's reward (table 4: 2).
    #[serde(default = "two")]
    pub extrinsic_coef: f64,
    /// How the weight changes with the vector steps taken; constant when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub weight_schedule: Option<WeightSchedule>,
    /// The observation entries the networks see (the RND state); all when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub state_indices: Option<Vec<usize>>,
    /// Hidden layers of the predictor and of the target; one as wide as the state when
    /// absent (rsl_rl's `[-1]`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub predictor_hidden: Option<Vec<usize>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub target_hidden: Option<Vec<usize>>,
    /// Width of the embedding both networks output.
    #[serde(default = "one_usize")]
    pub num_outputs: usize,
    /// The predictor's Adam learning rate.
    #[serde(default = "predictor_lr")]
    pub learning_rate: f64,
    /// Normalize the RND state with its own running statistics.
    #[serde(default)]
    pub state_normalization: bool,
    /// Divide the error by the running sd of its discounted sum (table 4: yes).
    #[serde(default = "yes")]
    pub reward_normalization: bool,
}

/// rsl_rl's weight schedules, over vector steps (one per environment step of all envs).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "mode", rename_all = "snake_case", deny_unknown_fields)]
pub enum WeightSchedule {
    Constant,
    /// `weight` before `final_step`, `final_value` from it on.
    Step {
        final_step: u64,
        final_value: f64,
    },
    /// `weight` until `initial_step`, then linearly to `final_value` at `final_step`.
    Linear {
        initial_step: u64,
        final_step: u64,
        final_value: f64,
    },
}

fn one() -> f64 {
    1.0
}
fn two() -> f64 {
    2.0
}
fn one_usize() -> usize {
    1
}
fn predictor_lr() -> f64 {
    1e-3
}
fn yes() -> bool {
    true
}

impl Default for RndParams {
    fn default() -> Self {
        Self {
            weight: one(),
            extrinsic_coef: two(),
            weight_schedule: None,
            state_indices: None,
            predictor_hidden: None,
            target_hidden: None,
            num_outputs: one_usize(),
            learning_rate: predictor_lr(),
            state_normalization: false,
            reward_normalization: yes(),
        }
    }
}

impl RndParams {
    /// The layer sizes of the predictor and of the target, for observations of `obs_dim`.
    pub fn sizes(&self, obs_dim: usize) -> (Vec<usize>, Vec<usize>) {
        let width = self.state_indices.as_ref().map_or(obs_dim, Vec::len);
        let sizes = |hidden: &Option<Vec<usize>>| {
            let mut s = vec![width];
            s.extend(hidden.clone().unwrap_or_else(|| vec![width]));
            s.push(self.num_outputs);
            s
        };
        (sizes(&self.predictor_hidden), sizes(&self.target_hidden))
    }

    /// Every bad field (its name under `exploration`) with the reason; the state indices
    /// are checked against the task's observation size when it is known.
    pub fn problems(&self, obs_dim: Option<usize>) -> Vec<(String, String)> {
        let mut p: Vec<(String, String)> = Vec::new();
        let mut bad = |f: &str, m: &str| p.push((f.to_string(), m.to_string()));
        if !(self.weight >= 0.0 && self.weight.is_finite()) {
            bad("weight", "must be >= 0");
        }
        if !(self.extrinsic_coef >= 0.0 && self.extrinsic_coef.is_finite()) {
            bad("extrinsic_coef", "must be >= 0");
        }
        if !(self.learning_rate > 0.0 && self.learning_rate.is_finite()) {
            bad("learning_rate", "must be > 0");
        }
        if !(1..=1024).contains(&self.num_outputs) {
            bad("num_outputs", "must be in 1..=1024");
        }
        for (name, hidden) in [
            ("predictor_hidden", &self.predictor_hidden),
            ("target_hidden", &self.target_hidden),
        ] {
            if let Some(h) = hidden {
                if h.is_empty() || h.iter().any(|&w| !(1..=4096).contains(&w)) {
                    bad(name, "one to any number of layers, each 1 to 4096 wide");
                }
            }
        }
        if let Some(ix) = &self.state_indices {
            let mut sorted = ix.clone();
            sorted.sort_unstable();
            sorted.dedup();
            if ix.is_empty() || sorted.len() != ix.len() {
                bad(
                    "state_indices",
                    "distinct observation indices, at least one",
                );
            } else if let Some(n) = obs_dim.filter(|&n| ix.iter().any(|&i| i >= n)) {
                bad(
                    "state_indices",
                    &format!("the task has {n} observations (indices 0..{n})"),
                );
            }
        }
        match &self.weight_schedule {
            Some(WeightSchedule::Step { final_value, .. })
            | Some(WeightSchedule::Linear { final_value, .. })
                if !(*final_value >= 0.0 && final_value.is_finite()) =>
            {
                bad("weight_schedule.final_value", "must be >= 0")
            }
            Some(WeightSchedule::Linear {
                initial_step,
                final_step,
                ..
            }) if final_step <= initial_step => {
                bad("weight_schedule.final_step", "must be after initial_step")
            }
            _ => {}
        }
        p
    }

    /// The weight after `step` vector steps (rsl_rl's `_*_weight_schedule`).
    pub fn weight_at(&self, step: u64) -> f64 {
        match &self.weight_schedule {
            None | Some(WeightSchedule::Constant) => self.weight,
            Some(WeightSchedule::Step {
                final_step,
                final_value,
            }) => {
                if step < *final_step {
                    self.weight
                } else {
                    *final_value
                }
            }
            Some(WeightSchedule::Linear {
                initial_step,
                final_step,
                final_value,
            }) => {
                if step < *initial_step {
                    self.weight
                } else if step > *final_step {
                    *final_value
                } else {
                    let span = final_step.saturating_sub(*initial_step).max(1) as f64;
                    let t = (step - initial_step) as f64 / span;
                    self.weight + (final_value - self.weight) * t
                }
            }
        }
    }
}

/// The discount of the intrinsic reward's running sum (rsl_rl's default gamma).
const REWARD_GAMMA: f64 = 0.99;

/// RND's networks, optimizer and running statistics.
pub struct Rnd {
    pub params: RndParams,
    /// The task's reward scale, applied with the weight.
    reward_scale: f64,
    /// Observation entries of the RND state.
    indices: Vec<usize>,
    target: Mlp,
    pub target_params: Vec<f32>,
    predictor: Mlp,
    pub predictor_params: Vec<f32>,
    pub opt: Adam,
    pub state_norm: Option<Normalizer>,
    /// Running moments of each environment's discounted intrinsic sum.
    pub reward_norm: Normalizer,
    /// sum_t gamma^t e_t per environment (never reset, as rsl_rl's `DiscountedAverage`).
    pub discounted: Vec<f64>,
    /// Vector steps rewarded so far, for the weight schedule.
    pub steps: u64,
    grads: Vec<f32>,
}

/// What one round of predictor training did.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TrainStats {
    /// Mean squared error over the minibatches, before each step.
    pub loss: f64,
}

impl Rnd {
    /// Networks for observations of `obs_dim` entries and `num_envs` environments,
    /// initialized from `rng` (torch's Linear initialization, target first).
    pub fn new(
        params: &RndParams,
        obs_dim: usize,
        num_envs: usize,
        reward_scale: f64,
        rng: &mut impl Rng,
    ) -> Result<Self, NnError> {
        let indices = params
            .state_indices
            .clone()
            .unwrap_or_else(|| (0..obs_dim).collect());
        let width = indices.len();
        let (predictor_sizes, target_sizes) = params.sizes(obs_dim);
        let target = Mlp::new(&target_sizes, Activation::Elu)?;
        let predictor = Mlp::new(&predictor_sizes, Activation::Elu)?;
        let mut target_params = vec![0.0; target.param_count()];
        target.init(&mut target_params, rng)?;
        let mut predictor_params = vec![0.0; predictor.param_count()];
        predictor.init(&mut predictor_params, rng)?;
        Ok(Self {
            reward_scale,
            indices,
            opt: Adam::new(predictor_params.len(), params.learning_rate),
            grads: vec![0.0; predictor_params.len()],
            target,
            target_params,
            predictor,
            predictor_params,
            state_norm: params.state_normalization.then(|| Normalizer::new(width)),
            reward_norm: Normalizer::new(1),
            discounted: vec![0.0; num_envs],
            steps: 0,
            params: params.clone(),
        })
    }

    /// The RND state of each row of `obs`: the chosen entries, normalized if asked.
    pub fn states(&self, obs: &[f32], obs_dim: usize) -> Vec<f32> {
        let mut s = gather(&self.indices, obs, obs_dim);
        if let Some(n) = &self.state_norm {
            let raw = s.clone();
            n.apply(&raw, &mut s);
        }
        s
    }

    /// Folds a batch of raw observations into the state normalizer (rsl_rl updates it
    /// with every step's observations).
    pub fn observe(&mut self, obs: &[f32], obs_dim: usize) {
        if let Some(n) = &mut self.state_norm {
            n.update(&gather(&self.indices, obs, obs_dim));
        }
    }

    /// ||f(s) - f^(s)|| of each row of `states`.
    pub fn errors(&mut self, states: &[f32]) -> Result<Vec<f32>, NnError> {
        let k = self.params.num_outputs;
        let rows = states.len() / self.indices.len().max(1);
        let mut t = vec![0.0; rows * k];
        let mut p = vec![0.0; rows * k];
        self.target.forward(&self.target_params, states, &mut t)?;
        self.predictor
            .forward(&self.predictor_params, states, &mut p)?;
        Ok(t.chunks(k)
            .zip(p.chunks(k))
            .map(|(t, p)| {
                t.iter()
                    .zip(p)
                    .map(|(a, b)| (a - b) * (a - b))
                    .sum::<f32>()
                    .sqrt()
            })
            .collect())
    }

    /// The weight now.
    pub fn weight(&self) -> f64 {
        self.params.weight_at(self.steps)
    }

    /// r_int for one vector step, from the states the environments reached (one row
    /// per environment): the error, over the running sd of its discounted sum, times
    /// the weight and the reward scale.
    pub fn intrinsic_rewards(&mut self, states: &[f32]) -> Result<Vec<f32>, NnError> {
        let errors = self.errors(states)?;
        self.steps += 1;
        let sd = if self.params.reward_normalization {
            for (d, &e) in self.discounted.iter_mut().zip(&errors) {
                *d = REWARD_GAMMA * *d + e as f64;
            }
            let sums: Vec<f32> = self.discounted.iter().map(|&d| d as f32).collect();
            self.reward_norm.update(&sums);
            let sd = self.reward_norm.var[0].sqrt();
            if sd > 0.0 {
                sd
            } else {
                1.0
            }
        } else {
            1.0
        };
        let scale = self.weight() * self.reward_scale / sd;
        Ok(errors.iter().map(|&e| (e as f64 * scale) as f32).collect())
    }

    /// Trains the predictor on `states` (rows of the RND state) as PPO's update visits
    /// its rollout: `epochs` passes, each over `minibatches` shuffled minibatches, one
    /// Adam step on L = mean over rows and outputs of (f^(s) - f(s))^2 each.
    pub fn train(
        &mut self,
        states: &[f32],
        epochs: usize,
        minibatches: usize,
        rng: &mut impl Rng,
    ) -> Result<TrainStats, NnError> {
        let width = self.indices.len();
        let k = self.params.num_outputs;
        let rows = states.len() / width;
        let mb = (rows / minibatches.max(1)).max(1);
        let mut order: Vec<usize> = (0..rows).collect();
        let mut x = vec![0.0; mb * width];
        let mut target = vec![0.0; mb * k];
        let mut pred = vec![0.0; mb * k];
        let mut dpred = vec![0.0; mb * k];
        let (mut loss, mut steps) = (0.0, 0.0);
        for _ in 0..epochs {
            order.shuffle(rng);
            for idx in order.chunks_exact(mb).take(minibatches) {
                for (row, &i) in x.chunks_mut(width).zip(idx) {
                    row.copy_from_slice(&states[i * width..(i + 1) * width]);
                }
                self.target.forward(&self.target_params, &x, &mut target)?;
                self.predictor
                    .forward(&self.predictor_params, &x, &mut pred)?;
                // L = (1 / (b k)) sum (p - t)^2, dL/dp = 2 (p - t) / (b k)
                let n = (mb * k) as f32;
                let mut l = 0.0f64;
                for ((d, &p), &t) in dpred.iter_mut().zip(&pred).zip(&target) {
                    l += ((p - t) * (p - t)) as f64;
                    *d = 2.0 * (p - t) / n;
                }
                loss += l / n as f64;
                steps += 1.0;
                self.grads.fill(0.0);
                self.predictor.backward(
                    &self.predictor_params,
                    &dpred,
                    Some(&mut self.grads),
                    None,
                )?;
                self.opt
                    .step_clipped(&mut self.predictor_params, &self.grads, None)?;
            }
        }
        Ok(TrainStats {
            loss: if steps > 0.0 { loss / steps } else { f64::NAN },
        })
    }

    /// The networks and the predictor's Adam moments as named tensors (`rnd.predictor.*`,
    /// `rnd.target.*`, `rnd.adam.m.*`, `rnd.adam.v.*`), for checkpoints.
    pub fn named(&self) -> Result<Vec<NamedTensor>, NnError> {
        let (m, v) = self.opt.moments();
        let mut t = self
            .predictor
            .to_named("rnd.predictor", &self.predictor_params)?;
        t.extend(self.target.to_named("rnd.target", &self.target_params)?);
        t.extend(self.predictor.to_named("rnd.adam.m", m)?);
        t.extend(self.predictor.to_named("rnd.adam.v", v)?);
        Ok(t)
    }

    /// Reads back what [`Rnd::named`] wrote.
    pub fn load_named(&mut self, tensors: &[NamedTensor]) -> Result<(), NnError> {
        let pred = &self.predictor;
        pred.load_named("rnd.predictor", tensors, &mut self.predictor_params)?;
        self.target
            .load_named("rnd.target", tensors, &mut self.target_params)?;
        let (m, v) = self.opt.moments_mut();
        pred.load_named("rnd.adam.m", tensors, m)?;
        pred.load_named("rnd.adam.v", tensors, v)
    }
}

/// The entries `indices` of each row of `obs`.
fn gather(indices: &[usize], obs: &[f32], obs_dim: usize) -> Vec<f32> {
    obs.chunks(obs_dim)
        .flat_map(|row| indices.iter().map(move |&i| row[i]))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_pcg::Pcg64;

    fn points(rng: &mut Pcg64, n: usize, centre: f32) -> Vec<f32> {
        (0..n * 4)
            .map(|_| centre + rng.random_range(-0.5..0.5))
            .collect()
    }

    /// The novelty signal RND rests on: after training on states near one point, the
    /// error there is far lower than before, and far lower than on states it never saw.
    #[test]
    fn the_error_falls_on_trained_states_and_stays_high_elsewhere() {
        let mut rng = Pcg64::seed_from_u64(7);
        let params = RndParams {
            num_outputs: 8,
            predictor_hidden: Some(vec![64, 64]),
            target_hidden: Some(vec![64, 64]),
            ..RndParams::default()
        };
        let mut rnd = Rnd::new(&params, 4, 1, 1.0, &mut rng).unwrap();
        let seen = points(&mut rng, 512, 0.0);
        let unseen = points(&mut rng, 512, 3.0);
        let mean = |v: Vec<f32>| v.iter().sum::<f32>() / v.len() as f32;
        let before = mean(rnd.errors(&seen).unwrap());
        let mut last = f64::INFINITY;
        for _ in 0..60 {
            last = rnd.train(&seen, 5, 4, &mut rng).unwrap().loss;
        }
        let after = mean(rnd.errors(&seen).unwrap());
        let elsewhere = mean(rnd.errors(&unseen).unwrap());
        assert!(after < 0.2 * before, "seen: {before} -> {after}");
        assert!(elsewhere > 5.0 * after, "unseen {elsewhere}, seen {after}");
        assert!(last < 0.05, "final training loss {last}");
    }

    /// The loss's gradient, by central differences of the predictor's parameters.
    #[test]
    fn the_predictor_gradient_matches_central_differences() {
        let mut rng = Pcg64::seed_from_u64(3);
        let params = RndParams {
            num_outputs: 3,
            ..RndParams::default()
        };
        let mut rnd = Rnd::new(&params, 4, 1, 1.0, &mut rng).unwrap();
        let x = points(&mut rng, 6, 0.0);
        let loss = |rnd: &mut Rnd, p: &[f32]| -> f64 {
            let saved = std::mem::replace(&mut rnd.predictor_params, p.to_vec());
            let e = rnd.errors(&x).unwrap();
            rnd.predictor_params = saved;
            e.iter().map(|e| (e * e) as f64).sum::<f64>() / (6 * 3) as f64
        };
        // One step with a plain gradient read back from Adam's first moment (m = 0.1 g).
        let start = rnd.predictor_params.clone();
        rnd.train(&x, 1, 1, &mut rng).unwrap();
        let (m, _) = rnd.opt.moments();
        let analytic: Vec<f64> = m.iter().map(|&m| m as f64 / 0.1).collect();
        let h = 1e-3f32;
        for i in [0, 5, start.len() / 2, start.len() - 1] {
            let (mut up, mut down) = (start.clone(), start.clone());
            up[i] += h;
            down[i] -= h;
            let numeric = (loss(&mut rnd, &up) - loss(&mut rnd, &down)) / (2.0 * h as f64);
            assert!(
                (numeric - analytic[i]).abs() < 1e-3 * (1.0 + numeric.abs()),
                "parameter {i}: numeric {numeric}, analytic {}",
                analytic[i]
            );
        }
    }

    #[test]
    fn the_weight_follows_rsl_rls_schedules() {
        let mut p = RndParams {
            weight: 1.0,
            ..RndParams::default()
        };
        assert_eq!(p.weight_at(10_000), 1.0);
        p.weight_schedule = Some(WeightSchedule::Step {
            final_step: 10,
            final_value: 0.5,
        });
        assert_eq!((p.weight_at(9), p.weight_at(10)), (1.0, 0.5));
        p.weight_schedule = Some(WeightSchedule::Linear {
            initial_step: 10,
            final_step: 20,
            final_value: 0.0,
        });
        assert_eq!(
            (p.weight_at(5), p.weight_at(15), p.weight_at(25)),
            (1.0, 0.5, 0.0)
        );
    }

    /// Normalized, the intrinsic reward's scale no longer depends on the error's: two
    /// targets whose errors differ by a factor get the same rewards.
    #[test]
    fn reward_normalization_divides_by_the_discounted_sums_sd() {
        let mut rng = Pcg64::seed_from_u64(5);
        let mut rnd = Rnd::new(&RndParams::default(), 4, 8, 0.5, &mut rng).unwrap();
        let states: Vec<Vec<f32>> = (0..20).map(|_| points(&mut rng, 8, 0.0)).collect();
        let first: Vec<Vec<f32>> = states
            .iter()
            .map(|s| rnd.intrinsic_rewards(s).unwrap())
            .collect();
        let mut scaled = Rnd::new(
            &RndParams::default(),
            4,
            8,
            0.5,
            &mut Pcg64::seed_from_u64(5),
        )
        .unwrap();
        // Scaling both networks' last layer (4 weights and a bias) scales every error.
        for net in [&mut scaled.target_params, &mut scaled.predictor_params] {
            let k = net.len();
            for p in &mut net[k - 5..] {
                *p *= 3.0;
            }
        }
        for (s, r) in states.iter().zip(&first) {
            let again = scaled.intrinsic_rewards(s).unwrap();
            for (a, b) in again.iter().zip(r) {
                assert!((a - b).abs() < 1e-4 * (1.0 + b.abs()), "{a} vs {b}");
            }
        }
        assert_eq!(rnd.steps, 20);
    }
}
