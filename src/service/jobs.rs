//! The job queue's workers: dedicated OS threads (not the async runtime's) that claim jobs
//! from the store, run the synthesis with progress and cancellation hooks, and store the
//! result; a watchdog enforces the per-job wall-time limit.

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

use tokio::runtime::Handle;
use tracing::{error, info, info_span, warn};

use super::store::{ClaimedJob, Store, StoredSet};
use crate::reach::{ReachError, ReachProblem, ReachResult, reach_monitored};
use crate::synth::hooks::{Cancel, Hooks, Progress, ProgressReport};
use crate::synth::problem::{ControllerDocument, SynthError, SynthesisProblem, synthesize_with};

/// Largest stored reachability result (the sets' JSON text); a larger one fails its job with an
/// error naming the options that shrink it.
pub const MAX_REACH_RESULT_BYTES: usize = 256 << 20;

/// What a job produced.
enum Outcome {
    Primitive(Box<ControllerDocument>),
    Reach(Box<ReachResult>),
}

/// Why a job produced nothing.
enum JobError {
    Cancelled,
    Failed(String),
}

impl From<SynthError> for JobError {
    fn from(e: SynthError) -> JobError {
        match e {
            SynthError::Cancelled => JobError::Cancelled,
            other => JobError::Failed(other.to_string()),
        }
    }
}

impl From<ReachError> for JobError {
    fn from(e: ReachError) -> JobError {
        match e {
            ReachError::Cancelled(_) => JobError::Cancelled,
            other => JobError::Failed(other.to_string()),
        }
    }
}

/// The sets of a reachability result as stored rows, or an error when they exceed
/// [`MAX_REACH_RESULT_BYTES`].
fn reach_rows(r: &ReachResult) -> Result<Vec<StoredSet>, String> {
    let mut rows = Vec::with_capacity(r.time_interval_sets.len() + r.time_point_sets.len());
    let mut bytes = 0usize;
    for (kind, sets) in [
        ("interval", &r.time_interval_sets),
        ("point", &r.time_point_sets),
    ] {
        for (index, s) in sets.iter().enumerate() {
            let set_json = serde_json::to_string(&s.set).map_err(|e| e.to_string())?;
            let hull_json = serde_json::to_string(&s.interval_hull).map_err(|e| e.to_string())?;
            bytes += set_json.len() + hull_json.len();
            if bytes > MAX_REACH_RESULT_BYTES {
                return Err(format!(
                    "the result exceeds {} MiB; use a larger options.time_step or a smaller \
                     options.zonotope_order",
                    MAX_REACH_RESULT_BYTES >> 20
                ));
            }
            rows.push(StoredSet {
                kind,
                index,
                t0: s.t[0],
                t1: *s.t.last().unwrap_or(&s.t[0]),
                set_json,
                hull_json,
            });
        }
    }
    Ok(rows)
}

/// A job being run: its token, start time, and why it was stopped (if it was).
struct Running {
    cancel: Cancel,
    started: Instant,
    reason: Option<&'static str>,
}

/// Shared by the API (wake-ups, cancellation) and the workers.
pub struct WorkerPool {
    store: Store,
    handle: Handle,
    running: Mutex<HashMap<String, Running>>,
    wake: (Mutex<u64>, Condvar),
    shutdown: AtomicBool,
    time_limit: Duration,
    metrics: Arc<super::metrics::Metrics>,
}

/// Stores progress at most this often per job.
const PROGRESS_INTERVAL: Duration = Duration::from_millis(250);

struct JobProgress<'a> {
    pool: &'a WorkerPool,
    job: &'a str,
    started: Instant,
    last: Mutex<Option<Instant>>,
}

impl Progress for JobProgress<'_> {
    fn report(&self, r: &ProgressReport) {
        let mut last = self.last.lock().expect("progress lock");
        // Phase changes are always stored; solver iterations at most every PROGRESS_INTERVAL.
        if r.iteration.is_some() && last.is_some_and(|t| t.elapsed() < PROGRESS_INTERVAL) {
            return;
        }
        *last = Some(Instant::now());
        let mut v = serde_json::to_value(r).unwrap_or_default();
        v["elapsed_seconds"] = serde_json::json!(self.started.elapsed().as_secs_f64());
        if let Err(e) = self
            .pool
            .handle
            .block_on(self.pool.store.set_progress(self.job, &v))
        {
            warn!(job = self.job, "storing progress failed: {e}");
        }
    }
}

impl WorkerPool {
    pub fn new(
        store: Store,
        handle: Handle,
        time_limit: Duration,
        metrics: Arc<super::metrics::Metrics>,
    ) -> Arc<WorkerPool> {
        Arc::new(WorkerPool {
            store,
            handle,
            running: Mutex::new(HashMap::new()),
            wake: (Mutex::new(0), Condvar::new()),
            shutdown: AtomicBool::new(false),
            time_limit,
            metrics,
        })
    }

    /// Starts `n` worker threads and the watchdog.
    pub fn start(self: &Arc<Self>, n: usize) -> Vec<std::thread::JoinHandle<()>> {
        let mut threads = Vec::new();
        for k in 0..n {
            let pool = Arc::clone(self);
            threads.push(
                std::thread::Builder::new()
                    .name(format!("worker-{k}"))
                    .spawn(move || pool.worker_loop())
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
        *m.lock().expect("wake lock") += 1;
        c.notify_all();
    }

    pub fn stop(&self) {
        self.shutdown.store(true, Ordering::SeqCst);
        for r in self.running.lock().expect("running lock").values() {
            r.cancel.cancel();
        }
        self.notify();
    }

    /// Stops a running job at its next check point; `false` if it is not running here.
    pub fn cancel_running(&self, id: &str) -> bool {
        match self.running.lock().expect("running lock").get_mut(id) {
            Some(r) => {
                r.reason.get_or_insert("cancelled");
                r.cancel.cancel();
                true
            }
            None => false,
        }
    }

    pub fn running_count(&self) -> usize {
        self.running.lock().expect("running lock").len()
    }

    fn watchdog(&self) {
        while !self.shutdown.load(Ordering::SeqCst) {
            for (id, r) in self.running.lock().expect("running lock").iter_mut() {
                if r.started.elapsed() > self.time_limit && r.reason.is_none() {
                    warn!(job = id.as_str(), "wall-time limit reached; stopping");
                    r.reason = Some("time limit");
                    r.cancel.cancel();
                }
                // A cancellation requested through another process's API (shared database).
                if r.reason.is_none()
                    && self
                        .handle
                        .block_on(self.store.cancel_requested(id))
                        .unwrap_or(false)
                {
                    r.reason = Some("cancelled");
                    r.cancel.cancel();
                }
            }
            std::thread::sleep(Duration::from_millis(200));
        }
    }

    fn worker_loop(&self) {
        while !self.shutdown.load(Ordering::SeqCst) {
            let seen = *self.wake.0.lock().expect("wake lock");
            match self.handle.block_on(self.store.claim()) {
                Ok(Some(job)) => self.run(job),
                Ok(None) => {
                    let (m, c) = &self.wake;
                    let guard = m.lock().expect("wake lock");
                    if *guard == seen {
                        let _ = c.wait_timeout(guard, Duration::from_secs(1));
                    }
                }
                Err(e) => {
                    error!("claiming a job failed: {e}");
                    std::thread::sleep(Duration::from_secs(1));
                }
            }
        }
    }

    fn run(&self, job: ClaimedJob) {
        let span = info_span!(
            "job",
            job = job.id.as_str(),
            kind = job.kind.as_str(),
            attempt = job.attempts
        );
        let _enter = span.enter();
        info!("started");
        let cancel = Cancel::new();
        let started = Instant::now();
        self.running.lock().expect("running lock").insert(
            job.id.clone(),
            Running {
                cancel: cancel.clone(),
                started,
                reason: None,
            },
        );
        let progress = JobProgress {
            pool: self,
            job: &job.id,
            started,
            last: Mutex::new(None),
        };
        let outcome = match job.kind.as_str() {
            "reach" => Self::run_reach(&job, &progress, &cancel),
            _ => serde_json::from_str::<SynthesisProblem>(&job.problem)
                .map_err(|e| JobError::Failed(format!("stored problem: {e}")))
                .and_then(|p| {
                    let hooks = Hooks {
                        progress: &progress,
                        cancel: &cancel,
                    };
                    Ok(Outcome::Primitive(Box::new(synthesize_with(&p, hooks)?)))
                }),
        };
        let reason = self
            .running
            .lock()
            .expect("running lock")
            .remove(&job.id)
            .and_then(|r| r.reason);
        let seconds = started.elapsed().as_secs_f64();
        let outcome = outcome.and_then(|o| match o {
            Outcome::Reach(r) => reach_rows(&r)
                .map(|rows| (Outcome::Reach(r), rows))
                .map_err(JobError::Failed),
            other => Ok((other, Vec::new())),
        });
        let stored = match outcome {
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
                self.handle
                    .block_on(self.store.finish_with_primitive(&job, &primitive_id, &doc))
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
                        .finish_with_reach_result(&job.id, &stats, &options, &rows),
                )
            }
            Err(JobError::Cancelled) if self.shutdown.load(Ordering::SeqCst) => {
                // Left `running`: re-queued by the recovery at the next start.
                info!(seconds, "interrupted by shutdown");
                Ok(())
            }
            Err(JobError::Cancelled) => {
                let (status, error) = match reason {
                    Some("time limit") => (
                        "failed",
                        Some(format!(
                            "wall-time limit of {} s reached",
                            self.time_limit.as_secs_f64()
                        )),
                    ),
                    _ => ("cancelled", None),
                };
                self.metrics.observe_job(status, started.elapsed());
                info!(seconds, status, "stopped");
                self.handle.block_on(self.store.finish_without_primitive(
                    &job.id,
                    status,
                    error.as_deref(),
                ))
            }
            Err(JobError::Failed(e)) => {
                self.metrics.observe_job("failed", started.elapsed());
                info!(seconds, "failed: {e}");
                self.handle.block_on(self.store.finish_without_primitive(
                    &job.id,
                    "failed",
                    Some(&e),
                ))
            }
        };
        if let Err(e) = stored {
            error!("storing the result failed: {e}");
        }
    }

    /// A reachability job: progress "reach", step k of steps (stored at most every
    /// [`PROGRESS_INTERVAL`]); the cancellation token is polled before every step.
    fn run_reach(
        job: &ClaimedJob,
        progress: &JobProgress,
        cancel: &Cancel,
    ) -> Result<Outcome, JobError> {
        let p: ReachProblem = serde_json::from_str(&job.problem)
            .map_err(|e| JobError::Failed(format!("stored problem: {e}")))?;
        let last = Mutex::new(None::<Instant>);
        let monitor = |k: usize, steps: usize| {
            let mut last = last.lock().expect("monitor lock");
            if last.is_none_or(|t| t.elapsed() >= PROGRESS_INTERVAL) {
                *last = Some(Instant::now());
                progress.report(&ProgressReport {
                    phase: "reach".into(),
                    step: k,
                    steps,
                    iteration: None,
                    cost: None,
                    trust_region: None,
                    feedback_trust_region: None,
                });
            }
            cancel.is_cancelled()
        };
        Ok(Outcome::Reach(Box::new(reach_monitored(&p, &monitor)?)))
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
