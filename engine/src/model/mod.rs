//! Robot models: a user's MJCF description with its meshes, checked, parsed once by
//! rapier3d-mjcf, and instantiated as a rapier world per environment copy.
//!
//! The loaders resolve includes and meshes on disk, so [`Model::load`] reads the files
//! from a directory the caller wrote them to ([`ModelFiles::write_to`]); nothing else in
//! the engine touches the file system. A loaded model is immutable and named by its
//! content ([`ModelFiles::id`]), which is what lets [`cache`] share one parse between
//! every job and evaluation of a process.
//!
//! Axes are MJCF's: z up, gravity and time step from `<option>`.

pub mod cache;
mod check;
mod ellipsoid;
pub mod files;
pub mod state;
pub mod tendon;
mod urdf;

use std::path::Path;
use std::time::{Duration, Instant};

use rapier3d::dynamics::{MultibodyDofEquality, MultibodyDofTerm};
use rapier3d::prelude::*;
use rapier3d_mjcf::mjcf_rs::extras::ActuatorKind;
use rapier3d_mjcf::mjcf_rs::model::Model as MjcfModel;
use rapier3d_mjcf::{
    ContactFilterMode, MjcfContactHooks, MjcfDofKind, MjcfLoaderOptions, MjcfMultibodyOptions,
    MjcfRobot, MjcfRobotHandles,
};
use serde::{Deserialize, Serialize};

pub use files::{Format, ModelFiles};
pub use state::{Dof, StateLayout};
pub use tendon::Tendons;

#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ModelError {
    #[error("{path}: {reason}")]
    Path { path: String, reason: String },
    #[error("{path} is named by {by} but is not in the upload")]
    Missing { path: String, by: String },
    #[error("{file}: malformed XML: {message}")]
    Xml { file: String, message: String },
    #[error("{file}:{line}: <{element}> is not supported: {reason}")]
    Unsupported {
        file: String,
        line: u32,
        element: String,
        reason: String,
    },
    #[error("the model has {found} {what}, more than the limit of {limit}")]
    Limit {
        what: String,
        limit: u64,
        found: u64,
    },
    #[error(
        "a physics step takes {micros} µs (the mean of {steps} from the initial pose, zero \
         control), more than the limit of {limit_micros} µs"
    )]
    SlowStep {
        micros: u64,
        steps: u32,
        limit_micros: u64,
    },
    #[error("the model cannot be simulated: {0}")]
    Invalid(String),
    #[error("the loader refused the model: {0}")]
    Load(String),
}

/// What a model may contain, so that a worker is never handed a robot it cannot step.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ModelLimits {
    /// All files together.
    pub max_bytes: u64,
    pub max_bodies: u64,
    /// Degrees of freedom (MuJoCo's `nv`).
    pub max_dof: u64,
    /// Triangles over every mesh file.
    pub max_triangles: u64,
    /// Wall time of one physics step, in microseconds, timed at load (`Model::load`).
    pub max_step_micros: u64,
}

impl Default for ModelLimits {
    /// gymnasium's humanoid (13 bodies, 23 dof) fits many times over, with room for
    /// detailed meshes.
    fn default() -> Self {
        Self {
            max_bytes: 16 << 20,
            max_bodies: 256,
            max_dof: 128,
            max_triangles: 200_000,
            // gymnasium's humanoid steps in 45-240 µs on the CPUs this has run on; a model
            // at the limit takes 14 hours for a million control steps of five physics steps.
            max_step_micros: 10_000,
        }
    }
}

impl ModelLimits {
    /// No limit: for loading a model that was checked against the limits when it was
    /// stored.
    pub fn unlimited() -> Self {
        Self {
            max_bytes: u64::MAX,
            max_bodies: u64::MAX,
            max_dof: u64::MAX,
            max_triangles: u64::MAX,
            max_step_micros: u64::MAX,
        }
    }
}

/// What a model is, as `GET /v1/models/{id}` shows it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModelSummary {
    pub id: String,
    pub name: Option<String>,
    pub format: Format,
    /// Seconds per physics step (`<option timestep>`).
    pub timestep: f32,
    pub gravity: [f32; 3],
    /// Sum of the bodies' masses (kg).
    pub total_mass: f32,
    /// Degrees of freedom (MuJoCo's `nv`): 6 per free joint, 3 per ball, 1 per hinge or
    /// slide.
    pub dof: usize,
    pub bodies: Vec<BodySummary>,
    pub joints: Vec<JointSummary>,
    pub actuators: Vec<ActuatorSummary>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BodySummary {
    pub name: Option<String>,
    pub parent: Option<String>,
    pub mass: f32,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct JointSummary {
    pub name: Option<String>,
    pub body: Option<String>,
    /// `free`, `ball`, `hinge` or `slide`.
    pub kind: String,
    /// Limits in the joint's units (rad, m), where the joint is limited.
    pub range: Option<[f32; 2]>,
    /// The hinge's or slide's axis in its body's frame.
    pub axis: [f32; 3],
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ActuatorSummary {
    pub name: String,
    /// `motor`, `position` or `general`.
    pub kind: String,
    /// `joint` or `tendon`: what the actuator acts through.
    pub transmission: String,
    /// The joint's or the fixed tendon's name.
    pub joint: String,
    pub ctrl_range: [f32; 2],
    pub gear: f32,
}

/// A checked, parsed model: the one parse every environment copy is built from.
pub struct Model {
    summary: ModelSummary,
    robot: MjcfRobot,
    tendons: Tendons,
    /// Each free joint's body (its MJCF id) and damping: the loader makes no joint of a
    /// free joint (the body is a multibody's free root), so its damping is kept here.
    free_joints: Vec<(usize, f32)>,
}

impl std::fmt::Debug for Model {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Model")
            .field("id", &self.summary.id)
            .finish()
    }
}

/// Physics steps [`check_step_time`] times, after as many to warm up (contacts found,
/// caches filled).
const TIMED_STEPS: u32 = 20;

/// The mean wall time of a physics step from the model's initial pose with zero control,
/// against `limit_micros`: a model a worker would step for days is refused when it is
/// loaded, not found out in training. Wall time, so a busy machine measures high; the
/// default limit leaves a margin of forty times the slowest robot here. The probe stops
/// once its steps have taken what all of them may.
fn check_step_time(mut world: Instance, limit_micros: u64) -> Result<(), ModelError> {
    let limit = Duration::from_micros(limit_micros);
    let refuse = |mean: Duration, steps: u32| ModelError::SlowStep {
        micros: mean.as_micros() as u64,
        steps,
        limit_micros,
    };
    let start = Instant::now();
    let mut timed_from = start;
    for done in 1..=2 * TIMED_STEPS {
        world.step();
        let spent = start.elapsed();
        // Past what all the probe's steps may take, the mean so far is past the limit.
        if spent > limit * (2 * TIMED_STEPS) {
            return Err(refuse(spent / done, done));
        }
        if done == TIMED_STEPS {
            timed_from = Instant::now();
        }
    }
    let mean = timed_from.elapsed() / TIMED_STEPS;
    if mean > limit {
        return Err(refuse(mean, TIMED_STEPS));
    }
    Ok(())
}

impl Instance {
    /// One physics step, with the model's contact exclusions.
    pub fn step(&mut self) {
        step(&mut self.physics, self.hooks.as_ref());
    }
}

/// One physics step of a model's world, with its `<contact><exclude>` pairs if any.
pub fn step(physics: &mut PhysicsWorld, hooks: Option<&MjcfContactHooks>) {
    match hooks {
        Some(h) => physics.step_with_events(h, &()),
        None => physics.step(),
    }
}

/// One environment copy's physics, with the handles a template reads and drives.
pub struct Instance {
    pub physics: PhysicsWorld,
    /// `<contact><exclude>` pairs; `None` when the model has none.
    pub hooks: Option<MjcfContactHooks>,
    pub handles: MjcfRobotHandles<Option<MultibodyJointHandle>>,
    /// MuJoCo's `qpos` / `qvel` order over the handles.
    pub layout: StateLayout,
}

impl Model {
    /// Checks and parses `files`, which the caller has written under `dir`.
    pub fn load(files: &ModelFiles, dir: &Path, limits: &ModelLimits) -> Result<Self, ModelError> {
        let options = MjcfLoaderOptions {
            // The model's own floor is part of the task.
            skip_plane_geoms: false,
            // contype and conaffinity as given; the OR rule is set on the colliders after
            // insertion (`mujoco_contact_rule`).
            contact_filter_mode: ContactFilterMode::Asymmetric,
            ..MjcfLoaderOptions::default()
        };
        let (mut robot, parsed) = match files.format()? {
            Format::Mjcf => {
                check::check_mjcf(files, limits)?;
                let text = files.text(files.main())?;
                // Includes and meshes are read from disk, relative to the main file.
                let base = dir.join(files.main());
                let base = base.parent().unwrap_or(dir);
                catch(|| MjcfRobot::from_str(text, options, base))?
                    .map_err(|e| ModelError::Load(format!("{e:#}")))?
            }
            Format::Urdf => {
                let parse = |lift: f32| -> Result<(MjcfRobot, MjcfModel), ModelError> {
                    let mjcf = urdf::to_mjcf(files, lift)?;
                    check::check_mjcf(&files.with_description(urdf::GENERATED, &mjcf)?, limits)?;
                    catch(|| MjcfRobot::from_str(&mjcf, options.clone(), dir))?
                        .map_err(|e| ModelError::Load(format!("{e:#}")))
                };
                // Parsed once where the description puts the root, then again with the
                // lowest collision point on the floor.
                let (robot, _) = parse(0.0)?;
                parse(-lowest_point(&robot))?
            }
        };
        ellipsoid::correct(&mut robot, &parsed)?;
        let summary = summarize(files, &robot, &parsed)?;
        let tendons = Tendons::new(&parsed, |name| {
            summary.joints.iter().any(|j| {
                j.name.as_deref() == Some(name) && matches!(j.kind.as_str(), "hinge" | "slide")
            })
        })?;
        // The loader couples every fixed tendon's joints rigidly to its first one; tendons
        // act here instead (`tendon`), and `<equality><joint>` is refused, so no coupling
        // the loader made is one the model has.
        robot.joint_couplings.clear();
        if summary.dof as u64 > limits.max_dof {
            return Err(ModelError::Limit {
                what: "degrees of freedom".into(),
                limit: limits.max_dof,
                found: summary.dof as u64,
            });
        }
        let free_joints = parsed
            .bodies_iter()
            .flat_map(|(id, entry)| {
                entry
                    .body
                    .joints
                    .iter()
                    .filter(|j| j.type_ == rapier3d_mjcf::mjcf_rs::body::JointType::Free)
                    .map(move |j| (id, j.damping as f32))
            })
            .collect();
        let model = Self {
            summary,
            robot,
            tendons,
            free_joints,
        };
        // Built once here so that a model that loads but cannot be assembled (a joint
        // that would close a loop) is refused now, not in a worker.
        let instance = catch(|| model.instantiate())?;
        let dropped = instance
            .handles
            .joints
            .iter()
            .zip(&model.robot.joints)
            .find(|(h, _)| h.joint.is_none() && h.link1 != RigidBodyHandle::invalid());
        let held: usize = instance
            .physics
            .multibody_joints
            .multibodies()
            .map(|mb| mb.dof_equalities().len())
            .sum();
        if held < model.tendons.equalities.len() {
            return Err(ModelError::Invalid(
                "a tendon equality spans joints that are not on one tree of multibody joints"
                    .into(),
            ));
        }
        if let Some((_, j)) = dropped {
            return Err(ModelError::Invalid(format!(
                "joint {:?} closes a kinematic loop, which a tree of multibody joints cannot hold",
                j.name.as_deref().unwrap_or("(unnamed)")
            )));
        }
        if limits.max_step_micros != u64::MAX {
            check_step_time(instance, limits.max_step_micros)?;
        }
        Ok(model)
    }

    pub fn summary(&self) -> &ModelSummary {
        &self.summary
    }

    pub fn tendons(&self) -> &Tendons {
        &self.tendons
    }

    pub fn id(&self) -> &str {
        &self.summary.id
    }

    /// The rapier body that MJCF body `mjcf_body` (the world is 0) became in the world
    /// `handles` came from.
    pub fn body_handle(
        &self,
        handles: &MjcfRobotHandles<Option<MultibodyJointHandle>>,
        mjcf_body: usize,
    ) -> Option<RigidBodyHandle> {
        let i = body_index(&self.robot, mjcf_body)?;
        handles.bodies.get(i)?.as_ref().map(|b| b.body)
    }

    /// A fresh rapier world of the model at its built pose: multibody joints (impulse
    /// joints let limits overshoot under random torques at rapier's default solver
    /// iterations), the model's gravity and time step, MuJoCo's contact rule.
    ///
    /// One solver iteration per step, as MuJoCo solves once per time step: rapier's
    /// default of 4 rebuilds and factorizes a multibody's mass matrix in each (with the
    /// solves against it, 70 % of a humanoid's step), which made gymnasium's
    /// robots 2.7-3.4x slower without changing how far they sink into the floor at rest
    /// (at most 1 mm either way; MuJoCo's soft contacts 4 mm) or how much energy a
    /// passive chain loses (14.4 J of 58.9 J in 10 s, 14.0 J with four iterations). Joints pass their
    /// limits more under random full torques (the ant's by 0.12 rad against 0.03), still
    /// less than MuJoCo's soft limits on the same files. Each is tested against MuJoCo.
    pub fn instantiate(&self) -> Instance {
        let mut physics = model_world(self.robot.gravity, self.summary.timestep);
        let handles = self.insert(&mut physics, Pose::IDENTITY);
        mujoco_contact_rule(&mut physics.colliders);
        let hooks = handles.contact_hooks(&self.robot);
        let hooks = hooks.has_excludes().then_some(hooks);
        let layout = StateLayout::new(&self.robot.qpos_dofs, &handles);
        Instance {
            physics,
            hooks,
            handles,
            layout,
        }
    }
}

impl Model {
    /// Inserts the robot into `physics` on multibody joints, its bodies moved by `at`
    /// from the built pose, its tendon equalities held. The colliders keep the loader's
    /// contact groups; [`Model::instantiate`] puts MuJoCo's rule on them.
    pub fn insert(
        &self,
        physics: &mut PhysicsWorld,
        at: Pose,
    ) -> MjcfRobotHandles<Option<MultibodyJointHandle>> {
        let mut robot = self.robot.clone();
        robot.append_transform(&at);
        let mut handles = robot.insert_using_multibody_joints(
            &mut physics.bodies,
            &mut physics.colliders,
            &mut physics.multibody_joints,
            &mut physics.impulse_joints,
            MjcfMultibodyOptions::empty(),
        );
        self.hold_tendons(&mut physics.multibody_joints, &handles);
        self.damp_as_the_model_says(&handles, &mut physics.multibody_joints);
        // A tendon's actuator is driven by `ModelRobot` through every joint it spans; the
        // loader would drive its first joint alone.
        for (a, law) in handles.actuators.iter_mut().zip(&self.tendons.laws) {
            if law.tendon.is_some() {
                a.joint = None;
            }
        }
        handles
    }

    /// Every joint's DoFs damped by the model's `damping`, zero included. rapier gives each
    /// free angular DoF a damping of 0.1 of its own, which the loader replaces only where
    /// the model's damping is positive: the hinges that pitch gymnasium's hopper, walker
    /// and half-cheetah (damping 0 in their files) and the ant's free root were damped
    /// where MuJoCo's are not.
    fn damp_as_the_model_says(
        &self,
        handles: &MjcfRobotHandles<Option<MultibodyJointHandle>>,
        multibodies: &mut MultibodyJointSet,
    ) {
        let jointed = self
            .robot
            .joints
            .iter()
            .zip(&handles.joints)
            .map(|(joint, handle)| (Some(handle.link2), joint.damping_per_dof));
        let free = self
            .free_joints
            .iter()
            .map(|&(body, damping)| (self.body_handle(handles, body), damping));
        for (body, damping) in jointed.chain(free) {
            let Some(&at) = body.and_then(|b| multibodies.rigid_body_link(b)) else {
                continue;
            };
            let Some(mb) = multibodies.get_multibody_mut(at.multibody) else {
                continue;
            };
            let Some(dofs) = mb
                .link(at.id)
                .map(|l| l.assembly_id()..l.assembly_id() + l.joint().ndofs())
            else {
                continue;
            };
            if let Some(dofs) = mb.damping_mut().as_mut_slice().get_mut(dofs) {
                dofs.fill(damping);
            }
        }
    }

    /// The parsed robot, as the loader made it (bodies at the built pose).
    pub fn robot(&self) -> &MjcfRobot {
        &self.robot
    }

    /// The multibody joint of the hinge or slide named `joint`, with the spatial axis its
    /// coordinate is on (the loader turns every hinge and slide to its joint frame's x).
    pub fn joint_handle(
        &self,
        handles: &MjcfRobotHandles<Option<MultibodyJointHandle>>,
        joint: &str,
    ) -> Option<(MultibodyJointHandle, usize)> {
        let k = *self.robot.joint_name_to_idx.get(joint)?;
        let handle = handles.joints.get(k)?.joint?;
        let kind = self
            .summary
            .joints
            .iter()
            .find(|j| j.name.as_deref() == Some(joint))?
            .kind
            .as_str();
        let axis = match kind {
            "hinge" => 3,
            "slide" => 0,
            _ => return None,
        };
        Some((handle, axis))
    }

    /// Each `<equality><tendon>` as one constraint over the multibody's coordinates:
    /// `Σ coef_k·(q_k - ref_k) = length` (rapier's coordinates are MJCF's less `ref`, and
    /// MuJoCo holds the tendon at its length in the reference pose plus `length`). One
    /// whose joints are not all on one multibody is left out, and `load` refuses the
    /// model then.
    fn hold_tendons(
        &self,
        multibodies: &mut MultibodyJointSet,
        handles: &MjcfRobotHandles<Option<MultibodyJointHandle>>,
    ) {
        for e in &self.tendons.equalities {
            let mut terms = Vec::new();
            let mut roots = Vec::new();
            for t in &self.tendons.tendons[e.tendon].terms {
                let Some((handle, axis)) = self.joint_handle(handles, &t.joint) else {
                    break;
                };
                let Some((mb, link)) = multibodies.get(handle) else {
                    break;
                };
                roots.push((handle, mb.root().rigid_body_handle()));
                terms.push(MultibodyDofTerm {
                    link,
                    dof: 0,
                    axis,
                    coeff: t.coef,
                });
            }
            let complete = terms.len() == self.tendons.tendons[e.tendon].terms.len();
            let one_multibody = roots.windows(2).all(|w| w[0].1 == w[1].1);
            if let (true, true, Some(&(handle, _))) = (complete, one_multibody, roots.first()) {
                if let Some((mb, _)) = multibodies.get_mut(handle) {
                    mb.add_dof_equality(MultibodyDofEquality {
                        terms,
                        offset: e.length,
                    });
                }
            }
        }
    }
}

/// The index among `robot`'s bodies of MJCF body `mjcf_body` (the world is 0): the last
/// one the loader made for it, after the intermediates that carry its extra joints.
pub(crate) fn body_index(robot: &MjcfRobot, mjcf_body: usize) -> Option<usize> {
    robot
        .bodies
        .iter()
        .rposition(|b| b.mjcf_body_id == mjcf_body && !b.is_intermediate)
}

/// A model's world before its robot is inserted: the model's gravity and time step, and
/// the solver settings every model world runs with.
pub fn model_world(gravity: Vector, timestep: f32) -> PhysicsWorld {
    let mut physics = PhysicsWorld::new();
    physics.gravity = gravity;
    physics.integration_parameters.dt = timestep;
    physics.integration_parameters.num_solver_iterations = 1;
    // No continuous collision detection, as in MuJoCo: rapier's default sweeps every
    // fast dynamic body each step. Off, the accuracy tests against MuJoCo read the same
    // to the digit and a 300k-step half-cheetah run returns the same; 1-5 % faster.
    physics.integration_parameters.max_ccd_substeps = 0;
    // No incremental re-optimization of the broad phase's tree, which rapier runs every
    // step for scenes of many moving colliders: a robot has tens, moving together, and
    // its world is reset to the built tree every episode. Training runs 7-8 %
    // (half_cheetah) and 19-24 % (ant) faster with the same returns to the digit.
    physics.broad_phase = BroadPhaseBvh::with_optimization_strategy(BvhOptimizationStrategy::None);
    // rapier times every stage of a step by default: 2-8 % of these models' steps.
    physics.physics_pipeline.counters.disable();
    physics
}

/// The lowest z of any collider of `robot` but the floor, at its built pose; 0 when it
/// has none.
fn lowest_point(robot: &MjcfRobot) -> f32 {
    let mut w = PhysicsWorld::new();
    robot.clone().insert_using_multibody_joints(
        &mut w.bodies,
        &mut w.colliders,
        &mut w.multibody_joints,
        &mut w.impulse_joints,
        MjcfMultibodyOptions::empty(),
    );
    lowest_collider_z(&w.colliders).unwrap_or(0.0)
}

/// The lowest z of any collider but the floor (a half-space), if there is one.
fn lowest_collider_z(colliders: &ColliderSet) -> Option<f32> {
    colliders
        .iter()
        .filter(|(_, c)| c.shape().as_halfspace().is_none())
        .map(|(_, c)| c.compute_aabb().mins.z)
        .reduce(f32::min)
}

/// MuJoCo's contact rules on the loader's colliders:
/// - two geoms touch when `contype` of either shares a bit with `conaffinity` of the
///   other: rapier's OR test on memberships = contype, filter = conaffinity (the loader's
///   symmetric encoding lets a robot's own legs collide where MuJoCo's models rule it
///   out; its asymmetric one, under rapier's AND test, drops the floor);
/// - a contact's friction is the larger of the two geoms' (rapier averages them by
///   default: gymnasium's cheetah, 0.4 on a floor of 1, would slide at 0.7 instead of 1).
pub fn mujoco_contact_rule(colliders: &mut ColliderSet) {
    for (_, c) in colliders.iter_mut() {
        let g = c.collision_groups();
        c.set_collision_groups(InteractionGroups::new(
            g.memberships,
            g.filter,
            InteractionTestMode::Or,
        ));
        c.set_friction_combine_rule(CoefficientCombineRule::Max);
    }
}

/// Runs a loader step, turning a panic inside a loader into an error: a model is user
/// input, and a worker must refuse it rather than die.
fn catch<T>(f: impl FnOnce() -> T) -> Result<T, ModelError> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)).map_err(|p| {
        let what = p
            .downcast_ref::<String>()
            .cloned()
            .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
            .unwrap_or_else(|| "a panic".into());
        ModelError::Load(format!("the loader failed: {what}"))
    })
}

fn summarize(
    files: &ModelFiles,
    robot: &MjcfRobot,
    parsed: &MjcfModel,
) -> Result<ModelSummary, ModelError> {
    let name_of = |id: usize| parsed.bodies.get(id).and_then(|b| b.body.name.clone());
    let mut bodies = Vec::new();
    for (id, entry) in parsed.bodies_iter() {
        let mass: f32 = robot
            .bodies
            .iter()
            .filter(|b| b.mjcf_body_id == id)
            .map(|b| b.mass)
            .sum();
        if !mass.is_finite() || mass < 0.0 {
            return Err(ModelError::Invalid(format!(
                "body {:?} has mass {mass}",
                entry.body.name.as_deref().unwrap_or("(unnamed)")
            )));
        }
        if let Some(inertial) = &entry.body.inertial {
            let values: Vec<f64> = match &inertial.inertia {
                rapier3d_mjcf::mjcf_rs::body::InertiaSpec::Diagonal(d) => d.to_vec(),
                rapier3d_mjcf::mjcf_rs::body::InertiaSpec::Full(f) => f[..3].to_vec(),
            };
            if !inertial.mass.is_finite()
                || inertial.mass < 0.0
                || values.iter().any(|v| !v.is_finite() || *v < 0.0)
            {
                return Err(ModelError::Invalid(format!(
                    "body {:?} has a negative or non-finite mass or inertia",
                    entry.body.name.as_deref().unwrap_or("(unnamed)")
                )));
            }
        }
        bodies.push(BodySummary {
            name: entry.body.name.clone(),
            parent: entry.parent.and_then(name_of),
            mass,
        });
    }
    let total_mass: f32 = bodies.iter().map(|b| b.mass).sum();
    if !(total_mass > 0.0 && total_mass.is_finite()) {
        return Err(ModelError::Invalid("the total mass is zero".into()));
    }
    let mut joints = Vec::new();
    for (_, entry) in parsed.bodies_iter() {
        for j in &entry.body.joints {
            use rapier3d_mjcf::mjcf_rs::body::JointType;
            let kind = match j.type_ {
                JointType::Free => "free",
                JointType::Ball => "ball",
                JointType::Hinge => "hinge",
                JointType::Slide => "slide",
            };
            let limited = match j.limited {
                rapier3d_mjcf::mjcf_rs::types::Tristate::True => true,
                rapier3d_mjcf::mjcf_rs::types::Tristate::False => false,
                _ => parsed.compiler.autolimits && j.range.is_some(),
            };
            joints.push(JointSummary {
                name: j.name.clone(),
                body: entry.body.name.clone(),
                kind: kind.into(),
                // In radians for hinges: the parser converts `compiler angle="degree"`.
                range: j
                    .range
                    .filter(|_| limited)
                    .map(|r| [r[0] as f32, r[1] as f32]),
                axis: j.axis.map(|a| a as f32),
            });
        }
    }
    let dof = robot
        .qpos_dofs
        .iter()
        .map(|d| match d.kind {
            MjcfDofKind::Free => 6,
            MjcfDofKind::Ball => 3,
            MjcfDofKind::Hinge | MjcfDofKind::Slide => 1,
        })
        .sum();
    let mut actuators = Vec::new();
    for (i, a) in robot.actuators.iter().enumerate() {
        let act = &a.actuator;
        let name = act.name.clone().unwrap_or_else(|| format!("actuator{i}"));
        let kind = match act.kind {
            ActuatorKind::Motor => "motor",
            ActuatorKind::Position => "position",
            ActuatorKind::General => "general",
            _ => {
                return Err(ModelError::Invalid(format!(
                    "actuator {name:?} is of a kind that is not driven"
                )))
            }
        };
        let (transmission, joint) = match (&act.joint, a.joint_index, &act.tendon) {
            (Some(j), Some(_), None) => ("joint", j.clone()),
            (None, _, Some(t)) => ("tendon", t.clone()),
            _ => {
                return Err(ModelError::Invalid(format!(
                    "actuator {name:?} acts on no joint or tendon of the model"
                )))
            }
        };
        let Some(range) = act
            .ctrl_range
            .filter(|r| r[0] < r[1] && r.iter().all(|v| v.is_finite()))
        else {
            return Err(ModelError::Invalid(format!(
                "actuator {name:?} has no finite ctrlrange: the policy's actions need bounds"
            )));
        };
        actuators.push(ActuatorSummary {
            name,
            kind: kind.into(),
            transmission: transmission.into(),
            joint,
            ctrl_range: [range[0] as f32, range[1] as f32],
            gear: act.gear[0] as f32,
        });
    }
    if actuators.is_empty() {
        return Err(ModelError::Invalid(
            "the model has no actuators: there is nothing for a policy to drive".into(),
        ));
    }
    let g = robot.gravity;
    Ok(ModelSummary {
        id: files.id(),
        name: parsed.name.clone(),
        format: files.format()?,
        timestep: parsed.option.timestep as f32,
        gravity: [g.x, g.y, g.z],
        total_mass,
        dof,
        bodies,
        joints,
        actuators,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::models::{load_within, sled_files, SLED};

    const SERVOS: &str = include_str!("../../../tests/fixtures/servos.xml");

    fn servos(xml: &str) -> Result<Model, ModelError> {
        load_within(
            &ModelFiles::single("servos.xml", xml).unwrap(),
            &ModelLimits::default(),
        )
    }

    /// The servos fixture's tendon, held by an equality and pulled by an actuator, loads;
    /// a tendon actuator on no tendon, on a tendon over a joint the model lacks, or over a
    /// joint another actuator drives, is refused with the name.
    #[test]
    fn tendons_that_act_are_modelled_and_checked() {
        let held = SERVOS.replace(
            "<actuator>",
            "<equality><tendon tendon1=\"extend\"/></equality>\n  <actuator>",
        );
        let model = servos(&held).unwrap();
        assert_eq!(model.tendons().equalities.len(), 1);
        assert_eq!(model.summary().actuators[1].transmission, "tendon");
        let e = servos(&SERVOS.replace("tendon=\"extend\"", "tendon=\"missing\"")).unwrap_err();
        assert!(e.to_string().contains("\"missing\""), "{e}");
        let e = servos(&SERVOS.replace("joint=\"knee\" coef", "joint=\"ankle\" coef")).unwrap_err();
        assert!(e.to_string().contains("\"ankle\""), "{e}");
        let e = servos(&SERVOS.replace(
            "name=\"shoulder\" joint=\"shoulder\"",
            "name=\"shoulder\" joint=\"hip\"",
        ))
        .unwrap_err();
        assert!(e.to_string().contains("\"hip\", also driven"), "{e}");
    }

    /// The step-time probe refuses the sled under a limit no step meets, naming it, and
    /// passes it under the default limit.
    #[test]
    fn a_model_stepping_past_the_limit_is_refused_at_load() {
        let files = sled_files(SLED);
        let strict = ModelLimits {
            max_step_micros: 0,
            ..ModelLimits::default()
        };
        match load_within(&files, &strict) {
            Err(
                e @ ModelError::SlowStep {
                    limit_micros: 0, ..
                },
            ) => assert!(e.to_string().contains("limit of 0 µs"), "{e}"),
            other => panic!("{:?}", other.map(|_| ())),
        }
        load_within(&files, &ModelLimits::default()).unwrap();
    }
}
