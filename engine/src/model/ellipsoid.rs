//! Ellipsoid geoms, with MuJoCo's mass and a closer shape.
//!
//! rapier has no ellipsoid; rapier3d-mjcf stands in the convex hull of an icosahedron
//! scaled to the semi-axes, and takes the body's mass from that hull: 61 % of the
//! ellipsoid's volume (dm_control's quadruped's torso came out 41.1 kg against MuJoCo's
//! 67.9). Here each ellipsoid's share of its body's mass properties is replaced by the
//! ellipsoid's own (`m = ρ·4/3·π·a·b·c`, principal inertia `m/5·(b² + c², a² + c², a² +
//! b²)`), and its collider's shape by the hull of 16 x 32 points on the ellipsoid.

use rapier3d::prelude::*;
use rapier3d_mjcf::mjcf_rs::body::GeomType;
use rapier3d_mjcf::mjcf_rs::compiler::InertiaFromGeom;
use rapier3d_mjcf::mjcf_rs::model::Model as MjcfModel;
use rapier3d_mjcf::MjcfRobot;

use super::ModelError;

/// Points on the ellipsoid, `RINGS` latitudes of `SEGMENTS` points and the poles.
const RINGS: usize = 16;
const SEGMENTS: usize = 32;

/// Corrects every ellipsoid geom of `robot` that has a collider, as the module says.
pub fn correct(robot: &mut MjcfRobot, parsed: &MjcfModel) -> Result<(), ModelError> {
    let default_density = parsed.compiler.inertia_density;
    for (id, entry) in parsed.bodies_iter() {
        let geoms = &entry.body.geoms;
        if !geoms.iter().any(|g| g.type_ == GeomType::Ellipsoid) {
            continue;
        }
        let from_geoms = match parsed.compiler.inertia_from_geom {
            InertiaFromGeom::True => true,
            InertiaFromGeom::Auto => entry.body.inertial.is_none(),
            _ => false,
        };
        let Some(k) = super::body_index(robot, id) else {
            continue;
        };
        let b = &mut robot.bodies[k];
        // The loader makes the colliders in the geoms' order, leaving out the geoms it
        // makes none for; unless it left out none, a collider is found by its geom's name.
        let all_kept = b.colliders.len() == geoms.len();
        // The loader gives a body its geoms' mass as additional mass properties.
        let mut mass = match b.body.mass_properties().additional_local_mprops.as_deref() {
            Some(RigidBodyAdditionalMassProps::MassProps(mp)) => *mp,
            _ => MassProperties::default(),
        };
        let mut changed = false;
        for (k, g) in geoms.iter().enumerate() {
            if g.type_ != GeomType::Ellipsoid {
                continue;
            }
            let index = if all_kept {
                Some(k)
            } else {
                g.name
                    .as_ref()
                    .and_then(|n| robot.geom_name_to_collider.get(n))
                    .map(|&(_, c)| c)
            };
            let Some(collider) = index.and_then(|c| b.colliders.get_mut(c)) else {
                return Err(ModelError::Invalid(format!(
                    "body {:?}: an unnamed ellipsoid geom could not be matched to its collider; name it",
                    entry.body.name.as_deref().unwrap_or("(unnamed)")
                )));
            };
            let [a, bb, c] = g.size.map(|s| s as f32);
            // Not attached yet: a collider's position is its pose in the body's frame.
            let pose = *collider.position();
            if from_geoms {
                let hull_volume = collider.shape().mass_properties(1.0).mass();
                let volume = 4.0 / 3.0 * std::f32::consts::PI * a * bb * c;
                let density = match g.mass {
                    Some(m) => m as f32 / volume,
                    None => g.density.unwrap_or(default_density) as f32,
                };
                // The loader's density for the hull: the geom's mass over the hull's volume.
                let hull_density = match g.mass {
                    Some(m) if hull_volume > 1e-30 => m as f32 / hull_volume,
                    Some(_) => 0.0,
                    None => density,
                };
                let hull = collider
                    .shape()
                    .mass_properties(hull_density)
                    .transform_by(&pose);
                let m = density * volume;
                let own = MassProperties::with_principal_inertia_frame(
                    Vector::ZERO,
                    m,
                    Vector::new(bb * bb + c * c, a * a + c * c, a * a + bb * bb) * (m / 5.0),
                    Rotation::IDENTITY,
                )
                .transform_by(&pose);
                mass = mass - hull + own;
                changed = true;
            }
            if let Some(shape) = SharedShape::convex_hull(&points(a, bb, c)) {
                collider.set_shape(shape);
            }
        }
        if changed {
            b.mass = mass.mass();
            b.body.set_additional_mass_properties(mass, false);
        }
    }
    Ok(())
}

/// Points on the ellipsoid of semi-axes `a`, `b`, `c`.
fn points(a: f32, b: f32, c: f32) -> Vec<Vector> {
    let mut p = vec![Vector::new(0.0, 0.0, c), Vector::new(0.0, 0.0, -c)];
    for i in 1..=RINGS {
        let theta = std::f32::consts::PI * i as f32 / (RINGS + 1) as f32;
        for j in 0..SEGMENTS {
            let phi = 2.0 * std::f32::consts::PI * j as f32 / SEGMENTS as f32;
            p.push(Vector::new(
                a * theta.sin() * phi.cos(),
                b * theta.sin() * phi.sin(),
                c * theta.cos(),
            ));
        }
    }
    p
}
