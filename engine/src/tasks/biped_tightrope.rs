//! `biped_tightrope`, for the paper's Humanoid Tightrope: a biped walks sideways at
//! 0.5 m/s along a bar 0.1 m across, 0.8 m above the ground; falling off ends the episode.
//!
//! Kept: sideways walking on a 0.1 m bar, table 1's HT row. Changed: an 8-joint biped
//! without arms (the paper's humanoid has 21 joints and balances with its arms) at 0.5 m/s
//! (the paper's 2 m/s is for a 1.5 m humanoid); the bar's section is square, not round, so
//! that the feet's ankles can push against a face.

use rapier3d::prelude::*;

use super::legged::{
    robot_world, scene_groups, tracking, Outcome, Rig, Scenario, TorsoState, Weights,
};
use super::robots::Robot;

pub const HALF_WIDTH: f32 = 0.05;
pub const TOP: f32 = 0.8;
pub const LENGTH: f32 = 16.0;
pub const SPEED: f32 = 0.5;

#[derive(Default)]
pub struct BipedTightrope;

impl Scenario for BipedTightrope {
    fn name(&self) -> &'static str {
        "biped_tightrope"
    }
    fn description(&self) -> &'static str {
        "Humanoid Tightrope: an 8-joint biped walks sideways at 0.5 m/s on a bar 0.1 m \
         across; falling off ends the episode"
    }
    fn goal_description(&self) -> &'static str {
        "tracking of 0.5 m/s along the bar: exp(-((v_x - 0.5) / 0.25)^2)"
    }
    fn weights(&self) -> Weights {
        // Table 1, HT: v_x, alive, orient, d_obj, |a|^2, E, limits, v_y, v_y,obj, T, qdd, adot
        [
            0.5, 1.0, 1.0, 0.0, 0.01, 0.05, 0.25, 1.0, 0.0, 0.0, 0.0, 0.0,
        ]
    }
    fn extra_observations(&self) -> Vec<&'static str> {
        vec!["bar_offset_z"]
    }

    fn build(&mut self) -> Rig {
        // Four iterations: under the neutral command the biped stayed on the bar 1.6-4.2 s
        // at two, 2.2 s to 20 s at four (seeds 1-8).
        let mut w = robot_world(4);
        let bar = w.insert_body(RigidBodyBuilder::fixed().translation(Vector::new(
            0.5 * LENGTH - 2.0,
            TOP - HALF_WIDTH,
            0.0,
        )));
        w.insert_collider(
            ColliderBuilder::cuboid(0.5 * LENGTH, HALF_WIDTH, HALF_WIDTH)
                .friction(1.0)
                .collision_groups(scene_groups()),
            Some(bar),
        );
        Rig::standing_on(&Robot::Biped.model(), w, |_, _| TOP)
    }

    fn observe_extra(&self, _rig: &Rig, torso: &TorsoState, out: &mut [f32]) {
        out[0] = torso.position.z;
    }

    fn outcome(&mut self, _rig: &Rig, torso: &TorsoState) -> Outcome {
        Outcome {
            goal: tracking(torso.linvel.x, SPEED),
            direction: Vector::X,
            object_distance: 0.0,
            object_lateral_velocity: 0.0,
            terminated: torso.position.y < TOP + 0.3 || torso.up().y < 0.6,
        }
    }
}
