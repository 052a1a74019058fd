//! `gage tenants`: the quotas of a deployment and of its tenants, set in the store so that
//! every server and worker of one database enforces the same ones.

use anyhow::{bail, Context, Result};
use jobs::quota::{Overrides, Quota, BUILT_IN};
use jobs::store::{QuotaScope, Store};

#[derive(clap::Subcommand)]
pub enum TenantsCommand {
    /// Set quotas for one tenant, or with --default for every tenant that sets none of
    /// its own; the quotas not named keep their values.
    Set {
        #[command(flatten)]
        scope: ScopeArgs,
        #[command(flatten)]
        quotas: QuotaArgs,
        #[arg(long, default_value = "sqlite://gage.db")]
        database: String,
    },
    /// Return quotas (the ones named by --quota, or all) to the level below: a tenant's
    /// to the deployment's defaults, the deployment's to the built-in ones.
    Reset {
        #[command(flatten)]
        scope: ScopeArgs,
        /// A quota to reset: queued_jobs, running_jobs, evaluations, models, stored_bytes.
        #[arg(long, value_parser = parse_quota)]
        quota: Vec<Quota>,
        #[arg(long, default_value = "sqlite://gage.db")]
        database: String,
    },
    /// Show the built-in and the deployment's defaults, and each tenant's overrides with
    /// what it uses and the quotas in force for it.
    List {
        #[arg(long, default_value = "sqlite://gage.db")]
        database: String,
    },
}

#[derive(clap::Args)]
#[group(required = true, multiple = false)]
pub struct ScopeArgs {
    /// The tenant (as in `gage keys create --tenant`).
    tenant: Option<String>,
    /// The deployment's defaults instead of one tenant's.
    #[arg(long)]
    default: bool,
}

impl ScopeArgs {
    fn scope(&self) -> Result<QuotaScope<'_>> {
        match &self.tenant {
            Some(t) if t.is_empty() => bail!("name a tenant, or --default"),
            Some(t) => Ok(QuotaScope::Tenant(t)),
            None => Ok(QuotaScope::Deployment),
        }
    }
}

#[derive(clap::Args)]
#[group(required = true, multiple = true)]
pub struct QuotaArgs {
    /// Jobs waiting for a worker (past it a submission is a 429).
    #[arg(long, value_parser = clap::value_parser!(i64).range(0..))]
    queued_jobs: Option<i64>,
    /// Jobs training at once (workers leave the further ones queued).
    #[arg(long, value_parser = clap::value_parser!(i64).range(0..))]
    running_jobs: Option<i64>,
    /// Evaluations queued or running (past it a submission is a 429).
    #[arg(long, value_parser = clap::value_parser!(i64).range(0..))]
    evaluations: Option<i64>,
    /// Models stored (past it an upload is a 403).
    #[arg(long, value_parser = clap::value_parser!(i64).range(0..))]
    models: Option<i64>,
    /// Bytes stored, as a number with an optional KiB, MiB, GiB or TiB (past it an
    /// upload, a job or an evaluation is a 403).
    #[arg(long, value_parser = parse_bytes)]
    stored_bytes: Option<i64>,
}

impl QuotaArgs {
    fn overrides(&self) -> Overrides {
        Overrides {
            queued_jobs: self.queued_jobs,
            running_jobs: self.running_jobs,
            evaluations: self.evaluations,
            models: self.models,
            stored_bytes: self.stored_bytes,
        }
    }
}

fn parse_quota(name: &str) -> Result<Quota, String> {
    Quota::ALL
        .into_iter()
        .find(|q| q.name() == name)
        .ok_or_else(|| {
            let names: Vec<_> = Quota::ALL.iter().map(|q| q.name()).collect();
            format!("one of {}", names.join(", "))
        })
}

/// `20GiB`, `512 MiB` or `1000`: binary units, since stored sizes are reported in them.
fn parse_bytes(text: &str) -> Result<i64, String> {
    let text = text.trim();
    let digits = text
        .find(|c: char| !c.is_ascii_digit())
        .unwrap_or(text.len());
    let (number, unit) = text.split_at(digits);
    let number: i64 = number
        .parse()
        .map_err(|_| "a whole number of bytes, e.g. 20GiB".to_string())?;
    let shift = match unit.trim() {
        "" | "B" => 0,
        "KiB" => 10,
        "MiB" => 20,
        "GiB" => 30,
        "TiB" => 40,
        other => return Err(format!("unknown unit {other:?}: use KiB, MiB, GiB or TiB")),
    };
    number
        .checked_mul(1 << shift)
        .ok_or_else(|| "too large".to_string())
}

pub async fn run(command: TenantsCommand) -> Result<()> {
    let database = match &command {
        TenantsCommand::Set { database, .. }
        | TenantsCommand::Reset { database, .. }
        | TenantsCommand::List { database } => database.clone(),
    };
    let store = Store::open(&database)
        .await
        .with_context(|| format!("opening {database}"))?;
    match command {
        TenantsCommand::Set { scope, quotas, .. } => {
            store
                .set_quotas(scope.scope()?, &quotas.overrides())
                .await?;
            list(&store).await
        }
        TenantsCommand::Reset { scope, quota, .. } => {
            if !store.reset_quotas(scope.scope()?, &quota).await? {
                println!("nothing to reset: no quota was set there");
            }
            list(&store).await
        }
        TenantsCommand::List { .. } => list(&store).await,
    }
}

async fn list(store: &Store) -> Result<()> {
    let (deployment, tenants) = store.quota_overrides().await?;
    let cell = |v: Option<i64>| v.map_or("-".to_string(), |v| v.to_string());
    let header = Quota::ALL.map(|q| format!("{:>14}", q.name())).join("");
    println!("{:<24}{header}", "");
    let row = |name: &str, o: &Overrides| {
        let cells = Quota::ALL
            .map(|q| format!("{:>14}", cell(o.get(q))))
            .join("");
        println!("{name:<24}{cells}");
    };
    row("built-in", &BUILT_IN.map(Some));
    row("deployment default", &deployment);
    let defaults = deployment.over(&BUILT_IN);
    for (tenant, own) in &tenants {
        row(&format!("{tenant} (set)"), own);
        let usage = store.usage(tenant).await?;
        row(
            &format!("{tenant} (in force)"),
            &own.over(&defaults).map(Some),
        );
        row(&format!("{tenant} (uses)"), &usage.map(Some));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_read_in_binary_units() {
        assert_eq!(parse_bytes("1000"), Ok(1000));
        assert_eq!(parse_bytes("20GiB"), Ok(20 << 30));
        assert_eq!(parse_bytes("512 MiB"), Ok(512 << 20));
        assert!(parse_bytes("2GB").is_err());
        assert!(parse_bytes("GiB").is_err());
        assert!(parse_bytes("99999999999TiB").is_err());
    }
}
