//! `gage train` and `gage tasks`: one job on this machine, its results in a directory.
//!
//! Layout of a run directory: `spec.json`, `metrics.csv` (one row per iteration),
//! `summary.json`, `checkpoint/{weights.safetensors,state.json}`, and at the end
//! `policy.wasm`, the policy as a sandboxed WebAssembly module (`gage policy eval`).

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use engine::export;
use engine::spec::JobSpec;
use engine::tasks;
use engine::train::{
    self, Checkpoint, Metrics, MetricsRow, Next, Outcome, RunError, Sink, Trainer,
};
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;

#[derive(clap::Args)]
pub struct TrainArgs {
    /// The job spec (JSON). Not needed with --resume.
    pub spec: Option<PathBuf>,
    /// Output directory.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Continue the run in this directory from its checkpoint.
    #[arg(long, conflicts_with_all = ["spec", "out"])]
    pub resume: Option<PathBuf>,
    /// Iterations between checkpoints.
    #[arg(long, default_value_t = 10)]
    pub checkpoint_every: u64,
    /// Stop after this many iterations in this invocation (the run can be resumed).
    #[arg(long)]
    pub max_iterations: Option<u64>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
    /// The robot (MJCF) that the spec's template is over, needed again with --resume;
    /// the spec's `model.id` may then be left out.
    #[arg(long)]
    pub model: Option<PathBuf>,
}

#[derive(Serialize)]
struct Summary {
    task: String,
    final_episode_return: f64,
    final_goal_achievement: f64,
    final_g: f64,
    deterministic_return: f64,
    deterministic_goal_achievement: f64,
    env_steps: u64,
    iterations: u64,
    wall_seconds: f64,
    steps_per_second: f64,
    #[serde(skip_serializing_if = "Vec::is_empty")]
    task_metrics: Vec<(String, f64)>,
}

pub fn train(args: TrainArgs) -> Result<()> {
    // Held for the run: a job spec names its model by id among the loaded ones.
    let model = args.model.as_deref().map(crate::model::load).transpose()?;
    let model_id = model.as_ref().map(|m| m.id().to_string());
    let (dir, spec, mut trainer) = match (&args.resume, &args.spec, &args.out) {
        (Some(dir), _, _) => {
            let (spec, ck) = read_run(dir, model_id.as_deref())?;
            let trainer = Trainer::resume(&spec, &ck)?;
            truncate_metrics(&dir.join("metrics.csv"), ck.iteration())?;
            (dir.clone(), spec, trainer)
        }
        (None, Some(path), Some(out)) => {
            let spec = read_spec(path, model_id.as_deref())?;
            fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
            fs::write(out.join("spec.json"), serde_json::to_string_pretty(&spec)?)?;
            let _ = fs::remove_file(out.join("metrics.csv"));
            let trainer = Trainer::new(&spec)?;
            (out.clone(), spec, trainer)
        }
        _ => bail!("give a SPEC and --out DIR, or --resume DIR"),
    };

    let bar = progress(&args, &spec);
    bar.set_position(trainer.env_steps().min(spec.total_steps));
    let started = Instant::now();
    let steps_at_start = trainer.env_steps();
    let mut sink = RunDir {
        dir: dir.clone(),
        bar: &bar,
        total_steps: spec.total_steps,
        max_iterations: args.max_iterations,
        ran: 0,
        last: None,
    };
    let ck = match train::run(&mut trainer, &mut sink, args.checkpoint_every) {
        Ok(Outcome::Finished(ck) | Outcome::Paused(ck)) => ck,
        Ok(Outcome::Stopped) => bail!("the run stopped without a checkpoint"),
        Err(RunError::Train(e) | RunError::Checkpoint(e)) => return Err(e.into()),
        Err(RunError::Sink(e)) => return Err(e),
    };
    fs::write(
        dir.join("policy.wasm"),
        export::compile_checkpoint(&spec, &ck, None)?.wasm,
    )?;
    bar.finish_and_clear();
    let wall = started.elapsed().as_secs_f64();
    let Some(m) = sink.last else {
        println!("nothing to do: {} already trained", dir.display());
        return Ok(());
    };
    let (det_ret, det_goal) = trainer.evaluate(10, spec.seed)?;
    let summary = Summary {
        task: spec.task.clone(),
        final_episode_return: m.episode_return,
        final_goal_achievement: m.goal_achievement,
        final_g: m.g,
        deterministic_return: det_ret,
        deterministic_goal_achievement: det_goal,
        env_steps: trainer.env_steps(),
        iterations: trainer.iteration(),
        wall_seconds: wall,
        steps_per_second: (trainer.env_steps() - steps_at_start) as f64 / wall,
        task_metrics: m.task_metrics.clone(),
    };
    let text = serde_json::to_string_pretty(&summary)?;
    fs::write(dir.join("summary.json"), &text)?;
    if !args.quiet {
        println!("{text}");
    }
    Ok(())
}

/// The training loop's sink for a run directory: `metrics.csv`, `checkpoint/`, and the
/// progress bar.
struct RunDir<'a> {
    dir: PathBuf,
    bar: &'a ProgressBar,
    total_steps: u64,
    /// Iterations this invocation may run (the run can be resumed).
    max_iterations: Option<u64>,
    ran: u64,
    last: Option<Metrics>,
}

impl Sink for RunDir<'_> {
    type Error = anyhow::Error;

    fn record(&mut self, m: &Metrics) -> Result<Next> {
        append_metrics(&self.dir.join("metrics.csv"), m)?;
        self.bar.set_position(m.env_steps.min(self.total_steps));
        self.bar.set_message(format!(
            "return {:.1}  goal {:.3}  g {:.3}  {:.0} steps/s",
            m.episode_return, m.goal_achievement, m.g, m.steps_per_second
        ));
        self.ran += 1;
        self.last = Some(m.clone());
        Ok(match self.max_iterations {
            Some(max) if self.ran >= max => Next::Pause,
            _ => Next::Continue,
        })
    }

    fn checkpoint(&mut self, ck: &Checkpoint) -> Result<bool> {
        write_checkpoint(&self.dir, ck)?;
        Ok(true)
    }
}

fn progress(args: &TrainArgs, spec: &JobSpec) -> ProgressBar {
    if args.quiet {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new(spec.total_steps);
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} steps  {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    bar
}

/// The spec at `path`; with a loaded model, a `model` section without an id takes its.
pub fn read_spec(path: &Path, model_id: Option<&str>) -> Result<JobSpec> {
    let text = fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    parse_spec(&text, model_id)
}

fn parse_spec(text: &str, model_id: Option<&str>) -> Result<JobSpec> {
    let Some(id) = model_id else {
        return Ok(JobSpec::from_json(text)?);
    };
    let mut value: serde_json::Value = serde_json::from_str(text)?;
    if let Some(m) = value.get_mut("model").and_then(|m| m.as_object_mut()) {
        m.entry("id").or_insert_with(|| id.into());
    }
    Ok(JobSpec::from_json(&value.to_string())?)
}

fn append_metrics(path: &Path, m: &Metrics) -> Result<()> {
    let row = MetricsRow::from(m);
    let header: Vec<&str> = row.names().collect();
    let new = !path.exists();
    let mut f = fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)?;
    if new {
        writeln!(f, "{}", header.join(","))?;
    }
    writeln!(f, "{}", row.csv_cells(&header).join(","))?;
    Ok(())
}

/// Drops rows past the checkpoint's iteration, so a resumed run neither repeats nor skips.
fn truncate_metrics(path: &Path, iteration: u64) -> Result<()> {
    let Ok(text) = fs::read_to_string(path) else {
        return Ok(());
    };
    let mut keep = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let it: Option<u64> = line
            .split(',')
            .next()
            .and_then(|v| v.parse::<f64>().ok())
            .map(|v| v as u64);
        if i == 0 || it.is_some_and(|it| it <= iteration) {
            keep.push(line);
        }
    }
    fs::write(path, keep.join("\n") + "\n")?;
    Ok(())
}

fn write_checkpoint(dir: &Path, ck: &Checkpoint) -> Result<()> {
    let ckdir = dir.join("checkpoint");
    fs::create_dir_all(&ckdir)?;
    // Write-then-rename, so a kill mid-write leaves the previous checkpoint whole.
    let tmp = ckdir.join("weights.safetensors.tmp");
    fs::write(&tmp, &ck.weights)?;
    fs::rename(&tmp, ckdir.join("weights.safetensors"))?;
    let tmp = ckdir.join("state.json.tmp");
    fs::write(&tmp, ck.state_json()?)?;
    fs::rename(&tmp, ckdir.join("state.json"))?;
    Ok(())
}

/// The spec and checkpoint of a run directory.
/// A run directory's spec and checkpoint; `model_id` as for [`read_spec`].
pub fn read_run(dir: &Path, model_id: Option<&str>) -> Result<(JobSpec, Checkpoint)> {
    let ckdir = dir.join("checkpoint");
    let weights = fs::read(ckdir.join("weights.safetensors"))
        .with_context(|| format!("no checkpoint in {}", dir.display()))?;
    let state = fs::read_to_string(ckdir.join("state.json"))?;
    Ok((
        read_spec(&dir.join("spec.json"), model_id)?,
        Checkpoint::decode(weights, &state)?,
    ))
}

pub fn list_tasks(json: bool) -> Result<()> {
    let infos: Vec<_> = tasks::names()
        .iter()
        .filter_map(|n| tasks::info(n))
        .collect();
    if json {
        println!("{}", serde_json::to_string_pretty(&infos)?);
        return Ok(());
    }
    for info in infos {
        println!(
            "{}  obs {}  actions {}  episode {} steps of {} s\n  {}",
            info.name,
            info.obs_dim(),
            info.action_dim(),
            info.default_episode_length,
            info.control_dt,
            info.description
        );
        for t in &info.reward_terms {
            let max = t
                .max_per_step
                .map(|m| format!(", max {m}/step"))
                .unwrap_or_default();
            println!(
                "    {:<12} {:?} weight {}{}: {}",
                t.name, t.kind, t.weight, max, t.description
            );
        }
    }
    Ok(())
}
