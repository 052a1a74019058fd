//! `gage sweep`: a sweep file run on this machine, its children as `gage train` runs.
//!
//! Layout of a sweep directory: `sweep.json` (the file as given), one run directory per
//! child at `runs/<task>/c<configuration>/seed<seed>/` (the layout `gage report` reads,
//! each a `gage train` directory with `job.json`, the child's spec), `summary.csv` and
//! `summary.md` (per configuration: final values over seeds with intervals, the success
//! fraction, the test against configuration 0; for training's last tenth and for the
//! policy module run deterministically; the file's further `metrics` too),
//! `steps_to.csv` (with `steps_to` rules: per configuration and rule, the median steps
//! to the threshold; the same numbers close `summary.md`), `pairwise.csv` (every pair of
//! configurations tested on every metric, where the summary tests against c0 only), `curves_<metric>.svg` (the
//! service's `curves.svg` of the same sweep, also for each further metric), and `report/` (`gage report` on `runs/`: one SVG per
//! task, return, goal achievement and sigma, mean with a one-sd band per configuration).
//!
//! With `hypotheses` in any file, `hypotheses.csv` and `.md` in the top directory: every
//! file's hypotheses with their p-values adjusted together (Holm).
//!
//! Resumable: a child with a `summary.json` is done and skipped, one with a checkpoint
//! continues from it, any other starts afresh.

use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Child as Process, Command};
use std::time::Duration;

use anyhow::{bail, Context, Result};
use engine::sweep::hypotheses;
use engine::sweep::summary::{self, Outcome};
use engine::sweep::{Child, Expansion, SweepSpec};

use crate::report::{self, ReportArgs};

#[derive(clap::Args)]
pub struct SweepArgs {
    /// Sweep files (JSON: name, base, grid, seeds, success, policy_success, metrics,
    /// steps_to, hypotheses), run one after the other.
    #[arg(required = true)]
    pub sweeps: Vec<PathBuf>,
    /// The sweep directory; with several files, one directory per file under it, named
    /// by the file's stem.
    #[arg(long)]
    pub out: PathBuf,
    /// Children trained at the same time; the cores are shared out among them.
    #[arg(long, default_value_t = 2)]
    pub parallel: usize,
    /// Robot models (MJCF or URDF) that the files' specs name by `model.id`, the sha256
    /// of the model's files (`gage model inspect FILE` prints it): a sweep file then pins
    /// the exact bytes it was run on. Each child gets the one its spec names.
    #[arg(long = "model")]
    pub models: Vec<PathBuf>,
}

pub fn sweep(args: SweepArgs) -> Result<()> {
    // Held for the whole sweep: specs find their model among the loaded ones by id.
    let models = args
        .models
        .iter()
        .map(|file| Ok((crate::model::load(file)?, file.clone())))
        .collect::<Result<Vec<_>>>()?;
    // Every file is checked before the first child trains.
    let mut sweeps = Vec::with_capacity(args.sweeps.len());
    for path in &args.sweeps {
        let text =
            fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let spec = SweepSpec::from_json(&text).with_context(|| format!("in {}", path.display()))?;
        let expansion = spec
            .expand()
            .with_context(|| format!("in {}", path.display()))?;
        for c in &expansion.children {
            if let Some(m) = &c.spec.model {
                if model_file(&models, &m.id).is_none() {
                    bail!(
                        "in {}: the specs name the model `{}`: give its file with --model \
                         (`gage model inspect FILE` prints a file's id)",
                        path.display(),
                        m.id
                    );
                }
            }
        }
        let out = match args.sweeps.len() {
            1 => args.out.clone(),
            _ => args
                .out
                .join(path.file_stem().context("a sweep file's name")?),
        };
        sweeps.push((path, text, spec, expansion, out));
    }
    let mut tested = Vec::new();
    for (path, text, spec, expansion, out) in sweeps {
        fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
        fs::write(out.join("sweep.json"), &text)?;
        run_children(path, &out, args.parallel, &expansion, &models)?;
        let tables = expansion
            .children
            .iter()
            .map(|c| MetricsTable::read(&child_dir(&out, c)))
            .collect::<Result<Vec<_>>>()?;
        tested.extend(write_summary(&out, &spec, &expansion, &tables)?);
        write_curves(&out, &spec, &expansion, &tables)?;
        report::report(ReportArgs {
            runs: out.join("runs"),
            out: out.join("report"),
            vanilla: "c0".into(),
        })?;
        println!("wrote {}", out.display());
    }
    if !tested.is_empty() {
        write_hypotheses(&args.out, &mut tested)?;
    }
    Ok(())
}

/// `hypotheses.csv` and `.md` in `out`: `tested` adjusted together by Holm.
fn write_hypotheses(out: &Path, tested: &mut [hypotheses::Tested]) -> Result<()> {
    hypotheses::holm(tested);
    fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    fs::write(out.join("hypotheses.csv"), hypotheses::to_csv(tested))?;
    fs::write(out.join("hypotheses.md"), hypotheses::to_markdown(tested))?;
    println!("wrote {}", out.join("hypotheses.md").display());
    Ok(())
}

#[derive(clap::Args)]
pub struct HolmArgs {
    /// `hypotheses.csv` files that `gage sweep` wrote (each file's own sweep directory's,
    /// or a campaign's): their unadjusted p-values are read back.
    #[arg(required = true)]
    pub tables: Vec<PathBuf>,
    /// The directory for the family's `hypotheses.csv` and `hypotheses.md`.
    #[arg(long)]
    pub out: PathBuf,
}

/// `gage holm`: finished sweeps' hypotheses adjusted as one family, from the tables they
/// wrote, so that a campaign whose files ran on different machines (their runs not all
/// at hand) is adjusted as `gage sweep` over all its files would have.
pub fn holm(args: HolmArgs) -> Result<()> {
    let mut tested = Vec::new();
    for table in &args.tables {
        let text =
            fs::read_to_string(table).with_context(|| format!("reading {}", table.display()))?;
        tested.extend(
            hypotheses::from_csv(&text).with_context(|| format!("in {}", table.display()))?,
        );
    }
    if tested.is_empty() {
        bail!("the tables hold no hypotheses");
    }
    write_hypotheses(&args.out, &mut tested)
}

/// A model given with --model, held loaded for the sweep, and its file.
type LoadedModel = (std::sync::Arc<engine::model::Model>, PathBuf);

/// The file of the loaded model whose id is `id`.
fn model_file<'a>(models: &'a [LoadedModel], id: &str) -> Option<&'a Path> {
    models
        .iter()
        .find(|(m, _)| m.id() == id)
        .map(|(_, file)| file.as_path())
}

fn child_dir(out: &Path, c: &Child) -> PathBuf {
    out.join("runs")
        .join(&c.spec.task)
        .join(format!("c{}", c.configuration))
        .join(format!("seed{}", c.seed))
}

/// Trains every child not done yet, `parallel` at a time, each a `gage train` process
/// with its share of the cores (and the model file its spec names among `models`). A
/// failed child is reported and the others go on.
fn run_children(
    path: &Path,
    out: &Path,
    parallel: usize,
    e: &Expansion,
    models: &[LoadedModel],
) -> Result<()> {
    let parallel = parallel.max(1);
    // The threads `gage --threads` gave this process (all cores by default), shared out.
    let threads = (rayon::current_num_threads() / parallel).max(1).to_string();
    let exe = std::env::current_exe().context("finding the gage binary")?;
    let mut todo: Vec<&Child> = e
        .children
        .iter()
        .filter(|c| !child_dir(out, c).join("summary.json").exists())
        .collect();
    todo.reverse();
    println!(
        "{}: {} children, {} to train, {parallel} at a time",
        path.display(),
        e.children.len(),
        todo.len()
    );
    let mut running: Vec<(PathBuf, Process)> = Vec::new();
    let mut failed: Vec<String> = Vec::new();
    while !todo.is_empty() || !running.is_empty() {
        while running.len() < parallel {
            let Some(c) = todo.pop() else { break };
            let dir = child_dir(out, c);
            fs::create_dir_all(&dir)?;
            let mut cmd = Command::new(&exe);
            cmd.args(["--threads", &threads, "train", "--quiet"]);
            if let Some(m) = &c.spec.model {
                // Expansion validated the spec, so its model is among those loaded.
                if let Some(file) = model_file(models, &m.id) {
                    cmd.arg("--model").arg(file);
                }
            }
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

    /// One column, a value per row; `None` when the header lacks it.
    fn column(&self, name: &str) -> Option<Vec<f64>> {
        let idx = self.header.iter().position(|h| h == name)?;
        Some(
            self.rows
                .iter()
                .map(|r| r.get(idx).copied().unwrap_or(f64::NAN))
                .collect(),
        )
    }
}

/// `summary.csv` (a row per configuration and metric), `summary.md` (the same as a
/// table, with the definitions, and the steps-to table), `steps_to.csv` and
/// `pairwise.csv`, from every child's metrics.csv and policy module.
/// Writes the sweep's summary files; returns its hypotheses tested, unadjusted.
fn write_summary(
    out: &Path,
    spec: &SweepSpec,
    e: &Expansion,
    tables: &[MetricsTable],
) -> Result<Vec<hypotheses::Tested>> {
    let mut outcomes = Vec::with_capacity(e.children.len());
    for (c, metrics) in e.children.iter().zip(tables) {
        let dir = child_dir(out, c);
        let wasm = fs::read(dir.join("policy.wasm"))
            .with_context(|| format!("reading {}/policy.wasm", dir.display()))?;
        let policy = engine::export::evaluate_final(&c.spec, &wasm)?;
        let outcome = Outcome::new(spec, c.configuration, |m| metrics.column(m), policy)
            .map_err(|e| anyhow::anyhow!("{}: {e}", dir.display()))?;
        outcomes.push(outcome);
    }
    let s = summary::summarize(spec, e, &outcomes);
    fs::write(out.join("summary.csv"), summary::to_csv(&s))?;
    fs::write(out.join("summary.md"), summary::to_markdown(&spec.name, &s))?;
    if let Some(csv) = summary::steps_to_csv(&s) {
        fs::write(out.join("steps_to.csv"), csv)?;
    }
    fs::write(
        out.join("pairwise.csv"),
        summary::pairwise_csv(spec, e, &outcomes),
    )?;
    Ok(hypotheses::test(spec, &outcomes))
}

/// The metrics whose curves every sweep directory gets, as `curves_<metric>.svg`, beside
/// those of the sweep's further metrics.
const CURVE_METRICS: [&str; 2] = ["goal_achievement", "episode_return"];

/// Per metric, the picture `GET /v1/sweeps/{id}/curves.svg?metric=...` draws for the same
/// sweep: per configuration the mean over its children with a one-sd band.
fn write_curves(
    out: &Path,
    spec: &SweepSpec,
    e: &Expansion,
    tables: &[MetricsTable],
) -> Result<()> {
    let mut metrics: Vec<&str> = CURVE_METRICS.to_vec();
    for m in &spec.metrics {
        if !metrics.contains(&m.name.as_str()) {
            metrics.push(&m.name);
        }
    }
    for metric in metrics {
        let configurations: Vec<charts::Configuration> = e
            .configurations
            .iter()
            .map(|conf| {
                let runs = e
                    .children
                    .iter()
                    .zip(tables)
                    .filter(|(c, _)| c.configuration == conf.index)
                    .map(|(_, t)| {
                        let steps = t.column("env_steps").unwrap_or_default();
                        let values = t.column(metric).unwrap_or_default();
                        steps.into_iter().zip(values).collect()
                    })
                    .collect();
                (conf.label(), runs)
            })
            .collect();
        let svg = charts::sweep_svg(&spec.name, metric, &configurations)?;
        fs::write(out.join(format!("curves_{metric}.svg")), svg)?;
    }
    Ok(())
}
