//! Quotas per tenant (see [`crate::quota`]): the deployment's and tenants' overrides, and
//! what a tenant uses. The deployment's defaults are the row of the empty tenant, which no
//! key can belong to.

use sqlx::Row;

use super::{now_ms, Result, Store};
use crate::quota::{Overrides, Quota, Quotas, Usage, BUILT_IN};

/// The tenant whose row holds the deployment's defaults.
const DEPLOYMENT: &str = "";

/// Whose quotas `gage tenants` sets: every tenant's defaults, or one tenant's.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum QuotaScope<'a> {
    Deployment,
    Tenant(&'a str),
}

impl QuotaScope<'_> {
    fn key(&self) -> &str {
        match self {
            QuotaScope::Deployment => DEPLOYMENT,
            QuotaScope::Tenant(t) => t,
        }
    }
}

fn overrides_from_row(row: &sqlx::any::AnyRow) -> Result<Overrides> {
    let mut o = Overrides::default();
    for q in Quota::ALL {
        o.set(q, row.try_get::<Option<i64>, _>(q.name())?);
    }
    Ok(o)
}

impl Store {
    /// Sets the quotas that `overrides` names for `scope`, leaving its others as they were.
    pub async fn set_quotas(&self, scope: QuotaScope<'_>, overrides: &Overrides) -> Result<()> {
        let sql = self.sql(
            "INSERT INTO tenant_quotas \
               (tenant, queued_jobs, running_jobs, evaluations, models, stored_bytes, updated_at) \
             VALUES (?, ?, ?, ?, ?, ?, ?) \
             ON CONFLICT (tenant) DO UPDATE SET \
               queued_jobs = COALESCE(excluded.queued_jobs, tenant_quotas.queued_jobs), \
               running_jobs = COALESCE(excluded.running_jobs, tenant_quotas.running_jobs), \
               evaluations = COALESCE(excluded.evaluations, tenant_quotas.evaluations), \
               models = COALESCE(excluded.models, tenant_quotas.models), \
               stored_bytes = COALESCE(excluded.stored_bytes, tenant_quotas.stored_bytes), \
               updated_at = excluded.updated_at",
        );
        let mut query = sqlx::query(&sql).bind(scope.key());
        for q in Quota::ALL {
            query = query.bind(overrides.get(q));
        }
        query.bind(now_ms()).execute(&self.pool).await?;
        Ok(())
    }

    /// Returns the named quotas of `scope` (all of them if none is named) to the level
    /// below. Whether it had any override.
    pub async fn reset_quotas(&self, scope: QuotaScope<'_>, quotas: &[Quota]) -> Result<bool> {
        let done = if quotas.is_empty() {
            sqlx::query(&self.sql("DELETE FROM tenant_quotas WHERE tenant = ?"))
                .bind(scope.key())
                .execute(&self.pool)
                .await?
        } else {
            // The column names are the quotas' own, never a user's text.
            let columns: Vec<String> = quotas
                .iter()
                .map(|q| format!("{} = NULL", q.name()))
                .collect();
            sqlx::query(&self.sql(&format!(
                "UPDATE tenant_quotas SET {}, updated_at = ? WHERE tenant = ?",
                columns.join(", ")
            )))
            .bind(now_ms())
            .bind(scope.key())
            .execute(&self.pool)
            .await?
        };
        Ok(done.rows_affected() > 0)
    }

    /// The deployment's overrides, then each tenant's by name.
    pub async fn quota_overrides(&self) -> Result<(Overrides, Vec<(String, Overrides)>)> {
        let rows = sqlx::query(
            "SELECT tenant, queued_jobs, running_jobs, evaluations, models, stored_bytes \
             FROM tenant_quotas ORDER BY tenant",
        )
        .fetch_all(&self.pool)
        .await?;
        let mut deployment = Overrides::default();
        let mut tenants = Vec::new();
        for row in &rows {
            let tenant: String = row.try_get("tenant")?;
            if tenant == DEPLOYMENT {
                deployment = overrides_from_row(row)?;
            } else {
                tenants.push((tenant, overrides_from_row(row)?));
            }
        }
        Ok((deployment, tenants))
    }

    /// The quotas in force for `tenant`: its overrides over the deployment's over the
    /// built-in defaults.
    pub async fn quotas(&self, tenant: &str) -> Result<Quotas> {
        let rows = sqlx::query(&self.sql(
            "SELECT tenant, queued_jobs, running_jobs, evaluations, models, stored_bytes \
             FROM tenant_quotas WHERE tenant IN (?, ?)",
        ))
        .bind(DEPLOYMENT)
        .bind(tenant)
        .fetch_all(&self.pool)
        .await?;
        let mut deployment = Overrides::default();
        let mut own = Overrides::default();
        for row in &rows {
            if row.try_get::<String, _>("tenant")? == DEPLOYMENT {
                deployment = overrides_from_row(row)?;
            } else {
                own = overrides_from_row(row)?;
            }
        }
        Ok(own.over(&deployment.over(&BUILT_IN)))
    }

    /// The quotas in force for `tenant` and what it uses of each: what every admission
    /// compares.
    pub async fn quota_standing(&self, tenant: &str) -> Result<(Quotas, Usage)> {
        Ok((self.quotas(tenant).await?, self.usage(tenant).await?))
    }

    /// What `tenant` uses of each quota. Stored bytes count checkpoints (weights and
    /// state), policy modules, evaluations' modules and recordings, and models' files;
    /// metrics and events are not counted.
    pub async fn usage(&self, tenant: &str) -> Result<Usage> {
        // PostgreSQL sums BIGINT to NUMERIC: each sum is cast back to an integer.
        let sql = self.sql(
            "SELECT \
               (SELECT COUNT(*) FROM jobs WHERE tenant = ? AND status = 'queued') AS queued_jobs, \
               (SELECT COUNT(*) FROM jobs WHERE tenant = ? \
                  AND status IN ('running', 'cancelling')) AS running_jobs, \
               (SELECT COUNT(*) FROM evaluations WHERE tenant = ? \
                  AND status IN ('queued', 'running')) AS evaluations, \
               (SELECT COUNT(*) FROM models WHERE tenant = ?) AS models, \
               (SELECT CAST(COALESCE(SUM(length(c.weights) + length(c.state)), 0) AS BIGINT) \
                  FROM checkpoints c JOIN jobs j ON j.id = c.job_id WHERE j.tenant = ?) \
                 + (SELECT CAST(COALESCE(SUM(length(p.wasm)), 0) AS BIGINT) \
                  FROM policies p JOIN jobs j ON j.id = p.job_id WHERE j.tenant = ?) \
                 + (SELECT CAST(COALESCE(SUM(length(wasm) + COALESCE(length(recording), 0)), 0) \
                  AS BIGINT) FROM evaluations WHERE tenant = ?) \
                 + (SELECT CAST(COALESCE(SUM(bytes), 0) AS BIGINT) FROM models WHERE tenant = ?) \
                 AS stored_bytes",
        );
        let mut query = sqlx::query(&sql);
        for _ in 0..8 {
            query = query.bind(tenant);
        }
        let row = query.fetch_one(&self.pool).await?;
        let mut usage = Usage::default();
        for q in Quota::ALL {
            usage.set(q, row.try_get::<i64, _>(q.name())?);
        }
        Ok(usage)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::store::tests::{queue, temp_store, tiny_checkpoint};
    use crate::store::{Status, StoredPolicy};
    use engine::spec::JobSpec;

    /// A tenant's overrides over the deployment's over the built-in defaults; a reset
    /// returns the named quotas, or all, to the level below.
    #[tokio::test]
    async fn quotas_resolve_by_level_and_reset_to_the_one_below() {
        let dir = tempfile::tempdir().unwrap();
        let store = temp_store(dir.path()).await;
        assert_eq!(store.quotas("a").await.unwrap(), BUILT_IN);
        let deployment = Overrides {
            queued_jobs: Some(10),
            models: Some(3),
            ..Default::default()
        };
        store
            .set_quotas(QuotaScope::Deployment, &deployment)
            .await
            .unwrap();
        let a = QuotaScope::Tenant("a");
        let models = Overrides {
            models: Some(7),
            ..Default::default()
        };
        store.set_quotas(a, &models).await.unwrap();
        let bytes = Overrides {
            stored_bytes: Some(1000),
            ..Default::default()
        };
        // Setting one quota keeps the others set before.
        store.set_quotas(a, &bytes).await.unwrap();
        let for_a = store.quotas("a").await.unwrap();
        assert_eq!(
            (for_a.queued_jobs, for_a.models, for_a.stored_bytes),
            (10, 7, 1000)
        );
        assert_eq!(for_a.evaluations, BUILT_IN.evaluations);
        let for_b = store.quotas("b").await.unwrap();
        assert_eq!((for_b.queued_jobs, for_b.models), (10, 3));
        assert_eq!(for_b.stored_bytes, BUILT_IN.stored_bytes);
        let (shown, tenants) = store.quota_overrides().await.unwrap();
        assert_eq!(shown, deployment);
        assert_eq!(tenants.len(), 1);
        assert_eq!(tenants[0].1.models, Some(7));

        assert!(store.reset_quotas(a, &[Quota::Models]).await.unwrap());
        let for_a = store.quotas("a").await.unwrap();
        assert_eq!((for_a.models, for_a.stored_bytes), (3, 1000));
        assert!(store.reset_quotas(a, &[]).await.unwrap());
        assert_eq!(store.quotas("a").await.unwrap(), for_b);
        assert!(!store.reset_quotas(a, &[]).await.unwrap(), "nothing left");
        assert!(store
            .reset_quotas(QuotaScope::Deployment, &[])
            .await
            .unwrap());
        assert_eq!(store.quotas("b").await.unwrap(), BUILT_IN);
    }

    /// Usage counts a tenant's queued and running jobs and the bytes of its checkpoints
    /// and policies; another tenant's count nothing.
    #[tokio::test]
    async fn usage_counts_a_tenants_jobs_and_stored_bytes() {
        let dir = tempfile::tempdir().unwrap();
        let store = temp_store(dir.path()).await;
        let (spec, ck) = tiny_checkpoint();
        queue(&store, "a", &["j1", "j2"], &spec).await;
        queue(&store, "b", &["k1"], &spec).await;
        let claim = store.claim("w", 60_000).await.unwrap().unwrap();
        assert_eq!(claim.id, "j1");
        assert!(store
            .save_checkpoint("j1", claim.attempt, &ck)
            .await
            .unwrap());
        let policy = StoredPolicy {
            sha256: "x".into(),
            wasm: vec![0; 1234],
            metadata: "{}".into(),
            created_at: 0,
            evaluation: None,
        };
        assert!(store
            .save_policy("j1", claim.attempt, &policy)
            .await
            .unwrap());
        let checkpoint_bytes = ck.weights.len() + ck.state_json().unwrap().len();
        let usage = store.usage("a").await.unwrap();
        assert_eq!(
            usage,
            Usage {
                queued_jobs: 1,
                running_jobs: 1,
                evaluations: 0,
                models: 0,
                stored_bytes: (checkpoint_bytes + 1234) as i64,
            }
        );
        let b = store.usage("b").await.unwrap();
        assert_eq!((b.queued_jobs, b.running_jobs, b.stored_bytes), (1, 0, 0));
        store
            .finish("j1", claim.attempt, Status::Succeeded, None)
            .await
            .unwrap();
        let after = store.usage("a").await.unwrap();
        assert_eq!(after.running_jobs, 0);
        assert_eq!(after.stored_bytes, usage.stored_bytes, "artifacts stay");
    }

    /// Claims pass over a tenant at its running-jobs quota (its own, or the deployment's)
    /// and take its next job once one has finished.
    #[tokio::test]
    async fn claims_pass_over_a_tenant_at_its_running_quota() {
        let dir = tempfile::tempdir().unwrap();
        let store = temp_store(dir.path()).await;
        let spec = JobSpec::from_json(r#"{"task": "pendulum", "total_steps": 10}"#).unwrap();
        queue(&store, "a", &["a0", "a1", "a2"], &spec).await;
        queue(&store, "b", &["b0"], &spec).await;
        let one = Overrides {
            running_jobs: Some(1),
            ..Default::default()
        };
        store
            .set_quotas(QuotaScope::Tenant("a"), &one)
            .await
            .unwrap();
        let claim = || store.claim("w", 60_000);
        let first = claim().await.unwrap().unwrap();
        assert_eq!(first.id, "a0");
        assert_eq!(claim().await.unwrap().unwrap().id, "b0");
        assert!(claim().await.unwrap().is_none(), "a is at its quota");
        store
            .finish("a0", first.attempt, Status::Succeeded, None)
            .await
            .unwrap();
        let second = claim().await.unwrap().unwrap();
        assert_eq!(second.id, "a1");
        // With its own quota reset, a is held by the deployment's.
        let none = Overrides {
            running_jobs: Some(0),
            ..Default::default()
        };
        store
            .set_quotas(QuotaScope::Deployment, &none)
            .await
            .unwrap();
        store
            .reset_quotas(QuotaScope::Tenant("a"), &[])
            .await
            .unwrap();
        store
            .finish("a1", second.attempt, Status::Succeeded, None)
            .await
            .unwrap();
        assert!(
            claim().await.unwrap().is_none(),
            "the deployment allows none"
        );
    }
}
