//! Throw-away databases for tests and benchmarks, on the backend the environment names.
//!
//! Without `GAGE_TEST_DATABASE` a scratch database is a SQLite file in the caller's
//! directory. With `GAGE_TEST_DATABASE=postgres://...` (a server the caller may create
//! databases on; `scripts/test` starts one) each call creates a fresh, empty database on
//! that server and returns its URL, so every test has its own. A server that is named
//! but cannot be reached is an error, never a quiet fallback to SQLite.

use std::path::Path;

use sqlx::Executor;

/// The environment variable naming the PostgreSQL server of the tests.
pub const ENV: &str = "GAGE_TEST_DATABASE";

#[derive(Debug, thiserror::Error)]
pub enum ScratchError {
    #[error("{ENV}={0:?} is not a postgres:// URL with a database path")]
    Url(String),
    #[error("cannot create a scratch database on {ENV}: {0}")]
    Db(#[from] sqlx::Error),
}

/// The URL of a new, empty database: PostgreSQL when [`ENV`] names a server, else a SQLite
/// file `gage.db` in `dir`.
pub async fn database(dir: &Path) -> Result<String, ScratchError> {
    match std::env::var(ENV) {
        Ok(server) if !server.is_empty() => postgres(&server).await,
        _ => Ok(format!("sqlite://{}", dir.join("gage.db").display())),
    }
}

/// Whether scratch databases are PostgreSQL ones.
pub fn on_postgres() -> bool {
    std::env::var(ENV).is_ok_and(|s| !s.is_empty())
}

async fn postgres(server: &str) -> Result<String, ScratchError> {
    let name = format!("gage_scratch_{}", hex::encode(rand::random::<[u8; 8]>()));
    let url = with_database(server, &name).ok_or_else(|| ScratchError::Url(server.into()))?;
    let mut admin = <sqlx::PgConnection as sqlx::Connection>::connect(server).await?;
    admin
        .execute(format!("CREATE DATABASE {name}").as_str())
        .await?;
    Ok(url)
}

/// `url` with its database (the path after the host) replaced by `name`; the query
/// (for example `?host=/socket/dir`) is kept.
fn with_database(url: &str, name: &str) -> Option<String> {
    let rest = url
        .strip_prefix("postgres://")
        .or_else(|| url.strip_prefix("postgresql://"))?;
    let slash = rest.find('/')?;
    let query = rest[slash..].find('?').map_or("", |q| &rest[slash + q..]);
    Some(format!("postgres://{}/{name}{query}", &rest[..slash]))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_database_is_replaced_and_the_query_kept() {
        assert_eq!(
            with_database("postgres://u@localhost/postgres?host=/tmp/s", "x").as_deref(),
            Some("postgres://u@localhost/x?host=/tmp/s")
        );
        assert_eq!(
            with_database("postgresql://u:p@h:5432/db", "x").as_deref(),
            Some("postgres://u:p@h:5432/x")
        );
        assert_eq!(with_database("postgres://h", "x"), None);
        assert_eq!(with_database("sqlite://f.db", "x"), None);
    }
}
