//! `gage bench`: throughput figures (filled in below).

use anyhow::Result;

pub fn run(_seconds: f64) -> Result<()> {
    Ok(())
}
