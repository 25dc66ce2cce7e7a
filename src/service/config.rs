//! Service settings: embedded `config/default.toml` < `--config FILE` < `REACHSYNTH_*`
//! environment variables < command-line flags.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

/// Every setting of `reachsynth serve` (documented in `config/default.toml`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    pub listen: String,
    pub data_dir: PathBuf,
    pub workers: usize,
    pub job_time_limit_seconds: f64,
    pub max_attempts: u32,
    pub max_body_bytes: usize,
    pub log_format: String,
    pub log_level: String,
}

/// The embedded defaults.
pub const DEFAULT_TOML: &str = include_str!("../../config/default.toml");

/// A partial configuration (a file, the environment, or flags).
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Overrides {
    pub listen: Option<String>,
    pub data_dir: Option<PathBuf>,
    pub workers: Option<usize>,
    pub job_time_limit_seconds: Option<f64>,
    pub max_attempts: Option<u32>,
    pub max_body_bytes: Option<usize>,
    pub log_format: Option<String>,
    pub log_level: Option<String>,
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
            workers,
            job_time_limit_seconds,
            max_attempts,
            max_body_bytes,
            log_format,
            log_level
        );
    }

    /// Defaults, then `file`, then the environment (`vars`), then `flags`.
    pub fn load(
        file: Option<&str>,
        vars: impl Iterator<Item = (String, String)>,
        flags: Overrides,
    ) -> Result<Config, String> {
        let mut c = Config::defaults();
        if let Some(text) = file {
            let o: Overrides = toml::from_str(text).map_err(|e| format!("config file: {e}"))?;
            c.apply(o);
        }
        let mut env = toml::Table::new();
        for (k, v) in vars {
            let Some(name) = k.strip_prefix("REACHSYNTH_") else {
                continue;
            };
            let name = name.to_ascii_lowercase();
            let value = match name.as_str() {
                "workers" | "max_attempts" | "max_body_bytes" => toml::Value::Integer(
                    v.parse()
                        .map_err(|_| format!("{k}: expected an integer, got {v:?}"))?,
                ),
                "job_time_limit_seconds" => toml::Value::Float(
                    v.parse()
                        .map_err(|_| format!("{k}: expected a number, got {v:?}"))?,
                ),
                _ => toml::Value::String(v),
            };
            env.insert(name, value);
        }
        let o: Overrides = env.try_into().map_err(|e| format!("environment: {e}"))?;
        c.apply(o);
        c.apply(flags);
        c.validate()?;
        Ok(c)
    }

    pub fn validate(&self) -> Result<(), String> {
        if self.job_time_limit_seconds.is_nan() || self.job_time_limit_seconds <= 0.0 {
            return Err("job_time_limit_seconds must be positive".into());
        }
        if self.max_attempts == 0 {
            return Err("max_attempts must be ≥ 1".into());
        }
        if self.max_body_bytes < 1024 {
            return Err("max_body_bytes must be ≥ 1024".into());
        }
        if !matches!(self.log_format.as_str(), "human" | "json") {
            return Err(format!(
                "log_format: \"human\" or \"json\", got {:?}",
                self.log_format
            ));
        }
        Ok(())
    }

    /// Worker threads: `workers`, or cores − 1 (at least 1) when 0.
    pub fn worker_count(&self) -> usize {
        if self.workers > 0 {
            return self.workers;
        }
        std::thread::available_parallelism()
            .map(|n| n.get().saturating_sub(1))
            .unwrap_or(1)
            .max(1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
            ("127.0.0.1:9", 5, "json")
        );
        let e = Config::load(Some("bogus = 1"), std::iter::empty(), Overrides::default());
        assert!(e.unwrap_err().contains("bogus"));
        let e = Config::load(
            None,
            [("REACHSYNTH_WORKERS".to_string(), "many".to_string())].into_iter(),
            Overrides::default(),
        );
        assert!(e.unwrap_err().contains("REACHSYNTH_WORKERS"));
    }
}
