//! Articulated robots for the locomotion tasks, and the task frame they share.
//!
//! A robot is a torso and revolute limbs on one rapier multibody; every actuated joint is
//! driven by rapier's PD motor towards the commanded angle (position control, as the
//! paper's IsaacLab robots are). The action is that angle as an offset from the built
//! pose, which is the standing pose, so the neutral command (0) stands.
//!
//! The five tasks of appendix D.1 differ in their scene, goal and termination
//! ([`Scenario`]); the robot, the observations and the reward terms of table 1 live here.

use rapier3d::prelude::*;

use super::scene::{shape_of, Part};
use super::world::{empty_world, World};
use super::{Component, RewardTerm, StepResult, Task, TaskInfo, TermKind};
use crate::model::Model;

/// Collision group of the robot's parts: they touch the scene, not each other.
const ROBOT: Group = Group::GROUP_1;
/// Collision group of the scene (ground, beam, bar, balls).
const SCENE: Group = Group::GROUP_2;

pub fn robot_groups() -> InteractionGroups {
    InteractionGroups::new(ROBOT, SCENE, InteractionTestMode::And)
}

pub fn scene_groups() -> InteractionGroups {
    InteractionGroups::new(SCENE, Group::ALL, InteractionTestMode::And)
}

/// How the torso is attached to the world.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Root {
    /// Free-floating: six degrees of freedom (`<freejoint>`).
    Free,
    /// Moves in the x-y plane and turns about z only (MuJoCo's half-cheetah: slides along
    /// x and y and a hinge about z, in that order).
    Planar,
}

/// The PD servo of an actuated joint: an MJCF `<position>` actuator.
#[derive(Clone, Copy, Debug)]
pub struct Servo {
    /// N m / rad and N m s / rad (`kp`, `kv`), as on a real robot.
    pub stiffness: f32,
    pub damping: f32,
    /// Torque limit (N m, `forcerange`).
    pub max_torque: f32,
    /// The targets the action spans (`ctrlrange`, radians from the built pose).
    pub targets: [f32; 2],
}

/// One hinge of the robot past its root, and its servo if it has one.
#[derive(Clone, Debug)]
pub struct Limb {
    pub name: String,
    /// The joint moves within `[-range, range]` of the built pose.
    pub range: f32,
    /// `None` for a passive joint (the pole's hinge).
    pub servo: Option<Servo>,
    /// Multibody link id.
    link: usize,
}

/// The torso's pose and velocity, read from the multibody.
#[derive(Clone, Copy, Debug)]
pub struct TorsoState {
    pub position: Vector,
    pub rotation: Rotation,
    /// World frame.
    pub linvel: Vector,
    /// World frame.
    pub angvel: Vector,
}

impl TorsoState {
    /// The torso's up axis in the world.
    pub fn up(&self) -> Vector {
        self.rotation * Vector::Y
    }
    /// A world vector in the torso's frame.
    pub fn to_local(&self, v: Vector) -> Vector {
        self.rotation.inverse() * v
    }
}

/// A robot in its world: the physics, the handles, and the joint readouts.
pub struct Rig {
    pub world: World,
    root: Root,
    /// A joint of the robot's multibody, to look the multibody up by.
    handle: MultibodyJointHandle,
    /// Multibody link id of the torso.
    torso_link: usize,
    limbs: Vec<Limb>,
    actuated: Vec<usize>,
    /// The robot's geoms that touch nothing, to draw.
    visuals: Vec<(RigidBodyHandle, Part)>,
}

impl Rig {
    /// Adds the robot of `model` to `physics` (which holds the scene) with its torso at
    /// `position` turned by `rotation`, and takes the result as the reset state.
    ///
    /// The catalog's files have one shape, checked here (every task's tests build its
    /// robot): a torso, the first body, on a free joint or a planar root; every other
    /// joint a hinge with a range symmetric about the built pose; every actuator a
    /// `<position>` servo with `kp`, `kv`, `forcerange` and `ctrlrange`. A robot's geoms
    /// that can touch anything touch the scene and nothing of the robot.
    pub fn new(
        model: &Model,
        mut physics: PhysicsWorld,
        position: Vector,
        rotation: Rotation,
    ) -> Self {
        let handles = model.insert(&mut physics, Pose::from_parts(position, rotation));
        for c in handles.bodies.iter().flatten().flat_map(|b| &b.colliders) {
            if let Some(c) = physics.colliders.get_mut(c.handle) {
                let g = c.collision_groups();
                let touches = !g.memberships.is_empty() || !g.filter.is_empty();
                c.set_collision_groups(if touches {
                    robot_groups()
                } else {
                    InteractionGroups::none()
                });
                // No hooks run on the catalog's worlds.
                c.set_active_hooks(ActiveHooks::empty());
            }
        }
        let summary = model.summary();
        let torso_name = summary.bodies[0].name.as_deref();
        let link_of = |joint: &str| {
            let (h, _) = model
                .joint_handle(&handles, joint)
                .expect("a catalog robot's hinge is on its multibody");
            let (_, link) = physics
                .multibody_joints
                .get(h)
                .expect("the robot's multibody exists");
            (h, link)
        };
        let mut handle = None;
        let mut limbs = Vec::new();
        for j in summary
            .joints
            .iter()
            .filter(|j| j.body.as_deref() != torso_name)
        {
            let name = j.name.clone().expect("a catalog robot's joints are named");
            let range = j.range.expect("a catalog robot's hinges are limited");
            assert_eq!(
                range[0], -range[1],
                "{name}: a range symmetric about the built pose"
            );
            let (h, link) = link_of(&name);
            handle = Some(h);
            let servo = handles
                .actuators
                .iter()
                .find(|a| a.actuator.joint.as_deref() == Some(name.as_str()))
                .map(|a| {
                    let a = &a.actuator;
                    let ctrl = a.ctrl_range.expect("a catalog servo has a ctrlrange");
                    Servo {
                        stiffness: a.kp.expect("a catalog servo has kp") as f32,
                        damping: a.kv.unwrap_or(0.0) as f32,
                        max_torque: a.force_range.expect("a catalog servo has a forcerange")[1]
                            as f32,
                        targets: [ctrl[0] as f32, ctrl[1] as f32],
                    }
                });
            limbs.push(Limb {
                name,
                range: range[1],
                servo,
                link,
            });
        }
        let handle = handle.expect("a robot has limbs");
        let torso = model
            .body_handle(&handles, 1)
            .expect("a catalog robot's torso is inserted");
        let torso_link = physics
            .multibody_joints
            .rigid_body_link(torso)
            .map(|l| l.id)
            .expect("the torso is a link");
        let (mb, _) = physics
            .multibody_joints
            .get_mut(handle)
            .expect("the robot's multibody exists");
        // The joints' only damping is their servos'.
        mb.damping_mut().fill(0.0);
        for l in &limbs {
            if let (Some(s), Some(link)) = (l.servo, mb.link_mut(l.link)) {
                link.joint
                    .data
                    .set_motor_model(JointAxis::AngX, MotorModel::ForceBased);
                link.joint
                    .data
                    .set_motor_position(JointAxis::AngX, 0.0, s.stiffness, s.damping);
                link.joint
                    .data
                    .set_motor_max_force(JointAxis::AngX, s.max_torque);
            }
        }
        let root = match summary.dof - limbs.len() {
            6 => Root::Free,
            3 => Root::Planar,
            n => panic!("a catalog robot's root has 6 or 3 degrees of freedom, not {n}"),
        };
        let visuals = model
            .robot()
            .bodies
            .iter()
            .zip(&handles.bodies)
            .filter_map(|(b, h)| Some((b, h.as_ref()?.body)))
            .flat_map(|(b, h)| {
                b.visual_meshes.iter().filter_map(move |v| {
                    Some((h, Part::placed(shape_of(&*v.shape)?, &v.local_pose)))
                })
            })
            .collect();
        let actuated = (0..limbs.len())
            .filter(|&i| limbs[i].servo.is_some())
            .collect();
        Self {
            world: World::new(physics),
            root,
            handle,
            torso_link,
            limbs,
            actuated,
            visuals,
        }
    }

    /// The robot upright at x = z = 0, its lowest contact point just above
    /// `surface(x, z)`.
    pub fn standing_on(
        model: &Model,
        physics: PhysicsWorld,
        surface: impl Fn(f32, f32) -> f32,
    ) -> Self {
        let height = standing_height(model, 0.0, 0.0, surface);
        Self::new(
            model,
            physics,
            Vector::new(0.0, height, 0.0),
            Rotation::IDENTITY,
        )
    }

    /// Every hinge past the root, in the file's order.
    pub fn limbs(&self) -> &[Limb] {
        &self.limbs
    }

    /// Indices of the limbs with a servo, in action order.
    pub fn actuated(&self) -> &[usize] {
        &self.actuated
    }

    /// The limb named `name`.
    pub fn limb(&self, name: &str) -> Option<usize> {
        self.limbs.iter().position(|l| l.name == name)
    }

    /// The robot's shapes that are not colliders (they touch nothing).
    pub fn visuals(&self) -> Vec<(RigidBodyHandle, Part)> {
        self.visuals.clone()
    }

    fn multibody(&self) -> &Multibody {
        self.world
            .physics
            .multibody_joints
            .get(self.handle)
            .expect("the robot's multibody exists")
            .0
    }

    pub fn torso(&self) -> TorsoState {
        let mb = self.multibody();
        let link = mb.link(self.torso_link).expect("the torso is a link");
        let pose = link.local_to_world();
        // The root's coordinates come first: a free joint's linear then angular velocity,
        // or the planar root's x and y slides and its hinge about z.
        let v = mb.generalized_velocity();
        let (linvel, angvel) = match self.root {
            Root::Free => (Vector::new(v[0], v[1], v[2]), Vector::new(v[3], v[4], v[5])),
            Root::Planar => (Vector::new(v[0], v[1], 0.0), Vector::new(0.0, 0.0, v[2])),
        };
        TorsoState {
            position: pose.translation,
            rotation: pose.rotation,
            linvel,
            angvel,
        }
    }

    /// Angle and angular velocity of limb `i`'s joint.
    pub fn joint(&self, i: usize) -> (f32, f32) {
        joint_state(self.multibody(), self.limbs[i].link)
    }

    /// Angle and angular velocity of every limb's joint, in limb order (one multibody
    /// lookup for all).
    pub fn joints(&self, q: &mut [f32], qd: &mut [f32]) {
        let mb = self.multibody();
        for (i, l) in self.limbs.iter().enumerate() {
            (q[i], qd[i]) = joint_state(mb, l.link);
        }
    }

    /// Position and velocity of a ball of the scene (world frame).
    pub fn ball(&self, h: RigidBodyHandle) -> (Vector, Vector) {
        self.world
            .physics
            .bodies
            .get(h)
            .map_or((Vector::ZERO, Vector::ZERO), |b| {
                (b.translation(), b.linvel())
            })
    }

    /// Writes [`BALL_OBSERVATIONS`]: the ball's position and velocity in the torso's frame.
    pub fn observe_ball(&self, h: RigidBodyHandle, torso: &TorsoState, out: &mut [f32]) {
        let (p, v) = self.ball(h);
        let p = torso.to_local(p - torso.position);
        let v = torso.to_local(v);
        out[..6].copy_from_slice(&[p.x, p.y, p.z, v.x, v.y, v.z]);
    }

    /// Resets to the built state, at rest, with the joints offset by `dq` (limb order).
    pub fn reset(&mut self, dq: &[f32]) {
        self.world.reset();
        let root_dofs = match self.root {
            Root::Free => 6,
            Root::Planar => 3,
        };
        let mut disp = vec![0.0; root_dofs];
        disp.extend_from_slice(dq);
        let vel = vec![0.0; disp.len()];
        self.world.set_multibody_state(self.handle, &disp, &vel);
    }

    /// Drives the actuated joints towards `targets` (radians from the built pose, action
    /// order) for one control step.
    pub fn step(&mut self, targets: &[f32]) {
        if let Some((mb, _)) = self.world.physics.multibody_joints.get_mut(self.handle) {
            for (&i, &t) in self.actuated.iter().zip(targets) {
                let l = &self.limbs[i];
                if let (Some(s), Some(link)) = (l.servo, mb.link_mut(l.link)) {
                    link.joint
                        .data
                        .set_motor_position(JointAxis::AngX, t, s.stiffness, s.damping);
                }
            }
        }
        for _ in 0..SUBSTEPS {
            self.world.step();
        }
    }

    /// The servo of actuated joint `j` (action order).
    pub fn servo(&self, j: usize) -> Servo {
        self.limbs[self.actuated[j]]
            .servo
            .expect("an actuated limb has a servo")
    }

    /// The torque the servo of actuated joint `j` (action order) applies at `(q, qd)`.
    pub fn motor_torque(&self, j: usize, target: f32, q: f32, qd: f32) -> f32 {
        let s = self.servo(j);
        (s.stiffness * (target - q) - s.damping * qd).clamp(-s.max_torque, s.max_torque)
    }
}

/// The lowest points of the robot's colliders in the built pose, relative to the torso
/// (which the catalog's files put at the origin): a capsule's lower end, less its
/// radius; for any other shape the centre of its bounding box's bottom.
pub fn contact_points(model: &Model) -> Vec<Vector> {
    model
        .robot()
        .bodies
        .iter()
        .flat_map(|b| {
            // A collider not yet inserted holds its pose in its body's frame.
            b.colliders
                .iter()
                .map(|c| (*b.body.position() * *c.position(), c))
        })
        .map(|(at, c)| {
            if let Some(capsule) = c.shape().as_capsule() {
                let (a, b) = (at * capsule.segment.a, at * capsule.segment.b);
                let low = if a.y < b.y { a } else { b };
                low - Vector::new(0.0, capsule.radius, 0.0)
            } else {
                let aabb = c.shape().compute_aabb(&at);
                let centre = aabb.center();
                Vector::new(centre.x, aabb.mins.y, centre.z)
            }
        })
        .collect()
}

/// The torso height at which the robot's lowest contact point just clears
/// `surface(x, z)`, for a torso centred at `(x, z)` in the built pose.
pub fn standing_height(model: &Model, x: f32, z: f32, surface: impl Fn(f32, f32) -> f32) -> f32 {
    contact_points(model)
        .iter()
        .map(|p| surface(x + p.x, z + p.z) - p.y)
        .fold(f32::MIN, f32::max)
        + 0.005
}

/// A one-degree-of-freedom joint's angle and velocity, from the multibody's coordinates.
fn joint_state(mb: &Multibody, link: usize) -> (f32, f32) {
    mb.link(link).map_or((0.0, 0.0), |l| {
        (
            l.joint.coords()[3],
            mb.generalized_velocity()[l.assembly_id()],
        )
    })
}

/// A dynamic ball of the scene, resting on the ground at `(x, 0)`.
pub fn insert_ball(
    w: &mut PhysicsWorld,
    x: f32,
    radius: f32,
    mass: f32,
    friction: f32,
    angular_damping: f32,
) -> RigidBodyHandle {
    let ball = w.insert_body(
        RigidBodyBuilder::dynamic()
            .translation(Vector::new(x, radius, 0.0))
            .angular_damping(angular_damping),
    );
    w.insert_collider(
        ColliderBuilder::ball(radius)
            .mass(mass)
            .friction(friction)
            .collision_groups(scene_groups()),
        Some(ball),
    );
    ball
}

/// The names of what [`Rig::observe_ball`] writes.
pub const BALL_OBSERVATIONS: [&str; 6] = [
    "ball_x", "ball_y", "ball_z", "ball_vx", "ball_vy", "ball_vz",
];

/// A world for a robot, with flat ground (top at y = 0): 9.81 gravity, [`SUBSTEPS`]
/// physics steps per control step, `solver_iterations` per step (each scene takes the
/// fewest at which its robot stands under the neutral command; rapier rebuilds the
/// multibody's mass matrix in every one, so the step's cost grows with them: 1, 2 and 4
/// gave 24k, 16k and 10k control steps/s on the cheetah, 10k, 6.3k and 3.8k on the
/// quadruped, AMD EPYC family 26, one thread).
pub fn robot_world(solver_iterations: usize) -> PhysicsWorld {
    let mut w = empty_world(9.81, CONTROL_DT / SUBSTEPS as f32);
    w.integration_parameters.num_solver_iterations = solver_iterations;
    // Friction in the biased pass too: without it the feet crept on the beam and the bar
    // under the neutral command, and the quadruped and the biped tipped off after 3.6-9 s
    // and 4.3-5 s (seeds 1-3, four iterations); with it the quadruped stands 20 s and
    // more, for 2-6 % of the step time. (Rapier's default leaves friction out of that pass
    // for tall stacks of boxes.)
    w.integration_parameters.friction_in_bias_pass = true;
    let ground = w.insert_body(RigidBodyBuilder::fixed().translation(Vector::new(0.0, -0.5, 0.0)));
    w.insert_collider(
        ColliderBuilder::cuboid(100.0, 0.5, 100.0)
            .friction(1.0)
            .collision_groups(scene_groups()),
        Some(ground),
    );
    w
}

/// The reward terms of table 1, in its column order. The goal term is each task's own.
pub const TERMS: [(&str, TermKind, &str); 12] = [
    ("goal", TermKind::Goal, ""),
    (
        "alive",
        TermKind::Auxiliary,
        "1 for every step the episode goes on",
    ),
    (
        "orientation",
        TermKind::Auxiliary,
        "(1 + up_y) / 2: the torso's up axis against the world's",
    ),
    (
        "object_distance",
        TermKind::Auxiliary,
        "exp(-d^2 / 0.25), d the horizontal robot-ball distance (m)",
    ),
    (
        "action_l2",
        TermKind::Auxiliary,
        "-sum a_i^2, actions in policy units [-1, 1]",
    ),
    (
        "energy",
        TermKind::Auxiliary,
        "-sum |tau_i / tau_max,i * qdot_i|: motor power with torque in units of its limit",
    ),
    (
        "joint_limits",
        TermKind::Auxiliary,
        "-sum max(0, |q_i| - 0.9 range_i): radians past 90 % of each joint's range",
    ),
    (
        "lateral_velocity",
        TermKind::Auxiliary,
        "-v_perp^2: torso velocity across the commanded direction (m/s)",
    ),
    (
        "object_lateral_velocity",
        TermKind::Auxiliary,
        "-v_perp^2: ball velocity across the commanded direction (m/s)",
    ),
    ("torque", TermKind::Auxiliary, "-sum tau_i^2 (N m)"),
    (
        "joint_acceleration",
        TermKind::Auxiliary,
        "-sum qddot_i^2 (rad/s^2)",
    ),
    (
        "action_rate",
        TermKind::Auxiliary,
        "-sum (a_i - a_i,prev)^2, policy units",
    ),
];

/// One row of table 1: each term's weight in [`TERMS`] order; a term of weight 0 is left
/// out of the task.
pub type Weights = [f32; 12];

/// The velocity-tracking kernel of the goal terms: 1 at `target`, `exp(-4)` at rest.
/// IsaacLab's `exp(-err^2 / 0.25)` for a 1 m/s target, scaled with the target so that a
/// robot at rest still sees a gradient whatever the target's units.
pub fn tracking(value: f32, target: f32) -> f32 {
    let e = (value - target) / (0.5 * target);
    (-e * e).exp()
}

/// What a scenario reports after a control step.
pub struct Outcome {
    /// The goal term's value, in [0, 1].
    pub goal: f32,
    /// The commanded horizontal direction of motion (unit, world frame).
    pub direction: Vector,
    /// Horizontal robot-ball distance (m); 0 without a ball.
    pub object_distance: f32,
    /// Ball velocity across `direction` (m/s); 0 without a ball.
    pub object_lateral_velocity: f32,
    pub terminated: bool,
}

/// What makes one locomotion task: its robot, scene, goal and termination.
pub trait Scenario: Send + 'static {
    fn name(&self) -> &'static str;
    fn description(&self) -> &'static str;
    /// The goal term's description.
    fn goal_description(&self) -> &'static str;
    /// Table 1's row for the paper task this one stands for.
    fn weights(&self) -> Weights;
    fn default_episode_length(&self) -> usize {
        400
    }
    /// Observation components after the robot's own.
    fn extra_observations(&self) -> Vec<&'static str> {
        Vec::new()
    }
    /// Builds the scene and the robot.
    fn build(&mut self) -> Rig;
    /// Starts an episode: the rig is already reset; place objects, draw commands.
    fn reset(&mut self, _rig: &mut Rig, _rng: &mut dyn rand::RngCore) {}
    /// Called once per control step, before the physics steps.
    fn before_step(&mut self) {}
    fn observe_extra(&self, _rig: &Rig, _torso: &TorsoState, _out: &mut [f32]) {}
    fn outcome(&mut self, rig: &Rig, torso: &TorsoState) -> Outcome;
}

/// Seconds per control step (IsaacLab's 50 Hz locomotion rate) and physics steps per
/// control step: 10 ms physics steps hold the contacts on the beam and the bar (tested),
/// at half the cost of 5 ms ones.
pub const CONTROL_DT: f32 = 0.02;
pub const SUBSTEPS: usize = 2;

/// A [`Scenario`] as a [`Task`]: robot observations, the PD action, table 1's terms.
pub struct Legged<S: Scenario> {
    info: TaskInfo,
    scenario: S,
    rig: Rig,
    /// Index into [`TERMS`] of each of the task's terms.
    terms: Vec<usize>,
    n_act: usize,
    q: Vec<f32>,
    qd: Vec<f32>,
    prev_qd: Vec<f32>,
    prev_action: Vec<f32>,
    /// Each actuated joint's range.
    ranges: Vec<f32>,
}

impl<S: Scenario> Legged<S> {
    pub fn new(mut scenario: S) -> Self {
        let rig = scenario.build();
        let act: Vec<&Limb> = rig.actuated().iter().map(|&i| &rig.limbs()[i]).collect();
        let unbounded = |name: String| Component {
            name,
            low: None,
            high: None,
        };
        let mut observations: Vec<Component> = ["torso_height"]
            .into_iter()
            .chain(["gravity_x", "gravity_y", "gravity_z"])
            .chain(["linvel_x", "linvel_y", "linvel_z"])
            .chain(["angvel_x", "angvel_y", "angvel_z"])
            .map(|n| unbounded(n.into()))
            .collect();
        for what in ["q", "qd", "prev_action"] {
            observations.extend(act.iter().map(|l| unbounded(format!("{what}_{}", l.name))));
        }
        observations.extend(
            scenario
                .extra_observations()
                .into_iter()
                .map(|n| unbounded(n.into())),
        );
        let weights = scenario.weights();
        let terms: Vec<usize> = (0..TERMS.len()).filter(|&i| weights[i] != 0.0).collect();
        let reward_terms = terms
            .iter()
            .map(|&i| {
                let (name, kind, description) = TERMS[i];
                RewardTerm {
                    name: name.into(),
                    kind,
                    weight: weights[i],
                    max_per_step: (kind == TermKind::Goal).then_some(1.0),
                    description: if kind == TermKind::Goal {
                        scenario.goal_description().into()
                    } else {
                        description.into()
                    },
                }
            })
            .collect();
        let info = TaskInfo {
            name: scenario.name().into(),
            description: scenario.description().into(),
            observations,
            actions: act
                .iter()
                .filter_map(|l| {
                    let [low, high] = l.servo?.targets;
                    Some(Component {
                        name: format!("{}_target", l.name),
                        low: Some(low),
                        high: Some(high),
                    })
                })
                .collect(),
            reward_terms,
            episode_metrics: vec![],
            default_episode_length: scenario.default_episode_length(),
            control_dt: CONTROL_DT,
            physics_substeps: SUBSTEPS,
            reward_scale: CONTROL_DT,
            memory_per_env_bytes: 256 << 10,
        };
        let n = rig.limbs().len();
        let n_act = act.len();
        let ranges = act.iter().map(|l| l.range).collect();
        Self {
            info,
            scenario,
            rig,
            terms,
            n_act,
            q: vec![0.0; n],
            qd: vec![0.0; n],
            prev_qd: vec![0.0; n],
            prev_action: vec![0.0; n_act],
            ranges,
        }
    }

    pub fn rig(&self) -> &Rig {
        &self.rig
    }
}

impl<S: Scenario> Task for Legged<S> {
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
        let dq: Vec<f32> = self
            .rig
            .limbs()
            .iter()
            // A passive joint (the pole) starts nearly still: balancing it is the task.
            .map(|l| {
                let spread = if l.servo.is_some() { 0.05 } else { 0.01 };
                super::uniform(rng, spread * l.range)
            })
            .collect();
        self.rig.reset(&dq);
        self.scenario.reset(&mut self.rig, rng);
        self.rig.joints(&mut self.q, &mut self.qd);
        self.prev_qd.copy_from_slice(&self.qd);
        self.prev_action.fill(0.0);
    }

    fn observe(&self, obs: &mut [f32]) {
        let t = self.rig.torso();
        let g = t.to_local(-Vector::Y);
        let v = t.to_local(t.linvel);
        let w = t.to_local(t.angvel);
        obs[..10].copy_from_slice(&[t.position.y, g.x, g.y, g.z, v.x, v.y, v.z, w.x, w.y, w.z]);
        let mut k = 10;
        for &i in self.rig.actuated() {
            obs[k] = self.q[i];
            obs[k + self.n_act] = self.qd[i];
            k += 1;
        }
        k += self.n_act;
        obs[k..k + self.n_act].copy_from_slice(&self.prev_action);
        self.scenario
            .observe_extra(&self.rig, &t, &mut obs[k + self.n_act..]);
    }

    fn step(
        &mut self,
        action: &[f32],
        policy: &[f32],
        terms: &mut [f32],
        _metrics: &mut [f32],
    ) -> StepResult {
        self.scenario.before_step();
        self.rig.step(action);
        self.prev_qd.copy_from_slice(&self.qd);
        self.rig.joints(&mut self.q, &mut self.qd);
        let torso = self.rig.torso();
        let out = self.scenario.outcome(&self.rig, &torso);

        let (mut action_l2, mut action_rate, mut energy, mut limits) = (0.0, 0.0, 0.0, 0.0);
        let (mut torque, mut accel) = (0.0, 0.0);
        for (j, &limb) in self.rig.actuated().iter().enumerate() {
            // IsaacLab's action_l2 and action_rate_l2, and its last_action observation,
            // are on the raw policy output.
            let a = policy[j];
            action_l2 += a * a;
            action_rate += (a - self.prev_action[j]).powi(2);
            self.prev_action[j] = a;
            let (q, qd) = (self.q[limb], self.qd[limb]);
            let tau = self.rig.motor_torque(j, action[j], q, qd);
            let max = self.rig.servo(j).max_torque;
            energy += (tau / max * qd).abs();
            torque += tau * tau;
            limits += (q.abs() - 0.9 * self.ranges[j]).max(0.0);
            accel += ((qd - self.prev_qd[limb]) / CONTROL_DT).powi(2);
        }
        let v = Vector::new(torso.linvel.x, 0.0, torso.linvel.z);
        let lateral = v - out.direction * v.dot(out.direction);
        let values: [f32; 12] = [
            out.goal,
            1.0,
            0.5 * (1.0 + torso.up().y),
            (-out.object_distance.powi(2) / 0.25).exp(),
            -action_l2,
            -energy,
            -limits,
            -lateral.length_squared(),
            -out.object_lateral_velocity.powi(2),
            -torque,
            -accel,
            -action_rate,
        ];
        for (t, &i) in terms.iter_mut().zip(&self.terms) {
            *t = values[i];
        }
        StepResult {
            terminated: out.terminated || !torso.position.is_finite(),
        }
    }
}

#[cfg(test)]
mod tests {
    use rand::Rng;

    use super::super::ant_ball_pole::AntBallPole;
    use super::super::ant_beam::AntBeam;
    use super::super::ant_dribble::AntDribble;
    use super::super::biped_tightrope::BipedTightrope;
    use super::super::cheetah_flip::CheetahFlip;
    use super::super::{make, standing_still_auxiliary, RewardModel, TaskInfo, TaskParams};
    use super::*;

    const LEGGED: [&str; 5] = [
        "ant_beam",
        "ant_ball_pole",
        "biped_tightrope",
        "ant_dribble",
        "cheetah_flip",
    ];

    fn height(obs: &[f32]) -> f32 {
        obs[0]
    }

    /// Gravity's component along the torso's up axis is -1 upright.
    fn uprightness(obs: &[f32]) -> f32 {
        -obs[2]
    }

    fn buffers(info: &TaskInfo) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
        (
            vec![0.0; info.obs_dim()],
            vec![0.0; info.reward_terms.len()],
            vec![0.0; info.action_dim()],
        )
    }

    /// The action penalties see the raw policy output: pushing past a bound changes
    /// nothing in the simulation but costs more, and the next step's rate term and the
    /// observed last action start from that raw output.
    #[test]
    fn action_penalties_charge_the_raw_policy_output() {
        let terms_of = |policy: f32| {
            let mut task = make("ant_beam").unwrap();
            let info = task.info().clone();
            let (mut obs, mut terms, _) = buffers(&info);
            task.reset(&mut rand_pcg::Pcg64::new(3, 1));
            let n = info.action_dim();
            let action: Vec<f32> = info
                .all_action_bounds()
                .into_iter()
                .map(|b| crate::tasks::to_task_units(policy, b))
                .collect();
            task.step(&action, &vec![policy; n], &mut terms, &mut []);
            task.observe(&mut obs);
            let find = |name: &str| info.reward_terms.iter().position(|t| t.name == name);
            let l2 = terms[find("action_l2").unwrap()];
            let rate = terms[find("action_rate").unwrap()];
            (l2, rate, obs, n)
        };
        let (l2_at_bound, rate_at_bound, obs_at_bound, n) = terms_of(1.0);
        let (l2_past, rate_past, obs_past, _) = terms_of(3.0);
        assert_eq!(l2_at_bound, -(n as f32));
        assert_eq!(l2_past, -9.0 * n as f32);
        assert_eq!((rate_at_bound, rate_past), (-(n as f32), -9.0 * n as f32));
        // Same clipped action, same physics: the observations differ only in the
        // last-action entries.
        let differing = obs_at_bound
            .iter()
            .zip(&obs_past)
            .filter(|(a, b)| a != b)
            .count();
        assert_eq!(differing, n);
    }

    #[test]
    fn the_neutral_command_stands() {
        // Seconds each robot must stand: on a ball, balance is a skill, not a pose; on the
        // bar, the biped tipped over after 2.2-3.7 s in 5 of 8 starts (seeds 1-8), so
        // there too staying on takes balance.
        for (name, seconds) in [
            ("ant_beam", 3.0),
            ("ant_ball_pole", 0.5),
            ("biped_tightrope", 1.5),
            ("ant_dribble", 3.0),
            ("cheetah_flip", 3.0),
        ] {
            let mut task = make(name).unwrap();
            let info = task.info().clone();
            let (mut obs, mut terms, action) = buffers(&info);
            let mut rng = rand_pcg::Pcg64::new(7, 1);
            task.reset(&mut rng);
            task.observe(&mut obs);
            let start = height(&obs);
            for step in 0..(seconds / CONTROL_DT) as usize {
                let r = crate::tasks::step_task_units(&mut *task, &action, &mut terms, &mut []);
                task.observe(&mut obs);
                assert!(!r.terminated, "{name}: fell at step {step}");
                assert!(uprightness(&obs) > 0.9, "{name}: tilted at step {step}");
                assert!(
                    (height(&obs) - start).abs() < 0.08,
                    "{name}: torso height {} from {start} at step {step}",
                    height(&obs)
                );
            }
        }
    }

    /// 400 steps of uniform random actions on the real task, past any termination.
    fn physics_stays_sound<S: Scenario>(scenario: S) {
        let mut task = Legged::new(scenario);
        let info = task.info().clone();
        let name = info.name.as_str();
        let rig = task.rig();
        let ranges: Vec<f32> = rig
            .actuated()
            .iter()
            .map(|&i| rig.limbs()[i].range)
            .collect();
        let (mut obs, mut terms, mut action) = buffers(&info);
        let mut rng = rand_pcg::Pcg64::new(3, 4);
        task.reset(&mut rng);
        for step in 0..400 {
            for (i, a) in action.iter_mut().enumerate() {
                let (lo, hi) = info.action_bounds(i);
                *a = rng.random_range(lo..=hi);
            }
            // Past a termination on purpose: the physics must stay sound anyway.
            crate::tasks::step_task_units(&mut task, &action, &mut terms, &mut []);
            task.observe(&mut obs);
            assert!(obs.iter().all(|v| v.is_finite()), "{name}: step {step}");
            assert!(terms.iter().all(|v| v.is_finite()), "{name}: step {step}");
            let speed = obs[4..7].iter().map(|v| v * v).sum::<f32>().sqrt();
            assert!(speed < 20.0, "{name}: torso at {speed} m/s, step {step}");
            for (j, (q, range)) in obs[10..].iter().zip(&ranges).enumerate() {
                assert!(
                    q.abs() < range + 0.1,
                    "{name}: joint {j} at {q} past its limit {range}, step {step}"
                );
            }
            let goal = terms[0];
            assert!((0.0..=1.0).contains(&goal), "{name}: goal term {goal}");
        }
    }

    #[test]
    fn random_actions_keep_the_physics_sound() {
        physics_stays_sound(AntBeam);
        physics_stays_sound(AntBallPole::default());
        physics_stays_sound(BipedTightrope);
        physics_stays_sound(AntDribble::default());
        physics_stays_sound(CheetahFlip);
    }

    #[test]
    fn a_rollout_is_reproducible() {
        for name in LEGGED {
            let run = || {
                let mut task = make(name).unwrap();
                let info = task.info().clone();
                let (mut obs, mut terms, mut action) = buffers(&info);
                let mut rng = rand_pcg::Pcg64::new(11, 12);
                task.reset(&mut rng);
                let mut trace = Vec::new();
                for _ in 0..150 {
                    for (i, a) in action.iter_mut().enumerate() {
                        let (lo, hi) = info.action_bounds(i);
                        *a = rng.random_range(lo..=hi);
                    }
                    crate::tasks::step_task_units(&mut *task, &action, &mut terms, &mut []);
                    task.observe(&mut obs);
                    trace.extend(obs.iter().chain(&terms).map(|v| v.to_bits()));
                }
                trace
            };
            assert_eq!(run(), run(), "{name}");
        }
    }

    #[test]
    fn falling_off_the_beam_and_the_bar_ends_the_episode() {
        for name in ["ant_beam", "biped_tightrope"] {
            let mut task = make(name).unwrap();
            let info = task.info().clone();
            let (_, mut terms, mut action) = buffers(&info);
            task.reset(&mut rand_pcg::Pcg64::new(1, 1));
            // Every joint at one end of its range: the robot folds over sideways or falls.
            for (i, a) in action.iter_mut().enumerate() {
                *a = info.action_bounds(i).1;
            }
            let ended = (0..250).any(|_| {
                crate::tasks::step_task_units(&mut *task, &action, &mut terms, &mut []).terminated
            });
            assert!(ended, "{name}");
        }
    }

    #[test]
    fn standing_still_earns_the_auxiliary_terms_but_not_the_goal() {
        // The trap every task is built around, in its bookkeeping: a full episode of the
        // neutral command keeps nearly all of alive and orientation, and almost no goal.
        // Not the biped, which the neutral command does not keep on its bar for a full
        // episode (see `the_neutral_command_stands`), nor the robot on the ball.
        for name in ["ant_beam", "ant_dribble", "cheetah_flip"] {
            let mut task = make(name).unwrap();
            let info = task.info().clone();
            let model = RewardModel::new(&info, &TaskParams::default());
            let (_, mut terms, action) = buffers(&info);
            task.reset(&mut rand_pcg::Pcg64::new(5, 6));
            let (mut total, mut goal) = (0.0, 0.0);
            for step in 0..model.episode_length {
                assert!(
                    !crate::tasks::step_task_units(&mut *task, &action, &mut terms, &mut [])
                        .terminated,
                    "{name}: {step}"
                );
                let (r, g) = model.reward(&terms);
                total += r;
                goal += g;
            }
            let g = model.goal_achievement(goal);
            let standing = standing_still_auxiliary(&info, &model);
            assert!((0.0..0.05).contains(&g), "{name}: goal achievement {g}");
            assert!(
                total - goal > 0.9 * standing,
                "{name}: {} of {standing}",
                total - goal
            );
        }
    }

    /// Rapier puts a body to sleep once it has been still for half a second, and setting a
    /// servo's target does not wake it: robots built with rapier's default fell asleep
    /// under the neutral command after 0.56-0.96 s (steps 28-48) and then ignored every action
    /// for the rest of the episode. MJCF bodies do not sleep unless a file says so.
    #[test]
    fn a_robot_still_for_seconds_still_follows_its_commands() {
        for name in LEGGED {
            let mut task = make(name).unwrap();
            let info = task.info().clone();
            let (mut obs, mut terms, mut action) = buffers(&info);
            task.reset(&mut rand_pcg::Pcg64::new(7, 1));
            for _ in 0..75 {
                crate::tasks::step_task_units(&mut *task, &action, &mut terms, &mut []);
            }
            task.observe(&mut obs);
            let still = obs[10];
            for (i, a) in action.iter_mut().enumerate() {
                *a = info.action_bounds(i).1;
            }
            for _ in 0..10 {
                crate::tasks::step_task_units(&mut *task, &action, &mut terms, &mut []);
            }
            task.observe(&mut obs);
            let (_, high) = info.action_bounds(0);
            assert!(
                obs[10] - still > 0.5 * (high - still),
                "{name}: joint 0 went from {still} to {} towards {high}",
                obs[10]
            );
        }
    }

    #[test]
    fn tracking_peaks_at_the_target() {
        assert_eq!(tracking(1.0, 1.0), 1.0);
        assert!((tracking(0.0, 6.0) - (-4.0f32).exp()).abs() < 1e-7);
        assert!(tracking(5.0, 6.0) > tracking(4.0, 6.0));
    }
}
