//! The SAC run (paper algorithm 1): act, store transitions, update from the replay buffer
//! at `updates_per_step` per environment step, update g after every finished episode.
//! Under `exploration: maxinfo` the update also carries MaxInfoSAC's ensemble.

use std::time::Instant;

use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

use super::{
    Checkpoint, Metrics, OptimizerState, Progress, Tensors, Timing, TrainError, TrainState,
};
use crate::env::VecEnv;
use crate::nn::{load_tensor, Adam, NamedTensor};
use crate::rl::gage;
use crate::rl::maxinfo::MaxInfo;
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
    /// MaxInfoSAC's ensemble, temperature and target policy, under `exploration: maxinfo`.
    maxinfo: Option<MaxInfo>,
    /// Fractional updates owed, so that `updates_per_step` holds on average.
    owed_updates: f64,
}

/// What one iteration sums up for its metrics row.
#[derive(Default)]
struct IterationStats {
    /// Sums over the updates, for their means.
    sums: SacStats,
    updates: u64,
    update_seconds: f64,
    /// Pre-tanh sigma of the actions the actor sampled.
    act_sigma_sum: f64,
    act_sigma_count: u64,
}

impl SacRun {
    /// `epoch` separates the environments' seed streams of a resumed run.
    pub fn new(spec: &JobSpec, epoch: u64) -> Result<Self, TrainError> {
        let source = spec
            .task_source()
            .map_err(|p| TrainError::Task(p.to_string()))?;
        let env = VecEnv::new(&source, &spec.task_params, spec.num_envs, spec.seed, epoch);
        let info = env.info().clone();
        let (od, ad) = (info.obs_dim(), info.action_dim());
        let mut init_rng = Pcg64::seed_from_u64(spec.seed);
        let cfg = &spec.sac;
        let mut nets = SacNets::new(od, ad, cfg, &mut init_rng)?;
        if let Exploration::Entropy { coef: Some(c) } = spec.exploration {
            if c > 0.0 {
                nets.log_alpha = c.ln() as f32;
            }
        }
        let gage = matches!(spec.exploration, Exploration::Gage(_));
        let opts = SacOptimizers::new(&nets, cfg, gage);
        let maxinfo = match &spec.exploration {
            Exploration::Maxinfo(p) => Some(MaxInfo::new(
                p,
                od,
                ad,
                info.reward_scale as f64,
                &nets.actor_params,
                &mut Pcg64::seed_from_u64(spec.seed ^ MAXINFO_SEED),
            )?),
            _ => None,
        };
        Ok(Self {
            spec: spec.clone(),
            progress: Progress::new(spec.exploration.lambda(), super::SAC_EPISODE_WINDOW),
            info,
            env,
            nets,
            opts,
            replay: ReplayBuffer::new(cfg.replay_size, od, ad),
            maxinfo,
            owed_updates: 0.0,
        })
    }

    /// sigma_LB now (0 without GAGE).
    pub fn sigma_lb(&self) -> f64 {
        let position = self
            .spec
            .floor_position(self.progress.tracker.g, self.progress.env_steps);
        self.spec.gage().map_or(0.0, |g| {
            gage::sigma_lb(g.sigma0(self.spec.algorithm), position)
        })
    }

    fn terms(&self) -> SacTerms {
        let cfg = &self.spec.sac;
        let (use_temperature, tune_temperature, alpha_mean, gage) = match &self.spec.exploration {
            Exploration::Gage(g) => (false, false, g.alpha_mean, true),
            Exploration::Entropy { coef: None } | Exploration::Maxinfo(_) => {
                (true, true, 0.0, false)
            }
            Exploration::Entropy { coef: Some(c) } => (*c > 0.0, false, 0.0, false),
            // Validation refuses rnd for SAC.
            Exploration::None {} | Exploration::Rnd(_) => (false, false, 0.0, false),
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

    /// Runs `log_every` environment steps (or up to `total_steps`) of algorithm 1: act,
    /// store the transitions and update g, then the updates owed; reports them.
    pub fn iterate(&mut self) -> Result<Metrics, TrainError> {
        let started = Instant::now();
        let n = self.env.num_envs();
        // One stream per iteration: a resumed run draws what the original would have.
        let mut rng = Pcg64::new(
            ((self.spec.seed as u128) << 64) | self.progress.iteration as u128,
            0x5ac,
        );
        let mut stats = IterationStats::default();
        let mut actions = vec![0.0f32; n * self.info.action_dim()];
        let mut steps = 0u64;
        while steps < self.spec.sac.log_every && self.progress.env_steps < self.spec.total_steps {
            let obs = self.env.obs().to_vec();
            self.act(&obs, &mut actions, &mut stats, &mut rng)?;
            self.process_env_step(&obs, &actions);
            steps += n as u64;
            self.update(&mut stats, &mut rng)?;
        }
        self.progress.iteration += 1;
        let total = started.elapsed().as_secs_f64();
        let timing = Timing {
            steps,
            total_seconds: total,
            collection_seconds: total - stats.update_seconds,
            update_seconds: stats.update_seconds,
        };
        let values = self.named_values(&stats)?;
        Ok(self.progress.metrics(&self.info, values, timing))
    }

    /// Uniform random actions until `learning_starts`, then the actor's samples at the
    /// sigma floor.
    fn act(
        &mut self,
        obs: &[f32],
        actions: &mut Vec<f32>,
        stats: &mut IterationStats,
        rng: &mut Pcg64,
    ) -> Result<(), TrainError> {
        if self.progress.env_steps < self.spec.sac.learning_starts {
            actions
                .iter_mut()
                .for_each(|a| *a = rng.random_range(-1.0..1.0));
            return Ok(());
        }
        let sigma_lb = self.sigma_lb();
        let s = self.nets.sample(obs, sigma_lb, rng)?;
        stats.act_sigma_sum += s.sigma.iter().map(|&x| x as f64).sum::<f64>();
        stats.act_sigma_count += s.sigma.len() as u64;
        *actions = s.action;
        Ok(())
    }

    /// Steps the environments, stores the transitions (the successor of an episode's
    /// last step is its final observation) and updates g after every finished episode.
    fn process_env_step(&mut self, obs: &[f32], actions: &[f32]) {
        let (od, ad) = (self.info.obs_dim(), self.info.action_dim());
        self.env.step(actions);
        let (out, next_obs) = (self.env.last_step(), self.env.obs());
        let n = out.rewards.len();
        for i in 0..n {
            let ended = out.terminated[i] || out.truncated[i];
            let next = if ended { &out.final_obs } else { next_obs };
            self.replay.push(
                &obs[i * od..(i + 1) * od],
                &actions[i * ad..(i + 1) * ad],
                out.rewards[i],
                &next[i * od..(i + 1) * od],
                out.terminated[i],
            );
        }
        let source = self.spec.goal_source();
        for e in &out.finished {
            // g <- lambda g + (1 - lambda) g_e after every episode (alg. 1, line 28).
            let g_e = self.progress.record(e, &source);
            self.progress.tracker.update(g_e);
        }
        self.progress.env_steps += n as u64;
    }

    /// The updates owed at `updates_per_step` per environment step. A resumed run starts
    /// with an empty buffer: it refills with the policy's own actions and updates again
    /// once a batch can be drawn without repeats piling up.
    fn update(&mut self, stats: &mut IterationStats, rng: &mut Pcg64) -> Result<(), TrainError> {
        let cfg = &self.spec.sac;
        if self.progress.env_steps < cfg.learning_starts || self.replay.len() < cfg.batch_size {
            return Ok(());
        }
        self.owed_updates += cfg.updates_per_step * self.env.num_envs() as f64;
        let t0 = Instant::now();
        let terms = self.terms();
        while self.owed_updates >= 1.0 {
            let batch = self.replay.sample(cfg.batch_size, rng);
            let s = sac::update(
                &mut self.nets,
                &mut self.opts,
                cfg,
                &batch,
                &terms,
                self.maxinfo.as_mut(),
                rng,
            )?;
            if !(s.critic_loss.is_finite() && s.actor_loss.is_finite()) {
                return Err(TrainError::NonFinite(self.progress.iteration));
            }
            stats.sums.critic_loss += s.critic_loss;
            stats.sums.actor_loss += s.actor_loss;
            stats.sums.mean_q += s.mean_q;
            stats.sums.entropy += s.entropy;
            stats.sums.sigma_mean += s.sigma_mean;
            let (sum, one) = (&mut stats.sums.info, &s.info);
            sum.intrinsic_reward += one.intrinsic_reward;
            sum.info_gain += one.info_gain;
            sum.disagreement += one.disagreement;
            sum.ensemble_loss += one.ensemble_loss;
            self.owed_updates -= 1.0;
            stats.updates += 1;
        }
        stats.update_seconds += t0.elapsed().as_secs_f64();
        Ok(())
    }

    /// The iteration's algorithm columns, in their fixed order.
    fn named_values(&self, stats: &IterationStats) -> Result<Vec<(String, f64)>, TrainError> {
        let updates = stats.updates;
        let per = |x: f64| {
            if updates > 0 {
                x / updates as f64
            } else {
                f64::NAN
            }
        };
        let sigma_mean = if stats.act_sigma_count > 0 {
            stats.act_sigma_sum / stats.act_sigma_count as f64
        } else {
            f64::NAN
        };
        let temperature = if self.terms().use_temperature {
            self.nets.temperature()
        } else {
            0.0
        };
        let mut values = vec![
            ("sigma_mean", sigma_mean),
            ("sigma_lb", self.sigma_lb()),
            ("temperature", temperature),
            ("critic_loss", per(stats.sums.critic_loss)),
            ("actor_loss", per(stats.sums.actor_loss)),
            ("mean_q", per(stats.sums.mean_q)),
            ("entropy", per(stats.sums.entropy)),
            ("updates", updates as f64),
            (
                "updates_per_second",
                updates as f64 / stats.update_seconds.max(1e-9),
            ),
        ];
        if let Some(mi) = &self.maxinfo {
            let info = &stats.sums.info;
            values.extend([
                ("intrinsic_reward", per(info.intrinsic_reward)),
                ("intrinsic_weight", mi.beta()),
                ("info_gain", per(info.info_gain)),
                ("disagreement", per(info.disagreement)),
                ("ensemble_loss", per(info.ensemble_loss)),
            ]);
        }
        Ok(values
            .into_iter()
            .map(|(k, v)| (k.to_string(), v))
            .collect())
    }

    /// tanh of the pre-tanh mean: the deterministic policy, in policy units.
    pub fn deterministic_actions(&self, obs: &[f32]) -> Result<Vec<f32>, TrainError> {
        let ad = self.info.action_dim();
        let out = self.nets.predict(obs)?;
        Ok(out
            .chunks(2 * ad)
            .flat_map(|row| row[..ad].iter().map(|m| m.tanh()))
            .collect())
    }

    fn optimizers(&self) -> Vec<(&str, &Adam)> {
        let mut o = vec![
            ("adam_actor", &self.opts.actor),
            ("adam_critic", &self.opts.critic),
            ("adam_temperature", &self.opts.temperature),
        ];
        if let Some(mi) = &self.maxinfo {
            o.extend([
                ("adam_ensemble", &mi.opt),
                ("adam_info_temperature", &mi.beta_opt),
            ]);
        }
        o
    }

    /// Networks (targets under `target.`), temperature, the three optimizers' moments and
    /// the loop's state, under stable names (an optimizer's moments as
    /// `{optimizer}.m.{tensor}` and `.v.`), so that stored checkpoints keep loading; under MaxInfoSAC also the ensemble,
    /// its moments, beta, the target policy (`target.actor.*`) and the three
    /// normalizers. The replay buffer is not saved.
    pub fn checkpoint(&self) -> Result<Checkpoint, TrainError> {
        let nets = &self.nets;
        let mut t = Tensors::default();
        t.extend(nets.actor_named("", &nets.actor_params)?);
        t.extend(nets.critic_named("", &nets.critic_params)?);
        t.extend(nets.critic_named("target.", &nets.target_params)?);
        t.extend([log_alpha("", nets.log_alpha)]);
        let o = &self.opts;
        let [(am, av), (cm, cv), (tm, tv)] =
            [&o.actor, &o.critic, &o.temperature].map(|adam| adam.moments());
        for (moment, actor, critic, temperature) in [("m", am, cm, tm), ("v", av, cv, tv)] {
            t.extend(nets.actor_named(&format!("adam_actor.{moment}."), actor)?);
            t.extend(nets.critic_named(&format!("adam_critic.{moment}."), critic)?);
            t.extend([log_alpha(
                &format!("adam_temperature.{moment}."),
                temperature[0],
            )]);
        }
        if let Some(mi) = &self.maxinfo {
            t.extend(mi.named()?);
            t.extend(nets.actor_named("target.", &mi.target_actor)?);
            t.push_normalizer("maxinfo.input_norm", &mi.input_norm);
            t.push_normalizer("maxinfo.output_norm", &mi.output_norm);
            t.push_normalizer("maxinfo.info_norm", &mi.info_norm);
        }
        Ok(Checkpoint {
            weights: t.encode()?,
            state: TrainState {
                progress: self.progress.clone(),
                optimizers: self
                    .optimizers()
                    .iter()
                    .map(|(name, o)| OptimizerState {
                        name: name.to_string(),
                        step: o.step,
                        learning_rate: o.lr,
                    })
                    .collect(),
            },
        })
    }

    pub fn resume(spec: &JobSpec, ck: &Checkpoint) -> Result<Self, TrainError> {
        let mut t = Self::new(spec, ck.state.progress.iteration)?;
        let saved = Tensors::decode(&ck.weights)?;
        let s = &saved.f32;
        let nets = &mut t.nets;
        let (mut actor, mut critic, mut target) = (
            std::mem::take(&mut nets.actor_params),
            std::mem::take(&mut nets.critic_params),
            std::mem::take(&mut nets.target_params),
        );
        nets.load_actor("", s, &mut actor)?;
        nets.load_critic("", s, &mut critic)?;
        nets.load_critic("target.", s, &mut target)?;
        (nets.actor_params, nets.critic_params, nets.target_params) = (actor, critic, target);
        let mut value = [0.0];
        load_tensor(s, "log_alpha", &[1], &mut value)?;
        nets.log_alpha = value[0];
        let o = &mut t.opts;
        let [(am, av), (cm, cv), (tm, tv)] =
            [&mut o.actor, &mut o.critic, &mut o.temperature].map(|adam| adam.moments_mut());
        for (moment, actor, critic, temperature) in [("m", am, cm, tm), ("v", av, cv, tv)] {
            t.nets
                .load_actor(&format!("adam_actor.{moment}."), s, actor)?;
            t.nets
                .load_critic(&format!("adam_critic.{moment}."), s, critic)?;
            let name = format!("adam_temperature.{moment}.log_alpha");
            load_tensor(s, &name, &[1], temperature)?;
        }
        if let Some(mi) = &mut t.maxinfo {
            mi.load_named(s)?;
            let mut target = std::mem::take(&mut mi.target_actor);
            t.nets.load_actor("target.", s, &mut target)?;
            mi.target_actor = target;
            saved.load_normalizer("maxinfo.input_norm", &mut mi.input_norm)?;
            saved.load_normalizer("maxinfo.output_norm", &mut mi.output_norm)?;
            saved.load_normalizer("maxinfo.info_norm", &mut mi.info_norm)?;
        }
        let mut optimizers = vec![
            ("adam_actor", &mut t.opts.actor),
            ("adam_critic", &mut t.opts.critic),
            ("adam_temperature", &mut t.opts.temperature),
        ];
        if let Some(mi) = &mut t.maxinfo {
            optimizers.extend([
                ("adam_ensemble", &mut mi.opt),
                ("adam_info_temperature", &mut mi.beta_opt),
            ]);
        }
        for (name, o) in optimizers {
            let s = ck
                .state
                .optimizers
                .iter()
                .find(|s| s.name == name)
                .ok_or_else(|| TrainError::Checkpoint(format!("no state for {name}")))?;
            o.step = s.step;
            o.lr = s.learning_rate;
        }
        t.progress = ck.state.progress.clone();
        Ok(t)
    }
}

/// Seeds MaxInfoSAC's ensemble apart from the networks, so that adding it leaves their
/// initialization as SAC's.
const MAXINFO_SEED: u64 = 0x004d_4958;

/// log alpha (or one of its moments) as the one-element tensor `{prefix}log_alpha`.
fn log_alpha(prefix: &str, value: f32) -> NamedTensor {
    NamedTensor {
        name: format!("{prefix}log_alpha"),
        shape: vec![1],
        data: vec![value],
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

    /// SAC under the control schedules: the constant floor stays at sigma0, the linear
    /// one reaches 0 at the run's last step.
    #[test]
    fn control_schedules_move_the_sac_floor_with_the_steps() {
        let run = |floor: &str| {
            let s = JobSpec::from_json(&format!(
                r#"{{"task": "pendulum", "algorithm": "sac", "total_steps": 600, "num_envs": 2,
                    "exploration": {{"type": "gage", "floor": "{floor}"}},
                    "sac": {{"actor_hidden": [8], "critic_hidden": [8], "learning_starts": 100,
                            "log_every": 300, "batch_size": 16}}}}"#
            ))
            .unwrap();
            let mut t = SacRun::new(&s, 0).unwrap();
            let mut floors = vec![t.sigma_lb()];
            for _ in 0..2 {
                t.iterate().unwrap();
                floors.push(t.sigma_lb());
            }
            floors
        };
        assert_eq!(run("constant"), [1.0, 1.0, 1.0]);
        assert_eq!(run("linear"), [1.0, 0.5, 0.0]);
    }

    /// MaxInfoSAC updates its ensemble and its temperature with every update, logs its
    /// columns, and everything it holds survives a checkpoint: resuming and checkpointing
    /// again gives the same bytes, and two runs resumed from it iterate alike.
    #[test]
    fn maxinfo_logs_its_terms_and_checkpoints_whole() {
        let s = JobSpec::from_json(
            r#"{"task": "pendulum", "algorithm": "sac", "total_steps": 900, "num_envs": 1,
                "exploration": {"type": "maxinfo", "ensemble_hidden": [16]},
                "sac": {"actor_hidden": [8], "critic_hidden": [8], "learning_starts": 100,
                        "log_every": 300, "batch_size": 16}}"#,
        )
        .unwrap();
        let mut t = SacRun::new(&s, 0).unwrap();
        let first = t.iterate().unwrap();
        for k in [
            "intrinsic_reward",
            "intrinsic_weight",
            "info_gain",
            "disagreement",
            "ensemble_loss",
        ] {
            let v = first.get(k).unwrap_or_else(|| panic!("no column {k}"));
            assert!(v.is_finite(), "{k} = {v}");
        }
        assert_ne!(first.get("intrinsic_weight"), Some(1.0), "beta was tuned");
        assert!(first.get("temperature").unwrap() > 0.0, "alpha is SAC-v2's");
        let ck = t.checkpoint().unwrap();
        let saved = Tensors::decode(&ck.weights).unwrap();
        for name in [
            "maxinfo.ensemble.4.0.weight",
            "target.actor.0.weight",
            "maxinfo.log_beta",
        ] {
            assert!(saved.get(name).is_some(), "no {name}");
        }
        let mut r = SacRun::resume(&s, &ck).unwrap();
        let again = r.checkpoint().unwrap();
        assert_eq!(again.state, ck.state);
        assert_eq!(again.weights, ck.weights);
        // The replay buffer is not saved, so compare a run resumed twice (but for the
        // wall clock).
        let mut r2 = SacRun::resume(&s, &ck).unwrap();
        let learned = |m: Metrics| -> Vec<(String, f64)> {
            m.values
                .into_iter()
                .filter(|(k, _)| k != "updates_per_second")
                .collect()
        };
        assert_eq!(
            learned(r.iterate().unwrap()),
            learned(r2.iterate().unwrap())
        );
    }

    #[test]
    fn maxinfo_is_refused_for_ppo_and_its_fields_are_checked() {
        let bad = |text: &str| {
            JobSpec::from_json(text)
                .unwrap_err()
                .problems
                .into_iter()
                .map(|p| (p.field, p.message))
                .collect::<Vec<_>>()
        };
        let ppo =
            bad(r#"{"task": "pendulum", "total_steps": 10, "exploration": {"type": "maxinfo"}}"#);
        assert_eq!(ppo.len(), 1, "{ppo:?}");
        assert_eq!(ppo[0].0, "exploration.type");
        assert!(
            ppo[0].1.contains("SAC's information-gain baseline"),
            "{ppo:?}"
        );
        let fields: Vec<String> = bad(
            r#"{"task": "pendulum", "total_steps": 10, "algorithm": "sac",
                "exploration": {"type": "maxinfo", "ensemble_size": 1, "learning_rate": 0}}"#,
        )
        .into_iter()
        .map(|(f, _)| f)
        .collect();
        assert_eq!(
            fields,
            ["exploration.ensemble_size", "exploration.learning_rate"]
        );
    }

    /// The checkpoint's tensor names and shapes, which stored checkpoints rely on.
    #[test]
    fn checkpoint_tensors_keep_their_names_and_shapes() {
        let s = JobSpec::from_json(
            r#"{"task": "pendulum", "algorithm": "sac", "total_steps": 100, "num_envs": 1,
                "sac": {"actor_hidden": [8], "critic_hidden": [4]}}"#,
        )
        .unwrap();
        let t = SacRun::new(&s, 0).unwrap();
        let saved = Tensors::decode(&t.checkpoint().unwrap().weights).unwrap();
        let mut got: Vec<(String, Vec<usize>)> = saved
            .f32
            .iter()
            .map(|t| (t.name.clone(), t.shape.clone()))
            .collect();
        got.sort();
        let actor = [
            ("actor.0.bias", vec![8]),
            ("actor.0.weight", vec![8, 3]),
            ("actor.1.bias", vec![2]),
            ("actor.1.weight", vec![2, 8]),
        ];
        let critic = |q: &str| {
            [
                (format!("{q}.0.bias"), vec![4]),
                (format!("{q}.0.weight"), vec![4, 4]),
                (format!("{q}.1.bias"), vec![1]),
                (format!("{q}.1.weight"), vec![1, 4]),
            ]
        };
        let mut want: Vec<(String, Vec<usize>)> = Vec::new();
        for prefix in ["", "adam_actor.m.", "adam_actor.v."] {
            want.extend(
                actor
                    .iter()
                    .map(|(n, s)| (format!("{prefix}{n}"), s.clone())),
            );
        }
        for prefix in ["", "target.", "adam_critic.m.", "adam_critic.v."] {
            for q in ["q1", "q2"] {
                want.extend(
                    critic(q)
                        .into_iter()
                        .map(|(n, s)| (format!("{prefix}{n}"), s)),
                );
            }
        }
        for prefix in ["", "adam_temperature.m.", "adam_temperature.v."] {
            want.push((format!("{prefix}log_alpha"), vec![1]));
        }
        want.sort();
        assert_eq!(got, want);
        assert!(saved.f64.is_empty());
    }
}
