//! The commands that need the `service` feature: `serve`, `worker`, `backup`, `restore`,
//! `token`, `openapi`, `bench service`, `bench queue`. Built without it, each says so. A bad
//! flag or setting is a [`CliError::Usage`], a file a [`CliError::File`], what the service
//! layer reports a [`CliError::Failed`].

#[cfg(feature = "service")]
mod imp {
    use std::path::PathBuf;

    use crate::cli::args::StoreArgs;
    use crate::cli::{CliError, Context};

    pub fn serve(
        store: StoreArgs,
        listen: Option<String>,
        workers: Option<String>,
        imports: Vec<PathBuf>,
    ) -> Result<String, CliError> {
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
    ) -> Result<String, CliError> {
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
    pub fn token(action: crate::cli::args::TokenCommand) -> Result<String, CliError> {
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
            let (_lock, store) = crate::service::open_store(&cfg)
                .await
                .map_err(CliError::failed)?;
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
                    let role = Role::parse(&role).ok_or_else(|| {
                        CliError::Usage(format!("--role: read, submit or admin, got {role:?}"))
                    })?;
                    let now = crate::service::store::now_ms();
                    let expires_at_ms = expires
                        .as_deref()
                        .map(|e| crate::service::auth::parse_expiry(e, now))
                        .transpose()
                        .map_err(|e| CliError::Usage(format!("--expires: {e}")))?;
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
                    .await
                    .map_err(CliError::failed)?;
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
                    let list = store.tokens().await.map_err(CliError::failed)?;
                    serde_json::to_string_pretty(&list).expect("tokens serialize")
                }
                TokenCommand::Revoke { id_or_name, .. } => {
                    let revoked = store
                        .revoke_tokens(&id_or_name)
                        .await
                        .map_err(CliError::failed)?;
                    if revoked.is_empty() {
                        return Err(CliError::Usage(format!(
                            "no token has the id or name {id_or_name:?}"
                        )));
                    }
                    serde_json::to_string_pretty(&revoked).expect("tokens serialize")
                }
            };
            store.close().await.map_err(CliError::failed)?;
            Ok::<String, CliError>(out)
        };
        block_on(tokens)?
    }

    /// `--workers`: `auto` or a number.
    fn parse_workers(
        workers: Option<String>,
    ) -> Result<Option<crate::service::config::Workers>, CliError> {
        workers
            .map(|w| {
                w.parse()
                    .map_err(|e| CliError::Usage(format!("--workers: {e}")))
            })
            .transpose()
    }

    /// Runs a long-lived service future on a multi-threaded runtime.
    fn run_service(
        f: impl std::future::Future<Output = Result<(), crate::service::ServiceError>>,
    ) -> Result<String, CliError> {
        tokio::runtime::Builder::new_multi_thread()
            .enable_all()
            .build()
            .map_err(CliError::failed)?
            .block_on(f)
            .map_err(CliError::failed)?;
        Ok(String::new())
    }

    /// The settings as `serve` resolves them (config/default.toml, `--config`, REACHSYNTH_*,
    /// flags).
    fn settings(
        config: &Option<PathBuf>,
        overrides: crate::service::config::Overrides,
    ) -> Result<crate::service::config::Config, CliError> {
        let file = match config {
            Some(p) => Some(std::fs::read_to_string(p).map_err(|e| CliError::file(p, e))?),
            None => None,
        };
        crate::service::config::Config::load(file.as_deref(), std::env::vars(), overrides)
            .map_err(|e| CliError::Usage(e.to_string()))
    }

    /// The settings with only `data_dir` overridden (backup, restore).
    fn data_dir_settings(
        config: &Option<PathBuf>,
        data_dir: Option<PathBuf>,
    ) -> Result<crate::service::config::Config, CliError> {
        settings(
            config,
            crate::service::config::Overrides {
                data_dir,
                ..Default::default()
            },
        )
    }

    fn block_on<T>(f: impl std::future::Future<Output = T>) -> Result<T, CliError> {
        Ok(tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .map_err(CliError::failed)?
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
    ) -> Result<(), CliError> {
        use crate::service::store::Backend;
        match cfg.database_url().and_then(Backend::of_url) {
            Some(Backend::Postgres) => Err(CliError::Usage(format!(
                "reachsynth {verb} copies the SQLite database under data_dir; database_url names \
                 a PostgreSQL database: use {tool}"
            ))),
            _ => Ok(()),
        }
    }

    pub fn backup(
        dest: PathBuf,
        config: Option<PathBuf>,
        data_dir: Option<PathBuf>,
    ) -> Result<String, CliError> {
        let cfg = data_dir_settings(&config, data_dir)?;
        sqlite_only(&cfg, "backup", "pg_dump")?;
        let s = block_on(crate::service::store::Store::backup(&cfg.data_dir, &dest))?
            .map_err(CliError::failed)?;
        Ok(summary(&format!("wrote {}", dest.display()), &s))
    }

    pub fn restore(
        src: PathBuf,
        config: Option<PathBuf>,
        data_dir: Option<PathBuf>,
    ) -> Result<String, CliError> {
        let cfg = data_dir_settings(&config, data_dir)?;
        sqlite_only(&cfg, "restore", "pg_restore")?;
        let s = block_on(crate::service::store::Store::restore(&src, &cfg.data_dir))?
            .map_err(CliError::failed)?;
        Ok(summary(
            &format!("restored {} into {}", src.display(), cfg.data_dir.display()),
            &s,
        ))
    }

    pub fn openapi() -> Result<String, CliError> {
        crate::service::api::openapi()
            .to_pretty_json()
            .map_err(CliError::failed)
    }

    pub fn bench_queue(ctx: &Context) -> Result<String, CliError> {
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
        .map_err(CliError::Failed)
    }

    pub fn bench(ctx: &Context) -> Result<String, CliError> {
        crate::service::loadtest::run(
            &crate::service::loadtest::LoadSettings {
                primitives: 1000,
                requests: 2000,
                concurrency: 16,
                busy_jobs: 8,
            },
            &ctx.progress("bench service"),
        )
        .map_err(CliError::Failed)
    }

    /// `tracing` to stderr, human-readable or JSON lines, filtered by `log_level`.
    fn init_logging(cfg: &crate::service::config::Config) -> Result<(), CliError> {
        let filter = tracing_subscriber::EnvFilter::try_new(&cfg.log_level)
            .map_err(|e| CliError::Usage(format!("log_level: {e}")))?;
        let builder = tracing_subscriber::fmt()
            .with_env_filter(filter)
            .with_writer(std::io::stderr)
            .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()));
        let result = if cfg.log_format == "json" {
            builder.json().try_init()
        } else {
            builder.try_init()
        };
        result.map_err(|e| CliError::Failed(format!("logging: {e}")))
    }
}

#[cfg(not(feature = "service"))]
mod imp {
    use std::path::PathBuf;

    use crate::cli::{CliError, Context};

    /// What every service command says in a build without the `service` feature.
    fn missing() -> CliError {
        CliError::Usage("this reachsynth was built without the `service` feature".into())
    }

    pub fn token(_: crate::cli::args::TokenCommand) -> Result<String, CliError> {
        Err(missing())
    }

    pub fn worker(
        _: crate::cli::args::StoreArgs,
        _: Option<String>,
        _: Option<f64>,
    ) -> Result<String, CliError> {
        Err(missing())
    }

    pub fn serve(
        _: crate::cli::args::StoreArgs,
        _: Option<String>,
        _: Option<String>,
        _: Vec<PathBuf>,
    ) -> Result<String, CliError> {
        Err(missing())
    }
    pub fn openapi() -> Result<String, CliError> {
        Err(missing())
    }
    pub fn backup(_: PathBuf, _: Option<PathBuf>, _: Option<PathBuf>) -> Result<String, CliError> {
        Err(missing())
    }
    pub fn restore(_: PathBuf, _: Option<PathBuf>, _: Option<PathBuf>) -> Result<String, CliError> {
        Err(missing())
    }
    pub fn bench(_: &Context) -> Result<String, CliError> {
        Err(missing())
    }
    pub fn bench_queue(_: &Context) -> Result<String, CliError> {
        Err(missing())
    }
}

pub(super) use imp::*;
