//! URDF descriptions, translated into MJCF so that one path checks, loads and drives
//! every model, as MuJoCo itself compiles URDF into MJCF. rapier3d-urdf loads URDF too,
//! but ignores what a task needs: the joints' damping and friction, and the effort
//! limits that say how strong each joint's motor is (its documented limitations).
//!
//! The translation:
//! - each link becomes a body at its parent joint's origin, with its `<inertial>` (mass,
//!   full inertia in the inertial frame); geoms come from `<collision>` only (`<visual>`
//!   meshes are often COLLADA, which no loader here reads) and touch the floor, not each
//!   other (a robot's links overlap at their joints);
//! - revolute becomes a hinge with its range, continuous an unlimited hinge, prismatic a
//!   slide, fixed welds the child to its parent, floating (on the root) a free joint;
//!   `<dynamics damping friction>` the joint's damping and frictionloss;
//! - a `motor` (gear 1, `ctrlrange` plus or minus the effort limit) on every moving joint
//!   with an effort limit;
//! - the root link floats on a free joint unless the description attaches it to a link
//!   named `world` (ROS's convention for a fixed base); a floor is added at z = 0, and a
//!   floating robot is placed with its lowest collision point on it;
//! - `<mimic>` (a joint coupled to another: an equality constraint) and planar joints are
//!   refused with their line; `<transmission>` and `<gazebo>` (controller and simulator
//!   settings) are ignored;
//! - a mesh named `package://NAME/PATH` is PATH from the upload's root, any other name is
//!   relative to the description; STL and OBJ only;
//! - the time step is 5 ms (URDF has none; IsaacLab simulates its legged robots at it).

use std::collections::BTreeMap;
use std::fmt::Write;

use roxmltree::{Document, Node};

use super::files::{resolve, ModelFiles};
use super::ModelError;

/// The name the translation is checked under, as the MJCF description of the upload.
pub const GENERATED: &str = "__urdf__.xml";

/// The link name that is the world, by ROS's convention.
const WORLD: &str = "world";

/// The MJCF translation of the URDF description of `files`, its floating root `lift`
/// metres above where the description puts it.
pub fn to_mjcf(files: &ModelFiles, lift: f32) -> Result<String, ModelError> {
    let main = files.main();
    let text = files.text(main)?;
    // roxmltree refuses a DTD by default, and with it any entity definitions.
    let doc = Document::parse(text).map_err(|e| ModelError::Xml {
        file: main.into(),
        message: e.to_string(),
    })?;
    let robot = doc.root_element();
    if robot.tag_name().name() != "robot" {
        return Err(ModelError::Xml {
            file: main.into(),
            message: format!(
                "the root element is <{}>, not a URDF <robot>",
                robot.tag_name().name()
            ),
        });
    }
    let at = |node: Node, reason: &str| {
        let pos = doc.text_pos_at(node.range().start);
        ModelError::Unsupported {
            file: main.into(),
            line: pos.row,
            element: node.tag_name().name().into(),
            reason: reason.into(),
        }
    };
    if let Some(m) = doc.descendants().find(|n| n.has_tag_name("mimic")) {
        return Err(at(
            m,
            "a mimic joint is coupled to another, an equality constraint that a tree of multibody joints cannot hold",
        ));
    }
    let elements = |name: &'static str| robot.children().filter(move |n| n.has_tag_name(name));
    let links: BTreeMap<&str, Node> = elements("link")
        .map(|l| Ok((required(l, "name", &at)?, l)))
        .collect::<Result<_, ModelError>>()?;
    let mut parent_joint: BTreeMap<&str, Node> = BTreeMap::new();
    let mut child_joints: BTreeMap<&str, Vec<Node>> = BTreeMap::new();
    for j in elements("joint") {
        let link_of = |tag: &str| -> Result<&str, ModelError> {
            let e = j
                .children()
                .find(|n| n.has_tag_name(tag))
                .ok_or_else(|| at(j, &format!("the joint has no <{tag}>")))?;
            let name = required(e, "link", &at)?;
            if !links.contains_key(name) {
                return Err(at(e, &format!("no link is named {name:?}")));
            }
            Ok(name)
        };
        let (parent, child) = (link_of("parent")?, link_of("child")?);
        if parent_joint.insert(child, j).is_some() {
            return Err(at(
                j,
                &format!("link {child:?} has a second parent joint: a kinematic loop"),
            ));
        }
        child_joints.entry(parent).or_default().push(j);
    }
    let roots: Vec<&str> = links
        .keys()
        .copied()
        .filter(|l| !parent_joint.contains_key(l))
        .collect();
    let [root] = roots[..] else {
        return Err(ModelError::Invalid(format!(
            "a URDF robot is a tree with one root link; this one has {} ({})",
            roots.len(),
            roots.join(", ")
        )));
    };
    let mut out = Translation {
        files,
        links: &links,
        child_joints: &child_joints,
        at: &at,
        body: String::new(),
        assets: String::new(),
        actuators: String::new(),
        meshes: 0,
    };
    if root == WORLD {
        for j in child_joints.get(WORLD).into_iter().flatten() {
            out.link(*j, 2)?;
        }
    } else {
        let name = escape(root);
        let _ = writeln!(out.body, "    <body name=\"{name}\" pos=\"0 0 {lift}\">");
        let _ = writeln!(
            out.body,
            "      <joint name=\"{name}_free\" type=\"free\"/>"
        );
        out.contents(root, 3)?;
        out.body.push_str("    </body>\n");
    }
    let name = escape(robot.attribute("name").unwrap_or("robot"));
    Ok(format!(
        "<mujoco model=\"{name}\">\n  <compiler angle=\"radian\" inertiafromgeom=\"false\"/>\n  <option timestep=\"0.005\"/>\n  <asset>\n{}  </asset>\n  <worldbody>\n    <geom name=\"floor\" type=\"plane\" size=\"100 100 0.1\" contype=\"1\" conaffinity=\"1\"/>\n{}  </worldbody>\n  <actuator>\n{}  </actuator>\n</mujoco>\n",
        out.assets, out.body, out.actuators
    ))
}

struct Translation<'a, 'd, F: Fn(Node, &str) -> ModelError> {
    files: &'a ModelFiles,
    links: &'a BTreeMap<&'d str, Node<'d, 'd>>,
    child_joints: &'a BTreeMap<&'d str, Vec<Node<'d, 'd>>>,
    at: &'a F,
    body: String,
    assets: String,
    actuators: String,
    meshes: usize,
}

impl<'d, F: Fn(Node, &str) -> ModelError> Translation<'_, 'd, F> {
    /// The child link of `joint` as a body, with the joint.
    fn link(&mut self, joint: Node<'d, 'd>, depth: usize) -> Result<(), ModelError> {
        let at = self.at;
        let child = joint
            .children()
            .find(|n| n.has_tag_name("child"))
            .and_then(|c| c.attribute("link"))
            .unwrap_or_default();
        let (pos, quat) = origin(joint, at)?;
        let indent = "  ".repeat(depth);
        let _ = writeln!(
            self.body,
            "{indent}<body name=\"{}\" pos=\"{pos}\" quat=\"{quat}\">",
            escape(child)
        );
        let name = escape(required(joint, "name", at)?);
        let kind = joint.attribute("type").unwrap_or("fixed");
        let limit = joint.children().find(|n| n.has_tag_name("limit"));
        let number = |node: Option<Node>, attr: &str| -> Result<f64, ModelError> {
            match node.and_then(|n| n.attribute(attr).map(|v| (n, v))) {
                Some((n, v)) => parse_finite(v)
                    .ok_or_else(|| at(n, &format!("`{attr}` is not a finite number: {v:?}"))),
                None => Ok(0.0),
            }
        };
        let moving = match kind {
            "fixed" => false,
            "floating" => {
                let _ = writeln!(self.body, "{indent}  <joint name=\"{name}\" type=\"free\"/>");
                false
            }
            "revolute" | "continuous" | "prismatic" => {
                let axis = joint
                    .children()
                    .find(|n| n.has_tag_name("axis"))
                    .map(|a| triple(a, "xyz", at))
                    .transpose()?
                    .flatten()
                    .unwrap_or([1.0, 0.0, 0.0]);
                let (lower, upper) = (number(limit, "lower")?, number(limit, "upper")?);
                let range = if kind != "continuous" && lower < upper {
                    format!(" range=\"{lower} {upper}\" limited=\"true\"")
                } else {
                    " limited=\"false\"".into()
                };
                let dynamics = joint.children().find(|n| n.has_tag_name("dynamics"));
                let (damping, friction) = (
                    number(dynamics, "damping")?,
                    number(dynamics, "friction")?,
                );
                let mjcf_kind = if kind == "prismatic" { "slide" } else { "hinge" };
                let _ = writeln!(
                    self.body,
                    "{indent}  <joint name=\"{name}\" type=\"{mjcf_kind}\" axis=\"{} {} {}\"{range} damping=\"{damping}\" frictionloss=\"{friction}\"/>",
                    axis[0], axis[1], axis[2]
                );
                let effort = number(limit, "effort")?;
                if effort > 0.0 {
                    let _ = writeln!(
                        self.actuators,
                        "    <motor name=\"{name}\" joint=\"{name}\" gear=\"1\" ctrlrange=\"{} {effort}\" ctrllimited=\"true\"/>",
                        -effort
                    );
                }
                true
            }
            other => {
                return Err(at(
                    joint,
                    &format!("a {other} joint has no counterpart here (revolute, continuous, prismatic, fixed and floating do)"),
                ))
            }
        };
        let mass = self.contents(child, depth + 1)?;
        if moving && mass <= 0.0 {
            return Err(ModelError::Invalid(format!(
                "link {child:?} moves on joint {name:?} but has no mass: give it an <inertial>"
            )));
        }
        let _ = writeln!(self.body, "{indent}</body>");
        Ok(())
    }

    /// The inertial, geoms and child bodies of `link`; returns its mass.
    fn contents(&mut self, link: &str, depth: usize) -> Result<f64, ModelError> {
        let at = self.at;
        let Some(&node) = self.links.get(link) else {
            return Ok(0.0);
        };
        let indent = "  ".repeat(depth);
        let mut mass = 0.0;
        if let Some(inertial) = node.children().find(|n| n.has_tag_name("inertial")) {
            let (pos, quat) = origin(inertial, at)?;
            mass = inertial
                .children()
                .find(|n| n.has_tag_name("mass"))
                .and_then(|m| m.attribute("value"))
                .and_then(parse_finite)
                .ok_or_else(|| at(inertial, "the inertial has no finite <mass value>"))?;
            let inertia = inertial
                .children()
                .find(|n| n.has_tag_name("inertia"))
                .ok_or_else(|| at(inertial, "the inertial has no <inertia>"))?;
            let mut i = [0.0; 6];
            for (v, attr) in i.iter_mut().zip(["ixx", "iyy", "izz", "ixy", "ixz", "iyz"]) {
                let text = inertia.attribute(attr).unwrap_or("0");
                *v = parse_finite(text)
                    .ok_or_else(|| at(inertia, &format!("`{attr}` is not a finite number")))?;
            }
            let _ = writeln!(
                self.body,
                "{indent}<inertial pos=\"{pos}\" quat=\"{quat}\" mass=\"{mass}\" fullinertia=\"{} {} {} {} {} {}\"/>",
                i[0], i[1], i[2], i[3], i[4], i[5]
            );
        }
        for collision in node.children().filter(|n| n.has_tag_name("collision")) {
            self.geom(collision, &indent)?;
        }
        for j in self.child_joints.get(link).cloned().unwrap_or_default() {
            self.link(j, depth)?;
        }
        Ok(mass)
    }

    fn geom(&mut self, collision: Node, indent: &str) -> Result<(), ModelError> {
        let at = self.at;
        let (pos, quat) = origin(collision, at)?;
        let Some(shape) = collision
            .children()
            .find(|n| n.has_tag_name("geometry"))
            .and_then(|g| g.children().find(Node::is_element))
        else {
            return Err(at(collision, "the collision has no geometry"));
        };
        let number = |attr: &str| {
            shape.attribute(attr).and_then(parse_finite).ok_or_else(|| {
                at(
                    shape,
                    &format!("`{attr}` is missing or not a finite number"),
                )
            })
        };
        let kind_and_size = match shape.tag_name().name() {
            "box" => {
                let s =
                    triple(shape, "size", at)?.ok_or_else(|| at(shape, "the box has no size"))?;
                format!(
                    "type=\"box\" size=\"{} {} {}\"",
                    s[0] / 2.0,
                    s[1] / 2.0,
                    s[2] / 2.0
                )
            }
            "sphere" => format!("type=\"sphere\" size=\"{}\"", number("radius")?),
            "cylinder" | "capsule" => format!(
                "type=\"{}\" size=\"{} {}\"",
                shape.tag_name().name(),
                number("radius")?,
                number("length")? / 2.0
            ),
            "mesh" => {
                let name = self.mesh(shape)?;
                format!("type=\"mesh\" mesh=\"{name}\"")
            }
            other => return Err(at(shape, &format!("<{other}> is not a URDF geometry"))),
        };
        let _ = writeln!(
            self.body,
            "{indent}<geom {kind_and_size} pos=\"{pos}\" quat=\"{quat}\" contype=\"0\" conaffinity=\"1\"/>"
        );
        Ok(())
    }

    /// Declares the mesh file `shape` names as an asset; returns the asset's name.
    fn mesh(&mut self, shape: Node) -> Result<String, ModelError> {
        let at = self.at;
        let main = self.files.main();
        let reference = required(shape, "filename", at)?;
        let path = match reference.strip_prefix("package://") {
            Some(rest) => {
                let (_package, inside) = rest.split_once('/').unwrap_or(("", rest));
                resolve("", None, inside)?
            }
            None if reference.contains("://") => {
                return Err(at(
                    shape,
                    "only package:// and relative mesh names are resolved inside the upload",
                ))
            }
            None => resolve(main, None, reference)?,
        };
        let ext = path.rsplit('.').next().unwrap_or("").to_ascii_lowercase();
        if ext != "stl" && ext != "obj" {
            return Err(at(
                shape,
                &format!("{path}: only STL and OBJ meshes are loaded"),
            ));
        }
        if self.files.get(&path).is_none() {
            return Err(ModelError::Missing {
                path,
                by: main.into(),
            });
        }
        let scale = triple(shape, "scale", at)?.unwrap_or([1.0; 3]);
        let name = format!("mesh{}", self.meshes);
        self.meshes += 1;
        let _ = writeln!(
            self.assets,
            "    <mesh name=\"{name}\" file=\"{}\" scale=\"{} {} {}\"/>",
            escape(&path),
            scale[0],
            scale[1],
            scale[2]
        );
        Ok(name)
    }
}

fn required<'d>(
    node: Node<'d, 'd>,
    attr: &str,
    at: &impl Fn(Node, &str) -> ModelError,
) -> Result<&'d str, ModelError> {
    node.attribute(attr)
        .ok_or_else(|| at(node, &format!("`{attr}` is required")))
}

fn parse_finite(s: &str) -> Option<f64> {
    s.trim().parse::<f64>().ok().filter(|v| v.is_finite())
}

/// Three finite numbers in `attr`, if `node` has it.
fn triple(
    node: Node,
    attr: &str,
    at: &impl Fn(Node, &str) -> ModelError,
) -> Result<Option<[f64; 3]>, ModelError> {
    let Some(text) = node.attribute(attr) else {
        return Ok(None);
    };
    let values: Vec<f64> = text.split_whitespace().filter_map(parse_finite).collect();
    match values[..] {
        [x, y, z] if text.split_whitespace().count() == 3 => Ok(Some([x, y, z])),
        _ => Err(at(node, &format!("`{attr}` must be three finite numbers"))),
    }
}

/// The `<origin xyz rpy>` under `node` as MJCF's `pos` and `quat` (w x y z).
fn origin(
    node: Node,
    at: &impl Fn(Node, &str) -> ModelError,
) -> Result<(String, String), ModelError> {
    let o = node.children().find(|n| n.has_tag_name("origin"));
    let xyz = o.map(|o| triple(o, "xyz", at)).transpose()?.flatten();
    let rpy = o.map(|o| triple(o, "rpy", at)).transpose()?.flatten();
    let [x, y, z] = xyz.unwrap_or_default();
    let q = rpy_quaternion(rpy.unwrap_or_default());
    Ok((
        format!("{x} {y} {z}"),
        format!("{} {} {} {}", q[0], q[1], q[2], q[3]),
    ))
}

/// URDF's roll-pitch-yaw (rotations about the fixed x, y, then z axes) as a quaternion
/// `qz(yaw) qy(pitch) qx(roll)`, w first.
fn rpy_quaternion([roll, pitch, yaw]: [f64; 3]) -> [f64; 4] {
    let (sr, cr) = (roll / 2.0).sin_cos();
    let (sp, cp) = (pitch / 2.0).sin_cos();
    let (sy, cy) = (yaw / 2.0).sin_cos();
    [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ]
}

/// `s` as an XML attribute value.
fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{Format, Model};

    /// A box on one hinged leg, floating, in the URDF conventions: full box sizes, a
    /// cylinder's whole length, an effort limit.
    const WALKER: &str = r#"<robot name="walker">
      <link name="base">
        <inertial><mass value="2"/><inertia ixx="0.01" iyy="0.01" izz="0.01"/></inertial>
        <collision><geometry><box size="0.4 0.2 0.1"/></geometry></collision>
      </link>
      <link name="leg">
        <inertial><origin xyz="0 0 -0.1"/><mass value="0.5"/>
          <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001"/></inertial>
        <collision><origin xyz="0 0 -0.1"/><geometry><cylinder radius="0.02" length="0.2"/></geometry></collision>
      </link>
      <joint name="hip" type="revolute">
        <parent link="base"/><child link="leg"/><origin xyz="0 0 -0.05" rpy="0 0 0"/>
        <axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="5" velocity="10"/>
        <dynamics damping="0.1"/>
      </joint>
      <transmission name="ignored"/>
    </robot>"#;

    fn load(urdf: &str) -> Result<Model, ModelError> {
        crate::testing::models::load(&ModelFiles::single("walker.urdf", urdf)?)
    }

    #[test]
    fn a_urdf_robot_loads_with_its_joints_motors_and_mass_on_a_floor() {
        let model = load(WALKER).unwrap();
        let s = model.summary();
        assert_eq!(s.format, Format::Urdf);
        assert_eq!(s.dof, 7, "a free root and the hip");
        assert!((s.total_mass - 2.5).abs() < 1e-5, "{}", s.total_mass);
        assert_eq!(s.timestep, 0.005);
        assert_eq!(s.joints[1].kind, "hinge");
        assert_eq!(s.joints[1].range, Some([-1.0, 1.0]));
        assert_eq!(s.joints[1].axis, [0.0, 1.0, 0.0]);
        assert_eq!(s.actuators.len(), 1);
        assert_eq!(s.actuators[0].ctrl_range, [-5.0, 5.0]);
        // Placed on the floor: the leg's tip, 0.3 m below the base's centre, at z = 0.
        let w = model.instantiate().physics;
        let lowest = crate::model::lowest_collider_z(&w.colliders).unwrap();
        assert!(lowest.abs() < 1e-4, "lowest point at {lowest}");
        // Its content id is the URDF's: the translation is not part of it.
        assert_eq!(
            model.id(),
            ModelFiles::single("walker.urdf", WALKER).unwrap().id()
        );
    }

    #[test]
    fn a_base_fixed_to_the_world_does_not_float() {
        let fixed = WALKER.replace(
            "<link name=\"base\">",
            r#"<link name="world"/>
               <joint name="anchor" type="fixed"><parent link="world"/><child link="base"/>
                 <origin xyz="0 0 1"/></joint>
               <link name="base">"#,
        );
        let s = load(&fixed).unwrap().summary().clone();
        assert_eq!(s.dof, 1, "only the hip moves");
    }

    #[test]
    fn what_the_translation_cannot_express_is_refused_with_its_line() {
        let refused = |urdf: String| match load(&urdf) {
            Err(ModelError::Unsupported { line, element, .. }) => (line, element),
            other => panic!("{:?}", other.map(|m| m.summary().clone())),
        };
        let mimic = WALKER.replace(
            "<dynamics damping=\"0.1\"/>",
            "<dynamics damping=\"0.1\"/>\n<mimic joint=\"other\"/>",
        );
        assert_eq!(refused(mimic), (15, "mimic".into()));
        let planar = WALKER.replace("type=\"revolute\"", "type=\"planar\"");
        assert_eq!(refused(planar).1, "joint");
        let loop_ = WALKER.replace(
            "<transmission name=\"ignored\"/>",
            r#"<joint name="again" type="fixed"><parent link="base"/><child link="leg"/></joint>"#,
        );
        assert_eq!(refused(loop_).1, "joint");
        let collada = WALKER.replace(
            "<cylinder radius=\"0.02\" length=\"0.2\"/>",
            "<mesh filename=\"package://walker/meshes/leg.dae\"/>",
        );
        assert_eq!(refused(collada).1, "mesh");
        let missing = WALKER.replace(
            "<cylinder radius=\"0.02\" length=\"0.2\"/>",
            "<mesh filename=\"package://walker/meshes/leg.stl\"/>",
        );
        match load(&missing) {
            Err(ModelError::Missing { path, .. }) => assert_eq!(path, "meshes/leg.stl"),
            other => panic!("{:?}", other.map(|m| m.summary().clone())),
        }
        let outside = WALKER.replace(
            "<cylinder radius=\"0.02\" length=\"0.2\"/>",
            "<mesh filename=\"../../etc/leg.stl\"/>",
        );
        assert!(matches!(load(&outside), Err(ModelError::Path { .. })));
        let massless = WALKER.replace("<mass value=\"0.5\"/>", "<mass value=\"0\"/>");
        assert!(matches!(load(&massless), Err(ModelError::Invalid(_))));
        let bomb = format!("<!DOCTYPE r [<!ENTITY a \"aaaa\">]>{WALKER}");
        assert!(matches!(load(&bomb), Err(ModelError::Xml { .. })));
    }

    #[test]
    fn roll_pitch_yaw_composes_about_the_fixed_axes() {
        // A quarter turn about x then a quarter turn about the fixed z.
        let q = rpy_quaternion([
            std::f64::consts::FRAC_PI_2,
            0.0,
            std::f64::consts::FRAC_PI_2,
        ]);
        for got in q {
            assert!((got - 0.5).abs() < 1e-12, "{q:?}");
        }
        assert_eq!(rpy_quaternion([0.0; 3]), [1.0, 0.0, 0.0, 0.0]);
    }
}
