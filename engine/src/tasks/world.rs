//! A rapier3d world for one environment, with a pristine snapshot to reset to.
//!
//! Resetting copies the saved sets back (~2.5 us for a quadruped's
//! sets, against ~12 us to rebuild them) instead of rebuilding the scene.
//! Every environment owns its own world and pipeline: sharing a pipeline between worlds
//! with different joints panics in rapier 0.36.

use rapier3d::prelude::*;

/// The cloneable part of a [`PhysicsWorld`]: everything that defines the simulation state.
#[derive(Clone)]
struct Snapshot {
    bodies: RigidBodySet,
    colliders: ColliderSet,
    impulse_joints: ImpulseJointSet,
    multibody_joints: MultibodyJointSet,
    islands: IslandManager,
    broad_phase: BroadPhaseBvh,
    narrow_phase: NarrowPhase,
}

impl Snapshot {
    fn capture(w: &PhysicsWorld) -> Self {
        Self {
            bodies: w.bodies.clone(),
            colliders: w.colliders.clone(),
            impulse_joints: w.impulse_joints.clone(),
            multibody_joints: w.multibody_joints.clone(),
            islands: w.islands.clone(),
            broad_phase: w.broad_phase.clone(),
            narrow_phase: w.narrow_phase.clone(),
        }
    }

    fn restore(&self, w: &mut PhysicsWorld) {
        w.bodies.clone_from(&self.bodies);
        w.colliders.clone_from(&self.colliders);
        w.impulse_joints.clone_from(&self.impulse_joints);
        w.multibody_joints.clone_from(&self.multibody_joints);
        w.islands.clone_from(&self.islands);
        w.broad_phase.clone_from(&self.broad_phase);
        w.narrow_phase.clone_from(&self.narrow_phase);
    }
}

/// One environment's physics: the live world and the state it resets to.
pub struct World {
    pub physics: PhysicsWorld,
    pristine: Snapshot,
}

impl World {
    /// Takes a fully built scene; its current state becomes the reset state.
    pub fn new(mut physics: PhysicsWorld) -> Self {
        // rapier times every stage of a step by default, which nothing here reads.
        physics.physics_pipeline.counters.disable();
        // A new multibody counts its fixed root as free (6 extra dofs) until forward
        // kinematics runs; settle that before the state is saved.
        let handles: Vec<_> = physics.multibody_joints.iter().map(|(h, ..)| h).collect();
        for h in handles {
            if let Some((mb, _)) = physics.multibody_joints.get_mut(h) {
                mb.forward_kinematics(&physics.bodies, true);
            }
        }
        let pristine = Snapshot::capture(&physics);
        Self { physics, pristine }
    }

    pub fn reset(&mut self) {
        self.pristine.restore(&mut self.physics);
    }

    pub fn step(&mut self) {
        self.physics.step();
    }

    /// Sets the generalized coordinates (as offsets from the pristine pose) and velocities of
    /// the multibody that `link` belongs to, then moves its rigid bodies to match.
    pub fn set_multibody_state(
        &mut self,
        link: MultibodyJointHandle,
        displacement: &[f32],
        velocity: &[f32],
    ) {
        let w = &mut self.physics;
        let Some((mb, _)) = w.multibody_joints.get_mut(link) else {
            return;
        };
        mb.apply_displacements(displacement);
        mb.generalized_velocity_mut().copy_from_slice(velocity);
        mb.forward_kinematics(&w.bodies, false);
        mb.update_rigid_bodies(&mut w.bodies, true);
    }

    /// Revolute angle (`Revolute`) or prismatic offset (`Prismatic`) of the joint that
    /// attaches `link` to its parent, read from the multibody's generalized coordinates
    /// (the link rigid bodies' poses lag the multibody's by millimetres).
    pub fn joint_position(&self, link: MultibodyJointHandle, kind: JointKind) -> f32 {
        self.physics
            .multibody_joints
            .get(link)
            .and_then(|(mb, id)| mb.link(id))
            .map(|l| l.joint().coords()[kind.coordinate()])
            .unwrap_or(0.0)
    }

    /// Velocity of the single degree of freedom that attaches `link` to its parent.
    pub fn joint_velocity(&self, link: MultibodyJointHandle) -> f32 {
        self.physics
            .multibody_joints
            .get(link)
            .and_then(|(mb, id)| {
                mb.link(id)
                    .map(|l| mb.generalized_velocity()[l.assembly_id()])
            })
            .unwrap_or(0.0)
    }

    /// Clamps the velocity of the degree of freedom that attaches `link` to its parent.
    pub fn clamp_joint_velocity(&mut self, link: MultibodyJointHandle, max: f32) {
        let w = &mut self.physics;
        if let Some((mb, id)) = w.multibody_joints.get_mut(link) {
            if let Some(dof) = mb.link(id).map(|l| l.assembly_id()) {
                let mut v = mb.generalized_velocity_mut();
                v[dof] = v[dof].clamp(-max, max);
            }
        }
    }

    /// Replaces the force on a body (forces persist across steps until reset).
    pub fn set_force(&mut self, body: RigidBodyHandle, force: Vector) {
        if let Some(rb) = self.physics.bodies.get_mut(body) {
            rb.reset_forces(false);
            rb.add_force(force, true);
        }
    }

    /// Replaces the torque on a body (torques persist across steps until reset).
    pub fn set_torque(&mut self, body: RigidBodyHandle, torque: Vector) {
        if let Some(rb) = self.physics.bodies.get_mut(body) {
            rb.reset_torques(false);
            rb.add_torque(torque, true);
        }
    }
}

/// Which generalized coordinate of a one-degree-of-freedom joint holds its position.
#[derive(Clone, Copy)]
pub enum JointKind {
    Revolute,
    Prismatic,
}

impl JointKind {
    fn coordinate(self) -> usize {
        match self {
            JointKind::Revolute => 3,
            JointKind::Prismatic => 0,
        }
    }
}

/// A world with no default joint damping and the given gravity and time step.
pub fn empty_world(gravity: f32, dt: f32) -> PhysicsWorld {
    let mut w = PhysicsWorld::new();
    w.gravity = Vector::new(0.0, -gravity, 0.0);
    w.integration_parameters.dt = dt;
    w
}

/// Multibody joints get a default angular damping of 0.1, also on a free root; the tasks' equations have none.
pub fn remove_joint_damping(w: &mut PhysicsWorld, link: MultibodyJointHandle) {
    if let Some((mb, _)) = w.multibody_joints.get_mut(link) {
        mb.damping_mut().fill(0.0);
    }
}

/// Mass properties of a uniform thin rod of `length` along the body's y axis, centred.
pub fn rod_mass(mass: f32, length: f32) -> MassProperties {
    let i = mass * length * length / 12.0;
    MassProperties::new(Vector::ZERO, mass, Vector::new(i, i * 1e-3, i))
}
