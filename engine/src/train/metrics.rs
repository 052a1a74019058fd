//! What a run logs: [`Metrics`] once per iteration, and [`MetricsRow`], its one encoding
//! for CSV files, the database and the HTTP API (JSON objects or CSV).

use std::fmt;

use serde::de::{MapAccess, Visitor};
use serde::ser::SerializeMap;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// Everything logged once per iteration (PPO) or per `log_every` steps (SAC).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Metrics {
    pub iteration: u64,
    pub env_steps: u64,
    /// Mean return of the recent finished episodes (NaN before the first); see
    /// [`super::PPO_EPISODE_WINDOW`].
    pub episode_return: f64,
    /// Mean per-episode goal achievement of the recent finished episodes.
    pub goal_achievement: f64,
    pub episodes: u64,
    /// GAGE's tracked goal achievement.
    pub g: f64,
    /// The algorithm's own columns, in a fixed order per algorithm.
    pub values: Vec<(String, f64)>,
    /// The task's episode metrics (e.g. `gym_return`), last-100 means.
    pub task_metrics: Vec<(String, f64)>,
    pub steps_per_second: f64,
    pub collection_seconds: f64,
    pub update_seconds: f64,
}

impl Metrics {
    /// Columns that depend on wall-clock time, excluded from reproducibility checks.
    pub const WALL_CLOCK: &'static [&'static str] = &[
        "steps_per_second",
        "collection_seconds",
        "update_seconds",
        "updates_per_second",
    ];

    /// (name, value) in a fixed order: the column layout.
    pub fn columns(&self) -> Vec<(String, f64)> {
        let mut c: Vec<(String, f64)> = vec![
            ("iteration".into(), self.iteration as f64),
            ("env_steps".into(), self.env_steps as f64),
            ("episode_return".into(), self.episode_return),
            ("goal_achievement".into(), self.goal_achievement),
            ("episodes".into(), self.episodes as f64),
            ("g".into(), self.g),
        ];
        c.extend(self.values.iter().cloned());
        c.extend(self.task_metrics.iter().cloned());
        c.push(("steps_per_second".into(), self.steps_per_second));
        c.push(("collection_seconds".into(), self.collection_seconds));
        c.push(("update_seconds".into(), self.update_seconds));
        c
    }

    /// An algorithm column by name.
    pub fn get(&self, name: &str) -> Option<f64> {
        self.values.iter().find(|(k, _)| k == name).map(|(_, v)| *v)
    }
}

/// One logged row as it is stored and served: named values in column order, a
/// non-finite value (no episode finished yet, no update ran) as missing. JSON: an object
/// with `null` for missing; CSV: an empty cell.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct MetricsRow(pub Vec<(String, Option<f64>)>);

impl From<&Metrics> for MetricsRow {
    fn from(m: &Metrics) -> Self {
        Self(
            m.columns()
                .into_iter()
                .map(|(k, v)| (k, v.is_finite().then_some(v)))
                .collect(),
        )
    }
}

impl MetricsRow {
    /// A column by name (`None` when absent or missing).
    pub fn get(&self, name: &str) -> Option<f64> {
        self.0.iter().find(|(k, _)| k == name).and_then(|(_, v)| *v)
    }

    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.0.iter().map(|(k, _)| k.as_str())
    }

    /// The row's cells under `header` (a missing or absent column is an empty cell).
    pub fn csv_cells(&self, header: &[&str]) -> Vec<String> {
        header
            .iter()
            .map(|name| self.get(name).map(|v| format!("{v}")).unwrap_or_default())
            .collect()
    }

    /// Rows as CSV text, the header taken from the first row.
    pub fn to_csv(rows: &[MetricsRow]) -> String {
        let Some(first) = rows.first() else {
            return String::new();
        };
        let header: Vec<&str> = first.names().collect();
        let mut out = header.join(",") + "\n";
        for r in rows {
            out += &r.csv_cells(&header).join(",");
            out.push('\n');
        }
        out
    }
}

impl Serialize for MetricsRow {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut map = s.serialize_map(Some(self.0.len()))?;
        for (k, v) in &self.0 {
            map.serialize_entry(k, v)?;
        }
        map.end()
    }
}

impl<'de> Deserialize<'de> for MetricsRow {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Row;
        impl<'de> Visitor<'de> for Row {
            type Value = MetricsRow;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("an object of numbers or nulls")
            }
            // Visiting the map keeps the stored column order.
            fn visit_map<A: MapAccess<'de>>(self, mut a: A) -> Result<MetricsRow, A::Error> {
                let mut cols = Vec::with_capacity(a.size_hint().unwrap_or(0));
                while let Some(entry) = a.next_entry::<String, Option<f64>>()? {
                    cols.push(entry);
                }
                Ok(MetricsRow(cols))
            }
        }
        d.deserialize_map(Row)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_row_keeps_its_column_order_and_missing_values_through_json_and_csv() {
        let row = MetricsRow(vec![
            ("iteration".into(), Some(3.0)),
            ("episode_return".into(), None),
            ("a_late_name".into(), Some(0.125)),
            ("b".into(), Some(-0.25)),
        ]);
        let json = serde_json::to_string(&row).unwrap();
        assert_eq!(
            json,
            r#"{"iteration":3.0,"episode_return":null,"a_late_name":0.125,"b":-0.25}"#
        );
        let back: MetricsRow = serde_json::from_str(&json).unwrap();
        assert_eq!(back, row);
        assert_eq!(
            MetricsRow::to_csv(&[row.clone(), row]),
            "iteration,episode_return,a_late_name,b\n3,,0.125,-0.25\n3,,0.125,-0.25\n"
        );
    }
}
