//! A model's robot in one environment copy: its world, the handles a template reads and
//! drives, and the names and slots of its coordinates. What every template over a model
//! (`forward`, `velocity_tracking`) shares.

use rand_distr::{Distribution, StandardNormal};
use rapier3d::prelude::*;
use rapier3d_mjcf::{MjcfContactHooks, MjcfRobotHandles};

use super::uniform;
use super::world::World;
use crate::model::state::link_pose;
use crate::model::tendon::ForceLaw;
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
    /// The actuators stepped here, where a model has a tendon's or a filtered one.
    drives: Option<Drives>,
}

/// The actuators stepped with the physics rather than set once per control step on the
/// loader's motors: a tendon's (its force on every joint it spans) and one with
/// activation dynamics (its activation moves each physics step). The force laws and why:
/// `crate::model::tendon`.
struct Drives {
    laws: Vec<ForceLaw>,
    /// Per actuator that pulls along a tendon, each of the tendon's terms: its `qpos` and
    /// `qvel` index, its slot in `joints`, its coef (empty for a joint's actuator).
    pulls: Vec<Vec<(usize, usize, usize, f32)>>,
    /// The joints tendon actuators pull on, with the spatial axis of their coordinate.
    joints: Vec<(MultibodyJointHandle, usize)>,
    /// The tendons' summed generalized force on each of `joints`.
    force: Vec<f32>,
    ctrl: Vec<f32>,
    act: Vec<f32>,
    /// What the loader's motors get: the control, or a filtered actuator's activation.
    motor_ctrl: Vec<f32>,
    qpos: Vec<f32>,
    qvel: Vec<f32>,
}

impl Drives {
    fn new(
        model: &Model,
        handles: &MjcfRobotHandles<Option<MultibodyJointHandle>>,
        layout: &StateLayout,
    ) -> Self {
        let t = model.tendons();
        let coordinates = Coordinates::new(model);
        let mut joints: Vec<(MultibodyJointHandle, usize)> = Vec::new();
        let pulls = t
            .laws
            .iter()
            .map(|law| {
                let Some(tendon) = law.tendon else {
                    return Vec::new();
                };
                t.tendons[tendon]
                    .terms
                    .iter()
                    .filter_map(|term| {
                        let (q, v) = coordinates.scalar_joint(model, &term.joint)?;
                        let joint = model.joint_handle(handles, &term.joint)?;
                        let slot = joints.iter().position(|j| *j == joint).unwrap_or_else(|| {
                            joints.push(joint);
                            joints.len() - 1
                        });
                        Some((q, v, slot, term.coef))
                    })
                    .collect()
            })
            .collect();
        let n = t.laws.len();
        Self {
            laws: t.laws.clone(),
            pulls,
            force: vec![0.0; joints.len()],
            joints,
            ctrl: vec![0.0; n],
            act: vec![0.0; n],
            motor_ctrl: vec![0.0; n],
            qpos: vec![0.0; layout.nq()],
            qvel: vec![0.0; layout.nv()],
        }
    }

    /// Sets every actuator's force for the next physics step, from the state and the
    /// activations.
    fn apply(
        &mut self,
        physics: &mut PhysicsWorld,
        handles: &MjcfRobotHandles<Option<MultibodyJointHandle>>,
        layout: &StateLayout,
    ) {
        // Only a tendon's force depends on the state.
        if !self.joints.is_empty() {
            layout.qpos(physics, &mut self.qpos);
            layout.qvel(physics, &mut self.qvel);
        }
        self.force.fill(0.0);
        for (i, law) in self.laws.iter().enumerate() {
            let u = if law.filter.is_some() {
                self.act[i]
            } else {
                self.ctrl[i]
            };
            self.motor_ctrl[i] = u;
            let terms = &self.pulls[i];
            if !terms.is_empty() {
                let length: f32 = terms.iter().map(|&(q, _, _, c)| c * self.qpos[q]).sum();
                let speed: f32 = terms.iter().map(|&(_, v, _, c)| c * self.qvel[v]).sum();
                let f = law.force(u, law.gear * length, law.gear * speed);
                for &(_, _, slot, c) in terms {
                    self.force[slot] += law.gear * c * f;
                }
            }
        }
        handles.apply_controls_multibody(
            &mut physics.bodies,
            &mut physics.multibody_joints,
            &self.motor_ctrl,
        );
        for (&(handle, axis), &f) in self.joints.iter().zip(&self.force) {
            let Some((mb, link)) = physics.multibody_joints.get_mut(handle) else {
                continue;
            };
            let Some(link) = mb.links_mut().nth(link) else {
                continue;
            };
            // A constant generalized force, as the loader makes a `<motor>`'s: a velocity
            // motor aimed far away in the force's direction, capped at its size.
            let axis = if axis == 3 {
                JointAxis::AngX
            } else {
                JointAxis::LinX
            };
            let data = &mut link.joint.data;
            data.set_motor_model(axis, MotorModel::ForceBased);
            data.set_motor_velocity(axis, if f >= 0.0 { 1.0e9 } else { -1.0e9 }, 0.0);
            data.set_motor_max_force(axis, f.abs());
        }
    }

    /// Moves each filtered actuator's activation over one physics step of `dt`.
    fn activate(&mut self, dt: f32) {
        for ((act, &ctrl), law) in self.act.iter_mut().zip(&self.ctrl).zip(&self.laws) {
            *act = law.activate(*act, ctrl, dt);
        }
    }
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
        // The summary's body k is MJCF body k + 1 (the world is 0).
        let body_of = |k: usize| {
            model
                .body_handle(&handles, k + 1)
                .unwrap_or_else(RigidBodyHandle::invalid)
        };
        let torso = body_of(torso_index);
        let bodies = (0..s.bodies.len()).map(body_of).collect();
        let multibody = handles.joints.iter().find_map(|j| j.joint);
        let drives = model
            .tendons()
            .drives_any()
            .then(|| Drives::new(model, &handles, &layout));
        Self {
            world: World::new(physics),
            hooks,
            handles,
            layout,
            torso,
            bodies,
            multibody,
            drives,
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
        if let Some(d) = &mut self.drives {
            d.act.fill(0.0);
        }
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

    /// Drops the model's actuator dynamics (`filter` activations): for a template that
    /// replaces the model's actuators with servos of its own and sets their targets
    /// directly (`velocity_tracking`, which refuses models with tendon actuators).
    pub fn without_actuator_dynamics(&mut self) {
        self.drives = None;
    }

    /// Sets every actuator's control (in the model's control units) for the next steps.
    pub fn drive(&mut self, ctrl: &[f32]) {
        match &mut self.drives {
            Some(d) => {
                let n = d.ctrl.len().min(ctrl.len());
                d.ctrl[..n].copy_from_slice(&ctrl[..n]);
            }
            None => {
                let w = &mut self.world.physics;
                self.handles
                    .apply_controls_multibody(&mut w.bodies, &mut w.multibody_joints, ctrl);
            }
        }
    }

    /// `n` physics steps, with the model's contact exclusions.
    pub fn step(&mut self, n: usize) {
        for _ in 0..n {
            let w = &mut self.world.physics;
            if let Some(d) = &mut self.drives {
                d.apply(w, &self.handles, &self.layout);
            }
            crate::model::step(w, self.hooks.as_ref());
            if let Some(d) = &mut self.drives {
                d.activate(w.integration_parameters.dt);
            }
        }
    }

    pub fn qpos(&self, out: &mut [f32]) {
        self.layout.qpos(&self.world.physics, out);
    }

    pub fn qvel(&self, out: &mut [f32]) {
        self.layout.qvel(&self.world.physics, out);
    }
}
