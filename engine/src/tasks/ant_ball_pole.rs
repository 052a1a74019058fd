//! `ant_ball_pole`, for the paper's Ant Acrobatics: the quadruped stands on a ball, keeps
//! a pole hinged on its back upright, and rolls the ball forward at 1 m/s.
//!
//! Kept: ball diameter = pole length, the 1 m/s target, table 1's AA row. Changed: the
//! robot is the 12-joint quadruped (the paper's ant has 8 joints), scaled to a 1 m ball
//! and pole (the paper's are 2 m); the pole's hinge turns about the robot's side axis, so it
//! falls forward or back, the way rolling the ball tips it. The pole is part of the robot's
//! file, `quadruped_pole.xml`: 1 m, the ball's diameter.

use rapier3d::prelude::*;

use super::legged::{
    insert_ball, robot_world, tracking, Outcome, Rig, Scenario, TorsoState, Weights,
    BALL_OBSERVATIONS,
};
use super::robots::Robot;

pub const BALL_RADIUS: f32 = 0.5;
pub const BALL_MASS: f32 = 4.0;
pub const SPEED: f32 = 1.0;
/// Largest pole tilt from the vertical before the episode ends (rad).
pub const POLE_LIMIT: f32 = 0.8;

pub struct AntBallPole {
    ball: RigidBodyHandle,
    pole: usize,
}

impl Default for AntBallPole {
    fn default() -> Self {
        Self {
            ball: RigidBodyHandle::invalid(),
            pole: 0,
        }
    }
}

impl AntBallPole {
    /// The pole's tilt from the world's vertical (rad).
    fn pole_tilt(&self, rig: &Rig, torso: &TorsoState) -> f32 {
        let (q, _) = rig.joint(self.pole);
        let up = torso.rotation * Rotation::from_rotation_z(q) * Vector::Y;
        up.y.clamp(-1.0, 1.0).acos()
    }
}

impl Scenario for AntBallPole {
    fn name(&self) -> &'static str {
        "ant_ball_pole"
    }
    fn description(&self) -> &'static str {
        "Ant Acrobatics: a 12-joint quadruped on a 1 m ball balances a 1 m pole hinged on \
         its back and rolls the ball forward at 1 m/s; falling off or dropping the pole ends \
         the episode"
    }
    fn goal_description(&self) -> &'static str {
        "tracking of 1 m/s ball speed along x: exp(-((v_ball,x - 1) / 0.5)^2)"
    }
    fn weights(&self) -> Weights {
        // Table 1, AA: v_x, alive, orient, d_obj, |a|^2, E, limits, v_y, v_y,obj, T, qdd, adot
        [
            1.0, 1.0, 1.0, 0.0, 0.005, 0.05, 0.1, 0.0, 1.0, 0.0, 0.0, 0.0,
        ]
    }
    fn extra_observations(&self) -> Vec<&'static str> {
        ["pole_angle", "pole_velocity"]
            .into_iter()
            .chain(BALL_OBSERVATIONS)
            .collect()
    }

    fn build(&mut self) -> Rig {
        // Four iterations, as built: the pole falls within 1-2 s at one, two and four alike
        // (balancing it is the task), so nothing here measured what fewer would cost.
        let mut w = robot_world(4);
        self.ball = insert_ball(&mut w, 0.0, BALL_RADIUS, BALL_MASS, 1.0, 0.0);
        let rig = Rig::standing_on(&Robot::QuadrupedPole.model(), w, |x, z| {
            BALL_RADIUS + (BALL_RADIUS.powi(2) - x * x - z * z).max(0.0).sqrt()
        });
        self.pole = rig.limb("pole").expect("the robot carries a pole");
        rig
    }

    fn observe_extra(&self, rig: &Rig, torso: &TorsoState, out: &mut [f32]) {
        (out[0], out[1]) = rig.joint(self.pole);
        rig.observe_ball(self.ball, torso, &mut out[2..]);
    }

    fn outcome(&mut self, rig: &Rig, torso: &TorsoState) -> Outcome {
        let (p, v) = rig.ball(self.ball);
        let fell = torso.position.y < p.y + BALL_RADIUS + 0.15;
        Outcome {
            goal: tracking(v.x, SPEED),
            direction: Vector::X,
            object_distance: 0.0,
            object_lateral_velocity: v.z,
            terminated: fell || torso.up().y < 0.5 || self.pole_tilt(rig, torso) > POLE_LIMIT,
        }
    }
}
