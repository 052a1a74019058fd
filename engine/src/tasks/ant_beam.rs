//! `ant_beam`, for the paper's Dog Balance Beam: the quadruped walks up a beam of 0.1 m
//! square cross-section tilted by pi/9, at 1 m/s along it; falling off ends the episode.
//!
//! Kept: the beam's section and tilt, the 12-joint dog layout, table 1's DB row. Changed:
//! the target speed is 1 m/s, not 2, for a robot 0.5 m long instead of Go2's 0.7 m.

use std::f32::consts::PI;

use rapier3d::prelude::*;

use super::legged::{
    robot_world, scene_groups, standing_height, tracking, Outcome, Rig, Scenario, TorsoState,
    Weights,
};
use super::robots::Robot;

pub const SLOPE: f32 = PI / 9.0;
pub const HALF_WIDTH: f32 = 0.05;
pub const LENGTH: f32 = 14.0;
/// Height of the beam's top at x = 0, where the robot starts.
pub const BASE: f32 = 1.0;
pub const SPEED: f32 = 1.0;

/// The beam's direction and the normal of its top face.
fn frame() -> (Vector, Vector) {
    (
        Vector::new(SLOPE.cos(), SLOPE.sin(), 0.0),
        Vector::new(-SLOPE.sin(), SLOPE.cos(), 0.0),
    )
}

fn origin() -> Vector {
    Vector::new(0.0, BASE, 0.0)
}

#[derive(Default)]
pub struct AntBeam;

impl Scenario for AntBeam {
    fn name(&self) -> &'static str {
        "ant_beam"
    }
    fn description(&self) -> &'static str {
        "Dog Balance Beam: a 12-joint quadruped walks at 1 m/s up a 0.1 m beam tilted by \
         20 degrees; falling off ends the episode"
    }
    fn goal_description(&self) -> &'static str {
        "tracking of 1 m/s along the beam: exp(-((v_along - 1) / 0.5)^2)"
    }
    fn weights(&self) -> Weights {
        // Table 1, DB: v_x, alive, orient, d_obj, |a|^2, E, limits, v_y, v_y,obj, T, qdd, adot
        [
            1.0, 1.0, 1.0, 0.0, 0.005, 0.0, 0.0, 1.0, 0.0, 1e-6, 2.5e-8, 0.001,
        ]
    }
    fn extra_observations(&self) -> Vec<&'static str> {
        vec!["beam_offset_z", "beam_clearance"]
    }

    fn build(&mut self) -> Rig {
        // Two iterations: at one the quadruped tipped off the beam after 2.1-9.5 s of the
        // neutral command; at two and four it stands 20 s (seeds 1-8).
        let mut w = robot_world(2);
        let (along, normal) = frame();
        let rotation = Rotation::from_rotation_z(SLOPE);
        let centre = origin() + along * (0.5 * LENGTH - 1.0) - normal * HALF_WIDTH;
        let beam =
            w.insert_body(RigidBodyBuilder::fixed().pose(Pose::from_parts(centre, rotation)));
        w.insert_collider(
            ColliderBuilder::cuboid(0.5 * LENGTH, HALF_WIDTH, HALF_WIDTH)
                .friction(1.0)
                .collision_groups(scene_groups()),
            Some(beam),
        );
        let robot = Robot::QuadrupedBeam.model();
        // In the beam's frame its top is flat: stand on it there, then tilt.
        let height = standing_height(&robot, 0.0, 0.0, |_, _| 0.0);
        Rig::new(&robot, w, origin() + normal * height, rotation)
    }

    fn observe_extra(&self, _rig: &Rig, torso: &TorsoState, out: &mut [f32]) {
        let (_, normal) = frame();
        out[0] = torso.position.z;
        out[1] = (torso.position - origin()).dot(normal);
    }

    fn outcome(&mut self, _rig: &Rig, torso: &TorsoState) -> Outcome {
        let (along, normal) = frame();
        let clearance = (torso.position - origin()).dot(normal);
        Outcome {
            goal: tracking(torso.linvel.dot(along), SPEED),
            direction: Vector::X,
            object_distance: 0.0,
            object_lateral_velocity: 0.0,
            terminated: clearance < 0.2 || torso.up().dot(normal) < 0.5,
        }
    }
}
