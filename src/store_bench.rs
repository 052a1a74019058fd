//! `gage bench-store`: how fast workers claim jobs from a store, and that none is claimed
//! twice. `workers` claimers, each with its own store handle and connection pool (as on
//! as many machines), take `jobs` queued jobs until the queue is empty; the figure is
//! claims per second of wall time, and the run fails if any job was claimed twice or not
//! at all. `bench/postgres.sh` runs it on SQLite and on PostgreSQL side by side.

use std::collections::HashMap;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use engine::spec::JobSpec;
use jobs::store::{Store, DEFAULT_MAX_ATTEMPTS};

pub async fn run(database: &str, workers: usize, jobs: usize) -> Result<()> {
    let store = Store::open(database).await.context("opening the store")?;
    let spec = JobSpec::from_json(r#"{"task": "pendulum", "total_steps": 1024}"#)?;
    let run = format!("bench-{}", std::process::id());
    for i in 0..jobs {
        // Four tenants, so the claim's fair order has work to do.
        let tenant = format!("{run}-t{}", i % 4);
        store
            .create_job(&tenant, &format!("{run}-{i}"), &spec, DEFAULT_MAX_ATTEMPTS)
            .await?;
    }
    let mut claimers = Vec::new();
    for w in 0..workers {
        let store = Store::open(database).await?;
        claimers.push(async move {
            let mut ids = Vec::new();
            while let Some(claim) = store.claim(&format!("bench-{w}"), 600_000).await? {
                ids.push(claim.id);
            }
            anyhow::Ok(ids)
        });
    }
    let start = Instant::now();
    let handles: Vec<_> = claimers.into_iter().map(tokio::spawn).collect();
    let mut times_claimed: HashMap<String, usize> = HashMap::new();
    let mut per_worker = Vec::new();
    for h in handles {
        let ids = h.await??;
        per_worker.push(ids.len());
        for id in ids {
            *times_claimed.entry(id).or_default() += 1;
        }
    }
    let seconds = start.elapsed().as_secs_f64();
    let twice = times_claimed.values().filter(|&&n| n > 1).count();
    if twice > 0 || times_claimed.len() != jobs {
        bail!(
            "{twice} jobs claimed more than once, {} of {jobs} claimed",
            times_claimed.len()
        );
    }
    println!(
        "{:?}: {jobs} jobs claimed by {workers} workers in {seconds:.2} s: {:.0} claims/s, \
         none twice (per worker: min {}, max {})",
        store.backend(),
        jobs as f64 / seconds,
        per_worker.iter().min().unwrap_or(&0),
        per_worker.iter().max().unwrap_or(&0),
    );
    Ok(())
}
