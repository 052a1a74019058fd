//! Helpers shared by the end-to-end tests. Each test crate uses some of them.
#![allow(dead_code)]

use std::process::{Command, Output};

use serde_json::Value;

/// Runs the real `gage` binary on two environment threads.
pub fn gage(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_gage"))
        .args(["--threads", "2"])
        .args(args)
        .output()
        .expect("the gage binary runs")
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
