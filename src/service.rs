//! `gage serve` and `gage worker`: the API with embedded workers, and worker processes.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

use anyhow::{bail, Context, Result};
use axum_server::tls_rustls::RustlsConfig;
use jobs::limits::Limits;
use jobs::store::Store;
use tokio::sync::watch;
use worker::{self as runner, RunnerConfig};

pub struct ServeArgs {
    pub listen: SocketAddr,
    pub database: String,
    pub workers: usize,
    /// A certificate chain and its key (PEM files): HTTPS instead of HTTP.
    pub tls: Option<(PathBuf, PathBuf)>,
    pub limits: Limits,
    pub runner: RunnerConfig,
}

/// Flips to true on SIGINT or SIGTERM.
fn shutdown_signal() -> watch::Receiver<bool> {
    let (tx, rx) = watch::channel(false);
    tokio::spawn(async move {
        let ctrl_c = tokio::signal::ctrl_c();
        #[cfg(unix)]
        {
            let mut term =
                match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
                    Ok(s) => s,
                    Err(_) => {
                        let _ = ctrl_c.await;
                        let _ = tx.send(true);
                        return;
                    }
                };
            tokio::select! {
                _ = ctrl_c => {}
                _ = term.recv() => {}
            }
        }
        #[cfg(not(unix))]
        let _ = ctrl_c.await;
        tracing::info!("shutting down: running jobs checkpoint and go back to the queue");
        let _ = tx.send(true);
    });
    rx
}

fn spawn_workers(
    store: &Store,
    cfg: &RunnerConfig,
    n: usize,
    stop: &watch::Receiver<bool>,
) -> Vec<tokio::task::JoinHandle<()>> {
    (0..n)
        .map(|i| {
            let (store, stop) = (store.clone(), stop.clone());
            let cfg = RunnerConfig {
                name: format!("{}-{i}", cfg.name),
                ..cfg.clone()
            };
            tokio::spawn(runner::run(store, cfg, stop))
        })
        .collect()
}

pub async fn serve(args: ServeArgs) -> Result<()> {
    let store = Store::open(&args.database)
        .await
        .with_context(|| format!("opening {}", args.database))?;
    let keys = store.has_keys().await?;
    if !keys && !args.listen.ip().is_loopback() {
        bail!(
            "refusing to listen on {} without API keys: create one with \
             `gage keys create --tenant NAME`, or listen on a loopback address",
            args.listen
        );
    }
    // Read before binding: a bad certificate fails the start, not the first request.
    let tls = match &args.tls {
        Some((cert, key)) => {
            // One crypto provider for the process: ring. rustls now prefers aws-lc-rs (ring
            // offers no post-quantum key exchange), whose C build needs CMake and adds
            // minutes to a cold build; the classical suites serve a training service.
            #[allow(deprecated)]
            let provider = rustls::crypto::ring::default_provider();
            let _ = provider.install_default();
            let config = RustlsConfig::from_pem_file(cert, key)
                .await
                .with_context(|| {
                    format!(
                        "reading the TLS certificate {} and key {}",
                        cert.display(),
                        key.display()
                    )
                })?;
            Some(config)
        }
        None => None,
    };
    let listener = tokio::net::TcpListener::bind(args.listen)
        .await
        .with_context(|| format!("binding {}", args.listen))?;
    let addr = listener.local_addr()?;
    if !keys {
        tracing::warn!("no API keys: serving one open tenant on loopback {addr}");
    }
    let scheme = if tls.is_some() { "https" } else { "http" };
    // Tests and scripts read the bound port from this line.
    println!("listening on {scheme}://{addr}");
    tracing::info!("the web UI is at {scheme}://{addr}/");
    let stop = shutdown_signal();
    let workers = spawn_workers(&store, &args.runner, args.workers, &stop);
    let timeout = Duration::from_secs(args.limits.request_timeout_seconds);
    let app = server::router(server::AppState::new(store, args.limits)?);
    let handle = axum_server::Handle::new();
    let on_stop = handle.clone();
    let mut stop_http = stop.clone();
    tokio::spawn(async move {
        let _ = stop_http.wait_for(|s| *s).await;
        // No new connections; the open ones finish.
        on_stop.graceful_shutdown(None);
    });
    let listener = listener.into_std()?;
    match tls {
        None => {
            with_header_deadline(axum_server::from_tcp(listener)?, timeout)
                .handle(handle)
                .serve(app.into_make_service())
                .await?
        }
        Some(config) => {
            with_header_deadline(axum_server::from_tcp_rustls(listener, config)?, timeout)
                .handle(handle)
                .serve(app.into_make_service())
                .await?
        }
    }
    for w in workers {
        let _ = w.await;
    }
    Ok(())
}

/// A deadline on each request's headers. hyper keeps one (30 s by default) only when it
/// has a timer, which axum-server does not give it: without one, a client trickling its
/// headers holds its connection open forever. Once the headers are in, the router's
/// timeout bounds the body and the handler.
fn with_header_deadline<A>(
    mut server: axum_server::Server<SocketAddr, A>,
    timeout: Duration,
) -> axum_server::Server<SocketAddr, A> {
    server
        .http_builder()
        .http1()
        .timer(hyper_util::rt::TokioTimer::new())
        .header_read_timeout(timeout);
    server
}

pub async fn worker(database: &str, concurrency: usize, runner: RunnerConfig) -> Result<()> {
    let store = Store::open(database)
        .await
        .with_context(|| format!("opening {database}"))?;
    let stop = shutdown_signal();
    for w in spawn_workers(&store, &runner, concurrency.max(1), &stop) {
        let _ = w.await;
    }
    Ok(())
}

/// `gage backup`: a consistent copy of the store at `database` in `file`.
pub async fn backup(database: &str, file: &std::path::Path) -> Result<()> {
    let store = Store::open(database)
        .await
        .with_context(|| format!("opening {database}"))?;
    store.backup_to(file).await?;
    println!("{}", file.display());
    Ok(())
}

/// `gage keys list`: one line per key, never the key itself.
pub async fn list_keys(database: &str) -> Result<()> {
    let store = Store::open(database)
        .await
        .with_context(|| format!("opening {database}"))?;
    let date = |ms: i64| {
        let t = std::time::UNIX_EPOCH + std::time::Duration::from_millis(ms.max(0) as u64);
        httpdate::fmt_http_date(t)
    };
    let maybe = |ms: Option<i64>| ms.map_or("-".to_string(), date);
    println!(
        "{:<14} {:<20} {:<31} {:<31} {:<31} revoked",
        "id", "tenant", "created", "last used", "expires"
    );
    for k in store.list_keys().await? {
        println!(
            "{:<14} {:<20} {:<31} {:<31} {:<31} {}",
            k.id,
            k.tenant,
            date(k.created_at),
            maybe(k.last_used_at),
            maybe(k.expires_at),
            maybe(k.revoked_at)
        );
    }
    Ok(())
}

/// `gage keys revoke ID`.
pub async fn revoke_key(database: &str, id: &str) -> Result<()> {
    let store = Store::open(database)
        .await
        .with_context(|| format!("opening {database}"))?;
    if !store.revoke_key(id).await? {
        bail!("no unrevoked key has the id {id:?} (`gage keys list` shows them)");
    }
    println!("revoked {id}");
    Ok(())
}

pub async fn create_key(database: &str, tenant: &str, expires_in_days: Option<f64>) -> Result<()> {
    if tenant.is_empty() || tenant.len() > 64 {
        bail!("--tenant must be 1 to 64 characters");
    }
    let expires_at = match expires_in_days {
        Some(d) if !(d > 0.0 && d <= 36_500.0) => {
            bail!("--expires-in-days must be above 0 and at most 36500")
        }
        Some(d) => Some(jobs::store::now_ms() + (d * 86_400_000.0) as i64),
        None => None,
    };
    let store = Store::open(database)
        .await
        .with_context(|| format!("opening {database}"))?;
    println!("{}", store.create_expiring_key(tenant, expires_at).await?);
    Ok(())
}

/// `gage keys rotate ID`: prints the new key.
pub async fn rotate_key(database: &str, id: &str, grace_seconds: u64) -> Result<()> {
    let store = Store::open(database)
        .await
        .with_context(|| format!("opening {database}"))?;
    let grace_ms = i64::try_from(grace_seconds.saturating_mul(1000)).unwrap_or(i64::MAX);
    match store.rotate_key(id, grace_ms).await? {
        Some(key) => println!("{key}"),
        None => bail!("no unrevoked key has the id {id:?} (`gage keys list` shows them)"),
    }
    Ok(())
}
