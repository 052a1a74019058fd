//! `decoy`: a cart on a rail between a decoy close by and the goal farther away, a
//! deceptive reward of the kind that lets a policy settle on the first payoff it finds.
//!
//! The cart (1 kg, viscous friction 1 N s/m, a push of at most 1 N: top speed 1 m/s)
//! starts at rest at the middle. Parking in the decoy zone, 0.4 m to the left, pays the
//! auxiliary term 0.5 per step; parking in the goal zone, 1 m to the right, pays the
//! goal term 1 per step. Both zones are 0.4 m wide, and friction parks the cart in either
//! without pushing. Pushing costs 0.1 a^2 per step, a the raw policy output, so that the
//! trip costs little against either payoff.
//!
//! Why it is a trap: the policy's initial noise (pushes drawn N(0, 1) each step, clipped)
//! finds the decoy in about half the episodes and the goal in 3 % (96 and 6 of 200,
//! `noise_finds_the_decoy_often_and_the_goal_rarely`). A policy gradient learns to drive
//! left first; once its noise has shrunk it no longer meets the goal, though the goal
//! pays twice as much per step: an episode that drives to the goal and holds there earns
//! 163 (163 steps in the zone at 1), one that drives to the decoy 91.5 (183 steps at
//! 0.5), before the reward scale dt. Standing still earns nothing at all.

use rapier3d::prelude::*;

use super::scene::{Part, Shape};
use super::world::{empty_world, JointKind, World};
use super::{uniform, Component, RewardTerm, StepResult, Task, TaskInfo, TermKind};

pub const MASS: f32 = 1.0;
/// Viscous friction (N per m/s): the top speed is `MAX_FORCE / FRICTION`.
pub const FRICTION: f32 = 1.0;
pub const MAX_FORCE: f32 = 1.0;
pub const DECOY_X: f32 = -0.4;
pub const GOAL_X: f32 = 1.0;
/// Half the width of each zone.
pub const ZONE: f32 = 0.2;
/// The rail's ends, out of the noise's reach in most episodes; the cart stops there.
pub const RAIL: [f32; 2] = [-1.5, 2.5];
pub const DECOY_PAY: f32 = 0.5;
pub const ENERGY_WEIGHT: f32 = 0.1;
pub const DT: f32 = 0.05;
pub const SUBSTEPS: usize = 5;
/// 10 s: full force reaches the goal zone's edge in about 1.6 s.
pub const EPISODE_STEPS: usize = 200;

pub struct Decoy {
    info: TaskInfo,
    world: World,
    ground: RigidBodyHandle,
    cart: RigidBodyHandle,
    rail: MultibodyJointHandle,
}

impl Default for Decoy {
    fn default() -> Self {
        Self::new()
    }
}

impl Decoy {
    pub fn new() -> Self {
        // No gravity along the rail: it is level.
        let mut w = empty_world(9.81, DT / SUBSTEPS as f32);
        let ground = w.insert_body(RigidBodyBuilder::fixed());
        let cart = w.insert_body(RigidBodyBuilder::dynamic().additional_mass_properties(
            MassProperties::new(Vector::ZERO, MASS, Vector::splat(0.1)),
        ));
        let rail = PrismaticJointBuilder::new(Vector::X).limits(RAIL);
        let rail = w
            .insert_multibody_joint(ground, cart, rail)
            .expect("a rail on a fixed base is a valid multibody");
        Self {
            info: info(),
            world: World::new(w),
            ground,
            cart,
            rail,
        }
    }

    /// The cart's position on the rail and its velocity.
    pub fn x(&self) -> (f32, f32) {
        (
            self.world.joint_position(self.rail, JointKind::Prismatic),
            self.world.joint_velocity(self.rail),
        )
    }

    /// Puts the cart at rest at `x`; exposed for the tests.
    pub fn set_x(&mut self, x: f32) {
        self.world.reset();
        self.world.set_multibody_state(self.rail, &[x], &[0.0]);
    }
}

fn info() -> TaskInfo {
    TaskInfo {
        name: "decoy".into(),
        description: "Drive a cart past the decoy close by to the goal farther down the rail (a deceptive reward)".into(),
        observations: vec![Component::free("position"), Component::free("velocity")],
        actions: vec![Component::within("force", MAX_FORCE)],
        reward_terms: vec![
            RewardTerm {
                name: "goal".into(),
                kind: TermKind::Goal,
                weight: 1.0,
                max_per_step: Some(1.0),
                description: "1 per step within 0.2 m of x = 1 (the goal zone)".into(),
            },
            RewardTerm {
                name: "decoy".into(),
                kind: TermKind::Auxiliary,
                weight: DECOY_PAY,
                max_per_step: None,
                description: "1 per step within 0.2 m of x = -0.4 (the decoy zone)".into(),
            },
            RewardTerm::push_energy(ENERGY_WEIGHT),
        ],
        episode_metrics: vec![],
        default_episode_length: EPISODE_STEPS,
        control_dt: DT,
        physics_substeps: SUBSTEPS,
        reward_scale: DT,
        memory_per_env_bytes: 64 << 10,
    }
}

fn in_zone(x: f32, centre: f32) -> f32 {
    ((x - centre).abs() <= ZONE) as u8 as f32
}

impl Task for Decoy {
    fn info(&self) -> &TaskInfo {
        &self.info
    }

    fn physics(&self) -> &PhysicsWorld {
        &self.world.physics
    }

    /// The cart (it carries mass properties only), the rail, and the two zones as pads
    /// under it.
    fn visuals(&self) -> Vec<(RigidBodyHandle, Part)> {
        let cart = Shape::Cuboid {
            half_extents: [0.1, 0.05, 0.05],
        };
        let pad = |x: f32, half: [f32; 3], y: f32| Part {
            shape: Shape::Cuboid { half_extents: half },
            translation: [x, y, 0.0],
            rotation: [0.0, 0.0, 0.0, 1.0],
        };
        let rail_half = (RAIL[1] - RAIL[0]) / 2.0;
        vec![
            (self.cart, Part::at_origin(cart)),
            (
                self.ground,
                pad(RAIL[0] + rail_half, [rail_half, 0.005, 0.02], -0.06),
            ),
            (self.ground, pad(DECOY_X, [ZONE, 0.01, 0.15], -0.07)),
            (self.ground, pad(GOAL_X, [ZONE, 0.01, 0.15], -0.07)),
        ]
    }

    /// At rest within 5 cm of the middle.
    fn reset(&mut self, rng: &mut dyn rand::RngCore) {
        self.set_x(uniform(rng, 0.05));
    }

    fn observe(&self, obs: &mut [f32]) {
        let (x, v) = self.x();
        obs[0] = x;
        obs[1] = v;
    }

    fn step(
        &mut self,
        action: &[f32],
        policy: &[f32],
        terms: &mut [f32],
        _metrics: &mut [f32],
    ) -> StepResult {
        for _ in 0..SUBSTEPS {
            let v = self.world.joint_velocity(self.rail);
            self.world
                .set_force(self.cart, Vector::new(action[0] - FRICTION * v, 0.0, 0.0));
            self.world.step();
        }
        let (x, _) = self.x();
        terms[0] = in_zone(x, GOAL_X);
        terms[1] = in_zone(x, DECOY_X);
        terms[2] = RewardTerm::push_energy_of(policy);
        StepResult {
            terminated: !x.is_finite(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tasks::step_task_units;

    /// Sums of the goal, decoy and energy terms over an episode from rest at the middle
    /// under `control` (position, velocity -> force).
    fn episode(mut control: impl FnMut(f32, f32) -> f32) -> [f32; 3] {
        let mut cart = Decoy::new();
        cart.set_x(0.0);
        let (mut obs, mut terms, mut sums) = ([0.0; 2], [0.0; 3], [0.0; 3]);
        for _ in 0..EPISODE_STEPS {
            cart.observe(&mut obs);
            let f = control(obs[0], obs[1]).clamp(-MAX_FORCE, MAX_FORCE);
            step_task_units(&mut cart, &[f], &mut terms, &mut []);
            for (s, t) in sums.iter_mut().zip(terms) {
                *s += t;
            }
        }
        sums
    }

    /// Drives to `target` and holds there: a PD law (with friction, x'' + 4 x' + 4 x
    /// = 4 target, critically damped), saturating at full force on the way.
    fn drive_to(target: f32) -> impl FnMut(f32, f32) -> f32 {
        move |x, v| 4.0 * (target - x) - 3.0 * v
    }

    /// The trap: standing still earns nothing; the decoy pays the auxiliary term and
    /// never the goal; the goal pays more, farther away.
    #[test]
    fn the_decoy_pays_less_than_the_goal_and_standing_still_nothing() {
        assert_eq!(episode(|_, _| 0.0), [0.0, 0.0, 0.0], "standing still");
        let [goal, decoy, energy] = episode(drive_to(DECOY_X));
        assert_eq!(goal, 0.0, "the decoy is not the goal");
        assert!(decoy > 180.0, "parked in the decoy zone for {decoy} steps");
        let [goal, decoy_on_the_way, goal_energy] = episode(drive_to(GOAL_X));
        assert_eq!(decoy_on_the_way, 0.0, "the goal lies the other way");
        assert!(goal > 150.0, "parked in the goal zone for {goal} steps");
        // The payoffs with the catalog's weights: the goal's is well above the decoy's,
        // and the trip's energy is small against either.
        let (goal_pay, decoy_pay) = (goal, DECOY_PAY * decoy);
        assert!(goal_pay > 1.5 * decoy_pay, "{goal_pay} against {decoy_pay}");
        assert!(ENERGY_WEIGHT * -goal_energy < 0.1 * goal_pay);
        assert!(ENERGY_WEIGHT * -energy < 0.1 * decoy_pay);
    }

    /// The trap's shape: pushes drawn N(0, 1) each step (clipped) reach the decoy zone in
    /// about half the episodes and the goal zone in a few, so a policy learns of the
    /// decoy first.
    #[test]
    fn noise_finds_the_decoy_often_and_the_goal_rarely() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_pcg::Pcg64::seed_from_u64(1);
        let (mut decoy, mut goal) = (0, 0);
        for _ in 0..200 {
            let [g, d, _] = episode(|_, _| {
                let n: f32 = rng.sample(rand_distr::StandardNormal);
                n.clamp(-1.0, 1.0) * MAX_FORCE
            });
            decoy += (d > 0.0) as usize;
            goal += (g > 0.0) as usize;
        }
        assert!(decoy >= 70, "the decoy in {decoy} of 200 noisy episodes");
        assert!(
            (1..=20).contains(&goal),
            "the goal in {goal} of 200 noisy episodes"
        );
    }

    /// Friction is the only force on a coasting cart: from 1 m/s it stops after
    /// v0 m / c = 1 m, as the exponential decay says.
    #[test]
    fn a_coasting_cart_stops_by_friction() {
        let mut cart = Decoy::new();
        let (x0, v0) = (RAIL[0] + 0.1, 1.0);
        cart.world.reset();
        cart.world.set_multibody_state(cart.rail, &[x0], &[v0]);
        let mut terms = [0.0; 3];
        for _ in 0..200 {
            step_task_units(&mut cart, &[0.0], &mut terms, &mut []);
        }
        let (x1, v1) = cart.x();
        let expected = v0 * MASS / FRICTION;
        assert!(
            ((x1 - x0) - expected).abs() < 0.03 * expected,
            "coasted {} m",
            x1 - x0
        );
        assert!(v1.abs() < 1e-3);
    }
}
