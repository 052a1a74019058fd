//! Robot models no one here wrote: gymnasium's MuJoCo locomotion files and dm_control's
//! quadruped, read from the Python packages that scripts/test installs in
//! `target/py-venv`, loaded through the engine's model path and compared with MuJoCo
//! itself on the same files.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Arc;

use engine::model::Model;
use engine::tasks::forward::ForwardParams;
use engine::tasks::velocity_tracking::VelocityTrackingParams;
use engine::tasks::{to_task_units, TaskSource};
use rand::{Rng, SeedableRng};

fn python() -> PathBuf {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("target/py-venv/bin/python");
    assert!(
        p.exists(),
        "{} is missing: scripts/test makes it (with mujoco, gymnasium and dm-control)",
        p.display()
    );
    p
}

/// Runs `code` in the test venv's Python and returns what it printed.
fn py(code: &str) -> String {
    let out = Command::new(python())
        .args(["-c", code])
        .output()
        .expect("python runs");
    assert!(
        out.status.success(),
        "python failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).expect("utf-8")
}

/// What `code` printed, a row of numbers per line.
fn py_rows(code: &str) -> Vec<Vec<f32>> {
    py(code)
        .lines()
        .map(|l| l.split_whitespace().map(|x| x.parse().unwrap()).collect())
        .collect()
}

/// gymnasium's MuJoCo assets directory (the v5 environments' files).
fn gymnasium_assets() -> PathBuf {
    PathBuf::from(
        py("import gymnasium, os; print(os.path.join(os.path.dirname(gymnasium.__file__), 'envs/mujoco/assets'))")
            .trim(),
    )
}

/// gymnasium v5's files for the five locomotion robots.
const GYMNASIUM: &[&str] = &[
    "ant.xml",
    "half_cheetah.xml",
    "hopper.xml",
    "walker2d_v5.xml",
    "humanoid.xml",
];

/// The model `path` describes, loaded as `gage model inspect` and `gage train --model`
/// load it.
fn load(path: &Path) -> anyhow::Result<Arc<Model>> {
    gage::model::load(path)
}

#[test]
fn gymnasiums_robots_load_with_mujocos_mass_and_degrees_of_freedom() {
    let assets = gymnasium_assets();
    // MuJoCo on the same files: nv and the sum of the bodies' masses.
    let script = format!(
        "import mujoco\nfor f in {GYMNASIUM:?}:\n    m = mujoco.MjModel.from_xml_path('{}/' + f)\n    print(f, m.nv, float(m.body_mass.sum()))",
        assets.display()
    );
    for line in py(&script).lines() {
        let mut parts = line.split_whitespace();
        let (file, nv, mass) = (
            parts.next().unwrap(),
            parts.next().unwrap().parse::<usize>().unwrap(),
            parts.next().unwrap().parse::<f32>().unwrap(),
        );
        let model = load(&assets.join(file)).unwrap_or_else(|e| panic!("{file}: {e}"));
        let s = model.summary();
        assert_eq!(s.dof, nv, "{file}: degrees of freedom");
        assert!(
            (s.total_mass - mass).abs() <= 1e-3 * mass,
            "{file}: total mass {} against MuJoCo's {mass}",
            s.total_mass
        );
        assert!(!s.actuators.is_empty(), "{file}");
        // No joint tied to another: MuJoCo's tendons here only measure (the humanoid's
        // two), and the loader's rigid coupling of a tendon's joints is undone.
        let world = model.instantiate();
        assert!(
            world
                .physics
                .multibody_joints
                .multibodies()
                .all(|mb| mb.couplings().is_empty()),
            "{file}: joints coupled"
        );
    }
}

#[test]
fn the_catalogs_robot_files_read_the_same_in_mujoco() {
    use engine::tasks::robots::Robot;
    for robot in Robot::ALL {
        let (file, text) = robot.file();
        let model = robot.model();
        let s = model.summary();
        // MuJoCo on the same text: nv, the bodies' masses, the timestep and gravity, then
        // each servo's kp, kv, torque limit and control range.
        let rows = py_rows(&format!(
            "import mujoco\nm = mujoco.MjModel.from_xml_string({text:?})\nprint(m.nv, float(m.body_mass.sum()), m.opt.timestep, *m.opt.gravity)\nfor i in range(m.nu):\n    print(m.actuator_gainprm[i, 0], -m.actuator_biasprm[i, 2], m.actuator_forcerange[i, 1], *m.actuator_ctrlrange[i])"
        ));
        let head = &rows[0];
        assert_eq!(s.dof, head[0] as usize, "{file}: degrees of freedom");
        assert!(
            (s.total_mass - head[1]).abs() < 1e-4,
            "{file}: mass {} against {}",
            s.total_mass,
            head[1]
        );
        assert_eq!(s.timestep, head[2], "{file}");
        assert_eq!(s.gravity.to_vec(), head[3..6].to_vec(), "{file}");
        let servos = &rows[1..];
        assert_eq!(servos.len(), s.actuators.len(), "{file}");
        for ((row, binding), summary) in servos
            .iter()
            .zip(&model.robot().actuators)
            .zip(&s.actuators)
        {
            let a = &binding.actuator;
            let ours = [
                a.kp.unwrap_or(1.0) as f32,
                a.kv.unwrap_or(0.0) as f32,
                a.force_range.map_or(f32::INFINITY, |r| r[1] as f32),
                summary.ctrl_range[0],
                summary.ctrl_range[1],
            ];
            assert_eq!(row, &ours.to_vec(), "{file}: {}", summary.name);
        }
    }
}

#[test]
fn the_catalogs_quadruped_and_cheetah_stand_on_a_floor_in_both_engines_as_the_side_by_side_steps_them(
) {
    use engine::tasks::robots::Robot;
    // The biped is left out: under zero control it falls over in both engines (to 0.37 m
    // here, 0.06 m in MuJoCo after 3 s): standing on two feet takes balance.
    for robot in [Robot::Quadruped, Robot::Cheetah] {
        let text = robot.on_a_floor();
        let file = robot.file().0;
        // Zero control for 3 s: the servos hold the built pose. MuJoCo's quadruped patters
        // on its feet (no contact at some steps), so its contacts are counted over the
        // last second, not at the last step alone.
        let mujoco = py_rows(&format!(
            "import mujoco\nm = mujoco.MjModel.from_xml_string({text:?})\nd = mujoco.MjData(m)\nmujoco.mj_forward(m, d)\nprint(d.xpos[1][1])\nmost = 0\nfor t in range(300):\n    mujoco.mj_step(m, d)\n    most = max(most, d.ncon) if t >= 200 else 0\nprint(d.xpos[1][1], most)"
        ));
        let (start, theirs, contacts) = (mujoco[0][0], mujoco[1][0], mujoco[1][1]);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(file);
        std::fs::write(&path, &text).unwrap();
        let model = load(&path).unwrap();
        let mut ours = engine::tasks::model_robot::ModelRobot::new(&model, None);
        ours.drive(&vec![0.0; model.summary().actuators.len()]);
        ours.step(300);
        let ours = ours.torso_pose().translation.y;
        println!("{file}: torso from {start:.3} m to {ours:.3} m here, {theirs:.3} m in MuJoCo (up to {contacts} contacts in its last second)");
        assert!(contacts > 0.0, "{file}: MuJoCo's robot touches nothing");
        for (who, y) in [("ours", ours), ("MuJoCo's", theirs)] {
            assert!(
                (y - start).abs() < 0.05,
                "{file}: {who} torso from {start} to {y}"
            );
        }
    }
}

/// `forward` over `model` for open-loop comparisons with MuJoCo: no reset noise, no
/// termination, `frame_skip` physics steps per control step; reset once.
fn open_loop_task(
    model: Arc<Model>,
    frame_skip: usize,
) -> (engine::tasks::TaskInfo, Box<dyn engine::tasks::Task>) {
    let params = ForwardParams {
        frame_skip,
        reset_noise: 0.0,
        terminate_when_unhealthy: false,
        ..ForwardParams::default()
    };
    let source = TaskSource::forward(model, params);
    let info = source.info().clone();
    let mut task = source.make();
    task.reset(&mut rand_pcg::Pcg64::seed_from_u64(1));
    (info, task)
}

#[test]
fn the_robots_damp_their_joints_as_mujoco_does() {
    use engine::tasks::robots::Robot;
    let assets = gymnasium_assets();
    let mut files: Vec<PathBuf> = GYMNASIUM.iter().map(|f| assets.join(f)).collect();
    files.push(dm_control_suite().join("quadruped.xml"));
    let dir = tempfile::tempdir().unwrap();
    for robot in [Robot::Quadruped, Robot::Biped, Robot::Cheetah] {
        let path = dir.path().join(robot.file().0);
        std::fs::write(&path, robot.on_a_floor()).unwrap();
        files.push(path);
    }
    // MuJoCo's damping and armature of every DoF, sorted, as rapier orders a multibody's
    // DoFs its own way: a value missing, extra or wrong shows (rapier's own 0.1 on the
    // ant's root did); a right value on another DoF of equal count would not.
    let script = format!(
        "import mujoco\nfor f in {:?}:\n    m = mujoco.MjModel.from_xml_path(f)\n    print(' '.join(str(v) for v in sorted(m.dof_damping)))\n    print(' '.join(str(v) for v in sorted(m.dof_armature)))",
        files.iter().map(|f| f.display().to_string()).collect::<Vec<_>>()
    );
    let mujoco = py_rows(&script);
    for (path, expected) in files.iter().zip(mujoco.chunks(2)) {
        let file = path.file_name().unwrap().to_string_lossy();
        let mut instance = load(path).unwrap().instantiate();
        // A multibody's root DoFs are counted once the first step has settled its links.
        instance.step();
        // A free body that is no multibody's (dm_control's ball) is a rigid body of
        // rapier's, its six DoFs damped by its own linear and angular damping.
        let physics = &instance.physics;
        let lone: Vec<&rapier3d::dynamics::RigidBody> = physics
            .bodies
            .iter()
            .filter(|(h, b)| {
                b.is_dynamic() && physics.multibody_joints.rigid_body_link(*h).is_none()
            })
            .map(|(_, b)| b)
            .collect();
        let sorted =
            |of: fn(&rapier3d::dynamics::Multibody) -> &[f32],
             lone_dofs: &dyn Fn(&rapier3d::dynamics::RigidBody) -> [f32; 6]| {
                let mut v: Vec<f32> = physics
                    .multibody_joints
                    .multibodies()
                    .flat_map(|mb| of(mb).to_vec())
                    .chain(lone.iter().flat_map(|b| lone_dofs(b)))
                    .collect();
                v.sort_by(f32::total_cmp);
                v
            };
        let damping = sorted(|mb| mb.damping().as_slice(), &|b| {
            let (l, a) = (b.linear_damping(), b.angular_damping());
            [l, l, l, a, a, a]
        });
        let armature = sorted(|mb| mb.armature().as_slice(), &|_| [0.0; 6]);
        for (what, ours, theirs) in [
            ("damping", &damping, &expected[0]),
            ("armature", &armature, &expected[1]),
        ] {
            assert_eq!(ours.len(), theirs.len(), "{file}: {what} of {ours:?}");
            assert!(
                ours.iter()
                    .zip(theirs)
                    .all(|(a, b)| (a - b).abs() <= 1e-5 * b.abs().max(1.0)),
                "{file}: {what} {ours:?} against MuJoCo's {theirs:?}"
            );
        }
    }
}

/// Zeroed observation, reward-term and episode-metric buffers for `info`'s task.
fn scratch(info: &engine::tasks::TaskInfo) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    (
        vec![0.0; info.obs_dim()],
        vec![0.0; info.reward_terms.len()],
        vec![0.0; info.episode_metrics.len()],
    )
}

/// `tests/fixtures/servos.xml`: a filtered servo on a hinge, and one on a tendon.
fn servos_fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/servos.xml")
}

/// A variant `xml` of the servos fixture, loaded.
fn load_servos(xml: &str) -> Arc<Model> {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("servos.xml");
    std::fs::write(&path, xml).unwrap();
    load(&path).unwrap()
}

/// The observed value named `name` (a hinge's or slide's position, under `forward`).
fn observed(info: &engine::tasks::TaskInfo, obs: &[f32], name: &str) -> f32 {
    obs[info
        .observations
        .iter()
        .position(|o| o.name == name)
        .unwrap()]
}

/// dm_control's suite directory, with the quadruped and the files it includes.
fn dm_control_suite() -> PathBuf {
    PathBuf::from(
        py("import dm_control, os; print(os.path.join(os.path.dirname(dm_control.__file__), 'suite'))")
            .trim(),
    )
}

/// The quadruped's legs, as its tendons and joints name them.
const LEGS: [&str; 4] = ["front_left", "front_right", "back_right", "back_left"];

#[test]
fn dm_controls_quadruped_loads_with_mujocos_mass_and_degrees_of_freedom() {
    // Its legs are driven through fixed tendons (lift, extend) by filtered affine servos,
    // and each leg's pitch, knee and ankle are held together by a tendon equality; its
    // torso is an ellipsoid, whose mass the loader's icosahedron would give as 61 %.
    let file = dm_control_suite().join("quadruped.xml");
    let line = py(&format!(
        "import mujoco\nm = mujoco.MjModel.from_xml_path('{}')\nprint(m.nv, float(m.body_mass.sum()))",
        file.display()
    ));
    let mut parts = line.split_whitespace();
    let nv: usize = parts.next().unwrap().parse().unwrap();
    let mass: f32 = parts.next().unwrap().parse().unwrap();
    let model = load(&file).unwrap();
    let s = model.summary();
    assert_eq!(s.dof, nv);
    assert!(
        (s.total_mass - mass).abs() <= 1e-3 * mass,
        "total mass {} against MuJoCo's {mass}",
        s.total_mass
    );
    let tendons = s
        .actuators
        .iter()
        .filter(|a| a.transmission == "tendon")
        .count();
    assert_eq!((s.actuators.len(), tendons), (12, 8));
    assert_eq!(model.tendons().equalities.len(), 4);
}

#[test]
fn dm_controls_quadruped_follows_mujocos_servos_and_keeps_its_legs_coupled() {
    // Constant controls for 0.5 s (20 control steps of 5 physics steps): each leg's yaw,
    // lift and extend servos pull it to a pose as the robot drops from its built pose onto
    // the floor. The servos' tendon lengths are compared with MuJoCo's on the same file,
    // and the coupling's residual with MuJoCo's. Later the file's ball, dropped from 3 m,
    // lands on the torso (at 0.6 s) and stays there in MuJoCo, balanced by the symmetry
    // of its legs, which rapier's sequential solver does not keep to the digit.
    const STEPS: usize = 20;
    let file = dm_control_suite().join("quadruped.xml");
    let ctrl = [0.2f32, 0.4, -0.3];
    let mujoco: Vec<f32> = py(&format!(
        "import mujoco\nm = mujoco.MjModel.from_xml_path('{}')\nd = mujoco.MjData(m)\nd.ctrl[:] = {:?} * 4\nworst = 0.0\nfor _ in range({}):\n    mujoco.mj_step(m, d)\n    worst = max(worst, max(abs(x) for x in d.ten_length[:4]))\nprint(' '.join(str(x) for x in d.ten_length), worst / 0.333)",
        file.display(),
        ctrl.to_vec(),
        5 * STEPS
    ))
    .split_whitespace()
    .map(|x| x.parse().unwrap())
    .collect();
    // The couplings' largest residual, as pitch + knee + ankle (its tendon over 0.333).
    let mujoco_coupling = mujoco[12];
    let model = load(&file).unwrap();
    let (info, mut task) = open_loop_task(model.clone(), 5);
    let action: Vec<f32> = (0..info.action_dim()).map(|j| ctrl[j % 3]).collect();
    let policy: Vec<f32> = vec![0.0; info.action_dim()];
    let (mut obs, mut terms, mut metrics) = scratch(&info);
    let mut coupling = 0.0f32;
    let q = |obs: &[f32], joint: &str| observed(&info, obs, joint);
    for _ in 0..STEPS {
        task.step(&action, &policy, &mut terms, &mut metrics);
        task.observe(&mut obs);
        for leg in LEGS {
            let sum = q(&obs, &format!("pitch_{leg}"))
                + q(&obs, &format!("knee_{leg}"))
                + q(&obs, &format!("ankle_{leg}"));
            coupling = coupling.max(sum.abs());
        }
    }
    // MuJoCo's tendon order: the four couplings, then extend and lift per leg.
    let mut worst = 0.0f32;
    for (k, leg) in LEGS.iter().enumerate() {
        let (p, kn, a) = (
            q(&obs, &format!("pitch_{leg}")),
            q(&obs, &format!("knee_{leg}")),
            q(&obs, &format!("ankle_{leg}")),
        );
        let extend = 0.25 * p - 0.5 * kn + 0.25 * a;
        let lift = 0.5 * p - 0.5 * a;
        let (m_extend, m_lift) = (mujoco[4 + 2 * k], mujoco[5 + 2 * k]);
        println!(
            "{leg}: extend {extend:.3} (MuJoCo {m_extend:.3}), lift {lift:.3} (MuJoCo {m_lift:.3})"
        );
        worst = worst
            .max((extend - m_extend).abs())
            .max((lift - m_lift).abs());
    }
    println!(
        "worst tendon difference {worst:.3}, worst coupling residual {coupling:.4} rad (MuJoCo's {mujoco_coupling:.4})"
    );
    assert!(
        coupling <= mujoco_coupling,
        "a leg's pitch + knee + ankle reached {coupling} rad, MuJoCo's {mujoco_coupling}"
    );
    assert!(
        worst < 0.05,
        "a tendon's length differs from MuJoCo's by {worst}"
    );
}

#[test]
fn filtered_servos_on_a_joint_and_on_a_tendon_follow_mujocos_time_course() {
    // `tests/fixtures/servos.xml`: the quadruped's kind of actuator, alone. Constant
    // controls 0.5 (the shoulder's servo) and 0.3 (a tendon over hip and knee, 0.5 hip -
    // 0.5 knee), 100 physics steps; the servos' lengths every 5 steps, against MuJoCo's.
    let file = servos_fixture();
    let mujoco: Vec<Vec<f32>> = py_rows(&format!(
        "import mujoco\nm = mujoco.MjModel.from_xml_path('{}')\nd = mujoco.MjData(m)\nd.ctrl[:] = [0.5, 0.3]\nfor i in range(100):\n    mujoco.mj_step(m, d)\n    if i % 5 == 4:\n        print(d.qpos[0], d.ten_length[0])",
        file.display()
    ));
    let model = load(&file).unwrap();
    let (info, mut task) = open_loop_task(model, 5);
    let q = |obs: &[f32], joint: &str| observed(&info, obs, joint);
    let (mut obs, mut terms, mut metrics) = scratch(&info);
    let mut worst = 0.0f32;
    for m in &mujoco {
        task.step(&[0.5, 0.3], &[0.0, 0.0], &mut terms, &mut metrics);
        task.observe(&mut obs);
        let shoulder = q(&obs, "shoulder");
        let extend = 0.5 * q(&obs, "hip") - 0.5 * q(&obs, "knee");
        println!(
            "shoulder {shoulder:.4} (MuJoCo {:.4}), extend {extend:.4} (MuJoCo {:.4})",
            m[0], m[1]
        );
        worst = worst
            .max((shoulder - m[0]).abs())
            .max((extend - m[1]).abs());
    }
    // Both rise over about 0.3 s, the filter's 0.1 s and the damping's.
    assert!(
        worst < 0.02,
        "a servo's length differs from MuJoCo's by {worst}"
    );
}

#[test]
fn a_tendon_that_only_measures_leaves_the_servos_of_its_joints_alone() {
    // The servos fixture with its tendon over the driven shoulder too and no actuator on
    // it: the shoulder's filtered servo moves it as without the tendon.
    let xml = std::fs::read_to_string(servos_fixture())
        .unwrap()
        .replace("<general name=\"extend\" tendon=\"extend\"/>", "");
    let measuring = xml.replace(
        "<joint joint=\"hip\" coef=\"0.5\"/>",
        "<joint joint=\"shoulder\" coef=\"1\"/>\n      <joint joint=\"hip\" coef=\"0.5\"/>",
    );
    let shoulder_after = |xml: &str| {
        let (info, mut task) = open_loop_task(load_servos(xml), 5);
        let (mut obs, mut terms, mut metrics) = scratch(&info);
        for _ in 0..10 {
            task.step(&[0.5], &[0.0], &mut terms, &mut metrics);
        }
        task.observe(&mut obs);
        observed(&info, &obs, "shoulder")
    };
    let (alone, measured) = (shoulder_after(&xml), shoulder_after(&measuring));
    assert!(alone > 0.3, "the servo did not move the shoulder: {alone}");
    assert_eq!(alone, measured);
}

#[test]
fn velocity_tracking_sets_its_servos_targets_past_the_models_activation_filters() {
    // The servos fixture's shoulder alone, with its `filter` dynamics and without: under
    // `velocity_tracking`, whose servos take the policy's targets directly, the arm moves
    // the same in both (through the filter, it would lag by the filter's 0.1 s).
    let file = servos_fixture();
    let xml = std::fs::read_to_string(&file)
        .unwrap()
        .replace("<general name=\"extend\" tendon=\"extend\"/>", "")
        // Torque enough (the servo's cap is ctrl range times gear) that the servo does not
        // saturate, so that a filtered target would move the arm less.
        .replace("joint=\"shoulder\"/>", "joint=\"shoulder\" gear=\"100\"/>");
    let shoulder_after = |xml: &str| {
        let source =
            TaskSource::velocity_tracking(load_servos(xml), VelocityTrackingParams::default());
        let info = source.info().clone();
        let mut task = source.make();
        task.reset(&mut rand_pcg::Pcg64::seed_from_u64(1));
        let (mut obs, mut terms, mut metrics) = scratch(&info);
        let (policy, action) = random_action(&info, &mut rand_pcg::Pcg64::seed_from_u64(3), 1.0);
        for _ in 0..3 {
            task.step(&action, &policy, &mut terms, &mut metrics);
        }
        task.observe(&mut obs);
        obs
    };
    let filtered = shoulder_after(&xml);
    let direct = shoulder_after(&xml.replace(" dyntype=\"filter\" dynprm=\".1\"", ""));
    assert_eq!(filtered, direct);
}

/// A uniformly random action within `+-half` in policy units: the policy output and the
/// same action in the task's units.
fn random_action(
    info: &engine::tasks::TaskInfo,
    rng: &mut impl Rng,
    half: f32,
) -> (Vec<f32>, Vec<f32>) {
    let policy: Vec<f32> = (0..info.action_dim())
        .map(|_| rng.random_range(-half..=half))
        .collect();
    let action = policy
        .iter()
        .enumerate()
        .map(|(j, &p)| to_task_units(p, info.action_bounds(j)))
        .collect();
    (policy, action)
}

/// Every control at its range's middle: the policy's output 0, and the action it maps to.
fn middle_controls(info: &engine::tasks::TaskInfo) -> (Vec<f32>, Vec<f32>) {
    let action = (0..info.action_dim())
        .map(|j| to_task_units(0.0, info.action_bounds(j)))
        .collect();
    (vec![0.0; info.action_dim()], action)
}

/// MuJoCo on `file` under uniformly random controls for 1,000 control steps of 5
/// physics steps: the most any limited hinge or slide passed its range by (rad or m).
fn mujoco_limit_violation(file: &Path) -> f32 {
    let script = format!(
        "import mujoco, numpy as np\nrng = np.random.default_rng(7)\nm = mujoco.MjModel.from_xml_path('{}')\nd = mujoco.MjData(m)\nlim = [j for j in range(m.njnt) if m.jnt_limited[j] and m.jnt_type[j] in (2, 3)]\nworst = 0.0\nfor _ in range(1000):\n    d.ctrl[:] = rng.uniform(m.actuator_ctrlrange[:, 0], m.actuator_ctrlrange[:, 1])\n    for _ in range(5):\n        mujoco.mj_step(m, d)\n    for j in lim:\n        q = d.qpos[m.jnt_qposadr[j]]\n        lo, hi = m.jnt_range[j]\n        worst = max(worst, lo - q, q - hi)\nprint(worst)",
        file.display()
    );
    py(&script).trim().parse().unwrap()
}

#[test]
fn gymnasiums_robots_and_dm_controls_quadruped_step_stably_under_random_actions() {
    let assets = gymnasium_assets();
    let mut files: Vec<PathBuf> = GYMNASIUM.iter().map(|f| assets.join(f)).collect();
    files.push(dm_control_suite().join("quadruped.xml"));
    for path in &files {
        let file = path.file_name().unwrap().to_string_lossy();
        let model = load(path).unwrap();
        // A height rule that only the floor can keep: the torso's centre above the ground.
        let params = ForwardParams {
            healthy_z: Some([0.0, 100.0]),
            terminate_when_unhealthy: false,
            ..ForwardParams::default()
        };
        let source = TaskSource::forward(model.clone(), params);
        let info = source.info().clone();
        let mut task = source.make();
        let mut rng = rand_pcg::Pcg64::seed_from_u64(7);
        task.reset(&mut rng);
        let ranges: Vec<(usize, [f32; 2])> = model
            .summary()
            .joints
            .iter()
            .filter_map(|j| {
                let range = j.range?;
                let name = j.name.as_deref()?;
                let k = info.observations.iter().position(|o| o.name == name)?;
                Some((k, range))
            })
            .collect();
        assert!(!ranges.is_empty(), "{file}: no limited joint observed");
        let (mut obs, mut terms, mut metrics) = scratch(&info);
        let mut worst = 0.0f32;
        for _ in 0..1000 {
            let (policy, action) = random_action(&info, &mut rng, 1.0);
            let step = task.step(&action, &policy, &mut terms, &mut metrics);
            task.observe(&mut obs);
            assert!(
                terms.iter().chain(&metrics).all(|v| v.is_finite()),
                "{file}: {terms:?}"
            );
            assert_eq!(terms[1], 1.0, "{file}: the torso went through the floor");
            for &(k, [lo, hi]) in &ranges {
                worst = worst.max(lo - obs[k]).max(obs[k] - hi);
            }
            // Without termination on health, only a non-finite state ends an episode.
            assert!(!step.terminated, "{file}: the state became non-finite");
        }
        // Limits are constraints solved with the contacts: a joint driven at full torque
        // into its stop passes it a little, in rapier (0.12 rad at most on these files
        // with one solver iteration per step, 0.03 with four) as in MuJoCo, whose soft
        // limits give way more (0.10-0.63 rad).
        let mujoco = mujoco_limit_violation(path);
        println!("{file}: worst limit violation {worst:.3} rad, MuJoCo's {mujoco:.3} rad");
        assert!(
            worst <= mujoco,
            "{file}: a joint passed its limit by {worst} rad, MuJoCo's by {mujoco} rad"
        );
    }
}

#[test]
fn gymnasiums_ant_stands_on_velocity_tracking_servos_and_sinks_without_them() {
    let model = load(&gymnasium_assets().join("ant.xml")).unwrap();
    let params = VelocityTrackingParams {
        reset_noise: 0.0,
        ..VelocityTrackingParams::default()
    };
    let source = TaskSource::velocity_tracking(model.clone(), params);
    let info = source.info().clone();
    assert_eq!(info.action_dim(), 8);
    // The ant's ankles are limited to [30, 70] degrees: the targets stay in the range.
    let ankle = model
        .summary()
        .actuators
        .iter()
        .position(|a| a.joint == "ankle_1")
        .unwrap();
    let (lo, hi) = info.action_bounds(ankle);
    assert!((lo - 30f32.to_radians()).abs() < 1e-4 && (hi - 70f32.to_radians()).abs() < 1e-4);
    let torso_height = |task: &dyn engine::tasks::Task| {
        task.physics()
            .bodies
            .iter()
            .map(|(_, b)| b.translation().z)
            .fold(f32::MIN, f32::max)
    };
    // Every target at its range's middle: the servos hold the ant up on its legs for the
    // whole 10 s, the base never touching the floor.
    let mut task = source.make();
    task.reset(&mut rand_pcg::Pcg64::seed_from_u64(1));
    let mut terms = vec![0.0; info.reward_terms.len()];
    let (policy, action) = middle_controls(&info);
    for i in 0..250 {
        let step = task.step(&action, &policy, &mut terms, &mut []);
        assert!(!step.terminated, "the base touched the floor at step {i}");
    }
    // The torso is a sphere of 0.25 m: touching the floor below that.
    let standing = torso_height(task.as_ref());
    assert!(standing > 0.27, "torso at {standing} m");
    // The same ant with no force in its joints sinks until its ankles sit on their 30
    // degree stops: the servos above were holding it higher.
    let limp = VelocityTrackingParams {
        reset_noise: 0.0,
        stiffness: 1e-6,
        damping: 0.0,
        ..VelocityTrackingParams::default()
    };
    let source = TaskSource::velocity_tracking(model, limp);
    let mut task = source.make();
    task.reset(&mut rand_pcg::Pcg64::seed_from_u64(1));
    for _ in 0..250 {
        task.step(&action, &policy, &mut terms, &mut []);
    }
    let sunk = torso_height(task.as_ref());
    println!("torso height: {standing} m on servos, {sunk} m limp");
    assert!(
        standing > sunk + 0.05,
        "{standing} m on servos, {sunk} m limp"
    );
}

/// The open-loop controls of the hopper trajectory test: every actuator a sine of its own
/// phase, half the control range, for `STEPS` control steps.
const OPEN_LOOP: &str = "[[0.5 * np.sin(0.15 * t + j) for j in range(m.nu)] for t in range(STEPS)]";

#[test]
fn gymnasiums_hopper_follows_mujocos_trajectory_under_the_same_open_loop_controls() {
    // 60 control steps of 4 physics steps (0.48 s): the hopper stands on its foot and
    // pitches back 1.7 rad as it falls, its foot on the floor throughout. Later the two
    // drift apart as any two integrators of a fall do (0.16 rad by step 87).
    const STEPS: usize = 60;
    let file = gymnasium_assets().join("hopper.xml");
    let mujoco: Vec<Vec<f32>> = py_rows(&format!(
        "import mujoco, numpy as np\nSTEPS = {STEPS}\nm = mujoco.MjModel.from_xml_path('{}')\nd = mujoco.MjData(m)\nfor t, u in enumerate({OPEN_LOOP}):\n    d.ctrl[:] = u\n    for _ in range(4):\n        mujoco.mj_step(m, d)\n    print(' '.join(str(q) for q in d.qpos))",
        file.display()
    ));
    assert_eq!(mujoco.len(), STEPS);
    let model = load(&file).unwrap();
    let (info, mut task) = open_loop_task(model, 4);
    let mut obs = vec![0.0; info.obs_dim()];
    let mut terms = vec![0.0; info.reward_terms.len()];
    let mut distance = [0.0];
    // The observation starts with qpos without the root's x: rootz, rooty, thigh, leg,
    // foot; x is the sum of the steps' distances.
    let (mut x, mut worst) = (0.0f32, (0.0f32, 0, 0));
    for (t, mujoco_qpos) in mujoco.iter().enumerate() {
        let policy: Vec<f32> = (0..info.action_dim())
            .map(|j| 0.5 * (0.15 * t as f32 + j as f32).sin())
            .collect();
        let action: Vec<f32> = (0..info.action_dim())
            .map(|j| to_task_units(policy[j], info.action_bounds(j)))
            .collect();
        task.step(&action, &policy, &mut terms, &mut distance);
        task.observe(&mut obs);
        x += distance[0];
        for (k, &q) in std::iter::once(&x).chain(&obs[..5]).enumerate() {
            let error = (q - mujoco_qpos[k]).abs();
            if error > worst.0 {
                worst = (error, t, k);
            }
        }
    }
    // Seen: x within 0.03 m, the height within 0.06 m, the pitch, thigh and leg within
    // 0.08 rad; the foot's hinge differs the most, 0.07-0.12 rad while it presses on the
    // floor (control steps 23-51): MuJoCo's soft contact lets the foot sink and turn
    // where rapier's holds it.
    let (error, t, k) = worst;
    println!("hopper against MuJoCo: worst difference {error:.3} (qpos {k}, control step {t})");
    assert!(
        error < 0.15,
        "qpos {k} differs from MuJoCo's by {error} at control step {t}"
    );
}

#[test]
fn gymnasiums_ant_at_rest_bears_its_weight_in_its_contact_wrenches_as_in_mujoco() {
    let file = gymnasium_assets().join("ant.xml");
    // MuJoCo's `cfrc_ext` after 500 physics steps at rest (gymnasium's Ant-v5 reads it
    // after `mj_rnePostConstraint`), the world body left out as Ant-v5 leaves it out.
    let mujoco: Vec<f32> = py(&format!(
        "import mujoco\nm = mujoco.MjModel.from_xml_path('{}')\nd = mujoco.MjData(m)\nfor _ in range(500):\n    mujoco.mj_step(m, d)\nmujoco.mj_rnePostConstraint(m, d)\nprint(' '.join(str(v) for v in d.cfrc_ext[1:].flatten()))\nprint(float(m.body_mass.sum()) * 9.81)",
        file.display()
    ))
    .split_whitespace()
    .map(|v| v.parse().unwrap())
    .collect();
    let (mujoco, weight) = (&mujoco[..mujoco.len() - 1], mujoco[mujoco.len() - 1]);
    let model = load(&file).unwrap();
    let bodies = model.summary().bodies.len();
    assert_eq!(mujoco.len(), 6 * bodies);
    let rest = |range: [f32; 2]| {
        let params = ForwardParams {
            reset_noise: 0.0,
            terminate_when_unhealthy: false,
            contact_force_range: Some(range),
            ..ForwardParams::default()
        };
        let source = TaskSource::forward(model.clone(), params);
        let info = source.info().clone();
        let mut task = source.make();
        task.reset(&mut rand_pcg::Pcg64::seed_from_u64(1));
        let mut terms = vec![0.0; info.reward_terms.len()];
        let (policy, action) = middle_controls(&info);
        let contact = info
            .reward_terms
            .iter()
            .position(|t| t.name == "contact")
            .unwrap();
        let mut obs = vec![0.0; info.obs_dim()];
        let (mut mean, mut cost) = (vec![0.0; 6 * bodies], Vec::new());
        for i in 0..200 {
            task.step(&action, &policy, &mut terms, &mut [0.0]);
            task.observe(&mut obs);
            let wrenches = &obs[obs.len() - 6 * bodies..];
            if i >= 100 {
                for (m, w) in mean.iter_mut().zip(wrenches) {
                    *m += w / 100.0;
                }
            }
            cost.push((terms[contact], wrenches.to_vec()));
        }
        (mean, cost)
    };
    // Unclipped, averaged over the last 100 of 200 control steps: the floor holds the ant
    // up by its weight, as in MuJoCo, with nothing sideways and no net torque about the
    // centre of mass (gravity acts there). Seen: 8.932 N up against 8.936 N of weight,
    // 0.013 N sideways, 0.006 N m. A single step's wrenches are not as balanced (0.9 N
    // sideways): one solver iteration per step leaves the limp ant's feet jittering (its
    // fastest body at 5 cm/s), where MuJoCo's solver iterates to its tolerance.
    let (wrenches, _) = rest([-1e6, 1e6]);
    let total = |c: usize| wrenches.chunks(6).map(|w| w[c]).sum::<f32>();
    println!(
        "ant at rest: contact force {:.3} N up (weight {weight:.3} N), sideways ({:.3}, {:.3}) N, net torque ({:.3}, {:.3}, {:.3}) N m",
        total(5),
        total(3),
        total(4),
        total(0),
        total(1),
        total(2)
    );
    assert!(
        (total(5) - weight).abs() < 0.01 * weight,
        "{} N, weight {weight} N",
        total(5)
    );
    for c in 0..5 {
        assert!(
            total(c).abs() < 0.01 * weight,
            "component {c}: {}",
            total(c)
        );
    }
    // Each foot bears about a quarter of the weight, as in MuJoCo (seen: 2.03-2.43 N
    // against 2.23 N each: four feet on a plane share even the weight in a way statics
    // alone does not set, and MuJoCo's soft contacts share it evenly), and friction holds
    // it inward against its legs' splaying, as in MuJoCo (seen: 0.37-1.58 N against 1.21
    // N, each within a few degrees of MuJoCo's direction; asked: the same half-plane).
    // The bodies MuJoCo finds no contact on have none here.
    for (k, (ours, theirs)) in wrenches.chunks(6).zip(mujoco.chunks(6)).enumerate() {
        assert!(
            (ours[5] - theirs[5]).abs() < 0.15 * weight / 4.0,
            "body {k}: {} N up, MuJoCo {} N",
            ours[5],
            theirs[5]
        );
        let inward = ours[3] * theirs[3] + ours[4] * theirs[4];
        if theirs[5] != 0.0 {
            assert!(
                inward > 0.0,
                "body {k}: friction {ours:?}, MuJoCo's {theirs:?}"
            );
        } else {
            assert!(ours.iter().all(|&w| w == 0.0), "body {k}: {ours:?}");
        }
    }
    // Ant-v5's range: each foot's upward 2.2 N is clipped to 1, and each step's cost is
    // the sum of the squares of what that step observes.
    let (_, steps) = rest([-1.0, 1.0]);
    for (cost, clipped) in &steps[100..] {
        assert!(clipped.iter().all(|w| w.abs() <= 1.0));
        assert!(
            clipped.iter().filter(|&&w| w == 1.0).count() >= 4,
            "{clipped:?}"
        );
        let squares: f32 = clipped.iter().map(|w| w * w).sum();
        assert!(
            (cost + squares).abs() < 1e-5,
            "cost {cost}, squares {squares}"
        );
    }
}

/// Energy (kinetic and gravitational) of every moving body of `w`.
fn energy(w: &rapier3d::prelude::PhysicsWorld, g: f32) -> f32 {
    w.bodies
        .iter()
        .filter(|(_, b)| !b.is_fixed())
        .map(|(_, b)| b.kinetic_energy() + b.mass() * g * b.center_of_mass().z)
        .sum()
}

#[test]
fn a_passive_chain_keeps_its_energy_within_twice_and_a_half_mujocos_loss() {
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/chain.xml");
    // MuJoCo's Euler integrator on the same file, for 10 s: the largest change of its
    // total energy.
    let script = format!(
        "import mujoco\nm = mujoco.MjModel.from_xml_path('{}')\nm.opt.enableflags |= mujoco.mjtEnableBit.mjENBL_ENERGY\nd = mujoco.MjData(m)\nmujoco.mj_forward(m, d)\ne0 = d.energy.sum()\nworst = 0.0\nfor _ in range(2000):\n    mujoco.mj_step(m, d)\n    worst = max(worst, abs(d.energy.sum() - e0))\nprint(e0, worst)",
        file.display()
    );
    let out = py(&script);
    let mut parts = out.split_whitespace().map(|v| v.parse::<f32>().unwrap());
    let (e0_mujoco, mujoco_loss) = (parts.next().unwrap(), parts.next().unwrap());
    let model = load(&file).unwrap();
    let mut instance = model.instantiate();
    instance.step();
    let e0 = energy(&instance.physics, 9.81);
    assert!(
        (e0 - e0_mujoco).abs() < 0.01 * e0_mujoco,
        "{e0} J against {e0_mujoco} J"
    );
    let mut worst = 0.0f32;
    for _ in 0..2000 {
        instance.step();
        worst = worst.max((energy(&instance.physics, 9.81) - e0).abs());
    }
    println!("energy change over 10 s: rapier {worst:.2} J, MuJoCo (Euler) {mujoco_loss:.2} J, of {e0:.2} J");
    assert!(
        worst <= 2.5 * mujoco_loss,
        "rapier's chain changed its energy by {worst} J, MuJoCo's by {mujoco_loss} J"
    );
}

/// Most a robot at rest may sink into the floor (m): rapier's contacts keep gymnasium's
/// robots within 1 mm (MuJoCo's soft contacts let them sink up to 4.2 mm).
const PENETRATION: f32 = 0.002;

#[test]
fn gymnasiums_robots_at_rest_sink_into_the_floor_less_than_two_millimetres() {
    let assets = gymnasium_assets();
    for file in GYMNASIUM {
        let mut instance = load(&assets.join(file)).unwrap().instantiate();
        for _ in 0..600 {
            instance.step();
        }
        let w = &instance.physics;
        let floor =
            |c: rapier3d::prelude::ColliderHandle| w.colliders[c].shape().as_halfspace().is_some();
        let deepest = w
            .narrow_phase
            .contact_pairs()
            .filter(|p| floor(p.collider1) || floor(p.collider2))
            .flat_map(|p| p.manifolds())
            .flat_map(|m| &m.points)
            .map(|p| -p.dist)
            .fold(0.0f32, f32::max);
        println!("{file}: {deepest:.4} m into the floor after 600 steps at rest");
        assert!(deepest <= PENETRATION, "{file}: {deepest} m into the floor");
    }
}

/// solo12 as example-robot-data (from PyPI, in the test venv) ships it for ROS.
#[test]
fn solo12_from_its_urdf_loads_with_its_mass_and_stands_on_its_servos() {
    let robots = PathBuf::from(
        py("import sysconfig, os; print(os.path.join(sysconfig.get_paths()['purelib'], 'cmeel.prefix/share/example-robot-data/robots'))")
            .trim(),
    );
    let urdf = robots.join("solo_description/robots/solo12.urdf");
    // The URDF's own figures, read by Python's XML parser: the links' masses and the
    // moving joints.
    let script = format!(
        "import xml.etree.ElementTree as E\nr = E.parse('{}').getroot()\nprint(sum(float(m.get('value')) for m in r.iter('mass')), sum(1 for j in r.iter('joint') if j.get('type') != 'fixed'))",
        urdf.display()
    );
    let figures = py(&script);
    let mut parts = figures.split_whitespace();
    let mass: f32 = parts.next().unwrap().parse().unwrap();
    let moving: usize = parts.next().unwrap().parse().unwrap();
    let model = load(&urdf).unwrap_or_else(|e| panic!("solo12.urdf: {e:#}"));
    let s = model.summary();
    assert_eq!(s.format, engine::model::Format::Urdf);
    assert_eq!(s.dof, 6 + moving, "a free base and the moving joints");
    assert_eq!(
        s.actuators.len(),
        moving,
        "a motor per joint with an effort limit"
    );
    assert!(
        (s.total_mass - mass).abs() <= 1e-3 * mass,
        "total mass {} against the URDF's {mass}",
        s.total_mass
    );
    // Every target at the built pose (legs straight down): the servos hold it up for 5 s,
    // and random targets keep the state finite.
    let params = VelocityTrackingParams {
        reset_noise: 0.0,
        ..VelocityTrackingParams::default()
    };
    let source = TaskSource::velocity_tracking(model, params);
    let info = source.info().clone();
    let mut task = source.make();
    let mut rng = rand_pcg::Pcg64::seed_from_u64(2);
    task.reset(&mut rng);
    let mut terms = vec![0.0; info.reward_terms.len()];
    let zero = vec![0.0; info.action_dim()];
    let policy: Vec<f32> = (0..info.action_dim())
        .map(|j| engine::tasks::to_policy_units(0.0, info.action_bounds(j)))
        .collect();
    let steps = (5.0 / info.control_dt) as usize;
    for i in 0..steps {
        let step = task.step(&zero, &policy, &mut terms, &mut []);
        assert!(!step.terminated, "the base touched the floor at step {i}");
    }
    for _ in 0..1000 {
        let (policy, action) = random_action(&info, &mut rng, 0.2);
        let step = task.step(&action, &policy, &mut terms, &mut []);
        assert!(terms.iter().all(|t| t.is_finite()), "{terms:?}");
        if step.terminated {
            task.reset(&mut rng);
        }
    }
}

/// PPO-GAGE on gymnasium's half-cheetah (`forward`, the example spec's settings) for
/// `steps`, seed `seed`: the last logged return and forward distance, each the mean over
/// the last 100 episodes.
fn train_half_cheetah(seed: u64, steps: u64) -> (f64, f64) {
    let model = load(&gymnasium_assets().join("half_cheetah.xml")).unwrap();
    let mut spec: serde_json::Value = serde_json::from_str(include_str!(
        "../examples/models/half_cheetah-ppo-gage.json"
    ))
    .unwrap();
    spec["model"]["id"] = model.id().into();
    spec["total_steps"] = steps.into();
    spec["seed"] = seed.into();
    let spec = engine::spec::JobSpec::from_json(&spec.to_string()).unwrap();
    let mut trainer = engine::train::Trainer::new(&spec).unwrap();
    let mut last = None;
    while !trainer.done() {
        last = Some(trainer.iterate().unwrap());
    }
    let m = last.unwrap();
    let distance = m
        .task_metrics
        .iter()
        .find(|(n, _)| n == "distance")
        .map(|(_, v)| *v)
        .unwrap();
    (m.episode_return, distance)
}

/// The threshold holds on the seeds it was not set on: measured here (Intel Xeon,
/// AVX-512, 2 threads) at 200k steps, seeds 1, 2 and 3 ran 25, 263 and 78 m per
/// 1000-step episode (returns -101, 4414 and 877), where the untrained policy runs 50 m
/// backwards (return -1721) and standing still earns 0.
const HALF_CHEETAH_DISTANCE: f64 = 10.0;

#[test]
fn ppo_gage_learns_to_run_gymnasiums_half_cheetah() {
    let (ret, distance) = train_half_cheetah(1, 200_000);
    println!("half_cheetah, seed 1, 200k steps: {distance:.1} m per episode, return {ret:.0}");
    assert!(
        distance >= HALF_CHEETAH_DISTANCE,
        "after 200k steps the cheetah runs {distance:.1} m per episode (return {ret:.0})"
    );
}
