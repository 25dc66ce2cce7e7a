//! The long-running service (`reachsynth serve`): HTTP/JSON API ([`api`]), worker pool
//! ([`jobs`]), SQLite store ([`store`]), job bodies ([`submission`]), settings ([`config`]).

pub mod api;
pub mod automaton;
pub mod config;
pub mod http;
pub mod jobs;
pub mod library_api;
pub mod loadtest;
pub mod metrics;
pub mod plan_api;
pub mod queries;
pub mod store;
pub mod submission;

use std::sync::Arc;
use std::time::Duration;

use tracing::info;

/// Runs the service until Ctrl-C / SIGTERM: opens the store, re-queues jobs of a dead process,
/// loads the primitive graph, imports the library documents `imports`, starts the workers,
/// serves the API. Prints `listening on ADDR` to stderr once bound.
pub async fn serve(config: config::Config, imports: &[std::path::PathBuf]) -> Result<(), String> {
    let _lock = store::DataDirLock::acquire(&config.data_dir)?;
    let store = store::Store::open(&config.data_dir)
        .await
        .map_err(|e| format!("database in {}: {e}", config.data_dir.display()))?;
    let (requeued, failed) = store
        .recover(config.max_attempts)
        .await
        .map_err(|e| format!("recovery: {e}"))?;
    if requeued + failed > 0 {
        info!(requeued, failed, "recovered jobs of a previous process");
    }
    let automaton = Arc::new(
        automaton::Registry::load(&store)
            .await
            .map_err(|e| format!("loading the primitive graph: {e}"))?,
    );
    info!(primitives = automaton.len(), "primitive graph loaded");
    for path in imports {
        let text = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
        let (store, registry) = (store.clone(), Arc::clone(&automaton));
        let handle = tokio::runtime::Handle::current();
        let record = tokio::task::spawn_blocking(move || {
            let value = crate::input::parse_value(&text).map_err(|e| e.to_string())?;
            automaton::import_library(&store, &handle, &registry, value).map_err(|e| e.to_string())
        })
        .await
        .map_err(|e| e.to_string())?
        .map_err(|e| format!("{}: {e}", path.display()))?;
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
        Duration::from_secs_f64(config.job_time_limit_seconds),
        Arc::clone(&metrics),
        Arc::clone(&automaton),
    );
    let workers = config.worker_count();
    let threads = pool.start(workers);
    let app = api::router(
        api::AppState {
            store: store.clone(),
            pool: Arc::clone(&pool),
            metrics,
            caches: Default::default(),
            automaton,
        },
        config.max_body_bytes,
    );
    let listener = tokio::net::TcpListener::bind(&config.listen)
        .await
        .map_err(|e| format!("listen on {}: {e}", config.listen))?;
    let addr = listener.local_addr().map_err(|e| e.to_string())?;
    eprintln!("listening on {addr}");
    info!(%addr, workers, data_dir = %config.data_dir.display(), "serving");
    axum::serve(http::JsonErrorListener(listener), app)
        .with_graceful_shutdown(shutdown_signal())
        .await
        .map_err(|e| e.to_string())?;
    info!("shutting down");
    pool.stop();
    let _ = tokio::task::spawn_blocking(move || {
        for t in threads {
            let _ = t.join();
        }
    })
    .await;
    store
        .close()
        .await
        .map_err(|e| format!("checkpoint of {}: {e}", config.data_dir.display()))?;
    info!("stopped");
    Ok(())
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
