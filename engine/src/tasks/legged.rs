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

use super::world::{empty_world, World};
use super::{Component, RewardTerm, StepResult, Task, TaskInfo, TermKind};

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
    /// Free-floating: six degrees of freedom.
    Free,
    /// Moves in the x-y plane and turns about z only (MuJoCo's half-cheetah).
    Planar,
}

/// A limb's collision and mass shape, in the limb's frame (origin at its joint).
#[derive(Clone, Copy, Debug)]
pub enum Shape {
    /// A capsule from the joint to `end`; a child limb usually attaches at `end`.
    Capsule { end: Vector, radius: f32 },
    /// A capsule to `end` standing on a flat box foot with half extents `foot` centred at
    /// `end`; only the foot touches the scene.
    Leg {
        end: Vector,
        radius: f32,
        foot: Vector,
    },
    /// A box (a foot) with half extents `half` centred at `centre`.
    Box { half: Vector, centre: Vector },
}

/// One revolute joint and the body it moves.
#[derive(Clone, Debug)]
pub struct Limb {
    pub name: String,
    /// Index of the parent limb (which comes earlier in the list), or `None` for the torso.
    pub parent: Option<usize>,
    /// The joint's position in the parent's frame (a limb's origin is its joint, the
    /// torso's is its centre).
    pub anchor: Vector,
    pub axis: Vector,
    /// The joint moves within `[-range, range]` of the built pose.
    pub range: f32,
    pub shape: Shape,
    pub mass: f32,
    /// Motor torque limit (N m); 0 for a passive joint (the pole's hinge).
    pub max_torque: f32,
    /// Whether the limb touches the scene. Thighs do not: fewer contacts, cheaper solves.
    pub contacts: bool,
}

impl Limb {
    pub fn actuated(&self) -> bool {
        self.max_torque > 0.0
    }
}

/// A robot: torso, limbs, and the gains of its joint motors.
#[derive(Clone, Debug)]
pub struct RobotSpec {
    pub torso_half: Vector,
    pub torso_mass: f32,
    pub limbs: Vec<Limb>,
    pub root: Root,
    /// PD gains of the joint motors (N m / rad, N m s / rad).
    pub stiffness: f32,
    pub damping: f32,
    /// The part of each joint's range that the action spans: a target is at most
    /// `action_fraction * range` from the built pose (IsaacLab's action scale, in effect).
    pub action_fraction: f32,
}

impl RobotSpec {
    /// The joint position of every limb relative to the torso centre, in the built pose.
    pub fn joint_offsets(&self) -> Vec<Vector> {
        let mut at: Vec<Vector> = Vec::with_capacity(self.limbs.len());
        for l in &self.limbs {
            let base = l.parent.map_or(Vector::ZERO, |p| at[p]);
            at.push(base + l.anchor);
        }
        at
    }

    /// The lowest points of the limbs that touch the scene, relative to the torso centre in
    /// the built pose (capsule ends or box bottoms, surface included).
    pub fn contact_points(&self) -> Vec<Vector> {
        let joints = self.joint_offsets();
        self.limbs
            .iter()
            .zip(joints)
            .filter(|(l, _)| l.contacts)
            .map(|(l, j)| match l.shape {
                Shape::Capsule { end, radius } => j + end - Vector::new(0.0, radius, 0.0),
                Shape::Leg { end, foot, .. } => j + end - Vector::new(0.0, foot.y, 0.0),
                Shape::Box { half, centre } => j + centre - Vector::new(0.0, half.y, 0.0),
            })
            .collect()
    }

    /// The torso height at which the lowest contact point just clears `surface(x, z)`,
    /// for a torso centred at `(x, z)` in the built pose.
    pub fn standing_height(&self, x: f32, z: f32, surface: impl Fn(f32, f32) -> f32) -> f32 {
        self.contact_points()
            .iter()
            .map(|p| surface(x + p.x, z + p.z) - p.y)
            .fold(f32::MIN, f32::max)
            + 0.005
    }

    pub fn actuated(&self) -> Vec<usize> {
        (0..self.limbs.len())
            .filter(|&i| self.limbs[i].actuated())
            .collect()
    }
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
    spec: RobotSpec,
    /// A joint of the robot's multibody, to look the multibody up by.
    handle: MultibodyJointHandle,
    /// Multibody link id of the torso and of every limb.
    torso_link: usize,
    links: Vec<usize>,
    actuated: Vec<usize>,
}

impl Rig {
    /// Adds the robot to `physics` (which holds the scene) with its torso at `position`
    /// turned by `rotation`, and takes the result as the reset state.
    pub fn new(
        spec: RobotSpec,
        mut physics: PhysicsWorld,
        position: Vector,
        rotation: Rotation,
    ) -> Self {
        let torso = physics
            .insert_body(RigidBodyBuilder::dynamic().pose(Pose::from_parts(position, rotation)));
        let torso_collider =
            ColliderBuilder::cuboid(spec.torso_half.x, spec.torso_half.y, spec.torso_half.z)
                .mass(spec.torso_mass)
                .collision_groups(robot_groups());
        physics.insert_collider(torso_collider, Some(torso));
        let mut root_handle = None;
        if spec.root == Root::Planar {
            let ground = physics.insert_body(RigidBodyBuilder::fixed());
            let planar = GenericJointBuilder::new(
                JointAxesMask::LIN_Z | JointAxesMask::ANG_X | JointAxesMask::ANG_Y,
            )
            .local_anchor1(position)
            .build();
            root_handle = physics.insert_multibody_joint(ground, torso, planar);
        }
        let mut bodies = Vec::with_capacity(spec.limbs.len());
        let mut handles = Vec::with_capacity(spec.limbs.len());
        let offsets = spec.joint_offsets();
        for (l, offset) in spec.limbs.iter().zip(&offsets) {
            let parent = l.parent.map_or(torso, |p| bodies[p]);
            let body = physics.insert_body(
                RigidBodyBuilder::dynamic()
                    .pose(Pose::from_parts(position + rotation * *offset, rotation)),
            );
            let groups = if l.contacts {
                robot_groups()
            } else {
                InteractionGroups::none()
            };
            let collider = match l.shape {
                Shape::Capsule { end, radius } => {
                    ColliderBuilder::capsule_from_endpoints(Vector::ZERO, end, radius)
                        .mass(l.mass)
                        .collision_groups(groups)
                }
                Shape::Box { half, centre } => ColliderBuilder::cuboid(half.x, half.y, half.z)
                    .translation(centre)
                    .mass(l.mass)
                    .collision_groups(groups),
                Shape::Leg { end, radius, foot } => {
                    physics.insert_collider(
                        ColliderBuilder::cuboid(foot.x, foot.y, foot.z)
                            .translation(end)
                            .mass(0.2 * l.mass)
                            .friction(1.0)
                            .collision_groups(groups),
                        Some(body),
                    );
                    ColliderBuilder::capsule_from_endpoints(Vector::ZERO, end, radius)
                        .mass(0.8 * l.mass)
                        .collision_groups(InteractionGroups::none())
                }
            };
            physics.insert_collider(collider.friction(1.0), Some(body));
            let mut joint = RevoluteJointBuilder::new(l.axis)
                .local_anchor1(l.anchor)
                .local_anchor2(Vector::ZERO)
                .limits([-l.range, l.range]);
            if l.actuated() {
                // Force-based: the gains are N m / rad and N m s / rad, as on a real robot.
                joint = joint
                    .motor_model(MotorModel::ForceBased)
                    .motor_position(0.0, spec.stiffness, spec.damping)
                    .motor_max_force(l.max_torque);
            }
            let h = physics
                .insert_multibody_joint(parent, body, joint)
                .expect("a limb on the robot's tree extends its multibody");
            bodies.push(body);
            handles.push(h);
        }
        let handle = root_handle
            .or(handles.first().copied())
            .expect("a robot has limbs");
        let (mb, _) = physics
            .multibody_joints
            .get_mut(handle)
            .expect("the robot's multibody exists");
        mb.damping_mut().fill(0.0);
        let links = handles
            .iter()
            .map(|h| physics.multibody_joints.get(*h).map_or(0, |(_, id)| id))
            .collect();
        let torso_link = root_handle
            .and_then(|h| physics.multibody_joints.get(h).map(|(_, id)| id))
            .unwrap_or(0);
        let actuated = spec.actuated();
        Self {
            world: World::new(physics),
            spec,
            handle,
            torso_link,
            links,
            actuated,
        }
    }

    /// The robot standing upright at x = z = 0 on `surface(x, z)` (its height there).
    pub fn standing_on(
        spec: RobotSpec,
        physics: PhysicsWorld,
        surface: impl Fn(f32, f32) -> f32,
    ) -> Self {
        let height = spec.standing_height(0.0, 0.0, surface);
        Self::new(
            spec,
            physics,
            Vector::new(0.0, height, 0.0),
            Rotation::IDENTITY,
        )
    }

    pub fn spec(&self) -> &RobotSpec {
        &self.spec
    }

    /// Indices of the actuated limbs, in action order.
    pub fn actuated(&self) -> &[usize] {
        &self.actuated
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
        let v = mb.generalized_velocity();
        let a = link.assembly_id();
        let (linvel, angvel) = match self.spec.root {
            Root::Free => (
                Vector::new(v[a], v[a + 1], v[a + 2]),
                Vector::new(v[a + 3], v[a + 4], v[a + 5]),
            ),
            Root::Planar => (
                Vector::new(v[a], v[a + 1], 0.0),
                Vector::new(0.0, 0.0, v[a + 2]),
            ),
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
        joint_state(self.multibody(), self.links[i])
    }

    /// Angle and angular velocity of every limb's joint, in limb order (one multibody
    /// lookup for all).
    pub fn joints(&self, q: &mut [f32], qd: &mut [f32]) {
        let mb = self.multibody();
        for (i, &id) in self.links.iter().enumerate() {
            (q[i], qd[i]) = joint_state(mb, id);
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
        let root_dofs = match self.spec.root {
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
        let (kp, kd) = (self.spec.stiffness, self.spec.damping);
        if let Some((mb, _)) = self.world.physics.multibody_joints.get_mut(self.handle) {
            for (&limb, &t) in self.actuated.iter().zip(targets) {
                if let Some(l) = mb.link_mut(self.links[limb]) {
                    l.joint.data.set_motor_position(JointAxis::AngX, t, kp, kd);
                }
            }
        }
        for _ in 0..SUBSTEPS {
            self.world.step();
        }
    }

    /// The torque the PD motor of actuated joint `j` (action order) applies at `(q, qd)`.
    pub fn motor_torque(&self, j: usize, target: f32, q: f32, qd: f32) -> f32 {
        let limb = &self.spec.limbs[self.actuated[j]];
        (self.spec.stiffness * (target - q) - self.spec.damping * qd)
            .clamp(-limb.max_torque, limb.max_torque)
    }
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
/// physics steps per control step. Four solver iterations (rapier's default): at two, the
/// contacts and motors were soft enough that the quadruped, standing still on the 0.1 m
/// beam, tipped off it.
pub fn robot_world() -> PhysicsWorld {
    let mut w = empty_world(9.81, CONTROL_DT / SUBSTEPS as f32);
    w.integration_parameters.num_solver_iterations = 4;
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
        let spec = rig.spec().clone();
        let act: Vec<&Limb> = rig.actuated().iter().map(|&i| &spec.limbs[i]).collect();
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
                .map(|l| Component {
                    name: format!("{}_target", l.name),
                    low: Some(-spec.action_fraction * l.range),
                    high: Some(spec.action_fraction * l.range),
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
        let n = spec.limbs.len();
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

    fn reset(&mut self, rng: &mut dyn rand::RngCore) {
        let dq: Vec<f32> = self
            .rig
            .spec()
            .limbs
            .iter()
            // A passive joint (the pole) starts nearly still: balancing it is the task.
            .map(|l| super::uniform(rng, if l.actuated() { 0.05 } else { 0.01 } * l.range))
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
            let max = self.rig.spec().limbs[limb].max_torque;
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
        // Seconds each robot must stand: on a ball, balance is a skill, not a pose.
        for (name, seconds) in [
            ("ant_beam", 3.0),
            ("ant_ball_pole", 0.5),
            ("biped_tightrope", 3.0),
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
        let spec = task.rig().spec();
        let ranges: Vec<f32> = spec
            .actuated()
            .iter()
            .map(|&i| spec.limbs[i].range)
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
        for name in ["ant_beam", "biped_tightrope", "ant_dribble", "cheetah_flip"] {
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

    #[test]
    fn tracking_peaks_at_the_target() {
        assert_eq!(tracking(1.0, 1.0), 1.0);
        assert!((tracking(0.0, 6.0) - (-4.0f32).exp()).abs() < 1e-7);
        assert!(tracking(5.0, 6.0) > tracking(4.0, 6.0));
    }
}
