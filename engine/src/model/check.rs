//! What is checked before a model reaches the loaders: the XML parses (no DTD, so no
//! entity expansion), every file it names is in the upload and inside it, its meshes and
//! bodies are within the limits, and it uses nothing the loaders would drop or
//! approximate in a way that changes the dynamics.
//!
//! The loaders skip elements they do not model without saying so; refusing them here is
//! what keeps a user from training on a robot that is not the one they described.

use roxmltree::{Document, Node};

use super::files::{resolve, ModelFiles};
use super::{ModelError, ModelLimits};

/// Elements that change the dynamics and that no loader here expresses, with the reason.
const UNSUPPORTED: &[(&str, &str)] = &[
    ("composite", "procedural body clusters are not expanded"),
    ("flexcomp", "deformable bodies are not simulated"),
    ("flex", "deformable bodies are not simulated"),
    ("skin", "deformable bodies are not simulated"),
    ("plugin", "MuJoCo plugins are not available"),
    ("extension", "MuJoCo plugins are not available"),
    ("replicate", "replicated bodies are not expanded"),
    ("attach", "attached sub-models are not expanded"),
];

/// Tendon attributes that make a tendon act on the joints it spans.
const TENDON_EFFECTS: &[&str] = &[
    "stiffness",
    "damping",
    "range",
    "limited",
    "frictionloss",
    "springlength",
];

/// Attributes that set a mass or an inertia, with how many of their leading values must
/// not be negative (a full inertia's products of inertia may be).
const MASS_ATTRIBUTES: &[(&str, usize)] = &[
    ("mass", 1),
    ("density", 1),
    ("diaginertia", 3),
    ("fullinertia", 3),
];

/// The actuator kinds a template can drive: a motor (force `gear * ctrl`), a position
/// servo (`kp (ctrl - q) - kv qdot`) and `general` with a fixed gain and an affine bias
/// (`gain ctrl + b0 + b1 q + b2 qdot`), on a joint or a fixed tendon.
const ACTUATORS: &[&str] = &["motor", "position", "general"];

/// Checks the description of `files`, MJCF or URDF (through its MJCF translation).
pub fn check(files: &ModelFiles, limits: &ModelLimits) -> Result<(), ModelError> {
    match files.format()? {
        super::Format::Mjcf => check_mjcf(files, limits),
        super::Format::Urdf => {
            let mjcf = super::urdf::to_mjcf(files, 0.0)?;
            check_mjcf(
                &files.with_description(super::urdf::GENERATED, &mjcf)?,
                limits,
            )
        }
    }
}

/// Checks the MJCF description of `files` and every file it includes.
pub fn check_mjcf(files: &ModelFiles, limits: &ModelLimits) -> Result<(), ModelError> {
    if files.total_bytes() > limits.max_bytes {
        return Err(ModelError::Limit {
            what: "bytes".into(),
            limit: limits.max_bytes,
            found: files.total_bytes(),
        });
    }
    let main = files.main().to_string();
    let mut scan = Scan {
        files,
        limits,
        bodies: 0,
        triangles: 0,
        mesh_dir: None,
        asset_dir: None,
        visited: Vec::new(),
    };
    scan.file(&main, &main)?;
    Ok(())
}

struct Scan<'a> {
    files: &'a ModelFiles,
    limits: &'a ModelLimits,
    bodies: u64,
    triangles: u64,
    /// `<compiler meshdir / assetdir>`, which prefix the files named after them.
    mesh_dir: Option<String>,
    asset_dir: Option<String>,
    /// Included files, in order, to refuse a cycle.
    visited: Vec<String>,
}

impl Scan<'_> {
    fn file(&mut self, path: &str, by: &str) -> Result<(), ModelError> {
        if self.visited.iter().any(|v| v == path) {
            return Err(ModelError::Xml {
                file: path.into(),
                message: format!("included again by {by}: an include cycle"),
            });
        }
        self.visited.push(path.into());
        let text = self.files.get(path).ok_or_else(|| ModelError::Missing {
            path: path.into(),
            by: by.into(),
        })?;
        let text = std::str::from_utf8(text).map_err(|e| ModelError::Xml {
            file: path.into(),
            message: format!("not UTF-8: {e}"),
        })?;
        // roxmltree refuses a DTD by default, and with it any entity definitions.
        let doc = Document::parse(text).map_err(|e| ModelError::Xml {
            file: path.into(),
            message: e.to_string(),
        })?;
        for node in doc.descendants().filter(Node::is_element) {
            self.element(&doc, node, path)?;
        }
        Ok(())
    }

    fn element(&mut self, doc: &Document, node: Node, path: &str) -> Result<(), ModelError> {
        let name = node.tag_name().name();
        let at = |reason: String| {
            let pos = doc.text_pos_at(node.range().start);
            ModelError::Unsupported {
                file: path.into(),
                line: pos.row,
                element: name.into(),
                reason,
            }
        };
        if let Some((_, why)) = UNSUPPORTED.iter().find(|(n, _)| *n == name) {
            return Err(at((*why).into()));
        }
        // The loader clamps what it cannot use (a negative mass becomes 0): refuse it
        // here, where the line is known.
        for (attr, nonnegative) in MASS_ATTRIBUTES {
            if let Some(v) = node.attribute(*attr) {
                let values: Vec<f64> = v
                    .split_whitespace()
                    .map(|x| x.parse().unwrap_or(f64::NAN))
                    .collect();
                let bad = values
                    .iter()
                    .enumerate()
                    .any(|(i, x)| !x.is_finite() || (i < *nonnegative && *x < 0.0));
                if bad || values.is_empty() {
                    return Err(at(format!(
                        "`{attr}=\"{v}\"`: masses and inertias must be finite and not negative"
                    )));
                }
            }
        }
        let parent = node.parent_element().map(|p| p.tag_name().name());
        match name {
            "compiler" => {
                if let Some(d) = node.attribute("meshdir") {
                    self.mesh_dir = Some(d.into());
                }
                if let Some(d) = node.attribute("assetdir") {
                    self.asset_dir = Some(d.into());
                }
                if node.attribute("coordinate") == Some("global") {
                    return Err(at("global coordinates are not supported".into()));
                }
            }
            "body" => {
                self.bodies += 1;
                if self.bodies > self.limits.max_bodies {
                    return Err(ModelError::Limit {
                        what: "bodies".into(),
                        limit: self.limits.max_bodies,
                        found: self.bodies,
                    });
                }
            }
            "include" => {
                let file = node
                    .attribute("file")
                    .ok_or_else(|| at("needs a `file`".into()))?;
                let target = resolve(self.files.main(), None, file)?;
                self.file(&target, path)?;
            }
            "mesh" if parent == Some("asset") => {
                if let Some(file) = node.attribute("file") {
                    let dir = self.mesh_dir.clone().or_else(|| self.asset_dir.clone());
                    let target = resolve(self.files.main(), dir.as_deref(), file)?;
                    self.mesh(&target, path)?;
                }
            }
            "tendon" if parent == Some("equality") && node.attribute("tendon2").is_some() => {
                return Err(at(
                    "a tendon equality couples two tendons; one tendon held at a length is modelled"
                        .into(),
                ));
            }
            "fixed" | "spatial" | "tendon" if parent != Some("mujoco") => {
                // A tendon that only measures a length is harmless; one that pulls is not.
                if let Some(attr) = TENDON_EFFECTS
                    .iter()
                    .find(|a| node.attribute(**a).is_some())
                {
                    if !(*attr == "limited" && node.attribute("limited") == Some("false")) {
                        return Err(at(format!(
                            "a tendon with `{attr}` acts on the joints, and tendons are not modelled"
                        )));
                    }
                }
            }
            "connect" | "weld" | "joint" | "flex" if parent == Some("equality") => {
                return Err(at(
                    "equality constraints close kinematic loops or couple joints, which a tree \
                     of multibody joints cannot; a fixed tendon held at a length is modelled"
                        .into(),
                ));
            }
            "hfield" if node.attribute("file").is_some() => {
                return Err(at("height fields from image files are not supported".into()));
            }
            _ => {}
        }
        if parent == Some("actuator") {
            if !ACTUATORS.contains(&name) {
                return Err(at(format!(
                    "actuators of this kind are not driven; supported: {}",
                    ACTUATORS.join(", ")
                )));
            }
            for attr in ["site", "body", "jointinparent"] {
                if node.attribute(attr).is_some() {
                    return Err(at(format!(
                        "an actuator must act on a `joint` or a fixed `tendon`, not a `{attr}`"
                    )));
                }
            }
            if node
                .attribute("dyntype")
                .is_some_and(|d| d != "none" && d != "filter")
            {
                return Err(at(
                    "activation dynamics other than a first-order `filter` are not simulated"
                        .into(),
                ));
            }
        }
        Ok(())
    }

    /// Counts a mesh file's triangles from its own structure, before any loader parses
    /// it, so a mesh of millions of triangles is refused without being built.
    fn mesh(&mut self, target: &str, by: &str) -> Result<(), ModelError> {
        let bytes = self.files.get(target).ok_or_else(|| ModelError::Missing {
            path: target.into(),
            by: by.into(),
        })?;
        let lower = target.to_ascii_lowercase();
        let triangles = if lower.ends_with(".stl") {
            stl_triangles(bytes)
        } else if lower.ends_with(".obj") {
            obj_triangles(bytes)
        } else {
            return Err(ModelError::Path {
                path: target.into(),
                reason: "meshes must be STL or OBJ files".into(),
            });
        };
        self.triangles += triangles;
        if self.triangles > self.limits.max_triangles {
            return Err(ModelError::Limit {
                what: "mesh triangles".into(),
                limit: self.limits.max_triangles,
                found: self.triangles,
            });
        }
        Ok(())
    }
}

/// A binary STL states its triangle count after an 80-byte header; an ASCII one has a
/// `facet` per triangle.
fn stl_triangles(bytes: &[u8]) -> u64 {
    if bytes.starts_with(b"solid") && bytes.windows(5).any(|w| w == b"facet") {
        let text = String::from_utf8_lossy(bytes);
        return text.matches("facet normal").count() as u64;
    }
    match bytes.get(80..84) {
        Some(n) => u32::from_le_bytes([n[0], n[1], n[2], n[3]]) as u64,
        None => 0,
    }
}

/// An OBJ face of n vertices is n - 2 triangles.
fn obj_triangles(bytes: &[u8]) -> u64 {
    String::from_utf8_lossy(bytes)
        .lines()
        .filter_map(|l| l.strip_prefix("f "))
        .map(|f| f.split_whitespace().count().saturating_sub(2) as u64)
        .sum()
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeMap;

    use super::*;

    fn check(xml: &str) -> Result<(), ModelError> {
        check_mjcf(
            &ModelFiles::single("robot.xml", xml).unwrap(),
            &ModelLimits::default(),
        )
    }

    #[test]
    fn an_entity_bomb_is_refused_before_any_expansion() {
        let bomb = r#"<?xml version="1.0"?>
<!DOCTYPE lolz [<!ENTITY lol "lol"><!ENTITY lol2 "&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;">
<!ENTITY lol3 "&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;">]>
<mujoco><worldbody><body name="&lol3;"/></worldbody></mujoco>"#;
        let e = check(bomb).unwrap_err();
        assert!(matches!(e, ModelError::Xml { .. }), "{e}");
    }

    #[test]
    fn malformed_xml_names_the_line() {
        let e = check("<mujoco>\n<worldbody>\n<body>\n</mujoco>").unwrap_err();
        let text = e.to_string();
        assert!(text.contains("robot.xml") && text.contains("4:"), "{text}");
    }

    #[test]
    fn what_the_loaders_cannot_express_is_refused_with_its_line() {
        let e = check(
            "<mujoco>\n<worldbody/>\n<equality><connect body1=\"a\" body2=\"b\" anchor=\"0 0 0\"/></equality>\n</mujoco>",
        )
        .unwrap_err();
        match e {
            ModelError::Unsupported { line, element, .. } => {
                assert_eq!((line, element.as_str()), (3, "connect"))
            }
            other => panic!("{other}"),
        }
        let e = check("<mujoco><actuator><muscle joint=\"j\"/></actuator></mujoco>").unwrap_err();
        assert!(e.to_string().contains("muscle"), "{e}");
        let e = check("<mujoco><actuator><motor site=\"s\"/></actuator></mujoco>").unwrap_err();
        assert!(e.to_string().contains("site"), "{e}");
        let e = check(
            "<mujoco><actuator><general joint=\"j\" dyntype=\"integrator\"/></actuator></mujoco>",
        )
        .unwrap_err();
        assert!(e.to_string().contains("filter"), "{e}");
        let e =
            check("<mujoco><equality><tendon tendon1=\"a\" tendon2=\"b\"/></equality></mujoco>")
                .unwrap_err();
        assert!(e.to_string().contains("two tendons"), "{e}");
    }

    #[test]
    fn named_files_must_be_in_the_upload_and_inside_it() {
        let e = check(r#"<mujoco><asset><mesh file="leg.stl"/></asset></mujoco>"#).unwrap_err();
        assert!(matches!(e, ModelError::Missing { .. }), "{e}");
        let e = check(r#"<mujoco><include file="../secret.xml"/></mujoco>"#).unwrap_err();
        assert!(matches!(e, ModelError::Path { .. }), "{e}");
        let e = check(
            r#"<mujoco><compiler meshdir="../"/><asset><mesh file="a.stl"/></asset></mujoco>"#,
        )
        .unwrap_err();
        assert!(matches!(e, ModelError::Path { .. }), "{e}");
    }

    #[test]
    fn limits_hold_on_bodies_and_triangles() {
        let many = format!(
            "<mujoco><worldbody>{}</worldbody></mujoco>",
            "<body/>".repeat(10_000)
        );
        let e = check(&many).unwrap_err();
        assert!(
            matches!(e, ModelError::Limit { ref what, .. } if what == "bodies"),
            "{e}"
        );

        // A binary STL that claims 5 million triangles in its header.
        let mut stl = vec![0u8; 84];
        stl[80..84].copy_from_slice(&5_000_000u32.to_le_bytes());
        let files = ModelFiles::new(
            "r.xml",
            BTreeMap::from([
                (
                    "r.xml".to_string(),
                    br#"<mujoco><asset><mesh file="big.stl"/></asset></mujoco>"#.to_vec(),
                ),
                ("big.stl".to_string(), stl),
            ]),
        )
        .unwrap();
        let e = check_mjcf(&files, &ModelLimits::default()).unwrap_err();
        assert!(
            matches!(e, ModelError::Limit { ref what, .. } if what == "mesh triangles"),
            "{e}"
        );
    }
}
