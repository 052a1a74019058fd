//! A campaign's pre-registered comparisons: each sweep file's `hypotheses` tested over
//! its seeds, then every p-value of the campaign adjusted together by Holm's step-down
//! method, which keeps the chance of any false positive among them at most the level
//! (here 0.05) without assuming the tests independent. A sweep's other tests (against
//! configuration 0, every pair) stay unadjusted: they are for reading, these for claims.

use std::fmt::Write as _;

use serde::{Deserialize, Serialize};

use super::stats::{mann_whitney, mean};
use super::summary::{cell, metric_labels, per_seed, Outcome};
use super::SweepSpec;

/// The family-wise error level the adjusted p-values are read against.
pub const LEVEL: f64 = 0.05;

/// One hypothesis tested, with its campaign-wide adjusted p-value.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Tested {
    pub sweep: String,
    pub name: String,
    pub metric: String,
    pub configuration: usize,
    pub against: usize,
    pub seeds: (usize, usize),
    pub means: (f64, f64),
    /// Mann-Whitney U of `configuration` against `against`, and its two-sided p.
    pub u: f64,
    pub p: f64,
    /// Holm's adjusted p over the whole campaign; set by [`holm`].
    pub p_holm: f64,
}

/// The sweep's hypotheses on its finished children (unadjusted until [`holm`]).
pub fn test(spec: &SweepSpec, outcomes: &[Outcome]) -> Vec<Tested> {
    let labels = metric_labels(spec);
    spec.hypotheses
        .iter()
        .filter_map(|h| {
            // Validation guarantees the metric; a hand-built spec without it is skipped.
            let m = labels.iter().position(|l| *l == h.metric)?;
            let a = per_seed(outcomes, h.configuration, |o| Some(o.finals[m]));
            let b = per_seed(outcomes, h.against, |o| Some(o.finals[m]));
            let (u, p) = mann_whitney(&a, &b);
            Some(Tested {
                sweep: spec.name.clone(),
                name: h.name.clone(),
                metric: h.metric.clone(),
                configuration: h.configuration,
                against: h.against,
                seeds: (a.len(), b.len()),
                means: (mean(&a), mean(&b)),
                u,
                p,
                p_holm: p,
            })
        })
        .collect()
}

/// Holm's step-down adjustment over all of `tested`: with the m p-values in ascending
/// order, the i-th (from 0) becomes max over j <= i of min(1, (m - j) p_(j)). A test
/// without a p (no seeds on a side) stays without one and does not count towards m.
pub fn holm(tested: &mut [Tested]) {
    let mut order: Vec<usize> = (0..tested.len())
        .filter(|&i| tested[i].p.is_finite())
        .collect();
    order.sort_by(|&a, &b| tested[a].p.total_cmp(&tested[b].p));
    let m = order.len();
    let mut running = 0.0f64;
    for (rank, &i) in order.iter().enumerate() {
        running = running.max(((m - rank) as f64 * tested[i].p).min(1.0));
        tested[i].p_holm = running;
    }
    for t in tested.iter_mut().filter(|t| !t.p.is_finite()) {
        t.p_holm = f64::NAN;
    }
}

pub fn to_csv(tested: &[Tested]) -> String {
    let mut csv = String::from(
        "sweep,hypothesis,metric,configuration,against,seeds,seeds_against,mean,mean_against,u,p,p_holm\n",
    );
    for t in tested {
        let _ = writeln!(
            csv,
            "{},\"{}\",{},c{},c{},{},{},{},{},{},{},{}",
            t.sweep,
            t.name.replace('"', "\"\""),
            t.metric,
            t.configuration,
            t.against,
            t.seeds.0,
            t.seeds.1,
            cell(Some(t.means.0)),
            cell(Some(t.means.1)),
            cell(Some(t.u)),
            cell(Some(t.p)),
            cell(Some(t.p_holm)),
        );
    }
    csv
}

/// A `hypotheses.csv` that [`from_csv`] cannot read back.
#[derive(Debug, thiserror::Error)]
pub enum CsvError {
    #[error("{0}")]
    Csv(#[from] csv::Error),
    #[error("line {line}: `{value}` is not a configuration (c0, c1, ...)")]
    Configuration { line: u64, value: String },
}

/// One row of [`to_csv`]'s table, as written (empty cells where a value was missing).
#[derive(Deserialize)]
struct CsvRow {
    sweep: String,
    hypothesis: String,
    metric: String,
    configuration: String,
    against: String,
    seeds: usize,
    seeds_against: usize,
    mean: Option<f64>,
    mean_against: Option<f64>,
    u: Option<f64>,
    p: Option<f64>,
}

/// The hypotheses of a `hypotheses.csv` ([`to_csv`]), each with its unadjusted p (and
/// `p_holm` set back to it, as [`test`] leaves them): so that finished sweeps can be
/// adjusted as one family from the results they wrote, without their runs.
pub fn from_csv(text: &str) -> Result<Vec<Tested>, CsvError> {
    let mut reader = csv::Reader::from_reader(text.as_bytes());
    let headers = reader.headers()?.clone();
    let mut tested = Vec::new();
    for record in reader.records() {
        let record = record?;
        let line = record.position().map_or(0, |p| p.line());
        let row: CsvRow = record.deserialize(Some(&headers))?;
        let index = |value: &str| {
            value
                .strip_prefix('c')
                .and_then(|n| n.parse().ok())
                .ok_or_else(|| CsvError::Configuration {
                    line,
                    value: value.to_string(),
                })
        };
        let p = row.p.unwrap_or(f64::NAN);
        tested.push(Tested {
            configuration: index(&row.configuration)?,
            against: index(&row.against)?,
            sweep: row.sweep,
            name: row.hypothesis,
            metric: row.metric,
            seeds: (row.seeds, row.seeds_against),
            means: (
                row.mean.unwrap_or(f64::NAN),
                row.mean_against.unwrap_or(f64::NAN),
            ),
            u: row.u.unwrap_or(f64::NAN),
            p,
            p_holm: p,
        });
    }
    Ok(tested)
}

pub fn to_markdown(tested: &[Tested]) -> String {
    let mut md = format!(
        "# Pre-registered hypotheses\n\n\
         Each sweep file's `hypotheses`, fixed before it ran: two-sided Mann-Whitney U over \
         the seeds, then Holm's adjustment over all {} of them together. A difference \
         counts only where the adjusted p is below {LEVEL}.\n\n\
         | sweep | hypothesis | metric | configuration | against | means | p | Holm p | holds at {LEVEL} |\n\
         |---|---|---|---|---|---|---|---|---|\n",
        tested.iter().filter(|t| t.p.is_finite()).count()
    );
    for t in tested {
        let _ = writeln!(
            md,
            "| {} | {} | {} | c{} ({} seeds) | c{} ({} seeds) | {:.3} vs {:.3} | {} | {} | {} |",
            t.sweep,
            t.name,
            t.metric,
            t.configuration,
            t.seeds.0,
            t.against,
            t.seeds.1,
            t.means.0,
            t.means.1,
            p_text(t.p),
            p_text(t.p_holm),
            if t.p_holm < LEVEL { "yes" } else { "no" },
        );
    }
    md
}

fn p_text(p: f64) -> String {
    match p {
        p if !p.is_finite() => "-".into(),
        p if p < 0.001 => "< 0.001".into(),
        p => format!("{p:.3}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tested(p: f64) -> Tested {
        Tested {
            sweep: "s".into(),
            name: "h".into(),
            metric: "goal_achievement".into(),
            configuration: 1,
            against: 0,
            seeds: (10, 10),
            means: (0.0, 0.0),
            u: 0.0,
            p,
            p_holm: p,
        }
    }

    /// p 0.01, 0.04, 0.03, 0.005 over m = 4 become 0.03 (0.01 x 3), 0.06 (0.04 x 1 is
    /// below the 0.06 before it), 0.06 (0.03 x 2) and 0.02 (0.005 x 4).
    #[test]
    fn holm_steps_down_and_stays_monotone() {
        let mut t: Vec<Tested> = [0.01, 0.04, 0.03, 0.005, f64::NAN]
            .into_iter()
            .map(tested)
            .collect();
        holm(&mut t);
        let adjusted: Vec<f64> = t.iter().map(|t| t.p_holm).collect();
        for (a, b) in adjusted.iter().zip([0.03, 0.06, 0.06, 0.02]) {
            assert!((a - b).abs() < 1e-12, "{adjusted:?}");
        }
        assert!(adjusted[4].is_nan(), "a test without a p stays without one");
        let mut big: Vec<Tested> = [0.5, 0.9].into_iter().map(tested).collect();
        holm(&mut big);
        assert_eq!(big[0].p_holm, 1.0, "capped at 1");
        assert_eq!(big[1].p_holm, 1.0);
    }

    /// A written table reads back as it was tested (names with quotes and commas
    /// included), its adjusted p set back to the unadjusted one; a bad configuration cell
    /// is refused with its line.
    #[test]
    fn the_csv_reads_back_unadjusted() {
        let mut written = vec![tested(0.01), tested(0.2)];
        written[0].name = "c1 \"wins\", by far".into();
        written[1].configuration = 12;
        written[1].means = (0.25, 0.5);
        let expected = written.clone();
        holm(&mut written);
        assert_ne!(
            written[0].p_holm, written[0].p,
            "the table holds adjusted values"
        );
        assert_eq!(from_csv(&to_csv(&written)).unwrap(), expected);
        let bad = to_csv(&written).replacen(",c12,", ",twelve,", 1);
        match from_csv(&bad) {
            Err(CsvError::Configuration { line: 3, value }) => assert_eq!(value, "twelve"),
            other => panic!("{other:?}"),
        }
    }

    /// A sweep's hypotheses are tested on the named configurations and metric.
    #[test]
    fn hypotheses_test_the_named_pair() {
        let spec = SweepSpec::from_json(
            &serde_json::json!({"name": "t", "base": {"task": "cartpole", "total_steps": 1000},
                "grid": {"ppo.lam": [0.9, 0.95, 0.99]}, "seeds": 3,
                "hypotheses": [{"name": "c2 above c1", "metric": "policy_goal_achievement",
                                "configuration": 2, "against": 1}]})
            .to_string(),
        )
        .unwrap();
        spec.expand().unwrap();
        let outcome = |configuration: usize, goal: f64| {
            Outcome::new(&spec, configuration, |_| Some(vec![0.0]), (0.0, goal)).unwrap()
        };
        let outcomes: Vec<Outcome> = [(1, 0.1), (1, 0.2), (1, 0.3), (2, 0.7), (2, 0.8), (2, 0.9)]
            .into_iter()
            .chain([(0, 1.0)])
            .map(|(c, g)| outcome(c, g))
            .collect();
        let t = test(&spec, &outcomes);
        assert_eq!(t.len(), 1);
        assert_eq!(
            (t[0].configuration, t[0].against, t[0].seeds),
            (2, 1, (3, 3))
        );
        assert!((t[0].means.0 - 0.8).abs() < 1e-12 && (t[0].means.1 - 0.2).abs() < 1e-12);
        assert_eq!(t[0].u, 9.0, "every seed of c2 above every seed of c1");
        assert!(
            (t[0].p - 0.1).abs() < 1e-12,
            "the smallest p of 3 against 3"
        );
    }
}
