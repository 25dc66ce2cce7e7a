//! What a worker runs for one job: the synthesis or the reachability problem, panics caught,
//! and the rows its result is stored as.

use super::*;

/// Largest stored reachability result (the sets' JSON text); a larger one fails its job with an
/// error naming the options that shrink it.
pub const MAX_REACH_RESULT_BYTES: usize = 256 << 20;

/// Bytes of one number in stored set JSON: shortest round-trip `f64` text (up to 24
/// characters, 17–22 for computed values) and its separator; calibrated against stored
/// results (`result_size_estimates_track_real_results`).
pub(super) const BYTES_PER_NUMBER: f64 = 23.0;

/// The stored size of a reachability result, estimated before it runs: `2·steps + 1` sets
/// (time-interval and time-point) of `zonotope_order·n` generators each (reduction keeps them
/// at that order, and reachable sets reach it within a few steps) plus their interval hulls;
/// polynomial zonotopes (`poly`) carry exponents besides, counted as half as many numbers again.
pub fn estimated_result_bytes(p: &ReachProblem, plan: &crate::reach::ReachPlan) -> f64 {
    let n = plan.states as f64;
    let generators = p.options.zonotope_order as f64 * n;
    let mut numbers = n * (1.0 + generators) + 2.0 * n;
    if plan.algorithm == crate::reach::Algorithm::Poly {
        numbers *= 1.5;
    }
    let per_set = numbers * BYTES_PER_NUMBER + 64.0;
    (2.0 * plan.steps as f64 + 1.0) * per_set
}

/// What a job produced.
pub enum Outcome {
    Primitive(Box<ControllerDocument>),
    Reach(Box<ReachResult>),
}

/// Why a job produced nothing.
pub enum JobError {
    Cancelled,
    Failed(String),
}

/// Computes a claimed job's outcome (the default is [`run_job`]); tests inject others.
pub type JobRunner =
    dyn Fn(&ClaimedJob, &dyn Progress, &Cancel) -> Result<Outcome, JobError> + Send + Sync;

/// The text of a panic's payload.
pub(super) fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    payload
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "no message".into())
}

/// Runs `f`, turning a panic into [`JobError::Failed`] with a message saying so.
pub(super) fn catching_panics(
    f: impl FnOnce() -> Result<Outcome, JobError>,
) -> Result<Outcome, JobError> {
    std::panic::catch_unwind(AssertUnwindSafe(f)).unwrap_or_else(|payload| {
        Err(JobError::Failed(format!(
            "internal error: the computation stopped unexpectedly ({}); this is a bug in \
             reachsynth, please report it with the submitted problem",
            panic_message(payload.as_ref())
        )))
    })
}

/// The computation of a job by kind: `synthesis` (`synthesize_with`) or `reach`
/// (`reach_monitored`).
pub fn run_job(
    job: &ClaimedJob,
    progress: &dyn Progress,
    cancel: &Cancel,
) -> Result<Outcome, JobError> {
    match job.kind {
        JobKind::Reach => run_reach(job, progress, cancel),
        JobKind::Synthesis => serde_json::from_str::<SynthesisProblem>(&job.problem)
            .map_err(|e| JobError::Failed(format!("stored problem: {e}")))
            .and_then(|p| {
                let hooks = Hooks { progress, cancel };
                Ok(Outcome::Primitive(Box::new(synthesize_with(&p, hooks)?)))
            }),
    }
}

/// A reachability job: progress "reach", step k of steps (stored at most every
/// [`PROGRESS_INTERVAL`]); the cancellation token is polled before every step.
pub(super) fn run_reach(
    job: &ClaimedJob,
    progress: &dyn Progress,
    cancel: &Cancel,
) -> Result<Outcome, JobError> {
    let p: ReachProblem = serde_json::from_str(&job.problem)
        .map_err(|e| JobError::Failed(format!("stored problem: {e}")))?;
    let last = Mutex::new(None::<Instant>);
    let monitor = |s: crate::monitor::Step| {
        let (k, steps) = (s.index, s.total.unwrap_or(0));
        let mut last = last.lock().unwrap_or_else(|p| p.into_inner());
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
        cancel.flow()
    };
    Ok(Outcome::Reach(Box::new(reach_monitored(&p, monitor)?)))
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
/// [`MAX_REACH_RESULT_BYTES`]. The sets are moved out of `r` and freed as their rows are made
/// (the peak is one copy of the result, not two); `stats` and `options` stay.
pub(super) fn reach_rows(r: &mut ReachResult) -> Result<Vec<StoredSet>, String> {
    let mut rows = Vec::with_capacity(r.time_interval_sets.len() + r.time_point_sets.len());
    let mut bytes = 0usize;
    for (kind, sets) in [
        ("interval", std::mem::take(&mut r.time_interval_sets)),
        ("point", std::mem::take(&mut r.time_point_sets)),
    ] {
        for (index, s) in sets.into_iter().enumerate() {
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

/// The stored form of a controller document: its metadata columns, the document without its
/// reachable sets, one row per set (the store takes rows, not documents).
pub fn primitive_rows(doc: &ControllerDocument) -> PrimitiveRows {
    let json = |v: &dyn erased::Ser| v.to_json();
    let model = match &doc.problem.model {
        crate::dynamics::ModelRef::Name(n) => n.clone(),
        crate::dynamics::ModelRef::Builtin(b) => b.builtin.clone(),
        crate::dynamics::ModelRef::Spec(_) => "custom".into(),
    };
    let mut slim = doc.clone();
    let sets = std::mem::take(&mut slim.time_interval_sets);
    PrimitiveRows {
        model,
        algorithm: doc.problem.algorithm.name().to_string(),
        csize: doc.metrics.csize,
        valid: doc.checks.valid,
        initial_set: json(&doc.problem.initial_set),
        final_set: json(&doc.final_set),
        target: json(&doc.problem.target),
        time_horizon: doc.problem.time_horizon,
        document: json(&slim),
        sets: sets
            .iter()
            .enumerate()
            .map(|(index, s)| StoredSet {
                kind: "interval",
                index,
                t0: s.t[0],
                t1: *s.t.last().unwrap_or(&s.t[0]),
                set_json: json(&s.set),
                hull_json: json(&s.interval_hull),
            })
            .collect(),
    }
}

/// `to_json` for any serializable value behind a trait object.
mod erased {
    pub trait Ser {
        fn to_json(&self) -> String;
    }
    impl<T: serde::Serialize> Ser for T {
        fn to_json(&self) -> String {
            serde_json::to_string(self).expect("serializable")
        }
    }
}

/// Returns the heap a finished job freed to the OS. `main` turns glibc's automatic trimming
/// off (`M_TRIM_THRESHOLD`) for the speed of the numerics, so without this a large job's peak
/// would stay resident for the life of the process.
pub(super) fn release_free_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: malloc_trim only returns free heap pages to the OS; it is thread-safe.
    unsafe {
        libc::malloc_trim(0);
    }
}
