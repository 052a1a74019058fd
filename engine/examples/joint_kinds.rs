//! Multibody joints against impulse joints on the same MJCF files: speed and accuracy.
//!
//! The service loads every model with multibody joints (reduced coordinates: a joint
//! cannot come apart). rapier's other option, impulse joints, solves each joint as a
//! constraint between two free bodies. This probe steps each file both ways, zero
//! control, one thread, and prints the physics steps per second after the robot has
//! settled, the worst distance between a joint's two anchors over the run, and the lowest
//! point of the robot at the end. Both worlds are the service's (`model_world`, MuJoCo's
//! contact rules), impulse joints also at four solver iterations instead of one.
//!
//! `cargo run --release -p engine --example joint_kinds -- DIR` (DIR holding gymnasium's
//! `ant.xml`, `half_cheetah.xml` and `humanoid.xml`).

use std::time::Instant;

use engine::model::{model_world, mujoco_contact_rule};
use rapier3d::prelude::*;
use rapier3d_mjcf::{ContactFilterMode, MjcfLoaderOptions, MjcfMultibodyOptions, MjcfRobot};

/// Steps before timing: the robot falls onto the floor and its contacts settle.
const SETTLE: usize = 1_000;
const TIMED: usize = 20_000;

#[derive(Clone, Copy)]
enum Joints {
    Multibody,
    Impulse,
}

struct Probe {
    world: PhysicsWorld,
    impulse_joints: Vec<ImpulseJointHandle>,
}

fn load(path: &str, joints: Joints, iterations: usize) -> Result<Probe, String> {
    let options = MjcfLoaderOptions {
        skip_plane_geoms: false,
        contact_filter_mode: ContactFilterMode::Asymmetric,
        ..MjcfLoaderOptions::default()
    };
    let (robot, model) =
        MjcfRobot::from_file(path, options).map_err(|e| format!("{path}: {e:#}"))?;
    let mut world = model_world(robot.gravity, model.option.timestep as f32);
    world.integration_parameters.num_solver_iterations = iterations;
    let impulse_joints = match joints {
        Joints::Impulse => robot
            .insert_using_impulse_joints(
                &mut world.bodies,
                &mut world.colliders,
                &mut world.impulse_joints,
            )
            .joints
            .iter()
            .map(|j| j.joint)
            .collect(),
        Joints::Multibody => {
            robot.insert_using_multibody_joints(
                &mut world.bodies,
                &mut world.colliders,
                &mut world.multibody_joints,
                &mut world.impulse_joints,
                MjcfMultibodyOptions::empty(),
            );
            Vec::new()
        }
    };
    mujoco_contact_rule(&mut world.colliders);
    Ok(Probe {
        world,
        impulse_joints,
    })
}

impl Probe {
    /// The largest distance between an impulse joint's anchors on its two bodies (0 for
    /// multibody joints, which cannot separate).
    fn joint_separation(&self) -> f32 {
        self.impulse_joints
            .iter()
            .filter_map(|&h| self.world.impulse_joints.get(h))
            .map(|j| {
                let a1 = self.world.bodies[j.body1()].position() * j.data.local_frame1;
                let a2 = self.world.bodies[j.body2()].position() * j.data.local_frame2;
                (a1.translation - a2.translation).length()
            })
            .fold(0.0, f32::max)
    }

    fn lowest_z(&self) -> f32 {
        self.world
            .colliders
            .iter()
            .filter(|(_, c)| c.shape().as_halfspace().is_none())
            .map(|(_, c)| c.compute_aabb().mins.z)
            .fold(f32::MAX, f32::min)
    }
}

fn main() -> Result<(), String> {
    let dir = std::env::args().nth(1).ok_or(
        "usage: joint_kinds DIR (holding gymnasium's ant.xml, half_cheetah.xml, humanoid.xml)",
    )?;
    println!(
        "model         joints    iterations  steps/s  worst joint separation (m)  lowest z (m)"
    );
    for name in ["ant", "half_cheetah", "humanoid"] {
        let path = format!("{dir}/{name}.xml");
        for (joints, iterations) in [
            (Joints::Multibody, 1),
            (Joints::Impulse, 1),
            (Joints::Impulse, 4),
        ] {
            let mut p = load(&path, joints, iterations)?;
            let mut separation = 0.0f32;
            for _ in 0..SETTLE {
                p.world.step();
                separation = separation.max(p.joint_separation());
            }
            let start = Instant::now();
            for i in 0..TIMED {
                p.world.step();
                // Measured on a sample of the steps, so that the timing is the step's.
                if i % 100 == 0 {
                    separation = separation.max(p.joint_separation());
                }
            }
            let rate = TIMED as f64 / start.elapsed().as_secs_f64();
            let kind = match joints {
                Joints::Multibody => "multibody",
                Joints::Impulse => "impulse",
            };
            println!(
                "{name:<13} {kind:<9} {iterations:>10} {rate:>8.0} {separation:>27.4} {:>13.4}",
                p.lowest_z()
            );
        }
    }
    Ok(())
}
