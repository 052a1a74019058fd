//! The SAC run (paper algorithm 1): act, store transitions, update from the replay buffer
//! at `updates_per_step` per environment step, update g after every finished episode.

use std::collections::HashMap;
use std::time::Instant;

use candle_core::{Tensor, Var};
use candle_nn::VarMap;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

use super::{
    serialize, Checkpoint, Metrics, OptimizerState, Progress, Timing, TrainError, TrainState,
};
use crate::env::{Episode, VecEnv};
use crate::rl::adam::Adam;
use crate::rl::gage;
use crate::rl::mlp::named_vars;
use crate::rl::replay::ReplayBuffer;
use crate::rl::sac::{self, SacNets, SacOptimizers, SacStats, SacTerms};
use crate::spec::{Exploration, JobSpec};
use crate::tasks::TaskInfo;

pub struct SacRun {
    pub(super) spec: JobSpec,
    pub(super) progress: Progress,
    info: TaskInfo,
    env: VecEnv,
    nets: SacNets,
    opts: SacOptimizers,
    replay: ReplayBuffer,
    /// Fractional updates owed, so that `updates_per_step` holds on average.
    owed_updates: f64,
}

impl SacRun {
    /// `epoch` separates the environments' seed streams of a resumed run.
    pub fn new(spec: &JobSpec, epoch: u64) -> Result<Self, TrainError> {
        let env = VecEnv::new(
            &spec.task,
            &spec.task_params,
            spec.num_envs,
            spec.seed,
            epoch,
        )
        .ok_or_else(|| TrainError::UnknownTask(spec.task.clone()))?;
        let info = env.info().clone();
        let (od, ad) = (info.obs_dim(), info.action_dim());
        let mut init_rng = Pcg64::seed_from_u64(spec.seed);
        let cfg = &spec.sac;
        let nets = SacNets::new(od, ad, cfg, &mut init_rng)?;
        if let Exploration::Entropy { coef: Some(c) } = spec.exploration {
            if c > 0.0 {
                nets.log_alpha
                    .set(&Tensor::new(&[c.ln() as f32], nets.device())?)?;
            }
        }
        let gage = matches!(spec.exploration, Exploration::Gage(_));
        let opts = SacOptimizers::new(&nets, cfg, gage)?;
        Ok(Self {
            spec: spec.clone(),
            progress: Progress::new(spec.exploration.lambda(), super::SAC_EPISODE_WINDOW),
            info,
            env,
            nets,
            opts,
            replay: ReplayBuffer::new(cfg.replay_size, od, ad),
            owed_updates: 0.0,
        })
    }

    /// sigma_LB now (0 without GAGE).
    pub fn sigma_lb(&self) -> f64 {
        match &self.spec.exploration {
            Exploration::Gage(g) => {
                gage::sigma_lb(g.sigma0(self.spec.algorithm), self.progress.tracker.g)
            }
            _ => 0.0,
        }
    }

    fn terms(&self) -> SacTerms {
        let cfg = &self.spec.sac;
        let (use_temperature, tune_temperature, alpha_mean, gage) = match &self.spec.exploration {
            Exploration::Gage(g) => (false, false, g.alpha_mean, true),
            Exploration::Entropy { coef: None } => (true, true, 0.0, false),
            Exploration::Entropy { coef: Some(c) } => (*c > 0.0, false, 0.0, false),
            Exploration::None => (false, false, 0.0, false),
        };
        SacTerms {
            sigma_lb: self.sigma_lb(),
            use_temperature,
            tune_temperature,
            alpha_mean,
            target_entropy: cfg
                .target_entropy
                .unwrap_or(-(self.info.action_dim() as f64)),
            max_grad_norm: cfg.max_grad_norm(gage),
        }
    }

    /// Runs `log_every` environment steps (or up to `total_steps`) and reports them.
    pub fn iterate(&mut self) -> Result<Metrics, TrainError> {
        let started = Instant::now();
        let cfg = self.spec.sac.clone();
        let n = self.env.num_envs();
        let (od, ad) = (self.info.obs_dim(), self.info.action_dim());
        // One stream per iteration: a resumed run draws what the original would have.
        let mut rng = Pcg64::new(
            ((self.spec.seed as u128) << 64) | self.progress.iteration as u128,
            0x5ac,
        );
        let source = self.spec.goal_source();
        let mut steps = 0u64;
        let mut update_seconds = 0.0;
        let mut updates = 0u64;
        let mut sums = SacStats::default();
        let mut act_sigma = (0.0f64, 0u64);
        let mut actions = vec![0.0f32; n * ad];
        while steps < cfg.log_every && self.progress.env_steps < self.spec.total_steps {
            let obs = self.env.obs().to_vec();
            if self.progress.env_steps < cfg.learning_starts {
                actions
                    .iter_mut()
                    .for_each(|a| *a = rng.random_range(-1.0..1.0));
            } else {
                let s = self
                    .nets
                    .sample(&self.nets.batch(&obs, od)?, self.sigma_lb(), &mut rng)?;
                actions = s.action.flatten_all()?.to_vec1::<f32>()?;
                let sig = s.sigma.flatten_all()?.to_vec1::<f32>()?;
                act_sigma.0 += sig.iter().map(|&x| x as f64).sum::<f64>();
                act_sigma.1 += sig.len() as u64;
            }
            let out = self.env.step(&actions);
            let rewards = out.rewards.clone();
            let terminated = out.terminated.clone();
            let ended: Vec<bool> = (0..n)
                .map(|i| out.terminated[i] || out.truncated[i])
                .collect();
            let final_obs = out.final_obs.clone();
            let finished: Vec<Episode> = out.finished.clone();
            let next_obs = self.env.obs();
            for i in 0..n {
                // The successor of the last step of an episode is its final observation.
                let next = if ended[i] { &final_obs } else { next_obs };
                self.replay.push(
                    &obs[i * od..(i + 1) * od],
                    &actions[i * ad..(i + 1) * ad],
                    rewards[i],
                    &next[i * od..(i + 1) * od],
                    terminated[i],
                );
            }
            for e in &finished {
                // g <- lambda g + (1 - lambda) g_e after every episode (alg. 1, line 28).
                let g_e = self.progress.record(e, &source);
                self.progress.tracker.update(g_e);
            }
            self.progress.env_steps += n as u64;
            steps += n as u64;

            // A resumed run starts with an empty buffer: it refills with the policy's own
            // actions and updates again once a batch can be drawn without repeats piling up.
            if self.progress.env_steps >= cfg.learning_starts && self.replay.len() >= cfg.batch_size
            {
                self.owed_updates += cfg.updates_per_step * n as f64;
                let t0 = Instant::now();
                let terms = self.terms();
                while self.owed_updates >= 1.0 {
                    let batch = self.replay.sample(cfg.batch_size, &mut rng);
                    let s =
                        sac::update(&self.nets, &mut self.opts, &cfg, &batch, &terms, &mut rng)?;
                    if !(s.critic_loss.is_finite() && s.actor_loss.is_finite()) {
                        return Err(TrainError::NonFinite(self.progress.iteration));
                    }
                    sums.critic_loss += s.critic_loss;
                    sums.actor_loss += s.actor_loss;
                    sums.mean_q += s.mean_q;
                    sums.entropy += s.entropy;
                    sums.sigma_mean += s.sigma_mean;
                    self.owed_updates -= 1.0;
                    updates += 1;
                }
                update_seconds += t0.elapsed().as_secs_f64();
            }
        }
        self.progress.iteration += 1;
        let total = started.elapsed().as_secs_f64();
        let per = |x: f64| {
            if updates > 0 {
                x / updates as f64
            } else {
                f64::NAN
            }
        };
        let values = vec![
            (
                "sigma_mean",
                if act_sigma.1 > 0 {
                    act_sigma.0 / act_sigma.1 as f64
                } else {
                    f64::NAN
                },
            ),
            ("sigma_lb", self.sigma_lb()),
            (
                "temperature",
                if self.terms().use_temperature {
                    self.nets.temperature()?
                } else {
                    0.0
                },
            ),
            ("critic_loss", per(sums.critic_loss)),
            ("actor_loss", per(sums.actor_loss)),
            ("mean_q", per(sums.mean_q)),
            ("entropy", per(sums.entropy)),
            ("updates", updates as f64),
            (
                "updates_per_second",
                updates as f64 / update_seconds.max(1e-9),
            ),
        ];
        let timing = Timing {
            steps,
            total_seconds: total,
            collection_seconds: total - update_seconds,
            update_seconds,
        };
        Ok(self.progress.metrics(
            &self.info,
            values
                .into_iter()
                .map(|(k, v)| (k.to_string(), v))
                .collect(),
            timing,
        ))
    }

    /// tanh of the pre-tanh mean: the deterministic policy, in policy units.
    pub fn deterministic_actions(&self, obs: &[f32]) -> Result<Vec<f32>, TrainError> {
        let (mean, _) = self
            .nets
            .actor_dist(&self.nets.batch(obs, self.info.obs_dim())?, 0.0)?;
        Ok(mean.tanh()?.flatten_all()?.to_vec1::<f32>()?)
    }

    fn optimizers(&self) -> [&Adam; 3] {
        [&self.opts.actor, &self.opts.critic, &self.opts.temperature]
    }

    /// Networks (targets under `target.`), temperature, the three optimizers' moments and
    /// the loop's state. The replay buffer is not saved.
    pub fn checkpoint(&self) -> Result<Checkpoint, TrainError> {
        let mut tensors: Vec<(String, Tensor)> = Vec::new();
        let mut add = |map: &VarMap, prefix: &str| {
            for (k, v) in named_vars(map) {
                tensors.push((format!("{prefix}{k}"), v.as_tensor().clone()));
            }
        };
        add(&self.nets.actor_vars, "");
        add(&self.nets.critic_vars, "");
        add(&self.nets.target_vars, "target.");
        for o in self.optimizers() {
            tensors.extend(o.state()?);
        }
        Ok(Checkpoint {
            weights: serialize(&tensors)?,
            state: TrainState {
                progress: self.progress.clone(),
                optimizers: self
                    .optimizers()
                    .iter()
                    .map(|o| OptimizerState {
                        name: o.name().to_string(),
                        step: o.step,
                        learning_rate: o.lr,
                    })
                    .collect(),
            },
        })
    }

    pub fn resume(spec: &JobSpec, ck: &Checkpoint) -> Result<Self, TrainError> {
        let mut t = Self::new(spec, ck.state.progress.iteration)?;
        let saved: HashMap<String, Tensor> =
            candle_core::safetensors::load_buffer(&ck.weights, t.nets.device())?;
        let load = |map: &VarMap, prefix: &str| -> Result<(), TrainError> {
            for (k, v) in named_vars(map) {
                let name = format!("{prefix}{k}");
                let saved = saved
                    .get(&name)
                    .ok_or_else(|| TrainError::Checkpoint(format!("lacks `{name}`")))?;
                Var::set(&v, saved)?;
            }
            Ok(())
        };
        load(&t.nets.actor_vars, "")?;
        load(&t.nets.critic_vars, "")?;
        load(&t.nets.target_vars, "target.")?;
        for o in [
            &mut t.opts.actor,
            &mut t.opts.critic,
            &mut t.opts.temperature,
        ] {
            let s = ck
                .state
                .optimizers
                .iter()
                .find(|s| s.name == o.name())
                .ok_or_else(|| TrainError::Checkpoint(format!("no state for {}", o.name())))?;
            o.load_state(&saved, s.step)?;
            o.lr = s.learning_rate;
        }
        t.progress = ck.state.progress.clone();
        Ok(t)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn checkpoint_round_trip_restores_networks_targets_and_optimizers() {
        let s = JobSpec::from_json(
            r#"{"task": "pendulum", "algorithm": "sac", "total_steps": 600, "num_envs": 2,
                "sac": {"actor_hidden": [8], "critic_hidden": [8], "learning_starts": 100,
                        "log_every": 300, "batch_size": 16}}"#,
        )
        .unwrap();
        let mut t = SacRun::new(&s, 0).unwrap();
        let m = t.iterate().unwrap();
        assert!(m.get("updates").unwrap() > 0.0);
        let ck = t.checkpoint().unwrap();
        let r = SacRun::resume(&s, &ck).unwrap();
        let again = r.checkpoint().unwrap();
        assert_eq!(again.state, ck.state);
        assert_eq!(again.weights, ck.weights);
    }
}
