//! `ant_dribble`, for the paper's Humanoid Dribbling: the quadruped drives a football at
//! 1 m/s in a commanded direction that turns by up to pi/4 once during the episode.
//!
//! Kept: the turn of up to pi/4, the object terms, table 1's HD row. Changed: the
//! 12-joint quadruped dribbles (the paper's humanoid has 21 joints) at 1 m/s, not 3.5.

use std::f32::consts::FRAC_PI_4;

use rand::Rng;
use rapier3d::prelude::*;

use super::legged::{
    insert_ball, robot_world, tracking, Outcome, Rig, Scenario, TorsoState, Weights,
    BALL_OBSERVATIONS,
};
use super::robots::Robot;

pub const BALL_RADIUS: f32 = 0.11;
pub const BALL_MASS: f32 = 0.43;
pub const SPEED: f32 = 1.0;
/// The ball this far from the torso (m) ends the episode: the robot lost it.
pub const LOST: f32 = 3.0;

pub struct AntDribble {
    ball: RigidBodyHandle,
    /// Commanded heading (rad, about +y from +x), now and after the turn.
    heading: f32,
    turn_to: f32,
    turn_at: usize,
    t: usize,
}

impl Default for AntDribble {
    fn default() -> Self {
        Self {
            ball: RigidBodyHandle::invalid(),
            heading: 0.0,
            turn_to: 0.0,
            turn_at: usize::MAX,
            t: 0,
        }
    }
}

impl AntDribble {
    fn direction(&self) -> Vector {
        Vector::new(self.heading.cos(), 0.0, -self.heading.sin())
    }
}

impl Scenario for AntDribble {
    fn name(&self) -> &'static str {
        "ant_dribble"
    }
    fn description(&self) -> &'static str {
        "Humanoid Dribbling: a 12-joint quadruped drives a football at 1 m/s in a commanded \
         direction that turns by up to 45 degrees during the episode"
    }
    fn goal_description(&self) -> &'static str {
        "tracking of 1 m/s ball speed along the command: exp(-((v_ball . d - 1) / 0.5)^2)"
    }
    fn weights(&self) -> Weights {
        // Table 1, HD: v_x, alive, orient, d_obj, |a|^2, E, limits, v_y, v_y,obj, T, qdd, adot
        [
            0.3, 0.4, 1.0, 0.2, 0.01, 0.01, 0.25, 0.0, 0.5, 0.0, 0.0, 0.0,
        ]
    }
    fn default_episode_length(&self) -> usize {
        500
    }
    fn extra_observations(&self) -> Vec<&'static str> {
        ["command_x", "command_z"]
            .into_iter()
            .chain(BALL_OBSERVATIONS)
            .collect()
    }

    fn build(&mut self) -> Rig {
        // Two iterations: the quadruped stands 20 s on flat ground at one already (seeds
        // 1-8); the second is for the ball's contacts with its feet, which no test measures.
        let mut w = robot_world(2);
        // Angular damping: rolling resistance on grass, roughly (it stops within metres).
        self.ball = insert_ball(&mut w, 0.45, BALL_RADIUS, BALL_MASS, 0.8, 0.5);
        Rig::standing_on(&Robot::Quadruped.model(), w, |_, _| 0.0)
    }

    fn reset(&mut self, rig: &mut Rig, rng: &mut dyn rand::RngCore) {
        self.heading = 0.0;
        self.turn_to = rng.random_range(-FRAC_PI_4..=FRAC_PI_4);
        self.turn_at = rng.random_range(100..=300);
        self.t = 0;
        let z = rng.random_range(-0.05..=0.05);
        if let Some(b) = rig.world.physics.bodies.get_mut(self.ball) {
            b.set_translation(Vector::new(0.45, BALL_RADIUS, z), true);
        }
    }

    fn before_step(&mut self) {
        self.t += 1;
        if self.t == self.turn_at {
            self.heading = self.turn_to;
        }
    }

    fn observe_extra(&self, rig: &Rig, torso: &TorsoState, out: &mut [f32]) {
        let d = torso.to_local(self.direction());
        (out[0], out[1]) = (d.x, d.z);
        rig.observe_ball(self.ball, torso, &mut out[2..]);
    }

    fn outcome(&mut self, rig: &Rig, torso: &TorsoState) -> Outcome {
        let d = self.direction();
        let (p, v) = rig.ball(self.ball);
        let v = Vector::new(v.x, 0.0, v.z);
        let along = v.dot(d);
        let gap = Vector::new(p.x - torso.position.x, 0.0, p.z - torso.position.z).length();
        Outcome {
            goal: tracking(along, SPEED),
            direction: d,
            object_distance: gap,
            object_lateral_velocity: (v - d * along).length(),
            terminated: torso.up().y < 0.5 || torso.position.y < 0.2 || gap > LOST,
        }
    }
}
