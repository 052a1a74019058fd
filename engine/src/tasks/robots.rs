//! The robots of the locomotion tasks, as data for [`super::legged::Rig`].
//!
//! Built poses are the standing poses: knees bent, so that every joint's range is centred
//! on where the neutral command holds it. Axes: x forward (the cheetah's and the
//! quadruped's), y up, z to the side.

use rapier3d::prelude::Vector;

use super::legged::{Limb, RobotSpec, Root, Shape};

fn capsule(x: f32, y: f32, z: f32, radius: f32) -> Shape {
    Shape::Capsule {
        end: Vector::new(x, y, z),
        radius,
    }
}

/// A 12-joint quadruped the size of a small dog (Unitree Go2's joint layout: hip roll,
/// hip pitch and knee per leg; 0.54 m long, 0.4 m tall, 10.6 kg), its feet `2 half_stance`
/// apart across: 5 cm to stand on a 0.1 m beam (the feet are 4 cm balls), 20 cm on the
/// ground.
pub fn quadruped(half_stance: f32) -> RobotSpec {
    let mut limbs = Vec::new();
    for (leg, x, z) in [
        ("fl", 0.22, half_stance),
        ("fr", 0.22, -half_stance),
        ("hl", -0.22, half_stance),
        ("hr", -0.22, -half_stance),
    ] {
        let roll = limbs.len();
        limbs.push(Limb {
            name: format!("{leg}_hip_roll"),
            parent: None,
            anchor: Vector::new(x, -0.05, z),
            axis: Vector::X,
            range: 0.5,
            shape: capsule(0.0, -0.03, 0.0, 0.03),
            mass: 0.3,
            max_torque: 20.0,
            contacts: false,
        });
        limbs.push(Limb {
            name: format!("{leg}_hip_pitch"),
            parent: Some(roll),
            anchor: Vector::new(0.0, -0.03, 0.0),
            axis: Vector::Z,
            range: 0.8,
            shape: capsule(0.05, -0.12, 0.0, 0.025),
            mass: 0.6,
            max_torque: 20.0,
            contacts: false,
        });
        limbs.push(Limb {
            name: format!("{leg}_knee"),
            parent: Some(roll + 1),
            anchor: Vector::new(0.05, -0.12, 0.0),
            axis: Vector::Z,
            range: 0.8,
            // Flat feet 4 cm across: on the 0.1 m beam, ball feet made the robot a
            // rigid body on two lines, and it tipped off within two seconds of standing.
            shape: Shape::Leg {
                end: Vector::new(-0.05, -0.12, 0.0),
                radius: 0.02,
                foot: Vector::new(0.03, 0.01, 0.02),
            },
            mass: 0.25,
            max_torque: 25.0,
            contacts: true,
        });
    }
    RobotSpec {
        torso_half: Vector::new(0.27, 0.05, half_stance.max(0.06)),
        torso_mass: 6.0,
        limbs,
        root: Root::Free,
        stiffness: 80.0,
        damping: 2.0,
        // Targets within half of each range (+-0.25 rad hip roll, +-0.4 rad pitch and
        // knee), as IsaacLab's 0.25 rad action scale for Go2: with full-range targets,
        // sigma = 1 at the start of training threw the robot off the beam or the ball
        // within a third of a second, and no agent learned to survive in 400k steps.
        action_fraction: 0.5,
    }
}

/// An 8-joint biped (hip roll, hip pitch, knee, ankle pitch per leg; 0.7 m tall, 8.2 kg)
/// facing +z, so that walking sideways is walking along x. Box feet.
pub fn biped() -> RobotSpec {
    let mut limbs = Vec::new();
    for (leg, x) in [("l", 0.07), ("r", -0.07)] {
        let roll = limbs.len();
        limbs.push(Limb {
            name: format!("{leg}_hip_roll"),
            parent: None,
            anchor: Vector::new(x, -0.12, 0.0),
            axis: Vector::Z,
            range: 0.5,
            shape: capsule(0.0, -0.03, 0.0, 0.03),
            mass: 0.2,
            max_torque: 25.0,
            contacts: false,
        });
        limbs.push(Limb {
            name: format!("{leg}_hip_pitch"),
            parent: Some(roll),
            anchor: Vector::new(0.0, -0.03, 0.0),
            axis: Vector::X,
            range: 0.8,
            shape: capsule(0.0, -0.2, 0.04, 0.03),
            mass: 0.8,
            max_torque: 25.0,
            contacts: false,
        });
        limbs.push(Limb {
            name: format!("{leg}_knee"),
            parent: Some(roll + 1),
            anchor: Vector::new(0.0, -0.2, 0.04),
            axis: Vector::X,
            range: 0.8,
            shape: capsule(0.0, -0.2, -0.04, 0.025),
            mass: 0.4,
            max_torque: 25.0,
            contacts: true,
        });
        limbs.push(Limb {
            name: format!("{leg}_ankle"),
            parent: Some(roll + 2),
            anchor: Vector::new(0.0, -0.2, -0.04),
            axis: Vector::X,
            range: 0.5,
            shape: Shape::Box {
                half: Vector::new(0.03, 0.015, 0.07),
                centre: Vector::new(0.0, -0.03, 0.02),
            },
            mass: 0.2,
            max_torque: 15.0,
            contacts: true,
        });
    }
    RobotSpec {
        torso_half: Vector::new(0.1, 0.12, 0.06),
        torso_mass: 5.0,
        limbs,
        root: Root::Free,
        stiffness: 40.0,
        damping: 1.0,
        // As the quadruped's: the bar is as easy to be thrown off as the beam.
        action_fraction: 0.5,
    }
}

/// MuJoCo's half-cheetah in the x-y plane: a 1 m torso and two 3-joint legs (thigh,
/// shin, foot), 14 kg, its torque limits MuJoCo's gears scaled by 0.5.
pub fn cheetah() -> RobotSpec {
    let limb =
        |name: &str, parent, anchor: Vector, range, end: Vector, mass, max_torque, contacts| Limb {
            name: name.into(),
            parent,
            anchor,
            axis: Vector::Z,
            range,
            shape: Shape::Capsule { end, radius: 0.046 },
            mass,
            max_torque,
            contacts,
        };
    let limbs = vec![
        limb(
            "bthigh",
            None,
            Vector::new(-0.5, 0.0, 0.0),
            0.8,
            Vector::new(0.1, -0.13, 0.0),
            1.5,
            60.0,
            false,
        ),
        limb(
            "bshin",
            Some(0),
            Vector::new(0.1, -0.13, 0.0),
            0.8,
            Vector::new(-0.14, -0.07, 0.0),
            1.6,
            45.0,
            true,
        ),
        limb(
            "bfoot",
            Some(1),
            Vector::new(-0.14, -0.07, 0.0),
            0.6,
            Vector::new(0.03, -0.09, 0.0),
            1.1,
            30.0,
            true,
        ),
        limb(
            "fthigh",
            None,
            Vector::new(0.5, 0.0, 0.0),
            0.8,
            Vector::new(-0.07, -0.12, 0.0),
            1.4,
            60.0,
            false,
        ),
        limb(
            "fshin",
            Some(3),
            Vector::new(-0.07, -0.12, 0.0),
            0.9,
            Vector::new(0.065, -0.09, 0.0),
            1.2,
            30.0,
            true,
        ),
        limb(
            "ffoot",
            Some(4),
            Vector::new(0.065, -0.09, 0.0),
            0.5,
            Vector::new(0.045, -0.07, 0.0),
            0.9,
            15.0,
            true,
        ),
    ];
    RobotSpec {
        torso_half: Vector::new(0.5, 0.046, 0.046),
        torso_mass: 6.3,
        limbs,
        root: Root::Planar,
        stiffness: 60.0,
        damping: 2.0,
        // A flip needs the whole range, and the planar cheetah cannot fall off anything.
        action_fraction: 1.0,
    }
}
