//! The job queue's workers: dedicated OS threads (not the async runtime's) that claim jobs
//! from the store, run the synthesis with progress and cancellation hooks, and store the
//! result; a watchdog enforces the per-job wall-time limit.

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

use tokio::runtime::Handle;
use tracing::{error, info, info_span, warn};

use super::store::{ClaimedJob, Store};
use crate::synth::hooks::{Cancel, Hooks, Progress, ProgressReport};
use crate::synth::problem::{SynthError, SynthesisProblem, synthesize_with};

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
        let span = info_span!("job", job = job.id.as_str(), attempt = job.attempts);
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
        let outcome = serde_json::from_str::<SynthesisProblem>(&job.problem)
            .map_err(|e| SynthError::Failed(format!("stored problem: {e}")))
            .and_then(|p| {
                let progress = JobProgress {
                    pool: self,
                    job: &job.id,
                    started,
                    last: Mutex::new(None),
                };
                synthesize_with(
                    &p,
                    Hooks {
                        progress: &progress,
                        cancel: &cancel,
                    },
                )
            });
        let reason = self
            .running
            .lock()
            .expect("running lock")
            .remove(&job.id)
            .and_then(|r| r.reason);
        let seconds = started.elapsed().as_secs_f64();
        let stored = match outcome {
            Ok(doc) => {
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
            Err(SynthError::Cancelled) if self.shutdown.load(Ordering::SeqCst) => {
                // Left `running`: re-queued by the recovery at the next start.
                info!(seconds, "interrupted by shutdown");
                Ok(())
            }
            Err(SynthError::Cancelled) => {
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
            Err(e) => {
                self.metrics.observe_job("failed", started.elapsed());
                info!(seconds, "failed: {e}");
                self.handle.block_on(self.store.finish_without_primitive(
                    &job.id,
                    "failed",
                    Some(&e.to_string()),
                ))
            }
        };
        if let Err(e) = stored {
            error!("storing the result failed: {e}");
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
