//! The long-running service (`reachsynth serve`, `reachsynth worker`): HTTP/JSON API
//! ([`api`]), worker pool with leased claims ([`jobs`]), store on SQLite or PostgreSQL
//! ([`store`]), job bodies ([`submission`]), settings ([`config`]).

pub mod answers;
pub mod api;
pub mod auth;
pub mod automaton;
pub mod config;
pub mod console;
pub mod gate;
pub mod http;
pub mod job_api;
pub mod jobs;
pub mod library_api;
pub mod loadtest;
pub mod metrics;
pub mod plan_api;
pub mod plot_api;
pub mod primitive_api;
pub mod queries;
pub mod queue_bench;
pub mod scratch;
pub mod store;
pub mod submission;
pub mod token_api;

use std::sync::Arc;
use std::time::Duration;

use tracing::info;

/// Why `serve` or `worker` could not start or stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum ServiceError {
    /// The data directory or its lock.
    #[error("{0}")]
    DataDir(#[from] store::DataDirError),
    /// The database could not be opened (`location`: the redacted URL or the directory).
    #[error("database {location}: {source}")]
    Database {
        location: String,
        source: sqlx::Error,
    },
    /// Taking back the jobs of dead processes failed.
    #[error("taking back expired jobs: {0}")]
    TakeBack(sqlx::Error),
    /// The primitive graph could not be loaded.
    #[error("loading the primitive graph: {0}")]
    LoadGraph(automaton::GraphError),
    /// A library document given with `--import` could not be read or imported.
    #[error("{}: {message}", path.display())]
    Import {
        path: std::path::PathBuf,
        message: String,
    },
    /// The listen address could not be bound.
    #[error("listen on {address}: {source}")]
    Listen {
        address: String,
        source: std::io::Error,
    },
    /// Closing the database at the end failed.
    #[error("closing the database: {0}")]
    Close(sqlx::Error),
    /// `reachsynth worker` with no worker threads.
    #[error("reachsynth worker needs at least one worker thread (--workers N)")]
    NoWorkers,
}

/// Opens the store the settings name: the SQLite file under `data_dir` (shared with the other
/// processes of this machine that use it, and locked against `reachsynth restore`) or the
/// PostgreSQL database of `database_url`.
pub async fn open_store(
    config: &config::Config,
) -> Result<(Option<store::DataDirLock>, store::Store), ServiceError> {
    let url = config.database_url();
    let postgres = url.and_then(store::Backend::of_url) == Some(store::Backend::Postgres);
    let lock = if postgres {
        None
    } else {
        Some(store::DataDirLock::acquire_shared(&config.data_dir)?)
    };
    let store = store::Store::connect(url, &config.data_dir, config.database_max_connections)
        .await
        .map_err(|source| ServiceError::Database {
            location: match url {
                Some(u) if postgres => store::redacted_url(u),
                _ => format!("in {}", config.data_dir.display()),
            },
            source,
        })?;
    Ok((lock, store))
}

/// Runs the service until Ctrl-C / SIGTERM: opens the store, takes back jobs whose lease ended
/// (a dead process's), loads the primitive graph, imports the library documents `imports`,
/// starts the workers (none with `workers = 0`: the API only), serves the API. Prints
/// `listening on ADDR` to stderr once bound. On a stop it drains the workers
/// (`shutdown_grace_seconds`).
pub async fn serve(
    config: config::Config,
    imports: &[std::path::PathBuf],
) -> Result<(), ServiceError> {
    let (_lock, store) = open_store(&config).await?;
    jobs::take_back_expired(&store, config.max_attempts)
        .await
        .map_err(ServiceError::TakeBack)?;
    let automaton = Arc::new(
        automaton::Registry::load(&store)
            .await
            .map_err(ServiceError::LoadGraph)?,
    );
    info!(primitives = automaton.len(), "primitive graph loaded");
    for path in imports {
        let import_error = |message: String| ServiceError::Import {
            path: path.clone(),
            message,
        };
        let text = std::fs::read(path).map_err(|e| import_error(e.to_string()))?;
        let (store, registry) = (store.clone(), Arc::clone(&automaton));
        let handle = tokio::runtime::Handle::current();
        let record = tokio::task::spawn_blocking(move || {
            let value = crate::input::parse_value(&text).map_err(|e| e.to_string())?;
            automaton::import_library(&store, &handle, &registry, value, None)
                .map_err(|e| e.to_string())
        })
        .await
        .map_err(|e| import_error(e.to_string()))?
        .map_err(import_error)?;
        eprintln!("imported {} as library {}", path.display(), record.id);
        info!(
            library = record.id.as_str(),
            primitives = record.primitives,
            "library imported"
        );
    }
    let metrics = Arc::new(metrics::Metrics::default());
    let pool = jobs::WorkerPool::new(
        store.clone(),
        tokio::runtime::Handle::current(),
        config.pool_settings(),
        Arc::clone(&metrics),
        Arc::clone(&automaton),
    );
    let workers = config.worker_count();
    let threads = pool.start(workers, config.express_workers);
    let limits = config.http_limits();
    let mode = config.auth_mode();
    let app = api::router(
        api::AppState {
            store: store.clone(),
            pool: Arc::clone(&pool),
            metrics,
            caches: Default::default(),
            automaton,
            gate: Arc::new(gate::Gate::new(mode, &limits, config.default_quotas())),
        },
        &limits,
    );
    let listen_error = |source| ServiceError::Listen {
        address: config.listen.clone(),
        source,
    };
    let listener = tokio::net::TcpListener::bind(&config.listen)
        .await
        .map_err(listen_error)?;
    let addr = listener.local_addr().map_err(listen_error)?;
    announce_access(&store, mode, &config.listen).await;
    eprintln!("listening on {addr}");
    info!(%addr, workers, worker_id = pool.worker_id(), backend = store.backend().name(), auth = mode.as_str(), "serving");
    http::serve_connections(listener, app, limits, shutdown_signal()).await;
    info!("shutting down");
    stop_workers(&pool, threads, &config).await;
    store.close().await.map_err(ServiceError::Close)?;
    info!("stopped");
    Ok(())
}

/// The one start-up line about access control: a warning when the API is open on a network
/// address, a hint when tokens are required and none is usable.
async fn announce_access(store: &store::Store, mode: auth::AuthMode, listen: &str) {
    match mode {
        auth::AuthMode::None if !auth::is_loopback(listen) => {
            tracing::warn!(
                listen,
                "auth = \"none\" on a network address: anyone who reaches {listen} may submit, \
                 read, cancel and delete everything"
            );
        }
        auth::AuthMode::None => {}
        auth::AuthMode::Tokens => match store.has_usable_token(store::now_ms()).await {
            Ok(true) => info!("auth = \"tokens\": requests need a bearer token"),
            Ok(false) => tracing::warn!(
                "auth = \"tokens\" and no usable token exists: make one with \
                 `reachsynth token create --name NAME --role admin`"
            ),
            Err(e) => tracing::warn!(error = %e, "reading the tokens"),
        },
    }
}

/// `reachsynth worker`: runs `workers` worker threads (at least one) against the store, with
/// no HTTP, until Ctrl-C / SIGTERM; then stops claiming, lets running jobs finish for up to
/// `shutdown_grace_seconds` and hands the rest back. Prints `worker ID started` to stderr once
/// it claims.
pub async fn work(config: config::Config) -> Result<(), ServiceError> {
    let workers = config.worker_count();
    if workers == 0 {
        return Err(ServiceError::NoWorkers);
    }
    let (_lock, store) = open_store(&config).await?;
    let automaton = Arc::new(
        automaton::Registry::load(&store)
            .await
            .map_err(ServiceError::LoadGraph)?,
    );
    let pool = jobs::WorkerPool::new(
        store.clone(),
        tokio::runtime::Handle::current(),
        config.pool_settings(),
        Arc::new(metrics::Metrics::default()),
        automaton,
    );
    let threads = pool.start(workers, config.express_workers);
    eprintln!("worker {} started", pool.worker_id());
    info!(
        workers,
        worker_id = pool.worker_id(),
        backend = store.backend().name(),
        "working"
    );
    shutdown_signal().await;
    info!("stopping");
    stop_workers(&pool, threads, &config).await;
    store.close().await.map_err(ServiceError::Close)?;
    info!("stopped");
    Ok(())
}

/// Drains the pool (`shutdown_grace_seconds`) and joins its threads.
async fn stop_workers(
    pool: &Arc<jobs::WorkerPool>,
    threads: Vec<std::thread::JoinHandle<()>>,
    config: &config::Config,
) {
    let pool = Arc::clone(pool);
    let grace = Duration::from_secs_f64(config.shutdown_grace_seconds);
    let _ = tokio::task::spawn_blocking(move || {
        let handed_back = pool.drain(grace);
        if handed_back > 0 {
            info!(jobs = handed_back, "running jobs handed back to the queue");
        }
        for t in threads {
            let _ = t.join();
        }
    })
    .await;
}

async fn shutdown_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        if let Ok(mut s) = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
        {
            s.recv().await;
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        _ = ctrl_c => {},
        _ = term => {},
    }
}
