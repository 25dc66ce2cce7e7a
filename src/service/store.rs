//! The store (sqlx): jobs with their leases, motion primitives and their reachable sets,
//! reachability results, libraries, the graph, plans. Two backends behind one interface
//! ([`Backend`]): SQLite (embedded, WAL, foreign keys; the default) and PostgreSQL (for several
//! machines). Statements are runtime-checked and written once in SQLite's syntax
//! ([`dialect`]), so a fresh clone builds without a database.

use std::path::Path;

use serde::{Deserialize, Serialize};
use sqlx::Row;
use sqlx::any::{AnyPoolOptions, AnyRow};
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions};
use sqlx::{AnyConnection, AnyPool};

mod dialect;
pub use dialect::Backend;
use dialect::{AnyQuery, AnyQueryScalar};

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
    /// The last progress report: phase, step, steps, iteration, cost, elapsed_seconds; while an
    /// iPGSC/iPROC job runs (and after it failed), `trust_region_history` with the iterations
    /// reported so far (single-job answers only).
    #[schema(value_type = Option<Object>)]
    pub progress: Option<serde_json::Value>,
    pub error: Option<String>,
    /// A synthesis whose controller failed its checks: the checks with their margins
    /// (api/controller.md `checks`).
    #[schema(value_type = Option<Object>)]
    pub checks: Option<serde_json::Value>,
    pub primitive_id: Option<String>,
    /// The worker process that holds the job's lease (running) or held it last (ended):
    /// `w-<host>-<pid>-<random>`.
    pub worker: Option<String>,
    /// The name of the token that submitted the job (`None`: submitted with `auth = "none"`).
    pub owner: Option<String>,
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
    /// The owner of the job that made it (or of the import that brought it).
    pub owner: Option<String>,
    #[serde(skip)]
    pub seq: i64,
}

/// Which queued jobs a claim may take.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum ClaimPool {
    Any,
    /// Those that have not run past the express lane's limit.
    NotExpressTried,
}

/// A job to queue.
#[derive(Debug, Clone, Copy)]
pub struct NewJob<'a> {
    pub id: &'a str,
    pub kind: JobKind,
    pub name: Option<&'a str>,
    pub tags: &'a [String],
    pub priority: i64,
    /// The problem (JSON text).
    pub problem: &'a str,
    /// The submitting token's name (`None` with `auth = "none"`).
    pub owner: Option<&'a str>,
}

impl<'a> NewJob<'a> {
    /// A job of `kind` with no name, tags, priority or owner.
    pub fn plain(id: &'a str, kind: JobKind, problem: &'a str) -> NewJob<'a> {
        NewJob {
            id,
            kind,
            name: None,
            tags: &[],
            priority: 0,
            problem,
            owner: None,
        }
    }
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
    /// The worker holding the job's lease; only it may report progress or finish the job.
    pub worker_id: String,
}

/// What [`Store::requeue_expired`] did with running jobs whose lease had ended.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Expired {
    /// Queued again (attempts left).
    pub requeued: u64,
    /// Failed: started `max_attempts` times.
    pub failed: u64,
    /// Cancelled: their cancellation was requested while they ran.
    pub cancelled: u64,
}

/// A lease still held after a heartbeat: the job, and whether its cancellation was requested
/// (through any process's API).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct HeldLease {
    pub job_id: String,
    pub cancel_requested: bool,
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
macro_rules! primitive_filter {
    ($tag_elements:literal) => {
        concat!(
            "seq > ? AND (? IS NULL OR model = ?) \
             AND (? IS NULL OR EXISTS (SELECT 1 FROM ",
            $tag_elements,
            " WHERE value = ?)) \
             AND (? IS NULL OR algorithm = ?) AND (? IS NULL OR valid = ?) \
             AND (? IS NULL OR csize >= ?) AND (? IS NULL OR csize <= ?) \
             AND (? IS NULL OR created_at >= ?) AND (? IS NULL OR created_at < ?)"
        )
    };
}

/// [`primitive_filter!`] in a backend's dialect (the elements of the JSON array `tags`).
fn primitive_filter(backend: Backend) -> &'static str {
    match backend {
        Backend::Sqlite => primitive_filter!("json_each(primitives.tags)"),
        Backend::Postgres => {
            primitive_filter!("jsonb_array_elements_text(primitives.tags::jsonb) AS t(value)")
        }
    }
}

impl PrimitiveFilter {
    /// The filter applied to a record in Rust, exactly as [`primitive_filter!`] in SQL (the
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

    /// Binds the cursor and the filter to a query over [`primitive_filter!`].
    fn bind<'q>(&'q self, q: AnyQuery<'q>, after_seq: i64) -> AnyQuery<'q> {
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

/// UTC time as RFC 3339 with milliseconds.
pub fn now_rfc3339() -> String {
    rfc3339_of_ms(now_ms())
}

/// Milliseconds since 1970-01-01 UTC on this machine's clock.
pub fn now_ms() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as i64)
}

/// `YYYY-MM-DDTHH:MM:SS.mmmZ` of a time in milliseconds since 1970-01-01 UTC.
pub fn rfc3339_of_ms(ms: i64) -> String {
    let secs = ms.div_euclid(1000);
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
        ms.rem_euclid(1000)
    )
}

/// Days since 1970-01-01 of a civil date (the inverse of the date part of [`rfc3339_of_ms`];
/// H. Hinnant's algorithm). `None` for a month or day out of range.
pub fn days_from_civil(year: i64, month: i64, day: i64) -> Option<i64> {
    let leap = year % 4 == 0 && (year % 100 != 0 || year % 400 == 0);
    let month_days = [
        31,
        if leap { 29 } else { 28 },
        31,
        30,
        31,
        30,
        31,
        31,
        30,
        31,
        30,
        31,
    ];
    if !(1..=12).contains(&month) || day < 1 || day > month_days[(month - 1) as usize] {
        return None;
    }
    let y = if month <= 2 { year - 1 } else { year };
    let era = y.div_euclid(400);
    let yoe = y - era * 400;
    let mp = (month + 9) % 12;
    let doy = (153 * mp + 2) / 5 + day - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    Some(era * 146_097 + doe - 719_468)
}

fn tags_of(text: &str) -> Vec<String> {
    serde_json::from_str(text).unwrap_or_default()
}

fn job_from_row(r: &AnyRow) -> JobRecord {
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
        worker: r.get("worker_id"),
        owner: r.get("owner"),
        seq: r.get("seq"),
    }
}

/// A row with the columns `idx, t0, t1, set_json, hull_json`.
fn stored_set_from_row(r: &AnyRow, kind: &'static str) -> StoredSet {
    StoredSet {
        kind,
        index: r.get::<i64, _>("idx") as usize,
        t0: r.get("t0"),
        t1: r.get("t1"),
        set_json: r.get("set_json"),
        hull_json: r.get("hull_json"),
    }
}

fn primitive_from_row(r: &AnyRow) -> PrimitiveRecord {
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
        owner: r.get("owner"),
        seq: r.get("seq"),
    }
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

/// The schema migrations in `migrations/sqlite/` and `migrations/postgres/`, embedded in the
/// binary. Written out instead of `sqlx::migrate!` so that sqlx's macro crate (which compiles a
/// second SQLite driver for the host) stays out of the build; the version, description and
/// checksum (SHA-384 of the SQL) are those `migrate!` gives, so stores created by either accept
/// the other. A test checks these lists against sqlx's own reading of the directories.
const SQLITE_MIGRATIONS: [(i64, &str, &str); 8] = [
    (
        1,
        "init",
        include_str!("../../migrations/sqlite/0001_init.sql"),
    ),
    (
        2,
        "reach results",
        include_str!("../../migrations/sqlite/0002_reach_results.sql"),
    ),
    (
        3,
        "job checks",
        include_str!("../../migrations/sqlite/0003_job_checks.sql"),
    ),
    (
        4,
        "idempotency keys",
        include_str!("../../migrations/sqlite/0004_idempotency_keys.sql"),
    ),
    (
        5,
        "automaton",
        include_str!("../../migrations/sqlite/0005_automaton.sql"),
    ),
    (
        6,
        "plans",
        include_str!("../../migrations/sqlite/0006_plans.sql"),
    ),
    (
        7,
        "leases",
        include_str!("../../migrations/sqlite/0007_leases.sql"),
    ),
    (
        8,
        "access",
        include_str!("../../migrations/sqlite/0008_access.sql"),
    ),
];

const POSTGRES_MIGRATIONS: [(i64, &str, &str); 2] = [
    (
        1,
        "init",
        include_str!("../../migrations/postgres/0001_init.sql"),
    ),
    (
        2,
        "access",
        include_str!("../../migrations/postgres/0002_access.sql"),
    ),
];

/// How long a SQLite statement waits for another connection's (or process's) write to end.
const SQLITE_BUSY_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(10);

/// `sqlite:` and the absolute path, percent-encoded where a URL or sqlx's reading of it would
/// change the name (`%`, `?`, `#`, spaces, non-ASCII).
fn sqlite_url(path: &Path) -> StoreResult<String> {
    let text = path.to_str().ok_or_else(|| {
        sqlx::Error::Configuration(
            format!("{}: the path is not valid UTF-8", path.display()).into(),
        )
    })?;
    let mut url = String::from("sqlite:");
    for b in text.bytes() {
        if b.is_ascii_alphanumeric() || b"/._-~".contains(&b) {
            url.push(b as char);
        } else {
            url.push_str(&format!("%{b:02X}"));
        }
    }
    Ok(url)
}

/// A database URL with its password replaced by `***` (for messages and logs).
pub fn redacted_url(url: &str) -> String {
    let Some((scheme, rest)) = url.split_once("://") else {
        return url.to_string();
    };
    let (authority, path) = rest.split_at(rest.find('/').unwrap_or(rest.len()));
    match authority.rsplit_once('@') {
        Some((user_info, host)) => {
            let user = user_info.split(':').next().unwrap_or("");
            let hidden = if user_info.contains(':') { ":***" } else { "" };
            format!("{scheme}://{user}{hidden}@{host}{path}")
        }
        None => url.to_string(),
    }
}

mod automaton;
mod plans;
mod tokens;
pub use automaton::{
    GraphChange, GraphRow, LibraryDeletion, LibraryMemberRecord, LibraryRecord, LibrarySource,
    MemberCounts, NewMember, NewPrimitive, PrimitiveChanges,
};
pub use plans::PlanRecord;
pub use tokens::{NewToken, Role, StoredToken, TokenQuotas, TokenRecord};

fn migrator(backend: Backend) -> sqlx::migrate::Migrator {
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
    let known = SQLITE_MIGRATIONS.len() as i64;
    if summary.schema_version > known {
        return Err(format!(
            "{} has schema version {}, newer than this reachsynth ({known})",
            path.display(),
            summary.schema_version
        ));
    }
    Ok(summary)
}

/// A process's hold on a data directory: an OS lock on `dir/reachsynth.lock` (released when
/// the process ends, also by `kill -9`). Processes that use the database (`serve`, `worker`)
/// share it; `restore`, which replaces the database file, needs it alone.
#[derive(Debug)]
pub struct DataDirLock {
    _file: std::fs::File,
    pub path: std::path::PathBuf,
}

impl DataDirLock {
    fn open(dir: &Path) -> Result<(std::fs::File, std::path::PathBuf), String> {
        std::fs::create_dir_all(dir)
            .map_err(|e| format!("cannot create the data directory {}: {e}", dir.display()))?;
        let path = dir.join("reachsynth.lock");
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(|e| format!("cannot open the lock file {}: {e}", path.display()))?;
        Ok((file, path))
    }

    /// A shared hold (several `serve` and `worker` processes on one database).
    pub fn acquire_shared(dir: &Path) -> Result<DataDirLock, String> {
        let (file, path) = Self::open(dir)?;
        match file.try_lock_shared() {
            Ok(()) => Ok(DataDirLock { _file: file, path }),
            Err(std::fs::TryLockError::WouldBlock) => Err(format!(
                "the data directory {} is being restored (lock file {}); try again when the \
                 restore has ended",
                dir.display(),
                path.display()
            )),
            Err(std::fs::TryLockError::Error(e)) => {
                Err(format!("cannot lock {}: {e}", path.display()))
            }
        }
    }

    /// The directory alone, or an error saying it is in use.
    pub fn acquire(dir: &Path) -> Result<DataDirLock, String> {
        let (file, path) = Self::open(dir)?;
        match file.try_lock() {
            Ok(()) => Ok(DataDirLock { _file: file, path }),
            Err(std::fs::TryLockError::WouldBlock) => Err(format!(
                "the data directory {} is in use by a reachsynth process (serve or worker; lock \
                 file {}); stop it or choose another --data-dir",
                dir.display(),
                path.display()
            )),
            Err(std::fs::TryLockError::Error(e)) => {
                Err(format!("cannot lock {}: {e}", path.display()))
            }
        }
    }
}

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

    /// Inserts a queued job.
    pub async fn insert_job(&self, job: &NewJob<'_>) -> StoreResult<JobRecord> {
        let tags = serde_json::to_string(job.tags).unwrap_or_else(|_| "[]".into());
        let row = self.insert_job_row(job, &tags, None).await?;
        self.announce_jobs().await?;
        Ok(job_from_row(&row))
    }

    /// The INSERT of a queued job (`tags` as JSON text), returning the job as inserted (a
    /// worker may claim it before a separate read).
    async fn insert_job_row(
        &self,
        job: &NewJob<'_>,
        tags: &str,
        idempotency_key: Option<&str>,
    ) -> StoreResult<AnyRow> {
        self.query(concat!(
            "INSERT INTO jobs (id, seq, kind, status, name, tags, priority, problem, created_at, \
             idempotency_key, owner) \
             VALUES (?, (SELECT COALESCE(MAX(seq), 0) + 1 FROM jobs), ?, 'queued', ?, ?, ?, ?, ?, ?, ?) \
             RETURNING ",
            job_columns!()
        ))
        .bind(job.id)
        .bind(job.kind.as_str())
        .bind(job.name)
        .bind(tags)
        .bind(job.priority)
        .bind(job.problem)
        .bind(now_rfc3339())
        .bind(idempotency_key)
        .bind(job.owner)
        .fetch_one(&self.pool)
        .await
    }

    /// [`Store::insert_job`] under an idempotency key: the first submission with `key` is
    /// inserted; a later one gets the first job back, as [`Submitted::Replayed`] when it is the
    /// same request (kind, name, tags, priority, problem text and owner) and
    /// [`Submitted::KeyReused`] otherwise.
    pub async fn insert_job_once(&self, key: &str, job: &NewJob<'_>) -> StoreResult<Submitted> {
        let tags_text = serde_json::to_string(job.tags).unwrap_or_else(|_| "[]".into());
        // Two attempts: a concurrent first submission with the same key makes the insert
        // fail on the unique index; the second attempt finds it.
        for _ in 0..2 {
            let existing = self.query(
                "SELECT id, kind, name, tags, priority, problem, owner FROM jobs WHERE idempotency_key = ?",
            )
            .bind(key)
            .fetch_optional(&self.pool)
            .await?;
            if let Some(r) = existing {
                let same = r.get::<String, _>("kind") == job.kind.as_str()
                    && r.get::<Option<String>, _>("name").as_deref() == job.name
                    && r.get::<String, _>("tags") == tags_text
                    && r.get::<i64, _>("priority") == job.priority
                    && r.get::<String, _>("problem") == job.problem
                    && r.get::<Option<String>, _>("owner").as_deref() == job.owner;
                let job_id: String = r.get("id");
                let job = self.job(&job_id).await?.ok_or(sqlx::Error::RowNotFound)?;
                return Ok(if same {
                    Submitted::Replayed(job)
                } else {
                    Submitted::KeyReused(job)
                });
            }
            let inserted = self.insert_job_row(job, &tags_text, Some(key)).await;
            match inserted {
                Ok(row) => {
                    self.announce_jobs().await?;
                    return Ok(Submitted::New(job_from_row(&row)));
                }
                Err(sqlx::Error::Database(e)) if e.is_unique_violation() => continue,
                Err(e) => return Err(e),
            }
        }
        Err(sqlx::Error::Protocol(format!(
            "idempotency key {key}: neither inserted nor found"
        )))
    }

    pub async fn job(&self, id: &str) -> StoreResult<Option<JobRecord>> {
        let row = self
            .query(concat!(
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
        let rows = self
            .query(concat!(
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

    /// Atomically takes the next job in fair order, marks it running and leases it to
    /// `worker` for `lease` (on the database's clock); `started_at` keeps the first start,
    /// `attempts` counts the starts. Fair order (api/service.md "Fair scheduling"): among the
    /// owners with queued jobs and fewer running jobs than their cap (the largest
    /// `max_running_jobs` of their live tokens, else `owner_cap`; jobs without an owner have
    /// none), the one with the fewest running jobs, then the one that started a job least
    /// recently (never first); then that owner's highest-priority, oldest job. On PostgreSQL,
    /// concurrent claims skip each other's locked rows (`FOR UPDATE SKIP LOCKED`) instead of
    /// waiting; SQLite serializes writers.
    pub async fn claim(
        &self,
        worker: &str,
        lease: std::time::Duration,
        owner_cap: Option<i64>,
    ) -> StoreResult<Option<ClaimedJob>> {
        self.claim_from(ClaimPool::Any, worker, lease, owner_cap)
            .await
    }

    /// [`Store::claim`] for an express worker: only jobs that have not yet run past the
    /// express lane's time limit ([`Store::requeue_after_express_trial`]).
    pub async fn claim_express(
        &self,
        worker: &str,
        lease: std::time::Duration,
        owner_cap: Option<i64>,
    ) -> StoreResult<Option<ClaimedJob>> {
        self.claim_from(ClaimPool::NotExpressTried, worker, lease, owner_cap)
            .await
    }

    async fn claim_from(
        &self,
        from: ClaimPool,
        worker: &str,
        lease: std::time::Duration,
        owner_cap: Option<i64>,
    ) -> StoreResult<Option<ClaimedJob>> {
        let sql = match (self.backend, from) {
            (Backend::Sqlite, ClaimPool::Any) => fair_claim!(sqlite, ""),
            (Backend::Sqlite, ClaimPool::NotExpressTried) => {
                fair_claim!(sqlite, " AND express_tried = 0")
            }
            (Backend::Postgres, ClaimPool::Any) => fair_claim!(postgres, ""),
            (Backend::Postgres, ClaimPool::NotExpressTried) => {
                fair_claim!(postgres, " AND express_tried = 0")
            }
        };
        // `started_at` is the database's clock when the claim runs: a time taken before the
        // statement would be early by however long it waited for SQLite's write lock, and a
        // job could seem to start before the one it waited for ended.
        //
        // The owner cap counts running jobs in the claim's own snapshot, so two claims must not
        // run side by side: on PostgreSQL (READ COMMITTED, row locks on different jobs) both
        // would count the same running jobs and together exceed the cap. A transaction-scoped
        // advisory lock serializes the claims; the UPDATE, a new statement, then sees every
        // claim committed before it. SQLite serializes writers by itself.
        let mut tx = self.pool.begin().await?;
        if self.backend == Backend::Postgres {
            self.query("SELECT pg_advisory_xact_lock(?)")
                .bind(CLAIM_ADVISORY_LOCK)
                .execute(&mut *tx)
                .await?;
        }
        let row = self
            .query(sql)
            .bind(worker)
            .bind(lease_ms(lease))
            .bind(owner_cap.unwrap_or(i64::MAX))
            .fetch_optional(&mut *tx)
            .await?;
        tx.commit().await?;
        Ok(row.map(|r| ClaimedJob {
            id: r.get("id"),
            kind: JobKind::from_stored(&r.get::<String, _>("kind")),
            problem: r.get("problem"),
            name: r.get("name"),
            tags: tags_of(&r.get::<String, _>("tags")),
            attempts: r.get("attempts"),
            worker_id: worker.to_string(),
        }))
    }

    /// Hands a job that ran on an express worker past the lane's time limit back to the queue
    /// for the regular workers: queued, not counted as an attempt, its trial's start and
    /// progress forgotten, never again for an express worker. `false` if `job.worker_id` no
    /// longer holds its lease.
    pub async fn requeue_after_express_trial(&self, job: &ClaimedJob) -> StoreResult<bool> {
        let r = self
            .query(
                "UPDATE jobs SET status = 'queued', express_tried = 1, attempts = attempts - 1, \
                 started_at = NULL, progress = NULL, worker_id = NULL, lease_expires_at = NULL \
                 WHERE id = ? AND status = 'running' AND worker_id = ?",
            )
            .bind(&job.id)
            .bind(&job.worker_id)
            .execute(&self.pool)
            .await?;
        if r.rows_affected() > 0 {
            self.announce_jobs().await?;
        }
        Ok(r.rows_affected() > 0)
    }

    /// Whether a job was submitted under this idempotency key.
    pub async fn idempotency_key_used(&self, key: &str) -> StoreResult<bool> {
        let n: i64 = self
            .query_scalar("SELECT COUNT(*) FROM jobs WHERE idempotency_key = ?")
            .bind(key)
            .fetch_one(&self.pool)
            .await?;
        Ok(n > 0)
    }

    /// Queued jobs of `owner`.
    pub async fn queued_jobs_of(&self, owner: &str) -> StoreResult<i64> {
        self.query_scalar("SELECT COUNT(*) FROM jobs WHERE owner = ? AND status = 'queued'")
            .bind(owner)
            .fetch_one(&self.pool)
            .await
    }

    /// Extends every lease `worker` holds to `lease` from now; answers the leases it still
    /// holds (a job missing from the answer was taken away: re-queued after its lease ended,
    /// or finished) with their cancellation requests. One statement per worker process.
    pub async fn heartbeat(
        &self,
        worker: &str,
        lease: std::time::Duration,
    ) -> StoreResult<Vec<HeldLease>> {
        let rows = self
            .query(
                "UPDATE jobs SET lease_expires_at = NOW_MS + ? \
                 WHERE worker_id = ? AND status = 'running' RETURNING id, cancel_requested",
            )
            .bind(lease_ms(lease))
            .bind(worker)
            .fetch_all(&self.pool)
            .await?;
        Ok(rows
            .iter()
            .map(|r| HeldLease {
                job_id: r.get("id"),
                cancel_requested: r.get::<i64, _>("cancel_requested") != 0,
            })
            .collect())
    }

    /// Ends the leases of `workers` now (processes known to be dead), so that the next
    /// [`Store::requeue_expired`] takes their jobs back without waiting; returns how many.
    pub async fn expire_leases_of(&self, workers: &[String]) -> StoreResult<u64> {
        let mut n = 0;
        for w in workers {
            n += self
                .query(
                    "UPDATE jobs SET lease_expires_at = 0 WHERE worker_id = ? AND status = 'running'",
                )
                .bind(w)
                .execute(&self.pool)
                .await?
                .rows_affected();
        }
        Ok(n)
    }

    /// The workers holding leases of running jobs.
    pub async fn lease_holders(&self) -> StoreResult<Vec<String>> {
        self.query_scalar(
            "SELECT DISTINCT worker_id FROM jobs WHERE status = 'running' AND worker_id IS NOT NULL \
             ORDER BY worker_id",
        )
        .fetch_all(&self.pool)
        .await
    }

    /// Takes back running jobs whose lease has ended (their worker died, hung or lost the
    /// database): a job whose cancellation was requested ends `cancelled`; one started
    /// `max_attempts` times fails with an error saying so; the others are queued again (their
    /// progress cleared, `attempts` kept). Safe to run in any number of processes at once: each
    /// statement re-checks the lease of the rows it changes. A running job without a lease (left
    /// by a version without leases) counts as expired.
    pub async fn requeue_expired(&self, max_attempts: u32) -> StoreResult<Expired> {
        let now = now_rfc3339();
        let cancelled = self
            .query(
                "UPDATE jobs SET status = 'cancelled', finished_at = ?, lease_expires_at = NULL \
                 WHERE status = 'running' AND (lease_expires_at IS NULL OR lease_expires_at < NOW_MS) \
                 AND cancel_requested = 1",
            )
            .bind(&now)
            .execute(&self.pool)
            .await?
            .rows_affected();
        let failed = self
            .query(
                "UPDATE jobs SET status = 'failed', finished_at = ?, lease_expires_at = NULL, \
                 error = 'the worker running this job stopped or lost the database ' || attempts || \
                 ' times (its lease ended); not retried' \
                 WHERE status = 'running' AND (lease_expires_at IS NULL OR lease_expires_at < NOW_MS) \
                 AND attempts >= ?",
            )
            .bind(&now)
            .bind(i64::from(max_attempts))
            .execute(&self.pool)
            .await?
            .rows_affected();
        let requeued = self
            .query(
                "UPDATE jobs SET status = 'queued', progress = NULL, worker_id = NULL, \
                 lease_expires_at = NULL \
                 WHERE status = 'running' AND (lease_expires_at IS NULL OR lease_expires_at < NOW_MS)",
            )
            .execute(&self.pool)
            .await?
            .rows_affected();
        if requeued > 0 {
            self.announce_jobs().await?;
        }
        Ok(Expired {
            requeued,
            failed,
            cancelled,
        })
    }

    /// Stores the last progress report of a job `worker` holds; `false` if it no longer holds it.
    pub async fn set_progress(
        &self,
        job: &ClaimedJob,
        progress: &serde_json::Value,
    ) -> StoreResult<bool> {
        let done = self
            .query(
                "UPDATE jobs SET progress = ? WHERE id = ? AND status = 'running' AND worker_id = ?",
            )
            .bind(progress.to_string())
            .bind(&job.id)
            .bind(&job.worker_id)
            .execute(&self.pool)
            .await?
            .rows_affected();
        Ok(done > 0)
    }

    /// Ends a running job as `failed` or `cancelled`, with an error and, for a controller that
    /// failed its checks, the checks (JSON). `false` (nothing changed) if the job's worker no
    /// longer holds its lease: its result is discarded.
    pub async fn finish_without_primitive(
        &self,
        job: &ClaimedJob,
        status: JobStatus,
        error: Option<&str>,
        checks: Option<&str>,
    ) -> StoreResult<bool> {
        let done = self
            .query(
                "UPDATE jobs SET status = ?, error = ?, checks = ?, finished_at = ?, \
                 lease_expires_at = NULL \
                 WHERE id = ? AND status = 'running' AND worker_id = ?",
            )
            .bind(status.as_str())
            .bind(error)
            .bind(checks)
            .bind(now_rfc3339())
            .bind(&job.id)
            .bind(&job.worker_id)
            .execute(&self.pool)
            .await?
            .rows_affected();
        Ok(done > 0)
    }

    /// Hands a running job interrupted by a graceful shutdown back to the queue; the start does
    /// not count as an attempt (`started_at` keeps the first start). `false` if the lease was
    /// no longer held.
    pub async fn requeue_interrupted(&self, job: &ClaimedJob) -> StoreResult<bool> {
        let done = self
            .query(
                "UPDATE jobs SET status = CASE WHEN cancel_requested = 1 THEN 'cancelled' ELSE 'queued' END, \
                 finished_at = CASE WHEN cancel_requested = 1 THEN ? ELSE NULL END, \
                 attempts = GREATEST(attempts - 1, 0), progress = NULL, worker_id = NULL, \
                 lease_expires_at = NULL \
                 WHERE id = ? AND status = 'running' AND worker_id = ?",
            )
            .bind(now_rfc3339())
            .bind(&job.id)
            .bind(&job.worker_id)
            .execute(&self.pool)
            .await?
            .rows_affected();
        if done > 0 {
            self.announce_jobs().await?;
        }
        Ok(done > 0)
    }

    /// Stores the primitive with its reachable sets and marks the job succeeded, in one
    /// transaction (a crash leaves either nothing or everything). `false`, with nothing
    /// stored, if the job's worker no longer holds its lease.
    pub async fn finish_with_primitive(
        &self,
        job: &ClaimedJob,
        primitive_id: &str,
        rows: &PrimitiveRows,
    ) -> StoreResult<bool> {
        let mut tx = self.pool.begin().await?;
        // First: the counter's row lock orders primitive changes ([`bump_change`]).
        bump_change(self.backend, &mut tx, "primitives").await?;
        // Then the job row: on PostgreSQL this takes its row lock, so no process re-queues it
        // between the check and the commit.
        if !mark_succeeded(self.backend, &mut tx, job, Some(primitive_id)).await? {
            tx.rollback().await?;
            return Ok(false);
        }
        insert_primitive(self.backend, &mut tx, job, primitive_id, rows).await?;
        tx.commit().await?;
        Ok(true)
    }

    /// Stores the result of a reachability job and marks it succeeded, in one transaction;
    /// `false`, with nothing stored, if the job's worker no longer holds its lease.
    pub async fn finish_with_reach_result(
        &self,
        job: &ClaimedJob,
        stats: &str,
        options: &str,
        sets: &[StoredSet],
    ) -> StoreResult<bool> {
        let job_id = job.id.as_str();
        let mut tx = self.pool.begin().await?;
        if !mark_succeeded(self.backend, &mut tx, job, None).await? {
            tx.rollback().await?;
            return Ok(false);
        }
        self.query(
            "INSERT INTO reach_results (job_id, stats, options, created_at) VALUES (?, ?, ?, ?)",
        )
        .bind(job_id)
        .bind(stats)
        .bind(options)
        .bind(now_rfc3339())
        .execute(&mut *tx)
        .await?;
        for chunk in sets.chunks(ROWS_PER_INSERT) {
            let sql = multi_row_insert(
                "INSERT INTO reach_sets (job_id, kind, idx, t0, t1, set_json, hull_json) VALUES ",
                7,
                chunk.len(),
            );
            let mut q = self.backend.dynamic_query(&sql);
            for s in chunk {
                q = q
                    .bind(job_id)
                    .bind(s.kind)
                    .bind(s.index as i64)
                    .bind(s.t0)
                    .bind(s.t1)
                    .bind(&s.set_json)
                    .bind(&s.hull_json);
            }
            q.execute(&mut *tx).await?;
        }
        tx.commit().await?;
        Ok(true)
    }

    /// A change counter ([`Store::bump_change`]): compare it with the value seen before to
    /// learn whether another process changed what it counts.
    pub async fn change_counter(&self, name: &str) -> StoreResult<i64> {
        Ok(self
            .query_scalar::<i64>("SELECT counter FROM changes WHERE name = ?")
            .bind(name)
            .fetch_optional(&self.pool)
            .await?
            .unwrap_or(0))
    }

    /// `(stats, options)` of a reachability job's result.
    pub async fn reach_result(&self, job_id: &str) -> StoreResult<Option<(String, String)>> {
        let row = self
            .query("SELECT stats, options FROM reach_results WHERE job_id = ?")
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
        let rows = self
            .query(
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
        self.query(
            "UPDATE jobs SET status = 'cancelled', finished_at = ? WHERE id = ? AND status = 'queued'",
        )
        .bind(now_rfc3339())
        .bind(id)
        .execute(&self.pool)
        .await?;
        self.query("UPDATE jobs SET cancel_requested = 1 WHERE id = ? AND status = 'running'")
            .bind(id)
            .execute(&self.pool)
            .await?;
        self.job(id).await
    }

    /// Deletes a primitive with its reachable sets, occupancies and edges. Its job keeps `primitive_id` as history. Returns the
    /// number of reachable sets deleted, or `None` if there was no such primitive.
    pub async fn delete_primitive(&self, id: &str) -> StoreResult<Option<u64>> {
        let mut tx = self.pool.begin().await?;
        // First: the counter's row lock orders primitive changes ([`bump_change`]).
        bump_change(self.backend, &mut tx, "primitives").await?;
        let Some(sets) = delete_primitive_rows(self.backend, &mut tx, id).await? else {
            tx.rollback().await?;
            return Ok(None);
        };
        tx.commit().await?;
        Ok(Some(sets))
    }

    /// Deletes the result of a reachability job (its sets with it); `false` if it had none.
    pub async fn delete_reach_result(&self, job_id: &str) -> StoreResult<bool> {
        let mut tx = self.pool.begin().await?;
        let gone = delete_reach_rows(self.backend, &mut tx, job_id).await?;
        tx.commit().await?;
        Ok(gone)
    }

    /// Deletes an ended job with everything it produced (its primitives with their sets, its
    /// reachability result); returns the deleted primitives' ids, or `None` if the job does
    /// not exist or has not ended (nothing is deleted then).
    pub async fn purge_job(&self, id: &str) -> StoreResult<Option<Vec<String>>> {
        let mut tx = self.pool.begin().await?;
        // First: the counter's row lock orders primitive changes ([`bump_change`]).
        bump_change(self.backend, &mut tx, "primitives").await?;
        let status: Option<String> = self
            .query_scalar("SELECT status FROM jobs WHERE id = ?")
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
        let primitives: Vec<String> = self
            .query_scalar("SELECT id FROM primitives WHERE job_id = ?")
            .bind(id)
            .fetch_all(&mut *tx)
            .await?;
        for p in &primitives {
            delete_primitive_rows(self.backend, &mut tx, p).await?;
        }
        delete_reach_rows(self.backend, &mut tx, id).await?;
        self.query("DELETE FROM jobs WHERE id = ?")
            .bind(id)
            .execute(&mut *tx)
            .await?;
        tx.commit().await?;
        Ok(Some(primitives))
    }

    /// The problem a job was submitted with (its stored JSON text).
    pub async fn job_problem(&self, id: &str) -> StoreResult<Option<String>> {
        let row = self
            .query("SELECT problem FROM jobs WHERE id = ?")
            .bind(id)
            .fetch_optional(&self.pool)
            .await?;
        Ok(row.map(|r| r.get(0)))
    }

    pub async fn cancel_requested(&self, id: &str) -> StoreResult<bool> {
        let row = self
            .query("SELECT cancel_requested FROM jobs WHERE id = ?")
            .bind(id)
            .fetch_optional(&self.pool)
            .await?;
        Ok(row.is_some_and(|r| r.get::<i64, _>(0) != 0))
    }

    pub async fn primitive(&self, id: &str) -> StoreResult<Option<(PrimitiveRecord, String)>> {
        let row = self
            .query(concat!(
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
            primitive_filter(self.backend)
        );
        let rows = filter
            .bind(self.backend.dynamic_query(&sql), after_seq)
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
            "SELECT seq, id, initial_set FROM primitives WHERE {} ORDER BY seq LIMIT ?",
            primitive_filter(self.backend)
        );
        let rows = filter
            .bind(self.backend.dynamic_query(&sql), after_seq)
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
        let sql = match self.backend {
            Backend::Sqlite => concat!(
                "SELECT ",
                primitive_columns!(),
                " FROM primitives WHERE id IN (SELECT value FROM json_each(?)) ORDER BY seq"
            ),
            Backend::Postgres => concat!(
                "SELECT ",
                primitive_columns!(),
                " FROM primitives WHERE id IN (SELECT jsonb_array_elements_text(?::jsonb)) ORDER BY seq"
            ),
        };
        let rows = self.query(sql).bind(ids).fetch_all(&self.pool).await?;
        Ok(rows.iter().map(primitive_from_row).collect())
    }

    /// Time-interval sets of a primitive overlapping `[from, to]`, in time order.
    pub async fn reachable_sets(
        &self,
        id: &str,
        from: f64,
        to: f64,
    ) -> StoreResult<Vec<StoredSet>> {
        let rows = self
            .query(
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
        let row = self
            .query(concat!(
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
        let row = self
            .query("SELECT COUNT(*) FROM primitives")
            .fetch_one(&self.pool)
            .await?;
        Ok(row.get(0))
    }
}

/// Deletes a primitive and its reachable sets; the number of sets, or `None` if there was no
/// such primitive.
async fn delete_primitive_rows(
    b: Backend,
    tx: &mut AnyConnection,
    id: &str,
) -> StoreResult<Option<u64>> {
    let sets = b
        .query("DELETE FROM reachable_sets WHERE primitive_id = ?")
        .bind(id)
        .execute(&mut *tx)
        .await?
        .rows_affected();
    let gone = b
        .query("DELETE FROM primitives WHERE id = ?")
        .bind(id)
        .execute(&mut *tx)
        .await?
        .rows_affected();
    Ok((gone > 0).then_some(sets))
}

/// Deletes a reachability job's result and its sets; whether there was one.
async fn delete_reach_rows(b: Backend, tx: &mut AnyConnection, job_id: &str) -> StoreResult<bool> {
    b.query("DELETE FROM reach_sets WHERE job_id = ?")
        .bind(job_id)
        .execute(&mut *tx)
        .await?;
    let gone = b
        .query("DELETE FROM reach_results WHERE job_id = ?")
        .bind(job_id)
        .execute(&mut *tx)
        .await?
        .rows_affected();
    Ok(gone > 0)
}

async fn insert_primitive(
    b: Backend,
    tx: &mut AnyConnection,
    job: &ClaimedJob,
    primitive_id: &str,
    rows: &PrimitiveRows,
) -> StoreResult<()> {
    b.query(
        "INSERT INTO primitives (id, seq, job_id, name, tags, model, algorithm, csize, valid, \
         initial_set, final_set, target, time_horizon, document, created_at, owner) \
         VALUES (?, (SELECT COALESCE(MAX(seq), 0) + 1 FROM primitives), ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, \
         (SELECT owner FROM jobs WHERE id = ?))",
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
    .bind(&job.id)
    .execute(&mut *tx)
    .await?;
    for chunk in rows.sets.chunks(ROWS_PER_INSERT) {
        let sql = multi_row_insert(
            "INSERT INTO reachable_sets (primitive_id, idx, t0, t1, set_json, hull_json) VALUES ",
            6,
            chunk.len(),
        );
        let mut q = b.dynamic_query(&sql);
        for s in chunk {
            q = q
                .bind(primitive_id)
                .bind(s.index as i64)
                .bind(s.t0)
                .bind(s.t1)
                .bind(&s.set_json)
                .bind(&s.hull_json);
        }
        q.execute(&mut *tx).await?;
    }
    Ok(())
}

/// Rows of one multi-row `INSERT` of sets (a round trip per row would dominate storing a large
/// result on a networked database; 64 rows × 7 columns stay far below both backends' limits on
/// bound parameters).
const ROWS_PER_INSERT: usize = 64;

/// `head` followed by `rows` groups of `columns` placeholders: `(?, ?), (?, ?)`.
fn multi_row_insert(head: &str, columns: usize, rows: usize) -> String {
    let group = format!("({})", vec!["?"; columns].join(", "));
    format!("{head}{}", vec![group; rows].join(", "))
}

/// A lease length in milliseconds, as stored.
fn lease_ms(lease: std::time::Duration) -> i64 {
    i64::try_from(lease.as_millis()).unwrap_or(i64::MAX / 4)
}

/// Marks a running job succeeded (with its first primitive, if any) if `job.worker_id` still
/// holds its lease; whether it did. Its progress becomes its last report with `phase` `done` and
/// `step` = `steps` (a job reports the start of each step, so the last report says `step k−1 of
/// k`), without its `trust_region_history` (the controller document holds the whole history).
pub(crate) async fn mark_succeeded(
    b: Backend,
    tx: &mut AnyConnection,
    job: &ClaimedJob,
    primitive_id: Option<&str>,
) -> StoreResult<bool> {
    let sql = match b {
        Backend::Sqlite => concat!(
            "UPDATE jobs SET status = 'succeeded', primitive_id = COALESCE(?, primitive_id), \
             finished_at = ?, error = NULL, lease_expires_at = NULL, progress = ",
            "json_remove(json_set(COALESCE(progress, '{}'), '$.phase', 'done', \
             '$.step', COALESCE(json_extract(progress, '$.steps'), 1), \
             '$.steps', COALESCE(json_extract(progress, '$.steps'), 1)), \
             '$.trust_region_history')",
            " WHERE id = ? AND status = 'running' AND worker_id = ?"
        ),
        Backend::Postgres => concat!(
            "UPDATE jobs SET status = 'succeeded', primitive_id = COALESCE(?, primitive_id), \
             finished_at = ?, error = NULL, lease_expires_at = NULL, progress = ",
            "((COALESCE(progress, '{}')::jsonb || jsonb_build_object('phase', 'done', \
             'step', COALESCE(progress::jsonb -> 'steps', '1'::jsonb), \
             'steps', COALESCE(progress::jsonb -> 'steps', '1'::jsonb))) \
             - 'trust_region_history')::text",
            " WHERE id = ? AND status = 'running' AND worker_id = ?"
        ),
    };
    let done = b
        .query(sql)
        .bind(primitive_id)
        .bind(now_rfc3339())
        .bind(&job.id)
        .bind(&job.worker_id)
        .execute(&mut *tx)
        .await?
        .rows_affected();
    Ok(done > 0)
}

/// Adds one to a change counter, inside the transaction that makes the change, and answers
/// the new value. It must be the transaction's first statement: the counter's row (PostgreSQL)
/// or the database's write lock (SQLite) then serializes every change of primitives across all
/// processes, so sequence numbers are assigned in commit order and a process that holds the
/// lock sees every change before its own.
pub(crate) async fn bump_change(
    b: Backend,
    tx: &mut AnyConnection,
    name: &'static str,
) -> StoreResult<i64> {
    b.query_scalar("UPDATE changes SET counter = counter + 1 WHERE name = ? RETURNING counter")
        .bind(name)
        .fetch_one(&mut *tx)
        .await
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
