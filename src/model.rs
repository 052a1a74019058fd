//! `gage model inspect` and the `--model` of `gage train`: a robot description on disk,
//! checked and loaded as the service loads an upload.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::{Context, Result};
use engine::model::{cache, Model, ModelFiles, ModelLimits};
use engine::tasks::{velocity_tracking, TaskSource};

#[derive(clap::Subcommand)]
pub enum ModelCommand {
    /// Check a model (MJCF) and print what it is: id, bodies, joints, actuators, and the
    /// `forward` template's observations and actions over it.
    Inspect {
        /// The description; the files it names are read relative to its directory.
        file: PathBuf,
        /// Print the summary as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Step a model with zero control on one thread and print its physics steps per
    /// CPU-second (the figure `gage bench --only models` sets beside MuJoCo's): the loop to
    /// run under a profiler to see where a robot's step goes.
    Step {
        /// The description; the files it names are read relative to its directory.
        file: PathBuf,
        /// CPU seconds to step for.
        #[arg(long, default_value_t = 3.0)]
        seconds: f64,
    },
}

pub fn run(command: ModelCommand) -> Result<()> {
    match command {
        ModelCommand::Inspect { file, json } => {
            let model = load(&file)?;
            let s = model.summary();
            if json {
                println!("{}", serde_json::to_string_pretty(s)?);
                return Ok(());
            }
            println!("id        {}", s.id);
            println!("name      {}", s.name.as_deref().unwrap_or("-"));
            println!(
                "physics   timestep {} s, gravity {:?}, {} dof, {:.3} kg",
                s.timestep, s.gravity, s.dof, s.total_mass
            );
            println!("bodies    {}", s.bodies.len());
            for j in &s.joints {
                let range = j
                    .range
                    .map_or("unlimited".into(), |r| format!("[{}, {}]", r[0], r[1]));
                println!(
                    "joint     {:<16} {:<6} on {:<12} {range}",
                    j.name.as_deref().unwrap_or("-"),
                    j.kind,
                    j.body.as_deref().unwrap_or("-")
                );
            }
            for a in &s.actuators {
                println!(
                    "actuator  {:<16} {:<8} on {:<12} ctrl [{}, {}], gear {}",
                    a.name, a.kind, a.joint, a.ctrl_range[0], a.ctrl_range[1], a.gear
                );
            }
            let forward = TaskSource::forward(model.clone(), Default::default());
            println!(
                "forward            {} observations, {} actions",
                forward.info().obs_dim(),
                forward.info().action_dim()
            );
            match velocity_tracking::unsupported(&model) {
                Some(why) => println!("velocity_tracking  not available: {why}"),
                None => {
                    let source = TaskSource::velocity_tracking(model.clone(), Default::default());
                    println!(
                        "velocity_tracking  {} observations, {} actions",
                        source.info().obs_dim(),
                        source.info().action_dim()
                    );
                }
            }
            Ok(())
        }
        ModelCommand::Step { file, seconds } => {
            let rate = crate::bench::physics_steps_per_cpu_second(&file, seconds)?;
            println!("{rate:.0} physics steps per CPU-second, zero control, one thread");
            Ok(())
        }
    }
}

/// Loads the model whose description is `file`, with the service's default limits, and
/// keeps it loaded while the returned handle lives (job specs name it by its id).
pub fn load(file: &Path) -> Result<Arc<Model>> {
    let dir = file.parent().unwrap_or(Path::new("."));
    let main = file
        .file_name()
        .and_then(|n| n.to_str())
        .with_context(|| format!("{} names no file", file.display()))?;
    let limits = ModelLimits::default();
    // A URDF's `package://NAME/PATH` is PATH from the package's root, a directory above
    // the description: the nearest one that holds the file.
    let urdf = main.to_ascii_lowercase().ends_with(".urdf");
    let read = |p: &str| {
        let found = dir
            .ancestors()
            .take(if urdf { usize::MAX } else { 1 })
            .map(|d| d.join(p))
            .find(|f| f.is_file());
        std::fs::read(found.unwrap_or_else(|| dir.join(p)))
    };
    let files = ModelFiles::collect(main, &limits, read)?;
    let model =
        Model::load(&files, dir, &limits).with_context(|| format!("loading {}", file.display()))?;
    Ok(cache::insert(model))
}
