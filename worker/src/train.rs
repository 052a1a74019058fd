//! One training run: PPO iterations with GAGE, metrics, checkpoints. No I/O: the caller
//! decides where metrics and checkpoints go.

use std::collections::{HashMap, VecDeque};
use std::time::Instant;

use candle_core::Tensor;
use rand::SeedableRng;
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};

use crate::env::{Episode, VecEnv};
use crate::rl::adam::Adam;
use crate::rl::gage::{self, GoalTracker};
use crate::rl::mlp::named_vars;
use crate::rl::policy::{self, ActorCritic, HeadKind, PolicyShape};
use crate::rl::ppo::{self, Rollout, UpdateTerms};
use crate::spec::{ActionSpace, Exploration, GoalSource, JobSpec};
use crate::tasks::TaskInfo;

#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error("unknown task `{0}`")]
    UnknownTask(String),
    #[error("tensor operation failed: {0}")]
    Tensor(#[from] candle_core::Error),
    #[error("the loss became non-finite at iteration {0}")]
    NonFinite(u64),
    #[error("checkpoint is unusable: {0}")]
    Checkpoint(String),
}

/// How many finished episodes the reported return and goal achievement average over
/// (rsl_rl's `rewbuffer`).
const EPISODE_WINDOW: usize = 100;

/// Everything logged once per iteration.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Metrics {
    pub iteration: u64,
    pub env_steps: u64,
    /// Mean return of the last 100 finished episodes (NaN before the first).
    pub episode_return: f64,
    /// Mean per-episode goal achievement of the last 100 finished episodes.
    pub goal_achievement: f64,
    pub episodes: u64,
    /// GAGE's tracked goal achievement after this iteration.
    pub g: f64,
    /// Gaussian: mean sigma used for the rollout, and the raw parameter after the last
    /// optimizer step, before GAGE's clamp.
    pub sigma_mean: f64,
    pub sigma_raw_mean: f64,
    pub sigma_lb: f64,
    /// Share of this iteration's optimizer steps after which GAGE's clamp raised sigma.
    pub sigma_clamp_fraction: f64,
    /// Categorical: mean raw logit range, delta_z,LB, the least probability any action had
    /// in the rollout, and the guaranteed floor.
    pub logit_range: f64,
    pub delta_z_lb: f64,
    pub min_action_prob: f64,
    pub min_action_prob_floor: f64,
    pub entropy: f64,
    pub surrogate_loss: f64,
    pub value_loss: f64,
    pub logit_loss: f64,
    pub kl: f64,
    pub grad_norm: f64,
    pub learning_rate: f64,
    /// The task's episode metrics (e.g. `gym_return`), last-100 means.
    pub task_metrics: Vec<(String, f64)>,
    pub steps_per_second: f64,
    pub collection_seconds: f64,
    pub update_seconds: f64,
}

impl Metrics {
    /// Columns that depend on wall-clock time, excluded from reproducibility checks.
    pub const WALL_CLOCK: &'static [&'static str] =
        &["steps_per_second", "collection_seconds", "update_seconds"];

    /// (name, value) in a fixed order: the CSV layout.
    pub fn columns(&self) -> Vec<(String, f64)> {
        let mut c: Vec<(String, f64)> = vec![
            ("iteration".into(), self.iteration as f64),
            ("env_steps".into(), self.env_steps as f64),
            ("episode_return".into(), self.episode_return),
            ("goal_achievement".into(), self.goal_achievement),
            ("episodes".into(), self.episodes as f64),
            ("g".into(), self.g),
            ("sigma_mean".into(), self.sigma_mean),
            ("sigma_raw_mean".into(), self.sigma_raw_mean),
            ("sigma_lb".into(), self.sigma_lb),
            ("sigma_clamp_fraction".into(), self.sigma_clamp_fraction),
            ("logit_range".into(), self.logit_range),
            ("delta_z_lb".into(), self.delta_z_lb),
            ("min_action_prob".into(), self.min_action_prob),
            ("min_action_prob_floor".into(), self.min_action_prob_floor),
            ("entropy".into(), self.entropy),
            ("surrogate_loss".into(), self.surrogate_loss),
            ("value_loss".into(), self.value_loss),
            ("logit_loss".into(), self.logit_loss),
            ("kl".into(), self.kl),
            ("grad_norm".into(), self.grad_norm),
            ("learning_rate".into(), self.learning_rate),
        ];
        c.extend(self.task_metrics.iter().cloned());
        c.push(("steps_per_second".into(), self.steps_per_second));
        c.push(("collection_seconds".into(), self.collection_seconds));
        c.push(("update_seconds".into(), self.update_seconds));
        c
    }
}

/// The training state besides the tensors, for checkpoints.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct TrainState {
    pub iteration: u64,
    pub env_steps: u64,
    pub tracker: GoalTracker,
    pub learning_rate: f64,
    pub adam_step: u64,
    pub recent: Vec<RecentEpisode>,
    pub episodes: u64,
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct RecentEpisode {
    pub ret: f64,
    pub goal_achievement: f64,
    pub metrics: Vec<f64>,
}

/// A checkpoint: safetensors bytes (policy, normalizer, Adam moments) and the state.
pub struct Checkpoint {
    pub weights: Vec<u8>,
    pub state: TrainState,
}

pub struct Trainer {
    spec: JobSpec,
    info: TaskInfo,
    env: VecEnv,
    policy: ActorCritic,
    opt: Adam,
    tracker: GoalTracker,
    iteration: u64,
    env_steps: u64,
    episodes: u64,
    recent: VecDeque<RecentEpisode>,
}

impl Trainer {
    pub fn new(spec: &JobSpec) -> Result<Self, TrainError> {
        Self::build(spec, 0)
    }

    fn build(spec: &JobSpec, epoch: u64) -> Result<Self, TrainError> {
        let unknown = || TrainError::UnknownTask(spec.task.clone());
        let env = VecEnv::new(
            &spec.task,
            &spec.task_params,
            spec.num_envs,
            spec.seed,
            epoch,
        )
        .ok_or_else(unknown)?;
        let info = env.info().clone();
        let head = match spec.action_space {
            ActionSpace::Continuous => HeadKind::Gaussian,
            ActionSpace::Discrete { bins } => HeadKind::Categorical { bins },
        };
        let shape = PolicyShape {
            obs_dim: info.obs_dim(),
            action_dim: info.action_dim(),
            head,
            actor_hidden: spec.ppo.actor_hidden.clone(),
            critic_hidden: spec.ppo.critic_hidden.clone(),
            activation: spec.ppo.activation,
            init_noise_std: spec.ppo.init_noise_std as f32,
        };
        let mut init_rng = Pcg64::seed_from_u64(spec.seed);
        let policy = ActorCritic::new(shape, spec.ppo.empirical_normalization, &mut init_rng)?;
        let opt = Adam::new(named_vars(&policy.varmap), spec.ppo.learning_rate)?;
        let lambda = match &spec.exploration {
            Exploration::Gage(g) => g.lambda,
            _ => 0.9,
        };
        let t = Self {
            spec: spec.clone(),
            info,
            env,
            policy,
            opt,
            tracker: GoalTracker::new(lambda),
            iteration: 0,
            env_steps: 0,
            episodes: 0,
            recent: VecDeque::with_capacity(EPISODE_WINDOW),
        };
        t.policy.clamp_sigma(t.sigma_floor() as f32)?;
        Ok(t)
    }

    pub fn spec(&self) -> &JobSpec {
        &self.spec
    }
    pub fn info(&self) -> &TaskInfo {
        &self.info
    }
    pub fn policy(&self) -> &ActorCritic {
        &self.policy
    }
    pub fn env_steps(&self) -> u64 {
        self.env_steps
    }
    pub fn iteration(&self) -> u64 {
        self.iteration
    }
    pub fn g(&self) -> f64 {
        self.tracker.g
    }
    pub fn done(&self) -> bool {
        self.env_steps >= self.spec.total_steps
    }

    fn gage(&self) -> Option<&crate::spec::GageParams> {
        match &self.spec.exploration {
            Exploration::Gage(g) => Some(g),
            _ => None,
        }
    }

    /// sigma_LB now (0 without GAGE).
    pub fn sigma_lb(&self) -> f64 {
        self.gage()
            .map(|g| gage::sigma_lb(g.sigma0, self.tracker.g))
            .unwrap_or(0.0)
    }

    fn sigma_floor(&self) -> f64 {
        match self.policy.shape.head {
            HeadKind::Gaussian => self.sigma_lb().max(1e-6),
            HeadKind::Categorical { .. } => 0.0,
        }
    }

    /// delta_z,LB now, for categorical heads under GAGE.
    pub fn delta_z_lb(&self) -> Option<f64> {
        match (self.policy.shape.head, self.gage()) {
            (HeadKind::Categorical { .. }, Some(g)) => {
                Some(gage::delta_z_lb(g.delta_z0, g.delta_z1, self.tracker.g))
            }
            _ => None,
        }
    }

    fn episode_goal(&self, e: &Episode) -> f64 {
        match self.spec.goal_source() {
            GoalSource::GoalTerms => e.goal_achievement as f64,
            GoalSource::TargetReturn { g_hat } => e.ret as f64 / g_hat,
        }
    }

    /// Collects one rollout, updates the policy, updates g; returns the iteration's metrics.
    pub fn iterate(&mut self) -> Result<Metrics, TrainError> {
        let started = Instant::now();
        let cfg = self.spec.ppo.clone();
        let n = self.env.num_envs();
        let (od, ad) = (self.info.obs_dim(), self.info.action_dim());
        let steps = cfg.num_steps_per_env;
        let rows = steps * n;
        // One stream per iteration: a resumed run draws what the original would have.
        let mut rng = Pcg64::new(
            ((self.spec.seed as u128) << 64) | self.iteration as u128,
            0xda7a,
        );
        let head = self.policy.shape.head;
        let dz_lb = self.delta_z_lb();
        let sigma = self.policy.sigma()?;
        let mut r = Rollout::with_capacity(rows * od);
        let dist_width = match head {
            HeadKind::Gaussian => ad,
            HeadKind::Categorical { bins } => ad * bins,
        };
        let mut actions = vec![0.0f32; n * ad];
        let mut log_probs = vec![0.0f32; n];
        let mut probs = vec![0.0f32; n * dist_width];
        let mut env_actions = vec![0.0f32; n * ad];
        let mut logit_range_sum = 0.0f64;
        let mut min_prob = 1.0f64;
        let mut finished_goal = Vec::new();

        for _ in 0..steps {
            if let Some(norm) = &mut self.policy.normalizer {
                norm.update(self.env.obs());
            }
            let obs = self.policy.prepare(self.env.obs());
            let obs_t = self.policy.batch(&obs)?;
            let out = self
                .policy
                .actor_output(&obs_t)?
                .flatten_all()?
                .to_vec1::<f32>()?;
            let values = self.policy.value(&obs_t)?.to_vec1::<f32>()?;
            match head {
                HeadKind::Gaussian => {
                    policy::sample_gaussian(&out, &sigma, &mut rng, &mut actions, &mut log_probs);
                    for (e, a) in env_actions.iter_mut().zip(&actions) {
                        *e = *a;
                    }
                    r.dist.extend_from_slice(&out);
                    for _ in 0..n {
                        r.sigma.extend_from_slice(&sigma);
                    }
                }
                HeadKind::Categorical { bins } => {
                    policy::sample_categorical(
                        &out,
                        bins,
                        dz_lb,
                        &mut rng,
                        &mut actions,
                        &mut log_probs,
                        &mut probs,
                    );
                    for (e, k) in env_actions.iter_mut().zip(&actions) {
                        *e = policy::bin_value(*k, bins);
                    }
                    for z in out.chunks(bins) {
                        let max = z.iter().copied().fold(f32::NEG_INFINITY, f32::max);
                        let min = z.iter().copied().fold(f32::INFINITY, f32::min);
                        logit_range_sum += (max - min) as f64;
                    }
                    min_prob = probs.iter().fold(min_prob, |m, &p| m.min(p as f64));
                    r.dist.extend_from_slice(&probs);
                }
            }
            r.obs.extend_from_slice(&obs);
            r.actions.extend_from_slice(&actions);
            r.log_probs.extend_from_slice(&log_probs);
            r.values.extend_from_slice(&values);

            let step = self.env.step(&env_actions);
            let mut rewards = step.rewards.clone();
            let truncated: Vec<usize> = (0..n).filter(|&i| step.truncated[i]).collect();
            for i in 0..n {
                r.dones.push(step.terminated[i] || step.truncated[i]);
            }
            let finished: Vec<Episode> = step.finished.clone();
            if !truncated.is_empty() {
                // Time-out: r += gamma V(s_final), then the episode boundary cuts GAE.
                let mut fin = Vec::with_capacity(truncated.len() * od);
                for &i in &truncated {
                    fin.extend_from_slice(&step.final_obs[i * od..(i + 1) * od]);
                }
                let fin = self.policy.prepare(&fin);
                let v = self
                    .policy
                    .value(&self.policy.batch(&fin)?)?
                    .to_vec1::<f32>()?;
                for (&i, v) in truncated.iter().zip(v) {
                    rewards[i] += cfg.gamma as f32 * v;
                }
            }
            r.rewards.extend_from_slice(&rewards);
            for e in &finished {
                let ge = self.episode_goal(e);
                finished_goal.push(ge);
                self.record(e, ge);
            }
        }
        let collection_seconds = started.elapsed().as_secs_f64();

        let last_obs = self.policy.prepare(self.env.obs());
        let last_values = self
            .policy
            .value(&self.policy.batch(&last_obs)?)?
            .to_vec1::<f32>()?;
        let (mut adv, returns) = ppo::gae(
            &r.rewards,
            &r.values,
            &r.dones,
            &last_values,
            cfg.gamma as f32,
            cfg.lam as f32,
        );
        ppo::normalize_advantages(&mut adv);
        let (entropy_coef, logit_l2) = match &self.spec.exploration {
            Exploration::Gage(g) => (0.0, g.logit_l2),
            Exploration::Entropy { coef } => (*coef, 0.0),
            Exploration::None => (0.0, 0.0),
        };
        let logit_l2 = if matches!(head, HeadKind::Categorical { .. }) {
            logit_l2
        } else {
            0.0
        };
        let terms = UpdateTerms {
            entropy_coef,
            dz_lb,
            logit_l2,
            sigma_lb: Some(self.sigma_floor()),
        };
        let update_started = Instant::now();
        let stats = ppo::update(
            &self.policy,
            &mut self.opt,
            &cfg,
            &r,
            &adv,
            &returns,
            terms,
            &mut rng,
        )?;
        let update_seconds = update_started.elapsed().as_secs_f64();
        if !(stats.surrogate_loss.is_finite() && stats.value_loss.is_finite()) {
            return Err(TrainError::NonFinite(self.iteration));
        }

        // g_k+1 = lambda g_k + (1 - lambda) R over this iteration's episodes (alg. 2 line 9),
        // then sigma >= sigma_LB(g_k+1) (line 10).
        if !finished_goal.is_empty() {
            let mean = finished_goal.iter().sum::<f64>() / finished_goal.len() as f64;
            self.tracker.update(mean);
        }
        self.policy.clamp_sigma(self.sigma_floor() as f32)?;

        self.iteration += 1;
        self.env_steps += rows as u64;
        let elapsed = started.elapsed().as_secs_f64();
        let mean = |f: &dyn Fn(&RecentEpisode) -> f64| {
            if self.recent.is_empty() {
                f64::NAN
            } else {
                self.recent.iter().map(f).sum::<f64>() / self.recent.len() as f64
            }
        };
        let bins = match head {
            HeadKind::Categorical { bins } => bins,
            HeadKind::Gaussian => 0,
        };
        let categorical = bins > 0;
        let nan = f64::NAN;
        let avg = |v: &[f32]| v.iter().map(|&x| x as f64).sum::<f64>() / v.len().max(1) as f64;
        Ok(Metrics {
            iteration: self.iteration,
            env_steps: self.env_steps,
            episode_return: mean(&|e| e.ret),
            goal_achievement: mean(&|e| e.goal_achievement),
            episodes: self.episodes,
            g: self.tracker.g,
            sigma_mean: if categorical { nan } else { avg(&sigma) },
            sigma_raw_mean: if categorical { nan } else { stats.sigma_raw },
            sigma_lb: if categorical { nan } else { self.sigma_lb() },
            sigma_clamp_fraction: if categorical {
                nan
            } else {
                stats.sigma_clamp_fraction
            },
            logit_range: if categorical {
                logit_range_sum / (rows * ad) as f64
            } else {
                nan
            },
            delta_z_lb: dz_lb.unwrap_or(nan),
            min_action_prob: if categorical { min_prob } else { nan },
            min_action_prob_floor: dz_lb
                .map(|dz| gage::min_probability_floor(dz, bins))
                .unwrap_or(nan),
            entropy: stats.entropy,
            surrogate_loss: stats.surrogate_loss,
            value_loss: stats.value_loss,
            logit_loss: stats.logit_loss,
            kl: stats.kl,
            grad_norm: stats.grad_norm,
            learning_rate: self.opt.lr,
            task_metrics: self
                .info
                .episode_metrics
                .iter()
                .enumerate()
                .map(|(i, name)| (name.clone(), mean(&|e| e.metrics[i])))
                .collect(),
            steps_per_second: rows as f64 / elapsed,
            collection_seconds,
            update_seconds,
        })
    }

    fn record(&mut self, e: &Episode, goal_achievement: f64) {
        if self.recent.len() == EPISODE_WINDOW {
            self.recent.pop_front();
        }
        self.recent.push_back(RecentEpisode {
            ret: e.ret as f64,
            goal_achievement,
            metrics: e.metrics.iter().map(|&m| m as f64).collect(),
        });
        self.episodes += 1;
    }

    /// Weights, normalizer, Adam moments and the loop's state.
    pub fn checkpoint(&self) -> Result<Checkpoint, TrainError> {
        let mut tensors = self.policy.tensors()?;
        tensors.extend(self.opt.state()?);
        let weights =
            safetensors::tensor::serialize(tensors.iter().map(|(k, t)| (k.as_str(), t)), None)
                .map_err(|e| TrainError::Checkpoint(e.to_string()))?;
        Ok(Checkpoint {
            weights,
            state: TrainState {
                iteration: self.iteration,
                env_steps: self.env_steps,
                tracker: self.tracker,
                learning_rate: self.opt.lr,
                adam_step: self.opt.step,
                recent: self.recent.iter().cloned().collect(),
                episodes: self.episodes,
            },
        })
    }

    /// Continues from a checkpoint. Environments start fresh episodes (seeded apart from
    /// the original run's), so the episodes in flight at the checkpoint are lost.
    pub fn resume(spec: &JobSpec, ck: &Checkpoint) -> Result<Self, TrainError> {
        let mut t = Self::build(spec, ck.state.iteration)?;
        let saved: HashMap<String, Tensor> =
            candle_core::safetensors::load_buffer(&ck.weights, t.policy.device())?;
        t.policy.load(&saved)?;
        t.opt.load_state(&saved, ck.state.adam_step)?;
        t.opt.lr = ck.state.learning_rate;
        t.tracker = ck.state.tracker;
        t.iteration = ck.state.iteration;
        t.env_steps = ck.state.env_steps;
        t.episodes = ck.state.episodes;
        t.recent = ck.state.recent.iter().cloned().collect();
        Ok(t)
    }

    /// Mean return of the deterministic policy (mean action or most probable bin) over
    /// `episodes` fresh episodes, and their mean goal achievement.
    pub fn evaluate(&self, episodes: usize, seed: u64) -> Result<(f64, f64), TrainError> {
        let mut env = VecEnv::new(
            &self.spec.task,
            &self.spec.task_params,
            episodes,
            seed,
            u64::MAX,
        )
        .ok_or_else(|| TrainError::UnknownTask(self.spec.task.clone()))?;
        let ad = self.info.action_dim();
        let mut done: Vec<Option<Episode>> = vec![None; episodes];
        let mut actions = vec![0.0f32; episodes * ad];
        while done.iter().any(|d| d.is_none()) {
            let obs = self.policy.prepare(env.obs());
            let out = self
                .policy
                .actor_output(&self.policy.batch(&obs)?)?
                .flatten_all()?
                .to_vec1::<f32>()?;
            match self.policy.shape.head {
                HeadKind::Gaussian => actions.copy_from_slice(&out),
                HeadKind::Categorical { bins } => {
                    policy::argmax_bins(&out, bins, &mut actions);
                    actions
                        .iter_mut()
                        .for_each(|k| *k = policy::bin_value(*k, bins));
                }
            }
            let step = env.step(&actions);
            // `finished` lists the ended episodes in environment order.
            let mut finished = step.finished.iter();
            for (i, slot) in done.iter_mut().enumerate() {
                if step.terminated[i] || step.truncated[i] {
                    let e = finished.next().cloned();
                    if slot.is_none() {
                        *slot = e;
                    }
                }
            }
        }
        let eps: Vec<Episode> = done.into_iter().flatten().collect();
        let ret = eps.iter().map(|e| e.ret as f64).sum::<f64>() / eps.len() as f64;
        let ge = eps.iter().map(|e| self.episode_goal(e)).sum::<f64>() / eps.len() as f64;
        Ok((ret, ge))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(text: &str) -> JobSpec {
        JobSpec::from_json(text).unwrap()
    }

    /// Algorithm 2, line 10: after every update sigma >= sigma0 (1 - g), and g in [0, 1].
    /// The initial sigma starts below the floor and a high learning rate pushes it around.
    #[test]
    fn sigma_never_falls_below_the_floor_and_g_stays_in_unit_interval() {
        let mut t = Trainer::new(&spec(
            r#"{"task": "pendulum", "total_steps": 20480, "num_envs": 8, "seed": 3,
                "exploration": {"type": "gage", "sigma0": 0.4, "lambda": 0.5},
                "ppo": {"num_steps_per_env": 128, "actor_hidden": [16], "critic_hidden": [16],
                        "init_noise_std": 0.01, "learning_rate": 0.01, "schedule": "fixed"}}"#,
        ))
        .unwrap();
        let mut clamped_somewhere = false;
        let mut g_moved = false;
        while !t.done() {
            let m = t.iterate().unwrap();
            assert!((0.0..=1.0).contains(&m.g));
            g_moved |= m.g > 0.0;
            let floor = gage::sigma_lb(0.4, t.g());
            for s in t.policy().sigma().unwrap() {
                assert!(s as f64 >= floor - 1e-6, "sigma {s} < sigma_LB {floor}");
            }
            clamped_somewhere |= m.sigma_clamp_fraction > 0.0;
        }
        assert!(g_moved, "episodes finished and moved g");
        assert!(clamped_somewhere, "the test must exercise the clamp");
    }

    #[test]
    fn entropy_baseline_keeps_the_entropy_term_and_no_floor() {
        let mut t = Trainer::new(&spec(
            r#"{"task": "pendulum", "total_steps": 1024, "num_envs": 4, "seed": 3,
                "exploration": {"type": "entropy", "coef": 0.01},
                "ppo": {"num_steps_per_env": 256, "actor_hidden": [16], "critic_hidden": [16],
                        "init_noise_std": 0.01}}"#,
        ))
        .unwrap();
        assert_eq!(t.sigma_lb(), 0.0);
        let m = t.iterate().unwrap();
        // Without GAGE the sigma parameter is free to stay far below any GAGE floor.
        assert!(m.sigma_mean < 0.05, "{}", m.sigma_mean);
    }

    #[test]
    fn checkpoint_round_trip_restores_weights_and_state() {
        let s = spec(
            r#"{"task": "cartpole", "total_steps": 4096, "num_envs": 4, "seed": 9,
                "action_space": {"type": "discrete", "bins": 5},
                "ppo": {"num_steps_per_env": 64, "actor_hidden": [8], "critic_hidden": [8],
                        "empirical_normalization": true}}"#,
        );
        let mut t = Trainer::new(&s).unwrap();
        t.iterate().unwrap();
        t.iterate().unwrap();
        let ck = t.checkpoint().unwrap();
        let r = Trainer::resume(&s, &ck).unwrap();
        assert_eq!(r.checkpoint().unwrap().state, ck.state);
        assert_eq!(r.checkpoint().unwrap().weights, ck.weights);
        assert_eq!(r.policy().normalizer, t.policy().normalizer);
        assert!(r.policy().normalizer.as_ref().unwrap().count > 0);
    }
}
