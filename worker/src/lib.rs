//! The worker: claims a job, trains it through the engine's loop with the database as
//! its sink (metrics, heartbeats, checkpoints), then stores the policy and finishes the
//! job, or hands it back. Training runs on a blocking thread; the store is reached
//! through the async runtime's handle. Evaluations, which someone is usually waiting for
//! and which last seconds, are claimed before jobs.

use std::time::Duration;

use engine::model::ModelLimits;
use engine::train::{
    self, Checkpoint, Metrics, Next, Outcome, RunError, Sink, TrainError, Trainer,
};
use jobs::store::{Beat, Claim, ErrorCode, JobError, JobProgress, Status, Store, StoreError};
use tokio::runtime::Handle;
use tokio::sync::watch;

#[derive(Clone, Debug)]
pub struct RunnerConfig {
    /// Names this worker in the job's events.
    pub name: String,
    /// A lease not renewed for this long is taken over by another worker.
    pub lease: Duration,
    /// Idle wait between looks at the queue. On PostgreSQL a notification ends the wait
    /// when work is queued, and the worker looks at least every
    /// [`jobs::store::NOTIFIED_POLL`].
    pub poll: Duration,
    /// Iterations between checkpoints written to the database.
    pub checkpoint_every: u64,
    /// Base delay before an expired job runs again (times its attempts in a row without
    /// a checkpoint).
    pub backoff: Duration,
    /// Memory one job may use here: a job estimated above it fails with
    /// `resource_limit` rather than running the machine out of memory (and being retried
    /// on the next worker after the kernel kills this one).
    pub memory_budget_bytes: u64,
}

impl Default for RunnerConfig {
    fn default() -> Self {
        Self {
            name: format!("worker-{}", std::process::id()),
            lease: Duration::from_secs(15),
            poll: Duration::from_millis(250),
            checkpoint_every: 5,
            backoff: Duration::from_secs(1),
            memory_budget_bytes: jobs::limits::Limits::default().max_job_memory_bytes,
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
    // Subscribed before the first look, so work queued meanwhile is not missed.
    let mut queue = store.subscribe_queue();
    let mut failures = 0u32;
    loop {
        if *shutdown.borrow() {
            return;
        }
        match next_job(&store, &cfg, &shutdown).await {
            Ok(true) => failures = 0,
            Ok(false) => {
                failures = 0;
                tokio::select! {
                    _ = queue.wait(cfg.poll) => {}
                    _ = shutdown.changed() => {}
                }
            }
            Err(e) => {
                failures += 1;
                let wait = cfg.poll * 2u32.pow(failures.min(5));
                tracing::warn!(worker = %cfg.name, error = %e, retry_in = ?wait, "store error");
                tokio::select! {
                    _ = tokio::time::sleep(wait) => {}
                    _ = shutdown.changed() => {}
                }
            }
        }
    }
}

/// Reaps expired leases and runs the next evaluation or else trains the next job, if
/// there is one; `Ok(false)` when both queues are empty.
async fn next_job(
    store: &Store,
    cfg: &RunnerConfig,
    shutdown: &watch::Receiver<bool>,
) -> Result<bool, StoreError> {
    store.reap(cfg.backoff.as_millis() as i64).await?;
    if let Some(claim) = store
        .claim_evaluation(&cfg.name, cfg.lease.as_millis() as i64)
        .await?
    {
        let (id, attempt) = (claim.id.clone(), claim.attempt);
        // A module trained on a model runs on that model's episodes.
        let model = match &claim.spec.model {
            Some(m) => store.model_files(&claim.tenant, &m.id).await?,
            None => None,
        };
        let outcome = tokio::task::spawn_blocking(move || {
            let _loaded = match model {
                Some(files) => Some(
                    jobs::model::load(&files, &ModelLimits::unlimited())
                        .map_err(|e| JobError::new(ErrorCode::InvalidModel, e))?,
                ),
                None => None,
            };
            jobs::evaluation::run(&claim)
        })
        .await
        // A panic would come back on every attempt: fail the evaluation with it.
        .unwrap_or_else(|e| Err(JobError::new(ErrorCode::Panicked, e)));
        store.finish_evaluation(&id, attempt, outcome).await?;
        return Ok(true);
    }
    let Some(claim) = store.claim(&cfg.name, cfg.lease.as_millis() as i64).await? else {
        return Ok(false);
    };
    let (s, c, stop, job) = (store.clone(), cfg.clone(), shutdown.clone(), claim.clone());
    let handle = Handle::current();
    match tokio::task::spawn_blocking(move || train_job(&handle, &s, &c, &job, &stop)).await {
        Ok(trained) => trained.map(|()| true),
        // A panic would come back on every attempt: fail the job with it.
        Err(e) => {
            let e = JobError::new(ErrorCode::Panicked, e);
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

/// The training loop's sink for one attempt: every write fenced by the attempt number.
struct Database<'a> {
    handle: &'a Handle,
    store: &'a Store,
    claim: &'a Claim,
    lease_ms: i64,
    shutdown: &'a watch::Receiver<bool>,
}

/// How long a training attempt rides out a database it cannot reach (a restart or a
/// failover takes seconds) before it gives up and leaves the job to its lease's expiry.
const RECONNECT_FOR: Duration = Duration::from_secs(60);

impl Database<'_> {
    /// Runs a store call, repeating it while the database is out of reach. Repeating is
    /// safe: every write is fenced by the attempt and stores the same row again (upserts),
    /// and once the lease has passed to another worker the fence refuses it.
    fn call<T, F>(&self, call: impl Fn() -> F) -> Result<T, StoreError>
    where
        F: std::future::Future<Output = Result<T, StoreError>>,
    {
        let deadline = std::time::Instant::now() + RECONNECT_FOR;
        let mut wait = Duration::from_millis(100);
        loop {
            match self.handle.block_on(call()) {
                Err(e) if e.is_connection() && std::time::Instant::now() < deadline => {
                    tracing::warn!(job = %self.claim.id, error = %e, retry_in = ?wait, "database out of reach");
                    std::thread::sleep(wait);
                    wait = (wait * 2).min(Duration::from_secs(2));
                }
                done => return done,
            }
        }
    }
}

impl Sink for Database<'_> {
    type Error = StoreError;

    fn record(&mut self, m: &Metrics) -> Result<Next, StoreError> {
        let (id, attempt) = (self.claim.id.as_str(), self.claim.attempt);
        let rows = std::slice::from_ref(m);
        if !self.call(|| self.store.write_metrics(id, attempt, rows))? {
            return Ok(Next::Stop); // another attempt owns the job now
        }
        let progress = progress(m, self.claim.spec.total_steps);
        let beat = || {
            self.store
                .heartbeat(id, attempt, self.lease_ms, Some(&progress))
        };
        Ok(match self.call(beat)? {
            Beat::Lost => Next::Stop,
            Beat::Cancel => {
                self.call(|| self.store.finish(id, attempt, Status::Cancelled, None))?;
                Next::Stop
            }
            // A stopping worker checkpoints and hands the job back.
            Beat::Continue if *self.shutdown.borrow() => Next::Pause,
            Beat::Continue => Next::Continue,
        })
    }

    fn checkpoint(&mut self, ck: &Checkpoint) -> Result<bool, StoreError> {
        let (id, attempt) = (self.claim.id.as_str(), self.claim.attempt);
        self.call(|| self.store.save_checkpoint(id, attempt, ck))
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
    let _keepalive = Keepalive::start(handle, store, id, attempt, cfg.lease);
    let fail = |e: JobError| {
        handle
            .block_on(store.finish(id, attempt, Status::Failed, Some(&e)))
            .map(|_| ())
    };
    // A template's model, loaded for the run: the spec names it by its id.
    let _model = match &claim.spec.model {
        None => None,
        Some(_) => match handle.block_on(store.job_model_files(id)) {
            Ok(Some(files)) => match jobs::model::load(&files, &ModelLimits::unlimited()) {
                Ok(m) => Some(m),
                Err(e) => return fail(JobError::new(ErrorCode::InvalidModel, e)),
            },
            Ok(None) => {
                return fail(JobError::new(
                    ErrorCode::ModelMissing,
                    "the job's model is no longer stored",
                ))
            }
            Err(StoreError::BadModel(e)) => return fail(JobError::new(ErrorCode::InvalidModel, e)),
            Err(e) => return Err(e),
        },
    };
    match engine::cost::estimate(&claim.spec) {
        Some(cost) if cost.memory_bytes > cfg.memory_budget_bytes => {
            return fail(JobError::new(
                ErrorCode::ResourceLimit,
                format!(
                    "the job needs about {} MiB, above this worker's budget of {} MiB",
                    cost.memory_bytes >> 20,
                    cfg.memory_budget_bytes >> 20
                ),
            ))
        }
        _ => {}
    }
    let trainer = match handle.block_on(store.resume_point(id, attempt)) {
        Ok(Some(ck)) => Trainer::resume(&claim.spec, &ck)
            .map_err(|e| JobError::new(ErrorCode::BadCheckpoint, e)),
        // Retrying cannot fix a spec the engine refuses: fail at once with the reason.
        Ok(None) => Trainer::new(&claim.spec).map_err(|e| JobError::new(ErrorCode::InvalidSpec, e)),
        Err(StoreError::BadCheckpoint(e)) => Err(JobError::new(ErrorCode::BadCheckpoint, e)),
        Err(e) => return Err(e),
    };
    let mut trainer = match trainer {
        Ok(t) => t,
        Err(e) => return fail(e),
    };
    let mut sink = Database {
        handle,
        store,
        claim,
        lease_ms: cfg.lease.as_millis() as i64,
        shutdown,
    };
    let last = match train::run(&mut trainer, &mut sink, cfg.checkpoint_every) {
        Ok(Outcome::Finished(ck)) => ck,
        Ok(Outcome::Paused(_)) => return handle.block_on(store.release(id, attempt)).map(|_| ()),
        Ok(Outcome::Stopped) => return Ok(()),
        Err(RunError::Train(e @ TrainError::NonFinite(_))) => {
            return fail(JobError::new(ErrorCode::NonFinite, e))
        }
        Err(RunError::Train(e)) => return fail(JobError::new(ErrorCode::TrainError, e)),
        // Resuming would lose the run: fail rather than carry on without checkpoints.
        Err(RunError::Checkpoint(e)) => return fail(JobError::new(ErrorCode::CheckpointFailed, e)),
        Err(RunError::Sink(e)) => return Err(e),
    };
    // The trained policy as a sandboxed module with its deterministic evaluation, stored
    // before the job is marked done.
    let mut policy = match jobs::policy::compile(&claim.spec, &last, id) {
        Ok(p) => p,
        Err(e) => return fail(JobError::new(ErrorCode::ExportFailed, e)),
    };
    // The evaluation is a summary's extra: a module that traps or runs out of fuel in it
    // still leaves a trained job (its sweep summary then lacks the policy's figures).
    match jobs::policy::evaluate(&claim.spec, &policy.wasm) {
        Ok(e) => policy.evaluation = Some(e),
        Err(e) => tracing::warn!(job = id, error = %e, "the final policy's evaluation failed"),
    }
    // A connection lost here would cost the whole attempt: ride it out as training does.
    if !sink.call(|| store.save_policy(id, attempt, &policy))? {
        return Ok(());
    }
    sink.call(|| store.finish(id, attempt, Status::Succeeded, None))?;
    Ok(())
}
