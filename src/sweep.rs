//! `gage sweep`: a sweep file run on this machine, its children as `gage train` runs.
//!
//! Layout of a sweep directory: `sweep.json` (the file as given), one run directory per
//! child at `runs/<task>/c<configuration>/seed<seed>/` (the layout `gage report` reads,
//! each a `gage train` directory with `job.json`, the child's spec), `summary.csv` and
//! `summary.md` (per configuration: final values over seeds with intervals, the success
//! fraction, the test against configuration 0; for training's last tenth and for the
//! policy module run deterministically), and `report/` (`gage report` on `runs/`:
//! one SVG per task, mean with a one-sd band per configuration).
//!
//! Resumable: a child with a `summary.json` is done and skipped, one with a checkpoint
//! continues from it, any other starts afresh.

use std::fmt::Write as _;
use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Child as Process, Command};
use std::time::Duration;

use anyhow::{bail, Context, Result};
use engine::sweep::stats::{bootstrap_interval, final_value, mann_whitney, mean, sd};
use engine::sweep::{Child, Expansion, SweepSpec};

use crate::policy::{evaluate, Sampling};
use crate::report::{self, ReportArgs};

#[derive(clap::Args)]
pub struct SweepArgs {
    /// The sweep file (JSON): name, base, grid, seeds, success.
    pub sweep: PathBuf,
    /// The sweep directory.
    #[arg(long)]
    pub out: PathBuf,
    /// Children trained at the same time; the cores are shared out among them.
    #[arg(long, default_value_t = 2)]
    pub parallel: usize,
}

/// The metrics a summary reports per configuration from each child's metrics.csv (final
/// values of training, exploration noise included)...
const METRICS: [&str; 2] = ["episode_return", "goal_achievement"];
/// ... and from its `policy.wasm` run deterministically in the sandbox on the same
/// `EVAL_EPISODES` fresh episodes for every child (seeded by `EVAL_SEED`).
const POLICY_METRICS: [&str; 2] = ["policy_return", "policy_goal_achievement"];
const EVAL_EPISODES: usize = 10;
const EVAL_SEED: u64 = 0;

pub fn sweep(args: SweepArgs) -> Result<()> {
    let text = fs::read_to_string(&args.sweep)
        .with_context(|| format!("reading {}", args.sweep.display()))?;
    let spec = SweepSpec::from_json(&text)?;
    let expansion = spec.expand()?;
    fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    fs::write(args.out.join("sweep.json"), &text)?;
    run_children(&args, &expansion)?;
    write_summary(&args.out, &spec, &expansion)?;
    report::report(ReportArgs {
        runs: args.out.join("runs"),
        out: args.out.join("report"),
        vanilla: "c0".into(),
    })?;
    println!("wrote {}", args.out.display());
    Ok(())
}

fn child_dir(out: &Path, c: &Child) -> PathBuf {
    out.join("runs")
        .join(&c.spec.task)
        .join(format!("c{}", c.configuration))
        .join(format!("seed{}", c.seed))
}

/// Trains every child not done yet, `parallel` at a time, each a `gage train` process
/// with its share of the cores. A failed child is reported and the others go on.
fn run_children(args: &SweepArgs, e: &Expansion) -> Result<()> {
    let parallel = args.parallel.max(1);
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let threads = (cores / parallel).max(1).to_string();
    let exe = std::env::current_exe().context("finding the gage binary")?;
    let mut todo: Vec<&Child> = e
        .children
        .iter()
        .filter(|c| !child_dir(&args.out, c).join("summary.json").exists())
        .collect();
    todo.reverse();
    println!(
        "{}: {} children, {} to train, {parallel} at a time",
        args.sweep.display(),
        e.children.len(),
        todo.len()
    );
    let mut running: Vec<(PathBuf, Process)> = Vec::new();
    let mut failed: Vec<String> = Vec::new();
    while !todo.is_empty() || !running.is_empty() {
        while running.len() < parallel {
            let Some(c) = todo.pop() else { break };
            let dir = child_dir(&args.out, c);
            fs::create_dir_all(&dir)?;
            let mut cmd = Command::new(&exe);
            cmd.args(["--threads", &threads, "train", "--quiet"]);
            if dir.join("checkpoint").join("state.json").exists() {
                cmd.arg("--resume").arg(&dir);
            } else {
                let job = dir.join("job.json");
                fs::write(&job, serde_json::to_string_pretty(&c.spec)?)?;
                cmd.arg(&job).arg("--out").arg(&dir);
            }
            let process = cmd
                .spawn()
                .with_context(|| format!("starting {}", exe.display()))?;
            running.push((dir, process));
        }
        let mut still = Vec::with_capacity(running.len());
        for (dir, mut p) in running {
            match p.try_wait()? {
                None => still.push((dir, p)),
                Some(status) if status.success() => println!("  done {}", dir.display()),
                Some(status) => failed.push(format!("{} ({status})", dir.display())),
            }
        }
        running = still;
        std::thread::sleep(Duration::from_millis(200));
    }
    if !failed.is_empty() {
        bail!("{} children failed: {}", failed.len(), failed.join(", "));
    }
    Ok(())
}

/// A child's metrics.csv, read once: its header and its rows (empty cells as NaN).
struct MetricsTable {
    dir: PathBuf,
    header: Vec<String>,
    rows: Vec<Vec<f64>>,
}

impl MetricsTable {
    fn read(dir: &Path) -> Result<Self> {
        let text = fs::read_to_string(dir.join("metrics.csv"))
            .with_context(|| format!("reading {}/metrics.csv", dir.display()))?;
        let mut lines = text.lines();
        let header = lines.next().unwrap_or_default();
        Ok(Self {
            dir: dir.to_path_buf(),
            header: header.split(',').map(str::to_string).collect(),
            rows: lines
                .map(|l| {
                    l.split(',')
                        .map(|v| v.parse().unwrap_or(f64::NAN))
                        .collect()
                })
                .collect(),
        })
    }

    /// One column, a value per row.
    fn column(&self, name: &str) -> Result<Vec<f64>> {
        let idx = self
            .header
            .iter()
            .position(|h| h == name)
            .with_context(|| {
                format!("{}/metrics.csv has no column `{name}`", self.dir.display())
            })?;
        Ok(self
            .rows
            .iter()
            .map(|r| r.get(idx).copied().unwrap_or(f64::NAN))
            .collect())
    }
}

/// `summary.csv` (a row per configuration and metric) and `summary.md` (the same as a
/// table, with the configurations' values spelled out).
fn write_summary(out: &Path, spec: &SweepSpec, e: &Expansion) -> Result<()> {
    let mut csv = String::from(
        "configuration,values,metric,seeds,mean,sd,ci_low,ci_high,success_fraction,u_vs_c0,p_vs_c0\n",
    );
    let mut md = format!(
        "# {}\n\nFinal value of a child: the mean of the last tenth of its logged rows; \
         `policy_*`: its policy module run deterministically in the sandbox on the same \
         {EVAL_EPISODES} episodes (seed {EVAL_SEED}) for every child. \
         Interval: percentile bootstrap 95 % of the mean over seeds (10,000 resamples, fixed \
         seed). Test: two-sided Mann-Whitney U against configuration 0 (exact without ties); \
         with 3 seeds against 3 the smallest possible p is 0.1.\n\n\
         | configuration | metric | seeds | mean | sd | 95 % interval | success | p vs c0 |\n\
         |---|---|---|---|---|---|---|---|\n",
        spec.name
    );
    let names: Vec<&str> = METRICS.iter().chain(&POLICY_METRICS).copied().collect();
    // finals[metric][configuration] = one final value per seed
    let mut finals = vec![vec![Vec::new(); e.configurations.len()]; names.len()];
    let mut success = vec![(0usize, 0usize); e.configurations.len()];
    let deterministic = Sampling {
        stochastic: false,
        seed: EVAL_SEED,
        goal_achievement: None,
    };
    for c in &e.children {
        let dir = child_dir(out, c);
        let metrics = MetricsTable::read(&dir)?;
        for (m, name) in METRICS.iter().enumerate() {
            finals[m][c.configuration].push(final_value(&metrics.column(name)?));
        }
        let (ret, goal) = evaluate(
            &dir.join("policy.wasm"),
            &c.spec.task,
            EVAL_EPISODES,
            &deterministic,
        )?;
        finals[METRICS.len()][c.configuration].push(ret);
        finals[METRICS.len() + 1][c.configuration].push(goal);
        if let Some(rule) = &spec.success {
            let value = final_value(&metrics.column(&rule.metric)?);
            let s = &mut success[c.configuration];
            s.0 += usize::from(value >= rule.at_least);
            s.1 += 1;
        }
    }
    for (m, name) in names.iter().enumerate() {
        for conf in &e.configurations {
            let xs = &finals[m][conf.index];
            let (lo, hi) = bootstrap_interval(xs);
            let (u, p) = mann_whitney(xs, &finals[m][0]);
            let values = conf
                .values
                .iter()
                .map(|(k, v)| format!("{k} = {v}"))
                .collect::<Vec<_>>()
                .join("; ");
            let s = success[conf.index];
            let fraction = if s.1 > 0 {
                s.0 as f64 / s.1 as f64
            } else {
                f64::NAN
            };
            writeln!(
                csv,
                "c{},\"{}\",{name},{},{},{},{lo},{hi},{fraction},{u},{p}",
                conf.index,
                values.replace('"', "\"\""),
                xs.len(),
                mean(xs),
                sd(xs)
            )?;
            writeln!(
                md,
                "| c{} {} | {name} | {} | {:.3} | {:.3} | [{lo:.3}, {hi:.3}] | {} | {} |",
                conf.index,
                if values.is_empty() {
                    "(base)".into()
                } else {
                    format!("({values})")
                },
                xs.len(),
                mean(xs),
                sd(xs),
                if fraction.is_nan() {
                    "-".into()
                } else {
                    format!("{fraction:.2}")
                },
                if conf.index == 0 {
                    "-".into()
                } else {
                    format!("{p:.3}")
                },
            )?;
        }
    }
    fs::write(out.join("summary.csv"), csv)?;
    fs::write(out.join("summary.md"), md)?;
    Ok(())
}
