//! The robots of the locomotion tasks: MJCF files under `engine/robots/`, compiled into
//! the binary and loaded through the same path as a user's model (checked, parsed by
//! rapier3d-mjcf), once per process. [`super::legged::Rig`] reads its limbs and servos
//! from the loaded model.

use std::path::Path;
use std::sync::{Arc, OnceLock};

use super::legged::standing_height;
use crate::model::{Model, ModelFiles, ModelLimits};

/// One of the catalog's robot files.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Robot {
    /// 12 joints, feet 20 cm apart across (ant_dribble).
    Quadruped,
    /// The quadruped with its feet 6 cm apart, to stand on a 0.1 m beam (ant_beam).
    QuadrupedBeam,
    /// The quadruped with a passive pole on its back (ant_ball_pole).
    QuadrupedPole,
    /// 8 joints, box feet, facing +z (biped_tightrope).
    Biped,
    /// MuJoCo's half-cheetah, planar (cheetah_flip).
    Cheetah,
}

impl Robot {
    pub const ALL: [Robot; 5] = [
        Robot::Quadruped,
        Robot::QuadrupedBeam,
        Robot::QuadrupedPole,
        Robot::Biped,
        Robot::Cheetah,
    ];

    /// The file's name and text.
    pub fn file(self) -> (&'static str, &'static str) {
        match self {
            Robot::Quadruped => ("quadruped.xml", include_str!("../../robots/quadruped.xml")),
            Robot::QuadrupedBeam => (
                "quadruped_beam.xml",
                include_str!("../../robots/quadruped_beam.xml"),
            ),
            Robot::QuadrupedPole => (
                "quadruped_pole.xml",
                include_str!("../../robots/quadruped_pole.xml"),
            ),
            Robot::Biped => ("biped.xml", include_str!("../../robots/biped.xml")),
            Robot::Cheetah => ("cheetah.xml", include_str!("../../robots/cheetah.xml")),
        }
    }

    /// The loaded model, parsed on first use.
    pub fn model(self) -> Arc<Model> {
        static MODELS: [OnceLock<Arc<Model>>; Robot::ALL.len()] =
            [const { OnceLock::new() }; Robot::ALL.len()];
        MODELS[self as usize]
            .get_or_init(|| {
                let (name, text) = self.file();
                // The files name no meshes or includes, so nothing is read from disk.
                let files = ModelFiles::single(name, text).expect("a catalog robot's file");
                let model = Model::load(&files, Path::new("."), &ModelLimits::unlimited())
                    .unwrap_or_else(|e| panic!("{name} loads: {e}"));
                Arc::new(model)
            })
            .clone()
    }

    /// The robot's file with a floor plane under it (normal +y, the catalog's up; it touches
    /// the robot's contact geoms, in MuJoCo too) and its torso at the height where its
    /// feet touch the floor: what the side-by-side with MuJoCo steps.
    pub fn on_a_floor(self) -> String {
        let (_, text) = self.file();
        let height = standing_height(&self.model(), 0.0, 0.0, |_, _| 0.0);
        text.replacen(
            "<worldbody>",
            "<worldbody>\n    <geom name=\"floor\" type=\"plane\" size=\"0 0 1\" zaxis=\"0 1 0\" contype=\"1\" conaffinity=\"1\"/>",
            1,
        )
        .replacen(
            "<body name=\"torso\">",
            &format!("<body name=\"torso\" pos=\"0 {height} 0\">"),
            1,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_robot_loads_with_the_mass_and_joints_it_states() {
        // (robot, total mass in kg as each file's header states it, hinge count)
        for (robot, mass, hinges) in [
            (Robot::Quadruped, 10.6, 12),
            (Robot::QuadrupedBeam, 10.6, 12),
            (Robot::QuadrupedPole, 11.1, 13),
            (Robot::Biped, 8.2, 8),
            (Robot::Cheetah, 14.0, 7),
        ] {
            let model = robot.model();
            let s = model.summary();
            assert!(
                (s.total_mass - mass).abs() < 1e-4,
                "{robot:?}: {}",
                s.total_mass
            );
            let n = s.joints.iter().filter(|j| j.kind == "hinge").count();
            assert_eq!(n, hinges, "{robot:?}");
            let on_a_floor = robot.on_a_floor();
            assert!(on_a_floor.contains("name=\"floor\""), "{robot:?}");
            assert!(
                on_a_floor.contains("<body name=\"torso\" pos="),
                "{robot:?}"
            );
        }
    }
}
