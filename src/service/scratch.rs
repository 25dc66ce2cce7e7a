//! Throw-away PostgreSQL databases for tests and benchmarks: each is created on a server the
//! caller names and dropped (with its connections) when dropped.
//!
//! The server is `REACHSYNTH_TEST_POSTGRES` (a URL of any database on it, default
//! `postgres://postgres@127.0.0.1:5432/postgres`). [`ScratchDatabase::for_test`] answers `None`,
//! saying so on stderr, when no server answers and the environment variable `CI` is unset, so
//! that `cargo test` passes on a machine without PostgreSQL; under CI a missing server fails.

use sqlx::Connection;
use sqlx::postgres::PgConnection;

/// The variable naming the PostgreSQL server of the tests.
pub const TEST_POSTGRES_VAR: &str = "REACHSYNTH_TEST_POSTGRES";
const DEFAULT_TEST_POSTGRES: &str = "postgres://postgres@127.0.0.1:5432/postgres";

/// A database created for one test or run; dropped with it.
#[derive(Debug)]
pub struct ScratchDatabase {
    /// The URL of the new database.
    pub url: String,
    admin_url: String,
    name: String,
}

/// `url` with its database (the path) replaced by `name`.
fn with_database(url: &str, name: &str) -> String {
    let (base, query) = url
        .split_once('?')
        .map_or((url, None), |(b, q)| (b, Some(q)));
    let scheme_end = base.find("://").map_or(0, |i| i + 3);
    let path_start = base[scheme_end..]
        .find('/')
        .map_or(base.len(), |i| scheme_end + i);
    let mut out = format!("{}/{name}", &base[..path_start]);
    if let Some(q) = query {
        out.push('?');
        out.push_str(q);
    }
    out
}

impl ScratchDatabase {
    /// Creates a fresh database `reachsynth_<label>_<random>` on the server of `admin_url`.
    pub async fn create(admin_url: &str, label: &str) -> Result<ScratchDatabase, String> {
        let mut admin = PgConnection::connect(admin_url)
            .await
            .map_err(|e| format!("{}: {e}", super::store::redacted_url(admin_url)))?;
        let label: String = label
            .chars()
            .map(|c| {
                if c.is_ascii_alphanumeric() {
                    c.to_ascii_lowercase()
                } else {
                    '_'
                }
            })
            .take(24)
            .collect();
        let id = super::jobs::new_id("x");
        let name = format!("reachsynth_{label}_{}", &id[id.len() - 12..]);
        sqlx::query(sqlx::AssertSqlSafe(format!("CREATE DATABASE \"{name}\"")))
            .execute(&mut admin)
            .await
            .map_err(|e| format!("CREATE DATABASE {name}: {e}"))?;
        let _ = admin.close().await;
        Ok(ScratchDatabase {
            url: with_database(admin_url, &name),
            admin_url: admin_url.to_string(),
            name,
        })
    }

    /// A database for a test on the test server (module docs), or `None` if there is none and
    /// this is not CI.
    pub async fn for_test(label: &str) -> Option<ScratchDatabase> {
        let admin =
            std::env::var(TEST_POSTGRES_VAR).unwrap_or_else(|_| DEFAULT_TEST_POSTGRES.to_string());
        match ScratchDatabase::create(&admin, label).await {
            Ok(db) => Some(db),
            Err(e) if std::env::var_os("CI").is_none() => {
                eprintln!(
                    "skipped: no PostgreSQL for the test {label} ({e}); set {TEST_POSTGRES_VAR}"
                );
                None
            }
            Err(e) => panic!("CI is set but PostgreSQL is not reachable: {e}"),
        }
    }

    /// Drops the database, ending its connections.
    pub async fn drop_now(&self) -> Result<(), String> {
        drop_database(&self.admin_url, &self.name).await
    }
}

async fn drop_database(admin_url: &str, name: &str) -> Result<(), String> {
    let mut admin = PgConnection::connect(admin_url)
        .await
        .map_err(|e| e.to_string())?;
    sqlx::query(sqlx::AssertSqlSafe(format!(
        "DROP DATABASE IF EXISTS \"{name}\" WITH (FORCE)"
    )))
    .execute(&mut admin)
    .await
    .map_err(|e| e.to_string())?;
    let _ = admin.close().await;
    Ok(())
}

impl Drop for ScratchDatabase {
    /// Drops the database from a thread of its own (a drop may happen inside a runtime).
    fn drop(&mut self) {
        let (admin_url, name) = (self.admin_url.clone(), self.name.clone());
        let _ = std::thread::spawn(move || {
            let rt = tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build();
            if let Ok(rt) = rt
                && let Err(e) = rt.block_on(drop_database(&admin_url, &name))
            {
                eprintln!("dropping the scratch database {name}: {e}");
            }
        })
        .join();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn database_names_replace_the_path() {
        assert_eq!(
            with_database("postgres://u@h:5432/postgres", "x"),
            "postgres://u@h:5432/x"
        );
        assert_eq!(
            with_database("postgres://u:p@h/db?sslmode=disable", "x"),
            "postgres://u:p@h/x?sslmode=disable"
        );
        assert_eq!(with_database("postgres://h", "x"), "postgres://h/x");
    }
}
