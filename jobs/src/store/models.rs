//! Robot models: a tenant's uploaded files, content-addressed, with the summary the
//! loader made of them at upload. A model some job names cannot be deleted.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};
use sqlx::any::AnyRow;
use sqlx::Row;

use engine::model::{ModelFiles, ModelSummary};

use super::{now_ms, Result, Store, StoreError};

/// A stored model as `GET /v1/models/{id}` shows it.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ModelRecord {
    pub id: String,
    #[serde(skip)]
    pub seq: i64,
    pub name: Option<String>,
    /// The description's path among the uploaded files.
    pub main: String,
    /// Every uploaded file's path.
    pub files: Vec<String>,
    pub bytes: i64,
    pub created_at: i64,
    pub summary: ModelSummary,
}

/// What deleting a model did.
#[derive(Debug, PartialEq, Eq)]
pub enum Deleted {
    Deleted,
    NotFound,
    /// Jobs name it: their count.
    InUse(i64),
}

const COLUMNS: &str = "seq, id, name, main, bytes, summary, created_at";

impl Store {
    fn model_from_row(&self, r: &AnyRow, files: Vec<String>) -> Result<ModelRecord> {
        let summary: String = r.try_get("summary")?;
        Ok(ModelRecord {
            seq: r.try_get("seq")?,
            id: r.try_get("id")?,
            name: r.try_get("name")?,
            main: r.try_get("main")?,
            bytes: r.try_get("bytes")?,
            created_at: r.try_get("created_at")?,
            summary: serde_json::from_str(&summary)?,
            files,
        })
    }

    async fn model_paths(&self, tenant: &str, id: &str) -> Result<Vec<String>> {
        let rows =
            sqlx::query(&self.sql(
                "SELECT path FROM model_files WHERE tenant = ? AND model_id = ? ORDER BY path",
            ))
            .bind(tenant)
            .bind(id)
            .fetch_all(&self.pool)
            .await?;
        rows.iter()
            .map(|r| Ok(r.try_get("path")?))
            .collect::<Result<_>>()
    }

    /// Stores a checked model for `tenant`; the files' id names it. Storing the same
    /// files again returns the stored model, with `false`.
    pub async fn create_model(
        &self,
        tenant: &str,
        files: &ModelFiles,
        summary: &ModelSummary,
    ) -> Result<(ModelRecord, bool)> {
        let id = files.id();
        if let Some(existing) = self.get_model(tenant, &id).await? {
            return Ok((existing, false));
        }
        let mut tx = self.pool.begin().await?;
        let inserted = sqlx::query(&self.sql(
            "INSERT INTO models (tenant, id, name, main, bytes, summary, created_at) \
             VALUES (?, ?, ?, ?, ?, ?, ?) ON CONFLICT (tenant, id) DO NOTHING",
        ))
        .bind(tenant)
        .bind(&id)
        .bind(summary.name.clone())
        .bind(files.main())
        .bind(files.total_bytes() as i64)
        .bind(serde_json::to_string(summary)?)
        .bind(now_ms())
        .execute(&mut *tx)
        .await?;
        if inserted.rows_affected() > 0 {
            for (path, content) in files.files() {
                sqlx::query(&self.sql(
                    "INSERT INTO model_files (tenant, model_id, path, content) VALUES (?, ?, ?, ?)",
                ))
                .bind(tenant)
                .bind(&id)
                .bind(path)
                .bind(content.as_slice())
                .execute(&mut *tx)
                .await?;
            }
        }
        tx.commit().await?;
        let stored = self.get_model(tenant, &id).await?;
        // Written above, or by a concurrent upload of the same files that won the insert.
        let stored = stored.ok_or_else(|| StoreError::Db(sqlx::Error::RowNotFound))?;
        Ok((stored, inserted.rows_affected() > 0))
    }

    /// The tenant's model; another tenant's is `None`, as a missing one.
    pub async fn get_model(&self, tenant: &str, id: &str) -> Result<Option<ModelRecord>> {
        let Some(row) = self.tenant_row("models", COLUMNS, tenant, id).await? else {
            return Ok(None);
        };
        let paths = self.model_paths(tenant, id).await?;
        Ok(Some(self.model_from_row(&row, paths)?))
    }

    /// A page of the tenant's models, newest first, below `before` (a `seq`).
    pub async fn list_models(
        &self,
        tenant: &str,
        before: Option<i64>,
        limit: i64,
    ) -> Result<Vec<ModelRecord>> {
        let rows = self
            .tenant_page("models", COLUMNS, tenant, before, limit)
            .await?;
        let mut out = Vec::with_capacity(rows.len());
        for r in &rows {
            let id: String = r.try_get("id")?;
            let paths = self.model_paths(tenant, &id).await?;
            out.push(self.model_from_row(r, paths)?);
        }
        Ok(out)
    }

    /// The tenant's model's files, for loading it.
    pub async fn model_files(&self, tenant: &str, id: &str) -> Result<Option<ModelFiles>> {
        let Some(record) = self.get_model(tenant, id).await? else {
            return Ok(None);
        };
        let rows = sqlx::query(
            &self.sql("SELECT path, content FROM model_files WHERE tenant = ? AND model_id = ?"),
        )
        .bind(tenant)
        .bind(id)
        .fetch_all(&self.pool)
        .await?;
        let mut files = BTreeMap::new();
        for r in &rows {
            files.insert(
                r.try_get::<String, _>("path")?,
                r.try_get::<Vec<u8>, _>("content")?,
            );
        }
        // Stored only after they were checked, so they still are.
        ModelFiles::new(&record.main, files)
            .map(Some)
            .map_err(|e| StoreError::BadModel(e.to_string()))
    }

    /// The files of the model that job `job_id` names, from its tenant's models: what a
    /// worker loads before it trains or evaluates the job.
    pub async fn job_model_files(&self, job_id: &str) -> Result<Option<ModelFiles>> {
        let row = sqlx::query(&self.sql("SELECT tenant, model_id FROM jobs WHERE id = ?"))
            .bind(job_id)
            .fetch_optional(&self.pool)
            .await?;
        let Some(row) = row else { return Ok(None) };
        let tenant: String = row.try_get("tenant")?;
        let model: Option<String> = row.try_get("model_id")?;
        match model {
            Some(m) => self.model_files(&tenant, &m).await,
            None => Ok(None),
        }
    }

    /// Deletes the tenant's model unless a job names it.
    pub async fn delete_model(&self, tenant: &str, id: &str) -> Result<Deleted> {
        let mut tx = self.pool.begin().await?;
        let lock = self.pg_lock(" FOR UPDATE");
        let found = sqlx::query(&self.sql(&format!(
            "SELECT seq FROM models WHERE tenant = ? AND id = ?{lock}"
        )))
        .bind(tenant)
        .bind(id)
        .fetch_optional(&mut *tx)
        .await?;
        if found.is_none() {
            return Ok(Deleted::NotFound);
        }
        let row = sqlx::query(
            &self.sql("SELECT COUNT(*) AS n FROM jobs WHERE tenant = ? AND model_id = ?"),
        )
        .bind(tenant)
        .bind(id)
        .fetch_one(&mut *tx)
        .await?;
        let n: i64 = row.try_get("n")?;
        if n > 0 {
            return Ok(Deleted::InUse(n));
        }
        for table in [
            "model_files WHERE tenant = ? AND model_id = ?",
            "models WHERE tenant = ? AND id = ?",
        ] {
            sqlx::query(&self.sql(&format!("DELETE FROM {table}")))
                .bind(tenant)
                .bind(id)
                .execute(&mut *tx)
                .await?;
        }
        tx.commit().await?;
        Ok(Deleted::Deleted)
    }
}
