//! The job spec: what a user submits, with the paper's defaults and validation.
//!
//! One type serves `gage train` and the HTTP service. Parsing reports the JSON path of a
//! malformed field; [`JobSpec::validate`] reports every semantic problem at once, each
//! with its field path and the reason.

use serde::{Deserialize, Serialize};

use crate::model;
use crate::rl::gage::FloorSchedule;
use crate::rl::maxinfo::MaxInfoParams;
use crate::rl::ppo::PpoConfig;
use crate::rl::rnd::RndParams;
use crate::rl::sac::SacConfig;
use crate::tasks::forward::ForwardParams;
use crate::tasks::velocity_tracking::VelocityTrackingParams;
use crate::tasks::{self, TaskInfo, TaskParams, TaskSource};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JobSpec {
    /// A task name from the catalog (`gage tasks`), or, with `model`, the template to
    /// put over the model (`forward` or `velocity_tracking`).
    pub task: String,
    /// The user's robot that `task` is a template over.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub model: Option<ModelTask>,
    #[serde(default)]
    pub task_params: TaskParams,
    #[serde(default)]
    pub algorithm: Algorithm,
    #[serde(default)]
    pub action_space: ActionSpace,
    #[serde(default)]
    pub exploration: Exploration,
    /// Where per-episode goal achievement comes from; `goal_terms` when the task declares
    /// goal terms.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub goal: Option<GoalSource>,
    /// Environment steps to train for, summed over all parallel environments.
    pub total_steps: u64,
    #[serde(default)]
    pub seed: u64,
    /// Parallel environments (table 4: 1024).
    #[serde(default = "default_num_envs")]
    pub num_envs: usize,
    /// PPO hyper-parameters (used when `algorithm` is `ppo`).
    #[serde(default)]
    pub ppo: PpoConfig,
    /// SAC hyper-parameters (used when `algorithm` is `sac`).
    #[serde(default)]
    pub sac: SacConfig,
    /// For the job system: attempts in a row that may die (a lease expired) before
    /// storing a checkpoint, after which the job fails. An attempt that stores one does
    /// not count. The server's default when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_attempts: Option<u32>,
}

/// A template's model and parameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelTask {
    /// The model's id: the sha256 of its files (`POST /v1/models` returns it, `gage
    /// model inspect` prints it). `gage train --model FILE` fills it in when absent.
    #[serde(default)]
    pub id: String,
    /// The `forward` template's parameters.
    #[serde(default)]
    pub forward: ForwardParams,
    /// The `velocity_tracking` template's parameters.
    #[serde(default, skip_serializing_if = "is_default")]
    pub velocity_tracking: VelocityTrackingParams,
}

fn is_default<T: Default + PartialEq>(v: &T) -> bool {
    *v == T::default()
}

/// The most attempts in a row without progress a spec may allow.
pub const MAX_ATTEMPTS_LIMIT: u32 = 100;

/// The step budget of [`JobSpec::template`], a placeholder for the user to set: the
/// examples train the classic tasks for 20 000 (SAC) to 1 000 000 steps, locomotion
/// takes millions.
pub const TEMPLATE_TOTAL_STEPS: u64 = 1_000_000;

fn default_num_envs() -> usize {
    1024
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Algorithm {
    #[default]
    Ppo,
    Sac,
}

/// Continuous Gaussian actions, or each dimension discretized into `bins` evenly spaced
/// values over its bounds with one categorical per dimension (Tang & Agrawal 2020).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum ActionSpace {
    /// (Braces, not a unit variant: serde lets a tagged unit variant ignore unknown
    /// fields.)
    Continuous {},
    Discrete {
        #[serde(default = "default_bins")]
        bins: usize,
    },
}

impl Default for ActionSpace {
    fn default() -> Self {
        ActionSpace::Continuous {}
    }
}

impl ActionSpace {
    /// Problems with the section, by field within it.
    fn problems(&self) -> Vec<(String, String)> {
        let mut p = Vec::new();
        if let ActionSpace::Discrete { bins } = *self {
            if bins < 2 {
                p.push(("bins".into(), "must be >= 2".into()));
            }
            if bins > 255 {
                p.push(("bins".into(), "must be <= 255".into()));
            }
        }
        p
    }
}

fn default_bins() -> usize {
    11
}

/// How the policy keeps exploring.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum Exploration {
    /// GAGE: a flatness floor that falls as goal achievement rises; no entropy term.
    Gage(GageParams),
    /// The maximum-entropy baseline. PPO: an entropy bonus with coefficient `coef`
    /// (required). SAC: a fixed temperature `coef`, or, without it, SAC-v2's temperature
    /// tuned towards `sac.target_entropy`.
    Entropy {
        #[serde(default, skip_serializing_if = "Option::is_none")]
        coef: Option<f64>,
    },
    /// Random Network Distillation (PPO only): a novelty bonus from a predictor trained
    /// to match a fixed random network on the visited states (`rl::rnd`).
    Rnd(RndParams),
    /// MaxInfoSAC (SAC only): an information-gain bonus from the disagreement of an
    /// ensemble of dynamics models, traded off against the entropy automatically
    /// (`rl::maxinfo`).
    Maxinfo(MaxInfoParams),
    /// Neither.
    None {},
}

impl Default for Exploration {
    fn default() -> Self {
        Exploration::Gage(GageParams::default())
    }
}

impl Exploration {
    /// Problems with the section for `algorithm`, by field within it; `obs_dim` sizes
    /// RND's networks when the task is known.
    fn problems(&self, algorithm: Algorithm, obs_dim: Option<usize>) -> Vec<(String, String)> {
        let only =
            |name: &str, message: &str| vec![("type".to_string(), format!("{name} {message}"))];
        match self {
            Exploration::Gage(g) => g.problems(),
            Exploration::Entropy { coef } => match coef {
                Some(c) if !(*c >= 0.0 && c.is_finite()) => {
                    vec![("coef".into(), "must be >= 0".into())]
                }
                None if algorithm == Algorithm::Ppo => {
                    vec![("coef".into(), "required for ppo".into())]
                }
                _ => Vec::new(),
            },
            Exploration::Rnd(r) => {
                let mut p = r.problems(obs_dim);
                if algorithm != Algorithm::Ppo {
                    p.splice(
                        0..0,
                        only(
                            "rnd",
                            "is PPO's novelty baseline; for sac use gage, entropy, maxinfo or none",
                        ),
                    );
                }
                p
            }
            Exploration::Maxinfo(m) => {
                let mut p = m.problems();
                if algorithm != Algorithm::Sac {
                    p.splice(
                        0..0,
                        only(
                            "maxinfo",
                            "is SAC's information-gain baseline; for ppo use gage, entropy, rnd or none",
                        ),
                    );
                }
                p
            }
            Exploration::None {} => Vec::new(),
        }
    }

    /// The goal-achievement averaging factor (GAGE's `lambda`; 0.9 for the baselines,
    /// whose g is logged but not used).
    pub fn lambda(&self) -> f64 {
        match self {
            Exploration::Gage(g) => g.lambda,
            _ => default_lambda(),
        }
    }
}

/// GAGE's hyper-parameters (paper section 3.2, appendix D.2).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GageParams {
    /// sigma_LB at g = 0 for continuous actions (eq. 2); 0.5 for PPO, 1.0 for SAC
    /// (appendix D.2) when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigma0: Option<f64>,
    /// Goal-achievement moving-average factor: g <- lambda g + (1 - lambda) g_e.
    /// The paper gives no value; 0.9 tracks a change within about ten updates.
    #[serde(default = "default_lambda")]
    pub lambda: f64,
    /// delta_z,LB at g = 0 for discrete actions (eq. 5).
    #[serde(default = "default_delta_z0")]
    pub delta_z0: f64,
    /// delta_z,LB at g = 1 for discrete actions (eq. 5).
    #[serde(default = "default_delta_z1")]
    pub delta_z1: f64,
    /// alpha of the logit L2 penalty (eq. 6), discrete actions only.
    #[serde(default = "default_logit_l2")]
    pub logit_l2: f64,
    /// L2 penalty on SAC's pre-tanh actor mean (section 4.1), SAC only.
    #[serde(default = "default_alpha_mean")]
    pub alpha_mean: f64,
    /// How the floor moves: `adaptive` (GAGE, eqs. 2 and 5 at the tracked g), or the
    /// controls `constant` (the g = 0 floor throughout) and `linear` (as if g rose evenly
    /// from 0 to 1 over `total_steps`).
    #[serde(default)]
    pub floor: FloorSchedule,
}

impl GageParams {
    /// Problems with the parameters, by field.
    fn problems(&self) -> Vec<(String, String)> {
        let mut p = Vec::new();
        let mut bad = |field: &str, message: &str| p.push((field.to_string(), message.to_string()));
        if let Some(s0) = self.sigma0 {
            if !(s0 > 0.0 && s0.is_finite()) {
                bad("sigma0", "must be > 0");
            }
        }
        if !(0.0..1.0).contains(&self.lambda) {
            bad("lambda", "must be in [0, 1)");
        }
        if self.delta_z0.is_nan() || self.delta_z0 >= 0.0 {
            bad("delta_z0", "must be < 0");
        }
        if self.delta_z1.is_nan() || self.delta_z1 >= self.delta_z0 {
            bad("delta_z1", "must be < delta_z0");
        }
        if !(self.logit_l2 >= 0.0 && self.logit_l2.is_finite()) {
            bad("logit_l2", "must be >= 0");
        }
        if !(self.alpha_mean >= 0.0 && self.alpha_mean.is_finite()) {
            bad("alpha_mean", "must be >= 0");
        }
        p
    }

    pub fn sigma0(&self, algorithm: Algorithm) -> f64 {
        self.sigma0.unwrap_or(match algorithm {
            Algorithm::Ppo => 0.5,
            Algorithm::Sac => 1.0,
        })
    }
}

fn default_lambda() -> f64 {
    0.9
}
fn default_delta_z0() -> f64 {
    -4.0
}
fn default_delta_z1() -> f64 {
    -15.0
}
fn default_logit_l2() -> f64 {
    0.01
}
fn default_alpha_mean() -> f64 {
    0.01
}

impl Default for GageParams {
    fn default() -> Self {
        Self {
            sigma0: None,
            lambda: default_lambda(),
            delta_z0: default_delta_z0(),
            delta_z1: default_delta_z1(),
            logit_l2: default_logit_l2(),
            alpha_mean: default_alpha_mean(),
            floor: FloorSchedule::default(),
        }
    }
}

/// The source of per-episode goal achievement g_e.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "source", rename_all = "snake_case", deny_unknown_fields)]
pub enum GoalSource {
    /// The task's goal reward terms over their maximum for the full episode. (Braces, not
    /// a unit variant: serde lets a tagged unit variant ignore unknown fields.)
    GoalTerms {},
    /// The episode's total return over an estimated best return (paper 4.1).
    TargetReturn { g_hat: f64 },
}

impl GoalSource {
    /// Problems with the section, by field within it.
    fn problems(&self) -> Vec<(String, String)> {
        match self {
            GoalSource::TargetReturn { g_hat } if !(*g_hat > 0.0 && g_hat.is_finite()) => {
                vec![("g_hat".into(), "must be > 0".into())]
            }
            _ => Vec::new(),
        }
    }
}

impl std::fmt::Display for Problem {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.field, self.message)
    }
}

/// One problem with a spec: the field path (`exploration.sigma0`) and why.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Problem {
    pub field: String,
    pub message: String,
}

#[derive(Debug, thiserror::Error, PartialEq)]
#[error("invalid job spec: {}", .problems.iter().map(|p| format!("{}: {}", p.field, p.message)).collect::<Vec<_>>().join("; "))]
pub struct SpecError {
    pub problems: Vec<Problem>,
}

impl JobSpec {
    /// GAGE's parameters, when the spec explores with GAGE.
    pub fn gage(&self) -> Option<&GageParams> {
        match &self.exploration {
            Exploration::Gage(g) => Some(g),
            _ => None,
        }
    }

    /// What stands for g in eqs. 2 and 5 after `env_steps` at goal achievement `g`: `g`
    /// under the adaptive floor (and without GAGE), the control schedule's position
    /// otherwise.
    pub fn floor_position(&self, g: f64, env_steps: u64) -> f64 {
        self.gage()
            .map_or(g, |p| p.floor.position(g, env_steps, self.total_steps))
    }

    /// Parses and validates; every error names the field it is about.
    pub fn from_json(text: &str) -> Result<Self, SpecError> {
        let de = &mut serde_json::Deserializer::from_str(text);
        let spec: JobSpec = serde_path_to_error::deserialize(de).map_err(|e| {
            let path = e.path().to_string();
            let inner = e.into_inner();
            let field = if path == "." { String::new() } else { path };
            SpecError {
                problems: vec![Problem {
                    field,
                    message: inner.to_string(),
                }],
            }
        })?;
        spec.validate()?;
        Ok(spec)
    }

    /// The spec a policy module is evaluated under when it carries none: `task` with
    /// every default (the step count is never used by an evaluation).
    pub fn defaults_for(task: &str) -> Result<Self, SpecError> {
        Self::from_json(&serde_json::json!({ "task": task, "total_steps": 1 }).to_string())
    }

    /// The spec a new job starts from: `task` (a template over the model `model`, when
    /// given) trained by `algorithm`, every field at its default. `total_steps` has no
    /// default; [`TEMPLATE_TOTAL_STEPS`] stands in for it, to be edited.
    pub fn template(
        task: &str,
        algorithm: Algorithm,
        model: Option<&str>,
    ) -> Result<Self, SpecError> {
        let spec = serde_json::json!({
            "task": task,
            "algorithm": algorithm,
            "model": model.map(|id| serde_json::json!({ "id": id })),
            "total_steps": TEMPLATE_TOTAL_STEPS,
        });
        Self::from_json(&spec.to_string())
    }

    /// The spec as a user edits it: the sections it reads in full, defaults included, and
    /// those it never reads (the other algorithm's, the other template's) left out.
    pub fn editable(&self) -> serde_json::Value {
        let mut body = serde_json::json!(self);
        let unused = match self.algorithm {
            Algorithm::Ppo => "sac",
            Algorithm::Sac => "ppo",
        };
        if let Some(fields) = body.as_object_mut() {
            fields.remove(unused);
        }
        if let Some(m) = &self.model {
            let used = if self.task == "velocity_tracking" {
                serde_json::json!({ "id": m.id, "velocity_tracking": m.velocity_tracking })
            } else {
                serde_json::json!({ "id": m.id, "forward": m.forward })
            };
            body["model"] = used;
        }
        body
    }

    /// What the spec's environments are. A model task needs its model loaded in this
    /// process ([`model::cache`]); its absence is a problem at `model.id`.
    pub fn task_source(&self) -> Result<TaskSource, Problem> {
        match &self.model {
            None => TaskSource::catalog(&self.task).ok_or_else(|| Problem {
                field: "task".into(),
                message: if tasks::TEMPLATES.contains(&self.task.as_str()) {
                    format!(
                        "`{}` is a template: give `model` with the model's id",
                        self.task
                    )
                } else {
                    format!(
                        "unknown task `{}`; known tasks: {}",
                        self.task,
                        tasks::names().join(", ")
                    )
                },
            }),
            Some(m) => {
                if !tasks::TEMPLATES.contains(&self.task.as_str()) {
                    return Err(Problem {
                        field: "task".into(),
                        message: format!(
                            "with `model`, the task is a template: {}",
                            tasks::TEMPLATES.join(", ")
                        ),
                    });
                }
                if m.id.is_empty() {
                    return Err(Problem {
                        field: "model.id".into(),
                        message: "required: the model's id".into(),
                    });
                }
                if !model::files::is_id(&m.id) {
                    return Err(Problem {
                        field: "model.id".into(),
                        message: "not a model id (64 lowercase hex digits)".into(),
                    });
                }
                let loaded = model::cache::get(&m.id).ok_or_else(|| Problem {
                    field: "model.id".into(),
                    message: format!("no model `{}` is loaded", m.id),
                })?;
                Ok(match self.task.as_str() {
                    "velocity_tracking" => {
                        TaskSource::velocity_tracking(loaded, m.velocity_tracking.clone())
                    }
                    _ => TaskSource::forward(loaded, m.forward.clone()),
                })
            }
        }
    }

    /// The catalog entry of the spec's task, when [`Self::task_source`] finds it.
    pub fn task_info(&self) -> Option<TaskInfo> {
        self.task_source().ok().map(|s| s.info().clone())
    }

    /// The goal-achievement source in force: the spec's, else the task's goal terms.
    pub fn goal_source(&self) -> GoalSource {
        self.goal.clone().unwrap_or(GoalSource::GoalTerms {})
    }

    /// Problems with `model`: its template's section (the other one, given, would be
    /// ignored), and whether the model suits the template.
    fn model_problems(&self) -> Vec<Problem> {
        let mut p = Vec::new();
        let mut bad = |field: &str, message: String| {
            p.push(Problem {
                field: field.into(),
                message,
            })
        };
        if let Some(m) = &self.model {
            let loaded = model::cache::get(&m.id);
            let loaded = loaded.as_deref();
            // Each template reads its own section; the other one, given, would be ignored.
            let (used, unused, problems) = match self.task.as_str() {
                "velocity_tracking" => (
                    "velocity_tracking",
                    ("forward", m.forward != ForwardParams::default()),
                    m.velocity_tracking.problems(loaded),
                ),
                _ => (
                    "forward",
                    (
                        "velocity_tracking",
                        m.velocity_tracking != VelocityTrackingParams::default(),
                    ),
                    m.forward.problems(loaded),
                ),
            };
            for (field, message) in problems {
                bad(&format!("model.{used}.{field}"), message);
            }
            if let (name, true) = unused {
                bad(
                    &format!("model.{name}"),
                    format!("the `{name}` template's parameters, but the task is `{used}`"),
                );
            }
            if self.task == "velocity_tracking" {
                if let Some(message) = loaded.and_then(tasks::velocity_tracking::unsupported) {
                    bad("model.id", message);
                }
            }
        }
        p
    }

    /// Checks everything serde cannot, and returns all problems found.
    pub fn validate(&self) -> Result<(), SpecError> {
        let mut p = self.model_problems();
        let mut bad = |field: &str, message: String| {
            p.push(Problem {
                field: field.into(),
                message,
            })
        };
        // A model's reward terms are known where it is loaded: the server loads the
        // tenant's model before it validates a submission, and a spec read back later
        // (a claim, a stored sweep) was validated so then.
        let unloaded = self.model.as_ref().is_some_and(|m| {
            model::files::is_id(&m.id)
                && tasks::TEMPLATES.contains(&self.task.as_str())
                && model::cache::get(&m.id).is_none()
        });
        let source = self.task_source();
        let info = source.as_ref().ok().map(|s| s.info().clone());
        match &source {
            Err(_) if unloaded => {}
            Err(problem) => bad(&problem.field, problem.message.clone()),
            Ok(source) => {
                let info = source.info();
                for name in self.task_params.weights.keys() {
                    if !info.reward_terms.iter().any(|t| &t.name == name) {
                        let known: Vec<_> =
                            info.reward_terms.iter().map(|t| t.name.as_str()).collect();
                        bad(
                            &format!("task_params.weights.{name}"),
                            format!("no such reward term; terms: {}", known.join(", ")),
                        );
                    }
                }
                if matches!(self.goal_source(), GoalSource::GoalTerms {}) && !info.has_goal_terms()
                {
                    bad(
                        "goal",
                        "the task declares no goal terms: give `target_return` with `g_hat`".into(),
                    );
                }
            }
        }
        let obs_dim = info.as_ref().map(|i| i.obs_dim());
        let sections = [
            ("task_params", self.task_params.problems()),
            ("action_space", self.action_space.problems()),
            (
                "exploration",
                self.exploration.problems(self.algorithm, obs_dim),
            ),
            (
                "goal",
                self.goal
                    .as_ref()
                    .map(GoalSource::problems)
                    .unwrap_or_default(),
            ),
        ];
        for (section, problems) in sections {
            for (field, message) in problems {
                bad(&format!("{section}.{field}"), message);
            }
        }
        if self.total_steps == 0 {
            bad("total_steps", "must be > 0".into());
        }
        if self.num_envs == 0 {
            bad("num_envs", "must be >= 1".into());
        }
        if self.num_envs > 65_536 {
            bad("num_envs", "must be <= 65536".into());
        }
        if let Some(n) = self.max_attempts {
            if !(1..=MAX_ATTEMPTS_LIMIT).contains(&n) {
                bad(
                    "max_attempts",
                    format!("must be in 1..={MAX_ATTEMPTS_LIMIT}"),
                );
            }
        }
        match self.algorithm {
            Algorithm::Ppo => {
                for (field, message) in self.ppo.problems(self.num_envs) {
                    bad(&format!("ppo.{field}"), message);
                }
            }
            Algorithm::Sac => {
                for (field, message) in self.sac.problems() {
                    bad(&format!("sac.{field}"), message);
                }
                if matches!(self.action_space, ActionSpace::Discrete { .. }) {
                    bad(
                        "action_space",
                        "sac supports continuous actions only".into(),
                    );
                }
            }
        }
        if p.is_empty() {
            Ok(())
        } else {
            Err(SpecError { problems: p })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fields(text: &str) -> Vec<String> {
        JobSpec::from_json(text)
            .expect_err("spec must be rejected")
            .problems
            .into_iter()
            .map(|p| p.field)
            .collect()
    }

    #[test]
    fn minimal_spec_takes_the_papers_defaults() {
        let s = JobSpec::from_json(r#"{"task": "pendulum", "total_steps": 1000}"#).unwrap();
        assert_eq!(s.num_envs, 1024);
        assert_eq!(s.ppo.learning_rate, 5e-4);
        assert_eq!(s.ppo.actor_hidden, vec![400, 200, 400]);
        assert_eq!(s.exploration, Exploration::Gage(GageParams::default()));
        assert_eq!(s.goal_source(), GoalSource::GoalTerms {});
    }

    #[test]
    fn a_template_is_a_valid_spec_of_its_task_and_algorithm() {
        let s = JobSpec::template("pendulum", Algorithm::Sac, None).unwrap();
        assert_eq!((s.task.as_str(), s.algorithm), ("pendulum", Algorithm::Sac));
        assert_eq!(s.total_steps, TEMPLATE_TOTAL_STEPS);
        assert_eq!(s.sac, SacConfig::default());
        let id = "ab".repeat(32);
        let on_model = JobSpec::template("forward", Algorithm::Ppo, Some(&id)).unwrap();
        assert_eq!(on_model.model.map(|m| m.id), Some(id.clone()));
        let editable = JobSpec::template("velocity_tracking", Algorithm::Sac, Some(&id))
            .unwrap()
            .editable();
        assert!(editable.get("ppo").is_none() && editable["sac"].is_object());
        assert!(editable["model"].get("forward").is_none());
        assert!(editable["model"]["velocity_tracking"]["stiffness"].is_number());
        let e = JobSpec::template("nope", Algorithm::Ppo, None).unwrap_err();
        assert_eq!(e.problems[0].field, "task");
    }

    #[test]
    fn round_trips_through_json() {
        let text = r#"{"task": "cartpole", "total_steps": 10, "action_space": {"type": "discrete"},
            "exploration": {"type": "entropy", "coef": 0.01}, "goal": {"source": "target_return", "g_hat": 500}}"#;
        let s = JobSpec::from_json(text).unwrap();
        assert_eq!(s.action_space, ActionSpace::Discrete { bins: 11 });
        let again = JobSpec::from_json(&serde_json::to_string(&s).unwrap()).unwrap();
        assert_eq!(s, again);
    }

    #[test]
    fn bad_specs_name_their_field() {
        assert_eq!(fields(r#"{"task": "nope", "total_steps": 1}"#), ["task"]);
        assert_eq!(
            fields(r#"{"task": "pendulum", "total_steps": 1, "colour": 3}"#),
            ["colour"]
        );
        let e = JobSpec::from_json(r#"{"task": "pendulum", "total_steps": 1, "colour": 3}"#)
            .unwrap_err();
        assert!(e.to_string().contains("colour"), "{e}");
        assert_eq!(
            fields(
                r#"{"task": "pendulum", "total_steps": 1, "exploration": {"type": "gage", "sigma0": 0}}"#
            ),
            ["exploration.sigma0"]
        );
        assert_eq!(
            fields(
                r#"{"task": "pendulum", "total_steps": 1, "exploration": {"type": "gage", "sigma0": -1, "lambda": 2}}"#
            ),
            ["exploration.sigma0", "exploration.lambda"]
        );
        assert_eq!(
            fields(
                r#"{"task": "pendulum", "total_steps": 1, "action_space": {"type": "discrete", "bins": 1}}"#
            ),
            ["action_space.bins"]
        );
        assert_eq!(
            fields(r#"{"task": "pendulum", "total_steps": 0}"#),
            ["total_steps"]
        );
        assert_eq!(
            fields(r#"{"task": "pendulum", "total_steps": "many"}"#),
            ["total_steps"]
        );
        assert_eq!(
            fields(r#"{"task": "pendulum", "total_steps": 5, "ppo": {"learning_rate": -1}}"#),
            ["ppo.learning_rate"]
        );
        assert_eq!(
            fields(r#"{"task": "pendulum", "total_steps": 5, "ppo": {"gamma": 0.9, "epochs": 3}}"#),
            ["ppo.epochs"]
        );
        assert_eq!(
            fields(
                r#"{"task": "pendulum", "total_steps": 5, "task_params": {"weights": {"speed": 1}}}"#
            ),
            ["task_params.weights.speed"]
        );
        assert_eq!(
            fields(
                r#"{"task": "pendulum", "total_steps": 5, "exploration": {"type": "gage", "coef": 1}}"#
            ),
            ["exploration"]
        );
        let e = JobSpec::from_json(
            r#"{"task": "pendulum", "total_steps": 5, "exploration": {"type": "gage", "coef": 1}}"#,
        )
        .unwrap_err();
        assert!(e.to_string().contains("unknown field `coef`"), "{e}");
    }
}
