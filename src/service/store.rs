//! The SQLite store (sqlx, WAL, foreign keys, embedded migrations): jobs, motion primitives and
//! their reachable sets. Runtime-checked queries only, so a fresh clone builds without a
//! database.

use std::path::Path;
use std::str::FromStr;

use serde::{Deserialize, Serialize};
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePool, SqlitePoolOptions};
use sqlx::{Row, SqliteConnection};

pub type StoreResult<T> = Result<T, sqlx::Error>;

/// What a job computes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum JobKind {
    /// A reach-avoid synthesis (api/problem.md); its result is a primitive.
    Synthesis,
    /// A reachability analysis (api/reach.md); its result is stored sets.
    Reach,
}

impl JobKind {
    pub fn as_str(self) -> &'static str {
        match self {
            JobKind::Synthesis => "synthesis",
            JobKind::Reach => "reach",
        }
    }
    /// The stored text; anything unknown (a newer schema) reads as a synthesis job.
    fn from_stored(text: &str) -> JobKind {
        match text {
            "reach" => JobKind::Reach,
            _ => JobKind::Synthesis,
        }
    }
}

/// Job states: `queued → running → succeeded | failed | cancelled`; `cancelling` is a running
/// job asked to stop (it becomes `cancelled` at its next check point, or ends otherwise if it
/// finishes first; stored as `running` with `cancel_requested`). A running job is queued again
/// when its process stops.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum JobStatus {
    Queued,
    Running,
    Cancelling,
    Succeeded,
    Failed,
    Cancelled,
}

impl JobStatus {
    pub const ALL: [JobStatus; 6] = [
        JobStatus::Queued,
        JobStatus::Running,
        JobStatus::Cancelling,
        JobStatus::Succeeded,
        JobStatus::Failed,
        JobStatus::Cancelled,
    ];
    pub fn as_str(self) -> &'static str {
        match self {
            JobStatus::Queued => "queued",
            JobStatus::Running => "running",
            JobStatus::Cancelling => "cancelling",
            JobStatus::Succeeded => "succeeded",
            JobStatus::Failed => "failed",
            JobStatus::Cancelled => "cancelled",
        }
    }
    /// `queued`, `running`, … (the stored and answered names).
    pub fn parse(text: &str) -> Option<JobStatus> {
        JobStatus::ALL.into_iter().find(|s| s.as_str() == text)
    }
    /// Whether the job has ended.
    pub fn is_final(self) -> bool {
        matches!(
            self,
            JobStatus::Succeeded | JobStatus::Failed | JobStatus::Cancelled
        )
    }
}

/// A job as answered by the API.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct JobRecord {
    pub id: String,
    pub kind: JobKind,
    pub status: JobStatus,
    pub name: Option<String>,
    pub tags: Vec<String>,
    pub priority: i64,
    pub created_at: String,
    pub started_at: Option<String>,
    pub finished_at: Option<String>,
    pub attempts: i64,
    /// The last progress report: phase, step, steps, iteration, cost, elapsed_seconds.
    #[schema(value_type = Option<Object>)]
    pub progress: Option<serde_json::Value>,
    pub error: Option<String>,
    /// A synthesis whose controller failed its checks: the checks with their margins
    /// (api/controller.md `checks`).
    #[schema(value_type = Option<Object>)]
    pub checks: Option<serde_json::Value>,
    pub primitive_id: Option<String>,
    #[serde(skip)]
    pub seq: i64,
}

/// Metadata of a stored primitive (the document is fetched separately).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct PrimitiveRecord {
    pub id: String,
    pub job_id: String,
    pub name: Option<String>,
    pub tags: Vec<String>,
    pub model: String,
    pub algorithm: String,
    pub csize: f64,
    pub valid: bool,
    /// A set in the JSON set format (api/sets.md).
    #[schema(value_type = Object)]
    pub initial_set: serde_json::Value,
    #[schema(value_type = Object)]
    pub final_set: serde_json::Value,
    pub target: Vec<f64>,
    pub time_horizon: f64,
    pub created_at: String,
    #[serde(skip)]
    pub seq: i64,
}

/// A job as claimed by a worker.
#[derive(Debug, Clone)]
pub struct ClaimedJob {
    pub id: String,
    pub kind: JobKind,
    pub problem: String,
    pub name: Option<String>,
    pub tags: Vec<String>,
    pub attempts: i64,
}

/// One stored set of a reachability result, serialized.
#[derive(Debug, Clone, PartialEq)]
pub struct StoredSet {
    /// "interval" (a time-interval set) or "point" (a time-point set).
    pub kind: &'static str,
    pub index: usize,
    pub t0: f64,
    pub t1: f64,
    pub set_json: String,
    pub hull_json: String,
}

/// Which primitives a listing returns; `None` fields do not filter.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PrimitiveFilter {
    /// Built-in model name or `custom`.
    pub model: Option<String>,
    pub tag: Option<String>,
    /// `gsc`, `pgsc`, `ipgsc`, `roc`, `iproc`.
    pub algorithm: Option<String>,
    pub valid: Option<bool>,
    pub csize_min: Option<f64>,
    pub csize_max: Option<f64>,
    /// RFC 3339 UTC timestamps as stored (`created_at ≥ created_after`, `< created_before`).
    pub created_after: Option<String>,
    pub created_before: Option<String>,
}

/// The WHERE clause of [`PrimitiveFilter`], binds in the order of [`PrimitiveFilter::bind`].
const PRIMITIVE_FILTER: &str = "seq > ? AND (? IS NULL OR model = ?) \
     AND (? IS NULL OR EXISTS (SELECT 1 FROM json_each(primitives.tags) WHERE value = ?)) \
     AND (? IS NULL OR algorithm = ?) AND (? IS NULL OR valid = ?) \
     AND (? IS NULL OR csize >= ?) AND (? IS NULL OR csize <= ?) \
     AND (? IS NULL OR created_at >= ?) AND (? IS NULL OR created_at < ?)";

type SqliteQuery<'q> = sqlx::query::Query<'q, sqlx::Sqlite, sqlx::sqlite::SqliteArguments>;

impl PrimitiveFilter {
    /// The filter applied to a record in Rust, exactly as [`PRIMITIVE_FILTER`] in SQL (the
    /// cursor aside; timestamps compare as text, as SQLite's `BINARY` collation does).
    pub fn matches(&self, p: &PrimitiveRecord) -> bool {
        self.model.as_ref().is_none_or(|m| *m == p.model)
            && self.tag.as_ref().is_none_or(|t| p.tags.contains(t))
            && self.algorithm.as_ref().is_none_or(|a| *a == p.algorithm)
            && self.valid.is_none_or(|v| v == p.valid)
            && self.csize_min.is_none_or(|c| p.csize >= c)
            && self.csize_max.is_none_or(|c| p.csize <= c)
            && self
                .created_after
                .as_ref()
                .is_none_or(|t| p.created_at.as_str() >= t.as_str())
            && self
                .created_before
                .as_ref()
                .is_none_or(|t| p.created_at.as_str() < t.as_str())
    }

    /// Binds the cursor and the filter to a query over [`PRIMITIVE_FILTER`].
    fn bind<'q>(&'q self, q: SqliteQuery<'q>, after_seq: i64) -> SqliteQuery<'q> {
        let valid = self.valid.map(i64::from);
        q.bind(after_seq)
            .bind(self.model.as_deref())
            .bind(self.model.as_deref())
            .bind(self.tag.as_deref())
            .bind(self.tag.as_deref())
            .bind(self.algorithm.as_deref())
            .bind(self.algorithm.as_deref())
            .bind(valid)
            .bind(valid)
            .bind(self.csize_min)
            .bind(self.csize_min)
            .bind(self.csize_max)
            .bind(self.csize_max)
            .bind(self.created_after.as_deref())
            .bind(self.created_after.as_deref())
            .bind(self.created_before.as_deref())
            .bind(self.created_before.as_deref())
    }
}

#[derive(Clone)]
pub struct Store {
    pool: SqlitePool,
}

/// UTC time as RFC 3339 with milliseconds.
pub fn now_rfc3339() -> String {
    let d = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap_or_default();
    let secs = d.as_secs() as i64;
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    // Civil date from days since 1970-01-01 (H. Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!(
        "{year:04}-{month:02}-{day:02}T{:02}:{:02}:{:02}.{:03}Z",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60,
        d.subsec_millis()
    )
}

fn tags_of(text: &str) -> Vec<String> {
    serde_json::from_str(text).unwrap_or_default()
}

fn job_from_row(r: &sqlx::sqlite::SqliteRow) -> JobRecord {
    JobRecord {
        id: r.get("id"),
        kind: JobKind::from_stored(&r.get::<String, _>("kind")),
        status: JobStatus::parse(&r.get::<String, _>("status")).unwrap_or(JobStatus::Failed),
        name: r.get("name"),
        tags: tags_of(&r.get::<String, _>("tags")),
        priority: r.get("priority"),
        created_at: r.get("created_at"),
        started_at: r.get("started_at"),
        finished_at: r.get("finished_at"),
        attempts: r.get("attempts"),
        progress: r
            .get::<Option<String>, _>("progress")
            .and_then(|p| serde_json::from_str(&p).ok()),
        error: r.get("error"),
        checks: r
            .get::<Option<String>, _>("checks")
            .and_then(|p| serde_json::from_str(&p).ok()),
        primitive_id: r.get("primitive_id"),
        seq: r.get("seq"),
    }
}

/// A row with the columns `idx, t0, t1, set_json, hull_json`.
fn stored_set_from_row(r: &sqlx::sqlite::SqliteRow, kind: &'static str) -> StoredSet {
    StoredSet {
        kind,
        index: r.get::<i64, _>("idx") as usize,
        t0: r.get("t0"),
        t1: r.get("t1"),
        set_json: r.get("set_json"),
        hull_json: r.get("hull_json"),
    }
}

fn primitive_from_row(r: &sqlx::sqlite::SqliteRow) -> PrimitiveRecord {
    let json = |c: &str| serde_json::from_str(&r.get::<String, _>(c)).unwrap_or_default();
    PrimitiveRecord {
        id: r.get("id"),
        job_id: r.get("job_id"),
        name: r.get("name"),
        tags: tags_of(&r.get::<String, _>("tags")),
        model: r.get("model"),
        algorithm: r.get("algorithm"),
        csize: r.get("csize"),
        valid: r.get::<i64, _>("valid") != 0,
        initial_set: json("initial_set"),
        final_set: json("final_set"),
        target: serde_json::from_str(&r.get::<String, _>("target")).unwrap_or_default(),
        time_horizon: r.get("time_horizon"),
        created_at: r.get("created_at"),
        seq: r.get("seq"),
    }
}

/// The progress of a succeeded job (SQL): its last report with `phase` `done` and `step` =
/// `steps` (a job reports the start of each step, so the last report says `step k−1 of k`).
macro_rules! final_progress {
    () => {
        "json_set(COALESCE(progress, '{}'), '$.phase', 'done', \
         '$.step', COALESCE(json_extract(progress, '$.steps'), 1), \
         '$.steps', COALESCE(json_extract(progress, '$.steps'), 1))"
    };
}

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
             attempts, progress, error, checks, primitive_id"
        )
    };
}
macro_rules! primitive_columns {
    () => {
        "id, seq, job_id, name, tags, model, algorithm, csize, valid, initial_set, final_set, \
         target, time_horizon, created_at"
    };
}

/// The schema migrations in `migrations/`, embedded in the binary. Written out instead of
/// `sqlx::migrate!` so that sqlx's macro crate (which compiles a second SQLite driver for the
/// host) stays out of the build; the version, description and checksum (SHA-384 of the SQL) are
/// those `migrate!` gives, so stores created by either accept the other. A test checks this list
/// against sqlx's own reading of the directory.
const MIGRATIONS: [(i64, &str, &str); 6] = [
    (1, "init", include_str!("../../migrations/0001_init.sql")),
    (
        2,
        "reach results",
        include_str!("../../migrations/0002_reach_results.sql"),
    ),
    (
        3,
        "job checks",
        include_str!("../../migrations/0003_job_checks.sql"),
    ),
    (
        4,
        "idempotency keys",
        include_str!("../../migrations/0004_idempotency_keys.sql"),
    ),
    (
        5,
        "automaton",
        include_str!("../../migrations/0005_automaton.sql"),
    ),
    (6, "plans", include_str!("../../migrations/0006_plans.sql")),
];

mod automaton;
mod plans;
pub use automaton::{
    GraphRow, LibraryDeletion, LibraryMemberRecord, LibraryRecord, LibrarySource, MemberCounts,
    NewMember, NewPrimitive,
};
pub use plans::PlanRecord;

fn migrator() -> sqlx::migrate::Migrator {
    use sqlx::SqlSafeStr;
    use sqlx::migrate::{Migration, MigrationType, Migrator};
    Migrator::with_migrations(
        MIGRATIONS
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

/// A primitive as stored: the columns planners filter on (JSON text for sets and vectors),
/// the controller document without its reachable sets (its `time_interval_sets` empty, the
/// placeholder `queries::document_text` fills), and one row per reachable set.
#[derive(Debug, Clone, PartialEq)]
pub struct PrimitiveRows {
    /// A built-in model's name, or `custom`.
    pub model: String,
    pub algorithm: String,
    pub csize: f64,
    pub valid: bool,
    pub initial_set: String,
    pub final_set: String,
    pub target: String,
    pub time_horizon: f64,
    pub document: String,
    pub sets: Vec<StoredSet>,
}

/// What a submission under an idempotency key did.
#[derive(Debug, Clone, PartialEq)]
pub enum Submitted {
    /// The first submission with the key: a new job.
    New(JobRecord),
    /// The same request again: the first job.
    Replayed(JobRecord),
    /// A different request with a key already used: the job that holds it.
    KeyReused(JobRecord),
}

/// The database file in a data directory.
pub const DATABASE_FILE: &str = "reachsynth.db";

/// What a backup holds.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct BackupSummary {
    pub jobs: i64,
    pub primitives: i64,
    pub reach_results: i64,
    /// The newest migration applied.
    pub schema_version: i64,
}

/// Opens `path` read-only, runs `PRAGMA integrity_check` and counts its rows; an error names
/// the path and what is wrong.
async fn check_database(path: &Path) -> Result<BackupSummary, String> {
    if !path.is_file() {
        return Err(format!("{} is not a file", path.display()));
    }
    let options = SqliteConnectOptions::new().filename(path).read_only(true);
    let pool = SqlitePoolOptions::new()
        .max_connections(1)
        .connect_with(options)
        .await
        .map_err(|e| format!("{}: {e}", path.display()))?;
    let bad = |e: sqlx::Error| format!("{} is not a reachsynth database ({e})", path.display());
    let report: Vec<String> = sqlx::query_scalar("PRAGMA integrity_check")
        .fetch_all(&pool)
        .await
        .map_err(bad)?;
    if report != ["ok"] {
        return Err(format!(
            "{} is corrupt (PRAGMA integrity_check: {})",
            path.display(),
            report.join("; ")
        ));
    }
    let count = |sql: &'static str| {
        let pool = pool.clone();
        async move { sqlx::query_scalar::<_, i64>(sql).fetch_one(&pool).await }
    };
    let summary = BackupSummary {
        jobs: count("SELECT COUNT(*) FROM jobs").await.map_err(bad)?,
        primitives: count("SELECT COUNT(*) FROM primitives")
            .await
            .map_err(bad)?,
        reach_results: count("SELECT COUNT(*) FROM reach_results")
            .await
            .map_err(bad)?,
        schema_version: sqlx::query_scalar("SELECT MAX(version) FROM _sqlx_migrations")
            .fetch_one(&pool)
            .await
            .map_err(bad)?,
    };
    pool.close().await;
    let known = MIGRATIONS.len() as i64;
    if summary.schema_version > known {
        return Err(format!(
            "{} has schema version {}, newer than this reachsynth ({known})",
            path.display(),
            summary.schema_version
        ));
    }
    Ok(summary)
}

/// Exclusive ownership of a data directory by one process: an OS lock on
/// `dir/reachsynth.lock` (released when the process ends, also by `kill -9`), which holds the
/// owner's process id.
#[derive(Debug)]
pub struct DataDirLock {
    _file: std::fs::File,
    pub path: std::path::PathBuf,
}

impl DataDirLock {
    /// Takes the lock, or explains who holds it.
    pub fn acquire(dir: &Path) -> Result<DataDirLock, String> {
        use std::io::{Read, Seek, Write};
        std::fs::create_dir_all(dir)
            .map_err(|e| format!("cannot create the data directory {}: {e}", dir.display()))?;
        let path = dir.join("reachsynth.lock");
        let mut file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(|e| format!("cannot open the lock file {}: {e}", path.display()))?;
        match file.try_lock() {
            Ok(()) => {}
            Err(std::fs::TryLockError::WouldBlock) => {
                let mut owner = String::new();
                let _ = file.read_to_string(&mut owner);
                let owner = owner.trim();
                return Err(format!(
                    "the data directory {} is in use by another reachsynth process{} (lock file {}); \
                     stop it or choose another --data-dir",
                    dir.display(),
                    if owner.is_empty() {
                        String::new()
                    } else {
                        format!(" (pid {owner})")
                    },
                    path.display()
                ));
            }
            Err(std::fs::TryLockError::Error(e)) => {
                return Err(format!("cannot lock {}: {e}", path.display()));
            }
        }
        let _ = file.set_len(0);
        let _ = file.rewind();
        let _ = writeln!(file, "{}", std::process::id());
        let _ = file.flush();
        Ok(DataDirLock { _file: file, path })
    }
}

impl Store {
    /// Opens (creating if needed) `dir/reachsynth.db`, refuses a database that fails SQLite's
    /// `PRAGMA quick_check`, and applies the migrations.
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
        let options = SqliteConnectOptions::new()
            .filename(&db)
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            .foreign_keys(true)
            .busy_timeout(std::time::Duration::from_secs(10));
        let store = Self::with_options(options, 4).await?;
        let report: Vec<String> = sqlx::query_scalar("PRAGMA quick_check")
            .fetch_all(&store.pool)
            .await?;
        if report != ["ok"] {
            return Err(sqlx::Error::Protocol(format!(
                "the database {} is corrupt (PRAGMA quick_check: {}); restore a backup \
                 (reachsynth backup) or move the file away",
                db.display(),
                report.join("; ")
            )));
        }
        Ok(store)
    }

    /// Copies the database of `dir` to `dest` while it may be in use (`VACUUM INTO`: a
    /// consistent snapshot of the last committed state, compacted), then checks the copy
    /// (`PRAGMA integrity_check`) and counts what it holds. `dest` must not exist.
    pub async fn backup(dir: &Path, dest: &Path) -> Result<BackupSummary, String> {
        let db = dir.join(DATABASE_FILE);
        if !db.exists() {
            return Err(format!("there is no database at {}", db.display()));
        }
        if dest.exists() {
            return Err(format!(
                "{} exists; a backup is written to a new file",
                dest.display()
            ));
        }
        let source = SqliteConnectOptions::new()
            .filename(&db)
            .read_only(true)
            .busy_timeout(std::time::Duration::from_secs(10));
        let pool = SqlitePoolOptions::new()
            .max_connections(1)
            .connect_with(source)
            .await
            .map_err(|e| format!("{}: {e}", db.display()))?;
        let dest_text = dest
            .to_str()
            .ok_or_else(|| format!("{}: the path is not valid UTF-8", dest.display()))?;
        sqlx::query("VACUUM INTO ?")
            .bind(dest_text)
            .execute(&pool)
            .await
            .map_err(|e| format!("backup of {} to {}: {e}", db.display(), dest.display()))?;
        pool.close().await;
        check_database(dest).await
    }

    /// Puts the backup `src` in place as the database of `dir`, which no process may be using
    /// (its lock is taken). A database already there is kept beside it, renamed
    /// `reachsynth.db.before-restore-<time>` (with its `-wal`), never deleted.
    pub async fn restore(src: &Path, dir: &Path) -> Result<BackupSummary, String> {
        let summary = check_database(src).await?;
        let _lock = DataDirLock::acquire(dir)?;
        let db = dir.join(DATABASE_FILE);
        let stamp = now_rfc3339().replace([':', '.'], "-");
        for suffix in ["", "-wal", "-shm"] {
            let existing = dir.join(format!("{DATABASE_FILE}{suffix}"));
            if existing.exists() {
                let kept = dir.join(format!("{DATABASE_FILE}.before-restore-{stamp}{suffix}"));
                std::fs::rename(&existing, &kept).map_err(|e| {
                    format!(
                        "cannot move {} to {}: {e}",
                        existing.display(),
                        kept.display()
                    )
                })?;
            }
        }
        let partial = dir.join(format!("{DATABASE_FILE}.restoring"));
        std::fs::copy(src, &partial).map_err(|e| {
            format!(
                "cannot copy {} to {}: {e}",
                src.display(),
                partial.display()
            )
        })?;
        std::fs::File::open(&partial)
            .and_then(|f| f.sync_all())
            .map_err(|e| format!("{}: {e}", partial.display()))?;
        std::fs::rename(&partial, &db)
            .map_err(|e| format!("cannot move {} to {}: {e}", partial.display(), db.display()))?;
        Ok(summary)
    }

    /// Writes the write-ahead log into the database file (so that `reachsynth.db` alone holds
    /// everything) and closes the connections.
    pub async fn close(&self) -> StoreResult<()> {
        sqlx::query("PRAGMA wal_checkpoint(TRUNCATE)")
            .execute(&self.pool)
            .await?;
        self.pool.close().await;
        Ok(())
    }

    /// An in-memory store (one connection: each connection would get its own database).
    pub async fn in_memory() -> StoreResult<Store> {
        let options = SqliteConnectOptions::from_str("sqlite::memory:")?.foreign_keys(true);
        Self::with_options(options, 1).await
    }

    async fn with_options(options: SqliteConnectOptions, max: u32) -> StoreResult<Store> {
        let pool = SqlitePoolOptions::new()
            .max_connections(max)
            .connect_with(options)
            .await?;
        migrator().run(&pool).await?;
        Ok(Store { pool })
    }

    /// Inserts a queued job.
    pub async fn insert_job(
        &self,
        id: &str,
        kind: JobKind,
        name: Option<&str>,
        tags: &[String],
        priority: i64,
        problem: &str,
    ) -> StoreResult<JobRecord> {
        let tags = serde_json::to_string(tags).unwrap_or_else(|_| "[]".into());
        let row = self
            .insert_job_row(id, kind, name, &tags, priority, problem, None)
            .await?;
        Ok(job_from_row(&row))
    }

    /// The INSERT of a queued job (`tags` as JSON text), returning the job as inserted (a
    /// worker may claim it before a separate read).
    #[allow(clippy::too_many_arguments)]
    async fn insert_job_row(
        &self,
        id: &str,
        kind: JobKind,
        name: Option<&str>,
        tags: &str,
        priority: i64,
        problem: &str,
        idempotency_key: Option<&str>,
    ) -> StoreResult<sqlx::sqlite::SqliteRow> {
        sqlx::query(concat!(
            "INSERT INTO jobs (id, seq, kind, status, name, tags, priority, problem, created_at, \
             idempotency_key) \
             VALUES (?, (SELECT COALESCE(MAX(seq), 0) + 1 FROM jobs), ?, 'queued', ?, ?, ?, ?, ?, ?) \
             RETURNING ",
            job_columns!()
        ))
        .bind(id)
        .bind(kind.as_str())
        .bind(name)
        .bind(tags)
        .bind(priority)
        .bind(problem)
        .bind(now_rfc3339())
        .bind(idempotency_key)
        .fetch_one(&self.pool)
        .await
    }

    /// [`Store::insert_job`] under an idempotency key: the first submission with `key` is
    /// inserted; a later one gets the first job back, as [`Submitted::Replayed`] when it is the
    /// same request (kind, name, tags, priority and problem text) and [`Submitted::KeyReused`]
    /// otherwise.
    #[allow(clippy::too_many_arguments)]
    pub async fn insert_job_once(
        &self,
        key: &str,
        id: &str,
        kind: JobKind,
        name: Option<&str>,
        tags: &[String],
        priority: i64,
        problem: &str,
    ) -> StoreResult<Submitted> {
        let tags_text = serde_json::to_string(tags).unwrap_or_else(|_| "[]".into());
        // Two attempts: a concurrent first submission with the same key makes the insert
        // fail on the unique index; the second attempt finds it.
        for _ in 0..2 {
            let existing = sqlx::query(
                "SELECT id, kind, name, tags, priority, problem FROM jobs WHERE idempotency_key = ?",
            )
            .bind(key)
            .fetch_optional(&self.pool)
            .await?;
            if let Some(r) = existing {
                let same = r.get::<String, _>("kind") == kind.as_str()
                    && r.get::<Option<String>, _>("name").as_deref() == name
                    && r.get::<String, _>("tags") == tags_text
                    && r.get::<i64, _>("priority") == priority
                    && r.get::<String, _>("problem") == problem;
                let job_id: String = r.get("id");
                let job = self.job(&job_id).await?.ok_or(sqlx::Error::RowNotFound)?;
                return Ok(if same {
                    Submitted::Replayed(job)
                } else {
                    Submitted::KeyReused(job)
                });
            }
            let inserted = self
                .insert_job_row(id, kind, name, &tags_text, priority, problem, Some(key))
                .await;
            match inserted {
                Ok(row) => return Ok(Submitted::New(job_from_row(&row))),
                Err(sqlx::Error::Database(e)) if e.is_unique_violation() => continue,
                Err(e) => return Err(e),
            }
        }
        Err(sqlx::Error::Protocol(format!(
            "idempotency key {key}: neither inserted nor found"
        )))
    }

    pub async fn job(&self, id: &str) -> StoreResult<Option<JobRecord>> {
        let row = sqlx::query(concat!(
            "SELECT ",
            job_columns!(),
            " FROM jobs WHERE id = ?"
        ))
        .bind(id)
        .fetch_optional(&self.pool)
        .await?;
        Ok(row.as_ref().map(job_from_row))
    }

    /// Jobs in submission order after the cursor `after_seq`, optionally of one status.
    pub async fn jobs(
        &self,
        status: Option<JobStatus>,
        after_seq: i64,
        limit: i64,
    ) -> StoreResult<Vec<JobRecord>> {
        let rows = sqlx::query(concat!(
            "SELECT ",
            job_columns!(),
            " FROM jobs WHERE seq > ? AND (? IS NULL OR ",
            shown_status!(),
            " = ?) ORDER BY seq LIMIT ?"
        ))
        .bind(after_seq)
        .bind(status.map(JobStatus::as_str))
        .bind(status.map(JobStatus::as_str))
        .bind(limit)
        .fetch_all(&self.pool)
        .await?;
        Ok(rows.iter().map(job_from_row).collect())
    }

    /// Atomically takes the highest-priority, oldest queued job and marks it running;
    /// `started_at` keeps the first start, `attempts` counts the starts.
    pub async fn claim(&self) -> StoreResult<Option<ClaimedJob>> {
        let row = sqlx::query(
            "UPDATE jobs SET status = 'running', started_at = COALESCE(started_at, ?), \
             attempts = attempts + 1 \
             WHERE id = (SELECT id FROM jobs WHERE status = 'queued' \
                         ORDER BY priority DESC, seq LIMIT 1) \
             RETURNING id, kind, problem, name, tags, attempts",
        )
        .bind(now_rfc3339())
        .fetch_optional(&self.pool)
        .await?;
        Ok(row.map(|r| ClaimedJob {
            id: r.get("id"),
            kind: JobKind::from_stored(&r.get::<String, _>("kind")),
            problem: r.get("problem"),
            name: r.get("name"),
            tags: tags_of(&r.get::<String, _>("tags")),
            attempts: r.get("attempts"),
        }))
    }

    pub async fn set_progress(&self, id: &str, progress: &serde_json::Value) -> StoreResult<()> {
        sqlx::query("UPDATE jobs SET progress = ? WHERE id = ? AND status = 'running'")
            .bind(progress.to_string())
            .bind(id)
            .execute(&self.pool)
            .await?;
        Ok(())
    }

    /// Ends a running job as `failed` or `cancelled`, with an error and, for a controller that
    /// failed its checks, the checks (JSON).
    pub async fn finish_without_primitive(
        &self,
        id: &str,
        status: JobStatus,
        error: Option<&str>,
        checks: Option<&str>,
    ) -> StoreResult<()> {
        sqlx::query(
            "UPDATE jobs SET status = ?, error = ?, checks = ?, finished_at = ? \
             WHERE id = ? AND status = 'running'",
        )
        .bind(status.as_str())
        .bind(error)
        .bind(checks)
        .bind(now_rfc3339())
        .bind(id)
        .execute(&self.pool)
        .await?;
        Ok(())
    }

    /// Hands a running job interrupted by a graceful shutdown back to the queue; the start does
    /// not count as an attempt (`started_at` keeps the first start).
    pub async fn requeue_interrupted(&self, id: &str) -> StoreResult<()> {
        sqlx::query(
            "UPDATE jobs SET status = CASE WHEN cancel_requested = 1 THEN 'cancelled' ELSE 'queued' END, \
             finished_at = CASE WHEN cancel_requested = 1 THEN ? ELSE NULL END, \
             attempts = MAX(attempts - 1, 0), progress = NULL \
             WHERE id = ? AND status = 'running'",
        )
        .bind(now_rfc3339())
        .bind(id)
        .execute(&self.pool)
        .await?;
        Ok(())
    }

    /// Stores the primitive with its reachable sets and marks the job succeeded, in one
    /// transaction (a crash leaves either nothing or everything).
    pub async fn finish_with_primitive(
        &self,
        job: &ClaimedJob,
        primitive_id: &str,
        rows: &PrimitiveRows,
    ) -> StoreResult<()> {
        let mut tx = self.pool.begin().await?;
        insert_primitive(&mut tx, job, primitive_id, rows).await?;
        sqlx::query(concat!(
            "UPDATE jobs SET status = 'succeeded', primitive_id = ?, finished_at = ?, error = NULL, \
             progress = ",
            final_progress!(),
            " WHERE id = ?"
        ))
        .bind(primitive_id)
        .bind(now_rfc3339())
        .bind(&job.id)
        .execute(&mut *tx)
        .await?;
        tx.commit().await
    }

    /// Stores the result of a reachability job and marks it succeeded, in one transaction.
    pub async fn finish_with_reach_result(
        &self,
        job_id: &str,
        stats: &str,
        options: &str,
        sets: &[StoredSet],
    ) -> StoreResult<()> {
        let mut tx = self.pool.begin().await?;
        sqlx::query(
            "INSERT INTO reach_results (job_id, stats, options, created_at) VALUES (?, ?, ?, ?)",
        )
        .bind(job_id)
        .bind(stats)
        .bind(options)
        .bind(now_rfc3339())
        .execute(&mut *tx)
        .await?;
        for s in sets {
            sqlx::query(
                "INSERT INTO reach_sets (job_id, kind, idx, t0, t1, set_json, hull_json) \
                 VALUES (?, ?, ?, ?, ?, ?, ?)",
            )
            .bind(job_id)
            .bind(s.kind)
            .bind(s.index as i64)
            .bind(s.t0)
            .bind(s.t1)
            .bind(&s.set_json)
            .bind(&s.hull_json)
            .execute(&mut *tx)
            .await?;
        }
        sqlx::query(concat!(
            "UPDATE jobs SET status = 'succeeded', finished_at = ?, error = NULL, progress = ",
            final_progress!(),
            " WHERE id = ?"
        ))
        .bind(now_rfc3339())
        .bind(job_id)
        .execute(&mut *tx)
        .await?;
        tx.commit().await
    }

    /// `(stats, options)` of a reachability job's result.
    pub async fn reach_result(&self, job_id: &str) -> StoreResult<Option<(String, String)>> {
        let row = sqlx::query("SELECT stats, options FROM reach_results WHERE job_id = ?")
            .bind(job_id)
            .fetch_optional(&self.pool)
            .await?;
        Ok(row.map(|r| (r.get("stats"), r.get("options"))))
    }

    /// Sets of a reachability result of one kind ("interval" or "point") overlapping
    /// `[from, to]`, in time order.
    /// A page of a reachability job's sets of one kind overlapping `[from, to]`, in index
    /// order after `after_idx` (−1 for the first page).
    pub async fn reach_sets(
        &self,
        job_id: &str,
        kind: &'static str,
        window: (f64, f64),
        after_idx: i64,
        limit: i64,
    ) -> StoreResult<Vec<StoredSet>> {
        let rows = sqlx::query(
            "SELECT kind, idx, t0, t1, set_json, hull_json FROM reach_sets \
             WHERE job_id = ? AND kind = ? AND t1 >= ? AND t0 <= ? AND idx > ? \
             ORDER BY idx LIMIT ?",
        )
        .bind(job_id)
        .bind(kind)
        .bind(window.0)
        .bind(window.1)
        .bind(after_idx)
        .bind(limit)
        .fetch_all(&self.pool)
        .await?;
        Ok(rows.iter().map(|r| stored_set_from_row(r, kind)).collect())
    }

    /// Cancels a queued job (it never starts) or flags a running one; returns the job after.
    pub async fn cancel(&self, id: &str) -> StoreResult<Option<JobRecord>> {
        sqlx::query(
            "UPDATE jobs SET status = 'cancelled', finished_at = ? WHERE id = ? AND status = 'queued'",
        )
        .bind(now_rfc3339())
        .bind(id)
        .execute(&self.pool)
        .await?;
        sqlx::query("UPDATE jobs SET cancel_requested = 1 WHERE id = ? AND status = 'running'")
            .bind(id)
            .execute(&self.pool)
            .await?;
        self.job(id).await
    }

    /// Deletes a primitive with its reachable sets, occupancies and edges. Its job keeps `primitive_id` as history. Returns the
    /// number of reachable sets deleted, or `None` if there was no such primitive.
    pub async fn delete_primitive(&self, id: &str) -> StoreResult<Option<u64>> {
        let mut tx = self.pool.begin().await?;
        let Some(sets) = delete_primitive_rows(&mut tx, id).await? else {
            tx.rollback().await?;
            return Ok(None);
        };
        tx.commit().await?;
        Ok(Some(sets))
    }

    /// Deletes the result of a reachability job (its sets with it); `false` if it had none.
    pub async fn delete_reach_result(&self, job_id: &str) -> StoreResult<bool> {
        let mut tx = self.pool.begin().await?;
        let gone = delete_reach_rows(&mut tx, job_id).await?;
        tx.commit().await?;
        Ok(gone)
    }

    /// Deletes an ended job with everything it produced (its primitives with their sets, its
    /// reachability result); returns the deleted primitives' ids, or `None` if the job does
    /// not exist or has not ended (nothing is deleted then).
    pub async fn purge_job(&self, id: &str) -> StoreResult<Option<Vec<String>>> {
        let mut tx = self.pool.begin().await?;
        let status: Option<String> = sqlx::query_scalar("SELECT status FROM jobs WHERE id = ?")
            .bind(id)
            .fetch_optional(&mut *tx)
            .await?;
        if !status
            .and_then(|s| JobStatus::parse(&s))
            .is_some_and(JobStatus::is_final)
        {
            tx.rollback().await?;
            return Ok(None);
        }
        let primitives: Vec<String> =
            sqlx::query_scalar("SELECT id FROM primitives WHERE job_id = ?")
                .bind(id)
                .fetch_all(&mut *tx)
                .await?;
        for p in &primitives {
            delete_primitive_rows(&mut tx, p).await?;
        }
        delete_reach_rows(&mut tx, id).await?;
        sqlx::query("DELETE FROM jobs WHERE id = ?")
            .bind(id)
            .execute(&mut *tx)
            .await?;
        tx.commit().await?;
        Ok(Some(primitives))
    }

    /// The problem a job was submitted with (its stored JSON text).
    pub async fn job_problem(&self, id: &str) -> StoreResult<Option<String>> {
        let row = sqlx::query("SELECT problem FROM jobs WHERE id = ?")
            .bind(id)
            .fetch_optional(&self.pool)
            .await?;
        Ok(row.map(|r| r.get(0)))
    }

    pub async fn cancel_requested(&self, id: &str) -> StoreResult<bool> {
        let row = sqlx::query("SELECT cancel_requested FROM jobs WHERE id = ?")
            .bind(id)
            .fetch_optional(&self.pool)
            .await?;
        Ok(row.is_some_and(|r| r.get::<i64, _>(0) != 0))
    }

    /// Start-up recovery: jobs left `running` by a dead process are queued again, or failed
    /// once they have been started `max_attempts` times. Returns (re-queued, failed).
    pub async fn recover(&self, max_attempts: u32) -> StoreResult<(u64, u64)> {
        let failed = sqlx::query(
            "UPDATE jobs SET status = 'failed', finished_at = ?, \
             error = 'the service stopped while this job ran, ' || attempts || ' times; not retried' \
             WHERE status = 'running' AND cancel_requested = 0 AND attempts >= ?",
        )
        .bind(now_rfc3339())
        .bind(i64::from(max_attempts))
        .execute(&self.pool)
        .await?
        .rows_affected();
        let requeued = sqlx::query(
            "UPDATE jobs SET status = CASE WHEN cancel_requested = 1 THEN 'cancelled' ELSE 'queued' END, \
             progress = NULL WHERE status = 'running'",
        )
        .execute(&self.pool)
        .await?
        .rows_affected();
        Ok((requeued, failed))
    }

    pub async fn primitive(&self, id: &str) -> StoreResult<Option<(PrimitiveRecord, String)>> {
        let row = sqlx::query(concat!(
            "SELECT ",
            primitive_columns!(),
            ", document FROM primitives WHERE id = ?"
        ))
        .bind(id)
        .fetch_optional(&self.pool)
        .await?;
        Ok(row.map(|r| (primitive_from_row(&r), r.get("document"))))
    }

    /// Primitives after the cursor that pass `filter`, in `seq` order.
    pub async fn primitives(
        &self,
        filter: &PrimitiveFilter,
        after_seq: i64,
        limit: i64,
    ) -> StoreResult<Vec<PrimitiveRecord>> {
        let sql = format!(
            concat!(
                "SELECT ",
                primitive_columns!(),
                " FROM primitives WHERE {} ORDER BY seq LIMIT ?"
            ),
            PRIMITIVE_FILTER
        );
        let rows = filter
            .bind(sqlx::query(sqlx::AssertSqlSafe(sql)), after_seq)
            .bind(limit)
            .fetch_all(&self.pool)
            .await?;
        Ok(rows.iter().map(primitive_from_row).collect())
    }

    /// `(seq, id, initial_set JSON)` of the primitives after the cursor that pass `filter`:
    /// the slim scan behind `contains_state`.
    pub async fn initial_sets(
        &self,
        filter: &PrimitiveFilter,
        after_seq: i64,
        limit: i64,
    ) -> StoreResult<Vec<(i64, String, String)>> {
        let sql = format!(
            "SELECT seq, id, initial_set FROM primitives WHERE {PRIMITIVE_FILTER} ORDER BY seq LIMIT ?"
        );
        let rows = filter
            .bind(sqlx::query(sqlx::AssertSqlSafe(sql)), after_seq)
            .bind(limit)
            .fetch_all(&self.pool)
            .await?;
        Ok(rows
            .iter()
            .map(|r| (r.get("seq"), r.get("id"), r.get("initial_set")))
            .collect())
    }

    /// The records of the given primitives, in `seq` order.
    pub async fn primitives_by_id(&self, ids: &[String]) -> StoreResult<Vec<PrimitiveRecord>> {
        let ids = serde_json::to_string(ids).expect("ids serialize");
        let rows = sqlx::query(concat!(
            "SELECT ",
            primitive_columns!(),
            " FROM primitives WHERE id IN (SELECT value FROM json_each(?)) ORDER BY seq"
        ))
        .bind(ids)
        .fetch_all(&self.pool)
        .await?;
        Ok(rows.iter().map(primitive_from_row).collect())
    }

    /// Time-interval sets of a primitive overlapping `[from, to]`, in time order.
    pub async fn reachable_sets(
        &self,
        id: &str,
        from: f64,
        to: f64,
    ) -> StoreResult<Vec<StoredSet>> {
        let rows = sqlx::query(
            "SELECT idx, t0, t1, set_json, hull_json FROM reachable_sets \
             WHERE primitive_id = ? AND t1 >= ? AND t0 <= ? ORDER BY idx",
        )
        .bind(id)
        .bind(from)
        .bind(to)
        .fetch_all(&self.pool)
        .await?;
        Ok(rows
            .iter()
            .map(|r| stored_set_from_row(r, "interval"))
            .collect())
    }

    pub async fn count_jobs(&self, status: Option<JobStatus>) -> StoreResult<i64> {
        let row = sqlx::query(concat!(
            "SELECT COUNT(*) FROM jobs WHERE ? IS NULL OR ",
            shown_status!(),
            " = ?"
        ))
        .bind(status.map(JobStatus::as_str))
        .bind(status.map(JobStatus::as_str))
        .fetch_one(&self.pool)
        .await?;
        Ok(row.get(0))
    }

    pub async fn count_primitives(&self) -> StoreResult<i64> {
        let row = sqlx::query("SELECT COUNT(*) FROM primitives")
            .fetch_one(&self.pool)
            .await?;
        Ok(row.get(0))
    }
}

/// Deletes a primitive and its reachable sets; the number of sets, or `None` if there was no
/// such primitive.
async fn delete_primitive_rows(tx: &mut SqliteConnection, id: &str) -> StoreResult<Option<u64>> {
    let sets = sqlx::query("DELETE FROM reachable_sets WHERE primitive_id = ?")
        .bind(id)
        .execute(&mut *tx)
        .await?
        .rows_affected();
    let gone = sqlx::query("DELETE FROM primitives WHERE id = ?")
        .bind(id)
        .execute(&mut *tx)
        .await?
        .rows_affected();
    Ok((gone > 0).then_some(sets))
}

/// Deletes a reachability job's result and its sets; whether there was one.
async fn delete_reach_rows(tx: &mut SqliteConnection, job_id: &str) -> StoreResult<bool> {
    sqlx::query("DELETE FROM reach_sets WHERE job_id = ?")
        .bind(job_id)
        .execute(&mut *tx)
        .await?;
    let gone = sqlx::query("DELETE FROM reach_results WHERE job_id = ?")
        .bind(job_id)
        .execute(&mut *tx)
        .await?
        .rows_affected();
    Ok(gone > 0)
}

async fn insert_primitive(
    tx: &mut SqliteConnection,
    job: &ClaimedJob,
    primitive_id: &str,
    rows: &PrimitiveRows,
) -> StoreResult<()> {
    sqlx::query(
        "INSERT INTO primitives (id, seq, job_id, name, tags, model, algorithm, csize, valid, \
         initial_set, final_set, target, time_horizon, document, created_at) \
         VALUES (?, (SELECT COALESCE(MAX(seq), 0) + 1 FROM primitives), ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
    )
    .bind(primitive_id)
    .bind(&job.id)
    .bind(&job.name)
    .bind(serde_json::to_string(&job.tags).unwrap_or_else(|_| "[]".into()))
    .bind(&rows.model)
    .bind(&rows.algorithm)
    .bind(rows.csize)
    .bind(i64::from(rows.valid))
    .bind(&rows.initial_set)
    .bind(&rows.final_set)
    .bind(&rows.target)
    .bind(rows.time_horizon)
    .bind(&rows.document)
    .bind(now_rfc3339())
    .execute(&mut *tx)
    .await?;
    for s in &rows.sets {
        sqlx::query(
            "INSERT INTO reachable_sets (primitive_id, idx, t0, t1, set_json, hull_json) \
             VALUES (?, ?, ?, ?, ?, ?)",
        )
        .bind(primitive_id)
        .bind(s.index as i64)
        .bind(s.t0)
        .bind(s.t1)
        .bind(&s.set_json)
        .bind(&s.hull_json)
        .execute(&mut *tx)
        .await?;
    }
    Ok(())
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
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("migrations");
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
        let embedded: Vec<_> = migrator().iter().map(key).collect();
        let expected: Vec<_> = from_dir.iter().map(key).collect();
        assert_eq!(embedded.len(), 6);
        assert_eq!(embedded, expected);
    }

    /// Claims are atomic and ordered by priority then submission; recovery re-queues a job
    /// left running until it has been started `max_attempts` times, then fails it.
    #[test]
    fn claim_order_and_recovery_with_attempt_cap() {
        block_on(async {
            let s = Store::in_memory().await.unwrap();
            s.insert_job("a", JobKind::Synthesis, None, &[], 0, "{}")
                .await
                .unwrap();
            s.insert_job(
                "b",
                JobKind::Synthesis,
                Some("high"),
                &["x".into()],
                5,
                "{}",
            )
            .await
            .unwrap();
            assert_eq!(s.claim().await.unwrap().unwrap().id, "b");
            assert_eq!(s.claim().await.unwrap().unwrap().id, "a");
            assert!(s.claim().await.unwrap().is_none());
            // Both were running when "the process died".
            assert_eq!(s.recover(2).await.unwrap(), (2, 0));
            assert_eq!(s.job("a").await.unwrap().unwrap().status, JobStatus::Queued);
            let again = s.claim().await.unwrap().unwrap();
            assert_eq!((again.id.as_str(), again.attempts), ("b", 2));
            assert_eq!(s.recover(2).await.unwrap(), (0, 1));
            let b = s.job("b").await.unwrap().unwrap();
            assert_eq!(b.status, JobStatus::Failed);
            assert!(b.error.unwrap().contains("2 times"));
            // Cancelling: a queued job is cancelled at once and never claimed.
            let a = s.cancel("a").await.unwrap().unwrap();
            assert_eq!(a.status, JobStatus::Cancelled);
            assert!(s.claim().await.unwrap().is_none());
            assert!(s.cancel("nope").await.unwrap().is_none());
        });
    }
}
