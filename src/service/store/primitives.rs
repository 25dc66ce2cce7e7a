//! Primitives and reachability results: reading, filtering, deleting, and the rows they are
//! written as.

use sqlx::AnyConnection;
use sqlx::Row;

use super::*;

impl Store {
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
pub(super) async fn delete_primitive_rows(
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
pub(super) async fn delete_reach_rows(
    b: Backend,
    tx: &mut AnyConnection,
    job_id: &str,
) -> StoreResult<bool> {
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

pub(super) async fn insert_primitive(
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
pub(super) const ROWS_PER_INSERT: usize = 64;

/// `head` followed by `rows` groups of `columns` placeholders: `(?, ?), (?, ?)`.
pub(super) fn multi_row_insert(head: &str, columns: usize, rows: usize) -> String {
    let group = format!("({})", vec!["?"; columns].join(", "));
    format!("{head}{}", vec![group; rows].join(", "))
}

/// A lease length in milliseconds, as stored.
pub(super) fn lease_ms(lease: std::time::Duration) -> i64 {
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
