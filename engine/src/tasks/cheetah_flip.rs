//! `cheetah_flip`, for the paper's Humanoid Cartwheel: a planar cheetah sustains a body
//! rotation of 6 rad/s (back flips).
//!
//! Kept: the 6 rad/s rotation target, table 1's HC row, including the orientation reward
//! that pays for staying upright and so makes not turning at all the safe choice. Changed:
//! MuJoCo's 6-joint planar half-cheetah instead of the 21-joint humanoid, so the rotation is
//! a back flip about the side axis rather than a cartwheel about the forward axis.

use rapier3d::prelude::*;

use super::legged::{robot_world, tracking, Outcome, Rig, Scenario, TorsoState, Weights};
use super::robots::Robot;

/// Target rotation rate about +z (nose up: a back flip), rad/s.
pub const RATE: f32 = 6.0;

#[derive(Default)]
pub struct CheetahFlip;

impl Scenario for CheetahFlip {
    fn name(&self) -> &'static str {
        "cheetah_flip"
    }
    fn description(&self) -> &'static str {
        "Humanoid Cartwheel: a 6-joint planar cheetah turns back flips at 6 rad/s"
    }
    fn goal_description(&self) -> &'static str {
        "tracking of 6 rad/s body rotation: exp(-((omega_z - 6) / 3)^2)"
    }
    fn weights(&self) -> Weights {
        // Table 1, HC: v_x, alive, orient, d_obj, |a|^2, E, limits, v_y, v_y,obj, T, qdd, adot
        [
            2.0, 1.0, 0.5, 0.0, 0.01, 0.05, 0.25, 0.0, 0.0, 0.0, 0.0, 0.0,
        ]
    }

    fn build(&mut self) -> Rig {
        // Two iterations: at one the cheetah stood under the neutral command but kept 89 %
        // of what standing pays (a test asks for 90 %).
        let w = robot_world(2);
        Rig::standing_on(&Robot::Cheetah.model(), w, |_, _| 0.0)
    }

    fn outcome(&mut self, _rig: &Rig, torso: &TorsoState) -> Outcome {
        Outcome {
            goal: tracking(torso.angvel.z, RATE),
            direction: Vector::X,
            object_distance: 0.0,
            object_lateral_velocity: 0.0,
            terminated: false,
        }
    }
}
