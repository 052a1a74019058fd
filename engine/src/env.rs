//! Vectorized environments: `num_envs` copies of a task stepped in parallel (rayon), with
//! auto-reset, per-copy seeding from (seed, epoch, index), and termination kept apart from
//! time-out so that learners bootstrap on time-outs.
//!
//! Actions come in the policy's units, `[-1, 1]` per dimension; they are clipped to that
//! range and mapped linearly onto the task's bounds.

use rand_pcg::Pcg64;
use rayon::prelude::*;

use crate::tasks::{self, ActionCosts, RewardModel, Task, TaskInfo, TaskParams, TaskSource};

/// A finished episode.
#[derive(Clone, Debug, PartialEq)]
pub struct Episode {
    pub ret: f32,
    /// Goal reward over its maximum for the full episode length (0 without goal terms).
    pub goal_achievement: f32,
    pub length: usize,
    /// The task's episode metrics (e.g. `gym_return`), in `TaskInfo::episode_metrics` order.
    pub metrics: Vec<f32>,
    pub terminated: bool,
}

struct Slot {
    task: Box<dyn Task>,
    rng: Pcg64,
    t: usize,
    ret: f32,
    goal: f32,
    metrics: Vec<f32>,
    step_terms: Vec<f32>,
    step_metrics: Vec<f32>,
    scaled: Vec<f32>,
    /// The action in policy units as the penalties see it (`ActionCosts::Clipped`).
    clipped: Vec<f32>,
}

/// What one vectorized step produced. `final_obs` rows are meaningful where an episode
/// ended (`terminated` or `truncated`); `obs` already holds the next episode's start.
pub struct StepOut {
    pub rewards: Vec<f32>,
    pub terminated: Vec<bool>,
    pub truncated: Vec<bool>,
    pub final_obs: Vec<f32>,
    pub finished: Vec<Episode>,
}

pub struct VecEnv {
    slots: Vec<Slot>,
    info: TaskInfo,
    /// `info`'s action bounds, once.
    bounds: Vec<(f32, f32)>,
    model: RewardModel,
    action_costs: ActionCosts,
    obs: Vec<f32>,
    out: StepOut,
}

/// The seed stream of one copy: distinct for every (seed, epoch, index).
fn copy_rng(seed: u64, epoch: u64, index: usize) -> Pcg64 {
    Pcg64::new(((seed as u128) << 64) | epoch as u128, index as u128)
}

impl VecEnv {
    /// `epoch` separates the seed streams of a resumed run from the original's.
    pub fn new(
        source: &TaskSource,
        params: &TaskParams,
        num_envs: usize,
        seed: u64,
        epoch: u64,
    ) -> Self {
        let info = source.info().clone();
        let model = RewardModel::new(&info, params);
        let (od, ad) = (info.obs_dim(), info.action_dim());
        let mut slots = Vec::with_capacity(num_envs);
        let mut obs = vec![0.0; num_envs * od];
        for (i, o) in obs.chunks_mut(od).enumerate() {
            let mut task = source.make();
            let mut rng = copy_rng(seed, epoch, i);
            task.reset(&mut rng);
            task.observe(o);
            slots.push(Slot {
                task,
                rng,
                t: 0,
                ret: 0.0,
                goal: 0.0,
                metrics: vec![0.0; info.episode_metrics.len()],
                step_terms: vec![0.0; info.reward_terms.len()],
                step_metrics: vec![0.0; info.episode_metrics.len()],
                scaled: vec![0.0; ad],
                clipped: vec![0.0; ad],
            });
        }
        Self {
            out: StepOut {
                rewards: vec![0.0; num_envs],
                terminated: vec![false; num_envs],
                truncated: vec![false; num_envs],
                final_obs: vec![0.0; num_envs * od],
                finished: Vec::new(),
            },
            slots,
            bounds: info.all_action_bounds(),
            info,
            model,
            action_costs: params.action_costs,
            obs,
        }
    }

    pub fn info(&self) -> &TaskInfo {
        &self.info
    }

    pub fn reward_model(&self) -> &RewardModel {
        &self.model
    }

    pub fn num_envs(&self) -> usize {
        self.slots.len()
    }

    /// Current observations, `[num_envs, obs_dim]`.
    pub fn obs(&self) -> &[f32] {
        &self.obs
    }

    /// Copy `i`'s task, as the last step left it.
    pub fn task(&self, i: usize) -> &dyn Task {
        self.slots[i].task.as_ref()
    }

    /// Copy `i`'s unweighted reward term values of the last step.
    pub fn step_terms(&self, i: usize) -> &[f32] {
        &self.slots[i].step_terms
    }

    /// What the last [`VecEnv::step`] produced, beside the observations it left.
    pub fn last_step(&self) -> &StepOut {
        &self.out
    }

    /// Steps every copy with its row of `actions` (`[num_envs, action_dim]`, policy units).
    pub fn step(&mut self, actions: &[f32]) -> &StepOut {
        let (od, ad) = (self.info.obs_dim(), self.info.action_dim());
        let (bounds, model, costs) = (&self.bounds, &self.model, self.action_costs);
        let out = &mut self.out;
        let finished: Vec<Option<Episode>> = self
            .slots
            .par_iter_mut()
            .zip(self.obs.par_chunks_mut(od))
            .zip(out.final_obs.par_chunks_mut(od))
            .zip(actions.par_chunks(ad))
            .zip(out.rewards.par_iter_mut())
            .zip(
                out.terminated
                    .par_iter_mut()
                    .zip(out.truncated.par_iter_mut()),
            )
            .map(
                |(((((slot, obs), final_obs), action), reward), (term, trunc))| {
                    for ((s, &a), &b) in slot.scaled.iter_mut().zip(action).zip(bounds) {
                        *s = tasks::to_task_units(a, b);
                    }
                    let charged = match costs {
                        ActionCosts::PolicyOutput => action,
                        ActionCosts::Clipped => {
                            for (c, &a) in slot.clipped.iter_mut().zip(action) {
                                *c = a.clamp(-1.0, 1.0);
                            }
                            &slot.clipped
                        }
                    };
                    let r = slot.task.step(
                        &slot.scaled,
                        charged,
                        &mut slot.step_terms,
                        &mut slot.step_metrics,
                    );
                    let (total, goal) = model.reward(&slot.step_terms);
                    slot.t += 1;
                    slot.ret += total;
                    slot.goal += goal;
                    for (m, v) in slot.metrics.iter_mut().zip(&slot.step_metrics) {
                        *m += v;
                    }
                    *reward = total;
                    *term = r.terminated;
                    *trunc = !r.terminated && slot.t >= model.episode_length;
                    if !(*term || *trunc) {
                        slot.task.observe(obs);
                        return None;
                    }
                    slot.task.observe(final_obs);
                    let episode = Episode {
                        ret: slot.ret,
                        goal_achievement: model.goal_achievement(slot.goal),
                        length: slot.t,
                        metrics: slot.metrics.clone(),
                        terminated: r.terminated,
                    };
                    slot.task.reset(&mut slot.rng);
                    slot.task.observe(obs);
                    slot.t = 0;
                    slot.ret = 0.0;
                    slot.goal = 0.0;
                    slot.metrics.iter_mut().for_each(|m| *m = 0.0);
                    Some(episode)
                },
            )
            .collect();
        out.finished.clear();
        out.finished.extend(finished.into_iter().flatten());
        &self.out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(seed: u64, steps: usize) -> (Vec<f32>, Vec<Episode>) {
        let mut env = VecEnv::new(
            &TaskSource::catalog("cartpole").unwrap(),
            &TaskParams::default(),
            4,
            seed,
            0,
        );
        let mut episodes = Vec::new();
        for t in 0..steps {
            let a: Vec<f32> = (0..4)
                .map(|i| ((t * 7 + i * 3) % 5) as f32 / 2.0 - 1.0)
                .collect();
            episodes.extend(env.step(&a).finished.iter().cloned());
        }
        (env.obs().to_vec(), episodes)
    }

    #[test]
    fn same_seed_same_trajectories_and_copies_differ() {
        let (a, ea) = run(5, 300);
        let (b, eb) = run(5, 300);
        assert_eq!(a, b);
        assert_eq!(ea, eb);
        assert!(!ea.is_empty(), "the fixed action pattern must end episodes");
        assert_ne!(a[0..4], a[4..8], "copies are seeded differently");
        let (c, _) = run(6, 300);
        assert_ne!(a, c);
    }

    #[test]
    fn time_outs_are_not_terminations() {
        let params = TaskParams {
            episode_length: Some(10),
            ..TaskParams::default()
        };
        let mut env = VecEnv::new(&TaskSource::catalog("pendulum").unwrap(), &params, 3, 1, 0);
        for t in 1..=25 {
            let out = env.step(&[0.0, 0.0, 0.0]);
            let ended = t % 10 == 0;
            assert!(out.truncated.iter().all(|&x| x == ended));
            assert!(out.terminated.iter().all(|&x| !x));
            assert_eq!(out.finished.len(), if ended { 3 } else { 0 });
            if ended {
                assert!(out.finished.iter().all(|e| e.length == 10 && !e.terminated));
            }
        }
    }

    #[test]
    fn actions_map_onto_task_bounds() {
        let mut env = VecEnv::new(
            &TaskSource::catalog("pendulum").unwrap(),
            &TaskParams::default(),
            1,
            1,
            0,
        );
        env.step(&[5.0]);
        assert_eq!(env.slots[0].scaled, [2.0]);
        env.step(&[-0.5]);
        assert_eq!(env.slots[0].scaled, [-1.0]);
    }

    /// Mountain car's energy term is -a^2: on the raw output a push of 3 costs 9, on the
    /// clipped action 1, and within the bounds both agree.
    #[test]
    fn action_costs_see_the_raw_or_the_clipped_output() {
        let energy = |costs: ActionCosts, a: f32| {
            let params = TaskParams {
                action_costs: costs,
                ..TaskParams::default()
            };
            let source = TaskSource::catalog("mountain_car").unwrap();
            let mut env = VecEnv::new(&source, &params, 1, 1, 0);
            env.step(&[a]);
            env.step_terms(0)[1]
        };
        assert_eq!(energy(ActionCosts::PolicyOutput, 3.0), -9.0);
        assert_eq!(energy(ActionCosts::Clipped, 3.0), -1.0);
        assert_eq!(energy(ActionCosts::Clipped, -3.0), -1.0);
        assert_eq!(energy(ActionCosts::Clipped, 0.5), -0.25);
        assert_eq!(energy(ActionCosts::PolicyOutput, 0.5), -0.25);
    }
}
