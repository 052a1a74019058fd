//! A loaded model's state in MuJoCo's layout: `qpos` (7 per free joint: position and
//! quaternion w x y z; 4 per ball; 1 per hinge or slide) and `qvel` (6 per free joint:
//! linear velocity in the world frame, angular in the body's, as MuJoCo has them; 3 per
//! ball; 1 per hinge or slide), in the model's joint order.
//!
//! Read from the multibody's generalized coordinates, not the link rigid bodies, whose
//! poses lag the multibody's by millimetres within a step.

use rapier3d::prelude::*;
use rapier3d_mjcf::{MjcfDofKind, MjcfQposDof, MjcfRobotHandles};

/// One joint's slot, resolved to the rigid body it moves.
#[derive(Clone, Copy, Debug)]
pub enum Dof {
    Free {
        body: RigidBodyHandle,
    },
    Ball {
        body: RigidBodyHandle,
    },
    /// `reference`: MJCF's `ref`, the joint's zero, added back to rapier's
    /// frame-relative coordinate.
    Hinge {
        body: RigidBodyHandle,
        reference: f32,
    },
    Slide {
        body: RigidBodyHandle,
        reference: f32,
    },
}

impl Dof {
    pub fn body(&self) -> RigidBodyHandle {
        match *self {
            Dof::Free { body } | Dof::Ball { body } => body,
            Dof::Hinge { body, .. } | Dof::Slide { body, .. } => body,
        }
    }
    pub fn nq(&self) -> usize {
        match self {
            Dof::Free { .. } => 7,
            Dof::Ball { .. } => 4,
            _ => 1,
        }
    }
    pub fn nv(&self) -> usize {
        match self {
            Dof::Free { .. } => 6,
            Dof::Ball { .. } => 3,
            _ => 1,
        }
    }
}

/// Every joint's slot, in `qpos` order.
#[derive(Clone, Debug)]
pub struct StateLayout {
    pub dofs: Vec<Dof>,
}

impl StateLayout {
    pub fn new(
        source: &[MjcfQposDof],
        handles: &MjcfRobotHandles<Option<MultibodyJointHandle>>,
    ) -> Self {
        let dofs = source
            .iter()
            .filter_map(|d| {
                let body = handles.bodies.get(d.body)?.as_ref()?.body;
                Some(match d.kind {
                    MjcfDofKind::Free => Dof::Free { body },
                    MjcfDofKind::Ball => Dof::Ball { body },
                    MjcfDofKind::Hinge => Dof::Hinge {
                        body,
                        reference: d.reference,
                    },
                    MjcfDofKind::Slide => Dof::Slide {
                        body,
                        reference: d.reference * d.scale,
                    },
                })
            })
            .collect();
        Self { dofs }
    }

    pub fn nq(&self) -> usize {
        self.dofs.iter().map(Dof::nq).sum()
    }

    pub fn nv(&self) -> usize {
        self.dofs.iter().map(Dof::nv).sum()
    }

    /// Writes `qpos` into `out` (`nq` values).
    pub fn qpos(&self, w: &PhysicsWorld, out: &mut [f32]) {
        let mut i = 0;
        for d in &self.dofs {
            match *d {
                Dof::Free { body } => {
                    let pose = link_pose(w, body);
                    let (t, r) = (pose.translation, pose.rotation);
                    out[i..i + 7].copy_from_slice(&[t.x, t.y, t.z, r.w, r.x, r.y, r.z]);
                }
                Dof::Ball { body } => {
                    let r = link(w, body)
                        .map(|(_, l)| l.joint().joint_rot())
                        .unwrap_or(Rotation::IDENTITY);
                    out[i..i + 4].copy_from_slice(&[r.w, r.x, r.y, r.z]);
                }
                Dof::Hinge { body, reference } => {
                    out[i] = link(w, body).map_or(0.0, |(_, l)| l.joint().coords()[3]) + reference;
                }
                Dof::Slide { body, reference } => {
                    out[i] = link(w, body).map_or(0.0, |(_, l)| l.joint().coords()[0]) + reference;
                }
            }
            i += d.nq();
        }
    }

    /// Writes `qvel` into `out` (`nv` values).
    pub fn qvel(&self, w: &PhysicsWorld, out: &mut [f32]) {
        let mut i = 0;
        for d in &self.dofs {
            let n = d.nv();
            match link(w, d.body()) {
                Some((mb, l)) => {
                    let v = mb.generalized_velocity();
                    let a = l.assembly_id();
                    for k in 0..n {
                        out[i + k] = v[a + k];
                    }
                }
                // A free body with no joints below it is not a multibody.
                None => {
                    if let Some(rb) = w.bodies.get(d.body()) {
                        let (lin, ang) = (rb.linvel(), rb.angvel());
                        out[i..i + n]
                            .copy_from_slice(&[lin.x, lin.y, lin.z, ang.x, ang.y, ang.z][..n]);
                    }
                }
            }
            if let Dof::Free { body } = *d {
                let local = link_pose(w, body).rotation.inverse()
                    * Vector::new(out[i + 3], out[i + 4], out[i + 5]);
                out[i + 3..i + 6].copy_from_slice(&[local.x, local.y, local.z]);
            }
            i += n;
        }
    }
}

/// The multibody and link that `body` is, if it is one.
pub fn link(w: &PhysicsWorld, body: RigidBodyHandle) -> Option<(&Multibody, &MultibodyLink)> {
    let id = w.multibody_joints.rigid_body_link(body)?;
    let mb = w.multibody_joints.get_multibody(id.multibody)?;
    Some((mb, mb.link(id.id)?))
}

/// `body`'s pose: its link's in the multibody, else the rigid body's own.
pub fn link_pose(w: &PhysicsWorld, body: RigidBodyHandle) -> Pose {
    match link(w, body) {
        Some((_, l)) => *l.local_to_world(),
        None => w
            .bodies
            .get(body)
            .map(|b| *b.position())
            .unwrap_or_default(),
    }
}
