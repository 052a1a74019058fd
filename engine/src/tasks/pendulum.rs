//! `pendulum`: torque-limited swing-up with Pendulum-v1's physics.
//!
//! A uniform rod (m = 1, l = 1) on a fixed hinge, g = 10, |u| <= 2, dt = 0.05, 200 steps,
//! start uniform in theta in [-pi, pi], theta_dot in [-1, 1], and theta_dot clipped to
//! +-8 after each step as Pendulum-v1 does. theta = 0 is upright. The equation of motion
//! is theta'' = 3g/(2l) sin(theta) + 3/(m l^2) u.

use rapier3d::prelude::*;

use super::scene::{Part, Shape};
use super::world::{empty_world, remove_joint_damping, rod_mass, JointKind, World};
use super::{uniform, Component, RewardTerm, StepResult, Task, TaskInfo, TermKind};

pub const MASS: f32 = 1.0;
pub const LENGTH: f32 = 1.0;
pub const GRAVITY: f32 = 10.0;
pub const MAX_TORQUE: f32 = 2.0;
pub const MAX_SPEED: f32 = 8.0;
pub const DT: f32 = 0.05;
/// Physics steps per control step: Pendulum-v1 integrates once per 0.05 s; we take finer
/// steps so the motion follows the continuous equations (see the physics test).
pub const SUBSTEPS: usize = 5;

pub struct Pendulum {
    info: TaskInfo,
    world: World,
    rod: RigidBodyHandle,
    hinge: MultibodyJointHandle,
}

impl Default for Pendulum {
    fn default() -> Self {
        Self::new()
    }
}

impl Pendulum {
    pub fn new() -> Self {
        let mut w = empty_world(GRAVITY, DT / SUBSTEPS as f32);
        let base = w.insert_body(RigidBodyBuilder::fixed());
        // Built upright: the rod's centre is l/2 above the hinge.
        let rod = w.insert_body(
            RigidBodyBuilder::dynamic()
                .translation(Vector::new(0.0, LENGTH / 2.0, 0.0))
                .additional_mass_properties(rod_mass(MASS, LENGTH)),
        );
        let hinge = RevoluteJointBuilder::new(Vector::Z)
            .local_anchor1(Vector::ZERO)
            .local_anchor2(Vector::new(0.0, -LENGTH / 2.0, 0.0));
        let hinge = w
            .insert_multibody_joint(base, rod, hinge)
            .expect("a hinge on a fixed base is a valid multibody");
        remove_joint_damping(&mut w, hinge);
        w.bodies[rod].recompute_mass_properties_from_colliders(&w.colliders);
        Self {
            info: info(),
            world: World::new(w),
            rod,
            hinge,
        }
    }

    pub fn theta(&self) -> f32 {
        self.world.joint_position(self.hinge, JointKind::Revolute)
    }

    pub fn theta_dot(&self) -> f32 {
        self.world.joint_velocity(self.hinge)
    }

    /// Resets to a given state; exposed for the physics tests.
    pub fn set_state(&mut self, theta: f32, theta_dot: f32) {
        self.world.reset();
        self.world
            .set_multibody_state(self.hinge, &[theta], &[theta_dot]);
    }
}

fn info() -> TaskInfo {
    TaskInfo {
        name: "pendulum".into(),
        description: "Swing a torque-limited pendulum up and hold it (Pendulum-v1 physics)".into(),
        observations: vec![
            Component::within("cos_theta", 1.0),
            Component::within("sin_theta", 1.0),
            Component::within("theta_dot", MAX_SPEED),
        ],
        actions: vec![Component::within("torque", MAX_TORQUE)],
        reward_terms: vec![
            RewardTerm {
                name: "uprightness".into(),
                kind: TermKind::Goal,
                weight: 1.0,
                max_per_step: Some(1.0),
                description: "(1 + cos theta) / 2".into(),
            },
            RewardTerm {
                name: "velocity".into(),
                kind: TermKind::Auxiliary,
                weight: 0.01,
                max_per_step: None,
                description: "-theta_dot^2".into(),
            },
            RewardTerm {
                name: "torque".into(),
                kind: TermKind::Auxiliary,
                weight: 0.001,
                max_per_step: None,
                description: "-u^2".into(),
            },
        ],
        episode_metrics: vec!["gym_return".into()],
        default_episode_length: 200,
        control_dt: DT,
        physics_substeps: SUBSTEPS,
        reward_scale: DT,
        memory_per_env_bytes: 64 << 10,
    }
}

/// Angle wrapped to [-pi, pi], as Pendulum-v1's `angle_normalize`.
pub fn angle_normalize(x: f32) -> f32 {
    use std::f32::consts::PI;
    (x + PI).rem_euclid(2.0 * PI) - PI
}

impl Task for Pendulum {
    fn info(&self) -> &TaskInfo {
        &self.info
    }

    fn physics(&self) -> &PhysicsWorld {
        &self.world.physics
    }

    /// The 1 m rod, drawn: it carries mass properties only.
    fn visuals(&self) -> Vec<(RigidBodyHandle, Part)> {
        let half = LENGTH / 2.0;
        let rod = Shape::Capsule {
            a: [0.0, -half, 0.0],
            b: [0.0, half, 0.0],
            radius: 0.04,
        };
        vec![(self.rod, Part::at_origin(rod))]
    }

    fn reset(&mut self, rng: &mut dyn rand::RngCore) {
        let theta = uniform(rng, std::f32::consts::PI);
        let theta_dot = uniform(rng, 1.0);
        self.set_state(theta, theta_dot);
    }

    fn observe(&self, obs: &mut [f32]) {
        let th = self.theta();
        obs[0] = th.cos();
        obs[1] = th.sin();
        obs[2] = self.theta_dot();
    }

    /// Pendulum-v1 charges the clipped torque, and so does this (not the raw output).
    fn step(
        &mut self,
        action: &[f32],
        _policy: &[f32],
        terms: &mut [f32],
        metrics: &mut [f32],
    ) -> StepResult {
        let u = action[0].clamp(-MAX_TORQUE, MAX_TORQUE);
        // Pendulum-v1 scores the state before the step.
        let th = self.theta();
        let thdot = self.theta_dot();
        let thn = angle_normalize(th);
        metrics[0] = -(thn * thn + 0.1 * thdot * thdot + 0.001 * u * u);
        terms[0] = (1.0 + th.cos()) / 2.0;
        terms[1] = -thdot * thdot;
        terms[2] = -u * u;
        for _ in 0..SUBSTEPS {
            self.world.set_torque(self.rod, Vector::new(0.0, 0.0, u));
            self.world.step();
        }
        self.world.clamp_joint_velocity(self.hinge, MAX_SPEED);
        StepResult { terminated: false }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// theta'' = 3g/(2l) sin(theta) + 3u/(m l^2), integrated with RK4 at a fine step.
    fn analytic(theta0: f64, u: f64, t: f64) -> f64 {
        let (g, l, m) = (GRAVITY as f64, LENGTH as f64, MASS as f64);
        let f = |th: f64| 1.5 * g / l * th.sin() + 3.0 * u / (m * l * l);
        let h = 1e-5;
        let (mut th, mut w) = (theta0, 0.0);
        for _ in 0..(t / h).round() as usize {
            let (k1t, k1w) = (w, f(th));
            let (k2t, k2w) = (w + 0.5 * h * k1w, f(th + 0.5 * h * k1t));
            let (k3t, k3w) = (w + 0.5 * h * k2w, f(th + 0.5 * h * k2t));
            let (k4t, k4w) = (w + h * k3w, f(th + h * k3t));
            th += h / 6.0 * (k1t + 2.0 * k2t + 2.0 * k3t + k4t);
            w += h / 6.0 * (k1w + 2.0 * k2w + 2.0 * k3w + k4w);
        }
        th
    }

    #[test]
    fn falling_rod_follows_the_equation_of_motion() {
        let mut p = Pendulum::new();
        p.set_state(0.1, 0.0);
        let steps = 12; // 0.6 s: the rod is past horizontal
        let mut terms = [0.0; 3];
        let mut metrics = [0.0; 1];
        for _ in 0..steps {
            crate::tasks::step_task_units(&mut p, &[0.0], &mut terms, &mut metrics);
        }
        let expected = analytic(0.1, 0.0, steps as f64 * DT as f64);
        let got = p.theta() as f64;
        assert!(
            (got - expected).abs() / expected.abs() < 0.02,
            "theta after fall: {got} vs analytic {expected}"
        );
    }

    #[test]
    fn torque_accelerates_as_the_equation_says() {
        let mut p = Pendulum::new();
        // Hanging down, gravity has no moment at first: the torque alone accelerates it.
        p.set_state(std::f32::consts::PI, 0.0);
        let mut terms = [0.0; 3];
        let mut metrics = [0.0; 1];
        for _ in 0..4 {
            crate::tasks::step_task_units(&mut p, &[1.0], &mut terms, &mut metrics);
        }
        let expected = analytic(std::f64::consts::PI, 1.0, 4.0 * DT as f64);
        let got = p.theta() as f64;
        let moved = expected - std::f64::consts::PI;
        assert!(
            (got - expected).abs() / moved.abs() < 0.02,
            "theta under torque: {got} vs analytic {expected}"
        );
    }

    #[test]
    fn speed_is_clipped_like_pendulum_v1() {
        let mut p = Pendulum::new();
        p.set_state(0.0, 7.9);
        let mut terms = [0.0; 3];
        let mut metrics = [0.0; 1];
        for _ in 0..40 {
            crate::tasks::step_task_units(&mut p, &[MAX_TORQUE], &mut terms, &mut metrics);
            assert!(p.theta_dot().abs() <= MAX_SPEED + 1e-4);
        }
    }
}
