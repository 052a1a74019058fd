//! A sweep's summary: per configuration, each metric's final value over the seeds that
//! finished (mean, sd, bootstrap interval, the test against configuration 0) and the
//! success fraction. The local `gage sweep` and the service compute it here, from the
//! same inputs, so the same sweep gives the same summary in both.
//!
//! "Final" is defined once, here: a child's final value of a training metric is the mean
//! of the last tenth of its logged rows ([`final_value`]); beside it, its policy module
//! run deterministically in the sandbox on [`EVAL_EPISODES`] fresh episodes seeded by
//! [`EVAL_SEED`], the same for every child, since training's figures include the
//! exploration noise.

use std::fmt::Write as _;

use serde::Serialize;
use serde_json::Value;

use super::stats::{bootstrap_interval, final_value, mann_whitney, mean, sd};
use super::{Expansion, SweepSpec};

/// Metrics from training's logged rows...
pub const TRAINING_METRICS: [&str; 2] = ["episode_return", "goal_achievement"];
/// ... and from the policy module run deterministically.
pub const POLICY_METRICS: [&str; 2] = ["policy_return", "policy_goal_achievement"];
/// Episodes and the seed of the deterministic evaluation of every child's policy.
pub const EVAL_EPISODES: usize = 10;
pub const EVAL_SEED: u64 = 0;

/// The definitions behind the numbers, for a reader of the summary.
pub const DEFINITIONS: &str = "Final value of a child: the mean of the last tenth of its \
    logged rows; policy_*: its policy module run deterministically in the sandbox on the \
    same 10 episodes (seed 0) for every child. Over the seeds that finished: mean, sample \
    sd, and the percentile bootstrap 95 % interval of the mean (10,000 resamples, fixed \
    seed). Test: two-sided Mann-Whitney U against configuration 0 (exact without ties), \
    chosen over Welch's t because few seeds of a bounded, often bimodal final value do not \
    support its normality; with 3 seeds against 3 the smallest possible p is 0.1.";

/// What one finished child contributes: its final values, in the order of
/// [`TRAINING_METRICS`] then [`POLICY_METRICS`], and the final value of the success
/// rule's metric.
#[derive(Clone, Debug, PartialEq)]
pub struct Outcome {
    pub configuration: usize,
    pub finals: [f64; 4],
    pub success_value: Option<f64>,
}

impl Outcome {
    /// From a child's logged columns (`column(name)`: one value per row, NaN where the
    /// row has none; `None` for a column the rows lack) and its policy's evaluation
    /// (return, goal achievement).
    pub fn new(
        spec: &SweepSpec,
        configuration: usize,
        column: impl Fn(&str) -> Option<Vec<f64>>,
        policy: (f64, f64),
    ) -> Result<Self, String> {
        let last = |name: &str| {
            column(name)
                .map(|c| final_value(&c))
                .ok_or_else(|| format!("the child's metrics have no `{name}`"))
        };
        // A child that does not log the rule's metric does not meet the rule.
        let success_value = spec
            .success
            .as_ref()
            .and_then(|rule| column(&rule.metric).map(|c| final_value(&c)));
        Ok(Self {
            configuration,
            finals: [
                last(TRAINING_METRICS[0])?,
                last(TRAINING_METRICS[1])?,
                policy.0,
                policy.1,
            ],
            success_value,
        })
    }
}

/// One grid value of a configuration.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct GridValue {
    pub path: String,
    pub value: Value,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct MetricSummary {
    pub metric: &'static str,
    /// Finished seeds with a value.
    pub seeds: usize,
    pub mean: f64,
    pub sd: f64,
    pub ci_low: f64,
    pub ci_high: f64,
    /// Mann-Whitney U of this configuration against configuration 0 and its two-sided
    /// p-value; absent for configuration 0.
    pub u_vs_c0: Option<f64>,
    pub p_vs_c0: Option<f64>,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ConfigurationSummary {
    pub configuration: usize,
    pub values: Vec<GridValue>,
    /// Children of this configuration that finished and are summarized.
    pub finished: usize,
    /// Of those, the fraction meeting the sweep's success rule; absent without a rule.
    pub success_fraction: Option<f64>,
    pub metrics: Vec<MetricSummary>,
}

/// The summary over `outcomes` (finished children, in any order).
pub fn summarize(
    spec: &SweepSpec,
    e: &Expansion,
    outcomes: &[Outcome],
) -> Vec<ConfigurationSummary> {
    let names = TRAINING_METRICS.iter().chain(&POLICY_METRICS);
    // finals(c, m): one value per finished seed of configuration c, in `outcomes` order.
    let finals = |c: usize, m: usize| -> Vec<f64> {
        let mut xs: Vec<f64> = outcomes
            .iter()
            .filter(|o| o.configuration == c)
            .map(|o| o.finals[m])
            .filter(|x| !x.is_nan())
            .collect();
        // The interval resamples by position: the same values give the same interval
        // whatever order the children were read in.
        xs.sort_by(f64::total_cmp);
        xs
    };
    e.configurations
        .iter()
        .map(|c| {
            let mine: Vec<&Outcome> = outcomes
                .iter()
                .filter(|o| o.configuration == c.index)
                .collect();
            let success_fraction = spec.success.as_ref().map(|rule| {
                let met = mine
                    .iter()
                    .filter(|o| o.success_value.is_some_and(|v| v >= rule.at_least))
                    .count();
                met as f64 / mine.len() as f64
            });
            let metrics = names
                .clone()
                .enumerate()
                .map(|(m, &metric)| {
                    let xs = finals(c.index, m);
                    let (ci_low, ci_high) = bootstrap_interval(&xs);
                    let (u, p) = if c.index == 0 {
                        (None, None)
                    } else {
                        let (u, p) = mann_whitney(&xs, &finals(0, m));
                        (Some(u), Some(p))
                    };
                    MetricSummary {
                        metric,
                        seeds: xs.len(),
                        mean: mean(&xs),
                        sd: sd(&xs),
                        ci_low,
                        ci_high,
                        u_vs_c0: u,
                        p_vs_c0: p,
                    }
                })
                .collect();
            ConfigurationSummary {
                configuration: c.index,
                values: c
                    .values
                    .iter()
                    .map(|(path, value)| GridValue {
                        path: path.clone(),
                        value: value.clone(),
                    })
                    .collect(),
                finished: mine.len(),
                success_fraction: success_fraction.filter(|f| f.is_finite()),
                metrics,
            }
        })
        .collect()
}

/// `path = value; ...`, a configuration's grid values in one cell.
fn values_text(c: &ConfigurationSummary) -> String {
    c.values
        .iter()
        .map(|v| format!("{} = {}", v.path, v.value))
        .collect::<Vec<_>>()
        .join("; ")
}

/// A number as CSV writes it: empty when absent or not finite.
fn cell(x: Option<f64>) -> String {
    x.filter(|x| x.is_finite())
        .map_or(String::new(), |x| x.to_string())
}

/// One row per configuration and metric.
pub fn to_csv(summary: &[ConfigurationSummary]) -> String {
    let mut csv = String::from(
        "configuration,values,metric,seeds,mean,sd,ci_low,ci_high,success_fraction,u_vs_c0,p_vs_c0\n",
    );
    for c in summary {
        for m in &c.metrics {
            let _ = writeln!(
                csv,
                "c{},\"{}\",{},{},{},{},{},{},{},{},{}",
                c.configuration,
                values_text(c).replace('"', "\"\""),
                m.metric,
                m.seeds,
                cell(Some(m.mean)),
                cell(Some(m.sd)),
                cell(Some(m.ci_low)),
                cell(Some(m.ci_high)),
                cell(c.success_fraction),
                cell(m.u_vs_c0),
                cell(m.p_vs_c0),
            );
        }
    }
    csv
}

/// The same as a Markdown table under the sweep's name and the definitions.
pub fn to_markdown(name: &str, summary: &[ConfigurationSummary]) -> String {
    let mut md = format!(
        "# {name}\n\n{DEFINITIONS}\n\n\
         | configuration | metric | seeds | mean | sd | 95 % interval | success | p vs c0 |\n\
         |---|---|---|---|---|---|---|---|\n"
    );
    for c in summary {
        let values = values_text(c);
        for m in &c.metrics {
            let _ = writeln!(
                md,
                "| c{} ({}) | {} | {} | {:.3} | {:.3} | [{:.3}, {:.3}] | {} | {} |",
                c.configuration,
                if values.is_empty() { "base" } else { &values },
                m.metric,
                m.seeds,
                m.mean,
                m.sd,
                m.ci_low,
                m.ci_high,
                c.success_fraction.map_or("-".into(), |f| format!("{f:.2}")),
                m.p_vs_c0.map_or("-".into(), |p| format!("{p:.3}")),
            );
        }
    }
    md
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn finals_over_seeds_with_the_success_rule_and_the_test_against_c0() {
        let spec = SweepSpec::from_json(
            &json!({"name": "t", "base": {"task": "cartpole", "total_steps": 1000},
                    "grid": {"ppo.lam": [0.9, 0.95]}, "seeds": 3,
                    "success": {"metric": "goal_achievement", "at_least": 0.5}})
            .to_string(),
        )
        .unwrap();
        let e = spec.expand().unwrap();
        let outcome = |configuration: usize, goal: f64| {
            let rows = vec![0.0; 9].into_iter().chain([goal]).collect::<Vec<_>>();
            Outcome::new(
                &spec,
                configuration,
                |name| (name != "nope").then(|| rows.clone()),
                (1.0, goal),
            )
            .unwrap()
        };
        // Configuration 1 has only two finished seeds.
        let outcomes = [
            outcome(0, 0.1),
            outcome(1, 0.9),
            outcome(0, 0.2),
            outcome(1, 0.7),
            outcome(0, 0.6),
        ];
        let s = summarize(&spec, &e, &outcomes);
        let goal = &s[1].metrics[1];
        assert_eq!((s[1].finished, goal.seeds), (2, 2));
        assert!((goal.mean - 0.8).abs() < 1e-12);
        assert!(goal.ci_low >= 0.7 && goal.ci_high <= 0.9);
        assert_eq!(
            goal.u_vs_c0,
            Some(6.0),
            "both of c1's seeds beat all three of c0's"
        );
        assert_eq!(s[0].metrics[1].p_vs_c0, None);
        assert_eq!(s[0].success_fraction, Some(1.0 / 3.0));
        assert_eq!(s[1].success_fraction, Some(1.0));
        // The reading order does not change the summary.
        let mut reversed = outcomes.to_vec();
        reversed.reverse();
        assert_eq!(summarize(&spec, &e, &reversed), s);
        let csv = to_csv(&s);
        assert_eq!(csv.lines().count(), 1 + 2 * 4);
        assert!(
            csv.contains("c1,\"ppo.lam = 0.95\",goal_achievement,2,"),
            "{csv}"
        );
        let missing = Outcome::new(&spec, 0, |_| None, (0.0, 0.0)).unwrap_err();
        assert!(missing.contains("episode_return"), "{missing}");
        // A rule on a metric the child does not log is not met, and is no error.
        let mut typo = spec.clone();
        typo.success.as_mut().unwrap().metric = "goal_achievment".into();
        let logged = |name: &str| (name != "goal_achievment").then(|| vec![1.0]);
        let o = Outcome::new(&typo, 0, logged, (0.0, 0.0)).unwrap();
        assert_eq!(o.success_value, None);
    }
}
