//! `forward`: a task over a user's model with gymnasium v5's MuJoCo locomotion
//! semantics (Ant, HalfCheetah, Hopper, Walker2d): reward the torso's forward speed,
//! pay for control, optionally reward staying healthy and end the episode when not.
//!
//! - forward speed `v = (x_after - x_before) / dt`, the torso's x over one control step
//!   of `frame_skip` physics steps (gymnasium's `dt = frame_skip * timestep`);
//! - `ctrl`: `-sum a_i^2` over the actuators, on the raw policy output mapped to control
//!   units without clipping (gymnasium charges the action it is given; a Gaussian's draw
//!   beyond the control range costs more, as in IsaacLab);
//! - `healthy`: 1 while the health rule holds (torso height, pitch for planar walkers,
//!   and the observed state, within their ranges), 0 otherwise and 0 without a rule;
//! - `speed` (the goal term, for GAGE's g): `clip(v / target_speed, 0, 1)`;
//! - `contact`: `-sum w_i^2` over the components of every body's external contact wrench
//!   (Ant-v5's `cfrc_ext`) clipped to `contact_force_range`, 0 without one.
//!
//! Observations: `qpos` without the root's x and y (gymnasium's
//! `exclude_current_positions_from_observation`), then `qvel`, optionally clipped
//! (Hopper and Walker2d clip it to +-10), then with `contact_force_range` the clipped
//! contact wrenches, 6 per body (Ant-v5's `include_cfrc_ext_in_observation`). Reset:
//! the built pose plus uniform noise of `reset_noise` on every generalized coordinate
//! and `reset_noise` times a standard normal on every velocity (a free root's
//! orientation is perturbed by a rotation vector rather than by adding noise to its
//! quaternion).

use std::cell::RefCell;
use std::sync::Arc;

use rapier3d::prelude::*;
use serde::{Deserialize, Serialize};

use super::model_robot::{unknown_body, zero_non_finite, Coordinates, ModelRobot};
use super::{Component, RewardTerm, StepResult, Task, TaskInfo, TermKind};
use crate::model::Model;

/// The template's parameters, in a job spec's `model.forward`. Defaults are
/// gymnasium v5's where its environments agree (frame skip 5, noise 0.1, episodes of
/// 1000 steps).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ForwardParams {
    /// Physics steps per control step (Ant, HalfCheetah 5; Hopper, Walker2d 4).
    #[serde(default = "default_frame_skip")]
    pub frame_skip: usize,
    /// The body whose x velocity is the forward speed; the first body of the model
    /// when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub torso: Option<String>,
    /// The torso's height range (m) outside which the robot is unhealthy (Ant 0.2-1.0,
    /// Hopper 0.7-inf, Walker2d 0.8-2.0). No height rule when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub healthy_z: Option<[f32; 2]>,
    /// The torso's pitch range (rad, about y) outside which the robot is unhealthy
    /// (Hopper -0.2-0.2, Walker2d -1-1). No pitch rule when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub healthy_pitch: Option<[f32; 2]>,
    /// The range every observed coordinate and velocity (before `velocity_clip`) must
    /// stay within (Hopper: -100-100, gymnasium's `healthy_state_range` over the state
    /// without the root's x; Walker2d has no such rule). No state rule when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub healthy_state: Option<[f32; 2]>,
    /// End the episode when the robot is unhealthy.
    #[serde(default = "default_true")]
    pub terminate_when_unhealthy: bool,
    /// Scale of the reset noise (Ant, HalfCheetah 0.1; Hopper, Walker2d 5e-3).
    #[serde(default = "default_reset_noise")]
    pub reset_noise: f32,
    /// The speed (m/s) at which the goal term is achieved in full.
    #[serde(default = "default_target_speed")]
    pub target_speed: f32,
    /// Clip each observed velocity to `+-velocity_clip` (Hopper, Walker2d: 10).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub velocity_clip: Option<f32>,
    /// Observe every body's external contact wrench (torque and force, MuJoCo's
    /// `cfrc_ext`), each component clipped to this range, and charge their squares in the
    /// `contact` term (Ant-v5: -1-1, both on by default there). Neither when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub contact_force_range: Option<[f32; 2]>,
}

fn default_frame_skip() -> usize {
    5
}
fn default_true() -> bool {
    true
}
fn default_reset_noise() -> f32 {
    0.1
}
fn default_target_speed() -> f32 {
    1.0
}

impl Default for ForwardParams {
    fn default() -> Self {
        Self {
            frame_skip: default_frame_skip(),
            torso: None,
            healthy_z: None,
            healthy_pitch: None,
            healthy_state: None,
            terminate_when_unhealthy: true,
            reset_noise: default_reset_noise(),
            target_speed: default_target_speed(),
            velocity_clip: None,
            contact_force_range: None,
        }
    }
}

impl ForwardParams {
    /// Problems as (field under `model.forward`, message).
    pub fn problems(&self, model: Option<&Model>) -> Vec<(String, String)> {
        let mut p = Vec::new();
        if !(1..=100).contains(&self.frame_skip) {
            p.push(("frame_skip".into(), "must be in 1..=100".into()));
        }
        for (field, range) in [
            ("healthy_z", self.healthy_z),
            ("healthy_pitch", self.healthy_pitch),
            ("healthy_state", self.healthy_state),
            ("contact_force_range", self.contact_force_range),
        ] {
            if let Some([lo, hi]) = range {
                if lo.is_nan() || hi.is_nan() || lo >= hi {
                    p.push((field.into(), "must be [low, high] with low < high".into()));
                }
            }
        }
        if !(self.reset_noise >= 0.0 && self.reset_noise.is_finite()) {
            p.push(("reset_noise".into(), "must be >= 0".into()));
        }
        if !(self.target_speed > 0.0 && self.target_speed.is_finite()) {
            p.push(("target_speed".into(), "must be > 0".into()));
        }
        if let Some(c) = self.velocity_clip {
            if !(c > 0.0 && c.is_finite()) {
                p.push(("velocity_clip".into(), "must be > 0".into()));
            }
        }
        if let Some(message) = model.and_then(|m| unknown_body(m, self.torso.as_deref())) {
            p.push(("torso".into(), message));
        }
        p
    }
}

/// The template's catalog entry for `model` under `params`.
pub fn info(model: &Model, params: &ForwardParams) -> TaskInfo {
    let s = model.summary();
    let observed = Coordinates::new(model);
    let mut observations = Vec::new();
    for (k, name) in observed.qpos_names.iter().enumerate() {
        if !observed.root_xy.contains(&k) {
            observations.push(Component::free(name));
        }
    }
    for name in &observed.qvel_names {
        observations.push(match params.velocity_clip {
            Some(c) => Component::within(name, c),
            None => Component::free(name),
        });
    }
    if let Some([lo, hi]) = params.contact_force_range {
        for (k, body) in s.bodies.iter().enumerate() {
            let body = body
                .name
                .clone()
                .unwrap_or_else(|| format!("body{}", k + 1));
            for part in ["tx", "ty", "tz", "fx", "fy", "fz"] {
                observations.push(Component {
                    name: format!("{body}_contact_{part}"),
                    low: Some(lo),
                    high: Some(hi),
                });
            }
        }
    }
    let actions = s
        .actuators
        .iter()
        .map(|a| Component {
            name: a.name.clone(),
            low: Some(a.ctrl_range[0]),
            high: Some(a.ctrl_range[1]),
        })
        .collect();
    let term = |name: &str, kind, weight, max: Option<f32>, description: &str| RewardTerm {
        name: name.into(),
        kind,
        weight,
        max_per_step: max,
        description: description.into(),
    };
    TaskInfo {
        name: "forward".into(),
        description: format!(
            "move {} forward (+x), gymnasium v5 locomotion semantics",
            s.name.as_deref().unwrap_or("the model")
        ),
        observations,
        actions,
        reward_terms: vec![
            term(
                "forward",
                TermKind::Auxiliary,
                1.0,
                None,
                "the torso's forward speed (m/s)",
            ),
            term(
                "healthy",
                TermKind::Auxiliary,
                1.0,
                None,
                "1 while the health rule holds (0 without one)",
            ),
            term(
                "ctrl",
                TermKind::Auxiliary,
                0.1,
                None,
                "-sum a_i^2, a the raw action in control units",
            ),
            term(
                "speed",
                TermKind::Goal,
                0.1,
                Some(1.0),
                "clip(forward speed / target_speed, 0, 1)",
            ),
            // gymnasium Ant-v5's contact_cost_weight.
            term(
                "contact",
                TermKind::Auxiliary,
                5e-4,
                None,
                "-sum of the squared components of the bodies' clipped contact wrenches (0 without contact_force_range)",
            ),
        ],
        episode_metrics: vec!["distance".into()],
        default_episode_length: 1000,
        control_dt: s.timestep * params.frame_skip as f32,
        physics_substeps: params.frame_skip,
        reward_scale: 1.0,
        // An estimate, not measured for models: the catalog's locomotion copies measured
        // 118-218 KB each, and a model's meshes may add to that.
        memory_per_env_bytes: 1 << 20,
    }
}

/// One environment copy of `forward` over a model.
pub struct Forward {
    info: Arc<TaskInfo>,
    params: ForwardParams,
    robot: ModelRobot,
    /// `qpos` indices left out of the observation: the root's world x and y.
    excluded: Vec<usize>,
    /// Scratch for `qpos` and `qvel`, written by `observe` (which takes `&self`).
    state: RefCell<(Vec<f32>, Vec<f32>)>,
    /// The bodies' clipped contact wrenches after the last reset or step, 6 per body
    /// (empty without `contact_force_range`): what `observe` shows and `step` charges.
    wrenches: Vec<f32>,
}

impl Forward {
    pub fn new(model: &Model, params: &ForwardParams, info: Arc<TaskInfo>) -> Self {
        let robot = ModelRobot::new(model, params.torso.as_deref());
        let (nq, nv) = (robot.layout.nq(), robot.layout.nv());
        Self {
            info,
            params: params.clone(),
            robot,
            excluded: Coordinates::new(model).root_xy,
            state: RefCell::new((vec![0.0; nq], vec![0.0; nv])),
            wrenches: match params.contact_force_range {
                Some(_) => vec![0.0; 6 * model.summary().bodies.len()],
                None => Vec::new(),
            },
        }
    }

    /// `wrenches` from the world as it is, clipped to `contact_force_range`.
    fn update_wrenches(&mut self) {
        if let Some([lo, hi]) = self.params.contact_force_range {
            self.robot.contact_wrenches(&mut self.wrenches);
            for w in self.wrenches.iter_mut() {
                *w = if w.is_finite() { w.clamp(lo, hi) } else { 0.0 };
            }
        }
    }

    /// Whether the health rule holds, with `qpos` and `qvel` read after the step.
    fn healthy(&self, qpos: &[f32], qvel: &[f32]) -> bool {
        let pose = self.robot.torso_pose();
        let within = |r: Option<[f32; 2]>, v: f32| r.is_none_or(|[lo, hi]| v >= lo && v <= hi);
        let pitch = pose.rotation.to_scaled_axis().y;
        let observed = qpos
            .iter()
            .enumerate()
            .filter(|(k, _)| !self.excluded.contains(k))
            .map(|(_, q)| q)
            .chain(qvel);
        within(self.params.healthy_z, pose.translation.z)
            && within(self.params.healthy_pitch, pitch)
            && observed
                .into_iter()
                .all(|&v| within(self.params.healthy_state, v))
    }

    fn has_health_rule(&self) -> bool {
        let p = &self.params;
        p.healthy_z.is_some() || p.healthy_pitch.is_some() || p.healthy_state.is_some()
    }
}

impl Task for Forward {
    fn info(&self) -> &TaskInfo {
        &self.info
    }

    fn reset(&mut self, rng: &mut dyn rand::RngCore) {
        self.robot.reset(rng, self.params.reset_noise);
        self.update_wrenches();
    }

    fn observe(&self, obs: &mut [f32]) {
        let mut state = self.state.borrow_mut();
        let (qpos, qvel) = &mut *state;
        self.robot.qpos(qpos);
        self.robot.qvel(qvel);
        let mut i = 0;
        for (k, q) in qpos.iter().enumerate() {
            if !self.excluded.contains(&k) {
                obs[i] = *q;
                i += 1;
            }
        }
        for &v in qvel.iter() {
            obs[i] = match self.params.velocity_clip {
                Some(c) => v.clamp(-c, c),
                None => v,
            };
            i += 1;
        }
        obs[i..i + self.wrenches.len()].copy_from_slice(&self.wrenches);
        zero_non_finite(obs);
    }

    fn step(
        &mut self,
        action: &[f32],
        policy: &[f32],
        terms: &mut [f32],
        metrics: &mut [f32],
    ) -> StepResult {
        self.robot.drive(action);
        let x_before = self.robot.torso_pose().translation.x;
        self.robot.step(self.params.frame_skip);
        let x_after = self.robot.torso_pose().translation.x;
        let v = (x_after - x_before) / self.info.control_dt;
        let mut ctrl_cost = 0.0;
        for (j, p) in policy.iter().enumerate() {
            let (lo, hi) = self.info.action_bounds(j);
            let raw = lo + (p + 1.0) * 0.5 * (hi - lo);
            ctrl_cost += raw * raw;
        }
        let mut state = std::mem::take(self.state.get_mut());
        self.robot.qpos(&mut state.0);
        self.robot.qvel(&mut state.1);
        let healthy = self.healthy(&state.0, &state.1);
        let finite = v.is_finite() && state.0.iter().all(|q| q.is_finite());
        *self.state.get_mut() = state;
        terms[0] = if finite { v } else { 0.0 };
        terms[1] = if self.has_health_rule() && healthy {
            1.0
        } else {
            0.0
        };
        terms[2] = -ctrl_cost;
        self.update_wrenches();
        terms[4] = -self.wrenches.iter().map(|w| w * w).sum::<f32>();
        terms[3] = if finite {
            (v / self.params.target_speed).clamp(0.0, 1.0)
        } else {
            0.0
        };
        metrics[0] = if finite { x_after - x_before } else { 0.0 };
        StepResult {
            terminated: !finite || (self.params.terminate_when_unhealthy && !healthy),
        }
    }

    fn physics(&self) -> &PhysicsWorld {
        &self.robot.world.physics
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tasks::TaskSource;
    use crate::testing::models::{load, loaded, sled_files, SLED};

    fn sled(params: ForwardParams) -> (Arc<Model>, TaskSource) {
        let model = loaded(&sled_files(SLED));
        let source = TaskSource::forward(model.clone(), params);
        (model, source)
    }

    #[test]
    fn the_sled_is_summarized_as_written() {
        let (model, source) = sled(ForwardParams::default());
        let s = model.summary();
        assert_eq!(s.dof, 2);
        assert!((s.total_mass - 2.5).abs() < 1e-5, "{}", s.total_mass);
        assert_eq!(s.timestep, 0.01);
        assert_eq!(s.actuators.len(), 2);
        assert_eq!(s.joints[1].range, Some([-0.5, 0.5]));
        // rootx is the root's world x: left out of the observation, its velocity kept.
        let names: Vec<_> = source
            .info()
            .observations
            .iter()
            .map(|o| o.name.as_str())
            .collect();
        assert_eq!(names, ["hinge", "rootx_vel", "hinge_vel"]);
        assert_eq!(source.info().action_dim(), 2);
        assert!((source.info().control_dt - 0.05).abs() < 1e-7);
        // MuJoCo's contact rules: OR on contype/conaffinity, the larger friction.
        let world = model.instantiate().physics;
        for (_, c) in world.colliders.iter() {
            assert_eq!(c.collision_groups().test_mode, InteractionTestMode::Or);
            assert_eq!(c.friction_combine_rule(), CoefficientCombineRule::Max);
        }
    }

    #[test]
    fn pushing_forward_moves_it_forward_and_pays_on_the_raw_action() {
        let params = ForwardParams {
            reset_noise: 0.0,
            target_speed: 0.5,
            ..ForwardParams::default()
        };
        let (_, source) = sled(params);
        let info = source.info().clone();
        let mut task = source.make();
        let mut rng = rand_pcg::Pcg64::new(1, 1);
        task.reset(&mut rng);
        let mut terms = vec![0.0; 5];
        let mut metrics = vec![0.0; 1];
        let mut distance = 0.0;
        for _ in 0..20 {
            // The raw output 1.5 is past the bound: the sled gets 1, the cost is 1.5^2.
            let r = task.step(&[1.0, 0.0], &[1.5, 0.0], &mut terms, &mut metrics);
            assert!(!r.terminated);
            distance += metrics[0];
        }
        // 10 N on 2.5 kg (no friction on the slide: the sled floats 5 cm up) for 1 s.
        assert!(distance > 1.0, "{distance}");
        assert!(terms[0] > 0.5, "speed {}", terms[0]);
        assert_eq!(terms[3], 1.0, "past the target speed the goal is met");
        assert!((terms[2] + 2.25).abs() < 1e-5, "ctrl {}", terms[2]);
        assert_eq!(terms[1], 0.0, "no health rule, no healthy reward");
        let mut obs = vec![0.0; info.obs_dim()];
        task.observe(&mut obs);
        assert!((obs[1] - terms[0]).abs() < 0.2, "observed speed {obs:?}");
    }

    #[test]
    fn an_unhealthy_torso_ends_the_episode() {
        // The sled's torso is at 0.1 m: a height rule above that fails at once.
        let params = ForwardParams {
            healthy_z: Some([0.5, 2.0]),
            ..ForwardParams::default()
        };
        let (_, source) = sled(params);
        let mut task = source.make();
        let mut rng = rand_pcg::Pcg64::new(1, 1);
        task.reset(&mut rng);
        let (mut terms, mut metrics) = (vec![0.0; 5], vec![0.0; 1]);
        assert!(
            task.step(&[0.0, 0.0], &[0.0, 0.0], &mut terms, &mut metrics)
                .terminated
        );
        assert_eq!(terms[1], 0.0);

        let params = ForwardParams {
            healthy_z: Some([0.05, 2.0]),
            ..ForwardParams::default()
        };
        let (_, source) = sled(params);
        let mut task = source.make();
        task.reset(&mut rng);
        assert!(
            !task
                .step(&[0.0, 0.0], &[0.0, 0.0], &mut terms, &mut metrics)
                .terminated
        );
        assert_eq!(terms[1], 1.0);
    }

    #[test]
    fn a_state_past_its_healthy_range_ends_the_episode() {
        // Pushed to 1 m/s, the sled's speed leaves a state range of +-0.5.
        let params = ForwardParams {
            healthy_state: Some([-0.5, 0.5]),
            reset_noise: 0.0,
            ..ForwardParams::default()
        };
        let (_, source) = sled(params);
        let mut task = source.make();
        task.reset(&mut rand_pcg::Pcg64::new(1, 1));
        let (mut terms, mut metrics) = (vec![0.0; 5], vec![0.0; 1]);
        let first = task.step(&[0.0, 0.0], &[0.0, 0.0], &mut terms, &mut metrics);
        assert!(!first.terminated);
        assert_eq!(terms[1], 1.0);
        let ended = (0..40).find(|_| {
            task.step(&[1.0, 0.0], &[1.0, 0.0], &mut terms, &mut metrics)
                .terminated
        });
        assert!(ended.is_some(), "the sled never left the range");
        assert_eq!(terms[1], 0.0);
    }

    #[test]
    fn a_model_without_actuators_or_mass_is_refused() {
        let load = |xml: &str| load(&sled_files(xml));
        let no_actuators = SLED.split("<actuator>").next().unwrap().to_string() + "</mujoco>";
        let e = load(&no_actuators).unwrap_err();
        assert!(e.to_string().contains("no actuators"), "{e}");
        let massless = SLED
            .replace("mass=\"2\"", "mass=\"0\"")
            .replace("mass=\"0.5\"", "mass=\"0\"");
        let e = load(&massless).unwrap_err();
        assert!(e.to_string().contains("mass"), "{e}");
        let negative = SLED.replace("mass=\"2\"", "mass=\"-2\"");
        let r = load(&negative);
        assert!(r.is_err(), "{:?}", r.map(|m| m.summary().clone()));
    }
}
