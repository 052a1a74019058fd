//! `cartpole` (CartPole-v1 semantics) and `cartpole_swingup`, on one multibody rig:
//! a cart on a prismatic joint along x and a pole on a revolute joint, built upright.
//!
//! CartPole-v1 constants: cart 1 kg, pole 0.1 kg, pole half-length 0.5 m (a uniform rod of
//! 1 m), g = 9.8, force 10 N, dt = 0.02. theta > 0 tilts the pole towards +x, as in gym.

use rapier3d::prelude::*;

use super::scene::{Part, Shape};
use super::world::{empty_world, remove_joint_damping, rod_mass, JointKind, World};
use super::{uniform, Component, RewardTerm, StepResult, Task, TaskInfo, TermKind};

pub const CART_MASS: f32 = 1.0;
pub const POLE_MASS: f32 = 0.1;
pub const HALF_LENGTH: f32 = 0.5;
pub const GRAVITY: f32 = 9.8;
pub const FORCE_MAG: f32 = 10.0;
pub const X_LIMIT: f32 = 2.4;
pub const THETA_LIMIT: f32 = 12.0 * std::f32::consts::PI / 180.0;

/// The cart-pole physics shared by both tasks.
pub struct Rig {
    world: World,
    cart: RigidBodyHandle,
    pole: RigidBodyHandle,
    rail: MultibodyJointHandle,
    hinge: MultibodyJointHandle,
    substeps: usize,
}

/// The state `(x, x_dot, theta, theta_dot)`.
#[derive(Clone, Copy, Debug)]
pub struct State {
    pub x: f32,
    pub x_dot: f32,
    pub theta: f32,
    pub theta_dot: f32,
}

impl Rig {
    pub fn new(dt: f32, substeps: usize) -> Self {
        let mut w = empty_world(GRAVITY, dt / substeps as f32);
        let ground = w.insert_body(RigidBodyBuilder::fixed());
        let cart = w.insert_body(RigidBodyBuilder::dynamic().additional_mass_properties(
            MassProperties::new(Vector::ZERO, CART_MASS, Vector::splat(0.1)),
        ));
        let pole = w.insert_body(
            RigidBodyBuilder::dynamic()
                .translation(Vector::new(0.0, HALF_LENGTH, 0.0))
                .additional_mass_properties(rod_mass(POLE_MASS, 2.0 * HALF_LENGTH)),
        );
        let rail = w
            .insert_multibody_joint(ground, cart, PrismaticJointBuilder::new(Vector::X))
            .expect("a rail on a fixed base is a valid multibody");
        // About -z, so that a positive angle tilts the pole towards +x as in gym.
        let hinge = RevoluteJointBuilder::new(-Vector::Z)
            .local_anchor1(Vector::ZERO)
            .local_anchor2(Vector::new(0.0, -HALF_LENGTH, 0.0));
        let hinge = w
            .insert_multibody_joint(cart, pole, hinge)
            .expect("a hinge on the cart extends the rail's multibody");
        remove_joint_damping(&mut w, hinge);
        for b in [cart, pole] {
            w.bodies[b].recompute_mass_properties_from_colliders(&w.colliders);
        }
        Self {
            world: World::new(w),
            cart,
            pole,
            rail,
            hinge,
            substeps,
        }
    }

    /// A 0.4 m cart and the 1 m pole, drawn: the bodies carry mass properties only.
    fn visuals(&self) -> Vec<(RigidBodyHandle, Part)> {
        let pole = Shape::Capsule {
            a: [0.0, -HALF_LENGTH, 0.0],
            b: [0.0, HALF_LENGTH, 0.0],
            radius: 0.025,
        };
        vec![
            (
                self.cart,
                Part::at_origin(Shape::Cuboid {
                    half_extents: [0.2, 0.1, 0.1],
                }),
            ),
            (self.pole, Part::at_origin(pole)),
        ]
    }

    pub fn state(&self) -> State {
        State {
            x: self.world.joint_position(self.rail, JointKind::Prismatic),
            x_dot: self.world.joint_velocity(self.rail),
            theta: self.world.joint_position(self.hinge, JointKind::Revolute),
            theta_dot: self.world.joint_velocity(self.hinge),
        }
    }

    pub fn set_state(&mut self, s: State) {
        self.world.reset();
        self.world
            .set_multibody_state(self.rail, &[s.x, s.theta], &[s.x_dot, s.theta_dot]);
    }

    /// One control step with a horizontal force (newtons) on the cart.
    pub fn step(&mut self, force: f32) {
        for _ in 0..self.substeps {
            self.world
                .set_force(self.cart, Vector::new(force, 0.0, 0.0));
            self.world.step();
        }
    }
}

fn force_action() -> Vec<Component> {
    vec![Component::within("force", FORCE_MAG)]
}

/// CartPole-v1: keep the pole within 12 degrees and the cart within 2.4 m for 500 steps.
pub struct CartPole {
    info: TaskInfo,
    rig: Rig,
}

impl Default for CartPole {
    fn default() -> Self {
        Self::new()
    }
}

impl CartPole {
    pub const DT: f32 = 0.02;
    /// CartPole-v1 takes one Euler step of 0.02 s; two physics steps follow the continuous
    /// equations more closely at ~7 us each.
    pub const SUBSTEPS: usize = 2;

    pub fn new() -> Self {
        Self {
            info: TaskInfo {
                name: "cartpole".into(),
                description: "Balance a pole on a cart (CartPole-v1 semantics)".into(),
                observations: vec![
                    Component::within("x", 2.4 * 2.0),
                    Component::free("x_dot"),
                    Component::within("theta", THETA_LIMIT * 2.0),
                    Component::free("theta_dot"),
                ],
                actions: force_action(),
                reward_terms: vec![RewardTerm {
                    name: "alive".into(),
                    kind: TermKind::Goal,
                    weight: 1.0,
                    max_per_step: Some(1.0),
                    description: "1 for every step the pole is up and the cart on the track".into(),
                }],
                episode_metrics: vec![],
                default_episode_length: 500,
                control_dt: Self::DT,
                physics_substeps: Self::SUBSTEPS,
                reward_scale: 1.0,
                memory_per_env_bytes: 64 << 10,
            },
            rig: Rig::new(Self::DT, Self::SUBSTEPS),
        }
    }

    pub fn rig(&mut self) -> &mut Rig {
        &mut self.rig
    }
}

impl Task for CartPole {
    fn info(&self) -> &TaskInfo {
        &self.info
    }

    fn physics(&self) -> &PhysicsWorld {
        &self.rig.world.physics
    }

    fn visuals(&self) -> Vec<(RigidBodyHandle, Part)> {
        self.rig.visuals()
    }

    fn reset(&mut self, rng: &mut dyn rand::RngCore) {
        self.rig.set_state(State {
            x: uniform(rng, 0.05),
            x_dot: uniform(rng, 0.05),
            theta: uniform(rng, 0.05),
            theta_dot: uniform(rng, 0.05),
        });
    }

    fn observe(&self, obs: &mut [f32]) {
        let s = self.rig.state();
        obs.copy_from_slice(&[s.x, s.x_dot, s.theta, s.theta_dot]);
    }

    fn step(
        &mut self,
        action: &[f32],
        _policy: &[f32],
        terms: &mut [f32],
        _metrics: &mut [f32],
    ) -> StepResult {
        self.rig.step(action[0]);
        let s = self.rig.state();
        // CartPole-v1 pays 1 on the step that terminates, too.
        terms[0] = 1.0;
        StepResult {
            terminated: s.x.abs() > X_LIMIT || s.theta.abs() > THETA_LIMIT,
        }
    }
}

/// Swing the pole up from hanging and balance it, with the cart kept on a 2.4 m track.
pub struct CartPoleSwingup {
    info: TaskInfo,
    rig: Rig,
}

impl Default for CartPoleSwingup {
    fn default() -> Self {
        Self::new()
    }
}

impl CartPoleSwingup {
    pub const DT: f32 = 0.01;

    pub fn new() -> Self {
        Self {
            info: TaskInfo {
                name: "cartpole_swingup".into(),
                description: "Swing a hanging pole up and balance it; leaving the track ends \
                              the episode"
                    .into(),
                observations: vec![
                    Component::within("x", X_LIMIT),
                    Component::free("x_dot"),
                    Component::within("cos_theta", 1.0),
                    Component::within("sin_theta", 1.0),
                    Component::free("theta_dot"),
                ],
                actions: force_action(),
                reward_terms: vec![
                    RewardTerm {
                        name: "uprightness".into(),
                        kind: TermKind::Goal,
                        weight: 1.0,
                        max_per_step: Some(1.0),
                        description: "(1 + cos theta) / 2".into(),
                    },
                    RewardTerm {
                        name: "centred".into(),
                        kind: TermKind::Auxiliary,
                        weight: 0.2,
                        max_per_step: None,
                        description: "1 - (x / 2.4)^2".into(),
                    },
                    RewardTerm {
                        name: "control".into(),
                        kind: TermKind::Auxiliary,
                        weight: 0.2,
                        max_per_step: None,
                        description: "-(u / u_max)^2".into(),
                    },
                ],
                episode_metrics: vec![],
                default_episode_length: 1000,
                control_dt: Self::DT,
                physics_substeps: 1,
                reward_scale: Self::DT,
                memory_per_env_bytes: 64 << 10,
            },
            rig: Rig::new(Self::DT, 1),
        }
    }
}

impl Task for CartPoleSwingup {
    fn info(&self) -> &TaskInfo {
        &self.info
    }

    fn physics(&self) -> &PhysicsWorld {
        &self.rig.world.physics
    }

    fn visuals(&self) -> Vec<(RigidBodyHandle, Part)> {
        self.rig.visuals()
    }

    fn reset(&mut self, rng: &mut dyn rand::RngCore) {
        self.rig.set_state(State {
            x: uniform(rng, 0.05),
            x_dot: uniform(rng, 0.05),
            theta: std::f32::consts::PI + uniform(rng, 0.05),
            theta_dot: uniform(rng, 0.05),
        });
    }

    fn observe(&self, obs: &mut [f32]) {
        let s = self.rig.state();
        obs.copy_from_slice(&[s.x, s.x_dot, s.theta.cos(), s.theta.sin(), s.theta_dot]);
    }

    fn step(
        &mut self,
        action: &[f32],
        policy: &[f32],
        terms: &mut [f32],
        _metrics: &mut [f32],
    ) -> StepResult {
        // The action penalty is on the raw policy output, as IsaacLab's.
        let u = policy[0];
        self.rig.step(action[0]);
        let s = self.rig.state();
        terms[0] = (1.0 + s.theta.cos()) / 2.0;
        terms[1] = (1.0 - (s.x / X_LIMIT).powi(2)).max(0.0);
        terms[2] = -u * u;
        StepResult {
            terminated: s.x.abs() > X_LIMIT,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// CartPole-v1's equations of motion (Barto et al. 1983 as gym writes them), RK4.
    fn analytic(mut s: [f64; 4], force: f64, t: f64) -> [f64; 4] {
        let (g, mc, mp, l) = (
            GRAVITY as f64,
            CART_MASS as f64,
            POLE_MASS as f64,
            HALF_LENGTH as f64,
        );
        let deriv = |s: [f64; 4]| {
            let (_, xd, th, thd) = (s[0], s[1], s[2], s[3]);
            let total = mc + mp;
            let temp = (force + mp * l * thd * thd * th.sin()) / total;
            let thacc = (g * th.sin() - th.cos() * temp)
                / (l * (4.0 / 3.0 - mp * th.cos() * th.cos() / total));
            let xacc = temp - mp * l * thacc * th.cos() / total;
            [xd, xacc, thd, thacc]
        };
        let h = 1e-5;
        for _ in 0..(t / h).round() as usize {
            let add = |a: [f64; 4], b: [f64; 4], k: f64| std::array::from_fn(|i| a[i] + k * b[i]);
            let k1 = deriv(s);
            let k2 = deriv(add(s, k1, h / 2.0));
            let k3 = deriv(add(s, k2, h / 2.0));
            let k4 = deriv(add(s, k3, h));
            s = std::array::from_fn(|i| {
                s[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
            });
        }
        s
    }

    fn simulate(force: f32, theta0: f32, steps: usize) -> State {
        simulate_rig(
            Rig::new(CartPole::DT, CartPole::SUBSTEPS),
            force,
            theta0,
            steps,
        )
    }

    fn simulate_rig(mut rig: Rig, force: f32, theta0: f32, steps: usize) -> State {
        rig.set_state(State {
            x: 0.0,
            x_dot: 0.0,
            theta: theta0,
            theta_dot: 0.0,
        });
        for _ in 0..steps {
            rig.step(force);
        }
        rig.state()
    }

    #[test]
    fn falling_pole_follows_the_equations_of_motion() {
        // 0.6 s from 0.1 rad: the pole is well past the 12 degree limit.
        let s = simulate(0.0, 0.1, 30);
        let a = analytic([0.0, 0.0, 0.1, 0.0], 0.0, 0.6);
        let rel = ((s.theta as f64) - a[2]).abs() / a[2].abs();
        assert!(rel < 0.02, "theta {} vs analytic {}", s.theta, a[2]);
        // Momentum: the cart moves opposite to the falling pole's centre.
        assert!(s.x < 0.0 && a[0] < 0.0, "x {} vs analytic {}", s.x, a[0]);
        assert!(((s.x as f64) - a[0]).abs() / a[0].abs() < 0.05);
    }

    #[test]
    fn pushed_cart_accelerates_as_the_equations_say() {
        let s = simulate(FORCE_MAG, 0.0, 25);
        let a = analytic([0.0; 4], FORCE_MAG as f64, 0.5);
        assert!(
            ((s.x as f64) - a[0]).abs() / a[0].abs() < 0.02,
            "x {} vs {}",
            s.x,
            a[0]
        );
        // Pushing right tips the pole left.
        assert!(s.theta < 0.0 && ((s.theta as f64) - a[2]).abs() / a[2].abs() < 0.02);
    }

    /// The swing-up rig steps once per 0.01 s control step: from hanging, a push swings
    /// the pole as the same equations say.
    #[test]
    fn swingup_rig_follows_the_equations_of_motion() {
        let rig = Rig::new(CartPoleSwingup::DT, 1);
        let pi = std::f32::consts::PI;
        let s = simulate_rig(rig, FORCE_MAG, pi, 50);
        let a = analytic([0.0, 0.0, pi as f64, 0.0], FORCE_MAG as f64, 0.5);
        let swing = a[2] - std::f64::consts::PI;
        let got = s.theta as f64 - std::f64::consts::PI;
        assert!(
            (got - swing).abs() / swing.abs() < 0.02,
            "swing {got} vs analytic {swing}"
        );
        assert!(
            ((s.x as f64) - a[0]).abs() / a[0].abs() < 0.02,
            "x {} vs {}",
            s.x,
            a[0]
        );
    }

    #[test]
    fn cartpole_terminates_when_the_pole_falls() {
        let mut t = CartPole::new();
        let mut rng = rand_pcg::Pcg64::new(3, 4);
        t.reset(&mut rng);
        let mut terms = [0.0];
        let mut steps = 0;
        while !crate::tasks::step_task_units(&mut t, &[FORCE_MAG], &mut terms, &mut []).terminated {
            steps += 1;
            assert!(steps < 500, "constant push must topple the pole");
        }
        assert!(steps > 3);
    }
}
