//! Store of the maneuver automaton's libraries: their rows, member jobs, listing and deletion
//! (migration 0005); the primitives' graph is [`super::graph`].

use serde::{Deserialize, Serialize};
use sqlx::any::AnyRow;
use sqlx::{AnyConnection, Row};

use super::graph::{GraphChange, NewPrimitive, insert_edges, insert_primitives_and_edges};
use super::{
    Backend, ClaimedJob, JobStatus, Store, StoreResult, bump_change, delete_primitive_rows,
    now_rfc3339,
};
use crate::planner::Edge;

/// Where a library came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum LibrarySource {
    /// Submitted (`POST /v1/libraries`): one job per member.
    Built,
    /// Imported from a library document (`POST /v1/libraries/import`).
    Imported,
}

impl LibrarySource {
    fn as_str(self) -> &'static str {
        match self {
            LibrarySource::Built => "built",
            LibrarySource::Imported => "imported",
        }
    }
}

/// Member jobs by status.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct MemberCounts {
    pub queued: i64,
    pub running: i64,
    pub succeeded: i64,
    pub failed: i64,
    pub cancelled: i64,
}

/// A library as answered by the API.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct LibraryRecord {
    pub id: String,
    pub name: String,
    pub model: String,
    pub source: LibrarySource,
    pub members: i64,
    pub counts: MemberCounts,
    /// Finished members (succeeded, failed, cancelled) over all members.
    pub progress: f64,
    /// Stored primitives of the library (mirror images included).
    pub primitives: i64,
    pub created_at: String,
    /// The name of the token that submitted or imported the library.
    pub owner: Option<String>,
    #[serde(skip)]
    pub seq: i64,
}

/// A member of a library with its job.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct LibraryMemberRecord {
    pub index: i64,
    pub name: String,
    /// The assignments that made the member (api/library.md).
    #[schema(value_type = Vec<Object>)]
    pub assignments: serde_json::Value,
    pub job_id: String,
    pub status: JobStatus,
    pub error: Option<String>,
    /// The member's primitive and its mirror image, once stored.
    pub primitives: Vec<String>,
}

/// A library to store: its row and its members.
#[derive(Debug, Clone, Copy)]
pub struct NewLibrary<'a> {
    pub id: &'a str,
    pub name: &'a str,
    /// A built-in model's name, or `custom`.
    pub model: &'a str,
    /// The specification as JSON text.
    pub spec_json: &'a str,
    pub members: &'a [NewMember],
    pub owner: Option<&'a str>,
}

/// A member to store with a new library: its job's id, name and problem.
#[derive(Debug, Clone)]
pub struct NewMember {
    pub job_id: String,
    pub name: String,
    pub assignments_json: String,
    pub problem_json: String,
}

/// What deleting a library did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct LibraryDeletion {
    pub id: String,
    /// Queued member jobs cancelled.
    pub cancelled_jobs: Vec<String>,
    /// Running member jobs asked to stop.
    pub stopping_jobs: Vec<String>,
    /// Primitives deleted (with their sets, occupancies and edges).
    pub deleted_primitives: Vec<String>,
}

macro_rules! library_columns {
    () => {
        "l.id, l.seq, l.name, l.model, l.source, l.members, l.created_at, l.owner, \
         (SELECT COUNT(*) FROM primitives p WHERE p.library_id = l.id) AS primitives, \
         (SELECT COUNT(*) FROM library_members m JOIN jobs j ON j.id = m.job_id \
            WHERE m.library_id = l.id AND j.status = 'queued') AS queued, \
         (SELECT COUNT(*) FROM library_members m JOIN jobs j ON j.id = m.job_id \
            WHERE m.library_id = l.id AND j.status = 'running') AS running, \
         (SELECT COUNT(*) FROM library_members m JOIN jobs j ON j.id = m.job_id \
            WHERE m.library_id = l.id AND j.status = 'succeeded') AS succeeded, \
         (SELECT COUNT(*) FROM library_members m JOIN jobs j ON j.id = m.job_id \
            WHERE m.library_id = l.id AND j.status = 'failed') AS failed, \
         (SELECT COUNT(*) FROM library_members m JOIN jobs j ON j.id = m.job_id \
            WHERE m.library_id = l.id AND j.status = 'cancelled') AS cancelled"
    };
}

macro_rules! member_status {
    () => {
        "(CASE WHEN j.status = 'running' AND j.cancel_requested = 1 THEN 'cancelling' ELSE j.status END) AS status"
    };
}

macro_rules! members_from {
    () => {
        "FROM library_members m JOIN jobs j ON j.id = m.job_id \
         WHERE m.library_id = ? AND m.idx > ? ORDER BY m.idx LIMIT ?"
    };
}

fn library_from_row(r: &AnyRow) -> LibraryRecord {
    let counts = MemberCounts {
        queued: r.get("queued"),
        running: r.get("running"),
        succeeded: r.get("succeeded"),
        failed: r.get("failed"),
        cancelled: r.get("cancelled"),
    };
    let members: i64 = r.get("members");
    let finished = counts.succeeded + counts.failed + counts.cancelled;
    LibraryRecord {
        id: r.get("id"),
        name: r.get("name"),
        model: r.get("model"),
        source: if r.get::<String, _>("source") == "imported" {
            LibrarySource::Imported
        } else {
            LibrarySource::Built
        },
        members,
        progress: if members == 0 {
            1.0
        } else {
            finished as f64 / members as f64
        },
        counts,
        owner: r.get("owner"),
        primitives: r.get("primitives"),
        created_at: r.get("created_at"),
        seq: r.get("seq"),
    }
}

async fn insert_library_row(
    b: Backend,
    tx: &mut AnyConnection,
    lib: &NewLibrary<'_>,
    source: LibrarySource,
) -> StoreResult<()> {
    let NewLibrary {
        id,
        name,
        model,
        spec_json,
        owner,
        ..
    } = *lib;
    let members = lib.members.len();
    b.query(
        "INSERT INTO libraries (id, seq, name, model, spec, members, source, created_at, owner) \
         VALUES (?, (SELECT COALESCE(MAX(seq), 0) + 1 FROM libraries), ?, ?, ?, ?, ?, ?, ?)",
    )
    .bind(id)
    .bind(name)
    .bind(model)
    .bind(spec_json)
    .bind(members as i64)
    .bind(source.as_str())
    .bind(now_rfc3339())
    .bind(owner)
    .execute(&mut *tx)
    .await?;
    Ok(())
}

async fn insert_member_row(
    b: Backend,
    tx: &mut AnyConnection,
    library_id: &str,
    index: usize,
    m: &NewMember,
) -> StoreResult<()> {
    b.query(
        "INSERT INTO library_members (library_id, idx, name, assignments, job_id) \
         VALUES (?, ?, ?, ?, ?)",
    )
    .bind(library_id)
    .bind(index as i64)
    .bind(&m.name)
    .bind(&m.assignments_json)
    .bind(&m.job_id)
    .execute(&mut *tx)
    .await?;
    Ok(())
}

/// A job row for a library member: `queued`, or `succeeded` for imported members.
async fn insert_member_job(
    b: Backend,
    tx: &mut AnyConnection,
    m: &NewMember,
    tags: &str,
    priority: i64,
    status: JobStatus,
    owner: Option<&str>,
) -> StoreResult<()> {
    let now = now_rfc3339();
    let finished = (status != JobStatus::Queued).then(|| now.clone());
    b.query(
        "INSERT INTO jobs (id, seq, kind, status, name, tags, priority, problem, created_at, \
         started_at, finished_at, owner) \
         VALUES (?, (SELECT COALESCE(MAX(seq), 0) + 1 FROM jobs), 'synthesis', ?, ?, ?, ?, ?, ?, ?, ?, ?)",
    )
    .bind(&m.job_id)
    .bind(status.as_str())
    .bind(&m.name)
    .bind(tags)
    .bind(priority)
    .bind(&m.problem_json)
    .bind(&now)
    .bind(&finished)
    .bind(&finished)
    .bind(owner)
    .execute(&mut *tx)
    .await?;
    Ok(())
}

impl Store {
    /// Stores a library and one queued job per member (with `tags` and `priority`), in one
    /// transaction.
    pub async fn insert_library(
        &self,
        lib: &NewLibrary<'_>,
        tags: &[String],
        priority: i64,
    ) -> StoreResult<LibraryRecord> {
        let NewLibrary {
            id, members, owner, ..
        } = *lib;
        let tags = serde_json::to_string(tags).unwrap_or_else(|_| "[]".into());
        let mut tx = self.pool.begin().await?;
        insert_library_row(self.backend, &mut tx, lib, LibrarySource::Built).await?;
        for (i, m) in members.iter().enumerate() {
            insert_member_job(
                self.backend,
                &mut tx,
                m,
                &tags,
                priority,
                JobStatus::Queued,
                owner,
            )
            .await?;
            insert_member_row(self.backend, &mut tx, id, i, m).await?;
        }
        tx.commit().await?;
        self.announce_jobs().await?;
        Ok(self
            .library(id)
            .await?
            .expect("the library was just inserted"))
    }

    /// Stores an imported library: its members as succeeded jobs, their primitives with
    /// occupancy, and the edges, in one transaction. `primitives[k].0` is the member index.
    pub async fn insert_imported_library(
        &self,
        change: GraphChange,
        lib: &NewLibrary<'_>,
        primitives: &[(usize, NewPrimitive<'_>)],
        edges: &[Edge],
    ) -> StoreResult<LibraryRecord> {
        let NewLibrary {
            id, members, owner, ..
        } = *lib;
        let mut tx = change.tx;
        insert_library_row(self.backend, &mut tx, lib, LibrarySource::Imported).await?;
        for (i, m) in members.iter().enumerate() {
            insert_member_job(
                self.backend,
                &mut tx,
                m,
                "[]",
                0,
                JobStatus::Succeeded,
                owner,
            )
            .await?;
            insert_member_row(self.backend, &mut tx, id, i, m).await?;
        }
        for (member, p) in primitives {
            let m = &members[*member];
            let job = ClaimedJob {
                id: m.job_id.clone(),
                kind: super::JobKind::Synthesis,
                problem: String::new(),
                name: Some(m.name.clone()),
                tags: Vec::new(),
                attempts: 0,
                worker_id: String::new(),
            };
            insert_primitives_and_edges(self.backend, &mut tx, &job, std::slice::from_ref(p), &[])
                .await?;
            self.query("UPDATE jobs SET primitive_id = COALESCE(primitive_id, ?) WHERE id = ?")
                .bind(&p.id)
                .bind(&m.job_id)
                .execute(&mut *tx)
                .await?;
        }
        insert_edges(self.backend, &mut tx, edges).await?;
        tx.commit().await?;
        Ok(self
            .library(id)
            .await?
            .expect("the library was just inserted"))
    }

    pub async fn library(&self, id: &str) -> StoreResult<Option<LibraryRecord>> {
        let row = self
            .query(concat!(
                "SELECT ",
                library_columns!(),
                " FROM libraries l WHERE l.id = ?"
            ))
            .bind(id)
            .fetch_optional(&self.pool)
            .await?;
        Ok(row.as_ref().map(library_from_row))
    }

    /// Libraries in creation order after the cursor `after_seq`.
    pub async fn libraries(&self, after_seq: i64, limit: i64) -> StoreResult<Vec<LibraryRecord>> {
        let rows = self
            .query(concat!(
                "SELECT ",
                library_columns!(),
                " FROM libraries l WHERE l.seq > ? ORDER BY l.seq LIMIT ?"
            ))
            .bind(after_seq)
            .bind(limit)
            .fetch_all(&self.pool)
            .await?;
        Ok(rows.iter().map(library_from_row).collect())
    }

    /// The stored specification of a library (JSON text).
    pub async fn library_spec(&self, id: &str) -> StoreResult<Option<String>> {
        self.query_scalar("SELECT spec FROM libraries WHERE id = ?")
            .bind(id)
            .fetch_optional(&self.pool)
            .await
    }

    /// Members with index `> after` in order, with their jobs' status and primitives.
    pub async fn library_members(
        &self,
        id: &str,
        after: i64,
        limit: i64,
    ) -> StoreResult<Vec<LibraryMemberRecord>> {
        let sql = match self.backend {
            Backend::Sqlite => concat!(
                "SELECT m.idx, m.name, m.assignments, m.job_id, ",
                member_status!(),
                ", j.error, (SELECT json_group_array(p.id) FROM (SELECT id FROM primitives \
                  WHERE job_id = m.job_id ORDER BY seq) p) AS prims ",
                members_from!()
            ),
            Backend::Postgres => concat!(
                "SELECT m.idx, m.name, m.assignments, m.job_id, ",
                member_status!(),
                ", j.error, (SELECT COALESCE(json_agg(p.id ORDER BY p.seq), '[]'::json)::text \
                  FROM primitives p WHERE p.job_id = m.job_id) AS prims ",
                members_from!()
            ),
        };
        let rows = self
            .query(sql)
            .bind(id)
            .bind(after)
            .bind(limit)
            .fetch_all(&self.pool)
            .await?;
        Ok(rows
            .iter()
            .map(|r| LibraryMemberRecord {
                index: r.get("idx"),
                name: r.get("name"),
                assignments: serde_json::from_str(&r.get::<String, _>("assignments"))
                    .unwrap_or_default(),
                job_id: r.get("job_id"),
                status: JobStatus::parse(&r.get::<String, _>("status"))
                    .unwrap_or(JobStatus::Failed),
                error: r.get("error"),
                primitives: serde_json::from_str(&r.get::<String, _>("prims")).unwrap_or_default(),
            })
            .collect())
    }

    /// The library a job is a member of: its id and specification.
    pub async fn library_of_job(&self, job_id: &str) -> StoreResult<Option<(String, String)>> {
        let row = self.query(
            "SELECT l.id, l.spec FROM library_members m JOIN libraries l ON l.id = m.library_id \
             WHERE m.job_id = ?",
        )
        .bind(job_id)
        .fetch_optional(&self.pool)
        .await?;
        Ok(row.map(|r| (r.get("id"), r.get("spec"))))
    }

    /// Cancels the unfinished member jobs of a library and deletes it with its primitives
    /// (their sets, occupancies and edges); the jobs stay as history. `None` if unknown.
    pub async fn delete_library(&self, id: &str) -> StoreResult<Option<LibraryDeletion>> {
        let mut tx = self.pool.begin().await?;
        // First: the counter's row lock orders primitive changes ([`bump_change`]).
        bump_change(self.backend, &mut tx, "primitives").await?;
        let exists: Option<String> = self
            .query_scalar("SELECT id FROM libraries WHERE id = ?")
            .bind(id)
            .fetch_optional(&mut *tx)
            .await?;
        if exists.is_none() {
            tx.rollback().await?;
            return Ok(None);
        }
        let now = now_rfc3339();
        let cancelled: Vec<String> = self.query_scalar(
            "UPDATE jobs SET status = 'cancelled', finished_at = ? WHERE status = 'queued' AND id IN \
             (SELECT job_id FROM library_members WHERE library_id = ?) RETURNING id",
        )
        .bind(&now)
        .bind(id)
        .fetch_all(&mut *tx)
        .await?;
        let stopping: Vec<String> = self
            .query_scalar(
                "UPDATE jobs SET cancel_requested = 1 WHERE status = 'running' AND id IN \
             (SELECT job_id FROM library_members WHERE library_id = ?) RETURNING id",
            )
            .bind(id)
            .fetch_all(&mut *tx)
            .await?;
        let primitives: Vec<String> = self
            .query_scalar(
                "SELECT id FROM primitives WHERE library_id = ? OR job_id IN \
             (SELECT job_id FROM library_members WHERE library_id = ?) ORDER BY seq",
            )
            .bind(id)
            .bind(id)
            .fetch_all(&mut *tx)
            .await?;
        for p in &primitives {
            delete_primitive_rows(self.backend, &mut tx, p).await?;
        }
        self.query("DELETE FROM libraries WHERE id = ?")
            .bind(id)
            .execute(&mut *tx)
            .await?;
        tx.commit().await?;
        let mut cancelled = cancelled;
        cancelled.sort();
        let mut stopping = stopping;
        stopping.sort();
        Ok(Some(LibraryDeletion {
            id: id.to_string(),
            cancelled_jobs: cancelled,
            stopping_jobs: stopping,
            deleted_primitives: primitives,
        }))
    }
}
