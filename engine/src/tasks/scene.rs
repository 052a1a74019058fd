//! What a task's bodies look like and where they are: the scene a replay draws once, and
//! the pose of every body at a step.
//!
//! Bodies are listed in the physics world's order, which a task's constructor fixes, so
//! the scene of a task and the poses recorded in any of its episodes line up by index.
//! Shapes come from the bodies' colliders; the classic tasks, whose bodies are point masses
//! and rods with mass properties only, add the shapes they are drawn with
//! ([`super::Task::visuals`]): a collider would change their physics.

use rapier3d::prelude::*;
use serde::{Deserialize, Serialize};

use super::Task;

/// A body's position and rotation in the world: `[x, y, z, qx, qy, qz, qw]` (y is up).
pub type Pose = [f32; 7];

/// A primitive, centred on its part's frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum Shape {
    Cuboid {
        half_extents: [f32; 3],
    },
    Ball {
        radius: f32,
    },
    /// The segment `a`-`b` swept by a ball of `radius`.
    Capsule {
        a: [f32; 3],
        b: [f32; 3],
        radius: f32,
    },
    /// A cylinder along the part's y axis.
    Cylinder {
        half_height: f32,
        radius: f32,
    },
    /// The ground of a model: everything below the plane through the part's origin with
    /// this outward normal.
    HalfSpace {
        normal: [f32; 3],
    },
    /// A mesh (a model's STL or OBJ geoms, and its ellipsoids' hulls): vertices and
    /// triangles by vertex index.
    Mesh {
        vertices: Vec<[f32; 3]>,
        triangles: Vec<[u32; 3]>,
    },
}

/// One shape of a body, placed in the body's frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Part {
    pub shape: Shape,
    pub translation: [f32; 3],
    /// `[qx, qy, qz, qw]`.
    pub rotation: [f32; 4],
}

impl Part {
    /// `shape` at the body's origin, unrotated.
    pub fn at_origin(shape: Shape) -> Self {
        Self {
            shape,
            translation: [0.0; 3],
            rotation: [0.0, 0.0, 0.0, 1.0],
        }
    }

    /// `shape` at `at` in the body's frame.
    pub fn placed(shape: Shape, at: &rapier3d::math::Pose) -> Self {
        Self {
            shape,
            translation: vec3(at.translation),
            rotation: quat(&at.rotation),
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Body {
    /// Fixed bodies never move: their pose at any step is the scene's.
    pub fixed: bool,
    pub parts: Vec<Part>,
    /// The pose at the start of an episode before randomization.
    pub pose: Pose,
}

/// The scene of a task, once per task (`GET /v1/tasks/{name}/scene`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Scene {
    pub task: String,
    /// The world's up axis: y for the catalog's tasks, z for a model's (MJCF's).
    pub up: [f32; 3],
    pub bodies: Vec<Body>,
}

fn vec3(v: Vector) -> [f32; 3] {
    [v.x, v.y, v.z]
}

fn quat(r: &Rotation) -> [f32; 4] {
    [r.x, r.y, r.z, r.w]
}

fn pose(p: &rapier3d::math::Pose) -> Pose {
    let (t, r) = (p.translation, p.rotation);
    [t.x, t.y, t.z, r.x, r.y, r.z, r.w]
}

/// The primitive of a collider's or a visual geom's shape; `None` for shapes no task
/// builds.
pub fn shape_of(s: &dyn rapier3d::parry::shape::Shape) -> Option<Shape> {
    if let Some(c) = s.as_cuboid() {
        return Some(Shape::Cuboid {
            half_extents: vec3(c.half_extents),
        });
    }
    if let Some(b) = s.as_ball() {
        return Some(Shape::Ball { radius: b.radius });
    }
    if let Some(c) = s.as_capsule() {
        return Some(Shape::Capsule {
            a: vec3(c.segment.a),
            b: vec3(c.segment.b),
            radius: c.radius,
        });
    }
    if let Some(c) = s.as_cylinder() {
        return Some(Shape::Cylinder {
            half_height: c.half_height,
            radius: c.radius,
        });
    }
    if let Some(h) = s.as_halfspace() {
        return Some(Shape::HalfSpace {
            normal: vec3(h.normal),
        });
    }
    let (vertices, triangles) = if let Some(m) = s.as_trimesh() {
        (m.vertices().to_vec(), m.indices().to_vec())
    } else if let Some(p) = s.as_convex_polyhedron() {
        p.to_trimesh()
    } else {
        return None;
    };
    Some(Shape::Mesh {
        vertices: vertices.into_iter().map(vec3).collect(),
        triangles,
    })
}

/// The scene of `task` in its current state.
pub fn describe(name: &str, task: &dyn Task) -> Scene {
    let physics = task.physics();
    let visuals = task.visuals();
    let bodies = physics
        .bodies
        .iter()
        .map(|(handle, rb)| {
            let mut parts: Vec<Part> = rb
                .colliders()
                .iter()
                .filter_map(|&h| {
                    let c = physics.colliders.get(h)?;
                    let at = c.position_wrt_parent().copied().unwrap_or_default();
                    Some(Part::placed(shape_of(c.shape())?, &at))
                })
                .collect();
            parts.extend(
                visuals
                    .iter()
                    .filter(|(h, _)| *h == handle)
                    .map(|(_, p)| p.clone()),
            );
            Body {
                fixed: rb.is_fixed(),
                parts,
                pose: pose(rb.position()),
            }
        })
        .collect();
    // Up is against gravity; a world without gravity keeps y.
    let g = physics.gravity;
    let up = if g.length() > 0.0 {
        // + 0.0 turns a negated zero component's -0.0 into 0.0.
        -g / g.length() + 0.0
    } else {
        Vector::Y
    };
    Scene {
        task: name.into(),
        up: vec3(up),
        bodies,
    }
}

/// Every body's pose, in the scene's order.
pub fn poses(task: &dyn Task) -> Vec<Pose> {
    task.physics()
        .bodies
        .iter()
        .map(|(_, rb)| pose(rb.position()))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tasks;

    #[test]
    fn every_task_draws_every_moving_body_and_poses_follow_the_scene() {
        for name in tasks::names() {
            let mut task = tasks::make(name).unwrap();
            let scene = describe(name, task.as_ref());
            assert!(!scene.bodies.is_empty(), "{name}");
            let before = poses(task.as_ref());
            assert_eq!(before.len(), scene.bodies.len(), "{name}");
            // A step under full action moves some body; fixed bodies stay put.
            let info = task.info().clone();
            let action: Vec<f32> = info.all_action_bounds().iter().map(|b| b.1).collect();
            let policy = vec![1.0; info.action_dim()];
            let mut terms = vec![0.0; info.reward_terms.len()];
            let mut metrics = vec![0.0; info.episode_metrics.len()];
            task.step(&action, &policy, &mut terms, &mut metrics);
            let after = poses(task.as_ref());
            assert!(before != after, "{name}: no body moved");
            // The massless spacers the MJCF loader puts between the joints of one body (the
            // cheetah's planar root) have no shape; every other moving body is drawn. Masses
            // are known once a step has run.
            let masses = task.physics().bodies.iter().map(|(_, rb)| rb.mass());
            for (i, (b, mass)) in scene.bodies.iter().zip(masses).enumerate() {
                assert!(
                    b.fixed || !b.parts.is_empty() || mass == 0.0,
                    "{name}: moving body {i} of {mass} kg has nothing to draw"
                );
            }
            for ((b, p), q) in scene.bodies.iter().zip(&before).zip(&after) {
                if b.fixed {
                    assert_eq!(p, q, "{name}");
                }
            }
        }
    }

    #[test]
    fn the_cartpole_scene_is_a_cart_and_a_pole() {
        let task = tasks::make("cartpole").unwrap();
        let scene = describe("cartpole", task.as_ref());
        let shapes: Vec<&Shape> = scene
            .bodies
            .iter()
            .flat_map(|b| b.parts.iter().map(|p| &p.shape))
            .collect();
        assert!(matches!(shapes[0], Shape::Cuboid { .. }), "{shapes:?}");
        assert!(matches!(shapes[1], Shape::Capsule { .. }), "{shapes:?}");
        assert_eq!(shapes.len(), 2);
    }
}
