//! `velocity_tracking`: a task over a user's model with the legged-gym / IsaacLab
//! velocity-command semantics: each episode commands a planar velocity and a yaw rate,
//! which the robot's base is rewarded for tracking, and the actions are joint position
//! targets held by PD servos.
//!
//! Terms (IsaacLab's `LocomotionVelocityRoughEnvCfg` weights, scaled by the control dt as
//! IsaacLab scales them):
//! - goal terms, for GAGE's g: `lin_vel` = `exp(-|c_xy - v_xy|^2 / std^2)` (weight 1) and
//!   `yaw_rate` = `exp(-(c_yaw - w_z)^2 / std^2)` (weight 0.5), with the base's velocity
//!   `v` and angular velocity `w` in its own frame and `std` 0.5;
//! - `lin_vel_z` `-v_z^2` (2), `ang_vel_xy` `-(w_x^2 + w_y^2)` (0.05), `torque`
//!   `-sum tau^2` (1e-5), `joint_acceleration` `-sum qddot^2` (2.5e-7), `action_rate`
//!   `-sum (a - a_prev)^2` on the raw policy output (0.01).
//!
//! IsaacLab's feet-air-time and undesired-contact terms need to know which bodies are
//! feet and thighs, which a model does not say; they are left out.
//!
//! Actions: one position target per actuator, within the joint's range (or +-pi/2 rad,
//! +-0.5 m around the built pose for an unlimited joint). A `motor` actuator becomes a PD
//! servo `tau = kp (target - q) - kd qdot` with `stiffness` and `damping`, capped at the
//! motor's largest force (`ctrlrange` times `gear`); a `position` actuator keeps the
//! model's own gains, its `ctrlrange` bounding the target. The servos run inside rapier's
//! solver at every physics step.
//!
//! Observations (IsaacLab's policy group, without its noise): the base's linear and angular
//! velocity in its frame, gravity's direction in its frame, the command, the joints'
//! positions relative to the built pose and their velocities (the root's own coordinates
//! left out: the base terms describe it), and the previous raw action. An episode ends
//! when the base touches anything (IsaacLab's base-contact termination) or the model
//! blows up.

use std::cell::RefCell;
use std::sync::Arc;

use rand::Rng;
use rapier3d::prelude::*;
use rapier3d_mjcf::mjcf_rs::extras::ActuatorKind;
use serde::{Deserialize, Serialize};

use super::model_robot::{unknown_body, zero_non_finite, Coordinates, ModelRobot};
use super::{Component, RewardTerm, StepResult, Task, TaskInfo, TermKind};
use crate::model::Model;

/// The template's parameters, in a job spec's `model.velocity_tracking`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VelocityTrackingParams {
    /// Physics steps per control step (IsaacLab's decimation: 4).
    #[serde(default = "default_frame_skip")]
    pub frame_skip: usize,
    /// The base body; the first body of the model when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub torso: Option<String>,
    /// The commanded forward velocity's range (m/s, base frame), drawn uniformly per
    /// episode (IsaacLab: -1 to 1).
    #[serde(default = "default_command_range")]
    pub lin_vel_x: [f32; 2],
    /// The commanded sideways velocity's range (m/s).
    #[serde(default = "default_command_range")]
    pub lin_vel_y: [f32; 2],
    /// The commanded yaw rate's range (rad/s).
    #[serde(default = "default_command_range")]
    pub yaw_rate: [f32; 2],
    /// The tracking kernels' width (IsaacLab's `std`: 0.5).
    #[serde(default = "default_tracking_std")]
    pub tracking_std: f32,
    /// The servos' stiffness (N m / rad or N / m) on `motor` actuators (IsaacLab's
    /// Unitree quadrupeds: 25).
    #[serde(default = "default_stiffness")]
    pub stiffness: f32,
    /// The servos' damping (N m s / rad or N s / m) on `motor` actuators (Unitree: 0.5).
    #[serde(default = "default_damping")]
    pub damping: f32,
    /// End the episode when the base touches anything.
    #[serde(default = "default_true")]
    pub terminate_on_base_contact: bool,
    /// Scale of the reset noise, as `forward`'s.
    #[serde(default = "default_reset_noise")]
    pub reset_noise: f32,
}

fn default_frame_skip() -> usize {
    4
}
fn default_command_range() -> [f32; 2] {
    [-1.0, 1.0]
}
fn default_tracking_std() -> f32 {
    0.5
}
fn default_stiffness() -> f32 {
    25.0
}
fn default_damping() -> f32 {
    0.5
}
fn default_true() -> bool {
    true
}
fn default_reset_noise() -> f32 {
    0.1
}

impl Default for VelocityTrackingParams {
    fn default() -> Self {
        Self {
            frame_skip: default_frame_skip(),
            torso: None,
            lin_vel_x: default_command_range(),
            lin_vel_y: default_command_range(),
            yaw_rate: default_command_range(),
            tracking_std: default_tracking_std(),
            stiffness: default_stiffness(),
            damping: default_damping(),
            terminate_on_base_contact: true,
            reset_noise: default_reset_noise(),
        }
    }
}

/// Seconds of simulated time per episode (IsaacLab's 20 s).
const EPISODE_SECONDS: f32 = 20.0;

impl VelocityTrackingParams {
    /// Problems as (field under `model.velocity_tracking`, message).
    pub fn problems(&self, model: Option<&Model>) -> Vec<(String, String)> {
        let mut p = Vec::new();
        if !(1..=100).contains(&self.frame_skip) {
            p.push(("frame_skip".into(), "must be in 1..=100".into()));
        }
        for (field, [lo, hi]) in [
            ("lin_vel_x", self.lin_vel_x),
            ("lin_vel_y", self.lin_vel_y),
            ("yaw_rate", self.yaw_rate),
        ] {
            if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
                p.push((field.into(), "must be [low, high] with low <= high".into()));
            }
        }
        for (field, v) in [
            ("tracking_std", self.tracking_std),
            ("stiffness", self.stiffness),
        ] {
            if !(v > 0.0 && v.is_finite()) {
                p.push((field.into(), "must be > 0".into()));
            }
        }
        for (field, v) in [("damping", self.damping), ("reset_noise", self.reset_noise)] {
            if !(v >= 0.0 && v.is_finite()) {
                p.push((field.into(), "must be >= 0".into()));
            }
        }
        if let Some(message) = model.and_then(|m| unknown_body(m, self.torso.as_deref())) {
            p.push(("torso".into(), message));
        }
        p
    }
}

/// Why `model` cannot be driven by position targets, if it cannot: each actuator must
/// move one hinge or slide coordinate.
pub fn unsupported(model: &Model) -> Option<String> {
    let coordinates = Coordinates::new(model);
    model.summary().actuators.iter().find_map(|a| {
        if a.transmission == "tendon" {
            return Some(format!(
                "actuator {:?} pulls along the tendon {:?}: `velocity_tracking` gives each actuator one joint's position target",
                a.name, a.joint
            ));
        }
        coordinates.scalar_joint(model, &a.joint).is_none().then(|| {
            format!(
                "actuator {:?} drives {:?}, which is not a hinge or slide: `velocity_tracking` gives each actuator one position target",
                a.name, a.joint
            )
        })
    })
}

/// Each actuator's joint slots, target bounds and servo, from the model.
#[derive(Clone, Debug)]
struct Servo {
    qpos: usize,
    qvel: usize,
    low: f32,
    high: f32,
    kp: f32,
    kd: f32,
    max_force: f32,
}

/// `robot` is a fresh copy of `model`, at its built pose.
fn servos(model: &Model, params: &VelocityTrackingParams, robot: &ModelRobot) -> Vec<Servo> {
    let s = model.summary();
    let coordinates = Coordinates::new(model);
    let mut built = vec![0.0; robot.layout.nq()];
    robot.qpos(&mut built);
    s.actuators
        .iter()
        .zip(&robot.handles.actuators)
        .map(|(a, h)| {
            // `problems` refuses a model whose actuators are not on hinges or slides.
            let (qpos, qvel) = coordinates.scalar_joint(model, &a.joint).unwrap_or((0, 0));
            let joint = s
                .joints
                .iter()
                .find(|j| j.name.as_deref() == Some(&a.joint));
            let act = &h.actuator;
            let force_range = act.force_range.map(|r| r[0].abs().max(r[1].abs()) as f32);
            match act.kind {
                ActuatorKind::Position => Servo {
                    qpos,
                    qvel,
                    low: a.ctrl_range[0],
                    high: a.ctrl_range[1],
                    kp: act.kp.unwrap_or(1.0) as f32,
                    kd: act.kv.unwrap_or(0.0) as f32,
                    max_force: force_range.unwrap_or(f32::INFINITY),
                },
                _ => {
                    let half = match joint.map(|j| j.kind.as_str()) {
                        Some("slide") => 0.5,
                        _ => std::f32::consts::FRAC_PI_2,
                    };
                    let [low, high] = joint
                        .and_then(|j| j.range)
                        .unwrap_or([built[qpos] - half, built[qpos] + half]);
                    let motor = a.ctrl_range[0].abs().max(a.ctrl_range[1].abs()) * a.gear.abs();
                    Servo {
                        qpos,
                        qvel,
                        low,
                        high,
                        kp: params.stiffness,
                        kd: params.damping,
                        max_force: force_range.map_or(motor, |f| f.min(motor)),
                    }
                }
            }
        })
        .collect()
}

/// The names of the observed joint coordinates: every `qpos` and `qvel` index off the
/// root.
fn observed(coordinates: &Coordinates) -> (Vec<usize>, Vec<usize>) {
    let q = (0..coordinates.qpos_names.len())
        .filter(|k| !coordinates.root_qpos.contains(k))
        .collect();
    let v = (0..coordinates.qvel_names.len())
        .filter(|k| !coordinates.root_qvel.contains(k))
        .collect();
    (q, v)
}

/// The template's catalog entry for `model` under `params`.
pub fn info(model: &Model, params: &VelocityTrackingParams) -> TaskInfo {
    let s = model.summary();
    let coordinates = Coordinates::new(model);
    let (q, v) = observed(&coordinates);
    let mut observations: Vec<Component> = [
        "base_vx",
        "base_vy",
        "base_vz",
        "base_wx",
        "base_wy",
        "base_wz",
        "gravity_x",
        "gravity_y",
        "gravity_z",
        "command_vx",
        "command_vy",
        "command_yaw",
    ]
    .into_iter()
    .map(Component::free)
    .collect();
    observations.extend(
        q.iter()
            .map(|&k| Component::free(&coordinates.qpos_names[k])),
    );
    observations.extend(
        v.iter()
            .map(|&k| Component::free(&coordinates.qvel_names[k])),
    );
    observations.extend(
        s.actuators
            .iter()
            .map(|a| Component::free(&format!("prev_action_{}", a.name))),
    );
    let actions = s
        .actuators
        .iter()
        .zip(servos(model, params, &ModelRobot::new(model, None)))
        .map(|(a, servo)| Component {
            name: format!("{}_target", a.name),
            low: Some(servo.low),
            high: Some(servo.high),
        })
        .collect();
    let term = |name: &str, kind, weight, description: &str| RewardTerm {
        name: name.into(),
        kind,
        weight,
        max_per_step: (kind == TermKind::Goal).then_some(1.0),
        description: description.into(),
    };
    let control_dt = s.timestep * params.frame_skip as f32;
    TaskInfo {
        name: "velocity_tracking".into(),
        description: format!(
            "track a commanded planar velocity and yaw rate with {} (legged-gym / IsaacLab semantics)",
            s.name.as_deref().unwrap_or("the model")
        ),
        observations,
        actions,
        reward_terms: vec![
            term(
                "lin_vel",
                TermKind::Goal,
                1.0,
                "exp(-|c_xy - v_xy|^2 / std^2), base frame",
            ),
            term(
                "yaw_rate",
                TermKind::Goal,
                0.5,
                "exp(-(c_yaw - w_z)^2 / std^2), base frame",
            ),
            term("lin_vel_z", TermKind::Auxiliary, 2.0, "-v_z^2 (m/s)"),
            term(
                "ang_vel_xy",
                TermKind::Auxiliary,
                0.05,
                "-(w_x^2 + w_y^2) (rad/s)",
            ),
            term(
                "torque",
                TermKind::Auxiliary,
                1e-5,
                "-sum tau_i^2, the servos' forces",
            ),
            term(
                "joint_acceleration",
                TermKind::Auxiliary,
                2.5e-7,
                "-sum qddot_i^2 over the actuated joints",
            ),
            term(
                "action_rate",
                TermKind::Auxiliary,
                0.01,
                "-sum (a_i - a_i,prev)^2, policy units",
            ),
        ],
        episode_metrics: vec![],
        default_episode_length: (EPISODE_SECONDS / control_dt).round().max(1.0) as usize,
        control_dt,
        physics_substeps: params.frame_skip,
        reward_scale: control_dt,
        // An estimate, as `forward`'s.
        memory_per_env_bytes: 1 << 20,
    }
}

/// One environment copy of `velocity_tracking` over a model.
pub struct VelocityTracking {
    info: Arc<TaskInfo>,
    params: VelocityTrackingParams,
    robot: ModelRobot,
    servos: Vec<Servo>,
    /// Observed `qpos` and `qvel` indices, and the built pose's `qpos`.
    observed_q: Vec<usize>,
    observed_v: Vec<usize>,
    built: Vec<f32>,
    /// This episode's command: forward and sideways velocity, yaw rate.
    command: [f32; 3],
    prev_action: Vec<f32>,
    prev_qd: Vec<f32>,
    /// Scratch for `qpos` and `qvel`, written by `observe` (which takes `&self`).
    state: RefCell<(Vec<f32>, Vec<f32>)>,
}

impl VelocityTracking {
    pub fn new(model: &Model, params: &VelocityTrackingParams, info: Arc<TaskInfo>) -> Self {
        let mut robot = ModelRobot::new(model, params.torso.as_deref());
        // The template's servos take the policy's targets as IsaacLab's do, not through
        // the model's activation filters.
        robot.without_actuator_dynamics();
        let servos = servos(model, params, &robot);
        // Motors become servos in rapier's solver: a position actuator with the servo's
        // gains and force cap, which the loader drives as MuJoCo's `<position>`.
        for (h, servo) in robot.handles.actuators.iter_mut().zip(&servos) {
            let a = &mut h.actuator;
            if a.kind != ActuatorKind::Position {
                a.kind = ActuatorKind::Position;
                a.kp = Some(servo.kp as f64);
                a.kv = Some(servo.kd as f64);
                a.force_range = Some([-servo.max_force as f64, servo.max_force as f64]);
            }
        }
        let (nq, nv) = (robot.layout.nq(), robot.layout.nv());
        let mut built = vec![0.0; nq];
        robot.qpos(&mut built);
        let (observed_q, observed_v) = observed(&Coordinates::new(model));
        let n_act = servos.len();
        Self {
            info,
            params: params.clone(),
            robot,
            servos,
            observed_q,
            observed_v,
            built,
            command: [0.0; 3],
            prev_action: vec![0.0; n_act],
            prev_qd: vec![0.0; n_act],
            state: RefCell::new((vec![0.0; nq], vec![0.0; nv])),
        }
    }

    /// The base's linear and angular velocity in its own frame.
    fn base_velocity(&self) -> (Vector, Vector) {
        let r = self.robot.torso_pose().rotation.inverse();
        let (v, w) = self.robot.torso_velocity();
        (r * v, r * w)
    }
}

/// A uniform draw from `[lo, hi]` (`lo` when the range is one value).
fn draw(rng: &mut dyn rand::RngCore, [lo, hi]: [f32; 2]) -> f32 {
    if lo < hi {
        rng.random_range(lo..=hi)
    } else {
        lo
    }
}

impl Task for VelocityTracking {
    fn info(&self) -> &TaskInfo {
        &self.info
    }

    fn reset(&mut self, rng: &mut dyn rand::RngCore) {
        self.robot.reset(rng, self.params.reset_noise);
        let p = &self.params;
        self.command = [
            draw(rng, p.lin_vel_x),
            draw(rng, p.lin_vel_y),
            draw(rng, p.yaw_rate),
        ];
        self.prev_action.fill(0.0);
        let qvel = &mut self.state.get_mut().1;
        self.robot.qvel(qvel);
        for (prev, s) in self.prev_qd.iter_mut().zip(&self.servos) {
            *prev = qvel[s.qvel];
        }
    }

    fn observe(&self, obs: &mut [f32]) {
        let mut state = self.state.borrow_mut();
        let (qpos, qvel) = &mut *state;
        self.robot.qpos(qpos);
        self.robot.qvel(qvel);
        let (v, w) = self.base_velocity();
        let g = self.robot.torso_pose().rotation.inverse() * -Vector::Z;
        let head = [
            v.x,
            v.y,
            v.z,
            w.x,
            w.y,
            w.z,
            g.x,
            g.y,
            g.z,
            self.command[0],
            self.command[1],
            self.command[2],
        ];
        obs[..head.len()].copy_from_slice(&head);
        let mut i = head.len();
        for &k in &self.observed_q {
            obs[i] = qpos[k] - self.built[k];
            i += 1;
        }
        for &k in &self.observed_v {
            obs[i] = qvel[k];
            i += 1;
        }
        obs[i..i + self.prev_action.len()].copy_from_slice(&self.prev_action);
        zero_non_finite(obs);
    }

    fn step(
        &mut self,
        action: &[f32],
        policy: &[f32],
        terms: &mut [f32],
        _metrics: &mut [f32],
    ) -> StepResult {
        self.robot.drive(action);
        self.robot.step(self.params.frame_skip);
        let (v, w) = self.base_velocity();
        let (qpos, qvel) = self.state.get_mut();
        self.robot.qpos(qpos);
        self.robot.qvel(qvel);
        let dt = self.info.control_dt;
        let (mut torque, mut accel, mut rate) = (0.0, 0.0, 0.0);
        for (j, s) in self.servos.iter().enumerate() {
            let (q, qd) = (qpos[s.qpos], qvel[s.qvel]);
            let tau = (s.kp * (action[j] - q) - s.kd * qd).clamp(-s.max_force, s.max_force);
            torque += tau * tau;
            accel += ((qd - self.prev_qd[j]) / dt).powi(2);
            self.prev_qd[j] = qd;
            rate += (policy[j] - self.prev_action[j]).powi(2);
            self.prev_action[j] = policy[j];
        }
        let var = self.params.tracking_std.powi(2);
        let c = self.command;
        let lin_err = (c[0] - v.x).powi(2) + (c[1] - v.y).powi(2);
        let values = [
            (-lin_err / var).exp(),
            (-(c[2] - w.z).powi(2) / var).exp(),
            -v.z * v.z,
            -(w.x * w.x + w.y * w.y),
            -torque,
            -accel,
            -rate,
        ];
        let finite = values.iter().all(|x| x.is_finite()) && qpos.iter().all(|q| q.is_finite());
        for (t, x) in terms.iter_mut().zip(values) {
            *t = if finite { x } else { 0.0 };
        }
        let fell = self.params.terminate_on_base_contact && self.robot.torso_touches();
        StepResult {
            terminated: !finite || fell,
        }
    }

    fn physics(&self) -> &PhysicsWorld {
        &self.robot.world.physics
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::ModelFiles;
    use crate::tasks::TaskSource;
    use crate::testing::models::{loaded, sled_files, SLED};

    /// A box on a free joint, 5 cm above a floor, with a hinged paddle lying in the box's
    /// plane: dropped, the box itself lands on the floor.
    const DROP: &str = r#"<mujoco model="drop">
      <option timestep="0.01"/>
      <worldbody>
        <geom name="floor" type="plane" size="5 5 0.1"/>
        <body name="base" pos="0 0 0.1">
          <freejoint name="root"/>
          <geom type="box" size="0.1 0.1 0.05" mass="1"/>
          <body name="paddle" pos="0.1 0 0">
            <joint name="hip" type="hinge" axis="0 0 1" range="-1 1"/>
            <geom type="capsule" fromto="0 0 0 0.1 0 0" size="0.02" mass="0.1"/>
          </body>
        </body>
      </worldbody>
      <actuator><motor name="hip" joint="hip" ctrlrange="-1 1" gear="2"/></actuator>
    </mujoco>"#;

    fn sled() -> Arc<Model> {
        loaded(&sled_files(SLED))
    }

    fn rollout(
        source: &TaskSource,
        action: &[f32],
        steps: usize,
    ) -> (Box<dyn Task>, Vec<f32>, Option<usize>) {
        let mut task = source.make();
        let mut rng = rand_pcg::Pcg64::new(3, 1);
        task.reset(&mut rng);
        let info = source.info();
        let mut terms = vec![0.0; info.reward_terms.len()];
        let policy: Vec<f32> = (0..action.len())
            .map(|j| super::super::to_policy_units(action[j], info.action_bounds(j)))
            .collect();
        for i in 0..steps {
            if task.step(action, &policy, &mut terms, &mut []).terminated {
                return (task, terms, Some(i));
            }
        }
        (task, terms, None)
    }

    #[test]
    fn a_motor_becomes_a_servo_that_holds_its_target() {
        let params = VelocityTrackingParams {
            reset_noise: 0.0,
            stiffness: 50.0,
            damping: 5.0,
            ..VelocityTrackingParams::default()
        };
        let source = TaskSource::velocity_tracking(sled(), params);
        let info = source.info().clone();
        // The slide is unlimited: +-0.5 m around the built pose; the hinge keeps its range.
        assert_eq!(info.action_bounds(0), (-0.5, 0.5));
        assert_eq!(info.action_bounds(1), (-0.5, 0.5));
        // The base terms, the hinge (the slide is the root's), both previous actions.
        assert_eq!(info.obs_dim(), 12 + 1 + 1 + 2, "{:?}", info.observations);
        let (task, _, ended) = rollout(&source, &[0.3, 0.0], 100);
        assert_eq!(ended, None, "the sled never touches the floor");
        let mut obs = vec![0.0; info.obs_dim()];
        task.observe(&mut obs);
        // The slide is the root's own coordinate, not observed: its position is the
        // base's, read from the world.
        let x = task
            .physics()
            .bodies
            .iter()
            .map(|(_, b)| b.translation().x)
            .fold(f32::MIN, f32::max);
        assert!((x - 0.3).abs() < 0.02, "sled at {x}, target 0.3");
        // At rest, upright: gravity straight down in the base frame.
        assert!((obs[8] + 1.0).abs() < 1e-3, "gravity {:?}", &obs[6..9]);
        assert!(obs[0].abs() < 0.05, "still at its target: {}", obs[0]);
    }

    #[test]
    fn tracking_is_rewarded_by_the_kernel_and_a_fixed_command_is_kept() {
        let params = VelocityTrackingParams {
            reset_noise: 0.0,
            lin_vel_x: [0.5, 0.5],
            lin_vel_y: [0.0, 0.0],
            yaw_rate: [0.0, 0.0],
            ..VelocityTrackingParams::default()
        };
        let source = TaskSource::velocity_tracking(sled(), params);
        let (task, terms, _) = rollout(&source, &[0.0, 0.0], 50);
        let mut obs = vec![0.0; source.info().obs_dim()];
        task.observe(&mut obs);
        assert_eq!(&obs[9..12], &[0.5, 0.0, 0.0]);
        // Held still, the robot misses the command by 0.5 m/s: exp(-0.25 / 0.25).
        assert!(
            (terms[0] - (-1.0f32).exp()).abs() < 0.02,
            "lin_vel {}",
            terms[0]
        );
        assert!((terms[1] - 1.0).abs() < 1e-3, "yaw_rate {}", terms[1]);
        assert!(terms[4] <= 0.0 && terms[6] <= 0.0);
        // Commands are drawn per episode within their ranges, the same for the same seed.
        let free = TaskSource::velocity_tracking(sled(), VelocityTrackingParams::default());
        let mut a = free.make();
        let mut b = free.make();
        for seed in 0..20 {
            a.reset(&mut rand_pcg::Pcg64::new(seed, 1));
            b.reset(&mut rand_pcg::Pcg64::new(seed, 1));
            let (mut oa, mut ob) = (
                vec![0.0; free.info().obs_dim()],
                vec![0.0; free.info().obs_dim()],
            );
            a.observe(&mut oa);
            b.observe(&mut ob);
            assert_eq!(oa, ob);
            assert!(oa[9..12].iter().all(|c| c.abs() <= 1.0), "{:?}", &oa[9..12]);
        }
    }

    #[test]
    fn the_base_touching_the_floor_ends_the_episode() {
        let model = loaded(&ModelFiles::single("drop.xml", DROP).unwrap());
        let source =
            TaskSource::velocity_tracking(model.clone(), VelocityTrackingParams::default());
        assert_eq!(source.info().action_dim(), 1);
        let (_, _, ended) = rollout(&source, &[0.0], 100);
        let ended = ended.expect("the box lands on the floor");
        assert!(ended < 20, "landed after {ended} steps");
        let params = VelocityTrackingParams {
            terminate_on_base_contact: false,
            ..VelocityTrackingParams::default()
        };
        let source = TaskSource::velocity_tracking(model, params);
        assert_eq!(rollout(&source, &[0.0], 100).2, None);
    }

    #[test]
    fn parameters_are_checked_with_their_field() {
        let params = VelocityTrackingParams {
            frame_skip: 0,
            lin_vel_x: [1.0, -1.0],
            stiffness: 0.0,
            damping: -1.0,
            torso: Some("nose".into()),
            ..VelocityTrackingParams::default()
        };
        let fields: Vec<String> = params
            .problems(Some(&sled()))
            .into_iter()
            .map(|(f, _)| f)
            .collect();
        assert_eq!(
            fields,
            ["frame_skip", "lin_vel_x", "stiffness", "damping", "torso"]
        );
        assert_eq!(unsupported(&sled()), None);
    }
}
