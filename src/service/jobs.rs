//! The job queue's workers: dedicated OS threads (not the async runtime's) that claim jobs
//! from the store, run the synthesis with progress and cancellation hooks, and store the
//! result. Claims are leases: a watchdog thread extends the leases of the process's running
//! jobs every heartbeat (and learns of cancellations requested through any process), stops a
//! job whose lease was taken away or that exceeds the wall-time limit, and takes back the jobs
//! of other workers whose leases ended.

use std::collections::HashMap;
use std::panic::AssertUnwindSafe;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

use tokio::runtime::Handle;
use tracing::{error, info, info_span, warn};

use super::store::{ClaimedJob, JobKind, JobStatus, PrimitiveRows, Store, StoredSet};
use crate::reach::{ReachError, ReachProblem, ReachResult, reach_monitored};
use crate::synth::hooks::{Cancel, Hooks, Progress, ProgressReport, TrustRegionHistory};
use crate::synth::problem::{ControllerDocument, SynthError, SynthesisProblem, synthesize_with};

mod identity;
mod run;

pub use self::identity::{dead_local_workers, new_worker_id};
pub use self::run::{
    JobError, JobRunner, MAX_REACH_RESULT_BYTES, Outcome, estimated_result_bytes, primitive_rows,
    run_job,
};
use self::run::{catching_panics, panic_message, reach_rows, release_free_memory};

/// Why a running job was stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum StopReason {
    Cancelled,
    TimeLimit,
    /// The job was taken back (its lease ended before a heartbeat renewed it).
    LeaseLost,
    /// It ran on an express worker for `express_time_limit`: back to the regular workers.
    ExpressLimit,
}

/// On SQLite (whose processes share one machine), ends the leases of dead processes of this
/// machine; then takes back every expired job ([`Store::requeue_expired`]); logs what it did.
/// On PostgreSQL only the lease decides: process ids of other machines (or containers) say
/// nothing here.
pub async fn take_back_expired(
    store: &Store,
    max_attempts: u32,
) -> super::store::StoreResult<super::store::Expired> {
    let dead = match store.backend() {
        super::store::Backend::Sqlite => dead_local_workers(&store.lease_holders().await?),
        super::store::Backend::Postgres => Vec::new(),
    };
    if !dead.is_empty() {
        let n = store.expire_leases_of(&dead).await?;
        info!(jobs = n, workers = ?dead, "leases of stopped local processes ended");
    }
    let e = store.requeue_expired(max_attempts).await?;
    if e != super::store::Expired::default() {
        info!(
            requeued = e.requeued,
            failed = e.failed,
            cancelled = e.cancelled,
            "took back jobs whose lease had ended"
        );
    }
    Ok(e)
}

/// A job being run: its token, start time, and why it was stopped (if it was).
struct Running {
    cancel: Cancel,
    started: Instant,
    reason: Option<StopReason>,
    /// Run by an express worker.
    express: bool,
}

/// The kind of a worker thread.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Lane {
    /// Takes any job in fair order.
    Regular,
    /// Takes jobs only while every regular worker is busy, for `express_time_limit` each.
    Express,
}

/// How the pool leases, limits and retries jobs (`config/default.toml`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoolSettings {
    /// Wall-time limit of one job.
    pub time_limit: Duration,
    /// How long a claim lasts without a heartbeat; a job whose lease ends is taken back.
    pub lease: Duration,
    /// How often the pool extends its leases, reads cancellations and takes back expired jobs.
    pub heartbeat: Duration,
    /// Starts of a job before a lost lease fails it.
    pub max_attempts: u32,
    /// Running jobs per owner for owners whose tokens set none (`quota_max_running_jobs`;
    /// `None`: no cap).
    pub max_running_jobs_per_owner: Option<i64>,
    /// How long an express worker runs a job before handing it back to the regular workers.
    pub express_time_limit: Duration,
}

impl Default for PoolSettings {
    fn default() -> PoolSettings {
        PoolSettings {
            time_limit: Duration::from_secs(3600),
            lease: Duration::from_secs(30),
            heartbeat: Duration::from_secs(1),
            max_attempts: 3,
            max_running_jobs_per_owner: None,
            express_time_limit: Duration::from_secs(20),
        }
    }
}

/// What `/healthz` reports of the workers.
#[derive(Debug, Clone, PartialEq, serde::Serialize, utoipa::ToSchema)]
pub struct WorkerHealth {
    /// Worker threads started (express workers included).
    pub workers: usize,
    /// Of those, express workers.
    pub express: usize,
    /// Worker threads alive (a worker survives every job; fewer than `workers` means a bug).
    pub alive: usize,
    /// Workers running a job.
    pub busy: usize,
    /// Age of the oldest running job, seconds.
    pub oldest_running_seconds: Option<f64>,
}

/// Counts a worker alive while it exists (also when its thread unwinds).
struct AliveGuard<'a>(&'a AtomicUsize);

impl Drop for AliveGuard<'_> {
    fn drop(&mut self) {
        self.0.fetch_sub(1, Ordering::SeqCst);
    }
}

/// Shared by the API (wake-ups, cancellation) and the workers.
pub struct WorkerPool {
    store: Store,
    handle: Handle,
    /// This process's identity in the leases it holds.
    worker_id: String,
    settings: PoolSettings,
    running: Mutex<HashMap<String, Running>>,
    wake: (Mutex<u64>, Condvar),
    /// No new claims (a graceful stop has begun).
    draining: AtomicBool,
    /// Running jobs are being handed back.
    shutdown: AtomicBool,
    time_limit: Duration,
    metrics: Arc<super::metrics::Metrics>,
    runner: Arc<JobRunner>,
    /// The maneuver automaton primitives land in.
    automaton: Arc<super::automaton::Registry>,
    started_workers: AtomicUsize,
    /// Of `started_workers`, the express workers.
    started_express: AtomicUsize,
    alive_workers: AtomicUsize,
}

/// The idle poll of [`WorkerPool::idle_poll`] per backend.
const IDLE_POLL_SQLITE: Duration = Duration::from_millis(250);
const IDLE_POLL_POSTGRES: Duration = Duration::from_secs(2);

/// Wakes the idle workers of `pool` on every notification of [`super::store::JOBS_CHANNEL`],
/// reconnecting after errors, until the pool is dropped or drains.
async fn listen_for_jobs(url: String, pool: std::sync::Weak<WorkerPool>) {
    use sqlx::postgres::PgListener;
    let alive = |pool: &std::sync::Weak<WorkerPool>| {
        pool.upgrade()
            .is_some_and(|p| !p.draining.load(Ordering::SeqCst))
    };
    while alive(&pool) {
        match PgListener::connect(&url).await {
            Ok(mut listener) => {
                if let Err(e) = listener.listen(super::store::JOBS_CHANNEL).await {
                    warn!("listening for queued jobs failed: {e}");
                } else {
                    loop {
                        let next =
                            tokio::time::timeout(Duration::from_secs(1), listener.recv()).await;
                        let Some(p) = pool.upgrade() else { return };
                        if p.draining.load(Ordering::SeqCst) {
                            return;
                        }
                        match next {
                            Ok(Ok(_)) => p.notify(),
                            Ok(Err(e)) => {
                                warn!("listening for queued jobs failed: {e}");
                                break;
                            }
                            Err(_) => {}
                        }
                    }
                }
            }
            Err(e) => warn!("listening for queued jobs failed: {e}"),
        }
        tokio::time::sleep(Duration::from_secs(1)).await;
    }
}

/// Stores progress at most this often per job.
const PROGRESS_INTERVAL: Duration = Duration::from_millis(250);

/// Locks a mutex even if a thread panicked while holding it (the data are plain maps).
fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

struct JobProgress<'a> {
    pool: &'a WorkerPool,
    job: &'a ClaimedJob,
    started: Instant,
    last: Mutex<Option<Instant>>,
    /// Every trust-region iteration reported so far (bounded), stored with each report as
    /// `trust_region_history` so that a client can draw the run while it goes on.
    history: Mutex<TrustRegionHistory>,
}

impl Progress for JobProgress<'_> {
    fn report(&self, r: &ProgressReport) {
        let mut last = lock(&self.last);
        let mut history = lock(&self.history);
        history.record(r);
        // Phase changes are always stored; solver iterations at most every PROGRESS_INTERVAL.
        if r.iteration.is_some() && last.is_some_and(|t| t.elapsed() < PROGRESS_INTERVAL) {
            return;
        }
        *last = Some(Instant::now());
        let mut v = serde_json::to_value(r).unwrap_or_default();
        v["elapsed_seconds"] = serde_json::json!(self.started.elapsed().as_secs_f64());
        if !history.is_empty() {
            v["trust_region_history"] = serde_json::to_value(&*history).unwrap_or_default();
        }
        drop(history);
        if let Err(e) = self
            .pool
            .handle
            .block_on(self.pool.store.set_progress(self.job, &v))
        {
            warn!(job = self.job.id.as_str(), "storing progress failed: {e}");
        }
    }
}

impl WorkerPool {
    pub fn new(
        store: Store,
        handle: Handle,
        settings: PoolSettings,
        metrics: Arc<super::metrics::Metrics>,
        automaton: Arc<super::automaton::Registry>,
    ) -> Arc<WorkerPool> {
        Self::with_runner(
            store,
            handle,
            settings,
            metrics,
            automaton,
            Arc::new(run_job),
        )
    }

    /// A pool whose jobs are computed by `runner` instead of [`run_job`].
    pub fn with_runner(
        store: Store,
        handle: Handle,
        settings: PoolSettings,
        metrics: Arc<super::metrics::Metrics>,
        automaton: Arc<super::automaton::Registry>,
        runner: Arc<JobRunner>,
    ) -> Arc<WorkerPool> {
        Arc::new(WorkerPool {
            automaton,
            store,
            handle,
            worker_id: new_worker_id(),
            settings,
            running: Mutex::new(HashMap::new()),
            wake: (Mutex::new(0), Condvar::new()),
            draining: AtomicBool::new(false),
            shutdown: AtomicBool::new(false),
            time_limit: settings.time_limit,
            metrics,
            runner,
            started_workers: AtomicUsize::new(0),
            started_express: AtomicUsize::new(0),
            alive_workers: AtomicUsize::new(0),
        })
    }

    /// Starts `n` regular worker threads, `express` express workers (none when `n` is 0) and
    /// the watchdog (and, on PostgreSQL with `n > 0`, the listener that wakes idle workers
    /// when any process queues a job). An express worker claims only while every regular
    /// worker of this process is busy, and runs a job for at most `express_time_limit`; a job
    /// that needs longer goes back to the queue for the regular workers (api/service.md
    /// "Fair scheduling"). So a short job waits for a free regular worker or express worker,
    /// never for a long job to end.
    pub fn start(self: &Arc<Self>, n: usize, express: usize) -> Vec<std::thread::JoinHandle<()>> {
        let express = if n == 0 { 0 } else { express };
        if n > 0 && self.store.backend() == super::store::Backend::Postgres {
            self.handle.spawn(listen_for_jobs(
                self.store.url().to_string(),
                Arc::downgrade(self),
            ));
        }
        let mut threads = Vec::new();
        self.started_workers
            .fetch_add(n + express, Ordering::SeqCst);
        self.started_express.fetch_add(express, Ordering::SeqCst);
        self.alive_workers.fetch_add(n + express, Ordering::SeqCst);
        for k in 0..n + express {
            let pool = Arc::clone(self);
            let lane = if k < n { Lane::Regular } else { Lane::Express };
            let name = match lane {
                Lane::Regular => format!("worker-{k}"),
                Lane::Express => format!("express-{}", k - n),
            };
            threads.push(
                std::thread::Builder::new()
                    .name(name)
                    .spawn(move || pool.worker_loop(lane))
                    .expect("spawn worker"),
            );
        }
        let pool = Arc::clone(self);
        threads.push(
            std::thread::Builder::new()
                .name("watchdog".into())
                .spawn(move || pool.watchdog())
                .expect("spawn watchdog"),
        );
        threads
    }

    /// A job was queued.
    pub fn notify(&self) {
        let (m, c) = &self.wake;
        *lock(m) += 1;
        c.notify_all();
    }

    /// This process's worker id (as stored in the leases it holds).
    pub fn worker_id(&self) -> &str {
        &self.worker_id
    }

    /// Stops at once: no new claims; running jobs are interrupted and handed back to the queue
    /// without counting the attempt.
    pub fn stop(&self) {
        self.draining.store(true, Ordering::SeqCst);
        self.shutdown.store(true, Ordering::SeqCst);
        for r in lock(&self.running).values() {
            r.cancel.cancel();
        }
        self.notify();
    }

    /// A graceful stop: no new claims; running jobs may finish for up to `grace`, then the
    /// rest are handed back ([`WorkerPool::stop`]). Returns how many were handed back.
    pub fn drain(&self, grace: Duration) -> usize {
        self.draining.store(true, Ordering::SeqCst);
        self.notify();
        let deadline = Instant::now() + grace;
        while self.running_count() > 0 && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(50));
        }
        let left = self.running_count();
        self.stop();
        left
    }

    /// Workers started, alive and busy, and the age of the oldest running job.
    pub fn health(&self) -> WorkerHealth {
        let running = lock(&self.running);
        WorkerHealth {
            workers: self.started_workers.load(Ordering::SeqCst),
            express: self.started_express.load(Ordering::SeqCst),
            alive: self.alive_workers.load(Ordering::SeqCst),
            busy: running.len(),
            oldest_running_seconds: running
                .values()
                .map(|r| r.started.elapsed().as_secs_f64())
                .reduce(f64::max),
        }
    }

    /// Stops a running job at its next check point; `false` if it is not running here.
    pub fn cancel_running(&self, id: &str) -> bool {
        match lock(&self.running).get_mut(id) {
            Some(r) => {
                r.reason.get_or_insert(StopReason::Cancelled);
                r.cancel.cancel();
                true
            }
            None => false,
        }
    }

    /// How long an idle worker waits before it looks at the queue again without being woken:
    /// SQLite has no notifications between processes, so a job queued by another process
    /// waits for this poll; PostgreSQL's notifications wake the workers at once and the poll is
    /// only the fallback.
    fn idle_poll(&self) -> Duration {
        match self.store.backend() {
            super::store::Backend::Sqlite => IDLE_POLL_SQLITE,
            super::store::Backend::Postgres => IDLE_POLL_POSTGRES,
        }
    }

    pub fn running_count(&self) -> usize {
        lock(&self.running).len()
    }

    /// Every 200 ms: the wall-time limit. Every heartbeat: extends this process's leases,
    /// stops the jobs whose cancellation was requested (through any process) or whose lease
    /// was taken away, ends the leases of dead local processes and takes back expired jobs of
    /// any worker. It runs until the pool has stopped and its last job has been handed back.
    fn watchdog(&self) {
        let mut last_beat: Option<Instant> = None;
        while !(self.shutdown.load(Ordering::SeqCst) && self.running_count() == 0) {
            if last_beat.is_none_or(|t| t.elapsed() >= self.settings.heartbeat) {
                last_beat = Some(Instant::now());
                self.beat();
            }
            for (id, r) in lock(&self.running).iter_mut() {
                if r.started.elapsed() > self.time_limit && r.reason.is_none() {
                    warn!(job = id.as_str(), "wall-time limit reached; stopping");
                    r.reason = Some(StopReason::TimeLimit);
                    r.cancel.cancel();
                }
                if r.express
                    && r.started.elapsed() > self.settings.express_time_limit
                    && r.reason.is_none()
                {
                    r.reason = Some(StopReason::ExpressLimit);
                    r.cancel.cancel();
                }
            }
            std::thread::sleep(Duration::from_millis(200));
        }
    }

    /// One heartbeat (see [`WorkerPool::watchdog`]); errors are logged and retried at the next.
    fn beat(&self) {
        let running: Vec<String> = lock(&self.running).keys().cloned().collect();
        if !running.is_empty() {
            match self
                .handle
                .block_on(self.store.heartbeat(&self.worker_id, self.settings.lease))
            {
                Ok(held) => {
                    let mut map = lock(&self.running);
                    for (id, r) in map.iter_mut() {
                        let lease = held.iter().find(|h| &h.job_id == id);
                        if r.reason.is_some() {
                            continue;
                        }
                        match lease {
                            None => {
                                // Only a job claimed before this heartbeat can have lost it.
                                if running.contains(id) {
                                    warn!(job = id.as_str(), "lease lost; stopping the job");
                                    r.reason = Some(StopReason::LeaseLost);
                                    r.cancel.cancel();
                                }
                            }
                            Some(h) if h.cancel_requested => {
                                r.reason = Some(StopReason::Cancelled);
                                r.cancel.cancel();
                            }
                            Some(_) => {}
                        }
                    }
                }
                Err(e) => warn!("heartbeat failed: {e}"),
            }
        }
        match self
            .handle
            .block_on(take_back_expired(&self.store, self.settings.max_attempts))
        {
            Ok(e) if e.requeued > 0 => self.notify(),
            Ok(_) => {}
            Err(e) => warn!("taking back expired jobs failed: {e}"),
        }
    }

    /// Whether every regular worker of this process is running a job.
    fn regular_workers_busy(&self) -> bool {
        let regular = self.started_workers.load(Ordering::SeqCst)
            - self.started_express.load(Ordering::SeqCst);
        lock(&self.running).values().filter(|r| !r.express).count() >= regular
    }

    fn worker_loop(&self, lane: Lane) {
        let _alive = AliveGuard(&self.alive_workers);
        while !self.draining.load(Ordering::SeqCst) {
            let seen = *lock(&self.wake.0);
            let (worker, lease, cap) = (
                &self.worker_id,
                self.settings.lease,
                self.settings.max_running_jobs_per_owner,
            );
            let claimed = match lane {
                Lane::Regular => self.handle.block_on(self.store.claim(worker, lease, cap)),
                Lane::Express if self.regular_workers_busy() => self
                    .handle
                    .block_on(self.store.claim_express(worker, lease, cap)),
                // A free regular worker takes the next job.
                Lane::Express => Ok(None),
            };
            match claimed {
                Ok(Some(job)) => {
                    // `run` catches the job's panics; this catches its own (storing), so that
                    // nothing ends the worker.
                    let id = job.id.clone();
                    if let Err(p) =
                        std::panic::catch_unwind(AssertUnwindSafe(|| self.run(job, lane)))
                    {
                        error!(
                            job = id.as_str(),
                            "worker error: {}",
                            panic_message(p.as_ref())
                        );
                        lock(&self.running).remove(&id);
                    }
                    release_free_memory();
                }
                Ok(None) => {
                    let (m, c) = &self.wake;
                    let guard = lock(m);
                    if *guard == seen {
                        let _ = c.wait_timeout(guard, self.idle_poll());
                    }
                }
                Err(e) => {
                    error!("claiming a job failed: {e}");
                    std::thread::sleep(Duration::from_secs(1));
                }
            }
        }
    }

    fn run(&self, job: ClaimedJob, lane: Lane) {
        let span = info_span!(
            "job",
            job = job.id.as_str(),
            kind = job.kind.as_str(),
            attempt = job.attempts,
            express = lane == Lane::Express
        );
        let _enter = span.enter();
        info!("started");
        let cancel = Cancel::new();
        let started = Instant::now();
        lock(&self.running).insert(
            job.id.clone(),
            Running {
                cancel: cancel.clone(),
                started,
                reason: None,
                express: lane == Lane::Express,
            },
        );
        let progress = JobProgress {
            pool: self,
            job: &job,
            started,
            last: Mutex::new(None),
            history: Mutex::default(),
        };
        let outcome = catching_panics(|| (self.runner)(&job, &progress, &cancel));
        let reason = lock(&self.running).remove(&job.id).and_then(|r| r.reason);
        let seconds = started.elapsed().as_secs_f64();
        let outcome = outcome.and_then(|o| match o {
            Outcome::Reach(mut r) => reach_rows(&mut r)
                .map(|rows| (Outcome::Reach(r), rows))
                .map_err(JobError::Failed),
            other => Ok((other, Vec::new())),
        });
        let stored = match outcome {
            Ok((Outcome::Primitive(doc), _)) if !doc.checks.valid => {
                // Never stored as a primitive: the job fails with the checks and margins.
                self.metrics.observe_job("failed", started.elapsed());
                let message = format!(
                    "the controller failed its checks ({}); no primitive was stored",
                    doc.checks.failures()
                );
                info!(seconds, csize = doc.metrics.csize, "failed: {message}");
                let checks = serde_json::to_string(&doc.checks).expect("checks serialize");
                self.handle.block_on(self.store.finish_without_primitive(
                    &job,
                    JobStatus::Failed,
                    Some(&message),
                    Some(&checks),
                ))
            }
            Ok((Outcome::Primitive(doc), _)) => {
                let primitive_id = new_id("p");
                self.metrics.observe_job("succeeded", started.elapsed());
                info!(
                    seconds,
                    csize = doc.metrics.csize,
                    valid = doc.checks.valid,
                    primitive = primitive_id.as_str(),
                    "succeeded"
                );
                match super::automaton::land_primitive(
                    &self.store,
                    &self.handle,
                    &self.automaton,
                    &job,
                    &primitive_id,
                    &doc,
                ) {
                    Ok(Some(_)) => Ok(true),
                    Ok(None) => Ok(false),
                    Err(e) => {
                        // The job fails rather than leaving a primitive outside the graph.
                        error!("storing the primitive failed: {e}");
                        self.handle.block_on(self.store.finish_without_primitive(
                            &job,
                            JobStatus::Failed,
                            Some(&format!("storing the primitive failed: {e}")),
                            None,
                        ))
                    }
                }
            }
            Ok((Outcome::Reach(r), rows)) => {
                self.metrics.observe_job("succeeded", started.elapsed());
                info!(
                    seconds,
                    steps = r.stats.steps,
                    max_generators = r.stats.max_generators,
                    "succeeded"
                );
                let stats = serde_json::to_string(&r.stats).expect("stats serialize");
                let options = serde_json::to_string(&r.options).expect("options serialize");
                self.handle.block_on(
                    self.store
                        .finish_with_reach_result(&job, &stats, &options, &rows),
                )
            }
            Err(JobError::Cancelled)
                if reason.is_none() && self.shutdown.load(Ordering::SeqCst) =>
            {
                // Handed back to the queue without counting the attempt.
                info!(seconds, "interrupted by shutdown; queued again");
                self.handle.block_on(self.store.requeue_interrupted(&job))
            }
            Err(JobError::Cancelled) if reason == Some(StopReason::ExpressLimit) => {
                info!(
                    seconds,
                    "longer than express_time_limit_seconds; queued again for the regular workers"
                );
                let r = self
                    .handle
                    .block_on(self.store.requeue_after_express_trial(&job));
                self.notify();
                r
            }
            Err(JobError::Cancelled) if reason == Some(StopReason::LeaseLost) => {
                info!(seconds, "stopped: the job was taken back");
                Ok(false)
            }
            Err(JobError::Cancelled) => {
                let (status, error) = match reason {
                    Some(StopReason::TimeLimit) => (
                        JobStatus::Failed,
                        Some(format!(
                            "the wall-time limit of {} s was reached",
                            self.time_limit.as_secs_f64()
                        )),
                    ),
                    _ => (JobStatus::Cancelled, None),
                };
                self.metrics.observe_job(status.as_str(), started.elapsed());
                info!(seconds, status = status.as_str(), "stopped");
                self.handle.block_on(self.store.finish_without_primitive(
                    &job,
                    status,
                    error.as_deref(),
                    None,
                ))
            }
            Err(JobError::Failed(e)) => {
                self.metrics.observe_job("failed", started.elapsed());
                info!(seconds, "failed: {e}");
                self.handle.block_on(self.store.finish_without_primitive(
                    &job,
                    JobStatus::Failed,
                    Some(&e),
                    None,
                ))
            }
        };
        match stored {
            Ok(true) => {}
            Ok(false) if reason == Some(StopReason::LeaseLost) => {}
            Ok(false) => warn!(
                "the result was discarded: this worker no longer holds the job's lease (it was \
                 taken back and may run elsewhere)"
            ),
            Err(e) => error!("storing the result failed: {e}"),
        }
    }
}

/// A fresh identifier `prefix-<time><counter><random>` (hex, sortable by creation time).
pub fn new_id(prefix: &str) -> String {
    use std::sync::atomic::AtomicU64;
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap_or_default()
        .as_nanos() as u64;
    let k = COUNTER.fetch_add(1, Ordering::Relaxed);
    let mut rng = crate::rng::SplitMix64::new(nanos ^ (k << 32) ^ u64::from(std::process::id()));
    format!(
        "{prefix}-{nanos:016x}{:04x}{:08x}",
        k & 0xffff,
        rng.next_u64() as u32
    )
}

#[cfg(test)]
mod tests;
