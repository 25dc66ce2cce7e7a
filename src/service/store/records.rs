//! The records of the store: jobs (kind, status, leases), primitives, their filter, and the
//! conversions from rows.

use serde::{Deserialize, Serialize};
use sqlx::Row;
use sqlx::any::AnyRow;

use super::*;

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
    pub(super) fn from_stored(text: &str) -> JobKind {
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
pub(super) enum ClaimPool {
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
pub(super) fn primitive_filter(backend: Backend) -> &'static str {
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
    pub(super) fn bind<'q>(&'q self, q: AnyQuery<'q>, after_seq: i64) -> AnyQuery<'q> {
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

pub(super) fn tags_of(text: &str) -> Vec<String> {
    serde_json::from_str(text).unwrap_or_default()
}

pub(super) fn job_from_row(r: &AnyRow) -> JobRecord {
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
pub(super) fn stored_set_from_row(r: &AnyRow, kind: &'static str) -> StoredSet {
    StoredSet {
        kind,
        index: r.get::<i64, _>("idx") as usize,
        t0: r.get("t0"),
        t1: r.get("t1"),
        set_json: r.get("set_json"),
        hull_json: r.get("hull_json"),
    }
}

pub(super) fn primitive_from_row(r: &AnyRow) -> PrimitiveRecord {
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
