//! Jobs: submission, claims under leases, heartbeats, progress, requeues, results.

use sqlx::Row;
use sqlx::any::AnyRow;

use super::*;

impl Store {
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
}
