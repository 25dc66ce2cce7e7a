//! The two SQL dialects of the store. Statements are written once, in SQLite's syntax with `?`
//! placeholders, plus four tokens that are not SQL in either dialect and are replaced before a
//! statement is sent:
//!
//! | token | SQLite | PostgreSQL |
//! |---|---|---|
//! | `NEXT_SEQ(t)` | `(SELECT COALESCE(MAX(seq), 0) + 1 FROM t)` (writers are serialized) | `nextval('t_seq')` (a sequence: concurrent inserts never collide) |
//! | `NOW_MS` | `CAST(unixepoch('subsec') * 1000 AS INTEGER)` | `CAST(EXTRACT(EPOCH FROM clock_timestamp()) * 1000 AS BIGINT)` |
//! | `NOW_UTC_TEXT` | `strftime('%Y-%m-%dT%H:%M:%fZ', 'now')` | `to_char(clock_timestamp() AT TIME ZONE 'UTC', 'YYYY-MM-DD"T"HH24:MI:SS.MS"Z"')` |
//! | `GREATEST(` | `MAX(` (SQLite's scalar max) | `GREATEST(` |
//!
//! and, for PostgreSQL, `?` outside quotes becomes `$1, $2, …`. `NOW_MS` is the database's
//! clock, so the leases of workers on machines whose clocks disagree are compared on one clock;
//! `NOW_UTC_TEXT` is that clock as the store's timestamp text (`2026-12-21T14:54:19.403Z`).
//! The few statements that differ beyond this (JSON functions, row locks) are written twice.

use std::collections::HashMap;
use std::sync::{Arc, OnceLock, RwLock};

use sqlx::any::{Any, AnyArguments};
use sqlx::{AssertSqlSafe, SqlSafeStr, SqlStr};

/// The database behind a store.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Backend {
    /// The embedded default: one file under `data_dir`, shared by processes of one machine.
    Sqlite,
    /// A PostgreSQL server, shared by any number of machines.
    Postgres,
}

pub type AnyQuery<'q> = sqlx::query::Query<'q, Any, AnyArguments>;
pub type AnyQueryScalar<'q, O> = sqlx::query::QueryScalar<'q, Any, O, AnyArguments>;

/// Translated statements, by backend and source text (statements are `'static` literals, so the
/// cache holds at most one entry per statement of the program).
type Translations = RwLock<HashMap<(Backend, &'static str), Arc<str>>>;

fn cache() -> &'static Translations {
    static CACHE: OnceLock<Translations> = OnceLock::new();
    CACHE.get_or_init(Default::default)
}

impl Backend {
    /// The backend of a database URL: `sqlite:…` or `postgres://…` / `postgresql://…`.
    pub fn of_url(url: &str) -> Option<Backend> {
        if url.starts_with("sqlite:") {
            Some(Backend::Sqlite)
        } else if url.starts_with("postgres://") || url.starts_with("postgresql://") {
            Some(Backend::Postgres)
        } else {
            None
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Backend::Sqlite => "sqlite",
            Backend::Postgres => "postgres",
        }
    }

    /// `sql` in this dialect (module docs).
    pub fn translate(self, sql: &str) -> String {
        let mut out = String::with_capacity(sql.len() + 16);
        let mut rest = sql;
        let mut placeholder = 0;
        let mut quote: Option<char> = None;
        while let Some(c) = rest.chars().next() {
            if let Some(q) = quote {
                out.push(c);
                rest = &rest[c.len_utf8()..];
                if c == q {
                    quote = None;
                }
                continue;
            }
            if c == '\'' || c == '"' {
                quote = Some(c);
                out.push(c);
                rest = &rest[1..];
            } else if c == '?' && self == Backend::Postgres {
                placeholder += 1;
                out.push('$');
                out.push_str(&placeholder.to_string());
                rest = &rest[1..];
            } else if let Some(after) = rest.strip_prefix("NEXT_SEQ(") {
                let end = after.find(')').expect("NEXT_SEQ(table) is closed");
                let table = &after[..end];
                match self {
                    Backend::Sqlite => {
                        out.push_str("(SELECT COALESCE(MAX(seq), 0) + 1 FROM ");
                        out.push_str(table);
                        out.push(')');
                    }
                    Backend::Postgres => {
                        out.push_str("nextval('");
                        out.push_str(table);
                        out.push_str("_seq')");
                    }
                }
                rest = &after[end + 1..];
            } else if let Some(after) = rest.strip_prefix("NOW_UTC_TEXT") {
                // The format of `rfc3339_of_ms`: 2026-12-21T14:54:19.403Z.
                out.push_str(match self {
                    Backend::Sqlite => "strftime('%Y-%m-%dT%H:%M:%fZ', 'now')",
                    Backend::Postgres => {
                        "to_char(clock_timestamp() AT TIME ZONE 'UTC', \
                         'YYYY-MM-DD\"T\"HH24:MI:SS.MS\"Z\"')"
                    }
                });
                rest = after;
            } else if let Some(after) = rest.strip_prefix("NOW_MS") {
                out.push_str(match self {
                    Backend::Sqlite => "CAST(unixepoch('subsec') * 1000 AS INTEGER)",
                    Backend::Postgres => {
                        "CAST(EXTRACT(EPOCH FROM clock_timestamp()) * 1000 AS BIGINT)"
                    }
                });
                rest = after;
            } else if let Some(after) = rest.strip_prefix("GREATEST(") {
                out.push_str(match self {
                    Backend::Sqlite => "MAX(",
                    Backend::Postgres => "GREATEST(",
                });
                rest = after;
            } else {
                out.push(c);
                rest = &rest[c.len_utf8()..];
            }
        }
        out
    }

    /// A statement of the program in this dialect (translated once, then cached).
    pub fn sql(self, sql: &'static str) -> SqlStr {
        if let Some(t) = cache()
            .read()
            .unwrap_or_else(|e| e.into_inner())
            .get(&(self, sql))
        {
            return AssertSqlSafe(Arc::clone(t)).into_sql_str();
        }
        let translated: Arc<str> = self.translate(sql).into();
        cache()
            .write()
            .unwrap_or_else(|e| e.into_inner())
            .insert((self, sql), Arc::clone(&translated));
        AssertSqlSafe(translated).into_sql_str()
    }

    /// A statement assembled at run time (its variable parts are placeholders or fixed text,
    /// never input), translated.
    pub fn dynamic_sql(self, sql: &str) -> SqlStr {
        AssertSqlSafe(self.translate(sql)).into_sql_str()
    }

    pub fn query<'q>(self, sql: &'static str) -> AnyQuery<'q> {
        sqlx::query(self.sql(sql))
    }

    pub fn query_scalar<'q, O>(self, sql: &'static str) -> AnyQueryScalar<'q, O>
    where
        (O,): for<'r> sqlx::FromRow<'r, sqlx::any::AnyRow>,
    {
        sqlx::query_scalar(self.sql(sql))
    }

    pub fn dynamic_query<'q>(self, sql: &str) -> AnyQuery<'q> {
        sqlx::query(self.dynamic_sql(sql))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tokens_and_placeholders_per_dialect() {
        let sql = "INSERT INTO jobs (id, seq, note) VALUES (?, NEXT_SEQ(jobs), 'why? $.x') \
                   RETURNING GREATEST(attempts - 1, 0), NOW_MS, \"a?\", ?";
        assert_eq!(
            Backend::Sqlite.translate(sql),
            "INSERT INTO jobs (id, seq, note) VALUES (?, (SELECT COALESCE(MAX(seq), 0) + 1 FROM jobs), \
             'why? $.x') RETURNING MAX(attempts - 1, 0), CAST(unixepoch('subsec') * 1000 AS INTEGER), \
             \"a?\", ?"
        );
        assert_eq!(
            Backend::Postgres.translate(sql),
            "INSERT INTO jobs (id, seq, note) VALUES ($1, nextval('jobs_seq'), 'why? $.x') \
             RETURNING GREATEST(attempts - 1, 0), \
             CAST(EXTRACT(EPOCH FROM clock_timestamp()) * 1000 AS BIGINT), \"a?\", $2"
        );
        // Quotes doubled inside a literal stay inside it.
        assert_eq!(
            Backend::Postgres.translate("SELECT 'it''s ?' || ?"),
            "SELECT 'it''s ?' || $1"
        );
        assert_eq!(Backend::of_url("sqlite://x.db"), Some(Backend::Sqlite));
        assert_eq!(Backend::of_url("postgres://h/db"), Some(Backend::Postgres));
        assert_eq!(
            Backend::of_url("postgresql://h/db"),
            Some(Backend::Postgres)
        );
        assert_eq!(Backend::of_url("mysql://h/db"), None);
    }
}
