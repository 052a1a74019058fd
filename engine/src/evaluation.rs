//! Evaluation: a policy run on fresh episodes of its task, one episode per environment,
//! with each episode's return, goal achievement and task metrics, and optionally a
//! recording of some of them step by step (observation, action, reward by term, the pose
//! of every body) for a replay.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::env::{Episode, VecEnv};
use crate::spec::JobSpec;
use crate::tasks::scene::{self, Pose};
use crate::train::{episode_goal, TrainError};

/// One finished evaluation episode.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeResult {
    #[serde(rename = "return")]
    pub ret: f64,
    /// g_e: goal terms over their maximum, or return over the spec's target return.
    pub goal_achievement: f64,
    pub length: usize,
    /// The episode ended by failure, not by time-out.
    pub terminated: bool,
    /// The task's episode metrics, e.g. `gym_return`.
    pub metrics: BTreeMap<String, f64>,
}

/// One control step of a recorded episode: what the policy saw, what it did, what it was
/// paid, and where the bodies were when it saw it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RecordedStep {
    pub observation: Vec<f32>,
    /// As the actor gave it (a policy module: the task's units).
    pub action: Vec<f32>,
    pub reward: f32,
    /// Each term's share of `reward` (weight times value, scaled), in `term_names` order.
    pub terms: Vec<f32>,
    /// Every body's pose at the observation, in the task scene's order.
    pub poses: Vec<Pose>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RecordedEpisode {
    pub result: EpisodeResult,
    pub steps: Vec<RecordedStep>,
}

/// How a policy module picked its actions.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SamplingMode {
    /// The mean action, or the most probable bin.
    #[default]
    Deterministic,
    /// GAGE sampling at the module's floor (or at `goal_achievement`'s).
    Stochastic,
}

/// A policy module's sampling in an evaluation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Sampling {
    pub mode: SamplingMode,
    /// Seeds the episodes' initial states; episode `i`'s module sampler gets `seed + i`.
    pub seed: u64,
    /// Moves the sampling floor to this goal achievement.
    pub goal_achievement: Option<f32>,
}

/// Recorded episodes of one task (`gage policy eval --record`, an evaluation's recording).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Recording {
    pub task: String,
    pub term_names: Vec<String>,
    /// The module's sampling, where a module acted.
    pub sampling: Option<Sampling>,
    pub episodes: Vec<RecordedEpisode>,
}

/// What [`run_episodes`] gives: every episode's result, and the recorded ones.
#[derive(Clone, Debug, PartialEq)]
pub struct Evaluated {
    pub episodes: Vec<EpisodeResult>,
    pub recording: Option<Recording>,
}

impl Evaluated {
    /// Mean return and mean goal achievement.
    pub fn means(&self) -> (f64, f64) {
        let n = self.episodes.len() as f64;
        let sum = |f: fn(&EpisodeResult) -> f64| self.episodes.iter().map(f).sum::<f64>() / n;
        (sum(|e| e.ret), sum(|e| e.goal_achievement))
    }
}

/// Runs `episodes` fresh episodes of `spec`'s task (seeded by `seed`), recording the first
/// `record` of them. `act` maps a batch of observations (one row per environment) to
/// actions in policy units; for the recorded environments `0..record` it also writes the
/// action as it gave it into `shown[i]`.
pub fn run_episodes<E: From<TrainError>>(
    spec: &JobSpec,
    episodes: usize,
    seed: u64,
    record: usize,
    mut act: impl FnMut(&[f32], &mut [Vec<f32>]) -> Result<Vec<f32>, E>,
) -> Result<Evaluated, E> {
    let source = spec
        .task_source()
        .map_err(|p| TrainError::Task(p.to_string()))?;
    let mut env = VecEnv::new(&source, &spec.task_params, episodes, seed, u64::MAX);
    let record = record.min(episodes);
    let info = env.info().clone();
    let weights = env.reward_model().weights.clone();
    let od = info.obs_dim();
    let mut shown = vec![Vec::new(); record];
    let mut steps: Vec<Vec<RecordedStep>> = vec![Vec::new(); record];
    let mut done: Vec<Option<Episode>> = vec![None; episodes];
    while done.iter().any(|d| d.is_none()) {
        for (i, s) in steps
            .iter_mut()
            .enumerate()
            .filter(|(i, _)| done[*i].is_none())
        {
            s.push(RecordedStep {
                observation: env.obs()[i * od..(i + 1) * od].to_vec(),
                action: Vec::new(),
                reward: 0.0,
                terms: Vec::new(),
                poses: scene::poses(env.task(i)),
            });
        }
        let actions = act(env.obs(), &mut shown)?;
        env.step(&actions);
        for (i, s) in steps
            .iter_mut()
            .enumerate()
            .filter(|(i, _)| done[*i].is_none())
        {
            let last = s.last_mut().expect("a step was pushed above");
            last.action = shown[i].clone();
            last.reward = env.last_step().rewards[i];
            last.terms = env
                .step_terms(i)
                .iter()
                .zip(&weights)
                .map(|(v, w)| v * w)
                .collect();
        }
        let step = env.last_step();
        // `finished` lists the ended episodes in environment order.
        let mut finished = step.finished.iter();
        for (i, slot) in done.iter_mut().enumerate() {
            if step.terminated[i] || step.truncated[i] {
                let e = finished.next().cloned();
                if slot.is_none() {
                    *slot = e;
                }
            }
        }
    }
    let source = spec.goal_source();
    let results: Vec<EpisodeResult> = done
        .into_iter()
        .flatten()
        .map(|e| EpisodeResult {
            ret: e.ret as f64,
            goal_achievement: episode_goal(&e, &source),
            length: e.length,
            terminated: e.terminated,
            metrics: info
                .episode_metrics
                .iter()
                .cloned()
                .zip(e.metrics.iter().map(|&m| m as f64))
                .collect(),
        })
        .collect();
    let recording = (record > 0).then(|| Recording {
        task: spec.task.clone(),
        term_names: info.reward_terms.iter().map(|t| t.name.clone()).collect(),
        sampling: None,
        episodes: results
            .iter()
            .cloned()
            .zip(steps)
            .map(|(result, steps)| RecordedEpisode { result, steps })
            .collect(),
    });
    Ok(Evaluated {
        episodes: results,
        recording,
    })
}

/// Mean return and goal achievement over `episodes` fresh episodes, with `act` mapping a
/// batch of observations to actions in policy units.
pub fn evaluate_with<E: From<TrainError>>(
    spec: &JobSpec,
    episodes: usize,
    seed: u64,
    mut act: impl FnMut(&[f32]) -> Result<Vec<f32>, E>,
) -> Result<(f64, f64), E> {
    Ok(run_episodes(spec, episodes, seed, 0, |obs, _| act(obs))?.means())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(task: &str) -> JobSpec {
        JobSpec::from_json(&format!(r#"{{"task": "{task}", "total_steps": 1}}"#)).unwrap()
    }

    /// Full force right on the cart-pole: every recorded step's terms add up to its
    /// reward, the recorded episodes are the first environments' and end when they end.
    #[test]
    fn a_recording_follows_its_episodes_step_by_step() {
        let spec = spec("cartpole");
        let push = |obs: &[f32], shown: &mut [Vec<f32>]| -> Result<Vec<f32>, TrainError> {
            for s in shown.iter_mut() {
                *s = vec![10.0];
            }
            Ok(vec![1.0; obs.len() / 4])
        };
        let run = run_episodes(&spec, 3, 7, 2, push).unwrap();
        assert_eq!(run.episodes.len(), 3);
        let rec = run.recording.unwrap();
        assert_eq!(rec.episodes.len(), 2);
        assert_eq!(rec.term_names.len(), rec.episodes[0].steps[0].terms.len());
        let bodies = scene::describe("cartpole", crate::tasks::make("cartpole").unwrap().as_ref())
            .bodies
            .len();
        for (ep, result) in rec.episodes.iter().zip(&run.episodes) {
            assert_eq!(&ep.result, result);
            assert_eq!(ep.steps.len(), result.length);
            assert!(result.terminated, "pushing right topples the pole");
            let total: f32 = ep.steps.iter().map(|s| s.reward).sum();
            assert!((total as f64 - result.ret).abs() < 1e-4);
            for s in &ep.steps {
                assert_eq!(s.action, vec![10.0]);
                assert_eq!(s.poses.len(), bodies);
                let terms: f32 = s.terms.iter().sum();
                assert!((terms - s.reward).abs() < 1e-6);
            }
            // The cart starts near 0 and moves right.
            let cart_x = |s: &RecordedStep| s.poses[1][0];
            assert!(cart_x(ep.steps.last().unwrap()) > cart_x(&ep.steps[0]) + 0.01);
        }
        // Without recording, the same episodes.
        let plain = run_episodes(&spec, 3, 7, 0, push).unwrap();
        assert_eq!(plain.episodes, run.episodes);
        assert!(plain.recording.is_none());
    }
}
