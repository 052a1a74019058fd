//! The `gage` command: train locally, list tasks, benchmark.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use clap::{Parser, Subcommand};
use engine::model::ModelLimits;
use gage::{bench, local, model, policy, report, service, store_bench, sweep};
use jobs::limits::{Limits, RateLimit};
use worker::RunnerConfig;

#[derive(Parser)]
#[command(
    name = "gage",
    version,
    about = "Reinforcement learning with GAGE on rapier3d tasks"
)]
struct Cli {
    /// Threads that step the parallel environments and run the networks' batches
    /// (default: all cores).
    #[arg(long, global = true)]
    threads: Option<usize>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Train one job spec locally, writing metrics.csv, summary.json and a checkpoint.
    Train(local::TrainArgs),
    /// List the tasks with their sizes and reward terms.
    Tasks {
        /// Print the catalog as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Run the HTTP API with embedded workers.
    Serve {
        #[arg(long, default_value = "127.0.0.1:8080")]
        listen: SocketAddr,
        /// The store: `sqlite://FILE` (one machine) or `postgres://USER@HOST/DB` (many).
        #[arg(long, default_value = "sqlite://gage.db")]
        database: String,
        /// Embedded worker tasks (0: the API alone).
        #[arg(long, default_value_t = 1)]
        workers: usize,
        /// Serve HTTPS (HTTP/2 and 1.1) with this certificate chain (PEM); with --tls-key.
        #[arg(long, requires = "tls_key")]
        tls_cert: Option<PathBuf>,
        /// The certificate's private key (PEM: PKCS#8, PKCS#1 or SEC1).
        #[arg(long, requires = "tls_cert")]
        tls_key: Option<PathBuf>,
        #[command(flatten)]
        limits: LimitsArgs,
        #[command(flatten)]
        runner: RunnerArgs,
    },
    /// Run a worker process against a shared database.
    Worker {
        /// The store: `sqlite://FILE` (one machine) or `postgres://USER@HOST/DB` (many).
        #[arg(long, default_value = "sqlite://gage.db")]
        database: String,
        /// Jobs this process trains at once.
        #[arg(long, default_value_t = 1)]
        concurrency: usize,
        #[command(flatten)]
        runner: RunnerArgs,
    },
    /// Check and describe a robot model (MJCF).
    Model {
        #[command(subcommand)]
        command: model::ModelCommand,
    },
    /// Run or export trained policies as WebAssembly modules.
    Policy {
        #[command(subcommand)]
        command: policy::PolicyCommand,
    },
    /// Manage API keys.
    Keys {
        #[command(subcommand)]
        command: KeysCommand,
    },
    /// Set and list the quotas of the deployment and its tenants.
    Tenants {
        #[command(subcommand)]
        command: gage::tenants::TenantsCommand,
    },
    /// Write a consistent copy of a live SQLite store to FILE (workers may go on
    /// training meanwhile); `sqlite://FILE` opens the copy. PostgreSQL: use pg_dump.
    Backup {
        /// The store to copy: `sqlite://FILE`.
        #[arg(long, default_value = "sqlite://gage.db")]
        database: String,
        /// Where to write the copy; must not exist.
        file: PathBuf,
    },
    /// Summarize a set of runs: a table and learning-curve plots (experiments/).
    Report(report::ReportArgs),
    /// Run a sweep (a base spec, a grid of values, seeds) locally: children, statistics,
    /// curves.
    Sweep(sweep::SweepArgs),
    /// Adjust finished sweeps' pre-registered hypotheses as one family (Holm), from the
    /// hypotheses.csv files they wrote.
    Holm(sweep::HolmArgs),
    /// Measure simulation, network and training throughput.
    Bench {
        /// Seconds to spend on each measurement.
        #[arg(long, default_value_t = 2.0)]
        seconds: f64,
        /// Run one group: simulation, ppo, sac, step, policy or models (rapier against
        /// MuJoCo on the same MJCF files).
        #[arg(long)]
        only: Option<String>,
        /// Also print each figure as a JSON object on a line of its own (`name`, `value`,
        /// `unit`, and `reference` and `ratio` where the figure has a reference).
        #[arg(long)]
        json: bool,
    },
    /// Measure how fast workers claim jobs from a store, failing on a double claim.
    BenchStore {
        /// The store: `sqlite://FILE` or `postgres://USER@HOST/DB`.
        #[arg(long)]
        database: String,
        /// Claimers, each with its own connection pool, as on as many machines.
        #[arg(long, default_value_t = 16)]
        workers: usize,
        /// Jobs queued, then claimed until none is left.
        #[arg(long, default_value_t = 2000)]
        jobs: usize,
    },
}

#[derive(Subcommand)]
enum KeysCommand {
    /// Create a key for a tenant and print it once; only its hash is stored.
    Create {
        #[arg(long)]
        tenant: String,
        /// Refuse the key this many days from now on (fractions allowed); never by default.
        #[arg(long)]
        expires_in_days: Option<f64>,
        /// The store: `sqlite://FILE` (one machine) or `postgres://USER@HOST/DB` (many).
        #[arg(long, default_value = "sqlite://gage.db")]
        database: String,
    },
    /// Replace a key by a new one for the same tenant (printed once), with the same
    /// expiry; the old key is revoked at once, or expires after --grace-seconds.
    Rotate {
        /// The old key's id (from `gage keys list`).
        id: String,
        /// Seconds the old key keeps working, for clients to move to the new one.
        #[arg(long, default_value_t = 0)]
        grace_seconds: u64,
        /// The store: `sqlite://FILE` or `postgres://USER@HOST/DB`.
        #[arg(long, default_value = "sqlite://gage.db")]
        database: String,
    },
    /// List the keys by id (never the key itself), tenant, creation, last use (to the
    /// minute), expiry and revocation.
    List {
        /// The store: `sqlite://FILE` or `postgres://USER@HOST/DB`.
        #[arg(long, default_value = "sqlite://gage.db")]
        database: String,
    },
    /// Revoke a key by its id (from `gage keys list`): every server of the store refuses
    /// it from its next request on. A revoked key stays listed.
    Revoke {
        /// The key's id: the first 12 hex digits of its hash.
        id: String,
        /// The store: `sqlite://FILE` or `postgres://USER@HOST/DB`.
        #[arg(long, default_value = "sqlite://gage.db")]
        database: String,
    },
}

/// What the server admits (`GET /v1/limits` shows it).
#[derive(clap::Args)]
struct LimitsArgs {
    /// Attempts in a row that may die before storing a checkpoint before a job fails
    /// (a job's spec may set its own `max_attempts`).
    #[arg(long, default_value_t = Limits::default().default_max_attempts,
          value_parser = clap::value_parser!(i64).range(1..=100))]
    max_attempts: i64,
    /// A job's estimated peak memory, in MiB.
    #[arg(long, default_value_t = Limits::default().max_job_memory_bytes >> 20)]
    max_job_memory_mb: u64,
    /// A job's environment steps.
    #[arg(long, default_value_t = Limits::default().max_job_env_steps)]
    max_job_env_steps: u64,
    /// A job's floating-point operations in network updates.
    #[arg(long, default_value_t = Limits::default().max_job_update_flops)]
    max_job_update_flops: f64,
    /// Episodes one evaluation may run.
    #[arg(long, default_value_t = Limits::default().max_evaluation_episodes)]
    max_evaluation_episodes: usize,
    /// Episodes one evaluation may record.
    #[arg(long, default_value_t = Limits::default().max_recorded_episodes)]
    max_recorded_episodes: usize,
    /// Largest policy module an evaluation may upload, in MiB.
    #[arg(long, default_value_t = Limits::default().max_module_bytes >> 20)]
    max_module_mb: usize,
    /// Wall-time limit of one evaluation attempt, in seconds.
    #[arg(long, default_value_t = Limits::default().evaluation_wall_seconds)]
    evaluation_wall_seconds: u64,
    /// Steps one evaluation may record (recorded episodes times their length).
    #[arg(long, default_value_t = Limits::default().max_recorded_steps)]
    max_recorded_steps: usize,
    /// An uploaded model's files together, in MiB.
    #[arg(long, default_value_t = Limits::default().model.max_bytes >> 20)]
    max_model_mb: u64,
    /// An uploaded model's bodies.
    #[arg(long, default_value_t = Limits::default().model.max_bodies)]
    max_model_bodies: u64,
    /// An uploaded model's degrees of freedom.
    #[arg(long, default_value_t = Limits::default().model.max_dof)]
    max_model_dof: u64,
    /// An uploaded model's mesh triangles, over all its meshes.
    #[arg(long, default_value_t = Limits::default().model.max_triangles)]
    max_model_triangles: u64,
    /// Wall time an uploaded model's physics step may take, in microseconds, timed when
    /// it is uploaded (the mean of 20 steps from its initial pose, zero control).
    #[arg(long, default_value_t = Limits::default().model.max_step_micros)]
    max_model_step_micros: u64,
    /// Seconds one request may take, headers and body included (the event stream is
    /// exempt once open): a client trickling its bytes is cut off past it.
    #[arg(long, default_value_t = Limits::default().request_timeout_seconds,
          value_parser = clap::value_parser!(u64).range(1..=3600))]
    request_timeout_seconds: u64,
    /// Requests per second each API key may make (a key-less server's requests share
    /// one allowance); more is a 429 with Retry-After. 0: no limit.
    #[arg(long, default_value_t = 0)]
    rate_limit: u32,
    /// Requests a key may make at once before the rate applies (default: one second's).
    #[arg(long)]
    rate_burst: Option<u32>,
}

impl LimitsArgs {
    fn limits(&self) -> Limits {
        Limits {
            max_job_memory_bytes: self.max_job_memory_mb << 20,
            max_job_env_steps: self.max_job_env_steps,
            max_job_update_flops: self.max_job_update_flops,
            default_max_attempts: self.max_attempts,
            max_evaluation_episodes: self.max_evaluation_episodes,
            max_recorded_episodes: self.max_recorded_episodes,
            max_module_bytes: self.max_module_mb << 20,
            evaluation_wall_seconds: self.evaluation_wall_seconds,
            max_recorded_steps: self.max_recorded_steps,
            model: ModelLimits {
                max_bytes: self.max_model_mb << 20,
                max_bodies: self.max_model_bodies,
                max_dof: self.max_model_dof,
                max_triangles: self.max_model_triangles,
                max_step_micros: self.max_model_step_micros,
            },
            request_timeout_seconds: self.request_timeout_seconds,
            rate_limit: (self.rate_limit > 0).then(|| RateLimit {
                requests_per_second: self.rate_limit,
                burst: self.rate_burst.unwrap_or(self.rate_limit).max(1),
            }),
        }
    }
}

#[derive(clap::Args)]
struct RunnerArgs {
    /// Seconds a job's lease lasts without a heartbeat.
    #[arg(long, default_value_t = 15.0)]
    lease_seconds: f64,
    /// Iterations between checkpoints written to the database.
    #[arg(long, default_value_t = 5)]
    checkpoint_every: u64,
    /// Memory one job may use on this worker, in MiB: a job estimated above it fails
    /// with `resource_limit` instead of running the machine out of memory.
    #[arg(long, default_value_t = Limits::default().max_job_memory_bytes >> 20)]
    memory_budget_mb: u64,
}

impl RunnerArgs {
    fn config(&self) -> RunnerConfig {
        RunnerConfig {
            lease: Duration::from_secs_f64(self.lease_seconds.max(0.1)),
            checkpoint_every: self.checkpoint_every,
            memory_budget_bytes: self.memory_budget_mb << 20,
            ..RunnerConfig::default()
        }
    }
}

fn block_on(f: impl std::future::Future<Output = anyhow::Result<()>>) -> anyhow::Result<()> {
    tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?
        .block_on(f)
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                // PostgreSQL's notices (such as "relation already exists, skipping" from
                // each process's migration check) are not news.
                .unwrap_or_else(|_| {
                    tracing_subscriber::EnvFilter::new("info,sqlx::postgres::notice=warn")
                }),
        )
        .with_writer(std::io::stderr)
        .init();
    let threads = cli
        .threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    if let Err(e) = rayon::ThreadPoolBuilder::new()
        .num_threads(threads.max(1))
        .build_global()
    {
        eprintln!("error: cannot start {threads} threads: {e}");
        return ExitCode::from(2);
    }
    let result = match cli.command {
        Command::Train(args) => local::train(args),
        Command::Model { command } => model::run(command),
        Command::Tasks { json } => local::list_tasks(json),
        Command::Report(args) => report::report(args),
        Command::Sweep(args) => sweep::sweep(args),
        Command::Holm(args) => sweep::holm(args),
        Command::Serve {
            listen,
            database,
            workers,
            tls_cert,
            tls_key,
            limits,
            runner,
        } => block_on(service::serve(service::ServeArgs {
            listen,
            database,
            workers,
            tls: tls_cert.zip(tls_key),
            limits: limits.limits(),
            runner: runner.config(),
        })),
        Command::Worker {
            database,
            concurrency,
            runner,
        } => block_on(service::worker(&database, concurrency, runner.config())),
        Command::Keys { command } => match command {
            KeysCommand::Create {
                tenant,
                expires_in_days,
                database,
            } => block_on(service::create_key(&database, &tenant, expires_in_days)),
            KeysCommand::Rotate {
                id,
                grace_seconds,
                database,
            } => block_on(service::rotate_key(&database, &id, grace_seconds)),
            KeysCommand::List { database } => block_on(service::list_keys(&database)),
            KeysCommand::Revoke { id, database } => block_on(service::revoke_key(&database, &id)),
        },
        Command::Tenants { command } => block_on(gage::tenants::run(command)),
        Command::Backup { database, file } => block_on(service::backup(&database, &file)),
        Command::Policy { command } => policy::run(command),
        Command::Bench {
            seconds,
            only,
            json,
        } => bench::run(seconds, only.as_deref(), json),
        Command::BenchStore {
            database,
            workers,
            jobs,
        } => block_on(store_bench::run(&database, workers, jobs)),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}

// Training allocates per-update buffers (minibatches, SAC's batch tensors); glibc's
// malloc hands large freed blocks back to the kernel and faults them in again.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;
