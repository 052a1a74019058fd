//! Where a run is, shared by both algorithms: counters, GAGE's g, and the recent episodes
//! that the logged return and goal achievement average over.

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

use super::Metrics;
use crate::env::Episode;
use crate::rl::gage::GoalTracker;
use crate::spec::GoalSource;
use crate::tasks::TaskInfo;

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct RecentEpisode {
    pub ret: f64,
    pub goal_achievement: f64,
    pub metrics: Vec<f64>,
}

/// Where a run is, shared by all algorithms: counters, g, and the recent episodes.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Progress {
    pub iteration: u64,
    pub env_steps: u64,
    pub episodes: u64,
    pub tracker: GoalTracker,
    pub recent: VecDeque<RecentEpisode>,
    pub window: usize,
}

impl Progress {
    pub(super) fn new(lambda: f64, window: usize) -> Self {
        Self {
            iteration: 0,
            env_steps: 0,
            episodes: 0,
            tracker: GoalTracker::new(lambda),
            recent: VecDeque::with_capacity(window),
            window,
        }
    }

    /// Logs a finished episode; returns its goal achievement g_e under `source`.
    pub(super) fn record(&mut self, e: &Episode, source: &GoalSource) -> f64 {
        let g_e = episode_goal(e, source);
        if self.recent.len() >= self.window {
            self.recent.pop_front();
        }
        self.recent.push_back(RecentEpisode {
            ret: e.ret as f64,
            goal_achievement: g_e,
            metrics: e.metrics.iter().map(|&m| m as f64).collect(),
        });
        self.episodes += 1;
        g_e
    }

    fn mean(&self, f: impl Fn(&RecentEpisode) -> f64) -> f64 {
        if self.recent.is_empty() {
            f64::NAN
        } else {
            self.recent.iter().map(f).sum::<f64>() / self.recent.len() as f64
        }
    }

    /// The metrics row for the current state plus the algorithm's columns.
    pub(super) fn metrics(
        &self,
        info: &TaskInfo,
        values: Vec<(String, f64)>,
        timing: Timing,
    ) -> Metrics {
        Metrics {
            iteration: self.iteration,
            env_steps: self.env_steps,
            episode_return: self.mean(|e| e.ret),
            goal_achievement: self.mean(|e| e.goal_achievement),
            episodes: self.episodes,
            g: self.tracker.g,
            values,
            task_metrics: info
                .episode_metrics
                .iter()
                .enumerate()
                .map(|(i, name)| (name.clone(), self.mean(|e| e.metrics[i])))
                .collect(),
            steps_per_second: timing.steps as f64 / timing.total_seconds,
            collection_seconds: timing.collection_seconds,
            update_seconds: timing.update_seconds,
        }
    }
}

pub(super) struct Timing {
    pub(super) steps: u64,
    pub(super) total_seconds: f64,
    pub(super) collection_seconds: f64,
    pub(super) update_seconds: f64,
}

/// g_e of one episode: goal terms over their maximum, or return over G_hat (paper 4.1).
pub fn episode_goal(e: &Episode, source: &GoalSource) -> f64 {
    match source {
        GoalSource::GoalTerms {} => e.goal_achievement as f64,
        GoalSource::TargetReturn { g_hat } => e.ret as f64 / g_hat,
    }
}
