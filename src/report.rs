//! `gage report`: the summary table and the learning curves of a set of runs.
//!
//! Reads `RUNS/<task>/<config>/<seed>/{spec.json,metrics.csv}` (the layout that
//! `gage sweep` writes under its `runs/`) and writes `summary.md`, `summary.csv` and one
//! `<task>.svg` per task: episode return, goal achievement and mean sigma (with GAGE's
//! floor sigma_LB) against env steps, the mean over seeds with one standard deviation
//! shaded, as the paper's figure 2 shows.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;
use std::fs;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use engine::spec::JobSpec;
use engine::sweep::stats::{final_value, finite_mean_sd};
use engine::tasks::{self, RewardModel};

#[derive(clap::Args)]
pub struct ReportArgs {
    /// The runs: RUNS/<task>/<config>/<seed>/ with spec.json and metrics.csv.
    pub runs: PathBuf,
    /// Where to write summary.md, summary.csv and the plots.
    #[arg(long)]
    pub out: PathBuf,
    /// The config that stands for vanilla PPO, against which the trap is judged.
    #[arg(long, default_value = "ppo_entropy")]
    pub vanilla: String,
}

/// One run's curves, one value per logged iteration.
struct Run {
    steps: Vec<f64>,
    ret: Vec<f64>,
    goal: Vec<f64>,
    auxiliary: Vec<f64>,
    sigma: Vec<f64>,
    /// GAGE's floor sigma_LB (0 for the baselines, which have none).
    sigma_lb: Vec<f64>,
}

/// A run's task, what standing still earns there ([`tasks::standing_still_auxiliary`], the
/// yardstick for "high auxiliary reward"), and its curves.
fn read_run(dir: &Path) -> Result<(String, f64, Run)> {
    let spec = JobSpec::from_json(&fs::read_to_string(dir.join("spec.json"))?)?;
    // A template's task is known while its model is loaded (gage sweep --model holds it).
    let info = spec
        .task_info()
        .with_context(|| format!("unknown task {} (or its model is not loaded)", spec.task))?;
    let model = RewardModel::new(&info, &spec.task_params);
    let standing = tasks::standing_still_auxiliary(&info, &model) as f64;
    let goal_max = model.goal_max_per_step as f64 * model.episode_length as f64;
    let text = fs::read_to_string(dir.join("metrics.csv"))
        .with_context(|| format!("reading {}/metrics.csv", dir.display()))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let col = |name: &str| {
        header
            .iter()
            .position(|h| *h == name)
            .with_context(|| format!("{}: no column {name}", dir.display()))
    };
    let (steps, ret, goal, sigma, sigma_lb) = (
        col("env_steps")?,
        col("episode_return")?,
        col("goal_achievement")?,
        // Categorical policies have no sigma: their sigma curves stay empty (NaN).
        col("sigma_mean").ok(),
        col("sigma_lb").ok(),
    );
    let mut run = Run {
        steps: vec![],
        ret: vec![],
        goal: vec![],
        auxiliary: vec![],
        sigma: vec![],
        sigma_lb: vec![],
    };
    for line in lines {
        let v: Vec<f64> = line
            .split(',')
            .map(|x| x.parse().unwrap_or(f64::NAN))
            .collect();
        // Iterations before the first finished episode have no return yet: they stay, as
        // NaN, so that every seed's rows line up by iteration.
        if v.len() != header.len() {
            continue;
        }
        run.steps.push(v[steps]);
        run.ret.push(v[ret]);
        run.goal.push(v[goal]);
        run.auxiliary.push(v[ret] - v[goal] * goal_max);
        run.sigma.push(sigma.map_or(f64::NAN, |i| v[i]));
        run.sigma_lb.push(sigma_lb.map_or(f64::NAN, |i| v[i]));
    }
    Ok((spec.task, standing, run))
}

/// Picks one curve of a run.
type Curve = fn(&Run) -> &Vec<f64>;

struct Group {
    runs: Vec<Run>,
    standing: f64,
}

pub fn report(args: ReportArgs) -> Result<()> {
    let mut groups: BTreeMap<(String, String), Group> = BTreeMap::new();
    for task_dir in sorted_dirs(&args.runs)? {
        for config_dir in sorted_dirs(&task_dir)? {
            for seed_dir in sorted_dirs(&config_dir)? {
                if !seed_dir.join("metrics.csv").exists() {
                    continue;
                }
                let (task, standing, run) = read_run(&seed_dir)?;
                groups
                    .entry((task, file_name(&config_dir)))
                    .or_insert_with(|| Group {
                        runs: vec![],
                        standing,
                    })
                    .runs
                    .push(run);
            }
        }
    }
    if groups.is_empty() {
        bail!("no runs under {}", args.runs.display());
    }
    fs::create_dir_all(&args.out)?;
    write_summary(&args, &groups)?;
    let task_names: BTreeSet<&str> = groups.keys().map(|(t, _)| t.as_str()).collect();
    for task in task_names {
        let configs: Vec<(&str, &Group)> = groups
            .iter()
            .filter(|((t, _), _)| t == task)
            .map(|((_, c), g)| (c.as_str(), g))
            .collect();
        plot_task(&args.out.join(format!("{task}.svg")), task, &configs)?;
    }
    println!("wrote {}", args.out.display());
    Ok(())
}

fn write_summary(args: &ReportArgs, groups: &BTreeMap<(String, String), Group>) -> Result<()> {
    let mut md = String::from(
        "| task | config | seeds | env steps | final return | final goal achievement | \
         final auxiliary return (full episode standing still) | mean sigma | trap |\n\
         |---|---|---|---|---|---|---|---|---|\n",
    );
    let mut csv = String::from(
        "task,config,seeds,env_steps,return_mean,return_sd,goal_mean,goal_sd,\
         auxiliary_mean,auxiliary_sd,standing_auxiliary,sigma_mean,sigma_sd,trap\n",
    );
    for ((task, config), g) in groups {
        let finals = |f: Curve| {
            finite_mean_sd(&g.runs.iter().map(|r| final_value(f(r))).collect::<Vec<_>>())
        };
        let (ret, ret_sd) = finals(|r| &r.ret);
        let (goal, goal_sd) = finals(|r| &r.goal);
        let (aux, aux_sd) = finals(|r| &r.auxiliary);
        let (sigma, sigma_sd) = finite_mean_sd(
            &g.runs
                .iter()
                .map(|r| finite_mean_sd(&r.sigma).0)
                .collect::<Vec<_>>(),
        );
        let steps = g
            .runs
            .iter()
            .filter_map(|r| r.steps.last().copied())
            .fold(0.0, f64::max);
        // The trap holds when vanilla PPO's goal achievement stays low while its
        // auxiliary reward is high, i.e. at least half what standing still earns.
        let trap = if *config == args.vanilla {
            if goal < 0.2 && aux >= 0.5 * g.standing {
                "shown"
            } else {
                "not shown"
            }
        } else {
            ""
        };
        writeln!(
            md,
            "| {task} | {config} | {} | {steps:.0} | {ret:.2} ± {ret_sd:.2} | {goal:.3} ± \
             {goal_sd:.3} | {aux:.2} ± {aux_sd:.2} ({:.2}) | {sigma:.3} ± {sigma_sd:.3} | {trap} |",
            g.runs.len(),
            g.standing
        )?;
        writeln!(
            csv,
            "{task},{config},{},{steps},{ret},{ret_sd},{goal},{goal_sd},{aux},{aux_sd},{},\
             {sigma},{sigma_sd},{trap}",
            g.runs.len(),
            g.standing
        )?;
    }
    fs::write(args.out.join("summary.md"), md)?;
    fs::write(args.out.join("summary.csv"), csv)?;
    Ok(())
}

/// Each config's band of one curve over its seeds, as a panel.
fn panel(label: &str, configs: &[(&str, &Group)], f: Curve) -> charts::Panel {
    charts::Panel {
        y_label: label.into(),
        series: configs
            .iter()
            .map(|(name, g)| charts::Series {
                label: name.to_string(),
                points: charts::band(
                    &g.runs
                        .iter()
                        .map(|r| r.steps.iter().copied().zip(f(r).iter().copied()).collect())
                        .collect::<Vec<_>>(),
                ),
            })
            .collect(),
    }
}

/// Mean sigma per config and, beside it, the floor sigma_LB of each config that has
/// one (GAGE's): where the two lines meet, the clamp binds.
fn sigma_panel(configs: &[(&str, &Group)]) -> charts::Panel {
    let mut p = panel("mean sigma and floor sigma_LB", configs, |r| &r.sigma);
    let floors = panel("", configs, |r| &r.sigma_lb);
    for ((name, _), floor) in configs.iter().zip(floors.series) {
        if floor.points.iter().any(|pt| pt.1 > 0.0) {
            p.series.push(charts::Series {
                label: format!("{name}: sigma_LB"),
                points: floor.points,
            });
        }
    }
    p
}

fn plot_task(path: &Path, task: &str, configs: &[(&str, &Group)]) -> Result<()> {
    let panels = [
        panel("episode return", configs, |r| &r.ret),
        panel("goal achievement", configs, |r| &r.goal),
        sigma_panel(configs),
    ];
    fs::write(path, charts::svg(task, &panels)?)
        .with_context(|| format!("writing {}", path.display()))
}

fn sorted_dirs(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut v: Vec<PathBuf> = fs::read_dir(dir)
        .with_context(|| format!("reading {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_dir())
        .collect();
    v.sort();
    Ok(v)
}

fn file_name(p: &Path) -> String {
    p.file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default()
}
