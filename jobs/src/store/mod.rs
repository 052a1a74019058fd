//! The job store, on SQLite or PostgreSQL (chosen by the database URL's scheme): it owns
//! every table and every fenced write. One file per concern: jobs and their queue, sweeps,
//! leases, metrics and events, artifacts (checkpoints and policies), evaluations, models, quotas, keys,
//! idempotency, the queue figures for monitoring, and the wake-ups of listeners.
//!
//! Many processes share one database: every write a worker makes is fenced by its attempt
//! number ([`LIVE_ATTEMPT`]), so a worker whose lease was taken over changes nothing. On
//! SQLite (one machine) that means WAL, a busy timeout and short write transactions; on
//! PostgreSQL (many machines) claims skip rows another claim holds, and notifications wake
//! idle workers and event streams.
//!
//! The SQL is written once, with `?` placeholders, in the dialect both backends share
//! (`ON CONFLICT`, `RETURNING`, CTEs); [`Store::sql`] numbers the placeholders for
//! PostgreSQL. What differs: row locks PostgreSQL needs ([`Store::pg_lock`]) and how a
//! claim numbers itself (see `jobs.rs`).

mod artifacts;
mod backup;
mod evaluations;
mod history;
mod idempotency;
mod jobs;
mod keys;
mod leases;
mod models;
mod quotas;
mod stats;
mod sweeps;
mod wake;

use std::borrow::Cow;
use std::sync::Arc;

use sqlx::any::{AnyPoolOptions, AnyRow};
use sqlx::{AnyPool, Executor};

pub use artifacts::{Evaluation, StoredPolicy};
pub use evaluations::{
    EvaluationClaim, EvaluationRecord, EvaluationRequest, EvaluationResult, ModuleSource,
    MAX_EVALUATION_ATTEMPTS,
};
pub use history::Event;
pub use idempotency::Reservation;
pub use jobs::{Claim, ErrorCode, Job, JobError, JobProgress, Status};
pub use keys::{KeyInfo, KEY_ID_DIGITS};
pub use leases::Beat;
pub use models::{Deleted, ModelRecord};
pub use quotas::QuotaScope;
pub use stats::QueueStats;
pub use sweeps::{ChildCounts, NewChild, Sweep};
pub use wake::{Subscription, NOTIFIED_POLL};

/// Attempts a job gets when its leases keep expiring, unless the server is told otherwise.
pub const DEFAULT_MAX_ATTEMPTS: i64 = 3;

/// The lock a fenced insert or delete takes on its job's row while it checks the fence.
/// On PostgreSQL, under READ COMMITTED, a plain read of the row would let a stale
/// attempt's write that is already under way commit after the job has passed to the next
/// attempt; with the row shared-locked it waits for the claim and then sees the new one.
const FENCE_LOCK: &str = " FOR SHARE";

/// The lock an event's insert takes on its job's row, so that a job's events are numbered
/// in the order they commit. PostgreSQL hands out `seq` at insert and commits later, so
/// two writers' events could otherwise become visible out of order, and an event stream
/// that has read past the later one (`seq > after`) would never send the earlier.
const EVENT_LOCK: &str = " FOR UPDATE";

/// The fence of every write a worker makes: the job is still this attempt's and live.
/// Binds the job id, then the attempt.
const LIVE_ATTEMPT: &str = "id = ? AND attempt = ? AND status IN ('running', 'cancelling')";

#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("database error: {0}")]
    Db(#[from] sqlx::Error),
    #[error("the database URL {0:?} names neither sqlite:// nor postgres://")]
    Url(String),
    #[error("migration failed: {0}")]
    Migrate(#[from] sqlx::migrate::MigrateError),
    #[error("stored JSON is invalid: {0}")]
    Json(#[from] serde_json::Error),
    /// A stored checkpoint that does not decode: retrying will not mend it.
    #[error("the stored checkpoint is unusable: {0}")]
    BadCheckpoint(engine::train::TrainError),
    /// Stored model files that no longer form a model: retrying will not mend them.
    #[error("the stored model is unusable: {0}")]
    BadModel(String),
    #[error("backup refused: {0}")]
    Backup(String),
}

impl StoreError {
    /// Whether the database was out of reach (the connection lost, the server restarting
    /// or failing over), so that the same call may succeed once it is back.
    pub fn is_connection(&self) -> bool {
        match self {
            StoreError::Db(
                sqlx::Error::Io(_)
                | sqlx::Error::Tls(_)
                | sqlx::Error::Protocol(_)
                | sqlx::Error::PoolTimedOut,
            ) => true,
            // PostgreSQL's classes 08 (connection exception) and 57P (shutting down,
            // starting up, terminated by the administrator).
            StoreError::Db(sqlx::Error::Database(e)) => e
                .code()
                .is_some_and(|c| c.starts_with("08") || c.starts_with("57P")),
            _ => false,
        }
    }

    /// Whether the same call may succeed if it is made again: the database out of reach,
    /// busy (SQLite's lock held past the busy timeout, PostgreSQL's serialization
    /// failures and deadlocks) or out of resources (a full disk, too many connections).
    /// Anything else (a stored checkpoint that does not decode, a statement the database
    /// refuses) fails the same way every time.
    pub fn is_transient(&self) -> bool {
        if self.is_connection() {
            return true;
        }
        let StoreError::Db(sqlx::Error::Database(e)) = self else {
            return false;
        };
        e.code().is_some_and(|code| {
            // SQLite's codes are numbers (the primary code in the low byte: SQLITE_BUSY 5,
            // SQLITE_LOCKED 6, SQLITE_FULL 13, with their extended codes); PostgreSQL's
            // are five-character SQLSTATEs (class 53: insufficient resources).
            let sqlite = code.len() < 5
                && code
                    .parse::<u32>()
                    .is_ok_and(|n| matches!(n & 0xff, 5 | 6 | 13));
            sqlite || code.starts_with("53") || matches!(code.as_ref(), "40001" | "40P01")
        })
    }
}

pub type Result<T> = std::result::Result<T, StoreError>;

/// Milliseconds since the Unix epoch.
pub fn now_ms() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_millis() as i64)
        .unwrap_or(0)
}

pub fn sha256_hex(data: &[u8]) -> String {
    use sha2::Digest;
    hex::encode(sha2::Sha256::digest(data))
}

/// Which database a [`Store`] runs on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Backend {
    /// One file on one machine: the embedded default.
    Sqlite,
    /// One server for many machines.
    Postgres,
}

impl Backend {
    /// The backend a database URL names by its scheme.
    pub fn of(url: &str) -> Option<Backend> {
        let scheme = url.split(':').next().unwrap_or_default();
        match scheme {
            "sqlite" => Some(Backend::Sqlite),
            "postgres" | "postgresql" => Some(Backend::Postgres),
            _ => None,
        }
    }
}

#[derive(Clone)]
pub struct Store {
    pool: AnyPool,
    backend: Backend,
    /// PostgreSQL's notifications, fanned out to this process's listeners.
    wake: Option<Arc<wake::Wake>>,
}

/// Connections one process keeps to the database. PostgreSQL's default of 100 connections
/// then serves about 25 processes (API servers and workers together); a larger fleet
/// raises the server's `max_connections`.
const POOL_CONNECTIONS: u32 = 4;

impl Store {
    /// Opens (creating a SQLite file if needed) the database that `url` names
    /// (`sqlite://FILE` or `postgres://...`) and brings its schema up to date.
    pub async fn open(url: &str) -> Result<Self> {
        sqlx::any::install_default_drivers();
        let backend = Backend::of(url).ok_or_else(|| StoreError::Url(url.to_string()))?;
        let (pool, wake) = match backend {
            Backend::Sqlite => (open_sqlite(url).await?, None),
            Backend::Postgres => {
                let pool = AnyPoolOptions::new()
                    .max_connections(POOL_CONNECTIONS)
                    .connect(url)
                    .await?;
                (pool, Some(wake::Wake::start(url).await?))
            }
        };
        match backend {
            Backend::Sqlite => sqlx::migrate!("../migrations/sqlite").run(&pool).await?,
            Backend::Postgres => sqlx::migrate!("../migrations/postgres").run(&pool).await?,
        }
        Ok(Self {
            pool,
            backend,
            wake,
        })
    }

    pub fn backend(&self) -> Backend {
        self.backend
    }

    /// `clause` on PostgreSQL, nothing on SQLite: the row locks PostgreSQL needs where
    /// SQLite, whose writers take turns, gives them for free ([`FENCE_LOCK`],
    /// [`EVENT_LOCK`], and the claims' `FOR UPDATE ... SKIP LOCKED`).
    fn pg_lock<'a>(&self, clause: &'a str) -> &'a str {
        match self.backend {
            Backend::Sqlite => "",
            Backend::Postgres => clause,
        }
    }

    /// `sql` for this backend: PostgreSQL numbers its placeholders (`$1`, `$2`, ...) where
    /// SQLite takes `?`. No statement of the store has a `?` inside a string literal.
    fn sql<'a>(&self, sql: &'a str) -> Cow<'a, str> {
        match self.backend {
            Backend::Sqlite => Cow::Borrowed(sql),
            Backend::Postgres => {
                let mut out = String::with_capacity(sql.len() + 16);
                let mut n = 0;
                for c in sql.chars() {
                    if c == '?' {
                        n += 1;
                        out.push_str(&format!("${n}"));
                    } else {
                        out.push(c);
                    }
                }
                Cow::Owned(out)
            }
        }
    }

    pub async fn ping(&self) -> Result<()> {
        sqlx::query("SELECT 1").execute(&self.pool).await?;
        Ok(())
    }

    /// The tenant's row of `table` with `id` (its `columns`); another tenant's is `None`,
    /// as a missing one.
    async fn tenant_row(
        &self,
        table: &str,
        columns: &str,
        tenant: &str,
        id: &str,
    ) -> Result<Option<AnyRow>> {
        let sql = format!("SELECT {columns} FROM {table} WHERE id = ? AND tenant = ?");
        Ok(sqlx::query(&self.sql(&sql))
            .bind(id)
            .bind(tenant)
            .fetch_optional(&self.pool)
            .await?)
    }

    /// A page of the tenant's rows of `table`, newest first, below `before` (the `seq` of
    /// the previous page's last row).
    async fn tenant_page(
        &self,
        table: &str,
        columns: &str,
        tenant: &str,
        before: Option<i64>,
        limit: i64,
    ) -> Result<Vec<AnyRow>> {
        let sql = format!(
            "SELECT {columns} FROM {table} WHERE tenant = ? AND seq < ? ORDER BY seq DESC LIMIT ?"
        );
        Ok(sqlx::query(&self.sql(&sql))
            .bind(tenant)
            .bind(before.unwrap_or(i64::MAX))
            .bind(limit)
            .fetch_all(&self.pool)
            .await?)
    }
}

/// SQLite through the generic driver: the file is created when missing (`mode=rwc`), and
/// each connection is set up for many processes on one file: WAL (readers do not block
/// the writer), a 10 s busy timeout (a writer waits its turn rather than failing),
/// synchronous NORMAL (safe with WAL), and foreign keys.
async fn open_sqlite(url: &str) -> Result<AnyPool> {
    let url = if url.contains("mode=") {
        url.to_string()
    } else if url.contains('?') {
        format!("{url}&mode=rwc")
    } else {
        format!("{url}?mode=rwc")
    };
    Ok(AnyPoolOptions::new()
        .max_connections(8)
        .after_connect(|conn, _| {
            Box::pin(async move {
                conn.execute(
                    "PRAGMA journal_mode = WAL; PRAGMA busy_timeout = 10000; \
                     PRAGMA synchronous = NORMAL; PRAGMA foreign_keys = ON;",
                )
                .await?;
                Ok(())
            })
        })
        .connect(&url)
        .await?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use engine::spec::JobSpec;
    use engine::train::{Checkpoint, Metrics, MetricsRow, Trainer};
    use sqlx::Row;

    fn metrics(iteration: u64) -> Metrics {
        Metrics {
            iteration,
            env_steps: 10 * iteration,
            episode_return: f64::NAN,
            goal_achievement: 0.5,
            episodes: 0,
            g: 0.1,
            values: vec![],
            task_metrics: vec![],
            steps_per_second: 1.0,
            collection_seconds: 1.0,
            update_seconds: 1.0,
        }
    }

    /// A store's schema: `table.column` and `table:index` names, sorted, for the indexes
    /// a migration creates (not the ones the database makes for a key or a UNIQUE).
    async fn schema(store: &Store) -> (Vec<String>, Vec<String>) {
        let strings = |sql: &'static str| async move {
            let rows = sqlx::query(sql).fetch_all(&store.pool).await.unwrap();
            let mut v: Vec<String> = rows.iter().map(|r| r.get::<String, _>(0)).collect();
            v.sort();
            v
        };
        match store.backend {
            Backend::Sqlite => (
                strings(
                    "SELECT m.name || '.' || p.name FROM sqlite_master m, pragma_table_info(m.name) p \
                     WHERE m.type = 'table' AND m.name NOT LIKE 'sqlite_%' AND m.name NOT LIKE '_sqlx%'",
                )
                .await,
                strings(
                    "SELECT tbl_name || ':' || name FROM sqlite_master \
                     WHERE type = 'index' AND sql IS NOT NULL",
                )
                .await,
            ),
            Backend::Postgres => (
                strings(
                    "SELECT table_name || '.' || column_name FROM information_schema.columns \
                     WHERE table_schema = current_schema() AND table_name NOT LIKE '_sqlx%'",
                )
                .await,
                strings(
                    "SELECT tablename || ':' || indexname FROM pg_indexes \
                     WHERE schemaname = current_schema() AND tablename NOT LIKE '_sqlx%' \
                     AND indexname NOT IN (SELECT conname FROM pg_constraint)",
                )
                .await,
            ),
        }
    }

    #[tokio::test]
    #[ignore = "needs PostgreSQL: scripts/test runs it with GAGE_TEST_DATABASE set"]
    async fn the_sqlite_and_postgres_migrations_make_the_same_tables_columns_and_indexes() {
        assert!(
            crate::scratch::on_postgres(),
            "GAGE_TEST_DATABASE must name a PostgreSQL server"
        );
        let dir = tempfile::tempdir().unwrap();
        let sqlite = Store::open(&format!("sqlite://{}", dir.path().join("s.db").display()))
            .await
            .unwrap();
        let postgres = temp_store(dir.path()).await;
        let (sqlite_columns, sqlite_indexes) = schema(&sqlite).await;
        let (pg_columns, pg_indexes) = schema(&postgres).await;
        assert!(sqlite_columns.len() > 50, "{sqlite_columns:?}");
        assert_eq!(sqlite_columns, pg_columns, "columns");
        assert!(!sqlite_indexes.is_empty());
        assert_eq!(sqlite_indexes, pg_indexes, "indexes");
    }

    pub(super) async fn temp_store(dir: &std::path::Path) -> Store {
        let url = crate::scratch::database(dir).await.unwrap();
        Store::open(&url).await.unwrap()
    }

    /// Queues a job of `spec` for `tenant` under each id, in order.
    pub(super) async fn queue(store: &Store, tenant: &str, ids: &[&str], spec: &JobSpec) {
        for id in ids {
            store
                .create_job(tenant, id, spec, DEFAULT_MAX_ATTEMPTS)
                .await
                .unwrap();
        }
    }

    #[tokio::test]
    async fn a_concurrent_duplicate_is_in_flight_until_completed() {
        let dir = tempfile::tempdir().unwrap();
        let store = temp_store(dir.path()).await;
        let reserve = |t: &'static str, h: &'static str| store.reserve_idempotency(t, "k", h);
        assert_eq!(reserve("t", "h1").await.unwrap(), Reservation::New);
        assert_eq!(reserve("t", "h1").await.unwrap(), Reservation::InFlight);
        assert_eq!(reserve("t", "h2").await.unwrap(), Reservation::OtherRequest);
        // Another tenant's key of the same name is its own.
        assert_eq!(reserve("u", "h2").await.unwrap(), Reservation::New);
        let spec = JobSpec::from_json(r#"{"task": "pendulum", "total_steps": 10}"#).unwrap();
        store
            .create_job("t", "j1", &spec, DEFAULT_MAX_ATTEMPTS)
            .await
            .unwrap();
        store.complete_idempotency("t", "k", "j1").await.unwrap();
        assert_eq!(
            store.reserve_idempotency("t", "k", "h1").await.unwrap(),
            Reservation::Done("j1".into())
        );
    }

    /// Tenant a queues five jobs, then tenant b two: with one worker, b's first job is
    /// claimed second, not sixth, and the tenants take turns.
    #[tokio::test]
    async fn claims_take_turns_between_tenants() {
        let dir = tempfile::tempdir().unwrap();
        let store = temp_store(dir.path()).await;
        let spec = JobSpec::from_json(r#"{"task": "pendulum", "total_steps": 10}"#).unwrap();
        queue(&store, "a", &["a0", "a1", "a2", "a3", "a4"], &spec).await;
        queue(&store, "b", &["b0", "b1"], &spec).await;
        let mut order = Vec::new();
        for _ in 0..4 {
            let c = store
                .claim("w", 60_000)
                .await
                .unwrap()
                .expect("a queued job");
            // The job ends before the next claim, as with one worker.
            let done = store.finish(&c.id, c.attempt, Status::Succeeded, None);
            assert!(done.await.unwrap());
            order.push(c.id);
        }
        assert_eq!(order, ["a0", "b0", "a1", "b1"]);
    }

    /// Within a tenant, each sweep is a stream and its lone jobs another: with one worker
    /// the streams take turns (a big sweep does not hold back the tenant's lone jobs or
    /// its next sweep), and the tenants take turns first.
    #[tokio::test]
    async fn claims_take_turns_between_sweeps_and_lone_jobs() {
        let dir = tempfile::tempdir().unwrap();
        let store = temp_store(dir.path()).await;
        let spec = JobSpec::from_json(r#"{"task": "pendulum", "total_steps": 10}"#).unwrap();
        let children = |sweep: &str, n: usize| -> Vec<NewChild> {
            (0..n)
                .map(|i| NewChild {
                    id: format!("{sweep}.{i}"),
                    configuration: i,
                    spec: spec.clone(),
                    max_attempts: DEFAULT_MAX_ATTEMPTS,
                })
                .collect()
        };
        store
            .create_sweep("a", "big", "big", "{}", &children("big", 5), None)
            .await
            .unwrap();
        queue(&store, "a", &["lone0", "lone1"], &spec).await;
        store
            .create_sweep("a", "small", "small", "{}", &children("small", 2), None)
            .await
            .unwrap();
        store
            .create_job("b", "b0", &spec, DEFAULT_MAX_ATTEMPTS)
            .await
            .unwrap();
        let mut order = Vec::new();
        while let Some(c) = store.claim("w", 60_000).await.unwrap() {
            let done = store.finish(&c.id, c.attempt, Status::Succeeded, None);
            assert!(done.await.unwrap());
            order.push(c.id);
        }
        assert_eq!(
            order,
            [
                "big.0", "b0", "lone0", "small.0", "big.1", "lone1", "small.1", "big.2", "big.3",
                "big.4"
            ]
        );
        let children = store.sweep_children("big").await.unwrap();
        assert_eq!(ChildCounts::of(&children).status(), Status::Succeeded);
    }

    /// Sixteen workers, each on its own connection pool as on sixteen machines, claim at
    /// once until the queue is empty: every job is claimed exactly once.
    #[tokio::test(flavor = "multi_thread", worker_threads = 4)]
    async fn concurrent_claimers_take_every_job_exactly_once() {
        let dir = tempfile::tempdir().unwrap();
        let url = crate::scratch::database(dir.path()).await.unwrap();
        let store = Store::open(&url).await.unwrap();
        let spec = JobSpec::from_json(r#"{"task": "pendulum", "total_steps": 10}"#).unwrap();
        let jobs = 64;
        for i in 0..jobs {
            let id = format!("j{i}");
            let tenant = ["a", "b", "c"][i % 3];
            store
                .create_job(tenant, &id, &spec, DEFAULT_MAX_ATTEMPTS)
                .await
                .unwrap();
        }
        let mut workers = Vec::new();
        for w in 0..16 {
            let store = Store::open(&url).await.unwrap();
            workers.push(tokio::spawn(async move {
                let mut mine = Vec::new();
                while let Some(c) = store.claim(&format!("w{w}"), 60_000).await.unwrap() {
                    mine.push(c.id);
                }
                mine
            }));
        }
        let mut claimed = Vec::new();
        for w in workers {
            claimed.extend(w.await.unwrap());
        }
        claimed.sort();
        let mut expected: Vec<String> = (0..jobs).map(|i| format!("j{i}")).collect();
        expected.sort();
        assert_eq!(claimed, expected, "each job once");
        let running: i64 = sqlx::query("SELECT COUNT(*) AS n FROM jobs WHERE status = 'running'")
            .fetch_one(&store.pool)
            .await
            .unwrap()
            .try_get("n")
            .unwrap();
        assert_eq!(running, jobs as i64);
    }

    /// On PostgreSQL a queued job wakes a waiter on the queue, and a job's change a waiter
    /// on that job, long before their (10 minute) fallback poll; a waiter on another job
    /// sleeps on. On SQLite nothing notifies, and the subscriptions say so.
    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn notifications_wake_waiters_on_postgres() {
        use std::time::Duration;
        let dir = tempfile::tempdir().unwrap();
        let store = temp_store(dir.path()).await;
        let mut queue = store.subscribe_queue();
        let mut job = store.subscribe_job("j");
        let mut other = store.subscribe_job("k");
        let spec = JobSpec::from_json(r#"{"task": "pendulum", "total_steps": 10}"#).unwrap();
        match store.backend() {
            Backend::Sqlite => assert!(!queue.notified() && !job.notified()),
            Backend::Postgres => {
                assert!(queue.notified() && job.notified());
                let long = Duration::from_secs(600);
                store
                    .create_job("t", "j", &spec, DEFAULT_MAX_ATTEMPTS)
                    .await
                    .unwrap();
                let woke = tokio::time::timeout(Duration::from_secs(30), queue.wait(long));
                assert!(woke.await.is_ok(), "the queue's waiter woke");
                let woke = tokio::time::timeout(Duration::from_secs(30), job.wait(long));
                assert!(woke.await.is_ok(), "the job's waiter woke");
                let slept = tokio::time::timeout(Duration::from_secs(1), other.wait(long));
                assert!(slept.await.is_err(), "another job's waiter slept on");
            }
        }
    }

    /// A pooled SQLite connection is set up for many processes on one file (`after_connect`
    /// runs the same PRAGMAs on each); a PostgreSQL server is one with `SKIP LOCKED`,
    /// `ON CONFLICT` and `EXECUTE FUNCTION` in triggers (11 or later).
    #[tokio::test]
    async fn connections_are_set_up_for_their_backend() {
        let dir = tempfile::tempdir().unwrap();
        let store = temp_store(dir.path()).await;
        let one = |sql: &'static str| {
            let pool = store.pool.clone();
            async move {
                let row = sqlx::query(sql).fetch_one(&pool).await.unwrap();
                match row.try_get::<i64, _>(0) {
                    Ok(n) => n.to_string(),
                    Err(_) => row.try_get::<String, _>(0).unwrap(),
                }
            }
        };
        match store.backend() {
            Backend::Sqlite => {
                assert_eq!(one("PRAGMA journal_mode").await, "wal");
                assert_eq!(one("PRAGMA busy_timeout").await, "10000");
                assert_eq!(one("PRAGMA synchronous").await, "1", "NORMAL");
                assert_eq!(one("PRAGMA foreign_keys").await, "1");
            }
            Backend::Postgres => {
                let version: i64 = one("SHOW server_version_num").await.parse().unwrap();
                assert!(version >= 110000, "{version}");
            }
        }
    }

    pub(super) fn tiny_checkpoint() -> (JobSpec, Checkpoint) {
        let spec = JobSpec::from_json(
            r#"{"task": "pendulum", "total_steps": 10, "num_envs": 2,
                "ppo": {"actor_hidden": [4], "critic_hidden": [4]}}"#,
        )
        .unwrap();
        let ck = Trainer::new(&spec).unwrap().checkpoint().unwrap();
        (spec, ck)
    }

    /// An error code is stored and shown under one name, and read back as itself.
    #[test]
    fn error_codes_keep_their_names() {
        for code in ErrorCode::JOBS.iter().chain(&ErrorCode::EVALUATIONS) {
            assert_eq!(serde_json::to_value(code).unwrap(), code.as_str());
            assert_eq!(ErrorCode::from_stored(code.as_str()).unwrap(), *code);
        }
        assert!(ErrorCode::from_stored("no_such_code").is_err());
    }

    /// SQLite's lock held past a writer's busy timeout is transient (the call may pass if
    /// made again); a constraint the statement breaks is not.
    #[tokio::test]
    async fn a_busy_database_is_transient_and_a_broken_constraint_is_not() {
        let dir = tempfile::tempdir().unwrap();
        let url = format!("sqlite://{}", dir.path().join("gage.db").display());
        let store = Store::open(&url).await.unwrap();
        let mut holder = store.pool.acquire().await.unwrap();
        holder.execute("BEGIN IMMEDIATE").await.unwrap();
        let mut writer = store.pool.acquire().await.unwrap();
        writer.execute("PRAGMA busy_timeout = 0").await.unwrap();
        let insert = "INSERT INTO api_keys (hash, tenant, created_at) VALUES ('h', 't', 0)";
        let busy = StoreError::from(writer.execute(insert).await.unwrap_err());
        assert!(busy.is_transient(), "{busy}");
        holder.execute("COMMIT").await.unwrap();
        writer.execute(insert).await.unwrap();
        let duplicate = StoreError::from(writer.execute(insert).await.unwrap_err());
        assert!(!duplicate.is_transient(), "{duplicate}");
        assert!(!StoreError::BadModel("x".into()).is_transient());
    }

    #[tokio::test]
    async fn a_checkpoint_comes_back_typed_and_a_corrupt_one_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let store = temp_store(dir.path()).await;
        let (spec, ck) = tiny_checkpoint();
        store
            .create_job("t", "j", &spec, DEFAULT_MAX_ATTEMPTS)
            .await
            .unwrap();
        let claim = store.claim("w", 60_000).await.unwrap().unwrap();
        assert!(store
            .save_checkpoint("j", claim.attempt, &ck)
            .await
            .unwrap());
        assert_eq!(store.checkpoint("t", "j").await.unwrap(), Some(ck));
        assert_eq!(
            store.checkpoint("u", "j").await.unwrap(),
            None,
            "another tenant's"
        );
        sqlx::query("UPDATE checkpoints SET state = '{' WHERE job_id = 'j'")
            .execute(&store.pool)
            .await
            .unwrap();
        assert!(matches!(
            store.resume_point("j", claim.attempt).await,
            Err(StoreError::BadCheckpoint(_))
        ));
    }

    /// Every attempt dies with its lease expired (`claim` with a lease already over).
    #[tokio::test]
    async fn only_attempts_in_a_row_without_a_checkpoint_use_up_max_attempts() {
        let dir = tempfile::tempdir().unwrap();
        let store = temp_store(dir.path()).await;
        let (spec, ck) = tiny_checkpoint();
        store.create_job("t", "j", &spec, 3).await.unwrap();
        // Preempted ten times, each attempt after storing a checkpoint: still queued.
        for attempt in 1..=10 {
            let claim = store.claim("w", -1).await.unwrap().unwrap();
            assert_eq!(claim.attempt, attempt);
            assert!(store.save_checkpoint("j", attempt, &ck).await.unwrap());
            assert_eq!(store.reap(0).await.unwrap(), 1);
            let job = store.get_job("t", "j").await.unwrap().unwrap();
            assert_eq!((job.status, job.stalled_attempts), (Status::Queued, 1));
        }
        // Then a crash loop: three attempts in a row die before their first checkpoint.
        for stalled in 2..=3 {
            store.claim("w", -1).await.unwrap().unwrap();
            store.reap(0).await.unwrap();
            let job = store.get_job("t", "j").await.unwrap().unwrap();
            assert_eq!(job.stalled_attempts, stalled);
        }
        let job = store.get_job("t", "j").await.unwrap().unwrap();
        assert_eq!(job.status, Status::Failed);
        let error = job.error.unwrap();
        assert_eq!(error.code, ErrorCode::LeaseExpired);
        assert!(
            error
                .message
                .starts_with("3 attempts in a row ended without storing a checkpoint"),
            "{}",
            error.message
        );
    }

    #[tokio::test]
    async fn stale_attempts_write_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let store = temp_store(dir.path()).await;
        let (spec, ck) = tiny_checkpoint();
        store
            .create_job("t", "j", &spec, DEFAULT_MAX_ATTEMPTS)
            .await
            .unwrap();
        let first = store.claim("w1", -1).await.unwrap().unwrap(); // lease already expired
        assert_eq!(store.reap(0).await.unwrap(), 1);
        let second = store.claim("w2", 60_000).await.unwrap().unwrap();
        assert_eq!((first.attempt, second.attempt), (1, 2));
        let p = JobProgress::default();
        assert_eq!(
            store.heartbeat("j", 1, 1000, Some(&p)).await.unwrap(),
            Beat::Lost
        );
        assert!(!store.write_metrics("j", 1, &[metrics(1)]).await.unwrap());
        assert!(store.write_metrics("j", 2, &[metrics(1)]).await.unwrap());
        let rows = store.metrics("j", -1, 10).await.unwrap();
        assert_eq!(rows, vec![MetricsRow::from(&metrics(1))]);
        assert_eq!(
            rows[0].get("episode_return"),
            None,
            "NaN is stored as missing"
        );
        assert!(!store.save_checkpoint("j", 1, &ck).await.unwrap());
        assert!(!store.finish("j", 1, Status::Succeeded, None).await.unwrap());
        assert_eq!(
            store.heartbeat("j", 2, 1000, Some(&p)).await.unwrap(),
            Beat::Continue
        );
        assert!(store.finish("j", 2, Status::Succeeded, None).await.unwrap());
    }

    /// A worker that dies mid-evaluation loses its claim when the lease runs out; after
    /// `MAX_EVALUATION_ATTEMPTS` lost claims the evaluation fails, and a stale attempt
    /// writes nothing.
    #[tokio::test]
    async fn an_evaluation_whose_worker_keeps_dying_fails_and_stale_attempts_write_nothing() {
        use engine::evaluation::{Sampling, SamplingMode};
        let dir = tempfile::tempdir().unwrap();
        let store = temp_store(dir.path()).await;
        let request = EvaluationRequest {
            task: "pendulum".into(),
            episodes: 1,
            record: 0,
            sampling: Sampling {
                mode: SamplingMode::Deterministic,
                seed: 0,
                goal_achievement: None,
            },
            task_params: Default::default(),
            job_id: None,
            source: ModuleSource::Upload,
            wall_seconds: 0,
            model_id: None,
        };
        let spec = JobSpec::defaults_for("pendulum").unwrap();
        let made = store
            .create_evaluation("t", "e", &request, &spec, b"module")
            .await
            .unwrap();
        assert_eq!((made.status, made.attempt), (Status::Queued, 0));
        assert!(store.evaluation("other", "e").await.unwrap().is_none());
        for attempt in 1..=MAX_EVALUATION_ATTEMPTS {
            // A lease of -1 ms has run out as soon as it is taken.
            let claim = store.claim_evaluation("w", -1).await.unwrap().unwrap();
            assert_eq!((claim.id.as_str(), claim.attempt), ("e", attempt));
            assert_eq!(claim.wasm, b"module");
            assert_eq!(claim.request, request);
        }
        assert!(store.claim_evaluation("w", -1).await.unwrap().is_none());
        let e = store.evaluation("t", "e").await.unwrap().unwrap();
        assert_eq!(e.status, Status::Failed);
        assert_eq!(e.error.unwrap().code, ErrorCode::WorkerLost);
        let late = Err(JobError::new(ErrorCode::Sandbox, "late"));
        assert!(!store.finish_evaluation("e", 3, late).await.unwrap());

        store
            .create_evaluation("t", "f", &request, &spec, b"module")
            .await
            .unwrap();
        let first = store.claim_evaluation("w1", -1).await.unwrap().unwrap();
        let second = store.claim_evaluation("w2", 60_000).await.unwrap().unwrap();
        assert_eq!((first.attempt, second.attempt), (1, 2));
        let result = EvaluationResult {
            mean_return: 1.0,
            mean_goal_achievement: 0.5,
            episodes: vec![],
        };
        assert!(!store
            .finish_evaluation("f", 1, Ok((result.clone(), None)))
            .await
            .unwrap());
        assert!(store
            .finish_evaluation("f", 2, Ok((result.clone(), None)))
            .await
            .unwrap());
        let f = store.evaluation("t", "f").await.unwrap().unwrap();
        assert_eq!(
            (f.status, f.result, f.recorded),
            (Status::Succeeded, Some(result), false)
        );
        assert!(store.recording("t", "f").await.unwrap().is_none());
    }
}
