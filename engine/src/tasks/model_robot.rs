//! A model's robot in one environment copy: its world, the handles a template reads and
//! drives, and the names and slots of its coordinates. What every template over a model
//! (`forward`, `velocity_tracking`) shares.

use rand_distr::{Distribution, StandardNormal};
use rapier3d::prelude::*;
use rapier3d_mjcf::{MjcfContactHooks, MjcfRobotHandles};

use super::uniform;
use super::world::World;
use crate::model::state::link_pose;
use crate::model::{Instance, Model, StateLayout};

/// The model's coordinates by name, and which of them belong to the root body (the one
/// the robot's base is: the first body of the model).
pub struct Coordinates {
    pub qpos_names: Vec<String>,
    pub qvel_names: Vec<String>,
    /// `qpos` indices of the root's world x and y: a free root's first two, and a root
    /// slide along a horizontal axis (planar walkers).
    pub root_xy: Vec<usize>,
    /// Every `qpos` and `qvel` index of a joint on the root body.
    pub root_qpos: Vec<usize>,
    pub root_qvel: Vec<usize>,
    /// Each joint's first `qpos` and `qvel` index, in the summary's joint order.
    pub joint_slots: Vec<(usize, usize)>,
}

impl Coordinates {
    pub fn new(model: &Model) -> Self {
        let s = model.summary();
        let root = s.bodies.first().and_then(|b| b.name.clone());
        let mut c = Self {
            qpos_names: Vec::new(),
            qvel_names: Vec::new(),
            root_xy: Vec::new(),
            root_qpos: Vec::new(),
            root_qvel: Vec::new(),
            joint_slots: Vec::new(),
        };
        for (k, j) in s.joints.iter().enumerate() {
            let name = j.name.clone().unwrap_or_else(|| format!("joint{k}"));
            let on_root = j.body == root;
            let (q0, v0) = (c.qpos_names.len(), c.qvel_names.len());
            c.joint_slots.push((q0, v0));
            match j.kind.as_str() {
                "free" => {
                    if on_root {
                        c.root_xy.extend([q0, q0 + 1]);
                    }
                    for n in ["x", "y", "z", "qw", "qx", "qy", "qz"] {
                        c.qpos_names.push(format!("{name}_{n}"));
                    }
                    for n in ["vx", "vy", "vz", "wx", "wy", "wz"] {
                        c.qvel_names.push(format!("{name}_{n}"));
                    }
                }
                "ball" => {
                    for n in ["qw", "qx", "qy", "qz"] {
                        c.qpos_names.push(format!("{name}_{n}"));
                    }
                    for n in ["wx", "wy", "wz"] {
                        c.qvel_names.push(format!("{name}_{n}"));
                    }
                }
                kind => {
                    let horizontal = j.axis[2].abs() < 0.01;
                    if on_root && kind == "slide" && horizontal {
                        c.root_xy.push(q0);
                    }
                    c.qpos_names.push(name.clone());
                    c.qvel_names.push(format!("{name}_vel"));
                }
            }
            if on_root {
                c.root_qpos.extend(q0..c.qpos_names.len());
                c.root_qvel.extend(v0..c.qvel_names.len());
            }
        }
        c
    }

    /// The `qpos` and `qvel` index of the hinge or slide joint named `joint`.
    pub fn scalar_joint(&self, model: &Model, joint: &str) -> Option<(usize, usize)> {
        let s = model.summary();
        let k = s
            .joints
            .iter()
            .position(|j| j.name.as_deref() == Some(joint))?;
        matches!(s.joints[k].kind.as_str(), "hinge" | "slide").then_some(self.joint_slots[k])
    }
}

/// Zeroes what is not finite in `obs`: a model that blew up must not feed NaN to the
/// network (its template's `step` ends the episode).
pub fn zero_non_finite(obs: &mut [f32]) {
    for o in obs.iter_mut() {
        if !o.is_finite() {
            *o = 0.0;
        }
    }
}

/// The problem with naming `name` as a template's torso, if any.
pub fn unknown_body(model: &Model, name: Option<&str>) -> Option<String> {
    let name = name?;
    let known = model
        .summary()
        .bodies
        .iter()
        .any(|b| b.name.as_deref() == Some(name));
    (!known).then(|| format!("the model has no body named {name:?}"))
}

/// One environment copy of a model's robot.
pub struct ModelRobot {
    pub world: World,
    hooks: Option<MjcfContactHooks>,
    pub handles: MjcfRobotHandles<Option<MultibodyJointHandle>>,
    pub layout: StateLayout,
    torso: RigidBodyHandle,
    /// The rigid body of each of the model's bodies, in the summary's order.
    bodies: Vec<RigidBodyHandle>,
    /// A link of the robot's multibody, for the reset's noise.
    multibody: Option<MultibodyJointHandle>,
}

impl ModelRobot {
    /// A fresh copy of `model`; `torso` names the body whose motion the template
    /// rewards (the model's first body when absent or unknown).
    pub fn new(model: &Model, torso: Option<&str>) -> Self {
        let Instance {
            physics,
            hooks,
            handles,
            layout,
        } = model.instantiate();
        let s = model.summary();
        let torso_index = torso
            .and_then(|name| {
                s.bodies
                    .iter()
                    .position(|b| b.name.as_deref() == Some(name))
            })
            .unwrap_or(0);
        // MJCF body i (world = 0) is the last rapier body made for it: the loader puts
        // intermediate bodies for a body's extra joints before it.
        let body_of = |k: usize| {
            model
                .rapier_body_of(k + 1)
                .and_then(|i| handles.bodies.get(i).cloned().flatten())
                .map(|b| b.body)
                .unwrap_or_else(RigidBodyHandle::invalid)
        };
        let torso = body_of(torso_index);
        let bodies = (0..s.bodies.len()).map(body_of).collect();
        let multibody = handles.joints.iter().find_map(|j| j.joint);
        Self {
            world: World::new(physics),
            hooks,
            handles,
            layout,
            torso,
            bodies,
            multibody,
        }
    }

    pub fn torso_pose(&self) -> Pose {
        link_pose(&self.world.physics, self.torso)
    }

    /// The torso's linear and angular velocity in the world frame.
    pub fn torso_velocity(&self) -> (Vector, Vector) {
        self.world
            .physics
            .bodies
            .get(self.torso)
            .map_or((Vector::ZERO, Vector::ZERO), |b| (b.linvel(), b.angvel()))
    }

    /// Whether any collider of the torso touches anything.
    pub fn torso_touches(&self) -> bool {
        let w = &self.world.physics;
        w.bodies.get(self.torso).is_some_and(|b| {
            b.colliders().iter().any(|&c| {
                w.narrow_phase
                    .contact_pairs_with(c)
                    .any(|p| p.has_any_active_contact())
            })
        })
    }

    /// Each of the model's bodies' external contact wrench over the last physics step, as
    /// MuJoCo's `cfrc_ext` has it: torque then force, 6 per body in the summary's order,
    /// in the world frame, the torque about the robot's centre of mass (MuJoCo's is about
    /// the centre of mass of the body's kinematic tree: the same for a model of one tree).
    /// A contact's force is its normal and friction impulses over the step's time; both
    /// bodies of a contact between two of the model's bodies get it, in opposite signs.
    pub fn contact_wrenches(&self, out: &mut [f32]) {
        out.fill(0.0);
        let w = &self.world.physics;
        let (mut mass, mut moment) = (0.0, Vector::ZERO);
        for (_, b) in w.bodies.iter().filter(|(_, b)| b.is_dynamic()) {
            mass += b.mass();
            moment += b.center_of_mass() * b.mass();
        }
        let com = if mass > 0.0 { moment / mass } else { moment };
        let inv_dt = 1.0 / w.integration_parameters.dt;
        let slot = |c: ColliderHandle| {
            let body = w.colliders.get(c)?.parent()?;
            self.bodies.iter().position(|&b| b == body)
        };
        for pair in w.narrow_phase.contact_pairs() {
            let slots = [slot(pair.collider1), slot(pair.collider2)];
            if slots == [None, None] {
                continue;
            }
            for m in pair.solver_manifolds() {
                for contact in &m.data.solver_contacts {
                    let Some(point) = m.points.get(contact.contact_indices()[0] as usize) else {
                        continue;
                    };
                    let (p1, p2) = m.data.solver_contact_world_points(contact, &w.bodies);
                    let arm = (p1 + p2) * 0.5 - com;
                    // The impulses on the first collider's body: the normal one pushes it
                    // away from the second (the manifold's normal points from the first to
                    // the second); the friction one is stored in the world frame, as the
                    // step's one solver iteration applied it.
                    let force = (point.data.warmstart_tangent_world
                        - m.data.normal * point.data.impulse)
                        * inv_dt;
                    for (slot, f) in slots.into_iter().zip([force, -force]) {
                        if let Some(k) = slot {
                            let t = arm.cross(f);
                            for (o, v) in out[6 * k..6 * k + 6]
                                .iter_mut()
                                .zip([t.x, t.y, t.z, f.x, f.y, f.z])
                            {
                                *o += v;
                            }
                        }
                    }
                }
            }
        }
    }

    /// Back to the built pose, plus uniform noise of `noise` on every generalized
    /// coordinate and `noise` times a standard normal on every velocity (a free root's
    /// orientation is perturbed by a rotation vector, not by adding to its quaternion).
    pub fn reset(&mut self, rng: &mut dyn rand::RngCore, noise: f32) {
        self.world.reset();
        if let Some(link) = self.multibody {
            let n = self
                .world
                .physics
                .multibody_joints
                .get(link)
                .map_or(0, |(mb, _)| mb.ndofs());
            let disp: Vec<f32> = (0..n).map(|_| uniform(rng, noise)).collect();
            let vel: Vec<f32> = (0..n)
                .map(|_| {
                    let z: f32 = StandardNormal.sample(rng);
                    noise * z
                })
                .collect();
            self.world.set_multibody_state(link, &disp, &vel);
        }
    }

    /// Sets every actuator's control (in the model's control units) for the next steps.
    pub fn drive(&mut self, ctrl: &[f32]) {
        let w = &mut self.world.physics;
        self.handles
            .apply_controls_multibody(&mut w.bodies, &mut w.multibody_joints, ctrl);
    }

    /// `n` physics steps, with the model's contact exclusions.
    pub fn step(&mut self, n: usize) {
        for _ in 0..n {
            crate::model::step(&mut self.world.physics, self.hooks.as_ref());
        }
    }

    pub fn qpos(&self, out: &mut [f32]) {
        self.layout.qpos(&self.world.physics, out);
    }

    pub fn qvel(&self, out: &mut [f32]) {
        self.layout.qvel(&self.world.physics, out);
    }
}
