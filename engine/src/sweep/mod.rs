//! A sweep: one base job spec, a grid of values at dotted paths into it, and seeds. It
//! expands into configurations (one per grid point) times seeds, every child a complete
//! job spec, all validated before anything runs. `stats` holds what a sweep's summary
//! computes over the seeds of a configuration.
//!
//! The grid keeps the order it is written in: the first configuration takes every
//! entry's first value (the reference the others are compared against), and the last
//! entry varies fastest.

pub mod hypotheses;
pub mod stats;
pub mod summary;

use serde::de::{MapAccess, Visitor};
use serde::{Deserialize, Deserializer, Serialize, Serializer};
use serde_json::{Map, Value};

use crate::spec::{JobSpec, Problem, SpecError};

/// Most children one sweep may expand to (configurations x seeds).
pub const MAX_CHILDREN: usize = 500;
/// Most seeds per configuration.
pub const MAX_SEEDS: usize = 100;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepSpec {
    pub name: String,
    /// A job spec (JSON); each child is it with the grid's values set and its seed.
    pub base: Value,
    /// Dotted paths into the spec (`exploration.sigma0`, `task_params.weights.torque`, or
    /// a whole `exploration`) with the values to try, in the order written. A path
    /// through an object the base lacks creates it (so a base that varies
    /// `exploration.sigma0` names its `exploration.type`).
    #[serde(default)]
    pub grid: Grid,
    pub seeds: Seeds,
    /// What counts as a success for one child, for the success fraction.
    #[serde(default)]
    pub success: Option<SuccessRule>,
    /// What counts as a success for a child's policy module run deterministically: a
    /// rule on `policy_return` or `policy_goal_achievement`.
    #[serde(default)]
    pub policy_success: Option<SuccessRule>,
    /// Training metrics summarized beside the return and goal achievement (GAGE's
    /// `sigma_mean`, `sigma_lb`, `sigma_clamp_fraction`, a task's `gym_return`, ...).
    #[serde(default)]
    pub metrics: Vec<ExtraMetric>,
    /// How fast each configuration gets somewhere: per child, the environment steps of
    /// the first logged row at which a metric reaches a threshold.
    #[serde(default)]
    pub steps_to: Vec<StepsToRule>,
    /// The comparisons the sweep is run to make, fixed in the file before it runs. Each
    /// is tested like the summary's tests (two-sided Mann-Whitney U over the seeds);
    /// `gage sweep` adjusts the p-values of every hypothesis of the files it is given
    /// together (Holm), so a campaign's files run in one command share one correction.
    #[serde(default)]
    pub hypotheses: Vec<Hypothesis>,
}

/// One pre-registered comparison: `configuration` against `against` on `metric` (a
/// summary metric: `goal_achievement`, `policy_goal_achievement`, a further metric's
/// label, ...).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Hypothesis {
    /// What the comparison asks, in words.
    pub name: String,
    pub metric: String,
    pub configuration: usize,
    pub against: usize,
}

/// The grid entries in document order.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Grid(pub Vec<(String, Vec<Value>)>);

/// Seeds as a list, or a count (1..=count).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Seeds {
    List(Vec<u64>),
    Count(usize),
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SuccessRule {
    /// A metric of the child's final row (`goal_achievement`, `episode_return`, ...).
    pub metric: String,
    pub at_least: f64,
}

/// A further metric to summarize, by its final value (the mean of the last tenth of the
/// rows, as for the return) or by its mean over the whole run (`over: "run"`: e.g. the
/// fraction of all updates in which GAGE's clamp fired).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExtraMetric {
    pub name: String,
    #[serde(default)]
    pub over: Over,
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Over {
    #[default]
    Final,
    Run,
}

impl ExtraMetric {
    /// How the summary names it: the metric, with " (run mean)" for `over: "run"`.
    pub fn label(&self) -> String {
        match self.over {
            Over::Final => self.name.clone(),
            Over::Run => format!("{} (run mean)", self.name),
        }
    }
}

/// "Steps to": the first logged row whose `metric` is at least `at_least`, a number, or
/// `"c0"` for configuration 0's mean final value of the metric (the paper's figure 5
/// counts the steps each agent needs to reach SAC's final return).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StepsToRule {
    pub metric: String,
    pub at_least: Threshold,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Threshold {
    Value(f64),
    /// Only `"c0"` is valid; checked with the sweep's shape.
    Reference(String),
}

/// One grid point: the values set, in grid order.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Configuration {
    pub index: usize,
    pub values: Vec<(String, Value)>,
}

/// One child job: its configuration, its seed and its spec.
#[derive(Clone, Debug, PartialEq)]
pub struct Child {
    pub configuration: usize,
    pub seed: u64,
    pub spec: JobSpec,
}

/// The expanded sweep.
#[derive(Clone, Debug, PartialEq)]
pub struct Expansion {
    pub configurations: Vec<Configuration>,
    /// Configuration-major: every seed of configuration 0, then of 1, ...
    pub children: Vec<Child>,
}

impl Configuration {
    /// `c<i> (path = value, ...)`, or `c<i> (base)` without grid values: how summaries
    /// and curves name it.
    pub fn label(&self) -> String {
        let values: Vec<String> = self
            .values
            .iter()
            .map(|(k, v)| format!("{k} = {v}"))
            .collect();
        if values.is_empty() {
            format!("c{} (base)", self.index)
        } else {
            format!("c{} ({})", self.index, values.join(", "))
        }
    }
}

impl Seeds {
    pub fn list(&self) -> Vec<u64> {
        match self {
            Seeds::List(v) => v.clone(),
            Seeds::Count(n) => (1..=*n as u64).collect(),
        }
    }
}

/// A logged metric's name goes into CSV cells, Markdown tables and (for the curves) a
/// file name unquoted, so it is held to the characters the logged names use.
const METRIC_NAME: &str = "name a logged metric: letters, digits and `_`";

fn is_metric_name(name: &str) -> bool {
    !name.is_empty() && name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
}

fn problem(field: impl Into<String>, message: impl Into<String>) -> Problem {
    Problem {
        field: field.into(),
        message: message.into(),
    }
}

impl SweepSpec {
    /// Parses a sweep; errors name the field.
    pub fn from_json(text: &str) -> Result<Self, SpecError> {
        let de = &mut serde_json::Deserializer::from_str(text);
        serde_path_to_error::deserialize(de).map_err(|e| {
            let path = e.path().to_string();
            SpecError {
                problems: vec![problem(
                    if path == "." { String::new() } else { path },
                    e.into_inner().to_string(),
                )],
            }
        })
    }

    /// Every configuration and child, each child spec validated. A problem with the grid
    /// names `grid.<path>`; a child that fails validation names the grid entry behind
    /// the field (or `base.<field>` when no grid entry set it) and the configuration.
    pub fn expand(&self) -> Result<Expansion, SpecError> {
        let mut problems = self.shape_problems();
        if !problems.is_empty() {
            return Err(SpecError { problems });
        }
        let configurations = self.configurations();
        let seeds = self.seeds.list();
        let mut children = Vec::with_capacity(configurations.len() * seeds.len());
        for c in &configurations {
            let mut spec = self.base.clone();
            for (path, value) in &c.values {
                if let Err(message) = set_path(&mut spec, path, value.clone()) {
                    problems.push(problem(format!("grid.{path}"), message));
                }
            }
            for &seed in &seeds {
                let mut child = spec.clone();
                if let Value::Object(m) = &mut child {
                    m.insert("seed".into(), seed.into());
                }
                match JobSpec::from_json(&child.to_string()) {
                    Ok(spec) => children.push(Child {
                        configuration: c.index,
                        seed,
                        spec,
                    }),
                    Err(e) => {
                        for p in e.problems {
                            problems.push(self.attribute(c, p));
                        }
                        // The other seeds of this configuration fail the same way.
                        break;
                    }
                }
            }
        }
        if problems.is_empty() {
            Ok(Expansion {
                configurations,
                children,
            })
        } else {
            problems.dedup();
            Err(SpecError { problems })
        }
    }

    /// Problems of the sweep's own shape, before any child is built.
    fn shape_problems(&self) -> Vec<Problem> {
        let mut p = Vec::new();
        if self.name.trim().is_empty() {
            p.push(problem("name", "must not be empty"));
        } else if self.name.chars().any(char::is_control) {
            p.push(problem("name", "must not contain control characters"));
        }
        if !self.base.is_object() {
            p.push(problem("base", "must be a job spec object"));
        }
        for (path, values) in &self.grid.0 {
            let field = format!("grid.{path}");
            if path.is_empty() || path.split('.').any(str::is_empty) {
                p.push(problem(field.clone(), "a dotted path of field names"));
            } else if path == "seed" {
                p.push(problem(
                    field.clone(),
                    "give seeds in `seeds`, not in the grid",
                ));
            }
            if values.is_empty() {
                p.push(problem(field, "needs at least one value"));
            }
        }
        let count = match &self.seeds {
            Seeds::List(v) => v.len(),
            Seeds::Count(n) => *n,
        };
        if !(1..=MAX_SEEDS).contains(&count) {
            // Checked before the list is built: a count of 10^12 must not allocate it.
            p.push(problem("seeds", format!("1 to {MAX_SEEDS} seeds")));
            return p;
        }
        let seeds = self.seeds.list();
        let mut sorted = seeds.clone();
        sorted.sort_unstable();
        sorted.dedup();
        if sorted.len() != seeds.len() {
            p.push(problem("seeds", "seeds must differ"));
        }
        if let Some(rule) = &self.success {
            if rule.metric.trim().is_empty() {
                p.push(problem("success.metric", "name a logged metric"));
            }
            if !rule.at_least.is_finite() {
                p.push(problem("success.at_least", "must be a finite number"));
            }
        }
        if let Some(rule) = &self.policy_success {
            if !summary::POLICY_METRICS.contains(&rule.metric.as_str()) {
                p.push(problem(
                    "policy_success.metric",
                    format!("must be one of {}", summary::POLICY_METRICS.join(", ")),
                ));
            }
            if !rule.at_least.is_finite() {
                p.push(problem(
                    "policy_success.at_least",
                    "must be a finite number",
                ));
            }
        }
        for (i, m) in self.metrics.iter().enumerate() {
            if !is_metric_name(&m.name) {
                p.push(problem(format!("metrics[{i}].name"), METRIC_NAME));
            }
        }
        for (i, rule) in self.steps_to.iter().enumerate() {
            if !is_metric_name(&rule.metric) {
                p.push(problem(format!("steps_to[{i}].metric"), METRIC_NAME));
            }
            match &rule.at_least {
                Threshold::Value(x) if !x.is_finite() => p.push(problem(
                    format!("steps_to[{i}].at_least"),
                    "must be a finite number",
                )),
                Threshold::Reference(r) if r != "c0" => p.push(problem(
                    format!("steps_to[{i}].at_least"),
                    "a number, or \"c0\" for configuration 0's mean final value",
                )),
                _ => {}
            }
        }
        let configurations = self
            .grid
            .0
            .iter()
            .map(|(_, v)| v.len().max(1))
            .fold(1, usize::saturating_mul);
        let labels = summary::metric_labels(self);
        for (i, h) in self.hypotheses.iter().enumerate() {
            let field = |name: &str| format!("hypotheses[{i}].{name}");
            if h.name.trim().is_empty() {
                p.push(problem(field("name"), "say what the comparison asks"));
            }
            if !labels.contains(&h.metric) {
                p.push(problem(
                    field("metric"),
                    format!("one of the summary's metrics: {}", labels.join(", ")),
                ));
            }
            for (name, c) in [("configuration", h.configuration), ("against", h.against)] {
                if c >= configurations {
                    p.push(problem(
                        field(name),
                        format!("the grid has configurations 0 to {}", configurations - 1),
                    ));
                }
            }
            if h.configuration == h.against {
                p.push(problem(
                    field("against"),
                    "compare two different configurations",
                ));
            }
        }
        let children = configurations.saturating_mul(seeds.len().max(1));
        if children > MAX_CHILDREN {
            p.push(problem(
                "grid",
                format!(
                    "expands to {children} jobs; at most {MAX_CHILDREN} (configurations x seeds)"
                ),
            ));
        }
        p
    }

    /// The grid's points, the last entry varying fastest.
    fn configurations(&self) -> Vec<Configuration> {
        let mut points: Vec<Vec<(String, Value)>> = vec![Vec::new()];
        for (path, values) in &self.grid.0 {
            points = points
                .into_iter()
                .flat_map(|p| {
                    values.iter().map(move |v| {
                        let mut q = p.clone();
                        q.push((path.clone(), v.clone()));
                        q
                    })
                })
                .collect();
        }
        points
            .into_iter()
            .enumerate()
            .map(|(index, values)| Configuration { index, values })
            .collect()
    }

    /// A child's problem under the grid entry that set its field, or under `base`.
    pub fn attribute(&self, c: &Configuration, p: Problem) -> Problem {
        let entry = c.values.iter().find(|(path, _)| {
            p.field == *path
                || p.field.starts_with(&format!("{path}."))
                || path.starts_with(&format!("{}.", p.field))
        });
        let point = c
            .values
            .iter()
            .map(|(k, v)| format!("{k} = {v}"))
            .collect::<Vec<_>>()
            .join(", ");
        match entry {
            Some((path, _)) => problem(
                format!("grid.{path}"),
                format!(
                    "configuration {} ({point}): {}: {}",
                    c.index, p.field, p.message
                ),
            ),
            None => problem(
                if p.field.is_empty() {
                    "base".to_string()
                } else {
                    format!("base.{}", p.field)
                },
                p.message,
            ),
        }
    }
}

/// Sets `value` at the dotted `path` of `spec`, creating missing objects on the way.
fn set_path(spec: &mut Value, path: &str, value: Value) -> Result<(), String> {
    let mut here = spec;
    let mut parts = path.split('.').peekable();
    while let Some(key) = parts.next() {
        let Value::Object(map) = here else {
            return Err(format!(
                "`{path}` runs through a value that is not an object"
            ));
        };
        if parts.peek().is_none() {
            map.insert(key.to_string(), value);
            return Ok(());
        }
        here = map
            .entry(key.to_string())
            .or_insert_with(|| Value::Object(Map::new()));
    }
    Ok(())
}

impl Serialize for Grid {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_map(self.0.iter().map(|(k, v)| (k, v)))
    }
}

impl<'de> Deserialize<'de> for Grid {
    /// A JSON object read entry by entry, so the written order survives (serde_json's
    /// own map sorts its keys).
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Entries;
        impl<'de> Visitor<'de> for Entries {
            type Value = Grid;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("an object of dotted paths to lists of values")
            }
            fn visit_map<M: MapAccess<'de>>(self, mut m: M) -> Result<Grid, M::Error> {
                let mut out = Vec::new();
                while let Some((k, v)) = m.next_entry::<String, Vec<Value>>()? {
                    if out
                        .iter()
                        .any(|(seen, _): &(String, Vec<Value>)| *seen == k)
                    {
                        return Err(serde::de::Error::custom(format!("`{k}` appears twice")));
                    }
                    out.push((k, v));
                }
                Ok(Grid(out))
            }
        }
        d.deserialize_map(Entries)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn sweep(grid: Value, seeds: Value) -> SweepSpec {
        SweepSpec::from_json(
            &json!({
                "name": "t",
                "base": {"task": "cartpole", "total_steps": 1000, "num_envs": 2,
                         "exploration": {"type": "gage"}},
                "grid": grid,
                "seeds": seeds,
            })
            .to_string(),
        )
        .expect("a well-formed sweep")
    }

    #[test]
    fn expands_in_written_order_with_the_last_entry_fastest() {
        let s = sweep(
            json!({"exploration.sigma0": [0.25, 0.5], "ppo.clip_param": [0.1, 0.2, 0.3]}),
            json!(2),
        );
        let e = s.expand().unwrap();
        assert_eq!(e.configurations.len(), 6);
        assert_eq!(e.children.len(), 12);
        assert_eq!(
            e.configurations[1].values,
            vec![
                ("exploration.sigma0".to_string(), json!(0.25)),
                ("ppo.clip_param".to_string(), json!(0.2))
            ]
        );
        let c = &e.children[3];
        assert_eq!((c.configuration, c.seed), (1, 2));
        assert_eq!(c.spec.seed, 2);
        assert_eq!(c.spec.ppo.clip_param, 0.2);
        let sigma0 = serde_json::to_value(&c.spec.exploration).unwrap()["sigma0"].clone();
        assert_eq!(sigma0, json!(0.25));
    }

    #[test]
    fn whole_objects_and_seed_lists() {
        let s = sweep(
            json!({"exploration": [{"type": "gage", "sigma0": 0.5}, {"type": "entropy", "coef": 0.01}]}),
            json!([7, 9]),
        );
        let e = s.expand().unwrap();
        let seeds: Vec<u64> = e.children.iter().map(|c| c.seed).collect();
        assert_eq!(seeds, [7, 9, 7, 9]);
        assert!(matches!(
            e.children[2].spec.exploration,
            crate::spec::Exploration::Entropy { .. }
        ));
    }

    #[test]
    fn an_invalid_child_names_the_grid_entry_and_the_child_field() {
        let s = sweep(json!({"exploration.sigma0": [0.5, -1.0]}), json!(2));
        let e = s.expand().unwrap_err();
        assert_eq!(e.problems.len(), 1, "{e}");
        assert_eq!(e.problems[0].field, "grid.exploration.sigma0");
        assert!(e.problems[0].message.contains("configuration 1"), "{e}");
        assert!(e.problems[0].message.contains("exploration.sigma0"), "{e}");
    }

    #[test]
    fn bad_grids_and_seeds_are_named() {
        let path = sweep(json!({"ppo..lam": [0.9]}), json!(1))
            .expand()
            .unwrap_err();
        assert_eq!(path.problems[0].field, "grid.ppo..lam");
        let through = sweep(json!({"task.x": [1]}), json!(1))
            .expand()
            .unwrap_err();
        assert_eq!(through.problems[0].field, "grid.task.x");
        let unknown = sweep(json!({"ppo.no_such": [1]}), json!(1))
            .expand()
            .unwrap_err();
        assert_eq!(unknown.problems[0].field, "grid.ppo.no_such", "{unknown}");
        let seed = sweep(json!({"seed": [1, 2]}), json!(1))
            .expand()
            .unwrap_err();
        assert_eq!(seed.problems[0].field, "grid.seed");
        let dup = sweep(json!({}), json!([3, 3])).expand().unwrap_err();
        assert_eq!(dup.problems[0].field, "seeds");
        // A count far past the limit is refused before any list of seeds is built.
        let huge = sweep(json!({}), json!(1_000_000_000_000u64))
            .expand()
            .unwrap_err();
        assert_eq!(huge.problems[0].field, "seeds");
        let many = sweep(json!({"ppo.lam": vec![0.9; 26]}), json!(20))
            .expand()
            .unwrap_err();
        assert_eq!(many.problems[0].field, "grid");
        let twice = SweepSpec::from_json(
            r#"{"name": "t", "base": {}, "seeds": 1, "grid": {"a": [1], "a": [2]}}"#,
        )
        .unwrap_err();
        assert!(twice.to_string().contains("twice"), "{twice}");
        let mut rules = sweep(json!({"ppo.lam": [0.9, 0.95]}), json!(1));
        rules.hypotheses = vec![
            Hypothesis {
                name: "c1 differs".into(),
                metric: "goal_achievment".into(),
                configuration: 1,
                against: 0,
            },
            Hypothesis {
                name: " ".into(),
                metric: "goal_achievement".into(),
                configuration: 2,
                against: 2,
            },
        ];
        rules.policy_success = Some(SuccessRule {
            metric: "goal_achievement".into(),
            at_least: 0.5,
        });
        rules.metrics = vec![ExtraMetric {
            name: "../x".into(),
            over: Over::Run,
        }];
        rules.steps_to = vec![StepsToRule {
            metric: "episode_return".into(),
            at_least: Threshold::Reference("c1".into()),
        }];
        let fields: Vec<String> = rules
            .expand()
            .unwrap_err()
            .problems
            .into_iter()
            .map(|p| p.field)
            .collect();
        assert_eq!(
            fields,
            [
                "policy_success.metric",
                "metrics[0].name",
                "steps_to[0].at_least",
                "hypotheses[0].metric",
                "hypotheses[1].name",
                "hypotheses[1].configuration",
                "hypotheses[1].against",
                "hypotheses[1].against",
            ]
        );
    }

    #[test]
    fn a_base_problem_outside_the_grid_names_the_base() {
        let s = SweepSpec::from_json(
            &json!({"name": "t", "base": {"task": "nope", "total_steps": 100},
                    "grid": {"ppo.lam": [0.9]}, "seeds": 1})
            .to_string(),
        )
        .unwrap();
        let e = s.expand().unwrap_err();
        assert_eq!(e.problems[0].field, "base.task", "{e}");
    }
}
