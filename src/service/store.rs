//! The store (sqlx): jobs with their leases, motion primitives and their reachable sets,
//! reachability results, libraries, the graph, plans. Two backends behind one interface
//! ([`Backend`]): SQLite (embedded, WAL, foreign keys; the default) and PostgreSQL (for several
//! machines). Statements are runtime-checked and written once in SQLite's syntax
//! ([`dialect`]), so a fresh clone builds without a database.

use std::path::Path;

use sqlx::AnyPool;
use sqlx::any::{AnyPoolOptions, AnyRow};
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions};

mod dialect;
pub use dialect::Backend;
use dialect::{AnyQuery, AnyQueryScalar};

pub type StoreResult<T> = Result<T, sqlx::Error>;

#[derive(Clone)]
pub struct Store {
    pool: AnyPool,
    backend: Backend,
    /// The database URL (PostgreSQL: for the listener of new jobs).
    url: std::sync::Arc<str>,
}

/// The PostgreSQL notification channel that announces queued jobs to idle workers.
pub const JOBS_CHANNEL: &str = "reachsynth_jobs";

/// The PostgreSQL advisory lock key that serializes job claims (see [`Store::claim`]): the
/// bytes of `"rsclaim"` as a number, an arbitrary constant no other lock of the store uses.
const CLAIM_ADVISORY_LOCK: i64 = 0x72_73_63_6c_61_69_6d;

/// A job's status as answered (SQL): a running job with a cancellation request is
/// `cancelling`.
macro_rules! shown_status {
    () => {
        "(CASE WHEN status = 'running' AND cancel_requested = 1 THEN 'cancelling' ELSE status END)"
    };
}

macro_rules! job_columns {
    () => {
        concat!(
            "id, seq, kind, ",
            shown_status!(),
            " AS status, name, tags, priority, created_at, started_at, finished_at, \
             attempts, progress, error, checks, primitive_id, worker_id, owner"
        )
    };
}
/// The fair claim (see [`Store::claim`]) for a backend, with an extra filter on the queued
/// jobs it may take (`""`: any). The candidate owners are the token names (every owner is
/// one; tokens are revoked, never deleted) and the absent owner, so that choosing one costs a
/// few index lookups per owner however long the queue is; `best` is empty when no owner has
/// a claimable job.
macro_rules! fair_claim {
    (sqlite, $filter:literal) => {
        concat!(
            "UPDATE jobs SET status = 'running', started_at = COALESCE(started_at, NOW_UTC_TEXT), \
             attempts = attempts + 1, worker_id = ?, lease_expires_at = NOW_MS + ? \
             WHERE id = ( \
               WITH best AS ( \
                 SELECT o.owner AS owner FROM (SELECT NULL AS owner UNION SELECT DISTINCT name FROM tokens) o \
                 WHERE EXISTS (SELECT 1 FROM jobs q WHERE q.owner IS o.owner AND q.status = 'queued'",
            $filter,
            ") \
                   AND (o.owner IS NULL \
                     OR (SELECT COUNT(*) FROM jobs r WHERE r.owner = o.owner AND r.status = 'running') \
                        < COALESCE((SELECT MAX(t.max_running_jobs) FROM tokens t \
                                    WHERE t.name = o.owner AND t.revoked_at IS NULL), ?)) \
                 ORDER BY (SELECT COUNT(*) FROM jobs r WHERE r.owner IS o.owner AND r.status = 'running'), \
                          (SELECT MAX(s.started_at) FROM jobs s WHERE s.owner IS o.owner) NULLS FIRST \
                 LIMIT 1) \
               SELECT j.id FROM jobs j WHERE j.status = 'queued'",
            $filter,
            " AND EXISTS (SELECT 1 FROM best) AND j.owner IS (SELECT owner FROM best) \
               ORDER BY j.priority DESC, j.seq LIMIT 1) \
             RETURNING id, kind, problem, name, tags, attempts"
        )
    };
    (postgres, $filter:literal) => {
        concat!(
            "UPDATE jobs SET status = 'running', started_at = COALESCE(started_at, NOW_UTC_TEXT), \
             attempts = attempts + 1, worker_id = ?, lease_expires_at = NOW_MS + ? \
             WHERE id = ( \
               WITH best AS ( \
                 SELECT o.owner AS owner FROM (SELECT CAST(NULL AS TEXT) AS owner UNION SELECT DISTINCT name FROM tokens) o \
                 WHERE (CASE WHEN o.owner IS NULL \
                   THEN EXISTS (SELECT 1 FROM jobs q WHERE q.owner IS NULL AND q.status = 'queued'",
            $filter,
            ") \
                   ELSE EXISTS (SELECT 1 FROM jobs q WHERE q.owner = o.owner AND q.status = 'queued'",
            $filter,
            ") END) \
                   AND (o.owner IS NULL \
                     OR (SELECT COUNT(*) FROM jobs r WHERE r.owner = o.owner AND r.status = 'running') \
                        < COALESCE((SELECT MAX(t.max_running_jobs) FROM tokens t \
                                    WHERE t.name = o.owner AND t.revoked_at IS NULL), ?)) \
                 ORDER BY (CASE WHEN o.owner IS NULL \
                     THEN (SELECT COUNT(*) FROM jobs r WHERE r.owner IS NULL AND r.status = 'running') \
                     ELSE (SELECT COUNT(*) FROM jobs r WHERE r.owner = o.owner AND r.status = 'running') END), \
                   (CASE WHEN o.owner IS NULL \
                     THEN (SELECT MAX(s.started_at) FROM jobs s WHERE s.owner IS NULL) \
                     ELSE (SELECT MAX(s.started_at) FROM jobs s WHERE s.owner = o.owner) END) NULLS FIRST \
                 LIMIT 1) \
               SELECT j.id FROM jobs j, best b WHERE j.status = 'queued'",
            $filter,
            " AND (j.owner = b.owner OR (j.owner IS NULL AND b.owner IS NULL)) \
               ORDER BY j.priority DESC, j.seq LIMIT 1 FOR UPDATE OF j SKIP LOCKED) \
             RETURNING id, kind, problem, name, tags, attempts"
        )
    };
}

macro_rules! primitive_columns {
    () => {
        "id, seq, job_id, name, tags, model, algorithm, csize, valid, initial_set, final_set, \
         target, time_horizon, created_at, owner"
    };
}

mod files;
mod jobs;
mod migrations;
mod primitives;
mod records;
mod time;
pub use self::files::{
    BackupSummary, DATABASE_FILE, DataDirError, DataDirLock, PathProblem, redacted_url,
};
use self::files::{SQLITE_BUSY_TIMEOUT, sqlite_url};
use self::migrations::{SQLITE_MIGRATIONS, migrator};
use self::primitives::{
    ROWS_PER_INSERT, bump_change, delete_primitive_rows, insert_primitive, lease_ms,
    mark_succeeded, multi_row_insert,
};
use self::records::{
    ClaimPool, job_from_row, primitive_filter, primitive_from_row, stored_set_from_row, tags_of,
};
pub use self::records::{
    ClaimedJob, Expired, HeldLease, JobKind, JobRecord, JobStatus, NewJob, PrimitiveFilter,
    PrimitiveRecord, PrimitiveRows, StoredSet, Submitted,
};
pub use self::time::{days_from_civil, now_ms, now_rfc3339, rfc3339_of_ms};

mod automaton;
mod graph;
mod plans;
mod tokens;
pub use automaton::{
    LibraryDeletion, LibraryMemberRecord, LibraryRecord, LibrarySource, MemberCounts, NewLibrary,
    NewMember,
};
pub use graph::{GraphChange, GraphRow, NewPrimitive, PrimitiveChanges};
pub use plans::PlanRecord;
pub use tokens::{NewToken, Role, StoredToken, TokenQuotas, TokenRecord};

impl Store {
    /// Opens the store of `url`: `None` or `sqlite:` is the SQLite file under `data_dir`
    /// ([`Store::open`]; the configuration refuses a path after `sqlite:`, so that one setting
    /// names the directory); `postgres://…` is a PostgreSQL database
    /// ([`Store::open_postgres`]). Migrations are applied either way.
    pub async fn connect(
        url: Option<&str>,
        data_dir: &Path,
        max_connections: u32,
    ) -> StoreResult<Store> {
        match url.map(|u| (u, Backend::of_url(u))) {
            None | Some((_, Some(Backend::Sqlite))) => Store::open(data_dir).await,
            Some((u, Some(Backend::Postgres))) => Store::open_postgres(u, max_connections).await,
            Some((u, None)) => Err(sqlx::Error::Configuration(
                format!(
                    "database_url {:?}: expected sqlite:… or postgres://…",
                    redacted_url(u)
                )
                .into(),
            )),
        }
    }

    /// Opens (creating if needed) `dir/reachsynth.db`, refuses a database that fails SQLite's
    /// `PRAGMA quick_check`, and applies the migrations. Several processes of one machine may
    /// open the same file (jobs are leased, not owned by a process).
    pub async fn open(dir: &Path) -> StoreResult<Store> {
        std::fs::create_dir_all(dir).map_err(sqlx::Error::Io)?;
        let db = dir.join(DATABASE_FILE);
        let wal = dir.join(format!("{DATABASE_FILE}-wal"));
        if !db.exists() && wal.exists() {
            return Err(sqlx::Error::Protocol(format!(
                "{} is missing but its write-ahead log {} exists (the database was deleted or \
                 moved while it had unsaved changes); restore the database (reachsynth restore) \
                 or remove the log to start empty",
                db.display(),
                wal.display()
            )));
        }
        // Created, switched to WAL (a property of the file) and checked through the native
        // driver; then served through the backend-neutral pool.
        let options = SqliteConnectOptions::new()
            .filename(&db)
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            .foreign_keys(true)
            .busy_timeout(SQLITE_BUSY_TIMEOUT);
        let native = SqlitePoolOptions::new()
            .max_connections(1)
            .connect_with(options)
            .await?;
        let report: Vec<String> = sqlx::query_scalar("PRAGMA quick_check")
            .fetch_all(&native)
            .await?;
        native.close().await;
        if report != ["ok"] {
            return Err(sqlx::Error::Protocol(format!(
                "the database {} is corrupt (PRAGMA quick_check: {}); restore a backup \
                 (reachsynth backup) or move the file away",
                db.display(),
                report.join("; ")
            )));
        }
        let path = std::fs::canonicalize(&db).map_err(sqlx::Error::Io)?;
        let url = sqlite_url(&path)?;
        Self::with_pool(&url, 4, Backend::Sqlite).await
    }

    /// Opens a PostgreSQL database (`postgres://user@host:port/db`) and applies the
    /// PostgreSQL migrations; the database must exist.
    pub async fn open_postgres(url: &str, max_connections: u32) -> StoreResult<Store> {
        Self::with_pool(url, max_connections.max(1), Backend::Postgres).await
    }

    /// Which database this store uses.
    pub fn backend(&self) -> Backend {
        self.backend
    }

    /// The database URL the store was opened with.
    pub fn url(&self) -> &str {
        &self.url
    }

    /// Tells idle workers of every process that jobs were queued (PostgreSQL: a notification
    /// on [`JOBS_CHANNEL`]; SQLite has none, its workers poll).
    pub async fn announce_jobs(&self) -> StoreResult<()> {
        if self.backend == Backend::Postgres {
            self.query("SELECT pg_notify('reachsynth_jobs', '')")
                .execute(&self.pool)
                .await?;
        }
        Ok(())
    }

    /// `sql` (a statement of the program) in this store's dialect.
    fn query<'q>(&self, sql: &'static str) -> AnyQuery<'q> {
        self.backend.query(sql)
    }

    fn query_scalar<'q, O>(&self, sql: &'static str) -> AnyQueryScalar<'q, O>
    where
        (O,): for<'r> sqlx::FromRow<'r, AnyRow>,
    {
        self.backend.query_scalar(sql)
    }

    /// Closes the connections; on SQLite the write-ahead log is written into the database file
    /// first (so that `reachsynth.db` alone holds everything).
    pub async fn close(&self) -> StoreResult<()> {
        if self.backend == Backend::Sqlite {
            self.query("PRAGMA wal_checkpoint(TRUNCATE)")
                .execute(&self.pool)
                .await?;
        }
        self.pool.close().await;
        Ok(())
    }

    /// An in-memory SQLite store (one connection: each connection would get its own database).
    pub async fn in_memory() -> StoreResult<Store> {
        Self::with_pool("sqlite::memory:", 1, Backend::Sqlite).await
    }

    async fn with_pool(url: &str, max: u32, backend: Backend) -> StoreResult<Store> {
        sqlx::any::install_default_drivers();
        let pool = AnyPoolOptions::new()
            .max_connections(max)
            .acquire_timeout(std::time::Duration::from_secs(30))
            .after_connect(move |conn, _| {
                Box::pin(async move {
                    if backend == Backend::Sqlite {
                        // The default is 5 s; writers of several processes queue longer.
                        sqlx::query(sqlx::AssertSqlSafe(format!(
                            "PRAGMA busy_timeout = {}",
                            SQLITE_BUSY_TIMEOUT.as_millis()
                        )))
                        .execute(&mut *conn)
                        .await?;
                    }
                    Ok(())
                })
            })
            .connect(url)
            .await?;
        migrator(backend).run(&pool).await?;
        Ok(Store {
            pool,
            backend,
            url: url.into(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn block_on<F: std::future::Future>(f: F) -> F::Output {
        tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap()
            .block_on(f)
    }

    /// The embedded migrations are exactly what sqlx resolves from `migrations/` (what
    /// `sqlx::migrate!` would embed): same versions, descriptions, types and checksums, so a
    /// new file there cannot be forgotten here.
    #[test]
    fn embedded_migrations_match_the_directory() {
        for (backend, sub, count) in [
            (Backend::Sqlite, "sqlite", 8),
            (Backend::Postgres, "postgres", 2),
        ] {
            let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("migrations")
                .join(sub);
            let from_dir = block_on(sqlx::migrate::Migrator::new(dir)).unwrap();
            let key = |m: &sqlx::migrate::Migration| {
                (
                    m.version,
                    m.description.to_string(),
                    m.migration_type,
                    m.checksum.to_vec(),
                    m.no_tx,
                )
            };
            let embedded: Vec<_> = migrator(backend).iter().map(key).collect();
            let expected: Vec<_> = from_dir.iter().map(key).collect();
            assert_eq!(embedded.len(), count, "{sub}");
            assert_eq!(embedded, expected, "{sub}");
        }
    }

    /// Claims are atomic and ordered by priority then submission, and leased. A job whose
    /// worker still holds its lease is never taken back by another process (the re-queue bug of
    /// start-up recovery); one whose lease ended is queued again until it has been started
    /// `max_attempts` times, then it fails. A late result of a worker that lost its lease is
    /// discarded (nothing stored), so a job yields one primitive.
    pub(crate) async fn leases_on(s: &Store) {
        use std::time::Duration;
        let long = Duration::from_secs(60);
        s.insert_job(&NewJob::plain("a", JobKind::Synthesis, "{}"))
            .await
            .unwrap();
        s.insert_job(&NewJob {
            name: Some("high"),
            tags: &["x".into()],
            priority: 5,
            ..NewJob::plain("b", JobKind::Synthesis, "{}")
        })
        .await
        .unwrap();
        let before = now_rfc3339();
        let b = s.claim("w-1", long, None).await.unwrap().unwrap();
        let after = now_rfc3339();
        assert_eq!(
            (b.id.as_str(), b.attempts, b.worker_id.as_str()),
            ("b", 1, "w-1")
        );
        // The start is the database's clock at the claim, in the format of `rfc3339_of_ms`.
        let started = s.job("b").await.unwrap().unwrap().started_at.unwrap();
        assert_eq!(started.len(), before.len(), "{started}");
        assert!(
            before <= started && started <= after,
            "{before} {started} {after}"
        );
        let a = s.claim("w-2", long, None).await.unwrap().unwrap();
        assert_eq!(a.id, "a");
        assert!(s.claim("w-2", long, None).await.unwrap().is_none());
        // Another process starting: both leases are alive, nothing is taken back.
        assert_eq!(s.requeue_expired(3).await.unwrap(), Expired::default());
        assert_eq!(
            s.job("b").await.unwrap().unwrap().status,
            JobStatus::Running
        );
        // Heartbeats answer the holder's leases and the cancellations requested.
        s.cancel("a").await.unwrap();
        let held = s.heartbeat("w-2", long).await.unwrap();
        assert_eq!(
            held,
            vec![HeldLease {
                job_id: "a".into(),
                cancel_requested: true
            }]
        );
        assert_eq!(s.lease_holders().await.unwrap(), ["w-1", "w-2"]);
        // w-1 dies: its lease is ended, b is queued again with its attempt counted.
        assert_eq!(s.expire_leases_of(&["w-1".into()]).await.unwrap(), 1);
        let e = s.requeue_expired(3).await.unwrap();
        assert_eq!((e.requeued, e.failed, e.cancelled), (1, 0, 0));
        let queued = s.job("b").await.unwrap().unwrap();
        assert_eq!((queued.status, queued.attempts), (JobStatus::Queued, 1));
        assert!(s.heartbeat("w-1", long).await.unwrap().is_empty());
        // The late result of w-1 is discarded; w-3 runs b and finishes it.
        let rows = PrimitiveRows {
            model: "vanderpol".into(),
            algorithm: "gsc".into(),
            csize: 0.5,
            valid: true,
            initial_set: "{}".into(),
            final_set: "{}".into(),
            target: "[0, 0]".into(),
            time_horizon: 1.0,
            document: "{}".into(),
            sets: Vec::new(),
        };
        assert!(!s.finish_with_primitive(&b, "p-late", &rows).await.unwrap());
        assert!(
            !s.set_progress(&b, &serde_json::json!({"step": 1}))
                .await
                .unwrap()
        );
        let b3 = s.claim("w-3", long, None).await.unwrap().unwrap();
        assert_eq!((b3.id.as_str(), b3.attempts), ("b", 2));
        assert!(
            !s.finish_without_primitive(&b, JobStatus::Failed, Some("late"), None)
                .await
                .unwrap()
        );
        // A running job's progress keeps its trust-region history; success ends the progress at
        // `done` with step = steps and drops the history (the document holds it).
        let history = serde_json::json!({"steps": [{"step": 0, "iterations": [{"iteration": 1}]}]});
        assert!(
            s.set_progress(
                &b3,
                &serde_json::json!({"phase": "trust_region", "step": 1, "steps": 3,
                    "iteration": 1, "cost": 0.5, "trust_region_history": history}),
            )
            .await
            .unwrap()
        );
        let running = s.job("b").await.unwrap().unwrap().progress.unwrap();
        assert_eq!(running["trust_region_history"], history);
        assert!(s.finish_with_primitive(&b3, "p-b", &rows).await.unwrap());
        let done = s.job("b").await.unwrap().unwrap();
        assert_eq!(
            (done.status, done.primitive_id.as_deref(), done.attempts),
            (JobStatus::Succeeded, Some("p-b"), 2)
        );
        assert_eq!(
            done.progress,
            Some(serde_json::json!({"phase": "done", "step": 3, "steps": 3,
                "iteration": 1, "cost": 0.5}))
        );
        assert_eq!(s.count_primitives().await.unwrap(), 1);
        assert_eq!(s.change_counter("primitives").await.unwrap(), 1);
        // A cancelled job whose lease ends is cancelled, not retried.
        s.expire_leases_of(&["w-2".into()]).await.unwrap();
        let e = s.requeue_expired(3).await.unwrap();
        assert_eq!((e.requeued, e.failed, e.cancelled), (0, 0, 1));
        assert_eq!(
            s.job("a").await.unwrap().unwrap().status,
            JobStatus::Cancelled
        );
        // The attempt cap: c is started twice and lost twice, then fails.
        s.insert_job(&NewJob::plain("c", JobKind::Reach, "{}"))
            .await
            .unwrap();
        for attempt in 1..=2 {
            let c = s
                .claim("w-4", Duration::from_millis(1), None)
                .await
                .unwrap()
                .unwrap();
            assert_eq!(c.attempts, attempt);
            tokio::time::sleep(Duration::from_millis(20)).await;
            let e = s.requeue_expired(2).await.unwrap();
            assert_eq!(
                (e.requeued, e.failed),
                if attempt < 2 { (1, 0) } else { (0, 1) }
            );
        }
        let c = s.job("c").await.unwrap().unwrap();
        assert_eq!(c.status, JobStatus::Failed);
        assert!(
            c.error.unwrap().contains("2 times"),
            "the error counts the starts"
        );
        // A graceful hand-back does not count the start.
        s.insert_job(&NewJob::plain("d", JobKind::Reach, "{}"))
            .await
            .unwrap();
        let d = s.claim("w-5", long, None).await.unwrap().unwrap();
        assert!(s.requeue_interrupted(&d).await.unwrap());
        let d = s.job("d").await.unwrap().unwrap();
        assert_eq!((d.status, d.attempts), (JobStatus::Queued, 0));
        // Cancelling: a queued job is cancelled at once and never claimed.
        let d = s.cancel("d").await.unwrap().unwrap();
        assert_eq!(d.status, JobStatus::Cancelled);
        assert!(s.claim("w-5", long, None).await.unwrap().is_none());
        assert!(s.cancel("nope").await.unwrap().is_none());
    }

    /// Claims racing each other keep an owner's cap on running jobs: of eight claims issued
    /// at once for an owner allowed two running jobs, exactly two get a job, and after one
    /// finishes exactly one more does. (On PostgreSQL without serialized claims, concurrent
    /// claims each counted the same running jobs and together took more.)
    pub(crate) async fn concurrent_claims_on(s: &Store) {
        use crate::service::store::tokens::{NewToken, Role, TokenQuotas};
        use std::time::Duration;
        let long = Duration::from_secs(60);
        s.insert_token(&NewToken {
            id: "t-capped".into(),
            name: "capped".into(),
            role: Role::Submit,
            secret_sha256: "00".repeat(32),
            expires_at_ms: None,
            quotas: TokenQuotas {
                max_running_jobs: Some(2),
                ..TokenQuotas::default()
            },
        })
        .await
        .unwrap();
        let ids: Vec<String> = (0..12).map(|i| format!("job-{i:02}")).collect();
        for id in &ids {
            s.insert_job(&NewJob {
                owner: Some("capped"),
                ..NewJob::plain(id, JobKind::Reach, "{}")
            })
            .await
            .unwrap();
        }
        let race = |round: usize| async move {
            let claims = (0..8).map(|w| {
                let worker = format!("w-{round}-{w}");
                async move { s.claim(&worker, long, None).await.unwrap() }
            });
            futures_util::future::join_all(claims)
                .await
                .into_iter()
                .flatten()
                .collect::<Vec<_>>()
        };
        for round in 0..5 {
            let got = race(round).await;
            assert!(got.len() <= 2, "round {round}: {} claims", got.len());
        }
        let running = || async { s.jobs(Some(JobStatus::Running), 0, 100).await.unwrap() };
        let now_running = running().await;
        assert_eq!(now_running.len(), 2, "{now_running:?}");
        let first = &now_running[0];
        let claimed = ClaimedJob {
            id: first.id.clone(),
            kind: JobKind::Reach,
            problem: String::new(),
            name: None,
            tags: Vec::new(),
            attempts: first.attempts,
            worker_id: first.worker.clone().unwrap(),
        };
        assert!(
            s.finish_without_primitive(&claimed, JobStatus::Failed, Some("done"), None)
                .await
                .unwrap()
        );
        let got = race(9).await;
        assert_eq!(got.len(), 1, "one place was freed");
        assert_eq!(running().await.len(), 2);
    }

    #[test]
    fn concurrent_claims_keep_the_owner_cap_on_postgres() {
        block_on(async {
            let Some(db) = crate::service::scratch::ScratchDatabase::for_test("claims").await
            else {
                return;
            };
            let s = Store::open_postgres(&db.url, 8).await.unwrap();
            concurrent_claims_on(&s).await;
            s.close().await.unwrap();
        });
    }

    #[test]
    fn concurrent_claims_keep_the_owner_cap_on_sqlite() {
        block_on(async {
            let dir =
                std::env::temp_dir().join(format!("reachsynth-claims-test-{}", std::process::id()));
            let _ = std::fs::remove_dir_all(&dir);
            let s = Store::open(&dir).await.unwrap();
            concurrent_claims_on(&s).await;
            s.close().await.unwrap();
            std::fs::remove_dir_all(&dir).unwrap();
        });
    }

    #[test]
    fn leases_on_postgres() {
        block_on(async {
            let Some(db) = crate::service::scratch::ScratchDatabase::for_test("leases").await
            else {
                return;
            };
            let s = Store::open_postgres(&db.url, 4).await.unwrap();
            assert_eq!(s.backend(), Backend::Postgres);
            leases_on(&s).await;
            s.close().await.unwrap();
        });
    }

    #[test]
    fn leases_on_sqlite() {
        block_on(async {
            let s = Store::in_memory().await.unwrap();
            leases_on(&s).await;
        });
    }
}
