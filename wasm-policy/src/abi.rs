//! The contract between a policy module and its host, ABI version 1.
//!
//! The module imports nothing and exports its `memory` and the functions of [`EXPORTS`].
//! The host writes raw observations (f32, little-endian) at `obs_ptr()`, calls
//! `act(mode)`, and reads actions in the task's units at `action_ptr()`.

use serde::{Deserialize, Serialize};

pub const ABI_VERSION: i32 = 1;

/// The custom section that carries [`Metadata`] as JSON.
pub const METADATA_SECTION: &str = "gage.policy";

/// `act(mode)`: the mean, or the most probable bin of each action dimension.
pub const MODE_DETERMINISTIC: i32 = 0;
/// `act(mode)`: GAGE sampling at the current flatness floor.
pub const MODE_STOCHASTIC: i32 = 1;

/// `act` returns 0, or one of these.
pub const ERR_BAD_MODE: i32 = -1;
/// An observation was NaN or infinite; the actions were not written.
pub const ERR_NON_FINITE_OBSERVATION: i32 = -2;

/// A WebAssembly value type, as far as the ABI uses them.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Ty {
    I32,
    I64,
    F32,
}

/// One exported function: name, parameters, results.
pub struct Export {
    pub name: &'static str,
    pub params: &'static [Ty],
    pub results: &'static [Ty],
}

const fn export(name: &'static str, params: &'static [Ty], results: &'static [Ty]) -> Export {
    Export {
        name,
        params,
        results,
    }
}

/// Every function the ABI requires, with its signature.
pub const EXPORTS: &[Export] = &[
    export("abi_version", &[], &[Ty::I32]),
    export("obs_dim", &[], &[Ty::I32]),
    export("action_dim", &[], &[Ty::I32]),
    export("obs_ptr", &[], &[Ty::I32]),
    export("action_ptr", &[], &[Ty::I32]),
    export("seed", &[Ty::I64], &[]),
    export("set_goal_achievement", &[Ty::F32], &[]),
    export("act", &[Ty::I32], &[Ty::I32]),
];

/// The exported memory's name.
pub const MEMORY: &str = "memory";

/// One observation or action component with its bounds in the task's units.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Component {
    pub name: String,
    pub low: Option<f32>,
    pub high: Option<f32>,
}

/// The flatness floor a module samples at: from `g` at export, until the host calls
/// `set_goal_achievement`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Floor {
    /// Goal achievement g in [0, 1], as eqs. 2 and 5 take it. A policy trained under one
    /// of the control schedules (a constant or a linear floor) carries the schedule's
    /// position at export instead (0 for a constant floor, the fraction of the run done
    /// for a linear one), so that it samples at the floor its training ended on.
    pub g: f32,
    /// Continuous: sigma_LB = sigma0 (1 - g) (eq. 2), in policy units ([-1, 1] actions).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sigma_lb: Option<f32>,
    /// Discrete under GAGE: delta_z,LB (eq. 5).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub delta_z_lb: Option<f32>,
    /// Discrete under GAGE: the guaranteed minimum bin probability (section 3.3).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub min_probability: Option<f32>,
}

/// What the `gage.policy` section says about a module.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Metadata {
    pub abi_version: i32,
    pub task: String,
    /// `ppo` or `sac`.
    pub algorithm: String,
    /// `{"type": "continuous"}` or `{"type": "discrete", "bins": K}`, as in the spec.
    pub action_space: serde_json::Value,
    /// The job spec the policy was trained from (JSON, as submitted after defaults).
    pub spec: serde_json::Value,
    pub observations: Vec<Component>,
    pub actions: Vec<Component>,
    pub floor: Floor,
    /// The training job, when the service trained it.
    pub job_id: Option<String>,
}

impl Metadata {
    /// Metadata naming only a task (no spec, no components), for modules made outside a
    /// training run: tests and benchmarks.
    pub fn bare(task: &str, algorithm: &str, g: f32) -> Self {
        Self {
            abi_version: ABI_VERSION,
            task: task.into(),
            algorithm: algorithm.into(),
            action_space: serde_json::json!({"type": "continuous"}),
            spec: serde_json::json!({}),
            observations: vec![],
            actions: vec![],
            floor: Floor {
                g,
                sigma_lb: None,
                delta_z_lb: None,
                min_probability: None,
            },
            job_id: None,
        }
    }
}
