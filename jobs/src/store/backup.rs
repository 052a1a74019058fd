//! A consistent copy of a live SQLite store, taken while workers train.
//!
//! `VACUUM INTO` reads the database inside one read transaction, so the copy is the
//! database as of one moment: a job's metric rows, checkpoint and policy are either all
//! in it or not, whatever is written meanwhile. Writers go on meanwhile (the store runs
//! in WAL mode). PostgreSQL has its own tools for this (`pg_dump`, or a base backup with
//! WAL archiving); the store does not repeat them.

use std::path::Path;

use super::{Backend, Result, Store, StoreError};

impl Store {
    /// Writes a consistent copy of this SQLite store to `target`, a file that must not
    /// exist yet.
    pub async fn backup_to(&self, target: &Path) -> Result<()> {
        if self.backend != Backend::Sqlite {
            return Err(StoreError::Backup(
                "a PostgreSQL store is backed up with PostgreSQL's tools (pg_dump, or pg_basebackup with WAL archiving)".into(),
            ));
        }
        if target.exists() {
            return Err(StoreError::Backup(format!(
                "{} exists; a backup never overwrites a file",
                target.display()
            )));
        }
        let target = target.to_str().ok_or_else(|| {
            StoreError::Backup(format!("{} is not a UTF-8 path", target.display()))
        })?;
        sqlx::query("VACUUM INTO ?")
            .bind(target)
            .execute(&self.pool)
            .await?;
        Ok(())
    }
}
