//! The commands that need the `service` feature: `serve`, `worker`, `backup`, `restore`,
//! `token`, `openapi`, `bench service`, `bench queue`. Built without it, each says so. Their
//! errors are the service layer's messages (`CliError::Failed` in `cli::run`).

#[cfg(feature = "service")]
mod imp {
    use std::path::PathBuf;

    use crate::cli::Context;
    use crate::cli::args::StoreArgs;

    pub fn serve(
        store: StoreArgs,
        listen: Option<String>,
        workers: Option<String>,
        imports: Vec<PathBuf>,
    ) -> Result<String, String> {
        let workers = parse_workers(workers)?;
        let cfg = settings(
            &store.config,
            crate::service::config::Overrides {
                listen,
                data_dir: store.data_dir,
                database_url: store.database_url,
                workers,
                ..Default::default()
            },
        )?;
        init_logging(&cfg)?;
        run_service(crate::service::serve(cfg, &imports))
    }

    pub fn worker(
        store: StoreArgs,
        workers: Option<String>,
        grace: Option<f64>,
    ) -> Result<String, String> {
        let workers = parse_workers(workers)?;
        let cfg = settings(
            &store.config,
            crate::service::config::Overrides {
                data_dir: store.data_dir,
                database_url: store.database_url,
                workers,
                shutdown_grace_seconds: grace,
                ..Default::default()
            },
        )?;
        init_logging(&cfg)?;
        run_service(crate::service::work(cfg))
    }

    /// `reachsynth token create|list|revoke` against the configured database.
    pub fn token(action: crate::cli::args::TokenCommand) -> Result<String, String> {
        use crate::cli::args::TokenCommand;
        use crate::service::store::{Role, TokenQuotas};
        let store_args = match &action {
            TokenCommand::Create { store, .. }
            | TokenCommand::List { store }
            | TokenCommand::Revoke { store, .. } => store,
        };
        let cfg = settings(
            &store_args.config,
            crate::service::config::Overrides {
                data_dir: store_args.data_dir.clone(),
                database_url: store_args.database_url.clone(),
                ..Default::default()
            },
        )?;
        let tokens = async move {
            let (_lock, store) = crate::service::open_store(&cfg).await?;
            let out = match action {
                TokenCommand::Create {
                    name,
                    role,
                    expires,
                    max_queued_jobs,
                    max_running_jobs,
                    requests_per_minute,
                    ..
                } => {
                    let role = Role::parse(&role)
                        .ok_or_else(|| format!("--role: read, submit or admin, got {role:?}"))?;
                    let now = crate::service::store::now_ms();
                    let expires_at_ms = expires
                        .as_deref()
                        .map(|e| crate::service::auth::parse_expiry(e, now))
                        .transpose()
                        .map_err(|e| format!("--expires: {e}"))?;
                    let quotas = TokenQuotas {
                        max_queued_jobs,
                        max_running_jobs,
                        requests_per_minute,
                    };
                    let (record, bearer) = crate::service::auth::issue_token(
                        &store,
                        &name,
                        role,
                        expires_at_ms,
                        quotas,
                    )
                    .await?;
                    eprintln!(
                        "token {} for {} ({}, expires {}); it is shown only now",
                        record.id,
                        record.name,
                        record.role,
                        record.expires_at.as_deref().unwrap_or("never")
                    );
                    bearer
                }
                TokenCommand::List { .. } => {
                    let list = store.tokens().await.map_err(|e| e.to_string())?;
                    serde_json::to_string_pretty(&list).expect("tokens serialize")
                }
                TokenCommand::Revoke { id_or_name, .. } => {
                    let revoked = store
                        .revoke_tokens(&id_or_name)
                        .await
                        .map_err(|e| e.to_string())?;
                    if revoked.is_empty() {
                        return Err(format!("no token has the id or name {id_or_name:?}"));
                    }
                    serde_json::to_string_pretty(&revoked).expect("tokens serialize")
                }
            };
            store.close().await.map_err(|e| e.to_string())?;
            Ok::<String, String>(out)
        };
        block_on(tokens)?
    }

    /// `--workers`: `auto` or a number.
    fn parse_workers(
        workers: Option<String>,
    ) -> Result<Option<crate::service::config::Workers>, String> {
        workers
            .map(|w| w.parse().map_err(|e| format!("--workers: {e}")))
            .transpose()
    }

    /// Runs a long-lived service future on a multi-threaded runtime.
    fn run_service(
        f: impl std::future::Future<Output = Result<(), String>>,
    ) -> Result<String, String> {
        tokio::runtime::Builder::new_multi_thread()
            .enable_all()
            .build()
            .map_err(|e| e.to_string())?
            .block_on(f)?;
        Ok(String::new())
    }

    /// The settings as `serve` resolves them (config/default.toml, `--config`, REACHSYNTH_*,
    /// flags).
    fn settings(
        config: &Option<PathBuf>,
        overrides: crate::service::config::Overrides,
    ) -> Result<crate::service::config::Config, String> {
        let file = match config {
            Some(p) => {
                Some(std::fs::read_to_string(p).map_err(|e| format!("{}: {e}", p.display()))?)
            }
            None => None,
        };
        crate::service::config::Config::load(file.as_deref(), std::env::vars(), overrides)
    }

    /// The settings with only `data_dir` overridden (backup, restore).
    fn data_dir_settings(
        config: &Option<PathBuf>,
        data_dir: Option<PathBuf>,
    ) -> Result<crate::service::config::Config, String> {
        settings(
            config,
            crate::service::config::Overrides {
                data_dir,
                ..Default::default()
            },
        )
    }

    fn block_on<T>(f: impl std::future::Future<Output = T>) -> Result<T, String> {
        Ok(tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .map_err(|e| e.to_string())?
            .block_on(f))
    }

    fn summary(verb: &str, s: &crate::service::store::BackupSummary) -> String {
        format!(
            "{verb}: {} jobs, {} primitives, {} reachability results (schema version {}), integrity ok",
            s.jobs, s.primitives, s.reach_results, s.schema_version
        )
    }

    /// Backup and restore copy the SQLite file; a PostgreSQL store has its own tools.
    fn sqlite_only(
        cfg: &crate::service::config::Config,
        verb: &str,
        tool: &str,
    ) -> Result<(), String> {
        use crate::service::store::Backend;
        match cfg.database_url().and_then(Backend::of_url) {
            Some(Backend::Postgres) => Err(format!(
                "reachsynth {verb} copies the SQLite database under data_dir; database_url names \
                 a PostgreSQL database: use {tool}"
            )),
            _ => Ok(()),
        }
    }

    pub fn backup(
        dest: PathBuf,
        config: Option<PathBuf>,
        data_dir: Option<PathBuf>,
    ) -> Result<String, String> {
        let cfg = data_dir_settings(&config, data_dir)?;
        sqlite_only(&cfg, "backup", "pg_dump")?;
        let s = block_on(crate::service::store::Store::backup(&cfg.data_dir, &dest))??;
        Ok(summary(&format!("wrote {}", dest.display()), &s))
    }

    pub fn restore(
        src: PathBuf,
        config: Option<PathBuf>,
        data_dir: Option<PathBuf>,
    ) -> Result<String, String> {
        let cfg = data_dir_settings(&config, data_dir)?;
        sqlite_only(&cfg, "restore", "pg_restore")?;
        let s = block_on(crate::service::store::Store::restore(&src, &cfg.data_dir))??;
        Ok(summary(
            &format!("restored {} into {}", src.display(), cfg.data_dir.display()),
            &s,
        ))
    }

    pub fn openapi() -> Result<String, String> {
        crate::service::api::openapi()
            .to_pretty_json()
            .map_err(|e| e.to_string())
    }

    pub fn bench_queue(ctx: &Context) -> Result<String, String> {
        let admin = std::env::var(crate::service::scratch::TEST_POSTGRES_VAR)
            .unwrap_or_else(|_| "postgres://postgres@127.0.0.1:5432/postgres".into());
        let reachable = block_on(async {
            use sqlx::Connection;
            sqlx::postgres::PgConnection::connect(&admin).await.is_ok()
        })?;
        if !reachable {
            eprintln!(
                "no PostgreSQL at {}: SQLite only",
                crate::service::store::redacted_url(&admin)
            );
        }
        crate::service::queue_bench::run(
            reachable.then_some(admin.as_str()),
            &ctx.progress("bench queue"),
        )
    }

    pub fn bench(ctx: &Context) -> Result<String, String> {
        crate::service::loadtest::run(
            &crate::service::loadtest::LoadSettings {
                primitives: 1000,
                requests: 2000,
                concurrency: 16,
                busy_jobs: 8,
            },
            &ctx.progress("bench service"),
        )
    }

    /// `tracing` to stderr, human-readable or JSON lines, filtered by `log_level`.
    fn init_logging(cfg: &crate::service::config::Config) -> Result<(), String> {
        let filter = tracing_subscriber::EnvFilter::try_new(&cfg.log_level)
            .map_err(|e| format!("log_level: {e}"))?;
        let builder = tracing_subscriber::fmt()
            .with_env_filter(filter)
            .with_writer(std::io::stderr)
            .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()));
        let result = if cfg.log_format == "json" {
            builder.json().try_init()
        } else {
            builder.try_init()
        };
        result.map_err(|e| format!("logging: {e}"))
    }
}

#[cfg(not(feature = "service"))]
mod imp {
    use std::path::PathBuf;

    use crate::cli::Context;

    const MISSING: &str = "this reachsynth was built without the `service` feature";

    pub fn token(_: crate::cli::args::TokenCommand) -> Result<String, String> {
        Err(MISSING.into())
    }

    pub fn worker(
        _: crate::cli::args::StoreArgs,
        _: Option<String>,
        _: Option<f64>,
    ) -> Result<String, String> {
        Err(MISSING.into())
    }

    pub fn serve(
        _: crate::cli::args::StoreArgs,
        _: Option<String>,
        _: Option<String>,
        _: Vec<PathBuf>,
    ) -> Result<String, String> {
        Err(MISSING.into())
    }
    pub fn openapi() -> Result<String, String> {
        Err(MISSING.into())
    }
    pub fn backup(_: PathBuf, _: Option<PathBuf>, _: Option<PathBuf>) -> Result<String, String> {
        Err(MISSING.into())
    }
    pub fn restore(_: PathBuf, _: Option<PathBuf>, _: Option<PathBuf>) -> Result<String, String> {
        Err(MISSING.into())
    }
    pub fn bench(_: &Context) -> Result<String, String> {
        Err(MISSING.into())
    }
    pub fn bench_queue(_: &Context) -> Result<String, String> {
        Err(MISSING.into())
    }
}

pub(super) use imp::*;
