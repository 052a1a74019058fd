//! The job runner: claim a job, train it with heartbeats and checkpoints, then finish it
//! or hand it back. Training runs on a blocking thread; the store is reached through the
//! async runtime's handle.

use std::time::Duration;

use tokio::runtime::Handle;
use tokio::sync::watch;

use crate::store::{Beat, Claim, JobError, JobProgress, Status, Store, StoreError};
use crate::train::{Checkpoint, Metrics, TrainError, TrainState, Trainer};

#[derive(Clone, Debug)]
pub struct RunnerConfig {
    /// Names this worker in the job's events.
    pub name: String,
    /// A lease not renewed for this long is taken over by another worker.
    pub lease: Duration,
    /// Idle wait between looks at the queue.
    pub poll: Duration,
    /// Iterations between checkpoints written to the database.
    pub checkpoint_every: u64,
    /// Base delay before an expired job runs again (times its attempt number).
    pub backoff: Duration,
}

impl Default for RunnerConfig {
    fn default() -> Self {
        Self {
            name: format!("worker-{}", std::process::id()),
            lease: Duration::from_secs(15),
            poll: Duration::from_millis(250),
            checkpoint_every: 5,
            backoff: Duration::from_secs(1),
        }
    }
}

/// Claims and runs jobs until `shutdown` turns true. A job running at shutdown is
/// checkpointed and put back in the queue.
///
/// A store error (a database locked past the busy timeout, a full disk) does not stop the
/// worker: it waits with a backoff that grows to 32 poll intervals and goes on. The job it
/// held, if any, goes back to the queue when its lease expires (the reaper applies the
/// backoff and `max_attempts`) and resumes from its checkpoint.
pub async fn run(store: Store, cfg: RunnerConfig, mut shutdown: watch::Receiver<bool>) {
    let mut failures = 0u32;
    loop {
        if *shutdown.borrow() {
            return;
        }
        let wait = match next_job(&store, &cfg, &shutdown).await {
            Ok(true) => {
                failures = 0;
                continue;
            }
            Ok(false) => {
                failures = 0;
                cfg.poll
            }
            Err(e) => {
                failures += 1;
                let wait = cfg.poll * 2u32.pow(failures.min(5));
                tracing::warn!(worker = %cfg.name, error = %e, retry_in = ?wait, "store error");
                wait
            }
        };
        tokio::select! {
            _ = tokio::time::sleep(wait) => {}
            _ = shutdown.changed() => {}
        }
    }
}

/// Reaps expired leases and trains the next job, if there is one; `Ok(false)` when the
/// queue is empty.
async fn next_job(
    store: &Store,
    cfg: &RunnerConfig,
    shutdown: &watch::Receiver<bool>,
) -> Result<bool, StoreError> {
    store.reap(cfg.backoff.as_millis() as i64).await?;
    let Some(claim) = store.claim(&cfg.name, cfg.lease.as_millis() as i64).await? else {
        return Ok(false);
    };
    let (s, c, stop, job) = (store.clone(), cfg.clone(), shutdown.clone(), claim.clone());
    let handle = Handle::current();
    match tokio::task::spawn_blocking(move || train_job(&handle, &s, &c, &job, &stop)).await {
        Ok(trained) => trained.map(|()| true),
        // A panic would come back on every attempt: fail the job with it.
        Err(e) => {
            let e = error("panicked", e);
            store
                .finish(&claim.id, claim.attempt, Status::Failed, Some(&e))
                .await?;
            Ok(true)
        }
    }
}

/// Renews a job's lease on a timer while it trains. Heartbeats also come after every
/// iteration, but one iteration can outlast the lease: SAC logs every `log_every` env
/// steps, about a minute for the paper's [512, 512] networks on this machine. Stale or
/// cancelled attempts are caught by the next per-iteration heartbeat, which checks the
/// same fence; this task only keeps a healthy attempt's lease.
struct Keepalive(tokio::task::JoinHandle<()>);

impl Keepalive {
    fn start(handle: &Handle, store: &Store, id: &str, attempt: i64, lease: Duration) -> Self {
        let (store, id) = (store.clone(), id.to_string());
        Self(handle.spawn(async move {
            loop {
                tokio::time::sleep((lease / 3).max(Duration::from_millis(100))).await;
                match store
                    .heartbeat(&id, attempt, lease.as_millis() as i64, None)
                    .await
                {
                    Ok(Beat::Continue) => {}
                    Ok(Beat::Cancel | Beat::Lost) => return,
                    Err(e) => tracing::warn!(job = %id, error = %e, "lease renewal failed"),
                }
            }
        }))
    }
}

impl Drop for Keepalive {
    fn drop(&mut self) {
        self.0.abort();
    }
}

/// What became of a checkpoint.
enum Saved {
    Stored,
    /// Another attempt owns the job: stop, writing nothing more.
    Lost,
    /// The checkpoint could not be made; resuming would lose the run, so the job fails.
    Failed(JobError),
}

fn error(code: &str, message: impl ToString) -> JobError {
    JobError {
        code: code.into(),
        message: message.to_string(),
    }
}

/// One metrics row as a JSON object (non-finite values as null).
pub fn metrics_json(m: &Metrics) -> serde_json::Value {
    let mut map = serde_json::Map::new();
    for (k, v) in m.columns() {
        let value = if v.is_finite() {
            serde_json::json!(v)
        } else {
            serde_json::Value::Null
        };
        map.insert(k, value);
    }
    serde_json::Value::Object(map)
}

fn progress(m: &Metrics, total_steps: u64) -> JobProgress {
    let finite = |v: f64| v.is_finite().then_some(v);
    let remaining = total_steps.saturating_sub(m.env_steps) as f64;
    JobProgress {
        env_steps: m.env_steps,
        total_steps,
        episode_return: finite(m.episode_return),
        goal_achievement: finite(m.goal_achievement),
        g: finite(m.g),
        sigma: m.get("sigma_mean").and_then(finite),
        steps_per_second: finite(m.steps_per_second),
        eta_seconds: finite(remaining / m.steps_per_second),
    }
}

fn train_job(
    handle: &Handle,
    store: &Store,
    cfg: &RunnerConfig,
    claim: &Claim,
    shutdown: &watch::Receiver<bool>,
) -> Result<(), StoreError> {
    let (id, attempt) = (claim.id.as_str(), claim.attempt);
    let lease = cfg.lease.as_millis() as i64;
    let _keepalive = Keepalive::start(handle, store, id, attempt, cfg.lease);
    let fail = |e: JobError| {
        handle
            .block_on(store.finish(id, attempt, Status::Failed, Some(&e)))
            .map(|_| ())
    };
    let trainer = match handle.block_on(store.resume_point(id, attempt))? {
        Some(ck) => match serde_json::from_str::<TrainState>(&ck.state) {
            Ok(state) => Trainer::resume(
                &claim.spec,
                &Checkpoint {
                    weights: ck.weights,
                    state,
                },
            )
            .map_err(|e| error("bad_checkpoint", e)),
            Err(e) => Err(error("bad_checkpoint", e)),
        },
        // Retrying cannot fix a spec the engine refuses: fail at once with the reason.
        None => Trainer::new(&claim.spec).map_err(|e| error("invalid_spec", e)),
    };
    let mut trainer = match trainer {
        Ok(t) => t,
        Err(e) => return fail(e),
    };
    let save = |t: &Trainer| -> Result<Saved, StoreError> {
        let ck = match t.checkpoint() {
            Ok(ck) => ck,
            Err(e) => return Ok(Saved::Failed(error("checkpoint_failed", e))),
        };
        let state = serde_json::to_string(&ck.state)?;
        let stored = handle.block_on(store.save_checkpoint(
            id,
            attempt,
            t.iteration(),
            &ck.weights,
            &state,
        ))?;
        Ok(if stored { Saved::Stored } else { Saved::Lost })
    };
    while !trainer.done() {
        let m = match trainer.iterate() {
            Ok(m) => m,
            Err(e @ TrainError::NonFinite(_)) => return fail(error("non_finite", e)),
            Err(e) => return fail(error("train_error", e)),
        };
        let row = (m.iteration, m.env_steps, metrics_json(&m).to_string());
        if !handle.block_on(store.write_metrics(id, attempt, &[row]))? {
            return Ok(()); // another attempt owns the job now
        }
        match handle.block_on(store.heartbeat(
            id,
            attempt,
            lease,
            Some(&progress(&m, claim.spec.total_steps)),
        ))? {
            Beat::Lost => return Ok(()),
            Beat::Cancel => {
                handle.block_on(store.finish(id, attempt, Status::Cancelled, None))?;
                return Ok(());
            }
            Beat::Continue => {}
        }
        let stopping = *shutdown.borrow();
        if stopping || m.iteration % cfg.checkpoint_every.max(1) == 0 {
            match save(&trainer)? {
                Saved::Stored if stopping => {
                    handle.block_on(store.release(id, attempt))?;
                    return Ok(());
                }
                Saved::Stored => {}
                Saved::Lost => return Ok(()),
                Saved::Failed(e) => return fail(e),
            }
        }
    }
    // The trained policy as a sandboxed module, stored before the job is marked done.
    let exported = match trainer.export(Some(id)) {
        Ok(e) => e,
        Err(e) => return fail(error("export_failed", e)),
    };
    let metadata = serde_json::to_string(&exported.metadata)?;
    if !handle.block_on(store.save_policy(id, attempt, &exported.wasm, &metadata))? {
        return Ok(());
    }
    handle.block_on(store.finish(id, attempt, Status::Succeeded, None))?;
    Ok(())
}
