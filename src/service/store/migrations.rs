//! The schema migrations, embedded.

use super::*;

/// The schema migrations in `migrations/sqlite/` and `migrations/postgres/`, embedded in the
/// binary. Written out instead of `sqlx::migrate!` so that sqlx's macro crate (which compiles a
/// second SQLite driver for the host) stays out of the build; the version, description and
/// checksum (SHA-384 of the SQL) are those `migrate!` gives, so stores created by either accept
/// the other. A test checks these lists against sqlx's own reading of the directories.
pub(super) const SQLITE_MIGRATIONS: [(i64, &str, &str); 8] = [
    (
        1,
        "init",
        include_str!("../../../migrations/sqlite/0001_init.sql"),
    ),
    (
        2,
        "reach results",
        include_str!("../../../migrations/sqlite/0002_reach_results.sql"),
    ),
    (
        3,
        "job checks",
        include_str!("../../../migrations/sqlite/0003_job_checks.sql"),
    ),
    (
        4,
        "idempotency keys",
        include_str!("../../../migrations/sqlite/0004_idempotency_keys.sql"),
    ),
    (
        5,
        "automaton",
        include_str!("../../../migrations/sqlite/0005_automaton.sql"),
    ),
    (
        6,
        "plans",
        include_str!("../../../migrations/sqlite/0006_plans.sql"),
    ),
    (
        7,
        "leases",
        include_str!("../../../migrations/sqlite/0007_leases.sql"),
    ),
    (
        8,
        "access",
        include_str!("../../../migrations/sqlite/0008_access.sql"),
    ),
];

pub(super) const POSTGRES_MIGRATIONS: [(i64, &str, &str); 2] = [
    (
        1,
        "init",
        include_str!("../../../migrations/postgres/0001_init.sql"),
    ),
    (
        2,
        "access",
        include_str!("../../../migrations/postgres/0002_access.sql"),
    ),
];

pub(super) fn migrator(backend: Backend) -> sqlx::migrate::Migrator {
    use sqlx::SqlSafeStr;
    use sqlx::migrate::{Migration, MigrationType, Migrator};
    let migrations: &[(i64, &str, &str)] = match backend {
        Backend::Sqlite => &SQLITE_MIGRATIONS,
        Backend::Postgres => &POSTGRES_MIGRATIONS,
    };
    Migrator::with_migrations(
        migrations
            .iter()
            .map(|&(version, description, sql)| {
                Migration::new(
                    version,
                    description.into(),
                    MigrationType::Simple,
                    sql.into_sql_str(),
                    false,
                )
            })
            .collect(),
    )
}
