//! Sweeps: a grid of job specs x seeds stored as one resource. The sweep row keeps the
//! file as submitted; its children are ordinary jobs that name it and their configuration,
//! created with it in one transaction.

use serde::Serialize;
use sqlx::Row;

use engine::spec::JobSpec;

use super::jobs::{job_from_row, JOB_COLUMNS};
use super::{now_ms, Job, Result, Status, Store};

/// A stored sweep.
#[derive(Clone, Debug, Serialize)]
pub struct Sweep {
    pub id: String,
    #[serde(skip)]
    pub seq: i64,
    pub name: String,
    pub created_at: i64,
    /// The sweep file as it was submitted.
    pub spec: Box<serde_json::value::RawValue>,
}

/// A child to create: its id, grid point, spec and retry budget.
pub struct NewChild {
    pub id: String,
    pub configuration: usize,
    pub spec: JobSpec,
    pub max_attempts: i64,
}

/// How many children are in each state, and the state of the sweep that follows.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct ChildCounts {
    pub total: usize,
    pub queued: usize,
    pub running: usize,
    pub cancelling: usize,
    pub succeeded: usize,
    pub failed: usize,
    pub cancelled: usize,
}

impl ChildCounts {
    pub fn of(children: &[Job]) -> Self {
        let mut c = Self {
            total: children.len(),
            ..Self::default()
        };
        for j in children {
            *match j.status {
                Status::Queued => &mut c.queued,
                Status::Running => &mut c.running,
                Status::Cancelling => &mut c.cancelling,
                Status::Succeeded => &mut c.succeeded,
                Status::Failed => &mut c.failed,
                Status::Cancelled => &mut c.cancelled,
            } += 1;
        }
        c
    }

    /// The sweep's state: `queued` until a child starts, `cancelling` while a cancelled
    /// child still runs, `running` until every child has ended; then `succeeded` when all
    /// did, `failed` when any failed, else `cancelled`.
    pub fn status(&self) -> Status {
        let ended = self.succeeded + self.failed + self.cancelled;
        if self.cancelling > 0 {
            Status::Cancelling
        } else if ended < self.total {
            if self.queued == self.total {
                Status::Queued
            } else {
                Status::Running
            }
        } else if self.succeeded == self.total {
            Status::Succeeded
        } else if self.failed > 0 {
            Status::Failed
        } else {
            Status::Cancelled
        }
    }
}

const SWEEP_COLUMNS: &str = "seq, id, name, created_at, spec";

fn sweep_from_row(r: &sqlx::any::AnyRow) -> Result<Sweep> {
    Ok(Sweep {
        seq: r.try_get("seq")?,
        id: r.try_get("id")?,
        name: r.try_get("name")?,
        created_at: r.try_get("created_at")?,
        spec: serde_json::value::RawValue::from_string(r.try_get("spec")?)?,
    })
}

impl Store {
    /// The sweep, its children and their `queued` events in one transaction, and the
    /// idempotency key (already reserved) linked to it: all of it or nothing.
    pub async fn create_sweep(
        &self,
        tenant: &str,
        id: &str,
        name: &str,
        spec: &str,
        children: &[NewChild],
        idempotency_key: Option<&str>,
    ) -> Result<Sweep> {
        let now = now_ms();
        let mut tx = self.pool.begin().await?;
        let row = sqlx::query(&self.sql(&format!(
            "INSERT INTO sweeps (id, tenant, name, spec, created_at) VALUES (?, ?, ?, ?, ?) \
             RETURNING {SWEEP_COLUMNS}"
        )))
        .bind(id)
        .bind(tenant)
        .bind(name)
        .bind(spec)
        .bind(now)
        .fetch_one(&mut *tx)
        .await?;
        for c in children {
            sqlx::query(&self.sql(
                "INSERT INTO jobs (id, tenant, status, task, spec, max_attempts, created_at, \
                 sweep_id, configuration, model_id) VALUES (?, ?, 'queued', ?, ?, ?, ?, ?, ?, ?)",
            ))
            .bind(&c.id)
            .bind(tenant)
            .bind(&c.spec.task)
            .bind(serde_json::to_string(&c.spec)?)
            .bind(c.max_attempts)
            .bind(now)
            .bind(id)
            .bind(c.configuration as i64)
            .bind(c.spec.model.as_ref().map(|m| m.id.clone()))
            .execute(&mut *tx)
            .await?;
            sqlx::query(
                &self.sql(
                    "INSERT INTO events (job_id, at, kind, detail) VALUES (?, ?, 'queued', ?)",
                ),
            )
            .bind(&c.id)
            .bind(now)
            .bind(serde_json::json!({ "sweep_id": id }).to_string())
            .execute(&mut *tx)
            .await?;
        }
        if let Some(key) = idempotency_key {
            sqlx::query(
                &self.sql("UPDATE idempotency SET sweep_id = ? WHERE tenant = ? AND key = ?"),
            )
            .bind(id)
            .bind(tenant)
            .bind(key)
            .execute(&mut *tx)
            .await?;
        }
        tx.commit().await?;
        sweep_from_row(&row)
    }

    /// A tenant's sweep; another tenant's is `None`, as a missing one.
    pub async fn get_sweep(&self, tenant: &str, id: &str) -> Result<Option<Sweep>> {
        let row = self.tenant_row("sweeps", SWEEP_COLUMNS, tenant, id).await?;
        row.as_ref().map(sweep_from_row).transpose()
    }

    /// Newest first; `before` is the `seq` of the last sweep of the previous page.
    pub async fn list_sweeps(
        &self,
        tenant: &str,
        before: Option<i64>,
        limit: i64,
    ) -> Result<Vec<Sweep>> {
        let rows = self
            .tenant_page("sweeps", SWEEP_COLUMNS, tenant, before, limit)
            .await?;
        rows.iter().map(sweep_from_row).collect()
    }

    /// The sweep's children, configuration by configuration in creation order.
    pub async fn sweep_children(&self, sweep_id: &str) -> Result<Vec<Job>> {
        let rows = sqlx::query(&self.sql(&format!(
            "SELECT {JOB_COLUMNS} FROM jobs WHERE sweep_id = ? ORDER BY configuration, seq"
        )))
        .bind(sweep_id)
        .fetch_all(&self.pool)
        .await?;
        rows.iter().map(job_from_row).collect()
    }

    /// Requests cancellation of every child not yet ended, in one statement: queued ones
    /// are cancelled at once, running ones marked `cancelling` for their workers.
    /// Returns how many children it reached.
    pub async fn cancel_sweep(&self, tenant: &str, sweep_id: &str) -> Result<usize> {
        let now = now_ms();
        let mut tx = self.pool.begin().await?;
        let changed = sqlx::query(&self.sql(
            "UPDATE jobs SET status = CASE status WHEN 'queued' THEN 'cancelled' ELSE 'cancelling' END, \
             finished_at = CASE status WHEN 'queued' THEN ? ELSE finished_at END \
             WHERE sweep_id = ? AND tenant = ? AND status IN ('queued', 'running') \
             RETURNING id, status, attempt",
        ))
        .bind(now)
        .bind(sweep_id)
        .bind(tenant)
        .fetch_all(&mut *tx)
        .await?;
        for row in &changed {
            let id: String = row.try_get("id")?;
            self.cancel_events_in(&mut tx, &id, row).await?;
        }
        tx.commit().await?;
        Ok(changed.len())
    }
}
