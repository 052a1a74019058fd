//! Tasks: rapier3d worlds behind one trait, with rewards made of named weighted terms.
//!
//! A task acts in its own physical units; the policy acts in `[-1, 1]` per action
//! dimension and [`crate::env`] maps between the two, so exploration parameters such as
//! `sigma0` mean the same thing on every task.

mod ant_ball_pole;
mod ant_beam;
mod ant_dribble;
mod biped_tightrope;
mod cartpole;
mod cheetah_flip;
mod decoy;
pub mod forward;
pub mod legged;
pub mod model_robot;
mod mountain_car;
mod pendulum;
pub mod robots;
pub mod scene;
pub mod velocity_tracking;
mod world;

use std::collections::BTreeMap;
use std::sync::Arc;

use rand::Rng;
use rapier3d::prelude::{PhysicsWorld, RigidBodyHandle};
use serde::{Deserialize, Serialize};

pub use cartpole::{CartPole, CartPoleSwingup};
pub use pendulum::Pendulum;

use ant_ball_pole::AntBallPole;
use ant_beam::AntBeam;
use ant_dribble::AntDribble;
use biped_tightrope::BipedTightrope;
use cheetah_flip::CheetahFlip;
use decoy::Decoy;
use legged::Legged;
use mountain_car::MountainCar;

/// Whether a reward term measures the task's goal (it counts towards goal achievement)
/// or only shapes learning.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TermKind {
    Goal,
    Auxiliary,
}

/// One named reward term. The step reward is `sum_i weight_i * value_i`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct RewardTerm {
    pub name: String,
    pub kind: TermKind,
    /// Default weight; a job spec may override it in `task_params.weights`.
    pub weight: f32,
    /// Largest unweighted value the term can take in one step (goal terms only).
    pub max_per_step: Option<f32>,
    pub description: String,
}

/// One observation or action component.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Component {
    pub name: String,
    /// Bounds in the task's units; `None` where the component is unbounded.
    pub low: Option<f32>,
    pub high: Option<f32>,
}

impl Component {
    /// An unbounded component.
    pub fn free(name: &str) -> Self {
        Self {
            name: name.into(),
            low: None,
            high: None,
        }
    }

    /// A component within `-bound..=bound`.
    pub fn within(name: &str, bound: f32) -> Self {
        Self {
            name: name.into(),
            low: Some(-bound),
            high: Some(bound),
        }
    }
}

impl RewardTerm {
    /// The cheap traps' cost of pushing, -a^2 on the raw policy output `a` of their one
    /// action (1 at full force), so that pushing past the bound costs more, not the same.
    pub fn push_energy(weight: f32) -> Self {
        Self {
            name: "energy".into(),
            kind: TermKind::Auxiliary,
            weight,
            max_per_step: None,
            description: "-a^2, a the raw policy output (1 at full force)".into(),
        }
    }

    /// The term's value for a step whose raw policy output was `policy`.
    pub fn push_energy_of(policy: &[f32]) -> f32 {
        -policy[0] * policy[0]
    }
}

/// What a task is, as the catalog shows it: sizes, bounds, reward terms, defaults.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TaskInfo {
    pub name: String,
    pub description: String,
    pub observations: Vec<Component>,
    /// Actions are always bounded: `low` and `high` are set.
    pub actions: Vec<Component>,
    pub reward_terms: Vec<RewardTerm>,
    /// Extra per-episode metrics (sums of per-step values), e.g. `gym_return`.
    pub episode_metrics: Vec<String>,
    pub default_episode_length: usize,
    /// Seconds of simulated time per control step.
    pub control_dt: f32,
    /// rapier3d steps per control step.
    pub physics_substeps: usize,
    /// Factor on every step's reward. IsaacLab, for which rsl_rl's defaults (table 4) were
    /// tuned, multiplies each term by the control dt; its absolute value-clip of 0.2 then
    /// fits the value scale. Tasks with a gym return to keep (CartPole-v1) use 1.
    pub reward_scale: f32,
    /// An upper estimate of one environment copy's memory, for admission control: peak
    /// resident memory grew by 51-54 KB per copy of the classic tasks and by 118-218 KB
    /// per locomotion copy (1024 copies against one, here).
    pub memory_per_env_bytes: u64,
}

impl TaskInfo {
    pub fn obs_dim(&self) -> usize {
        self.observations.len()
    }
    pub fn action_dim(&self) -> usize {
        self.actions.len()
    }
    pub fn action_bounds(&self, i: usize) -> (f32, f32) {
        let a = &self.actions[i];
        (a.low.unwrap_or(-1.0), a.high.unwrap_or(1.0))
    }
    /// Every action dimension's `(low, high)`.
    pub fn all_action_bounds(&self) -> Vec<(f32, f32)> {
        (0..self.action_dim())
            .map(|j| self.action_bounds(j))
            .collect()
    }
    pub fn has_goal_terms(&self) -> bool {
        self.reward_terms.iter().any(|t| t.kind == TermKind::Goal)
    }
}

/// A policy-unit action, clipped to [-1, 1], mapped linearly onto the task's `(lo, hi)`.
/// The policy module (wasm-policy) evaluates the same expression, in the same order.
pub fn to_task_units(a: f32, (lo, hi): (f32, f32)) -> f32 {
    lo + (a.clamp(-1.0, 1.0) + 1.0) * 0.5 * (hi - lo)
}

/// Steps `task` with an action in task units (within bounds), the policy output being
/// the one that maps onto it: the tasks' tests drive them in their own units.
#[cfg(test)]
pub fn step_task_units<T: Task + ?Sized>(
    task: &mut T,
    action: &[f32],
    terms: &mut [f32],
    metrics: &mut [f32],
) -> StepResult {
    let bounds = task.info().all_action_bounds();
    let policy: Vec<f32> = action
        .iter()
        .zip(bounds)
        .map(|(&a, b)| to_policy_units(a, b))
        .collect();
    task.step(action, &policy, terms, metrics)
}

/// The inverse of [`to_task_units`] on `[lo, hi]`.
pub fn to_policy_units(a: f32, (lo, hi): (f32, f32)) -> f32 {
    2.0 * (a - lo) / (hi - lo) - 1.0
}

/// Per-job task parameters (`task_params` in a job spec).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskParams {
    /// Control steps before an episode times out; the task's default when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub episode_length: Option<usize>,
    /// Reward weight overrides by term name.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub weights: BTreeMap<String, f32>,
    /// What a task's action penalties are charged on.
    #[serde(default, skip_serializing_if = "ActionCosts::is_default")]
    pub action_costs: ActionCosts,
}

impl TaskParams {
    /// Problems with the parameters, by field; whether each weight names a reward term
    /// is checked where the task is known.
    pub fn problems(&self) -> Vec<(String, String)> {
        let mut p: Vec<(String, String)> = self
            .weights
            .iter()
            .filter(|(_, w)| !w.is_finite())
            .map(|(name, _)| (format!("weights.{name}"), "must be a finite number".into()))
            .collect();
        if self.episode_length == Some(0) {
            p.push(("episode_length".into(), "must be >= 1".into()));
        }
        p
    }
}

/// What the action penalties see (the control, torque and energy terms of every task).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ActionCosts {
    /// The policy's raw output, before clipping (IsaacLab's penalties, which the paper's
    /// tasks use): pushing past a bound costs more although it moves nothing more. Under a
    /// Gaussian policy the expected cost then grows with sigma^2 even at the bounds.
    #[default]
    PolicyOutput,
    /// The action clipped to its bounds, as applied: what the actuator really spent.
    Clipped,
}

impl ActionCosts {
    fn is_default(&self) -> bool {
        *self == ActionCosts::default()
    }
}

/// What one control step produced, besides the new state.
pub struct StepResult {
    /// The task failed (fell, left the track): no bootstrapping past this step.
    pub terminated: bool,
}

/// A simulated task. Implementations do no I/O and own their physics world.
pub trait Task: Send {
    fn info(&self) -> &TaskInfo;
    /// Starts a new episode with the task's randomized initial state.
    fn reset(&mut self, rng: &mut dyn rand::RngCore);
    fn observe(&self, obs: &mut [f32]);
    /// Applies `action` (task units, already within bounds) for one control step and
    /// writes each reward term's unweighted value and each episode metric's step value.
    /// `policy` is the same action as the policy output it, before clipping, in policy
    /// units (`[-1, 1]` spans the bounds): IsaacLab's action penalties, which the paper's
    /// tasks use, are on that raw output, so a policy is charged for pushing past a bound.
    fn step(
        &mut self,
        action: &[f32],
        policy: &[f32],
        terms: &mut [f32],
        metrics: &mut [f32],
    ) -> StepResult;
    /// The physics world, read for the scene and the bodies' poses ([`scene`]).
    fn physics(&self) -> &PhysicsWorld;
    /// Shapes to draw on bodies that have no collider, in the body's frame.
    fn visuals(&self) -> Vec<(RigidBodyHandle, scene::Part)> {
        Vec::new()
    }
}

/// What makes a fresh instance of a catalog task.
type Constructor = fn() -> Box<dyn Task>;

/// The task catalog, in the order it is listed: each name with its constructor, so that
/// a task is added in one place.
const CATALOG: [(&str, Constructor); 10] = [
    ("cartpole", || Box::new(CartPole::new())),
    ("cartpole_swingup", || Box::new(CartPoleSwingup::new())),
    ("pendulum", || Box::new(Pendulum::new())),
    ("mountain_car", || Box::new(MountainCar::new())),
    ("decoy", || Box::new(Decoy::new())),
    ("ant_beam", || Box::new(Legged::new(AntBeam))),
    ("ant_ball_pole", || {
        Box::new(Legged::new(AntBallPole::default()))
    }),
    ("biped_tightrope", || Box::new(Legged::new(BipedTightrope))),
    ("ant_dribble", || {
        Box::new(Legged::new(AntDribble::default()))
    }),
    ("cheetah_flip", || Box::new(Legged::new(CheetahFlip))),
];

/// The catalog's names, in its order.
const NAMES: [&str; CATALOG.len()] = {
    let mut names = [""; CATALOG.len()];
    let mut i = 0;
    while i < CATALOG.len() {
        names[i] = CATALOG[i].0;
        i += 1;
    }
    names
};

/// The task catalog's names.
pub fn names() -> &'static [&'static str] {
    &NAMES
}

/// The catalog entry of a task, or `None` for an unknown name.
pub fn info(name: &str) -> Option<TaskInfo> {
    make(name).map(|t| t.info().clone())
}

/// The scene of the named task at its pristine state, or `None` for an unknown name.
pub fn scene(name: &str) -> Option<scene::Scene> {
    make(name).map(|t| scene::describe(name, t.as_ref()))
}

/// A fresh instance of the named task, or `None` for an unknown name.
pub fn make(name: &str) -> Option<Box<dyn Task>> {
    CATALOG
        .iter()
        .find(|(n, _)| *n == name)
        .map(|(_, construct)| construct())
}

/// The templates a job may put over a model (`model` in a job spec).
pub const TEMPLATES: &[&str] = &["forward", "velocity_tracking"];

/// What a job's environments are: a catalog task, or a template over a loaded model.
/// Every environment copy of a run is made from one source, so a model is parsed once.
#[derive(Clone)]
pub enum TaskSource {
    Catalog {
        name: &'static str,
        info: Arc<TaskInfo>,
    },
    Forward {
        model: Arc<crate::model::Model>,
        params: forward::ForwardParams,
        info: Arc<TaskInfo>,
    },
    VelocityTracking {
        model: Arc<crate::model::Model>,
        params: velocity_tracking::VelocityTrackingParams,
        info: Arc<TaskInfo>,
    },
}

impl TaskSource {
    /// The catalog task `name`, or `None` for an unknown name.
    pub fn catalog(name: &str) -> Option<Self> {
        let name = *names().iter().find(|n| **n == name)?;
        let info = Arc::new(make(name)?.info().clone());
        Some(TaskSource::Catalog { name, info })
    }

    /// The `forward` template over `model`.
    pub fn forward(model: Arc<crate::model::Model>, params: forward::ForwardParams) -> Self {
        let info = Arc::new(forward::info(&model, &params));
        TaskSource::Forward {
            model,
            params,
            info,
        }
    }

    /// The `velocity_tracking` template over `model`.
    pub fn velocity_tracking(
        model: Arc<crate::model::Model>,
        params: velocity_tracking::VelocityTrackingParams,
    ) -> Self {
        let info = Arc::new(velocity_tracking::info(&model, &params));
        TaskSource::VelocityTracking {
            model,
            params,
            info,
        }
    }

    pub fn info(&self) -> &TaskInfo {
        match self {
            TaskSource::Catalog { info, .. }
            | TaskSource::Forward { info, .. }
            | TaskSource::VelocityTracking { info, .. } => info,
        }
    }

    /// A fresh environment copy.
    pub fn make(&self) -> Box<dyn Task> {
        match self {
            TaskSource::Catalog { name, .. } => make(name).expect("a catalog name"),
            TaskSource::Forward {
                model,
                params,
                info,
            } => Box::new(forward::Forward::new(model, params, info.clone())),
            TaskSource::VelocityTracking {
                model,
                params,
                info,
            } => Box::new(velocity_tracking::VelocityTracking::new(
                model,
                params,
                info.clone(),
            )),
        }
    }

    /// The model a template is over, if any.
    pub fn model(&self) -> Option<&Arc<crate::model::Model>> {
        match self {
            TaskSource::Catalog { .. } => None,
            TaskSource::Forward { model, .. } | TaskSource::VelocityTracking { model, .. } => {
                Some(model)
            }
        }
    }
}

/// A task's reward weights and goal bookkeeping, with a job's overrides applied.
#[derive(Clone, Debug)]
pub struct RewardModel {
    /// Each term's weight times the task's `reward_scale`.
    pub weights: Vec<f32>,
    pub is_goal: Vec<bool>,
    /// Largest scaled, weighted goal reward in one step.
    pub goal_max_per_step: f32,
    pub episode_length: usize,
}

impl RewardModel {
    /// Unknown weight names are a validation error in [`crate::spec`]; here they are ignored.
    pub fn new(info: &TaskInfo, params: &TaskParams) -> Self {
        let weights: Vec<f32> = info
            .reward_terms
            .iter()
            .map(|t| params.weights.get(&t.name).copied().unwrap_or(t.weight) * info.reward_scale)
            .collect();
        let is_goal: Vec<bool> = info
            .reward_terms
            .iter()
            .map(|t| t.kind == TermKind::Goal)
            .collect();
        let goal_max_per_step = info
            .reward_terms
            .iter()
            .zip(&weights)
            .filter(|(t, _)| t.kind == TermKind::Goal)
            .map(|(t, w)| w * t.max_per_step.unwrap_or(0.0))
            .sum();
        Self {
            weights,
            is_goal,
            goal_max_per_step,
            episode_length: params.episode_length.unwrap_or(info.default_episode_length),
        }
    }

    /// Total reward and goal reward of one step from its unweighted term values.
    pub fn reward(&self, terms: &[f32]) -> (f32, f32) {
        let mut total = 0.0;
        let mut goal = 0.0;
        for ((v, w), g) in terms.iter().zip(&self.weights).zip(&self.is_goal) {
            total += w * v;
            if *g {
                goal += w * v;
            }
        }
        (total, goal)
    }

    /// Goal reward over its maximum for the full episode length, so that an episode that
    /// ends early counts as not achieving the goal for its remaining steps.
    pub fn goal_achievement(&self, episode_goal_reward: f32) -> f32 {
        let max = self.goal_max_per_step * self.episode_length as f32;
        if max > 0.0 {
            episode_goal_reward / max
        } else {
            0.0
        }
    }
}

/// What a full episode of standing still, upright, earns in the `alive` and `orientation`
/// terms (scaled): the locomotion tasks' safe behaviour, against which an agent's
/// auxiliary return counts as high or low. 0 for tasks without those terms.
pub fn standing_still_auxiliary(info: &TaskInfo, model: &RewardModel) -> f32 {
    info.reward_terms
        .iter()
        .zip(&model.weights)
        .filter(|(t, _)| t.name == "alive" || t.name == "orientation")
        .map(|(_, w)| w * model.episode_length as f32)
        .sum()
}

/// Uniform sample in `[-half, half]`.
pub(crate) fn uniform(rng: &mut dyn rand::RngCore, half: f32) -> f32 {
    rng.random_range(-half..=half)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn goal_achievement_is_in_unit_interval_for_every_task() {
        let mut rng = rand_pcg::Pcg64::new(1, 2);
        for name in names() {
            let mut task = make(name).unwrap();
            let info = task.info().clone();
            let model = RewardModel::new(&info, &TaskParams::default());
            let mut terms = vec![0.0; info.reward_terms.len()];
            let mut metrics = vec![0.0; info.episode_metrics.len()];
            let mut action = vec![0.0; info.action_dim()];
            task.reset(&mut rng);
            let mut goal = 0.0;
            for _ in 0..model.episode_length {
                for (i, a) in action.iter_mut().enumerate() {
                    let (lo, hi) = info.action_bounds(i);
                    *a = rng.random_range(lo..=hi);
                }
                let r = step_task_units(&mut *task, &action, &mut terms, &mut metrics);
                goal += model.reward(&terms).1;
                if r.terminated {
                    break;
                }
            }
            let ge = model.goal_achievement(goal);
            assert!((0.0..=1.0).contains(&ge), "{name}: {ge}");
        }
    }

    #[test]
    fn weight_overrides_apply_and_keep_goal_ratio() {
        let info = info("pendulum").unwrap();
        let mut params = TaskParams::default();
        params.weights.insert("uprightness".into(), 3.0);
        let model = RewardModel::new(&info, &params);
        let idx = info
            .reward_terms
            .iter()
            .position(|t| t.name == "uprightness")
            .unwrap();
        assert_eq!(model.weights[idx], 3.0 * info.reward_scale);
        // A perfect episode is full goal achievement whatever the goal weight.
        let perfect = model.goal_max_per_step * model.episode_length as f32;
        assert!((model.goal_achievement(perfect) - 1.0).abs() < 1e-6);
    }
}
