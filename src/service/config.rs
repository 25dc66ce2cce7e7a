//! Service settings: embedded `config/default.toml` < `--config FILE` < `REACHSYNTH_*`
//! environment variables < command-line flags.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

/// Every setting of `reachsynth serve` and `reachsynth worker` (documented in
/// `config/default.toml`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    pub listen: String,
    pub data_dir: PathBuf,
    /// Empty: the SQLite database under `data_dir`; `postgres://…`: a PostgreSQL database.
    pub database_url: String,
    pub database_max_connections: u32,
    pub workers: Workers,
    pub job_time_limit_seconds: f64,
    pub max_attempts: u32,
    pub lease_seconds: f64,
    pub heartbeat_seconds: f64,
    pub shutdown_grace_seconds: f64,
    pub max_body_bytes: usize,
    pub log_format: String,
    pub log_level: String,
    pub auth: super::auth::AuthSetting,
    pub header_read_timeout_seconds: f64,
    pub body_read_timeout_seconds: f64,
    pub idle_timeout_seconds: f64,
    pub max_connections: usize,
    pub max_in_flight_queries: usize,
    pub max_in_flight_changes: usize,
    pub cors_allowed_origins: Vec<String>,
    pub quota_max_queued_jobs: i64,
    pub quota_max_running_jobs: i64,
    pub quota_requests_per_minute: i64,
    pub express_workers: usize,
    pub express_time_limit_seconds: f64,
}

/// Why the settings could not be read or are refused. Every message names the setting, the
/// variable or the source.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigError {
    /// `--config FILE` is not TOML of the settings.
    #[error("config file: {0}")]
    File(toml::de::Error),
    /// The `REACHSYNTH_*` variables do not form valid settings.
    #[error("environment: {0}")]
    Environment(toml::de::Error),
    /// A `REACHSYNTH_*` variable does not parse as its setting's type.
    #[error("{variable}: expected {expected}, got {value:?}")]
    Variable {
        variable: String,
        expected: &'static str,
        value: String,
    },
    /// A setting's value is refused (`setting` names it; the message says why).
    #[error("{message}")]
    Setting { setting: String, message: String },
}

impl ConfigError {
    fn setting(setting: impl Into<String>, message: impl Into<String>) -> ConfigError {
        ConfigError::Setting {
            setting: setting.into(),
            message: message.into(),
        }
    }
}

/// Worker threads of a process: `"auto"` (cores − 1, at least 1) or a count (`0`: none, the
/// process serves the API only).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Workers {
    Auto,
    Count(usize),
}

impl std::str::FromStr for Workers {
    type Err = ConfigError;
    fn from_str(text: &str) -> Result<Workers, ConfigError> {
        if text == "auto" {
            return Ok(Workers::Auto);
        }
        text.parse().map(Workers::Count).map_err(|_| {
            ConfigError::setting(
                "workers",
                format!("expected \"auto\" or a number of threads, got {text:?}"),
            )
        })
    }
}

impl Serialize for Workers {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Workers::Auto => s.serialize_str("auto"),
            Workers::Count(n) => s.serialize_u64(*n as u64),
        }
    }
}

impl<'de> Deserialize<'de> for Workers {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Workers, D::Error> {
        #[derive(Deserialize)]
        #[serde(untagged)]
        enum Raw {
            Count(u64),
            Text(String),
        }
        match Raw::deserialize(d)? {
            Raw::Count(n) => usize::try_from(n)
                .map(Workers::Count)
                .map_err(serde::de::Error::custom),
            Raw::Text(t) => t.parse().map_err(serde::de::Error::custom),
        }
    }
}

/// The TOML value of environment variable `var` (setting `name`), typed like the setting's
/// default in config/default.toml: integers, numbers, comma-separated lists, text; `workers`
/// is a count or `auto`. An unknown name stays text (and is refused as unknown later).
fn env_value(
    defaults: &toml::Table,
    var: &str,
    name: &str,
    v: String,
) -> Result<toml::Value, ConfigError> {
    use toml::Value;
    let bad = |expected: &'static str| ConfigError::Variable {
        variable: var.to_string(),
        expected,
        value: v.clone(),
    };
    Ok(match defaults.get(name) {
        _ if name == "workers" && v == "auto" => Value::String(v),
        _ if name == "workers" => {
            Value::Integer(v.parse().map_err(|_| bad("\"auto\" or an integer"))?)
        }
        Some(Value::Integer(_)) => Value::Integer(v.parse().map_err(|_| bad("an integer"))?),
        Some(Value::Float(_)) => Value::Float(v.parse().map_err(|_| bad("a number"))?),
        Some(Value::Array(_)) => Value::Array(
            v.split(',')
                .map(str::trim)
                .filter(|o| !o.is_empty())
                .map(|o| Value::String(o.to_string()))
                .collect(),
        ),
        _ => Value::String(v),
    })
}

/// The embedded defaults.
pub const DEFAULT_TOML: &str = include_str!("../../config/default.toml");

/// A partial configuration (a file, the environment, or flags).
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Overrides {
    pub listen: Option<String>,
    pub data_dir: Option<PathBuf>,
    pub database_url: Option<String>,
    pub database_max_connections: Option<u32>,
    pub workers: Option<Workers>,
    pub job_time_limit_seconds: Option<f64>,
    pub max_attempts: Option<u32>,
    pub lease_seconds: Option<f64>,
    pub heartbeat_seconds: Option<f64>,
    pub shutdown_grace_seconds: Option<f64>,
    pub max_body_bytes: Option<usize>,
    pub log_format: Option<String>,
    pub log_level: Option<String>,
    pub auth: Option<super::auth::AuthSetting>,
    pub header_read_timeout_seconds: Option<f64>,
    pub body_read_timeout_seconds: Option<f64>,
    pub idle_timeout_seconds: Option<f64>,
    pub max_connections: Option<usize>,
    pub max_in_flight_queries: Option<usize>,
    pub max_in_flight_changes: Option<usize>,
    pub cors_allowed_origins: Option<Vec<String>>,
    pub quota_max_queued_jobs: Option<i64>,
    pub quota_max_running_jobs: Option<i64>,
    pub quota_requests_per_minute: Option<i64>,
    pub express_workers: Option<usize>,
    pub express_time_limit_seconds: Option<f64>,
}

impl Config {
    pub fn defaults() -> Config {
        toml::from_str(DEFAULT_TOML).expect("config/default.toml is valid")
    }

    fn apply(&mut self, o: Overrides) {
        macro_rules! set {
            ($($f:ident),*) => { $( if let Some(v) = o.$f { self.$f = v; } )* };
        }
        set!(
            listen,
            data_dir,
            database_url,
            database_max_connections,
            workers,
            job_time_limit_seconds,
            max_attempts,
            lease_seconds,
            heartbeat_seconds,
            shutdown_grace_seconds,
            max_body_bytes,
            log_format,
            log_level,
            auth,
            header_read_timeout_seconds,
            body_read_timeout_seconds,
            idle_timeout_seconds,
            max_connections,
            max_in_flight_queries,
            max_in_flight_changes,
            cors_allowed_origins,
            quota_max_queued_jobs,
            quota_max_running_jobs,
            quota_requests_per_minute,
            express_workers,
            express_time_limit_seconds
        );
    }

    /// Defaults, then `file`, then the environment (`vars`), then `flags`.
    pub fn load(
        file: Option<&str>,
        vars: impl Iterator<Item = (String, String)>,
        flags: Overrides,
    ) -> Result<Config, ConfigError> {
        let mut c = Config::defaults();
        if let Some(text) = file {
            let o: Overrides = toml::from_str(text).map_err(ConfigError::File)?;
            c.apply(o);
        }
        let mut env = toml::Table::new();
        let defaults: toml::Table =
            toml::from_str(DEFAULT_TOML).expect("config/default.toml is valid");
        for (k, v) in vars {
            let Some(name) = k.strip_prefix("REACHSYNTH_") else {
                continue;
            };
            // `REACHSYNTH_TEST_*` configure the test suites, not the service.
            if name.starts_with("TEST_") {
                continue;
            }
            let name = name.to_ascii_lowercase();
            let value = env_value(&defaults, &k, &name, v)?;
            env.insert(name, value);
        }
        let o: Overrides = env.try_into().map_err(ConfigError::Environment)?;
        c.apply(o);
        c.apply(flags);
        c.validate()?;
        Ok(c)
    }

    pub fn validate(&self) -> Result<(), ConfigError> {
        if self.job_time_limit_seconds.is_nan() || self.job_time_limit_seconds <= 0.0 {
            return Err(ConfigError::setting(
                "job_time_limit_seconds",
                "job_time_limit_seconds must be positive",
            ));
        }
        if self.max_attempts == 0 {
            return Err(ConfigError::setting(
                "max_attempts",
                "max_attempts must be ≥ 1",
            ));
        }
        let positive = |x: f64| x.is_finite() && x > 0.0;
        if !positive(self.heartbeat_seconds) {
            return Err(ConfigError::setting(
                "heartbeat_seconds",
                "heartbeat_seconds must be positive",
            ));
        }
        if !(self.lease_seconds.is_finite() && self.lease_seconds >= 3.0 * self.heartbeat_seconds) {
            return Err(ConfigError::setting(
                "lease_seconds",
                format!(
                    "lease_seconds ({}) must be at least 3 × heartbeat_seconds ({}): a lease must \
                 outlive a missed heartbeat or two",
                    self.lease_seconds, self.heartbeat_seconds
                ),
            ));
        }
        if !(self.shutdown_grace_seconds.is_finite() && self.shutdown_grace_seconds >= 0.0) {
            return Err(ConfigError::setting(
                "shutdown_grace_seconds",
                "shutdown_grace_seconds must be ≥ 0",
            ));
        }
        if self.database_max_connections == 0 {
            return Err(ConfigError::setting(
                "database_max_connections",
                "database_max_connections must be ≥ 1",
            ));
        }
        match super::store::Backend::of_url(&self.database_url) {
            _ if self.database_url.is_empty() => {}
            Some(super::store::Backend::Postgres) => {}
            Some(super::store::Backend::Sqlite) => {
                let path = self.database_url.trim_start_matches("sqlite:");
                if !path.trim_start_matches("//").is_empty() {
                    return Err(ConfigError::setting(
                        "database_url",
                        format!(
                            "database_url {:?}: the SQLite database is always data_dir/{}; leave \
                         database_url empty (or \"sqlite:\") and set data_dir",
                            self.database_url,
                            super::store::DATABASE_FILE
                        ),
                    ));
                }
            }
            None => {
                return Err(ConfigError::setting(
                    "database_url",
                    format!(
                        "database_url: expected empty, \"sqlite:\" or postgres://…, got {:?}",
                        super::store::redacted_url(&self.database_url)
                    ),
                ));
            }
        }
        if self.max_body_bytes < 1024 {
            return Err(ConfigError::setting(
                "max_body_bytes",
                "max_body_bytes must be ≥ 1024",
            ));
        }
        for (name, v) in [
            (
                "header_read_timeout_seconds",
                self.header_read_timeout_seconds,
            ),
            ("body_read_timeout_seconds", self.body_read_timeout_seconds),
            ("idle_timeout_seconds", self.idle_timeout_seconds),
            (
                "express_time_limit_seconds",
                self.express_time_limit_seconds,
            ),
        ] {
            if !(positive(v) && v <= 86_400.0) {
                return Err(ConfigError::setting(
                    name,
                    format!("{name} must be positive and at most a day, got {v}"),
                ));
            }
        }
        for (name, v) in [
            ("max_connections", self.max_connections),
            ("max_in_flight_queries", self.max_in_flight_queries),
            ("max_in_flight_changes", self.max_in_flight_changes),
        ] {
            if v == 0 {
                return Err(ConfigError::setting(name, format!("{name} must be ≥ 1")));
            }
        }
        for (name, v, zero_ok) in [
            ("quota_max_queued_jobs", self.quota_max_queued_jobs, false),
            ("quota_max_running_jobs", self.quota_max_running_jobs, true),
            (
                "quota_requests_per_minute",
                self.quota_requests_per_minute,
                false,
            ),
        ] {
            let low = if zero_ok { 0 } else { 1 };
            if !(low..=1_000_000_000).contains(&v) {
                return Err(ConfigError::setting(
                    name,
                    format!("{name} must be between {low} and 10^9, got {v}"),
                ));
            }
        }
        for origin in &self.cors_allowed_origins {
            let ok = origin == "*"
                || ((origin.starts_with("http://") || origin.starts_with("https://"))
                    && !origin.ends_with('/')
                    && origin.parse::<axum::http::HeaderValue>().is_ok());
            if !ok {
                return Err(ConfigError::setting(
                    "cors_allowed_origins",
                    format!(
                        "cors_allowed_origins: {origin:?} is not an origin (scheme://host[:port], \
                     no path) or \"*\""
                    ),
                ));
            }
        }
        if !matches!(self.log_format.as_str(), "human" | "json") {
            return Err(ConfigError::setting(
                "log_format",
                format!(
                    "log_format: \"human\" or \"json\", got {:?}",
                    self.log_format
                ),
            ));
        }
        Ok(())
    }

    /// Worker threads: `workers`, or cores − 1 (at least 1) for `"auto"`.
    pub fn worker_count(&self) -> usize {
        match self.workers {
            Workers::Count(n) => n,
            Workers::Auto => std::thread::available_parallelism()
                .map(|n| n.get().saturating_sub(1))
                .unwrap_or(1)
                .max(1),
        }
    }

    /// Whether requests need tokens (`auth`, with `"auto"` resolved by the listen address).
    pub fn auth_mode(&self) -> super::auth::AuthMode {
        self.auth.mode_for(&self.listen)
    }

    /// The HTTP server's timeouts and limits.
    pub fn http_limits(&self) -> super::http::HttpLimits {
        use std::time::Duration;
        super::http::HttpLimits {
            header_read_timeout: Duration::from_secs_f64(self.header_read_timeout_seconds),
            body_read_timeout: Duration::from_secs_f64(self.body_read_timeout_seconds),
            idle_timeout: Duration::from_secs_f64(self.idle_timeout_seconds),
            max_connections: self.max_connections,
            max_in_flight_queries: self.max_in_flight_queries,
            max_in_flight_changes: self.max_in_flight_changes,
            max_body_bytes: self.max_body_bytes,
            cors_allowed_origins: self.cors_allowed_origins.clone(),
        }
    }

    /// `database_url`, `None` when empty (the SQLite file under `data_dir`).
    pub fn database_url(&self) -> Option<&str> {
        (!self.database_url.is_empty()).then_some(self.database_url.as_str())
    }

    /// The worker pool's leases, limits and retries.
    pub fn pool_settings(&self) -> super::jobs::PoolSettings {
        use std::time::Duration;
        super::jobs::PoolSettings {
            time_limit: Duration::from_secs_f64(self.job_time_limit_seconds),
            lease: Duration::from_secs_f64(self.lease_seconds),
            heartbeat: Duration::from_secs_f64(self.heartbeat_seconds),
            max_attempts: self.max_attempts,
            max_running_jobs_per_owner: (self.quota_max_running_jobs > 0)
                .then_some(self.quota_max_running_jobs),
            express_time_limit: Duration::from_secs_f64(self.express_time_limit_seconds),
        }
    }

    /// The quotas of tokens that set none of their own.
    pub fn default_quotas(&self) -> super::gate::DefaultQuotas {
        super::gate::DefaultQuotas {
            max_queued_jobs: self.quota_max_queued_jobs,
            requests_per_minute: self.quota_requests_per_minute,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every setting of config/default.toml can be given as an environment variable, in the
    /// form of its default (lists comma-separated).
    #[test]
    fn every_setting_reads_from_the_environment() {
        let defaults: toml::Table = toml::from_str(DEFAULT_TOML).unwrap();
        let vars: Vec<(String, String)> = defaults
            .iter()
            .map(|(k, v)| {
                let text = match v {
                    toml::Value::String(s) => s.clone(),
                    toml::Value::Array(a) => a
                        .iter()
                        .map(|x| x.as_str().unwrap().to_string())
                        .collect::<Vec<_>>()
                        .join(","),
                    other => other.to_string(),
                };
                (format!("REACHSYNTH_{}", k.to_ascii_uppercase()), text)
            })
            .collect();
        assert!(vars.len() >= 26, "{vars:?}");
        let c = Config::load(None, vars.into_iter(), Overrides::default()).unwrap();
        assert_eq!(c, Config::defaults());
        let c = Config::load(
            None,
            [
                ("REACHSYNTH_EXPRESS_WORKERS".to_string(), "3".to_string()),
                (
                    "REACHSYNTH_CORS_ALLOWED_ORIGINS".to_string(),
                    "https://a.example, https://b.example:8443".to_string(),
                ),
                ("REACHSYNTH_AUTH".to_string(), "tokens".to_string()),
            ]
            .into_iter(),
            Overrides::default(),
        )
        .unwrap();
        assert_eq!(c.express_workers, 3);
        assert_eq!(
            c.cors_allowed_origins,
            ["https://a.example", "https://b.example:8443"]
        );
        assert_eq!(c.auth_mode(), super::super::auth::AuthMode::Tokens);
        let e = Config::load(
            None,
            [(
                "REACHSYNTH_CORS_ALLOWED_ORIGINS".to_string(),
                "example.org".to_string(),
            )]
            .into_iter(),
            Overrides::default(),
        );
        assert!(
            matches!(e, Err(ConfigError::Setting { ref setting, .. }) if setting == "cors_allowed_origins"),
            "{e:?}"
        );
    }

    #[test]
    fn precedence_file_env_flags() {
        let c = Config::defaults();
        assert_eq!(c.listen, "127.0.0.1:8080");
        assert_eq!(c.max_attempts, 3);
        let c = Config::load(
            Some("listen = \"0.0.0.0:1\"\nworkers = 2"),
            [
                ("REACHSYNTH_WORKERS".to_string(), "5".to_string()),
                ("REACHSYNTH_LOG_FORMAT".to_string(), "json".to_string()),
                ("PATH".to_string(), "/bin".to_string()),
                (
                    "REACHSYNTH_TEST_DATABASE".to_string(),
                    "postgres".to_string(),
                ),
            ]
            .into_iter(),
            Overrides {
                listen: Some("127.0.0.1:9".into()),
                ..Overrides::default()
            },
        )
        .unwrap();
        assert_eq!(
            (c.listen.as_str(), c.workers, c.log_format.as_str()),
            ("127.0.0.1:9", Workers::Count(5), "json")
        );
        assert_eq!(Config::defaults().workers, Workers::Auto);
        let c = Config::load(
            Some("workers = 0\nlease_seconds = 6.0\nheartbeat_seconds = 2.0"),
            [(
                "REACHSYNTH_DATABASE_URL".to_string(),
                "postgres://u:secret@db:5432/r".to_string(),
            )]
            .into_iter(),
            Overrides::default(),
        )
        .unwrap();
        assert_eq!(c.workers, Workers::Count(0));
        assert_eq!(c.worker_count(), 0);
        assert_eq!(c.database_url(), Some("postgres://u:secret@db:5432/r"));
        let e = Config::load(
            Some("lease_seconds = 2.0\nheartbeat_seconds = 1.0"),
            std::iter::empty(),
            Overrides::default(),
        );
        assert!(
            matches!(e, Err(ConfigError::Setting { ref setting, .. }) if setting == "lease_seconds"),
            "{e:?}"
        );
        let e = Config::load(
            None,
            [(
                "REACHSYNTH_DATABASE_URL".to_string(),
                "mysql://u:secret@db/r".to_string(),
            )]
            .into_iter(),
            Overrides::default(),
        );
        let e = e.unwrap_err();
        assert!(matches!(&e, ConfigError::Setting { setting, .. } if setting == "database_url"));
        let e = e.to_string();
        assert!(e.contains("database_url") && !e.contains("secret"), "{e}");
        let e = Config::load(
            Some("workers = \"many\""),
            std::iter::empty(),
            Overrides::default(),
        );
        assert!(matches!(&e, Err(ConfigError::File(_))), "{e:?}");
        assert!(e.unwrap_err().to_string().contains("auto"));
        let e = Config::load(Some("bogus = 1"), std::iter::empty(), Overrides::default());
        assert!(e.unwrap_err().to_string().contains("bogus"));
        let e = Config::load(
            None,
            [("REACHSYNTH_WORKERS".to_string(), "many".to_string())].into_iter(),
            Overrides::default(),
        );
        assert_eq!(
            e.unwrap_err().to_string(),
            "REACHSYNTH_WORKERS: expected \"auto\" or an integer, got \"many\""
        );
    }
}
