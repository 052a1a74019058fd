//! Fixed tendons where they act on the dynamics, and the actuators' force laws.
//!
//! A fixed tendon is a length `L = Σ coef_k·q_k` over hinge and slide joints. It matters in
//! two places: `<equality><tendon>` holds it at a length (dm_control's quadruped ties each
//! leg's pitch, knee and ankle this way), and an actuator may pull along it (the
//! quadruped's lift and extend actuators), its force `F` reaching each joint as
//! `coef_k·F`. rapier3d-mjcf does neither: it skips tendon equalities, drives a tendon's
//! actuator through the tendon's first joint alone, and couples every fixed tendon's
//! joints rigidly to that first one, which even a tendon that only measures (gymnasium's
//! humanoid has two) turns into a constraint MuJoCo does not have. So the model drops the
//! loader's tendon couplings and does both here: the equality as one constraint over the
//! multibody's coordinates (solved with the joints, rigid where MuJoCo's is soft), the
//! actuators' forces computed every physics step.
//!
//! The force law is MuJoCo's for the `fixed` gain and `affine` bias types:
//! `F = gain·act + b0 + b1·l + b2·l'`, with `l` the actuator's length (the joint's
//! position or the tendon's length, times the gear). `act` is the control itself, or with
//! `dyntype="filter"` a first-order filter of it, `act' = (ctrl - act) / tau`, stepped with
//! the physics as MuJoCo's Euler integrator does.

use rapier3d_mjcf::mjcf_rs::extras::{Actuator, ActuatorKind};
use rapier3d_mjcf::mjcf_rs::model::Model as MjcfModel;
use rapier3d_mjcf::mjcf_rs::{equality::Equality, types::Tristate};

use super::ModelError;

/// One joint's share of a tendon's length.
#[derive(Clone, Debug, PartialEq)]
pub struct Term {
    /// The joint's name (a hinge or slide of the model).
    pub joint: String,
    pub coef: f32,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Tendon {
    pub name: String,
    pub terms: Vec<Term>,
}

/// `<equality><tendon tendon1>`: the tendon's length held at `length` from its length in
/// the model's reference pose (MuJoCo's `polycoef[0]`).
#[derive(Clone, Debug, PartialEq)]
pub struct TendonEquality {
    pub tendon: usize,
    pub length: f32,
}

/// What an actuator's force is, and how it reaches the joints.
#[derive(Clone, Debug, PartialEq)]
pub struct ForceLaw {
    /// The tendon it pulls along (an index into [`Tendons::tendons`]), or `None` for a
    /// joint, which the loader's motor drives.
    pub tendon: Option<usize>,
    pub gear: f32,
    pub gain: f32,
    /// `b0 + b1·length + b2·velocity`.
    pub bias: [f32; 3],
    /// The activation filter's time constant (s), with `dyntype="filter"`.
    pub filter: Option<f32>,
    /// Bounds on the force, with `forcelimited`.
    pub force_range: Option<[f32; 2]>,
}

impl ForceLaw {
    /// `F = gain·act + b0 + b1·length + b2·velocity`, within the force range.
    pub fn force(&self, act: f32, length: f32, velocity: f32) -> f32 {
        let [b0, b1, b2] = self.bias;
        let f = self.gain * act + b0 + b1 * length + b2 * velocity;
        match self.force_range {
            Some([lo, hi]) => f.clamp(lo, hi),
            None => f,
        }
    }

    /// One Euler step of the activation towards `ctrl` (MuJoCo's `filter` dynamics).
    pub fn activate(&self, act: f32, ctrl: f32, dt: f32) -> f32 {
        match self.filter {
            Some(tau) => act + dt * (ctrl - act) / tau,
            None => ctrl,
        }
    }
}

/// The model's tendons that act on its dynamics, and every actuator's force law, in the
/// loader's actuator order.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Tendons {
    pub tendons: Vec<Tendon>,
    pub equalities: Vec<TendonEquality>,
    pub laws: Vec<ForceLaw>,
}

impl Tendons {
    /// Reads them from the parsed model; `hinge_or_slide` says whether a joint name is one
    /// of the model's hinges or slides.
    pub fn new(
        parsed: &MjcfModel,
        hinge_or_slide: impl Fn(&str) -> bool,
    ) -> Result<Self, ModelError> {
        let invalid = |m: String| ModelError::Invalid(m);
        let tendons: Vec<Tendon> = parsed
            .tendons
            .iter()
            .enumerate()
            .map(|(k, t)| Tendon {
                name: t.name.clone().unwrap_or_else(|| format!("tendon{k}")),
                terms: t
                    .joints
                    .iter()
                    .map(|j| Term {
                        joint: j.joint.clone(),
                        coef: j.coef as f32,
                    })
                    .collect(),
            })
            .collect();
        let by_name = |name: &str, by: &str| {
            tendons
                .iter()
                .position(|t| t.name == name)
                .ok_or_else(|| invalid(format!("{by} names {name:?}, which is no fixed tendon")))
        };
        let mut equalities = Vec::new();
        for e in &parsed.equality {
            if let Equality::Tendon(t) = e {
                let by = format!(
                    "the tendon equality {:?}",
                    t.common.name.as_deref().unwrap_or("(unnamed)")
                );
                if t.tendon2.is_some() {
                    return Err(invalid(format!(
                        "{by} couples two tendons; only one tendon held at a length is modelled"
                    )));
                }
                if t.common.active {
                    equalities.push(TendonEquality {
                        tendon: by_name(&t.tendon1, &by)?,
                        length: t.polycoef[0] as f32,
                    });
                }
            }
        }
        let laws: Vec<ForceLaw> = parsed
            .actuators
            .iter()
            .enumerate()
            .map(|(i, a)| law(a, i, &by_name))
            .collect::<Result<_, _>>()?;
        // A tendon that only measures is never read; one that acts must span hinges and
        // slides, whose coordinates it sums.
        let used = equalities
            .iter()
            .map(|e| e.tendon)
            .chain(laws.iter().filter_map(|l| l.tendon));
        for t in used {
            let tendon = &tendons[t];
            if let Some(term) = tendon.terms.iter().find(|j| !hinge_or_slide(&j.joint)) {
                return Err(invalid(format!(
                    "tendon {:?} spans {:?}, which is not a hinge or slide of the model",
                    tendon.name, term.joint
                )));
            }
        }
        // A tendon's actuator drives each joint it spans through that joint's motor, which
        // an actuator on the joint itself would also set.
        for (law, a) in laws.iter().zip(&parsed.actuators) {
            let Some(t) = law.tendon else { continue };
            let driven = parsed
                .actuators
                .iter()
                .filter_map(|b| b.joint.as_deref())
                .find(|j| tendons[t].terms.iter().any(|term| term.joint == *j));
            if let Some(joint) = driven {
                return Err(invalid(format!(
                    "actuator {:?} pulls along tendon {:?}, which spans {joint:?}, also driven by an actuator of its own: one of the two is modelled",
                    a.name.as_deref().unwrap_or("(unnamed)"),
                    tendons[t].name
                )));
            }
        }
        Ok(Self {
            tendons,
            equalities,
            laws,
        })
    }

    /// Whether any actuator needs this module's stepping: a tendon's, or a filtered one.
    pub fn drives_any(&self) -> bool {
        self.laws
            .iter()
            .any(|l| l.tendon.is_some() || l.filter.is_some())
    }
}

fn law(
    a: &Actuator,
    i: usize,
    tendon: &impl Fn(&str, &str) -> Result<usize, ModelError>,
) -> Result<ForceLaw, ModelError> {
    let name = a.name.clone().unwrap_or_else(|| format!("actuator{i}"));
    let invalid = |m: &str| ModelError::Invalid(format!("actuator {name:?} {m}"));
    let gear = a.gear[0] as f32;
    let (gain, bias) = match a.kind {
        ActuatorKind::Motor => (gear, [0.0; 3]),
        ActuatorKind::Position => {
            let kp = a.kp.unwrap_or(1.0) as f32;
            let kv = a.kv.unwrap_or(0.0) as f32;
            (kp, [0.0, -kp, -kv])
        }
        ActuatorKind::General => {
            if a.gain_type.as_deref().is_some_and(|g| g != "fixed") {
                return Err(invalid("has a gain type other than `fixed`"));
            }
            let prm = |v: &[f64], k: usize| v.get(k).copied().unwrap_or(0.0) as f32;
            let gain = if a.gainprm.is_empty() {
                1.0
            } else {
                prm(&a.gainprm, 0)
            };
            let bias = match a.bias_type.as_deref() {
                None | Some("none") => [0.0; 3],
                Some("affine") => [prm(&a.biasprm, 0), prm(&a.biasprm, 1), prm(&a.biasprm, 2)],
                Some(other) => return Err(invalid(&format!("has bias type {other:?}"))),
            };
            (gain, bias)
        }
        _ => return Err(invalid("is of a kind that is not driven")),
    };
    let filter = match a.dyn_type.as_deref() {
        None | Some("none") => None,
        Some("filter") => match a.dynprm.first() {
            Some(&tau) if tau > 0.0 && tau.is_finite() => Some(tau as f32),
            _ => return Err(invalid("has a filter without a positive time constant")),
        },
        Some(other) => return Err(invalid(&format!("has activation dynamics {other:?}"))),
    };
    let force_range = match (a.force_limited, a.force_range) {
        (Tristate::False, _) | (_, None) => None,
        (_, Some(r)) => Some([r[0] as f32, r[1] as f32]),
    };
    let tendon = match (&a.tendon, &a.joint) {
        (Some(t), None) => Some(tendon(t, &format!("actuator {name:?}"))?),
        (None, Some(_)) => None,
        _ => return Err(invalid("must act on one joint or one fixed tendon")),
    };
    Ok(ForceLaw {
        tendon,
        gear,
        gain,
        bias,
        filter,
        force_range,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn servo(filter: Option<f32>) -> ForceLaw {
        ForceLaw {
            tendon: Some(0),
            gear: 1.0,
            gain: 1000.0,
            bias: [0.0, -1000.0, 0.0],
            filter,
            force_range: Some([-50.0, 50.0]),
        }
    }

    #[test]
    fn an_affine_servo_pulls_towards_its_activation_within_its_force_range() {
        let s = servo(None);
        assert_eq!(s.force(0.02, 0.0, 0.0), 20.0);
        assert_eq!(s.force(0.0, 0.01, 5.0), -10.0);
        assert_eq!(s.force(1.0, 0.0, 0.0), 50.0);
    }

    #[test]
    fn a_filtered_activation_follows_its_control_with_the_time_constant() {
        let s = servo(Some(0.1));
        let (mut act, dt) = (0.0, 0.005);
        for _ in 0..20 {
            act = s.activate(act, 1.0, dt);
        }
        // After one time constant: 1 - (1 - dt/tau)^20 = 0.642 (exactly 1 - 1/e = 0.632).
        assert!((act - 0.642).abs() < 1e-3, "{act}");
        assert_eq!(servo(None).activate(0.3, 0.7, dt), 0.7);
    }
}
