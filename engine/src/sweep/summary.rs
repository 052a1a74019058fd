//! A sweep's summary: per configuration, each metric's final value over the seeds that
//! finished (mean, sd, bootstrap interval, the test against configuration 0), the
//! success fraction, and the steps each seed took to reach a threshold (median,
//! bootstrap interval, the same test). The local `gage sweep` and the service compute it
//! here, from the same inputs, so the same sweep gives the same summary in both.
//!
//! "Final" is defined once, here: a child's final value of a training metric is the mean
//! of the last tenth of its logged rows ([`final_value`]); beside it, its policy module
//! run deterministically in the sandbox on [`EVAL_EPISODES`] fresh episodes seeded by
//! [`EVAL_SEED`], the same for every child, since training's figures include the
//! exploration noise.

use std::fmt::Write as _;

use serde::Serialize;
use serde_json::Value;

use super::stats::{
    bootstrap_interval, bootstrap_median_interval, final_value, finite_mean, mann_whitney, mean,
    median, sd,
};
use super::{Expansion, ExtraMetric, Over, SuccessRule, SweepSpec, Threshold};

/// Metrics from training's logged rows...
pub const TRAINING_METRICS: [&str; 2] = ["episode_return", "goal_achievement"];
/// ... and from the policy module run deterministically.
pub const POLICY_METRICS: [&str; 2] = ["policy_return", "policy_goal_achievement"];
/// Episodes and the seed of the deterministic evaluation of every child's policy.
pub const EVAL_EPISODES: usize = 10;
pub const EVAL_SEED: u64 = 0;

/// The definitions behind the numbers, for a reader of the summary.
pub const DEFINITIONS: &str = "Final value of a child: the mean of the last tenth of its \
    logged rows (a metric marked \"run mean\": the mean of all its rows); policy_*: its \
    policy module run deterministically in the sandbox on the same 10 episodes (seed 0) \
    for every child. Over the seeds that finished: mean, sample sd, and the percentile \
    bootstrap 95 % interval of the mean (10,000 resamples, fixed seed). Test: two-sided \
    Mann-Whitney U against configuration 0 (exact without ties), chosen over Welch's t \
    because few seeds of a bounded, often bimodal final value do not support its \
    normality; with 3 seeds against 3 the smallest possible p is 0.1. Steps to a \
    threshold: the environment steps of a child's first logged row at or above it; over \
    the seeds, the median (a seed that never reached it counts as slower than any that \
    did, so the median is absent when half or more never did) with its percentile \
    bootstrap interval, and the same test.";

/// The names of a summary's metrics, in the order of [`Outcome::finals`]: training's,
/// the sweep's further metrics, the policy module's.
pub fn metric_labels(spec: &SweepSpec) -> Vec<String> {
    TRAINING_METRICS
        .iter()
        .map(|m| m.to_string())
        .chain(spec.metrics.iter().map(ExtraMetric::label))
        .chain(POLICY_METRICS.iter().map(|m| m.to_string()))
        .collect()
}

/// What one finished child contributes: its final values, in the order of
/// [`metric_labels`], the final value of the success rule's metric, and per `steps_to`
/// rule its curve of that metric.
#[derive(Clone, Debug, PartialEq)]
pub struct Outcome {
    pub configuration: usize,
    pub finals: Vec<f64>,
    pub success_value: Option<f64>,
    /// The policy module's value of the `policy_success` rule's metric.
    pub policy_success_value: Option<f64>,
    /// (env_steps, value) of every logged row with a step count, one list per
    /// `steps_to` rule; `None` where the child does not log the rule's metric.
    pub curves: Vec<Option<Vec<(f64, f64)>>>,
}

impl Outcome {
    /// From a child's logged columns (`column(name)`: one value per row, NaN where the
    /// row has none; `None` for a column the rows lack) and its policy's evaluation
    /// (return, goal achievement). A further metric or a steps-to metric the child does
    /// not log has no value (one configuration may log `sigma_clamp_fraction` and
    /// another not); the return and goal achievement must be there.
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
        let mut finals = vec![last(TRAINING_METRICS[0])?, last(TRAINING_METRICS[1])?];
        finals.extend(spec.metrics.iter().map(|m| {
            column(&m.name).map_or(f64::NAN, |c| match m.over {
                Over::Final => final_value(&c),
                Over::Run => finite_mean(&c),
            })
        }));
        finals.extend([policy.0, policy.1]);
        let policy_success_value = spec.policy_success.as_ref().and_then(|rule| {
            POLICY_METRICS
                .iter()
                .position(|m| *m == rule.metric)
                .map(|i| [policy.0, policy.1][i])
        });
        // A child that does not log the rule's metric does not meet the rule.
        let success_value = spec
            .success
            .as_ref()
            .and_then(|rule| column(&rule.metric).map(|c| final_value(&c)));
        let curves = if spec.steps_to.is_empty() {
            Vec::new()
        } else {
            let steps = column("env_steps").ok_or("the child's metrics have no `env_steps`")?;
            spec.steps_to
                .iter()
                .map(|rule| {
                    column(&rule.metric).map(|values| {
                        steps
                            .iter()
                            .copied()
                            .zip(values)
                            .filter(|(s, _)| s.is_finite())
                            .collect()
                    })
                })
                .collect()
        };
        Ok(Self {
            configuration,
            finals,
            success_value,
            policy_success_value,
            curves,
        })
    }
}

/// The environment steps of the first row at or above `threshold`; infinite when no row
/// gets there (so that such a seed ranks as the slowest).
fn first_reaching(curve: &[(f64, f64)], threshold: f64) -> f64 {
    curve
        .iter()
        .find(|(_, v)| *v >= threshold)
        .map_or(f64::INFINITY, |(steps, _)| *steps)
}

/// One grid value of a configuration.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct GridValue {
    pub path: String,
    pub value: Value,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct MetricSummary {
    pub metric: String,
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
    /// The fraction whose policy module meets the `policy_success` rule; absent without one.
    pub policy_success_fraction: Option<f64>,
    pub metrics: Vec<MetricSummary>,
    /// One per `steps_to` rule.
    pub steps_to: Vec<StepsToSummary>,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct StepsToSummary {
    pub metric: String,
    /// The threshold as applied (configuration 0's mean final value for `"c0"`; absent
    /// when configuration 0 has none).
    pub threshold: Option<f64>,
    /// Finished seeds, and of them those that reached the threshold.
    pub seeds: usize,
    pub reached: usize,
    /// Median steps to the threshold, absent when half or more of the seeds never
    /// reached it, and its percentile bootstrap 95 % interval, whose upper bound is
    /// absent when more than 2.5 % of the resamples have no median (all three absent
    /// without a threshold or a finished seed).
    pub median: Option<f64>,
    pub ci_low: Option<f64>,
    pub ci_high: Option<f64>,
    /// Mann-Whitney U (pairs in which this configuration took more steps, ties counting
    /// a half) against configuration 0 and its two-sided p-value; absent for
    /// configuration 0.
    pub u_vs_c0: Option<f64>,
    pub p_vs_c0: Option<f64>,
}

/// The summary over `outcomes` (finished children, in any order).
pub fn summarize(
    spec: &SweepSpec,
    e: &Expansion,
    outcomes: &[Outcome],
) -> Vec<ConfigurationSummary> {
    let names = metric_labels(spec);
    let finals = |c: usize, m: usize| per_seed(outcomes, c, |o| Some(o.finals[m]));
    let steps_to = thresholds(spec, outcomes);
    e.configurations
        .iter()
        .map(|c| {
            let mine: Vec<&Outcome> = outcomes
                .iter()
                .filter(|o| o.configuration == c.index)
                .collect();
            let fraction = |rule: &Option<SuccessRule>, value: fn(&Outcome) -> Option<f64>| {
                rule.as_ref().and_then(|rule| {
                    let met = mine
                        .iter()
                        .filter(|o| value(o).is_some_and(|v| v >= rule.at_least))
                        .count();
                    finite(met as f64 / mine.len() as f64)
                })
            };
            let success_fraction = fraction(&spec.success, |o| o.success_value);
            let policy_success_fraction =
                fraction(&spec.policy_success, |o| o.policy_success_value);
            let metrics = names
                .iter()
                .enumerate()
                .map(|(m, metric)| {
                    let xs = finals(c.index, m);
                    let (ci_low, ci_high) = bootstrap_interval(&xs);
                    let (u, p) = against_c0(c.index, &xs, || finals(0, m));
                    MetricSummary {
                        metric: metric.clone(),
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
                success_fraction,
                policy_success_fraction,
                metrics,
                steps_to: steps_to
                    .iter()
                    .enumerate()
                    .map(|(r, threshold)| steps_summary(spec, outcomes, c.index, r, *threshold))
                    .collect(),
            }
        })
        .collect()
}

/// Per `steps_to` rule, its threshold: the rule's number, or configuration 0's mean
/// final value of the metric.
fn thresholds(spec: &SweepSpec, outcomes: &[Outcome]) -> Vec<Option<f64>> {
    spec.steps_to
        .iter()
        .enumerate()
        .map(|(r, rule)| match rule.at_least {
            Threshold::Value(x) => Some(x),
            Threshold::Reference(_) => {
                let finals = per_seed(outcomes, 0, |o| {
                    let curve = o.curves[r].as_ref()?;
                    Some(final_value(&curve.iter().map(|p| p.1).collect::<Vec<_>>()))
                });
                finite(mean(&finals))
            }
        })
        .collect()
}

/// Rule `r` over configuration `c`'s finished seeds.
fn steps_summary(
    spec: &SweepSpec,
    outcomes: &[Outcome],
    c: usize,
    r: usize,
    threshold: Option<f64>,
) -> StepsToSummary {
    let steps = |c: usize| {
        per_seed(outcomes, c, |o| {
            Some(first_reaching(o.curves[r].as_ref()?, threshold?))
        })
    };
    let xs = steps(c);
    let (ci_low, ci_high) = bootstrap_median_interval(&xs);
    let (u, p) = against_c0(c, &xs, || steps(0));
    StepsToSummary {
        metric: spec.steps_to[r].metric.clone(),
        threshold,
        seeds: xs.len(),
        reached: xs.iter().filter(|x| x.is_finite()).count(),
        median: finite(median(&xs)),
        ci_low: finite(ci_low),
        ci_high: finite(ci_high),
        u_vs_c0: u,
        p_vs_c0: p,
    }
}

/// One value per finished seed of configuration `c` that has one (`value` gives `None`
/// or NaN where it has not), sorted: the interval resamples by position, so the same
/// values give the same interval whatever order the children were read in.
pub(super) fn per_seed(
    outcomes: &[Outcome],
    c: usize,
    value: impl Fn(&Outcome) -> Option<f64>,
) -> Vec<f64> {
    let mut xs: Vec<f64> = outcomes
        .iter()
        .filter(|o| o.configuration == c)
        .filter_map(value)
        .filter(|x| !x.is_nan())
        .collect();
    xs.sort_by(f64::total_cmp);
    xs
}

/// Mann-Whitney U of `xs` against configuration 0's values and its p; absent for
/// configuration 0 itself and where either side has no value.
fn against_c0(c: usize, xs: &[f64], c0: impl Fn() -> Vec<f64>) -> (Option<f64>, Option<f64>) {
    if c == 0 {
        return (None, None);
    }
    let (u, p) = mann_whitney(xs, &c0());
    (finite(u), finite(p))
}

/// `Some(x)` for a finite `x`.
fn finite(x: f64) -> Option<f64> {
    Some(x).filter(|x| x.is_finite())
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
pub(super) fn cell(x: Option<f64>) -> String {
    x.and_then(finite).map_or(String::new(), |x| x.to_string())
}

/// One row per configuration and metric.
pub fn to_csv(summary: &[ConfigurationSummary]) -> String {
    let mut csv = String::from(
        "configuration,values,metric,seeds,mean,sd,ci_low,ci_high,success_fraction,policy_success_fraction,u_vs_c0,p_vs_c0\n",
    );
    for c in summary {
        for m in &c.metrics {
            let _ = writeln!(
                csv,
                "c{},\"{}\",{},{},{},{},{},{},{},{},{},{}",
                c.configuration,
                values_text(c).replace('"', "\"\""),
                m.metric,
                m.seeds,
                cell(Some(m.mean)),
                cell(Some(m.sd)),
                cell(Some(m.ci_low)),
                cell(Some(m.ci_high)),
                cell(c.success_fraction),
                cell(c.policy_success_fraction),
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
         | configuration | metric | seeds | mean | sd | 95 % interval | success | policy success | p vs c0 |\n\
         |---|---|---|---|---|---|---|---|---|\n"
    );
    for c in summary {
        let values = values_text(c);
        for m in &c.metrics {
            let _ = writeln!(
                md,
                "| c{} ({}) | {} | {} | {:.3} | {:.3} | [{:.3}, {:.3}] | {} | {} | {} |",
                c.configuration,
                if values.is_empty() { "base" } else { &values },
                m.metric,
                m.seeds,
                m.mean,
                m.sd,
                m.ci_low,
                m.ci_high,
                c.success_fraction.map_or("-".into(), |f| format!("{f:.2}")),
                c.policy_success_fraction
                    .map_or("-".into(), |f| format!("{f:.2}")),
                m.p_vs_c0.map_or("-".into(), |p| format!("{p:.3}")),
            );
        }
    }
    if summary.iter().any(|c| !c.steps_to.is_empty()) {
        md.push_str(
            "\n| configuration | steps until | reached | median steps | 95 % interval | p vs c0 |\n\
             |---|---|---|---|---|---|\n",
        );
    }
    for c in summary {
        for t in &c.steps_to {
            // Nothing to report without a threshold or a finished seed; otherwise an
            // absent median or lower bound is a majority that never got there, an absent
            // upper bound an interval without an end.
            let empty = t.threshold.is_none() || t.seeds == 0;
            let steps = |x: Option<f64>, absent: &str| match x {
                Some(x) => format!("{x:.0}"),
                None if empty => "-".into(),
                None => absent.into(),
            };
            let _ = writeln!(
                md,
                "| c{} | {} >= {} | {}/{} | {} | [{}, {}] | {} |",
                c.configuration,
                t.metric,
                t.threshold.map_or("-".into(), |x| format!("{x:.3}")),
                t.reached,
                t.seeds,
                steps(t.median, "not reached"),
                steps(t.ci_low, "not reached"),
                steps(t.ci_high, "unbounded"),
                t.p_vs_c0.map_or("-".into(), |p| format!("{p:.3}")),
            );
        }
    }
    md
}

/// The steps-to rules' summary, a row per configuration and rule (empty cells where a
/// value is absent); no file when the sweep has no such rule.
pub fn steps_to_csv(summary: &[ConfigurationSummary]) -> Option<String> {
    if summary.iter().all(|c| c.steps_to.is_empty()) {
        return None;
    }
    let mut csv = String::from(
        "configuration,metric,threshold,seeds,reached,median,ci_low,ci_high,u_vs_c0,p_vs_c0\n",
    );
    for c in summary {
        for t in &c.steps_to {
            let _ = writeln!(
                csv,
                "c{},{},{},{},{},{},{},{},{},{}",
                c.configuration,
                t.metric,
                cell(t.threshold),
                t.seeds,
                t.reached,
                cell(t.median),
                cell(t.ci_low),
                cell(t.ci_high),
                cell(t.u_vs_c0),
                cell(t.p_vs_c0),
            );
        }
    }
    Some(csv)
}

/// Every pair of configurations tested against each other on every metric (the summary
/// tests each against configuration 0 only): a row per metric and pair a < b, with each
/// side's seeds and mean and U_a with its two-sided p. Unadjusted: a reader comparing
/// one configuration with k others should ask for p below 0.05 / k (Bonferroni).
pub fn pairwise_csv(spec: &SweepSpec, e: &Expansion, outcomes: &[Outcome]) -> String {
    let mut csv = String::from("metric,a,b,seeds_a,seeds_b,mean_a,mean_b,u_a,p\n");
    let n = e.configurations.len();
    for (m, metric) in metric_labels(spec).iter().enumerate() {
        let finals: Vec<Vec<f64>> = (0..n)
            .map(|c| per_seed(outcomes, c, |o| Some(o.finals[m])))
            .collect();
        for a in 0..n {
            for b in a + 1..n {
                let (u, p) = mann_whitney(&finals[a], &finals[b]);
                let _ = writeln!(
                    csv,
                    "{metric},c{a},c{b},{},{},{},{},{},{}",
                    finals[a].len(),
                    finals[b].len(),
                    cell(Some(mean(&finals[a]))),
                    cell(Some(mean(&finals[b]))),
                    cell(Some(u)),
                    cell(Some(p)),
                );
            }
        }
    }
    csv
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
        assert_eq!(s[0].policy_success_fraction, None, "no policy rule");
        // The policy module's rule reads its own value, not training's.
        let mut judged = spec.clone();
        judged.policy_success = Some(SuccessRule {
            metric: "policy_goal_achievement".into(),
            at_least: 0.65,
        });
        let policy_outcome = |configuration: usize, goal: f64| {
            let rows = vec![0.0; 10];
            Outcome::new(&judged, configuration, |_| Some(rows.clone()), (1.0, goal)).unwrap()
        };
        let p = summarize(
            &judged,
            &e,
            &[
                policy_outcome(0, 0.6),
                policy_outcome(0, 0.7),
                policy_outcome(1, 0.9),
            ],
        );
        assert_eq!(p[0].policy_success_fraction, Some(0.5));
        assert_eq!(p[1].policy_success_fraction, Some(1.0));
        assert_eq!(
            p[1].success_fraction,
            Some(0.0),
            "training's rows are all 0"
        );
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

    /// A further metric by its final value and by its run mean, a missing one as no
    /// value, and steps to c0's final return: the median over seeds, a seed that never
    /// gets there counting as the slowest.
    #[test]
    fn further_metrics_and_steps_to_a_threshold() {
        let spec = SweepSpec::from_json(
            &json!({"name": "t", "base": {"task": "cartpole", "total_steps": 1000},
                    "grid": {"ppo.lam": [0.9, 0.95]}, "seeds": 3,
                    "metrics": [{"name": "sigma_clamp_fraction"},
                                {"name": "sigma_clamp_fraction", "over": "run"},
                                {"name": "not_logged"}],
                    "steps_to": [{"metric": "episode_return", "at_least": "c0"},
                                 {"metric": "episode_return", "at_least": 100}]})
            .to_string(),
        )
        .unwrap();
        assert_eq!(
            metric_labels(&spec)[2..5],
            [
                "sigma_clamp_fraction",
                "sigma_clamp_fraction (run mean)",
                "not_logged"
            ]
        );
        let e = spec.expand().unwrap();
        // A child whose return climbs by `rate` per row of 1000 steps, 20 rows, its
        // clamp firing in the first half.
        let child = |configuration: usize, rate: f64| {
            let column = |name: &str| -> Option<Vec<f64>> {
                let rows = 0..20;
                match name {
                    "env_steps" => Some(rows.map(|i| 1000.0 * (i + 1) as f64).collect()),
                    "episode_return" => Some(rows.map(|i| rate * i as f64).collect()),
                    "goal_achievement" => Some(vec![0.0; 20]),
                    "sigma_clamp_fraction" => {
                        Some(rows.map(|i| if i < 10 { 1.0 } else { 0.0 }).collect())
                    }
                    _ => None,
                }
            };
            Outcome::new(&spec, configuration, column, (0.0, 0.0)).unwrap()
        };
        // c0 ends at 18 and 19 (rate 1): its mean final return, 18.5, is the threshold.
        // c1's seeds reach it at rows 5, 10 and never.
        let outcomes = [
            child(0, 1.0),
            child(0, 1.0),
            child(0, 1.0),
            child(1, 4.0),
            child(1, 2.0),
            child(1, 0.5),
        ];
        let s = summarize(&spec, &e, &outcomes);
        let m = &s[1].metrics;
        assert_eq!(
            (m[2].mean, m[3].mean),
            (0.0, 0.5),
            "final, and over the run"
        );
        assert_eq!(m[4].seeds, 0, "a metric nobody logs has no value");
        let c0 = &s[0].steps_to[0];
        assert_eq!(c0.threshold, Some(18.5));
        assert_eq!((c0.reached, c0.median), (3, Some(20_000.0)));
        let c1 = &s[1].steps_to[0];
        assert_eq!((c1.seeds, c1.reached), (3, 2));
        assert_eq!(
            c1.median,
            Some(11_000.0),
            "rows 5, 10 and never: the middle one"
        );
        assert_eq!(c1.ci_high, None, "a resample of mostly never has no median");
        assert_eq!(
            c1.u_vs_c0,
            Some(3.0),
            "only its seed that never gets there is slower than c0's three"
        );
        let never = &s[0].steps_to[1];
        assert_eq!((never.reached, never.median), (0, None));
        let mut reversed = outcomes.to_vec();
        reversed.reverse();
        // (Compared as text: a metric without values has NaN fields, never equal.)
        assert_eq!(
            format!("{:?}", summarize(&spec, &e, &reversed)),
            format!("{s:?}"),
            "the reading order"
        );
        // A child that does not log a steps-to metric has no value for it (it does not
        // count as never reaching it); one without env_steps is an error.
        let mut quiet = outcomes.to_vec();
        quiet[5].curves = vec![None, None];
        let fewer = &summarize(&spec, &e, &quiet)[1].steps_to[0];
        assert_eq!((fewer.seeds, fewer.reached), (2, 2));
        let no_steps = Outcome::new(
            &spec,
            0,
            |name| (name != "env_steps").then(|| vec![1.0]),
            (0.0, 0.0),
        );
        assert!(no_steps.unwrap_err().contains("env_steps"));
        let pairs = pairwise_csv(&spec, &e, &outcomes);
        assert_eq!(pairs.lines().count(), 1 + metric_labels(&spec).len());
        assert!(
            pairs.contains("\nepisode_return,c0,c1,3,3,18.5,"),
            "{pairs}"
        );
        let csv = steps_to_csv(&s).unwrap();
        assert!(csv.contains("c1,episode_return,18.5,3,2,11000,"), "{csv}");
        assert!(to_markdown("t", &s).contains("| c1 | episode_return >= 18.500 | 2/3 | 11000 |"));
    }
}
