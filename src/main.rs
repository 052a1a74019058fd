//! The `gage` command: train locally, list tasks, benchmark.

use gage::{bench, local, policy, report, service};

use std::net::SocketAddr;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "gage",
    version,
    about = "Reinforcement learning with GAGE on rapier3d tasks"
)]
struct Cli {
    /// Threads that step the parallel environments (default: all cores).
    #[arg(long, global = true)]
    threads: Option<usize>,
    /// Threads for tensor math. One is fastest for the small networks of RL on a few
    /// cores: candle's per-op thread hand-off costs more than it saves (SAC [64, 64]:
    /// 439 updates/s on one thread, 205 on two). Raise it for large networks and batches.
    #[arg(long, global = true, default_value_t = 1)]
    tensor_threads: usize,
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
        #[arg(long, default_value = "sqlite://gage.db")]
        database: String,
        /// Embedded worker tasks (0: the API alone).
        #[arg(long, default_value_t = 1)]
        workers: usize,
        #[command(flatten)]
        runner: RunnerArgs,
    },
    /// Run a worker process against a shared database.
    Worker {
        #[arg(long, default_value = "sqlite://gage.db")]
        database: String,
        /// Jobs this process trains at once.
        #[arg(long, default_value_t = 1)]
        concurrency: usize,
        #[command(flatten)]
        runner: RunnerArgs,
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
    /// Summarize a set of runs: a table and learning-curve plots (experiments/).
    Report(report::ReportArgs),
    /// Measure simulation, network and training throughput.
    Bench {
        /// Seconds to spend on each measurement.
        #[arg(long, default_value_t = 2.0)]
        seconds: f64,
        /// Run one group: simulation, ppo, sac, step or policy.
        #[arg(long)]
        only: Option<String>,
        /// Also print each figure as a JSON object on a line of its own (`name`, `value`,
        /// `unit`, and `reference` and `ratio` where the figure has a reference).
        #[arg(long)]
        json: bool,
    },
}

#[derive(Subcommand)]
enum KeysCommand {
    /// Create a key for a tenant and print it once; only its hash is stored.
    Create {
        #[arg(long)]
        tenant: String,
        #[arg(long, default_value = "sqlite://gage.db")]
        database: String,
    },
}

#[derive(clap::Args)]
struct RunnerArgs {
    /// Seconds a job's lease lasts without a heartbeat.
    #[arg(long, default_value_t = 15.0)]
    lease_seconds: f64,
    /// Iterations between checkpoints written to the database.
    #[arg(long, default_value_t = 5)]
    checkpoint_every: u64,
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
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    // candle sizes its matmul parallelism and its element-wise pool from these variables
    // at its first op; the environments' rayon pool is sized explicitly below.
    let tensor_threads = cli.tensor_threads.max(1).to_string();
    std::env::set_var("RAYON_NUM_THREADS", &tensor_threads);
    std::env::set_var("CANDLE_NUM_THREADS", &tensor_threads);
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
        Command::Tasks { json } => local::list_tasks(json),
        Command::Report(args) => report::report(args),
        Command::Serve {
            listen,
            database,
            workers,
            runner,
        } => block_on(service::serve(service::ServeArgs {
            listen,
            database,
            workers,
            runner: service::runner_config(runner.lease_seconds, runner.checkpoint_every),
        })),
        Command::Worker {
            database,
            concurrency,
            runner,
        } => block_on(service::worker(
            &database,
            concurrency,
            service::runner_config(runner.lease_seconds, runner.checkpoint_every),
        )),
        Command::Keys {
            command: KeysCommand::Create { tenant, database },
        } => block_on(service::create_key(&database, &tenant)),
        Command::Policy { command } => policy::run(command),
        Command::Bench {
            seconds,
            only,
            json,
        } => bench::run(seconds, only.as_deref(), json),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}

// candle allocates a fresh buffer for every op; glibc's malloc returns large ones to the
// kernel each time, and page faults took ~20 % of a training step in a profile on
// this 2-core machine.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;
