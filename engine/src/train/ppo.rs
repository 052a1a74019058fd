//! The PPO run: rollouts from the vectorized environments, GAE, PPO epochs, GAGE's g and
//! floors, once per iteration.

use std::time::Instant;

use rand::SeedableRng;
use rand_pcg::Pcg64;

use super::{
    Checkpoint, Metrics, OptimizerState, Progress, Tensors, Timing, TrainError, TrainState,
};
use crate::env::VecEnv;
use crate::nn::Adam;
use crate::rl::policy::{ActorCritic, HeadKind, PolicyShape};
use crate::rl::ppo::{self, Rollout, UpdateTerms};
use crate::rl::rnd::{self, Rnd};
use crate::rl::{categorical, gage, gaussian};
use crate::spec::{ActionSpace, Exploration, JobSpec};
use crate::tasks::TaskInfo;

pub struct PpoRun {
    pub(super) spec: JobSpec,
    pub(super) progress: Progress,
    info: TaskInfo,
    env: VecEnv,
    policy: ActorCritic,
    opt: Adam,
    /// The novelty bonus, under `exploration: rnd`.
    rnd: Option<Rnd>,
}

/// What acting needs for one rollout: the sampling floor, fixed for the rollout, and
/// per-step buffers reused across its steps.
struct Acting {
    /// The sigma the rollout samples with (Gaussian heads).
    sigma: Vec<f32>,
    /// delta_z,LB the rollout smooths with (categorical heads under GAGE).
    dz_lb: Option<f64>,
    /// Raw Gaussian samples, or bin indices.
    actions: Vec<f32>,
    log_probs: Vec<f32>,
    /// Smoothed probabilities (categorical heads).
    probs: Vec<f32>,
    /// Actions in policy units, as the environments take them.
    env_actions: Vec<f32>,
    /// The actor's output and V(s) for every environment.
    output: Vec<f32>,
    values: Vec<f32>,
}

impl Acting {
    fn new(run: &PpoRun) -> Result<Self, TrainError> {
        let (n, ad) = (run.env.num_envs(), run.info.action_dim());
        let dist_width = match run.policy.shape.head {
            HeadKind::Gaussian => ad,
            HeadKind::Categorical { bins } => ad * bins,
        };
        Ok(Self {
            sigma: run.policy.sigma().to_vec(),
            dz_lb: run.delta_z_lb(),
            actions: vec![0.0; n * ad],
            log_probs: vec![0.0; n],
            probs: vec![0.0; n * dist_width],
            env_actions: vec![0.0; n * ad],
            output: vec![0.0; n * run.policy.output_width()],
            values: vec![0.0; n],
        })
    }
}

/// What a rollout gathers besides its transitions.
struct RolloutStats {
    /// Sum over steps and dimensions of the logits' range (categorical heads).
    logit_range_sum: f64,
    /// The least smoothed action probability sampled from (categorical heads).
    min_prob: f64,
    /// g_e of each episode that finished during the rollout.
    finished_goal: Vec<f64>,
    /// RND: the raw observation of every step (the predictor trains on them) and the sum
    /// of the intrinsic rewards given.
    raw_obs: Vec<f32>,
    intrinsic_sum: f64,
}

impl Default for RolloutStats {
    fn default() -> Self {
        Self {
            logit_range_sum: 0.0,
            min_prob: 1.0,
            finished_goal: Vec::new(),
            raw_obs: Vec::new(),
            intrinsic_sum: 0.0,
        }
    }
}

/// Seeds RND's networks apart from the policy's, so that adding RND leaves the policy's
/// initialization as it was.
const RND_SEED: u64 = 0x0052_4e44;

impl PpoRun {
    /// `epoch` separates the environments' seed streams of a resumed run.
    pub fn new(spec: &JobSpec, epoch: u64) -> Result<Self, TrainError> {
        let source = spec
            .task_source()
            .map_err(|p| TrainError::Task(p.to_string()))?;
        let env = VecEnv::new(&source, &spec.task_params, spec.num_envs, spec.seed, epoch);
        let info = env.info().clone();
        let head = match spec.action_space {
            ActionSpace::Continuous {} => HeadKind::Gaussian,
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
        let opt = Adam::new(policy.params.len(), spec.ppo.learning_rate);
        let rnd = match &spec.exploration {
            Exploration::Rnd(p) => Some(Rnd::new(
                p,
                info.obs_dim(),
                spec.num_envs,
                info.reward_scale as f64,
                &mut Pcg64::seed_from_u64(spec.seed ^ RND_SEED),
            )?),
            _ => None,
        };
        let mut t = Self {
            spec: spec.clone(),
            progress: Progress::new(spec.exploration.lambda(), super::PPO_EPISODE_WINDOW),
            info,
            env,
            policy,
            opt,
            rnd,
        };
        let floor = t.sigma_floor() as f32;
        t.policy.clamp_sigma(floor);
        Ok(t)
    }

    pub fn policy(&self) -> &ActorCritic {
        &self.policy
    }

    pub fn g(&self) -> f64 {
        self.progress.tracker.g
    }

    pub fn done(&self) -> bool {
        self.progress.env_steps >= self.spec.total_steps
    }

    /// What stands for g in eqs. 2 and 5 now: g, or the control schedule's position.
    fn floor_position(&self) -> f64 {
        self.spec.floor_position(self.g(), self.progress.env_steps)
    }

    /// sigma_LB now (0 without GAGE).
    pub fn sigma_lb(&self) -> f64 {
        self.spec
            .gage()
            .map(|g| gage::sigma_lb(g.sigma0(self.spec.algorithm), self.floor_position()))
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
        match (self.policy.shape.head, self.spec.gage()) {
            (HeadKind::Categorical { .. }, Some(g)) => Some(gage::delta_z_lb(
                g.delta_z0,
                g.delta_z1,
                self.floor_position(),
            )),
            _ => None,
        }
    }

    /// One iteration of algorithm 2: a rollout of `num_steps_per_env` steps (act, then
    /// process the environment's step), returns and advantages, the PPO update, then g
    /// and the sigma floor. Returns the iteration's metrics.
    pub fn iterate(&mut self) -> Result<Metrics, TrainError> {
        let started = Instant::now();
        let steps = self.spec.ppo.num_steps_per_env;
        let rows = steps * self.env.num_envs();
        // One stream per iteration: a resumed run draws what the original would have.
        let mut rng = Pcg64::new(
            ((self.spec.seed as u128) << 64) | self.progress.iteration as u128,
            0xda7a,
        );
        let mut acting = Acting::new(self)?;
        let mut rollout = Rollout::with_capacity(rows * self.info.obs_dim());
        let mut stats = RolloutStats::default();
        for _ in 0..steps {
            self.act(&mut acting, &mut rollout, &mut stats, &mut rng)?;
            self.process_env_step(&acting.env_actions, &mut rollout, &mut stats)?;
        }
        let collection_seconds = started.elapsed().as_secs_f64();

        let (advantages, returns) = self.compute_returns(&rollout)?;
        let update_started = Instant::now();
        let update = self.update(&rollout, &advantages, &returns, acting.dz_lb, &mut rng)?;
        let predictor = self.train_predictor(&stats.raw_obs, &mut rng)?;
        let update_seconds = update_started.elapsed().as_secs_f64();
        self.update_goal_achievement(&stats.finished_goal)?;

        self.progress.iteration += 1;
        self.progress.env_steps += rows as u64;
        let timing = Timing {
            steps: rows as u64,
            total_seconds: started.elapsed().as_secs_f64(),
            collection_seconds,
            update_seconds,
        };
        let mut values = self.named_values(&acting, &stats, &update, rows);
        if let (Some(rnd), Some(p)) = (&self.rnd, predictor) {
            values.extend([
                ("intrinsic_reward".into(), stats.intrinsic_sum / rows as f64),
                ("intrinsic_weight".into(), rnd.weight()),
                ("predictor_loss".into(), p.loss),
            ]);
        }
        Ok(self.progress.metrics(&self.info, values, timing))
    }

    /// Samples actions for every environment from the current observations, and stores
    /// what the update needs (normalized observation, action, log-probability, value,
    /// the distribution for the KL).
    fn act(
        &mut self,
        a: &mut Acting,
        r: &mut Rollout,
        stats: &mut RolloutStats,
        rng: &mut Pcg64,
    ) -> Result<(), TrainError> {
        let n = self.env.num_envs();
        if let Some(norm) = &mut self.policy.normalizer {
            norm.update(self.env.obs());
        }
        let obs = self.policy.prepare(self.env.obs());
        self.policy.forward(&obs, &mut a.output, &mut a.values)?;
        let out = &a.output;
        match self.policy.shape.head {
            HeadKind::Gaussian => {
                gaussian::sample(out, &a.sigma, rng, &mut a.actions, &mut a.log_probs);
                a.env_actions.copy_from_slice(&a.actions);
                r.dist.extend_from_slice(out);
                for _ in 0..n {
                    r.sigma.extend_from_slice(&a.sigma);
                }
            }
            HeadKind::Categorical { bins } => {
                categorical::sample(
                    out,
                    bins,
                    a.dz_lb,
                    rng,
                    &mut a.actions,
                    &mut a.log_probs,
                    &mut a.probs,
                );
                for (e, k) in a.env_actions.iter_mut().zip(&a.actions) {
                    *e = categorical::bin_value(*k, bins);
                }
                for z in out.chunks(bins) {
                    let max = z.iter().copied().fold(f32::NEG_INFINITY, f32::max);
                    let min = z.iter().copied().fold(f32::INFINITY, f32::min);
                    stats.logit_range_sum += (max - min) as f64;
                }
                stats.min_prob = a.probs.iter().fold(stats.min_prob, |m, &p| m.min(p as f64));
                r.dist.extend_from_slice(&a.probs);
            }
        }
        if self.rnd.is_some() {
            stats.raw_obs.extend_from_slice(self.env.obs());
        }
        r.obs.extend_from_slice(&obs);
        r.actions.extend_from_slice(&a.actions);
        r.log_probs.extend_from_slice(&a.log_probs);
        r.values.extend_from_slice(&a.values);
        Ok(())
    }

    /// Steps the environments and stores rewards and episode ends. A time-out is
    /// bootstrapped, r += gamma V(s_final), and the episode boundary then cuts GAE.
    fn process_env_step(
        &mut self,
        env_actions: &[f32],
        r: &mut Rollout,
        stats: &mut RolloutStats,
    ) -> Result<(), TrainError> {
        let od = self.info.obs_dim();
        let gamma = self.spec.ppo.gamma as f32;
        self.env.step(env_actions);
        let step = self.env.last_step();
        let mut rewards = step.rewards.clone();
        if let Some(rnd) = &mut self.rnd {
            // r = c_e r_ext + r_int(s'), before the time-out bootstrap, as rsl_rl adds it.
            let next = self.env.obs();
            rnd.observe(next, od);
            let intrinsic = rnd.intrinsic_rewards(&rnd.states(next, od))?;
            let c = rnd.params.extrinsic_coef as f32;
            for (r, i) in rewards.iter_mut().zip(&intrinsic) {
                *r = c * *r + i;
                stats.intrinsic_sum += *i as f64;
            }
        }
        let truncated: Vec<usize> = (0..rewards.len()).filter(|&i| step.truncated[i]).collect();
        r.dones
            .extend((0..rewards.len()).map(|i| step.terminated[i] || step.truncated[i]));
        if !truncated.is_empty() {
            let mut fin = Vec::with_capacity(truncated.len() * od);
            for &i in &truncated {
                fin.extend_from_slice(&step.final_obs[i * od..(i + 1) * od]);
            }
            let fin = self.policy.prepare(&fin);
            let mut v = vec![0.0; truncated.len()];
            self.policy.values(&fin, &mut v)?;
            for (&i, v) in truncated.iter().zip(v) {
                rewards[i] += gamma * v;
            }
        }
        r.rewards.extend_from_slice(&rewards);
        let source = self.spec.goal_source();
        for e in &step.finished {
            stats.finished_goal.push(self.progress.record(e, &source));
        }
        Ok(())
    }

    /// GAE(gamma, lambda) returns and normalized advantages, bootstrapped from the values
    /// of the observations the rollout ended on.
    fn compute_returns(&mut self, r: &Rollout) -> Result<(Vec<f32>, Vec<f32>), TrainError> {
        let cfg = &self.spec.ppo;
        let last_obs = self.policy.prepare(self.env.obs());
        let mut last_values = vec![0.0; self.env.num_envs()];
        self.policy.values(&last_obs, &mut last_values)?;
        let (mut advantages, returns) = ppo::gae(
            &r.rewards,
            &r.values,
            &r.dones,
            &last_values,
            cfg.gamma as f32,
            cfg.lam as f32,
        );
        ppo::normalize_advantages(&mut advantages);
        Ok((advantages, returns))
    }

    /// PPO's epochs over the rollout with the exploration method's terms: the entropy
    /// bonus (baseline), or GAGE's sigma floor / action smoothing and logit penalty.
    fn update(
        &mut self,
        r: &Rollout,
        advantages: &[f32],
        returns: &[f32],
        dz_lb: Option<f64>,
        rng: &mut Pcg64,
    ) -> Result<ppo::UpdateStats, TrainError> {
        let head = self.policy.shape.head;
        let (entropy_coef, logit_l2) = match &self.spec.exploration {
            Exploration::Gage(g) => (0.0, g.logit_l2),
            Exploration::Entropy { coef } => (coef.unwrap_or(0.0), 0.0),
            // Validation refuses maxinfo for PPO.
            Exploration::None {} | Exploration::Rnd(_) | Exploration::Maxinfo(_) => (0.0, 0.0),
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
        let stats = ppo::update(
            &mut self.policy,
            &mut self.opt,
            &self.spec.ppo,
            r,
            advantages,
            returns,
            terms,
            rng,
        )?;
        if !(stats.surrogate_loss.is_finite() && stats.value_loss.is_finite()) {
            return Err(TrainError::NonFinite(self.progress.iteration));
        }
        Ok(stats)
    }

    /// RND's predictor, trained on the rollout's states with PPO's epochs and minibatches.
    fn train_predictor(
        &mut self,
        raw_obs: &[f32],
        rng: &mut Pcg64,
    ) -> Result<Option<rnd::TrainStats>, TrainError> {
        let Some(rnd) = &mut self.rnd else {
            return Ok(None);
        };
        let states = rnd.states(raw_obs, self.info.obs_dim());
        let cfg = &self.spec.ppo;
        let s = rnd.train(&states, cfg.num_learning_epochs, cfg.num_mini_batches, rng)?;
        if !s.loss.is_finite() {
            return Err(TrainError::NonFinite(self.progress.iteration));
        }
        Ok(Some(s))
    }

    /// g_k+1 = lambda g_k + (1 - lambda) R over this iteration's episodes (alg. 2 line 9),
    /// then sigma >= sigma_LB(g_k+1) (line 10).
    fn update_goal_achievement(&mut self, finished_goal: &[f64]) -> Result<(), TrainError> {
        if !finished_goal.is_empty() {
            let mean = finished_goal.iter().sum::<f64>() / finished_goal.len() as f64;
            self.progress.tracker.update(mean);
        }
        let floor = self.sigma_floor() as f32;
        self.policy.clamp_sigma(floor);
        Ok(())
    }

    /// The iteration's algorithm columns, in their fixed order.
    fn named_values(
        &self,
        a: &Acting,
        stats: &RolloutStats,
        update: &ppo::UpdateStats,
        rows: usize,
    ) -> Vec<(String, f64)> {
        let avg = |v: &[f32]| v.iter().map(|&x| x as f64).sum::<f64>() / v.len().max(1) as f64;
        let mut values: Vec<(&str, f64)> = Vec::new();
        match self.policy.shape.head {
            HeadKind::Gaussian => values.extend([
                ("sigma_mean", avg(&a.sigma)),
                ("sigma_raw_mean", update.sigma_raw),
                ("sigma_lb", self.sigma_lb()),
                ("sigma_clamp_fraction", update.sigma_clamp_fraction),
            ]),
            HeadKind::Categorical { bins } => {
                let nan = f64::NAN;
                let ad = self.info.action_dim();
                values.extend([
                    ("logit_range", stats.logit_range_sum / (rows * ad) as f64),
                    ("delta_z_lb", a.dz_lb.unwrap_or(nan)),
                    ("min_action_prob", stats.min_prob),
                    (
                        "min_action_prob_floor",
                        a.dz_lb
                            .map(|dz| gage::min_probability_floor(dz, bins))
                            .unwrap_or(nan),
                    ),
                ]);
            }
        }
        values.extend([
            ("entropy", update.entropy),
            ("surrogate_loss", update.surrogate_loss),
            ("value_loss", update.value_loss),
            ("logit_loss", update.logit_loss),
            ("kl", update.kl),
            ("grad_norm", update.grad_norm),
            ("learning_rate", self.opt.lr),
        ]);
        values
            .into_iter()
            .map(|(k, v)| (k.to_string(), v))
            .collect()
    }

    /// Weights, normalizer, Adam moments and the loop's state; RND's networks, moments
    /// and running statistics.
    pub fn checkpoint(&self) -> Result<Checkpoint, TrainError> {
        let p = &self.policy;
        let (m, v) = self.opt.moments();
        let mut tensors = Tensors::default();
        tensors.extend(p.named("", &p.params)?);
        tensors.extend(p.named("adam.m.", m)?);
        tensors.extend(p.named("adam.v.", v)?);
        if let Some(n) = &p.normalizer {
            tensors.push_normalizer("obs_norm", n);
        }
        let mut optimizers = vec![OptimizerState {
            name: "adam".into(),
            step: self.opt.step,
            learning_rate: self.opt.lr,
        }];
        if let Some(rnd) = &self.rnd {
            tensors.extend(rnd.named()?);
            if let Some(n) = &rnd.state_norm {
                tensors.push_normalizer("rnd.state_norm", n);
            }
            tensors.push_normalizer("rnd.reward_norm", &rnd.reward_norm);
            tensors.push_f64("rnd.discounted", rnd.discounted.clone());
            tensors.push_f64("rnd.steps", vec![rnd.steps as f64]);
            optimizers.push(OptimizerState {
                name: "rnd_adam".into(),
                step: rnd.opt.step,
                learning_rate: rnd.opt.lr,
            });
        }
        Ok(Checkpoint {
            weights: tensors.encode()?,
            state: TrainState {
                progress: self.progress.clone(),
                optimizers,
            },
        })
    }

    pub fn resume(spec: &JobSpec, ck: &Checkpoint) -> Result<Self, TrainError> {
        let mut t = Self::new(spec, ck.state.progress.iteration)?;
        let saved = Tensors::decode(&ck.weights)?;
        let p = &mut t.policy;
        let mut params = std::mem::take(&mut p.params);
        p.load_named("", &saved.f32, &mut params)?;
        p.params = params;
        let (m, v) = t.opt.moments_mut();
        p.load_named("adam.m.", &saved.f32, m)?;
        p.load_named("adam.v.", &saved.f32, v)?;
        if let Some(n) = &mut p.normalizer {
            saved.load_normalizer("obs_norm", n)?;
        }
        let optimizer = |name: &str| {
            ck.state
                .optimizers
                .iter()
                .find(|o| o.name == name)
                .ok_or_else(|| TrainError::Checkpoint(format!("no optimizer state `{name}`")))
        };
        let o = optimizer("adam")?;
        t.opt.step = o.step;
        t.opt.lr = o.learning_rate;
        if let Some(rnd) = &mut t.rnd {
            rnd.load_named(&saved.f32)?;
            if let Some(n) = &mut rnd.state_norm {
                saved.load_normalizer("rnd.state_norm", n)?;
            }
            saved.load_normalizer("rnd.reward_norm", &mut rnd.reward_norm)?;
            rnd.discounted = saved.f64_values("rnd.discounted")?;
            rnd.steps = saved.count("rnd.steps")?;
            let o = optimizer("rnd_adam")?;
            rnd.opt.step = o.step;
            rnd.opt.lr = o.learning_rate;
        }
        t.progress = ck.state.progress.clone();
        Ok(t)
    }

    /// The deterministic policy's actions (policy units): the mean, or the most probable
    /// bin of each dimension.
    pub fn deterministic_actions(&self, raw_obs: &[f32]) -> Result<Vec<f32>, TrainError> {
        let out = self.policy.predict(&self.policy.prepare(raw_obs))?;
        Ok(match self.policy.shape.head {
            HeadKind::Gaussian => out,
            HeadKind::Categorical { bins } => {
                let mut actions = vec![0.0; out.len() / bins];
                categorical::argmax_bins(&out, bins, &mut actions);
                actions
                    .iter()
                    .map(|&k| categorical::bin_value(k, bins))
                    .collect()
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(text: &str) -> JobSpec {
        JobSpec::from_json(text).unwrap()
    }

    /// RND adds its bonus and trains its predictor with the update, logs its columns,
    /// and everything it holds survives a checkpoint: resuming and checkpointing again
    /// gives the same bytes.
    #[test]
    fn rnd_rewards_novelty_logs_it_and_checkpoints_whole() {
        let s = spec(
            r#"{"task": "pendulum", "total_steps": 4096, "num_envs": 8, "seed": 2,
                "exploration": {"type": "rnd", "state_normalization": true,
                                "weight_schedule": {"mode": "step", "final_step": 200,
                                                    "final_value": 0.5}},
                "ppo": {"num_steps_per_env": 128, "actor_hidden": [16], "critic_hidden": [16]}}"#,
        );
        let mut t = PpoRun::new(&s, 0).unwrap();
        let first = t.iterate().unwrap();
        let second = t.iterate().unwrap();
        let get = |m: &Metrics, k: &str| {
            m.values
                .iter()
                .find(|(n, _)| n == k)
                .map(|(_, v)| *v)
                .unwrap_or_else(|| panic!("no {k}"))
        };
        assert!(get(&first, "intrinsic_reward") > 0.0);
        // 128 vector steps per iteration: the step schedule switches during the second.
        assert_eq!(get(&first, "intrinsic_weight"), 1.0);
        assert_eq!(get(&second, "intrinsic_weight"), 0.5);
        assert!(
            get(&second, "predictor_loss") < get(&first, "predictor_loss"),
            "the predictor learns the states it sees"
        );
        let ck = t.checkpoint().unwrap();
        let resumed = PpoRun::resume(&s, &ck).unwrap();
        let (a, b) = (t.rnd.as_ref().unwrap(), resumed.rnd.as_ref().unwrap());
        assert_eq!(a.predictor_params, b.predictor_params);
        assert_eq!(a.target_params, b.target_params);
        assert_eq!(a.opt.moments(), b.opt.moments());
        assert_eq!((a.opt.step, a.opt.lr), (b.opt.step, b.opt.lr));
        assert_eq!(a.state_norm, b.state_norm);
        assert_eq!(a.reward_norm, b.reward_norm);
        assert_eq!((&a.discounted, a.steps), (&b.discounted, b.steps));
        assert_eq!(resumed.checkpoint().unwrap(), ck);
        // The checkpoint holds the networks and the running sums.
        let names = Tensors::decode(&ck.weights).unwrap();
        assert!(names.get("rnd.predictor.0.weight").is_some());
        assert!(names.get_f64("rnd.discounted").is_some());
    }

    #[test]
    fn rnd_is_refused_for_sac_and_its_fields_are_checked() {
        let bad = |text: &str| -> Vec<String> {
            JobSpec::from_json(text)
                .unwrap_err()
                .problems
                .into_iter()
                .map(|p| p.field)
                .collect()
        };
        assert_eq!(
            bad(
                r#"{"task": "pendulum", "total_steps": 10, "algorithm": "sac",
                    "exploration": {"type": "rnd"}}"#
            ),
            ["exploration.type"]
        );
        assert_eq!(
            bad(r#"{"task": "pendulum", "total_steps": 10,
                    "exploration": {"type": "rnd", "state_indices": [0, 3], "weight": -1,
                                    "learning_rate": 0}}"#),
            [
                "exploration.weight",
                "exploration.learning_rate",
                "exploration.state_indices"
            ]
        );
        assert_eq!(
            bad(r#"{"task": "pendulum", "total_steps": 10,
                    "exploration": {"type": "rnd", "predictor_hidden": []}}"#),
            ["exploration.predictor_hidden"]
        );
    }

    /// Algorithm 2, line 10: after every update sigma >= sigma0 (1 - g), and g in [0, 1].
    /// The initial sigma starts below the floor and a high learning rate pushes it around.
    #[test]
    fn sigma_never_falls_below_the_floor_and_g_stays_in_unit_interval() {
        let mut t = PpoRun::new(
            &spec(
                r#"{"task": "pendulum", "total_steps": 20480, "num_envs": 8, "seed": 3,
                "exploration": {"type": "gage", "sigma0": 0.4, "lambda": 0.5},
                "ppo": {"num_steps_per_env": 128, "actor_hidden": [16], "critic_hidden": [16],
                        "init_noise_std": 0.01, "learning_rate": 0.01, "schedule": "fixed"}}"#,
            ),
            0,
        )
        .unwrap();
        let mut clamped_somewhere = false;
        let mut g_moved = false;
        while !t.done() {
            let m = t.iterate().unwrap();
            assert!((0.0..=1.0).contains(&m.g));
            g_moved |= m.g > 0.0;
            let floor = gage::sigma_lb(0.4, t.g());
            for &s in t.policy().sigma() {
                assert!(s as f64 >= floor - 1e-6, "sigma {s} < sigma_LB {floor}");
            }
            clamped_somewhere |= m.get("sigma_clamp_fraction").unwrap() > 0.0;
        }
        assert!(g_moved, "episodes finished and moved g");
        assert!(clamped_somewhere, "the test must exercise the clamp");
    }

    /// The control schedules ignore g: a constant floor stays at sigma0 (delta_z0), a
    /// linear one falls with the steps done; the policy module carries the floor the
    /// run ended on.
    #[test]
    fn control_schedules_set_the_floor_from_the_steps_not_from_g() {
        let run = |task: &str, action_space: &str, floor: &str| {
            PpoRun::new(
                &spec(&format!(
                    r#"{{"task": "{task}", "total_steps": 4096, "num_envs": 8, "seed": 3,
                    "action_space": {action_space},
                    "exploration": {{"type": "gage", "sigma0": 0.4, "lambda": 0.5,
                                     "floor": "{floor}"}},
                    "ppo": {{"num_steps_per_env": 128, "actor_hidden": [16],
                            "critic_hidden": [16], "init_noise_std": 0.01}}}}"#
                )),
                0,
            )
            .unwrap()
        };
        let continuous = r#"{"type": "continuous"}"#;
        let discrete = r#"{"type": "discrete", "bins": 5}"#;
        let mut constant = run("pendulum", continuous, "constant");
        let mut linear = run("pendulum", continuous, "linear");
        let mut discrete_linear = run("cartpole", discrete, "linear");
        let mut discrete_constant = run("cartpole", discrete, "constant");
        let mut g_moved = false;
        while !constant.done() {
            constant.iterate().unwrap();
            linear.iterate().unwrap();
            discrete_linear.iterate().unwrap();
            discrete_constant.iterate().unwrap();
            g_moved |= constant.g() > 0.0 && discrete_constant.g() > 0.0;
            assert_eq!(constant.sigma_lb(), 0.4);
            for &s in constant.policy().sigma() {
                assert!(s as f64 >= 0.4 - 1e-6, "sigma {s} under the constant floor");
            }
            let done = linear.progress.env_steps as f64 / 4096.0;
            assert!((linear.sigma_lb() - 0.4 * (1.0 - done)).abs() < 1e-12);
            assert_eq!(discrete_constant.delta_z_lb(), Some(-4.0));
            let done = discrete_linear.progress.env_steps as f64 / 4096.0;
            let dz = discrete_linear.delta_z_lb().unwrap();
            assert!((dz - (-4.0 - 11.0 * done)).abs() < 1e-12, "{dz} at {done}");
        }
        assert!(g_moved, "g rose, and the floors did not follow it");
        assert_eq!(linear.sigma_lb(), 0.0, "the linear floor ends at 0");
        let floor = |t: &PpoRun| {
            crate::export::compile_checkpoint(&t.spec, &t.checkpoint().unwrap(), None)
                .unwrap()
                .metadata
                .floor
        };
        assert_eq!(floor(&constant).sigma_lb, Some(0.4));
        assert_eq!(floor(&linear).sigma_lb, Some(0.0));
        assert_eq!(floor(&discrete_constant).delta_z_lb, Some(-4.0));
    }

    #[test]
    fn entropy_baseline_keeps_the_entropy_term_and_no_floor() {
        let mut t = PpoRun::new(
            &spec(
                r#"{"task": "pendulum", "total_steps": 1024, "num_envs": 4, "seed": 3,
                "exploration": {"type": "entropy", "coef": 0.01},
                "ppo": {"num_steps_per_env": 256, "actor_hidden": [16], "critic_hidden": [16],
                        "init_noise_std": 0.01}}"#,
            ),
            0,
        )
        .unwrap();
        assert_eq!(t.sigma_lb(), 0.0);
        let m = t.iterate().unwrap();
        // Without GAGE the sigma parameter is free to stay far below any GAGE floor.
        let sigma = m.get("sigma_mean").unwrap();
        assert!(sigma < 0.05, "{sigma}");
    }

    #[test]
    fn checkpoint_round_trip_restores_weights_and_state() {
        let s = spec(
            r#"{"task": "cartpole", "total_steps": 4096, "num_envs": 4, "seed": 9,
                "action_space": {"type": "discrete", "bins": 5},
                "ppo": {"num_steps_per_env": 64, "actor_hidden": [8], "critic_hidden": [8],
                        "empirical_normalization": true}}"#,
        );
        let mut t = PpoRun::new(&s, 0).unwrap();
        t.iterate().unwrap();
        t.iterate().unwrap();
        let ck = t.checkpoint().unwrap();
        let r = PpoRun::resume(&s, &ck).unwrap();
        assert_eq!(r.checkpoint().unwrap().state, ck.state);
        assert_eq!(r.checkpoint().unwrap().weights, ck.weights);
        assert_eq!(r.policy().normalizer, t.policy().normalizer);
        assert!(r.policy().normalizer.as_ref().unwrap().count > 0);
    }

    /// The tensors keep the names, shapes and dtypes of the checkpoints the candle policy
    /// wrote, so stored checkpoints load and export.
    #[test]
    fn checkpoint_tensors_keep_their_names_and_shapes() {
        let s = spec(
            r#"{"task": "pendulum", "total_steps": 256, "num_envs": 2, "seed": 1,
                "ppo": {"num_steps_per_env": 64, "actor_hidden": [8], "critic_hidden": [4],
                        "empirical_normalization": true}}"#,
        );
        let mut t = PpoRun::new(&s, 0).unwrap();
        t.iterate().unwrap();
        let saved = Tensors::decode(&t.checkpoint().unwrap().weights).unwrap();
        let mut f32s: Vec<(String, Vec<usize>)> = saved
            .f32
            .iter()
            .map(|t| (t.name.clone(), t.shape.clone()))
            .collect();
        f32s.sort();
        let mut want = Vec::new();
        for prefix in ["", "adam.m.", "adam.v."] {
            for (name, shape) in [
                ("actor.0.bias", vec![8]),
                ("actor.0.weight", vec![8, 3]),
                ("actor.1.bias", vec![1]),
                ("actor.1.weight", vec![1, 8]),
                ("critic.0.bias", vec![4]),
                ("critic.0.weight", vec![4, 3]),
                ("critic.1.bias", vec![1]),
                ("critic.1.weight", vec![1, 4]),
                ("std", vec![1]),
            ] {
                want.push((format!("{prefix}{name}"), shape));
            }
        }
        want.sort();
        assert_eq!(f32s, want);
        let mut f64s: Vec<(&str, usize)> = saved
            .f64
            .iter()
            .map(|(n, d)| (n.as_str(), d.len()))
            .collect();
        f64s.sort();
        assert_eq!(
            f64s,
            [
                ("obs_norm.count", 1),
                ("obs_norm.mean", 3),
                ("obs_norm.var", 3)
            ]
        );
    }
}
