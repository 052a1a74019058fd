//! `mountain_car`: a car in a valley, too weak to drive straight out (Moore's mountain car,
//! as Gymnasium's MountainCarContinuous-v0 poses it), on rapier.
//!
//! The valley is a circular arc of radius R: the car rides it as the bob of a rigid arm
//! hinged at the arc's centre (a multibody revolute joint), which keeps it on the track
//! exactly and frictionlessly. A ball on a triangulated track gained about 25 % of its
//! energy every 4 s from the contact solver's corrections at the mesh's seams, with any
//! substep; the hinge conserves it. The arm's limit at `PHI_LEFT` is the left wall, as
//! Gymnasium's left bound. A horizontal push of at most `MAX_FORCE_RATIO` m g drives the
//! car: driving straight at the hill stalls where the track is steeper than the ratio
//! (4.6 degrees), and pushing from rest at the bottom all the way to the flag would not
//! give it the climb's energy anyway. It has to rock back and forth, about five times, to
//! build momentum.
//!
//! The flag is at `PHI_GOAL` on the right. Reaching it is the goal: from the step the car
//! first passes it, the goal term pays 1 per step to the end of the episode (Gymnasium ends
//! the episode there; a latch, observed as `flag`, keeps the step count and the goal
//! achievement of the catalog's other tasks). Every push costs energy: the auxiliary term
//! -a^2, on the raw policy output, weighted 1. Gymnasium pays 100 once at the flag and
//! charges 0.1 a^2 on each of up to 999 steps, so that a full-force episode costs about
//! what the flag pays; here the flag pays up to 450 (1 per step after it), and weight 1
//! (500 for a full-force episode) keeps that proportion. At Gymnasium's 0.1, PPO with
//! entropy 0.01 found the flag here and kept it. Standing still costs nothing and earns
//! nothing: the local optimum that vanilla PPO, exploring by noise alone, is known to
//! settle in.

use rapier3d::prelude::*;

use super::scene::{Part, Shape};
use super::world::{empty_world, remove_joint_damping, JointKind, World};
use super::{uniform, Component, RewardTerm, StepResult, Task, TaskInfo, TermKind};

pub const GRAVITY: f32 = 9.81;
/// The valley's radius: the flag is R (1 - cos 45 degrees) = 0.29 m above the bottom.
pub const RADIUS: f32 = 1.0;
pub const PHI_LEFT: f32 = -1.05;
pub const PHI_GOAL: f32 = 45.0 * std::f32::consts::PI / 180.0;
/// The largest push over m g.
/// The largest push over m g. Calibrated so that the policy's initial noise rarely finds
/// the flag: pushes drawn N(0, 1) (clipped) each step reach it in 3 of 100 episodes,
/// against 14 at 0.1 and none at 0.06 (`noise_rarely_reaches_the_flag`).
pub const MAX_FORCE_RATIO: f32 = 0.08;
pub const MASS: f32 = 1.0;
pub const DT: f32 = 0.1;
pub const SUBSTEPS: usize = 10;
/// 50 s: a car that rocks out in 5 s (the bang-bang controller's time) has the flag for
/// 90 % of the episode.
pub const EPISODE_STEPS: usize = 500;

pub struct MountainCar {
    info: TaskInfo,
    world: World,
    pivot: RigidBodyHandle,
    car: RigidBodyHandle,
    arm: MultibodyJointHandle,
    /// Whether the car has passed the flag in this episode.
    flag: bool,
}

impl Default for MountainCar {
    fn default() -> Self {
        Self::new()
    }
}

impl MountainCar {
    pub fn new() -> Self {
        let mut w = empty_world(GRAVITY, DT / SUBSTEPS as f32);
        let pivot =
            w.insert_body(RigidBodyBuilder::fixed().translation(Vector::new(0.0, RADIUS, 0.0)));
        // A point mass at the bottom of the arc; the arm itself is massless.
        let car = w.insert_body(RigidBodyBuilder::dynamic().additional_mass_properties(
            MassProperties::new(Vector::ZERO, MASS, Vector::splat(1e-4 * MASS)),
        ));
        // The right limit lies beyond the flag, out of reach of the car's energy budget
        // within an episode; it only keeps the arm from going round.
        let arm = RevoluteJointBuilder::new(Vector::Z)
            .local_anchor1(Vector::ZERO)
            .local_anchor2(Vector::new(0.0, RADIUS, 0.0))
            .limits([PHI_LEFT, 1.5]);
        let arm = w
            .insert_multibody_joint(pivot, car, arm)
            .expect("a hinge on a fixed base is a valid multibody");
        remove_joint_damping(&mut w, arm);
        Self {
            info: info(),
            world: World::new(w),
            pivot,
            car,
            arm,
            flag: false,
        }
    }

    /// The arm's angle from the bottom (positive towards the flag) and its rate.
    pub fn phi(&self) -> (f32, f32) {
        (
            self.world.joint_position(self.arm, JointKind::Revolute),
            self.world.joint_velocity(self.arm),
        )
    }

    /// Puts the car at rest at angle `phi`, the flag not reached; exposed for the tests.
    pub fn set_phi(&mut self, phi: f32) {
        self.world.reset();
        self.world.set_multibody_state(self.arm, &[phi], &[0.0]);
        self.flag = false;
    }
}

fn info() -> TaskInfo {
    TaskInfo {
        name: "mountain_car".into(),
        description: "Rock a weak car out of a valley to the flag on the far hill (MountainCarContinuous-v0's problem on rapier)".into(),
        observations: vec![
            Component::free("position"),
            Component::free("velocity"),
            Component {
                name: "flag".into(),
                low: Some(0.0),
                high: Some(1.0),
            },
        ],
        actions: vec![Component::within(
            "force",
            MAX_FORCE_RATIO * MASS * GRAVITY,
        )],
        reward_terms: vec![
            RewardTerm {
                name: "flag".into(),
                kind: TermKind::Goal,
                weight: 1.0,
                max_per_step: Some(1.0),
                description: "1 for every step from the first that passes the flag".into(),
            },
            RewardTerm::push_energy(1.0),
        ],
        episode_metrics: vec![],
        default_episode_length: EPISODE_STEPS,
        control_dt: DT,
        physics_substeps: SUBSTEPS,
        reward_scale: DT,
        memory_per_env_bytes: 64 << 10,
    }
}

impl Task for MountainCar {
    fn info(&self) -> &TaskInfo {
        &self.info
    }

    fn physics(&self) -> &PhysicsWorld {
        &self.world.physics
    }

    /// The car, a point mass, as a ball; the valley, from the left wall to past the flag,
    /// as 40 short planks on the pivot; the flag as a post.
    fn visuals(&self) -> Vec<(RigidBodyHandle, Part)> {
        let mut parts = vec![(self.car, Part::at_origin(Shape::Ball { radius: 0.05 }))];
        let (from, to, n) = (PHI_LEFT, PHI_GOAL + 0.2, 40);
        let plank = RADIUS * (to - from) / n as f32;
        for i in 0..n {
            let phi = from + (i as f32 + 0.5) * (to - from) / n as f32;
            // The car's centre runs on the arc: the planks lie just under it.
            let r = RADIUS + 0.06;
            let turn = Rotation::from_rotation_z(phi);
            parts.push((
                self.pivot,
                Part {
                    shape: Shape::Cuboid {
                        half_extents: [plank / 2.0, 0.01, 0.1],
                    },
                    translation: [r * phi.sin(), -r * phi.cos(), 0.0],
                    rotation: [turn.x, turn.y, turn.z, turn.w],
                },
            ));
        }
        let flag = Rotation::from_rotation_z(PHI_GOAL);
        parts.push((
            self.pivot,
            Part {
                shape: Shape::Cuboid {
                    half_extents: [0.01, 0.15, 0.01],
                },
                // Standing on the track at the flag, towards the pivot.
                translation: [
                    (RADIUS - 0.15) * PHI_GOAL.sin(),
                    -(RADIUS - 0.15) * PHI_GOAL.cos(),
                    0.0,
                ],
                rotation: [flag.x, flag.y, flag.z, flag.w],
            },
        ));
        parts
    }

    /// At rest near the bottom, within 0.1 rad of it (Gymnasium starts at rest near its
    /// valley's bottom too).
    fn reset(&mut self, rng: &mut dyn rand::RngCore) {
        self.set_phi(uniform(rng, 0.1));
    }

    /// The position along the track (arc length from the bottom, m), its rate, and
    /// whether the flag has been reached.
    fn observe(&self, obs: &mut [f32]) {
        let (phi, rate) = self.phi();
        obs[0] = RADIUS * phi;
        obs[1] = RADIUS * rate;
        obs[2] = self.flag as u8 as f32;
    }

    fn step(
        &mut self,
        action: &[f32],
        policy: &[f32],
        terms: &mut [f32],
        _metrics: &mut [f32],
    ) -> StepResult {
        for _ in 0..SUBSTEPS {
            // The push stays horizontal as the arm turns.
            self.world
                .set_force(self.car, Vector::new(action[0], 0.0, 0.0));
            self.world.step();
        }
        let (phi, _) = self.phi();
        self.flag |= phi >= PHI_GOAL;
        terms[0] = self.flag as u8 as f32;
        terms[1] = RewardTerm::push_energy_of(policy);
        StepResult {
            terminated: !phi.is_finite(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tasks::step_task_units;

    const FORCE: f32 = MAX_FORCE_RATIO * MASS * GRAVITY;

    /// The trap's depth: the policy's initial noise (pushes drawn N(0, 1) each step, in
    /// policy units, clipped) finds the flag in a few episodes of 100, so a policy that
    /// keeps exploring can find it, and one whose noise shrinks soon will not.
    #[test]
    fn noise_rarely_reaches_the_flag() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_pcg::Pcg64::seed_from_u64(1);
        let reached = (0..100)
            .filter(|_| {
                let (first, _, _) = episode(|_, _, _| {
                    let n: f32 = rng.sample(rand_distr::StandardNormal);
                    n.clamp(-1.0, 1.0) * FORCE
                });
                first.is_some()
            })
            .count();
        assert!(
            (1..=10).contains(&reached),
            "{reached} of 100 noisy episodes reached the flag"
        );
    }

    /// Runs `control` (position, velocity, flag -> force) for a whole episode from rest at
    /// the bottom; returns the first step past the flag, if any, and the sums of the goal
    /// and energy terms.
    fn episode(mut control: impl FnMut(f32, f32, f32) -> f32) -> (Option<usize>, f32, f32) {
        let mut car = MountainCar::new();
        car.set_phi(0.0);
        let (mut obs, mut terms) = ([0.0; 3], [0.0; 2]);
        let (mut first, mut goal, mut energy) = (None, 0.0, 0.0);
        for t in 0..EPISODE_STEPS {
            car.observe(&mut obs);
            let f = control(obs[0], obs[1], obs[2]).clamp(-FORCE, FORCE);
            step_task_units(&mut car, &[f], &mut terms, &mut []);
            goal += terms[0];
            energy += terms[1];
            if terms[0] > 0.0 && first.is_none() {
                first = Some(t);
            }
        }
        (first, goal, energy)
    }

    /// The trap: standing still costs nothing and never reaches the flag; driving
    /// straight at the hill does not either; rocking (pushing along the velocity) reaches
    /// it within seconds.
    #[test]
    fn only_rocking_reaches_the_flag() {
        let (first, goal, energy) = episode(|_, _, _| 0.0);
        assert_eq!((first, goal, energy), (None, 0.0, 0.0), "standing still");
        let (first, _, _) = episode(|_, _, _| FORCE);
        assert_eq!(first, None, "driving straight up reached the flag");
        // Push along the velocity until the flag, then coast.
        let (first, goal, energy) = episode(|_, v, flag| {
            if flag > 0.0 {
                0.0
            } else if v >= 0.0 {
                FORCE
            } else {
                -FORCE
            }
        });
        let t = first.expect("rocking reaches the flag");
        assert!(t < 60, "rocking took {t} steps");
        // The goal pays from the flag to the end, whatever the car does after it, and the
        // energy is the pushes' before it.
        assert_eq!(goal, (EPISODE_STEPS - t) as f32);
        assert!((energy + (t + 1) as f32).abs() < 1e-3, "{energy}");
    }

    /// The car keeps its energy on the frictionless track: released 0.6 rad up the left
    /// slope, it swings to 0.6 rad on the right (within 1 %) and comes back.
    #[test]
    fn a_released_car_keeps_its_energy() {
        let mut car = MountainCar::new();
        car.set_phi(-0.6);
        let (mut terms, mut highest) = ([0.0; 2], f32::MIN);
        for _ in 0..40 {
            step_task_units(&mut car, &[0.0], &mut terms, &mut []);
            highest = highest.max(car.phi().0);
        }
        assert!((highest - 0.6).abs() < 0.006, "swung to {highest} rad");
        assert_eq!(terms[0], 0.0, "0.6 rad is below the flag");
    }
}
