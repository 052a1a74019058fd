//! Helpers shared by the test crates. Each test crate uses some of them.
#![allow(dead_code)]

use std::process::{Command, Output};

use engine::train::Metrics;
use serde_json::Value;

/// Runs the real `gage` binary on two environment threads.
pub fn gage(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_gage"))
        .args(["--threads", "2"])
        .args(args)
        .output()
        .expect("the gage binary runs")
}

/// `gage sweep FILE --out OUT --parallel 1` and `extra` arguments.
pub fn gage_sweep(file: &std::path::Path, out: &std::path::Path, extra: &[&str]) -> Output {
    let (file, out) = (file.to_str().unwrap(), out.to_str().unwrap());
    let mut args = vec!["sweep", file, "--out", out, "--parallel", "1"];
    args.extend_from_slice(extra);
    gage(&args)
}

/// Fails the test when a tool that `scripts/test` provisions is missing: a test that
/// passed without running would hide that nothing was checked.
pub fn require(program: &str) {
    let found = Command::new(program)
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success());
    assert!(
        found,
        "`{program}` is not installed: run scripts/test, which provisions it"
    );
}

/// The f32 bit patterns of a JSON array of action rows, for exact comparisons.
pub fn action_bits(actions: &Value) -> Vec<Vec<u32>> {
    actions
        .as_array()
        .expect("an array of rows")
        .iter()
        .map(|row| {
            row.as_array()
                .expect("a row")
                .iter()
                .map(|a| (a.as_f64().expect("a number") as f32).to_bits())
                .collect()
        })
        .collect()
}

/// The lines of a metrics CSV (header first) as cells, without the wall-clock columns:
/// what two runs of the same spec and seed must agree on.
pub fn without_wall_clock(csv: &str) -> Vec<Vec<String>> {
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().expect("a header").split(',').collect();
    let keep: Vec<usize> = (0..header.len())
        .filter(|&i| !Metrics::WALL_CLOCK.contains(&header[i]))
        .collect();
    std::iter::once(header.join(","))
        .chain(lines.map(str::to_string))
        .map(|line| {
            let cells: Vec<&str> = line.split(',').collect();
            keep.iter().map(|&i| cells[i].to_string()).collect()
        })
        .collect()
}

/// (id, event, data) of each event in an SSE body.
pub fn sse_events(body: &str) -> Vec<(Option<i64>, String, String)> {
    body.split("\n\n")
        .filter(|block| !block.trim().is_empty())
        .filter_map(|block| {
            let (mut id, mut event, mut data) = (None, None, String::new());
            for line in block.lines() {
                if let Some(v) = line
                    .strip_prefix("id: ")
                    .or_else(|| line.strip_prefix("id:"))
                {
                    id = v.trim().parse().ok();
                } else if let Some(v) = line
                    .strip_prefix("event: ")
                    .or_else(|| line.strip_prefix("event:"))
                {
                    event = Some(v.trim().to_string());
                } else if let Some(v) = line
                    .strip_prefix("data: ")
                    .or_else(|| line.strip_prefix("data:"))
                {
                    data.push_str(v);
                }
            }
            event.map(|e| (id, e, data))
        })
        .collect()
}
