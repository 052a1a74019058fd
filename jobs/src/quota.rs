//! Quotas per tenant: how many jobs it may have queued and running, how many evaluations
//! active and models stored, and how many bytes it may store (checkpoints, policy modules,
//! evaluations' modules and recordings, models' files).
//!
//! Three levels, each overriding the one below for the quotas it names: the built-in
//! defaults ([`BUILT_IN`]), the deployment's defaults and a tenant's own (both set with
//! `gage tenants set` and kept in the store, so every server and worker of one database
//! enforces the same ones).

use serde::{Deserialize, Serialize};

/// One of the quotas.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Quota {
    /// Jobs waiting for a worker; a submission past it is a 429.
    QueuedJobs,
    /// Jobs training at once: workers leave a tenant's further jobs queued.
    RunningJobs,
    /// Evaluations queued or running; a submission past it is a 429.
    Evaluations,
    /// Models stored; an upload past it is a 403.
    Models,
    /// Bytes stored; an upload past it, or a job or evaluation submitted at it, is a 403.
    StoredBytes,
}

impl Quota {
    pub const ALL: [Quota; 5] = [
        Quota::QueuedJobs,
        Quota::RunningJobs,
        Quota::Evaluations,
        Quota::Models,
        Quota::StoredBytes,
    ];

    /// The name in JSON, in the store's columns and in problem documents.
    pub fn name(self) -> &'static str {
        match self {
            Quota::QueuedJobs => "queued_jobs",
            Quota::RunningJobs => "running_jobs",
            Quota::Evaluations => "evaluations",
            Quota::Models => "models",
            Quota::StoredBytes => "stored_bytes",
        }
    }

    /// For a quota whose usage falls by itself as work finishes, the seconds a refused
    /// client should wait before it retries (evaluations take seconds, jobs minutes);
    /// `None` for one that only deleting frees.
    pub fn retry_after_seconds(self) -> Option<u64> {
        match self {
            Quota::QueuedJobs | Quota::RunningJobs => Some(30),
            Quota::Evaluations => Some(5),
            Quota::Models | Quota::StoredBytes => None,
        }
    }
}

/// One value per quota: limits, usage, or (with `Option`) a level's overrides.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct PerQuota<T> {
    pub queued_jobs: T,
    pub running_jobs: T,
    pub evaluations: T,
    pub models: T,
    pub stored_bytes: T,
}

/// What a tenant may have.
pub type Quotas = PerQuota<i64>;
/// What a tenant has.
pub type Usage = PerQuota<i64>;
/// What one level sets; `None` leaves the level below in force.
pub type Overrides = PerQuota<Option<i64>>;

/// The defaults of a deployment that sets none. Queued: 500 jobs is a sweep of 50
/// configurations over 10 seeds. Running: more than most deployments have workers, so one
/// tenant alone uses them all. Stored: a checkpoint and policy of the paper's [512, 512]
/// networks take about 10 MB, so 20 GiB holds some two thousand jobs' artifacts.
pub const BUILT_IN: Quotas = PerQuota {
    queued_jobs: 500,
    running_jobs: 100,
    evaluations: 20,
    models: 100,
    stored_bytes: 20 << 30,
};

impl<T: Copy> PerQuota<T> {
    pub fn get(&self, quota: Quota) -> T {
        match quota {
            Quota::QueuedJobs => self.queued_jobs,
            Quota::RunningJobs => self.running_jobs,
            Quota::Evaluations => self.evaluations,
            Quota::Models => self.models,
            Quota::StoredBytes => self.stored_bytes,
        }
    }

    pub fn map<U>(&self, f: impl Fn(T) -> U) -> PerQuota<U> {
        PerQuota {
            queued_jobs: f(self.queued_jobs),
            running_jobs: f(self.running_jobs),
            evaluations: f(self.evaluations),
            models: f(self.models),
            stored_bytes: f(self.stored_bytes),
        }
    }

    pub fn set(&mut self, quota: Quota, value: T) {
        let slot = match quota {
            Quota::QueuedJobs => &mut self.queued_jobs,
            Quota::RunningJobs => &mut self.running_jobs,
            Quota::Evaluations => &mut self.evaluations,
            Quota::Models => &mut self.models,
            Quota::StoredBytes => &mut self.stored_bytes,
        };
        *slot = value;
    }
}

impl Overrides {
    /// These overrides over the quotas of the level below.
    pub fn over(&self, below: &Quotas) -> Quotas {
        let mut quotas = *below;
        for q in Quota::ALL {
            if let Some(v) = self.get(q) {
                quotas.set(q, v);
            }
        }
        quotas
    }
}

/// A request refused by a quota: what it would have added to what the tenant has.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error(
    "the tenant's {} quota is {limit}; it has {usage} and the request adds {adding}",
    quota.name()
)]
pub struct Exceeded {
    pub quota: Quota,
    pub limit: i64,
    pub usage: i64,
    pub adding: i64,
}

impl Quotas {
    /// Admits adding `adding` to the tenant's usage of `quota` while the sum stays within
    /// the limit and the tenant is not already at it: a job's stored bytes are not known
    /// before it trains, so it is admitted with `adding` 0 while the tenant has room left.
    pub fn admit(&self, usage: &Usage, quota: Quota, adding: i64) -> Result<(), Exceeded> {
        let (limit, used) = (self.get(quota), usage.get(quota));
        if used < limit && used.saturating_add(adding) <= limit {
            return Ok(());
        }
        Err(Exceeded {
            quota,
            limit,
            usage: used,
            adding,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn levels_override_the_quotas_they_name() {
        let deployment = Overrides {
            queued_jobs: Some(10),
            models: Some(3),
            ..Default::default()
        };
        let tenant = Overrides {
            models: Some(7),
            ..Default::default()
        };
        let quotas = tenant.over(&deployment.over(&BUILT_IN));
        assert_eq!(quotas.queued_jobs, 10);
        assert_eq!(quotas.models, 7);
        assert_eq!(quotas.evaluations, BUILT_IN.evaluations);
    }

    #[test]
    fn a_request_is_admitted_up_to_the_limit_and_refused_past_it() {
        let quotas = Quotas {
            queued_jobs: 3,
            stored_bytes: 100,
            ..BUILT_IN
        };
        let usage = Usage {
            queued_jobs: 2,
            stored_bytes: 99,
            ..Default::default()
        };
        assert!(quotas.admit(&usage, Quota::QueuedJobs, 1).is_ok());
        let refused = quotas.admit(&usage, Quota::QueuedJobs, 2).unwrap_err();
        assert_eq!((refused.limit, refused.usage, refused.adding), (3, 2, 2));
        // A job adds bytes not yet known: admitted while any room is left, not at the limit.
        assert!(quotas.admit(&usage, Quota::StoredBytes, 0).is_ok());
        assert!(quotas.admit(&usage, Quota::StoredBytes, 2).is_err());
        let full = Usage {
            stored_bytes: 100,
            ..usage
        };
        assert!(quotas.admit(&full, Quota::StoredBytes, 0).is_err());
    }
}
